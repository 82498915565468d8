//! Band specs: `NAME=SPEC` where SPEC is `1-2`, `3-30`, `5`, `approx`, or a
//! `+`-joined list of those (`31-32+approx`); on a store with a cut-off
//! schedule (`gaussian`) also wavelength limits: `..0.8mm` (below 0.8 mm),
//! `0.8mm..8mm`, `8mm..` (above 8 mm, with the approximation), each limit
//! with a unit (`2.5um`, `0.8mm`, `0.008m`) or a decimal point (millimetres).
//! `..` needs no shell quoting; the older `<0.8`, `0.8-8`, `>8` are still
//! read. A range of two plain integers (`8-25`) is levels; write `8.0-25`
//! or `8mm-25mm` for wavelengths.

use std::fmt;

use crate::vocab::Scheme;

/// A band: the detail levels it sums (ascending, no repeats) and whether it
/// includes the final approximation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Band {
    pub name: String,
    pub levels: Vec<u32>,
    pub approx: bool,
}

impl Band {
    /// The spec in canonical form (`1-2+approx`).
    pub fn spec(&self) -> String {
        let mut parts = Vec::new();
        let mut i = 0;
        while i < self.levels.len() {
            let a = self.levels[i];
            let mut b = a;
            while i + 1 < self.levels.len() && self.levels[i + 1] == b + 1 {
                i += 1;
                b += 1;
            }
            parts.push(if a == b {
                a.to_string()
            } else {
                format!("{a}-{b}")
            });
            i += 1;
        }
        if self.approx {
            parts.push("approx".into());
        }
        parts.join("+")
    }
}

impl fmt::Display for Band {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}={}", self.name, self.spec())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SpecError {
    #[error("band `{arg}`: {msg}")]
    Malformed { arg: String, msg: String },
    #[error("band name `{0}` given twice")]
    Duplicate(String),
    #[error(
        "band `{arg}`: level {level} is not decomposed (the store has levels 1..={have}); run decompose with --levels {level} or more{hint}"
    )]
    NotDecomposed {
        arg: String,
        level: u32,
        have: u32,
        /// On a store with a schedule: how to write wavelengths instead.
        hint: String,
    },
    #[error(
        "band `{arg}`: {limit} mm is not a cut-off of this store; its levels' cut-offs are {listed} mm"
    )]
    NotACutoff {
        arg: String,
        limit: String,
        listed: String,
    },
    #[error(
        "band `{arg}`: wavelength limits need a store decomposed with --scheme gaussian (this one has no cut-off schedule); use level numbers"
    )]
    NoSchedule { arg: String },
    /// `--lambda-s`, `--lambda-c` or `--lambda-f` with `--band`.
    #[error(
        "{option} names the ISO bands (s-residue, roughness, waviness, form) itself; give it without --band, or give the bands' wavelengths with --band"
    )]
    NestingWithBands { option: String },
    /// Nesting indices that cannot make a chain (out of order).
    #[error("{msg}")]
    Nesting { msg: String },
    #[error(
        "{option} needs a store decomposed with --scheme gaussian (this one is relax, whose levels have no cut-off to name)"
    )]
    NestingNeedsSchedule { option: String },
    /// The default ISO bands of a store, read without adding to its
    /// schedule (pictures, the spectrum), need a cut-off it lacks.
    #[error(
        "the default bands ({chain}) need the cut-off {limit} mm, which this store's schedule lacks; `meshbands bands` adds it, or give --band"
    )]
    ChainNotInSchedule { chain: String, limit: String },
}

/// The cut-off wavelength of each decomposed level (level k at index k−1),
/// in millimetres, increasing: wavelength limits map onto it.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    pub cutoffs_mm: Vec<f64>,
}

impl Schedule {
    /// The schedule of the first `levels` levels of `scheme` (none for
    /// `relax`, whose levels have no cut-off to name).
    pub fn of(scheme: &Scheme, levels: u32) -> Option<Schedule> {
        match scheme {
            Scheme::Gaussian { cutoffs, units } => Some(Schedule {
                cutoffs_mm: cutoffs[..(levels as usize).min(cutoffs.len())]
                    .iter()
                    .map(|&c| crate::cutoff::to_mm(c, *units))
                    .collect(),
            }),
            Scheme::Relax { .. } => None,
        }
    }

