//! Wavefront OBJ reader: `v` and `f` lines; everything else (`vt`, `vn`, `g`,
//! `o`, `s`, `usemtl`, `mtllib`, `l`, `p`, ...) is skipped.

use std::path::Path;

use super::lex::{Lines, end_of, parse_f64, show, tokens};
use super::read::MAX_VERTICES;
use super::sink::Emit;
use super::{ImportError, Place};

/// For files without a known extension: the first statement is an OBJ keyword.
pub(super) fn looks_like_obj(data: &[u8]) -> bool {
    let head = &data[..data.len().min(64 * 1024)];
    let first = Lines::new(head)
        .map(|(_, l)| l.split(|&b| b == b'#').next().unwrap_or_default())
        .find_map(|l| tokens(l).next());
    matches!(
        first,
        Some(b"v" | b"vt" | b"vn" | b"f" | b"o" | b"g" | b"mtllib" | b"usemtl" | b"s")
    )
}

/// Reads `v x y z [w] [r g b]` and `f a a/b a//c a/b/c ...` (1-based, or
/// negative = relative to the vertices so far). A line ending in `\` continues
/// on the next. Positive indices may refer to vertices further down the
/// file; they are checked against the vertex count once it is known.
pub(super) fn read(path: &Path, data: &[u8], out: &mut Emit) -> Result<(), ImportError> {
    let mut joined: Vec<u8> = Vec::new();
    let mut joined_from = 0;
    for (n, line) in Lines::new(data) {
        out.reached(end_of(data, line));
        // Line continuation: collect, and handle the whole at its last line.
        let trimmed = line.trim_ascii_end();
        if let Some(head) = trimmed.strip_suffix(b"\\") {
            if joined.is_empty() {
                joined_from = n;
            }
            joined.extend_from_slice(head);
            joined.push(b' ');
            continue;
        }
        let (n, stmt) = if joined.is_empty() {
            (n, line)
        } else {
            joined.extend_from_slice(line);
            (joined_from, joined.as_slice())
        };
        statement(path, n, stmt, out)?;
        joined.clear();
    }
    Ok(())
}

/// Handles one (joined) line: `v` and `f` statements, skipping the rest.
fn statement(path: &Path, n: u64, line: &[u8], out: &mut Emit) -> Result<(), ImportError> {
    let line = line.split(|&b| b == b'#').next().unwrap_or_default();
    let mut toks = tokens(line);
    match toks.next() {
        Some(b"v") => {
            let mut xyz = [0.0; 3];
            for c in &mut xyz {
                let tok = toks.next().ok_or_else(|| {
                    ImportError::invalid(path, Place::Line(n), "a vertex needs 3 coordinates")
                })?;
                *c = parse_f64(path, n, tok)?;
            }
            out.vertex(xyz, 0.0, Place::Line(n))?;
        }
        Some(b"f") => {
            let f = out.face_count();
            for tok in toks {
                let c = corner(path, n, f, tok, out.vertex_count())?;
                out.corner(c);
            }
            out.end_face()?;
        }
        _ => {}
    }
    Ok(())
}

/// The 0-based vertex of a face corner `a`, `a/b`, `a//c` or `a/b/c`.
fn corner(
    path: &Path,
    line: u64,
    face: u64,
    tok: &[u8],
    vertices_so_far: u64,
) -> Result<u32, ImportError> {
    let part = tok.split(|&b| b == b'/').next().unwrap_or_default();
    let ix: i64 = std::str::from_utf8(part)
        .ok()
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| {
            let msg = format!("cannot parse `{}` as a vertex index", show(tok));
            ImportError::invalid(path, Place::Line(line), msg)
        })?;
    let so_far = vertices_so_far as i64;
    let bad = |msg: String| ImportError::invalid(path, Place::Face(face), msg);
    let zero_based = match ix {
        0 => return Err(bad("vertex index 0 (OBJ indices start at 1)".into())),
        i if i < 0 => {
            let abs = so_far + i;
            if abs < 0 {
                return Err(bad(format!(
                    "relative vertex index {i} out of range ({so_far} vertices so far)"
                )));
            }
            abs
        }
        i => i - 1,
    };
    if zero_based as u64 >= MAX_VERTICES {
        return Err(bad(format!("vertex index {ix} out of range")));
    }
    Ok(zero_based as u32)
}

