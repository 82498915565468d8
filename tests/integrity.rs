//! No silent wrong result from a damaged store: flip a byte of any store
//! file, and `bands` either gives the same bytes or fails, and `verify`
//! names the file; a level file renamed to another level, or a file from
//! another store, is refused.

use std::path::Path;

use meshbands::bands::{BandsConfig, bands};
use meshbands::progress::Silent;
use meshbands::synth::Surface;
use meshbands::vocab::BoundaryPolicy;

use crate::util::*;

/// Every band PLY's bytes after its header, and the summary without the
/// store's path.
fn outputs(out: &Path, summary: &meshbands::bands::Summary) -> Vec<Vec<u8>> {
    let mut all: Vec<Vec<u8>> = files_of(out)
        .into_iter()
        .filter(|(n, _)| n.ends_with(".ply"))
        .map(|(name, b)| ply_body(&name, &b).to_vec())
        .collect();
    let mut s = summary.clone();
    s.store.clear();
    s.provenance.created.clear();
    s.provenance.command_line.clear();
    s.provenance.store.path.clear();
    all.push(serde_json::to_vec(&s).unwrap());
    all
}

fn band(store: &Path, out: &Path) -> Result<Vec<Vec<u8>>, String> {
    let _ = std::fs::remove_dir_all(out);
    let cfg = BandsConfig {
        threads: Some(1),
        ..Default::default()
    };
    bands(store, out, &cfg, &Silent)
        .map(|s| outputs(out, &s))
        .map_err(|e| e.to_string())
}

/// Every file of the store but its lock, relative paths.
fn store_files(root: &Path) -> Vec<String> {
    let mut all = Vec::new();
    for dir in [root.to_path_buf(), root.join("levels")] {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if e.path().is_file() && name != "lock" {
                let rel = e.path().strip_prefix(root).unwrap().display().to_string();
                all.push(rel);
            }
        }
    }
    all.sort();
    all
}

/// Byte offsets to flip in a file of `len` bytes: every byte of the
/// header, and positions spread over the rest, its last bytes included.
fn offsets(len: usize) -> Vec<usize> {
    let mut at: Vec<usize> = (0..len.min(64)).collect();
    if len > 64 {
        let body = len - 64;
        at.extend((0..16).map(|k| 64 + k * body / 16));
        at.extend(len.saturating_sub(8).max(64)..len);
    }
    at.sort_unstable();
    at.dedup();
    at
}

fn flip_every_file(store: &Path, dir: &Path) -> (usize, Vec<String>) {
    let out = dir.join("out");
    let clean = band(store, &out).expect("bands of the intact store");
    let (mut cases, mut silent) = (0, Vec::new());
    for rel in store_files(store) {
        let path = store.join(&rel);
        let original = std::fs::read(&path).unwrap();
        for at in offsets(original.len()) {
            let mut bytes = original.clone();
            bytes[at] ^= 0x5a;
            std::fs::write(&path, &bytes).unwrap();
            cases += 1;
            let flagged = || match meshbands::verify::verify(store) {
                Err(_) => true,
                Ok(r) => r.damaged().next().is_some(),
            };
            match band(store, &out) {
                Ok(o) if o == clean => {}
                Ok(_) => silent.push(format!("{rel} byte {at}: different bands, exit 0")),
                Err(_) if !flagged() => {
                    silent.push(format!("{rel} byte {at}: verify found nothing"))
                }
                Err(_) => {}
            }
            // bands may have replaced a file (rim.mb); restore all of it.
            std::fs::write(&path, &original).unwrap();
        }
    }
    (cases, silent)
}

