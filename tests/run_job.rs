//! `meshbands run` as a job that can be trusted overnight: every option
//! checked before work, a killed run resumed to the same bytes, a store
//! never replaced without --force, stale bands of an earlier run removed
//! (and nothing else), lengths with their units.

use std::path::Path;

use meshbands::store::{Store, read_decomposition};
use meshbands::synth::Surface;
use meshbands::vocab::Scheme;

use crate::util::*;

fn plane(dir: &Path, name: &str, grid: usize) -> std::path::PathBuf {
    let mesh = dir.join(name);
    write_mesh(&mesh, &synth_mesh(Surface::Plane, |c| c.grid = grid).mesh);
    mesh
}

fn cutoffs_of(store: &Path) -> Vec<f64> {
    match read_decomposition(&store.join("levels/decomp.mb"), 0)
        .unwrap()
        .scheme
    {
        Scheme::Gaussian { cutoffs, .. } => cutoffs,
        s => panic!("{s}"),
    }
}

/// `run MESH -o OUT --units um --scheme gaussian`.
fn gaussian_um<'a>(mesh: &'a Path, out: &'a Path) -> [&'a str; 8] {
    [
        "run",
        p(mesh),
        "-o",
        p(out),
        "--units",
        "um",
        "--scheme",
        "gaussian",
    ]
}

#[test]
fn the_default_gaussian_schedule_takes_the_bands_wavelength_limits() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = plane(dir.path(), "plane.ply", 40);
    // In um the plane spans 2.8 units and its ISO cut-offs are 0.8 and
    // 2.5 um; the band asks for 25 um, within ten times the mesh's size.
    let out = dir.path().join("um");
    let args = [
        "-q",
        "run",
        p(&mesh),
        "-o",
        p(&out),
        "--units",
        "um",
        "--scheme",
        "gaussian",
    ];
    let (code, _, err) = run(&[&args[..], &["--band", "r=..25um", "--band", "f=25um.."]].concat());
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        cutoffs_of(&out.join("store")),
        vec![0.0008 / 0.001, 0.0025 / 0.001, 0.025 / 0.001]
    );
    // A limit beyond what the mesh carries is refused once the mesh is
    // read, before decompose; the store stays for the next try.
    let far = dir.path().join("far");
    let far_args = gaussian_um(&mesh, &far);
    let (code, _, err) = run(&[&far_args[..], &["--band", "r=..80um"]].concat());
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("0.08 mm is outside what this mesh can carry"),
        "{err}"
    );
    assert!(!far.join("store/levels/decomp.mb").exists());
    let (code, _, err) = run(&[&far_args[..], &["--band", "r=..2.5um"]].concat());
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("kept (imported from the same mesh"), "{err}");
    // Short limits are taken with a warning: 0.25 um is 4 edges here.
    let short = dir.path().join("short");
    let short_args = gaussian_um(&mesh, &short);
    let (code, _, err) = run(&[&short_args[..], &["--band", "r=..0.25um"]].concat());
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("mean edge lengths; below 10"), "{err}");
    assert_eq!(cutoffs_of(&short.join("store"))[0], 0.00025 / 0.001);
}

