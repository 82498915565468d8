//! Import of meshes larger than memory: the external path (a tiny
//! `--memory`, many buckets and sort runs) writes the same store bytes as the
//! in-memory one for every format and order; a locality order changes no
//! output; temporary files never outlive an import, failed or not.

use std::path::{Path, PathBuf};

use meshbands::bands::{BandsConfig, bands};
use meshbands::import::{ImportConfig, import, import_mesh, read_mesh};
use meshbands::mesh::{FaceBuf, Mesh};
use meshbands::progress::Silent;
use meshbands::relax::{DecomposeConfig, decompose};
use meshbands::store::Store;
use meshbands::synth::Surface;
use meshbands::vocab::VertexOrder;

use crate::util::*;

/// A budget that forces dozens of buckets and sort runs on the meshes here.
const TINY: &str = "16K";

/// A textured saddle on a `side`² grid, cells alternately one quad and two
/// triangles, with a `confidence` field.
fn mixed_mesh(side: usize) -> Mesh {
    let s = synth_mesh(Surface::Saddle, |c| c.grid = side);
    let v = |i: usize, j: usize| (j * side + i) as u32;
    let mut faces = FaceBuf::new();
    for j in 0..side - 1 {
        for i in 0..side - 1 {
            if (i + j) % 2 == 0 {
                faces.push(&[v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)]);
            } else {
                faces.push(&[v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                faces.push(&[v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
            }
        }
    }
    let confidence = (0..s.mesh.positions.len())
        .map(|k| 0.5 + 0.25 * ((k as f64) * 0.37).sin())
        .collect();
    Mesh {
        positions: s.mesh.positions,
        faces,
        field: Some(("confidence".into(), confidence)),
    }
}

fn fan(mesh: &Mesh) -> Vec<[u32; 3]> {
    let mut t = Vec::new();
    mesh.faces.view().for_each_triangle(|_, tri| t.push(tri));
    t
}

/// The mesh in every format the readers know, written here independently.
fn write_formats(dir: &Path, m: &Mesh) -> Vec<PathBuf> {
    let n = m.positions.len();
    let view = m.faces.view();
    let conf = &m.field.as_ref().unwrap().1;
    let mut files = Vec::new();
    // Binary little-endian PLY (the project's writer).
    files.push(dir.join("le.ply"));
    write_mesh(&files[0], m);
    // ASCII PLY with the field between the coordinates and an extra element.
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {n}\nproperty double x\nproperty float confidence\nproperty double y\nproperty double z\nelement face {}\nproperty list uchar int vertex_indices\nelement note 1\nproperty int k\nend_header\n",
        view.len()
    );
    for (p, c) in m.positions.iter().zip(conf) {
        s += &format!("{:?} {} {:?} {:?}\n", p[0], *c as f32, p[1], p[2]);
    }
    for f in 0..view.len() {
        let c = view.face(f);
        s += &format!("{}", c.len());
        for v in c {
            s += &format!(" {v}");
        }
        s += "\n";
    }
    s += "7\n";
    files.push(dir.join("ascii.ply"));
    std::fs::write(files.last().unwrap(), s).unwrap();
    // OBJ: every face before the vertices it uses (forward references), then
    // a second group of faces with negative (relative) indices.
    let half = view.len() / 2;
    let mut s = String::from("# faces first\ng a\n");
    for f in 0..half {
        s += "f";
        for v in view.face(f) {
            s += &format!(" {}/1", v + 1);
        }
        s += "\n";
    }
    for p in &m.positions {
        s += &format!("v {:?} {:?} {:?}\n", p[0], p[1], p[2]);
    }
    s += "vt 0 0\ng b\n";
    for f in half..view.len() {
        s += "f";
        for &v in view.face(f) {
            s += &format!(" {}", v as i64 - n as i64);
        }
        s += "\n";
    }
    files.push(dir.join("mesh.obj"));
    std::fs::write(files.last().unwrap(), s).unwrap();
    // OFF.
    let mut s = format!("OFF\n{n} {} 0\n", view.len());
    for p in &m.positions {
        s += &format!("{:?} {:?} {:?}\n", p[0], p[1], p[2]);
    }
    for f in 0..view.len() {
        let c = view.face(f);
        s += &format!("{}", c.len());
        for v in c {
            s += &format!(" {v}");
        }
        s += "\n";
    }
    files.push(dir.join("mesh.off"));
    std::fs::write(files.last().unwrap(), s).unwrap();
    // Binary and ASCII STL of the fan triangulation (welded on import).
    let tris = fan(m);
    let mut bin = vec![0u8; 80];
    bin.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    let mut ascii = String::from("solid t\n");
    for t in &tris {
        bin.extend_from_slice(&[0u8; 12]);
        ascii += "facet normal 0 0 1\nouter loop\n";
        for &v in t {
            let p = m.positions[v as usize];
            for c in p {
                bin.extend_from_slice(&(c as f32).to_le_bytes());
            }
            ascii += &format!(
                "vertex {:?} {:?} {:?}\n",
                p[0] as f32 as f64, p[1] as f32 as f64, p[2] as f32 as f64
            );
        }
        bin.extend_from_slice(&[0u8; 2]);
        ascii += "endloop\nendfacet\n";
    }
    ascii += "endsolid t\n";
    files.push(dir.join("bin.stl"));
    std::fs::write(files.last().unwrap(), bin).unwrap();
    files.push(dir.join("ascii.stl"));
    std::fs::write(files.last().unwrap(), ascii).unwrap();
    files
}

/// Imports through the binary; returns stderr. `extra` follows the paths.
fn import_cli(mesh: &Path, store: &Path, extra: &[&str]) -> String {
    let mut args = vec!["import", p(mesh), "-o", p(store)];
    args.extend_from_slice(extra);
    let (code, _, err) = run(&args);
    assert_eq!(code, 0, "{} {extra:?}: {err}", mesh.display());
    err
}

/// The bucket count import reports when it sorts externally (1 if silent).
fn buckets_in(stderr: &str) -> usize {
    stderr
        .lines()
        .find_map(|l| {
            let rest = l.split("half-edges sorted in ").nth(1)?;
            rest.split_whitespace().next()?.parse().ok()
        })
        .unwrap_or(1)
}

#[test]
fn a_tiny_memory_budget_gives_the_in_memory_store_for_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mesh = mixed_mesh(37);
    let files = write_formats(d, &mesh);
    let tmp = d.join("scratch-here");
    std::fs::create_dir(&tmp).unwrap();
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let field: &[&str] = if name == "ascii.ply" {
            &["--field", "confidence"]
        } else {
            &[]
        };
        let weld: &[&str] = if name == "le.ply" { &["--weld"] } else { &[] };
        for order in ["input", "hilbert"] {
            let opts = |memory: Option<&'static str>| {
                let mut o = vec!["--order", order];
                o.extend_from_slice(field);
                o.extend_from_slice(weld);
                if let Some(m) = memory {
                    o.extend_from_slice(&["--memory", m, "--tmp", p(&tmp)]);
                }
                o
            };
            let a = d.join(format!("{name}-{order}-mem.store"));
            let b = d.join(format!("{name}-{order}-ext.store"));
            let err_a = import_cli(f, &a, &opts(None));
            let err_b = import_cli(f, &b, &opts(Some(TINY)));
            assert_eq!(buckets_in(&err_a), 1, "{name}: {err_a}");
            assert!(buckets_in(&err_b) > 8, "{name} {order}: {err_b}");
            let (sa, sb) = (store_arrays(&a), store_arrays(&b));
            assert_eq!(sa.len(), if field.is_empty() { 5 } else { 6 }, "{name}");
            for ((fa, ba), (fb, bb)) in sa.iter().zip(&sb) {
                assert_eq!(fa, fb);
                assert!(ba == bb, "{name} --order {order}: {fa} differs");
            }
            let (ma, mb) = (Store::open(&a).unwrap(), Store::open(&b).unwrap());
            assert_eq!(ma.manifest, mb.manifest, "{name}");
            let expect = if order == "hilbert" {
                VertexOrder::Hilbert
            } else {
                VertexOrder::Input
            };
            assert_eq!(ma.manifest.order, expect);
        }
    }
    // The formats agree where their content does: polygon formats with
    // each other, STL (f32, welded, facet numbering) with each other.
    let arrays = |name: &str| store_arrays(&d.join(format!("{name}-input-mem.store")));
    assert!(arrays("mesh.obj") == arrays("mesh.off"));
    assert!(arrays("bin.stl") == arrays("ascii.stl"));
    assert!(std::fs::read_dir(&tmp).unwrap().next().is_none());
    assert!(temporaries(d).is_empty(), "{:?}", temporaries(d));
}

