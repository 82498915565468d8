//! Cut-off wavelengths: the ISO series (and the S-filter nesting index
//! usually paired with an L-filter's), the default Gaussian schedule of a
//! mesh, the cut-off of each level of a decomposition, and the spread of
//! one relax pass measured on a store's own operator, which gives a relax
//! level's cut-off per direction.

use serde::Serialize;

use crate::reference::linalg::symmetric_eigen;
use crate::store::{Decomposition, Store, StoreError};
use crate::vocab::{Field, LengthUnit, MeshStats, Scheme};

/// The ISO 16610 / ISO 3274 series of cut-off wavelengths (λs and λc), in
/// millimetres: ratios of about √10 alternating 3.2× and 3.125×.
pub const ISO_SERIES_MM: [f64; 15] = [
    0.00025, 0.0008, 0.0025, 0.008, 0.025, 0.08, 0.25, 0.8, 2.5, 8.0, 25.0, 80.0, 250.0, 800.0,
    2500.0,
];

/// The ISO series extended both ways by its pattern (2.5 and 8 times a
/// power of ten, in mm); `k` counts as the index of [`ISO_SERIES_MM`] does
/// (0 is 0.00025 mm; -1 is 0.00008 mm).
pub fn iso_series_mm(k: i32) -> f64 {
    if let Some(&v) = usize::try_from(k).ok().and_then(|i| ISO_SERIES_MM.get(i)) {
        return v;
    }
    let decade = 10f64.powi(k.div_euclid(2) - 4);
    if k.rem_euclid(2) == 0 {
        2.5 * decade
    } else {
        8.0 * decade
    }
}

/// The index ([`iso_series_mm`]) of the value of the series nearest to `mm`
/// on a logarithmic scale.
pub fn nearest_iso_index(mm: f64) -> i32 {
    // The series steps by about √10: two indices per decade.
    let guess = (2.0 * (mm / ISO_SERIES_MM[0]).log10()).round() as i32;
    let off = |k: i32| (mm.ln() - iso_series_mm(k).ln()).abs();
    (guess - 1..=guess + 1)
        .min_by(|&a, &b| off(a).total_cmp(&off(b)))
        .expect("three candidates")
}

/// Whether `mm` is one of the preferred nesting indices of ISO 25178-3 (the
/// series of [`iso_series_mm`]), to 1e-9.
pub fn is_preferred(mm: f64) -> bool {
    same_cutoff(mm, iso_series_mm(nearest_iso_index(mm)))
}

/// Why `mm`, given as `what` (`λc`), is not a preferred nesting index, with
/// its neighbours in the series; `None` if it is one. A warning: any value
/// is used as given.
pub fn not_preferred(what: &str, mm: f64) -> Option<String> {
    if is_preferred(mm) {
        return None;
    }
    let k = nearest_iso_index(mm);
    let mm_show = |v: f64| LengthUnit::Mm.show(v);
    Some(format!(
        "{what} {} is not a preferred nesting index ({}, {}, {} ...); used as given",
        mm_show(mm),
        mm_show(iso_series_mm(k - 1)),
        mm_show(iso_series_mm(k)),
        mm_show(iso_series_mm(k + 1)),
    ))
}

/// The S-filter nesting index λs usually paired with the L-filter's λc (both
/// mm), as ISO 25178-3 and ISO 3274 pair them: λc 0.08, 0.25 and 0.8 mm take
/// λs 2.5 µm, 2.5 mm takes 8 µm, 8 mm takes 25 µm. Beyond, the pattern goes
/// on at five steps of the series (λc/λs ≈ 300: 25 mm takes 0.08 mm). The
/// standards pair nothing below 0.08 mm; there λs keeps 0.08 mm's ratio of
/// three steps (≈ 32: 0.025 mm takes 0.8 µm, 0.008 mm takes 0.25 µm). A λc
/// off the series takes the λs of the nearest value of the series.
pub fn paired_lambda_s_mm(lambda_c_mm: f64) -> f64 {
    // Indices: 0.0025 mm is 2, 0.08 mm 5, 0.8 mm 7, 2.5 mm 8.
    let k = nearest_iso_index(lambda_c_mm);
    iso_series_mm(if k <= 7 { (k - 3).min(2) } else { k - 5 })
}

