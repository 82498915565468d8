//! Form without shrinkage: `import --reference` fits a
//! nominal form and relaxes the heights over it, so the form band keeps the
//! nominal form where relaxing positions shrinks it.
//!
//! Form error: max over the vertices of | |p − c| − R | (sphere) or
//! | dist(p, axis) − R | (cylinder) for the form band against the true form
//! (R = 1), at the largest cut-off of the decomposition. The textures keep
//! synth's waviness and take roughness σ = 5e-4 R, whose area-weighted mean
//! over the sphere (1.3e-5 R, part of the measured form for any filter) is
//! below the target; `scripts/form-study` has the full table.

use std::path::{Path, PathBuf};

use meshbands::bands::{BandsConfig, bands};
use meshbands::import::{ImportConfig, ImportError, Place, import};
use meshbands::mesh::{FaceBuf, Mesh};
use meshbands::progress::Silent;
use meshbands::reference::{FitError, ReferenceKind, Surface as RefSurface};
use meshbands::relax::{DecomposeConfig, decompose};
use meshbands::store::Store;
use meshbands::synth::Surface;
use meshbands::vocab::{BoundaryPolicy, Field, LengthUnit, Scheme, VertexOrder};

use crate::util::*;

/// The ISO cut-offs from ten edge lengths up (2.5 mm is the largest within
/// the parts' size), and the next one, 8 mm.
const CUTOFFS: [f64; 2] = [2.5, 8.0];
const TARGET: f64 = 1e-4;

fn import_as(
    dir: &Path,
    name: &str,
    mesh: &Mesh,
    reference: Option<ReferenceKind>,
    order: VertexOrder,
) -> PathBuf {
    let ply = dir.join(format!("{name}.ply"));
    write_mesh(&ply, mesh);
    let store = dir.join(format!("{name}.store"));
    // As the CLI does for heights: a fixed rim would keep its texture in
    // the form (the cylinder is open).
    let cfg = ImportConfig {
        reference,
        order,
        boundary: if reference.is_some() {
            BoundaryPolicy::Free
        } else {
            BoundaryPolicy::default()
        },
        ..Default::default()
    };
    import(&ply, &store, &cfg, &Silent).expect("import");
    store
}

fn decompose_gaussian(store: &Path, cutoffs: &[f64]) {
    let cfg = DecomposeConfig {
        levels: cutoffs.len() as u32,
        threads: Some(2),
        scheme: Scheme::Gaussian {
            cutoffs: cutoffs.to_vec(),
            units: LengthUnit::Mm,
        },
        ..Default::default()
    };
    decompose(store, &cfg, &Silent).expect("decompose");
}

fn run_bands(store: &Path, out: &Path, specs: &[&str]) {
    let cfg = BandsConfig {
        bands: specs.iter().map(|s| s.to_string()).collect(),
        threads: Some(2),
        ..Default::default()
    };
    bands(store, out, &cfg, &Silent).expect("bands");
}

/// Max and RMS of `|radius(p) − 1|` over the form band's vertices.
fn form_error(store: &Path, out: &Path, radius: fn([f64; 3]) -> f64) -> (f64, f64) {
    run_bands(store, out, &["form=approx"]);
    let form = read_ply_table(&out.join("form.ply")).vec3("x", "y", "z");
    let e: Vec<f64> = form.iter().map(|&p| (radius(p) - 1.0).abs()).collect();
    let max = e.iter().copied().fold(0.0, f64::max);
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    (max, rms)
}

fn sphere_radius(p: [f64; 3]) -> f64 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
}

fn cylinder_radius(p: [f64; 3]) -> f64 {
    p[0].hypot(p[1])
}

/// Form error of each mode on `surface`, decomposed with [`CUTOFFS`].
fn form_errors(
    surface: Surface,
    radius: fn([f64; 3]) -> f64,
    modes: &[(&str, Option<ReferenceKind>)],
) -> Vec<(String, f64, f64)> {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_mesh(surface, |c| c.rough_sigma = 5e-4);
    modes
        .iter()
        .map(|&(name, reference)| {
            let store = import_as(dir.path(), name, &s.mesh, reference, VertexOrder::Hilbert);
            decompose_gaussian(&store, &CUTOFFS);
            let (max, rms) = form_error(&store, &dir.path().join(format!("{name}-out")), radius);
            (name.to_string(), max, rms)
        })
        .collect()
}

