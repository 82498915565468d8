//! An output file being written, whatever its format: created under a
//! temporary name beside its target, its vertex table reserved on disk and
//! memory-mapped (so callers fill it in any order without holding it in
//! anonymous memory), the faces streamed after it through the file, and
//! renamed into place by [`OutFile::finish`].

use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use memmap2::MmapMut;

use super::{ExportError, ValueType};
use crate::mesh::FaceView;
use crate::store::{allocate, map_writable};

/// Where one vertex property lives in an [`OutFile`]'s vertex table:
/// vertex `v`'s value is the `ty.bytes()` bytes at `at + v * stride`,
/// little-endian. No byte belongs to two columns of one file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Column {
    pub at: usize,
    pub stride: usize,
    pub ty: ValueType,
}

/// A file being written: the part before the vertex table and the table
/// itself (zeros until filled) are on disk, the table is mapped, and the
/// faces are still to come through its [`PendingFaces`].
///
/// Dropping an `OutFile` without [`OutFile::finish`] removes the temporary
/// file, so an interrupted write never leaves a file under the final name.
#[derive(Debug)]
pub struct OutFile {
    // Field order is drop order: unmap, close, then remove the temporary file.
    map: MmapMut,
    file: File,
    temp: TempPath,
    path: PathBuf,
    /// Byte range of the vertex table in `map`.
    table: Range<usize>,
    columns: Vec<Column>,
    /// The whole file's length, faces included: a file whose faces were
    /// not all written is not renamed into place.
    file_len: u64,
}

/// How a file's faces are encoded after its vertex table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum FaceEncoding {
    /// PLY records: a `uchar` corner count, then `int` indices.
    Ply,
    /// VTK XML appended blocks (connectivity, then offsets) of `int32`
    /// (`wide` false) or `int64` values, then the file's closing tags.
    Vtp { wide: bool },
}

/// A file's faces, still to be written after its vertex table.
#[derive(Debug)]
pub struct PendingFaces {
    file: File,
    at: u64,
    path: PathBuf,
    encoding: FaceEncoding,
}

impl OutFile {
    /// Creates `<dir>/.<name>.tmp-<pid>` for `path = <dir>/<name>`, writes
    /// `head`, reserves `table_bytes` of zeros after it and maps them;
    /// `faces_len` bytes of faces are to follow, encoded as `encoding`.
    ///
    /// The table is reserved rather than left as a hole so that a full disk
    /// is an error here, not a SIGBUS when a mapped page is first written.
    pub(super) fn create(
        path: &Path,
        head: &[u8],
        table_bytes: usize,
        columns: Vec<Column>,
        faces_len: u64,
        encoding: FaceEncoding,
    ) -> Result<(OutFile, PendingFaces), ExportError> {
        let io_err = |error| ExportError::Io {
            path: path.to_path_buf(),
            error,
        };
        let temp = TempPath::for_target(path).map_err(io_err)?;
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&temp.path)
            .map_err(io_err)?;
        // A later run's cleanup removes this file only if nothing holds it.
        crate::stale::claim(&file);
        write_head(&file, head, table_bytes).map_err(io_err)?;
        let at = (head.len() + table_bytes) as u64;
        let pending = PendingFaces {
            file: file.try_clone().map_err(io_err)?,
            at,
            path: path.to_path_buf(),
            encoding,
        };
        // The file is ours: it was just created under a temporary name in this
        // process and nothing else opens, truncates or resizes it while the map
        // lives (the map is dropped before the file is renamed or removed).
        let map = map_writable(&file).map_err(io_err)?;
        let out = OutFile {
            map,
            file,
            temp,
            path: path.to_path_buf(),
            table: head.len()..head.len() + table_bytes,
            columns,
            file_len: at + faces_len,
        };
        Ok((out, pending))
    }

    /// The vertex table's bytes; [`OutFile::columns`] says where each
    /// property's values are.
    pub fn table_mut(&mut self) -> &mut [u8] {
        &mut self.map[self.table.clone()]
    }

    /// One column per vertex property, in the order the properties were given.
    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// The path the file gets from [`OutFile::finish`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Byte offset of the vertex table in the file.
    pub(super) fn table_start(&self) -> usize {
        self.table.start
    }

    /// Flushes the map, syncs the file and renames it to its final path.
    pub fn finish(mut self) -> Result<(), ExportError> {
        let io_err = |error| ExportError::Io {
            path: self.path.clone(),
            error,
        };
        let len = self.file.metadata().map_err(io_err)?.len();
        if len != self.file_len {
            return Err(io_err(std::io::Error::other(format!(
                "{len} bytes written of {}: the faces are missing",
                self.file_len
            ))));
        }
        self.map.flush().map_err(io_err)?;
        self.file.sync_all().map_err(io_err)?;
        fs::rename(&self.temp.path, &self.path).map_err(io_err)?;
        self.temp.keep = true;
        // Make the rename itself durable; best effort, since some filesystems
        // refuse to sync a directory and the file is complete either way.
        if let Ok(dir) = File::open(parent_dir(&self.path)) {
            let _ = dir.sync_all();
        }
        Ok(())
    }
}

