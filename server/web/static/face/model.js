// The face model of client/face/model.py in the browser: loads face.json + face.bin (written by
// `lipsynch face --export-web`) and turns a pose into vertex positions and normals exactly as
// FaceModel.deform and FaceModel.normals do:
//   1. the muscles' fields (per unit contraction), combined per vertex by the paper's rule:
//      |d| = min{sum |m_i|, max |m_i|} in the direction of sum m_i; then the articulators'
//      fields (tongue, lip tuck: marked "additive") added on top;
//   2. the jaw turns its vertices about the joint's x axis, each by its own weight;
//   3. BLINK turns the upper lids down about the eyes' centres.
// Contractions are clamped to [0, max], the jaw to [closed, max]; a missing or non-finite
// parameter is relaxed; an unknown one is an error.

const DEG = Math.PI / 180;

// Undo the byte planes (and deltas) the exporter stored the arrays as.
export function decodeArray(raw, spec) {
  const count = spec.shape.reduce((a, b) => a * b, 1);
  const width = 4;
  if (spec.bytes !== count * width) throw new Error(`face.bin: ${spec.dtype} array of ${spec.bytes} bytes`);
  const planes = new Uint8Array(raw, spec.offset, spec.bytes);
  const bytes = new Uint8Array(count * width);
  for (let b = 0; b < width; b++) {
    const plane = b * count;
    for (let i = 0; i < count; i++) bytes[i * width + b] = planes[plane + i];
  }
  if (spec.coding === "delta") {
    const deltas = new Int32Array(bytes.buffer);
    const out = new Int32Array(count);
    let acc = 0;
    for (let i = 0; i < count; i++) { acc += deltas[i]; out[i] = acc; }
    return out;
  }
  if (spec.dtype !== "float32") throw new Error(`face.bin: unexpected ${spec.dtype} array`);
  return new Float32Array(bytes.buffer);
}

export async function inflate(response) {
  if (typeof DecompressionStream !== "function") {
    throw new Error("DecompressionStream is not available in this browser: the face's model cannot be unpacked");
  }
  const stream = response.body.pipeThrough(new DecompressionStream("deflate"));
  return new Response(stream).arrayBuffer();
}

async function fetchOk(url) {
  const response = await fetch(url);
  if (!response.ok) throw new Error(`cannot load the face: ${url} answered ${response.status}`);
  return response;
}

export async function loadDescription(base) {
  const description = await (await fetchOk(new URL("face.json", base))).json();
  if (description.format !== "lipsynch-face" || description.version !== 1) {
    throw new Error(`face.json is not a lipsynch face of version 1`);
  }
  return description;
}

export async function loadModel(base, description) {
  const spec = description.binary;
  const raw = await inflate(await fetchOk(new URL(spec.file, base)));
  if (raw.byteLength !== spec.bytes) throw new Error(`face.bin holds ${raw.byteLength} bytes, not ${spec.bytes}`);
  const arrays = {};
  for (const [name, s] of Object.entries(spec.arrays)) arrays[name] = decodeArray(raw, s);
  return new FaceModel(description, arrays);
}

export class FaceModel {
  constructor(description, arrays) {
    this.description = description;
    this.arrays = arrays; // kept: a fitted head (fitted.js) is built from the default one's arrays
    this.vertexCount = description.vertices;
    this.triangleCount = description.triangles;
    this.rest = arrays.positions;
    this.restNormals = arrays.normals;
    this.uvs = arrays.uvs;
    this.material = arrays.material;
    // how much each vertex follows the head's turn, and the point on the neck it turns about
    this.headWeights = arrays.head_weights;
    this.headPivot = description.head.pivot;
    this.triangles = arrays.triangles;
    const pose = description.pose;
    this.parameters = new Set(pose.parameters);
    this.muscles = pose.muscles;
    this.jawName = pose.jaw;
    this.fields = [];
    let start = 0;
    for (const f of description.fields) {
      this.fields.push({
        name: f.name,
        indices: arrays.field_indices.subarray(start, start + f.count),
        vectors: arrays.field_vectors.subarray(3 * start, 3 * (start + f.count)),
        magnitudes: arrays.field_magnitudes.subarray(start, start + f.count),
        additive: Boolean(f.additive),
      });
      start += f.count;
    }
    this.articulators = this.fields.filter((f) => f.additive);
    this.fields = this.fields.filter((f) => !f.additive);
    const jaw = description.jaw;
    const weights = arrays.jaw_weights;
    const jawIdx = [];
    for (let v = 0; v < this.vertexCount; v++) if (weights[v] > jaw.min_weight) jawIdx.push(v);
    this.jawIdx = Int32Array.from(jawIdx);
    this.jawW = Float32Array.from(jawIdx, (v) => weights[v]);
    // how much of the jaw's turn the lip tuck holds back, per jaw vertex (the model's _tuck_hold)
    const hold = new Float32Array(this.vertexCount);
    for (const f of this.articulators) {
      if (f.name !== "LIPTUCK" || !f.magnitudes.length) continue;
      let largest = 0;
      for (const m of f.magnitudes) largest = Math.max(largest, m);
      for (let k = 0; k < f.indices.length; k++) hold[f.indices[k]] = Math.fround(f.magnitudes[k] / largest);
    }
    this.jawHold = Float32Array.from(jawIdx, (v) => hold[v]);
    this.lidIdx = arrays.lid_indices;
    // per eye: its upper lid's vertices and how far each turns at BLINK = 1 (radians)
    this.lids = description.eye_centres.map((centre, eye) => {
      const idx = [];
      const turn = [];
      for (let k = 0; k < this.lidIdx.length; k++) {
        if (arrays.lid_eyes[k] === eye) { idx.push(this.lidIdx[k]); turn.push(arrays.lid_turns[k]); }
      }
      return { centre, idx: Int32Array.from(idx), turn: Float32Array.from(turn) };
    });
    this.positions = new Float32Array(this.rest.length);
    this.normals = new Float32Array(this.restNormals);
    this._total = new Float32Array(this.rest.length);
    this._totalMag = new Float32Array(this.vertexCount);
    this._largest = new Float32Array(this.vertexCount);
    this._prepareNormals();
  }

