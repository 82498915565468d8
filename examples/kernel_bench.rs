#![allow(unsafe_code)]
//! Kernel-only timing: 32 relax passes (or $KB_PASSES) over a store's CSR,
//! no encode/IO.
use meshbands::relax::pass::relax_rows;
use meshbands::store::Store;
use rayon::prelude::*;
use std::time::Instant;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn relax_avx2(
    csr: &meshbands::store::CsrParts<'_>,
    f: &[f64],
    step: f64,
    r0: usize,
    next: &mut [f64],
    detail: &mut [f64],
) {
    use std::arch::x86_64::*;
    let rows = next.len() / 3;
    let row_ptr = &csr.row_ptr[r0..r0 + rows + 1];
    let n = f.len() / 3;
    unsafe {
        let mask = _mm256_setr_epi64x(-1, -1, -1, 0);
        let vstep = _mm256_set1_pd(step);
        let sign = _mm256_set1_pd(-0.0);
        let fp = f.as_ptr();
        for r in 0..rows {
            let (a, b) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
            let i = r0 + r;
            let fi = _mm256_maskload_pd(fp.add(3 * i), mask);
            let mut acc = _mm256_setzero_pd();
            let cols = &csr.cols[a..b];
            let ws = &csr.weights[a..b];
            for k in 0..cols.len() {
                let j = *cols.get_unchecked(k) as usize;
                debug_assert!(j < n);
                let w = _mm256_set1_pd(*ws.get_unchecked(k));
                let fj = _mm256_maskload_pd(fp.add(3 * j), mask);
                acc = _mm256_add_pd(acc, _mm256_mul_pd(w, _mm256_sub_pd(fj, fi)));
            }
            let d = _mm256_mul_pd(vstep, acc);
            _mm256_maskstore_pd(next.as_mut_ptr().add(3 * r), mask, _mm256_add_pd(fi, d));
            _mm256_maskstore_pd(detail.as_mut_ptr().add(3 * r), mask, _mm256_xor_pd(d, sign));
        }
    }
    let _ = n;
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn relax_avx2_pad<const PAD: usize, const PF: usize>(
    csr: &meshbands::store::CsrParts<'_>,
    f: &[f64],
    step: f64,
    r0: usize,
    next: &mut [f64],
    detail: &mut [f64],
) {
    use std::arch::x86_64::*;
    let rows = next.len() / 3;
    let row_ptr = &csr.row_ptr[r0..r0 + rows + 1];
    let nnz = csr.cols.len();
    unsafe {
        let mask = _mm256_setr_epi64x(-1, -1, -1, 0);
        let vstep = _mm256_set1_pd(step);
        let sign = _mm256_set1_pd(-0.0);
        let fp = f.as_ptr();
        let cp = csr.cols.as_ptr();
        let wp = csr.weights.as_ptr();
        for r in 0..rows {
            let (a, b) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
            let len = b - a;
            let i = r0 + r;
            let fi = _mm256_maskload_pd(fp.add(3 * i), mask);
            let mut acc = _mm256_setzero_pd();
            if PF > 0 && b + PF <= nnz {
                for k in a + PF..b + PF {
                    _mm_prefetch::<_MM_HINT_T0>(fp.add(3 * *cp.add(k) as usize) as *const i8);
                }
            }
            if a + PAD <= nnz {
                for k in 0..PAD {
                    let live = k < len;
                    let j = if live { *cp.add(a + k) as usize } else { i };
                    let wv = if live { *wp.add(a + k) } else { 0.0 };
                    let w = _mm256_set1_pd(wv);
                    let fj = _mm256_maskload_pd(fp.add(3 * j), mask);
                    acc = _mm256_add_pd(acc, _mm256_mul_pd(w, _mm256_sub_pd(fj, fi)));
                }
                for k in PAD..len {
                    let j = *cp.add(a + k) as usize;
                    let w = _mm256_set1_pd(*wp.add(a + k));
                    let fj = _mm256_maskload_pd(fp.add(3 * j), mask);
                    acc = _mm256_add_pd(acc, _mm256_mul_pd(w, _mm256_sub_pd(fj, fi)));
                }
            } else {
                for k in 0..len {
                    let j = *cp.add(a + k) as usize;
                    let w = _mm256_set1_pd(*wp.add(a + k));
                    let fj = _mm256_maskload_pd(fp.add(3 * j), mask);
                    acc = _mm256_add_pd(acc, _mm256_mul_pd(w, _mm256_sub_pd(fj, fi)));
                }
            }
            let d = _mm256_mul_pd(vstep, acc);
            _mm256_maskstore_pd(next.as_mut_ptr().add(3 * r), mask, _mm256_add_pd(fi, d));
            _mm256_maskstore_pd(detail.as_mut_ptr().add(3 * r), mask, _mm256_xor_pd(d, sign));
        }
    }
}

fn main() {
    let root = std::env::args().nth(1).expect("STORE");
    let mode = std::env::args().nth(2).unwrap_or_default();
    let store = Store::open(std::path::Path::new(&root)).unwrap();
    let csr = store.csr();
    let f0 = store.values.values().to_vec();
    let n = f0.len() / 3;
    let mut a = f0.clone();
    let mut b = vec![0.0; a.len()];
    let chunk = 8192usize;
    let t = Instant::now();
    let passes: usize = std::env::var("KB_PASSES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(32);
    for _ in 0..passes {
        match mode.as_str() {
            "avx6" | "avx8" => {
                let six = mode == "avx6";
                b.par_chunks_mut(chunk * 3).enumerate().for_each_init(
                    || vec![0.0; chunk * 3],
                    |d, (c, o)| {
                        let d = &mut d[..o.len()];
                        if six {
                            unsafe { relax_avx2_pad::<6, 0>(&csr, &a, 1.0, c * chunk, o, d) };
                        } else {
                            unsafe { relax_avx2_pad::<6, 64>(&csr, &a, 1.0, c * chunk, o, d) };
                        }
                    },
                );
            }
            "avx2" => {
                b.par_chunks_mut(chunk * 3).enumerate().for_each_init(
                    || vec![0.0; chunk * 3],
                    |d, (c, o)| {
                        let d = &mut d[..o.len()];
                        unsafe { relax_avx2(&csr, &a, 1.0, c * chunk, o, d) };
                    },
                );
            }
            "det" => {
                b.par_chunks_mut(chunk * 3).enumerate().for_each_init(
                    || vec![0.0; chunk * 3],
                    |d, (c, o)| {
                        let d = &mut d[..o.len()];
                        relax_rows::<3>(&csr, &a, 1.0, c * chunk, o, d);
                    },
                );
            }
            "crc" => {
                let hs: Vec<crc32fast::Hasher> = b
                    .par_chunks_mut(chunk * 3)
                    .enumerate()
                    .map_init(
                        || vec![0.0; chunk * 3],
                        |d, (c, o)| {
                            let d = &mut d[..o.len()];
                            relax_rows::<3>(&csr, &a, 1.0, c * chunk, o, d);
                            let mut h = crc32fast::Hasher::new();
                            h.update(bytemuck::cast_slice(&o[..]));
                            h
                        },
                    )
                    .collect();
                let mut h = crc32fast::Hasher::new();
                for x in hs {
                    h.combine(&x);
                }
                std::hint::black_box(h.finalize());
            }
            "stream" => {
                b.par_chunks_mut(chunk * 3).enumerate().for_each_init(
                    || vec![0.0; chunk * 3],
                    |d, (c, o)| {
                        let r0 = c * chunk;
                        let rows = o.len() / 3;
                        let (x, y) = (csr.row_ptr[r0] as usize, csr.row_ptr[r0 + rows] as usize);
                        let mut s = 0.0;
                        let mut t = 0u64;
                        for (&j, &w) in csr.cols[x..y].iter().zip(&csr.weights[x..y]) {
                            s += w;
                            t += j as u64;
                        }
                        for (r, v) in o.chunks_exact_mut(3).enumerate() {
                            v[0] = a[3 * (r0 + r)] + s;
                            v[1] = t as f64;
                            v[2] = a[3 * (r0 + r) + 2];
                        }
                        d[0] = s + csr.row_ptr[r0 + rows / 2] as f64;
                    },
                );
            }
            _ => {
                b.par_chunks_mut(chunk * 3).enumerate().for_each_init(
                    || vec![0.0; chunk * 3],
                    |d, (c, o)| {
                        let d = &mut d[..o.len()];
                        relax_rows::<3>(&csr, &a, 1.0, c * chunk, o, d);
                    },
                );
            }
        }
        std::mem::swap(&mut a, &mut b);
    }
    let s = t.elapsed().as_secs_f64();
    if std::env::var("KB_HASH").is_ok() {
        println!("crc {:08x}", crc32fast::hash(bytemuck::cast_slice(&a)));
    }
    println!(
        "{mode}: {passes} passes {s:.3} s, {:.1} M v-l/s, threads {}",
        passes as f64 * n as f64 / s / 1e6,
        rayon::current_num_threads()
    );
}
