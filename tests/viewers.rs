//! Band files for viewers: float PLYs, the one file of all bands and the
//! VTK XML files hold the default PLYs' values, and the libraries behind
//! the viewers (VTK, MeshLab, Open3D, trimesh) see every array they can
//! read (`scripts/viewer-check`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::util::*;

/// The three kinds of store (positions, heights over a reference, a scalar
/// field), each run with the given bands on a small saddle: (name, the
/// `run` arguments).
fn kinds() -> [(&'static str, Vec<&'static str>); 3] {
    let bands = ["--band", "r=1-2", "--band", "w=3-4", "--band", "f=approx"];
    let with = |extra: &[&'static str]| -> Vec<&'static str> {
        let mut a = vec!["--levels", "6"];
        a.extend(bands);
        a.extend(extra);
        a
    };
    [
        ("xyz", with(&["--band", "lo=1+approx"])),
        (
            "residual",
            with(&["--reference", "plane", "--band", "all=1-6+approx"]),
        ),
        ("field", with(&["--field", "rough_z"])),
    ]
}

/// The output options written for each kind, by directory name.
const OUTPUTS: [(&str, &[&str]); 5] = [
    ("float", &["--precision", "float"]),
    ("one", &["--one-file"]),
    ("vtp", &["--format", "vtp"]),
    ("vtp-float", &["--format", "vtp", "--precision", "float"]),
    (
        "vtp-one",
        &["--format", "vtp", "--one-file", "--precision", "float"],
    ),
];

/// Runs every kind into `dir/KIND` (default PLYs in `dir/KIND/run`, the
/// store in `dir/KIND/run/store`) and every output of [`OUTPUTS`] into
/// `dir/KIND/NAME`.
fn make_outputs(dir: &Path) {
    let mesh = dir.join("m.ply");
    let ok = |args: &[&str]| {
        let (code, _, err) = run(args);
        assert_eq!(code, 0, "meshbands {args:?}: {err}");
    };
    ok(&["-q", "synth", "saddle", "--grid", "24", "-o", p(&mesh)]);
    for (kind, args) in kinds() {
        let runs = dir.join(kind).join("run");
        let mut a = vec!["-q", "run", p(&mesh), "-o", p(&runs)];
        a.extend(&args);
        ok(&a);
        let bands: Vec<&str> = args
            .windows(2)
            .filter(|w| w[0] == "--band")
            .flat_map(|w| w.iter().copied())
            .collect();
        for (name, options) in OUTPUTS {
            let out = dir.join(kind).join(name);
            let store = runs.join("store");
            let mut a = vec!["-q", "bands", p(&store), "-o", p(&out)];
            a.extend(&bands);
            a.extend(options);
            ok(&a);
        }
    }
}

fn band_names(out: &Path) -> Vec<(String, String)> {
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    s["bands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            let name = b["name"].as_str().unwrap().to_string();
            (name, b["file"].as_str().unwrap().to_string())
        })
        .collect()
}

/// A `.vtp` as its head says: per `DataArray` name, its components and
/// its values as f64 (the points are `Points`).
fn read_vtp(path: &Path) -> BTreeMap<String, (usize, Vec<f64>)> {
    let bytes = std::fs::read(path).unwrap();
    let tag = bytes
        .windows(13)
        .position(|w| w == b"<AppendedData")
        .expect("appended data");
    let start = tag + bytes[tag..].iter().position(|&b| b == b'_').unwrap() + 1;
    let head = std::str::from_utf8(&bytes[..start]).unwrap();
    assert!(head.contains("header_type=\"UInt64\""), "{head}");
    let attr = |line: &str, name: &str| -> Option<String> {
        let at = line.find(&format!(" {name}=\""))? + name.len() + 3;
        Some(line[at..].split('"').next().unwrap().to_string())
    };
    let mut arrays = BTreeMap::new();
    for line in head
        .lines()
        .filter(|l| l.trim_start().starts_with("<DataArray"))
    {
        let name = attr(line, "Name").unwrap();
        let at = start + attr(line, "offset").unwrap().parse::<usize>().unwrap();
        let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
        let data = &bytes[at + 8..at + 8 + len];
        let values: Vec<f64> = match attr(line, "type").unwrap().as_str() {
            "Float64" => data
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                .collect(),
            "Float32" => data
                .chunks_exact(4)
                .map(|c| f64::from(f32::from_le_bytes(c.try_into().unwrap())))
                .collect(),
            "Int32" => data
                .chunks_exact(4)
                .map(|c| f64::from(i32::from_le_bytes(c.try_into().unwrap())))
                .collect(),
            "UInt8" => data.iter().map(|&b| f64::from(b)).collect(),
            t => panic!("{}: type {t}", path.display()),
        };
        let components = attr(line, "NumberOfComponents").map_or(1, |c| c.parse().unwrap());
        arrays.insert(name, (components, values));
    }
    arrays
}

