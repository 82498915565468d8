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

use meshbands::bands::{self, BandsConfig, Summary};
use meshbands::batch::{self, Batch};
use meshbands::import;
use meshbands::job::{self, JobError};
use meshbands::relax;
use meshbands::render::{self, report};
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
        Command::Run(_)
            | Command::Import(_)
            | Command::Decompose(_)
            | Command::Bands(_)
            | Command::Batch(_)
            | Command::Render(_)
    ) {
        catch_signals().context("cannot install the SIGINT/SIGTERM handlers")?;
    }
    let done = dispatch(cli.command, &ui);
    // A bar left on screen would run into the error line.
    ui.finish();
    done
}

fn dispatch(command: Command, ui: &Ui) -> Result<()> {
    match command {
        Command::Import(a) => {
            let m = import::import(
                &a.mesh,
                &a.out,
                &import::ImportConfig {
                    threads: a.threads,
                    ..a.import.config(Some(&a.mesh), a.force)
                },
                ui,
            )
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
        Command::Bands(a) => bands_command(&a, ui)?,
        Command::Render(a) => {
            let cfg = a.pictures.config(&a.bands, a.threads, a.end_effects);
            let images = render::render(&a.store, &a.out, &cfg, ui)
                .map_err(|e| render_error(&a.store, e))?;
            ui.finish();
            ui.line(&format!(
                "wrote {} in {}",
                images
                    .iter()
                    .map(|i| i.file.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
                a.out.display()
            ));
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
            } else {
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
        Command::Completions(a) => {
            use clap::CommandFactory;
            let mut out = Vec::new();
            clap_complete::generate(a.shell, &mut Cli::command(), "meshbands", &mut out);
            print_out(&String::from_utf8_lossy(&out))?;
        }
        Command::Man(a) => {
            use clap::CommandFactory;
            std::fs::create_dir_all(&a.out)
                .with_context(|| format!("{}: cannot create", a.out.display()))?;
            let written = write_man_pages(&Cli::command(), &a.out)?;
            ui.line(&format!(
                "wrote {written} manual pages to {}",
                a.out.display()
            ));
        }
        Command::Batch(a) => match a.action {
            None => batch_run(a.run, ui)?,
            Some(BatchAction::Status(s)) => batch_status(&s)?,
            Some(BatchAction::Collect(s)) => batch_collect(&s, ui)?,
            Some(BatchAction::Sbatch(s)) => batch_sbatch(&s, ui)?,
        },
        Command::Run(a) => {
            if a.x3p && !a.mesh.as_deref().is_some_and(import::is_x3p) {
                return Err(UsageError(
                    "--x3p writes the bands on an X3P input's grid: give an .x3p file".into(),
                )
                .into());
            }
            let cfg = run_config(&a).map_err(|e| job_error(e, "run it again to resume"))?;
            let plan = job::plan(&cfg).map_err(|e| job_error(e, "run it again to resume"))?;
            let r =
                job::execute(&cfg, plan, ui).map_err(|e| job_error(e, "run it again to resume"))?;
            let extras = Extras {
                outputs: &a.outputs,
                bands: &a.bands,
                threads: a.threads,
                end_effects: a.end_effects,
            };
            pictures_and_report(&r.store, &cfg.out, &r.summary, &extras, ui)?;
            print_out(&summary_text(
                &r.summary,
                a.json,
                a.parameters.all_parameters,
            )?)?;
            let what = match cfg.files.layout {
                bands::Layout::NoFiles => "summary.json",
                _ => "bands and summary.json",
            };
            ui.line(&format!("{what} in {}", cfg.out.display()));
        }
    }
    Ok(())
}

/// `bands STORE... -o OUT`: each store banded into its directory (OUT
/// itself for one store), every store checked before the first is banded;
/// its table printed as it is done, or all summaries at the end (`--json`).
fn bands_command(a: &BandsArgs, ui: &Ui) -> Result<()> {
    let several = a.stores.len() > 1;
    // Where a store's block begins, with several stores.
    let heading = |t: &job::BandTarget| {
        format!(
            "store {} (outputs in {})\n",
            t.store.display(),
            t.out.display()
        )
    };
    let checked = |reading| {
        job::band_targets(&a.stores, &a.out, &a.bands, &a.nesting.nesting(), reading)
            .map_err(|e| job_error(e, "run bands again"))
    };
    if a.per_level {
        for (i, t) in checked(bands::Reading::Spectrum)?.iter().enumerate() {
            if several {
                ui.line(&format!(
                    "{}: spectrum of levels into {}",
                    t.store.display(),
                    t.out.display()
                ));
            }
            let s = per_level(&t.store, &t.out, &a.bands, a.threads, a.end_effects, ui)?;
            match several {
                true => print_out(&(gap(i) + &heading(t) + &s.table()))?,
                false => print_out(&s.table())?,
            }
            ui.line(&format!(
                "levels.csv, levels.json and {} in {}",
                report::SPECTRUM_PNG,
                t.out.display()
            ));
        }
        return Ok(());
    }
    let mut cfg = BandsConfig {
        bands: a.bands.clone(),
        nesting: a.nesting.nesting(),
        threads: a.threads,
        end_effects: a.end_effects.policy(),
        ..a.output
            .ask(a.x3p)
            .config()
            .map_err(|e| job_error(e, "run bands again"))?
    };
    a.parameters.apply(&mut cfg);
    let extras = Extras {
        outputs: &a.outputs,
        bands: &a.bands,
        threads: a.threads,
        end_effects: a.end_effects,
    };
    let targets = checked(bands::Reading::Bands { x3p: cfg.x3p })?;
    let mut summaries = Vec::with_capacity(targets.len());
    for (i, t) in targets.iter().enumerate() {
        if several {
            ui.line(&format!(
                "{}: bands into {}",
                t.store.display(),
                t.out.display()
            ));
        }
        let (s, _) =
            job::band(&t.store, &t.out, &cfg, ui).map_err(|e| job_error(e, "run bands again"))?;
        pictures_and_report(&t.store, &t.out, &s, &extras, ui)?;
        match (a.json, several) {
            (true, _) => {}
            (false, true) => {
                print_out(&(gap(i) + &heading(t) + &band_table(&s, a.parameters.all_parameters)?))?
            }
            (false, false) => print_out(&band_table(&s, a.parameters.all_parameters)?)?,
        }
        summaries.push(s);
    }
    if a.json {
        match &summaries[..] {
            [one] => print_out(&summary_text(one, true, false)?)?,
            all => print_out(&(serde_json::to_string_pretty(all)? + "\n"))?,
        }
    }
    Ok(())
}

/// The blank line between two stores' blocks (none before the first).
fn gap(i: usize) -> String {
    if i == 0 { String::new() } else { "\n".into() }
}

/// What `bands` and `run` print: the table (`all`: with the hybrid and
/// material ratio parameters), or (`json`) summary.json's document.
fn summary_text(s: &Summary, json: bool, all: bool) -> Result<String> {
    Ok(if json {
        serde_json::to_string_pretty(s)? + "\n"
    } else {
        band_table(s, all)?
    })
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
    cfg.aspect = a.aspect;
    cfg.areas = a.areas.areas();
    remove_leftovers_of(
        &[
            &a.out.join("transmission.csv"),
            &a.out.join("transmission.svg"),
            &a.out.join("transmission.png"),
        ],
        ui,
    );
    let report = tr::measure(&cfg, ui).map_err(|e| match e {
        TransmissionError::Invalid { .. } => anyhow::Error::new(UsageError(e.to_string())),
        other => other.into(),
    })?;
    ui.finish();
    // Written before the table is printed, which a closed stdout ends.
    let [csv, svg, png] = report.write(&a.out)?;
    // The table is the result (like `info`'s), so --quiet keeps it.
    print_out(&report.table())?;
    ui.line(&format!(
        "wrote {}, {} and {}",
        csv.display(),
        svg.display(),
        png.display()
    ));
    Ok(())
}

/// Writes `cmd`'s page and its subcommands' (`meshbands-run.1`, ...) into
/// `dir`; returns how many.
fn write_man_pages(cmd: &clap::Command, dir: &Path) -> Result<usize> {
    fn write(cmd: clap::Command, name: &str, dir: &Path) -> Result<usize> {
        let path = dir.join(format!("{name}.1"));
        let mut page = Vec::new();
        clap_mangen::Man::new(cmd.clone())
            .title(name)
            .render(&mut page)
            .with_context(|| format!("{}: cannot render", path.display()))?;
        std::fs::write(&path, page).with_context(|| format!("{}: cannot write", path.display()))?;
        let mut n = 1;
        for sub in cmd.get_subcommands() {
            if sub.get_name() != "help" {
                n += write(sub.clone(), &format!("{name}-{}", sub.get_name()), dir)?;
            }
        }
        Ok(n)
    }
    let mut cmd = cmd.clone();
    cmd.build();
    write(cmd, "meshbands", dir)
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

/// `decompose --add-cutoffs`: a re-band of a gaussian store.
fn add_cutoffs(a: &DecomposeArgs, ui: &Ui) -> Result<()> {
    let s = &a.scheme;
    if a.levels.is_some()
        || a.tolerance.is_some()
        || s.scheme.is_some()
        || s.step.is_some()
        || !s.cutoffs.is_empty()
        || a.units.is_some()
    {
        return Err(UsageError(
            "--add-cutoffs adds to the schedule the store records; give it without --levels, --tolerance, --scheme, --step, --cutoffs and --units".into(),
        )
        .into());
    }
    if a.chunk_rows == 0 {
        return Err(UsageError("--chunk-rows must be at least 1".into()).into());
    }
    let t0 = std::time::Instant::now();
    let r = relax::add_cutoffs(&a.store, &a.add_cutoffs, a.threads, ui).map_err(decompose_error)?;
    ui.finish();
    let secs = t0.elapsed().as_secs_f64();
    if r.inserted.is_empty() {
        ui.line(&format!(
            "{}: every cut-off is in the schedule already; nothing to do",
            a.store.display()
        ));
    } else {
        ui.line(&format!(
            "{}: {} cut-off{} inserted in {secs:.2} s ({} passes), {} levels now",
            a.store.display(),
            r.inserted.len(),
            if r.inserted.len() == 1 { "" } else { "s" },
            r.passes,
            r.levels
        ));
    }
    Ok(())
}

/// A re-band's interruption as the line of what is kept.
fn decompose_error(e: relax::DecomposeError) -> anyhow::Error {
    match e {
        relax::DecomposeError::RebandInterrupted { path, cutoff_mm } => {
            anyhow::Error::new(Interrupted {
                kept: format!(
                    "cut-off {cutoff_mm} mm was not added to {}, whose levels are as they were before it; run the command again to add it",
                    path.display()
                ),
            })
        }
        other => job_error(JobError::Decompose(other), "run decompose again to resume"),
    }
}

/// The job `run` asks for.
fn run_config(a: &RunArgs) -> Result<job::JobConfig, JobError> {
    Ok(job::JobConfig {
        source: a
            .mesh
            .clone()
            .map_or(job::Source::Builtin, job::Source::Mesh),
        out: a.out.clone(),
        import: a.import.config(a.mesh.as_deref(), false),
        scheme: a.scheme.ask(a.levels),
        tolerance: a.tolerance,
        bands: a.bands.clone(),
        nesting: a.nesting.nesting(),
        threads: a.threads,
        end_effects: a.end_effects.policy(),
        force: a.force,
        files: {
            let mut files = a.output.ask(a.x3p).config()?;
            a.parameters.apply(&mut files);
            files
        },
    })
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

/// What `bands` and `run` write besides the bands.
struct Extras<'a> {
    outputs: &'a PictureOutputs,
    bands: &'a [String],
    threads: Option<usize>,
    end_effects: EndEffectsArg,
}

/// The band pictures (`--png`, `--report`) and, with `--report`, the
/// spectrum of levels and report.html, beside the bands in `out`.
fn pictures_and_report(
    store: &Path,
    out: &Path,
    summary: &Summary,
    x: &Extras,
    ui: &Ui,
) -> Result<()> {
    let (png, report, pictures) = (x.outputs.png, x.outputs.report, &x.outputs.pictures);
    if !(png || report) {
        return Ok(());
    }
    // The ISO chain's bands, as the levels they resolved to: the pictures
    // and the spectrum read the store without adding to its schedule.
    let chain: Vec<String> = summary
        .bands
        .iter()
        .map(|b| format!("{}={}", b.name, b.spec))
        .collect();
    let bands = match summary.filter_chain {
        Some(_) => &chain[..],
        None => x.bands,
    };
    let cfg = pictures.config(bands, x.threads, x.end_effects);
    let images = render::render(store, out, &cfg, ui).map_err(|e| render_error(store, e))?;
    ui.finish();
    if !report {
        ui.line(&format!("band pictures in {}", out.display()));
        return Ok(());
    }
    let spectrum = per_level(store, out, bands, x.threads, x.end_effects, ui)?;
    report::write(out, summary, &images, Some(&spectrum))?;
    ui.line(&format!(
        "band pictures, the spectrum of levels and {} in {}",
        report::REPORT,
        out.display()
    ));
    Ok(())
}

/// The spectrum of levels: computed, written to OUT/levels.{csv,json}
/// and plotted to OUT/spectrum.png.
fn per_level(
    store: &Path,
    out: &Path,
    bands: &[String],
    threads: Option<usize>,
    end_effects: EndEffectsArg,
    ui: &Ui,
) -> Result<bands::spectrum::Spectrum> {
    let cfg = bands::spectrum::SpectrumConfig {
        bands: bands.to_vec(),
        threads,
        end_effects: end_effects.policy(),
    };
    let s = bands::spectrum::spectrum(store, out, &cfg, ui).map_err(|e| match e {
        bands::BandsError::Spec(s) => spec_error(store, s),
        bands::BandsError::Interrupted { out } => anyhow::Error::new(Interrupted {
            kept: format!("no spectrum was written to {}", out.display()),
        }),
        other => other.into(),
    })?;
    ui.finish();
    s.write(out)?;
    let png = out.join(report::SPECTRUM_PNG);
    meshbands::stale::remove_stale(out, |n| n == report::SPECTRUM_PNG);
    render::plot::spectrum(&s, 960).save(&png)?;
    Ok(s)
}

fn render_error(store: &Path, e: render::RenderError) -> anyhow::Error {
    match e {
        render::RenderError::Bands(bands::BandsError::Spec(s)) => spec_error(store, s),
        render::RenderError::Interrupted { out } => anyhow::Error::new(Interrupted {
            kept: format!(
                "some pictures in {} may be missing; run the command again",
                out.display()
            ),
        }),
        other => other.into(),
    }
}

/// A spec that does not fit the store is an error about the store; a
/// malformed one is a usage error.
fn spec_error(store: &Path, e: bands::SpecError) -> anyhow::Error {
    use bands::SpecError;
    match e {
        SpecError::NotDecomposed { .. }
        | SpecError::NotACutoff { .. }
        | SpecError::NoSchedule { .. }
        | SpecError::NestingNeedsSchedule { .. }
        | SpecError::ChainNotInSchedule { .. } => anyhow::anyhow!("{}: {e}", store.display()),
        e => anyhow::Error::new(UsageError(e.to_string())),
    }
}

/// The batch `place` names, checked whole; `cli`: the command line's
/// settings, or (`None`) those the last batch run into the root recorded.
fn open_batch(place: &BatchWhere, cli: &Option<batch::Settings>) -> Result<Batch> {
    let manifest = place
        .manifest
        .as_ref()
        .ok_or_else(|| UsageError("give the batch's MANIFEST".into()))?;
    let cli = cli
        .clone()
        .unwrap_or_else(|| batch::read_cli_settings(&place.out));
    Batch::open(manifest, &cli, &place.out).map_err(|e| match e {
        batch::BatchError::Io { .. } => anyhow::Error::new(e),
        e => UsageError(e.to_string()).into(),
    })
}

fn batch_run(a: BatchRunArgs, ui: &Ui) -> Result<()> {
    let cli = a.settings.settings().map_err(UsageError)?;
    let b = open_batch(&a.place, &Some(cli.clone()))?;
    let per_task = a.per_task as usize;
    let task = match a.task {
        Some(t) => Some((t, "--task")),
        None => batch::task_from_env().map_err(|e| UsageError(e.to_string()))?,
    };
    let entries = match task {
        Some((t, _)) => b
            .slice(t, per_task)
            .map_err(|e| UsageError(e.to_string()))?,
        None => &b.manifest.entries[..],
    };
    batch::write_cli_settings(&b.root, &cli)?;
    let parallel = match (task, a.jobs) {
        (Some(_), _) => 1,
        (None, Some(j)) => j.max(1),
        (None, None) => batch::script::local_parallel(entries),
    };
    match task {
        Some((t, from)) => ui.line(&format!(
            "task {t} of {} ({from}): {} entr{} of {}",
            batch::tasks(b.manifest.entries.len(), per_task),
            entries.len(),
            if entries.len() == 1 { "y" } else { "ies" },
            b.manifest.path.display()
        )),
        None => ui.line(&format!(
            "{} entries of {} on this machine, {parallel} at once",
            entries.len(),
            b.manifest.path.display()
        )),
    }
    let cfg = batch::RunConfig {
        parallel,
        threads: a.threads,
        memory: a.memory,
        tmp: a.tmp,
    };
    let report = batch::run(&b, entries, &cfg, ui);
    use batch::Outcome;
    let failed: Vec<&str> = report
        .outcomes
        .iter()
        .filter(|(_, o)| matches!(o, Outcome::Failed(_) | Outcome::Busy))
        .map(|(n, _)| n.as_str())
        .collect();
    ui.line(&format!(
        "{} done, {} already done, {} failed, {} held by another process",
        report.count(|o| *o == Outcome::Done),
        report.count(|o| *o == Outcome::Skipped),
        report.count(|o| matches!(o, Outcome::Failed(_))),
        report.count(|o| *o == Outcome::Busy),
    ));
    if report.interrupted() {
        return Err(Interrupted {
            kept: "what the entries had done is kept; run the batch again to go on".into(),
        }
        .into());
    }
    if !failed.is_empty() {
        anyhow::bail!(
            "{}: {} of {} entries not done: {} (`meshbands batch status` prints why)",
            b.manifest.path.display(),
            failed.len(),
            entries.len(),
            failed.join(", ")
        );
    }
    Ok(())
}

fn batch_collect(a: &BatchCollectArgs, ui: &Ui) -> Result<()> {
    use batch::collect::{CollectConfig, Page};
    let b = open_batch(&a.place, &None)?;
    let cfg = CollectConfig {
        page: match (a.no_html, a.no_thumbnails) {
            (true, _) => Page::None,
            (false, true) => Page::Table,
            (false, false) => Page::Thumbnails {
                width: a.thumbnail_width,
            },
        },
        threads: a.threads,
    };
    let w = batch::collect::write(&b, &cfg, ui).map_err(|e| match e {
        batch::BatchError::Interrupted { page } => anyhow::Error::new(Interrupted {
            kept: format!(
                "collect.csv and collect.json are written, {} is not; run collect again",
                page.display()
            ),
        }),
        e => e.into(),
    })?;
    ui.finish();
    let mut line = format!(
        "wrote {} and {} ({} rows)",
        w.csv.display(),
        w.json.display(),
        w.rows
    );
    if let Some(p) = &w.page {
        line += &format!(" and {}", p.path.display());
        if let Page::Thumbnails { .. } = cfg.page {
            line += &format!(
                " (pictures of {} entries drawn, {} kept, {} without)",
                p.drawn,
                p.kept,
                p.missing.len()
            );
        }
    }
    ui.line(&line);
    Ok(())
}

fn batch_status(a: &BatchStatusArgs) -> Result<()> {
    let b = open_batch(&a.place, &None)?;
    let states = batch::status(&b);
    use batch::State;
    let count = |f: fn(&State) -> bool| states.iter().filter(|(_, s)| f(s)).count();
    let mut text = format!(
        "{} entr{}: {} done, {} failed, {} pending, {} running\n",
        states.len(),
        if states.len() == 1 { "y" } else { "ies" },
        count(|s| *s == State::Done),
        count(|s| matches!(s, State::Failed(_))),
        count(|s| *s == State::Pending),
        count(|s| *s == State::Running),
    );
    for (e, s) in &states {
        if let State::Failed(m) = s {
            text += &format!("failed  {} (line {}): {m}\n", e.name, e.line);
        }
    }
    print_out(&text)
}

fn batch_sbatch(a: &BatchSbatchArgs, ui: &Ui) -> Result<()> {
    let cli = a.settings.settings().map_err(UsageError)?;
    let b = open_batch(&a.place, &Some(cli))?;
    let n = b.manifest.entries.len();
    let per_task = a.per_task.map_or_else(
        || n.div_ceil(batch::script::SLURM_MAX_ARRAY_INDEX).max(1),
        |k| k as usize,
    );
    let stem = b
        .manifest
        .path
        .file_stem()
        .map_or("batch".into(), |s| s.to_string_lossy().into_owned());
    let script = a
        .script
        .clone()
        .unwrap_or_else(|| b.root.join(format!("{stem}.sbatch")));
    let logs = b.root.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("{}: cannot create", logs.display()))?;
    let cfg = batch::script::ScriptConfig {
        per_task,
        max_running: a.max_running,
        cpus_per_task: a.cpus_per_task,
        mem_per_task: a.mem_per_task,
        time: a.time.clone(),
        partition: a.partition.clone(),
        exe: std::env::current_exe().context("cannot find the meshbands binary")?,
        script: script.clone(),
        settings_args: a.settings.args(),
    };
    let (text, largest) = batch::script::sbatch(&b, &cfg);
    meshbands::store::write_atomic(&script, text.as_bytes())?;
    ui.line(&format!(
        "wrote {}: {} tasks of {per_task} entr{}; largest entry {largest}; review it, then: sbatch {}",
        script.display(),
        batch::tasks(n, per_task),
        if per_task == 1 { "y" } else { "ies" },
        script.display()
    ));
    Ok(())
}
