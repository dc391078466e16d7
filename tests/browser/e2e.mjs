// End-to-end tests of the web editor in headless Chromium against the real service.
//
//   node tests/browser/e2e.mjs            starts the service itself on a free loopback port
//   BASE_URL=http://127.0.0.1:8080 node …  uses a running service (the reconnect test is skipped)
//
// Screenshots go to tests/artifacts/ (gitignored). Prints `N passed, N failed` last; exits 1 on failure.

import crypto from 'node:crypto';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { ARTIFACTS, ROOT, Service, check, freePort, launch, newPage, runTests, sleep } from './harness.mjs';
import { controlCurve, differingFrames, loadBundle, readCSV } from './checks.mjs';
import { generateDemo, DEMOS } from '../../service/static/demo/generate.js';
import { toCSV } from '../../service/static/js/anim.js';
import { unitTests } from './unit.mjs';

const BUNDLE_DIR = process.env.FACEDIT_BUNDLE ?? path.join(ROOT, 'models/default');
const DATA = process.env.FACEDIT_DATA ?? path.join(ROOT, '../shared/data');
const REAL_TAKE = process.env.REAL_TAKE ?? path.join(DATA, 'takes/neurosync-trainer/testset.csv');
// Real takes with rows where tracking was lost (`timecode,0`): S88-001 has 277, apfel 35.
const LOST_TAKES = ['S88-001.csv', 'apfel.csv'].map((f) => path.join(DATA, 'takes/alexdjulin', f));
// The reference rig for the 3-D face (read by the service at start, never copied).
const RIG_DIR = path.join(DATA, 'rig/arkit');
const RIG_SKIP = fs.existsSync(path.join(RIG_DIR, 'Neutral.obj')) ? null : `no rig at ${RIG_DIR} (set FACEDIT_DATA): the service runs without --rig-dir`;
const RIG_FLAGS = RIG_SKIP ? [] : ['--rig-dir', RIG_DIR];
// The auth test starts a second service from the binary run.sh built (cargo would wait for its lock).
const SERVICE_BIN = process.env.FACEDIT_SERVICE_BIN ?? path.join(ROOT, 'target/release/facedit-service');

fs.mkdirSync(ARTIFACTS, { recursive: true });
// Development aid: FACEDIT_SKIP_FIDELITY=1 reports instead of failing the checks that need a trained
// bundle (the mouth/lid really closes), to test the page against a tiny untrained one.
const fidelity = process.env.FACEDIT_SKIP_FIDELITY
  ? (cond, message) => { if (!cond) console.log(`    (fidelity, not checked: ${message})`); }
  : check;
const bundle = loadBundle(BUNDLE_DIR);
const closure = bundle.json.closure;

// Page helpers -----------------------------------------------------------------------------------
/** Screenshot into tests/artifacts; earlier tests' toasts are dismissed first unless `keepMessages`. */
async function shot(page, name, { keepMessages = false } = {}) {
  if (!keepMessages) await page.evaluate(() => document.querySelectorAll('.msg').forEach((m) => m.remove()));
  await page.screenshot({ path: path.join(ARTIFACTS, name) });
}
/** A copy of the bundle that differs only in `created`: another model's identity, the same networks. */
function relabelledBundle() {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'facedit-bundle-'));
  fs.cpSync(BUNDLE_DIR, dir, { recursive: true });
  const manifest = fs.readFileSync(path.join(dir, 'bundle.json'), 'utf8').replace('"created": "', '"created": "relabelled ');
  fs.writeFileSync(path.join(dir, 'bundle.json'), manifest);
  const sha = crypto.createHash('sha256').update(manifest).digest('hex');
  const sums = fs.readFileSync(path.join(dir, 'SHA256SUMS'), 'utf8').split('\n');
  fs.writeFileSync(path.join(dir, 'SHA256SUMS'), sums.map((l) => (l.endsWith(' bundle.json') ? `${sha}  bundle.json` : l)).join('\n'));
  return dir;
}

const idle = (page) => page.evaluate(() => window.facedit.waitIdle());

async function waitOpen(page, timeout = 60000) {
  await page.waitForFunction(() => window.facedit.doc && window.facedit.session?.state === 'open', null, { timeout });
}

async function loadDemo(page, id) {
  await page.selectOption('#demo-select', id);
  await page.click('#demo-load');
  // The take open before stays until the demo's session is open.
  const name = `demo: ${DEMOS.find((d) => d.id === id).label}`;
  await page.waitForFunction((n) => window.facedit.name === n && !window.facedit.pending && window.facedit.doc?.anim === window.facedit.anim, name, { timeout: 60000 });
  await waitOpen(page);
}

/** Page coordinates of control `id` at frame f on its lane (on the requested curve). */
function lanePoint(page, id, f, dy = 0) {
  return page.evaluate(({ id, f, dy }) => {
    const { timeline: tl, doc } = window.facedit;
    const k = doc.ids.indexOf(id);
    const lane = tl.lanes.find((l) => l.k === k);
    const r = tl.canvas.getBoundingClientRect();
    return { x: r.left + tl.xOf(f), y: r.top + tl.yOf(lane, doc.target[f * doc.K + k]) + dy };
  }, { id, f, dy });
}

async function drag(page, from, to, { shift = false, steps = 10 } = {}) {
  await page.mouse.move(from.x, from.y);
  if (shift) await page.keyboard.down('Shift');
  await page.mouse.down();
  for (let i = 1; i <= steps; i++) {
    await page.mouse.move(from.x + ((to.x - from.x) * i) / steps, from.y + ((to.y - from.y) * i) / steps);
    await sleep(16);
  }
  await page.mouse.up();
  if (shift) await page.keyboard.up('Shift');
}

/** One curve of the page's document: 'original' | 'target' | 'measured'. */
function curve(page, id, which) {
  return page.evaluate(({ id, which }) => {
    const { doc } = window.facedit;
    const k = doc.ids.indexOf(id);
    return Array.from({ length: doc.T }, (_, t) => doc[which][t * doc.K + k]);
  }, { id, which });
}

/** Frames where the page's edited weights differ from the loaded animation. */
function pageChangedFrames(page) {
  return page.evaluate(() => {
    const { doc } = window.facedit;
    const out = [];
    for (let t = 0; t < doc.T; t++) {
      for (let c = 0; c < doc.C; c++) {
        if (doc.weights[t * doc.C + c] !== doc.anim.frames[t * doc.C + c]) { out.push(t); break; }
      }
    }
    return out;
  });
}

async function exportCSV(page, name) {
  return readCSV(await exportText(page, name));
}

/** Clicks Export CSV and returns the downloaded file's text, byte for byte. */
async function exportText(page, name) {
  const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 60000 }), page.click('#export-csv')]);
  const file = path.join(ARTIFACTS, name);
  await dl.saveAs(file);
  return fs.readFileSync(file, 'utf8');
}

/** Opens a file (a path, or `{name, mimeType, buffer}`) and waits for its session. */
async function openTake(page, file, timeout = 60000) {
  await page.evaluate(() => document.querySelectorAll('.msg.error').forEach((m) => m.remove()));
  await page.setInputFiles('#file-input', file);
  const name = typeof file === 'string' ? path.basename(file) : file.name;
  const got = await page.waitForFunction((n) => {
    const { facedit: app } = window;
    if (app.name === n && app.doc?.anim === app.anim && app.session?.state === 'open' && !app.pending) return 'open';
    return document.querySelector('.msg.error')?.textContent ?? false;
  }, name, { timeout });
  const outcome = await got.jsonValue();
  check(outcome === 'open', `${name} did not open: ${outcome}`);
}

/** What the user sees of the take being edited, and whether its edits can be exported. */
const takeState = (page) => page.evaluate(() => {
  const { name, doc, session, anim } = window.facedit;
  return { name, title: document.getElementById('take-name').textContent, session: session?.state, conn: document.getElementById('conn').dataset.state,
    exportDisabled: document.getElementById('export-csv').disabled, undo: doc?.undoStack.length, T: doc?.T, docIsAnim: doc?.anim === anim };
});

/** Waits for an error message matching `re`. */
const errorShown = (page, re, timeout = 20000) => page.waitForFunction((src) => [...document.querySelectorAll('.msg.error')]
  .some((m) => new RegExp(src).test(m.textContent)), re.source, { timeout })
  .catch(async (e) => { throw new Error(`${e.message}; messages: ${JSON.stringify(await page.$$eval('.msg', (ms) => ms.map((m) => m.textContent)))}`); });

/** A Live Link Face timecode `HH:MM:SS:FF.mmm` in seconds at timecode rate `rate` (the test's own reader). */
const tcSeconds = (tc, rate) => {
  const [h, m, sec, ff] = tc.split(':').map(Number);
  return h * 3600 + m * 60 + sec + ff / rate;
};

/** A window of `len` frames inside [lo, hi) where the mouth is open the most (mean opening). */
function openestWindow(lips, len, lo, hi) {
  let best = lo, bestSum = -1;
  for (let s = lo; s + len <= hi; s += 5) {
    let sum = 0;
    for (let t = s; t < s + len; t++) sum += lips[t];
    if (sum > bestSum) { bestSum = sum; best = s; }
  }
  return { start: best, end: best + len };
}

/** Frames farther than `reach` from every edited range. */
const farFrames = (T, ranges, reach) => Array.from({ length: T }, (_, t) => t)
  .filter((t) => ranges.every(([a, b]) => t < a - reach || t >= b + reach));

/** Receptive field (plus the padding grid) in the take's frames, plus one for resampling. */
const reachAt = (fps) => Math.ceil(((bundle.json.receptive_field + bundle.json.padding_multiple) * fps) / bundle.json.fps) + 1;

/** Shift+drags a selection over [start, end) on the lips lane, then applies a preset button. */
async function selectRange(page, start, end) {
  await page.evaluate(({ start, end }) => {
    const tl = window.facedit.timeline;
    if (start < tl.view.start || end > tl.view.end) tl.zoom(Infinity);
  }, { start, end });
  const a = await lanePoint(page, 'lips_inner_vertical', start);
  const b = await lanePoint(page, 'lips_inner_vertical', end - 1);
  await drag(page, a, { x: b.x, y: a.y }, { shift: true });
  return page.evaluate(() => window.facedit.timeline.selection);
}

/**
 * Routes the page's session sockets through the test, so that a take opens as slowly as the test
 * wants: an `open` message for which `gate.holdOpen(msg)` is true waits until `gate.release('open')`,
 * a message from the service for which `gate.holdAnswer(text)` is true until `gate.release('answer')`.
 */
async function wsGate(page) {
  const gate = { holdOpen: () => false, holdAnswer: () => false, held: { open: [], answer: [] } };
  gate.release = (kind) => { for (const send of gate.held[kind].splice(0)) send(); };
  await page.routeWebSocket(/\/v1\/session/, (ws) => {
    const server = ws.connectToServer();
    // A held message whose socket the page has closed meanwhile goes nowhere.
    let closed = false;
    const later = (kind, send) => gate.held[kind].push(() => { if (!closed) send(); });
    ws.onClose((code, reason) => { closed = true; server.close({ code, reason }); });
    server.onClose((code, reason) => { closed = true; ws.close({ code, reason }); });
    ws.onMessage((m) => {
      if (typeof m === 'string' && m.startsWith('{"type":"open"') && gate.holdOpen(JSON.parse(m))) later('open', () => server.send(m));
      else server.send(m);
    });
    server.onMessage((m) => {
      if (typeof m === 'string' && gate.holdAnswer(m)) later('answer', () => ws.send(m));
      else ws.send(m);
    });
  });
  return gate;
}

/** `v` lines of an OBJ file, flat x y z (the test's own reader, independent of the service's). */
const objVertices = (text) => text.split('\n').filter((l) => l.startsWith('v ')).flatMap((l) => l.trim().split(/\s+/).slice(1, 4).map(Number));

/**
 * Renders the 3-D face now and reads it back: the fraction of pixels that are not background, and
 * (against the previous call's pixels) the fraction that changed and the mean height of the
 * changed ones (0 = top of the canvas, 1 = bottom).
 */