/// Writes `faces` after the vertex table of every file in `pending` (files
/// of one mesh in one format: the same bytes in each, so each chunk is
/// formatted once and written to all of them).
///
/// # Panics
///
/// If the files do not all encode faces the same way.
pub fn write_pending_faces(
    pending: &[PendingFaces],
    faces: FaceView<'_>,
) -> Result<(), ExportError> {
    let Some(first) = pending.first() else {
        return Ok(());
    };
    assert!(
        pending.iter().all(|p| p.encoding == first.encoding),
        "one face encoding for all files"
    );
    let mut sink = FaceSink {
        pending,
        buf: Vec::with_capacity(FaceSink::CHUNK + 1024),
        done: 0,
    };
    match first.encoding {
        FaceEncoding::Ply => super::ply::face_records(faces, &mut sink)?,
        FaceEncoding::Vtp { wide } => super::vtp::face_blocks(faces, wide, &mut sink)?,
    }
    sink.flush()
}

/// The face bytes of a [`write_pending_faces`] call, gathered into chunks
/// and written at the same place in every file.
pub(super) struct FaceSink<'p> {
    pending: &'p [PendingFaces],
    buf: Vec<u8>,
    done: u64,
}

impl FaceSink<'_> {
    const CHUNK: usize = 1 << 20;

    /// Appends `bytes`, writing them out once a chunk is full.
    pub(super) fn push(&mut self, bytes: &[u8]) -> Result<(), ExportError> {
        self.buf.extend_from_slice(bytes);
        if self.buf.len() >= Self::CHUNK {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), ExportError> {
        for p in self.pending {
            write_at(&p.file, &self.buf, p.at + self.done).map_err(|error| ExportError::Io {
                path: p.path.clone(),
                error,
            })?;
        }
        self.done += self.buf.len() as u64;
        self.buf.clear();
        Ok(())
    }
}

/// Writes the head and reserves `table_bytes` for the vertex table
/// (reading as zeros); the faces go after it.
fn write_head(file: &File, head: &[u8], table_bytes: usize) -> std::io::Result<()> {
    let mut w = BufWriter::with_capacity(1 << 20, file);
    w.write_all(head)?;
    // Reserving the blocks (instead of leaving a hole) means a full disk is
    // an error here, not a SIGBUS when a mapped page is first written; where
    // the file system cannot reserve, zeros are written instead.
    w.flush()?;
    drop(w);
    let head = head.len() as u64;
    allocate(file, head, head + table_bytes as u64)
}

/// A temporary file beside its target, removed on drop unless `keep` is set.
#[derive(Debug)]
struct TempPath {
    path: PathBuf,
    keep: bool,
}

