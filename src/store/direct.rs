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

/// Direct I/O needs buffers, offsets and lengths aligned to the device's
/// logical block; 4096 covers every common device.
const DIRECT_ALIGN: usize = 4096;
/// Bytes gathered before one write call.
const STAGE: usize = 8 << 20;

pub struct SequentialWriter {
    file: File,
    direct: bool,
    /// Staging memory; `base` is the offset of its first aligned byte.
    buf: Vec<u8>,
    base: usize,
    pending: usize,
    /// Bytes handed to the file so far (a multiple of DIRECT_ALIGN when direct).
    flushed: u64,
}

impl SequentialWriter {
    /// Opens `path` (which must exist, empty) for appending.
    pub fn open(path: &Path) -> std::io::Result<SequentialWriter> {
        let (file, direct) = match open_direct(path) {
            Ok(f) => (f, true),
            Err(_) => (File::options().write(true).open(path)?, false),
        };
        let (buf, base) = if direct {
            let buf = vec![0u8; STAGE + DIRECT_ALIGN];
            let base = buf.as_ptr().align_offset(DIRECT_ALIGN);
            (buf, base)
        } else {
            (Vec::with_capacity(STAGE), 0)
        };
        Ok(SequentialWriter {
            file,
            direct,
            buf,
            base,
            pending: 0,
            flushed: 0,
        })
    }

    pub fn write_all(&mut self, mut data: &[u8]) -> std::io::Result<()> {
        if !self.direct {
            self.buf.extend_from_slice(data);
            if self.buf.len() >= STAGE {
                self.file.write_all(&self.buf)?;
                self.flushed += self.buf.len() as u64;
                self.buf.clear();
            }
            return Ok(());
        }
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
        if !self.direct {
            self.file.write_all(&self.buf)?;
            return Ok(self.flushed + self.buf.len() as u64);
        }
        let total = self.flushed + self.pending as u64;
        // The last block is padded to the alignment, then the file is cut back.
        let padded = self.pending.div_ceil(DIRECT_ALIGN) * DIRECT_ALIGN;
        self.buf[self.base + self.pending..self.base + padded].fill(0);
        self.pending = padded;
        self.flush_aligned()?;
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
            let path = dir.path().join(format!("f{total}"));
            File::create(&path).unwrap();
            let data: Vec<u8> = (0..total).map(|i| (i * 7 + i / 300) as u8).collect();
            let mut w = SequentialWriter::open(&path).unwrap();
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
