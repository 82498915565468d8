//! The store's operator and levels against an independent dense reference
//! computed here from angles (acos), not from the library's formulas; the
//! mixed vertex areas from circumcentres, not from cotangents.

#![allow(clippy::needless_range_loop)] // dense matrices read clearest indexed

use meshbands::mesh::Mesh;
use meshbands::store::Store;
use meshbands::store::level::LevelFile;
use meshbands::vocab::{BoundaryPolicy, VertexAreas};

use crate::util::*;

/// Dense row-normalised weight matrix per the contract, from angles.
fn dense_reference(mesh: &Mesh, origin: [f64; 3], policy: BoundaryPolicy) -> Vec<Vec<f64>> {
    dense_geometry(mesh, origin, policy, VertexAreas::Barycentric).0
}

type V3 = [f64; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn len(a: V3) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}
fn cross(u: V3, v: V3) -> V3 {
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

/// The angle at `o` of the triangle (o, a, b).
fn angle(o: V3, a: V3, b: V3) -> f64 {
    let (e1, e2) = (sub(a, o), sub(b, o));
    let c = (e1[0] * e2[0] + e1[1] * e2[1] + e1[2] * e2[2]) / (len(e1) * len(e2));
    c.clamp(-1.0, 1.0).acos()
}

/// The mixed (Meyer et al. 2003) area of triangle `p`'s corners: for a
/// triangle without an obtuse angle, each corner's Voronoi region, the
/// quadrilateral of the corner, the midpoints of its two edges and the
/// circumcentre; else half the area at the obtuse corner, a quarter at the
/// others.
fn mixed_corners(p: [V3; 3]) -> [f64; 3] {
    let area = 0.5 * len(cross(sub(p[1], p[0]), sub(p[2], p[0])));
    let angles = [0, 1, 2].map(|k| angle(p[k], p[(k + 1) % 3], p[(k + 2) % 3]));
    if let Some(k) = (0..3).find(|&k| angles[k] > std::f64::consts::FRAC_PI_2) {
        let mut out = [area / 4.0; 3];
        out[k] = area / 2.0;
        return out;
    }
    // The circumcentre, in the triangle's plane: a + (|v|² (u × v) × u +
    // |u|² v × (u × v)) / (2 |u × v|²) with u = b − a, v = c − a.
    let (u, v) = (sub(p[1], p[0]), sub(p[2], p[0]));
    let w = cross(u, v);
    let (uu, vv, ww) = (len(u).powi(2), len(v).powi(2), len(w).powi(2));
    let (t1, t2) = (cross(w, u), cross(v, w));
    let centre: V3 = std::array::from_fn(|k| p[0][k] + (vv * t1[k] + uu * t2[k]) / (2.0 * ww));
    [0, 1, 2].map(|k| {
        let (o, a, b) = (p[k], p[(k + 1) % 3], p[(k + 2) % 3]);
        let (ma, mb): (V3, V3) = (
            std::array::from_fn(|i| (o[i] + a[i]) / 2.0),
            std::array::from_fn(|i| (o[i] + b[i]) / 2.0),
        );
        // Two triangles of the quadrilateral o, ma, centre, mb.
        0.5 * len(cross(sub(ma, o), sub(centre, o))) + 0.5 * len(cross(sub(centre, o), sub(mb, o)))
    })
}

/// The weight matrix, the cotangent sums (cot α + cot β per edge, before
/// clamping) and the vertex areas (`areas`), from angles.
#[allow(clippy::type_complexity)]
fn dense_geometry(
    mesh: &Mesh,
    origin: [f64; 3],
    policy: BoundaryPolicy,
    areas: VertexAreas,
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<f64>) {
    let n = mesh.positions.len();
    let mut area = vec![0.0f64; n];
    let pos: Vec<[f64; 3]> = mesh
        .positions
        .iter()
        .map(|p| [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]])
        .collect();
    let mut cot = vec![vec![0.0f64; n]; n];
    let mut faces_on = vec![vec![0u32; n]; n];
    let view = mesh.faces.view();
    for f in 0..view.len() {
        let c = view.face(f);
        for k in 1..c.len() - 1 {
            let t = [c[0] as usize, c[k] as usize, c[k + 1] as usize];
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                continue;
            }
            let (u, v) = (sub(pos[t[1]], pos[t[0]]), sub(pos[t[2]], pos[t[0]]));
            let cr = cross(u, v);
            let degenerate = len(cr) <= 1e-14 * len(u) * len(v);
            if !degenerate {
                let shares = match areas {
                    VertexAreas::Barycentric => [len(cr) / 6.0; 3],
                    VertexAreas::Mixed => mixed_corners(t.map(|k| pos[k])),
                };
                for (&v, share) in t.iter().zip(shares) {
                    area[v] += share;
                }
            }
            for corner in 0..3 {
                let (a, b, o) = (t[(corner + 1) % 3], t[(corner + 2) % 3], t[corner]);
                faces_on[a][b] += 1;
                faces_on[b][a] += 1;
                if degenerate {
                    continue;
                }
                let c = 1.0 / angle(pos[o], pos[a], pos[b]).tan();
                cot[a][b] += c;
                cot[b][a] += c;
            }
        }
    }
    let mut w = vec![vec![0.0f64; n]; n];
    for i in 0..n {
        let nbrs: Vec<usize> = (0..n).filter(|&j| faces_on[i][j] > 0).collect();
        let boundary_nbrs: Vec<usize> = nbrs
            .iter()
            .copied()
            .filter(|&j| faces_on[i][j] == 1)
            .collect();
        let on_boundary = !boundary_nbrs.is_empty();
        if nbrs.is_empty() || (on_boundary && policy == BoundaryPolicy::Fixed) {
            continue; // identity row: handled by the caller
        }
        if on_boundary && policy == BoundaryPolicy::Rim {
            for &j in &boundary_nbrs {
                let d: f64 = (0..3)
                    .map(|k| (pos[j][k] - pos[i][k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                w[i][j] = 1.0 / d;
            }
        } else {
            for &j in &nbrs {
                w[i][j] = cot[i][j].max(0.0);
            }
        }
        let s: f64 = w[i].iter().sum();
        if s < 1e-12 {
            for &j in if on_boundary && policy == BoundaryPolicy::Rim {
                &boundary_nbrs
            } else {
                &nbrs
            } {
                w[i][j] = 1.0
                    / (if on_boundary && policy == BoundaryPolicy::Rim {
                        boundary_nbrs.len()
                    } else {
                        nbrs.len()
                    }) as f64;
            }
        } else {
            w[i].iter_mut().for_each(|x| *x /= s);
        }
    }
    (w, cot, area)
}

fn dense_from_store(store: &Store) -> Vec<Vec<f64>> {
    let n = store.vertex_count();
    let csr = store.csr().unwrap();
    let mut w = vec![vec![0.0; n]; n];
    for i in 0..n {
        for k in csr.row_ptr()[i] as usize..csr.row_ptr()[i + 1] as usize {
            w[i][csr.cols()[k] as usize] += csr.weights()[k];
        }
    }
    w
}

#[test]
fn weights_equal_the_dense_reference_for_each_boundary_policy() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = awkward_mesh();
    for policy in [
        BoundaryPolicy::Free,
        BoundaryPolicy::Fixed,
        BoundaryPolicy::Rim,
    ] {
        let store_path = import_into(dir.path(), &format!("{policy:?}"), &mesh, policy);
        let store = Store::open(&store_path).unwrap();
        let got = dense_from_store(&store);
        let want = dense_reference(&mesh, store.manifest.origin, policy);
        let mut worst = 0.0f64;
        for i in 0..got.len() {
            for j in 0..got.len() {
                worst = worst.max((got[i][j] - want[i][j]).abs());
            }
        }
        assert!(worst < 1e-12, "{policy:?}: max weight difference {worst:e}");
        let s = &store.manifest.stats;
        assert!(
            s.clamped_weights > 0,
            "the mesh has obtuse triangles: {s:?}"
        );
        assert_eq!(s.degenerate_faces, 2, "{s:?}");
        assert_eq!(s.isolated_vertices, 1, "{s:?}");
        if policy == BoundaryPolicy::Free {
            assert!(
                s.fallback_rows >= 3,
                "the collinear triangle's rows fall back: {s:?}"
            );
        }
        assert!(s.boundary_loops >= 2, "{s:?}");
    }
}

/// `geom.mb`'s vertex areas (the gaussian's mass) and the form's (the
/// parameters' weights, here of the input surface) equal the reference's,
/// for both kinds; each kind shares out exactly the non-degenerate
/// triangles' area.
#[test]
fn vertex_areas_equal_the_dense_reference_for_each_kind() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = awkward_mesh();
    // A third of each triangle to each corner: the sum is the mesh's area.
    let surface: f64 = dense_geometry(
        &mesh,
        [0.0; 3],
        BoundaryPolicy::Free,
        VertexAreas::Barycentric,
    )
    .2
    .iter()
    .sum();
    for areas in [VertexAreas::Mixed, VertexAreas::Barycentric] {
        let name = format!("areas-{}", areas.name());
        let store_path = import_with_areas(dir.path(), &name, &mesh, BoundaryPolicy::Free, areas);
        let store = Store::open(&store_path).unwrap();
        assert_eq!(store.manifest.vertex_areas(), areas);
        let want = dense_geometry(&mesh, store.manifest.origin, BoundaryPolicy::Free, areas).2;
        let got = store.vertex_area();
        let total: f64 = want.iter().sum();
        let scale = total / want.len() as f64;
        let mut form = vec![0.0; 4 * got.len()];
        meshbands::geometry::vertex_normals_and_areas(&store, store.values.values(), &mut form);
        for (v, (&g, &w)) in got.iter().zip(&want).enumerate() {
            assert!(
                (g - w).abs() < 1e-12 * scale,
                "{name}: vertex {v}: {g} for {w}"
            );
            let f = form[4 * v + 3];
            assert!(
                (f - w).abs() < 1e-12 * scale,
                "{name}: form area of {v}: {f} for {w}"
            );
        }
        let sum: f64 = got.iter().sum();
        assert!(
            (sum / surface - 1.0).abs() < 1e-12,
            "{name}: {sum} for {surface}"
        );
    }
    // The mesh's obtuse triangles make the kinds differ.
    let (bary, mixed) = (
        dense_geometry(
            &mesh,
            [0.0; 3],
            BoundaryPolicy::Free,
            VertexAreas::Barycentric,
        )
        .2,
        dense_geometry(&mesh, [0.0; 3], BoundaryPolicy::Free, VertexAreas::Mixed).2,
    );
    let most = bary
        .iter()
        .zip(&mixed)
        .map(|(b, m)| (b - m).abs() / b.max(1e-300))
        .fold(0.0, f64::max);
    assert!(
        most > 0.1,
        "barycentric and mixed areas differ by {most} at most"
    );
}

