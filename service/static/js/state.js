// The editor's document: original and edited weights, the three kinds of control curves, locks,
// undo/redo, and the bookkeeping of what still has to be sent to the service.
//
// Curves, each T × K row-major (frame t, control k at t*K + k):
//   original  — the controls of the loaded animation (from `opened`);
//   target    — what the user asked for: every edit tool writes here, and the page sends the
//               changed stretch as a `set` with per-frame `values` (absolute, so undo, redo and a
//               replay after a reconnect reproduce exactly the same server state);
//   measured  — the controls of the edited weights the service streamed back (what the face does).

import { frameCount, shortF32 } from './anim.js';

export class Doc {
  constructor(anim, model, controls) {
    this.anim = anim;
    this.model = model;
    this.T = frameCount(anim);
    this.C = anim.names.length;
    this.ids = controls.names;
    this.K = this.ids.length;
    this.original = controls.frames; // Float32Array T × K
    this.target = this.original.slice();
    this.measured = this.original.slice();
    this.weights = anim.frames.slice(); // edited weights, T × C
    this.binding = model.geometry ? model.geometry.bind(anim.names) : null;
    this.lockedControls = new Set(); // control ids the tools leave alone
    this.lockedChannels = new Set(); // blendshape names the service freezes
    this.lockedRanges = []; // [{start, end}] frozen for every channel
    // Controls no tool may edit: id → why (the take carries none of the channels of the region
    // they drive, see `Model.unwritten`, or the service refused an edit of them).
    this.unwritable = new Map();
    this.locksDirty = false;
    this.undoStack = [];
    this.redoStack = [];
    // Bumped by every change of what the service returns; `exported` is its value at the last export.
    this.revision = 0;
    this.exported = 0;
    this.dirty = new Map(); // control index → [start, end) not yet sent
    this.replayQueue = []; // [k, start, end) stretches a fresh session still has to be sent
    this.maxOps = DEFAULT_MAX_OPS; // most ops per edit message (the session's `max_ops`)
    this.lastSent = null;
    // What the session holds: the target as of the last edit the service accepted (a refused
    // edit is taken back to it). A fresh session (`replay`) starts from the original.
    this.accepted = this.original.slice();
    // Largest |edited − original| per block of frames and channel, so the blendshape list costs
    // O(blocks × C) instead of O(T × C) on a long take.
    this.blocks = Math.ceil(this.T / BLOCK);
    this.blockMax = new Float32Array(this.blocks * this.C);
  }

  updateBlocks(start, end) {
    const { C } = this;
    const w = this.weights, src = this.anim.frames;
    for (let b = Math.floor(start / BLOCK); b * BLOCK < end; b++) {
      const row = this.blockMax.subarray(b * C, (b + 1) * C);
      row.fill(0);
      for (let t = b * BLOCK; t < Math.min(this.T, (b + 1) * BLOCK); t++) {
        for (let c = 0; c < C; c++) {
          const d = Math.abs(w[t * C + c] - src[t * C + c]);
          if (d > row[c]) row[c] = d;
        }
      }
    }
  }

  control(k) {
    return this.model.controls.find((c) => c.id === this.ids[k]) ?? { id: this.ids[k], region: 'lower_face' };
  }

  /** Is frame t of control k protected by a lock? */
  locked(k, t) {
    if (this.lockedControls.has(this.ids[k]) || this.unwritable.has(this.ids[k])) return true;
    return this.lockedRanges.some((r) => t >= r.start && t < r.end);
  }

  /**
   * Starts an undoable change of control k over [start, end): returns the values before it, to be
   * passed to `commit` once the tool is done (a drag calls `write` many times, `commit` once).
   */
  snapshot(k, start, end) {
    const out = new Float32Array(end - start);
    for (let t = start; t < end; t++) out[t - start] = this.target[t * this.K + k];
    return out;
  }

  /** Writes target values of control k from `start` (skipping locked frames) and marks them dirty. */
  write(k, start, values) {
    let lo = Infinity, hi = -Infinity;
    for (let i = 0; i < values.length; i++) {
      const t = start + i;
      if (t < 0 || t >= this.T || this.locked(k, t)) continue;
      const v = values[i];
      if (!Number.isFinite(v)) continue;
      this.target[t * this.K + k] = v;
      lo = Math.min(lo, t);
      hi = Math.max(hi, t + 1);
    }
    if (lo < hi) this.markDirty(k, lo, hi);
  }

  markDirty(k, start, end) {
    const d = this.dirty.get(k);
    this.dirty.set(k, d ? [Math.min(d[0], start), Math.max(d[1], end)] : [start, end]);
  }

  /** Records a finished change (one entry per user action, possibly several controls). */
  commit(changes, label) {
    const entry = changes
      .map(({ k, start, before }) => ({ k, start, before, after: this.snapshot(k, start, start + before.length) }))
      .filter((c) => c.before.some((v, i) => v !== c.after[i]));
    if (entry.length === 0) return false;
    this.pushUndo({ label, entry });
    this.revision++;
    return true;
  }

