//! The locality order: vertices along a 3-D Hilbert curve over their
//! positions, quantised to 21 bits per axis in the bounding box (one scale for
//! all axes, so that cells stay cubes and a flat scan uses a flat curve).

/// Bits per axis; three axes give a 63-bit key.
pub const BITS: u32 = 21;

/// Maps positions in a bounding box to Hilbert keys.
#[derive(Debug, Clone, Copy)]
pub struct Quantiser {
    min: [f64; 3],
    scale: f64,
}

impl Quantiser {
    pub fn new(bbox_min: [f64; 3], bbox_max: [f64; 3]) -> Quantiser {
        let extent = (0..3)
            .map(|k| bbox_max[k] - bbox_min[k])
            .fold(0.0, f64::max);
        let top = ((1u32 << BITS) - 1) as f64;
        let scale = if extent > 0.0 && extent.is_finite() {
            top / extent
        } else {
            0.0
        };
        Quantiser {
            min: bbox_min,
            scale,
        }
    }

    /// The key of a position inside the box.
    pub fn key(&self, p: [f64; 3]) -> u64 {
        let top = (1u32 << BITS) - 1;
        // `as` saturates (and maps NaN to 0); min() keeps rounding in range.
        let q = |k: usize| (((p[k] - self.min[k]) * self.scale) as u32).min(top);
        hilbert_key([q(0), q(1), q(2)])
    }
}

/// The index along the Hilbert curve of a point with `BITS`-bit coordinates:
/// [`skilling_key`], computed one level (3 bits) at a time by a state
/// machine whose table is derived from it once.
pub fn hilbert_key(axes: [u32; 3]) -> u64 {
    let t = table();
    let mut state = 0usize;
    let mut h = 0u64;
    for level in (0..BITS).rev() {
        let o = (((axes[0] >> level) & 1) << 2)
            | (((axes[1] >> level) & 1) << 1)
            | ((axes[2] >> level) & 1);
        let (digit, next) = t[state][o as usize];
        h = (h << 3) | u64::from(digit);
        state = next as usize;
    }
    h
}

/// Per state and octant: the index digit and the next state.
type Table = Vec<[(u8, u16); 8]>;

fn table() -> &'static Table {
    static TABLE: std::sync::OnceLock<Table> = std::sync::OnceLock::new();
    TABLE.get_or_init(derive_table)
}

/// Derives the state machine of [`skilling_key`]: a state is what a prefix
/// of levels leaves for the levels below, told apart by the digits it gives
/// to every point of the next three levels (tests check the machine against
/// the algorithm on random points).
fn derive_table() -> Table {
    const PROBE: u32 = 3;
    let with = |prefix: [u32; 3], level: u32, o: u32| -> [u32; 3] {
        [
            prefix[0] | (((o >> 2) & 1) << level),
            prefix[1] | (((o >> 1) & 1) << level),
            prefix[2] | ((o & 1) << level),
        ]
    };
    // Digits of levels k..k + PROBE below a prefix of k levels.
    let fingerprint = |prefix: [u32; 3], k: u32| -> Vec<u64> {
        let mut out = Vec::with_capacity(1 << (3 * PROBE));
        for code in 0..1u32 << (3 * PROBE) {
            let mut p = prefix;
            for j in 0..PROBE {
                p = with(p, BITS - 1 - k - j, (code >> (3 * (PROBE - 1 - j))) & 7);
            }
            let shift = 3 * (BITS - k - PROBE);
            out.push((skilling_key(p) >> shift) & ((1 << (3 * PROBE)) - 1));
        }
        out
    };
    let mut ids: std::collections::HashMap<Vec<u64>, u16> = Default::default();
    let mut states: Vec<([u32; 3], u32)> = vec![([0; 3], 0)];
    ids.insert(fingerprint([0; 3], 0), 0);
    let mut table = Table::new();
    let mut at = 0;
    while at < states.len() {
        let (prefix, k) = states[at];
        let mut row = [(0u8, 0u16); 8];
        for (o, slot) in row.iter_mut().enumerate() {
            let child = with(prefix, BITS - 1 - k, o as u32);
            let digit = ((skilling_key(child) >> (3 * (BITS - 1 - k))) & 7) as u8;
            let f = fingerprint(child, k + 1);
            let next = *ids.entry(f).or_insert_with(|| {
                states.push((child, k + 1));
                (states.len() - 1) as u16
            });
            *slot = (digit, next);
        }
        table.push(row);
        at += 1;
    }
    table
}