function meshPixels(page) {
  return page.evaluate(() => {
    const mesh = window.facedit.face3d;
    const px = mesh.pixels();
    const w = mesh.gl.drawingBufferWidth, h = mesh.gl.drawingBufferHeight;
    const prev = window.__meshPrev;
    let face = 0, changed = 0, rows = 0;
    for (let i = 0; i < px.length; i += 4) {
      if (Math.abs(px[i] - 252) + Math.abs(px[i + 1] - 252) + Math.abs(px[i + 2] - 253) > 24) face++;
      if (prev && prev.length === px.length && Math.abs(px[i] - prev[i]) + Math.abs(px[i + 1] - prev[i + 1]) + Math.abs(px[i + 2] - prev[i + 2]) > 40) {
        changed++;
        rows += 1 - Math.floor(i / 4 / w) / h; // readPixels starts at the bottom row
      }
    }
    window.__meshPrev = px;
    return { face: face / (w * h), changed: changed / (w * h), changedAt: changed ? rows / changed : null, w, h };
  });
}

/**
 * In the page: how far the document scrolls vertically, and what of the editor is out of reach: each
 * lane (on the canvas and its label), control of the transport and the face preview that is not
 * wholly inside the viewport, or that a click at its centre would not reach (something covers it).
 */
function layoutProblems() {
  const { timeline: tl, faceView } = window.facedit;
  const c = tl.canvas.getBoundingClientRect();
  const parts = tl.lanes.map((l) => [`lane ${tl.doc.ids[l.k]}`, tl.canvas, { left: c.left, right: c.right, top: c.top + l.y, bottom: c.top + l.y + l.h }]);
  const el = (name, e) => [name, e, e.getBoundingClientRect()];
  for (const label of document.querySelectorAll('.lane-label')) parts.push(el(`label ${label.dataset.control}`, label));
  for (const control of document.querySelectorAll('.transport button, .transport input')) parts.push(el(`transport #${control.id}`, control));
  parts.push(el('face preview', document.getElementById(faceView === 'mesh' ? 'face3d' : 'face')));
  const problems = [];
  for (const [name, e, r] of parts) {
    if (r.top < 0 || r.left < 0 || r.bottom > innerHeight || r.right > innerWidth) problems.push(`${name} at ${Math.round(r.top)}–${Math.round(r.bottom)} px`);
    else if (!e.contains(document.elementFromPoint((r.left + r.right) / 2, (r.top + r.bottom) / 2))) problems.push(`${name} is covered`);
  }
  return { scroll: document.documentElement.scrollHeight - innerHeight, laneH: tl.laneH, problems };
}

/**
 * In the page: plays from frame `from` for `seconds` (then pauses) and samples, at each animation
 * frame, the seconds since play (`s`), the cursor and the frame the face last drew (`face`).
 */
async function playFrom({ from, seconds }) {
  const app = window.facedit;
  const face = app.faceView === 'mesh' ? app.face3d : app.face;
  let drawn = null;
  face.draw = function (frames, C, t, ...rest) {
    drawn = t;
    return Object.getPrototypeOf(this).draw.call(this, frames, C, t, ...rest);
  };
  app.timeline.setCursor(from);
  const samples = [];
  try {
    document.getElementById('play').click();
    const t0 = performance.now();
    await new Promise((resolve) => {
      const sample = () => {
        const s = (performance.now() - t0) / 1000;
        samples.push({ s, cursor: app.timeline.cursor, face: drawn });
        if (s < seconds) requestAnimationFrame(sample);
        else resolve();
      };
      requestAnimationFrame(sample);
    });
  } finally {
    if (app.playing) document.getElementById('play').click();
    delete face.draw;
  }
  return samples;
}

