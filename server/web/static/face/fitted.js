// A peer's fitted face in the browser: the `.face` file (client/face/model_file.py) read and checked,
// and the head built from it as client/face/model.py's FaceModel(shape) builds it, with the texture
// composed as client/face/fit.py's compose_atlas composes it.
//
//   import { buildFittedFace } from "./face/fitted.js";
//   const { model, atlas } = await buildFittedFace(bytes, face.model);   // face.model: the default head
//   face.useFace(model, atlas);
//
// The steps, each a port of the Python it names:
//   1. readFaceFile: header, SHA-256, msgpack body, every field checked (model_file.decode);
//   2. LandmarkWarp (warp.py): an affine part by least squares, Gaussian radial functions for the rest;
//   3. warpMesh and warpMuscles (shape.py): the skin bent (only the affine part at the back of the
//      head), eyes, lids, mouth parts and ears carried along, every muscle's ends moved and its pull
//      sized as the warp sizes the face around its insertion;
//   4. the muscles' fields built again on the bent skin (muscles.py build_fields: Waters' fields,
//      the slide over the tissue, the bulge, six passes of neighbour smoothing, the lip sides);
//   5. the texture: the painted head's skin and hair tinted to the photo's skin and hair, the photo's
//      crop laid in (resized as Pillow resizes it). The hair's brightness and cover are exported
//      (head_hair.webp); the skin is the default atlas's head less that hair.
// What the default head's export lacks for this (fitted.json, fitted.bin, head_hair.webp) is loaded
// only when a fitted face is first built.

import { decode, Float64 } from "../js/msgpack.js";
import { MAX_FACE_MODEL_BYTES } from "../js/wire.js";
import { decodeArray, FaceModel, inflate } from "./model.js";

export class FaceFileError extends Error {}

const MAGIC = [76, 83, 70, 65, 67, 69]; // "LSFACE"
const VERSION = 1;
const HEADER_BYTES = 12; // magic, version u16, body length u32 (big-endian)
const DIGEST_BYTES = 32;
const ATLAS_SIZE = 1024;
const HALF_PI = Math.PI / 2;
const f32 = Math.fround;

/** Python's round(): halves to even. */
function pyRound(x) {
  const r = Math.round(x);
  return Math.abs(x % 1) === 0.5 && r % 2 !== 0 ? r - 1 : r;
}

function smoothstep(e0, e1, x) {
  const t = Math.min(Math.max((x - e0) / (e1 - e0), 0), 1);
  return t * t * (3 - 2 * t);
}

// -- the .face file ----------------------------------------------------------------------------

/** SHA-256 of `bytes`: crypto.subtle where the page has it (a secure context), else this port. */
async function sha256(bytes) {
  if (globalThis.crypto && crypto.subtle) return new Uint8Array(await crypto.subtle.digest("SHA-256", bytes));
  return sha256Js(bytes);
}

const K256 = new Uint32Array([
  0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
  0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
  0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
  0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
  0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
  0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
  0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
  0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2,
]);

export function sha256Js(bytes) {
  const padded = new Uint8Array((((bytes.length + 9 + 63) >> 6) << 6));
  padded.set(bytes);
  padded[bytes.length] = 0x80;
  const view = new DataView(padded.buffer);
  view.setUint32(padded.length - 8, Math.floor(bytes.length / 2 ** 29));
  view.setUint32(padded.length - 4, (bytes.length << 3) >>> 0);
  const h = new Uint32Array([0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19]);
  const w = new Uint32Array(64);
  const rot = (x, n) => (x >>> n) | (x << (32 - n));
  for (let block = 0; block < padded.length; block += 64) {
    for (let i = 0; i < 16; i++) w[i] = view.getUint32(block + 4 * i);
    for (let i = 16; i < 64; i++) {
      const s0 = rot(w[i - 15], 7) ^ rot(w[i - 15], 18) ^ (w[i - 15] >>> 3);
      const s1 = rot(w[i - 2], 17) ^ rot(w[i - 2], 19) ^ (w[i - 2] >>> 10);
      w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    let [a, b, c, d, e, f, g, hh] = h;
    for (let i = 0; i < 64; i++) {
      const t1 = (hh + (rot(e, 6) ^ rot(e, 11) ^ rot(e, 25)) + ((e & f) ^ (~e & g)) + K256[i] + w[i]) >>> 0;
      const t2 = ((rot(a, 2) ^ rot(a, 13) ^ rot(a, 22)) + ((a & b) ^ (a & c) ^ (b & c))) >>> 0;
      hh = g; g = f; f = e; e = (d + t1) >>> 0; d = c; c = b; b = a; a = (t1 + t2) >>> 0;
    }
    h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += hh;
  }
  const out = new Uint8Array(32);
  const outView = new DataView(out.buffer);
  for (let i = 0; i < 8; i++) outView.setUint32(4 * i, h[i]);
  return out;
}

/**
 * The fit a `.face` file holds: { shape (Float32Array, x y pairs), tone, hair, box, tex (WebP bytes) },
 * every field checked as model_file.decode checks it (the texture's size once it is decoded).
 */
export async function readFaceFile(data, { points, headWidth, what = "the face model" }) {
  const bytes = data instanceof Uint8Array ? data : new Uint8Array(data);
  const fail = (text) => { throw new FaceFileError(`${what} ${text}`); };
  if (bytes.length > MAX_FACE_MODEL_BYTES) fail(`is ${bytes.length} bytes, more than the ${MAX_FACE_MODEL_BYTES} a face model may be`);
  if (bytes.length < HEADER_BYTES || MAGIC.some((c, i) => bytes[i] !== c)) fail("is not a lipsynch face model (no LSFACE header)");
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.length);
  const version = view.getUint16(6);
  const length = view.getUint32(8);
  if (version > VERSION) fail(`is format version ${version}, newer than this page reads (${VERSION})`);
  if (version < 1) fail(`has an invalid format version ${version}`);
  const end = HEADER_BYTES + length;
  if (bytes.length < end + DIGEST_BYTES) fail(`is truncated (${bytes.length} bytes, the header says ${end + DIGEST_BYTES})`);
  if (bytes.length > end + DIGEST_BYTES) fail(`has ${bytes.length - end - DIGEST_BYTES} bytes after its end`);
  const digest = await sha256(bytes.slice(0, end));
  if (digest.some((v, i) => v !== bytes[end + i])) fail("is damaged or was altered (checksum mismatch)");
  let body;
  try { body = decode(bytes.subarray(HEADER_BYTES, end), { maxStr: MAX_FACE_MODEL_BYTES }); } catch (e) { fail(`has an unreadable body: ${e.message}`); }
  const bad = (field) => fail(`has an invalid ${field}`);
  const keys = body && typeof body === "object" && !(body instanceof Uint8Array) && !Array.isArray(body) ? Object.keys(body).sort() : [];
  if (keys.join() !== "box,hair,shape,tex,tone") bad("body (fields missing or unknown)");
  if (!(body.shape instanceof Uint8Array) || body.shape.length !== points * 8) bad("shape");
  const raw = new DataView(body.shape.buffer, body.shape.byteOffset, body.shape.length);
  const shape = new Float32Array(2 * points);
  for (let i = 0; i < shape.length; i++) {
    shape[i] = raw.getFloat32(4 * i, true);
    if (!(Math.abs(shape[i]) <= 2)) bad("shape (points outside the head)");
  }
  const tones = ["tone", "hair"].map((key) => {
    const v = body[key];
    if (!Array.isArray(v) || v.length !== 3 || !v.every((c) => c instanceof Float64 && c.value >= 0 && c.value <= 1)) bad(key);
    return v.map((c) => c.value);
  });
  const box = body.box;
  if (!Array.isArray(box) || box.length !== 4 || !box.every((v) => Number.isInteger(v))
    || !(box[0] >= 0 && box[0] < box[2] && box[2] <= headWidth && box[1] >= 0 && box[1] < box[3] && box[3] <= ATLAS_SIZE)) bad("texture box");
  if (!(body.tex instanceof Uint8Array)) bad("texture");
  return { shape, tone: tones[0], hair: tones[1], box, tex: body.tex };
}

