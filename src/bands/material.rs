//! The areal material ratio curve of a band's heights (ISO 25178-2) and the
//! parameters read from it: Smr(c) and Smc(mr), the Sk family as ISO
//! 13565-2 constructs it (Sk, Spk, Svk, Smr1, Smr2), Sxp and the volumes
//! Vm, Vv, Vmp, Vmc, Vvc, Vvv. The curve comes from a histogram of the
//! heights that is built frame by frame and merged in frame order, so its
//! memory does not grow with the mesh and its bits not with the threads.
//!
//! Conventions (ISO 25178-2 and the defaults of ISO 25178-3):
//! - the curve is vertex-area weighted: Smr(c) is the area of the vertices
//!   with height ≥ c over their total area, and h(mr) its inverse;
//! - heights are those of the band's other parameters, measured from the
//!   band's own reference (0 is the surface the band stands on, as for Sp
//!   and Sv), so Smr(c) takes c on that scale: default c = 0, the share of
//!   the area above the reference (`--smr-c`);
//! - Smc(mr), Vm(mr) and Vv(mr) are read at one material ratio, default
//!   10% (`--smc-mr`); Sxp at p = 2.5%, q = 50%; Vmp at 10%; Vmc and Vvc
//!   between 10% and 80%; Vvv at 80%;
//! - the equivalent straight line is the secant through h(m) and
//!   h(m + 40%) of least gradient (the first, if several), over m in
//!   [0, 60%]; Smr1 and Smr2 are where the curve crosses the line's heights
//!   at 0% and 100%; Spk and Svk are the heights of the triangles whose
//!   areas are those of the peaks above the first and the valleys below
//!   the second (ISO 13565-2);
//! - volumes are per unit area, so lengths: 1 ml/m², ISO's unit, is 1 µm.

use serde::Serialize;

/// Mantissa bits a histogram bucket keeps besides sign and exponent.
pub const MANTISSA_BITS: u32 = 13;

/// The resolution of the curve relative to the height: h(mr) from the
/// histogram is within 2⁻¹³ of |h| of the curve of the exactly sorted
/// heights (each bucket spans 2⁻¹³ of its smallest magnitude).
pub const RESOLUTION: f64 = 1.0 / (1u64 << MANTISSA_BITS) as f64;

/// Bits of the ordered key below the bucket.
const SHIFT: u32 = 52 - MANTISSA_BITS;

/// The equivalent straight line's width in material ratio (ISO 13565-2).
const LINE_WIDTH: f64 = 0.4;

/// The areas of the heights, by bucket: a bucket is the heights that share
/// sign, exponent and the top [`MANTISSA_BITS`] of the mantissa.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Histogram {
    /// `(key, area)` with keys ascending, so heights ascending.
    buckets: Vec<(u64, f64)>,
}

/// The bits of `h` as an integer that orders like the height.
fn ordered(h: f64) -> u64 {
    let b = h.to_bits();
    if b >> 63 == 1 { !b } else { b | 1 << 63 }
}

fn from_ordered(o: u64) -> f64 {
    f64::from_bits(if o >> 63 == 1 { o & !(1 << 63) } else { !o })
}

fn key(h: f64) -> u64 {
    ordered(h) >> SHIFT
}

/// The heights of bucket `k`, `[lo, hi]`.
fn bounds(k: u64) -> (f64, f64) {
    let rep = from_ordered(k << SHIFT);
    let mag = rep.abs().to_bits() & !((1u64 << SHIFT) - 1);
    let (lo, hi) = (f64::from_bits(mag), f64::from_bits(mag + (1 << SHIFT)));
    if rep.is_sign_negative() {
        (-hi, -lo)
    } else {
        (lo, hi)
    }
}

