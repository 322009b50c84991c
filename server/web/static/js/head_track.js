// The peer's head pose over media time (client/receiver/head_track.py, common/head_pose.py's
// head_at: the same rule, the same arithmetic in the same order; golden vectors check both agree).
// Samples are [media time, yaw, pitch, roll] (degrees); `at(t)` is the head to show at `t`.

export const EXTRAPOLATE_MAX = 0.5, HOLD = 5.0, EASE = 1.0;
export const HEAD_KEYS = ["head_yaw", "head_pitch", "head_roll"];
const KEEP_BEHIND = 8;

function smooth(x) {
  x = Math.min(Math.max(x, 0), 1);
  return x * x * (3 - 2 * x);
}

/** The head after its newest sample: on at the last rate for a moment, held, then let go. */
function after(prev, last, t) {
  let rate = [0, 0, 0];
  if (prev !== null && last[0] - prev[0] > 0 && last[0] - prev[0] <= HOLD) {
    const dt = last[0] - prev[0];
    rate = [(last[1] - prev[1]) / dt, (last[2] - prev[2]) / dt, (last[3] - prev[3]) / dt];
  }
  const ahead = Math.min(t - last[0], EXTRAPOLATE_MAX);
  const fade = 1 - smooth((t - last[0] - HOLD) / EASE);
  return [(last[1] + rate[0] * ahead) * fade, (last[2] + rate[1] * ahead) * fade, (last[3] + rate[2] * ahead) * fade];
}

/** [yaw, pitch, roll] at media time `t` from time-ordered `samples` (head_pose.head_at). */
export function headAt(samples, t) {
  if (!samples.length) return [0, 0, 0];
  let lo = 0, hi = samples.length;
  while (lo < hi) { // the first sample after t
    const mid = (lo + hi) >> 1;
    if (samples[mid][0] <= t) lo = mid + 1; else hi = mid;
  }
  if (lo === samples.length) return after(samples.length > 1 ? samples[samples.length - 2] : null, samples[samples.length - 1], t);
  const next = samples[lo];
  let before = [0, 0, 0];
  if (lo > 0) {
    const cur = samples[lo - 1];
    const prev = lo > 1 ? samples[lo - 2] : null;
    if (next[0] - cur[0] <= HOLD) {
      const w = (t - cur[0]) / (next[0] - cur[0]);
      const guess = after(prev, cur, t), miss = after(prev, cur, next[0]);
      return [guess[0] + (next[1] - miss[0]) * w, guess[1] + (next[2] - miss[1]) * w, guess[2] + (next[3] - miss[2]) * w];
    }
    before = after(prev, cur, t);
  }
  const w = smooth((t - (next[0] - EASE)) / EASE);
  return [before[0] + (next[1] - before[0]) * w, before[1] + (next[2] - before[1]) * w, before[2] + (next[3] - before[2]) * w];
}

export class HeadPoseTrack {
  constructor() { this.samples = []; this.shown = null; this.count = 0; }

  /** Whether the peer has sent a head pose (before that the head is not part of the pose). */
  get active() { return this.count > 0; }

  add(samples) {
    for (const s of samples) {
      this.count++;
      let i = 0;
      while (i < this.samples.length && this.samples[i][0] < s[0]) i++;
      if (i < this.samples.length && this.samples[i][0] === s[0]) this.samples[i] = s;
      else this.samples.splice(i, 0, s);
    }
  }

  at(mediaTime) {
    this.shown = this.shown === null ? mediaTime : Math.max(this.shown, mediaTime);
    let upto = 0;
    while (upto < this.samples.length && this.samples[upto][0] <= this.shown) upto++;
    const cut = upto - KEEP_BEHIND;
    if (cut > 0) this.samples.splice(0, cut);
    return headAt(this.samples, mediaTime);
  }
}