/// M_k from the store: M_0 minus the stored details up to k.
fn store_levels(store: &Store, levels: u32) -> Vec<Vec<f64>> {
    let mut cur = store.values.values().to_vec();
    let mut out = vec![cur.clone()];
    for l in 1..=levels {
        let lf = LevelFile::open(&store.paths.level(l)).unwrap();
        let mut d = vec![0.0; cur.len()];
        let w = lf.shape.width as usize;
        for f in 0..lf.shape.frame_count() {
            let (r0, r1) = lf.shape.frame_range(f);
            lf.read_frame(f, &mut d[r0 * w..r1 * w]).unwrap();
        }
        cur.iter_mut().zip(&d).for_each(|(c, d)| *c -= d);
        out.push(cur.clone());
    }
    out
}

#[test]
fn every_level_equals_dense_iteration_of_the_reference_matrix() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = awkward_mesh();
    // step 1 is eq. (5); step 0.5 the damped operator (1 - s) I + s R.
    for (policy, step) in [
        (BoundaryPolicy::Free, 1.0),
        (BoundaryPolicy::Fixed, 1.0),
        (BoundaryPolicy::Rim, 1.0),
        (BoundaryPolicy::Free, 0.5),
    ] {
        let store_path = import_into(dir.path(), &format!("lv{policy:?}{step}"), &mesh, policy);
        let cfg = meshbands::relax::DecomposeConfig {
            levels: 12,
            threads: Some(2),
            chunk_rows: 7,
            scheme: meshbands::vocab::Scheme::Relax { step },
            tolerance: None,
        };
        meshbands::relax::decompose(&store_path, &cfg, &meshbands::progress::Silent).unwrap();
        let store = Store::open(&store_path).unwrap();
        let w = dense_reference(&mesh, store.manifest.origin, policy);
        let n = store.vertex_count();
        let got = store_levels(&store, 12);
        let mut m = got[0].clone();
        let scale = store.manifest.stats.bbox_diagonal();
        for (k, level) in got.iter().enumerate().skip(1) {
            let mut next = vec![0.0; 3 * n];
            for i in 0..n {
                let row_sum: f64 = w[i].iter().sum();
                for c in 0..3 {
                    let relaxed: f64 = if row_sum == 0.0 {
                        m[3 * i + c]
                    } else {
                        (0..n).map(|j| w[i][j] * m[3 * j + c]).sum()
                    };
                    next[3 * i + c] = (1.0 - step) * m[3 * i + c] + step * relaxed;
                }
            }
            let worst = next
                .iter()
                .zip(level)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                worst < 1e-12 * scale,
                "{policy:?} step {step} level {k}: {worst:e}"
            );
            m = next;
        }
    }
}

