// The peer's audio out of the speaker, and the audio clock that poses the face.
//
// Packets are decoded by WebCodecs' AudioDecoder in a worker as they arrive (js/link_worker.js)
// and handed from there to the player worklet, which runs the jitter buffer on the audio thread and
// pulls a frame at each frame instant of the context's sample clock: the sound's path never waits
// for the page's main thread. The worklet reports every frame it starts;
// `AudioOut.mediaTime()` reads the media time at the speaker off those reports, at the
// speaker's position that `getOutputTimestamp()` gives: the output latency is counted.

import { PlayoutHistory } from "./clock.js";
import { AUDIO_FLOOR, MAX_AUDIO_DELAY } from "./playout.js";

const FRAME = 0.02;

export class AudioOut {
  constructor(ctx, { minDelay = AUDIO_FLOOR, maxDelay = MAX_AUDIO_DELAY } = {}) {
    this.ctx = ctx;
    this.minDelay = minDelay;
    this.maxDelay = maxDelay;
    this.history = new PlayoutHistory(FRAME);
    this.onStarted = null; // (report, heardWall) for every frame the speaker starts
    this.jitter = null; // the worklet's jitter buffer stats, every tenth frame
    this.stats = { frames: 0, decoded: 0, decode_errors: 0 };
  }

  async start() {
    await this.ctx.audioWorklet.addModule(new URL("./worklets/player.js", import.meta.url));
    this.node = new AudioWorkletNode(this.ctx, "lipsynch-player", {
      numberOfInputs: 0, outputChannelCount: [1], processorOptions: { minDelay: this.minDelay, maxDelay: this.maxDelay },
    });
    this.node.connect(this.ctx.destination);
    this.node.port.onmessage = (e) => this.started(e.data);
    const channel = new MessageChannel(); // the decoder's packets go to the worklet directly
    this.node.port.postMessage({ decoded: channel.port1 }, [channel.port1]);
    this.worker = new Worker(new URL("./link_worker.js", import.meta.url), { type: "module" }); // and the link's
    this.worker.addEventListener("message", ({ data: m }) => {
      if (m.decoded === undefined) return;
      Object.assign(this.stats, { decoded: m.decoded, decode_errors: m.decode_errors });
      if (m.error) console.warn(`Opus decoder: ${m.error}`);
    });
    this.worker.postMessage({ player: channel.port2, sampleRate: this.ctx.sampleRate }, [channel.port2]);
  }

  /** The context time at the speaker now (interpolated between render quanta). */
  now() {
    const ts = this.ctx.getOutputTimestamp();
    return ts.contextTime + (performance.now() - ts.performanceTime) / 1000;
  }

  /** Context time -> wall seconds (the clock the sender's probes are stamped on). */
  wallOf(contextTime) {
    const ts = this.ctx.getOutputTimestamp();
    return (performance.timeOrigin + ts.performanceTime) / 1000 + (contextTime - ts.contextTime);
  }

  /** The jitter the worklet's jitter buffer measures (s), for the scheduler's delay cap. */
  get networkJitter() { return this.jitter ? this.jitter.jitter : 0; }

  /** Seconds the worklet renders ahead of the speaker (the context's output latency). */
  get outputLatency() { return Math.max(0, this.ctx.currentTime - this.now()); }

  /** The audio buffer's floor: the scheduler's look-ahead (`ReceiverPlayout.syncDelay`). */
  setMinDelay(seconds) {
    if (Math.abs(seconds - this.minDelay) < 0.0005) return;
    this.minDelay = seconds;
    this.node.port.postMessage({ minDelay: seconds });
  }

  /** Hold the start of playout (the peer's face is being built), at most `limit` s past its time (JitterBuffer.holdStart). */
  holdStart(limit) { this.node.port.postMessage({ holdStart: limit }); }

  /** End the hold: playout starts at its time (now, if that has passed). */
  releaseStart() { this.node.port.postMessage({ releaseStart: true }); }

  /** A packet ({seq, media_time, payload}) to the decoder; without a payload the link's worker had it. */
  add(packet) {
    if (packet.payload) this.worker.postMessage({ seq: packet.seq, media_time: packet.media_time, payload: packet.payload });
  }

  started(report) {
    this.stats.frames++;
    if (report.jitter) this.jitter = report.jitter;
    const frame = report.kind === "silence" ? null : { kind: report.kind, seq: report.seq, media_time: report.media_time };
    this.history.record(report.at, frame);
    if (this.onStarted) this.onStarted(report, this.wallOf(report.at));
  }

  /** The media time reaching the speaker at context time `t` (default now). */
  mediaTime(t = this.now()) { return this.history.mediaTime(t); }
}
