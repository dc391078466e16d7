// The editor page: wires the model, the session, the document, the timeline, the tools and the
// face preview together. Everything the end-to-end tests inspect is reachable as `window.facedit`.

import { BadFile, duration, frameCount, frameShownAt, openBody, openNote, parseFile, selectionSeconds, timeAt, toCSV, toJSON } from './anim.js';
import { loadModel } from './model.js';
import { Session } from './session.js';
import { Doc } from './state.js';
import { Timeline } from './timeline.js';
import { FacePreview } from './face.js';
import { MeshPreview } from './mesh.js';
import { loadRig } from './rig.js';
import { AuthError, apiFetch, apiKey, setApiKey, wsUrl } from './api.js';
import { Brush, PRESET_CONTROLS, preset, rangeOp } from './tools.js';
import { DEMOS, generateDemo } from '../demo/generate.js';
import { ICONS } from './icons.js';

const $ = (id) => document.getElementById(id);

const app = {
  model: null,
  anim: null, // the animation as loaded (the original)
  name: '',
  doc: null,
  session: null,
  brush: null,
  playing: false,
  ab: 'B',
  stats: { sent: 0, frames: 0, done: 0, lastDone: null },
};
window.facedit = app;

const timeline = new Timeline($('curves'), $('lane-labels'));
const face = new FacePreview($('face'));
app.timeline = timeline;
app.face = face;

// Messages ---------------------------------------------------------------------------------------
/** Shows a message to the user; errors stay until dismissed by the next few messages or 12 s. */
function say(text, kind = 'info', ms = kind === 'error' ? 12000 : 4000) {
  const el = document.createElement('div');
  el.className = `msg ${kind}`;
  el.textContent = text;
  el.title = 'Click to dismiss';
  el.addEventListener('click', () => el.remove());
  const box = $('messages');
  box.append(el);
  while (box.children.length > 3) box.firstChild.remove();
  setTimeout(() => el.remove(), ms);
  if (kind === 'error') console.warn('facedit:', text);
}
app.say = say;

function setConn(state, text) {
  const el = $('conn');
  el.dataset.state = state;
  el.textContent = text;
  el.title = text; // the pill may be too narrow for it
}

// Loading ----------------------------------------------------------------------------------------
async function ensureModel() {
  if (app.model) return app.model;
  try {
    [app.model, app.limits] = await Promise.all([loadModel(), loadLimits()]);
  } catch (e) {
    if (e instanceof AuthError) {
      showAuth(e);
      throw e;
    }
    setConn('lost', 'service unreachable');
    throw new Error(`Cannot reach the facedit service (${e.message}). Is it running?`);
  }
  return app.model;
}

/** What this service accepts (`limits` of GET /v1/version), or null from a service without them. */
async function loadLimits() {
  const res = await apiFetch('/v1/version');
  if (!res.ok) return null;
  return (await res.json().catch(() => null))?.limits ?? null;
}

/**
 * Opens an animation in a new session. `csv` is the file's text when it came from a CSV; `agreed`
 * is what `confirmDiscard` answered (the state of the open take the user agreed to lose). The take
 * open now, and its session, stay as they are until the new session reports `opened`: a file the
 * service refuses leaves them usable (and its edits exportable).
 */
async function openAnimation(anim, name, csv = null, agreed = discardable()) {
  const model = await ensureModel();
  const { viaJSON, ...body } = openBody(anim, csv, app.limits);
  const note = openNote(name, anim.dropped ?? 0, viaJSON);
  if (note) say(note.text, note.kind, 10000);
  app.pending?.session.close(); // a newer choice replaces one still opening
  // A function: a key entered later is used by the next (re)connection.
  const session = new Session(() => wsUrl('/v1/session'), {
    pending: () => (session === app.session && app.doc ? app.doc.takePending() : null),
    restore: () => { if (session === app.session) app.doc.replay(); },
    requeue: () => { if (session === app.session) app.doc?.requeue(); },
  });
  app.pending = { session, anim, name, agreed };
  if (!app.doc) $('take-name').textContent = `${name} — ${frameCount(anim)} frames at ${+anim.fps.toFixed(3)} fps`;
  const current = () => session === app.session;
  session.addEventListener('state', (e) => {
    // The pill follows the take being edited; a take being opened only while there is none.
    if (current() || (!app.doc && session === app.pending?.session)) onState(e.detail);
    if (session === app.pending?.session) showPending();
  });
  session.addEventListener('opened', (e) => onOpened(e.detail, model, session));
  session.addEventListener('frames', (e) => { if (current()) onFrames(e.detail); });
  session.addEventListener('done', (e) => { if (current()) onDone(e.detail); });
  session.addEventListener('error', (e) => onServerError(e.detail, session));
  session.addEventListener('busy', () => { app.stats.busy = (app.stats.busy ?? 0) + 1; });
  session.addEventListener('sent', (e) => {
    if (current() && app.doc?.lastSent) app.doc.lastSent.seq = e.detail.seq;
    app.stats.sent++;
    app.sentAt = performance.now();
    if (session.state === 'open') setConn('open', 'connected · updating…');
  });
  session.open({ ...body, mode: $('mode').value });
}

/**
 * The take being opened, shown until it opens or fails (a toast would go while a slow or
 * unreachable service keeps it opening, and the user would keep editing a take about to go).
 */
function showPending() {
  const p = app.pending;
  $('pending-open').hidden = !p;
  if (!p) return;
  $('pending-open-text').textContent = p.session.state === 'lost'
    ? `Opening ${p.name}: the service does not answer, retrying…`
    : `Opening ${p.name}…`;
}

/** Forgets the take being opened (its session closes): the open take, if any, stays as it was. */
function dropPending() {
  const { session } = app.pending;
  app.pending = null;
  session.close();
  showPending();
  if (app.session) onState({ state: app.session.state, retryIn: 0 });
  else {
    setConn('idle', 'not connected');
    $('take-name').textContent = 'No animation open';
  }
}

/** The take being opened failed (`why`, for the user). */
function abandonPending(why) {
  const { name } = app.pending;
  dropPending();
  say(app.doc ? `${why} ${app.name} stays open.` : why, 'error');
  console.warn('facedit: not opened:', name);
}

