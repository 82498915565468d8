//! ISO 25178-72 X3P (ISO 5436-2 XML) areal data: the zip container, its
//! `main.xml`, the point data (a binary file or a list in the XML), the
//! validity of each point, and the grid triangulated into a mesh.
//!
//! The grid is read row by row and triangulated as it comes: each cell of
//! four valid corners becomes two triangles split along the same diagonal,
//! from point (i, j) to (i + 1, j + 1), in every cell; a cell of three
//! valid corners the one triangle they make. The fixed diagonal keeps the
//! operator independent of the heights and gives every inner vertex the
//! same area (six triangles, Δx·Δy), which the heat kernel's mass matrix
//! needs; on the right triangles of a grid the diagonal edge's cotangent
//! weight is zero, so its direction leaves the Laplacian the five-point
//! one. A valid point in no triangle (all its neighbours invalid) is no
//! vertex: it has nothing to be filtered with.
//!
//! Vertices are numbered in grid order (x fastest, then y) and lie at
//! `offset + (i, j) · increment`, z as stored, in metres. Memory holds three
//! rows, whatever the grid's size.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Cursor, Read};
use std::path::Path;

use md5::{Digest, Md5};
use quick_xml::events::Event;
use zip::ZipArchive;

use super::sink::{Emit, MAX_MAGNITUDE};
use super::{ImportError, Place};
use crate::store::{GridLayout, GridWriter};

/// A container's header: where everything is and what the axes are, read
/// from `main.xml` before any point is.
#[derive(Debug, Clone)]
pub(super) struct X3p {
    main: String,
    pub(super) layout: GridLayout,
    z: ZAxis,
    data: Data,
}

#[derive(Debug, Clone, Copy)]
struct ZAxis {
    ty: DataType,
    /// The scale of integer heights (metres per count); float heights are
    /// metres as stored and their increment only states the resolution.
    increment: f64,
    offset: f64,
}

