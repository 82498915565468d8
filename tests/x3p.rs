//! X3P (ISO 25178-72) in and out. Containers are made here, with the zip
//! crate (any layout, good or bad) or the crate's own writer; they are
//! imported, banded and written back as X3P, and the outputs are read by
//! this crate's reader and by an independent one (scripts/x3p-check, which
//! runs x3pio; where it is not installed the comparison is skipped, except
//! under CI=true, where that fails). The independent reader compares the
//! grid's size, increments and offsets, which points are measured, and
//! every height, bit for bit, and checks the MD5 checksums.

use std::io::Write;
use std::path::{Path, PathBuf};

use meshbands::export::X3pWriter;
use meshbands::import::{ImportConfig, ReadOptions, import, read_mesh};
use meshbands::progress::Silent;
use meshbands::reference::ReferenceKind;
use meshbands::store::{GridFile, GridLayout, Store};

use crate::util::*;

/// What a test container's `main.xml` says.
#[derive(Clone)]
struct Spec {
    nx: usize,
    ny: usize,
    increment: [f64; 2],
    offset: [f64; 2],
    /// CZ's DataType, and its Increment and Offset elements (`None`: left out).
    z_type: &'static str,
    z_increment: Option<&'static str>,
    z_offset: Option<&'static str>,
    x_axis: &'static str,
    feature: &'static str,
    /// Folder the members are zipped under ("" or "scan/").
    folder: &'static str,
}

impl Spec {
    fn new(nx: usize, ny: usize) -> Spec {
        Spec {
            nx,
            ny,
            increment: [1.5e-6, 2.5e-6],
            offset: [1e-3, -2e-3],
            z_type: "D",
            z_increment: Some("1"),
            z_offset: Some("0"),
            x_axis: "I",
            feature: "SUR",
            folder: "",
        }
    }

    fn layout(&self) -> GridLayout {
        GridLayout {
            size: [self.nx as u64, self.ny as u64],
            increment: self.increment,
            offset: self.offset,
        }
    }

    /// `main.xml` with `data` as its Record3 data element.
    fn main_xml(&self, data: &str) -> String {
        let opt = |name: &str, v: Option<&str>| {
            v.map_or(String::new(), |v| format!("<{name}>{v}</{name}>"))
        };
        format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<p:ISO5436_2 xmlns:p=\"http://www.opengps.eu/2008/ISO5436_2\">\n<Record1><Revision>ISO5436 - 2000</Revision><FeatureType>{}</FeatureType><Axes>\n\
<CX><AxisType>{}</AxisType><DataType>D</DataType><Increment>{:e}</Increment><Offset>{:e}</Offset></CX>\n\
<CY><AxisType>I</AxisType><DataType>D</DataType><Increment>{:e}</Increment><Offset>{:e}</Offset></CY>\n\
<CZ><AxisType>A</AxisType><DataType>{}</DataType>{}{}</CZ></Axes></Record1>\n\
<Record3><MatrixDimension><SizeX>{}</SizeX><SizeY>{}</SizeY><SizeZ>1</SizeZ></MatrixDimension>\n{data}\n</Record3>\n\
<Record4><ChecksumFile>md5checksum.hex</ChecksumFile></Record4></p:ISO5436_2>\n",
            self.feature,
            self.x_axis,
            self.increment[0],
            self.offset[0],
            self.increment[1],
            self.offset[1],
            self.z_type,
            opt("Increment", self.z_increment),
            opt("Offset", self.z_offset),
            self.nx,
            self.ny,
        )
    }
}

fn md5_hex(b: &[u8]) -> String {
    use md5::{Digest, Md5};
    Md5::digest(b).iter().map(|b| format!("{b:02x}")).collect()
}

/// A zip of `entries`, deflated.
fn zip(entries: &[(String, Vec<u8>)]) -> Vec<u8> {
    zip_as(entries, zip::CompressionMethod::Deflated)
}

fn zip_as(entries: &[(String, Vec<u8>)], method: zip::CompressionMethod) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default().compression_method(method);
    for (name, bytes) in entries {
        w.start_file(name.as_str(), options).unwrap();
        w.write_all(bytes).unwrap();
    }
    w.finish().unwrap().into_inner()
}

