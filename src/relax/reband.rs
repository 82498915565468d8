//! Re-banding a `gaussian` store: a cut-off its schedule lacks becomes a
//! level of its own, computed from the stored level below it by the heat
//! kernel's semigroup, so it costs only the passes between the two.
//!
//! For a new cut-off λ between the stored levels k and k+1
//! (λ_k < λ < λ_{k+1}; λ_0 = 0, M_0 the input):
//!
//! ```text
//! M_λ   = exp(−(τ(λ) − τ(λ_k)) L) M_k      the new level k+1
//! d_λ   = M_k − M_λ                       its detail
//! d'    = M_λ − M_{k+1}                   the detail of the old level k+1, now k+2
//! ```
//!
//! and every level above keeps its file. `M_k` and `M_{k+1}` are the
//! stored details replayed from the input (`M_l = M_{l−1} − d_l`, bitwise
//! what decompose computed), `M_{k+1}` is `approx.mb` when it is the last.
//! A cut-off above the last extends the schedule as decompose always did,
//! from `approx.mb`.
//!
//! The insertion commits by rewriting `decomp.mb` alone: its level map
//! ([`LevelLayout`](crate::store::LevelLayout)) renumbers the levels
//! above the new one without renaming a file. Before, the two new files
//! (fresh numbers, made durable) are of no level; after, the file of the
//! old detail of level k+1 is of none. Readers take no file of no level;
//! the next decompose removes them.

use std::path::Path;
use std::time::Instant;

use super::decompose::{
    DECOMPOSE_READS, DecomposeConfig, DecomposeError, DecomposeReport, GaussStep, Inserted,
    Pipeline, ToWriter, chebyshev_terms, check_scheme, execute, plan, tidy_levels, undo_level,
};
use super::gauss::RowScale;
use crate::cutoff::{from_mm, same_cutoff, to_mm};
use crate::progress::Progress;
use crate::store::codec::Codec;
use crate::store::level::{LevelShape, LevelWriter};
use crate::store::work::ScratchValues;
use crate::store::{Decomposition, Store, StoreError, temp_name, write_decomposition};
use crate::vocab::{LengthUnit, Scheme};

/// Adds the cut-offs `mm` (millimetres) to the schedule of the `gaussian`
/// store at `root`: those between its cut-offs are inserted, those above
/// the last extend it; those it has change nothing.
pub fn add_cutoffs(
    root: &Path,
    mm: &[f64],
    threads: Option<usize>,
    progress: &dyn Progress,
) -> Result<DecomposeReport, DecomposeError> {
    let cfg = with_cutoffs(&Store::open(root)?, mm, threads)?;
    super::decompose(root, &cfg, progress)
}

/// The checks of [`add_cutoffs`], without its work: whether adding `mm` to
/// the schedule of the store at `root` would be refused. Writes nothing.
pub fn check_add_cutoffs(root: &Path, mm: &[f64]) -> Result<(), DecomposeError> {
    let store = Store::open(root)?;
    let cfg = with_cutoffs(&store, mm, None)?;
    if planned(&store, &cfg)?.is_none() {
        plan(&store, &cfg)?;
    }
    Ok(())
}

/// The decompose that adds the cut-offs `mm` (millimetres) to the schedule
/// `store` records.
fn with_cutoffs(
    store: &Store,
    mm: &[f64],
    threads: Option<usize>,
) -> Result<DecomposeConfig, DecomposeError> {
    let root = &store.paths.root;
    let dpath = store.paths.decomposition();
    if !dpath.exists() {
        return Err(DecomposeError::Conflict {
            path: root.to_path_buf(),
            msg: format!(
                "store is not decomposed yet; run `meshbands decompose {} --scheme gaussian` first",
                root.display()
            ),
        });
    }
    let Scheme::Gaussian { cutoffs, units } = store.decomposition()?.scheme else {
        return Err(DecomposeError::Conflict {
            path: dpath,
            msg: "store was decomposed with relax, whose levels have no cut-off to add to; import again and decompose with --scheme gaussian".into(),
        });
    };
    let mut all = cutoffs;
    for &c in mm {
        let c = from_mm(c, units);
        if !all.iter().any(|&have| same_cutoff(have, c)) {
            all.push(c);
        }
    }
    all.sort_by(f64::total_cmp);
    Ok(DecomposeConfig {
        levels: all.len() as u32,
        threads,
        scheme: Scheme::Gaussian {
            cutoffs: all,
            units,
        },
        ..Default::default()
    })
}