/// Values of a double column rounded as a float file holds them.
fn rounded(v: &[f64]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x as f32)).collect()
}

/// Interleaved columns, as a VTK array of several components holds them.
fn interleaved(t: &PlyTable, names: &[&str]) -> Vec<f64> {
    t.rows
        .iter()
        .flat_map(|r| {
            names
                .iter()
                .map(|n| r[t.names.iter().position(|m| m == n).unwrap()])
        })
        .collect()
}

#[test]
fn every_output_option_holds_the_default_files_values() {
    let dir = tempfile::tempdir().unwrap();
    make_outputs(dir.path());
    for (kind, _) in kinds() {
        let base = dir.path().join(kind);
        let bands = band_names(&base.join("run"));
        let table = |b: &str| read_ply_table(&base.join("run").join(format!("{b}.ply")));
        for (b, file) in &bands {
            let t = table(b);
            assert_eq!(file, &format!("{b}.ply"));
            assert_eq!(
                t.names[t.names.len() - 2..],
                ["quality", "edge"],
                "{kind} {b}"
            );

            // Float: every value rounded to nearest, the same faces.
            let f = read_ply_table(&base.join("float").join(file));
            assert_eq!(f.names, t.names, "{kind} {b}");
            assert_eq!(f.faces, t.faces);
            for n in &t.names {
                let want = if n == "edge" {
                    t.col(n)
                } else {
                    rounded(&t.col(n))
                };
                assert_eq!(f.col(n), want, "{kind} {b} float {n}");
            }

            // VTP: the same values, the points as Points, dx dy dz as d.
            for (out, round) in [("vtp", false), ("vtp-float", true)] {
                let v = read_vtp(&base.join(out).join(format!("{b}.vtp")));
                let r = |x: Vec<f64>| if round { rounded(&x) } else { x };
                assert_eq!(
                    v["Points"],
                    (3, r(interleaved(&t, &["x", "y", "z"]))),
                    "{kind} {b}"
                );
                for n in &t.names[3..] {
                    match n.as_str() {
                        "dx" => assert_eq!(v["d"], (3, r(interleaved(&t, &["dx", "dy", "dz"])))),
                        "dy" | "dz" => {}
                        "edge" => assert_eq!(v["edge"], (1, t.col("edge"))),
                        n => assert_eq!(v[n], (1, r(t.col(n))), "{kind} {b} {out} {n}"),
                    }
                }
                let corners: Vec<f64> = t.faces.iter().flatten().map(|&i| f64::from(i)).collect();
                assert_eq!(v["connectivity"].1, corners);
                let ends: Vec<f64> = t
                    .faces
                    .iter()
                    .scan(0, |end, f| {
                        *end += f.len();
                        Some(*end as f64)
                    })
                    .collect();
                assert_eq!(v["offsets"].1, ends);
            }
        }

        // One file: the form surface (where the detail-only bands stand),
        // each band's quality as a field named after it, its edge flags,
        // and the first band's quality as `quality`.
        let one = read_ply_table(&base.join("one").join("bands.ply"));
        let vtp = read_vtp(&base.join("vtp-one").join("bands.vtp"));
        let detail = table("r");
        assert_eq!(one.faces, detail.faces);
        assert_eq!(
            one.vec3("x", "y", "z"),
            detail.vec3("x", "y", "z"),
            "{kind}: the form surface"
        );
        assert_eq!(
            vtp["Points"].1,
            rounded(&interleaved(&detail, &["x", "y", "z"]))
        );
        assert_eq!(one.col("quality"), detail.col("quality"));
        for (b, _) in &bands {
            let t = table(b);
            assert_eq!(one.col(b), t.col("quality"), "{kind} one file, {b}");
            assert_eq!(one.col(&format!("edge_{b}")), t.col("edge"), "{kind} {b}");
            assert_eq!(
                vtp[b.as_str()].1,
                rounded(&t.col("quality")),
                "{kind} vtp {b}"
            );
        }
        for (_, file) in band_names(&base.join("one")) {
            assert_eq!(file, "bands.ply");
        }
    }
}

