//! The bytes of one frame of a detail level (FORMAT.md, "Frames").
//!
//! Lossless (codec 5): a detail is the difference of two levels as stored
//! numbers (see relax/pass.rs), so it is a multiple of the ulp of the value
//! it was taken from and its low mantissa bits are zero: on the real scans
//! of ../shared/realdata and the synthetic surfaces a detail carries 40–45
//! significant bits, not 53. Within a block of 64 rows of one component
//! every value is an integer multiple of the block's smallest unit in
//! the last place, 2^q; each is stored as that integer (sign and
//! magnitude) in as many bits as the block's largest needs. That is
//! 5.3–5.7 bytes per value against 7.2–7.3 for the raw low bytes and packed
//! high bits of the layout before (codec 3), measured with
//! `examples/codec_study`. A block whose range needs more than 64 bits (a
//! zero crossing inside it, 0.7–1% of blocks), or that holds an infinity,
//! a NaN or a subnormal, is stored raw.
//!
//! Quantised (codec 6): each value rounded to a multiple of the step, the
//! integers zigzag-coded and packed per block of 64 rows of one component
//! in as many bits as the block's largest needs, laid out like the
//! lossless fields. Frames come out 0.4% smaller to 9% larger than with
//! zstd of the integers' byte planes (codec 2) on a grid and two real scans
//! (`examples/codec_study`), at well under half the CPU time, which had
//! been most of a `--tolerance` decompose's.
//!
//! Both pack a block's fields in two parts, whole bytes and then the few
//! bits left over, so that each field or group of eight is one unaligned
//! store at a fixed stride (FORMAT.md).

use super::codec::Codec;
use super::direct::AlignedBytes;

/// Rows of one component per bit-packed block.
pub const BLOCK: usize = 64;
/// Largest field width of any block.
const MAX_BITS: usize = 64;
/// Largest word width of a quantised block: zigzag words are below 2^52.
const MAX_WORD_BITS: u32 = 52;
/// Bytes of a lossless block's header: the field width in bits (or
/// [`RAW`]), then the u16 biased exponent of the block's unit.
const EXACT_HEADER: usize = 3;
/// Field width that marks a raw lossless block: each value's 8 bytes.
const RAW: u8 = 0xff;
/// The mantissa's stored bits.
const FRACTION: u64 = (1 << 52) - 1;

#[inline(always)]
fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn unzigzag(u: u64) -> i64 {
    ((u >> 1) as i64) ^ -((u & 1) as i64)
}

/// `round(x) as i64` for |x| < 2^51 without a libm call or a float to
/// integer conversion: adding 1.5·2^52 rounds to an integer (ties to even)
/// in the FPU's own rounding, and in that binade the bits of the sum are
/// those of 1.5·2^52 plus the integer. Integer operations only after the
/// addition, so the block loops vectorise (AVX2 has no f64 → i64
/// conversion); bitwise the words of `((x + M) − M) as i64`.
#[inline(always)]
fn round_small(x: f64) -> i64 {
    const MAGIC: f64 = 6755399441055744.0;
    ((x + MAGIC).to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64)
}

/// `f` of each value of a block of rows (at most [`BLOCK`] rows of
/// `width` ≤ 3), per component, into `out`, zero past the block's rows.
/// Rows are fixed-width arrays, so the loop has no strided iterator; `out`
/// is reused, so nothing is cleared for a whole block.
#[inline(always)]
fn columns(block: &[f64], width: usize, f: impl Fn(f64) -> u64, out: &mut [[u64; BLOCK]; 3]) {
    #[inline(always)]
    fn fill<const W: usize>(block: &[f64], f: impl Fn(f64) -> u64, out: &mut [[u64; BLOCK]; 3]) {
        let (rows, _) = block.as_chunks::<W>();
        for (k, row) in rows.iter().enumerate() {
            for c in 0..W {
                out[c][k] = f(row[c]);
            }
        }
    }
    match width {
        3 => fill::<3>(block, f, out),
        2 => fill::<2>(block, f, out),
        _ => fill::<1>(block, f, out),
    }
    let rows = block.len() / width;
    for c in out.iter_mut() {
        c[rows..].fill(0);
    }
}

/// `2^(e − 1075)` for a biased unit exponent `e` in 1..=2046.
fn unit(e: i32) -> f64 {
    let q = e - 1075;
    if q >= -1022 {
        f64::from_bits(((q + 1023) as u64) << 52)
    } else {
        f64::from_bits(1 << (q + 1074))
    }
}

