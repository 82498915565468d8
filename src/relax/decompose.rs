//! `decompose`: the bookkeeping of levels around the streamed pass — where to
//! start, resuming, replaying, the pipeline from compute to disk.
//!
//! The stored details define the approximations: `M_k = M_{k-1} − d_k`,
//! bitwise (see [`super::pass::undo_rows`]). So work buffers are scratch: a
//! run that was killed resumes from the newest durable approximation
//! (`approx.mb`, or the input) by replaying the detail files after it, and
//! reaches the same bits an uninterrupted run would have had.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crossbeam_channel::bounded;
use rayon::prelude::*;

use super::gauss;
use super::pass::{relax_rows, undo_rows};
use crate::progress::Progress;
use crate::store::codec::Codec;
use crate::store::level::{
    EncodedFrame, FRAME_BLOCK, FrameEncoder, LevelFile, LevelShape, LevelWriter, SealedLevel,
};
use crate::store::lock::lock_store;
use crate::store::work::{ScratchValues, WorkBuffers};
use crate::store::{
    AlignedBytes, Decomposition, LevelLayout, Store, StoreError, ValuesFile, write_decomposition,
};
use crate::vocab::{LengthUnit, Scheme};

/// Rows per compressed frame: a store constant recorded in `decomp.mb`, so
/// level files are byte-identical whatever chunk size or thread count made them.
pub const FRAME_ROWS: u64 = 65536;
/// Default rows per parallel task inside a frame.
pub const DEFAULT_CHUNK_ROWS: usize = 8192;

#[derive(Debug, Clone)]
pub struct DecomposeConfig {
    pub levels: u32,
    /// Worker threads, at most [`crate::max_threads`]; `None` uses every core.
    pub threads: Option<usize>,
    pub chunk_rows: usize,
    pub scheme: Scheme,
    /// Quantise details so that every band stays within this absolute error
    /// of the lossless result; `None` keeps every bit (or, on a store already
    /// decomposed, what it was decomposed with).
    pub tolerance: Option<f64>,
}

impl Default for DecomposeConfig {
    fn default() -> Self {
        DecomposeConfig {
            levels: 32,
            threads: None,
            chunk_rows: DEFAULT_CHUNK_ROWS,
            scheme: Scheme::Relax { step: 1.0 },
            tolerance: None,
        }
    }
}

/// A level a re-band inserted (`reband.rs`).
#[derive(Debug, Clone, Default)]
pub struct Inserted {
    /// Its cut-off, mesh units.
    pub cutoff: f64,
    /// Its level, once inserted (the levels above it moved up by one).
    pub level: u32,
    pub passes: u64,
    pub secs: f64,
}

#[derive(Debug, Clone, Default)]
pub struct DecomposeReport {
    /// Levels in the store after this run.
    pub levels: u32,
    /// The level the run started from (0 = the input).
    pub resumed_from: u32,
    /// Levels whose detail files were already there and were replayed.
    pub replayed: u32,
    /// Levels computed by this run, with their seconds and file bytes.
    pub computed: Vec<(u32, f64, u64)>,
    pub vertices: u64,
    pub width: u32,
    /// Streamed passes over the operator this run made (one per relax
    /// level; a Gaussian level makes one per Chebyshev term).
    pub passes: u64,
    /// Levels of new cut-offs inserted between stored ones, in order.
    pub inserted: Vec<Inserted>,
}

#[derive(Debug, thiserror::Error)]
pub enum DecomposeError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{}: {msg}", path.display())]
    Conflict { path: PathBuf, msg: String },
    #[error("{}: {msg}", path.display())]
    Threads { path: PathBuf, msg: String },
    /// Stopped at a safe point because [`Progress::interrupted`] said so:
    /// the detail files of levels up to `levels` are durable, the work
    /// buffers kept for the next run to resume from.
    #[error("{}: interrupted with levels up to {levels} durable", path.display())]
    Interrupted { path: PathBuf, levels: u32 },
    /// Stopped at a safe point before the level of cut-off `cutoff_mm` was
    /// recorded: the store is as it was before it (with the cut-offs the
    /// run inserted earlier).
    #[error("{}: interrupted before cut-off {cutoff_mm} mm was inserted", path.display())]
    RebandInterrupted { path: PathBuf, cutoff_mm: f64 },
}

/// Decomposes (or resumes, or extends) the store at `root` to `cfg.levels` levels.
///
/// Three steps: `plan` makes every check and writes nothing, so a refused
/// call leaves the store as it was; `replay` restores the resume point
/// from what a killed run left; `compute_levels` runs the level pipeline.
pub fn decompose(
    root: &Path,
    cfg: &DecomposeConfig,
    progress: &dyn Progress,
) -> Result<DecomposeReport, DecomposeError> {
    let _lock = lock_store(&Store::open(root)?.paths.root)?;
    // An `import --force` holds the old store's lock until its new store is
    // in place, so the store opened to find the lock may be the old one;
    // opened again, it is the one the lock guards.
    let store = Store::open(root)?;
    let (_, pool) = crate::thread_pool(cfg.threads).map_err(|msg| DecomposeError::Threads {
        path: root.to_path_buf(),
        msg,
    })?;
    pool.install(|| {
        if let Some(rb) = super::reband::planned(&store, cfg)? {
            return super::reband::run(&store, cfg, rb, progress);
        }
        let plan = plan(&store, cfg)?;
        execute(&store, cfg, plan, progress)
    })
}

/// The store files a decompose reads (the operator, the input values, the
/// faces and order for the form's geometry).
pub(super) const DECOMPOSE_READS: [&str; 7] = [
    "csr.mb",
    "geom.mb",
    "values.mb",
    "positions.mb",
    "reference.mb",
    "order.mb",
    "faces.mb",
];

/// What a decompose will do, decided before anything is written.
pub(super) struct Plan {
    /// The decomposition the store records now, if any.
    recorded: Option<Decomposition>,
    /// The decomposition the store will record.
    decomp: Decomposition,
    /// Whether `decomp.mb` must be written (new, or a longer schedule).
    record: bool,
    /// A Gaussian scheme's spectral bound, if checking the scheme computed it.
    bound: Option<f64>,
    /// `approx.mb`, if it is a level of this store.
    approx: Option<ValuesFile>,
    approx_level: u32,
    /// Detail files `approx_level+1..=have` are present and of this store.
    have: u32,
    codec: Codec,
}

