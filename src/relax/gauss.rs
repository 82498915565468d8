//! The `gaussian` scheme: heat-kernel filters of the Laplace–Beltrami
//! operator, applied as Chebyshev polynomials in the streamed operator.
//!
//! The operator is the cotangent Laplacian over the store's vertex areas
//! `A_i` (`geom.mb`: mixed Voronoi areas, or barycentric in stores that ask
//! for them or predate the choice), written with the store's
//! row-normalised weights `w_ij` and row sums
//! `S_i = Σ_j (cot α_ij + cot β_ij)`:
//!
//! ```text
//! (L f)_i = D_i · Σ_j w_ij (f_i − f_j),      D_i = S_i / (2 A_i)
//! ```
//!
//! On a plane a sinusoid of wavelength λ is an eigenfunction with eigenvalue
//! (2π/λ)², so `exp(−τL)` passes it with amplitude `exp(−4π²τ/λ²)`: the ISO
//! 16610-21 Gaussian `exp(−π(αλc/λ)²)` when `τ = ln 2 · λc² / (4π²)`. The
//! heat kernels form a semigroup, so level k applies `exp(−(τ_k − τ_{k−1})L)`
//! to `M_{k−1}` and `M_k = exp(−τ_k L) M_0` for any schedule.
//!
//! With `b ≥ λ_max(L)` (Gershgorin: `b = max_i 2 D_i`) and `Y = (2/b)L − I`,
//! whose spectrum lies in [−1, 1],
//!
//! ```text
//! exp(−τL) = exp(−β(1 + Y)) = Σ_j c_j T_j(Y),  β = τb/2,
//! c_0 = e^{−β} I_0(β),  c_j = 2 (−1)^j e^{−β} I_j(β)
//! ```
//!
//! (I_j the modified Bessel functions), truncated where the tail of |c_j|
//! falls below [`SERIES_TAIL`]. Each `T_j` costs one streamed pass, and the
//! degree grows like √β ∝ λc / h: a cut-off of λc costs O(λc/h) passes.

use crate::store::CsrParts;

/// The Chebyshev series is cut where `Σ_{j>m} |c_j|` — a uniform bound on
/// the polynomial's error over the whole spectrum — falls below this.
pub const SERIES_TAIL: f64 = 1e-15;

/// The diffusion time whose heat kernel has its 50% amplitude at `cutoff`.
pub fn heat_time(cutoff: f64) -> f64 {
    std::f64::consts::LN_2 * cutoff * cutoff / (4.0 * std::f64::consts::PI.powi(2))
}

/// The ISO 16610-21 Gaussian amplitude transmission at wavelength `lambda`
/// for the cut-off `cutoff`.
pub fn iso_gaussian(cutoff: f64, lambda: f64) -> f64 {
    // α² = ln 2 / π, so π (α λc / λ)² = ln 2 (λc / λ)².
    (-std::f64::consts::LN_2 * (cutoff / lambda).powi(2)).exp()
}

/// Coefficients `c_0..=c_m` of `exp(−β(1 + y)) = Σ c_j T_j(y)` on [−1, 1],
/// with `m ≥ 1` the smallest degree whose tail is below [`SERIES_TAIL`].
pub fn chebyshev_coefficients(beta: f64) -> Vec<f64> {
    assert!(beta.is_finite() && beta >= 0.0, "beta {beta}");
    assert!(
        passes_estimate(beta) <= 2 * MAX_PASSES_PER_LEVEL,
        "beta {beta}: callers check passes_estimate first"
    );
    // e^{−β} I_j(β) by Miller's backward recurrence, I_{j−1} = I_{j+1} +
    // (2j/β) I_j, started far enough out that the start values do not
    // matter, and normalised by I_0 + 2 Σ_{j≥1} I_j = e^β.
    // For j ≪ β, e^{−β} I_j(β) ≈ exp(−j²/2β) / √(2πβ); beyond β it decays
    // faster still, so this start is past 1e-40 of the largest term.
    let start = (2.0 * beta * 95.0).sqrt().ceil() as usize + 40;
    if beta == 0.0 {
        return vec![1.0, 0.0];
    }
    let mut i = vec![0.0f64; start + 2];
    i[start] = 1e-280;
    for j in (1..=start).rev() {
        i[j - 1] = i[j + 1] + (2.0 * j as f64 / beta) * i[j];
        if i[j - 1] > 1e250 {
            i.iter_mut().for_each(|v| *v *= 1e-250);
        }
    }
    // Summed from the smallest terms up, for the last bits.
    let mut norm = 0.0;
    for j in (1..=start).rev() {
        norm += 2.0 * i[j];
    }
    norm += i[0];
    let mut c: Vec<f64> = (0..=start)
        .map(|j| {
            let v = i[j] / norm;
            let sign = if j % 2 == 1 { -1.0 } else { 1.0 };
            if j == 0 { v } else { 2.0 * sign * v }
        })
        .collect();
    let mut tail = 0.0;
    let mut m = c.len() - 1;
    while m > 1 && tail + c[m].abs() < SERIES_TAIL {
        tail += c[m].abs();
        m -= 1;
    }
    c.truncate(m + 1);
    c
}

