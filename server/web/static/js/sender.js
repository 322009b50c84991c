// The sending half of a browser party: Opus packets numbered by their frame of media time
// (seq = first sample / 320, so the media time need not travel), a latency probe every
// `probeEvery` packets, and keys 1-6 as expression events at the current media time, with the
// envelopes of the Python client's keys (client/call/expression_sources.py).

export const KEY_EXPRESSIONS = { 1: "smile", 2: "surprise", 3: "frown", 4: "sadness", 5: "anger", 6: "blink" };
export const FRAME_SAMPLES = 320;
export const RATE = 16000;

function envelope(start, peak, attack, hold, release) {
  return [[start, 0], [start + attack, peak], [start + attack + hold, peak], [start + attack + hold + release, 0]];
}

export class SenderCore {
  /** Expression seqs start at `keySeqBase`, clear of the analysis service's own (from 0). */
  constructor({ probeEvery = 5, keySeqBase = 60000, intensity = 0.8 } = {}) {
    this.probeEvery = probeEvery;
    this.keySeq = keySeqBase;
    this.intensity = intensity;
    this.probeId = 0;
    this.mediaTime = 0; // end of the newest captured block
    this.packets = 0;
  }

  /** The audio message for an Opus packet whose first sample is `startSample`. */
  audio(payload, startSample) {
    const seq = Math.round(startSample / FRAME_SAMPLES);
    this.mediaTime = Math.max(this.mediaTime, (seq + 1) * FRAME_SAMPLES / RATE);
    this.packets++;
    return { type: "audio", seq, payload };
  }

  probe(seq, captured, sent) {
    if (seq % this.probeEvery) return null;
    this.probeId++;
    return { type: "ping", id: this.probeId, stamps: { seq, capture: captured, send: sent } };
  }

  key(key, mediaTime = this.mediaTime) {
    const name = KEY_EXPRESSIONS[key] ?? (Object.values(KEY_EXPRESSIONS).includes(key) ? key : null);
    if (name === null) return null;
    const t = Math.round(mediaTime * 1000) / 1000;
    const points = name === "blink" ? envelope(t, 1, 0.08, 0.05, 0.15) : envelope(t, this.intensity, 0.2, 1.2, 0.5);
    return { type: "expr", seq: this.keySeq++, name, points };
  }
}
