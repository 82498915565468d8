//! `batch collect`'s page, `ROOT/collect.html`: the rows of `collect.json`
//! in one table, grouped by entry, with a thumbnail of each band beside
//! its row, drawn by the renderer from the entry's store into
//! `ROOT/thumbs/NAME/`. Made of the report page's pieces
//! (`render::page`): offline, printable to PDF.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::collect::{EntryRows, Page, Row, write_file};
use super::{Batch, BatchError, State};
use crate::bands::EndEffects;
use crate::progress::Progress;
use crate::render::figure::number;
use crate::render::page::{self, esc, sci};
use crate::render::{self, BandImage, RenderConfig, RenderError, Style};
use crate::vocab::LengthUnit;

/// The page's file name in the batch root (beside `collect.csv` and
/// `collect.json`, which the same command writes from the same rows).
pub const PAGE: &str = "collect.html";
/// The thumbnails' directory in the batch root: `thumbs/NAME/BAND.png`.
pub const THUMBS: &str = "thumbs";
/// The default thumbnail width, pixels.
pub const THUMBNAIL_WIDTH: u32 = 160;
/// What an entry's thumbnails were drawn from, beside them.
const STAMP: &str = "thumbs.json";
const STAMP_FORMAT: &str = "meshbands-thumbs 1";

/// What `collect.html` was written with.
#[derive(Debug, Clone)]
pub struct PageWritten {
    pub path: PathBuf,
    /// Entries whose thumbnails were drawn now, and kept from before.
    pub drawn: usize,
    pub kept: usize,
    /// Done entries without thumbnails, and why.
    pub missing: Vec<(String, String)>,
}

/// An entry's thumbnails on the page.
enum Thumbs {
    /// The page has no thumbnails, or the entry is not done.
    None,
    Drawn(Vec<BandImage>),
    /// A done entry's, which could not be drawn: why.
    Missing(String),
}

/// `thumbs.json`: what an entry's thumbnails show, and what they were
/// drawn from, so that a later `collect` keeps them while the entry's
/// record is the same.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Stamp {
    format: String,
    tool_version: String,
    /// The entry record's `finished` and `settings_sha256`.
    finished: u64,
    settings_sha256: String,
    width: u32,
    images: Vec<BandImage>,
}

/// Draws the thumbnails of the done entries (or keeps those drawn for the
/// same record) and writes `ROOT/collect.html`.
pub(super) fn write(
    batch: &Batch,
    entries: &[EntryRows],
    what: Page,
    threads: Option<usize>,
    progress: &dyn Progress,
) -> Result<PageWritten, BatchError> {
    let path = batch.root.join(PAGE);
    let mut written = PageWritten {
        path: path.clone(),
        drawn: 0,
        kept: 0,
        missing: Vec::new(),
    };
    let mut thumbs = Vec::with_capacity(entries.len());
    let done = entries.iter().filter(|e| e.state == State::Done).count();
    if let Page::Thumbnails { .. } = what {
        progress.measured("thumbnails", done as u64, "entries");
    }
    for e in entries {
        let t = match (what, &e.state) {
            // A done entry whose summary cannot be read shows its error.
            (Page::Thumbnails { .. }, State::Done)
                if e.rows.is_empty() || e.rows.iter().any(|r| r.band.is_empty()) =>
            {
                progress.advance(1);
                Thumbs::None
            }
            (Page::Thumbnails { width }, State::Done) => {
                let t = match thumbnails(batch, e, width, threads, progress) {
                    Ok((images, kept)) => {
                        if kept {
                            written.kept += 1;
                        } else {
                            written.drawn += 1;
                        }
                        Thumbs::Drawn(images)
                    }
                    Err(Why::Interrupted) => {
                        return Err(BatchError::Interrupted { page: path });
                    }
                    Err(Why::Not(msg)) => {
                        progress.note(&format!("{}: no thumbnails: {msg}", e.entry.name));
                        written.missing.push((e.entry.name.clone(), msg.clone()));
                        Thumbs::Missing(msg)
                    }
                };
                progress.advance(1);
                t
            }
            (Page::Thumbnails { .. }, _) => {
                // Pictures of outputs the entry no longer has.
                let dir = thumbs_dir(batch, e);
                if dir.join(STAMP).is_file() {
                    let _ = std::fs::remove_dir_all(&dir);
                }
                Thumbs::None
            }
            _ => Thumbs::None,
        };
        thumbs.push(t);
    }
    let with_thumbs = matches!(what, Page::Thumbnails { .. });
    write_file(&path, html(batch, entries, &thumbs, with_thumbs).as_bytes())?;
    Ok(written)
}

