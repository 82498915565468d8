//! The binary little-endian PLY format: header, row-major vertex table and
//! face records, written through an [`OutFile`].
//!
//! File layout (all written under a temporary name, renamed by [`PlyOut::finish`]):
//!
//! ```text
//! +--------------------------------------------+ 0
//! | ASCII header, ends "end_header\n";          |
//! | a "comment pad" line of spaces makes its    |
//! | length a multiple of 8                      |
//! +--------------------------------------------+ header_len (≡ 0 mod 8)
//! | vertex table: N rows of the properties,     |
//! | `double` (8 bytes), `float` (4) or          |
//! | `uchar` (1), LE, row-major (the mapped part)|
//! +--------------------------------------------+ header_len + N·(row bytes)
//! | faces: per face a `uchar` corner count,     |
//! | then that many `int` (i32 LE) indices       |
//! +--------------------------------------------+ end of file
//! ```

use std::path::Path;

use rayon::prelude::*;

use super::file::{FaceEncoding, FaceSink, check_faces, check_props, table_bytes};
use super::{Column, ExportError, OutFile, PendingFaces, ValueType, write_pending_faces};
use crate::mesh::FaceView;

// The vertex table is handed out as `&mut [f64]` over the file's bytes, which are
// little-endian by the PLY format line: only correct on a little-endian host.
#[cfg(target_endian = "big")]
compile_error!(
    "meshbands' PLY writer maps little-endian f64 directly and needs a little-endian target"
);

/// A binary little-endian PLY file being written: the header and faces are on
/// disk, the vertex table is mapped for the caller to fill (initially all zeros).
///
/// Dropping a `PlyOut` without [`PlyOut::finish`] removes the temporary file, so
/// an interrupted write never leaves a file under the final name.
#[derive(Debug)]
pub struct PlyOut {
    out: OutFile,
    /// Bytes per vertex row.
    row_bytes: usize,
    /// Whether the table can be handed out as `f64`s.
    all_double: bool,
}

impl PlyOut {
    /// Creates `<dir>/.<name>.tmp-<pid>` for `path = <dir>/<name>`, writes the header,
    /// a zero vertex table and the faces, and maps the vertex table.
    ///
    /// Every vertex property is `double`; faces are `list uchar int`. The vertex
    /// table is written as zeros rather than left as a hole so that a full disk is
    /// an error here, not a SIGBUS when a mapped page is first written.
    pub fn create(
        path: &Path,
        vertex_count: usize,
        vertex_props: &[&str],
        faces: FaceView<'_>,
        comments: &[String],
    ) -> Result<PlyOut, ExportError> {
        let typed: Vec<(&str, ValueType)> =
            vertex_props.iter().map(|&p| (p, ValueType::F64)).collect();
        PlyOut::create_typed(path, vertex_count, &typed, faces, comments)
    }

    /// [`PlyOut::create`] with a type per property; rows are then filled
    /// through [`PlyOut::vertex_bytes_mut`] (a `uchar` after `double`s
    /// leaves the doubles unaligned).
    pub fn create_typed(
        path: &Path,
        vertex_count: usize,
        typed_props: &[(&str, ValueType)],
        faces: FaceView<'_>,
        comments: &[String],
    ) -> Result<PlyOut, ExportError> {
        let (out, pending) =
            PlyOut::create_typed_deferred(path, vertex_count, typed_props, faces, comments)?;
        write_pending_faces(std::slice::from_ref(&pending), faces)?;
        Ok(out)
    }

    /// [`PlyOut::create_typed`] without writing the faces yet: they go in
    /// later through [`write_pending_faces`], on any thread, while the
    /// vertex rows are filled (and before [`PlyOut::finish`]).
    pub fn create_typed_deferred(
        path: &Path,
        vertex_count: usize,
        typed_props: &[(&str, ValueType)],
        faces: FaceView<'_>,
        comments: &[String],
    ) -> Result<(PlyOut, PendingFaces), ExportError> {
        let vertex_props: Vec<&str> = typed_props.iter().map(|p| p.0).collect();
        check_props(path, &vertex_props)?;
        check_faces(path, vertex_count, faces)?;
        let header = header(vertex_count, typed_props, faces.len(), comments).map_err(|index| {
            ExportError::Comment {
                path: path.to_path_buf(),
                index,
            }
        })?;
        let mut columns = Vec::with_capacity(typed_props.len());
        let mut row_bytes = 0;
        for &(_, ty) in typed_props {
            columns.push(Column {
                at: row_bytes,
                stride: 0,
                ty,
            });
            row_bytes += ty.bytes();
        }
        for c in &mut columns {
            c.stride = row_bytes;
        }
        let vertex_bytes = table_bytes(path, vertex_count, row_bytes)?;
        // A face record is its corner count (one byte) and its corners.
        let faces_len = (faces.len() + 4 * faces.corner_count()) as u64;
        let (out, pending) = OutFile::create(
            path,
            header.as_bytes(),
            vertex_bytes,
            columns,
            faces_len,
            FaceEncoding::Ply,
        )?;
        let out = PlyOut {
            out,
            row_bytes,
            all_double: typed_props.iter().all(|p| p.1 == ValueType::F64),
        };
        Ok((out, pending))
    }

