//! `batch sbatch`: a SLURM array script for a batch, for the user to review
//! and submit; with each task's memory estimated from the largest entry.

use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};

use super::{Batch, Entry};

/// Peak resident memory of one entry, bytes: `FIXED + PER_VERTEX × vertices`
/// for each step of a job, the largest of which a task needs.
///
/// Measured with `/usr/bin/time -v` (maximum resident set size) on the
/// release build of `meshbands import`, `decompose` (32 relax levels) and
/// `bands` (the default three bands, with the material ratio's histograms
/// and the slopes' height scratch), two threads, on a 36k-vertex scan
/// (bun_zipper.ply) and a 1M-vertex synthetic saddle (`synth saddle --grid
/// 1000 --positions-only`): the slope between the two is the per-vertex
/// figure, the rest the fixed part. The mapped store files count in the
/// resident set as their pages are touched, as a cgroup counts them.
pub const MEMORY_MODEL: [(&str, u64, f64); 3] = [
    ("import", 12 << 20, 386.0),
    ("decompose", 28 << 20, 262.0),
    ("bands", 17 << 20, 846.0),
];

/// The margin over the model a task asks for: the model is fitted on two
/// meshes, and a scan's fill of its bounding box changes import's sorts.
pub const MEMORY_MARGIN: f64 = 1.5;

/// The largest array index SLURM takes by default (`MaxArraySize` 1001).
pub const SLURM_MAX_ARRAY_INDEX: usize = 1000;

/// What the script asks the scheduler for.
#[derive(Debug, Clone)]
pub struct ScriptConfig {
    /// Entries per task.
    pub per_task: usize,
    /// Tasks running at once (`%M`).
    pub max_running: usize,
    pub cpus_per_task: usize,
    /// Bytes per task; `None`: the estimate.
    pub mem_per_task: Option<u64>,
    /// `--time`, as SLURM reads it.
    pub time: Option<String>,
    pub partition: Option<String>,
    /// The meshbands binary the tasks run.
    pub exe: PathBuf,
    /// Where the script is written (named in its first comment).
    pub script: PathBuf,
    /// The command line's settings options, passed on as they were given.
    pub settings_args: Vec<String>,
}

/// The script's text, and the largest entry's name and vertex estimate.
pub fn sbatch(batch: &Batch, cfg: &ScriptConfig) -> (String, String) {
    let n = batch.manifest.entries.len();
    let tasks = super::tasks(n, cfg.per_task);
    let largest = batch
        .manifest
        .entries
        .iter()
        .map(|e| (e, estimate_vertices(e)))
        .max_by_key(|(_, v)| *v);
    let (name, vertices) = largest.map_or((String::new(), 0), |(e, v)| (e.name.clone(), v));
    let mut steps = String::new();
    let mut need = 0u64;
    for (step, fixed, per) in MEMORY_MODEL {
        let b = fixed + (per * vertices as f64) as u64;
        need = need.max(b);
        let _ = write!(steps, " {step} {} MiB,", b >> 20);
    }
    let estimate = (((need as f64 * MEMORY_MARGIN) as u64).max(512 << 20)).div_ceil(64 << 20) * 64;
    let mem_mib = cfg.mem_per_task.map_or(estimate, |b| b.div_ceil(1 << 20));
    let root = absolute(&batch.root);
    let logs = root.join("logs");
    let stem = batch
        .manifest
        .path
        .file_stem()
        .map_or("batch".into(), |s| s.to_string_lossy().into_owned());
    let mut s = String::new();
    let _ = writeln!(s, "#!/bin/bash");
    let _ = writeln!(
        s,
        "# Written by `meshbands batch sbatch`: review it, then `sbatch {}`.",
        quote(&absolute(&cfg.script).display().to_string())
    );
    let _ = writeln!(
        s,
        "# {n} entries, {} per task: array tasks 1-{tasks}, at most {} running at once.",
        cfg.per_task, cfg.max_running
    );
    let _ = writeln!(
        s,
        "# Memory: the largest entry, {name}, has about {vertices} vertices:{} times {MEMORY_MARGIN} for the margin.",
        steps.trim_end_matches(',')
    );
    let _ = writeln!(s, "#SBATCH --job-name=meshbands-{}", sanitize(&stem));
    let _ = writeln!(s, "#SBATCH --array=1-{tasks}%{}", cfg.max_running.max(1));
    let _ = writeln!(s, "#SBATCH --cpus-per-task={}", cfg.cpus_per_task.max(1));
    let _ = writeln!(s, "#SBATCH --mem={mem_mib}M");
    let _ = writeln!(s, "#SBATCH --output={}/%A_%a.log", logs.display());
    let _ = writeln!(s, "#SBATCH --open-mode=append");
    // A task of a failed node is run again; what it had done is kept.
    let _ = writeln!(s, "#SBATCH --requeue");
    if let Some(t) = &cfg.time {
        let _ = writeln!(s, "#SBATCH --time={t}");
    }
    if let Some(p) = &cfg.partition {
        let _ = writeln!(s, "#SBATCH --partition={p}");
    }
    let mut cmd = vec![
        quote(&absolute(&cfg.exe).display().to_string()),
        "batch".into(),
        quote(&absolute(&batch.manifest.path).display().to_string()),
        "-o".into(),
        quote(&root.display().to_string()),
        "--per-task".into(),
        cfg.per_task.to_string(),
        "--threads".into(),
        "\"${SLURM_CPUS_PER_TASK:-1}\"".into(),
    ];
    cmd.extend(cfg.settings_args.iter().map(|a| quote(a)));
    let _ = writeln!(s, "exec {}", cmd.join(" "));
    (
        s,
        format!("{name} (about {vertices} vertices, {mem_mib} MiB per task)"),
    )
}

fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// `s` quoted for the shell where it needs it.
fn quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-=:,+%@".contains(c))
    {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', "'\\''"))
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// An entry's vertex count, from the store's manifest or the mesh file's
/// header (PLY, OFF, binary STL), else counted (OBJ `v` lines) or guessed
/// from its size (ASCII STL).
pub fn estimate_vertices(e: &Entry) -> u64 {
    if e.is_store {
        return crate::store::read_manifest(&crate::store::StorePaths::new(&e.input).manifest())
            .map_or(0, |m| m.vertex_count);
    }
    let size = std::fs::metadata(&e.input).map_or(0, |m| m.len());
    let mut head = Vec::new();
    if let Ok(f) = std::fs::File::open(&e.input) {
        let _ = f.take(1 << 16).read_to_end(&mut head);
    }
    let text = String::from_utf8_lossy(&head);
    if head.starts_with(b"ply") {
        let n = text
            .lines()
            .take_while(|l| l.trim() != "end_header")
            .find_map(|l| l.strip_prefix("element vertex "))
            .and_then(|n| n.trim().parse().ok());
        return n.unwrap_or(size / 32);
    }
    if text.trim_start().starts_with("OFF") || text.trim_start().starts_with("COFF") {
        let mut words = text
            .lines()
            .map(|l| l.split('#').next().unwrap_or(""))
            .flat_map(str::split_whitespace)
            .skip(1);
        return words
            .next()
            .and_then(|w| w.parse().ok())
            .unwrap_or(size / 32);
    }
    let ext = e
        .input
        .extension()
        .map(|x| x.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if ext == "stl" {
        // Binary: 84 bytes of header and count, 50 per triangle; a welded
        // surface has about half as many vertices as triangles.
        if !head.starts_with(b"solid") && size >= 84 {
            return (size - 84) / 50 / 2;
        }
        return size / 250 / 2;
    }
    if ext == "obj"
        && let Ok(bytes) = std::fs::read(&e.input)
    {
        return bytes
            .split(|&b| b == b'\n')
            .filter(|l| l.starts_with(b"v ") || l.starts_with(b"v\t"))
            .count() as u64;
    }
    size / 32
}

/// Peak memory of the largest of `entries`, bytes, by [`MEMORY_MODEL`]
/// with [`MEMORY_MARGIN`].
pub fn entry_memory(entries: &[Entry]) -> u64 {
    let v = entries.iter().map(estimate_vertices).max().unwrap_or(0);
    let need = MEMORY_MODEL
        .iter()
        .map(|&(_, fixed, per)| fixed + (per * v as f64) as u64)
        .max()
        .unwrap_or(0);
    (need as f64 * MEMORY_MARGIN) as u64
}

/// Entries to run at once on this machine: one per core, as many as the
/// available memory holds, at least one.
pub fn local_parallel(entries: &[Entry]) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let available = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| {
            m.lines()
                .find_map(|l| l.strip_prefix("MemAvailable:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        })
        .map_or(u64::MAX, |kb| kb * 1024);
    let by_memory = (available / entry_memory(entries).max(1)) as usize;
    cores.min(by_memory).min(entries.len()).max(1)
}
