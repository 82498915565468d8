//! The domain's vocabulary: what is relaxed per vertex, by which weights,
//! vertex areas, boundary policy, vertex order and scheme, in which length
//! unit (and lengths as people write them), and what import found in the
//! mesh. The store records these (store/meta.rs); it does not define them.
//! Their serde names are lower case (`"cotan"`,
//! `"mm"`) for JSON; the store's bincode encodes variants by index, so
//! the names do not reach its bytes.

use serde::{Deserialize, Serialize};

/// What value is relaxed per vertex.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Field {
    /// The vertex position (3 values).
    Xyz,
    /// A per-vertex scalar property of the input, by name.
    Scalar(String),
    /// The signed height of each vertex over a reference surface fitted at
    /// import (foot points and normals in `reference.mb`).
    Residual(crate::reference::Reference),
}

impl Field {
    pub fn width(&self) -> usize {
        match self {
            Field::Xyz => 3,
            Field::Scalar(_) | Field::Residual(_) => 1,
        }
    }
}

/// How a row's weights are computed from the mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum WeightScheme {
    /// Eq. (6): cot α + cot β, row-normalised.
    #[default]
    Cotan,
    /// 1 / valence.
    Uniform,
}

impl WeightScheme {
    pub fn name(self) -> &'static str {
        match self {
            WeightScheme::Cotan => "cotan",
            WeightScheme::Uniform => "uniform",
        }
    }
}

/// How a triangle's area is shared among its corners: each vertex's area,
/// which is the mass of the Laplace–Beltrami operator (the `gaussian`
/// scheme) and the weight of a vertex in the areal parameters. Variants
/// keep their order: the store encodes them by index (FORMAT.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum VertexAreas {
    /// A third of each incident triangle's area: what every store imported
    /// before the choice was recorded has.
    Barycentric,
    /// Meyer, Desbrun, Schröder and Barr's mixed Voronoi areas ("Discrete
    /// differential-geometry operators for triangulated 2-manifolds",
    /// 2003): a non-obtuse triangle gives each corner its Voronoi region,
    /// an obtuse one half its area to the obtuse corner and a quarter to
    /// each other. The region of the surface nearest to the vertex, so the
    /// mass follows the surface's metric whatever the valences: a grid's
    /// vertices all get one cell, whichever diagonals split it.
    #[default]
    Mixed,
}

impl VertexAreas {
    pub fn name(self) -> &'static str {
        match self {
            VertexAreas::Barycentric => "barycentric",
            VertexAreas::Mixed => "mixed",
        }
    }

    pub fn parse(s: &str) -> Option<VertexAreas> {
        match s {
            "barycentric" => Some(VertexAreas::Barycentric),
            "mixed" => Some(VertexAreas::Mixed),
            _ => None,
        }
    }
}

/// How boundary vertices are relaxed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum BoundaryPolicy {
    /// Eq. (6) as written, boundary rows included.
    Free,
    /// Boundary vertices keep their value. The default: it distorts the
    /// form least near the rim (README, "Boundaries"; `scripts/boundary-study`).
    #[default]
    Fixed,
    /// Boundary vertices relax along the boundary curve only, by their
    /// boundary neighbours weighted by inverse edge length.
    Rim,
}

impl BoundaryPolicy {
    pub fn name(self) -> &'static str {
        match self {
            BoundaryPolicy::Free => "free",
            BoundaryPolicy::Fixed => "fixed",
            BoundaryPolicy::Rim => "rim",
        }
    }
}

/// How vertices are ordered inside the store.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum VertexOrder {
    /// The input's order.
    #[default]
    Input,
    /// Along a 3-D Hilbert curve over the quantised positions (ties by input
    /// number), for locality of the CSR gather.
    Hilbert,
}

/// What import found in the mesh (reported by `info`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshStats {
    pub edges: u64,
    pub boundary_edges: u64,
    pub boundary_vertices: u64,
    pub boundary_loops: u64,
    pub nonmanifold_edges: u64,
    pub isolated_vertices: u64,
    pub degenerate_faces: u64,
    pub clamped_weights: u64,
    pub fallback_rows: u64,
    pub nonzeros: u64,
    pub bbox_min: [f64; 3],
    pub bbox_max: [f64; 3],
    pub mean_edge_length: f64,
}

impl MeshStats {
    /// Adds the counters (not the bounding box or edge length) of `other`.
    pub fn add_counts(&mut self, other: &MeshStats) {
        self.edges += other.edges;
        self.boundary_edges += other.boundary_edges;
        self.boundary_vertices += other.boundary_vertices;
        self.nonmanifold_edges += other.nonmanifold_edges;
        self.isolated_vertices += other.isolated_vertices;
        self.clamped_weights += other.clamped_weights;
        self.fallback_rows += other.fallback_rows;
        self.nonzeros += other.nonzeros;
    }

