// The timeline: one canvas with a time ruler and one lane per control, grouped by region.
//
// The lane labels (with their lock buttons) are DOM elements laid out beside the canvas at the same
// heights, so they stay accessible; the curves are drawn on the canvas. Curves are decimated to one
// min/max pair per pixel column when the view holds more frames than pixels, so a 10-minute 60 fps
// take (36 000 frames) costs a few thousand line segments per lane.

import { REGIONS } from './model.js';
import { ICONS } from './icons.js';
import { frameAtTime, timeAt, timingGaps } from './anim.js';

export const RULER = 26; // px
export const HEADER = 20; // region header row
const BELOW = 4; // canvas below the last lane
// One control's lane: LANE until the lanes are fitted to their box, then its height shared among
// them, at least LANE_MIN (a label's two lines) and at most LANE_MAX.
export const LANE = 50, LANE_MIN = 34, LANE_MAX = 90;

const TARGET = '#7048e8'; // the requested curve: distinct from every region colour

const COLORS = {
  lower_face: '#d9480f',
  upper_face: '#2b8a3e',
  eyelids: '#1971c2',
};

export class Timeline extends EventTarget {
  constructor(canvas, labels) {
    super();
    this.canvas = canvas;
    this.labels = labels;
    this.box = labels.parentElement; // the lanes' box (#timeline): the page's layout gives it its height
    this.ctx = canvas.getContext('2d');
    this.doc = null;
    this.view = { start: 0, end: 1 }; // frames, end exclusive (fractional)
    this.cursor = 0;
    this.selection = null; // {start, end}
    this.active = 0; // control lane the range tools act on
    this.lanes = []; // {k, y, h, region}
    this.needsDraw = true;
    this.drag = null;
    this.showTarget = true;
    canvas.addEventListener('pointerdown', (e) => this.onDown(e));
    canvas.addEventListener('pointermove', (e) => this.onMove(e));
    canvas.addEventListener('pointerup', (e) => this.onUp(e));
    canvas.addEventListener('pointercancel', (e) => this.onUp(e));
    canvas.addEventListener('pointerleave', () => { this.hover = null; this.invalidate(); });
    canvas.addEventListener('wheel', (e) => this.onWheel(e), { passive: false });
    new ResizeObserver(() => this.resize()).observe(canvas.parentElement);
    new ResizeObserver(() => this.relayout()).observe(this.box);
  }

  /** Lane height that fits every lane in the lanes' box (below the ruler and the region headers). */
  fitLaneHeight() {
    const regions = new Set(this.doc.ids.map((_, k) => this.doc.control(k).region)).size;
    const room = this.box.clientHeight - BELOW - RULER - regions * HEADER;
    return Math.max(LANE_MIN, Math.min(LANE_MAX, Math.floor(room / this.doc.K)));
  }

  setDoc(doc) {
    this.doc = doc;
    this.laneH = LANE;
    this.view = { start: 0, end: doc.T };
    this.gaps = timingGaps(doc.anim);
    this.cursor = 0;
    this.selection = null;
    this.layout();
    this.ranges = this.computeRanges();
    this.resize();
  }

  /** The lanes' box resized (the window, a bar above it): lanes may grow or shrink. */
  relayout() {
    if (!this.doc) return;
    const h = this.fitLaneHeight();
    if (h === this.laneH) return;
    this.laneH = h;
    this.layout();
    this.setActive(this.active);
    this.refreshLabels();
    this.resize();
  }

