// The 3-D face preview: the reference rig's full mesh in WebGL, posed by one frame of weights.
//
// pose = neutral + Σ_s w_s · delta_s (sparse deltas of rig.js), blended on the CPU — a few
// tens of thousands of multiply-adds — and only when the frame's weights change (a new frame,
// streamed edits at that frame, the A/B switch); otherwise a draw call reuses the buffers. Simple
// two-light Lambert shading with a little specular; the inside of the mesh (seen through the
// mouth) is shaded dark. The mesh is a mask with holes at the eyes and the mouth: behind each hole
// sits a flat backdrop following it (eyeball with iris, or a dark mouth cavity). The camera frames
// the neutral face's bounds, slightly from the side and above. The optional ghost draws the other
// version's open edges (lid, lip and face outlines).

const VERT = `
attribute vec3 aPos;
attribute vec3 aNormal;
uniform mat4 uView;
uniform mat4 uProj;
varying vec3 vNormal;
varying vec3 vPos;
varying vec3 vRaw;
void main() {
  vRaw = aNormal;
  vec4 p = uView * vec4(aPos, 1.0);
  vPos = p.xyz;
  vNormal = (uView * vec4(aNormal, 0.0)).xyz;
  gl_Position = uProj * p;
}`;

const FRAG = `
precision mediump float;
varying vec3 vNormal;
varying vec3 vPos;
varying vec3 vRaw;
uniform vec4 uColor;
uniform float uLit;
uniform float uBackdrop;
uniform float uIris;
uniform vec2 uCentre;
uniform vec2 uHalf;
void main() {
  if (uBackdrop > 0.5) {
    // aNormal carries the quad's own coordinates (-1..1): an ellipse, with an iris on eyes.
    vec2 uv = vRaw.xy;
    if (dot(uv, uv) > 1.0) discard;
    float r = length((uv - uCentre) * uHalf);
    vec4 c = uColor;
    if (uIris > 0.5 && r < 0.0058) c = vec4(0.30, 0.40, 0.47, 1.0);
    if (uIris > 0.5 && r < 0.0026) c = vec4(0.05, 0.05, 0.06, 1.0);
    gl_FragColor = c;
    return;
  }
  if (uLit < 0.5) { gl_FragColor = uColor; return; }
  vec3 n = normalize(vNormal);
  if (!gl_FrontFacing) n = -n;
  vec3 key = normalize(vec3(-0.45, 0.55, 0.7));
  vec3 fill = normalize(vec3(0.7, -0.1, 0.6));
  float diffuse = 0.72 * max(dot(n, key), 0.0) + 0.28 * max(dot(n, fill), 0.0) + 0.2;
  vec3 h = normalize(key + normalize(-vPos));
  float spec = 0.15 * pow(max(dot(n, h), 0.0), 28.0);
  vec3 c = uColor.rgb * diffuse + vec3(spec);
  if (!gl_FrontFacing) c = uColor.rgb * 0.18 * vec3(1.0, 0.55, 0.55);
  gl_FragColor = vec4(c, 1.0);
}`;

const SKIN = [0.93, 0.76, 0.65, 1];
// The other version's outline: a cyan that stands out on the skin and on the mouth cavity alike.
const GHOST = [0.06, 0.6, 0.68, 1];
const BACKGROUND = [0.988, 0.988, 0.992, 1];
const SCLERA = [0.93, 0.91, 0.88, 1];
const CAVITY = [0.23, 0.08, 0.09, 1];
// Iris travel (m) at full eyeLook weight: about 30 degrees of rotation of a 12 mm eyeball.
const GAZE_X = 0.006;
const GAZE_Y = 0.0045;

export class MeshPreview {
  /** `ok` is false when the browser has no WebGL (the caller keeps the 2-D preview). */
  constructor(canvas) {
    this.canvas = canvas;
    const opts = { antialias: true, alpha: false, preserveDrawingBuffer: false };
    this.gl = canvas.getContext('webgl2', opts) ?? canvas.getContext('webgl', opts);
    try {
      this.ok = !!this.gl && this.init();
    } catch (e) {
      console.warn('facedit: WebGL shaders failed:', e.message);
      this.ok = false;
    }
    this.stats = { blends: 0, draws: 0 };
    this.lost = false;
    canvas.addEventListener('webglcontextlost', (e) => {
      e.preventDefault();
      this.lost = true;
      this.onLost?.();
    });
    new ResizeObserver(() => this.redraw()).observe(canvas);
  }

