//! The VTK XML PolyData format (`.vtp`), as ParaView and VTK's
//! `vtkXMLPolyDataReader` read it, with every array in raw appended data:
//! an XML head, the arrays' blocks (the mapped vertex table, then the
//! faces) and the closing tags, written through an [`OutFile`].
//!
//! Written here rather than through a VTK crate: `vtkio`, the one that
//! writes XML files, builds the whole data set in memory (and serialises a
//! copy of it), where a band file's table must be filled in place, in
//! parallel, from a memory map.
//!
//! ```text
//! +--------------------------------------------+ 0
//! | XML head: <VTKFile header_type="UInt64">,   |
//! | one <DataArray format="appended" offset=O>  |
//! | per array, <AppendedData encoding="raw">,   |
//! | whitespace, "_"                             |
//! +--------------------------------------------+ A (the offsets' origin)
//! | per array (points first, then the point     |
//! | data in property order): u64 byte count,    |
//! | then its values, components interleaved     |
//! | (the mapped part)                           |
//! +--------------------------------------------+
//! | connectivity: u64 byte count, every face's  |
//! | corners; offsets: u64 byte count, each      |
//! | face's end in connectivity; int32, or int64 |
//! | when the corners pass 2^31 - 1              |
//! +--------------------------------------------+
//! | "\n  </AppendedData>\n</VTKFile>\n"         |
//! +--------------------------------------------+ end of file
//! ```

use std::fmt::Write as _;
use std::path::Path;

use super::file::{FaceEncoding, FaceSink, check_faces, check_props, table_bytes, too_large};
use super::{Column, ExportError, OutFile, PendingFaces, ValueType};
use crate::mesh::FaceView;

/// What closes the file after the face blocks.
pub(super) const TAIL: &str = "\n  </AppendedData>\n</VTKFile>\n";

/// Creates a `.vtp` of `vertex_count` points and `faces`, every property
/// of `props` a point array, its table mapped; the faces go in later
/// through [`super::write_pending_faces`], before [`OutFile::finish`].
///
/// The first three properties, `x`, `y`, `z`, are the points (of the
/// first one's type). For each name `V` of `vectors`, the consecutive
/// properties `Vx`, `Vy`, `Vz` are one 3-component array `V`; every other
/// property is an array of its own. `scalars` names the array a viewer
/// colours by first. [`OutFile::columns`] has one column per property, in
/// the order of `props`.
///
/// # Panics
///
/// If a name of `vectors` does not have its three properties in a row.
pub fn create_vtp_deferred(
    path: &Path,
    vertex_count: usize,
    props: &[(&str, ValueType)],
    vectors: &[&str],
    scalars: Option<&str>,
    faces: FaceView<'_>,
    comments: &[String],
) -> Result<(OutFile, PendingFaces), ExportError> {
    let names: Vec<&str> = props.iter().map(|p| p.0).collect();
    check_props(path, &names)?;
    if names.len() < 3 || names[..3] != ["x", "y", "z"] {
        return Err(ExportError::NoPoints {
            path: path.to_path_buf(),
        });
    }
    check_faces(path, vertex_count, faces)?;
    let arrays = group_arrays(props, vectors);

    // The blocks' places: a byte count, then the values.
    let mut columns = vec![None; props.len()];
    let mut offsets = Vec::with_capacity(arrays.len());
    let mut at = 0usize;
    for a in &arrays {
        offsets.push(at);
        let size = a.ty.bytes();
        let bytes = table_bytes(path, vertex_count, size * a.props.len())?;
        for (k, &p) in a.props.iter().enumerate() {
            columns[p] = Some(Column {
                at: at + 8 + k * size,
                stride: size * a.props.len(),
                ty: props[p].1,
            });
        }
        at = at
            .checked_add(8)
            .and_then(|a| a.checked_add(bytes))
            .ok_or_else(|| too_large(path))?;
    }
    let table_len = at;
    let corners = faces.corner_count() as u64;
    let wide = corners > i32::MAX as u64;
    let index_bytes: u64 = if wide { 8 } else { 4 };
    let connectivity = at as u64;
    let face_offsets = connectivity + 8 + corners * index_bytes;
    let faces_len = 16 + (corners + faces.len() as u64) * index_bytes + TAIL.len() as u64;

    let mut head = String::from("<?xml version=\"1.0\"?>\n");
    for (index, c) in comments.iter().enumerate() {
        if c.contains(['\n', '\r']) {
            return Err(ExportError::Comment {
                path: path.to_path_buf(),
                index,
            });
        }
        let _ = writeln!(head, "<!-- {} -->", comment_text(c));
    }
    head.push_str(
        "<VTKFile type=\"PolyData\" version=\"0.1\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n",
    );
    head.push_str("  <PolyData>\n");
    let _ = writeln!(
        head,
        "    <Piece NumberOfPoints=\"{vertex_count}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"{}\">",
        faces.len()
    );
    head.push_str("      <PointData");
    if let Some(s) = scalars {
        let _ = write!(head, " Scalars=\"{}\"", escape(s));
    }
    if let Some(v) = arrays[1..].iter().find(|a| a.props.len() == 3) {
        let _ = write!(head, " Vectors=\"{}\"", escape(v.name));
    }
    head.push_str(">\n");
    for (a, &off) in arrays.iter().zip(&offsets).skip(1) {
        head.push_str("        ");
        data_array(&mut head, a, props, off as u64);
    }
    head.push_str("      </PointData>\n      <Points>\n        ");
    data_array(&mut head, &arrays[0], props, 0);
    head.push_str("      </Points>\n      <Polys>\n");
    let int = if wide { "Int64" } else { "Int32" };
    let _ = writeln!(
        head,
        "        <DataArray type=\"{int}\" Name=\"connectivity\" format=\"appended\" offset=\"{connectivity}\"/>"
    );
    let _ = writeln!(
        head,
        "        <DataArray type=\"{int}\" Name=\"offsets\" format=\"appended\" offset=\"{face_offsets}\"/>"
    );
    head.push_str("      </Polys>\n    </Piece>\n  </PolyData>\n");
    head.push_str("  <AppendedData encoding=\"raw\">\n   _");

    let columns = columns
        .into_iter()
        .map(|c| c.expect("every property is in an array"))
        .collect();
    let (mut out, pending) = OutFile::create(
        path,
        head.as_bytes(),
        table_len,
        columns,
        faces_len,
        FaceEncoding::Vtp { wide },
    )?;
    // Each block's byte count goes before its values.
    let table = out.table_mut();
    for (a, &off) in arrays.iter().zip(&offsets) {
        let bytes = (vertex_count * a.ty.bytes() * a.props.len()) as u64;
        table[off..off + 8].copy_from_slice(&bytes.to_le_bytes());
    }
    Ok((out, pending))
}

