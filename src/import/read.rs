//! Reading a mesh file: format detection, the common validation of every
//! reader's output, and welding of coincident vertices.
//!
//! The readers (`ply`, `stl`, `obj`, `off`, and `x3p`, which triangulates a
//! grid) only parse; everything that holds
//! for every format (indices in range, faces of 3+ corners, a non-empty
//! mesh) is checked here once, after any reader. Coordinates and field values
//! are checked as the readers emit them (`sink::Emit`), where the reader
//! knows the line or byte.

use std::collections::HashMap;
use std::fs::File;
use std::hash::{BuildHasherDefault, Hash, Hasher};
use std::ops::Deref;
use std::path::Path;

use memmap2::Mmap;

use super::sink::{Emit, MeshBuilder, MeshSink};
use super::{ImportError, Place, obj, off, ply, stl, x3p};
use crate::mesh::Mesh;
use crate::progress::Progress;
use crate::store::{GridLayout, GridWriter, map_readonly};
use crate::vocab::LengthUnit;

/// When to merge vertices whose coordinates are exactly equal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Weld {
    /// Weld STL only: STL repeats every vertex once per facet.
    #[default]
    Auto,
    /// Weld every format.
    Always,
    /// Never weld, not even STL.
    Never,
}

/// What to read besides positions and faces, and whether to weld.
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// A per-vertex scalar property to read into [`Mesh::field`] (PLY only).
    /// `None` reads positions and faces only.
    pub field: Option<String>,
    pub weld: Weld,
}

/// Reads a PLY, STL, OBJ, OFF or X3P file into a validated [`Mesh`].
///
/// The format is found from the content (PLY, zip (X3P) and OFF magic,
/// binary STL size, ASCII STL `solid`/`facet`), else from the extension.
/// An X3P grid becomes the triangles of its valid points (`x3p.rs`). Positions and faces
/// keep the file's order; polygons stay polygons. With welding (see [`Weld`]),
/// vertices with equal coordinates (`-0.0 == 0.0`) become one, numbered in
/// order of first appearance; the field keeps the first vertex's value.
///
/// Every error names the file and the place (line, byte, face or vertex).
pub fn read_mesh(path: &Path, opts: &ReadOptions) -> Result<Mesh, ImportError> {
    let bytes = load(path)?;
    read_bytes(path, &bytes, opts)
}

/// Streams the values of the vertex property `name` of a PLY file, in file
/// order, to `values`, and returns how many there were (outputs made from
/// a band's PLY read it back this way, by the property's name).
pub fn read_vertex_values(
    path: &Path,
    name: &str,
    values: &mut dyn FnMut(&[f64]),
) -> Result<u64, ImportError> {
    struct Values<'f> {
        values: &'f mut dyn FnMut(&[f64]),
        count: u64,
    }
    impl MeshSink for Values<'_> {
        fn vertices(&mut self, _: &[[f64; 3]], field: &[f64]) -> Result<(), ImportError> {
            (self.values)(field);
            self.count += field.len() as u64;
            Ok(())
        }
        fn faces(&mut self, _: &[u64], _: &[u32]) -> Result<(), ImportError> {
            Ok(())
        }
    }
    let input = Input::open(path)?;
    let opts = ReadOptions {
        field: Some(name.to_string()),
        weld: Weld::Never,
    };
    let mut sink = Values { values, count: 0 };
    input.parse(path, &opts, &mut sink, None, &crate::progress::Silent)?;
    Ok(sink.count)
}

/// An input file mapped and its format detected, ready to be parsed into a
/// [`MeshSink`] by the streaming import.
pub(super) struct Input {
    bytes: FileBytes,
    format: Format,
    /// An X3P container's header, read and checked on open.
    x3p: Option<x3p::X3p>,
}

impl Input {
    pub(super) fn open(path: &Path) -> Result<Input, ImportError> {
        let bytes = load(path)?;
        let format = detect(path, &bytes)?;
        let x3p = match format {
            Format::X3p => Some(x3p::open(path, &bytes)?),
            _ => None,
        };
        Ok(Input { bytes, format, x3p })
    }

    /// The grid the points lie on (X3P), in metres.
    pub(super) fn grid(&self) -> Option<GridLayout> {
        self.x3p.as_ref().map(|x| x.layout)
    }

    /// The length unit the format fixes (X3P: metres), if it does.
    pub(super) fn units(&self) -> Option<LengthUnit> {
        self.x3p.as_ref().map(|_| LengthUnit::M)
    }

