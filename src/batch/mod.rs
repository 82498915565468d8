//! `meshbands batch`: a manifest of meshes (and stores) run as one job each
//! ([`crate::job`]), one slice per array task of the cluster's scheduler or
//! all on this machine; idempotent (an entry whose record says its outputs
//! were made from this input with these settings is skipped), resumable (a
//! killed entry's store is kept and its decompose goes on), one lock per
//! entry directory. `status` counts, `collect` tables every band and makes
//! the fleet's page.

pub mod collect;
pub mod manifest;
pub mod page;
pub mod record;
pub mod script;
pub mod settings;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

pub use manifest::{Entry, Manifest, ManifestError};
pub use settings::Settings;

use crate::job::{self, JobConfig, JobError, SourceId};
use crate::progress::Progress;
use record::{InputRecord, Record, Status};

/// A batch: a checked manifest, the command line's defaults, and the root
/// every entry's directory goes under.
#[derive(Debug, Clone)]
pub struct Batch {
    pub manifest: Manifest,
    /// The command line's settings, under the manifest's defaults.
    pub defaults: Settings,
    pub root: PathBuf,
}

/// A batch error found before any entry runs.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    /// A task index that the manifest has no entries for, or a bad one in
    /// the environment.
    #[error("{0}")]
    Task(String),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// `collect` stopped by a signal while drawing thumbnails; `page` was
    /// not written.
    #[error("{}: interrupted before it was written", page.display())]
    Interrupted { page: PathBuf },
}

impl Batch {
    /// Reads and checks the manifest at `path`, and every entry's settings
    /// (as `run` checks its options), before anything runs.
    pub fn open(path: &Path, cli: &Settings, root: &Path) -> Result<Batch, BatchError> {
        let manifest = manifest::read(path)?;
        let batch = Batch {
            defaults: manifest.defaults.over(cli),
            manifest,
            root: root.to_path_buf(),
        };
        for e in &batch.manifest.entries {
            let cfg = batch.job(e).map_err(|msg| ManifestError {
                path: path.to_path_buf(),
                line: e.line,
                msg,
            })?;
            job::check_options(&cfg).map_err(|err| ManifestError {
                path: path.to_path_buf(),
                line: e.line,
                msg: err.to_string(),
            })?;
        }
        Ok(batch)
    }

    /// The entry's job: its cells over the defaults, into its directory.
    pub fn job(&self, e: &Entry) -> Result<JobConfig, String> {
        e.settings.over(&self.defaults).job(e.source(), self.dir(e))
    }

    /// The entry's directory under the root.
    pub fn dir(&self, e: &Entry) -> PathBuf {
        self.root.join(&e.name)
    }

    /// The entries of 1-based task `task`, `per_task` to a task.
    pub fn slice(&self, task: usize, per_task: usize) -> Result<&[Entry], BatchError> {
        let n = self.manifest.entries.len();
        let tasks = tasks(n, per_task);
        if task == 0 || task > tasks {
            return Err(BatchError::Task(format!(
                "task {task} is out of range: {} has {n} entries, {per_task} per task, so tasks 1-{tasks}",
                self.manifest.path.display()
            )));
        }
        let start = (task - 1) * per_task;
        Ok(&self.manifest.entries[start..(start + per_task).min(n)])
    }
}

/// The number of tasks of `entries` at `per_task` each.
pub fn tasks(entries: usize, per_task: usize) -> usize {
    entries.div_ceil(per_task.max(1))
}

/// The array task index the scheduler gives this process, 1-based, and the
/// variable it came from; `None` outside an array job. SLURM's and PBS's
/// indices are those of the array as submitted (`batch sbatch` submits
/// 1-N); SGE's and LSF's start at 1 (LSF's 0 means no array).
pub fn task_from_env() -> Result<Option<(usize, &'static str)>, BatchError> {
    for var in [
        "SLURM_ARRAY_TASK_ID",
        "PBS_ARRAY_INDEX",
        "PBS_ARRAYID",
        "SGE_TASK_ID",
        "LSB_JOBINDEX",
    ] {
        let Ok(v) = std::env::var(var) else { continue };
        let v = v.trim();
        // SGE sets "undefined" outside an array job, LSF 0.
        if v.is_empty() || v == "undefined" || (var == "LSB_JOBINDEX" && v == "0") {
            continue;
        }
        let n: usize = v
            .parse()
            .map_err(|_| BatchError::Task(format!("{var}={v} is not a task index")))?;
        if n == 0 {
            return Err(BatchError::Task(format!(
                "{var}=0: batch tasks are numbered from 1 (submit the array as 1-N)"
            )));
        }
        return Ok(Some((n, var)));
    }
    Ok(None)
}

