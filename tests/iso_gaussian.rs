//! The gaussian scheme against an independent ISO 16610-61 areal Gaussian
//! filter, for both kinds of vertex areas: on a real measurement (the
//! bullet-land scan, as the X3P file meshbands writes of it and as the mesh
//! it is distributed as, whose diagonals differ, and where it is beside
//! them the instrument's own X3P file), and on the textured
//! saddle and plane, where the reference follows the known form.
//!
//! The reference is the standard's weighting function
//! `s(x, y) = exp(−π (x² + y²) / (α λc)²) / (α² λc²)`, α = √(ln 2 / π),
//! applied directly to the measured points, its weights renormalised over
//! them, and evaluated only where its support (±λc) holds measured points
//! only: end effects and holes are left out. The store's mean surface at
//! λc (the L-filtered surface: the levels above λc and the approximation)
//! is compared with it there: the RMS of the difference and its largest
//! value, as fractions of the Sq of the roughness (the S-L surface: the
//! heights less the reference's mean), and the largest ratio of the two
//! in windows of λc × λc. The figures are printed
//! (`cargo test --release iso_gaussian -- --nocapture --test-threads 1`)
//! and are those of docs/transmission.md; the bounds are a little above
//! them.

use std::path::{Path, PathBuf};

use meshbands::export::X3pWriter;
use meshbands::import::{ReadOptions, read_mesh};
use meshbands::mesh::Mesh;
use meshbands::reference::Surface as Form;
use meshbands::store::{GridLayout, Store};
use meshbands::vocab::Field;

use crate::util::*;

/// The scan's sample spacing in x and y (realdata/README.md), metres.
const PIXEL: f64 = 2.58e-6;

/// The standard's α: the Gaussian passes half the amplitude at λc.
fn alpha() -> f64 {
    (std::f64::consts::LN_2 / std::f64::consts::PI).sqrt()
}

/// Heights on a grid, x fastest; NaN where nothing was measured.
struct Grid {
    nx: usize,
    ny: usize,
    z: Vec<f64>,
}

impl Grid {
    fn valid(&self, k: usize) -> bool {
        self.z[k].is_finite()
    }

    /// Points whose square of half-side `r` lies in the grid and holds
    /// measured points only (a summed-area table of the unmeasured ones).
    fn interior(&self, r: usize) -> Vec<bool> {
        let (nx, ny) = (self.nx, self.ny);
        let mut sat = vec![0u32; (nx + 1) * (ny + 1)];
        for j in 0..ny {
            for i in 0..nx {
                let bad = u32::from(!self.valid(j * nx + i));
                sat[(j + 1) * (nx + 1) + i + 1] =
                    bad + sat[j * (nx + 1) + i + 1] + sat[(j + 1) * (nx + 1) + i]
                        - sat[j * (nx + 1) + i];
            }
        }
        let mut out = vec![false; nx * ny];
        for j in r..ny.saturating_sub(r) {
            for i in r..nx.saturating_sub(r) {
                let (i0, i1, j0, j1) = (i - r, i + r + 1, j - r, j + r + 1);
                let bad = sat[j1 * (nx + 1) + i1] + sat[j0 * (nx + 1) + i0]
                    - sat[j0 * (nx + 1) + i1]
                    - sat[j1 * (nx + 1) + i0];
                out[j * nx + i] = bad == 0;
            }
        }
        out
    }