impl Histogram {
    /// The histogram of `(height, area)` pairs, each bucket's area summed
    /// in the pairs' order. Pairs without area or with a height that is not
    /// finite are left out (they hold no material).
    pub fn of(pairs: impl IntoIterator<Item = (f64, f64)>) -> Histogram {
        let mut keyed: Vec<(u64, f64)> = pairs
            .into_iter()
            .filter(|&(h, a)| h.is_finite() && a > 0.0)
            .map(|(h, a)| (key(h), a))
            .collect();
        // Stable: a bucket's areas keep the pairs' order.
        keyed.sort_by_key(|e| e.0);
        let mut buckets: Vec<(u64, f64)> = Vec::new();
        for (k, a) in keyed {
            match buckets.last_mut() {
                Some(last) if last.0 == k => last.1 += a,
                _ => buckets.push((k, a)),
            }
        }
        Histogram { buckets }
    }

    /// Adds `parts` after what this holds, in their order: every bucket's
    /// area is this one's plus `parts[0]`'s plus `parts[1]`'s and so on, so
    /// frames merged a window at a time give the bits of frames merged one
    /// by one, whatever the window.
    pub fn merge_in_order(&mut self, parts: &[&Histogram]) {
        let mut incoming: Vec<(u64, f64)> = parts
            .iter()
            .flat_map(|p| p.buckets.iter().copied())
            .collect();
        if incoming.is_empty() {
            return;
        }
        // Stable: equal keys keep the parts' order.
        incoming.sort_by_key(|e| e.0);
        let mut merged = Vec::with_capacity(self.buckets.len() + incoming.len());
        let mut mine = self.buckets.iter().copied().peekable();
        let mut theirs = incoming.into_iter().peekable();
        loop {
            let next = match (mine.peek(), theirs.peek()) {
                (Some(a), Some(b)) if a.0 <= b.0 => mine.next(),
                (_, Some(_)) => theirs.next(),
                (Some(_), None) => mine.next(),
                (None, None) => break,
            };
            let (k, mut area) = next.expect("peeked");
            while theirs.peek().is_some_and(|e| e.0 == k) {
                area += theirs.next().expect("peeked").1;
            }
            merged.push((k, area));
        }
        self.buckets = merged;
    }

    pub fn is_empty(&self) -> bool {
        self.buckets.is_empty()
    }

    /// Buckets held (the memory is 16 bytes each).
    pub fn len(&self) -> usize {
        self.buckets.len()
    }

    /// The material ratio curve, its ends at the heights' range
    /// `[min, max]` (the buckets' bounds reach beyond it); `None` without
    /// any area.
    pub fn curve(&self, min: f64, max: f64) -> Option<Curve> {
        let total: f64 = self.buckets.iter().rev().map(|b| b.1).sum();
        if !(total > 0.0 && total.is_finite()) {
            return None;
        }
        let mut segments = Vec::with_capacity(self.buckets.len());
        let (mut cum, mut integral) = (0.0, 0.0);
        for &(k, a) in self.buckets.iter().rev() {
            let (lo, hi) = bounds(k);
            let hi = hi.min(max);
            let lo = lo.max(min).min(hi);
            let mr0 = cum / total;
            cum += a;
            let mr1 = cum / total;
            segments.push(Segment {
                mr0,
                mr1,
                hi,
                lo,
                integral,
            });
            integral += (mr1 - mr0) * 0.5 * (hi + lo);
        }
        Some(Curve { segments })
    }
}

/// The material ratio curve: heights descending with the material ratio
/// (as a fraction), linear within each bucket of the histogram.
#[derive(Debug, Clone)]
pub struct Curve {
    segments: Vec<Segment>,
}

/// One bucket on the curve: from material ratio `mr0` (at height `hi`) to
/// `mr1` (at `lo`), with `integral` = ∫₀^mr0 h.
#[derive(Debug, Clone, Copy)]
struct Segment {
    mr0: f64,
    mr1: f64,
    hi: f64,
    lo: f64,
    integral: f64,
}

