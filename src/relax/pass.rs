//! One streamed pass of the level operator over a range of rows: pure row
//! gathers with a fixed summation order, so the result does not depend on how
//! rows are split between threads.

#[cfg(target_arch = "x86_64")]
use crate::prefetch::prefetch;
use crate::store::CsrParts;

/// Computes, for rows `r0..r0 + detail.len() / W`,
///
/// ```text
/// acc_i    = Σ_j w_ij (f_j − f_i)          (eq. 5 in difference form)
/// detail_i = f_i − (f_i + step · acc_i)    (each operation rounded)
/// next_i   = f_i − detail_i
/// ```
///
/// The difference form keeps precision when values are far from zero: the
/// sum is over small differences, never over large values.
///
/// The detail is the difference of the two levels as stored numbers, not
/// `−step · acc_i`: it carries only the bits that the rounding of `next_i`
/// kept, so it is a multiple of the ulp of `f_i` and its low mantissa bits
/// are zero (about 2 of the 8 bytes on real scans, which the lossless codec
/// drops). Where `f_i − next_i` is exact (whenever `next_i` is within a
/// factor 2 of `f_i`, so all but about 1e-5 of the values of a grid whose
/// coordinates cross zero) the last line changes nothing; where it is not,
/// it makes `next_i = f_i − detail_i` hold bitwise, which is what replaying
/// a stored detail ([`undo_rows`]) computes.
///
/// `next` and `detail` are the rows' slices; `f` is the whole previous
/// level. A row without entries keeps its value (isolated or fixed
/// vertices) with detail +0.
pub fn relax_rows<const W: usize>(
    csr: &CsrParts<'_>,
    f: &[f64],
    step: f64,
    r0: usize,
    next: &mut [f64],
    detail: &mut [f64],
) {
    let rows = next.len() / W;
    assert_eq!(detail.len(), rows * W, "a detail per value");
    assert_eq!(f.len(), csr.rows() * W, "the previous level has every row");
    #[cfg(target_arch = "x86_64")]
    if W == 3 {
        if masked_moves_are_fast() {
            // SAFETY: masked_moves_are_fast checked that the CPU has AVX2.
            #[allow(unsafe_code)]
            unsafe {
                relax_rows_xyz_avx2(csr, f, step, r0, next, detail)
            };
        } else {
            relax_rows_xyz_pairs(csr, f, step, r0, next, detail);
        }
        return;
    }
    relax_rows_portable::<W>(csr, f, step, r0, next, detail);
}

/// Whether the AVX2 kernel, whose row loads and stores are masked moves,
/// is the one to use: on Intel CPUs with AVX2 it is. AMD's Zen cores run
/// masked moves (`vmaskmovpd`) as microcode; on a first-generation Zen the
/// AVX2 kernel is slower than the portable loop, and
/// [`relax_rows_xyz_pairs`] faster than both (`examples/kernel_bench`
/// times the kernels on a store).
#[cfg(target_arch = "x86_64")]
fn masked_moves_are_fast() -> bool {
    static FAST: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FAST.get_or_init(|| {
        // CPUID leaf 0 names the vendor in ebx, edx, ecx.
        let id = std::arch::x86_64::__cpuid(0);
        let intel = [id.ebx, id.edx, id.ecx] == [0x756e_6547, 0x4965_6e69, 0x6c65_746e];
        intel && std::arch::is_x86_feature_detected!("avx2")
    })
}

