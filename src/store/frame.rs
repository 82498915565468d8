//! The bytes of one frame of a detail level (FORMAT.md, "Frames").
//!
//! Lossless (codec 3): the six low mantissa bytes of every f64 are noise
//! (measured incompressible on scans and synthetic surfaces) and are stored
//! raw. The high 16 bits (sign, exponent, top mantissa bits) are where the
//! redundancy is: within a block of 64 rows of one component the magnitudes
//! span a narrow range, so each is stored as its sign and its offset from
//! the block's smallest, in as many bits as the block needs. Frames come
//! out 0.2% smaller to 0.9% larger than with zstd of the high byte planes
//! (the first layout) on the real scans of ../shared/realdata
//! (`examples/codec_study`), at about half the CPU time, which decompose
//! and bands spend per vertex per level.
//!
//! Quantised (codec 4): each value rounded to a multiple of the step, the
//! integers zigzag-coded and bit-packed per block of 64 rows of one
//! component in as many bits as the block's largest needs. Frames come out
//! 0.4% smaller to 9% larger than with zstd of the integers' byte planes
//! (codec 2) on a grid and two real scans (`examples/codec_study`), at well
//! under half the CPU time, which had been most of a `--tolerance`
//! decompose's.

use super::direct::AlignedBytes;
use super::level::Codec;

/// Raw low bytes per value in the lossless layout.
const LOW: usize = 6;
/// Rows of one component per bit-packed block of high bits.
const BLOCK: usize = 64;
/// Bytes of a block's header: `k | zero_flag << 7`, then the u16 base.
const BLOCK_HEADER: usize = 3;
/// The high 16 bits without the sign: exponent and top mantissa bits,
/// ordered as the magnitude.
const MAGNITUDE: u16 = 0x7fff;

/// Reusable buffers, one per worker thread.
#[derive(Default)]
pub struct FrameEncoder {
    /// The frame's high blocks before they are appended after its low bytes.
    planes: AlignedBytes,
}

impl FrameEncoder {
    pub fn new() -> FrameEncoder {
        FrameEncoder::default()
    }
}

fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn unzigzag(u: u64) -> i64 {
    ((u >> 1) as i64) ^ -((u & 1) as i64)
}

/// `round(x)` for |x| < 2^51 without a libm call: adding and subtracting
/// 1.5·2^52 rounds to an integer (ties to even) in the FPU's own rounding.
fn round_small(x: f64) -> f64 {
    const MAGIC: f64 = 6755399441055744.0;
    (x + MAGIC) - MAGIC
}

/// Appends the low six bytes of each value, four values (24 bytes) at a
/// time.
fn write_low_bytes(values: &[f64], out: &mut AlignedBytes) {
    const M: u64 = (1 << 48) - 1;
    let dst = out.append(LOW * values.len());
    let mut quads = values.chunks_exact(4);
    let mut dst = dst.chunks_exact_mut(4 * LOW);
    for (v, d) in (&mut quads).zip(&mut dst) {
        let [a, b, c, e] = [0, 1, 2, 3].map(|k| v[k].to_bits() & M);
        d[0..8].copy_from_slice(&(a | b << 48).to_le_bytes());
        d[8..16].copy_from_slice(&(b >> 16 | c << 32).to_le_bytes());
        d[16..24].copy_from_slice(&(c >> 32 | e << 16).to_le_bytes());
    }
    let tail = dst.into_remainder();
    for (v, d) in quads.remainder().iter().zip(tail.chunks_exact_mut(LOW)) {
        d.copy_from_slice(&v.to_bits().to_le_bytes()[..LOW]);
    }
}

/// The inverse of [`write_low_bytes`]: sets the low 48 bits of `words`
/// (whose high bits must be zero).
fn read_low_bytes(low: &[u8], words: &mut [u64]) {
    const M: u64 = (1 << 48) - 1;
    let word = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8"));
    let mut src = low.chunks_exact(4 * LOW);
    let mut quads = words.chunks_exact_mut(4);
    for (s, w) in (&mut src).zip(&mut quads) {
        let (x, y, z) = (word(&s[0..8]), word(&s[8..16]), word(&s[16..24]));
        w[0] |= x & M;
        w[1] |= (x >> 48 | y << 16) & M;
        w[2] |= (y >> 32 | z << 32) & M;
        w[3] |= z >> 16;
    }
    for (w, s) in quads
        .into_remainder()
        .iter_mut()
        .zip(src.remainder().chunks_exact(LOW))
    {
        let mut b = [0u8; 8];
        b[..LOW].copy_from_slice(s);
        *w |= u64::from_le_bytes(b);
    }
}