impl Segment {
    /// The height at `mr`, taken on this segment's line (clamped to it).
    fn at(&self, mr: f64) -> f64 {
        let w = self.mr1 - self.mr0;
        if w <= 0.0 {
            return self.hi;
        }
        let t = ((mr - self.mr0) / w).clamp(0.0, 1.0);
        self.hi - t * (self.hi - self.lo)
    }
}

impl Curve {
    /// The segment holding material ratio `mr` (the first of two that meet
    /// there).
    fn segment(&self, mr: f64) -> &Segment {
        let i = self.segments.partition_point(|s| s.mr1 < mr);
        &self.segments[i.min(self.segments.len() - 1)]
    }

    /// h(mr), the inverse areal material ratio Smc(mr), `mr` a fraction.
    pub fn height(&self, mr: f64) -> f64 {
        self.segment(mr).at(mr)
    }

    /// Smr(c) as a fraction: the share of the area at heights ≥ `c`.
    pub fn ratio(&self, c: f64) -> f64 {
        // Heights descend along the segments: those wholly above c first.
        let i = self.segments.partition_point(|s| s.lo > c);
        let Some(s) = self.segments.get(i) else {
            return 1.0;
        };
        let part = if c > s.hi {
            0.0
        } else if s.hi > s.lo {
            (s.hi - c) / (s.hi - s.lo)
        } else {
            1.0
        };
        s.mr0 + part * (s.mr1 - s.mr0)
    }

    /// ∫₀^mr h(q) dq.
    fn integral(&self, mr: f64) -> f64 {
        let mr = mr.clamp(0.0, 1.0);
        let s = self.segment(mr);
        s.integral + (mr - s.mr0) * 0.5 * (s.hi + s.at(mr))
    }

    /// Vm(p): the material volume per unit area above the height h(p),
    /// ∫₀^p (h(q) − h(p)) dq.
    pub fn material_volume(&self, p: f64) -> f64 {
        (self.integral(p) - p * self.height(p)).max(0.0)
    }

    /// Vv(p): the void volume per unit area below the height h(p),
    /// ∫ₚ¹ (h(p) − h(q)) dq.
    pub fn void_volume(&self, p: f64) -> f64 {
        let below = self.integral(1.0) - self.integral(p);
        ((1.0 - p) * self.height(p) - below).max(0.0)
    }

    /// The equivalent straight line: `(m, h(m), h(m) − h(m + 40%))` of the
    /// secant of least gradient. Between the points where either end of
    /// the window crosses from one segment to the next, the drop is linear
    /// in m, so its least value is at one of them (taken from inside the
    /// interval, where the curve steps down between buckets).
    fn equivalent_line(&self) -> (f64, f64, f64) {
        let span = 1.0 - LINE_WIDTH;
        let mut at: Vec<f64> = vec![0.0, span];
        for s in self.segments.iter().skip(1) {
            for x in [s.mr0, s.mr0 - LINE_WIDTH] {
                if (0.0..=span).contains(&x) {
                    at.push(x);
                }
            }
        }
        at.sort_by(f64::total_cmp);
        at.dedup();
        // The segment whose inside holds `mr` (no segment ends there).
        let inside = |mr: f64| {
            let i = self.segments.partition_point(|s| s.mr1 <= mr);
            &self.segments[i.min(self.segments.len() - 1)]
        };
        let mut best = (0.0, self.height(0.0), f64::INFINITY);
        for w in at.windows(2) {
            let (x0, x1) = (w[0], w[1]);
            if x1 <= x0 {
                continue;
            }
            let mid = 0.5 * (x0 + x1);
            let (a, b) = (inside(mid), inside(mid + LINE_WIDTH));
            for x in [x0, x1] {
                let (top, drop) = (a.at(x), a.at(x) - b.at(x + LINE_WIDTH));
                if drop < best.2 {
                    best = (x, top, drop);
                }
            }
        }
        if !best.2.is_finite() {
            // A single point of the curve: no drop.
            best.2 = 0.0;
        }
        best
    }

