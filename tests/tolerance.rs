//! `decompose --tolerance T`: every band and the full reconstruction within T
//! of the lossless result, per component; smaller files; resumable to the
//! same bits.

use std::path::Path;

use meshbands::bands::{BandsConfig, bands};
use meshbands::mesh::Mesh;
use meshbands::progress::Silent;
use meshbands::relax::{DecomposeConfig, decompose};
use meshbands::store::Store;
use meshbands::synth::Surface;
use meshbands::vocab::BoundaryPolicy;

use crate::util::*;

const SPECS: [&str; 6] = [
    "r=1-2",
    "w=3-30",
    "f=approx",
    "all=1-32+approx",
    "alt=1+3+5+7+9+11",
    "mix=2-5+9+20-32+approx",
];

fn decompose_with(store: &Path, tolerance: Option<f64>) {
    let cfg = DecomposeConfig {
        levels: 32,
        threads: Some(2),
        tolerance,
        ..Default::default()
    };
    decompose(store, &cfg, &Silent).unwrap();
}

fn detail_bytes(store: &Path) -> u64 {
    std::fs::read_dir(store.join("levels"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("detail-"))
        .map(|e| e.metadata().unwrap().len())
        .sum()
}

/// Returns (worst error / T over all bands and columns, compression ratio).
fn check(dir: &Path, name: &str, mesh: &Mesh, rel_tolerance: f64) -> (f64, f64) {
    let a = import_into(dir, &format!("{name}-a"), mesh, BoundaryPolicy::Free);
    let b = dir.join(format!("{name}-b.store"));
    copy_imported_store(&a, &b);
    let t = rel_tolerance * Store::open(&a).unwrap().manifest.stats.bbox_diagonal();
    decompose_with(&a, None);
    decompose_with(&b, Some(t));
    let cfg = BandsConfig {
        bands: SPECS.iter().map(|s| s.to_string()).collect(),
        threads: Some(2),
        ..Default::default()
    };
    let (oa, ob) = (
        dir.join(format!("{name}-oa")),
        dir.join(format!("{name}-ob")),
    );
    bands(&a, &oa, &cfg, &Silent).unwrap();
    let sb = bands(&b, &ob, &cfg, &Silent).unwrap();
    let mut worst = 0.0f64;
    for (spec, summary) in SPECS.iter().zip(&sb.bands) {
        let file = format!("{}.ply", spec.split('=').next().unwrap());
        let (ta, tb) = (
            read_ply_table(&oa.join(&file)),
            read_ply_table(&ob.join(&file)),
        );
        for col in ["x", "y", "z", "dx", "dy", "dz"] {
            if !ta.names.iter().any(|n| n == col) {
                continue;
            }
            let e = ta
                .col(col)
                .iter()
                .zip(tb.col(col))
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(
                e <= summary.max_error_bound + 1e-15 * t.max(1.0),
                "{name} {spec} {col}: {e:e} above its bound {:e}",
                summary.max_error_bound
            );
            worst = worst.max(e / t);
        }
        assert!(
            summary.max_error_bound <= t * (1.0 + 1e-12),
            "{name} {spec}: bound {:e} above T {t:e}",
            summary.max_error_bound
        );
    }
    // The full reconstruction against the input itself.
    let all = read_ply_table(&ob.join("all.ply")).vec3("x", "y", "z");
    let e = all
        .iter()
        .zip(&mesh.positions)
        .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(
        e <= t * (1.0 + 1e-9),
        "{name}: reconstruction {e:e} > T {t:e}"
    );
    (worst, detail_bytes(&a) as f64 / detail_bytes(&b) as f64)
}

#[test]
fn every_band_stays_within_the_tolerance_on_synthetic_and_real_meshes() {
    let dir = tempfile::tempdir().unwrap();
    let mut cases: Vec<(String, Mesh)> = vec![
        ("saddle".into(), synth_mesh(Surface::Saddle, |_| {}).mesh),
        ("sphere".into(), synth_mesh(Surface::Sphere, |_| {}).mesh),
        ("awkward".into(), awkward_mesh()),
    ];
    let real = std::env::var_os("MESHBANDS_REALDATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata")
        });
    for f in ["bun000_rangemesh.ply", "sample-land_mesh.ply"] {
        match meshbands::import::read_mesh(&real.join(f), &Default::default()) {
            Ok(m) => cases.push((f.into(), m)),
            Err(_) => eprintln!(
                "tolerance: {} not found; real mesh not checked",
                real.join(f).display()
            ),
        }
    }
    for (name, mesh) in &cases {
        for rel in [1e-6, 1e-4] {
            let (worst, ratio) = check(dir.path(), &format!("{name}{rel}"), mesh, rel);
            eprintln!(
                "tolerance {rel:e} of the diagonal on {name}: worst error {worst:.3} T, detail files {ratio:.2}x smaller than lossless"
            );
            assert!(
                ratio > 1.5,
                "{name}: quantised details only {ratio:.2}x smaller"
            );
        }
    }
}

#[test]
fn a_killed_quantised_decompose_resumes_to_the_same_bits() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 300).mesh;
    let base = import_into(dir.path(), "base", &mesh, BoundaryPolicy::Free);
    let (clean, killed) = (dir.path().join("clean"), dir.path().join("killed"));
    for d in [&clean, &killed] {
        copy_imported_store(&base, d);
    }
    let args = |s: &Path| {
        vec![
            "--quiet".to_string(),
            "decompose".into(),
            p(s).into(),
            "--levels".into(),
            "120".into(),
            "--tolerance".into(),
            "1e-5".into(),
        ]
    };
    assert_eq!(
        run(&args(&clean).iter().map(|s| s.as_str()).collect::<Vec<_>>()).0,
        0
    );
    let killed_args = args(&killed);
    let killed_args: Vec<&str> = killed_args.iter().map(|s| s.as_str()).collect();
    kill_decompose_at(&killed_args, &killed, &[7, 40, 90]);
    // Resuming with another level count would mix quantisation steps.
    let mut other = args(&killed);
    other[4] = "100".into();
    let (code, _, err) = run(&other.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("started with --levels 120") || err.contains("already has 120 levels"),
        "{err}"
    );
    let (code, _, err) = run(&args(&killed).iter().map(|s| s.as_str()).collect::<Vec<_>>());
    assert_eq!(code, 0, "{err}");
    assert_resumed_like_clean(&clean, &killed, "quantised relax");
    // A different tolerance on the same store is refused.
    let (code, _, err) = run(&[
        "decompose",
        p(&killed),
        "--levels",
        "130",
        "--tolerance",
        "1e-3",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("tolerance"), "{err}");
}