    /// The ISO 16610-61 mean surface at the cut-off `lc` (in grid
    /// spacings): the weighting function, separable, sampled at the grid
    /// points within ±⌈λc⌉ (beyond λc its weight is below 7e-7 of the
    /// peak) and renormalised over the measured ones; NaN where no point is
    /// measured within reach.
    fn iso_mean(&self, lc: f64) -> Vec<f64> {
        let r = lc.ceil() as usize;
        let al = alpha() * lc;
        let g: Vec<f64> = (0..=2 * r)
            .map(|k| {
                let x = k as f64 - r as f64;
                (-std::f64::consts::PI * (x / al).powi(2)).exp() / al
            })
            .collect();
        let (nx, ny) = (self.nx, self.ny);
        let (mut num, mut den) = (vec![0.0; nx * ny], vec![0.0; nx * ny]);
        // Along x, then along y, for the weighted heights and the weights.
        for j in 0..ny {
            for i in 0..nx {
                let (mut a, mut b) = (0.0, 0.0);
                for (k, w) in g.iter().enumerate() {
                    let Some(ii) = (i + k).checked_sub(r).filter(|&ii| ii < nx) else {
                        continue;
                    };
                    let z = self.z[j * nx + ii];
                    if z.is_finite() {
                        a += w * z;
                        b += w;
                    }
                }
                num[j * nx + i] = a;
                den[j * nx + i] = b;
            }
        }
        let mut out = vec![f64::NAN; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let (mut a, mut b) = (0.0, 0.0);
                for (k, w) in g.iter().enumerate() {
                    let Some(jj) = (j + k).checked_sub(r).filter(|&jj| jj < ny) else {
                        continue;
                    };
                    a += w * num[jj * nx + i];
                    b += w * den[jj * nx + i];
                }
                if b > 0.0 {
                    out[j * nx + i] = a / b;
                }
            }
        }
        out
    }
}

/// How a store's mean surface agrees with the reference's.
#[derive(Debug, Clone, Copy)]
struct Agreement {
    points: usize,
    /// Sq of the roughness (heights less the reference's mean).
    sq: f64,
    /// RMS and largest |store − reference|, over `sq`.
    rms: f64,
    max: f64,
    /// The largest over windows of max |store − reference| / the window's
    /// own roughness Sq.
    window: f64,
}

/// One measured comparison: the mesh, its vertex areas, the cut-off (grid
/// spacings) and the agreement.
type Row = (&'static str, &'static str, f64, Agreement);

/// Prints `rows` and checks each against its bounds in `bounds` (mesh,
/// areas, cut-off, RMS and largest difference over Sq), and that mixed
/// areas agree at least as well as barycentric ones wherever `better`
/// names the mesh.
fn check(rows: &[Row], bounds: &[(&str, &str, f64, f64, f64)], better: &[&str]) {
    println!(
        "{:<7} {:<12} {:>4}  {:>7}  {:>10}  {:>9}  {:>9}  {:>9}",
        "mesh", "areas", "λc/h", "points", "Sq", "rms/Sq", "max/Sq", "windows"
    );
    for (mesh, areas, lc, a) in rows {
        println!(
            "{mesh:<7} {areas:<12} {lc:>4}  {:>7}  {:>10.4e}  {:>9.3e}  {:>9.3e}  {:>9.3e}",
            a.points, a.sq, a.rms, a.max, a.window
        );
    }
    for (mesh, areas, lc, a) in rows {
        let &(.., rms, max) = bounds
            .iter()
            .find(|b| (b.0, b.1, b.2) == (*mesh, *areas, *lc))
            .unwrap_or_else(|| panic!("no bound for {mesh} {areas} {lc}"));
        assert!(
            a.rms <= rms,
            "{mesh} {areas} λc {lc}: rms {:.4e} Sq > {rms:e}",
            a.rms
        );
        assert!(
            a.max <= max,
            "{mesh} {areas} λc {lc}: max {:.4e} Sq > {max:e}",
            a.max
        );
        if better.contains(mesh) && *areas == "mixed" {
            let bary = rows
                .iter()
                .find(|r| (r.0, r.1, r.2) == (*mesh, "barycentric", *lc))
                .expect("both kinds measured");
            assert!(
                a.rms <= bary.3.rms,
                "{mesh} λc {lc}: mixed {a:?}, barycentric {:?}",
                bary.3
            );
        }
    }
}

