//! The ISO 25178 filter chain by name: the S-filter (nesting index λs), the
//! L-filter (λc), the waviness limit λf and the F-operator (the fitted
//! reference), and the bands of a `gaussian` store they make.
//!
//! The bands are named as ISO 25178-2 and ISO 16610-21 name the surfaces:
//!
//! - `s-residue`, below λs: what the S-filter takes off. ISO 25178-2 defines
//!   the S-filter as removing the surface's "small-scale lateral
//!   components" to leave the primary surface, and gives what it removes no
//!   name of its own; "noise" would say more than the filter knows (it is
//!   whatever the instrument sampled below λs, measured or not), so the band
//!   is named after the filter whose residue it is.
//! - `roughness`, λs..λc: the S-L surface.
//! - `waviness`, λc..λf: the band ISO 16610-21 bounds by λc and λf.
//! - `form`, above λf, with the approximation: the longest wavelengths (over
//!   the F-operator's nominal form, with `--reference`).
//!
//! They are wavelength bands of the store's schedule, so limits it lacks are
//! added as for any wavelength spec, and together they hold every level and
//! the approximation once: they sum to the input.

use std::path::Path;

use serde::Serialize;

use super::edge::{RimDistance, included_shares};
use super::{BandsError, SpecError, default_bands_by_wavelength};
use crate::cutoff::{self, MIN_CUTOFF_EDGES, not_preferred, paired_lambda_s_mm, same_cutoff};
use crate::progress::Progress;
use crate::store::{Decomposition, Store, StoreError};
use crate::vocab::{Field, LengthUnit, Scheme};

/// The band of what the S-filter removes (below λs).
pub const S_RESIDUE: &str = "s-residue";

/// The nesting indices asked for, in millimetres (`None`: chosen for the
/// store: λc and λf as the default bands choose them, λs paired with λc).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Nesting {
    pub lambda_s: Option<f64>,
    pub lambda_c: Option<f64>,
    pub lambda_f: Option<f64>,
}

impl Nesting {
    /// Whether any of them was given.
    pub fn is_asked(&self) -> bool {
        self.given().next().is_some()
    }

    /// (option, symbol, mm) of each one given, shortest first.
    fn given(&self) -> impl Iterator<Item = (&'static str, &'static str, f64)> {
        [
            ("--lambda-s", "λs", self.lambda_s),
            ("--lambda-c", "λc", self.lambda_c),
            ("--lambda-f", "λf", self.lambda_f),
        ]
        .into_iter()
        .filter_map(|(o, s, v)| v.map(|v| (o, s, v)))
    }

    /// The options as one would type them (`--lambda-s 2.5um --lambda-c 0.8mm`).
    pub fn options(&self) -> String {
        self.given()
            .map(|(o, _, v)| format!("{o} {}", LengthUnit::Mm.show(v).replace(' ', "")))
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// The first option given, to name in a refusal.
    pub fn first_option(&self) -> Option<&'static str> {
        self.given().next().map(|g| g.0)
    }

    /// The checks that need no store: not with `bands` (the chain names its
    /// bands), each one positive and shorter than the next; with a warning
    /// for each value off the preferred series (any value is used as given).
    pub fn check(&self, bands: &[String]) -> Result<Vec<String>, SpecError> {
        let Some(option) = self.first_option() else {
            return Ok(Vec::new());
        };
        if !bands.is_empty() {
            return Err(SpecError::NestingWithBands {
                option: option.to_string(),
            });
        }
        let given: Vec<_> = self.given().collect();
        for &(o, s, v) in &given {
            if !(v.is_finite() && v > 0.0) {
                return Err(SpecError::Nesting {
                    msg: format!("{o}: {s} must be a positive length"),
                });
            }
        }
        for w in given.windows(2) {
            let ((o, s, a), (_, t, b)) = (w[0], w[1]);
            if a >= b {
                return Err(SpecError::Nesting {
                    msg: format!(
                        "{o} {}: {s} must be shorter than {t} ({})",
                        LengthUnit::Mm.show(a).replace(' ', ""),
                        LengthUnit::Mm.show(b)
                    ),
                });
            }
        }
        Ok(given
            .iter()
            .filter_map(|&(_, s, v)| not_preferred(s, v))
            .collect())
    }
}