/// A lossless block's field width in bits (0..=64) and the biased exponent
/// of its smallest unit in the last place: each field is
/// `magnitude << 1 | sign` for the value `magnitude · 2^(unit − 1075)`.
#[derive(Debug, PartialEq)]
struct ExactBlock {
    k: u32,
    unit: i32,
}

/// The fields of one block of `bits` (zero-padded to [`BLOCK`]) into
/// `fields`, or `None` when it is stored raw: it holds an infinity, a NaN
/// or a subnormal, or its magnitudes span more than 63 bits. The rule,
/// which every implementation follows to the bit (level files do not
/// depend on the CPU): for a nonzero value of biased exponent e and
/// mantissa m (with the implicit bit), its lowest set bit is at e + tz(m);
/// the unit is the smallest of those (1 in a block of zeros); the widest
/// magnitude is at most bit max(e) + 52 − unit.
#[inline(always)]
fn exact_fields_portable(bits: &[u64; BLOCK], fields: &mut [u64; BLOCK]) -> Option<ExactBlock> {
    let (mut lo, mut emax, mut odd) = (i32::MAX, 0i32, false);
    for &b in bits {
        let a = b & !(1 << 63);
        let e = (a >> 52) as i32;
        // Infinities, NaNs and subnormals go raw.
        odd |= e == 0x7ff || (e == 0 && a != 0);
        if a != 0 {
            let m = (a & FRACTION) | 1 << 52;
            lo = lo.min(e + m.trailing_zeros() as i32);
            emax = emax.max(e);
        }
    }
    let lo = if lo == i32::MAX { 1 } else { lo };
    if odd || emax + 52 - lo > 62 {
        return None;
    }
    let mut any = 0;
    for (f, &b) in fields.iter_mut().zip(bits) {
        let a = b & !(1 << 63);
        let e = (a >> 52) as i32;
        let m = if a == 0 { 0 } else { (a & FRACTION) | 1 << 52 };
        // −52 ≤ e − lo ≤ 10 for a nonzero value.
        let magnitude = if e >= lo {
            m << (e - lo)
        } else {
            m >> (lo - e).min(63)
        };
        *f = magnitude << 1 | b >> 63;
        any |= *f;
    }
    Some(ExactBlock {
        k: 64 - any.leading_zeros(),
        unit: lo,
    })
}