#[test]
fn a_flipped_byte_in_any_store_file_never_gives_different_bands() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 14).mesh;
    let lossless = import_into(dir.path(), "l", &mesh, BoundaryPolicy::Fixed);
    decompose_store(&lossless, 4, 1, 64);
    let quantised = dir.path().join("q.store");
    copy_imported_store(&lossless, &quantised);
    std::fs::remove_dir_all(quantised.join("levels")).unwrap();
    let (code, _, err) = run(&[
        "-q",
        "decompose",
        p(&quantised),
        "--levels",
        "4",
        "--tolerance",
        "1e-4",
    ]);
    assert_eq!(code, 0, "{err}");
    let ply = dir.path().join("l.ply");
    let residual = dir.path().join("r.store");
    let (code, _, err) = run(&[
        "-q",
        "import",
        p(&ply),
        "-o",
        p(&residual),
        "--reference",
        "plane",
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&["-q", "decompose", p(&residual), "--levels", "4"]);
    assert_eq!(code, 0, "{err}");
    let mut total = 0;
    for (name, store) in [("l", &lossless), ("q", &quantised), ("r", &residual)] {
        let (cases, silent) = flip_every_file(store, &dir.path().join(format!("{name}-out")));
        assert!(
            silent.is_empty(),
            "{} of {cases} flips in store {name} went unnoticed:\n{}",
            silent.len(),
            silent.join("\n")
        );
        total += cases;
    }
    eprintln!("{total} flips, none unnoticed");
    assert!(total > 1000, "{total} flips");
}

#[test]
fn a_level_file_under_another_levels_name_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 14).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Fixed);
    decompose_store(&s, 6, 1, 64);
    let levels = s.join("levels");
    std::fs::copy(
        levels.join("detail-0004.mbl"),
        levels.join("detail-0005.mbl"),
    )
    .unwrap();
    let out = dir.path().join("b");
    let (code, _, err) = run(&["-q", "bands", p(&s), "-o", p(&out), "--band", "x=5"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("detail-0005.mbl") && err.contains("holds level 4"),
        "{err}"
    );
    let (code, text, err) = run(&["verify", p(&s)]);
    assert_eq!(code, 1);
    assert!(text.contains("DAMAGED   levels/detail-0005.mbl"), "{text}");
    assert!(
        err.contains("1 damaged file: levels/detail-0005.mbl"),
        "{err}"
    );
}

#[test]
fn a_file_from_another_store_of_the_same_size_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let a = synth_mesh(Surface::Saddle, |c| c.grid = 14).mesh;
    let b = synth_mesh(Surface::Saddle, |c| {
        c.grid = 14;
        c.seed = 99;
    })
    .mesh;
    let sa = import_into(dir.path(), "a", &a, BoundaryPolicy::Fixed);
    let sb = import_into(dir.path(), "b", &b, BoundaryPolicy::Fixed);
    decompose_store(&sa, 4, 1, 64);
    decompose_store(&sb, 4, 1, 64);
    for rel in ["values.mb", "levels/detail-0002.mbl", "levels/approx.mb"] {
        let target = dir.path().join(format!("mixed-{}", rel.replace('/', "-")));
        copy_dir(&sa, &target);
        std::fs::copy(sb.join(rel), target.join(rel)).unwrap();
        let out = dir.path().join("out");
        let (code, _, err) = run(&["-q", "bands", p(&target), "-o", p(&out), "--band", "x=1-4"]);
        assert_eq!(code, 1, "{rel}: {err}");
        assert!(
            err.contains("another store") && err.contains(rel),
            "{rel}: {err}"
        );
    }
}

/// Found by the fuzz harness: a store file cut shorter than its magic made
/// opening the store panic; it is an error naming the file.
#[test]
fn a_store_file_shorter_than_its_magic_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 14).mesh;
    let s = import_into(dir.path(), "s", &mesh, BoundaryPolicy::Fixed);
    decompose_store(&s, 2, 1, 64);
    for name in ["rim.mb", "order.mb"] {
        let path = s.join(name);
        let original = std::fs::read(&path).unwrap();
        std::fs::write(&path, &original[..5]).unwrap();
        let (code, _, err) = run(&["-q", "bands", p(&s), "-o", p(&dir.path().join("b"))]);
        assert_eq!(code, 1, "{name}: {err}");
        assert!(err.contains(name) && !err.contains("panicked"), "{err}");
        std::fs::write(&path, &original).unwrap();
    }
}
