//! `grid.mb`: the measurement grid of a store imported from a grid of
//! points (X3P): its size, spacing and offsets, and which grid points are
//! vertices, so that bands can be written back on the same grid.
//!
//! Vertex `v` (input numbering) is the `v`-th grid point whose bit is set,
//! counting x fastest, then y; grid points without a bit (invalid in the
//! source, or in no triangle) are no vertex.

use std::path::Path;

use super::StoreError;
use super::header::{Header, MAGIC_GRID};
use super::mapped::{MappedFile, section_offsets};
use super::sections::MappedSections;

/// The lattice of a grid: `size` points along x and y, point `(i, j)` at
/// `offset + (i, j) · increment`, in the store's length unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridLayout {
    pub size: [u64; 2],
    pub increment: [f64; 2],
    pub offset: [f64; 2],
}

impl GridLayout {
    /// Points in the grid.
    pub fn points(&self) -> u64 {
        self.size[0] * self.size[1]
    }

    fn section_lengths(&self) -> [usize; 2] {
        [32, self.points().div_ceil(8) as usize]
    }
}

/// `grid.mb` being written: the layout now, the vertices' bits as import
/// finds them, the vertex count at [`GridWriter::commit`].
pub struct GridWriter {
    file: MappedSections,
    layout: GridLayout,
    vertices: u64,
    /// The bit bytes from `pending_at` on, copied into the map in chunks.
    pending: Vec<u8>,
    pending_at: usize,
}

impl GridWriter {
    pub fn create(path: &Path, layout: GridLayout) -> Result<GridWriter, StoreError> {
        let mut file = MappedSections::create(path, header(&layout, 0), &layout.section_lengths())?;
        let geometry = [
            layout.increment[0],
            layout.increment[1],
            layout.offset[0],
            layout.offset[1],
        ];
        file.sections_mut::<u8>()[0].copy_from_slice(bytemuck::cast_slice(&geometry));
        Ok(GridWriter {
            file,
            layout,
            vertices: 0,
            pending: Vec::with_capacity(PENDING),
            pending_at: 0,
        })
    }

    /// Marks grid point `index` (x fastest) as the next vertex; points are
    /// marked in increasing order.
    pub fn mark(&mut self, index: u64) {
        assert!(index < self.layout.points(), "a point of the grid");
        let byte = (index / 8) as usize;
        assert!(byte >= self.pending_at, "points marked in increasing order");
        while self.pending_at + self.pending.len() <= byte {
            if self.pending.len() == PENDING {
                self.flush();
            }
            self.pending.push(0);
        }
        self.pending[byte - self.pending_at] |= 1 << (index % 8);
        self.vertices += 1;
    }

    fn flush(&mut self) {
        let at = self.pending_at;
        self.file.sections_mut::<u8>()[1][at..at + self.pending.len()]
            .copy_from_slice(&self.pending);
        self.pending_at += self.pending.len();
        self.pending.clear();
    }

    /// Vertices marked so far.
    pub fn vertices(&self) -> u64 {
        self.vertices
    }

    /// Writes the vertex count and renames the file into place (the store's
    /// seal gives it its checksum).
    pub fn commit(mut self) -> Result<(), StoreError> {
        self.flush();
        self.file.set_header(header(&self.layout, self.vertices));
        self.file.commit()
    }
}

/// Bit bytes held before they are copied into the map.
const PENDING: usize = 1 << 16;

fn header(layout: &GridLayout, vertices: u64) -> Header {
    Header::new(
        MAGIC_GRID,
        0,
        [vertices, layout.size[0], layout.size[1], 0, 0],
    )
}

/// `grid.mb` opened for reading, checked against the store's vertex count.
pub struct GridFile {
    map: MappedFile,
    pub layout: GridLayout,
    bits_at: usize,
}

