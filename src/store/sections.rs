//! Store files made of a header and sections at aligned offsets, written
//! front to back ([`SectionWriter`]) or mapped at their final size
//! ([`MappedSections`]), and opened read-only ([`SectionsFile`]).
//!
//! The streaming writers (these and those of csr.rs and faces.rs) exist for
//! meshes larger than memory: each writes exactly the bytes of the in-memory
//! writer of the same file (`write_sections`, `write_csr`, `write_faces`,
//! kept for the tests that compare them), without holding the arrays.

use std::path::{Path, PathBuf};

use super::StoreError;
use super::header::{AtomicFile, HEADER_LEN, Header, sync_dir, temp_name};
use super::mapped::{MappedFile, MappedMut, section_offsets};

/// Writes a store file whose section lengths (bytes) are known up front,
/// front to back: the bytes of `write_sections` without holding them.
pub struct SectionWriter {
    file: AtomicFile,
    w: std::io::BufWriter<std::fs::File>,
    offsets: Vec<usize>,
    lengths: Vec<usize>,
    section: usize,
    at: usize,
}

impl SectionWriter {
    pub fn create(
        dest: &Path,
        header: Header,
        lengths: &[usize],
    ) -> Result<SectionWriter, StoreError> {
        use std::io::Write;
        let file = AtomicFile::create(dest)?;
        let tmp = file.tmp_path().to_path_buf();
        let clone = file.file.try_clone().map_err(|e| StoreError::io(&tmp, e))?;
        let mut w = std::io::BufWriter::with_capacity(WRITE_BUF, clone);
        w.write_all(&header.encode())
            .map_err(|e| StoreError::io(&tmp, e))?;
        let (offsets, _) = section_offsets(lengths);
        Ok(SectionWriter {
            file,
            w,
            offsets,
            lengths: lengths.to_vec(),
            section: 0,
            at: HEADER_LEN,
        })
    }

    fn io(&self, e: std::io::Error) -> StoreError {
        StoreError::io(self.file.tmp_path(), e)
    }

    /// Zero bytes up to the start of section `s`.
    fn pad_to(&mut self, s: usize) -> Result<(), StoreError> {
        use std::io::Write;
        while self.at < self.offsets[s] {
            let k = (self.offsets[s] - self.at).min(ZEROS.len());
            self.w.write_all(&ZEROS[..k]).map_err(|e| self.io(e))?;
            self.at += k;
        }
        Ok(())
    }

    /// Appends to the sections in order, moving to the next one when the
    /// current one is full.
    pub fn write(&mut self, mut bytes: &[u8]) -> Result<(), StoreError> {
        use std::io::Write;
        while !bytes.is_empty() {
            let Some(&end) = self.lengths.get(self.section) else {
                let msg = "internal error: more bytes than the sections hold";
                return Err(StoreError::corrupt(self.file.tmp_path(), msg));
            };
            let end = self.offsets[self.section] + end;
            self.pad_to(self.section)?;
            let room = end - self.at;
            if room == 0 {
                self.section += 1;
                continue;
            }
            let k = room.min(bytes.len());
            self.w.write_all(&bytes[..k]).map_err(|e| self.io(e))?;
            self.at += k;
            bytes = &bytes[k..];
        }
        Ok(())
    }

    pub fn write_pod<T: bytemuck::Pod>(&mut self, values: &[T]) -> Result<(), StoreError> {
        self.write(bytemuck::cast_slice(values))
    }

    /// Checks every section is complete, syncs and renames into place.
    pub fn commit(mut self) -> Result<(), StoreError> {
        use std::io::Write;
        for s in self.section..self.lengths.len() {
            self.pad_to(s)?;
            if self.at != self.offsets[s] + self.lengths[s] {
                let msg = format!("internal error: section {s} incomplete");
                return Err(StoreError::corrupt(self.file.tmp_path(), msg));
            }
        }
        self.w.flush().map_err(|e| self.io(e))?;
        drop(self.w);
        self.file.commit()
    }
}

/// A store file created at its final size and mapped for writing in any
/// order (scatters such as vertex areas and the inverse permutation);
/// synced and renamed into place by [`MappedSections::commit`].
pub struct MappedSections {
    map: MappedMut,
    tmp: TempPath,
    dest: PathBuf,
    offsets: Vec<usize>,
    lengths: Vec<usize>,
}

impl MappedSections {
    pub fn create(
        dest: &Path,
        header: Header,
        lengths: &[usize],
    ) -> Result<MappedSections, StoreError> {
        let (offsets, end) = section_offsets(lengths);
        let tmp = TempPath::new(temp_name(dest, "tmp"));
        let _ = std::fs::remove_file(&tmp.path);
        let mut map = MappedMut::create(&tmp.path, end)?;
        map.bytes_mut()[..HEADER_LEN].copy_from_slice(&header.encode());
        Ok(MappedSections {
            map,
            tmp,
            dest: dest.to_path_buf(),
            offsets,
            lengths: lengths.to_vec(),
        })
    }