/// `got` and `want` (means), `z` (heights), on a grid `nx` wide, over
/// `interior`, with windows of `win` × `win` points (those at least half
/// interior).
fn agreement(
    got: &[f64],
    want: &[f64],
    z: &[f64],
    interior: &[bool],
    nx: usize,
    win: usize,
) -> Agreement {
    let keep: Vec<usize> = (0..z.len()).filter(|&k| interior[k]).collect();
    assert!(!keep.is_empty(), "no interior points");
    for &k in &keep {
        assert!(got[k].is_finite(), "grid point {k}: no store value");
    }
    let rms = |ks: &mut dyn Iterator<Item = f64>| {
        let (s, n) = ks.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
        (s / n as f64).sqrt()
    };
    let sq = rms(&mut keep.iter().map(|&k| z[k] - want[k]));
    let d = rms(&mut keep.iter().map(|&k| got[k] - want[k]));
    let max = keep
        .iter()
        .map(|&k| (got[k] - want[k]).abs())
        .fold(0.0, f64::max);
    let ny = z.len() / nx;
    let mut window = 0.0f64;
    for j0 in (0..ny).step_by(win) {
        for i0 in (0..nx).step_by(win) {
            let ks: Vec<usize> = (j0..(j0 + win).min(ny))
                .flat_map(|j| (i0..(i0 + win).min(nx)).map(move |i| j * nx + i))
                .filter(|&k| interior[k])
                .collect();
            if 2 * ks.len() < win * win {
                continue;
            }
            let local = rms(&mut ks.iter().map(|&k| z[k] - want[k]));
            let worst = ks
                .iter()
                .map(|&k| (got[k] - want[k]).abs())
                .fold(0.0, f64::max);
            window = window.max(worst / local);
        }
    }
    Agreement {
        points: keep.len(),
        sq,
        rms: d / sq,
        max: max / sq,
        window,
    }
}

/// `meshbands import INPUT` into DIR/NAME.store with `import` arguments,
/// `decompose` with the gaussian cut-offs `cutoffs` (as `--cutoffs`
/// writes them), and `bands` of the mean surface at each; returns the
/// store and each mean's `height` in input order.
fn store_means(
    dir: &Path,
    name: &str,
    input: &Path,
    import: &[&str],
    cutoffs: &[String],
) -> (PathBuf, Vec<Vec<f64>>) {
    let store = dir.join(format!("{name}.store"));
    let ok = |args: &[&str]| {
        let (code, _, err) = run(args);
        assert_eq!(code, 0, "{args:?}: {err}");
    };
    ok(&[&["-q", "import", p(input), "-o", p(&store)][..], import].concat());
    ok(&[
        "-q",
        "decompose",
        p(&store),
        "--scheme",
        "gaussian",
        "--cutoffs",
        &cutoffs.join(","),
    ]);
    let n = cutoffs.len();
    let specs: Vec<String> = (1..=n)
        .map(|k| match k {
            _ if k == n => format!("--band=m{k}=approx"),
            _ if k + 1 == n => format!("--band=m{k}={n}+approx"),
            _ => format!("--band=m{k}={}-{n}+approx", k + 1),
        })
        .collect();
    let out = dir.join(format!("{name}.bands"));
    let specs: Vec<&str> = specs.iter().map(String::as_str).collect();
    ok(&[&["-q", "bands", p(&store), "-o", p(&out)][..], &specs].concat());
    let means = (1..=n)
        .map(|k| read_ply_table(&out.join(format!("m{k}.ply"))).col("height"))
        .collect();
    (store, means)
}

/// Input-order values laid on the grid points of `mesh`'s vertices (at
/// `offset + (i, j) · PIXEL`), NaN at the others.
fn on_grid(values: &[f64], mesh: &Mesh, offset: [f64; 2], nx: usize, ny: usize) -> Vec<f64> {
    assert_eq!(values.len(), mesh.positions.len());
    let mut out = vec![f64::NAN; nx * ny];
    for (v, p) in values.iter().zip(&mesh.positions) {
        let (i, j) = grid_point(*p, offset);
        out[j * nx + i] = *v;
    }
    out
}

/// The grid point a position sits on; it must sit on one.
fn grid_point(p: [f64; 3], offset: [f64; 2]) -> (usize, usize) {
    let (fi, fj) = ((p[0] - offset[0]) / PIXEL, (p[1] - offset[1]) / PIXEL);
    let (i, j) = (fi.round(), fj.round());
    assert!(
        (fi - i).abs() < 1e-6 && (fj - j).abs() < 1e-6 && i >= 0.0 && j >= 0.0,
        "{p:?} is not on the {PIXEL} m grid"
    );
    (i as usize, j as usize)
}

/// The sign of a plane store's heights against +z (its normal is turned to
/// agree with the faces).
fn up(store: &Path) -> f64 {
    match Store::open(store).unwrap().manifest.field {
        Field::Residual(r) => match r.surface {
            Form::Plane { normal, .. } => normal[2].signum(),
            other => panic!("not a plane: {other:?}"),
        },
        other => panic!("not heights over a reference: {other:?}"),
    }
}

