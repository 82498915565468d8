//! The fuzz engine of `examples/fuzz.rs` and of the fuzz test: seeds,
//! mutations, and cases run under a guard (a panic is caught, a hang timed
//! out). Reader cases feed a mutated mesh file to `read_mesh` and to the
//! streaming `import`; store cases mutate one file of a small decomposed
//! store and run `Store::open`, `info` and `bands`, whose outputs must be
//! the unmutated store's or an error.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use meshbands::bands::{BandsConfig, bands};
use meshbands::import::{ImportConfig, ReadOptions, Weld, import_mesh, read_mesh};
use meshbands::progress::Silent;
use meshbands::relax::{DecomposeConfig, decompose};
use meshbands::store::Store;
use meshbands::synth::{Surface, SynthConfig, generate};

/// SplitMix64: a fixed stream from any seed, so a run is repeatable.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    pub fn chance(&mut self, per_cent: u64) -> bool {
        self.next_u64() % 100 < per_cent
    }
}

/// A mesh file to mutate.
#[derive(Debug, Clone)]
pub struct Seed {
    pub name: String,
    /// Lower-case extension: ply, stl, obj or off.
    pub ext: String,
    pub bytes: Vec<u8>,
}

/// The mesh files (`.ply`, `.stl`, `.obj`, `.off`) of `dir`, by name.
pub fn load_seeds(dir: &Path) -> std::io::Result<Vec<Seed>> {
    let mut seeds = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let path = e?.path();
        let ext = path
            .extension()
            .map(|x| x.to_string_lossy().to_lowercase())
            .unwrap_or_default();
        if ["ply", "stl", "obj", "off"].contains(&ext.as_str()) && path.is_file() {
            seeds.push(Seed {
                name: path.file_name().unwrap().to_string_lossy().into_owned(),
                ext,
                bytes: std::fs::read(&path)?,
            });
        }
    }
    seeds.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(seeds)
}

/// Numbers a header or a text mesh is likely to mishandle.
const NUMBERS: &[&str] = &[
    "0",
    "-1",
    "1",
    "2",
    "3",
    "255",
    "256",
    "65536",
    "2147483647",
    "2147483648",
    "-2147483649",
    "4294967295",
    "4294967296",
    "1000000000000",
    "18446744073709551615",
    "18446744073709551616",
    "99999999999999999999999999",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "1e400",
    "4.9e-324",
    "-0",
    "0x10",
    "1.5",
    "",
];

/// 32-bit words a binary mesh is likely to mishandle.
const WORDS: &[u32] = &[
    0,
    1,
    3,
    0x7f,
    0x80,
    0xff,
    0x100,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0xffff_fffe,
    0x7fc0_0000, // f32 NaN
    0x7f80_0000, // f32 +inf
    0xff80_0000, // f32 -inf
    0x7f7f_ffff, // f32 max
];

/// Applies one to four mutations to `bytes` (`others`: seeds to splice
/// from); returns the result and what was done, for a report.
pub fn mutate(rng: &mut Rng, bytes: &[u8], others: &[Seed]) -> (Vec<u8>, String) {
    let mut b = bytes.to_vec();
    let mut done = Vec::new();
    let count = if rng.chance(70) { 1 } else { 2 + rng.below(3) };
    for _ in 0..count {
        done.push(mutate_once(rng, &mut b, others));
    }
    (b, done.join(", "))
}

