// Animations in the browser: parsing Live Link Face CSV and JSON files, and the in-memory layout.
//
// An animation is `{fps, names, frames, timecodes}`: `frames` is one Float32Array of T×C values,
// row-major (frame t, channel c at t*C + c), which keeps a 10-minute 60 fps take (36 000 × 61) in a
// single 9 MB buffer instead of 36 000 small arrays.

/** Thrown for a file the editor cannot read; `message` is meant for the user. */
export class BadFile extends Error {}

/** Builds an animation from row arrays (validates shape and values). */
export function fromRows(fps, names, rows, timecodes = null) {
  // The service's bounds (`fps` in the OpenAPI document): refused here, before any upload.
  if (!(fps >= 1 && fps <= 1000)) throw new BadFile(`frame rate must be 1 to 1000 frames per second (got ${fps})`);
  if (!Array.isArray(names) || names.length === 0) throw new BadFile('no channel names');
  const blank = names.findIndex((n) => String(n).trim() === '');
  if (blank >= 0) throw new BadFile(`channel ${blank + 1} has no name`);
  if (!Array.isArray(rows) || rows.length < 2) throw new BadFile('an animation needs at least two frames');
  const C = names.length;
  const frames = new Float32Array(rows.length * C);
  rows.forEach((row, t) => {
    if (!Array.isArray(row) || row.length !== C) {
      throw new BadFile(`frame ${t} has ${row?.length ?? 0} values, expected ${C} (one per channel)`);
    }
    for (let c = 0; c < C; c++) {
      const v = cellValue(row[c]);
      if (v === null) throw new BadFile(`frame ${t}, channel ${names[c]}: not a number (${JSON.stringify(row[c]) ?? row[c]})`);
      frames[t * C + c] = v;
    }
  });
  return { fps, names: names.map(String), frames, timecodes, times: frameTimes(timecodes) };
}

/**
 * A JSON number, or a CSV cell's text, as a finite number; null otherwise. `Number` alone would
 * read '' and null as 0, a value the service refuses.
 */
function cellValue(x) {
  if (typeof x === 'number') return Number.isFinite(x) ? x : null;
  if (typeof x !== 'string' || x.trim() === '') return null;
  const v = Number(x);
  return Number.isFinite(v) ? v : null;
}

/** Number of frames. */
export const frameCount = (anim) => anim.frames.length / anim.names.length;

/** Parses the editor's JSON layout `{"fps", "names", "frames": [[...], ...]}`. */
export function parseJSON(text) {
  let doc;
  try {
    doc = JSON.parse(text);
  } catch (e) {
    throw new BadFile(`not valid JSON: ${e.message}`);
  }
  if (Array.isArray(doc)) throw new BadFile('this JSON is an array: the editor takes an object {"fps", "names", "frames": [[...], ...]}');
  if (!doc || typeof doc !== 'object' || !('frames' in doc) || !('names' in doc)) {
    throw new BadFile('JSON must be an object with "fps", "names" and "frames"');
  }
  return fromRows(Number(doc.fps), doc.names, doc.frames, doc.timecodes ?? null);
}

// "HH:MM:SS:FF.mmm" → [seconds without frames, frame number with fraction]
function parseTimecode(tc) {
  const m = /^(\d+):(\d+):(\d+)[:;.](\d+(?:\.\d+)?)$/.exec(tc.trim());
  if (!m) return null;
  return [Number(m[1]) * 3600 + Number(m[2]) * 60 + Number(m[3]), Number(m[4])];
}

/**
 * Seconds of each timecode: the timecode rate is one more than the largest frame number seen, and a
 * row's time is seconds + frame / rate. Null when a timecode does not parse or the rate says nothing.
 */
function timecodeSeconds(timecodes) {
  const parsed = timecodes.map(parseTimecode);
  if (parsed.length === 0 || parsed.some((p) => p === null)) return null;
  const rate = Math.round(parsed.reduce((m, p) => Math.max(m, Math.floor(p[1])), 0)) + 1;
  if (rate < 2) return null;
  return parsed.map(([s, f]) => s + f / rate);
}

/**
 * Each frame's time in seconds from the first, from the timecodes (so the editor shows a take's
 * own timing: tracking-lost rows leave a gap between the frames around them). Null without
 * usable timecodes, or when they do not increase (the frame index is the time then).
 */
export function frameTimes(timecodes) {
  if (!Array.isArray(timecodes) || timecodes.length < 2) return null;
  const secs = timecodeSeconds(timecodes.map(String));
  if (!secs || secs.some((s, i) => i > 0 && !(s > secs[i - 1]))) return null;
  return Float64Array.from(secs, (s) => s - secs[0]);
}

