//! What a job finds in its output directory: a store it may keep (imported
//! from the same source with the same settings, so a killed run resumes),
//! one it must not replace without leave, and the band files an earlier
//! run wrote that are no longer asked for.

use std::path::{Path, PathBuf};

use crate::import::{ImportConfig, ImportError};
use crate::store::{self, Manifest};
use crate::vocab::Scheme;
use crate::vocab::{Field, LengthUnit};

use super::{JobError, Source};

/// The source's name in the manifest of a store of the built-in saddle.
pub(crate) const BUILTIN_SOURCE: &str = "<built-in saddle>";

/// What is at the job's store path.
#[derive(Debug)]
pub(crate) enum Found {
    Nothing,
    /// A store of this source and these import settings.
    Same(Box<Manifest>),
    /// A store of another source or other settings: `why`.
    Other {
        why: String,
    },
}

/// Looks at `store` for a job importing `source` with `cfg`: nothing, the
/// same store, or another one. Anything there that is not a store is
/// refused, as import refuses it.
pub(crate) fn look(store: &Path, source: &Source, cfg: &ImportConfig) -> Result<Found, JobError> {
    match std::fs::symlink_metadata(store) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Found::Nothing),
        Err(e) => return Err(JobError::io(store, e)),
        Ok(_) => {}
    }
    if let Some(why) = store::not_a_store(store)? {
        return Err(JobError::Import(ImportError::NotAStore {
            path: store.to_path_buf(),
            why,
        }));
    }
    let m = match store::read_manifest(&store::StorePaths::new(store).manifest()) {
        Ok(m) => m,
        Err(e) => {
            return Ok(Found::Other {
                why: format!("its manifest cannot be read ({e})"),
            });
        }
    };
    let units = super::planned_units(cfg.units, source);
    if let Some(why) = other_source(&m, source)?.or_else(|| other_settings(&m, cfg, units)) {
        return Ok(Found::Other { why });
    }
    Ok(Found::Same(Box::new(m)))
}

/// Why the store `m` was not imported from `source`, if it was not: the
/// size, modification time and SHA-256 the manifest records must all match.
fn other_source(m: &Manifest, source: &Source) -> Result<Option<String>, JobError> {
    match source {
        Source::Builtin => Ok((m.source_path != BUILTIN_SOURCE).then(|| {
            format!(
                "it was imported from {}, not the built-in saddle",
                m.source_path
            )
        })),
        Source::Store(_) => Ok(None),
        Source::Mesh(path) => {
            let id = SourceId::of(path)?;
            let r = &m.recorded;
            let Some(sha) = &r.source_sha256 else {
                return Ok(Some(
                    "its manifest does not record the source's SHA-256 (an older release imported it)".into(),
                ));
            };
            if m.source_bytes != id.bytes || r.source_mtime != Some(id.mtime_secs()) {
                return Ok(Some(format!(
                    "it was imported from {} of {} bytes modified at {}, and {} is {} bytes modified at {}",
                    m.source_path,
                    m.source_bytes,
                    r.source_mtime
                        .map_or("an unknown time".into(), |t| t.to_string()),
                    path.display(),
                    id.bytes,
                    id.mtime_secs()
                )));
            }
            let now = sha256_file(path)?;
            Ok((&now != sha).then(|| {
                format!(
                    "it was imported from a file of SHA-256 {sha}, and {} has {now}",
                    path.display()
                )
            }))
        }
    }
}

/// Why the store `m` was not imported with `cfg`, if it was not (the
/// settings that change its bytes and that its manifest records; a store
/// that records no vertex areas has barycentric ones); `units`: the unit
/// the import would give it.
fn other_settings(m: &Manifest, cfg: &ImportConfig, units: LengthUnit) -> Option<String> {
    let field_now = match (&cfg.field, cfg.reference) {
        (_, Some(k)) => format!("heights over a {}", k.name()),
        (Some(f), None) => format!("the field `{f}`"),
        (None, None) => "positions".to_string(),
    };
    let field_then = match &m.field {
        Field::Xyz => "positions".to_string(),
        Field::Scalar(f) => format!("the field `{f}`"),
        Field::Residual(r) => format!("heights over a {}", r.kind.name()),
    };
    let differs = [
        (field_then != field_now).then(|| format!("it relaxes {field_then}, not {field_now}")),
        (m.weights != cfg.weights).then(|| {
            format!(
                "its weights are {}, not {}",
                m.weights.name(),
                cfg.weights.name()
            )
        }),
        (m.boundary != cfg.boundary).then(|| {
            format!(
                "its boundary is {}, not {}",
                m.boundary.name(),
                cfg.boundary.name()
            )
        }),
        (m.vertex_areas() != cfg.areas).then(|| {
            format!(
                "its vertex areas are {}{}, not {}",
                m.vertex_areas().name(),
                if m.areas.is_none() {
                    " (not recorded: an older release imported it)"
                } else {
                    ""
                },
                cfg.areas.name()
            )
        }),
        (m.order != cfg.order).then(|| {
            format!("its vertex order is {:?}, not {:?}", m.order, cfg.order).to_lowercase()
        }),
        (m.recorded.units != Some(units)).then(|| {
            format!(
                "its unit is {}, not {}",
                m.recorded.units.map_or("not recorded", |u| u.symbol()),
                units.symbol()
            )
        }),
    ];
    let why: Vec<String> = differs.into_iter().flatten().collect();
    (!why.is_empty()).then(|| why.join("; "))
}