/// [`exact_fields_portable`] on four values per instruction. The lowest
/// set bit of m is isolated (m & −m, a power of two ≤ 2^52) and its
/// position read from the exponent of that integer as an f64, converted
/// exactly by the 2^52 trick (an add, not an or: 2^52 itself carries into
/// the exponent); the shifts are AVX2's per-lane ones, which
/// give 0 for counts beyond 63 (so a negative count shifts a value out).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
fn exact_fields_avx2(bits: &[u64; BLOCK], fields: &mut [u64; BLOCK]) -> Option<ExactBlock> {
    use std::arch::x86_64::*;
    let p = bits.as_ptr() as *const __m256i;
    let abs = _mm256_set1_epi64x(i64::MAX);
    let frac = _mm256_set1_epi64x(FRACTION as i64);
    let implicit = _mm256_set1_epi64x(1 << 52);
    let magic = _mm256_set1_epi64x(0x4330_0000_0000_0000);
    let two52 = _mm256_set1_pd(4503599627370496.0);
    let zero = _mm256_setzero_si256();
    // Exponents and bit positions are below 2^12, so 32-bit lanes' min and
    // max give the 64-bit lanes' (their high halves are 0); a zero value
    // takes part as `none`, above every real one.
    let none = _mm256_set1_epi64x(0x7fff_ffff);
    // SAFETY: `bits` and `fields` are BLOCK = 16 × 4 u64, read and written
    // with unaligned loads and stores.
    unsafe {
        let (mut vlo, mut vemin, mut vemax) = (none, none, zero);
        // Each value's exponent and mantissa (0 for a zero), for the second
        // pass; from_fn writes them without clearing first.
        let em: [(__m256i, __m256i); BLOCK / 4] = std::array::from_fn(|i| {
            let a = _mm256_and_si256(_mm256_loadu_si256(p.add(i)), abs);
            let e = _mm256_srli_epi64::<52>(a);
            let zeros = _mm256_cmpeq_epi64(a, zero);
            let is_zero = _mm256_and_si256(zeros, none);
            let m = _mm256_or_si256(_mm256_and_si256(a, frac), implicit);
            let low = _mm256_and_si256(m, _mm256_sub_epi64(zero, m));
            let f = _mm256_sub_pd(_mm256_castsi256_pd(_mm256_add_epi64(low, magic)), two52);
            // e + 1023 + tz(m).
            let lsb = _mm256_add_epi64(e, _mm256_srli_epi64::<52>(_mm256_castpd_si256(f)));
            vlo = _mm256_min_epi32(vlo, _mm256_or_si256(lsb, is_zero));
            vemin = _mm256_min_epi32(vemin, _mm256_or_si256(e, is_zero));
            vemax = _mm256_max_epi32(vemax, e);
            (e, _mm256_andnot_si256(zeros, m))
        });
        let lanes = |v: __m256i| std::mem::transmute::<__m256i, [i64; 4]>(v);
        let lo = lanes(vlo).into_iter().min().expect("4");
        let emin = lanes(vemin).into_iter().min().expect("4");
        let emax = lanes(vemax).into_iter().max().expect("4") as i32;
        // Infinities, NaNs and subnormals go raw.
        if emax == 0x7ff || emin == 0 {
            return None;
        }
        let lo = if lo == 0x7fff_ffff {
            1
        } else {
            (lo - 1023) as i32
        };
        if emax + 52 - lo > 62 {
            return None;
        }
        let vlo = _mm256_set1_epi64x(lo as i64);
        let q = fields.as_mut_ptr() as *mut __m256i;
        let mut any = zero;
        for (i, &(e, m)) in em.iter().enumerate() {
            let magnitude = _mm256_or_si256(
                _mm256_sllv_epi64(m, _mm256_sub_epi64(e, vlo)),
                _mm256_srlv_epi64(m, _mm256_sub_epi64(vlo, e)),
            );
            let sign = _mm256_srli_epi64::<63>(_mm256_loadu_si256(p.add(i)));
            let f = _mm256_or_si256(_mm256_slli_epi64::<1>(magnitude), sign);
            _mm256_storeu_si256(q.add(i), f);
            any = _mm256_or_si256(any, f);
        }
        let any = lanes(any).iter().fold(0u64, |m, &x| m | x as u64);
        Some(ExactBlock {
            k: 64 - any.leading_zeros(),
            unit: lo,
        })
    }
}