#[test]
fn a_mesh_in_memory_gives_the_store_of_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let files = write_formats(d, &mixed_mesh(23));
    for f in files
        .iter()
        .filter(|f| !f.to_string_lossy().ends_with(".stl"))
    {
        for memory in [None, Some(16 << 10)] {
            let cfg = ImportConfig {
                order: VertexOrder::Hilbert,
                memory,
                ..Default::default()
            };
            let a = d.join("from-file.store");
            let b = d.join("from-mesh.store");
            import(f, &a, &cfg, &Silent).unwrap();
            let mesh = read_mesh(f, &Default::default()).unwrap();
            let cfg = ImportConfig { force: true, ..cfg };
            import_mesh(&mesh, f, "x", 0, &b, &cfg, &Silent).unwrap();
            assert!(
                store_arrays(&a) == store_arrays(&b),
                "{}: import_mesh differs from import",
                f.display()
            );
            std::fs::remove_dir_all(&a).unwrap();
            std::fs::remove_dir_all(&b).unwrap();
        }
    }
}

/// Imports, decomposes (12 levels) and bands (the default split) `mesh`
/// written as DIR/NAME.ply; returns the bands' output directory.
fn pipeline(dir: &Path, name: &str, mesh: &Mesh, order: VertexOrder) -> PathBuf {
    let ply = dir.join(format!("{name}.ply"));
    write_mesh(&ply, mesh);
    let store = dir.join(format!("{name}.store"));
    let cfg = ImportConfig {
        order,
        memory: Some(64 << 10),
        ..Default::default()
    };
    import(&ply, &store, &cfg, &Silent).unwrap();
    let cfg = DecomposeConfig {
        levels: 12,
        ..Default::default()
    };
    decompose(&store, &cfg, &Silent).unwrap();
    let out = dir.join(format!("{name}.bands"));
    bands(&store, &out, &BandsConfig::default(), &Silent).unwrap();
    out
}