impl ZAxis {
    fn height(&self, raw: f64) -> f64 {
        match self.ty {
            DataType::I16 | DataType::I32 => raw * self.increment + self.offset,
            DataType::F32 | DataType::F64 => raw + self.offset,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DataType {
    I16,
    I32,
    F32,
    F64,
}

impl DataType {
    fn bytes(self) -> usize {
        match self {
            DataType::I16 => 2,
            DataType::I32 | DataType::F32 => 4,
            DataType::F64 => 8,
        }
    }

    fn decode(self, b: &[u8]) -> f64 {
        match self {
            DataType::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            DataType::I32 => f64::from(i32::from_le_bytes(b.try_into().expect("4 bytes"))),
            DataType::F32 => f64::from(f32::from_le_bytes(b.try_into().expect("4 bytes"))),
            DataType::F64 => f64::from_le_bytes(b.try_into().expect("8 bytes")),
        }
    }
}

#[derive(Debug, Clone)]
enum Data {
    /// `Record3/DataLink`: a binary file, and the validity bits if linked.
    Binary {
        member: String,
        md5: Option<[u8; 16]>,
        valid: Option<(String, Option<[u8; 16]>)>,
    },
    /// `Record3/DataList`: one `Datum` per point in `main.xml`.
    List,
}

/// Whether `data` starts like a zip container.
pub(super) fn has_magic(data: &[u8]) -> bool {
    data.starts_with(b"PK\x03\x04")
}

/// Reads the container's header and checks that the data it links to is
/// there with the size the dimensions need; no point is read.
pub(super) fn open(path: &Path, data: &[u8]) -> Result<X3p, ImportError> {
    let mut zip = archive(path, data)?;
    let main = find_main(path, &zip)?;
    let fields = {
        let entry = zip
            .by_name(&main)
            .map_err(|e| bad(path, format!("{main}: {e}")))?;
        read_header(path, &main, BufReader::new(entry))?
    };
    let h = Header {
        path,
        main: &main,
        fields: &fields,
    };
    let z = h.z_axis()?;
    let [nx, ny] = h.dimensions()?;
    let layout = GridLayout {
        size: [nx, ny],
        increment: [h.increment("CX")?, h.increment("CY")?],
        offset: [h.offset("CX")?, h.offset("CY")?],
    };
    let data = match h.has("Record3/DataList") {
        true => Data::List,
        false => h.data_link(&mut zip, &layout, z.ty)?,
    };
    Ok(X3p {
        main,
        layout,
        z,
        data,
    })
}

impl Header<'_> {
    /// A surface (`SUR`) on incremental x and y axes, and its z axis.
    fn z_axis(&self) -> Result<ZAxis, ImportError> {
        let feature = "Record1/FeatureType";
        match self.text(feature)? {
            "SUR" => {}
            "PRF" => return Err(self.unsupported(feature, "PRF", "a profile, not a surface")),
            "PCL" => return Err(self.unsupported(feature, "PCL", "a point cloud, not a grid")),
            other => return Err(self.unsupported(feature, other, "not SUR, a surface")),
        }
        for axis in ["CX", "CY"] {
            let at = format!("Record1/Axes/{axis}/AxisType");
            match self.text(&at)? {
                "I" => {}
                other => {
                    let why = "only incremental (I) x and y axes, a grid, are read";
                    return Err(self.unsupported(&at, other, why));
                }
            }
        }
        let at = "Record1/Axes/CZ/AxisType";
        match self.text(at)? {
            "A" => {}
            other => return Err(self.unsupported(at, other, "the z axis must be absolute (A)")),
        }
        let at = "Record1/Axes/CZ/DataType";
        let ty = match self.text(at)? {
            "I" => DataType::I16,
            "L" => DataType::I32,
            "F" => DataType::F32,
            "D" => DataType::F64,
            other => return Err(self.unsupported(at, other, "not I, L, F or D")),
        };
        Ok(ZAxis {
            ty,
            increment: self.increment("CZ")?,
            offset: self.offset("CZ")?,
        })
    }

    /// An axis's increment: required for x and y (the grid's spacing); the
    /// z axis's scales integer heights and defaults to 1.
    fn increment(&self, axis: &str) -> Result<f64, ImportError> {
        let at = format!("Record1/Axes/{axis}/Increment");
        let v = match self.number(&at)? {
            Some(v) => v,
            None if axis == "CZ" => 1.0,
            None => return Err(self.error(&at, "missing: an incremental axis needs its spacing")),
        };
        if !(v.is_finite() && v != 0.0 && v.abs() <= MAX_MAGNITUDE) {
            return Err(self.error(&at, format!("{v} is not a spacing (finite, not 0)")));
        }
        Ok(v)
    }

    /// An axis's offset, 0 if absent or empty.
    fn offset(&self, axis: &str) -> Result<f64, ImportError> {
        let at = format!("Record1/Axes/{axis}/Offset");
        let v = self.number(&at)?.unwrap_or(0.0);
        if !v.is_finite() || v.abs() > MAX_MAGNITUDE {
            let msg = format!("{v} is not a finite offset within ±{MAX_MAGNITUDE:e}");
            return Err(self.error(&at, msg));
        }
        Ok(v)
    }

    /// SizeX and SizeY of a matrix of one layer, at most [`MAX_POINTS`].
    fn dimensions(&self) -> Result<[u64; 2], ImportError> {
        if self.has("Record3/ListDimension") {
            let why = "a list of points, not a matrix (MatrixDimension)";
            return Err(self.unsupported("Record3/ListDimension", "present", why));
        }
        let size = |at: &str| -> Result<u64, ImportError> {
            let s = self.text(at)?;
            s.parse::<u64>()
                .ok()
                .filter(|&n| n > 0)
                .ok_or_else(|| self.error(at, format!("`{s}` is not a positive whole number")))
        };
        let (nx, ny) = (
            size("Record3/MatrixDimension/SizeX")?,
            size("Record3/MatrixDimension/SizeY")?,
        );
        let layers = size("Record3/MatrixDimension/SizeZ")?;
        if layers != 1 {
            let at = "Record3/MatrixDimension/SizeZ";
            return Err(self.unsupported(at, &layers.to_string(), "only one layer is read"));
        }
        if nx.checked_mul(ny).is_none_or(|p| p > MAX_POINTS) {
            let msg = format!("a grid of {nx} × {ny} points is more than the {MAX_POINTS} read");
            return Err(self.error("Record3/MatrixDimension/SizeX", msg));
        }
        Ok([nx, ny])
    }

    /// `Record3/DataLink`: the data file (and validity file) in the
    /// container, each of the size the grid needs, and their checksums.
    fn data_link(
        &self,
        zip: &mut Archive<'_>,
        layout: &GridLayout,
        ty: DataType,
    ) -> Result<Data, ImportError> {
        let [nx, ny] = layout.size;
        let points = layout.points();
        let dir = self.main.strip_suffix("main.xml").unwrap_or("");
        let member_of = |zip: &mut Archive<'_>, at: &str, need: u64, what: &str| {
            let name = resolve(self.path, zip, dir, self.text(at)?, at, self.main)?;
            let has = entry_size(self.path, zip, &name)?;
            if has != need {
                let msg = format!(
                    "{name}: {has} bytes, but {nx} × {ny} points (SizeX × SizeY) of {what} need {need}"
                );
                return Err(bad(self.path, msg));
            }
            Ok(name)
        };
        let what = format!("{} bytes (CZ DataType)", ty.bytes());
        let member = member_of(
            zip,
            "Record3/DataLink/PointDataLink",
            points * ty.bytes() as u64,
            &what,
        )?;
        let valid_at = "Record3/DataLink/ValidPointsLink";
        let valid = match self.fields.get(valid_at).map(String::as_str) {
            None | Some("") => None,
            Some(_) => Some((
                member_of(zip, valid_at, points.div_ceil(8), "one bit")?,
                self.digest("Record3/DataLink/MD5ChecksumValidPoints")?,
            )),
        };
        Ok(Data::Binary {
            member,
            md5: self.digest("Record3/DataLink/MD5ChecksumPointData")?,
            valid,
        })
    }
}

/// Reads every point of the container `x3p` was opened from into `out`:
/// vertices and triangles, row by row; marks each vertex's grid point in
/// `grid`. Checks the data file's MD5 checksum (and the validity file's)
/// once all of it is read.
pub(super) fn read(
    path: &Path,
    data: &[u8],
    x3p: &X3p,
    out: &mut Emit<'_>,
    mut grid: Option<&mut GridWriter>,
) -> Result<(), ImportError> {
    let mut mesher = Mesher::new(x3p.layout);
    let [nx, ny] = x3p.layout.size.map(|n| n as usize);
    let mut row = Vec::with_capacity(nx);
    match &x3p.data {
        Data::Binary { member, md5, valid } => {
            // Two archives over the same bytes: the points and their bits
            // are read side by side.
            let (mut zip, mut zip2) = (archive(path, data)?, archive(path, data)?);
            let mut points = Checked::open(path, &mut zip, member)?;
            let mut bits = match valid {
                Some((name, _)) => Some(Bits::new(Checked::open(path, &mut zip2, name)?)),
                None => None,
            };
            let size = x3p.z.ty.bytes();
            let mut raw = vec![0u8; nx * size];
            for j in 0..ny {
                points.read_exact(path, &mut raw)?;
                row.clear();
                for (i, b) in raw.chunks_exact(size).enumerate() {
                    let measured = match &mut bits {
                        Some(bits) => bits.next(path)?,
                        None => true,
                    };
                    let z = x3p.z.height(x3p.z.ty.decode(b));
                    row.push(check_height(path, member, i, j, z, measured)?);
                }
                mesher.row(&row, out, grid.as_deref_mut())?;
            }
            points.finish(path, *md5)?;
            if let (Some(bits), Some((_, digest))) = (bits, valid) {
                bits.finish(path, *digest)?;
            }
        }
        Data::List => {
            let mut zip = archive(path, data)?;
            let entry = zip
                .by_name(&x3p.main)
                .map_err(|e| bad(path, format!("{}: {e}", x3p.main)))?;
            let mut datum = 0u64;
            let points = x3p.layout.points();
            read_list(path, &x3p.main, BufReader::new(entry), |text| {
                if datum == points {
                    return Err(bad(
                        path,
                        format!(
                            "{}, Record3/DataList: more than the SizeX × SizeY = {nx} × {ny} points",
                            x3p.main
                        ),
                    ));
                }
                let (i, j) = ((datum % nx as u64) as usize, (datum / nx as u64) as usize);
                let z = match text.rsplit(';').next().map(str::trim) {
                    None | Some("") => f64::NAN,
                    Some(v) => {
                        let raw: f64 = v.parse().map_err(|_| {
                            bad(path, format!(
                                "{}, Record3/DataList, Datum {datum} (point ({i}, {j})): `{v}` is not a number",
                                x3p.main
                            ))
                        })?;
                        x3p.z.height(raw)
                    }
                };
                let where_ = format!("{}, Record3/DataList", x3p.main);
                row.push(check_height(path, &where_, i, j, z, true)?);
                datum += 1;
                if row.len() == nx {
                    mesher.row(&row, out, grid.as_deref_mut())?;
                    row.clear();
                }
                Ok(())
            })?;
            if datum != points {
                return Err(bad(
                    path,
                    format!(
                        "{}, Record3/DataList: {datum} points, but SizeX × SizeY = {nx} × {ny} need {points}",
                        x3p.main
                    ),
                ));
            }
        }
    }
    mesher.finish(out, grid)
}

/// The most grid points read: every one could be a vertex, and a store
/// numbers vertices in a `u32`.
const MAX_POINTS: u64 = 1 << 32;

/// The error of something wrong in the container (`what` names the member
/// and the place in it).
fn bad(path: &Path, what: impl Into<String>) -> ImportError {
    ImportError::invalid(path, Place::File, what)
}

/// A point's height as imported: NaN for a point that is not measured
/// (cleared in the validity file, or not a finite number); an error for a
/// finite one beyond what the areal parameters can sum.
fn check_height(
    path: &Path,
    member: &str,
    i: usize,
    j: usize,
    z: f64,
    measured: bool,
) -> Result<f64, ImportError> {
    if !measured || !z.is_finite() {
        return Ok(f64::NAN);
    }
    if z.abs() > MAX_MAGNITUDE {
        return Err(bad(
            path,
            format!(
                "{member}, point ({i}, {j}): z = {z:e} is beyond ±{MAX_MAGNITUDE:e} (the areal parameters would overflow)"
            ),
        ));
    }
    Ok(z)
}

type Archive<'d> = ZipArchive<Cursor<&'d [u8]>>;

fn archive<'d>(path: &Path, data: &'d [u8]) -> Result<Archive<'d>, ImportError> {
    ZipArchive::new(Cursor::new(data)).map_err(|e| {
        bad(
            path,
            format!("not an X3P container (a zip archive of main.xml and its data): {e}"),
        )
    })
}