/// A row's scale `D_i` is capped at this over the square of the mesh's
/// mean edge length ē (a regular grid has about 5/ē²): a sliver or a
/// near-duplicate vertex has a huge cotangent sum over a tiny area, and the
/// series' degree grows as the square root of the largest `D_i`, so one
/// such row would set the cost of the whole mesh (1e-6 ē from a corner:
/// 270× the passes). Capped rows diffuse more slowly than their own
/// geometry says, which only matters for vertices sampled more than ~7×
/// finer than the mean.
pub const SCALE_CAP: f64 = 256.0;

/// The per-row scale `D_i` of the Laplace–Beltrami operator.
///
/// Rows without a cotangent scale (uniform fallback rows, vertices with no
/// area) take the mean scale of their neighbours that have one, so they
/// diffuse at their surroundings' rate; rows without entries (isolated or
/// fixed vertices) do not move.
pub struct RowScale<'a> {
    pub csr: CsrParts<'a>,
    pub area: &'a [f64],
    pub cot_row_sum: &'a [f64],
    /// [`SCALE_CAP`] / ē².
    pub cap: f64,
}

impl<'a> RowScale<'a> {
    pub fn new(
        csr: CsrParts<'a>,
        area: &'a [f64],
        cot_row_sum: &'a [f64],
        mean_edge_length: f64,
    ) -> RowScale<'a> {
        let cap = if mean_edge_length > 0.0 {
            SCALE_CAP / (mean_edge_length * mean_edge_length)
        } else {
            f64::INFINITY
        };
        RowScale {
            csr,
            area,
            cot_row_sum,
            cap,
        }
    }

    /// The scale of a store's own operator (`csr.mb`, `geom.mb`, the
    /// manifest's mean edge length).
    pub fn of_store(
        store: &'a crate::store::Store,
    ) -> Result<RowScale<'a>, crate::store::StoreError> {
        Ok(RowScale::new(
            store.csr()?,
            store.vertex_area(),
            store.cot_row_sum(),
            store.manifest.stats.mean_edge_length,
        ))
    }

    #[inline]
    fn own(&self, i: usize) -> Option<f64> {
        let (s, a) = (self.cot_row_sum[i], self.area[i]);
        (s > 0.0 && a > 0.0).then(|| (s / (2.0 * a)).min(self.cap))
    }

    /// Rows whose own scale reached the cap.
    pub fn capped_rows(&self) -> u64 {
        use rayon::prelude::*;
        (0..self.area.len())
            .into_par_iter()
            .with_min_len(4096)
            .filter(|&i| {
                let (s, a) = (self.cot_row_sum[i], self.area[i]);
                s > 0.0 && a > 0.0 && s / (2.0 * a) > self.cap
            })
            .count() as u64
    }

    #[inline]
    pub fn at(&self, i: usize) -> f64 {
        if let Some(d) = self.own(i) {
            return d;
        }
        let (a, b) = (
            self.csr.row_ptr()[i] as usize,
            self.csr.row_ptr()[i + 1] as usize,
        );
        let (mut sum, mut count) = (0.0, 0usize);
        for &j in &self.csr.cols()[a..b] {
            if let Some(d) = self.own(j as usize) {
                sum += d;
                count += 1;
            }
        }
        if count == 0 { 0.0 } else { sum / count as f64 }
    }

    /// Gershgorin's bound on the spectrum of L: every row has diagonal D_i
    /// and off-diagonal magnitudes summing to D_i (the weights sum to 1).
    pub fn spectral_bound(&self) -> f64 {
        use rayon::prelude::*;
        let n = self.area.len();
        (0..n)
            .into_par_iter()
            .with_min_len(4096)
            .map(|i| {
                let has_row = self.csr.row_ptr()[i + 1] > self.csr.row_ptr()[i];
                if has_row { 2.0 * self.at(i) } else { 0.0 }
            })
            .reduce(|| 0.0, f64::max)
    }
}

