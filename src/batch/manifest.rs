//! A batch manifest: a plain table, one entry per line, read and checked
//! whole before any entry runs (every error names the manifest's line).
//!
//! ```text
//! # comments and blank lines are skipped
//! scheme = gaussian                  defaults (KEY = VALUE) before the header
//! name    input               units  cutoffs           bands
//! bunny   scans/bunny.ply     mm
//! land    scans/land.ply      m      25um,80um,0.25mm  roughness=..25um;form=0.25mm..
//! old     stores/part7.store
//! ```
//!
//! Columns are separated by tabs (TSV) or, in a `.csv` file or a header
//! without tabs, by commas (CSV, with `"` quoting). `input` is required: a
//! mesh file, or a store directory to band again; relative paths are from
//! the manifest's directory. `name` names the entry's directory under the
//! batch's root (default: the input's file stem). Every other column is a
//! setting ([`super::settings::KEYS`]); an empty cell takes the default.

use std::path::{Path, PathBuf};

use super::settings::{KEYS, Settings};
use crate::job::Source;

/// A manifest error: the file, the line (1-based; 0 for the file as a
/// whole) and why.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{}{}: {msg}", path.display(), if *line > 0 { format!(": line {line}") } else { String::new() })]
pub struct ManifestError {
    pub path: PathBuf,
    pub line: usize,
    pub msg: String,
}

/// One entry: a mesh to import, decompose and band, or a store to band.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Its line in the manifest.
    pub line: usize,
    /// Its directory's name under the batch root.
    pub name: String,
    /// The input, resolved against the manifest's directory.
    pub input: PathBuf,
    pub is_store: bool,
    /// Its own cells (not yet layered over the defaults).
    pub settings: Settings,
}

impl Entry {
    pub fn source(&self) -> Source {
        if self.is_store {
            Source::Store(self.input.clone())
        } else {
            Source::Mesh(self.input.clone())
        }
    }
}

/// A read manifest.
#[derive(Debug, Clone)]
pub struct Manifest {
    pub path: PathBuf,
    /// The defaults its top lines give.
    pub defaults: Settings,
    pub entries: Vec<Entry>,
}

/// Names an entry may not take: the batch root's own files.
pub const RESERVED: [&str; 6] = [
    "logs",
    "batch.json",
    "collect.csv",
    "collect.json",
    "collect.html",
    "thumbs",
];

/// Reads and checks `path`: the header, every line's cells, the inputs
/// (they must exist), and the names (no two alike, ignoring case).
pub fn read(path: &Path) -> Result<Manifest, ManifestError> {
    let err = |line: usize, msg: String| ManifestError {
        path: path.to_path_buf(),
        line,
        msg,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(0, e.to_string()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let csv_file = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let mut defaults = Settings::default();
    let mut header: Option<(Vec<String>, char)> = None;
    let mut entries: Vec<Entry> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let t = raw.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let Some((columns, sep)) = &header else {
            if let Some((k, v)) = t.split_once('=')
                && !k.contains(['\t', ','])
            {
                let key = k.trim();
                if key == "name" || key == "input" {
                    return Err(err(line, format!("`{key}` is a column, not a default")));
                }
                defaults.set(key, v).map_err(|m| err(line, m))?;
                continue;
            }
            let sep = if csv_file || !t.contains('\t') {
                ','
            } else {
                '\t'
            };
            let cells = split(t, sep).map_err(|m| err(line, m))?;
            let mut columns = Vec::new();
            for c in cells {
                let c = c.trim().to_lowercase();
                if c != "name" && c != "input" && !KEYS.contains(&c.as_str()) {
                    return Err(err(
                        line,
                        format!(
                            "unknown column `{c}`; the columns are name, input, {}",
                            KEYS.join(", ")
                        ),
                    ));
                }
                if columns.contains(&c) {
                    return Err(err(line, format!("column `{c}` appears twice")));
                }
                columns.push(c);
            }
            if !columns.iter().any(|c| c == "input") {
                return Err(err(line, "the header has no `input` column".into()));
            }
            header = Some((columns, sep));
            continue;
        };
        let cells = split(raw.trim_end_matches('\r'), *sep).map_err(|m| err(line, m))?;
        if cells.len() > columns.len() {
            return Err(err(
                line,
                format!(
                    "{} cells, but the header has {} columns",
                    cells.len(),
                    columns.len()
                ),
            ));
        }
        let mut settings = Settings::default();
        let (mut name, mut input) = (None, None);
        for (c, v) in columns.iter().zip(&cells) {
            let v = v.trim();
            match c.as_str() {
                "name" if !v.is_empty() => name = Some(v.to_string()),
                "input" if !v.is_empty() => input = Some(v.to_string()),
                "name" | "input" => {}
                key => settings.set(key, v).map_err(|m| err(line, m))?,
            }
        }
        let input = input.ok_or_else(|| err(line, "no input".into()))?;
        let resolved = base.join(&input);
        let meta = std::fs::metadata(&resolved).map_err(|e| {
            err(
                line,
                format!("input {}: {}", resolved.display(), io_reason(&e)),
            )
        })?;
        let is_store = meta.is_dir();
        if is_store
            && crate::store::not_a_store(&resolved)
                .ok()
                .flatten()
                .is_some()
        {
            return Err(err(
                line,
                format!(
                    "input {} is a directory but not a meshbands store",
                    resolved.display()
                ),
            ));
        }
        let name = match name {
            Some(n) => {
                check_name(&n).map_err(|m| err(line, m))?;
                n
            }
            None => derived_name(&resolved).map_err(|m| err(line, m))?,
        };
        if let Some(other) = entries.iter().find(|e| e.name.eq_ignore_ascii_case(&name)) {
            return Err(err(
                line,
                format!(
                    "entry name `{name}` is also line {}'s (names are directories under the batch root, compared ignoring case); give this line another name",
                    other.line
                ),
            ));
        }
        entries.push(Entry {
            line,
            name,
            input: resolved,
            is_store,
            settings,
        });
    }
    if header.is_none() {
        return Err(err(0, "no header line (e.g. `name<TAB>input`)".into()));
    }
    Ok(Manifest {
        path: path.to_path_buf(),
        defaults,
        entries,
    })
}

/// The reason of an I/O error without the code's noise.
fn io_reason(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::NotFound => "no such file".into(),
        _ => e.to_string(),
    }
}