/// A container of `data` (the binary data file) and, if given, validity
/// bits, with checksums as `main.xml` states them.
fn binary(spec: &Spec, data: &[u8], valid: Option<&[u8]>, data_md5: &str) -> Vec<u8> {
    let valid_xml = valid.map_or(String::new(), |v| {
        format!(
            "<ValidPointsLink>bindata/valid.bin</ValidPointsLink><MD5ChecksumValidPoints>{}</MD5ChecksumValidPoints>",
            md5_hex(v)
        )
    });
    let link = format!(
        "<DataLink><PointDataLink>bindata/data.bin</PointDataLink><MD5ChecksumPointData>{data_md5}</MD5ChecksumPointData>{valid_xml}</DataLink>"
    );
    let main = spec.main_xml(&link);
    let f = spec.folder;
    let mut entries = vec![
        (format!("{f}main.xml"), main.clone().into_bytes()),
        (format!("{f}bindata/data.bin"), data.to_vec()),
        (
            format!("{f}md5checksum.hex"),
            format!("{} *main.xml\n", md5_hex(main.as_bytes())).into_bytes(),
        ),
    ];
    if let Some(v) = valid {
        entries.push((format!("{f}bindata/valid.bin"), v.to_vec()));
    }
    zip(&entries)
}

fn f64_bytes(z: &[f64]) -> Vec<u8> {
    z.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Heights on the grid: a tilt, a bump of 2 µm at the centre and a short
/// wave, NaN in a block and at scattered points, and a measured point
/// whose neighbours are all unmeasured (in no triangle).
fn surface(spec: &Spec) -> Vec<f64> {
    let (nx, ny) = (spec.nx, spec.ny);
    let mut z = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            let (x, y) = (i as f64 * spec.increment[0], j as f64 * spec.increment[1]);
            let (cx, cy) = (
                nx as f64 * spec.increment[0] / 2.0,
                ny as f64 * spec.increment[1] / 2.0,
            );
            let r2 = ((x - cx).powi(2) + (y - cy).powi(2)) / (8.0 * spec.increment[0]).powi(2);
            let bump = 2e-6 * (-r2).exp();
            let wave = 1e-7 * (x * 2.0 * std::f64::consts::PI / (3.0 * spec.increment[0])).sin();
            z.push(3e-4 * x - 1e-4 * y + bump + wave);
        }
    }
    for j in 2..5 {
        for i in 3..7 {
            z[j * nx + i] = f64::NAN;
        }
    }
    for k in (5..nx * ny).step_by(37) {
        z[k] = f64::NAN;
    }
    // (1, ny − 2): measured, alone.
    let lone = (ny - 2) * nx + 1;
    for (di, dj) in [
        (0, 0),
        (1, 0),
        (2, 0),
        (0, 1),
        (2, 1),
        (0, 2),
        (1, 2),
        (2, 2),
    ] {
        z[(ny - 3 + dj) * nx + di] = f64::NAN;
    }
    z[lone] = 7e-7;
    z
}