/// Every check of a decompose, in the store's terms, before any write.
pub(super) fn plan(store: &Store, cfg: &DecomposeConfig) -> Result<Plan, DecomposeError> {
    let paths = &store.paths;
    if cfg.levels == 0 {
        return Err(DecomposeError::Conflict {
            path: paths.root.clone(),
            msg: "--levels must be at least 1".into(),
        });
    }
    let dpath = paths.decomposition();
    let mut bound = None;
    let recorded = dpath.exists().then(|| store.decomposition()).transpose()?;
    let (decomp, record) = match &recorded {
        Some(existing) => {
            let mut wanted = check_against_recorded(&dpath, existing, cfg)?;
            wanted.extend_layout(wanted.next_free_file(&paths.detail_files()));
            let record = wanted != *existing;
            if record {
                refuse_quantised_extension(&dpath, existing)?;
                bound = check_scheme(store, &wanted.scheme, cfg.levels)?;
            }
            (wanted, record)
        }
        None => {
            bound = check_scheme(store, &cfg.scheme, cfg.levels)?;
            let d = Decomposition {
                scheme: cfg.scheme.clone(),
                frame_rows: FRAME_ROWS,
                tolerance: cfg.tolerance,
                layout: LevelLayout::default(),
            };
            (d, true)
        }
    };
    let width = store.width();
    // approx.mb is durable and self-sufficient: levels below it may even have
    // been deleted. Detail files after it (from a killed run) are replayed.
    let approx = store.approx()?;
    let approx_level = approx
        .as_ref()
        .map_or(0, |a| decomp.level_of_label(a.level));
    if approx.is_some() && cfg.levels > approx_level {
        refuse_quantised_extension(&dpath, &decomp)?;
    }
    // Only the files of the recorded schedule can hold a killed run's
    // levels: one beyond it is an interrupted re-band's, not a level.
    let have = contiguous_levels(
        store,
        recorded.as_ref().unwrap_or(&decomp),
        approx_level,
        width,
    );
    // A killed quantised run must resume with its own level count: its
    // levels are rounded to 2T/N for that N, and mixing steps would break
    // the bound of T per band.
    if let Some(t) = decomp.tolerance
        && approx.is_none()
        && have > 0
    {
        let first = store.level_file(&decomp, 1)?;
        if let Codec::Quantized { step } = first.shape.codec {
            let want = 2.0 * t / cfg.levels as f64;
            if (step - want).abs() > 1e-12 * want {
                return Err(DecomposeError::Conflict {
                    path: first.path().to_path_buf(),
                    msg: format!(
                        "this quantised decomposition was started with --levels {}; resume it with that many levels",
                        (2.0 * t / step).round()
                    ),
                });
            }
        }
    }
    if approx_level > cfg.levels {
        return Err(DecomposeError::Conflict {
            path: paths.approx(),
            msg: format!(
                "store already has {approx_level} levels; ask for --levels {approx_level} or more (bands can use any subset)"
            ),
        });
    }
    if approx_level < cfg.levels {
        // What the levels are computed from is checked before it is used.
        store.verify(&DECOMPOSE_READS)?;
    }
    let codec = match decomp.tolerance {
        None => Codec::Lossless,
        // Each level's error is at most step/2 and a band sums at most
        // `levels` of them: step = 2T / levels keeps every band within T.
        Some(t) => Codec::Quantized {
            step: 2.0 * t / cfg.levels as f64,
        },
    };
    if let Some(t) = decomp.tolerance
        && approx_level < cfg.levels
    {
        let base = approx
            .as_ref()
            .map_or(store.values.values(), |a| a.values());
        check_tolerance(store, t, cfg.levels, base)?;
    }
    Ok(Plan {
        recorded,
        decomp,
        record,
        bound,
        approx,
        approx_level,
        have,
        codec,
    })
}

/// The decomposition a store decomposed before will record if `cfg` runs
/// on it: the same, or a Gaussian schedule extended by longer cut-offs.
/// Anything else is refused.
fn check_against_recorded(
    dpath: &Path,
    existing: &Decomposition,
    cfg: &DecomposeConfig,
) -> Result<Decomposition, DecomposeError> {
    let mut wanted = existing.clone();
    if let (
        Scheme::Gaussian {
            cutoffs: have,
            units: hu,
        },
        Scheme::Gaussian {
            cutoffs: want,
            units: wu,
        },
    ) = (&existing.scheme, &cfg.scheme)
        && hu == wu
        && want.len() > have.len()
        && want.starts_with(have)
    {
        wanted.scheme = cfg.scheme.clone();
    }
    if wanted.scheme != cfg.scheme {
        return Err(DecomposeError::Conflict {
            path: dpath.to_path_buf(),
            msg: format!(
                "store was decomposed with {}, not {}; import again to decompose differently",
                existing.scheme, cfg.scheme
            ),
        });
    }
    if cfg.tolerance.is_some() && cfg.tolerance != existing.tolerance {
        return Err(DecomposeError::Conflict {
            path: dpath.to_path_buf(),
            msg: format!(
                "store was decomposed with tolerance {:?}, not {:?}; import again to change it",
                existing.tolerance, cfg.tolerance
            ),
        });
    }
    Ok(wanted)
}

