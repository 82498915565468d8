//! `manifest.mb` and `levels/decomp.mb`: the store's two metadata records,
//! bincode 2 payloads (serde) behind a store header with their length and
//! CRC-32. bincode is kept to these small records and pinned `>=2,<3`
//! (Cargo.toml); bulk arrays are raw little-endian so they can be mapped.

use std::path::Path;

use bincode::config::{Configuration, Fixint, LittleEndian, NoLimit};
use serde::{Deserialize, Serialize};

use super::StoreError;
use super::header::{HEADER_LEN, Header, MAGIC_META, write_atomic};
use crate::vocab::{
    BoundaryPolicy, Field, LengthUnit, MeshStats, Scheme, VertexOrder, WeightScheme,
};

/// The store's description, written once by import.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub tool_version: String,
    pub source_path: String,
    pub source_format: String,
    pub source_bytes: u64,
    pub vertex_count: u64,
    pub face_count: u64,
    pub triangle_count: u64,
    pub field: Field,
    /// Subtracted from positions at import (the bounding-box centre) so that
    /// relaxation works on small numbers wherever the mesh lies; added back on
    /// output. Zero for scalar fields' values.
    pub origin: [f64; 3],
    pub weights: WeightScheme,
    pub boundary: BoundaryPolicy,
    pub order: VertexOrder,
    pub stats: MeshStats,
    /// Encoded after `stats`, where readers that predate it stop reading
    /// (FORMAT.md): a manifest without it reads as `Recorded::default()`.
    #[serde(skip)]
    pub recorded: Recorded,
}

/// What import learned of the source beyond the mesh, appended to the
/// manifest's payload.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Recorded {
    /// What one mesh unit is (`import --units`, or the source's own);
    /// `None` for stores imported before units were recorded.
    pub units: Option<LengthUnit>,
    /// SHA-256 of the source file's bytes, lower-case hex; `None` for a
    /// mesh that was not read from a file, or for older stores.
    pub source_sha256: Option<String>,
    /// The source file's modification time, seconds since the Unix epoch.
    pub source_mtime: Option<i64>,
}

/// The decomposition's parameters, fixed by the first `decompose` of a store.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decomposition {
    pub scheme: Scheme,
    pub frame_rows: u64,
    /// Absolute error bound of every band against lossless details, when
    /// details are quantised.
    pub tolerance: Option<f64>,
}

const META_MANIFEST: u32 = 1;
const META_DECOMPOSITION: u32 = 2;

/// The one bincode configuration of every metadata payload: little-endian,
/// integers at their full fixed width. Changing it changes the bytes of
/// `manifest.mb` and `decomp.mb` (FORMAT.md).
const BINCODE: Configuration<LittleEndian, Fixint, NoLimit> = bincode::config::standard()
    .with_little_endian()
    .with_fixed_int_encoding();

fn encode_meta<T: Serialize>(kind: u32, value: &T, store: u32) -> Vec<u8> {
    let payload = bincode::serde::encode_to_vec(value, BINCODE).expect("in-memory encode");
    encode_payload(kind, payload, store)
}

fn encode_payload(kind: u32, payload: Vec<u8>, store: u32) -> Vec<u8> {
    let h = Header::new(
        MAGIC_META,
        kind,
        [
            payload.len() as u64,
            crc32fast::hash(&payload) as u64,
            0,
            0,
            0,
        ],
    )
    .with_store(store);
    let mut out = h.encode().to_vec();
    out.extend_from_slice(&payload);
    out
}

fn decode_meta<T: for<'de> Deserialize<'de>>(
    path: &Path,
    kind: u32,
) -> Result<(T, u32), StoreError> {
    let (bytes, store) = meta_payload(path, kind)?;
    let (v, _) = decode_at(&bytes, HEADER_LEN, path)?;
    Ok((v, store))
}

/// `T` from the payload bytes at `at` (a file offset, for the message), and
/// the bytes it took.
fn decode_at<T: for<'de> Deserialize<'de>>(
    payload: &[u8],
    at: usize,
    path: &Path,
) -> Result<(T, usize), StoreError> {
    bincode::serde::decode_from_slice(payload, BINCODE)
        .map_err(|e| StoreError::corrupt(path, format!("byte {at}: cannot decode: {e}")))
}