/// How one entry went.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Run now, and done.
    Done,
    /// Its outputs were already made from this input with these settings.
    Skipped,
    /// Failed, with the error (recorded in its `entry.json`).
    Failed(String),
    /// Another process holds its lock.
    Busy,
    /// Stopped by a signal at a safe point; what it had is kept.
    Interrupted,
}

/// What a batch run did, entry by entry (manifest order).
#[derive(Debug, Clone, Default)]
pub struct RunReport {
    pub outcomes: Vec<(String, Outcome)>,
}

impl RunReport {
    /// Whether every entry is done (now or before).
    pub fn all_done(&self) -> bool {
        self.outcomes
            .iter()
            .all(|(_, o)| matches!(o, Outcome::Done | Outcome::Skipped))
    }

    pub fn interrupted(&self) -> bool {
        self.outcomes
            .iter()
            .any(|(_, o)| *o == Outcome::Interrupted)
    }

    pub fn count(&self, f: impl Fn(&Outcome) -> bool) -> usize {
        self.outcomes.iter().filter(|(_, o)| f(o)).count()
    }
}

/// How a batch runs its entries.
#[derive(Debug, Clone, Default)]
pub struct RunConfig {
    /// Entries run at once (each with its share of the cores).
    pub parallel: usize,
    /// Worker threads of each entry; `None`: the cores over `parallel`.
    pub threads: Option<usize>,
    /// Import's memory budget of each entry; `None`: import's default over
    /// `parallel`.
    pub memory: Option<u64>,
    pub tmp: Option<PathBuf>,
}

/// Runs `entries` of `batch`, `cfg.parallel` at once; each entry's events
/// go to `progress` as notes prefixed with its name. Entries that fail are
/// recorded and do not stop the others; a signal stops the ones running at
/// their next safe point and starts no more.
pub fn run(
    batch: &Batch,
    entries: &[Entry],
    cfg: &RunConfig,
    progress: &dyn Progress,
) -> RunReport {
    let parallel = cfg.parallel.clamp(1, entries.len().max(1));
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = cfg.threads.unwrap_or((cores / parallel).max(1));
    let memory = cfg
        .memory
        .or_else(|| (parallel > 1).then(|| crate::import::default_memory() / parallel as u64));
    let next = AtomicUsize::new(0);
    let outcomes: Mutex<Vec<Option<Outcome>>> = Mutex::new(vec![None; entries.len()]);
    std::thread::scope(|s| {
        for _ in 0..parallel {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(e) = entries.get(i) else { break };
                    let o = if progress.interrupted() {
                        Outcome::Interrupted
                    } else {
                        let p = Prefixed {
                            name: &e.name,
                            inner: progress,
                        };
                        run_entry(batch, e, threads, memory, cfg.tmp.clone(), &p)
                    };
                    match &o {
                        Outcome::Done => progress.note(&format!("{}: done", e.name)),
                        Outcome::Skipped => progress.note(&format!(
                            "{}: already done from this input with these settings; skipped",
                            e.name
                        )),
                        Outcome::Failed(m) => progress.note(&format!("{}: failed: {m}", e.name)),
                        Outcome::Busy => progress.note(&format!(
                            "{}: another process holds {}; not run here",
                            e.name,
                            batch.dir(e).join("entry.lock").display()
                        )),
                        Outcome::Interrupted => {}
                    }
                    outcomes.lock().expect("outcomes")[i] = Some(o);
                }
            });
        }
    });
    let outcomes = outcomes.into_inner().expect("outcomes");
    RunReport {
        outcomes: entries
            .iter()
            .zip(outcomes)
            .map(|(e, o)| (e.name.clone(), o.unwrap_or(Outcome::Interrupted)))
            .collect(),
    }
}