    /// How far there is to read, and in what: the file's bytes, or an X3P
    /// grid's points (its data are compressed inside the container).
    pub(super) fn extent(&self) -> (u64, &'static str) {
        match &self.x3p {
            Some(x) => (x.layout.points(), "points"),
            None => (self.bytes.len() as u64, "bytes"),
        }
    }

    /// SHA-256 of the file's bytes, lower-case hex.
    pub(super) fn sha256(&self) -> String {
        use sha2::Digest;
        let digest = sha2::Sha256::digest(&self.bytes[..]);
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// STL repeats vertices per facet: welded unless told otherwise.
    pub(super) fn is_stl(&self) -> bool {
        matches!(self.format, Format::StlBinary | Format::StlAscii)
    }

    /// Parses the file into `sink` in file order, without validating or
    /// welding (the streaming import does both); a grid's vertices are
    /// marked in `grid`. How far it has read goes to `progress` (in the
    /// units of [`Input::extent`]).
    pub(super) fn parse(
        &self,
        path: &Path,
        opts: &ReadOptions,
        sink: &mut dyn MeshSink,
        grid: Option<&mut GridWriter>,
        progress: &dyn Progress,
    ) -> Result<(), ImportError> {
        check_field(self.format, path, opts)?;
        let mut out = Emit::new(sink, path, opts.field.as_deref()).reporting(progress);
        match &self.x3p {
            Some(h) => x3p::read(path, &self.bytes, h, &mut out, grid)?,
            None => parse_into(self.format, path, &self.bytes, opts, &mut out)?,
        }
        out.finish()
    }
}

/// The formats [`read_mesh`] tells apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Format {
    Ply,
    StlBinary,
    StlAscii,
    Obj,
    Off,
    X3p,
}

impl Format {
    fn name(self) -> &'static str {
        match self {
            Format::Ply => "PLY",
            Format::StlBinary | Format::StlAscii => "STL",
            Format::Obj => "OBJ",
            Format::Off => "OFF",
            Format::X3p => "X3P",
        }
    }
}

/// [`read_mesh`] on bytes already in memory (`path` names them in errors).
pub(super) fn read_bytes(
    path: &Path,
    data: &[u8],
    opts: &ReadOptions,
) -> Result<Mesh, ImportError> {
    let mut builder = MeshBuilder::new(opts.field.as_deref());
    let format = detect(path, data)?;
    check_field(format, path, opts)?;
    {
        let mut out = Emit::new(&mut builder, path, opts.field.as_deref());
        match format {
            Format::X3p => x3p::read(path, data, &x3p::open(path, data)?, &mut out, None)?,
            _ => parse_into(format, path, data, opts, &mut out)?,
        }
        out.finish()?;
    }
    let mut mesh = builder.into_mesh();
    validate(path, &mesh)?;
    let is_stl = matches!(format, Format::StlBinary | Format::StlAscii);
    if opts.weld == Weld::Always || (opts.weld == Weld::Auto && is_stl) {
        weld(&mut mesh);
    }
    Ok(mesh)
}

/// Refuses a field for a format without vertex properties.
fn check_field(format: Format, path: &Path, opts: &ReadOptions) -> Result<(), ImportError> {
    if let Some(name) = &opts.field
        && format != Format::Ply
    {
        let msg = format!(
            "field `{name}` requested, but {} files have no vertex properties (only PLY has)",
            format.name()
        );
        return Err(ImportError::invalid(path, Place::File, msg));
    }
    Ok(())
}

/// Runs the reader of a mesh format (not X3P, whose header is read first)
/// into `out`.
fn parse_into(
    format: Format,
    path: &Path,
    data: &[u8],
    opts: &ReadOptions,
    out: &mut Emit<'_>,
) -> Result<(), ImportError> {
    match format {
        Format::Ply => ply::read(path, data, opts.field.as_deref(), out),
        Format::StlBinary => stl::read_binary(path, data, out),
        Format::StlAscii => stl::read_ascii(path, data, out),
        Format::Obj => obj::read(path, data, out),
        Format::Off => off::read(path, data, out),
        Format::X3p => unreachable!("X3P is read with its header"),
    }
}

/// Whether `path` is an X3P container (by its content, else its name), as
/// `import` would read it. Only a regular file is opened (opening a pipe
/// would wait for a writer); import refuses the others.
pub fn is_x3p(path: &Path) -> bool {
    let mut head = [0u8; 4];
    let regular = std::fs::metadata(path).is_ok_and(|m| m.is_file());
    let content = regular
        && std::fs::File::open(path)
            .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
            .is_ok();
    (content && x3p::has_magic(&head)) || extension(path) == "x3p"
}