/// [`relax_rows`] in plain Rust, for any width and CPU.
fn relax_rows_portable<const W: usize>(
    csr: &CsrParts<'_>,
    f: &[f64],
    step: f64,
    r0: usize,
    next: &mut [f64],
    detail: &mut [f64],
) {
    let rows = next.len() / W;
    let row_ptr = &csr.row_ptr()[r0..r0 + rows + 1];
    // Rows as arrays: one bounds check per neighbour instead of W.
    let (fv, _) = f.as_chunks::<W>();
    let (next, _) = next.as_chunks_mut::<W>();
    let (detail, _) = detail.as_chunks_mut::<W>();
    for r in 0..rows {
        let (a, b) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
        let fi = fv[r0 + r];
        let mut acc = [0.0f64; W];
        for (&j, &w) in csr.cols()[a..b].iter().zip(&csr.weights()[a..b]) {
            let fj = fv[j as usize];
            for c in 0..W {
                acc[c] += w * (fj[c] - fi[c]);
            }
        }
        for c in 0..W {
            let d = fi[c] - (fi[c] + step * acc[c]);
            detail[r][c] = d;
            next[r][c] = fi[c] - d;
        }
    }
}

/// [`relax_rows`] for xyz rows with AVX2. A row's three values are one
/// vector (lane 3 masked off). The first [`UNROLLED`] neighbours are a loop
/// of fixed length, rows with fewer padded by the row itself with weight 0,
/// so the loop's exit does not mispredict on rows of 4, 5 or 6 neighbours
/// in no pattern. A padded term adds 0·(f_i − f_i) = +0 to a sum that is
/// never −0 (it starts at +0, and round-to-nearest gives −0 only from
/// −0 + −0), and every lane does the scalar loop's operations in its order,
/// without fused multiply-adds: the result is bitwise the scalar loop's, on
/// any CPU. The neighbour values [`PREFETCH`] entries ahead are prefetched.
/// On Intel CPUs it is faster than the scalar loop (`examples/kernel_bench`
/// times both).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
fn relax_rows_xyz_avx2(
    csr: &CsrParts<'_>,
    f: &[f64],
    step: f64,
    r0: usize,
    next: &mut [f64],
    detail: &mut [f64],
) {
    use std::arch::x86_64::*;
    let rows = next.len() / 3;
    let row_ptr = &csr.row_ptr()[r0..r0 + rows + 1];
    let (cols, weights) = (csr.cols(), csr.weights());
    let nnz = cols.len();
    let (fp, cp, wp) = (f.as_ptr(), cols.as_ptr(), weights.as_ptr());
    let mask = _mm256_setr_epi64x(-1, -1, -1, 0);
    let vstep = _mm256_set1_pd(step);
    let ahead = Ahead::new(csr, f, r0, rows);
    // SAFETY, for every access below: `CsrParts` guarantees that row_ptr
    // never decreases and ends at nnz and that every column is below the
    // row count, and relax_rows asserted f.len() == 3·rows: so entries
    // a..b < nnz and rows j < f.len() / 3 are in bounds, as are
    // i = r0 + r (row_ptr was sliced with bounds checks) and the output
    // rows r < next.len() / 3 == detail.len() / 3. A maskload or
    // maskstore of lane 3 is masked off: it neither reads nor writes that
    // element, and masked lanes do not fault.
    unsafe {
        // A macro, not a closure, so that it is compiled with AVX2 inline.
        macro_rules! load {
            ($row:expr) => {
                _mm256_maskload_pd(fp.add(3 * $row), mask)
            };
        }
        for r in 0..rows {
            let (a, b) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
            let len = b - a;
            let i = r0 + r;
            ahead.prefetch(r, a, b);
            let fi = load!(i);
            let mut acc = _mm256_setzero_pd();
            let mut k = a;
            if a + UNROLLED <= nnz {
                for u in 0..UNROLLED {
                    let live = u < len;
                    let j = if live { *cp.add(a + u) as usize } else { i };
                    let w = if live { *wp.add(a + u) } else { 0.0 };
                    let d = _mm256_sub_pd(load!(j), fi);
                    acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_set1_pd(w), d));
                }
                k = a + UNROLLED;
            }
            while k < b {
                let d = _mm256_sub_pd(load!(*cp.add(k) as usize), fi);
                acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_set1_pd(*wp.add(k)), d));
                k += 1;
            }
            let d = _mm256_sub_pd(fi, _mm256_add_pd(fi, _mm256_mul_pd(vstep, acc)));
            _mm256_maskstore_pd(detail.as_mut_ptr().add(3 * r), mask, d);
            _mm256_maskstore_pd(next.as_mut_ptr().add(3 * r), mask, _mm256_sub_pd(fi, d));
        }
    }
}

