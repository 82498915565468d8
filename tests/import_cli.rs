//! `import` from the user's side: every format gives the same store, and bad
//! input gives one line naming the file and the place, exit 1, no store.

use std::path::Path;

use meshbands::mesh::Mesh;

use crate::util::*;

/// A small mesh: a 3×3 grid of quads split into triangles, with a bump.
fn small_mesh() -> Mesh {
    grid_mesh(4, 0.5, |i, j| 0.1 * ((i * j) as f64).sin())
}

fn tris(m: &Mesh) -> Vec<[u32; 3]> {
    (0..m.faces.len())
        .map(|f| m.faces.view().face(f).try_into().unwrap())
        .collect()
}

fn write_all_formats(dir: &Path, m: &Mesh) -> Vec<std::path::PathBuf> {
    let n = m.positions.len();
    let t = tris(m);
    let mut out = Vec::new();
    // PLY ASCII with extra vertex and face properties.
    let mut s = format!(
        "ply\nformat ascii 1.0\ncomment test\nelement vertex {n}\nproperty float confidence\nproperty double x\nproperty double y\nproperty double z\nproperty uchar red\nelement face {}\nproperty list uchar int vertex_indices\nproperty int flags\nend_header\n",
        t.len()
    );
    for p in &m.positions {
        s += &format!("0.5 {:?} {:?} {:?} 7\n", p[0], p[1], p[2]);
    }
    for f in &t {
        s += &format!("3 {} {} {} 1\n", f[0], f[1], f[2]);
    }
    out.push(dir.join("ascii.ply"));
    std::fs::write(out.last().unwrap(), s).unwrap();
    // PLY binary big-endian, uint indices with a ushort count, extra element.
    let mut b = format!(
        "ply\nformat binary_big_endian 1.0\nelement vertex {n}\nproperty double x\nproperty double y\nproperty double z\nproperty short tag\nelement face {}\nproperty list ushort uint vertex_index\nelement camera 1\nproperty float k\nend_header\n",
        t.len()
    )
    .into_bytes();
    for p in &m.positions {
        for c in p {
            b.extend_from_slice(&c.to_be_bytes());
        }
        b.extend_from_slice(&(-3i16).to_be_bytes());
    }
    for f in &t {
        b.extend_from_slice(&3u16.to_be_bytes());
        for v in f {
            b.extend_from_slice(&v.to_be_bytes());
        }
    }
    b.extend_from_slice(&1.5f32.to_be_bytes());
    out.push(dir.join("be.ply"));
    std::fs::write(out.last().unwrap(), b).unwrap();
    // PLY binary little-endian from the project's writer.
    out.push(dir.join("le.ply"));
    write_mesh(out.last().unwrap(), m);
    // OBJ with v/vt/vn forms and negative indices.
    let mut s = String::from("# test\no grid\n");
    for p in &m.positions {
        s += &format!("v {:?} {:?} {:?}\n", p[0], p[1], p[2]);
    }
    s += "vt 0 0\nvn 0 0 1\n";
    for (k, f) in t.iter().enumerate() {
        if k % 2 == 0 {
            s += &format!("f {}/1/1 {}//1 {}/1\n", f[0] + 1, f[1] + 1, f[2] + 1);
        } else {
            s += &format!(
                "f {} {} {}\n",
                f[0] as i64 - n as i64,
                f[1] as i64 - n as i64,
                f[2] as i64 - n as i64
            );
        }
    }
    out.push(dir.join("mesh.obj"));
    std::fs::write(out.last().unwrap(), s).unwrap();
    // OFF.
    let mut s = format!("OFF\n# comment\n{n} {} 0\n", t.len());
    for p in &m.positions {
        s += &format!("{:?} {:?} {:?}\n", p[0], p[1], p[2]);
    }
    for f in &t {
        s += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
    }
    out.push(dir.join("mesh.off"));
    std::fs::write(out.last().unwrap(), s).unwrap();
    out
}

fn store_bytes(store: &Path) -> Vec<Vec<u8>> {
    ["csr.mb", "geom.mb", "values.mb", "faces.mb", "order.mb"]
        .iter()
        .map(|f| std::fs::read(store.join(f)).unwrap())
        .collect()
}

