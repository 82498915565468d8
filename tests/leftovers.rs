//! What killed runs leave behind: the next run removes the temporaries of
//! runs that are gone and keeps those of runs still alive; `info` tells
//! a killed decompose's resume state from litter.

use std::path::{Path, PathBuf};

use meshbands::synth::Surface;
use meshbands::vocab::BoundaryPolicy;

use crate::util::*;

/// The PID of a process that has exited (and been reaped).
fn dead_pid() -> u32 {
    let mut c = std::process::Command::new("true").spawn().unwrap();
    let pid = c.id();
    c.wait().unwrap();
    pid
}

fn small_store(dir: &Path) -> PathBuf {
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 40).mesh;
    let store = import_into(dir, "saddle", &mesh, BoundaryPolicy::Fixed);
    decompose_store(&store, 8, 2, 8192);
    store
}

#[test]
fn bands_removes_the_temporaries_of_a_dead_run_and_keeps_a_live_ones() {
    let dir = tempfile::tempdir().unwrap();
    let store = small_store(dir.path());
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let (dead, me) = (dead_pid(), std::process::id());
    let make = |name: String| {
        let path = out.join(name);
        std::fs::write(&path, b"ply\nformat binary_little_endian 1.0\n").unwrap();
        path
    };
    let stale = [
        make(format!(".roughness.ply.tmp-{dead}")),
        make(format!(".old-band.ply.tmp-{dead}")),
        make(format!(".summary.json.tmp-{dead}")),
        make(format!(".form-geometry.tmp-{dead}")),
    ];
    let live = make(format!(".roughness.ply.tmp-{me}"));
    // Not a name bands writes, and an import's directory: left alone.
    let foreign = make(format!(".notes.txt.tmp-{dead}"));
    let import_dir = out.join(format!(".store.tmp-{dead}"));
    std::fs::create_dir(&import_dir).unwrap();

    let (code, _, err) = run(&["bands", p(&store), "-o", p(&out)]);
    assert_eq!(code, 0, "{err}");
    for s in &stale {
        assert!(!s.exists(), "{} should be removed", s.display());
    }
    assert!(live.exists() && foreign.exists() && import_dir.exists());
    assert!(
        err.contains("removed 4 files, 0.0 MB of temporaries left by a killed bands"),
        "{err}"
    );
    assert!(out.join("roughness.ply").exists());
}

#[test]
fn info_tells_a_killed_decomposes_resume_state_and_the_next_decompose_removes_its_litter() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 300).mesh;
    let store = import_into(dir.path(), "saddle", &mesh, BoundaryPolicy::Fixed);
    let args = ["decompose", p(&store), "--levels", "40", "--threads", "2"];
    let quiet: Vec<&str> = ["--quiet"].iter().chain(&args).copied().collect();
    kill_decompose_at(&quiet, &store, &[3]);
    let levels = store.join("levels");
    if levels.join("approx.mb").exists() {
        eprintln!("leftovers test: the kill came after the run had finished");
        return;
    }
    let dead = dead_pid();
    let litter = [
        levels.join(format!(".detail-0040.mbl.tmp-{dead}")),
        levels.join("cheb-0.mb"),
    ];
    for l in &litter {
        std::fs::write(l, vec![0u8; 1000]).unwrap();
    }
    let (code, info, _) = run(&["info", p(&store)]);
    assert_eq!(code, 0);
    assert!(
        info.contains("resume state     work buffers of an interrupted decompose (")
            && info.contains("MB); run decompose again to finish"),
        "{info}"
    );
    assert!(
        info.lines().any(|l| l.starts_with("leftovers        ")
            && l.contains("temporary files of an interrupted decompose")),
        "{info}"
    );
    let (code, json, _) = run(&["info", "--json", p(&store)]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert!(v["unfinished"]["work_buffer_bytes"].as_u64().unwrap() > 0);
    assert!(v["unfinished"]["running_pid"].is_null());

    let (code, _, err) = run(&args);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("temporary files"), "{err}");
    for l in &litter {
        assert!(!l.exists(), "{}", l.display());
    }
    let (_, info, _) = run(&["info", p(&store)]);
    assert!(
        !info.contains("resume state") && !info.contains("leftovers"),
        "{info}"
    );
}