#[test]
fn a_shuffled_input_gives_the_same_bands_in_its_own_order() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let original = synth_mesh(Surface::Saddle, |c| c.grid = 45).mesh;
    let (shuffled, new_of) = shuffled(&original, 0x5eed);
    let reference = pipeline(d, "original", &original, VertexOrder::Input);
    let store = d.join("shuffled-hilbert.store");
    for (name, order) in [
        ("shuffled-hilbert", VertexOrder::Hilbert),
        ("shuffled-input", VertexOrder::Input),
        ("original-hilbert", VertexOrder::Hilbert),
    ] {
        let mesh = if name.starts_with("shuffled") {
            &shuffled
        } else {
            &original
        };
        let out = pipeline(d, name, mesh, order);
        // new_of maps the original's vertex numbers to this input's.
        let identity: Vec<u32> = (0..new_of.len() as u32).collect();
        let map = if name.starts_with("shuffled") {
            &new_of
        } else {
            &identity
        };
        for band in ["roughness", "waviness", "form"] {
            let want = read_ply_table(&reference.join(format!("{band}.ply")));
            let got = read_ply_table(&out.join(format!("{band}.ply")));
            assert_eq!(got.names, want.names);
            for (k, col) in want.names.iter().enumerate() {
                let scale = want.rows.iter().map(|r| r[k].abs()).fold(0.0, f64::max);
                let worst = (0..want.rows.len())
                    .map(|v| (got.rows[map[v] as usize][k] - want.rows[v][k]).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst <= 1e-12 * scale,
                    "{name} {band}.{col}: off by {worst:e} (scale {scale:e})"
                );
            }
            for (f, face) in want.faces.iter().enumerate() {
                let mapped: Vec<u32> = face.iter().map(|&v| map[v as usize]).collect();
                assert_eq!(got.faces[f], mapped, "{name} {band}: face {f}");
            }
        }
        let summary = |o: &Path| -> serde_json::Value {
            serde_json::from_slice(&std::fs::read(o.join("summary.json")).unwrap()).unwrap()
        };
        let (want, got) = (summary(&reference), summary(&out));
        let mut compared = 0;
        for b in 0..3 {
            for key in ["Sa", "Sq", "Sp", "Sv", "Sz", "Ssk", "Sku"] {
                let (Some(w), Some(g)) = (
                    want["bands"][b]["parameters"][key].as_f64(),
                    got["bands"][b]["parameters"][key].as_f64(),
                ) else {
                    continue;
                };
                // Ssk and Sku are ratios of moments whose rounding is
                // relative to E|h|³/σ³ and E h⁴/σ⁴ (near 1 and 3), not to
                // the skewness, which may be near 0.
                let scale = match key {
                    "Ssk" | "Sku" => w.abs().max(1.0),
                    _ => w.abs().max(1e-300),
                };
                assert!(
                    (w - g).abs() <= 1e-12 * scale,
                    "{name} band {b} {key}: {g} vs {w}"
                );
                compared += 1;
            }
        }
        assert!(compared >= 14, "{compared} parameters compared");
    }
    // The Hilbert store really is reordered, and its order is a permutation
    // with its inverse.
    let s = Store::open(&store).unwrap();
    let (s2i, i2s) = (s.store_to_input(), s.input_to_store());
    assert!(s2i.iter().enumerate().any(|(k, &v)| k as u32 != v));
    assert!(
        s2i.iter()
            .enumerate()
            .all(|(k, &v)| i2s[v as usize] == k as u32)
    );
}