// Tests ------------------------------------------------------------------------------------------
const tests = [
  ...unitTests,
  {
    name: 'the service serves the editor and its model',
    fn: async (ctx) => {
      const page = await newPage(ctx.context, ctx.base);
      ctx.page = page;
      // Questions before unexported edits are thrown away: accepted unless a test says otherwise.
      ctx.dialogs = [];
      ctx.onDialog = 'accept';
      page.on('dialog', async (d) => {
        ctx.dialogs.push({ type: d.type(), message: d.message() });
        await (ctx.onDialog === 'accept' ? d.accept() : d.dismiss());
      });
      await page.waitForFunction(() => window.facedit?.model, null, { timeout: 20000 });
      const info = await page.evaluate(() => ({
        controls: window.facedit.model.controls.length, geometry: !!window.facedit.model.geometry,
        title: document.title, conn: document.getElementById('conn').textContent,
      }));
      check(info.controls === bundle.json.controls.length, `page sees ${info.controls} controls`);
      check(info.geometry, 'no geometry in GET /v1/model');
      check(/facedit/.test(info.title), `title ${info.title}`);
      check(/ready/.test(info.conn), `status pill says ${info.conn}`);
      // Every control has an accessible name.
      const unlabeled = await page.evaluate(() => [...document.querySelectorAll('button, input, select')]
        .filter((el) => !(el.getAttribute('aria-label') || el.labels?.length || el.textContent.trim())).map((el) => el.id || el.outerHTML.slice(0, 60)));
      check(unlabeled.length === 0, `controls without a label: ${unlabeled}`);
    },
  },
  {
    name: '3-D face: the rig from GET /v1/rig renders in WebGL, positions as the OBJ files say',
    skip: RIG_SKIP,
    fn: async ({ page }) => {
      await page.waitForFunction(() => window.facedit.face3d && window.facedit.faceView === 'mesh', null, { timeout: 20000 });
      const info = await page.evaluate(() => {
        const { rig, face3d } = window.facedit;
        const hidden = (id) => document.getElementById(id).hidden;
        return { V: rig.V, F: rig.F, S: rig.shapes.length, bytes: rig.info.geometry_bytes, renderer: face3d.renderer(),
          meshShown: !hidden('face3d') && hidden('face'), noteShown: !hidden('face-note'), names: rig.info.shapes };
      });
      console.log(`    rig: ${info.V} vertices, ${info.F} triangles, ${info.S} shapes, ${info.bytes} bytes of geometry; WebGL on ${info.renderer}`);
      check(info.V === 1220 && info.F === 2304 && info.S === 51, `rig ${info.V}/${info.F}/${info.S}`);
      check(info.meshShown && !info.noteShown, 'the 3-D face is not what the preview shows');
      check(bundle.json.channels.includes('jawOpen') && info.names.every((n) => bundle.json.channels.includes(n)), 'rig shapes that are not bundle channels');
      // What the page decoded equals the files (read here with the test's own reader).
      const neutral = objVertices(fs.readFileSync(path.join(RIG_DIR, 'Neutral.obj'), 'utf8'));
      const jaw = objVertices(fs.readFileSync(path.join(RIG_DIR, 'jawOpen.obj'), 'utf8'));
      const sample = [0, 1, 17, 300, 611, 1000, 1219];
      const got = await page.evaluate((sample) => {
        const { rig } = window.facedit;
        const s = rig.shapes.find((x) => x.name === 'jawOpen');
        return sample.map((v) => {
          const i = s.indices.indexOf(v);
          return [0, 1, 2].map((a) => [rig.neutral[v * 3 + a], i < 0 ? 0 : s.deltas[i * 3 + a]]);
        });
      }, sample);
      sample.forEach((v, r) => [0, 1, 2].forEach((a) => {
        const [n, d] = got[r][a];
        check(Math.abs(n - neutral[v * 3 + a]) < 1e-7, `neutral vertex ${v}[${a}]: page ${n}, file ${neutral[v * 3 + a]}`);
        check(Math.abs(d - (jaw[v * 3 + a] - neutral[v * 3 + a])) < 1e-7, `jawOpen delta ${v}[${a}]: page ${d}`);
      }));
      const px = await meshPixels(page);
      check(px.face > 0.25, `the 3-D face covers only ${(100 * px.face).toFixed(1)} % of its canvas`);
      await page.locator('.face-wrap').screenshot({ path: path.join(ARTIFACTS, 'mesh-neutral.png') });
    },
  },
  {
    name: 'a bad file gets a clear message',
    fn: async ({ page }) => {
      await page.setInputFiles('#file-input', { name: 'notes.csv', mimeType: 'text/csv', buffer: Buffer.from('hello,world\n1,2\n3,4\n') });
      const msg = await page.waitForSelector('.msg.error', { timeout: 5000 });
      const text = await msg.textContent();
      check(/Cannot open notes\.csv/.test(text) && /Live Link Face/.test(text), `message: ${text}`);
      await page.setInputFiles('#file-input', { name: 'broken.json', mimeType: 'application/json', buffer: Buffer.from('{"fps": 30, "names": ["jawOpen"], "frames": [[0.1], [0.2, 0.3]]}') });
      await page.waitForFunction(() => [...document.querySelectorAll('.msg.error')].some((m) => /frame 1 has 2 values/.test(m.textContent)), null, { timeout: 5000 });
      // Two common CSV variants: a comma at the end of each line is named as such; a header with
      // quoted names (RFC 4180) is read, and the service opens the file.
      const lines = toCSV(generateDemo(DEMOS.find((d) => d.id === 'talk-8s'))).trim().split('\n');
      await page.setInputFiles('#file-input', { name: 'trailing.csv', mimeType: 'text/csv', buffer: Buffer.from(lines.map((l) => `${l},`).join('\n')) });
      await errorShown(page, /Cannot open trailing\.csv: CSV line 1 ends with a comma: the header has a column without a name after \w+ \(a trailing comma on each line\? remove it\)/, 5000);
      const quoted = [lines[0].split(',').map((h) => `"${h}"`).join(','), ...lines.slice(1)].join('\n');
      await openTake(page, { name: 'quoted-header.csv', mimeType: 'text/csv', buffer: Buffer.from(quoted) });
    },
  },
  {
    name: 'demo take: drag a curve, edits stream back',
    fn: async (ctx) => {
      const { page } = ctx;
      await loadDemo(page, 'talk-30s');
      await sleep(300);
      await shot(page, 'demo-before.png');
      const T = await page.evaluate(() => window.facedit.doc.T);
      const demo = DEMOS.find((d) => d.id === 'talk-30s');
      check(T === Math.round(demo.seconds * demo.fps), `T = ${T}`);
      const before = await page.evaluate(() => ({ ...window.facedit.stats }));
      const f = 100;
      const from = await lanePoint(page, 'lip_corner_left', f);
      await drag(page, from, { x: from.x, y: from.y - 30 }, { steps: 12 });
      await idle(page);
      const after = await page.evaluate(() => ({ ...window.facedit.stats }));
      const orig = await curve(page, 'lip_corner_left', 'original');
      const target = await curve(page, 'lip_corner_left', 'target');
      const measured = await curve(page, 'lip_corner_left', 'measured');
      const width = await page.evaluate(() => Number(document.getElementById('brush-width').value));
      ctx.edits = [[f - width, f + width + 1]];
      check(target[f] - orig[f] > 0.05, `target moved by ${target[f] - orig[f]} cm`);
      fidelity(measured[f] - orig[f] > 0.02, `the face followed by only ${measured[f] - orig[f]} cm`);
      check(after.sent - before.sent >= 2, `only ${after.sent - before.sent} edit(s) sent while dragging`);
      check(after.frames > before.frames, 'no frames streamed back');
      check(!(await page.isDisabled('#undo')), 'Undo stays disabled after a drag');
      // The brush is soft: the middle moved most, the edges of its width hardly.
      check(Math.abs(target[f - width] - orig[f - width]) < 0.01 * Math.abs(target[f] - orig[f]) + 1e-6, 'brush edge moved');
      await shot(page, 'demo-after-drag.png');
    },
  },
  {
    name: 'a 1280×720 laptop screen: every lane, the transport and the preview in view and usable, the page does not scroll',
    fn: async ({ page }) => {
      try {
        for (const [width, height] of [[1280, 720], [1600, 900], [1440, 960]]) {
          await page.setViewportSize({ width, height });
          await sleep(300); // the lanes refit to their box
          const st = await page.evaluate(layoutProblems);
          check(st.scroll <= 0, `${width}×${height}: the page scrolls by ${st.scroll} px`);
          check(st.problems.length === 0, `${width}×${height} (lanes of ${st.laneH} px): ${st.problems.join('; ')}`);
          await shot(page, `layout-${width}x${height}.png`);
          // The side column scrolled down to the tools and the blendshape list: the rest stays.
          await page.evaluate(() => { document.querySelector('.side').scrollTop = 1e6; });
          const down = await page.evaluate(layoutProblems);
          await page.evaluate(() => { document.querySelector('.side').scrollTop = 0; });
          check(down.problems.length === 0, `${width}×${height}, the side column scrolled down: ${down.problems.join('; ')}`);
        }
      } finally {
        await page.setViewportSize({ width: 1440, height: 960 });
      }
    },
  },
  {
    name: 'select a range and close the mouth (page state)',
    fn: async (ctx) => {
      const { page } = ctx;
      const T = await page.evaluate(() => window.facedit.doc.T);
      const lips = await curve(page, 'lips_inner_vertical', 'original');
      const want = openestWindow(lips, 45, Math.floor(T * 0.55), Math.floor(T * 0.8));
      const sel = await selectRange(page, want.start, want.end);
      check(sel && Math.abs(sel.start - want.start) <= 1 && Math.abs(sel.end - want.end) <= 1, `selection ${JSON.stringify(sel)} for ${JSON.stringify(want)}`);
      ctx.sel = sel;
      const openBefore = lips.slice(sel.start, sel.end).filter((v) => v > closure.mouth_threshold_cm).length;
      check(openBefore > (sel.end - sel.start) / 2, `the demo's mouth is open on only ${openBefore} frames of the selection`);
      await page.click('button[data-preset="close_mouth"]');
      await idle(page);
      const ramp = await page.evaluate(() => Number(document.getElementById('ramp').value));
      ctx.edits.push([sel.start - ramp, sel.end + ramp]);
      // Screenshot with the cursor in the closed stretch, zoomed around it.
      await page.evaluate(({ start: s, end: e }) => {
        const tl = window.facedit.timeline;
        tl.view = { start: Math.max(0, s - 150), end: Math.min(tl.doc.T, e + 150) };
        tl.emitView();
        tl.setCursor(Math.round((s + e) / 2));
      }, sel);
      await sleep(400);
      await shot(page, 'demo-after-close-mouth.png');
      // The blendshape list, scrolled to in the side column.
      await page.locator('section[aria-label="Blendshape channels"]').screenshot({ path: path.join(ARTIFACTS, 'demo-after-close-mouth-channels.png') });
      const target = await curve(page, 'lips_inner_vertical', 'target');
      const measured = await curve(page, 'lips_inner_vertical', 'measured');
      const n = sel.end - sel.start;
      check(target.slice(sel.start, sel.end).every((v) => Math.abs(v - closure.mouth_closed_cm) < 1e-6), 'target is not the closed value');
      const closed = measured.slice(sel.start, sel.end).filter((v) => v < closure.mouth_threshold_cm).length;
      fidelity(closed >= 0.95 * n, `page: mouth closed on ${closed}/${n} frames`);
      // Nothing changed far from the edits, as the page sees it.
      const fps = await page.evaluate(() => window.facedit.doc.anim.fps);
      const far = new Set(farFrames(T, ctx.edits, reachAt(fps)));
      const changed = (await pageChangedFrames(page)).filter((t) => far.has(t));
      check(changed.length === 0, `page: far frames changed: ${changed.slice(0, 10)}`);
    },
  },
  {
    name: '3-D face: A (mouth open) and B (closed by the edit) differ at the mouth; blends only on a new frame',
    skip: RIG_SKIP,
    fn: async ({ page, sel }) => {
      // The frame of the selection where the original mouth is the most open.
      const lips = (await curve(page, 'lips_inner_vertical', 'original')).slice(sel.start, sel.end);
      const f = sel.start + lips.indexOf(Math.max(...lips));
      console.log(`    frame ${f}: the original inner-lip gap is ${lips[f - sel.start].toFixed(2)} cm`);
      await page.evaluate((f) => window.facedit.timeline.setCursor(f), f);
      await page.click('#ab-a');
      await meshPixels(page);
      await page.locator('.face-wrap').screenshot({ path: path.join(ARTIFACTS, 'mesh-A-original-open.png') });
      await page.click('#ab-b');
      const px = await meshPixels(page);
      await page.locator('.face-wrap').screenshot({ path: path.join(ARTIFACTS, 'mesh-B-edited-closed.png') });
      console.log(`    A → B: ${(100 * px.changed).toFixed(2)} % of the pixels changed, centred at ${(100 * px.changedAt).toFixed(0)} % of the height`);
      check(px.face > 0.25, 'blank face');
      check(px.changed > 0.01, `closing the mouth changed only ${(100 * px.changed).toFixed(2)} % of the pixels`);
      check(px.changedAt > 0.55, `the change is not at the mouth (mean height ${px.changedAt.toFixed(2)})`);
      // Same frame, same weights: drawing again blends nothing; another frame blends once.
      const blends = await page.evaluate(() => {
        const { face3d, timeline } = window.facedit;
        const b0 = face3d.stats.blends;
        document.getElementById('ab-b').click();
        document.getElementById('ab-b').click();
        const b1 = face3d.stats.blends;
        timeline.setCursor(Math.round(timeline.cursor) + 1);
        return [b0, b1, face3d.stats.blends];
      });
      check(blends[1] === blends[0] && blends[2] === blends[0] + 1, `blends ${blends}`);
      // The irises follow the gaze channels: looking up and to the face's left moves both up,
      // the left eye outwards (+x) and the right eye inwards (+x too).
      const irises = await page.evaluate(() => {
        const { face3d } = window.facedit;
        const names = face3d.rig.shapes.map((s) => s.name);
        const centres = (look) => {
          const w = new Float32Array(names.length);
          for (const [n, v] of Object.entries(look)) w[names.indexOf(n)] = v;
          face3d.draw(w, names.length, 0, names);
          return face3d.holes.filter((h) => h.eye).map((h) => [h.centre[0] > 0, h.centreUV[0] * h.half[0], h.centreUV[1] * h.half[1]]);
        };
        const ahead = centres({});
        const look = centres({ eyeLookUpLeft: 1, eyeLookUpRight: 1, eyeLookOutLeft: 1, eyeLookInRight: 1 });
        return ahead.map(([left, x, y], i) => ({ left, dx: look[i][1] - x, dy: look[i][2] - y }));
      });
      console.log(`    irises looking up-left: ${irises.map((e) => `${e.left ? 'left' : 'right'} eye dx ${(1000 * e.dx).toFixed(1)} mm dy ${(1000 * e.dy).toFixed(1)} mm`).join(', ')}`);
      check(irises.length === 2 && irises.every((e) => e.dy > 0.002 && e.dx > 0.002), `irises did not follow the gaze: ${JSON.stringify(irises)}`);
    },
  },
  {
    name: 'A/B outline: visible over the skin and over the open mouth (drawing and 3-D face)',
    fn: async ({ page, sel }) => {
      const lips = (await curve(page, 'lips_inner_vertical', 'original')).slice(sel.start, sel.end);
      const f = sel.start + lips.indexOf(Math.max(...lips));
      await page.evaluate((f) => window.facedit.timeline.setCursor(f), f);
      await page.click('#ab-a'); // the open mouth, outlined by the edited (closed) one
      const views = RIG_SKIP ? ['landmarks'] : ['landmarks', 'mesh'];
      for (const view of views) {
        await page.selectOption('#face-view', view).catch(() => {}); // no picker without a rig
        // Pixels the outline turns far from what was under it (RGB distance ≥ 100), over the dark
        // of the mouth and over the light skin; a near-black outline vanished over the mouth.
        const px = await page.evaluate((view) => {
          const { face3d } = window.facedit;
          const box = document.getElementById('ghost');
          const read = (on) => {
            box.checked = on;
            box.dispatchEvent(new Event('change'));
            if (view === 'mesh') return face3d.pixels();
            const c = document.getElementById('face');
            return c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
          };
          const base = read(false), over = read(true);
          read(false);
          let dark = 0, light = 0;
          for (let i = 0; i < base.length; i += 4) {
            if (base[i + 3] < 255) continue; // outside the 2-D face
            if (Math.hypot(over[i] - base[i], over[i + 1] - base[i + 1], over[i + 2] - base[i + 2]) < 100) continue;
            if (base[i] + base[i + 1] + base[i + 2] < 200) dark++;
            else light++;
          }
          return { dark, light };
        }, view);
        console.log(`    ${view}: the outline stands out on ${px.dark} dark (mouth) and ${px.light} light pixels`);
        check(px.dark >= 15 && px.light >= 50, `${view}: the outline is hard to see (${JSON.stringify(px)})`);
        await page.check('#ghost');
        await page.locator('.face-wrap').screenshot({ path: path.join(ARTIFACTS, `ab-outline-${view}.png`) });
        await page.uncheck('#ghost');
      }
      if (!RIG_SKIP) await page.selectOption('#face-view', 'mesh');
      await page.click('#ab-b');
    },
  },
  {
    name: 'undo and redo (ctrl+z, ctrl+shift+z)',
    fn: async (ctx) => {
      const { page, sel } = ctx;
      await page.locator('body').click({ position: { x: 5, y: 5 } }).catch(() => {});
      await page.keyboard.press('Control+z');
      await idle(page);
      const orig = await curve(page, 'lips_inner_vertical', 'original');
      let target = await curve(page, 'lips_inner_vertical', 'target');
      check(target.slice(sel.start, sel.end).every((v, i) => v === orig[sel.start + i]), 'undo did not restore the curve');
      let measured = await curve(page, 'lips_inner_vertical', 'measured');
      const reopened = measured.slice(sel.start, sel.end).filter((v) => v > closure.mouth_threshold_cm).length;
      fidelity(reopened > (sel.end - sel.start) / 2, `after undo the mouth is open on only ${reopened} frames`);
      await page.keyboard.press('Control+Shift+z');
      await idle(page);
      target = await curve(page, 'lips_inner_vertical', 'target');
      measured = await curve(page, 'lips_inner_vertical', 'measured');
      check(target.slice(sel.start, sel.end).every((v) => Math.abs(v - closure.mouth_closed_cm) < 1e-6), 'redo did not re-apply');
      const closed = measured.slice(sel.start, sel.end).filter((v) => v < closure.mouth_threshold_cm).length;
      fidelity(closed >= 0.95 * (sel.end - sel.start), `after redo closed on ${closed} frames`);
    },
  },
  {
    name: 'a file the service refuses leaves the open take, its session and its edits',
    fn: async (ctx) => {
      const { page } = ctx;
      const before = await takeState(page);
      check(before.undo > 0 && before.session === 'open' && !before.exportDisabled, `before: ${JSON.stringify(before)}`);
      const lines = toCSV(generateDemo(DEMOS.find((d) => d.id === 'talk-8s'))).split('\n');
      // No Timecode column: the page reads it (at 60 fps), the service refuses it.
      const noTimecode = lines.map((l) => l.slice(l.indexOf(',') + 1)).join('\n');
      // An empty cell (Number('') is 0): the page refuses it itself, naming the line and the column.
      const cells = lines[4].split(',');
      cells[5] = '';
      const emptyCell = [...lines.slice(0, 4), cells.join(','), ...lines.slice(5)].join('\n');
      const column = lines[0].split(',')[5];
      for (const [name, text, re] of [
        ['no-timecode.csv', noTimecode, /The service refused no-timecode\.csv: .*Timecode.* stays open/],
        ['empty-cell.csv', emptyCell, new RegExp(`Cannot open empty-cell\\.csv: CSV line 5, column ${column}: empty cell`)],
      ]) {
        await page.evaluate(() => document.querySelectorAll('.msg').forEach((m) => m.remove()));
        await page.setInputFiles('#file-input', { name, mimeType: 'text/csv', buffer: Buffer.from(text) });
        await page.waitForSelector('.msg.error', { timeout: 20000 });
        await page.waitForFunction(() => !window.facedit.pending, null, { timeout: 5000 }).catch(() => {});
        const after = await takeState(page);
        check(JSON.stringify(after) === JSON.stringify(before), `after ${name}: ${JSON.stringify(after)}, before ${JSON.stringify(before)}`);
        await errorShown(page, re, 1000);
      }
      await shot(page, 'refused-file-keeps-take.png', { keepMessages: true });
      // The edits are still the service's: the export test after this one finds them in the CSV.
    },
  },
  {
    name: 'unexported edits: Load demo and Open file ask first, and so does leaving the page',
    fn: async (ctx) => {
      const { page } = ctx;
      const name = await page.evaluate(() => window.facedit.name);
      const n0 = ctx.dialogs.length;
      ctx.onDialog = 'dismiss';
      try {
        await page.click('#demo-load');
        await page.setInputFiles('#file-input', { name: 'other.csv', mimeType: 'text/csv', buffer: Buffer.from(toCSV(generateDemo(DEMOS[0]))) });
        await sleep(500);
      } finally {
        ctx.onDialog = 'accept';
      }
      const asked = ctx.dialogs.slice(n0);
      check(asked.length === 2 && asked.every((d) => d.type === 'confirm' && /not exported/.test(d.message)), `questions: ${JSON.stringify(asked)}`);
      const st = await takeState(page);
      check(st.name === name && st.session === 'open' && st.docIsAnim, `declined, yet: ${JSON.stringify(st)}`);
      // Leaving the page: the browser asks (beforeunload), on a page of its own with one edit.
      const other = await newPage(ctx.context, ctx.base);
      try {
        await other.waitForFunction(() => window.facedit?.model, null, { timeout: 20000 });
        await loadDemo(other, 'talk-8s');
        await other.focus('#curves');
        await other.keyboard.press('ArrowUp');
        const asks = [];
        other.on('dialog', async (d) => { asks.push(d.type()); await d.dismiss(); });
        await other.close({ runBeforeUnload: true });
        for (let i = 0; i < 50 && asks.length === 0; i++) await sleep(100);
        check(asks.join() === 'beforeunload' && !other.isClosed(), `closing with an edit: dialogs ${asks}, closed ${other.isClosed()}`);
      } finally {
        await other.close();
      }
    },
  },
  {
    name: 'exported CSV: mouth closed on the selection, input elsewhere',
    fn: async (ctx) => {
      const { page, sel } = ctx;
      const out = await exportCSV(page, 'demo-edited.csv');
      const demo = generateDemo(DEMOS.find((d) => d.id === 'talk-30s'));
      const C = demo.names.length;
      const inRows = Array.from({ length: demo.frames.length / C }, (_, t) => Array.from(demo.frames.subarray(t * C, (t + 1) * C)));
      check(out.rows.length === inRows.length, `exported ${out.rows.length} frames, input has ${inRows.length}`);
      const lips = controlCurve(bundle, out.names, out.rows, 'lips_inner_vertical');
      const n = sel.end - sel.start;
      const closed = lips.slice(sel.start, sel.end).filter((v) => v < closure.mouth_threshold_cm).length;
      fidelity(closed >= 0.95 * n, `CSV: mouth closed on ${closed}/${n} frames (threshold ${closure.mouth_threshold_cm} cm)`);
      const far = new Set(farFrames(inRows.length, ctx.edits, reachAt(demo.fps)));
      const diff = differingFrames(demo.names, inRows, out.names, out.rows, 1e-6).filter((t) => far.has(t));
      check(far.size >= 100, `only ${far.size} far frames to compare`);
      check(diff.length === 0, `CSV: ${diff.length} far frames differ from the input, first ${diff.slice(0, 8)}`);
      // The edit is real: frames inside the selection differ from the input.
      const inside = differingFrames(demo.names, inRows, out.names, out.rows, 1e-6).filter((t) => t >= sel.start && t < sel.end);
      check(inside.length >= 0.9 * n, 'the selection is unchanged in the export');
      // JSON export: the same animation.
      const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 30000 }), page.click('#export-json')]);
      const file = path.join(ARTIFACTS, 'demo-edited.json');
      await dl.saveAs(file);
      const json = JSON.parse(fs.readFileSync(file, 'utf8'));
      check(json.frames.length === out.rows.length && json.names.length === out.names.length, 'JSON export has another shape');
      const jd = differingFrames(out.names, out.rows, json.names, json.frames, 1e-6);
      check(jd.length === 0, `JSON and CSV exports differ on ${jd.length} frames`);
      check(!(await page.evaluate(() => window.facedit.doc.unsaved())), 'edits still count as unexported after the export');
    },
  },
  {
    name: 'A/B toggle, play/pause with space, blendshape list',
    fn: async ({ page, sel }) => {
      await page.evaluate((f) => window.facedit.timeline.setCursor(f), Math.round((sel.start + sel.end) / 2));
      await page.click('#ab-a');
      await page.check('#ghost');
      await sleep(100);
      await shot(page, 'demo-ab-original.png'); // A, with the edited version outlined over it
      await page.uncheck('#ghost');
      check(await page.evaluate(() => window.facedit.ab) === 'A', 'A/B did not switch to A');
      await page.keyboard.press('b');
      check(await page.evaluate(() => window.facedit.ab) === 'B', 'b key did not switch back to B');
      await page.locator('#time').click();
      await page.keyboard.press(' ');
      await sleep(300);
      const playing = await page.evaluate(() => ({ playing: window.facedit.playing, cursor: window.facedit.timeline.cursor }));
      check(playing.playing, 'space did not start playback');
      await sleep(300);
      const later = await page.evaluate(() => window.facedit.timeline.cursor);
      check(later > playing.cursor, 'cursor does not advance while playing');
      await page.keyboard.press(' ');
      check(!(await page.evaluate(() => window.facedit.playing)), 'space did not pause');
      await sleep(400);
      // The selection's end edge can be dragged on the ruler.
      const edge = await page.evaluate(({ end }) => {
        const tl = window.facedit.timeline;
        const r = tl.canvas.getBoundingClientRect();
        return { x: r.left + tl.xOf(end), y: r.top + 10, x2: r.left + tl.xOf(end + 20) };
      }, sel);
      await drag(page, edge, { x: edge.x2, y: edge.y });
      const moved = await page.evaluate(() => window.facedit.timeline.selection);
      check(moved.start === sel.start && Math.abs(moved.end - (sel.end + 20)) <= 1, `edge drag gave ${JSON.stringify(moved)}`);
      await page.evaluate((s) => window.facedit.timeline.setSelection(s), sel);
      // Keyboard editing: up nudges the active control at the cursor, ctrl+z takes it back.
      await page.evaluate(() => window.facedit.timeline.setCursor(300));
      await page.focus('#curves');
      const k0 = await page.evaluate(() => { const { doc, timeline } = window.facedit; return doc.target[300 * doc.K + timeline.active]; });
      await page.keyboard.press('ArrowUp');
      const k1 = await page.evaluate(() => { const { doc, timeline } = window.facedit; return doc.target[300 * doc.K + timeline.active]; });
      check(Math.abs(k1 - k0 - 0.05) < 1e-5, `ArrowUp nudged by ${k1 - k0}`);
      await page.keyboard.press('Control+z');
      const k2 = await page.evaluate(() => { const { doc, timeline } = window.facedit; return doc.target[300 * doc.K + timeline.active]; });
      check(k2 === k0, 'ctrl+z did not take the nudge back');
      await idle(page);
      const names = await page.$$eval('#channels li span:nth-child(2)', (els) => els.map((e) => e.textContent));
      check(names.length > 0, 'the blendshape list shows no changed channel');
      check(names.some((n) => /jaw|mouth/i.test(n)), `changed channels: ${names}`);
    },
  },
  {
    name: "keys: after a click they are the editor's, a focused control keeps its own; Shift+arrows select; lock changes undo",
    fn: async ({ page, sel }) => {
      const st = () => page.evaluate(() => ({ undo: window.facedit.doc.undoStack.length, playing: window.facedit.playing,
        cursor: window.facedit.timeline.cursor, mode: document.getElementById('mode').value, sameSocket: window.facedit.session.ws === window.__ws,
        sel: window.facedit.timeline.selection, locks: window.facedit.doc.lockedRanges.length, tool: window.facedit.timeline.tool }));
      await page.evaluate((s) => { window.facedit.timeline.setSelection(s); window.__ws = window.facedit.session.ws; }, sel);
      const u0 = (await st()).undo;
      await page.click('button[data-preset="smile"]');
      await idle(page);
      check((await st()).undo === u0 + 1, 'Smile did not apply');
      await page.keyboard.press(' ');
      let s = await st();
      check(s.playing && s.undo === u0 + 1, `Space after a click on Smile: ${JSON.stringify(s)} (it applied Smile again)`);
      await page.keyboard.press(' ');
      check(!(await st()).playing, 'Space did not pause');
      // A button focused from the keyboard: Space presses it (Undo), it does not play.
      await page.focus('#undo');
      await page.keyboard.press(' ');
      await idle(page);
      s = await st();
      check(!s.playing && s.undo === u0, `Space on the focused Undo button: ${JSON.stringify(s)}`);
      await page.keyboard.press('Control+Shift+z');
      await idle(page);
      check((await st()).undo === u0 + 1, 'ctrl+shift+z on the Undo button did not redo');
      // Boxes, sliders, selects and radios keep their keys: nothing plays, moves or is nudged.
      await page.evaluate(() => window.facedit.timeline.setCursor(100));
      const c0 = await page.evaluate(() => ({ loop: document.getElementById('loop-sel').checked, width: document.getElementById('brush-width').value }));
      await page.focus('#loop-sel');
      await page.keyboard.press(' ');
      const loop = await page.evaluate(() => document.getElementById('loop-sel').checked);
      await page.keyboard.press(' ');
      await page.focus('#brush-width');
      await page.keyboard.press('ArrowRight');
      await page.keyboard.press('ArrowUp');
      const width = await page.evaluate(() => document.getElementById('brush-width').value);
      await page.focus('#op');
      await page.keyboard.press('ArrowDown');
      const op = await page.evaluate(() => ({ op: document.getElementById('op').value, focused: document.activeElement.id }));
      await page.focus('input[name="tool"][value="brush"]');
      await page.keyboard.press('ArrowDown');
      const tool = (await st()).tool;
      await page.keyboard.press('ArrowUp');
      s = await st();
      check(loop === !c0.loop && Number(width) === Number(c0.width) + 2 && op.op === 'offset' && op.focused === 'op' && tool === 'select' && s.tool === 'brush',
        `focused controls' own keys: loop ${loop}, width ${c0.width} → ${width}, op ${JSON.stringify(op)}, tool ${tool}/${s.tool}`);
      check(!s.playing && s.cursor === 100 && s.undo === u0 + 1 && s.sameSocket && s.mode === 'preserve', `the editor took a control's keys: ${JSON.stringify(s)}`);
      await page.selectOption('#op', 'set');
      await page.evaluate(() => { const el = document.getElementById('brush-width'); el.value = '20'; el.dispatchEvent(new Event('input')); });
      // The file input (first Tab stop): Space opens the file chooser, and its label shows the focus.
      await page.evaluate(() => { document.body.tabIndex = -1; document.body.focus(); document.body.removeAttribute('tabindex'); });
      await page.keyboard.press('Tab');
      const ring = await page.evaluate(() => ({ focused: document.activeElement.id, outline: getComputedStyle(document.querySelector('label[for="file-input"]')).outlineStyle }));
      check(ring.focused === 'file-input' && ring.outline === 'solid', `the first Tab stop: ${JSON.stringify(ring)}`);
      const [chooser] = await Promise.all([page.waitForEvent('filechooser', { timeout: 5000 }).catch(() => null), page.keyboard.press(' ')]);
      check(chooser !== null && !(await st()).playing, 'Space on the focused file input did not open the chooser');
      // On the timeline: Shift+→ selects frames from the cursor, PageDown moves 10 frames; a
      // preset then reaches the selection from the keyboard.
      await page.evaluate(() => window.facedit.timeline.setCursor(100));
      await page.focus('#curves');
      for (let i = 0; i < 4; i++) await page.keyboard.press('Shift+ArrowRight');
      s = await st();
      check(s.sel?.start === 100 && s.sel.end === 105 && s.cursor === 104, `Shift+→ ×4 from 100: ${JSON.stringify(s)}`);
      await page.keyboard.press('Shift+ArrowLeft');
      s = await st();
      const info = await page.textContent('#selection-info');
      check(s.sel.start === 100 && s.sel.end === 104 && /Frames 100–103/.test(info), `Shift+←: ${JSON.stringify(s.sel)}, ${info}`);
      await page.keyboard.press('PageDown');
      check((await st()).cursor === 113, 'PageDown did not move 10 frames');
      // Lock selection and Clear locks are undo steps, like an edit.
      await page.click('#lock-range');
      s = await st();
      check(s.locks === 1 && s.undo === u0 + 2, `Lock selection: ${JSON.stringify(s)}`);
      await page.click('#clear-locks');
      check((await st()).locks === 0, 'Clear locks left a lock');
      await page.keyboard.press('Control+z');
      check((await st()).locks === 1, 'ctrl+z did not bring the cleared lock back');
      await page.keyboard.press('Control+z');
      s = await st();
      check(s.locks === 0 && s.undo === u0 + 1, `ctrl+z after Lock selection: ${JSON.stringify(s)} (the smile must stay)`);
      await page.keyboard.press('Control+z');
      await idle(page);
      check((await st()).undo === u0, 'ctrl+z did not take the smile back');
      await page.evaluate((s) => window.facedit.timeline.setSelection(s), sel);
    },
  },
  {
    name: 'number fields: an empty or out-of-range one warns and changes nothing',
    fn: async ({ page, sel }) => {
      await page.evaluate((s) => window.facedit.timeline.setSelection(s), sel);
      const u0 = await page.evaluate(() => window.facedit.doc.undoStack.length);
      const target0 = await curve(page, 'lips_inner_vertical', 'target');
      for (const [field, value, button, re] of [
        ['#op-value', '', '#apply-op', /Enter a number for the operation/],
        ['#open-value', '', 'button[data-preset="open_mouth"]', /Enter a number for open to \(cm\)/],
        ['#open-value', '-1', 'button[data-preset="open_mouth"]', /Open to \(cm\) must be at least 0/],
        ['#amount', '', 'button[data-preset="smile"]', /Enter a number for the amount \(cm\)/],
        ['#ramp', '-5', '#apply-op', /The ease \(frames\) must be between 0 and 120/],
        ['#ramp', '', 'button[data-preset="close_mouth"]', /Enter a number for the ease/],
      ]) {
        await page.evaluate(() => document.querySelectorAll('.msg').forEach((m) => m.remove()));
        const old = await page.inputValue(field);
        await page.fill(field, value);
        await page.click(button);
        await page.waitForFunction((src) => [...document.querySelectorAll('.msg.warn')].some((m) => new RegExp(src).test(m.textContent)), re.source, { timeout: 3000 })
          .catch(async () => { throw new Error(`${field} = '${value}', ${button}: messages ${await page.$$eval('.msg', (ms) => ms.map((m) => m.textContent))}`); });
        await page.fill(field, old);
      }
      const target = await curve(page, 'lips_inner_vertical', 'target');
      const u = await page.evaluate(() => window.facedit.doc.undoStack.length);
      check(u === u0 && target.every((v, t) => v === target0[t]), `an invalid field changed the curve (undo ${u0} → ${u})`);
      await page.evaluate(() => document.querySelectorAll('.msg').forEach((m) => m.remove())); // the next test waits for a warning of its own
    },
  },
  {
    name: 'blendshape list: a row stays where it is when locked, and in place while playing',
    fn: async ({ page, sel }) => {
      await page.evaluate((s) => window.facedit.timeline.setCursor(Math.round((s.start + s.end) / 2)), sel);
      await page.check('#changed-only');
      await sleep(400);
      const rows = () => page.$$eval('#channels li', (ls) => ls.map((l) => ({ name: l.children[1].textContent, locked: l.children[0].checked })));
      const before = await rows();
      check(before.length > 3, `only ${before.length} changed rows`);
      const box = page.locator('#channels li').first().locator('input');
      await box.click();
      await sleep(600);
      let after = await rows();
      check(after[0].name === before[0].name && after[0].locked && after.length === before.length, `after locking ${before[0].name}: ${JSON.stringify(after.slice(0, 3))}`);
      await box.click();
      await sleep(600);
      after = await rows();
      const locked = await page.evaluate(() => window.facedit.doc.lockedChannels.size);
      check(after[0].name === before[0].name && !after[0].locked && locked === 0, `a second click on the same place: ${JSON.stringify(after.slice(0, 3))}, ${locked} locked`);
      // Playing: the rows are the same elements all along (a click lands where it was aimed).
      await page.evaluate(() => { [...document.querySelectorAll('#channels li')].forEach((l, i) => { l.__mark = i + 1; }); });
      await page.evaluate(() => document.getElementById('play').click());
      await sleep(1200);
      const kept = await page.evaluate(() => [...document.querySelectorAll('#channels li')].every((l, i) => l.__mark === i + 1));
      await page.evaluate(() => document.getElementById('play').click());
      check(kept, 'the list was rebuilt during playback');
    },
  },
  {
    name: 'lost connection: reconnects, re-opens and re-applies the edits',
    skip: process.env.BASE_URL ? 'needs the service started by the test' : null,
    fn: async (ctx) => {
      const { page, sel, service } = ctx;
      await service.stop();
      await page.waitForFunction(() => document.getElementById('conn').dataset.state === 'lost', null, { timeout: 20000 });
      const msg = await page.waitForSelector('.msg.warn', { timeout: 5000 });
      check(/Lost the connection/.test(await msg.textContent()), 'no lost-connection message');
      await shot(page, 'reconnect-lost.png', { keepMessages: true });
      // It comes back with another model (a rolling update): the editor says so.
      const original = service.bundle;
      service.bundle = relabelledBundle();
      try {
        await service.start();
      } finally {
        fs.rmSync(service.bundle, { recursive: true, force: true }); // loaded by now, or never
        service.bundle = original;
      }
      await page.waitForFunction(() => document.getElementById('conn').dataset.state === 'open', null, { timeout: 30000 });
      await page.waitForFunction(() => [...document.querySelectorAll('.msg.warn')].some((m) => /another model/.test(m.textContent)), null, { timeout: 5000 });
      await idle(page);
      const out = await exportCSV(page, 'demo-after-reconnect.csv');
      const lips = controlCurve(bundle, out.names, out.rows, 'lips_inner_vertical');
      const closed = lips.slice(sel.start, sel.end).filter((v) => v < closure.mouth_threshold_cm).length;
      fidelity(closed >= 0.95 * (sel.end - sel.start), `after reconnect: closed on ${closed} frames`);
    },
  },
  {
    name: 'a locked range keeps its weights; insert blink closes the lids',
    fn: async (ctx) => {
      const { page } = ctx;
      // Lock [200, 230), then smile over [180, 260) (away from the earlier edits): the lock holds.
      const lock = await selectRange(page, 200, 230);
      await page.click('#lock-range');
      const sel = await selectRange(page, 180, 260);
      await page.click('button[data-preset="smile"]');
      await idle(page);
      const res = await page.evaluate(({ lock, sel }) => {
        const { doc } = window.facedit;
        const k = doc.ids.indexOf('lip_corner_left');
        let lockedMoved = 0, freeMoved = 0;
        for (let t = lock.start; t < lock.end; t++) {
          for (let c = 0; c < doc.C; c++) if (doc.weights[t * doc.C + c] !== doc.anim.frames[t * doc.C + c]) { lockedMoved++; break; }
        }
        for (let t = sel.start; t < lock.start; t++) if (doc.target[t * doc.K + k] !== doc.original[t * doc.K + k]) freeMoved++;
        const targetLocked = Array.from({ length: lock.end - lock.start }, (_, i) => doc.target[(lock.start + i) * doc.K + k] === doc.original[(lock.start + i) * doc.K + k]).every(Boolean);
        return { lockedMoved, freeMoved, targetLocked };
      }, { lock, sel });
      await shot(page, 'demo-locked-range.png');
      check(res.targetLocked, 'the requested curve moved inside the locked range');
      check(res.lockedMoved === 0, `${res.lockedMoved} locked frames changed weights`);
      check(res.freeMoved > 10, 'the smile did not apply outside the lock');
      await page.click('#clear-locks');
      await idle(page);
      // Cleared in the service too (the page sends `locks: []`): the smile's reach moves the
      // frames that were locked.
      const freed = await page.evaluate(({ lock }) => {
        const { doc } = window.facedit;
        let moved = 0;
        for (let t = lock.start; t < lock.end; t++) if (doc.weights.subarray(t * doc.C, (t + 1) * doc.C).some((w, c) => w !== doc.anim.frames[t * doc.C + c])) moved++;
        return moved;
      }, { lock });
      check(freed > 0, 'the cleared lock still holds its frames');
      // Insert a blink where the eyes are open.
      const lids = await curve(page, 'eyelid_left', 'original');
      const T = lids.length;
      let at = -1;
      for (let s = Math.floor(T * 0.85); s + 20 < T; s++) if (lids.slice(s, s + 20).every((v) => v > 0.5)) { at = s; break; }
      check(at > 0, 'no open-eye stretch to blink in');
      await selectRange(page, at, at + 20);
      await page.click('button[data-preset="insert_blink"]');
      await idle(page);
      const lid = (await curve(page, 'eyelid_left', 'measured')).slice(at, at + 20);
      // The bundle's blink target lies below its own closure threshold (export guarantees it), so
      // an inserted blink must close the lid by the bundle's definition.
      const bound = closure.eyelid_threshold_cm;
      fidelity(Math.min(...lid) < bound, `the lid only closed to ${Math.min(...lid).toFixed(3)} cm`);
    },
  },
  {
    name: 'mode switch: regenerate and back to preserve re-open the session and replay the edits',
    fn: async (ctx) => {
      const { page, sel } = ctx;
      const waitMode = async (mode) => {
        await page.waitForFunction((m) => [...document.querySelectorAll('.msg.info')].some((e) => e.textContent.startsWith(`Mode ${m}`))
          && window.facedit.session.state === 'open', mode, { timeout: 30000 });
        await idle(page);
      };
      await page.selectOption('#mode', 'regenerate');
      await waitMode('regenerate');
      const lips = await curve(page, 'lips_inner_vertical', 'measured');
      const closed = lips.slice(sel.start, sel.end).filter((v) => v < closure.mouth_threshold_cm).length;
      fidelity(closed >= 0.95 * (sel.end - sel.start), `regenerate: closed on ${closed} frames`);
      await page.selectOption('#mode', 'preserve');
      await waitMode('preserve');
      // Back in preserve mode nothing far from the edits differs from the input, in the page.
      const edits = await page.evaluate(() => {
        const { doc } = window.facedit;
        const out = [];
        for (let k = 0; k < doc.K; k++) {
          let s = -1;
          for (let t = 0; t <= doc.T; t++) {
            const d = t < doc.T && doc.target[t * doc.K + k] !== doc.original[t * doc.K + k];
            if (d && s < 0) s = t;
            if (!d && s >= 0) { out.push([s, t]); s = -1; }
          }
        }
        return out;
      });
      const fps = await page.evaluate(() => window.facedit.doc.anim.fps);
      const T = await page.evaluate(() => window.facedit.doc.T);
      const far = new Set(farFrames(T, edits, reachAt(fps)));
      const changed = (await pageChangedFrames(page)).filter((t) => far.has(t));
      check(changed.length === 0, `after the mode round trip ${changed.length} far frames differ, first ${changed.slice(0, 8)}`);
    },
  },
  {
    name: 'a take opening while the open one is edited: shown until it opens, asks again, can be cancelled; exports and the mode stay right',
    fn: async (ctx) => {
      const page = await newPage(ctx.context, ctx.base);
      const asked = [];
      let answer = 'accept';
      page.on('dialog', async (d) => { asked.push(d.message()); await (answer === 'accept' ? d.accept() : d.dismiss()); });
      const downloads = [];
      page.on('download', (d) => downloads.push(d.suggestedFilename()));
      try {
        await page.waitForFunction(() => window.facedit?.model, null, { timeout: 20000 });
        const gate = await wsGate(page);
        const [A, B] = ['talk-8s', 'talk-30s'].map((id) => DEMOS.find((d) => d.id === id));
        const TA = A.seconds * A.fps;
        const st = () => page.evaluate(() => {
          const { facedit: a } = window, note = document.getElementById('pending-open');
          return { name: a.name, pending: a.pending?.name ?? null, undo: a.doc?.undoStack.length, unsaved: a.doc?.unsaved(), session: a.session?.state,
            mode: a.session?.openMsg?.options.mode, select: document.getElementById('mode').value, note: note.hidden ? null : note.textContent.trim() };
        });
        const choose = async (demo) => {
          await page.selectOption('#demo-select', demo.id);
          await page.click('#demo-load');
          await page.waitForFunction((n) => window.facedit.pending?.name === n, `demo: ${demo.label}`, { timeout: 5000 });
        };
        const settled = () => page.waitForFunction(() => !window.facedit.pending && window.facedit.session?.state === 'open', null, { timeout: 30000 });
        const nudge = async (f) => {
          await page.evaluate((f) => window.facedit.timeline.setCursor(f), f);
          await page.focus('#curves');
          await page.keyboard.press('ArrowUp');
        };
        // With no take open, the mode changed while the first one opens: it runs that mode.
        gate.holdOpen = () => true;
        await choose(A);
        await page.selectOption('#mode', 'regenerate');
        gate.holdOpen = () => false;
        gate.release('open');
        await settled();
        let s = await st();
        check(s.name === `demo: ${A.label}` && s.mode === 'regenerate' && s.select === 'regenerate', `first take, mode changed while it opened: ${JSON.stringify(s)}`);
        // A exported, B chosen (nothing to ask), A edited while B opens: B is shown opening until
        // it opens, then the user is asked again; declined, A stays with its edit.
        await nudge(100);
        await idle(page);
        await Promise.all([page.waitForEvent('download', { timeout: 30000 }), page.click('#export-csv')]);
        gate.holdOpen = (m) => m.animation.frames.length !== TA;
        await choose(B);
        await sleep(3000); // longer than any toast of "Opening …" would stay
        await nudge(200);
        await idle(page);
        // The mode changed while B opens: A re-opens in it, and so does B.
        await page.selectOption('#mode', 'preserve');
        await page.waitForFunction(() => window.facedit.session.openMsg.options.mode === 'preserve' && window.facedit.session.state === 'open', null, { timeout: 30000 });
        await idle(page);
        s = await st();
        check(asked.length === 0 && s.pending === `demo: ${B.label}` && s.note?.includes(`Opening demo: ${B.label}`) && s.unsaved, `while B opens: ${JSON.stringify(s)}, asked ${asked}`);
        const pendingMode = await page.evaluate(() => window.facedit.pending.session.openMsg.options.mode);
        check(pendingMode === 'preserve', `the take opening keeps mode ${pendingMode} after the change to preserve`);
        answer = 'dismiss';
        gate.release('open');
        await page.waitForFunction(() => !window.facedit.pending, null, { timeout: 30000 });
        answer = 'accept';
        s = await st();
        check(asked.length === 1 && /not exported, made while/.test(asked[0]), `questions when B was ready: ${JSON.stringify(asked)}`);
        check(s.name === `demo: ${A.label}` && s.undo === 2 && s.unsaved && s.session === 'open' && s.note === null, `declined, yet: ${JSON.stringify(s)}`);
        // B chosen again (asked, accepted), Export of A clicked while B opens and answered after it
        // opened: the export fails with a message, it does not vanish nor export B as A.
        await choose(B);
        check(asked.length === 2, `choosing B with A unexported: ${asked.length - 1} questions`);
        gate.holdAnswer = (text) => text.includes('"type":"exported"');
        await page.click('#export-csv');
        await page.waitForFunction(() => window.facedit.session.exports.size === 1, null, { timeout: 10000 });
        gate.release('open');
        await settled();
        await errorShown(page, new RegExp(`Export of demo: ${A.label} failed: cancelled, demo: ${B.label} opened in its place`), 5000);
        gate.holdAnswer = () => false;
        gate.release('answer');
        s = await st();
        check(asked.length === 2 && s.name === `demo: ${B.label}` && s.mode === 'preserve', `after B opened: ${JSON.stringify(s)}, asked ${asked.length}`);
        // B edited and exported; A chosen; B edited, its edit unanswered when Export is clicked and
        // A opens (asked, accepted): the export fails rather than export A under B's name.
        await nudge(300);
        await idle(page);
        await Promise.all([page.waitForEvent('download', { timeout: 30000 }), page.click('#export-csv')]);
        const n0 = downloads.length;
        gate.holdOpen = (m) => m.animation.frames.length === TA;
        await choose(A);
        gate.holdAnswer = (text) => text.includes('"type":"done"');
        await nudge(400);
        await page.waitForFunction(() => window.facedit.session.inFlight !== null, null, { timeout: 10000 });
        await page.click('#export-csv');
        await sleep(200);
        gate.holdOpen = () => false;
        gate.release('open'); // A's open (B's done stays held)
        await settled();
        await errorShown(page, new RegExp(`Export of demo: ${B.label} failed: cancelled, demo: ${A.label} opened in its place`), 5000);
        gate.holdAnswer = () => false;
        gate.release('answer');
        await sleep(500);
        check(asked.length === 3 && downloads.length === n0, `edits while A opened: ${asked.length - 2} questions, downloads ${downloads.slice(n0)}`);
        // Cancel: the take being opened goes, the open one stays.
        gate.holdOpen = () => true;
        await choose(B);
        await page.click('#pending-cancel');
        s = await st();
        check(s.pending === null && s.note === null && s.name === `demo: ${A.label}` && s.session === 'open', `after Cancel: ${JSON.stringify(s)}`);
        gate.holdOpen = () => false;
        gate.release('open');
        await sleep(300);
        check((await st()).name === `demo: ${A.label}`, 'a cancelled take opened anyway');
        check(page.errors.length === 0, `page errors: ${page.errors}`);
      } finally {
        await page.close();
      }
    },
  },
  {
    name: 'service down: the pill counts down to the next try, and Export saves the page\'s copy',
    fn: async (ctx) => {
      const page = await newPage(ctx.context, ctx.base);
      try {
        await page.waitForFunction(() => window.facedit?.model, null, { timeout: 20000 });
        // The session sockets through the test: while `down`, each new one is closed at once.
        let down = false;
        await page.routeWebSocket(/\/v1\/session/, (ws) => {
          if (down) ws.close({ code: 1011, reason: 'down' });
          else ws.connectToServer();
        });
        await loadDemo(page, 'talk-8s');
        const from = await lanePoint(page, 'lips_inner_vertical', 120);
        await drag(page, from, { x: from.x, y: from.y - 25 });
        await idle(page);
        down = true;
        await page.evaluate(() => window.facedit.session.ws.close());
        // The waits grow to 4 s and more: the number shown goes down while one runs.
        const pill = await page.waitForFunction(() => {
          const m = /retrying in (\d+) s/.exec(document.getElementById('conn').textContent);
          return m && Number(m[1]) >= 4 ? Number(m[1]) : false;
        }, null, { timeout: 30000 });
        const first = await pill.jsonValue();
        await sleep(1100);
        const later = Number(/retrying in (\d+) s/.exec(await page.textContent('#conn'))?.[1]);
        check(later < first, `the pill stays at ${first} s (then ${later} s)`);
        check(!(await page.isDisabled('#export-csv')), 'Export is disabled while the service is down');
        const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 10000 }), page.click('#export-csv')]);
        const file = path.join(ARTIFACTS, 'demo-saved-while-down.csv');
        await dl.saveAs(file);
        const out = readCSV(fs.readFileSync(file, 'utf8'));
        const weights = await page.evaluate(() => { const { doc } = window.facedit; return Array.from(doc.weights.subarray(120 * doc.C, 121 * doc.C)); });
        check(out.rows.length === 480 && out.rows[120].every((v, c) => Math.abs(v - weights[c]) < 1e-6), `the saved file is not the page's copy (${out.rows.length} rows)`);
        const said = await page.$$eval('.msg.warn', (ms) => ms.map((m) => m.textContent));
        check(said.some((m) => /service is unreachable: saved demo-Talking_8_s_at_60_fps-edited\.csv from the page's copy/.test(m)), `messages: ${said}`);
        check(await page.evaluate(() => window.facedit.doc.unsaved()), 'the local copy counts as an export');
      } finally {
        await page.close();
      }
    },
  },
  {
    name: 'a take without some regions: their lanes and presets are not offered; a refused edit (live, after a mode change, after a reconnect) keeps the others and says so',
    fn: async (ctx) => {
      const page = await newPage(ctx.context, ctx.base);
      try {
        await page.waitForFunction(() => window.facedit?.model, null, { timeout: 20000 });
        // The demo with its mouth, jaw, cheek and tongue channels only (no eyes, no brows), as an
        // audio-driven generator writes takes.
        const demo = generateDemo(DEMOS.find((d) => d.id === 'talk-8s'));
        const keep = demo.names.map((n, i) => i).filter((i) => /^(jaw|mouth|cheek|tongue)/i.test(demo.names[i]));
        const C = demo.names.length, T = demo.frames.length / C;
        const frames = new Float32Array(T * keep.length);
        for (let t = 0; t < T; t++) keep.forEach((c, j) => { frames[t * keep.length + j] = demo.frames[t * C + c]; });
        const part = { ...demo, names: keep.map((i) => demo.names[i]), frames };
        const text = toCSV(part);
        await openTake(page, { name: 'mouth-only.csv', mimeType: 'text/csv', buffer: Buffer.from(text) });
        const offered = await page.evaluate(() => ({
          lanes: window.facedit.timeline.lanes.map((l) => window.facedit.doc.ids[l.k]),
          presets: Object.fromEntries([...document.querySelectorAll('[data-preset]')].map((b) => [b.dataset.preset, b.disabled ? b.title : 'enabled'])),
          info: [...document.querySelectorAll('.msg.info')].map((m) => m.textContent).join(' | '),
        }));
        check(offered.lanes.length === 6 && offered.lanes.every((id) => /lip/.test(id)), `lanes offered: ${offered.lanes}`);
        check(/eyelids channels/.test(offered.presets.insert_blink) && /upper_face channels/.test(offered.presets.raise_brows)
          && offered.presets.smile === 'enabled' && offered.presets.close_mouth === 'enabled', `presets: ${JSON.stringify(offered.presets)}`);
        check(/no channels of the .*eyelids/.test(offered.info), `no note on the regions left out: ${offered.info}`);
        // A lip edit the service accepts.
        const from = await lanePoint(page, 'lip_corner_left', 100);
        await drag(page, from, { x: from.x, y: from.y - 30 });
        await idle(page);
        // A page that did not know (a service without `regions` in GET /v1/model): an eyelid
        // edit goes in one message with a lip one. The service refuses that message; the lip edit
        // goes again and stays, the eyelid one is taken back and named.
        const sneak = (f, alsoLip) => page.evaluate(({ f, alsoLip }) => {
          const { doc, session } = window.facedit;
          doc.unwritable.delete('eyelid_left');
          const k = doc.ids.indexOf('eyelid_left');
          const before = doc.snapshot(k, f, f + 20);
          doc.write(k, f, new Float32Array(20).fill(0.05));
          const changes = [{ k, start: f, before }];
          if (alsoLip) {
            const r = doc.ids.indexOf('lip_corner_right');
            const b = doc.snapshot(r, f, f + 20);
            doc.write(r, f, Array.from(b, (v) => v + 0.5));
            changes.push({ k: r, start: f, before: b });
          }
          doc.commit(changes, 'test');
          if (alsoLip) session.flush();
          else doc.dirty.clear(); // not sent: only a replay carries it
        }, { f, alsoLip });
        const lipsMoved = (id, f) => page.evaluate(({ id, f }) => {
          const { doc } = window.facedit;
          const k = doc.ids.indexOf(id);
          let w = 0;
          for (let t = f - 20; t < f + 20; t++) for (let c = 0; c < doc.C; c++) w = Math.max(w, Math.abs(doc.weights[t * doc.C + c] - doc.anim.frames[t * doc.C + c]));
          return { weights: w, target: doc.target[f * doc.K + k] - doc.original[f * doc.K + k],
            lid: doc.target[(f + 5) * doc.K + doc.ids.indexOf('eyelid_left')] === doc.original[(f + 5) * doc.K + doc.ids.indexOf('eyelid_left')],
            lidOffered: !doc.unwritable.has('eyelid_left') };
        }, { id, f });
        await sneak(200, true);
        await errorShown(page, /refused the edit of eyelid_left \(frames 200–219\): the animation has none of the eyelids channels.*taken back; your other edits stay/);
        await idle(page);
        let st = await lipsMoved('lip_corner_right', 210);
        check(st.weights > 1e-3 && st.target > 0.4 && st.lid && !st.lidOffered, `the lip edit sent with the refused one: ${JSON.stringify(st)}`);
        // A replay (mode change, then a lost connection) that carries a refused edit: the other
        // edits are in the new session, and the page names what was refused instead of "re-applied".
        const exported = async (file) => {
          const out = await exportCSV(page, file);
          const rows = Array.from({ length: T }, (_, t) => Array.from(frames.subarray(t * keep.length, (t + 1) * keep.length)));
          return new Set(differingFrames(part.names, rows, out.names, out.rows, 1e-6));
        };
        for (const [how, re, f] of [
          ['mode', /^Mode regenerate: session re-opened, but the service refused the edit of eyelid_left \(frames 300–319\).*Your other edits are re-applied/, 300],
          ['reconnect', /^Reconnected: session re-opened, but the service refused the edit of eyelid_left \(frames 150–169\).*Your other edits are re-applied/, 150],
        ]) {
          await page.evaluate(() => document.querySelectorAll('.msg').forEach((m) => m.remove()));
          await sneak(f, false);
          if (how === 'mode') await page.selectOption('#mode', 'regenerate');
          else await page.evaluate(() => window.facedit.session.ws.close());
          await errorShown(page, re, 30000);
          await idle(page);
          const said = await page.$$eval('.msg', (ms) => ms.map((m) => m.textContent));
          check(!said.some((m) => /and edits re-applied/.test(m)), `${how}: the page claims success: ${said}`);
          const changed = await exported(`mouth-only-after-${how}.csv`);
          check(changed.has(100) && changed.has(210), `${how}: the lip edits are not in the export (changed frames ${[...changed].slice(0, 10)}…)`);
          st = await lipsMoved('lip_corner_left', 100);
          check(st.lid && !st.lidOffered, `${how}: the refused eyelid edit: ${JSON.stringify(st)}`);
        }
        check(page.errors.length === 0, `page errors: ${page.errors}`);
      } finally {
        await page.close();
      }
    },
  },
  {
    name: 'real take from ../shared/data: close the mouth, export',
    skip: fs.existsSync(REAL_TAKE) ? null : `${REAL_TAKE} not found`,
    fn: async (ctx) => {
      const { page } = ctx;
      await page.setInputFiles('#file-input', REAL_TAKE);
      await page.waitForFunction((n) => window.facedit.name === n && window.facedit.doc?.anim.names && window.facedit.session?.state === 'open' && !window.facedit.pending,
        path.basename(REAL_TAKE), { timeout: 60000 });
      const input = readCSV(fs.readFileSync(REAL_TAKE, 'utf8'));
      const T = await page.evaluate(() => window.facedit.doc.T);
      check(T === input.rows.length, `page has ${T} frames, file ${input.rows.length}`);
      const lips = await curve(page, 'lips_inner_vertical', 'original');
      const fps = await page.evaluate(() => window.facedit.doc.anim.fps);
      const len = Math.round(fps * 1.2);
      const want = openestWindow(lips, len, Math.floor(T * 0.3), Math.floor(T * 0.7));
      const sel = await selectRange(page, want.start, want.end);
      await page.click('button[data-preset="close_mouth"]');
      await idle(page);
      await page.evaluate(({ start: s, end: e }) => {
        const tl = window.facedit.timeline;
        tl.view = { start: Math.max(0, s - 4 * (e - s)), end: Math.min(tl.doc.T, e + 4 * (e - s)) };
        tl.emitView();
        tl.setCursor(Math.round((s + e) / 2));
      }, sel);
      await sleep(400);
      await shot(page, 'real-take-after-close-mouth.png');
      const out = await exportCSV(page, 'real-take-edited.csv');
      check(out.rows.length === input.rows.length, 'frame count changed');
      if (input.timecodes && out.timecodes) check(out.timecodes.join() === input.timecodes.join(), 'timecodes changed');
      const n = sel.end - sel.start;
      const outLips = controlCurve(bundle, out.names, out.rows, 'lips_inner_vertical');
      const closed = outLips.slice(sel.start, sel.end).filter((v) => v < closure.mouth_threshold_cm).length;
      fidelity(closed >= 0.95 * n, `real take CSV: closed on ${closed}/${n} frames`);
      const ramp = await page.evaluate(() => Number(document.getElementById('ramp').value));
      const far = new Set(farFrames(T, [[sel.start - ramp, sel.end + ramp]], reachAt(fps)));
      const diff = differingFrames(input.names, input.rows, out.names, out.rows, 1e-6).filter((t) => far.has(t));
      check(diff.length === 0, `real take: ${diff.length} far frames differ, first ${diff.slice(0, 8)}`);
    },
  },
  {
    name: "lost tracking rows (S88-001, apfel): the export keeps them, without edits it is the file; the take's timing is kept",
    skip: LOST_TAKES.every((f) => fs.existsSync(f)) ? null : `${LOST_TAKES.join(', ')} not found`,
    fn: async ({ page }) => {
      for (const file of LOST_TAKES) {
        await openTake(page, file);
        const text = fs.readFileSync(file, 'utf8');
        const out = await exportText(page, `noedit-${path.basename(file)}`);
        check(out === text, `${path.basename(file)}: the export without edits is not the file (${out.split('\n').length} lines, the file ${text.split('\n').length})`);
      }
      // S88-001 with an edit: every row, the lost ones where they were and as they were.
      const file = LOST_TAKES[0];
      await openTake(page, file);
      await selectRange(page, 200, 230);
      await page.click('button[data-preset="close_mouth"]');
      await idle(page);
      const inLines = fs.readFileSync(file, 'utf8').split('\n');
      const outLines = (await exportText(page, 'edited-S88-001.csv')).split('\n');
      const lost = inLines.map((l, i) => [l, i]).filter(([l]) => /^[^,]+,0\r?$/.test(l));
      check(outLines.length === inLines.length, `exported ${outLines.length} lines, the file has ${inLines.length}`);
      check(lost.length === 277 && lost.every(([l, i]) => outLines[i] === l), 'lost rows not kept where they were');
      check(outLines.some((l, i) => l !== inLines[i]), 'the edit is not in the export');
      // Timing: the title's duration is the timecodes' span, the timeline shows the gaps.
      const tcs = inLines.slice(1).filter((l) => l.trim()).map((l) => l.split(',')[0]);
      const rate = Math.max(...tcs.map((t) => Math.floor(Number(t.split(':')[3])))) + 1;
      const st = await page.evaluate(() => ({ title: document.getElementById('take-name').textContent, fps: window.facedit.doc.anim.fps,
        gaps: window.facedit.timeline.gaps, ticks: window.facedit.timeline.rulerTicks() }));
      const span = tcSeconds(tcs.at(-1), rate) - tcSeconds(tcs[0], rate) + 1 / st.fps;
      check(st.title.includes(`(${span.toFixed(1)} s)`), `title ${st.title}, the take lasts ${span.toFixed(1)} s`);
      const gapSecs = st.gaps.reduce((a, g) => a + g.seconds - 1 / st.fps, 0);
      // At least the lost rows' time (the take drops a few more frames without writing rows for them).
      check(gapSecs > 277 / st.fps - 0.05 && gapSecs < 277 / st.fps + 0.5, `the timeline's gaps add up to ${gapSecs.toFixed(2)} s, the lost rows to ${(277 / st.fps).toFixed(2)} s`);
      // The ruler reads the take's clock: each label is the time its frame has by the timecodes.
      const secs = (label) => (label.endsWith(' s') ? Number(label.slice(0, -2)) : label.split(':').reduce((a, x) => 60 * a + Number(x), 0));
      const rows = inLines.slice(1).filter((l) => l.trim() && !/^[^,]+,0\r?$/.test(l)).map((l) => tcSeconds(l.split(',')[0], rate));
      const clock = (f) => {
        const i = Math.min(rows.length - 2, Math.floor(f));
        return rows[i] - rows[0] + (f - i) * (rows[i + 1] - rows[i]);
      };
      const off = st.ticks.filter(({ f, label }) => Math.abs(clock(f) - secs(label)) > 0.05);
      check(st.ticks.length >= 4 && st.ticks.at(-1).f > 1000 && off.length === 0, `ruler labels off the take's clock: ${JSON.stringify(off)}`);
      await shot(page, 'lost-rows-S88-001.png');
    },
  },
  {
    name: 'a brush stroke next to a tracking gap (S88-001) leaves the frames across the gap as they were',
    skip: LOST_TAKES.every((f) => fs.existsSync(f)) ? null : `${LOST_TAKES.join(', ')} not found`,
    fn: async ({ page }) => {
      // S88-001 is open (the test before): frame 382 comes 4.4 s after frame 381.
      const gap = await page.evaluate(() => window.facedit.timeline.gaps.find((g) => g.seconds > 4));
      const f = gap.frame - 2;
      await page.evaluate((f) => {
        const tl = window.facedit.timeline;
        tl.view = { start: f - 50, end: f + 50 };
        tl.emitView();
      }, f);
      const orig = await curve(page, 'lips_inner_vertical', 'original');
      const from = await lanePoint(page, 'lips_inner_vertical', f);
      await drag(page, from, { x: from.x, y: from.y - 20 });
      await idle(page);
      const target = await curve(page, 'lips_inner_vertical', 'target');
      const width = await page.evaluate(() => Number(document.getElementById('brush-width').value));
      const changed = (a, b) => Array.from({ length: b - a }, (_, i) => a + i).filter((t) => target[t] !== orig[t]);
      check(width > 2 && changed(f - 1, f + 2).length === 3, `the stroke changed ${changed(f - 1, f + 2)} of frames ${f - 1}–${f + 1}`);
      check(changed(gap.frame, gap.frame + width + 1).length === 0, `the stroke reached across the gap to frames ${changed(gap.frame, gap.frame + width + 1)}`);
      await page.keyboard.press('Control+z');
      await idle(page);
    },
  },
  {
    name: "playback across a tracking gap (S88-001) runs on the take's clock: the frame before the gap stays until the next one is due",
    skip: LOST_TAKES.every((f) => fs.existsSync(f)) ? null : `${LOST_TAKES.join(', ')} not found`,
    fn: async ({ page }) => {
      const { gap, times } = await page.evaluate(() => ({ gap: window.facedit.timeline.gaps.find((g) => g.seconds > 4), times: Array.from(window.facedit.doc.anim.times) }));
      const from = gap.frame - 6, last = gap.frame - 1;
      const samples = await page.evaluate(playFrom, { from, seconds: times[gap.frame] - times[from] + 0.6 });
      // The take's clock (its timecodes) at each sample.
      const clock = (s) => times[from] + s;
      const inGap = samples.filter(({ s }) => clock(s) > times[last] + 0.1 && clock(s) < times[gap.frame] - 0.1);
      const past = samples.filter(({ s }) => clock(s) > times[gap.frame] + 0.1);
      check(inGap.length > 20 && past.length > 3, `${samples.length} samples, ${inGap.length} in the gap`);
      const moved = inGap.filter((x) => x.cursor !== last || x.face !== last);
      check(moved.length === 0, `during the gap the cursor and the face left frame ${last}: ${JSON.stringify(moved.slice(0, 4))}`);
      check(past.every((x) => x.cursor >= gap.frame), `the cursor did not reach frame ${gap.frame} when it was due: ${JSON.stringify(past.slice(0, 2))}`);
      // The cursor is drawn where the face is: on a whole frame, the one shown.
      const apart = samples.filter((x) => x.face !== null && x.cursor !== x.face);
      check(apart.length === 0, `cursor and face apart: ${JSON.stringify(apart.slice(0, 4))}`);
    },
  },
  {
    name: '10-minute 60 fps take stays responsive',
    fn: async (ctx) => {
      const { page } = ctx;
      const t0 = Date.now();
      await loadDemo(page, 'long-10min');
      const openMs = Date.now() - t0;
      const T = await page.evaluate(() => window.facedit.doc.T);
      check(T === 36000, `T = ${T}`);
      // Whole-take redraw cost (decimated curves).
      const drawMs = await page.evaluate(() => {
        const tl = window.facedit.timeline;
        const t = performance.now();
        for (let i = 0; i < 10; i++) { tl.invalidate(); tl.draw(); }
        return (performance.now() - t) / 10;
      });
      // A drag zoomed in on the middle: longest gap between animation frames while it streams.
      await page.evaluate(() => {
        const tl = window.facedit.timeline;
        tl.view = { start: 18000, end: 18600 };
        tl.emitView();
        window.__gaps = [];
        let last = performance.now();
        const loop = (now) => { window.__gaps.push(now - last); last = now; if (window.__gaps.length < 100000) window.__raf = requestAnimationFrame(loop); };
        window.__raf = requestAnimationFrame(loop);
      });
      await sleep(100);
      const from = await lanePoint(page, 'lips_inner_vertical', 18300);
      const t1 = Date.now();
      await drag(page, from, { x: from.x, y: from.y - 25 }, { steps: 15 });
      await idle(page);
      const dragMs = Date.now() - t1;
      const gaps = await page.evaluate(() => { cancelAnimationFrame(window.__raf); return window.__gaps; });
      const worst = Math.max(...gaps.slice(1));
      await sleep(200);
      await shot(page, 'long-take.png');
      console.log(`    long take: open ${openMs} ms, full redraw ${drawMs.toFixed(1)} ms, drag+stream ${dragMs} ms, worst frame gap ${worst.toFixed(0)} ms`);
      check(openMs < 45000, `opening took ${openMs} ms`);
      check(drawMs < 60, `a full redraw takes ${drawMs.toFixed(1)} ms`);
      check(worst < 250, `the page froze for ${worst.toFixed(0)} ms during the drag`);
      const d = await page.evaluate(() => { const { doc } = window.facedit; const k = doc.ids.indexOf('lips_inner_vertical'); return doc.measured[18300 * doc.K + k] - doc.original[18300 * doc.K + k]; });
      fidelity(Math.abs(d) > 0.01, `the drag did not reach the face (${d})`);
      if (!RIG_SKIP) {
        // The 3-D face on the long take: blend + draw of one new frame (what playback costs per frame).
        const meshMs = await page.evaluate(() => {
          const { face3d, doc } = window.facedit;
          const t0 = performance.now();
          for (let i = 0; i < 40; i++) face3d.draw(doc.weights, doc.C, 20000 + 7 * i, doc.anim.names);
          face3d.gl.finish();
          return (performance.now() - t0) / 40;
        });
        console.log(`    3-D face on the long take: ${meshMs.toFixed(2)} ms per new frame (blend + normals + draw)`);
        check(meshMs < 30, `a new frame of the 3-D face costs ${meshMs.toFixed(1)} ms`);
      }
    },
  },
  {
    name: "a take over 12 M characters goes as its CSV text (the service's body limit): its export without edits is the file",
    fn: async ({ page }) => {
      const text = toCSV(generateDemo(DEMOS.find((d) => d.id === 'long-10min')));
      const limits = await page.evaluate(async () => (await (await fetch('/v1/version')).json()).limits);
      check(text.length > 12e6 && text.length + 1e6 < limits.max_body_bytes, `${text.length} characters for a limit of ${limits.max_body_bytes} bytes`);
      await openTake(page, { name: 'long-take.csv', mimeType: 'text/csv', buffer: Buffer.from(text) }, 120000);
      check(await page.evaluate(() => typeof window.facedit.session.openMsg.animation_csv === 'string'), 'sent as JSON');
      const out = await exportText(page, 'long-take-noedit.csv');
      check(out === text, `the export without edits is not the file (${out.length} characters, the file ${text.length})`);
    },
  },
];

