// The browser's microphone to Opus packets: a capture worklet cuts 20 ms blocks at 16 kHz with
// their sample index; WebCodecs' AudioEncoder makes one Opus packet of each (20 ms frames, as
// the Python participant sends), time-stamped by that index, so the media time is the sample
// count. `onPacket(payload, startSample, capturedWall)` gets each packet in order. With an
// `analysisPort` (RecogniserWorker.port()), the worklet also posts a copy of every block, with its
// first sample's index, there: straight from the audio thread to the recogniser's worker.

const RATE = 16000;
const BLOCK = 320;

/** Wall-clock seconds to the microsecond (Date.now() has only milliseconds: probes would be rounded). */
export function wallNow() { return (performance.timeOrigin + performance.now()) / 1000; }

export class MicrophoneError extends Error {}

export class Capture {
  constructor({ bitrate = 16000, onPacket, analysisPort = null }) {
    this.bitrate = bitrate;
    this.onPacket = onPacket;
    this.analysisPort = analysisPort;
    this.captured = new Map(); // chunk timestamp (us) -> wall time of capture
    this.stats = { blocks: 0, packets: 0, encode_errors: 0, unstamped: 0 };
  }

  async start() {
    if (!navigator.mediaDevices || !navigator.mediaDevices.getUserMedia) throw new MicrophoneError("this page cannot use a microphone here (it needs https:// or localhost)");
    try {
      this.stream = await navigator.mediaDevices.getUserMedia({
        audio: { channelCount: 1, echoCancellation: false, noiseSuppression: false, autoGainControl: false },
      });
    } catch (e) {
      const why = e.name === "NotAllowedError" ? "permission to use the microphone was refused"
        : e.name === "NotFoundError" ? "there is no microphone" : `the microphone could not be opened (${e.name}: ${e.message})`;
      throw new MicrophoneError(why);
    }
    this.ctx = new AudioContext({ sampleRate: RATE, latencyHint: "interactive" });
    await this.ctx.audioWorklet.addModule(new URL("./worklets/capture.js", import.meta.url));
    const source = this.ctx.createMediaStreamSource(this.stream);
    this.node = new AudioWorkletNode(this.ctx, "lipsynch-capture", { processorOptions: { blockSamples: BLOCK }, numberOfOutputs: 0 });
    if (this.analysisPort) this.node.port.postMessage({ type: "analysis", port: this.analysisPort }, [this.analysisPort]);
    source.connect(this.node);
    this.encoder = new AudioEncoder({
      output: (chunk) => this.encoded(chunk),
      error: (e) => { this.stats.encode_errors++; console.warn(`Opus encoder: ${e.message}`); },
    });
    this.encoder.configure({ codec: "opus", sampleRate: RATE, numberOfChannels: 1, bitrate: this.bitrate,
      opus: { frameDuration: 20000, application: "voip" } });
    this.node.port.onmessage = (e) => this.block(e.data);
    if (this.ctx.state !== "running") await this.ctx.resume();
    this.track = this.stream.getAudioTracks()[0];
  }

  /**
   * A block from the worklet, `at` the context time just after its last sample. Its capture time is
   * when the audio thread had it, not when this (busy) main thread got the message: now, less how far
   * the context's clock has gone past `at`.
   */
  block({ samples, start, at }) {
    this.stats.blocks++;
    const timestamp = Math.round(start * 1e6 / RATE);
    this.captured.set(timestamp, wallNow() - Math.max(0, this.ctx.currentTime - at));
    if (this.captured.size > 64) this.captured.delete(this.captured.keys().next().value);
    this.encoder.encode(new AudioData({ format: "f32", sampleRate: RATE, numberOfFrames: samples.length, numberOfChannels: 1, timestamp, data: samples }));
  }

  encoded(chunk) {
    const payload = new Uint8Array(chunk.byteLength);
    chunk.copyTo(payload);
    this.stats.packets++;
    const startSample = Math.round(chunk.timestamp * RATE / 1e6);
    let wall = this.captured.get(chunk.timestamp);
    if (wall === undefined) { this.stats.unstamped++; wall = wallNow(); }
    this.captured.delete(chunk.timestamp);
    this.onPacket(payload, startSample, wall);
  }

  /** Media time of the newest captured sample. */
  get mediaTime() { return this.ctx ? this.stats.blocks * BLOCK / RATE : 0; }

  stop() {
    try { this.node?.disconnect(); this.stream?.getTracks().forEach((t) => t.stop()); this.ctx?.close(); this.encoder?.close(); } catch (e) { /* closing anyway */ }
  }
}
