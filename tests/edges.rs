//! End effects on open surfaces: the `edge` flag of every band, its
//! exclusion from the areal parameters, the rim distance behind it (stored
//! by import, computed for older stores), and closed surfaces.

use std::path::{Path, PathBuf};

use meshbands::bands::{BandsConfig, EndEffects, Summary, bands};
use meshbands::export::write_mesh_ply;
use meshbands::import::{ImportConfig, import};
use meshbands::mesh::FaceBuf;
use meshbands::progress::Silent;
use meshbands::relax::{DecomposeConfig, decompose};
use meshbands::store::{RimFile, Store};
use meshbands::synth::Surface;
use meshbands::vocab::{LengthUnit, Scheme, VertexOrder};

use crate::util::*;

/// Grid side of the flat patch: vertices at integer (i, j), z = 0.
const G: usize = 41;

/// A flat `G × G` patch of unit spacing (cells split along alternating
/// diagonals) carrying a scalar texture `t`: its rim distances are known,
/// `min(i, j, G−1−i, G−1−j)`, while `t` gives the bands something to measure.
fn flat_patch(dir: &Path) -> (PathBuf, Vec<f64>) {
    let mut positions = Vec::new();
    let mut t = Vec::new();
    let mut rim = Vec::new();
    let mut next = xorshift(7);
    for j in 0..G {
        for i in 0..G {
            let noise = (next() >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            positions.push([i as f64, j as f64, 0.0]);
            t.push((0.4 * i as f64).sin() * (0.3 * j as f64).cos() + 0.2 * noise);
            rim.push(i.min(j).min(G - 1 - i).min(G - 1 - j) as f64);
        }
    }
    let faces = flat_faces();
    let ply = dir.join("flat.ply");
    write_mesh_ply(&ply, &positions, &[("t", &t)], faces.view()).unwrap();
    (ply, rim)
}

fn import_with(mesh: &Path, store: &Path, field: Option<&str>, order: VertexOrder) {
    let cfg = ImportConfig {
        field: field.map(String::from),
        order,
        ..Default::default()
    };
    import(mesh, store, &cfg, &Silent).unwrap_or_else(|e| panic!("{e}"));
}

fn decompose_with(store: &Path, scheme: Scheme, levels: u32) {
    let cfg = DecomposeConfig {
        levels,
        threads: Some(2),
        chunk_rows: 512,
        scheme,
        ..Default::default()
    };
    decompose(store, &cfg, &Silent).unwrap_or_else(|e| panic!("{e}"));
}

fn band_run(store: &Path, out: &Path, specs: &[&str], end_effects: EndEffects) -> Summary {
    let cfg = BandsConfig {
        bands: specs.iter().map(|s| s.to_string()).collect(),
        threads: Some(2),
        end_effects,
        ..Default::default()
    };
    bands(store, out, &cfg, &Silent).unwrap_or_else(|e| panic!("{e}"))
}

fn flat_faces() -> FaceBuf {
    let mut faces = FaceBuf::new();
    let v = |i: usize, j: usize| (j * G + i) as u32;
    for j in 0..G - 1 {
        for i in 0..G - 1 {
            if (i + j) % 2 == 0 {
                faces.push(&[v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                faces.push(&[v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
            } else {
                faces.push(&[v(i, j), v(i + 1, j), v(i, j + 1)]);
                faces.push(&[v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)]);
            }
        }
    }
    faces
}

/// Vertex areas of the flat patch (mixed, the default): each right
/// triangle of area ½ gives its right-angled corner its Voronoi region, a
/// quarter, and each other corner an eighth.
fn flat_areas() -> Vec<f64> {
    let mut a = vec![0.0; G * G];
    let at = |v: u32| [(v as usize % G) as f64, (v as usize / G) as f64];
    flat_faces().view().for_each_triangle(|_, t| {
        for k in 0..3 {
            let (o, p, q) = (at(t[k]), at(t[(k + 1) % 3]), at(t[(k + 2) % 3]));
            let right = (p[0] - o[0]) * (q[0] - o[0]) + (p[1] - o[1]) * (q[1] - o[1]) == 0.0;
            a[t[k] as usize] += if right { 0.25 } else { 0.125 };
        }
    });
    a
}

/// Area-weighted RMS of `h` over the vertices `keep` selects.
fn sq(h: &[f64], area: &[f64], keep: impl Fn(usize) -> bool) -> f64 {
    let (mut s, mut a) = (0.0, 0.0);
    for i in (0..h.len()).filter(|&i| keep(i)) {
        s += area[i] * h[i] * h[i];
        a += area[i];
    }
    (s / a).sqrt()
}

#[test]
fn on_a_flat_patch_edge_flags_are_exactly_the_vertices_within_the_end_effect_distance() {
    let dir = tempfile::tempdir().unwrap();
    let (ply, rim) = flat_patch(dir.path());
    let store = dir.path().join("flat.store");
    import_with(&ply, &store, Some("t"), VertexOrder::Hilbert);
    // Gaussian cut-offs set the end-effect distances exactly (half of
    // each): 2.5 and 4.5 grid spacings, halfway between grid distances so
    // that the test does not hinge on rounding.
    decompose_with(
        &store,
        Scheme::Gaussian {
            cutoffs: vec![5.0, 9.0],
            units: LengthUnit::Mm,
        },
        2,
    );
    // A band with the approximation ends where the decomposition does,
    // whatever its detail levels.
    let specs = ["r=1", "w=2", "all=1-2+approx", "f=approx", "lo=1+approx"];
    let want_d = [2.5, 4.5, 4.5, 4.5, 4.5];
    let out = dir.path().join("out");
    let ex = band_run(&store, &out, &specs, EndEffects::Exclude);
    let area = flat_areas();
    for (k, b) in ex.bands.iter().enumerate() {
        assert_eq!(b.end_effects.distance, want_d[k], "{}", b.name);
        let t = read_ply_table(&out.join(b.file.as_deref().unwrap()));
        assert_eq!(t.names.last().map(String::as_str), Some("edge"));
        let flags = t.col("edge");
        let want: Vec<f64> = rim
            .iter()
            .map(|&r| f64::from(u8::from(r < want_d[k])))
            .collect();
        assert_eq!(flags, want, "{}: edge flags", b.name);
        let count = want.iter().filter(|&&f| f == 1.0).count() as u64;
        assert_eq!(b.end_effects.edge_vertices, count, "{}", b.name);
        // Vertices come back in input order whatever the store order.
        let xyz = t.vec3("x", "y", "z");
        for (v, p) in xyz.iter().enumerate() {
            assert_eq!(*p, [(v % G) as f64, (v / G) as f64, 0.0], "vertex {v}");
        }
    }
    // The parameters leave the edge vertices out by default and keep them
    // with `include`; the counts say how many.
    let out_in = dir.path().join("out-include");
    let inc = band_run(&store, &out_in, &specs, EndEffects::Include);
    assert_eq!(ex.end_effects, EndEffects::Exclude);
    assert_eq!(inc.end_effects, EndEffects::Include);
    for (k, name) in ["r", "w"].iter().enumerate() {
        let h = read_ply_table(&out.join(format!("{name}.ply"))).col("t");
        let keep = |i: usize| rim[i] >= want_d[k];
        let (pe, pi) = (
            ex.bands[k].parameters.unwrap(),
            inc.bands[k].parameters.unwrap(),
        );
        let (se, si) = (sq(&h, &area, keep), sq(&h, &area, |_| true));
        assert!(
            (pe.sq - se).abs() <= 1e-12 * se,
            "{name}: {} vs {se}",
            pe.sq
        );
        assert!(
            (pi.sq - si).abs() <= 1e-12 * si,
            "{name}: {} vs {si}",
            pi.sq
        );
        // Far apart next to the tolerance above, so that ignoring the
        // exclusion could not pass.
        assert!(
            (se - si).abs() > 1e-6 * si,
            "{name}: exclusion changes Sq by only {:e}",
            se - si
        );
        let edge = ex.bands[k].end_effects.edge_vertices;
        assert!(edge > 0 && edge < (G * G) as u64);
        assert_eq!(ex.bands[k].end_effects.excluded_vertices, edge);
        assert_eq!(inc.bands[k].end_effects.excluded_vertices, 0);
        assert_eq!(inc.bands[k].end_effects.edge_vertices, edge);
        let excluded_area: f64 = (0..G * G).filter(|&i| !keep(i)).map(|i| area[i]).sum();
        assert!((ex.bands[k].end_effects.excluded_area - excluded_area).abs() < 1e-9);
        assert!((ex.bands[k].area + excluded_area - inc.bands[k].area).abs() < 1e-9);
    }
    // The approximation alone has no parameters, so excludes nothing.
    assert!(ex.bands[3].parameters.is_none());
    assert_eq!(ex.bands[3].end_effects.excluded_vertices, 0);
    assert!(ex.bands[3].end_effects.edge_vertices > 0);
    // The JSON carries the same.
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["end_effects"], "exclude");
    assert_eq!(json["bands"][0]["end_effects"]["distance"], 2.5);
}

#[test]
fn relax_bands_flag_below_the_estimated_end_effect_distance_of_their_last_level() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_mesh(Surface::Saddle, |c| c.grid = 61);
    let store = import_into(dir.path(), "s", &s.mesh, Default::default());
    decompose_store(&store, 12, 2, 1024);
    let out = dir.path().join("o");
    let summary = band_run(
        &store,
        &out,
        &["r=1-2", "w=3-10", "f=approx"],
        EndEffects::Exclude,
    );
    let st = Store::open(&store).unwrap();
    let h = st.manifest.stats.mean_edge_length;
    let rim = RimFile::open(&st.paths.rim(), st.vertex_count()).unwrap();
    let s2i = st.store_to_input();
    let mut by_input = vec![0.0; st.vertex_count()];
    for (k, &d) in rim.distances().iter().enumerate() {
        by_input[s2i[k] as usize] = d;
    }
    for (b, last) in summary.bands.iter().zip([2u32, 10, 12]) {
        let want =
            0.5 * meshbands::cutoff::RELAX_CUTOFF_PER_SQRT_LEVEL * h * f64::from(last).sqrt();
        assert!(
            (b.end_effects.distance - want).abs() < 1e-12 * want,
            "{}",
            b.name
        );
        let flags = read_ply_table(&out.join(b.file.as_deref().unwrap())).col("edge");
        for (v, (&f, &d)) in flags.iter().zip(&by_input).enumerate() {
            assert_eq!(
                f == 1.0,
                d < want,
                "{} vertex {v}: rim distance {d}",
                b.name
            );
        }
    }
    // Longer levels reach further in.
    let e: Vec<u64> = summary
        .bands
        .iter()
        .map(|b| b.end_effects.edge_vertices)
        .collect();
    assert!(e[0] < e[1] && e[1] < e[2], "{e:?}");
}

#[test]
fn a_sphere_has_no_edge_vertices_and_no_rim_file() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_mesh(Surface::Sphere, |_| {});
    let store = import_into(dir.path(), "sphere", &s.mesh, Default::default());
    assert!(!store.join("rim.mb").exists());
    decompose_store(&store, 6, 2, 1024);
    let (ex, inc) = (dir.path().join("ex"), dir.path().join("in"));
    let a = band_run(&store, &ex, &["r=1-2", "f=approx"], EndEffects::Exclude);
    let b = band_run(&store, &inc, &["r=1-2", "f=approx"], EndEffects::Include);
    for (x, y) in a.bands.iter().zip(&b.bands) {
        assert_eq!(x.end_effects.edge_vertices, 0);
        assert_eq!(x.end_effects.excluded_vertices, 0);
        assert!(x.end_effects.distance > 0.0);
        assert_eq!(x.parameters, y.parameters);
        let flags = read_ply_table(&ex.join(x.file.as_deref().unwrap())).col("edge");
        assert!(flags.iter().all(|&f| f == 0.0));
    }
    assert!(
        !store.join("rim.mb").exists(),
        "bands made a rim file for a closed surface"
    );
}

#[test]
fn hilbert_and_input_order_give_the_same_bands_and_the_same_rim_bits() {
    let dir = tempfile::tempdir().unwrap();
    // Shuffled, so the two store orders differ from each other and from
    // the file's.
    let s = synth_mesh(Surface::Saddle, |c| {
        c.grid = 41;
        c.irregular = true;
    });
    let (mesh, _) = shuffled(&s.mesh, 99);
    let ply = dir.path().join("m.ply");
    write_mesh(&ply, &mesh);
    let mut tables = Vec::new();
    let mut rims = Vec::new();
    for order in [VertexOrder::Input, VertexOrder::Hilbert] {
        let store = dir.path().join(format!("{order:?}.store"));
        import_with(&ply, &store, None, order);
        decompose_store(&store, 8, 2, 1024);
        let out = dir.path().join(format!("{order:?}.out"));
        band_run(
            &store,
            &out,
            &["r=1-2", "w=3-8", "f=approx"],
            EndEffects::Exclude,
        );
        let st = Store::open(&store).unwrap();
        let rim = RimFile::open(&st.paths.rim(), st.vertex_count()).unwrap();
        assert_eq!(rim.rim_vertices, st.manifest.stats.boundary_vertices);
        let mut by_input = vec![0u64; st.vertex_count()];
        for (k, d) in rim.distances().iter().enumerate() {
            by_input[st.store_to_input()[k] as usize] = d.to_bits();
        }
        rims.push(by_input);
        tables.push(["r", "w", "f"].map(|b| {
            let t = read_ply_table(&out.join(format!("{b}.ply")));
            (t.names, t.rows, t.faces)
        }));
    }
    assert_ne!(
        Store::open(&dir.path().join("Hilbert.store"))
            .unwrap()
            .store_to_input()[..10],
        (0..10).collect::<Vec<u32>>()[..]
    );
    assert!(
        rims[0] == rims[1],
        "rim distances differ between store orders"
    );
    // The relaxation sums rows in store order, so values agree to rounding;
    // the flags and the faces exactly.
    let mut flagged = 0;
    for (a, b) in tables[0].iter().zip(&tables[1]) {
        assert_eq!((&a.0, &a.2), (&b.0, &b.2));
        let edge = a.0.len() - 1;
        for (ra, rb) in a.1.iter().zip(&b.1) {
            assert_eq!(ra[edge], rb[edge]);
            flagged += usize::from(ra[edge] == 1.0);
            for k in 0..edge {
                assert!((ra[k] - rb[k]).abs() <= 1e-12 * ra[k].abs().max(1.0));
            }
        }
    }
    assert!(flagged > 0);
}

#[test]
fn a_store_without_rim_file_gets_one_from_bands() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_mesh(Surface::Eggbox, |c| c.grid = 41);
    let new = import_into(dir.path(), "new", &s.mesh, Default::default());
    assert!(new.join("rim.mb").exists());
    // What a store imported by the release before rim.mb looks like.
    let old = dir.path().join("old.store");
    copy_imported_store(&new, &old);
    assert!(!old.join("rim.mb").exists());
    for st in [&new, &old] {
        decompose_store(st, 6, 2, 1024);
    }
    let specs = ["r=1-2", "f=approx"];
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    band_run(&new, &a, &specs, EndEffects::Exclude);
    band_run(&old, &b, &specs, EndEffects::Exclude);
    // The same distances as import's; bands computes the whole march, import
    // stops at its reach (128 rim edges, beyond every vertex here).
    let n = s.mesh.positions.len();
    let (imported, cached) = (
        RimFile::open(&new.join("rim.mb"), n).unwrap(),
        RimFile::open(&old.join("rim.mb"), n).unwrap(),
    );
    assert!(imported.reach.is_finite() && cached.reach == f64::INFINITY);
    assert_eq!(imported.unreachable, 0);
    assert!(
        imported
            .distances()
            .iter()
            .zip(cached.distances())
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "the cached rim distances are import's"
    );
    for f in ["r.ply", "f.ply"] {
        let (x, y) = (read_ply_table(&a.join(f)), read_ply_table(&b.join(f)));
        assert!(x.rows == y.rows, "{f}");
    }
    assert!(temporaries(&b).is_empty() && temporaries(&old).is_empty());

    // A store rim.mb cannot be written into (here: its temporary name is
    // taken by a directory, which fails as a read-only store does, even for
    // root): computed for the run only, nothing cached, nothing left over.
    let ro = dir.path().join("ro.store");
    copy_imported_store(&new, &ro);
    decompose_store(&ro, 6, 2, 1024);
    let blocker = meshbands::store::temp_name(&ro.join("rim.mb"), "tmp");
    std::fs::create_dir(&blocker).unwrap();
    let c = dir.path().join("c");
    band_run(&ro, &c, &specs, EndEffects::Exclude);
    std::fs::remove_dir(&blocker).unwrap();
    assert!(!ro.join("rim.mb").exists());
    let (x, y) = (
        read_ply_table(&a.join("r.ply")),
        read_ply_table(&c.join("r.ply")),
    );
    assert!(x.rows == y.rows);
    assert!(temporaries(&c).is_empty(), "{:?}", temporaries(&c));
}

