//! Transmission measured, not assumed. The gaussian's 50%
//! cut-off is where it was asked for on any sampling; relax's follows the
//! local spacing; which relax steps are monotone in wavelength; the relax
//! constant; `measured_level_cutoffs`; the command.

use meshbands::cutoff::{RELAX_CUTOFF_PER_SPREAD, RELAX_CUTOFF_PER_SQRT_LEVEL};
use meshbands::export::X3pWriter;
use meshbands::progress::Silent;
use meshbands::transmission::{
    Config, Filter, Plane, REGULAR_EDGE_PER_SPACING, Report, Sweep, measure, measured_level_cutoffs,
};
use meshbands::vocab::{LengthUnit, Scheme, VertexAreas};

use crate::util::{p, run};

/// Three directions are enough here: the grid is symmetric about 45°, and
/// the Delaunay planes have no preferred direction.
const DIRECTIONS: [f64; 3] = [0.0, 30.0, 45.0];

fn measured(plane: Plane, filter: Filter, sweep: Option<(f64, f64, usize)>) -> Report {
    let mut cfg = Config::new(plane, filter);
    cfg.directions = DIRECTIONS.to_vec();
    cfg.sweep = sweep.map(|(min, max, per_octave)| Sweep {
        min,
        max,
        per_octave,
    });
    measure(&cfg, &Silent).expect("measure")
}

#[test]
fn gaussian_half_amplitude_is_within_two_percent_of_the_asked_cutoff() {
    let asked = [10.0, 16.0];
    for plane in [Plane::Regular, Plane::Irregular] {
        let r = measured(
            plane,
            Filter::Gaussian {
                cutoffs: asked.to_vec(),
            },
            Some((5.0, 32.0, 4)),
        );
        for (l, &want) in r.regions[0].levels.iter().zip(&asked) {
            for (c, d) in l.crossing_by_direction.iter().zip(DIRECTIONS) {
                let got = c.value().expect("crossing in the sweep");
                assert!(
                    (got / want - 1.0).abs() <= 0.02,
                    "{plane:?} level {} at {d}°: λc {got} h for {want} h",
                    l.level
                );
            }
        }
    }
}

/// The graded plane has spacing h for x < 0 and 2h for x > 0 (4× the
/// vertices per area on the dense side). A Gaussian is in length units, so
/// both halves must cut at the same λc; relax's levels are in hops, so its
/// cut-off doubles with the spacing, which shows this test can fail.
/// 12 h is 6 sparse spacings, below the 10 mean edge lengths (about 13.4 h
/// on this plane) where the default schedule starts; at 10 h (5 spacings)
/// the sparse half's cotangent Laplacian disperses enough (−6.4% against
/// −1.5%) to put the halves 5.1% apart.
#[test]
fn graded_plane_gaussian_cutoff_is_the_same_in_both_halves_and_relax_is_not() {
    let r = measured(
        Plane::Graded,
        Filter::Gaussian {
            cutoffs: vec![12.0],
        },
        Some((6.0, 24.0, 4)),
    );
    let [dense, sparse] = &r.regions[..] else {
        panic!("two regions")
    };
    assert_eq!((dense.spacing, sparse.spacing), (1.0, 2.0));
    let edges = sparse.mean_edge / dense.mean_edge;
    assert!((1.9..2.1).contains(&edges), "edge ratio {edges}");
    let (d, s) = (
        dense.levels[0].cutoff.expect("dense λc"),
        sparse.levels[0].cutoff.expect("sparse λc"),
    );
    assert!(
        (d / s - 1.0).abs() < 0.05,
        "gaussian λc dense {d} h, sparse {s} h"
    );

    let r = measured(
        Plane::Graded,
        Filter::Relax {
            step: 1.0,
            levels: 8,
        },
        None,
    );
    let (d, s) = (
        r.regions[0].levels[7].cutoff.expect("dense λc"),
        r.regions[1].levels[7].cutoff.expect("sparse λc"),
    );
    assert!(s / d > 1.8, "relax λc dense {d} h, sparse {s} h");
}

