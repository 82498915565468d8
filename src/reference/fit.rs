//! Least-squares fits of the reference surfaces to a point set, streamed: every
//! estimate is a pass over the (memory-mapped) points that accumulates a few
//! small sums, so memory does not grow with the mesh.
//!
//! - plane: the exact orthogonal least-squares plane (centroid and the
//!   smallest principal axis of the scatter matrix);
//! - sphere: Kåsa's algebraic fit, refined to orthogonal distances;
//! - cylinder: the best of a few algebraic starts (axes from the quadric fit
//!   and the principal axes, each with the circle fitted in its normal
//!   plane), refined to orthogonal distances;
//! - quadric: Taubin's algebraic fit (G. Taubin, IEEE PAMI 13(11), 1991),
//!   refined to orthogonal distances through each point's foot point.
//!
//! The refinement is Levenberg–Marquardt on the signed orthogonal distances.
//! Sums are taken over fixed chunks merged in order, so a fit is the same
//! bits for any thread count. Points are scaled by a power of two into the
//! unit cube for conditioning (exact, so nothing is lost).

// Matrix code indexes rows and columns as the formulas do.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;

use super::linalg::{
    add, cholesky, cholesky_solve, complement, dot, norm, scale, sub, symmetric_eigen, unit,
};
use super::{ReferenceKind, Surface};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("a {kind} reference needs at least {need} vertices, the mesh has {have}")]
    TooFewPoints {
        kind: ReferenceKind,
        need: usize,
        have: usize,
    },
    #[error("the vertices do not determine a {kind} reference: {why}")]
    Degenerate { kind: ReferenceKind, why: String },
    #[error("no foot point on the fitted {kind} (Newton's method did not converge)")]
    NoFootPoint { kind: ReferenceKind },
}

/// A fitted surface and how it was reached.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    pub surface: Surface,
    /// RMS orthogonal distance of the algebraic estimate (mesh units).
    pub algebraic_rms: f64,
    /// Passes over the points of the refinement.
    pub iterations: u32,
}

/// Points per chunk of a streamed sum: a fixed number, so the order of
/// additions does not depend on the threads.
const CHUNK: usize = 1 << 14;
/// Most passes of a refinement.
const MAX_PASSES: u32 = 60;
/// Most passes of the quadric refinement (each solves every foot point).
const MAX_QUADRIC_PASSES: u32 = 25;
/// A radius beyond this (in units of the point set's half extent) is a
/// plane in all but name.
const FLAT_RADIUS: f64 = 1e6;

