//! STL reader, ASCII and binary. Every facet gets three vertices of its own;
//! welding (in `read`) merges the coincident ones.

use std::path::Path;

use super::lex::{Lines, parse_f64, show, tokens};
use super::read::MAX_VERTICES;
use super::sink::Emit;
use super::{ImportError, Place};

const HEADER: usize = 84;
const FACET: usize = 50;

/// An 80-byte header and a facet count that gives exactly the file's size.
pub(super) fn is_binary(data: &[u8]) -> bool {
    facet_count(data)
        .is_some_and(|n| HEADER as u64 + FACET as u64 * u64::from(n) == data.len() as u64)
}

/// Starts with `solid` (after blanks) and mentions `facet` early on.
pub(super) fn is_ascii(data: &[u8]) -> bool {
    let head = &data[..data.len().min(64 * 1024)];
    starts_with_solid(data) && head.windows(5).any(|w| w.eq_ignore_ascii_case(b"facet"))
}

/// For `.stl` files that are neither exact binary nor ASCII by content: text
/// that starts with `solid` (a binary header may start with `solid` too, but
/// its count and floats put control bytes early on).
pub(super) fn looks_ascii(data: &[u8]) -> bool {
    let head = &data[..data.len().min(1024)];
    let text = head
        .iter()
        .all(|&b| b >= 0x20 || matches!(b, b'\t' | b'\n' | b'\r' | 0x0c));
    starts_with_solid(data) && text
}

fn starts_with_solid(data: &[u8]) -> bool {
    let mut toks = tokens(&data[..data.len().min(256)]);
    toks.next()
        .is_some_and(|t| t.eq_ignore_ascii_case(b"solid"))
}