/// On the grid, relax is the 4-neighbour mean (the diagonals' cotangent
/// weight is 0): a sinusoid is an eigenvector of eigenvalue
/// 1 − s(1 − H), H = (cos k_x h + cos k_y h)/2. At 45° H falls from 1 to −1
/// (the checkerboard, λ = √2 h), so undamped levels pass short waves again
/// (|H|ⁿ): 0.45 per level at λ = 2^(1/8)·2h, the shortest wave fitted, after
/// 0 at 2√2 h. With s = 2/3 the eigenvalue turns negative only below
/// λ = 2.12 h at 45° (H < −1/2; the checkerboard keeps 1/3 per level), which
/// is shorter than the sweep; s = 1/2 keeps it ≥ 0 for every wave. On the
/// Delaunay planes s ≤ 2/3 shows no fall beyond three standard errors of
/// the fit in either half, s = 1 one far beyond.
#[test]
fn damped_relax_is_monotone_where_undamped_is_not() {
    let sweep = Some((2.0, 40.0, 8));
    let relax = |plane, step| measured(plane, Filter::Relax { step, levels: 8 }, sweep);
    for plane in [Plane::Regular, Plane::Irregular, Plane::Graded] {
        for step in [0.5, 2.0 / 3.0] {
            for r in &relax(plane, step).regions {
                for l in &r.levels {
                    assert!(
                        l.monotone(),
                        "{plane:?} {} s = {step}, level {}: {:?}",
                        r.name,
                        l.level,
                        l.max_drop
                    );
                }
            }
        }
        let undamped = relax(plane, 1.0);
        for r in &undamped.regions {
            let rise = r.levels[0].max_drop;
            assert!(rise.excess() > 0.1, "{plane:?} {}: {rise:?}", r.name);
        }
        if plane == Plane::Regular {
            let levels = &undamped.regions[0].levels;
            assert!(levels.iter().all(|l| !l.monotone()));
            let shortest = 2.0 * 2f64.powf(1.0 / 8.0);
            let h = (std::f64::consts::PI * std::f64::consts::SQRT_2 / shortest).cos();
            let rise = levels[0].max_drop;
            assert!((rise.fall - h.abs()).abs() < 1e-9, "{rise:?} vs {h}");
            assert_eq!((rise.wavelength, rise.direction), (shortest, 45.0));
        }
    }
}

/// `RELAX_CUTOFF_PER_SQRT_LEVEL` is what the measurement says, per mean
/// edge length, on the regular and irregular planes (32 levels, s = 1 and
/// s = 1/2).
#[test]
fn relax_cutoff_constant_is_the_measured_one() {
    for plane in [Plane::Regular, Plane::Irregular] {
        for step in [1.0, 0.5] {
            let r = measured(plane, Filter::Relax { step, levels: 32 }, None);
            let region = &r.regions[0];
            let lc = region.levels[31].cutoff.expect("λc");
            let constant = lc / region.mean_edge / (32.0 * step).sqrt();
            assert!(
                (constant / RELAX_CUTOFF_PER_SQRT_LEVEL - 1.0).abs() < 0.02,
                "{plane:?} s = {step}: {constant}"
            );
        }
    }
}

