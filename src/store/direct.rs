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
use std::path::Path;
use std::sync::Arc;

use super::sys::reserve;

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

/// Writes a file may have in flight at once. One at a time leaves the disk
/// idle between a write's completion and the next call while the cores
/// compute, so frames go out well below the rate the disk takes; with
/// several queued, the device has the next one at hand.
const IN_FLIGHT: usize = 4;

/// Appends to a file in whole aligned pages, with O_DIRECT where the file
/// system allows it and buffered writes where it refuses (the same writes
/// either way). The writes go to [`IN_FLIGHT`] threads as positional
/// writes, so that several are queued at the device at once;
/// [`SequentialWriter::finish`] waits for them all, and the first error is
/// returned by the next call.
pub struct SequentialWriter {
    file: Arc<File>,
    /// Bytes not yet handed to a write (fewer than [`STAGE`] between
    /// calls); they start at file offset `flushed`.
    stage: AlignedBytes,
    /// Bytes handed to writes so far (a multiple of DIRECT_ALIGN).
    flushed: u64,
    /// The write threads, started with the first write.
    writes: Option<Writes>,
    /// Buffers of [`SequentialWriter::write_pages`] whose writes completed,
    /// for the caller to reuse.
    spare: Vec<AlignedBytes>,
    /// Staging buffers whose writes completed (kept apart: they are much
    /// larger than frames).
    spare_stages: Vec<AlignedBytes>,
    /// The first failed write's error, not yet returned.
    failed: Option<std::io::Error>,
}

/// The write threads of one file, and how many writes they have not yet
/// reported.
struct Writes {
    jobs: crossbeam_channel::Sender<Job>,
    done: crossbeam_channel::Receiver<(Job, std::io::Result<()>)>,
    threads: Vec<std::thread::JoinHandle<()>>,
    in_flight: usize,
}

/// A write: the bytes, their file offset, and whether they are a staging
/// buffer.
struct Job {
    at: u64,
    bytes: AlignedBytes,
    stage: bool,
}