/// [`relax_rows`] for xyz rows with SSE2 (every x86-64 CPU), for CPUs where
/// masked moves are slow: a row's x and y are one 128-bit vector and z a
/// scalar, so no load or store reaches past the row, and two rows are
/// summed side by side, so that their two chains of additions overlap
/// instead of each waiting on the previous row's. Each row still adds its
/// neighbours' terms one by one in the CSR's order, with the scalar loop's
/// operations: the bits are the portable loop's. Neighbour values and the
/// streams are prefetched as in [`relax_rows_xyz_avx2`].
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
fn relax_rows_xyz_pairs(
    csr: &CsrParts<'_>,
    f: &[f64],
    step: f64,
    r0: usize,
    next: &mut [f64],
    detail: &mut [f64],
) {
    use std::arch::x86_64::*;
    let rows = next.len() / 3;
    assert_eq!(f.len(), csr.rows() * 3, "the previous level has every row");
    let row_ptr = &csr.row_ptr()[r0..r0 + rows + 1];
    let (fp, cp, wp) = (f.as_ptr(), csr.cols().as_ptr(), csr.weights().as_ptr());
    let (np, dp) = (next.as_mut_ptr(), detail.as_mut_ptr());
    // SAFETY, for every access below: as in relax_rows_xyz_avx2, `CsrParts`
    // guarantees entries a..b below the entry count and columns j below
    // the row count, so the three values at 3·j are in `f` (asserted to
    // hold every row), as are the rows i = r0 + r (row_ptr was sliced with
    // bounds checks); the output rows r < rows are in `next` and `detail`
    // (relax_rows asserted their lengths).
    unsafe {
        let vstep = _mm_set1_pd(step);
        let ahead = Ahead::new(csr, f, r0, rows);
        let load = |i: usize| (_mm_loadu_pd(fp.add(3 * i)), _mm_load_sd(fp.add(3 * i + 2)));
        // A macro, so that the accumulators stay in registers.
        macro_rules! term {
            ($k:expr, $fi:expr, $acc:expr) => {{
                let k = $k;
                let (xy, z) = load(*cp.add(k) as usize);
                let w = _mm_set1_pd(*wp.add(k));
                $acc.0 = _mm_add_pd($acc.0, _mm_mul_pd(w, _mm_sub_pd(xy, $fi.0)));
                $acc.1 = _mm_add_sd($acc.1, _mm_mul_sd(w, _mm_sub_sd(z, $fi.1)));
            }};
        }
        let finish = |r: usize, fi: (__m128d, __m128d), acc: (__m128d, __m128d)| {
            let dxy = _mm_sub_pd(fi.0, _mm_add_pd(fi.0, _mm_mul_pd(vstep, acc.0)));
            let dz = _mm_sub_sd(fi.1, _mm_add_sd(fi.1, _mm_mul_sd(vstep, acc.1)));
            _mm_storeu_pd(dp.add(3 * r), dxy);
            _mm_store_sd(dp.add(3 * r + 2), dz);
            _mm_storeu_pd(np.add(3 * r), _mm_sub_pd(fi.0, dxy));
            _mm_store_sd(np.add(3 * r + 2), _mm_sub_sd(fi.1, dz));
        };
        let zero = || (_mm_setzero_pd(), _mm_setzero_pd());
        let mut r = 0;
        while r + 1 < rows {
            let (a, m, b) = (
                row_ptr[r] as usize,
                row_ptr[r + 1] as usize,
                row_ptr[r + 2] as usize,
            );
            ahead.prefetch(r, a, b);
            let (f0, f1) = (load(r0 + r), load(r0 + r + 1));
            let (mut acc0, mut acc1) = (zero(), zero());
            let both = (m - a).min(b - m);
            for u in 0..both {
                term!(a + u, f0, acc0);
                term!(m + u, f1, acc1);
            }
            for k in a + both..m {
                term!(k, f0, acc0);
            }
            for k in m + both..b {
                term!(k, f1, acc1);
            }
            finish(r, f0, acc0);
            finish(r + 1, f1, acc1);
            r += 2;
        }
        if r < rows {
            let (a, b) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
            let f0 = load(r0 + r);
            let mut acc0 = zero();
            for k in a..b {
                term!(k, f0, acc0);
            }
            finish(r, f0, acc0);
        }
    }
}

