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
    /// Compressed output before it is appended to the frame.
    low: Vec<u8>,
    words: Vec<u64>,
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
            words: Vec::new(),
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

/// Appends zstd of `src` to `out`, through `tmp` (whose capacity is reused,
/// so nothing is zeroed or faulted in per frame).
fn compress_into(
    cctx: &mut zstd::bulk::Compressor<'static>,
    src: &[u8],
    tmp: &mut Vec<u8>,
    out: &mut Vec<u8>,
) {
    tmp.clear();
    tmp.reserve(zstd::zstd_safe::compress_bound(src.len()));
    cctx.compress_to_buffer(src, tmp)
        .expect("zstd into compress_bound bytes cannot fail");
    out.extend_from_slice(tmp);
}

/// `round(x)` for |x| < 2^51 without a libm call: adding and subtracting
/// 1.5·2^52 rounds to an integer (ties to even) in the FPU's own rounding.
fn round_small(x: f64) -> f64 {
    const MAGIC: f64 = 6755399441055744.0;
    (x + MAGIC) - MAGIC
}

/// Encodes `values` (rows × `width`, row-major) as one frame into `out`
/// (replacing its contents; a recycled buffer keeps its allocation).
pub fn encode(
    values: &[f64],
    width: usize,
    codec: Codec,
    enc: &mut FrameEncoder,
    out: &mut Vec<u8>,
) {
    let rows = values.len() / width;
    let n = values.len();
    match codec {
        Codec::Lossless => {
            // Layout: raw low bytes, then zstd(high planes).
            enc.planes.resize(HIGH * n, 0);
            // Low bytes are written 8 at a time, each write overlapping the
            // next value's slot; 2 spare bytes absorb the last one. Resizing
            // a recycled buffer of about this size zeroes nothing.
            out.resize(LOW * n + HIGH, 0);
            let (p6, p7) = enc.planes.split_at_mut(n);
            for r in 0..rows {
                for c in 0..width {
                    let i = r * width + c;
                    let b = values[i].to_bits();
                    out[LOW * i..LOW * i + 8].copy_from_slice(&b.to_le_bytes());
                    p6[c * rows + r] = (b >> 48) as u8;
                    p7[c * rows + r] = (b >> 56) as u8;
                }
            }
            out.truncate(LOW * n);
            compress_into(&mut enc.cctx, &enc.planes, &mut enc.low, out);
        }
        Codec::Quantized { step } => {
            let inv = 1.0 / step;
            // decompose checks that |value / step| < 2^51, so rounding and
            // the cast are exact. Words are laid out component-major so the
            // plane loops below are straight.
            let mut max = 0u64;
            enc.words.resize(n, 0);
            for c in 0..width {
                let dst = &mut enc.words[c * rows..(c + 1) * rows];
                for (w, v) in dst.iter_mut().zip(values[c..].iter().step_by(width)) {
                    *w = zigzag(round_small(v * inv) as i64);
                    max |= *w;
                }
            }
            let nbytes = (64 - max.leading_zeros() as usize).div_ceil(8);
            enc.planes.resize(nbytes * n, 0);
            for c in 0..width {
                let words = &enc.words[c * rows..(c + 1) * rows];
                for b in 0..nbytes {
                    let plane =
                        &mut enc.planes[(c * nbytes + b) * rows..(c * nbytes + b + 1) * rows];
                    for (d, w) in plane.iter_mut().zip(words) {
                        *d = (w >> (8 * b)) as u8;
                    }
                }
            }
            out.clear();
            out.push(nbytes as u8);
            compress_into(&mut enc.cctx, &enc.planes, &mut enc.low, out);
        }
    }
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
            let (low, high) = bytes.split_at_checked(LOW * n).ok_or_else(|| {
                format!(
                    "frame of {} bytes is shorter than its {} raw bytes",
                    bytes.len(),
                    LOW * n
                )
            })?;
            decompress(high, HIGH * n, scratch)?;
            let (p6, p7) = scratch.split_at(n);
            const MASK: u64 = (1 << (8 * LOW)) - 1;
            for r in 0..rows {
                for c in 0..width {
                    let i = r * width + c;
                    // An 8-byte load reaching into the next value's slot,
                    // masked; the last value has no slot after it.
                    let lo = match low.get(LOW * i..LOW * i + 8) {
                        Some(b) => u64::from_le_bytes(b.try_into().expect("8")) & MASK,
                        None => {
                            let mut b = [0u8; 8];
                            b[..LOW].copy_from_slice(&low[LOW * i..LOW * i + LOW]);
                            u64::from_le_bytes(b)
                        }
                    };
                    let hi = (p6[c * rows + r] as u64) << 48 | (p7[c * rows + r] as u64) << 56;
                    out[i] = f64::from_bits(lo | hi);
                }
            }
        }
        Codec::Quantized { step } => {
            let nbytes = *bytes.first().ok_or("empty frame")? as usize;
            if nbytes > 8 {
                return Err(format!("{nbytes} byte planes per value (at most 8)"));
            }
            decompress(&bytes[1..], nbytes * n, scratch)?;
            // The words are assembled in `out` itself (f64 and u64 have the
            // same size), then turned into values in place: no buffer per frame.
            let words: &mut [u64] = bytemuck::cast_slice_mut(out);
            words.fill(0);
            for c in 0..width {
                for b in 0..nbytes {
                    let plane = &scratch[(c * nbytes + b) * rows..(c * nbytes + b + 1) * rows];
                    for (w, s) in words[c..].iter_mut().step_by(width).zip(plane) {
                        *w |= (*s as u64) << (8 * b);
                    }
                }
            }
            for w in words.iter_mut() {
                *w = (unzigzag(*w) as f64 * step).to_bits();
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
            let mut bytes = Vec::new();
            encode(&values, width, Codec::Lossless, &mut enc, &mut bytes);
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
        let mut bytes = Vec::new();
        encode(&values, 3, codec, &mut enc, &mut bytes);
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
        let mut bytes = vec![7u8; 50];
        encode(&zeros, 1, codec, &mut enc, &mut bytes);
        assert_eq!(bytes[0], 0);
        let mut out = vec![1.0; 300];
        decode(&bytes, 1, codec, &mut Vec::new(), &mut out).unwrap();
        assert!(out.iter().all(|&v| v == 0.0));
        for v in [0i64, 1, -1, 12345, -12345, i64::MAX / 4, i64::MIN / 4] {
            assert_eq!(unzigzag(zigzag(v)), v);
        }
    }
}