/// `f` of each value of a block of rows (at most [`BLOCK`] rows of
/// `width` ≤ 3), per component: rows are fixed-width arrays, so the loop has
/// no strided iterator.
fn columns<T: Copy + Default>(
    block: &[f64],
    width: usize,
    f: impl Fn(f64) -> T,
) -> [[T; BLOCK]; 3] {
    fn fill<const W: usize, T: Copy>(
        block: &[f64],
        f: impl Fn(f64) -> T,
        out: &mut [[T; BLOCK]; 3],
    ) {
        let (rows, _) = block.as_chunks::<W>();
        for (k, row) in rows.iter().enumerate() {
            for c in 0..W {
                out[c][k] = f(row[c]);
            }
        }
    }
    let mut out = [[T::default(); BLOCK]; 3];
    match width {
        3 => fill::<3, T>(block, f, &mut out),
        2 => fill::<2, T>(block, f, &mut out),
        _ => fill::<1, T>(block, f, &mut out),
    }
    out
}

/// Appends one block of high halves: the header, then per value its sign
/// bit and a k-bit code, least significant bit first, padded to a byte.
/// The code is `m − base`; with the zero flag (some magnitude m is 0), it is
/// 0 for m = 0 and `m − base + 1` otherwise, so a block of near-equal
/// details with one exact zero (a fixed row) stays narrow.
fn pack_block(high: &[u16], out: &mut AlignedBytes) {
    // Magnitudes fit i16, so the range is SSE2's signed 16-bit min/max.
    let (mut lo, mut hi) = (MAGNITUDE as i16, 0i16);
    for &h in high {
        let m = (h & MAGNITUDE) as i16;
        // A zero magnitude takes no part in the range (it has its own code).
        lo = lo.min(if m == 0 { MAGNITUDE as i16 } else { m });
        hi = hi.max(m);
    }
    let zero = high.iter().any(|&h| h & MAGNITUDE == 0);
    let lo = if hi == 0 { 0 } else { lo as u16 };
    let z = zero as u16;
    let top = (hi as u16 - lo) as u32 + z as u32;
    let k = 32 - top.leading_zeros();
    let width = k + 1;
    // Fields are u16 (code ≤ 0x7fff, shifted left past the sign bit).
    // Past `len` they are zero, which is the block's zero padding.
    let mut fields = [0u16; BLOCK];
    for (f, &h) in fields.iter_mut().zip(high) {
        let m = h & MAGNITUDE;
        // Without the zero flag no m is 0, so the select only acts with it.
        let code = if m == 0 { 0 } else { m - lo + z };
        *f = code << 1 | h >> 15;
    }
    // Eight fields of `width` ≤ 16 bits are exactly `width` bytes. They are
    // combined pairwise (u32, then u64, then u128) with shifts that are the
    // same for every group, which the compiler vectorises, and each group is
    // stored at a fixed stride: no carried bit position.
    let mut pairs = [0u32; BLOCK / 2];
    for (p, f) in pairs.iter_mut().zip(fields.chunks_exact(2)) {
        *p = f[0] as u32 | (f[1] as u32) << width;
    }
    let mut quads = [0u64; BLOCK / 4];
    for (q, p) in quads.iter_mut().zip(pairs.chunks_exact(2)) {
        *q = p[0] as u64 | (p[1] as u64) << (2 * width);
    }
    let mut buf = [0u8; BLOCK_HEADER + 2 * BLOCK + 16];
    buf[0] = k as u8 | (zero as u8) << 7;
    buf[1..3].copy_from_slice(&lo.to_le_bytes());
    for (g, q) in quads.chunks_exact(2).enumerate() {
        let acc = q[0] as u128 | (q[1] as u128) << (4 * width);
        let at = BLOCK_HEADER + g * width as usize;
        buf[at..at + 16].copy_from_slice(&acc.to_le_bytes());
    }
    let size = BLOCK_HEADER + (high.len() * width as usize).div_ceil(8);
    out.extend_from_slice(&buf[..size]);
}

