//! Cut-off wavelengths: the ISO series, the default Gaussian schedule of a
//! mesh, and the cut-off of each level of a decomposition.

use crate::store::Decomposition;

use crate::vocab::{LengthUnit, MeshStats, Scheme};

/// The ISO 16610 / ISO 3274 series of cut-off wavelengths (λs and λc), in
/// millimetres: ratios of about √10 alternating 3.2× and 3.125×.
pub const ISO_SERIES_MM: [f64; 15] = [
    0.00025, 0.0008, 0.0025, 0.008, 0.025, 0.08, 0.25, 0.8, 2.5, 8.0, 25.0, 80.0, 250.0, 800.0,
    2500.0,
];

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
