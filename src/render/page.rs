//! The pieces of the HTML pages meshbands writes (a run's `report.html`,
//! a batch's `collect.html`): the style sheet, escaping, how numbers are
//! printed, the areal-parameter cells and the page's frame. Self-contained
//! by design: no script, no external font or style, printable to PDF.

use std::fmt::Write as _;

/// The style of every page: system fonts only, tables with tabular
/// figures, print rules that keep figures and tables whole.
pub(crate) const STYLE: &str = r#"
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
table.provenance td { white-space: normal; overflow-wrap: anywhere; }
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

/// The areal parameters of ISO 25178-2 that the tables show, in order:
/// the first five are heights (in the store's unit), the last two have
/// no unit.
pub(crate) const PARAMETERS: [&str; 7] = ["Sa", "Sq", "Sp", "Sv", "Sz", "Ssk", "Sku"];

/// Text for HTML: the characters markup gives meaning to, escaped.
pub(crate) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A parameter for the tables: five significant digits.
pub(crate) fn sci(v: f64) -> String {
    format!("{v:.4e}")
}

/// The page up to its body: `title` (escaped by the caller) and the
/// style sheet, followed by `extra_style`, the page's own rules.
pub(crate) fn start(title: &str, extra_style: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{title}</title>\n<style>{STYLE}{extra_style}</style>\n</head>\n<body>\n"
    )
}

/// The footer (the release, then `text`, escaped by the caller) and the
/// page's end.
pub(crate) fn end(h: &mut String, text: &str) {
    let _ = writeln!(
        h,
        "<footer>meshbands {}; {text}</footer>\n</body>\n</html>",
        env!("CARGO_PKG_VERSION")
    );
}

/// The header cells of [`PARAMETERS`].
pub(crate) fn parameter_heads() -> String {
    PARAMETERS.iter().map(|k| format!("<th>{k}</th>")).collect()
}

/// The cells of a band's parameters, in the order of [`PARAMETERS`], each
/// marked with its name (`data-key`); `None`: one cell saying `none` in
/// their place.
pub(crate) fn parameter_cells(h: &mut String, params: Option<[f64; 7]>, none: &str) {
    match params {
        Some(p) => {
            for (key, v) in PARAMETERS.iter().zip(p).take(5) {
                let _ = write!(h, "<td data-key=\"{key}\">{}</td>", sci(v));
            }
            for (key, v) in PARAMETERS.iter().zip(p).skip(5) {
                let _ = write!(h, "<td data-key=\"{key}\">{v:.4}</td>");
            }
        }
        None => {
            let _ = write!(h, "<td colspan=\"7\">{}</td>", esc(none));
        }
    }
}

/// The wavelengths a band passes, `(from, to)` (`to` `None`: every longer
/// one), each length as `show` writes it; a dash without them.
pub(crate) fn wavelengths(w: Option<(f64, Option<f64>)>, show: impl Fn(f64) -> String) -> String {
    match w {
        Some((0.0, Some(hi))) => format!("&lt; {}", show(hi)),
        Some((lo, Some(hi))) => format!("{} – {}", show(lo), show(hi)),
        Some((lo, None)) => format!("&gt; {}", show(lo)),
        None => "–".into(),
    }
}
