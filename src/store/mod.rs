//! The store: a directory of memory-mapped arrays and compressed detail levels.
//! This module is the only one that knows byte layouts on disk (FORMAT.md).

mod direct;
mod frame;
mod header;
pub mod level;
mod mapped;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use header::{
    AtomicFile, FORMAT_VERSION, HEADER_LEN, Header, MAGIC_CSR, MAGIC_FACES, MAGIC_GEOM, MAGIC_META,
    MAGIC_ORDER, MAGIC_VALUES, OLDEST_SUPPORTED_VERSION, align_up, sync_dir, write_atomic,
};
pub use mapped::{MappedFile, MappedMut, section_offsets};

use crate::mesh::FaceView;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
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
    #[error("{}: store is locked by another decompose (pid in the lock file); wait for it to finish", path.display())]
    Locked { path: PathBuf },
}

impl StoreError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        StoreError::Io {
            path: path.into(),
            source,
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
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Field {
    /// The vertex position (3 values).
    Xyz,
    /// A per-vertex scalar property of the input, by name.
    Scalar(String),
}

impl Field {
    pub fn width(&self) -> usize {
        match self {
            Field::Xyz => 3,
            Field::Scalar(_) => 1,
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
    #[default]
    Free,
    /// Boundary vertices keep their value.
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
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Scheme {
    /// `M_k = M_{k-1} + step · (R M_{k-1} − M_{k-1})`; step 1 is eq. (5).
    Relax { step: f64 },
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
    pub fn faces(&self) -> PathBuf {
        self.root.join("faces.mb")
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

pub fn write_decomposition(path: &Path, d: &Decomposition) -> Result<(), StoreError> {
    write_atomic(path, &encode_meta(META_DECOMPOSITION, d))
}

pub fn read_decomposition(path: &Path) -> Result<Decomposition, StoreError> {
    decode_meta(path, META_DECOMPOSITION)
}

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
pub struct CsrParts<'a> {
    pub row_ptr: &'a [u64],
    pub cols: &'a [u32],
    pub weights: &'a [f64],
}

pub fn write_csr(path: &Path, csr: &CsrParts<'_>) -> Result<(), StoreError> {
    let rows = csr.row_ptr.len() - 1;
    let h = Header::new(MAGIC_CSR, 0, [rows as u64, csr.cols.len() as u64, 0, 0, 0]);
    write_sections(
        path,
        h,
        &[
            bytemuck::cast_slice(csr.row_ptr),
            bytemuck::cast_slice(csr.cols),
            bytemuck::cast_slice(csr.weights),
        ],
    )
}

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
    order: MappedFile,
    faces: MappedFile,
    faces_triangles: bool,
    face_count: usize,
    corner_count: usize,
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
            Field::Scalar(_) => Some(ValuesFile::open(&paths.positions())?),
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
            offsets,
            geom,
            values,
            positions,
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

    pub fn csr(&self) -> CsrParts<'_> {
        CsrParts {
            row_ptr: self
                .csr
                .section(self.offsets[0], self.csr_rows + 1)
                .expect("checked on open"),
            cols: self
                .csr
                .section(self.offsets[1], self.csr_nnz)
                .expect("checked on open"),
            weights: self
                .csr
                .section(self.offsets[2], self.csr_nnz)
                .expect("checked on open"),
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

    /// Positions of the input, store order, relative to `manifest.origin`.
    pub fn positions(&self) -> &[f64] {
        match &self.positions {
            Some(p) => p.values(),
            None => self.values.values(),
        }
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
