//! Import's temporary files: a scratch directory removed on drop (success,
//! error return or panic alike), arrays spilled front to back and mapped back,
//! zeroed scratch arrays in memory or mapped, and an external merge sort.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use bytemuck::Pod;
use rayon::prelude::*;

use super::ImportError;
use super::budget::Budget;
use crate::store::{MappedFile, MappedMut};

/// A directory for temporary files, removed with everything in it on drop.
pub(super) struct Scratch {
    dir: PathBuf,
}

impl Scratch {
    /// Creates `parent/.NAME.scratch-PID` (an old one of the same name, left
    /// by a killed run with this pid, is removed first).
    pub(super) fn create(parent: &Path, name: &str) -> Result<Scratch, ImportError> {
        let dir = parent.join(format!(".{name}.scratch-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).map_err(|e| ImportError::io(&dir, e))?;
        Ok(Scratch { dir })
    }

    pub(super) fn dir(&self) -> &Path {
        &self.dir
    }

    pub(super) fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn create(path: &Path) -> Result<File, ImportError> {
    File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)
        .map_err(|e| ImportError::io(path, e))
}

/// An array of `T` written front to back into a file.
pub(super) struct SpillWriter<T> {
    path: PathBuf,
    w: BufWriter<File>,
    len: u64,
    _t: PhantomData<T>,
}

impl<T: Pod> SpillWriter<T> {
    pub(super) fn create(path: PathBuf, buffer: usize) -> Result<SpillWriter<T>, ImportError> {
        let f = create(&path)?;
        Ok(SpillWriter {
            w: BufWriter::with_capacity(buffer, f),
            path,
            len: 0,
            _t: PhantomData,
        })
    }

    pub(super) fn push(&mut self, x: &T) -> Result<(), ImportError> {
        self.push_slice(std::slice::from_ref(x))
    }

    pub(super) fn push_slice(&mut self, xs: &[T]) -> Result<(), ImportError> {
        self.w
            .write_all(bytemuck::cast_slice(xs))
            .map_err(|e| ImportError::io(&self.path, e))?;
        self.len += xs.len() as u64;
        Ok(())
    }

    pub(super) fn len(&self) -> u64 {
        self.len
    }

    pub(super) fn finish(self) -> Result<Spilled<T>, ImportError> {
        let SpillWriter { path, w, len, .. } = self;
        w.into_inner()
            .map_err(|e| ImportError::io(&path, e.into_error()))?;
        Ok(Spilled {
            path,
            len,
            _t: PhantomData,
        })
    }
}

/// A finished spill file.
pub(super) struct Spilled<T> {
    path: PathBuf,
    len: u64,
    _t: PhantomData<T>,
}

impl<T: Pod> Spilled<T> {
    pub(super) fn len(&self) -> u64 {
        self.len
    }

    /// The array, memory-mapped.
    pub(super) fn map(&self) -> Result<MappedArray<T>, ImportError> {
        if self.len == 0 {
            return Ok(MappedArray {
                map: None,
                len: 0,
                _t: PhantomData,
            });
        }
        let map = MappedFile::open(&self.path)?;
        map.section::<T>(0, self.len as usize)?;
        map.advise_sequential();
        Ok(MappedArray {
            map: Some(map),
            len: self.len as usize,
            _t: PhantomData,
        })
    }

    pub(super) fn path(&self) -> &Path {
        &self.path
    }

    /// The file, for reading front to back.
    pub(super) fn open(&self) -> Result<File, ImportError> {
        File::open(&self.path).map_err(|e| ImportError::io(&self.path, e))
    }

    /// Deletes the file (the scratch directory's guard would, later).
    pub(super) fn remove(self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// A spilled array, mapped read-only.
pub(super) struct MappedArray<T> {
    map: Option<MappedFile>,
    len: usize,
    _t: PhantomData<T>,
}

impl<T: Pod> MappedArray<T> {
    pub(super) fn as_slice(&self) -> &[T] {
        match &self.map {
            None => &[],
            Some(m) => m.section(0, self.len).expect("checked when mapped"),
        }
    }
}

/// A zeroed array of `T` (alignment at most 8): in memory when the budget
/// holds it, else a mapped scratch file (sparse: only the pages written take
/// space).
pub(super) enum ScratchArray<T> {
    /// Words (zeroed by the allocator, not written) viewed as `len` of `T`.
    Memory(Vec<u64>, usize, PhantomData<T>),
    Mapped(MappedMut, usize),
}

impl<T: Pod> ScratchArray<T> {
    pub(super) fn zeroed(
        len: usize,
        budget: &Budget,
        scratch: &Scratch,
        name: &str,
    ) -> Result<ScratchArray<T>, ImportError> {
        let bytes = len * std::mem::size_of::<T>();
        if budget.holds(bytes as u64) || len == 0 {
            // `vec![0; k]` of a primitive is `calloc`: fresh zero pages.
            let words = vec![0u64; bytes.div_ceil(8)];
            return Ok(ScratchArray::Memory(words, len, PhantomData));
        }
        let path = scratch.path(name);
        let map = MappedMut::create(&path, bytes)?;
        // Unlinked at once: the map keeps the pages, and nothing is left
        // behind if the process dies.
        let _ = std::fs::remove_file(&path);
        Ok(ScratchArray::Mapped(map, len))
    }

    pub(super) fn as_mut_slice(&mut self) -> &mut [T] {
        let (bytes, len): (&mut [u8], usize) = match self {
            ScratchArray::Memory(v, len, _) => (bytemuck::cast_slice_mut(v), *len),
            ScratchArray::Mapped(m, len) => (m.bytes_mut(), *len),
        };
        bytemuck::cast_slice_mut(&mut bytes[..len * std::mem::size_of::<T>()])
    }
}

/// Runs merged at once (each an open file and a read buffer).
const MERGE_WAYS: usize = 128;

/// Sorts more items than memory holds: sorted runs of one buffer each are
/// spilled to scratch files and merged. With a single run nothing is written.
/// Items are totally ordered by `Ord`; equal items are indistinguishable, so
/// the result does not depend on the buffer size.
pub(super) struct ExternalSorter<'s, T> {
    scratch: &'s Scratch,
    name: &'static str,
    buf: Vec<T>,
    cap: usize,
    runs: Vec<Spilled<T>>,
    /// Run files created so far (names are never reused).
    created: usize,
    budget: Budget,
}

impl<'s, T: Pod + Ord + Send> ExternalSorter<'s, T> {
    pub(super) fn new(
        scratch: &'s Scratch,
        name: &'static str,
        budget: &Budget,
        expected: usize,
    ) -> ExternalSorter<'s, T> {
        let cap = budget.sort_items(std::mem::size_of::<T>());
        ExternalSorter {
            scratch,
            name,
            buf: Vec::with_capacity(cap.min(expected.max(1))),
            cap,
            runs: Vec::new(),
            created: 0,
            budget: *budget,
        }
    }

    pub(super) fn push(&mut self, x: T) -> Result<(), ImportError> {
        self.buf.push(x);
        if self.buf.len() >= self.cap {
            self.spill()?;
        }
        Ok(())
    }

    /// Runs spilled so far.
    #[cfg(test)]
    pub(super) fn runs(&self) -> usize {
        self.runs.len()
    }

    fn run_path(&mut self) -> PathBuf {
        self.created += 1;
        self.scratch
            .path(&format!("{}-run-{}", self.name, self.created))
    }

    fn spill(&mut self) -> Result<(), ImportError> {
        self.buf.par_sort_unstable();
        let mut w = SpillWriter::create(self.run_path(), self.budget.file_buffer(1))?;
        w.push_slice(&self.buf)?;
        self.runs.push(w.finish()?);
        self.buf.clear();
        Ok(())
    }

    /// Calls `f` on every item in ascending order.
    pub(super) fn for_each(
        mut self,
        mut f: impl FnMut(T) -> Result<(), ImportError>,
    ) -> Result<(), ImportError> {
        if self.runs.is_empty() {
            self.buf.par_sort_unstable();
            return self.buf.into_iter().try_for_each(f);
        }
        if !self.buf.is_empty() {
            self.spill()?;
        }
        self.buf = Vec::new();
        // Merge groups of runs into longer runs until one merge takes all.
        while self.runs.len() > MERGE_WAYS {
            let group: Vec<Spilled<T>> = self.runs.drain(..MERGE_WAYS).collect();
            let mut w = SpillWriter::create(self.run_path(), self.budget.file_buffer(1))?;
            merge(&group, &self.budget, |x| w.push(&x))?;
            group.into_iter().for_each(Spilled::remove);
            self.runs.push(w.finish()?);
        }
        merge(&self.runs, &self.budget, &mut f)?;
        std::mem::take(&mut self.runs)
            .into_iter()
            .for_each(Spilled::remove);
        Ok(())
    }
}

/// k-way merge of sorted runs.
fn merge<T: Pod + Ord>(
    runs: &[Spilled<T>],
    budget: &Budget,
    mut f: impl FnMut(T) -> Result<(), ImportError>,
) -> Result<(), ImportError> {
    let buffer = budget.file_buffer(runs.len());
    let mut readers = Vec::with_capacity(runs.len());
    for r in runs {
        let file = File::open(&r.path).map_err(|e| ImportError::io(&r.path, e))?;
        readers.push((BufReader::with_capacity(buffer, file), r.len, &r.path));
    }
    let next = |k: usize, readers: &mut [(BufReader<File>, u64, &PathBuf)]| {
        let (rd, left, path) = &mut readers[k];
        if *left == 0 {
            return Ok(None);
        }
        *left -= 1;
        let mut x = T::zeroed();
        rd.read_exact(bytemuck::bytes_of_mut(&mut x))
            .map_err(|e| ImportError::io(path.as_path(), e))?;
        Ok::<_, ImportError>(Some(x))
    };
    let mut heap = BinaryHeap::with_capacity(runs.len());
    for k in 0..readers.len() {
        if let Some(x) = next(k, &mut readers)? {
            heap.push(Reverse((x, k)));
        }
    }
    while let Some(Reverse((x, k))) = heap.pop() {
        f(x)?;
        if let Some(y) = next(k, &mut readers)? {
            heap.push(Reverse((y, k)));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;

    #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Pod, Zeroable)]
    #[repr(C)]
    struct Item {
        key: u64,
        id: u32,
        pad: u32,
    }

    #[test]
    fn external_sort_equals_in_memory_sort_for_any_buffer() {
        let dir = tempfile::tempdir().unwrap();
        let mut rand = crate::testing::xorshift(88172645463325252);
        let items: Vec<Item> = (0..40_000u32)
            .map(|id| {
                let state = rand();
                Item {
                    key: state % 5000,
                    id,
                    pad: 0,
                }
            })
            .collect();
        let mut want = items.clone();
        want.sort();
        for memory in [4 << 10, 64 << 10, 1 << 30] {
            let scratch = Scratch::create(dir.path(), "t").unwrap();
            let budget = Budget::new(Some(memory));
            let mut s = ExternalSorter::new(&scratch, "items", &budget, items.len());
            for &x in &items {
                s.push(x).unwrap();
            }
            let spilled = s.runs();
            let mut got = Vec::new();
            s.for_each(|x| {
                got.push(x);
                Ok(())
            })
            .unwrap();
            assert_eq!(got, want, "memory {memory}");
            assert_eq!(spilled > MERGE_WAYS, memory == 4 << 10, "{spilled} runs");
            let path = scratch.dir().to_path_buf();
            drop(scratch);
            assert!(!path.exists());
        }
    }
}
