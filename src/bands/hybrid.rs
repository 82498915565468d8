//! The hybrid parameters of a band (ISO 25178-2 Sdq, Sdr): its height is
//! linear over each triangle of the surface it stands on (the form, or the
//! reference's foot points), so its gradient is constant there, taken in
//! the triangle's own plane. A triangle counts when none of its corners is
//! left out of the band's height parameters (an end-effect vertex, unless
//! `--end-effects include`), and weighs by its area on that surface:
//!
//!   Sdq = √(Σ A |g|² / Σ A),  Sdr = 100 · Σ A (√(1 + |g|²) − 1) / Σ A.
//!
//! The faces are read in fixed chunks, in parallel, each chunk's sums in
//! face order and the chunks merged in chunk order, so the result does not
//! depend on the thread count.

use rayon::prelude::*;
use serde::Serialize;

use crate::mesh::FaceView;

/// Faces per chunk of the pass over the faces (fixed, for the bits).
pub(crate) const CHUNK_FACES: usize = 1 << 16;

/// Partial sums over triangles.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Slopes {
    /// Σ A.
    pub area: f64,
    /// Σ A |g|².
    pub gradient2: f64,
    /// Σ A (√(1 + |g|²) − 1).
    pub developed: f64,
    /// Triangles with an area.
    pub triangles: u64,
}

impl Slopes {
    /// Adds the triangle with corners `p` carrying heights `h`; a triangle
    /// without area adds nothing.
    pub fn add(&mut self, p: [[f64; 3]; 3], h: [f64; 3]) {
        if let Some(t) = Triangle::new(p) {
            self.add_on(&t, h);
        }
    }

    /// Adds heights `h` on the corners of `t`.
    #[inline]
    pub fn add_on(&mut self, t: &Triangle, h: [f64; 3]) {
        let g2 = t.gradient2(h);
        self.area += t.area;
        self.gradient2 += t.area * g2;
        // √(1 + x) − 1 without the cancellation of a small slope.
        self.developed += t.area * g2 / ((1.0 + g2).sqrt() + 1.0);
        self.triangles += 1;
    }

    /// Merges `o` into `self`; callers merge in a fixed (chunk) order.
    pub fn merge(&mut self, o: &Slopes) {
        self.area += o.area;
        self.gradient2 += o.gradient2;
        self.developed += o.developed;
        self.triangles += o.triangles;
    }

    pub fn params(&self) -> Option<HybridParams> {
        if self.triangles == 0 || self.area.is_nan() || self.area <= 0.0 {
            return None;
        }
        Some(HybridParams {
            sdq: (self.gradient2 / self.area).sqrt(),
            sdr: 100.0 * self.developed / self.area,
            area: self.area,
            triangles: self.triangles,
        })
    }
}

/// A triangle of the surface, ready for the gradient of any heights on its
/// corners.
///
/// With edges e₁ = p₁ − p₀, e₂ = p₂ − p₀ and rises d = (h₁ − h₀, h₂ − h₀),
/// the gradient in the triangle's plane is g = a e₁ + b e₂ with g·eᵢ = dᵢ;
/// solving that Gram system gives
/// |g|² = (|e₂|² d₁² − 2 (e₁·e₂) d₁ d₂ + |e₁|² d₂²) / |e₁ × e₂|².
#[derive(Debug, Clone, Copy)]
pub struct Triangle {
    pub area: f64,
    /// |e₂|², e₁·e₂, |e₁|², each over |e₁ × e₂|².
    gram: [f64; 3],
}

impl Triangle {
    /// `None` for a triangle without area.
    #[inline]
    pub fn new(p: [[f64; 3]; 3]) -> Option<Triangle> {
        let e1 = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
        let e2 = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
        // The cross product as geometry.rs takes it, so the areas are the
        // ones the vertex areas are thirds of.
        let cr = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        let det = cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2];
        if !(det > 0.0 && det.is_finite()) {
            return None;
        }
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        Some(Triangle {
            area: 0.5 * det.sqrt(),
            gram: [dot(e2, e2) / det, dot(e1, e2) / det, dot(e1, e1) / det],
        })
    }

    /// |g|² of the linear function with values `h` at the corners.
    #[inline]
    pub fn gradient2(&self, h: [f64; 3]) -> f64 {
        let (d1, d2) = (h[1] - h[0], h[2] - h[0]);
        let [c22, c12, c11] = self.gram;
        (c22 * d1 * d1 - 2.0 * c12 * d1 * d2 + c11 * d2 * d2).max(0.0)
    }
}