fn facet_count(data: &[u8]) -> Option<u32> {
    let b = data.get(80..HEADER)?;
    Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

/// Binary STL: 80-byte header, `u32` facet count, then per facet a normal and
/// three corners (12 little-endian `f32`) and a 2-byte attribute.
pub(super) fn read_binary(path: &Path, data: &[u8], out: &mut Emit) -> Result<(), ImportError> {
    let bad = |at: usize, msg: String| ImportError::invalid(path, Place::Byte(at as u64), msg);
    let Some(count) = facet_count(data) else {
        return Err(bad(
            data.len(),
            "file too short: ends inside the 84-byte binary STL header".into(),
        ));
    };
    let need = HEADER as u64 + FACET as u64 * u64::from(count);
    let len = data.len() as u64;
    if len < need {
        let i = (data.len() - HEADER) / FACET;
        return Err(bad(
            data.len(),
            format!("file too short: ends inside facet {i} of {count}"),
        ));
    }
    if len > need {
        let msg = format!(
            "{} bytes after the last of {count} facets (not a binary STL file?)",
            len - need
        );
        return Err(bad(need as usize, msg));
    }
    check_vertex_count(path, u64::from(count))?;
    let body = data.get(HEADER..).unwrap_or_default();
    for (i, facet) in body.chunks_exact(FACET).enumerate() {
        let f = |k: usize| {
            let b = &facet[4 * k..4 * k + 4];
            f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        };
        // Floats 0..3 are the normal; 3..12 the corners.
        let first = out.vertex_count() as u32;
        for c in 1..4 {
            let at = HEADER + FACET * i + 12 * c;
            let p = [f(3 * c), f(3 * c + 1), f(3 * c + 2)];
            out.vertex(p, 0.0, Place::Byte(at as u64))?;
        }
        // Each facet's own three vertices, `(0 1 2) (3 4 5) ...`.
        out.face(&[first, first + 1, first + 2])?;
        out.reached((HEADER + FACET * (i + 1)) as u64);
    }
    Ok(())
}

fn check_vertex_count(path: &Path, facets: u64) -> Result<(), ImportError> {
    if 3 * facets > MAX_VERTICES {
        let msg = format!(
            "{facets} facets, at most {} are supported",
            MAX_VERTICES / 3
        );
        return Err(ImportError::invalid(path, Place::File, msg));
    }
    Ok(())
}

/// ASCII STL: one or more `solid ... endsolid` blocks of
/// `facet normal n n n / outer loop / vertex x y z (3+) / endloop / endfacet`.
/// Keywords are case-insensitive; a loop of more than 3 vertices is a polygon.
pub(super) fn read_ascii(path: &Path, data: &[u8], out: &mut Emit) -> Result<(), ImportError> {
    let mut toks = Tokens::new(data);
    let eof = |toks: &Tokens, what: &str| {
        let msg = format!("file too short: ends {what}");
        ImportError::invalid(path, Place::Line(toks.lines.number()), msg)
    };
    let unexpected = |line: u64, want: &str, got: &[u8]| {
        let msg = format!("expected {want}, found `{}`", show(got));
        ImportError::invalid(path, Place::Line(line), msg)
    };
    toks.expect(b"solid").map_err(|e| {
        e.map_or_else(
            || eof(&toks, "before `solid`"),
            |(n, t)| unexpected(n, "`solid`", t),
        )
    })?;
    toks.skip_line();
    loop {
        let Some((n, key)) = toks.next() else {
            return Err(eof(&toks, "before `endsolid`"));
        };
        if key.eq_ignore_ascii_case(b"endsolid") {
            toks.skip_line();
            match toks.next() {
                None => break,
                Some((_, t)) if t.eq_ignore_ascii_case(b"solid") => {
                    toks.skip_line();
                    continue;
                }
                Some((n, t)) => return Err(unexpected(n, "`solid` or the end of the file", t)),
            }
        }
        if !key.eq_ignore_ascii_case(b"facet") {
            return Err(unexpected(n, "`facet` or `endsolid`", key));
        }
        let f = out.face_count();
        let inside = format!("inside facet {f}");
        let word = |toks: &mut Tokens, w: &[u8]| {
            toks.expect(w).map_err(|e| match e {
                None => eof(toks, &inside),
                Some((n, t)) => unexpected(n, &format!("`{}`", show(w)), t),
            })
        };
        let number = |toks: &mut Tokens| match toks.next() {
            None => Err(eof(toks, &format!("inside facet {f}"))),
            Some((n, t)) => parse_f64(path, n, t),
        };
        word(&mut toks, b"normal")?;
        for _ in 0..3 {
            number(&mut toks)?;
        }
        word(&mut toks, b"outer")?;
        word(&mut toks, b"loop")?;
        let first = out.vertex_count();
        loop {
            match toks.next() {
                None => return Err(eof(&toks, &format!("inside facet {f}"))),
                Some((vn, t)) if t.eq_ignore_ascii_case(b"vertex") => {
                    if out.vertex_count() >= MAX_VERTICES {
                        return Err(ImportError::invalid(
                            path,
                            Place::Line(n),
                            "too many vertices",
                        ));
                    }
                    let p = [number(&mut toks)?, number(&mut toks)?, number(&mut toks)?];
                    out.vertex(p, 0.0, Place::Line(vn))?;
                }
                Some((_, t)) if t.eq_ignore_ascii_case(b"endloop") => break,
                Some((n, t)) => return Err(unexpected(n, "`vertex` or `endloop`", t)),
            }
        }
        word(&mut toks, b"endfacet")?;
        for c in first..out.vertex_count() {
            out.corner(c as u32);
        }
        out.end_face()?;
        out.reached(toks.lines.pos() as u64);
    }
    Ok(())
}

/// Whitespace-separated tokens with their line numbers.
struct Tokens<'a> {
    lines: Lines<'a>,
    line: std::vec::IntoIter<&'a [u8]>,
    number: u64,
}

