//! Progress events the library reports; the CLI decides how to show them.
//! The library never prints. The caller can also ask the work to stop.

/// Receives progress events. Every method has a do-nothing default.
pub trait Progress: Sync {
    /// A named stage begins ("read", "weights", "write store", "bands", ...).
    fn stage(&self, _name: &str) {}
    /// A stage of known size begins: `total` items of `unit` ("vertices"),
    /// reported done with [`Progress::advance`].
    fn measured(&self, name: &str, _total: u64, _unit: &'static str) {
        self.stage(name)
    }
    /// `n` more items of the current measured stage are done.
    fn advance(&self, _n: u64) {}
    /// Level `level` of `last` begins; it will report `frames` frames.
    fn level_start(&self, _level: u32, _last: u32, _frames: usize) {}
    /// One frame of the current level is done.
    fn frame_done(&self) {}
    /// Level `level` finished in `secs` seconds, its detail file `bytes` long.
    fn level_done(&self, _level: u32, _last: u32, _secs: f64, _bytes: u64) {}
    /// Something worth telling the user that is not an error.
    fn note(&self, _msg: &str) {}
    /// Whether the work should stop (the user interrupted it). Polled at
    /// safe points: between stages of `import`, frames and levels of
    /// `decompose`, windows of `bands`; the call then removes its
    /// temporaries and returns its error's `Interrupted` variant, keeping
    /// only what is complete.
    fn interrupted(&self) -> bool {
        false
    }
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {}
