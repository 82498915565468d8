//! An entry's settings as text (a manifest's columns, its defaults, the
//! command line's options), layered, and read into a job's config.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::bands::{EndEffects, Nesting};
use crate::import::{ImportConfig, Weld};
use crate::job::{JobConfig, Length, SchemeAsk, SchemeKind, Source};
use crate::reference::ReferenceKind;
use crate::vocab::{BoundaryPolicy, LengthUnit, VertexAreas, VertexOrder, WeightScheme};

/// The settings a manifest column, a manifest default or a command-line
/// option may give, by name; each is what the option of `run` of the same
/// name (`end_effects`: `--end-effects`; `bands`: `--band`, repeated;
/// `lambda_s`: `--lambda-s`; `smr_c`: `--smr-c`) says.
pub const KEYS: [&str; 19] = [
    "field",
    "reference",
    "boundary",
    "weights",
    "areas",
    "order",
    "units",
    "scheme",
    "step",
    "cutoffs",
    "levels",
    "tolerance",
    "bands",
    "end_effects",
    "lambda_s",
    "lambda_c",
    "lambda_f",
    "smr_c",
    "smc_mr",
];

/// Settings by name, as written; an empty value is "not given".
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Settings(pub BTreeMap<String, String>);

impl Settings {
    /// Sets `key` (one of [`KEYS`]) to `value`; an empty value is none.
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), String> {
        if !KEYS.contains(&key) {
            return Err(format!(
                "unknown setting `{key}`; the settings are {}",
                KEYS.join(", ")
            ));
        }
        let v = value.trim();
        if !v.is_empty() {
            self.0.insert(key.to_string(), v.to_string());
        }
        Ok(())
    }

    /// These settings, with `base`'s where these give none.
    pub fn over(&self, base: &Settings) -> Settings {
        let mut s = base.clone();
        s.0.extend(self.0.iter().map(|(k, v)| (k.clone(), v.clone())));
        s
    }

    fn get(&self, key: &str) -> Option<&str> {
        self.0.get(key).map(String::as_str)
    }

    /// The job these settings ask for on `source`, writing into `out`;
    /// every value is read and checked (`key: why` when one is wrong).
    pub fn job(&self, source: Source, out: PathBuf) -> Result<JobConfig, String> {
        let bad = |key: &str, why: String| format!("{key}: {why}");
        let parse = |key: &str, f: &dyn Fn(&str) -> Option<()>| -> Result<(), String> {
            match self.get(key) {
                Some(v) if f(v).is_none() => Err(bad(key, format!("`{v}` is not valid"))),
                _ => Ok(()),
            }
        };
        let choice = |key: &str, options: &[&str]| -> Result<Option<usize>, String> {
            match self.get(key) {
                None => Ok(None),
                Some(v) => options
                    .iter()
                    .position(|o| *o == v)
                    .map(Some)
                    .ok_or_else(|| bad(key, format!("`{v}`: expected {}", options.join(" or ")))),
            }
        };
        let field = self.get("field").filter(|f| *f != "xyz").map(String::from);
        let reference = match self.get("reference") {
            None => None,
            Some(r) => Some(ReferenceKind::parse(r).ok_or_else(|| {
                bad(
                    "reference",
                    format!("`{r}`: expected plane, sphere, cylinder or quadric"),
                )
            })?),
        };
        if field.is_some() && reference.is_some() {
            return Err("field and reference cannot both be given".into());
        }
        let boundary = match choice("boundary", &["free", "fixed", "rim"])? {
            Some(0) => BoundaryPolicy::Free,
            Some(1) => BoundaryPolicy::Fixed,
            Some(_) => BoundaryPolicy::Rim,
            None => crate::job::default_boundary(field.is_some(), reference.is_some()),
        };
        let weights = match choice("weights", &["cotan", "uniform"])? {
            Some(1) => WeightScheme::Uniform,
            _ => WeightScheme::Cotan,
        };
        let areas = match choice("areas", &["mixed", "barycentric"])? {
            Some(1) => VertexAreas::Barycentric,
            _ => VertexAreas::Mixed,
        };
        let order = match choice("order", &["hilbert", "input"])? {
            Some(1) => VertexOrder::Input,
            _ => VertexOrder::Hilbert,
        };
        let units =
            match self.get("units") {
                None => None,
                Some(u) => Some(LengthUnit::parse(u).ok_or_else(|| {
                    bad("units", format!("unknown unit `{u}`: use m, mm, um or nm"))
                })?),
            };
        let scheme = choice("scheme", &["relax", "gaussian"])?.map(|k| {
            if k == 0 {
                SchemeKind::Relax
            } else {
                SchemeKind::Gaussian
            }
        });
        let number = |key: &str| -> Result<Option<f64>, String> {
            self.get(key)
                .map(|v| {
                    v.parse::<f64>()
                        .map_err(|_| bad(key, format!("`{v}` is not a number")))
                })
                .transpose()
        };
        parse("levels", &|v| v.parse::<u32>().ok().map(|_| ()))?;
        let levels = self
            .get("levels")
            .map(|v| v.parse::<u32>().expect("checked"));
        let cutoffs = match self.get("cutoffs") {
            None => Vec::new(),
            Some(v) => split_list(v, &[',', ';'])
                .map(|c| Length::parse(c).map_err(|e| bad("cutoffs", e)))
                .collect::<Result<_, _>>()?,
        };
        let bands = self.get("bands").map_or(Vec::new(), |v| {
            split_list(v, &[';']).map(String::from).collect()
        });
        let nesting_index = |key: &str| -> Result<Option<f64>, String> {
            self.get(key)
                .map(|v| Length::parse(v).map(|l| l.mm()).map_err(|e| bad(key, e)))
                .transpose()
        };
        let nesting = Nesting {
            lambda_s: nesting_index("lambda_s")?,
            lambda_c: nesting_index("lambda_c")?,
            lambda_f: nesting_index("lambda_f")?,
        };
        let smr_c = self
            .get("smr_c")
            .map(|v| Length::parse_height(v).map_err(|e| bad("smr_c", e)))
            .transpose()?;
        let smc_mr = number("smc_mr")?
            .map(|mr| crate::bands::material::check_mr_percent(mr).map_err(|e| bad("smc_mr", e)))
            .transpose()?;
        let end_effects = match choice("end_effects", &["exclude", "include"])? {
            Some(1) => EndEffects::Include,
            _ => EndEffects::Exclude,
        };
        Ok(JobConfig {
            source,
            out,
            import: ImportConfig {
                field,
                reference,
                weights,
                areas,
                boundary,
                weld: Weld::Auto,
                force: false,
                memory: None,
                order,
                tmp: None,
                units,
                threads: None,
            },
            scheme: SchemeAsk {
                scheme,
                step: number("step")?,
                cutoffs,
                levels,
            },
            tolerance: number("tolerance")?,
            bands,
            nesting,
            threads: None,
            end_effects,
            force: true,
            files: crate::bands::BandsConfig {
                smr_c,
                smc_mr,
                ..Default::default()
            },
        })
    }
}