/// Grid points that are vertices: measured and a corner of a cell with at
/// least three measured corners.
fn used(spec: &Spec, z: &[f64]) -> Vec<bool> {
    let (nx, ny) = (spec.nx, spec.ny);
    let mut used = vec![false; nx * ny];
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let c = [
                j * nx + i,
                j * nx + i + 1,
                (j + 1) * nx + i,
                (j + 1) * nx + i + 1,
            ];
            if c.iter().filter(|&&k| !z[k].is_nan()).count() >= 3 {
                for k in c {
                    used[k] |= !z[k].is_nan();
                }
            }
        }
    }
    used
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Checks `file` with the independent reader: the grid of `layout`, and
/// `heights` (grid order, NaN: not measured) exactly.
fn independent_check(file: &Path, layout: &GridLayout, heights: &[f64]) {
    let expected = file.with_extension("expected.f64");
    std::fs::write(&expected, f64_bytes(heights)).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/x3p-check");
    let args: Vec<String> = vec![
        p(&script).into(),
        p(file).into(),
        format!("--size={},{}", layout.size[0], layout.size[1]),
        format!(
            "--increment={:e},{:e}",
            layout.increment[0], layout.increment[1]
        ),
        format!("--offset={:e},{:e}", layout.offset[0], layout.offset[1]),
        format!("--heights={}", p(&expected)),
    ];
    let out = std::process::Command::new("python3").args(&args).output();
    let out = match out {
        Ok(o) => o,
        Err(e) if std::env::var("CI").as_deref() != Ok("true") => {
            eprintln!("x3p-check: python3 not runnable ({e}); the independent check is skipped");
            return;
        }
        Err(e) => panic!("x3p-check: python3 not runnable under CI: {e}"),
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    match out.status.code() {
        Some(0) => {}
        // 3: x3pio is not installed (2 is a usage error, a failure).
        Some(3) if std::env::var("CI").as_deref() != Ok("true") => {
            eprintln!("{stderr}the independent check is skipped (not under CI)");
        }
        _ => panic!("x3p-check failed on {}: {stderr}", file.display()),
    }
}

#[test]
fn grid_points_become_vertices_and_triangles_in_grid_order() {
    let dir = tempfile::tempdir().unwrap();
    let spec = Spec::new(23, 17);
    let z = surface(&spec);
    let path = write(
        dir.path(),
        "scan.x3p",
        &binary(&spec, &f64_bytes(&z), None, &md5_hex(&f64_bytes(&z))),
    );
    let m = read_mesh(&path, &ReadOptions::default()).unwrap();
    let used = used(&spec, &z);
    let expected: Vec<[f64; 3]> = (0..z.len())
        .filter(|&k| used[k])
        .map(|k| {
            let (i, j) = ((k % spec.nx) as f64, (k / spec.nx) as f64);
            [
                spec.offset[0] + i * spec.increment[0],
                spec.offset[1] + j * spec.increment[1],
                z[k],
            ]
        })
        .collect();
    // The lone measured point is not a vertex; every other measured one is.
    let lone = (spec.ny - 2) * spec.nx + 1;
    assert!(!used[lone] && !z[lone].is_nan());
    assert_eq!(
        m.positions, expected,
        "vertices: the used points in grid order, bit for bit"
    );
    // The triangles, in the documented order: cells row by row; a full
    // cell split from (i, j) to (i+1, j+1), a cell of three measured
    // corners the triangle they make, counter-clockwise.
    let mut id = vec![u32::MAX; z.len()];
    let mut next = 0;
    for k in 0..z.len() {
        if used[k] {
            id[k] = next;
            next += 1;
        }
    }
    let mut want = Vec::new();
    for j in 0..spec.ny - 1 {
        for i in 0..spec.nx - 1 {
            let (a, b) = (j * spec.nx + i, (j + 1) * spec.nx + i);
            let ring = [id[a], id[a + 1], id[b + 1], id[b]];
            let valid: Vec<u32> = ring.into_iter().filter(|&v| v != u32::MAX).collect();
            match valid.len() {
                4 => want.extend([[ring[0], ring[1], ring[2]], [ring[0], ring[2], ring[3]]]),
                3 => want.push([valid[0], valid[1], valid[2]]),
                _ => {}
            }
        }
    }
    let mut got = Vec::new();
    m.faces.view().for_each_triangle(|_, t| got.push(t));
    assert_eq!(got, want);
    for t in &got {
        let [a, b, c] = t.map(|v| m.positions[v as usize]);
        let nz = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        assert!(nz > 0.0, "triangle {t:?} faces down");
    }

    // Negative increments mirror the grid; the triangles still face +z.
    let mut mirrored = spec.clone();
    mirrored.increment = [-1.5e-6, 2.5e-6];
    let path = write(
        dir.path(),
        "mirrored.x3p",
        &binary(&mirrored, &f64_bytes(&z), None, ""),
    );
    let m = read_mesh(&path, &ReadOptions::default()).unwrap();
    m.faces.view().for_each_triangle(|_, t| {
        let [a, b, c] = t.map(|v| m.positions[v as usize]);
        assert!((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) > 0.0);
    });
}

#[test]
fn integer_heights_are_scaled_and_float_heights_are_metres_as_stored() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = Spec::new(4, 3);
    let raw: Vec<i32> = (0..12).map(|k| k * 7 - 30).collect();
    // (CZ DataType, the data, CZ Increment, the height of a raw value)
    type Case = (&'static str, Vec<u8>, Option<&'static str>, fn(i32) -> f64);
    let cases: [Case; 4] = [
        (
            "I",
            raw.iter().flat_map(|&v| (v as i16).to_le_bytes()).collect(),
            Some("2.5e-9"),
            |v| v as f64 * 2.5e-9 + 1e-6,
        ),
        (
            "L",
            raw.iter().flat_map(|&v| v.to_le_bytes()).collect(),
            Some("2.5e-9"),
            |v| v as f64 * 2.5e-9 + 1e-6,
        ),
        // A float axis's Increment is its resolution (x3ptools writes 1e-6
        // there for heights in metres): not applied.
        (
            "F",
            raw.iter()
                .flat_map(|&v| (v as f32 * 0.25).to_le_bytes())
                .collect(),
            Some("1e-6"),
            |v| (v as f32 * 0.25) as f64 + 1e-6,
        ),
        (
            "D",
            raw.iter()
                .flat_map(|&v| (v as f64 * 1e-7).to_le_bytes())
                .collect(),
            None,
            |v| v as f64 * 1e-7 + 1e-6,
        ),
    ];
    for (ty, data, inc, want) in cases {
        spec.z_type = ty;
        spec.z_increment = inc;
        spec.z_offset = Some("1e-6");
        let path = write(
            dir.path(),
            &format!("{ty}.x3p"),
            &binary(&spec, &data, None, &md5_hex(&data)),
        );
        let m = read_mesh(&path, &ReadOptions::default()).unwrap_or_else(|e| panic!("{ty}: {e}"));
        let got: Vec<f64> = m.positions.iter().map(|p| p[2]).collect();
        let want: Vec<f64> = raw.iter().map(|&v| want(v)).collect();
        assert_eq!(got, want, "{ty}");
    }
}

