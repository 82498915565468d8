//! meshbands: multi-scale mesh relaxation filtering of freeform surfaces into
//! roughness, waviness and form bands, streamed through a memory-mapped store.

pub mod bands;
pub mod cutoff;
pub mod export;
pub mod geometry;
pub mod import;
pub mod info;
pub mod mesh;
pub mod progress;
pub mod reference;
pub mod relax;
pub mod rim;
pub mod stale;
pub mod store;
pub mod synth;
pub mod transmission;
pub mod vocab;

#[cfg(test)]
mod testing;

/// A rayon pool of `threads` workers (all cores when `None`); each command
/// runs in its own pool so `--threads` means what it says.
pub(crate) fn thread_pool(
    threads: Option<usize>,
) -> Result<(usize, rayon::ThreadPool), rayon::ThreadPoolBuildError> {
    let threads =
        threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map(|p| (threads, p))
}
