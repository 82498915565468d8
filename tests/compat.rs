//! Stores written by every format version read to the same bands.
//!
//! The rule: every later release must read the stores under
//! `tests/data/compat/` to the same bands — the same PLY bodies, byte for
//! byte, and the same numbers in `summary.json`. A format change adds a set written by
//! the new version (`scripts/make-compat-fixtures tests/data/compat/vN`,
//! listed in [`SETS`]) and keeps the old ones; an expected output is never
//! rewritten to make this test pass. FORMAT.md, "Versions", says what each
//! set's files are.

use std::path::{Path, PathBuf};

use meshbands::bands::{BandsConfig, EndEffects, bands};
use meshbands::progress::Silent;
use sha2::{Digest, Sha256};

use crate::util::*;

/// The sets, by store format version, and their cases (the same in all:
/// v1 and v2 differ only in `rim.mb`'s version; v3 seals the arrays, binds
/// every file to its store and writes level files of version 2; v4 adds a
/// re-banded store, whose `decomp.mb` is version 2, and writes the others
/// as v3 did; v5 makes mixed vertex areas (manifest version 2) and adds a
/// barycentric store, whose manifest records them at version 1).
const CASES: &[&str] = &[
    "gaussian",
    "relax-lossless",
    "relax-tolerance",
    "residual-plane",
    "scalar-field",
];
const CASES_V4: &[&str] = &[
    "gaussian",
    "gaussian-rebanded",
    "relax-lossless",
    "relax-tolerance",
    "residual-plane",
    "scalar-field",
];
const CASES_V5: &[&str] = &[
    "gaussian",
    "gaussian-barycentric",
    "gaussian-rebanded",
    "relax-lossless",
    "relax-tolerance",
    "residual-plane",
    "scalar-field",
];
const SETS: [(&str, &[&str]); 5] = [
    ("v1", CASES),
    ("v2", CASES),
    ("v3", CASES),
    ("v4", CASES_V4),
    ("v5", CASES_V5),
];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/compat")
}

/// `bands.args`: the arguments `meshbands bands` was given for the
/// expected outputs.
fn bands_config(case: &Path) -> BandsConfig {
    let path = case.join("bands.args");
    let text = std::fs::read_to_string(&path).unwrap();
    let words: Vec<&str> = text.split_whitespace().collect();
    let mut cfg = BandsConfig {
        threads: Some(2),
        ..Default::default()
    };
    for pair in words.chunks(2) {
        match pair {
            ["--band", spec] => cfg.bands.push(spec.to_string()),
            ["--end-effects", "include"] => cfg.end_effects = EndEffects::Include,
            ["--end-effects", "exclude"] => cfg.end_effects = EndEffects::Exclude,
            _ => panic!("{}: cannot read {pair:?}", path.display()),
        }
    }
    cfg
}

/// `SHA256SUMS` lines (`HEX  NAME`, by name) of the bodies of the PLY files
/// in `out`: the bytes after `end_header`, since the header names the
/// release and the store's path.
fn ply_body_sums(out: &Path) -> String {
    let mut lines: Vec<String> = files_of(out)
        .into_iter()
        .filter(|(name, _)| name.ends_with(".ply"))
        .map(|(name, bytes)| {
            let hex: String = Sha256::digest(&ply_body(&name, &bytes)[11..])
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            format!("{hex}  {name}\n")
        })
        .collect();
    lines.sort_by(|a, b| a[66..].cmp(&b[66..]));
    lines.concat()
}

/// What a summary says of the bands, in any summary format: the fields
/// that come from the store (the provenance and the time of writing do
/// not), with wavelengths in mm. Documents written before the format
/// field (`meshbands-summary/2`) gave wavelengths as `wavelengths_mm`, a
/// pair; later ones as `wavelengths`, `from` and `to` in the store's unit.
fn numbers_of(summary: &serde_json::Value) -> serde_json::Value {
    use serde_json::{Value, json};
    let mm_per_unit = match summary["units"].as_str() {
        None | Some("mm") => 1.0,
        Some("m") => 1000.0,
        Some("um") => 1e-3,
        Some("nm") => 1e-6,
        Some(u) => panic!("unit {u}"),
    };
    let bands: Vec<Value> = summary["bands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            let wavelengths = if b.get("wavelengths_mm").is_some() {
                b["wavelengths_mm"].clone()
            } else {
                match &b["wavelengths"] {
                    Value::Null => Value::Null,
                    w => json!([
                        w["from"].as_f64().unwrap() * mm_per_unit,
                        w["to"].as_f64().map(|t| t * mm_per_unit)
                    ]),
                }
            };
            json!({
                "name": b["name"], "spec": b["spec"], "levels": b["levels"],
                "approx": b["approx"], "file": b["file"], "height_of": b["height_of"],
                "area": b["area"], "parameters": b["parameters"],
                "max_error_bound": b["max_error_bound"], "wavelengths": wavelengths,
                "end_effects": b["end_effects"],
            })
        })
        .collect();
    json!({
        "levels": summary["levels"], "field": summary["field"],
        "vertices": summary["vertices"], "unused_levels": summary["unused_levels"],
        "end_effects": summary["end_effects"], "bands": bands,
    })
}

/// Bands of a copy of `case`'s store (bands may cache files in a store, and
/// the fixture must stay as its release wrote it); returns what differs.
fn check_case(case: &Path) -> Vec<String> {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    copy_dir(&case.join("store"), &store);
    let out = dir.path().join("out");
    bands(&store, &out, &bands_config(case), &Silent)
        .unwrap_or_else(|e| panic!("{}: {e}", case.display()));

    let mut differences = Vec::new();
    let expected = |name: &str| std::fs::read_to_string(case.join("expected").join(name)).unwrap();
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let recorded: serde_json::Value = serde_json::from_str(&expected("summary.json")).unwrap();
    let got = numbers_of(&written);
    let want = numbers_of(&recorded);
    if got != want {
        differences.push(format!(
            "{}: summary.json's numbers differ from expected/summary.json:\n{got:#}\nexpected:\n{want:#}",
            case.display()
        ));
    }
    let sums = ply_body_sums(&out);
    if sums != expected("SHA256SUMS") {
        differences.push(format!(
            "{}: band PLY bodies differ from expected/SHA256SUMS:\n{sums}",
            case.display()
        ));
    }
    differences
}

#[test]
fn stores_of_every_format_version_read_to_their_recorded_bands() {
    let root = root();
    let mut on_disk: Vec<String> = std::fs::read_dir(&root)
        .unwrap_or_else(|e| panic!("{}: {e}", root.display()))
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    on_disk.sort();
    let listed: Vec<&str> = SETS.iter().map(|s| s.0).collect();
    assert_eq!(
        on_disk,
        listed,
        "every set under {} is listed",
        root.display()
    );

    let mut differences = Vec::new();
    for (set, cases) in SETS {
        let mut found: Vec<String> = std::fs::read_dir(root.join(set))
            .unwrap()
            .flatten()
            .filter(|e| e.path().is_dir())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        found.sort();
        assert_eq!(found, *cases, "the cases of {set} are listed");
        for case in cases {
            differences.extend(check_case(&root.join(set).join(case)));
        }
    }
    assert!(differences.is_empty(), "{}", differences.join("\n"));
}