/// Reads one block written by [`pack_block`] from the start of `src` into
/// the high 16 bits of `words[.. stride * len]` (every `stride`-th word),
/// returning the bytes it took.
fn unpack_block(src: &[u8], words: &mut [u64], stride: usize, len: usize) -> Result<usize, String> {
    let head = src
        .get(..BLOCK_HEADER)
        .ok_or("high bits end inside a block header")?;
    let (k, zero) = ((head[0] & 0x7f) as u32, head[0] & 0x80 != 0);
    let lo = u16::from_le_bytes([head[1], head[2]]) as u64;
    if k > 15 {
        return Err(format!("block of {k}-bit codes (at most 15)"));
    }
    let width = k + 1;
    let size = BLOCK_HEADER + (len * width as usize).div_ceil(8);
    let body = src
        .get(BLOCK_HEADER..size)
        .ok_or("high bits end inside a block")?;
    // A padded copy lets every group of eight fields be one 16-byte load
    // at a fixed stride (see `pack_block`).
    let mut padded = [0u8; 2 * BLOCK + 16];
    padded[..body.len()].copy_from_slice(body);
    // The inverse of `pack_block`'s pairwise combination: u128 → u64 → u32
    // → u16, each step with the same shifts for every group.
    let mut quads = [0u64; BLOCK / 4];
    for (g, q) in quads.chunks_exact_mut(2).enumerate() {
        let at = g * width as usize;
        let acc = u128::from_le_bytes(padded[at..at + 16].try_into().expect("16"));
        // 4·width may be 64: the mask is built without a 64-bit shift.
        let four = ((1u64 << (4 * width - 1)) << 1).wrapping_sub(1);
        q[0] = acc as u64 & four;
        // The load reaches into the next group: masked off.
        q[1] = (acc >> (4 * width)) as u64 & four;
    }
    let mut pairs = [0u32; BLOCK / 2];
    for (p, &q) in pairs.chunks_exact_mut(2).zip(&quads) {
        p[0] = (q & ((1u64 << (2 * width)) - 1)) as u32;
        p[1] = (q >> (2 * width)) as u32;
    }
    let mut fields = [0u64; BLOCK];
    for (f, &p) in fields.chunks_exact_mut(2).zip(&pairs) {
        f[0] = (p & ((1u32 << width) - 1)) as u64;
        f[1] = (p >> width) as u64;
    }
    let z = zero as u64;
    let mut worst = 0u64;
    for (w, &field) in words.iter_mut().step_by(stride).zip(&fields[..len]) {
        let code = field >> 1;
        // The zero flag makes code 0 a zero magnitude, else base + code.
        let m = if code == 0 && zero { 0 } else { lo + code - z };
        worst = worst.max(m);
        *w |= (m | (field & 1) << 15) << 48;
    }
    if worst > MAGNITUDE as u64 {
        return Err(format!(
            "a code gives magnitude {worst:#x} (at most 0x7fff)"
        ));
    }
    Ok(size)
}

/// Largest code width of a quantised block: zigzag words are below 2^52.
const MAX_WORD_BITS: u32 = 52;

/// Appends one block of quantised words: a byte K (the bits of the largest
/// word), then each word in K bits, least significant bit first, padded to
/// a byte.
fn pack_words(words: &[u64], out: &mut AlignedBytes) {
    let k = 64 - words.iter().fold(0, |m, &w| m | w).leading_zeros();
    debug_assert!(k <= MAX_WORD_BITS);
    let mut buf = [0u8; 1 + (BLOCK * MAX_WORD_BITS as usize).div_ceil(8) + 16];
    buf[0] = k as u8;
    let (mut acc, mut bits, mut at) = (0u128, 0u32, 1usize);
    for &w in words {
        acc |= (w as u128) << bits;
        bits += k;
        // Branch-free flush of a full 64-bit word.
        buf[at..at + 8].copy_from_slice(&(acc as u64).to_le_bytes());
        let full = bits >> 6;
        at += 8 * full as usize;
        acc >>= 64 * full;
        bits -= 64 * full;
    }
    buf[at..at + 8].copy_from_slice(&(acc as u64).to_le_bytes());
    let size = 1 + (words.len() * k as usize).div_ceil(8);
    out.extend_from_slice(&buf[..size]);
}

/// Reads one block written by [`pack_words`] from the start of `src` into
/// `out[.. stride * len]` (every `stride`-th value) as multiples of `step`,
/// returning the bytes it took.
fn unpack_words(
    src: &[u8],
    step: f64,
    out: &mut [f64],
    stride: usize,
    len: usize,
) -> Result<usize, String> {
    let k = *src
        .first()
        .ok_or("quantised words end inside a block header")? as u32;
    if k > MAX_WORD_BITS {
        return Err(format!("block of {k}-bit words (at most {MAX_WORD_BITS})"));
    }
    let size = 1 + (len * k as usize).div_ceil(8);
    let body = src
        .get(1..size)
        .ok_or("quantised words end inside a block")?;
    // A padded copy lets every word be one unaligned 16-byte load.
    let mut padded = [0u8; (BLOCK * MAX_WORD_BITS as usize).div_ceil(8) + 16];
    padded[..body.len()].copy_from_slice(body);
    let mask = (1u128 << k) - 1;
    for (i, v) in out.iter_mut().step_by(stride).take(len).enumerate() {
        let pos = i * k as usize;
        let at = pos >> 3;
        let word = u128::from_le_bytes(padded[at..at + 16].try_into().expect("16"));
        let w = ((word >> (pos & 7)) & mask) as u64;
        *v = unzigzag(w) as f64 * step;
    }
    Ok(size)
}

