//! `report.html`: one page beside the bands with what they were made from
//! (every field of `summary.json` but the bands, so new provenance fields
//! appear without a change here), the parameter table, the band pictures
//! and the spectrum of levels. Self-contained: no script, no external font
//! or style, pictures as relative files beside it; printable to PDF.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::Value;

use super::BandImage;
use super::figure::number;
use crate::bands::Summary;
use crate::bands::spectrum::Spectrum;
use crate::store::{StoreError, write_atomic};

/// The report's file name.
pub const REPORT: &str = "report.html";
/// The spectrum plot's file name, beside the report.
pub const SPECTRUM_PNG: &str = "spectrum.png";

/// Writes `OUT/report.html` (under a temporary name, then renamed).
pub fn write(
    out: &Path,
    summary: &Summary,
    images: &[BandImage],
    spectrum: Option<&Spectrum>,
) -> Result<PathBuf, StoreError> {
    let path = out.join(REPORT);
    crate::stale::remove_stale(out, |n| n == REPORT);
    write_atomic(&path, html(summary, images, spectrum).as_bytes())?;
    Ok(path)
}

const STYLE: &str = r#"
body { font-family: "DejaVu Sans", "Helvetica Neue", Arial, sans-serif; color: #111;
       max-width: 1100px; margin: 1.5em auto; padding: 0 1em; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.92em; }
th, td { padding: 0.2em 0.65em; border-bottom: 1px solid #e2e2e2; text-align: right;
         font-variant-numeric: tabular-nums; white-space: nowrap; }
