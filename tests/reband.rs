//! Re-banding a `gaussian` store: a cut-off its schedule lacks, added by
//! `decompose --add-cutoffs` or by a band that names it, gives the levels
//! and bands of a fresh decomposition whose schedule has it; a kill at any
//! point leaves a store that verifies and reads to the bands of before or
//! after; the store's lock and quantised details are respected.

use std::path::{Path, PathBuf};

use meshbands::bands::{BandsConfig, bands};
use meshbands::progress::Silent;
use meshbands::relax::add_cutoffs;
use meshbands::store::Store;
use meshbands::synth::Surface;
use meshbands::vocab::{BoundaryPolicy, Scheme};

use crate::util::*;

/// Decomposes `store` (in mm) with the cut-offs `mm` on two threads.
fn decompose_mm(store: &Path, mm: &[f64], tolerance: Option<f64>) {
    decompose_gaussian_mm(store, mm, 2, tolerance);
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

/// The band PLY bodies and summary (`--band` by levels and on the
/// store's cut-offs, so that nothing is added) of `store`, written to `out`.
fn bands_bytes(store: &Path, out: &Path) -> Vec<(String, Vec<u8>)> {
    let mm = schedule(store);
    all_bands(store, out, &mm);
    files_of(out)
        .into_iter()
        .filter(|(n, _)| n.ends_with(".ply"))
        .map(|(n, b)| {
            let body = ply_body(&n, &b).to_vec();
            (n, body)
        })
        .collect()
}

/// A store's schedule and the band bodies it reads to.
struct Reading {
    schedule: Vec<f64>,
    bands: Vec<(String, Vec<u8>)>,
}

impl Reading {
    fn of(store: &Path, out: &Path) -> Reading {
        Reading {
            schedule: schedule(store),
            bands: bands_bytes(store, out),
        }
    }
}

/// A saddle store of `grid`² vertices in `dir` decomposed with the cut-offs
/// `mm`, a copy of it given `added` by a run never stopped, and what each
/// reads to.
fn before_and_after(
    dir: &Path,
    grid: usize,
    mm: &[f64],
    added: f64,
) -> (PathBuf, PathBuf, Reading, Reading) {
    let before = saddle_store(dir, "s", grid);
    decompose_mm(&before, mm, None);
    let after = dir.join("after.store");
    copy_dir(&before, &after);
    add_cutoffs(&after, &[added], Some(2), &Silent).unwrap();
    let b = Reading::of(&before, &dir.join("b"));
    let a = Reading::of(&after, &dir.join("a"));
    (before, after, b, a)
}

/// What a kill must leave: a store that opens, verifies, and reads to the
/// bands of before the re-band or of after it (which it says).
fn assert_before_or_after(
    store: &Path,
    before: &Reading,
    after: &Reading,
    what: &str,
) -> &'static str {
    Store::open(store).unwrap_or_else(|e| panic!("{what}: {e}"));
    let (code, out, err) = run(&["verify", p(store)]);
    assert_eq!(code, 0, "{what}: verify\n{out}{err}");
    let now = schedule(store);
    let (expected, which) = if now == before.schedule {
        (before, "before")
    } else if now == after.schedule {
        (after, "after")
    } else {
        panic!("{what}: schedule {now:?} is neither before's nor after's")
    };
    let out = store.with_extension("bands");
    let _ = std::fs::remove_dir_all(&out);
    assert!(
        bands_bytes(store, &out) == expected.bands,
        "{what}: bands differ"
    );
    std::fs::remove_dir_all(&out).unwrap();
    which
}

