// Tests of the page's pure modules in Node (no browser, no service): file parsing, the demo
// generator, and the edit tools against the service's semantics (service/src/pipeline/edit.rs).

import { pathToFileURL } from 'node:url';
import { check, runTests } from './harness.mjs';
import { BadFile, duration, fpsFromTimecodes, frameAtTime, frameShownAt, openBody, openNote, parseCSV, parseFile, selectionSeconds, shortF32, timeAt, timingGaps, toCSV } from '../../service/static/js/anim.js';
import { Session } from '../../service/static/js/session.js';
import { clockLabel, rulerTicks } from '../../service/static/js/timeline.js';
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

/**
 * A document over one control curve `values` (the other controls constant) of a 30 fps take, timed
 * by `times` (seconds of each frame, as `frameTimes` reads them from timecodes) when given.
 */
function docOf(values, times = null) {
  const ids = ['lips_inner_vertical', 'lip_corner_left'];
  const model = new Model({ fps: 30, controls: ids.map((id) => ({ id, region: 'lower_face', neutral: 0.3, typical_range: [0, 3] })) });
  const T = values.length;
  const anim = { fps: 30, names: ['jawOpen'], frames: new Float32Array(T), timecodes: null, times };
  const frames = new Float32Array(T * 2);
  values.forEach((v, t) => { frames[t * 2] = v; frames[t * 2 + 1] = 3; });
  return new Doc(anim, model, { names: ids, frames });
}
const col = (doc, k = 0) => Array.from({ length: doc.T }, (_, t) => doc.target[t * doc.K + k]);

