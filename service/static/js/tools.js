// Edit tools on the document's target curves: the soft brush, range operations and presets.
//
// Every tool computes new absolute values for a stretch of one or more controls and writes them with
// `doc.write` (which skips locked frames); the page sends them as `set` ops with per-frame values.
// Range operations follow the service's semantics (service/src/pipeline/edit.rs): set / offset /
// scale (of the excursion from the control's neutral value) / smooth (box filter of `radius` frames
// each side), with a smoothstep ease-in/out over `ramp` frames outside the range.
// Widths are times on the take's clock, given in frames at its rate (width / fps seconds): on a take
// with tracking gaps (timecodes that jump) a brush or a ramp never reaches across a gap longer than
// it, and on a take without gaps they are the frame counts they always were.
// The presets are expanded here on the same controls and targets as the service's presets (the
// closure targets come from the bundle through GET /v1/model when it lists them).

import { frameCount, framesWithin, periodsBetween } from './anim.js';

const ease = (x) => (x <= 0 ? 0 : x >= 1 ? 1 : x * x * (3 - 2 * x));

/** Raised-cosine falloff of the brush: 1 at the centre, 0 at ±1. */
export const falloff = (x) => (Math.abs(x) >= 1 ? 0 : 0.5 * (1 + Math.cos(Math.PI * x)));

/** A click-and-drag on control k at frame f0: the curve follows the pointer with a soft falloff. */
export class Brush {
  constructor(doc, k, f0, v0, width) {
    this.doc = doc;
    this.k = k;
    this.f0 = f0;
    this.v0 = v0;
    this.w = Math.max(1, Math.round(width)); // frame periods: the falloff reaches w / fps seconds each side
    this.start = f0 - framesWithin(doc.anim, f0, this.w, -1);
    this.end = f0 + framesWithin(doc.anim, f0, this.w, 1) + 1;
    this.before = doc.snapshot(k, this.start, this.end);
  }

  /** Moves the grabbed point to value v (in the control's unit). */
  move(v) {
    const dv = v - this.v0;
    const out = new Float32Array(this.before.length);
    for (let i = 0; i < out.length; i++) {
      const t = this.start + i;
      out[i] = Math.max(0, this.before[i] + dv * falloff(periodsBetween(this.doc.anim, this.f0, t) / this.w));
    }
    this.doc.write(this.k, this.start, out);
  }

  /** Ends the stroke: one undo entry. */
  finish() {
    return this.doc.commit([{ k: this.k, start: this.start, before: this.before }], 'brush');
  }
}

/**
 * Applies `fn(old, t)` to control k on [start, end) with a ramp of `ramp` frame periods each side
 * that blends from the old curve to the new one. Returns the change record for `commit`.
 */
export function applyRange(doc, k, start, end, ramp, fn) {
  const rampIn = rampFrames(doc.anim, start, ramp, -1), rampOut = rampFrames(doc.anim, end - 1, ramp, 1);
  const a = Math.max(0, start - rampIn), b = Math.min(doc.T, end + rampOut);
  const before = doc.snapshot(k, a, b);
  const out = new Float32Array(b - a);
  for (let t = a; t < b; t++) {
    const old = before[t - a];
    let w = 1;
    if (t < start) w = ease((t - (start - rampIn) + 1) / (rampIn + 1));
    else if (t >= end) w = ease((end + rampOut - t) / (rampOut + 1));
    // Distances stay non-negative: the target is clamped (not the eased value, so a ramp towards
    // a target below 0 still eases over all its frames), and written as it is inside the range.
    const edited = Math.max(0, fn(old, Math.min(Math.max(t, start), end - 1), t));
    out[t - a] = w === 1 ? edited : Math.max(0, old + w * (edited - old));
  }
  doc.write(k, a, out);
  return { k, start: a, before };
}

/**
 * The ramp beyond `edge` on side `dir` (−1 before, +1 after), in frames: the service's ease ramps
 * count frames, so the time `ramp / fps` is converted once per side, at its edge, to the frames that
 * lie within it on the take's clock. A gap there shortens that side's ramp (to nothing when the
 * gap comes first), and the service's smoothstep then eases over the frames left: the edit never
 * reaches across the gap, and the other side keeps its whole ramp. The take's own end cuts a ramp
 * without shortening it, as the service does.
 */
