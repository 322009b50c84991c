// The page's recogniser in a Worker of its own: the capture worklet posts its 20 ms blocks ({samples,
// start}: floats in [-1, 1] and the index of the first sample) on a MessagePort straight to here, so
// neither the audio thread nor the page's main thread pays for the analysis; the FU events go back to
// the main thread, which sends them (recogniser.js, RecogniserWorker). The samples are analysed as
// 16-bit integers, as a Python sender's microphone gives them, so the Python recogniser can be run on
// exactly what the page analysed: asked to (`keep_seconds`), the worker keeps the first seconds of it.

import { NetAnalyzer, RecogniserModel } from "./recogniser.js";

const STATS_EVERY = 25; // blocks: half a second

let analyzer = null;
let kept = null; // Int16Array: the first samples analysed, when asked to keep them
let busy = 0;
let blocks = 0;

function report() {
  const media = analyzer.now;
  postMessage({ type: "stats", stats: { frames: analyzer.features.frames, media_s: media, busy_ms: Math.round(busy * 10) / 10,
    rtf: media > 0 ? Math.round(1e4 * busy / 1000 / media) / 1e4 : null, blocks } });
}

/** Floats in [-1, 1] to 16-bit samples (x 32768, rounded, clipped). */
function pcm16(samples) {
  if (samples instanceof Int16Array) return samples;
  const out = new Int16Array(samples.length);
  for (let i = 0; i < samples.length; i++) out[i] = Math.max(-32768, Math.min(32767, Math.round(samples[i] * 32768)));
  return out;
}

function block({ samples, start }) {
  if (analyzer === null) return;
  const t0 = performance.now();
  let events;
  try {
    const pcm = pcm16(samples);
    if (kept !== null && start < kept.length) kept.set(pcm.subarray(0, kept.length - start), start);
    events = analyzer.feed(pcm, start);
  } catch (e) {
    postMessage({ type: "error", message: `the recogniser stopped: ${e.message}` });
    analyzer = null;
    return;
  }
  busy += performance.now() - t0;
  blocks++;
  if (events.length) postMessage({ type: "events", events, now: analyzer.now });
  if (blocks % STATS_EVERY === 0) report();
}

self.onmessage = (e) => {
  const m = e.data;
  if (m.type === "model") {
    try {
      const t0 = performance.now();
      analyzer = new NetAnalyzer(new RecogniserModel(m.description, m.floats));
      if (m.keep_seconds > 0) kept = new Int16Array(Math.round(m.keep_seconds * analyzer.model.features.rate));
      const { net } = analyzer.model;
      postMessage({ type: "ready", classes: net.classes.length, channels: net.channels, layers: net.dilations.length + 2,
        latency_ms: Math.round(1000 * (analyzer.latencyFrames + 1) * analyzer.frameS), build_ms: Math.round(performance.now() - t0) });
    } catch (err) {
      postMessage({ type: "error", message: `the recogniser cannot start: ${err.message}` });
    }
  } else if (m.type === "port") {
    m.port.onmessage = (ev) => block(ev.data);
  } else if (m.type === "block") {
    block(m);
  } else if (m.type === "kept") {
    const samples = kept === null ? new Int16Array(0) : kept.slice(0, Math.min(kept.length, analyzer ? analyzer.fed : 0));
    postMessage({ type: "kept", samples }, [samples.buffer]);
  }
};
