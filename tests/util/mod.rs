//! Shared helpers of the integration tests: meshes, the binary, PLY reading.

#![allow(dead_code)]

pub mod fuzz;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

use meshbands::export::write_mesh_ply;
use meshbands::import::{ImportConfig, import};
use meshbands::mesh::{FaceBuf, Mesh};
use meshbands::progress::Silent;
use meshbands::relax::{DecomposeConfig, decompose};
use meshbands::synth::{self, Surface, SynthConfig};
use meshbands::vocab::{BoundaryPolicy, VertexAreas};

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshbands"))
}

/// Runs the binary; returns (exit code, stdout, stderr).
pub fn run(args: &[&str]) -> (i32, String, String) {
    let out: Output = bin().args(args).output().expect("binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

pub fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8 temp path")
}

pub fn write_mesh(path: &Path, mesh: &Mesh) {
    write_mesh_ply(path, &mesh.positions, &[], mesh.faces.view()).expect("write ply");
}

pub fn synth_mesh(surface: Surface, f: impl FnOnce(&mut SynthConfig)) -> synth::Synth {
    let mut cfg = SynthConfig::new(surface);
    f(&mut cfg);
    synth::generate(&cfg)
}

/// Writes `mesh` to DIR/NAME.ply and imports it into DIR/NAME.store.
pub fn import_into(dir: &Path, name: &str, mesh: &Mesh, boundary: BoundaryPolicy) -> PathBuf {
    import_with_areas(dir, name, mesh, boundary, VertexAreas::default())
}

/// [`import_into`] with the given vertex areas.
pub fn import_with_areas(
    dir: &Path,
    name: &str,
    mesh: &Mesh,
    boundary: BoundaryPolicy,
    areas: VertexAreas,
) -> PathBuf {
    let ply = dir.join(format!("{name}.ply"));
    write_mesh(&ply, mesh);
    let store = dir.join(format!("{name}.store"));
    let cfg = ImportConfig {
        boundary,
        areas,
        ..Default::default()
    };
    import(&ply, &store, &cfg, &Silent).expect("import");
    store
}

pub fn decompose_store(store: &Path, levels: u32, threads: usize, chunk_rows: usize) {
    let cfg = DecomposeConfig {
        levels,
        threads: Some(threads),
        chunk_rows,
        ..Default::default()
    };
    decompose(store, &cfg, &Silent).expect("decompose");
}

/// Decomposes `store` with the gaussian scheme, cut-offs `mm` in
/// millimetres (mesh units are mm), on `threads` threads.
pub fn decompose_gaussian_mm(store: &Path, mm: &[f64], threads: usize, tolerance: Option<f64>) {
    let cfg = DecomposeConfig {
        levels: mm.len() as u32,
        threads: Some(threads),
        scheme: meshbands::vocab::Scheme::Gaussian {
            cutoffs: mm.to_vec(),
            units: meshbands::vocab::LengthUnit::Mm,
        },
        tolerance,
        ..Default::default()
    };
    decompose(store, &cfg, &Silent).expect("decompose");
}

/// A binary little-endian PLY of `double`, `float` and `uchar` vertex
/// properties, as `bands` writes; every value read as f64.
pub struct PlyTable {
    pub names: Vec<String>,
    pub rows: Vec<Vec<f64>>,
    pub faces: Vec<Vec<u32>>,
}

impl PlyTable {
    pub fn col(&self, name: &str) -> Vec<f64> {
        let k = self
            .names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("no column {name}"));
        self.rows.iter().map(|r| r[k]).collect()
    }
    pub fn vec3(&self, a: &str, b: &str, c: &str) -> Vec<[f64; 3]> {
        let (x, y, z) = (self.col(a), self.col(b), self.col(c));
        (0..x.len()).map(|i| [x[i], y[i], z[i]]).collect()
    }
}

