//! The two Linux calls std does not wrap, each behind a safe function on a
//! `File`: `fallocate` (reserve disk blocks) and `sync_file_range` (start
//! writeback). Elsewhere the first is an error and the second a no-op.

use std::fs::File;

/// Allocates disk blocks for `len` bytes at `offset` without writing them,
/// extending the file if needed; an error where the file system cannot
/// (callers fall back or go on without).
#[cfg(target_os = "linux")]
pub(crate) fn reserve(file: &File, offset: u64, len: u64) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    if len == 0 {
        return Ok(());
    }
    let (Ok(offset), Ok(len)) = (libc::off_t::try_from(offset), libc::off_t::try_from(len)) else {
        return Err(std::io::Error::from(std::io::ErrorKind::InvalidInput));
    };
    // SAFETY: fallocate only reads its integer arguments; the fd is open for
    // writing and owned by `file` for the duration of the call, and a
    // failure (no space, no support) leaves the file as it was.
    #[allow(unsafe_code)]
    let done = unsafe { libc::fallocate(file.as_raw_fd(), 0, offset, len) };
    if done == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
pub(crate) fn reserve(_file: &File, _offset: u64, _len: u64) -> std::io::Result<()> {
    Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
}

/// Starts writing `file`'s dirty pages back without waiting (Linux;
/// elsewhere a no-op). A hint: errors surface in the next `sync_data`.
pub(crate) fn start_writeback(file: &File) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        // SAFETY: sync_file_range only reads its integer arguments; the fd
        // is owned by `file`, open for the duration of the call.
        #[allow(unsafe_code)]
        unsafe {
            libc::sync_file_range(file.as_raw_fd(), 0, 0, libc::SYNC_FILE_RANGE_WRITE);
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = file;
}
