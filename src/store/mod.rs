//! The store: a directory of memory-mapped arrays and compressed detail levels.
//! This module is the only one that knows byte layouts on disk (FORMAT.md).

mod direct;
mod frame;
mod header;
pub mod level;
mod mapped;

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use direct::AlignedBytes;
pub(crate) use direct::reserve;
pub use header::{
    AtomicFile, FORMAT_VERSION, HEADER_LEN, Header, MAGIC_CSR, MAGIC_FACES, MAGIC_GEOM, MAGIC_META,
    MAGIC_ORDER, MAGIC_REFERENCE, MAGIC_RIM, MAGIC_VALUES, OLDEST_SUPPORTED_VERSION, align_up,
    sync_dir, temp_name, write_atomic,
};
pub use mapped::{MappedFile, MappedMut, dirty_background_bytes, meminfo_bytes, section_offsets};

use crate::mesh::FaceView;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    // The I/O error's text is part of the message, so it is not also
    // returned as `source()` (a reporter would print it twice).
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{}: {msg}", path.display())]
    Corrupt { path: PathBuf, msg: String },
    #[error("{}: format version {found} is not readable by this release (reads {OLDEST_SUPPORTED_VERSION}..={FORMAT_VERSION}); use the meshbands release that wrote it, or re-import", path.display())]
    Version { path: PathBuf, found: u32 },
    #[error("{}: frame {frame} (byte {offset}): {msg}", path.display())]
    Frame {
        path: PathBuf,
        frame: usize,
        offset: u64,
        msg: String,
    },
    #[error("{}: not a meshbands store (no manifest.mb)", path.display())]
    NotAStore { path: PathBuf },
    #[error("{}: store is locked by another decompose, or by an import replacing it (pid in the lock file); wait for it to finish", path.display())]
    Locked { path: PathBuf },
}

impl StoreError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        StoreError::Io {
            path: path.into(),
            error: source,
        }
    }

    fn corrupt(path: &Path, msg: impl Into<String>) -> Self {
        StoreError::Corrupt {
            path: path.to_path_buf(),
            msg: msg.into(),
        }
    }
}

/// What value is relaxed per vertex.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Field {
    /// The vertex position (3 values).
    Xyz,
    /// A per-vertex scalar property of the input, by name.
    Scalar(String),
    /// The signed height of each vertex over a reference surface fitted at
    /// import (foot points and normals in `reference.mb`).
    Residual(crate::reference::Reference),
}

impl Field {
    pub fn width(&self) -> usize {
        match self {
            Field::Xyz => 3,
            Field::Scalar(_) | Field::Residual(_) => 1,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum WeightScheme {
    /// Eq. (6): cot α + cot β, row-normalised.
    #[default]
    Cotan,
    /// 1 / valence.
    Uniform,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum BoundaryPolicy {
    /// Eq. (6) as written, boundary rows included.
    Free,
    /// Boundary vertices keep their value. The default: it distorts the
    /// form least near the rim (README, "Boundaries"; `scripts/boundary-study`).
    #[default]
    Fixed,
    /// Boundary vertices relax along the boundary curve only, by their
    /// boundary neighbours weighted by inverse edge length.
    Rim,
}

/// How vertices are ordered inside the store.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum VertexOrder {
    /// The input's order.
    #[default]
    Input,
    /// Along a 3-D Hilbert curve over the quantised positions (ties by input
    /// number), for locality of the CSR gather.
    Hilbert,
}

/// What import found in the mesh (reported by `info`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshStats {
    pub edges: u64,
    pub boundary_edges: u64,
    pub boundary_vertices: u64,
    pub boundary_loops: u64,
    pub nonmanifold_edges: u64,
    pub isolated_vertices: u64,
    pub degenerate_faces: u64,
    pub clamped_weights: u64,
    pub fallback_rows: u64,
    pub nonzeros: u64,
    pub bbox_min: [f64; 3],
    pub bbox_max: [f64; 3],
    pub mean_edge_length: f64,
}

impl MeshStats {
    /// Adds the counters (not the bounding box or edge length) of `other`.
    pub fn add_counts(&mut self, other: &MeshStats) {
        self.edges += other.edges;
        self.boundary_edges += other.boundary_edges;
        self.boundary_vertices += other.boundary_vertices;
        self.nonmanifold_edges += other.nonmanifold_edges;
        self.isolated_vertices += other.isolated_vertices;
        self.clamped_weights += other.clamped_weights;
        self.fallback_rows += other.fallback_rows;
        self.nonzeros += other.nonzeros;
    }

    pub fn bbox_diagonal(&self) -> f64 {
        let d: f64 = (0..3)
            .map(|i| (self.bbox_max[i] - self.bbox_min[i]).powi(2))
            .sum();
        d.sqrt()
    }
}

/// The store's description, written once by import.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub tool_version: String,
    pub source_path: String,
    pub source_format: String,
    pub source_bytes: u64,
    pub vertex_count: u64,
    pub face_count: u64,
    pub triangle_count: u64,
    pub field: Field,
    /// Subtracted from positions at import (the bounding-box centre) so that
    /// relaxation works on small numbers wherever the mesh lies; added back on
    /// output. Zero for scalar fields' values.
    pub origin: [f64; 3],
    pub weights: WeightScheme,
    pub boundary: BoundaryPolicy,
    pub order: VertexOrder,
    pub stats: MeshStats,
}

/// The decomposition's parameters, fixed by the first `decompose` of a store.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decomposition {
    pub scheme: Scheme,
    pub frame_rows: u64,
    /// Absolute error bound of every band against lossless details, when
    /// details are quantised.
    pub tolerance: Option<f64>,
}

/// The level operator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Scheme {
    /// `M_k = M_{k-1} + step · (R M_{k-1} − M_{k-1})`; step 1 is eq. (5).
    Relax { step: f64 },
    /// `M_k = G(λ_k) M_0`: the heat kernel of the Laplace–Beltrami operator
    /// (cotangent weights over vertex areas) whose 50% amplitude cut-off is
    /// `cutoffs[k-1]` (mesh units, increasing), applied to `M_{k-1}` as the
    /// Chebyshev polynomial of `G(λ_k)·G(λ_{k-1})⁻¹`.
    Gaussian {
        cutoffs: Vec<f64>,
        /// What one mesh unit is; cut-offs are shown and band limits read in it.
        units: LengthUnit,
    },
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Scheme::Relax { step } => write!(f, "relax (step {step})"),
            Scheme::Gaussian { cutoffs, units } => {
                let mm: Vec<String> = cutoffs
                    .iter()
                    .map(|c| format!("{}", c * units.millimetres()))
                    .collect();
                write!(
                    f,
                    "gaussian (cut-offs {} mm; one mesh unit is 1 {})",
                    mm.join(", "),
                    units.symbol()
                )
            }
        }
    }
}

impl Scheme {
    pub fn name(&self) -> &'static str {
        match self {
            Scheme::Relax { .. } => "relax",
            Scheme::Gaussian { .. } => "gaussian",
        }
    }
}

/// A length unit for cut-off wavelengths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum LengthUnit {
    M,
    #[default]
    Mm,
    Um,
}

impl LengthUnit {
    /// Millimetres in one unit.
    pub fn millimetres(self) -> f64 {
        match self {
            LengthUnit::M => 1000.0,
            LengthUnit::Mm => 1.0,
            LengthUnit::Um => 0.001,
        }
    }
    pub fn symbol(self) -> &'static str {
        match self {
            LengthUnit::M => "m",
            LengthUnit::Mm => "mm",
            LengthUnit::Um => "um",
        }
    }
    pub fn parse(s: &str) -> Option<LengthUnit> {
        match s {
            "m" => Some(LengthUnit::M),
            "mm" => Some(LengthUnit::Mm),
            "um" | "µm" => Some(LengthUnit::Um),
            _ => None,
        }
    }
}

