// The model's description (GET /v1/model) and the rig geometry the page measures and draws with.
//
// The bundle's geometry table gives, per landmark, a neutral position and one delta per blendshape:
// pose = neutral + Σ_j w_j · deltas[j] (cm). Controls are mean distances between landmark pairs,
// exactly as models/BUNDLE.md defines them, so the page can turn streamed weights into curves.

import { apiFetch } from './api.js';

/** Regions in display order, with the labels the page shows. */
export const REGIONS = [
  { id: 'lower_face', label: 'Lower face' },
  { id: 'upper_face', label: 'Upper face' },
  { id: 'eyelids', label: 'Eyelids' },
];

// Used only when /v1/model does not list pairs (the twelve controls of arkit.CONTROLS).
const DEFAULT_PAIRS = {
  lips_inner_vertical: [[62, 66]], lips_inner_horizontal: [[60, 64]],
  lip_corner_left: [[51, 54]], lip_corner_right: [[51, 48]],
  upper_lip_protrusion: [[27, 51]], lower_lip_protrusion: [[8, 57]],
  eyelid_left: [[43, 47], [44, 46]], eyelid_right: [[38, 40], [37, 41]],
  brow_inner_left: [[22, 42]], brow_outer_left: [[24, 45]],
  brow_inner_right: [[21, 39]], brow_outer_right: [[19, 36]],
};

const camel = (n) => n[0].toLowerCase() + n.slice(1);

/** Landmark geometry of the reference rig. */
export class Geometry {
  constructor(table) {
    this.channels = table.channels;
    const J = this.channels.length;
    this.ids = table.landmarks.map((l) => l.landmark);
    this.row = new Map(this.ids.map((id, r) => [id, r]));
    this.neutral = new Float64Array(this.ids.length * 3);
    this.deltas = new Float64Array(this.ids.length * J * 3); // (L, J, 3)
    table.landmarks.forEach((l, r) => {
      this.neutral.set(l.neutral, r * 3);
      l.deltas.forEach((d, j) => this.deltas.set(d, (r * J + j) * 3));
    });
  }

  /** For an animation's column names: geometry channel j → column index (−1 when absent). */
  bind(names) {
    const col = new Map(names.map((n, i) => [camel(n), i]));
    return Int32Array.from(this.channels, (c) => col.get(c) ?? -1);
  }

  /** Landmark positions (L × 3, cm) for one frame: `frames` row-major with C columns. */
  points(frames, C, t, binding, out = new Float64Array(this.ids.length * 3)) {
    const J = this.channels.length;
    out.set(this.neutral);
    for (let j = 0; j < J; j++) {
      const c = binding[j];
      if (c < 0) continue;
      const w = frames[t * C + c];
      if (w === 0) continue;
      for (let r = 0; r < this.ids.length; r++) {
        const d = (r * J + j) * 3;
        out[r * 3] += w * this.deltas[d];
        out[r * 3 + 1] += w * this.deltas[d + 1];
        out[r * 3 + 2] += w * this.deltas[d + 2];
      }
    }
    return out;
  }

  /** Distance between two landmarks in a points buffer (NaN when one is not in the table). */
  dist(p, a, b) {
    const ra = this.row.get(a), rb = this.row.get(b);
    if (ra === undefined || rb === undefined) return NaN;
    const dx = p[ra * 3] - p[rb * 3], dy = p[ra * 3 + 1] - p[rb * 3 + 1], dz = p[ra * 3 + 2] - p[rb * 3 + 2];
    return Math.sqrt(dx * dx + dy * dy + dz * dz);
  }
}

/** What the page knows of the model: controls, regions, thresholds, geometry. */
export class Model {
  constructor(info) {
    this.info = info;
    this.fps = info.fps ?? 30;
    this.receptiveField = info.receptive_field ?? 46;
    this.paddingMultiple = info.padding_multiple ?? 8;
    const list = info.controls ?? [];
    this.controls = list.map((c) => ({
      id: c.id,
      unit: c.unit ?? 'cm',
      region: c.region ?? regionOf(c.id),
      neutral: c.neutral ?? null,
      range: c.typical_range ?? c.range ?? null,
      description: c.description ?? '',
      pairs: c.pairs ?? DEFAULT_PAIRS[c.id] ?? [],
    }));
    this.closure = {
      mouth_threshold_cm: 0.15, eyelid_threshold_cm: 0.15, mouth_closed_cm: 0.05, eyelid_closed_cm: 0.03,
      ...(info.closure ?? {}),
    };
    this.blinkFrames = info.blink?.duration_frames ?? 7;
    this.geometry = info.geometry?.landmarks ? new Geometry(info.geometry) : null;
  }

  index(id) {
    return this.controls.findIndex((c) => c.id === id);
  }

  /**
   * The controls an animation with channels `names` cannot be edited on: id → the region they
   * drive, of whose outputs (GET /v1/model's `regions`) it carries none. The service refuses an
   * edit of one (`the animation has none of the … channels`), as Engine::unwritten_regions: names
   * match case-insensitively, and a control two regions read is written when either of them is.
   */
  unwritten(names) {
    const have = new Set(names.map((n) => n.trim().toLowerCase()));
    const written = new Set(), region = new Map();
    for (const r of this.info.regions ?? []) {
      const carried = (r.outputs ?? []).some((o) => have.has(o.toLowerCase()));
      for (const id of r.inputs ?? []) {
        if (this.index(id) < 0) continue;
        if (carried) written.add(id);
        if (!region.has(id)) region.set(id, r.name);
      }
    }
    return new Map([...region].filter(([id]) => !written.has(id)));
  }

  /** Receptive field in an animation's own frames (what an edit can reach on either side). */
  reach(fps) {
    return Math.ceil(((this.receptiveField + this.paddingMultiple) * fps) / this.fps);
  }

  /** Control values for one frame, from a points buffer. */
  controlsAt(p, out = new Float64Array(this.controls.length)) {
    this.controls.forEach((c, k) => {
      let s = 0;
      for (const [a, b] of c.pairs) s += this.geometry.dist(p, a, b);
      out[k] = s / c.pairs.length;
    });
    return out;
  }
}

function regionOf(id) {
  if (id.startsWith('eyelid')) return 'eyelids';
  if (id.startsWith('brow')) return 'upper_face';
  return 'lower_face';
}

/** Fetches GET /v1/model (with the API key, if any) and builds the Model. */
export async function loadModel(base = '') {
  const res = await apiFetch(`${base}/v1/model`);
  if (!res.ok) throw new Error(`GET /v1/model answered ${res.status}`);
  return new Model(await res.json());
}
