//! A fixed, repeatable slice of the fuzz harness (`examples/fuzz.rs` runs
//! it for minutes): mutated meshes from tests/data/fuzz-seeds through the
//! readers and the import, mutated store files through `Store::open`,
//! `info` and `bands`. Any panic or hang fails.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::util::fuzz::*;

/// Longer than any case takes on a loaded machine, by far.
const CASE_LIMIT: Duration = Duration::from_secs(30);

#[test]
fn two_thousand_mutated_meshes_neither_panic_nor_hang_the_readers() {
    let seeds = Arc::new(
        load_seeds(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz-seeds")).unwrap(),
    );
    assert!(seeds.len() >= 10, "{} seeds", seeds.len());
    let work = Arc::new(tempfile::tempdir().unwrap());
    let guard = Guard::new(CASE_LIMIT);
    let mut rng = Rng::new(0x6d65_7368_6261_6e64);
    let (t0, mut accepted, mut refused) = (Instant::now(), 0, 0);
    for case in 0..2000 {
        let seed = &seeds[case % seeds.len()];
        let (bytes, how) = mutate(&mut rng, &seed.bytes, &seeds);
        let (w, ext, b) = (work.clone(), seed.ext.clone(), bytes.clone());
        // Every fourth case is imported too (a store is a dozen files).
        let import = case % 4 == 0;
        let Some(results) = guard.run(move || run_reader_case(w.path(), &ext, &b, import)) else {
            panic!(
                "case {case} ({}: {how}) runs past {CASE_LIMIT:?}",
                seed.name
            );
        };
        for (call, o) in results {
            match o {
                Outcome::Accepted => accepted += 1,
                Outcome::Refused(_) => refused += 1,
                Outcome::Panicked(p) => {
                    panic!("case {case} ({}: {how}): {call} panicked: {p}", seed.name)
                }
            }
        }
    }
    eprintln!(
        "fuzz readers: 2000 cases, {accepted} calls accepted, {refused} refused, in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    assert!(accepted > 0 && refused > 0, "the mutations reach both ways");
}

#[test]
fn mutated_store_files_neither_panic_nor_hang_bands() {
    let dir = tempfile::tempdir().unwrap();
    let fixture = Arc::new(StoreFixture::build(dir.path()));
    let guard = Guard::new(CASE_LIMIT);
    let mut rng = Rng::new(0x7374_6f72_6573);
    let (t0, mut same, mut refused, mut changed) = (Instant::now(), 0, 0, Vec::new());
    for case in 0..300 {
        let f = fixture.clone();
        let seed = rng.next_u64();
        let Some((file, how, o)) = guard.run(move || f.run_case(&mut Rng::new(seed))) else {
            panic!("store case {case} runs past {CASE_LIMIT:?}");
        };
        match o {
            StoreOutcome::Same => same += 1,
            StoreOutcome::Refused(_) => refused += 1,
            StoreOutcome::Changed => changed.push(format!("{file}: {how}")),
            StoreOutcome::Panicked(p) => panic!("store case {case} ({file}: {how}): {p}"),
        }
    }
    // Mutations that bands does not notice yet are recorded, not failed:
    // store files get checksums of their bodies separately.
    eprintln!(
        "fuzz stores: 300 cases, {same} same bands, {refused} refused, {} changed bands silently (e.g. {:?}), in {:.1} s",
        changed.len(),
        changed.iter().take(3).collect::<Vec<_>>(),
        t0.elapsed().as_secs_f64()
    );
    assert!(refused > 0, "the mutations are noticed at least sometimes");
}
