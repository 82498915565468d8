//! Sequential file writing that bypasses the page cache (O_DIRECT) where the
//! file system allows it.
//!
//! Detail levels are written once and read much later (often after the page
//! cache has long forgotten them: a 100M-vertex decomposition is far larger
//! than memory). Copying them through the page cache costs a fresh page per
//! 4 KiB, which measured as the largest single cost of `decompose`; direct
//! writes hand the buffer to the device instead. Where O_DIRECT is refused
//! (tmpfs, some network file systems) the writer falls back to ordinary writes.

use std::fs::File;
use std::io::Write;
use std::path::Path;

/// A file page: the unit of O_DIRECT offsets, lengths and memory alignment.
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C, align(4096))]
struct Page([u8; DIRECT_ALIGN]);

/// A growable byte buffer whose memory starts on a page and is a whole
/// number of pages: a frame encoded into it can be handed to an O_DIRECT
/// write as it is, without a copy into a staging buffer. `clear` keeps the
/// pages, so a recycled buffer zeroes nothing.
#[derive(Default)]
pub struct AlignedBytes {
    pages: Vec<Page>,
    len: usize,
}

impl AlignedBytes {
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Drops the bytes after the first `len`.
    pub fn truncate(&mut self, len: usize) {
        self.len = self.len.min(len);
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn as_slice(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.pages)[..self.len]
    }

    /// Makes room for `extra` more bytes.
    fn reserve(&mut self, extra: usize) {
        let pages = (self.len + extra).div_ceil(DIRECT_ALIGN);
        if pages > self.pages.len() {
            self.pages.resize(pages, Page([0; DIRECT_ALIGN]));
        }
    }

    /// Appends `n` bytes and returns them to be written; until then they
    /// hold whatever the buffer held there before.
    pub fn append(&mut self, n: usize) -> &mut [u8] {
        self.reserve(n);
        let at = self.len;
        self.len += n;
        &mut bytemuck::cast_slice_mut::<Page, u8>(&mut self.pages)[at..at + n]
    }

    pub fn extend_from_slice(&mut self, data: &[u8]) {
        self.reserve(data.len());
        let at = self.len;
        bytemuck::cast_slice_mut::<Page, u8>(&mut self.pages)[at..at + data.len()]
            .copy_from_slice(data);
        self.len += data.len();
    }

    /// The bytes followed by zeros up to the end of their last page.
    fn padded(&mut self) -> &[u8] {
        let end = self.len.div_ceil(DIRECT_ALIGN) * DIRECT_ALIGN;
        let bytes = bytemuck::cast_slice_mut::<Page, u8>(&mut self.pages);
        bytes[self.len..end].fill(0);
        &bytes[..end]
    }
}

/// Direct I/O needs buffers, offsets and lengths aligned to the device's
/// logical block; 4096 covers every common device.
const DIRECT_ALIGN: usize = 4096;
/// Bytes gathered before one write call.
const STAGE: usize = 8 << 20;

/// Appends to a file in whole aligned pages, with O_DIRECT where the file
/// system allows it and buffered writes where it refuses (the same writes
/// either way).
pub struct SequentialWriter {
    file: File,
    /// Staging memory; `base` is the offset of its first aligned byte.
    buf: Vec<u8>,
    base: usize,
    pending: usize,
    /// Bytes handed to the file so far (a multiple of DIRECT_ALIGN).
    flushed: u64,
}

impl SequentialWriter {
    /// Opens `path` (which must exist, empty) for appending.
    pub fn open(path: &Path) -> std::io::Result<SequentialWriter> {
        SequentialWriter::open_with(path, true)
    }

    /// [`SequentialWriter::open`], trying O_DIRECT only if `direct` (the
    /// tests write both ways).
    fn open_with(path: &Path, direct: bool) -> std::io::Result<SequentialWriter> {
        let file = match direct.then(|| open_direct(path)) {
            Some(Ok(f)) => f,
            _ => File::options().write(true).open(path)?,
        };
        let buf = vec![0u8; STAGE + DIRECT_ALIGN];
        let base = buf.as_ptr().align_offset(DIRECT_ALIGN);
        Ok(SequentialWriter {
            file,
            buf,
            base,
            pending: 0,
            flushed: 0,
        })
    }

    pub fn write_all(&mut self, mut data: &[u8]) -> std::io::Result<()> {
        while !data.is_empty() {
            let room = STAGE - self.pending;
            let take = room.min(data.len());
            let at = self.base + self.pending;
            self.buf[at..at + take].copy_from_slice(&data[..take]);
            self.pending += take;
            data = &data[take..];
            if self.pending == STAGE {
                self.flush_aligned()?;
            }
        }
        Ok(())
    }