fn mutate_once(rng: &mut Rng, b: &mut Vec<u8>, others: &[Seed]) -> String {
    let len = b.len();
    let at = |rng: &mut Rng| rng.below(len.max(1));
    match rng.below(10) {
        0 if len > 0 => {
            let (i, bit) = (at(rng), rng.below(8));
            b[i] ^= 1 << bit;
            format!("flip bit {bit} of byte {i}")
        }
        1 if len > 0 => {
            let i = at(rng);
            let v = [0u8, 0xff, 0x7f, 0x80, b'\n', b' ', b'-', b'.', b'9', b'e'][rng.below(10)];
            b[i] = v;
            format!("byte {i} = {v:#04x}")
        }
        2 => {
            let keep = at(rng);
            b.truncate(keep);
            format!("truncate to {keep}")
        }
        3 => {
            let i = rng.below(len + 1);
            let n = 1 + rng.below(64);
            let chunk: Vec<u8> = if rng.chance(50) && len > 0 {
                let from = at(rng);
                b[from..(from + n).min(len)].to_vec()
            } else {
                (0..n).map(|_| rng.next_u64() as u8).collect()
            };
            let n = chunk.len();
            b.splice(i..i, chunk);
            format!("insert {n} bytes at {i}")
        }
        4 if len > 0 => {
            let i = at(rng);
            let n = (1 + rng.below(64)).min(len - i);
            b.drain(i..i + n);
            format!("delete {n} bytes at {i}")
        }
        5 | 6 => edit_number(rng, b),
        7 if len >= 4 => {
            let i = if rng.chance(50) {
                at(rng) & !3
            } else {
                at(rng)
            };
            let i = i.min(len - 4);
            let w = WORDS[rng.below(WORDS.len())];
            let bytes = if rng.chance(50) {
                w.to_le_bytes()
            } else {
                w.to_be_bytes()
            };
            b[i..i + 4].copy_from_slice(&bytes);
            format!("word {w:#x} at {i}")
        }
        8 if !others.is_empty() => {
            let o = &others[rng.below(others.len())];
            let cut = rng.below(len + 1);
            let from = rng.below(o.bytes.len() + 1);
            b.truncate(cut);
            b.extend_from_slice(&o.bytes[from..]);
            format!("splice {} from {from} at {cut}", o.name)
        }
        _ if len > 0 => {
            // A line (or 16 bytes) repeated: counts no longer match.
            let i = at(rng);
            let end = b[i..]
                .iter()
                .position(|&c| c == b'\n')
                .map_or((i + 16).min(len), |p| i + p + 1);
            let line = b[i..end].to_vec();
            let times = 1 + rng.below(4);
            for _ in 0..times {
                b.splice(end..end, line.iter().copied());
            }
            format!("repeat bytes {i}..{end} {times} times")
        }
        _ => {
            b.extend_from_slice(b"0\n");
            "append \"0\\n\"".into()
        }
    }
}

/// Replaces one ASCII number of `b` (a header count, a coordinate, an
/// index), more often one in the first 512 bytes, by one of [`NUMBERS`].
fn edit_number(rng: &mut Rng, b: &mut Vec<u8>) -> String {
    let numeric = |c: u8| c.is_ascii_digit() || b"+-.eE".contains(&c);
    let mut runs = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let mut s = i;
            while s > 0 && numeric(b[s - 1]) {
                s -= 1;
            }
            let mut e = i;
            while e < b.len() && numeric(b[e]) {
                e += 1;
            }
            runs.push((s, e));
            i = e;
        } else {
            i += 1;
        }
    }
    if runs.is_empty() {
        return "no number to edit".into();
    }
    let head: Vec<_> = runs.iter().copied().filter(|r| r.0 < 512).collect();
    let pool = if !head.is_empty() && rng.chance(60) {
        &head
    } else {
        &runs
    };
    let (s, e) = pool[rng.below(pool.len())];
    let old = String::from_utf8_lossy(&b[s..e]).into_owned();
    let new = match rng.below(5) {
        0 => old
            .parse::<i64>()
            .map_or_else(|_| "1".into(), |v| v.wrapping_add(1).to_string()),
        1 => old
            .parse::<i64>()
            .map_or_else(|_| "-1".into(), |v| v.wrapping_sub(1).to_string()),
        _ => NUMBERS[rng.below(NUMBERS.len())].to_string(),
    };
    b.splice(s..e, new.bytes());
    format!("number {old:?} at {s} -> {new:?}")
}

/// How one library call took a case.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Accepted,
    /// An error: its message.
    Refused(String),
    /// A panic: its message.
    Panicked(String),
}

