//! Memory maps of store files, and typed views of their sections.
//!
//! The one place that makes memory maps: of store files here, and for the
//! input mesh (import/read.rs) and the PLY output table (export/ply.rs)
//! through [`map_readonly`] and [`map_writable`].
//! A map stays valid while the file exists; if another process truncates a
//! mapped file the next access raises SIGBUS. Store files are only ever
//! replaced by rename, never truncated in place, so readers of an old
//! version keep a consistent map.

use std::fs::File;
use std::path::{Path, PathBuf};

use memmap2::{Mmap, MmapMut};

use super::StoreError;
use super::header::{HEADER_LEN, Header, align_up};

/// Maps `file` read-only.
///
/// What every caller keeps: nothing in meshbands writes or truncates the
/// file while the map lives (store files are written under a temporary
/// name and renamed into place complete; input meshes are never written).
/// What it cannot rule out: another program truncating the file raises
/// SIGBUS at the next access to a lost page, and one rewriting it in place
/// makes the map show a mix of old and new bytes, which every reader of a
/// map treats like any other input (checked, never trusted).
pub(crate) fn map_readonly(file: &File) -> std::io::Result<Mmap> {
    // SAFETY: as documented above: the process never changes a file it has
    // mapped read-only, so the bytes behind the slice do not change under
    // us by any act of ours.
    #[allow(unsafe_code)]
    unsafe {
        Mmap::map(file)
    }
}

/// Maps `file` for writing.
///
/// What every caller keeps: the file is its own (created by this process,
/// under a temporary name or inside a store it holds the lock of), its
/// length is set before the map and not changed while the map lives, and
/// nothing else writes it. As with [`map_readonly`], another program
/// truncating it anyway raises SIGBUS.
pub(crate) fn map_writable(file: &File) -> std::io::Result<MmapMut> {
    // SAFETY: as documented above: no other handle of this process writes
    // or resizes the file while it is mapped, so the map is the only
    // writer of its bytes.
    #[allow(unsafe_code)]
    unsafe {
        MmapMut::map_mut(file)
    }
}

/// Byte offsets of consecutive sections after the header, each aligned to
/// `ALIGN` (64 bytes).
pub fn section_offsets(lengths: &[usize]) -> (Vec<usize>, usize) {
    let mut offsets = Vec::with_capacity(lengths.len());
    let mut at = HEADER_LEN;
    for &len in lengths {
        at = align_up(at);
        offsets.push(at);
        at += len;
    }
    (offsets, at)
}

/// A read-only map of a whole store file.
pub struct MappedFile {
    map: Mmap,
    path: PathBuf,
}

impl MappedFile {
    pub fn open(path: &Path) -> Result<MappedFile, StoreError> {
        let file = File::open(path).map_err(|e| StoreError::io(path, e))?;
        let len = file.metadata().map_err(|e| StoreError::io(path, e))?.len();
        if len == 0 {
            return Err(StoreError::Corrupt {
                path: path.to_path_buf(),
                msg: "byte 0: file is empty".into(),
            });
        }
        // Store files are written under a temporary name and renamed into
        // place complete, and nothing writes them after the rename.
        let map = map_readonly(&file).map_err(|e| StoreError::io(path, e))?;
        Ok(MappedFile {
            map,
            path: path.to_path_buf(),
        })
    }

    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn header(&self, magic: [u8; 8]) -> Result<Header, StoreError> {
        Header::decode(&self.map, magic, &self.path)
    }

    /// Hints the kernel that the file will be read front to back.
    pub fn advise_sequential(&self) {
        #[cfg(unix)]
        let _ = self.map.advise(memmap2::Advice::Sequential);
    }

    /// Asks the kernel to start reading `len` bytes at `offset` now, so a
    /// later access does not wait for the disk.
    pub fn prefetch(&self, offset: usize, len: usize) {
        #[cfg(unix)]
        if offset < self.map.len() {
            let len = len.min(self.map.len() - offset);
            let _ = self
                .map
                .advise_range(memmap2::Advice::WillNeed, offset, len);
        }
    }

    /// `count` values of `T` at byte `offset`, checked against the file size.
    pub fn section<T: bytemuck::Pod>(
        &self,
        offset: usize,
        count: usize,
    ) -> Result<&[T], StoreError> {
        let size = std::mem::size_of::<T>();
        let end = count
            .checked_mul(size)
            .and_then(|b| b.checked_add(offset))
            .filter(|&e| e <= self.map.len());
        let Some(end) = end else {
            return Err(StoreError::Corrupt {
                path: self.path.clone(),
                msg: format!(
                    "byte {offset}: section of {count} × {size} bytes runs past the end of the {}-byte file (truncated?)",
                    self.map.len()
                ),
            });
        };
        bytemuck::try_cast_slice(&self.map[offset..end]).map_err(|e| StoreError::Corrupt {
            path: self.path.clone(),
            msg: format!("byte {offset}: misaligned section: {e}"),
        })
    }
}

