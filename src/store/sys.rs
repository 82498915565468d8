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

/// Gives bytes `0..end` of `file` disk blocks before they are written
/// through a map, so that a full disk is an error here rather than a
/// SIGBUS at a mapped write into a hole: reserves them, or, where the file
/// system cannot, writes zeros over `keep..end` (the bytes before `keep`
/// hold data to keep). Fails with the OS's ENOSPC or EDQUOT on a full disk.
pub(crate) fn allocate(file: &File, keep: u64, end: u64) -> std::io::Result<()> {
    match reserve(file, 0, end) {
        Ok(()) => Ok(()),
        Err(e) if is_no_space(&e) => Err(e),
        Err(_) => {
            use std::os::unix::fs::FileExt;
            static ZEROS: [u8; 1 << 16] = [0; 1 << 16];
            let mut at = keep;
            while at < end {
                let n = (end - at).min(ZEROS.len() as u64) as usize;
                file.write_all_at(&ZEROS[..n], at)?;
                at += n as u64;
            }
            Ok(())
        }
    }
}

/// Whether `e` says the disk (or the user's quota) is full.
pub(crate) fn is_no_space(e: &std::io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::ENOSPC) | Some(libc::EDQUOT))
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
