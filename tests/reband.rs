//! Re-banding a `gaussian` store: a cut-off its schedule lacks, added by
//! `decompose --add-cutoffs` or by a band that names it, gives the levels
//! and bands of a fresh decomposition whose schedule has it; a kill at any
//! point leaves a store that verifies and reads to the bands of before or
//! after; the store's lock and quantised details are respected.

use std::path::{Path, PathBuf};

use meshbands::bands::{BandsConfig, bands};
use meshbands::progress::Silent;
use meshbands::relax::{DecomposeConfig, add_cutoffs, decompose};
use meshbands::store::Store;
use meshbands::synth::Surface;
use meshbands::vocab::{BoundaryPolicy, LengthUnit, Scheme};

use crate::util::*;

/// Decomposes `store` with the cut-offs `mm` (millimetres, the store's unit).
fn decompose_mm(store: &Path, mm: &[f64], tolerance: Option<f64>) {
    let cfg = DecomposeConfig {
        levels: mm.len() as u32,
        threads: Some(2),
        scheme: Scheme::Gaussian {
            cutoffs: mm.to_vec(),
            units: LengthUnit::Mm,
        },
        tolerance,
        ..Default::default()
    };
    decompose(store, &cfg, &Silent).expect("decompose");
}

/// The schedule of a decomposed store, in its units (mm here).
fn schedule(store: &Path) -> Vec<f64> {
    match Store::open(store).unwrap().decomposition().unwrap().scheme {
        Scheme::Gaussian { cutoffs, .. } => cutoffs,
        Scheme::Relax { .. } => panic!("a gaussian store"),
    }
}

/// Every level's detail (level 1 first) and the approximation, decoded.
fn levels_of(store: &Path) -> Vec<Vec<f64>> {
    let s = Store::open(store).unwrap();
    let d = s.decomposition().unwrap();
    let n = d.scheduled_levels().unwrap();
    let mut out = Vec::new();
    for level in 1..=n {
        let lf = s.level_file(&d, level).unwrap();
        let width = lf.shape.width as usize;
        let mut v = vec![0.0; lf.shape.rows as usize * width];
        for f in 0..lf.shape.frame_count() {
            let (r0, r1) = lf.shape.frame_range(f);
            lf.read_frame(f, &mut v[r0 * width..r1 * width]).unwrap();
        }
        out.push(v);
    }
    out.push(s.approx().unwrap().unwrap().values().to_vec());
    out
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// One band per level, the approximation, and wavelength bands on every
/// cut-off of `mm`, written by `bands` into `out`.
fn all_bands(store: &Path, out: &Path, mm: &[f64]) {
    let mut specs: Vec<String> = (1..=mm.len()).map(|k| format!("l{k}={k}")).collect();
    specs.push("f=approx".into());
    specs.push(format!("short=..{}mm", mm[0]));
    for (k, w) in mm.windows(2).enumerate() {
        specs.push(format!("w{k}={}mm..{}mm", w[0], w[1]));
    }
    specs.push(format!("long={}mm..", mm[mm.len() - 1]));
    let cfg = BandsConfig {
        bands: specs,
        threads: Some(2),
        ..Default::default()
    };
    bands(store, out, &cfg, &Silent).expect("bands");
}

/// The largest difference between the PLYs of `a` and `b` (same names,
/// same faces, every vertex column).
fn ply_max_diff(a: &Path, b: &Path) -> f64 {
    let names: Vec<String> = files_of(a)
        .into_iter()
        .map(|(n, _)| n)
        .filter(|n| n.ends_with(".ply"))
        .collect();
    let theirs: Vec<String> = files_of(b)
        .into_iter()
        .map(|(n, _)| n)
        .filter(|n| n.ends_with(".ply"))
        .collect();
    assert_eq!(names, theirs, "the same band files");
    let mut worst = 0.0f64;
    for name in names {
        let (ta, tb) = (
            read_ply_table(&a.join(&name)),
            read_ply_table(&b.join(&name)),
        );
        assert_eq!(ta.names, tb.names, "{name}: columns");
        assert!(ta.faces == tb.faces, "{name}: faces");
        assert_eq!(ta.rows.len(), tb.rows.len(), "{name}: rows");
        for (ra, rb) in ta.rows.iter().zip(&tb.rows) {
            worst = worst.max(max_diff(ra, rb));
        }
    }
    worst
}

/// A saddle of more than one frame (65,536 rows), imported.
fn saddle_store(dir: &Path, name: &str, grid: usize) -> PathBuf {
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = grid).mesh;
    import_into(dir, name, &mesh, BoundaryPolicy::Free)
}

