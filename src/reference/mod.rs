//! The nominal form: a reference surface (plane, sphere, cylinder or general
//! quadric) fitted to the mesh's vertices by least squares, and each vertex's
//! foot point, unit normal and signed height over it.
//!
//! A store imported with a reference relaxes the height as a scalar field, so
//! the reference itself is never smoothed: relaxing positions shrinks a
//! sphere of radius R by about exp(−σ²/R²) under a Gaussian of width σ; a
//! height field only loses what varies along the surface. Whatever the
//! reference misses (misfit, long waves) is part of the height and passes the
//! low-pass with transmission ≈ 1 into the form band.

pub mod fit;
pub mod linalg;

use serde::{Deserialize, Serialize};

use linalg::{add, complement, dot, norm, scale, sub, unit};

pub use fit::{FitError, fit};

/// Which surface to fit (`import --reference`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceKind {
    Plane,
    Sphere,
    Cylinder,
    /// `xᵀAx + b·x + c = 0`: ellipsoids, cylinders, cones, paraboloids, saddles.
    Quadric,
}

impl ReferenceKind {
    pub const ALL: [ReferenceKind; 4] = [
        ReferenceKind::Plane,
        ReferenceKind::Sphere,
        ReferenceKind::Cylinder,
        ReferenceKind::Quadric,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ReferenceKind::Plane => "plane",
            ReferenceKind::Sphere => "sphere",
            ReferenceKind::Cylinder => "cylinder",
            ReferenceKind::Quadric => "quadric",
        }
    }

    pub fn parse(s: &str) -> Option<ReferenceKind> {
        ReferenceKind::ALL.into_iter().find(|k| k.name() == s)
    }

    /// Fewest points that determine the surface.
    pub fn min_points(self) -> usize {
        match self {
            ReferenceKind::Plane => 3,
            ReferenceKind::Sphere => 4,
            ReferenceKind::Cylinder => 5,
            ReferenceKind::Quadric => 9,
        }
    }
}

impl std::fmt::Display for ReferenceKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A fitted reference surface in store coordinates (relative to the
/// manifest's `origin`). Heights are signed distances along its unit normal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Surface {
    /// `(x − point)·normal = 0`, `normal` a unit vector.
    Plane { point: [f64; 3], normal: [f64; 3] },
    /// `|x − centre| = radius`; the normal points away from the centre when
    /// `outward`, towards it otherwise.
    Sphere {
        centre: [f64; 3],
        radius: f64,
        outward: bool,
    },
    /// Distance `radius` from the line through `point` along the unit `axis`;
    /// the normal points away from the axis when `outward`.
    Cylinder {
        point: [f64; 3],
        axis: [f64; 3],
        radius: f64,
        outward: bool,
    },
    /// `Q(x) = Σ_k c_k φ_k(x) = 0` with
    /// `φ = (x², y², z², xy, xz, yz, x, y, z, 1)`; the normal is `∇Q/|∇Q|`.
    Quadric { coefficients: [f64; 10] },
}

/// A vertex over the reference: `position = foot + height · normal`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    pub foot: [f64; 3],
    /// Unit, or zero at a singular point of a quadric (a cone's apex), where
    /// the surface has no normal: the point is its own foot, height 0.
    pub normal: [f64; 3],
    pub height: f64,
}

/// The reference of a store: the surface and how well it fits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    pub kind: ReferenceKind,
    pub surface: Surface,
    pub fit: FitReport,
}

/// Fit statistics, in mesh units (unweighted over the vertices).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    pub points: u64,
    /// RMS and largest |height| of the vertices over the fitted surface.
    pub rms: f64,
    pub max_abs: f64,
    /// RMS orthogonal distance of the algebraic first estimate the
    /// orthogonal-distance refinement started from (equal to `rms` for the
    /// plane, whose least-squares fit is exact).
    pub algebraic_rms: f64,
    /// Passes over the vertices of the orthogonal-distance refinement.
    pub iterations: u32,
}

/// Newton steps of a quadric foot point.
const FOOT_ITERATIONS: usize = 50;

impl Surface {
    /// The foot point of `p` (store coordinates), the unit normal there and
    /// the signed height; `None` if no foot point is found (quadrics only:
    /// Newton's method did not converge, or the gradient vanishes).
    pub fn project(&self, p: [f64; 3]) -> Option<Projection> {
        match *self {
            Surface::Plane { point, normal } => {
                let height = dot(sub(p, point), normal);
                Some(Projection {
                    foot: sub(p, scale(normal, height)),
                    normal,
                    height,
                })
            }
            Surface::Sphere {
                centre,
                radius,
                outward,
            } => {
                let w = sub(p, centre);
                // At the centre every direction is as near: any unit will do.
                let u = unit(w).unwrap_or([0.0, 0.0, 1.0]);
                let s = if outward { 1.0 } else { -1.0 };
                Some(Projection {
                    foot: add(centre, scale(u, radius)),
                    normal: scale(u, s),
                    height: s * (norm(w) - radius),
                })
            }
            Surface::Cylinder {
                point,
                axis,
                radius,
                outward,
            } => {
                let w = sub(p, point);
                let along = dot(w, axis);
                let q = sub(w, scale(axis, along));
                let u = unit(q).unwrap_or_else(|| complement(axis).0);
                let s = if outward { 1.0 } else { -1.0 };
                Some(Projection {
                    foot: add(add(point, scale(axis, along)), scale(u, radius)),
                    normal: scale(u, s),
                    height: s * (norm(q) - radius),
                })
            }
            Surface::Quadric { coefficients } => {
                quadric_foot(&coefficients, p).or_else(|| singular_point(&coefficients, p))
            }
        }
    }

