//! Detail level files: one per level, frames of rows (f64 bits, lossless;
//! or quantised integers, bit-packed), a CRC-32 per frame and an index of
//! frames at the end.

use std::path::{Path, PathBuf};

use super::StoreError;
use super::codec::{CODEC_LOSSLESS, CODEC_QUANTIZED, Codec, RETIRED_CODECS};
use super::direct::{AlignedBytes, SequentialWriter};
use super::header::{AtomicFile, HEADER_LEN, Header, MAGIC_LEVEL};
use super::mapped::MappedFile;

const INDEX_ENTRY_LEN: usize = 16;
/// Frames of at least this many bytes start on a 4 KiB page of the file
/// (padding costs at most 6% there, and saves copying the frame).
const ALIGNED_FRAME: usize = 64 << 10;
const TRAILER_LEN: usize = 16;
const TRAILER_MAGIC: [u8; 4] = *b"MBLE";

/// Static description of a level file, from its header.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelShape {
    pub level: u32,
    pub rows: u64,
    pub width: u32,
    pub frame_rows: u64,
    pub codec: Codec,
}

impl LevelShape {
    /// About the size of a level file of this shape, for preallocation: 5
    /// bytes per value lossless, 1 quantised (5.1–5.7 and 0.9–1.1 measured on
    /// grids and scans at a tolerance of 1e-6 of the diagonal).
    pub fn typical_bytes(&self) -> u64 {
        let per_value = match self.codec {
            Codec::Lossless => 5,
            Codec::Quantized { .. } => 1,
        };
        self.rows * self.width as u64 * per_value
    }

    pub fn frame_count(&self) -> usize {
        self.rows.div_ceil(self.frame_rows) as usize
    }

    pub fn frame_range(&self, frame: usize) -> (usize, usize) {
        let r0 = frame as u64 * self.frame_rows;
        let r1 = (r0 + self.frame_rows).min(self.rows);
        (r0 as usize, r1 as usize)
    }

    fn header(&self) -> Header {
        Header::new(
            MAGIC_LEVEL,
            self.codec.id(),
            [
                self.level as u64,
                self.rows,
                self.width as u64,
                self.frame_rows,
                self.frame_count() as u64,
            ],
        )
    }
}

/// Rows per block of the frame codecs: a frame is its blocks in order.
pub use super::frame::BLOCK as FRAME_BLOCK;

/// A compressed frame ready to be appended.
pub struct EncodedFrame {
    pub bytes: AlignedBytes,
    pub crc: u32,
}

/// Encodes `values` (rows × `width`, row-major) as one frame of `codec`,
/// into `bytes` (a recycled buffer keeps its allocation).
pub fn encode_frame_into(
    values: &[f64],
    width: usize,
    codec: Codec,
    bytes: AlignedBytes,
) -> EncodedFrame {
    let mut frame = FrameEncoder::new(width, codec, bytes);
    frame.push(values);
    frame.finish()
}

/// A frame encoded piece by piece: every piece but the last must hold a
/// multiple of [`super::frame::BLOCK`] rows, and the frame is then bitwise
/// the one [`encode_frame_into`] makes of all the rows at once. Each piece's
/// bytes are checksummed as they are appended, while still in cache.
pub struct FrameEncoder {
    bytes: AlignedBytes,
    crc: crc32fast::Hasher,
    width: usize,
    codec: Codec,
    rows: usize,
}

impl FrameEncoder {
    /// `bytes`: a recycled buffer, cleared here, keeps its allocation.
    pub fn new(width: usize, codec: Codec, mut bytes: AlignedBytes) -> FrameEncoder {
        bytes.clear();
        FrameEncoder {
            bytes,
            crc: crc32fast::Hasher::new(),
            width,
            codec,
            rows: 0,
        }
    }

    pub fn push(&mut self, values: &[f64]) {
        // Checked always: a piece after a partial block would be read back
        // misaligned, a silently wrong level file.
        assert_eq!(
            self.rows % super::frame::BLOCK,
            0,
            "only the last piece may end inside a block"
        );
        let at = self.bytes.len();
        super::frame::encode(values, self.width, self.codec, &mut self.bytes);
        self.crc.update(&self.bytes.as_slice()[at..]);
        self.rows += values.len() / self.width;
    }

