//! Command line: clap types become the library's typed configs here and go no
//! further; progress bars and log lines live here too.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use meshbands::bands::{self, BandsConfig, Summary};
use meshbands::cutoff;
use meshbands::import::{self, ImportConfig, Weld};
use meshbands::progress::Progress;
use meshbands::reference::ReferenceKind;
use meshbands::relax::{self, DEFAULT_CHUNK_ROWS, DecomposeConfig};
use meshbands::synth;
use meshbands::vocab::{BoundaryPolicy, LengthUnit, Scheme, WeightScheme};

#[derive(Parser, Debug)]
#[command(
    name = "meshbands",
    version,
    about = "Split freeform surface meshes into roughness, waviness and form by multi-scale mesh relaxation"
)]
pub struct Cli {
    /// No progress bars or log lines.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Import, decompose and band in one go (the built-in textured saddle if no MESH).
    Run(RunArgs),
    /// Read a mesh file into a new store.
    Import(ImportArgs),
    /// Compute (or resume, or extend) the detail levels of a store.
    Decompose(DecomposeArgs),
    /// Write one PLY per band and summary.json from a decomposed store.
    Bands(BandsArgs),
    /// Describe a store.
    Info(InfoArgs),
    /// Check every byte of a store against its checksums (a full scrub, for
    /// archives): one line per file; exit 1 naming every damaged file.
    Verify(VerifyArgs),
    /// Write one of the paper's test surfaces (section 6.1), a plane or a cylinder as PLY.
    Synth(SynthArgs),
    /// Measure a scheme's amplitude transmission on flat meshes: table, OUT/transmission.{csv,svg}.
    Transmission(TransmissionArgs),
}

#[derive(Args, Debug)]
pub struct ImportOpts {
    /// Value relaxed per vertex: `xyz` (positions) or the name of a vertex property.
    #[arg(long, default_value = "xyz")]
    pub field: String,
    /// Fit a nominal form (least squares, orthogonal distances) and relax each
    /// vertex's height over it instead of its position, so the form does not
    /// shrink: plane, sphere, cylinder or quadric.
    #[arg(long, value_name = "SURFACE", value_parser = parse_reference, conflicts_with = "field")]
    pub reference: Option<ReferenceKind>,
    /// Boundary vertices: fixed (keep their value), free (eq. 6 as written), or rim (relaxed along the boundary curve). Default: fixed for positions (measured to distort the form least), free for heights over a --reference and for a --field, which have no rim pull to stop.
    #[arg(long, value_enum)]
    pub boundary: Option<BoundaryArg>,
    #[arg(long, value_enum, default_value_t = WeightsArg::Cotan)]
    pub weights: WeightsArg,
    /// Weld exactly coincident vertices (always done for STL).
    #[arg(long)]
    pub weld: bool,
    /// Memory for import's sorts, e.g. 512M, 4G, 1.5G or bytes (default: half the RAM or cgroup limit, 256M to 16G); larger meshes are sorted through temporary files.
    #[arg(long, value_name = "SIZE", value_parser = import::parse_size)]
    pub memory: Option<u64>,
    /// Vertex order inside the store: hilbert (a space-filling curve, for locality) or input. Outputs are in input order either way.
    #[arg(long, value_name = "input|hilbert", default_value = "hilbert", value_parser = import::parse_order)]
    pub order: meshbands::vocab::VertexOrder,
    /// Directory for import's temporary files (default: beside the store).
    #[arg(long, value_name = "DIR")]
    pub tmp: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    pub mesh: Option<PathBuf>,
    /// Output directory: the store goes to OUT/store, bands beside it.
    #[arg(short, long, default_value = "meshbands-out")]
    pub out: PathBuf,
    /// Levels (relax; default 32). gaussian has one level per cut-off.
    #[arg(long)]
    pub levels: Option<u32>,
    /// A band to write, NAME=SPEC (repeatable; default roughness=1-2, waviness=3-(n-2), form=approx).
    ///
    /// The ISO 25178 split of a surface is roughness (the S-L surface: the
    /// shortest wavelengths), waviness and form (the longest, with the
    /// approximation). SPEC is levels: 1-2, 3-30, 5, approx, or a +-joined
    /// list (31-32+approx). On a gaussian store also wavelengths: ..0.8mm
    /// (below 0.8 mm), 0.8mm..8mm (between), 8mm.. (above, with the
    /// approximation), each limit with a unit (um, mm, m) or a point (0.8 is
    /// mm) and on one of the store's cut-offs. These need no shell quoting;
    /// the older forms '<0.8', 0.8-8 and '>8' are still read, quoted.
    /// Example: --band roughness=..0.8mm --band waviness=0.8mm..8mm --band form=8mm..
    #[arg(long = "band", value_name = "NAME=SPEC")]
    pub bands: Vec<String>,
    /// Worker threads (default: one per core; at most 4 per core).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Edge vertices in the areal parameters: exclude or include (see `bands`).
    #[arg(long, value_enum, default_value_t = EndEffectsArg::Exclude)]
    pub end_effects: EndEffectsArg,
    /// Quantise details within T (see `decompose --tolerance`).
    #[arg(long, value_name = "T")]
    pub tolerance: Option<f64>,
    #[command(flatten)]
    pub scheme: SchemeOpts,
    #[command(flatten)]
    pub import: ImportOpts,
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    pub mesh: PathBuf,
    #[arg(short, long, value_name = "STORE")]
    pub out: PathBuf,
    /// Replace an existing store: only a store (a directory with a valid manifest.mb) that no decompose holds, and only once the new one is complete.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub import: ImportOpts,
}