tests.push({
  name: '3-D face without WebGL: the landmark drawing stays, with a note',
  skip: RIG_SKIP,
  fn: async (ctx) => {
    const page = await ctx.context.newPage();
    try {
      // A browser without WebGL: every WebGL context request fails.
      await page.addInitScript(() => {
        const get = HTMLCanvasElement.prototype.getContext;
        HTMLCanvasElement.prototype.getContext = function (kind, ...rest) {
          return /webgl/i.test(kind) ? null : get.call(this, kind, ...rest);
        };
      });
      await page.goto(ctx.base);
      await page.waitForFunction(() => window.facedit?.rig && !document.getElementById('face-note').hidden, null, { timeout: 20000 });
      const st = await page.evaluate(() => {
        const c = document.getElementById('face');
        const px = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let drawn = 0;
        for (let i = 3; i < px.length; i += 4) if (px[i] > 0) drawn++;
        return { note: document.getElementById('face-note').textContent, view: window.facedit.faceView, face2d: !c.hidden,
          mesh: !document.getElementById('face3d').hidden, drawn: drawn / (c.width * c.height), picker: !document.getElementById('face-view-row').hidden };
      });
      await page.locator('.side .card').first().screenshot({ path: path.join(ARTIFACTS, 'mesh-fallback-no-webgl.png') });
      check(/WebGL is not available/.test(st.note), `note: ${st.note}`);
      check(st.view === 'landmarks' && st.face2d && !st.mesh && !st.picker, `fallback state ${JSON.stringify(st)}`);
      check(st.drawn > 0.1, `the landmark face is blank (${st.drawn})`);
    } finally {
      await page.close();
    }
  },
});