/// The decomposition to go on with from one recorded as `have` (with
/// `levels` decomposed), asked for as `want` to `want_levels` with
/// `tolerance`, or why it cannot be: the same scheme and tolerance, and as
/// many levels or more (a gaussian schedule may be extended by longer
/// cut-offs). A lossless gaussian store whose schedule holds every asked
/// cut-off up to its longest, and others besides (cut-offs a re-band
/// added, such as the ISO chain's λs), is gone on with as it is, extended
/// by the asked cut-offs beyond its longest: the bands are by wavelength,
/// and the added levels only split theirs.
pub(crate) fn continued_decomposition(
    have: &store::Decomposition,
    levels: u32,
    want: &Scheme,
    want_levels: u32,
    tolerance: Option<f64>,
) -> Result<(Scheme, u32), String> {
    if let (
        Scheme::Gaussian {
            cutoffs: h,
            units: hu,
        },
        Scheme::Gaussian {
            cutoffs: w,
            units: wu,
        },
    ) = (&have.scheme, want)
        && hu == wu
        && !w.starts_with(h)
        && have.tolerance.is_none()
        && tolerance.is_none()
        && levels as usize == h.len()
        && let Some(&longest) = h.last()
    {
        let same = crate::cutoff::same_cutoff;
        let held = w
            .iter()
            .filter(|&&c| c <= longest || same(c, longest))
            .all(|&c| h.iter().any(|&k| same(k, c)));
        if held {
            let mut cutoffs = h.clone();
            cutoffs.extend(
                w.iter()
                    .copied()
                    .filter(|&c| c > longest && !same(c, longest)),
            );
            let n = cutoffs.len() as u32;
            return Ok((
                Scheme::Gaussian {
                    cutoffs,
                    units: *hu,
                },
                n,
            ));
        }
    }
    match other_decomposition(have, levels, want, want_levels, tolerance) {
        Some(why) => Err(why),
        None => Ok((want.clone(), want_levels)),
    }
}

/// Why a decomposition recorded as `have` (with `levels` decomposed) cannot
/// be continued as `want` to `want_levels` with `tolerance`, if it cannot:
/// the same scheme and tolerance, and as many levels or more (a gaussian
/// schedule may be extended by longer cut-offs).
fn other_decomposition(
    have: &store::Decomposition,
    levels: u32,
    want: &Scheme,
    want_levels: u32,
    tolerance: Option<f64>,
) -> Option<String> {
    let scheme_fits = match (&have.scheme, want) {
        (
            Scheme::Gaussian {
                cutoffs: h,
                units: hu,
            },
            Scheme::Gaussian {
                cutoffs: w,
                units: wu,
            },
        ) => hu == wu && w.starts_with(h),
        (h, w) => h == w,
    };
    if !scheme_fits {
        return Some(format!(
            "it was decomposed with {}, not {want}",
            have.scheme
        ));
    }
    if have.tolerance != tolerance {
        let t = |t: Option<f64>| t.map_or("lossless".to_string(), |t| format!("--tolerance {t}"));
        return Some(format!(
            "it was decomposed {}, not {}",
            t(have.tolerance),
            t(tolerance)
        ));
    }
    if levels > want_levels {
        return Some(format!(
            "it has {levels} levels, more than the {want_levels} asked for"
        ));
    }
    if have.tolerance.is_some() && levels > 0 && levels < want_levels {
        return Some(format!(
            "its quantised details were made for {levels} levels, not {want_levels}"
        ));
    }
    None
}

/// What identifies a source file cheaply: its size and modification time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SourceId {
    pub bytes: u64,
    /// Nanoseconds since the Unix epoch.
    pub mtime_ns: i128,
}