/// One entry: skipped if its record matches, else run and recorded.
fn run_entry(
    batch: &Batch,
    e: &Entry,
    threads: usize,
    memory: Option<u64>,
    tmp: Option<PathBuf>,
    progress: &dyn Progress,
) -> Outcome {
    let dir = batch.dir(e);
    let lock = match record::lock(&dir) {
        Ok(Some(l)) => l,
        Ok(None) => return Outcome::Busy,
        Err(err) => return Outcome::Failed(format!("{}: {err}", dir.display())),
    };
    let mut cfg = match batch.job(e) {
        Ok(c) => c,
        Err(m) => return Outcome::Failed(m),
    };
    cfg.threads = Some(threads);
    cfg.import.memory = cfg.import.memory.or(memory);
    cfg.import.tmp = tmp;
    let settings = cfg.settings();
    let settings_sha256 = record::settings_sha256(&settings);
    let input_file = input_file(e);
    let id = SourceId::of(&input_file);
    let earlier = record::read(&dir);
    if let (Some(r), Ok(id)) = (&earlier, &id)
        && let Some(updated) = still_done(r, &settings_sha256, *id, &input_file, &dir, e)
    {
        if updated != *r {
            let _ = record::write(&dir, &updated);
        }
        return Outcome::Skipped;
    }
    let started = record::now();
    let known = id.as_ref().ok().copied();
    let result = id.and_then(|id| job::run(&cfg, progress).map(|r| (id, r)));
    let interrupted = matches!(
        &result,
        Err(JobError::Import(
            crate::import::ImportError::Interrupted { .. }
        )) | Err(JobError::Decompose(
            crate::relax::DecomposeError::Interrupted { .. }
        )) | Err(JobError::Bands(
            crate::bands::BandsError::Interrupted { .. }
        ))
    );
    if interrupted {
        return Outcome::Interrupted;
    }
    let mut rec = Record {
        format: record::RECORD_FORMAT.into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        name: e.name.clone(),
        manifest: batch.manifest.path.display().to_string(),
        line: e.line,
        input: InputRecord {
            path: e.input.display().to_string(),
            kind: if e.is_store { "store" } else { "mesh" }.into(),
            bytes: 0,
            mtime_ns: 0,
            sha256: None,
            levels: None,
        },
        settings,
        settings_sha256,
        status: Status::Done,
        error: None,
        outputs: Vec::new(),
        started,
        finished: 0,
        host: record::host(),
    };
    let outcome = match result {
        Ok((id, report)) => {
            rec.input.bytes = id.bytes;
            rec.input.mtime_ns = id.mtime_ns;
            rec.input.sha256 = input_sha256(e, &report.store).ok();
            rec.input.levels = e.is_store.then_some(report.summary.levels);
            rec.outputs = report
                .summary
                .bands
                .iter()
                .filter_map(|b| b.file.clone())
                .collect();
            rec.outputs.push("summary.json".into());
            Outcome::Done
        }
        Err(err) => {
            if let Some(id) = known {
                rec.input.bytes = id.bytes;
                rec.input.mtime_ns = id.mtime_ns;
            }
            rec.status = Status::Failed;
            rec.error = Some(err.to_string());
            Outcome::Failed(err.to_string())
        }
    };
    rec.finished = record::now();
    if let Err(err) = record::write(&dir, &rec) {
        drop(lock);
        return Outcome::Failed(format!("{err} (recording {})", e.name));
    }
    outcome
}

/// The file whose identity stands for the entry's input: the mesh, or the
/// store's `manifest.mb`.
fn input_file(e: &Entry) -> PathBuf {
    if e.is_store {
        crate::store::StorePaths::new(&e.input).manifest()
    } else {
        e.input.clone()
    }
}

/// The SHA-256 of the entry's input: the one the store's manifest records
/// for a mesh (import hashed it; a kept store was checked against it), or
/// of a store's `manifest.mb`.
fn input_sha256(e: &Entry, store: &Path) -> Result<String, JobError> {
    if e.is_store {
        return job::sha256_file(&input_file(e));
    }
    let m = crate::store::read_manifest(&crate::store::StorePaths::new(store).manifest())?;
    match m.recorded.source_sha256 {
        Some(s) => Ok(s),
        None => job::sha256_file(&e.input),
    }
}

