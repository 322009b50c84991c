// The head pose the page sends (client/call/head_pose_sender.py's HeadPoseFilter, the same rules and
// numbers): a measured pose is kept only when the receiver's own rule (head_track.js's headAt over what
// was sent) would miss it by more than `deadBand` degrees on some axis, so a still head sends nothing;
// at most `maxRate` samples a second; kept samples wait up to `maxDelay` s to share a message; a head
// held away from the camera is re-sent every `refresh` s so the receiver does not let it go.

import { headAt } from "./head_track.js";

export const MAX_RATE = 30;
/** Re-sent after this long held still: the receiver holds the last pose 5 s (as client/call/head_pose_sender.py's REFRESH). */
export const REFRESH = 3;
/** As on the wire: angles in quarter degrees within +-90, times in whole centiseconds. */
const STEPS_PER_DEGREE = 4, MAX_DEGREES = 90, MAX_SAMPLES = 32;

function roundHalfEven(x) {
  const r = Math.round(x);
  return Math.abs(x % 1) === 0.5 && r % 2 !== 0 ? r - 1 : r;
}

/** The sample as the receiver will see it. */
function quantised(t, yaw, pitch, roll) {
  const q = (a) => roundHalfEven(Math.min(Math.max(a, -MAX_DEGREES), MAX_DEGREES) * STEPS_PER_DEGREE) / STEPS_PER_DEGREE;
  return [roundHalfEven(t * 100) / 100, q(yaw), q(pitch), q(roll)];
}

export class HeadPoseFilter {
  constructor({ deadBand = 2, maxRate = MAX_RATE, maxDelay = 0.15, refresh = REFRESH } = {}) {
    Object.assign(this, { deadBand, minInterval: 1 / maxRate, maxDelay, refresh });
    this.known = []; // sent, newest last (the last two are all the rule needs)
    this.pending = []; // kept, waiting for company
    this.latest = null;
    this.lastT = null;
    this.samplesIn = 0;
    this.samplesKept = 0;
    this.messages = 0;
  }

  seen() { return [...this.known, ...this.pending].slice(-2); }

  /** One measured pose (degrees, media time); the head messages due now (often none). */
  push(mediaTime, yaw, pitch, roll) {
    if (![mediaTime, yaw, pitch, roll].every(Number.isFinite) || mediaTime < 0) return [];
    if (this.lastT !== null && mediaTime < this.lastT + this.minInterval - 0.001) return [];
    this.lastT = mediaTime;
    const sample = quantised(mediaTime, yaw, pitch, roll);
    this.samplesIn++;
    this.latest = sample;
    const seen = this.seen();
    if (!seen.length || sample[0] > seen[seen.length - 1][0]) {
      const guess = headAt(seen, sample[0]);
      if (Math.max(...[0, 1, 2].map((i) => Math.abs(sample[i + 1] - guess[i]))) > this.deadBand) this.keep(sample);
    }
    return this.take(mediaTime);
  }

  keep(sample) {
    this.pending.push(sample);
    this.samplesKept++;
  }

  /** The messages due at `mediaTime`: kept samples that waited `maxDelay`, and refreshes. */
  take(mediaTime) {
    const seen = this.seen(), latest = this.latest;
    if (latest !== null && seen.length && latest[0] - seen[seen.length - 1][0] >= this.refresh && Math.max(...latest.slice(1).map(Math.abs)) > this.deadBand) this.keep(latest);
    if (!this.pending.length) return [];
    if (mediaTime - this.pending[0][0] < this.maxDelay && this.pending.length < MAX_SAMPLES) return [];
    const samples = this.pending;
    this.known = [...this.known, ...samples].slice(-2);
    this.pending = [];
    this.messages++;
    return [{ type: "head", samples: samples.map((s) => s.slice()) }];
  }

  /** Whatever is kept, now. */
  flush() { return this.pending.length ? this.take(this.pending[0][0] + this.maxDelay) : []; }

  /** A peer that (re)joined knows nothing sent before: the newest pose goes again (if turned). */
  restart() {
    this.known = [];
    const latest = this.latest;
    if (latest !== null && !this.pending.includes(latest) && Math.max(...latest.slice(1).map(Math.abs)) > this.deadBand) this.keep(latest);
  }
}
