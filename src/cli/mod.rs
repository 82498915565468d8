//! Command line: clap types become the library's typed configs here and go no
//! further; progress bars and log lines live here too.

mod args;
mod table;
mod ui;

pub use args::*;
pub use table::OutputClosed;
use table::{band_table, print_out};
pub use ui::{Interrupted, Ui};
use ui::{catch_signals, interrupted_import};

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};

use meshbands::bands::{self, BandsConfig, Summary};
use meshbands::cutoff;
use meshbands::import;
use meshbands::relax::{self, DEFAULT_CHUNK_ROWS, DecomposeConfig};
use meshbands::synth;
use meshbands::vocab::Scheme;

/// A usage error found after parsing (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

pub fn run(cli: Cli) -> Result<()> {
    let ui = Ui::new(cli.quiet);
    // The commands that write stores and bands stop at a safe point on
    // SIGINT/SIGTERM; the others are quick or write one file at the end,
    // and keep the default (the next run removes their temporaries).
    if matches!(
        cli.command,
        Command::Run(_) | Command::Import(_) | Command::Decompose(_) | Command::Bands(_)
    ) {
        catch_signals().context("cannot install the SIGINT/SIGTERM handlers")?;
    }
    let quiet = cli.quiet;
    let done = dispatch(cli.command, quiet, &ui);
    // A bar left on screen would run into the error line.
    ui.finish();
    done
}

fn dispatch(command: Command, quiet: bool, ui: &Ui) -> Result<()> {
    match command {
        Command::Import(a) => {
            let m = import::import(&a.mesh, &a.out, &a.import.config(a.force), ui)
                .map_err(interrupted_import)?;
            ui.finish();
            ui.line(&format!(
                "imported {} vertices, {} faces into {}",
                m.vertex_count,
                m.face_count,
                a.out.display()
            ));
        }
        Command::Decompose(a) if !a.add_cutoffs.is_empty() => add_cutoffs(&a, ui)?,
        Command::Decompose(a) => {
            decompose(
                &a.store,
                a.levels,
                a.threads,
                a.chunk_rows,
                a.tolerance,
                &a.scheme,
                ui,
            )?;
        }
        Command::Bands(a) => {
            let s = run_bands(
                &a.store,
                &a.out,
                &a.bands,
                a.threads,
                a.end_effects.policy(),
                ui,
            )?;
            if !quiet {
                print_out(&band_table(&s)?)?;
            }
        }
        Command::Info(a) => {
            let info = meshbands::info::info(&a.store, a.measure)?;
            if a.json {
                print_out(&(serde_json::to_string_pretty(&info)? + "\n"))?;
            } else {
                print_out(&info.text())?;
            }
        }
        Command::Verify(a) => {
            let report = meshbands::verify::verify(&a.store)?;
            if a.json {
                print_out(&(serde_json::to_string_pretty(&report)? + "\n"))?;
            } else if !quiet {
                print_out(&report.text())?;
            }
            let damaged: Vec<&str> = report.damaged().map(|f| f.file.as_str()).collect();
            if !damaged.is_empty() {
                anyhow::bail!(
                    "{}: {} damaged file{}: {}",
                    a.store.display(),
                    damaged.len(),
                    if damaged.len() == 1 { "" } else { "s" },
                    damaged.join(", ")
                );
            }
        }
        Command::Synth(a) => {
            let mut cfg = synth::SynthConfig::new(match a.surface {
                SurfaceArg::Saddle => synth::Surface::Saddle,
                SurfaceArg::Sphere => synth::Surface::Sphere,
                SurfaceArg::Eggbox => synth::Surface::Eggbox,
                SurfaceArg::Plane => synth::Surface::Plane,
                SurfaceArg::Cylinder => synth::Surface::Cylinder,
            });
            if let Some(v) = a.seed {
                cfg.seed = v;
            }
            if let Some(v) = a.grid {
                cfg.grid = v;
            }
            if let Some(v) = a.segments {
                cfg.segments = v;
            }
            if let Some(v) = a.rings {
                cfg.rings = v;
            }
            if let Some(v) = a.rough_sigma {
                cfg.rough_sigma = v;
            }
            if let Some(v) = a.wave_amplitude {
                cfg.wave_amplitude = v;
            }
            if let Some(v) = a.wave_length {
                cfg.wave_length = v;
            }
            cfg.irregular = a.irregular;
            cfg.validate().map_err(|e| UsageError(e.to_string()))?;
            remove_leftovers_of(&[&a.out], ui);
            let s = synth::generate(&cfg);
            if a.positions_only {
                synth::write_positions_only(&s, &a.out)?;
            } else {
                synth::write(&s, &a.out)?;
            }
            ui.line(&format!(
                "wrote {} ({} vertices, {} faces)",
                a.out.display(),
                s.mesh.positions.len(),
                s.mesh.faces.len()
            ));
        }
        Command::Transmission(a) => transmission(&a, ui)?,
        Command::Run(a) => {
            let store = a.out.join("store");
            check_run(&a, &store, false)?;
            std::fs::create_dir_all(&a.out)
                .with_context(|| format!("{}: cannot create", a.out.display()))?;
            let cfg = a.import.config(true);
            match &a.mesh {
                Some(mesh) => {
                    import::import(mesh, &store, &cfg, ui).map_err(interrupted_import)?;
                }
                None => {
                    ui.line(
                        "no mesh given: using the built-in textured saddle (paper section 6.1)",
                    );
                    let s = synth::builtin();
                    import::import_mesh(
                        &s.mesh,
                        Path::new("<built-in saddle>"),
                        "synth",
                        0,
                        &store,
                        &cfg,
                        ui,
                    )
                    .map_err(interrupted_import)?;
                }
            }
            ui.finish();
            check_run(&a, &store, true)?;
            decompose(
                &store,
                a.levels,
                a.threads,
                DEFAULT_CHUNK_ROWS,
                a.tolerance,
                &a.scheme,
                ui,
            )?;
            let s = run_bands(
                &store,
                &a.out,
                &a.bands,
                a.threads,
                a.end_effects.policy(),
                ui,
            )?;
            print_out(&band_table(&s)?)?;
            ui.line(&format!("bands and summary.json in {}", a.out.display()));
        }
    }
    Ok(())
}

