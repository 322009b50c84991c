// Self-view: a small picture of this party's face as the peer sees it, driven by what this page sends
// (its FU batches decoded as the peer decodes them, and its expressions, through a look-ahead scheduler
// of its own), so a muted microphone or a stopped recogniser shows here as it does at the peer. The pose
// is for the newest captured media time less the scheduler's playout delay.
//
// A second face on the peer canvas's WebGL context draws each new pose into a small framebuffer, copied
// (blitFramebuffer) into the corner after each frame of the peer's face: a second canvas cost the page
// most of its frame rate on a CPU renderer (2-4 frames a second beside 22, each switch of context
// waiting on the GPU process), and the whole mesh drawn in the corner each frame as much again. So it
// costs one deformation and one small drawing per new pose, at most `fps` a second (fewer while the page
// is behind), a copy per frame, and nothing while hidden (its button, aria-pressed).

import { colourDepthTarget, deleteTarget } from "../face/target.js";
import { FaceParamsDecoder } from "./face_params.js";
import { FuStreamDecoder } from "./fu_stream.js";
import { HEAD_KEYS, HeadPoseTrack } from "./head_track.js";
import { LookAheadScheduler } from "./scheduler.js";
import { nearFaceParams, WireError } from "./wire.js";

/** 12 new poses a second: a mouth's movements still read, at two-fifths of the peer face's rate. */
export const SELF_VIEW_FPS = 12;
/**
 * ... and 4 while the page is behind: animation frames further apart than 40 ms (under 25 a second)
 * mean the main thread is short of time, and the peer's face comes first. Each new pose costs the
 * mesh's deformation on the main thread, as a frame of the peer's face does (the pixels are few).
 */
export const SELF_VIEW_BUSY_FPS = 4;
const BUSY_GAP_MS = 40;
/** The inset's width as a share of the canvas's, and its margin and frame (buffer pixels per 100). */
const INSET_SHARE = 0.25;
const MARGIN = 2.5, FRAME = 0.6;
const STORAGE_KEY = "lipsynch.selfView";

export class SelfView {
  /**
   * `canvas`: the peer's face canvas (its WebGL context is shared); `button` the show/hide button;
   * `model` the page's Model; `mediaNow()` the newest captured media time (s), or null before the
   * microphone starts; `redraw()` asks the page to draw its frame again (the peer's face, then this).
   */
  constructor({ canvas, button, model, mediaNow, redraw, fps = SELF_VIEW_FPS, storage = null }) {
    Object.assign(this, { canvas, button, model, mediaNow, redraw, fps, storage });
    this.scheduler = new LookAheadScheduler(model, 30);
    this.decoder = new FuStreamDecoder(model.inventory.fu_names);
    this.faceParams = new FaceParamsDecoder(); // the camera's channels, as the peer reads them
    this.head = new HeadPoseTrack(); // the camera's head pose, as the peer turns it
    this.face = null;
    this.pose = model.restPose();
    this.poseKey = null;
    this.lastPose = -Infinity;
    this.lastStamp = null;
    this.gapMs = 1000 / 60; // the animation frames' spacing, smoothed
    this.busy = false;
    this.renderMs = 0; // the main thread's time in drawing its poses (deforming the mesh, most of it)
    this.target = null; // its framebuffer: {framebuffer, color, depth, width, height}
    this.stale = true; // the framebuffer does not hold the pose to show
    // poses: new ones; drawn: those drawn (into its framebuffer); frames: the frames it was shown in
    this.stats = { fus: 0, expressions: 0, poses: 0, drawn: 0, frames: 0, error: null };
    let shown = true;
    try { shown = storage?.getItem(STORAGE_KEY) !== "hidden"; } catch (e) { /* no storage: shown */ }
    this.setShown(shown, false);
    button.hidden = false;
    button.addEventListener("click", () => this.setShown(!this.shown));
  }

  setShown(shown, remember = true) {
    this.shown = shown;
    this.button.setAttribute("aria-pressed", String(shown));
    if (this.face) this.redraw(); // drawn in, or left out of, the next frame
    if (!remember) return;
    try { this.storage?.setItem(STORAGE_KEY, shown ? "shown" : "hidden"); } catch (e) { /* kept for this page only */ }
  }

  /** Builds its face on the peer canvas's context (after the peer's: it must not hold up the call). */
  async start(baseUrl) {
    try {
      const { createFace, LOD_PIXELS } = await import("../face/face.js");
      this.face = await createFace(this.canvas, { baseUrl, lodPixels: LOD_PIXELS });
      this.gl = this.canvas.getContext("webgl2"); // the peer face's: createFace asked for it first
      this.canvas.addEventListener("webglcontextrestored", () => { this.target = null; });
    } catch (e) {
      this.stats.error = e.message;
      return;
    }
    this.redraw();
  }