/// Fits `kind` to `points` (store coordinates, n × 3).
pub fn fit(points: &[[f64; 3]], kind: ReferenceKind) -> Result<Fitted, FitError> {
    let need = kind.min_points();
    if points.len() < need {
        return Err(FitError::TooFewPoints {
            kind,
            need,
            have: points.len(),
        });
    }
    let degenerate = |why: &str| FitError::Degenerate {
        kind,
        why: why.to_string(),
    };
    let extent = sum_chunks(points, |c| {
        c.iter()
            .flat_map(|p| p.iter().map(|x| x.abs()))
            .fold(0.0, f64::max)
    })
    .into_iter()
    .fold(0.0, f64::max);
    if !(extent > 0.0 && extent.is_finite()) {
        return Err(degenerate("all vertices coincide"));
    }
    // A power of two, so scaling is exact and undone exactly.
    let s = 2f64.powi(-(extent.log2().ceil() as i32));
    let pts = Scaled { points, s };
    let fitted = match kind {
        ReferenceKind::Plane => {
            let (mean, values, vectors) = principal_axes(&pts);
            if values[1] <= 1e-24 {
                return Err(degenerate("they lie on a line"));
            }
            Fitted {
                surface: Surface::Plane {
                    point: mean,
                    normal: vectors[0],
                },
                // The smallest eigenvalue is the mean squared distance.
                algebraic_rms: values[0].max(0.0).sqrt(),
                iterations: 1,
            }
        }
        ReferenceKind::Sphere => {
            let (centre, radius) =
                kasa_sphere(&pts).ok_or_else(|| degenerate("they lie on a plane or a line"))?;
            let (m, algebraic, passes) = refine(&pts, SphereModel { centre, radius });
            if too_flat(m.radius) || no_better_than_a_plane(&pts, &m) {
                return Err(degenerate("they are nearly flat (use --reference plane)"));
            }
            Fitted {
                surface: Surface::Sphere {
                    centre: m.centre,
                    radius: m.radius,
                    outward: true,
                },
                algebraic_rms: algebraic,
                iterations: passes,
            }
        }
        ReferenceKind::Cylinder => {
            let (_, _, pca) = principal_axes(&pts);
            let mut axes: Vec<[f64; 3]> = pca.to_vec();
            if let Some(k) = taubin_quadric(&pts) {
                axes.insert(0, quadric_axis(&k));
            }
            let start = axes
                .into_iter()
                .filter_map(|a| {
                    let m = CylinderModel::new(&pts, a)?;
                    let cost = evaluate(&pts, &m).cost;
                    Some((cost, m))
                })
                .filter(|(c, m)| c.is_finite() && !too_flat(m.radius))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .ok_or_else(|| degenerate("they lie on a line or are nearly flat"))?;
            let (m, algebraic, passes) = refine(&pts, start.1);
            if too_flat(m.radius) || no_better_than_a_plane(&pts, &m) {
                return Err(degenerate("they are nearly flat (use --reference plane)"));
            }
            Fitted {
                surface: Surface::Cylinder {
                    point: m.point,
                    axis: m.axis,
                    radius: m.radius,
                    outward: true,
                },
                algebraic_rms: algebraic,
                iterations: passes,
            }
        }
        ReferenceKind::Quadric => {
            let k = taubin_quadric(&pts).ok_or_else(|| {
                degenerate("they lie on a plane or a line (use --reference plane)")
            })?;
            let (m, algebraic, passes) = refine(&pts, QuadricModel(k));
            Fitted {
                surface: Surface::Quadric { coefficients: m.0 },
                algebraic_rms: algebraic,
                iterations: passes,
            }
        }
    };
    let back = 1.0 / s;
    Ok(Fitted {
        surface: unscale(&fitted.surface, back),
        algebraic_rms: fitted.algebraic_rms * back,
        iterations: fitted.iterations,
    })
}

fn too_flat(radius: f64) -> bool {
    radius.is_nan() || radius >= FLAT_RADIUS
}

/// Whether the best plane fits at least as well as `m`: the plane is the
/// limit of spheres and cylinders as the radius grows, so a curved fit that
/// does not beat it has its optimum at infinite radius.
fn no_better_than_a_plane<const P: usize, M: Model<P>>(pts: &Scaled, m: &M) -> bool {
    let (_, values, _) = principal_axes(pts);
    let cost = evaluate(pts, m).cost / pts.len() as f64;
    cost >= values[0]
}

/// The points multiplied by `s` as they are read.
struct Scaled<'a> {
    points: &'a [[f64; 3]],
    s: f64,
}

impl Scaled<'_> {
    fn len(&self) -> usize {
        self.points.len()
    }
}

/// `f` of each fixed chunk of points, in chunk order.
fn sum_chunks<A: Send>(points: &[[f64; 3]], f: impl Fn(&[[f64; 3]]) -> A + Sync) -> Vec<A> {
    points.par_chunks(CHUNK).map(&f).collect()
}

/// A surface given in scaled coordinates, in the original ones.
fn unscale(surface: &Surface, back: f64) -> Surface {
    match *surface {
        Surface::Plane { point, normal } => Surface::Plane {
            point: scale(point, back),
            normal,
        },
        Surface::Sphere {
            centre,
            radius,
            outward,
        } => Surface::Sphere {
            centre: scale(centre, back),
            radius: radius * back,
            outward,
        },
        Surface::Cylinder {
            point,
            axis,
            radius,
            outward,
        } => Surface::Cylinder {
            point: scale(point, back),
            axis,
            radius: radius * back,
            outward,
        },
        Surface::Quadric { coefficients: k } => {
            // Q(y) with y = s·x: quadratic terms take s², linear terms s.
            let s = 1.0 / back;
            let mut c = k;
            for v in &mut c[..6] {
                *v *= s * s;
            }
            for v in &mut c[6..9] {
                *v *= s;
            }
            let n = c.iter().map(|x| x * x).sum::<f64>().sqrt();
            Surface::Quadric {
                coefficients: c.map(|x| x / n),
            }
        }
    }
}