/// Appends one lossless block (the bits of one component's `len` values,
/// zero-padded): the header, then the fields in the block's width
/// ([`pack_split`]), or every value's 8 bytes. `AVX2`: the fields come
/// from [`exact_fields_avx2`] (only from [`encode_avx2`], which runs once
/// the CPU is known to have it), else from [`exact_fields_portable`].
#[inline(always)]
fn pack_exact<const AVX2: bool>(
    bits: &[u64; BLOCK],
    len: usize,
    fields: &mut [u64; BLOCK],
    out: &mut AlignedBytes,
) {
    #[cfg(target_arch = "x86_64")]
    let found = if AVX2 {
        // SAFETY: AVX2 is true only inside encode_avx2, which encode calls
        // after detecting the CPU's AVX2.
        #[allow(unsafe_code)]
        unsafe {
            exact_fields_avx2(bits, fields)
        }
    } else {
        exact_fields_portable(bits, fields)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let found = exact_fields_portable(bits, fields);
    match found {
        Some(x) => {
            out.extend_from_slice(&[x.k as u8, x.unit as u8, (x.unit >> 8) as u8]);
            pack_split(&fields[..len], x.k, out);
        }
        None => {
            out.extend_from_slice(&[RAW, 0, 0]);
            for &b in &bits[..len] {
                out.extend_from_slice(&b.to_le_bytes());
            }
        }
    }
}

/// Reads one block written by [`pack_exact`] from the start of `src` into
/// `out[.. stride * len]` (every `stride`-th value), returning the bytes it
/// took.
fn unpack_exact(src: &[u8], out: &mut [f64], stride: usize, len: usize) -> Result<usize, String> {
    let head = src
        .get(..EXACT_HEADER)
        .ok_or("lossless block ends inside its header")?;
    let (k, e) = (head[0], u16::from_le_bytes([head[1], head[2]]) as i32);
    if k == RAW {
        let size = EXACT_HEADER + 8 * len;
        let body = src.get(EXACT_HEADER..size).ok_or("raw block ends early")?;
        for (v, b) in out.iter_mut().step_by(stride).zip(body.chunks_exact(8)) {
            *v = f64::from_le_bytes(b.try_into().expect("8"));
        }
        return Ok(size);
    }
    if k > 64 || !(1..=2046).contains(&e) {
        return Err(format!("block of {k}-bit fields with unit exponent {e}"));
    }
    let scale = unit(e);
    // Every magnitude has at most 53 significant bits and is below 2^63, so
    // the conversion and the scaling by a power of two are exact.
    let used = unpack_split(&src[EXACT_HEADER..], k as u32, len, out, stride, |w| {
        f64::from_bits(((w >> 1) as i64 as f64 * scale).to_bits() | w << 63)
    })?;
    Ok(EXACT_HEADER + used)
}

/// Appends `words` of `k` ≤ 64 bits in two parts: the low `8·(k / 8)` bits
/// of each word as whole bytes, word after word; then the top `k % 8` bits
/// of each, bit-packed in groups of eight words (each group exactly
/// `k % 8` bytes, least significant bit first). Both are one unaligned
/// store per word or group, without a carried bit position.
#[inline(always)]
fn pack_split(words: &[u64], k: u32, out: &mut AlignedBytes) {
    let (bytes, rest) = ((k / 8) as usize, (k % 8) as usize);
    let n = words.len();
    let size = n * bytes + (n * rest).div_ceil(8);
    // Every store is 8 bytes: the last one's spill goes in 8 bytes of slack.
    let buf = out.append(size + 8).as_mut_ptr();
    let (groups, tail) = words.as_chunks::<8>();
    // rest > 0 only when bytes < 8, so the shift is below 64.
    let shift = (8 * bytes as u32).min(63);
    let top = |group: &[u64]| {
        let mut acc = 0u64;
        for (i, &w) in group.iter().enumerate() {
            acc |= (w >> shift) << (rest * i);
        }
        acc
    };
    // SAFETY: `buf` has size + 8 bytes. Word i's store covers bytes
    // i·bytes .. i·bytes + 8 ≤ n·bytes + 8 ≤ size + 8; group g's covers
    // n·bytes + g·rest .. + 8 ≤ size + 8 (g·rest < n·rest / 8 + rest ≤
    // ⌈n·rest/8⌉). Groups are stored after the words and in order, each
    // overwriting the spill of the store before it with its own bytes.
    #[allow(unsafe_code)]
    unsafe {
        for (i, &w) in words.iter().enumerate() {
            buf.add(i * bytes).cast::<u64>().write_unaligned(w.to_le());
        }
        if rest > 0 {
            let at = buf.add(n * bytes);
            for (g, group) in groups.iter().enumerate() {
                at.add(g * rest)
                    .cast::<u64>()
                    .write_unaligned(top(group).to_le());
            }
            if !tail.is_empty() {
                at.add(groups.len() * rest)
                    .cast::<u64>()
                    .write_unaligned(top(tail).to_le());
            }
        }
    }
    out.truncate(out.len() - 8);
}

/// Reads `len` words written by [`pack_split`] in `k` bits from the start
/// of `src`, storing `value(word)` into every `stride`-th element of `out`;
/// returns the bytes they took.
#[inline(always)]
fn unpack_split(
    src: &[u8],
    k: u32,
    len: usize,
    out: &mut [f64],
    stride: usize,
    value: impl Fn(u64) -> f64,
) -> Result<usize, String> {
    let size = len * (k / 8) as usize + (len * (k % 8) as usize).div_ceil(8);
    let body = src.get(..size).ok_or("block ends early")?;
    assert!(len <= BLOCK && out.len() > (len.max(1) - 1) * stride);
    // Every word is one unaligned 8-byte load: from the frame itself where
    // 8 bytes follow the block (all but a frame's last blocks), else from a
    // padded copy.
    match src.get(..size + 8) {
        Some(padded) => unpack_padded(padded, k, len, out, stride, value),
        None => {
            let mut copy = [0u8; BLOCK * MAX_BITS / 8 + 8];
            copy[..size].copy_from_slice(body);
            unpack_padded(&copy[..size + 8], k, len, out, stride, value)
        }
    }
    Ok(size)
}

/// [`unpack_split`] from bytes with 8 to spare after the block.
#[inline(always)]
fn unpack_padded(
    padded: &[u8],
    k: u32,
    len: usize,
    out: &mut [f64],
    stride: usize,
    value: impl Fn(u64) -> f64,
) {
    let (bytes, rest) = ((k / 8) as usize, (k % 8) as usize);
    let low_mask = if bytes == 8 {
        u64::MAX
    } else {
        (1u64 << (8 * bytes)) - 1
    };
    let rest_mask = (1u64 << rest) - 1;
    // rest > 0 only when bytes < 8, and high is 0 otherwise.
    let shift = (8 * bytes as u32).min(63);
    let at = len * bytes;
    let src = padded.as_ptr();
    let dst = out.as_mut_ptr();
    // SAFETY: padded holds the block's size bytes and 8 more, and every
    // load of 8 bytes starts at most at the block's last byte: word n at
    // n·bytes < len·bytes ≤ size, group g at len·bytes + g·rest < size
    // (for rest > 0). Stores go to out[n·stride] for n < len, in bounds by
    // unpack_split's assertion.
    #[allow(unsafe_code)]
    unsafe {
        let word = |at: usize| u64::from_le(src.add(at).cast::<u64>().read_unaligned());
        for g in 0..len.div_ceil(8) {
            let top = if rest > 0 { word(at + g * rest) } else { 0 };
            for i in 0..8.min(len - 8 * g) {
                let n = 8 * g + i;
                let low = word(n * bytes) & low_mask;
                let high = (top >> (rest * i)) & rest_mask;
                *dst.add(n * stride) = value(low | high << shift);
            }
        }
    }
}

/// Appends one block of quantised words: a byte K (the bits of the largest
/// word), then the words in K bits ([`pack_split`]).
#[inline(always)]
fn pack_words(words: &[u64], out: &mut AlignedBytes) {
    let k = 64 - words.iter().fold(0, |m, &w| m | w).leading_zeros();
    debug_assert!(k <= MAX_WORD_BITS);
    out.extend_from_slice(&[k as u8]);
    pack_split(words, k, out);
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
    let used = unpack_split(&src[1..], k, len, out, stride, |w| {
        unzigzag(w) as f64 * step
    })?;
    Ok(1 + used)
}

/// Appends the blocks of `values` (rows × `width`, row-major) to `out`. A
/// frame is its blocks in order, so a frame encoded in pieces whose rows
/// (all but the last) are multiples of [`BLOCK`] has the bytes of the
/// frame encoded at once: decompose encodes each chunk of rows while it is
/// still in cache.
pub fn encode(values: &[f64], width: usize, codec: Codec, out: &mut AlignedBytes) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("bmi1")
        && std::arch::is_x86_feature_detected!("bmi2")
        && std::arch::is_x86_feature_detected!("lzcnt")
    {
        // SAFETY: the CPU has the features, checked just above.
        #[allow(unsafe_code)]
        unsafe {
            encode_avx2(values, width, codec, out)
        };
        return;
    }
    encode_blocks::<false>(values, width, codec, out);
}

