//! The boundary study (docs/boundaries.md): for each `--boundary`
//! policy and each scheme, how far the form `M_L` is distorted near the rim
//! of open patches, against the interior, by distance from the rim.
//!
//! - Synthetic saddle (`synth`, paper defaults): the form's error against
//!   the true form, split into its component along the true normal and the
//!   tangential rest.
//! - Open real scans (../shared/realdata, or $MESHBANDS_REALDATA): no truth,
//!   so the form's displacement from the input, along the input's vertex
//!   normal and tangential. In the interior the normal part is the texture
//!   the form leaves out; near the rim a good policy stays at that level,
//!   and tangential displacement is distortion everywhere.
//!
//! Distances are the store's rim distances (`rim.mb`) in units of the form's
//! end-effect distance D (half the 50% cut-off of the last level); each
//! cell is an area-weighted RMS. Run through `scripts/boundary-study`.

use std::path::{Path, PathBuf};

use meshbands::cutoff;
use meshbands::geometry;
use meshbands::import::{ImportConfig, import, import_mesh};
use meshbands::progress::Silent;
use meshbands::relax::{DecomposeConfig, decompose};
use meshbands::store::{RimFile, Store, ValuesFile};
use meshbands::synth::{self, Surface, SynthConfig};
use meshbands::vocab::{BoundaryPolicy, LengthUnit, Scheme};

/// Bin edges in units of D: rim (0), then (0, ½), [½, 1), [1, 2), [2, ∞).
const BINS: [&str; 5] = ["rim", "<D/2", "D/2-D", "D-2D", ">=2D"];

fn bin_of(d: f64, big_d: f64) -> Option<usize> {
    if !d.is_finite() {
        return None;
    }
    let r = d / big_d;
    Some(if d == 0.0 {
        0
    } else if r < 0.5 {
        1
    } else if r < 1.0 {
        2
    } else if r < 2.0 {
        3
    } else {
        4
    })
}

#[derive(Default, Clone, Copy)]
struct Acc {
    area: f64,
    normal: f64,
    tangential: f64,
    count: u64,
}

impl Acc {
    fn rms(&self) -> (f64, f64) {
        if self.area > 0.0 {
            (
                (self.normal / self.area).sqrt(),
                (self.tangential / self.area).sqrt(),
            )
        } else {
            (f64::NAN, f64::NAN)
        }
    }
}

struct Case {
    name: String,
    /// The mesh file (real scans) or the synthetic surface.
    source: Source,
}

enum Source {
    File(PathBuf),
    Saddle(Box<synth::Synth>),
}

struct Row {
    case: String,
    scheme: String,
    policy: &'static str,
    d_over_h: f64,
    h: f64,
    bins: [Acc; 5],
}

fn policy_name(p: BoundaryPolicy) -> &'static str {
    match p {
        BoundaryPolicy::Free => "free",
        BoundaryPolicy::Fixed => "fixed",
        BoundaryPolicy::Rim => "rim",
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut work = std::env::temp_dir().join(format!("boundary-study-{}", std::process::id()));
    let mut keep = false;
    let mut grid = 121usize;
    let mut threads = 2usize;
    let mut data = std::env::var_os("MESHBANDS_REALDATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata"));
    while let Some(a) = args.next() {
        let mut value = |what: &str| args.next().unwrap_or_else(|| panic!("{a} needs {what}"));
        match a.as_str() {
            "--work" => work = PathBuf::from(value("a directory")),
            "--keep" => keep = true,
            "--grid" => grid = value("a grid side").parse().expect("--grid: a number"),
            "--threads" => threads = value("a count").parse().expect("--threads: a number"),
            "--realdata" => data = PathBuf::from(value("a directory")),
            "-h" | "--help" => {
                println!(
                    "boundary-study [--work DIR] [--keep] [--grid G] [--threads T] [--realdata DIR]"
                );
                return;
            }
            other => panic!("unknown argument {other}"),
        }
    }
    std::fs::create_dir_all(&work).expect("work directory");

    let mut cases = vec![Case {
        name: format!("saddle {grid}x{grid}"),
        source: Source::Saddle(Box::new(synth::generate(&SynthConfig {
            grid,
            ..SynthConfig::new(Surface::Saddle)
        }))),
    }];
    for f in [
        "bun000_rangemesh.ply",
        "bun_zipper.ply",
        "sample-land_mesh.ply",
    ] {
        let p = data.join(f);
        if p.exists() {
            cases.push(Case {
                name: f.to_string(),
                source: Source::File(p),
            });
        } else {
            eprintln!("boundary-study: {} missing; left out", p.display());
        }
    }

    let mut rows = Vec::new();
    for case in &cases {
        for policy in [
            BoundaryPolicy::Free,
            BoundaryPolicy::Fixed,
            BoundaryPolicy::Rim,
        ] {
            for gaussian in [false, true] {
                // decompose refuses gaussian on rim stores (no length scale
                // for the rim's 1-D rows).
                if gaussian && policy == BoundaryPolicy::Rim {
                    continue;
                }
                let t0 = std::time::Instant::now();
                let row = measure(case, policy, gaussian, threads, &work);
                eprintln!(
                    "boundary-study: {} {} {} in {:.1} s",
                    row.case,
                    row.scheme,
                    row.policy,
                    t0.elapsed().as_secs_f64()
                );
                rows.push(row);
            }
        }
    }
    print_table(&rows);
    if !keep {
        let _ = std::fs::remove_dir_all(&work);
    }
}

