// The face preview: a 2D drawing of the reference rig's landmarks for one frame of weights.
//
// Positions come from the bundle's geometry table (neutral + Σ w_j · deltas_j, cm), seen from the
// front (x to the face's own left = the viewer's right, y up). The table holds the landmarks the
// controls measure (lip centres and corners, both eyes, brow points, chin, nose bridge); features whose
// 68-point landmarks are not all in the table are completed from the ones that are: the jaw line
// is anchored at the eye corners and follows the chin, the brows are extended outwards.

// The other version's dashed outline: a dark cyan, far in hue from the skin and the lips and light
// enough to show over the mouth's dark inside (a near-black one vanished there).
const GHOST = '#1098ad';

const FEATURES = {
  jaw: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16],
  browR: [17, 18, 19, 20, 21],
  browL: [22, 23, 24, 25, 26],
  eyeR: [36, 37, 38, 39, 40, 41],
  eyeL: [42, 43, 44, 45, 46, 47],
};

export class FacePreview {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext('2d');
    this.geom = null;
    new ResizeObserver(() => this.resize()).observe(canvas);
  }

  setGeometry(geometry) {
    this.geom = geometry;
    this.pts = new Float64Array(geometry ? geometry.ids.length * 3 : 0);
    this.neutral = geometry ? this.collect(geometry.neutral) : null;
    this.resize();
  }

  resize() {
    const dpr = window.devicePixelRatio || 1;
    const w = this.canvas.clientWidth || 300, h = this.canvas.clientHeight || 300;
    this.canvas.width = Math.round(w * dpr);
    this.canvas.height = Math.round(h * dpr);
    this.ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    this.w = w;
    this.h = h;
    if (this.last) this.draw(...this.last);
  }

  /** Landmark id → [x, y] from a points buffer. */
  collect(p) {
    const m = new Map();
    this.geom.ids.forEach((id, r) => m.set(id, [p[r * 3], p[r * 3 + 1]]));
    return m;
  }

  /** Draws frame t of `frames` (T × C, `binding` from Geometry.bind). `label` is written in a corner. */
  draw(frames, C, t, binding, label = '', ghost = null) {
    this.last = [frames, C, t, binding, label, ghost];
    const { ctx, w, h } = this;
    ctx.clearRect(0, 0, w, h);
    if (!this.geom) {
      ctx.fillStyle = '#868e96';
      ctx.font = '13px system-ui, sans-serif';
      ctx.fillText('No rig geometry from the service:', 12, 24);
      ctx.fillText('the face preview is unavailable.', 12, 42);
      return;
    }
    this.geom.points(frames, C, t, binding, this.pts);
    const P = this.collect(this.pts);
    const N = this.neutral;
    const contour = this.contour(P, N);
    // Fit the neutral face (with its synthesised contour) into the canvas.
    if (!this.fit) {
      const [r0, l0] = this.contour(N, N);
      const all = [...N.values(), ...r0, ...l0];
      if (r0.length) {
        // The forehead arc above the temples (see the head path below).
        const half = (l0[0][0] - r0[0][0]) / 2;
        all.push([(l0[0][0] + r0[0][0]) / 2, r0[0][1] + half * 1.05]);
      }
      const xs = all.map((p) => p[0]), ys = all.map((p) => p[1]);
      const cx = (Math.min(...xs) + Math.max(...xs)) / 2, cy = (Math.min(...ys) + Math.max(...ys)) / 2;
      const span = Math.max(Math.max(...xs) - Math.min(...xs), (Math.max(...ys) - Math.min(...ys)) * 1.0);
      this.fit = { cx, cy, span };
    }
    const s = (Math.min(w, h) * 0.9) / this.fit.span;
    const X = (p) => w / 2 + (p[0] - this.fit.cx) * s;
    const Y = (p) => h / 2 + 6 - (p[1] - this.fit.cy) * s;
    const at = (id) => P.get(id);
    const v = (p) => [X(p), Y(p)];

    // Head: the synthesised contour plus a forehead arc.
    const [sideR, sideL] = contour;
    ctx.fillStyle = '#f1d3bd';
    ctx.strokeStyle = '#8d6e63';
    ctx.lineWidth = 2;
    ctx.beginPath();
    smoothPath(ctx, [...sideR.map(v), ...sideL.slice().reverse().map(v)], false);
    const topL = v(sideL[0]), topR = v(sideR[0]);
    const rx = (topL[0] - topR[0]) / 2;
    ctx.ellipse((topL[0] + topR[0]) / 2, topR[1], rx, rx * 1.05, 0, 0, Math.PI, true);
    ctx.closePath();
    ctx.fill();
    ctx.stroke();

    // Brows.
    ctx.strokeStyle = '#5d4037';
    ctx.lineWidth = 4;
    ctx.lineCap = 'round';
    for (const ids of [FEATURES.browR, FEATURES.browL]) {
      const pts = this.brow(P, ids);
      if (pts.length < 2) continue;
      ctx.beginPath();
      smoothPath(ctx, pts.map(v), false);
      ctx.stroke();
    }
    // Eyes: white, iris clipped by the lids, lid outline.
    for (const ids of [FEATURES.eyeR, FEATURES.eyeL]) {
      const pts = ids.map(at).filter(Boolean);
      if (pts.length < 4) continue;
      ctx.save();
      ctx.beginPath();
      smoothPath(ctx, pts.map(v), true);
      ctx.fillStyle = '#ffffff';
      ctx.fill();
      ctx.clip();
      const cx = pts.reduce((a, p) => a + X(p), 0) / pts.length;
      const cy = pts.reduce((a, p) => a + Y(p), 0) / pts.length;
      const width = Math.abs(X(pts[0]) - X(pts[3]));
      ctx.fillStyle = '#4e6e81';
      ctx.beginPath();
      ctx.arc(cx, cy, width * 0.24, 0, 2 * Math.PI);
      ctx.fill();
      ctx.fillStyle = '#1b1b1b';
      ctx.beginPath();
      ctx.arc(cx, cy, width * 0.1, 0, 2 * Math.PI);
      ctx.fill();
      ctx.restore();
      ctx.strokeStyle = '#5d4037';
      ctx.lineWidth = 1.6;
      ctx.beginPath();
      smoothPath(ctx, pts.map(v), true);
      ctx.stroke();
    }
    // Nose: from the top of the bridge towards the upper lip.
    const bridge = at(27), upper = at(51);
    if (bridge && upper) {
      const tip = [bridge[0], bridge[1] + (upper[1] - bridge[1]) * 0.72];
      const half = Math.abs((at(54)?.[0] ?? bridge[0] + 2.5) - (at(48)?.[0] ?? bridge[0] - 2.5)) * 0.2;
      ctx.strokeStyle = '#a1887f';
      ctx.lineWidth = 1.6;
      ctx.beginPath();
      ctx.moveTo(...v(bridge));
      ctx.lineTo(...v([tip[0] + half * 0.15, tip[1] + 0.2]));
      ctx.moveTo(...v([tip[0] - half, tip[1] + 0.15]));
      ctx.quadraticCurveTo(...v([tip[0], tip[1] - 0.6]), ...v([tip[0] + half, tip[1] + 0.15]));
      ctx.stroke();
    }
    this.mouth(ctx, P, v);
    if (ghost) this.ghost(ctx, ghost, C, t, binding, v);

    ctx.fillStyle = '#495057';
    ctx.font = '600 13px system-ui, sans-serif';
    ctx.fillText(label, 10, 20);
  }

  /** Outlines of the lips, lids and brows of another animation (the original), dashed, on top. */
  ghost(ctx, frames, C, t, binding, v) {
    const pts = this.geom.points(frames, C, t, binding, new Float64Array(this.pts.length));
    const G = this.collect(pts);
    ctx.save();
    ctx.strokeStyle = GHOST;
    ctx.lineWidth = 1.5;
    ctx.setLineDash([4, 3]);
    for (const ids of [FEATURES.eyeR, FEATURES.eyeL]) {
      const p = ids.map((id) => G.get(id)).filter(Boolean);
      if (p.length < 4) continue;
      ctx.beginPath();
      smoothPath(ctx, p.map(v), true);
      ctx.stroke();
    }
    for (const ids of [FEATURES.browR, FEATURES.browL]) {
      const p = this.brow(G, ids);
      if (p.length < 2) continue;
      ctx.beginPath();
      smoothPath(ctx, p.map(v), false);
      ctx.stroke();
    }
    for (const ring of [[48, 51, 54, 57], [60, 62, 64, 66]]) {
      const q = ring.map((id) => G.get(id));
      if (q.some((p) => !p)) continue;
      const c = (a, m, b) => [2 * m[0] - (a[0] + b[0]) / 2, 2 * m[1] - (a[1] + b[1]) / 2];
      ctx.beginPath();
      ctx.moveTo(...v(q[0]));
      ctx.quadraticCurveTo(...v(c(q[0], q[1], q[2])), ...v(q[2]));
      ctx.quadraticCurveTo(...v(c(q[2], q[3], q[0])), ...v(q[0]));
      ctx.stroke();
    }
    ctx.restore();
  }

  /** Lips: upper and lower arcs through the centres, sharp at the corners; the gap filled dark. */
  mouth(ctx, P, v) {
    const outer = [48, 51, 54, 57].map((id) => P.get(id));
    const inner = [60, 62, 64, 66].map((id) => P.get(id));
    if (outer.some((p) => !p)) return;
    const arcs = (q) => {
      // Quadratic arcs corner → centre → corner; control point so the arc passes through the centre.
      const c = (a, m, b) => [2 * m[0] - (a[0] + b[0]) / 2, 2 * m[1] - (a[1] + b[1]) / 2];
      return [[q[0], c(q[0], q[1], q[2]), q[2]], [q[2], c(q[2], q[3], q[0]), q[0]]];
    };
    const path = ([a, cp, b], move) => {
      if (move) ctx.moveTo(...v(a));
      ctx.quadraticCurveTo(...v(cp), ...v(b));
    };
    const [ou, ol] = arcs(outer);
    ctx.fillStyle = '#c2185b';
    ctx.beginPath();
    path(ou, true);
    path(ol, false);
    ctx.closePath();
    ctx.fill();
    if (inner.every(Boolean)) {
      const [iu, il] = arcs(inner);
      ctx.fillStyle = '#3b0d16';
      ctx.beginPath();
      path(iu, true);
      path(il, false);
      ctx.closePath();
      ctx.fill();
      ctx.strokeStyle = '#7b1030';
      ctx.lineWidth = 1.2;
      ctx.stroke();
    }
    ctx.strokeStyle = '#880e4f';
    ctx.lineWidth = 1.4;
    ctx.beginPath();
    path(ou, true);
    path(ol, false);
    ctx.stroke();
  }

  /** A brow's points, outer to inner, extended outwards when the table has fewer than three. */
  brow(P, ids) {
    const pts = ids.map((id) => P.get(id)).filter(Boolean);
    if (pts.length >= 3 || pts.length === 0) return pts;
    if (pts.length === 1) return pts;
    // ids run outer → inner on the right brow (17..21) and inner → outer on the left (22..26).
    const [a, b] = ids[0] === 17 ? pts : [pts[1], pts[0]]; // a = outer, b = inner
    const d = [a[0] - b[0], a[1] - b[1]];
    const outer = [a[0] + d[0] * 0.7, a[1] + d[1] * 0.7 - Math.abs(d[0]) * 0.25];
    const inner = [b[0] - d[0] * 0.15, b[1] - d[1] * 0.15 - Math.abs(d[0]) * 0.05];
    return [outer, a, b, inner];
  }

  /**
   * Two sides of the face contour (temple → jaw angle → chin), each a list of [x, y]. Uses the
   * table's jaw landmarks when all 17 are there; otherwise anchors at the eye corners, with the
   * lower points following the chin landmark (8) by how far down they are.
   */
  contour(P, N) {
    const jaw = FEATURES.jaw.map((id) => P.get(id));
    if (jaw.every(Boolean)) return [jaw.slice(0, 9), jaw.slice(8).reverse()];
    const chin = P.get(8), chin0 = N.get(8);
    const eR = N.get(36), eL = N.get(45);
    if (!chin || !eR || !eL) return [[], []];
    const d = [chin[0] - chin0[0], chin[1] - chin0[1]];
    const half = (eL[0] - eR[0]) / 2 + 1.7;
    const cx = (eL[0] + eR[0]) / 2, top = (eL[1] + eR[1]) / 2 + 0.4;
    const H = top - chin0[1];
    // Neutral side profile as fractions (x of half width, y of height from the temple), and how much
    // of the chin's motion each point follows.
    const prof = [[1, 0, 0], [1.0, 0.28, 0.05], [0.95, 0.5, 0.2], [0.84, 0.7, 0.5], [0.62, 0.88, 0.8], [0.3, 0.98, 0.95]];
    const side = (sgn) => [
      ...prof.map(([fx, fy, follow]) => [cx + sgn * fx * half + d[0] * follow, top - fy * H + d[1] * follow]),
      [chin[0], chin[1] - 0.1],
    ];
    return [side(-1), side(1)];
  }
}

/** Catmull-Rom spline through points as Bézier segments (closed or open). */
function smoothPath(ctx, pts, closed) {
  const n = pts.length;
  if (n < 2) return;
  const get = (i) => (closed ? pts[(i + n) % n] : pts[Math.max(0, Math.min(n - 1, i))]);
  ctx.moveTo(...pts[0]);
  const segs = closed ? n : n - 1;
  for (let i = 0; i < segs; i++) {
    const p0 = get(i - 1), p1 = get(i), p2 = get(i + 1), p3 = get(i + 2);
    ctx.bezierCurveTo(
      p1[0] + (p2[0] - p0[0]) / 6, p1[1] + (p2[1] - p0[1]) / 6,
      p2[0] - (p3[0] - p1[0]) / 6, p2[1] - (p3[1] - p1[1]) / 6,
      p2[0], p2[1],
    );
  }
  if (closed) ctx.closePath();
}
