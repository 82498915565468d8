//! `decompose --scheme gaussian`: the pipeline's guarantees hold for the
//! heat-kernel levels too — reconstruction, bitwise determinism, resuming,
//! extension of the schedule, translation, quantised details — and its
//! options are checked before anything is written.

use std::path::Path;

use meshbands::bands::{BandsConfig, bands};
use meshbands::progress::Silent;
use meshbands::relax::{DecomposeConfig, decompose};
use meshbands::store::Store;
use meshbands::synth::Surface;
use meshbands::vocab::{BoundaryPolicy, LengthUnit, Scheme};

use crate::util::*;

/// Cut-offs at these multiples of the mean edge length.
fn schedule(store: &Path, edges: &[f64]) -> Vec<f64> {
    let h = Store::open(store).unwrap().manifest.stats.mean_edge_length;
    edges.iter().map(|k| k * h).collect()
}

fn decompose_gaussian(
    store: &Path,
    cutoffs: &[f64],
    threads: usize,
    chunk_rows: usize,
    tolerance: Option<f64>,
) {
    let cfg = DecomposeConfig {
        levels: cutoffs.len() as u32,
        threads: Some(threads),
        chunk_rows,
        scheme: Scheme::Gaussian {
            cutoffs: cutoffs.to_vec(),
            units: LengthUnit::Mm,
        },
        tolerance,
    };
    decompose(store, &cfg, &Silent).expect("decompose");
}

fn bands_of(store: &Path, out: &Path, specs: &[&str]) -> meshbands::bands::Summary {
    let cfg = BandsConfig {
        bands: specs.iter().map(|s| s.to_string()).collect(),
        threads: Some(2),
        ..Default::default()
    };
    bands(store, out, &cfg, &Silent).expect("bands")
}

#[test]
fn all_gaussian_levels_plus_approximation_give_the_input_back() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("saddle", synth_mesh(Surface::Saddle, |_| {}).mesh),
        ("sphere", synth_mesh(Surface::Sphere, |_| {}).mesh),
        (
            "irregular",
            synth_mesh(Surface::Plane, |c| c.irregular = true).mesh,
        ),
        ("awkward", awkward_mesh()),
    ];
    for (name, mesh) in cases {
        let store = import_into(dir.path(), name, &mesh, BoundaryPolicy::Free);
        let cutoffs = schedule(&store, &[2.0, 5.0, 12.0, 30.0]);
        decompose_gaussian(&store, &cutoffs, 2, 4096, None);
        let out = dir.path().join(format!("{name}-out"));
        bands_of(&store, &out, &["all=1-4+approx"]);
        let got = read_ply_table(&out.join("all.ply")).vec3("x", "y", "z");
        let diag = Store::open(&store).unwrap().manifest.stats.bbox_diagonal();
        let worst = got
            .iter()
            .zip(&mesh.positions)
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-12 * diag,
            "{name}: reconstruction error {worst:e} (diagonal {diag})"
        );
    }
}

#[test]
fn gaussian_results_are_bitwise_identical_for_any_threads_and_chunk_rows() {
    let dir = tempfile::tempdir().unwrap();
    // 400² vertices: three frames, with the Chebyshev passes chunked too.
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 400).mesh;
    let base = import_into(dir.path(), "base", &mesh, BoundaryPolicy::Free);
    let cutoffs = schedule(&base, &[3.0, 8.0]);
    let mut seen = Vec::new();
    for (k, (threads, chunk)) in [(1usize, 8192usize), (2, 1000), (3, 777)]
        .into_iter()
        .enumerate()
    {
        let store = dir.path().join(format!("s{k}"));
        copy_imported_store(&base, &store);
        decompose_gaussian(&store, &cutoffs, threads, chunk, None);
        seen.push(((threads, chunk), level_files(&store)));
    }
    for (run, files) in &seen[1..] {
        assert!(files == &seen[0].1, "level files differ for {run:?}");
    }
}