/// The level operator and its schedule.
#[derive(Args, Debug)]
pub struct SchemeOpts {
    /// relax: the paper's eq. (5)-(6), one pass per level; gaussian: each
    /// level a heat-kernel Gaussian of the Laplace-Beltrami operator with a
    /// cut-off in length units (see --cutoffs). Default relax; on a store
    /// already decomposed, given none of --scheme, --step, --cutoffs and
    /// --units, the recorded scheme.
    #[arg(long, value_enum)]
    pub scheme: Option<SchemeArg>,
    /// Damped relaxation M_k = M_{k-1} + s (R M_{k-1} - M_{k-1}), 0 < s <= 1;
    /// 1 (the default) is the paper's eq. (5); s <= 1/2 has a monotone
    /// transmission (2/3 for waves longer than about 2.1 edges:
    /// `meshbands transmission`).
    #[arg(long, value_name = "S")]
    pub step: Option<f64>,
    /// gaussian: the levels' 50% cut-off wavelengths in millimetres,
    /// increasing, e.g. 0.025,0.08,0.25,0.8,2.5,8 (default: the ISO series
    /// from ten edge lengths up to the mesh size).
    #[arg(long, value_name = "MM,...", value_delimiter = ',')]
    pub cutoffs: Vec<f64>,
    /// What one mesh unit is: m, mm (the default) or um.
    #[arg(long, value_name = "m|mm|um", value_parser = parse_units)]
    pub units: Option<LengthUnit>,
}

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum SchemeArg {
    Relax,
    Gaussian,
}

fn parse_reference(s: &str) -> Result<ReferenceKind, String> {
    ReferenceKind::parse(s)
        .ok_or_else(|| format!("`{s}`: expected plane, sphere, cylinder or quadric"))
}

fn parse_threads(s: &str) -> Result<usize, String> {
    let n: usize = s.parse().map_err(|e| format!("`{s}`: {e}"))?;
    meshbands::check_threads(n)?;
    Ok(n)
}

fn parse_units(s: &str) -> Result<LengthUnit, String> {
    LengthUnit::parse(s).ok_or_else(|| format!("unknown unit `{s}`: use m, mm or um"))
}

