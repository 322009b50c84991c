// Expression weights from face landmarks, against the caller's own neutral face (client/camera/
// expression.py, step for step: the same basis, correction, calibration, smoothing and dead zone, so a
// page and a Python party read one face alike; tests/test_web_camera.py checks the two agree).
//
// Each frame is aligned onto the neutral face (the per-coordinate median of the first `calibrationS` s
// of frames with a face) by a similarity on the rigid points; the motion of the brows, lids, mouth and
// chin, in eye distances, is explained by bounded ridge least squares as a sum of what each expression
// does to the default head (camera_basis.json's columns, speech and view columns thrown away), read
// through the basis's learned linear correction. The neutral mouth and chin are the calibration's frames
// with the lips closed (a caller may speak from the start), taken again over the first 10 s (a caller may
// smile as the call starts). The head's pose in its first frames (each angle's
// median) is taken for level, facing the screen;
// while calibrating, from its 4th frame, only a blink is read, against the median of the frames so far.
// While the lips open and close (speech: `SpeechGate`), the expressions read from the mouth may fall but
// not rise, so a talker's lips are not read as smiles, sadness or anger.

import { RIGID_POINTS, headPose, similarity } from "./page_camera_pose.js";

export const EXPRESSIONS = ["smile", "surprise", "frown", "sadness", "anger", "blink"];
/** Those the learned correction reads (not the frown, but the corrugator it shares with anger:
 * expression.CORRECTED), and anger's share of the corrugator that makes it all a frown's, all anger's
 * (expression.ANGER_SHARE). */
export const CORRECTED = ["smile", "surprise", "sadness", "anger", "blink", "corrugator"];
export const ANGER_SHARE = [0.4, 0.6];

/** [frown, anger] from the corrugator's pull and the anger read (expression.split_brows). */
export function splitBrows(anger, corrugator) {
  const [lo, hi] = ANGER_SHARE;
  const share = Math.min(Math.max((anger / Math.max(corrugator, 1e-6) - lo) / (hi - lo), 0), 1);
  return [corrugator * (1 - share), corrugator * share];
}
/** Frames of calibration after which a blink is read against the median of those so far. */
export const PROVISIONAL_FRAMES = 4;
/** What the mouth's evidence drives, which speech does not start (expression.MOUTH_EXPRESSIONS). */
export const MOUTH_EXPRESSIONS = ["smile", "sadness", "anger"];
/** The inner lips' points (upper, lower), and what counts as speech (expression.SPEECH_*). */
const INNER_LIPS = [13, 14];
export const SPEECH_PROMINENCE = 0.06, SPEECH_WINDOW_S = 0.5, SPEECH_HANG_S = 0.8;
/** The mouth's and chin's feature points, whose neutral is the calibration's frames with the lips closed
 * (a gap under CLOSED_GAP eye distances), or where fewer than CLOSED_SHARE of them are, that share with
 * the lips closest, at least 3 (expression.MOUTH_POINTS, CLOSED_GAP, CLOSED_SHARE). */
export const MOUTH_POINTS = [61, 291, 0, 17, 13, 14, 37, 267, 84, 314, 40, 270, 91, 321, 78, 308, 152];
export const CLOSED_GAP = 0.02;
export const CLOSED_SHARE = 0.2;
/** After the first calibration, only frames with the head within this of level (degrees of yaw and pitch)
 * go into the neutral taken again at `settleS` (expression.FRONTAL_DEG). */
export const FRONTAL_DEG = 4;

/** The basis as the relay serves it (`/vendor/camera_basis.json`, client/camera/camera_basis.json). */
export class Basis {
  constructor(data) {
    this.columns = data.columns;
    this.featurePoints = data.feature_points;
    const rows = 2 * this.featurePoints.length;
    this.matrix = Array.from({ length: rows }, (_, r) => this.columns.map((c) => data.displacements[c][r])); // (rows, columns)
    this.canonical = Float64Array.from(data.canonical.flat());
    this.correction = data.correction ?? null; // (features, CORRECTED)
  }
}

function eyeDistance(points) {
  return Math.hypot(points[3 * 263] - points[3 * 33], points[3 * 263 + 1] - points[3 * 33 + 1]);
}

/** `points` moved onto `reference` by the similarity of their rigid points (flat, all points). */
function aligned(points, reference) {
  const { scale, rot, shift } = similarity(points, reference, RIGID_POINTS);
  const out = new Float64Array(points.length);
  for (let i = 0; i < points.length; i += 3) {
    const x = points[i], y = points[i + 1], z = points[i + 2];
    for (let d = 0; d < 3; d++) out[i + d] = scale * (rot[d][0] * x + rot[d][1] * y + rot[d][2] * z) + shift[d];
  }
  return out;
}