    /// Pads the file with zeros to the next page and writes everything
    /// staged; returns the offset the next write starts at (a multiple of
    /// the page size).
    pub fn align(&mut self) -> std::io::Result<u64> {
        self.flush_padded()?;
        Ok(self.flushed)
    }

    /// Pads the staged bytes with zeros to a whole page and writes them all.
    fn flush_padded(&mut self) -> std::io::Result<()> {
        let padded = self.pending.div_ceil(DIRECT_ALIGN) * DIRECT_ALIGN;
        self.buf[self.base + self.pending..self.base + padded].fill(0);
        self.pending = padded;
        self.flush_aligned()
    }

    /// Writes `bytes` at the current offset, which must be page-aligned
    /// (after [`SequentialWriter::align`] or a previous call), followed by
    /// zeros to the end of its last page; returns the next offset. The
    /// pages go to the device straight from `bytes`, without a copy.
    pub fn write_pages(&mut self, bytes: &mut AlignedBytes) -> std::io::Result<u64> {
        debug_assert!(self.pending == 0, "aligned first");
        let pages = bytes.padded();
        self.file.write_all(pages)?;
        self.flushed += pages.len() as u64;
        Ok(self.flushed)
    }

    /// Writes the whole aligned blocks pending; keeps the tail.
    fn flush_aligned(&mut self) -> std::io::Result<()> {
        let whole = self.pending / DIRECT_ALIGN * DIRECT_ALIGN;
        if whole == 0 {
            return Ok(());
        }
        self.file
            .write_all(&self.buf[self.base..self.base + whole])?;
        self.flushed += whole as u64;
        self.buf
            .copy_within(self.base + whole..self.base + self.pending, self.base);
        self.pending -= whole;
        Ok(())
    }

    /// Writes everything pending; the file ends up exactly as long as the
    /// bytes written. Returns that length.
    pub fn finish(mut self) -> std::io::Result<u64> {
        let total = self.flushed + self.pending as u64;
        // The last block is padded to the alignment, then the file is cut back.
        self.flush_padded()?;
        self.file.set_len(total)?;
        Ok(total)
    }
}

#[cfg(target_os = "linux")]
fn open_direct(path: &Path) -> std::io::Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    File::options()
        .write(true)
        .custom_flags(libc::O_DIRECT)
        .open(path)
}

#[cfg(not(target_os = "linux"))]
fn open_direct(_path: &Path) -> std::io::Result<File> {
    Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_exactly_the_bytes_given_in_any_pieces() {
        let dir = tempfile::tempdir().unwrap();
        for total in [
            0usize,
            1,
            4095,
            4096,
            4097,
            STAGE - 3,
            STAGE + 5000,
            2 * STAGE + 1,
        ] {
            for direct in [true, false] {
                let path = dir.path().join(format!("f{total}-{direct}"));
                File::create(&path).unwrap();
                let data: Vec<u8> = (0..total).map(|i| (i * 7 + i / 300) as u8).collect();
                let mut w = SequentialWriter::open_with(&path, direct).unwrap();
                let mut at = 0;
                let mut piece = 1;
                while at < total {
                    let n = piece.min(total - at);
                    w.write_all(&data[at..at + n]).unwrap();
                    at += n;
                    piece = piece * 3 + 1;
                }
                assert_eq!(w.finish().unwrap(), total as u64);
                assert_eq!(std::fs::read(&path).unwrap(), data, "{total} bytes");
            }
        }
    }

    #[test]
    fn page_aligned_frames_land_on_pages_between_ordinary_writes() {
        let dir = tempfile::tempdir().unwrap();
        for direct in [true, false] {
            let path = dir.path().join(format!("f-{direct}"));
            File::create(&path).unwrap();
            let mut w = SequentialWriter::open_with(&path, direct).unwrap();
            let mut want = vec![1u8; 72];
            w.write_all(&want).unwrap();
            for (k, len) in [5000usize, 4096, 1, 70000].into_iter().enumerate() {
                let frame: Vec<u8> = (0..len).map(|i| (i + k) as u8 | 1).collect();
                let mut buf = AlignedBytes::default();
                buf.extend_from_slice(&[9; 9000]);
                buf.clear();
                buf.extend_from_slice(&frame);
                let at = w.align().unwrap();
                want.resize(want.len().next_multiple_of(DIRECT_ALIGN), 0);
                assert_eq!(at, want.len() as u64);
                let next = w.write_pages(&mut buf).unwrap();
                want.extend_from_slice(&frame);
                want.resize(want.len().next_multiple_of(DIRECT_ALIGN), 0);
                assert_eq!(next, want.len() as u64);
                // An ordinary write after a frame, as small frames are.
                w.write_all(&[3, 4, 5]).unwrap();
                want.extend_from_slice(&[3, 4, 5]);
            }
            assert_eq!(w.finish().unwrap(), want.len() as u64);
            assert_eq!(std::fs::read(&path).unwrap(), want);
        }
    }
}
