// How the call's connection is doing, in words people understand: good, poor or reconnecting (and
// connecting, waiting for the other person, disconnected), from what this page measures of what it
// receives: mouth-to-ear (the peer's probes), loss (frames the jitter buffer had to conceal) and stalls
// (frames it had nothing to play). Pure: `assess` judges one set of figures; `ConnectionMeter` turns
// the page's running counters into the figures of the last few seconds. No DOM, no clocks of its own.

import { quantile } from "./quantile.js";

/**
 * The thresholds. A figure past its `poor` bound makes the connection poor at once; it is good again
 * only when every figure is within its `good` bound (in between it stays as it was: no flicker).
 * - mouth-to-ear p95: ITU-T G.114 prefers under 150 ms one way and calls 400 ms the limit for a
 *   conversation; the page's own target is 250 ms at p95 (docs/design.md), so 300 is still good.
 * - loss: Opus's concealment hides an odd lost 20 ms frame; at 5 % speech is audibly choppy.
 * - stalls: frames with nothing to play are silence mid-word; one in 33 is heard as stutter.
 */
export const THRESHOLDS = Object.freeze({
  m2eGoodMs: 300, m2ePoorMs: 400,
  lossGood: 0.02, lossPoor: 0.05,
  stallsGood: 0.01, stallsPoor: 0.03,
  /** Fewer frames than this in the window (0.5 s of sound) say nothing about loss or stalls. */
  minFrames: 25,
  /** ... nor does the stream's first 2 s (its buffer filling; its probes too), nor fewer than 5 probes. */
  warmupFrames: 100,
  minProbes: 5,
});

/** The words shown for each state. */
export const LABELS = Object.freeze({
  connecting: "Connecting",
  waiting: "Waiting for the other person",
  good: "Good connection",
  poor: "Poor connection",
  reconnecting: "Reconnecting",
  disconnected: "Disconnected",
});

/** The call's state (main.js's words) -> what the link alone says, or null when the figures decide. */
function linkState(call) {
  if (call === "reconnecting") return "reconnecting";
  if (call === "failed" || call === "closed" || call === "unsupported" || call === "left") return "disconnected";
  if (call === "waiting for the peer") return "waiting";
  if (call === "in call") return null;
  return "connecting"; // starting, connecting
}

const pct = (x) => `${(100 * x).toFixed(x < 0.1 ? 1 : 0)} %`;

/**
 * The state for one set of figures: {call, m2eP95Ms, loss, stalls, frames} (null where unknown) and the
 * state shown before (`previous`, for the band between good and poor). Returns {state, label, reasons}:
 * `reasons` say in plain words which figure made it poor.
 */
export function assess(figures, previous = null, t = THRESHOLDS) {
  const fromLink = linkState(figures.call);
  if (fromLink !== null) return { state: fromLink, label: LABELS[fromLink], reasons: [] };
  const reasons = [];
  let poor = false, good = true;
  const m2e = figures.m2eP95Ms;
  if (m2e !== null && m2e !== undefined) {
    if (m2e > t.m2ePoorMs) { poor = true; reasons.push(`sound arrives late (${Math.round(m2e)} ms from mouth to ear)`); }
    if (m2e > t.m2eGoodMs) good = false;
  }
  if ((figures.frames ?? 0) >= t.minFrames) {
    if (figures.loss > t.lossPoor) { poor = true; reasons.push(`sound is being lost (${pct(figures.loss)})`); }
    if (figures.loss > t.lossGood) good = false;
    if (figures.stalls > t.stallsPoor) { poor = true; reasons.push(`sound keeps stopping (${pct(figures.stalls)} of the time)`); }
    if (figures.stalls > t.stallsGood) good = false;
  }
  const state = poor ? "poor" : good ? "good" : previous === "poor" ? "poor" : "good";
  if (state === "poor" && !reasons.length) reasons.push("not yet recovered");
  return { state, label: LABELS[state], reasons };
}

/** The figures in one line, for the tooltip (what the state was judged from). */
export function describe(figures) {
  const parts = [];
  parts.push(figures.m2eP95Ms === null || figures.m2eP95Ms === undefined
    ? "mouth to ear: not measured yet" : `mouth to ear ${Math.round(figures.m2eP95Ms)} ms (p95)`);
  if ((figures.frames ?? 0) > 0) parts.push(`loss ${pct(figures.loss)}`, `stalls ${pct(figures.stalls)}`);
  else if (figures.starting) parts.push("loss and stalls: measured from 2 s into the sound");
  else parts.push("no sound received yet");
  if (figures.reconnects) parts.push(`${figures.reconnects} reconnect${figures.reconnects > 1 ? "s" : ""}`);
  return parts.join(", ");
}

/**
 * The figures of the last `window` seconds, and the state they give. `probe(now, ms)`: a probe's
 * mouth-to-ear, heard at `now` (s). `update(now, {call, jitter, reconnects})`: `jitter` the jitter
 * buffer's running counters (played, concealed, underruns) or null. Neither counts before the stream's
 * first `warmupFrames` have played. Returns {state, label, reasons, figures, changed}.
 */
export class ConnectionMeter {
  constructor({ window = 10, thresholds = THRESHOLDS } = {}) {
    this.window = window;
    this.thresholds = thresholds;
    this.snapshots = []; // [time, played, concealed, underruns]
    this.probes = []; // [time, mouth-to-ear ms]
    this.warm = false; // past the stream's start
    this.state = null;
  }

  probe(now, ms) {
    if (this.warm && Number.isFinite(ms)) this.probes.push([now, ms]);
  }

  update(now, { call, jitter = null, reconnects = 0 }) {
    const t = this.thresholds;
    this.warm = jitter !== null && (jitter.played ?? 0) >= t.warmupFrames;
    if (this.warm) this.snapshots.push([now, jitter.played ?? 0, jitter.concealed ?? 0, jitter.underruns ?? 0]);
    while (this.snapshots.length > 1 && this.snapshots[1][0] <= now - this.window) this.snapshots.shift();
    while (this.probes.length && this.probes[0][0] <= now - this.window) this.probes.shift();
    let frames = 0, loss = 0, stalls = 0;
    if (this.snapshots.length > 1) {
      const a = this.snapshots[0], b = this.snapshots[this.snapshots.length - 1];
      const played = b[1] - a[1], concealed = b[2] - a[2], underruns = b[3] - a[3];
      frames = played + concealed + underruns;
      if (frames > 0) { loss = concealed / Math.max(1, played + concealed); stalls = underruns / frames; }
    }
    const m2e = this.probes.length >= t.minProbes ? quantile(this.probes.map((p) => p[1]), 0.95) : null;
    const figures = { call, m2eP95Ms: m2e, loss, stalls, frames, reconnects, probes: this.probes.length,
      starting: jitter !== null && !this.warm };
    const verdict = assess(figures, this.state, this.thresholds);
    const changed = verdict.state !== this.state;
    this.state = verdict.state;
    return { ...verdict, figures, changed };
  }
}