/// The measurement as the mesh it is distributed as (else the X3P file it
/// came from): its positions (on the grid) and faces, what it was read
/// from, and the X3P file when that is beside it.
fn land_scan() -> Option<(Mesh, &'static str, Option<PathBuf>)> {
    let data = std::env::var_os("MESHBANDS_REALDATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata"));
    let x3p = Some(data.join("sample-land.x3p")).filter(|p| p.exists());
    for (file, what) in [("sample-land_mesh.ply", "mesh"), ("sample-land.x3p", "x3p")] {
        let path = data.join(file);
        if path.exists() {
            return Some((
                read_mesh(&path, &ReadOptions::default()).unwrap(),
                what,
                x3p,
            ));
        }
    }
    eprintln!(
        "realdata: no sample-land_mesh.ply or sample-land.x3p in {} (set MESHBANDS_REALDATA); not checked",
        data.display()
    );
    None
}

/// The least-squares plane of `z` over its measured points (vertical
/// distances: the F-operator of the grid), subtracted.
fn levelled(g: &Grid) -> Grid {
    let ks: Vec<usize> = (0..g.z.len()).filter(|&k| g.valid(k)).collect();
    let at = |k: usize| [(k % g.nx) as f64, (k / g.nx) as f64, g.z[k]];
    let n = ks.len() as f64;
    let mean = [0, 1, 2].map(|c| ks.iter().map(|&k| at(k)[c]).sum::<f64>() / n);
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &k in &ks {
        let [x, y, z] = at(k);
        let (x, y, z) = (x - mean[0], y - mean[1], z - mean[2]);
        (sxx, sxy, syy, sxz, syz) = (
            sxx + x * x,
            sxy + x * y,
            syy + y * y,
            sxz + x * z,
            syz + y * z,
        );
    }
    let det = sxx * syy - sxy * sxy;
    let (b, c) = ((sxz * syy - syz * sxy) / det, (syz * sxx - sxz * sxy) / det);
    let z = (0..g.z.len())
        .map(|k| {
            let [x, y, z] = at(k);
            z - mean[2] - b * (x - mean[0]) - c * (y - mean[1])
        })
        .collect();
    Grid {
        nx: g.nx,
        ny: g.ny,
        z,
    }
}

/// The agreement of each area kind's store on `input`.
fn land_case(
    dir: &Path,
    name: &'static str,
    (input, mesh): (&Path, &Mesh),
    (grid, offset): (&Grid, [f64; 2]),
    lcs: &[f64],
    import: &[&str],
) -> Vec<Row> {
    let cutoffs: Vec<String> = lcs
        .iter()
        .map(|l| format!("{:.6}um", l * PIXEL * 1e6))
        .collect();
    let mut out = Vec::new();
    for areas in ["mixed", "barycentric"] {
        let args = [import, &["--areas", areas]].concat();
        let (store, means) = store_means(dir, &format!("{name}-{areas}"), input, &args, &cutoffs);
        // The reference filters the heights the store relaxes, over its
        // own plane: on the X3P the plane is fitted to the points in a
        // triangle, and without the isolated ones it tilts by 1e-4 (heights
        // up to 1.3e-7 m from the test's levelling), which would pass into
        // every mean surface. The foot points stay on the grid within
        // 1e-4 of the heights (3e-9 m).
        let st = Store::open(&store).unwrap();
        let s = up(&store);
        let mut heights = vec![0.0; st.vertex_count()];
        for (k, &v) in st.store_to_input().iter().enumerate() {
            heights[v as usize] = s * st.values.values()[k];
        }
        let own = Grid {
            nx: grid.nx,
            ny: grid.ny,
            z: on_grid(&heights, mesh, offset, grid.nx, grid.ny),
        };
        let off = (0..own.z.len())
            .filter(|&k| own.valid(k))
            .map(|k| (own.z[k] - grid.z[k]).abs())
            .fold(0.0, f64::max);
        assert!(
            off < 1e-6,
            "{name}: the store's heights are off the levelled ones by {off:e} m"
        );
        for (lc, mean) in lcs.iter().zip(&means) {
            let got: Vec<f64> = on_grid(mean, mesh, offset, grid.nx, grid.ny)
                .into_iter()
                .map(|h| s * h)
                .collect();
            let want = own.iso_mean(*lc);
            let interior = own.interior(lc.ceil() as usize);
            let a = agreement(&got, &want, &own.z, &interior, grid.nx, lc.round() as usize);
            out.push((name, areas, *lc, a));
        }
    }
    out
}