tests.push({
  name: 'API key: the page asks for one, says when it is refused, then works with it (fetch and WebSocket)',
  skip: fs.existsSync(SERVICE_BIN) ? null : `no service binary at ${SERVICE_BIN}`,
  fn: async (ctx) => {
    const key = 'browser-test-key-1';
    const file = path.join(ARTIFACTS, 'api-keys.txt');
    fs.writeFileSync(file, `browser ${crypto.createHash('sha256').update(key).digest('hex')}\n`);
    const svc = new Service({ port: await freePort(), bundle: BUNDLE_DIR, bin: SERVICE_BIN, log: path.join(ARTIFACTS, 'service-auth.log'),
      flags: ['--api-keys-file', file, ...RIG_FLAGS] });
    await svc.start();
    const page = await newPage(ctx.context, `${svc.url}/`);
    const errorShown = (re) => page.waitForFunction((src) => [...document.querySelectorAll('.msg.error')].some((m) => new RegExp(src).test(m.textContent)), re.source, { timeout: 10000 });
    try {
      await errorShown(/needs an API key/);
      const st = await page.evaluate(() => ({ conn: document.getElementById('conn').textContent, form: !document.getElementById('key-form').hidden, focus: document.activeElement?.id }));
      check(/API key needed/.test(st.conn) && st.form && st.focus === 'api-key', `without a key: ${JSON.stringify(st)}`);
      await shot(page, 'auth-key-needed.png', { keepMessages: true });
      await page.fill('#api-key', 'not-the-key');
      await page.click('#api-key-use');
      await errorShown(/refused the API key/);
      check(/API key refused/.test(await page.textContent('#conn')), 'the pill does not say the key was refused');
      await page.fill('#api-key', key);
      await page.press('#api-key', 'Enter');
      await page.waitForFunction(() => window.facedit.model && /ready/.test(document.getElementById('conn').textContent), null, { timeout: 20000 });
      if (!RIG_SKIP) await page.waitForFunction(() => window.facedit.faceView === 'mesh', null, { timeout: 20000 });
      // The session's WebSocket carries the key as ?api_key=: it opens and edits stream back.
      await loadDemo(page, 'talk-8s');
      const from = await lanePoint(page, 'lips_inner_vertical', 120);
      await drag(page, from, { x: from.x, y: from.y - 20 });
      await idle(page);
      const res = await page.evaluate((key) => ({ frames: window.facedit.stats.frames, session: sessionStorage.getItem('facedit.apiKey') === key,
        local: Object.keys(localStorage).filter((k) => localStorage.getItem(k) === key).length }), key);
      check(res.frames > 0, 'no frames streamed back with the key');
      check(res.session && res.local === 0, `key storage: ${JSON.stringify(res)}`);
      await shot(page, 'auth-with-key.png');
    } finally {
      await page.close();
      await svc.stop();
    }
  },
});