const META_MANIFEST: u32 = 1;
const META_DECOMPOSITION: u32 = 2;

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
}

fn encode_meta<T: Serialize>(kind: u32, value: &T) -> Vec<u8> {
    let payload = bincode::serde::encode_to_vec(value, bincode_config()).expect("in-memory encode");
    let h = Header::new(
        MAGIC_META,
        kind,
        [
            payload.len() as u64,
            crc32fast::hash(&payload) as u64,
            0,
            0,
            0,
        ],
    );
    let mut out = h.encode().to_vec();
    out.extend_from_slice(&payload);
    out
}

fn decode_meta<T: for<'de> Deserialize<'de>>(path: &Path, kind: u32) -> Result<T, StoreError> {
    let bytes = std::fs::read(path).map_err(|e| StoreError::io(path, e))?;
    let h = Header::decode(&bytes, MAGIC_META, path)?;
    if h.flags != kind {
        return Err(StoreError::corrupt(
            path,
            format!("byte 12: metadata kind {} is not {kind}", h.flags),
        ));
    }
    let len = h.params[0] as usize;
    let payload = bytes
        .get(HEADER_LEN..HEADER_LEN.saturating_add(len))
        .ok_or_else(|| {
            StoreError::corrupt(
                path,
                format!("byte {HEADER_LEN}: payload of {len} bytes truncated"),
            )
        })?;
    if crc32fast::hash(payload) as u64 != h.params[1] {
        return Err(StoreError::corrupt(
            path,
            format!("byte {HEADER_LEN}: payload checksum mismatch"),
        ));
    }
    let (v, _) = bincode::serde::decode_from_slice(payload, bincode_config())
        .map_err(|e| StoreError::corrupt(path, format!("byte {HEADER_LEN}: cannot decode: {e}")))?;
    Ok(v)
}

/// File names inside a store directory.
#[derive(Debug, Clone)]
pub struct StorePaths {
    pub root: PathBuf,
}

impl StorePaths {
    pub fn new(root: &Path) -> Self {
        StorePaths {
            root: root.to_path_buf(),
        }
    }
    pub fn manifest(&self) -> PathBuf {
        self.root.join("manifest.mb")
    }
    pub fn csr(&self) -> PathBuf {
        self.root.join("csr.mb")
    }
    pub fn geom(&self) -> PathBuf {
        self.root.join("geom.mb")
    }
    pub fn values(&self) -> PathBuf {
        self.root.join("values.mb")
    }
    pub fn positions(&self) -> PathBuf {
        self.root.join("positions.mb")
    }
    pub fn order(&self) -> PathBuf {
        self.root.join("order.mb")
    }
    /// Foot points and normals on the reference surface (residual stores).
    pub fn reference(&self) -> PathBuf {
        self.root.join("reference.mb")
    }
    pub fn faces(&self) -> PathBuf {
        self.root.join("faces.mb")
    }
    /// Per-vertex distance to the rim (`rim.mb`; open surfaces only).
    pub fn rim(&self) -> PathBuf {
        self.root.join("rim.mb")
    }
    pub fn levels(&self) -> PathBuf {
        self.root.join("levels")
    }
    pub fn decomposition(&self) -> PathBuf {
        self.levels().join("decomp.mb")
    }
    pub fn approx(&self) -> PathBuf {
        self.levels().join("approx.mb")
    }
    /// Normals and vertex areas of the form surface (`levels/form.mb`).
    pub fn form(&self) -> PathBuf {
        self.levels().join("form.mb")
    }
    pub fn work(&self, which: usize) -> PathBuf {
        self.levels().join(format!("work-{which}.mb"))
    }
    /// Scratch buffers of a Gaussian level's Chebyshev terms.
    pub fn chebyshev(&self, which: usize) -> PathBuf {
        self.levels().join(format!("cheb-{which}.mb"))
    }
    pub fn level(&self, level: u32) -> PathBuf {
        level::level_path(&self.levels(), level)
    }
    pub fn lock(&self) -> PathBuf {
        self.root.join("lock")
    }
}

pub fn write_manifest(path: &Path, m: &Manifest) -> Result<(), StoreError> {
    write_atomic(path, &encode_meta(META_MANIFEST, m))
}

pub fn read_manifest(path: &Path) -> Result<Manifest, StoreError> {
    decode_meta(path, META_MANIFEST)
}

/// Why `root` is not a store, or `None` if it is one: a directory whose
/// `manifest.mb` is a regular file starting with a valid metadata header of
/// the manifest kind. Any format version counts (a store of another release
/// is still a store), and only the 64 header bytes are read.
pub fn not_a_store(root: &Path) -> Result<Option<String>, StoreError> {
    use std::io::Read;
    let meta = match std::fs::metadata(root) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && root.is_symlink() => {
            return Ok(Some("a symbolic link to nothing".into()));
        }
        Err(e) => return Err(StoreError::io(root, e)),
    };
    if !meta.is_dir() {
        return Ok(Some(if meta.is_file() {
            "a file".into()
        } else {
            "not a directory".into()
        }));
    }
    let path = StorePaths::new(root).manifest();
    match std::fs::metadata(&path) {
        Ok(m) if m.is_file() => {}
        Ok(_) => return Ok(Some("manifest.mb is not a regular file".into())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Some("a directory without manifest.mb".into()));
        }
        Err(e) => return Err(StoreError::io(&path, e)),
    }
    let mut head = Vec::with_capacity(HEADER_LEN);
    std::fs::File::open(&path)
        .and_then(|f| f.take(HEADER_LEN as u64).read_to_end(&mut head))
        .map_err(|e| StoreError::io(&path, e))?;
    match Header::decode(&head, MAGIC_META, &path) {
        Ok(h) if h.flags == META_MANIFEST => Ok(None),
        Ok(h) => Ok(Some(format!(
            "manifest.mb: byte 12: metadata kind {} is not a manifest's ({META_MANIFEST})",
            h.flags
        ))),
        Err(StoreError::Version { .. }) => Ok(None),
        Err(StoreError::Corrupt { msg, .. }) => Ok(Some(format!("manifest.mb: {msg}"))),
        Err(e) => Err(e),
    }
}

pub fn write_decomposition(path: &Path, d: &Decomposition) -> Result<(), StoreError> {
    write_atomic(path, &encode_meta(META_DECOMPOSITION, d))
}

pub fn read_decomposition(path: &Path) -> Result<Decomposition, StoreError> {
    decode_meta(path, META_DECOMPOSITION)
}

#[cfg(test)]
/// Writes a file made of a header and the given sections, atomically.
fn write_sections(dest: &Path, header: Header, sections: &[&[u8]]) -> Result<(), StoreError> {
    use std::io::Write;
    let lengths: Vec<usize> = sections.iter().map(|s| s.len()).collect();
    let (offsets, _) = section_offsets(&lengths);
    let mut f = AtomicFile::create(dest)?;
    let tmp = f.tmp_path().to_path_buf();
    let mut w = std::io::BufWriter::with_capacity(1 << 20, &mut f.file);
    let mut at = HEADER_LEN;
    w.write_all(&header.encode())
        .map_err(|e| StoreError::io(&tmp, e))?;
    for (s, &off) in sections.iter().zip(&offsets) {
        w.write_all(&vec![0u8; off - at])
            .map_err(|e| StoreError::io(&tmp, e))?;
        w.write_all(s).map_err(|e| StoreError::io(&tmp, e))?;
        at = off + s.len();
    }
    w.flush().map_err(|e| StoreError::io(&tmp, e))?;
    drop(w);
    f.commit()
}