/// (mesh, areas, λc in spacings, RMS and largest difference over Sq).
const LAND_BOUNDS: &[(&str, &str, f64, f64, f64)] = &[
    ("x3p", "mixed", 15.0, 7.2e-3, 8.9e-2),
    ("x3p", "mixed", 30.0, 2.2e-3, 1.1e-2),
    ("x3p", "mixed", 60.0, 5.7e-4, 2.0e-3),
    ("x3p", "barycentric", 15.0, 7.2e-3, 8.9e-2),
    ("x3p", "barycentric", 30.0, 2.2e-3, 1.1e-2),
    ("x3p", "barycentric", 60.0, 5.7e-4, 2.0e-3),
    ("mesh", "mixed", 15.0, 7.2e-3, 8.9e-2),
    ("mesh", "mixed", 30.0, 2.2e-3, 1.1e-2),
    ("mesh", "mixed", 60.0, 5.8e-4, 2.1e-3),
    ("mesh", "barycentric", 15.0, 1.1e-2, 2.4e-1),
    ("mesh", "barycentric", 30.0, 3.3e-3, 2.3e-2),
    ("mesh", "barycentric", 60.0, 1.2e-3, 4.2e-3),
    // The instrument's file as it is, over the store's own plane.
    ("file", "mixed", 15.0, 1.05e-2, 4.4e-1),
    ("file", "mixed", 30.0, 3.8e-3, 3.2e-2),
    ("file", "mixed", 60.0, 2.6e-3, 1.5e-2),
    ("file", "barycentric", 15.0, 1.05e-2, 4.4e-1),
    ("file", "barycentric", 30.0, 3.8e-3, 3.2e-2),
    ("file", "barycentric", 60.0, 2.6e-3, 1.5e-2),
];

#[test]
fn the_gaussian_mean_surface_agrees_with_the_iso_16610_61_filter_on_a_real_measurement() {
    let Some((scan, what, instrument)) = land_scan() else {
        return;
    };
    // The grid the samples sit on (one vertex per measured sample), from
    // the smallest x and y.
    let least = |c: usize| {
        scan.positions
            .iter()
            .map(|p| p[c])
            .fold(f64::INFINITY, f64::min)
    };
    let offset = [least(0), least(1)];
    let points: Vec<(usize, usize)> = scan
        .positions
        .iter()
        .map(|&p| grid_point(p, offset))
        .collect();
    let nx = points.iter().map(|q| q.0).max().unwrap() + 1;
    let ny = points.iter().map(|q| q.1).max().unwrap() + 1;
    assert_eq!((nx, ny), (918, 256), "the scan's grid");
    let mut raw = Grid {
        nx,
        ny,
        z: vec![f64::NAN; nx * ny],
    };
    for (&(i, j), p) in points.iter().zip(&scan.positions) {
        raw.z[j * nx + i] = p[2];
    }
    // Levelled first, as ISO 16610-61 filters the levelled surface on the
    // instrument's grid: the store filters on its fitted plane's foot
    // points, which a tilt (here 3%) would move sideways by the tilt times
    // the height (the land's curvature, 34 µm RMS: up to 1.7 µm), a
    // difference of geometry this comparison would count as the filter's.
    let grid = levelled(&raw);
    let dir = tempfile::tempdir().unwrap();
    // The X3P of the measurement, levelled, through meshbands' writer, and
    // the mesh as given (its own diagonals), levelled the same way.
    let x3p = dir.path().join("land.x3p");
    let layout = GridLayout {
        size: [nx as u64, ny as u64],
        increment: [PIXEL, PIXEL],
        offset,
    };
    let mut w = X3pWriter::create(&x3p, &layout).unwrap();
    grid.z.iter().for_each(|&z| w.push(z));
    w.finish().unwrap();
    let x3p_mesh = read_mesh(&x3p, &ReadOptions::default()).unwrap();
    let ply = dir.path().join("land.ply");
    let positions = scan
        .positions
        .iter()
        .zip(&points)
        .map(|(p, &(i, j))| [p[0], p[1], grid.z[j * nx + i]])
        .collect();
    write_mesh(
        &ply,
        &Mesh {
            positions,
            faces: scan.faces.clone(),
            field: None,
        },
    );
    let ply_mesh = read_mesh(&ply, &ReadOptions::default()).unwrap();
    println!("ISO 16610-61 against the gaussian scheme on the land scan (from its {what}):");
    let lcs = [15.0, 30.0, 60.0];
    let on = (&grid, offset);
    let mut rows = land_case(dir.path(), "x3p", (&x3p, &x3p_mesh), on, &lcs, &[]);
    let plane = ["--reference", "plane", "--units", "m"];
    rows.extend(land_case(
        dir.path(),
        "mesh",
        (&ply, &ply_mesh),
        on,
        &lcs,
        &plane,
    ));
    // The instrument's own file, imported as a user would: over its own
    // plane, whose foot points a 3% tilt moves sideways by up to 1.7 um
    // (see above), which this comparison counts as the filter's.
    if let Some(file) = &instrument {
        let file_mesh = read_mesh(file, &ReadOptions::default()).unwrap();
        rows.extend(land_case(
            dir.path(),
            "file",
            (file, &file_mesh),
            on,
            &lcs,
            &[],
        ));
    }
    // A little above the figures measured. The X3P's one diagonal gives
    // every inner vertex six triangles, whose two kinds of areas are the
    // same; the mesh's diagonals alternate, like the saddle's below (read
    // from the X3P file, the "mesh" has its one diagonal too).
    let better: &[&str] = if what == "mesh" { &["mesh"] } else { &[] };
    check(&rows, LAND_BOUNDS, better);
}

