//! The reference rig the editor draws (`--rig-dir`): a neutral mesh and its blendshapes, read
//! once at start from a directory of OBJ files and checked.
//!
//! The directory holds `Neutral.obj` and one `<shape>.obj` per blendshape, named by the ARKit
//! channel that drives it (`jawOpen.obj`; PascalCase is accepted and read as camelCase). Every
//! shape has the neutral's vertex count, and its faces, when it has any, are the neutral's.
//! A shape's delta is `shape − neutral`; only the vertices it moves are kept (sparse). Other files
//! (`LICENSE`, …) are ignored. See [`obj`] for the OBJ subset that is read.

pub mod obj;

use std::path::{Path, PathBuf};

use crate::pipeline::names::to_camel;

/// Largest OBJ file read, in bytes: a rig file is tens of kilobytes, a typo'd path may not be.
const MAX_OBJ_BYTES: u64 = 64 * 1024 * 1024;

/// Why a rig directory was refused.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Obj {
        path: PathBuf,
        source: obj::ObjError,
    },
    #[error("{path} is larger than {MAX_OBJ_BYTES} bytes")]
    TooLarge { path: PathBuf },
    #[error("{dir} has no Neutral.obj")]
    NoNeutral { dir: PathBuf },
    #[error("{dir} has no blendshape OBJ besides Neutral.obj")]
    NoShapes { dir: PathBuf },
    #[error("{path}: the neutral mesh needs vertices and triangles")]
    EmptyNeutral { path: PathBuf },
    #[error("{path} has {found} vertices, the neutral has {expected}")]
    VertexCount {
        path: PathBuf,
        found: usize,
        expected: usize,
    },
    #[error(
        "{path}: its faces differ from the neutral's (every shape shares the neutral's topology)"
    )]
    Topology { path: PathBuf },
    #[error("{path}: {name:?} is not a channel name (letters and digits only)")]
    BadName { path: PathBuf, name: String },
    #[error("{path}: shape {name:?} appears twice")]
    Duplicate { path: PathBuf, name: String },
}

/// The vertices one blendshape moves.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Shape {
    /// ARKit camelCase channel name (`jawOpen`).
    pub name: String,
    /// Ascending indices of the vertices it moves.
    pub indices: Vec<u32>,
    /// `shape − neutral` of each, metres.
    pub deltas: Vec<[f32; 3]>,
}

/// A loaded, checked rig. Positions in metres; +x is the face's own left, +y up, +z out.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// Neutral vertex positions.
    pub neutral: Vec<[f32; 3]>,
    /// Triangles of the neutral (0-based vertex indices).
    pub triangles: Vec<[u32; 3]>,
    /// Blendshapes, sorted by name.
    pub shapes: Vec<Shape>,
}

impl Rig {
    /// Reads and checks every OBJ of `dir` (blocking; tens of milliseconds for the ARKit rig).
    pub fn load(dir: &Path) -> Result<Rig, RigError> {
        let (neutral_path, shape_paths) = list_objs(dir)?;
        let neutral = read_mesh(&neutral_path)?;
        if neutral.positions.is_empty() || neutral.triangles.is_empty() {
            return Err(RigError::EmptyNeutral { path: neutral_path });
        }
        let mut shapes: Vec<Shape> = Vec::with_capacity(shape_paths.len());
        for (name, path) in shape_paths {
            if shapes.iter().any(|s| s.name.eq_ignore_ascii_case(&name)) {
                return Err(RigError::Duplicate { path, name });
            }
            let mesh = read_mesh(&path)?;
            shapes.push(shape_of(name, &neutral, &mesh, path)?);
        }
        shapes.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(Rig {
            neutral: neutral
                .positions
                .iter()
                .map(|p| p.map(|c| c as f32))
                .collect(),
            triangles: neutral.triangles,
            shapes,
        })
    }

    /// The rig to serve: `explicit` (`--rig-dir`) when given, where a bad one is an error;
    /// otherwise `data_dir/rig/arkit` when it holds a `Neutral.obj`, so that the editor shows the
    /// 3-D face out of the box, where a bad one is only a warning and no rig.
    pub fn discover(explicit: Option<&Path>, data_dir: &Path) -> Result<Option<Rig>, RigError> {
        if let Some(dir) = explicit {
            return Rig::load(dir).map(Some);
        }
        let dir = data_dir.join("rig/arkit");
        if !dir.join("Neutral.obj").is_file() {
            return Ok(None);
        }
        match Rig::load(&dir) {
            Ok(rig) => {
                tracing::info!(dir = %dir.display(), "using the data directory's rig");
                Ok(Some(rig))
            }
            Err(err) => {
                tracing::warn!(dir = %dir.display(), cause = %err, "ignoring the data directory's rig");
                Ok(None)
            }
        }
    }

    /// Smallest and largest x, y, z of the neutral mesh.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.neutral {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        (lo, hi)
    }
}

/// `Neutral.obj` and the other `*.obj` files of `dir` as (camelCase name, path), sorted by path.
fn list_objs(dir: &Path) -> Result<(PathBuf, Vec<(String, PathBuf)>), RigError> {
    let io = |source| RigError::Io {
        path: dir.to_owned(),
        source,
    };
    let mut paths: Vec<PathBuf> = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        let is_obj = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("obj"));
        if is_obj && path.is_file() {
            paths.push(path);
        }
    }
    paths.sort();
    let stem = |p: &Path| {
        p.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let neutral = paths
        .iter()
        .position(|p| stem(p).eq_ignore_ascii_case("neutral"));
    let neutral = neutral
        .map(|i| paths.remove(i))
        .ok_or_else(|| RigError::NoNeutral {
            dir: dir.to_owned(),
        })?;
    if paths.is_empty() {
        return Err(RigError::NoShapes {
            dir: dir.to_owned(),
        });
    }
    let named = paths.into_iter().map(|path| {
        let name = stem(&path);
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric()) {
            return Err(RigError::BadName { path, name });
        }
        Ok((to_camel(&name), path))
    });
    Ok((neutral, named.collect::<Result<_, _>>()?))
}

/// Reads and parses one OBJ file.
fn read_mesh(path: &Path) -> Result<obj::Mesh, RigError> {
    let io = |source| RigError::Io {
        path: path.to_owned(),
        source,
    };
    if std::fs::metadata(path).map_err(io)?.len() > MAX_OBJ_BYTES {
        return Err(RigError::TooLarge {
            path: path.to_owned(),
        });
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    obj::parse(&text).map_err(|source| RigError::Obj {
        path: path.to_owned(),
        source,
    })
}

/// The sparse delta of `mesh` against `neutral`, after checking they share the topology.
fn shape_of(
    name: String,
    neutral: &obj::Mesh,
    mesh: &obj::Mesh,
    path: PathBuf,
) -> Result<Shape, RigError> {
    let expected = neutral.positions.len();
    if mesh.positions.len() != expected {
        return Err(RigError::VertexCount {
            path,
            found: mesh.positions.len(),
            expected,
        });
    }
    if !mesh.triangles.is_empty() && mesh.triangles != neutral.triangles {
        return Err(RigError::Topology { path });
    }
    let mut shape = Shape {
        name,
        ..Shape::default()
    };
    for (i, (p, n)) in mesh.positions.iter().zip(&neutral.positions).enumerate() {
        let d = [
            (p[0] - n[0]) as f32,
            (p[1] - n[1]) as f32,
            (p[2] - n[2]) as f32,
        ];
        if d != [0.0; 3] {
            shape.indices.push(i as u32);
            shape.deltas.push(d);
        }
    }
    Ok(shape)
}

#[cfg(test)]
pub(crate) mod tests;
