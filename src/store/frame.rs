//! The bytes of one frame of a detail level (FORMAT.md, "Frames").
//!
//! Lossless (codec 1): the two high bytes of every f64 (sign, exponent, top
//! mantissa bits) are split into byte planes and zstd-compressed — they are
//! where the redundancy is; the six low mantissa bytes are noise (measured
//! incompressible on scans and synthetic surfaces) and are stored raw, which
//! costs no compression time.
//!
//! Quantised (codec 2): zigzag-coded integers; only the byte planes that are
//! not all zero in the frame are stored, zstd-compressed.

use super::level::Codec;

/// High byte planes per value in the lossless layout.
const HIGH: usize = 2;
const LOW: usize = 8 - HIGH;

/// Reusable buffers and compression context, one per worker thread.
pub struct FrameEncoder {
    planes: Vec<u8>,
    low: Vec<u8>,
    out: Vec<u8>,
    cctx: zstd::bulk::Compressor<'static>,
}

/// zstd level: the planes compressed are small integers and exponent bytes,
/// which level 1 already packs well.
pub const ZSTD_LEVEL: i32 = 1;

impl FrameEncoder {
    pub fn new() -> FrameEncoder {
        FrameEncoder {
            planes: Vec::new(),
            low: Vec::new(),
            out: Vec::new(),
            cctx: zstd::bulk::Compressor::new(ZSTD_LEVEL).expect("zstd context"),
        }
    }
}

impl Default for FrameEncoder {
    fn default() -> Self {
        FrameEncoder::new()
    }
}

fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn unzigzag(u: u64) -> i64 {
    ((u >> 1) as i64) ^ -((u & 1) as i64)
}

/// Appends zstd of `src` to `out`.
fn compress_into(cctx: &mut zstd::bulk::Compressor<'static>, src: &[u8], out: &mut Vec<u8>) {
    let at = out.len();
    out.resize(at + zstd::zstd_safe::compress_bound(src.len()), 0);
    let n = cctx
        .compress_to_buffer(src, &mut out[at..])
        .expect("zstd into compress_bound bytes cannot fail");
    out.truncate(at + n);
}

/// Encodes `values` (rows × `width`, row-major) into `enc.out`.
pub fn encode<'e>(
    values: &[f64],
    width: usize,
    codec: Codec,
    enc: &'e mut FrameEncoder,
) -> &'e [u8] {
    let rows = values.len() / width;
    enc.out.clear();
    match codec {
        Codec::Lossless => {
            enc.planes.resize(HIGH * values.len(), 0);
            // Low bytes are written 8 at a time, each write overlapping the
            // next value's slot; 2 spare bytes absorb the last one.
            enc.low.resize(LOW * values.len() + HIGH, 0);
            let (p6, p7) = enc.planes.split_at_mut(values.len());
            for r in 0..rows {
                for c in 0..width {
                    let i = r * width + c;
                    let b = values[i].to_bits();
                    enc.low[LOW * i..LOW * i + 8].copy_from_slice(&b.to_le_bytes());
                    p6[c * rows + r] = (b >> 48) as u8;
                    p7[c * rows + r] = (b >> 56) as u8;
                }
            }
            // Layout: u32 high length, zstd(high planes), raw low bytes.
            enc.out.extend_from_slice(&[0; 4]);
            compress_into(&mut enc.cctx, &enc.planes, &mut enc.out);
            let high_len = (enc.out.len() - 4) as u32;
            enc.out[..4].copy_from_slice(&high_len.to_le_bytes());
            enc.out.extend_from_slice(&enc.low[..LOW * values.len()]);
        }
        Codec::Quantized { step } => {
            let inv = 1.0 / step;
            // decompose checks that |value / step| < 2^52, so the cast is exact.
            let mut max = 0u64;
            let words: Vec<u64> = values
                .iter()
                .map(|v| {
                    let w = zigzag((v * inv).round() as i64);
                    max |= w;
                    w
                })
                .collect();
            let nbytes = (64 - max.leading_zeros() as usize).div_ceil(8);
            enc.planes.resize(nbytes * values.len(), 0);
            for c in 0..width {
                for b in 0..nbytes {
                    let plane =
                        &mut enc.planes[(c * nbytes + b) * rows..(c * nbytes + b + 1) * rows];
                    for (d, w) in plane.iter_mut().zip(words[c..].iter().step_by(width)) {
                        *d = (w >> (8 * b)) as u8;
                    }
                }
            }
            enc.out.push(nbytes as u8);
            let planes = std::mem::take(&mut enc.planes);
            compress_into(&mut enc.cctx, &planes, &mut enc.out);
            enc.planes = planes;
        }
    }
    &enc.out
}