/// (surface, areas, λc in spacings, RMS and largest difference over Sq);
/// `centre` and `plane-c` are the points with |x|, |y| < 0.3.
const SURFACE_BOUNDS: &[(&str, &str, f64, f64, f64)] = &[
    ("saddle", "mixed", 5.0, 1.1e-1, 6.4e-1),
    ("saddle", "mixed", 10.0, 6.8e-2, 2.8e-1),
    ("saddle", "mixed", 15.0, 5.4e-2, 2.4e-1),
    ("saddle", "barycentric", 5.0, 2.0e-1, 8.7e-1),
    ("saddle", "barycentric", 10.0, 8.3e-2, 3.3e-1),
    ("saddle", "barycentric", 15.0, 5.8e-2, 2.4e-1),
    ("centre", "mixed", 5.0, 9.0e-2, 3.1e-1),
    ("centre", "mixed", 10.0, 1.3e-2, 4.6e-2),
    ("centre", "mixed", 15.0, 9.1e-3, 3.2e-2),
    ("centre", "barycentric", 5.0, 1.9e-1, 7.4e-1),
    ("centre", "barycentric", 10.0, 4.2e-2, 1.3e-1),
    ("centre", "barycentric", 15.0, 2.0e-2, 5.7e-2),
    ("plane", "mixed", 5.0, 8.9e-2, 3.6e-1),
    ("plane", "mixed", 10.0, 1.1e-2, 3.5e-2),
    ("plane", "mixed", 15.0, 6.4e-3, 1.6e-2),
    ("plane", "barycentric", 5.0, 1.8e-1, 8.7e-1),
    ("plane", "barycentric", 10.0, 4.1e-2, 1.9e-1),
    ("plane", "barycentric", 15.0, 2.0e-2, 7.3e-2),
    ("plane-c", "mixed", 5.0, 8.9e-2, 3.1e-1),
    ("plane-c", "mixed", 10.0, 9.7e-3, 3.1e-2),
    ("plane-c", "mixed", 15.0, 6.3e-3, 1.6e-2),
    ("plane-c", "barycentric", 5.0, 1.8e-1, 7.4e-1),
    ("plane-c", "barycentric", 10.0, 3.9e-2, 1.2e-1),
    ("plane-c", "barycentric", 15.0, 1.8e-2, 5.5e-2),
];

