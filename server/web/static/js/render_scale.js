// How large the face is drawn so that its frames keep their slots: client/receiver/render_scale.py's
// rule (resolution first), read from what a page sees. WebGL only queues a frame's work, so the page
// cannot time it; it sees how far apart its frames come (smoothed): past DOWN of a slot the face is drawn
// a size smaller; at UP or less, after a hold, a size larger is tried, and a larger size given up again
// within its hold waits twice as long the next time. Pure: the caller passes the intervals.

export const SIZES = [1, 0.8, 0.64, 0.5]; // shares of each side of the page's default drawing buffer
const DOWN = 1.2, UP = 1.035; // slots: under 25 frames a second at 30 (the least a call page shows); at 29 or more
const HOLD = 1, HOLD_UP = 4, MAX_HOLD_UP = 32; // s after a change; after a step down before growing
const LONGEST = 0.2; // s: a longer interval (a stall, a hidden tab) counts as this

export class RenderScale {
  constructor(fps = 30) {
    Object.assign(this, { fps, period: 1 / fps, level: 0, interval: null, changes: 0, since: 0, steppedDown: false, grew: false, holdUp: HOLD_UP });
    this.framesAt = new Map(); // scale -> frames shown at it
  }

  get scale() { return SIZES[this.level]; }

  /** A frame shown `interval` s after the one before: the new scale if it changes, else null. */
  shown(interval) {
    this.framesAt.set(this.scale, (this.framesAt.get(this.scale) ?? 0) + 1);
    const t = Math.min(LONGEST, Math.max(0, interval));
    this.since += t;
    this.interval = this.interval === null ? t : this.interval + 0.1 * (t - this.interval);
    if (this.since < HOLD) return null;
    if (this.interval > DOWN * this.period && this.level + 1 < SIZES.length) return this.change(this.level + 1);
    if (this.level > 0 && this.interval <= UP * this.period && (!this.steppedDown || this.since >= this.holdUp)) return this.change(this.level - 1);
    return null;
  }

  change(level) {
    if (level > this.level && this.grew && this.since < this.holdUp) this.holdUp = Math.min(MAX_HOLD_UP, 2 * this.holdUp);
    this.steppedDown = level > this.level;
    this.grew = !this.steppedDown;
    this.level = level;
    this.since = 0;
    this.changes++;
    return this.scale;
  }

  /** What the person is told, or null at full size. */
  describe() { return this.level ? `the face is drawn at ${Math.round(100 * this.scale)} % size to keep ${this.fps} frames a second` : null; }

  /** For stats(): the share of frames at each size, the changes, the frame rate shown (smoothed). */
  summary() {
    const total = [...this.framesAt.values()].reduce((a, b) => a + b, 0);
    const framesAt = Object.fromEntries([...this.framesAt].sort((a, b) => b[0] - a[0]).map(([k, n]) => [k, Math.round(1e4 * n / total) / 1e4]));
    return { scale: this.scale, frames_at: framesAt, changes: this.changes, shown_fps: this.interval ? Math.round(10 / this.interval) / 10 : null };
  }
}