    pub fn bbox_diagonal(&self) -> f64 {
        let d: f64 = (0..3)
            .map(|i| (self.bbox_max[i] - self.bbox_min[i]).powi(2))
            .sum();
        d.sqrt()
    }
}

/// The level operator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scheme {
    /// `M_k = M_{k-1} + step · (R M_{k-1} − M_{k-1})`; step 1 is eq. (5).
    Relax { step: f64 },
    /// `M_k = G(λ_k) M_0`: the heat kernel of the Laplace–Beltrami operator
    /// (cotangent weights over vertex areas) whose 50% amplitude cut-off is
    /// `cutoffs[k-1]` (mesh units, increasing), applied to `M_{k-1}` as the
    /// Chebyshev polynomial of `G(λ_k)·G(λ_{k-1})⁻¹`.
    Gaussian {
        cutoffs: Vec<f64>,
        /// What one mesh unit is; cut-offs are shown and band limits read in it.
        units: LengthUnit,
    },
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Scheme::Relax { step } => write!(f, "relax (step {step})"),
            Scheme::Gaussian { cutoffs, units } => {
                let c: Vec<String> = cutoffs.iter().map(|&c| units.show(c)).collect();
                write!(f, "gaussian (cut-offs {})", c.join(", "))
            }
        }
    }
}

impl Scheme {
    pub fn name(&self) -> &'static str {
        match self {
            Scheme::Relax { .. } => "relax",
            Scheme::Gaussian { .. } => "gaussian",
        }
    }
}

/// A length unit: what one mesh unit is (recorded by import), and the unit
/// of cut-off wavelengths. Variants keep their order: the store encodes
/// them by index (FORMAT.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LengthUnit {
    M,
    #[default]
    Mm,
    Um,
    Nm,
}

impl LengthUnit {
    pub const ALL: [LengthUnit; 4] = [
        LengthUnit::M,
        LengthUnit::Mm,
        LengthUnit::Um,
        LengthUnit::Nm,
    ];

    /// Millimetres in one unit.
    pub fn millimetres(self) -> f64 {
        match self {
            LengthUnit::M => 1000.0,
            LengthUnit::Mm => 1.0,
            LengthUnit::Um => 0.001,
            LengthUnit::Nm => 1e-6,
        }
    }
    pub fn symbol(self) -> &'static str {
        match self {
            LengthUnit::M => "m",
            LengthUnit::Mm => "mm",
            LengthUnit::Um => "um",
            LengthUnit::Nm => "nm",
        }
    }
    /// `v` (in this unit) for people, to six significant digits with the
    /// unit, as ISO 25178-3 writes nesting indices: m from 1 m, mm from
    /// 0.05 mm, um from 0.05 um, else nm (`0.08 mm`, `25 um`, `2.5 mm`).
    pub fn show(self, v: f64) -> String {
        let mm = v * self.millimetres();
        let unit = LengthUnit::ALL
            .into_iter()
            .find(|&u| mm.abs() >= u.millimetres() * if u == LengthUnit::M { 1.0 } else { 0.05 })
            .unwrap_or(LengthUnit::Nm);
        if !mm.is_finite() || mm == 0.0 {
            return format!("{v} {}", self.symbol());
        }
        let x = mm / unit.millimetres();
        // Six significant digits, without the float's trailing noise.
        let digits = 5 - x.abs().log10().floor() as i32;
        let text = if (0..=12).contains(&digits) {
            let t = format!("{x:.*}", digits as usize);
            if t.contains('.') {
                t.trim_end_matches('0').trim_end_matches('.').to_string()
            } else {
                t
            }
        } else {
            format!("{x:.5e}")
        };
        format!("{text} {}", unit.symbol())
    }

    /// The power of ten of a metre that this unit is.
    fn exponent(self) -> i32 {
        match self {
            LengthUnit::M => 0,
            LengthUnit::Mm => -3,
            LengthUnit::Um => -6,
            LengthUnit::Nm => -9,
        }
    }

    pub fn parse(s: &str) -> Option<LengthUnit> {
        match s {
            "m" => Some(LengthUnit::M),
            "mm" => Some(LengthUnit::Mm),
            "um" | "µm" => Some(LengthUnit::Um),
            "nm" => Some(LengthUnit::Nm),
            _ => None,
        }
    }
}