/// The relaxation operator: row `i` has entries `cols[row_ptr[i]..row_ptr[i+1]]`
/// with weights summing to 1 (or no entries: the value is kept).
///
/// Only [`CsrParts::new`] makes one, and it checks that `row_ptr` starts at
/// 0, never decreases and ends at `cols.len() == weights.len()`, and that
/// every column is below the row count: the relax kernel indexes by these
/// without bounds checks.
#[derive(Clone, Copy)]
pub struct CsrParts<'a> {
    row_ptr: &'a [u64],
    cols: &'a [u32],
    weights: &'a [f64],
}

impl<'a> CsrParts<'a> {
    /// Checks the invariants (one parallel pass over rows and columns).
    pub fn new(row_ptr: &'a [u64], cols: &'a [u32], weights: &'a [f64]) -> Result<Self, String> {
        let rows = row_ptr.len().checked_sub(1).ok_or("no row offsets")?;
        if row_ptr[0] != 0 {
            return Err(format!("row 0 starts at entry {}, not 0", row_ptr[0]));
        }
        if row_ptr[rows] != cols.len() as u64 || cols.len() != weights.len() {
            return Err(format!(
                "rows end at entry {}, with {} columns and {} weights",
                row_ptr[rows],
                cols.len(),
                weights.len()
            ));
        }
        // In blocks, each a plain loop the compiler vectorises: rayon's
        // element-wise find_first costs 40× more (170 ms at 4M rows).
        const BLOCK: usize = 1 << 16;
        let bad_row = (0..rows.div_ceil(BLOCK))
            .into_par_iter()
            .find_map_first(|b| {
                let span = &row_ptr[b * BLOCK..((b + 1) * BLOCK).min(rows) + 1];
                let ok = span.windows(2).fold(true, |ok, w| ok & (w[0] <= w[1]));
                (!ok).then(|| b * BLOCK + span.windows(2).position(|w| w[1] < w[0]).expect("bad"))
            });
        if let Some(r) = bad_row {
            return Err(format!("row {r} ends before it starts"));
        }
        let bad_col = cols.par_chunks(BLOCK).enumerate().find_map_first(|(b, c)| {
            let top = c.iter().fold(0, |m, &x| m.max(x));
            (top as usize >= rows)
                .then(|| b * BLOCK + c.iter().position(|&x| x as usize >= rows).expect("bad"))
        });
        if let Some(k) = bad_col {
            return Err(format!("entry {k}: column {} of {rows} rows", cols[k]));
        }
        Ok(CsrParts {
            row_ptr,
            cols,
            weights,
        })
    }

    pub fn rows(&self) -> usize {
        self.row_ptr.len() - 1
    }

    pub fn row_ptr(&self) -> &'a [u64] {
        self.row_ptr
    }

    pub fn cols(&self) -> &'a [u32] {
        self.cols
    }

    pub fn weights(&self) -> &'a [f64] {
        self.weights
    }
}

#[cfg(test)]
pub fn write_csr(path: &Path, csr: &CsrParts<'_>) -> Result<(), StoreError> {
    let h = Header::new(
        MAGIC_CSR,
        0,
        [csr.rows() as u64, csr.cols().len() as u64, 0, 0, 0],
    );
    write_sections(
        path,
        h,
        &[
            bytemuck::cast_slice(csr.row_ptr()),
            bytemuck::cast_slice(csr.cols()),
            bytemuck::cast_slice(csr.weights()),
        ],
    )
}

#[cfg(test)]
/// Writes a values file: `rows` × `width` f64 at `level`.
pub fn write_values(
    path: &Path,
    width: usize,
    level: u32,
    values: &[f64],
) -> Result<(), StoreError> {
    let rows = values.len() / width.max(1);
    let h = Header::new(
        MAGIC_VALUES,
        0,
        [rows as u64, width as u64, level as u64, 0, 0],
    );
    write_sections(path, h, &[bytemuck::cast_slice(values)])
}

#[cfg(test)]
/// Per-vertex geometry of the input: vertex area (a third of the incident
/// triangle areas) and the row sum of the clamped cotangent weights.
pub fn write_geom(path: &Path, area: &[f64], cot_row_sum: &[f64]) -> Result<(), StoreError> {
    let h = Header::new(MAGIC_GEOM, 0, [area.len() as u64, 0, 0, 0, 0]);
    write_sections(
        path,
        h,
        &[
            bytemuck::cast_slice(area),
            bytemuck::cast_slice(cot_row_sum),
        ],
    )
}

#[cfg(test)]
pub fn write_order(
    path: &Path,
    store_to_input: &[u32],
    input_to_store: &[u32],
) -> Result<(), StoreError> {
    let h = Header::new(MAGIC_ORDER, 0, [store_to_input.len() as u64, 0, 0, 0, 0]);
    write_sections(
        path,
        h,
        &[
            bytemuck::cast_slice(store_to_input),
            bytemuck::cast_slice(input_to_store),
        ],
    )
}

#[cfg(test)]
pub fn write_faces(path: &Path, faces: FaceView<'_>) -> Result<(), StoreError> {
    match faces {
        FaceView::Triangles(ix) => {
            let h = Header::new(
                MAGIC_FACES,
                1,
                [faces.len() as u64, ix.len() as u64, 0, 0, 0],
            );
            write_sections(path, h, &[bytemuck::cast_slice(ix)])
        }
        FaceView::Polygons { offsets, indices } => {
            let h = Header::new(
                MAGIC_FACES,
                0,
                [faces.len() as u64, indices.len() as u64, 0, 0, 0],
            );
            write_sections(
                path,
                h,
                &[bytemuck::cast_slice(offsets), bytemuck::cast_slice(indices)],
            )
        }
    }
}

/// A values file opened for reading.
pub struct ValuesFile {
    map: MappedFile,
    pub rows: usize,
    pub width: usize,
    pub level: u32,
    /// The header's flags and parameters, for files that give them a meaning
    /// (work buffers, form.mb).
    pub flags: u32,
    pub params: [u64; 5],
}

impl ValuesFile {
    pub fn open(path: &Path) -> Result<ValuesFile, StoreError> {
        let map = MappedFile::open(path)?;
        let h = map.header(MAGIC_VALUES)?;
        let [rows, width, level, _, _] = h.params;
        let v = ValuesFile {
            map,
            rows: rows as usize,
            width: width as usize,
            level: level as u32,
            flags: h.flags,
            params: h.params,
        };
        v.map.section::<f64>(HEADER_LEN, v.rows * v.width)?;
        Ok(v)
    }

    pub fn values(&self) -> &[f64] {
        self.map
            .section::<f64>(HEADER_LEN, self.rows * self.width)
            .expect("checked on open")
    }

    pub fn advise_sequential(&self) {
        self.map.advise_sequential();
    }
}

/// An opened store: manifest plus maps of its arrays. Opening checks headers
/// and sizes only; frame checksums are checked as frames are read.
pub struct Store {
    pub paths: StorePaths,
    pub manifest: Manifest,
    csr: MappedFile,
    csr_rows: usize,
    csr_nnz: usize,
    offsets: [usize; 3],
    geom: MappedFile,
    pub values: ValuesFile,
    positions: Option<ValuesFile>,
    reference: Option<SectionsFile>,
    order: MappedFile,
    faces: MappedFile,
    faces_triangles: bool,
    face_count: usize,
    corner_count: usize,
    /// Whether `csr.mb`'s contents satisfy [`CsrParts`]' invariants.
    csr_checked: std::sync::OnceLock<Result<(), String>>,
}