$('pending-cancel').addEventListener('click', () => {
  if (!app.pending) return;
  const { name } = app.pending;
  dropPending();
  say(app.doc ? `Stopped opening ${name}: ${app.name} stays open.` : `Stopped opening ${name}.`, 'info', 4000);
});

/** The new session is open: it replaces the take being edited (whose session closes now). */
function promotePending() {
  const { session, anim, name } = app.pending;
  const old = app.session;
  app.pending = null;
  app.session = session;
  app.anim = anim;
  app.name = name;
  stop();
  // An export still waiting on the old session fails with this, rather than never arriving.
  old?.close(`cancelled, ${name} opened in its place`);
  showPending();
  onState({ state: session.state });
}

/**
 * May the take opening now replace the one being edited? Yes when nothing unexported was added
 * since the user chose it (`agreed`); edits made while it was opening (or, unasked, after an
 * export) are only thrown away if the user says so now.
 */
function mayReplace({ name, agreed }) {
  const doc = app.doc;
  if (!doc?.unsaved() || (agreed?.doc === doc && agreed.revision === doc.revision)) return true;
  return window.confirm(`${name} is ready to open, but ${app.name} has edits that were not exported, made while ${name} was opening. Open ${name} and discard them?`);
}

/** The lost pill counts down to the next try, second by second. */
function countdown(ms) {
  clearInterval(app.countdown);
  const at = performance.now() + ms;
  const show = () => {
    const left = Math.ceil((at - performance.now()) / 1000);
    setConn('lost', left > 0 ? `connection lost — retrying in ${left} s` : 'connection lost — retrying now…');
    if (left <= 0) clearInterval(app.countdown);
  };
  show();
  app.countdown = setInterval(show, 250);
}

function onState({ state, retryIn, code }) {
  if (state !== 'lost') clearInterval(app.countdown);
  if (state === 'connecting') setConn('connecting', app.doc ? 'reconnecting…' : 'connecting…');
  else if (state === 'open') {
    setConn('open', 'connected');
    app.wasOpen = true;
  } else if (state === 'lost') {
    countdown(retryIn);
    // Once per outage, not at every retry.
    if (app.doc && app.wasOpen) say(`Lost the connection to the service (code ${code}). Reconnecting; your edits are kept and will be re-applied.`, 'warn');
    app.wasOpen = false;
    // A refused upgrade only shows as a closed socket: ask a plain route whether the key is why.
    apiFetch('/v1/version').catch((e) => { if (e instanceof AuthError) showAuth(e); });
  } else setConn('idle', 'not connected');
  updateButtons();
}

function onOpened(msg, model, session) {
  if (session === app.pending?.session) return openedPending(msg, model);
  if (session !== app.session) return;
  if (msg.replay && app.doc) {
    if (msg.max_ops) app.doc.maxOps = msg.max_ops;
    app.doc.resetWeights();
    timeline.invalidate();
    channelsDirty = true;
    faceDirty = true;
    // Said once the service has answered every re-sent edit (`replayAnswered`), not before: a
    // refused one is named then, the others stay.
    app.replaying = { session, why: app.modeChange ? `Mode ${$('mode').value}: session re-opened` : 'Reconnected: session re-opened',
      modelChanged: msg.modelChanged, refused: [], failed: [] };
    app.modeChange = false;
    // The session queues the replay (`restore`) and sends its first part right after this event.
    setTimeout(replayAnswered, 0);
  }
}

/** The re-sent edits are all answered: say what the new session holds (every edit, or which not). */
function replayAnswered() {
  const r = app.replaying, doc = app.doc;
  if (!r || r.session !== app.session || !doc) return;
  if (r.session.state !== 'open' || r.session.inFlight !== null || doc.replayQueue.length > 0 || doc.lastSent) return;
  app.replaying = null;
  const names = r.refused.map((x) => `${x.control} (frames ${x.start}–${x.end - 1})`);
  if (r.refused.length || r.failed.length) {
    const what = [names.length ? `refused the edit of ${names.join(', ')}: ${r.refused[0].why}; taken back on the curves` : '',
      r.failed.length ? `refused a re-sent edit: ${r.failed.join('; ')}` : ''].filter(Boolean).join('; it also ');
    say(`${r.why}, but the service ${what}. Your other edits are re-applied.`, 'error', 20000);
  } else if (r.modelChanged) {
    say('Reconnected to a service running another model: edits re-applied, but their result may differ from before.', 'warn', 12000);
  } else say(`${r.why} and edits re-applied.`, 'info');
}

/** The session of a take being opened is open: check how the service read it, then edit it. */
function openedPending(msg, model) {
  const { anim, name } = app.pending;
  // The service keeps the caller's names, order and length; its fps is authoritative (timecodes).
  // Should it ever read a file differently, the page maps its columns or refuses clearly.
  const colMap = (msg.names ?? anim.names).map((n) => anim.names.indexOf(n));
  if (colMap.some((c) => c < 0) || (msg.frames ?? frameCount(anim)) !== frameCount(anim)) {
    abandonPending(`The service read ${name} differently (${msg.frames} frames, ${msg.names?.length} channels; the page read ${frameCount(anim)} and ${anim.names.length}): cannot edit it here.`);
    return;
  }
  if (!mayReplace(app.pending)) {
    dropPending();
    say(`${name} was not opened: ${app.name} stays open with its edits.`, 'info', 6000);
    return;
  }
  promotePending();
  for (const m of document.querySelectorAll('.msg.error')) m.remove(); // stale now
  app.colMap = colMap.every((c, i) => c === i) && colMap.length === anim.names.length ? null : colMap;
  anim.fps = msg.fps ?? anim.fps;
  $('take-name').textContent = `${name} — ${frameCount(anim)} frames at ${+anim.fps.toFixed(3)} fps (${duration(anim).toFixed(1)} s)`;
  const c = msg.controls;
  const T = frameCount(anim);
  const K = c.names.length;
  const frames = new Float32Array(T * K);
  for (let t = 0; t < T; t++) for (let k = 0; k < K; k++) frames[t * K + k] = c.frames[t][k];
  app.doc = new Doc(anim, model, { names: c.names, frames });
  // Controls of regions the take carries no channel of: not offered (the service refuses them).
  const absent = model.unwritten(msg.names ?? anim.names);
  app.doc.absent = new Set(absent.keys());
  for (const [id, region] of absent) app.doc.unwritable.set(id, `${name} has none of the ${region} channels`);
  const regions = [...new Set(absent.values())];
  if (regions.length) say(`${name} has no channels of the ${regions.join(' or ')} region: ${[...absent.keys()].join(', ')} cannot be edited, so their lanes and presets are not offered.`, 'info', 10000);
  app.doc.windowFrames = msg.window_frames;
  if (msg.max_ops) app.doc.maxOps = msg.max_ops;
  // Edited weights measured from the geometry; without it the page shows the requested curves.
  if (!model.geometry) app.doc.measured = app.doc.target;
  $('drop-hint').hidden = true;
  $('timeline').hidden = false;
  timeline.setDoc(app.doc);
  timeline.relayout();
  updateSelection(null);
  lockInfo();
  showBrushWidth();
  const lips = app.doc.ids.indexOf('lips_inner_vertical');
  timeline.setActive(timeline.lanes.some((l) => l.k === lips) ? lips : timeline.lanes[0]?.k ?? 0);
  face.setGeometry(model.geometry);
  if (!model.geometry) say('The service does not expose the rig geometry: the face preview is off.', 'warn');
  updateButtons();
  refreshChannels();
  render();
}