#[test]
fn every_format_gives_the_same_store() {
    let dir = tempfile::tempdir().unwrap();
    let m = small_mesh();
    let files = write_all_formats(dir.path(), &m);
    let mut stores = Vec::new();
    for f in &files {
        let store = dir.path().join(format!(
            "{}.store",
            f.file_name().unwrap().to_string_lossy()
        ));
        let (code, _, err) = run(&["--quiet", "import", p(f), "-o", p(&store)]);
        assert_eq!(code, 0, "{}: {err}", f.display());
        stores.push(store_bytes(&store));
    }
    for (k, s) in stores.iter().enumerate() {
        assert!(
            s == &stores[0],
            "{} gives a different store",
            files[k].display()
        );
    }
}

/// `import --threads` bounds the workers; the store is the same bytes for
/// one thread or three (and a count past four per core is refused).
#[test]
fn import_threads_give_the_same_store() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("m.ply");
    write_mesh(
        &mesh,
        &synth_mesh(meshbands::synth::Surface::Saddle, |c| c.grid = 150).mesh,
    );
    let mut stores = Vec::new();
    for t in ["1", "3"] {
        let store = dir.path().join(format!("t{t}"));
        let (code, _, err) = run(&[
            "--quiet",
            "import",
            p(&mesh),
            "-o",
            p(&store),
            "--threads",
            t,
        ]);
        assert_eq!(code, 0, "--threads {t}: {err}");
        let mut bytes = store_bytes(&store);
        bytes.push(std::fs::read(store.join("manifest.mb")).unwrap());
        stores.push(bytes);
    }
    assert!(
        stores[0] == stores[1],
        "--threads 1 and 3 give other stores"
    );
    let (code, _, err) = run(&[
        "import",
        p(&mesh),
        "-o",
        p(&dir.path().join("x")),
        "--threads",
        "100000",
    ]);
    assert_eq!(code, 2, "{err}");
}