/// The items of a list separated by any of `seps` or white space.
fn split_list<'a>(v: &'a str, seps: &'a [char]) -> impl Iterator<Item = &'a str> {
    v.split(move |c: char| seps.contains(&c) || c.is_whitespace())
        .filter(|s| !s.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_layer_and_read_into_a_job() {
        let mut base = Settings::default();
        base.set("scheme", "gaussian").unwrap();
        base.set("bands", "r=..25um; f=25um..").unwrap();
        let mut entry = Settings::default();
        entry.set("units", "um").unwrap();
        entry.set("cutoffs", "2.5um, 25um").unwrap();
        entry.set("reference", "").unwrap();
        let job = entry
            .over(&base)
            .job(Source::Builtin, PathBuf::from("out"))
            .unwrap();
        assert_eq!(job.scheme.scheme, Some(SchemeKind::Gaussian));
        assert_eq!(job.scheme.cutoffs.len(), 2);
        assert_eq!(job.bands, ["r=..25um", "f=25um.."]);
        assert_eq!(job.import.units, Some(LengthUnit::Um));
        assert_eq!(job.import.boundary, BoundaryPolicy::Fixed);
        assert_eq!(job.import.areas, VertexAreas::Mixed);
        entry.set("areas", "barycentric").unwrap();
        let job = entry.job(Source::Builtin, PathBuf::from("out")).unwrap();
        assert_eq!(job.import.areas, VertexAreas::Barycentric);
        assert_eq!(job.settings()["areas"], "barycentric");
        entry.set("areas", "voronoi").unwrap();
        let e = entry.job(Source::Builtin, PathBuf::new()).unwrap_err();
        assert!(e.starts_with("areas: `voronoi`"), "{e}");
        assert_eq!(job.nesting, Nesting::default());
        let mut iso = Settings::default();
        iso.set("lambda_c", "0.8mm").unwrap();
        iso.set("lambda_s", "2.5um").unwrap();
        let job = iso.job(Source::Builtin, PathBuf::new()).unwrap();
        assert_eq!(
            (job.nesting.lambda_s, job.nesting.lambda_c),
            (Some(0.0025), Some(0.8))
        );
        assert_eq!(job.settings()["lambda_c"], "0.8mm");
        assert!(job.settings().get("lambda_f").is_none());
        iso.set("lambda_f", "long").unwrap();
        let e = iso.job(Source::Builtin, PathBuf::new()).unwrap_err();
        assert!(e.starts_with("lambda_f: `long`"), "{e}");
        let mut ratio = Settings::default();
        ratio.set("smr_c", "-0.5um").unwrap();
        ratio.set("smc_mr", "20").unwrap();
        let job = ratio.job(Source::Builtin, PathBuf::new()).unwrap();
        assert_eq!(
            job.files.smr_c.as_ref().map(Length::to_string).as_deref(),
            Some("-0.5um")
        );
        assert_eq!(job.files.smc_mr, Some(20.0));
        assert_eq!(job.settings()["smr_c"], "-0.5um");
        assert_eq!(job.settings()["smc_mr"], 20.0);
        assert!(
            Settings::default()
                .job(Source::Builtin, PathBuf::new())
                .unwrap()
                .settings()
                .get("smr_c")
                .is_none()
        );
        ratio.set("smc_mr", "120").unwrap();
        let e = ratio.job(Source::Builtin, PathBuf::new()).unwrap_err();
        assert!(e.starts_with("smc_mr: "), "{e}");
        assert!(Settings::default().set("colour", "red").is_err());
        let mut wrong = Settings::default();
        wrong.set("levels", "many").unwrap();
        let e = wrong.job(Source::Builtin, PathBuf::new()).unwrap_err();
        assert!(e.starts_with("levels: `many`"), "{e}");
    }
}