function rampFrames(anim, edge, ramp, dir) {
  ramp = Math.max(0, ramp); // a negative ease would start the edit inside the range
  const n = framesWithin(anim, edge, ramp, dir);
  const next = edge + dir * (n + 1);
  return next < 0 || next >= frameCount(anim) ? ramp : n;
}

/** Moving average of radius r (frames each side), reading the curve outside the range as context. */
export function smoothFn(doc, k, r) {
  const { T, K } = doc;
  const src = doc.target;
  // Prefix sums over the whole curve keep it O(T) whatever the radius.
  const pre = new Float64Array(T + 1);
  for (let t = 0; t < T; t++) pre[t + 1] = pre[t] + src[t * K + k];
  return (_old, _tc, t) => {
    const lo = Math.max(0, t - r), hi = Math.min(T, t + r + 1);
    return (pre[hi] - pre[lo]) / (hi - lo);
  };
}

/** The range operations of the tool panel. */
export function rangeOp(doc, k, sel, op, param, ramp) {
  const { start, end } = sel;
  switch (op) {
    case 'set':
      return applyRange(doc, k, start, end, ramp, () => param);
    case 'offset':
      return applyRange(doc, k, start, end, ramp, (v) => Math.max(0, v + param));
    case 'scale': {
      // Like the service: scales the excursion from the control's neutral value.
      const n = doc.control(k).neutral ?? 0;
      return applyRange(doc, k, start, end, ramp, (v) => n + param * (v - n));
    }
    case 'smooth':
      return applyRange(doc, k, start, end, ramp, smoothFn(doc, k, Math.max(1, Math.round(param))));
    default:
      throw new Error(`unknown operation ${op}`);
  }
}

/** The controls each preset edits (as the service's presets). */
export const PRESET_CONTROLS = {
  close_mouth: ['lips_inner_vertical'],
  open_mouth: ['lips_inner_vertical'],
  smile: ['lip_corner_left', 'lip_corner_right'],
  raise_brows: ['brow_inner_left', 'brow_outer_left', 'brow_inner_right', 'brow_outer_right'],
  insert_blink: ['eyelid_left', 'eyelid_right'],
};

/** A blink profile on [0, 1]: closes fast, holds, opens slower (like the demo takes' blinks). */
const blinkShape = (x) => (x <= 0 || x >= 1 ? 0 : x < 0.3 ? ease(x / 0.3) : x < 0.45 ? 1 : 1 - ease((x - 0.45) / 0.55));

/**
 * Expands a preset on the selection into change records. `p` carries the preset's parameter
 * (`value` for open mouth, `amount` for smile / raise brows) and the ramp.
 */
export function preset(doc, name, sel, p) {
  const m = doc.model;
  const ks = (ids) => ids.map((id) => doc.ids.indexOf(id)).filter((k) => k >= 0);
  const ramp = p.ramp;
  const { start, end } = sel;
  switch (name) {
    case 'close_mouth':
      // At most the target, as the service's preset: a mouth already closer stays as it is.
      return ks(PRESET_CONTROLS.close_mouth).map((k) => applyRange(doc, k, start, end, ramp, (v) => Math.min(v, m.closure.mouth_closed_cm)));
    case 'open_mouth':
      return ks(PRESET_CONTROLS.open_mouth).map((k) => applyRange(doc, k, start, end, ramp, () => p.value));
    case 'smile':
      return ks(PRESET_CONTROLS.smile).map((k) => applyRange(doc, k, start, end, ramp, (v) => v + p.amount));
    case 'raise_brows':
      return ks(PRESET_CONTROLS.raise_brows)
        .map((k) => applyRange(doc, k, start, end, ramp, (v) => v + p.amount));
    case 'insert_blink': {
      // The bundle's blink length (at the model rate) in the take's frames, apex at the middle.
      const len = Math.max(3, Math.round((m.blinkFrames * doc.anim.fps) / m.fps));
      const mid = (start + end) / 2;
      const a = Math.max(0, Math.floor(mid - len / 2)), b = Math.min(doc.T, a + len);
      const closed = m.closure.eyelid_closed_cm;
      return ks(PRESET_CONTROLS.insert_blink).map((k) =>
        applyRange(doc, k, a, b, 0, (v, _tc, t) => v + blinkShape((t - a + 0.5) / (b - a)) * (Math.min(closed, v) - v)));
    }
    default:
      throw new Error(`unknown preset ${name}`);
  }
}