impl Store {
    pub fn open(root: &Path) -> Result<Store, StoreError> {
        let paths = StorePaths::new(root);
        if !paths.manifest().exists() {
            return Err(StoreError::NotAStore {
                path: root.to_path_buf(),
            });
        }
        let manifest = read_manifest(&paths.manifest())?;
        let n = manifest.vertex_count as usize;

        let csr = MappedFile::open(&paths.csr())?;
        let h = csr.header(MAGIC_CSR)?;
        let (rows, nnz) = (h.params[0] as usize, h.params[1] as usize);
        if rows != n {
            return Err(StoreError::corrupt(
                &paths.csr(),
                format!("byte 16: {rows} rows, manifest says {n} vertices"),
            ));
        }
        let (off, _) = section_offsets(&[8 * (rows + 1), 4 * nnz, 8 * nnz]);
        let offsets = [off[0], off[1], off[2]];
        csr.section::<u64>(offsets[0], rows + 1)?;
        csr.section::<u32>(offsets[1], nnz)?;
        csr.section::<f64>(offsets[2], nnz)?;

        let geom = MappedFile::open(&paths.geom())?;
        let gh = geom.header(MAGIC_GEOM)?;
        if gh.params[0] as usize != n {
            return Err(StoreError::corrupt(
                &paths.geom(),
                "byte 16: vertex count differs from the manifest",
            ));
        }
        let (goff, _) = section_offsets(&[8 * n, 8 * n]);
        geom.section::<f64>(goff[1], n)?;

        let values = ValuesFile::open(&paths.values())?;
        if values.rows != n || values.width != manifest.field.width() {
            return Err(StoreError::corrupt(
                &paths.values(),
                "byte 16: shape differs from the manifest",
            ));
        }
        let positions = match manifest.field {
            Field::Xyz => None,
            Field::Scalar(_) | Field::Residual(_) => Some(ValuesFile::open(&paths.positions())?),
        };
        let reference = match manifest.field {
            Field::Residual(_) => Some(open_reference(&paths.reference(), n)?),
            _ => None,
        };

        let order = MappedFile::open(&paths.order())?;
        order.header(MAGIC_ORDER)?;
        let (ooff, _) = section_offsets(&[4 * n, 4 * n]);
        order.section::<u32>(ooff[1], n)?;

        let faces = MappedFile::open(&paths.faces())?;
        let fh = faces.header(MAGIC_FACES)?;
        let faces_triangles = fh.flags == 1;
        let (face_count, corner_count) = (fh.params[0] as usize, fh.params[1] as usize);
        let s = Store {
            paths,
            manifest,
            csr,
            csr_rows: rows,
            csr_nnz: nnz,
            csr_checked: std::sync::OnceLock::new(),
            offsets,
            geom,
            values,
            positions,
            reference,
            order,
            faces,
            faces_triangles,
            face_count,
            corner_count,
        };
        s.try_faces()?;
        Ok(s)
    }

    pub fn vertex_count(&self) -> usize {
        self.csr_rows
    }

    pub fn width(&self) -> usize {
        self.manifest.field.width()
    }

    /// The operator, its invariants checked on the first call (a pass over
    /// `csr.mb`'s offsets and columns; the header checks on open do not read
    /// them).
    pub fn csr(&self) -> Result<CsrParts<'_>, StoreError> {
        let (row_ptr, cols, weights) = (
            self.csr
                .section(self.offsets[0], self.csr_rows + 1)
                .expect("checked on open"),
            self.csr
                .section(self.offsets[1], self.csr_nnz)
                .expect("checked on open"),
            self.csr
                .section(self.offsets[2], self.csr_nnz)
                .expect("checked on open"),
        );
        let checked = self
            .csr_checked
            .get_or_init(|| CsrParts::new(row_ptr, cols, weights).map(|_| ()));
        match checked {
            Ok(()) => Ok(CsrParts {
                row_ptr,
                cols,
                weights,
            }),
            Err(msg) => Err(StoreError::corrupt(&self.paths.csr(), msg.clone())),
        }
    }

    pub fn advise_sequential(&self) {
        self.csr.advise_sequential();
        self.values.advise_sequential();
    }

    /// Vertex areas of the input geometry (store order).
    pub fn vertex_area(&self) -> &[f64] {
        let n = self.csr_rows;
        let (off, _) = section_offsets(&[8 * n, 8 * n]);
        self.geom.section(off[0], n).expect("checked on open")
    }

    /// Row sums of the clamped cotangent weights (cot α + cot β summed over
    /// the row, before normalisation); 0 where the row has none.
    pub fn cot_row_sum(&self) -> &[f64] {
        let n = self.csr_rows;
        let (off, _) = section_offsets(&[8 * n, 8 * n]);
        self.geom.section(off[1], n).expect("checked on open")
    }

    /// Positions of the input, store order, relative to `manifest.origin`.
    pub fn positions(&self) -> &[f64] {
        match &self.positions {
            Some(p) => p.values(),
            None => self.values.values(),
        }
    }

    /// Foot points on the reference surface (n × 3, store order, relative to
    /// `manifest.origin`) and the unit normals there (n × 3), for residual
    /// stores.
    pub fn reference(&self) -> Option<(&[f64], &[f64])> {
        self.reference
            .as_ref()
            .map(|r| (r.section::<f64>(0), r.section::<f64>(1)))
    }

    /// `store_to_input[s]` is the input vertex number of store vertex `s`.
    pub fn store_to_input(&self) -> &[u32] {
        let n = self.csr_rows;
        let (off, _) = section_offsets(&[4 * n, 4 * n]);
        self.order.section(off[0], n).expect("checked on open")
    }

    pub fn input_to_store(&self) -> &[u32] {
        let n = self.csr_rows;
        let (off, _) = section_offsets(&[4 * n, 4 * n]);
        self.order.section(off[1], n).expect("checked on open")
    }

    fn try_faces(&self) -> Result<FaceView<'_>, StoreError> {
        if self.faces_triangles {
            let (off, _) = section_offsets(&[4 * self.corner_count]);
            Ok(FaceView::Triangles(
                self.faces.section(off[0], self.corner_count)?,
            ))
        } else {
            let (off, _) = section_offsets(&[8 * (self.face_count + 1), 4 * self.corner_count]);
            Ok(FaceView::Polygons {
                offsets: self.faces.section(off[0], self.face_count + 1)?,
                indices: self.faces.section(off[1], self.corner_count)?,
            })
        }
    }

    /// The input's faces, in input vertex numbering.
    pub fn faces(&self) -> FaceView<'_> {
        self.try_faces().expect("checked on open")
    }

    /// Size in bytes of every file of the store, by name.
    pub fn file_sizes(&self) -> Vec<(String, u64)> {
        let mut out = Vec::new();
        collect_sizes(&self.paths.root, &self.paths.root, &mut out);
        out.sort();
        out
    }
}

fn collect_sizes(root: &Path, dir: &Path, out: &mut Vec<(String, u64)>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            collect_sizes(root, &p, out);
        } else if let Ok(md) = e.metadata() {
            let name = p
                .strip_prefix(root)
                .unwrap_or(&p)
                .to_string_lossy()
                .into_owned();
            out.push((name, md.len()));
        }
    }
}

// ---- Streaming writers: import of meshes larger than memory -----------------
//
// Each writes exactly the bytes of the in-memory writer above (`write_csr`,
// `write_faces`, `write_sections`), without holding the arrays: front to back
// through a buffer, or through a map of the file at its final size.

