//! The 64-byte header every store file starts with, and the atomic-write helper.

use std::fs::File;
use std::io::Write;
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use super::StoreError;

/// Format version of the kinds of file whose meaning has not changed since
/// the first format: every kind but `rim.mb` (see `versions`, FORMAT.md
/// "Versions").
pub const FORMAT_VERSION: u32 = 1;
/// Oldest format version this release reads, of every kind of file.
pub const OLDEST_SUPPORTED_VERSION: u32 = 1;
/// `rim.mb` version 2: p3 holds the reach, beyond which distances are
/// `+inf`. A reader of version 1 would take those vertices for far from
/// the rim; version 1 files read the same (their p3 is 0, the whole march,
/// or the reach where a build before the bump wrote one).
const RIM_VERSION: u32 = 2;
/// Detail level version 2: the trailer's checksum covers the codec's
/// parameters (the quantisation step) as well as the frame index. A reader
/// of version 1 would refuse such a file as damaged; version 1 files read
/// the same.
const LEVEL_VERSION: u32 = 2;
/// The newest version of any metadata kind: `decomp.mb` version 2 holds
/// the level map of a re-banded store, `manifest.mb` version 2 records
/// mixed vertex areas; `meta.rs` checks each kind against its own.
const META_VERSION: u32 = 2;

/// Bytes in a header; data sections start here and every section starts on a
/// multiple of `ALIGN`.
pub const HEADER_LEN: usize = 64;
pub const ALIGN: usize = 64;

pub const MAGIC_META: [u8; 8] = *b"MBMETA\0\0";
pub const MAGIC_CSR: [u8; 8] = *b"MBCSR\0\0\0";
pub const MAGIC_GEOM: [u8; 8] = *b"MBGEOM\0\0";
pub const MAGIC_VALUES: [u8; 8] = *b"MBVALS\0\0";
pub const MAGIC_ORDER: [u8; 8] = *b"MBORDER\0";
pub const MAGIC_FACES: [u8; 8] = *b"MBFACES\0";
pub const MAGIC_LEVEL: [u8; 8] = *b"MBLEVEL\0";
pub const MAGIC_REFERENCE: [u8; 8] = *b"MBREF\0\0\0";
pub const MAGIC_RIM: [u8; 8] = *b"MBRIM\0\0\0";
pub const MAGIC_GRID: [u8; 8] = *b"MBGRID\0\0";

/// The versions of each kind of file: this release writes the last and
/// reads the whole range. A kind's version is bumped when a reader of the
/// previous one would misread the file, not only when its layout changes.
fn versions(magic: [u8; 8]) -> RangeInclusive<u32> {
    match magic {
        MAGIC_RIM => OLDEST_SUPPORTED_VERSION..=RIM_VERSION,
        MAGIC_LEVEL => OLDEST_SUPPORTED_VERSION..=LEVEL_VERSION,
        MAGIC_META => OLDEST_SUPPORTED_VERSION..=META_VERSION,
        MAGIC_CSR | MAGIC_GEOM | MAGIC_VALUES | MAGIC_ORDER | MAGIC_FACES | MAGIC_REFERENCE
        | MAGIC_GRID => OLDEST_SUPPORTED_VERSION..=FORMAT_VERSION,
        _ => panic!(
            "no format version for magic {:?}",
            String::from_utf8_lossy(&magic)
        ),
    }
}

/// The fixed header: magic, version, flags, five kind-specific u64 parameters,
/// the identity of the store the file belongs to, and a CRC-32 of the first
/// 60 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub magic: [u8; 8],
    pub version: u32,
    pub flags: u32,
    pub params: [u64; 5],
    /// Bytes 56..60: the store's identity (see `store::integrity`); 0 in
    /// files written before stores had one, and until a file is sealed.
    pub store: u32,
}

impl Header {
    pub fn new(magic: [u8; 8], flags: u32, params: [u64; 5]) -> Self {
        Header {
            magic,
            version: *versions(magic).end(),
            flags,
            params,
            store: 0,
        }
    }