/// A filter chain, resolved on a store: its nesting indices in mm.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// λs; `None`: no S-filter beyond the mesh's sampling.
    pub lambda_s: Option<f64>,
    /// The λs asked for or paired with λc, also when there is no S-filter.
    pub lambda_s_wanted: f64,
    pub lambda_c: f64,
    /// λf; `None`: no waviness band, the form is everything above λc.
    pub lambda_f: Option<f64>,
    /// The F-operator: the fitted reference (`least-squares plane`).
    pub f_operator: Option<String>,
    /// Why there is no S-filter, when there is none.
    pub no_s_filter: Option<String>,
    /// What a reader of the bands should know (values off the preferred
    /// series, no waviness band).
    pub warnings: Vec<String>,
    /// The options the chain was asked with; `None`: the store's default.
    pub asked: Option<String>,
}

/// What a band of the chain is, for `summary.json` (FORMAT.md), lengths in
/// the store's unit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BandFilter {
    /// The surface the band is, in ISO 25178-2's and ISO 16610-21's terms.
    pub surface: &'static str,
    /// The nesting index of the filter bounding the band on the short side
    /// (λs for roughness, λc for waviness, λf for form), for people; `None`
    /// where the band reaches down to the sampling.
    pub s_filter: Option<String>,
    /// The nesting index bounding it on the long side (λs for the S-filter
    /// residue, λc for roughness, λf for waviness); `None` for the form.
    pub l_filter: Option<String>,
    /// The F-operator (the fitted nominal form), if any.
    pub f_operator: Option<String>,
    /// The chain's λs (`None`: no S-filter), λc and λf (`None`: no
    /// waviness band), in `units`.
    pub lambda_s: Option<f64>,
    pub lambda_c: f64,
    pub lambda_f: Option<f64>,
    pub units: Option<LengthUnit>,
}

impl Chain {
    /// The bands (`NAME=SPEC`, wavelengths in mm), shortest first.
    pub fn args(&self) -> Vec<String> {
        let mm = |v: f64| format!("{v}mm");
        let c = mm(self.lambda_c);
        let mut out = Vec::new();
        match self.lambda_s {
            Some(s) => {
                out.push(format!("{S_RESIDUE}=..{}", mm(s)));
                out.push(format!("roughness={}..{c}", mm(s)));
            }
            None => out.push(format!("roughness=..{c}")),
        }
        match self.lambda_f {
            Some(f) => {
                out.push(format!("waviness={c}..{}", mm(f)));
                out.push(format!("form={}..", mm(f)));
            }
            None => out.push(format!("form={c}..")),
        }
        out
    }

    /// The chain in a line (`S-filter λs = 2.5 um, L-filter λc = 0.8 mm,
    /// λf = 8 mm, F-operator: least-squares plane`); `ascii` spells the
    /// nesting indices `lambda_s` (for PLY headers).
    pub fn describe(&self, ascii: bool) -> String {
        let show = |v: f64| LengthUnit::Mm.show(v);
        let mut s = match (self.lambda_s, &self.no_s_filter) {
            (Some(v), _) => format!("S-filter λs = {}", show(v)),
            (None, Some(why)) => format!("no S-filter beyond the sampling ({why})"),
            (None, None) => "no S-filter beyond the sampling".to_string(),
        };
        s += &format!(", L-filter λc = {}", show(self.lambda_c));
        if let Some(f) = self.lambda_f {
            s += &format!(", λf = {}", show(f));
        }
        s += &match &self.f_operator {
            Some(f) => format!(", F-operator: {f}"),
            None => ", F-operator: none (no --reference; the form is the longest wavelengths)"
                .to_string(),
        };
        if ascii {
            s = s
                .replace("λs", "lambda_s")
                .replace("λc", "lambda_c")
                .replace("λf", "lambda_f");
        }
        s
    }

    /// What the band `name` of this chain is; `None` for a name the chain
    /// does not make.
    pub fn filter_of(&self, name: &str, units: Option<LengthUnit>) -> Option<BandFilter> {
        let show = |v: f64| LengthUnit::Mm.show(v);
        let (c, f) = (Some(show(self.lambda_c)), self.lambda_f.map(show));
        let (surface, s_filter, l_filter) = match name {
            S_RESIDUE => ("S-filter residue", None, self.lambda_s.map(show)),
            "roughness" => ("S-L surface", self.lambda_s.map(show), c),
            "waviness" => ("waviness", c, f),
            "form" => ("form", f.or(c), None),
            _ => return None,
        };
        let unit = |mm: f64| cutoff::from_mm(mm, units.unwrap_or_default());
        Some(BandFilter {
            surface,
            s_filter,
            l_filter,
            f_operator: self.f_operator.clone(),
            lambda_s: self.lambda_s.map(unit),
            lambda_c: unit(self.lambda_c),
            lambda_f: self.lambda_f.map(unit),
            units,
        })
    }
}