impl TempPath {
    fn for_target(target: &Path) -> std::io::Result<TempPath> {
        let name = target.file_name().ok_or_else(|| {
            std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name")
        })?;
        let mut temp_name = std::ffi::OsString::from(".");
        temp_name.push(name);
        temp_name.push(format!(".tmp-{}", std::process::id()));
        Ok(TempPath {
            path: parent_dir(target).join(temp_name),
            keep: false,
        })
    }
}

impl Drop for TempPath {
    fn drop(&mut self) {
        if !self.keep {
            let _ = fs::remove_file(&self.path);
        }
    }
}

fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    }
}

/// Property names must be single non-empty ASCII tokens, each used once.
pub(super) fn check_props(path: &Path, props: &[&str]) -> Result<(), ExportError> {
    for (i, name) in props.iter().enumerate() {
        let token = !name.is_empty() && name.bytes().all(|b| b.is_ascii_graphic());
        if !token || props[..i].contains(name) {
            return Err(ExportError::PropertyName {
                path: path.to_path_buf(),
                name: name.to_string(),
            });
        }
    }
    Ok(())
}

/// Every face fits a `uchar` count and every index is a written vertex and an `int`.
pub(super) fn check_faces(
    path: &Path,
    vertex_count: usize,
    faces: FaceView<'_>,
) -> Result<(), ExportError> {
    let limit = vertex_count.min(i32::MAX as usize + 1);
    for f in 0..faces.len() {
        let corners = faces.face(f);
        if corners.len() > crate::mesh::MAX_FACE_CORNERS {
            return Err(ExportError::FaceTooLarge {
                path: path.to_path_buf(),
                face: f,
                corners: corners.len(),
            });
        }
        if let Some(&index) = corners.iter().find(|&&i| i as usize >= limit) {
            return Err(ExportError::FaceIndex {
                path: path.to_path_buf(),
                face: f,
                index,
                vertex_count,
            });
        }
    }
    Ok(())
}

/// Bytes `rows · row_bytes` (and so the table) as a `usize`, or the I/O
/// error of a file too large for this machine.
pub(super) fn table_bytes(
    path: &Path,
    rows: usize,
    row_bytes: usize,
) -> Result<usize, ExportError> {
    rows.checked_mul(row_bytes).ok_or_else(|| too_large(path))
}

/// The error of a file whose size does not fit this machine's `usize`.
pub(super) fn too_large(path: &Path) -> ExportError {
    ExportError::Io {
        path: path.to_path_buf(),
        error: std::io::ErrorKind::FileTooLarge.into(),
    }
}

#[cfg(unix)]
fn write_at(file: &File, bytes: &[u8], at: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::write_all_at(file, bytes, at)
}

#[cfg(not(unix))]
fn write_at(mut file: &File, bytes: &[u8], at: u64) -> std::io::Result<()> {
    use std::io::Seek;
    file.seek(std::io::SeekFrom::Start(at))?;
    file.write_all(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::FaceBuf;

    /// The `int64` face blocks a `.vtp` gets past 2^31 - 1 corners, on a
    /// small mesh: the same values as `int32`, 8 bytes each.
    #[test]
    fn wide_vtp_faces_are_int64_blocks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.bin");
        let mut faces = FaceBuf::new();
        faces.push(&[0, 1, 2, 3]);
        faces.push(&[3, 2, 4]);
        let file = File::create(&path).unwrap();
        let pending = PendingFaces {
            file,
            at: 5,
            path: path.clone(),
            encoding: FaceEncoding::Vtp { wide: true },
        };
        write_pending_faces(std::slice::from_ref(&pending), faces.view()).unwrap();
        let bytes = fs::read(&path).unwrap();
        let words: Vec<i64> = bytes[5..5 + 8 * 11]
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(words, [56, 0, 1, 2, 3, 3, 2, 4, 16, 4, 7]);
        assert_eq!(&bytes[5 + 88..], crate::export::vtp::TAIL.as_bytes());
    }
}