#[test]
fn no_shrink_form_error_on_a_textured_sphere_is_below_1e_4_of_the_radius() {
    let e = form_errors(
        Surface::Sphere,
        sphere_radius,
        &[
            ("positions", None),
            ("sphere", Some(ReferenceKind::Sphere)),
            ("quadric", Some(ReferenceKind::Quadric)),
        ],
    );
    let table = format!("{e:?}");
    // Measured: positions 8.9e-1 (the heat kernel at 8 mm shrinks the unit
    // sphere to about 0.11), sphere 4.0e-5, quadric 6.5e-5.
    assert!(e[0].1 > 0.1, "positions mode should shrink: {table}");
    assert!(e[1].1 < TARGET, "reference sphere: {table}");
    assert!(e[2].1 < TARGET, "reference quadric: {table}");
    assert!(e[1].1 < 1e-3 * e[0].1, "{table}");
}

#[test]
fn no_shrink_form_error_on_a_textured_cylinder_is_below_1e_4_of_the_radius() {
    let e = form_errors(
        Surface::Cylinder,
        cylinder_radius,
        &[
            ("positions", None),
            ("cylinder", Some(ReferenceKind::Cylinder)),
        ],
    );
    let table = format!("{e:?}");
    // Measured: positions 6.7e-1 (the rims curl in), cylinder 4.5e-5.
    assert!(e[0].1 > 0.1, "positions mode should shrink: {table}");
    assert!(e[1].1 < TARGET, "reference cylinder: {table}");
}

/// The heights over the store's reference of `positions` (input coordinates).
fn heights_over(store: &Store, positions: &[[f64; 3]]) -> Vec<f64> {
    let Field::Residual(r) = &store.manifest.field else {
        panic!("not a residual store")
    };
    let o = store.manifest.origin;
    positions
        .iter()
        .map(|p| {
            let q = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
            r.surface.project(q).unwrap().height
        })
        .collect()
}

#[test]
fn reference_bands_give_the_input_back_in_input_order() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_mesh(Surface::Sphere, |_| {});
    let (mesh, _) = shuffled(&s.mesh, 99);
    let store = import_as(
        dir.path(),
        "shuffled",
        &mesh,
        Some(ReferenceKind::Sphere),
        VertexOrder::Hilbert,
    );
    let opened = Store::open(&store).unwrap();
    let s2i = opened.store_to_input();
    assert!(
        s2i.iter().enumerate().any(|(s, &i)| s as u32 != i),
        "the store order should differ from the input order"
    );
    decompose_store(&store, 32, 2, 4096);
    let out = dir.path().join("out");
    run_bands(
        &store,
        &out,
        &["all=1-32+approx", "roughness=1-2", "form=approx"],
    );
    let diag = opened.manifest.stats.bbox_diagonal();
    let all = read_ply_table(&out.join("all.ply"));
    let worst = all
        .vec3("x", "y", "z")
        .iter()
        .zip(&mesh.positions)
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(worst <= 1e-12 * diag, "reconstruction off by {worst:e}");
    let want = heights_over(&opened, &mesh.positions);
    let worst_h = all
        .col("height")
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst_h <= 1e-12 * diag, "heights off by {worst_h:e}");
    let want_faces: Vec<Vec<u32>> = (0..mesh.faces.len())
        .map(|f| mesh.faces.view().face(f).to_vec())
        .collect();
    assert_eq!(all.faces, want_faces);

    // A detail band stands on the form surface, its vector along the
    // reference normal (radial from the fitted centre).
    let Field::Residual(r) = &opened.manifest.field else {
        unreachable!()
    };
    let RefSurface::Sphere { centre, .. } = r.surface else {
        panic!("{:?}", r.surface)
    };
    let c: [f64; 3] = std::array::from_fn(|k| centre[k] + opened.manifest.origin[k]);
    let rough = read_ply_table(&out.join("roughness.ply"));
    let form = read_ply_table(&out.join("form.ply"));
    assert_eq!(rough.vec3("x", "y", "z"), form.vec3("x", "y", "z"));
    for ((d, h), p) in rough
        .vec3("dx", "dy", "dz")
        .iter()
        .zip(rough.col("height"))
        .zip(form.vec3("x", "y", "z"))
    {
        let radial = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let len = (radial.iter().map(|x| x * x).sum::<f64>()).sqrt();
        for k in 0..3 {
            assert!((d[k] - h * radial[k] / len).abs() <= 1e-12, "{d:?} {h}");
        }
    }
}

