// Matrix-vector products for the recogniser's network (recogniser.js) in WebAssembly SIMD, four
// float32 lanes at a time: several times the speed of the plain-JS loop, which keeps the page's
// analysis well inside its 10 ms a frame on a slow or busy machine. The module is one short loop nest,
// so it is assembled here from its bytes rather than shipped as a binary nobody can read:
//
//   (func $matvec (param $x i32) (param $w i32) (param $y i32) (param $n i32) (param $m i32)
//     ;; byte addresses; n floats a row (a multiple of 4), m rows, w row-major (m, n)
//     for each of the m rows: acc = 0; for i < n step 4: acc += load4(x + 4 i) * load4(w); w += 16
//                             store y (acc[0] + acc[1]) + (acc[2] + acc[3]); y += 4)
//
// The weights and the layers' inputs live in one WebAssembly.Memory (`SimdArena`), sized once so it
// never grows: a growing memory would detach every Float32Array view on it.

const leb = (n) => {
  const out = [];
  do {
    let b = n & 0x7f;
    n >>>= 7;
    if (n) b |= 0x80;
    out.push(b);
  } while (n);
  return out;
};
const name = (s) => [s.length, ...Array.from(s, (c) => c.charCodeAt(0))];
const section = (id, bytes) => [id, ...leb(bytes.length), ...bytes];
const simd = (op) => [0xfd, ...leb(op)];
const [LOCAL_GET, LOCAL_SET, I32_CONST, I32_ADD, I32_SUB, I32_SHL, I32_EQZ, I32_GE_U, F32_ADD, F32_STORE] = [
  0x20, 0x21, 0x41, 0x6a, 0x6b, 0x74, 0x45, 0x4f, 0x92, 0x38,
];
const [V128_LOAD, V128_CONST, F32X4_EXTRACT, F32X4_ADD, F32X4_MUL] = [0, 12, 31, 228, 230];
const [BLOCK, LOOP, BR_IF, BR, END, VOID] = [0x02, 0x03, 0x0d, 0x0c, 0x0b, 0x40];
const [X, W, Y, N, M, ACC, STOP, XI] = [0, 1, 2, 3, 4, 5, 6, 7]; // parameters, then locals
const lane = (i) => [LOCAL_GET, ACC, ...simd(F32X4_EXTRACT), i];
const step = (local, by) => [LOCAL_GET, local, I32_CONST, by, I32_ADD, LOCAL_SET, local];

const BODY = [
  2, 1, 0x7b, 2, 0x7f, // locals: acc v128; stop, xi i32
  LOCAL_GET, X, LOCAL_GET, N, I32_CONST, 2, I32_SHL, I32_ADD, LOCAL_SET, STOP,
  BLOCK, VOID, LOOP, VOID, // each row
  LOCAL_GET, M, I32_EQZ, BR_IF, 1,
  ...simd(V128_CONST), ...new Array(16).fill(0), LOCAL_SET, ACC,
  LOCAL_GET, X, LOCAL_SET, XI,
  BLOCK, VOID, LOOP, VOID, // each four floats of the row
  LOCAL_GET, XI, LOCAL_GET, STOP, I32_GE_U, BR_IF, 1,
  LOCAL_GET, ACC,
  LOCAL_GET, XI, ...simd(V128_LOAD), 2, 0,
  LOCAL_GET, W, ...simd(V128_LOAD), 2, 0,
  ...simd(F32X4_MUL), ...simd(F32X4_ADD), LOCAL_SET, ACC,
  ...step(XI, 16), ...step(W, 16),
  BR, 0, END, END,
  LOCAL_GET, Y, ...lane(0), ...lane(1), F32_ADD, ...lane(2), ...lane(3), F32_ADD, F32_ADD, F32_STORE, 2, 0,
  ...step(Y, 4),
  LOCAL_GET, M, I32_CONST, 1, I32_SUB, LOCAL_SET, M,
  BR, 0, END, END,
  END,
];

/** The module's bytes: one function `matvec`, the memory imported as env.mem. */
export const MATVEC_MODULE = Uint8Array.from([
  0x00, 0x61, 0x73, 0x6d, 1, 0, 0, 0,
  ...section(1, [1, 0x60, 5, 0x7f, 0x7f, 0x7f, 0x7f, 0x7f, 0]), // (i32 x5) -> ()
  ...section(2, [1, ...name("env"), ...name("mem"), 2, 0, 1]), // memory, at least one page
  ...section(3, [1, 0]),
  ...section(7, [1, ...name("matvec"), 0, 0]),
  ...section(10, [1, ...leb(BODY.length), ...BODY]),
]);

/** True where this engine runs WebAssembly with SIMD (every current browser; not some old ones). */
export function simdAvailable() {
  try {
    return typeof WebAssembly === "object" && WebAssembly.validate(MATVEC_MODULE);
  } catch {
    return false;
  }
}

/**
 * Float32Arrays carved out of one WebAssembly memory, and `matvec(x, xa, w, y, n, m)` over them:
 * y[o] = sum_i x[xa + i] * w[o n + i] for o < m, accumulated in float32 four lanes at a time.
 */
export class SimdArena {
  constructor(floats) {
    const pages = Math.ceil((4 * floats + 16 * 64) / 65536) + 1;
    this.memory = new WebAssembly.Memory({ initial: pages, maximum: pages });
    const instance = new WebAssembly.Instance(new WebAssembly.Module(MATVEC_MODULE), { env: { mem: this.memory } });
    const wasm = instance.exports.matvec;
    this.used = 0;
    this.capacity = pages * 65536;
    this.matvec = (x, xa, w, y, n, m) => wasm(x.byteOffset + 4 * xa, w.byteOffset, y.byteOffset, n, m);
  }

  /** A zeroed Float32Array of n floats in the memory, 16-byte aligned. */
  alloc(n) {
    const at = this.used;
    this.used = at + Math.ceil((4 * n) / 16) * 16;
    if (this.used > this.capacity) throw new Error(`the recogniser's arena is too small (${this.used} > ${this.capacity} bytes)`);
    return new Float32Array(this.memory.buffer, at, n);
  }
}
