//! OFF reader (ASCII): optional `OFF` keyword (also `COFF`, `NOFF`, `STOFF`
//! and their combinations, whose extra per-vertex values are skipped), the
//! counts `nv nf [ne]`, one vertex per line, one face `k i1 .. ik [colour]` per
//! line. `#` starts a comment.

use std::path::Path;

use super::lex::{Lines, end_of, parse_f64, parse_int, show, tokens};
use super::read::index_out_of_range;
use super::sink::Emit;
use super::{ImportError, Place};

/// The first token is an OFF header keyword (`[ST][C][N][4][n]OFF`).
pub(super) fn has_magic(data: &[u8]) -> bool {
    let end = data
        .iter()
        .position(|b| b.is_ascii_whitespace())
        .unwrap_or(data.len());
    data.get(..end).is_some_and(is_keyword)
}

fn is_keyword(tok: &[u8]) -> bool {
    let Some(mut flags) = tok.strip_suffix(b"OFF") else {
        return false;
    };
    for prefix in [&b"ST"[..], b"C", b"N", b"4", b"n"] {
        flags = flags.strip_prefix(prefix).unwrap_or(flags);
    }
    flags.is_empty()
}

pub(super) fn read(path: &Path, data: &[u8], out: &mut Emit) -> Result<(), ImportError> {
    let bad = |line: u64, msg: String| ImportError::invalid(path, Place::Line(line), msg);
    // Lines with their comments cut off; blank ones skipped.
    let mut lines = Lines::new(data)
        .map(|(n, l)| (n, l.split(|&b| b == b'#').next().unwrap_or_default()))
        .filter(|(_, l)| tokens(l).next().is_some());
    let last_line = || Lines::new(data).last().map_or(0, |(n, _)| n);

    let Some((n, first)) = lines.next() else {
        return Ok(());
    };
    let mut toks = tokens(first).peekable();
    let mut counts_line = (n, first);
    if let Some(&key) = toks.peek()
        && is_keyword(key)
    {
        toks.next();
        if key.contains(&b'4') || key.contains(&b'n') {
            return Err(bad(
                n,
                format!("`{}`: only 3-D OFF is supported", show(key)),
            ));
        }
        if toks
            .peek()
            .is_some_and(|t| t.eq_ignore_ascii_case(b"BINARY"))
        {
            return Err(bad(n, "binary OFF is not supported".into()));
        }
        if toks.peek().is_none() {
            counts_line = lines
                .next()
                .ok_or_else(|| bad(n, "file ends before the counts line".into()))?;
            toks = tokens(counts_line.1).peekable();
        }
    }
    let n = counts_line.0;
    let counts: Vec<i64> = toks
        .map(|t| parse_int(path, n, t))
        .collect::<Result<_, _>>()?;
    let (nv, nf) = match counts[..] {
        [nv, nf] | [nv, nf, _] if nv >= 0 && nf >= 0 => (nv as u64, nf as u64),
        _ => {
            return Err(bad(
                n,
                "expected the counts `vertices faces [edges]`".into(),
            ));
        }
    };

    for i in 0..nv {
        let Some((n, line)) = lines.next() else {
            let msg = format!("expected {nv} vertices, file ends after {i}");
            return Err(bad(last_line(), msg));
        };
        let mut toks = tokens(line);
        let mut xyz = [0.0; 3];
        for c in &mut xyz {
            let tok = toks
                .next()
                .ok_or_else(|| bad(n, format!("vertex {i} needs 3 coordinates")))?;
            *c = parse_f64(path, n, tok)?;
        }
        out.vertex(xyz, 0.0, Place::Line(n))?;
        out.reached(end_of(data, line));
    }

    for f in 0..nf {
        let Some((n, line)) = lines.next() else {
            let msg = format!("expected {nf} faces, file ends after {f}");
            return Err(bad(last_line(), msg));
        };
        let mut toks = tokens(line);
        let k = toks
            .next()
            .map(|t| parse_int(path, n, t))
            .transpose()?
            .unwrap_or(0);
        let k = u64::try_from(k).map_err(|_| bad(n, format!("face {f} has {k} corners")))?;
        for j in 0..k {
            let tok = toks.next().ok_or_else(|| {
                bad(
                    n,
                    format!("face {f} has {k} corners but the line lists only {j}"),
                )
            })?;
            let ix = parse_int(path, n, tok)?;
            let ix = u32::try_from(ix).map_err(|_| index_out_of_range(path, f, ix, nv))?;
            out.corner(ix);
        }
        // Anything after the corners is a colour.
        out.end_face()?;
        out.reached(end_of(data, line));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::read::ReadOptions;
    use super::super::read::fixture::{self, Dir, FACES, POSITIONS};

    fn write(header: &str, vertex_extra: &str) -> String {
        let mut s = format!("{header}\n# the fixture\n\n");
        for p in POSITIONS {
            s += &format!("{} {} {}{vertex_extra}\n", p[0], p[1], p[2]);
        }
        s += "3 0 1 2\n3 0 2 3 # comment\n4 1 4 5 2 255 0 0\n";
        s
    }

    #[test]
    fn reads_every_header_form() {
        let dir = Dir::new();
        let expect = fixture::mesh(&FACES);
        let cases = [
            ("OFF\n6 3 0", ""),
            ("OFF 6 3 0", ""),
            ("OFF\n6 3", ""),
            ("6 3 0", ""),
            ("COFF\n6 3 0", " 255 128 0 255"),
            ("NOFF\n6 3 0", " 0 0 1"),
            ("STCNOFF\n6 3 0", " 0 0 1 0.5 0.5 0.5 1 0.25 0.75"),
        ];
        for (k, (header, extra)) in cases.iter().enumerate() {
            let path = dir.write(&format!("m{k}.off"), write(header, extra).as_bytes());
            assert_eq!(
                fixture::read(&path, &ReadOptions::default()).unwrap(),
                expect,
                "{header}"
            );
        }
        // By content, whatever the name.
        let path = dir.write(
            "m.mesh",
            write("OFF", "").replace("OFF\n", "OFF\n6 3 0\n").as_bytes(),
        );
        assert_eq!(
            fixture::read(&path, &ReadOptions::default()).unwrap(),
            expect
        );
    }

    #[test]
    fn errors_name_the_place() {
        let ok = ReadOptions::default();
        let text = write("OFF\n6 3 0", "");
        // Lines: 1 OFF, 2 counts, 3 comment, 4 blank, 5..=10 vertices, 11..=13 faces.
        let cut: String = text.lines().take(8).map(|l| format!("{l}\n")).collect();
        fixture::error(
            "cut.off",
            cut.as_bytes(),
            &ok,
            &["line 8", "expected 6 vertices, file ends after 4"],
        );
        let cut: String = text.lines().take(12).map(|l| format!("{l}\n")).collect();
        fixture::error(
            "cutf.off",
            cut.as_bytes(),
            &ok,
            &["line 12", "expected 3 faces, file ends after 2"],
        );
        let short = text.replacen("3 0 2 3", "3 0 2", 1);
        fixture::error(
            "short.off",
            short.as_bytes(),
            &ok,
            &["line 12", "face 1 has 3 corners"],
        );
        let neg = text.replacen("3 0 2 3", "3 0 -2 3", 1);
        fixture::error(
            "neg.off",
            neg.as_bytes(),
            &ok,
            &["face 1", "index -2", "6 vertices"],
        );
        let range = text.replacen("3 0 2 3", "3 0 2 6", 1);
        fixture::error(
            "range.off",
            range.as_bytes(),
            &ok,
            &["face 1", "index 6", "6 vertices"],
        );
        let two = text.replacen("3 0 2 3", "2 0 2", 1);
        fixture::error("two.off", two.as_bytes(), &ok, &["face 1", "2 corners"]);
        let num = text.replacen("1 0 0.5", "1 0 0.5.1", 1);
        fixture::error("num.off", num.as_bytes(), &ok, &["line 6", "`0.5.1`"]);
        let inf = text.replacen("1 0 0.5", "1 -inf 0.5", 1);
        fixture::error("inf.off", inf.as_bytes(), &ok, &["vertex 1", "inf"]);
        let counts = text.replacen("6 3 0", "6 three 0", 1);
        fixture::error("counts.off", counts.as_bytes(), &ok, &["line 2", "`three`"]);
        let counts = text.replacen("6 3 0", "6", 1);
        fixture::error("counts1.off", counts.as_bytes(), &ok, &["line 2", "counts"]);
        let four = text.replacen("OFF", "4OFF", 1);
        fixture::error("four.off", four.as_bytes(), &ok, &["line 1", "3-D"]);
        let binary = text.replacen("OFF", "OFF BINARY", 1);
        fixture::error("bin.off", binary.as_bytes(), &ok, &["line 1", "binary OFF"]);
        fixture::error("none.off", b"OFF\n0 0 0\n", &ok, &["file", "no vertices"]);
        fixture::error(
            "nof.off",
            b"OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n",
            &ok,
            &["file", "no faces"],
        );
        let huge = text.replacen("6 3 0", "1000000000000000 3 0", 1);
        fixture::error(
            "huge.off",
            huge.as_bytes(),
            &ok,
            &["expected 1000000000000000 vertices"],
        );
    }

    #[test]
    fn no_input_panics() {
        fixture::no_panic("m.off", write("OFF\n6 3 0", "").as_bytes());
    }
}
