//! The core pipeline end to end: reconstruction, determinism, resumption,
//! faults and the errors users see.

use std::path::Path;

use meshbands::bands::{BandsConfig, bands};
use meshbands::progress::Silent;
use meshbands::store::Store;
use meshbands::synth::Surface;
use meshbands::vocab::BoundaryPolicy;

use crate::util::*;

fn run_bands(
    store: &Path,
    out: &Path,
    specs: &[&str],
    threads: usize,
) -> meshbands::bands::Summary {
    let cfg = BandsConfig {
        bands: specs.iter().map(|s| s.to_string()).collect(),
        threads: Some(threads),
        ..Default::default()
    };
    bands(store, out, &cfg, &Silent).expect("bands")
}

#[test]
fn all_levels_plus_approximation_give_the_input_back() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("saddle", synth_mesh(Surface::Saddle, |_| {}).mesh),
        ("sphere", synth_mesh(Surface::Sphere, |_| {}).mesh),
        ("eggbox", synth_mesh(Surface::Eggbox, |_| {}).mesh),
        (
            "irregular",
            synth_mesh(Surface::Plane, |c| c.irregular = true).mesh,
        ),
        ("awkward", awkward_mesh()),
    ];
    for (name, mesh) in cases {
        let store = import_into(dir.path(), name, &mesh, BoundaryPolicy::Free);
        decompose_store(&store, 32, 2, 4096);
        let out = dir.path().join(format!("{name}-out"));
        run_bands(&store, &out, &["all=1-32+approx"], 2);
        let t = read_ply_table(&out.join("all.ply"));
        let got = t.vec3("x", "y", "z");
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
        let faces: Vec<Vec<u32>> = (0..mesh.faces.len())
            .map(|f| mesh.faces.view().face(f).to_vec())
            .collect();
        assert_eq!(t.faces, faces, "{name}: faces as in the input");
    }
}

#[test]
fn results_are_bitwise_identical_for_any_threads_and_chunk_rows() {
    let dir = tempfile::tempdir().unwrap();
    // 400² = 160000 vertices: three frames, so windows of frames run in parallel.
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 400).mesh;
    let base = import_into(dir.path(), "base", &mesh, BoundaryPolicy::Free);
    let runs = [(1usize, 8192usize), (2, 1000), (2, 65536), (3, 777)];
    let mut level_files = Vec::new();
    let mut outputs = Vec::new();
    for (k, &(threads, chunk)) in runs.iter().enumerate() {
        let store = dir.path().join(format!("s{k}"));
        copy_dir(&base, &store);
        decompose_store(&store, 6, threads, chunk);
        level_files.push(files_of(&store.join("levels")));
        let out = dir.path().join(format!("o{k}"));
        run_bands(&store, &out, &[], threads);
        outputs.push(["roughness.ply", "waviness.ply", "form.ply"].map(|f| {
            read_ply_table(&out.join(f))
                .rows
                .iter()
                .flatten()
                .map(|v| v.to_bits())
                .collect::<Vec<u64>>()
        }));
    }
    for k in 1..runs.len() {
        assert!(
            level_files[k] == level_files[0],
            "level files differ for {:?}",
            runs[k]
        );
        assert!(
            outputs[k] == outputs[0],
            "band files differ for {:?}",
            runs[k]
        );
    }
}

#[test]
fn translating_the_input_by_1000_changes_no_band_by_more_than_1e9_edge() {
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
    for s in [&a, &b] {
        decompose_store(s, 32, 2, 8192);
    }
    let (oa, ob) = (dir.path().join("oa"), dir.path().join("ob"));
    run_bands(&a, &oa, &[], 2);
    run_bands(&b, &ob, &[], 2);
    assert_moved_bands_agree(
        &oa,
        &ob,
        edge,
        &[
            ("roughness", &["dx", "dy", "dz", "height"], 0.0),
            ("waviness", &["dx", "dy", "dz", "height"], 0.0),
            ("form", &["x", "y", "z"], 1000.0),
        ],
    );
}