/// The area of the triangle `p` and the squared gradient, in its plane,
/// of the linear function with values `h` at its corners; `None` for a
/// triangle without area.
pub fn triangle_gradient(p: [[f64; 3]; 3], h: [f64; 3]) -> Option<(f64, f64)> {
    Triangle::new(p).map(|t| (t.area, t.gradient2(h)))
}

/// A band's hybrid parameters, as written to `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HybridParams {
    /// Root mean square gradient (no unit).
    #[serde(rename = "Sdq")]
    pub sdq: f64,
    /// Developed interfacial area ratio, %.
    #[serde(rename = "Sdr")]
    pub sdr: f64,
    /// The triangles' area on the surface the band stands on, units².
    pub area: f64,
    pub triangles: u64,
}

/// What the pass over the faces reads: the faces (input numbering) and the
/// map to store rows, the surface's points and each band's heights (store
/// order), and which vertices count in which band.
pub(crate) struct TriangleSource<'a, F: Fn(usize, usize) -> bool + Sync> {
    pub faces: FaceView<'a>,
    pub input_to_store: &'a [u32],
    /// n × 3.
    pub surface: &'a [f64],
    /// Per band, n heights.
    pub heights: Vec<&'a [f64]>,
    /// `counts(band, store row)`: whether the vertex counts in the band.
    pub counts: F,
}

