//! SIGTERM and SIGINT: the binary stops at a safe point, removes its
//! temporaries, says in one line what is kept, exits 128 + the signal, and
//! the next run finishes the job to the same bytes.

use std::path::Path;

use meshbands::bands::{BandsConfig, bands};
use meshbands::progress::Silent;
use meshbands::synth::Surface;
use meshbands::vocab::BoundaryPolicy;

use crate::util::*;

/// A store that takes a few seconds to decompose to 32 levels.
fn big_store(dir: &Path) -> std::path::PathBuf {
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 700).mesh;
    import_into(dir, "saddle", &mesh, BoundaryPolicy::Fixed)
}

#[test]
fn sigterm_stops_decompose_keeping_its_levels_and_a_rerun_finishes_them_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let store = big_store(dir.path());
    let clean = dir.path().join("clean.store");
    copy_dir(&store, &clean);
    decompose_store(&clean, 32, 2, 8192);

    let (code, err) = signal_at(&["decompose", p(&store)], "level 3/32 done", "TERM");
    assert_eq!(code, 143, "{err}");
    let last = err.lines().last().unwrap();
    let kept = last
        .strip_prefix("meshbands: interrupted; levels 1-")
        .and_then(|r| r.split_once(' '))
        .map(|(k, rest)| (k.parse::<u32>().unwrap(), rest))
        .unwrap_or_else(|| panic!("last line: {last}"));
    assert_eq!(
        kept.1,
        format!(
            "are kept in {}; run decompose again to resume",
            store.display()
        )
    );
    let k = kept.0;
    assert!((3..32).contains(&k), "{last}");
    assert_eq!(err.lines().filter(|l| l.contains("interrupted")).count(), 1);
    let levels = store.join("levels");
    assert!(levels.join(format!("detail-{k:04}.mbl")).exists());
    assert!(!levels.join(format!("detail-{:04}.mbl", k + 1)).exists());
    assert!(!levels.join("approx.mb").exists());
    assert_eq!(temporaries(&store), Vec::<std::path::PathBuf>::new());
    let (code, info, _) = run(&["info", p(&store)]);
    assert_eq!(code, 0);
    assert!(
        info.contains("resume state     work buffers of an interrupted decompose")
            && info.contains("run decompose again to finish"),
        "{info}"
    );

    let (code, _, err) = run(&["decompose", p(&store)]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains(&format!("({} computed)", 32 - k)), "{err}");
    assert_resumed_like_clean(&clean, &store, "interrupted by SIGTERM");
    let (_, info, _) = run(&["info", p(&store)]);
    assert!(!info.contains("resume state"), "{info}");
}

#[test]
fn sigint_stops_bands_with_no_band_file_and_no_temporary_left() {
    let dir = tempfile::tempdir().unwrap();
    let store = big_store(dir.path());
    decompose_store(&store, 32, 2, 8192);
    let clean = dir.path().join("clean-out");
    let cfg = BandsConfig {
        threads: Some(1),
        ..Default::default()
    };
    bands(&store, &clean, &cfg, &Silent).unwrap();

    let out = dir.path().join("out");
    let args = ["bands", p(&store), "-o", p(&out), "--threads", "1"];
    let (code, err) = signal_at(&args, "outputs", "INT");
    assert_eq!(code, 130, "{err}");
    assert_eq!(
        err.lines().last().unwrap(),
        format!(
            "meshbands: interrupted; no band file was written to {}; run bands again",
            out.display()
        )
    );
    let left: Vec<_> = std::fs::read_dir(&out).unwrap().flatten().collect();
    assert!(left.is_empty(), "{left:?}");

    let (code, _, err) = run(&args);
    assert_eq!(code, 0, "{err}");
    assert!(
        band_outputs(&out) == band_outputs(&clean),
        "bands after the interrupted run"
    );
}