/// Carries out a plan: records the decomposition, replays what a killed
/// run left, computes the remaining levels and makes the last one
/// `approx.mb`.
pub(super) fn execute(
    store: &Store,
    cfg: &DecomposeConfig,
    plan: Plan,
    progress: &dyn Progress,
) -> Result<DecomposeReport, DecomposeError> {
    let paths = &store.paths;
    std::fs::create_dir_all(paths.levels()).map_err(|e| StoreError::io(paths.levels(), e))?;
    // Leftovers are files the recorded layout names for no level, removed
    // before a longer schedule could give their numbers a level.
    tidy_levels(
        store,
        plan.recorded.as_ref().unwrap_or(&plan.decomp),
        progress,
    );
    if plan.record {
        write_decomposition(&paths.decomposition(), &plan.decomp, store.id)?;
    }
    let (n, width) = (store.vertex_count(), store.width());
    let mut report = DecomposeReport {
        levels: cfg.levels,
        resumed_from: plan.approx_level,
        vertices: n as u64,
        width: width as u32,
        ..Default::default()
    };
    if plan.approx_level == cfg.levels {
        // A run killed after approx.mb but before form.mb left it stale.
        let label = plan.decomp.label_of(plan.approx_level);
        if let Some(a) = &plan.approx
            && crate::geometry::open_form_geometry(store, label).is_none()
        {
            crate::geometry::write_form_geometry(store, a.values(), label)?;
        }
        return Ok(report);
    }
    let mut work = WorkBuffers::open(
        paths,
        n,
        width,
        plan.have,
        store.id,
        plan.decomp.layout.inserted,
    )?;
    let base: &[f64] = match &plan.approx {
        Some(a) => a.values(),
        None => store.values.values(),
    };
    let start = replay(
        store,
        &plan,
        cfg.levels,
        &mut work,
        base,
        &mut report,
        progress,
    )?;
    store.advise_sequential();
    let op = LevelOp::new(store, &plan.decomp.scheme, plan.bound)?;
    if let LevelOp::Gaussian { scale, .. } = &op {
        let capped = scale.capped_rows();
        if capped > 0 {
            progress.note(&format!(
                "{capped} rows have a Laplace-Beltrami scale above {} / mean edge² (slivers or near-duplicate vertices) and diffuse at that cap",
                gauss::SCALE_CAP
            ));
        }
    }
    let run = LevelRun {
        store,
        op: &op,
        decomp: &plan.decomp,
        codec: plan.codec,
        start,
        levels: cfg.levels,
        quantised: plan.decomp.tolerance.is_some(),
        chunk_rows: cfg.chunk_rows,
        progress,
    };
    let computed = compute_levels(&run, &mut work, base, &mut report)?;
    let sizes: Vec<u64> = computed
        .iter()
        .map(|&(l, _)| std::fs::metadata(paths.level(run.shape(l).level)).map_or(0, |m| m.len()))
        .collect();
    report.computed = computed
        .iter()
        .zip(sizes)
        .map(|(&(l, t), b)| (l, t, b))
        .collect();
    // The last approximation becomes approx.mb: its work header also reads
    // as a values file of its level, synced before the rename, so approx.mb
    // is always a complete, durable level.
    work.into_approx(paths)?;
    report.levels = cfg.levels;
    Ok(report)
}

/// Restores the resume point: the newest of `approx.mb` (or the input) and
/// a work buffer that holds a finished level; then, for lossless details,
/// which define the chain, replays the detail files after it that a killed
/// run left. Quantised details do not define it: those levels are
/// recomputed (to the same bits). Returns the level to continue from.
fn replay(
    store: &Store,
    plan: &Plan,
    levels: u32,
    work: &mut WorkBuffers,
    base: &[f64],
    report: &mut DecomposeReport,
    progress: &dyn Progress,
) -> Result<u32, DecomposeError> {
    let start = work.resume_above(plan.approx_level);
    report.resumed_from = start;
    if plan.decomp.tolerance.is_some() {
        return Ok(start);
    }
    for level in start + 1..=plan.have.min(levels) {
        if progress.interrupted() {
            return Err(DecomposeError::Interrupted {
                path: store.paths.root.clone(),
                levels: plan.have,
            });
        }
        let lf = store.level_file(&plan.decomp, level)?;
        let (slot, prev, next) = work.next(base);
        undo_level(&lf, prev, next)?;
        let crc = crc32fast::hash(bytemuck::cast_slice(&next[..]));
        work.finish(slot, level, crc);
        report.replayed += 1;
    }
    Ok(start + report.replayed)
}

/// `next = prev − d` for the detail `d` of level file `lf`, frames in
/// parallel: the level after `prev`, bitwise as it was computed (lossless
/// details).
pub(super) fn undo_level(lf: &LevelFile, prev: &[f64], next: &mut [f64]) -> Result<(), StoreError> {
    let width = lf.shape.width as usize;
    let frame_len = lf.shape.frame_rows as usize * width;
    next.par_chunks_mut(frame_len)
        .enumerate()
        .try_for_each_init(Vec::new, |detail, (f, out)| {
            let at = f * frame_len;
            detail.resize(out.len(), 0.0);
            lf.read_frame(f, detail)?;
            undo_rows(&prev[at..at + out.len()], detail, out);
            Ok(())
        })
}

/// What [`compute_levels`] computes: levels `start+1..=levels` of `op`.
struct LevelRun<'a> {
    store: &'a Store,
    op: &'a LevelOp<'a>,
    /// The decomposition being computed: its frame size, and the file of
    /// each level.
    decomp: &'a Decomposition,
    codec: Codec,
    start: u32,
    levels: u32,
    /// Quantised details: a level's buffer is overwritten only once the
    /// level after it is durable.
    quantised: bool,
    chunk_rows: usize,
    progress: &'a dyn Progress,
}

impl LevelRun<'_> {
    /// The shape of level `level`'s file (named by its file number).
    fn shape(&self, level: u32) -> LevelShape {
        LevelShape {
            level: self
                .decomp
                .file_of(level)
                .expect("checked against the schedule"),
            rows: self.store.vertex_count() as u64,
            width: self.store.width() as u32,
            frame_rows: self.decomp.frame_rows,
            codec: self.codec,
        }
    }
}