  /** Lanes in region order; builds the DOM labels beside the canvas. */
  layout() {
    const doc = this.doc;
    this.lanes = [];
    this.headers = [];
    this.labels.replaceChildren();
    let y = RULER;
    const spacer = document.createElement('div');
    spacer.style.height = `${RULER}px`;
    spacer.className = 'lane-spacer';
    this.labels.append(spacer);
    for (const region of REGIONS) {
      // A control the take carries no channel of is not offered (the service would refuse its edits).
      const ks = doc.ids.map((_, k) => k).filter((k) => doc.control(k).region === region.id && !doc.absent?.has(doc.ids[k]));
      if (ks.length === 0) continue;
      const h = document.createElement('div');
      h.className = 'region-header';
      h.style.height = `${HEADER}px`;
      h.textContent = region.label;
      h.style.color = COLORS[region.id];
      this.labels.append(h);
      this.headers.push({ y, label: region.label, region: region.id });
      y += HEADER;
      for (const k of ks) {
        this.lanes.push({ k, y, h: this.laneH, region: region.id });
        this.labels.append(this.laneLabel(k));
        y += this.laneH;
      }
    }
    this.height = y + BELOW;
  }

  laneLabel(k) {
    const doc = this.doc;
    const c = doc.control(k);
    const row = document.createElement('div');
    row.className = 'lane-label';
    row.style.height = `${this.laneH}px`;
    row.dataset.control = c.id;
    const name = document.createElement('button');
    name.type = 'button';
    name.className = 'lane-name';
    name.textContent = c.id.replaceAll('_', ' ');
    name.title = `${c.description || c.id} (${c.unit ?? 'cm'}). Click to make it the active control.`;
    name.setAttribute('aria-label', `Control ${c.id}: make active`);
    name.addEventListener('click', () => this.setActive(k));
    const lock = document.createElement('button');
    lock.type = 'button';
    lock.className = 'lane-lock';
    lock.setAttribute('aria-pressed', 'false');
    lock.setAttribute('aria-label', `Lock control ${c.id}`);
    lock.title = 'Lock this control: no tool changes it';
    lock.innerHTML = ICONS.lockOpen;
    lock.addEventListener('click', () => this.dispatchEvent(new CustomEvent('lock-control', { detail: { k } })));
    const value = document.createElement('span');
    value.className = 'lane-value';
    row.append(name, lock, value);
    return row;
  }

  setActive(k) {
    this.active = k;
    for (const el of this.labels.querySelectorAll('.lane-label')) {
      el.classList.toggle('active', el.dataset.control === this.doc.ids[k]);
    }
    this.dispatchEvent(new CustomEvent('active', { detail: { k } }));
    this.invalidate();
  }

  /** Refreshes the lock buttons and the value readouts beside the lanes. */
  refreshLabels() {
    const doc = this.doc;
    for (const el of this.labels.querySelectorAll('.lane-label')) {
      const k = doc.ids.indexOf(el.dataset.control);
      const why = doc.unwritable.get(el.dataset.control);
      const locked = doc.lockedControls.has(el.dataset.control) || why !== undefined;
      const btn = el.querySelector('.lane-lock');
      btn.disabled = why !== undefined;
      if (why !== undefined) btn.title = `Not editable: ${why}`;
      btn.setAttribute('aria-pressed', String(locked));
      btn.innerHTML = locked ? ICONS.lockClosed : ICONS.lockOpen;
      btn.setAttribute('aria-label', `${locked ? 'Unlock' : 'Lock'} control ${el.dataset.control}`);
      el.classList.toggle('locked', locked);
      const t = Math.min(doc.T - 1, Math.round(this.cursor));
      const unit = doc.control(k).unit ?? 'cm';
      const req = doc.target[t * doc.K + k], orig = doc.original[t * doc.K + k];
      el.querySelector('.lane-value').textContent = req !== orig
        ? `${doc.measured[t * doc.K + k].toFixed(2)} ${unit} (asked ${req.toFixed(2)})`
        : `${doc.measured[t * doc.K + k].toFixed(2)} ${unit}`;
    }
  }