#[test]
fn stl_facets_are_welded_into_the_same_store() {
    let dir = tempfile::tempdir().unwrap();
    // Positions exactly representable in f32, as STL stores them.
    let mut m = small_mesh();
    m.positions
        .iter_mut()
        .for_each(|p| p[2] = (p[2] as f32) as f64);
    let reference = dir.path().join("ref.ply");
    write_mesh(&reference, &m);
    let mut ascii = String::from("solid t\n");
    let mut bin = vec![0u8; 80];
    bin.extend_from_slice(&(tris(&m).len() as u32).to_le_bytes());
    for f in tris(&m) {
        ascii += "facet normal 0 0 1\nouter loop\n";
        bin.extend_from_slice(&[0u8; 12]);
        for v in f {
            let q = m.positions[v as usize];
            ascii += &format!("vertex {:?} {:?} {:?}\n", q[0], q[1], q[2]);
            for c in q {
                bin.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
        ascii += "endloop\nendfacet\n";
        bin.extend_from_slice(&[0u8; 2]);
    }
    ascii += "endsolid t\n";
    std::fs::write(dir.path().join("a.stl"), ascii).unwrap();
    std::fs::write(dir.path().join("b.stl"), bin).unwrap();
    let mut out = Vec::new();
    for f in ["ref.ply", "a.stl", "b.stl"] {
        let store = dir.path().join(format!("{f}.store"));
        let (code, _, err) = run(&["--quiet", "import", p(&dir.path().join(f)), "-o", p(&store)]);
        assert_eq!(code, 0, "{f}: {err}");
        out.push(store_bytes(&store));
    }
    // The grid's vertices appear in facet order 0,1,5,... not 0..16, so
    // compare what does not depend on numbering: sizes and vertex count.
    let info = |f: &str| {
        let (code, o, _) = run(&["info", "--json", p(&dir.path().join(format!("{f}.store")))]);
        assert_eq!(code, 0);
        let v: serde_json::Value = serde_json::from_str(&o).unwrap();
        (
            v["manifest"]["vertex_count"].clone(),
            v["manifest"]["stats"]["edges"].clone(),
            v["manifest"]["stats"]["boundary_edges"].clone(),
        )
    };
    assert_eq!(info("a.stl"), info("ref.ply"));
    assert_eq!(info("b.stl"), info("ref.ply"));
    assert!(out[1] == out[2], "ASCII and binary STL give the same store");
}

/// Asserts an import fails with exit 1, a one-line message naming the file
/// and containing `place`, and leaves no store or temporary behind.
fn assert_refused(dir: &Path, name: &str, content: &[u8], extra: &[&str], place: &str) {
    let mesh = dir.join(name);
    std::fs::write(&mesh, content).unwrap();
    let store = dir.join(format!("{name}.store"));
    let mut args = vec!["import", p(&mesh), "-o", p(&store)];
    args.extend_from_slice(extra);
    let (code, _, err) = run(&args);
    assert_eq!(code, 1, "{name}: {err}");
    assert!(
        err.contains(name),
        "{name}: message does not name the file: {err}"
    );
    assert!(
        err.contains(place),
        "{name}: message lacks `{place}`: {err}"
    );
    let errors: Vec<&str> = err.lines().filter(|l| l.contains("error")).collect();
    assert!(
        errors.len() == 1 && errors[0].starts_with("meshbands: error: "),
        "{name}: one error line: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!store.exists(), "{name}: store left behind");
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(
        leftovers.is_empty(),
        "{name}: temporaries left: {leftovers:?}"
    );
}

#[test]
fn bad_input_is_named_with_its_place_and_leaves_no_store() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let head = |nv: usize, nf: usize| {
        format!(
            "ply\nformat ascii 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\nelement face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
        )
    };
    let good_v = "0 0 0\n1 0 0\n0 1 0\n";
    // Truncated binary file.
    let mut le = Vec::new();
    write_mesh(&d.join("full.ply"), &small_mesh());
    le.extend_from_slice(&std::fs::read(d.join("full.ply")).unwrap());
    le.truncate(le.len() - 30);
    assert_refused(d, "truncated.ply", &le, &[], "byte");
    // Counts that do not match the data.
    assert_refused(
        d,
        "short.ply",
        format!("{}0 0 0\n1 0 0\n", head(3, 1)).as_bytes(),
        &[],
        "line",
    );
    // A face index out of range.
    assert_refused(
        d,
        "range.ply",
        format!("{}{good_v}3 0 1 7\n", head(3, 1)).as_bytes(),
        &[],
        "face 0",
    );
    // NaN and infinite coordinates.
    assert_refused(
        d,
        "nan.ply",
        format!("{}0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n", head(3, 1)).as_bytes(),
        &[],
        "vertex 1",
    );
    assert_refused(
        d,
        "inf.obj",
        b"v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n",
        &[],
        "vertex 2",
    );
    // A face with fewer than 3 vertices.
    assert_refused(
        d,
        "two.ply",
        format!("{}{good_v}2 0 1\n", head(3, 1)).as_bytes(),
        &[],
        "face 0",
    );
    // An unknown PLY type.
    assert_refused(
        d,
        "type.ply",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float128 x\nend_header\n",
        &[],
        "line 4",
    );
    // An empty mesh.
    assert_refused(d, "empty.ply", head(0, 0).as_bytes(), &[], "no ");
    assert_refused(d, "empty.off", b"OFF\n0 0 0\n", &[], "no ");
    // A --field the file does not have.
    assert_refused(
        d,
        "field.ply",
        format!("{}{good_v}3 0 1 2\n", head(3, 1)).as_bytes(),
        &["--field", "deviation"],
        "deviation",
    );
    // A non-mesh file.
    assert_refused(
        d,
        "notes.txt",
        b"hello, this is not a mesh\n",
        &[],
        "not a mesh",
    );
    // An unreadable (missing) file.
    let (code, _, err) = run(&[
        "import",
        p(&d.join("missing.ply")),
        "-o",
        p(&d.join("m.store")),
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("missing.ply"), "{err}");
}

/// Writes the small mesh to DIR/m.ply and imports it into DIR/s.
fn imported_small_mesh(d: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let (mesh, store) = (d.join("m.ply"), d.join("s"));
    write_mesh(&mesh, &small_mesh());
    assert_eq!(run(&["--quiet", "import", p(&mesh), "-o", p(&store)]).0, 0);
    (mesh, store)
}

#[test]
fn an_existing_store_is_refused_without_force_and_never_damaged() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (mesh, store) = imported_small_mesh(d);
    let before = store_bytes(&store);
    let (code, _, err) = run(&["import", p(&mesh), "-o", p(&store)]);
    assert_eq!(code, 1);
    assert!(
        err.contains("already exists") && err.contains("--force"),
        "{err}"
    );
    // A failing import with --force leaves the old store as it was.
    std::fs::write(
        d.join("bad.ply"),
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n",
    )
    .unwrap();
    let (code, _, _) = run(&["import", p(&d.join("bad.ply")), "-o", p(&store), "--force"]);
    assert_eq!(code, 1);
    assert!(
        store_bytes(&store) == before,
        "store damaged by a failed --force import"
    );
    let (code, _, err) = run(&[
        "--quiet",
        "import",
        p(&mesh),
        "-o",
        p(&store),
        "--force",
        "--boundary",
        "free",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(store_bytes(&store) != before, "--force replaced the store");
}

#[test]
fn info_reports_what_import_found() {
    let dir = tempfile::tempdir().unwrap();
    let store = import_into(
        dir.path(),
        "awk",
        &awkward_mesh(),
        meshbands::vocab::BoundaryPolicy::Free,
    );
    let (code, text, err) = run(&["info", p(&store)]);
    assert_eq!(code, 0, "{err}");
    for want in [
        "vertices",
        "boundary",
        "loops",
        "non-manifold",
        "isolated         1",
        "degenerate       2",
        "clamped",
        "fallback",
        "mean edge length",
        "levels           0",
        "vertex areas     mixed\n",
    ] {
        assert!(text.contains(want), "info lacks `{want}`:\n{text}");
    }
    decompose_store(&store, 3, 1, 8192);
    let (_, json, _) = run(&["info", "--json", p(&store)]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["levels"], 3);
    assert!(v["detail_bytes_per_vertex_level"].as_f64().unwrap() > 0.0);
    assert_eq!(
        (&v["areas"], &v["areas_recorded"]),
        (&"mixed".into(), &true.into())
    );
    // A store of an earlier format records no areas: barycentric, said so.
    let old = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/compat/v4/gaussian/store");
    let (code, text, err) = run(&["info", p(&old)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        text.contains("vertex areas     barycentric (not recorded: imported by an older release)"),
        "{text}"
    );
}

/// Names beside `store` that an import leaves while it runs (`.NAME.tmp-PID`,
/// `.NAME.scratch-PID`, `.NAME.old-PID`).
fn import_temporaries(store: &Path) -> Vec<std::path::PathBuf> {
    let name = store.file_name().unwrap().to_string_lossy().into_owned();
    std::fs::read_dir(store.parent().unwrap())
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&format!(".{name}."))
        })
        .collect()
}

#[test]
fn import_force_replaces_only_a_store() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mesh = d.join("m.ply");
    write_mesh(&mesh, &small_mesh());
    let photos = d.join("photos");
    std::fs::create_dir(&photos).unwrap();
    std::fs::write(photos.join("a.jpg"), b"precious").unwrap();
    let file = d.join("notes.txt");
    std::fs::write(&file, b"precious").unwrap();
    let fake = d.join("fake");
    std::fs::create_dir(&fake).unwrap();
    std::fs::write(fake.join("manifest.mb"), [b'M'; 64]).unwrap();
    let cases = [
        (&photos, "a directory without manifest.mb"),
        (&file, "a file"),
        (&fake, "manifest.mb: byte 0"),
    ];
    for (target, why) in cases {
        let before = files_of(d);
        let (code, _, err) = run(&["import", p(&mesh), "-o", p(target), "--force"]);
        assert_eq!(code, 1, "{err}");
        assert!(
            err.contains(&format!("{}: not a meshbands store", target.display()))
                && err.contains(why),
            "{err}"
        );
        assert_eq!(files_of(d), before, "{}: changed", target.display());
        assert!(files_of(&photos) == [("a.jpg".to_string(), b"precious".to_vec())]);
        assert!(import_temporaries(target).is_empty(), "{err}");
    }
    // `run` imports with --force into OUT/store: the same rule.
    let out = d.join("out");
    std::fs::create_dir_all(out.join("store")).unwrap();
    std::fs::write(out.join("store").join("a.jpg"), b"precious").unwrap();
    let (code, _, err) = run(&["--quiet", "run", p(&mesh), "-o", p(&out), "--levels", "2"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("not a meshbands store"), "{err}");
    assert_eq!(
        std::fs::read(out.join("store").join("a.jpg")).unwrap(),
        b"precious"
    );
    // A store is replaced.
    let (_, store) = imported_small_mesh(d);
    let (code, _, err) = run(&["--quiet", "import", p(&mesh), "-o", p(&store), "--force"]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn import_force_refuses_a_locked_store_before_reading_the_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (mesh, store) = imported_small_mesh(d);
    let before = store_bytes(&store);
    // Held as a running decompose holds it.
    let lock = std::fs::File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(store.join("lock"))
        .unwrap();
    lock.try_lock().unwrap();
    // The mesh is valid, or missing: either way the refusal is about the
    // store, so the mesh was not opened.
    for m in [mesh.clone(), d.join("missing.ply")] {
        let (code, _, err) = run(&["import", p(&m), "-o", p(&store), "--force"]);
        assert_eq!(code, 1, "{err}");
        assert!(
            err.contains(&format!("{}: store is locked", store.display())),
            "{err}"
        );
        assert!(
            !err.lines().any(|l| l.ends_with("] read")),
            "stage `read` started: {err}"
        );
        assert!(import_temporaries(&store).is_empty(), "{err}");
        assert!(store_bytes(&store) == before, "store changed");
    }
    drop(lock);
    let (code, _, err) = run(&["--quiet", "import", p(&mesh), "-o", p(&store), "--force"]);
    assert_eq!(code, 0, "{err}");
}

/// Runs the binary under `ulimit -v` (2 GB of address space) and kills it
/// after `secs`; returns (exit code, stderr), code -1 if it was killed.
fn run_limited(args: &[&str], secs: u64) -> (i32, String) {
    let mut child = std::process::Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 2000000 && exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_meshbands"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let code = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status.code().unwrap_or(-1);
        }
        if t0.elapsed() > std::time::Duration::from_secs(secs) {
            child.kill().unwrap();
            child.wait().unwrap();
            break -1;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    (code, err)
}

#[test]
fn import_refuses_devices_pipes_and_directories_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let fifo = d.join("mesh.ply");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    let mut cases = vec![
        ("/dev/zero".into(), "a character device"),
        ("/dev/urandom".into(), "a character device"),
        (d.to_path_buf(), "a directory"),
        (
            std::path::PathBuf::from("-"),
            "reading a mesh from standard input is not supported",
        ),
    ];
    if made.is_ok_and(|s| s.success()) {
        cases.push((fifo, "a pipe (FIFO)"));
    }
    for (input, what) in cases {
        let store = d.join("s");
        let (code, err) = run_limited(&["import", p(&input), "-o", p(&store)], 20);
        assert_eq!(code, 1, "{}: {err}", input.display());
        assert!(
            err.contains(&format!("{}: file: {what}", input.display())),
            "{err}"
        );
        assert!(!store.exists());
        assert!(import_temporaries(&store).is_empty(), "{err}");
    }
}

#[test]
fn coordinates_beyond_1e48_are_refused_and_up_to_it_every_parameter_is_finite() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut mesh = synth_mesh(meshbands::synth::Surface::Saddle, |c| c.grid = 41).mesh;
    let largest = mesh
        .positions
        .iter()
        .flatten()
        .fold(0.0f64, |m, c| m.max(c.abs()));
    let obj = |name: &str, scale: f64| {
        let mut s = String::new();
        for p in &mesh.positions {
            let q = p.map(|c| c / largest * scale);
            s += &format!("v {:e} {:e} {:e}\n", q[0], q[1], q[2]);
        }
        for f in tris(&mesh) {
            s += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        let path = d.join(name);
        std::fs::write(&path, s).unwrap();
        path
    };
    let summary = |mesh: &Path, out: &str| {
        let out = d.join(out);
        let args = ["--quiet", "run", p(mesh), "-o", p(&out), "--levels", "6"];
        let (code, _, err) = run(&[&args[..], &["--end-effects", "include"]].concat());
        assert_eq!(code, 0, "{err}");
        let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["bands"].as_array().unwrap().clone()
    };
    let (unit, huge) = (
        summary(&obj("unit.obj", 1.0), "unit"),
        summary(&obj("huge.obj", 1e48), "huge"),
    );
    for (a, b) in unit.iter().zip(&huge) {
        if a["parameters"].is_null() {
            continue;
        }
        for k in ["Sa", "Sq", "Sp", "Sv", "Sz", "Ssk", "Sku"] {
            let (x, y) = (a["parameters"][k].as_f64(), b["parameters"][k].as_f64());
            let (x, y) = (x.unwrap(), y.unwrap_or(f64::NAN));
            let scale = if matches!(k, "Ssk" | "Sku") {
                1.0
            } else {
                1e48
            };
            assert!(
                (y / scale - x).abs() <= 1e-9 * x.abs().max(1e-3),
                "{}.{k}: {x} at unit scale, {y} at 1e48",
                a["name"]
            );
        }
    }
    // Beyond: refused, naming the file, line and vertex.
    let mut lines: Vec<String> = std::fs::read_to_string(d.join("huge.obj"))
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    lines[7] = "v 0 0 1.5e48".into();
    std::fs::write(d.join("beyond.obj"), lines.join("\n") + "\n").unwrap();
    let store = d.join("beyond.store");
    let (code, _, err) = run(&["import", p(&d.join("beyond.obj")), "-o", p(&store)]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("beyond.obj: line 8: vertex 7: coordinate z = 1.5e48 is beyond ±1e48"),
        "{err}"
    );
    assert!(!store.exists());
    // A mesh in memory: the vertex.
    mesh.positions[5][1] = -1e60;
    let cfg = meshbands::import::ImportConfig::default();
    let e = meshbands::import::import_mesh(
        &mesh,
        Path::new("mem"),
        "synth",
        0,
        &store,
        &cfg,
        &meshbands::progress::Silent,
    )
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "mem: vertex 5: coordinate y = -1e60 is beyond ±1e48 (the areal parameters would overflow)"
    );
}

#[test]
fn faces_of_more_than_255_corners_and_ambiguous_ply_headers_are_refused_at_import() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // An n-gon: n vertices on a circle, one face.
    let ngon = |n: usize| {
        let mut s = String::new();
        for k in 0..n {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            s += &format!("v {} {} {}\n", a.cos(), a.sin(), 0.01 * (7.0 * a).sin());
        }
        let corners: Vec<String> = (1..=n).map(|k| k.to_string()).collect();
        s + "f " + &corners.join(" ") + "\n"
    };
    assert_refused(
        d,
        "ngon.obj",
        ngon(256).as_bytes(),
        &[],
        "face 0: 256 corners",
    );
    // 255 corners go all the way to the bands' PLY.
    std::fs::write(d.join("ok.obj"), ngon(255)).unwrap();
    let out = d.join("out");
    let (code, _, err) = run(&[
        "--quiet",
        "run",
        p(&d.join("ok.obj")),
        "-o",
        p(&out),
        "--levels",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        read_ply_table(&out.join("roughness.ply")).faces[0].len(),
        255
    );

    let ply = |vertex_props: &str, face_props: &str, faces: &str| {
        format!(
            "ply\nformat ascii 1.0\nelement vertex 3\n{vertex_props}element face 1\n{face_props}end_header\n0 0 0\n1 0 0\n0 1 0\n{faces}\n"
        )
    };
    let xyz = "property float x\nproperty float y\nproperty float z\n";
    let list = "property list uchar int vertex_indices\n";
    // A count beyond its type: 256 in a uchar.
    let many: Vec<&str> = ["0", "1", "2"].iter().cycle().take(256).copied().collect();
    let text = ply(xyz, list, &format!("256 {}", many.join(" ")));
    assert_refused(
        d,
        "uchar.ply",
        text.as_bytes(),
        &[],
        "line 13: list length 256",
    );
    // The same property twice.
    let twice = "property float x\nproperty float x\nproperty float z\n";
    let text = ply(twice, list, "3 0 1 2");
    assert_refused(
        d,
        "x.ply",
        text.as_bytes(),
        &[],
        "line 5: second property `x`",
    );
    let text = ply(xyz, &format!("{list}{list}"), "3 0 1 2 3 0 2 1");
    assert_refused(
        d,
        "list.ply",
        text.as_bytes(),
        &[],
        "line 9: second property `vertex_indices`",
    );
}

#[test]
fn tristrips_ply_imports_as_triangles_and_range_grid_is_refused_saying_why() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The small grid as two strips per row of quads, as Cyberware scans store it.
    let m = small_mesh();
    let mut entries = Vec::new();
    for j in 0..3u32 {
        for i in 0..4u32 {
            entries.extend([j * 4 + i, (j + 1) * 4 + i].map(i64::from));
        }
        entries.push(-1);
    }
    let mut text = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\nelement tristrips 1\nproperty list int int vertex_indices\nend_header\n",
        m.positions.len()
    );
    for q in &m.positions {
        text += &format!("{:?} {:?} {:?}\n", q[0], q[1], q[2]);
    }
    let list: Vec<String> = entries.iter().map(|e| e.to_string()).collect();
    text += &format!("{} {}\n", entries.len(), list.join(" "));
    let strips = d.join("strips.ply");
    std::fs::write(&strips, text).unwrap();
    let out = d.join("out");
    let (code, _, err) = run(&["--quiet", "run", p(&strips), "-o", p(&out), "--levels", "2"]);
    assert_eq!(code, 0, "{err}");
    let (_, json, _) = run(&["info", "--json", p(&out.join("store"))]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["manifest"]["face_count"], 18, "{json}");
    assert_eq!(v["manifest"]["stats"]["boundary_edges"], 12, "{json}");
    assert_eq!(read_ply_table(&out.join("roughness.ply")).faces.len(), 18);

    let grid = "ply\nformat ascii 1.0\nobj_info num_cols 2\nobj_info num_rows 2\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement range_grid 4\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n1 0\n1 1\n1 2\n0\n";
    assert_refused(
        d,
        "grid.ply",
        grid.as_bytes(),
        &[],
        "line 9: range_grid PLY (a range image: 4 grid cells",
    );
}