function onFrames({ start, end, rows, flat, channels }) {
  const doc = app.doc;
  if (!doc) return;
  const C = doc.C;
  if (app.colMap) {
    // Service column j holds the page's column colMap[j]; unsent columns keep their input value.
    const inv = new Int32Array(C).fill(-1);
    app.colMap.forEach((c, j) => { inv[c] = j; });
    const n = app.colMap.length;
    const src = doc.anim.frames;
    doc.applyFrames(start, end, (i, c) => (inv[c] < 0 ? src[(start + i) * C + c] : rows ? rows[i][inv[c]] : flat[i * n + inv[c]]));
  } else if (rows) doc.applyFrames(start, end, (i, c) => rows[i][c]);
  else if (channels === C) doc.applyFrames(start, end, (i, c) => flat[i * C + c]);
  app.stats.frames += end - start;
  timeline.invalidate();
  channelsDirty = true;
  const t = Math.round(timeline.cursor);
  if (t >= start && t < end) faceDirty = true;
}

function onDone(msg) {
  app.stats.done++;
  const doc = app.doc;
  if (doc?.lastSent && doc.lastSent.seq !== null && msg.seq >= doc.lastSent.seq) doc.accept();
  if (app.replaying) replayAnswered();
  if (app.session?.state === 'open' && app.session.inFlight === null) {
    // Edit → last window round trip, as the user feels it.
    const ms = app.sentAt ? Math.round(performance.now() - app.sentAt) : null;
    app.stats.lastMs = ms;
    setConn('open', ms === null ? 'connected' : `connected · last edit ${ms} ms`);
  }
  app.stats.lastDone = msg;
  channelsDirty = true;
}

function onServerError({ seq, error }, session) {
  const where = error?.field ? ` (${error.field})` : '';
  if (session === app.pending?.session) {
    abandonPending(`The service refused ${app.pending.name}: ${error?.message ?? 'unknown error'}${where}.`);
    return;
  }
  if (session !== app.session) return;
  const doc = app.doc, why = error?.message ?? 'unknown error';
  // An edit refused changes nothing in the session: its other ops go again, the refused one is
  // taken back on the curves and its control is no longer offered.
  const refused = doc && seq !== null && seq === doc.lastSent?.seq ? doc.refuse(error?.field, why) : null;
  if (refused) {
    timeline.refreshLabels();
    timeline.refit();
    updatePresets();
    scheduleSend();
  }
  if (app.replaying?.session === session) {
    if (refused) app.replaying.refused.push({ ...refused, why });
    else app.replaying.failed.push(`${why}${where}`);
    replayAnswered();
    return;
  }
  if (refused) say(`The service refused the edit of ${refused.control} (frames ${refused.start}–${refused.end - 1}): ${why}. It is taken back; your other edits stay.`, 'error');
  else say(`The service refused edit ${seq ?? ''}: ${why}${where}`, 'error');
}

/** The open take as it is now: what opening another one would throw away (see `mayReplace`). */
const discardable = () => ({ doc: app.doc, revision: app.doc?.revision });

/**
 * `discardable()` when opening another take loses nothing unexported, or the user agrees to lose
 * it; null when the user declines.
 */
function confirmDiscard(what) {
  if (!app.doc?.unsaved()) return discardable();
  return window.confirm(`${app.name} has edits that were not exported since the last change. ${what} and discard them?`) ? discardable() : null;
}
// Reload or close with unexported edits: the browser asks (it shows its own text).
window.addEventListener('beforeunload', (e) => {
  if (!app.doc?.unsaved()) return;
  e.preventDefault();
  e.returnValue = '';
});

async function loadFile(file) {
  const agreed = confirmDiscard(`Open ${file.name}`);
  if (!agreed) return;
  try {
    const text = await file.text();
    const anim = parseFile(text);
    await openAnimation(anim, file.name, anim.csv ?? null, agreed);
  } catch (e) {
    if (e instanceof BadFile) say(`Cannot open ${file.name}: ${e.message}`, 'error');
    else say(e.message, 'error');
  }
}

async function loadDemo(id) {
  const demo = DEMOS.find((d) => d.id === id) ?? DEMOS[0];
  const agreed = confirmDiscard(`Load the demo "${demo.label}"`);
  if (!agreed) return;
  try {
    await openAnimation(generateDemo(demo), `demo: ${demo.label}`, null, agreed);
  } catch (e) {
    say(e.message, 'error');
  }
}

// Editing ----------------------------------------------------------------------------------------
let sendTimer = null;
/** Sends pending edits at most every 30 ms (the session also waits for the previous `done`). */
function scheduleSend() {
  timeline.invalidate();
  updateButtons();
  if (sendTimer) return;
  sendTimer = setTimeout(() => {
    sendTimer = null;
    app.session?.flush();
  }, 30);
}