    /// Every parameter of the curve, Smr at height `settings.c` and Smc,
    /// Vm and Vv at material ratio `settings.mr`.
    pub fn params(&self, settings: RatioSettings) -> MaterialRatioParams {
        let (m, top, drop) = self.equivalent_line();
        // The line falls by `sk` from 0% to 100%.
        let sk = drop / LINE_WIDTH;
        let upper = top + sk * m;
        let lower = upper - sk;
        let smr1 = self.ratio(upper);
        let smr2 = self.ratio(lower);
        let peaks = (self.integral(smr1) - smr1 * upper).max(0.0);
        let valleys = ((1.0 - smr2) * lower - (self.integral(1.0) - self.integral(smr2))).max(0.0);
        let spk = if smr1 > 0.0 { 2.0 * peaks / smr1 } else { 0.0 };
        let svk = if smr2 < 1.0 {
            2.0 * valleys / (1.0 - smr2)
        } else {
            0.0
        };
        let (vm10, vm80) = (self.material_volume(0.1), self.material_volume(0.8));
        let (vv10, vv80) = (self.void_volume(0.1), self.void_volume(0.8));
        MaterialRatioParams {
            smr: 100.0 * self.ratio(settings.c),
            smr_c: settings.c,
            smc: self.height(settings.mr),
            smc_mr: 100.0 * settings.mr,
            sk,
            spk,
            svk,
            smr1: 100.0 * smr1,
            smr2: 100.0 * smr2,
            sxp: self.height(0.025) - self.height(0.5),
            vm: self.material_volume(settings.mr),
            vv: self.void_volume(settings.mr),
            vmp: vm10,
            vmc: vm80 - vm10,
            vvc: vv10 - vv80,
            vvv: vv80,
            resolution: RESOLUTION,
        }
    }
}

/// Where Smr(c) and Smc(mr) (with Vm and Vv) are read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RatioSettings {
    /// The height c of Smr(c), in mesh units, on the band's height scale.
    pub c: f64,
    /// The material ratio of Smc(mr), Vm(mr) and Vv(mr), a fraction.
    pub mr: f64,
}

impl Default for RatioSettings {
    fn default() -> Self {
        RatioSettings {
            c: 0.0,
            mr: DEFAULT_MR_PERCENT / 100.0,
        }
    }
}

/// ISO 25178-3's material ratio for Smc and the volumes, per cent.
pub const DEFAULT_MR_PERCENT: f64 = 10.0;

/// Refuses a material ratio (per cent) outside 0..=100.
pub fn check_mr_percent(mr: f64) -> Result<f64, String> {
    if (0.0..=100.0).contains(&mr) {
        Ok(mr)
    } else {
        Err(format!(
            "--smc-mr {mr}: a material ratio is a per cent from 0 to 100"
        ))
    }
}

/// The material ratio parameters of a band, as written to `summary.json`:
/// heights and volumes in mesh units (volumes per unit area), ratios in
/// per cent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "PascalCase")]
pub struct MaterialRatioParams {
    /// Smr(c), %: the share of the area at or above height `Smr_c`.
    pub smr: f64,
    #[serde(rename = "Smr_c")]
    pub smr_c: f64,
    /// Smc(mr): the height at material ratio `Smc_mr`.
    pub smc: f64,
    /// %.
    #[serde(rename = "Smc_mr")]
    pub smc_mr: f64,
    /// Core height: the equivalent line's fall from 0% to 100%.
    pub sk: f64,
    /// Reduced peak height.
    pub spk: f64,
    /// Reduced valley depth.
    pub svk: f64,
    /// %: where the curve crosses the line's height at 0%.
    pub smr1: f64,
    /// %: where the curve crosses the line's height at 100%.
    pub smr2: f64,
    /// Extreme peak height, h(2.5%) − h(50%).
    pub sxp: f64,
    /// Vm(mr) at `Smc_mr`.
    pub vm: f64,
    /// Vv(mr) at `Smc_mr`.
    pub vv: f64,
    /// Vm(10%).
    pub vmp: f64,
    /// Vm(80%) − Vm(10%).
    pub vmc: f64,
    /// Vv(10%) − Vv(80%).
    pub vvc: f64,
    /// Vv(80%).
    pub vvv: f64,
    /// [`RESOLUTION`]: the curve's heights are this close, relatively.
    #[serde(rename = "resolution")]
    pub resolution: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::xorshift;