/** How the feature points moved from `neutral`, in the neutral face's frame and eye distances. */
export function displacement(points, neutral, featurePoints) {
  const moved = aligned(points, neutral);
  const eye = Math.max(eyeDistance(neutral), 1e-6);
  const out = new Float64Array(2 * featurePoints.length);
  featurePoints.forEach((p, k) => {
    out[2 * k] = (moved[3 * p] - neutral[3 * p]) / eye;
    out[2 * k + 1] = (moved[3 * p + 1] - neutral[3 * p + 1]) / eye;
  });
  return out;
}

/** argmin |A w - b|^2 + ridge |w|^2 with 0 <= w <= upper, by coordinate descent (expression.bounded_ridge). */
export function boundedRidge(a, b, ridge, upper = 1, sweeps = 40) {
  const rows = a.length, cols = a[0].length;
  const gram = Array.from({ length: cols }, () => new Float64Array(cols));
  const rhs = new Float64Array(cols);
  for (let i = 0; i < cols; i++) {
    for (let j = 0; j < cols; j++) {
      let s = 0;
      for (let r = 0; r < rows; r++) s += a[r][i] * a[r][j];
      gram[i][j] = s + (i === j ? ridge : 0);
    }
    let s = 0;
    for (let r = 0; r < rows; r++) s += a[r][i] * b[r];
    rhs[i] = s;
  }
  const w = new Float64Array(cols);
  for (let sweep = 0; sweep < sweeps; sweep++) {
    for (let k = 0; k < cols; k++) {
      let dot = 0;
      for (let j = 0; j < cols; j++) dot += gram[k][j] * w[j];
      const rest = rhs[k] - dot + gram[k][k] * w[k];
      w[k] = Math.min(Math.max(rest / gram[k][k], 0), upper);
    }
  }
  return w;
}

/** What the learned correction reads (expression.correction_features), a constant among the pose's terms. */
export function correctionFeatures(weights, moved, pose) {
  const y = pose.yaw / 10, p = pose.pitch / 10, r = pose.roll / 10;
  const terms = [1, y, p, r, y * y, p * p, y * p, Math.abs(y), Math.abs(p), Math.abs(r)];
  return [...weights, ...moved, ...Array.from(weights, (v) => v * Math.abs(y)), ...Array.from(weights, (v) => v * Math.abs(p)), ...terms];
}

/** How far the inner lips are apart (eye distances; about 0 closed): expression.lip_gap. */
function lipGap(points) {
  const [upper, lower] = INNER_LIPS;
  return (points[3 * lower + 1] - points[3 * upper + 1]) / Math.max(eyeDistance(points), 1e-6);
}

/** Whether the lips are speaking (expression.SpeechGate): their gap, over the last `window` s, peaked
 * `prominence` above both its first and its latest value, within `hang` s of now. */
export class SpeechGate {
  constructor({ prominence = SPEECH_PROMINENCE, window = SPEECH_WINDOW_S, hang = SPEECH_HANG_S } = {}) {
    Object.assign(this, { prominence, window, hang });
    this.gaps = [];
    this.until = null;
  }

  update(t, points) {
    if (points !== null) {
      const gap = lipGap(points);
      this.gaps = this.gaps.filter(([s]) => s > t - this.window - 1e-9);
      this.gaps.push([t, gap]);
      const peak = Math.max(...this.gaps.map(([, g]) => g));
      if (Math.min(peak - this.gaps[0][1], peak - gap) > this.prominence) this.until = t + this.hang;
    }
    return this.until !== null && t <= this.until;
  }
}

const AXES = ["yaw", "pitch", "roll"];

function median(values) {
  const s = Float64Array.from(values).sort();
  const m = s.length >> 1;
  return s.length % 2 ? s[m] : (s[m - 1] + s[m]) / 2;
}

/** The per-coordinate median of aligned frames; the mouth's and chin's over those with the lips closed (or
 * the closest share of them, `MOUTH_POINTS`): the mouth at rest is closed. */
function neutralFace(frames, n) {
  const neutral = new Float64Array(n);
  for (let i = 0; i < n; i++) neutral[i] = median(frames.map((f) => f[i]));
  const share = Math.max(3, Math.round(CLOSED_SHARE * frames.length));
  const gaps = frames.map(lipGap);
  let closed = frames.filter((_, k) => gaps[k] < CLOSED_GAP);
  if (closed.length < share) {
    closed = frames.map((_, k) => k).sort((a, b) => gaps[a] - gaps[b]).slice(0, share).map((k) => frames[k]);
  }
  for (const p of MOUTH_POINTS) {
    for (let d = 0; d < 3; d++) neutral[3 * p + d] = median(closed.map((f) => f[3 * p + d]));
  }
  return neutral;
}