  /** Renderer name, for the tests and the tooltip. */
  renderer() {
    const gl = this.gl;
    const ext = gl.getExtension('WEBGL_debug_renderer_info');
    return String(gl.getParameter(ext ? ext.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
  }

  init() {
    const gl = this.gl;
    const shader = (type, src) => {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      return s;
    };
    const prog = gl.createProgram();
    gl.attachShader(prog, shader(gl.VERTEX_SHADER, VERT));
    gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, FRAG));
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
    this.prog = prog;
    this.loc = Object.fromEntries(['aPos', 'aNormal'].map((n) => [n, gl.getAttribLocation(prog, n)]));
    for (const n of ['uView', 'uProj', 'uColor', 'uLit', 'uBackdrop', 'uIris', 'uCentre', 'uHalf']) this.loc[n] = gl.getUniformLocation(prog, n);
    return true;
  }

  /** Installs a rig from rig.js (`{info, V, F, neutral, triangles, shapes}`). */
  setRig(rig) {
    const gl = this.gl;
    this.rig = rig;
    this.pos = new Float32Array(rig.neutral);
    this.normals = new Float32Array(rig.neutral.length);
    this.ghostPos = new Float32Array(rig.neutral.length);
    this.weights = new Float32Array(rig.shapes.length).fill(NaN);
    this.shapeIndex = new Map(rig.shapes.map((shape, i) => [shape.name, i]));
    this.ghostWeights = new Float32Array(rig.shapes.length).fill(NaN);
    const wide = rig.V > 65535;
    if (wide && !(gl instanceof WebGL2RenderingContext) && !gl.getExtension('OES_element_index_uint')) throw new Error('the rig has too many vertices for this WebGL');
    this.indexType = wide ? gl.UNSIGNED_INT : gl.UNSIGNED_SHORT;
    const Index = wide ? Uint32Array : Uint16Array;
    this.frontCW = windingIsClockwise(rig);
    this.edges = openEdges(rig.triangles);
    this.holes = holes(this.edges, rig.neutral);
    this.backdrop = new Float32Array(this.holes.length * 18); // two triangles per hole
    this.backdropUV = new Float32Array(this.holes.length * 18);
    this.buf = {
      pos: gl.createBuffer(), normal: gl.createBuffer(), ghost: gl.createBuffer(),
      backdrop: gl.createBuffer(), backdropUV: gl.createBuffer(),
      tris: upload(gl, gl.ELEMENT_ARRAY_BUFFER, Index.from(rig.triangles)),
      edges: upload(gl, gl.ELEMENT_ARRAY_BUFFER, Index.from(this.edges)),
    };
    for (const b of [this.buf.pos, this.buf.normal, this.buf.ghost]) {
      gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, this.pos.byteLength, gl.DYNAMIC_DRAW);
    }
    this.camera = frame(rig.info.bounds_min, rig.info.bounds_max);
    this.bindings = new WeakMap();
  }

  /** Shape s → column of `names` (−1 when the animation has no such channel), cached per names. */
  bind(names) {
    let b = this.bindings.get(names);
    if (!b) {
      const col = new Map(names.map((n, i) => [n.toLowerCase(), i]));
      b = Int32Array.from(this.rig.shapes, (s) => col.get(s.name.toLowerCase()) ?? -1);
      this.bindings.set(names, b);
    }
    return b;
  }

  /** Draws frame t of `frames` (T × C, columns `names`); `ghost` the other version's frames. */
  draw(frames, C, t, names, ghost = null) {
    if (!this.rig || this.lost) return;
    const binding = this.bind(names);
    let changed = this.showGhost !== !!ghost;
    if (this.pick(frames, C, t, binding, this.weights)) {
      this.blend(this.weights, this.pos);
      this.computeNormals();
      this.stats.blends++;
      this.uploadPose();
      changed = true;
    }
    this.showGhost = !!ghost;
    if (ghost && this.pick(ghost, C, t, binding, this.ghostWeights)) {
      this.blend(this.ghostWeights, this.ghostPos);
      const gl = this.gl;
      gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.ghost);
      gl.bufferSubData(gl.ARRAY_BUFFER, 0, this.ghostPos);
      changed = true;
    }
    // The canvas keeps showing the last image: nothing to do when nothing changed.
    if (changed) this.render();
  }

  /** The neutral face (no animation open yet). */
  drawNeutral() {
    if (!this.rig) return;
    const J = this.rig.shapes.length;
    this.draw(new Float32Array(J), J, 0, this.rig.shapes.map((s) => s.name));
  }

  /** Copies frame t's weights into `out`; true when they differ from what `out` held. */
  pick(frames, C, t, binding, out) {
    let changed = false;
    for (let s = 0; s < binding.length; s++) {
      const w = binding[s] < 0 ? 0 : frames[t * C + binding[s]];
      if (!(w === out[s])) {
        out[s] = w;
        changed = true;
      }
    }
    return changed;
  }

  /** out = neutral + Σ w_s · delta_s. */
  blend(w, out) {
    out.set(this.rig.neutral);
    this.rig.shapes.forEach(({ indices, deltas }, s) => {
      const ws = w[s];
      if (!ws) return;
      for (let i = 0; i < indices.length; i++) {
        const v = indices[i] * 3, d = i * 3;
        out[v] += ws * deltas[d];
        out[v + 1] += ws * deltas[d + 1];
        out[v + 2] += ws * deltas[d + 2];
      }
    });
  }

  /** Area-weighted vertex normals of the current pose. */
  computeNormals() {
    const { pos: p, normals: n } = this;
    const tri = this.rig.triangles;
    n.fill(0);
    for (let f = 0; f < tri.length; f += 3) {
      const a = tri[f] * 3, b = tri[f + 1] * 3, c = tri[f + 2] * 3;
      const ux = p[b] - p[a], uy = p[b + 1] - p[a + 1], uz = p[b + 2] - p[a + 2];
      const vx = p[c] - p[a], vy = p[c + 1] - p[a + 1], vz = p[c + 2] - p[a + 2];
      const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
      for (const i of [a, b, c]) {
        n[i] += nx;
        n[i + 1] += ny;
        n[i + 2] += nz;
      }
    }
    if (this.frontCW) for (let i = 0; i < n.length; i++) n[i] = -n[i];
  }

  /**
   * An ellipse behind each hole, covering its current outline with a margin, a little behind its
   * deepest point (deeper for the mouth, a cavity); the iris sits at the neutral centre moved by
   * the frame's gaze (eyeLook* weights).
   */
  placeBackdrops() {
    const p = this.pos;
    this.holes.forEach((hole, h) => {
      let [x0, x1, y0, y1, z0] = [Infinity, -Infinity, Infinity, -Infinity, Infinity];
      for (const v of hole.loop) {
        x0 = Math.min(x0, p[v * 3]); x1 = Math.max(x1, p[v * 3]);
        y0 = Math.min(y0, p[v * 3 + 1]); y1 = Math.max(y1, p[v * 3 + 1]);
        z0 = Math.min(z0, p[v * 3 + 2]);
      }
      const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
      const hx = (x1 - x0) * 0.6 + 0.001, hy = (y1 - y0) * 0.6 + 0.001, z = z0 - (hole.eye ? 0.008 : 0.012);
      hole.half = [hx, hy];
      const [gx, gy] = hole.eye ? this.gaze(hole.centre[0] > 0 ? 'Left' : 'Right') : [0, 0];
      hole.centreUV = [(hole.centre[0] + gx - cx) / hx, (hole.centre[1] + gy - cy) / hy];
      const corners = [[-1, -1], [1, -1], [1, 1], [-1, 1]];
      [0, 1, 2, 0, 2, 3].forEach((c, i) => {
        const [u, v] = corners[c], o = h * 18 + i * 3;
        this.backdrop.set([cx + u * hx, cy + v * hy, z], o);
        this.backdropUV.set([u, v, 0], o);
      });
    });
  }

  /**
   * The iris offset (m) of one eye from the current weights: eyeLookOut/In move it sideways
   * (+x is the face's left, so "out" on the left eye is +x), eyeLookUp/Down vertically.
   */
  gaze(side) {
    const w = (dir) => {
      const i = this.shapeIndex.get(`eyeLook${dir}${side}`);
      return i === undefined || Number.isNaN(this.weights[i]) ? 0 : this.weights[i];
    };
    const outward = side === 'Left' ? 1 : -1;
    return [outward * (w('Out') - w('In')) * GAZE_X, (w('Up') - w('Down')) * GAZE_Y];
  }

  uploadPose() {
    const gl = this.gl;
    this.placeBackdrops();
    for (const [buf, data] of [[this.buf.backdrop, this.backdrop], [this.buf.backdropUV, this.backdropUV]]) {
      gl.bindBuffer(gl.ARRAY_BUFFER, buf);
      gl.bufferData(gl.ARRAY_BUFFER, data, gl.DYNAMIC_DRAW);
    }
    gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.pos);
    gl.bufferSubData(gl.ARRAY_BUFFER, 0, this.pos);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.normal);
    gl.bufferSubData(gl.ARRAY_BUFFER, 0, this.normals);
  }

  /** Redraws with the current buffers (resize). */
  redraw() {
    if (this.rig && !this.lost && this.pos) this.render();
  }

  render() {
    const { gl, loc } = this;
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round((this.canvas.clientWidth || 300) * dpr));
    const h = Math.max(1, Math.round((this.canvas.clientHeight || 300) * dpr));
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w;
      this.canvas.height = h;
    }
    gl.viewport(0, 0, w, h);
    gl.clearColor(...BACKGROUND);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    gl.frontFace(this.frontCW ? gl.CW : gl.CCW);
    gl.useProgram(this.prog);
    gl.uniformMatrix4fv(loc.uView, false, this.camera.view);
    gl.uniformMatrix4fv(loc.uProj, false, perspective(this.camera.fov, w / h, this.camera.near, this.camera.far));
    this.attrib(loc.aPos, this.buf.pos);
    this.attrib(loc.aNormal, this.buf.normal);
    gl.uniform1f(loc.uLit, 1);
    gl.uniform4fv(loc.uColor, SKIN);
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.buf.tris);
    gl.drawElements(gl.TRIANGLES, this.rig.triangles.length, this.indexType, 0);
    this.renderBackdrops();
    if (this.showGhost) this.renderGhost();
    this.stats.draws++;
  }

  /** Eyeballs and the mouth cavity behind the holes (depth-tested: the face hides all but the holes). */
  renderBackdrops() {
    const { gl, loc } = this;
    this.attrib(loc.aPos, this.buf.backdrop);
    this.attrib(loc.aNormal, this.buf.backdropUV);
    gl.uniform1f(loc.uBackdrop, 1);
    this.holes.forEach((hole, h) => {
      gl.uniform1f(loc.uIris, hole.eye ? 1 : 0);
      gl.uniform2fv(loc.uCentre, hole.centreUV);
      gl.uniform2fv(loc.uHalf, hole.half);
      gl.uniform4fv(loc.uColor, hole.eye ? SCLERA : CAVITY);
      gl.drawArrays(gl.TRIANGLES, h * 6, 6);
    });
    gl.uniform1f(loc.uBackdrop, 0);
  }

  /** The other version's open edges, on top (no depth test), unlit. */
  renderGhost() {
    const { gl, loc } = this;
    gl.disable(gl.DEPTH_TEST);
    gl.enable(gl.BLEND);
    gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
    this.attrib(loc.aPos, this.buf.ghost);
    gl.uniform1f(loc.uLit, 0);
    gl.uniform4fv(loc.uColor, GHOST);
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.buf.edges);
    gl.drawElements(gl.LINES, this.edges.length, this.indexType, 0);
    gl.disable(gl.BLEND);
  }

  attrib(location, buffer) {
    const gl = this.gl;
    if (location < 0) return;
    gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
    gl.enableVertexAttribArray(location);
    gl.vertexAttribPointer(location, 3, gl.FLOAT, false, 0, 0);
  }

  /** RGBA pixels of a fresh render (bottom row first), for tests: the buffer is read in the same task. */
  pixels() {
    this.render();
    const gl = this.gl;
    const out = new Uint8Array(gl.drawingBufferWidth * gl.drawingBufferHeight * 4);
    gl.readPixels(0, 0, gl.drawingBufferWidth, gl.drawingBufferHeight, gl.RGBA, gl.UNSIGNED_BYTE, out);
    return out;
  }
}

