//! The detail codecs on real details, against zstd: relaxes a store
//! `levels` times in memory and puts every frame through the lossless codec
//! and through the quantised codec at a step of 1e-9 mesh units. Sizes in
//! bytes per value, times in ns per value on one thread.
//!
//! `cargo run --release --example codec_study -- STORE [LEVELS]`
//! (`LOSSLESS_ONLY=1` skips the quantised codec). The lossless codec is
//! compared with zstd (level 1) of the details' eight byte planes, and with
//! itself on `−step · acc`, the detail before it was defined as the
//! difference of the stored levels (whose low bits are noise). The
//! quantised codec is compared with zstd of its integers' byte planes (the
//! first quantised layout, codec 2).
use meshbands::relax::pass::relax_rows;
use meshbands::store::Store;
use meshbands::store::codec::Codec;
use meshbands::store::level::{decode_frame, encode_frame_into};
use std::time::Instant;

/// zstd level 1 of the nonzero byte planes of `words`.
fn zstd_planes(cctx: &mut zstd::bulk::Compressor, words: &[u64]) -> usize {
    let max = words.iter().fold(0, |m, &z| m | z);
    let nbytes = (64 - max.leading_zeros() as usize).div_ceil(8);
    let planes: Vec<u8> = (0..nbytes)
        .flat_map(|b| words.iter().map(move |z| (z >> (8 * b)) as u8))
        .collect();
    1 + cctx.compress(&planes).unwrap().len()
}

fn main() {
    let root = std::env::args().nth(1).expect("STORE");
    let levels: usize = std::env::args().nth(2).map_or(8, |s| s.parse().unwrap());
    let store = Store::open(std::path::Path::new(&root)).unwrap();
    let csr = store.csr().unwrap();
    let w = store.width();
    let mut a = store.values.values().to_vec();
    let mut b = vec![0.0; a.len()];
    let mut d = vec![0.0; a.len()];
    let frame = 65536 * w;
    let mut out = vec![0.0; frame];
    let mut recycled = meshbands::store::AlignedBytes::default();
    let mut cctx = zstd::bulk::Compressor::new(1).unwrap();
    let codecs: &[Codec] = if std::env::var("LOSSLESS_ONLY").is_ok() {
        &[Codec::Lossless]
    } else {
        &[Codec::Lossless, Codec::Quantized { step: 1e-9 }]
    };
    for &codec in codecs {
        let (mut te, mut td, mut bytes) = (0.0, 0.0, 0usize);
        let (mut zstd_bytes, mut rounded_bytes) = (0usize, 0usize);
        a.copy_from_slice(store.values.values());
        for _ in 0..levels {
            relax_rows::<3>(&csr, &a, 1.0, 0, &mut b, &mut d);
            for (k, f) in d.chunks(frame).enumerate() {
                let t = Instant::now();
                let e = encode_frame_into(f, w, codec, std::mem::take(&mut recycled));
                te += t.elapsed().as_secs_f64();
                bytes += e.bytes.len();
                let t = Instant::now();
                decode_frame(e.bytes.as_slice(), w, codec, &mut out[..f.len()]).unwrap();
                td += t.elapsed().as_secs_f64();
                if let Some((i, (x, y))) = f
                    .iter()
                    .zip(&out)
                    .enumerate()
                    // Within half a step, plus the rounding of x / step.
                    .find(|(_, (x, y))| (*x - *y).abs() > codec.max_error() + x.abs() * 1e-15)
                {
                    panic!("{codec:?}: value {i} of a frame: {x:e} decoded as {y:e}");
                }
                recycled = e.bytes;
                match codec {
                    Codec::Quantized { step } => {
                        let zz: Vec<u64> = f
                            .iter()
                            .map(|v| {
                                let q = (v / step).round() as i64;
                                ((q << 1) ^ (q >> 63)) as u64
                            })
                            .collect();
                        zstd_bytes += zstd_planes(&mut cctx, &zz);
                    }
                    Codec::Lossless => {
                        let bits: Vec<u64> = f.iter().map(|v| v.to_bits()).collect();
                        zstd_bytes += zstd_planes(&mut cctx, &bits);
                        // The detail as `−step · acc`, unrounded by `next`:
                        // the same frame's rows recomputed from `a`.
                        let r0 = k * 65536;
                        let rows = f.len() / w;
                        let prod: Vec<f64> = (0..rows * w)
                            .map(|i| {
                                let (r, c) = (r0 + i / w, i % w);
                                let row = csr.row_ptr()[r] as usize..csr.row_ptr()[r + 1] as usize;
                                let acc: f64 = csr.cols()[row.clone()]
                                    .iter()
                                    .zip(&csr.weights()[row])
                                    .map(|(&j, &wt)| wt * (a[j as usize * w + c] - a[r * w + c]))
                                    .sum();
                                -acc
                            })
                            .collect();
                        let e = encode_frame_into(&prod, w, codec, Default::default());
                        rounded_bytes += e.bytes.len();
                    }
                }
            }
            std::mem::swap(&mut a, &mut b);
        }
        // The same frame again and again: the codec's own cost, in cache,
        // as decompose sees it (its detail frames are per-thread buffers).
        let f = &d[..frame.min(d.len())];
        let reps: usize = std::env::var("HOT").map_or(100, |s| s.parse().unwrap());
        let t = Instant::now();
        for _ in 0..reps {
            let e = encode_frame_into(f, w, codec, std::mem::take(&mut recycled));
            recycled = e.bytes;
        }
        let hot = t.elapsed().as_secs_f64() / (reps * f.len()) as f64 * 1e9;
        let t = Instant::now();
        for _ in 0..reps {
            decode_frame(recycled.as_slice(), w, codec, &mut out[..f.len()]).unwrap();
        }
        let hot_dec = t.elapsed().as_secs_f64() / (reps * f.len()) as f64 * 1e9;
        println!(
            "{codec:?}, one frame in cache: encode {hot:.2} ns/value, decode {hot_dec:.2} ns/value"
        );
        let vals = (levels * a.len()) as f64;
        println!(
            "{codec:?}: {:.3} B/value, encode {:.2} ns/value, decode {:.2} ns/value",
            bytes as f64 / vals,
            te / vals * 1e9,
            td / vals * 1e9
        );
        match codec {
            Codec::Quantized { .. } => println!(
                "zstd of the integers' byte planes (codec 2): {:.3} B/value",
                zstd_bytes as f64 / vals
            ),
            Codec::Lossless => println!(
                "zstd of the byte planes: {:.3} B/value; this codec on −step·acc: {:.3} B/value",
                zstd_bytes as f64 / vals,
                rounded_bytes as f64 / vals
            ),
        }
    }
}
