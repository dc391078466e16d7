//! A small, strict Wavefront OBJ reader: vertex positions (`v`) and triangles (`f`), nothing else.
//!
//! Accepted: `v x y z [w]` (finite numbers; `w` ignored), `f a b c` where each corner is `i`,
//! `i/t`, `i//n` or `i/t/n` (only `i` is kept; 1-based, or negative = relative to the vertices
//! read so far), comments, blank lines, and the statements that carry no geometry we need (`o`,
//! `g`, `s`, `vn`, `vt`, `vp`, `mtllib`, `usemtl`). Anything else — polygons other than
//! triangles, lines, curves, a vertex index out of range — is an error naming the line.

/// Why an OBJ text was refused; `line` is 1-based.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct ObjError {
    pub line: usize,
    pub message: String,
}

/// The geometry of one OBJ file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    /// x y z per vertex.
    pub positions: Vec<[f64; 3]>,
    /// 0-based vertex indices, three per triangle.
    pub triangles: Vec<[u32; 3]>,
}

/// Statements that carry nothing this reader needs; skipped.
const IGNORED: &[&str] = &["o", "g", "s", "vn", "vt", "vp", "mtllib", "usemtl"];

/// Parses OBJ `text` (see the module docs for what is accepted).
pub fn parse(text: &str) -> Result<Mesh, ObjError> {
    let mut mesh = Mesh::default();
    // Faces are checked against the final vertex count: OBJ allows a face before its vertices.
    let mut faces: Vec<(usize, [i64; 3])> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let err = |message: String| ObjError { line, message };
        let mut fields = raw.split('#').next().unwrap_or("").split_whitespace();
        let Some(keyword) = fields.next() else {
            continue;
        };
        let rest: Vec<&str> = fields.collect();
        match keyword {
            "v" => mesh.positions.push(vertex(&rest).map_err(err)?),
            "f" => {
                let corners = face(&rest, mesh.positions.len()).map_err(err)?;
                faces.push((line, corners));
            }
            k if IGNORED.contains(&k) => {}
            k => {
                return Err(err(format!(
                    "unsupported statement {k:?} (only v and f are read)"
                )))
            }
        }
    }
    let n = mesh.positions.len() as i64;
    for (line, corners) in faces {
        let mut tri = [0u32; 3];
        for (slot, &c) in tri.iter_mut().zip(&corners) {
            if !(0..n).contains(&c) {
                let message = format!("face refers to vertex {} of {n}", c + 1);
                return Err(ObjError { line, message });
            }
            *slot = c as u32;
        }
        mesh.triangles.push(tri);
    }
    Ok(mesh)
}

/// `x y z [w]` → the position.
fn vertex(fields: &[&str]) -> Result<[f64; 3], String> {
    if !(3..=4).contains(&fields.len()) {
        return Err(format!(
            "a vertex has 3 coordinates (or 4 with w), found {}",
            fields.len()
        ));
    }
    let mut p = [0.0; 3];
    for (slot, field) in p.iter_mut().zip(fields) {
        *slot = field
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{field:?} is not a finite number"))?;
    }
    Ok(p)
}

/// Three corners → 0-based vertex indices (range checked later), given `seen` vertices so far.
fn face(fields: &[&str], seen: usize) -> Result<[i64; 3], String> {
    if fields.len() != 3 {
        return Err(format!(
            "only triangles are supported, found a face with {} corners",
            fields.len()
        ));
    }
    let mut out = [0i64; 3];
    for (slot, field) in out.iter_mut().zip(fields) {
        let first = field.split('/').next().unwrap_or("");
        let index: i64 = first
            .parse()
            .map_err(|_| format!("{field:?} is not a vertex reference (i, i/t, i//n or i/t/n)"))?;
        *slot = match index {
            0 => return Err("vertex indices start at 1 (0 is not valid)".into()),
            i if i > 0 => i - 1,
            i => seen as i64 + i, // -1 is the last vertex read
        };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vertices_and_triangles_in_every_corner_form() {
        let text = "# a comment\no tri\nv 0 0 0\nv 1.5 0 0 1.0\nv 0 -2e-3 0.25 # trailing\n\
                    vt 0 0\nvn 0 0 1\ns off\nf 1 2 3\nf 1/1 2/1 3/1\nf 1//1 2//1 3//1\nf 3/1/1 2/1/1 1/1/1\n\
                    f -3 -2 -1\n";
        let mesh = parse(text).expect("parses");
        assert_eq!(
            mesh.positions,
            vec![[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, -0.002, 0.25]]
        );
        assert_eq!(mesh.triangles.len(), 5);
        assert!(mesh.triangles[..3].iter().all(|t| *t == [0, 1, 2]));
        assert_eq!(mesh.triangles[3], [2, 1, 0]);
        assert_eq!(mesh.triangles[4], [0, 1, 2]);
    }

    #[test]
    fn a_face_may_come_before_its_vertices() {
        let mesh = parse("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n").expect("parses");
        assert_eq!(mesh.triangles, vec![[0, 1, 2]]);
    }

    fn error(text: &str) -> ObjError {
        parse(text).expect_err("must be refused")
    }

    #[test]
    fn bad_lines_are_refused_with_their_line() {
        let e = error("v 0 0 0\nv 1 0\n");
        assert_eq!(e.line, 2);
        assert!(e.message.contains("3 coordinates"), "{e}");
        let e = error("v 0 0 nan\n");
        assert!(e.message.contains("finite"), "{e}");
        let e = error("v 0 0 inf\n");
        assert!(e.message.contains("finite"), "{e}");
        let e = error("v 0 0 x\n");
        assert!(e.message.contains("\"x\""), "{e}");
        let e = error("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3 4\n");
        assert_eq!(
            (e.line, e.message.contains("only triangles")),
            (5, true),
            "{e}"
        );
        let e = error("v 0 0 0\nl 1 1\n");
        assert!(e.message.contains("\"l\""), "{e}");
    }

    #[test]
    fn face_indices_are_checked() {
        let tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
        let e = error(&format!("{tri}f 1 2 4\n"));
        assert_eq!(e.line, 4);
        assert!(e.message.contains("vertex 4 of 3"), "{e}");
        let e = error(&format!("{tri}f 0 1 2\n"));
        assert!(e.message.contains("start at 1"), "{e}");
        let e = error(&format!("{tri}f -4 1 2\n"));
        assert!(e.message.contains("vertex 0 of 3"), "{e}");
        let e = error(&format!("{tri}f a/1 2 3\n"));
        assert!(e.message.contains("vertex reference"), "{e}");
        let e = error(&format!("{tri}f 1 2 99999999999999999999\n"));
        assert!(e.message.contains("vertex reference"), "{e}");
    }

    #[test]
    fn empty_text_is_an_empty_mesh() {
        assert_eq!(parse("").expect("parses"), Mesh::default());
    }
}
