// The WebSocket editing session (`/v1/session`, messages of proto/src/ws.rs / proto/ws.schema.json).
//
// One `Session` owns one socket at a time. It keeps what it needs to rebuild the server's state on a
// new socket: the animation it opened and a `restore()` callback that yields the edit ops re-creating
// the current curves. When the socket drops it reconnects with backoff, re-opens and replays.
//
// Edits are flow-controlled: at most one edit is in flight; edits made meanwhile are merged by the
// caller's `pending()` callback and sent when the previous `done` arrives (the server folds too, but
// keeping the socket quiet keeps the page responsive on long takes).

const BINARY_HEADER = 20; // seq u64, start u32, end u32, channels u32 (little-endian)

export class Session extends EventTarget {
  /**
   * @param {string|function(): string} url ws:// or wss:// URL of /v1/session (a function is
   *   called at every connection, so that a new API key applies to the next one)
   * @param {object} hooks `restore()` queues what replays the current edits (after a reconnect),
   *   `pending()` → {ops, locks} to send now, or null when nothing is waiting, `requeue()` takes
   *   back the last sent edit after a `busy`.
   */
  constructor(url, hooks) {
    super();
    this.url = url;
    this.hooks = hooks;
    this.ws = null;
    this.seq = 0;
    this.inFlight = null; // seq of the edit being computed
    this.exports = new Map(); // seq → {resolve, reject}
    this.openMsg = null;
    this.closedWhy = null; // why close() ended the session (an export waiting on it says so)
    this.state = 'idle'; // idle | connecting | open | lost
    this.retries = 0;
    this.retryTimer = null;
    this.busyTimer = null;
  }

  /** Opens a session on an animation (JSON body `{fps, names, frames: rows}` or CSV text). */
  open({ animation = null, csv = null, mode = 'preserve' }) {
    this.openMsg = { type: 'open', options: { mode, binary: true } };
    if (csv !== null) this.openMsg.animation_csv = csv;
    else this.openMsg.animation = animation;
    this.retries = 0;
    this.connect();
  }

  /** Mode is per session: re-opens with the other mode and replays the edits. */
  setMode(mode) {
    if (!this.openMsg) return;
    this.openMsg.options.mode = mode;
    this.retries = 0;
    this.connect();
  }

  /** Ends the session for good; exports still waiting fail with `why`. */
  close(why = 'the session was closed') {
    this.openMsg = null;
    this.closedWhy = why;
    this.rejectExports(why);
    clearTimeout(this.retryTimer);
    if (this.ws) {
      // Nothing more from this socket reaches the page (a new session may already be opening).
      this.ws.onmessage = null;
      this.ws.onclose = null;
      this.ws.close(1000);
    }
    this.ws = null;
    this.setState('idle');
  }

  /** Exports asked on a socket that will not answer them (closed, lost or replaced) fail now. */
  rejectExports(why) {
    for (const { reject } of this.exports.values()) reject(new Error(why));
    this.exports.clear();
  }

  setState(state, detail = {}) {
    this.state = state;
    this.dispatchEvent(new CustomEvent('state', { detail: { state, ...detail } }));
  }

  connect() {
    clearTimeout(this.retryTimer);
    if (this.ws) {
      // The old socket (a mode change) says nothing more: its frames belong to the old state.
      this.ws.onclose = null;
      this.ws.onmessage = null;
      this.ws.close();
      this.rejectExports('the session re-opened before the service answered');
    }
    this.inFlight = null;
    this.setState('connecting');
    const ws = new WebSocket(typeof this.url === 'function' ? this.url() : this.url);
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    ws.onopen = () => ws.send(JSON.stringify(this.openMsg));
    ws.onmessage = (ev) => this.onMessage(ev.data);
    ws.onclose = (ev) => this.onClose(ev);
    ws.onerror = () => {}; // onclose follows with the code
  }

  onClose(ev) {
    if (this.ws === null || !this.openMsg) return;
    this.ws = null;
    this.rejectExports('connection lost');
    const delay = Math.min(8000, 500 * 2 ** Math.min(this.retries, 4));
    this.retries++;
    this.setState('lost', { code: ev.code, reason: ev.reason, retryIn: delay });
    this.retryTimer = setTimeout(() => this.connect(), delay);
  }

