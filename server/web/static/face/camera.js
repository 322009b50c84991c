// The camera of client/face/camera.py: an orbit about the face and a perspective projection.
// Its parameters come from face.json, so both ends frame the face the same way.

const DEG = Math.PI / 180;

function normalize(v) {
  const n = Math.hypot(v[0], v[1], v[2]);
  return [v[0] / n, v[1] / n, v[2] / n];
}

function cross(a, b) {
  return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
}

export class Camera {
  constructor({ yaw_deg, pitch_deg, distance, target, fov_deg, near, far }) {
    Object.assign(this, { yaw_deg, pitch_deg, distance, target, fov_deg, near, far });
  }

  eye() {
    const yaw = this.yaw_deg * DEG;
    const pitch = this.pitch_deg * DEG;
    const t = this.target;
    const d = this.distance;
    return [t[0] + d * Math.sin(yaw) * Math.cos(pitch), t[1] + d * Math.sin(pitch),
      t[2] + d * Math.cos(yaw) * Math.cos(pitch)];
  }

  // Is the camera within `degrees` of straight ahead (+z)? Then the backward-facing triangles can be skipped.
  // With `head` (a row-major 3x3 turn of the head, head.js), whether it is near the turned head's front.
  isFrontal(degrees, head = null) {
    const e = this.eye();
    const ahead = normalize([e[0] - this.target[0], e[1] - this.target[1], e[2] - this.target[2]]);
    const z = head ? head[2] * ahead[0] + head[5] * ahead[1] + head[8] * ahead[2] : ahead[2];
    return z > Math.cos(degrees * DEG);
  }

  // projection(aspect) @ view(), column-major, as uniformMatrix4fv takes it.
  viewProjection(aspect) {
    const eye = this.eye();
    const f = normalize([this.target[0] - eye[0], this.target[1] - eye[1], this.target[2] - eye[2]]);
    const s = normalize(cross(f, [0, 1, 0]));
    const u = cross(s, f);
    const rows = [s, u, [-f[0], -f[1], -f[2]]];
    const view = [];  // row-major 4x4
    for (const r of rows) view.push([r[0], r[1], r[2], -(r[0] * eye[0] + r[1] * eye[1] + r[2] * eye[2])]);
    view.push([0, 0, 0, 1]);
    const t = 1 / Math.tan(this.fov_deg * DEG / 2);
    const n = this.near;
    const fa = this.far;
    const proj = [
      [t / aspect, 0, 0, 0],
      [0, t, 0, 0],
      [0, 0, (fa + n) / (n - fa), 2 * fa * n / (n - fa)],
      [0, 0, -1, 0],
    ];
    const out = new Float32Array(16);
    for (let i = 0; i < 4; i++) {
      for (let j = 0; j < 4; j++) {
        let sum = 0;
        for (let k = 0; k < 4; k++) sum += proj[i][k] * view[k][j];
        out[j * 4 + i] = sum;
      }
    }
    return out;
  }
}