    pub fn finish(self) -> EncodedFrame {
        EncodedFrame {
            bytes: self.bytes,
            crc: self.crc.finalize(),
        }
    }
}

/// Decodes one frame's bytes (without its checksum check) into `out`.
pub fn decode_frame(
    bytes: &[u8],
    width: usize,
    codec: Codec,
    out: &mut [f64],
) -> Result<(), String> {
    super::frame::decode(bytes, width, codec, out)
}

/// Appends frames in order, then writes the index and trailer and renames the
/// file into place.
pub struct LevelWriter {
    file: AtomicFile,
    out: SequentialWriter,
    shape: LevelShape,
    index: Vec<u8>,
    at: u64,
    frames: usize,
    /// The buffer of the last frame copied into the stage, to be reused.
    spare: Option<AlignedBytes>,
}

impl LevelWriter {
    /// A level file of `shape` for store `store` (its identity).
    pub fn create(path: &Path, shape: LevelShape, store: u32) -> Result<LevelWriter, StoreError> {
        let file = AtomicFile::create(path)?;
        let mut out = SequentialWriter::open(file.tmp_path())
            .map_err(|e| StoreError::io(file.tmp_path(), e))?;
        let mut head = shape.header().with_store(store).encode().to_vec();
        head.extend_from_slice(&codec_params(shape.codec));
        out.write_all(&head)
            .map_err(|e| StoreError::io(file.tmp_path(), e))?;
        Ok(LevelWriter {
            file,
            out,
            shape,
            index: Vec::with_capacity(shape.frame_count() * INDEX_ENTRY_LEN),
            at: head.len() as u64,
            frames: 0,
            spare: None,
        })
    }

    /// Appends a frame. One of at least `ALIGNED_FRAME` bytes starts at
    /// the next page boundary (zeros fill the gap) and goes to the device
    /// straight from its buffer; a smaller one is copied on after the
    /// previous bytes, where padding would cost more than the copy.
    pub fn push(&mut self, frame: EncodedFrame) -> Result<(), StoreError> {
        let io = |e| StoreError::io(self.file.tmp_path(), e);
        let len = frame.bytes.len();
        let at = if len >= ALIGNED_FRAME {
            let at = self.out.align().map_err(io)?;
            self.at = self.out.write_pages(frame.bytes).map_err(io)?;
            at
        } else {
            let at = self.at;
            self.out.write_all(frame.bytes.as_slice()).map_err(io)?;
            self.spare = Some(frame.bytes);
            self.at += len as u64;
            at
        };
        self.index.extend_from_slice(&at.to_le_bytes());
        self.index.extend_from_slice(&(len as u32).to_le_bytes());
        self.index.extend_from_slice(&frame.crc.to_le_bytes());
        self.frames += 1;
        Ok(())
    }

    /// A frame buffer that has been written (cleared), if there is one, to
    /// encode a later frame into.
    pub fn spare(&mut self) -> Option<AlignedBytes> {
        let mut mine = self.spare.take();
        if let Some(b) = &mut mine {
            b.clear();
        }
        mine.or_else(|| self.out.spare())
    }

    /// Reserves about `bytes` of disk for the file (see
    /// `SequentialWriter::preallocate`).
    pub fn preallocate(&mut self, bytes: u64) {
        self.out.preallocate(bytes);
    }

    pub fn level(&self) -> u32 {
        self.shape.level
    }

    pub fn shape(&self) -> LevelShape {
        self.shape
    }

    /// Writes the index and trailer and makes the file durable under its
    /// final name. Returns the file's size.
    pub fn finish(self) -> Result<u64, StoreError> {
        let sealed = self.seal()?;
        let bytes = sealed.bytes;
        sealed.commit()?;
        Ok(bytes)
    }