/// Runs `f`, turning a panic into [`Outcome::Panicked`].
pub fn outcome<T, E: std::fmt::Display>(f: impl FnOnce() -> Result<T, E>) -> Outcome {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(_)) => Outcome::Accepted,
        Ok(Err(e)) => Outcome::Refused(e.to_string()),
        Err(p) => Outcome::Panicked(
            p.downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".into()),
        ),
    }
}

/// Inputs at most this long are also imported into a store (the import
/// writes a dozen files; readers alone are much faster).
pub const IMPORT_LIMIT: usize = 64 << 10;

/// Writes the case to `work/case.EXT` and runs the readers on it, and the
/// import too if `import` and the input is at most [`IMPORT_LIMIT`] long:
/// returns each call's name and outcome. The file is left in place, so
/// that if the process dies it is the input that killed it.
pub fn run_reader_case(
    work: &Path,
    ext: &str,
    bytes: &[u8],
    import: bool,
) -> Vec<(&'static str, Outcome)> {
    let path = work.join(format!("case.{ext}"));
    std::fs::write(&path, bytes).expect("write the case");
    let mut out = vec![
        (
            "read_mesh",
            outcome(|| read_mesh(&path, &ReadOptions::default())),
        ),
        (
            "read_mesh(field, weld)",
            outcome(|| {
                let opts = ReadOptions {
                    field: Some("confidence".into()),
                    weld: Weld::Always,
                };
                read_mesh(&path, &opts)
            }),
        ),
    ];
    if import && bytes.len() <= IMPORT_LIMIT {
        let store = work.join("case.store");
        let cfg = ImportConfig {
            force: true,
            ..Default::default()
        };
        out.push((
            "import",
            outcome(|| meshbands::import::import(&path, &store, &cfg, &Silent)),
        ));
        let _ = std::fs::remove_dir_all(&store);
    }
    out
}

/// Whether an error message names the file it is about (every message
/// should).
pub fn names_the_file(msg: &str, ext: &str) -> bool {
    msg.contains(&format!("case.{ext}")) || msg.contains("case.store")
}

/// Runs jobs on a thread of its own and waits for each at most `limit`: a
/// job that takes longer is a hang (the thread is then lost; the guard
/// must not be used again).
pub struct Guard {
    jobs: mpsc::Sender<Box<dyn FnOnce() + Send>>,
    limit: Duration,
}

impl Guard {
    pub fn new(limit: Duration) -> Guard {
        let (jobs, rx) = mpsc::channel::<Box<dyn FnOnce() + Send>>();
        std::thread::Builder::new()
            .name("fuzz-case".into())
            .spawn(move || {
                for job in rx {
                    job();
                }
            })
            .expect("spawn the case thread");
        Guard { jobs, limit }
    }

    /// `f()`, or `None` if it did not finish within the limit.
    pub fn run<T: Send + 'static>(&self, f: impl FnOnce() -> T + Send + 'static) -> Option<T> {
        let (tx, rx) = mpsc::channel();
        self.jobs
            .send(Box::new(move || {
                let _ = tx.send(f());
            }))
            .expect("case thread alive");
        rx.recv_timeout(self.limit).ok()
    }
}

/// A small decomposed store and what `bands` writes from it, to mutate
/// one file at a time.
pub struct StoreFixture {
    pub store: PathBuf,
    out: PathBuf,
    /// The store's files (path relative to the store, bytes), unmutated.
    pub files: Vec<(String, Vec<u8>)>,
    /// `bands`' outputs from the unmutated store.
    baseline: Vec<(String, Vec<u8>)>,
}

/// What a store case gave.
#[derive(Debug, Clone, PartialEq)]
pub enum StoreOutcome {
    /// `bands` wrote the unmutated store's bytes.
    Same,
    /// A call refused the store: its message.
    Refused(String),
    /// `bands` succeeded with other bytes: the mutation went unnoticed.
    Changed,
    Panicked(String),
}

