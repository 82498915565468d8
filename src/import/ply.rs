//! PLY reader: ASCII and binary in either byte order, elements in any order,
//! extra elements and properties (scalars and lists) skipped. Faces come
//! from a `face` element, a `tristrips` element (Cyberware scans: triangle
//! strips), or both; a range image (`range_grid`, Stanford range scans) is
//! refused, saying so.
//!
//! Binary vertex elements made only of scalars are decoded by fixed offsets
//! into each row, in parallel; every other element is walked row by row.

use std::path::Path;

use rayon::prelude::*;

use super::lex::{Lines, parse_f64, parse_int, show, tokens};
use super::read::{MAX_VERTICES, index_out_of_range};
use super::sink::Emit;
use super::{ImportError, Place};

/// Reads a PLY file into `out`; `field` names a vertex property to emit
/// with each vertex.
pub(super) fn read(
    path: &Path,
    data: &[u8],
    field: Option<&str>,
    out: &mut Emit,
) -> Result<(), ImportError> {
    let header = parse_header(path, data)?;
    let plan = Plan::new(path, &header, field)?;
    match header.encoding {
        Encoding::Ascii => read_ascii(path, data, &header, &plan, out),
        Encoding::Binary(order) => read_binary(path, data, &header, &plan, order, out),
    }
}

/// The names a face's corner list may have.
const INDEX_NAMES: [&str; 2] = ["vertex_indices", "vertex_index"];

