//! The store's lock: one writer at a time (`decompose`, or `import --force`
//! replacing the store), as an advisory lock on `STORE/lock`.

use std::fs::File;
use std::io::Write;
use std::path::Path;

use super::StoreError;

/// Holds a store's lock file; the lock is released when this is dropped
/// (or the process dies, which is why a killed run never leaves it held).
pub struct StoreLock {
    _file: File,
}

/// Takes the lock of the store at `root`, creating its lock file, and
/// writes this process's id into it for whoever finds it held.
pub fn lock_store(root: &Path) -> Result<StoreLock, StoreError> {
    let path = super::StorePaths::new(root).lock();
    let mut file = File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(|e| StoreError::io(&path, e))?;
    try_lock(&file, root, &path)?;
    let _ = file.set_len(0);
    let _ = writeln!(file, "{}", std::process::id());
    Ok(StoreLock { _file: file })
}

fn try_lock(file: &File, root: &Path, path: &Path) -> Result<(), StoreError> {
    match file.try_lock() {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => Err(StoreError::Locked {
            path: root.to_path_buf(),
        }),
        Err(std::fs::TryLockError::Error(e)) => Err(StoreError::io(path, e)),
    }
}
