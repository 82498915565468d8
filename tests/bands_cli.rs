//! What `bands` (and `run`) write for what they are asked: the parameters
//! alone (`--no-mesh`), and several stores in one call, each into a
//! directory of its own, every one checked before the first is banded.

use std::path::{Path, PathBuf};

use meshbands::synth::Surface;

use crate::util::*;

/// A store of the built-in saddle decomposed to `levels`, at `OUT/store`.
fn saddle_store(dir: &Path, name: &str, levels: &str) -> PathBuf {
    let out = dir.join(name);
    let (code, _, err) = run(&["-q", "run", "-o", p(&out), "--levels", levels]);
    assert_eq!(code, 0, "{err}");
    out.join("store")
}

/// A store of a plane of `grid` points a side, decomposed to 4 levels.
fn plane_store(dir: &Path, name: &str, grid: usize) -> PathBuf {
    let mesh = dir.join(format!("{name}.ply"));
    write_mesh(&mesh, &synth_mesh(Surface::Plane, |c| c.grid = grid).mesh);
    let store = dir.join(name);
    for args in [
        vec!["-q", "import", p(&mesh), "-o", p(&store)],
        vec!["-q", "decompose", p(&store), "--levels", "4"],
    ] {
        let (code, _, err) = run(&args);
        assert_eq!(code, 0, "{args:?}: {err}");
    }
    store
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap()
}

/// The names of `dir`'s entries, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut n: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    n.sort();
    n
}

/// summary.json's bands as far as they are numbers: without their file.
fn bands_without_files(s: &serde_json::Value) -> Vec<serde_json::Value> {
    s["bands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            let mut b = b.clone();
            b.as_object_mut().unwrap().remove("file");
            b
        })
        .collect()
}

