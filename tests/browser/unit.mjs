// Tests of the page's pure modules in Node (no browser, no service): file parsing, the demo
// generator, and the edit tools against the service's semantics (service/src/pipeline/edit.rs).

import { check } from './harness.mjs';
import { BadFile, fpsFromTimecodes, parseCSV, parseFile, shortF32 } from '../../service/static/js/anim.js';
import { DEMOS, generateDemo } from '../../service/static/demo/generate.js';
import { Doc } from '../../service/static/js/state.js';
import { Brush, preset, rangeOp } from '../../service/static/js/tools.js';
import { Model } from '../../service/static/js/model.js';
import { decodeRig } from '../../service/static/js/rig.js';
import { authMessage, wsUrl } from '../../service/static/js/api.js';

const throws = (fn, re) => {
  try {
    fn();
  } catch (e) {
    check(e instanceof BadFile && re.test(e.message), `wrong error: ${e.message}`);
    return;
  }
  check(false, 'no error');
};

/** A document over one control curve `values` (the other controls constant). */
function docOf(values, neutral = 0.3) {
  const ids = ['lips_inner_vertical', 'lip_corner_left'];
  const model = new Model({ fps: 30, controls: ids.map((id) => ({ id, region: 'lower_face', neutral, typical_range: [0, 3] })) });
  const T = values.length;
  const anim = { fps: 30, names: ['jawOpen'], frames: new Float32Array(T), timecodes: null };
  const frames = new Float32Array(T * 2);
  values.forEach((v, t) => { frames[t * 2] = v; frames[t * 2 + 1] = 3; });
  return new Doc(anim, model, { names: ids, frames });
}
const col = (doc, k = 0) => Array.from({ length: doc.T }, (_, t) => doc.target[t * doc.K + k]);