/** Time in seconds of (fractional) frame f of `anim`, from its first frame. */
export function timeAt(anim, f) {
  const { times } = anim;
  if (!times) return f / anim.fps;
  if (f <= 0) return f / anim.fps;
  const last = times.length - 1;
  if (f >= last) return times[last] + (f - last) / anim.fps;
  const i = Math.floor(f);
  return times[i] + (f - i) * (times[i + 1] - times[i]);
}

/** The (fractional) frame of `anim` at time s (seconds from its first frame): `timeAt`'s inverse. */
export function frameAtTime(anim, s) {
  const { times } = anim;
  if (!times) return s * anim.fps;
  if (s <= 0) return s * anim.fps;
  const last = times.length - 1;
  if (s >= times[last]) return last + (s - times[last]) * anim.fps;
  let lo = 0, hi = last; // times[lo] <= s < times[hi]
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (times[mid] <= s) lo = mid;
    else hi = mid;
  }
  return lo + (s - times[lo]) / (times[hi] - times[lo]);
}

/**
 * The frame on screen at time s of the take's clock: the last one whose time has come, so a gap of
 * lost tracking holds the frame before it until the clock reaches the one after it.
 */
export function frameShownAt(anim, s) {
  // The tolerance keeps a frame's own time on that frame (f / fps · fps may fall an ulp short).
  const f = Math.floor(frameAtTime(anim, s) + 1e-6);
  return Math.min(frameCount(anim) - 1, Math.max(0, f));
}

/**
 * Time from frame a to frame b (integers) in frame periods of the take's rate: b − a without a gap
 * between them. Timecodes are decimal and read in binary: within 1e-6 of a whole number of periods
 * is that number, so the tools give a gap-free take exactly what frame counts gave it.
 */
export function periodsBetween(anim, a, b) {
  if (!anim.times) return b - a;
  const p = (anim.times[b] - anim.times[a]) * anim.fps;
  return Math.abs(p - Math.round(p)) < 1e-6 ? Math.round(p) : p;
}

/**
 * How many frames on one side of frame f (`dir` −1 before it, +1 after it) lie within `periods`
 * frame periods of it on the take's clock, to the nearest period (timecodes rounded to the ms still
 * count as on time). A gap of lost tracking longer than what is left is never reached across.
 */
export function framesWithin(anim, f, periods, dir) {
  const T = frameCount(anim);
  let n = 0;
  for (let t = f + dir; t >= 0 && t < T && Math.abs(periodsBetween(anim, f, t)) <= periods + 0.5; t += dir) n++;
  return n;
}

/**
 * Seconds a selection [start, end) of frames lasts: from its first frame to one frame period past
 * its last (a tracking gap after the last selected frame is not part of it).
 */
export const selectionSeconds = (anim, { start, end }) => timeAt(anim, end - 1) - timeAt(anim, start) + 1 / anim.fps;

/** Duration of the take in seconds (first frame to one frame past the last). */
export const duration = (anim) => timeAt(anim, frameCount(anim) - 1) + 1 / anim.fps;

/** Gaps in the take's timing: `{frame, seconds}` where frame `frame` comes `seconds` after the one before, more than 1.5 frames. */
export function timingGaps(anim) {
  const { times } = anim;
  if (!times) return [];
  const gaps = [];
  for (let i = 1; i < times.length; i++) {
    if (times[i] - times[i - 1] > 1.5 / anim.fps) gaps.push({ frame: i, seconds: times[i] - times[i - 1] });
  }
  return gaps;
}

/**
 * Frame rate from Live Link Face timecodes: the median step between rows' times (robust to
 * dropped frames). Null when the timecodes say nothing usable (the caller falls back to 60).
 */
export function fpsFromTimecodes(timecodes) {
  const times = timecodeSeconds(timecodes);
  if (!times) return null;
  const steps = [];
  for (let i = 1; i < times.length; i++) if (times[i] > times[i - 1]) steps.push(times[i] - times[i - 1]);
  if (steps.length === 0) return null;
  steps.sort((a, b) => a - b);
  const fps = 1 / steps[Math.floor(steps.length / 2)];
  // Snap to the common rates when within 0.5%: timecode frame fractions are rounded to the ms.
  const near = [24, 25, 29.97, 30, 50, 59.94, 60, 120].sort((a, b) => Math.abs(fps - a) - Math.abs(fps - b))[0];
  return Math.abs(fps - near) / near < 0.005 ? near : Math.round(fps * 100) / 100;
}