#[test]
fn a_killed_decompose_resumes_to_the_same_bits_as_a_clean_run() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 300).mesh;
    let base = import_into(dir.path(), "base", &mesh, BoundaryPolicy::Free);
    let clean = dir.path().join("clean");
    let killed = dir.path().join("killed");
    copy_dir(&base, &clean);
    copy_dir(&base, &killed);
    decompose_store(&clean, 120, 2, 8192);

    let args = [
        "--quiet",
        "decompose",
        p(&killed),
        "--levels",
        "120",
        "--threads",
        "2",
    ];
    kill_decompose_at(&args, &killed, &[5, 35, 65]);
    // On a fast machine the last kill may land after the run finished; the
    // earlier kills still exercised resumption, and the comparison holds.
    if killed.join("levels").join("approx.mb").exists() {
        eprintln!("resume test: the last kill came after the run had finished");
    }
    let (code, _, err) = run(&["--quiet", "decompose", p(&killed), "--levels", "120"]);
    assert_eq!(code, 0, "{err}");
    assert_resumed_like_clean(&clean, &killed, "relax");
}

#[test]
fn decompose_again_does_nothing_and_a_larger_n_extends_bitwise() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Sphere, |_| {}).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    let t = dir.path().join("t");
    copy_dir(&s, &t);
    decompose_store(&s, 10, 2, 8192);
    let before = files_of(&s.join("levels"));
    let (code, _, err) = run(&["decompose", p(&s), "--levels", "10"]);
    assert_eq!(code, 0);
    assert!(err.contains("nothing to do"), "{err}");
    assert!(files_of(&s.join("levels")) == before);
    decompose_store(&s, 16, 1, 100);
    decompose_store(&t, 16, 2, 8192);
    assert!(files_of(&s.join("levels")) == files_of(&t.join("levels")));
    let (code, _, err) = run(&["decompose", p(&s), "--levels", "8"]);
    assert_eq!(code, 1);
    assert!(err.contains("already has 16 levels"), "{err}");
}

#[test]
fn bands_reads_only_the_levels_it_selects() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Eggbox, |_| {}).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    decompose_store(&s, 32, 2, 8192);
    let full = dir.path().join("full");
    run_bands(&s, &full, &["r=1-2", "f=approx"], 2);
    for l in 3..=32 {
        std::fs::remove_file(s.join("levels").join(format!("detail-{l:04}.mbl"))).unwrap();
    }
    let part = dir.path().join("part");
    run_bands(&s, &part, &["r=1-2", "f=approx"], 2);
    for f in ["r.ply", "f.ply"] {
        assert_eq!(
            read_ply_table(&full.join(f)).rows,
            read_ply_table(&part.join(f)).rows,
            "{f}"
        );
    }
    let (code, _, err) = run(&[
        "bands",
        p(&s),
        "--band",
        "w=3-30",
        "-o",
        p(&dir.path().join("w")),
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("detail-0003.mbl"), "{err}");
}

/// form.mb is a checksummed cache, not made durable: a torn one (a power
/// loss after its rename) or a missing one gives the same bands, computed
/// again, and the next decompose writes it again.
#[test]
fn a_torn_or_missing_form_file_gives_the_same_bands() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    decompose_store(&s, 4, 2, 8192);
    let store = Store::open(&s).unwrap();
    assert!(meshbands::geometry::open_form_geometry(&store, 4).is_some());
    let want = dir.path().join("want");
    run_bands(&s, &want, &["r=1-2", "w=3-4"], 2);
    let form = s.join("levels").join("form.mb");
    let good = std::fs::read(&form).unwrap();
    let mut torn = good.clone();
    // The sign byte of a normal component: read as is, it would flip a
    // height.
    torn[64 + 8 * 4 * 10 + 7] ^= 0x80;
    std::fs::write(&form, &torn).unwrap();
    assert!(meshbands::geometry::open_form_geometry(&store, 4).is_none());
    let got = dir.path().join("torn");
    run_bands(&s, &got, &["r=1-2", "w=3-4"], 2);
    std::fs::remove_file(&form).unwrap();
    let gone = dir.path().join("gone");
    run_bands(&s, &gone, &["r=1-2", "w=3-4"], 2);
    for f in ["r.ply", "w.ply"] {
        let w = read_ply_table(&want.join(f)).rows;
        assert_eq!(w, read_ply_table(&got.join(f)).rows, "{f}, torn form.mb");
        assert_eq!(w, read_ply_table(&gone.join(f)).rows, "{f}, no form.mb");
    }
    drop(store);
    decompose_store(&s, 4, 2, 8192);
    assert_eq!(std::fs::read(&form).unwrap(), good, "written again");
}