function upload(gl, target, data) {
  const b = gl.createBuffer();
  gl.bindBuffer(target, b);
  gl.bufferData(target, data, gl.STATIC_DRAW);
  return b;
}

/** Whether the rig's triangles wind clockwise seen from the front (+z): their normals sum to −z. */
function windingIsClockwise({ neutral: p, triangles: tri }) {
  let z = 0;
  for (let f = 0; f < tri.length; f += 3) {
    const a = tri[f] * 3, b = tri[f + 1] * 3, c = tri[f + 2] * 3;
    z += (p[b] - p[a]) * (p[c + 1] - p[a + 1]) - (p[b + 1] - p[a + 1]) * (p[c] - p[a]);
  }
  return z < 0;
}

/** Edges used by a single triangle (the mesh's borders: face outline, eyelids, lips), as pairs. */
function openEdges(tri) {
  const count = new Map();
  for (let f = 0; f < tri.length; f += 3) {
    for (let e = 0; e < 3; e++) {
      const a = tri[f + e], b = tri[f + ((e + 1) % 3)];
      const key = a < b ? `${a},${b}` : `${b},${a}`;
      count.set(key, (count.get(key) ?? 0) + 1);
    }
  }
  const out = [];
  for (const [key, n] of count) if (n === 1) out.push(...key.split(',').map(Number));
  return out;
}

