// A recording of what the page shows and plays, for checking its lip sync from pixels and samples
// outside the page: the face canvas's frames, one each time the face is drawn (`drawn()`, in the task
// that drew it: `requestFrame`), and the sound after the jitter buffer (the player worklet's output, tapped into a
// MediaStreamAudioDestinationNode beside the speaker), muxed by MediaRecorder as WebM (VP8 + Opus).
// `SyncPattern` is the known case the recording is checked against: tone bursts and an open mouth
// at the same instants of the audio clock the call's frames are posed on.

const TYPES = ["video/webm;codecs=vp8,opus", "video/webm;codecs=vp9,opus", "video/webm"];

export class PageRecorder {
  /** `sources`: audio nodes whose output is recorded (they stay connected to the speaker too). */
  constructor(canvas, ctx, sources) {
    this.canvas = canvas;
    this.ctx = ctx;
    this.sources = sources;
    this.recorder = null;
  }

  start() {
    this.tap = this.ctx.createMediaStreamDestination();
    for (const source of this.sources) source.connect(this.tap);
    this.video = this.canvas.captureStream(0); // a frame when asked (drawn()), not a cleared one after a resize
    const stream = new MediaStream([...this.video.getVideoTracks(), ...this.tap.stream.getAudioTracks()]);
    this.type = TYPES.find((t) => MediaRecorder.isTypeSupported(t));
    if (!this.type) throw new Error("MediaRecorder cannot write WebM here");
    this.chunks = [];
    this.frames = [];
    // A high video rate: the mouth is read from pixels, which coarse VP8 blocks would smear.
    this.recorder = new MediaRecorder(stream, { mimeType: this.type, videoBitsPerSecond: 4e6, audioBitsPerSecond: 96000 });
    this.recorder.ondataavailable = (e) => { if (e.data.size) this.chunks.push(e.data); };
    this.recorder.start(500);
  }

  /**
   * The face was just drawn (in this task): a frame; [`at` (speaker clock), jaw `opening`] to `frames`.
   * Captured so, on SwiftShader and llvmpipe its frames are within 7 ms of the page's log; a copy into a
   * 2D canvas of one size was 35-50 ms late on SwiftShader, and the canvas captured on its own gave a
   * cleared (black) frame at each resize, which the mouth measure read as a 31-49 px opening.
   */
  drawn(at, opening) {
    if (!this.recorder) return;
    this.frames.push([at, opening]);
    this.video.getVideoTracks()[0].requestFrame();
  }

  /** Connect one more source (a test pattern) to the recording. */
  add(source) { source.connect(this.tap); this.sources.push(source); }

  /** Stop; the WebM as a Blob. */
  async stop() {
    const stopped = new Promise((resolve) => { this.recorder.onstop = resolve; });
    this.recorder.stop();
    await stopped;
    for (const source of this.sources) { try { source.disconnect(this.tap); } catch { /* already gone */ } }
    for (const track of this.video.getTracks()) track.stop();
    this.recorder = null;
    return new Blob(this.chunks, { type: this.type });
  }
}

export async function blobBase64(blob) {
  const bytes = new Uint8Array(await blob.arrayBuffer());
  let text = "";
  for (let i = 0; i < bytes.length; i += 0x8000) text += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
  return btoa(text);
}

/** Burst and gap lengths (s) of the pattern: uneven, so a lag of a period cannot fit as well. */
const BURSTS = [0.2, 0.33, 0.15, 0.27, 0.4, 0.18, 0.24];
const GAPS = [0.25, 0.17, 0.36, 0.22, 0.3, 0.19];

/**
 * Tone bursts on the audio clock, with the mouth open for exactly the instants they are heard:
 * a recording of a page in sync shows the mouth open with the tone.
 */
export class SyncPattern {
  constructor(ctx, { lead = 0.3, tone = 440 } = {}) {
    this.ctx = ctx;
    this.spans = [];
    let t = 0.1;
    for (let i = 0; i < BURSTS.length; i++) {
      this.spans.push([t, t + BURSTS[i]]);
      t += BURSTS[i] + (GAPS[i] ?? 0);
    }
    this.duration = t + 0.2;
    const rate = ctx.sampleRate;
    const buffer = ctx.createBuffer(1, Math.ceil(this.duration * rate), rate);
    const data = buffer.getChannelData(0);
    const ramp = 0.003 * rate;
    for (const [a, b] of this.spans) {
      const i0 = Math.round(a * rate), i1 = Math.round(b * rate);
      for (let i = i0; i < i1; i++) {
        const edge = Math.min(1, (i - i0) / ramp, (i1 - i) / ramp);
        data[i] = 0.4 * edge * Math.sin((2 * Math.PI * tone * (i - i0)) / rate);
      }
    }
    this.source = ctx.createBufferSource();
    this.source.buffer = buffer;
    this.source.connect(ctx.destination);
    this.start = ctx.currentTime + lead; // context time of the pattern's first sample
    this.source.start(this.start);
  }

  /** Whether the tone is heard at context time `t` (the speaker's clock, `AudioOut.now()`). */
  on(t) {
    const x = t - this.start;
    return this.spans.some(([a, b]) => x >= a && x < b);
  }

  done(t) { return t > this.start + this.duration; }
}