  /**
   * Per lane: the vertical value range, from the take's own values (original and requested) so that
   * small motions stay readable; closing controls always show 0 so "closed" is on the lane.
   */
  computeRanges() {
    const doc = this.doc;
    return doc.ids.map((_, k) => {
      const c = doc.control(k);
      let lo = Infinity, hi = -Infinity;
      for (const data of [doc.original, doc.target]) {
        for (let t = 0; t < doc.T; t++) {
          const v = data[t * doc.K + k];
          if (v < lo) lo = v;
          if (v > hi) hi = v;
        }
      }
      if (c.id === 'lips_inner_vertical' || c.id.startsWith('eyelid')) lo = 0;
      const span = Math.max(hi - lo, 0.4);
      const mid = (hi + lo) / 2;
      return [Math.max(0, mid - span * 0.58), mid + span * 0.62];
    });
  }

  /** Re-fits the lanes after an edit that went outside them (not during a drag: the lane would move). */
  refit() {
    const next = this.computeRanges();
    const grew = next.some(([lo, hi], k) => lo < this.ranges[k][0] || hi > this.ranges[k][1]);
    if (grew) {
      this.ranges = next;
      this.invalidate();
    }
  }

  resize() {
    const parent = this.canvas.parentElement;
    const w = Math.max(200, parent.clientWidth);
    const h = this.height ?? 300;
    const dpr = window.devicePixelRatio || 1;
    this.canvas.width = Math.round(w * dpr);
    this.canvas.height = Math.round(h * dpr);
    this.canvas.style.width = `${w}px`;
    this.canvas.style.height = `${h}px`;
    this.width = w;
    this.ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    this.invalidate();
  }

  invalidate() {
    this.needsDraw = true;
  }

  // Coordinates ----------------------------------------------------------------------------------
  xOf(f) {
    return ((f - this.view.start) / (this.view.end - this.view.start)) * this.width;
  }
  frameAt(x) {
    return this.view.start + (x / this.width) * (this.view.end - this.view.start);
  }
  /** The frame a click at x acts on. */
  frameUnder(x) {
    return Math.max(0, Math.min(this.doc.T - 1, Math.round(this.frameAt(x))));
  }
  yOf(lane, v) {
    const [lo, hi] = this.ranges[lane.k];
    return lane.y + lane.h - 4 - ((v - lo) / (hi - lo)) * (lane.h - 8);
  }
  valueAt(lane, y) {
    const [lo, hi] = this.ranges[lane.k];
    return lo + ((lane.y + lane.h - 4 - y) / (lane.h - 8)) * (hi - lo);
  }
  laneAt(y) {
    return this.lanes.find((l) => y >= l.y && y < l.y + l.h) ?? null;
  }

  /** Zooms by `factor` around frame `f` (factor < 1 zooms in). */
  zoom(factor, f = (this.view.start + this.view.end) / 2) {
    const T = this.doc.T;
    const span = Math.min(T, Math.max(20, (this.view.end - this.view.start) * factor));
    let start = f - ((f - this.view.start) / (this.view.end - this.view.start)) * span;
    start = Math.max(0, Math.min(T - span, start));
    this.view = { start, end: start + span };
    this.emitView();
  }

  /** Scrolls so that the view starts at frame `start`. */
  scrollTo(start) {
    const span = this.view.end - this.view.start;
    start = Math.max(0, Math.min(this.doc.T - span, start));
    this.view = { start, end: start + span };
    this.emitView();
  }

  /** Keeps frame f visible (used while playing). */
  follow(f) {
    const span = this.view.end - this.view.start;
    if (f < this.view.start || f > this.view.end - span * 0.05) this.scrollTo(f - span * 0.1);
  }

  emitView() {
    this.invalidate();
    this.dispatchEvent(new CustomEvent('view', { detail: this.view }));
  }

  // Pointer --------------------------------------------------------------------------------------
  pos(e) {
    const r = this.canvas.getBoundingClientRect();
    return { x: e.clientX - r.left, y: e.clientY - r.top };
  }