fn extension(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

/// Content first, then extension.
fn detect(path: &Path, data: &[u8]) -> Result<Format, ImportError> {
    if data.starts_with(b"ply\n") || data.starts_with(b"ply\r\n") {
        return Ok(Format::Ply);
    }
    if x3p::has_magic(data) {
        return Ok(Format::X3p);
    }
    // Before OFF: an STL header is free text and may start with anything.
    if stl::is_binary(data) {
        return Ok(Format::StlBinary);
    }
    if off::has_magic(data) {
        return Ok(Format::Off);
    }
    if stl::is_ascii(data) {
        return Ok(Format::StlAscii);
    }
    match extension(path).as_str() {
        // The PLY reader reports the missing magic line.
        "ply" => Ok(Format::Ply),
        // The X3P reader says why it is no zip.
        "x3p" => Ok(Format::X3p),
        "stl" if stl::looks_ascii(data) => Ok(Format::StlAscii),
        // The binary reader says how the size disagrees with the facet count.
        "stl" => Ok(Format::StlBinary),
        "obj" => Ok(Format::Obj),
        // OFF's header keyword is optional.
        "off" => Ok(Format::Off),
        _ if obj::looks_like_obj(data) => Ok(Format::Obj),
        _ => Err(ImportError::invalid(
            path,
            Place::File,
            "not a mesh file (expected PLY, STL, OBJ, OFF or X3P)",
        )),
    }
}

/// The largest vertex count a `u32` face index can address.
pub(super) const MAX_VERTICES: u64 = u32::MAX as u64 + 1;

/// Checks what every reader's output must satisfy.
fn validate(path: &Path, mesh: &Mesh) -> Result<(), ImportError> {
    let bad = |place, msg: String| ImportError::invalid(path, place, msg);
    let nv = mesh.positions.len();
    if nv == 0 {
        return Err(bad(Place::File, "no vertices".into()));
    }
    if nv as u64 > MAX_VERTICES {
        return Err(bad(
            Place::File,
            format!("{nv} vertices, at most {MAX_VERTICES} are supported"),
        ));
    }
    if mesh.faces.is_empty() {
        return Err(bad(Place::File, "no faces".into()));
    }
    if let Some((name, values)) = &mesh.field
        && values.len() != nv
    {
        let msg = format!(
            "field `{name}` has {} values for {nv} vertices",
            values.len()
        );
        return Err(bad(Place::File, msg));
    }
    // Two cheap whole-array passes; the failing face is searched only on failure.
    let faces = &mesh.faces;
    let well_formed = faces.offsets.first() == Some(&0)
        && faces.offsets.last() == Some(&(faces.indices.len() as u64));
    if let Some(f) = faces
        .offsets
        .windows(2)
        .position(|w| w[1] < w[0].saturating_add(3))
    {
        let msg = match faces.offsets[f + 1].checked_sub(faces.offsets[f]) {
            Some(n) => format!("{n} corners, a face needs at least 3"),
            None => "corrupt face list".into(),
        };
        return Err(bad(Place::Face(f as u64), msg));
    }
    if !well_formed {
        return Err(bad(Place::File, "corrupt face list".into()));
    }
    let max = faces.indices.iter().copied().max().unwrap_or(0);
    if max as usize >= nv {
        let corner = faces
            .indices
            .iter()
            .position(|&ix| ix as usize >= nv)
            .unwrap_or(0);
        let f = faces
            .offsets
            .partition_point(|&o| o <= corner as u64)
            .saturating_sub(1);
        let ix = faces.indices[corner];
        return Err(index_out_of_range(path, f as u64, ix.into(), nv as u64));
    }
    Ok(())
}

/// The error of a face corner `index` that is not a vertex of `vertex_count`.
pub(super) fn index_out_of_range(
    path: &Path,
    face: u64,
    index: i64,
    vertex_count: u64,
) -> ImportError {
    let msg = format!("vertex index {index} out of range ({vertex_count} vertices)");
    ImportError::invalid(path, Place::Face(face), msg)
}

/// Merges vertices with equal coordinates (`-0.0` equal to `0.0`), numbering the
/// survivors in order of first appearance and remapping faces and field.
fn weld(mesh: &mut Mesh) {
    let n = mesh.positions.len();
    let mut first: HashMap<Key, u32, BuildHasherDefault<KeyHasher>> =
        HashMap::with_capacity_and_hasher(n / 4, Default::default());
    let mut remap = Vec::with_capacity(n);
    let mut positions = Vec::with_capacity(n);
    let mut kept = Vec::with_capacity(n);
    for (i, p) in mesh.positions.iter().enumerate() {
        // Adding +0.0 turns -0.0 into +0.0 and leaves every other value alone.
        let key = Key(p.map(|c| (c + 0.0).to_bits()));
        let next = positions.len() as u32;
        let id = *first.entry(key).or_insert(next);
        if id == next {
            positions.push(*p);
            kept.push(i);
        }
        remap.push(id);
    }
    if positions.len() == n {
        return;
    }
    for ix in &mut mesh.faces.indices {
        *ix = remap[*ix as usize];
    }
    if let Some((_, values)) = &mut mesh.field {
        *values = kept.iter().map(|&i| values[i]).collect();
    }
    mesh.positions = positions;
}

/// The bit patterns of a position's coordinates.
#[derive(PartialEq, Eq)]
struct Key([u64; 3]);

impl Hash for Key {
    fn hash<H: Hasher>(&self, state: &mut H) {
        for &c in &self.0 {
            state.write_u64(c);
        }
    }
}

/// A fast hasher for [`Key`]: multiply-rotate per word, then a full avalanche
/// (f32 coordinates converted to f64 have 29 zero low bits, which a plain
/// multiplicative hash would keep zero).
#[derive(Default)]
struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }

    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x517c_c1b7_2722_0a95);
    }

    fn finish(&self) -> u64 {
        // The murmur3 finaliser.
        let mut h = self.0;
        h ^= h >> 33;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
        h = h.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
        h ^ (h >> 33)
    }
}