    /// The same surface with the other side up.
    pub fn flipped(&self) -> Surface {
        match *self {
            Surface::Plane { point, normal } => Surface::Plane {
                point,
                normal: scale(normal, -1.0),
            },
            Surface::Sphere {
                centre,
                radius,
                outward,
            } => Surface::Sphere {
                centre,
                radius,
                outward: !outward,
            },
            Surface::Cylinder {
                point,
                axis,
                radius,
                outward,
            } => Surface::Cylinder {
                point,
                axis,
                radius,
                outward: !outward,
            },
            Surface::Quadric { coefficients } => Surface::Quadric {
                coefficients: coefficients.map(|c| -c),
            },
        }
    }

    /// One line for people, positions in input coordinates (`origin` added).
    /// The surface for people, its points and radius followed by `unit`
    /// (the store's unit symbol, or empty).
    pub fn describe(&self, origin: [f64; 3], unit: &str) -> String {
        let unit = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        let at = |p: [f64; 3]| {
            let a = add(p, origin);
            format!("({:.9e}, {:.9e}, {:.9e}){unit}", a[0], a[1], a[2])
        };
        let dir = |d: [f64; 3]| format!("({:.9}, {:.9}, {:.9})", d[0], d[1], d[2]);
        let side = |o: bool| if o { "outward" } else { "inward" };
        match self {
            Surface::Plane { point, normal } => {
                format!("plane through {} normal {}", at(*point), dir(*normal))
            }
            Surface::Sphere {
                centre,
                radius,
                outward,
            } => format!(
                "sphere centre {} radius {radius:.9e}{unit}, normals {}",
                at(*centre),
                side(*outward)
            ),
            Surface::Cylinder {
                point,
                axis,
                radius,
                outward,
            } => format!(
                "cylinder through {} axis {} radius {radius:.9e}{unit}, normals {}",
                at(*point),
                dir(*axis),
                side(*outward)
            ),
            Surface::Quadric { coefficients } => format!(
                "quadric, coefficients of x² y² z² xy xz yz x y z 1 in store coordinates: {}",
                coefficients.map(|c| format!("{c:.6e}")).join(" ")
            ),
        }
    }
}

/// `φ(x)`, the quadric's monomials.
fn monomials(x: [f64; 3]) -> [f64; 10] {
    let [a, b, c] = x;
    [a * a, b * b, c * c, a * b, a * c, b * c, a, b, c, 1.0]
}

/// `Q(x)` and `∇Q(x)`.
fn quadric_value_gradient(k: &[f64; 10], x: [f64; 3]) -> (f64, [f64; 3]) {
    let v: f64 = monomials(x).iter().zip(k).map(|(m, c)| m * c).sum();
    let [a, b, c] = x;
    let g = [
        2.0 * k[0] * a + k[3] * b + k[4] * c + k[6],
        2.0 * k[1] * b + k[3] * a + k[5] * c + k[7],
        2.0 * k[2] * c + k[4] * a + k[5] * b + k[8],
    ];
    (v, g)
}

/// `p` itself if it is a singular point of the quadric (on it, gradient
/// zero): a cone's apex, or a point of the line where two planes meet.
fn singular_point(k: &[f64; 10], p: [f64; 3]) -> Option<Projection> {
    let (v, g) = quadric_value_gradient(k, p);
    // Within δ of a singular point |∇Q| ≈ 2|A|δ and |Q| ≲ |A|δ²: both
    // bounds hold for δ below about 1e-7 of the point's scale (Q's own
    // rounding is about 1e-16 |A| s²).
    let a = (k[..6].iter().map(|c| c * c).sum::<f64>()).sqrt();
    let s = 1.0 + norm(p);
    (a > 0.0 && norm(g) <= 1e-9 * a * s && v.abs() <= 1e-14 * a * s * s).then_some(Projection {
        foot: p,
        normal: [0.0; 3],
        height: 0.0,
    })
}