/// The states a kill can leave, made from a real run's files: its
/// temporaries; the new detail files durable but not recorded (one or
/// both); recorded, with the replaced file not yet removed. Each opens,
/// verifies and reads to the bands of before or after, and the next run
/// removes what is left and ends with the files of a run never stopped.
#[test]
fn every_state_a_killed_reband_can_leave_reads_as_before_or_after() {
    let dir = tempfile::tempdir().unwrap();
    let (before, after, b, a) = before_and_after(dir.path(), 60, &[0.1, 0.3, 0.9], 0.2);
    assert_ne!(a.schedule, b.schedule);
    let names = |s: &Path| -> Vec<String> { level_files(s).into_iter().map(|f| f.0).collect() };
    let new: Vec<String> = names(&after)
        .into_iter()
        .filter(|n| !names(&before).contains(n))
        .collect();
    let replaced: Vec<String> = names(&before)
        .into_iter()
        .filter(|n| !names(&after).contains(n))
        .collect();
    assert_eq!(new, ["detail-0004.mbl", "detail-0005.mbl"]);
    assert_eq!(
        replaced,
        ["detail-0002.mbl"],
        "level 2 (0.3 mm) was rewritten"
    );

    let case = |what: &str, from: &Path, add: &[&str], other: &Path| {
        let s = dir.path().join(format!("{what}.store"));
        copy_dir(from, &s);
        for name in add {
            std::fs::copy(other.join("levels").join(name), s.join("levels").join(name)).unwrap();
        }
        s
    };
    let states = [
        ("computing", case("computing", &before, &[], &before)),
        (
            "first file durable",
            case("first", &before, &["detail-0004.mbl"], &after),
        ),
        (
            "both files durable",
            case(
                "both",
                &before,
                &["detail-0004.mbl", "detail-0005.mbl"],
                &after,
            ),
        ),
        (
            "recorded",
            case("recorded", &after, &["detail-0002.mbl"], &before),
        ),
    ];
    // What the computing run left: a level file being written, scratch.
    let levels = states[0].1.join("levels");
    std::fs::write(levels.join(".detail-0004.mbl.tmp-999999"), b"half a level").unwrap();
    std::fs::write(levels.join(".reband-0.mb.tmp-999999"), b"scratch").unwrap();
    for (what, s) in &states {
        assert_before_or_after(s, &b, &a, what);
        let (code, _, err) = run(&["-q", "decompose", p(s), "--add-cutoffs", "0.2mm"]);
        assert_eq!(code, 0, "{what}: {err}");
        assert_resumed_like_clean(&after, s, what);
    }
}

