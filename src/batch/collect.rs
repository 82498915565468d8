//! `batch collect`: one table of every entry's bands and their areal
//! parameters (CSV for spreadsheets, JSON for scripts), read from each
//! entry's `summary.json`; entries not done get one row with their state.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{Batch, BatchError, State};

/// One row: a band of an entry, or an entry without bands.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub entry: String,
    pub status: String,
    pub band: String,
    pub levels: String,
    /// The unit of Sa..Sz, the edge distance and area (the store's).
    pub units: String,
    #[serde(rename = "Sa")]
    pub sa: Option<f64>,
    #[serde(rename = "Sq")]
    pub sq: Option<f64>,
    #[serde(rename = "Sp")]
    pub sp: Option<f64>,
    #[serde(rename = "Sv")]
    pub sv: Option<f64>,
    #[serde(rename = "Sz")]
    pub sz: Option<f64>,
    #[serde(rename = "Ssk")]
    pub ssk: Option<f64>,
    #[serde(rename = "Sku")]
    pub sku: Option<f64>,
    /// The wavelengths the band passes, mm (gaussian stores).
    pub wavelength_min_mm: Option<f64>,
    pub wavelength_max_mm: Option<f64>,
    /// The end-effect distance (mesh units) and what it left out.
    pub edge_distance: Option<f64>,
    pub edge_excluded_vertices: Option<u64>,
    pub edge_excluded_area: Option<f64>,
    pub end_effects: String,
    pub store: String,
    pub input: String,
    pub tool_version: String,
    pub error: String,
    /// The hybrid and material ratio parameters (`summary.json`'s
    /// `hybrid` and `material_ratio`): Sdq without unit, Sdr and the ratios
    /// in per cent, heights and volumes (per unit area) in `units`.
    #[serde(flatten)]
    pub functional: Functional,
}

/// A band's `hybrid` and `material_ratio` numbers, by their names there.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Functional(std::collections::BTreeMap<&'static str, Option<f64>>);

/// The columns [`Functional`] adds, after those of earlier releases.
const FUNCTIONAL: [(&str, &str); 18] = [
    ("hybrid", "Sdq"),
    ("hybrid", "Sdr"),
    ("material_ratio", "Sk"),
    ("material_ratio", "Spk"),
    ("material_ratio", "Svk"),
    ("material_ratio", "Smr1"),
    ("material_ratio", "Smr2"),
    ("material_ratio", "Smr"),
    ("material_ratio", "Smr_c"),
    ("material_ratio", "Smc"),
    ("material_ratio", "Smc_mr"),
    ("material_ratio", "Sxp"),
    ("material_ratio", "Vm"),
    ("material_ratio", "Vv"),
    ("material_ratio", "Vmp"),
    ("material_ratio", "Vmc"),
    ("material_ratio", "Vvc"),
    ("material_ratio", "Vvv"),
];

impl Functional {
    fn of(band: &serde_json::Value) -> Functional {
        Functional(
            FUNCTIONAL
                .iter()
                .map(|&(group, key)| (key, band[group][key].as_f64()))
                .collect(),
        )
    }
}

/// The columns of the CSV, in the order of [`Row`]'s fields.
const COLUMNS: [&str; 23] = [
    "entry",
    "status",
    "band",
    "levels",
    "units",
    "Sa",
    "Sq",
    "Sp",
    "Sv",
    "Sz",
    "Ssk",
    "Sku",
    "wavelength_min_mm",
    "wavelength_max_mm",
    "edge_distance",
    "edge_excluded_vertices",
    "edge_excluded_area",
    "end_effects",
    "store",
    "input",
    "tool_version",
    "error",
    // Kept after the columns before it so that a spreadsheet's columns
    // stay where they were; the functional parameters came later.
    "line",
];