/** Frames' landmarks (or null: no usable face) in, smoothed expression weights and the head out. */
export class ExpressionEstimator {
  constructor(basis, {
    calibrationS = 1.5, settleS = 10, ridge = 2e-4, alpha = 0.5, deadZone = 0.15, easeS = 0.15,
  } = {}) {
    Object.assign(this, { basis, calibrationS, settleS, ridge, alpha, deadZone, easeS });
    this.settled = false;
    this.neutral = null;
    this.calibrating = [];
    this.firstPoses = [];
    this.level = { yaw: 0, pitch: 0, roll: 0 };
    this.calibrationStart = null;
    this.smooth = Object.fromEntries(EXPRESSIONS.map((n) => [n, 0]));
    this.lastT = null;
    this.cols = EXPRESSIONS.map((c) => basis.columns.indexOf(c));
    this.speech = new SpeechGate();
    this.frames = 0;
    this.faces = 0;
  }

  /** Keep the frame, aligned onto the first; the neutral from them at `calibrationS`, and again at `settleS`
   * from them and the frames since with the head facing the camera (FRONTAL_DEG): a caller smiling as the
   * call starts is not read as sad for the rest of it. */
  calibrate(t, points, pose) {
    if (this.calibrationStart === null) this.calibrationStart = t;
    const elapsed = t - this.calibrationStart;
    if (this.neutral !== null && Math.max(Math.abs(pose.yaw), Math.abs(pose.pitch)) > FRONTAL_DEG) return;
    const ref = this.calibrating.length ? this.calibrating[0] : points;
    this.calibrating.push(aligned(points, ref));
    if (this.neutral === null && elapsed >= this.calibrationS && this.calibrating.length >= 3) {
      this.neutral = neutralFace(this.calibrating, points.length);
    } else if (this.neutral !== null && elapsed >= this.settleS) {
      this.neutral = neutralFace(this.calibrating, points.length);
      this.calibrating = [];
      this.settled = true;
    }
  }

  /** The unsmoothed weights of one frame (`pose`: its head, level as calibrated) against `neutral`. */
  rawWeights(points, pose, neutral = this.neutral) {
    const moved = displacement(points, neutral, this.basis.featurePoints);
    const w = boundedRidge(this.basis.matrix, moved, this.ridge);
    const out = {};
    EXPRESSIONS.forEach((name, i) => { out[name] = w[this.cols[i]]; });
    const corr = this.basis.correction;
    if (corr) {
      const f = correctionFeatures(w, moved, pose);
      const read = {};
      CORRECTED.forEach((name, j) => {
        let v = 0;
        for (let i = 0; i < f.length; i++) v += f[i] * corr[i][j];
        read[name] = Math.min(Math.max(v, 0), 1);
      });
      [read.frown, read.anger] = splitBrows(read.anger, read.corrugator);
      delete read.corrugator;
      Object.assign(out, read);
    }
    return out;
  }

  /** The reading {t, weights, pose, face} for a frame at media time `t` (frames in time order). */
  update(t, points) {
    const dt = this.lastT === null ? 0 : Math.max(0, t - this.lastT);
    this.lastT = t;
    this.frames++;
    const speaking = this.speech.update(t, points);
    const before = { ...this.smooth };
    let pose = null;
    if (points !== null) {
      this.faces++;
      const measured = headPose(points, this.basis.canonical);
      if (this.neutral === null && this.firstPoses.length < PROVISIONAL_FRAMES) { // level: the first frames'
        this.firstPoses.push(measured);
        this.level = Object.fromEntries(AXES.map((a) => [a, median(this.firstPoses.map((p) => p[a]))]));
      }
      pose = Object.fromEntries(AXES.map((a) => [a, measured[a] - this.level[a]]));
      if (!this.settled) this.calibrate(t, points, pose);
    }
    if (points === null || this.neutral === null) {
      const fade = this.easeS > 0 ? Math.exp(-dt / this.easeS) : 0;
      for (const name of EXPRESSIONS) this.smooth[name] *= fade;
      if (points !== null && this.calibrating.length >= PROVISIONAL_FRAMES) { // a blink while calibrating
        const n = points.length, soFar = new Float64Array(n);
        for (let i = 0; i < n; i++) soFar[i] = median(this.calibrating.map((f) => f[i]));
        this.smooth.blink = this.rawWeights(points, pose, soFar).blink;
      }
    } else {
      const raw = this.rawWeights(points, pose);
      for (const name of EXPRESSIONS) {
        const a = name === "blink" ? 1 : this.alpha;
        this.smooth[name] += a * (raw[name] - this.smooth[name]);
      }
      if (speaking) { // the mouth's expressions may fall but not rise while the lips speak
        for (const name of MOUTH_EXPRESSIONS) this.smooth[name] = Math.min(this.smooth[name], before[name]);
      }
    }
    const weights = {};
    for (const [n, v] of Object.entries(this.smooth)) weights[n] = v < this.deadZone ? 0 : Math.min(v, 1);
    return { t, weights, pose, face: points !== null };
  }
}
