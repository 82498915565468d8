//! Kernel-only timing: 32 relax passes (or $KB_PASSES) over a store's CSR,
//! no encode/IO.
use meshbands::relax::pass::relax_rows;
use meshbands::store::Store;
use rayon::prelude::*;
use std::time::Instant;

fn main() {
    let root = std::env::args().nth(1).expect("STORE");
    let mode = std::env::args().nth(2).unwrap_or_default();
    let store = Store::open(std::path::Path::new(&root)).unwrap();
    let csr = store.csr().unwrap();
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
                        let (x, y) = (
                            csr.row_ptr()[r0] as usize,
                            csr.row_ptr()[r0 + rows] as usize,
                        );
                        let mut s = 0.0;
                        let mut t = 0u64;
                        for (&j, &w) in csr.cols()[x..y].iter().zip(&csr.weights()[x..y]) {
                            s += w;
                            t += j as u64;
                        }
                        for (r, v) in o.chunks_exact_mut(3).enumerate() {
                            v[0] = a[3 * (r0 + r)] + s;
                            v[1] = t as f64;
                            v[2] = a[3 * (r0 + r) + 2];
                        }
                        d[0] = s + csr.row_ptr()[r0 + rows / 2] as f64;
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
        // The bits of the last level, to compare kernels.
        println!("crc {:08x}", crc32fast::hash(bytemuck::cast_slice(&a)));
    }
    println!(
        "{mode}: {passes} passes {s:.3} s, {:.1} M v-l/s, threads {}",
        passes as f64 * n as f64 / s / 1e6,
        rayon::current_num_threads()
    );
}
