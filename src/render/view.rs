//! Which way a picture looks at the surface: along the fitted plane's
//! normal for a height map over a plane reference; otherwise along the
//! principal axis of least spread of the form (the normal of the best
//! plane for an open patch, the short axis of a closed object), snapped to
//! a world axis when close to one; or the direction asked for.

use crate::reference::Surface;
use crate::reference::linalg::{cross, dot, symmetric_eigen, unit};
use crate::vocab::Field;

/// The direction a picture is seen from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum View {
    /// Chosen from the form.
    Auto,
    /// From this side: the unit vector from the surface to the viewer.
    From([f64; 3]),
}

impl View {
    /// `auto`, an axis (`x`, `-x`, `y`, `-y`, `z`, `-z`: seen from that
    /// side), `iso` (from +x, −y, +z: an oblique view that shows shapes),
    /// or a direction `DX,DY,DZ` towards the viewer.
    pub fn parse(s: &str) -> Result<View, String> {
        let axis = |i: usize, sign: f64| {
            let mut v = [0.0; 3];
            v[i] = sign;
            View::From(v)
        };
        Ok(match s {
            "auto" => View::Auto,
            "x" | "+x" => axis(0, 1.0),
            "-x" => axis(0, -1.0),
            "y" | "+y" => axis(1, 1.0),
            "-y" => axis(1, -1.0),
            "z" | "+z" => axis(2, 1.0),
            "-z" => axis(2, -1.0),
            "iso" => View::From(unit([1.0, -1.0, 1.0]).expect("non-zero")),
            _ => {
                let parts: Vec<&str> = s.split(',').collect();
                let nums: Vec<f64> = parts.iter().filter_map(|p| p.trim().parse().ok()).collect();
                let v = (parts.len() == 3 && nums.len() == 3 && nums.iter().all(|x| x.is_finite()))
                    .then(|| unit([nums[0], nums[1], nums[2]]))
                    .flatten()
                    .ok_or_else(|| {
                        format!(
                            "view `{s}`: expected auto, iso, x, -x, y, -y, z, -z or a direction DX,DY,DZ"
                        )
                    })?;
                View::From(v)
            }
        })
    }
}

/// What the automatic view is chosen from: the form surface's positions
/// (n × 3) and its (nx, ny, nz, area) rows, and whether it has a rim.
pub struct FormShape<'a> {
    pub field: &'a Field,
    pub surface: &'a [f64],
    pub form: &'a [f64],
    pub open: bool,
}

/// `[right, up, toward]`: a right-handed orthonormal basis with `toward`
/// pointing to the viewer and `up` the world's z (or y when looking along
/// z) as seen in the picture.
pub fn basis(view: View, shape: &FormShape) -> [[f64; 3]; 3] {
    let toward = match view {
        View::From(t) => t,
        View::Auto => auto_toward(shape),
    };
    let world_up = if toward[2].abs() > 0.9 {
        [0.0, 1.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    let right = unit(cross(world_up, toward)).unwrap_or([1.0, 0.0, 0.0]);
    let up = cross(toward, right);
    [right, up, toward]
}

/// Snaps a direction within this angle of a world axis onto it.
const SNAP_DEGREES: f64 = 10.0;
/// Principal spreads within this ratio are taken as equal (no preferred axis).
const EQUAL_SPREAD: f64 = 0.9;

fn auto_toward(shape: &FormShape) -> [f64; 3] {
    if let Field::Residual(r) = shape.field
        && let Surface::Plane { normal, .. } = r.surface
    {
        return normal;
    }
    // Area-weighted mean, covariance and mean normal of the form.
    let n = shape.surface.len() / 3;
    let (mut area, mut mean, mut normal) = (0.0, [0.0; 3], [0.0; 3]);
    for i in 0..n {
        let a = shape.form[4 * i + 3];
        let p = &shape.surface[3 * i..3 * i + 3];
        if !(a.is_finite() && p.iter().all(|x| x.is_finite())) {
            continue;
        }
        area += a;
        for k in 0..3 {
            mean[k] += a * p[k];
            normal[k] += a * shape.form[4 * i + k];
        }
    }
    if area <= 0.0 {
        return [0.0, 0.0, 1.0];
    }
    mean = mean.map(|m| m / area);
    let mut cov = [[0.0; 3]; 3];
    for i in 0..n {
        let a = shape.form[4 * i + 3];
        let p = &shape.surface[3 * i..3 * i + 3];
        if !(a.is_finite() && p.iter().all(|x| x.is_finite())) {
            continue;
        }
        let d = [p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]];
        for (r, row) in cov.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v += a * d[r] * d[c];
            }
        }
    }
    // Ascending: values[0] the least spread.
    let (values, vectors) = symmetric_eigen(&cov);
    let toward = if values[0] > EQUAL_SPREAD * values[2] {
        // No principal axis (a sphere, a cube): from above.
        [0.0, 0.0, 1.0]
    } else if values[0] > EQUAL_SPREAD * values[1] {
        // Two short axes (a rod): any direction across the long one; the
        // world axis nearest to that plane, z first.
        let long = vectors[2];
        [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
            .into_iter()
            .min_by(|a, b| dot(*a, long).abs().total_cmp(&dot(*b, long).abs()))
            .expect("three axes")
    } else {
        snap(vectors[0])
    };
    // An open patch is seen from the side its normals face; a closed
    // object from the positive side of the axis.
    let facing = if shape.open {
        dot(toward, normal)
    } else {
        toward[0] + toward[1] + toward[2]
    };
    if facing < 0.0 {
        toward.map(|t| -t)
    } else {
        toward
    }
}