/// The Laplace–Beltrami matrix of the `gaussian` scheme, densely:
/// `L = D (I − W)` with `D_i = min(Σ_j max(cot_ij, 0) / (2 A_i), cap)` (A_i
/// the vertex's `areas`), and rows
/// without a usable cotangent sum (fallback, rim, zero area) scaled by the
/// mean `D` of their neighbours that have one.
fn dense_laplacian(
    mesh: &Mesh,
    origin: [f64; 3],
    policy: BoundaryPolicy,
    areas: VertexAreas,
    cap: f64,
) -> Vec<Vec<f64>> {
    let (w, cot, area) = dense_geometry(mesh, origin, policy, areas);
    let n = w.len();
    let own: Vec<Option<f64>> = (0..n)
        .map(|i| {
            let row_has = w[i].iter().any(|&x| x != 0.0);
            let s: f64 = cot[i].iter().map(|c| c.max(0.0)).sum();
            // A row whose weights came from cotangents: its normalised weights
            // are the clamped cotangents over their sum.
            let from_cot = row_has
                && s >= 1e-12
                && (0..n).all(|j| (w[i][j] - cot[i][j].max(0.0) / s).abs() < 1e-12);
            (from_cot && area[i] > 0.0).then(|| (s / (2.0 * area[i])).min(cap))
        })
        .collect();
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        if !w[i].iter().any(|&x| x != 0.0) {
            continue;
        }
        let d = own[i].unwrap_or_else(|| {
            let v: Vec<f64> = (0..n)
                .filter(|&j| w[i][j] != 0.0)
                .filter_map(|j| own[j])
                .collect();
            if v.is_empty() {
                0.0
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        });
        for j in 0..n {
            l[i][j] = -d * w[i][j];
        }
        l[i][i] += d;
    }
    l
}