    /// Writes the index and trailer; the file is complete but still under its
    /// temporary name until [`SealedLevel::commit`] (which may run on another
    /// thread, so that fsync overlaps the next level's work).
    pub fn seal(mut self) -> Result<SealedLevel, StoreError> {
        assert_eq!(self.frames, self.shape.frame_count(), "every frame pushed");
        let mut trailer = Vec::with_capacity(TRAILER_LEN);
        trailer.extend_from_slice(&self.at.to_le_bytes());
        trailer.extend_from_slice(&index_crc(self.shape.codec, &self.index).to_le_bytes());
        trailer.extend_from_slice(&TRAILER_MAGIC);
        let tmp = self.file.tmp_path().to_path_buf();
        self.out
            .write_all(&self.index)
            .map_err(|e| StoreError::io(&tmp, e))?;
        self.out
            .write_all(&trailer)
            .map_err(|e| StoreError::io(&tmp, e))?;
        self.out.finish().map_err(|e| StoreError::io(&tmp, e))?;
        let bytes = self.at + (self.index.len() + TRAILER_LEN) as u64;
        Ok(SealedLevel {
            file: self.file,
            level: self.shape.level,
            bytes,
        })
    }
}

/// A complete level file waiting to be made durable and renamed into place.
pub struct SealedLevel {
    file: AtomicFile,
    pub level: u32,
    pub bytes: u64,
}

impl SealedLevel {
    /// fsync, then rename to the final name.
    pub fn commit(self) -> Result<(), StoreError> {
        self.file.commit()
    }
}

/// A level file opened for reading: header, trailer and index are checked on
/// open; each frame's checksum and length are checked when it is read.
pub struct LevelFile {
    map: MappedFile,
    pub shape: LevelShape,
    /// The store the level is bound to (0: none, as in version 1 files).
    pub store: u32,
    index: Vec<(u64, u32, u32)>,
}

impl LevelFile {
    pub fn open(path: &Path) -> Result<LevelFile, StoreError> {
        let map = MappedFile::open(path)?;
        let h = map.header(MAGIC_LEVEL)?;
        let corrupt = |msg: String| StoreError::Corrupt {
            path: path.to_path_buf(),
            msg,
        };
        let b = map.bytes();
        let codec = match h.flags {
            CODEC_LOSSLESS => Codec::Lossless,
            old if let Some((_, name)) = RETIRED_CODECS.iter().find(|(id, _)| *id == old) => {
                return Err(corrupt(format!(
                    "byte 12: codec {old} ({name}) is the layout of an earlier meshbands; decompose the store again"
                )));
            }
            CODEC_QUANTIZED => {
                let step = b
                    .get(HEADER_LEN..HEADER_LEN + 8)
                    .map(|s| f64::from_le_bytes(s.try_into().expect("8")))
                    .ok_or_else(|| {
                        corrupt(format!("byte {HEADER_LEN}: quantisation step missing"))
                    })?;
                if !(step.is_finite() && step > 0.0) {
                    return Err(corrupt(format!(
                        "byte {HEADER_LEN}: invalid quantisation step {step}"
                    )));
                }
                Codec::Quantized { step }
            }
            other => return Err(corrupt(format!("byte 12: unknown codec {other}"))),
        };
        let [level, rows, width, frame_rows, frame_count] = h.params;
        if frame_rows == 0 || !(1..=3).contains(&width) {
            return Err(corrupt(format!(
                "byte 16: invalid shape (width {width}, frame rows {frame_rows})"
            )));
        }
        let shape = LevelShape {
            level: level as u32,
            rows,
            width: width as u32,
            frame_rows,
            codec,
        };
        if shape.frame_count() as u64 != frame_count {
            return Err(corrupt(format!(
                "byte 48: frame count {frame_count} does not match {rows} rows in frames of {frame_rows}"
            )));
        }
        let index_len = frame_count as usize * INDEX_ENTRY_LEN;
        if b.len() < HEADER_LEN + index_len + TRAILER_LEN {
            return Err(corrupt(format!(
                "file is {} bytes, too short for {frame_count} frames (truncated)",
                b.len()
            )));
        }
        let t = &b[b.len() - TRAILER_LEN..];
        if t[12..16] != TRAILER_MAGIC {
            return Err(corrupt(format!(
                "byte {}: trailer missing (truncated or unfinished level file)",
                b.len() - TRAILER_LEN
            )));
        }
        let index_at = u64::from_le_bytes(t[0..8].try_into().expect("8")) as usize;
        let index_crc = u32::from_le_bytes(t[8..12].try_into().expect("4"));
        if index_at + index_len != b.len() - TRAILER_LEN {
            return Err(corrupt(format!(
                "byte {}: index offset {index_at} inconsistent with file size",
                b.len() - TRAILER_LEN
            )));
        }
        let raw = &b[index_at..index_at + index_len];
        // Version 2 covers the codec's parameters (a quantisation step)
        // too; version 1 covered the index alone.
        let covered = if h.version >= 2 {
            self::index_crc(codec, raw)
        } else {
            crc32fast::hash(raw)
        };
        if covered != index_crc {
            return Err(corrupt(format!(
                "byte {index_at}: frame index checksum mismatch"
            )));
        }
        let mut index = Vec::with_capacity(frame_count as usize);
        for (i, e) in raw.chunks_exact(INDEX_ENTRY_LEN).enumerate() {
            let off = u64::from_le_bytes(e[0..8].try_into().expect("8"));
            let len = u32::from_le_bytes(e[8..12].try_into().expect("4"));
            let crc = u32::from_le_bytes(e[12..16].try_into().expect("4"));
            if off < HEADER_LEN as u64 || off + len as u64 > index_at as u64 {
                return Err(corrupt(format!(
                    "frame {i}: offset {off}+{len} outside the frame area"
                )));
            }
            index.push((off, len, crc));
        }
        Ok(LevelFile {
            map,
            shape,
            store: h.store,
            index,
        })
    }