#[test]
fn validity_bits_and_point_lists_mark_unmeasured_points() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = Spec::new(5, 4);
    let data: Vec<u8> = (0..20).flat_map(|k| (k as i16 * 3).to_le_bytes()).collect();
    // Point 7 and 12 not measured (bits LSB first).
    let mut bits = [0xffu8, 0xff, 0x0f];
    bits[0] &= !(1 << 7);
    bits[1] &= !(1 << 4);
    spec.z_type = "I";
    spec.z_increment = Some("1e-9");
    let path = write(
        dir.path(),
        "bits.x3p",
        &binary(&spec, &data, Some(&bits), &md5_hex(&data)),
    );
    let m = read_mesh(&path, &ReadOptions::default()).unwrap();
    let z: Vec<f64> = m.positions.iter().map(|p| (p[2] / 1e-9).round()).collect();
    let want: Vec<f64> = (0..20)
        .filter(|&k| k != 7 && k != 12)
        .map(|k| (k * 3) as f64)
        .collect();
    assert_eq!(z, want);

    // The same grid as a list in main.xml: an empty Datum is unmeasured, a
    // Datum may list x;y;z.
    spec.z_type = "D";
    spec.z_increment = None;
    let datums: String = (0..20)
        .map(|k| match k {
            7 => "<Datum/>".to_string(),
            12 => "<Datum></Datum>".to_string(),
            3 => format!("<Datum>0;0;{:e}</Datum>", 3.0 * 3e-9),
            _ => format!("<Datum>{:e}</Datum>", (k * 3) as f64 * 1e-9),
        })
        .collect();
    let main = spec.main_xml(&format!("<DataList>{datums}</DataList>"));
    let path = write(
        dir.path(),
        "list.x3p",
        &zip(&[("main.xml".into(), main.into_bytes())]),
    );
    let m = read_mesh(&path, &ReadOptions::default()).unwrap();
    let z: Vec<f64> = m.positions.iter().map(|p| (p[2] / 1e-9).round()).collect();
    assert_eq!(z, want);
}