/** May control k be edited? Says why not (locked, or not editable on this take). */
function editable(k, ms = 4000) {
  const doc = app.doc, id = doc.ids[k];
  const why = doc.unwritable.get(id);
  if (why !== undefined) say(`${id} cannot be edited: ${why}.`, 'warn', ms);
  else if (doc.lockedControls.has(id)) say(`${id} is locked: unlock it to edit.`, 'warn', ms);
  else return true;
  return false;
}

timeline.addEventListener('brush-start', ({ detail: { k, f, v } }) => {
  const doc = app.doc;
  if (!editable(k)) return;
  stop();
  // Grab the curve where it is (the requested value at that frame), not where the pointer is.
  const v0 = doc.target[f * doc.K + k];
  app.brush = new Brush(doc, k, f, v0, Number($('brush-width').value));
  app.brush.offset = v - v0;
  timeline.setCursor(f);
});
timeline.addEventListener('brush-move', ({ detail: { v } }) => {
  if (!app.brush) return;
  app.brush.move(v - app.brush.offset);
  scheduleSend();
});
timeline.addEventListener('brush-end', () => {
  if (!app.brush) return;
  app.brush.finish();
  app.brush = null;
  timeline.refit();
  scheduleSend();
});
timeline.addEventListener('selection', ({ detail }) => updateSelection(detail));
timeline.addEventListener('active', ({ detail: { k } }) => {
  $('active-control').textContent = app.doc.ids[k];
});
timeline.addEventListener('cursor', () => render());
timeline.addEventListener('view', () => syncScroll());
timeline.addEventListener('lock-control', ({ detail: { k } }) => {
  const id = app.doc.ids[k];
  const locking = !app.doc.lockedControls.has(id);
  changeLocks(locking ? `lock ${id}` : `unlock ${id}`, (d) => (locking ? d.lockedControls.add(id) : d.lockedControls.delete(id)));
  say(locking ? `Locked ${id}: the tools leave it alone.` : `Unlocked ${id}.`, 'info', 2000);
});

function needSelection() {
  const sel = timeline.selection;
  if (!sel || sel.end - sel.start < 1) {
    say('Select a range first: shift+drag on the curves, or use the Select tool.', 'warn');
    return null;
  }
  return sel;
}

function updateSelection(sel) {
  const anim = app.doc.anim;
  $('selection-info').textContent = sel
    ? `Frames ${sel.start}–${sel.end - 1} (${selectionSeconds(anim, sel).toFixed(2)} s)`
    : 'No selection (shift+drag on the curves)';
}

/** Runs a tool that returns change records, as one undo step. */
function act(label, fn) {
  if (!app.doc) return;
  stop();
  const changes = fn();
  if (!changes || changes.length === 0) return;
  if (!app.doc.commit(changes, label)) {
    say(`${label}: nothing changed (locked, or already there).`, 'warn', 2500);
    return;
  }
  timeline.refit();
  scheduleSend();
}
app.act = act;

/**
 * The number in field `id` (`what`, for the user), or null after saying why: empty or not a number
 * (never read as 0), or outside the field's min/max.
 */
function numberIn(id, what) {
  const el = $(id);
  const v = el.value.trim() === '' ? NaN : Number(el.value);
  const min = el.min === '' ? -Infinity : Number(el.min), max = el.max === '' ? Infinity : Number(el.max);
  if (!Number.isFinite(v)) say(`Enter a number for ${what}.`, 'warn');
  else if (v < min || v > max) say(`${what[0].toUpperCase()}${what.slice(1)} must be ${max === Infinity ? `at least ${min}` : `between ${min} and ${max}`} (it is ${v}).`, 'warn');
  else return v;
  return null;
}

$('apply-op').addEventListener('click', () => {
  const sel = needSelection();
  if (!sel) return;
  const k = timeline.active;
  if (!editable(k)) return;
  const op = $('op').value;
  const value = numberIn('op-value', 'the operation');
  const ramp = value === null ? null : numberIn('ramp', 'the ease (frames)');
  if (ramp === null) return;
  act(op, () => [rangeOp(app.doc, k, sel, op, value, ramp)]);
});
$('op').addEventListener('change', () => {
  const defaults = { set: 0.5, offset: 0.2, scale: 1.5, smooth: 4 };
  $('op-value').value = defaults[$('op').value];
  $('op-value').step = $('op').value === 'smooth' ? '1' : '0.05';
});
// Each preset's own number (none for close mouth and blink) and the ease, checked before it runs.
const PRESET_FIELDS = { open_mouth: ['open-value', 'open to (cm)'], smile: ['amount', 'the amount (cm)'], raise_brows: ['amount', 'the amount (cm)'] };
for (const btn of document.querySelectorAll('[data-preset]')) {
  btn.addEventListener('click', () => {
    const sel = needSelection();
    if (!sel) return;
    const name = btn.dataset.preset;
    const field = PRESET_FIELDS[name];
    const param = field ? numberIn(...field) : 0;
    const ramp = param === null ? null : name === 'insert_blink' ? 0 : numberIn('ramp', 'the ease (frames)');
    if (ramp === null) return;
    const p = { ramp, value: param, amount: param };
    act(name, () => preset(app.doc, name, sel, p));
  });
}
/** Changes the locks with `fn` as one undo step (`label`), and shows and sends them. */
function changeLocks(label, fn) {
  const d = app.doc;
  if (!d) return false;
  const before = d.lockState();
  fn(d);
  if (!d.commitLocks(before, label)) return false;
  locksShown();
  scheduleSend();
  return true;
}
/** The locks changed (a tool, undo or redo): the padlocks, the list, the note. */
function locksShown() {
  lockInfo();
  timeline.refreshLabels();
  timeline.invalidate();
  refreshChannels();
}
$('lock-range').addEventListener('click', () => {
  const sel = needSelection();
  if (!sel) return;
  changeLocks('lock selection', (d) => d.lockedRanges.push({ start: sel.start, end: sel.end }));
  say(`Locked frames ${sel.start}–${sel.end - 1}: they keep their original weights (Ctrl+Z takes the lock back).`, 'info', 2500);
});
$('clear-locks').addEventListener('click', () => {
  const cleared = changeLocks('clear locks', (d) => {
    d.lockedRanges = [];
    d.lockedControls.clear();
    d.lockedChannels.clear();
  });
  if (cleared) say('Cleared every lock (Ctrl+Z brings them back).', 'info', 2500);
});
function lockInfo() {
  const d = app.doc;
  const parts = [];
  if (d.lockedRanges.length) parts.push(d.lockedRanges.map((r) => `frames ${r.start}–${r.end - 1}`).join(', '));
  if (d.lockedChannels.size) parts.push(`${d.lockedChannels.size} blendshape(s)`);
  if (d.lockedControls.size) parts.push(`${d.lockedControls.size} control(s)`);
  $('lock-info').textContent = parts.length ? `Locked: ${parts.join('; ')}` : 'Lock a control with the padlock beside its name; lock a blendshape in the list below.';
}

