//! The detail codecs against the zstd layouts they replaced (codecs 1 and
//! 2), on real details: relaxes a store `levels`
//! times in memory and puts every frame through both, and through the
//! quantised codec at a step of 1e-9 mesh units. Sizes in bytes per value,
//! times in ns per value on one thread.
//!
//! `cargo run --release --example codec_study -- STORE [LEVELS]`
//! (`LOSSLESS_ONLY=1` skips the quantised codec). The quantised codec is
//! compared with zstd of its integers' byte planes (codec 2).
use meshbands::relax::pass::relax_rows;
use meshbands::store::Store;
use meshbands::store::level::{Codec, FrameEncoder, decode_frame, encode_frame_into};
use std::time::Instant;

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
    let mut enc = FrameEncoder::new();
    let mut out = vec![0.0; frame];
    let mut recycled = meshbands::store::AlignedBytes::default();
    let mut cctx = zstd::bulk::Compressor::new(1).unwrap();
    let (mut zstd_bytes, mut zstd_secs) = (0usize, 0.0);
    let mut packed_bytes = 0usize;
    let codecs: &[Codec] = if std::env::var("LOSSLESS_ONLY").is_ok() {
        &[Codec::Lossless]
    } else {
        &[Codec::Lossless, Codec::Quantized { step: 1e-9 }]
    };
    for &codec in codecs {
        let (mut te, mut td, mut bytes) = (0.0, 0.0, 0usize);
        a.copy_from_slice(store.values.values());
        for _ in 0..levels {
            relax_rows::<3>(&csr, &a, 1.0, 0, &mut b, &mut d);
            std::mem::swap(&mut a, &mut b);
            for f in d.chunks(frame) {
                let t = Instant::now();
                let e = encode_frame_into(f, w, codec, &mut enc, std::mem::take(&mut recycled));
                te += t.elapsed().as_secs_f64();
                bytes += e.bytes.len();
                let t = Instant::now();
                decode_frame(e.bytes.as_slice(), w, codec, &mut out[..f.len()]).unwrap();
                td += t.elapsed().as_secs_f64();
                recycled = e.bytes;
                if let Codec::Quantized { step } = codec {
                    // The first quantised layout (codec 2): zigzag integers'
                    // nonzero byte planes, zstd level 1.
                    let zz: Vec<u64> = f
                        .iter()
                        .map(|v| {
                            let q = (v / step).round() as i64;
                            ((q << 1) ^ (q >> 63)) as u64
                        })
                        .collect();
                    let max = zz.iter().fold(0, |m, &z| m | z);
                    let nbytes = (64 - max.leading_zeros() as usize).div_ceil(8);
                    let planes: Vec<u8> = (0..nbytes)
                        .flat_map(|b| zz.iter().map(move |z| (z >> (8 * b)) as u8))
                        .collect();
                    packed_bytes += 1 + cctx.compress(&planes).unwrap().len();
                }
                if codec == Codec::Lossless {
                    let rows = f.len() / w;
                    let mut planes = vec![0u8; 2 * f.len()];
                    for (i, v) in f.iter().enumerate() {
                        let (r, c) = (i / w, i % w);
                        planes[2 * c * rows + r] = (v.to_bits() >> 48) as u8;
                        planes[(2 * c + 1) * rows + r] = (v.to_bits() >> 56) as u8;
                    }
                    let t = Instant::now();
                    zstd_bytes += 6 * f.len() + cctx.compress(&planes).unwrap().len();
                    zstd_secs += t.elapsed().as_secs_f64();
                }
            }
        }
        // The same frame again and again: the codec's own cost, in cache,
        // as decompose sees it (its detail frames are per-thread buffers).
        let f = &d[..frame.min(d.len())];
        let t = Instant::now();
        for _ in 0..100 {
            let e = encode_frame_into(f, w, codec, &mut enc, std::mem::take(&mut recycled));
            recycled = e.bytes;
        }
        let hot = t.elapsed().as_secs_f64() / (100 * f.len()) as f64 * 1e9;
        let t = Instant::now();
        for _ in 0..100 {
            decode_frame(recycled.as_slice(), w, codec, &mut out[..f.len()]).unwrap();
        }
        let hot_dec = t.elapsed().as_secs_f64() / (100 * f.len()) as f64 * 1e9;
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
        if let Codec::Quantized { .. } = codec {
            println!(
                "zstd of the integers' byte planes (codec 2): {:.3} B/value",
                packed_bytes as f64 / vals
            );
        }
        if codec == Codec::Lossless {
            println!(
                "zstd of the high byte planes (codec 1): {:.3} B/value, zstd alone {:.2} ns/value",
                zstd_bytes as f64 / vals,
                zstd_secs / vals * 1e9
            );
        }
    }
}