// -- the warp (warp.py) --------------------------------------------------------------------------

/** Solve the symmetric positive definite `a` (n x n, row-major, overwritten) for the columns of `b` (n x m). */
function choleskySolve(a, b, n, m) {
  for (let j = 0; j < n; j++) {
    let d = a[j * n + j];
    for (let k = 0; k < j; k++) d -= a[j * n + k] * a[j * n + k];
    if (!(d > 0)) throw new Error("the face's warp cannot be solved (its points coincide)");
    d = Math.sqrt(d);
    a[j * n + j] = d;
    for (let i = j + 1; i < n; i++) {
      let s = a[i * n + j];
      for (let k = 0; k < j; k++) s -= a[i * n + k] * a[j * n + k];
      a[i * n + j] = s / d;
    }
  }
  const x = Float64Array.from(b);
  for (let c = 0; c < m; c++) {
    for (let i = 0; i < n; i++) { // L y = b
      let s = x[i * m + c];
      for (let k = 0; k < i; k++) s -= a[i * n + k] * x[k * m + c];
      x[i * m + c] = s / a[i * n + i];
    }
    for (let i = n - 1; i >= 0; i--) { // L^T x = y
      let s = x[i * m + c];
      for (let k = i + 1; k < n; k++) s -= a[k * n + i] * x[k * m + c];
      x[i * m + c] = s / a[i * n + i];
    }
  }
  return x;
}

/** A smooth map of the plane taking `sources` to `targets` ((x, y) pairs): warp.py's LandmarkWarp. */
export class LandmarkWarp {
  constructor(sources, targets, sigma, ridge) {
    const n = sources.length / 2;
    this.sources = Float64Array.from(sources);
    this.n = n;
    this.sigma = sigma;
    // the affine part: least squares over [x y 1] (normal equations: 3 unknowns per coordinate)
    const ata = new Float64Array(9), atb = new Float64Array(6);
    for (let i = 0; i < n; i++) {
      const row = [sources[2 * i], sources[2 * i + 1], 1];
      for (let r = 0; r < 3; r++) {
        for (let c = 0; c < 3; c++) ata[3 * r + c] += row[r] * row[c];
        atb[2 * r] += row[r] * targets[2 * i];
        atb[2 * r + 1] += row[r] * targets[2 * i + 1];
      }
    }
    this.affine = choleskySolve(ata, atb, 3, 2); // (3, 2): rows x, y, 1
    const residual = new Float64Array(2 * n);
    for (let i = 0; i < n; i++) {
      const [ax, ay] = this.affinePart(sources[2 * i], sources[2 * i + 1]);
      residual[2 * i] = targets[2 * i] - ax;
      residual[2 * i + 1] = targets[2 * i + 1] - ay;
    }
    const kernel = new Float64Array(n * n);
    for (let i = 0; i < n; i++) {
      this.kernelRow(sources[2 * i], sources[2 * i + 1], kernel.subarray(i * n, (i + 1) * n));
      kernel[i * n + i] += ridge;
    }
    this.weights = choleskySolve(kernel, residual, n, 2);
    this._row = new Float64Array(n);
  }

  kernelRow(x, y, out) {
    const s = this.sources, k = 2 * this.sigma * this.sigma;
    for (let j = 0; j < this.n; j++) {
      const dx = x - s[2 * j], dy = y - s[2 * j + 1];
      out[j] = Math.exp(-(dx * dx + dy * dy) / k);
    }
    return out;
  }

  affinePart(x, y) {
    const a = this.affine;
    return [x * a[0] + y * a[2] + a[4], x * a[1] + y * a[3] + a[5]];
  }

  /** The warped point into `out` (two numbers): map's arithmetic, nothing made per point. */
  mapInto(x, y, out) {
    const s = this.sources, w = this.weights, a = this.affine, k = 2 * this.sigma * this.sigma, n = this.n;
    let u = x * a[0] + y * a[2] + a[4], v = x * a[1] + y * a[3] + a[5];
    for (let j = 0; j < n; j++) {
      const dx = x - s[2 * j], dy = y - s[2 * j + 1];
      const e = Math.exp(-(dx * dx + dy * dy) / k);
      u += e * w[2 * j]; v += e * w[2 * j + 1];
    }
    out[0] = u; out[1] = v;
    return out;
  }

  /** The warped point. */
  map(x, y) {
    const k = this.kernelRow(x, y, this._row), w = this.weights;
    let [u, v] = this.affinePart(x, y);
    for (let j = 0; j < this.n; j++) { u += k[j] * w[2 * j]; v += k[j] * w[2 * j + 1]; }
    return [u, v];
  }

  /** How much the warp enlarges the face around (x, y): the square root of its Jacobian's determinant. */
  localScale(x, y) {
    const s = this.sources, w = this.weights, a = this.affine, k = 2 * this.sigma * this.sigma, n = this.n;
    const s2 = this.sigma * this.sigma;
    let xx = a[0], yx = a[1], xy = a[2], yy = a[3]; // d(warped x, y) / dx, then / dy
    for (let j = 0; j < n; j++) {
      const dx = s[2 * j] - x, dy = s[2 * j + 1] - y;
      const e = Math.exp(-(dx * dx + dy * dy) / k);
      const ex = e * dx / s2, ey = e * dy / s2;
      xx += ex * w[2 * j]; yx += ex * w[2 * j + 1];
      xy += ey * w[2 * j]; yy += ey * w[2 * j + 1];
    }
    return Math.sqrt(Math.abs(xx * yy - xy * yx));
  }

  /** The affine part's mean scale (square root of its determinant). */
  scale() { const a = this.affine; return Math.sqrt(Math.abs(a[0] * a[3] - a[1] * a[2])); }
}

// -- the mesh and the muscles (shape.py) --------------------------------------------------------

function warpMesh(base, parts, warp, eyeCentres, anatomy) {
  const rest = base.rest;
  const n = base.vertexCount;
  const p = Float64Array.from(rest);
  const id = Object.fromEntries(parts.names.map((name, i) => [name, i]));
  const part = parts.part, skinId = id.skin, a = warp.affine, q = new Float64Array(2);
  for (let v = 0; v < n; v++) {
    if (part[v] !== skinId) continue;
    const x = rest[3 * v], y = rest[3 * v + 1];
    const ax = x * a[0] + y * a[2] + a[4], ay = x * a[1] + y * a[3] + a[5]; // warp.affinePart
    const behind = smoothstep(-0.35, 0.25, rest[3 * v + 2]); // the back of the head: affine only
    if (behind === 0) { p[3 * v] = ax; p[3 * v + 1] = ay; continue; } // (its radial part not needed)
    warp.mapInto(x, y, q);
    p[3 * v] = ax + (q[0] - ax) * behind;
    p[3 * v + 1] = ay + (q[1] - ay) * behind;
  }
  const eyes = eyeCentres.map((c) => { const [x, y] = warp.map(c[0], c[1]); return [x, y, c[2]]; });
  const { mouth_y: mouthY, mouth_half_width: halfWidth } = anatomy;
  const mouth = warp.map(0, mouthY);
  const corners = [warp.map(-halfWidth, mouthY), warp.map(halfWidth, mouthY)];
  const widen = Math.min(Math.max((corners[1][0] - corners[0][0]) / (2 * halfWidth), 0.8), 1.25);
  const ears = [-1, 1].map((side) => {
    const ax = side * 0.74, ay = -0.06;
    const [x, y] = warp.map(ax, ay);
    return [x - ax, y - ay];
  });
  const eyeParts = new Set([id.eye, id.upper_lid, id.lower_lid]);
  const mouthParts = new Set([id.upper_teeth, id.lower_teeth, id.tongue, id.cavity]);
  for (let v = 0; v < n; v++) {
    const x = rest[3 * v];
    if (eyeParts.has(part[v])) {
      const side = x > 0 ? 1 : 0; // eye 0 at x < 0
      p[3 * v] += eyes[side][0] - eyeCentres[side][0];
      p[3 * v + 1] += eyes[side][1] - eyeCentres[side][1];
    } else if (mouthParts.has(part[v])) {
      p[3 * v] = mouth[0] + x * widen;
      p[3 * v + 1] += mouth[1] - mouthY;
    } else if (part[v] === id.ear && x !== 0) {
      const shift = ears[x > 0 ? 1 : 0];
      p[3 * v] += shift[0];
      p[3 * v + 1] += shift[1];
    }
  }
  return { positions: Float32Array.from(p), eyes: eyes.map((e) => e.map(f32)) };
}