/// Vertex counts from which binary decoding is split over threads.
const PARALLEL_VERTICES: u64 = 1 << 16;
/// Rows of a fixed-stride vertex element decoded (in parallel) per batch.
const VERTEX_BATCH: usize = 1 << 18;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Ty {
    fn parse(name: &[u8]) -> Option<Ty> {
        Some(match name {
            b"char" | b"int8" => Ty::I8,
            b"uchar" | b"uint8" => Ty::U8,
            b"short" | b"int16" => Ty::I16,
            b"ushort" | b"uint16" => Ty::U16,
            b"int" | b"int32" => Ty::I32,
            b"uint" | b"uint32" => Ty::U32,
            b"float" | b"float32" => Ty::F32,
            b"double" | b"float64" => Ty::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::F64 => 8,
        }
    }

    fn is_int(self) -> bool {
        !matches!(self, Ty::F32 | Ty::F64)
    }

    /// The largest value of an integer type (of a float type: `i64::MAX`).
    fn max(self) -> i64 {
        match self {
            Ty::I8 => i8::MAX.into(),
            Ty::U8 => u8::MAX.into(),
            Ty::I16 => i16::MAX.into(),
            Ty::U16 => u16::MAX.into(),
            Ty::I32 => i32::MAX.into(),
            Ty::U32 => u32::MAX.into(),
            Ty::F32 | Ty::F64 => i64::MAX,
        }
    }

    /// The PLY name of the type.
    fn name(self) -> &'static str {
        match self {
            Ty::I8 => "char",
            Ty::U8 => "uchar",
            Ty::I16 => "short",
            Ty::U16 => "ushort",
            Ty::I32 => "int",
            Ty::U32 => "uint",
            Ty::F32 => "float",
            Ty::F64 => "double",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Scalar(Ty),
    List { count: Ty, item: Ty },
}

#[derive(Debug)]
struct Property {
    name: String,
    kind: Kind,
    line: u64,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: u64,
    props: Vec<Property>,
    line: u64,
}

impl Element {
    /// Row size when every property is a scalar.
    fn fixed_stride(&self) -> Option<usize> {
        self.props
            .iter()
            .map(|p| match p.kind {
                Kind::Scalar(t) => Some(t.size()),
                Kind::List { .. } => None,
            })
            .sum()
    }

    /// Byte offset of property `i` in a row (fixed-stride elements only).
    fn offset(&self, i: usize) -> usize {
        self.props[..i]
            .iter()
            .map(|p| match p.kind {
                Kind::Scalar(t) | Kind::List { count: t, .. } => t.size(),
            })
            .sum()
    }

    /// The type of property `i`'s values (a list's items).
    fn value_ty(&self, i: usize) -> Ty {
        match self.props[i].kind {
            Kind::Scalar(t) | Kind::List { item: t, .. } => t,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Order {
    Little,
    Big,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Ascii,
    Binary(Order),
}

#[derive(Debug)]
struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Byte offset of the data after `end_header`.
    body: usize,
    /// Line number of `end_header`.
    lines: u64,
}

fn parse_header(path: &Path, data: &[u8]) -> Result<Header, ImportError> {
    let bad = |line, msg: String| ImportError::invalid(path, Place::Line(line), msg);
    let mut lines = Lines::new(data);
    if !matches!(lines.next(), Some((_, b"ply"))) {
        return Err(bad(1, "missing `ply` magic line".into()));
    }
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let Some((n, line)) = lines.next() else {
            return Err(ImportError::invalid(
                path,
                Place::File,
                "header has no `end_header` line",
            ));
        };
        let mut toks = tokens(line);
        let Some(key) = toks.next() else { continue };
        match key {
            b"end_header" => break,
            b"comment" | b"obj_info" => {}
            b"format" => {
                encoding = Some(match toks.next() {
                    Some(b"ascii") => Encoding::Ascii,
                    Some(b"binary_little_endian") => Encoding::Binary(Order::Little),
                    Some(b"binary_big_endian") => Encoding::Binary(Order::Big),
                    other => {
                        let msg = format!("unknown format `{}`", show(other.unwrap_or_default()));
                        return Err(bad(n, msg));
                    }
                });
            }
            b"element" => {
                let name = toks
                    .next()
                    .ok_or_else(|| bad(n, "element has no name".into()))?;
                let count = toks
                    .next()
                    .ok_or_else(|| bad(n, "element has no count".into()))?;
                let count = std::str::from_utf8(count)
                    .ok()
                    .and_then(|s| s.parse::<u64>().ok())
                    .ok_or_else(|| {
                        bad(n, format!("cannot parse element count `{}`", show(count)))
                    })?;
                elements.push(Element {
                    name: String::from_utf8_lossy(name).into_owned(),
                    count,
                    props: Vec::new(),
                    line: n,
                });
            }
            b"property" => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad(n, "property before any element".into()))?;
                let ty = |tok: Option<&[u8]>| {
                    let tok = tok.ok_or_else(|| bad(n, "property has no type".into()))?;
                    Ty::parse(tok)
                        .ok_or_else(|| bad(n, format!("unknown property type `{}`", show(tok))))
                };
                let first = toks.next();
                let kind = if first == Some(b"list") {
                    let count = ty(toks.next())?;
                    if !count.is_int() {
                        return Err(bad(n, "a list's count type must be an integer type".into()));
                    }
                    Kind::List {
                        count,
                        item: ty(toks.next())?,
                    }
                } else {
                    Kind::Scalar(ty(first)?)
                };
                let name = toks
                    .next()
                    .ok_or_else(|| bad(n, "property has no name".into()))?;
                let name = String::from_utf8_lossy(name).into_owned();
                if let Some(first) = el.props.iter().find(|p| p.name == name) {
                    let msg = format!(
                        "second property `{name}` of element `{}` (the first is on line {})",
                        el.name, first.line
                    );
                    return Err(bad(n, msg));
                }
                el.props.push(Property {
                    name,
                    kind,
                    line: n,
                });
            }
            _ => {
                return Err(bad(
                    n,
                    format!("unexpected header line starting with `{}`", show(key)),
                ));
            }
        }
    }
    let encoding =
        encoding.ok_or_else(|| bad(lines.number(), "header has no `format` line".into()))?;
    Ok(Header {
        encoding,
        elements,
        body: lines.pos(),
        lines: lines.number(),
    })
}

/// Which element and properties hold what the mesh needs.
struct Plan {
    vertex: Option<VertexPlan>,
    face: Option<FacePlan>,
    /// The `tristrips` element: triangle strips in one corner list.
    strips: Option<FacePlan>,
    /// Vertex count, for index errors.
    vertex_count: u64,
}

struct VertexPlan {
    element: usize,
    xyz: [usize; 3],
    field: Option<usize>,
}

struct FacePlan {
    element: usize,
    list: usize,
}

impl Plan {
    fn new(path: &Path, header: &Header, field: Option<&str>) -> Result<Plan, ImportError> {
        let mut vertex = None;
        let mut face = None;
        let mut strips = None;
        let mut range_grid = None;
        for (ei, el) in header.elements.iter().enumerate() {
            let twice = || {
                ImportError::invalid(
                    path,
                    Place::Line(el.line),
                    format!("second `{}` element", el.name),
                )
            };
            match el.name.as_str() {
                "vertex" if vertex.is_some() => return Err(twice()),
                "vertex" => vertex = Some(VertexPlan::new(path, ei, el, field)?),
                "face" if face.is_some() => return Err(twice()),
                "face" => face = Some(FacePlan::new(path, ei, el)?),
                "tristrips" if strips.is_some() => return Err(twice()),
                "tristrips" => strips = Some(FacePlan::new(path, ei, el)?),
                "range_grid" => range_grid = Some(el),
                _ => {}
            }
        }
        if let (Some(grid), None, None) = (range_grid, &face, &strips) {
            let msg = format!(
                "range_grid PLY (a range image: {} grid cells, each listing the vertex scanned there, if any, and no faces) is not supported: import reads faces from `face` or `tristrips` elements and does not triangulate range images; convert the scan to a mesh with faces first",
                grid.count
            );
            return Err(ImportError::invalid(path, Place::Line(grid.line), msg));
        }
        if let (Some(name), None) = (field, &vertex) {
            let msg = format!("no vertex property `{name}` (the file has no vertex element)");
            return Err(ImportError::invalid(path, Place::File, msg));
        }
        let vertex_count = vertex
            .as_ref()
            .map_or(0, |v| header.elements[v.element].count);
        Ok(Plan {
            vertex,
            face,
            strips,
            vertex_count,
        })
    }
}

impl VertexPlan {
    fn new(
        path: &Path,
        element: usize,
        el: &Element,
        field: Option<&str>,
    ) -> Result<VertexPlan, ImportError> {
        let scalar = |i: usize, place| match el.props[i].kind {
            Kind::Scalar(_) => Ok(i),
            Kind::List { .. } => {
                let msg = format!(
                    "vertex property `{}` is a list, not a scalar",
                    el.props[i].name
                );
                Err(ImportError::invalid(path, place, msg))
            }
        };
        let find = |name: &str| el.props.iter().position(|p| p.name == name);
        let mut xyz = [0; 3];
        for (slot, name) in xyz.iter_mut().zip(["x", "y", "z"]) {
            let i = find(name).ok_or_else(|| {
                let msg = format!("vertex element has no property `{name}`");
                ImportError::invalid(path, Place::Line(el.line), msg)
            })?;
            *slot = scalar(i, Place::Line(el.props[i].line))?;
        }
        let field = match field {
            None => None,
            Some(name) => {
                let i = find(name).ok_or_else(|| {
                    let names: Vec<&str> = el.props.iter().map(|p| p.name.as_str()).collect();
                    let msg = format!("no vertex property `{name}` (has: {})", names.join(", "));
                    ImportError::invalid(path, Place::File, msg)
                })?;
                Some(scalar(i, Place::File)?)
            }
        };
        Ok(VertexPlan {
            element,
            xyz,
            field,
        })
    }
}

impl FacePlan {
    fn new(path: &Path, element: usize, el: &Element) -> Result<FacePlan, ImportError> {
        let i = el
            .props
            .iter()
            .position(|p| INDEX_NAMES.contains(&p.name.as_str()))
            .ok_or_else(|| {
                let msg = format!(
                    "{} element has no list property `vertex_indices` (or `vertex_index`)",
                    el.name
                );
                ImportError::invalid(path, Place::Line(el.line), msg)
            })?;
        let prop = &el.props[i];
        let bad = |msg: String| ImportError::invalid(path, Place::Line(prop.line), msg);
        let names = |p: &&Property| INDEX_NAMES.contains(&p.name.as_str());
        if let Some(other) = el.props[i + 1..].iter().find(names) {
            let msg = format!(
                "second corner list `{}` of element `{}` (the first, `{}`, is on line {})",
                other.name, el.name, prop.name, prop.line
            );
            return Err(ImportError::invalid(path, Place::Line(other.line), msg));
        }
        match prop.kind {
            Kind::Scalar(_) => Err(bad(format!("`{}` must be a list", prop.name))),
            Kind::List { item, .. } if !item.is_int() => Err(bad(format!(
                "`{}` must have an integer item type",
                prop.name
            ))),
            Kind::List { .. } => Ok(FacePlan { element, list: i }),
        }
    }
}

/// What an element is read for.
enum Role<'p> {
    Vertices(&'p VertexPlan),
    Faces(&'p FacePlan),
    Strips(&'p FacePlan),
    Skip,
}

impl Plan {
    fn role(&self, element: usize) -> Role<'_> {
        match (&self.vertex, &self.face, &self.strips) {
            (Some(v), _, _) if v.element == element => Role::Vertices(v),
            (_, Some(f), _) if f.element == element => Role::Faces(f),
            (_, _, Some(s)) if s.element == element => Role::Strips(s),
            _ => Role::Skip,
        }
    }
}

/// Triangles of triangle strips: strip `s` has the triangles `s[k], s[k+1],
/// s[k+2]`, every second one with its first two corners swapped so that all
/// face one way; -1 (or the end of a row) ends a strip. A triangle with a
/// repeated corner, the joint of two strips run together, is dropped.
#[derive(Default)]
struct Strip {
    last: [u32; 2],
    len: usize,
}

impl Strip {
    /// Takes the next entry of a strip list; returns the triangle it closes.
    /// `Err` for an entry that is neither -1 nor a vertex below `vertex_count`.
    fn push(&mut self, entry: i64, vertex_count: u64) -> Result<Option<[u32; 3]>, i64> {
        if entry == -1 {
            self.len = 0;
            return Ok(None);
        }
        let v = u32::try_from(entry)
            .ok()
            .filter(|&v| u64::from(v) < vertex_count)
            .ok_or(entry)?;
        let [a, b] = self.last;
        let k = self.len;
        self.last = [b, v];
        self.len += 1;
        if k < 2 || a == b || b == v || a == v {
            return Ok(None);
        }
        Ok(Some(if k.is_multiple_of(2) {
            [a, b, v]
        } else {
            [b, a, v]
        }))
    }

    fn end(&mut self) {
        self.len = 0;
    }
}

/// The error of a strip entry that is not a vertex.
fn bad_strip_entry(
    path: &Path,
    place: Place,
    row: u64,
    entry: i64,
    vertex_count: u64,
) -> ImportError {
    let msg = format!(
        "tristrips {row}: entry {entry} is neither -1 (the end of a strip) nor a vertex ({vertex_count} vertices)"
    );
    ImportError::invalid(path, place, msg)
}

// ---- Binary ------------------------------------------------------------------

/// What every binary decoding step needs.
#[derive(Clone, Copy)]
struct Binary<'a> {
    path: &'a Path,
    data: &'a [u8],
    order: Order,
}

fn read_binary(
    path: &Path,
    data: &[u8],
    header: &Header,
    plan: &Plan,
    order: Order,
    out: &mut Emit,
) -> Result<(), ImportError> {
    let bin = Binary { path, data, order };
    let mut pos = header.body;
    for (ei, el) in header.elements.iter().enumerate() {
        pos = match plan.role(ei) {
            Role::Vertices(vp) => binary_vertices(&bin, pos, el, vp, out)?,
            Role::Faces(fp) => binary_faces(&bin, pos, el, fp, plan.vertex_count, out)?,
            Role::Strips(sp) => binary_strips(&bin, pos, el, sp, plan.vertex_count, out)?,
            Role::Skip => skip_binary(&bin, pos, el)?,
        };
        out.reached(pos as u64);
    }
    if pos < data.len() {
        let msg = format!("{} bytes after the last element", data.len() - pos);
        return Err(ImportError::invalid(path, Place::Byte(pos as u64), msg));
    }
    Ok(())
}

fn too_short(path: &Path, at: usize, el: &Element, i: u64) -> ImportError {
    let msg = format!(
        "file too short: ends inside {} {i} of {}",
        el.name, el.count
    );
    ImportError::invalid(path, Place::Byte(at as u64), msg)
}

/// The end of a fixed-stride element starting at `pos`, if the file holds it.
fn fixed_end(
    path: &Path,
    data: &[u8],
    pos: usize,
    el: &Element,
    stride: usize,
) -> Result<usize, ImportError> {
    let rest = data.len().saturating_sub(pos);
    let need = u128::from(el.count) * stride as u128;
    if need > rest as u128 {
        return Err(too_short(
            path,
            data.len(),
            el,
            (rest / stride.max(1)) as u64,
        ));
    }
    Ok(pos + need as usize)
}

/// Reads a `ty` value from the start of `b`.
#[inline(always)]
fn value(ty: Ty, order: Order, b: &[u8]) -> Option<f64> {
    macro_rules! get {
        ($t:ty, $n:literal) => {{
            let a = *b.first_chunk::<$n>()?;
            match order {
                Order::Little => <$t>::from_le_bytes(a) as f64,
                Order::Big => <$t>::from_be_bytes(a) as f64,
            }
        }};
    }
    Some(match ty {
        Ty::I8 => get!(i8, 1),
        Ty::U8 => get!(u8, 1),
        Ty::I16 => get!(i16, 2),
        Ty::U16 => get!(u16, 2),
        Ty::I32 => get!(i32, 4),
        Ty::U32 => get!(u32, 4),
        Ty::F32 => get!(f32, 4),
        Ty::F64 => get!(f64, 8),
    })
}

/// Reads an integer `ty` value from the start of `b` (float types: truncated).
/// Every integer type of PLY is exact in an f64, so this is `value` cast.
#[inline(always)]
fn integer(ty: Ty, order: Order, b: &[u8]) -> Option<i64> {
    value(ty, order, b).map(|v| v as i64)
}

/// A read position in binary data; every read is bounds-checked.
struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
    order: Order,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.pos.checked_add(n)?;
        let bytes = self.data.get(self.pos..end)?;
        self.pos = end;
        Some(bytes)
    }

    fn value(&mut self, ty: Ty) -> Option<f64> {
        value(ty, self.order, self.take(ty.size())?)
    }

    /// A list length: `Err(Some(n))` if negative, `Err(None)` if the data ends.
    fn len(&mut self, ty: Ty) -> Result<usize, Option<i64>> {
        let n = integer(ty, self.order, self.take(ty.size()).ok_or(None)?).ok_or(None)?;
        usize::try_from(n).map_err(|_| Some(n))
    }

    /// Skips a list of `item`s; `Err` as for [`Cursor::len`].
    fn skip_list(&mut self, count: Ty, item: Ty) -> Result<(), Option<i64>> {
        let n = self.len(count)?;
        n.checked_mul(item.size())
            .and_then(|b| self.take(b))
            .ok_or(None)?;
        Ok(())
    }
}

