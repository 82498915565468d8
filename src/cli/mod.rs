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

use anyhow::{Context, Result};

use meshbands::bands::{self, BandsConfig};
use meshbands::import;
use meshbands::job::{self, JobError};
use meshbands::relax;
use meshbands::synth;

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
        Command::Decompose(a) => {
            let ask = job::DecomposeAsk {
                scheme: a.scheme.ask(a.levels),
                tolerance: a.tolerance,
                units: a.units,
                threads: a.threads,
                chunk_rows: a.chunk_rows,
            };
            job::decompose(&a.store, &ask, ui)
                .map_err(|e| job_error(e, "run decompose again to resume"))?;
        }
        Command::Bands(a) => {
            let cfg = BandsConfig {
                bands: a.bands.clone(),
                threads: a.threads,
                end_effects: a.end_effects.policy(),
            };
            let (s, _) = job::band(&a.store, &a.out, &cfg, ui)
                .map_err(|e| job_error(e, "run bands again"))?;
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
            let cfg = run_config(a);
            let plan = job::plan(&cfg).map_err(|e| job_error(e, "run it again to resume"))?;
            let r =
                job::execute(&cfg, plan, ui).map_err(|e| job_error(e, "run it again to resume"))?;
            print_out(&band_table(&r.summary)?)?;
            ui.line(&format!("bands and summary.json in {}", cfg.out.display()));
        }
    }
    Ok(())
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

/// The job `run` asks for.
fn run_config(a: RunArgs) -> job::JobConfig {
    job::JobConfig {
        source: a.mesh.map_or(job::Source::Builtin, job::Source::Mesh),
        out: a.out,
        import: a.import.config(false),
        scheme: a.scheme.ask(a.levels),
        tolerance: a.tolerance,
        bands: a.bands,
        threads: a.threads,
        end_effects: a.end_effects.policy(),
        force: a.force,
    }
}

/// A job's error for the user: usage errors exit 2; an interrupted step
/// says what is kept and how to go on (`resume`).
fn job_error(e: JobError, resume: &str) -> anyhow::Error {
    match e {
        JobError::Usage(m) => UsageError(m).into(),
        JobError::Import(e) => interrupted_import(e),
        JobError::Decompose(relax::DecomposeError::Interrupted { path, levels }) => {
            let kept = match levels {
                0 => "no level was finished".to_string(),
                1 => "level 1 is kept".to_string(),
                k => format!("levels 1-{k} are kept"),
            };
            Interrupted {
                kept: format!("{kept} in {}; {resume}", path.display()),
            }
            .into()
        }
        JobError::Bands(bands::BandsError::Interrupted { out }) => Interrupted {
            kept: format!(
                "no band file was written to {}; run bands again",
                out.display()
            ),
        }
        .into(),
        other => other.into(),
    }
}