/// Refuses a name that cannot be a directory of its own under the root.
fn check_name(n: &str) -> Result<(), String> {
    if n.starts_with('.')
        || !n
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
    {
        return Err(format!(
            "entry name `{n}`: names may use letters, digits, '_', '-' and '.' (not first)"
        ));
    }
    if RESERVED.iter().any(|r| r.eq_ignore_ascii_case(n)) {
        return Err(format!(
            "entry name `{n}` is the batch root's own ({})",
            RESERVED.join(", ")
        ));
    }
    Ok(())
}

/// An entry's name from its input: the file stem (a store's directory name
/// without `.store`), other characters as `_`.
fn derived_name(input: &Path) -> Result<String, String> {
    let stem = input
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = match stem.rsplit_once('.') {
        Some((s, _)) if !s.is_empty() => s.to_string(),
        _ => stem,
    };
    let name: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    let name = name.trim_start_matches('.').to_string();
    if name.is_empty() {
        return Err(format!("{}: give this entry a name", input.display()));
    }
    check_name(&name)?;
    Ok(name)
}

/// The cells of a line: split at `sep`; with `,`, `"` quotes a cell (`""`
/// is a quote inside one).
fn split(line: &str, sep: char) -> Result<Vec<String>, String> {
    if sep != ',' {
        return Ok(line.split(sep).map(String::from).collect());
    }
    let mut cells = Vec::new();
    let mut cell = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    let mut was_quoted = false;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                cell.push('"');
            }
            (true, '"') => quoted = false,
            (true, c) => cell.push(c),
            (false, '"') if cell.trim().is_empty() && !was_quoted => {
                cell.clear();
                quoted = true;
                was_quoted = true;
            }
            (false, ',') => {
                cells.push(std::mem::take(&mut cell));
                was_quoted = false;
            }
            (false, '"') => return Err("a quote inside an unquoted cell".into()),
            (false, c) => cell.push(c),
        }
    }
    if quoted {
        return Err("a quoted cell is not closed".into());
    }
    cells.push(cell);
    Ok(cells)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_cells_may_be_quoted() {
        assert_eq!(
            split(r#"a,"25um,80um", "say ""hi""",,x"#, ',').unwrap(),
            ["a", "25um,80um", "say \"hi\"", "", "x"]
        );
        assert!(split(r#"a,"b"#, ',').is_err());
        assert!(split(r#"a,b"c"#, ',').is_err());
        assert_eq!(split("a\tb,c\t", '\t').unwrap(), ["a", "b,c", ""]);
    }

    #[test]
    fn names_come_from_the_input_and_are_checked() {
        assert_eq!(
            derived_name(Path::new("/x/bun zipper.ply")).unwrap(),
            "bun_zipper"
        );
        assert_eq!(derived_name(Path::new("/x/part7.store")).unwrap(), "part7");
        assert!(check_name("logs").is_err() && check_name(".hidden").is_err());
        assert!(check_name("Thumbs").is_err() && check_name("collect.html").is_err());
        assert!(check_name("a/b").is_err() && check_name("scan-1.v2").is_ok());
    }
}