/// Centroid, eigenvalues (ascending) and unit eigenvectors of the scatter
/// matrix (two passes: the mean, then the scatter about it).
fn principal_axes(pts: &Scaled) -> ([f64; 3], [f64; 3], [[f64; 3]; 3]) {
    let s = pts.s;
    let sums = sum_chunks(pts.points, |c| {
        c.iter().fold([0.0; 3], |a, p| add(a, scale(*p, s)))
    });
    let total = sums.into_iter().fold([0.0; 3], add);
    let mean = scale(total, 1.0 / pts.len() as f64);
    let parts = sum_chunks(pts.points, |c| {
        let mut m = [[0.0; 3]; 3];
        for p in c {
            let d = sub(scale(*p, s), mean);
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] += d[i] * d[j];
                }
            }
        }
        m
    });
    let mut cov = [[0.0; 3]; 3];
    for m in parts {
        for i in 0..3 {
            for j in 0..3 {
                cov[i][j] += m[i][j];
            }
        }
    }
    let n = pts.len() as f64;
    let cov = cov.map(|r| r.map(|x| x / n));
    let (values, vectors) = symmetric_eigen(&cov);
    (mean, values, vectors)
}

/// Linear least squares `Σ (xᵀβ − y)²` over the points, `x, y = row(p)`;
/// `None` if the normal equations are singular.
fn linear_fit<const N: usize>(
    pts: &Scaled,
    row: impl Fn([f64; 3]) -> ([f64; N], f64) + Sync,
) -> Option<[f64; N]> {
    let s = pts.s;
    let parts = sum_chunks(pts.points, |c| {
        let mut a = [[0.0; N]; N];
        let mut b = [0.0; N];
        for p in c {
            let (x, y) = row(scale(*p, s));
            for i in 0..N {
                b[i] += x[i] * y;
                for j in 0..N {
                    a[i][j] += x[i] * x[j];
                }
            }
        }
        (a, b)
    });
    let mut a = [[0.0; N]; N];
    let mut b = [0.0; N];
    for (pa, pb) in parts {
        for i in 0..N {
            b[i] += pb[i];
            for j in 0..N {
                a[i][j] += pa[i][j];
            }
        }
    }
    cholesky_solve(&a, &b)
}

/// Kåsa's fit: `|q|² = 2c·q + d` in the least-squares sense, `R² = d + |c|²`.
fn kasa_sphere(pts: &Scaled) -> Option<([f64; 3], f64)> {
    let beta = linear_fit(pts, |q| ([q[0], q[1], q[2], 1.0], dot(q, q)))?;
    let c = [beta[0] / 2.0, beta[1] / 2.0, beta[2] / 2.0];
    let r2 = beta[3] + dot(c, c);
    (r2 > 0.0 && r2.is_finite()).then(|| (c, r2.sqrt()))
}