/// The previous Chebyshev term a pass subtracts.
pub enum Older<'a> {
    /// First pass: `T_1 = Y T_0`.
    None,
    /// `T_{j−1}` is in the output rows, overwritten by `T_{j+1}`.
    InPlace,
    /// `T_{j−1}` rows from elsewhere (for `T_2`, the level's input `T_0`).
    Rows(&'a [f64]),
}

/// One pass of the three-term recurrence over rows `r0..`:
///
/// ```text
/// T_{j+1} = 2 Y T_j − T_{j−1}      (T_1 = Y T_0)
/// sum    += c · T_{j+1}            (sum starts as c_0 T_0)
/// ```
///
/// with `(Y x)_i = −x_i − κ_i Σ_j w_ij (x_j − x_i)`, `κ_i = 2 D_i / b`, the
/// neighbour sum in difference form as in [`super::pass::relax_rows`].
/// `x` is the whole `T_j`; `t_out` (when given) receives `T_{j+1}`, and
/// `sum` the running sum (`first` holds `(T_0 rows, c_0)` on the first pass,
/// where `sum` is written rather than added to).
#[allow(clippy::too_many_arguments)]
pub fn chebyshev_rows<const W: usize>(
    scale: &RowScale<'_>,
    inv_bound: f64,
    x: &[f64],
    older: Older<'_>,
    first: Option<(&[f64], f64)>,
    coeff: f64,
    r0: usize,
    mut t_out: Option<&mut [f64]>,
    sum: &mut [f64],
) {
    let rows = sum.len() / W;
    let csr = &scale.csr;
    let (xv, _) = x.as_chunks::<W>();
    let (sum, _) = sum.as_chunks_mut::<W>();
    for r in 0..rows {
        let i = r0 + r;
        let (a, b) = (csr.row_ptr()[i] as usize, csr.row_ptr()[i + 1] as usize);
        let xi = xv[i];
        let mut acc = [0.0f64; W];
        for (&j, &w) in csr.cols()[a..b].iter().zip(&csr.weights()[a..b]) {
            let xj = xv[j as usize];
            for c in 0..W {
                acc[c] += w * (xj[c] - xi[c]);
            }
        }
        let kappa = if a == b {
            0.0
        } else {
            2.0 * scale.at(i) * inv_bound
        };
        for c in 0..W {
            let y = -xi[c] - kappa * acc[c];
            let t = match &older {
                Older::None => y,
                Older::InPlace => {
                    let o = t_out.as_deref().expect("in-place needs t_out")[r * W + c];
                    2.0 * y - o
                }
                Older::Rows(o) => 2.0 * y - o[r * W + c],
            };
            if let Some(out) = t_out.as_deref_mut() {
                out[r * W + c] = t;
            }
            match first {
                Some((t0, c0)) => sum[r][c] = c0 * t0[r * W + c] + coeff * t,
                None => sum[r][c] += coeff * t,
            }
        }
    }
}

/// [`chebyshev_rows`] for a field of `width` values per vertex (1 or 3).
#[allow(clippy::too_many_arguments)]
pub fn chebyshev_pass(
    width: usize,
    scale: &RowScale<'_>,
    inv_bound: f64,
    x: &[f64],
    older: Older<'_>,
    first: Option<(&[f64], f64)>,
    coeff: f64,
    r0: usize,
    t_out: Option<&mut [f64]>,
    sum: &mut [f64],
) {
    match width {
        3 => chebyshev_rows::<3>(scale, inv_bound, x, older, first, coeff, r0, t_out, sum),
        _ => chebyshev_rows::<1>(scale, inv_bound, x, older, first, coeff, r0, t_out, sum),
    }
}

/// Makes `next` and `detail` a bitwise consistent pair for `prev`:
/// `detail = prev − next`, then `next = prev − detail`, so that replaying a
/// stored detail ([`super::pass::undo_rows`]) reproduces `next` exactly.
///
/// Rows without entries (isolated or fixed vertices) are set to `prev`
/// exactly: the series sums to 1 on them only to rounding.
pub fn settle_rows(
    csr: &CsrParts<'_>,
    r0: usize,
    width: usize,
    prev: &[f64],
    next: &mut [f64],
    detail: &mut [f64],
) {
    for ((n, d), p) in next.iter_mut().zip(detail.iter_mut()).zip(prev) {
        *d = p - *n;
        *n = p - *d;
    }
    let rows = prev.len() / width;
    for r in 0..rows {
        if csr.row_ptr()[r0 + r] == csr.row_ptr()[r0 + r + 1] {
            next[r * width..(r + 1) * width].copy_from_slice(&prev[r * width..(r + 1) * width]);
            detail[r * width..(r + 1) * width].fill(0.0);
        }
    }
}