function undo() {
  const label = app.doc?.undo();
  if (label) { say(`Undid ${label}`, 'info', 1500); locksShown(); timeline.refit(); scheduleSend(); }
}
function redo() {
  const label = app.doc?.redo();
  if (label) { say(`Redid ${label}`, 'info', 1500); locksShown(); timeline.refit(); scheduleSend(); }
}
$('undo').addEventListener('click', undo);
$('redo').addEventListener('click', redo);

// Export -----------------------------------------------------------------------------------------
async function exportAs(format) {
  // The take as it is at the click: another one opening meanwhile does not change what goes out.
  const { session, doc, name } = app;
  if (!doc) return;
  if (!session || session.state !== 'open') return exportLocal(format);
  try {
    await waitIdle(session, doc);
    const revision = doc.revision;
    const msg = await session.export(format);
    const file = exportName(name, format);
    download(format === 'csv' ? msg.csv : JSON.stringify(msg.animation), format, file);
    doc.exported = revision;
    say(`Exported ${file}`, 'info', 2500);
  } catch (e) {
    say(`Export of ${name} failed: ${e.message}.`, 'error');
  }
}
/** The file name of an export of the take `name`. */
const exportName = (name, format) => `${name.replace(/^demo: /, 'demo-').replace(/[^\w.-]+/g, '_').replace(/\.(csv|json)$/i, '')}-edited.${format}`;

function download(text, format, file) {
  const blob = new Blob([text], { type: format === 'csv' ? 'text/csv' : 'application/json' });
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = file;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}

/**
 * The service is unreachable: saves the page's own copy, the edited weights the service last
 * streamed back (written by `toCSV` / `toJSON`: every cell rewritten, rows where tracking was lost
 * left out), saying what it lacks. The edits still count as unexported.
 */
function exportLocal(format) {
  const { doc, name } = app;
  const anim = { ...doc.anim, frames: doc.weights };
  const file = exportName(name, format);
  download(format === 'csv' ? toCSV(anim) : JSON.stringify(toJSON(anim)), format, file);
  const unsent = doc.dirty.size > 0 || doc.locksDirty || doc.replayQueue.length > 0 || doc.lastSent || app.replaying;
  say(`The service is unreachable: saved ${file} from the page's copy of the edited animation${doc.anim.dropped ? ' (without the rows where tracking was lost)' : ''}.`
    + (unsent ? ' Edits made since the connection was lost are not in it yet: export again once it is back.' : ''), 'warn', 12000);
}

/**
 * Resolves once every edit of `doc` has been sent on `session` and answered (so an export includes
 * them); fails when the session is closed meanwhile (another take opened in its place).
 */
function waitIdle(session = app.session, doc = app.doc, timeoutMs = 20000) {
  const t0 = performance.now();
  return new Promise((resolve, reject) => {
    const check = () => {
      const s = session;
      const unsent = s === app.session && sendTimer; // the send timer flushes the current session only
      if (s.closedWhy) reject(new Error(s.closedWhy));
      else if (s.state === 'open' && s.inFlight === null && doc.dirty.size === 0 && !doc.locksDirty && !unsent) resolve();
      else if (performance.now() - t0 > timeoutMs) reject(new Error('the service did not finish the last edit'));
      else {
        s.flush();
        setTimeout(check, 20);
      }
    };
    check();
  });
}
app.waitIdle = waitIdle;
$('export-csv').addEventListener('click', () => exportAs('csv'));
$('export-json').addEventListener('click', () => exportAs('json'));

// Playback ---------------------------------------------------------------------------------------
// Playback runs on the take's clock (`clock`, seconds from its first frame) and shows the last frame
// that clock has reached (`frame`, the cursor): across a gap of lost tracking the frame before it
// stays for as long as the capture lost it.
let lastTick = 0;
const playback = { clock: 0, frame: 0 };
function play() {
  if (!app.doc || app.playing) return;
  app.playing = true;
  lastTick = performance.now();
  playback.frame = timeline.cursor;
  playback.clock = timeAt(app.doc.anim, playback.frame);
  $('play').innerHTML = ICONS.pause;
  $('play').setAttribute('aria-label', 'Pause');
}
function stop() {
  if (!app.playing) return;
  app.playing = false;
  $('play').innerHTML = ICONS.play;
  $('play').setAttribute('aria-label', 'Play');
  timeline.setCursor(Math.round(timeline.cursor));
}
$('play').addEventListener('click', () => (app.playing ? stop() : play()));

/** Moves the playback clock on by dt seconds, looping over the selection or the take. */
function advancePlayback(dt) {
  const anim = app.doc.anim;
  const sel = $('loop-sel').checked ? timeline.selection : null;
  const [a, b] = sel ? [sel.start, sel.end] : [0, app.doc.T];
  // The user moved the cursor (a scrub on the ruler) since the last tick: play on from there.
  if (timeline.cursor !== playback.frame) playback.clock = timeAt(anim, timeline.cursor);
  playback.clock += dt;
  // The range ends one frame period after its last frame: a gap after it is not part of it.
  const start = timeAt(anim, a), end = timeAt(anim, b - 1) + 1 / anim.fps;
  if (playback.clock < start || playback.clock >= end) playback.clock = start;
  playback.frame = frameShownAt(anim, playback.clock);
}