    /// The same header at format version `version` (for kinds that share
    /// a magic but not a version: the metadata files).
    pub fn with_version(self, version: u32) -> Self {
        Header { version, ..self }
    }

    /// The same header, bound to store `id`.
    pub fn with_store(self, id: u32) -> Self {
        Header { store: id, ..self }
    }

    pub fn encode(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..8].copy_from_slice(&self.magic);
        b[8..12].copy_from_slice(&self.version.to_le_bytes());
        b[12..16].copy_from_slice(&self.flags.to_le_bytes());
        for (i, p) in self.params.iter().enumerate() {
            b[16 + 8 * i..24 + 8 * i].copy_from_slice(&p.to_le_bytes());
        }
        b[56..60].copy_from_slice(&self.store.to_le_bytes());
        let crc = crc32fast::hash(&b[0..60]);
        b[60..64].copy_from_slice(&crc.to_le_bytes());
        b
    }

    /// Decodes and checks a header: length, magic, checksum, and the version
    /// range of its kind.
    pub fn decode(bytes: &[u8], expect: [u8; 8], path: &Path) -> Result<Header, StoreError> {
        let corrupt = |msg: String| StoreError::Corrupt {
            path: path.to_path_buf(),
            msg,
        };
        if bytes.len() < HEADER_LEN {
            return Err(corrupt(format!(
                "byte 0: file is {} bytes, shorter than its {HEADER_LEN}-byte header",
                bytes.len()
            )));
        }
        let magic: [u8; 8] = bytes[0..8].try_into().expect("8 bytes");
        if magic != expect {
            return Err(corrupt(format!(
                "byte 0: magic {:?} is not {:?}: not a meshbands {} file",
                String::from_utf8_lossy(&magic),
                String::from_utf8_lossy(&expect),
                kind_name(expect)
            )));
        }
        let stored_crc = u32::from_le_bytes(bytes[60..64].try_into().expect("4 bytes"));
        if crc32fast::hash(&bytes[0..60]) != stored_crc {
            return Err(corrupt("byte 60: header checksum mismatch".into()));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if !versions(expect).contains(&version) {
            return Err(StoreError::Version {
                path: path.to_path_buf(),
                found: version,
                oldest: *versions(expect).start(),
                current: *versions(expect).end(),
            });
        }
        let flags = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes"));
        let mut params = [0u64; 5];
        for (i, p) in params.iter_mut().enumerate() {
            *p = u64::from_le_bytes(bytes[16 + 8 * i..24 + 8 * i].try_into().expect("8 bytes"));
        }
        Ok(Header {
            magic,
            version,
            flags,
            params,
            store: u32::from_le_bytes(bytes[56..60].try_into().expect("4 bytes")),
        })
    }
}

fn kind_name(magic: [u8; 8]) -> &'static str {
    match magic {
        MAGIC_META => "metadata",
        MAGIC_CSR => "CSR",
        MAGIC_GEOM => "geometry",
        MAGIC_VALUES => "values",
        MAGIC_ORDER => "vertex order",
        MAGIC_FACES => "faces",
        MAGIC_LEVEL => "detail level",
        MAGIC_REFERENCE => "reference",
        MAGIC_RIM => "rim distance",
        MAGIC_GRID => "grid",
        _ => "store",
    }
}

/// Rounds `n` up to the next multiple of `ALIGN`.
pub fn align_up(n: usize) -> usize {
    n.div_ceil(ALIGN) * ALIGN
}

/// A temporary file beside its final name; renamed into place by
/// [`AtomicFile::commit`], removed if dropped uncommitted.
pub struct AtomicFile {
    pub file: File,
    tmp: PathBuf,
    dest: PathBuf,
    committed: bool,
}