#[test]
fn a_damaged_level_file_is_named_with_its_frame_and_other_bands_still_work() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    decompose_store(&s, 8, 2, 8192);
    let lvl = s.join("levels").join("detail-0005.mbl");
    let mut bytes = std::fs::read(&lvl).unwrap();
    // Frame 0 is over 64 KiB, so it starts on the first page boundary.
    bytes[4096 + 200] ^= 0x10;
    std::fs::write(&lvl, &bytes).unwrap();
    let out = dir.path().join("o");
    let (code, _, err) = run(&["--quiet", "bands", p(&s), "--band", "w=3-6", "-o", p(&out)]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("detail-0005.mbl") && err.contains("frame 0"),
        "{err}"
    );
    assert_eq!(
        err.trim().lines().count(),
        1,
        "one line (with --quiet): {err}"
    );
    assert!(!out.join("w.ply").exists(), "no output that looks complete");
    let (code, _, err) = run(&["--quiet", "bands", p(&s), "--band", "r=1-2", "-o", p(&out)]);
    assert_eq!(code, 0, "{err}");
    // Truncation is caught when the file is opened.
    std::fs::write(&lvl, &bytes[..bytes.len() / 2]).unwrap();
    let (code, _, err) = run(&["--quiet", "bands", p(&s), "--band", "w=3-6", "-o", p(&out)]);
    assert_eq!(code, 1);
    assert!(err.contains("detail-0005.mbl"), "{err}");
}