/// [`encode`] compiled for AVX2 (variable 64-bit shifts, vector selects)
/// and single-instruction bit counts, which the block loops vectorise to;
/// the lossless fields with [`exact_fields_avx2`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2,lzcnt")]
fn encode_avx2(values: &[f64], width: usize, codec: Codec, out: &mut AlignedBytes) {
    encode_blocks::<true>(values, width, codec, out);
}

/// [`encode`]'s body; `AVX2` as for [`pack_exact`].
#[inline(always)]
fn encode_blocks<const AVX2: bool>(
    values: &[f64],
    width: usize,
    codec: Codec,
    out: &mut AlignedBytes,
) {
    match codec {
        Codec::Lossless => {
            let mut fields = [0u64; BLOCK];
            pack_blocks(values, width, f64::to_bits, out, |col, len, out| {
                pack_exact::<AVX2>(col, len, &mut fields, out)
            });
        }
        Codec::Quantized { step } => {
            // decompose checks that |value / step| < 2^51, so the rounding
            // is exact and every zigzag word is below 2^52.
            let inv = 1.0 / step;
            let word = |v: f64| zigzag(round_small(v * inv));
            pack_blocks(values, width, word, out, |col, len, out| {
                pack_words(&col[..len], out)
            });
        }
    }
}