/// Decodes one frame's bytes into `out` (rows × `width`). Errors say what
/// is inconsistent; the caller adds file and frame.
pub fn decode(
    bytes: &[u8],
    width: usize,
    codec: Codec,
    scratch: &mut Vec<u8>,
    out: &mut [f64],
) -> Result<(), String> {
    let rows = out.len() / width;
    let n = out.len();
    let decompress = |src: &[u8], len: usize, scratch: &mut Vec<u8>| -> Result<(), String> {
        scratch.clear();
        scratch.resize(len, 0);
        let got = zstd::bulk::decompress_to_buffer(src, &mut scratch[..])
            .map_err(|e| format!("cannot decompress: {e}"))?;
        if got != len {
            return Err(format!("decompressed to {got} bytes, expected {len}"));
        }
        Ok(())
    };
    match codec {
        Codec::Lossless => {
            let high_len = bytes
                .get(..4)
                .map(|b| u32::from_le_bytes(b.try_into().expect("4")) as usize)
                .ok_or("frame shorter than its 4-byte prefix")?;
            let low = bytes
                .get(4 + high_len..)
                .ok_or_else(|| format!("high part of {high_len} bytes runs past the frame"))?;
            if low.len() != LOW * n {
                return Err(format!(
                    "low part is {} bytes, expected {}",
                    low.len(),
                    LOW * n
                ));
            }
            decompress(&bytes[4..4 + high_len], HIGH * n, scratch)?;
            let (p6, p7) = scratch.split_at(n);
            for r in 0..rows {
                for c in 0..width {
                    let i = r * width + c;
                    let mut b = [0u8; 8];
                    b[..LOW].copy_from_slice(&low[LOW * i..LOW * i + LOW]);
                    b[6] = p6[c * rows + r];
                    b[7] = p7[c * rows + r];
                    out[i] = f64::from_bits(u64::from_le_bytes(b));
                }
            }
        }
        Codec::Quantized { step } => {
            let nbytes = *bytes.first().ok_or("empty frame")? as usize;
            if nbytes > 8 {
                return Err(format!("{nbytes} byte planes per value (at most 8)"));
            }
            decompress(&bytes[1..], nbytes * n, scratch)?;
            out.fill(0.0);
            let mut words = vec![0u64; n];
            for c in 0..width {
                for b in 0..nbytes {
                    let plane = &scratch[(c * nbytes + b) * rows..(c * nbytes + b + 1) * rows];
                    for (w, s) in words[c..].iter_mut().step_by(width).zip(plane) {
                        *w |= (*s as u64) << (8 * b);
                    }
                }
            }
            for (o, w) in out.iter_mut().zip(&words) {
                *o = unzigzag(*w) as f64 * step;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lossless_frames_round_trip_bitwise_for_widths_1_and_3() {
        for width in [1, 3] {
            let values: Vec<f64> = (0..3001 * width)
                .map(|i| ((i as f64) * 0.37).sin() * 1e-3 * if i % 7 == 0 { -1e9 } else { 1.0 })
                .chain(
                    [0.0, -0.0, f64::MIN_POSITIVE, f64::MAX]
                        .into_iter()
                        .cycle()
                        .take(4 * width),
                )
                .collect();
            let mut enc = FrameEncoder::new();
            let bytes = encode(&values, width, Codec::Lossless, &mut enc).to_vec();
            let mut out = vec![0.0; values.len()];
            decode(&bytes, width, Codec::Lossless, &mut Vec::new(), &mut out).unwrap();
            assert!(
                values
                    .iter()
                    .zip(&out)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
            // Damage is reported, never a panic.
            for cut in [0, 3, 4, bytes.len() / 2, bytes.len() - 1] {
                assert!(
                    decode(
                        &bytes[..cut],
                        width,
                        Codec::Lossless,
                        &mut Vec::new(),
                        &mut out
                    )
                    .is_err()
                );
            }
        }
    }

    #[test]
    fn quantised_frames_are_within_half_a_step_and_store_few_planes() {
        let step = 1e-7;
        let codec = Codec::Quantized { step };
        let values: Vec<f64> = (0..6000)
            .map(|i| ((i as f64) * 0.731).sin() * 3e-4)
            .collect();
        let mut enc = FrameEncoder::new();
        let bytes = encode(&values, 3, codec, &mut enc).to_vec();
        assert_eq!(bytes[0], 2, "|q| < 3000·2 fits two bytes");
        let mut out = vec![0.0; values.len()];
        decode(&bytes, 3, codec, &mut Vec::new(), &mut out).unwrap();
        let worst = values
            .iter()
            .zip(&out)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 0.5 * step * (1.0 + 1e-9), "{worst:e}");
        let zeros = vec![0.0; 300];
        let bytes = encode(&zeros, 1, codec, &mut enc).to_vec();
        assert_eq!(bytes[0], 0);
        let mut out = vec![1.0; 300];
        decode(&bytes, 1, codec, &mut Vec::new(), &mut out).unwrap();
        assert!(out.iter().all(|&v| v == 0.0));
        for v in [0i64, 1, -1, 12345, -12345, i64::MAX / 4, i64::MIN / 4] {
            assert_eq!(unzigzag(zigzag(v)), v);
        }
    }
}