  /** A message this page sent the peer (any type; FU batches, expressions, face_params and head count). */
  sent(msg) {
    const arrival = this.mediaNow() ?? 0; // the scheduler's clock here is the sender's media time
    if (msg.type === "fus") {
      let events = [];
      try { events = this.decoder.decode(msg.records); } catch (e) {
        if (!(e instanceof WireError)) throw e;
        this.decoder = new FuStreamDecoder(this.model.inventory.fu_names); // as the peer: wait for a SYNC
      }
      for (const event of events) { this.scheduler.addFu(event, arrival); this.stats.fus++; }
    } else if (msg.type === "expr") {
      this.scheduler.addExpression({ seq: msg.seq, name: msg.name, points: msg.points }, arrival);
      this.stats.expressions++;
    } else if (msg.type === "face_params") { // its time travels modulo 655.36 s: the one nearest now
      const params = nearFaceParams(msg, arrival);
      for (const event of this.faceParams.decode(params)) { this.scheduler.addExpression(event, arrival); this.stats.expressions++; }
      if (params.head.length) this.head.add(params.head);
    } else if (msg.type === "head") {
      this.head.add(msg.samples);
    }
  }

  /**
   * At each animation frame (`stamp` in ms): true when it has a new pose to show (at most `fps` a
   * second), so the page draws its frame even if the peer's face holds still.
   */
  due(stamp) {
    if (this.lastStamp !== null) this.gapMs += 0.1 * (Math.min(stamp - this.lastStamp, 500) - this.gapMs);
    this.lastStamp = stamp;
    this.busy = this.gapMs > BUSY_GAP_MS;
    if (!this.face || !this.shown || stamp - this.lastPose < 1000 / (this.busy ? SELF_VIEW_BUSY_FPS : this.fps) - 4) return false;
    this.lastPose = stamp;
    const now = this.mediaNow();
    const t = now === null ? null : Math.max(0, now - this.scheduler.playoutDelay);
    const pose = t === null ? this.model.restPose() : this.scheduler.pose(t);
    if (t !== null && this.head.active) this.head.at(t).forEach((a, i) => { pose[HEAD_KEYS[i]] = a; });
    const key = JSON.stringify(pose);
    if (key === this.poseKey) return false; // a still face stays as drawn
    this.pose = pose;
    this.poseKey = key;
    this.stale = true;
    this.stats.poses++;
    return true;
  }

  /** The rectangle it takes in the canvas's buffer ([x, y, w, h] from the bottom left), or null. */
  inset() {
    const width = this.canvas.width, height = this.canvas.height;
    const w = Math.max(32, Math.round(INSET_SHARE * width)), h = Math.round(w * height / width);
    const margin = Math.round(MARGIN * width / 100);
    return w + 2 * margin > width ? null : [width - w - margin, margin, w, h];
  }

  /** A framebuffer (colour and depth) of `width` x `height` for its picture, made again on a new size. */
  targetOf(width, height) {
    const gl = this.gl;
    const t = this.target;
    if (t && t.width === width && t.height === height) return t;
    if (t) deleteTarget(gl, t);
    this.target = colourDepthTarget(gl, width, height);
    this.stale = true;
    return this.target;
  }

  /** Show it over the frame just drawn (call in the same task, after the peer's face). */
  draw() {
    if (!this.face || !this.shown || this.gl.isContextLost()) return;
    const rect = this.inset();
    if (rect === null) return;
    const gl = this.gl;
    const [x, y, w, h] = rect;
    const target = this.targetOf(w, h);
    if (this.stale) {
      const began = performance.now();
      this.face.render(this.pose, { framebuffer: target.framebuffer, viewport: [0, 0, w, h] });
      this.renderMs += performance.now() - began;
      this.stale = false;
      this.stats.drawn++;
    }
    const edge = Math.max(1, Math.round(FRAME * this.canvas.width / 100));
    gl.enable(gl.SCISSOR_TEST); // a light frame around it, as call pages draw their self-view
    gl.scissor(x - edge, y - edge, w + 2 * edge, h + 2 * edge);
    gl.clearColor(0.95, 0.96, 0.98, 1);
    gl.clear(gl.COLOR_BUFFER_BIT);
    gl.disable(gl.SCISSOR_TEST);
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, target.framebuffer);
    gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
    gl.blitFramebuffer(0, 0, w, h, x, y, x + w, y + h, gl.COLOR_BUFFER_BIT, gl.NEAREST);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    this.stats.frames++;
  }

  summary() {
    const mean = this.stats.drawn ? Math.round(10 * this.renderMs / this.stats.drawn) / 10 : null;
    return { shown: this.shown, ready: this.face !== null, inset: this.face ? this.inset() : null, render_ms: mean, busy: this.busy, ...this.stats };
  }
}