function warpPoint(warp, point) {
  const [x, y] = warp.map(point[0], point[1]);
  return [x, y, point[2]];
}

function warpMuscles(muscles, warp, anatomy) {
  const scale = warp.scale();
  const { mouth_y: mouthY, mouth_half_width: halfWidth } = anatomy;
  // each pulls as much farther as the warp enlarges the face around its insertion; the sphincter, as
  // its own zone is enlarged
  const sized = (m, at) => m.strength * warp.localScale(at[0], at[1]);
  return muscles.map((m) => {
    if (m.kind === "linear") {
      return { ...m, attachment: warpPoint(warp, m.attachment), insertion: warpPoint(warp, m.insertion), strength: sized(m, m.insertion) };
    }
    if (m.kind === "sheet") {
      return {
        ...m, origin: warpPoint(warp, m.origin), insertion: warpPoint(warp, m.insertion),
        half_width: m.half_width * scale, strength: sized(m, m.insertion),
      };
    }
    const left = warp.map(-halfWidth, mouthY), right = warp.map(halfWidth, mouthY);
    const widen = (right[0] - left[0]) / (2 * halfWidth);
    return {
      ...m, centre: warpPoint(warp, m.centre), semi_axes: [m.semi_axes[0] * widen, m.semi_axes[1] * scale],
      strength: m.strength * Math.sqrt(Math.abs(widen) * scale),
    };
  });
}

// -- the muscles' fields (muscles.py) -----------------------------------------------------------

// One muscle's pull per unit contraction at every skin vertex, into f ((n, 3), zero elsewhere): Waters'
// fields, one loop per kind of muscle (a loop the engine optimises for the one kind it meets).

function linearPull(m, positions, skin, n, f) {
  const [ax, ay, az] = m.attachment;
  let ux = m.insertion[0] - ax, uy = m.insertion[1] - ay, uz = m.insertion[2] - az;
  const length = Math.hypot(ux, uy, uz);
  ux /= length; uy /= length; uz /= length;
  const rs = m.rs * length, rf = m.rf * length;
  const omega = m.omega_deg * (Math.PI / 180), strength = m.strength;
  for (let v = 0; v < n; v++) {
    if (!skin[v]) continue;
    const rx = positions[3 * v] - ax, ry = positions[3 * v + 1] - ay, rz = positions[3 * v + 2] - az;
    const dist = Math.sqrt(rx * rx + ry * ry + rz * rz);
    if (dist > rf) continue; // beyond its reach: no pull
    const safe = Math.max(dist, 1e-9);
    const alpha = Math.acos(Math.min(Math.max((rx * ux + ry * uy + rz * uz) / safe, -1), 1));
    const angular = alpha < omega ? Math.cos(alpha / omega * HALF_PI) : 0;
    const radial = dist <= rs ? Math.cos((1 - dist / rs) * HALF_PI)
      : dist <= rf ? Math.cos((dist - rs) / (rf - rs) * HALF_PI) : 0;
    const k = strength * angular * radial;
    f[3 * v] = -rx / safe * k; f[3 * v + 1] = -ry / safe * k; f[3 * v + 2] = -rz / safe * k;
  }
}

function sheetPull(m, positions, skin, n, f) {
  const [ox, oy, oz] = m.origin;
  let ux = m.insertion[0] - ox, uy = m.insertion[1] - oy, uz = m.insertion[2] - oz;
  const length = Math.hypot(ux, uy, uz);
  ux /= length; uy /= length; uz /= length;
  const across = Math.hypot(uy, ux); // axis x (0, 0, 1) = (uy, -ux, 0)
  const cx = uy / across, cy = -ux / across, halfWidth = m.half_width, strength = m.strength;
  for (let v = 0; v < n; v++) {
    if (!skin[v]) continue;
    const z = positions[3 * v + 2];
    const rx = positions[3 * v] - ox, ry = positions[3 * v + 1] - oy, rz = z - oz;
    const side = Math.abs(rx * cx + ry * cy) / halfWidth;
    if (!(z > 0.2) || !(side < 1)) continue; // outside the sheet
    const along = (rx * ux + ry * uy + rz * uz) / length; // 0 at the attachment, 1 at the insertion
    const alongW = along <= 1 ? Math.sin(Math.min(Math.max(along, 0), 1) * HALF_PI)
      : Math.cos(Math.min(Math.max((along - 1) / 0.5, 0), 1) * HALF_PI);
    const w = strength * alongW * Math.cos(side * HALF_PI);
    f[3 * v] = -ux * w; f[3 * v + 1] = -uy * w; f[3 * v + 2] = -uz * w;
  }
}

function sphincterPull(m, positions, skin, n, f) {
  const [cx, cy, cz] = m.centre;
  const [sx, sy] = m.semi_axes;
  const strength = m.strength, forward = m.forward;
  for (let v = 0; v < n; v++) {
    if (!skin[v]) continue;
    const x = positions[3 * v], y = positions[3 * v + 1], z = positions[3 * v + 2];
    const dx = (x - cx) / sx, dy = (y - cy) / sy;
    const rho = Math.sqrt(dx * dx + dy * dy);
    if (!(rho < 1 && z > cz - 0.25)) continue;
    const r = Math.min(Math.max(rho, 0), 1);
    const fall = Math.sin(Math.PI * r) ** 0.8;
    const fallZ = Math.cos(r * HALF_PI);
    const tx = -(x - cx), ty = -(y - cy) * 0.35;
    const norm = Math.max(Math.hypot(tx, ty), 1e-9);
    f[3 * v] = tx / norm * strength * fall; f[3 * v + 1] = ty / norm * strength * fall; f[3 * v + 2] = forward * fallZ;
  }
}

const PULLS = { linear: linearPull, sheet: sheetPull, sphincter: sphincterPull };

/** The skin's neighbours (muscles.py SurfaceSmoother): edges between skin vertices, both ways, each once, in order. */
function skinNeighbours(triangles, skin, n) {
  const degree = new Int32Array(n + 1);
  const each = (visit) => {
    for (let t = 0; t < triangles.length; t += 3) {
      for (let e = 0; e < 3; e++) {
        const a = triangles[t + e], b = triangles[t + (e === 2 ? 0 : e + 1)];
        if (skin[a] && skin[b] && a !== b) { visit(a, b); visit(b, a); }
      }
    }
  };
  each((a) => { degree[a + 1]++; });
  for (let v = 0; v < n; v++) degree[v + 1] += degree[v];
  const all = new Int32Array(degree[n]), fill = degree.slice(0, n);
  each((a, b) => { all[fill[a]++] = b; });
  const start = new Int32Array(n + 1), next = new Int32Array(all.length);
  let at = 0;
  for (let v = 0; v < n; v++) { // sorted, and an edge two triangles share listed once
    start[v] = at;
    const mine = all.subarray(degree[v], degree[v + 1]).sort();
    for (let k = 0; k < mine.length; k++) if (k === 0 || mine[k] !== mine[k - 1]) next[at++] = mine[k];
  }
  start[n] = at;
  return { start, next: next.slice(0, at) };
}