impl<F: Fn(usize, usize) -> bool + Sync> TriangleSource<'_, F> {
    pub fn chunks(&self) -> usize {
        self.faces.len().div_ceil(CHUNK_FACES)
    }

    /// Every band's sums over the triangles of the faces of chunks
    /// `chunks` (in parallel on the current pool), merged into `totals` in
    /// chunk order.
    pub fn add_chunks(&self, chunks: std::ops::Range<usize>, totals: &mut [Slopes]) {
        let parts: Vec<Vec<Slopes>> = chunks.into_par_iter().map(|c| self.chunk(c)).collect();
        for part in parts {
            for (t, s) in totals.iter_mut().zip(&part) {
                t.merge(s);
            }
        }
    }

    /// The sums over chunk `c`'s faces, in face order.
    fn chunk(&self, c: usize) -> Vec<Slopes> {
        let mut sums = vec![Slopes::default(); self.heights.len()];
        let f0 = c * CHUNK_FACES;
        let f1 = (f0 + CHUNK_FACES).min(self.faces.len());
        let point = |s: usize| {
            [
                self.surface[3 * s],
                self.surface[3 * s + 1],
                self.surface[3 * s + 2],
            ]
        };
        for f in f0..f1 {
            let corners = self.faces.face(f);
            for k in 1..corners.len().saturating_sub(1) {
                let v = [corners[0], corners[k], corners[k + 1]]
                    .map(|x| self.input_to_store[x as usize] as usize);
                let Some(t) = Triangle::new(v.map(point)) else {
                    continue;
                };
                for (bi, (sum, h)) in sums.iter_mut().zip(&self.heights).enumerate() {
                    if v.iter().all(|&s| (self.counts)(bi, s)) {
                        sum.add_on(&t, v.map(|s| h[s]));
                    }
                }
            }
        }
        sums
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A regular grid on the plane z = 0, `nx` × `ny` points at spacing
    /// `d`, each cell two triangles; `h(x, y)` at each point.
    fn grid_slopes(
        nx: usize,
        ny: usize,
        d: f64,
        rotate: [[f64; 3]; 3],
        h: impl Fn(f64, f64) -> f64,
    ) -> Slopes {
        let at = |i: usize, j: usize| {
            let q = [i as f64 * d, j as f64 * d, 0.0];
            let r = |k: usize| rotate[k][0] * q[0] + rotate[k][1] * q[1] + rotate[k][2] * q[2];
            ([r(0), r(1), r(2)], h(q[0], q[1]))
        };
        let mut s = Slopes::default();
        for i in 0..nx - 1 {
            for j in 0..ny - 1 {
                for tri in [
                    [(i, j), (i + 1, j), (i + 1, j + 1)],
                    [(i, j), (i + 1, j + 1), (i, j + 1)],
                ] {
                    let c = tri.map(|(a, b)| at(a, b));
                    s.add(c.map(|x| x.0), c.map(|x| x.1));
                }
            }
        }
        s
    }

    const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

    /// z = A sin(2πx/λ): Sdq = 2πA/(λ√2) and Sdr = 100 (⟨√(1 + (kA cos)²)⟩ − 1)
    /// for the surface; on triangles of side Δ each cell's gradient is the
    /// difference over it, kA cos(k x_mid) sinc(kΔ/2), which the sums give to
    /// round-off. Against the surface's own values the difference is that
    /// sinc factor: a relative (kΔ)²/24.
    #[test]
    fn a_sinusoid_has_the_slopes_of_its_closed_form() {
        let (amp, lambda, d) = (0.3, 2.0, 2.0 / 32.0);
        let k = 2.0 * std::f64::consts::PI / lambda;
        // Four periods along x, a strip along y.
        let nx = 4 * 32 + 1;
        let s = grid_slopes(nx, 9, d, IDENTITY, |x, _| amp * (k * x).sin())
            .params()
            .unwrap();
        let sinc = (k * d / 2.0).sin() / (k * d / 2.0);
        let sdq = k * amp / 2f64.sqrt();
        assert!(
            (s.sdq - sdq * sinc).abs() < 1e-12 * sdq,
            "{} {}",
            s.sdq,
            sdq * sinc
        );
        let discretisation = (k * d).powi(2) / 24.0;
        assert!(
            (s.sdq / sdq - 1.0).abs() <= discretisation,
            "{} {sdq}",
            s.sdq
        );
        // Sdr: the mean of √(1 + (a cos θ)²) − 1 over a period, by the
        // midpoint rule on 10⁵ points (a smooth periodic integrand: the error
        // is far below round-off); the cells sample it at their midpoints,
        // equally spaced, which is as exact.
        let developed = |a: f64| {
            let m = 100_000;
            (0..m)
                .map(|i| {
                    let c = (2.0 * std::f64::consts::PI * (i as f64 + 0.5) / m as f64).cos();
                    a * a * c * c / ((1.0 + a * a * c * c).sqrt() + 1.0)
                })
                .sum::<f64>()
                / m as f64
        };
        let sdr = 100.0 * developed(k * amp * sinc);
        assert!((s.sdr - sdr).abs() < 1e-10 * sdr, "{} {sdr}", s.sdr);
        let sdr_surface = 100.0 * developed(k * amp);
        assert!(
            (s.sdr / sdr_surface - 1.0).abs() <= 2.0 * discretisation,
            "{} {sdr_surface}",
            s.sdr
        );
        // The slope is taken in the triangles' plane: the same grid turned
        // in space has the same parameters.
        let (a, b) = (0.7f64, -1.1f64);
        let turn = [
            [a.cos(), -a.sin() * b.cos(), a.sin() * b.sin()],
            [a.sin(), a.cos() * b.cos(), -a.cos() * b.sin()],
            [0.0, b.sin(), b.cos()],
        ];
        let t = grid_slopes(nx, 9, d, turn, |x, _| amp * (k * x).sin())
            .params()
            .unwrap();
        assert!((t.sdq / s.sdq - 1.0).abs() < 1e-12 && (t.sdr / s.sdr - 1.0).abs() < 1e-11);
        assert!((t.area / s.area - 1.0).abs() < 1e-12);
    }

    /// A plane of slope (gx, gy) in any triangles: |g|² = gx² + gy² exactly
    /// (to round-off), whatever their shape; a flat band has no slope.
    #[test]
    fn a_tilted_plane_has_its_slope_in_any_triangle() {
        let (gx, gy) = (0.3, -1.7);
        let h = |p: [f64; 3]| gx * p[0] + gy * p[1];
        for p in [
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            [[0.2, 0.1, 0.0], [5.0, 0.3, 0.0], [2.0, 0.35, 0.0]],
            [[-3.0, 2.0, 0.0], [1.0, -4.0, 0.0], [0.5, 7.0, 0.0]],
        ] {
            let (area, g2) = triangle_gradient(p, p.map(h)).unwrap();
            assert!((g2 - (gx * gx + gy * gy)).abs() < 1e-12, "{g2}");
            assert!(area > 0.0);
            assert_eq!(triangle_gradient(p, [0.5; 3]).unwrap().1, 0.0);
        }
        let flat = [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]];
        assert!(triangle_gradient(flat, [0.0, 1.0, 2.0]).is_none());
        assert!(Slopes::default().params().is_none());
    }
}