#[cfg(test)]
mod tests {
    use super::super::read::ReadOptions;
    use super::super::read::fixture::{self, CONFIDENCE, Dir, FACES, POSITIONS};

    /// The fixture with every corner form, a negative index, colours, `w`, and
    /// the statements an OBJ reader skips.
    fn fixture_obj() -> String {
        let mut s = String::from("# fixture\nmtllib m.mtl\no thing\ng part\n");
        for (i, p) in POSITIONS.iter().enumerate() {
            match i {
                // An optional w, then a vertex colour.
                1 => s += &format!("v {} {} {} 1.0\n", p[0], p[1], p[2]),
                2 => s += &format!("v {} {} {} 0.5 0.5 {}\n", p[0], p[1], p[2], CONFIDENCE[i]),
                _ => s += &format!("v {} {} {}\n", p[0], p[1], p[2]),
            }
        }
        s += "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\nusemtl red\ns 1\n";
        s += "f 1/1/1 2/2/1 3/3/1\n";
        // Vertex 4 = -3 after 6 vertices; a comment at the end of the line.
        s += "f 1//1 3//1 -3//1 # a triangle\n";
        s += "f 2/1 5/2 \\\n  6/3 3/1\n";
        s + "l 1 2\np 1\n"
    }

    #[test]
    fn reads_the_fixture() {
        let dir = Dir::new();
        let path = dir.write("m.obj", fixture_obj().as_bytes());
        let m = fixture::read(&path, &ReadOptions::default()).unwrap();
        assert_eq!(m, fixture::mesh(&FACES));
        let path = dir.write("crlf.OBJ", fixture_obj().replace('\n', "\r\n").as_bytes());
        assert_eq!(
            fixture::read(&path, &ReadOptions::default()).unwrap(),
            fixture::mesh(&FACES)
        );
    }

    #[test]
    fn faces_may_come_before_their_vertices() {
        let dir = Dir::new();
        let path = dir.write("fwd.obj", b"f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n");
        assert_eq!(
            fixture::read(&path, &ReadOptions::default())
                .unwrap()
                .faces
                .indices,
            vec![0, 1, 2]
        );
    }

    #[test]
    fn errors_name_the_place() {
        let ok = ReadOptions::default();
        let tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
        let rel = format!("{tri}f 1 2 3\nf -1 -2 -4\n");
        fixture::error(
            "rel.obj",
            rel.as_bytes(),
            &ok,
            &["face 1", "index -4", "3 vertices so far"],
        );
        let zero = format!("{tri}f 0 1 2\n");
        fixture::error("zero.obj", zero.as_bytes(), &ok, &["face 0", "index 0"]);
        let big = format!("{tri}f 1 2 99999999999\n");
        fixture::error("big.obj", big.as_bytes(), &ok, &["face 0", "99999999999"]);
        let range = format!("{tri}f 1 2 4\n");
        fixture::error(
            "range.obj",
            range.as_bytes(),
            &ok,
            &["face 0", "index 3", "3 vertices"],
        );
        let num = format!("{tri}v 1 2,5 3\nf 1 2 3\n");
        fixture::error("num.obj", num.as_bytes(), &ok, &["line 4", "`2,5`"]);
        let idx = format!("{tri}f 1 2 x/1\n");
        fixture::error("idx.obj", idx.as_bytes(), &ok, &["line 4", "`x/1`"]);
        let few = format!("{tri}v 1 2\nf 1 2 3\n");
        fixture::error("few.obj", few.as_bytes(), &ok, &["line 4", "3 coordinates"]);
        let cont = format!("{tri}f 1 \\\n 2 \\\n q\n");
        fixture::error("cont.obj", cont.as_bytes(), &ok, &["line 4", "`q`"]);
    }

    #[test]
    fn no_input_panics() {
        fixture::no_panic("m.obj", fixture_obj().as_bytes());
    }
}