/// A re-band decided before anything is written.
pub(super) struct Reband {
    recorded: Decomposition,
    /// Cut-offs below the recorded last one, ascending, in mesh units.
    inserts: Vec<f64>,
    /// The schedule once they and those above the last are in.
    wanted: Vec<f64>,
    units: LengthUnit,
    bound: f64,
}

/// The re-band `cfg` asks of `store`, if it asks for one: a `gaussian`
/// schedule holding every recorded cut-off (to 1e-9) and at least one new
/// one below the last. Every check of the whole run is made here; anything
/// else (a plain extension, another scheme) is `decompose`'s to plan or
/// refuse.
pub(super) fn planned(
    store: &Store,
    cfg: &DecomposeConfig,
) -> Result<Option<Reband>, DecomposeError> {
    let dpath = store.paths.decomposition();
    if !dpath.exists() {
        return Ok(None);
    }
    let recorded = store.decomposition()?;
    let (
        Scheme::Gaussian {
            cutoffs: have,
            units,
        },
        Scheme::Gaussian {
            cutoffs: asked,
            units: asked_units,
        },
    ) = (&recorded.scheme, &cfg.scheme)
    else {
        return Ok(None);
    };
    let last = *have.last().expect("a schedule has a cut-off");
    let fresh: Vec<f64> = asked
        .iter()
        .copied()
        .filter(|&c| !have.iter().any(|&h| same_cutoff(h, c)))
        .collect();
    let all_kept = have
        .iter()
        .all(|&h| asked.iter().any(|&c| same_cutoff(h, c)));
    if units != asked_units || !all_kept || !fresh.iter().any(|&c| c < last) {
        return Ok(None);
    }
    let mm = |c: f64| to_mm(c, *units);
    if let Some(t) = recorded.tolerance {
        return Err(DecomposeError::Conflict {
            path: dpath,
            msg: format!(
                "cut-off {} mm would be a level between stored ones, but the store's details are quantised within {t:e}: the level below it is known only within that bound, and its bands could not keep it; import again and decompose with --cutoffs {}",
                mm(fresh[0]),
                listed(&merged(have, &fresh), *units, ",")
            ),
        });
    }
    if cfg.tolerance.is_some() {
        return Err(DecomposeError::Conflict {
            path: dpath,
            msg: format!(
                "store was decomposed with lossless details, not tolerance {:?}; import again to change it",
                cfg.tolerance
            ),
        });
    }
    let wanted = merged(have, &fresh);
    let scheme = Scheme::Gaussian {
        cutoffs: wanted.clone(),
        units: *units,
    };
    let bound = check_scheme(store, &scheme, wanted.len() as u32)?.expect("gaussian");
    Ok(Some(Reband {
        inserts: fresh.iter().copied().filter(|&c| c < last).collect(),
        wanted,
        units: *units,
        bound,
        recorded,
    }))
}

/// The recorded cut-offs and the fresh ones, ascending.
fn merged(have: &[f64], fresh: &[f64]) -> Vec<f64> {
    let mut all: Vec<f64> = have.iter().chain(fresh).copied().collect();
    all.sort_by(f64::total_cmp);
    all
}

/// Cut-offs in millimetres, joined by `sep`.
fn listed(cutoffs: &[f64], units: LengthUnit, sep: &str) -> String {
    cutoffs
        .iter()
        .map(|&c| format!("{}", to_mm(c, units)))
        .collect::<Vec<_>>()
        .join(sep)
}

