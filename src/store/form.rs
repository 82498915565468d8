//! `levels/form.mb`: the normals and vertex areas of the form surface
//! (rows of nx, ny, nz, area, store order) for the level it was made from,
//! and the same array as a scratch map when `bands` computes it itself.
//!
//! The file is a cache of what `bands` can compute, so it is not made
//! durable: after a power loss it may be torn, which its checksum tells
//! (flags `FORM_CHECKSUMMED`, p2 the level, p3 the CRC-32 of the values).

use std::path::Path;

use super::work::ScratchValues;
use super::{Header, MAGIC_VALUES, MappedSections, StoreError, StorePaths, ValuesFile};

/// Values per vertex: nx, ny, nz, area.
pub const FORM_WIDTH: usize = 4;

/// Flags bit of `levels/form.mb`: p3 holds the CRC-32 of its values.
const FORM_CHECKSUMMED: u32 = super::values::VALUES_CHECKSUMMED;

/// `levels/form.mb` being written under a temporary name.
pub struct FormWriter {
    file: MappedSections,
    rows: usize,
    store: u32,
}

impl FormWriter {
    /// A new form file for `rows` vertices; its values start at zero.
    pub fn create(paths: &StorePaths, rows: usize, store: u32) -> Result<FormWriter, StoreError> {
        let h = Header::new(MAGIC_VALUES, 0, [rows as u64, FORM_WIDTH as u64, 0, 0, 0]);
        let file = MappedSections::create(&paths.form(), h, &[8 * FORM_WIDTH * rows])?;
        Ok(FormWriter { file, rows, store })
    }

    /// The rows to fill (zero on creation).
    pub fn values_mut(&mut self) -> &mut [f64] {
        self.file.sections_mut::<f64>().swap_remove(0)
    }

    /// Records the level and the values' CRC-32 and renames the file into
    /// place, not synced (the checksum catches a torn file).
    pub fn commit(mut self, level: u32, crc: u32) -> Result<(), StoreError> {
        self.file.set_header(
            Header::new(
                MAGIC_VALUES,
                FORM_CHECKSUMMED,
                [
                    self.rows as u64,
                    FORM_WIDTH as u64,
                    level as u64,
                    crc as u64,
                    0,
                ],
            )
            .with_store(self.store),
        );
        self.file.commit_unsynced()
    }
}

/// `levels/form.mb` if it describes level `level` of a store of `rows`
/// vertices. A checksummed file is checked; one of an earlier release
/// (flags 0) was made durable when written and is trusted.
pub fn open_form(paths: &StorePaths, rows: usize, level: u32, store: u32) -> Option<ValuesFile> {
    let f = ValuesFile::open(&paths.form()).ok()?;
    if f.rows != rows || f.width != FORM_WIDTH || f.level != level {
        return None;
    }
    f.check(store).ok()?;
    Some(f)
}

/// A form array of `rows` vertices in a scratch map in `dir` (unlinked at
/// once, so nothing is left behind); its values start at zero.
pub fn form_scratch(dir: &Path, rows: usize) -> Result<ScratchValues, StoreError> {
    let path = dir.join(format!(".form-geometry.tmp-{}", std::process::id()));
    ScratchValues::create(&path, FORM_WIDTH * rows)
}
