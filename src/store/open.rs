//! [`Store`]: an imported store opened for reading, its manifest and the
//! maps of its arrays.

use std::path::Path;

use super::StoreError;
use super::arrays::open_reference;
use super::csr::CsrParts;
use super::header::{MAGIC_CSR, MAGIC_FACES, MAGIC_GEOM, MAGIC_ORDER};
use super::integrity;
use super::mapped::{MappedFile, section_offsets};
use super::meta::{Decomposition, Manifest, read_manifest_and_id};
use super::paths::StorePaths;
use super::sections::SectionsFile;
use super::values::ValuesFile;
use crate::mesh::FaceView;
use crate::vocab::Field;

/// An opened store: manifest plus maps of its arrays. Opening checks headers
/// and sizes only; frame checksums are checked as frames are read.
pub struct Store {
    pub paths: StorePaths,
    pub manifest: Manifest,
    /// The store's identity (0 for stores written before it existed): every
    /// file it writes is bound to it.
    pub id: u32,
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
        let (manifest, id) = read_manifest_and_id(&paths.manifest())?;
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
        // Every array must be this store's (a header check: cheap); their
        // bodies are checked by `verify` before a command trusts them.
        for (name, magic) in integrity::SEALED {
            let path = paths.root.join(name);
            if path.exists() {
                let h = MappedFile::open(&path)?.header(magic)?;
                integrity::check_identity(&path, h.store, id)?;
            }
        }
        let s = Store {
            paths,
            manifest,
            id,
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

    /// Checks the bodies of the named store files (of
    /// [`integrity::SEALED`], where present) against their checksums, in
    /// parallel chunks: what a command reads is verified before its result
    /// is trusted.
    pub fn verify(&self, names: &[&str]) -> Result<(), StoreError> {
        for name in names {
            self.verify_file(name)?;
        }
        Ok(())
    }

    /// Checks one sealed store file's identity and body: `None` if the
    /// store has no such file, else whether it carries a body checksum
    /// (files of stores written before they were sealed do not).
    pub fn verify_file(&self, name: &str) -> Result<Option<bool>, StoreError> {
        let path = self.paths.root.join(name);
        if !path.exists() {
            return Ok(None);
        }
        let map = MappedFile::open(&path)?;
        let h = map.header(integrity::magic_for(name))?;
        integrity::check_identity(&path, h.store, self.id)?;
        integrity::check_body(&path, &h, map.bytes())?;
        Ok(Some(h.params[4] & integrity::BODY_CRC != 0))
    }

    /// Detail level `level`'s file in decomposition `decomp` (read once by
    /// the caller, so that every level it opens is of the same layout),
    /// checked to be that file of this store.
    pub fn level_file(
        &self,
        decomp: &Decomposition,
        level: u32,
    ) -> Result<super::level::LevelFile, StoreError> {
        let file = decomp.file_of(level).ok_or_else(|| {
            StoreError::corrupt(
                &self.paths.decomposition(),
                format!(
                    "level {level} is not in the schedule of {} levels",
                    decomp.scheduled_levels().unwrap_or(0)
                ),
            )
        })?;
        self.detail_file(file)
    }

    /// Detail file number `file`, checked to be that file of this store.
    pub fn detail_file(&self, file: u32) -> Result<super::level::LevelFile, StoreError> {
        let path = self.paths.level(file);
        let lf = super::level::LevelFile::open(&path)?;
        if lf.shape.level != file {
            return Err(StoreError::corrupt(
                &path,
                format!(
                    "byte 16: holds level {}, not level {file} (renamed or copied)",
                    lf.shape.level
                ),
            ));
        }
        integrity::check_identity(&path, lf.store, self.id)?;
        Ok(lf)
    }

    /// `levels/decomp.mb`, checked to be this store's.
    pub fn decomposition(&self) -> Result<Decomposition, StoreError> {
        super::meta::read_decomposition(&self.paths.decomposition(), self.id)
    }

    /// `levels/approx.mb` if it is a level of this store, its values checked
    /// against the checksum its header carries. Its `level` is the label in
    /// its header: `Decomposition::level_of_label` says which level it holds.
    pub fn approx(&self) -> Result<Option<ValuesFile>, StoreError> {
        let path = self.paths.approx();
        if !path.exists() {
            return Ok(None);
        }
        let a = ValuesFile::open(&path)?;
        if a.rows != self.vertex_count() || a.width != self.width() {
            return Ok(None);
        }
        a.check(self.id)?;
        Ok(Some(a))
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
        CsrParts::new_once(&self.csr_checked, row_ptr, cols, weights)
            .map_err(|msg| StoreError::corrupt(&self.paths.csr(), msg))
    }

    /// The operator's arrays as mapped (`row_ptr`, columns, weights),
    /// without [`Store::csr`]'s pass over all of them: for a reader of a
    /// few rows, which indexes them with bounds checks.
    pub fn csr_arrays(&self) -> (&[u64], &[u32], &[f64]) {
        let section = |i: usize, len: usize| (self.offsets[i], len);
        let (r, c, w) = (
            section(0, self.csr_rows + 1),
            section(1, self.csr_nnz),
            section(2, self.csr_nnz),
        );
        (
            self.csr.section(r.0, r.1).expect("checked on open"),
            self.csr.section(c.0, c.1).expect("checked on open"),
            self.csr.section(w.0, w.1).expect("checked on open"),
        )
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