/// Walks a frame's blocks in their order (the inverse of
/// [`for_each_block`]): for each row block of [`BLOCK`] rows, each
/// component's `word(value)`s (zero past the block's rows) go to
/// `pack(column, rows, out)`.
#[inline(always)]
fn pack_blocks(
    values: &[f64],
    width: usize,
    word: impl Fn(f64) -> u64,
    out: &mut AlignedBytes,
    mut pack: impl FnMut(&[u64; BLOCK], usize, &mut AlignedBytes),
) {
    let rows = values.len() / width;
    let mut words = [[0u64; BLOCK]; 3];
    for b0 in (0..rows).step_by(BLOCK) {
        let len = BLOCK.min(rows - b0);
        let block = &values[b0 * width..(b0 + len) * width];
        columns(block, width, &word, &mut words);
        for col in &words[..width] {
            pack(col, len, out);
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
    match codec {
        Codec::Lossless => {
            for_each_block(bytes, rows, width, |src, b0, len, c| {
                unpack_exact(src, &mut out[b0 * width + c..], width, len)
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
            let mut buf = AlignedBytes::default();
            encode(&values, width, Codec::Lossless, &mut buf);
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
            encode(&values, width, Codec::Lossless, &mut bytes);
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

    /// Blocks of every kind: exact differences of nearby values (narrow),
    /// zeros among them, signed zeros only, a zero crossing wide enough to
    /// go raw, subnormals, infinities and NaNs, powers of two, and random
    /// bits.
    fn odd_blocks() -> Vec<[u64; BLOCK]> {
        let mut rand = crate::testing::xorshift(0x2545_f491_4f6c_dd1d);
        let mut blocks = Vec::new();
        for kind in 0..12 {
            for _ in 0..20 {
                let mut b = [0u64; BLOCK];
                for (i, v) in b.iter_mut().enumerate() {
                    let f = (rand() % 1_000_000) as f64 * 1e-3 + 1.0;
                    let g = f + (rand() % 1000) as f64 * 1e-9 - 5e-7;
                    let x = match kind {
                        0 => f - g,
                        1 if i % 5 == 0 => 0.0,
                        1 => (f - g) * 1e-200,
                        2 => {
                            if i % 2 == 0 {
                                -0.0
                            } else {
                                0.0
                            }
                        }
                        3 => {
                            if i == 7 {
                                1e-20
                            } else {
                                f - g
                            }
                        }
                        4 => {
                            if i == 3 {
                                f64::from_bits(rand() % (1 << 52))
                            } else {
                                f - g
                            }
                        }
                        5 => [f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1.0][i % 4],
                        6 => ((i as i32 - 30) as f64).exp2() * if i % 3 == 0 { -1.0 } else { 1.0 },
                        7 => f64::from_bits(rand()),
                        8 => f64::MAX / (1 + i) as f64,
                        9 => f64::MIN_POSITIVE * (1 + i) as f64,
                        10 if i > 40 => 0.0,
                        _ => -(f - g) * 3.0,
                    };
                    *v = x.to_bits();
                }
                blocks.push(b);
            }
        }
        blocks
    }

    /// Level files do not depend on the CPU: the AVX2 path gives the
    /// portable fields, units and raw decisions to the bit.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn every_cpu_gives_the_same_lossless_blocks() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        for b in odd_blocks() {
            let (mut want, mut got) = ([0u64; BLOCK], [0u64; BLOCK]);
            let w = exact_fields_portable(&b, &mut want);
            // SAFETY: the CPU has AVX2, checked above.
            #[allow(unsafe_code)]
            let g = unsafe { exact_fields_avx2(&b, &mut got) };
            assert_eq!(g, w, "{:x?}", &b[..8]);
            if w.is_some() {
                assert_eq!(got, want, "{:x?}", &b[..8]);
            }
        }
    }

    #[test]
    fn lossless_blocks_round_trip_every_kind_of_value() {
        let blocks = odd_blocks();
        let values: Vec<f64> = blocks
            .iter()
            .flatten()
            .map(|&b| f64::from_bits(b))
            .collect();
        for width in [1, 3] {
            let values = &values[..values.len() / width * width];
            let mut bytes = AlignedBytes::default();
            encode(values, width, Codec::Lossless, &mut bytes);
            let mut out = vec![0.0; values.len()];
            decode(bytes.as_slice(), width, Codec::Lossless, &mut out).unwrap();
            for (a, b) in values.iter().zip(&out) {
                assert_eq!(a.to_bits(), b.to_bits(), "{a:e}");
            }
        }
    }

    /// The differences of values near 1..1000 that are 1e-6 apart carry
    /// about 30 significant bits, not 53: a block stores them in the bits
    /// they need.
    #[test]
    fn exact_differences_are_stored_in_their_significant_bits() {
        let b = odd_blocks()[0];
        let x = exact_fields_portable(&b, &mut [0; BLOCK]).expect("narrow");
        assert!(x.k <= 40, "{} bits", x.k);
        let values: Vec<f64> = b.iter().map(|&v| f64::from_bits(v)).collect();
        let mut bytes = AlignedBytes::default();
        encode(&values, 1, Codec::Lossless, &mut bytes);
        assert_eq!(bytes.len(), EXACT_HEADER + BLOCK * x.k as usize / 8);
        assert_eq!(bytes.as_slice()[0] as u32, x.k);
    }

    /// Every field width, full and short blocks, at the end of the bytes
    /// (the padded copy) and with bytes after them (read in place).
    #[test]
    fn split_fields_round_trip_at_every_width() {
        let mut rand = crate::testing::xorshift(0x9e37_79b9_7f4a_7c15);
        for k in 0..=64u32 {
            for len in [64usize, 17, 8, 1] {
                let words: Vec<u64> = (0..len)
                    .map(|_| {
                        let w = rand();
                        if k == 64 { w } else { w & ((1u64 << k) - 1) }
                    })
                    .collect();
                let mut buf = AlignedBytes::default();
                pack_split(&words, k, &mut buf);
                assert_eq!(buf.len(), (len * k as usize).div_ceil(8));
                for extra in [0usize, 8, 3] {
                    let mut bytes = buf.as_slice().to_vec();
                    bytes.extend(std::iter::repeat_n(0xa5u8, extra));
                    let mut out = vec![0.0; 2 * len];
                    let used = unpack_split(&bytes, k, len, &mut out, 2, f64::from_bits).unwrap();
                    assert_eq!(used, buf.len());
                    for (n, &w) in words.iter().enumerate() {
                        assert_eq!(out[2 * n].to_bits(), w, "k {k} len {len} word {n}");
                    }
                }
            }
        }
    }

    /// The integer-only rounding is round-half-to-even, as the float
    /// rounding it replaced: halves, signs, zeros and magnitudes up to 2^51.
    #[test]
    fn rounding_by_bits_is_the_float_rounding() {
        let mut rand = crate::testing::xorshift(99);
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
        ];
        xs.extend([(1u64 << 51) as f64 - 0.5, -((1u64 << 51) as f64) + 0.5]);
        for _ in 0..100_000 {
            let r = rand();
            let scale = 2f64.powi((r % 52) as i32);
            let x = (rand() as f64 / u64::MAX as f64 - 0.5) * scale;
            xs.extend([x, x.round() + 0.5, x.round() - 0.5]);
        }
        for x in xs {
            const M: f64 = 6755399441055744.0;
            assert_eq!(round_small(x), ((x + M) - M) as i64, "{x:e}");
        }
    }

    #[test]
    fn quantised_frames_are_within_half_a_step_and_store_few_bits() {
        let step = 1e-7;
        let codec = Codec::Quantized { step };
        let values: Vec<f64> = (0..6000)
            .map(|i| ((i as f64) * 0.731).sin() * 3e-4)
            .collect();
        let mut buf = AlignedBytes::default();
        encode(&values, 3, codec, &mut buf);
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
        // Blocks are appended after what the buffer holds, which stays.
        let mut buf = AlignedBytes::default();
        buf.extend_from_slice(&[7u8; 50]);
        encode(&zeros, 1, codec, &mut buf);
        assert_eq!(buf.as_slice()[..50], [7u8; 50]);
        let bytes = &buf.as_slice()[50..];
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
        encode(&values, 1, codec, &mut buf);
        let mut out = vec![0.0; values.len()];
        decode(buf.as_slice(), 1, codec, &mut out).unwrap();
        assert_eq!(out, values);
        for cut in [0, 1, buf.len() / 2, buf.len() - 1] {
            assert!(decode(&buf.as_slice()[..cut], 1, codec, &mut out).is_err());
        }
    }
}