/// A path removed on drop unless kept.
struct TempPath {
    path: PathBuf,
    keep: bool,
}

impl TempPath {
    fn new(path: PathBuf) -> TempPath {
        TempPath { path, keep: false }
    }
}

impl Drop for TempPath {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

fn create_rw(path: &Path) -> Result<std::fs::File, StoreError> {
    std::fs::File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)
        .map_err(|e| StoreError::io(path, e))
}

const WRITE_BUF: usize = 1 << 20;
const ZEROS: [u8; 64] = [0; 64];

/// Writes a store file whose section lengths (bytes) are known up front,
/// front to back: the bytes of [`write_sections`] without holding them.
pub struct SectionWriter {
    file: AtomicFile,
    w: std::io::BufWriter<std::fs::File>,
    offsets: Vec<usize>,
    lengths: Vec<usize>,
    section: usize,
    at: usize,
}

impl SectionWriter {
    pub fn create(
        dest: &Path,
        header: Header,
        lengths: &[usize],
    ) -> Result<SectionWriter, StoreError> {
        use std::io::Write;
        let file = AtomicFile::create(dest)?;
        let tmp = file.tmp_path().to_path_buf();
        let clone = file.file.try_clone().map_err(|e| StoreError::io(&tmp, e))?;
        let mut w = std::io::BufWriter::with_capacity(WRITE_BUF, clone);
        w.write_all(&header.encode())
            .map_err(|e| StoreError::io(&tmp, e))?;
        let (offsets, _) = section_offsets(lengths);
        Ok(SectionWriter {
            file,
            w,
            offsets,
            lengths: lengths.to_vec(),
            section: 0,
            at: HEADER_LEN,
        })
    }

    fn io(&self, e: std::io::Error) -> StoreError {
        StoreError::io(self.file.tmp_path(), e)
    }

    /// Zero bytes up to the start of section `s`.
    fn pad_to(&mut self, s: usize) -> Result<(), StoreError> {
        use std::io::Write;
        while self.at < self.offsets[s] {
            let k = (self.offsets[s] - self.at).min(ZEROS.len());
            self.w.write_all(&ZEROS[..k]).map_err(|e| self.io(e))?;
            self.at += k;
        }
        Ok(())
    }

    /// Appends to the sections in order, moving to the next one when the
    /// current one is full.
    pub fn write(&mut self, mut bytes: &[u8]) -> Result<(), StoreError> {
        use std::io::Write;
        while !bytes.is_empty() {
            let Some(&end) = self.lengths.get(self.section) else {
                let msg = "internal error: more bytes than the sections hold";
                return Err(StoreError::corrupt(self.file.tmp_path(), msg));
            };
            let end = self.offsets[self.section] + end;
            self.pad_to(self.section)?;
            let room = end - self.at;
            if room == 0 {
                self.section += 1;
                continue;
            }
            let k = room.min(bytes.len());
            self.w.write_all(&bytes[..k]).map_err(|e| self.io(e))?;
            self.at += k;
            bytes = &bytes[k..];
        }
        Ok(())
    }

    pub fn write_pod<T: bytemuck::Pod>(&mut self, values: &[T]) -> Result<(), StoreError> {
        self.write(bytemuck::cast_slice(values))
    }

    /// Checks every section is complete, syncs and renames into place.
    pub fn commit(mut self) -> Result<(), StoreError> {
        use std::io::Write;
        for s in self.section..self.lengths.len() {
            self.pad_to(s)?;
            if self.at != self.offsets[s] + self.lengths[s] {
                let msg = format!("internal error: section {s} incomplete");
                return Err(StoreError::corrupt(self.file.tmp_path(), msg));
            }
        }
        self.w.flush().map_err(|e| self.io(e))?;
        drop(self.w);
        self.file.commit()
    }
}

/// Writes `values.mb`-style files (`MBVALS`) of `rows` × `width` front to back.
pub fn values_writer(
    path: &Path,
    rows: usize,
    width: usize,
    level: u32,
) -> Result<SectionWriter, StoreError> {
    let h = Header::new(
        MAGIC_VALUES,
        0,
        [rows as u64, width as u64, level as u64, 0, 0],
    );
    SectionWriter::create(path, h, &[8 * rows * width])
}

/// A store file created at its final size and mapped for writing in any
/// order (scatters such as vertex areas and the inverse permutation);
/// synced and renamed into place by [`MappedSections::commit`].
pub struct MappedSections {
    map: MappedMut,
    tmp: TempPath,
    dest: PathBuf,
    offsets: Vec<usize>,
    lengths: Vec<usize>,
}

impl MappedSections {
    pub fn create(
        dest: &Path,
        header: Header,
        lengths: &[usize],
    ) -> Result<MappedSections, StoreError> {
        let (offsets, end) = section_offsets(lengths);
        let tmp = TempPath::new(temp_name(dest, "tmp"));
        let _ = std::fs::remove_file(&tmp.path);
        let mut map = MappedMut::create(&tmp.path, end)?;
        map.bytes_mut()[..HEADER_LEN].copy_from_slice(&header.encode());
        Ok(MappedSections {
            map,
            tmp,
            dest: dest.to_path_buf(),
            offsets,
            lengths: lengths.to_vec(),
        })
    }

    /// Every section as a mutable slice of `T` (all sections of one type).
    pub fn sections_mut<T: bytemuck::Pod>(&mut self) -> Vec<&mut [T]> {
        let mut rest: &mut [u8] = &mut self.map.bytes_mut()[HEADER_LEN..];
        let mut at = HEADER_LEN;
        let mut out = Vec::with_capacity(self.offsets.len());
        for (&off, &len) in self.offsets.iter().zip(&self.lengths) {
            let (_, tail) = std::mem::take(&mut rest).split_at_mut(off - at);
            let (section, tail) = tail.split_at_mut(len);
            out.push(bytemuck::cast_slice_mut(section));
            rest = tail;
            at = off + len;
        }
        out
    }

    /// Every section as a slice of `T`.
    pub fn sections<T: bytemuck::Pod>(&self) -> Vec<&[T]> {
        self.offsets
            .iter()
            .zip(&self.lengths)
            .map(|(&off, &len)| bytemuck::cast_slice(&self.map.bytes()[off..off + len]))
            .collect()
    }

    /// Replaces the header (for counts known only once the sections are
    /// filled).
    pub fn set_header(&mut self, header: Header) {
        self.map.bytes_mut()[..HEADER_LEN].copy_from_slice(&header.encode());
    }

    /// Renames the file into place without making it durable, for files
    /// whose readers check them (a torn one after a power loss is refused,
    /// not read).
    pub fn commit_unsynced(mut self) -> Result<(), StoreError> {
        drop(self.map);
        std::fs::rename(&self.tmp.path, &self.dest).map_err(|e| StoreError::io(&self.dest, e))?;
        self.tmp.keep = true;
        Ok(())
    }

    /// Syncs the file, renames it into place and syncs the directory.
    pub fn commit(self) -> Result<(), StoreError> {
        self.map.sync()?;
        let dest = self.dest.clone();
        self.commit_unsynced()?;
        sync_dir(&dest);
        Ok(())
    }
}

/// `geom.mb` mapped for writing: sections `vertex_area`, `cot_row_sum`.
pub fn geom_mapped(path: &Path, n: usize) -> Result<MappedSections, StoreError> {
    let h = Header::new(MAGIC_GEOM, 0, [n as u64, 0, 0, 0, 0]);
    MappedSections::create(path, h, &[8 * n, 8 * n])
}