#[test]
fn import_records_the_unit_and_the_source_hash_and_info_shows_them() {
    use sha2::Digest;
    let d = tempfile::tempdir().unwrap();
    let mesh = d.path().join("m.ply");
    write_mesh(&mesh, &small_mesh());
    let hash: String = sha2::Sha256::digest(std::fs::read(&mesh).unwrap())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    for (units, want) in [
        (None, "mm"),
        (Some("um"), "um"),
        (Some("m"), "m"),
        (Some("nm"), "nm"),
    ] {
        let store = d.path().join(format!("s-{want}"));
        let mut args = vec!["-q", "import", p(&mesh), "-o", p(&store)];
        if let Some(u) = units {
            args.extend(["--units", u]);
        }
        let (code, _, err) = run(&args);
        assert_eq!(code, 0, "{err}");
        let m = meshbands::store::read_manifest(&store.join("manifest.mb")).unwrap();
        assert_eq!(m.recorded.units.map(|u| u.symbol()), Some(want));
        assert_eq!(m.recorded.source_sha256.as_deref(), Some(hash.as_str()));
        assert!(m.recorded.source_mtime.unwrap() > 1_600_000_000);
        let (code, text, err) = run(&["info", p(&store)]);
        assert_eq!(code, 0, "{err}");
        assert!(
            text.contains(&format!("units            {want} ")),
            "{text}"
        );
        assert!(text.contains(&format!("source sha256    {hash}")), "{text}");
        assert!(
            text.contains("mean edge length 5.") && text.contains(&format!(" {want}\n")),
            "{text}"
        );
        let (code, json, _) = run(&["info", p(&store), "--json"]);
        assert_eq!(code, 0);
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(v["units"], want);
        assert_eq!(v["source_sha256"], hash.as_str());
    }
    let (code, _, err) = run(&[
        "import",
        p(&mesh),
        "-o",
        p(&d.path().join("x")),
        "--units",
        "inch",
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("unknown unit `inch`: use m, mm, um or nm"),
        "{err}"
    );
}