/// Why an entry has no thumbnails.
enum Why {
    Interrupted,
    Not(String),
}

fn thumbs_dir(batch: &Batch, e: &EntryRows) -> PathBuf {
    batch.root.join(THUMBS).join(&e.entry.name)
}

/// The entry's thumbnails, and whether they were kept from before:
/// drawn from its store with the bands its `summary.json` lists (each
/// as its levels), and checked to be those bands (the same Sq, bit for
/// bit), so that a store changed since shows no pictures of other bands.
/// Files, not `data:` URIs, so that a fleet's page stays small and loads
/// at once, and a later `collect` can keep them; relative to the page,
/// so ROOT can be copied as a whole.
fn thumbnails(
    batch: &Batch,
    e: &EntryRows,
    width: u32,
    threads: Option<usize>,
    progress: &dyn Progress,
) -> Result<(Vec<BandImage>, bool), Why> {
    let Some(rec) = &e.record else {
        return Err(Why::Not("it has no entry.json".into()));
    };
    let dir = thumbs_dir(batch, e);
    let mut stamp = Stamp {
        format: STAMP_FORMAT.into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        finished: rec.finished,
        settings_sha256: rec.settings_sha256.clone(),
        width,
        images: Vec::new(),
    };
    if let Some(old) = read_stamp(&dir)
        && (Stamp {
            images: Vec::new(),
            ..old.clone()
        }) == stamp
        && shows(&old.images, &e.rows)
        && old.images.iter().all(|im| dir.join(&im.file).is_file())
    {
        return Ok((old.images, true));
    }
    // No stamp while the pictures change: one of the old ones would vouch
    // for what an interrupted or refused drawing leaves.
    let _ = std::fs::remove_file(dir.join(STAMP));
    let job = batch.job(e.entry).map_err(Why::Not)?;
    let store = job.store();
    let cfg = RenderConfig {
        bands: e
            .rows
            .iter()
            .map(|r| format!("{}={}", r.band, r.levels))
            .collect(),
        width,
        style: Style::Bare,
        end_effects: match e.rows[0].end_effects.as_str() {
            "include" => EndEffects::Include,
            _ => EndEffects::Exclude,
        },
        threads,
        ..RenderConfig::default()
    };
    let quiet = Named {
        name: &e.entry.name,
        inner: progress,
    };
    let images = render::render(&store, &dir, &cfg, &quiet).map_err(|err| match err {
        RenderError::Interrupted { .. } => Why::Interrupted,
        other => Why::Not(other.to_string()),
    })?;
    if !shows(&images, &e.rows) {
        let _ = std::fs::remove_dir_all(&dir);
        return Err(Why::Not(format!(
            "{}: the store no longer gives the bands of summary.json (their Sq differs); run the batch again",
            store.display()
        )));
    }
    // Pictures of bands the entry no longer has.
    for f in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
        let name = f.file_name().to_string_lossy().into_owned();
        if name.ends_with(".png") && !images.iter().any(|im| im.file == name) {
            let _ = std::fs::remove_file(f.path());
        }
    }
    stamp.images = images.clone();
    let json = serde_json::to_vec_pretty(&stamp).expect("a stamp serialises");
    write_file(&dir.join(STAMP), &json).map_err(|err| Why::Not(err.to_string()))?;
    Ok((images, false))
}

/// Whether `images` are pictures of the bands of `rows`: the same names
/// and Sq, in order.
fn shows(images: &[BandImage], rows: &[Row]) -> bool {
    images.len() == rows.len()
        && images
            .iter()
            .zip(rows)
            .all(|(im, r)| im.band == r.band && im.sq.map(f64::to_bits) == r.sq.map(f64::to_bits))
}

fn read_stamp(dir: &Path) -> Option<Stamp> {
    let s: Stamp = serde_json::from_slice(&std::fs::read(dir.join(STAMP)).ok()?).ok()?;
    (s.format == STAMP_FORMAT).then_some(s)
}

/// Passes on the renderer's notes (with the entry's name) and the
/// interruption, not its stages: the thumbnails have one bar of their own.
struct Named<'a> {
    name: &'a str,
    inner: &'a dyn Progress,
}

impl Progress for Named<'_> {
    fn note(&self, msg: &str) {
        self.inner.note(&format!("{}: {msg}", self.name));
    }
    fn interrupted(&self) -> bool {
        self.inner.interrupted()
    }
}