#[test]
fn a_container_zipped_from_a_folder_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = Spec::new(6, 5);
    spec.folder = "scan-17/";
    let z: Vec<f64> = (0..30).map(|k| k as f64 * 1e-8).collect();
    let bytes = binary(&spec, &f64_bytes(&z), None, &md5_hex(&f64_bytes(&z)));
    let m = read_mesh(
        &write(dir.path(), "folder.x3p", &bytes),
        &ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(m.positions.len(), 30);
}

/// The writer's file reads back as the grid and heights it was given, by
/// this crate and by x3pio.
#[test]
fn the_x3p_writer_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let spec = Spec::new(31, 12);
    let z = surface(&spec);
    let path = dir.path().join("written.x3p");
    let mut w = X3pWriter::create(&path, &spec.layout()).unwrap();
    for &v in &z {
        w.push(v);
    }
    w.finish().unwrap();
    let m = read_mesh(&path, &ReadOptions::default()).unwrap();
    let used = used(&spec, &z);
    let want: Vec<f64> = (0..z.len()).filter(|&k| used[k]).map(|k| z[k]).collect();
    assert_eq!(m.positions.iter().map(|p| p[2]).collect::<Vec<_>>(), want);
    independent_check(&path, &spec.layout(), &z);
    // The same heights and grid give the same bytes (no date, no host).
    let again = dir.path().join("again.x3p");
    let mut w = X3pWriter::create(&again, &spec.layout()).unwrap();
    z.iter().for_each(|&v| w.push(v));
    w.finish().unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(&again).unwrap()
    );
}

/// From an X3P file to bands as X3P files: each band's file is on the
/// input's grid, unmeasured where the input is (or where a point is in no
/// triangle), and holds the band's `height` (its PLY column) bit for bit;
/// heights are metres over the fitted plane, up along +z.
#[test]
fn bands_of_an_x3p_store_are_x3p_files_on_its_grid() {
    let dir = tempfile::tempdir().unwrap();
    let spec = Spec::new(41, 33);
    let z = surface(&spec);
    let input = write(
        dir.path(),
        "scan.x3p",
        &binary(&spec, &f64_bytes(&z), None, &md5_hex(&f64_bytes(&z))),
    );
    let out = dir.path().join("out");
    let (code, _, err) = run(&[
        "run",
        p(&input),
        "-o",
        p(&out),
        "--x3p",
        "--levels",
        "6",
        "--band",
        "roughness=1-2",
        "--band",
        "waviness=3-6",
        "--band",
        "form=approx",
        "--quiet",
    ]);
    assert_eq!(code, 0, "{err}");
    let store = Store::open(&out.join("store")).unwrap();
    let grid = GridFile::open(&store.paths.grid(), store.vertex_count()).unwrap();
    assert_eq!(grid.layout, spec.layout());
    let used = used(&spec, &z);
    let mut sum = vec![0.0; store.vertex_count()];
    for band in ["roughness", "waviness", "form"] {
        let height = read_ply_table(&out.join(format!("{band}.ply"))).col("height");
        let file = out.join(format!("{band}.x3p"));
        // The grid's heights: the band at the vertices' points, NaN elsewhere.
        let mut heights = vec![f64::NAN; z.len()];
        let mut v = 0;
        for k in 0..z.len() {
            if used[k] {
                heights[k] = height[v];
                sum[v] += height[v];
                v += 1;
            }
        }
        assert_eq!(v, height.len());
        let back = read_mesh(&file, &ReadOptions::default()).unwrap();
        let got: Vec<f64> = back.positions.iter().map(|p| p[2]).collect();
        assert_eq!(
            got.len(),
            height.len(),
            "{band}: the same points are measured"
        );
        assert!(
            got.iter()
                .zip(&height)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{band}"
        );
        independent_check(&file, &spec.layout(), &heights);
    }
    // The bands add up to the heights over the plane: at the bump's centre
    // its 2 µm (less the plane's share of it), positive: z is up.
    let centre = (spec.ny / 2) * spec.nx + spec.nx / 2;
    let vc = (0..centre).filter(|&k| used[k]).count();
    assert!((1.5e-6..2.1e-6).contains(&sum[vc]), "bump {:e} m", sum[vc]);
    let info = meshbands::info::info(&out.join("store"), false).unwrap();
    assert!(
        info.text().contains("units            m"),
        "{}",
        info.text()
    );
}

