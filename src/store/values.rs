//! Values files (`MBVALS`): `values.mb`, `positions.mb`, `approx.mb`, the
//! work buffers: rows × width f64 at a level, opened mapped, written front
//! to back or mapped.

use std::path::Path;

use super::StoreError;
use super::header::{HEADER_LEN, Header, MAGIC_VALUES};
use super::mapped::MappedFile;
#[cfg(test)]
use super::sections::write_sections;
use super::sections::{MappedSections, SectionWriter};

/// Flags bit of a values file whose p3 is the CRC-32 of its values (work
/// buffers holding a finished level, `approx.mb`, `form.mb`).
pub const VALUES_CHECKSUMMED: u32 = 1;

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
    /// The store the file is bound to (0: none).
    pub store: u32,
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
            store: h.store,
        };
        v.map.section::<f64>(HEADER_LEN, v.rows * v.width)?;
        Ok(v)
    }

    /// Checks that the file is bound to store `id` (if the store has one)
    /// and, where its header carries one (flags bit `VALUES_CHECKSUMMED`:
    /// `approx.mb`, `form.mb`, work buffers), the CRC-32 of its values.
    pub fn check(&self, id: u32) -> Result<(), StoreError> {
        let path = self.map.path();
        super::integrity::check_identity(path, self.store, id)?;
        if self.flags & VALUES_CHECKSUMMED != 0
            && super::integrity::body_crc(bytemuck::cast_slice(self.values())) as u64
                != self.params[3]
        {
            return Err(StoreError::corrupt(
                path,
                format!("bytes {HEADER_LEN}..: values checksum mismatch (the file is damaged)"),
            ));
        }
        Ok(())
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

/// A values file (`MBVALS`, level 0) mapped for writing in any order.
pub fn values_mapped(path: &Path, rows: usize, width: usize) -> Result<MappedSections, StoreError> {
    let h = Header::new(MAGIC_VALUES, 0, [rows as u64, width as u64, 0, 0, 0]);
    MappedSections::create(path, h, &[8 * rows * width])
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
