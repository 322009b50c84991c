// The party's connection to the relay, as the Python client keeps it (client/call/link.py):
// hello, wait for the welcome; the server's refusals are final (bad token, room full, ...);
// a dropped connection is re-established with backoff and the call goes on; while
// reconnecting audio, FU batches and probes are dropped and other messages wait.

import { encode, parse, WireError } from "./wire.js";

/** Close codes after which trying again cannot help (the Python client's list). */
export const PERMANENT_CLOSE_CODES = new Set([4001, 4002, 4003, 4004, 4011, 4400, 4503, 1002, 1003, 1007, 1008, 1009]);
const NOT_QUEUED = new Set(["audio", "fus", "ping", "pong"]);

/** Reconnect delays: initial, initial * factor, ... capped at maximum, each +-jitter. */
export function* backoff({ initial = 0.2, factor = 2, maximum = 3, jitter = 0.2, random = Math.random } = {}) {
  let delay = initial;
  for (;;) {
    yield delay * (1 + jitter * (2 * random() - 1));
    delay = Math.min(delay * factor, maximum);
  }
}

export class Link {
  /**
   * `handlers`: onMessage(msg), onState(state, detail, why) with states "connecting", "connected",
   * "reconnecting", "failed", "closed"; onReconnected(). With "failed", `why` is {phase, code, reason}:
   * phase "refused" (closed before the welcome), "closed" (closed during the call with a code after
   * which trying again cannot help), "unreachable" or "lost" (retried and given up); code and reason
   * are the last close's (js/notices.js turns them into words).
   */
  constructor(url, hello, handlers, { firstConnectTimeout = 5, giveUpAfter = 30, pendingLimit = 512 } = {}) {
    this.url = url;
    this.hello = hello;
    this.handlers = handlers;
    this.firstConnectTimeout = firstConnectTimeout;
    this.giveUpAfter = giveUpAfter;
    this.pendingLimit = pendingLimit;
    this.ws = null;
    this.pending = [];
    this.closing = false;
    this.everConnected = false;
    this.reconnects = 0;
    this.bytesSent = 0;
    this.dropped = 0;
    this.welcome = null;
  }

  get connected() { return this.ws !== null && this.ws.readyState === WebSocket.OPEN && this.welcome !== null; }

  state(state, detail = "", why = null) { this.handlers.onState?.(state, detail, why); }

  /** One attempt: resolves with the welcome, rejects with {permanent, message, code, reason}. */
  open() {
    this.refusal = null; // the error message that preceded this attempt's close, if any
    this.refusalReason = null;
    return new Promise((resolve, reject) => {
      let ws;
      try { ws = new WebSocket(this.url); } catch (e) { reject({ permanent: true, message: `${this.url} is not a websocket URL (${e.message})`, code: null, reason: "" }); return; }
      ws.binaryType = "arraybuffer";
      let welcomed = false;
      const timer = setTimeout(() => { if (!welcomed) { ws.close(); reject({ permanent: false, message: `${this.url} did not welcome us in time`, code: null, reason: "" }); } }, 5000);
      ws.onopen = () => ws.send(encode(this.hello));
      ws.onmessage = (e) => {
        if (typeof e.data === "string") return;
        let msg;
        try { msg = parse(e.data); } catch (err) {
          if (err instanceof WireError) { console.warn(`ignored a bad message from the server: ${err.message}`); return; }
          throw err;
        }
        if (!welcomed) {
          if (msg.type === "error") { this.refusal = `${msg.reason} (${msg.code})`; this.refusalReason = msg.reason; return; }
          if (msg.type !== "welcome") { clearTimeout(timer); ws.close(); reject({ permanent: false, message: `the server answered the hello with ${msg.type}`, code: null, reason: "" }); return; }
          welcomed = true;
          clearTimeout(timer);
          this.welcome = msg;
          this.ws = ws;
          resolve(msg);
          return;
        }
        this.handlers.onMessage?.(msg);
      };
      ws.onclose = (e) => {
        clearTimeout(timer);
        if (!welcomed) {
          const reason = e.reason || this.refusal;
          const why = { code: e.code, reason: e.reason || this.refusalReason || "" };
          if (PERMANENT_CLOSE_CODES.has(e.code)) reject({ permanent: true, message: `the server refused the call: ${reason || "no reason given"} (${e.code})`, ...why });
          else reject({ permanent: false, message: e.code === 1006 ? `cannot reach the relay at ${this.url}` : `${this.url} closed the connection: ${reason || e.code}`, ...why });
          return;
        }
        if (this.ws === ws) this.lost(e);
      };
    });
  }

  async connect() {
    this.state("connecting");
    await this.retry(this.firstConnectTimeout, "cannot reach the relay");
  }

  async retry(window, what) {
    const deadline = performance.now() / 1000 + window;
    const delays = backoff();
    for (;;) {
      if (this.closing) return;
      try {
        await this.open();
        this.everConnected = true;
        this.flushPending();
        this.state("connected", `room ${this.welcome.room}`);
        return;
      } catch (err) {
        const why = { code: err.code ?? null, reason: err.reason ?? "" };
        if (err.permanent) { this.state("failed", err.message, { phase: "refused", ...why }); throw new Error(err.message); }
        const delay = delays.next().value;
        if (performance.now() / 1000 + delay >= deadline) {
          const message = `${err.message}; gave up after ${window.toFixed(0)} s`;
          this.state("failed", message, { phase: this.everConnected ? "lost" : "unreachable", ...why });
          throw new Error(message);
        }
        this.state(this.everConnected ? "reconnecting" : "connecting", `${err.message}; trying again in ${delay.toFixed(1)} s`);
        await new Promise((r) => setTimeout(r, delay * 1000));
      }
    }
  }

  lost(e) {
    this.lastClose = { code: e.code, reason: e.reason || "" };
    this.ws = null;
    this.welcome = null;
    if (this.closing) { this.state("closed", e.reason || ""); return; }
    if (PERMANENT_CLOSE_CODES.has(e.code)) {
      this.state("failed", `the server closed the call: ${e.reason || "no reason given"} (${e.code})`, { phase: "closed", code: e.code, reason: e.reason || "" });
      return;
    }
    this.state("reconnecting", `connection lost (${e.reason || `code ${e.code}`})`);
    this.retry(this.giveUpAfter, "lost the connection").then(() => {
      if (this.connected) { this.reconnects++; this.handlers.onReconnected?.(); }
    }, () => {});
  }

  flushPending() {
    while (this.pending.length && this.connected) this.ws.send(this.pending.shift());
  }

  send(msg) {
    const data = encode(msg);
    if (!this.connected) {
      if (NOT_QUEUED.has(msg.type)) this.dropped++;
      else { this.pending.push(data); if (this.pending.length > this.pendingLimit) this.pending.shift(); }
      return false;
    }
    this.ws.send(data);
    this.bytesSent += data.length;
    return true;
  }

  get bufferedAmount() { return this.ws ? this.ws.bufferedAmount : 0; }

  /** Join the same room again after `close` (the same hello: the same token, while it is valid). */
  async rejoin() {
    this.closing = false;
    this.pending = [];
    await this.connect();
  }

  close(reason = "call ended") {
    this.closing = true;
    if (this.ws) {
      try { this.ws.send(encode({ type: "bye", reason })); this.ws.close(1000, reason.slice(0, 100)); } catch (e) { /* already closed */ }
    }
  }
}