#[test]
fn options_that_change_nothing_are_refused_or_warned_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = plane(dir.path(), "plane.ply", 16);
    let out = dir.path().join("out");
    for (args, msg) in [
        (
            &["--scheme", "gaussian", "--levels", "3"][..],
            "--levels 3 with the default gaussian schedule",
        ),
        (&["--scheme", "gaussian", "--step", "1"], "relax only"),
        (&["--cutoffs", "25um"], "needs --scheme gaussian"),
        (
            &["--scheme", "gaussian", "--cutoffs", "0.8mm,500um"],
            "positive and increasing",
        ),
        (
            &["--scheme", "gaussian", "--cutoffs", "2.5ft"],
            "is not a length",
        ),
        (&["--tolerance=-1"], "--tolerance"),
    ] {
        let (code, _, err) = run(&[&["-q", "run", p(&mesh), "-o", p(&out)][..], args].concat());
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(msg), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    // Harmless: said, and the run goes on.
    let a = ["run", p(&mesh), "-o", p(&out), "--scheme", "gaussian"];
    let (code, _, err) = run(&[&a[..], &["--cutoffs", "0.8mm,2.5mm", "--levels", "2"]].concat());
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("--levels 2 is what --cutoffs gives already"),
        "{err}"
    );
    // A relax run beyond the mesh: 32 levels of about 3.4 edges x sqrt(k)
    // pass the 16-vertex plane's 21 edges from level 39 on.
    let r = dir.path().join("r");
    let (code, _, err) = run(&["run", p(&mesh), "-o", p(&r), "--levels", "60"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("--levels 60: from level") && err.contains("hold almost nothing"),
        "{err}"
    );
    let (_, _, err) = run(&[
        "run",
        p(&mesh),
        "-o",
        p(&dir.path().join("r4")),
        "--levels",
        "4",
    ]);
    assert!(!err.contains("hold almost nothing"), "{err}");
}