  onMessage(data) {
    if (data instanceof ArrayBuffer) return this.onBinary(data);
    let msg;
    try {
      msg = JSON.parse(data);
    } catch {
      return;
    }
    switch (msg.type) {
      case 'opened': {
        const replay = this.everOpened;
        this.everOpened = true;
        this.retries = 0;
        // Re-opened on a replica running another model (a rolling update): the edits replay,
        // but what they give may differ from what the user saw.
        const modelChanged = replay && !!this.model && !!msg.bundle_sha256 && msg.bundle_sha256 !== this.model;
        if (msg.bundle_sha256) this.model = msg.bundle_sha256;
        this.setState('open', { session: msg.session });
        this.emit('opened', { ...msg, replay, modelChanged });
        // A replay is queued by `restore()` and goes out through `pending()`, split to the
        // session's `max_ops` and re-sent when busy, like any edit.
        if (replay) this.hooks.restore();
        this.flush();
        break;
      }
      case 'frames':
        this.emit('frames', { seq: msg.seq, start: msg.start, end: msg.end, rows: msg.weights });
        break;
      case 'done':
        if (this.inFlight !== null && msg.seq >= this.inFlight) this.inFlight = null;
        this.emit('done', msg);
        this.flush();
        break;
      case 'exported': {
        const p = this.exports.get(msg.seq);
        this.exports.delete(msg.seq);
        p?.resolve(msg);
        break;
      }
      case 'error': {
        const p = this.exports.get(msg.seq);
        if (p) {
          this.exports.delete(msg.seq);
          p.reject(new Error(msg.error?.message ?? 'export failed'));
        }
        if (msg.seq !== null && msg.seq === this.inFlight) this.inFlight = null;
        this.emit('error', msg);
        if (!this.everOpened) this.close(); // `open` itself was refused: retrying would not help
        else this.flush();
        break;
      }
      case 'busy':
        // The edit was not applied: its ops are still the caller's pending state, send again later.
        if (msg.seq === this.inFlight) this.inFlight = null;
        this.emit('busy', msg);
        this.hooks.requeue?.(msg.seq);
        clearTimeout(this.busyTimer);
        this.busyTimer = setTimeout(() => this.flush(), Math.max(20, msg.retry_after_ms ?? 100));
        break;
      default:
        break;
    }
  }

  onBinary(buf) {
    if (buf.byteLength < BINARY_HEADER) return;
    const dv = new DataView(buf);
    const seq = Number(dv.getBigUint64(0, true));
    const start = dv.getUint32(8, true), end = dv.getUint32(12, true), channels = dv.getUint32(16, true);
    // Copy: the body may not be 4-byte aligned for a Float32Array view on every engine.
    const flat = new Float32Array(buf.slice(BINARY_HEADER));
    if (flat.length !== (end - start) * channels) return;
    this.emit('frames', { seq, start, end, flat, channels });
  }

  emit(name, detail) {
    this.dispatchEvent(new CustomEvent(name, { detail }));
  }

  /** Sends the caller's pending edit when the socket is open and nothing is in flight. */
  flush() {
    if (this.state !== 'open' || this.inFlight !== null) return;
    const next = this.hooks.pending();
    if (next) this.sendEdit(next);
  }

  sendEdit({ ops, locks }) {
    const seq = ++this.seq;
    const msg = { type: 'edit', seq, ops };
    if (locks) msg.locks = locks; // the page's whole list, `[]` included: it replaces the session's
    this.inFlight = seq;
    this.ws.send(JSON.stringify(msg));
    this.emit('sent', { seq, ops: ops.length });
    return seq;
  }

  /** Asks for the whole current animation; resolves with the `exported` message. */
  export(format = 'csv') {
    if (this.state !== 'open') return Promise.reject(new Error('not connected to the service'));
    const seq = ++this.seq;
    return new Promise((resolve, reject) => {
      this.exports.set(seq, { resolve, reject });
      this.ws.send(JSON.stringify({ type: 'export', seq, format }));
    });
  }
}