/// The error of a failed list read in row `i` of `el`.
fn list_error(path: &Path, cur: &Cursor, el: &Element, i: u64, e: Option<i64>) -> ImportError {
    match e {
        None => too_short(path, cur.data.len(), el, i),
        Some(n) => {
            let msg = format!("negative list length {n} in {} {i}", el.name);
            ImportError::invalid(path, Place::Byte(cur.pos as u64), msg)
        }
    }
}

fn check_vertex_count(path: &Path, count: u64) -> Result<(), ImportError> {
    if count > MAX_VERTICES {
        let msg = format!("{count} vertices, at most {MAX_VERTICES} are supported");
        return Err(ImportError::invalid(path, Place::File, msg));
    }
    Ok(())
}

fn binary_vertices(
    bin: &Binary,
    pos: usize,
    el: &Element,
    vp: &VertexPlan,
    out: &mut Emit,
) -> Result<usize, ImportError> {
    let Binary { path, data, order } = *bin;
    let Some(stride) = el.fixed_stride() else {
        return binary_vertices_by_row(bin, pos, el, vp, out);
    };
    let end = fixed_end(path, data, pos, el, stride)?;
    check_vertex_count(path, el.count)?;
    let body = data.get(pos..end).unwrap_or_default();
    let at = vp.xyz.map(|i| (el.offset(i), el.value_ty(i)));
    let coords = |row: &[u8]| -> Option<[f64; 3]> {
        let get = |(off, ty): (usize, Ty)| value(ty, order, row.get(off..)?);
        Some([get(at[0])?, get(at[1])?, get(at[2])?])
    };
    let field_at = vp.field.map(|fi| (el.offset(fi), el.value_ty(fi)));
    let field = |row: &[u8]| -> Option<f64> {
        let (off, ty) = field_at?;
        value(ty, order, row.get(off..)?)
    };
    let parallel = el.count >= PARALLEL_VERTICES;
    let internal = || {
        ImportError::invalid(
            path,
            Place::Byte(pos as u64),
            "internal error: vertex row layout",
        )
    };
    // Batches of rows decoded in parallel, handed on in order.
    let rows = VERTEX_BATCH * stride.max(1);
    for (b, batch) in body.chunks(rows).enumerate() {
        let positions: Option<Vec<[f64; 3]>> = if parallel {
            batch.par_chunks_exact(stride).map(coords).collect()
        } else {
            batch.chunks_exact(stride).map(coords).collect()
        };
        let values: Option<Vec<f64>> = match (field_at, parallel) {
            (None, _) => Some(Vec::new()),
            (Some(_), true) => batch.par_chunks_exact(stride).map(field).collect(),
            (Some(_), false) => batch.chunks_exact(stride).map(field).collect(),
        };
        let row = |k: usize| Place::Byte((pos + b * rows + k * stride) as u64);
        out.vertex_batch(
            &positions.ok_or_else(internal)?,
            &values.ok_or_else(internal)?,
            row,
        )?;
        out.reached((pos + b * rows + batch.len()) as u64);
    }
    Ok(end)
}