/// The shortest default cut-off, in mean edge lengths: the discrete
/// Laplacian's dispersion moves the measured 50% point by about 1% at ten
/// edges and by more as the cut-off shortens (as (h/λc)²; measured by
/// `meshbands transmission`, docs/transmission.md).
pub const MIN_CUTOFF_EDGES: f64 = 10.0;

/// The `relax` scheme's n levels of step s act like a Gaussian whose 50%
/// cut-off is about this many mean edge lengths times √(s · n).
///
/// Measured by `meshbands transmission` (mean over five directions, 32
/// levels): 3.32 on the regular grid and 3.37 on the irregular plane
/// (jittered points, Delaunay), the same within 1.5% for s = 1, 2/3 and
/// 1/2; higher for few levels (3.63 for one level at s = 1). Per grid
/// spacing h the grid's constant is 3.32 × 1.138 ≈ 3.78, close to
/// π/√ln 2 ≈ 3.77: the grid's mean edge is 1.138 h, as a third of its edges
/// are diagonals.
pub const RELAX_CUTOFF_PER_SQRT_LEVEL: f64 = 3.37;

/// The 50% cut-off of n relax levels of step s along a direction in which
/// one pass of step 1 spreads a value with variance σ² (the operator's
/// second moment, [`OperatorSpread`]) is about this times σ √(s · n).
///
/// Calibrated on the regular grid of spacing h, where a pass is the
/// four-neighbour mean (the diagonals' cotangent weight is zero), so
/// σ² = h²/2 in each axis direction: `meshbands transmission` measures
/// 21.40 h after 32 levels (docs/transmission.md), so 21.40 / √32 × √2 =
/// 5.35 (a Gaussian of that variance per pass has π √2 / √ln 2 = 5.34).
/// Unlike [`RELAX_CUTOFF_PER_SQRT_LEVEL`] it holds on any sampling, as the
/// spread is measured on the mesh itself: on a grid of spacing dx × dy
/// (dx ≠ dy) it is dx dy / √(dx² + dy²) in every direction, where the
/// mean edge length puts the cut-off about 40% too long at 0.128 × 0.315
/// (docs/transmission.md).
pub const RELAX_CUTOFF_PER_SPREAD: f64 = 5.35;

/// Rows [`operator_spread`] averages over at most (an even stride through
/// the store's rows beyond), so that `info` stays quick on any mesh.
pub const MAX_SPREAD_ROWS: usize = 1 << 16;

/// Principal spreads whose cut-offs differ by less than this share are
/// one: the operator is isotropic.
pub const ISOTROPIC_WITHIN: f64 = 0.01;

/// A surface is flat at the scale of the mesh when its rows' normals n
/// (area-weighted) have a mean n nᵀ whose largest eigenvalue is at least
/// this (normals within about 18° of one axis, r.m.s.): the rows' spreads
/// then have two principal directions in that plane. Elsewhere (a sphere,
/// a bunny) tangent planes differ too much for common directions, and
/// [`OperatorSpread`] reports one spread, the mean over directions.
pub const FLAT_NORMALS: f64 = 0.9;

/// How far one relax pass (step 1) spreads a value over the surface: the
/// second moment of each row's weights about its vertex,
/// `Σ_j w_ij (x_j − x_i)(x_j − x_i)ᵀ`, less its least principal part (the
/// spread along the normal, which a rough surface's ring has and which is
/// no lateral spread), averaged over interior rows by vertex area, on the
/// geometry the operator was built on (the positions, or a reference's
/// foot points). n passes of step s spread as a Gaussian
/// of covariance s · n times it, so a level's cut-off along a unit
/// direction u scales with √(uᵀ M u) ([`RELAX_CUTOFF_PER_SPREAD`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OperatorSpread {
    /// The mean tensor M, rows of a symmetric 3 × 3 matrix, units².
    pub tensor: [[f64; 3]; 3],
    /// Principal directions in the surface (unit vectors, store axes),
    /// largest spread first; empty on a curved surface ([`FLAT_NORMALS`]).
    pub directions: Vec<[f64; 3]>,
    /// σ along each of `directions` (√ of M's eigenvalues), units; on a
    /// curved surface one value, √(trace M / 2), the mean over directions
    /// in each row's tangent plane.
    pub sigma: Vec<f64>,
    /// Rows averaged over (interior, non-empty, sampled).
    pub rows: u64,
}