/// The scheme and level count the options ask for on this store; with no
/// scheme option on a store already decomposed, the recorded scheme (all of
/// gaussian's levels), so a resume or a no-op needs no flags again.
fn scheme_for(store: &Path, levels: Option<u32>, opts: &SchemeOpts) -> Result<(Scheme, u32)> {
    let unasked = opts.scheme.is_none()
        && opts.step.is_none()
        && opts.cutoffs.is_empty()
        && opts.units.is_none();
    if unasked
        && meshbands::store::StorePaths::new(store)
            .decomposition()
            .exists()
    {
        let recorded = meshbands::store::Store::open(store)?
            .decomposition()?
            .scheme;
        let n = match &recorded {
            Scheme::Gaussian { cutoffs, .. } => levels.unwrap_or(cutoffs.len() as u32),
            Scheme::Relax { .. } => levels.unwrap_or(32),
        };
        return Ok((recorded, n));
    }
    Ok(planned_scheme(levels, opts, Some(store))?
        .expect("with a store the default schedule is known"))
}

/// The scheme and level count the options ask for; `None` for gaussian's
/// default schedule when there is no `store` yet to measure it on.
fn planned_scheme(
    levels: Option<u32>,
    opts: &SchemeOpts,
    store: Option<&Path>,
) -> Result<Option<(Scheme, u32)>> {
    let step = opts.step.unwrap_or(1.0);
    if !(step > 0.0 && step <= 1.0) {
        return Err(UsageError(format!("--step must be in (0, 1], got {step}")).into());
    }
    match opts.scheme.unwrap_or(SchemeArg::Relax) {
        SchemeArg::Relax => {
            if !opts.cutoffs.is_empty() {
                return Err(UsageError("--cutoffs needs --scheme gaussian".into()).into());
            }
            Ok(Some((Scheme::Relax { step }, levels.unwrap_or(32))))
        }
        SchemeArg::Gaussian => {
            if step != 1.0 {
                return Err(UsageError("--step applies to --scheme relax only".into()).into());
            }
            let units = opts.units.unwrap_or_default();
            let cutoffs: Vec<f64> = if opts.cutoffs.is_empty() {
                let Some(store) = store else {
                    return Ok(None);
                };
                let m = meshbands::store::read_manifest(&store.join("manifest.mb"))?;
                let c = cutoff::default_cutoffs(&m.stats, units);
                if c.is_empty() {
                    return Err(UsageError(format!(
                        "{}: no ISO cut-off fits between {} edge lengths ({:.4} mm) and the mesh size ({:.4} mm) with --units {}; give --cutoffs",
                        store.display(),
                        cutoff::MIN_CUTOFF_EDGES,
                        cutoff::to_mm(cutoff::MIN_CUTOFF_EDGES * m.stats.mean_edge_length, units),
                        cutoff::to_mm(m.stats.bbox_diagonal(), units),
                        units.symbol()
                    ))
                    .into());
                }
                c
            } else {
                if !opts.cutoffs.iter().all(|c| c.is_finite() && *c > 0.0)
                    || opts.cutoffs.windows(2).any(|w| w[1] <= w[0])
                {
                    return Err(UsageError(format!(
                        "--cutoffs must be positive and increasing, got {:?}",
                        opts.cutoffs
                    ))
                    .into());
                }
                opts.cutoffs
                    .iter()
                    .map(|&mm| cutoff::from_mm(mm, units))
                    .collect()
            };
            let n = cutoffs.len() as u32;
            if let Some(l) = levels
                && l != n
            {
                return Err(UsageError(format!(
                    "--levels {l} but {n} cut-offs: gaussian has one level per cut-off"
                ))
                .into());
            }
            Ok(Some((Scheme::Gaussian { cutoffs, units }, n)))
        }
    }
}

