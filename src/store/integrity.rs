//! What protects each byte of a store: the body checksum of the files
//! import writes, the store identity every file is bound to, and the full
//! scrub of `meshbands verify`.
//!
//! A sealed file's header carries, in p4, [`BODY_CRC`] | the CRC-32 of
//! every byte after the header (sections and padding alike), and in bytes
//! 56..60 the store's identity. The identity is derived from the body
//! checksums of the arrays import wrote, so importing the same mesh with
//! the same settings gives the same bytes, while a file of another store
//! (or another decomposition's levels, once bound) is refused. Files
//! written before stores were sealed have p4 = 0 and identity 0, and read
//! as they always did.

use std::path::Path;

use rayon::prelude::*;

use super::StoreError;
use super::header::{
    HEADER_LEN, Header, MAGIC_CSR, MAGIC_FACES, MAGIC_GEOM, MAGIC_GRID, MAGIC_ORDER,
    MAGIC_REFERENCE, MAGIC_RIM, MAGIC_VALUES,
};
use super::mapped::MappedFile;

/// Marks p4 as holding a body checksum (in its low 32 bits).
pub const BODY_CRC: u64 = 1 << 32;

/// CRC-32 of `bytes`, in parallel chunks combined in order (the same value
/// as one pass: crc32fast's combine).
pub fn body_crc(bytes: &[u8]) -> u32 {
    const CHUNK: usize = 4 << 20;
    bytes
        .par_chunks(CHUNK)
        .map(|c| {
            let mut h = crc32fast::Hasher::new();
            h.update(c);
            h
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold(crc32fast::Hasher::new(), |mut acc, h| {
            acc.combine(&h);
            acc
        })
        .finalize()
}

/// The files import seals, with their magic, in the order their checksums
/// make the identity (a file added later goes last, so that the stores
/// without it keep their identity).
pub const SEALED: [(&str, [u8; 8]); 9] = [
    ("csr.mb", MAGIC_CSR),
    ("geom.mb", MAGIC_GEOM),
    ("values.mb", MAGIC_VALUES),
    ("positions.mb", MAGIC_VALUES),
    ("order.mb", MAGIC_ORDER),
    ("faces.mb", MAGIC_FACES),
    ("reference.mb", MAGIC_REFERENCE),
    ("rim.mb", MAGIC_RIM),
    ("grid.mb", MAGIC_GRID),
];

/// The magic of the file whose bytes are `bytes` (a header this process
/// wrote).
pub(crate) fn magic_of(bytes: &[u8]) -> [u8; 8] {
    bytes[..8].try_into().expect("a header")
}

/// The magic of the sealed store file `name`.
pub(crate) fn magic_for(name: &str) -> [u8; 8] {
    SEALED
        .iter()
        .find(|(n, _)| *n == name)
        .map(|&(_, m)| m)
        .unwrap_or_else(|| panic!("{name} is not a sealed store file"))
}

/// Header `h` of a file whose body (the bytes after the header) is `body`,
/// sealed for store `id`: the body checksum in p4, the identity in bytes
/// 56..60.
pub fn sealed(h: Header, body: &[u8], id: u32) -> Header {
    let mut params = h.params;
    params[4] = BODY_CRC | body_crc(body) as u64;
    Header { params, ..h }.with_store(id)
}

/// Seals the store files of a store being built at `root`: each present
/// file of [`SEALED`] gets its body checksum and the store's identity,
/// which this returns. Made durable by the caller's commit.
pub fn seal_store(root: &Path) -> Result<u32, StoreError> {
    let mut sums = Vec::new();
    let mut present = Vec::new();
    for (name, magic) in SEALED {
        let path = root.join(name);
        if !path.exists() {
            continue;
        }
        let map = MappedFile::open(&path)?;
        let h = sealed(map.header(magic)?, &map.bytes()[HEADER_LEN..], 0);
        sums.extend_from_slice(name.as_bytes());
        sums.extend_from_slice(&h.params[4].to_le_bytes());
        present.push((path, h));
    }
    // Never 0, which means "not bound".
    let id = crc32fast::hash(&sums).max(1);
    for (path, h) in present {
        rewrite_header(&path, h.with_store(id))?;
    }
    Ok(id)
}

fn rewrite_header(path: &Path, h: Header) -> Result<(), StoreError> {
    use std::os::unix::fs::FileExt;
    let f = std::fs::File::options()
        .write(true)
        .open(path)
        .map_err(|e| StoreError::io(path, e))?;
    f.write_all_at(&h.encode(), 0)
        .and_then(|_| f.sync_data())
        .map_err(|e| StoreError::io(path, e))
}

/// Checks a sealed file's body against its checksum (files sealed by no
/// release, p4 = 0, pass).
pub fn check_body(path: &Path, h: &Header, bytes: &[u8]) -> Result<(), StoreError> {
    let p4 = h.params[4];
    if p4 & BODY_CRC == 0 {
        return Ok(());
    }
    let got = body_crc(&bytes[HEADER_LEN.min(bytes.len())..]);
    if got as u64 != p4 & 0xffff_ffff {
        return Err(StoreError::corrupt(
            path,
            format!(
                "bytes {HEADER_LEN}..{}: checksum mismatch (the file is damaged)",
                bytes.len()
            ),
        ));
    }
    Ok(())
}

/// Refuses a file whose header names store `found` in a store of identity
/// `id` (0: the store has none, and binds nothing).
pub fn check_identity(path: &Path, found: u32, id: u32) -> Result<(), StoreError> {
    if id != 0 && found != id {
        return Err(StoreError::corrupt(
            path,
            format!(
                "byte 56: belongs to store {found:08x}, not to this store ({id:08x}): a file from another store"
            ),
        ));
    }
    Ok(())
}