#[test]
fn no_mesh_writes_the_parameters_of_a_normal_run_and_no_band_file() {
    let dir = tempfile::tempdir().unwrap();
    let store = saddle_store(dir.path(), "run", "6");
    let (full, bare) = (dir.path().join("full"), dir.path().join("bare"));
    let (code, table, err) = run(&["bands", p(&store), "-o", p(&full)]);
    assert_eq!(code, 0, "{err}");
    let (code, bare_table, err) = run(&["bands", p(&store), "-o", p(&bare), "--no-mesh"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(names(&bare), ["summary.json"]);
    assert_eq!(bare_table, table);
    let (a, b) = (summary(&full), summary(&bare));
    // Every number as the JSON writes it: the shortest text that reads
    // back to the same bits, so equal text is equal bits.
    assert_eq!(
        serde_json::to_string(&bands_without_files(&a)).unwrap(),
        serde_json::to_string(&bands_without_files(&b)).unwrap()
    );
    for key in ["levels", "vertices", "unused_levels", "warnings", "units"] {
        assert_eq!(a[key], b[key], "{key}");
    }
    for band in b["bands"].as_array().unwrap() {
        assert!(band["file"].is_null(), "{band}");
    }

    // The band files an earlier run left in OUT are not this run's: they
    // go, as any run's that no longer writes them.
    let (code, _, err) = run(&["bands", p(&store), "-o", p(&full), "--no-mesh"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(names(&full), ["summary.json"]);
    assert!(
        err.contains("removed roughness.ply, waviness.ply, form.ply from"),
        "{err}"
    );
}

#[test]
fn run_no_mesh_writes_the_store_and_the_parameters_only() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let (code, stdout, err) = run(&["run", "-o", p(&out), "--levels", "4", "--no-mesh", "--json"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(names(&out), ["store", "summary.json"]);
    assert!(err.contains("summary.json in"), "{err}");
    let printed: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(printed, summary(&out));
    // The same numbers as bands with files, of the store it made.
    let full = dir.path().join("full");
    let (code, _, err) = run(&["-q", "bands", p(&out.join("store")), "-o", p(&full)]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        serde_json::to_string(&bands_without_files(&printed)).unwrap(),
        serde_json::to_string(&bands_without_files(&summary(&full))).unwrap()
    );
}

#[test]
fn no_mesh_refuses_the_options_about_band_files_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let store = saddle_store(dir.path(), "run", "4");
    let out = dir.path().join("b");
    for (extra, named) in [
        (&["--one-file"][..], &["--one-file"][..]),
        (&["--format", "vtp"], &["--format"]),
        (&["--precision", "double"], &["--precision"]),
        (&["--x3p"], &["--x3p"]),
        (
            &["--one-file", "--precision", "float"],
            &["--one-file", "--precision"],
        ),
    ] {
        let mut args = vec!["bands", p(&store), "-o", p(&out), "--no-mesh"];
        args.extend(extra);
        let (code, _, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains("--no-mesh writes no band file"), "{err}");
        for n in named {
            assert!(err.contains(n), "{args:?}: {err}");
        }
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    // run refuses them before it imports anything.
    let run_out = dir.path().join("r");
    let (code, _, err) = run(&["run", "-o", p(&run_out), "--no-mesh", "--one-file"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--one-file"), "{err}");
    assert!(!run_out.exists());
}

#[test]
fn several_stores_are_each_banded_into_a_directory_of_their_own() {
    let dir = tempfile::tempdir().unwrap();
    let saddle = saddle_store(dir.path(), "s", "6");
    let plane = plane_store(dir.path(), "flat", 30);
    let out = dir.path().join("out");
    let (code, table, err) = run(&["bands", p(&saddle), p(&plane), "-o", p(&out)]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(names(&out), ["flat", "store"]);
    // Each store's outputs are what banding it alone writes.
    for (store, sub) in [(&saddle, "store"), (&plane, "flat")] {
        let alone = dir.path().join(format!("alone-{sub}"));
        let (code, alone_table, err) = run(&["-q", "bands", p(store), "-o", p(&alone)]);
        assert_eq!(code, 0, "{err}");
        assert_eq!(band_outputs(&out.join(sub)), band_outputs(&alone), "{sub}");
        // The table says whose block is whose.
        let heading = format!("store {} (outputs in {})\n", p(store), p(&out.join(sub)));
        let at = table.find(&heading).unwrap_or_else(|| panic!("{table}"));
        assert!(
            table[at + heading.len()..].starts_with(&alone_table),
            "{table}"
        );
    }
    let at = |store: &Path| table.find(&format!("store {} (", p(store))).unwrap();
    assert!(at(&saddle) < at(&plane), "{table}");

    // --json: one array of the summaries, in the stores' order.
    let again = dir.path().join("again");
    let (code, stdout, err) = run(&[
        "-q",
        "bands",
        p(&plane),
        p(&saddle),
        "-o",
        p(&again),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let printed: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let all = printed.as_array().unwrap();
    assert_eq!(all.len(), 2);
    assert_eq!(all[0], summary(&again.join("flat")));
    assert_eq!(all[1], summary(&again.join("store")));
}

#[test]
fn several_stores_are_all_checked_before_the_first_is_banded() {
    let dir = tempfile::tempdir().unwrap();
    let good = plane_store(dir.path(), "good", 20);
    // Imported, not decomposed.
    let mesh = dir.path().join("raw.ply");
    write_mesh(&mesh, &synth_mesh(Surface::Plane, |c| c.grid = 20).mesh);
    let raw = dir.path().join("raw");
    let (code, _, err) = run(&["-q", "import", p(&mesh), "-o", p(&raw)]);
    assert_eq!(code, 0, "{err}");
    let missing = dir.path().join("nothing");
    let out = dir.path().join("out");
    for (bad, why) in [(&raw, "not decomposed"), (&missing, "")] {
        let (code, stdout, err) = run(&["bands", p(&good), p(bad), "-o", p(&out)]);
        assert_eq!(code, 1, "{err}");
        assert!(err.contains(p(bad)) && err.contains(why), "{err}");
        assert!(stdout.is_empty(), "{stdout}");
        assert!(!out.exists(), "the good store was banded before the check");
    }
    // A band the second store cannot give (it has 4 levels) stops the
    // call before the first is banded.
    let deep = saddle_store(dir.path(), "deep", "6");
    let args = [
        "bands",
        p(&deep),
        p(&good),
        "-o",
        p(&out),
        "--band",
        "r=5-6",
    ];
    let (code, _, err) = run(&args);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains(p(&good)) && err.contains("r=5-6"), "{err}");
    assert!(!out.exists());

    // Two stores of one name: refused before any work, naming both.
    let (a, b) = (dir.path().join("a/s"), dir.path().join("b/s"));
    copy_dir(&good, &a);
    copy_dir(&good, &b);
    let (code, _, err) = run(&["bands", p(&a), p(&b), "-o", p(&out)]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains(p(&a)) && err.contains(p(&b)), "{err}");
    assert!(!out.exists());
    // Outputs that would land in a store itself.
    let (code, _, err) = run(&["bands", p(&a), p(&good), "-o", p(dir.path())]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("the store itself"), "{err}");
}