/// Encodes `values` (rows × `width`, row-major) as one frame into `out`
/// (replacing its contents; a recycled buffer keeps its allocation).
pub fn encode(
    values: &[f64],
    width: usize,
    codec: Codec,
    enc: &mut FrameEncoder,
    out: &mut AlignedBytes,
) {
    let rows = values.len() / width;
    match codec {
        Codec::Lossless => {
            // One pass over the frame in blocks of rows, so each block is
            // read from cache once for its low bytes and its high halves.
            out.clear();
            enc.planes.clear();
            for b0 in (0..rows).step_by(BLOCK) {
                let len = BLOCK.min(rows - b0);
                let block = &values[b0 * width..(b0 + len) * width];
                write_low_bytes(block, out);
                let high = columns(block, width, |v| (v.to_bits() >> 48) as u16);
                for h in &high[..width] {
                    pack_block(&h[..len], &mut enc.planes);
                }
            }
            out.extend_from_slice(enc.planes.as_slice());
        }
        Codec::Quantized { step } => {
            // decompose checks that |value / step| < 2^51, so rounding and
            // the cast are exact and every zigzag word is below 2^52.
            let inv = 1.0 / step;
            out.clear();
            for b0 in (0..rows).step_by(BLOCK) {
                let len = BLOCK.min(rows - b0);
                let block = &values[b0 * width..(b0 + len) * width];
                let words = columns(block, width, |v| zigzag(round_small(v * inv) as i64));
                for w in &words[..width] {
                    pack_words(&w[..len], out);
                }
            }
        }
    }
}

/// Walks a frame's blocks in their order (row blocks of [`BLOCK`] rows, in
/// each the components): `read(src, first_row, rows, component)` decodes the
/// block at the start of `src` and returns the bytes it took. Bytes left
/// after the last block are damage.
fn for_each_block(
    mut src: &[u8],
    rows: usize,
    width: usize,
    mut read: impl FnMut(&[u8], usize, usize, usize) -> Result<usize, String>,
) -> Result<(), String> {
    for b0 in (0..rows).step_by(BLOCK) {
        let len = BLOCK.min(rows - b0);
        for c in 0..width {
            let used =
                read(src, b0, len, c).map_err(|e| format!("component {c}, rows {b0}..: {e}"))?;
            src = &src[used..];
        }
    }
    if src.is_empty() {
        Ok(())
    } else {
        Err(format!("{} bytes after the last block", src.len()))
    }
}

