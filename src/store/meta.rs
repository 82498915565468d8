//! `manifest.mb` and `levels/decomp.mb`: the store's two metadata records,
//! bincode 2 payloads (serde) behind a store header with their length and
//! CRC-32. bincode is kept to these small records and pinned `>=2,<3`
//! (Cargo.toml); bulk arrays are raw little-endian so they can be mapped.

use std::path::Path;

use bincode::config::{Configuration, Fixint, LittleEndian, NoLimit};
use serde::{Deserialize, Serialize};

use super::StoreError;
use super::header::{HEADER_LEN, Header, MAGIC_META, OLDEST_SUPPORTED_VERSION, write_atomic};
use super::layout::LevelLayout;
use crate::vocab::{
    BoundaryPolicy, Field, LengthUnit, MeshStats, Scheme, VertexAreas, VertexOrder, WeightScheme,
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
    /// How import shared each triangle's area among its corners
    /// (`import --areas`), encoded after `recorded`; `None` in a manifest
    /// that ends before it, of a store imported before the choice existed,
    /// whose areas are barycentric.
    #[serde(skip)]
    pub areas: Option<VertexAreas>,
}

impl Manifest {
    /// The store's vertex areas (`geom.mb`, and those of the form that
    /// weight the bands' parameters): barycentric where none is recorded.
    pub fn vertex_areas(&self) -> VertexAreas {
        self.areas.unwrap_or(VertexAreas::Barycentric)
    }

