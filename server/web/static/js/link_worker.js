// The link to the relay (js/link.js) and the peer's Opus decoder in a worker: the sound goes from the
// socket to the player worklet past the page's main thread, which drawing keeps busy (on SwiftShader its
// WebCodecs answered 95 ms to 1.2 s late, here 12 ms at p95; its own delays were taken for jitter).
// The microphone's Opus encoder is here too, for the same reason ({encoder: config}, {encode: {samples,
// timestamp}} -> {encoded: {payload, timestamp}}, js/capture.js).
// In: {player, sampleRate}, {open}, {send}, {call, args, id}, a packet. Out: {message} (audio without its
// payload), {state}, {reconnected}, {done, error}, with {figures}; {decoded, decode_errors}.

import { Link } from "./link.js";
import { configure } from "./wire.js";

let link = null, player = null, rate = 48000, decoder = null, encoder = null, encoderRate = 16000;
let pending = []; // packets in the decoder, in order (its output time stamps are its own)
const stats = { decoded: 0, decode_errors: 0 };
const figures = () => ({ welcome: link.welcome, reconnects: link.reconnects, lastClose: link.lastClose ?? null, connected: link.connected });

function makeDecoder() {
  const made = new AudioDecoder({
    output: decoded,
    error: (e) => { stats.decode_errors++; postMessage({ ...stats, error: e.message }); pending = []; decoder = makeDecoder(); },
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
  player.postMessage({ seq: packet.seq, media_time: packet.media_time, samples }, [samples.buffer]);
  if (stats.decoded % 50 === 0) postMessage({ ...stats });
}

function resample(pcm, from, to) {
  const out = new Float32Array(Math.round(pcm.length * to / from));
  for (let i = 0; i < out.length; i++) {
    const x = i * from / to, k = Math.floor(x), f = x - k;
    out[i] = (pcm[k] ?? 0) * (1 - f) + (pcm[k + 1] ?? pcm[k] ?? 0) * f;
  }
  return out;
}

function decode(m) {
  try {
    decoder.decode(new EncodedAudioChunk({ type: "key", timestamp: Math.round(m.media_time * 1e6), data: m.payload }));
    pending.push({ seq: m.seq, media_time: m.media_time });
  } catch (err) {
    stats.decode_errors++;
    postMessage({ ...stats });
  }
}

function open({ url, hello, inventory }) {
  configure(inventory); // the model's names, which the wire needs (js/wire.js)
  link = new Link(url, hello, {
    onMessage: (msg) => {
      if (msg.type === "audio") { decode(msg); msg = { type: "audio", seq: msg.seq, media_time: msg.media_time }; }
      postMessage({ message: msg });
    },
    onState: (...state) => postMessage({ state, figures: figures() }),
    onReconnected: () => postMessage({ reconnected: true, figures: figures() }),
  });
}

function makeEncoder(config) {
  encoder = new AudioEncoder({
    output: (chunk) => {
      const payload = new Uint8Array(chunk.byteLength);
      chunk.copyTo(payload);
      postMessage({ encoded: { payload, timestamp: chunk.timestamp } }, [payload.buffer]);
    },
    error: (e) => postMessage({ encodeError: e.message }),
  });
  encoder.configure(config);
}

onmessage = async ({ data: m }) => {
  if (m.encode) {
    const { samples, timestamp } = m.encode;
    encoder.encode(new AudioData({ format: "f32", sampleRate: encoderRate, numberOfFrames: samples.length, numberOfChannels: 1, timestamp, data: samples }));
  } else if (m.encoder) { makeEncoder(m.encoder); encoderRate = m.encoder.sampleRate; } else if (m.player) { player = m.player; rate = m.sampleRate; decoder = makeDecoder(); } else if (m.open) open(m.open);
  else if (m.send) link.send(m.send);
  else if (m.call) {
    let error = null;
    try { await link[m.call](...m.args); } catch (err) { error = err.message; }
    postMessage({ done: m.id, error, figures: figures() });
  } else decode(m);
};