/// Taubin's fit: the unit coefficient vector minimising `Σ Q(q)² / Σ |∇Q(q)|²`,
/// the generalised eigenproblem `M k = μ N k` with the constant term
/// eliminated (it has no gradient).
fn taubin_quadric(pts: &Scaled) -> Option<[f64; 10]> {
    let s = pts.s;
    let parts = sum_chunks(pts.points, |c| {
        let mut m = [[0.0; 10]; 10];
        let mut n = [[0.0; 9]; 9];
        for p in c {
            let q = scale(*p, s);
            let phi = super::monomials(q);
            for i in 0..10 {
                for j in i..10 {
                    m[i][j] += phi[i] * phi[j];
                }
            }
            let [x, y, z] = q;
            let grads = [
                [2.0 * x, 0.0, 0.0, y, z, 0.0, 1.0, 0.0, 0.0],
                [0.0, 2.0 * y, 0.0, x, 0.0, z, 0.0, 1.0, 0.0],
                [0.0, 0.0, 2.0 * z, 0.0, x, y, 0.0, 0.0, 1.0],
            ];
            for g in &grads {
                for i in 0..9 {
                    for j in i..9 {
                        n[i][j] += g[i] * g[j];
                    }
                }
            }
        }
        (m, n)
    });
    let mut m = [[0.0; 10]; 10];
    let mut n = [[0.0; 9]; 9];
    for (pm, pn) in parts {
        for i in 0..10 {
            for j in i..10 {
                m[i][j] += pm[i][j];
            }
        }
        for i in 0..9 {
            for j in i..9 {
                n[i][j] += pn[i][j];
            }
        }
    }
    for i in 0..10 {
        for j in 0..i {
            m[i][j] = m[j][i];
        }
    }
    for i in 0..9 {
        for j in 0..i {
            n[i][j] = n[j][i];
        }
    }
    // The best constant for given k': c = −(m_c · k') / m_cc; what is left
    // is the Schur complement.
    let mcc = m[9][9];
    let schur: [[f64; 9]; 9] =
        std::array::from_fn(|i| std::array::from_fn(|j| m[i][j] - m[i][9] * m[9][j] / mcc));
    let l = cholesky(&n)?;
    // C = L⁻¹ S L⁻ᵀ, symmetric; its smallest eigenvector y gives k' = L⁻ᵀ y.
    let linv = lower_inverse(&l);
    let mut t = [[0.0; 9]; 9];
    for i in 0..9 {
        for j in 0..9 {
            t[i][j] = (0..9).map(|k| linv[i][k] * schur[k][j]).sum();
        }
    }
    let c: [[f64; 9]; 9] = std::array::from_fn(|i| {
        std::array::from_fn(|j| (0..9).map(|k| t[i][k] * linv[j][k]).sum())
    });
    let (_, vectors) = symmetric_eigen(&c);
    let y = vectors[0];
    let kp: [f64; 9] = std::array::from_fn(|i| (0..9).map(|k| linv[k][i] * y[k]).sum());
    let c0 = -(0..9).map(|i| m[9][i] * kp[i]).sum::<f64>() / mcc;
    let mut k = [0.0; 10];
    k[..9].copy_from_slice(&kp);
    k[9] = c0;
    let len = k.iter().map(|x| x * x).sum::<f64>().sqrt();
    (len > 0.0 && len.is_finite()).then(|| k.map(|x| x / len))
}

/// The inverse of a lower triangular matrix.
fn lower_inverse<const N: usize>(l: &[[f64; N]; N]) -> [[f64; N]; N] {
    let mut inv = [[0.0; N]; N];
    for col in 0..N {
        for i in col..N {
            let s: f64 = (col..i).map(|k| l[i][k] * inv[k][col]).sum();
            let e = if i == col { 1.0 } else { 0.0 };
            inv[i][col] = (e - s) / l[i][i];
        }
    }
    inv
}

/// The direction along which a quadric's quadratic part is weakest: a
/// cylinder's axis when the quadric is (nearly) a cylinder.
fn quadric_axis(k: &[f64; 10]) -> [f64; 3] {
    let a = [
        [k[0], k[3] / 2.0, k[4] / 2.0],
        [k[3] / 2.0, k[1], k[5] / 2.0],
        [k[4] / 2.0, k[5] / 2.0, k[2]],
    ];
    let (values, vectors) = symmetric_eigen(&a);
    let i = (0..3)
        .min_by(|&i, &j| values[i].abs().total_cmp(&values[j].abs()))
        .expect("three eigenvalues");
    vectors[i]
}

// ---- Orthogonal-distance refinement ----------------------------------------