/// The record, brought up to date, if the entry is still done: it says
/// done, with these settings, every output is there, and the input is the
/// same (same size and modification time, or, when those changed, the same
/// SHA-256, which a `touch` or a copy keeps); for a store, as many levels.
fn still_done(
    r: &Record,
    settings_sha256: &str,
    id: SourceId,
    input_file: &Path,
    dir: &Path,
    e: &Entry,
) -> Option<Record> {
    if r.status != Status::Done
        || r.settings_sha256 != settings_sha256
        || r.outputs.is_empty()
        || !r.outputs.iter().all(|f| dir.join(f).is_file())
    {
        return None;
    }
    if e.is_store {
        let levels = crate::store::Store::open(&e.input)
            .ok()?
            .approx()
            .ok()??
            .level;
        if r.input.levels != Some(levels) {
            return None;
        }
    }
    if r.input.id() == id {
        return Some(r.clone());
    }
    let sha = job::sha256_file(input_file).ok()?;
    (r.input.sha256.as_deref() == Some(sha.as_str())).then(|| {
        let mut r = r.clone();
        r.input.bytes = id.bytes;
        r.input.mtime_ns = id.mtime_ns;
        r
    })
}

/// An entry's state, as `batch status` reports it.
#[derive(Debug, Clone, PartialEq)]
pub enum State {
    Done,
    Failed(String),
    Pending,
    Running,
}

/// Every entry's state, without running or hashing anything: running if
/// its lock is held; done if its record says so for these settings and an
/// input of the same size and modification time, with its outputs there;
/// failed likewise; else pending.
pub fn status(batch: &Batch) -> Vec<(&Entry, State)> {
    batch
        .manifest
        .entries
        .iter()
        .map(|e| {
            let dir = batch.dir(e);
            if record::is_locked(&dir) {
                return (e, State::Running);
            }
            let current = batch
                .job(e)
                .ok()
                .map(|c| record::settings_sha256(&c.settings()));
            let id = SourceId::of(&input_file(e)).ok();
            let state = match record::read(&dir) {
                Some(r)
                    if Some(&r.settings_sha256) == current.as_ref() && Some(r.input.id()) == id =>
                {
                    match r.status {
                        Status::Done if r.outputs.iter().all(|f| dir.join(f).is_file()) => {
                            State::Done
                        }
                        Status::Done => State::Pending,
                        Status::Failed => State::Failed(r.error.unwrap_or_default()),
                    }
                }
                // A failure before the input could be read is still current.
                Some(r) if r.status == Status::Failed && id.is_none() => {
                    State::Failed(r.error.unwrap_or_default())
                }
                _ => State::Pending,
            };
            (e, state)
        })
        .collect()
}

/// Forwards an entry's events as notes prefixed with its name (several
/// entries run at once, so no bars).
struct Prefixed<'a> {
    name: &'a str,
    inner: &'a dyn Progress,
}

impl Progress for Prefixed<'_> {
    fn stage(&self, name: &str) {
        self.inner.note(&format!("{}: {name}", self.name));
    }
    fn level_done(&self, level: u32, last: u32, secs: f64, bytes: u64) {
        self.inner.note(&format!(
            "{}: level {level}/{last} done in {secs:.3} s ({bytes} bytes)",
            self.name
        ));
    }
    fn note(&self, msg: &str) {
        self.inner.note(&format!("{}: {msg}", self.name));
    }
    fn interrupted(&self) -> bool {
        self.inner.interrupted()
    }
}

/// Writes the command line's settings to `ROOT/batch.json`, for `status`
/// and `collect` to judge the records by.
pub fn write_cli_settings(root: &Path, cli: &Settings) -> Result<(), BatchError> {
    std::fs::create_dir_all(root).map_err(|e| BatchError::Io {
        path: root.to_path_buf(),
        source: e,
    })?;
    let json = serde_json::to_vec_pretty(cli).expect("settings serialise");
    let path = root.join("batch.json");
    crate::store::write_atomic(&path, &json).map_err(|e| BatchError::Io {
        path,
        source: std::io::Error::other(e.to_string()),
    })
}

/// The command line's settings of the last `batch` run into `root`.
pub fn read_cli_settings(root: &Path) -> Settings {
    std::fs::read(root.join("batch.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_default()
}
