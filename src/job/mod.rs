//! The whole job of `meshbands run` (and of each `batch` entry) as a library
//! call: [`plan`] checks every option and what is in the output directory
//! and writes nothing; [`execute`] imports (or keeps the store a killed run
//! left), decomposes (resuming), bands, and removes the band files of an
//! earlier run that are no longer asked for.

mod files;
mod reuse;
mod scheme;
mod targets;

use std::path::{Path, PathBuf};
use std::time::Instant;

pub use files::FilesAsk;
pub use reuse::{SourceId, sha256_file};
pub use scheme::{Length, MIN_ASKED_CUTOFF_EDGES, SchemeAsk, SchemeKind};
pub use targets::{BandTarget, band_targets};

use scheme::Planned;

use crate::bands::{
    self, BandsConfig, BandsError, EndEffects, Nesting, Schedule, SpecError, Summary,
};
use crate::import::{self, ImportConfig, ImportError};
use crate::progress::Progress;
use crate::relax::{self, DEFAULT_CHUNK_ROWS, DecomposeConfig, DecomposeError, DecomposeReport};
use crate::store::{self, Manifest, StoreError, StorePaths};
use crate::vocab::{LengthUnit, Scheme};

#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// An option, or a band spec, that cannot work; found before any work.
    #[error("{0}")]
    Usage(String),
    /// What the options ask for does not fit this mesh or store.
    #[error("{}: {msg}", path.display())]
    Unfit { path: PathBuf, msg: String },
    /// The store path holds a store this job may not replace.
    #[error("{}: a store of another source or other settings is there ({why}); use --force to replace it, or another -o", path.display())]
    Occupied { path: PathBuf, why: String },
    #[error(transparent)]
    Import(#[from] ImportError),
    #[error(transparent)]
    Decompose(#[from] DecomposeError),
    #[error(transparent)]
    Bands(BandsError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl JobError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> JobError {
        JobError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A spec that does not fit the store is about the store; a malformed
    /// one is a usage error.
    pub(crate) fn spec(store: &Path, e: SpecError) -> JobError {
        match e {
            SpecError::NotDecomposed { .. }
            | SpecError::NotACutoff { .. }
            | SpecError::NoSchedule { .. }
            | SpecError::NestingNeedsSchedule { .. }
            | SpecError::ChainNotInSchedule { .. } => JobError::Unfit {
                path: store.to_path_buf(),
                msg: e.to_string(),
            },
            e => JobError::Usage(e.to_string()),
        }
    }

    /// Whether the options were wrong (exit 2 for the CLI).
    pub fn is_usage(&self) -> bool {
        matches!(self, JobError::Usage(_))
    }
}

impl From<BandsError> for JobError {
    fn from(e: BandsError) -> JobError {
        JobError::Bands(e)
    }
}

/// What a job starts from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// A mesh file, imported into `OUT/store`.
    Mesh(PathBuf),
    /// The built-in textured saddle (paper section 6.1), imported likewise.
    Builtin,
    /// An existing store, decomposed in place if it needs more levels (its
    /// lock guards it) and banded into `OUT`; never replaced.
    Store(PathBuf),
}

/// Everything a job does, as options give it.
#[derive(Debug, Clone)]
pub struct JobConfig {
    pub source: Source,
    /// The output directory: bands and `summary.json`, and `store/` for a
    /// mesh.
    pub out: PathBuf,
    /// How to import; its `force` is ignored (see `force` here).
    pub import: ImportConfig,
    pub scheme: SchemeAsk,
    /// Quantise details within this bound (`None`: lossless).
    pub tolerance: Option<f64>,
    /// `NAME=SPEC` arguments; empty means the default split.
    pub bands: Vec<String>,
    /// The ISO chain's nesting indices (`--lambda-s`, `-c`, `-f`), for
    /// a `gaussian` scheme; with them the bands are the chain's.
    pub nesting: Nesting,
    pub threads: Option<usize>,
    pub end_effects: EndEffects,
    /// Replace a store of another source or other settings at `OUT/store`
    /// (only a store, and only once the new one is complete). A store of
    /// the same source and settings is kept either way, so a killed run
    /// resumes.
    pub force: bool,
    /// The band files' format, precision and layout (its other fields are
    /// this config's own).
    pub files: BandsConfig,
}

/// What [`execute`] will do, decided by [`plan`].
#[derive(Debug)]
pub struct Plan {
    /// The store the job decomposes and bands.
    pub store: PathBuf,
    import: Step,
    /// The scheme and levels, where the options and the store already
    /// decide them; `None`: gaussian's default schedule, drawn from the mesh
    /// once it is imported.
    scheme: Option<(Scheme, u32)>,
    /// Warnings and what is kept, for the user; [`execute`] reports them.
    pub notes: Vec<String>,
}

#[derive(Debug, Clone, PartialEq)]
enum Step {
    /// Import into a new store.
    Fresh,
    /// Import, replacing the store there once the new one is complete.
    Replace,
    /// Keep the store there.
    Keep,
}

/// What a job did.
#[derive(Debug, Clone)]
pub struct JobReport {
    pub store: PathBuf,
    /// Whether the store was imported by this job (not kept).
    pub imported: bool,
    pub decompose: DecomposeReport,
    pub summary: Summary,
    /// Band files of an earlier run in `OUT` that this one removed.
    pub removed: Vec<String>,
}

/// Checks every option, and what the output directory holds, without
/// writing anything.
pub fn plan(cfg: &JobConfig) -> Result<Plan, JobError> {
    let mut notes = Vec::new();
    if let Source::Store(store) = &cfg.source {
        check_options(cfg)?;
        if let Some(why) = store::not_a_store(store)? {
            return Err(JobError::Unfit {
                path: store.clone(),
                msg: format!("not a meshbands store ({why})"),
            });
        }
        let manifest = store::read_manifest(&StorePaths::new(store).manifest())?;
        let units = scheme::store_units(&manifest, cfg.import.units, store)?;
        // Scheme options may be left out: the store's record holds them.
        let (s, n, w) = scheme_on_store(
            true,
            store,
            &manifest,
            &cfg.scheme,
            cfg.tolerance,
            units,
            cfg.band_ask(),
        )?;
        notes.extend(w);
        check_bands(store, cfg.band_ask(), &s, n)?;
        return Ok(Plan {
            store: store.clone(),
            import: Step::Keep,
            scheme: Some((s, n)),
            notes,
        });
    }
    let store = cfg.out.join("store");
    let units = planned_units(cfg.import.units, &cfg.source);
    let (planned, w) = planned(cfg)?;
    notes.extend(w);
    if let Source::Mesh(mesh) = &cfg.source {
        check_mesh_path(mesh)?;
    }
    let (import, scheme) = match reuse::look(&store, &cfg.source, &cfg.import)? {
        reuse::Found::Nothing => (Step::Fresh, None),
        reuse::Found::Other { why } if cfg.force => {
            notes.push(format!(
                "{}: replacing the store there once the new one is complete ({why})",
                store.display()
            ));
            (Step::Replace, None)
        }
        reuse::Found::Other { why } => return Err(JobError::Occupied { path: store, why }),
        reuse::Found::Same(manifest) => {
            let (s, n, w) = resolve_on_mesh(&store, &manifest, &planned, cfg.band_ask(), units)?;
            notes.extend(w);
            match kept_decomposition(&store, &s, n, cfg.tolerance)? {
                Err(why) if cfg.force => {
                    notes.push(format!(
                        "{}: importing again, replacing the store once the new one is complete ({why})",
                        store.display()
                    ));
                    (Step::Replace, None)
                }
                Err(why) => return Err(JobError::Occupied { path: store, why }),
                Ok((s, n)) => {
                    notes.push(format!(
                        "{}: kept (imported from the same mesh with the same settings); decompose goes on from what it holds",
                        store.display()
                    ));
                    (Step::Keep, Some((s, n)))
                }
            }
        }
    };
    let scheme = match (scheme, planned) {
        (Some(known), _) => Some(known),
        (None, Planned::Known(s, n)) => Some((s, n)),
        (None, Planned::DefaultGaussian) => None,
    };
    Ok(Plan {
        store,
        import,
        scheme,
        notes,
    })
}

/// The checks of [`plan`] that read nothing (neither the mesh nor the
/// output directory); returns warnings for options that change nothing.
pub fn check_options(cfg: &JobConfig) -> Result<Vec<String>, JobError> {
    if let Some(mr) = cfg.files.smc_mr {
        bands::material::check_mr_percent(mr).map_err(JobError::Usage)?;
    }
    if matches!(cfg.source, Source::Store(_)) {
        if let Some(t) = cfg.threads {
            crate::check_threads(t).map_err(JobError::Usage)?;
        }
        let units = cfg.import.units.unwrap_or_default();
        let mut w = scheme::plan(&cfg.scheme, cfg.tolerance, units)?.1;
        w.extend(check_nesting(cfg)?);
        return Ok(w);
    }
    Ok(planned(cfg)?.1)
}

/// The nesting indices' own checks (order, not with `--band`), with
/// warnings for values off the preferred series.
fn check_nesting(cfg: &JobConfig) -> Result<Vec<String>, JobError> {
    cfg.nesting
        .check(&cfg.bands)
        .map_err(|e| JobError::Usage(e.to_string()))
}

/// The unit the store of a job importing `source` will have: `--units`
/// (`units`), else metres for an X3P file (its format fixes them), else
/// millimetres. The schedule is planned in it before the import, so that
/// `--cutoffs 0.025` on an X3P file is 25 um, as on any mesh, and not
/// 0.025 m; import itself checks the unit against the file.
pub(crate) fn planned_units(units: Option<LengthUnit>, source: &Source) -> LengthUnit {
    match (units, source) {
        (Some(u), _) => u,
        (None, Source::Mesh(m)) if import::is_x3p(m) => LengthUnit::M,
        (None, _) => LengthUnit::default(),
    }
}

/// What the options decide for a job that imports, checked with the bands.
fn planned(cfg: &JobConfig) -> Result<(Planned, Vec<String>), JobError> {
    if let Some(t) = cfg.threads {
        crate::check_threads(t).map_err(JobError::Usage)?;
    }
    if cfg.scheme.scheme == Some(SchemeKind::Gaussian)
        && cfg.import.boundary == crate::vocab::BoundaryPolicy::Rim
    {
        return Err(JobError::Usage(
            "--scheme gaussian has no length scale for --boundary rim rows; use --boundary fixed or free".into(),
        ));
    }
    let units = planned_units(cfg.import.units, &cfg.source);
    let (planned, mut w) = scheme::plan(&cfg.scheme, cfg.tolerance, units)?;
    w.extend(check_nesting(cfg)?);
    let store = cfg.out.join("store");
    match &planned {
        Planned::Known(Scheme::Relax { .. }, _) if cfg.nesting.is_asked() => {
            return Err(JobError::Usage(format!(
                "{} needs --scheme gaussian (relax levels have no cut-off to name)",
                cfg.nesting.first_option().expect("asked")
            )));
        }
        Planned::Known(s, n) => check_bands(&store, cfg.band_ask(), s, *n)?,
        Planned::DefaultGaussian => scheme::check_bands_before_mesh(&cfg.bands)?,
    }
    Ok((planned, w))
}

/// Refuses a mesh path that cannot be read before anything is written.
fn check_mesh_path(mesh: &Path) -> Result<(), JobError> {
    let meta = std::fs::metadata(mesh).map_err(|e| JobError::Import(ImportError::io(mesh, e)))?;
    if meta.is_dir() {
        return Err(JobError::Usage(format!(
            "{}: is a directory, not a mesh file",
            mesh.display()
        )));
    }
    Ok(())
}

/// How the kept store's levels go on when asked for as `scheme` to
/// `levels` ([`reuse::continued_decomposition`]), or why they cannot.
fn kept_decomposition(
    store: &Path,
    scheme: &Scheme,
    levels: u32,
    tolerance: Option<f64>,
) -> Result<Result<(Scheme, u32), String>, JobError> {
    let paths = StorePaths::new(store);
    if !paths.decomposition().exists() {
        return Ok(Ok((scheme.clone(), levels)));
    }
    let s = store::Store::open(store)?;
    let have = s.decomposition()?;
    // A re-banded store labels its levels apart from their numbers.
    let done = s.approx()?.map_or(0, |a| have.level_of_label(a.level));
    Ok(reuse::continued_decomposition(
        &have, done, scheme, levels, tolerance,
    ))
}

/// The scheme and levels on an imported mesh: what the options decided, or
/// gaussian's default schedule with the bands' limits; checked against the
/// bands, with warnings.
fn resolve_on_mesh(
    store: &Path,
    manifest: &Manifest,
    planned: &Planned,
    asked: BandAsk,
    units: LengthUnit,
) -> Result<(Scheme, u32, Vec<String>), JobError> {
    let mut warnings = Vec::new();
    let (s, n) = match planned {
        Planned::Known(s, n) => (s.clone(), *n),
        Planned::DefaultGaussian => {
            let (cutoffs, w) = scheme::default_schedule(manifest, units, asked, store)?;
            warnings.extend(w);
            let n = cutoffs.len() as u32;
            (Scheme::Gaussian { cutoffs, units }, n)
        }
    };
    if let Scheme::Relax { step } = s {
        warnings.extend(scheme::relax_levels_warning(manifest, step, n));
    }
    check_bands(store, asked, &s, n)?;
    Ok((s, n, warnings))
}

/// The scheme on an existing store: with no scheme option, what it was
/// decomposed with (gaussian: all its cut-offs; relax: the levels it has,
/// at least 32 unless `banding`); else what the options ask.
fn scheme_on_store(
    banding: bool,
    store: &Path,
    manifest: &Manifest,
    ask: &SchemeAsk,
    tolerance: Option<f64>,
    units: LengthUnit,
    asked: BandAsk,
) -> Result<(Scheme, u32, Vec<String>), JobError> {
    let paths = StorePaths::new(store);
    if ask.unasked() && paths.decomposition().exists() {
        let (_, w) = scheme::plan(ask, tolerance, units)?;
        let recorded = store::Store::open(store)?.decomposition()?.scheme;
        let n = match &recorded {
            Scheme::Gaussian { cutoffs, .. } => ask.levels.unwrap_or(cutoffs.len() as u32),
            // As many as it has: at least the default 32 for `decompose`;
            // a job banding a store adds none.
            Scheme::Relax { .. } => ask.levels.unwrap_or_else(|| {
                let done = store::Store::open(store)
                    .ok()
                    .and_then(|s| s.approx().ok().flatten())
                    .map_or(0, |a| a.level);
                match done {
                    0 => 32,
                    d if banding => d,
                    d => d.max(32),
                }
            }),
        };
        return Ok((recorded, n, w));
    }
    let (planned, mut w) = scheme::plan(ask, tolerance, units)?;
    let (s, n, w2) = resolve_on_mesh(store, manifest, &planned, asked, units)?;
    w.extend(w2);
    Ok((s, n, w))
}

/// What the bands step is asked for: band specs, or the ISO chain's
/// nesting indices.
#[derive(Clone, Copy)]
pub(crate) struct BandAsk<'a> {
    pub bands: &'a [String],
    pub nesting: &'a Nesting,
}

/// Refuses bands that the decomposition `scheme` to `levels`, with the
/// cut-offs the bands add, cannot give, and nesting indices on a scheme
/// without a schedule.
fn check_bands(store: &Path, asked: BandAsk, scheme: &Scheme, levels: u32) -> Result<(), JobError> {
    if let (Scheme::Relax { .. }, Some(option)) = (scheme, asked.nesting.first_option()) {
        let option = option.to_string();
        return Err(JobError::spec(
            store,
            SpecError::NestingNeedsSchedule { option },
        ));
    }
    // A wavelength limit the schedule lacks is added by the bands step
    // (the heat kernel's semigroup), so it is checked as if added.
    bands::resolve_bands_adding(asked.bands, levels, Schedule::of(scheme, levels).as_ref())
        .map_err(|e| JobError::spec(store, e))?;
    Ok(())
}

/// Runs the job that `plan` checked.
pub fn execute(
    cfg: &JobConfig,
    plan: Plan,
    progress: &dyn Progress,
) -> Result<JobReport, JobError> {
    for n in &plan.notes {
        progress.note(n);
    }
    let store = plan.store.clone();
    std::fs::create_dir_all(&cfg.out).map_err(|e| JobError::io(&cfg.out, e))?;
    let imported = plan.import != Step::Keep;
    if imported {
        let icfg = ImportConfig {
            force: plan.import == Step::Replace,
            threads: cfg.threads,
            ..cfg.import.clone()
        };
        match &cfg.source {
            Source::Mesh(mesh) => {
                import::import(mesh, &store, &icfg, progress)?;
            }
            Source::Builtin => {
                progress
                    .note("no mesh given: using the built-in textured saddle (paper section 6.1)");
                let s = crate::synth::builtin();
                import::import_mesh(
                    &s.mesh,
                    Path::new(reuse::BUILTIN_SOURCE),
                    "synth",
                    0,
                    &store,
                    &icfg,
                    progress,
                )?;
            }
            Source::Store(_) => unreachable!("a store is never imported"),
        }
    }
    let (scheme, levels) = match plan.scheme {
        Some(known) => known,
        None => {
            let manifest = store::read_manifest(&StorePaths::new(&store).manifest())?;
            let units = scheme::store_units(&manifest, cfg.import.units, &store)?;
            let planned = Planned::DefaultGaussian;
            let (s, n, w) = resolve_on_mesh(&store, &manifest, &planned, cfg.band_ask(), units)?;
            for n in &w {
                progress.note(n);
            }
            (s, n)
        }
    };
    if imported && let Scheme::Relax { step } = scheme {
        let manifest = store::read_manifest(&StorePaths::new(&store).manifest())?;
        if let Some(w) = scheme::relax_levels_warning(&manifest, step, levels) {
            progress.note(&w);
        }
    }
    let dcfg = DecomposeConfig {
        levels,
        threads: cfg.threads,
        chunk_rows: DEFAULT_CHUNK_ROWS,
        scheme,
        tolerance: cfg.tolerance,
    };
    let decompose = decompose_logged(&store, &dcfg, progress)?;
    let bcfg = BandsConfig {
        bands: cfg.bands.clone(),
        nesting: cfg.nesting,
        threads: cfg.threads,
        end_effects: cfg.end_effects,
        command_line: None,
        ..cfg.files.clone()
    };
    let (summary, removed) = band(&store, &cfg.out, &bcfg, progress)?;
    Ok(JobReport {
        store,
        imported,
        decompose,
        summary,
        removed,
    })
}

/// [`plan`] and [`execute`].
pub fn run(cfg: &JobConfig, progress: &dyn Progress) -> Result<JobReport, JobError> {
    let p = plan(cfg)?;
    execute(cfg, p, progress)
}

/// What `decompose STORE` is asked for.
#[derive(Debug, Clone, Default)]
pub struct DecomposeAsk {
    pub scheme: SchemeAsk,
    pub tolerance: Option<f64>,
    /// The unit cut-offs are read in, for a store that records none.
    pub units: Option<LengthUnit>,
    pub threads: Option<usize>,
    pub chunk_rows: usize,
}

/// Decomposes a store as asked, after checking every option; with no
/// scheme option on a store already decomposed, its recorded scheme, so a
/// resume or a no-op needs no flags again.
pub fn decompose(
    store: &Path,
    ask: &DecomposeAsk,
    progress: &dyn Progress,
) -> Result<DecomposeReport, JobError> {
    if let Some(t) = ask.threads {
        crate::check_threads(t).map_err(JobError::Usage)?;
    }
    if ask.chunk_rows == 0 {
        return Err(JobError::Usage("--chunk-rows must be at least 1".into()));
    }
    // The options alone first, so a wrong one is a usage error whatever the
    // store holds.
    scheme::plan(&ask.scheme, ask.tolerance, ask.units.unwrap_or_default())?;
    let manifest = store::read_manifest(&StorePaths::new(store).manifest())?;
    let units = scheme::store_units(&manifest, ask.units, store)?;
    let (scheme, levels, notes) = scheme_on_store(
        false,
        store,
        &manifest,
        &ask.scheme,
        ask.tolerance,
        units,
        BandAsk {
            bands: &[],
            nesting: &Nesting::default(),
        },
    )?;
    for n in &notes {
        progress.note(n);
    }
    let cfg = DecomposeConfig {
        levels,
        threads: ask.threads,
        chunk_rows: ask.chunk_rows,
        scheme,
        tolerance: ask.tolerance,
    };
    decompose_logged(store, &cfg, progress)
}

/// Decomposes and reports the line `decompose` prints.
fn decompose_logged(
    store: &Path,
    cfg: &DecomposeConfig,
    progress: &dyn Progress,
) -> Result<DecomposeReport, JobError> {
    let t0 = Instant::now();
    let r = relax::decompose(store, cfg, progress)?;
    progress.note(&describe_decompose(store, &r, t0.elapsed().as_secs_f64()));
    if r.passes != r.computed.len() as u64 && !r.computed.is_empty() {
        let secs = t0.elapsed().as_secs_f64();
        progress.note(&format!(
            "{} passes over the operator: {:.1} M vertex-passes/s",
            r.passes,
            r.passes as f64 * r.vertices as f64 / secs / 1e6
        ));
    }
    Ok(r)
}

/// The line that says what a decompose did.
fn describe_decompose(store: &Path, r: &DecomposeReport, secs: f64) -> String {
    if r.computed.is_empty() {
        return format!(
            "{}: already decomposed to {} levels; nothing to do",
            store.display(),
            r.levels
        );
    }
    let vl = r.computed.len() as f64 * r.vertices as f64;
    let bytes: u64 = r.computed.iter().map(|c| c.2).sum();
    format!(
        "decomposed {} to {} levels ({} computed{}) in {:.2} s: {:.1} M vertex-levels/s, {:.2} bytes per vertex per level",
        store.display(),
        r.levels,
        r.computed.len(),
        if r.replayed > 0 {
            format!(", {} replayed after an interrupted run", r.replayed)
        } else {
            String::new()
        },
        secs,
        vl / secs / 1e6,
        bytes as f64 / vl.max(1.0)
    )
}

/// `bands` into `out`, then removes the band files an earlier run wrote
/// there (as its `summary.json` lists them) that this one did not; returns
/// the summary and the names removed.
pub fn band(
    store: &Path,
    out: &Path,
    cfg: &BandsConfig,
    progress: &dyn Progress,
) -> Result<(Summary, Vec<String>), JobError> {
    let earlier = reuse::earlier_band_files(out);
    let s = bands::bands(store, out, cfg, progress).map_err(|e| match e {
        BandsError::Spec(s) => JobError::spec(store, s),
        other => JobError::Bands(other),
    })?;
    if !s.unused_levels.is_empty() {
        progress.note(&format!(
            "levels used by no band: {}",
            compact_levels(&s.unused_levels)
        ));
    }
    let now: Vec<String> = s.bands.iter().filter_map(|b| b.file.clone()).collect();
    let removed = reuse::remove_stale_bands(out, &earlier, &now)?;
    if !removed.is_empty() {
        progress.note(&format!(
            "removed {} from {}: band{} of an earlier run no longer asked for",
            removed.join(", "),
            out.display(),
            if removed.len() == 1 { "" } else { "s" }
        ));
    }
    Ok((s, removed))
}

/// Levels in the spec's compact form (`1-2+5`).
pub fn compact_levels(levels: &[u32]) -> String {
    bands::Band {
        name: String::new(),
        levels: levels.to_vec(),
        approx: false,
    }
    .spec()
}

/// The boundary policy when none is asked: fixed for positions (measured
/// to distort the form least), free for heights over a reference and for a
/// scalar field, which have no rim pull to stop.
pub fn default_boundary(field: bool, reference: bool) -> crate::vocab::BoundaryPolicy {
    use crate::vocab::BoundaryPolicy;
    // A fixed rim keeps its roughness in every band; for positions that
    // is the lesser evil (free pulls the rim inward), for a scalar height
    // it is the only one.
    if field || reference {
        BoundaryPolicy::Free
    } else {
        BoundaryPolicy::Fixed
    }
}

impl JobConfig {
    /// The store the job bands: a store source's own, else `OUT/store`.
    pub fn store(&self) -> PathBuf {
        match &self.source {
            Source::Store(s) => s.clone(),
            Source::Mesh(_) | Source::Builtin => self.out.join("store"),
        }
    }

    fn band_ask(&self) -> BandAsk<'_> {
        BandAsk {
            bands: &self.bands,
            nesting: &self.nesting,
        }
    }

    /// The settings that decide the job's outputs, in a fixed order (for a
    /// record to compare later runs with): not the source, the output
    /// directory, threads, memory or temporary directory. The nesting
    /// indices are there only when given, so that the settings of a job
    /// without them are what they were before they existed.
    pub fn settings(&self) -> serde_json::Value {
        let i = &self.import;
        let s = &self.scheme;
        let mut v = serde_json::json!({
            "source": match self.source {
                Source::Mesh(_) => "mesh",
                Source::Builtin => "builtin",
                Source::Store(_) => "store",
            },
            "field": i.field,
            "reference": i.reference.map(|r| r.name()),
            "weights": i.weights.name(),
            "areas": i.areas.name(),
            "boundary": i.boundary.name(),
            "weld": format!("{:?}", i.weld).to_lowercase(),
            "order": format!("{:?}", i.order).to_lowercase(),
            "units": i.units.unwrap_or_default().symbol(),
            "scheme": s.scheme,
            "step": s.step,
            "cutoffs": s.cutoffs.iter().map(Length::to_string).collect::<Vec<_>>(),
            "levels": s.levels,
            "tolerance": self.tolerance,
            "bands": self.bands,
            "end_effects": format!("{:?}", self.end_effects).to_lowercase(),
        });
        let n = &self.nesting;
        for (key, mm) in [
            ("lambda_s", n.lambda_s),
            ("lambda_c", n.lambda_c),
            ("lambda_f", n.lambda_f),
        ] {
            if let Some(mm) = mm {
                // Every digit: the record tells runs apart by it.
                v[key] = format!("{mm}mm").into();
            }
        }
        // Likewise only when given: they change summary.json, not a band file.
        if let Some(c) = &self.files.smr_c {
            v["smr_c"] = c.to_string().into();
        }
        if let Some(mr) = self.files.smc_mr {
            v["smc_mr"] = mr.into();
        }
        v
    }
}