#[test]
fn a_csr_with_a_column_out_of_range_is_named_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |_| {}).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    let (rows, nnz) = {
        let store = Store::open(&s).unwrap();
        let csr = store.csr().unwrap();
        (csr.rows(), csr.cols().len())
    };
    let (off, _) = meshbands::store::section_offsets(&[8 * (rows + 1), 4 * nnz, 8 * nnz]);
    let path = s.join("csr.mb");
    let mut bytes = std::fs::read(&path).unwrap();
    let at = off[1] + 4 * (nnz / 2);
    bytes[at..at + 4].copy_from_slice(&(rows as u32).to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    // The body checksum finds the damage first.
    let (code, _, err) = run(&["--quiet", "decompose", p(&s), "--levels", "2"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("csr.mb") && err.contains("checksum mismatch"),
        "{err}"
    );
    // A store without body checksums (an older release's): the operator's
    // own check names the entry.
    bytes[48..56].fill(0);
    let crc = crc32fast::hash(&bytes[0..60]);
    bytes[60..64].copy_from_slice(&crc.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let (code, _, err) = run(&["--quiet", "decompose", p(&s), "--levels", "2"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("csr.mb") && err.contains(&format!("entry {}", nnz / 2)),
        "{err}"
    );
}

#[test]
fn a_second_decompose_on_a_locked_store_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Sphere, |_| {}).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    let store = Store::open(&s).unwrap();
    let lock = meshbands::store::lock::lock_store(&store.paths.root).unwrap();
    let (code, _, err) = run(&["decompose", p(&s), "--levels", "4"]);
    assert_eq!(code, 1);
    assert!(err.contains("locked"), "{err}");
    // Nor does import --force replace the store under a running decompose.
    let ply = dir.path().join("s.ply");
    let before = std::fs::read(s.join("csr.mb")).unwrap();
    let (code, _, err) = run(&[
        "import",
        p(&ply),
        "-o",
        p(&s),
        "--force",
        "--boundary",
        "fixed",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("locked"), "{err}");
    assert_eq!(
        std::fs::read(s.join("csr.mb")).unwrap(),
        before,
        "store untouched"
    );
    drop(lock);
    let (code, _, err) = run(&["--quiet", "decompose", p(&s), "--levels", "4"]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn bad_band_specs_are_refused_before_any_output() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Sphere, |_| {}).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    let out = dir.path().join("o");
    let (code, _, err) = run(&["bands", p(&s), "-o", p(&out)]);
    assert_eq!(code, 1);
    assert!(err.contains("not decomposed"), "{err}");
    decompose_store(&s, 8, 2, 8192);
    for (spec, code_want, msg) in [
        ("r=1-9", 1, "level 9 is not decomposed"),
        ("r=", 2, "empty SPEC"),
        ("r=1-3+2-4", 2, "appears twice"),
        ("r", 2, "NAME=SPEC"),
        ("r=1-x", 2, "not a level"),
    ] {
        let (code, _, err) = run(&["bands", p(&s), "--band", spec, "-o", p(&out)]);
        assert_eq!(code, code_want, "{spec}: {err}");
        assert!(err.contains(msg), "{spec}: {err}");
        assert!(
            !out.exists() || std::fs::read_dir(&out).unwrap().count() == 0,
            "{spec}: output written"
        );
    }
    let (code, _, err) = run(&[
        "bands",
        p(&s),
        "--band",
        "a=1",
        "--band",
        "a=2",
        "-o",
        p(&out),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("given twice"), "{err}");
    // Different bands may share levels.
    let (code, _, err) = run(&[
        "--quiet",
        "bands",
        p(&s),
        "--band",
        "a=1-3",
        "--band",
        "b=2-5",
        "-o",
        p(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["unused_levels"], serde_json::json!([6, 7, 8]));
}

#[test]
fn a_scalar_field_is_relaxed_and_written_under_its_own_name() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_mesh(Surface::Saddle, |c| c.grid = 41);
    let ply = dir.path().join("s.ply");
    meshbands::synth::write(&s, &ply).unwrap();
    let store = dir.path().join("s.store");
    let (code, _, err) = run(&[
        "--quiet",
        "import",
        p(&ply),
        "-o",
        p(&store),
        "--field",
        "rough_z",
    ]);
    assert_eq!(code, 0, "{err}");
    decompose_store(&store, 8, 2, 8192);
    let out = dir.path().join("o");
    let summary = run_bands(&store, &out, &["all=1-8+approx", "r=1-2"], 2);
    let all = read_ply_table(&out.join("all.ply"));
    let field: Vec<f64> = s.rough.iter().map(|r| r[2]).collect();
    let worst = all
        .col("rough_z")
        .iter()
        .zip(&field)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-15, "scalar reconstruction error {worst:e}");
    // Geometry is the input's, untouched by relaxation.
    let xyz = all.vec3("x", "y", "z");
    assert!(
        xyz.iter()
            .zip(&s.mesh.positions)
            .all(|(a, b)| (0..3).all(|k| (a[k] - b[k]).abs() < 1e-12))
    );
    let r = read_ply_table(&out.join("r.ply"));
    assert_eq!(r.names, ["x", "y", "z", "rough_z", "quality", "edge"]);
    assert_eq!(summary.field, "rough_z");
    assert!(summary.bands[1].parameters.unwrap().sq > 0.0);
}

/// Every check of a decompose comes before its first write: a refused call
/// (no levels; a tolerance too small for the values) leaves the store as
/// import made it, so a different decomposition can still be asked for.
#[test]
fn a_refused_decompose_leaves_the_store_as_it_was() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 31).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Fixed);
    // Everything but the lock file, which taking the lock creates.
    let contents = |root: &Path| {
        let mut all = Vec::new();
        let mut dirs = vec![root.to_path_buf()];
        while let Some(d) = dirs.pop() {
            for e in std::fs::read_dir(&d).unwrap().flatten() {
                let rel = e.path().strip_prefix(root).unwrap().display().to_string();
                if e.path().is_dir() {
                    all.push((rel, Vec::new()));
                    dirs.push(e.path());
                } else if rel != "lock" {
                    all.push((rel, std::fs::read(e.path()).unwrap()));
                }
            }
        }
        all.sort();
        all
    };
    let before = contents(&s);
    // The CLI refuses no levels as a usage error; the library refuses it too.
    let none = meshbands::relax::DecomposeConfig {
        levels: 0,
        ..Default::default()
    };
    let err = meshbands::relax::decompose(&s, &none, &Silent).unwrap_err();
    assert!(err.to_string().contains(p(&s)), "{err}");
    assert!(contents(&s) == before, "no levels wrote nothing");
    for args in [
        &["decompose", p(&s), "--levels", "4", "--tolerance", "1e-16"][..],
        &["decompose", p(&s), "--levels", "4", "--step", "1.5"],
    ] {
        let (code, _, err) = run(args);
        assert_ne!(code, 0, "{args:?} is refused");
        // A usage error (exit 2) names the option; a refusal the store.
        assert!(code == 2 || err.contains(p(&s)), "{err}");
        assert!(contents(&s) == before, "{args:?} wrote nothing");
    }
    let (code, _, err) = run(&["-q", "decompose", p(&s), "--scheme", "gaussian"]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&["-q", "bands", p(&s), "-o", p(&dir.path().join("b"))]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn threads_beyond_four_per_core_are_refused_on_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Plane, |c| c.grid = 41).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Free);
    let max = meshbands::max_threads();
    assert_eq!(
        max,
        meshbands::MAX_THREADS_PER_CORE * std::thread::available_parallelism().unwrap().get()
    );
    let (out, ply) = (dir.path().join("o"), dir.path().join("s.ply"));
    let too_many = (max + 1).to_string();
    let commands: [&[&str]; 3] = [
        &["decompose", p(&s), "--levels", "2"],
        &["bands", p(&s), "-o", p(&out)],
        &["run", p(&ply), "-o", p(&out), "--levels", "2"],
    ];
    for args in commands {
        for threads in [too_many.as_str(), "100000"] {
            let mut a = args.to_vec();
            a.extend(["--threads", threads]);
            let (code, _, err) = run(&a);
            assert_eq!(code, 2, "{a:?}: {err}");
            assert!(
                err.contains(&format!("'{threads}' for '--threads")) && err.contains("allowed"),
                "{err}"
            );
        }
    }
    assert!(!out.exists(), "output written");
    assert!(!s.join("levels").join("decomp.mb").exists(), "decomposed");
    // The library refuses too; the most allowed works.
    let cfg = |threads| meshbands::relax::DecomposeConfig {
        levels: 2,
        threads: Some(threads),
        ..Default::default()
    };
    let e = meshbands::relax::decompose(&s, &cfg(max + 1), &Silent).unwrap_err();
    assert!(e.to_string().contains("more than the"), "{e}");
    meshbands::relax::decompose(&s, &cfg(max), &Silent).unwrap();
    run_bands(&s, &out, &[], max);
}

#[test]
fn a_closed_stdout_ends_every_command_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mesh = synth_mesh(Surface::Plane, |c| c.grid = 41).mesh;
    let s = import_into(d, "s", &mesh, BoundaryPolicy::Free);
    decompose_store(&s, 4, 2, 8192);
    let (ply, out, tr) = (d.join("s.ply"), d.join("o"), d.join("tr"));
    let commands: [&[&str]; 5] = [
        &["info", p(&s)],
        &["info", "--json", p(&s)],
        &["bands", p(&s), "-o", p(&out)],
        &["run", p(&ply), "-o", p(&out), "--levels", "2"],
        &["transmission", "--levels", "2", "-o", p(&tr)],
    ];
    for args in commands {
        // The reading end is closed before the command starts, so its
        // first write to stdout fails.
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let done = bin().args(args).stdout(writer).output().unwrap();
        let err = String::from_utf8_lossy(&done.stderr);
        assert_eq!(done.status.code(), Some(0), "{args:?}: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("error"),
            "{args:?}: {err}"
        );
    }
    assert!(tr.join("transmission.csv").exists() && out.join("summary.json").exists());
}
