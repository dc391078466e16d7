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
      const v = Number(row[c]);
      if (!Number.isFinite(v)) throw new BadFile(`frame ${t}, channel ${names[c]}: not a number (${row[c]})`);
      frames[t * C + c] = v;
    }
  });
  return { fps, names: names.map(String), frames, timecodes };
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
 * Frame rate from Live Link Face timecodes: the timecode rate is one more than the largest frame
 * number seen, each row's time is seconds + frame / rate, and the fps is the median step (robust to
 * dropped frames). Falls back to 60 when the timecodes say nothing usable.
 */
export function fpsFromTimecodes(timecodes) {
  const parsed = timecodes.map(parseTimecode);
  if (parsed.some((p) => p === null)) return null;
  const rate = Math.round(Math.max(...parsed.map((p) => Math.floor(p[1])))) + 1;
  if (rate < 2) return null;
  const times = parsed.map(([s, f]) => s + f / rate);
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
  const lines = text.split(/\r?\n/).filter((l) => l.trim() !== '');
  if (lines.length < 3) throw new BadFile('CSV has no data rows (need a header and at least two frames)');
  const header = lines[0].split(',').map((h) => h.trim());
  const tcCol = header.findIndex((h) => h.toLowerCase() === 'timecode');
  const skip = new Set(header.map((h, i) => (/^blendshapecount$/i.test(h) || i === tcCol ? i : -1)));
  const keep = header.map((_, i) => i).filter((i) => !skip.has(i));
  if (keep.length === 0) throw new BadFile('CSV header has no blendshape columns');
  if (!header.some((h) => /^(eyeblinkleft|jawopen)$/i.test(h))) {
    throw new BadFile('this CSV does not look like a Live Link Face export (no JawOpen / EyeBlinkLeft column)');
  }
  const rows = [];
  const timecodes = tcCol >= 0 ? [] : null;
  const kept = [lines[0]];
  let dropped = 0;
  const countCol = header.findIndex((h) => /^blendshapecount$/i.test(h));
  for (let i = 1; i < lines.length; i++) {
    const cells = lines[i].split(',');
    if (cells.length !== header.length) {
      // Live Link Face writes `timecode,0` for frames the tracker lost: no values to edit.
      if (countCol >= 0 && cells.length <= countCol + 1 && Number(cells[countCol]) === 0) {
        dropped++;
        continue;
      }
      throw new BadFile(`CSV line ${i + 1} has ${cells.length} cells, the header has ${header.length}`);
    }
    rows.push(keep.map((k) => cells[k]));
    kept.push(lines[i]);
    if (timecodes) timecodes.push(cells[tcCol].trim());
  }
  const fps = (timecodes && fpsFromTimecodes(timecodes)) || 60;
  const anim = fromRows(fps, keep.map((k) => header[k]), rows, timecodes);
  // The text to send: the file itself, or without the lost frames (the service resamples by time).
  anim.csv = dropped ? kept.join('\n') + '\n' : text;
  anim.dropped = dropped;
  return anim;
}

/** Parses a file by content (CSV or JSON), whatever its extension says. */
export function parseFile(text) {
  const head = text.trimStart();
  if (head.startsWith('{')) return parseJSON(text);
  if (head.length === 0) throw new BadFile('the file is empty');
  return parseCSV(text);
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
  const secs = t / fps;
  const s = Math.floor(secs);
  const f = (secs - s) * rate;
  const p2 = (n) => String(n).padStart(2, '0');
  const ff = Math.floor(f);
  const ms = String(Math.round((f - ff) * 1000)).padStart(3, '0');
  return `${p2(Math.floor(s / 3600))}:${p2(Math.floor(s / 60) % 60)}:${p2(s % 60)}:${p2(ff)}.${ms}`;
}