/// The nearest point of the quadric to `p`: a few Newton steps along the
/// gradient onto the surface, then Newton on the Lagrange conditions
/// `x − p + μ∇Q(x) = 0, Q(x) = 0`.
fn quadric_foot(k: &[f64; 10], p: [f64; 3]) -> Option<Projection> {
    // ∇Q's Jacobian, 2A, is constant.
    let h = [
        [2.0 * k[0], k[3], k[4]],
        [k[3], 2.0 * k[1], k[5]],
        [k[4], k[5], 2.0 * k[2]],
    ];
    let mut x = p;
    for _ in 0..8 {
        let (v, g) = quadric_value_gradient(k, x);
        let gg = dot(g, g);
        if gg.is_nan() || gg <= 0.0 {
            return None;
        }
        let step = scale(g, v / gg);
        x = sub(x, step);
        if norm(step) <= 1e-15 * (1.0 + norm(x)) {
            break;
        }
    }
    let (_, g) = quadric_value_gradient(k, x);
    let mut mu = dot(sub(p, x), g) / dot(g, g);
    let tol = 1e-14 * (1.0 + norm(p));
    let start = norm(sub(p, x));
    let mut converged = false;
    for _ in 0..FOOT_ITERATIONS {
        let (v, g) = quadric_value_gradient(k, x);
        let f = add(sub(x, p), scale(g, mu));
        let mut a = [[0.0; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] = f64::from(i == j) + mu * h[i][j];
            }
            a[i][3] = g[i];
            a[3][i] = g[i];
        }
        let d = linalg::solve4(a, [-f[0], -f[1], -f[2], -v])?;
        x = add(x, [d[0], d[1], d[2]]);
        mu += d[3];
        if !(norm(x).is_finite() && norm(sub(p, x)) <= 10.0 * start + tol) {
            return None;
        }
        if norm([d[0], d[1], d[2]]) <= tol {
            converged = true;
            break;
        }
    }
    let (v, g) = quadric_value_gradient(k, x);
    let normal = unit(g)?;
    let gn = norm(g);
    let height = dot(sub(p, x), normal);
    // A foot point lies on the surface and sees p along its normal.
    let off_normal = norm(sub(sub(p, x), scale(normal, height)));
    if !converged || (v / gn).abs() > tol || off_normal > 1e-9 * (1.0 + height.abs()) {
        return None;
    }
    Some(Projection {
        foot: x,
        normal,
        height,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        norm(sub(a, b)) <= tol
    }

    #[test]
    fn projections_reconstruct_the_point() {
        let surfaces = [
            Surface::Plane {
                point: [0.1, 0.2, 0.3],
                normal: unit([1.0, -2.0, 0.5]).unwrap(),
            },
            Surface::Sphere {
                centre: [0.5, 0.0, -1.0],
                radius: 2.0,
                outward: true,
            },
            Surface::Cylinder {
                point: [0.0, 1.0, 0.0],
                axis: unit([0.0, 1.0, 1.0]).unwrap(),
                radius: 0.7,
                outward: false,
            },
            // The unit sphere as a quadric: x² + y² + z² − 1.
            Surface::Quadric {
                coefficients: [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0],
            },
            // A saddle z = (x² − y²)/2: x² − y² − 2z = 0.
            Surface::Quadric {
                coefficients: [1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2.0, 0.0],
            },
        ];
        for s in &surfaces {
            for p in [[0.3, -0.2, 0.9], [1.5, 0.4, -0.3], [-0.2, 0.8, 0.1]] {
                let pr = s.project(p).unwrap_or_else(|| panic!("{s:?} {p:?}"));
                assert!(pr.height != 0.0, "not a singular point");
                assert!((norm(pr.normal) - 1.0).abs() < 1e-14);
                let back = add(pr.foot, scale(pr.normal, pr.height));
                assert!(close(back, p, 1e-13), "{s:?}: {back:?} vs {p:?}");
                // The foot point is on the surface: projecting it gives height 0.
                let again = s.project(pr.foot).unwrap();
                assert!(again.height.abs() < 1e-13, "{s:?}: {}", again.height);
                let flipped = s.flipped().project(p).unwrap();
                assert!((flipped.height + pr.height).abs() < 1e-13);
                assert!(close(flipped.normal, scale(pr.normal, -1.0), 1e-13));
            }
        }
    }

    #[test]
    fn quadric_foot_points_are_nearest_points() {
        // The unit sphere as a quadric must give the sphere's foot points.
        let q = Surface::Quadric {
            coefficients: [2.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2.0],
        };
        let s = Surface::Sphere {
            centre: [0.0; 3],
            radius: 1.0,
            outward: true,
        };
        for p in [[0.3, -0.2, 0.9], [1.5, 0.4, -0.3], [0.05, 0.0, 0.02]] {
            let (a, b) = (q.project(p).unwrap(), s.project(p).unwrap());
            assert!(close(a.foot, b.foot, 1e-13), "{a:?} {b:?}");
            assert!((a.height - b.height).abs() < 1e-13);
        }
        // A cone's apex is its own foot point, without a normal; a point off
        // the surface where ∇Q vanishes has none.
        let cone = Surface::Quadric {
            coefficients: [1.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        };
        let apex = cone.project([0.0, 0.0, 0.0]).unwrap();
        assert_eq!(
            (apex.foot, apex.normal, apex.height),
            ([0.0; 3], [0.0; 3], 0.0)
        );
        let shifted = Surface::Quadric {
            coefficients: [1.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
        };
        assert!(shifted.project([0.0, 0.0, 0.0]).is_none());
    }
}