/// The member that is `main.xml`: at the root, or alone in one folder (as
/// zipping a folder by hand makes it; macOS's `__MACOSX/` copies ignored).
fn find_main(path: &Path, zip: &Archive<'_>) -> Result<String, ImportError> {
    let names: Vec<String> = zip
        .file_names()
        .filter(|n| (*n == "main.xml" || n.ends_with("/main.xml")) && !n.starts_with("__MACOSX/"))
        .map(str::to_string)
        .collect();
    match names.as_slice() {
        _ if names.iter().any(|n| n == "main.xml") => Ok("main.xml".into()),
        [one] => Ok(one.clone()),
        [] => Err(bad(path, "no main.xml in the container: not an X3P file")),
        several => Err(bad(
            path,
            format!(
                "{} main.xml files in the container ({}): which one is meant is unclear",
                several.len(),
                several.join(", ")
            ),
        )),
    }
}

/// The member a link of `main.xml` (in folder `dir`) names.
fn resolve(
    path: &Path,
    zip: &Archive<'_>,
    dir: &str,
    link: &str,
    at: &str,
    main: &str,
) -> Result<String, ImportError> {
    let link = link.trim().replace('\\', "/");
    let link = link.trim_start_matches("./");
    let beside = format!("{dir}{link}");
    for name in [beside.as_str(), link] {
        if zip.index_for_name(name).is_some() {
            return Ok(name.to_string());
        }
    }
    Err(bad(
        path,
        format!("{main}, {at}: `{link}` is not in the container"),
    ))
}

