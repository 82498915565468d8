//! The fuzz harness on stable Rust: mutated meshes through the readers and
//! the import, and (`--store`) mutated store files through `Store::open`,
//! `info` and `bands`, for N minutes; reports panics, hangs, peak memory
//! beyond the input's share, and store mutations that change the bands'
//! bytes without an error.
//!
//! `cargo run --release --example fuzz -- --minutes N --seeds DIR [--store]
//! [--seed S] [--timeout SECS] [--work DIR]`

#[path = "../tests/util/fuzz.rs"]
mod fuzz;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use fuzz::*;

struct Args {
    minutes: f64,
    seeds: PathBuf,
    store: bool,
    seed: u64,
    timeout: u64,
    work: Option<PathBuf>,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        minutes: 1.0,
        seeds: PathBuf::from("tests/data/fuzz-seeds"),
        store: false,
        seed: 1,
        timeout: 20,
        work: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--minutes" => a.minutes = value()?.parse().map_err(|e| format!("--minutes: {e}"))?,
            "--seeds" => a.seeds = PathBuf::from(value()?),
            "--store" => a.store = true,
            "--seed" => a.seed = value()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--timeout" => a.timeout = value()?.parse().map_err(|e| format!("--timeout: {e}"))?,
            "--work" => a.work = Some(PathBuf::from(value()?)),
            _ => return Err(format!("unknown argument {flag}")),
        }
    }
    Ok(a)
}

/// Counts and first examples of one kind of finding.
#[derive(Default)]
struct Finding {
    count: u64,
    examples: Vec<String>,
}

impl Finding {
    fn add(&mut self, example: String) {
        self.count += 1;
        if self.examples.len() < 5 {
            self.examples.push(example);
        }
    }
}

/// The process's peak resident memory since the last [`reset_peak`], in
/// bytes (Linux: `VmHWM`).
fn peak_rss() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: u64 = s
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb * 1024)
}