/// The level pipeline, the same for every scheme: rayon computes and
/// encodes each level's frames ([`Pipeline::stream`]); one writer thread
/// appends them to the level file and finishes each file (fsync, rename)
/// while the next level computes. Returns each computed level's seconds.
fn compute_levels(
    run: &LevelRun<'_>,
    work: &mut WorkBuffers,
    base: &[f64],
    report: &mut DecomposeReport,
) -> Result<Vec<(u32, f64)>, DecomposeError> {
    let store = run.store;
    let paths = &store.paths;
    let (n, width) = (store.vertex_count(), store.width());
    let (pipe, writer_ends, done_rx) = Pipeline::new(width, run.chunk_rows, run.progress);
    let mut terms = match run.op {
        LevelOp::Relax { .. } => Vec::new(),
        LevelOp::Gaussian { .. } => chebyshev_terms(store, n * width)?,
    };
    // When the work buffers are more than the page cache lets stay dirty,
    // it writes them back anyway, throttling the level being written; a
    // finished level's buffer is then better written back at once, while
    // the next two levels only read it. Smaller buffers are overwritten
    // before writeback would reach them, and are left alone.
    let write_back_early =
        crate::store::dirty_background_bytes().is_some_and(|limit| work.bytes() > limit);
    let csr = store.csr()?;
    let mut passes = 0u64;
    let levels = run.levels;
    type Computed = (Vec<(u32, f64)>, u32);
    let computed: Result<Computed, StoreError> = std::thread::scope(|s| {
        let writer = s.spawn(move || writer_ends.run());
        let mut secs: Vec<(u32, f64)> = Vec::new();
        let mut committed = run.start;
        // The last level handed whole to the writer: durable once it is joined.
        let mut ended = run.start;
        let report_done = |l: u32, bytes: u64, secs: &[(u32, f64)]| {
            run.progress
                .level_done(l, levels, secs[(l - run.start - 1) as usize].1, bytes);
        };
        for level in run.start + 1..=levels {
            // With quantised details the exact approximations exist only in
            // the work buffers: the buffer about to be overwritten holds
            // M_{level-3}, so levels up to level-2 must be durable first; a
            // resume then always finds the buffer of its last durable level.
            while run.quantised && committed + 2 < level {
                match done_rx.recv() {
                    Ok((l, bytes)) => {
                        committed = l;
                        report_done(l, bytes, &secs);
                    }
                    Err(_) => break,
                }
            }
            if run.progress.interrupted() {
                break;
            }
            let t0 = Instant::now();
            let sh = run.shape(level);
            let (slot, prev, next) = work.next(base);
            let lw = match LevelWriter::create(&paths.level(sh.level), sh, store.id) {
                Ok(w) => w,
                Err(e) => {
                    drop(pipe);
                    let _ = writer.join();
                    return Err(e);
                }
            };
            if pipe.tx.send(ToWriter::Begin(Box::new(lw), level)).is_err() {
                break;
            }
            let streamed = match run.op {
                LevelOp::Relax { step } => {
                    passes += 1;
                    run.progress.level_start(level, levels, sh.frame_count());
                    let step = *step;
                    pipe.stream(sh, prev, next, &|r0, o, d| match width {
                        3 => relax_rows::<3>(&csr, prev, step, r0, o, d),
                        _ => relax_rows::<1>(&csr, prev, step, r0, o, d),
                    })
                }
                LevelOp::Gaussian {
                    scale,
                    bound,
                    cutoffs,
                    units,
                } => {
                    let from = if level == 1 {
                        0.0
                    } else {
                        cutoffs[level as usize - 2]
                    };
                    let step = GaussStep::between(scale, *bound, from, cutoffs[level as usize - 1]);
                    let terms_m = step.passes();
                    passes += terms_m as u64;
                    // The bound is an eigenvalue of the Laplace-Beltrami
                    // operator: per unit length squared.
                    run.progress.note(&format!(
                        "level {level}: cut-off {}, {terms_m} passes (spectral bound {bound:.4e} per {}²)",
                        units.show(cutoffs[level as usize - 1]),
                        units.symbol()
                    ));
                    run.progress
                        .level_start(level, levels, sh.frame_count() * terms_m);
                    pipe.gaussian(&step, &mut terms, sh, prev, next)
                }
            };
            let Some(crc) = streamed else {
                break;
            };
            if pipe.tx.send(ToWriter::End).is_err() {
                break;
            }
            ended = level;
            work.finish(slot, level, crc);
            if write_back_early {
                work.start_writeback(slot);
            }
            secs.push((level, t0.elapsed().as_secs_f64()));
            for (l, bytes) in done_rx.try_iter() {
                committed = l;
                report_done(l, bytes, &secs);
            }
        }
        drop(pipe);
        // The form's normals and areas, once per decomposition rather than
        // per `bands` run, computed while the writer finishes the last
        // level; written before approx.mb so that a finished store always
        // has them (a kill in between is repaired by the next decompose).
        let form = work.current().filter(|_| ended == levels).map(|last| {
            crate::geometry::write_form_geometry(store, last, run.decomp.label_of(levels))
        });
        // A failed send above means the writer stopped on an error: this
        // join returns it.
        writer.join().expect("level writer thread panicked")?;
        form.transpose()?;
        for (l, bytes) in done_rx.try_iter() {
            report_done(l, bytes, &secs);
        }
        Ok((secs, ended))
    });
    report.passes = passes;
    let (secs, ended) = computed?;
    // The writer stopped on no error, so the loop stopped to be interrupted.
    if ended < levels {
        return Err(DecomposeError::Interrupted {
            path: paths.root.clone(),
            levels: ended,
        });
    }
    Ok(secs)
}

/// Messages (frames, level starts and ends) queued for the writer, and
/// frame buffers kept for reuse. Room for many frames (about 1 MB each,
/// lossless) lets computing run on through the disk's stalls; twice as many
/// took the same time and raised the peak anonymous memory past 128 MiB.
const FRAMES_QUEUED: usize = 32;

/// Refuses a tolerance so small that quantised details would not fit the
/// integers they are stored as (or that is not a positive number).
fn check_tolerance(
    store: &Store,
    t: f64,
    levels: u32,
    values: &[f64],
) -> Result<(), DecomposeError> {
    let width = store.width();
    let mut range = 0.0f64;
    for c in 0..width {
        let (lo, hi) = values[c..]
            .iter()
            .step_by(width)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
        range = range.max(hi - lo);
    }
    let step = 2.0 * t / levels as f64;
    // A detail is a difference of convex combinations, so |d| <= range.
    if !(t.is_finite() && t > 0.0) || range / step >= 2f64.powi(51) {
        return Err(DecomposeError::Conflict {
            path: store.paths.root.clone(),
            msg: format!(
                "--tolerance {t} is not usable: it must be positive and above {:.3e} for values spanning {range:.3e} over {levels} levels",
                range * levels as f64 / 2f64.powi(52)
            ),
        });
    }
    Ok(())
}

/// Removes what killed runs left in `levels/` (see the two functions it
/// calls) and says so; safe because we hold the store's lock, so no other
/// writer exists.
pub(super) fn tidy_levels(store: &Store, decomp: &Decomposition, progress: &dyn Progress) {
    let levels = store.paths.levels();
    let (bytes, files) = remove_stale_temporaries(&levels);
    if files > 0 {
        progress.note(&format!(
            "removed {files} temporary files ({:.1} MB) left by a killed decompose in {}",
            bytes as f64 / 1e6,
            levels.display()
        ));
    }
    let (bytes, files) = remove_leftover_details(store, decomp);
    if files > 0 {
        progress.note(&format!(
            "removed {files} detail files ({:.1} MB) of no level, left by an interrupted re-band in {}",
            bytes as f64 / 1e6,
            levels.display()
        ));
    }
}