/** The vertices a field reaches in `passes` passes of smoothing (where it is not zero, and `passes` rings around). */
function reached(field, graph, n, passes) {
  const { start, next } = graph;
  let reach = new Uint8Array(n), grown = new Uint8Array(n);
  for (let v = 0; v < n; v++) reach[v] = (field[3 * v] !== 0) | (field[3 * v + 1] !== 0) | (field[3 * v + 2] !== 0);
  for (let p = 0; p < passes; p++) {
    grown.set(reach);
    for (let v = 0; v < n; v++) if (reach[v]) for (let k = start[v]; k < start[v + 1]; k++) grown[next[k]] = 1;
    [reach, grown] = [grown, reach];
  }
  let count = 0;
  for (let v = 0; v < n; v++) count += reach[v];
  const rows = new Int32Array(count);
  for (let v = 0, r = 0; v < n; v++) if (reach[v]) rows[r++] = v;
  return rows;
}

/** One Jacobi pass over `rows`: each vertex halfway to its neighbours' mean. */
function averaged(field, graph, rows, sums) {
  const { start, next } = graph, count = rows.length;
  for (let r = 0; r < count; r++) {
    const v = rows[r];
    let x = 0, y = 0, z = 0;
    for (let k = start[v]; k < start[v + 1]; k++) { const u = 3 * next[k]; x += field[u]; y += field[u + 1]; z += field[u + 2]; }
    const degree = Math.max(start[v + 1] - start[v], 1);
    sums[3 * r] = x / degree; sums[3 * r + 1] = y / degree; sums[3 * r + 2] = z / degree;
  }
  for (let r = 0; r < count; r++) {
    const i = 3 * rows[r];
    field[i] = 0.5 * field[i] + 0.5 * sums[3 * r];
    field[i + 1] = 0.5 * field[i + 1] + 0.5 * sums[3 * r + 1];
    field[i + 2] = 0.5 * field[i + 2] + 0.5 * sums[3 * r + 2];
  }
}

/** `passes` Jacobi passes of neighbour averaging over the (n, 3) field, where it can reach. */
function smooth(field, graph, n, passes) {
  const rows = reached(field, graph, n, passes);
  const sums = new Float64Array(3 * rows.length);
  for (let p = 0; p < passes; p++) averaged(field, graph, rows, sums);
}

/** Area-weighted unit vertex normals (mesh.py vertex_normals; a vertex with none gets +z). */
function vertexNormals(positions, triangles, n) {
  const sums = new Float64Array(3 * n);
  for (let t = 0; t < triangles.length; t += 3) {
    const i0 = 3 * triangles[t], i1 = 3 * triangles[t + 1], i2 = 3 * triangles[t + 2];
    const ax = f32(positions[i1] - positions[i0]), ay = f32(positions[i1 + 1] - positions[i0 + 1]);
    const az = f32(positions[i1 + 2] - positions[i0 + 2]);
    const bx = f32(positions[i2] - positions[i0]), by = f32(positions[i2 + 1] - positions[i0 + 1]);
    const bz = f32(positions[i2 + 2] - positions[i0 + 2]);
    const nx = f32(f32(ay * bz) - f32(az * by)), ny = f32(f32(az * bx) - f32(ax * bz)), nz = f32(f32(ax * by) - f32(ay * bx));
    for (const i of [i0, i1, i2]) { sums[i] += nx; sums[i + 1] += ny; sums[i + 2] += nz; }
  }
  const out = new Float32Array(3 * n);
  for (let v = 0; v < n; v++) {
    const x = f32(sums[3 * v]), y = f32(sums[3 * v + 1]), z = f32(sums[3 * v + 2]);
    const length = f32(Math.sqrt(f32(f32(f32(x * x) + f32(y * y)) + f32(z * z))));
    if (length < 1e-12) { out[3 * v + 2] = 1; continue; }
    out[3 * v] = x / length; out[3 * v + 1] = y / length; out[3 * v + 2] = z / length;
  }
  return out;
}

const THRESHOLD = 1e-5;
const SMOOTH_PASSES = 6;

/** The skin slides over the tissue: the inward part of the pull dropped, the bulge added. */
function slide(f, normals, n, bulge) {
  for (let v = 0; v < n; v++) {
    const px = f[3 * v], py = f[3 * v + 1], pz = f[3 * v + 2];
    if (px === 0 && py === 0 && pz === 0) continue;
    const nx = normals[3 * v], ny = normals[3 * v + 1], nz = normals[3 * v + 2];
    const along = Math.min(px * nx + py * ny + pz * nz, 0);
    let x = px - along * nx, y = py - along * ny, z = pz - along * nz;
    if (bulge) {
      const k = bulge * Math.sqrt(x * x + y * y + z * z);
      x += k * nx; y += k * ny; z += k * nz;
    }
    f[3 * v] = x; f[3 * v + 1] = y; f[3 * v + 2] = z;
  }
}

/** The skin vertices a field moves more than THRESHOLD, times its side's share of each (`share`, per vertex). */
function keptField(f, skin, share, n, keep) {
  let count = 0;
  for (let v = 0; v < n; v++) {
    if (!skin[v]) continue;
    const s = share[v], x = f[3 * v] * s, y = f[3 * v + 1] * s, z = f[3 * v + 2] * s;
    if (Math.sqrt(x * x + y * y + z * z) > THRESHOLD) keep[count++] = v;
  }
  const indices = keep.slice(0, count), vectors = new Float32Array(3 * count), magnitudes = new Float32Array(count);
  for (let k = 0; k < count; k++) {
    const v = indices[k];
    const s = share[v], x = f[3 * v] * s, y = f[3 * v + 1] * s, z = f[3 * v + 2] * s;
    vectors[3 * k] = x; vectors[3 * k + 1] = y; vectors[3 * k + 2] = z;
    magnitudes[k] = Math.sqrt(x * x + y * y + z * z);
  }
  return { indices, vectors, magnitudes };
}

// each step its own small function, given numbers and typed arrays only: the engine optimises each
// once, not the whole loop again at every new kind of muscle
function buildFields(muscles, positions, normals, skin, lower, graph, n) {
  const f = new Float64Array(3 * n); // one muscle's field at a time
  const keep = new Int32Array(n);
  // a lip muscle's share of each vertex: the upper lip's 1 - lower, the lower's lower (muscles.py)
  const shares = { upper: new Float32Array(n), lower: new Float32Array(n), both: new Float32Array(n).fill(1) };
  for (let v = 0; v < n; v++) { shares.upper[v] = f32(1 - lower[v]); shares.lower[v] = lower[v]; }
  return muscles.map((m) => {
    f.fill(0);
    PULLS[m.kind](m, positions, skin, n, f);
    slide(f, normals, n, m.bulge);
    smooth(f, graph, n, SMOOTH_PASSES);
    return keptField(f, skin, shares[m.side] ?? shares.both, n, keep);
  });
}

/** The default head's articulators sized across for a fitted face (articulators.py, model.py). */
function scaledArticulators(base, scale) {
  const s = f32(Math.round(scale * 1e4) / 1e4);
  return base.articulators.map((f) => {
    const vectors = Float32Array.from(f.vectors);
    const magnitudes = new Float32Array(f.magnitudes.length);
    for (let k = 0; k < magnitudes.length; k++) {
      vectors[3 * k] = f32(vectors[3 * k] * s);
      vectors[3 * k + 1] = f32(vectors[3 * k + 1] * s);
      const x = vectors[3 * k], y = vectors[3 * k + 1], z = vectors[3 * k + 2];
      magnitudes[k] = f32(Math.sqrt(f32(f32(f32(x * x) + f32(y * y)) + f32(z * z))));
    }
    return { indices: f.indices, vectors, magnitudes };
  });
}

function concat(Type, parts) {
  const out = new Type(parts.reduce((total, p) => total + p.length, 0));
  let at = 0;
  for (const p of parts) { out.set(p, at); at += p.length; }
  return out;
}

/**
 * The fitted model's description and its own arrays (the rest are the default head's) from the default
 * one (`base`, a FaceModel loaded by model.js), what the export adds for it (`fitted`) and a shape.
 */