/// One VTK array: its name, its properties (indices into `props`, one per
/// component) and its type.
struct Array<'p> {
    name: &'p str,
    props: Vec<usize>,
    ty: ValueType,
}

/// The points (the first three properties), then the point data arrays in
/// property order, each name of `vectors` one array of its three.
fn group_arrays<'p>(props: &[(&'p str, ValueType)], vectors: &[&'p str]) -> Vec<Array<'p>> {
    let mut arrays = vec![Array {
        name: "Points",
        props: vec![0, 1, 2],
        ty: props[0].1,
    }];
    let mut p = 3;
    while p < props.len() {
        let (name, ty) = props[p];
        let vector = vectors.iter().find(|v| name == format!("{v}x"));
        if let Some(&v) = vector {
            let run = p..p + 3;
            assert!(
                run.end <= props.len()
                    && props[run.clone()]
                        .iter()
                        .zip(["x", "y", "z"])
                        .all(|(q, c)| q.0 == format!("{v}{c}") && q.1 == ty),
                "vector {v}: {v}x {v}y {v}z of one type, in a row"
            );
            arrays.push(Array {
                name: v,
                props: run.collect(),
                ty,
            });
            p += 3;
        } else {
            arrays.push(Array {
                name,
                props: vec![p],
                ty,
            });
            p += 1;
        }
    }
    arrays
}

/// One `<DataArray .../>` line of `a`, its block at `offset`.
fn data_array(head: &mut String, a: &Array<'_>, props: &[(&str, ValueType)], offset: u64) {
    let ty = match a.ty {
        ValueType::F64 => "Float64",
        ValueType::F32 => "Float32",
        ValueType::U8 => "UInt8",
    };
    let _ = write!(head, "<DataArray type=\"{ty}\" Name=\"{}\"", escape(a.name));
    if a.props.len() > 1 {
        let _ = write!(head, " NumberOfComponents=\"{}\"", a.props.len());
        if a.name != "Points" {
            for (k, &p) in a.props.iter().enumerate() {
                let _ = write!(head, " ComponentName{k}=\"{}\"", escape(props[p].0));
            }
        }
    }
    let _ = writeln!(head, " format=\"appended\" offset=\"{offset}\"/>");
}

/// `s` as an XML attribute value.
fn escape(s: &str) -> String {
    let mut e = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => e.push_str("&amp;"),
            '<' => e.push_str("&lt;"),
            '>' => e.push_str("&gt;"),
            '"' => e.push_str("&quot;"),
            c => e.push(c),
        }
    }
    e
}

/// `c` as the text of an XML comment, which may hold neither `--` nor a
/// final `-`: each `--` is written `- -`.
fn comment_text(c: &str) -> String {
    let mut t = c.to_string();
    while t.contains("--") {
        t = t.replace("--", "- -");
    }
    if t.ends_with('-') {
        t.push(' ');
    }
    t
}

