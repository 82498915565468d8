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
use super::page::{self, esc, sci};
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

fn html(summary: &Summary, images: &[BandImage], spectrum: Option<&Spectrum>) -> String {
    let mut h = page::start(&format!("meshbands report: {}", esc(&summary.store)), "");
    let json = serde_json::to_value(summary).expect("summary serialises");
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
    functional(&mut h, summary);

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
    page::end(
        &mut h,
        "summary.json beside this page has every number at full precision.",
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
    let _ = writeln!(
        h,
        "<th>file</th>{}<th>edge vertices</th><th>left out</th><th>error bound</th></tr>",
        page::parameter_heads()
    );
    for b in &summary.bands {
        let _ = write!(
            h,
            "<tr data-band=\"{0}\"><td>{0}</td><td>{1}</td>",
            esc(&b.name),
            esc(&b.spec)
        );
        if wl {
            let text = page::wavelengths(b.wavelengths.map(|w| (w.from, w.to)), show);
            let _ = write!(h, "<td>{text}</td>");
        }
        let _ = write!(
            h,
            "<td><code>{}</code></td>",
            b.file.as_deref().map_or("–".into(), esc)
        );
        let what = if b.levels.is_empty() {
            "(surface)"
        } else {
            "(no vertex)"
        };
        let params = b
            .parameters
            .map(|p| [p.sa, p.sq, p.sp, p.sv, p.sz, p.ssk, p.sku]);
        page::parameter_cells(h, params, what);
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

/// The bands' hybrid and material ratio parameters, as in `summary.json`.
fn functional(h: &mut String, summary: &Summary) {
    let Some(first) = summary.bands.iter().find_map(|b| b.material_ratio) else {
        return;
    };
    let keys = [
        "Sdq", "Sdr", "Sk", "Spk", "Svk", "Smr1", "Smr2", "Smr", "Smc", "Sxp", "Vm", "Vv", "Vmp",
        "Vmc", "Vvc", "Vvv",
    ];
    h.push_str("<h2>Slopes and material ratio</h2>\n<table id=\"functional\">\n<tr><th>band</th>");
    for k in keys {
        let _ = write!(h, "<th>{k}</th>");
    }
    h.push_str("</tr>\n");
    for b in &summary.bands {
        let _ = write!(h, "<tr data-band=\"{0}\"><td>{0}</td>", esc(&b.name));
        let hybrid = b.hybrid.map(|p| [p.sdq, p.sdr]);
        let material = b.material_ratio.map(|m| {
            [
                m.sk, m.spk, m.svk, m.smr1, m.smr2, m.smr, m.smc, m.sxp, m.vm, m.vv, m.vmp, m.vmc,
                m.vvc, m.vvv,
            ]
        });
        let values: Vec<Option<f64>> = (0..2)
            .map(|i| hybrid.map(|v| v[i]))
            .chain((0..14).map(|i| material.map(|v| v[i])))
            .collect();
        if values.iter().all(Option::is_none) {
            let _ = write!(h, "<td colspan=\"{}\">–</td>", keys.len());
        }
        for (key, v) in keys.iter().zip(&values) {
            if let Some(v) = v {
                let _ = write!(h, "<td data-key=\"{key}\">{}</td>", sci(*v));
            } else if values.iter().any(Option::is_some) {
                h.push_str("<td>–</td>");
            }
        }
        h.push_str("</tr>\n");
    }
    let _ = writeln!(
        h,
        "</table>\n<p class=\"note\">ISO 25178-2 hybrid parameters (Sdq, no unit; Sdr, %) over the triangles whose corners all count in the band's parameters, and the material ratio curve's (Sk family as ISO 13565-2, ratios in %, volumes per unit area) in mesh units; Smr at c = {}, Smc, Vm and Vv at mr = {}%.</p>",
        esc(&summary.provenance.show(first.smr_c)),
        first.smc_mr
    );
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