/// Removes the detail files of a `gaussian` store that `decomp` gives to
/// no level: an interrupted re-band's, written before it recorded them or
/// replaced after. (A `relax` decomposition names no bound, and every file
/// may be a killed run's level.) Returns the bytes removed and how many
/// files.
fn remove_leftover_details(store: &Store, decomp: &Decomposition) -> (u64, usize) {
    let mut removed = (0, 0);
    if decomp.scheduled_levels().is_none() {
        return removed;
    }
    for file in store.paths.detail_files() {
        if decomp.level_of_file(file).is_some() {
            continue;
        }
        let path = store.paths.level(file);
        let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
        if std::fs::remove_file(&path).is_ok() {
            removed.0 += bytes;
            removed.1 += 1;
        }
    }
    if removed.1 > 0 {
        crate::store::sync_dir(&store.paths.decomposition());
    }
    removed
}

/// Removes temporary files a killed run left in `levels/` (level and form
/// files being written, Chebyshev scratch caught between its creation and
/// unlinking). The work buffers are not temporaries: they are what a
/// resume starts from. Returns the bytes removed and how many files.
fn remove_stale_temporaries(dir: &Path) -> (u64, usize) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return (0, 0);
    };
    let mut removed = (0, 0);
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let scratch = name.starts_with("cheb-") && name.ends_with(".mb");
        if (name.starts_with('.') && name.contains(".tmp-")) || scratch {
            let bytes = e.metadata().map_or(0, |m| m.len());
            if std::fs::remove_file(e.path()).is_ok() {
                removed.0 += bytes;
                removed.1 += 1;
            }
        }
    }
    removed
}

/// The last level k such that the detail files of `decomp`'s levels
/// `after+1..=k` all open cleanly and have this store's shape (`after` if
/// there are none).
fn contiguous_levels(store: &Store, decomp: &Decomposition, after: u32, width: usize) -> u32 {
    let mut k = after;
    loop {
        match store.level_file(decomp, k + 1) {
            Ok(lf)
                if lf.shape.rows == store.vertex_count() as u64
                    && lf.shape.width as usize == width
                    && lf.shape.frame_rows == decomp.frame_rows =>
            {
                k += 1
            }
            _ => return k,
        }
    }
}

/// Buffers reused from frame to frame, so steady state allocates (and
/// clears and page-faults) nothing per frame: encoded frames come back from
/// the writer, detail frames go back after encoding.
struct Pools {
    frames: crossbeam_channel::Receiver<AlignedBytes>,
    details: crossbeam_channel::Receiver<Vec<f64>>,
    details_back: crossbeam_channel::Sender<Vec<f64>>,
}

/// Messages to the writer thread.
pub(super) enum ToWriter {
    /// A level file to fill, and the level it holds (for the progress
    /// reports of the done channel).
    Begin(Box<LevelWriter>, u32),
    Frame(EncodedFrame),
    End,
}

/// The writer thread's ends of [`Pipeline`]'s channels.
pub(super) struct WriterEnds {
    rx: crossbeam_channel::Receiver<ToWriter>,
    done: crossbeam_channel::Sender<(u32, u64)>,
    recycle: crossbeam_channel::Sender<AlignedBytes>,
}

impl WriterEnds {
    /// The writer thread's work, until the pipeline is dropped: see
    /// [`write_levels`].
    pub(super) fn run(self) -> Result<(), StoreError> {
        write_levels(self.rx, self.done, self.recycle)
    }
}

/// A Gaussian level's Chebyshev terms, in two scratch maps unlinked at once
/// (they are never read after a kill).
pub(super) fn chebyshev_terms(store: &Store, len: usize) -> Result<Vec<ScratchValues>, StoreError> {
    (0..2)
        .map(|w| ScratchValues::create(&store.paths.chebyshev(w), len))
        .collect()
}

/// The writer thread: appends frames to the current level file; at `End`
/// seals it and hands it to a syncer thread, which makes it durable and
/// renames it into place while this thread goes on with the next level,
/// and then reports (level, bytes) on `done`.
fn write_levels(
    rx: crossbeam_channel::Receiver<ToWriter>,
    done: crossbeam_channel::Sender<(u32, u64)>,
    recycle: crossbeam_channel::Sender<AlignedBytes>,
) -> Result<(), StoreError> {
    let (sync_tx, sync_rx) = crossbeam_channel::unbounded::<(SealedLevel, u32)>();
    let syncer = std::thread::spawn(move || -> Result<(), StoreError> {
        for (sealed, level) in sync_rx {
            let bytes = sealed.bytes;
            sealed.commit()?;
            let _ = done.send((level, bytes));
        }
        Ok(())
    });
    let mut current: Option<(LevelWriter, u32)> = None;
    let mut last_bytes = None;
    let written = (|| -> Result<(), StoreError> {
        for msg in rx {
            match msg {
                ToWriter::Begin(mut w, level) => {
                    // Reserved space lets the level's writes proceed side by
                    // side; levels shrink slowly, so the one before is the
                    // best guess of its size.
                    w.preallocate(last_bytes.unwrap_or_else(|| w.shape().typical_bytes()));
                    current = Some((*w, level));
                }
                ToWriter::Frame(f) => {
                    let (w, _) = current.as_mut().expect("Begin precedes frames");
                    w.push(f)?;
                    // Hand written buffers back for later frames; if the
                    // pool is full they are simply freed.
                    while let Some(bytes) = w.spare() {
                        let _ = recycle.try_send(bytes);
                    }
                }
                ToWriter::End => {
                    let (w, level) = current.take().expect("Begin precedes End");
                    let sealed = w.seal()?;
                    last_bytes = Some(sealed.bytes);
                    if sync_tx.send((sealed, level)).is_err() {
                        // The syncer stopped on an error; it is reported below.
                        return Ok(());
                    }
                }
            }
        }
        Ok(())
    })();
    drop(sync_tx);
    let synced = syncer.join().expect("level syncer thread panicked");
    written.and(synced)
}

/// The level pipeline's shared ends: the writer's queue, the buffer
/// pools, and how frames are cut into tasks.
pub(super) struct Pipeline<'a> {
    pub(super) tx: crossbeam_channel::Sender<ToWriter>,
    pools: Pools,
    width: usize,
    chunk_rows: usize,
    progress: &'a dyn Progress,
}

