//! The ISO filter chain by name (`--lambda-s`, `--lambda-c`, `--lambda-f`):
//! its bands are the ISO surfaces, sum to the input, and say what filters
//! made them; a gaussian store's default bands are the chain's; the options
//! are refused where no chain can be.

use std::path::Path;

use meshbands::bands::{BandsConfig, Nesting, Summary, bands};
use meshbands::progress::Silent;
use meshbands::store::Store;
use meshbands::synth::Surface;
use meshbands::vocab::BoundaryPolicy;

use crate::util::*;

/// The textured saddle decomposed with gaussian cut-offs at these multiples
/// of its mean edge length (mm); returns the store and the edge length.
fn gaussian_saddle(dir: &Path, name: &str, edges: &[f64]) -> (std::path::PathBuf, f64) {
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let store = import_into(dir, name, &mesh, BoundaryPolicy::Free);
    let h = Store::open(&store).unwrap().manifest.stats.mean_edge_length;
    let mm: Vec<f64> = edges.iter().map(|k| k * h).collect();
    decompose_gaussian_mm(&store, &mm, 2, None);
    (store, h)
}

fn chain_bands(store: &Path, out: &Path, nesting: Nesting) -> Summary {
    let cfg = BandsConfig {
        nesting,
        threads: Some(2),
        ..Default::default()
    };
    bands(store, out, &cfg, &Silent).expect("bands")
}

/// λs, λc and λf asked: four bands named as ISO names the surfaces, λs
/// added to the schedule (it was not a cut-off), the levels partitioned so
/// that the bands sum to the input to 1e-12 of the bounding-box diagonal;
/// summary.json and each band file say the chain.
#[test]
fn the_chains_bands_are_the_iso_surfaces_and_sum_to_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let (store, h) = gaussian_saddle(dir.path(), "s", &[12.0, 40.0, 120.0]);
    let out = dir.path().join("out");
    let s = chain_bands(
        &store,
        &out,
        Nesting {
            lambda_s: Some(20.0 * h),
            lambda_c: Some(40.0 * h),
            lambda_f: Some(120.0 * h),
        },
    );
    let names: Vec<(&str, &str)> = s
        .bands
        .iter()
        .map(|b| (b.name.as_str(), b.spec.as_str()))
        .collect();
    assert_eq!(
        names,
        [
            ("s-residue", "1-2"),
            ("roughness", "3"),
            ("waviness", "4"),
            ("form", "approx")
        ]
    );
    assert_eq!(s.levels, 4, "λs became a level of its own");
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let mut sum = read_ply_table(&out.join("form.ply")).vec3("x", "y", "z");
    for band in ["s-residue", "roughness", "waviness"] {
        let d = read_ply_table(&out.join(format!("{band}.ply"))).vec3("dx", "dy", "dz");
        for (a, b) in sum.iter_mut().zip(d) {
            (0..3).for_each(|k| a[k] += b[k]);
        }
    }
    let diag = Store::open(&store).unwrap().manifest.stats.bbox_diagonal();
    let worst = sum
        .iter()
        .zip(&mesh.positions)
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(
        worst <= 1e-12 * diag,
        "sum differs by {worst:e} (diagonal {diag})"
    );

    let chain = s.filter_chain.as_deref().expect("a chain");
    assert!(
        chain.starts_with("S-filter λs = ")
            && chain.contains(", L-filter λc = ")
            && chain.contains(", λf = ")
            && chain.ends_with(
                "F-operator: none (no --reference; the form is the longest wavelengths)"
            ),
        "{chain}"
    );
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["filter_chain"], chain);
    let r = &json["bands"][1]["filter"];
    assert_eq!(r["surface"], "S-L surface");
    assert_eq!(r["units"], "mm");
    assert!((r["lambda_s"].as_f64().unwrap() / (20.0 * h) - 1.0).abs() < 1e-12);
    assert!((r["lambda_c"].as_f64().unwrap() / (40.0 * h) - 1.0).abs() < 1e-12);
    assert!(
        r["s_filter"].is_string() && r["l_filter"].is_string(),
        "{r}"
    );
    assert!(json["bands"][3]["filter"]["l_filter"].is_null());
    assert!(json["bands"][0]["filter"]["s_filter"].is_null());
    assert!(
        json["bands"][0]["asked"]
            .as_str()
            .unwrap()
            .starts_with("--lambda-s ")
    );
    let header = std::fs::read(out.join("roughness.ply")).unwrap();
    let header = String::from_utf8_lossy(&header[..2000]);
    assert!(
        header.contains("comment band roughness (S-L surface, --lambda-s ")
            && header.contains("\ncomment filter S-filter lambda_s = "),
        "{header}"
    );

    // The command prints the chain under the table.
    let (code, text, err) = run(&["bands", p(&store), "-o", p(&out), "--lambda-c", "0.7mm"]);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("L-filter λc = 0.7 mm"), "{text}");
    assert!(
        text.contains("warning: λc 0.7 mm is not a preferred nesting index (0.25 mm, 0.8 mm, 2.5 mm ...); used as given"),
        "{text}"
    );
}