    /// The vertex table: `vertex_count` rows of `vertex_props.len()` f64, row-major,
    /// in the order the properties were given.
    ///
    /// # Panics
    ///
    /// If a property is not a `double` (use [`PlyOut::vertex_bytes_mut`]).
    pub fn vertices_mut(&mut self) -> &mut [f64] {
        assert!(self.all_double, "vertices_mut needs double properties only");
        debug_assert_eq!(self.out.table_start() % 8, 0);
        // The map base is page-aligned and the header length is a multiple of 8,
        // so this cast cannot fail on alignment.
        bytemuck::cast_slice_mut(self.out.table_mut())
    }

    /// The vertex table as bytes: `vertex_count` rows of
    /// [`PlyOut::row_bytes`], each property little-endian in the order given.
    pub fn vertex_bytes_mut(&mut self) -> &mut [u8] {
        self.out.table_mut()
    }

    pub fn row_bytes(&self) -> usize {
        self.row_bytes
    }

    /// The file as a table of columns, for callers that fill any format.
    pub fn into_file(self) -> OutFile {
        self.out
    }

    /// Flushes the map, syncs the file and renames it to its final path.
    pub fn finish(self) -> Result<(), ExportError> {
        self.out.finish()
    }
}

/// Writes `positions` as `x y z`, then each `(name, column)` of `extra` as one more
/// `double` property, and `faces`: a whole PLY file in one call.
pub fn write_mesh_ply(
    path: &Path,
    positions: &[[f64; 3]],
    extra: &[(&str, &[f64])],
    faces: FaceView<'_>,
) -> Result<(), ExportError> {
    for (name, column) in extra {
        if column.len() != positions.len() {
            return Err(ExportError::ColumnLength {
                path: path.to_path_buf(),
                name: name.to_string(),
                len: column.len(),
                expected: positions.len(),
            });
        }
    }
    let mut props = vec!["x", "y", "z"];
    props.extend(extra.iter().map(|(name, _)| *name));
    let mut out = PlyOut::create(path, positions.len(), &props, faces, &[])?;
    out.vertices_mut()
        .par_chunks_mut(props.len())
        .enumerate()
        .for_each(|(v, row)| {
            row[..3].copy_from_slice(&positions[v]);
            for (slot, (_, column)) in row[3..].iter_mut().zip(extra) {
                *slot = column[v];
            }
        });
    out.finish()
}

fn type_name(ty: ValueType) -> &'static str {
    match ty {
        ValueType::F64 => "double",
        ValueType::F32 => "float",
        ValueType::U8 => "uchar",
    }
}

/// The header text, padded to a multiple of 8 bytes; `Err(i)` if comment `i`
/// contains a line break.
fn header(
    vertex_count: usize,
    props: &[(&str, ValueType)],
    face_count: usize,
    comments: &[String],
) -> Result<String, usize> {
    let mut h = String::from("ply\nformat binary_little_endian 1.0\n");
    for (i, c) in comments.iter().enumerate() {
        if c.contains(['\n', '\r']) {
            return Err(i);
        }
        h.push_str(&format!("comment {c}\n"));
    }
    let mut tail = format!("element vertex {vertex_count}\n");
    for (p, t) in props {
        tail.push_str(&format!("property {} {p}\n", type_name(*t)));
    }
    tail.push_str(&format!("element face {face_count}\n"));
    tail.push_str("property list uchar int vertex_indices\nend_header\n");

    // The pad line, "comment pad" plus 0..=7 spaces, aligns the vertex table to 8.
    let unpadded = h.len() + "comment pad\n".len() + tail.len();
    let spaces = (8 - unpadded % 8) % 8;
    h.push_str("comment pad");
    h.push_str(&" ".repeat(spaces));
    h.push('\n');
    h.push_str(&tail);
    debug_assert_eq!(h.len() % 8, 0);
    Ok(h)
}