#[test]
fn a_killed_gaussian_decompose_resumes_to_the_same_bits() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 300).mesh;
    let base = import_into(dir.path(), "base", &mesh, BoundaryPolicy::Free);
    // The saddle spans 2 mm with edges of about 0.0067 mm.
    let mm = "0.02,0.03,0.045,0.07,0.1,0.15,0.22,0.33";
    for tolerance in [None, Some("1e-6")] {
        let tag = tolerance.unwrap_or("lossless");
        let clean = dir.path().join(format!("clean-{tag}"));
        let killed = dir.path().join(format!("killed-{tag}"));
        copy_imported_store(&base, &clean);
        copy_imported_store(&base, &killed);
        let mut args = vec![
            "--quiet",
            "decompose",
            "--scheme",
            "gaussian",
            "--cutoffs",
            mm,
        ];
        if let Some(t) = tolerance {
            args.extend(["--tolerance", t]);
        }
        let with = |s: &Path| {
            let mut a = args.clone();
            a.push(p(s));
            run(&a.iter().map(|s| &**s).collect::<Vec<_>>())
        };
        let (code, _, err) = with(&clean);
        assert_eq!(code, 0, "{err}");
        let mut kill_args = args.clone();
        kill_args.push(p(&killed));
        kill_decompose_at(&kill_args, &killed, &[2, 5, 7]);
        let (code, _, err) = with(&killed);
        assert_eq!(code, 0, "{err}");
        assert_resumed_like_clean(&clean, &killed, tag);
    }
}

#[test]
fn a_longer_schedule_extends_bitwise_and_a_different_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Sphere, |_| {}).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    let t = dir.path().join("t");
    copy_imported_store(&s, &t);
    let cutoffs = schedule(&s, &[2.0, 4.0, 8.0, 16.0]);
    decompose_gaussian(&s, &cutoffs[..2], 2, 8192, None);
    decompose_gaussian(&s, &cutoffs, 1, 100, None);
    decompose_gaussian(&t, &cutoffs, 2, 8192, None);
    assert!(level_files(&s) == level_files(&t));
    // Another schedule, or relax, on the same store: refused, store untouched.
    let before = level_files(&s);
    let mut other = cutoffs.clone();
    other[1] *= 1.5;
    other.push(other[3] * 2.0);
    for scheme in [
        Scheme::Gaussian {
            cutoffs: other,
            units: LengthUnit::Mm,
        },
        Scheme::Relax { step: 1.0 },
    ] {
        let cfg = DecomposeConfig {
            levels: 5,
            scheme,
            ..Default::default()
        };
        let err = decompose(&s, &cfg, &Silent).unwrap_err().to_string();
        assert!(
            err.contains("decomp.mb") && err.contains("import again"),
            "{err}"
        );
    }
    assert!(level_files(&s) == before);
}

#[test]
fn translating_by_1000_changes_no_gaussian_band_by_more_than_1e9_edge() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let mut moved = mesh.clone();
    moved
        .positions
        .iter_mut()
        .for_each(|p| p.iter_mut().for_each(|c| *c += 1000.0));
    let a = import_into(dir.path(), "a", &mesh, BoundaryPolicy::Free);
    let b = import_into(dir.path(), "b", &moved, BoundaryPolicy::Free);
    let edge = Store::open(&a).unwrap().manifest.stats.mean_edge_length;
    let cutoffs = schedule(&a, &[3.0, 10.0, 40.0]);
    for s in [&a, &b] {
        decompose_gaussian(s, &cutoffs, 2, 8192, None);
    }
    let (oa, ob) = (dir.path().join("oa"), dir.path().join("ob"));
    let specs = ["r=1", "w=2-3", "f=approx"];
    bands_of(&a, &oa, &specs);
    bands_of(&b, &ob, &specs);
    assert_moved_bands_agree(
        &oa,
        &ob,
        edge,
        &[
            ("r", &["dx", "dy", "dz", "height"], 0.0),
            ("w", &["dx", "dy", "dz", "height"], 0.0),
            ("f", &["x", "y", "z"], 1000.0),
        ],
    );
}