#[test]
fn cutoffs_with_units_are_exact_in_the_store_unit_and_bare_ones_are_millimetres() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = plane(dir.path(), "plane.ply", 24);
    let out = dir.path().join("um");
    let (code, _, err) = run(&[
        "-q",
        "run",
        p(&mesh),
        "-o",
        p(&out),
        "--units",
        "um",
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.8um,2500nm,0.008mm",
        "--band",
        "r=..2.5um",
        "--band",
        "f=2.5um..",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(cutoffs_of(&out.join("store")), vec![0.8, 2.5, 8.0]);
    // Bare numbers are millimetres, read as they always were.
    let mm = dir.path().join("mm");
    let (code, _, err) = run(&[
        "-q",
        "run",
        p(&mesh),
        "-o",
        p(&mm),
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.25,0.8",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(cutoffs_of(&mm.join("store")), vec![0.25, 0.8]);
    // decompose takes them too, on a store that records its unit.
    let s = dir.path().join("s.store");
    let (code, _, err) = run(&["-q", "import", p(&mesh), "-o", p(&s), "--units", "m"]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&[
        "-q",
        "decompose",
        p(&s),
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.25mm,800um",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(cutoffs_of(&s), vec![0.00025, 0.0008]);
}

#[test]
fn a_killed_run_resumes_where_it_stopped_to_the_bytes_of_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("saddle.ply");
    write_mesh(&mesh, &synth_mesh(Surface::Saddle, |c| c.grid = 400).mesh);
    let args = |out: &Path| -> Vec<String> {
        [
            "-q",
            "run",
            p(&mesh),
            "-o",
            p(out),
            "--levels",
            "200",
            "--step",
            "0.5",
        ]
        .map(String::from)
        .to_vec()
    };
    let clean = dir.path().join("clean");
    let a = args(&clean);
    let (code, _, err) = run(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 0, "{err}");

    let killed = dir.path().join("killed");
    let a = args(&killed);
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    kill_decompose_at(&a, &killed.join("store"), &[80]);
    let levels = killed.join("store/levels");
    assert!(levels.join("detail-0080.mbl").exists() && !levels.join("approx.mb").exists());
    let manifest = std::fs::read(killed.join("store/manifest.mb")).unwrap();
    let mut again = a.clone();
    again.remove(0);
    let (code, _, err) = run(&again);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("kept (imported from the same mesh"), "{err}");
    let computed: u32 = err
        .split(" computed")
        .next()
        .and_then(|s| s.rsplit('(').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    assert!(computed <= 120, "{computed} levels computed again:\n{err}");
    // Not imported again, and the same bytes as the uninterrupted run.
    assert_eq!(
        std::fs::read(killed.join("store/manifest.mb")).unwrap(),
        manifest
    );
    assert_resumed_like_clean(
        &clean.join("store"),
        &killed.join("store"),
        "run killed at level 80",
    );
    assert!(
        band_bodies(&clean) == band_bodies(&killed),
        "bands after the resumed run"
    );
    assert_eq!(band_bodies(&clean).len(), 3);
}

#[test]
fn run_replaces_a_store_only_with_force_and_removes_only_its_own_stale_bands() {
    let dir = tempfile::tempdir().unwrap();
    let a = plane(dir.path(), "a.ply", 20);
    let b = plane(dir.path(), "b.ply", 24);
    let out = dir.path().join("out");
    let (code, _, err) = run(&["-q", "run", p(&a), "-o", p(&out), "--levels", "4"]);
    assert_eq!(code, 0, "{err}");
    // Files of someone else's beside the bands.
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    std::fs::write(out.join("scan.ply"), b"mine too").unwrap();
    let (code, _, err) = run(&[
        "run",
        p(&a),
        "-o",
        p(&out),
        "--levels",
        "4",
        "--band",
        "fine=1",
        "--band",
        "rough=2-4",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains(&format!(
            "removed roughness.ply, waviness.ply, form.ply from {}: bands of an earlier run no longer asked for",
            out.display()
        )),
        "{err}"
    );
    let names: Vec<String> = files_of(&out).into_iter().map(|f| f.0).collect();
    assert_eq!(
        names,
        [
            "fine.ply",
            "notes.txt",
            "rough.ply",
            "scan.ply",
            "summary.json"
        ]
    );

    // Another mesh, other settings, an older store: refused, untouched.
    let manifest = std::fs::read(out.join("store/manifest.mb")).unwrap();
    let store_files = files_of(&out.join("store"));
    for (args, why) in [
        (vec![p(&b), "--levels", "4"], "was imported from"),
        (
            vec![p(&a), "--levels", "4", "--boundary", "free"],
            "its boundary is fixed, not free",
        ),
        (
            vec![p(&a), "--levels", "4", "--units", "um"],
            "its unit is mm, not um",
        ),
        (
            vec![p(&a), "--levels", "4", "--areas", "barycentric"],
            "its vertex areas are mixed, not barycentric",
        ),
        (
            vec![p(&a), "--levels", "3"],
            "it has 4 levels, more than the 3 asked for",
        ),
        (
            vec![p(&a), "--levels", "4", "--step", "0.5"],
            "decomposed with relax (step 1), not relax (step 0.5)",
        ),
    ] {
        let (code, _, err) = run(&[&["-q", "run", "-o", p(&out)][..], &args].concat());
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(
            err.contains(why) && err.contains("use --force to replace it, or another -o"),
            "{args:?}: {err}"
        );
        assert!(
            files_of(&out.join("store")) == store_files,
            "{args:?} changed the store"
        );
    }
    // The same bytes touched later are another source too.
    std::fs::write(&a, std::fs::read(&a).unwrap()).unwrap();
    let old = std::time::SystemTime::now() - std::time::Duration::from_secs(3600);
    std::fs::File::options()
        .write(true)
        .open(&a)
        .unwrap()
        .set_modified(old)
        .unwrap();
    let (code, _, err) = run(&["-q", "run", p(&a), "-o", p(&out), "--levels", "4"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("modified at"), "{err}");
    assert_eq!(
        std::fs::read(out.join("store/manifest.mb")).unwrap(),
        manifest
    );
    // --force replaces it, once the new store is complete.
    let (code, _, err) = run(&["run", p(&b), "-o", p(&out), "--levels", "4", "--force"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("replacing the store there once the new one is complete"),
        "{err}"
    );
    let s = Store::open(&out.join("store")).unwrap();
    assert_eq!(s.manifest.vertex_count, 24 * 24);
    assert!(out.join("notes.txt").exists() && out.join("scan.ply").exists());
}

#[test]
fn decompose_store_without_levels_keeps_a_relax_store_of_more_than_32() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Plane, |c| c.grid = 16).mesh;
    let s = import_into(
        dir.path(),
        "s",
        &mesh,
        meshbands::vocab::BoundaryPolicy::Free,
    );
    let (code, _, err) = run(&["-q", "decompose", p(&s), "--levels", "40"]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&["decompose", p(&s)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("already decomposed to 40 levels; nothing to do"),
        "{err}"
    );
}