/// The largest number of passes one level may take: beyond it the schedule
/// is surely a mistake (a cut-off in the wrong unit), and the series'
/// coefficients alone would need gigabytes.
pub const MAX_PASSES_PER_LEVEL: usize = 1_000_000;

/// An upper estimate of the passes [`chebyshev_coefficients`] needs for
/// `beta`, without computing them.
pub fn passes_estimate(beta: f64) -> usize {
    ((2.0 * beta * 95.0).sqrt().ceil() as usize).saturating_add(40)
}

/// One Gaussian level held in memory: `exp(−(τ_to − τ_from) L) prev`, by
/// the same row kernels the streamed decomposition runs (for the
/// transmission measurement and the tests).
pub fn apply_in_memory(
    scale: &RowScale<'_>,
    bound: f64,
    from_cutoff: f64,
    to_cutoff: f64,
    prev: &[f64],
    width: usize,
) -> Vec<f64> {
    let beta = (heat_time(to_cutoff) - heat_time(from_cutoff)) * bound / 2.0;
    let c = chebyshev_coefficients(beta);
    let inv = if bound > 0.0 { 1.0 / bound } else { 0.0 };
    let n = prev.len();
    let mut sum = vec![0.0; n];
    let mut t_a = vec![0.0; n];
    let mut t_b = vec![0.0; n];
    let pass = chebyshev_pass;
    pass(
        width,
        scale,
        inv,
        prev,
        Older::None,
        Some((prev, c[0])),
        c[1],
        0,
        Some(&mut t_a),
        &mut sum,
    );
    // T_0 = prev, T_1 in a; T_2 into b (older = prev); then in place.
    for j in 1..c.len() - 1 {
        let coeff = c[j + 1];
        if j == 1 {
            pass(
                width,
                scale,
                inv,
                &t_a,
                Older::Rows(prev),
                None,
                coeff,
                0,
                Some(&mut t_b),
                &mut sum,
            );
        } else if j % 2 == 0 {
            pass(
                width,
                scale,
                inv,
                &t_b,
                Older::InPlace,
                None,
                coeff,
                0,
                Some(&mut t_a),
                &mut sum,
            );
        } else {
            pass(
                width,
                scale,
                inv,
                &t_a,
                Older::InPlace,
                None,
                coeff,
                0,
                Some(&mut t_b),
                &mut sum,
            );
        }
    }
    let mut detail = vec![0.0; n];
    settle_rows(&scale.csr, 0, width, prev, &mut sum, &mut detail);
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_sum_to_the_function_at_the_ends() {
        for beta in [0.01, 0.5, 3.0, 40.0, 700.0, 20000.0] {
            let c = chebyshev_coefficients(beta);
            // y = 1: exp(−2β); y = −1: 1 (T_j(−1) = (−1)^j).
            let at_minus: f64 = c
                .iter()
                .enumerate()
                .map(|(j, v)| if j % 2 == 1 { -v } else { *v })
                .sum();
            let at_plus: f64 = c.iter().sum();
            assert!((at_minus - 1.0).abs() < 1e-13, "beta {beta}: {at_minus}");
            assert!((at_plus - (-2.0 * beta).exp()).abs() < 1e-13, "beta {beta}");
            // Interior points by Clenshaw against exp directly.
            for y in [-0.9, -0.3, 0.2, 0.77] {
                let (mut b1, mut b2) = (0.0, 0.0);
                for &cj in c.iter().skip(1).rev() {
                    let b0 = 2.0 * y * b1 - b2 + cj;
                    b2 = b1;
                    b1 = b0;
                }
                let v = c[0] + y * b1 - b2;
                let want = (-beta * (1.0 + y)).exp();
                assert!((v - want).abs() < 1e-13, "beta {beta} y {y}: {v} vs {want}");
            }
        }
    }

    #[test]
    fn degree_grows_like_the_square_root_of_beta() {
        let m = |b: f64| chebyshev_coefficients(b).len() - 1;
        assert!(m(100.0) < 90, "{}", m(100.0));
        let r = m(10000.0) as f64 / m(100.0) as f64;
        assert!((8.0..12.0).contains(&r), "ratio {r}");
    }

    #[test]
    fn heat_time_puts_half_amplitude_at_the_cutoff() {
        let lc = 0.8;
        let t = heat_time(lc);
        let k2 = (2.0 * std::f64::consts::PI / lc).powi(2);
        assert!(((-t * k2).exp() - 0.5).abs() < 1e-15);
        assert!((iso_gaussian(lc, lc) - 0.5).abs() < 1e-15);
    }
}
