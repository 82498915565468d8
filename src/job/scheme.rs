//! What a decompose is asked for: the scheme and its level count from the
//! options, checked before any work; gaussian's default schedule (the ISO
//! series that fits the mesh, with the wavelength limits the bands name).
//! The cut-offs are [`Length`]s as people write them (`0.8`, `25um`), from
//! `vocab`.

use crate::bands::{self, Schedule, SpecError};
use crate::cutoff::{self, ISO_SERIES_MM, MIN_CUTOFF_EDGES};
use crate::store::Manifest;
pub use crate::vocab::Length;
use crate::vocab::{LengthUnit, Scheme};

use super::{BandAsk, JobError};

/// The level operator asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SchemeKind {
    Relax,
    Gaussian,
}

/// The scheme options as given; `None` and empty are "not given".
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SchemeAsk {
    pub scheme: Option<SchemeKind>,
    pub step: Option<f64>,
    pub cutoffs: Vec<Length>,
    pub levels: Option<u32>,
}

impl SchemeAsk {
    /// None of the options that choose a scheme was given.
    pub fn unasked(&self) -> bool {
        self.scheme.is_none() && self.step.is_none() && self.cutoffs.is_empty()
    }

    fn kind(&self) -> SchemeKind {
        self.scheme.unwrap_or(SchemeKind::Relax)
    }
}

/// What the options decide before the mesh is known: the scheme, or that
/// it is gaussian's default schedule, drawn from the mesh.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Planned {
    Known(Scheme, u32),
    DefaultGaussian,
}

/// Checks the options that need no mesh and returns what they decide, with
/// warnings for options that change nothing. `units`: the unit the
/// cut-offs are read in.
pub(crate) fn plan(
    ask: &SchemeAsk,
    tolerance: Option<f64>,
    units: LengthUnit,
) -> Result<(Planned, Vec<String>), JobError> {
    let usage = |m: String| Err(JobError::Usage(m));
    if let Some(t) = tolerance
        && !(t.is_finite() && t > 0.0)
    {
        return usage(format!("--tolerance must be a positive number, got {t}"));
    }
    if ask.levels == Some(0) {
        return usage("--levels must be at least 1".into());
    }
    let mut warnings = Vec::new();
    match ask.kind() {
        SchemeKind::Relax => {
            if !ask.cutoffs.is_empty() {
                return usage("--cutoffs needs --scheme gaussian".into());
            }
            let step = ask.step.unwrap_or(1.0);
            if !(step > 0.0 && step <= 1.0) {
                return usage(format!("--step must be in (0, 1], got {step}"));
            }
            Ok((
                Planned::Known(Scheme::Relax { step }, ask.levels.unwrap_or(32)),
                warnings,
            ))
        }
        SchemeKind::Gaussian => {
            if ask.step.is_some() {
                return usage("--step applies to --scheme relax only".into());
            }
            if ask.cutoffs.is_empty() {
                if let Some(l) = ask.levels {
                    return usage(format!(
                        "--levels {l} with the default gaussian schedule: gaussian has one level per cut-off, and the default cut-offs depend on the mesh; give --cutoffs, or leave --levels out"
                    ));
                }
                return Ok((Planned::DefaultGaussian, warnings));
            }
            let cutoffs: Vec<f64> = ask.cutoffs.iter().map(|c| c.in_units(units)).collect();
            if cutoffs.windows(2).any(|w| w[1] <= w[0]) {
                let shown: Vec<String> = ask.cutoffs.iter().map(Length::to_string).collect();
                return usage(format!(
                    "--cutoffs must be positive and increasing, got {}",
                    shown.join(",")
                ));
            }
            let n = cutoffs.len() as u32;
            match ask.levels {
                Some(l) if l != n => {
                    return usage(format!(
                        "--levels {l} but {n} cut-offs: gaussian has one level per cut-off"
                    ));
                }
                Some(_) => warnings.push(format!(
                    "--levels {n} is what --cutoffs gives already: gaussian has one level per cut-off"
                )),
                None => {}
            }
            Ok((
                Planned::Known(Scheme::Gaussian { cutoffs, units }, n),
                warnings,
            ))
        }
    }
}

/// The shortest wavelength limit a band may add to the default schedule,
/// in mean edge lengths: the shortest wavelength a mesh samples (two edges).
pub const MIN_ASKED_CUTOFF_EDGES: f64 = 2.0;

