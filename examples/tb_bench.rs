//! Temporal blocking probe, one thread: two levels per sweep over the rows
//! vs two plain sweeps. Checks the bits agree.
use meshbands::relax::pass::relax_rows;
use meshbands::store::Store;
use std::time::Instant;

fn main() {
    let root = std::env::args().nth(1).expect("STORE");
    let bsz: usize = std::env::args().nth(2).map_or(8192, |s| s.parse().unwrap());
    let store = Store::open(std::path::Path::new(&root)).unwrap();
    let csr = store.csr().unwrap();
    let n = csr.row_ptr().len() - 1;
    let row_max: Vec<usize> = (0..n)
        .map(|r| {
            let (a, b) = (csr.row_ptr()[r] as usize, csr.row_ptr()[r + 1] as usize);
            csr.cols()[a..b]
                .iter()
                .map(|&j| j as usize)
                .max()
                .unwrap_or(r)
                .max(r)
        })
        .collect();
    let f0 = store.values.values().to_vec();
    let mut d = vec![0.0; 3 * bsz];
    // plain
    let (mut a, mut b) = (f0.clone(), vec![0.0; f0.len()]);
    let t = Instant::now();
    for _ in 0..16 {
        for (f, g) in [(&a, &mut b)] {
            for (c, o) in g.chunks_mut(3 * bsz).enumerate() {
                relax_rows::<3>(&csr, f, 1.0, c * bsz, o, &mut d[..o.len()]);
            }
        }
        for (c, o) in a.chunks_mut(3 * bsz).enumerate() {
            relax_rows::<3>(&csr, &b, 1.0, c * bsz, o, &mut d[..o.len()]);
        }
    }
    let plain = t.elapsed().as_secs_f64();
    let plain_out = a.clone();
    // blocked
    let (mut a, mut b) = (f0.clone(), vec![0.0; f0.len()]);
    let mut d2 = vec![0.0; 3 * bsz];
    let mut deferred = 0usize;
    let t = Instant::now();
    for _ in 0..16 {
        let mut done2 = 0usize;
        let mut late: Vec<usize> = Vec::new();
        let nb = n.div_ceil(bsz);
        for blk in 0..=nb {
            if blk < nb {
                let (lo, hi) = (blk * bsz, ((blk + 1) * bsz).min(n));
                relax_rows::<3>(
                    &csr,
                    &a,
                    1.0,
                    lo,
                    &mut b[3 * lo..3 * hi],
                    &mut d[..3 * (hi - lo)],
                );
            }
            let ready = ((blk + 1) * bsz).min(n); // level-1 rows < ready are done
            let upto = if blk < nb {
                ready.saturating_sub(bsz)
            } else {
                n
            };
            // level 2 for rows done2..upto whose neighbours are < ready; runs of ready rows
            let mut r = done2;
            while r < upto {
                let s = r;
                while r < upto && row_max[r] < ready {
                    r += 1;
                }
                if r > s {
                    relax_rows::<3>(
                        &csr,
                        &b,
                        1.0,
                        s,
                        &mut a[3 * s..3 * r],
                        &mut d2[..3 * (r - s)],
                    );
                }
                while r < upto && row_max[r] >= ready {
                    late.push(r);
                    r += 1;
                }
            }
            done2 = upto.max(done2);
        }
        deferred += late.len();
        for &r in &late {
            let mut dd = [0.0; 3];
            relax_rows::<3>(&csr, &b, 1.0, r, &mut a[3 * r..3 * r + 3], &mut dd);
        }
    }
    let tb = t.elapsed().as_secs_f64();
    let same = a
        .iter()
        .zip(&plain_out)
        .all(|(x, y)| x.to_bits() == y.to_bits());
    println!(
        "block {bsz}: plain {plain:.3} s, blocked {tb:.3} s ({:.2}x), deferred rows/sweep {}, bitwise {same}",
        plain / tb,
        deferred / 16
    );
}