export const unitTests = [
  {
    name: 'unit: Live Link Face CSV parsing (columns by name, fps from timecodes, lost frames)',
    fn: () => {
      const head = 'Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,HeadYaw';
      const rows = Array.from({ length: 90 }, (_, i) => {
        const s = Math.floor(i / 30), f = i % 30;
        return `00:00:${String(s).padStart(2, '0')}:${String(f).padStart(2, '0')}.000,3,0.1,${(i / 100).toFixed(2)},0.0`;
      });
      const a = parseCSV([head, ...rows].join('\n'));
      check(a.fps === 30, `fps ${a.fps}`);
      check(a.names.join() === 'EyeBlinkLeft,JawOpen,HeadYaw', a.names.join());
      check(Math.abs(a.frames[5 * 3 + 1] - 0.05) < 1e-7, 'JawOpen value');
      // Live Link Face writes `timecode,0` for frames the tracker lost: left out, text kept verbatim.
      const lost = parseCSV([head, rows[0], '00:00:00:01.000,0', ...rows.slice(2)].join('\n'));
      check(lost.dropped === 1 && lost.frames.length === 89 * 3 && !lost.csv.includes(',0\n'), 'lost frame not dropped');
      throws(() => parseCSV('a,b\n1,2\n3,4\n'), /Live Link Face/);
      throws(() => parseCSV([head, rows[0], '00:00:00:01.000,3,0.1'].join('\n') + '\n' + rows[2]), /line 3 has 3 cells/);
      throws(() => parseFile(''), /empty/);
      throws(() => parseFile('{"fps": 30, "names": ["jawOpen"], "frames": [[0.1], [NaN]]}'), /not valid JSON/);
      throws(() => parseFile('{"fps": 30, "names": ["jawOpen"], "frames": [[0.1], ["x"]]}'), /not a number/);
      // The service's own bounds, told before any upload.
      throws(() => parseFile('{"fps": 0.5, "names": ["jawOpen"], "frames": [[0.1], [0.2]]}'), /1 to 1000 frames per second/);
      throws(() => parseFile('{"fps": 30, "names": ["jawOpen", " "], "frames": [[0.1, 0], [0.2, 0]]}'), /channel 2 has no name/);
      check(fpsFromTimecodes(['00:00:00:00.000', '00:00:00:01.000', '00:00:00:02.000', '00:00:01:00.000']) !== null, 'fps');
    },
  },
  {
    name: 'unit: demo takes are reproducible, in range, and talk and blink',
    fn: () => {
      const d = DEMOS[0];
      const a = generateDemo(d), b = generateDemo(d);
      check(a.frames.every((v, i) => v === b.frames[i]), 'not reproducible');
      const C = a.names.length, T = a.frames.length / C;
      check(T === d.seconds * d.fps, `T = ${T}`);
      const jaw = a.names.indexOf('jawOpen'), blink = a.names.indexOf('eyeBlinkLeft');
      let maxJaw = 0, maxBlink = 0, out = 0;
      for (let t = 0; t < T; t++) {
        maxJaw = Math.max(maxJaw, a.frames[t * C + jaw]);
        maxBlink = Math.max(maxBlink, a.frames[t * C + blink]);
        for (let c = 0; c < 52; c++) if (a.frames[t * C + c] < 0 || a.frames[t * C + c] > 1) out++;
      }
      check(maxJaw > 0.3 && maxBlink > 0.8 && out === 0, `jaw ${maxJaw}, blink ${maxBlink}, out of range ${out}`);
      check(a.frames.every((v) => Math.fround(shortF32(v)) === v), 'shortF32 is not exact');
    },
  },
  {
    name: 'unit: range tools follow the service (ease ramp, scale about neutral, smooth, locks, undo)',
    fn: () => {
      // Same case as edit.rs `set_with_ramp_eases_and_leaves_far_frames_bit_identical`.
      const doc = docOf(new Array(20).fill(1));
      doc.commit([rangeOp(doc, 0, { start: 8, end: 12 }, 'set', 0, 3)], 'set');
      const c = col(doc);
      check(c[8] === 0 && c[11] === 0 && c[6] > 0 && c[6] < 1 && c[5] > c[6], `ramp ${c}`);
      check([0, 1, 2, 3, 4, 15, 16, 17, 18, 19].every((t) => c[t] === 1), 'far frames changed');
      // Ease weights are the service's smoothstep of (t + ramp + 1 - start) / (ramp + 1).
      const u = (7 + 3 + 1 - 8) / 4;
      check(Math.abs(c[7] - (1 - u * u * (3 - 2 * u))) < 1e-6, `ease at 7: ${c[7]}`);
      // Scale scales the excursion from neutral (0.3): 1 → 0.3 + 2 · 0.7.
      const s = docOf([1, 1, 1]);
      rangeOp(s, 0, { start: 1, end: 2 }, 'scale', 2, 0);
      check(Math.abs(col(s)[1] - 1.7) < 1e-6, `scale ${col(s)}`);
      // Smooth: box filter of radius 1 on the curve before the edit.
      const m = docOf([0, 0, 3, 0, 0]);
      rangeOp(m, 0, { start: 2, end: 3 }, 'smooth', 1, 0);
      check(col(m)[2] === 1, `smooth ${col(m)}`);
      // Locks: a locked range or control is never written.
      const l = docOf(new Array(10).fill(1));
      l.lockedRanges.push({ start: 4, end: 6 });
      rangeOp(l, 0, { start: 0, end: 10 }, 'offset', 0.5, 0);
      check(col(l).every((v, t) => v === (t >= 4 && t < 6 ? 1 : 1.5)), `locks ${col(l)}`);
      // Undo / redo restore exactly, and send the stretch again.
      doc.takePending();
      doc.undo();
      check(col(doc).every((v) => v === 1), 'undo');
      const p = doc.takePending();
      check(p.ops.length === 1 && p.ops[0].op === 'set' && p.ops[0].values.every((v) => v === 1), 'undo op');
      doc.redo();
      check(col(doc)[9] === 0, 'redo');
    },
  },
  {
    name: 'unit: a replay after a reconnect goes in messages of at most max_ops, re-sent when busy',
    fn: () => {
      // 1500 edited stretches (every other frame), more than one message may carry.
      const doc = docOf(new Array(3000).fill(1));
      for (let t = 0; t < 3000; t += 2) doc.target[t * doc.K] = 2;
      doc.maxOps = 1000;
      doc.replay();
      const first = doc.takePending();
      check(first.ops.length === 1000 && first.ops[0].start === 0 && first.ops[999].start === 1998, `first ${first.ops.length}`);
      // Busy: the same stretches go again.
      doc.requeue();
      const again = doc.takePending();
      check(again.ops.length === 1000 && again.ops[999].start === 1998, 'requeued replay');
      // An edit made while the replay is under way: the later message carries its new value.
      doc.target[2998 * doc.K] = 3;
      const second = doc.takePending();
      check(second.ops.length === 500 && second.ops[499].start === 2998 && second.ops[499].values[0] === 3, `second ${second.ops.length}`);
      check(doc.takePending() === null, 'nothing left');
    },
  },
  {
    name: 'unit: brush and presets',
    fn: () => {
      const doc = docOf(new Array(100).fill(1));
      const b = new Brush(doc, 0, 50, 1, 10);
      b.move(1.5);
      b.move(2);
      check(b.finish() && doc.undoStack.length === 1, 'one undo step per stroke');
      const c = col(doc);
      check(c[50] === 2 && c[40] === 1 && c[60] === 1 && c[45] > 1 && c[45] < 2 && c[45] === c[55], `brush ${c.slice(38, 62)}`);
      const closed = doc.model.closure.mouth_closed_cm;
      doc.commit(preset(doc, 'close_mouth', { start: 10, end: 20 }, { ramp: 2 }), 'close');
      check(col(doc).slice(10, 20).every((v) => Math.abs(v - closed) < 1e-7), 'close mouth');
      // At most the target, as the service: a mouth already closer is left alone.
      const shut = docOf([0.5, 0.01, 0.5, 0.02, 0.5]);
      shut.commit(preset(shut, 'close_mouth', { start: 0, end: 5 }, { ramp: 0 }), 'close');
      check(col(shut)[1] === Math.fround(0.01) && col(shut)[3] === Math.fround(0.02), `closed frames opened: ${col(shut)}`);
      doc.commit(preset(doc, 'smile', { start: 70, end: 80 }, { ramp: 0, amount: 0.4 }), 'smile');
      check(Math.abs(col(doc, 1)[75] - 3.4) < 1e-6 && col(doc, 1)[69] === 3, 'smile');
    },
  },
  {
    name: 'unit: rig geometry decoding (layout of proto/src/rig.rs) and its refusals',
    fn: () => {
      // 3 vertices, 1 triangle, 2 shapes: shape 0 moves vertex 2, shape 1 nothing.
      const words = [0, 1, 3, 1, 2, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 1, 2, 1, 2, 0, -0.5, 0.25, 0];
      const buf = new ArrayBuffer(words.length * 4);
      const dv = new DataView(buf);
      new Uint8Array(buf).set([70, 82, 73, 71]); // "FRIG"
      const floats = new Set([5, 6, 7, 8, 9, 10, 11, 12, 13, 19, 20, 21]);
      words.forEach((w, i) => { if (i > 0) floats.has(i) ? dv.setFloat32(i * 4, w, true) : dv.setUint32(i * 4, w, true); });
      const info = { vertices: 3, triangles: 1, shapes: ['jawOpen', 'mouthClose'] };
      const rig = decodeRig(buf, info);
      check(rig.V === 3 && rig.F === 1 && rig.shapes.length === 2, `counts ${rig.V} ${rig.F}`);
      check(rig.neutral[3] === 1 && Array.from(rig.triangles).join() === '0,1,2', 'neutral / triangles');
      check(rig.shapes[0].name === 'jawOpen' && rig.shapes[0].indices[0] === 2 && rig.shapes[0].deltas[1] === -0.5, 'shape 0');
      check(rig.shapes[1].indices.length === 0, 'shape 1 moves nothing');
      const refuses = (b, re, inf = info) => {
        try {
          decodeRig(b, inf);
        } catch (e) {
          check(re.test(e.message), `wrong message: ${e.message}`);
          return;
        }
        check(false, `accepted a bad body (${re})`);
      };
      refuses(buf.slice(0, buf.byteLength - 4), /ends early/);
      const longer = new Uint8Array(buf.byteLength + 4);
      longer.set(new Uint8Array(buf));
      refuses(longer.buffer, /too many/);
      const badIndex = buf.slice(0);
      new DataView(badIndex).setUint32(14 * 4, 3, true); // triangle corner 3 of 3 vertices
      refuses(badIndex, /does not have/);
      refuses(buf, /GET \/v1\/rig says 4 vertices/, { ...info, vertices: 4 });
      const magic = buf.slice(0);
      new Uint8Array(magic)[0] = 88;
      refuses(magic, /not a version-1/);
    },
  },
  {
    name: 'unit: API key on the WebSocket URL and the refusal messages',
    fn: () => {
      const store = new Map();
      globalThis.sessionStorage = { getItem: (k) => store.get(k) ?? null, setItem: (k, v) => store.set(k, v), removeItem: (k) => store.delete(k) };
      try {
        const loc = { href: 'https://example.test:8443/editor/' };
        check(wsUrl('/v1/session', loc) === 'wss://example.test:8443/v1/session', wsUrl('/v1/session', loc));
        store.set('facedit.apiKey', 'k y&z');
        check(wsUrl('/v1/session', { href: 'http://127.0.0.1:8080/' }) === 'ws://127.0.0.1:8080/v1/session?api_key=k+y%26z', 'key in the query');
        check(/needs an API key/.test(authMessage(401, false)) && /refused the API key/.test(authMessage(401, true)), '401 messages');
        check(/origin/.test(authMessage(403, true)), '403 message');
      } finally {
        delete globalThis.sessionStorage;
      }
    },
  },
];