/// On a grid of 0.128 × 0.315 µm (an areal instrument's, imported from
/// X3P), `info`'s relax cut-offs, from the spread of the store's own
/// operator, are what `transmission` measures on that grid in each
/// direction (within 3%); the mean-edge estimate is more than a third too
/// long there. On this grid cotangent weights spread alike in every
/// direction (dx dy / √(dx² + dy²)); the cut-off is checked along each
/// measured direction through the tensor itself.
#[test]
fn relax_cutoffs_from_the_operators_spread_are_the_measured_ones_per_direction() {
    let dir = tempfile::tempdir().unwrap();
    let (dx, dy) = (0.128e-6, 0.315e-6);
    let (nx, ny) = (70, 40);
    let layout = meshbands::store::GridLayout {
        size: [nx, ny],
        increment: [dx, dy],
        offset: [0.0, 0.0],
    };
    let scan = dir.path().join("grid.x3p");
    let mut w = X3pWriter::create(&scan, &layout).unwrap();
    let mut next = crate::util::xorshift(7);
    for _ in 0..nx * ny {
        w.push(1e-9 * ((next() % 1000) as f64 / 1000.0 - 0.5));
    }
    w.finish().unwrap();
    let out = dir.path().join("out");
    let (code, _, err) = run(&[
        "run",
        p(&scan),
        "-o",
        p(&out),
        "--levels",
        "32",
        "--band",
        "all=1-32+approx",
        "--quiet",
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, json, err) = run(&["info", "--json", p(&out.join("store"))]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let t: Vec<Vec<f64>> = serde_json::from_value(v["operator_spread"]["tensor"].clone()).unwrap();
    let estimated: Vec<f64> =
        serde_json::from_value(v["estimated_cutoffs"][31]["along"].clone()).unwrap();
    let edge = v["manifest"]["stats"]["mean_edge_length"].as_f64().unwrap();

    let mut cfg = Config::new(
        Plane::Regular,
        Filter::Relax {
            step: 1.0,
            levels: 32,
        },
    );
    cfg.aspect = dy / dx;
    let r = measure(&cfg, &Silent).expect("measure");
    let level = &r.regions[0].levels[31];
    let by_mean_edge = RELAX_CUTOFF_PER_SQRT_LEVEL * edge * 32f64.sqrt();
    for (deg, c) in cfg.directions.iter().zip(&level.crossing_by_direction) {
        let measured = c.value().expect("crossing in the sweep") * dx;
        let (s, c) = deg.to_radians().sin_cos();
        let utmu = c * c * t[0][0] + 2.0 * c * s * t[0][1] + s * s * t[1][1];
        let along = RELAX_CUTOFF_PER_SPREAD * (32.0 * utmu).sqrt();
        assert!(
            (along / measured - 1.0).abs() < 0.03,
            "{deg}°: estimated {along:e}, measured {measured:e}"
        );
        assert!(
            by_mean_edge / measured > 1.3,
            "{deg}°: mean-edge estimate {by_mean_edge:e}, measured {measured:e}"
        );
        for e in &estimated {
            assert!(
                (e / measured - 1.0).abs() < 0.03,
                "{deg}°: {e:e} vs {measured:e}"
            );
        }
    }
    let (code, text, _) = run(&["info", p(&out.join("store"))]);
    assert_eq!(code, 0);
    assert!(
        text.contains("operator spread  one pass spreads a value by σ = ")
            && text.contains("in every direction")
            && text.contains(" um "),
        "{text}"
    );
}

#[test]
fn measured_level_cutoffs_scale_with_the_edge_length() {
    let edge = 0.004;
    let relax =
        measured_level_cutoffs(&Scheme::Relax { step: 1.0 }, edge, 80, VertexAreas::Mixed).unwrap();
    assert_eq!(relax.len(), 80);
    assert!(relax.windows(2).all(|w| w[1] > w[0]), "{relax:?}");
    // Level 32 on the grid: 21.40 spacings (the 4-neighbour mean, exactly).
    let h = edge / REGULAR_EDGE_PER_SPACING;
    assert!(
        (relax[31] / h / 21.40 - 1.0).abs() < 0.002,
        "{}",
        relax[31] / h
    );
    // Past 64 measured levels: √level.
    assert!((relax[79] / relax[63] - (80.0f64 / 64.0).sqrt()).abs() < 1e-12);

    // 10 and 400 edge lengths; the second is measured at 32.
    let asked = vec![10.0 * edge, 400.0 * edge];
    let g = measured_level_cutoffs(
        &Scheme::Gaussian {
            cutoffs: asked.clone(),
            units: LengthUnit::Mm,
        },
        edge,
        2,
        VertexAreas::Mixed,
    )
    .unwrap();
    for (got, want) in g.iter().zip(&asked) {
        assert!((got / want - 1.0).abs() < 0.02, "{got} for {want}");
    }
    assert!(g[0] / asked[0] < g[1] / asked[1], "errors shrink: {g:?}");
    assert!(
        measured_level_cutoffs(&Scheme::Relax { step: 1.0 }, -1.0, 3, VertexAreas::Mixed).is_err()
    );
}

#[test]
fn transmission_command_writes_table_csv_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t");
    let (code, stdout, stderr) = run(&["-q", "transmission", "--levels", "3", "-o", p(&out)]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("relax (step 1, 3 levels) on the regular plane"));
    let rows = stdout.lines().filter(|l| {
        let mut w = l.split_whitespace();
        w.next().is_some_and(|n| n.parse::<u32>().is_ok()) && w.next() == Some("-")
    });
    assert_eq!(rows.count(), 3, "{stdout}");
    let csv = std::fs::read_to_string(out.join("transmission.csv")).unwrap();
    assert!(csv.starts_with("plane,scheme,step,region,level,"));
    assert!(csv.lines().count() > 3 * 5 * 10);
    let svg = std::fs::read_to_string(out.join("transmission.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    let png = std::fs::read(out.join("transmission.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000);

    for (args, what) in [
        (&["transmission", "--step", "0"][..], "--step"),
        (&["transmission", "--cutoffs", "10"][..], "--cutoffs"),
        (
            &["transmission", "--scheme", "gaussian", "--cutoffs", "20,10"][..],
            "--cutoffs",
        ),
    ] {
        let (code, _, stderr) = run(&[args, &["-o", p(&out)]].concat());
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(stderr.contains(what), "{args:?}: {stderr}");
    }
}