/// Decodes one frame's bytes into `out` (rows × `width`). Errors say what
/// is inconsistent; the caller adds file and frame.
pub fn decode(bytes: &[u8], width: usize, codec: Codec, out: &mut [f64]) -> Result<(), String> {
    let rows = out.len() / width;
    let n = out.len();
    match codec {
        Codec::Lossless => {
            let (low, high) = bytes.split_at_checked(LOW * n).ok_or_else(|| {
                format!(
                    "frame of {} bytes is shorter than its {} raw bytes",
                    bytes.len(),
                    LOW * n
                )
            })?;
            let words: &mut [u64] = bytemuck::cast_slice_mut(out);
            for_each_block(high, rows, width, |src, b0, len, c| {
                let block = &mut words[b0 * width..(b0 + len) * width];
                // A row block's low bytes go in before its first component's
                // high halves, while the block is in cache.
                if c == 0 {
                    block.fill(0);
                    read_low_bytes(&low[LOW * b0 * width..LOW * (b0 + len) * width], block);
                }
                unpack_block(src, &mut block[c..], width, len)
            })?;
        }
        Codec::Quantized { step } => {
            for_each_block(bytes, rows, width, |src, b0, len, c| {
                unpack_words(src, step, &mut out[b0 * width + c..], width, len)
            })?;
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
            let mut buf = AlignedBytes::default();
            encode(&values, width, Codec::Lossless, &mut enc, &mut buf);
            let bytes = buf.as_slice();
            let mut out = vec![0.0; values.len()];
            decode(bytes, width, Codec::Lossless, &mut out).unwrap();
            assert!(
                values
                    .iter()
                    .zip(&out)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
            // Damage is reported, never a panic.
            for cut in [0, 3, 4, bytes.len() / 2, bytes.len() - 1] {
                assert!(decode(&bytes[..cut], width, Codec::Lossless, &mut out).is_err());
            }
        }
    }

    #[test]
    fn lossless_blocks_keep_every_high_half_and_signed_zeros() {
        // Every 16-bit high half once (so every block width from 0 to 15
        // bits), a block of signed zeros, a block of one value, and blocks
        // where zeros sit among near-equal magnitudes.
        let mut bits: Vec<u64> = (0..=u16::MAX as u64)
            .map(|h| h << 48 | h.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 16)
            .collect();
        bits.extend((0..64).map(|i| if i % 3 == 0 { 1u64 << 63 } else { 0 }));
        bits.extend(std::iter::repeat_n(0x3f50_0000_0000_1234, 64));
        bits.extend((0..200u64).map(|i| {
            if i % 17 == 0 {
                0
            } else {
                0x3f40_0000_0000_0000 + (i << 44)
            }
        }));
        for width in [1, 3] {
            let values: Vec<f64> = bits[..bits.len() / width * width]
                .iter()
                .map(|&b| f64::from_bits(b))
                .collect();
            let mut bytes = AlignedBytes::default();
            encode(
                &values,
                width,
                Codec::Lossless,
                &mut FrameEncoder::new(),
                &mut bytes,
            );
            let mut out = vec![0.0; values.len()];
            decode(bytes.as_slice(), width, Codec::Lossless, &mut out).unwrap();
            assert!(
                values
                    .iter()
                    .zip(&out)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
        }
    }

    #[test]
    fn quantised_frames_are_within_half_a_step_and_store_few_bits() {
        let step = 1e-7;
        let codec = Codec::Quantized { step };
        let values: Vec<f64> = (0..6000)
            .map(|i| ((i as f64) * 0.731).sin() * 3e-4)
            .collect();
        let mut enc = FrameEncoder::new();
        let mut buf = AlignedBytes::default();
        encode(&values, 3, codec, &mut enc, &mut buf);
        let bytes = buf.as_slice();
        assert_eq!(bytes[0], 13, "|q| ≤ 3000: zigzag words of 13 bits");
        assert!(bytes.len() < 6000 * 13 / 8 + 3 * 32 + 1, "{}", bytes.len());
        let mut out = vec![0.0; values.len()];
        decode(bytes, 3, codec, &mut out).unwrap();
        let worst = values
            .iter()
            .zip(&out)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 0.5 * step * (1.0 + 1e-9), "{worst:e}");
        let zeros = vec![0.0; 300];
        // A recycled buffer's old bytes do not leak into the frame.
        let mut buf = AlignedBytes::default();
        buf.extend_from_slice(&[7u8; 50]);
        encode(&zeros, 1, codec, &mut enc, &mut buf);
        let bytes = buf.as_slice();
        assert_eq!(bytes[0], 0);
        let mut out = vec![1.0; 300];
        decode(bytes, 1, codec, &mut out).unwrap();
        assert!(out.iter().all(|&v| v == 0.0));
        for v in [0i64, 1, -1, 12345, -12345, i64::MAX / 4, i64::MIN / 4] {
            assert_eq!(unzigzag(zigzag(v)), v);
        }
        // The widest words (|q| just below 2^51), every width on the way,
        // exactly; truncation is an error, never a panic.
        let step = 1.0;
        let codec = Codec::Quantized { step };
        let big = (1i64 << 51) - 1;
        let values: Vec<f64> = (0..64 * 60)
            .map(|i| {
                let k = (i / 64) as u32 % 52;
                let q = ((i as i64 * 2654435761) % (1i64 << k).max(1))
                    * if i % 2 == 0 { 1 } else { -1 };
                if i % 97 == 0 {
                    big as f64 * if i % 2 == 0 { 1.0 } else { -1.0 }
                } else {
                    q as f64
                }
            })
            .collect();
        let mut buf = AlignedBytes::default();
        encode(&values, 1, codec, &mut enc, &mut buf);
        let mut out = vec![0.0; values.len()];
        decode(buf.as_slice(), 1, codec, &mut out).unwrap();
        assert_eq!(out, values);
        for cut in [0, 1, buf.len() / 2, buf.len() - 1] {
            assert!(decode(&buf.as_slice()[..cut], 1, codec, &mut out).is_err());
        }
    }
}