/// A surface with `P` parameters: each point's signed orthogonal distance
/// and its gradient with respect to the parameters.
trait Model<const P: usize>: Sized + Sync {
    fn residual(&self, q: [f64; 3]) -> (f64, [f64; P]);
    /// The model moved by `d`; `None` if that leaves the valid set.
    fn step(&self, d: &[f64; P]) -> Option<Self>;
    /// A direction the distances do not depend on (the quadric's scale),
    /// kept out of the steps.
    fn gauge(&self) -> Option<[f64; P]> {
        None
    }
    fn max_passes(&self) -> u32 {
        MAX_PASSES
    }
}

/// Gauss–Newton normal equations and the cost at one model.
struct Normal<const P: usize> {
    jtj: [[f64; P]; P],
    jtr: [f64; P],
    cost: f64,
}

fn evaluate<const P: usize, M: Model<P>>(pts: &Scaled, m: &M) -> Normal<P> {
    let s = pts.s;
    let parts = sum_chunks(pts.points, |c| {
        let mut n = Normal {
            jtj: [[0.0; P]; P],
            jtr: [0.0; P],
            cost: 0.0,
        };
        for p in c {
            let (r, j) = m.residual(scale(*p, s));
            n.cost += r * r;
            for a in 0..P {
                n.jtr[a] += j[a] * r;
                for b in a..P {
                    n.jtj[a][b] += j[a] * j[b];
                }
            }
        }
        n
    });
    let mut total = Normal {
        jtj: [[0.0; P]; P],
        jtr: [0.0; P],
        cost: 0.0,
    };
    for n in parts {
        total.cost += n.cost;
        for a in 0..P {
            total.jtr[a] += n.jtr[a];
            for b in a..P {
                total.jtj[a][b] += n.jtj[a][b];
            }
        }
    }
    for a in 0..P {
        for b in 0..a {
            total.jtj[a][b] = total.jtj[b][a];
        }
    }
    total
}