/**
 * The holes of the mesh: loops of open edges but the longest (the face's outline), each with its
 * neutral centre; on a face with three, the lowest is the mouth and the other two are eyes.
 */
function holes(edges, neutral) {
  const next = new Map();
  const link = (a, b) => next.set(a, [...(next.get(a) ?? []), b]);
  for (let i = 0; i < edges.length; i += 2) {
    link(edges[i], edges[i + 1]);
    link(edges[i + 1], edges[i]);
  }
  const seen = new Set();
  const loops = [];
  for (const start of next.keys()) {
    if (seen.has(start)) continue;
    const loop = [];
    const stack = [start];
    seen.add(start);
    while (stack.length) {
      const v = stack.pop();
      loop.push(v);
      for (const w of next.get(v)) if (!seen.has(w)) { seen.add(w); stack.push(w); }
    }
    loops.push(loop);
  }
  loops.sort((a, b) => b.length - a.length);
  const out = loops.slice(1).map((loop) => {
    const centre = [0, 1, 2].map((a) => loop.reduce((s, v) => s + neutral[v * 3 + a], 0) / loop.length);
    return { loop, centre, eye: false };
  });
  if (out.length === 3) {
    out.sort((a, b) => a.centre[1] - b.centre[1]);
    out[1].eye = out[2].eye = true;
  }
  return out;
}

