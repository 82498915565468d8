//! What made an output: the tool, the source mesh, the store and the
//! decomposition's settings, the command line and the time, as recorded in
//! `summary.json` and in the header comments of every band file, so that a
//! number in a report can be traced back to how it was obtained.

use serde::Serialize;

use crate::store::{Decomposition, Store};
use crate::vocab::{Field, LengthUnit, Scheme};

/// The provenance block of `summary.json` (FORMAT.md, "summary.json").
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Provenance {
    pub tool: &'static str,
    pub tool_version: &'static str,
    /// When the output was made: RFC 3339, UTC, to the second.
    pub created: String,
    /// The arguments of the command that made it, program name first.
    pub command_line: Vec<String>,
    pub source: Source,
    pub store: StoreRecord,
    /// What one mesh unit is; every length of the document is in it.
    /// `None` for a store imported before units were recorded.
    pub units: Option<LengthUnit>,
    pub scheme: SchemeRecord,
}

/// The mesh the store was imported from, as import saw it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Source {
    pub path: String,
    pub format: String,
    pub bytes: u64,
    /// SHA-256 of its bytes (hex); `None` for a generated mesh or a store
    /// imported before hashes were recorded.
    pub sha256: Option<String>,
    /// Its modification time, seconds since the Unix epoch.
    pub mtime: Option<i64>,
    /// The meshbands version that imported it.
    pub imported_by: String,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StoreRecord {
    pub path: String,
    /// The store's identity (8 hex digits; FORMAT.md "Integrity"): outputs
    /// of the same store and decomposition carry the same one.
    pub identity: String,
}

/// The decomposition's settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SchemeRecord {
    /// `relax` or `gaussian`.
    pub name: &'static str,
    /// Levels decomposed.
    pub levels: u32,
    /// relax: the damping step (1 is the paper's relaxation).
    pub step: Option<f64>,
    /// gaussian: each level's 50% cut-off wavelength, in `units`.
    pub cutoffs: Option<Vec<f64>>,
    /// `cotan` or `uniform`.
    pub weights: &'static str,
    /// `mixed` or `barycentric`: the vertex areas that weight the areal
    /// parameters (and are the gaussian's mass).
    pub areas: &'static str,
    /// `fixed`, `free` or `rim`.
    pub boundary: &'static str,
    /// The fitted nominal form the heights are measured over (the
    /// F-operator), if any: plane, sphere, cylinder or quadric.
    pub reference: Option<&'static str>,
    /// The value relaxed: `xyz`, a vertex property's name, or `height`.
    pub field: String,
    /// Bound on every band's absolute error when details are quantised.
    pub tolerance: Option<f64>,
}

impl Provenance {
    /// The provenance of outputs of `store`'s decomposition `decomp` (of
    /// `levels` levels) made now by `command_line`.
    pub fn of(
        store: &Store,
        decomp: &Decomposition,
        levels: u32,
        command_line: Vec<String>,
    ) -> Provenance {
        let m = &store.manifest;
        let (step, cutoffs) = match &decomp.scheme {
            Scheme::Relax { step } => (Some(*step), None),
            Scheme::Gaussian { cutoffs, .. } => (None, Some(cutoffs.clone())),
        };
        let units = match &decomp.scheme {
            Scheme::Gaussian { units, .. } => Some(*units),
            Scheme::Relax { .. } => None,
        }
        .or(m.recorded.units);
        let (reference, field) = match &m.field {
            Field::Xyz => (None, "xyz".to_string()),
            Field::Scalar(name) => (None, name.clone()),
            Field::Residual(r) => (Some(r.kind.name()), "height".to_string()),
        };
        Provenance {
            tool: "meshbands",
            tool_version: env!("CARGO_PKG_VERSION"),
            created: humantime::format_rfc3339_seconds(made_at()).to_string(),
            command_line,
            source: Source {
                path: m.source_path.clone(),
                format: m.source_format.clone(),
                bytes: m.source_bytes,
                sha256: m.recorded.source_sha256.clone(),
                mtime: m.recorded.source_mtime,
                imported_by: m.tool_version.clone(),
            },
            store: StoreRecord {
                path: store.paths.root.to_string_lossy().into_owned(),
                identity: format!("{:08x}", store.id),
            },
            units,
            scheme: SchemeRecord {
                name: decomp.scheme.name(),
                levels,
                step,
                cutoffs,
                weights: m.weights.name(),
                areas: m.vertex_areas().name(),
                boundary: m.boundary.name(),
                reference,
                field,
                tolerance: decomp.tolerance,
            },
        }
    }

    /// A length in the document's unit, for people.
    pub fn show(&self, v: f64) -> String {
        match self.units {
            Some(u) => u.show(v),
            None => format!("{v} mesh units"),
        }
    }

    /// The header comment lines of a band file (one line each; a PLY
    /// comment cannot hold a line break).
    pub fn comment_lines(&self) -> Vec<String> {
        let s = &self.scheme;
        let mut scheme = match (&s.cutoffs, s.step) {
            (Some(c), _) => {
                let c: Vec<String> = c.iter().map(|&c| self.show(c)).collect();
                format!("gaussian, {} levels, cut-offs {}", s.levels, c.join(", "))
            }
            (None, Some(step)) => format!("relax, {} levels, step {step}", s.levels),
            (None, None) => s.name.to_string(),
        };
        scheme += &format!(
            "; weights {}; areas {}; boundary {}; field {}",
            s.weights, s.areas, s.boundary, s.field
        );
        if let Some(r) = s.reference {
            scheme += &format!("; reference {r}");
        }
        if let Some(t) = s.tolerance {
            scheme += &format!("; details within {t:e}");
        }
        let src = &self.source;
        let mut source = format!("source {} ({} bytes", src.path, src.bytes);
        if let Some(h) = &src.sha256 {
            source += &format!(", sha256 {h}");
        }
        source += ")";
        vec![
            format!(
                "made by {} {} at {}",
                self.tool, self.tool_version, self.created
            ),
            format!("command {}", one_line(&self.command_line.join(" "))),
            one_line(&source),
            one_line(&format!(
                "store {} (identity {})",
                self.store.path, self.store.identity
            )),
            format!("scheme {scheme}"),
            format!(
                "units {}",
                self.units
                    .map_or("not recorded (mesh units)", |u| u.symbol())
            ),
        ]
    }
}

/// Now, or `SOURCE_DATE_EPOCH` (seconds since the Unix epoch) when set, so
/// that outputs can be made byte for byte again
/// (<https://reproducible-builds.org/specs/source-date-epoch/>).
fn made_at() -> std::time::SystemTime {
    std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|s| s.trim().parse::<u64>().ok())
        .map_or_else(std::time::SystemTime::now, |s| {
            std::time::UNIX_EPOCH + std::time::Duration::from_secs(s)
        })
}

/// `text` with every line break and control character shown as a space,
/// so it fits on one header line.
fn one_line(text: &str) -> String {
    text.chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::one_line;

    #[test]
    fn comments_stay_on_one_line() {
        assert_eq!(one_line("a\nb\r\tc"), "a b  c");
    }
}
