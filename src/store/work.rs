//! `decompose`'s scratch arrays: the three work buffers that rotate through
//! the levels (`levels/work-{0,1,2}.mb`) and plain mapped scratch arrays
//! (a Gaussian level's Chebyshev terms, `bands`' form geometry).
//!
//! A work buffer is a values file (MBVALS header, rows × width f64) whose
//! header says, once a level is finished in it, which level it holds and
//! the CRC-32 of its values (flags `WORK_VALID`, p2 the level's label, as
//! `approx.mb`'s: the level less the levels a re-band inserted; p3 the
//! CRC). After a kill, a buffer whose header and checksum hold is a level
//! `decompose` can resume from; after a power loss it fails the checksum
//! and is not used.

use std::path::Path;

use super::{HEADER_LEN, Header, MAGIC_VALUES, MappedMut, StoreError, StorePaths};

/// Buffers in rotation: the previous level, the current one, and the one
/// being written. With quantised details a level's buffer may only be
/// overwritten once the level after it is durable, and the third buffer
/// lets that fsync overlap the next level's computation.
pub const WORK_BUFFERS: usize = 3;

/// Flags bit of a work buffer header: p2 holds a finished level, p3 the
/// CRC-32 of its values.
const WORK_VALID: u32 = super::values::VALUES_CHECKSUMMED;

/// The three work buffers of a store and which level each holds.
pub struct WorkBuffers {
    bufs: Vec<MappedMut>,
    /// The finished level each buffer holds, if its header says so.
    held: Vec<Option<u32>>,
    /// The buffer holding the newest level, once there is one.
    cur: Option<usize>,
    rows: usize,
    width: usize,
    store: u32,
    /// Levels a re-band inserted below the ones the buffers hold: a header
    /// says the level less this (its label, as `approx.mb`'s).
    inserted: u32,
}

impl WorkBuffers {
    /// Maps (creating where needed) the store's work buffers for `rows` ×
    /// `width` values, and reads which level each holds; levels above
    /// `usable` (whose detail files are missing) are not held. `inserted`:
    /// the decomposition's `LevelLayout::inserted`.
    pub fn open(
        paths: &StorePaths,
        rows: usize,
        width: usize,
        usable: u32,
        store: u32,
        inserted: u32,
    ) -> Result<WorkBuffers, StoreError> {
        let len = HEADER_LEN + 8 * rows * width;
        let bufs = (0..WORK_BUFFERS)
            .map(|w| MappedMut::create(&paths.work(w), len))
            .collect::<Result<Vec<_>, _>>()?;
        let held = bufs
            .iter()
            .map(|b| {
                valid_level(b, rows, width, store)
                    .map(|label| label + inserted)
                    .filter(|&l| l <= usable)
            })
            .collect();
        Ok(WorkBuffers {
            bufs,
            held,
            cur: None,
            rows,
            width,
            store,
            inserted,
        })
    }

    /// Bytes the three buffers take on disk.
    pub fn bytes(&self) -> u64 {
        (WORK_BUFFERS * (HEADER_LEN + 8 * self.rows * self.width)) as u64
    }

    /// Makes the newest held level above `floor` the current one and
    /// returns it (`floor` if no buffer holds a newer level).
    pub fn resume_above(&mut self, floor: u32) -> u32 {
        let mut start = floor;
        for (w, level) in self.held.iter().enumerate() {
            if let Some(level) = *level
                && level > start
            {
                start = level;
                self.cur = Some(w);
            }
        }
        start
    }