/** Parses a Live Link Face CSV export (columns read by name; Timecode and BlendShapeCount dropped). */
export function parseCSV(text) {
  const lines = text.split(/\r?\n/);
  const first = lines.findIndex((l) => l.trim() !== '');
  if (first < 0 || lines.filter((l) => l.trim() !== '').length < 3) {
    throw new BadFile('CSV has no data rows (need a header and at least two frames)');
  }
  const header = csvFields(lines[first]).map((h) => h.trim());
  // A comma at the end of every line (some spreadsheets write one): a column without a name.
  const blank = header.findIndex((h) => h === '');
  if (blank >= 0) {
    throw new BadFile(blank === header.length - 1
      ? `CSV line ${first + 1} ends with a comma: the header has a column without a name after ${header[blank - 1] || 'the last one'} (a trailing comma on each line? remove it)`
      : `CSV line ${first + 1}, column ${blank + 1}: the header has a column without a name`);
  }
  const tcCol = header.findIndex((h) => h.toLowerCase() === 'timecode');
  const skip = new Set(header.map((h, i) => (/^blendshapecount$/i.test(h) || i === tcCol ? i : -1)));
  const keep = header.map((_, i) => i).filter((i) => !skip.has(i));
  if (!header.some((h) => /^(eyeblinkleft|jawopen)$/i.test(h))) throw new BadFile(notLiveLinkFace(lines[first]));
  const rows = [];
  const timecodes = tcCol >= 0 ? [] : null;
  let dropped = 0;
  const countCol = header.findIndex((h) => /^blendshapecount$/i.test(h));
  for (let i = first + 1; i < lines.length; i++) {
    if (lines[i].trim() === '') continue;
    const cells = csvFields(lines[i]);
    if (cells.length !== header.length) {
      // Live Link Face writes `timecode,0` for frames the tracker lost: no values to edit. The
      // service reads them the same way (frame indices skip them) and writes them back on export.
      if (countCol >= 0 && cells.length <= countCol + 1 && Number(cells[countCol]) === 0) {
        dropped++;
        continue;
      }
      throw new BadFile(`CSV line ${i + 1} has ${cells.length} cells, the header has ${header.length}`);
    }
    rows.push(keep.map((k) => csvCell(cells[k], i + 1, header[k])));
    if (timecodes) timecodes.push(cells[tcCol].trim());
  }
  const fps = (timecodes && fpsFromTimecodes(timecodes)) || 60;
  const anim = fromRows(fps, keep.map((k) => header[k]), rows, timecodes);
  // The file itself goes to the service: its CSV answers keep the text, lost rows included.
  anim.csv = text;
  anim.dropped = dropped;
  return anim;
}

/**
 * The fields of one CSV line, RFC 4180 quotes read (`"JawOpen"` is JawOpen, `"a,b"` one field,
 * `""` a quote inside one); a line without quotes is split at its commas.
 */
export function csvFields(line) {
  if (!line.includes('"')) return line.split(',');
  const out = [];
  let field = '', quoted = false;
  for (let i = 0; i < line.length; i++) {
    const ch = line[i];
    if (quoted) {
      if (ch === '"' && line[i + 1] === '"') { field += '"'; i++; }
      else if (ch === '"') quoted = false;
      else field += ch;
    } else if (ch === '"') quoted = true;
    else if (ch === ',') { out.push(field); field = ''; }
    else field += ch;
  }
  out.push(field);
  return out;
}

/** A CSV cell as a number; refused with its line and column, as the service would refuse it. */
function csvCell(cell, line, column) {
  const v = cellValue(cell);
  if (v === null) {
    throw new BadFile(cell.trim() === '' ? `CSV line ${line}, column ${column}: empty cell (a number is needed)`
      : `CSV line ${line}, column ${column}: not a number (${cell.trim()})`);
  }
  return v;
}

/** Why a header is not Live Link Face's, with a hint when another separator is the likely cause. */
function notLiveLinkFace(headerLine) {
  const sep = [[';', 'semicolons'], ['\t', 'tabs']].find(([c]) => headerLine.split(c).some((h) => /^\s*(eyeblinkleft|jawopen)\s*$/i.test(h)));
  if (sep) return `this CSV separates its cells with ${sep[1]}; Live Link Face CSV uses commas (export it again with commas, or replace the separators)`;
  return 'this CSV does not look like a Live Link Face export (no JawOpen / EyeBlinkLeft column)';
}

/** Parses a file by content (CSV or JSON), whatever its extension says. */
export function parseFile(text) {
  const head = text.trimStart();
  if (head.startsWith('{') || head.startsWith('[')) return parseJSON(text);
  if (head.length === 0) throw new BadFile('the file is empty');
  return parseCSV(text);
}

/** The animation as the service's JSON body, timecodes included when it has them. */
export function toJSON(anim) {
  return { fps: anim.fps, names: anim.names, frames: toRows(anim), ...(anim.timecodes ? { timecodes: anim.timecodes } : {}) };
}

// Bytes of an `open` message besides its animation (type, options), with room to spare.
const OPEN_ENVELOPE = 512;