/// The Python interpreter with the viewers' libraries: `MESHBANDS_PYTHON`,
/// else `python3`.
fn python() -> PathBuf {
    std::env::var_os("MESHBANDS_PYTHON").map_or_else(|| PathBuf::from("python3"), PathBuf::from)
}

/// `scripts/viewer-check` loads every output with VTK, pymeshlab, Open3D
/// and trimesh and finds each array where that library can read it. Where
/// the libraries are not installed the test says so and passes, except
/// under CI (`CI=true`), which installs them (`.ci/run`).
#[test]
fn the_viewers_libraries_see_every_array() {
    let dir = tempfile::tempdir().unwrap();
    make_outputs(dir.path());
    let mut dirs = Vec::new();
    for (kind, _) in kinds() {
        dirs.push(dir.path().join(kind).join("run"));
        for (name, _) in OUTPUTS {
            dirs.push(dir.path().join(kind).join(name));
        }
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/viewer-check");
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let out = match Command::new(python()).arg(&script).args(&dirs).output() {
        Ok(out) => out,
        Err(e) if !ci => {
            eprintln!("viewer check not run: {}: {e}", python().display());
            return;
        }
        Err(e) => panic!("{}: {e}", python().display()),
    };
    let text = String::from_utf8_lossy(&out.stdout);
    let code = out.status.code();
    if code == Some(3) && !ci {
        eprintln!("viewer check incomplete, libraries missing (set MESHBANDS_PYTHON):\n{text}");
        return;
    }
    assert_eq!(
        code,
        Some(0),
        "scripts/viewer-check:\n{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Every file was read by the libraries its format is for.
    let files = text.lines().filter(|l| !l.starts_with(' ')).count();
    let ply_files = text
        .lines()
        .filter(|l| !l.starts_with(' ') && l.contains(".ply:"))
        .count();
    // Per kind: a file per band in run, float, vtp and vtp-float, and the
    // two one-file outputs.
    let want: usize = kinds()
        .iter()
        .map(|(_, a)| 4 * a.iter().filter(|&&w| w == "--band").count() + 2)
        .sum();
    assert_eq!(files, want, "{text}");
    for library in [
        "vtk vtkPLYReader",
        "pymeshlab",
        "open3d t.io.read_point_cloud",
        "trimesh",
    ] {
        let seen = text.lines().filter(|l| l.contains(library)).count();
        assert_eq!(seen, ply_files, "{library}:\n{text}");
    }
    let vtp = text
        .lines()
        .filter(|l| l.contains("vtkXMLPolyDataReader"))
        .count();
    assert_eq!(vtp, files - ply_files, "{text}");
}

/// A field named `quality` (a MeshLab mesh's own) is the band's value and
/// its `quality` at once: written once, not refused as a repeated name.
#[test]
fn a_field_named_quality_is_written_once() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(meshbands::synth::Surface::Saddle, |c| c.grid = 12).mesh;
    let q: Vec<f64> = mesh.positions.iter().map(|v| v[2]).collect();
    let path = dir.path().join("q.ply");
    meshbands::export::write_mesh_ply(
        &path,
        &mesh.positions,
        &[("quality", &q)],
        mesh.faces.view(),
    )
    .unwrap();
    let out = dir.path().join("out");
    let (code, _, err) = run(&[
        "-q",
        "run",
        p(&path),
        "-o",
        p(&out),
        "--field",
        "quality",
        "--levels",
        "3",
    ]);
    assert_eq!(code, 0, "{err}");
    let t = read_ply_table(&out.join("roughness.ply"));
    assert_eq!(t.names, ["x", "y", "z", "quality", "edge"]);
    for options in [&["--one-file"][..], &["--format", "vtp"]] {
        let o = dir.path().join(options.join(""));
        let store = out.join("store");
        let mut a = vec!["-q", "bands", p(&store), "-o", p(&o)];
        a.extend(options);
        let (code, _, err) = run(&a);
        assert_eq!(code, 0, "{options:?}: {err}");
    }
    let v = read_vtp(&dir.path().join("--formatvtp").join("roughness.vtp"));
    assert_eq!(v["quality"].1, t.col("quality"));
}