/// Gaussian's default schedule on a mesh: the ISO cut-offs from
/// [`MIN_CUTOFF_EDGES`] edge lengths up to the mesh size, and the ISO
/// limits the bands name (their specs, or the λc and λf asked of the ISO
/// chain), where they are between [`MIN_ASKED_CUTOFF_EDGES`] edge lengths
/// and what decompose accepts; with warnings for asked limits that are
/// short enough for the discrete operator to move their 50% point. (An
/// asked λs needs no place: on the series and resolved it is there, and
/// shorter it is no S-filter.)
pub(crate) fn default_schedule(
    manifest: &Manifest,
    units: LengthUnit,
    asked: BandAsk,
    store: &std::path::Path,
) -> Result<(Vec<f64>, Vec<String>), JobError> {
    let stats = &manifest.stats;
    let edge = stats.mean_edge_length;
    let size = stats.bbox_diagonal();
    let mesh = |mm: f64| cutoff::from_mm(mm, units);
    let mut picked: Vec<usize> = (0..ISO_SERIES_MM.len())
        .filter(|&i| {
            let c = mesh(ISO_SERIES_MM[i]);
            c >= MIN_CUTOFF_EDGES * edge && c <= size
        })
        .collect();
    let mut warnings = Vec::new();
    let most = crate::relax::MAX_CUTOFF_PER_SIZE * size;
    for (what, i) in iso_limits(asked.bands, asked.nesting).map_err(|e| JobError::spec(store, e))? {
        if picked.contains(&i) {
            continue;
        }
        let c = mesh(ISO_SERIES_MM[i]);
        let shown = units.show(c);
        if c < MIN_ASKED_CUTOFF_EDGES * edge || c > most {
            return Err(JobError::Unfit {
                path: store.to_path_buf(),
                msg: format!(
                    "{what}: {shown} is outside what this mesh can carry ({} = {MIN_ASKED_CUTOFF_EDGES} mean edge lengths, to {} = {} times its size); give --cutoffs",
                    units.show(MIN_ASKED_CUTOFF_EDGES * edge),
                    units.show(most),
                    crate::relax::MAX_CUTOFF_PER_SIZE
                ),
            });
        }
        if c < MIN_CUTOFF_EDGES * edge {
            warnings.push(format!(
                "{what}: the cut-off {shown} is {:.1} mean edge lengths; below {MIN_CUTOFF_EDGES} the discrete operator moves its 50% point by more than 1% (docs/transmission.md)",
                c / edge
            ));
        }
        picked.push(i);
    }
    picked.sort_unstable();
    picked.dedup();
    if picked.is_empty() {
        return Err(JobError::Usage(format!(
            "{}: no ISO cut-off fits between {MIN_CUTOFF_EDGES} edge lengths ({}) and the mesh size ({}); give --cutoffs",
            store.display(),
            units.show(MIN_CUTOFF_EDGES * edge),
            units.show(size),
        )));
    }
    Ok((
        picked.into_iter().map(|i| mesh(ISO_SERIES_MM[i])).collect(),
        warnings,
    ))
}

/// The ISO series as a schedule, for reading band limits before the mesh
/// is known.
fn iso_schedule() -> Schedule {
    Schedule {
        cutoffs_mm: ISO_SERIES_MM.to_vec(),
    }
}

/// Every wavelength limit the bands name and the λc and λf of `nesting`,
/// as (what names it, index in the ISO series); limits off the series are
/// added by the bands step.
fn iso_limits(
    bands: &[String],
    nesting: &bands::Nesting,
) -> Result<Vec<(String, usize)>, SpecError> {
    let iso = iso_schedule();
    let n = ISO_SERIES_MM.len() as u32;
    let mut out = Vec::new();
    for (option, mm) in [
        ("--lambda-c", nesting.lambda_c),
        ("--lambda-f", nesting.lambda_f),
    ] {
        let Some(mm) = mm else { continue };
        if let Some(i) = ISO_SERIES_MM
            .iter()
            .position(|&c| cutoff::same_cutoff(c, mm))
        {
            out.push((
                format!("{option} {}", LengthUnit::Mm.show(mm).replace(' ', "")),
                i,
            ));
        }
    }
    for arg in bands {
        let Some((name, spec)) = arg.split_once('=') else {
            continue;
        };
        for part in spec.split('+') {
            let one = format!("{name}={part}");
            // A part that reads without a schedule names levels, not lengths.
            match bands::parse_band(&one) {
                Err(SpecError::NoSchedule { .. }) => {}
                _ => continue,
            }
            // A limit off the series is added by the bands step.
            let b = match bands::parse_band_with(&one, Some(&iso)) {
                Err(SpecError::NotACutoff { .. }) => continue,
                b => b?,
            };
            let (first, last) = match (b.levels.first(), b.levels.last()) {
                (Some(&f), Some(&l)) => (f, l),
                // `L..` at the last cut-off of the series: no level above.
                _ => (n + 1, n),
            };
            if first > 1 {
                out.push((format!("band `{arg}`"), first as usize - 2));
            }
            if !b.approx {
                out.push((format!("band `{arg}`"), last as usize - 1));
            }
        }
    }
    Ok(out)
}