impl<'a> Tokens<'a> {
    fn new(data: &'a [u8]) -> Self {
        Tokens {
            lines: Lines::new(data),
            line: Vec::new().into_iter(),
            number: 0,
        }
    }

    fn next(&mut self) -> Option<(u64, &'a [u8])> {
        loop {
            if let Some(t) = self.line.next() {
                return Some((self.number, t));
            }
            let (n, line) = self.lines.next()?;
            self.number = n;
            self.line = tokens(line).collect::<Vec<_>>().into_iter();
        }
    }

    /// Drops the rest of the current line (a solid's name).
    fn skip_line(&mut self) {
        self.line = Vec::new().into_iter();
    }

    /// The next token must be `word`: `Err(None)` at the end of the file,
    /// `Err(Some(token))` for another token.
    fn expect(&mut self, word: &[u8]) -> Result<(), Option<(u64, &'a [u8])>> {
        match self.next() {
            Some((_, t)) if t.eq_ignore_ascii_case(word) => Ok(()),
            other => Err(other),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::read::fixture::{self, Dir, POSITIONS, TRIANGLES, opts};
    use super::super::read::{ReadOptions, Weld};

    /// The fixture's triangles as ASCII STL; vertex 0 written as `-0` in its
    /// second appearance (welding treats -0.0 as 0.0).
    pub fn ascii() -> String {
        let mut s = String::from("solid fixture mesh\n");
        let mut seen0 = false;
        for t in TRIANGLES {
            s += "  facet normal 0 0 1\n    outer loop\n";
            for &v in t {
                let p = POSITIONS[v as usize];
                if v == 0 && seen0 {
                    s += "      vertex -0 -0.0 -0e0\n";
                } else {
                    s += &format!("      vertex {} {} {}\n", p[0], p[1], p[2]);
                }
                seen0 |= v == 0;
            }
            s += "    endloop\n  endfacet\n";
        }
        s + "endsolid fixture mesh\n"
    }

    pub fn binary() -> Vec<u8> {
        let mut b = vec![b' '; 80];
        b[..5].copy_from_slice(b"solid");
        b.extend_from_slice(&(TRIANGLES.len() as u32).to_le_bytes());
        for t in TRIANGLES {
            for x in [0.0f32, 0.0, 1.0] {
                b.extend_from_slice(&x.to_le_bytes());
            }
            for &v in t {
                for c in POSITIONS[v as usize] {
                    b.extend_from_slice(&(c as f32).to_le_bytes());
                }
            }
            b.extend_from_slice(&[0, 0]);
        }
        b
    }

    #[test]
    fn welded_stl_is_the_triangulated_fixture() {
        let dir = Dir::new();
        let expect = fixture::mesh(&TRIANGLES);
        for (name, bytes) in [
            ("a.stl", ascii().into_bytes()),
            ("b.stl", binary()),
            ("B.STL", binary()),
        ] {
            let path = dir.write(name, &bytes);
            assert_eq!(
                fixture::read(&path, &ReadOptions::default()).unwrap(),
                expect,
                "{name}"
            );
            assert_eq!(
                fixture::read(&path, &opts(None, Weld::Always)).unwrap(),
                expect,
                "{name}"
            );
            let raw = fixture::read(&path, &opts(None, Weld::Never)).unwrap();
            assert_eq!(raw.positions.len(), 12);
            assert_eq!(raw.faces.indices, (0..12).collect::<Vec<u32>>());
        }
        // Detected by content, whatever the name.
        let path = dir.write("mesh.dat", &binary());
        assert_eq!(
            fixture::read(&path, &ReadOptions::default()).unwrap(),
            expect
        );
        let path = dir.write("mesh.txt", ascii().as_bytes());
        assert_eq!(
            fixture::read(&path, &ReadOptions::default()).unwrap(),
            expect
        );
    }

    #[test]
    fn ascii_variants() {
        let dir = Dir::new();
        let expect = fixture::mesh(&TRIANGLES);
        // Upper case, CRLF, two solids, tokens split over lines differently.
        let text = ascii().to_uppercase().replace('\n', "\r\n");
        let half = text.replacen(
            "ENDFACET\r\n  FACET",
            "ENDFACET\r\nENDSOLID\r\nSOLID two\r\n  FACET",
            1,
        );
        let path = dir.write("u.stl", half.as_bytes());
        assert_eq!(
            fixture::read(&path, &ReadOptions::default()).unwrap(),
            expect
        );
        let joined = ascii().replace("\n    outer", " outer");
        let path = dir.write("j.stl", joined.as_bytes());
        assert_eq!(
            fixture::read(&path, &ReadOptions::default()).unwrap(),
            expect
        );
    }

    #[test]
    fn errors_name_the_place() {
        let ok = ReadOptions::default();
        let text = ascii();
        let cut: String = text.lines().take(10).map(|l| format!("{l}\n")).collect();
        fixture::error(
            "cut.stl",
            cut.as_bytes(),
            &ok,
            &["line 10", "file too short", "inside facet 1"],
        );
        let no_end: String = text.lines().take(29).map(|l| format!("{l}\n")).collect();
        fixture::error(
            "noend.stl",
            no_end.as_bytes(),
            &ok,
            &["line 29", "before `endsolid`"],
        );
        let bad = text.replacen("vertex 1 0 0.5", "vertex 1 O 0.5", 1);
        fixture::error("num.stl", bad.as_bytes(), &ok, &["line 5", "`O`"]);
        let bad = text.replacen("outer loop", "outer lop", 1);
        fixture::error(
            "kw.stl",
            bad.as_bytes(),
            &ok,
            &["line 3", "expected `loop`, found `lop`"],
        );
        let bad = text.replacen("vertex 1 0 0.5", "vertex 1 inf 0.5", 1);
        fixture::error("inf.stl", bad.as_bytes(), &ok, &["vertex 1", "inf"]);
        let two = text.replacen("      vertex 1 0 0.5\n", "", 1);
        fixture::error("two.stl", two.as_bytes(), &ok, &["face 0", "2 corners"]);
        let empty = "solid x\nendsolid x\n";
        fixture::error("empty.stl", empty.as_bytes(), &ok, &["file", "no vertices"]);
        let f = opts(Some("confidence"), Weld::Auto);
        fixture::error("field.stl", text.as_bytes(), &f, &["file", "STL"]);

        let b = binary();
        let mut short = b[..60].to_vec();
        short[..5].copy_from_slice(b"12345");
        fixture::error(
            "short.stl",
            &short,
            &ok,
            &["byte 60", "84-byte binary STL header"],
        );
        let at = format!("byte {}", b.len() - 1);
        fixture::error(
            "trunc.stl",
            &b[..b.len() - 1],
            &ok,
            &[&at, "inside facet 3 of 4"],
        );
        let mut long = b.clone();
        long.push(0);
        let at = format!("byte {}", b.len());
        fixture::error(
            "long.stl",
            &long,
            &ok,
            &[&at, "1 bytes after the last of 4 facets"],
        );
        let mut huge = b.clone();
        huge[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
        fixture::error("huge.stl", &huge, &ok, &["file too short", "of 4294967295"]);
        let mut nan = b.clone();
        nan[84 + 12 + 4..84 + 12 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        fixture::error("nan.stl", &nan, &ok, &["byte 96", "vertex 0", "NaN"]);
        let mut inf = b.clone();
        let row = 84 + 50 + 12 + 2 * 12;
        inf[row..row + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
        fixture::error(
            "inf.stl",
            &inf,
            &ok,
            &[&format!("byte {row}"), "vertex 5", "inf"],
        );
    }

    #[test]
    fn no_input_panics() {
        fixture::no_panic("a.stl", ascii().as_bytes());
        fixture::no_panic("b.stl", &binary());
    }
}