/// The face records of a PLY, in face order: a `uchar` corner count and
/// that many little-endian `int` indices each.
pub(super) fn face_records(
    faces: FaceView<'_>,
    sink: &mut FaceSink<'_>,
) -> Result<(), ExportError> {
    let mut record = Vec::with_capacity(1 + 4 * crate::mesh::MAX_FACE_CORNERS);
    for f in 0..faces.len() {
        let corners = faces.face(f);
        record.clear();
        record.push(corners.len() as u8);
        for &i in corners {
            record.extend_from_slice(&(i as i32).to_le_bytes());
        }
        sink.push(&record)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::FaceBuf;
    use std::fs;

    /// What a test reads back from a PLY file written here.
    struct Parsed {
        header_len: usize,
        lines: Vec<String>,
        props: Vec<String>,
        vertices: Vec<f64>,
        faces: Vec<Vec<i32>>,
    }

    /// A minimal parser for exactly the layout this writer produces.
    fn parse(path: &Path) -> Parsed {
        let bytes = fs::read(path).unwrap();
        let end = b"end_header\n";
        let header_len = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let text = std::str::from_utf8(&bytes[..header_len]).unwrap();
        let lines: Vec<String> = text.lines().map(str::to_string).collect();
        assert_eq!(lines[0], "ply");
        assert_eq!(lines[1], "format binary_little_endian 1.0");
        let count = |elem: &str| -> usize {
            let l = lines.iter().find(|l| l.starts_with(elem)).unwrap();
            l.split_whitespace().nth(2).unwrap().parse().unwrap()
        };
        let (nv, nf) = (count("element vertex"), count("element face"));
        let props: Vec<String> = lines
            .iter()
            .filter_map(|l| l.strip_prefix("property double "))
            .map(str::to_string)
            .collect();
        assert!(lines.contains(&"property list uchar int vertex_indices".to_string()));
        let mut at = header_len;
        let vertices: Vec<f64> = (0..nv * props.len())
            .map(|_| {
                let v = f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
                at += 8;
                v
            })
            .collect();
        let mut faces = Vec::new();
        for _ in 0..nf {
            let n = bytes[at] as usize;
            at += 1;
            let face = (0..n)
                .map(|k| i32::from_le_bytes(bytes[at + 4 * k..at + 4 * k + 4].try_into().unwrap()))
                .collect();
            at += 4 * n;
            faces.push(face);
        }
        assert_eq!(at, bytes.len(), "trailing bytes");
        Parsed {
            header_len,
            lines,
            props,
            vertices,
            faces,
        }
    }

    fn quad_and_triangle() -> FaceBuf {
        let mut faces = FaceBuf::new();
        faces.push(&[0, 1, 2, 3]);
        faces.push(&[1, 4, 2]);
        faces
    }

    fn no_temp_files(dir: &Path) -> bool {
        fs::read_dir(dir)
            .unwrap()
            .all(|e| !e.unwrap().file_name().to_string_lossy().contains(".tmp-"))
    }

    #[test]
    fn rows_filled_in_any_order_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.ply");
        let faces = quad_and_triangle();
        let comments = vec!["made by a test".to_string()];
        let mut out =
            PlyOut::create(&path, 5, &["x", "y", "z", "h"], faces.view(), &comments).unwrap();
        let table = out.vertices_mut();
        assert_eq!(table.len(), 20);
        for v in (0..5).rev() {
            for p in 0..4 {
                table[4 * v + p] = v as f64 * 10.0 + p as f64 + 0.25;
            }
        }
        out.finish().unwrap();

        let got = parse(&path);
        assert_eq!(got.props, ["x", "y", "z", "h"]);
        assert!(got.lines.contains(&"comment made by a test".to_string()));
        let want: Vec<f64> = (0..20)
            .map(|i| (i / 4) as f64 * 10.0 + (i % 4) as f64 + 0.25)
            .collect();
        assert_eq!(got.vertices, want);
        assert_eq!(got.faces, vec![vec![0, 1, 2, 3], vec![1, 4, 2]]);
        assert!(no_temp_files(dir.path()));
    }

    /// Faces written later, into several files at once, from a chunk loop
    /// (more faces than one chunk), while the rows are filled: each file
    /// reads back as if written in one call.
    #[test]
    fn deferred_faces_go_into_every_file() {
        let dir = tempfile::tempdir().unwrap();
        let n = 300_000u32;
        let tri: Vec<u32> = (0..n - 2).flat_map(|i| [i, i + 1, i + 2]).collect();
        let faces = FaceView::Triangles(&tri);
        let props = [("x", ValueType::F64), ("edge", ValueType::U8)];
        let mut outs = Vec::new();
        let mut pending = Vec::new();
        for name in ["a.ply", "b.ply"] {
            let (o, p) = PlyOut::create_typed_deferred(
                &dir.path().join(name),
                n as usize,
                &props,
                faces,
                &[],
            )
            .unwrap();
            outs.push(o);
            pending.push(p);
        }
        std::thread::scope(|sc| {
            let writer = sc.spawn(|| write_pending_faces(&pending, faces));
            for (k, o) in outs.iter_mut().enumerate() {
                for (v, row) in o.vertex_bytes_mut().chunks_exact_mut(9).enumerate() {
                    row[..8].copy_from_slice(&((v + k) as f64).to_le_bytes());
                    row[8] = k as u8;
                }
            }
            writer.join().unwrap().unwrap();
        });
        for o in outs {
            o.finish().unwrap();
        }
        let whole = dir.path().join("whole.ply");
        let mut one = PlyOut::create_typed(&whole, n as usize, &props, faces, &[]).unwrap();
        for (v, row) in one.vertex_bytes_mut().chunks_exact_mut(9).enumerate() {
            row[..8].copy_from_slice(&(v as f64).to_le_bytes());
        }
        one.finish().unwrap();
        let want = fs::read(&whole).unwrap();
        assert_eq!(fs::read(dir.path().join("a.ply")).unwrap(), want);
        let b = fs::read(dir.path().join("b.ply")).unwrap();
        assert_eq!(b.len(), want.len());
        let table_end = want.len() - (n as usize - 2) * 13;
        assert_eq!(b[table_end..], want[table_end..], "the same faces");
    }

    /// A PLY whose deferred faces were never written is refused by
    /// `finish`, naming the file, and leaves nothing behind.
    #[test]
    fn unwritten_faces_are_refused_at_finish() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.ply");
        let tri = [0u32, 1, 2];
        let props = [("x", ValueType::F64), ("edge", ValueType::U8)];
        let (out, _pending) =
            PlyOut::create_typed_deferred(&path, 3, &props, FaceView::Triangles(&tri), &[])
                .unwrap();
        let e = out.finish().unwrap_err().to_string();
        assert!(
            e.contains("f.ply") && e.contains("faces are missing"),
            "{e}"
        );
        assert!(!path.exists());
        assert!(no_temp_files(dir.path()));
    }

    #[test]
    fn typed_rows_put_a_uchar_after_the_doubles() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.ply");
        let tri = [0u32, 1, 2];
        let props = [("x", ValueType::F64), ("edge", ValueType::U8)];
        let mut out =
            PlyOut::create_typed(&path, 3, &props, FaceView::Triangles(&tri), &[]).unwrap();
        assert_eq!(out.row_bytes(), 9);
        for (v, row) in out.vertex_bytes_mut().chunks_exact_mut(9).enumerate() {
            row[..8].copy_from_slice(&(v as f64 + 0.5).to_le_bytes());
            row[8] = (v % 2) as u8;
        }
        out.finish().unwrap();
        let bytes = fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("property double x\nproperty uchar edge\nelement face 1\n"));
        let start = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert_eq!(start % 8, 0);
        for v in 0..3 {
            let at = start + 9 * v;
            let x = f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
            assert_eq!((x, bytes[at + 8]), (v as f64 + 0.5, (v % 2) as u8));
        }
        // Then the face: count 3 and three little-endian ints.
        assert_eq!(bytes[start + 27], 3);
        assert_eq!(bytes.len(), start + 27 + 1 + 12);
    }

    #[test]
    #[should_panic(expected = "double properties only")]
    fn a_mixed_table_is_not_handed_out_as_doubles() {
        let dir = tempfile::tempdir().unwrap();
        let tri = [0u32, 1, 2];
        let props = [("x", ValueType::F64), ("edge", ValueType::U8)];
        let mut out = PlyOut::create_typed(
            &dir.path().join("m.ply"),
            3,
            &props,
            FaceView::Triangles(&tri),
            &[],
        )
        .unwrap();
        out.vertices_mut();
    }

    #[test]
    fn header_length_is_multiple_of_8() {
        let dir = tempfile::tempdir().unwrap();
        let tri = [0u32, 1, 2];
        // Vary the comment length through all residues mod 8.
        for extra in 0..16 {
            let path = dir.path().join(format!("h{extra}.ply"));
            let comments = vec!["c".repeat(extra)];
            let out =
                PlyOut::create(&path, 3, &["x"], FaceView::Triangles(&tri), &comments).unwrap();
            assert_eq!(out.out.table_start() % 8, 0);
            out.finish().unwrap();
            let got = parse(&path);
            assert_eq!(got.header_len % 8, 0);
            assert_eq!(got.vertices, [0.0; 3], "an unfilled table reads as zeros");
        }
    }

    #[test]
    fn dropped_without_finish_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gone.ply");
        let faces = quad_and_triangle();
        let mut out = PlyOut::create(&path, 5, &["x"], faces.view(), &[]).unwrap();
        out.vertices_mut()[0] = 1.0;
        drop(out);
        assert!(!path.exists());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn finish_replaces_an_existing_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.ply");
        fs::write(&path, b"old contents").unwrap();
        let tri = [0u32, 1, 2];
        let positions = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        write_mesh_ply(&path, &positions, &[], FaceView::Triangles(&tri)).unwrap();
        assert_eq!(parse(&path).vertices.len(), 9);
    }

    #[test]
    fn write_mesh_ply_puts_extra_after_xyz() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.ply");
        let positions = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]];
        let h = [0.1, 0.2, 0.3];
        let tri = [0u32, 1, 2];
        write_mesh_ply(
            &path,
            &positions,
            &[("height", &h)],
            FaceView::Triangles(&tri),
        )
        .unwrap();
        let got = parse(&path);
        assert_eq!(got.props, ["x", "y", "z", "height"]);
        assert_eq!(
            got.vertices,
            [1.0, 2.0, 3.0, 0.1, 4.0, 5.0, 6.0, 0.2, 7.0, 8.0, 9.0, 0.3]
        );
        assert_eq!(got.faces, vec![vec![0, 1, 2]]);
    }

    #[test]
    fn bad_inputs_are_errors_and_leave_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.ply");
        let mut big = FaceBuf::new();
        big.push(&(0..256).collect::<Vec<u32>>());
        let err = PlyOut::create(&path, 256, &["x"], big.view(), &[])
            .err()
            .unwrap();
        assert!(
            matches!(
                err,
                ExportError::FaceTooLarge {
                    face: 0,
                    corners: 256,
                    ..
                }
            ),
            "{err}"
        );

        let tri = [0u32, 1, 3];
        let err = PlyOut::create(&path, 3, &["x"], FaceView::Triangles(&tri), &[])
            .err()
            .unwrap();
        assert!(
            matches!(
                err,
                ExportError::FaceIndex {
                    face: 0,
                    index: 3,
                    ..
                }
            ),
            "{err}"
        );

        let tri = [0u32, 1, 2];
        for props in [&["x", "x"][..], &["a b"], &[""]] {
            let err = PlyOut::create(&path, 3, props, FaceView::Triangles(&tri), &[])
                .err()
                .unwrap();
            assert!(matches!(err, ExportError::PropertyName { .. }), "{err}");
        }
        let comments = vec!["ok".to_string(), "two\nlines".to_string()];
        let err = PlyOut::create(&path, 3, &["x"], FaceView::Triangles(&tri), &comments)
            .err()
            .unwrap();
        assert!(
            matches!(err, ExportError::Comment { index: 1, .. }),
            "{err}"
        );

        let positions = [[0.0; 3]; 3];
        let short = [1.0];
        let err = write_mesh_ply(
            &path,
            &positions,
            &[("h", &short)],
            FaceView::Triangles(&tri),
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                ExportError::ColumnLength {
                    len: 1,
                    expected: 3,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().starts_with(&path.display().to_string()));

        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn missing_directory_is_an_io_error_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no/such/dir/x.ply");
        let tri = [0u32, 1, 2];
        let err = PlyOut::create(&path, 3, &["x"], FaceView::Triangles(&tri), &[])
            .err()
            .unwrap();
        assert!(matches!(err, ExportError::Io { .. }));
        assert!(err.to_string().contains("x.ply"), "{err}");
    }

    #[test]
    fn empty_mesh() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.ply");
        let mut out =
            PlyOut::create(&path, 0, &["x", "y", "z"], FaceView::Triangles(&[]), &[]).unwrap();
        assert!(out.vertices_mut().is_empty());
        out.finish().unwrap();
        let got = parse(&path);
        assert!(got.vertices.is_empty() && got.faces.is_empty());
    }
}
