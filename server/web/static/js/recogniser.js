// The trained recogniser in the page: the Python `NetAnalyzer` (client/analysis/net_analyzer.py) ported
// part for part, on the weights `python -m lipsynch.client.training.web_model` exports to ../recogniser/.
//
// - `LogMelStream`: log-mel frames of 10 ms (features.py): a 25 ms Hann window ending at the hop's end,
//   a 512-point FFT (radix 2, below), 40 HTK-mel bands, the natural log of their power plus a floor;
//   computed in double precision and rounded to float32, as numpy's float64 and then `.astype(float32)`.
// - `NetStream`: the causal TCN (phone_net.py), one frame at a time, each layer keeping its last
//   (kernel - 1) * dilation inputs; every array numpy holds in float32 rounded to float32 where numpy
//   rounds it. Dot products run in WebAssembly SIMD, four float32 lanes (simd_dot.js), where the
//   engine has it, else in plain JS in double precision; either stays within 1e-4 of numpy.
// - `FixedLagDecoder`: the Viterbi loop over FU states with its fixed-lag traceback (fu_decoder.py), in
//   double precision as numpy's.
// - `NetAnalyzer`: audio blocks with their first sample's index in, FU events ({fu, start, end, seq,
//   revision, emitted_at}, media seconds) out, numbered and timed as the Python one's.
//
// Plain ES module with no DOM: the page runs it in a Worker (recogniser_worker.js, through
// `RecogniserWorker` below) and the tests in Node. Every size comes from the export's description.

import { SimdArena, simdAvailable } from "./simd_dot.js";

export class RecogniserError extends Error {}

export const FORMAT = "lipsynch-web-recogniser";
export const VERSION = 1;
const fround = Math.fround;

/** Python's round(x, 6) for the media times the analysis makes (multiples of 10 ms). */
const round6 = (x) => Math.round(x * 1e6) / 1e6;

// -- the export ----------------------------------------------------------------------------------------