  // The vertices muscles, jaw or lids can move, their neighbours (whose normals change), and the
  // triangles that touch those.
  _prepareNormals() {
    const n = this.vertexCount;
    const moving = new Uint8Array(n);
    const touched = new Uint8Array(n);
    for (const f of this.fields) for (const v of f.indices) { moving[v] = 1; touched[v] = 1; }
    for (const f of this.articulators) for (const v of f.indices) moving[v] = 1;
    this.fieldVertices = Int32Array.from(touched.reduce((acc, t, v) => (t && acc.push(v), acc), []));
    for (const v of this.jawIdx) moving[v] = 1;
    for (const v of this.lidIdx) moving[v] = 1;
    const tris = this.triangles;
    const affected = new Uint8Array(n);
    for (let t = 0; t < tris.length; t += 3) {
      if (moving[tris[t]] || moving[tris[t + 1]] || moving[tris[t + 2]]) {
        affected[tris[t]] = 1; affected[tris[t + 1]] = 1; affected[tris[t + 2]] = 1;
      }
    }
    const needed = [];
    for (let t = 0; t < tris.length; t += 3) {
      if (affected[tris[t]] || affected[tris[t + 1]] || affected[tris[t + 2]]) needed.push(tris[t], tris[t + 1], tris[t + 2]);
    }
    this.normalTris = Int32Array.from(needed);
    const list = [];
    for (let v = 0; v < n; v++) if (affected[v]) list.push(v);
    this.affected = Int32Array.from(list);
    this._sums = new Float64Array(3 * n);
  }

  // The pose with every parameter present and within the model's range.
  clean(pose) {
    const unknown = Object.keys(pose).filter((k) => !this.parameters.has(k)).sort();
    if (unknown.length) throw new Error(`unknown pose parameter(s): ${unknown.join(", ")}`);
    const limits = this.description.pose;
    const out = {};
    for (const name of this.muscles) {
      const v = Number(pose[name] ?? 0);
      out[name] = Number.isFinite(v) ? Math.min(Math.max(v, 0), limits.contraction_max) : 0;
    }
    const jaw = Number(pose[this.jawName] ?? limits.jaw_closed);
    out[this.jawName] = Number.isFinite(jaw) ? Math.min(Math.max(jaw, limits.jaw_closed), limits.jaw_max)
      : limits.jaw_closed;
    return out;
  }

  // The model's jaw rotation (degrees past closed) for a paper jaw angle: the exported curve.
  jawDegrees(paperJaw) {
    const { curve_from: from, curve_step: step, curve_degrees: curve } = this.description.jaw;
    const x = Math.max(0, (paperJaw - from) / step);
    const i = Math.min(Math.floor(x), curve.length - 2);
    const frac = Math.min(x - i, 1);
    return curve[i] + (curve[i + 1] - curve[i]) * frac;
  }