fn measure(
    case: &Case,
    policy: BoundaryPolicy,
    gaussian: bool,
    threads: usize,
    work: &Path,
) -> Row {
    let tag = format!(
        "{}-{}-{}",
        case.name.replace([' ', '.'], "_"),
        policy_name(policy),
        if gaussian { "gauss" } else { "relax" }
    );
    let store_path = work.join(format!("{tag}.store"));
    let cfg = ImportConfig {
        boundary: policy,
        force: true,
        ..Default::default()
    };
    match &case.source {
        Source::File(p) => {
            import(p, &store_path, &cfg, &Silent).expect("import");
        }
        Source::Saddle(s) => {
            import_mesh(
                &s.mesh,
                Path::new("saddle"),
                "synth",
                0,
                &store_path,
                &cfg,
                &Silent,
            )
            .expect("import");
        }
    }
    let h = Store::open(&store_path)
        .expect("store")
        .manifest
        .stats
        .mean_edge_length;
    // Gaussian: five levels a half-octave apart, the last at the cut-off the
    // relax scheme's 32 levels are estimated to reach.
    let relax_cutoff = cutoff::RELAX_CUTOFF_PER_SQRT_LEVEL * h * 32f64.sqrt();
    let (scheme, levels) = if gaussian {
        let cutoffs: Vec<f64> = (0..5)
            .map(|k| relax_cutoff * 2f64.powf(-0.5 * (4 - k) as f64))
            .collect();
        (
            Scheme::Gaussian {
                cutoffs,
                units: LengthUnit::Mm,
            },
            5,
        )
    } else {
        (Scheme::Relax { step: 1.0 }, 32)
    };
    let dcfg = DecomposeConfig {
        levels,
        threads: Some(threads),
        scheme: scheme.clone(),
        ..Default::default()
    };
    decompose(&store_path, &dcfg, &Silent).expect("decompose");

    let store = Store::open(&store_path).expect("store");
    let n = store.vertex_count();
    let decomp = store.decomposition().expect("decomp.mb");
    let big_d = cutoff::end_effect_distance(&decomp, &store.manifest.stats, levels);
    let rim = RimFile::open(&store.paths.rim(), n).expect("an open surface has rim.mb");
    let dist = rim.distances();
    let approx = ValuesFile::open(&store.paths.approx()).expect("approx.mb");
    let form = approx.values();
    let input = store.positions();
    let area = store.vertex_area();
    let s2i = store.store_to_input();
    // Reference surface and the normal the distortion is split along.
    let (reference, normals): (Vec<[f64; 3]>, Vec<[f64; 3]>) = match &case.source {
        Source::Saddle(s) => {
            let o = store.manifest.origin;
            (0..n)
                .map(|i| {
                    let k = s2i[i] as usize;
                    (std::array::from_fn(|c| s.form[k][c] - o[c]), s.normals[k])
                })
                .unzip()
        }
        Source::File(_) => {
            let mut g = vec![0.0; 4 * n];
            geometry::vertex_normals_and_areas(&store, input, &mut g);
            (0..n)
                .map(|i| {
                    (
                        [input[3 * i], input[3 * i + 1], input[3 * i + 2]],
                        [g[4 * i], g[4 * i + 1], g[4 * i + 2]],
                    )
                })
                .unzip()
        }
    };
    let mut bins = [Acc::default(); 5];
    for i in 0..n {
        let Some(b) = bin_of(dist[i], big_d) else {
            continue;
        };
        let e: [f64; 3] = std::array::from_fn(|c| form[3 * i + c] - reference[i][c]);
        let nrm = normals[i];
        let en = e[0] * nrm[0] + e[1] * nrm[1] + e[2] * nrm[2];
        let e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
        let a = area[i];
        bins[b].area += a;
        bins[b].normal += a * en * en;
        bins[b].tangential += a * (e2 - en * en).max(0.0);
        bins[b].count += 1;
    }
    drop(store);
    let _ = std::fs::remove_dir_all(&store_path);
    Row {
        case: case.name.clone(),
        scheme: if gaussian {
            format!("gaussian 5 (last λc {:.1} h)", relax_cutoff / h)
        } else {
            "relax 32".into()
        },
        policy: policy_name(policy),
        d_over_h: big_d / h,
        h,
        bins,
    }
}

fn print_table(rows: &[Row]) {
    println!(
        "Area-weighted RMS of the form's error (saddle: against the true form; scans: its displacement"
    );
    println!(
        "from the input), along the normal and tangential, in mean edge lengths h, by distance from the rim"
    );
    println!("in units of the form's end-effect distance D.");
    println!();
    let mut head = String::from("| mesh | scheme | boundary | D/h |");
    for b in BINS {
        head.push_str(&format!(" normal {b} |"));
    }
    for b in BINS {
        head.push_str(&format!(" tang. {b} |"));
    }
    println!("{head}");
    println!("|{}", "---|".repeat(4 + 2 * BINS.len()));
    for r in rows {
        let mut line = format!(
            "| {} | {} | {} | {:.2} |",
            r.case, r.scheme, r.policy, r.d_over_h
        );
        let cells: Vec<(f64, f64)> = r.bins.iter().map(|b| b.rms()).collect();
        for c in &cells {
            line.push_str(&format!(" {:.3} |", c.0 / r.h));
        }
        for c in &cells {
            line.push_str(&format!(" {:.3} |", c.1 / r.h));
        }
        println!("{line}");
    }
}
