//! meshbands: multi-scale mesh relaxation filtering of freeform surfaces into
//! roughness, waviness and form bands, streamed through a memory-mapped store.

pub mod bands;
pub mod batch;
pub mod cutoff;
pub mod export;
pub mod geometry;
pub mod import;
pub mod info;
pub mod job;
pub mod mesh;
pub(crate) mod prefetch;
pub mod progress;
pub mod provenance;
pub mod reference;
pub mod relax;
pub mod render;
pub mod rim;
pub mod stale;
pub mod store;
pub mod synth;
pub mod transmission;
pub mod verify;
pub mod vocab;

#[cfg(test)]
mod testing;

/// Worker threads a command may have per core it may use. Results do not
/// depend on the thread count, and beyond a few per core threads only cost
/// their start, which grows faster than their number (thousands take
/// minutes).
pub const MAX_THREADS_PER_CORE: usize = 4;

/// The cores this process may use (its CPU affinity and cgroup quota).
fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The most worker threads a command may have: [`MAX_THREADS_PER_CORE`] per
/// core this process may use.
pub fn max_threads() -> usize {
    MAX_THREADS_PER_CORE * cores()
}

/// Why `threads` worker threads are refused, if they are: more than
/// [`max_threads`]. (0 is rayon's default, one per core.)
pub fn check_threads(threads: usize) -> Result<(), String> {
    let max = max_threads();
    if threads > max {
        return Err(format!(
            "{threads} worker threads is more than the {max} allowed ({MAX_THREADS_PER_CORE} per core on {} cores)",
            cores()
        ));
    }
    Ok(())
}

/// A rayon pool of `threads` workers (all cores when `None`); each command
/// runs in its own pool so `--threads` means what it says.
pub(crate) fn thread_pool(threads: Option<usize>) -> Result<(usize, rayon::ThreadPool), String> {
    let threads = threads.unwrap_or_else(cores);
    check_threads(threads)?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map(|p| (threads, p))
        .map_err(|e| format!("cannot start {threads} worker threads: {e}"))
}