/// The index along the Hilbert curve of a point with `BITS`-bit coordinates
/// (J. Skilling, "Programming the Hilbert curve", AIP Conf. Proc. 707, 2004:
/// axes to transpose, then the transpose's bits interleaved).
pub fn skilling_key(axes: [u32; 3]) -> u64 {
    let mut x = axes;
    let m = 1u32 << (BITS - 1);
    // Inverse undo: per bit from the top, invert the low bits of x[0] where
    // x[i] has the bit, else exchange them between x[0] and x[i]; written
    // without branches (the bits are data, the branches unpredictable).
    let mut q = m;
    while q > 1 {
        let p = q - 1;
        for i in 0..3 {
            let set = 0u32.wrapping_sub((x[i] >> q.trailing_zeros()) & 1);
            let t = (x[0] ^ x[i]) & p & !set;
            x[0] ^= (p & set) | t;
            x[i] ^= t;
        }
        q >>= 1;
    }
    // Gray encode.
    x[1] ^= x[0];
    x[2] ^= x[1];
    let mut t = 0;
    let mut q = m;
    while q > 1 {
        t ^= (q - 1) & 0u32.wrapping_sub((x[2] >> q.trailing_zeros()) & 1);
        q >>= 1;
    }
    for c in &mut x {
        *c ^= t;
    }
    (spread(x[0]) << 2) | (spread(x[1]) << 1) | spread(x[2])
}

/// The low 21 bits of `v` moved to every third bit.
fn spread(v: u32) -> u64 {
    let mut x = u64::from(v) & 0x1f_ffff;
    x = (x | (x << 32)) & 0x001f_0000_0000_ffff;
    x = (x | (x << 16)) & 0x001f_0000_ff00_00ff;
    x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Coordinates of the `BITS`-bit grid point with key `h`, by brute force
    /// over a small cube.
    #[test]
    fn consecutive_keys_are_grid_neighbours() {
        // On the 2^k cube in the corner, keys 0..8^k are the cube's points,
        // each one unit step from the previous (the defining property).
        let k = 3;
        let side = 1u32 << k;
        let shift = BITS - k;
        let mut by_key = vec![None; (side * side * side) as usize];
        for x in 0..side {
            for y in 0..side {
                for z in 0..side {
                    // Scale the small cube up to the full grid's top level.
                    let h = hilbert_key([x << shift, y << shift, z << shift]) >> (3 * shift);
                    assert!(by_key[h as usize].is_none(), "key {h} twice");
                    by_key[h as usize] = Some([x, y, z]);
                }
            }
        }
        for w in by_key.windows(2) {
            let (a, b) = (w[0].unwrap(), w[1].unwrap());
            let d: u32 = (0..3).map(|i| a[i].abs_diff(b[i])).sum();
            assert_eq!(d, 1, "{a:?} -> {b:?}");
        }
        assert_eq!(spread(0x1f_ffff), 0x1249_2492_4924_9249);
    }

    /// Skilling's algorithm as published (with branches).
    fn reference(axes: [u32; 3]) -> u64 {
        let mut x = axes;
        let m = 1u32 << (BITS - 1);
        let mut q = m;
        while q > 1 {
            let p = q - 1;
            for i in 0..3 {
                if x[i] & q != 0 {
                    x[0] ^= p;
                } else {
                    let t = (x[0] ^ x[i]) & p;
                    x[0] ^= t;
                    x[i] ^= t;
                }
            }
            q >>= 1;
        }
        for i in 1..3 {
            x[i] ^= x[i - 1];
        }
        let mut t = 0;
        let mut q = m;
        while q > 1 {
            if x[2] & q != 0 {
                t ^= q - 1;
            }
            q >>= 1;
        }
        let mut h = 0u64;
        for b in (0..BITS).rev() {
            for c in x {
                h = (h << 1) | u64::from(((c ^ t) >> b) & 1);
            }
        }
        h
    }

    #[test]
    fn keys_equal_the_published_algorithm() {
        // The 24 orientations of the 3-D Hilbert curve's sub-cubes.
        assert_eq!(table().len(), 24);
        // The corners of the cube and points with long runs of equal bits,
        // then random points.
        for a in [
            [0u32; 3],
            [0x1f_ffff; 3],
            [0x1f_ffff, 0, 0],
            [0, 0x1f_ffff, 0x15_5555],
        ] {
            assert_eq!(hilbert_key(a), reference(a), "{a:?}");
        }
        let mut rand = crate::testing::xorshift(0x9e37_79b9_7f4a_7c15);
        for _ in 0..100_000 {
            let s = rand();
            let a = [s as u32, (s >> 21) as u32, (s >> 42) as u32].map(|v| v & 0x1f_ffff);
            assert_eq!(skilling_key(a), reference(a), "{a:?}");
            assert_eq!(hilbert_key(a), reference(a), "{a:?}");
        }
    }

    #[test]
    fn quantiser_covers_the_box_and_flat_boxes() {
        let q = Quantiser::new([0.0, 0.0, 5.0], [2.0, 1.0, 5.0]);
        assert_eq!(q.key([0.0, 0.0, 5.0]), 0);
        assert!(q.key([2.0, 1.0, 5.0]) > 0);
        let point = Quantiser::new([1.0; 3], [1.0; 3]);
        assert_eq!(point.key([1.0; 3]), 0);
    }
}