    /// Every section as a mutable slice of `T` (all sections of one type).
    pub fn sections_mut<T: bytemuck::Pod>(&mut self) -> Vec<&mut [T]> {
        let mut rest: &mut [u8] = &mut self.map.bytes_mut()[HEADER_LEN..];
        let mut at = HEADER_LEN;
        let mut out = Vec::with_capacity(self.offsets.len());
        for (&off, &len) in self.offsets.iter().zip(&self.lengths) {
            let (_, tail) = std::mem::take(&mut rest).split_at_mut(off - at);
            let (section, tail) = tail.split_at_mut(len);
            out.push(bytemuck::cast_slice_mut(section));
            rest = tail;
            at = off + len;
        }
        out
    }

    /// Every section as a slice of `T`.
    pub fn sections<T: bytemuck::Pod>(&self) -> Vec<&[T]> {
        self.offsets
            .iter()
            .zip(&self.lengths)
            .map(|(&off, &len)| bytemuck::cast_slice(&self.map.bytes()[off..off + len]))
            .collect()
    }

    /// Replaces the header (for counts known only once the sections are
    /// filled).
    pub fn set_header(&mut self, header: Header) {
        self.map.bytes_mut()[..HEADER_LEN].copy_from_slice(&header.encode());
    }

    /// Seals the file for store `store`: its header gets the body checksum
    /// and the store's identity (see `store::integrity`).
    pub fn seal(&mut self, store: u32) {
        let bytes = self.map.bytes();
        let h = Header::decode(bytes, super::integrity::magic_of(bytes), &self.tmp.path)
            .expect("a header this writer wrote");
        self.set_header(super::integrity::sealed(h, &bytes[HEADER_LEN..], store));
    }

    /// Renames the file into place without making it durable, for files
    /// whose readers check them (a torn one after a power loss is refused,
    /// not read).
    pub fn commit_unsynced(mut self) -> Result<(), StoreError> {
        drop(self.map);
        std::fs::rename(&self.tmp.path, &self.dest).map_err(|e| StoreError::io(&self.dest, e))?;
        self.tmp.keep = true;
        Ok(())
    }

    /// Syncs the file, renames it into place and syncs the directory.
    pub fn commit(self) -> Result<(), StoreError> {
        self.map.sync()?;
        let dest = self.dest.clone();
        self.commit_unsynced()?;
        sync_dir(&dest);
        Ok(())
    }
}

/// A finished store file opened read-only, its sections located by their
/// lengths (checked against the file size).
pub struct SectionsFile {
    map: MappedFile,
    offsets: Vec<usize>,
    lengths: Vec<usize>,
}

impl SectionsFile {
    pub fn open(
        path: &Path,
        magic: [u8; 8],
        lengths: &[usize],
    ) -> Result<SectionsFile, StoreError> {
        let map = MappedFile::open(path)?;
        map.header(magic)?;
        let (offsets, end) = section_offsets(lengths);
        if map.bytes().len() < end {
            return Err(StoreError::corrupt(
                path,
                format!(
                    "file is {} bytes, its sections need {end}",
                    map.bytes().len()
                ),
            ));
        }
        Ok(SectionsFile {
            map,
            offsets,
            lengths: lengths.to_vec(),
        })
    }

    pub fn section<T: bytemuck::Pod>(&self, i: usize) -> &[T] {
        let size = std::mem::size_of::<T>();
        self.map
            .section(self.offsets[i], self.lengths[i] / size)
            .expect("checked on open")
    }

    pub fn advise_sequential(&self) {
        self.map.advise_sequential();
    }

    /// The file's header, checked to be of kind `magic`.
    pub(super) fn header(&self, magic: [u8; 8]) -> Result<Header, StoreError> {
        self.map.header(magic)
    }
}

/// A path removed on drop unless kept.
pub(super) struct TempPath {
    pub(super) path: PathBuf,
    pub(super) keep: bool,
}

impl TempPath {
    pub(super) fn new(path: PathBuf) -> TempPath {
        TempPath { path, keep: false }
    }
}

impl Drop for TempPath {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

pub(super) fn create_rw(path: &Path) -> Result<std::fs::File, StoreError> {
    std::fs::File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)
        .map_err(|e| StoreError::io(path, e))
}

pub(super) const WRITE_BUF: usize = 1 << 20;
const ZEROS: [u8; 64] = [0; 64];

#[cfg(test)]
/// Writes a file made of a header and the given sections, atomically.
pub(super) fn write_sections(
    dest: &Path,
    header: Header,
    sections: &[&[u8]],
) -> Result<(), StoreError> {
    use std::io::Write;
    let lengths: Vec<usize> = sections.iter().map(|s| s.len()).collect();
    let (offsets, _) = section_offsets(&lengths);
    let mut f = AtomicFile::create(dest)?;
    let tmp = f.tmp_path().to_path_buf();
    let mut w = std::io::BufWriter::with_capacity(1 << 20, &mut f.file);
    let mut at = HEADER_LEN;
    w.write_all(&header.encode())
        .map_err(|e| StoreError::io(&tmp, e))?;
    for (s, &off) in sections.iter().zip(&offsets) {
        w.write_all(&vec![0u8; off - at])
            .map_err(|e| StoreError::io(&tmp, e))?;
        w.write_all(s).map_err(|e| StoreError::io(&tmp, e))?;
        at = off + s.len();
    }
    w.flush().map_err(|e| StoreError::io(&tmp, e))?;
    drop(w);
    f.commit()
}
