//! `rim.mb`: each vertex's distance along the surface to the rim, up to a
//! reach (computed by `crate::rim`).

use std::path::Path;

use super::StoreError;
use super::header::{Header, MAGIC_RIM};
use super::mapped::MappedFile;
use super::sections::{MappedSections, SectionsFile};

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
