// The reference rig for the 3-D face: GET /v1/rig (JSON) and GET /v1/rig/geometry (binary).
//
// Layout of the geometry (proto/src/rig.rs), little-endian, every field 4 bytes:
//   "FRIG", u32 version (1), u32 V, u32 F, u32 S,
//   f32 × 3V neutral (m), u32 × 3F triangles,
//   S × (u32 n, u32 × n ascending vertex indices, f32 × 3n deltas (m)), in the order of info.shapes.
// Every array is a view on the fetched buffer (no copy).

import { apiFetch } from './api.js';

const LITTLE_ENDIAN = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

/** Decodes a geometry body; throws an Error naming what does not match. */
export function decodeRig(buf, info = null) {
  if (!LITTLE_ENDIAN) throw new Error('this browser is big-endian: the rig geometry cannot be viewed');
  const dv = new DataView(buf);
  const need = (n) => {
    if (off + n > buf.byteLength) throw new Error(`the rig geometry ends early (${buf.byteLength} bytes)`);
  };
  let off = 0;
  need(20);
  const magic = String.fromCharCode(...new Uint8Array(buf, 0, 4));
  if (magic !== 'FRIG' || dv.getUint32(4, true) !== 1) throw new Error(`not a version-1 rig geometry (${magic})`);
  const V = dv.getUint32(8, true), F = dv.getUint32(12, true), S = dv.getUint32(16, true);
  off = 20;
  const take = (Type, n) => {
    need(4 * n);
    const a = new Type(buf, off, n);
    off += 4 * n;
    return a;
  };
  const neutral = take(Float32Array, 3 * V);
  const triangles = take(Uint32Array, 3 * F);
  const shapes = [];
  for (let s = 0; s < S; s++) {
    need(4);
    const n = dv.getUint32(off, true);
    off += 4;
    shapes.push({ name: info?.shapes?.[s] ?? `shape${s}`, indices: take(Uint32Array, n), deltas: take(Float32Array, 3 * n) });
  }
  if (off !== buf.byteLength) throw new Error(`the rig geometry has ${buf.byteLength - off} bytes too many`);
  if (triangles.some((i) => i >= V) || shapes.some((s) => s.indices.some((i) => i >= V))) throw new Error('the rig geometry refers to a vertex it does not have');
  if (info && (info.vertices !== V || info.triangles !== F || info.shapes.length !== S)) {
    throw new Error(`GET /v1/rig says ${info.vertices} vertices, ${info.triangles} triangles, ${info.shapes.length} shapes; the geometry has ${V}, ${F}, ${S}`);
  }
  return { V, F, neutral, triangles, shapes };
}

/** The rig, or null when the service has none (404). Throws AuthError on 401/403, Error otherwise. */
export async function loadRig(base = '') {
  const res = await apiFetch(`${base}/v1/rig`);
  if (res.status === 404) return null;
  if (!res.ok) throw new Error(`GET /v1/rig answered ${res.status}`);
  const info = await res.json();
  const geo = await apiFetch(`${base}${info.geometry}`);
  if (!geo.ok) throw new Error(`GET ${info.geometry} answered ${geo.status}`);
  return { info, ...decodeRig(await geo.arrayBuffer(), info) };
}
