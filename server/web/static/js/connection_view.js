// The connection indicator in the page's header: a badge with the state in words (js/connection_state.js
// judges it), the figures behind it in a tooltip shown on hover and on keyboard focus (and kept open by
// a click or Enter; Escape closes it), and a polite live region that tells a screen reader each change.

import { ConnectionMeter, describe } from "./connection_state.js";

/** What the tooltip says where there are no figures to judge. */
const BEFORE_FIGURES = {
  connecting: "Connecting to the call server.",
  waiting: "Connected. No one else is in the call yet.",
  disconnected: "Not connected to the call.",
};

export class ConnectionView {
  constructor(root = document) {
    this.badge = root.getElementById("conn-badge");
    this.label = root.getElementById("conn-label");
    this.tip = root.getElementById("conn-figures");
    this.announcer = root.getElementById("conn-announce");
    this.meter = new ConnectionMeter();
    this.last = null;
    if (!this.badge) return;
    this.badge.closest("#connection").hidden = false; // shown once there is a call to tell about
    this.badge.addEventListener("click", () => this.pin(this.badge.getAttribute("aria-expanded") !== "true"));
    this.badge.addEventListener("keydown", (e) => { if (e.key === "Escape") { this.pin(false); this.badge.classList.add("tip-dismissed"); } });
    this.badge.addEventListener("blur", () => this.badge.classList.remove("tip-dismissed"));
  }

  pin(open) { this.badge.setAttribute("aria-expanded", String(open)); }

  /** From the call's figures now (`now` in seconds); returns the meter's verdict. */
  update(now, input) {
    const verdict = this.meter.update(now, input);
    this.last = verdict;
    if (!this.badge) return verdict;
    const figures = describe(verdict.figures);
    const why = verdict.reasons.length ? `${verdict.reasons.join("; ")}. ` : "";
    this.badge.dataset.state = verdict.state;
    this.label.textContent = verdict.label;
    const drawing = input.drawing ? ` ${input.drawing[0].toUpperCase()}${input.drawing.slice(1)}.` : ""; // js/render_scale.js
    this.tip.textContent = BEFORE_FIGURES[verdict.state] ?? `${why}${figures[0].toUpperCase()}${figures.slice(1)} (last ${this.meter.window} s).${drawing}`;
    if (verdict.changed && verdict.state !== "connecting") {
      // Only changes are announced, in a sentence that stands alone.
      this.announcer.textContent = `${verdict.label}${verdict.reasons.length ? `: ${verdict.reasons.join("; ")}` : ""}.`;
    }
    return verdict;
  }

  /** For stats(): the state, its reasons and figures. */
  summary() {
    if (!this.last) return null;
    const { state, label, reasons, figures } = this.last;
    const round = (x) => (x === null ? null : Math.round(x * 1000) / 1000);
    return { state, label, reasons, m2e_p95_ms: figures.m2eP95Ms === null ? null : Math.round(figures.m2eP95Ms),
      loss: round(figures.loss), stalls: round(figures.stalls), frames: figures.frames,
      tooltip: this.tip ? this.tip.textContent : "" };
  }
}
