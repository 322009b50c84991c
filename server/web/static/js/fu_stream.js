// The compact FU stream (lipsynch.common.fu_stream): the decoder (FuStreamDecoder) turns records of
// small integers, delta-coded per connection, back to FU events with absolute seq, revision and times;
// the encoder (FuStreamEncoder, for a page that makes its own FUs) turns FU events into those records.

import { WireError } from "./wire.js";

const NEW_MAX = 63, REVISE_FU = 64, REVISE_START = 80, REVISE_BOTH = 98, REVISE_MAX_BACK = 15;
const SYNC = 96, END = 97;
const MAX_DELTA_CS = 2 ** 31 - 1, MAX_SEQ = 2 ** 32 - 1, MAX_CS = 2 ** 40;

export class FuStreamDecoder {
  constructor(fuNames, keep = REVISE_MAX_BACK + 1) {
    this.fuNames = fuNames; // in FU_NAMES order: the index on the wire
    this.keep = keep;
    this.known = [];
    this.nextSeq = null;
    this.syncStart = 0;
    this.refusedBeforeSync = 0;
  }

  /** FU events ({fu, start, end, seq, revision, emitted_at}) for one batch; throws WireError. */
  decode(records) {
    const out = [];
    let i = 0;
    const n = records.length;
    const take = (count) => {
      if (i + count > n) throw new WireError("FU batch ends in the middle of a record");
      const values = records.slice(i, i + count);
      i += count;
      return values;
    };
    while (i < n) {
      const code = take(1)[0];
      if (code === SYNC) {
        const [seq, start] = take(2);
        if (!(seq >= 0 && seq <= MAX_SEQ && start >= 0 && start <= MAX_CS)) throw new WireError("FU batch SYNC out of range");
        this.nextSeq = seq;
        this.syncStart = start;
        this.known = [];
      } else if (code >= 0 && code <= NEW_MAX) {
        const [delta, delay] = take(2);
        if (this.nextSeq === null) { this.refusedBeforeSync++; continue; }
        out.push(this.newFu(code, delta, delay));
      } else if (code >= REVISE_FU && code <= REVISE_FU + REVISE_MAX_BACK) {
        const [index] = take(1);
        if (this.nextSeq === null) { this.refusedBeforeSync++; continue; }
        out.push(this.revise(code - REVISE_FU, index, 0));
      } else if (code >= REVISE_START && code <= REVISE_START + REVISE_MAX_BACK) {
        const [shift] = take(1);
        if (this.nextSeq === null) { this.refusedBeforeSync++; continue; }
        out.push(this.revise(code - REVISE_START, null, shift));
      } else if (code >= REVISE_BOTH && code <= REVISE_BOTH + REVISE_MAX_BACK) {
        const [index, shift] = take(2);
        if (this.nextSeq === null) { this.refusedBeforeSync++; continue; }
        out.push(this.revise(code - REVISE_BOTH, index, shift));
      } else if (code === END) {
        const [back, duration] = take(2);
        if (this.nextSeq === null) { this.refusedBeforeSync++; continue; }
        out.push(this.end(back, duration));
      } else throw new WireError(`FU batch has an unknown record code ${code}`);
    }
    return out;
  }

  fu(index) {
    if (!(index >= 0 && index < this.fuNames.length)) throw new WireError(`FU batch names FU index ${index}, there are ${this.fuNames.length}`);
    return this.fuNames[index];
  }

  event(k, delayCs = null) {
    const start = k.startCs / 100;
    const end = k.endCs === null ? null : k.endCs / 100;
    const emitted = delayCs === null ? null : (k.startCs + delayCs) / 100;
    if (start < 0 || (end !== null && end <= start)) throw new WireError(`FU batch gives FU ${k.fu} times ${start}..${end}`);
    return { fu: k.fu, start, end, seq: k.seq, revision: k.revision, emitted_at: emitted };
  }

  push(known) {
    this.known.push(known);
    if (this.known.length > this.keep) this.known.shift();
  }

  newFu(index, delta, delay) {
    if (!(delta >= -MAX_DELTA_CS && delta <= MAX_DELTA_CS) || !(delay >= 0 && delay <= MAX_DELTA_CS)) throw new WireError("FU batch NEW record out of range");
    const base = this.known.length ? this.known[this.known.length - 1].startCs : this.syncStart;
    const known = { seq: this.nextSeq, startCs: base + delta, fu: this.fu(index), revision: 0, endCs: null };
    this.nextSeq++;
    this.push(known);
    return this.event(known, delay);
  }

  find(back) {
    if (!this.known.length || back >= this.known.length) throw new WireError(`FU batch revises an FU ${back} places back, ${this.known.length} are known`);
    return this.known[this.known.length - 1 - back];
  }