/// An import that must fail with exit 1 naming `mesh` and `place`, leaving
/// no store and no temporary file beside it or in its `--tmp` directory.
fn assert_fails_clean(dir: &Path, mesh: &Path, extra: &[&str], place: &str) {
    let store = dir.join("out.store");
    let tmp = dir.join("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    for with_tmp in [false, true] {
        let mut args = vec!["import", p(mesh), "-o", p(&store), "--memory", TINY];
        if with_tmp {
            args.extend_from_slice(&["--tmp", p(&tmp)]);
        }
        args.extend_from_slice(extra);
        let (code, _, err) = run(&args);
        let name = mesh.file_name().unwrap().to_string_lossy();
        assert_eq!(code, 1, "{name}: {err}");
        assert!(err.contains(name.as_ref()), "{name}: {err}");
        assert!(err.contains(place), "{name}: no `{place}` in {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!store.exists(), "{name}: store left behind");
        assert!(
            temporaries(dir).is_empty(),
            "{name}: {:?}",
            temporaries(dir)
        );
        assert!(std::fs::read_dir(&tmp).unwrap().next().is_none());
    }
}

#[test]
fn temporary_files_are_removed_when_an_import_fails() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mesh = mixed_mesh(31);
    let n = mesh.positions.len();
    let files = write_formats(d, &mesh);
    let ascii_ply = std::fs::read_to_string(&files[1]).unwrap();
    // The last face's index out of range: found once every vertex is read
    // and the faces are read back (pass 2), with bucket files on disk.
    let last = ascii_ply.rfind("\n4 ").unwrap() + 1;
    let line_end = last + ascii_ply[last..].find('\n').unwrap();
    let bad = format!(
        "{}4 0 1 2 {n}{}",
        &ascii_ply[..last],
        &ascii_ply[line_end..]
    );
    let faces = mesh.faces.len();
    let last_quad = (0..faces)
        .rev()
        .find(|&f| mesh.faces.view().face(f).len() == 4)
        .unwrap();
    let bad_ply = d.join("range.ply");
    std::fs::write(&bad_ply, &bad).unwrap();
    let place = format!("face {last_quad}");
    assert_fails_clean(d, &bad_ply, &[], &place);
    assert_fails_clean(d, &bad_ply, &["--order", "input"], &place);
    // ... and with --weld, found while the faces are renumbered.
    assert_fails_clean(d, &bad_ply, &["--weld"], &place);
    // An OBJ face referring past the last vertex.
    let obj = std::fs::read_to_string(&files[2]).unwrap() + &format!("f 1 2 {}\n", n + 1);
    let bad_obj = d.join("range.obj");
    std::fs::write(&bad_obj, obj).unwrap();
    assert_fails_clean(d, &bad_obj, &[], &format!("face {faces}"));
    // A parse error after the vertices were written out.
    let cut = &ascii_ply[..ascii_ply.len() - ascii_ply.len() / 10];
    let cut_ply = d.join("cut.ply");
    std::fs::write(&cut_ply, cut).unwrap();
    assert_fails_clean(d, &cut_ply, &[], "line");
    // A non-finite field value, reported after the whole file is read.
    let nan = ascii_ply.replacen(" 0.5 ", " nan ", 1);
    assert_ne!(nan, ascii_ply);
    let nan_ply = d.join("nan.ply");
    std::fs::write(&nan_ply, nan).unwrap();
    assert_fails_clean(d, &nan_ply, &["--field", "confidence"], "vertex 0");
    // The input itself is untouched, and a good import leaves nothing either.
    let store = d.join("good.store");
    import_cli(
        &files[0],
        &store,
        &["--memory", TINY, "--tmp", p(&d.join("tmp"))],
    );
    assert!(temporaries(d).is_empty(), "{:?}", temporaries(d));
}