/// `run scan.x3p --cutoffs` reads bare numbers as millimetres, as for any
/// mesh, though the store is in metres (the format fixes them): the
/// schedule is 20 and 40 um, not 0.02 and 0.04 m (which were refused as
/// longer than ten times the mesh); and a second run keeps its store.
#[test]
fn cutoffs_on_an_x3p_run_are_millimetres_in_a_metre_store() {
    let dir = tempfile::tempdir().unwrap();
    let spec = Spec::new(41, 33);
    let z = surface(&spec);
    let input = write(
        dir.path(),
        "scan.x3p",
        &binary(&spec, &f64_bytes(&z), None, &md5_hex(&f64_bytes(&z))),
    );
    for (name, cutoffs) in [("bare", "0.02,0.04"), ("units", "20um,40um")] {
        let out = dir.path().join(name);
        let (code, _, err) = run(&[
            "run",
            p(&input),
            "-o",
            p(&out),
            "--scheme",
            "gaussian",
            "--cutoffs",
            cutoffs,
            "--band",
            "r=..20um",
            "--band",
            "f=20um..",
            "--quiet",
        ]);
        assert_eq!(code, 0, "{cutoffs}: {err}");
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["units"], "m");
        let got: Vec<f64> = summary["provenance"]["scheme"]["cutoffs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_f64().unwrap())
            .collect();
        assert_eq!(got.len(), 2, "{cutoffs}");
        for (g, want) in got.iter().zip([2e-5, 4e-5]) {
            assert!((g / want - 1.0).abs() < 1e-12, "{cutoffs}: {got:?} m");
        }
    }
    // Run again into the same OUT: the store (in metres, as the format
    // fixes) is the one this run would make, so it is kept, not refused as
    // of another unit.
    let out = dir.path().join("bare");
    let csr = out.join("store").join("csr.mb");
    let before = std::fs::metadata(&csr).unwrap().modified().unwrap();
    let (code, _, err) = run(&[
        "run",
        p(&input),
        "-o",
        p(&out),
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.02,0.04",
        "--band",
        "r=..20um",
        "--band",
        "f=20um..",
        "--quiet",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(std::fs::metadata(&csr).unwrap().modified().unwrap(), before);
}

/// The fixed diagonal gives every inner vertex the area Δx·Δy, so the
/// heat kernel's mass is uniform; grid.mb is sealed and verified.
#[test]
fn grid_stores_have_uniform_inner_areas_and_a_verified_grid() {
    let dir = tempfile::tempdir().unwrap();
    let spec = Spec::new(15, 11);
    // A tilted plane: its points are their own foot points.
    let z: Vec<f64> = (0..15 * 11)
        .map(|k| 1e-3 * (k % 15) as f64 * 1.5e-6 - 2e-3 * (k / 15) as f64 * 2.5e-6)
        .collect();
    let input = write(
        dir.path(),
        "flat.x3p",
        &binary(&spec, &f64_bytes(&z), None, &md5_hex(&f64_bytes(&z))),
    );
    let store_path = dir.path().join("flat.store");
    let cfg = ImportConfig {
        reference: Some(ReferenceKind::Plane),
        ..Default::default()
    };
    let m = import(&input, &store_path, &cfg, &Silent).unwrap();
    assert_eq!(m.recorded.units, Some(meshbands::vocab::LengthUnit::M));
    let store = Store::open(&store_path).unwrap();
    let area = store.vertex_area();
    let cell = spec.increment[0] * spec.increment[1];
    let mut inner = Vec::new();
    for (s, &a) in area.iter().enumerate() {
        let v = store.store_to_input()[s] as usize;
        let (i, j) = (v % spec.nx, v / spec.nx);
        if i > 0 && j > 0 && i < spec.nx - 1 && j < spec.ny - 1 {
            inner.push(((i, j), a));
        }
    }
    assert_eq!(inner.len(), (spec.nx - 2) * (spec.ny - 2));
    for &((i, j), a) in &inner {
        assert!(
            (a / inner[0].1 - 1.0).abs() < 1e-12,
            "vertex ({i}, {j}): area {a:e}, not {:e}",
            inner[0].1
        );
        assert!(
            (a / cell - 1.0).abs() < 1e-5,
            "vertex ({i}, {j}): area {a:e}, Δx·Δy {cell:e}"
        );
    }
    let (code, out, err) = run(&["verify", p(&store_path)]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("ok        grid.mb"), "{out}");
    let grid = store_path.join("grid.mb");
    let mut bytes = std::fs::read(&grid).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&grid, &bytes).unwrap();
    let (code, out, _) = run(&["verify", p(&store_path)]);
    assert_eq!(code, 1);
    assert!(out.contains("DAMAGED   grid.mb"), "{out}");
}

/// Bad containers: one line naming the file and the place, exit 1, and no
/// store.
#[test]
fn bad_x3p_files_give_one_line_and_no_store() {
    let dir = tempfile::tempdir().unwrap();
    let spec = Spec::new(4, 3);
    let z: Vec<f64> = (0..12).map(|k| k as f64 * 1e-9).collect();
    let data = f64_bytes(&z);
    let good_md5 = md5_hex(&data);
    let mut axis = spec.clone();
    axis.x_axis = "A";
    let mut profile = spec.clone();
    profile.feature = "PRF";
    let mut wide = spec.clone();
    wide.nx = 5;
    // A byte of the data flipped in a stored (uncompressed) member: the
    // zip's CRC-32 of it says so.
    let link = format!(
        "<DataLink><PointDataLink>bindata/data.bin</PointDataLink><MD5ChecksumPointData>{good_md5}</MD5ChecksumPointData></DataLink>"
    );
    let mut damaged = zip_as(
        &[
            ("main.xml".into(), spec.main_xml(&link).into_bytes()),
            ("bindata/data.bin".into(), data.clone()),
        ],
        zip::CompressionMethod::Stored,
    );
    let at = damaged.windows(8).position(|w| w == &data[8..16]).unwrap();
    damaged[at] ^= 1;
    let cases: Vec<(&str, Vec<u8>, Vec<&str>)> = vec![
        (
            "text.x3p",
            b"not a zip at all\n".to_vec(),
            vec!["not an X3P container"],
        ),
        (
            "nomain.x3p",
            zip(&[("readme.txt".into(), b"hello".to_vec())]),
            vec!["no main.xml"],
        ),
        (
            "checksum.x3p",
            binary(&spec, &data, None, &md5_hex(b"other")),
            vec!["bindata/data.bin", "MD5 checksum", "damaged"],
        ),
        ("damaged.x3p", damaged, vec!["bindata/data.bin", "byte"]),
        (
            "sizes.x3p",
            binary(&wide, &data, None, &good_md5),
            vec!["bindata/data.bin", "96 bytes", "5 × 3", "120"],
        ),
        (
            "axis.x3p",
            binary(&axis, &data, None, &good_md5),
            vec!["main.xml, Record1/Axes/CX/AxisType", "`A` is not supported"],
        ),
        (
            "profile.x3p",
            binary(&profile, &data, None, &good_md5),
            vec!["Record1/FeatureType", "PRF"],
        ),
        (
            "xml.x3p",
            zip(&[(
                "main.xml".into(),
                b"<ISO5436_2><Record1></Record3>".to_vec(),
            )]),
            vec!["main.xml, byte", "not well-formed XML"],
        ),
        (
            "list.x3p",
            zip(&[(
                "main.xml".into(),
                spec.main_xml("<DataList><Datum>1e-9</Datum></DataList>")
                    .into_bytes(),
            )]),
            vec!["Record3/DataList", "1 points", "12"],
        ),
    ];
    for (name, bytes, parts) in cases {
        let input = write(dir.path(), name, &bytes);
        let store = dir.path().join(format!("{name}.store"));
        let (code, _, err) = run(&["import", p(&input), "-o", p(&store), "--quiet"]);
        assert_eq!(code, 1, "{name}: {err}");
        let line = err.trim_end();
        assert!(!line.contains('\n'), "{name}: more than one line: {err}");
        assert!(line.contains(name), "{name}: the file is not named: {err}");
        for part in parts {
            assert!(line.contains(part), "{name}: {part:?} missing from {err}");
        }
        assert!(!store.exists(), "{name}: a store was written");
        assert!(
            temporaries(dir.path()).is_empty(),
            "{name}: temporaries left"
        );
    }
    // The unit is the file's: another is refused before anything is written.
    let input = write(
        dir.path(),
        "units.x3p",
        &binary(&spec, &data, None, &good_md5),
    );
    let store = dir.path().join("units.store");
    let (code, _, err) = run(&[
        "import",
        p(&input),
        "-o",
        p(&store),
        "--units",
        "mm",
        "--quiet",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("units.x3p") && err.contains("--units mm disagrees"),
        "{err}"
    );
    assert!(!store.exists());
    let (code, _, err) = run(&["import", p(&input), "-o", p(&store), "--units", "m"]);
    assert_eq!(code, 0, "{err}");
}

/// `--x3p` needs a grid: a store imported from a mesh is refused before
/// any band is written.
#[test]
fn x3p_bands_need_a_grid_store() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let (code, _, err) = run(&["run", "-o", p(&out), "--levels", "4", "--quiet"]);
    assert_eq!(code, 0, "{err}");
    let bands = dir.path().join("bands");
    let (code, _, err) = run(&["bands", p(&out.join("store")), "-o", p(&bands), "--x3p"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("no grid.mb") && err.contains("X3P"), "{err}");
    assert!(!bands.exists());
    // `run` says so before it imports anything.
    let again = dir.path().join("again");
    let (code, _, err) = run(&["run", "-o", p(&again), "--x3p", "--quiet"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--x3p") && !again.exists(), "{err}");
}

/// A real measurement (`sample-land.x3p`, a Sensofar confocal scan of a
/// bullet land from x3ptools, in $MESHBANDS_REALDATA or ../shared/realdata):
/// its grid's valid points in a triangle are the vertices of
/// `sample-land_mesh.ply` (the same scan as a mesh) that are in a face, bit
/// for bit, with as many triangles; its bands come back as X3P files.
#[test]
fn the_real_x3p_measurement_imports_like_its_mesh() {
    let data = std::env::var_os("MESHBANDS_REALDATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata"));
    let x3p = data.join("sample-land.x3p");
    if !x3p.exists() {
        eprintln!(
            "realdata: no {} (set MESHBANDS_REALDATA); not checked",
            x3p.display()
        );
        return;
    }
    let m = read_mesh(&x3p, &ReadOptions::default()).unwrap();
    let ply = data.join("sample-land_mesh.ply");
    if ply.exists() {
        let mesh = read_mesh(&ply, &ReadOptions::default()).unwrap();
        let mut in_face = vec![false; mesh.positions.len()];
        mesh.faces
            .view()
            .for_each_triangle(|_, t| t.iter().for_each(|&v| in_face[v as usize] = true));
        let kept: Vec<[f64; 3]> = (0..in_face.len())
            .filter(|&v| in_face[v])
            .map(|v| mesh.positions[v])
            .collect();
        assert_eq!(m.positions, kept);
        assert_eq!(m.faces.len(), mesh.faces.len());
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let (code, _, err) = run(&[
        "run",
        p(&x3p),
        "-o",
        p(&out),
        "--x3p",
        "--levels",
        "6",
        "--quiet",
    ]);
    assert_eq!(code, 0, "{err}");
    let store = Store::open(&out.join("store")).unwrap();
    let grid = GridFile::open(&store.paths.grid(), store.vertex_count()).unwrap();
    assert_eq!(grid.layout.size, [918, 256]);
    let back = read_mesh(&out.join("roughness.x3p"), &ReadOptions::default()).unwrap();
    assert_eq!(back.positions.len(), m.positions.len());
}