export function fittedModelParts(base, fitted, shape, step = () => {}) {
  const description = base.description;
  const spec = fitted.spec;
  const n = base.vertexCount;
  const warp = new LandmarkWarp(spec.warp.sources.flat(), shape, spec.warp.sigma, spec.warp.ridge);
  const parts = { names: spec.parts, part: fitted.arrays.part };
  const skinId = spec.parts.indexOf("skin");
  const skin = new Uint8Array(n), part = fitted.arrays.part;
  for (let v = 0; v < n; v++) skin[v] = part[v] === skinId ? 1 : 0;
  const { positions, eyes } = warpMesh(base, parts, warp, description.eye_centres, spec.anatomy);
  const normals = vertexNormals(positions, base.triangles, n);
  const muscles = warpMuscles(spec.muscles, warp, spec.anatomy);
  step("mesh");
  // every fitted head bends the same default one: the same skin neighbours (built once)
  const graph = base._skinGraph ??= skinNeighbours(base.triangles, skin, n);
  const fields = [...buildFields(muscles, positions, normals, skin, fitted.arrays.lower, graph, n),
    ...scaledArticulators(base, warp.scale())];
  step("fields");
  const fieldSpecs = description.fields.map((f, i) => ({ ...f, count: fields[i].indices.length }));
  const pivot = warpPoint(warp, spec.anatomy.jaw_pivot).map(f32);
  const bent = {
    ...description,
    fields: fieldSpecs,
    eye_centres: eyes,
    jaw: { ...description.jaw, pivot },
    // on the midline, below and behind its own jaw's joint (head_turn.py head_pivot)
    head: { ...description.head, pivot: [0, ...spec.anatomy.neck_from_jaw.slice(1).map((d, i) => f32(pivot[i + 1] + f32(d)))] },
  };
  const arrays = {
    positions,
    normals,
    field_indices: concat(Int32Array, fields.map((f) => f.indices)),
    field_vectors: concat(Float32Array, fields.map((f) => f.vectors)),
    field_magnitudes: concat(Float32Array, fields.map((f) => f.magnitudes)),
  };
  return { description: bent, arrays };
}

/** The fitted FaceModel (see fittedModelParts). */
export function buildFittedModel(base, fitted, shape) {
  const { description, arrays } = fittedModelParts(base, fitted, shape);
  return new FaceModel(description, { ...base.arrays, ...arrays });
}

// -- the texture (fit.py compose_atlas) ---------------------------------------------------------

let decoder = null; // one WebGL2 context for every image with alpha: making one costs more than decoding

/** That context, made now if need be (a worker makes it while the face's chunks are still coming). */
export function imageDecoder() {
  if (decoder && !decoder.isContextLost()) return decoder;
  decoder = (typeof OffscreenCanvas === "function" ? new OffscreenCanvas(1, 1) : document.createElement("canvas")).getContext("webgl2");
  return decoder;
}

/** An opaque image's RGBA bytes, through a 2-D canvas (its alpha is 255: nothing to premultiply). */
function opaquePixels(bitmap) {
  const { width, height } = bitmap;
  const canvas = typeof OffscreenCanvas === "function" ? new OffscreenCanvas(width, height) : Object.assign(document.createElement("canvas"), { width, height });
  const context = canvas.getContext("2d", { willReadFrequently: true });
  context.drawImage(bitmap, 0, 0);
  return { width, height, data: new Uint8Array(context.getImageData(0, 0, width, height).data.buffer) };
}

/**
 * An image's RGBA bytes as stored (no colour management, no premultiplication), top row first. An
 * `opaque` one through a 2-D canvas (its alpha is 255: nothing to premultiply); one with alpha read
 * back through WebGL, as a 2-D canvas would premultiply it (and lose colour where it is low).
 */
async function imagePixels(blob, { opaque = false, times = null, name = "" } = {}) {
  const t0 = performance.now();
  const bitmap = await createImageBitmap(blob, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
  if (times) times[`${name}_decode`] = Math.round(performance.now() - t0);
  const { width, height } = bitmap;
  if (opaque) {
    const t1 = performance.now();
    const got = opaquePixels(bitmap);
    bitmap.close();
    if (times) times[`${name}_read`] = Math.round(performance.now() - t1);
    return got;
  }
  const gl = imageDecoder();
  if (!gl) throw new Error("WebGL2 is not available to decode the face's texture");
  const texture = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_2D, texture);
  gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
  gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
  gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
  gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, gl.RGBA, gl.UNSIGNED_BYTE, bitmap);
  const framebuffer = gl.createFramebuffer();
  gl.bindFramebuffer(gl.FRAMEBUFFER, framebuffer);
  gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, texture, 0);
  const data = new Uint8Array(width * height * 4);
  gl.readPixels(0, 0, width, height, gl.RGBA, gl.UNSIGNED_BYTE, data); // row 0 is the image's first
  gl.deleteFramebuffer(framebuffer);
  gl.deleteTexture(texture);
  bitmap.close();
  if (typeof document !== "undefined") { gl.getExtension("WEBGL_lose_context")?.loseContext(); decoder = null; } // a page holds one fewer
  return { width, height, data };
}

async function fetchPixels(url, options) {
  const t0 = performance.now();
  const response = await fetch(url);
  if (!response.ok) throw new Error(`cannot load the face: ${url} answered ${response.status}`);
  const blob = new Blob([await response.arrayBuffer()], { type: "image/webp" });
  if (options.times) options.times[`${options.name}_fetch`] = Math.round(performance.now() - t0);
  return imagePixels(blob, options);
}

const PRECISION_BITS = 22; // Pillow's Resample.c: 32 - 8 - 2

/** Pillow's bilinear coefficients for one axis, as fixed-point integers (precompute_coeffs). */
function resampleCoefficients(inSize, outSize) {
  const scale = inSize / outSize;
  const filterScale = Math.max(scale, 1);
  const support = filterScale;
  const size = Math.ceil(support) * 2 + 1;
  const bounds = new Int32Array(2 * outSize), coeffs = new Int32Array(outSize * size);
  for (let xx = 0; xx < outSize; xx++) {
    const centre = (xx + 0.5) * scale;
    const xmin = Math.max(Math.trunc(centre - support + 0.5), 0);
    const xmax = Math.min(Math.trunc(centre + support + 0.5), inSize) - xmin;
    const k = [];
    let total = 0;
    for (let x = 0; x < xmax; x++) {
      const t = Math.abs((x + xmin - centre + 0.5) / filterScale);
      const w = t < 1 ? 1 - t : 0;
      k.push(w); total += w;
    }
    for (let x = 0; x < xmax; x++) {
      const w = total !== 0 ? k[x] / total : k[x];
      coeffs[xx * size + x] = Math.trunc(w < 0 ? -0.5 + w * (1 << PRECISION_BITS) : 0.5 + w * (1 << PRECISION_BITS));
    }
    bounds[2 * xx] = xmin; bounds[2 * xx + 1] = xmax;
  }
  return { bounds, coeffs, size };
}

const clip8 = (v) => Math.min(Math.max(v >> PRECISION_BITS, 0), 255);

/** An axis's taps as three per output pixel (offsets of the first, weights; a missing tap weighs 0 at the first's place). */
function threeTaps(c, outSize, stride, first) {
  if (c.size > 3 && c.coeffs.some((k, i) => i % c.size >= 3 && k !== 0)) return null;
  const at = new Int32Array(3 * outSize), weight = new Int32Array(3 * outSize);
  for (let o = 0; o < outSize; o++) {
    const min = c.bounds[2 * o] - first, taps = c.bounds[2 * o + 1];
    for (let t = 0; t < 3; t++) {
      at[3 * o + t] = (min + (t < taps ? t : 0)) * stride;
      weight[3 * o + t] = t < taps ? c.coeffs[o * c.size + t] : 0;
    }
  }
  return { at, weight };
}

// Pillow's passes, each loop a function of its own (the engine optimises a loop in a function while
// it runs; later loops in the same function would throw that away at their first step)

function premultiplied(src) {
  const pre = new Uint8Array(src.length);
  for (let i = 0; i < src.length; i += 4) {
    const a = src[i + 3];
    for (let c = 0; c < 3; c++) { const t = src[i + c] * a + 128; pre[i + c] = ((t >> 8) + t) >> 8; }
    pre[i + 3] = a;
  }
  return pre;
}