#[test]
fn memory_sizes_are_checked_as_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("m.ply");
    write_mesh(&mesh, &mixed_mesh(5));
    let store = dir.path().join("s");
    for bad in ["lots", "12X", "100", "-1G"] {
        let arg = format!("--memory={bad}");
        let (code, _, err) = run(&["import", p(&mesh), "-o", p(&store), &arg]);
        assert_eq!(code, 2, "--memory {bad}: {err}");
        assert!(err.contains("memory"), "{err}");
    }
    let (code, _, err) = run(&["import", p(&mesh), "-o", p(&store), "--order", "random"]);
    assert_eq!(code, 2, "{err}");
    for good in ["512M", "1.5G", "4096K", "1048576"] {
        let (code, _, err) = run(&[
            "import",
            p(&mesh),
            "-o",
            p(&store),
            "--memory",
            good,
            "--force",
        ]);
        assert_eq!(code, 0, "--memory {good}: {err}");
    }
}

#[test]
fn a_killed_import_leaves_temporaries_that_the_next_import_removes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mesh = d.join("big.ply");
    write_mesh(&mesh, &mixed_mesh(301));
    let store = d.join("s.store");
    let tmp = d.join("tmp");
    // Killed while it works (a budget this small makes it slow).
    let mut child = bin()
        .args(["-q", "import", p(&mesh), "-o", p(&store), "--memory", "4K"])
        .args(["--tmp", p(&tmp)])
        .spawn()
        .unwrap();
    let scratch = tmp.join(format!(".s.store.scratch-{}", child.id()));
    let t0 = std::time::Instant::now();
    while !scratch.join(".owner").exists() {
        assert!(t0.elapsed().as_secs() < 60, "import never started");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let building = d.join(format!(".s.store.tmp-{}", child.id()));
    assert!(building.exists() && scratch.exists());
    // Leftovers of another host (a shared file system) or without an owner
    // are not this import's to judge.
    let foreign = d.join(".s.store.tmp-12345");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join(".owner"), "some-other-host 12345").unwrap();
    let unowned = d.join(".s.store.scratch-23456");
    std::fs::create_dir(&unowned).unwrap();
    let err = import_cli(&mesh, &store, &["--tmp", p(&tmp)]);
    assert!(err.contains("left by a killed import"), "{err}");
    assert!(!building.exists() && !scratch.exists());
    assert!(foreign.exists() && unowned.exists());
    assert!(Store::open(&store).is_ok());
    assert!(!store.join(".owner").exists());
}