#[derive(Args, Debug)]
pub struct DecomposeArgs {
    pub store: PathBuf,
    /// Levels (relax; default 32). gaussian has one level per cut-off.
    #[arg(long)]
    pub levels: Option<u32>,
    /// Worker threads (default: one per core; at most 4 per core).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Rows per parallel task (results do not depend on it).
    #[arg(long, default_value_t = DEFAULT_CHUNK_ROWS)]
    pub chunk_rows: usize,
    /// Store details quantised so every band stays within T (absolute, mesh
    /// units, per component) of the lossless result. Default: lossless.
    #[arg(long, value_name = "T")]
    pub tolerance: Option<f64>,
    #[command(flatten)]
    pub scheme: SchemeOpts,
}

#[derive(Args, Debug)]
pub struct BandsArgs {
    pub store: PathBuf,
    /// A band to write, NAME=SPEC (repeatable; default roughness=1-2, waviness=3-(n-2), form=approx).
    ///
    /// The ISO 25178 split of a surface is roughness (the S-L surface: the
    /// shortest wavelengths), waviness and form (the longest, with the
    /// approximation). SPEC is levels: 1-2, 3-30, 5, approx, or a +-joined
    /// list (31-32+approx). On a gaussian store also wavelengths: ..0.8mm
    /// (below 0.8 mm), 0.8mm..8mm (between), 8mm.. (above, with the
    /// approximation), each limit with a unit (um, mm, m) or a point (0.8 is
    /// mm) and on one of the store's cut-offs. These need no shell quoting;
    /// the older forms '<0.8', 0.8-8 and '>8' are still read, quoted.
    /// Example: --band roughness=..0.8mm --band waviness=0.8mm..8mm --band form=8mm..
    #[arg(long = "band", value_name = "NAME=SPEC")]
    pub bands: Vec<String>,
    #[arg(short, long)]
    pub out: PathBuf,
    /// Worker threads (default: one per core; at most 4 per core).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Vertices closer to the rim than a band's end-effect distance (half
    /// the cut-off of its longest level), flagged `edge` in its PLY: left out
    /// of its areal parameters (exclude, as ISO does with end effects) or kept.
    #[arg(long, value_enum, default_value_t = EndEffectsArg::Exclude)]
    pub end_effects: EndEffectsArg,
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    pub store: PathBuf,
    /// Print the description as JSON (the same fields as the text)
    #[arg(long)]
    pub json: bool,
    /// Also measure each level's 50% cut-off wavelength on a regular grid
    /// of the store's mean edge length (takes about a second)
    #[arg(long)]
    pub measure: bool,
}

#[derive(Args, Debug)]
pub struct VerifyArgs {
    pub store: PathBuf,
    /// Print the report as JSON
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    #[arg(value_enum)]
    pub surface: SurfaceArg,
    #[arg(short, long)]
    pub out: PathBuf,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Grid side (saddle, egg-box, plane).
    #[arg(long)]
    pub grid: Option<usize>,
    /// Sphere and cylinder: segments around the axis.
    #[arg(long)]
    pub segments: Option<usize>,
    /// Sphere: latitude bands; cylinder: bands along the axis.
    #[arg(long)]
    pub rings: Option<usize>,
    /// Standard deviation of the Gaussian roughness.
    #[arg(long)]
    pub rough_sigma: Option<f64>,
    #[arg(long)]
    pub wave_amplitude: Option<f64>,
    #[arg(long)]
    pub wave_length: Option<f64>,
    /// Jitter the vertices and re-triangulate (Delaunay).
    #[arg(long)]
    pub irregular: bool,
    /// Write x y z only, without the true components (for benchmark meshes).
    #[arg(long)]
    pub positions_only: bool,
}

