//! Real scanned meshes (../shared/realdata, or $MESHBANDS_REALDATA): what
//! import finds, and perfect reconstruction through the whole pipeline.
//! The project refers to these files and does not carry them; where they are
//! absent the test says so and checks nothing.

use std::path::PathBuf;

use meshbands::bands::{BandsConfig, bands};
use meshbands::import::{ImportConfig, import};
use meshbands::progress::Silent;
use meshbands::store::{RimFile, Store};

use crate::util::*;

fn realdata_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MESHBANDS_REALDATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata"));
    if dir.join("bun_zipper.ply").exists() {
        Some(dir)
    } else {
        eprintln!(
            "realdata: no meshes at {} (set MESHBANDS_REALDATA); not checked",
            dir.display()
        );
        None
    }
}

#[test]
fn real_scans_import_with_the_documented_counts_and_reconstruct() {
    let Some(data) = realdata_dir() else { return };
    // file, vertices, faces, boundary loops, isolated vertices (realdata/README.md)
    let cases = [
        ("bun_zipper.ply", 35947, 69451, 5, 1113),
        ("bun000_rangemesh.ply", 40140, 78336, 36, 0),
        ("nefertiti.obj", 49971, 99938, 0, 0),
        ("cgal_bunny00.off", 37706, 75408, 0, 0),
        ("sample-land_mesh.ply", 209716, 409373, 406, 232),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (file, v, f, loops, isolated) in cases {
        let store = dir.path().join(format!("{file}.store"));
        import(&data.join(file), &store, &ImportConfig::default(), &Silent)
            .unwrap_or_else(|e| panic!("{e}"));
        let s = Store::open(&store).unwrap();
        let m = &s.manifest;
        assert_eq!((m.vertex_count, m.face_count), (v, f), "{file}");
        assert_eq!(
            (m.stats.boundary_loops, m.stats.isolated_vertices),
            (loops, isolated),
            "{file}"
        );
        // Open scans carry their rim distances, with import's rim, up to
        // import's reach: the same bits as the whole march below it, +inf
        // beyond it and on pieces without a rim.
        match RimFile::open(&s.paths.rim(), v as usize) {
            Ok(rim) => {
                assert!(loops > 0, "{file}: rim.mb for a closed surface");
                assert_eq!(rim.rim_vertices, m.stats.boundary_vertices, "{file}");
                assert!(rim.reach.is_finite() && rim.reach > 0.0, "{file}");
                let faces_path = s.paths.faces();
                let surface = rim_surface(&s, &faces_path);
                let mut whole = vec![0.0; v as usize];
                let all = meshbands::rim::rim_distance(
                    &surface,
                    dir.path(),
                    &mut whole,
                    meshbands::rim::Reach::Whole,
                )
                .unwrap();
                assert_eq!(all.unreachable, isolated, "{file}: pieces without a rim");
                let mut beyond = 0;
                for (w, d) in whole.iter().zip(rim.distances()) {
                    if *w < rim.reach {
                        assert_eq!(w.to_bits(), d.to_bits(), "{file}");
                    } else {
                        assert_eq!(*d, f64::INFINITY, "{file}");
                        beyond += 1;
                    }
                }
                assert_eq!(rim.unreachable, beyond, "{file}");
                eprintln!(
                    "{file}: rim distances up to {:.3e} ({:.1}% of the vertices beyond)",
                    rim.reach,
                    100.0 * (beyond - isolated) as f64 / v as f64
                );
            }
            Err(e) => assert_eq!(loops, 0, "{file}: {e}"),
        }
        decompose_store(&store, 8, 2, 8192);
        let out = dir.path().join(format!("{file}.out"));
        let cfg = BandsConfig {
            bands: vec!["all=1-8+approx".into(), "r=1-2".into()],
            threads: Some(2),
            ..Default::default()
        };
        let summary = bands(&store, &out, &cfg, &Silent).unwrap();
        let p = summary.bands[1].parameters.expect("roughness parameters");
        assert!(p.sq.is_finite() && p.sq > 0.0, "{file}: {p:?}");
        let got = read_ply_table(&out.join("all.ply")).vec3("x", "y", "z");
        let input = meshbands::import::read_mesh(&data.join(file), &Default::default()).unwrap();
        let diag = m.stats.bbox_diagonal();
        let worst = got
            .iter()
            .zip(&input.positions)
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-12 * diag,
            "{file}: reconstruction error {worst:e}, diagonal {diag:e}"
        );
    }
}