fn entry_size(path: &Path, zip: &mut Archive<'_>, name: &str) -> Result<u64, ImportError> {
    zip.by_name(name)
        .map(|e| e.size())
        .map_err(|e| bad(path, format!("{name}: {e}")))
}

/// The text of `main.xml`'s elements that the header needs, by path below
/// the root (`Record1/Axes/CX/Increment`); empty for an element without
/// text, so that presence can be asked.
type Fields = HashMap<String, String>;

struct Header<'a> {
    path: &'a Path,
    main: &'a str,
    fields: &'a Fields,
}

impl Header<'_> {
    fn error(&self, at: &str, msg: impl std::fmt::Display) -> ImportError {
        bad(self.path, format!("{}, {at}: {msg}", self.main))
    }

    fn unsupported(&self, at: &str, value: &str, why: &str) -> ImportError {
        self.error(at, format!("`{value}` is not supported: {why}"))
    }

    fn has(&self, at: &str) -> bool {
        self.fields.contains_key(at)
    }

    /// A required element's text.
    fn text(&self, at: &str) -> Result<&str, ImportError> {
        match self.fields.get(at).map(String::as_str) {
            Some(t) if !t.is_empty() => Ok(t),
            _ => Err(self.error(at, "missing")),
        }
    }

    /// An optional number (absent or empty: `None`).
    fn number(&self, at: &str) -> Result<Option<f64>, ImportError> {
        match self.fields.get(at).map(String::as_str) {
            None | Some("") => Ok(None),
            Some(s) => s
                .parse()
                .map(Some)
                .map_err(|_| self.error(at, format!("`{s}` is not a number"))),
        }
    }

    /// An optional MD5 checksum, 32 hexadecimal digits (absent or empty:
    /// `None`, nothing to check).
    fn digest(&self, at: &str) -> Result<Option<[u8; 16]>, ImportError> {
        let s = match self.fields.get(at).map(String::as_str) {
            None | Some("") => return Ok(None),
            Some(s) => s,
        };
        let mut d = [0u8; 16];
        let hex = s.as_bytes();
        let ok = hex.len() == 32
            && d.iter_mut().zip(hex.chunks(2)).all(|(b, pair)| {
                let pair = std::str::from_utf8(pair).unwrap_or("");
                u8::from_str_radix(pair, 16).map(|v| *b = v).is_ok()
            });
        if !ok {
            return Err(self.error(
                at,
                format!("`{s}` is not an MD5 checksum (32 hexadecimal digits)"),
            ));
        }
        Ok(Some(d))
    }
}