/// Levenberg–Marquardt from `m`; returns the model, the RMS distance of the
/// start and the passes made.
fn refine<const P: usize, M: Model<P>>(pts: &Scaled, mut m: M) -> (M, f64, u32) {
    let n = pts.len() as f64;
    let mut cur = evaluate(pts, &m);
    let start_rms = (cur.cost / n).sqrt();
    let mut passes = 1;
    let mut lambda = 1e-6;
    while passes < m.max_passes() && cur.cost > 1e-28 * n {
        let mut a = cur.jtj;
        let max_diag = (0..P).map(|i| a[i][i]).fold(0.0, f64::max);
        if let Some(g) = m.gauge() {
            for i in 0..P {
                for j in 0..P {
                    a[i][j] += max_diag * g[i] * g[j];
                }
            }
        }
        for (i, row) in a.iter_mut().enumerate() {
            row[i] += lambda * (row[i] + 1e-12 * max_diag);
        }
        let rhs = cur.jtr.map(|x| -x);
        let Some(cand) = cholesky_solve(&a, &rhs).and_then(|d| m.step(&d).map(|c| (c, d))) else {
            lambda *= 10.0;
            if lambda > 1e12 {
                break;
            }
            continue;
        };
        let (cand, d) = cand;
        let e = evaluate(pts, &cand);
        passes += 1;
        if e.cost.is_finite() && e.cost <= cur.cost {
            let gain = cur.cost - e.cost;
            let small_step = d.iter().all(|x| x.abs() <= 1e-14);
            m = cand;
            cur = e;
            lambda = (lambda / 10.0).max(1e-12);
            if gain <= 1e-12 * cur.cost || small_step {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e12 {
                break;
            }
        }
    }
    (m, start_rms, passes)
}

struct SphereModel {
    centre: [f64; 3],
    radius: f64,
}

impl Model<4> for SphereModel {
    fn residual(&self, q: [f64; 3]) -> (f64, [f64; 4]) {
        let w = sub(q, self.centre);
        let d = norm(w);
        let u = if d > 0.0 { scale(w, 1.0 / d) } else { [0.0; 3] };
        (d - self.radius, [-u[0], -u[1], -u[2], -1.0])
    }
    fn step(&self, d: &[f64; 4]) -> Option<Self> {
        let radius = self.radius + d[3];
        (radius > 0.0).then(|| SphereModel {
            centre: add(self.centre, [d[0], d[1], d[2]]),
            radius,
        })
    }
}

/// A cylinder with the frame its steps are taken in: `point` moves in the
/// plane spanned by `e1, e2` (perpendicular to `axis`), and `axis` tilts
/// towards them.
struct CylinderModel {
    point: [f64; 3],
    axis: [f64; 3],
    e1: [f64; 3],
    e2: [f64; 3],
    radius: f64,
}

impl CylinderModel {
    fn with(point: [f64; 3], axis: [f64; 3], radius: f64) -> CylinderModel {
        let (e1, e2) = complement(axis);
        CylinderModel {
            point,
            axis,
            e1,
            e2,
            radius,
        }
    }

    /// The circle fitted (Kåsa) in the plane perpendicular to `axis`.
    fn new(pts: &Scaled, axis: [f64; 3]) -> Option<CylinderModel> {
        let axis = unit(axis)?;
        let (e1, e2) = complement(axis);
        let beta = linear_fit(pts, |q| {
            let (u, v) = (dot(q, e1), dot(q, e2));
            ([u, v, 1.0], u * u + v * v)
        })?;
        let (cu, cv) = (beta[0] / 2.0, beta[1] / 2.0);
        let r2 = beta[2] + cu * cu + cv * cv;
        (r2 > 0.0 && r2.is_finite())
            .then(|| CylinderModel::with(add(scale(e1, cu), scale(e2, cv)), axis, r2.sqrt()))
    }
}

impl Model<5> for CylinderModel {
    fn residual(&self, q: [f64; 3]) -> (f64, [f64; 5]) {
        let w = sub(q, self.point);
        let along = dot(w, self.axis);
        let radial = sub(w, scale(self.axis, along));
        let rho = norm(radial);
        let u = if rho > 0.0 {
            scale(radial, 1.0 / rho)
        } else {
            [0.0; 3]
        };
        let (u1, u2) = (dot(u, self.e1), dot(u, self.e2));
        // ∂ρ/∂point = −û (in the plane), ∂ρ/∂axis = −(w·a) û.
        (
            rho - self.radius,
            [-u1, -u2, -along * u1, -along * u2, -1.0],
        )
    }
    fn step(&self, d: &[f64; 5]) -> Option<Self> {
        let point = add(self.point, add(scale(self.e1, d[0]), scale(self.e2, d[1])));
        let axis = unit(add(
            self.axis,
            add(scale(self.e1, d[2]), scale(self.e2, d[3])),
        ))?;
        let radius = self.radius + d[4];
        (radius > 0.0).then(|| CylinderModel::with(point, axis, radius))
    }
}

/// Unit quadric coefficients.
struct QuadricModel([f64; 10]);

impl Model<10> for QuadricModel {
    fn residual(&self, q: [f64; 3]) -> (f64, [f64; 10]) {
        let k = &self.0;
        // The distance moves with the coefficients as φ(foot)/|∇Q(foot)|;
        // where there is no foot point, Sampson's first-order distance.
        let (at, r) = match (Surface::Quadric { coefficients: *k }).project(q) {
            Some(p) => (p.foot, p.height),
            None => {
                let (v, g) = super::quadric_value_gradient(k, q);
                let gn = norm(g);
                if gn.is_nan() || gn <= 0.0 {
                    return (0.0, [0.0; 10]);
                }
                (q, v / gn)
            }
        };
        let (_, g) = super::quadric_value_gradient(k, at);
        let gn = norm(g);
        if gn.is_nan() || gn <= 0.0 {
            return (r, [0.0; 10]);
        }
        (r, super::monomials(at).map(|m| m / gn))
    }
    fn step(&self, d: &[f64; 10]) -> Option<Self> {
        let k: [f64; 10] = std::array::from_fn(|i| self.0[i] + d[i]);
        let n = k.iter().map(|x| x * x).sum::<f64>().sqrt();
        (n > 0.0 && n.is_finite()).then(|| QuadricModel(k.map(|x| x / n)))
    }
    fn gauge(&self) -> Option<[f64; 10]> {
        Some(self.0)
    }
    fn max_passes(&self) -> u32 {
        MAX_QUADRIC_PASSES
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic uniform in [-0.5, 0.5).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        }
    }

    /// Points on `surface` at the feet of random points near it, pushed off
    /// along the normal by up to `noise`.
    fn sample(surface: &Surface, seeds: &[[f64; 3]], noise: f64, rng: &mut Lcg) -> Vec<[f64; 3]> {
        seeds
            .iter()
            .map(|&p| {
                let pr = surface.project(p).unwrap();
                add(pr.foot, scale(pr.normal, noise * rng.next()))
            })
            .collect()
    }

    fn cloud(n: usize, centre: [f64; 3], half: [f64; 3], rng: &mut Lcg) -> Vec<[f64; 3]> {
        (0..n)
            .map(|_| std::array::from_fn(|k| centre[k] + 2.0 * half[k] * rng.next()))
            .collect()
    }

    fn rms_height(s: &Surface, pts: &[[f64; 3]]) -> f64 {
        let sum: f64 = pts
            .iter()
            .map(|&p| s.project(p).unwrap().height.powi(2))
            .sum();
        (sum / pts.len() as f64).sqrt()
    }

    #[test]
    fn exact_points_give_back_the_surface() {
        let mut rng = Lcg(7);
        let sphere = Surface::Sphere {
            centre: [3.0, -1.0, 2.0],
            radius: 5.0,
            outward: true,
        };
        // A cap, not the whole sphere: algebraic fits are biased there, the
        // orthogonal one is not.
        let seeds = cloud(2000, [3.0, -1.0, 8.0], [2.5, 2.5, 0.1], &mut rng);
        let pts = sample(&sphere, &seeds, 0.0, &mut rng);
        let f = fit(&pts, ReferenceKind::Sphere).unwrap();
        let Surface::Sphere { centre, radius, .. } = f.surface else {
            panic!("{f:?}")
        };
        assert!(norm(sub(centre, [3.0, -1.0, 2.0])) < 1e-9, "{centre:?}");
        assert!((radius - 5.0).abs() < 1e-9, "{radius}");

        let cyl = Surface::Cylinder {
            point: [0.5, 0.0, 0.0],
            axis: unit([0.2, 0.1, 1.0]).unwrap(),
            radius: 1.5,
            outward: true,
        };
        let seeds = cloud(3000, [0.5, 0.0, 0.0], [2.0, 2.0, 2.0], &mut rng);
        let pts = sample(&cyl, &seeds, 0.0, &mut rng);
        let f = fit(&pts, ReferenceKind::Cylinder).unwrap();
        let Surface::Cylinder {
            point,
            axis,
            radius,
            ..
        } = f.surface
        else {
            panic!("{f:?}")
        };
        assert!((radius - 1.5).abs() < 1e-9, "{radius}");
        let want = unit([0.2, 0.1, 1.0]).unwrap();
        assert!(
            norm(sub(axis, want)).min(norm(add(axis, want))) < 1e-9,
            "{axis:?}"
        );
        let off = sub(point, [0.5, 0.0, 0.0]);
        assert!(norm(sub(off, scale(want, dot(off, want)))) < 1e-9);

        let plane = Surface::Plane {
            point: [1.0, 2.0, 3.0],
            normal: unit([0.1, -0.3, 1.0]).unwrap(),
        };
        let seeds = cloud(500, [1.0, 2.0, 3.0], [1.0, 1.0, 1.0], &mut rng);
        let pts = sample(&plane, &seeds, 0.0, &mut rng);
        let f = fit(&pts, ReferenceKind::Plane).unwrap();
        assert!(rms_height(&f.surface, &pts) < 1e-14);

        // A saddle patch as a quadric.
        let saddle = Surface::Quadric {
            coefficients: [1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2.0, 0.0],
        };
        let seeds = cloud(2000, [0.0; 3], [1.0, 1.0, 0.2], &mut rng);
        let pts = sample(&saddle, &seeds, 0.0, &mut rng);
        let f = fit(&pts, ReferenceKind::Quadric).unwrap();
        assert!(rms_height(&f.surface, &pts) < 1e-10, "{f:?}");
    }

    #[test]
    fn a_cone_with_its_apex_is_a_quadric() {
        // x² + y² − z² = 0 below the apex, apex included: the gradient
        // vanishes there, yet every vertex has a foot point.
        let mut pts = vec![[0.0, 0.0, 0.0]];
        for k in 1..=12 {
            let r = k as f64 / 12.0;
            for s in 0..32 {
                let phi = 2.0 * std::f64::consts::PI * s as f64 / 32.0;
                pts.push([r * phi.cos(), r * phi.sin(), -r]);
            }
        }
        let f = fit(&pts, ReferenceKind::Quadric).unwrap();
        let rms = rms_height(&f.surface, &pts);
        assert!(rms < 1e-8, "{rms} {f:?}");
    }

    #[test]
    fn orthogonal_refinement_beats_the_algebraic_start_on_noisy_caps() {
        let mut rng = Lcg(11);
        let sphere = Surface::Sphere {
            centre: [0.0, 0.0, 0.0],
            radius: 10.0,
            outward: true,
        };
        let seeds = cloud(4000, [0.0, 0.0, 10.0], [4.0, 4.0, 0.1], &mut rng);
        let pts = sample(&sphere, &seeds, 0.2, &mut rng);
        let f = fit(&pts, ReferenceKind::Sphere).unwrap();
        let rms = rms_height(&f.surface, &pts);
        assert!(rms < f.algebraic_rms, "{rms} vs {}", f.algebraic_rms);
        // Uniform noise of width 0.2 has RMS 0.2/√12.
        assert!((rms / (0.2 / 12f64.sqrt()) - 1.0).abs() < 0.05, "{rms}");
        for kind in [ReferenceKind::Quadric, ReferenceKind::Cylinder] {
            let f = fit(&pts, kind).unwrap();
            let r = rms_height(&f.surface, &pts);
            assert!(r <= f.algebraic_rms * (1.0 + 1e-12), "{kind}: {r} vs {f:?}");
        }
    }

    #[test]
    fn fits_are_the_same_bits_for_any_thread_count() {
        let mut rng = Lcg(3);
        let sphere = Surface::Sphere {
            centre: [0.1, 0.2, 0.3],
            radius: 1.0,
            outward: true,
        };
        let seeds = cloud(3 * CHUNK + 17, [0.0; 3], [1.0; 3], &mut rng);
        let pts = sample(&sphere, &seeds, 0.01, &mut rng);
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| fit(&pts, ReferenceKind::Sphere).unwrap())
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn too_few_and_degenerate_point_sets_are_refused() {
        let three = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert_eq!(
            fit(&three, ReferenceKind::Sphere),
            Err(FitError::TooFewPoints {
                kind: ReferenceKind::Sphere,
                need: 4,
                have: 3
            })
        );
        assert!(fit(&three, ReferenceKind::Plane).is_ok());
        let line: Vec<[f64; 3]> = (0..20).map(|i| [i as f64, 2.0 * i as f64, 0.5]).collect();
        let flat: Vec<[f64; 3]> = (0..400)
            .map(|i| [(i % 20) as f64, (i / 20) as f64, 1.0])
            .collect();
        let same = vec![[1.0, 2.0, 3.0]; 20];
        for (pts, kind) in [
            (&line, ReferenceKind::Plane),
            (&flat, ReferenceKind::Sphere),
            (&flat, ReferenceKind::Quadric),
            (&flat, ReferenceKind::Cylinder),
            (&line, ReferenceKind::Cylinder),
            (&same, ReferenceKind::Plane),
        ] {
            let e = fit(pts, kind).unwrap_err();
            assert!(
                matches!(e, FitError::Degenerate { kind: k, .. } if k == kind),
                "{kind}: {e:?}"
            );
        }
        let zero = vec![[0.0; 3]; 20];
        assert!(matches!(
            fit(&zero, ReferenceKind::Plane),
            Err(FitError::Degenerate { .. })
        ));
    }
}
