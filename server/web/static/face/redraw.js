// Which part of the frame a new pose changes. A CPU rasteriser (SwiftShader, llvmpipe) spends most of
// a frame shading pixels, and while a person talks with their head still only the mouth, the jaw and
// now and then the lids and brows move: the face keeps its last frame and draws again only the
// rectangle that holds every triangle a changed vertex touches, before and after the change. Within
// that rectangle every triangle is drawn in the usual order, so its pixels are those of a whole frame.
// Pure: the caller passes the arrays and the projection.

/** Past this share of the frame a whole frame is drawn: the rectangle would save little. */
export const MOST_OF_FRAME = 0.6;
/** Buffer pixels around the rectangle: a triangle's edge pixels, rounding. */
const MARGIN = 2;

/**
 * Project the vertices flagged in `want` (positions `p`, xyz) with the column-major 4x4 `vp` into
 * buffer pixels of a `width` x `height` frame, growing `box` ([x0, y0, x1, y1]); false if one lies at
 * or behind the eye. `turn(i, p, out)` places vertex i as the vertex shader does (the head's turn).
 */
function grow(box, p, want, vp, width, height, turn) {
  const q = [0, 0, 0];
  for (let i = 0; i < want.length; i++) {
    if (!want[i]) continue;
    turn(i, p, q);
    const w = vp[3] * q[0] + vp[7] * q[1] + vp[11] * q[2] + vp[15];
    if (!(w > 1e-6)) return false;
    const x = ((vp[0] * q[0] + vp[4] * q[1] + vp[8] * q[2] + vp[12]) / w + 1) * 0.5 * width;
    const y = ((vp[1] * q[0] + vp[5] * q[1] + vp[9] * q[2] + vp[13]) / w + 1) * 0.5 * height;
    if (x < box[0]) box[0] = x;
    if (y < box[1]) box[1] = y;
    if (x > box[2]) box[2] = x;
    if (y > box[3]) box[3] = y;
  }
  return true;
}

/** The head's turn as the face's vertex shader applies it: `head` a row-major 3x3 or null. */
export function headTurn(head, pivot, weights) {
  if (!head) return (i, p, out) => { out[0] = p[3 * i]; out[1] = p[3 * i + 1]; out[2] = p[3 * i + 2]; };
  return (i, p, out) => {
    const x = p[3 * i], y = p[3 * i + 1], z = p[3 * i + 2], w = weights[i];
    const dx = x - pivot[0], dy = y - pivot[1], dz = z - pivot[2];
    out[0] = x + w * (head[0] * dx + head[1] * dy + head[2] * dz + pivot[0] - x);
    out[1] = y + w * (head[3] * dx + head[4] * dy + head[5] * dz + pivot[1] - y);
    out[2] = z + w * (head[6] * dx + head[7] * dy + head[8] * dz + pivot[2] - z);
  };
}

/**
 * The rectangle ([x, y, w, h] buffer pixels from the bottom left, as gl.scissor takes it) to draw again
 * when the vertices go from `before` to `after` (positions and normals, xyz each), or "none" when
 * nothing changed, or null when a whole frame is the better draw. `triangles` the indices drawn,
 * `touched` a Uint8Array of the vertex count to work in, `vp` the view-projection (column-major),
 * `turn` headTurn's.
 */
export function changedRect({ before, after, triangles, touched, vp, width, height, turn }) {
  const [p0, n0] = before, [p1, n1] = after;
  const count = touched.length;
  const moved = new Uint8Array(count);
  let any = false;
  for (let i = 0, k = 0; i < count; i++, k += 3) {
    if (p0[k] !== p1[k] || p0[k + 1] !== p1[k + 1] || p0[k + 2] !== p1[k + 2] ||
        n0[k] !== n1[k] || n0[k + 1] !== n1[k + 1] || n0[k + 2] !== n1[k + 2]) { moved[i] = 1; any = true; }
  }
  if (!any) return "none";
  touched.fill(0); // every corner of a triangle with a changed corner: its pixels change
  for (let t = 0; t < triangles.length; t += 3) {
    const a = triangles[t], b = triangles[t + 1], c = triangles[t + 2];
    if (moved[a] || moved[b] || moved[c]) { touched[a] = 1; touched[b] = 1; touched[c] = 1; }
  }
  const box = [Infinity, Infinity, -Infinity, -Infinity];
  if (!grow(box, p0, touched, vp, width, height, turn) || !grow(box, p1, touched, vp, width, height, turn)) return null;
  if (!(box[2] >= box[0])) return "none"; // only vertices no drawn triangle uses
  const x0 = Math.max(0, Math.floor(box[0]) - MARGIN), y0 = Math.max(0, Math.floor(box[1]) - MARGIN);
  const x1 = Math.min(width, Math.ceil(box[2]) + MARGIN), y1 = Math.min(height, Math.ceil(box[3]) + MARGIN);
  if (x1 <= x0 || y1 <= y0) return "none"; // all of it outside the frame
  if ((x1 - x0) * (y1 - y0) > MOST_OF_FRAME * width * height) return null;
  return [x0, y0, x1 - x0, y1 - y0];
}