/// Carries out a re-band: finishes what the recorded schedule has left
/// (an interrupted decompose), inserts each new cut-off below the last,
/// then extends by those above it.
pub(super) fn run(
    store: &Store,
    cfg: &DecomposeConfig,
    rb: Reband,
    progress: &dyn Progress,
) -> Result<DecomposeReport, DecomposeError> {
    let mut done = DecomposeReport::default();
    let recorded_levels = rb.recorded.scheduled_levels().expect("gaussian");
    let finished = store
        .approx()?
        .map_or(0, |a| rb.recorded.level_of_label(a.level));
    if finished < recorded_levels {
        let first = DecomposeConfig {
            levels: recorded_levels,
            scheme: rb.recorded.scheme.clone(),
            tolerance: None,
            ..cfg.clone()
        };
        let p = plan(store, &first)?;
        done = execute(store, &first, p, progress)?;
    }
    store.verify(&DECOMPOSE_READS)?;
    tidy_levels(store, &rb.recorded, progress);
    let scale = RowScale::of_store(store)?;
    for &cutoff in &rb.inserts {
        let decomp = store.decomposition()?;
        let ins = insert(
            store,
            &decomp,
            cutoff,
            &scale,
            rb.bound,
            cfg.chunk_rows,
            progress,
        )?;
        done.passes += ins.passes;
        done.inserted.push(ins);
    }
    let rest = DecomposeConfig {
        levels: rb.wanted.len() as u32,
        scheme: Scheme::Gaussian {
            cutoffs: rb.wanted,
            units: rb.units,
        },
        ..cfg.clone()
    };
    let p = plan(store, &rest)?;
    let mut report = execute(store, &rest, p, progress)?;
    report.passes += done.passes;
    report.replayed += done.replayed;
    done.computed.append(&mut report.computed);
    report.computed = done.computed;
    report.inserted = done.inserted;
    Ok(report)
}