/// A gaussian store's default bands are the chain's: λf and λc as before,
/// λs paired with λc, here shorter than ten edges, so there is no S-filter
/// and roughness reaches down; the same bands as the explicit wavelength
/// specs name, and the pictures' bands are the same.
#[test]
fn a_gaussian_stores_default_bands_are_the_iso_chains() {
    let dir = tempfile::tempdir().unwrap();
    let (store, h) = gaussian_saddle(dir.path(), "s", &[12.0, 40.0, 120.0]);
    let out = dir.path().join("default");
    let s = chain_bands(&store, &out, Nesting::default());
    let names: Vec<&str> = s.bands.iter().map(|b| b.name.as_str()).collect();
    assert!(
        names.first() == Some(&"roughness") && names.last() == Some(&"form"),
        "{names:?}"
    );
    assert!(
        s.bands
            .iter()
            .all(|b| b.asked == "default" && b.filter.is_some())
    );
    let chain = s.filter_chain.clone().unwrap();
    assert!(
        chain.starts_with("no S-filter beyond the sampling (λs = "),
        "{chain}"
    );
    assert!(s.unused_levels.is_empty());
    // The same bands as wavelength specs: the same file bodies.
    let specs: Vec<String> = s
        .bands
        .iter()
        .map(|b| {
            let w = b.wavelengths.unwrap();
            match (w.from, w.to) {
                (0.0, Some(hi)) => format!("{}=..{hi}mm", b.name),
                (lo, Some(hi)) => format!("{}={lo}mm..{hi}mm", b.name),
                (lo, None) => format!("{}={lo}mm..", b.name),
            }
        })
        .collect();
    let lambda_c = s.bands[0].wavelengths.unwrap().to.unwrap() / h;
    assert!(
        [12.0, 40.0].iter().any(|k| (lambda_c - k).abs() < 1e-9),
        "{specs:?}"
    );
    let by_spec = dir.path().join("specs");
    let cfg = BandsConfig {
        bands: specs,
        threads: Some(2),
        ..Default::default()
    };
    bands(&store, &by_spec, &cfg, &Silent).unwrap();
    assert_eq!(band_bodies(&out), band_bodies(&by_spec));
    // The pictures of the default bands are of the same bands.
    let (code, _, err) = run(&["-q", "render", p(&store), "-o", p(&dir.path().join("png"))]);
    assert_eq!(code, 0, "{err}");
    for b in &names {
        assert!(
            dir.path().join("png").join(format!("{b}.png")).exists(),
            "{b}"
        );
    }
}