pub fn read_ply_table(path: &Path) -> PlyTable {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("header end")
        + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    assert!(header.contains("format binary_little_endian 1.0"));
    let mut names = Vec::new();
    let mut sizes = Vec::new();
    let (mut nv, mut nf) = (0usize, 0usize);
    let mut in_vertex = false;
    for line in header.lines() {
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.as_slice() {
            ["element", "vertex", n] => {
                nv = n.parse().unwrap();
                in_vertex = true;
            }
            ["element", "face", n] => {
                nf = n.parse().unwrap();
                in_vertex = false;
            }
            ["property", ty @ ("double" | "float" | "uchar"), name] if in_vertex => {
                names.push(name.to_string());
                sizes.push(match *ty {
                    "double" => 8,
                    "float" => 4,
                    _ => 1,
                });
            }
            _ => {}
        }
    }
    let mut at = end;
    let mut rows = Vec::with_capacity(nv);
    for _ in 0..nv {
        let row = sizes
            .iter()
            .map(|&size| {
                let v = match size {
                    8 => f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()),
                    4 => f64::from(f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap())),
                    _ => f64::from(bytes[at]),
                };
                at += size;
                v
            })
            .collect();
        rows.push(row);
    }
    let mut faces = Vec::with_capacity(nf);
    for _ in 0..nf {
        let k = bytes[at] as usize;
        at += 1;
        faces.push(
            (0..k)
                .map(|j| u32::from_le_bytes(bytes[at + 4 * j..at + 4 * j + 4].try_into().unwrap()))
                .collect(),
        );
        at += 4 * k;
    }
    assert_eq!(at, bytes.len(), "trailing bytes in {}", path.display());
    PlyTable { names, rows, faces }
}