impl Writes {
    /// Starts [`IN_FLIGHT`] threads writing `file` at the jobs' offsets.
    fn start(file: &Arc<File>) -> Writes {
        let (jobs, jobs_rx) = crossbeam_channel::bounded::<Job>(IN_FLIGHT);
        let (done_tx, done) = crossbeam_channel::unbounded();
        let threads = (0..IN_FLIGHT)
            .map(|_| {
                let (file, jobs_rx, done_tx) = (file.clone(), jobs_rx.clone(), done_tx.clone());
                std::thread::spawn(move || {
                    use std::os::unix::fs::FileExt;
                    for mut job in jobs_rx {
                        let result = file.write_all_at(job.bytes.padded(), job.at);
                        if done_tx.send((job, result)).is_err() {
                            return;
                        }
                    }
                })
            })
            .collect();
        Writes {
            jobs,
            done,
            threads,
            in_flight: 0,
        }
    }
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
        Ok(SequentialWriter {
            file: Arc::new(file),
            stage: AlignedBytes::default(),
            flushed: 0,
            writes: None,
            spare: Vec::new(),
            spare_stages: Vec::new(),
            failed: None,
        })
    }

    /// Reserves `bytes` of disk for the file where the file system can. A
    /// hint: nothing fails if it cannot, and [`SequentialWriter::finish`]
    /// cuts the file to the bytes written. Writes past the end of a file
    /// are serialised by ext4; writes into reserved space are not, so the
    /// queued writes proceed side by side.
    pub fn preallocate(&mut self, bytes: u64) {
        let _ = reserve(&self.file, 0, bytes);
    }

    pub fn write_all(&mut self, mut data: &[u8]) -> std::io::Result<()> {
        while !data.is_empty() {
            let take = (STAGE - self.stage.len()).min(data.len());
            self.stage.extend_from_slice(&data[..take]);
            data = &data[take..];
            if self.stage.len() == STAGE {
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
        let pad = self.stage.len().next_multiple_of(DIRECT_ALIGN) - self.stage.len();
        self.stage.append(pad).fill(0);
        self.flush_aligned()
    }

    /// Writes `bytes` at the current offset, which must be page-aligned
    /// (after [`SequentialWriter::align`] or a previous call), followed by
    /// zeros to the end of its last page; returns the next offset. The
    /// pages go to the device straight from `bytes`, without a copy; the
    /// buffer comes back from [`SequentialWriter::spare`] once written.
    pub fn write_pages(&mut self, bytes: AlignedBytes) -> std::io::Result<u64> {
        debug_assert!(self.stage.is_empty(), "aligned first");
        self.submit(bytes, false)?;
        Ok(self.flushed)
    }

    /// A buffer whose write has completed (cleared), if there is one, for
    /// the caller's next frame.
    pub fn spare(&mut self) -> Option<AlignedBytes> {
        self.poll();
        let mut b = self.spare.pop()?;
        b.clear();
        Some(b)
    }

    /// Writes the staged whole pages; keeps the tail.
    fn flush_aligned(&mut self) -> std::io::Result<()> {
        let whole = self.stage.len() / DIRECT_ALIGN * DIRECT_ALIGN;
        if whole == 0 {
            return Ok(());
        }
        self.poll();
        let mut tail = self.spare_stages.pop().unwrap_or_default();
        tail.clear();
        tail.extend_from_slice(&self.stage.as_slice()[whole..]);
        let mut pages = std::mem::replace(&mut self.stage, tail);
        pages.truncate(whole);
        self.submit(pages, true)
    }

    /// Takes the replies of the writes that have completed.
    fn poll(&mut self) {
        while let Some(w) = &mut self.writes
            && let Ok(reply) = w.done.try_recv()
        {
            self.completed(reply);
        }
    }

    /// Queues the write of `bytes` (padded with zeros to a whole page) at
    /// offset `flushed`, once fewer than [`IN_FLIGHT`] are in flight.
    fn submit(&mut self, bytes: AlignedBytes, stage: bool) -> std::io::Result<()> {
        let file = &self.file;
        if self
            .writes
            .get_or_insert_with(|| Writes::start(file))
            .in_flight
            == IN_FLIGHT
        {
            self.wait_one();
        }
        if let Some(e) = self.failed.take() {
            return Err(e);
        }
        let at = self.flushed;
        self.flushed += bytes.len().next_multiple_of(DIRECT_ALIGN) as u64;
        let w = self.writes.as_mut().expect("started above");
        w.jobs
            .send(Job { at, bytes, stage })
            .expect("the write threads run until the writer is dropped");
        w.in_flight += 1;
        Ok(())
    }

    /// Waits for one write in flight and takes its reply.
    fn wait_one(&mut self) {
        let w = self.writes.as_ref().expect("a write is in flight");
        let reply = w
            .done
            .recv()
            .expect("a write thread for each write in flight");
        self.completed(reply);
    }

    /// Takes a write's reply: its buffer for reuse, its error for the next
    /// call to return.
    fn completed(&mut self, (job, result): (Job, std::io::Result<()>)) {
        if let Some(w) = &mut self.writes {
            w.in_flight -= 1;
        }
        if let Err(e) = result {
            self.failed.get_or_insert(e);
        }
        // As many frame buffers are kept as can be in flight, and one
        // staging buffer (one is taken per flush); more are freed.
        let (keep, most) = if job.stage {
            (&mut self.spare_stages, 1)
        } else {
            (&mut self.spare, IN_FLIGHT)
        };
        if keep.len() < most {
            keep.push(job.bytes);
        }
    }

    /// Writes everything pending and waits for every write; the file ends
    /// up exactly as long as the bytes written. Returns that length.
    pub fn finish(mut self) -> std::io::Result<u64> {
        let total = self.flushed + self.stage.len() as u64;
        // The last block is padded to the alignment, then the file is cut back.
        self.flush_padded()?;
        while self.writes.as_ref().is_some_and(|w| w.in_flight > 0) {
            self.wait_one();
        }
        if let Some(e) = self.failed.take() {
            return Err(e);
        }
        self.file.set_len(total)?;
        Ok(total)
    }
}

impl Drop for SequentialWriter {
    /// Ends the write threads (after the writes they were given).
    fn drop(&mut self) {
        if let Some(w) = self.writes.take() {
            drop(w.jobs);
            for t in w.threads {
                let _ = t.join();
            }
        }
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
                let next = w.write_pages(buf).unwrap();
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

    /// Many frames in flight at once land at their offsets, with a
    /// preallocation both shorter and longer than the file; written
    /// buffers come back for reuse.
    #[test]
    fn queued_frames_land_in_order_and_their_buffers_come_back() {
        let dir = tempfile::tempdir().unwrap();
        for (k, reserve) in [0u64, 100_000, 50 << 20].into_iter().enumerate() {
            let path = dir.path().join(format!("q{k}"));
            File::create(&path).unwrap();
            let mut w = SequentialWriter::open(&path).unwrap();
            w.preallocate(reserve);
            let mut want = Vec::new();
            let mut back = 0;
            for f in 0..40usize {
                let len = 70_000 + f * 4099;
                let frame: Vec<u8> = (0..len).map(|i| (i * 13 + f) as u8).collect();
                let mut buf = w.spare().inspect(|_| back += 1).unwrap_or_default();
                assert!(buf.is_empty(), "a spare buffer comes back cleared");
                buf.extend_from_slice(&frame);
                want.resize(want.len().next_multiple_of(DIRECT_ALIGN), 0);
                assert_eq!(w.align().unwrap(), want.len() as u64);
                w.write_pages(buf).unwrap();
                want.extend_from_slice(&frame);
                want.resize(want.len().next_multiple_of(DIRECT_ALIGN), 0);
                w.write_all(&[f as u8; 5]).unwrap();
                want.extend_from_slice(&[f as u8; 5]);
            }
            assert!(back > 0, "written buffers are handed back");
            assert_eq!(w.finish().unwrap(), want.len() as u64);
            assert_eq!(std::fs::read(&path).unwrap(), want);
        }
    }

    /// A failed write is reported by a later call or by finish, never lost.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_failed_write_is_reported() {
        // Every write to /dev/full fails with "no space left on device".
        let mut w = SequentialWriter::open_with(Path::new("/dev/full"), false).unwrap();
        let mut failed = false;
        for _ in 0..20 {
            let mut buf = AlignedBytes::default();
            buf.extend_from_slice(&[1; 5000]);
            failed |= w.align().and_then(|_| w.write_pages(buf)).is_err();
        }
        let e = w.finish().err();
        assert!(failed || e.is_some(), "the failure surfaced");
        if let Some(e) = e {
            assert_eq!(e.raw_os_error(), Some(libc::ENOSPC), "{e}");
        }
    }
}