#[test]
fn reference_normals_follow_the_faces() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_mesh(Surface::Sphere, |_| {});
    let mut inside_out = s.mesh.clone();
    let mut faces = FaceBuf::new();
    for f in 0..s.mesh.faces.len() {
        let mut c = s.mesh.faces.view().face(f).to_vec();
        c.reverse();
        faces.push(&c);
    }
    inside_out.faces = faces;
    let mut heights = Vec::new();
    for (name, mesh) in [("out", &s.mesh), ("in", &inside_out)] {
        let store = import_as(
            dir.path(),
            name,
            mesh,
            Some(ReferenceKind::Sphere),
            VertexOrder::Input,
        );
        let m = Store::open(&store).unwrap().manifest;
        let Field::Residual(r) = m.field else {
            panic!()
        };
        let RefSurface::Sphere { outward, .. } = r.surface else {
            panic!()
        };
        assert_eq!(outward, name == "out", "{name}: {:?}", r.surface);
        decompose_store(&store, 32, 2, 4096);
        let out = dir.path().join(format!("{name}-bands"));
        run_bands(&store, &out, &[]);
        heights.push(read_ply_table(&out.join("roughness.ply")).col("height"));
    }
    // Outward on the outer surface: roughness heights are the true ones.
    let truth: Vec<f64> = s
        .rough
        .iter()
        .zip(&s.normals)
        .map(|(r, n)| r[0] * n[0] + r[1] * n[1] + r[2] * n[2])
        .collect();
    let corr: f64 = heights[0].iter().zip(&truth).map(|(a, b)| a * b).sum();
    assert!(corr > 0.0);
    for (a, b) in heights[0].iter().zip(&heights[1]) {
        assert!((a + b).abs() <= 1e-15, "{a} vs {b}");
    }
}

#[test]
fn reference_bands_move_with_the_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let shift = [1000.0, -2000.0, 500.0];
    let mesh = synth_mesh(Surface::Cylinder, |_| {}).mesh;
    let mut moved = mesh.clone();
    for p in &mut moved.positions {
        for k in 0..3 {
            p[k] += shift[k];
        }
    }
    let mut tables = Vec::new();
    let mut edge = 0.0;
    for (name, m) in [("here", &mesh), ("there", &moved)] {
        let store = import_as(
            dir.path(),
            name,
            m,
            Some(ReferenceKind::Cylinder),
            VertexOrder::Hilbert,
        );
        edge = Store::open(&store).unwrap().manifest.stats.mean_edge_length;
        decompose_store(&store, 32, 2, 4096);
        let out = dir.path().join(format!("{name}-out"));
        run_bands(&store, &out, &[]);
        tables.push(
            ["roughness", "waviness", "form"]
                .map(|b| read_ply_table(&out.join(format!("{b}.ply")))),
        );
    }
    for (b, (ta, tb)) in tables[0].iter().zip(&tables[1]).enumerate() {
        for (k, c) in ["x", "y", "z", "height"].iter().enumerate() {
            let s = if k < 3 { shift[k] } else { 0.0 };
            let worst = ta
                .col(c)
                .iter()
                .zip(tb.col(c))
                .map(|(x, y)| (x + s - y).abs())
                .fold(0.0, f64::max);
            assert!(worst <= 1e-9 * edge, "band {b} {c}: {worst:e}");
        }
    }
}

/// A cone `z = −r` below its apex (vertex 0), `rings` circles of 32.
fn cone(rings: usize) -> Mesh {
    let segments = 32;
    let mut positions = vec![[0.0, 0.0, 0.0]];
    for k in 1..=rings {
        let r = k as f64 / rings as f64;
        for s in 0..segments {
            let phi = 2.0 * std::f64::consts::PI * s as f64 / segments as f64;
            positions.push([r * phi.cos(), r * phi.sin(), -r]);
        }
    }
    let id = |k: usize, s: usize| (1 + (k - 1) * segments + s % segments) as u32;
    let mut faces = FaceBuf::new();
    for s in 0..segments {
        faces.push(&[0, id(1, s), id(1, s + 1)]);
    }
    for k in 1..rings {
        for s in 0..segments {
            faces.push(&[id(k, s), id(k + 1, s), id(k + 1, s + 1)]);
            faces.push(&[id(k, s), id(k + 1, s + 1), id(k, s + 1)]);
        }
    }
    Mesh {
        positions,
        faces,
        field: None,
    }
}

#[test]
fn a_cone_apex_stands_on_the_quadric_with_its_neighbours_normal() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = cone(12);
    let store = import_as(
        dir.path(),
        "cone",
        &mesh,
        Some(ReferenceKind::Quadric),
        VertexOrder::Input,
    );
    let s = Store::open(&store).unwrap();
    let Field::Residual(r) = &s.manifest.field else {
        panic!()
    };
    assert!(r.fit.max_abs < 1e-10, "{r:?}");
    let (foot, normal) = s.reference().unwrap();
    let o = s.manifest.origin;
    // The apex is its own foot point; its normal, the mean of its
    // neighbours', is the axis, away from the cone.
    for k in 0..3 {
        assert!((foot[k] + o[k] - mesh.positions[0][k]).abs() < 1e-12);
    }
    assert!(
        (normal[2] - 1.0).abs() < 1e-9 && normal[0].abs() < 1e-9 && normal[1].abs() < 1e-9,
        "{:?}",
        &normal[..3]
    );
    decompose_store(&store, 8, 2, 4096);
    let out = dir.path().join("out");
    run_bands(&store, &out, &["all=1-8+approx"]);
    let all = read_ply_table(&out.join("all.ply")).vec3("x", "y", "z");
    for (a, b) in all.iter().zip(&mesh.positions) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-12, "{a:?} {b:?}");
        }
    }
}