function tick(now) {
  if (app.playing && app.doc) {
    advancePlayback((now - lastTick) / 1000);
    if (playback.frame !== timeline.cursor) {
      timeline.cursor = playback.frame;
      timeline.follow(playback.frame);
      timeline.invalidate();
      render();
    }
  }
  lastTick = now;
  if (faceDirty) {
    faceDirty = false;
    render();
  }
  if (channelsDirty && now - lastChannels > 250) refreshChannels();
  timeline.draw();
  requestAnimationFrame(tick);
}
requestAnimationFrame(tick);

// A/B and rendering ------------------------------------------------------------------------------
function setAB(which) {
  app.ab = which;
  $('ab-a').setAttribute('aria-pressed', String(which === 'A'));
  $('ab-b').setAttribute('aria-pressed', String(which === 'B'));
  render();
}
$('ab-a').addEventListener('click', () => setAB('A'));
$('ghost').addEventListener('change', () => render());
$('ab-b').addEventListener('click', () => setAB('B'));

function render() {
  const doc = app.doc;
  if (!doc) return;
  const t = Math.min(doc.T - 1, Math.max(0, Math.round(timeline.cursor)));
  const src = app.ab === 'A' ? doc.anim.frames : doc.weights;
  const ghost = $('ghost').checked ? (app.ab === 'A' ? doc.weights : doc.anim.frames) : null;
  const label = app.ab === 'A' ? 'A · original' : 'B · edited';
  if (app.faceView === 'mesh') {
    app.face3d.draw(src, doc.C, t, doc.anim.names, ghost);
    $('face-label').textContent = label;
  } else face.draw(src, doc.C, t, doc.binding, label, ghost);
  $('time').textContent = `frame ${t} / ${doc.T - 1} · ${clock(timeAt(doc.anim, t))}`;
  timeline.refreshLabels();
  channelsDirty = true;
}

/** m:ss.ss of s seconds (rounded once, so 59.999 s reads 1:00.00, never 0:60.00). */
function clock(s) {
  const n = Math.round(s * 100);
  const m = Math.floor(n / 6000);
  return `${m}:${((n - m * 6000) / 100).toFixed(2).padStart(5, '0')}`;
}

let channelsDirty = false;
let faceDirty = false;
let lastChannels = 0;
/**
 * The blendshape list: the take's channels in its own column order (a row never moves under the
 * pointer: locking one brings its change to 0, playback changes the values), each with a lock box.
 * Rows are made once per take and updated in place; the list's children change only when which
 * rows are shown does ("changed only").
 */
const channelRows = { doc: null, rows: new Map() };
function refreshChannels() {
  channelsDirty = false;
  lastChannels = performance.now();
  const doc = app.doc;
  if (!doc) return;
  if (channelRows.doc !== doc) channelRows.doc = doc, channelRows.rows = new Map();
  const t = Math.min(doc.T - 1, Math.round(timeline.cursor));
  const rows = doc.changes(t).filter((r) => !/^(head|lefteye|righteye)/i.test(r.name));
  const changedOnly = $('changed-only').checked;
  const changed = rows.filter((r) => r.max > 1e-4);
  const largest = changed.reduce((a, r) => (!a || r.max > a.max ? r : a), null);
  $('changed-summary').textContent = changed.length
    ? `${changed.length} channel(s) changed (largest: ${largest.name}, ${largest.max.toFixed(3)}); values at frame ${t}: original → edited`
    : 'No channel changed yet.';
  const shown = changedOnly ? rows.filter((r) => r.max > 1e-4 || doc.lockedChannels.has(r.name)) : rows;
  const want = shown.map((r) => channelRow(r).li);
  const list = $('channels');
  if (want.length !== list.children.length || want.some((li, i) => li !== list.children[i])) list.replaceChildren(...want);
}
/** The row of channel `r.name` (made on first use), updated to `r`. */
function channelRow(r) {
  let row = channelRows.rows.get(r.name);
  if (!row) {
    const li = document.createElement('li');
    const box = document.createElement('input');
    box.type = 'checkbox';
    box.title = `Lock ${r.name}: the service returns it unchanged`;
    box.setAttribute('aria-label', `Lock blendshape ${r.name}`);
    box.addEventListener('change', () => {
      const locking = box.checked;
      changeLocks(`${locking ? 'lock' : 'unlock'} ${r.name}`, (d) => (locking ? d.lockedChannels.add(r.name) : d.lockedChannels.delete(r.name)));
    });
    const name = document.createElement('span');
    name.textContent = r.name;
    const bar = document.createElement('span');
    bar.className = 'bar';
    const fill = document.createElement('span');
    bar.append(fill);
    const vals = document.createElement('span');
    vals.className = 'vals';
    li.append(box, name, bar, vals);
    row = { li, box, bar, fill, vals };
    channelRows.rows.set(r.name, row);
  }
  row.box.checked = app.doc.lockedChannels.has(r.name);
  row.bar.title = `largest change ${r.max.toFixed(3)}`;
  row.fill.style.width = `${Math.min(100, r.max * 100)}%`;
  row.vals.textContent = `${r.orig.toFixed(2)} → ${r.edited.toFixed(2)}`;
  return row;
}
$('changed-only').addEventListener('change', refreshChannels);
$('mode').addEventListener('change', () => {
  const mode = $('mode').value;
  // A take still opening was asked for with the mode shown then: it re-opens with this one, so the
  // session the user ends up editing runs the mode the select shows (with or without a take open).
  app.pending?.session.setMode(mode);
  if (!app.session || !app.doc) return;
  app.modeChange = true;
  app.session.setMode(mode);
});