/// Checks `bands` against the default gaussian schedule before the mesh is
/// known: every level within it (limits off the series are added to the
/// store's schedule by the bands step).
pub(crate) fn check_bands_before_mesh(bands: &[String]) -> Result<(), JobError> {
    let most = ISO_SERIES_MM.len() as u32;
    match bands::resolve_bands_adding(bands, most, Some(&iso_schedule())) {
        Ok(_) => Ok(()),
        Err(SpecError::NotACutoff { arg, limit, listed }) => Err(JobError::Usage(format!(
            "band `{arg}`: {limit} mm is not an ISO cut-off ({listed} mm), so the default gaussian schedule cannot have it; give --cutoffs"
        ))),
        Err(SpecError::NotDecomposed { arg, level, .. }) => Err(JobError::Usage(format!(
            "band `{arg}`: level {level}, but the default gaussian schedule has at most {most} levels"
        ))),
        Err(e) => Err(JobError::Usage(e.to_string())),
    }
}

/// The unit lengths are read in on a store: the one it records (another
/// asked is refused), else the one asked, else millimetres.
pub(crate) fn store_units(
    manifest: &Manifest,
    asked: Option<LengthUnit>,
    store: &std::path::Path,
) -> Result<LengthUnit, JobError> {
    match (manifest.recorded.units, asked) {
        (Some(r), Some(u)) if r != u => Err(JobError::Usage(format!(
            "{}: the store's unit is {} (recorded at import); --units {} cannot change it",
            store.display(),
            r.symbol(),
            u.symbol()
        ))),
        (Some(r), _) => Ok(r),
        (None, u) => Ok(u.unwrap_or_default()),
    }
}

/// A warning when a relax run's last levels would smooth beyond the mesh:
/// their estimated cut-off ([`cutoff::RELAX_CUTOFF_PER_SQRT_LEVEL`]) passes
/// the mesh's size, so they hold almost nothing that is on the mesh.
pub(crate) fn relax_levels_warning(manifest: &Manifest, step: f64, levels: u32) -> Option<String> {
    let edge = manifest.stats.mean_edge_length;
    let size = manifest.stats.bbox_diagonal();
    let at = |k: u32| cutoff::RELAX_CUTOFF_PER_SQRT_LEVEL * edge * (step * k as f64).sqrt();
    if !(edge > 0.0 && size > 0.0) || at(levels) <= size {
        return None;
    }
    let first = (1..=levels).find(|&k| at(k) > size).unwrap_or(levels);
    Some(format!(
        "--levels {levels}: from level {first} on, relax's cut-off (about {:.2} mean edge lengths x sqrt(step x level)) is longer than the mesh (its bounding-box diagonal, {:.1} mean edge lengths); those levels hold almost nothing",
        cutoff::RELAX_CUTOFF_PER_SQRT_LEVEL,
        size / edge
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lengths_with_a_unit_are_exact_and_bare_ones_are_millimetres() {
        let l = |s: &str| Length::parse(s).unwrap();
        assert_eq!(l("25um").in_units(LengthUnit::Um), 25.0);
        assert_eq!(
            l("0.025mm").in_units(LengthUnit::M),
            "0.000025".parse::<f64>().unwrap()
        );
        assert_eq!(l("2.5e-3mm").in_units(LengthUnit::Nm), 2500.0);
        assert_eq!(l("500nm").in_units(LengthUnit::Um), 0.5);
        assert_eq!(l("8e-3 m").in_units(LengthUnit::Mm), 8.0);
        assert_eq!(l("0.8").in_units(LengthUnit::Mm), 0.8);
        // Bare numbers keep the old arithmetic (stores stay the same bytes).
        assert_eq!(l("0.025").in_units(LengthUnit::Um), 0.025 / 0.001);
        assert_eq!(l("25µm").to_string(), "25um");
        for bad in ["", "mm", "-1mm", "0", "1ft", "inf"] {
            assert!(Length::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn band_limits_are_read_as_iso_indices() {
        let args: Vec<String> = ["r=..25um", "w=25um..0.25mm+9", "f=0.25mm..", "x=1-2"]
            .map(String::from)
            .to_vec();
        let none = bands::Nesting::default();
        let got: Vec<usize> = iso_limits(&args, &none)
            .unwrap()
            .into_iter()
            .map(|x| x.1)
            .collect();
        // 0.025 mm is index 4, 0.25 mm index 6.
        assert_eq!(got, vec![4, 4, 6, 6]);
        // A limit off the series is not one of them: the bands step adds it.
        assert_eq!(
            iso_limits(&["r=..0.3mm".to_string()], &none).unwrap(),
            vec![]
        );
        assert!(iso_limits(&["r=..xmm".to_string()], &none).is_err());
    }
}
