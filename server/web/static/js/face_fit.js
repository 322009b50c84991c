// The peer's face follows the size the layout gives its canvas (style.css: as large as the window lets
// a 4:3 picture be, from a phone to a desktop): its drawing buffer is sized to the element whenever the
// element's size changes, so the picture is never stretched, and the pose shown is drawn again at once
// (a resize clears a WebGL canvas). On a renderer that draws on the CPU the buffer is also capped at the
// pixels of a 640x480 face (times the page's scale): a larger window shows the face larger, scaled up
// by the compositor, for the same cost per frame.

import { SIZES } from "./render_scale.js";

/** The CSS size beyond which a CPU renderer's drawing buffer stops growing. */
export const SOFTWARE_CAP = [640, 480];

/**
 * The drawing buffer for an element of `cssWidth` x `cssHeight`: times the pixel ratio and `scale`, and
 * with `cap` ([w, h] CSS pixels, or null) first shrunk, keeping its shape, to fit within the cap.
 */
export function bufferSize(cssWidth, cssHeight, ratio, scale, cap = null) {
  let w = cssWidth, h = cssHeight;
  if (cap !== null) {
    const k = Math.min(1, cap[0] / w, cap[1] / h);
    w *= k;
    h *= k;
  }
  const r = Math.max(0.1, ratio * scale);
  return [Math.max(1, Math.round(w * r)), Math.max(1, Math.round(h * r))];
}

/**
 * Keep `face` (createFace's) sized to `canvas`: `scale` the page's drawing scale, `software` whether the
 * renderer draws on the CPU, `redraw()` draws the frame on screen again after a resize. The returned
 * `fit` has `fit.reduce(share)`: draw at `share` of each side of that size (js/render_scale.js), and
 * `fit.full`, the size at share 1.
 */
export function fitFace(canvas, face, { scale = 1, software = false, redraw = () => {} } = {}) {
  let share = 1;
  // the meshes of every size the page may step down to, built while idle: built in the frame that first
  // drew at a size, each made that frame 24-29 ms longer on SwiftShader, just when frames came late
  const idle = (f) => (globalThis.requestIdleCallback ? requestIdleCallback(f) : setTimeout(f, 50));
  const prepare = (heights) => { for (const h of heights) idle(() => face.prepare?.(h)); };
  const fit = () => {
    const box = canvas.getBoundingClientRect();
    const size = (k) => bufferSize(box.width || 640, box.height || 480, devicePixelRatio || 1, k, software ? SOFTWARE_CAP : null);
    if (String(size(scale)) !== String(fit.full)) prepare(SIZES.map((k) => size(scale * k)[1]));
    fit.full = size(scale);
    const [w, h] = size(scale * share);
    if (w === canvas.width && h === canvas.height) return;
    face.resize(w, h);
    redraw();
  };
  fit.reduce = (k) => { share = k; fit(); };
  fit();
  new ResizeObserver(fit).observe(canvas);
  return fit;
}