th { background: #f3f3f3; white-space: normal; }
th:first-child, td:first-child { text-align: left; }
table.provenance th, table.provenance td { text-align: left; vertical-align: top; }
code { font-family: "DejaVu Sans Mono", monospace; font-size: 0.92em; }
figure { margin: 1em 0 1.6em; break-inside: avoid; page-break-inside: avoid; }
img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { color: #444; font-size: 0.9em; margin-top: 0.3em; }
.note { color: #444; font-size: 0.9em; }
footer { margin-top: 2em; color: #666; font-size: 0.85em; }
@page { margin: 14mm; }
@media print {
  body { max-width: none; margin: 0; padding: 0; }
  h2 { break-after: avoid; page-break-after: avoid; }
  table { break-inside: avoid; }
}
"#;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A JSON value as text for a person: strings plain, lists joined,
/// objects as `key: value` pairs.
fn plain(v: &Value) -> String {
    match v {
        Value::Null => "–".into(),
        Value::String(s) => s.clone(),
        Value::Array(a) if a.is_empty() => "none".into(),
        Value::Array(a) => a.iter().map(plain).collect::<Vec<_>>().join(", "),
        Value::Object(o) => o
            .iter()
            .map(|(k, v)| format!("{}: {}", k.replace('_', " "), plain(v)))
            .collect::<Vec<_>>()
            .join("; "),
        other => other.to_string(),
    }
}

/// A parameter for the tables: five significant digits.
fn sci(v: f64) -> String {
    format!("{v:.4e}")
}

fn html(summary: &Summary, images: &[BandImage], spectrum: Option<&Spectrum>) -> String {
    let mut h = String::new();
    let json = serde_json::to_value(summary).expect("summary serialises");
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>meshbands report: {}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        esc(&summary.store)
    );
    let _ = writeln!(
        h,
        "<h1>meshbands report</h1>\n<p>Bands of <code>{}</code>: {} vertices, {} levels.</p>",
        esc(&summary.store),
        summary.vertices,
        summary.levels
    );

    h.push_str("<h2>Provenance</h2>\n<table class=\"provenance\" id=\"provenance\">\n");
    if let Value::Object(fields) = &json {
        for (k, v) in fields.iter().filter(|(k, _)| k.as_str() != "bands") {
            let _ = writeln!(
                h,
                "<tr><th data-key=\"{}\">{}</th><td>{}</td></tr>",
                esc(k),
                esc(&k.replace('_', " ")),
                esc(&plain(v))
            );
        }
    }
    let _ = writeln!(
        h,
        "<tr><th>written by</th><td>meshbands {}</td></tr>\n</table>",
        env!("CARGO_PKG_VERSION")
    );

    parameters(&mut h, summary);

    if !images.is_empty() {
        h.push_str("<h2>Pictures</h2>\n");
        for im in images {
            let mut what = match im.sq {
                Some(sq) => format!("Sq {}", number(sq)),
                None => format!("RMS {}", number(im.rms)),
            };
            what += &format!("; colours ±{}", number(im.limit));
            if im.centre != 0.0 {
                what += &format!(" about {}", number(im.centre));
            }
            let _ = writeln!(
                h,
                "<figure class=\"band\" data-band=\"{0}\">\n<img src=\"{1}\" width=\"{2}\" height=\"{3}\" alt=\"band {0}: its height in colour on the form surface\">\n<figcaption><b>{0}</b> ({1}): {4}. Grey: edge vertices, within the band's end effects.</figcaption>\n</figure>",
                esc(&im.band),
                esc(&im.file),
                im.width,
                im.height,
                esc(&what)
            );
        }
    }

    if let Some(s) = spectrum {
        spectrum_section(&mut h, s);
    }
    let _ = writeln!(
        h,
        "<footer>meshbands {}; summary.json beside this page has every number at full precision.</footer>\n</body>\n</html>",
        env!("CARGO_PKG_VERSION")
    );
    h
}

/// The bands' areal parameters, as in `summary.json`.
fn parameters(h: &mut String, summary: &Summary) {
    let wl = summary.bands.iter().any(|b| b.wavelengths.is_some());
    let show = |v: f64| summary.provenance.show(v);
    h.push_str("<h2>Parameters</h2>\n<table id=\"parameters\">\n<tr><th>band</th><th>levels</th>");
    if wl {
        h.push_str("<th>wavelengths</th>");
    }
    h.push_str("<th>file</th><th>Sa</th><th>Sq</th><th>Sp</th><th>Sv</th><th>Sz</th><th>Ssk</th><th>Sku</th><th>edge vertices</th><th>left out</th><th>error bound</th></tr>\n");
    for b in &summary.bands {
        let _ = write!(
            h,
            "<tr data-band=\"{0}\"><td>{0}</td><td>{1}</td>",
            esc(&b.name),
            esc(&b.spec)
        );
        if wl {
            let text = match b.wavelengths.map(|w| (w.from, w.to)) {
                Some((0.0, Some(hi))) => format!("&lt; {}", show(hi)),
                Some((lo, Some(hi))) => format!("{} – {}", show(lo), show(hi)),
                Some((lo, None)) => format!("&gt; {}", show(lo)),
                None => "–".into(),
            };
            let _ = write!(h, "<td>{text}</td>");
        }
        let _ = write!(h, "<td><code>{}</code></td>", esc(&b.file));
        match &b.parameters {
            Some(p) => {
                for (key, v) in [
                    ("Sa", p.sa),
                    ("Sq", p.sq),
                    ("Sp", p.sp),
                    ("Sv", p.sv),
                    ("Sz", p.sz),
                ] {
                    let _ = write!(h, "<td data-key=\"{key}\">{}</td>", sci(v));
                }
                for (key, v) in [("Ssk", p.ssk), ("Sku", p.sku)] {
                    let _ = write!(h, "<td data-key=\"{key}\">{v:.4}</td>");
                }
            }
            None => {
                let what = if b.levels.is_empty() {
                    "(surface)"
                } else {
                    "(no vertex)"
                };
                let _ = write!(h, "<td colspan=\"7\">{what}</td>");
            }
        }
        let _ = writeln!(
            h,
            "<td data-key=\"edge_vertices\">{}</td><td>{}</td><td>{}</td></tr>",
            b.end_effects.edge_vertices,
            b.end_effects.excluded_vertices,
            sci(b.max_error_bound)
        );
    }
    let _ = writeln!(
        h,
        "</table>\n<p class=\"note\">Areal parameters (ISO 25178-2, area-weighted) of each band's height, in mesh units; edge vertices (closer to the rim than the band's end-effect distance) are {} them.</p>",
        match summary.end_effects {
            crate::bands::EndEffects::Exclude => "left out of",
            crate::bands::EndEffects::Include => "kept in",
        }
    );
    if let Some(chain) = &summary.filter_chain {
        let _ = writeln!(
            h,
            "<p class=\"note\" id=\"filter-chain\">The bands are the ISO 25178 filter chain's: {}.</p>",
            esc(chain)
        );
    }
}

fn spectrum_section(h: &mut String, s: &Spectrum) {
    let _ = writeln!(
        h,
        "<h2>Spectrum of levels</h2>\n<figure class=\"spectrum\">\n<img src=\"{SPECTRUM_PNG}\" alt=\"RMS of each level against its cut-off wavelength\">\n<figcaption>Each level's Sq (of its height, a band of that level alone) and the RMS of its whole detail, against the level's cut-off wavelength; the bands' spans shaded. Also in <code>levels.csv</code> and <code>levels.json</code>.</figcaption>\n</figure>"
    );
    let _ = writeln!(
        h,
        "<table id=\"levels\">\n<tr><th>level</th><th>cut-off, {}</th><th>RMS</th><th>Sa</th><th>Sq</th><th>Sp</th><th>Sv</th><th>Ssk</th><th>Sku</th><th>edge vertices</th></tr>",
        esc(s.unit())
    );
    for r in &s.levels {
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td>",
            r.level,
            sci(r.cutoff),
            sci(r.rms)
        );
        match &r.parameters {
            Some(p) => {
                let _ = write!(
                    h,
                    "<td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.4}</td><td>{:.4}</td>",
                    sci(p.sa),
                    sci(p.sq),
                    sci(p.sp),
                    sci(p.sv),
                    p.ssk,
                    p.sku
                );
            }
            None => h.push_str("<td colspan=\"6\">(no vertex)</td>"),
        }
        let _ = writeln!(h, "<td>{}</td></tr>", r.end_effects.edge_vertices);
    }
    h.push_str("</table>\n");
}
