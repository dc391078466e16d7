// Independent checks of exported animations: a small Live Link Face CSV reader and the control
// measurement of models/BUNDLE.md (pose = neutral + Σ w_j · deltas_j; control = mean pair distance),
// written again here rather than imported from the page, so a bug in the page cannot hide itself.

import fs from 'node:fs';

/** Reads Live Link Face CSV text: `{names, rows}` with names as in the header (Timecode and the count dropped). */
export function readCSV(text) {
  const lines = text.split(/\r?\n/).filter((l) => l.trim() !== '');
  const header = lines[0].split(',').map((h) => h.trim());
  const keep = header.map((h, i) => i).filter((i) => !/^(timecode|blendshapecount)$/i.test(header[i]));
  const rows = lines.slice(1).map((l) => {
    const cells = l.split(',');
    if (cells.length !== header.length) throw new Error(`ragged CSV row: ${cells.length} cells, header ${header.length}`);
    return keep.map((i) => Number(cells[i]));
  });
  const timecodes = header[0].toLowerCase() === 'timecode' ? lines.slice(1).map((l) => l.split(',')[0]) : null;
  return { names: keep.map((i) => header[i]), rows, timecodes };
}

const key = (name) => name.toLowerCase();

/** Loads bundle.json: closure thresholds, receptive field, geometry and control pairs. */
export function loadBundle(dir) {
  // Python's json writes NaN / Infinity for undefined statistics (evaluation tables): read them as null.
  const text = fs.readFileSync(`${dir}/bundle.json`, 'utf8').replace(/(?<=[:\[,]\s*)-?(NaN|Infinity)\b/g, 'null');
  const b = JSON.parse(text);
  const rows = new Map(b.geometry.landmarks.map((l) => [l.landmark, l]));
  const pairs = new Map(b.controls.map((c) => [c.id, c.pairs]));
  /** Control `id` on one frame given a name → weight lookup. */
  const control = (id, weightOf) => {
    const pos = (lm) => {
      const l = rows.get(lm);
      const p = [...l.neutral];
      b.geometry.channels.forEach((ch, j) => {
        const w = weightOf(ch);
        if (w) for (let a = 0; a < 3; a++) p[a] += w * l.deltas[j][a];
      });
      return p;
    };
    const ds = pairs.get(id).map(([a, c]) => Math.hypot(...pos(a).map((v, i) => v - pos(c)[i])));
    return ds.reduce((s, d) => s + d, 0) / ds.length;
  };
  return { json: b, control };
}

/** Name → column lookup for an exported or input animation (case-insensitive: Pascal or camel). */
export function columns(names) {
  const m = new Map(names.map((n, i) => [key(n), i]));
  return (name) => m.get(key(name));
}

/** Control `id` per frame of rows. */
export function controlCurve(bundle, names, rows, id) {
  const col = columns(names);
  const idx = bundle.json.geometry.channels.map((ch) => col(ch));
  const chIndex = new Map(bundle.json.geometry.channels.map((ch, j) => [ch, j]));
  return rows.map((row) => bundle.control(id, (ch) => {
    const c = idx[chIndex.get(ch)];
    return c === undefined ? 0 : row[c];
  }));
}

/**
 * Frames whose weights differ between two animations (matched by name). Values are compared as f32
 * and, with `tol`, up to the printing precision of a CSV writer (10 decimals in Live Link Face).
 */
export function differingFrames(namesA, rowsA, namesB, rowsB, tol = 0) {
  const colB = columns(namesB);
  const map = namesA.map((n) => colB(n));
  if (map.some((c) => c === undefined)) throw new Error(`columns missing from the export: ${namesA.filter((_, i) => map[i] === undefined)}`);
  if (rowsA.length !== rowsB.length) throw new Error(`frame count changed: ${rowsA.length} → ${rowsB.length}`);
  const out = [];
  for (let t = 0; t < rowsA.length; t++) {
    if (map.some((c, i) => Math.abs(Math.fround(rowsA[t][i]) - Math.fround(rowsB[t][c])) > tol)) out.push(t);
  }
  return out;
}