const FIREFOX = ['/usr/bin/firefox-esr', '/usr/bin/firefox'].find((f) => fs.existsSync(f));
tests.push({
  name: 'Firefox (when installed): a demo take opens, a drag streams back',
  skip: !FIREFOX ? 'no Firefox on this machine (tests/browser/setup.sh installs firefox-esr)'
    : process.env.STATIC_FROM_DISK ? 'STATIC_FROM_DISK serves Chromium only' : null,
  fn: async (ctx) => {
    // Stock Firefox speaks WebDriver BiDi, which puppeteer-core drives without a patched build.
    const { default: puppeteer } = await import('puppeteer-core');
    // Headed on run.sh's Xvfb display when there is one: headless Firefox has no WebGL without a GPU.
    const display = process.env.FIREFOX_DISPLAY;
    const browser = await puppeteer.launch({
      browser: 'firefox', executablePath: FIREFOX, headless: !display,
      ...(display ? { env: { ...process.env, DISPLAY: display } } : {}),
    });
    try {
      const page = await browser.newPage();
      await page.setViewport({ width: 1440, height: 960 });
      const errors = [];
      page.on('pageerror', (e) => errors.push(String(e)));
      await page.goto(ctx.base);
      await page.waitForFunction(() => window.facedit?.model, { timeout: 20000 });
      await page.select('#demo-select', 'talk-8s');
      await page.click('#demo-load');
      await page.waitForFunction(() => window.facedit.doc && window.facedit.session?.state === 'open', { timeout: 30000 });
      const p = await page.evaluate(() => {
        const { timeline: tl, doc } = window.facedit;
        const k = doc.ids.indexOf('lips_inner_vertical');
        const lane = tl.lanes.find((l) => l.k === k);
        const r = tl.canvas.getBoundingClientRect();
        return { x: r.left + tl.xOf(240), y: r.top + tl.yOf(lane, doc.target[240 * doc.K + k]) };
      });
      await page.mouse.move(p.x, p.y);
      await page.mouse.down();
      for (let i = 1; i <= 10; i++) {
        await page.mouse.move(p.x, p.y - 2.5 * i);
        await sleep(20);
      }
      await page.mouse.up();
      await page.evaluate(() => window.facedit.waitIdle());
      const st = await page.evaluate(() => ({ ...window.facedit.stats, undo: window.facedit.doc.undoStack.length, view: window.facedit.faceView, renderer: window.facedit.face3d?.renderer() }));
      console.log(`    Firefox face view: ${st.view} (${st.renderer ?? 'no WebGL'})`);
      if (display && !RIG_SKIP) check(st.view === 'mesh', `Firefox on ${display} did not show the 3-D face: ${JSON.stringify(st)}`);
      await page.screenshot({ path: path.join(ARTIFACTS, 'firefox-after-drag.png') });
      check(st.undo === 1 && st.sent >= 2 && st.frames > 0, `Firefox: ${JSON.stringify(st)}`);
      // Space on a focused button presses it (Firefox activates buttons on keyup), it does not play.
      await page.focus('#undo');
      await page.keyboard.press(' ');
      await sleep(100);
      const sp = await page.evaluate(() => ({ playing: window.facedit.playing, undo: window.facedit.doc.undoStack.length }));
      check(!sp.playing && sp.undo === 0, `Firefox, Space on the focused Undo button: ${JSON.stringify(sp)}`);
      check(errors.length === 0, `Firefox page errors: ${errors}`);
    } finally {
      await browser.close();
    }
  },
});