impl<'a> Pipeline<'a> {
    /// A pipeline for rows of `width` values in tasks of `chunk_rows`, the
    /// ends its writer thread runs ([`WriterEnds::run`]), and the channel on
    /// which that thread reports each level made durable (level, bytes).
    pub(super) fn new(
        width: usize,
        chunk_rows: usize,
        progress: &'a dyn Progress,
    ) -> (
        Pipeline<'a>,
        WriterEnds,
        crossbeam_channel::Receiver<(u32, u64)>,
    ) {
        let (tx, rx) = bounded::<ToWriter>(FRAMES_QUEUED);
        let (done, done_rx) = crossbeam_channel::unbounded::<(u32, u64)>();
        // Frame buffers go back from the writer to the encoders, so steady
        // state allocates (and page-faults) nothing per frame.
        let (recycle, recycle_rx) = bounded::<AlignedBytes>(FRAMES_QUEUED);
        let (details_back, details) = bounded(16);
        let pipe = Pipeline {
            tx,
            pools: Pools {
                frames: recycle_rx,
                details,
                details_back,
            },
            width,
            chunk_rows,
            progress,
        };
        (pipe, WriterEnds { rx, done, recycle }, done_rx)
    }
}

impl Pipeline<'_> {
    /// Computes one level: each rayon thread takes the next frame (in order),
    /// computes and compresses it, and whoever completes the oldest pending
    /// frame hands it, and the ones after it that are done, to the writer
    /// thread, in order. No thread waits for a batch of frames to complete
    /// (windows of frames left threads idle while the slowest finished); a
    /// thread waits only when [`FRAMES_AHEAD`] frames are done or in progress
    /// past the oldest unsent one, so memory is a few frames whatever the mesh
    /// size, and when the writer's queue is full. `rows(r0, next, detail)`
    /// fills the rows from `r0` of the new level and their detail. Returns the
    /// CRC-32 of the new approximation, or `None` if the writer stopped (it
    /// reports why) or the run was interrupted (before a frame).
    pub(super) fn stream(
        &self,
        shape: LevelShape,
        prev: &[f64],
        next: &mut [f64],
        rows: &RowsFn<'_>,
    ) -> Option<u32> {
        let (width, pools, progress, tx) = (self.width, &self.pools, self.progress, &self.tx);
        debug_assert_eq!(prev.len(), next.len());
        let frame_len = shape.frame_rows as usize * width;
        // Chunks are whole blocks of the frame codec, so each is encoded (and
        // its rows and bytes checksummed) as soon as it is computed, while it is
        // in cache: a frame is its blocks in order.
        let chunk_rows = self.chunk_rows.max(1).next_multiple_of(FRAME_BLOCK);
        let chunk_len = chunk_rows * width;
        let order = std::sync::Mutex::new(InOrder {
            frames: next.chunks_mut(frame_len),
            sent: 0,
            taken: 0,
            done: std::collections::BTreeMap::new(),
            crc: crc32fast::Hasher::new(),
            stopped: false,
        });
        let moved = std::sync::Condvar::new();
        let worker = || {
            // A panicking thread may hold the oldest frame: the others must not
            // wait for it forever, but stop, so that the panic reaches the
            // caller.
            let _stop_on_panic = StopOnPanic(&order, &moved);
            loop {
                let (k, out) = {
                    let mut o = order.lock().expect("no panic holds it");
                    while !o.stopped && o.taken >= o.sent + FRAMES_AHEAD {
                        o = moved.wait(o).expect("no panic holds it");
                    }
                    if !o.stopped && progress.interrupted() {
                        // The level is abandoned: its file is never sealed,
                        // and the buffer's header does not claim it.
                        o.stopped = true;
                        drop(o);
                        moved.notify_all();
                        return;
                    }
                    if o.stopped {
                        return;
                    }
                    let Some(out) = o.frames.next() else {
                        return;
                    };
                    o.taken += 1;
                    (o.taken - 1, out)
                };
                let r0 = k * shape.frame_rows as usize;
                let mut det = pools.details.try_recv().unwrap_or_default();
                det.resize(chunk_len, 0.0);
                let mut h = crc32fast::Hasher::new();
                let mut frame = FrameEncoder::new(
                    width,
                    shape.codec,
                    pools.frames.try_recv().unwrap_or_default(),
                );
                for (c, o) in out.chunks_mut(chunk_len).enumerate() {
                    let d = &mut det[..o.len()];
                    rows(r0 + c * chunk_rows, o, d);
                    h.update(bytemuck::cast_slice(&o[..]));
                    frame.push(d);
                }
                let _ = pools.details_back.try_send(det);
                let mut guard = order.lock().expect("no panic holds it");
                let o = &mut *guard;
                o.done.insert(k, (frame.finish(), h));
                // The writer gets frames in order, so they are sent under the
                // lock; a full queue holds the others back as it should.
                while let Some((f, h)) = o.done.remove(&o.sent) {
                    o.crc.combine(&h);
                    progress.frame_done();
                    if tx.send(ToWriter::Frame(f)).is_err() {
                        o.stopped = true;
                        break;
                    }
                    o.sent += 1;
                }
                drop(guard);
                moved.notify_all();
            }
        };
        rayon::scope(|s| {
            for _ in 0..rayon::current_num_threads().max(1) {
                s.spawn(|_| worker());
            }
        });
        let o = order.into_inner().expect("no panic holds it");
        (!o.stopped).then(|| o.crc.finalize())
    }
    /// One Gaussian level: the Chebyshev passes of `coeffs` over `prev`, the
    /// running sum kept in `next`, the terms alternating between the two
    /// scratch buffers; the last pass is streamed to the writer like a relax
    /// level.
    pub(super) fn gaussian(
        &self,
        step: &GaussStep<'_>,
        terms: &mut [ScratchValues],
        shape: LevelShape,
        prev: &[f64],
        next: &mut [f64],
    ) -> Option<u32> {
        let (scale, bound, coeffs) = (step.scale, step.bound, &step.coeffs[..]);
        use gauss::{Older, chebyshev_pass};
        let (width, progress) = (self.width, self.progress);
        let inv = if bound > 0.0 { 1.0 / bound } else { 0.0 };
        let m = coeffs.len() - 1;
        let chunk_len = self.chunk_rows.max(1) * width;
        let [ta, tb] = terms else {
            unreachable!("two scratch buffers")
        };
        // T_j is in `a` for odd j and in `b` for even j ≥ 2; T_0 is `prev`.
        let frames = shape.frame_count();
        for j in 0..m - 1 {
            if progress.interrupted() {
                return None;
            }
            // This pass makes T_{j+1} from T_j and T_{j−1}.
            let (src, dst): (&[f64], &mut [f64]) = if j % 2 == 0 {
                let src = if j == 0 { prev } else { tb.values() };
                (src, ta.values_mut())
            } else {
                (ta.values(), tb.values_mut())
            };
            let coeff = coeffs[j + 1];
            next.par_chunks_mut(chunk_len)
                .zip(dst.par_chunks_mut(chunk_len))
                .enumerate()
                .for_each(|(c, (sum, t))| {
                    let r0 = c * chunk_len / width;
                    let rows = r0 * width..r0 * width + sum.len();
                    let (older, first) = match j {
                        0 => (Older::None, Some((&prev[rows], coeffs[0]))),
                        1 => (Older::Rows(&prev[rows]), None),
                        _ => (Older::InPlace, None),
                    };
                    chebyshev_pass(
                        width,
                        scale,
                        inv,
                        src,
                        older,
                        first,
                        coeff,
                        r0,
                        Some(t),
                        sum,
                    );
                });
            (0..frames).for_each(|_| progress.frame_done());
        }
        // The last pass: T_m from T_{m−1} and T_{m−2}, added to the sum, then
        // settled against prev into the level and its detail.
        let (x, older): (&[f64], &[f64]) = match m {
            1 => (prev, &[]),
            2 => (ta.values(), prev),
            _ if m.is_multiple_of(2) => (ta.values(), tb.values()),
            _ => (tb.values(), ta.values()),
        };
        let last = coeffs[m];
        self.stream(shape, prev, next, &|r0, o, d| {
            let rows = r0 * width..r0 * width + o.len();
            if m == 1 {
                chebyshev_pass(
                    width,
                    scale,
                    inv,
                    x,
                    Older::None,
                    Some((&prev[rows.clone()], coeffs[0])),
                    last,
                    r0,
                    None,
                    o,
                );
            } else {
                chebyshev_pass(
                    width,
                    scale,
                    inv,
                    x,
                    Older::Rows(&older[rows.clone()]),
                    None,
                    last,
                    r0,
                    None,
                    o,
                );
            }
            gauss::settle_rows(&scale.csr, r0, width, &prev[rows], o, d);
        })
    }
}

