// The peer's Opus packets decoded in a worker of their own, and handed from here straight to the player
// worklet (a MessagePort to it): the page's main thread never holds the sound. WebCodecs on the main
// thread answers in tasks that Chromium runs after drawing: with the face drawn on SwiftShader its
// decoded packets came 95 ms (p50) to 1.2 s late, while the same packets decoded here came within 12 ms
// (p95); the jitter buffer took the late ones for network jitter and heard the call 0.5-2.5 s behind.
//
// In: {port, sampleRate} once (the worklet's port, the context's rate), then {seq, media_time, payload}.
// Out to the worklet: {seq, media_time, samples} at the context's rate. Out to the page: {decoded,
// decode_errors} now and then, and {error} when the decoder fails (it is made again).

let port = null;
let rate = 48000;
let decoder = null;
let pending = []; // packets in the decoder, in order (its output time stamps are its own)
const stats = { decoded: 0, decode_errors: 0 };

function makeDecoder() {
  const made = new AudioDecoder({
    output: decoded,
    error: (e) => {
      stats.decode_errors++;
      postMessage({ ...stats, error: e.message });
      pending = [];
      decoder = makeDecoder();
    },
  });
  made.configure({ codec: "opus", sampleRate: 16000, numberOfChannels: 1 });
  return made;
}

function decoded(data) {
  const pcm = new Float32Array(data.numberOfFrames);
  data.copyTo(pcm, { planeIndex: 0, format: "f32-planar" });
  const from = data.sampleRate;
  data.close();
  const packet = pending.shift();
  if (!packet) return;
  stats.decoded++;
  const samples = from === rate ? pcm : resample(pcm, from, rate);
  port.postMessage({ seq: packet.seq, media_time: packet.media_time, samples }, [samples.buffer]);
  if (stats.decoded % 50 === 0) postMessage({ ...stats });
}

function resample(pcm, from, to) {
  const n = Math.round(pcm.length * to / from);
  const out = new Float32Array(n);
  for (let i = 0; i < n; i++) {
    const x = i * from / to, k = Math.floor(x), f = x - k;
    out[i] = (pcm[k] ?? 0) * (1 - f) + (pcm[k + 1] ?? pcm[k] ?? 0) * f;
  }
  return out;
}

onmessage = (e) => {
  const m = e.data;
  if (m.port) { port = m.port; rate = m.sampleRate; decoder = makeDecoder(); return; }
  try {
    decoder.decode(new EncodedAudioChunk({ type: "key", timestamp: Math.round(m.media_time * 1e6), data: m.payload }));
    pending.push({ seq: m.seq, media_time: m.media_time });
  } catch (err) {
    stats.decode_errors++;
    postMessage({ ...stats });
  }
};