/** A camera that frames the bounds: slightly from the face's right-above, looking at its centre. */
function frame(lo, hi) {
  const c = [0, 1, 2].map((a) => (lo[a] + hi[a]) / 2);
  const size = Math.max(hi[0] - lo[0], hi[1] - lo[1]);
  const fov = (24 * Math.PI) / 180;
  const dist = (size * 0.58) / Math.tan(fov / 2) + (hi[2] - lo[2]) / 2;
  // view = translate(0, 0, −dist) · rotX(pitch) · rotY(yaw) · translate(−c)
  const yaw = (-14 * Math.PI) / 180, pitch = (8 * Math.PI) / 180;
  const view = mul(translate(0, 0, -dist), mul(rotX(pitch), mul(rotY(yaw), translate(-c[0], -c[1], -c[2]))));
  return { view, fov, near: dist / 10, far: dist * 10 };
}

// Column-major 4×4 matrices, as WebGL takes them.
function mul(a, b) {
  const o = new Float32Array(16);
  for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) {
    let s = 0;
    for (let k = 0; k < 4; k++) s += a[k * 4 + j] * b[i * 4 + k];
    o[i * 4 + j] = s;
  }
  return o;
}
function translate(x, y, z) {
  return new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, x, y, z, 1]);
}
function rotX(r) {
  const c = Math.cos(r), s = Math.sin(r);
  return new Float32Array([1, 0, 0, 0, 0, c, s, 0, 0, -s, c, 0, 0, 0, 0, 1]);
}
function rotY(r) {
  const c = Math.cos(r), s = Math.sin(r);
  return new Float32Array([c, 0, -s, 0, 0, 1, 0, 0, s, 0, c, 0, 0, 0, 0, 1]);
}
/** Perspective whose field of view `fov` fits the narrower side of the canvas. */
function perspective(fov, aspect, near, far) {
  const a = Math.max(aspect, 1e-6);
  const f = Math.min(1, a) / Math.tan(fov / 2), nf = 1 / (near - far);
  return new Float32Array([f / a, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
}