impl OperatorSpread {
    /// One σ for every direction: the surface is curved, or the principal
    /// spreads are within [`ISOTROPIC_WITHIN`] of each other.
    pub fn isotropic(&self) -> bool {
        match self.sigma.as_slice() {
            [a, b] => (a - b).abs() <= ISOTROPIC_WITHIN * a.max(*b),
            _ => true,
        }
    }

    /// The cut-off of `level` relax levels of `step` along each principal
    /// direction (one value if [`Self::isotropic`]), units.
    pub fn level_cutoffs(&self, step: f64, level: u32) -> Vec<f64> {
        let at = |s: f64| RELAX_CUTOFF_PER_SPREAD * s * (step * level as f64).sqrt();
        if self.isotropic() {
            let mean = self.sigma.iter().map(|s| s * s).sum::<f64>() / self.sigma.len() as f64;
            vec![at(mean.sqrt())]
        } else {
            self.sigma.iter().map(|&s| at(s)).collect()
        }
    }

    /// The spread of the rows `rows` of the operator `(row_ptr, cols,
    /// weights)` on `points` (n × 3), weighted by `area`; `None` when no row
    /// has weights. The arrays are indexed with checks: an entry outside
    /// them is an error saying which.
    pub fn of_rows(
        (row_ptr, cols, weights): (&[u64], &[u32], &[f64]),
        points: &[f64],
        area: &[f64],
        rows: impl Iterator<Item = usize>,
    ) -> Result<Option<OperatorSpread>, String> {
        let mut sum = [[0.0; 3]; 3];
        let mut normals = [[0.0; 3]; 3];
        let (mut total, mut count) = (0.0, 0u64);
        for i in rows {
            let (a, b) = match (row_ptr.get(i), row_ptr.get(i + 1)) {
                (Some(&a), Some(&b)) if a <= b && b as usize <= cols.len().min(weights.len()) => {
                    (a as usize, b as usize)
                }
                _ => return Err(format!("row {i}: its entries are not in the arrays")),
            };
            let ai = area.get(i).copied().unwrap_or(0.0);
            if a == b || ai.is_nan() || ai <= 0.0 {
                continue;
            }
            let point = |v: usize| -> Result<[f64; 3], String> {
                points
                    .get(3 * v..3 * v + 3)
                    .map(|p| [p[0], p[1], p[2]])
                    .ok_or_else(|| format!("row {i}: column {v} is not a vertex"))
            };
            let p = point(i)?;
            let mut m = [[0.0; 3]; 3];
            for k in a..b {
                let q = point(cols[k] as usize)?;
                let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                for (mr, dr) in m.iter_mut().zip(d) {
                    for (x, dc) in mr.iter_mut().zip(d) {
                        *x += weights[k] * dr * dc;
                    }
                }
            }
            // The spread across the surface is texture, not filtering: the
            // row's ring lies about its tangent plane, so its least
            // principal spread is along the normal, and is left out.
            let (values, vectors) = symmetric_eigen(&m);
            let normal = vectors[0];
            for (r, mr) in m.iter_mut().enumerate() {
                for (c, x) in mr.iter_mut().enumerate() {
                    *x -= values[0] * normal[r] * normal[c];
                    normals[r][c] += ai * normal[r] * normal[c];
                }
            }
            for (sr, mr) in sum.iter_mut().zip(m) {
                for (x, v) in sr.iter_mut().zip(mr) {
                    *x += ai * v;
                }
            }
            total += ai;
            count += 1;
        }
        if count == 0 {
            return Ok(None);
        }
        let tensor = sum.map(|row| row.map(|v| v / total));
        let (nu, axes) = symmetric_eigen(&normals.map(|row| row.map(|v| v / total)));
        let (directions, sigma) = if nu[2] >= FLAT_NORMALS {
            // The spread in the plane across the mean normal n̄:
            // (I − n̄n̄ᵀ) M (I − n̄n̄ᵀ).
            let n = axes[2];
            let p: [[f64; 3]; 3] = std::array::from_fn(|r| {
                std::array::from_fn(|c| f64::from(u8::from(r == c)) - n[r] * n[c])
            });
            let pm = mul(&p, &mul(&tensor, &p));
            let (values, vectors) = symmetric_eigen(&pm);
            (
                vec![vectors[2], vectors[1]],
                vec![values[2].max(0.0).sqrt(), values[1].max(0.0).sqrt()],
            )
        } else {
            let trace = tensor[0][0] + tensor[1][1] + tensor[2][2];
            (Vec::new(), vec![(trace.max(0.0) / 2.0).sqrt()])
        };
        Ok(Some(OperatorSpread {
            tensor,
            directions,
            sigma,
            rows: count,
        }))
    }
}