async function inflate(bytes) {
  if (typeof DecompressionStream !== "function") throw new RecogniserError("DecompressionStream is not available: the recogniser's weights cannot be unpacked");
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

/** The float32 arrays of weights.bin (zlib over byte planes) as one Float32Array. */
export async function decodeWeights(description, compressed) {
  if (!description || description.format !== FORMAT) throw new RecogniserError(`not a ${FORMAT} description`);
  if (description.version !== VERSION) throw new RecogniserError(`version ${description.version} of the recogniser's export; this page reads version ${VERSION}`);
  const count = description.binary.floats;
  let planes;
  try {
    planes = await inflate(compressed);
  } catch (e) {
    if (e instanceof RecogniserError) throw e;
    throw new RecogniserError(`the recogniser's weights cannot be unpacked (${e.message}): weights.bin is damaged or cut short`);
  }
  if (planes.length !== 4 * count) throw new RecogniserError(`the recogniser's weights hold ${planes.length} bytes, expected ${4 * count}`);
  const bytes = new Uint8Array(4 * count);
  for (let p = 0; p < 4; p++) {
    const base = p * count;
    for (let i = 0; i < count; i++) bytes[4 * i + p] = planes[base + i];
  }
  if (new Uint8Array(new Uint16Array([1]).buffer)[0] !== 1) {
    const view = new DataView(bytes.buffer);
    const out = new Float32Array(count);
    for (let i = 0; i < count; i++) out[i] = view.getFloat32(4 * i, true);
    return out;
  }
  return new Float32Array(bytes.buffer);
}

/** {description, floats} from the relay: `base` is the folder of recogniser.json and weights.bin. */
export async function fetchRecogniser(base, fetchFn = fetch) {
  const url = new URL("recogniser.json", base);
  const answer = await fetchFn(url);
  if (!answer.ok) throw new RecogniserError(`the recogniser did not load: ${url} answered ${answer.status}`);
  const description = await answer.json();
  const binUrl = new URL(description.binary.file, base);
  const bin = await fetchFn(binUrl);
  if (!bin.ok) throw new RecogniserError(`the recogniser did not load: ${binUrl} answered ${bin.status}`);
  const floats = await decodeWeights(description, new Uint8Array(await bin.arrayBuffer()));
  return { description, floats };
}

/** The shapes phone_net.load checks, from the description's net entry. */
function expectedShapes(net) {
  const c = net.channels, k = net.classes.length, kernel = net.kernel;
  const shapes = { mean: [net.bands], std: [net.bands], log_prior: [k], in_w: [kernel, net.bands, c], in_b: [c], out_w: [c, k], out_b: [k] };
  net.dilations.forEach((_, i) => {
    shapes[`b${i}_w`] = [kernel, c, c];
    shapes[`b${i}_b`] = [c];
    shapes[`b${i}_pw`] = [c, c];
    shapes[`b${i}_pb`] = [c];
  });
  return shapes;
}

/** The export, checked: its net, features, decoder settings, FUs and arrays by name. */
export class RecogniserModel {
  constructor(description, floats) {
    const net = description.net;
    if (!net || !Array.isArray(net.classes) || !net.classes.length || !(net.channels >= 1) || !(net.lookahead >= 0)
      || !Array.isArray(net.dilations) || net.dilations.some((d) => !(d >= 1))) throw new RecogniserError("the recogniser's description has an impossible network");
    if (description.fus.length !== net.classes.length) throw new RecogniserError("the recogniser's description names an FU for each class, and does not");
    this.description = description;
    this.net = net;
    this.features = description.features;
    this.settings = { ...description.decoder };
    this.fus = description.fus;
    this.closure = description.closure;
    this.rest = description.rest;
    this.arrays = {};
    const expected = expectedShapes(net);
    for (const spec of description.binary.arrays) {
      const size = spec.shape.reduce((a, b) => a * b, 1);
      if (spec.offset < 0 || spec.offset + size > floats.length) throw new RecogniserError(`the recogniser's array ${spec.name} lies outside its weights`);
      this.arrays[spec.name] = floats.subarray(spec.offset, spec.offset + size);
      const want = expected[spec.name];
      if (want && want.join() !== spec.shape.join()) throw new RecogniserError(`the recogniser's ${spec.name} has shape ${spec.shape}, expected ${want}`);
    }
    const missing = Object.keys(expected).filter((name) => !(name in this.arrays));
    if (missing.length) throw new RecogniserError(`the recogniser's weights lack ${missing.join(", ")}`);
    for (const name of Object.keys(expected)) if (!this.arrays[name].every(Number.isFinite)) throw new RecogniserError(`the recogniser's ${name} is not finite numbers`);
  }

  get frameSeconds() { return this.features.hop / this.features.rate; }
}

// -- features ------------------------------------------------------------------------------------------

/** In-place iterative radix-2 FFT of (re, im), length a power of two; `cos`/`sin` tables of n/2. */
function fft(re, im, cos, sin) {
  const n = re.length;
  for (let i = 1, j = 0; i < n; i++) {
    let bit = n >> 1;
    for (; j & bit; bit >>= 1) j ^= bit;
    j ^= bit;
    if (i < j) {
      let t = re[i]; re[i] = re[j]; re[j] = t;
      t = im[i]; im[i] = im[j]; im[j] = t;
    }
  }
  for (let size = 2; size <= n; size <<= 1) {
    const half = size >> 1, step = n / size;
    for (let start = 0; start < n; start += size) {
      for (let k = 0; k < half; k++) {
        const c = cos[k * step], s = sin[k * step];
        const a = start + k, b = a + half;
        const tr = re[b] * c + im[b] * s;
        const ti = im[b] * c - re[b] * s;
        re[b] = re[a] - tr; im[b] = im[a] - ti;
        re[a] += tr; im[a] += ti;
      }
    }
  }
}

const melOf = (hz) => 2595.0 * Math.log10(1.0 + hz / 700.0);
const hzOf = (mel) => 700.0 * (10.0 ** (mel / 2595.0) - 1.0);

/** The constants of one feature configuration: window, FFT tables, the mel filters' non-zero runs. */
export class MelBank {
  constructor(f) {
    this.f = f;
    const { window: w, fft: n, bands, rate } = f;
    if (n & (n - 1)) throw new RecogniserError(`the FFT size ${n} is not a power of two`);
    // np.hanning(w + 2)[1:-1]: 0.5 + 0.5 cos(pi k / (M - 1)) for k = 1 - M, 3 - M, ..., M - 1
    const m = w + 2;
    this.window = new Float64Array(w);
    for (let i = 0; i < w; i++) this.window[i] = 0.5 + 0.5 * Math.cos(Math.PI * (1 - m + 2 * (i + 1)) / (m - 1));
    this.cos = new Float64Array(n / 2);
    this.sin = new Float64Array(n / 2);
    for (let k = 0; k < n / 2; k++) { this.cos[k] = Math.cos(2 * Math.PI * k / n); this.sin[k] = Math.sin(2 * Math.PI * k / n); }
    // np.linspace(mel(low), mel(high), bands + 2): k * step + start, the last one the stop itself
    const lo = melOf(f.low_hz), hi = melOf(f.high_hz), step = (hi - lo) / (bands + 1);
    const edges = [];
    for (let k = 0; k < bands + 2; k++) edges.push(hzOf(k === bands + 1 ? hi : k * step + lo));
    const bins = n / 2 + 1;
    this.filters = [];
    for (let b = 0; b < bands; b++) {
      const [l, mid, h] = [edges[b], edges[b + 1], edges[b + 2]];
      const weights = new Float64Array(bins);
      let first = -1, last = -1;
      for (let k = 0; k < bins; k++) {
        const hz = k * rate / n;
        const v = Math.max(0.0, Math.min((hz - l) / (mid - l), (h - hz) / (h - mid)));
        weights[k] = v;
        if (v !== 0) { if (first < 0) first = k; last = k; }
      }
      this.filters.push({ first, weights: first < 0 ? new Float64Array(0) : weights.slice(first, last + 1) });
    }
    this.re = new Float64Array(n);
    this.im = new Float64Array(n);
    this.power = new Float64Array(bins);
  }

  /** One frame: `samples` (the window's `window` samples, in [-1, 1]) to `out` (Float32Array of bands). */
  frame(samples, out) {
    const { re, im, power, window: win } = this;
    const w = win.length;
    for (let i = 0; i < w; i++) re[i] = samples[i] * win[i];
    re.fill(0, w);
    im.fill(0);
    fft(re, im, this.cos, this.sin);
    for (let k = 0; k < power.length; k++) power[k] = (re[k] * re[k] + im[k] * im[k]) / w;
    for (let b = 0; b < this.filters.length; b++) {
      const { first, weights } = this.filters[b];
      let sum = 0;
      for (let k = 0; k < weights.length; k++) sum += power[first + k] * weights[k];
      out[b] = fround(Math.log(sum + this.f.floor));
    }
  }
}

/** Samples in blocks of any size (Int16Array: /32768, as numpy's; else floats in [-1, 1]); frames out. */
export class LogMelStream {
  constructor(bank) {
    this.bank = bank;
    const { window: w, hop } = bank.f;
    this.buffer = new Float64Array(w); // the newest window: w - hop samples of history, then the hop
    this.fill = w - hop;
    this.frames = 0;
  }

  /** The Float32Array(bands) frames that became complete. */
  feed(samples) {
    const { window: w, hop, bands } = this.bank.f;
    const scale = samples instanceof Int16Array ? 1 / 32768 : 1;
    const out = [];
    for (let i = 0; i < samples.length; i++) {
      this.buffer[this.fill++] = samples[i] * scale;
      if (this.fill === w) {
        const frame = new Float32Array(bands);
        this.bank.frame(this.buffer, frame);
        out.push(frame);
        this.buffer.copyWithin(0, hop);
        this.fill = w - hop;
        this.frames++;
      }
    }
    return out;
  }
}

// -- the network ---------------------------------------------------------------------------------------

/** y[o] = fround(sum_i x[xa + i] * w[o n + i]) for o < m, in plain JS (double-precision sums). */
function matvec(x, xa, w, y, n, m) {
  for (let o = 0; o < m; o++) y[o] = dot(x, xa, w, o * n, n);
}

/** Where the network's weights and inputs live: plain Float32Arrays and the JS `matvec`. */
const PLAIN_ARENA = { alloc: (n) => new Float32Array(n), matvec };

/** Floats a `SimdArena` needs for the network: every weight, each layer's ring, three vectors. */
function arenaFloats(model) {
  const { net, arrays } = model;
  const span = (d) => ((net.kernel - 1) * d + 1) * net.channels;
  let floats = Object.values(arrays).reduce((sum, array) => sum + array.length + 4, 0);
  floats += (net.kernel * net.bands) + net.dilations.reduce((sum, d) => sum + span(d) + 4, 0);
  floats += (net.dilations.length + 1) * (net.kernel * net.channels + 4) + net.classes.length + net.channels;
  return floats + 3 * net.channels + net.bands + 64;
}

/** (rows, cols) row-major to (cols, rows): each output's weights contiguous, for dot products. */
function transpose(w, rows, cols, into = new Float32Array(rows * cols), at = 0) {
  for (let r = 0; r < rows; r++) for (let c = 0; c < cols; c++) into[at + c * rows + r] = w[r * cols + c];
  return into;
}

/** sum_i x[xa + i] * w[wa + i] over n, in double precision (four partial sums, then added in order). */
function dot(x, xa, w, wa, n) {
  let s0 = 0, s1 = 0, s2 = 0, s3 = 0, i = 0;
  for (; i + 3 < n; i += 4) {
    s0 += x[xa + i] * w[wa + i];
    s1 += x[xa + i + 1] * w[wa + i + 1];
    s2 += x[xa + i + 2] * w[wa + i + 2];
    s3 += x[xa + i + 3] * w[wa + i + 3];
  }
  for (; i < n; i++) s0 += x[xa + i] * w[wa + i];
  return (s0 + s1) + (s2 + s3);
}

/** One causal convolution (kernel K, dilation d) with its inputs' ring of the last (K - 1) d + 1 frames. */
class CausalConv {
  constructor(w, b, inputs, outputs, kernel, dilation, arena = PLAIN_ARENA) {
    Object.assign(this, { b, inputs, outputs, kernel, dilation, matvec: arena.matvec });
    // w[j] transposed: (outputs, inputs) for each tap j, each tap an array of its own
    this.wt = Array.from({ length: kernel }, (_, j) => transpose(w.subarray(j * inputs * outputs, (j + 1) * inputs * outputs), inputs, outputs, arena.alloc(inputs * outputs)));
    this.taps = Array.from({ length: kernel }, () => arena.alloc(outputs)); // each tap's product
    this.slots = (kernel - 1) * dilation + 1;
    this.ring = arena.alloc(this.slots * inputs); // zeros: the stream's start, as phone_net's
    this.t = 0;
  }

  /** y = b + sum_j x[t - j d] @ w[j], each tap's product rounded to float32 and added in float32 as numpy's. */
  step(x, y) {
    const { wt, taps, inputs: cin, outputs: cout, ring, slots, kernel, matvec } = this;
    ring.set(x, (this.t % slots) * cin);
    for (let j = 0; j < kernel; j++) matvec(ring, ((this.t - j * this.dilation) % slots + slots) % slots * cin, wt[j], taps[j], cin, cout);
    for (let o = 0; o < cout; o++) {
      let v = this.b[o];
      for (let j = 0; j < kernel; j++) v = fround(v + taps[j][o]);
      y[o] = v;
    }
    this.t++;
  }
}

/** Frames in, one row of log-posteriors out per frame (row t is about frame t - lookahead). */
export class NetStream {
  /** `simd`: false keeps to plain JS even where WebAssembly SIMD runs (tests compare the two). */
  constructor(model, { simd = true } = {}) {
    const { net, arrays: a } = model;
    const c = net.channels, k = net.classes.length, kernel = net.kernel;
    const arena = simd && net.bands % 4 === 0 && c % 4 === 0 && simdAvailable() ? new SimdArena(arenaFloats(model)) : PLAIN_ARENA;
    this.model = model;
    this.simd = arena !== PLAIN_ARENA;
    this.matvec = arena.matvec;
    this.mean = a.mean; this.std = a.std;
    this.input = new CausalConv(a.in_w, a.in_b, net.bands, c, kernel, 1, arena);
    this.blocks = net.dilations.map((d, i) => ({
      conv: new CausalConv(a[`b${i}_w`], a[`b${i}_b`], c, c, kernel, d, arena),
      pwt: transpose(a[`b${i}_pw`], c, c, arena.alloc(c * c)), pb: a[`b${i}_pb`],
    }));
    this.outWt = transpose(a.out_w, c, k, arena.alloc(c * k)); this.outB = a.out_b;
    this.channels = c; this.classes = k;
    this.x = arena.alloc(c);
    this.h = arena.alloc(c);
    this.proj = arena.alloc(c); // a block's 1x1 projection
    this.logits = arena.alloc(k);
    this.feat = arena.alloc(net.bands);
    this.frames = 0;
  }

  /** One frame (Float32Array of bands) to its row of log-posteriors (a new Float32Array). */
  step(frame) {
    const { x, h, proj, logits, feat, channels: c, classes: k, matvec } = this;
    for (let i = 0; i < feat.length; i++) feat[i] = fround(fround(frame[i] - this.mean[i]) / this.std[i]);
    this.input.step(feat, x);
    for (let o = 0; o < c; o++) if (!(x[o] > 0)) x[o] = 0;
    for (const { conv, pwt, pb } of this.blocks) {
      conv.step(x, h);
      for (let o = 0; o < c; o++) if (!(h[o] > 0)) h[o] = 0;
      matvec(h, 0, pwt, proj, c, c);
      for (let o = 0; o < c; o++) x[o] = fround(fround(x[o] + proj[o]) + pb[o]);
    }
    for (let o = 0; o < c; o++) h[o] = x[o] > 0 ? x[o] : 0;
    const out = new Float32Array(k);
    let top = -Infinity;
    matvec(h, 0, this.outWt, logits, c, k);
    for (let j = 0; j < k; j++) { out[j] = fround(logits[j] + this.outB[j]); if (out[j] > top) top = out[j]; }
    let sum = 0;
    for (let j = 0; j < k; j++) { out[j] = fround(out[j] - top); sum += fround(Math.exp(out[j])); }
    const log = fround(Math.log(fround(sum)));
    for (let j = 0; j < k; j++) out[j] = fround(out[j] - log);
    this.frames++;
    return out;
  }
}

// -- the decoder ---------------------------------------------------------------------------------------

function argmax(values) {
  let best = 0;
  for (let i = 1; i < values.length; i++) if (values[i] > values[best]) best = i;
  return best;
}

/** Rows of log-posteriors in; the FU decided for each frame `lag` frames back out (fu_decoder.py). */
export class FixedLagDecoder {
  constructor(model, settings = model.settings) {
    this.settings = settings;
    const fus = model.fus;
    const closed = new Set(model.closure.fus);
    const closure = model.closure.state;
    const states = [];
    this.member = fus.map((fu) => {
      const name = closed.has(fu) ? closure : fu;
      if (!states.includes(name)) states.push(name);
      return states.indexOf(name);
    });
    this.states = states;
    this.closureState = states.indexOf(closure);
    this.closurePhones = [];
    fus.forEach((fu, i) => { if (closed.has(fu)) this.closurePhones.push(i); });
    this.closureFus = this.closurePhones.map((i) => fus[i]);
    const prior = new Float64Array(states.length);
    model.arrays.log_prior.forEach((v, i) => { prior[this.member[i]] += Math.exp(v); });
    this.bias = Float64Array.from(prior, (p) => -settings.prior_weight * Math.log(Math.max(p, 1e-6)));
    this.bias[this.closureState] += settings.closure_bonus;
    // With pose_weight: each state pays for its expected distance from the phones' mouths (classes, states).
    this.distance = null;
    if (settings.pose_weight) {
      const d = model.description.pose_distances;
      if (!d || d.states.join() !== states.join()) throw new RecogniserError("the recogniser's pose distances do not match its decoder's states");
      this.distance = d.values;
    }
    this.score = null;
    this.backs = []; // back-pointers of the newest max(1, lag) frames
    this.picks = []; // the likeliest closure FU of the newest lag + 1 frames
    this.frames = 0;
    this.decided = 0;
  }

  emission(row) {
    const sums = new Float64Array(this.states.length);
    for (let i = 0; i < row.length; i++) sums[this.member[i]] += Math.exp(row[i]);
    const e = Float64Array.from(sums, (s, i) => Math.log(Math.max(s, 1e-12)) + this.bias[i]);
    if (this.distance !== null) {
      const w = this.settings.pose_weight;
      for (let s = 0; s < e.length; s++) {
        let expected = 0;
        for (let c = 0; c < row.length; c++) expected += Math.exp(row[c]) * this.distance[c][s];
        e[s] -= w * expected;
      }
    }
    return e;
  }

  /** The FUs of the frames that became decided (one row in, at most one FU out). */
  feed(row) {
    const { switch_penalty: pen, lag } = this.settings;
    const e = this.emission(row);
    const n = e.length;
    let score, back;
    if (this.score === null) {
      score = e;
      back = Int32Array.from({ length: n }, (_, i) => i);
    } else {
      const best = argmax(this.score);
      const sw = this.score[best] - pen;
      score = new Float64Array(n);
      back = new Int32Array(n);
      for (let s = 0; s < n; s++) {
        const stay = this.score[s] >= sw;
        score[s] = (stay ? this.score[s] : sw) + e[s];
        back[s] = stay ? s : best;
      }
    }
    const top = score[argmax(score)];
    this.score = Float64Array.from(score, (v) => v - top);
    this.backs.push(back);
    if (this.backs.length > Math.max(1, lag)) this.backs.shift();
    let pick = this.closurePhones[0];
    for (const i of this.closurePhones) if (row[i] > row[pick]) pick = i;
    this.picks.push(this.closureFus[this.closurePhones.indexOf(pick)]);
    if (this.picks.length > lag + 1) this.picks.shift();
    this.frames++;
    if (this.frames > lag) {
      this.decided++;
      return [this.trace(lag)];
    }
    return [];
  }

  /** Decide the frames still waiting (the best path's last frames). */
  finish() {
    const out = [];
    for (let f = this.decided; f < this.frames; f++) out.push(this.trace(this.frames - 1 - f));
    this.decided = this.frames;
    return out;
  }

  trace(steps) {
    let state = argmax(this.score);
    for (let k = 0; k < steps; k++) state = this.backs[this.backs.length - 1 - k][state];
    const name = this.states[state];
    return state === this.closureState ? this.picks[this.picks.length - 1 - steps] : name;
  }
}

// -- the analysis --------------------------------------------------------------------------------------

/** Audio blocks in order, FU events out, as net_analyzer.NetAnalyzer: never a revision, the last FU's end at finish. */
export class NetAnalyzer {
  constructor(model, settings = model.settings, { simd = true } = {}) {
    this.model = model;
    this.settings = settings;
    this.bank = new MelBank(model.features);
    this.features = new LogMelStream(this.bank);
    this.stream = new NetStream(model, { simd });
    this.decoder = new FixedLagDecoder(model, settings);
    this.closed = new Set(model.closure.fus);
    this.frameS = model.frameSeconds;
    this.fed = 0;
    this.outputs = 0;
    this.seq = 0;
    this.current = null;
    this.currentStart = 0;
    this.finished = false;
    this.logp = null; // set to an array to keep every row of log-posteriors (the tests read them)
  }

  /** Frames between an FU's first frame and its emission, beyond its own frame. */
  get latencyFrames() { return this.model.net.lookahead + this.settings.lag; }

  /** Media time of the newest analysed sample. */
  get now() { return this.features.frames * this.frameS; }

  /** A block of samples (Int16Array or floats in [-1, 1]) whose first is sample `startSample`. */
  feed(samples, startSample) {
    if (this.finished) throw new RecogniserError("the analysis has finished; start a new analyzer");
    if (startSample < this.fed) throw new RecogniserError(`audio block at sample ${startSample} overlaps what was analysed (up to ${this.fed})`);
    const end = startSample + samples.length;
    if (startSample > this.fed) { // dropped audio: silence keeps media time right
      const gap = startSample - this.fed;
      const joined = new Float64Array(gap + samples.length);
      const scale = samples instanceof Int16Array ? 1 / 32768 : 1;
      for (let i = 0; i < samples.length; i++) joined[gap + i] = samples[i] * scale;
      samples = joined;
    }
    this.fed = end;
    return this.frames(this.features.feed(samples));
  }

  frames(frames, endFrames = null) {
    const decided = [];
    for (const frame of frames) {
      const row = this.stream.step(frame);
      if (this.logp) this.logp.push(row);
      if (this.outputs++ < this.model.net.lookahead) continue; // a row about a frame before the start
      decided.push(...this.decoder.feed(row));
    }
    return this.emit(decided, endFrames);
  }

  /** New FUs for the decided frames, emitted now (or, when flushing, at the stream's end). */
  emit(decided, endFrames = null) {
    const events = [];
    const first = this.decoder.decided - decided.length;
    const now = round6(endFrames === null ? this.now : endFrames * this.frameS);
    decided.forEach((fu, i) => {
      const same = fu === this.current || (this.closed.has(fu) && this.closed.has(this.current));
      if (same) return;
      const start = round6((first + i) * this.frameS);
      this.current = fu;
      this.currentStart = start;
      events.push({ fu, start, end: null, seq: this.seq, revision: 0, emitted_at: now });
      this.seq++;
    });
    return events;
  }

  /** The end of the stream: the last frames decided (against silence after them), the last FU's end set. */
  finish() {
    if (this.finished) return [];
    const a = this.model.net.lookahead;
    const frames = this.features.frames;
    // the same stream goes on with silence, so its last real samples are in the first padding windows
    const events = a && frames ? this.frames(this.features.feed(new Float64Array(a * this.model.features.hop)), frames) : [];
    events.push(...this.emit(this.decoder.finish(), frames));
    const end = round6(frames * this.frameS);
    if (this.current !== null && end > this.currentStart) {
      events.push({ fu: this.current, start: this.currentStart, end, seq: this.seq - 1, revision: 1, emitted_at: end });
    }
    this.finished = true;
    return events;
  }
}

// -- the page's side -----------------------------------------------------------------------------------

/** What the page needs for its own recogniser; [] when it can run one. */
export function recogniserMissing(w = globalThis) {
  const missing = [];
  if (typeof w.Worker !== "function") missing.push("Worker");
  if (typeof w.MessageChannel !== "function") missing.push("MessageChannel");
  if (typeof w.DecompressionStream !== "function") missing.push("DecompressionStream");
  return missing;
}

/**
 * The recogniser in a Worker (recogniser_worker.js): `start` loads the export (on this thread, then
 * hands the arrays over) and resolves once the worker has built it; `port()` is a MessagePort for the
 * capture worklet, which posts {samples, start} blocks to the worker straight from the audio thread, so
 * this (busy) thread carries only the FU events back, to `onEvents(events, now)`.
 */
export class RecogniserWorker {
  constructor({ base, onEvents, onStats = () => {}, onError = () => {}, keepSeconds = 0 }) {
    this.base = base;
    this.keepSeconds = keepSeconds;
    this.waiting = [];
    this.onEvents = onEvents;
    this.onStats = onStats;
    this.onError = onError;
    this.stats = { frames: 0, media_s: 0, busy_ms: 0, rtf: null, events: 0, blocks: 0 };
    this.info = null;
  }

  async start(timeoutMs = 20000) {
    const missing = recogniserMissing();
    if (missing.length) throw new RecogniserError(`this browser lacks ${missing.join(", ")}`);
    const { description, floats } = await fetchRecogniser(this.base);
    this.worker = new Worker(new URL("./recogniser_worker.js", import.meta.url), { type: "module" });
    const ready = new Promise((resolve, reject) => {
      const timer = setTimeout(() => reject(new RecogniserError("the recogniser's worker did not start in time")), timeoutMs);
      this.worker.onerror = (e) => { clearTimeout(timer); reject(new RecogniserError(`the recogniser's worker failed: ${e.message || "it did not load"}`)); };
      this.worker.onmessage = (e) => {
        const m = e.data;
        if (m.type === "ready") { clearTimeout(timer); resolve(m); }
        else if (m.type === "error") { clearTimeout(timer); reject(new RecogniserError(m.message)); }
      };
    });
    this.worker.postMessage({ type: "model", description, floats, keep_seconds: this.keepSeconds }, [floats.buffer]);
    this.info = await ready;
    this.worker.onerror = (e) => this.onError(new RecogniserError(`the recogniser stopped: ${e.message}`));
    this.worker.onmessage = (e) => this.message(e.data);
    return this.info;
  }

  message(m) {
    if (m.type === "events") {
      this.stats.events += m.events.length;
      this.onEvents(m.events, m.now);
    } else if (m.type === "stats") {
      Object.assign(this.stats, m.stats);
      this.onStats(this.stats);
    } else if (m.type === "kept") this.waiting.shift()?.(m.samples);
    else if (m.type === "error") this.onError(new RecogniserError(m.message));
  }

  /** The first `keepSeconds` of what the worker analysed (Int16Array from sample 0; for tests and tools). */
  kept() {
    return new Promise((resolve) => { this.waiting.push(resolve); this.worker.postMessage({ type: "kept" }); });
  }

  /** A port for the capture worklet: what it posts there goes to the worker. */
  port() {
    const channel = new MessageChannel();
    this.worker.postMessage({ type: "port", port: channel.port2 }, [channel.port2]);
    return channel.port1;
  }

  stop() { this.worker?.terminate(); }
}