/// Vertices with list properties: row by row.
fn binary_vertices_by_row(
    bin: &Binary,
    pos: usize,
    el: &Element,
    vp: &VertexPlan,
    out: &mut Emit,
) -> Result<usize, ImportError> {
    let Binary { path, data, order } = *bin;
    let mut cur = Cursor { data, pos, order };
    for i in 0..el.count {
        let row = Place::Byte(cur.pos as u64);
        let mut xyz = [0.0; 3];
        let mut fv = 0.0;
        for (pi, p) in el.props.iter().enumerate() {
            match p.kind {
                Kind::Scalar(t) => {
                    let v = cur
                        .value(t)
                        .ok_or_else(|| too_short(path, data.len(), el, i))?;
                    for (slot, &xi) in xyz.iter_mut().zip(&vp.xyz) {
                        if xi == pi {
                            *slot = v;
                        }
                    }
                    if vp.field == Some(pi) {
                        fv = v;
                    }
                }
                Kind::List { count, item } => {
                    cur.skip_list(count, item)
                        .map_err(|e| list_error(path, &cur, el, i, e))?;
                }
            }
        }
        out.vertex(xyz, fv, row)?;
        out.reached(cur.pos as u64);
    }
    check_vertex_count(path, el.count)?;
    Ok(cur.pos)
}

fn binary_faces(
    bin: &Binary,
    pos: usize,
    el: &Element,
    fp: &FacePlan,
    vertex_count: u64,
    out: &mut Emit,
) -> Result<usize, ImportError> {
    let Binary { path, data, order } = *bin;
    let bad_index = |f: u64, ix: i64| index_out_of_range(path, f, ix, vertex_count);
    if let (
        [_],
        Kind::List {
            count: Ty::U8,
            item: item @ (Ty::I32 | Ty::U32),
        },
        Order::Little,
    ) = (&el.props[..], el.props[fp.list].kind, order)
    {
        // The common layout, `list uchar int vertex_indices` alone, in a tight loop.
        let mut at = pos;
        for f in 0..el.count {
            let short = || too_short(path, data.len(), el, f);
            let n = usize::from(*data.get(at).ok_or_else(short)?);
            let bytes = data.get(at + 1..at + 1 + 4 * n).ok_or_else(short)?;
            push_indices(bytes, item, order, out.corners()).map_err(|ix| bad_index(f, ix))?;
            out.end_face()?;
            at += 1 + 4 * n;
            out.reached(at as u64);
        }
        return Ok(at);
    }
    let item = el.value_ty(fp.list);
    list_rows(bin, pos, el, fp.list, |f, at, bytes| {
        push_indices(bytes, item, order, out.corners()).map_err(|ix| bad_index(f, ix))?;
        out.reached(at as u64);
        out.end_face()
    })
}

/// A `tristrips` element, row by row, into triangles.
fn binary_strips(
    bin: &Binary,
    pos: usize,
    el: &Element,
    sp: &FacePlan,
    vertex_count: u64,
    out: &mut Emit,
) -> Result<usize, ImportError> {
    let item = el.value_ty(sp.list);
    let mut strip = Strip::default();
    list_rows(bin, pos, el, sp.list, |row, at, bytes| {
        for (k, b) in bytes.chunks_exact(item.size()).enumerate() {
            let entry = integer(item, bin.order, b).unwrap_or(-1);
            let place = Place::Byte((at + k * item.size()) as u64);
            let t = strip
                .push(entry, vertex_count)
                .map_err(|e| bad_strip_entry(bin.path, place, row, e, vertex_count))?;
            if let Some(t) = t {
                out.face(&t)?;
            }
        }
        strip.end();
        out.reached(at as u64);
        Ok(())
    })
}

/// Walks the rows of `el` from `pos`, skipping every property but the list
/// `list`, whose items' bytes (from byte `at`) go to `row(i, at, bytes)`
/// for row `i`. Returns the end of the element.
fn list_rows(
    bin: &Binary,
    pos: usize,
    el: &Element,
    list: usize,
    mut row: impl FnMut(u64, usize, &[u8]) -> Result<(), ImportError>,
) -> Result<usize, ImportError> {
    let Binary { path, data, order } = *bin;
    let mut cur = Cursor { data, pos, order };
    for i in 0..el.count {
        for (pi, p) in el.props.iter().enumerate() {
            match p.kind {
                Kind::Scalar(t) => {
                    cur.take(t.size())
                        .ok_or_else(|| too_short(path, data.len(), el, i))?;
                }
                Kind::List { count, item } if pi == list => {
                    let n = cur
                        .len(count)
                        .map_err(|e| list_error(path, &cur, el, i, e))?;
                    let at = cur.pos;
                    let bytes = n
                        .checked_mul(item.size())
                        .and_then(|b| cur.take(b))
                        .ok_or_else(|| too_short(path, data.len(), el, i))?;
                    row(i, at, bytes)?;
                }
                Kind::List { count, item } => {
                    cur.skip_list(count, item)
                        .map_err(|e| list_error(path, &cur, el, i, e))?;
                }
            }
        }
    }
    Ok(cur.pos)
}

/// Appends the corner indices in `bytes`; `Err(index)` for one that is negative
/// or too large for `u32`.
#[inline(always)]
fn push_indices(bytes: &[u8], item: Ty, order: Order, out: &mut Vec<u32>) -> Result<(), i64> {
    match (item, order) {
        (Ty::I32 | Ty::U32, Order::Little) => {
            let signed = item == Ty::I32;
            for c in bytes.chunks_exact(4) {
                let a = [c[0], c[1], c[2], c[3]];
                let v = u32::from_le_bytes(a);
                if signed && v > i32::MAX as u32 {
                    return Err(i64::from(i32::from_le_bytes(a)));
                }
                out.push(v);
            }
        }
        _ => {
            for c in bytes.chunks_exact(item.size()) {
                let v = integer(item, order, c).unwrap_or(-1);
                out.push(u32::try_from(v).map_err(|_| v)?);
            }
        }
    }
    Ok(())
}

fn skip_binary(bin: &Binary, pos: usize, el: &Element) -> Result<usize, ImportError> {
    let Binary { path, data, order } = *bin;
    if let Some(stride) = el.fixed_stride() {
        return fixed_end(path, data, pos, el, stride);
    }
    // Every row has a list, so at least one byte: this loop ends with the file.
    let mut cur = Cursor { data, pos, order };
    for i in 0..el.count {
        for p in &el.props {
            match p.kind {
                Kind::Scalar(t) => {
                    cur.take(t.size())
                        .ok_or_else(|| too_short(path, data.len(), el, i))?;
                }
                Kind::List { count, item } => {
                    cur.skip_list(count, item)
                        .map_err(|e| list_error(path, &cur, el, i, e))?;
                }
            }
        }
    }
    Ok(cur.pos)
}

// ---- ASCII -------------------------------------------------------------------

