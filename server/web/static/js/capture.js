// The browser's microphone to Opus packets: a capture worklet cuts 20 ms blocks at 16 kHz with
// their sample index; WebCodecs' AudioEncoder makes one Opus packet of each (20 ms frames, as
// the Python participant sends), time-stamped by that index, so the media time is the sample
// count. The encoder runs in `worker` (js/link_worker.js): WebCodecs on a main thread busy drawing
// answers late (the peer's packets decoded there came up to 1.2 s late). `onPacket(payload, startSample, capturedWall)` gets each packet in order. With an
// `analysisPort` (RecogniserWorker.port()), the worklet also posts a copy of every block, with its
// first sample's index, there: straight from the audio thread to the recogniser's worker.

const RATE = 16000;
const BLOCK = 320;

/** Wall-clock seconds to the microsecond (Date.now() has only milliseconds: probes would be rounded). */
export function wallNow() { return (performance.timeOrigin + performance.now()) / 1000; }

export class MicrophoneError extends Error {}

const CONSTRAINTS = { channelCount: 1, echoCancellation: false, noiseSuppression: false, autoGainControl: false };

async function openMicrophone(deviceId) {
  if (!navigator.mediaDevices || !navigator.mediaDevices.getUserMedia) throw new MicrophoneError("this page cannot use a microphone here (it needs https:// or localhost)");
  try {
    return await navigator.mediaDevices.getUserMedia({ audio: deviceId ? { ...CONSTRAINTS, deviceId: { exact: deviceId } } : CONSTRAINTS });
  } catch (e) {
    const why = e.name === "NotAllowedError" ? "permission to use the microphone was refused"
      : e.name === "NotFoundError" || e.name === "OverconstrainedError" ? "there is no such microphone" : `the microphone could not be opened (${e.name}: ${e.message})`;
    throw new MicrophoneError(why);
  }
}

export class Capture {
  constructor({ bitrate = 16000, onPacket, analysisPort = null, worker }) {
    this.bitrate = bitrate;
    this.worker = worker;
    this.onPacket = onPacket;
    this.analysisPort = analysisPort;
    this.captured = new Map(); // chunk timestamp (us) -> wall time of capture
    this.stats = { blocks: 0, packets: 0, encode_errors: 0, unstamped: 0 };
  }

  /** `deviceId`: a microphone from `enumerateDevices` (default: the browser's default one). */
  async start(deviceId = null) {
    this.stream = await openMicrophone(deviceId);
    this.ctx = new AudioContext({ sampleRate: RATE, latencyHint: "interactive" });
    await this.ctx.audioWorklet.addModule(new URL("./worklets/capture.js", import.meta.url));
    this.source = this.ctx.createMediaStreamSource(this.stream);
    const source = this.source;
    this.node = new AudioWorkletNode(this.ctx, "lipsynch-capture", { processorOptions: { blockSamples: BLOCK }, numberOfOutputs: 0 });
    if (this.analysisPort) this.node.port.postMessage({ type: "analysis", port: this.analysisPort }, [this.analysisPort]);
    source.connect(this.node);
    const config = { codec: "opus", sampleRate: RATE, numberOfChannels: 1, bitrate: this.bitrate, opus: { frameDuration: 20000, application: "voip" } };
    const error = (message) => { this.stats.encode_errors++; console.warn(`Opus encoder: ${message}`); };
    this.worker.addEventListener("message", ({ data: m }) => {
      if (m.encoded) this.encoded(m.encoded.payload, m.encoded.timestamp); else if (m.encodeError) error(m.encodeError);
    });
    this.worker.postMessage({ encoder: config });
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
    this.worker.postMessage({ encode: { samples, timestamp } }, [samples.buffer]);
  }

  encoded(payload, timestamp) {
    this.stats.packets++;
    const startSample = Math.round(timestamp * RATE / 1e6);
    let wall = this.captured.get(timestamp);
    if (wall === undefined) { this.stats.unstamped++; wall = wallNow(); }
    this.captured.delete(timestamp);
    this.onPacket(payload, startSample, wall);
  }

  /**
   * Capture from another microphone (null: the default) mid-call: the worklet, its sample count (the media
   * time) and the encoder stay; only the source before them changes.
   */
  async useDevice(deviceId) {
    const stream = await openMicrophone(deviceId);
    const source = this.ctx.createMediaStreamSource(stream);
    source.connect(this.node);
    this.release();
    this.stream = stream;
    this.source = source;
    this.track = stream.getAudioTracks()[0];
  }

  /** Let go of the microphone (after leaving the call): the browser's recording mark goes off. */
  release() {
    try { this.source?.disconnect(); } catch (e) { /* not connected */ }
    this.stream?.getTracks().forEach((t) => t.stop());
    this.source = null;
    this.stream = null;
  }

  /** The microphone in use: its `deviceId` as `enumerateDevices` lists it (null: none). */
  get deviceId() { return this.track && this.stream ? this.track.getSettings().deviceId ?? null : null; }

  /** Media time of the newest captured sample. */
  get mediaTime() { return this.ctx ? this.stats.blocks * BLOCK / RATE : 0; }

  stop() {
    try { this.node?.disconnect(); this.stream?.getTracks().forEach((t) => t.stop()); this.ctx?.close(); } catch (e) { /* closing anyway */ }
  }
}