/// Every entry's rows, in manifest order, and each entry's line.
pub fn rows(batch: &Batch) -> Vec<(usize, Row)> {
    let mut out = Vec::new();
    for (e, state) in super::status(batch) {
        let dir = batch.dir(e);
        let rec = super::record::read(&dir);
        let version = rec
            .as_ref()
            .map_or(String::new(), |r| r.tool_version.clone());
        let blank = |status: &str, error: String| Row {
            entry: e.name.clone(),
            status: status.into(),
            band: String::new(),
            levels: String::new(),
            units: String::new(),
            sa: None,
            sq: None,
            sp: None,
            sv: None,
            sz: None,
            ssk: None,
            sku: None,
            wavelength_min_mm: None,
            wavelength_max_mm: None,
            edge_distance: None,
            edge_excluded_vertices: None,
            edge_excluded_area: None,
            end_effects: String::new(),
            store: String::new(),
            input: e.input.display().to_string(),
            tool_version: version.clone(),
            error,
            functional: Functional::default(),
        };
        let summary = match &state {
            State::Done => std::fs::read(dir.join("summary.json"))
                .ok()
                .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok()),
            _ => None,
        };
        let Some(s) = summary else {
            let (status, error) = match state {
                State::Done => ("done", "summary.json cannot be read".to_string()),
                State::Failed(m) => ("failed", m),
                State::Pending => ("pending", String::new()),
                State::Running => ("running", String::new()),
            };
            out.push((e.line, blank(status, error)));
            continue;
        };
        for b in s["bands"].as_array().into_iter().flatten() {
            let p = &b["parameters"];
            let f = |k: &str| p[k].as_f64();
            let units = s["units"].as_str().unwrap_or_default();
            let mm_per_unit = meshbands_unit_mm(units);
            let wl = &b["wavelengths"];
            let edge = &b["end_effects"];
            let mut row = blank("done", String::new());
            row.band = b["name"].as_str().unwrap_or_default().into();
            row.levels = b["spec"].as_str().unwrap_or_default().into();
            (row.sa, row.sq, row.sp, row.sv) = (f("Sa"), f("Sq"), f("Sp"), f("Sv"));
            (row.sz, row.ssk, row.sku) = (f("Sz"), f("Ssk"), f("Sku"));
            row.units = units.to_string();
            row.wavelength_min_mm = wl["from"].as_f64().map(|v| v * mm_per_unit);
            row.wavelength_max_mm = wl["to"].as_f64().map(|v| v * mm_per_unit);
            row.edge_distance = edge["distance"].as_f64();
            row.edge_excluded_vertices = edge["excluded_vertices"].as_u64();
            row.edge_excluded_area = edge["excluded_area"].as_f64();
            row.end_effects = s["end_effects"].as_str().unwrap_or_default().into();
            row.store = s["store"].as_str().unwrap_or_default().into();
            row.functional = Functional::of(b);
            out.push((e.line, row));
        }
    }
    out
}

/// Millimetres in one `units` of a summary (mm when it records none).
fn meshbands_unit_mm(units: &str) -> f64 {
    crate::vocab::LengthUnit::parse(units).map_or(1.0, |u| u.millimetres())
}

/// Writes `ROOT/collect.csv` and `ROOT/collect.json`; returns their paths
/// and the number of rows.
pub fn write(batch: &Batch) -> Result<(PathBuf, PathBuf, usize), BatchError> {
    let rows = rows(batch);
    let csv = batch.root.join("collect.csv");
    let json = batch.root.join("collect.json");
    let columns = || COLUMNS.iter().chain(FUNCTIONAL.iter().map(|(_, key)| key));
    let mut text = columns().copied().collect::<Vec<_>>().join(",") + "\n";
    for (line, r) in &rows {
        let v = serde_json::to_value(r).expect("a row serialises");
        let cells: Vec<String> = columns()
            .map(|c| match *c {
                "line" => line.to_string(),
                c => csv_cell(&v[c]),
            })
            .collect();
        text += &(cells.join(",") + "\n");
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |e: crate::store::StoreError| BatchError::Io {
            path,
            source: std::io::Error::other(e.to_string()),
        }
    };
    std::fs::create_dir_all(&batch.root).map_err(|e| BatchError::Io {
        path: batch.root.clone(),
        source: e,
    })?;
    crate::store::write_atomic(&csv, text.as_bytes()).map_err(io(&csv))?;
    let all: Vec<serde_json::Value> = rows
        .iter()
        .map(|(line, r)| {
            let mut v = serde_json::to_value(r).expect("a row serialises");
            v["line"] = (*line).into();
            v
        })
        .collect();
    let mut j = serde_json::to_vec_pretty(&all).expect("rows serialise");
    j.push(b'\n');
    crate::store::write_atomic(&json, &j).map_err(io(&json))?;
    Ok((csv, json, rows.len()))
}

/// A CSV cell: numbers as JSON writes them (every digit), text quoted when
/// it has a comma, a quote or a line break.
fn csv_cell(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => String::new(),
        serde_json::Value::String(s) if s.contains([',', '"', '\n', '\r']) => {
            format!("\"{}\"", s.replace('"', "\"\""))
        }
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}