fn snap(v: [f64; 3]) -> [f64; 3] {
    let cos = SNAP_DEGREES.to_radians().cos();
    for k in 0..3 {
        if v[k].abs() >= cos {
            let mut a = [0.0; 3];
            a[k] = v[k].signum();
            return a;
        }
    }
    v
}

/// A short description of the view for captions: `from +z` or the vector.
pub fn describe(toward: [f64; 3]) -> String {
    for (k, name) in ["x", "y", "z"].iter().enumerate() {
        if toward[k].abs() == 1.0 {
            return format!(
                "seen from {}{name}",
                if toward[k] > 0.0 { "+" } else { "−" }
            );
        }
    }
    format!(
        "seen from ({:.2}, {:.2}, {:.2})",
        toward[0], toward[1], toward[2]
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The positions and (normal, area) rows of `points`, each of unit
    /// area with the normal `normal`.
    fn shape_of(points: &[[f64; 3]], normal: [f64; 3]) -> (Vec<f64>, Vec<f64>) {
        let surface: Vec<f64> = points.iter().flatten().copied().collect();
        let form: Vec<f64> = points
            .iter()
            .flat_map(|_| [normal[0], normal[1], normal[2], 1.0])
            .collect();
        (surface, form)
    }

    /// A tilted patch is seen along its normal, from the side its normals
    /// face; a rod from across; the parsed names are the sides they say.
    #[test]
    fn the_automatic_view_looks_along_the_least_spread() {
        let mut pts = Vec::new();
        for i in 0..20 {
            for j in 0..10 {
                // The plane z = 0.1 x, long in x.
                let (x, y) = (i as f64 / 5.0, j as f64 / 5.0);
                pts.push([x, y, 0.1 * x]);
            }
        }
        let n = unit([-0.1, 0.0, 1.0]).unwrap();
        let (surface, form) = shape_of(&pts, n);
        let field = Field::Xyz;
        let shape = FormShape {
            field: &field,
            surface: &surface,
            form: &form,
            open: true,
        };
        let [right, up, toward] = basis(View::Auto, &shape);
        // 5.7° from z: snapped.
        assert_eq!(toward, [0.0, 0.0, 1.0]);
        assert_eq!((right, up), ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]));
        // Normals facing down: seen from below.
        let (surface, form) = shape_of(&pts, n.map(|c| -c));
        let shape = FormShape {
            surface: &surface,
            form: &form,
            ..shape
        };
        assert_eq!(basis(View::Auto, &shape)[2], [0.0, 0.0, -1.0]);
        // A rod along z: seen from across it.
        let rod: Vec<[f64; 3]> = (0..100)
            .map(|k| {
                let t = k as f64 * 0.7;
                [0.1 * t.cos(), 0.1 * t.sin(), k as f64 / 10.0]
            })
            .collect();
        let (surface, form) = shape_of(&rod, [0.0; 3]);
        let shape = FormShape {
            surface: &surface,
            form: &form,
            open: false,
            ..shape
        };
        let t = basis(View::Auto, &shape)[2];
        assert!(t[2].abs() < 1e-12, "{t:?}");
        assert_eq!(View::parse("-y").unwrap(), View::From([0.0, -1.0, 0.0]));
        assert_eq!(View::parse("0,0,2").unwrap(), View::From([0.0, 0.0, 1.0]));
        assert!(View::parse("0,0,0").is_err() && View::parse("top").is_err());
        // Right-handed in every case: right × up = toward.
        for v in ["x", "-x", "y", "-z", "iso", "1,2,3"] {
            let [r, u, t] = basis(View::parse(v).unwrap(), &shape);
            let c = cross(r, u);
            assert!((0..3).all(|k| (c[k] - t[k]).abs() < 1e-12), "{v}");
        }
    }
}