/// `order.mb` mapped for writing: sections `store_to_input`, `input_to_store`.
pub fn order_mapped(path: &Path, n: usize) -> Result<MappedSections, StoreError> {
    let h = Header::new(MAGIC_ORDER, 0, [n as u64, 0, 0, 0, 0]);
    MappedSections::create(path, h, &[4 * n, 4 * n])
}

/// A finished store file opened read-only, its sections located by their
/// lengths (checked against the file size).
pub struct SectionsFile {
    map: MappedFile,
    offsets: Vec<usize>,
    lengths: Vec<usize>,
}

impl SectionsFile {
    pub fn open(
        path: &Path,
        magic: [u8; 8],
        lengths: &[usize],
    ) -> Result<SectionsFile, StoreError> {
        let map = MappedFile::open(path)?;
        map.header(magic)?;
        let (offsets, end) = section_offsets(lengths);
        if map.bytes().len() < end {
            return Err(StoreError::corrupt(
                path,
                format!(
                    "file is {} bytes, its sections need {end}",
                    map.bytes().len()
                ),
            ));
        }
        Ok(SectionsFile {
            map,
            offsets,
            lengths: lengths.to_vec(),
        })
    }

    pub fn section<T: bytemuck::Pod>(&self, i: usize) -> &[T] {
        let size = std::mem::size_of::<T>();
        self.map
            .section(self.offsets[i], self.lengths[i] / size)
            .expect("checked on open")
    }

    pub fn advise_sequential(&self) {
        self.map.advise_sequential();
    }
}

/// `reference.mb` mapped for writing: sections `foot`, `normal` (n × 3 f64 each).
pub fn reference_mapped(path: &Path, n: usize) -> Result<MappedSections, StoreError> {
    let h = Header::new(MAGIC_REFERENCE, 0, [n as u64, 3, 0, 0, 0]);
    MappedSections::create(path, h, &[24 * n, 24 * n])
}

/// A values file (`MBVALS`, level 0) mapped for writing in any order.
pub fn values_mapped(path: &Path, rows: usize, width: usize) -> Result<MappedSections, StoreError> {
    let h = Header::new(MAGIC_VALUES, 0, [rows as u64, width as u64, 0, 0, 0]);
    MappedSections::create(path, h, &[8 * rows * width])
}

/// `reference.mb` opened for reading, its vertex count checked.
pub fn open_reference(path: &Path, n: usize) -> Result<SectionsFile, StoreError> {
    let f = SectionsFile::open(path, MAGIC_REFERENCE, &[24 * n, 24 * n])?;
    let h = f.map.header(MAGIC_REFERENCE)?;
    if h.params[0] as usize != n || h.params[1] != 3 {
        return Err(StoreError::corrupt(
            path,
            format!(
                "byte 16: {} rows of width {}, the store has {n} vertices of width 3",
                h.params[0], h.params[1]
            ),
        ));
    }
    Ok(f)
}

/// `order.mb` opened while a store is being built.
pub fn open_order(path: &Path, n: usize) -> Result<SectionsFile, StoreError> {
    SectionsFile::open(path, MAGIC_ORDER, &[4 * n, 4 * n])
}

/// `rim.mb` mapped for writing: one section, `distance` f64 × n. The
/// counts go into the header with [`MappedSections::set_header`] once known.
pub fn rim_mapped(path: &Path, n: usize) -> Result<MappedSections, StoreError> {
    MappedSections::create(path, rim_header(n, 0, 0, f64::INFINITY), &[8 * n])
}

/// The header of `rim.mb`: n, rim vertices, vertices at `+inf`, and the
/// reach below which distances are exact (0 for `+inf`: the whole march,
/// as in files written before the reach existed).
pub fn rim_header(n: usize, rim_vertices: u64, unreachable: u64, reach: f64) -> Header {
    let reach = if reach.is_finite() {
        reach.to_bits()
    } else {
        0
    };
    Header::new(
        MAGIC_RIM,
        0,
        [n as u64, rim_vertices, unreachable, reach, 0],
    )
}

/// `rim.mb`: every vertex's distance along the surface to the nearest rim
/// vertex (store order, mesh units, `+inf` where no rim is reachable or
/// where the distance is not below `reach`).
pub struct RimFile {
    file: SectionsFile,
    /// Vertices on the rim (distance 0).
    pub rim_vertices: u64,
    /// Vertices at `+inf`.
    pub unreachable: u64,
    /// Distances below this are exact; `+inf` if all are.
    pub reach: f64,
}

impl RimFile {
    /// Opens `path` for a store of `n` vertices; a file of another vertex
    /// count is an error naming it.
    pub fn open(path: &Path, n: usize) -> Result<RimFile, StoreError> {
        let h = MappedFile::open(path)?.header(MAGIC_RIM)?;
        if h.params[0] != n as u64 {
            return Err(StoreError::corrupt(
                path,
                format!("byte 16: {} vertices, the store has {n}", h.params[0]),
            ));
        }
        let reach = match h.params[3] {
            0 => f64::INFINITY,
            bits => f64::from_bits(bits),
        };
        if reach.is_nan() || reach <= 0.0 {
            return Err(StoreError::corrupt(
                path,
                format!("byte 40: reach {reach} is not a positive distance"),
            ));
        }
        Ok(RimFile {
            file: SectionsFile::open(path, MAGIC_RIM, &[8 * n])?,
            rim_vertices: h.params[1],
            unreachable: h.params[2],
            reach,
        })
    }

    pub fn distances(&self) -> &[f64] {
        self.file.section(0)
    }
}

/// `faces.mb` opened while a store is being built (or any time).
pub struct FacesFile {
    file: SectionsFile,
    triangles: bool,
}

impl FacesFile {
    pub fn open(path: &Path) -> Result<FacesFile, StoreError> {
        let map = MappedFile::open(path)?;
        let h = map.header(MAGIC_FACES)?;
        let (faces, corners) = (h.params[0] as usize, h.params[1] as usize);
        let triangles = h.flags == 1;
        let lengths = if triangles {
            vec![4 * corners]
        } else {
            vec![8 * (faces + 1), 4 * corners]
        };
        drop(map);
        Ok(FacesFile {
            file: SectionsFile::open(path, MAGIC_FACES, &lengths)?,
            triangles,
        })
    }

    pub fn view(&self) -> FaceView<'_> {
        if self.triangles {
            FaceView::Triangles(self.file.section(0))
        } else {
            FaceView::Polygons {
                offsets: self.file.section(0),
                indices: self.file.section(1),
            }
        }
    }

    pub fn advise_sequential(&self) {
        self.file.advise_sequential();
    }
}

/// Writes `faces.mb` face by face, front to back: the bytes of
/// [`write_faces`] of the same faces. Corners go straight to their place in
/// the file; face offsets (kept only once a face is not a triangle) go to a
/// side file in `scratch`, and a polygon file is assembled at the end.
pub struct FacesWriter {
    dest: PathBuf,
    tmp: TempPath,
    corners: std::io::BufWriter<std::fs::File>,
    offsets: Option<(TempPath, std::io::BufWriter<std::fs::File>)>,
    scratch: PathBuf,
    faces: u64,
    corner_count: u64,
}