/// The bytes of an input file.
enum FileBytes {
    Mapped(Mmap),
    Owned(Vec<u8>),
}

impl Deref for FileBytes {
    type Target = [u8];

    fn deref(&self) -> &[u8] {
        match self {
            FileBytes::Mapped(m) => m,
            FileBytes::Owned(v) => v,
        }
    }
}

/// Maps a regular non-empty file. Anything else is refused before it is
/// read: a device such as `/dev/zero` or a pipe may never end, and
/// standard input is not read. A file of length 0 is read as empty (a
/// kernel file such as `/proc/self/pagemap` claims 0 and never ends).
fn load(path: &Path) -> Result<FileBytes, ImportError> {
    let io = |e| ImportError::io(path, e);
    let meta = std::fs::metadata(path).map_err(|e| {
        if path == Path::new("-") && e.kind() == std::io::ErrorKind::NotFound {
            let msg = "reading a mesh from standard input is not supported: give its file name";
            return ImportError::invalid(path, Place::File, msg);
        }
        io(e)
    })?;
    refuse_unless_regular(path, &meta)?;
    let file = File::open(path).map_err(io)?;
    // Checked again on what was opened: the path may have changed since.
    let meta = file.metadata().map_err(io)?;
    refuse_unless_regular(path, &meta)?;
    if meta.len() == 0 {
        return Ok(FileBytes::Owned(Vec::new()));
    }
    // The map lives only while the file is parsed, and meshbands never
    // writes its input files.
    let map = map_readonly(&file).map_err(io)?;
    #[cfg(unix)]
    let _ = map.advise(memmap2::Advice::Sequential);
    Ok(FileBytes::Mapped(map))
}

fn refuse_unless_regular(path: &Path, meta: &std::fs::Metadata) -> Result<(), ImportError> {
    let ty = meta.file_type();
    if ty.is_file() {
        return Ok(());
    }
    let what = if ty.is_dir() {
        "a directory"
    } else {
        special_file_kind(&ty)
    };
    let msg = format!("{what}, not a regular file: import reads mesh files only");
    Err(ImportError::invalid(path, Place::File, msg))
}

#[cfg(unix)]
fn special_file_kind(ty: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ty.is_fifo() {
        "a pipe (FIFO)"
    } else if ty.is_char_device() {
        "a character device"
    } else if ty.is_block_device() {
        "a block device"
    } else if ty.is_socket() {
        "a socket"
    } else {
        "a special file"
    }
}

#[cfg(not(unix))]
fn special_file_kind(_: &std::fs::FileType) -> &'static str {
    "a special file"
}

#[cfg(test)]
pub(super) mod fixture {
    //! The small mesh every reader test writes in its format, and helpers.

    use std::path::{Path, PathBuf};