/// What the chain is chosen from on a store.
pub(crate) struct Choice<'a> {
    /// The schedule's cut-offs, mm.
    pub cutoffs_mm: &'a [f64],
    /// The share of vertices clear of level k's end effects (1-based), for
    /// the default λf.
    pub included: &'a dyn Fn(u32) -> f64,
    /// The shortest cut-off the mesh resolves ([`MIN_CUTOFF_EDGES`] mean
    /// edge lengths), mm.
    pub resolvable_mm: f64,
    /// Whether a cut-off between the schedule's can be added (lossless).
    pub can_add: bool,
    pub f_operator: Option<String>,
}

/// The chain `ask` makes on a store of `choice`: what is not asked is
/// chosen as the default bands choose it (λf the longest cut-off whose end
/// effects leave half the vertices, λc the longest at most λf/5) and λs is
/// paired with λc; a λs shorter than the mesh resolves means no S-filter.
pub(crate) fn choose(ask: &Nesting, choice: &Choice) -> Result<Chain, SpecError> {
    let mut warnings = ask.check(&[])?;
    let cutoffs = choice.cutoffs_mm;
    let default = default_bands_by_wavelength(cutoffs, choice.included);
    let last_level = |name: &str| {
        default
            .iter()
            .find(|b| b.name == name)
            .and_then(|b| b.levels.last().copied())
    };
    let at = |k: u32| cutoffs[k as usize - 1];
    let lambda_c = match (ask.lambda_c, ask.lambda_f) {
        (Some(c), _) => c,
        (None, Some(f)) => cutoffs
            .iter()
            .copied()
            .rfind(|&c| c <= f / super::spec::CUTOFFS_PER_EVALUATION)
            .or_else(|| cutoffs.iter().copied().rfind(|&c| c < f))
            .ok_or_else(|| SpecError::Nesting {
                msg: format!(
                    "--lambda-f {}: no cut-off of this store is shorter, to be λc; give --lambda-c",
                    LengthUnit::Mm.show(f).replace(' ', "")
                ),
            })?,
        (None, None) => last_level("roughness").map_or(cutoffs[0], at),
    };
    // With λc asked, λf is the longest cut-off above it that keeps half the
    // vertices clear, whatever else the schedule holds: the default split's
    // fallback (one level each where none keeps half) would make the choice
    // depend on whether λc was a cut-off already.
    let default_f = match ask.lambda_c {
        Some(_) => (1..=cutoffs.len() as u32)
            .rev()
            .find(|&k| {
                (choice.included)(k) >= super::spec::DEFAULT_INCLUDED
                    && at(k) > lambda_c
                    && !same_cutoff(at(k), lambda_c)
            })
            .map(at),
        None => last_level("waviness").map(at),
    };
    let lambda_f = match ask.lambda_f {
        Some(f) => Some(f),
        None => match default_f.filter(|&f| f > lambda_c && !same_cutoff(f, lambda_c)) {
            Some(f) => Some(f),
            None => {
                warnings.push(format!(
                    "no waviness band: no cut-off above λc = {} keeps half the surface clear of its end effects; form is every wavelength above λc",
                    LengthUnit::Mm.show(lambda_c)
                ));
                None
            }
        },
    };
    if let Some(f) = lambda_f
        && f <= lambda_c
    {
        return Err(SpecError::Nesting {
            msg: format!(
                "λf {} must be longer than λc {}",
                LengthUnit::Mm.show(f),
                LengthUnit::Mm.show(lambda_c)
            ),
        });
    }
    let lambda_s_wanted = ask.lambda_s.unwrap_or_else(|| paired_lambda_s_mm(lambda_c));
    if lambda_s_wanted >= lambda_c {
        return Err(SpecError::Nesting {
            msg: format!(
                "λs {} must be shorter than λc {}",
                LengthUnit::Mm.show(lambda_s_wanted),
                LengthUnit::Mm.show(lambda_c)
            ),
        });
    }
    let scheduled = cutoffs.iter().any(|&c| same_cutoff(c, lambda_s_wanted));
    let show = |v: f64| LengthUnit::Mm.show(v);
    let no_s_filter = if lambda_s_wanted < choice.resolvable_mm && !scheduled {
        Some(format!(
            "λs = {} is below what this mesh resolves, {MIN_CUTOFF_EDGES} mean edge lengths = {}",
            show(lambda_s_wanted),
            show(choice.resolvable_mm)
        ))
    } else if !scheduled && !choice.can_add && ask.lambda_s.is_none() {
        Some(format!(
            "λs = {} is not a cut-off of this quantised store, which takes none between its own",
            show(lambda_s_wanted)
        ))
    } else {
        None
    };
    Ok(Chain {
        lambda_s: no_s_filter.is_none().then_some(lambda_s_wanted),
        lambda_s_wanted,
        lambda_c,
        lambda_f,
        f_operator: choice.f_operator.clone(),
        no_s_filter,
        warnings,
        asked: ask.is_asked().then(|| ask.options()),
    })
}