fn matmul(a: &[Vec<f64>], b: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = a.len();
    let mut c = vec![vec![0.0; n]; n];
    for i in 0..n {
        for k in 0..n {
            let aik = a[i][k];
            if aik != 0.0 {
                for j in 0..n {
                    c[i][j] += aik * b[k][j];
                }
            }
        }
    }
    c
}

/// exp(−τ L) by scaling and squaring a Taylor series: independent of the
/// library's Chebyshev series and of its spectral bound.
fn dense_heat_kernel(l: &[Vec<f64>], tau: f64) -> Vec<Vec<f64>> {
    let n = l.len();
    let norm = l
        .iter()
        .map(|r| r.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
        * tau;
    let squarings = (norm / 0.25).log2().ceil().max(0.0) as u32;
    let h = -tau / 2f64.powi(squarings as i32);
    let a: Vec<Vec<f64>> = l
        .iter()
        .map(|r| r.iter().map(|x| x * h).collect())
        .collect();
    let mut e: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
        .collect();
    let mut term = e.clone();
    for k in 1..=24 {
        term = matmul(&term, &a);
        term.iter_mut().flatten().for_each(|x| *x /= k as f64);
        e.iter_mut()
            .flatten()
            .zip(term.iter().flatten())
            .for_each(|(x, t)| *x += t);
    }
    for _ in 0..squarings {
        e = matmul(&e, &e);
    }
    e
}

#[test]
fn gaussian_levels_equal_the_dense_heat_kernel() {
    use meshbands::relax::gauss::heat_time;
    use meshbands::vocab::{LengthUnit, Scheme};
    let dir = tempfile::tempdir().unwrap();
    let irregular = synth_mesh(meshbands::synth::Surface::Saddle, |c| {
        c.grid = 13;
        c.irregular = true;
    })
    .mesh;
    let cases = [
        ("awkfree", awkward_mesh(), BoundaryPolicy::Free),
        ("awkfixed", awkward_mesh(), BoundaryPolicy::Fixed),
        ("saddle", irregular, BoundaryPolicy::Free),
    ];
    for ((name, mesh, policy), areas) in cases
        .iter()
        .flat_map(|c| [VertexAreas::Mixed, VertexAreas::Barycentric].map(|a| (c, a)))
    {
        let (name, policy) = (format!("{name}-{}", areas.name()), *policy);
        let store_path = import_with_areas(dir.path(), &format!("g{name}"), mesh, policy, areas);
        let h = Store::open(&store_path)
            .unwrap()
            .manifest
            .stats
            .mean_edge_length;
        // Cut-offs from below an edge (one pass) to many edges (many passes).
        let cutoffs: Vec<f64> = [0.3, 1.0, 2.5, 6.0].iter().map(|k| k * h).collect();
        let cfg = meshbands::relax::DecomposeConfig {
            levels: cutoffs.len() as u32,
            threads: Some(2),
            chunk_rows: 5,
            scheme: Scheme::Gaussian {
                cutoffs: cutoffs.clone(),
                units: LengthUnit::Mm,
            },
            tolerance: None,
        };
        meshbands::relax::decompose(&store_path, &cfg, &meshbands::progress::Silent).unwrap();
        let store = Store::open(&store_path).unwrap();
        assert_eq!(
            store.store_to_input(),
            (0..store.vertex_count() as u32).collect::<Vec<_>>(),
            "the test compares in input order"
        );
        // The scale cap of a row: SCALE_CAP over the squared mean edge.
        let cap = meshbands::relax::gauss::SCALE_CAP / (h * h);
        assert_eq!(store.manifest.vertex_areas(), areas);
        let l = dense_laplacian(mesh, store.manifest.origin, policy, areas, cap);
        let n = store.vertex_count();
        let got = store_levels(&store, cutoffs.len() as u32);
        let scale = store.manifest.stats.bbox_diagonal();
        for (k, level) in got.iter().enumerate().skip(1) {
            // Straight from the input: the chain of levels is a semigroup.
            let g = dense_heat_kernel(&l, heat_time(cutoffs[k - 1]));
            let mut worst = 0.0f64;
            for i in 0..n {
                for c in 0..3 {
                    let want: f64 = (0..n).map(|j| g[i][j] * got[0][3 * j + c]).sum();
                    worst = worst.max((want - level[3 * i + c]).abs());
                }
            }
            assert!(
                worst < 1e-12 * scale,
                "{name} level {k} (cut-off {:.3} h): {worst:e}",
                cutoffs[k - 1] / h
            );
        }
    }
}