  onDown(e) {
    if (!this.doc || e.button !== 0) return;
    const { x, y } = this.pos(e);
    const f = this.frameUnder(x);
    this.canvas.setPointerCapture(e.pointerId);
    const lane = this.laneAt(y);
    if (y < RULER || !lane) {
      // On the ruler: grab a selection edge (within 5 px) to move it, anywhere else to scrub.
      const sel = this.selection;
      const edge = sel && [sel.start, sel.end].find((e) => Math.abs(this.xOf(e) - x) <= 5);
      if (edge !== undefined) {
        this.drag = { kind: 'select', f0: edge === sel.start ? sel.end - 1 : sel.start };
        return;
      }
      this.drag = { kind: 'scrub' };
      this.setCursor(f);
      return;
    }
    if (lane.k !== this.active) this.setActive(lane.k);
    if (this.tool === 'select' || e.shiftKey) {
      this.drag = { kind: 'select', f0: f };
      this.setSelection({ start: f, end: f + 1 });
      return;
    }
    this.drag = { kind: 'brush', lane, footprint: { x, y } };
    this.dispatchEvent(new CustomEvent('brush-start', { detail: { k: lane.k, f, v: this.valueAt(lane, y) } }));
  }

  onMove(e) {
    if (!this.drag) {
      if (this.doc) {
        this.hover = this.pos(e);
        const sel = this.selection, h = this.hover;
        const onEdge = h.y < RULER && sel && [sel.start, sel.end].some((f) => Math.abs(this.xOf(f) - h.x) <= 5);
        this.canvas.style.cursor = onEdge ? 'ew-resize' : h.y < RULER ? 'pointer' : '';
        this.invalidate();
      }
      return;
    }
    const { x, y } = this.pos(e);
    const f = this.frameUnder(x);
    if (this.drag.kind === 'scrub') this.setCursor(f);
    else if (this.drag.kind === 'select') {
      const a = Math.min(this.drag.f0, f), b = Math.max(this.drag.f0, f) + 1;
      this.setSelection({ start: a, end: b });
    } else if (this.drag.kind === 'brush') {
      this.dispatchEvent(new CustomEvent('brush-move', { detail: { v: this.valueAt(this.drag.lane, y) } }));
    }
  }

  onUp(e) {
    if (!this.drag) return;
    this.invalidate();
    if (this.drag.kind === 'brush') this.dispatchEvent(new CustomEvent('brush-end'));
    if (this.drag.kind === 'select') this.dispatchEvent(new CustomEvent('selection', { detail: this.selection }));
    this.drag = null;
    try {
      this.canvas.releasePointerCapture(e.pointerId);
    } catch {
      /* already released */
    }
  }

  onWheel(e) {
    if (!this.doc) return;
    e.preventDefault();
    const { x } = this.pos(e);
    if (e.shiftKey || Math.abs(e.deltaX) > Math.abs(e.deltaY)) {
      const d = e.deltaX || e.deltaY;
      this.scrollTo(this.view.start + (d / this.width) * (this.view.end - this.view.start));
    } else {
      this.zoom(Math.exp(e.deltaY * 0.002), this.frameAt(x));
    }
  }

  setCursor(f) {
    if (!Number.isFinite(f) || !this.doc) return;
    this.cursor = Math.max(0, Math.min(this.doc.T - 1, f));
    this.invalidate();
    this.dispatchEvent(new CustomEvent('cursor', { detail: { f } }));
  }

  setSelection(sel) {
    this.selection = sel;
    this.invalidate();
  }