fn read_ascii(
    path: &Path,
    data: &[u8],
    header: &Header,
    plan: &Plan,
    out: &mut Emit,
) -> Result<(), ImportError> {
    let mut lines = Lines::resume(data, header.body, header.lines);
    let vertex_count = plan.vertex_count;
    for (ei, el) in header.elements.iter().enumerate() {
        let role = plan.role(ei);
        let mut strip = Strip::default();
        for i in 0..el.count {
            let (n, line) = next_data_line(&mut lines).ok_or_else(|| {
                let msg = format!(
                    "file too short: ends inside {} {i} of {}",
                    el.name, el.count
                );
                ImportError::invalid(path, Place::Line(lines.number()), msg)
            })?;
            out.reached(lines.pos() as u64);
            let bad = |msg: String| ImportError::invalid(path, Place::Line(n), msg);
            let mut toks = tokens(line);
            let mut next = |prop: &Property| {
                toks.next().ok_or_else(|| {
                    bad(format!(
                        "too few values for {} {i}: line ends before `{}`",
                        el.name, prop.name
                    ))
                })
            };
            let mut xyz = [0.0; 3];
            let mut fv = 0.0;
            for (pi, p) in el.props.iter().enumerate() {
                match p.kind {
                    Kind::Scalar(_) => {
                        let v = parse_f64(path, n, next(p)?)?;
                        if let Role::Vertices(vp) = role {
                            for (slot, &xi) in xyz.iter_mut().zip(&vp.xyz) {
                                if xi == pi {
                                    *slot = v;
                                }
                            }
                            if vp.field == Some(pi) {
                                fv = v;
                            }
                        }
                    }
                    Kind::List { count, .. } => {
                        let len = parse_int(path, n, next(p)?)?;
                        if len < 0 {
                            return Err(bad(format!(
                                "negative list length {len} in {} {i}",
                                el.name
                            )));
                        }
                        if len > count.max() {
                            return Err(bad(format!(
                                "list length {len} of `{}` in {} {i} does not fit its count type {} (at most {})",
                                p.name,
                                el.name,
                                count.name(),
                                count.max()
                            )));
                        }
                        let is_corners = matches!(role, Role::Faces(fp) if fp.list == pi);
                        let is_strip = matches!(role, Role::Strips(sp) if sp.list == pi);
                        for _ in 0..len {
                            let tok = next(p)?;
                            if is_corners {
                                let ix = parse_int(path, n, tok)?;
                                let ix = u32::try_from(ix)
                                    .map_err(|_| index_out_of_range(path, i, ix, vertex_count))?;
                                out.corner(ix);
                            } else if is_strip {
                                let entry = parse_int(path, n, tok)?;
                                let t = strip.push(entry, vertex_count).map_err(|e| {
                                    bad_strip_entry(path, Place::Line(n), i, e, vertex_count)
                                })?;
                                if let Some(t) = t {
                                    out.face(&t)?;
                                }
                            } else {
                                parse_f64(path, n, tok)?;
                            }
                        }
                        strip.end();
                    }
                }
            }
            if let Some(extra) = toks.next() {
                let msg = format!(
                    "too many values for {} {i}: unexpected `{}`",
                    el.name,
                    show(extra)
                );
                return Err(bad(msg));
            }
            match role {
                Role::Vertices(_) => out.vertex(xyz, fv, Place::Line(n))?,
                Role::Faces(_) => out.end_face()?,
                Role::Strips(_) | Role::Skip => {}
            }
        }
    }
    if let Some((n, _)) = next_data_line(&mut lines) {
        let msg = "unexpected data after the last element";
        return Err(ImportError::invalid(path, Place::Line(n), msg));
    }
    Ok(())
}

/// The next line that is not blank.
fn next_data_line<'a>(lines: &mut Lines<'a>) -> Option<(u64, &'a [u8])> {
    lines.find(|(_, l)| tokens(l).next().is_some())
}

#[cfg(test)]
mod tests {
    use super::super::read::fixture::{self, CONFIDENCE, Dir, FACES, POSITIONS, opts};
    use super::super::read::{ReadOptions, Weld};

    #[derive(Clone, Copy)]
    pub enum Enc {
        Ascii,
        Le,
        Be,
    }

    /// How to write the fixture as PLY.
    #[derive(Clone, Copy)]
    pub struct Spec {
        pub enc: Enc,
        pub xyz: &'static str,
        pub count: &'static str,
        pub index: &'static str,
        pub faces_first: bool,
        /// A list property in the vertex element (forces row-by-row decoding).
        pub vertex_list: bool,
        pub index_name: &'static str,
    }

    impl Spec {
        pub fn new(enc: Enc, xyz: &'static str, count: &'static str, index: &'static str) -> Spec {
            Spec {
                enc,
                xyz,
                count,
                index,
                faces_first: false,
                vertex_list: false,
                index_name: "vertex_indices",
            }
        }
    }

    fn put(out: &mut Vec<u8>, enc: Enc, ty: &str, v: f64) {
        macro_rules! bin {
            ($t:ty) => {{
                let x = v as $t;
                match enc {
                    Enc::Le => out.extend_from_slice(&x.to_le_bytes()),
                    Enc::Be => out.extend_from_slice(&x.to_be_bytes()),
                    Enc::Ascii => out.extend_from_slice(format!("{x} ").as_bytes()),
                }
            }};
        }
        match ty {
            "char" | "int8" => bin!(i8),
            "uchar" | "uint8" => bin!(u8),
            "short" | "int16" => bin!(i16),
            "ushort" | "uint16" => bin!(u16),
            "int" | "int32" => bin!(i32),
            "uint" | "uint32" => bin!(u32),
            "float" | "float32" => bin!(f32),
            "double" | "float64" => bin!(f64),
            _ => panic!("type {ty}"),
        }
    }

    fn newline(out: &mut Vec<u8>, enc: Enc) {
        if let Enc::Ascii = enc {
            out.pop();
            out.push(b'\n');
        }
    }

    /// The fixture with `confidence`, an extra `uchar red` between x and y, an
    /// extra `material` element with a list, and extra face properties.
    pub fn write(s: Spec) -> Vec<u8> {
        let format = match s.enc {
            Enc::Ascii => "ascii",
            Enc::Le => "binary_little_endian",
            Enc::Be => "binary_big_endian",
        };
        let vertex_header = format!(
            "element vertex 6\nproperty {xyz} x\nproperty uchar red\nproperty {xyz} y\nproperty {xyz} z\n\
             property float confidence\n{list}",
            xyz = s.xyz,
            list = if s.vertex_list {
                "property list uchar short neighbours\n"
            } else {
                ""
            },
        );
        let material_header =
            "element material 2\nproperty list uchar uchar name\nproperty float shininess\n";
        let face_header = format!(
            "element face 3\nproperty uchar flags\nproperty list {} {} {}\nproperty int material_id\n",
            s.count, s.index, s.index_name
        );
        let mut out =
            format!("ply\nformat {format} 1.0\ncomment written by the tests\nobj_info none\n")
                .into_bytes();
        let elements: Vec<&str> = if s.faces_first {
            vec!["face", "material", "vertex"]
        } else {
            vec!["vertex", "material", "face"]
        };
        for e in &elements {
            out.extend_from_slice(match *e {
                "vertex" => vertex_header.as_bytes(),
                "material" => material_header.as_bytes(),
                _ => face_header.as_bytes(),
            });
        }
        out.extend_from_slice(b"end_header\n");
        for e in &elements {
            match *e {
                "vertex" => {
                    for (i, p) in POSITIONS.iter().enumerate() {
                        put(&mut out, s.enc, s.xyz, p[0]);
                        put(&mut out, s.enc, "uchar", 200.0 + i as f64);
                        put(&mut out, s.enc, s.xyz, p[1]);
                        put(&mut out, s.enc, s.xyz, p[2]);
                        put(&mut out, s.enc, "float", CONFIDENCE[i]);
                        if s.vertex_list {
                            put(&mut out, s.enc, "uchar", (i % 3) as f64);
                            for k in 0..i % 3 {
                                put(&mut out, s.enc, "short", -(k as f64));
                            }
                        }
                        newline(&mut out, s.enc);
                    }
                }
                "material" => {
                    for m in 0..2 {
                        put(&mut out, s.enc, "uchar", 3.0 + m as f64);
                        for c in 0..3 + m {
                            put(&mut out, s.enc, "uchar", 97.0 + c as f64);
                        }
                        put(&mut out, s.enc, "float", 0.5);
                        newline(&mut out, s.enc);
                    }
                }
                _ => {
                    for (f, face) in FACES.iter().enumerate() {
                        put(&mut out, s.enc, "uchar", f as f64);
                        put(&mut out, s.enc, s.count, face.len() as f64);
                        for &ix in *face {
                            put(&mut out, s.enc, s.index, f64::from(ix));
                        }
                        put(&mut out, s.enc, "int", -7.0);
                        newline(&mut out, s.enc);
                    }
                }
            }
        }
        out
    }