/// Stops [`Pipeline::stream`]'s other threads if the one holding it panics.
struct StopOnPanic<'a, 'b>(&'a std::sync::Mutex<InOrder<'b>>, &'a std::sync::Condvar);

impl Drop for StopOnPanic<'_, '_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let mut o = self
                .0
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner());
            o.stopped = true;
            drop(o);
            self.1.notify_all();
        }
    }
}

/// How far the frames of a level may run ahead of the oldest one not yet
/// handed to the writer.
const FRAMES_AHEAD: usize = 16;

/// [`Pipeline::stream`]'s frames, taken in order, completed out of order and
/// handed on in order.
struct InOrder<'a> {
    /// The level's frames not yet taken (the next is frame `taken`).
    frames: std::slice::ChunksMut<'a, f64>,
    /// Frames handed to the writer (and combined into `crc`): 0..sent.
    sent: usize,
    /// Frames taken by a thread: 0..taken.
    taken: usize,
    done: std::collections::BTreeMap<usize, (EncodedFrame, crc32fast::Hasher)>,
    crc: crc32fast::Hasher,
    stopped: bool,
}

/// Fills rows `r0..` of a new level (`next`) and their detail.
pub(super) type RowsFn<'a> = dyn Fn(usize, &mut [f64], &mut [f64]) + Sync + 'a;

/// How each level is computed from the one before.
enum LevelOp<'a> {
    Relax {
        step: f64,
    },
    Gaussian {
        scale: gauss::RowScale<'a>,
        bound: f64,
        cutoffs: Vec<f64>,
        /// What one mesh unit is, for the lengths the levels report.
        units: LengthUnit,
    },
}

impl<'a> LevelOp<'a> {
    /// `bound`: the gaussian's spectral bound if already computed.
    fn new(
        store: &'a Store,
        scheme: &Scheme,
        bound: Option<f64>,
    ) -> Result<LevelOp<'a>, StoreError> {
        Ok(match scheme {
            Scheme::Relax { step } => LevelOp::Relax { step: *step },
            Scheme::Gaussian { cutoffs, units } => {
                let scale = gauss::RowScale::of_store(store)?;
                let bound = bound.unwrap_or_else(|| scale.spectral_bound());
                LevelOp::Gaussian {
                    scale,
                    bound,
                    cutoffs: cutoffs.clone(),
                    units: *units,
                }
            }
        })
    }
}

/// One Gaussian level's operator: the heat kernel of the level's step in
/// heat time, as Chebyshev coefficients of the scaled operator.
pub(super) struct GaussStep<'a> {
    scale: &'a gauss::RowScale<'a>,
    bound: f64,
    coeffs: Vec<f64>,
}

impl<'a> GaussStep<'a> {
    /// From the level of cut-off `from` (0: the input) to that of `to`:
    /// `exp(−(τ(to) − τ(from)) L)`, the semigroup's step.
    pub(super) fn between(
        scale: &'a gauss::RowScale<'a>,
        bound: f64,
        from: f64,
        to: f64,
    ) -> GaussStep<'a> {
        let beta = (gauss::heat_time(to) - gauss::heat_time(from)) * bound / 2.0;
        GaussStep {
            scale,
            bound,
            coeffs: gauss::chebyshev_coefficients(beta),
        }
    }

    /// The streamed passes the step takes (one per Chebyshev term).
    pub(super) fn passes(&self) -> usize {
        self.coeffs.len() - 1
    }
}

/// The longest gaussian cut-off, in bounding-box diagonals.
pub const MAX_CUTOFF_PER_SIZE: f64 = 10.0;

/// Quantised details are rounded to 2T/N for the N levels of their run, so
/// a band may sum N of them within T; more levels would break that bound.
fn refuse_quantised_extension(dpath: &Path, d: &Decomposition) -> Result<(), DecomposeError> {
    match d.tolerance {
        Some(t) => Err(DecomposeError::Conflict {
            path: dpath.to_path_buf(),
            msg: format!(
                "the store's details are quantised within {t:e} for the levels it has; more levels would break that bound: import again and decompose with all the levels at once"
            ),
        }),
        None => Ok(()),
    }
}