    use super::{ImportError, ReadOptions, Weld, read_bytes, read_mesh};
    use crate::mesh::{FaceBuf, Mesh};

    /// Six vertices, two triangles and a quad; vertices first appear in index
    /// order, so welded STL gives the same numbering. All values are exact in f32.
    pub const POSITIONS: [[f64; 3]; 6] = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.5],
        [1.0, 1.0, 0.25],
        [0.0, 1.0, -0.5],
        [2.0, 0.0, 1.5],
        [2.0, 1.0, -1.25],
    ];
    pub const FACES: [&[u32]; 3] = [&[0, 1, 2], &[0, 2, 3], &[1, 4, 5, 2]];
    /// The faces with the quad fan-split, for STL.
    pub const TRIANGLES: [&[u32]; 4] = [&[0, 1, 2], &[0, 2, 3], &[1, 4, 5], &[1, 5, 2]];
    pub const CONFIDENCE: [f64; 6] = [0.5, 1.0, 0.25, 0.75, 0.125, 2.0];

    pub fn mesh(faces: &[&[u32]]) -> Mesh {
        let mut buf = FaceBuf::new();
        for f in faces {
            buf.push(f);
        }
        Mesh {
            positions: POSITIONS.to_vec(),
            faces: buf,
            field: None,
        }
    }

    pub fn with_confidence(mut m: Mesh) -> Mesh {
        m.field = Some(("confidence".into(), CONFIDENCE.to_vec()));
        m
    }

    pub struct Dir(pub tempfile::TempDir);

    impl Dir {
        pub fn new() -> Dir {
            Dir(tempfile::TempDir::new().expect("temp dir"))
        }

        pub fn write(&self, name: &str, bytes: &[u8]) -> PathBuf {
            let p = self.0.path().join(name);
            std::fs::write(&p, bytes).expect("write test file");
            p
        }
    }

    /// Reads `path` both mapped and read into memory; both must agree.
    pub fn read(path: &Path, opts: &ReadOptions) -> Result<Mesh, ImportError> {
        let mapped = read_mesh(path, opts);
        let bytes = std::fs::read(path).expect("read test file");
        let owned = read_bytes(path, &bytes, opts);
        match (&mapped, &owned) {
            (Ok(a), Ok(b)) => assert_eq!(a, b),
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            _ => panic!("mapped and read disagree: {mapped:?} vs {owned:?}"),
        }
        mapped
    }

    pub fn opts(field: Option<&str>, weld: Weld) -> ReadOptions {
        ReadOptions {
            field: field.map(String::from),
            weld,
        }
    }

    /// Writes `bytes` as `name`, reads it, and returns the error message, which
    /// must name the file and contain every one of `parts`.
    pub fn error(name: &str, bytes: &[u8], opts: &ReadOptions, parts: &[&str]) -> String {
        let dir = Dir::new();
        let path = dir.write(name, bytes);
        let msg = match read(&path, opts) {
            Ok(m) => panic!("{name}: expected an error, got {m:?}"),
            Err(e) => e.to_string(),
        };
        assert!(msg.contains(name), "{msg:?} does not name {name}");
        for p in parts {
            assert!(msg.contains(p), "{msg:?} does not contain {p:?}");
        }
        assert!(!msg.contains('\n'), "{msg:?} is not one line");
        msg
    }

    /// Every prefix and some byte corruptions of `bytes` must read without panicking.
    pub fn no_panic(name: &str, bytes: &[u8]) {
        let path = PathBuf::from(name);
        let opts = [
            opts(None, Weld::Auto),
            opts(Some("confidence"), Weld::Always),
        ];
        for len in 0..bytes.len() {
            for o in &opts {
                let _ = read_bytes(&path, &bytes[..len], o);
            }
        }
        let mut next = crate::testing::xorshift(0x2545_f491_4f6c_dd1d);
        for _ in 0..2000 {
            let mut b = bytes.to_vec();
            for _ in 0..1 + next() % 4 {
                let i = (next() % b.len() as u64) as usize;
                b[i] = match next() % 4 {
                    0 => 0xff,
                    1 => 0,
                    2 => b"0123456789-. \n"[(next() % 14) as usize],
                    _ => next() as u8,
                };
            }
            for o in &opts {
                let _ = read_bytes(&path, &b, o);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::fixture::{self, Dir, opts};
    use super::*;

    #[test]
    fn unknown_content_and_extension_is_not_a_mesh() {
        let msg = fixture::error(
            "notes.txt",
            b"hello world\n",
            &ReadOptions::default(),
            &["file"],
        );
        assert!(
            msg.contains("not a mesh file (expected PLY, STL, OBJ, OFF or X3P)"),
            "{msg}"
        );
    }

    #[test]
    fn content_wins_over_extension() {
        let dir = Dir::new();
        let off = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        let p = dir.write("really_off.stl", off);
        let m = fixture::read(&p, &ReadOptions::default()).unwrap();
        assert_eq!(m.positions.len(), 3);
        let p = dir.write("noext", b"# comment\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
        assert_eq!(
            fixture::read(&p, &ReadOptions::default())
                .unwrap()
                .faces
                .len(),
            1
        );
    }

    #[test]
    fn field_is_only_for_ply() {
        let off = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        let o = opts(Some("confidence"), Weld::Auto);
        fixture::error("m.off", off, &o, &["file", "`confidence`", "OFF"]);
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let dir = Dir::new();
        let p = dir.0.path().join("absent.ply");
        let e = read_mesh(&p, &ReadOptions::default()).unwrap_err();
        assert!(matches!(e, ImportError::Io { .. }));
        assert!(e.to_string().contains("absent.ply"));
    }

    #[test]
    fn validation_errors_name_the_place() {
        let ok = ReadOptions::default();
        let tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
        fixture::error(
            "nan.obj",
            format!("{tri}v 1 nan 0\nf 1 2 3\n").as_bytes(),
            &ok,
            &["line 4", "vertex 3", "NaN"],
        );
        fixture::error(
            "inf.obj",
            format!("v 0 0 inf\n{tri}f 1 2 3\n").as_bytes(),
            &ok,
            &["line 1", "vertex 0", "inf"],
        );
        fixture::error(
            "big.obj",
            format!("{tri}v 0 -2e48 1e49\nf 1 2 3\n").as_bytes(),
            &ok,
            &["line 4", "vertex 3: coordinate z = 1e49 is beyond ±1e48"],
        );
        fixture::error(
            "two.obj",
            format!("{tri}f 1 2 3\nf 1 2\n").as_bytes(),
            &ok,
            &["face 1", "2 corners"],
        );
        let msg = format!("{tri}f 1 2 3\nf 1 2 7\n");
        fixture::error(
            "range.obj",
            msg.as_bytes(),
            &ok,
            &["face 1", "index 6", "3 vertices"],
        );
        fixture::error("nofaces.obj", tri.as_bytes(), &ok, &["file", "no faces"]);
        fixture::error(
            "novertices.obj",
            b"# nothing\n",
            &ok,
            &["file", "no vertices"],
        );
        fixture::error("empty.obj", b"", &ok, &["file", "no vertices"]);
    }

    #[test]
    fn weld_always_merges_other_formats_and_keeps_first_field_value() {
        let mut m = fixture::with_confidence(fixture::mesh(&fixture::FACES));
        // Vertex 6 duplicates vertex 2 (as -0.0 vs 0.0 in one coordinate).
        m.positions[3] = [0.0, 1.0, 0.0];
        m.positions.push([0.0, 1.0, -0.0]);
        m.field.as_mut().unwrap().1.push(9.0);
        m.faces.indices[5] = 6;
        weld(&mut m);
        assert_eq!(m.positions.len(), 6);
        assert_eq!(m.faces.indices[5], 3);
        assert_eq!(m.field.unwrap().1, fixture::CONFIDENCE.to_vec());
    }

    #[test]
    fn real_meshes_read_with_the_documented_counts() {
        let dir = std::env::var_os("MESHBANDS_REALDATA")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata"));
        let cases = [
            ("bun_zipper.ply", 35_947, 69_451),
            ("bun000_rangemesh.ply", 40_140, 78_336),
            ("nefertiti.obj", 49_971, 99_938),
            ("cgal_bunny00.off", 37_706, 75_408),
            ("sample-land_mesh.ply", 209_716, 409_373),
        ];
        for (name, nv, nf) in cases {
            let p = dir.join(name);
            if !p.exists() {
                eprintln!("skipping {name}: not in {}", dir.display());
                continue;
            }
            let m = read_mesh(&p, &ReadOptions::default()).unwrap();
            assert_eq!((m.positions.len(), m.faces.len()), (nv, nf), "{name}");
        }
        let p = dir.join("bun_zipper.ply");
        if p.exists() {
            let m = read_mesh(&p, &opts(Some("confidence"), Weld::Auto)).unwrap();
            assert_eq!(m.field.unwrap().1.len(), 35_947);
        }
    }
}