/// A writable map of a file that this process created (work buffers of
/// `decompose`, the output of `bands`).
pub struct MappedMut {
    map: MmapMut,
    file: File,
    path: PathBuf,
}

impl MappedMut {
    /// Opens (creating if needed) `path` with exactly `len` bytes and maps it.
    pub fn create(path: &Path, len: usize) -> Result<MappedMut, StoreError> {
        let file = File::options()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| StoreError::io(path, e))?;
        let had = file.metadata().map_err(|e| StoreError::io(path, e))?.len();
        file.set_len(len as u64)
            .map_err(|e| StoreError::io(path, e))?;
        allocate(&file, path, had.min(len as u64), len as u64)?;
        // The file is private to this store and only this process (which
        // holds the store's lock) writes it; its length was just set and
        // nothing truncates it while mapped.
        let map = map_writable(&file).map_err(|e| StoreError::io(path, e))?;
        Ok(MappedMut {
            map,
            file,
            path: path.to_path_buf(),
        })
    }

    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    pub fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.map
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Starts writing the file's dirty pages back without waiting, so that
    /// a later [`MappedMut::sync`] finds less to do (Linux; elsewhere a
    /// no-op). Purely a hint: errors surface in `sync`.
    pub fn start_writeback(&self) {
        super::sys::start_writeback(&self.file);
    }

    /// Writes dirty pages and the file's data to disk.
    pub fn sync(&self) -> Result<(), StoreError> {
        self.map
            .flush()
            .and_then(|_| self.file.sync_data())
            .map_err(|e| StoreError::io(&self.path, e))
    }

    /// The f64 array starting at byte `offset`.
    pub fn f64s_mut(&mut self, offset: usize, count: usize) -> &mut [f64] {
        bytemuck::cast_slice_mut(&mut self.map[offset..offset + 8 * count])
    }

    pub fn f64s(&self, offset: usize, count: usize) -> &[f64] {
        bytemuck::cast_slice(&self.map[offset..offset + 8 * count])
    }
}

/// Gives the file's first `len` bytes disk blocks before they are written
/// through the map ([`super::allocate`]), keeping the first `keep` (a work
/// buffer a resumed run reads); a full disk is an error naming the file and
/// the space it needs.
fn allocate(file: &File, path: &Path, keep: u64, len: u64) -> Result<(), StoreError> {
    super::allocate(file, keep, len).map_err(|e| {
        if super::sys::is_no_space(&e) {
            StoreError::io(
                path,
                std::io::Error::new(
                    std::io::ErrorKind::StorageFull,
                    format!(
                        "no space left on the device for this file's {len} bytes ({:.1} MiB); free space and run again",
                        len as f64 / (1u64 << 20) as f64
                    ),
                ),
            )
        } else {
            StoreError::io(path, e)
        }
    })
}

/// How many dirty page-cache bytes Linux lets stand before its background
/// writeback starts (`vm.dirty_background_bytes`, or
/// `vm.dirty_background_ratio` percent of the available memory); `None`
/// where that cannot be read.
pub fn dirty_background_bytes() -> Option<u64> {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    let bytes: u64 = read("/proc/sys/vm/dirty_background_bytes")?
        .trim()
        .parse()
        .ok()?;
    if bytes > 0 {
        return Some(bytes);
    }
    let ratio: u64 = read("/proc/sys/vm/dirty_background_ratio")?
        .trim()
        .parse()
        .ok()?;
    Some(meminfo_bytes("MemAvailable")? * ratio / 100)
}

/// A field of /proc/meminfo (`MemTotal`, `MemAvailable`, …) in bytes.
pub fn meminfo_bytes(field: &str) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text
        .lines()
        .find(|l| l.strip_prefix(field).is_some_and(|r| r.starts_with(':')))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(target_os = "linux")]
    fn the_writeback_threshold_is_read_on_linux() {
        let b = super::dirty_background_bytes().expect("readable under /proc");
        assert!(b > 0, "{b}");
        let total = super::meminfo_bytes("MemTotal").expect("MemTotal");
        assert!(super::meminfo_bytes("MemAvailable").unwrap() <= total);
        assert!(
            super::meminfo_bytes("Mem").is_none(),
            "a prefix is no field"
        );
    }
}