/// The same comparison on the paper's textured saddle, z = (x² − y²)/2 on
/// a 121 × 121 grid with alternating diagonals (so valences 4 and 8, whose
/// barycentric areas are 2/3 and 4/3 of a cell), and on the flat textured
/// plane of the same grid: each imported with a reference (quadric,
/// plane), whose heights the store filters along the fitted form. The
/// reference weighs point pairs by their distance on the known form (the
/// chord between the form's points, shorter than the geodesic by (κd)²/24
/// of it: below 1e-4 at the kernel's standard deviation for the largest
/// λc, κ ≤ 1) and each point by the form's area element √(1 + |∇z|²).
#[test]
fn on_the_textured_saddle_and_plane_the_gaussian_mean_surface_agrees_with_a_gaussian_along_the_form()
 {
    use meshbands::synth::Surface;
    let dir = tempfile::tempdir().unwrap();
    let n = 121usize;
    let h = 2.0 / (n - 1) as f64;
    let lcs = [5.0, 10.0, 15.0];
    let cutoffs: Vec<String> = lcs.iter().map(|l| format!("{:.12}", l * h)).collect();
    println!("a Gaussian along the form against the gaussian scheme on the textured surfaces:");
    let mut rows = Vec::new();
    for (surface, reference) in [(Surface::Saddle, "quadric"), (Surface::Plane, "plane")] {
        let synth = synth_mesh(surface, |_| {});
        let name: &'static str = surface.name();
        let ply = dir.path().join(format!("{name}.ply"));
        write_mesh(&ply, &synth.mesh);
        let form = |i: usize, j: usize| {
            let (x, y) = (-1.0 + i as f64 * h, -1.0 + j as f64 * h);
            match surface {
                Surface::Saddle => [x, y, (x * x - y * y) / 2.0],
                _ => [x, y, 0.0],
            }
        };
        let slope = |q: [f64; 3]| match surface {
            Surface::Saddle => q[0] * q[0] + q[1] * q[1],
            _ => 0.0,
        };
        let far = synth.form[5 * n + 7];
        assert!(
            (0..3).all(|c| (far[c] - form(7, 5)[c]).abs() < 1e-15),
            "{name}: {far:?}"
        );
        for areas in ["mixed", "barycentric"] {
            let import = ["--reference", reference, "--areas", areas];
            let (store, means) = store_means(
                dir.path(),
                &format!("{name}-{areas}"),
                &ply,
                &import,
                &cutoffs,
            );
            let st = Store::open(&store).unwrap();
            let mut z = vec![0.0; n * n];
            for (k, &v) in st.store_to_input().iter().enumerate() {
                z[v as usize] = st.values.values()[k];
            }
            for (lc, mean) in lcs.iter().zip(&means) {
                let r = lc.ceil() as usize;
                let al2 = (alpha() * lc * h).powi(2);
                let mut want = vec![f64::NAN; n * n];
                let mut interior = vec![false; n * n];
                for j in r..n - r {
                    for i in r..n - r {
                        let p = form(i, j);
                        let (mut a, mut b) = (0.0, 0.0);
                        for jj in j - r..=j + r {
                            for ii in i - r..=i + r {
                                let q = form(ii, jj);
                                let d2: f64 = (0..3).map(|c| (q[c] - p[c]).powi(2)).sum();
                                let w = (-std::f64::consts::PI * d2 / al2).exp()
                                    * (1.0 + slope(q)).sqrt();
                                a += w * z[jj * n + ii];
                                b += w;
                            }
                        }
                        want[j * n + i] = a / b;
                        interior[j * n + i] = true;
                    }
                }
                rows.push((
                    name,
                    areas,
                    *lc,
                    agreement(mean, &want, &z, &interior, n, lc.round() as usize),
                ));
                // Where the saddle's cells are hardly sheared (slopes below
                // 0.42), apart.
                let centre: Vec<bool> = (0..n * n)
                    .map(|k| {
                        let q = form(k % n, k / n);
                        interior[k] && q[0].abs() < 0.3 && q[1].abs() < 0.3
                    })
                    .collect();
                let inner = if surface == Surface::Saddle {
                    "centre"
                } else {
                    "plane-c"
                };
                rows.push((
                    inner,
                    areas,
                    *lc,
                    agreement(mean, &want, &z, &centre, n, lc.round() as usize),
                ));
            }
        }
    }
    check(
        &rows,
        SURFACE_BOUNDS,
        &["saddle", "centre", "plane", "plane-c"],
    );
}