/// A regular `n` × `n` grid of spacing `d`, each cell split into two
/// triangles on the same diagonal; point (i, j) is vertex j n + i, at
/// height `z(i, j)`.
pub fn grid_mesh(n: usize, d: f64, z: impl Fn(usize, usize) -> f64) -> Mesh {
    let mut positions = Vec::with_capacity(n * n);
    for j in 0..n {
        for i in 0..n {
            positions.push([i as f64 * d, j as f64 * d, z(i, j)]);
        }
    }
    let mut faces = FaceBuf::new();
    let v = |i: usize, j: usize| (j * n + i) as u32;
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            faces.push(&[v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
            faces.push(&[v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
        }
    }
    Mesh {
        positions,
        faces,
        field: None,
    }
}

/// A small irregular open mesh with obtuse triangles, a sliver, a zero-area
/// triangle, a triangle with a repeated corner and an isolated vertex: the
/// cases eq. (6) leaves open.
pub fn awkward_mesh() -> Mesh {
    let mut positions = Vec::new();
    let side = 7;
    let mut next = xorshift(12345);
    let mut rnd = || (next() >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
    for j in 0..side {
        for i in 0..side {
            let interior = i > 0 && j > 0 && i < side - 1 && j < side - 1;
            let (jx, jy) = if interior {
                (0.7 * rnd(), 0.7 * rnd())
            } else {
                (0.0, 0.0)
            };
            let (x, y) = (i as f64 + jx, j as f64 + jy);
            positions.push([x, y, 0.3 * (0.7 * x).sin() * (0.5 * y).cos() + 0.05 * rnd()]);
        }
    }
    let mut faces = FaceBuf::new();
    for j in 0..side - 1 {
        for i in 0..side - 1 {
            let v = |a: usize, b: usize| (b * side + a) as u32;
            if (i + j) % 3 == 0 {
                faces.push(&[v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)]);
            } else {
                faces.push(&[v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                faces.push(&[v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
            }
        }
    }
    // A strongly obtuse triangle hanging off the rim.
    let a = positions.len() as u32;
    positions.push([3.0, -0.05, 0.0]);
    faces.push(&[0, a, 1]);
    // Zero-area triangle: three collinear points on their own.
    let b = positions.len() as u32;
    positions.extend([[10.0, 0.0, 0.0], [11.0, 0.0, 0.0], [12.5, 0.0, 0.0]]);
    faces.push(&[b, b + 1, b + 2]);
    // A triangle with a repeated corner, and an isolated vertex.
    faces.push(&[3, 3, 4]);
    positions.push([20.0, 20.0, 1.0]);
    Mesh {
        positions,
        faces,
        field: None,
    }
}

pub fn rms(v: &[[f64; 3]]) -> f64 {
    (v.iter()
        .map(|a| a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        .sum::<f64>()
        / v.len() as f64)
        .sqrt()
}

pub fn rms_diff(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let d: Vec<[f64; 3]> = a
        .iter()
        .zip(b)
        .map(|(x, y)| [x[0] - y[0], x[1] - y[1], x[2] - y[2]])
        .collect();
    rms(&d)
}

pub fn files_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    out.sort();
    out
}

/// The files of a bands output directory as far as they describe the
/// bands: PLY bodies (after `end_header`) and summary.json without what
/// says when, by which command and to which store path it was written.
pub fn band_outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    files_of(dir)
        .into_iter()
        .map(|(name, bytes)| {
            let bytes = if name.ends_with(".ply") {
                ply_body(&name, &bytes).to_vec()
            } else if name == "summary.json" {
                let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                let p = &mut v["provenance"];
                p["created"] = serde_json::Value::Null;
                p["command_line"] = serde_json::Value::Null;
                p["store"]["path"] = serde_json::Value::Null;
                v["store"] = serde_json::Value::Null;
                serde_json::to_vec(&v).unwrap()
            } else {
                bytes
            };
            (name, bytes)
        })
        .collect()
}

/// `mesh` with its vertices renumbered by a pseudo-random permutation of
/// `seed`; returns the shuffled mesh and `new_of[old]` (faces keep their order).
pub fn shuffled(mesh: &Mesh, seed: u64) -> (Mesh, Vec<u32>) {
    let n = mesh.positions.len();
    let mut old_of: Vec<u32> = (0..n as u32).collect();
    let mut next = xorshift(seed | 1);
    for i in (1..n).rev() {
        old_of.swap(i, (next() % (i as u64 + 1)) as usize);
    }
    let mut new_of = vec![0u32; n];
    for (new, &old) in old_of.iter().enumerate() {
        new_of[old as usize] = new as u32;
    }
    let positions = old_of.iter().map(|&o| mesh.positions[o as usize]).collect();
    let field = mesh.field.as_ref().map(|(name, v)| {
        (
            name.clone(),
            old_of.iter().map(|&o| v[o as usize]).collect(),
        )
    });
    let view = mesh.faces.view();
    let mut faces = FaceBuf::new();
    for f in 0..view.len() {
        let c: Vec<u32> = view.face(f).iter().map(|&v| new_of[v as usize]).collect();
        faces.push(&c);
    }
    (
        Mesh {
            positions,
            faces,
            field,
        },
        new_of,
    )
}

/// The files of a store that hold its arrays, by name (those present).
pub fn store_arrays(store: &Path) -> Vec<(String, Vec<u8>)> {
    [
        "csr.mb",
        "geom.mb",
        "values.mb",
        "positions.mb",
        "reference.mb",
        "faces.mb",
        "order.mb",
    ]
    .iter()
    .filter_map(|f| Some((f.to_string(), std::fs::read(store.join(f)).ok()?)))
    .collect()
}

/// Names in `dir` (recursively) that look temporary: dot-files and
/// directories (`.NAME.tmp-PID`, `.NAME.scratch-PID`, ...).
pub fn temporaries(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if e.file_name().to_string_lossy().starts_with('.') {
            out.push(p);
        } else if p.is_dir() {
            out.extend(temporaries(&p));
        }
    }
    out
}

/// Copies the tree `from` to `to` (created).
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// Copies a store's imported files (not its levels) to a new store `to`.
pub fn copy_imported_store(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.join("levels")).unwrap();
    for f in [
        "manifest.mb",
        "csr.mb",
        "geom.mb",
        "values.mb",
        "order.mb",
        "faces.mb",
    ] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
}

/// Starts `meshbands ARGS` with stderr piped (so it writes one plain line
/// per stage and level), reads its lines until one contains `cue`, sends
/// `signal` and waits. Returns the exit code and the whole stderr.
pub fn signal_at(args: &[&str], cue: &str, signal: &str) -> (i32, String) {
    let mut child: Child = bin()
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut err = String::new();
    let mut sent = false;
    for line in lines.by_ref() {
        let line = line.unwrap();
        err.push_str(&line);
        err.push('\n');
        if line.contains(cue) {
            let kill = std::process::Command::new("kill")
                .args([&format!("-{signal}"), &child.id().to_string()])
                .status()
                .unwrap();
            assert!(kill.success(), "kill -{signal}");
            sent = true;
            break;
        }
    }
    for line in lines {
        err.push_str(&line.unwrap());
        err.push('\n');
    }
    let code = child.wait().unwrap().code().unwrap_or(-1);
    assert!(sent, "the run ended before `{cue}`:\n{err}");
    (code, err)
}

/// Runs `meshbands ARGS` (a decompose of `store`) once per level in
/// `targets`, SIGKILLing it as soon as that level's detail file exists.
pub fn kill_decompose_at(args: &[&str], store: &Path, targets: &[u32]) {
    for target in targets {
        let mut child = bin().args(args).spawn().unwrap();
        let level = store.join("levels").join(format!("detail-{target:04}.mbl"));
        let t0 = std::time::Instant::now();
        while !level.exists() && t0.elapsed() < std::time::Duration::from_secs(60) {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        child.kill().unwrap();
        child.wait().unwrap();
    }
}

/// Bands of a mesh and of the same mesh moved by 1000 (in `a` and `b`)
/// differ by at most 1e-9 mean edge lengths: `bands` lists each band's file
/// stem, its columns, and what the move adds to them.
pub fn assert_moved_bands_agree(a: &Path, b: &Path, edge: f64, bands: &[(&str, &[&str], f64)]) {
    for &(band, cols, shift) in bands {
        let (ta, tb) = (
            read_ply_table(&a.join(format!("{band}.ply"))),
            read_ply_table(&b.join(format!("{band}.ply"))),
        );
        for c in cols {
            let worst = ta
                .col(c)
                .iter()
                .zip(tb.col(c))
                .map(|(x, y)| (x + shift - y).abs())
                .fold(0.0, f64::max);
            assert!(
                worst <= 1e-9 * edge,
                "{band}.{c}: moved by {worst:e}, mean edge {edge:e}"
            );
        }
    }
}

/// A resumed store's `levels/` holds the same files, to the byte, as a
/// clean run's (and so no temporaries or scratch buffers).
pub fn assert_resumed_like_clean(clean: &Path, resumed: &Path, what: &str) {
    let (a, b) = (level_files(clean), level_files(resumed));
    assert_eq!(
        a.iter().map(|x| &x.0).collect::<Vec<_>>(),
        b.iter().map(|x| &x.0).collect::<Vec<_>>(),
        "{what}: same files, no temporaries or scratch buffers left"
    );
    assert!(a == b, "{what}: resumed store differs from a clean run");
}

/// The files of a store's `levels/`, without decompose's work buffers.
pub fn level_files(store: &Path) -> Vec<(String, Vec<u8>)> {
    files_of(&store.join("levels"))
        .into_iter()
        .filter(|(n, _)| !n.starts_with("work-"))
        .collect()
}

/// Marsaglia's xorshift64 (13, 7, 17) from `seed`: a cheap, fixed stream of
/// test data. Each call returns the next state.
pub fn xorshift(mut seed: u64) -> impl FnMut() -> u64 {
    move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    }
}

/// The rim distance's view of a store (`faces_path` names its faces in
/// errors).
pub fn rim_surface<'a>(
    s: &'a meshbands::store::Store,
    faces_path: &'a Path,
) -> meshbands::rim::Surface<'a> {
    meshbands::rim::Surface {
        faces: s.faces(),
        faces_path,
        input_to_store: s.input_to_store(),
        store_to_input: s.store_to_input(),
        positions: bytemuck::cast_slice(s.positions()),
    }
}

/// The bytes of a PLY file after its header (`end_header` and on): what
/// two runs must agree on, since the header names paths and the release.
pub fn ply_body<'a>(name: &str, bytes: &'a [u8]) -> &'a [u8] {
    let at = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap_or_else(|| panic!("{name}: no end_header"));
    &bytes[at..]
}

/// The band PLYs of `dir` after their headers (which name the store and
/// the release), by name: what two runs of the same job must agree on.
pub fn band_bodies(dir: &Path) -> Vec<(String, Vec<u8>)> {
    files_of(dir)
        .into_iter()
        .filter(|(n, _)| n.ends_with(".ply"))
        .map(|(n, b)| {
            let body = ply_body(&n, &b).to_vec();
            (n, body)
        })
        .collect()
}