    /// The schedule once the cut-offs `mm` are added to it (what a re-band
    /// of the store makes it).
    pub fn with(&self, mm: &[f64]) -> Schedule {
        let mut cutoffs_mm: Vec<f64> = self.cutoffs_mm.iter().chain(mm).copied().collect();
        cutoffs_mm.sort_by(f64::total_cmp);
        cutoffs_mm.dedup_by(|a, b| crate::cutoff::same_cutoff(*a, *b));
        Schedule { cutoffs_mm }
    }

    /// The level whose cut-off is `mm` (0 for a limit of 0).
    fn level_of(&self, mm: f64, arg: &str) -> Result<u32, SpecError> {
        if mm == 0.0 {
            return Ok(0);
        }
        self.cutoffs_mm
            .iter()
            .position(|&c| crate::cutoff::same_cutoff(c, mm))
            .map(|k| k as u32 + 1)
            .ok_or_else(|| SpecError::NotACutoff {
                arg: arg.to_string(),
                limit: format!("{mm}"),
                listed: self
                    .cutoffs_mm
                    .iter()
                    .map(|c| format!("{c}"))
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// The wavelengths a band passes, in mm (`f64::INFINITY` above, with
    /// the approximation), when its levels are one contiguous run.
    pub fn passband(&self, band: &Band) -> Option<(f64, f64)> {
        let (lo, hi) = match (band.levels.first(), band.levels.last()) {
            (Some(&a), Some(&b)) => (a, b),
            _ => return band.approx.then_some((self.last_cutoff(), f64::INFINITY)),
        };
        if band.levels.len() as u32 != hi - lo + 1
            || (band.approx && hi as usize != self.cutoffs_mm.len())
        {
            return None;
        }
        let at = |k: u32| {
            if k == 0 {
                0.0
            } else {
                self.cutoffs_mm[k as usize - 1]
            }
        };
        Some((at(lo - 1), if band.approx { f64::INFINITY } else { at(hi) }))
    }

    fn last_cutoff(&self) -> f64 {
        self.cutoffs_mm.last().copied().unwrap_or(0.0)
    }
}

/// A wavelength in mm from `0.8`, `0.8mm`, `800um` or `0.0008m`.
pub fn parse_wavelength(s: &str) -> Option<f64> {
    let s = s.trim();
    let (num, scale) = if let Some(v) = s.strip_suffix("um").or_else(|| s.strip_suffix("µm")) {
        (v, 0.001)
    } else if let Some(v) = s.strip_suffix("mm") {
        (v, 1.0)
    } else if let Some(v) = s.strip_suffix('m') {
        (v, 1000.0)
    } else {
        (s, 1.0)
    };
    let v: f64 = num.trim().parse().ok()?;
    (v.is_finite() && v >= 0.0).then_some(v * scale)
}

/// Whether a part of a spec names wavelengths rather than levels.
fn is_wavelength_part(part: &str) -> bool {
    part.starts_with('<')
        || part.starts_with('>')
        || part.contains('.')
        || part.ends_with('m')
        || part.contains("m-")
}

/// The lower and upper wavelength limits (mm) of one wavelength part of
/// band `arg`: `None` below for everything from 0, `None` above for
/// everything longer, with the approximation.
fn wavelength_limits(part: &str, arg: &str) -> Result<(Option<f64>, Option<f64>), SpecError> {
    let bad = |msg: &str| SpecError::Malformed {
        arg: arg.to_string(),
        msg: msg.to_string(),
    };
    let wl = |s: &str| {
        parse_wavelength(s).ok_or_else(|| {
            bad(&format!(
                "`{s}` is not a wavelength (millimetres, or with um, mm or m)"
            ))
        })
    };
    let range = |a: f64, b: f64| {
        if b <= a {
            return Err(bad(&format!(
                "wavelength range `{part}` is empty or backwards"
            )));
        }
        Ok((Some(a), Some(b)))
    };
    if let Some((a, b)) = part.split_once("..") {
        // A bare integer beside `..` could be meant as a level.
        let limit = |s: &str| {
            if s.trim().parse::<u32>().is_ok() {
                return Err(bad(&format!(
                    "`{part}`: write the limit `{s}` with a unit or a point (`{s}mm`, `{s}.0`); plain integers are levels"
                )));
            }
            wl(s)
        };
        match (a.trim(), b.trim()) {
            ("", "") => Err(bad(&format!(
                "`{part}`: expected ..L, L1..L2 or L.. (e.g. ..0.8mm, 0.8mm..8mm, 8mm..)"
            ))),
            ("", b) => Ok((None, Some(limit(b)?))),
            (a, "") => Ok((Some(limit(a)?), None)),
            (a, b) => range(limit(a)?, limit(b)?),
        }
    } else if let Some(v) = part.strip_prefix('<') {
        Ok((None, Some(wl(v)?)))
    } else if let Some(v) = part.strip_prefix('>') {
        Ok((Some(wl(v)?), None))
    } else {
        let (a, b) = part.split_once('-').ok_or_else(|| {
            bad(&format!(
                "`{part}`: expected ..L, L1..L2 or L.. (e.g. ..0.8mm, 0.8mm..8mm, 8mm..)"
            ))
        })?;
        range(wl(a)?, wl(b)?)
    }
}

/// The wavelength limits (mm, ascending, each once) that the band
/// arguments `args` name and `schedule` does not have: the cut-offs a
/// re-band adds before the bands resolve (`bands` does). Arguments that do
/// not parse name none; resolving them reports why.
pub fn missing_cutoffs(args: &[String], schedule: &Schedule) -> Vec<f64> {
    let mut missing: Vec<f64> = Vec::new();
    for arg in args {
        let Some((_, spec)) = arg.split_once('=') else {
            continue;
        };
        for part in spec.split('+').map(str::trim) {
            if part == "approx" || !is_wavelength_part(part) {
                continue;
            }
            let Ok((lo, hi)) = wavelength_limits(part, arg) else {
                continue;
            };
            for mm in [lo, hi].into_iter().flatten() {
                let known = |c: &f64| crate::cutoff::same_cutoff(*c, mm);
                if mm > 0.0 && !schedule.cutoffs_mm.iter().any(known) && !missing.iter().any(known)
                {
                    missing.push(mm);
                }
            }
        }
    }
    missing.sort_by(f64::total_cmp);
    missing
}

/// Parses one `NAME=SPEC` argument of level numbers; levels are checked
/// against the store later.
pub fn parse_band(arg: &str) -> Result<Band, SpecError> {
    parse_band_with(arg, None)
}

/// Parses one `NAME=SPEC` argument, mapping wavelength limits onto
/// `schedule`'s levels.
pub fn parse_band_with(arg: &str, schedule: Option<&Schedule>) -> Result<Band, SpecError> {
    let bad = |msg: &str| SpecError::Malformed {
        arg: arg.to_string(),
        msg: msg.to_string(),
    };
    let (name, spec) = arg
        .split_once('=')
        .ok_or_else(|| bad("expected NAME=SPEC, e.g. roughness=1-2"))?;
    let name = name.trim();
    if name.is_empty() {
        return Err(bad("empty band name"));
    }
    if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(bad(
            "band names may use letters, digits, '_' and '-' only (the name becomes a file name)",
        ));
    }
    let spec = spec.trim();
    if spec.is_empty() {
        return Err(bad(
            "empty SPEC; expected e.g. 1-2, 5, approx or 31-32+approx",
        ));
    }
    let mut levels = Vec::new();
    let mut approx = false;
    for part in spec.split('+') {
        let part = part.trim();
        if part.is_empty() {
            return Err(bad("empty part in a `+` list"));
        }
        if part == "approx" {
            if approx {
                return Err(bad("`approx` appears twice"));
            }
            approx = true;
            continue;
        }
        if is_wavelength_part(part) {
            let Some(schedule) = schedule else {
                return Err(SpecError::NoSchedule {
                    arg: arg.to_string(),
                });
            };
            let (lo, hi) = wavelength_limits(part, arg)?;
            let n = schedule.cutoffs_mm.len() as u32;
            let first = match lo {
                None => 1,
                Some(a) => schedule.level_of(a, arg)? + 1,
            };
            let (last, with_approx) = match hi {
                None => (n, true),
                Some(b) => (schedule.level_of(b, arg)?, false),
            };
            if with_approx {
                if approx {
                    return Err(bad("`approx` appears twice"));
                }
                approx = true;
            } else if last < first {
                return Err(bad(&format!("`{part}` selects no level")));
            }
            for l in first..=last {
                if levels.contains(&l) {
                    return Err(bad(&format!(
                        "level {l} appears twice in this band (parts overlap)"
                    )));
                }
                levels.push(l);
            }
            continue;
        }
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let parse = |s: &str| -> Result<u32, SpecError> {
            s.parse::<u32>().map_err(|_| {
                bad(&format!(
                    "`{part}` is not a level, a range like 3-30, or `approx`"
                ))
            })
        };
        let (a, b) = (parse(a)?, parse(b)?);
        if a == 0 {
            return Err(bad("levels are numbered from 1"));
        }
        if b < a {
            return Err(bad(&format!("range `{part}` is backwards")));
        }
        for l in a..=b {
            if levels.contains(&l) {
                return Err(bad(&format!(
                    "level {l} appears twice in this band (parts overlap)"
                )));
            }
            levels.push(l);
        }
    }
    levels.sort_unstable();
    Ok(Band {
        name: name.to_string(),
        levels,
        approx,
    })
}

/// The paper's split for `n` levels: roughness = 1–2, waviness = 3–(n−2),
/// form = (n−1)–n with the approximation, so that the three sum to the
/// input. For small `n` the bands shrink sensibly.
pub fn default_bands(n: u32) -> Vec<Band> {
    let (rough, wavy) = match n {
        0..=2 => (n, n),
        3..=4 => (2, n),
        _ => (2, n - 2),
    };
    split(rough, wavy, n)
}

/// roughness = 1..=`rough`, waviness = `rough`+1..=`wavy` (if any), form =
/// the rest of the `n` levels with the approximation.
fn split(rough: u32, wavy: u32, n: u32) -> Vec<Band> {
    let mut out = vec![Band {
        name: "roughness".into(),
        levels: (1..=rough).collect(),
        approx: false,
    }];
    if wavy > rough {
        out.push(Band {
            name: "waviness".into(),
            levels: (rough + 1..=wavy).collect(),
            approx: false,
        });
    }
    out.push(Band {
        name: "form".into(),
        levels: (wavy + 1..=n).collect(),
        approx: true,
    });
    out
}

/// Default bands of a store with a cut-off schedule of `cutoffs.len()`
/// levels, by wavelength: waviness reaches up to λf, the longest cut-off
/// whose end effects leave at least [`DEFAULT_INCLUDED`] of the vertices
/// (`included(level)`: the share of vertices beyond that level's
/// end-effect distance from the rim), so its parameters describe most of
/// the surface; roughness reaches up to λc, the longest cut-off at most
/// λf / [`CUTOFFS_PER_EVALUATION`] (ISO 4288's five cut-offs per evaluation
/// length); form is everything longer than λf. Every band has at least
/// one level (with fewer than three levels, form is the approximation
/// alone and waviness is dropped first).
pub fn default_bands_by_wavelength(cutoffs: &[f64], included: impl Fn(u32) -> f64) -> Vec<Band> {
    let n = cutoffs.len() as u32;
    if n < 3 {
        return split(n.min(1), n, n);
    }
    let wavy = (2..=n)
        .rev()
        .find(|&k| included(k) >= DEFAULT_INCLUDED)
        .unwrap_or(2);
    let lambda_f = cutoffs[wavy as usize - 1];
    let rough = (1..wavy)
        .rev()
        .find(|&k| cutoffs[k as usize - 1] <= lambda_f / CUTOFFS_PER_EVALUATION)
        .unwrap_or(1);
    split(rough, wavy, n)
}

/// The share of vertices a default waviness band keeps clear of its end
/// effects.
pub const DEFAULT_INCLUDED: f64 = 0.5;

/// Cut-offs per evaluation length (ISO 4288): a default roughness cut-off
/// is at most a fifth of the waviness band's upper limit.
pub const CUTOFFS_PER_EVALUATION: f64 = 5.0;

/// Parses all arguments (or the defaults when none), rejects duplicates and
/// levels beyond `have`, and returns the bands and the levels no band uses.
pub fn resolve_bands(
    args: &[String],
    have: u32,
    schedule: Option<&Schedule>,
) -> Result<(Vec<Band>, Vec<u32>), SpecError> {
    let bands = if args.is_empty() {
        default_bands(have)
    } else {
        args.iter()
            .map(|a| parse_band_with(a, schedule))
            .collect::<Result<Vec<_>, _>>()?
    };
    for (i, b) in bands.iter().enumerate() {
        if bands[..i].iter().any(|o| o.name == b.name) {
            return Err(SpecError::Duplicate(b.name.clone()));
        }
        if let Some(&l) = b.levels.iter().find(|&&l| l > have) {
            return Err(SpecError::NotDecomposed {
                arg: b.to_string(),
                level: l,
                have,
                hint: if schedule.is_some() {
                    " (plain integers are levels; write wavelengths with a unit or a point, e.g. 25mm..80mm)".into()
                } else {
                    String::new()
                },
            });
        }
    }
    let unused = (1..=have)
        .filter(|l| !bands.iter().any(|b| b.levels.contains(l)))
        .collect();
    Ok((bands, unused))
}

/// [`resolve_bands`] as the bands will resolve once `schedule` has every
/// wavelength limit they name ([`missing_cutoffs`]): what `bands` adds to
/// a `gaussian` store's schedule before it resolves them.
pub fn resolve_bands_adding(
    args: &[String],
    have: u32,
    schedule: Option<&Schedule>,
) -> Result<(Vec<Band>, Vec<u32>), SpecError> {
    let Some(s) = schedule else {
        return resolve_bands(args, have, None);
    };
    let missing = missing_cutoffs(args, s);
    resolve_bands(args, have + missing.len() as u32, Some(&s.with(&missing)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_forms_of_the_contract() {
        let b = parse_band("w=31-32+approx").unwrap();
        assert_eq!((b.levels.clone(), b.approx), (vec![31, 32], true));
        assert_eq!(b.spec(), "31-32+approx");
        assert_eq!(parse_band("r=5").unwrap().levels, vec![5]);
        assert_eq!(parse_band("r=1-3+7").unwrap().spec(), "1-3+7");
        assert_eq!(parse_band("f=approx").unwrap().levels, Vec::<u32>::new());
    }

    #[test]
    fn rejects_bad_specs() {
        for bad in [
            "r",
            "=1-2",
            "r=",
            "r=1-3+2-4",
            "r=0",
            "r=3-1",
            "r=x",
            "r=1++2",
            "r/x=1",
            "r=approx+approx",
        ] {
            assert!(parse_band(bad).is_err(), "{bad} accepted");
        }
        let e = resolve_bands(&["a=1".into(), "a=2".into()], 4, None).unwrap_err();
        assert_eq!(e, SpecError::Duplicate("a".into()));
        let e = resolve_bands(&["a=1-9".into()], 4, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("level 5 is not decomposed"), "{e}");
    }

    #[test]
    fn default_split_is_the_papers_and_sums_to_the_input() {
        let (b, unused) = resolve_bands(&[], 32, None).unwrap();
        assert_eq!(
            b.iter().map(|b| b.to_string()).collect::<Vec<_>>(),
            ["roughness=1-2", "waviness=3-30", "form=31-32+approx"]
        );
        assert!(unused.is_empty());
        // Every level in some band, whatever n.
        for n in 0..40 {
            let (_, unused) = resolve_bands(&[], n, None).unwrap();
            assert!(unused.is_empty(), "{n}: {unused:?}");
        }
        let (_, unused) = resolve_bands(&["a=1-2".into(), "b=2-3".into()], 4, None).unwrap();
        assert_eq!(unused, vec![4]);
    }

    #[test]
    fn default_bands_by_wavelength_keep_clear_of_end_effects_and_are_never_empty() {
        let c = [0.025, 0.08, 0.25, 0.8, 2.5, 8.0];
        let names = |b: Vec<Band>| b.iter().map(|b| b.to_string()).collect::<Vec<_>>();
        // A closed surface: waviness up to the last cut-off, roughness up
        // to a fifth of it.
        assert_eq!(
            names(default_bands_by_wavelength(&c, |_| 1.0)),
            ["roughness=1-4", "waviness=5-6", "form=approx"]
        );
        // End effects of 2.5 and 8 mm take more than half the vertices.
        let inc = |k: u32| if k <= 4 { 0.9 } else { 0.2 };
        assert_eq!(
            names(default_bands_by_wavelength(&c, inc)),
            ["roughness=1-2", "waviness=3-4", "form=5-6+approx"]
        );
        // Nothing is clear of the end effects: still one level each.
        assert_eq!(
            names(default_bands_by_wavelength(&c, |_| 0.0)),
            ["roughness=1", "waviness=2", "form=3-6+approx"]
        );
        assert_eq!(
            names(default_bands_by_wavelength(&c[..2], |_| 1.0)),
            ["roughness=1", "waviness=2", "form=approx"]
        );
        assert_eq!(
            names(default_bands_by_wavelength(&c[..1], |_| 1.0)),
            ["roughness=1", "form=approx"]
        );
    }

    fn iso() -> Schedule {
        Schedule {
            cutoffs_mm: vec![0.025, 0.08, 0.25, 0.8, 2.5, 8.0],
        }
    }

    #[test]
    fn wavelength_limits_map_onto_the_schedule() {
        let s = iso();
        let get = |a: &str| parse_band_with(a, Some(&s)).unwrap();
        assert_eq!(get("r=<0.8").levels, vec![1, 2, 3, 4]);
        assert!(!get("r=<0.8").approx);
        assert_eq!(get("w=0.8-8").levels, vec![5, 6]);
        let f = get("f=>8");
        assert_eq!((f.levels.clone(), f.approx), (vec![], true));
        assert_eq!(get("f=>2.5").spec(), "6+approx");
        assert_eq!(get("w=800um-8mm").levels, vec![5, 6]);
        assert_eq!(get("w=0.0008m-0.008m").levels, vec![5, 6]);
        // Level numbers still mean levels, and mix with wavelengths.
        assert_eq!(get("x=1-2").levels, vec![1, 2]);
        assert_eq!(get("x=<0.08+6").levels, vec![1, 2, 6]);
        assert_eq!(s.passband(&get("w=0.8-8")), Some((0.8, 8.0)));
        assert_eq!(s.passband(&get("r=1-2")), Some((0.0, 0.08)));
        assert_eq!(s.passband(&get("f=>2.5")), Some((2.5, f64::INFINITY)));
        assert_eq!(s.passband(&get("x=1+3")), None);
    }

    #[test]
    fn wavelength_limits_outside_the_schedule_are_refused_with_the_list() {
        let s = iso();
        let e = parse_band_with("r=<0.7", Some(&s)).unwrap_err().to_string();
        assert!(e.contains("0.7 mm is not a cut-off"), "{e}");
        assert!(e.contains("0.025, 0.08, 0.25, 0.8, 2.5, 8 mm"), "{e}");
        for bad in ["w=8-0.8", "w=0.8-0.8", "w=0.8-x", "r=<", "r=<0.8+1"] {
            assert!(parse_band_with(bad, Some(&s)).is_err(), "{bad} accepted");
        }
        let e = parse_band("r=<0.8").unwrap_err().to_string();
        assert!(e.contains("--scheme gaussian"), "{e}");
        let e = parse_band("r=..0.8mm").unwrap_err().to_string();
        assert!(e.contains("--scheme gaussian"), "{e}");
    }

    #[test]
    fn dotted_wavelength_ranges_need_no_shell_quoting() {
        let s = iso();
        let get = |a: &str| parse_band_with(a, Some(&s)).unwrap();
        assert_eq!(get("r=..0.8mm").levels, vec![1, 2, 3, 4]);
        assert!(!get("r=..0.8mm").approx);
        assert_eq!(get("w=0.8mm..8mm").levels, vec![5, 6]);
        let f = get("f=8mm..");
        assert_eq!((f.levels.clone(), f.approx), (vec![], true));
        assert_eq!(get("f=2.5mm..").spec(), "6+approx");
        assert_eq!(get("w=800um..0.008m").levels, vec![5, 6]);
        assert_eq!(get("w=0.8..8.0").levels, vec![5, 6]);
        assert_eq!(get("r=..25um").levels, vec![1]);
        assert_eq!(get("x=..0.08mm+6").levels, vec![1, 2, 6]);
        // The two grammars name the same bands.
        for (new, old) in [
            ("r=..0.8mm", "r=<0.8"),
            ("w=0.8mm..8mm", "w=0.8-8"),
            ("f=2.5mm..", "f=>2.5"),
        ] {
            assert_eq!(get(new), get(old), "{new} vs {old}");
        }
        assert_eq!(s.passband(&get("w=0.8mm..8mm")), Some((0.8, 8.0)));
        assert_eq!(s.passband(&get("f=2.5mm..")), Some((2.5, f64::INFINITY)));
        for bad in [
            "r=..",
            "r=..8",
            "r=8..",
            "w=1..2",
            "w=8mm..0.8mm",
            "w=0.8mm..0.8mm",
            "w=0.8mm..x",
            "r=..0.7mm",
            "f=8mm..+approx",
            "r=..0.8mm+1",
        ] {
            assert!(parse_band_with(bad, Some(&s)).is_err(), "{bad} accepted");
        }
        let e = parse_band_with("r=..8", Some(&s)).unwrap_err().to_string();
        assert!(
            e.contains("`8mm`") && e.contains("plain integers are levels"),
            "{e}"
        );
    }

    /// The limits a re-band must add are those that are not cut-offs (to
    /// 1e-9, in any unit), once each, ascending; with them added every band
    /// resolves as it will on the re-banded store, and bad specs are still
    /// refused for what they are.
    #[test]
    fn limits_that_are_not_cutoffs_are_the_ones_to_add() {
        let s = iso();
        let args: Vec<String> = [
            "r=..300um",
            "w=0.3mm..0.8mm",
            "x=<0.04",
            "f=800um..",
            "l=1-2",
        ]
        .iter()
        .map(|a| a.to_string())
        .collect();
        assert_eq!(missing_cutoffs(&args, &s), vec![0.04, 0.3]);
        assert!(
            resolve_bands(&args, 6, Some(&s)).is_err(),
            "not cut-offs yet"
        );
        let (bands, _) = resolve_bands_adding(&args, 6, Some(&s)).unwrap();
        // 0.025 0.04 0.08 0.25 0.3 0.8 2.5 8
        assert_eq!(bands[0].levels, vec![1, 2, 3, 4, 5]);
        assert_eq!(bands[1].levels, vec![6]);
        assert_eq!(bands[2].levels, vec![1, 2]);
        assert_eq!(
            (bands[3].levels.clone(), bands[3].approx),
            (vec![7, 8], true)
        );
        assert_eq!(
            s.with(&[0.3, 0.04, 0.8000000000001]).cutoffs_mm,
            vec![0.025, 0.04, 0.08, 0.25, 0.3, 0.8, 2.5, 8.0]
        );
        for bad in ["r=..0.3mm+0.04mm..0.8mm", "w=0.5mm..0.3mm", "r=..9"] {
            assert!(
                resolve_bands_adding(&[bad.to_string()], 6, Some(&s)).is_err(),
                "{bad} accepted"
            );
        }
        assert!(missing_cutoffs(&["r=1-2".into(), "broken".into()], &s).is_empty());
    }
}