/** A Live Link Face CSV at 30 fps with a 2 s gap after frame 2 (two rows where tracking was lost). */
function lostRowsCSV() {
  const head = 'Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen';
  const tcs = ['00:01:59:27.000', '00:01:59:28.000', '00:01:59:29.000', '00:02:01:29.000', '00:02:02:00.000', '00:02:02:01.000'];
  return [head, ...tcs.slice(0, 3).map((t) => `${t},2,0.1,0.2`), '00:02:00:00.000,0', '00:02:01:00.000,0', ...tcs.slice(3).map((t) => `${t},2,0.1,0.2`)].join('\n');
}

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
      // Live Link Face writes `timecode,0` for frames the tracker lost: no frame of the page, but the
      // file goes to the service as it is (its CSV answers write those rows back).
      const lostText = [head, rows[0], '00:00:00:01.000,0', ...rows.slice(2)].join('\n');
      const lost = parseCSV(lostText);
      check(lost.dropped === 1 && lost.frames.length === 89 * 3 && lost.csv === lostText, 'lost frame not dropped, or the text not kept');
      throws(() => parseCSV('a,b\n1,2\n3,4\n'), /Live Link Face/);
      throws(() => parseCSV([head, rows[0], '00:00:00:01.000,3,0.1'].join('\n') + '\n' + rows[2]), /line 3 has 3 cells/);
      throws(() => parseFile(''), /empty/);
      throws(() => parseFile('{"fps": 30, "names": ["jawOpen"], "frames": [[0.1], [NaN]]}'), /not valid JSON/);
      throws(() => parseFile('{"fps": 30, "names": ["jawOpen"], "frames": [[0.1], ["x"]]}'), /not a number/);
      // The service's own bounds, told before any upload.
      throws(() => parseFile('{"fps": 0.5, "names": ["jawOpen"], "frames": [[0.1], [0.2]]}'), /1 to 1000 frames per second/);
      throws(() => parseFile('{"fps": 30, "names": ["jawOpen", " "], "frames": [[0.1, 0], [0.2, 0]]}'), /channel 2 has no name/);
      check(fpsFromTimecodes(['00:00:00:00.000', '00:00:00:01.000', '00:00:00:02.000', '00:00:01:00.000']) !== null, 'fps');
      // The page's own CSV (demo download, export fallback): whole milliseconds, never `FF.1000`.
      for (const fps of [60, 30, 29.97]) {
        const text = toCSV({ fps, names: ['jawOpen'], frames: new Float32Array(600), timecodes: null });
        const tcs = text.trim().split('\n').slice(1).map((l) => l.split(',')[0]);
        check(tcs.every((t) => /^\d\d:\d\d:\d\d:\d\d\.\d{3}$/.test(t)), `${fps} fps: timecodes ${tcs.filter((t) => !/\.\d{3}$/.test(t)).slice(0, 3)}`);
        check(parseCSV(text).fps === fps, `${fps} fps read back as ${parseCSV(text).fps}`);
      }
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
    name: 'unit: a refused edit message: its other ops go again, the refused one is taken back to what the service holds',
    fn: () => {
      const doc = docOf(new Array(40).fill(1));
      // An accepted edit of control 0, then one message with edits of both controls.
      doc.write(0, 0, new Float32Array(5).fill(2));
      doc.takePending();
      doc.accept();
      doc.write(0, 10, new Float32Array(5).fill(3));
      doc.write(1, 20, new Float32Array(5).fill(4));
      const sent = doc.takePending();
      check(sent.ops.length === 2 && sent.ops[1].control === 'lip_corner_left', `sent ${JSON.stringify(sent.ops.map((o) => o.control))}`);
      const r = doc.refuse('ops[1].op', 'the animation has none of the … channels');
      check(r && r.control === 'lip_corner_left' && r.start === 20 && r.end === 25, `refused ${JSON.stringify(r)}`);
      check(col(doc, 1).every((v) => v === 3) && col(doc)[0] === 2 && col(doc)[10] === 3, 'the refused stretch is not back to what the service holds');
      const again = doc.takePending();
      check(again.ops.length === 1 && again.ops[0].control === 'lips_inner_vertical' && again.ops[0].start === 10, `re-sent ${JSON.stringify(again.ops)}`);
      // Not offered any more: a replay and later edits leave it out.
      check(doc.locked(1, 0), 'the refused control can still be edited');
      doc.target[30 * doc.K + 1] = 9;
      doc.replay();
      const rep = doc.takePending();
      check(rep.ops.every((o) => o.control === 'lips_inner_vertical'), `replay ${JSON.stringify(rep.ops.map((o) => o.control))}`);
      // A replay refused on its first op: the rest goes again.
      const d2 = docOf(new Array(40).fill(1));
      d2.target[2 * d2.K] = 2;
      d2.target[5 * d2.K + 1] = 2;
      d2.replay();
      d2.takePending();
      check(d2.refuse('ops[0].values[0]', 'no') !== null, 'not refused');
      const rest = d2.takePending();
      check(rest.ops.length === 1 && rest.ops[0].control === 'lip_corner_left', `after the refusal ${JSON.stringify(rest.ops)}`);
    },
  },
  {
    name: "unit: the controls a take cannot be edited on, from GET /v1/model's regions",
    fn: () => {
      const model = new Model({ fps: 30, controls: ['lips_inner_vertical', 'eyelid_left', 'brow_inner_left'].map((id) => ({ id })),
        regions: [{ name: 'lower_face', inputs: ['lips_inner_vertical'], outputs: ['jawOpen'] },
          { name: 'eyelids', inputs: ['eyelid_left', 'eyeLookInLeft'], outputs: ['eyeBlinkLeft'] },
          { name: 'upper_face', inputs: ['brow_inner_left'], outputs: ['browInnerUp'] }] });
      const u = model.unwritten(['JawOpen', ' BROWINNERUP ', 'eyeLookInLeft']);
      check([...u].join() === 'eyelid_left,eyelids', `unwritten ${[...u]}`);
      check(model.unwritten(['jawOpen', 'eyeBlinkLeft', 'browInnerUp']).size === 0, 'a whole take has unwritten controls');
      check(new Model({ controls: [{ id: 'eyelid_left' }] }).unwritten(['jawOpen']).size === 0, 'without regions nothing is known');
    },
  },
  {
    name: 'unit: CSV variants: quoted cells (RFC 4180) are read, a trailing comma is named',
    fn: () => {
      const a = parseCSV('"Timecode","BlendShapeCount","JawOpen","Say ""hi"", then"\n"00:00:00:00.000",2,0.1,0.2\n00:00:00:01.000,2,"0.3",0.4\n');
      check(a.names.join('|') === 'JawOpen|Say "hi", then' && a.frames[2] === Math.fround(0.3) && a.timecodes[0] === '00:00:00:00.000', `quoted: ${a.names} ${Array.from(a.frames)}`);
      throws(() => parseCSV('Timecode,BlendShapeCount,JawOpen,\n00:00:00:00.000,1,0.1,\n00:00:00:01.000,1,0.2,\n'), /^CSV line 1 ends with a comma: the header has a column without a name after JawOpen \(a trailing comma/);
      throws(() => parseCSV('Timecode,,JawOpen\n00:00:00:00.000,1,0.1\n00:00:00:01.000,1,0.2\n'), /^CSV line 1, column 2: the header has a column without a name/);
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
    name: 'unit: brush and ease widths are times: next to a tracking gap they stop at it, on a take without gaps nothing changes',
    fn: () => {
      const { times } = parseCSV(lostRowsCSV()); // frames 0-2, a 2 s gap, frames 3-5
      const stroke = (doc, f) => {
        const b = new Brush(doc, 0, f, 1, 4); // 4 frames at 30 fps: 0.13 s, far less than the gap
        b.move(2);
        b.finish();
        return col(doc);
      };
      const before = stroke(docOf(new Array(6).fill(1), times), 2);
      check(before[2] === 2 && before[1] > 1 && before.slice(3).every((v) => v === 1), `a stroke on frame 2 reached across the gap: ${before}`);
      const after = stroke(docOf(new Array(6).fill(1), times), 3);
      check(after[3] === 2 && after[4] > 1 && after.slice(0, 3).every((v) => v === 1), `a stroke on frame 3 reached back across the gap: ${after}`);
      // A range right after the gap eases in over nothing there; its other side keeps its ramp.
      const ranged = docOf(new Array(6).fill(1), times);
      rangeOp(ranged, 0, { start: 3, end: 4 }, 'set', 0, 3);
      const r = col(ranged);
      check(r.slice(0, 3).every((v) => v === 1) && r[3] === 0 && r[4] > 0 && r[4] < r[5] && r[5] < 1, `a ramp across the gap: ${r}`);
      // Without gaps the timecodes change nothing: the same values as by frame counts, bit for bit.
      const plain = parseCSV(toCSV({ fps: 30, names: ['jawOpen'], frames: new Float32Array(100), timecodes: null }));
      const curve = Array.from({ length: 100 }, (_, t) => 1 + Math.sin(t / 7));
      const timed = docOf(curve, plain.times), untimed = docOf(curve);
      for (const doc of [timed, untimed]) {
        stroke(doc, 50);
        rangeOp(doc, 0, { start: 20, end: 30 }, 'offset', 0.3, 6);
        rangeOp(doc, 0, { start: 70, end: 75 }, 'smooth', 2, 4);
      }
      const diff = col(timed).findIndex((v, t) => v !== col(untimed)[t]);
      check(plain.times && diff < 0, `timecodes without a gap changed frame ${diff}`);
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
  {
    name: 'unit: cells and files the service refuses are refused with where and why',
    fn: () => {
      const head = 'Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen';
      const row = (i, jaw = '0.2') => `00:00:00:${String(i).padStart(2, '0')}.000,2,0.1,${jaw}`;
      // Number('') is 0: an empty cell would have opened as a closed jaw.
      throws(() => parseCSV([head, row(0), row(1, ''), row(2)].join('\n')), /CSV line 3, column JawOpen: empty cell/);
      throws(() => parseCSV([head, row(0), row(1, ' '), row(2)].join('\n')), /line 3, column JawOpen: empty cell/);
      throws(() => parseCSV([head, row(0), row(1, 'abc'), row(2)].join('\n')), /line 3, column JawOpen: not a number \(abc\)/);
      throws(() => parseFile('{"fps": 30, "names": ["jawOpen"], "frames": [[0.1], [null]]}'), /frame 1, channel jawOpen: not a number/);
      throws(() => parseFile('{"fps": 30, "names": ["jawOpen"], "frames": [[0.1], [""]]}'), /not a number/);
      // Messages that say what is wrong: a JSON array, another separator.
      throws(() => parseFile('[[0.1,0.2],[0.3,0.4]]'), /JSON is an array/);
      const semi = [head, row(0), row(1), row(2)].join('\n').replace(/,/g, ';');
      throws(() => parseFile(semi), /separates its cells with semicolons; Live Link Face CSV uses commas/);
      throws(() => parseFile(semi.replace(/;/g, '\t')), /with tabs/);
      throws(() => parseFile('hello,world\n1,2\n3,4\n'), /does not look like a Live Link Face export/);
    },
  },
  {
    name: "unit: a take's timing from its timecodes: lost rows leave a gap, the ruler reads m:ss(.f)",
    fn: () => {
      const text = lostRowsCSV();
      const a = parseCSV(text);
      check(a.fps === 30 && a.frames.length === 6 * 2 && a.csv === text && a.dropped === 2, `fps ${a.fps}, ${a.frames.length / 2} frames`);
      const near = (x, y) => Math.abs(x - y) < 1e-9;
      check(near(timeAt(a, 3), 2 + 2 / 30) && near(timeAt(a, 2.5), (2 / 30 + 2 + 2 / 30) / 2), `times ${Array.from(a.times)}`);
      check(near(frameAtTime(a, timeAt(a, 3.25)), 3.25) && near(frameAtTime(a, 0.05), 1.5), 'frameAtTime is not the inverse');
      check(near(duration(a), 2 + 5 / 30), `duration ${duration(a)}`);
      // Playback shows the last frame the take's clock has reached: the gap holds frame 2.
      const shown = [0, 1 / 30, 0.5, 2 + 2 / 30 - 1e-3, 2 + 2 / 30, 9].map((s) => frameShownAt(a, s));
      check(shown.join() === '0,1,2,2,3,5' && frameShownAt({ fps: 30, names: ['j'], frames: new Float32Array(90), times: null }, 10 / 30) === 10, `frames shown ${shown}`);
      // A selection of the three frames before the gap lasts three frames, not the gap as well.
      check(near(selectionSeconds(a, { start: 0, end: 3 }), 3 / 30), `frames 0-2 last ${selectionSeconds(a, { start: 0, end: 3 })} s`);
      check(near(selectionSeconds(a, { start: 2, end: 4 }), 2 + 1 / 30), `frames 2-3 last ${selectionSeconds(a, { start: 2, end: 4 })} s`);
      const gaps = timingGaps(a);
      check(gaps.length === 1 && gaps[0].frame === 3 && near(gaps[0].seconds, 2), `gaps ${JSON.stringify(gaps)}`);
      // No tick inside the gap: the labels there would sit on one another at one frame's width.
      const ticks = rulerTicks(a, { start: 0, end: 6 }, 1000);
      check(ticks.every(({ f }) => f <= 2.2 || f >= 2.8), `ticks in the gap: ${JSON.stringify(ticks)}`);
      // Labels past a minute, zoomed in: 119.5 s read "1:60" once (the seconds were rounded).
      check(clockLabel(119.5, 0.5) === '1:59.5' && clockLabel(60) === '1:00' && clockLabel(59.96, 0.1) === '1:00', 'clock labels');
      check(clockLabel(12.5, 0.5) === '12.5 s' && clockLabel(125.2, 0.1) === '2:05.2' && clockLabel(3725) === '62:05', 'clock labels');
      const plain = { fps: 30, names: ['jawOpen'], frames: new Float32Array(5400), times: null };
      for (const view of [{ start: 3570, end: 3615 }, { start: 3580, end: 3590 }, { start: 1790, end: 1900 }]) {
        for (const { f, label } of rulerTicks(plain, view, 900)) {
          const s = f / 30;
          const m = Math.floor(Math.round(s * 10) / 600);
          const want = s < 59.95 ? `${Math.round(s * 10) / 10} s` : `${m}:${(s - 60 * m).toFixed(1).padStart(4, '0').replace(/\.0$/, '')}`;
          check(label === want, `at ${s.toFixed(3)} s the ruler says ${label}, not ${want}`);
        }
      }
    },
  },
  {
    name: "unit: the open message is sized against the service's limits (GET /v1/version)",
    fn: () => {
      // Zeros are `0.0000000000` in the CSV and `0` in JSON: JSON is the smaller message here.
      const head = 'Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,MouthClose,MouthFunnel,MouthPucker,MouthLeft';
      const text = [head, ...Array.from({ length: 40 }, (_, i) => `00:00:0${1 + Math.floor(i / 30)}:${String(i % 30).padStart(2, '0')}.000,6,0.1234567890,0.2345678901${',0.0000000000'.repeat(4)}`)].join('\n');
      const a = parseCSV(text); // CSV message about 4.5 kB, JSON about 2.6 kB
      check(openBody(a, text, null).csv === text, 'without limits the CSV goes');
      // The CSV text goes whenever it fits, however long (a fixed 12e6 cut sent long takes as JSON).
      check(openBody(a, text, { max_body_bytes: 5000, max_frames: 100 }).csv === text, 'a CSV that fits did not go as CSV');
      const json = openBody(a, text, { max_body_bytes: 3000, max_frames: 100 });
      check(json.animation && json.viaJSON && json.animation.frames.length === 40 && json.animation.timecodes.length === 40, 'no JSON fallback');
      // Sizes that read the same in MiB to one decimal are given in bytes.
      throws(() => openBody(a, text, { max_body_bytes: 2000, max_frames: 100 }), /needs a \d{4} bytes message; this service takes at most 2000 bytes/);
      const big = { fps: 30, names: ['jawOpen'], frames: new Float32Array(3e5).fill(0.123456), timecodes: null };
      throws(() => openBody(big, null, { max_body_bytes: 2 ** 20, max_frames: 1e6 }), /needs a [2-9]\.\d MiB message; this service takes at most 1\.0 MiB/);
      throws(() => openBody(a, text, { max_body_bytes: 1e6, max_frames: 39 }), /40 frames; this service takes at most 39/);
      // What the page says about lost rows agrees with how the take goes.
      const viaJSON = openNote('S88.csv', 277, true), asText = openNote('S88.csv', 277, false);
      check(viaJSON.kind === 'warn' && /goes as JSON/.test(viaJSON.text) && /277 row\(s\) where tracking was lost.*left out of the export/.test(viaJSON.text)
        && !/exported as they are/.test(viaJSON.text), `as JSON: ${viaJSON.text}`);
      check(/277 row\(s\).*exported as they are/.test(asText.text) && !/JSON/.test(asText.text), `as CSV: ${asText.text}`);
      check(openNote('a.csv', 0, false) === null && !/tracking/.test(openNote('a.csv', 0, true).text), 'notes without lost rows');
    },
  },
  {
    name: 'unit: unexported edits (the page asks before throwing them away)',
    fn: () => {
      const doc = docOf(new Array(20).fill(1));
      check(!doc.unsaved(), 'a fresh take is unsaved');
      doc.commit([rangeOp(doc, 0, { start: 8, end: 12 }, 'set', 0, 3)], 'set');
      check(doc.unsaved(), 'an edit is not unsaved');
      doc.exported = doc.revision;
      check(!doc.unsaved(), 'still unsaved after the export');
      doc.changeLocks();
      check(doc.unsaved(), 'a lock changes the result: unsaved');
      doc.exported = doc.revision;
      doc.undo();
      check(!doc.unsaved(), 'every edit undone: the take is the file again');
      doc.redo();
      check(doc.unsaved(), 'redo after the export is unsaved');
      // Locks alone (no edit) count too, and clearing them again leaves nothing to lose.
      const locks = docOf(new Array(20).fill(1));
      locks.lockedRanges.push({ start: 2, end: 5 });
      locks.changeLocks();
      check(locks.unsaved(), 'a locked range alone is not unsaved');
      locks.lockedRanges = [];
      locks.lockedChannels.add('jawOpen');
      locks.changeLocks();
      check(locks.unsaved(), 'a locked blendshape alone is not unsaved');
      locks.lockedChannels.clear();
      locks.changeLocks();
      check(!locks.unsaved(), 'every lock cleared, no edit: still unsaved');
    },
  },
  {
    name: 'unit: exports waiting on a session fail when it is closed or re-opened, rather than never arriving',
    fn: async () => {
      // A socket that opens at once and answers nothing but `open`.
      class FakeSocket {
        constructor() {
          this.sent = [];
          setTimeout(() => this.onopen?.(), 0);
        }
        send(text) {
          this.sent.push(JSON.parse(text));
          if (this.sent.at(-1).type === 'open') setTimeout(() => this.onmessage?.({ data: JSON.stringify({ type: 'opened', session: 's' }) }), 0);
        }
        close() {}
      }
      const saved = globalThis.WebSocket;
      globalThis.WebSocket = FakeSocket;
      try {
        const s = new Session('ws://x/v1/session', { pending: () => null, restore() {}, requeue() {} });
        const opened = () => new Promise((r) => s.addEventListener('state', (e) => e.detail.state === 'open' && r(), { once: false }));
        s.open({ animation: { fps: 30, names: [], frames: [] } });
        await opened();
        const outcome = (p) => Promise.race([p.then(() => 'resolved', (e) => `rejected: ${e.message}`), new Promise((r) => setTimeout(() => r('pending'), 50))]);
        const onModeChange = s.export('csv');
        s.setMode('regenerate');
        check(/rejected: .*re-opened/.test(await outcome(onModeChange)), `export across a re-open: ${await outcome(onModeChange)}`);
        await opened();
        const onClose = s.export('csv');
        s.close('cancelled, other.csv opened in its place');
        const got = await outcome(onClose);
        check(got === 'rejected: cancelled, other.csv opened in its place' && s.exports.size === 0 && s.closedWhy, `export across close(): ${got}`);
      } finally {
        globalThis.WebSocket = saved;
      }
    },
  },
];

// `node tests/browser/unit.mjs` runs these alone (e2e.mjs runs them first).
if (process.argv[1] && import.meta.url === pathToFileURL(process.argv[1]).href) {
  const { passed, failed } = await runTests(unitTests);
  console.log(`${passed} passed, ${failed} failed`);
  process.exit(failed === 0 ? 0 : 1);
}
