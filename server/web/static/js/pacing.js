// Which animation frames the face is drawn in: at most `fps` a second, each on its slot of a
// 1/fps grid. Skipping every animation frame that comes sooner than a period after the last draw
// (the rule before this one) halves the rate when animation frames come late: at 44 a second, as
// two tabs on two CPU cores get, every second one was drawn (22 fps). Here a frame is drawn when
// its slot is nearer than half an animation frame, so at 44 a second two in three are (29 fps).
// A page that fell more than a slot behind starts the grid again rather than drawing a burst.
// Pure: the caller passes the animation frames' time stamps.

export class FramePace {
  constructor(fps = 30) {
    this.period = 1 / fps;
    this.next = null; // seconds: the next slot
    this.last = null; // the last animation frame's time
    this.interval = 1 / 60; // seconds between animation frames, smoothed
  }

  /** An animation frame at `t` seconds: whether to draw the face in it. */
  due(t) {
    if (this.last !== null) this.interval += 0.1 * (Math.min(0.1, Math.max(0.004, t - this.last)) - this.interval);
    this.last = t;
    if (this.next !== null && t < this.next - this.interval / 2) return false;
    this.next = this.next === null || t - this.next > this.period ? t + this.period : this.next + this.period;
    return true;
  }
}