/// The product of two 3 × 3 matrices.
fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..3).map(|k| a[r][k] * b[k][c]).sum()))
}

/// The spread of one relax pass on `store`'s operator ([`OperatorSpread`]):
/// interior rows only (rim vertices, at distance 0 in `rim.mb`, have a
/// one-sided ring), at most [`MAX_SPREAD_ROWS`] of them at an even stride.
/// `None` when no interior row has weights.
pub fn operator_spread(store: &Store) -> Result<Option<OperatorSpread>, StoreError> {
    let points = match (&store.manifest.field, store.reference()) {
        (Field::Residual(_), Some((foot, _))) => foot,
        _ => store.positions(),
    };
    let n = store.vertex_count();
    let rim = match store.paths.rim().exists() {
        true => Some(crate::store::RimFile::open(&store.paths.rim(), n)?),
        false => None,
    };
    let on_rim = |i: usize| rim.as_ref().is_some_and(|r| r.distances()[i] == 0.0);
    let stride = n.div_ceil(MAX_SPREAD_ROWS).max(1);
    let rows = (0..n).step_by(stride).filter(|&i| !on_rim(i));
    OperatorSpread::of_rows(store.csr_arrays(), points, store.vertex_area(), rows).map_err(|msg| {
        StoreError::Corrupt {
            path: store.paths.csr(),
            msg,
        }
    })
}

/// The part of the ISO series that fits the mesh, in mesh units: from
/// [`MIN_CUTOFF_EDGES`] edge lengths up to the bounding-box diagonal.
pub fn default_cutoffs(stats: &MeshStats, units: LengthUnit) -> Vec<f64> {
    let lo = MIN_CUTOFF_EDGES * stats.mean_edge_length;
    let hi = stats.bbox_diagonal();
    ISO_SERIES_MM
        .iter()
        .map(|mm| mm / units.millimetres())
        .filter(|&c| c >= lo && c <= hi)
        .collect()
}

/// Millimetres to mesh units.
pub fn from_mm(mm: f64, units: LengthUnit) -> f64 {
    mm / units.millimetres()
}