    #[test]
    fn a_bucket_holds_heights_within_the_resolution_and_orders_like_them() {
        let mut next = xorshift(0x5eed);
        let mut hs: Vec<f64> = (0..20000)
            .map(|_| {
                let u = next();
                // Exponents from 2^-123 to 2^126, any mantissa, either sign.
                let bits = (900 + u % 250) << 52 | (u >> 12) | (u & 1) << 63;
                f64::from_bits(bits)
            })
            .chain([0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 3e47, 5e-324])
            .collect();
        hs.sort_by(f64::total_cmp);
        let mut last = 0u64;
        for h in hs {
            let k = key(h);
            assert!(k >= last, "keys order like heights ({h})");
            let (lo, hi) = bounds(k);
            assert!(lo <= h && h <= hi, "{h} in [{lo}, {hi}]");
            if h.abs() >= f64::MIN_POSITIVE {
                assert!(hi - lo <= RESOLUTION * h.abs(), "{h}: [{lo}, {hi}]");
            }
            last = k;
        }
    }

    /// Frames merged a window at a time, for any window, are the bits of
    /// frames merged one by one: the thread count sets the window.
    #[test]
    fn merging_in_windows_of_any_size_gives_the_same_bits() {
        let mut next = xorshift(7);
        let frames: Vec<Histogram> = (0..23)
            .map(|_| {
                Histogram::of((0..500).map(|_| {
                    let h = (next() % 4000) as f64 * 1e-3 - 2.0;
                    let a = 1.0 + (next() % 1000) as f64 * 1e-3;
                    (h, a)
                }))
            })
            .collect();
        let merged = |window: usize| {
            let mut total = Histogram::default();
            for w in frames.chunks(window) {
                total.merge_in_order(&w.iter().collect::<Vec<_>>());
            }
            total
        };
        let one = merged(1);
        let bits = |h: &Histogram| -> Vec<(u64, u64)> {
            h.buckets.iter().map(|&(k, a)| (k, a.to_bits())).collect()
        };
        for window in [2, 3, 7, 23] {
            assert_eq!(bits(&merged(window)), bits(&one), "window {window}");
        }
        // Merging frames first would add them in another order: the test
        // can tell the orders apart.
        let mut paired = Histogram::default();
        for pair in frames.chunks(2) {
            let mut p = pair[0].clone();
            p.merge_in_order(&pair[1..].iter().collect::<Vec<_>>());
            paired.merge_in_order(&[&p]);
        }
        assert_ne!(bits(&paired), bits(&one));
    }