/// Inserts `cutoff` (mesh units, between two cut-offs of `decomp` or
/// below its first) into a finished lossless decomposition: the new
/// level's file and the rewritten detail of the level above it, made
/// durable under fresh numbers, then `decomp.mb` with the longer schedule,
/// then the replaced file removed.
fn insert(
    store: &Store,
    decomp: &Decomposition,
    cutoff: f64,
    scale: &RowScale<'_>,
    bound: f64,
    chunk_rows: usize,
    progress: &dyn Progress,
) -> Result<Inserted, DecomposeError> {
    let t0 = Instant::now();
    let paths = &store.paths;
    let Scheme::Gaussian { cutoffs, units } = &decomp.scheme else {
        unreachable!("planned for gaussian stores only")
    };
    let levels = cutoffs.len() as u32;
    let k = cutoffs.iter().filter(|&&c| c < cutoff).count();
    assert!(k < cutoffs.len(), "an insertion is below the last cut-off");
    let approx = store.approx()?.ok_or_else(|| StoreError::Corrupt {
        path: paths.approx(),
        msg: "byte 16: not a level of this store's shape".into(),
    })?;
    if decomp.level_of_label(approx.level) != levels {
        return Err(DecomposeError::Conflict {
            path: paths.approx(),
            msg: format!(
                "holds level {} of {levels}: the decomposition is unfinished",
                decomp.level_of_label(approx.level)
            ),
        });
    }
    // The work buffers of a finished decomposition hold nothing a resume
    // needs, and their labels would not survive the renumbering.
    for w in 0..crate::store::work::WORK_BUFFERS {
        let _ = std::fs::remove_file(paths.work(w));
    }
    let mm = |c: f64| to_mm(c, *units);
    progress.stage(&format!(
        "re-band: cut-off {} mm, level {} of {}",
        mm(cutoff),
        k + 1,
        levels + 1
    ));
    let (n, width) = (store.vertex_count(), store.width());
    let len = n * width;
    let scratch = |w: usize| {
        ScratchValues::create(
            &temp_name(&paths.levels().join(format!("reband-{w}.mb")), "tmp"),
            len,
        )
    };
    // M_k and M_{k+1}, in either of two buffers.
    let mut bufs = [scratch(0)?, scratch(1)?];
    let mut held: Option<usize> = None;
    let level_above = |held: Option<usize>, bufs: &mut [ScratchValues; 2], level: u32| {
        let to = held.map_or(0, |h| 1 - h);
        let lf = store.level_file(decomp, level)?;
        match held {
            None => undo_level(&lf, store.values.values(), bufs[to].values_mut())?,
            Some(h) => {
                let [a, b] = bufs.get_disjoint_mut([h, to]).expect("two buffers");
                undo_level(&lf, a.values(), b.values_mut())?;
            }
        }
        Ok::<usize, StoreError>(to)
    };
    for level in 1..=k as u32 {
        if progress.interrupted() {
            return Err(interrupted(store, cutoff, *units));
        }
        held = Some(level_above(held, &mut bufs, level)?);
    }
    let above = if k + 1 == cutoffs.len() {
        let to = held.map_or(0, |h| 1 - h);
        bufs[to].values_mut().copy_from_slice(approx.values());
        to
    } else {
        level_above(held, &mut bufs, k as u32 + 1)?
    };
    let mut new_level = scratch(2)?;
    let mut terms = chebyshev_terms(store, len)?;
    let from = if k == 0 { 0.0 } else { cutoffs[k - 1] };
    let step = GaussStep::between(scale, bound, from, cutoff);
    let files = {
        let f = decomp.next_free_file(&paths.detail_files());
        [f, f + 1]
    };
    let shape = |file: u32| LevelShape {
        level: file,
        rows: n as u64,
        width: width as u32,
        frame_rows: decomp.frame_rows,
        codec: Codec::Lossless,
    };
    let (below, above): (&[f64], &mut [f64]) = match held {
        None => (store.values.values(), bufs[above].values_mut()),
        Some(h) => {
            let [x, y] = bufs.get_disjoint_mut([h, above]).expect("two buffers");
            (x.values(), y.values_mut())
        }
    };
    let (pipe, writer_ends, done_rx) = Pipeline::new(width, chunk_rows, progress);
    let (k1, k2) = (k as u32 + 1, k as u32 + 2);
    // Each level's seconds, to its end handed to the writer.
    let mut secs = [0.0; 2];
    let written = std::thread::scope(|s| -> Result<bool, StoreError> {
        let writer = s.spawn(move || writer_ends.run());
        let streamed = (|| -> Result<bool, StoreError> {
            let sh = shape(files[0]);
            let lw = LevelWriter::create(&paths.level(files[0]), sh, store.id)?;
            if pipe.tx.send(ToWriter::Begin(Box::new(lw), k1)).is_err() {
                return Ok(false);
            }
            progress.level_start(k1, levels + 1, sh.frame_count() * step.passes());
            let next = new_level.values_mut();
            if pipe.gaussian(&step, &mut terms, sh, below, next).is_none()
                || pipe.tx.send(ToWriter::End).is_err()
            {
                return Ok(false);
            }
            secs[0] = t0.elapsed().as_secs_f64();
            let sh = shape(files[1]);
            let lw = LevelWriter::create(&paths.level(files[1]), sh, store.id)?;
            if pipe.tx.send(ToWriter::Begin(Box::new(lw), k2)).is_err() {
                return Ok(false);
            }
            progress.level_start(k2, levels + 1, sh.frame_count());
            // The old level k+1 keeps its values, which the details above
            // it are taken from; only its detail is new.
            let prev = new_level.values();
            let rewritten = pipe.stream(sh, prev, above, &|r0, o, d| {
                let at = r0 * width;
                for ((d, o), p) in d.iter_mut().zip(o.iter()).zip(&prev[at..]) {
                    *d = p - o;
                }
            });
            secs[1] = t0.elapsed().as_secs_f64() - secs[0];
            Ok(rewritten.is_some() && pipe.tx.send(ToWriter::End).is_ok())
        })();
        drop(pipe);
        // A failed send means the writer stopped on an error: this join
        // returns it.
        writer.join().expect("level writer thread panicked")?;
        streamed
    })?;
    if !written {
        return Err(interrupted(store, cutoff, *units));
    }
    for (level, bytes) in done_rx.try_iter() {
        progress.level_done(level, levels + 1, secs[(level - k1) as usize], bytes);
    }
    let secs = t0.elapsed().as_secs_f64();
    let (next, replaced) = decomp.with_inserted(cutoff, k, files);
    write_decomposition(&paths.decomposition(), &next, store.id)?;
    let _ = std::fs::remove_file(paths.level(replaced));
    crate::store::sync_dir(&paths.decomposition());
    let place = match k {
        0 => format!("below the first ({} mm)", mm(cutoffs[0])),
        _ => format!("between {} and {} mm", mm(cutoffs[k - 1]), mm(cutoffs[k])),
    };
    let moved = match levels - k as u32 {
        1 => format!("level {k1} is now {k2}"),
        _ => format!("levels {k1}-{levels} are now {k2}-{}", levels + 1),
    };
    progress.note(&format!(
        "{}: inserted cut-off {} mm as level {k1} of {}, {place} ({moved}): {} passes, {secs:.2} s",
        paths.root.display(),
        mm(cutoff),
        levels + 1,
        step.passes(),
    ));
    Ok(Inserted {
        cutoff,
        level: k1,
        passes: step.passes() as u64,
        secs,
    })
}

fn interrupted(store: &Store, cutoff: f64, units: LengthUnit) -> DecomposeError {
    DecomposeError::RebandInterrupted {
        path: store.paths.root.clone(),
        cutoff_mm: to_mm(cutoff, units),
    }
}