    pub fn path(&self) -> &Path {
        self.map.path()
    }

    /// Starts reading frames `frames` from disk in the background.
    pub fn prefetch(&self, frames: std::ops::Range<usize>) {
        let frames = frames.start.min(self.index.len())..frames.end.min(self.index.len());
        if frames.is_empty() {
            return;
        }
        let (first, _, _) = self.index[frames.start];
        let (last, len, _) = self.index[frames.end - 1];
        self.map
            .prefetch(first as usize, (last + len as u64 - first) as usize);
    }

    pub fn file_len(&self) -> u64 {
        self.map.bytes().len() as u64
    }

    /// Decodes frame `frame` into `out` (its rows × width values).
    pub fn read_frame(&self, frame: usize, out: &mut [f64]) -> Result<(), StoreError> {
        let (r0, r1) = self.shape.frame_range(frame);
        let width = self.shape.width as usize;
        assert_eq!(out.len(), (r1 - r0) * width, "output sized to the frame");
        let (off, len, crc) = self.index[frame];
        let bad = |msg: String| StoreError::Frame {
            path: self.map.path().to_path_buf(),
            frame,
            offset: off,
            msg,
        };
        let bytes = &self.map.bytes()[off as usize..off as usize + len as usize];
        if crc32fast::hash(bytes) != crc {
            return Err(bad("checksum mismatch".into()));
        }
        super::frame::decode(bytes, width, self.shape.codec, out).map_err(bad)?;
        Ok(())
    }
}

/// The bytes after the header that parameterise the codec.
fn codec_params(codec: Codec) -> Vec<u8> {
    match codec {
        Codec::Quantized { step } => step.to_le_bytes().to_vec(),
        Codec::Lossless => Vec::new(),
    }
}

/// The trailer's checksum: the codec's parameters, then the frame index.
fn index_crc(codec: Codec, index: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(&codec_params(codec));
    h.update(index);
    h.finalize()
}