/// Lengths are in h, the point spacing of the test plane (one vertex per h²;
/// the regular grid's mean edge length is 1.138 h).
#[derive(Args, Debug)]
pub struct TransmissionArgs {
    #[arg(long, value_enum, default_value_t = SchemeArg::Relax)]
    pub scheme: SchemeArg,
    /// relax: M_k = M_{k-1} + s (R M_{k-1} - M_{k-1}), 0 < s <= 1.
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub step: f64,
    /// relax: level counts 1..N measured (default 32).
    #[arg(long)]
    pub levels: Option<u32>,
    /// gaussian: the levels' cut-offs in h, increasing (default 10,20).
    #[arg(long, value_name = "H,...", value_delimiter = ',')]
    pub cutoffs: Vec<f64>,
    /// regular grid, irregular (jittered, Delaunay), or graded (spacing h for x < 0, 2h for x > 0).
    #[arg(long, value_enum, default_value_t = PlaneArg::Regular)]
    pub mesh: PlaneArg,
    /// Jitter seed of irregular and graded planes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory for transmission.csv and transmission.svg.
    #[arg(short, long, default_value = "meshbands-out")]
    pub out: PathBuf,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum PlaneArg {
    Regular,
    Irregular,
    Graded,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum BoundaryArg {
    Free,
    Fixed,
    Rim,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum EndEffectsArg {
    Exclude,
    Include,
}

impl EndEffectsArg {
    fn policy(self) -> bands::EndEffects {
        match self {
            EndEffectsArg::Exclude => bands::EndEffects::Exclude,
            EndEffectsArg::Include => bands::EndEffects::Include,
        }
    }
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum WeightsArg {
    Cotan,
    Uniform,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum SurfaceArg {
    Saddle,
    Sphere,
    Eggbox,
    Plane,
    Cylinder,
}

impl ImportOpts {
    fn config(&self, force: bool) -> ImportConfig {
        ImportConfig {
            field: (self.field != "xyz").then(|| self.field.clone()),
            reference: self.reference,
            weights: match self.weights {
                WeightsArg::Cotan => WeightScheme::Cotan,
                WeightsArg::Uniform => WeightScheme::Uniform,
            },
            boundary: match self.boundary {
                Some(BoundaryArg::Free) => BoundaryPolicy::Free,
                Some(BoundaryArg::Fixed) => BoundaryPolicy::Fixed,
                Some(BoundaryArg::Rim) => BoundaryPolicy::Rim,
                // A fixed rim keeps its roughness in every band; for
                // positions that is the lesser evil (free pulls the rim
                // inward), for a scalar height it is the only one.
                None if self.reference.is_some() || self.field != "xyz" => BoundaryPolicy::Free,
                None => BoundaryPolicy::Fixed,
            },
            weld: if self.weld { Weld::Always } else { Weld::Auto },
            force,
            memory: self.memory,
            order: self.order,
            tmp: self.tmp.clone(),
        }
    }
}

/// A usage error found after parsing (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// The signal (SIGINT or SIGTERM) that asked this run to stop; 0 if none.
static STOP_SIGNAL: AtomicUsize = AtomicUsize::new(0);
/// Set by the first SIGINT/SIGTERM; a second one then ends the process at
/// once, for a user who will not wait for the safe point.
static STOPPING: AtomicBool = AtomicBool::new(false);

/// Makes SIGINT and SIGTERM set [`STOPPING`], which [`Ui`] hands to the
/// library as `Progress::interrupted`.
fn catch_signals() -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    use signal_hook::flag;
    for sig in [SIGINT, SIGTERM] {
        // Registered first, so that it sees the flag as the previous
        // signal left it.
        flag::register_conditional_shutdown(sig, 128 + sig, &STOPPING)?;
        flag::register_usize(sig, &STOP_SIGNAL, sig as usize)?;
        flag::register(sig, &STOPPING)?;
    }
    Ok(())
}

/// A run stopped by SIGINT/SIGTERM at a safe point; `kept` says what of
/// its work is kept and how to go on.
#[derive(Debug, thiserror::Error)]
#[error("interrupted; {kept}")]
pub struct Interrupted {
    pub kept: String,
}

impl Interrupted {
    /// The exit status: 128 + the signal's number (130 for SIGINT, 143
    /// for SIGTERM).
    pub fn exit_code(&self) -> u8 {
        match STOP_SIGNAL.load(Ordering::SeqCst) {
            0 => 130,
            sig => (128 + sig).min(255) as u8,
        }
    }
}

fn interrupted_import(e: import::ImportError) -> anyhow::Error {
    match e {
        import::ImportError::Interrupted { path } => Interrupted {
            kept: format!("no store was written to {}", path.display()),
        }
        .into(),
        other => other.into(),
    }
}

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
    let Some((scheme, n)) = planned else {
        let iso = bands::Schedule {
            cutoffs_mm: cutoff::ISO_SERIES_MM.to_vec(),
        };
        let most = cutoff::ISO_SERIES_MM.len() as u32;
        return match bands::resolve_bands(&a.bands, most, Some(&iso)) {
            Ok(_) => Ok(()),
            Err(SpecError::NotACutoff { arg, limit, listed }) => Err(UsageError(format!(
                "band `{arg}`: {limit} mm is not an ISO cut-off ({listed} mm), so the default gaussian schedule cannot have it; give --cutoffs"
            ))
            .into()),
            Err(SpecError::NotDecomposed { arg, level, .. }) => Err(UsageError(format!(
                "band `{arg}`: level {level}, but the default gaussian schedule has at most {most} levels"
            ))
            .into()),
            Err(e) => Err(spec_error(store, e)),
        };
    };
    bands::resolve_bands(&a.bands, n, bands::Schedule::of(&scheme, n).as_ref())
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
    let r = relax::decompose(store, &cfg, ui).map_err(|e| match e {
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
        other => other.into(),
    })?;
    ui.finish();
    let vl = r.computed.len() as f64 * r.vertices as f64;
    let bytes: u64 = r.computed.iter().map(|c| c.2).sum();
    let secs = t0.elapsed().as_secs_f64();
    if r.computed.is_empty() {
        ui.line(&format!(
            "{}: already decomposed to {} levels; nothing to do",
            store.display(),
            r.levels
        ));
    } else {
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

/// Standard output was closed by its reader (`meshbands info S | head -1`):
/// the output ends there, and the command with success, without a message.
#[derive(Debug, thiserror::Error)]
#[error("standard output closed")]
pub struct OutputClosed;

/// Writes a command's result to standard output.
fn print_out(text: &str) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(OutputClosed.into()),
        r => r.context("standard output"),
    }
}

/// The table of the bands' parameters `bands` and `run` print.
fn band_table(s: &Summary) -> Result<String, std::fmt::Error> {
    use std::fmt::Write;
    let mut t = String::new();
    // On a store with a cut-off schedule each band also shows the
    // wavelengths its levels pass.
    let wl = s.bands.iter().any(|b| b.wavelengths_mm.is_some());
    let wavelengths = |b: &bands::BandSummary| match b.wavelengths_mm {
        Some((lo, None)) => format!(">{lo}"),
        Some((0.0, Some(hi))) => format!("<{hi}"),
        Some((lo, Some(hi))) => format!("{lo}-{hi}"),
        None => "-".into(),
    };
    let head = if wl {
        format!(" {:<14}", "mm")
    } else {
        String::new()
    };
    writeln!(
        t,
        "{:<12} {:<14}{head} {:>12} {:>12} {:>12} {:>12} {:>8} {:>8} {:>10}",
        "band", "levels", "Sa", "Sq", "Sp", "Sv", "Ssk", "Sku", "edge"
    )?;
    for b in &s.bands {
        let mm = if wl {
            format!(" {:<14}", wavelengths(b))
        } else {
            String::new()
        };
        let edge = b.end_effects.edge_vertices;
        match &b.parameters {
            Some(p) => writeln!(
                t,
                "{:<12} {:<14}{mm} {:>12.4e} {:>12.4e} {:>12.4e} {:>12.4e} {:>8.3} {:>8.3} {:>10}",
                b.name, b.spec, p.sa, p.sq, p.sp, p.sv, p.ssk, p.sku, edge
            )?,
            None => {
                let what = if b.levels.is_empty() {
                    "(surface)"
                } else {
                    "(no vertex)"
                };
                writeln!(
                    t,
                    "{:<12} {:<14}{mm} {:>12} {:>67}",
                    b.name, b.spec, what, edge
                )?
            }
        }
    }
    if s.bands.iter().any(|b| b.end_effects.edge_vertices > 0) {
        writeln!(
            t,
            "edge: vertices closer to the rim than the band's end-effect distance; {}",
            match s.end_effects {
                bands::EndEffects::Exclude => {
                    "left out of its parameters (--end-effects include keeps them)"
                }
                bands::EndEffects::Include => "kept in its parameters (--end-effects include)",
            }
        )?;
    }
    Ok(t)
}

/// Shows progress: bars on a terminal, one plain line per stage or level
/// otherwise (cluster logs), nothing with --quiet.
pub struct Ui {
    mode: Mode,
    start: Instant,
    bar: Mutex<Option<ProgressBar>>,
}

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Quiet,
    Lines,
    Bars,
}

impl Ui {
    pub fn new(quiet: bool) -> Ui {
        let mode = if quiet {
            Mode::Quiet
        } else if std::io::stderr().is_terminal() {
            Mode::Bars
        } else {
            Mode::Lines
        };
        Ui {
            mode,
            start: Instant::now(),
            bar: Mutex::new(None),
        }
    }

    fn line(&self, msg: &str) {
        if self.mode != Mode::Quiet {
            // A closed stderr loses the line, not the work.
            use std::io::Write;
            let secs = self.start.elapsed().as_secs_f64();
            let _ = writeln!(std::io::stderr(), "[{secs:>8.2}s] {msg}");
        }
    }

    fn finish(&self) {
        if let Some(b) = self.bar.lock().expect("progress lock").take() {
            b.finish_and_clear();
        }
    }
}

impl Progress for Ui {
    fn stage(&self, name: &str) {
        match self.mode {
            Mode::Quiet => {}
            Mode::Lines => self.line(name),
            Mode::Bars => {
                let mut bar = self.bar.lock().expect("progress lock");
                if let Some(b) = bar.take() {
                    b.finish_and_clear();
                }
                let b = ProgressBar::new_spinner();
                b.set_message(name.to_string());
                b.enable_steady_tick(std::time::Duration::from_millis(120));
                *bar = Some(b);
            }
        }
    }

    fn level_start(&self, level: u32, last: u32, frames: usize) {
        if self.mode != Mode::Bars {
            return;
        }
        let mut bar = self.bar.lock().expect("progress lock");
        if let Some(b) = bar.take() {
            b.finish_and_clear();
        }
        let b = ProgressBar::new(frames as u64);
        b.set_style(
            ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} frames {elapsed}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        b.set_prefix(format!("level {level}/{last}"));
        *bar = Some(b);
    }

    fn frame_done(&self) {
        if let Some(b) = self.bar.lock().expect("progress lock").as_ref() {
            b.inc(1);
        }
    }

    fn level_done(&self, level: u32, last: u32, secs: f64, bytes: u64) {
        if self.mode == Mode::Lines {
            self.line(&format!(
                "level {level}/{last} done in {secs:.3} s ({bytes} bytes)"
            ));
        }
    }

    fn note(&self, msg: &str) {
        self.line(msg);
    }

    fn interrupted(&self) -> bool {
        STOPPING.load(Ordering::Relaxed)
    }
}