/// Refuses a scheme this store cannot run, before anything is written.
/// Returns the spectral bound it computed for a gaussian scheme (a pass
/// over every row), so the run need not compute it again.
pub(super) fn check_scheme(
    store: &Store,
    scheme: &Scheme,
    levels: u32,
) -> Result<Option<f64>, DecomposeError> {
    let conflict = |msg: String| DecomposeError::Conflict {
        path: store.paths.root.clone(),
        msg,
    };
    match scheme {
        Scheme::Relax { step } if !(*step > 0.0 && *step <= 1.0) => {
            Err(conflict(format!("--step must be in (0, 1], got {step}")))
        }
        Scheme::Relax { .. } => Ok(None),
        Scheme::Gaussian { cutoffs, units } => {
            if store.manifest.weights != crate::vocab::WeightScheme::Cotan {
                return Err(conflict(
                    "the gaussian scheme needs cotangent weights; this store was imported with --weights uniform".into(),
                ));
            }
            // Rim rows relax along the boundary curve by inverse edge
            // lengths: a 1-D operator with no vertex area to scale it, so
            // under the heat kernel they would never move (fixed in all but
            // name).
            if store.manifest.boundary == crate::vocab::BoundaryPolicy::Rim
                && store.manifest.stats.boundary_vertices > 0
            {
                return Err(conflict(
                    "the gaussian scheme has no length scale for --boundary rim rows; import with --boundary fixed or free".into(),
                ));
            }
            if cutoffs.len() != levels as usize {
                return Err(conflict(format!(
                    "{} cut-offs for {levels} levels",
                    cutoffs.len()
                )));
            }
            if !cutoffs.iter().all(|c| c.is_finite() && *c > 0.0)
                || cutoffs.windows(2).any(|w| w[1] <= w[0])
            {
                let shown: Vec<String> = cutoffs.iter().map(|&c| units.show(c)).collect();
                return Err(conflict(format!(
                    "cut-offs must be positive and increasing, got {}",
                    shown.join(", ")
                )));
            }
            // Past ten times the mesh's size a cut-off filters nothing that
            // is on the mesh; it is a unit mistake, and thousands of passes.
            let size = store.manifest.stats.bbox_diagonal();
            if let Some(c) = cutoffs.iter().find(|&&c| c > MAX_CUTOFF_PER_SIZE * size) {
                return Err(conflict(format!(
                    "a cut-off of {} is more than {MAX_CUTOFF_PER_SIZE} times the mesh's size ({}, the bounding-box diagonal); is --units right?",
                    units.show(*c),
                    units.show(size)
                )));
            }
            let bound = gauss::RowScale::of_store(store)?.spectral_bound();
            let mut from = 0.0;
            for (k, &c) in cutoffs.iter().enumerate() {
                let beta = (gauss::heat_time(c) - gauss::heat_time(from)) * bound / 2.0;
                let passes = gauss::passes_estimate(beta);
                if passes > gauss::MAX_PASSES_PER_LEVEL {
                    return Err(conflict(format!(
                        "level {}: a cut-off of {} is {:.0} mean edge lengths and would take about {passes} passes (more than {}); is --units right?",
                        k + 1,
                        units.show(c),
                        c / store.manifest.stats.mean_edge_length,
                        gauss::MAX_PASSES_PER_LEVEL
                    )));
                }
                from = c;
            }
            Ok(Some(bound))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::level::encode_frame_into;

    fn pools() -> (Pools, crossbeam_channel::Sender<AlignedBytes>) {
        let (recycle_tx, frames) = bounded::<AlignedBytes>(4);
        let (details_back, details) = bounded(4);
        let pools = Pools {
            frames,
            details,
            details_back,
        };
        (pools, recycle_tx)
    }

    /// Frames reach the writer in order, whichever thread completes them,
    /// with the level's CRC; a writer that stops ends the level with `None`
    /// at once, however many frames are left.
    #[test]
    fn frames_are_handed_on_in_order_and_a_stopped_writer_ends_the_level() {
        let (rows, frame_rows) = (1000usize, 64u64);
        let shape = LevelShape {
            level: 1,
            rows: rows as u64,
            width: 1,
            frame_rows,
            codec: Codec::Lossless,
        };
        let prev: Vec<f64> = (0..rows).map(|i| i as f64).collect();
        // Frames of uneven cost, so that threads complete them out of order.
        let fill = |r0: usize, o: &mut [f64], d: &mut [f64]| {
            if (r0 / 64).is_multiple_of(3) {
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
            for (k, (o, d)) in o.iter_mut().zip(d.iter_mut()).enumerate() {
                *o = (r0 + k) as f64 * 0.5;
                *d = (r0 + k) as f64 * 0.5;
            }
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let mut next = vec![0.0; rows];
        let level =
            |next: &mut [f64], tx: &crossbeam_channel::Sender<ToWriter>, rows: &RowsFn<'_>| {
                let (pools, _recycle) = pools();
                let pipe = Pipeline {
                    tx: tx.clone(),
                    pools,
                    width: 1,
                    chunk_rows: 64,
                    progress: &crate::progress::Silent,
                };
                pool.install(|| pipe.stream(shape, &prev, next, rows))
            };
        let (tx, rx) = bounded::<ToWriter>(64);
        let crc = level(&mut next, &tx, &fill);
        let want: Vec<f64> = (0..rows).map(|i| i as f64 * 0.5).collect();
        assert_eq!(next, want);
        assert_eq!(
            crc,
            Some(crc32fast::hash(bytemuck::cast_slice(&want))),
            "the level's CRC"
        );
        drop(tx);
        let got: Vec<Vec<u8>> = rx
            .iter()
            .map(|m| match m {
                ToWriter::Frame(f) => f.bytes.as_slice().to_vec(),
                _ => panic!("frames only"),
            })
            .collect();
        let expect: Vec<Vec<u8>> = want
            .chunks(frame_rows as usize)
            .map(|f| {
                encode_frame_into(f, 1, Codec::Lossless, Default::default())
                    .bytes
                    .as_slice()
                    .to_vec()
            })
            .collect();
        assert_eq!(got, expect, "every frame, in order");

        let (tx, rx) = bounded::<ToWriter>(64);
        drop(rx);
        assert_eq!(level(&mut next, &tx, &fill), None);

        // A panic in a row closure (a bug) reaches the caller; the other
        // threads, waiting for the frame it held, stop rather than hang.
        let (tx, _rx) = bounded::<ToWriter>(64);
        let bad = |r0: usize, o: &mut [f64], d: &mut [f64]| {
            if r0 == 0 {
                std::thread::sleep(std::time::Duration::from_millis(20));
                panic!("row closure failed");
            }
            fill(r0, o, d)
        };
        let caught =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| level(&mut next, &tx, &bad)));
        assert!(caught.is_err(), "the panic is the caller's");
    }
}