/// Whether two cut-offs are the same one: equal to 1e-9 (a limit given in
/// another unit, or converted back from mesh units, names it).
pub fn same_cutoff(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

/// Mesh units to millimetres.
pub fn to_mm(mesh: f64, units: LengthUnit) -> f64 {
    mesh * units.millimetres()
}

/// The 50% cut-off wavelength (mesh units) of the low-pass `M_0 → M_level`:
/// the schedule's for `gaussian`, the estimate
/// [`RELAX_CUTOFF_PER_SQRT_LEVEL`] · ē · √(step · level) for `relax`
/// (ē the mean edge length; [`crate::transmission::measured_level_cutoffs`]
/// measures it instead).
pub fn level_cutoff(decomp: &Decomposition, stats: &MeshStats, level: u32) -> f64 {
    match &decomp.scheme {
        Scheme::Relax { step } => {
            RELAX_CUTOFF_PER_SQRT_LEVEL * stats.mean_edge_length * (step * level as f64).sqrt()
        }
        Scheme::Gaussian { cutoffs, .. } => cutoffs[(level as usize).clamp(1, cutoffs.len()) - 1],
    }
}

/// How far a band's end effects reach in from the rim of an open surface
/// (mesh units): half the cut-off of its longest-wavelength level, the
/// run-in and run-out length ISO 16610-21 discards for the Gaussian filter.
pub fn end_effect_distance(decomp: &Decomposition, stats: &MeshStats, last_level: u32) -> f64 {
    if last_level == 0 {
        return 0.0;
    }
    0.5 * level_cutoff(decomp, stats, last_level)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::import::weights;
    use crate::vocab::{BoundaryPolicy, WeightScheme};

    #[test]
    fn the_series_goes_on_by_its_pattern_and_pairs_lambda_s_with_lambda_c() {
        for (k, &v) in ISO_SERIES_MM.iter().enumerate() {
            assert_eq!(iso_series_mm(k as i32), v);
            assert_eq!(nearest_iso_index(v), k as i32);
            assert_eq!(nearest_iso_index(v * 1.2), k as i32);
            assert!(is_preferred(v));
        }
        assert!(same_cutoff(iso_series_mm(-1), 0.00008));
        assert!(same_cutoff(iso_series_mm(-2), 0.000025));
        assert!(same_cutoff(iso_series_mm(15), 8000.0));
        assert_eq!(nearest_iso_index(0.7), 7);
        let pair = |c: f64| paired_lambda_s_mm(c);
        // ISO 25178-3 / ISO 3274.
        for (c, s) in [
            (0.08, 0.0025),
            (0.25, 0.0025),
            (0.8, 0.0025),
            (2.5, 0.008),
            (8.0, 0.025),
        ] {
            assert_eq!(pair(c), s, "λc {c}");
        }
        // Beyond: five steps; below 0.08 mm: three.
        assert_eq!(pair(25.0), 0.08);
        assert_eq!(pair(0.025), 0.0008);
        assert_eq!(pair(0.008), 0.00025);
        assert!(same_cutoff(pair(0.0025), 0.00008));
        // Off the series: the nearest value's.
        assert_eq!(pair(0.7), 0.0025);
        assert!(!is_preferred(0.7));
        assert_eq!(
            not_preferred("λc", 0.7).unwrap(),
            "λc 0.7 mm is not a preferred nesting index (0.25 mm, 0.8 mm, 2.5 mm ...); used as given"
        );
        assert_eq!(not_preferred("λs", 0.0025), None);
    }

    /// A flat grid of `nx × ny` points `dx × dy` apart, one diagonal per
    /// cell (as X3P import triangulates), and its operator.
    fn grid_operator(
        nx: usize,
        ny: usize,
        dx: f64,
        dy: f64,
        scheme: WeightScheme,
    ) -> (Vec<f64>, weights::Operator) {
        let pos: Vec<[f64; 3]> = (0..ny)
            .flat_map(|j| (0..nx).map(move |i| [i as f64 * dx, j as f64 * dy, 0.0]))
            .collect();
        let at = |i: usize, j: usize| (j * nx + i) as u32;
        let tris: Vec<[u32; 3]> = (0..ny - 1)
            .flat_map(|j| {
                (0..nx - 1).flat_map(move |i| {
                    [
                        [at(i, j), at(i + 1, j), at(i + 1, j + 1)],
                        [at(i, j), at(i + 1, j + 1), at(i, j + 1)],
                    ]
                })
            })
            .collect();
        let mut area = vec![0.0; pos.len()];
        let (mut records, _) =
            weights::half_edges(&pos, &tris, crate::vocab::VertexAreas::Mixed, &mut area);
        weights::sort_half_edges(&mut records);
        let mut stats = MeshStats::default();
        let op = weights::build_operator(
            &pos,
            &records,
            area,
            scheme,
            BoundaryPolicy::Fixed,
            &mut stats,
        );
        (pos.iter().flatten().copied().collect(), op)
    }

    /// Cotangent weights on a grid of right triangles spread alike in every
    /// direction, dx dy / √(dx² + dy²); uniform weights over the six
    /// neighbours of a one-diagonal grid spread as their own second moment,
    /// [[4dx², 2dx dy], [2dx dy, 4dy²]] / 6, tilted towards the diagonal.
    #[test]
    fn the_spread_of_a_pass_is_the_second_moment_of_its_weights() {
        let (dx, dy) = (0.128, 0.315);
        let (points, op) = grid_operator(30, 20, dx, dy, WeightScheme::Cotan);
        let csr = (&op.row_ptr[..], &op.cols[..], &op.weights[..]);
        let s = OperatorSpread::of_rows(csr, &points, &op.vertex_area, 0..600)
            .unwrap()
            .unwrap();
        // The fixed rim has empty rows: 28 × 18 interior rows.
        assert_eq!(s.rows, 28 * 18);
        let want = dx * dy / (dx * dx + dy * dy).sqrt();
        for &sigma in &s.sigma {
            assert!((sigma / want - 1.0).abs() < 1e-12, "{sigma} vs {want}");
        }
        assert!(s.isotropic());
        let c = s.level_cutoffs(1.0, 32);
        assert_eq!(c.len(), 1);
        assert!((c[0] / (RELAX_CUTOFF_PER_SPREAD * want * 32f64.sqrt()) - 1.0).abs() < 1e-12);

        let (points, op) = grid_operator(30, 20, dx, dy, WeightScheme::Uniform);
        let csr = (&op.row_ptr[..], &op.cols[..], &op.weights[..]);
        let s = OperatorSpread::of_rows(csr, &points, &op.vertex_area, 0..600)
            .unwrap()
            .unwrap();
        let m = [
            [4.0 * dx * dx / 6.0, 2.0 * dx * dy / 6.0],
            [2.0 * dx * dy / 6.0, 4.0 * dy * dy / 6.0],
        ];
        for (got, want) in s.tensor.iter().zip(&m) {
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-14, "{:?}", s.tensor);
            }
        }
        assert!(!s.isotropic());
        let (values, _) = symmetric_eigen(&m);
        assert!((s.sigma[0] - values[1].sqrt()).abs() < 1e-14);
        assert!((s.sigma[1] - values[0].sqrt()).abs() < 1e-14);
        // The larger spread is along y, tilted towards the diagonal (+x +y).
        let u = s.directions[0];
        assert!(
            u[1].abs() > u[0].abs() && u[0] * u[1] > 0.0 && u[2] == 0.0,
            "{u:?}"
        );
        assert_eq!(s.level_cutoffs(0.5, 8).len(), 2);
    }

    #[test]
    fn default_schedule_is_the_iso_series_between_ten_edges_and_the_mesh() {
        let stats = MeshStats {
            mean_edge_length: 0.005,
            bbox_min: [0.0; 3],
            bbox_max: [30.0, 30.0, 0.0],
            ..Default::default()
        };
        assert_eq!(
            default_cutoffs(&stats, LengthUnit::Mm),
            vec![0.08, 0.25, 0.8, 2.5, 8.0, 25.0]
        );
        // The same mesh in metres: every cut-off is a thousandth of a unit.
        let stats_m = MeshStats {
            mean_edge_length: 0.000005,
            bbox_min: [0.0; 3],
            bbox_max: [0.03, 0.03, 0.0],
            ..Default::default()
        };
        let m = default_cutoffs(&stats_m, LengthUnit::M);
        assert_eq!(m.len(), 6);
        assert!((m[0] - 0.00008).abs() < 1e-18);
    }
}