fn reset_peak() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("fuzz: {e}");
            std::process::exit(2);
        }
    };
    let seeds = match load_seeds(&args.seeds) {
        Ok(s) if !s.is_empty() => Arc::new(s),
        Ok(_) => {
            eprintln!(
                "fuzz: {}: no .ply, .stl, .obj or .off file",
                args.seeds.display()
            );
            std::process::exit(2);
        }
        Err(e) => {
            eprintln!("fuzz: {}: {e}", args.seeds.display());
            std::process::exit(2);
        }
    };
    let tmp = tempfile::tempdir().expect("temp dir");
    let work = Arc::new(
        args.work
            .clone()
            .unwrap_or_else(|| tmp.path().to_path_buf()),
    );
    std::fs::create_dir_all(work.as_path()).expect("work dir");
    // Panics are counted with their place; the default hook would print
    // each one.
    let place = Arc::new(Mutex::new(String::new()));
    {
        let place = place.clone();
        std::panic::set_hook(Box::new(move |info| {
            *place.lock().unwrap() = info
                .location()
                .map(|l| format!("{}:{}", l.file(), l.line()))
                .unwrap_or_default();
        }));
    }
    let store = args.store.then(|| {
        let dir = work.join("store-fixture");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Arc::new(StoreFixture::build(&dir))
    });
    eprintln!(
        "fuzz: {} seeds from {}, {}{} min, cases in {}",
        seeds.len(),
        args.seeds.display(),
        if store.is_some() {
            "store cases too, "
        } else {
            ""
        },
        args.minutes,
        work.display()
    );

    let guard = Guard::new(Duration::from_secs(args.timeout));
    let mut rng = Rng::new(args.seed);
    let t0 = Instant::now();
    let deadline = Duration::from_secs_f64(args.minutes * 60.0);
    let mut findings: BTreeMap<&'static str, Finding> = BTreeMap::new();
    let mut calls: BTreeMap<(String, &'static str), (u64, u64)> = BTreeMap::new();
    let (mut reader_cases, mut store_cases) = (0u64, 0u64);
    let mut store_outcomes = [0u64; 3];
    let mut changed_by_file: BTreeMap<String, u64> = BTreeMap::new();
    let baseline = peak_rss().unwrap_or(0);
    let mut hung = false;
    while t0.elapsed() < deadline && !hung {
        if let Some(fixture) = store.as_ref().filter(|_| rng.chance(25)) {
            let (f, s) = (fixture.clone(), rng.next_u64());
            store_cases += 1;
            match guard.run(move || f.run_case(&mut Rng::new(s))) {
                None => {
                    findings
                        .entry("hang (store)")
                        .or_default()
                        .add(format!("case seed {s}"));
                    hung = true;
                }
                Some((file, how, o)) => {
                    let example = format!("{file}: {how}");
                    match o {
                        StoreOutcome::Same => store_outcomes[0] += 1,
                        StoreOutcome::Refused(_) => store_outcomes[1] += 1,
                        StoreOutcome::Changed => {
                            store_outcomes[2] += 1;
                            *changed_by_file.entry(file.clone()).or_default() += 1;
                            findings
                                .entry("store mutation changed bands silently")
                                .or_default()
                                .add(example);
                        }
                        StoreOutcome::Panicked(p) => {
                            let at = place.lock().unwrap().clone();
                            findings
                                .entry("panic (store)")
                                .or_default()
                                .add(format!("{example}: {p} at {at}"));
                        }
                    }
                }
            }
            continue;
        }
        let seed = &seeds[rng.below(seeds.len())];
        let (bytes, how) = mutate(&mut rng, &seed.bytes, &seeds);
        reader_cases += 1;
        reset_peak();
        let (w, ext, len) = (work.clone(), seed.ext.clone(), bytes.len());
        let Some(results) = guard.run(move || run_reader_case(&w, &ext, &bytes, true)) else {
            findings.entry("hang").or_default().add(format!(
                "{}: {how} (the input is {}/case.{})",
                seed.name,
                work.display(),
                seed.ext
            ));
            hung = true;
            break;
        };
        if let Some(peak) = peak_rss() {
            // The input is mapped (and read again for the store): a few
            // times its size, plus a fixed allowance for the import.
            let allowed = baseline + 64 * len as u64 + (256 << 20);
            if peak > allowed {
                findings.entry("memory").or_default().add(format!(
                    "{}: {how}: peak {} MB for {len} bytes",
                    seed.name,
                    peak >> 20
                ));
            }
        }
        for (call, o) in results {
            let c = calls.entry((seed.ext.clone(), call)).or_default();
            match o {
                Outcome::Accepted => c.0 += 1,
                Outcome::Refused(msg) => {
                    c.1 += 1;
                    if !names_the_file(&msg, &seed.ext) || msg.contains('\n') {
                        findings
                            .entry("error not one line naming the file")
                            .or_default()
                            .add(format!("{}: {how}: {call}: {msg:?}", seed.name));
                    }
                }
                Outcome::Panicked(p) => {
                    let at = place.lock().unwrap().clone();
                    let kept = work.join(format!("panic-{reader_cases}.{}", seed.ext));
                    let _ = std::fs::copy(work.join(format!("case.{}", seed.ext)), &kept);
                    findings.entry("panic").or_default().add(format!(
                        "{}: {how}: {call}: {p} at {at} (input kept as {})",
                        seed.name,
                        kept.display()
                    ));
                }
            }
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "fuzz: {reader_cases} reader cases, {store_cases} store cases in {secs:.0} s ({:.0} cases/s)",
        (reader_cases + store_cases) as f64 / secs
    );
    println!("calls accepted / refused:");
    for ((ext, call), (ok, err)) in &calls {
        println!("  {ext:<4} {call:<24} {ok:>8} {err:>8}");
    }
    if store_cases > 0 {
        println!(
            "store cases: {} same bands, {} refused, {} changed bands silently",
            store_outcomes[0], store_outcomes[1], store_outcomes[2]
        );
        for (file, n) in &changed_by_file {
            println!("  changed silently by a mutation of {file}: {n}");
        }
    }
    if findings.is_empty() {
        println!("findings: none");
    }
    for (kind, f) in &findings {
        println!("{kind}: {}", f.count);
        for e in &f.examples {
            println!("  {e}");
        }
    }
    let failed = findings
        .keys()
        .any(|k| k.starts_with("panic") || k.starts_with("hang") || *k == "memory");
    if hung {
        // The stuck case thread cannot be joined.
        std::process::exit(1);
    }
    std::process::exit(i32::from(failed));
}