impl FacesWriter {
    pub fn create(dest: &Path, scratch: &Path) -> Result<FacesWriter, StoreError> {
        use std::io::{Seek, SeekFrom};
        let tmp = TempPath::new(temp_name(dest, "tmp"));
        let mut file = create_rw(&tmp.path)?;
        file.seek(SeekFrom::Start(HEADER_LEN as u64))
            .map_err(|e| StoreError::io(&tmp.path, e))?;
        Ok(FacesWriter {
            dest: dest.to_path_buf(),
            corners: std::io::BufWriter::with_capacity(WRITE_BUF, file),
            tmp,
            offsets: None,
            scratch: scratch.to_path_buf(),
            faces: 0,
            corner_count: 0,
        })
    }

    pub fn face_count(&self) -> u64 {
        self.faces
    }

    pub fn corner_count(&self) -> u64 {
        self.corner_count
    }

    /// Appends faces: face `k` has corners `indices[offsets[k]..offsets[k + 1]]`.
    pub fn push(&mut self, offsets: &[u64], indices: &[u32]) -> Result<(), StoreError> {
        use std::io::Write;
        let io = |p: &Path, e| StoreError::io(p, e);
        if self.offsets.is_none() && offsets.windows(2).any(|w| w[1] - w[0] != 3) {
            // The first polygon: offsets from here on, the triangles' so far.
            let side = TempPath::new(
                self.scratch
                    .join(format!("face-offsets-{}", std::process::id())),
            );
            let file = create_rw(&side.path)?;
            let mut w = std::io::BufWriter::with_capacity(WRITE_BUF, file);
            for f in 0..=self.faces {
                w.write_all(&(3 * f).to_le_bytes())
                    .map_err(|e| io(&side.path, e))?;
            }
            self.offsets = Some((side, w));
        }
        if let Some((side, w)) = &mut self.offsets {
            for o in &offsets[1..] {
                w.write_all(&(self.corner_count + o).to_le_bytes())
                    .map_err(|e| io(&side.path, e))?;
            }
        }
        self.corners
            .write_all(bytemuck::cast_slice(indices))
            .map_err(|e| io(&self.tmp.path, e))?;
        self.faces += (offsets.len() - 1) as u64;
        self.corner_count += indices.len() as u64;
        Ok(())
    }

    /// Writes the header (and for polygons assembles the file), syncs and
    /// renames into place.
    pub fn commit(self) -> Result<(), StoreError> {
        use std::io::{Seek, SeekFrom, Write};
        let FacesWriter {
            dest,
            tmp,
            corners,
            offsets,
            faces,
            corner_count,
            ..
        } = self;
        let io = |p: &Path, e| StoreError::io(p, e);
        let mut file = corners
            .into_inner()
            .map_err(|e| io(&tmp.path, e.into_error()))?;
        let flags = if offsets.is_none() { 1 } else { 0 };
        let header = Header::new(MAGIC_FACES, flags, [faces, corner_count, 0, 0, 0]);
        let mut done = match offsets {
            None => {
                file.seek(SeekFrom::Start(0))
                    .map_err(|e| io(&tmp.path, e))?;
                file.write_all(&header.encode())
                    .map_err(|e| io(&tmp.path, e))?;
                file.sync_data().map_err(|e| io(&tmp.path, e))?;
                tmp
            }
            Some((side, w)) => {
                let mut side_file = w.into_inner().map_err(|e| io(&side.path, e.into_error()))?;
                let poly = TempPath::new(temp_name(&dest, "poly"));
                let mut out = create_rw(&poly.path)?;
                let (off, _) =
                    section_offsets(&[8 * (faces as usize + 1), 4 * corner_count as usize]);
                out.write_all(&header.encode())
                    .map_err(|e| io(&poly.path, e))?;
                side_file
                    .seek(SeekFrom::Start(0))
                    .map_err(|e| io(&side.path, e))?;
                std::io::copy(&mut side_file, &mut out).map_err(|e| io(&poly.path, e))?;
                let at = HEADER_LEN + 8 * (faces as usize + 1);
                out.write_all(&vec![0u8; off[1] - at])
                    .map_err(|e| io(&poly.path, e))?;
                file.seek(SeekFrom::Start(HEADER_LEN as u64))
                    .map_err(|e| io(&tmp.path, e))?;
                std::io::copy(&mut file, &mut out).map_err(|e| io(&poly.path, e))?;
                out.sync_data().map_err(|e| io(&poly.path, e))?;
                drop((side, tmp));
                poly
            }
        };
        std::fs::rename(&done.path, &dest).map_err(|e| io(&dest, e))?;
        done.keep = true;
        sync_dir(&dest);
        Ok(())
    }
}

/// Writes `csr.mb` row by row: `row_ptr` goes straight to its place in the
/// file; columns and weights, whose place depends on the number of nonzeros,
/// are held in memory or in side files in a scratch directory until the end,
/// then written (copied in the kernel) behind it.
pub struct CsrWriter {
    file: AtomicFile,
    row_ptr: std::io::BufWriter<std::fs::File>,
    side: CsrSide,
    rows: usize,
    rows_done: usize,
    nnz: u64,
}

/// Where [`CsrWriter`] keeps columns and weights until the end.
enum CsrSide {
    Memory(Vec<u32>, Vec<f64>),
    Files([(TempPath, std::io::BufWriter<std::fs::File>); 2]),
}

impl CsrWriter {
    /// `scratch`: the directory for the side files; `None` holds columns
    /// and weights in memory (12 bytes per nonzero), reserving room for
    /// `most` nonzeros (address space only: pages are used as written).
    pub fn create(
        dest: &Path,
        rows: usize,
        scratch: Option<&Path>,
        most: usize,
    ) -> Result<CsrWriter, StoreError> {
        use std::io::{Seek, SeekFrom, Write};
        let file = AtomicFile::create(dest)?;
        let tmp = file.tmp_path().to_path_buf();
        let mut clone = file.file.try_clone().map_err(|e| StoreError::io(&tmp, e))?;
        clone
            .seek(SeekFrom::Start(HEADER_LEN as u64))
            .map_err(|e| StoreError::io(&tmp, e))?;
        let mut row_ptr = std::io::BufWriter::with_capacity(WRITE_BUF, clone);
        row_ptr
            .write_all(&0u64.to_le_bytes())
            .map_err(|e| StoreError::io(&tmp, e))?;
        let side = match scratch {
            None => CsrSide::Memory(Vec::with_capacity(most), Vec::with_capacity(most)),
            Some(dir) => {
                let side = |name: &str| -> Result<_, StoreError> {
                    let t = TempPath::new(dir.join(format!("csr-{name}-{}", std::process::id())));
                    let f = create_rw(&t.path)?;
                    Ok((t, std::io::BufWriter::with_capacity(WRITE_BUF, f)))
                };
                CsrSide::Files([side("cols")?, side("weights")?])
            }
        };
        Ok(CsrWriter {
            file,
            row_ptr,
            side,
            rows,
            rows_done: 0,
            nnz: 0,
        })
    }

    /// Appends the next row.
    pub fn push_row(&mut self, cols: &[u32], weights: &[f64]) -> Result<(), StoreError> {
        use std::io::Write;
        debug_assert_eq!(cols.len(), weights.len());
        match &mut self.side {
            CsrSide::Memory(c, w) => {
                c.extend_from_slice(cols);
                w.extend_from_slice(weights);
            }
            CsrSide::Files([c, w]) => {
                c.1.write_all(bytemuck::cast_slice(cols))
                    .map_err(|e| StoreError::io(&c.0.path, e))?;
                w.1.write_all(bytemuck::cast_slice(weights))
                    .map_err(|e| StoreError::io(&w.0.path, e))?;
            }
        }
        self.nnz += cols.len() as u64;
        self.rows_done += 1;
        self.row_ptr
            .write_all(&self.nnz.to_le_bytes())
            .map_err(|e| StoreError::io(self.file.tmp_path(), e))?;
        Ok(())
    }