    /// The manifest's format version: 2 for mixed areas, which a reader of
    /// version 1 would take for barycentric ones (it stops before the
    /// field), 1 otherwise, the bytes earlier releases read.
    fn version(&self) -> u32 {
        if self.vertex_areas() == VertexAreas::Mixed {
            MANIFEST_VERSION
        } else {
            1
        }
    }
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

/// The decomposition's parameters, fixed by the first `decompose` of a
/// store, except that a `gaussian` schedule grows: by longer cut-offs, and
/// by cut-offs a re-band inserts.
#[derive(Debug, Clone, PartialEq)]
pub struct Decomposition {
    pub scheme: Scheme,
    pub frame_rows: u64,
    /// Absolute error bound of every band against lossless details, when
    /// details are quantised.
    pub tolerance: Option<f64>,
    /// Which file holds each level, once a re-band inserted one.
    pub layout: LevelLayout,
}

/// `decomp.mb` version 1: a decomposition whose layout is the identity.
#[derive(Serialize, Deserialize)]
struct DecompositionV1 {
    scheme: Scheme,
    frame_rows: u64,
    tolerance: Option<f64>,
}

/// `decomp.mb` version 2: version 1's fields, then the level map.
#[derive(Serialize, Deserialize)]
struct DecompositionV2 {
    scheme: Scheme,
    frame_rows: u64,
    tolerance: Option<f64>,
    files: Vec<u32>,
    inserted: u32,
}

const META_MANIFEST: u32 = 1;
const META_DECOMPOSITION: u32 = 2;

/// The format version each metadata kind is written in and the newest it
/// reads; the header admits the newest of any kind (`header::versions`).
/// `manifest.mb` version 2 records mixed vertex areas (see
/// [`Manifest::version`]).
const MANIFEST_VERSION: u32 = 2;
/// `decomp.mb` version 2 adds the level map of re-banded stores. A reader
/// of version 1 would ignore it and open the wrong files, so a
/// decomposition whose map is the identity is written as version 1, the
/// bytes it always had, and stores never re-banded stay readable by
/// earlier releases.
const DECOMPOSITION_VERSION: u32 = 2;

/// The one bincode configuration of every metadata payload: little-endian,
/// integers at their full fixed width. Changing it changes the bytes of
/// `manifest.mb` and `decomp.mb` (FORMAT.md).
const BINCODE: Configuration<LittleEndian, Fixint, NoLimit> = bincode::config::standard()
    .with_little_endian()
    .with_fixed_int_encoding();

fn encode_meta<T: Serialize>(kind: u32, version: u32, value: &T, store: u32) -> Vec<u8> {
    let payload = bincode::serde::encode_to_vec(value, BINCODE).expect("in-memory encode");
    encode_payload(kind, version, payload, store)
}

fn encode_payload(kind: u32, version: u32, payload: Vec<u8>, store: u32) -> Vec<u8> {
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
    .with_version(version)
    .with_store(store);
    let mut out = h.encode().to_vec();
    out.extend_from_slice(&payload);
    out
}

/// The payload of the metadata file at `path`, of `kind` and at most
/// version `newest`, and its header.
fn meta_payload(path: &Path, kind: u32, newest: u32) -> Result<(Vec<u8>, Header), StoreError> {
    let bytes = std::fs::read(path).map_err(|e| StoreError::io(path, e))?;
    let h = Header::decode(&bytes, MAGIC_META, path)?;
    if h.flags != kind {
        return Err(StoreError::corrupt(
            path,
            format!("byte 12: metadata kind {} is not {kind}", h.flags),
        ));
    }
    if h.version > newest {
        return Err(StoreError::Version {
            path: path.to_path_buf(),
            found: h.version,
            oldest: OLDEST_SUPPORTED_VERSION,
            current: newest,
        });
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
    Ok((payload.to_vec(), h))
}

fn decode_payload<T: for<'de> Deserialize<'de>>(
    path: &Path,
    payload: &[u8],
) -> Result<T, StoreError> {
    decode_at(path, payload, HEADER_LEN).map(|(v, _)| v)
}

/// `T` from `payload`, which starts at byte `at` of the file (for the
/// message), and the bytes it took.
fn decode_at<T: for<'de> Deserialize<'de>>(
    path: &Path,
    payload: &[u8],
    at: usize,
) -> Result<(T, usize), StoreError> {
    bincode::serde::decode_from_slice(payload, BINCODE)
        .map_err(|e| StoreError::corrupt(path, format!("byte {at}: cannot decode: {e}")))
}

/// Writes `manifest.mb` of store `store` (its identity; 0 for none).
pub fn write_manifest(path: &Path, m: &Manifest, store: u32) -> Result<(), StoreError> {
    fn encode<T: Serialize>(v: &T) -> Vec<u8> {
        bincode::serde::encode_to_vec(v, BINCODE).expect("in-memory encode")
    }
    let mut payload = encode(m);
    payload.extend(encode(&m.recorded));
    if let Some(areas) = &m.areas {
        payload.extend(encode(areas));
    }
    write_atomic(
        path,
        &encode_payload(META_MANIFEST, m.version(), payload, store),
    )
}

pub fn read_manifest(path: &Path) -> Result<Manifest, StoreError> {
    read_manifest_and_id(path).map(|(m, _)| m)
}

/// The manifest and the store identity its header carries.
pub fn read_manifest_and_id(path: &Path) -> Result<(Manifest, u32), StoreError> {
    let (payload, h) = meta_payload(path, META_MANIFEST, MANIFEST_VERSION)?;
    let (mut m, mut used): (Manifest, usize) = decode_at(path, &payload, HEADER_LEN)?;
    if used < payload.len() {
        let (recorded, n) = decode_at(path, &payload[used..], HEADER_LEN + used)?;
        (m.recorded, used) = (recorded, used + n);
    }
    if used < payload.len() {
        m.areas = Some(decode_at(path, &payload[used..], HEADER_LEN + used)?.0);
    }
    if h.version != m.version() {
        return Err(StoreError::corrupt(
            path,
            format!(
                "byte 8: version {} for {} vertex areas, which are version {}",
                h.version,
                m.vertex_areas().name(),
                m.version()
            ),
        ));
    }
    Ok((m, h.store))
}

/// Writes `levels/decomp.mb`, bound to store `store`: version 1 while the
/// layout is the identity, else version 2.
pub fn write_decomposition(path: &Path, d: &Decomposition, store: u32) -> Result<(), StoreError> {
    let bytes = if d.layout.is_identity() {
        let v1 = DecompositionV1 {
            scheme: d.scheme.clone(),
            frame_rows: d.frame_rows,
            tolerance: d.tolerance,
        };
        encode_meta(META_DECOMPOSITION, 1, &v1, store)
    } else {
        let v2 = DecompositionV2 {
            scheme: d.scheme.clone(),
            frame_rows: d.frame_rows,
            tolerance: d.tolerance,
            files: d.layout.files.clone(),
            inserted: d.layout.inserted,
        };
        encode_meta(META_DECOMPOSITION, DECOMPOSITION_VERSION, &v2, store)
    };
    write_atomic(path, &bytes)
}

/// Reads `levels/decomp.mb`; `store`: the identity it must be bound to
/// (0 accepts any, as for stores without one).
pub fn read_decomposition(path: &Path, store: u32) -> Result<Decomposition, StoreError> {
    let (payload, h) = meta_payload(path, META_DECOMPOSITION, DECOMPOSITION_VERSION)?;
    super::integrity::check_identity(path, h.store, store)?;
    let d = if h.version >= 2 {
        let v: DecompositionV2 = decode_payload(path, &payload)?;
        Decomposition {
            scheme: v.scheme,
            frame_rows: v.frame_rows,
            tolerance: v.tolerance,
            layout: LevelLayout {
                files: v.files,
                inserted: v.inserted,
            },
        }
    } else {
        let v: DecompositionV1 = decode_payload(path, &payload)?;
        Decomposition {
            scheme: v.scheme,
            frame_rows: v.frame_rows,
            tolerance: v.tolerance,
            layout: LevelLayout::default(),
        }
    };
    if h.version >= 2 && d.layout.is_identity() {
        return Err(StoreError::corrupt(
            path,
            format!("byte {HEADER_LEN}: version 2 without a level map"),
        ));
    }
    d.check_layout(path)?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vocab::LengthUnit;

    fn gaussian(layout: LevelLayout) -> Decomposition {
        Decomposition {
            scheme: Scheme::Gaussian {
                cutoffs: vec![0.1, 0.2, 0.4],
                units: LengthUnit::Mm,
            },
            frame_rows: 65536,
            tolerance: None,
            layout,
        }
    }

    /// The identity layout is version 1, the payload version 1 always had;
    /// a level map is version 2, which reads back, and which earlier
    /// releases (newest metadata version 1) refuse rather than misread.
    #[test]
    fn a_level_map_makes_decomp_mb_version_2_and_the_identity_stays_version_1() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("decomp.mb");
        let plain = gaussian(LevelLayout::default());
        write_decomposition(&path, &plain, 7).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()), 1);
        let v1 = DecompositionV1 {
            scheme: plain.scheme.clone(),
            frame_rows: plain.frame_rows,
            tolerance: plain.tolerance,
        };
        assert_eq!(bytes, encode_meta(META_DECOMPOSITION, 1, &v1, 7));
        assert_eq!(read_decomposition(&path, 7).unwrap(), plain);

