// The page's side of the link in js/link_worker.js: Link's interface (js/link.js), its figures
// (welcome, reconnects, lastClose, connected) as of the worker's last message.

export class WorkerLink {
  /** As Link's; `worker`: AudioOut's, `inventory`: the model's tables (the wire's names). */
  constructor(url, hello, handlers, { worker, inventory }) {
    Object.assign(this, { handlers, worker, welcome: null, reconnects: 0, lastClose: null, connected: false });
    this.calls = new Map();
    this.nextId = 0;
    worker.addEventListener("message", (e) => this.received(e.data));
    worker.postMessage({ open: { url, hello, inventory } });
  }

  received(m) {
    if (m.figures) Object.assign(this, m.figures);
    if (m.message) this.handlers.onMessage?.(m.message);
    else if (m.state) this.handlers.onState?.(...m.state);
    else if (m.reconnected) this.handlers.onReconnected?.();
    else if (m.done !== undefined) {
      const { resolve, reject } = this.calls.get(m.done);
      this.calls.delete(m.done);
      if (m.error) reject(new Error(m.error)); else resolve();
    }
  }

  call(name, ...args) {
    return new Promise((resolve, reject) => {
      this.calls.set(this.nextId, { resolve, reject });
      this.worker.postMessage({ call: name, args, id: this.nextId++ });
    });
  }

  connect() { return this.call("connect"); }
  rejoin() { return this.call("rejoin"); }
  close(reason = "call ended") { this.connected = false; this.call("close", reason); }
  /** Whether it went (as far as the page knows: the worker's link queues what waits for a reconnection). */
  send(msg) { this.worker.postMessage({ send: msg }); return this.connected; }
}