#[test]
fn a_rim_file_that_does_not_reach_a_bands_end_effects_is_computed_whole() {
    let dir = tempfile::tempdir().unwrap();
    let (ply, rim) = flat_patch(dir.path());
    let store = dir.path().join("flat.store");
    import_with(&ply, &store, Some("t"), VertexOrder::Hilbert);
    let rim_path = store.join("rim.mb");
    // Import follows the front 128 rim edges (unit length here) far: past
    // every vertex of the patch.
    let imported = RimFile::open(&rim_path, G * G).unwrap();
    assert_eq!(imported.reach, 128.0);
    assert_eq!(imported.unreachable, 0);
    drop(imported);
    decompose_with(
        &store,
        Scheme::Gaussian {
            cutoffs: vec![5.0, 9.0],
            units: LengthUnit::Mm,
        },
        2,
    );
    // What import writes on a patch wider than its reach: distances up to
    // 3.5 units (between grid distances), the rest +inf.
    {
        let s = Store::open(&store).unwrap();
        let faces_path = store.join("faces.mb");
        let surface = rim_surface(&s, &faces_path);
        let reach = meshbands::rim::Reach::RimEdges(3.5);
        meshbands::rim::write_rim_file(&surface, dir.path(), &rim_path, reach, s.id).unwrap();
    }
    let short = RimFile::open(&rim_path, G * G).unwrap();
    assert_eq!(short.reach, 3.5);
    let beyond = rim.iter().filter(|&&d| d >= 3.5).count() as u64;
    assert_eq!(short.unreachable, beyond);
    drop(short);
    let short_bytes = std::fs::read(&rim_path).unwrap();
    let flags_of =
        |out: &Path, band: &str| read_ply_table(&out.join(format!("{band}.ply"))).col("edge");
    let want = |d: f64| -> Vec<f64> { rim.iter().map(|&r| f64::from(u8::from(r < d))).collect() };
    // A band whose end effects (2.5) lie within the reach uses the file
    // as it is.
    let a = dir.path().join("a");
    let sa = band_run(&store, &a, &["r=1"], EndEffects::Exclude);
    assert_eq!(sa.bands[0].end_effects.distance, 2.5);
    assert_eq!(flags_of(&a, "r"), want(2.5));
    assert_eq!(std::fs::read(&rim_path).unwrap(), short_bytes);
    // One reaching 4.5 gets the whole march, which replaces the file.
    let b = dir.path().join("b");
    let sb = band_run(&store, &b, &["r=1", "w=2"], EndEffects::Exclude);
    assert_eq!(sb.bands[1].end_effects.distance, 4.5);
    assert_eq!(flags_of(&b, "r"), want(2.5));
    assert_eq!(flags_of(&b, "w"), want(4.5));
    let whole = RimFile::open(&rim_path, G * G).unwrap();
    assert_eq!(whole.reach, f64::INFINITY);
    assert_eq!(whole.unreachable, 0);
    assert!(temporaries(&b).is_empty() && temporaries(&store).is_empty());
}

#[test]
fn the_cli_keeps_edge_vertices_on_request_and_refuses_a_bad_value() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_mesh(Surface::Saddle, |c| c.grid = 31);
    let store = import_into(dir.path(), "s", &s.mesh, Default::default());
    decompose_store(&store, 4, 1, 1024);
    let out = dir.path().join("o");
    let (code, table, err) = run(&[
        "bands",
        p(&store),
        "--band",
        "r=1-2",
        "--end-effects",
        "include",
        "-o",
        p(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(table.contains("kept in its parameters"), "{table}");
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(v["end_effects"], "include");
    assert_eq!(v["bands"][0]["end_effects"]["excluded_vertices"], 0);
    assert!(
        v["bands"][0]["end_effects"]["edge_vertices"]
            .as_u64()
            .unwrap()
            > 0
    );
    let (code, _, err) = run(&["bands", p(&store), "--end-effects", "some", "-o", p(&out)]);
    assert_eq!(code, 2, "{err}");
}