/// The options need a gaussian scheme and no --band; wrong orders are
/// usage errors; nothing is written.
#[test]
fn the_nesting_options_are_refused_where_no_chain_can_be() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let relax = import_into(dir.path(), "r", &mesh, BoundaryPolicy::Free);
    decompose_store(&relax, 4, 2, 8192);
    let out = dir.path().join("x");
    let (code, _, err) = run(&["bands", p(&relax), "-o", p(&out), "--lambda-c", "0.8mm"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("--lambda-c needs a store decomposed with --scheme gaussian"),
        "{err}"
    );
    let (code, _, err) = run(&["run", "-o", p(&out), "--lambda-s", "2.5um"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--lambda-s needs --scheme gaussian"), "{err}");
    for (args, want) in [
        (
            &["--lambda-c", "0.8", "--band", "r=1"][..],
            "--lambda-c names the ISO bands",
        ),
        (
            &["--lambda-c", "0.8", "--lambda-f", "0.25mm"][..],
            "λc must be shorter than λf",
        ),
        (
            &["--lambda-c", "0.8", "--lambda-s", "1mm"][..],
            "λs must be shorter than λc",
        ),
    ] {
        let all = [&["run", "-o", p(&out), "--scheme", "gaussian"][..], args].concat();
        let (code, _, err) = run(&all);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
    assert!(!out.exists(), "nothing written");
}

/// With several stores, every store's chain is found before the first is
/// banded: a relax store among them fails the call, naming it, before any
/// output; two gaussian stores get the chain each would get alone.
#[test]
fn several_stores_are_checked_for_the_chain_before_any_output() {
    let dir = tempfile::tempdir().unwrap();
    let (g1, h) = gaussian_saddle(dir.path(), "g1", &[4.0, 16.0, 64.0]);
    let (g2, _) = gaussian_saddle(dir.path(), "g2", &[4.0, 16.0, 64.0]);
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let relax = import_into(dir.path(), "r", &mesh, BoundaryPolicy::Free);
    decompose_store(&relax, 4, 2, 8192);
    let lambda_c = format!("{}mm", 8.0 * h);
    let out = dir.path().join("all");
    let (code, _, err) = run(&[
        "bands",
        p(&g1),
        p(&relax),
        "-o",
        p(&out),
        "--lambda-c",
        &lambda_c,
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains(p(&relax)), "{err}");
    assert!(err.contains("--lambda-c needs a store decomposed"), "{err}");
    assert!(!out.exists(), "nothing written before the check failed");
    let (code, _, err) = run(&[
        "bands",
        p(&g1),
        p(&g2),
        "-o",
        p(&out),
        "--lambda-c",
        &lambda_c,
        "--threads",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    chain_bands(
        &g2,
        &dir.path().join("alone"),
        Nesting {
            lambda_c: Some(8.0 * h),
            ..Default::default()
        },
    );
    let read = |d: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(d.join("summary.json")).unwrap()).unwrap()
    };
    let alone = read(&dir.path().join("alone"));
    for name in ["g1.store", "g2.store"] {
        let s = read(&out.join(name));
        let chain = s["filter_chain"].as_str().unwrap_or_default();
        assert!(chain.contains("λf = "), "{name}: {chain}");
        assert_eq!(s["filter_chain"], alone["filter_chain"], "{name}");
        let bands = s["bands"].as_array().unwrap();
        assert_eq!(bands.len(), 3, "{name}: {chain}");
        for (b, a) in bands.iter().zip(alone["bands"].as_array().unwrap()) {
            for key in ["name", "spec", "filter", "parameters", "material_ratio"] {
                assert_eq!(b[key], a[key], "{name}: {key}");
            }
        }
    }
}

/// A run whose chain added λs to its store's schedule, run again: the
/// store is kept as it is (the asked schedule lacks the added cut-off, which
/// only splits a band's levels), and the bands are the same.
#[test]
fn a_run_whose_chain_added_a_cutoff_runs_again_on_its_store() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let args = [
        "run",
        "-o",
        p(&out),
        "--scheme",
        "gaussian",
        "--lambda-s",
        "0.3mm",
        "--lambda-c",
        "0.8mm",
        "--threads",
        "2",
    ];
    let (code, first, err) = run(&args);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("adding cut-off 0.3 mm"), "{err}");
    let (code, again, err) = run(&args);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("kept (imported from the same mesh"), "{err}");
    assert!(!err.contains("adding cut-off"), "{err}");
    assert_eq!(first, again);
}
