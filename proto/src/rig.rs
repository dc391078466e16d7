//! The reference rig the editor draws: `GET /v1/rig` (a JSON description) and
//! `GET /v1/rig/geometry` (the mesh and its blendshapes, binary).
//!
//! # Binary layout of `GET /v1/rig/geometry` (`application/octet-stream`)
//!
//! Little-endian throughout, every field 4 bytes wide (so a client can view the body as typed
//! arrays without copying):
//!
//! ```text
//! magic  "FRIG" (4 bytes)   version u32 (= 1)
//! V u32 (vertices)   F u32 (triangles)   S u32 (shapes)
//! neutral   f32 × 3V        x y z per vertex, metres
//! triangles u32 × 3F        0-based vertex indices, counter-clockwise seen from the front
//! S times, in the order of RigInfo::shapes:
//!   n u32                   vertices this shape moves
//!   indices u32 × n         ascending vertex indices
//!   deltas  f32 × 3n        x y z displacement (shape − neutral) of each, metres
//! ```
//!
//! A pose is `neutral + Σ_s w_s · delta_s`, `w_s` the weight of channel `shapes[s]`. Shapes are
//! sparse because a blendshape moves a fraction of the face (about half the size of dense deltas
//! on the ARKit rig).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Body of `GET /v1/rig`: what the rig is, and where its geometry is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RigInfo {
    /// Number of vertices of the neutral mesh (every shape has as many).
    pub vertices: u32,
    /// Number of triangles.
    pub triangles: u32,
    /// Blendshape names in ARKit camelCase (the animation channels that drive them), in the order
    /// of the binary geometry.
    pub shapes: Vec<String>,
    /// Unit of positions and deltas (`m`).
    pub units: String,
    /// Axes of the rig's frame: +x the face's own left, +y up, +z out of the face.
    pub axes: String,
    /// Smallest x, y, z of the neutral mesh (to frame a camera).
    pub bounds_min: [f32; 3],
    /// Largest x, y, z of the neutral mesh.
    pub bounds_max: [f32; 3],
    /// Where the geometry is (`/v1/rig/geometry`).
    pub geometry: String,
    /// Size of the geometry body in bytes.
    pub geometry_bytes: u64,
}

/// The mesh and its sparse blendshape deltas, as `GET /v1/rig/geometry` carries them.
#[derive(Debug, Clone, PartialEq)]
pub struct RigGeometry {
    /// x y z per vertex (3V values).
    pub neutral: Vec<f32>,
    /// Three vertex indices per triangle (3F values).
    pub triangles: Vec<u32>,
    /// One per shape, in the order of [`RigInfo::shapes`].
    pub shapes: Vec<SparseDelta>,
}

/// The vertices one blendshape moves, and by how much.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SparseDelta {
    /// Ascending vertex indices.
    pub indices: Vec<u32>,
    /// x y z displacement per index (3n values).
    pub deltas: Vec<f32>,
}

impl RigGeometry {
    /// The first four bytes of the body.
    pub const MAGIC: [u8; 4] = *b"FRIG";
    /// Layout version.
    pub const VERSION: u32 = 1;
    /// Size of the header in bytes (magic, version, V, F, S).
    pub const HEADER: usize = 20;

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.neutral.len() / 3
    }

    /// Size of [`RigGeometry::encode`]'s output, in bytes.
    pub fn encoded_len(&self) -> usize {
        let shapes: usize = self
            .shapes
            .iter()
            .map(|s| 4 + 4 * (s.indices.len() + s.deltas.len()))
            .sum();
        Self::HEADER + 4 * (self.neutral.len() + self.triangles.len()) + shapes
    }

    /// Encodes to the layout in the module docs.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.encoded_len());
        out.extend_from_slice(&Self::MAGIC);
        let (v, f, s) = (
            self.vertex_count(),
            self.triangles.len() / 3,
            self.shapes.len(),
        );
        put_u32s(&mut out, &[Self::VERSION, len32(v), len32(f), len32(s)]);
        put_f32s(&mut out, &self.neutral);
        put_u32s(&mut out, &self.triangles);
        for shape in &self.shapes {
            put_u32s(&mut out, &[len32(shape.indices.len())]);
            put_u32s(&mut out, &shape.indices);
            put_f32s(&mut out, &shape.deltas);
        }
        out
    }

    /// Decodes the layout in the module docs; `None` when the magic, version or any length does
    /// not match, or an index is out of range.
    pub fn decode(bytes: &[u8]) -> Option<Self> {
        let mut r = Reader { bytes, at: 0 };
        if r.take(4)? != Self::MAGIC || r.u32()? != Self::VERSION {
            return None;
        }
        let (v, f, s) = (r.u32()? as usize, r.u32()? as usize, r.u32()? as usize);
        let neutral = r.f32s(v.checked_mul(3)?)?;
        let triangles = r.u32s(f.checked_mul(3)?)?;
        let mut shapes = Vec::new();
        for _ in 0..s {
            let n = r.u32()? as usize;
            let indices = r.u32s(n)?;
            let deltas = r.f32s(n.checked_mul(3)?)?;
            shapes.push(SparseDelta { indices, deltas });
        }
        let in_range = |i: &u32| (*i as usize) < v;
        let ok = r.at == bytes.len()
            && triangles.iter().all(in_range)
            && shapes.iter().all(|s| s.indices.iter().all(in_range));
        ok.then_some(Self {
            neutral,
            triangles,
            shapes,
        })
    }
}

fn put_u32s(out: &mut Vec<u8>, values: &[u32]) {
    values
        .iter()
        .for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
}

fn put_f32s(out: &mut Vec<u8>, values: &[f32]) {
    values
        .iter()
        .for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
}

fn len32(n: usize) -> u32 {
    u32::try_from(n).expect("rig sizes fit in u32")
}

/// A cursor over the body; every read is length-checked.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Option<&[u8]> {
        let end = self.at.checked_add(n)?;
        let out = self.bytes.get(self.at..end)?;
        self.at = end;
        Some(out)
    }

    fn u32(&mut self) -> Option<u32> {
        self.take(4)?.try_into().ok().map(u32::from_le_bytes)
    }

    fn words(&mut self, n: usize) -> Option<impl Iterator<Item = [u8; 4]> + '_> {
        let body = self.take(n.checked_mul(4)?)?;
        Some(body.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]))
    }

    fn u32s(&mut self, n: usize) -> Option<Vec<u32>> {
        Some(self.words(n)?.map(u32::from_le_bytes).collect())
    }

    fn f32s(&mut self, n: usize) -> Option<Vec<f32>> {
        Some(self.words(n)?.map(f32::from_le_bytes).collect())
    }
}