impl StoreFixture {
    /// An open 24 × 24 saddle (rim file, end effects), 6 levels, in `dir`.
    pub fn build(dir: &Path) -> StoreFixture {
        let mut cfg = SynthConfig::new(Surface::Saddle);
        cfg.grid = 24;
        let s = generate(&cfg);
        let store = dir.join("store");
        let icfg = ImportConfig::default();
        import_mesh(
            &s.mesh,
            Path::new("saddle"),
            "synth",
            0,
            &store,
            &icfg,
            &Silent,
        )
        .expect("import the store fixture");
        let dcfg = DecomposeConfig {
            levels: 6,
            threads: Some(1),
            ..Default::default()
        };
        decompose(&store, &dcfg, &Silent).expect("decompose the store fixture");
        let mut files = Vec::new();
        walk(&store, &store, &mut files);
        files.retain(|(name, _)| name != "lock");
        let out = dir.join("bands");
        let mut f = StoreFixture {
            store,
            out,
            files,
            baseline: Vec::new(),
        };
        f.baseline = match f.bands() {
            Ok(b) => b,
            Err(e) => panic!("bands of the store fixture: {e}"),
        };
        f
    }

    /// Mutates one file of the store, runs the readers, and puts the file
    /// back. Returns the file, the mutation and the outcome.
    pub fn run_case(&self, rng: &mut Rng) -> (String, String, StoreOutcome) {
        let (name, bytes) = &self.files[rng.below(self.files.len())];
        let (mutated, how) = mutate(rng, bytes, &[]);
        std::fs::write(self.store.join(name), &mutated).expect("write the mutated file");
        let opened = outcome(|| Store::open(&self.store));
        let got = match opened {
            Outcome::Accepted => match outcome(|| meshbands::info::info(&self.store, false)) {
                Outcome::Panicked(p) => StoreOutcome::Panicked(format!("info: {p}")),
                _ => {
                    let mut bands_out = None;
                    let o = outcome(|| {
                        self.bands().map(|b| {
                            bands_out = Some(b);
                        })
                    });
                    match (o, bands_out) {
                        (Outcome::Panicked(p), _) => StoreOutcome::Panicked(format!("bands: {p}")),
                        (Outcome::Refused(e), _) => StoreOutcome::Refused(e),
                        (Outcome::Accepted, Some(b)) if b == self.baseline => StoreOutcome::Same,
                        (Outcome::Accepted, _) => StoreOutcome::Changed,
                    }
                }
            },
            Outcome::Refused(e) => StoreOutcome::Refused(e),
            Outcome::Panicked(p) => StoreOutcome::Panicked(format!("Store::open: {p}")),
        };
        self.restore();
        (name.clone(), how, got)
    }

    /// `bands` (default split) into the output directory: its files.
    fn bands(&self) -> Result<Vec<(String, Vec<u8>)>, meshbands::bands::BandsError> {
        let _ = std::fs::remove_dir_all(&self.out);
        let cfg = BandsConfig {
            threads: Some(1),
            ..Default::default()
        };
        bands(&self.store, &self.out, &cfg, &Silent)?;
        let mut files = Vec::new();
        walk(&self.out, &self.out, &mut files);
        Ok(files)
    }

    /// Puts every file back as it was and removes any the case added.
    fn restore(&self) {
        let mut now = Vec::new();
        walk(&self.store, &self.store, &mut now);
        for (name, bytes) in &now {
            match self.files.iter().find(|f| &f.0 == name) {
                Some((_, orig)) if orig == bytes => {}
                Some((_, orig)) => std::fs::write(self.store.join(name), orig).unwrap(),
                None if name == "lock" => {}
                None => std::fs::remove_file(self.store.join(name)).unwrap(),
            }
        }
        for (name, orig) in &self.files {
            if !now.iter().any(|f| &f.0 == name) {
                std::fs::write(self.store.join(name), orig).unwrap();
            }
        }
    }
}

/// The files under `dir` (relative to `root`, `/`-separated) and their bytes.
fn walk(root: &Path, dir: &Path, out: &mut Vec<(String, Vec<u8>)>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(root, &p, out);
        } else {
            let name = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            out.push((name, std::fs::read(&p).unwrap_or_default()));
        }
    }
    out.sort();
}