/// The face blocks of a `.vtp` and its closing tags: connectivity (every
/// face's corners), offsets (each face's end in connectivity), each after
/// its byte count, as `int32`, or `int64` if `wide`.
pub(super) fn face_blocks(
    faces: FaceView<'_>,
    wide: bool,
    sink: &mut FaceSink<'_>,
) -> Result<(), ExportError> {
    let size = if wide { 8u64 } else { 4 };
    let put = |sink: &mut FaceSink<'_>, v: u64| {
        if wide {
            sink.push(&(v as i64).to_le_bytes())
        } else {
            sink.push(&(v as i32).to_le_bytes())
        }
    };
    sink.push(&(faces.corner_count() as u64 * size).to_le_bytes())?;
    for f in 0..faces.len() {
        for &i in faces.face(f) {
            put(sink, u64::from(i))?;
        }
    }
    sink.push(&(faces.len() as u64 * size).to_le_bytes())?;
    let mut end = 0u64;
    for f in 0..faces.len() {
        end += faces.face(f).len() as u64;
        put(sink, end)?;
    }
    sink.push(TAIL.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::write_pending_faces;
    use crate::mesh::FaceBuf;

    /// The offset attribute of the `<DataArray` whose `Name` is `name`.
    fn offset_of(head: &str, name: &str) -> usize {
        let line = head
            .lines()
            .find(|l| l.contains(&format!("Name=\"{name}\"")))
            .unwrap_or_else(|| panic!("no array {name}"));
        let at = line.find("offset=\"").unwrap() + 8;
        line[at..].split('"').next().unwrap().parse().unwrap()
    }

    /// A block's values as u64 bit patterns of `size` bytes each.
    fn block(data: &[u8], offset: usize, size: usize) -> Vec<u64> {
        let len = u64::from_le_bytes(data[offset..offset + 8].try_into().unwrap()) as usize;
        data[offset + 8..offset + 8 + len]
            .chunks_exact(size)
            .map(|c| {
                let mut b = [0u8; 8];
                b[..size].copy_from_slice(c);
                u64::from_le_bytes(b)
            })
            .collect()
    }

    #[test]
    fn arrays_and_faces_land_where_the_head_says() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.vtp");
        let mut faces = FaceBuf::new();
        faces.push(&[0, 1, 2, 3]);
        faces.push(&[1, 4, 2]);
        let props = [
            ("x", ValueType::F32),
            ("y", ValueType::F32),
            ("z", ValueType::F32),
            ("dx", ValueType::F32),
            ("dy", ValueType::F32),
            ("dz", ValueType::F32),
            ("h&t", ValueType::F32),
            ("edge", ValueType::U8),
        ];
        let comments = vec!["store a--b-".to_string()];
        let (mut out, pending) = create_vtp_deferred(
            &path,
            5,
            &props,
            &["d"],
            Some("h&t"),
            faces.view(),
            &comments,
        )
        .unwrap();
        let columns = out.columns().to_vec();
        let table = out.table_mut();
        for v in 0..5 {
            for (p, c) in columns.iter().enumerate() {
                let at = c.at + v * c.stride;
                match c.ty {
                    ValueType::F32 => table[at..at + 4]
                        .copy_from_slice(&(10.0 * v as f32 + p as f32).to_le_bytes()),
                    ValueType::U8 => table[at] = (v % 2) as u8,
                    ValueType::F64 => unreachable!(),
                }
            }
        }
        write_pending_faces(std::slice::from_ref(&pending), faces.view()).unwrap();
        out.finish().unwrap();

        let bytes = std::fs::read(&path).unwrap();
        let start = bytes.windows(2).position(|w| w == b" _").unwrap() + 2;
        let head = std::str::from_utf8(&bytes[..start]).unwrap();
        assert!(head.contains("<!-- store a- -b-  -->"), "{head}");
        assert!(head.contains("Scalars=\"h&amp;t\" Vectors=\"d\""), "{head}");
        assert!(head.contains("ComponentName0=\"dx\""), "{head}");
        let data = &bytes[start..];
        let f32s = |name: &str, size| -> Vec<f32> {
            block(data, offset_of(head, name), size)
                .iter()
                .map(|&b| f32::from_bits(b as u32))
                .collect()
        };
        let points = f32s("Points", 4);
        assert_eq!(points.len(), 15);
        assert_eq!(points[3..6], [10.0, 11.0, 12.0]);
        assert_eq!(f32s("d", 4)[12..], [43.0, 44.0, 45.0]);
        assert_eq!(f32s("h&amp;t", 4), [6.0, 16.0, 26.0, 36.0, 46.0]);
        assert_eq!(block(data, offset_of(head, "edge"), 1), [0, 1, 0, 1, 0]);
        assert_eq!(
            block(data, offset_of(head, "connectivity"), 4),
            [0, 1, 2, 3, 1, 4, 2]
        );
        assert_eq!(block(data, offset_of(head, "offsets"), 4), [4, 7]);
        assert!(bytes.ends_with(TAIL.as_bytes()));
    }

    #[test]
    fn a_file_without_xyz_first_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("n.vtp");
        let props = [
            ("y", ValueType::F64),
            ("x", ValueType::F64),
            ("z", ValueType::F64),
        ];
        let tri = [0u32, 1, 2];
        let e = create_vtp_deferred(&path, 3, &props, &[], None, FaceView::Triangles(&tri), &[])
            .unwrap_err();
        assert!(matches!(e, ExportError::NoPoints { .. }), "{e}");
        assert!(e.to_string().contains("n.vtp"), "{e}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