  /** A new undo step (edits or locks): the oldest goes past `MAX_UNDO`, redo is cleared. */
  pushUndo(step) {
    this.undoStack.push(step);
    if (this.undoStack.length > MAX_UNDO) this.undoStack.shift();
    this.redoStack = [];
  }

  /** The locks changed: send them, and count it as a change. */
  changeLocks() {
    this.locksDirty = true;
    this.revision++;
  }

  /** Every lock (ranges, blendshapes, control padlocks) as a value, for `commitLocks` and undo. */
  lockState() {
    return { ranges: this.lockedRanges.map((r) => ({ ...r })), channels: [...this.lockedChannels], controls: [...this.lockedControls] };
  }

  setLockState(s) {
    this.lockedRanges = s.ranges.map((r) => ({ ...r }));
    this.lockedChannels = new Set(s.channels);
    this.lockedControls = new Set(s.controls);
  }

  /**
   * Records a change of the locks made since `before` (a `lockState()`) as one undo step, like an
   * edit: undo puts the locks back as they were (and sends them), redo as they are now.
   */
  commitLocks(before, label) {
    const after = this.lockState();
    if (JSON.stringify(before) === JSON.stringify(after)) return false;
    this.pushUndo({ label, entry: [], locks: { before, after } });
    this.changeLocks();
    return true;
  }

  /**
   * Are there edits or locks that were not exported since the last change? (Nothing to lose once
   * every edit is undone and every lock cleared: the take is the file again.) Locks count alone:
   * they change what the service returns, and setting them up is work too.
   */
  unsaved() {
    return (this.undoStack.length > 0 || this.hasLocks()) && this.revision !== this.exported;
  }

  /** Locks the service applies (blendshapes, frame ranges); a control's padlock is the page's own. */
  hasLocks() {
    return this.lockedChannels.size > 0 || this.lockedRanges.length > 0;
  }

  restoreValues(entry, which) {
    for (const c of entry) {
      const vals = c[which];
      for (let i = 0; i < vals.length; i++) this.target[(c.start + i) * this.K + c.k] = vals[i];
      this.markDirty(c.k, c.start, c.start + vals.length);
    }
  }

  undo() {
    const e = this.undoStack.pop();
    if (!e) return null;
    this.restoreValues(e.entry, 'before');
    if (e.locks) this.restoreLocks(e.locks.before);
    this.redoStack.push(e);
    this.revision++;
    return e.label;
  }

  redo() {
    const e = this.redoStack.pop();
    if (!e) return null;
    this.restoreValues(e.entry, 'after');
    if (e.locks) this.restoreLocks(e.locks.after);
    this.undoStack.push(e);
    this.revision++;
    return e.label;
  }

  restoreLocks(state) {
    this.setLockState(state);
    this.locksDirty = true;
  }

  /** The service's lock list (see proto Lock), sent with every edit: it replaces the session's, `[]` clears them. */
  wireLocks() {
    const locks = [];
    if (this.lockedChannels.size) locks.push({ channels: [...this.lockedChannels] });
    for (const r of this.lockedRanges) locks.push({ channels: [], start: r.start, end: r.end });
    return locks;
  }

  setOp(k, start, end) {
    const values = [];
    for (let t = start; t < end; t++) values.push(shortF32(this.target[t * this.K + k])); // exact f32: undo restores bit for bit
    return { op: 'set', control: this.ids[k], start, end, values };
  }

  /**
   * Ops + locks waiting to be sent (and clears them), or null. A replay goes first, at most
   * `maxOps` stretches per message; its values are read now, so an edit made meanwhile is never
   * overwritten by an older copy. What went is kept in `lastSent` (op by op, in the message's
   * order) until the service answers it: `accept` on its `done`, `refuse` on its `error`,
   * `requeue` on `busy`.
   */
  takePending() {
    if (this.dirty.size === 0 && !this.locksDirty && this.replayQueue.length === 0) return null;
    let sent;
    if (this.replayQueue.length > 0) {
      sent = this.replayQueue.splice(0, this.maxOps).map(([k, s, e]) => ({ k, s, e, replay: true }));
    } else {
      sent = [...this.dirty].map(([k, [s, e]]) => ({ k, s, e, replay: false }));
      this.dirty.clear();
    }
    // A control no edit can reach never goes (the service would refuse the whole message).
    sent = sent.filter(({ k }) => !this.unwritable.has(this.ids[k]));
    const ops = sent.map(({ k, s, e }) => this.setOp(k, s, e));
    sent.forEach((o, i) => { o.values = ops[i].values; });
    this.lastSent = { sent, locksDirty: this.locksDirty, seq: null };
    this.locksDirty = false;
    return { ops, locks: this.wireLocks() };
  }