/// The options of `decompose` that need no store.
fn check_decompose_opts(
    levels: Option<u32>,
    tolerance: Option<f64>,
    chunk_rows: usize,
) -> Result<()> {
    if let Some(t) = tolerance
        && !(t.is_finite() && t > 0.0)
    {
        return Err(UsageError(format!("--tolerance must be a positive number, got {t}")).into());
    }
    if levels == Some(0) {
        return Err(UsageError("--levels must be at least 1".into()).into());
    }
    if chunk_rows == 0 {
        return Err(UsageError("--chunk-rows must be at least 1".into()).into());
    }
    Ok(())
}

/// Refuses what `decompose` or `bands` would refuse later in `run`, so a
/// bad option costs no import. Gaussian's default schedule depends on the
/// mesh: before import (`imported` false) its limits are checked against
/// the ISO series it is drawn from, once imported against the schedule.
fn check_run(a: &RunArgs, store: &Path, imported: bool) -> Result<()> {
    check_decompose_opts(a.levels, a.tolerance, DEFAULT_CHUNK_ROWS)?;
    use bands::SpecError;
    let planned = planned_scheme(a.levels, &a.scheme, imported.then_some(store))?;
    if a.scheme.scheme == Some(SchemeArg::Gaussian)
        && matches!(a.import.boundary, Some(BoundaryArg::Rim))
    {
        return Err(UsageError(
            "--scheme gaussian has no length scale for --boundary rim rows; use --boundary fixed or free".into(),
        )
        .into());
    }
    // Wavelength limits that are not cut-offs are added to the schedule by
    // the bands step, so they are checked as they will be then.
    let Some((scheme, n)) = planned else {
        let iso = bands::Schedule {
            cutoffs_mm: cutoff::ISO_SERIES_MM.to_vec(),
        };
        let most = cutoff::ISO_SERIES_MM.len() as u32;
        return match bands::resolve_bands_adding(&a.bands, most, Some(&iso)) {
            Ok(_) => Ok(()),
            Err(SpecError::NotDecomposed { arg, level, have, .. }) => Err(UsageError(format!(
                "band `{arg}`: level {level}, but the default gaussian schedule has at most {have} levels"
            ))
            .into()),
            Err(e) => Err(spec_error(store, e)),
        };
    };
    bands::resolve_bands_adding(&a.bands, n, bands::Schedule::of(&scheme, n).as_ref())
        .map_err(|e| spec_error(store, e))?;
    Ok(())
}