/// A metadata file's checked payload and store identity.
fn meta_payload(path: &Path, kind: u32) -> Result<(Vec<u8>, u32), StoreError> {
    let bytes = std::fs::read(path).map_err(|e| StoreError::io(path, e))?;
    let h = Header::decode(&bytes, MAGIC_META, path)?;
    if h.flags != kind {
        return Err(StoreError::corrupt(
            path,
            format!("byte 12: metadata kind {} is not {kind}", h.flags),
        ));
    }
    let len = h.params[0] as usize;
    let payload = bytes
        .get(HEADER_LEN..HEADER_LEN.saturating_add(len))
        .ok_or_else(|| {
            StoreError::corrupt(
                path,
                format!("byte {HEADER_LEN}: payload of {len} bytes truncated"),
            )
        })?;
    if crc32fast::hash(payload) as u64 != h.params[1] {
        return Err(StoreError::corrupt(
            path,
            format!("byte {HEADER_LEN}: payload checksum mismatch"),
        ));
    }
    Ok((payload.to_vec(), h.store))
}

/// Writes `manifest.mb` of store `store` (its identity; 0 for none).
pub fn write_manifest(path: &Path, m: &Manifest, store: u32) -> Result<(), StoreError> {
    let mut payload = bincode::serde::encode_to_vec(m, BINCODE).expect("in-memory encode");
    payload.extend(bincode::serde::encode_to_vec(&m.recorded, BINCODE).expect("in-memory encode"));
    write_atomic(path, &encode_payload(META_MANIFEST, payload, store))
}

pub fn read_manifest(path: &Path) -> Result<Manifest, StoreError> {
    read_manifest_and_id(path).map(|(m, _)| m)
}

/// The manifest and the store identity its header carries.
pub fn read_manifest_and_id(path: &Path) -> Result<(Manifest, u32), StoreError> {
    let (payload, store) = meta_payload(path, META_MANIFEST)?;
    let (mut m, used): (Manifest, usize) = decode_at(&payload, HEADER_LEN, path)?;
    if used < payload.len() {
        m.recorded = decode_at(&payload[used..], HEADER_LEN + used, path)?.0;
    }
    Ok((m, store))
}

/// Writes `levels/decomp.mb`, bound to store `store`.
pub fn write_decomposition(path: &Path, d: &Decomposition, store: u32) -> Result<(), StoreError> {
    write_atomic(path, &encode_meta(META_DECOMPOSITION, d, store))
}

/// Reads `levels/decomp.mb`; `store`: the identity it must be bound to
/// (0 accepts any, as for stores without one).
pub fn read_decomposition(path: &Path, store: u32) -> Result<Decomposition, StoreError> {
    let (d, id) = decode_meta(path, META_DECOMPOSITION)?;
    super::integrity::check_identity(path, id, store)?;
    Ok(d)
}

/// Why `root` is not a store, or `None` if it is one: a directory whose
/// `manifest.mb` is a regular file starting with a valid metadata header of
/// the manifest kind. Any format version counts (a store of another release
/// is still a store), and only the 64 header bytes are read.
pub fn not_a_store(root: &Path) -> Result<Option<String>, StoreError> {
    use std::io::Read;
    let meta = match std::fs::metadata(root) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && root.is_symlink() => {
            return Ok(Some("a symbolic link to nothing".into()));
        }
        Err(e) => return Err(StoreError::io(root, e)),
    };
    if !meta.is_dir() {
        return Ok(Some(if meta.is_file() {
            "a file".into()
        } else {
            "not a directory".into()
        }));
    }
    let path = super::paths::StorePaths::new(root).manifest();
    match std::fs::metadata(&path) {
        Ok(m) if m.is_file() => {}
        Ok(_) => return Ok(Some("manifest.mb is not a regular file".into())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Some("a directory without manifest.mb".into()));
        }
        Err(e) => return Err(StoreError::io(&path, e)),
    }
    let mut head = Vec::with_capacity(HEADER_LEN);
    std::fs::File::open(&path)
        .and_then(|f| f.take(HEADER_LEN as u64).read_to_end(&mut head))
        .map_err(|e| StoreError::io(&path, e))?;
    match Header::decode(&head, MAGIC_META, &path) {
        Ok(h) if h.flags == META_MANIFEST => Ok(None),
        Ok(h) => Ok(Some(format!(
            "manifest.mb: byte 12: metadata kind {} is not a manifest's ({META_MANIFEST})",
            h.flags
        ))),
        Err(StoreError::Version { .. }) => Ok(None),
        Err(StoreError::Corrupt { msg, .. }) => Ok(Some(format!("manifest.mb: {msg}"))),
        Err(e) => Err(e),
    }
}