    /// Φ by Simpson's rule on the density (independent of the library).
    fn normal_cdf(x: f64) -> f64 {
        let n = 20000;
        let h = x / n as f64;
        let phi = |t: f64| (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let mut s = phi(0.0) + phi(x);
        for i in 1..n {
            s += phi(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        0.5 + s * h / 3.0
    }

    fn normal_quantile(p: f64) -> f64 {
        let (mut a, mut b) = (-10.0, 10.0);
        for _ in 0..100 {
            let m = 0.5 * (a + b);
            if normal_cdf(m) < p { a = m } else { b = m }
        }
        0.5 * (a + b)
    }

    fn density(x: f64) -> f64 {
        (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
    }

    /// A normal height distribution of σ = 1 against integrals of the
    /// normal density. The sample is 10⁶ heights from Box–Muller on a fixed
    /// stream, equal areas. A quantile of it is off by its standard error
    /// √(p(1−p)/n)/φ(h(p)) (1.3e-3 at p = 30%), a mean of it by its standard
    /// deviation over √n; each parameter may be off by six of those, carried
    /// through its definition, plus the histogram's resolution.
    #[test]
    fn a_normal_distribution_has_the_parameters_of_its_integrals() {
        let n = 1_000_000;
        let mut next = xorshift(0xa11ce);
        let mut uniform = || ((next() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let heights: Vec<f64> = (0..n / 2)
            .flat_map(|_| {
                let (u, v) = (uniform(), uniform());
                let r = (-2.0 * u.ln()).sqrt();
                let t = 2.0 * std::f64::consts::PI * v;
                [r * t.cos(), r * t.sin()]
            })
            .collect();
        let (min, max) = heights
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &h| {
                (a.min(h), b.max(h))
            });
        // Frames of 65536 rows, as bands has them.
        let mut hist = Histogram::default();
        for frame in heights.chunks(65536) {
            hist.merge_in_order(&[&Histogram::of(frame.iter().map(|&h| (h, 0.25)))]);
        }
        let curve = hist.curve(min, max).unwrap();
        let p = curve.params(RatioSettings { c: 0.5, mr: 0.1 });

        let root_n = (n as f64).sqrt();
        let k = 6.0;
        // h(mr) = Φ⁻¹(1 − mr) and its standard error.
        let q = |mr: f64| normal_quantile(1.0 - mr);
        let se = |mr: f64| (mr * (1.0 - mr)).sqrt() / root_n / density(q(mr));
        let res = |h: f64| RESOLUTION * h.abs();
        let close = |name: &str, got: f64, want: f64, t: f64| {
            assert!(
                (got - want).abs() <= t,
                "{name}: {got} against {want} (within {t:e})"
            );
        };

        // Sk: the least drop over 40% is the symmetric window, m = 30%.
        let drop = |m: f64| q(m) - q(m + 0.4);
        let sk = 2.5 * drop(0.3);
        assert!((sk - 2.622).abs() < 1e-3, "{sk}");
        let e_drop = k * (se(0.3) + se(0.7)) + res(q(0.3)) + res(q(0.7));
        close("Sk", p.sk, sk, 2.5 * e_drop);
        // The least drop's position moves by about √(2 e / D''), which
        // moves the line's upper height by the gap between the curve's
        // slope and the line's there.
        let d2 = (drop(0.31) - 2.0 * drop(0.3) + drop(0.29)) / 1e-4;
        let e_m = (2.0 * e_drop / d2).sqrt();
        let slope = (q(0.301) - q(0.299)) / 0.002;
        let upper = sk / 2.0;
        let e_upper = k * se(0.3) + res(q(0.3)) + 0.3 * 2.5 * e_drop + (slope + sk).abs() * e_m;
        let smr1 = 1.0 - normal_cdf(upper);
        let e_smr1 = density(upper) * e_upper + k * (smr1 * (1.0 - smr1)).sqrt() / root_n;
        close("Smr1", p.smr1, 100.0 * smr1, 100.0 * e_smr1);
        close("Smr2", p.smr2, 100.0 * (1.0 - smr1), 100.0 * e_smr1);
        // The peaks above the upper height: A1 = ∫ (z − u)₊ φ(z) dz; Spk =
        // 2 A1 / Smr1 moves with u by 2 (A1 φ(u) / Smr1² − 1).
        let a1 = density(upper) - upper * smr1;
        let spk = 2.0 * a1 / smr1;
        let second = (1.0 + upper * upper) * smr1 - upper * density(upper);
        let e_spk = 2.0 * (a1 * density(upper) / (smr1 * smr1) - 1.0).abs() * e_upper
            + 2.0 * k * second.sqrt() / root_n / smr1;
        close("Spk", p.spk, spk, e_spk);
        close("Svk", p.svk, spk, e_spk);
        close(
            "Sxp",
            p.sxp,
            q(0.025) - q(0.5),
            k * (se(0.025) + se(0.5)) + res(q(0.025)),
        );
        close("Smc", p.smc, q(0.1), k * se(0.1) + res(q(0.1)));
        let smr = 1.0 - normal_cdf(0.5);
        close(
            "Smr",
            p.smr,
            100.0 * smr,
            100.0 * k * (smr * (1.0 - smr)).sqrt() / root_n,
        );
        assert_eq!((p.smr_c, p.smc_mr), (0.5, 10.0));

        // Vm(p) = ∫ (z − c)₊ φ = φ(c) − c (1 − Φ(c)), c = h(p); Vv(p) =
        // ∫ (c − z)₊ φ = c Φ(c) + φ(c). Each is a sample mean, its c a
        // sample quantile.
        let vm = |mr: f64| {
            let c = q(mr);
            let second = (1.0 + c * c) * mr - c * density(c);
            let e = k * (second.sqrt() / root_n + mr * se(mr)) + res(c);
            (density(c) - c * mr, e)
        };
        let vv = |mr: f64| {
            let c = q(mr);
            let second = (1.0 + c * c) * (1.0 - mr) + c * density(c);
            let e = k * (second.sqrt() / root_n + (1.0 - mr) * se(mr)) + res(c);
            (c * (1.0 - mr) + density(c), e)
        };
        let ((vm10, e_vm10), (vm80, e_vm80)) = (vm(0.1), vm(0.8));
        let ((vv10, e_vv10), (vv80, e_vv80)) = (vv(0.1), vv(0.8));
        close("Vmp", p.vmp, vm10, e_vm10);
        close("Vm", p.vm, vm10, e_vm10);
        close("Vmc", p.vmc, vm80 - vm10, e_vm80 + e_vm10);
        close("Vvv", p.vvv, vv80, e_vv80);
        close("Vv", p.vv, vv10, e_vv10);
        close("Vvc", p.vvc, vv10 - vv80, e_vv10 + e_vv80);
    }

    /// Heights uniform on [−1, 1]: the curve is a straight line, so the
    /// equivalent line is the curve and nothing lies beyond it.
    #[test]
    fn a_uniform_distribution_is_all_core() {
        let n = 200_000;
        let hs: Vec<(f64, f64)> = (0..n)
            .map(|i| (-1.0 + 2.0 * (i as f64 + 0.5) / n as f64, 1.0))
            .collect();
        let curve = Histogram::of(hs).curve(-1.0, 1.0).unwrap();
        let p = curve.params(RatioSettings::default());
        let t = 4.0 * RESOLUTION;
        assert!((p.sk - 2.0).abs() < t, "{}", p.sk);
        assert!(p.spk < t && p.svk < t, "{} {}", p.spk, p.svk);
        assert!(p.smr1 < 100.0 * t && p.smr2 > 100.0 * (1.0 - t));
        assert!((p.smr - 50.0).abs() < 100.0 * t, "{}", p.smr);
        assert!((p.smc - 0.8).abs() < t && (p.sxp - 0.95).abs() < t);
        // Vm(p) = p²: the triangle above h(p) = 1 − 2p; Vv(p) = (1 − p)².
        assert!((p.vmp - 0.01).abs() < t && (p.vvv - 0.04).abs() < t);
        assert!((p.vmc - (0.64 - 0.01)).abs() < t && (p.vvc - (0.81 - 0.04)).abs() < t);
    }

    #[test]
    fn one_height_has_no_core_and_no_volume() {
        let curve = Histogram::of([(0.25, 1.0), (0.25, 2.0)])
            .curve(0.25, 0.25)
            .unwrap();
        let p = curve.params(RatioSettings::default());
        assert_eq!(
            (p.sk, p.spk, p.svk, p.vmp, p.vvv),
            (0.0, 0.0, 0.0, 0.0, 0.0)
        );
        assert_eq!((p.smc, p.sxp, p.smr), (0.25, 0.0, 100.0));
        assert!(
            Histogram::of([(1.0, 0.0), (f64::NAN, 1.0)])
                .curve(0.0, 1.0)
                .is_none()
        );
    }
}