// View controls ----------------------------------------------------------------------------------
function syncScroll() {
  const doc = app.doc;
  if (!doc) return;
  const span = timeline.view.end - timeline.view.start;
  const max = doc.T - span;
  $('scroll').disabled = max <= 0;
  $('scroll').value = max > 0 ? String(Math.round((timeline.view.start / max) * 1000)) : '0';
}
$('scroll').addEventListener('input', () => {
  const span = timeline.view.end - timeline.view.start;
  timeline.scrollTo((Number($('scroll').value) / 1000) * (app.doc.T - span));
});
$('zoom-in').addEventListener('click', () => timeline.zoom(0.5, timeline.cursor));
$('zoom-out').addEventListener('click', () => timeline.zoom(2, timeline.cursor));
$('zoom-fit').addEventListener('click', () => timeline.zoom(Infinity));
$('clear-sel').addEventListener('click', () => { timeline.setSelection(null); if (app.doc) updateSelection(null); });
for (const r of document.querySelectorAll('input[name="tool"]')) {
  r.addEventListener('change', () => { timeline.tool = document.querySelector('input[name="tool"]:checked').value; });
}
timeline.tool = 'brush';
/** The brush width, in frames at the open take's rate and as the time it stands for there. */
function showBrushWidth() {
  const frames = Number($('brush-width').value), fps = app.doc?.anim.fps;
  $('brush-width-out').textContent = fps ? `${frames} frames · ${(frames / fps).toFixed(2)} s` : `${frames} frames`;
  timeline.brushWidth = frames;
}
$('brush-width').addEventListener('input', showBrushWidth);
showBrushWidth();

function updateButtons() {
  const open = !!app.doc;
  for (const el of document.querySelectorAll('.tools input, .tools button, .tools select')) el.disabled = !open;
  for (const id of ['play', 'zoom-in', 'zoom-out', 'zoom-fit']) $(id).disabled = !open;
  // Without the service the page saves its own copy (see `exportLocal`).
  $('export-csv').disabled = !open;
  $('export-json').disabled = !open;
  $('undo').disabled = !(app.doc?.undoStack.length);
  $('redo').disabled = !(app.doc?.redoStack.length);
  updatePresets();
  syncScroll();
}

/** A preset none of whose controls can be edited on this take is disabled, saying why. */
function updatePresets() {
  const doc = app.doc;
  if (!doc) return;
  for (const btn of document.querySelectorAll('[data-preset]')) {
    const ids = PRESET_CONTROLS[btn.dataset.preset] ?? [];
    const why = ids.every((id) => doc.unwritable.has(id) || !doc.ids.includes(id)) ? doc.unwritable.get(ids[0]) : undefined;
    btn.disabled = why !== undefined;
    btn.title = why !== undefined ? `Not available: ${why}` : '';
  }
}

// Keyboard ---------------------------------------------------------------------------------------
// The editor's keys act only where the focus is on the timeline or on nothing (the page): a focused
// form control keeps its own keys (Space toggles a box or presses a button, the arrows move a slider,
// a radio group or a select). A control used with the pointer gives the focus back to the page, so
// the next key goes to the editor again; one reached with the keyboard keeps it. Ctrl+Z / Ctrl+Shift+Z
// work everywhere but in a text field (which has its own undo).
const isTextField = (el) => (el.tagName === 'INPUT' && !['checkbox', 'radio', 'range', 'file', 'button', 'submit', 'reset'].includes(el.type))
  || el.tagName === 'TEXTAREA' || el.isContentEditable;
const isFormControl = (el) => !!el?.matches?.('button, input, select, textarea, summary, a[href]') || !!el?.isContentEditable;
/** The element the last key went to (cleared by the pointer): a control changed by a key keeps the focus. */
let keyed = null;

document.addEventListener('keydown', (e) => {
  keyed = e.target;
  const typing = isTextField(e.target);
  const mod = e.ctrlKey || e.metaKey;
  if (mod && e.key.toLowerCase() === 'z') {
    if (typing) return;
    e.preventDefault();
    if (e.shiftKey) redo();
    else undo();
    return;
  }
  if (mod && e.key.toLowerCase() === 'y' && !typing) { e.preventDefault(); redo(); return; }
  if (mod || e.altKey || !app.doc || isFormControl(e.target)) return;
  if (shortcut(e)) e.preventDefault();
});
document.addEventListener('pointerdown', () => { keyed = null; }, true);
// Pointer clicks leave no focus on buttons, boxes, sliders and selects, so the next key goes to the editor.
document.addEventListener('click', (e) => {
  const b = e.target.closest?.('button');
  if (b && e.detail > 0) b.blur();
});
document.addEventListener('change', (e) => {
  const el = e.target;
  // Changed by a key on a control (the arrows in a radio group move to another radio): it keeps the focus.
  if (!isFormControl(keyed) && el.matches?.('select, input[type="checkbox"], input[type="radio"], input[type="range"], input[type="file"]')) el.blur();
});

/** Runs the shortcut of `e` (no modifier but shift); false when the key is not one. */
function shortcut(e) {
  switch (e.key) {
    case ' ':
      app.playing ? stop() : play();
      return true;
    case 'ArrowLeft':
    case 'ArrowRight':
    case 'PageUp':
    case 'PageDown': {
      // One frame, or ten (PageUp / PageDown); with Shift the selection grows or shrinks with it.
      const step = (e.key.startsWith('Page') ? 10 : 1) * (e.key === 'ArrowLeft' || e.key === 'PageUp' ? -1 : 1);
      stop();
      const from = Math.round(timeline.cursor);
      const to = Math.max(0, Math.min(app.doc.T - 1, from + step));
      if (e.shiftKey) selectByKey(from, to);
      timeline.setCursor(to);
      timeline.follow(to);
      return true;
    }
    case 'ArrowUp':
    case 'ArrowDown':
      nudge(e.key === 'ArrowUp' ? 1 : -1, e.shiftKey);
      return true;
    case '[':
    case ']': {
      const el = $('brush-width');
      el.value = String(Number(el.value) + (e.key === ']' ? 4 : -4));
      el.dispatchEvent(new Event('input'));
      timeline.invalidate();
      return true;
    }
    case 'Home': timeline.setCursor(0); timeline.follow(0); return true;
    case 'End': timeline.setCursor(app.doc.T - 1); timeline.follow(app.doc.T - 1); return true;
    case '+': case '=': timeline.zoom(0.5, timeline.cursor); return true;
    case '-': timeline.zoom(2, timeline.cursor); return true;
    case '0': timeline.zoom(Infinity); return true;
    case 'b': case 'B': setAB(app.ab === 'A' ? 'B' : 'A'); return true;
    case 'Escape': timeline.setSelection(null); updateSelection(null); return true;
    default: return false;
  }
}