#[test]
fn quantised_gaussian_bands_stay_within_the_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Eggbox, |_| {}).mesh;
    let a = import_into(dir.path(), "a", &mesh, BoundaryPolicy::Free);
    let b = dir.path().join("b.store");
    copy_imported_store(&a, &b);
    let cutoffs = schedule(&a, &[2.0, 4.0, 8.0, 16.0, 32.0]);
    let tol = 1e-5 * Store::open(&a).unwrap().manifest.stats.bbox_diagonal();
    decompose_gaussian(&a, &cutoffs, 2, 8192, None);
    decompose_gaussian(&b, &cutoffs, 2, 8192, Some(tol));
    let specs = ["r=1-2", "w=3-4", "f=approx", "all=1-5+approx", "alt=1+3+5"];
    let (oa, ob) = (dir.path().join("oa"), dir.path().join("ob"));
    bands_of(&a, &oa, &specs);
    bands_of(&b, &ob, &specs);
    let mut worst = 0.0f64;
    for (band, cols) in [
        ("r", &["dx", "dy", "dz"][..]),
        ("w", &["dx", "dy", "dz"][..]),
        ("alt", &["dx", "dy", "dz"][..]),
        ("f", &["x", "y", "z"][..]),
        ("all", &["x", "y", "z"][..]),
    ] {
        let (ta, tb) = (
            read_ply_table(&oa.join(format!("{band}.ply"))),
            read_ply_table(&ob.join(format!("{band}.ply"))),
        );
        for c in cols {
            for (x, y) in ta.col(c).iter().zip(tb.col(c)) {
                worst = worst.max((x - y).abs() / tol);
            }
        }
    }
    assert!(worst <= 1.0, "worst error {worst} T");
    assert!(worst > 0.01, "details were quantised ({worst} T)");
}

