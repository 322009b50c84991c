// The jitter buffer (lipsynch.client.media.jitter.JitterBuffer), line for line: packets in with
// add(packet, arrival), one frame per period out with pop(now). Base = the fastest recent
// transit; target delay = a quantile of the jitter (its worst second, or a spell of jitter once
// over, left out) plus a margin, rising at once, decaying slowly; skip or stall one frame to keep
// the delay on target, skipping down to the target after a fast fall; conceal a missing packet.

import { quantile } from "./quantile.js";

export class JitterBuffer {
  constructor(frameDuration = 0.02, {
    minDelay = 0, maxDelay = 0.5, quantile: q = 0.99, margin = 0.005, window = 8, baseWindow = 2,
    decay = 0.01, fastDecay = 0.1, fastAbove = 0.06, initialDelay = 0.08, warmup = 50, skipSpacing = 10,
    stretchSpacing = 3, catchUpFrames = 4, lowering = 2,
  } = {}) {
    if (!(frameDuration > 0)) throw new Error(`frame duration must be positive, got ${frameDuration}`);
    Object.assign(this, { frameDuration, maxDelay, q, margin, window, baseWindow, decay, fastDecay, fastAbove,
      initialDelay, warmup, skipSpacing, stretchSpacing, catchUpFrames, lowering });
    this.loweringUntil = -Infinity; // after a skip, until then: skip down to the target
    this.falling = false; // the target is coming down at fastDecay
    this.sinceStretch = stretchSpacing;
    this.sinceSkip = skipSpacing;
    this.target = null;
    this.lastPop = null;
    this._minDelay = minDelay;
    this.packets = new Map();
    this.transits = [];
    this.jitters = [];
    this.targetCache = null;
    this.changes = 0;
    this.base = 0;
    this.nextSeq = null;
    this.nextMedia = 0;
    this.capacity = Math.max(8, Math.round(4 * maxDelay / frameDuration));
    this.hold = null; // the longest a held start waits past its time
    this.heldFrom = null;
    // start_held and hold_expired: how long the start was held past its time (holdStart), whether it ran out
    this.stats = { received: 0, played: 0, concealed: 0, underruns: 0, stretched: 0, skipped: 0, late_drops: 0,
      duplicates: 0, overflow_drops: 0, gap_jumps: 0, start_held: 0, hold_expired: false, target_delay: 0,
      current_delay: 0, jitter: 0 };
  }

  get minDelay() { return this._minDelay; }
  set minDelay(value) { this._minDelay = Math.min(Math.max(0, value), this.maxDelay); }
  get started() { return this.nextSeq !== null; }
  /** A hold is on (holdStart) and playout has not started. */
  get held() { return this.hold !== null && !this.started; }

  /** Do not start playout before releaseStart, nor more than `limit` seconds after it would have
   * started (the peer's fitted face is being built); once playout has started, nothing. */
  holdStart(limit) {
    if (!(limit >= 0)) throw new Error(`a hold's limit must be >= 0, got ${limit}`);
    if (!this.started) this.hold = limit;
  }

  /** End the hold: playout starts at its time (now, if that has passed). */
  releaseStart() { this.hold = null; }
  get depth() { return this.packets.size; }

  minSeq() { let m = Infinity; for (const s of this.packets.keys()) if (s < m) m = s; return m; }

  /** A packet ({seq, media_time, payload}) arrived at receiver time `arrival`. */
  add(packet, arrival) {
    this.stats.received++;
    if (this.nextSeq !== null && packet.seq < this.nextSeq) {
      this.stats.late_drops++;
      this.observe(packet, arrival);
      return;
    }
    if (this.packets.has(packet.seq)) { this.stats.duplicates++; return; }
    this.observe(packet, arrival);
    this.packets.set(packet.seq, packet);
    if (this.packets.size > this.capacity) {
      this.packets.delete(this.minSeq());
      this.stats.overflow_drops++;
    }
  }

  observe(packet, arrival) {
    const transit = arrival - packet.media_time;
    this.transits.push([arrival, transit]);
    while (this.transits[0][0] < arrival - this.baseWindow) this.transits.shift();
    this.base = Math.min(...this.transits.map((x) => x[1]));
    this.jitters.push([arrival, transit - this.base]);
    while (this.jitters[0][0] < arrival - this.window) this.jitters.shift();
    this.changes++;
  }

  get baseTransit() { return this.base; }

  get jitter() {
    if (this.targetCache === null || this.targetCache[0] !== this.changes) {
      // The worst second of arrivals is left out: one stall is not jitter (see the Python docstring).
      let value = 0;
      if (this.jitters.length) {
        let values = this.jitters.map((x) => x[1]);
        const seconds = this.jitters.map((x) => Math.floor(x[0]));
        const out = this.worstSpell(seconds, values);
        const rest = values.filter((_, i) => !out[i]);
        if (rest.length >= 10) values = rest;
        value = quantile(values, this.q);
      }
      this.targetCache = [this.changes, value];
    }
    return this.targetCache[1];
  }