  // Drawing --------------------------------------------------------------------------------------
  draw() {
    if (!this.needsDraw || !this.doc) return;
    this.needsDraw = false;
    const { ctx, width } = this;
    const doc = this.doc;
    const css = getComputedStyle(this.canvas);
    const fg = css.getPropertyValue('--fg').trim() || '#222';
    const muted = css.getPropertyValue('--muted').trim() || '#888';
    const grid = css.getPropertyValue('--grid').trim() || '#eee';
    ctx.clearRect(0, 0, width, this.height);
    this.drawRuler(ctx, fg, muted, grid);
    for (const h of this.headers) {
      ctx.fillStyle = grid;
      ctx.fillRect(0, h.y, width, HEADER);
    }
    for (const lane of this.lanes) this.drawLane(lane, fg, muted, grid);
    // Selection band and cursor across every lane.
    if (this.selection) {
      const x0 = this.xOf(this.selection.start), x1 = this.xOf(this.selection.end);
      ctx.fillStyle = 'rgba(250, 176, 5, 0.16)';
      ctx.fillRect(x0, RULER, Math.max(1, x1 - x0), this.height - RULER);
      ctx.strokeStyle = 'rgba(230, 119, 0, 0.8)';
      ctx.lineWidth = 1;
      ctx.strokeRect(x0 + 0.5, 0.5, Math.max(1, x1 - x0 - 1), RULER - 1);
    }
    this.drawBrushFootprint();
    const xc = this.xOf(this.cursor);
    ctx.strokeStyle = '#e03131';
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    ctx.moveTo(xc, 0);
    ctx.lineTo(xc, this.height);
    ctx.stroke();
  }

  /**
   * Where the brush would act: its falloff over ±width (a time: width frames at the take's rate)
   * around the frame under the pointer, drawn on the take's clock, so it stops at a gap as the stroke does.
   */
  drawBrushFootprint() {
    const h = this.drag?.kind === 'brush' ? this.drag.footprint : this.hover;
    if (!h || this.tool !== 'brush' || (this.drag && this.drag.kind !== 'brush')) return;
    const lane = this.drag?.lane ?? this.laneAt(h.y);
    if (!lane) return;
    const { ctx } = this;
    const anim = this.doc.anim;
    const s = timeAt(anim, this.frameUnder(h.x)), w = (this.brushWidth ?? 20) / anim.fps;
    const xAt = (u) => this.xOf(frameAtTime(anim, s + u * w));
    ctx.save();
    ctx.fillStyle = 'rgba(112, 72, 232, 0.10)';
    ctx.beginPath();
    ctx.moveTo(xAt(-1), lane.y + lane.h);
    for (let i = 0; i <= 40; i++) {
      const u = -1 + i / 20;
      ctx.lineTo(xAt(u), lane.y + lane.h - (lane.h - 6) * 0.5 * (1 + Math.cos(Math.PI * u)));
    }
    ctx.lineTo(xAt(1), lane.y + lane.h);
    ctx.closePath();
    ctx.fill();
    ctx.restore();
  }

  drawRuler(ctx, fg, muted, grid) {
    ctx.fillStyle = grid;
    ctx.fillRect(0, 0, this.width, RULER);
    ctx.fillStyle = muted;
    ctx.font = '11px system-ui, sans-serif';
    ctx.strokeStyle = muted;
    ctx.lineWidth = 1;
    for (const { f, label } of this.rulerTicks()) {
      const x = Math.round(this.xOf(f)) + 0.5;
      ctx.beginPath();
      ctx.moveTo(x, RULER - 8);
      ctx.lineTo(x, RULER);
      ctx.stroke();
      ctx.fillText(label, x + 3, 12);
    }
    this.drawGaps(ctx, grid);
  }

  /** The ruler's ticks in the current view (`rulerTicks` below). */
  rulerTicks() {
    return rulerTicks(this.doc.anim, this.view, this.width);
  }

  /** Where the take's timing jumps (tracking lost): a dashed line, labelled with the time it skips where there is room. */
  drawGaps(ctx, grid) {
    ctx.save();
    ctx.font = '10px system-ui, sans-serif';
    let free = -Infinity; // first x a label may use
    for (const g of this.gaps ?? []) {
      if (g.frame < this.view.start || g.frame > this.view.end) continue;
      const x = Math.round(this.xOf(g.frame - 0.5)) + 0.5;
      ctx.strokeStyle = 'rgba(134, 142, 150, 0.8)';
      ctx.setLineDash([2, 2]);
      ctx.beginPath();
      ctx.moveTo(x, RULER - 10);
      ctx.lineTo(x, this.height);
      ctx.stroke();
      const text = `gap ${g.seconds.toFixed(1)} s`;
      const w = ctx.measureText(text).width;
      if (x + 2 < free) continue;
      ctx.fillStyle = grid; // over the ruler's ticks
      ctx.fillRect(x + 1, RULER - 11, w + 4, 11);
      ctx.fillStyle = 'rgb(134, 142, 150)';
      ctx.fillText(text, x + 3, RULER - 2);
      free = x + w + 8;
    }
    ctx.restore();
  }