  // Posed positions for `pose` (in this.positions, returned).
  deform(pose) {
    const p = this.clean(pose);
    const out = this.positions;
    out.set(this.rest);
    const total = this._total;
    const totalMag = this._totalMag;
    const largest = this._largest;
    for (const v of this.fieldVertices) {
      total[3 * v] = 0; total[3 * v + 1] = 0; total[3 * v + 2] = 0; totalMag[v] = 0; largest[v] = 0;
    }
    for (const f of this.fields) {
      const c = p[f.name] ?? 0;
      if (c === 0 || f.indices.length === 0) continue;
      const a = Math.abs(c);
      const { indices, vectors, magnitudes } = f;
      for (let k = 0; k < indices.length; k++) {
        const v = indices[k];
        total[3 * v] += c * vectors[3 * k];
        total[3 * v + 1] += c * vectors[3 * k + 1];
        total[3 * v + 2] += c * vectors[3 * k + 2];
        const m = a * magnitudes[k];
        totalMag[v] += m;
        if (m > largest[v]) largest[v] = m;
      }
    }
    for (const v of this.fieldVertices) {
      const x = total[3 * v], y = total[3 * v + 1], z = total[3 * v + 2];
      const length = Math.sqrt(x * x + y * y + z * z);
      if (!(length > 1e-12)) continue;
      const scale = Math.min(totalMag[v], largest[v]) / length;
      out[3 * v] += x * scale; out[3 * v + 1] += y * scale; out[3 * v + 2] += z * scale;
    }
    for (const f of this.articulators) {
      const c = p[f.name] ?? 0;
      if (!(c > 0)) continue;
      const { indices, vectors } = f;
      for (let k = 0; k < indices.length; k++) {
        const i = 3 * indices[k];
        out[i] += c * vectors[3 * k]; out[i + 1] += c * vectors[3 * k + 1]; out[i + 2] += c * vectors[3 * k + 2];
      }
    }
    const angle = this.jawDegrees(p[this.jawName]) * DEG;
    const tuck = p.LIPTUCK ?? 0; // the tucked lip stays against the upper incisors (v opens the jaw)
    if (angle > 0) {
      rotateX(out, this.jawIdx, this.description.jaw.pivot,
        tuck > 0 ? (k) => angle * (this.jawW[k] * Math.fround(1 - tuck * this.jawHold[k])) : (k) => angle * this.jawW[k]);
    }
    const blink = p.BLINK ?? 0;
    if (blink > 0) {
      for (const lid of this.lids) rotateX(out, lid.idx, lid.centre, (k) => lid.turn[k] * blink);
    }
    return out;
  }

  // Vertex normals of `positions` (from deform): recomputed near what moves, rest normals elsewhere.
  computeNormals(positions) {
    const out = this.normals;
    const sums = this._sums;
    const tris = this.normalTris;
    for (const v of this.affected) { sums[3 * v] = 0; sums[3 * v + 1] = 0; sums[3 * v + 2] = 0; }
    for (let t = 0; t < tris.length; t += 3) {
      const i0 = 3 * tris[t], i1 = 3 * tris[t + 1], i2 = 3 * tris[t + 2];
      const ax = positions[i1] - positions[i0], ay = positions[i1 + 1] - positions[i0 + 1];
      const az = positions[i1 + 2] - positions[i0 + 2];
      const bx = positions[i2] - positions[i0], by = positions[i2 + 1] - positions[i0 + 1];
      const bz = positions[i2 + 2] - positions[i0 + 2];
      const nx = ay * bz - az * by, ny = az * bx - ax * bz, nz = ax * by - ay * bx;
      for (const i of [i0, i1, i2]) { sums[i] += nx; sums[i + 1] += ny; sums[i + 2] += nz; }
    }
    for (const v of this.affected) {
      const x = sums[3 * v], y = sums[3 * v + 1], z = sums[3 * v + 2];
      const length = Math.sqrt(x * x + y * y + z * z);
      if (length < 1e-12) {  // grid poles: keep the rest normal
        out[3 * v] = this.restNormals[3 * v]; out[3 * v + 1] = this.restNormals[3 * v + 1];
        out[3 * v + 2] = this.restNormals[3 * v + 2];
      } else {
        out[3 * v] = x / length; out[3 * v + 1] = y / length; out[3 * v + 2] = z / length;
      }
    }
    return out;
  }
}

// Turn points[idx] about the x axis through `centre`: positive angles move the front down.
function rotateX(points, idx, centre, angleOf) {
  const cy = centre[1], cz = centre[2];
  for (let k = 0; k < idx.length; k++) {
    const i = 3 * idx[k];
    const dy = points[i + 1] - cy, dz = points[i + 2] - cz;
    const a = angleOf(k);
    const c = Math.cos(a), s = Math.sin(a);
    points[i + 1] = cy + dy * c - dz * s;
    points[i + 2] = cz + dy * s + dz * c;
  }
}