/** UTF-8 bytes of `value` as JSON (what it weighs inside a WebSocket message). */
const jsonBytes = (value) => new Blob([JSON.stringify(value)]).size;

/**
 * The animation of a session's `open` message, `{csv}` or `{animation}`, sized against the
 * service's limits (`limits` of GET /v1/version). The file's CSV text goes whenever the message
 * fits `max_body_bytes`: the service's CSV answers then keep the file's text and its lost rows.
 * A CSV too large for that goes as JSON when JSON fits (`viaJSON`: its CSV exports rewrite every
 * cell). A take over `max_frames`, or too large either way, is refused here with the numbers.
 * Without limits (a service older than them) the CSV goes, and the service says if it is too much.
 */
export function openBody(anim, csv, limits) {
  const T = frameCount(anim);
  const maxFrames = limits?.max_frames, maxBytes = limits?.max_body_bytes;
  if (maxFrames && T > maxFrames) throw new BadFile(`the take has ${T} frames; this service takes at most ${maxFrames} in one animation`);
  if (csv !== null && (!maxBytes || jsonBytes(csv) + OPEN_ENVELOPE <= maxBytes)) return { csv };
  const animation = toJSON(anim);
  if (!maxBytes) return { animation };
  const bytes = jsonBytes(animation) + OPEN_ENVELOPE;
  if (bytes <= maxBytes) return { animation, viaJSON: csv !== null };
  const [need, most] = sizes(bytes, maxBytes);
  throw new BadFile(`the take needs a ${need} message; this service takes at most ${most} (its --max-body-bytes)`);
}

/** Two sizes in MiB, or in bytes where MiB to one decimal would show them the same. */
function sizes(a, b) {
  const mib = (n) => `${(n / 2 ** 20).toFixed(1)} MiB`;
  return mib(a) === mib(b) ? [`${a} bytes`, `${b} bytes`] : [mib(a), mib(b)];
}

/**
 * What the user is told when opening a take (`{text, kind}`, or null): its rows where tracking was
 * lost (`dropped`, see `parseCSV`), and whether the take goes as JSON (`viaJSON` of `openBody`).
 * One note for both, since the JSON path is what leaves the lost rows out of a CSV export.
 */
export function openNote(name, dropped, viaJSON) {
  const lost = `${dropped} row(s) where tracking was lost (no values): shown as gaps, not editable`;
  if (viaJSON) {
    return { kind: 'warn', text: `${name} is larger than the service takes as CSV text: it goes as JSON, so a CSV export rewrites every cell`
      + (dropped ? `; its ${lost}, are left out of the export.` : '.') };
  }
  return dropped ? { kind: 'info', text: `${name}: ${lost}, exported as they are.` } : null;
}

/** Row arrays for the wire (JSON): each value the shortest decimal that reads back as the same f32. */
export function toRows(anim) {
  const C = anim.names.length;
  const T = frameCount(anim);
  const rows = new Array(T);
  for (let t = 0; t < T; t++) rows[t] = Array.from(anim.frames.subarray(t * C, (t + 1) * C), shortF32);
  return rows;
}

/** The shortest decimal (6 to 9 significant digits) whose f32 is `v` (an f32 value). */
export function shortF32(v) {
  if (v === 0) return 0;
  for (let p = 6; p < 9; p++) {
    const d = Number(v.toPrecision(p));
    if (Math.fround(d) === v) return d;
  }
  return Number(v.toPrecision(9));
}

/** Live Link Face CSV text (used for the demo takes' download and as an export fallback). */
export function toCSV(anim) {
  const C = anim.names.length;
  const T = frameCount(anim);
  const pascal = anim.names.map((n) => n[0].toUpperCase() + n.slice(1));
  const out = [['Timecode', 'BlendShapeCount', ...pascal].join(',')];
  for (let t = 0; t < T; t++) {
    const tc = anim.timecodes?.[t] ?? synthTimecode(t, anim.fps);
    const vals = Array.from(anim.frames.subarray(t * C, (t + 1) * C), (v) => v.toFixed(10));
    out.push([tc, C, ...vals].join(','));
  }
  return out.join('\n') + '\n';
}

function synthTimecode(t, fps) {
  const rate = Math.round(fps);
  // In thousandths of a timecode frame, rounded once: rounding the fraction alone wrote `FF.1000`.
  const milli = Math.round((t / fps) * rate * 1000);
  const frames = Math.floor(milli / 1000);
  const s = Math.floor(frames / rate);
  const p2 = (n) => String(n).padStart(2, '0');
  const ms = String(milli % 1000).padStart(3, '0');
  return `${p2(Math.floor(s / 3600))}:${p2(Math.floor(s / 60) % 60)}:${p2(s % 60)}:${p2(frames % rate)}.${ms}`;
}