/// `meshbands decompose --add-cutoffs`, SIGKILLed at points of its work
/// (computing the new level, once a new file is durable, once decomp.mb
/// is rewritten), or stopped by SIGTERM: the store reads as before or
/// after, and the next run finishes to the files of a run never stopped.
#[test]
fn a_killed_or_interrupted_reband_leaves_the_store_as_before_or_after() {
    let dir = tempfile::tempdir().unwrap();
    // About a second of passes for the new level, on two threads.
    let (before, after, b, a) = before_and_after(dir.path(), 500, &[0.02, 0.4], 0.3);
    let decomp = std::fs::read(before.join("levels/decomp.mb")).unwrap();
    type Cue<'a> = (&'a str, &'a dyn Fn(&Path) -> bool);
    let conditions: [Cue; 3] = [
        ("computing", &|l: &Path| {
            std::fs::read_dir(l)
                .unwrap()
                .flatten()
                .any(|e| e.file_name().to_string_lossy().starts_with(".detail-"))
        }),
        ("a new file durable", &|l: &Path| {
            l.join("detail-0003.mbl").exists()
        }),
        ("decomp.mb rewritten", &|l: &Path| {
            std::fs::read(l.join("decomp.mb")).is_ok_and(|d| d != decomp)
        }),
    ];
    let s = dir.path().join("victim.store");
    let victim = || {
        let _ = std::fs::remove_dir_all(&s);
        copy_dir(&before, &s);
    };
    let add = [
        "decompose",
        p(&s),
        "--add-cutoffs",
        "0.3mm",
        "--threads",
        "2",
    ];
    for (what, cond) in conditions {
        victim();
        let mut child = bin().arg("-q").args(add).spawn().unwrap();
        let levels = s.join("levels");
        let t0 = std::time::Instant::now();
        while !cond(&levels) && t0.elapsed() < std::time::Duration::from_secs(120) {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        let ended = child.try_wait().unwrap().is_some();
        let _ = child.kill();
        child.wait().unwrap();
        let state = assert_before_or_after(&s, &b, &a, &format!("killed when {what}"));
        eprintln!(
            "killed when {what}: {state}{}",
            if ended { " (the run had ended)" } else { "" }
        );
        let (code, _, err) = run(&add);
        assert_eq!(code, 0, "{what}: {err}");
        assert_resumed_like_clean(&after, &s, what);
    }
    // SIGTERM: it stops at the next safe point, says the cut-off was not
    // added, and leaves no temporary.
    victim();
    let (code, err) = signal_at(&add, "re-band: cut-off 0.3 mm, level 2 of 3", "TERM");
    assert_eq!(code, 143, "{err}");
    assert_eq!(
        err.lines().last().unwrap(),
        format!(
            "meshbands: interrupted; cut-off 0.3 mm was not added to {}, whose levels are as they were before it; run the command again to add it",
            s.display()
        )
    );
    assert_eq!(
        assert_before_or_after(&s, &b, &a, "stopped by SIGTERM"),
        "before"
    );
    assert_eq!(temporaries(&s), Vec::<PathBuf>::new());
    let (code, _, err) = run(&add);
    assert_eq!(code, 0, "{err}");
    assert_resumed_like_clean(&after, &s, "stopped by SIGTERM");
}

/// A re-band takes the store's lock: while another process holds it,
/// neither `bands` nor `decompose --add-cutoffs` adds a cut-off, and
/// nothing is written.
#[test]
fn a_reband_waits_for_no_lock_and_writes_nothing_while_another_holds_it() {
    let dir = tempfile::tempdir().unwrap();
    let s = saddle_store(dir.path(), "s", 40);
    decompose_mm(&s, &[0.1, 0.4], None);
    let levels = level_files(&s);
    let out = dir.path().join("out");
    let lock = meshbands::store::lock::lock_store(&s).unwrap();
    for args in [
        vec!["bands", p(&s), "--band", "r=..0.2mm", "-o", p(&out)],
        vec!["decompose", p(&s), "--add-cutoffs", "0.2mm"],
    ] {
        let (code, _, err) = run(&args);
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(err.contains("store is locked"), "{args:?}: {err}");
        assert!(level_files(&s) == levels, "{args:?}: levels untouched");
        assert!(!out.exists(), "{args:?}: no output");
    }
    drop(lock);
    let (code, _, err) = run(&["bands", p(&s), "--band", "r=..0.2mm", "-o", p(&out)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("adding cut-off 0.2 mm to the schedule (0.1, 0.4 mm), for band r=..0.2mm")
            && err.contains("inserted cut-off 0.2 mm as level 2 of 3, between 0.1 and 0.4 mm"),
        "{err}"
    );
    assert_eq!(schedule(&s), [0.1, 0.2, 0.4]);
}

/// Quantised details are known within their bound only: a level between
/// them would not keep it, so the re-band is refused, saying how to get
/// that schedule, before anything is written.
#[test]
fn a_quantised_store_refuses_a_cutoff_between_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let s = saddle_store(dir.path(), "s", 40);
    decompose_mm(&s, &[0.1, 0.4], Some(1e-5));
    let levels = level_files(&s);
    let out = dir.path().join("out");
    for args in [
        vec!["bands", p(&s), "--band", "w=0.2mm..0.4mm", "-o", p(&out)],
        vec!["decompose", p(&s), "--add-cutoffs", "0.2mm"],
    ] {
        let (code, _, err) = run(&args);
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(
            err.contains("quantised within 1e-5")
                && err.contains("import again and decompose with --cutoffs 0.1,0.2,0.4"),
            "{args:?}: {err}"
        );
        assert!(level_files(&s) == levels, "{args:?}: levels untouched");
        assert!(!out.exists(), "{args:?}: no output");
    }
}

/// `run` takes wavelength limits its schedule (given or the ISO default)
/// lacks: its bands step adds them.
#[test]
fn run_adds_the_cutoffs_its_bands_name() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("plane.ply");
    write_mesh(&mesh, &synth_mesh(Surface::Plane, |c| c.grid = 16).mesh);
    for (k, args) in [
        vec!["--cutoffs", "0.08,0.25", "--band", "r=..0.8mm"],
        vec!["--band", "roughness=<0.3"],
    ]
    .into_iter()
    .enumerate()
    {
        let out = dir.path().join(format!("out{k}"));
        let mut all = vec!["run", p(&mesh), "-o", p(&out), "--scheme", "gaussian"];
        all.extend(&args);
        let (code, _, err) = run(&all);
        assert_eq!(code, 0, "{args:?}: {err}");
        let limit = if k == 0 { "0.8" } else { "0.3" };
        assert!(
            err.contains(&format!("adding cut-off {limit} mm")),
            "{args:?}: {err}"
        );
        assert!(schedule(&out.join("store")).contains(&limit.parse().unwrap()));
    }
}

/// A decomposition never re-banded is written as `decomp.mb` version 1,
/// the bytes earlier releases wrote and read; the re-banded fixture's is
/// version 2 and reads back to the same bytes.
#[test]
fn decomp_mb_stays_version_1_until_a_reband_maps_its_levels() {
    let compat = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/compat");
    let dir = tempfile::tempdir().unwrap();
    for (case, version) in [("v3/gaussian", 1), ("v4/gaussian-rebanded", 2)] {
        let path = compat.join(case).join("store/levels/decomp.mb");
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()),
            version,
            "{case}"
        );
        let store = u32::from_le_bytes(bytes[56..60].try_into().unwrap());
        let d = meshbands::store::read_decomposition(&path, store).unwrap();
        let again = dir.path().join("decomp.mb");
        meshbands::store::write_decomposition(&again, &d, store).unwrap();
        assert!(std::fs::read(&again).unwrap() == bytes, "{case}: rewritten");
    }
}