impl SourceId {
    pub fn of(path: &Path) -> Result<SourceId, JobError> {
        let meta = std::fs::metadata(path).map_err(|e| JobError::io(path, e))?;
        let mtime_ns = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos() as i128);
        Ok(SourceId {
            bytes: meta.len(),
            mtime_ns,
        })
    }

    /// Whole seconds, as the manifest records them.
    pub fn mtime_secs(&self) -> i64 {
        self.mtime_ns.div_euclid(1_000_000_000) as i64
    }
}

/// SHA-256 of a file's bytes, lower-case hex (as `sha256sum` prints it).
pub fn sha256_file(path: &Path) -> Result<String, JobError> {
    use sha2::Digest;
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|e| JobError::io(path, e))?;
    let mut hash = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(|e| JobError::io(path, e))?;
        if n == 0 {
            break;
        }
        hash.update(&buf[..n]);
    }
    Ok(hash.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// The band files (`NAME.ply`) that `out/summary.json` lists as written by
/// an earlier run; none if it is absent or not one of ours.
pub(crate) fn earlier_band_files(out: &Path) -> Vec<String> {
    let Ok(text) = std::fs::read(out.join("summary.json")) else {
        return Vec::new();
    };
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(&text) else {
        return Vec::new();
    };
    v["bands"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|b| b["file"].as_str())
        .filter(|f| is_band_file_name(f))
        .map(String::from)
        .collect()
}

/// A name `bands` writes: a band name (letters, digits, `_`, `-`) and `.ply`.
fn is_band_file_name(f: &str) -> bool {
    f.strip_suffix(".ply").is_some_and(|n| {
        !n.is_empty()
            && n.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    })
}

/// Removes from `out` the band files of `earlier` that `now` does not list;
/// returns the names removed.
pub(crate) fn remove_stale_bands(
    out: &Path,
    earlier: &[String],
    now: &[String],
) -> Result<Vec<String>, JobError> {
    let mut removed = Vec::new();
    for f in earlier.iter().filter(|f| !now.contains(f)) {
        let path: PathBuf = out.join(f);
        match std::fs::symlink_metadata(&path) {
            Ok(m) if m.is_file() => {
                std::fs::remove_file(&path).map_err(|e| JobError::io(&path, e))?;
                removed.push(f.clone());
            }
            _ => {}
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vocab::LengthUnit;

    fn gaussian(cutoffs: &[f64]) -> Scheme {
        Scheme::Gaussian {
            cutoffs: cutoffs.to_vec(),
            units: LengthUnit::Mm,
        }
    }

    fn store(cutoffs: &[f64], tolerance: Option<f64>) -> store::Decomposition {
        store::Decomposition {
            scheme: gaussian(cutoffs),
            frame_rows: 4096,
            tolerance,
            layout: Default::default(),
        }
    }

    #[test]
    fn a_store_with_cutoffs_a_reband_added_goes_on_as_it_is() {
        let banded = store(&[0.03, 0.08, 0.25, 0.8], None);
        // The same run again: kept with its own schedule.
        let want = gaussian(&[0.08, 0.25, 0.8]);
        assert_eq!(
            continued_decomposition(&banded, 4, &want, 3, None),
            Ok((gaussian(&[0.03, 0.08, 0.25, 0.8]), 4))
        );
        // Asked for a longer one too: extended by it.
        let want = gaussian(&[0.08, 0.25, 0.8, 2.5]);
        assert_eq!(
            continued_decomposition(&banded, 4, &want, 4, None),
            Ok((gaussian(&[0.03, 0.08, 0.25, 0.8, 2.5]), 5))
        );
        // A cut-off within the schedule that it lacks, a quantised store, or
        // one not decomposed to its end: refused as before.
        let want = gaussian(&[0.08, 0.1, 0.25, 0.8]);
        assert!(continued_decomposition(&banded, 4, &want, 4, None).is_err());
        let quantised = store(&[0.03, 0.08, 0.25, 0.8], Some(1e-6));
        let want = gaussian(&[0.08, 0.25, 0.8]);
        assert!(continued_decomposition(&quantised, 4, &want, 3, Some(1e-6)).is_err());
        assert!(continued_decomposition(&banded, 3, &want, 3, None).is_err());
        // A prefix goes on to the asked schedule, as ever.
        let part = store(&[0.08, 0.25], None);
        assert_eq!(
            continued_decomposition(&part, 2, &want, 3, None),
            Ok((want.clone(), 3))
        );
    }
}