/**
 * A coarser mesh over the same vertices (the muscles move what is kept as before): each vertex joined,
 * along the mesh's edges, to a kept one within `radius` (so the lips either side of their parting line
 * never merge; rims kept first), or, where the surface is flat (`normals`: the rest normals), within
 * FLAT_REACH radii; triangles whose corners merged dropped. `ends`: the draw's ranges.
 */
// Flat: within FLAT_DEPTH radii of the kept vertex's tangent plane, the normals less than ~11 degrees
// apart, neither on a rim nor facing within ~9 degrees of sideways (the outline, as the camera sees the
// face at rest: |normal z| < OUTLINE_Z). On a CPU rasteriser a frame's cost is mostly its triangles;
// curved parts (lids, ears, nose, lips) and the outline keep the finer mesh, cheeks, brow and neck go coarser.
const FLAT_REACH = 3, FLAT_DEPTH = 0.1, FLAT_COS = 0.98, OUTLINE_Z = 0.15;
const edgeGraphs = new WeakMap(); // triangles -> their edges, shared by every radius

// Each vertex's neighbours along the mesh's edges (start/next) and which lie on a rim.
function edgeGraph(triangles, n) {
  if (edgeGraphs.has(triangles)) return edgeGraphs.get(triangles);
  const keys = new Uint32Array(triangles.length); // edges as a * n + b, a < b, sorted: a rim's once
  for (let t = 0; t < triangles.length; t += 3) {
    for (let k = 0; k < 3; k++) {
      const a = triangles[t + k], b = triangles[t + (k + 1) % 3];
      keys[t + k] = a < b ? a * n + b : b * n + a;
    }
  }
  keys.sort();
  const start = new Int32Array(n + 1), rim = new Uint8Array(n), pairs = [];
  for (let i = 0; i < keys.length; i++) {
    if (i && keys[i] === keys[i - 1]) continue;
    const a = Math.floor(keys[i] / n), b = keys[i] % n;
    if (keys[i + 1] !== keys[i]) rim[a] = rim[b] = 1;
    pairs.push(a, b);
    start[a + 1]++; start[b + 1]++;
  }
  for (let v = 0; v < n; v++) start[v + 1] += start[v];
  const next = new Int32Array(start[n]), fill = start.slice(0, n);
  for (let i = 0; i < pairs.length; i += 2) { next[fill[pairs[i]]++] = pairs[i + 1]; next[fill[pairs[i + 1]]++] = pairs[i]; }
  const graph = { start, next, rim };
  edgeGraphs.set(triangles, graph);
  return graph;
}

export function coarserTriangles(positions, normals, triangles, ends, radius) {
  const n = positions.length / 3;
  const { start, next, rim } = edgeGraph(triangles, n);
  const kept = new Int32Array(n).fill(-1), r2 = radius * radius, stack = [];
  const far2 = r2 * FLAT_REACH * FLAT_REACH, depth = FLAT_DEPTH * radius;
  const flat = (v, w, dx, dy, dz) => !rim[v] && !rim[w]
    && Math.abs(normals[3 * v + 2]) >= OUTLINE_Z && Math.abs(normals[3 * w + 2]) >= OUTLINE_Z
    && Math.abs(dx * normals[3 * v] + dy * normals[3 * v + 1] + dz * normals[3 * v + 2]) <= depth
    && normals[3 * v] * normals[3 * w] + normals[3 * v + 1] * normals[3 * w + 1] + normals[3 * v + 2] * normals[3 * w + 2] >= FLAT_COS;
  for (const pass of [1, 0]) {
    for (let v = 0; v < n; v++) {
      if (rim[v] !== pass || kept[v] >= 0) continue;
      kept[v] = v;
      stack.push(v);
      while (stack.length) {
        const u = stack.pop();
        for (let k = start[u]; k < start[u + 1]; k++) {
          const w = next[k];
          if (kept[w] >= 0) continue;
          const dx = positions[3 * w] - positions[3 * v], dy = positions[3 * w + 1] - positions[3 * v + 1];
          const dz = positions[3 * w + 2] - positions[3 * v + 2];
          const d2 = dx * dx + dy * dy + dz * dz;
          if (d2 <= r2 || (d2 <= far2 && flat(v, w, dx, dy, dz))) { kept[w] = v; stack.push(w); }
        }
      }
    }
  }
  const out = new triangles.constructor(triangles.length), newEnds = [];
  let at = 0, from = 0;
  for (const end of ends) {
    for (let t = 3 * from; t < 3 * end; t += 3) {
      const a = kept[triangles[t]], b = kept[triangles[t + 1]], c = kept[triangles[t + 2]];
      if (a === b || b === c || a === c) continue;
      out[at++] = a; out[at++] = b; out[at++] = c;
    }
    newEnds.push(at / 3);
    from = end;
  }
  return { triangles: out.slice(0, at), ends: newEnds };
}