  /** The service accepted the last sent edit (its `done`): the session holds its values now. */
  accept() {
    if (!this.lastSent) return;
    for (const { k, s, values } of this.lastSent.sent) values.forEach((v, i) => { this.accepted[(s + i) * this.K + k] = Math.fround(v); });
    this.lastSent = null;
  }

  /**
   * The service refused the last sent edit (an `error` naming `field`, e.g. `ops[1].op`): it
   * changed nothing, so the other ops of that message are queued again, and the refused one's
   * control is taken back to what the session holds (its requested curve shows what the service
   * has) and is not offered any more (`why`). Returns what was refused, `{control, start, end}`,
   * or null when the error names no op of it (the page then shows the service's message).
   */
  refuse(field, why) {
    const last = this.lastSent;
    if (!last) return null;
    this.lastSent = null;
    const i = Number(/^ops\[(\d+)\]/.exec(field ?? '')?.[1] ?? -1);
    const bad = last.sent[i];
    if (!bad) return null;
    for (const o of last.sent) {
      if (o === bad) continue;
      if (o.replay) this.replayQueue.unshift([o.k, o.s, o.e]);
      else this.markDirty(o.k, o.s, o.e);
    }
    if (last.locksDirty) this.locksDirty = true;
    const id = this.ids[bad.k];
    for (let t = 0; t < this.T; t++) this.target[t * this.K + bad.k] = this.accepted[t * this.K + bad.k];
    this.dirty.delete(bad.k);
    this.replayQueue = this.replayQueue.filter(([k]) => k !== bad.k);
    this.unwritable.set(id, why);
    this.revision++;
    return { control: id, start: bad.s, end: bad.e };
  }

  /** The last sent edit was refused (busy): mark its stretches to be sent again. */
  requeue() {
    if (!this.lastSent) return;
    this.replayQueue.unshift(...this.lastSent.sent.filter((o) => o.replay).map(({ k, s, e }) => [k, s, e]));
    for (const o of this.lastSent.sent) if (!o.replay) this.markDirty(o.k, o.s, o.e);
    if (this.lastSent.locksDirty) this.locksDirty = true;
    this.lastSent = null;
  }

  /**
   * Queues what rebuilds the current state on a freshly opened session (after a reconnect or a
   * mode change): every stretch that differs from the original, and the locks. `takePending`
   * then sends it in messages of at most `maxOps` ops, re-queued like any edit when busy.
   */
  replay() {
    this.replayQueue = [];
    for (let k = 0; k < this.K; k++) {
      if (this.unwritable.has(this.ids[k])) continue;
      let s = -1;
      for (let t = 0; t <= this.T; t++) {
        const diff = t < this.T && this.target[t * this.K + k] !== this.original[t * this.K + k];
        if (diff && s < 0) s = t;
        if (!diff && s >= 0) {
          this.replayQueue.push([k, s, t]);
          s = -1;
        }
      }
    }
    this.dirty.clear();
    this.lastSent = null;
    this.accepted.set(this.original);
    this.locksDirty = this.wireLocks().length > 0;
  }

  /**
   * Back to the input's weights (a fresh session starts from them; it then streams every frame the
   * replayed edits change, so nothing stale survives a reconnect or a mode change).
   */
  resetWeights() {
    this.weights.set(this.anim.frames);
    this.measured.set(this.original);
    this.blockMax.fill(0);
  }

  /** Applies streamed weights for frames [start, end) and re-measures their controls. */
  applyFrames(start, end, get) {
    const { C, K } = this;
    for (let t = start; t < end; t++) for (let c = 0; c < C; c++) this.weights[t * C + c] = get(t - start, c);
    this.updateBlocks(start, end);
    if (this.binding) {
      const p = new Float64Array(this.model.geometry.ids.length * 3);
      const vals = new Float64Array(this.model.controls.length);
      const map = this.ids.map((id) => this.model.index(id));
      for (let t = start; t < end; t++) {
        this.model.geometry.points(this.weights, C, t, this.binding, p);
        this.model.controlsAt(p, vals);
        for (let k = 0; k < K; k++) if (map[k] >= 0) this.measured[t * K + k] = vals[map[k]];
      }
    }
  }

  /** Per channel: largest |edited − original| over the take, and at frame t. */
  changes(t) {
    const { C } = this;
    const max = new Float32Array(C);
    const src = this.anim.frames, w = this.weights;
    for (let b = 0; b < this.blocks; b++) {
      for (let c = 0; c < C; c++) if (this.blockMax[b * C + c] > max[c]) max[c] = this.blockMax[b * C + c];
    }
    return this.anim.names.map((name, c) => ({
      name, c, max: max[c], now: w[t * C + c] - src[t * C + c], orig: src[t * C + c], edited: w[t * C + c],
    }));
  }
}

const BLOCK = 256;
// Most ops per edit message until the session says (`opened.max_ops`; the service's default).
const DEFAULT_MAX_OPS = 1000;
/** Undo steps kept; the oldest goes first. */
const MAX_UNDO = 200;
