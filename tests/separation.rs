//! Separation accuracy on the paper's textured surfaces, whose true form,
//! waviness and roughness are known: RMS error of each band against its true
//! component, as a fraction of that component's RMS.
//!
//! The bounds are the values measured with 32 levels and the default bands
//! (docs/separation.md), plus a margin; they pin the behaviour of the
//! paper's operator, which is far from a sharp filter.

use meshbands::bands::{BandsConfig, bands};
use meshbands::progress::Silent;
use meshbands::synth::Surface;
use meshbands::vocab::BoundaryPolicy;

use crate::util::*;

struct Row {
    surface: &'static str,
    /// Vector errors (dx, dy, dz against the true component vector).
    rough: f64,
    wave: f64,
    form: f64,
    /// Height errors (`height` against the true component along the normal).
    rough_h: f64,
    wave_h: f64,
    /// Height errors over the interior only.
    rough_hi: f64,
    wave_hi: f64,
}

fn rms1(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn rel_err(got: &[f64], want: &[f64], idx: &[usize]) -> f64 {
    let d: Vec<f64> = idx.iter().map(|&i| got[i] - want[i]).collect();
    let w: Vec<f64> = idx.iter().map(|&i| want[i]).collect();
    rms1(&d) / rms1(&w)
}

fn measure(surface: Surface, name: &'static str, boundary: BoundaryPolicy) -> Row {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_mesh(surface, |_| {});
    let store = import_into(dir.path(), name, &s.mesh, boundary);
    decompose_store(&store, 32, 2, 8192);
    let out = dir.path().join("out");
    let cfg = BandsConfig::default();
    bands(&store, &out, &cfg, &Silent).unwrap();
    let (rt, wt) = (
        read_ply_table(&out.join("roughness.ply")),
        read_ply_table(&out.join("waviness.ply")),
    );
    let (r, w) = (rt.vec3("dx", "dy", "dz"), wt.vec3("dx", "dy", "dz"));
    let f = read_ply_table(&out.join("form.ply")).vec3("x", "y", "z");
    let along = |v: &[[f64; 3]]| -> Vec<f64> {
        v.iter()
            .zip(&s.normals)
            .map(|(a, n)| a[0] * n[0] + a[1] * n[1] + a[2] * n[2])
            .collect()
    };
    let (rough_true, wave_true) = (along(&s.rough), along(&s.wave));
    let all: Vec<usize> = (0..s.mesh.positions.len()).collect();
    // Interior: farther than 20 grid spacings from the rim of the open
    // surfaces (the sphere is closed: every vertex).
    let interior: Vec<usize> = all
        .iter()
        .copied()
        .filter(|&i| {
            let p = s.form[i];
            matches!(surface, Surface::Sphere)
                || (p[0].abs() < 1.0 - 40.0 / 120.0 && p[1].abs() < 1.0 - 40.0 / 120.0)
        })
        .collect();
    let (rh, wh) = (rt.col("height"), wt.col("height"));
    Row {
        surface: name,
        rough: rms_diff(&r, &s.rough) / rms(&s.rough),
        wave: rms_diff(&w, &s.wave) / rms(&s.wave),
        form: rms_diff(&f, &s.form) / rms(&s.form),
        rough_h: rel_err(&rh, &rough_true, &all),
        wave_h: rel_err(&wh, &wave_true, &all),
        rough_hi: rel_err(&rh, &rough_true, &interior),
        wave_hi: rel_err(&wh, &wave_true, &interior),
    }
}

#[test]
fn bands_separate_the_textured_surfaces_as_measured() {
    // (surface, boundary, bounds on rough, wave, form, rough interior, wave interior)
    // Bounds: the measured value (docs/separation.md) plus 5%.
    let cases: [(Surface, &str, BoundaryPolicy, [f64; 7]); 5] = [
        (
            Surface::Saddle,
            "saddle",
            BoundaryPolicy::Free,
            [1.61, 2.94, 2.1e-2, 0.61, 0.35, 0.57, 0.29],
        ),
        (
            Surface::Saddle,
            "saddle",
            BoundaryPolicy::Fixed,
            [0.63, 0.31, 1.2e-3, 0.60, 0.29, 0.57, 0.29],
        ),
        (
            Surface::Saddle,
            "saddle",
            BoundaryPolicy::Rim,
            [0.62, 0.56, 3.3e-3, 0.59, 0.33, 0.57, 0.29],
        ),
        (
            Surface::Sphere,
            "sphere",
            BoundaryPolicy::Free,
            [1.39, 4.02, 8.3e-2, 1.36, 4.01, 1.36, 4.01],
        ),
        (
            Surface::Eggbox,
            "eggbox",
            BoundaryPolicy::Free,
            [1.38, 2.43, 1.8e-2, 0.62, 0.51, 0.58, 0.56],
        ),
    ];
    let mut table = String::from(
        "| surface | boundary | roughness | waviness | form | roughness height | waviness height | roughness height, interior | waviness height, interior |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut failures = Vec::new();
    for (surface, name, boundary, bound) in cases {
        let r = measure(surface, name, boundary);
        table += &format!(
            "| {} | {boundary:?} | {:.3} | {:.3} | {:.2e} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
            r.surface, r.rough, r.wave, r.form, r.rough_h, r.wave_h, r.rough_hi, r.wave_hi
        );
        for (got, b, what) in [
            (r.rough, bound[0], "roughness"),
            (r.wave, bound[1], "waviness"),
            (r.form, bound[2], "form"),
            (r.rough_h, bound[3], "roughness height"),
            (r.wave_h, bound[4], "waviness height"),
            (r.rough_hi, bound[5], "roughness height (interior)"),
            (r.wave_hi, bound[6], "waviness height (interior)"),
        ] {
            if got.is_nan() || got > b {
                failures.push(format!("{name} {boundary:?} {what}: {got:.4} > {b}"));
            }
        }
    }
    println!("{table}");
    assert!(failures.is_empty(), "{failures:?}\n{table}");
}