function unpremultiply(out) {
  for (let i = 0; i < out.length; i += 4) {
    const a = out[i + 3];
    if (a === 0 || a === 255) continue;
    for (let c = 0; c < 3; c++) out[i + c] = Math.min(Math.floor((255 * out[i + c]) / a), 255);
  }
}

/** Enlarging across: three taps per output pixel (threeTaps). */
function acrossThree(pre, temp, rows, first, width, outWidth, { at, weight }) {
  const half = 1 << (PRECISION_BITS - 1);
  for (let y = 0; y < rows; y++) {
    const row = (y + first) * width * 4, o = y * outWidth * 4;
    for (let xx = 0; xx < outWidth; xx++) {
      const p0 = row + at[3 * xx], p1 = row + at[3 * xx + 1], p2 = row + at[3 * xx + 2];
      const k0 = weight[3 * xx], k1 = weight[3 * xx + 1], k2 = weight[3 * xx + 2];
      for (let c = 0; c < 4; c++) temp[o + 4 * xx + c] = clip8(half + pre[p0 + c] * k0 + pre[p1 + c] * k1 + pre[p2 + c] * k2);
    }
  }
}

/** Enlarging down: three taps per output row (threeTaps). */
function downThree(temp, out, outWidth, outHeight, { at, weight }) {
  const half = 1 << (PRECISION_BITS - 1), span = 4 * outWidth;
  for (let yy = 0; yy < outHeight; yy++) {
    const r0 = at[3 * yy], r1 = at[3 * yy + 1], r2 = at[3 * yy + 2];
    const k0 = weight[3 * yy], k1 = weight[3 * yy + 1], k2 = weight[3 * yy + 2], o = yy * span;
    for (let j = 0; j < span; j++) out[o + j] = clip8(half + temp[r0 + j] * k0 + temp[r1 + j] * k1 + temp[r2 + j] * k2);
  }
}

/** Shrinking across: any number of taps. */
function acrossAny(pre, temp, rows, first, width, outWidth, h) {
  const half = 1 << (PRECISION_BITS - 1), hc = h.coeffs;
  for (let y = 0; y < rows; y++) {
    const row = (y + first) * width;
    for (let xx = 0; xx < outWidth; xx++) {
      const xmin = h.bounds[2 * xx], xmax = h.bounds[2 * xx + 1], k0 = xx * h.size;
      let s0 = half, s1 = half, s2 = half, s3 = half;
      for (let x = 0; x < xmax; x++) {
        const p = (row + x + xmin) * 4, k = hc[k0 + x];
        s0 += pre[p] * k; s1 += pre[p + 1] * k; s2 += pre[p + 2] * k; s3 += pre[p + 3] * k;
      }
      const o = (y * outWidth + xx) * 4;
      temp[o] = clip8(s0); temp[o + 1] = clip8(s1); temp[o + 2] = clip8(s2); temp[o + 3] = clip8(s3);
    }
  }
}

/** Shrinking down: any number of taps. */
function downAny(temp, out, first, outWidth, outHeight, v) {
  const half = 1 << (PRECISION_BITS - 1), vc = v.coeffs;
  for (let yy = 0; yy < outHeight; yy++) {
    const ymin = v.bounds[2 * yy] - first, ymax = v.bounds[2 * yy + 1], k0 = yy * v.size;
    for (let xx = 0; xx < outWidth; xx++) {
      let s0 = half, s1 = half, s2 = half, s3 = half;
      for (let y = 0; y < ymax; y++) {
        const p = ((y + ymin) * outWidth + xx) * 4, k = vc[k0 + y];
        s0 += temp[p] * k; s1 += temp[p + 1] * k; s2 += temp[p + 2] * k; s3 += temp[p + 3] * k;
      }
      const o = (yy * outWidth + xx) * 4;
      out[o] = clip8(s0); out[o + 1] = clip8(s1); out[o + 2] = clip8(s2); out[o + 3] = clip8(s3);
    }
  }
}

/**
 * Pillow's Image.resize(size, BILINEAR) of RGBA bytes: premultiplied by alpha, resampled across and
 * then down in fixed point (8-bit between the passes), unpremultiplied. Enlarging (the fit's crop is
 * stored at half size) every output pixel has at most three taps per axis: those loops are straight
 * lines (the general loop took 130-300 ms in a fresh worker).
 */
export function resizeRgba(src, width, height, outWidth, outHeight) {
  const pre = premultiplied(src);
  const h = resampleCoefficients(width, outWidth), v = resampleCoefficients(height, outHeight);
  const first = v.bounds[0], last = v.bounds[2 * outHeight - 2] + v.bounds[2 * outHeight - 1];
  const rows = last - first;
  const temp = new Uint8Array(outWidth * rows * 4);
  const out = new Uint8Array(outWidth * outHeight * 4);
  const across = threeTaps(h, outWidth, 4, 0), down = threeTaps(v, outHeight, 4 * outWidth, first);
  if (across) acrossThree(pre, temp, rows, first, width, outWidth, across);
  else acrossAny(pre, temp, rows, first, width, outWidth, h);
  if (down) downThree(temp, out, outWidth, outHeight, down);
  else downAny(temp, out, first, outWidth, outHeight, v);
  unpremultiply(out);
  return out;
}

const toByte = (v) => Math.trunc(Math.min(Math.max(v, 0), 1) * 255 + 0.5);

/**
 * The fitted atlas, RGBA bytes (1024 x 1024, row 0 at v = 0): compose_atlas from the painted atlas
 * (`base`), the painted hair's brightness and cover (`hairLayer`) and the fit's crop (`crop`, RGBA).
 * The same f32 arithmetic per pixel, with what depends on one byte looked up and the commonest pixels
 * (bare skin, the photo where it is opaque) taken from tables: a pixel's cost is then a few loads.
 */