// Main -------------------------------------------------------------------------------------------
let service = null;
let browser = null;
let result = { passed: 0, failed: 1 };
try {
  let base = process.env.BASE_URL;
  if (!base) {
    if (RIG_SKIP) console.log(`note: ${RIG_SKIP}; the 3-D face tests are skipped`);
    service = new Service({ port: await freePort(), bundle: BUNDLE_DIR, flags: RIG_FLAGS });
    await service.start();
    base = service.url;
  }
  browser = await launch();
  const ctx = { context: browser.context, base: `${base}/`, service };
  result = await runTests(tests, ctx);
  // Failed WebSocket connections while the service is down (the reconnect test) are expected, and
  // so are the page's failed fetches then (on a lost socket it asks /v1/version whether a key is why).
  const errors = (ctx.page?.errors ?? []).filter((e) => !/WebSocket connection to .* failed|net::ERR_CONNECTION_REFUSED/.test(e));
  if (errors.length) console.log(`page errors:\n  ${errors.join('\n  ')}`);
} catch (e) {
  console.log(`FAIL setup: ${e.stack ?? e}`);
} finally {
  await browser?.close().catch(() => {});
  await service?.stop();
}
console.log(`${result.passed} passed, ${result.failed} failed`);
process.exit(result.failed === 0 ? 0 : 1);