/// The path of detail level `level` in a store's `levels/` directory.
pub fn level_path(levels_dir: &Path, level: u32) -> PathBuf {
    levels_dir.join(format!("detail-{level:04}.mbl"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes `values` (the whole level) as a level file of `shape`.
    fn write_level(path: &Path, shape: LevelShape, values: &[f64]) {
        let width = shape.width as usize;
        let mut w = LevelWriter::create(path, shape, 0).unwrap();
        for f in 0..shape.frame_count() {
            let (r0, r1) = shape.frame_range(f);
            let frame = &values[r0 * width..r1 * width];
            w.push(encode_frame_into(
                frame,
                width,
                shape.codec,
                Default::default(),
            ))
            .unwrap();
        }
        w.finish().unwrap();
    }

    /// A frame encoded in pieces of whole blocks (the last one shorter) is
    /// bitwise the frame encoded at once, checksum included, in both codecs;
    /// a recycled buffer's old bytes do not leak into it.
    #[test]
    fn a_frame_encoded_in_pieces_is_the_frame_encoded_at_once() {
        let mut rand = crate::testing::xorshift(99);
        let values: Vec<f64> = (0..3 * 1000)
            .map(|_| (rand() % 20001) as f64 * 1e-7 - 1e-3)
            .collect();
        for codec in [Codec::Lossless, Codec::Quantized { step: 3e-7 }] {
            let whole = encode_frame_into(&values, 3, codec, Default::default());
            for piece_rows in [FRAME_BLOCK, 3 * FRAME_BLOCK, 1000] {
                let mut old = AlignedBytes::default();
                old.extend_from_slice(&[0xa5; 100]);
                let mut frame = FrameEncoder::new(3, codec, old);
                for piece in values.chunks(3 * piece_rows) {
                    frame.push(piece);
                }
                let pieces = frame.finish();
                assert_eq!(pieces.bytes.as_slice(), whole.bytes.as_slice());
                assert_eq!(pieces.crc, whole.crc);
            }
        }
    }

    #[test]
    fn frames_round_trip_bitwise_and_damage_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = level_path(dir.path(), 3);
        let shape = LevelShape {
            level: 3,
            rows: 1000,
            width: 3,
            frame_rows: 300,
            codec: Codec::Lossless,
        };
        let values: Vec<f64> = (0..3000)
            .map(|i| ((i as f64) * 0.37).sin() * 1e-3)
            .collect();
        write_level(&path, shape, &values);
        let lf = LevelFile::open(&path).unwrap();
        let mut out = vec![0.0; 3000];
        for f in 0..lf.shape.frame_count() {
            let (r0, r1) = lf.shape.frame_range(f);
            lf.read_frame(f, &mut out[r0 * 3..r1 * 3]).unwrap();
        }
        assert!(
            values
                .iter()
                .zip(&out)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );

        // Flip one byte inside frame 1: only that frame fails, and says so.
        let mut bytes = std::fs::read(&path).unwrap();
        let off = lf.index[1].0 as usize + 5;
        drop(lf);
        bytes[off] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        let lf = LevelFile::open(&path).unwrap();
        let (r0, r1) = lf.shape.frame_range(0);
        lf.read_frame(0, &mut out[r0 * 3..r1 * 3]).unwrap();
        let (r0, r1) = lf.shape.frame_range(1);
        let e = lf
            .read_frame(1, &mut out[r0 * 3..r1 * 3])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("frame 1") && e.contains("detail-0003.mbl"),
            "{e}"
        );

        // Truncation is caught on open.
        std::fs::write(&path, &bytes[..bytes.len() - 7]).unwrap();
        assert!(LevelFile::open(&path).is_err());
    }

    #[test]
    fn the_layouts_of_earlier_releases_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = level_path(dir.path(), 1);
        let shape = LevelShape {
            level: 1,
            rows: 10,
            width: 1,
            frame_rows: 10,
            codec: Codec::Lossless,
        };
        write_level(&path, shape, &[0.25; 10]);
        let good = std::fs::read(&path).unwrap();
        assert!(LevelFile::open(&path).is_ok());
        for (old, _) in RETIRED_CODECS {
            let name = format!("codec {old}");
            let mut bytes = good.clone();
            let h = Header::new(MAGIC_LEVEL, old, shape.header().params);
            bytes[..HEADER_LEN].copy_from_slice(&h.encode());
            std::fs::write(&path, &bytes).unwrap();
            let e = LevelFile::open(&path).err().expect("refused").to_string();
            assert!(
                e.contains(&name) && e.contains("decompose the store again"),
                "{e}"
            );
        }
    }
}