#[test]
fn a_tiny_memory_budget_gives_the_same_reference_store() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ply = d.join("cyl.ply");
    write_mesh(&ply, &synth_mesh(Surface::Cylinder, |_| {}).mesh);
    let stores = [("mem", None), ("ext", Some("16K"))].map(|(name, memory)| {
        let store = d.join(format!("{name}.store"));
        let mut args = vec![
            "import",
            p(&ply),
            "-o",
            p(&store),
            "--reference",
            "cylinder",
        ];
        if let Some(m) = memory {
            args.extend(["--memory", m]);
        }
        let (code, _, err) = run(&args);
        assert_eq!(code, 0, "{err}");
        assert_eq!(
            err.contains("half-edges sorted in"),
            memory.is_some(),
            "{err}"
        );
        store
    });
    let (a, b) = (store_arrays(&stores[0]), store_arrays(&stores[1]));
    let names: Vec<&str> = a.iter().map(|(n, _)| n.as_str()).collect();
    assert!(names.contains(&"reference.mb") && names.contains(&"positions.mb"));
    assert!(a == b, "the budget changed a byte of {names:?}");
    let (ma, mb) = (
        Store::open(&stores[0]).unwrap(),
        Store::open(&stores[1]).unwrap(),
    );
    assert_eq!(ma.manifest, mb.manifest);
}

#[test]
fn fit_errors_are_typed_and_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let tri = Mesh {
        positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        faces: {
            let mut f = FaceBuf::new();
            f.push(&[0, 1, 2]);
            f
        },
        field: None,
    };
    let flat = synth_mesh(Surface::Plane, |c| {
        c.grid = 11;
        c.rough_sigma = 0.0;
        c.wave_amplitude = 0.0;
    })
    .mesh;
    let cases = [
        (
            &tri,
            "triangle",
            ReferenceKind::Sphere,
            "needs at least 4 vertices",
        ),
        (
            &flat,
            "flat",
            ReferenceKind::Sphere,
            "do not determine a sphere",
        ),
        (
            &flat,
            "flat",
            ReferenceKind::Cylinder,
            "do not determine a cylinder",
        ),
        (
            &flat,
            "flat",
            ReferenceKind::Quadric,
            "do not determine a quadric",
        ),
    ];
    for (mesh, name, kind, what) in cases {
        let ply = dir.path().join(format!("{name}.ply"));
        write_mesh(&ply, mesh);
        let store = dir.path().join(format!("{name}-{kind}.store"));
        let cfg = ImportConfig {
            reference: Some(kind),
            ..Default::default()
        };
        match import(&ply, &store, &cfg, &Silent) {
            Err(ImportError::Reference { path, place, error }) => {
                assert_eq!(path, ply);
                assert_eq!(place, Place::File);
                match (name, &error) {
                    (
                        "triangle",
                        FitError::TooFewPoints {
                            need: 4, have: 3, ..
                        },
                    ) => {}
                    ("flat", FitError::Degenerate { kind: k, .. }) if *k == kind => {}
                    _ => panic!("{name} {kind}: {error:?}"),
                }
            }
            other => panic!("{name} {kind}: {other:?}"),
        }
        assert!(!store.exists());
        let (code, _, err) = run(&[
            "import",
            p(&ply),
            "-o",
            p(&store),
            "--reference",
            kind.name(),
            "-q",
        ]);
        assert_eq!(code, 1, "{err}");
        assert!(err.contains(p(&ply)) && err.contains(what), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!store.exists());
    }
    // A plane fits the flat mesh; a field cannot go with a reference.
    let store = dir.path().join("plane.store");
    let ply = dir.path().join("flat.ply");
    let (code, _, err) = run(&[
        "import",
        p(&ply),
        "-o",
        p(&store),
        "--reference",
        "plane",
        "-q",
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&[
        "import",
        p(&ply),
        "-o",
        p(&dir.path().join("both.store")),
        "--reference",
        "plane",
        "--field",
        "z",
    ]);
    assert_eq!(code, 2, "{err}");
    let cfg = ImportConfig {
        reference: Some(ReferenceKind::Plane),
        field: Some("z".into()),
        ..Default::default()
    };
    let e = import(&ply, &dir.path().join("lib.store"), &cfg, &Silent).unwrap_err();
    assert!(
        matches!(&e, ImportError::Options { path, .. } if *path == ply),
        "{e:?}"
    );
}