fn decompose(
    store: &Path,
    levels: Option<u32>,
    threads: Option<usize>,
    chunk_rows: usize,
    tolerance: Option<f64>,
    scheme: &SchemeOpts,
    ui: &Ui,
) -> Result<()> {
    let (scheme, levels) = scheme_for(store, levels, scheme)?;
    check_decompose_opts(Some(levels), tolerance, chunk_rows)?;
    let cfg = DecomposeConfig {
        levels,
        threads,
        chunk_rows,
        scheme,
        tolerance,
    };
    let t0 = Instant::now();
    let r = relax::decompose(store, &cfg, ui).map_err(decompose_error)?;
    report_decompose(store, &r, t0, ui);
    Ok(())
}

/// `decompose STORE --add-cutoffs`: the store's recorded scheme and
/// tolerance, with the cut-offs added.
fn add_cutoffs(a: &DecomposeArgs, ui: &Ui) -> Result<()> {
    let s = &a.scheme;
    if a.levels.is_some()
        || a.tolerance.is_some()
        || s.scheme.is_some()
        || s.step.is_some()
        || !s.cutoffs.is_empty()
        || s.units.is_some()
    {
        return Err(UsageError(
            "--add-cutoffs adds to the schedule the store records; give it without --levels, --tolerance, --scheme, --step, --cutoffs and --units".into(),
        )
        .into());
    }
    check_decompose_opts(None, None, a.chunk_rows)?;
    let t0 = Instant::now();
    let r = relax::add_cutoffs(&a.store, &a.add_cutoffs, a.threads, ui).map_err(decompose_error)?;
    report_decompose(&a.store, &r, t0, ui);
    Ok(())
}

/// A decompose's interruption as the line of what is kept.
fn decompose_error(e: relax::DecomposeError) -> anyhow::Error {
    match e {
        relax::DecomposeError::Interrupted { path, levels } => {
            let kept = match levels {
                0 => "no level was finished".to_string(),
                1 => "level 1 is kept".to_string(),
                k => format!("levels 1-{k} are kept"),
            };
            anyhow::Error::new(Interrupted {
                kept: format!(
                    "{kept} in {}; run decompose again to resume",
                    path.display()
                ),
            })
        }
        relax::DecomposeError::RebandInterrupted { path, cutoff_mm } => {
            anyhow::Error::new(Interrupted {
                kept: format!(
                    "cut-off {cutoff_mm} mm was not added to {}, whose levels are as they were before it; run the command again to add it",
                    path.display()
                ),
            })
        }
        other => other.into(),
    }
}

/// The lines that sum up a decompose.
fn report_decompose(store: &Path, r: &relax::DecomposeReport, t0: Instant, ui: &Ui) {
    ui.finish();
    let vl = r.computed.len() as f64 * r.vertices as f64;
    let bytes: u64 = r.computed.iter().map(|c| c.2).sum();
    let secs = t0.elapsed().as_secs_f64();
    if !r.inserted.is_empty() {
        ui.line(&format!(
            "{}: {} cut-off{} inserted, {} levels now",
            store.display(),
            r.inserted.len(),
            if r.inserted.len() == 1 { "" } else { "s" },
            r.levels
        ));
    }
    if r.computed.is_empty() && r.inserted.is_empty() {
        ui.line(&format!(
            "{}: already decomposed to {} levels; nothing to do",
            store.display(),
            r.levels
        ));
    } else if !r.computed.is_empty() {
        ui.line(&format!(
            "decomposed {} to {} levels ({} computed{}) in {:.2} s: {:.1} M vertex-levels/s, {:.2} bytes per vertex per level",
            store.display(),
            r.levels,
            r.computed.len(),
            if r.replayed > 0 { format!(", {} replayed after an interrupted run", r.replayed) } else { String::new() },
            secs,
            vl / secs / 1e6,
            bytes as f64 / vl.max(1.0)
        ));
        if r.passes != r.computed.len() as u64 {
            ui.line(&format!(
                "{} passes over the operator: {:.1} M vertex-passes/s",
                r.passes,
                r.passes as f64 * r.vertices as f64 / secs / 1e6
            ));
        }
    }
}