export function composeAtlas(fit, crop, base, hairLayer, spec, step = () => {}) {
  const { head_width: headWidth, hair_level_max: levelMax, crop_scale: cropScale, hair_fade_rows: fadeRows } = spec;
  const size = base.width;
  const skinRef = spec.skin.map(f32), hairRef = spec.hair.map(f32);
  const gain = fit.tone.map((t, c) => f32(f32(t) / skinRef[c]));
  const gainScale = Math.min(1, 1.6 / Math.max(...gain));
  gain.forEach((g, c) => { gain[c] = f32(g * gainScale); });
  const hairGain = fit.hair.map((t, c) => f32(f32(t) / hairRef[c]));
  const hairScale = Math.min(1, 3.0 / Math.max(...hairGain)); // the painted hair is dark: brighten it, keep its hue
  hairGain.forEach((g, c) => { hairGain[c] = f32(g * hairScale); });
  const [x0, y0, x1, y1] = fit.box;
  const boxW = x1 - x0, boxH = y1 - y0;
  const expected = [Math.max(1, pyRound(boxW * cropScale)), Math.max(1, pyRound(boxH * cropScale))];
  if (crop.width !== expected[0] || crop.height !== expected[1]) {
    throw new FaceFileError(`the face model has an invalid texture size ${crop.width}x${crop.height} (expected ${expected[0]}x${expected[1]})`);
  }
  const layer = resizeRgba(crop.data, crop.width, crop.height, boxW, boxH);
  step("resize");
  const unit = Float32Array.from({ length: 256 }, (_, b) => f32(b / 255));
  // hair over the painted forehead above the photo's face, where the photo has hair there (_hair_above)
  const difference = Math.max(...fit.hair.map((h, c) => Math.abs(h - fit.tone[c])));
  const strength = smoothstep(0.06, 0.16, difference);
  const { above, columns } = photoColumns(layer, boxW, y0, y1, unit, size);
  const hairAbove = (x, y) => { // x, y in the box's columns and above the fade's end
    const top = above[x - x0];
    const rise = y <= top - 0.5 * fadeRows ? 1 : f32(smoothstep(f32(top + 0.5 * fadeRows), f32(top - 0.5 * fadeRows), y));
    return f32(f32(strength * rise) * columns[x - x0]);
  };
  let lowestAbove = -1; // no hair above the photo's forehead below this row
  if (strength > 0) for (let x = 0; x < boxW; x++) lowestAbove = Math.max(lowestAbove, above[x] + 0.5 * fadeRows);
  // what depends on one byte, per channel (level: the hair's brightness)
  const hairOf = new Float32Array(768), hairLit = new Float32Array(768), bare = new Uint8Array(768), same = new Uint8Array(256);
  for (let b = 0; b < 256; b++) {
    same[b] = toByte(unit[b]);
    for (let c = 0; c < 3; c++) {
      hairOf[3 * b + c] = f32(hairRef[c] * f32(unit[b] * levelMax));
      hairLit[3 * b + c] = f32(hairOf[3 * b + c] * hairGain[c]);
      bare[3 * b + c] = toByte(f32(unit[b] * gain[c])); // no hair painted, none above: skin * gain
    }
  }
  const out = new Uint8Array(size * size * 4);
  out.set(base.data);
  const rows = { out, hair: hairLayer.data, painting: base.data, layer, unit, hairOf, hairLit, bare, same, above, x0, y0, x1, y1,
    boxW, size, headWidth, fadeRows, g0: gain[0], g1: gain[1], g2: gain[2], hairAbove };
  // a small function, optimised once it has met every kind of pixel: rows of each kind first (the
  // middle of the photo, its top under the hair, the rows above it, the top and bottom), then the rest
  const first = [(y0 + y1) >> 1, y0, y0 + (fadeRows >> 1), y0 - 1, 0, size - 1].filter((y, i, all) => y >= 0 && y < size && all.indexOf(y) === i);
  for (const y of first) composeRow(rows, y, strength > 0 && y < lowestAbove);
  for (let y = 0; y < size; y++) if (!first.includes(y)) composeRow(rows, y, strength > 0 && y < lowestAbove);
  for (const tile of ["lid", "neck"]) { // the lids, neck and ears are skin too
    const [u0, v0, u1, v1] = spec.tiles[tile];
    for (let y = Math.trunc(v0 * size); y < Math.trunc(v1 * size); y++) {
      for (let x = Math.trunc(u0 * size); x < Math.trunc(u1 * size); x++) {
        const o = (y * size + x) * 4;
        for (let c = 0; c < 3; c++) out[o + c] = bare[3 * base.data[o + c] + c];
      }
    }
  }
  return { width: size, height: size, data: out };
}

/** Per column of the photo's box: the first row it covers (alpha over 0.5; `size` if none) and how much of it is there at most. */
function photoColumns(layer, boxW, y0, y1, unit, size) {
  const above = new Float32Array(boxW).fill(size), largest = new Float32Array(boxW), columns = new Float32Array(boxW);
  for (let y = y0; y < y1; y++) { // row by row: the layer's rows in order
    const row = (y - y0) * boxW * 4;
    for (let x = 0; x < boxW; x++) {
      const a = unit[layer[row + 4 * x + 3]];
      if (a > 0.5 && above[x] === size) above[x] = y;
      if (a > largest[x]) largest[x] = a;
    }
  }
  for (let x = 0; x < boxW; x++) columns[x] = f32(smoothstep(0.5, 0.9, largest[x])); // no hard edge where the photo ends
  return { above, columns };
}

/** One row of composeAtlas's head (see there). */
function composeRow(k, y, aboveRow) {
  const { out, hair, painting, layer, unit, hairOf, hairLit, bare, same, above, x0, y0, x1, y1, boxW, size, headWidth, fadeRows, g0, g1, g2 } = k;
  const rowIn = y >= y0 && y < y1;
  for (let x = 0; x < headWidth; x++) {
    const i = (y * headWidth + x) * 4, o = (y * size + x) * 4;
    const inside = rowIn && x >= x0 && x < x1;
    const l = inside ? ((y - y0) * boxW + (x - x0)) * 4 : 0;
    const la = inside ? layer[l + 3] : 0;
    if (la === 255) { // the photo, opaque: v * 0 + its own value
      out[o] = same[layer[l]]; out[o + 1] = same[layer[l + 1]]; out[o + 2] = same[layer[l + 2]];
      continue;
    }
    const pb = hair[i + 1], painted = unit[pb];
    const up = aboveRow && x >= x0 && x < x1 && y < above[x - x0] + 0.5 * fadeRows ? k.hairAbove(x, y) : 0;
    const cover = Math.max(painted, up);
    if (pb === 0 && cover === 0 && la === 0) { // bare skin
      out[o] = bare[3 * painting[o]]; out[o + 1] = bare[3 * painting[o + 1] + 1]; out[o + 2] = bare[3 * painting[o + 2] + 2];
      continue;
    }
    const alpha = unit[la], keep = f32(1 - alpha);
    // the painted head is skin * (1 - painted) + hair * painted: the skin's share is the atlas less
    // the hair, then less what the hair above the photo's forehead covers of it
    const skinShare = painted >= 1 ? 0 : cover > painted ? f32(f32(1 - cover) / f32(1 - painted)) : 1;
    const level = 3 * hair[i];
    for (let c = 0; c < 3; c++) {
      const skin = f32(f32(unit[painting[o + c]] - f32(hairOf[level + c] * painted)) * skinShare);
      let v = f32(f32(skin * (c === 0 ? g0 : c === 1 ? g1 : g2)) + f32(hairLit[level + c] * cover));
      if (la !== 0) v = f32(f32(v * keep) + f32(unit[layer[l + c]] * alpha));
      out[o + c] = toByte(v);
    }
  }
}

/** A file of the export's folder, or an error that names it. */
async function fetched(root, name) {
  const response = await fetch(new URL(name, root));
  if (!response.ok) throw new Error(`cannot load the fitted face's parts: ${name} answered ${response.status}`);
  return response;
}

const files = new Map(); // root's href -> Promise of fetchFittedFiles's answer
const EXPORT_NAMES = ["fitted.bin", "head_hair.webp"]; // what the export names them (fitted.json says)

/**
 * The export's files a fitted face is built from, fetched once by the page: { spec (fitted.json),
 * binary (fitted.bin as sent), hair (head_hair.webp's bytes) }. The page fetches them while the
 * workers start and load their modules, and hands them over (each request to the relay otherwise
 * came after those, one after another: 30-250 ms of a busy machine's build).
 */
export function fetchFittedFiles(root) {
  if (!files.has(root.href)) {
    files.set(root.href, (async () => {
      // the files fitted.json names, asked for with it under the names the export gives them (a
      // round trip fewer); under others, once it has named them
      const bytes = (name) => fetched(root, name).then((r) => r.arrayBuffer());
      const early = Object.fromEntries(EXPORT_NAMES.map((name) => [name, bytes(name)]));
      for (const p of Object.values(early)) p.catch(() => {}); // (one not named is not waited for)
      const spec = await (await fetched(root, "fitted.json")).json();
      const [binary, hair] = await Promise.all([spec.binary.file, spec.texture.hair_layer].map((name) => early[name] ?? bytes(name)));
      return { spec, binary, hair };
    })().catch((e) => { files.delete(root.href); throw e; }));
  }
  return files.get(root.href);
}

/**
 * What the default head's export lacks for a fitted one: fitted.json, fitted.bin, head_hair.webp
 * (from `given`, fetchFittedFiles's answer, where the page fetched them; else fetched here); and the
 * default atlas's pixels (from `atlas`, the page's decoded ImageBitmap of it, where given: a decode
 * fewer, 50-130 ms of a worker's time on a busy machine).
 */
