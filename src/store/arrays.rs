//! `geom.mb`, `order.mb` and `reference.mb`: per-vertex arrays in fixed
//! sections, written mapped (import scatters into them) and opened by their
//! lengths.

use std::path::Path;

use super::StoreError;
use super::header::{Header, MAGIC_GEOM, MAGIC_ORDER, MAGIC_REFERENCE};
#[cfg(test)]
use super::sections::write_sections;
use super::sections::{MappedSections, SectionsFile};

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

/// `reference.mb` mapped for writing: sections `foot`, `normal` (n × 3 f64 each).
pub fn reference_mapped(path: &Path, n: usize) -> Result<MappedSections, StoreError> {
    let h = Header::new(MAGIC_REFERENCE, 0, [n as u64, 3, 0, 0, 0]);
    MappedSections::create(path, h, &[24 * n, 24 * n])
}

/// `reference.mb` opened for reading, its vertex count checked.
pub fn open_reference(path: &Path, n: usize) -> Result<SectionsFile, StoreError> {
    let f = SectionsFile::open(path, MAGIC_REFERENCE, &[24 * n, 24 * n])?;
    let h = f.header(MAGIC_REFERENCE)?;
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