    pub fn nonzeros(&self) -> u64 {
        self.nnz
    }

    /// Assembles the file, syncs and renames it into place; returns nnz.
    pub fn commit(self) -> Result<u64, StoreError> {
        use std::io::{Seek, SeekFrom, Write};
        let CsrWriter {
            file,
            row_ptr,
            side,
            rows,
            rows_done,
            nnz,
        } = self;
        let tmp = file.tmp_path().to_path_buf();
        let io = |p: &Path, e| StoreError::io(p, e);
        if rows_done != rows {
            let msg = format!("internal error: {rows_done} of {rows} rows written");
            return Err(StoreError::corrupt(&tmp, msg));
        }
        let mut out = row_ptr.into_inner().map_err(|e| io(&tmp, e.into_error()))?;
        let n = nnz as usize;
        let (off, _) = section_offsets(&[8 * (rows + 1), 4 * n, 8 * n]);
        let pad = |out: &mut std::fs::File, from: usize, to: usize| {
            out.write_all(&vec![0u8; to - from])
                .map_err(|e| io(&tmp, e))
        };
        let at = HEADER_LEN + 8 * (rows + 1);
        match side {
            CsrSide::Memory(c, w) => {
                let mut bw = std::io::BufWriter::with_capacity(WRITE_BUF, &mut out);
                bw.write_all(&vec![0u8; off[1] - at])
                    .and_then(|_| bw.write_all(bytemuck::cast_slice(&c)))
                    .and_then(|_| bw.write_all(&vec![0u8; off[2] - off[1] - 4 * n]))
                    .and_then(|_| bw.write_all(bytemuck::cast_slice(&w)))
                    .and_then(|_| bw.flush())
                    .map_err(|e| io(&tmp, e))?;
            }
            CsrSide::Files(files) => {
                let mut at = at;
                for ((side, w), (k, size)) in files.into_iter().zip([(1, 4), (2, 8)]) {
                    let mut f = w.into_inner().map_err(|e| io(&side.path, e.into_error()))?;
                    pad(&mut out, at, off[k])?;
                    f.seek(SeekFrom::Start(0)).map_err(|e| io(&side.path, e))?;
                    let copied = std::io::copy(&mut f, &mut out).map_err(|e| io(&tmp, e))?;
                    if copied != (size * n) as u64 {
                        let msg = format!("internal error: side file of {copied} bytes");
                        return Err(StoreError::corrupt(&side.path, msg));
                    }
                    at = off[k] + size * n;
                }
            }
        }
        let h = Header::new(MAGIC_CSR, 0, [rows as u64, nnz, 0, 0, 0]);
        out.seek(SeekFrom::Start(0)).map_err(|e| io(&tmp, e))?;
        out.write_all(&h.encode()).map_err(|e| io(&tmp, e))?;
        drop(out);
        file.commit()?;
        Ok(nnz)
    }
}

#[cfg(test)]
mod streaming_writer_tests {
    use super::*;
    use crate::mesh::FaceBuf;

    fn faces_of(lists: &[&[u32]]) -> FaceBuf {
        let mut f = FaceBuf::new();
        for l in lists {
            f.push(l);
        }
        f
    }

    #[test]
    fn streaming_writers_write_the_in_memory_writers_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        // CSR, including empty rows and no nonzeros at all.
        for (row_ptr, cols, weights) in [
            (vec![0u64, 2, 2, 3], vec![1u32, 2, 0], vec![0.5, 0.5, 1.0]),
            (vec![0, 0, 0], vec![], vec![]),
        ] {
            write_csr(
                &d.join("a.mb"),
                &CsrParts {
                    row_ptr: &row_ptr,
                    cols: &cols,
                    weights: &weights,
                },
            )
            .unwrap();
            let rows = row_ptr.len() - 1;
            for side in [Some(d), None] {
                let mut w = CsrWriter::create(&d.join("b.mb"), rows, side, 0).unwrap();
                for r in 0..rows {
                    let (s, e) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
                    w.push_row(&cols[s..e], &weights[s..e]).unwrap();
                }
                assert_eq!(w.commit().unwrap(), cols.len() as u64);
                assert_eq!(
                    std::fs::read(d.join("a.mb")).unwrap(),
                    std::fs::read(d.join("b.mb")).unwrap()
                );
            }
        }
        // Faces: triangles only, and polygons appearing after triangles.
        for lists in [
            vec![&[0u32, 1, 2][..], &[2, 1, 3]],
            vec![&[0, 1, 2][..], &[2, 1, 3], &[0, 3, 4, 5], &[1, 2, 3]],
        ] {
            let f = faces_of(&lists);
            write_faces(&d.join("fa.mb"), f.view()).unwrap();
            let mut w = FacesWriter::create(&d.join("fb.mb"), d).unwrap();
            for l in &lists {
                w.push(&[0, l.len() as u64], l).unwrap();
            }
            w.commit().unwrap();
            assert_eq!(
                std::fs::read(d.join("fa.mb")).unwrap(),
                std::fs::read(d.join("fb.mb")).unwrap()
            );
            let back = FacesFile::open(&d.join("fb.mb")).unwrap();
            let v = back.view();
            assert_eq!(v.len(), lists.len());
            for (k, l) in lists.iter().enumerate() {
                assert_eq!(v.face(k), *l);
            }
        }
        // Values, geometry and order, front to back and mapped.
        let vals = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        write_values(&d.join("va.mb"), 3, 0, &vals).unwrap();
        let mut w = values_writer(&d.join("vb.mb"), 2, 3, 0).unwrap();
        w.write_pod(&vals[..1]).unwrap();
        w.write_pod(&vals[1..]).unwrap();
        w.commit().unwrap();
        assert_eq!(
            std::fs::read(d.join("va.mb")).unwrap(),
            std::fs::read(d.join("vb.mb")).unwrap()
        );
        let short = values_writer(&d.join("vc.mb"), 2, 3, 0).unwrap();
        assert!(short.commit().is_err());
        assert!(!d.join("vc.mb").exists());
        write_geom(&d.join("ga.mb"), &[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]).unwrap();
        let mut g = geom_mapped(&d.join("gb.mb"), 3).unwrap();
        {
            let [a, s]: [&mut [f64]; 2] = g.sections_mut::<f64>().try_into().unwrap();
            a.copy_from_slice(&[1.0, 2.0, 3.0]);
            s.copy_from_slice(&[4.0, 5.0, 6.0]);
        }
        g.commit().unwrap();
        assert_eq!(
            std::fs::read(d.join("ga.mb")).unwrap(),
            std::fs::read(d.join("gb.mb")).unwrap()
        );
        write_order(&d.join("oa.mb"), &[2, 0, 1], &[1, 2, 0]).unwrap();
        let mut o = order_mapped(&d.join("ob.mb"), 3).unwrap();
        {
            let [s2i, i2s]: [&mut [u32]; 2] = o.sections_mut::<u32>().try_into().unwrap();
            s2i.copy_from_slice(&[2, 0, 1]);
            i2s.copy_from_slice(&[1, 2, 0]);
        }
        o.commit().unwrap();
        assert_eq!(
            std::fs::read(d.join("oa.mb")).unwrap(),
            std::fs::read(d.join("ob.mb")).unwrap()
        );
        assert_eq!(
            open_order(&d.join("ob.mb"), 3).unwrap().section::<u32>(1),
            &[1, 2, 0]
        );
        // Nothing temporary is left.
        let left: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
            .collect();
        assert!(left.is_empty(), "{left:?}");
    }
}