export async function loadFittedParts(base, root, part = "all", atlas = null, given = null) {
  const began = performance.now();
  const spec = given ? given.spec : await (await fetched(root, "fitted.json")).json();
  if (spec.format !== "lipsynch-fitted-face" || spec.version !== 1) throw new Error("fitted.json is not of version 1");
  const arrays = {};
  if (part !== "texture") { // the mesh's parts
    const raw = await inflate(given ? new Response(given.binary) : await fetched(root, spec.binary.file));
    for (const [name, s] of Object.entries(spec.binary.arrays)) arrays[name] = decodeArray(raw, s);
  }
  const loaded = performance.now();
  const ms = (t) => Math.round(t);
  const times = { parts_data: ms(loaded - began) };
  let painted, hair;
  if (part !== "shape") { // both opaque; the hair's decode begun (off this thread) before the atlas is read here
    const hairPixels = given ? imagePixels(new Blob([given.hair], { type: "image/webp" }), { opaque: true, times, name: "hair" })
      : fetchPixels(new URL(spec.texture.hair_layer, root), { opaque: true, times, name: "hair" });
    const atlasPixels = atlas ? opaquePixels(atlas) : fetchPixels(new URL(base.description.texture.file, root), { opaque: true, times, name: "atlas" });
    [hair, painted] = await Promise.all([hairPixels, atlasPixels]);
  }
  times.parts_images = ms(performance.now() - loaded);
  return { spec, arrays, atlas: painted, hair, times };
}

/**
 * The fitted head from `.face` bytes as data: { description, arrays (the model's own), atlas (RGBA
 * bytes) }; `root` is the URL of the export's folder. Runs in the page or in a worker; `part` "shape"
 * builds only the mesh and muscles, "texture" only the atlas (two workers build a head so at once).
 */
export async function buildFitted(bytes, base, root, what, part = "all") {
  const times = {}; // ms per step, for stats() and the benchmarks
  let mark = performance.now();
  const step = (name) => { const now = performance.now(); times[name] = Math.round(10 * (now - mark)) / 10; mark = now; };
  base._fitted ??= loadFittedParts(base, root, part); // once: every fitted head starts from them
  let fitted;
  try { fitted = await base._fitted; } catch (e) { base._fitted = null; throw e; }
  step("parts");
  Object.assign(times, fitted.times);
  const { spec } = fitted;
  const fit = await readFaceFile(bytes, { points: spec.warp.points, headWidth: spec.texture.head_width, what });
  step("read");
  let crop;
  if (part !== "shape") {
    try { crop = await imagePixels(new Blob([fit.tex], { type: "image/webp" })); } catch (e) {
      throw new FaceFileError(`${what} has an invalid texture (not a WebP image)`);
    }
    step("crop");
  }
  // each step is a few hundred ms on a CPU: in the page, let its messages and frames in between them
  const pause = () => new Promise((done) => setTimeout(done, 0));
  await pause();
  mark = performance.now();
  const { description, arrays } = part === "texture" ? {} : fittedModelParts(base, fitted, fit.shape, step);
  await pause();
  mark = performance.now();
  const atlas = part === "shape" ? undefined : composeAtlas(fit, crop, fitted.atlas, fitted.hair, spec.texture, step);
  if (atlas) step("atlas");
  return { description, arrays, atlas, times };
}

// The build runs in two workers where the browser has module workers and OffscreenCanvas (its WebGL2
// decodes the photo's crop), one the mesh and muscles and one the texture, at once on two cores: the
// page's frames and messages go on meanwhile. Elsewhere, or if a worker fails, in the page.
const PARTS = ["shape", "texture"];
const workers = {}; // part -> its Worker, or false where none can run
const pending = new Map();
let nextId = 0;

function buildWorker(part) {
  if (workers[part] !== undefined) return workers[part] || null;
  let worker;
  try {
    if (typeof Worker !== "function" || typeof OffscreenCanvas !== "function") throw new Error("no workers");
    worker = new Worker(new URL("./fitted_worker.js", import.meta.url), { type: "module" });
  } catch (e) {
    workers[part] = false;
    return null;
  }
  worker.onmessage = ({ data }) => { const done = pending.get(data.id); pending.delete(data.id); done?.(data); };
  worker.onerror = (event) => { // it cannot load (no module workers): the page builds from now on
    event.preventDefault?.();
    workers[part] = false;
    for (const [id, done] of pending) if (done.part === part) { pending.delete(id); done({ failed: true }); }
  };
  worker.sentBase = new WeakSet();
  workers[part] = worker;
  return worker;
}

/**
 * What fittedModelParts reads of the default head: its description, rest positions, triangles and
 * articulators (not the whole FaceModel: its other arrays cost the copy to the worker, and a
 * FaceModel made there its set-up, for nothing).
 */
function shapeBase(base) {
  const { description, vertexCount, rest, triangles } = base;
  const articulators = base.articulators.map(({ indices, vectors, magnitudes }) => ({ indices, vectors, magnitudes }));
  return { description, vertexCount, rest, triangles, articulators };
}

function inWorker(bytes, base, root, what, part, atlas = null, given = null) {
  const w = buildWorker(part);
  if (!w) return Promise.resolve({ failed: true });
  const id = ++nextId;
  // no bytes: only get ready (prepareFittedFace); sentAt: on the clock a worker shares (timeOrigin + now)
  const message = { id, bytes, root: root.href, what, part, sentAt: performance.timeOrigin + performance.now() };
  if (!w.sentBase.has(base)) { // the default head, once (the worker keeps it and what it adds)
    message.base = part === "shape" ? shapeBase(base) : { description: base.description }; // the texture needs no mesh
    if (part === "texture" && typeof ImageBitmap === "function" && atlas instanceof ImageBitmap) message.atlas = atlas; // a copy
    if (given) message.files = part === "shape" ? { spec: given.spec, binary: given.binary } : { spec: given.spec, hair: given.hair };
    w.sentBase.add(base);
  }
  return new Promise((done) => { done.part = part; pending.set(id, done); w.postMessage(message); });
}

/**
 * Get ready for a fitted head (the worker started, the default head and the fitted one's parts in it)
 * as the peer joins saying a face will come (js/peer_face.js), or else while its chunks are still
 * coming: the start of playout waits for the head from the first chunk.
 * `atlas`: the default head's atlas as the page decoded it (an ImageBitmap), which the texture's
 * worker then reads rather than decoding its file again. Resolves once the workers were told.
 */
export function prepareFittedFace(base, { baseUrl = "./face/", atlas = null } = {}) {
  const root = new URL(baseUrl, document.baseURI);
  for (const part of PARTS) buildWorker(part); // they start, and load their modules, meanwhile
  const ready = (given) => { for (const part of PARTS) inWorker(null, base, root, "", part, atlas, given); };
  return fetchFittedFiles(root).then(ready, () => ready(null)); // (or they fetch for themselves)
}

/**
 * The peer's fitted head from its `.face` bytes: { model (a FaceModel), atlas (ImageData), where }. `base` is
 * the default head's FaceModel, loaded from `baseUrl` (where the fitted head's parts are too);
 * `worker: false` builds it in the page.
 */
export async function buildFittedFace(bytes, base, { baseUrl = "./face/", what = "the peer's face model", worker = true } = {}) {
  const root = new URL(baseUrl, document.baseURI);
  const began = performance.now();
  const answers = worker ? await Promise.all(PARTS.map((part) => inWorker(bytes, base, root, what, part))) : [];
  const refused = answers.find((a) => a.error && a.error.file);
  if (refused) throw new FaceFileError(refused.error.message);
  const [shape, texture] = answers.map((a) => a.built);
  const inWorkers = Boolean(shape && texture);
  const built = inWorkers // the texture worker's own steps named texture_*, where both have them
    ? { ...shape, atlas: texture.atlas, times: { ...shape.times, ...Object.fromEntries(Object.entries(texture.times).map(([k, v]) => [k in shape.times ? `texture_${k}` : k, v])) } }
    : await buildFitted(bytes, base, root, what); // no workers, or one failed
  const times = { ...built.times, built: Math.round(performance.now() - began) };
  const modelAt = performance.now();
  const model = new FaceModel(built.description, { ...base.arrays, ...built.arrays });
  const { width, height, data } = built.atlas;
  const atlas = new ImageData(new Uint8ClampedArray(data.buffer, data.byteOffset, data.length), width, height);
  times.model = Math.round(performance.now() - modelAt);
  return { model, atlas, where: inWorkers ? "worker" : "page", times };
}