/// What [`walk`] reports of `main.xml`: an element's start, or its end
/// with its text (trimmed); the key is the path below the root.
enum Visit<'a> {
    Start(&'a str),
    End(&'a str, &'a str),
}

/// Whether [`walk`] goes on.
enum Flow {
    Go,
    Stop,
}

/// Streams `main.xml`'s elements below the root to `visit` (namespace
/// prefixes dropped; the root's name is not checked, since files name it
/// `ISO5436_2` or `ISO5436`); stops at the end or when `visit` says so.
fn walk(
    path: &Path,
    main: &str,
    reader: impl BufRead,
    mut visit: impl FnMut(Visit<'_>) -> Result<Flow, ImportError>,
) -> Result<(), ImportError> {
    let mut xml = quick_xml::Reader::from_reader(reader);
    let mut buf = Vec::new();
    let mut key = String::new();
    let mut lengths = Vec::new();
    let mut text = String::new();
    let mut root = false;
    let broken = |xml: &quick_xml::Reader<_>, e: &dyn std::fmt::Display| {
        bad(
            path,
            format!(
                "{main}, byte {}: not well-formed XML: {e}",
                xml.error_position()
            ),
        )
    };
    loop {
        let event = xml
            .read_event_into(&mut buf)
            .map_err(|e| broken(&xml, &e))?;
        let (start, end) = match &event {
            Event::Start(e) => (Some(e.local_name()), false),
            Event::Empty(e) => (Some(e.local_name()), true),
            Event::End(_) => (None, true),
            Event::Text(t) => {
                text.push_str(t);
                (None, false)
            }
            Event::CData(c) => {
                text.push_str(c);
                (None, false)
            }
            Event::GeneralRef(r) => {
                match r.resolve_char_ref() {
                    Ok(Some(c)) => text.push(c),
                    _ => match quick_xml::escape::resolve_predefined_entity(r) {
                        Some(s) => text.push_str(s),
                        None => {
                            let msg = format!("&{};: an entity that XML does not define", &**r);
                            return Err(broken(&xml, &msg));
                        }
                    },
                }
                (None, false)
            }
            Event::Eof => break,
            _ => (None, false),
        };
        if let Some(name) = start {
            let name: String = name.as_ref().to_owned();
            if !root {
                root = true;
                lengths.push(0);
            } else {
                lengths.push(key.len());
                if !key.is_empty() {
                    key.push('/');
                }
                key.push_str(&name);
                text.clear();
                if let Flow::Stop = visit(Visit::Start(&key))? {
                    return Ok(());
                }
            }
        }
        if end {
            let Some(len) = lengths.pop() else {
                return Err(broken(&xml, &"an end tag without a start"));
            };
            if !lengths.is_empty() {
                let flow = visit(Visit::End(&key, text.trim()))?;
                key.truncate(len);
                text.clear();
                if let Flow::Stop = flow {
                    return Ok(());
                }
            }
        }
        buf.clear();
    }
    if !root {
        return Err(bad(path, format!("{main}: no element: not an X3P file")));
    }
    Ok(())
}

/// The header's elements: everything below `Record1` and `Record3` up to a
/// `DataList`, whose points are left for [`read`].
fn read_header(path: &Path, main: &str, reader: impl BufRead) -> Result<Fields, ImportError> {
    let mut fields = Fields::new();
    let wanted = |k: &str| k.starts_with("Record1/") || k.starts_with("Record3/");
    walk(path, main, reader, |v| {
        match v {
            Visit::Start(k) if k == "Record3/DataList" => {
                fields.insert(k.to_string(), String::new());
                return Ok(Flow::Stop);
            }
            Visit::Start(k) if wanted(k) => {
                fields.entry(k.to_string()).or_default();
            }
            Visit::End(k, text) if wanted(k) && !text.is_empty() => {
                fields.insert(k.to_string(), text.to_string());
            }
            _ => {}
        }
        Ok(Flow::Go)
    })?;
    for record in ["Record1", "Record3"] {
        if !fields.keys().any(|k| k.starts_with(record)) {
            return Err(bad(path, format!("{main}: no {record}: not an X3P file")));
        }
    }
    Ok(fields)
}

/// Hands the text of every `Record3/DataList/Datum` to `datum`, in order.
fn read_list(
    path: &Path,
    main: &str,
    reader: impl BufRead,
    mut datum: impl FnMut(&str) -> Result<(), ImportError>,
) -> Result<(), ImportError> {
    walk(path, main, reader, |v| match v {
        Visit::End("Record3/DataList/Datum", text) => datum(text).map(|_| Flow::Go),
        Visit::End("Record3/DataList", _) => Ok(Flow::Stop),
        _ => Ok(Flow::Go),
    })
}

/// A member read front to back, its MD5 checksum summed on the way.
struct Checked<'d, 'z> {
    name: String,
    reader: BufReader<zip::read::ZipFile<'z, Cursor<&'d [u8]>>>,
    md5: Md5,
    at: u64,
}

impl<'d, 'z> Checked<'d, 'z> {
    fn open(path: &Path, zip: &'z mut Archive<'d>, name: &str) -> Result<Self, ImportError> {
        let entry = zip
            .by_name(name)
            .map_err(|e| bad(path, format!("{name}: {e}")))?;
        Ok(Checked {
            name: name.to_string(),
            reader: BufReader::with_capacity(1 << 16, entry),
            md5: Md5::new(),
            at: 0,
        })
    }

    fn io_error(&self, path: &Path, e: std::io::Error) -> ImportError {
        let msg = if e.kind() == std::io::ErrorKind::UnexpectedEof {
            "ends early (shorter than its size)".to_string()
        } else {
            format!("{e} (the container is damaged)")
        };
        bad(path, format!("{}, byte {}: {msg}", self.name, self.at))
    }

    fn read_exact(&mut self, path: &Path, buf: &mut [u8]) -> Result<(), ImportError> {
        self.reader
            .read_exact(buf)
            .map_err(|e| self.io_error(path, e))?;
        self.md5.update(&*buf);
        self.at += buf.len() as u64;
        Ok(())
    }

    /// Reads to the end (where the zip's CRC-32 of the member is checked)
    /// and compares the MD5 checksum with `expect`, if `main.xml` gives one.
    fn finish(mut self, path: &Path, expect: Option<[u8; 16]>) -> Result<(), ImportError> {
        let mut rest = [0u8; 1];
        match self.reader.read(&mut rest) {
            Ok(0) => {}
            Ok(_) => {
                return Err(bad(
                    path,
                    format!(
                        "{}, byte {}: longer than the dimensions need",
                        self.name, self.at
                    ),
                ));
            }
            Err(e) => return Err(self.io_error(path, e)),
        }
        let got: [u8; 16] = self.md5.finalize().into();
        if let Some(want) = expect
            && got != want
        {
            return Err(bad(
                path,
                format!(
                    "{}: MD5 checksum {} is not the {} that main.xml gives: the data is damaged",
                    self.name,
                    hex(&got),
                    hex(&want)
                ),
            ));
        }
        Ok(())
    }
}

fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// The validity file's bits, one per point in grid order, least
/// significant first; 1: measured.
struct Bits<'d, 'z> {
    src: Checked<'d, 'z>,
    byte: u8,
    left: u8,
}

impl<'d, 'z> Bits<'d, 'z> {
    fn new(src: Checked<'d, 'z>) -> Self {
        Bits {
            src,
            byte: 0,
            left: 0,
        }
    }

    fn next(&mut self, path: &Path) -> Result<bool, ImportError> {
        if self.left == 0 {
            let mut b = [0u8; 1];
            self.src.read_exact(path, &mut b)?;
            (self.byte, self.left) = (b[0], 8);
        }
        let bit = self.byte & 1 != 0;
        self.byte >>= 1;
        self.left -= 1;
        Ok(bit)
    }

    fn finish(self, path: &Path, expect: Option<[u8; 16]>) -> Result<(), ImportError> {
        self.src.finish(path, expect)
    }
}

/// One grid row while its triangles are being found: heights (NaN where
/// not measured), whether each point is in a triangle, and vertex numbers.
struct Row {
    z: Vec<f64>,
    used: Vec<bool>,
    id: Vec<u32>,
    j: u64,
}

/// The triangulation, a row at a time (see the module's comment): row j is
/// final once the cells between it and row j + 1 are known, and its cells
/// with row j − 1 are emitted once both rows are numbered.
struct Mesher {
    layout: GridLayout,
    /// Rows j − 1 and j, the last two received.
    prev: Option<Row>,
    cur: Option<Row>,
    /// The buffers of a row done with, for the next.
    spare: Option<Row>,
    /// Triangles are wound counter-clockwise seen from +z, whatever the
    /// increments' signs.
    flip: bool,
}

impl Mesher {
    fn new(layout: GridLayout) -> Mesher {
        Mesher {
            layout,
            prev: None,
            cur: None,
            spare: None,
            flip: layout.increment[0] * layout.increment[1] < 0.0,
        }
    }

    fn row(
        &mut self,
        z: &[f64],
        out: &mut Emit<'_>,
        grid: Option<&mut GridWriter>,
    ) -> Result<(), ImportError> {
        let j = self.cur.as_ref().map_or(0, |r| r.j + 1);
        let mut next = match self.spare.take() {
            Some(mut recycled) => {
                recycled.z.clear();
                recycled.z.extend_from_slice(z);
                recycled.used.iter_mut().for_each(|u| *u = false);
                recycled.j = j;
                recycled
            }
            None => Row {
                z: z.to_vec(),
                used: vec![false; z.len()],
                id: vec![u32::MAX; z.len()],
                j,
            },
        };
        let Some(mut cur) = self.cur.take() else {
            self.cur = Some(next);
            return Ok(());
        };
        mark_cells(&mut cur, &mut next);
        self.emit_vertices(&mut cur, out, grid)?;
        if let Some(prev) = self.prev.take() {
            self.emit_faces(&prev, &cur, out)?;
            self.spare = Some(prev);
        }
        self.prev = Some(cur);
        self.cur = Some(next);
        Ok(())
    }

    fn finish(
        mut self,
        out: &mut Emit<'_>,
        grid: Option<&mut GridWriter>,
    ) -> Result<(), ImportError> {
        if let Some(mut cur) = self.cur.take() {
            self.emit_vertices(&mut cur, out, grid)?;
            if let Some(prev) = &self.prev {
                self.emit_faces(prev, &cur, out)?;
            }
        }
        Ok(())
    }

    fn emit_vertices(
        &self,
        row: &mut Row,
        out: &mut Emit<'_>,
        mut grid: Option<&mut GridWriter>,
    ) -> Result<(), ImportError> {
        let [dx, dy] = self.layout.increment;
        let [x0, y0] = self.layout.offset;
        let y = y0 + row.j as f64 * dy;
        let nx = self.layout.size[0];
        for (i, (&z, &used)) in row.z.iter().zip(&row.used).enumerate() {
            if !used {
                row.id[i] = u32::MAX;
                continue;
            }
            let v = out.vertex_count();
            row.id[i] = v as u32;
            out.vertex([x0 + i as f64 * dx, y, z], 0.0, Place::Vertex(v))?;
            if let Some(g) = grid.as_deref_mut() {
                g.mark(row.j * nx + i as u64);
            }
        }
        out.reached((row.j + 1) * nx);
        Ok(())
    }

    /// The triangles of the cells between rows `a` (j) and `b` (j + 1).
    fn emit_faces(&self, a: &Row, b: &Row, out: &mut Emit<'_>) -> Result<(), ImportError> {
        for i in 0..a.id.len().saturating_sub(1) {
            // Counter-clockwise from (i, j): (i+1, j), (i+1, j+1), (i, j+1).
            let ring = [a.id[i], a.id[i + 1], b.id[i + 1], b.id[i]];
            let valid = ring.iter().filter(|&&v| v != u32::MAX).count();
            let mut emit = |mut t: [u32; 3]| {
                if self.flip {
                    t.swap(1, 2);
                }
                out.face(&t)
            };
            match valid {
                4 => {
                    emit([ring[0], ring[1], ring[2]])?;
                    emit([ring[0], ring[2], ring[3]])?;
                }
                3 => {
                    let mut t = ring.into_iter().filter(|&v| v != u32::MAX);
                    emit([(); 3].map(|_| t.next().expect("three corners")))?;
                }
                _ => {}
            }
        }
        Ok(())
    }
}

/// Marks the points of rows `a` and `b` (consecutive) that are corners of
/// a cell with at least three measured corners.
fn mark_cells(a: &mut Row, b: &mut Row) {
    for i in 0..a.z.len().saturating_sub(1) {
        let corners = [a.z[i], a.z[i + 1], b.z[i], b.z[i + 1]];
        if corners.iter().filter(|z| !z.is_nan()).count() >= 3 {
            for row in [&mut *a, &mut *b] {
                for k in [i, i + 1] {
                    row.used[k] |= !row.z[k].is_nan();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;

    use super::super::read::fixture;

    /// A 5 × 4 container, stored (not deflated) so that corruptions reach
    /// the XML and the data: int16 heights and their validity bits.
    fn container() -> Vec<u8> {
        let data: Vec<u8> = (0..20i16).flat_map(|k| (k * 5 - 7).to_le_bytes()).collect();
        let bits = [0xef_u8, 0xfb, 0x0f];
        let md5 = |b: &[u8]| super::hex(&<md5::Md5 as md5::Digest>::digest(b));
        let main = format!(
            "<?xml version=\"1.0\"?><p:ISO5436_2 xmlns:p=\"x\"><Record1><FeatureType>SUR</FeatureType><Axes>\
<CX><AxisType>I</AxisType><Increment>1e-6</Increment><Offset>0</Offset></CX>\
<CY><AxisType>I</AxisType><Increment>2e-6</Increment></CY>\
<CZ><AxisType>A</AxisType><DataType>I</DataType><Increment>1e-9</Increment><Offset/></CZ></Axes></Record1>\
<Record3><MatrixDimension><SizeX>5</SizeX><SizeY>4</SizeY><SizeZ>1</SizeZ></MatrixDimension>\
<DataLink><PointDataLink>bindata/data.bin</PointDataLink><MD5ChecksumPointData>{}</MD5ChecksumPointData>\
<ValidPointsLink>bindata/valid.bin</ValidPointsLink><MD5ChecksumValidPoints>{}</MD5ChecksumValidPoints></DataLink></Record3></p:ISO5436_2>",
            md5(&data),
            md5(&bits)
        );
        let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let stored = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        for (name, bytes) in [
            ("main.xml", main.as_bytes()),
            ("bindata/data.bin", &data[..]),
            ("bindata/valid.bin", &bits[..]),
        ] {
            w.start_file(name, stored).unwrap();
            w.write_all(bytes).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    #[test]
    fn a_small_container_reads_with_its_invalid_points_left_out() {
        let dir = fixture::Dir::new();
        let path = dir.write("small.x3p", &container());
        let m = fixture::read(&path, &Default::default()).unwrap();
        // Points 4 and 10 are cleared in the bits; vertex 4 is point 5,
        // (0, 1), of raw height 5 · 5 − 7.
        assert_eq!(m.positions.len(), 18);
        assert_eq!(m.positions[4], [0.0, 2e-6, 18.0 * 1e-9]);
    }

    #[test]
    fn damaged_containers_never_panic() {
        fixture::no_panic("small.x3p", &container());
    }
}
