// The audio output and the audio clock, on the audio thread. Decoded packets come in from the
// decoder's worker with their sequence number and media time; the jitter buffer (the same module
// the golden vectors check) is pulled one 20 ms frame at each absolute frame instant of the
// context's sample clock, so nothing on the page's main thread can delay the sound. Each frame is
// reported (kind, seq, media time, context time of its first sample): the page's audio clock is
// built from those reports, media time from the sample count.

import { JitterBuffer } from "../jitter.js";

const FRAME = 0.02;

class LipsynchPlayer extends AudioWorkletProcessor {
  constructor(options) {
    super();
    const o = (options && options.processorOptions) || {};
    this.buffer = new JitterBuffer(FRAME, { minDelay: o.minDelay, maxDelay: o.maxDelay });
    this.frameSamples = Math.round(FRAME * sampleRate);
    this.nextFrameAt = -1; // sample index of the next frame instant
    this.current = null;
    this.currentStart = 0;
    this.frames = 0;
    // the page's port: the buffer's floor, a hold of its start (the peer's face is being built), and
    // the port the decoder's worker sends the packets on
    this.port.onmessage = (e) => {
      const m = e.data;
      if (m.minDelay !== undefined) this.buffer.minDelay = m.minDelay;
      if (m.holdStart !== undefined) this.buffer.holdStart(m.holdStart);
      if (m.releaseStart) this.buffer.releaseStart();
      if (m.decoded) m.decoded.onmessage = (d) => this.packet(d.data);
    };
  }

  packet(m) {
    this.buffer.add({ seq: m.seq, media_time: m.media_time, payload: m.samples }, currentTime);
  }

  pull(index) {
    const frame = this.buffer.pop(index / sampleRate);
    this.current = frame && frame.payload ? frame.payload : null;
    this.currentStart = index;
    this.frames++;
    const report = { at: index / sampleRate, kind: frame ? frame.kind : "silence", seq: frame ? frame.seq : -1,
      media_time: frame ? frame.media_time : 0 };
    if (this.frames % 10 === 0) report.jitter = { ...this.buffer.stats };
    this.port.postMessage(report);
  }

  process(inputs, outputs) {
    const out = outputs[0][0];
    if (!out) return true;
    if (this.nextFrameAt < 0) this.nextFrameAt = currentFrame;
    for (let i = 0; i < out.length; i++) {
      const index = currentFrame + i;
      if (index >= this.nextFrameAt) {
        this.pull(this.nextFrameAt);
        this.nextFrameAt += this.frameSamples;
      }
      const k = index - this.currentStart;
      out[i] = this.current !== null && k < this.current.length ? this.current[k] : 0;
    }
    for (let c = 1; c < outputs[0].length; c++) outputs[0][c].set(out);
    return true;
  }
}

registerProcessor("lipsynch-player", LipsynchPlayer);