fn transmission(a: &TransmissionArgs, ui: &Ui) -> Result<()> {
    use meshbands::transmission::{self as tr, Filter, Plane, TransmissionError};
    let filter = match a.scheme {
        SchemeArg::Relax if !a.cutoffs.is_empty() => {
            return Err(UsageError("--cutoffs needs --scheme gaussian".into()).into());
        }
        SchemeArg::Relax => Filter::Relax {
            step: a.step,
            levels: a.levels.unwrap_or(32),
        },
        SchemeArg::Gaussian if a.step != 1.0 || a.levels.is_some() => {
            return Err(UsageError(
                "--step and --levels apply to --scheme relax (gaussian has one level per cut-off)"
                    .into(),
            )
            .into());
        }
        SchemeArg::Gaussian if a.cutoffs.is_empty() => Filter::Gaussian {
            cutoffs: vec![10.0, 20.0],
        },
        SchemeArg::Gaussian => Filter::Gaussian {
            cutoffs: a.cutoffs.clone(),
        },
    };
    let plane = match a.mesh {
        PlaneArg::Regular => Plane::Regular,
        PlaneArg::Irregular => Plane::Irregular,
        PlaneArg::Graded => Plane::Graded,
    };
    let mut cfg = tr::Config::new(plane, filter);
    cfg.seed = a.seed;
    remove_leftovers_of(
        &[
            &a.out.join("transmission.csv"),
            &a.out.join("transmission.svg"),
        ],
        ui,
    );
    let report = tr::measure(&cfg, ui).map_err(|e| match e {
        TransmissionError::Invalid { .. } => anyhow::Error::new(UsageError(e.to_string())),
        other => other.into(),
    })?;
    ui.finish();
    // Written before the table is printed, which a closed stdout ends.
    let (csv, svg) = report.write(&a.out)?;
    // The table is the result (like `info`'s), so --quiet keeps it.
    print_out(&report.table())?;
    ui.line(&format!("wrote {} and {}", csv.display(), svg.display()));
    Ok(())
}

/// Removes the temporaries that a killed run writing `targets` left beside
/// them (`.NAME.tmp-PID`, see `meshbands::stale`).
fn remove_leftovers_of(targets: &[&Path], ui: &Ui) {
    for target in targets {
        let (Some(name), dir) = (target.file_name(), target.parent()) else {
            continue;
        };
        let dir = dir
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let removed = meshbands::stale::remove_stale(dir, |n| n == name);
        if !removed.is_empty() {
            ui.line(&format!(
                "removed {} of temporaries of {} left by a killed run",
                meshbands::stale::describe(&removed),
                target.display()
            ));
        }
    }
}

fn run_bands(
    store: &Path,
    out: &Path,
    specs: &[String],
    threads: Option<usize>,
    end_effects: bands::EndEffects,
    ui: &Ui,
) -> Result<Summary> {
    let cfg = BandsConfig {
        bands: specs.to_vec(),
        threads,
        end_effects,
    };
    let s = bands::bands(store, out, &cfg, ui).map_err(|e| match e {
        bands::BandsError::Spec(s) => spec_error(store, s),
        bands::BandsError::Interrupted { out } => anyhow::Error::new(Interrupted {
            kept: format!(
                "no band file was written to {}; run bands again",
                out.display()
            ),
        }),
        other => other.into(),
    })?;
    ui.finish();
    if !s.unused_levels.is_empty() {
        ui.line(&format!(
            "levels used by no band: {}",
            compact(&s.unused_levels)
        ));
    }
    Ok(s)
}

/// A spec that does not fit the store is an error about the store; a
/// malformed one is a usage error.
fn spec_error(store: &Path, e: bands::SpecError) -> anyhow::Error {
    use bands::SpecError;
    match e {
        SpecError::NotDecomposed { .. }
        | SpecError::NotACutoff { .. }
        | SpecError::NoSchedule { .. } => anyhow::anyhow!("{}: {e}", store.display()),
        e => anyhow::Error::new(UsageError(e.to_string())),
    }
}

fn compact(levels: &[u32]) -> String {
    bands::Band {
        name: String::new(),
        levels: levels.to_vec(),
        approx: false,
    }
    .spec()
}