/// The chain of the bands of `store` (decomposed to `have` levels), or
/// `None` where the bands are not a chain's: `bands` given (then nothing
/// may be asked of the chain), or a relax store asked nothing. `out`: where
/// the rim distance's scratch may go, for the default λf.
pub(crate) fn of_store(
    store: &Store,
    decomp: &Decomposition,
    have: u32,
    bands: &[String],
    ask: &Nesting,
    out: &Path,
    progress: &dyn Progress,
) -> Result<Option<Chain>, BandsError> {
    ask.check(bands)?;
    if !bands.is_empty() {
        return Ok(None);
    }
    let Scheme::Gaussian { cutoffs, units } = &decomp.scheme else {
        return match ask.first_option() {
            Some(option) => Err(SpecError::NestingNeedsSchedule {
                option: option.to_string(),
            }
            .into()),
            None => Ok(None),
        };
    };
    let cutoffs_mm: Vec<f64> = cutoffs[..have as usize]
        .iter()
        .map(|&c| cutoff::to_mm(c, *units))
        .collect();
    let stats = &store.manifest.stats;
    // The default λf depends on how far end effects reach into the surface.
    let included: Vec<f64> = if ask.lambda_f.is_none() {
        std::fs::create_dir_all(out).map_err(|e| StoreError::io(out, e))?;
        let limits: Vec<f64> = (0..=have)
            .map(|k| cutoff::end_effect_distance(decomp, stats, k))
            .collect();
        let rim = RimDistance::open(store, out, limits[have as usize], progress)?;
        included_shares(&rim, &limits)
    } else {
        vec![1.0; have as usize + 1]
    };
    let f_operator = match &store.manifest.field {
        Field::Residual(r) => Some(format!("least-squares {}", r.kind.name())),
        Field::Xyz | Field::Scalar(_) => None,
    };
    let choice = Choice {
        cutoffs_mm: &cutoffs_mm,
        included: &|k| included[k as usize],
        resolvable_mm: cutoff::to_mm(MIN_CUTOFF_EDGES * stats.mean_edge_length, *units),
        can_add: decomp.tolerance.is_none(),
        f_operator,
    };
    Ok(Some(choose(ask, &choice)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    const ISO: [f64; 6] = [0.0025, 0.008, 0.025, 0.08, 0.25, 0.8];

    fn choice<'a>(cutoffs: &'a [f64], included: &'a dyn Fn(u32) -> f64) -> Choice<'a> {
        Choice {
            cutoffs_mm: cutoffs,
            included,
            resolvable_mm: 0.002,
            can_add: true,
            f_operator: Some("least-squares plane".into()),
        }
    }

    #[test]
    fn the_default_chain_pairs_lambda_s_and_names_the_iso_bands() {
        let all = |_: u32| 1.0;
        // λf the last cut-off, λc the longest at most λf / 5, λs paired.
        let c = choose(&Nesting::default(), &choice(&ISO, &all)).unwrap();
        assert_eq!(
            (c.lambda_f, c.lambda_c, c.lambda_s),
            (Some(0.8), 0.08, Some(0.0025))
        );
        assert_eq!(
            c.args(),
            [
                "s-residue=..0.0025mm",
                "roughness=0.0025mm..0.08mm",
                "waviness=0.08mm..0.8mm",
                "form=0.8mm.."
            ]
        );
        assert_eq!(
            c.describe(false),
            "S-filter λs = 2.5 um, L-filter λc = 0.08 mm, λf = 0.8 mm, F-operator: least-squares plane"
        );
        assert!(c.describe(true).contains("lambda_s = 2.5 um"));
        assert_eq!(c.asked, None);
        let r = c.filter_of("roughness", Some(LengthUnit::Um)).unwrap();
        assert_eq!(r.surface, "S-L surface");
        assert_eq!(
            (r.s_filter.as_deref(), r.l_filter.as_deref()),
            (Some("2.5 um"), Some("0.08 mm"))
        );
        assert!((r.lambda_c - 80.0).abs() < 1e-9);
        let f = c.filter_of("form", None).unwrap();
        assert_eq!((f.s_filter.as_deref(), f.l_filter), (Some("0.8 mm"), None));
        assert!(c.filter_of("other", None).is_none());

        // λs below ten edges (and not a cut-off already): no S-filter,
        // said; roughness reaches down.
        let mut coarse = choice(&ISO[1..], &all);
        coarse.resolvable_mm = 0.004;
        let c = choose(&Nesting::default(), &coarse).unwrap();
        assert_eq!(c.lambda_s, None);
        assert_eq!(c.args()[0], "roughness=..0.08mm");
        assert!(
            c.describe(false).starts_with(
                "no S-filter beyond the sampling (λs = 2.5 um is below what this mesh resolves"
            ),
            "{}",
            c.describe(false)
        );
        // A quantised store cannot take a default λs it lacks.
        let mut quantised = choice(&ISO[1..], &all);
        quantised.can_add = false;
        assert_eq!(
            choose(&Nesting::default(), &quantised).unwrap().lambda_s,
            None
        );
    }

    #[test]
    fn asked_indices_are_used_as_given_with_a_warning_off_the_series() {
        let all = |_: u32| 1.0;
        let ask = Nesting {
            lambda_c: Some(0.7),
            ..Default::default()
        };
        let c = choose(&ask, &choice(&ISO, &all)).unwrap();
        assert_eq!(
            (c.lambda_s, c.lambda_c, c.lambda_f),
            (Some(0.0025), 0.7, Some(0.8))
        );
        assert_eq!(
            c.warnings,
            [
                "λc 0.7 mm is not a preferred nesting index (0.25 mm, 0.8 mm, 2.5 mm ...); used as given"
            ]
        );
        assert_eq!(c.asked.as_deref(), Some("--lambda-c 0.7mm"));
        // Only λf: λc the longest cut-off at most a fifth of it.
        let ask = Nesting {
            lambda_f: Some(0.25),
            ..Default::default()
        };
        let c = choose(&ask, &choice(&ISO, &all)).unwrap();
        assert_eq!((c.lambda_c, c.lambda_f), (0.025, Some(0.25)));
        // λc with no default λf above it: no waviness band.
        let half = |k: u32| if k <= 2 { 1.0 } else { 0.1 };
        let ask = Nesting {
            lambda_c: Some(0.08),
            ..Default::default()
        };
        let c = choose(&ask, &choice(&ISO, &half)).unwrap();
        assert_eq!(c.lambda_f, None);
        assert_eq!(c.args().last().unwrap(), "form=0.08mm..");
        assert!(
            c.warnings[0].starts_with("no waviness band"),
            "{:?}",
            c.warnings
        );
        // The same whether λc is a cut-off of the schedule or is to be
        // added: where no cut-off above it keeps half the vertices, the
        // default split's one-level fallback does not choose λf.
        let none = |_: u32| 0.1;
        let ask = Nesting {
            lambda_c: Some(0.3),
            ..Default::default()
        };
        let without = choose(&ask, &choice(&[0.25, 0.8, 2.5], &none)).unwrap();
        let with = choose(&ask, &choice(&[0.25, 0.3, 0.8, 2.5], &none)).unwrap();
        assert_eq!((without.lambda_f, with.lambda_f), (None, None));
        let inner = |k: u32| if k <= 2 { 0.9 } else { 0.1 };
        let inner_with = |k: u32| if k <= 3 { 0.9 } else { 0.1 };
        let without = choose(&ask, &choice(&[0.25, 0.8, 2.5], &inner)).unwrap();
        let with = choose(&ask, &choice(&[0.25, 0.3, 0.8, 2.5], &inner_with)).unwrap();
        assert_eq!((without.lambda_f, with.lambda_f), (Some(0.8), Some(0.8)));
        // Wrong order, or with --band: refused.
        for (ask, want) in [
            (
                Nesting {
                    lambda_s: Some(0.08),
                    lambda_c: Some(0.025),
                    lambda_f: None,
                },
                "λs must be shorter than λc",
            ),
            (
                Nesting {
                    lambda_s: Some(0.1),
                    ..Default::default()
                },
                "λs 0.1 mm must be shorter than λc 0.08 mm",
            ),
        ] {
            let e = choose(&ask, &choice(&ISO, &all)).unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
        let e = ask.check(&["r=1".into()]).unwrap_err().to_string();
        assert!(e.contains("--lambda-c") && e.contains("--band"), "{e}");
    }
}
