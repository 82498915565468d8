//! `csr.mb`: the relaxation operator as compressed sparse rows, the checked
//! view the kernels index without bounds checks, and its streaming writer.

use std::path::Path;
use std::sync::OnceLock;

use rayon::prelude::*;

use super::StoreError;
use super::header::{AtomicFile, HEADER_LEN, Header, MAGIC_CSR};
use super::mapped::section_offsets;
#[cfg(test)]
use super::sections::write_sections;
use super::sections::{TempPath, WRITE_BUF, create_rw};

/// The relaxation operator: row `i` has entries `cols[row_ptr[i]..row_ptr[i+1]]`
/// with weights summing to 1 (or no entries: the value is kept).
///
/// Only [`CsrParts::new`] makes one (or reuses its verdict on the same
/// slices, `CsrParts::new_once`), and it checks that `row_ptr` starts at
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
        // element-wise find_first costs 40× more.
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

    /// [`CsrParts::new`] run once per `checked`, which must only ever see
    /// these same slices (a store's mapped `csr.mb`): later calls return its
    /// verdict without the pass.
    pub(super) fn new_once(
        checked: &OnceLock<Result<(), String>>,
        row_ptr: &'a [u64],
        cols: &'a [u32],
        weights: &'a [f64],
    ) -> Result<Self, String> {
        checked
            .get_or_init(|| CsrParts::new(row_ptr, cols, weights).map(|_| ()))
            .clone()?;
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