/// The page's own rules, after the report's: wider, an entry's head row
/// as a band across the table, its rows together on screen; on paper
/// (landscape) smaller pictures, and pages filled row by row, the head
/// kept with the entry's first band.
const STYLE: &str = r#"
body { max-width: 1500px; }
table.fleet { font-size: 0.8em; }
table.fleet th, table.fleet td { padding: 0.2em 0.4em; }
table.fleet td.band { vertical-align: top; padding-top: 0.5em; }
table.fleet .sub { color: #555; font-size: 0.9em; }
table.fleet tbody { break-inside: avoid; page-break-inside: avoid; }
table.fleet tr.entry th { text-align: left; font-weight: normal; background: #eaeff4;
                          border-top: 2px solid #c4ccd4; padding-top: 0.4em; }
table.fleet td { vertical-align: middle; }
table.fleet td.thumb, table.fleet th.thumb { padding: 3px 0.4em; text-align: left; }
table.fleet td.thumb img { display: block; }
table.fleet .limits { color: #555; font-size: 0.85em; }
table.fleet td.error { text-align: left; white-space: normal; color: #8a1c1c; }
.state { font-weight: bold; }
.state-done { color: #1d6b2c; }
.state-failed { color: #a01c1c; }
.state-pending, .state-running { color: #8a6400; }
@page { size: A4 landscape; margin: 10mm; }
@media print {
  table.fleet { break-inside: auto; font-size: 0.7em; }
  table.fleet tbody { break-inside: auto; page-break-inside: auto; }
  table.fleet tr { break-inside: avoid; page-break-inside: avoid; }
  table.fleet tr.entry { break-after: avoid; page-break-after: avoid; }
  table.fleet td.thumb img { width: 96px; }
}
"#;

fn state_name(s: &State) -> &'static str {
    match s {
        State::Done => "done",
        State::Failed(_) => "failed",
        State::Pending => "pending",
        State::Running => "running",
    }
}

fn html(batch: &Batch, entries: &[EntryRows], thumbs: &[Thumbs], with_thumbs: bool) -> String {
    let manifest = batch.manifest.path.display().to_string();
    let mut h = page::start(&format!("meshbands batch: {}", esc(&manifest)), STYLE);
    let count = |s: &str| entries.iter().filter(|e| state_name(&e.state) == s).count();
    let _ = writeln!(
        h,
        "<h1>meshbands batch</h1>\n<p>Every entry of <code>{}</code> and the areal parameters of its bands.</p>",
        esc(&manifest)
    );
    let _ = writeln!(
        h,
        "<table class=\"provenance\" id=\"batch\">\n\
         <tr><th>manifest</th><td><code>{}</code></td></tr>\n\
         <tr><th>root</th><td><code>{}</code></td></tr>\n\
         <tr><th>entries</th><td id=\"counts\">{}: {} done, {} failed, {} pending, {} running</td></tr>\n\
         <tr><th>written by</th><td>meshbands {}</td></tr>\n</table>",
        esc(&manifest),
        esc(&batch.root.display().to_string()),
        entries.len(),
        count("done"),
        count("failed"),
        count("pending"),
        count("running"),
        env!("CARGO_PKG_VERSION")
    );
    let mut note = String::from(
        "Sa, Sq, Sp, Sv, Sz, the end-effect distance and the area left out are in the unit of each entry's store; Ssk and Sku have none.",
    );
    if with_thumbs {
        note += " Each picture is the band's height in colour on its form surface, seen as <code>meshbands render</code> sees it: blue below, red above, light grey at zero, to the limits under it (± 3 Sq; ± 3 RMS about the mean for a band with the approximation); grey: edge vertices, within the band's end effects.";
    }
    let _ = writeln!(h, "<p class=\"note\">{note}</p>");

    h.push_str(
        "<h2>Entries</h2>\n<table class=\"fleet\" id=\"entries\">\n<thead><tr><th>band, levels, wavelengths</th>",
    );
    if with_thumbs {
        h.push_str("<th class=\"thumb\">picture</th>");
    }
    let _ = writeln!(
        h,
        "{}<th>end-effect distance</th><th>vertices left out</th><th>area left out</th></tr></thead>",
        page::parameter_heads()
    );
    let columns = 11 + usize::from(with_thumbs);
    for (e, t) in entries.iter().zip(thumbs) {
        entry(&mut h, e, t, with_thumbs, columns);
    }
    h.push_str("</table>\n");
    page::end(
        &mut h,
        "collect.csv and collect.json beside this page have every number at full precision.",
    );
    h
}

/// One entry's rows: its head (state, line, input, store, unit, end
/// effects, release), then a row per band, or the error of a failed one.
fn entry(h: &mut String, e: &EntryRows, thumbs: &Thumbs, with_thumbs: bool, columns: usize) {
    let state = state_name(&e.state);
    let first = e.rows.first();
    let _ = write!(
        h,
        "<tbody data-entry=\"{0}\" data-state=\"{state}\">\n<tr class=\"entry\"><th colspan=\"{columns}\"><b>{0}</b> <span class=\"state state-{state}\">{state}</span> · line {1} · input <code>{2}</code>",
        esc(&e.entry.name),
        e.entry.line,
        esc(&e.entry.input.display().to_string())
    );
    if let Some(r) = first.filter(|r| !r.band.is_empty()) {
        let _ = write!(
            h,
            " · store <code>{}</code> · unit <span data-key=\"units\">{}</span> · edge vertices {}",
            esc(&r.store),
            esc(&r.units),
            match r.end_effects.as_str() {
                "include" => "kept in the parameters",
                _ => "left out of the parameters",
            }
        );
    }
    if let Some(v) = first.map(|r| &r.tool_version).filter(|v| !v.is_empty()) {
        let _ = write!(h, " · meshbands {}", esc(v));
    }
    if let Thumbs::Missing(why) = thumbs {
        let _ = write!(h, " · no pictures: {}", esc(why));
    }
    h.push_str("</th></tr>\n");
    let images = match thumbs {
        Thumbs::Drawn(images) => &images[..],
        _ => &[],
    };
    for r in e.rows.iter().filter(|r| !r.band.is_empty()) {
        band_row(h, e, r, images, with_thumbs);
    }
    if let Some(r) = first.filter(|r| !r.error.is_empty()) {
        let _ = writeln!(
            h,
            "<tr><td colspan=\"{columns}\" class=\"error\" data-key=\"error\">{}</td></tr>",
            esc(&r.error)
        );
    }
    h.push_str("</tbody>\n");
}

fn band_row(h: &mut String, e: &EntryRows, r: &Row, images: &[BandImage], with_thumbs: bool) {
    // Name, levels and wavelengths in one cell, so that the row fits a
    // screen's or a landscape page's width beside its picture.
    let wl = page::wavelengths(
        r.wavelength_min_mm.map(|lo| (lo, r.wavelength_max_mm)),
        |v| LengthUnit::Mm.show(v),
    );
    let _ = write!(
        h,
        "<tr data-band=\"{0}\"><td class=\"band\"><b>{0}</b><br><span class=\"sub\">levels <span data-key=\"levels\">{1}</span></span>",
        esc(&r.band),
        esc(&r.levels)
    );
    if r.wavelength_min_mm.is_some() {
        let _ = write!(
            h,
            "<br><span class=\"sub\" data-key=\"wavelengths\">{wl}</span>"
        );
    }
    h.push_str("</td>");
    if with_thumbs {
        h.push_str("<td class=\"thumb\">");
        if let Some(im) = images.iter().find(|im| im.band == r.band) {
            let mut limits = format!("colours ±{}", number(im.limit));
            if im.centre != 0.0 {
                limits += &format!(" about {}", number(im.centre));
            }
            let _ = write!(
                h,
                "<img src=\"{THUMBS}/{0}/{1}\" width=\"{2}\" height=\"{3}\" alt=\"{0}, band {4}: its height in colour on the form surface\"><span class=\"limits\">{5}</span>",
                esc(&e.entry.name),
                esc(&im.file),
                im.width,
                im.height,
                esc(&r.band),
                esc(&limits)
            );
        }
        h.push_str("</td>");
    }
    let params = match [r.sa, r.sq, r.sp, r.sv, r.sz, r.ssk, r.sku] {
        [
            Some(a),
            Some(q),
            Some(p),
            Some(v),
            Some(z),
            Some(sk),
            Some(ku),
        ] => Some([a, q, p, v, z, sk, ku]),
        _ => None,
    };
    let none = if r.levels == "approx" {
        "(surface)"
    } else {
        "(no vertex)"
    };
    page::parameter_cells(h, params, none);
    let opt = |v: Option<f64>| v.map_or("–".into(), sci);
    let _ = writeln!(
        h,
        "<td data-key=\"edge_distance\">{}</td><td data-key=\"edge_excluded_vertices\">{}</td><td data-key=\"edge_excluded_area\">{}</td></tr>",
        opt(r.edge_distance),
        r.edge_excluded_vertices
            .map_or("–".into(), |v| v.to_string()),
        opt(r.edge_excluded_area)
    );
}