  drawLane(lane, fg, muted, grid) {
    const { ctx, width, doc } = this;
    const k = lane.k;
    const color = COLORS[lane.region] ?? fg;
    ctx.save();
    ctx.beginPath();
    ctx.rect(0, lane.y, width, lane.h);
    ctx.clip();
    if (k === this.active) {
      ctx.fillStyle = 'rgba(250, 176, 5, 0.07)';
      ctx.fillRect(0, lane.y, width, lane.h);
    }
    ctx.strokeStyle = grid;
    ctx.beginPath();
    ctx.moveTo(0, lane.y + lane.h - 0.5);
    ctx.lineTo(width, lane.y + lane.h - 0.5);
    ctx.stroke();
    // Locks: hatched ranges, or the whole lane.
    const locked = doc.lockedControls.has(doc.ids[k]) || doc.unwritable.has(doc.ids[k]);
    const hatch = (x0, x1) => {
      ctx.fillStyle = 'rgba(134, 142, 150, 0.18)';
      ctx.fillRect(x0, lane.y, x1 - x0, lane.h);
      ctx.strokeStyle = 'rgba(134, 142, 150, 0.35)';
      ctx.beginPath();
      for (let x = x0 - lane.h; x < x1; x += 8) {
        ctx.moveTo(Math.max(x0, x), lane.y + lane.h - Math.max(0, x0 - x));
        ctx.lineTo(Math.min(x1, x + lane.h), lane.y + Math.max(0, x + lane.h - x1));
      }
      ctx.stroke();
    };
    if (locked) hatch(0, width);
    else for (const r of doc.lockedRanges) hatch(this.xOf(r.start), this.xOf(r.end));
    // Closure threshold of the mouth and lids, where the bundle gives one.
    const thr = doc.ids[k] === 'lips_inner_vertical' ? doc.model.closure.mouth_threshold_cm
      : doc.ids[k].startsWith('eyelid') ? doc.model.closure.eyelid_threshold_cm : null;
    if (thr !== null) {
      const y = Math.round(this.yOf(lane, thr)) + 0.5;
      ctx.strokeStyle = 'rgba(224, 49, 49, 0.45)';
      ctx.setLineDash([2, 3]);
      ctx.beginPath();
      ctx.moveTo(0, y);
      ctx.lineTo(width, y);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    // Original dashed, requested (target) thin, edited (measured) solid on top.
    this.curve(lane, doc.original, muted, 1.2, [5, 4]);
    if (this.showTarget) this.curve(lane, doc.target, TARGET, 1.6, [3, 3], doc.original);
    this.curve(lane, doc.measured, color, 1.8, []);
    if (thr !== null) {
      // The label on top of the curves, on a light plate.
      const y = Math.round(this.yOf(lane, thr)) + 0.5;
      ctx.font = '10px system-ui, sans-serif';
      ctx.fillStyle = 'rgba(255, 255, 255, 0.85)';
      ctx.fillRect(width - 44, y - 11, 40, 10);
      ctx.fillStyle = 'rgba(224, 49, 49, 0.85)';
      ctx.fillText('closed', width - 40, y - 2);
    }
    ctx.restore();
  }

  /**
   * Strokes one curve of lane k. With `only`, draws nothing where the curve equals `only` (the
   * target line shows up only where the user asked for something different from the original).
   */
  curve(lane, data, color, width, dash, only = null) {
    const { ctx, doc } = this;
    const K = doc.K, k = lane.k;
    const f0 = Math.max(0, Math.floor(this.view.start) - 1);
    const f1 = Math.min(doc.T, Math.ceil(this.view.end) + 1);
    const perPx = (this.view.end - this.view.start) / this.width;
    ctx.strokeStyle = color;
    ctx.lineWidth = width;
    ctx.setLineDash(dash);
    ctx.beginPath();
    let pen = false;
    if (perPx <= 1.5) {
      for (let t = f0; t < f1; t++) {
        const v = data[t * K + k];
        if (only && v === only[t * K + k] && (t === 0 || data[(t - 1) * K + k] === only[(t - 1) * K + k])
          && (t + 1 >= doc.T || data[(t + 1) * K + k] === only[(t + 1) * K + k])) {
          pen = false;
          continue;
        }
        const x = this.xOf(t), y = this.yOf(lane, v);
        if (pen) ctx.lineTo(x, y);
        else ctx.moveTo(x, y);
        pen = true;
      }
    } else {
      // One min/max pair per pixel column.
      for (let px = 0; px < this.width; px++) {
        const a = Math.max(0, Math.floor(this.frameAt(px))), b = Math.min(doc.T, Math.max(a + 1, Math.floor(this.frameAt(px + 1))));
        let lo = Infinity, hi = -Infinity, differs = !only;
        for (let t = a; t < b; t++) {
          const v = data[t * K + k];
          if (v < lo) lo = v;
          if (v > hi) hi = v;
          if (only && v !== only[t * K + k]) differs = true;
        }
        if (!differs || lo === Infinity) {
          pen = false;
          continue;
        }
        const y0 = this.yOf(lane, lo), y1 = this.yOf(lane, hi);
        if (pen) ctx.lineTo(px, y0);
        else ctx.moveTo(px, y0);
        if (y1 !== y0) ctx.lineTo(px + 0.5, y1);
        pen = true;
      }
    }
    ctx.stroke();
    ctx.setLineDash([]);
  }
}

/**
 * The ruler's ticks over `view` (frames) of `anim`, `width` pixels wide: `{f, label}` at round times
 * of the take's own clock (its timecodes), none inside a gap of the timing (lost tracking).
 */
export function rulerTicks(anim, view, width) {
  const t0 = timeAt(anim, view.start), t1 = timeAt(anim, view.end);
  const steps = [0.1, 0.2, 0.5, 1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 1800];
  const step = steps.find((s) => (s / (t1 - t0)) * width >= 70) ?? 3600;
  const ticks = [];
  // Whole multiples of the step, so that no sum of steps drifts off the label it gets.
  for (let i = Math.ceil(t0 / step - 1e-9); i * step <= t1 + 1e-9; i++) {
    const s = i * step;
    const f = frameAtTime(anim, s);
    if (!inGap(anim, f, s)) ticks.push({ f, label: clockLabel(s, step) });
  }
  return ticks;
}

/** Does time s (at fractional frame f) fall inside a jump of the timing, away from both its frames? */
function inGap(anim, f, s) {
  const { times, fps } = anim;
  const i = Math.floor(f);
  if (!times || i < 0 || i + 1 >= times.length || times[i + 1] - times[i] <= 1.5 / fps) return false;
  return s > times[i] + 0.5 / fps && s < times[i + 1] - 0.5 / fps;
}

/** A ruler label for s seconds: `12.5 s` under a minute, `m:ss` or `m:ss.f` from there (tenths when the step is under 1 s). */
export function clockLabel(s, step = 1) {
  const scale = step < 1 ? 10 : 1;
  const n = Math.round(s * scale); // in units of the label's last digit
  if (n < 60 * scale) return `${n / scale} s`;
  const m = Math.floor(n / (60 * scale));
  const rest = n - m * 60 * scale;
  const ss = String(Math.floor(rest / scale)).padStart(2, '0');
  const frac = rest % scale;
  return frac ? `${m}:${ss}.${frac}` : `${m}:${ss}`;
}