    fn all_specs() -> Vec<Spec> {
        let mut specs = Vec::new();
        for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
            for xyz in ["float", "double", "float32", "float64"] {
                for (count, index) in [
                    ("uchar", "int"),
                    ("uchar", "uint"),
                    ("int", "int"),
                    ("uint8", "ushort"),
                ] {
                    for faces_first in [false, true] {
                        for vertex_list in [false, true] {
                            let mut s = Spec::new(enc, xyz, count, index);
                            s.faces_first = faces_first;
                            s.vertex_list = vertex_list;
                            specs.push(s);
                        }
                    }
                }
            }
        }
        specs
    }

    #[test]
    fn every_layout_reads_the_same_mesh() {
        let dir = Dir::new();
        let expect = fixture::mesh(&FACES);
        let with_field = fixture::with_confidence(expect.clone());
        for (k, s) in all_specs().into_iter().enumerate() {
            let path = dir.write(&format!("m{k}.ply"), &write(s));
            let m = fixture::read(&path, &ReadOptions::default()).unwrap();
            assert_eq!(m, expect, "spec {k}");
            let m = fixture::read(&path, &opts(Some("confidence"), Weld::Auto)).unwrap();
            assert_eq!(m, with_field, "spec {k}");
            // No coincident vertices: welding changes nothing.
            let m = fixture::read(&path, &opts(Some("confidence"), Weld::Always)).unwrap();
            assert_eq!(m, with_field, "spec {k}");
        }
    }

    #[test]
    fn vertex_index_name_and_crlf_header() {
        let dir = Dir::new();
        let mut s = Spec::new(Enc::Le, "double", "uchar", "int");
        s.index_name = "vertex_index";
        let bytes = write(s);
        let path = dir.write("vi.ply", &bytes);
        assert_eq!(
            fixture::read(&path, &ReadOptions::default()).unwrap(),
            fixture::mesh(&FACES)
        );
        let text =
            String::from_utf8(write(Spec::new(Enc::Ascii, "float", "uchar", "int"))).unwrap();
        let path = dir.write("crlf.ply", text.replace('\n', "\r\n").as_bytes());
        assert_eq!(
            fixture::read(&path, &ReadOptions::default()).unwrap(),
            fixture::mesh(&FACES)
        );
    }

    #[test]
    fn integer_field_becomes_f64() {
        let dir = Dir::new();
        let path = dir.write(
            "red.ply",
            &write(Spec::new(Enc::Be, "double", "uchar", "int")),
        );
        let m = fixture::read(&path, &opts(Some("red"), Weld::Never)).unwrap();
        let (name, values) = m.field.unwrap();
        assert_eq!(name, "red");
        assert_eq!(
            values,
            (0..6).map(|i| 200.0 + f64::from(i)).collect::<Vec<_>>()
        );
    }

    #[test]
    fn weld_always_merges_duplicate_vertices() {
        // Vertex 3 repeats vertex 0; the face using it is remapped.
        let text = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
                    property float z\nproperty float c\nelement face 2\nproperty list uchar int vertex_indices\n\
                    end_header\n0 0 0 1\n1 0 0 2\n0 1 0 3\n-0 0 0 4\n3 0 1 2\n3 3 2 1\n";
        let dir = Dir::new();
        let path = dir.write("dup.ply", text.as_bytes());
        let m = fixture::read(&path, &opts(Some("c"), Weld::Always)).unwrap();
        assert_eq!(m.positions.len(), 3);
        assert_eq!(m.faces.indices, vec![0, 1, 2, 0, 2, 1]);
        assert_eq!(m.field.unwrap().1, vec![1.0, 2.0, 3.0]);
        let m = fixture::read(&path, &opts(None, Weld::Auto)).unwrap();
        assert_eq!(m.positions.len(), 4);
    }

    fn ascii() -> String {
        String::from_utf8(write(Spec::new(Enc::Ascii, "float", "uchar", "int"))).unwrap()
    }

    /// The header has 18 lines; vertex rows are lines 19..=24, materials 25..=26,
    /// faces 27..=29 (`lines[i]` below is line `i + 1`).
    #[test]
    fn ascii_fixture_line_numbers() {
        let text = ascii();
        assert_eq!(text.lines().nth(17), Some("end_header"));
        assert_eq!(text.lines().nth(20), Some("1 202 1 0.25 0.25"));
        assert_eq!(text.lines().nth(26), Some("0 3 0 1 2 -7"));
    }

    #[test]
    fn ascii_errors_name_the_line() {
        let ok = ReadOptions::default();
        let text = ascii();
        let lines: Vec<&str> = text.lines().collect();
        let with = |i: usize, line: &str| {
            let mut l = lines.clone();
            l[i] = line;
            l.join("\n") + "\n"
        };
        let few = with(20, "1 202 1");
        fixture::error(
            "few.ply",
            few.as_bytes(),
            &ok,
            &["line 21", "too few values for vertex 2"],
        );
        let many = with(20, "1 202 1 0.25 0.25 9");
        fixture::error(
            "many.ply",
            many.as_bytes(),
            &ok,
            &["line 21", "too many values", "`9`"],
        );
        let many_face = with(28, "2 4 1 4 5 2 -7 8");
        fixture::error(
            "manyface.ply",
            many_face.as_bytes(),
            &ok,
            &["line 29", "face 2", "`8`"],
        );
        let garbage = text.clone() + "\n1 2 3\n";
        fixture::error(
            "trail.ply",
            garbage.as_bytes(),
            &ok,
            &["line 31", "after the last element"],
        );
        let number = with(19, "1 201 zero 0.5 1");
        fixture::error("num.ply", number.as_bytes(), &ok, &["line 20", "`zero`"]);
        let index = with(26, "0 3 0 x 2 -7");
        fixture::error("idx.ply", index.as_bytes(), &ok, &["line 27", "`x`"]);
        let short = lines[..23].join("\n") + "\n";
        fixture::error(
            "short.ply",
            short.as_bytes(),
            &ok,
            &["line 23", "file too short", "vertex 5 of 6"],
        );
        let neg = with(26, "0 3 0 -1 2 -7");
        fixture::error(
            "neg.ply",
            neg.as_bytes(),
            &ok,
            &["face 0", "index -1", "6 vertices"],
        );
        let range = with(27, "1 3 0 2 6 -7");
        fixture::error(
            "range.ply",
            range.as_bytes(),
            &ok,
            &["face 1", "index 6", "6 vertices"],
        );
        let two = with(27, "1 2 0 2 -7");
        fixture::error("two.ply", two.as_bytes(), &ok, &["face 1", "2 corners"]);
        let nan = with(20, "1 202 1 nan 0.25");
        fixture::error(
            "nan.ply",
            nan.as_bytes(),
            &ok,
            &["line 21", "vertex 2", "NaN"],
        );
        let fnan = with(20, "1 202 1 0.25 NaN");
        let f = opts(Some("confidence"), Weld::Auto);
        fixture::error(
            "fnan.ply",
            fnan.as_bytes(),
            &f,
            &["vertex 2", "`confidence`", "NaN"],
        );
        // Not an error without the field.
        fixture::read(&Dir::new().write("fnan_ok.ply", fnan.as_bytes()), &ok).unwrap();
    }

    /// The ASCII fixture with a count type for the corner lists, and face 0's
    /// line (27) listing `corners` corners.
    fn ascii_with_face(count: &'static str, corners: usize) -> String {
        let text = String::from_utf8(write(Spec::new(Enc::Ascii, "float", count, "int"))).unwrap();
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let list: Vec<String> = (0..corners).map(|k| (k % 6).to_string()).collect();
        lines[26] = format!("0 {corners} {} -7", list.join(" "));
        lines.join("\n") + "\n"
    }

    #[test]
    fn lists_longer_than_their_count_type_or_255_corners_are_refused() {
        let ok = ReadOptions::default();
        let want = [
            "line 27",
            "list length 256 of `vertex_indices` in face 0 does not fit its count type uchar (at most 255)",
        ];
        fixture::error(
            "uchar.ply",
            ascii_with_face("uchar", 256).as_bytes(),
            &ok,
            &want,
        );
        let want = ["face 0", "256 corners, more than the 255 a face may have"];
        fixture::error(
            "long.ply",
            ascii_with_face("ushort", 256).as_bytes(),
            &ok,
            &want,
        );
        let dir = Dir::new();
        let m = fixture::read(
            &dir.write("max.ply", ascii_with_face("ushort", 255).as_bytes()),
            &ok,
        );
        assert_eq!(m.unwrap().faces.view().face(0).len(), 255);
    }

    #[test]
    fn header_errors_name_the_line() {
        let ok = ReadOptions::default();
        let text = ascii();
        let bad_type = text.replacen("property uchar red", "property uchr red", 1);
        fixture::error(
            "type.ply",
            bad_type.as_bytes(),
            &ok,
            &["line 7", "unknown property type `uchr`"],
        );
        let bad_list = text.replacen(
            "list uchar int vertex_indices",
            "list uchar integer vertex_indices",
            1,
        );
        fixture::error(
            "list.ply",
            bad_list.as_bytes(),
            &ok,
            &["line 16", "`integer`"],
        );
        let float_index = text.replacen(
            "list uchar int vertex_indices",
            "list uchar float vertex_indices",
            1,
        );
        fixture::error(
            "findex.ply",
            float_index.as_bytes(),
            &ok,
            &["line 16", "integer"],
        );
        let no_list = text.replacen("vertex_indices", "corners", 1);
        fixture::error(
            "nolist.ply",
            no_list.as_bytes(),
            &ok,
            &["line 14", "vertex_indices"],
        );
        let no_z = text.replacen("property float z", "property float w", 1);
        fixture::error(
            "noz.ply",
            no_z.as_bytes(),
            &ok,
            &["line 5", "no property `z`"],
        );
        let count = text.replacen("element vertex 6", "element vertex six", 1);
        fixture::error("count.ply", count.as_bytes(), &ok, &["line 5", "`six`"]);
        let format = text.replacen("format ascii", "format text", 1);
        fixture::error("format.ply", format.as_bytes(), &ok, &["line 2", "`text`"]);
        let end = text.replacen("end_header", "end_headr", 1);
        fixture::error("end.ply", end.as_bytes(), &ok, &["line 18", "`end_headr`"]);
        fixture::error("magic.ply", b"plyx\n", &ok, &["line 1", "`ply`"]);
        fixture::error(
            "noend.ply",
            b"ply\nformat ascii 1.0\n",
            &ok,
            &["file", "end_header"],
        );
        let twice = text.replacen("property float y", "property float x", 1);
        let want = [
            "line 8",
            "second property `x` of element `vertex` (the first is on line 6)",
        ];
        fixture::error("twice.ply", twice.as_bytes(), &ok, &want);
        let corners = "property list uchar int vertex_indices";
        let twice = text.replacen("property int material_id", corners, 1);
        let want = ["line 17", "second property `vertex_indices`", "line 16"];
        fixture::error("twicelist.ply", twice.as_bytes(), &ok, &want);
        let both = text.replacen(
            "property int material_id",
            "property list uchar int vertex_index",
            1,
        );
        let want = [
            "line 17",
            "second corner list `vertex_index`",
            "`vertex_indices`, is on line 16",
        ];
        fixture::error("both.ply", both.as_bytes(), &ok, &want);
        let f = opts(Some("height"), Weld::Auto);
        fixture::error(
            "field.ply",
            text.as_bytes(),
            &f,
            &[
                "file",
                "no vertex property `height` (has: x, red, y, z, confidence)",
            ],
        );
    }

    #[test]
    fn empty_elements_are_empty_meshes() {
        let ok = ReadOptions::default();
        let no_face = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n";
        fixture::error("points.ply", no_face.as_bytes(), &ok, &["file", "no faces"]);
        let no_vertex = "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
        fixture::error(
            "none.ply",
            no_vertex.as_bytes(),
            &ok,
            &["file", "no vertices"],
        );
    }

    #[test]
    fn values_beyond_1e48_name_the_vertex_and_the_line_or_byte() {
        let ok = ReadOptions::default();
        let f = opts(Some("confidence"), Weld::Auto);
        let text = ascii();
        let with = |line: &str| {
            let mut l: Vec<&str> = text.lines().collect();
            l[20] = line;
            l.join("\n") + "\n"
        };
        let big = with("1 202 1 -1e49 0.25");
        let want = ["line 21", "vertex 2: coordinate z = -1e49 is beyond ±1e48"];
        fixture::error("big.ply", big.as_bytes(), &ok, &want);
        let fbig = with("1 202 1 0.25 2e48");
        let want = [
            "line 21",
            "vertex 2: field `confidence` is 2e48, beyond ±1e48",
        ];
        fixture::error("fbig.ply", fbig.as_bytes(), &f, &want);
        fixture::read(&Dir::new().write("fbig_ok.ply", fbig.as_bytes()), &ok).unwrap();
        // At the limit is fine.
        let edge = with("1 202 1 -1e48 1e48");
        fixture::read(&Dir::new().write("edge.ply", edge.as_bytes()), &f).unwrap();
        // Binary, by fixed offsets and row by row: the byte where the row starts.
        for vertex_list in [false, true] {
            let mut s = Spec::new(Enc::Le, "double", "uchar", "int");
            s.vertex_list = vertex_list;
            let mut bytes = write(s);
            let header = bytes
                .windows(11)
                .position(|w| w == b"end_header\n")
                .unwrap()
                + 11;
            // Rows of 29 bytes, and with the list 1 + 2 (i % 3) more.
            let row = header + if vertex_list { 30 + 32 } else { 2 * 29 };
            bytes[row + 17..row + 25].copy_from_slice(&1e49f64.to_le_bytes());
            let at = format!("byte {row}");
            let want = [at.as_str(), "vertex 2: coordinate z = 1e49 is beyond ±1e48"];
            fixture::error("big.ply", &bytes, &ok, &want);
        }
    }

    #[test]
    fn binary_truncation_names_the_byte_and_row() {
        let ok = ReadOptions::default();
        for enc in [Enc::Le, Enc::Be] {
            let bytes = write(Spec::new(enc, "double", "uchar", "int"));
            let header = bytes
                .windows(11)
                .position(|w| w == b"end_header\n")
                .unwrap()
                + 11;
            // Vertex rows are 8+1+8+8+4 = 29 bytes; cut inside vertex 3.
            let cut = header + 3 * 29 + 10;
            let at = format!("byte {cut}");
            fixture::error(
                "cut.ply",
                &bytes[..cut],
                &ok,
                &[&at, "file too short: ends inside vertex 3 of 6"],
            );
            let cut = bytes.len() - 3;
            let at = format!("byte {cut}");
            fixture::error(
                "cutface.ply",
                &bytes[..cut],
                &ok,
                &[&at, "inside face 2 of 3"],
            );
            let mut long = bytes.clone();
            long.extend_from_slice(b"xx");
            let at = format!("byte {}", bytes.len());
            fixture::error(
                "long.ply",
                &long,
                &ok,
                &[&at, "2 bytes after the last element"],
            );
        }
        let mut s = Spec::new(Enc::Le, "float", "uchar", "int");
        s.vertex_list = true;
        let bytes = write(s);
        // Faces take 58 bytes, materials 17; vertex 5 has 22.
        let cut = &bytes[..bytes.len() - 58 - 17 - 10];
        fixture::error(
            "cutlist.ply",
            cut,
            &ok,
            &["file too short", "inside vertex 5 of 6"],
        );
    }

    #[test]
    fn huge_counts_fail_cleanly_before_allocating() {
        let ok = ReadOptions::default();
        let bytes = write(Spec::new(Enc::Le, "double", "uchar", "int"));
        let patch = |from: &str, to: &str| replace_bytes(&bytes, from.as_bytes(), to.as_bytes());
        let huge = patch("element vertex 6", "element vertex 1000000000000000");
        fixture::error(
            "huge.ply",
            &huge,
            &ok,
            &["file too short", "inside vertex 8 of 1000000000000000"],
        );
        let huge = patch("element vertex 6", "element vertex 18446744073709551615");
        fixture::error("max.ply", &huge, &ok, &["file too short"]);
        let huge = patch("element face 3", "element face 1000000000000000");
        fixture::error(
            "hugef.ply",
            &huge,
            &ok,
            &["file too short", "face 3 of 1000000000000000"],
        );
        let huge = patch("element material 2", "element material 1000000000000000");
        fixture::error(
            "hugem.ply",
            &huge,
            &ok,
            &["file too short", "of 1000000000000000"],
        );
        let ascii = "ply\nformat ascii 1.0\nelement vertex 1000000000000000\nproperty float x\n\
                     property float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n";
        let msg = [
            "line 10",
            "file too short: ends inside vertex 3 of 1000000000000000",
        ];
        fixture::error("hugea.ply", ascii.as_bytes(), &ok, &msg);
        // A corner count of 2^32-1 with `uint` count type.
        let mut s = Spec::new(Enc::Le, "double", "uint", "int");
        s.faces_first = true;
        let mut b = write(s);
        let header = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        b[header + 1..header + 5].copy_from_slice(&u32::MAX.to_le_bytes());
        fixture::error("hugelist.ply", &b, &ok, &["file too short", "face 0 of 3"]);
    }

    fn replace_bytes(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
        let at = bytes.windows(from.len()).position(|w| w == from).unwrap();
        [&bytes[..at], to, &bytes[at + from.len()..]].concat()
    }

    #[test]
    fn binary_index_errors() {
        let ok = ReadOptions::default();
        let mut s = Spec::new(Enc::Le, "double", "uchar", "int");
        s.faces_first = true;
        let mut b = write(s);
        let header = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        // Face 0: flags(1) count(1) then corners.
        b[header + 2..header + 6].copy_from_slice(&(-3i32).to_le_bytes());
        fixture::error("negidx.ply", &b, &ok, &["face 0", "index -3", "6 vertices"]);
        b[header + 2..header + 6].copy_from_slice(&9i32.to_le_bytes());
        fixture::error("bigidx.ply", &b, &ok, &["face 0", "index 9", "6 vertices"]);
        let mut s = Spec::new(Enc::Be, "double", "char", "int");
        s.faces_first = true;
        let mut b = write(s);
        let header = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        b[header + 1] = 0xff;
        fixture::error(
            "negcount.ply",
            &b,
            &ok,
            &["negative list length -1 in face 0"],
        );
    }

    /// A 4 × 2 grid (vertex `i` at column `i % 4`, row `i / 4`) whose faces
    /// are one `tristrips` row of `entries`, in `enc`.
    fn strips_ply(enc: Enc, entries: &[i32]) -> Vec<u8> {
        let format = match enc {
            Enc::Ascii => "ascii",
            Enc::Le => "binary_little_endian",
            Enc::Be => "binary_big_endian",
        };
        let mut out = format!(
            "ply\nformat {format} 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement tristrips 1\nproperty list int int vertex_indices\nend_header\n"
        )
        .into_bytes();
        for i in 0..8 {
            for c in [i % 4, i / 4, i % 3] {
                put(&mut out, enc, "float", f64::from(c));
            }
            newline(&mut out, enc);
        }
        put(&mut out, enc, "int", entries.len() as f64);
        for &e in entries {
            put(&mut out, enc, "int", f64::from(e));
        }
        newline(&mut out, enc);
        out
    }

    #[test]
    fn tristrips_become_triangles_of_one_orientation() {
        let ok = ReadOptions::default();
        let dir = Dir::new();
        let faces = |enc, entries: &[i32]| {
            let m =
                fixture::read(&dir.write("strips.ply", &strips_ply(enc, entries)), &ok).unwrap();
            let v = m.faces.view();
            (0..v.len()).map(|f| v.face(f).to_vec()).collect::<Vec<_>>()
        };
        let whole = vec![
            vec![0, 4, 1],
            vec![1, 4, 5],
            vec![1, 5, 2],
            vec![2, 5, 6],
            vec![2, 6, 3],
            vec![3, 6, 7],
        ];
        for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
            assert_eq!(faces(enc, &[0, 4, 1, 5, 2, 6, 3, 7]), whole);
            // -1 restarts: the second strip's first triangle is not reversed.
            let two = faces(enc, &[0, 4, 1, 5, -1, 2, 6, 3, 7]);
            assert_eq!(two, [&whole[..2], &whole[4..]].concat());
            // Strips joined by repeated vertices: the joints are dropped.
            let joined = faces(enc, &[0, 4, 1, 5, 5, 2, 2, 6, 3, 7]);
            assert_eq!(
                joined,
                [&whole[..2], &[vec![2, 6, 3], vec![3, 6, 7]]].concat()
            );
        }
        // In a planar strip every triangle turns the same way.
        let m = fixture::read(
            &dir.write("s.ply", &strips_ply(Enc::Le, &[0, 4, 1, 5, 2, 6, 3, 7])),
            &ok,
        )
        .unwrap();
        let v = m.faces.view();
        for f in 0..v.len() {
            let [a, b, c] = [0, 1, 2].map(|k| m.positions[v.face(f)[k] as usize]);
            let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            assert!(cross < 0.0, "face {f} turns the other way");
        }
        let want = [
            "line 18",
            "tristrips 0: entry -2 is neither -1 (the end of a strip) nor a vertex (8 vertices)",
        ];
        fixture::error(
            "bad.ply",
            &strips_ply(Enc::Ascii, &[0, 4, 1, -2]),
            &ok,
            &want,
        );
        let want = ["tristrips 0: entry 8 is neither"];
        fixture::error("range.ply", &strips_ply(Enc::Le, &[0, 4, 8]), &ok, &want);
    }

    #[test]
    fn range_grid_is_refused_saying_what_is_not_supported() {
        let ok = ReadOptions::default();
        let text = "ply\nformat ascii 1.0\nobj_info num_cols 2\nobj_info num_rows 2\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement range_grid 4\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n1 0\n1 1\n1 2\n0\n";
        let want = [
            "line 9",
            "range_grid PLY (a range image: 4 grid cells, each listing the vertex scanned there, if any, and no faces) is not supported",
            "does not triangulate range images",
        ];
        fixture::error("grid.ply", text.as_bytes(), &ok, &want);
    }

    #[test]
    fn no_input_panics() {
        for (k, s) in all_specs().into_iter().enumerate().step_by(3) {
            fixture::no_panic(&format!("p{k}.ply"), &write(s));
        }
        for enc in [Enc::Ascii, Enc::Le] {
            fixture::no_panic("s.ply", &strips_ply(enc, &[0, 4, 1, 5, -1, 2, 6, 3, 7]));
        }
    }
}