/**
 * Shift+arrows: the selection from the frame the cursor left (`from`, or the selection's other end
 * when the cursor is on one of its ends) to the frame it reaches (`to`), both included.
 */
function selectByKey(from, to) {
  const sel = timeline.selection;
  let anchor = from;
  if (sel && from === sel.end - 1) anchor = sel.start;
  else if (sel && from === sel.start) anchor = sel.end - 1;
  const next = { start: Math.min(anchor, to), end: Math.max(anchor, to) + 1 };
  timeline.setSelection(next);
  updateSelection(next);
}

/** Keyboard editing: nudges the active control at the cursor with the brush (`big`: shift). */
function nudge(sign, big) {
  const doc = app.doc, k = timeline.active, f = Math.round(timeline.cursor);
  if (!editable(k, 2000)) return;
  stop();
  const v0 = doc.target[f * doc.K + k];
  const brush = new Brush(doc, k, f, v0, Number($('brush-width').value));
  brush.move(v0 + (big ? 0.2 : 0.05) * sign);
  brush.finish();
  timeline.refit();
  scheduleSend();
}

// Files: picker and drag-and-drop anywhere on the page ------------------------------------------
$('file-input').addEventListener('change', (e) => {
  const f = e.target.files[0];
  if (f) loadFile(f);
  e.target.value = '';
});
document.addEventListener('dragover', (e) => { e.preventDefault(); $('drop-hint').classList.add('dragover'); });
document.addEventListener('dragleave', () => $('drop-hint').classList.remove('dragover'));
document.addEventListener('drop', (e) => {
  e.preventDefault();
  $('drop-hint').classList.remove('dragover');
  const f = e.dataTransfer?.files?.[0];
  if (f) loadFile(f);
});

$('play').innerHTML = ICONS.play;
for (const d of DEMOS) $('demo-select').append(new Option(d.label, d.id));
$('demo-load').addEventListener('click', () => loadDemo($('demo-select').value));

// Start: the model description, so a missing service is reported before the user picks a file;
// retried every 2 s while the service is unreachable or still loading its bundle.
function startup(first = true) {
  clearTimeout(app.startupTimer);
  ensureModel().then(async (m) => {
    setConn('idle', `service ready · ${m.info.name ?? 'model'} @ ${m.fps} fps`);
    // The neutral face until an animation is open.
    face.setGeometry(m.geometry);
    if (m.geometry) {
      const J = m.geometry.channels.length;
      face.draw(new Float32Array(J), J, 0, Int32Array.from(m.geometry.channels, (_, j) => j), 'neutral');
    }
    await setupMesh();
  }).catch((e) => {
    // A missing key waits for the user; anything else is retried (service starting or down).
    if (e instanceof AuthError) return;
    if (first) say(e.message, 'error');
    app.startupTimer = setTimeout(() => startup(false), 2000);
  });
}

// 3-D face -----------------------------------------------------------------------------------------
/** Shows the rig's mesh when the service has one (GET /v1/rig) and WebGL works; else the 2-D face. */
async function setupMesh() {
  if (app.rig !== undefined) return;
  try {
    app.rig = await loadRig();
  } catch (e) {
    if (e instanceof AuthError) throw e;
    app.rig = null;
    return faceNote(`The service's rig could not be read (${e.message}): showing the landmark drawing.`);
  }
  if (!app.rig) return; // no --rig-dir: the landmark drawing is the preview
  const mesh = new MeshPreview($('face3d'));
  if (!mesh.ok) return faceNote('WebGL is not available in this browser: showing the 2-D landmark drawing instead of the 3-D face.');
  mesh.setRig(app.rig);
  mesh.onLost = () => {
    setFaceView('landmarks');
    $('face-view-row').hidden = true;
    faceNote('The WebGL context was lost: showing the 2-D landmark drawing.');
  };
  app.face3d = mesh;
  $('face-view-row').hidden = false;
  $('face3d').title = `${app.rig.info.vertices} vertices, ${app.rig.info.shapes.length} blendshapes · ${mesh.renderer()}`;
  setFaceView('mesh');
}
function faceNote(text) {
  $('face-note').textContent = text;
  $('face-note').hidden = false;
}
function setFaceView(view) {
  app.faceView = view === 'mesh' && app.face3d ? 'mesh' : 'landmarks';
  $('face-view').value = app.faceView;
  $('face3d').hidden = app.faceView !== 'mesh';
  $('face-label').hidden = app.faceView !== 'mesh';
  $('face').hidden = app.faceView === 'mesh';
  if (app.doc) render();
  else if (app.faceView === 'mesh') {
    app.face3d.drawNeutral();
    $('face-label').textContent = 'neutral';
  }
}
$('face-view').addEventListener('change', () => setFaceView($('face-view').value));
app.faceView = 'landmarks';

// API key --------------------------------------------------------------------------------------------
/** Says why the service refused, shows the key field and puts the focus there. */
function showAuth(e) {
  setConn('lost', e.status === 403 ? 'origin not allowed' : e.hadKey ? 'API key refused' : 'API key needed');
  // Once per distinct refusal, not at every retry.
  if (app.lastAuth !== e.message || !document.querySelector('.msg.error')) say(e.message, 'error');
  app.lastAuth = e.message;
  if (e.status !== 403) {
    $('key-form').hidden = false;
    if (document.activeElement?.tagName !== 'INPUT') $('api-key').focus();
  }
}
$('key-form').addEventListener('submit', (e) => {
  e.preventDefault();
  setApiKey($('api-key').value);
  $('api-key').value = '';
  $('api-key').placeholder = apiKey() ? 'key set for this tab' : 'required by this service';
  app.lastAuth = null;
  for (const m of document.querySelectorAll('.msg.error')) m.remove();
  // Start over with the key: the model, the rig, and a session that was refused.
  startup();
  if (app.session && app.session.state !== 'open' && app.session.openMsg) app.session.connect();
  if (app.pending && app.pending.session.state !== 'open' && app.pending.session.openMsg) app.pending.session.connect();
});
if (apiKey()) {
  $('key-form').hidden = false;
  $('api-key').placeholder = 'key set for this tab';
}
startup();
app.loadDemo = loadDemo;
app.loadFile = loadFile;
app.exportAs = exportAs;
updateButtons();