/// What the x86-64 kernels prefetch ahead of row `r` (entries `a..b`): the
/// neighbour values [`PREFETCH`] entries on, and every fourth row the
/// column, weight, value and offset streams a few pages on, since the
/// hardware prefetchers stop at each 4 KiB page and the weights cross one
/// every 85 rows; without it, each page's first access waits on memory.
#[cfg(target_arch = "x86_64")]
struct Ahead<'a> {
    csr: &'a CsrParts<'a>,
    f: &'a [f64],
    r0: usize,
    rows: usize,
}

#[cfg(target_arch = "x86_64")]
impl<'a> Ahead<'a> {
    fn new(csr: &'a CsrParts<'a>, f: &'a [f64], r0: usize, rows: usize) -> Ahead<'a> {
        Ahead { csr, f, r0, rows }
    }

    #[inline(always)]
    fn prefetch(&self, r: usize, a: usize, b: usize) {
        let (cols, weights) = (self.csr.cols(), self.csr.weights());
        let nnz = cols.len();
        let i = self.r0 + r;
        if b + PREFETCH <= nnz {
            for &j in &cols[a + PREFETCH..b + PREFETCH] {
                prefetch(self.f, 3 * j as usize);
            }
        }
        if r.is_multiple_of(4)
            && a + STREAM_AHEAD + 8 <= nnz
            && i + STREAM_AHEAD / 4 < self.f.len() / 3
        {
            let next_rows = (i + STREAM_AHEAD / 4).min(self.r0 + self.rows);
            prefetch(weights, a + STREAM_AHEAD / 2);
            prefetch(cols, a + STREAM_AHEAD);
            prefetch(self.f, 3 * (i + STREAM_AHEAD / 4));
            prefetch(self.csr.row_ptr(), next_rows);
        }
    }
}

/// Neighbours per row in the AVX2 kernel's fixed-length loop: the most
/// common degree of a triangle mesh.
#[cfg(target_arch = "x86_64")]
const UNROLLED: usize = 6;

/// How many CSR entries ahead the AVX2 kernel prefetches neighbour values.
#[cfg(target_arch = "x86_64")]
const PREFETCH: usize = 64;

/// How many CSR entries ahead the AVX2 kernel prefetches the column stream
/// (4 KiB); the weights, values and offsets go half, a quarter and a quarter
/// as many entries or rows ahead (4, 6 and 2 KiB on a mesh of degree 6).
#[cfg(target_arch = "x86_64")]
const STREAM_AHEAD: usize = 1024;

/// `next = prev − detail`, the inverse of one level given its stored detail:
/// the very operation [`relax_rows`] (and the gaussian levels) made `next`
/// with, so bitwise equal to it.
pub fn undo_rows(prev: &[f64], detail: &[f64], next: &mut [f64]) {
    for ((n, p), d) in next.iter_mut().zip(prev).zip(detail) {
        *n = p - d;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dispatched kernel and each x86-64 one (pairs, and AVX2 where the
    /// CPU has it) give the portable loop's bits, on rows of 0 to 11 neighbours (some at the
    /// very end of the entries, where the fixed-length loop cannot read
    /// ahead), at any start row.
    #[test]
    fn every_kernel_gives_the_portable_bits() {
        let n = 500usize;
        let mut rand = crate::testing::xorshift(12345);
        let (mut row_ptr, mut cols, mut weights) = (vec![0u64], Vec::new(), Vec::new());
        for r in 0..n {
            let len = if r >= n - 3 {
                1 + r % 3
            } else {
                (rand() % 12) as usize
            };
            for _ in 0..len {
                cols.push((rand() % n as u64) as u32);
                weights.push((rand() % 1000) as f64 / 1000.0 / len as f64);
            }
            row_ptr.push(cols.len() as u64);
        }
        let csr = CsrParts::new(&row_ptr, &cols, &weights).unwrap();
        let f: Vec<f64> = (0..3 * n)
            .map(|i| ((i * 7919) % 1009) as f64 * 1e-3 - 0.4)
            .collect();
        for (r0, rows) in [(0, n), (17, 100), (3, 101), (n - 5, 5), (n - 1, 1)] {
            let mut want = (vec![0.0; 3 * rows], vec![0.0; 3 * rows]);
            relax_rows_portable::<3>(&csr, &f, 0.7, r0, &mut want.0, &mut want.1);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            // Runs a kernel into fresh outputs: it must give the portable bits.
            let check = |kernel: &dyn Fn(&mut [f64], &mut [f64])| {
                let mut got = (vec![0.0; 3 * rows], vec![0.0; 3 * rows]);
                kernel(&mut got.0, &mut got.1);
                assert_eq!(bits(&got.0), bits(&want.0));
                assert_eq!(bits(&got.1), bits(&want.1));
            };
            check(&|n, d| relax_rows::<3>(&csr, &f, 0.7, r0, n, d));
            #[cfg(target_arch = "x86_64")]
            {
                check(&|n, d| relax_rows_xyz_pairs(&csr, &f, 0.7, r0, n, d));
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2, checked just above.
                    #[allow(unsafe_code)]
                    check(&|n, d| unsafe { relax_rows_xyz_avx2(&csr, &f, 0.7, r0, n, d) });
                }
            }
        }
    }

    #[test]
    fn an_invalid_csr_is_refused() {
        let w = [0.5; 4];
        assert!(CsrParts::new(&[0, 2, 4], &[1, 0, 0, 1], &w).is_ok());
        assert!(
            CsrParts::new(&[0, 2, 4], &[1, 0, 0, 2], &w).is_err(),
            "column out of range"
        );
        assert!(
            CsrParts::new(&[0, 3, 2, 4], &[1, 0, 0, 1], &w).is_err(),
            "decreasing"
        );
        assert!(
            CsrParts::new(&[0, 2, 3], &[1, 0, 0, 1], &w).is_err(),
            "short"
        );
        assert!(
            CsrParts::new(&[1, 2, 4], &[1, 0, 0, 1], &w).is_err(),
            "offset start"
        );
        assert!(CsrParts::new(&[], &[], &[]).is_err());
        // The checks run in blocks of rows and entries: a fault deep in a
        // later block is found and named exactly.
        let n = 200_000usize;
        let row_ptr: Vec<u64> = (0..=n as u64).collect();
        let mut cols: Vec<u32> = (0..n as u32).map(|r| (r + 1) % n as u32).collect();
        let w = vec![1.0; n];
        assert!(CsrParts::new(&row_ptr, &cols, &w).is_ok());
        cols[150_001] = n as u32;
        let e = CsrParts::new(&row_ptr, &cols, &w).err().expect("refused");
        assert!(e.starts_with("entry 150001:"), "{e}");
        cols[150_001] = 0;
        let mut bad = row_ptr.clone();
        bad[140_000] = bad[140_001] + 1;
        let e = CsrParts::new(&bad, &cols, &w).err().expect("refused");
        assert_eq!(e, "row 140000 ends before it starts");
    }
}