/// A length as written on the command line or in a manifest: a bare number
/// (millimetres, as `--cutoffs` has always read it) or a number with its
/// unit (`25um`, `0.25mm`, `8e-3m`, `500nm`).
#[derive(Debug, Clone, PartialEq)]
pub struct Length {
    /// The number as written, without the unit.
    number: String,
    value: f64,
    unit: Option<LengthUnit>,
}

impl Length {
    /// A positive length (a cut-off).
    pub fn parse(s: &str) -> Result<Length, String> {
        let l = Length::parse_number(s)?;
        if !(l.value.is_finite() && l.value > 0.0) {
            return Err(format!("`{s}`: a length must be positive"));
        }
        Ok(l)
    }

    /// A height: any finite length, zero or negative too (`-0.5um`).
    pub fn parse_height(s: &str) -> Result<Length, String> {
        let l = Length::parse_number(s)?;
        if !l.value.is_finite() {
            return Err(format!("`{s}`: a height must be finite"));
        }
        Ok(l)
    }

    fn parse_number(s: &str) -> Result<Length, String> {
        let t = s.trim();
        let (number, unit) = match ["nm", "um", "µm", "mm", "m"]
            .iter()
            .find(|u| t.ends_with(*u))
        {
            Some(u) => (
                t[..t.len() - u.len()].trim(),
                LengthUnit::parse(u).map(Some).expect("a unit of the list"),
            ),
            None => (t, None),
        };
        let value: f64 = number.parse().map_err(|_| {
            format!("`{s}` is not a length (a number, in mm, or with m, mm, um or nm)")
        })?;
        Ok(Length {
            number: number.to_string(),
            value,
            unit,
        })
    }

    /// In mesh units of `units`. A bare number is millimetres, converted as
    /// it always was (so a store decomposed with it is the same bytes); a
    /// number with a unit is its decimal scaled by a power of ten and
    /// rounded once, so `25um` in a store of um is exactly 25.
    pub fn in_units(&self, units: LengthUnit) -> f64 {
        let Some(unit) = self.unit else {
            return crate::cutoff::from_mm(self.value, units);
        };
        let shift = unit.exponent() - units.exponent();
        let (mantissa, exp) = match self.number.split_once(['e', 'E']) {
            Some((m, e)) => (m, e.parse::<i32>().expect("parsed as a float before")),
            None => (self.number.as_str(), 0),
        };
        format!("{mantissa}e{}", exp + shift)
            .parse()
            .expect("a float with another exponent")
    }

    /// In millimetres (for the ISO series and messages).
    pub fn mm(&self) -> f64 {
        self.in_units(LengthUnit::Mm)
    }
}

impl std::fmt::Display for Length {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.unit {
            Some(u) => write!(f, "{}{}", self.number, u.symbol()),
            None => write!(f, "{}", self.number),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Length, LengthUnit};

    #[test]
    fn heights_may_be_zero_or_negative_and_keep_their_unit() {
        let h = |s: &str| Length::parse_height(s).unwrap();
        assert_eq!(h("-0.5um").in_units(LengthUnit::Um), -0.5);
        assert_eq!(h("-2.5e-3mm").in_units(LengthUnit::Nm), -2500.0);
        assert_eq!(h("0").in_units(LengthUnit::M), 0.0);
        assert_eq!(h("-1").in_units(LengthUnit::Mm), -1.0);
        assert_eq!(h("-1um").to_string(), "-1um");
        for bad in ["", "um", "1ft", "inf", "nan"] {
            assert!(Length::parse_height(bad).is_err(), "{bad}");
        }
        assert!(Length::parse("-1mm").is_err() && Length::parse("0").is_err());
    }

    #[test]
    fn lengths_are_shown_with_a_readable_unit() {
        assert_eq!(LengthUnit::Mm.show(0.8), "0.8 mm");
        assert_eq!(LengthUnit::M.show(8e-6), "8 um");
        assert_eq!(LengthUnit::M.show(0.0025), "2.5 mm");
        assert_eq!(LengthUnit::Um.show(25.0), "25 um");
        assert_eq!(LengthUnit::Mm.show(1234.5), "1.2345 m");
        assert_eq!(LengthUnit::Nm.show(0.5), "0.5 nm");
        assert_eq!(LengthUnit::Mm.show(0.08 * 3.0), "0.24 mm");
        assert_eq!(LengthUnit::Mm.show(0.0), "0 mm");
        for u in LengthUnit::ALL {
            assert_eq!(LengthUnit::parse(u.symbol()), Some(u));
        }
    }
}