impl AtomicFile {
    pub fn create(dest: &Path) -> Result<AtomicFile, StoreError> {
        let tmp = temp_name(dest, "tmp");
        let file = File::options()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)
            .map_err(|e| StoreError::io(&tmp, e))?;
        Ok(AtomicFile {
            file,
            tmp,
            dest: dest.to_path_buf(),
            committed: false,
        })
    }

    pub fn tmp_path(&self) -> &Path {
        &self.tmp
    }

    /// `sync_data`, then rename over the destination.
    pub fn commit(mut self) -> Result<(), StoreError> {
        self.file
            .flush()
            .and_then(|_| self.file.sync_data())
            .map_err(|e| StoreError::io(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.dest).map_err(|e| StoreError::io(&self.dest, e))?;
        self.committed = true;
        sync_dir(&self.dest);
        Ok(())
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// The temporary name of `dest` beside it, `.NAME.WHAT-PID`: hidden, and
/// recognisable as this process's for cleanup.
pub fn temp_name(dest: &Path, what: &str) -> PathBuf {
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    dest.with_file_name(format!(".{name}.{what}-{}", std::process::id()))
}

/// Makes a rename durable. Errors are ignored: some file systems refuse to
/// open a directory, and the rename itself already happened.
pub fn sync_dir(path: &Path) {
    if let Some(dir) = path.parent()
        && let Ok(d) = File::open(dir)
    {
        let _ = d.sync_all();
    }
}

/// Writes `bytes` to `dest` atomically.
pub fn write_atomic(dest: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let mut f = AtomicFile::create(dest)?;
    f.file
        .write_all(bytes)
        .map_err(|e| StoreError::io(f.tmp_path(), e))?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_round_trips_and_detects_damage() {
        let h = Header::new(MAGIC_CSR, 7, [1, 2, 3, 4, u64::MAX]);
        let mut b = h.encode();
        let p = Path::new("x.mb");
        assert_eq!(Header::decode(&b, MAGIC_CSR, p).unwrap(), h);
        assert!(Header::decode(&b, MAGIC_FACES, p).is_err());
        b[20] ^= 1;
        let e = Header::decode(&b, MAGIC_CSR, p).unwrap_err().to_string();
        assert!(e.contains("checksum") && e.contains("x.mb"), "{e}");
        assert!(Header::decode(&b[..10], MAGIC_CSR, p).is_err());
    }

    /// A header of `magic` claiming `version`, checksum and all.
    fn with_version(magic: [u8; 8], version: u32) -> [u8; HEADER_LEN] {
        Header {
            version,
            ..Header::new(magic, 0, [5, 0, 0, 0, 0])
        }
        .encode()
    }

    #[test]
    fn each_kind_writes_its_version_and_reads_its_range() {
        let p = Path::new("store/rim.mb");
        assert_eq!(Header::new(MAGIC_RIM, 0, [0; 5]).version, 2);
        assert_eq!(Header::new(MAGIC_CSR, 0, [0; 5]).version, 1);
        for v in [1, 2] {
            let h = Header::decode(&with_version(MAGIC_RIM, v), MAGIC_RIM, p).unwrap();
            assert_eq!(h.version, v);
        }
        for (magic, v) in [
            (MAGIC_RIM, 3),
            (MAGIC_RIM, 0),
            (MAGIC_CSR, 2),
            (MAGIC_META, 3),
        ] {
            match Header::decode(&with_version(magic, v), magic, p) {
                Err(e @ StoreError::Version { .. }) => {
                    let msg = e.to_string();
                    assert!(
                        msg.contains("store/rim.mb") && msg.contains(&format!("version {v}")),
                        "{msg}"
                    );
                    // A newer file asks for a newer release; the range is the kind's.
                    let newer = v > *versions(magic).end();
                    assert_eq!(
                        msg.contains("use a later meshbands release"),
                        newer,
                        "{msg}"
                    );
                    let range = versions(magic);
                    assert!(
                        msg.contains(&format!("{}..={}", range.start(), range.end())),
                        "{msg}"
                    );
                }
                other => panic!(
                    "{:?} version {v}: {other:?}",
                    String::from_utf8_lossy(&magic)
                ),
            }
        }
    }
}