  /** Which samples to leave out: the worst one's second, or the spell around it once over (Python docstring). */
  worstSpell(seconds, values) {
    let worstIndex = 0;
    for (let i = 1; i < values.length; i++) if (values[i] > values[worstIndex]) worstIndex = i;
    const worst = seconds[worstIndex];
    const alone = seconds.map((s) => s === worst);
    const newest = seconds[seconds.length - 1];
    if (newest < worst + 2) return alone;
    const bySecond = new Map();
    seconds.forEach((s, i) => { if (!bySecond.has(s)) bySecond.set(s, []); bySecond.get(s).push(values[i]); });
    const medians = new Map();
    for (const [s, v] of bySecond) medians.set(s, quantile(v, 0.5));
    const median = (s) => (medians.has(s) ? medians.get(s) : -1);
    const half = medians.get(worst) / 2;
    let lo = worst, hi = worst;
    while (median(lo - 1) >= half) lo -= 1;
    while (median(hi + 1) >= half) hi += 1;
    if (newest < hi + 2) return alone;
    let calmest = Infinity;
    for (const [s, m] of medians) if (lo <= s && s <= hi && m < calmest) calmest = m;
    const spell = seconds.map((s) => s >= lo - 1 && s <= hi + 1);
    const rest = values.filter((_, i) => !spell[i]);
    if (rest.length < 10) return alone;
    if (quantile(rest, this.q) >= calmest) return alone;
    return spell;
  }

  rawTarget() {
    let floor = this._minDelay;
    if (this.stats.received < this.warmup) floor = Math.max(floor, this.initialDelay);
    return Math.min(Math.max(floor, this.jitter + this.margin), this.maxDelay);
  }

  get targetDelay() { return this.target === null ? this.rawTarget() : this.target; }

  updateTarget(now) {
    const raw = this.rawTarget();
    this.falling = false;
    if (this.target === null || raw >= this.target || this.lastPop === null) this.target = raw;
    else {
      // A fall to the floor (the scheduler's look-ahead, smoothed already) is followed fast.
      const excess = this.target - raw;
      const onFloor = raw === this._minDelay && excess > this.frameDuration;
      this.falling = excess > this.fastAbove || onFloor;
      const rate = this.falling ? this.fastDecay : this.decay;
      this.target = Math.max(raw, this.target - rate * Math.max(0, now - this.lastPop));
    }
    this.lastPop = now;
    return this.target;
  }

  /** The frame ({kind, seq, media_time, payload, underrun}) for the period starting at `now`, or null. */
  pop(now) {
    let target = this.updateTarget(now);
    this.stats.target_delay = target;
    this.stats.jitter = this.jitter;
    if (this.nextSeq === null) {
      if (!this.packets.size) return null;
      const first = this.packets.get(this.minSeq());
      if (now < first.media_time + this.baseTransit + target) return null;
      if (this.hold !== null) {
        if (this.heldFrom === null) this.heldFrom = now;
        if (now < this.heldFrom + this.hold - 1e-9) return null;
        this.hold = null;
        this.stats.hold_expired = true;
      }
      if (this.heldFrom !== null) {
        // The wait raised the delay: the target starts there and falls as a target falls.
        this.stats.start_held = now - this.heldFrom;
        target = Math.max(target, now - (first.media_time + this.baseTransit));
        this.target = target;
      }
      this.nextSeq = first.seq;
      this.nextMedia = first.media_time;
    }
    return this.nextFrame(now, target);
  }

  nextFrame(now, target) {
    const fd = this.frameDuration;
    let seq = this.nextSeq;
    const expected = this.packets.has(seq) ? this.packets.get(seq).media_time : this.nextMedia;
    let delay = now - (expected + this.baseTransit);
    this.stats.current_delay = delay;
    this.sinceSkip++;
    this.sinceStretch++;
    const frame = (kind, s, media, payload, underrun = false) => ({ kind, seq: s, media_time: media, payload, underrun });
    if (!this.packets.size) {
      this.stats.underruns++;
      return frame("stall", seq, this.nextMedia, null, true);
    }
    if (!this.packets.has(seq) && delay > target + fd) {
      seq = this.minSeq();
      this.nextSeq = seq;
      this.nextMedia = this.packets.get(seq).media_time;
      delay = now - (this.nextMedia + this.baseTransit);
      this.stats.gap_jumps++;
    }
    if (delay < target - fd / 4 && this.sinceStretch >= this.stretchSpacing) {
      this.sinceStretch = 0;
      this.loweringUntil = -Infinity;
      this.stats.stretched++;
      return frame("stall", seq, this.nextMedia, null);
    }
    const spacing = delay > target + this.catchUpFrames * fd ? 2 : this.skipSpacing;
    const edge = now < this.loweringUntil ? 0.75 * fd : 1.25 * fd;
    if (delay > target + edge && this.sinceSkip >= spacing && this.packets.has(seq + 1)) {
      this.packets.delete(seq);
      this.stats.skipped++;
      this.sinceSkip = 0;
      if (this.falling || spacing === 2) this.loweringUntil = now + this.lowering;
      seq += 1;
      this.nextSeq = seq;
    }
    const packet = this.packets.get(seq);
    this.packets.delete(seq);
    this.nextSeq = seq + 1;
    if (packet === undefined) {
      this.stats.concealed++;
      const media = this.nextMedia;
      this.nextMedia = media + fd;
      return frame("concealed", seq, media, null);
    }
    this.stats.played++;
    this.nextMedia = packet.media_time + fd;
    return frame("audio", seq, packet.media_time, packet.payload);
  }
}