/// For a new cut-off in the middle of the schedule, below its first and
/// above its last, and for several at once: every level and every band of
/// the re-banded store is within 1e-12 of the bounding-box diagonal of a
/// fresh decomposition whose schedule has them, and the levels below the
/// first new one (and the new one itself) are the same bits.
#[test]
fn a_rebanded_store_equals_a_fresh_decomposition_with_its_cutoffs() {
    let dir = tempfile::tempdir().unwrap();
    let base = saddle_store(dir.path(), "base", 270);
    let diag = Store::open(&base).unwrap().manifest.stats.bbox_diagonal();
    // The saddle spans 2 mm with edges of about 0.0075 mm.
    let a = [0.03, 0.08, 0.25];
    let decomposed = dir.path().join("a.store");
    copy_dir(&base, &decomposed);
    decompose_mm(&decomposed, &a, None);
    let mut worst = 0.0f64;
    for (case, added) in [
        ("middle", vec![0.12]),
        ("below", vec![0.015]),
        ("above", vec![0.6]),
        ("several", vec![0.05, 0.012, 0.16, 0.5, 0.2]),
    ] {
        let rebanded = dir.path().join(format!("{case}.rebanded"));
        copy_dir(&decomposed, &rebanded);
        let report = add_cutoffs(&rebanded, &added, Some(2), &Silent).expect("add");
        let mut union: Vec<f64> = a.iter().chain(&added).copied().collect();
        union.sort_by(f64::total_cmp);
        assert_eq!(schedule(&rebanded), union, "{case}: the schedule");
        let below_last = added.iter().filter(|&&c| c < a[2]).count();
        assert_eq!(report.inserted.len(), below_last, "{case}: inserted");

        let fresh = dir.path().join(format!("{case}.fresh"));
        copy_imported_store(&base, &fresh);
        decompose_mm(&fresh, &union, None);

        let (lr, lf) = (levels_of(&rebanded), levels_of(&fresh));
        assert_eq!(lr.len(), lf.len(), "{case}: levels");
        let first_new = union
            .iter()
            .position(|c| added.contains(c))
            .expect("a new cut-off");
        for (k, (r, f)) in lr.iter().zip(&lf).enumerate() {
            let d = max_diff(r, f);
            // Up to the first new level, the same replayed input through
            // the same kernel: the same bits. Only the old level above
            // it (the heat kernel of another step) differs, by rounding.
            if k <= first_new {
                assert!(
                    r.iter().zip(f).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{case}: level {} not bitwise ({d:e})",
                    k + 1
                );
            }
            assert!(
                d <= 1e-12 * diag,
                "{case}: level {} differs by {d:e} (diagonal {diag})",
                k + 1
            );
            worst = worst.max(d);
        }
        let (br, bf) = (
            dir.path().join(format!("{case}.br")),
            dir.path().join(format!("{case}.bf")),
        );
        all_bands(&rebanded, &br, &union);
        all_bands(&fresh, &bf, &union);
        let d = ply_max_diff(&br, &bf);
        assert!(d <= 1e-12 * diag, "{case}: bands differ by {d:e}");
        worst = worst.max(d);
        let (code, out, err) = run(&["verify", p(&rebanded)]);
        assert_eq!(code, 0, "{case}: {out}{err}");
    }
    eprintln!(
        "re-banded against fresh: largest difference {worst:e} mesh units ({:.2e} of the diagonal)",
        worst / diag
    );
}
