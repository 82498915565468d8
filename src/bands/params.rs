//! Area-weighted areal parameters of a height field (ISO 25178-2 Sa, Sq, Sp,
//! Sv, Sz, Ssk, Sku), accumulated in partial sums that merge in a fixed order.

use serde::Serialize;

/// Partial sums over a set of vertices, each weighted by its area.
#[derive(Debug, Clone, Copy)]
pub struct Moments {
    pub area: f64,
    pub abs: f64,
    pub m1: f64,
    pub m2: f64,
    pub m3: f64,
    pub m4: f64,
    pub max: f64,
    pub min: f64,
    pub count: u64,
}

impl Default for Moments {
    fn default() -> Self {
        Moments {
            area: 0.0,
            abs: 0.0,
            m1: 0.0,
            m2: 0.0,
            m3: 0.0,
            m4: 0.0,
            max: f64::NEG_INFINITY,
            min: f64::INFINITY,
            count: 0,
        }
    }
}

impl Moments {
    pub fn add(&mut self, h: f64, area: f64) {
        let h2 = h * h;
        self.area += area;
        self.abs += area * h.abs();
        self.m1 += area * h;
        self.m2 += area * h2;
        self.m3 += area * h2 * h;
        self.m4 += area * h2 * h2;
        self.max = self.max.max(h);
        self.min = self.min.min(h);
        self.count += 1;
    }

    /// Merges `other` into `self`; callers merge in a fixed (frame) order so
    /// results do not depend on the thread count.
    pub fn merge(&mut self, o: &Moments) {
        self.area += o.area;
        self.abs += o.abs;
        self.m1 += o.m1;
        self.m2 += o.m2;
        self.m3 += o.m3;
        self.m4 += o.m4;
        self.max = self.max.max(o.max);
        self.min = self.min.min(o.min);
        self.count += o.count;
    }

    /// The parameters, heights taken from the band's own reference (no mean
    /// removed: a band is already a deviation from its reference surface).
    pub fn params(&self) -> Option<ArealParams> {
        if self.count == 0 || self.area.is_nan() || self.area <= 0.0 {
            return None;
        }
        let a = self.area;
        let sq = (self.m2 / a).sqrt();
        let (ssk, sku) = if sq > 0.0 {
            (self.m3 / a / sq.powi(3), self.m4 / a / sq.powi(4))
        } else {
            (0.0, 0.0)
        };
        Some(ArealParams {
            sa: self.abs / a,
            sq,
            sp: self.max,
            sv: -self.min,
            sz: self.max - self.min,
            ssk,
            sku,
            mean: self.m1 / a,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "PascalCase")]
pub struct ArealParams {
    /// Arithmetic mean height: Σ A|h| / Σ A.
    pub sa: f64,
    /// Root mean square height.
    pub sq: f64,
    /// Maximum peak height.
    pub sp: f64,
    /// Maximum pit depth (positive).
    pub sv: f64,
    /// Maximum height, Sp + Sv.
    pub sz: f64,
    /// Skewness, Σ A h³ / (Σ A · Sq³).
    pub ssk: f64,
    /// Kurtosis, Σ A h⁴ / (Σ A · Sq⁴).
    pub sku: f64,
    /// Area-weighted mean height (not an ISO parameter; ~0 for a clean band).
    pub mean: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_closed_forms_for_a_two_level_field() {
        // Heights ±1 on equal areas: Sa = Sq = 1, Ssk = 0, Sku = 1, Sz = 2.
        let mut m = Moments::default();
        for i in 0..10 {
            m.add(if i % 2 == 0 { 1.0 } else { -1.0 }, 0.5);
        }
        let p = m.params().unwrap();
        assert_eq!(
            (p.sa, p.sq, p.ssk, p.sku, p.sp, p.sv, p.sz),
            (1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 2.0)
        );
        // Area weighting: a height of 3 on area 3 and 0 on area 1.
        let mut m = Moments::default();
        m.add(3.0, 3.0);
        m.add(0.0, 1.0);
        let p = m.params().unwrap();
        assert!((p.sa - 9.0 / 4.0).abs() < 1e-15 && (p.sq - (27.0f64 / 4.0).sqrt()).abs() < 1e-15);
    }
}