impl GridFile {
    /// Opens `path` for a store of `n` vertices: the header's counts, the
    /// size of the file, the layout's numbers and the count of set bits
    /// must all agree.
    pub fn open(path: &Path, n: usize) -> Result<GridFile, StoreError> {
        let map = MappedFile::open(path)?;
        let h = map.header(MAGIC_GRID)?;
        let [vertices, nx, ny, _, _] = h.params;
        if vertices != n as u64 {
            return Err(StoreError::corrupt(
                path,
                format!("byte 16: {vertices} vertices, the store has {n}"),
            ));
        }
        let points = nx.checked_mul(ny).filter(|&p| p >= vertices && p < 1 << 48);
        let Some(points) = points else {
            return Err(StoreError::corrupt(
                path,
                format!("byte 24: a grid of {nx} × {ny} points cannot hold {vertices} vertices"),
            ));
        };
        let lengths = [32, points.div_ceil(8) as usize];
        let (offsets, end) = section_offsets(&lengths);
        if map.bytes().len() < end {
            return Err(StoreError::corrupt(
                path,
                format!(
                    "file is {} bytes, a grid of {nx} × {ny} needs {end}",
                    map.bytes().len()
                ),
            ));
        }
        let g: &[f64] = map.section(offsets[0], 4)?;
        let layout = GridLayout {
            size: [nx, ny],
            increment: [g[0], g[1]],
            offset: [g[2], g[3]],
        };
        let spacing_ok = layout.increment.iter().all(|d| d.is_finite() && *d != 0.0);
        if !spacing_ok || !layout.offset.iter().all(|o| o.is_finite()) {
            return Err(StoreError::corrupt(
                path,
                format!(
                    "byte {}: increments {:?} and offsets {:?} are not a grid",
                    offsets[0], layout.increment, layout.offset
                ),
            ));
        }
        let f = GridFile {
            map,
            layout,
            bits_at: offsets[1],
        };
        let bits = f.bits();
        let set: u64 = bits.iter().map(|b| u64::from(b.count_ones())).sum();
        let tail = (points % 8) as u32;
        let stray = tail != 0 && bits[bits.len() - 1] >> tail != 0;
        if set != vertices || stray {
            return Err(StoreError::corrupt(
                path,
                format!(
                    "bytes {}..{}: {set} grid points marked{}, the header says {vertices} vertices",
                    offsets[1],
                    offsets[1] + bits.len(),
                    if stray { " (some past the grid)" } else { "" }
                ),
            ));
        }
        Ok(f)
    }

    /// One bit per grid point, x fastest, least significant bit first: set
    /// where the point is a vertex.
    pub fn bits(&self) -> &[u8] {
        let len = self.layout.points().div_ceil(8) as usize;
        &self.map.bytes()[self.bits_at..self.bits_at + len]
    }

    /// Whether grid point `index` (x fastest) is a vertex.
    pub fn is_vertex(&self, index: u64) -> bool {
        self.bits()[(index / 8) as usize] & (1 << (index % 8)) != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> GridLayout {
        GridLayout {
            size: [5, 3],
            increment: [1e-6, 2.5e-6],
            offset: [0.5, -1.0],
        }
    }

    #[test]
    fn a_written_grid_reads_back_and_its_count_is_checked() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("grid.mb");
        let mut w = GridWriter::create(&path, layout()).unwrap();
        for k in [0, 3, 8, 14] {
            w.mark(k);
        }
        w.commit().unwrap();
        let g = GridFile::open(&path, 4).unwrap();
        assert_eq!(g.layout, layout());
        let marked: Vec<u64> = (0..15).filter(|&k| g.is_vertex(k)).collect();
        assert_eq!(marked, [0, 3, 8, 14]);
        let e = GridFile::open(&path, 5).err().unwrap().to_string();
        assert!(e.contains("grid.mb") && e.contains("4 vertices"), "{e}");
        // A bit flipped in the body is a count that disagrees.
        let mut bytes = std::fs::read(&path).unwrap();
        let at = section_offsets(&layout().section_lengths()).0[1];
        bytes[at] ^= 0b10;
        std::fs::write(&path, &bytes).unwrap();
        let e = GridFile::open(&path, 4).err().unwrap().to_string();
        assert!(e.contains("5 grid points marked"), "{e}");
    }
}