        let mapped = gaussian(LevelLayout {
            files: vec![1, 4, 3],
            inserted: 1,
        });
        write_decomposition(&path, &mapped, 7).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()), 2);
        assert_eq!(read_decomposition(&path, 7).unwrap(), mapped);
        match meta_payload(&path, META_DECOMPOSITION, 1) {
            Err(e @ StoreError::Version { .. }) => {
                assert!(
                    e.to_string().contains("use a later meshbands release"),
                    "{e}"
                )
            }
            other => panic!("a version 1 reader: {other:?}"),
        }

        // A map that does not fit the schedule is damage.
        let bad = gaussian(LevelLayout {
            files: vec![1, 1, 3],
            inserted: 1,
        });
        write_decomposition(&path, &bad, 7).unwrap();
        let e = read_decomposition(&path, 7).unwrap_err().to_string();
        assert!(e.contains("decomp.mb") && e.contains("level map"), "{e}");
    }

    /// A manifest of mixed areas is version 2, which readers of version 1
    /// (earlier releases) refuse rather than read as barycentric; one of
    /// barycentric areas, recorded or not, is version 1; a version that
    /// disagrees with the areas is damage; version 3 is newer than this
    /// release, though the metadata header admits it when a kind reaches it.
    #[test]
    fn mixed_areas_make_the_manifest_version_2_and_barycentric_ones_stay_version_1() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("manifest.mb");
        let mut m = Manifest {
            tool_version: "x".into(),
            source_path: "mesh.ply".into(),
            source_format: "ply".into(),
            source_bytes: 10,
            vertex_count: 3,
            face_count: 1,
            triangle_count: 1,
            field: Field::Xyz,
            origin: [0.0; 3],
            weights: WeightScheme::Cotan,
            boundary: BoundaryPolicy::Fixed,
            order: VertexOrder::Input,
            stats: MeshStats::default(),
            recorded: Recorded {
                units: Some(LengthUnit::Mm),
                source_sha256: None,
                source_mtime: Some(5),
            },
            areas: None,
        };
        let version = |path: &Path| {
            let bytes = std::fs::read(path).unwrap();
            u32::from_le_bytes(bytes[8..12].try_into().unwrap())
        };
        for (areas, want) in [
            (None, 1),
            (Some(VertexAreas::Barycentric), 1),
            (Some(VertexAreas::Mixed), 2),
        ] {
            m.areas = areas;
            write_manifest(&path, &m, 7).unwrap();
            assert_eq!(version(&path), want, "{areas:?}");
            assert_eq!(read_manifest_and_id(&path).unwrap(), (m.clone(), 7));
            let older = meta_payload(&path, META_MANIFEST, 1);
            assert_eq!(older.is_ok(), want == 1, "{areas:?}: {older:?}");
        }
        // Without the field, the payload is the one earlier releases wrote,
        // and the manifest reads as barycentric.
        m.areas = None;
        write_manifest(&path, &m, 7).unwrap();
        assert_eq!(
            read_manifest(&path).unwrap().vertex_areas(),
            VertexAreas::Barycentric
        );

        m.areas = Some(VertexAreas::Mixed);
        let mut payload = bincode::serde::encode_to_vec(&m, BINCODE).unwrap();
        payload.extend(bincode::serde::encode_to_vec(&m.recorded, BINCODE).unwrap());
        payload.extend(bincode::serde::encode_to_vec(VertexAreas::Mixed, BINCODE).unwrap());
        std::fs::write(&path, encode_payload(META_MANIFEST, 1, payload.clone(), 0)).unwrap();
        let e = read_manifest(&path).unwrap_err().to_string();
        assert!(
            e.contains("manifest.mb") && e.contains("version 1 for mixed"),
            "{e}"
        );

        // A version past both kinds' is refused by the header.
        let mut bytes = encode_payload(META_MANIFEST, 2, payload, 0);
        bytes[8] = 3;
        let crc = crc32fast::hash(&bytes[..60]);
        bytes[60..64].copy_from_slice(&crc.to_le_bytes());
        std::fs::write(&path, bytes).unwrap();
        match read_manifest(&path) {
            Err(StoreError::Version { found: 3, .. }) => {}
            other => panic!("version 3: {other:?}"),
        }
    }
}