  revise(back, index, shift) {
    if (!(shift >= -MAX_DELTA_CS && shift <= MAX_DELTA_CS)) throw new WireError("FU batch REVISE record out of range");
    const known = this.find(back);
    if (index !== null) known.fu = this.fu(index);
    known.startCs += shift;
    known.revision++;
    return this.event(known);
  }

  end(back, duration) {
    if (!(back >= 0 && back <= REVISE_MAX_BACK) || !(duration > 0 && duration <= MAX_DELTA_CS)) throw new WireError("FU batch END record out of range");
    const known = this.find(back);
    known.endCs = known.startCs + duration;
    known.revision++;
    return this.event(known);
  }
}

/** Python's round(): to the nearest integer, halves to the even one (times are centiseconds). */
function pyRound(v) {
  const f = Math.floor(v), d = v - f;
  if (d > 0.5) return f + 1;
  if (d < 0.5) return f;
  return f % 2 === 0 ? f : f + 1;
}

export const toCs = (seconds) => pyRound(seconds * 100);

/**
 * The compact FU stream's encoder (lipsynch.common.fu_stream.FuStreamEncoder): FU events with any seq
 * numbering to records; one encoder per connection, `reset()` when a peer (re)joins (the next FU
 * starts with SYNC).
 */
export class FuStreamEncoder {
  constructor(fuNames, keep = REVISE_MAX_BACK + 1) {
    this.index = new Map(fuNames.map((name, i) => [name, i]));
    this.keep = keep;
    this.wireSeq = new Map(); // event seq -> wire seq
    this.known = [];
    this.nextSeq = 0;
    this.base = 0;
    this.synced = false;
    this.droppedRevisions = 0;
  }

  reset() { this.synced = false; }

  /** Records for `events`; ends only with `final` (the end of the stream). */
  encode(events, final = false) {
    const out = [];
    for (const event of events) out.push(...(this.wireSeq.has(event.seq) ? this.revise(event, final) : this.newFu(event, final)));
    return out;
  }

  fuIndex(fu) {
    const i = this.index.get(fu);
    if (i === undefined) throw new WireError(`'${fu}' is not an FU name`);
    return i;
  }

  lastStart() { return this.known.length ? this.known[this.known.length - 1].startCs : this.base; }

  sync(baseCs) {
    this.synced = true;
    this.known = [];
    this.base = baseCs;
    return [SYNC, this.nextSeq, baseCs];
  }

  push(known) {
    this.known.push(known);
    if (this.known.length > this.keep) this.known.shift();
  }

  newFu(event, final) {
    const out = [];
    const start = toCs(event.start);
    const delay = event.emitted_at !== null && event.emitted_at !== undefined ? Math.max(0, toCs(event.emitted_at) - start) : 0;
    if (!this.synced) out.push(...this.sync(start));
    const delta = start - this.lastStart();
    const seq = this.nextSeq++;
    this.wireSeq.set(event.seq, seq);
    this.push({ seq, startCs: start, fu: event.fu, revision: 0, endCs: null });
    out.push(this.fuIndex(event.fu), delta, Math.min(delay, MAX_DELTA_CS));
    if (final && event.end !== null && event.end !== undefined) out.push(...this.end(this.known[this.known.length - 1], toCs(event.end)));
    return out;
  }

  revise(event, final) {
    const seq = this.wireSeq.get(event.seq);
    if (!this.synced || !this.known.length) { this.droppedRevisions++; return []; }
    const newest = this.known[this.known.length - 1].seq;
    const back = newest - seq;
    const known = this.known.find((k) => k.seq === seq);
    if (known === undefined || back > REVISE_MAX_BACK) { this.droppedRevisions++; return []; }
    const out = [];
    const start = toCs(event.start);
    const shift = start - known.startCs;
    if (event.fu !== known.fu && shift) out.push(REVISE_BOTH + back, this.fuIndex(event.fu), shift);
    else if (event.fu !== known.fu) out.push(REVISE_FU + back, this.fuIndex(event.fu));
    else if (shift) out.push(REVISE_START + back, shift);
    known.fu = event.fu;
    known.startCs = start;
    if (final && event.end !== null && event.end !== undefined && seq === newest && toCs(event.end) !== known.endCs) out.push(...this.end(known, toCs(event.end)));
    return out;
  }

  end(known, endCs) {
    endCs = Math.max(endCs, known.startCs + 1); // an FU lasts at least 10 ms on the wire
    known.endCs = endCs;
    return [END, this.known[this.known.length - 1].seq - known.seq, endCs - known.startCs];
  }
}