#[test]
fn gaussian_options_are_checked_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 41).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    for (args, code_want, msg) in [
        (&["--cutoffs", "0.1,0.2"][..], 2, "needs --scheme gaussian"),
        (
            &["--scheme", "gaussian", "--cutoffs", "0.2,0.1"],
            2,
            "positive and increasing",
        ),
        (
            &[
                "--scheme",
                "gaussian",
                "--cutoffs",
                "0.1,0.2",
                "--levels",
                "3",
            ],
            2,
            "one level per cut-off",
        ),
        (&["--scheme", "gaussian", "--step", "0.5"], 2, "relax only"),
        (
            &["--scheme", "gaussian", "--units", "ft"],
            2,
            "unknown unit",
        ),
    ] {
        let mut a = vec!["decompose", p(&s)];
        a.extend(args);
        let (code, _, err) = run(&a);
        assert_eq!(code, code_want, "{args:?}: {err}");
        assert!(err.contains(msg), "{args:?}: {err}");
        assert!(!s.join("levels").join("decomp.mb").exists(), "{args:?}");
    }
    // The default schedule: the ISO series from ten edges (~0.5 mm here) to
    // the mesh's size (2.8 mm).
    let (code, _, err) = run(&["--quiet", "decompose", p(&s), "--scheme", "gaussian"]);
    assert_eq!(code, 0, "{err}");
    let d = meshbands::store::read_decomposition(&s.join("levels").join("decomp.mb"), 0).unwrap();
    assert_eq!(
        d.scheme,
        Scheme::Gaussian {
            cutoffs: vec![0.8, 2.5],
            units: LengthUnit::Mm
        }
    );
    // A mesh of fewer than ten edges across has no default schedule.
    let coarse = synth_mesh(Surface::Saddle, |c| c.grid = 7).mesh;
    let cp = dir.path().join("c.ply");
    write_mesh(&cp, &coarse);
    let c = dir.path().join("c.store");
    let (code, _, err) = run(&["-q", "import", p(&cp), "-o", p(&c), "--units", "um"]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&["decompose", p(&c), "--scheme", "gaussian"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no ISO cut-off fits") && err.contains("give --cutoffs"),
        "{err}"
    );
    // The unit is the store's: a decompose cannot change it.
    let (code, _, err) = run(&["decompose", p(&c), "--scheme", "gaussian", "--units", "mm"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("the store's unit is um"), "{err}");
    assert!(!c.join("levels").join("decomp.mb").exists());
    // Rim rows have no length scale: refused.
    let rim = import_into(dir.path(), "rim", &mesh, BoundaryPolicy::Rim);
    let (code, _, err) = run(&[
        "decompose",
        p(&rim),
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.5",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--boundary rim"), "{err}");
    // Uniform weights have no metric: refused.
    let ply = dir.path().join("s.ply");
    let u = dir.path().join("u");
    let (code, _, err) = run(&[
        "--quiet",
        "import",
        p(&ply),
        "-o",
        p(&u),
        "--weights",
        "uniform",
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&[
        "decompose",
        p(&u),
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.5",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("cotangent weights"), "{err}");
}

#[test]
fn wavelength_bands_are_the_levels_of_their_cut_offs() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    let (code, _, err) = run(&[
        "--quiet",
        "decompose",
        p(&s),
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.08,0.25,0.8,2.5",
    ]);
    assert_eq!(code, 0, "{err}");
    let (by_mm, by_level) = (dir.path().join("mm"), dir.path().join("lv"));
    let mm = bands_of(&s, &by_mm, &["r=<0.25", "w=250um-0.8mm", "f=>0.8"]);
    bands_of(&s, &by_level, &["r=1-2", "w=3", "f=4+approx"]);
    // The grammar without shell metacharacters names the same bands.
    let by_dots = dir.path().join("dots");
    bands_of(&s, &by_dots, &["r=..0.25mm", "w=250um..0.8mm", "f=0.8mm.."]);
    for f in ["r.ply", "w.ply", "f.ply"] {
        assert!(
            read_ply_table(&by_mm.join(f)).rows == read_ply_table(&by_level.join(f)).rows,
            "{f}"
        );
        assert!(
            read_ply_table(&by_dots.join(f)).rows == read_ply_table(&by_level.join(f)).rows,
            "{f}"
        );
    }
    let passbands: Vec<_> = mm
        .bands
        .iter()
        .map(|b| b.wavelengths.map(|w| (w.from, w.to)))
        .collect();
    assert_eq!(
        passbands,
        [
            Some((0.0, Some(0.25))),
            Some((0.25, Some(0.8))),
            Some((0.8, None))
        ]
    );
    // The table shows the mapping; unknown limits list the schedule.
    let (code, out, err) = run(&["bands", p(&s), "--band", "w=0.25-0.8", "-o", p(&by_mm)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("0.25mm..0.8mm") && out.contains(" 3 "),
        "{out}"
    );
    // A limit that is not a cut-off is added (tests/reband.rs), unless it
    // cannot be: then nothing is.
    for (spec, code_want, msg) in [
        (
            "w=0.3-5000",
            1,
            "0.3, 5000 mm cannot be added to this store's cut-offs (0.08, 0.25, 0.8, 2.5 mm)",
        ),
        ("w=0.8-0.25", 2, "empty or backwards"),
        ("w=0.8-x", 2, "not a wavelength"),
    ] {
        let (code, _, err) = run(&[
            "bands",
            p(&s),
            "--band",
            spec,
            "-o",
            p(&dir.path().join("x")),
        ]);
        assert_eq!(code, code_want, "{spec}: {err}");
        assert!(
            err.contains(msg) && (code == 2 || err.contains(p(&s))),
            "{spec}: {err}"
        );
    }
    assert!(!dir.path().join("x").exists(), "nothing written");
    // A relax store has no schedule to map onto.
    let r = import_into(dir.path(), "r", &mesh, BoundaryPolicy::Free);
    decompose_store(&r, 8, 2, 8192);
    let (code, _, err) = run(&[
        "bands",
        p(&r),
        "--band",
        "r=<0.8",
        "-o",
        p(&dir.path().join("y")),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--scheme gaussian"), "{err}");
}

#[test]
fn info_shows_the_schedule_and_each_levels_measured_cut_off() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let g = import_into(dir.path(), "g", &mesh, BoundaryPolicy::Free);
    let cutoffs = schedule(&g, &[12.0, 24.0]);
    decompose_gaussian(&g, &cutoffs, 2, 8192, None);
    // Without --measure, info only describes: the schedule, nothing measured.
    let (code, out, err) = run(&["info", p(&g), "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let rows = v["cutoffs"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{out}");
    for (row, want) in rows.iter().zip(&cutoffs) {
        assert_eq!(row["scheduled"].as_f64().unwrap(), *want);
        assert!(row["measured"].is_null(), "{out}");
    }
    let (code, out, err) = run(&["info", p(&g), "--json", "--measure"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let rows = v["cutoffs"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{out}");
    for (row, want) in rows.iter().zip(&cutoffs) {
        let (s, m) = (
            row["scheduled"].as_f64().unwrap(),
            row["measured"].as_f64().unwrap(),
        );
        assert_eq!(s, *want);
        assert!((m / s - 1.0).abs() < 0.02, "measured {m} for {s}");
    }
    let (code, out, _) = run(&["info", p(&g), "--measure"]);
    assert_eq!(code, 0);
    assert!(out.contains("cut-offs") && out.contains(" mm"), "{out}");
    // relax: measured, about 3.37 mean edges times √level.
    let r = import_into(dir.path(), "r", &mesh, BoundaryPolicy::Free);
    decompose_store(&r, 8, 2, 8192);
    let h = Store::open(&r).unwrap().manifest.stats.mean_edge_length;
    let (_, out, _) = run(&["info", p(&r), "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["cutoffs"].as_array().unwrap().is_empty(), "{out}");
    let (_, out, _) = run(&["info", p(&r), "--json", "--measure"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let rows = v["cutoffs"].as_array().unwrap();
    assert_eq!(rows.len(), 8);
    let m8 = rows[7]["measured"].as_f64().unwrap();
    assert!(rows[7]["scheduled"].is_null());
    assert!((m8 / (h * 8f64.sqrt()) - 3.37).abs() < 0.1, "{m8} vs h {h}");
}

/// `mesh` with one extra vertex `eps` (relative to the mean edge) inside
/// the first triangle at its first corner, the triangle split in three.
fn with_near_duplicate(mesh: &meshbands::mesh::Mesh, eps: f64) -> meshbands::mesh::Mesh {
    let view = mesh.faces.view();
    let t0 = view.face(0).to_vec();
    let (a, b, c) = (t0[0] as usize, t0[1] as usize, t0[2] as usize);
    let p = &mesh.positions;
    let h = (0..3)
        .map(|k| (p[b][k] - p[a][k]).powi(2))
        .sum::<f64>()
        .sqrt();
    let mut out = mesh.clone();
    // Towards the triangle's centroid, so the point lies inside it.
    let q: [f64; 3] = std::array::from_fn(|k| {
        let centroid = (p[a][k] + p[b][k] + p[c][k]) / 3.0;
        p[a][k] + eps * h * (centroid - p[a][k]) / h
    });
    out.positions.push(q);
    let v = (out.positions.len() - 1) as u32;
    let mut faces = meshbands::mesh::FaceBuf::new();
    faces.push(&[t0[0], t0[1], v]);
    faces.push(&[t0[1], t0[2], v]);
    faces.push(&[t0[2], t0[0], v]);
    for f in 1..view.len() {
        faces.push(view.face(f));
    }
    out.faces = faces;
    out
}

#[test]
fn a_near_duplicate_vertex_does_not_set_the_cost_of_the_whole_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let clean = synth_mesh(Surface::Plane, |c| c.grid = 40).mesh;
    let dup = with_near_duplicate(&clean, 1e-6);
    let mut passes = Vec::new();
    for (name, mesh) in [("clean", &clean), ("dup", &dup)] {
        let s = import_into(dir.path(), name, mesh, BoundaryPolicy::Free);
        let cfg = DecomposeConfig {
            levels: 2,
            threads: Some(2),
            scheme: Scheme::Gaussian {
                cutoffs: schedule(&s, &[5.0, 10.0]),
                units: LengthUnit::Mm,
            },
            ..Default::default()
        };
        passes.push(decompose(&s, &cfg, &Silent).unwrap().passes);
        let out = dir.path().join(format!("{name}-out"));
        bands_of(&s, &out, &["all=1-2+approx"]);
        let got = read_ply_table(&out.join("all.ply")).vec3("x", "y", "z");
        let worst = got
            .iter()
            .zip(&mesh.positions)
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        assert!(worst <= 1e-12 * 3.0, "{name}: reconstruction {worst:e}");
    }
    // Uncapped, the vertex's scale (1e12 × a grid row's) made it ~270×.
    assert!(
        passes[1] <= 8 * passes[0],
        "passes clean {} vs near-duplicate {}",
        passes[0],
        passes[1]
    );
}

#[test]
fn fixed_rows_keep_their_value_exactly_under_the_heat_kernel() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 41).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Fixed);
    decompose_gaussian(&s, &schedule(&s, &[3.0, 9.0]), 2, 8192, None);
    let store = Store::open(&s).unwrap();
    let csr = store.csr().unwrap();
    let approx = meshbands::store::ValuesFile::open(&store.paths.approx()).unwrap();
    let (input, last) = (store.values.values(), approx.values());
    let mut fixed = 0;
    for i in 0..store.vertex_count() {
        if csr.row_ptr()[i] == csr.row_ptr()[i + 1] {
            fixed += 1;
            assert_eq!(input[3 * i..3 * i + 3], last[3 * i..3 * i + 3], "row {i}");
        }
    }
    assert_eq!(fixed, 160, "the 41×41 grid's rim");
}

#[test]
fn a_refused_extension_leaves_the_schedule_as_it_was() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 41).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    let dm = s.join("levels").join("decomp.mb");
    let q = ["--quiet", "decompose", p(&s), "--scheme", "gaussian"];
    let with = |extra: &[&str]| {
        let mut a = q.to_vec();
        a.extend(extra);
        run(&a)
    };
    let (code, _, err) = with(&["--cutoffs", "0.2,0.4", "--tolerance", "1e-4"]);
    assert_eq!(code, 0, "{err}");
    let before = std::fs::read(&dm).unwrap();
    // More levels on quantised details would break their bound.
    let (code, _, err) = with(&["--cutoffs", "0.2,0.4,0.8", "--tolerance", "1e-4"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("break that bound"), "{err}");
    let (code, _, err) = with(&["--cutoffs", "0.2,0.4,0.8"]);
    assert_eq!(code, 1, "{err}");
    assert_eq!(std::fs::read(&dm).unwrap(), before, "decomp.mb untouched");
    let (code, _, err) = run(&[
        "decompose",
        p(&s),
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.2,0.4",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("nothing to do"), "{err}");
    // A cut-off in the wrong unit is refused before anything is written.
    let t = import_into(dir.path(), "t", &mesh, BoundaryPolicy::Free);
    let (code, _, err) = run(&[
        "decompose",
        p(&t),
        "--scheme",
        "gaussian",
        "--cutoffs",
        "5000",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("is --units right?"), "{err}");
    assert!(!t.join("levels").join("decomp.mb").exists());
    assert!(
        !t.join("levels").join("cheb-0.mb").exists()
            && !s.join("levels").join("cheb-0.mb").exists()
    );
}

#[test]
fn run_refuses_what_decompose_or_bands_would_before_importing() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("plane.ply");
    write_mesh(&mesh, &synth_mesh(Surface::Plane, |c| c.grid = 16).mesh);
    let out = dir.path().join("out");
    // Limits that are not cut-offs are added (tests/reband.rs).
    for (args, code_want, msg) in [
        (vec!["--band", "r=1-20"], 2, "at most 15 levels"),
        (vec!["--band", "r=..8"], 2, "plain integers are levels"),
        (vec!["--boundary", "rim"], 2, "--boundary rim"),
    ] {
        let mut all = vec!["-q", "run", p(&mesh), "-o", p(&out), "--scheme", "gaussian"];
        all.extend(&args);
        let (code, _, err) = run(&all);
        assert_eq!(code, code_want, "{args:?}: {err}");
        assert!(err.contains(msg), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    let (code, _, err) = run(&["-q", "run", p(&mesh), "-o", p(&out), "--band", "r=..0.8mm"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--scheme gaussian"), "{err}");
    assert!(!out.exists());
}

#[test]
fn decompose_without_scheme_options_uses_the_recorded_scheme() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Plane, |c| c.grid = 24).mesh;
    let g = import_into(dir.path(), "g", &mesh, BoundaryPolicy::Free);
    let (code, _, err) = run(&[
        "-q",
        "decompose",
        p(&g),
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.25,0.8",
    ]);
    assert_eq!(code, 0, "{err}");
    let decomp = std::fs::read(g.join("levels/decomp.mb")).unwrap();
    let (code, _, err) = run(&["decompose", p(&g)]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("nothing to do"), "{err}");
    assert_eq!(std::fs::read(g.join("levels/decomp.mb")).unwrap(), decomp);
    // An option given is still checked against the record.
    let (code, _, err) = run(&["decompose", p(&g), "--scheme", "relax"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("store was decomposed with gaussian"), "{err}");
    // relax: the recorded step extends the store.
    let r = import_into(dir.path(), "r", &mesh, BoundaryPolicy::Free);
    let (code, _, err) = run(&["-q", "decompose", p(&r), "--levels", "2", "--step", "0.5"]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&["-q", "decompose", p(&r), "--levels", "3"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(Store::open(&r).unwrap().approx().unwrap().unwrap().level, 3);
}

#[test]
fn gaussian_levels_log_their_cut_offs_in_the_stores_unit() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("saddle.ply");
    let (code, _, err) = run(&["-q", "synth", "saddle", "--grid", "40", "-o", p(&mesh)]);
    assert_eq!(code, 0, "{err}");
    // A store of the saddle in um, decomposed with the gaussian `cutoffs`.
    let decomposed = |name: &str, cutoffs: &str| {
        let store = dir.path().join(name);
        let (code, _, err) = run(&["-q", "import", p(&mesh), "-o", p(&store), "--units", "um"]);
        assert_eq!(code, 0, "{err}");
        let args = [
            "decompose",
            p(&store),
            "--scheme",
            "gaussian",
            "--cutoffs",
            cutoffs,
        ];
        run(&args)
    };
    // 250 nm is shown as it is in the store's unit, um.
    let (code, _, err) = decomposed("s", "250nm,0.8um");
    assert_eq!(code, 0, "{err}");
    for level in ["level 1: cut-off 0.25 um, ", "level 2: cut-off 0.8 um, "] {
        let line = err
            .lines()
            .find(|l| l.contains(level))
            .unwrap_or_else(|| panic!("no `{level}` in {err}"));
        assert!(
            line.contains(" passes (spectral bound ") && line.ends_with(" per um²)"),
            "{line}"
        );
    }
    // The refusal of a cut-off too long for the mesh says it with units.
    let (code, _, err) = decomposed("t", "1mm");
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("a cut-off of 1 mm is more than 10 times"),
        "{err}"
    );
    assert!(err.contains(" um, the bounding-box diagonal)"), "{err}");
}
