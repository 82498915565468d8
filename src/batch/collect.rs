//! `batch collect`: one table of every entry's bands and their areal
//! parameters (CSV for spreadsheets, JSON for scripts), read from each
//! entry's `summary.json`; entries not done get one row with their state.
//! The same rows make the page, `collect.html` (`page.rs`).

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::record::Record;
use super::{Batch, BatchError, Entry, State};
use crate::progress::Progress;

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

/// One entry as `collect` finds it: its state, its record, and its rows
/// (one per band if it is done, else one with its state).
#[derive(Debug, Clone)]
pub struct EntryRows<'a> {
    pub entry: &'a Entry,
    pub state: State,
    pub record: Option<Record>,
    pub rows: Vec<Row>,
}

/// Every entry's rows, in manifest order, and each entry's line.
pub fn rows(batch: &Batch) -> Vec<(usize, Row)> {
    flat(&entries(batch))
}

fn flat(entries: &[EntryRows]) -> Vec<(usize, Row)> {
    entries
        .iter()
        .flat_map(|e| e.rows.iter().map(|r| (e.entry.line, r.clone())))
        .collect()
}

/// Every entry with its rows, in manifest order.
pub fn entries(batch: &Batch) -> Vec<EntryRows<'_>> {
    super::status(batch)
        .into_iter()
        .map(|(e, state)| {
            let record = super::record::read(&batch.dir(e));
            let rows = entry_rows(batch, e, &state, record.as_ref());
            EntryRows {
                entry: e,
                state,
                record,
                rows,
            }
        })
        .collect()
}

fn entry_rows(batch: &Batch, e: &Entry, state: &State, rec: Option<&Record>) -> Vec<Row> {
    let dir = batch.dir(e);
    let version = rec.map_or(String::new(), |r| r.tool_version.clone());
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
    let summary = match state {
        State::Done => std::fs::read(dir.join("summary.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok()),
        _ => None,
    };
    let Some(s) = summary else {
        let (status, error) = match state {
            State::Done => ("done", "summary.json cannot be read".to_string()),
            State::Failed(m) => ("failed", m.clone()),
            State::Pending => ("pending", String::new()),
            State::Running => ("running", String::new()),
        };
        return vec![blank(status, error)];
    };
    let mut out = Vec::new();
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
        out.push(row);
    }
    out
}

/// Millimetres in one `units` of a summary (mm when it records none).
fn meshbands_unit_mm(units: &str) -> f64 {
    crate::vocab::LengthUnit::parse(units).map_or(1.0, |u| u.millimetres())
}

/// What `batch collect` writes besides the tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Page {
    /// No `collect.html`.
    None,
    /// `collect.html` without thumbnails.
    Table,
    /// `collect.html` with a thumbnail of each band, `width` pixels wide.
    Thumbnails { width: u32 },
}

/// How `batch collect` runs.
#[derive(Debug, Clone, Copy)]
pub struct CollectConfig {
    pub page: Page,
    /// Worker threads of the renderer (`None`: every core).
    pub threads: Option<usize>,
}

impl Default for CollectConfig {
    fn default() -> Self {
        CollectConfig {
            page: Page::Thumbnails {
                width: super::page::THUMBNAIL_WIDTH,
            },
            threads: None,
        }
    }
}

/// What `batch collect` wrote.
#[derive(Debug, Clone)]
pub struct Written {
    pub csv: PathBuf,
    pub json: PathBuf,
    pub rows: usize,
    /// `collect.html`, unless [`Page::None`].
    pub page: Option<super::page::PageWritten>,
}

/// Writes `ROOT/collect.csv` and `ROOT/collect.json`, then (unless
/// [`Page::None`]) `ROOT/collect.html` and its thumbnails. The tables are
/// written first: an interrupted page leaves them complete.
pub fn write(
    batch: &Batch,
    cfg: &CollectConfig,
    progress: &dyn Progress,
) -> Result<Written, BatchError> {
    let entries = entries(batch);
    let rows = flat(&entries);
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
    std::fs::create_dir_all(&batch.root).map_err(|e| BatchError::Io {
        path: batch.root.clone(),
        source: e,
    })?;
    write_file(&csv, text.as_bytes())?;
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
    write_file(&json, &j)?;
    let page = match cfg.page {
        Page::None => None,
        page => Some(super::page::write(
            batch,
            &entries,
            page,
            cfg.threads,
            progress,
        )?),
    };
    Ok(Written {
        csv,
        json,
        rows: rows.len(),
        page,
    })
}

/// Writes `bytes` to `path` atomically, as a batch error.
pub(super) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), BatchError> {
    crate::store::write_atomic(path, bytes).map_err(|e| BatchError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    })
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

#[cfg(test)]
mod tests {
    /// summary.json's numbers read back as the very f64s written: collect's
    /// columns and the fleet page's check of its pictures (Sq bit for bit)
    /// rely on it, and serde_json's default float parser is not correctly
    /// rounded for every 17-digit input.
    #[test]
    fn summary_numbers_read_back_bit_for_bit() {
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut bad = 0;
        for _ in 0..200_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            // Heights and areas: mantissas in full, exponents of 1e-9 to 1e3.
            let x = f64::from_bits((state >> 12) | ((1023 - 30 + (state % 40)) << 52));
            let doc = serde_json::json!({ "Sq": x });
            let back: serde_json::Value =
                serde_json::from_slice(&serde_json::to_vec_pretty(&doc).unwrap()).unwrap();
            if back["Sq"].as_f64().map(f64::to_bits) != Some(x.to_bits()) {
                bad += 1;
            }
        }
        assert_eq!(bad, 0, "of 200000 values, {bad} read back otherwise");
    }
}