    /// The previous level (the current buffer, or `base` while no level is
    /// in a buffer) and the buffer to write the next level into: of the
    /// others, the one holding the oldest level.
    pub fn next<'a>(&'a mut self, base: &'a [f64]) -> (Slot, &'a [f64], &'a mut [f64]) {
        let cur = self.cur;
        let held = &self.held;
        let nxt = (0..WORK_BUFFERS)
            .filter(|&w| Some(w) != cur)
            .min_by_key(|&w| held[w].map_or(-1, |l| l as i64))
            .expect("at least two work buffers");
        let n = self.rows * self.width;
        let (prev, next) = match cur {
            Some(c) => {
                let [src, dst] = self
                    .bufs
                    .get_disjoint_mut([c, nxt])
                    .expect("distinct buffers");
                (src.f64s(HEADER_LEN, n), dst.f64s_mut(HEADER_LEN, n))
            }
            None => (base, self.bufs[nxt].f64s_mut(HEADER_LEN, n)),
        };
        (Slot(nxt), prev, next)
    }

    /// Records that `slot` now holds finished level `level`, whose values
    /// have CRC-32 `crc`, and makes it the current buffer.
    pub fn finish(&mut self, slot: Slot, level: u32, crc: u32) {
        let h = Header::new(
            MAGIC_VALUES,
            WORK_VALID,
            [
                self.rows as u64,
                self.width as u64,
                level.saturating_sub(self.inserted) as u64,
                crc as u64,
                0,
            ],
        )
        .with_store(self.store);
        self.bufs[slot.0].bytes_mut()[..HEADER_LEN].copy_from_slice(&h.encode());
        self.held[slot.0] = Some(level);
        self.cur = Some(slot.0);
    }

    /// Starts writing `slot`'s dirty pages back (see
    /// [`MappedMut::start_writeback`]).
    pub fn start_writeback(&self, slot: Slot) {
        self.bufs[slot.0].start_writeback();
    }

    /// The current level's values, if a level is in a buffer.
    pub fn current(&self) -> Option<&[f64]> {
        self.cur
            .map(|c| self.bufs[c].f64s(HEADER_LEN, self.rows * self.width))
    }

    /// The current buffer, whose work header also reads as a values file of
    /// its level, becomes `approx` (synced, renamed, directory synced); the
    /// other buffers are removed. A level must be in a buffer.
    pub fn into_approx(self, paths: &StorePaths) -> Result<(), StoreError> {
        let last = self.cur.expect("at least one level ran or was replayed");
        self.bufs[last].sync()?;
        drop(self.bufs);
        let approx = paths.approx();
        std::fs::rename(paths.work(last), &approx).map_err(|e| StoreError::io(&approx, e))?;
        super::sync_dir(&approx);
        for w in (0..WORK_BUFFERS).filter(|&w| w != last) {
            let _ = std::fs::remove_file(paths.work(w));
        }
        Ok(())
    }
}

/// One of the work buffers, as handed out by [`WorkBuffers::next`].
#[derive(Debug, Clone, Copy)]
pub struct Slot(usize);

/// The label of the level a work buffer holds, if its header says so and
/// its checksum matches its values.
fn valid_level(buf: &MappedMut, rows: usize, width: usize, store: u32) -> Option<u32> {
    let h = Header::decode(buf.bytes(), MAGIC_VALUES, buf.path()).ok()?;
    let [r, w, level, crc, _] = h.params;
    if h.flags != WORK_VALID || r as usize != rows || w as usize != width || h.store != store {
        return None;
    }
    let data = buf.f64s(HEADER_LEN, rows * width);
    (crc32fast::hash(bytemuck::cast_slice(data)) as u64 == crc).then_some(level as u32)
}

/// A mapped scratch array of f64 (in a values-file layout, header space
/// left zero). The file is created anew, so its values start at zero (a
/// leftover of a killed run is removed first), and unlinked at once, so
/// nothing is left behind, even by a kill.
pub struct ScratchValues {
    map: MappedMut,
    len: usize,
}

impl ScratchValues {
    /// A scratch array of `len` values, mapped from `path`.
    pub fn create(path: &Path, len: usize) -> Result<ScratchValues, StoreError> {
        let _ = std::fs::remove_file(path);
        let map = MappedMut::create(path, HEADER_LEN + 8 * len)?;
        let _ = std::fs::remove_file(path);
        Ok(ScratchValues { map, len })
    }

    pub fn values(&self) -> &[f64] {
        self.map.f64s(HEADER_LEN, self.len)
    }

    pub fn values_mut(&mut self) -> &mut [f64] {
        self.map.f64s_mut(HEADER_LEN, self.len)
    }
}
