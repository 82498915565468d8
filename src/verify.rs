//! `verify`: the full scrub of a store, for archives: every checksum of
//! every file, every detail frame decoded, every file bound to the store.

use std::path::Path;

use serde::Serialize;

use crate::store::{Store, StoreError};

/// What the scrub found, file by file.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub store: String,
    pub files: Vec<FileCheck>,
}

#[derive(Debug, Clone, Serialize)]
pub struct FileCheck {
    /// Path inside the store.
    pub file: String,
    /// `ok`, `damaged`, or `unchecked` (a file that carries no checksum:
    /// written before stores were sealed).
    pub status: Status,
    /// What is wrong, why it is unchecked, or what the file is when its
    /// name does not say (a re-banded store's detail files).
    pub detail: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ok,
    Damaged,
    Unchecked,
}

/// The report's line for `file`: its check's result, and `note` (what the
/// file is, when its name does not say) for a file that passed.
fn line(file: &str, r: Result<Status, StoreError>, note: Option<String>) -> FileCheck {
    let (status, detail) = match r {
        Ok(Status::Unchecked) => (
            Status::Unchecked,
            Some("carries no checksum (written before stores were sealed)".into()),
        ),
        Ok(s) => (s, note),
        Err(e) => (Status::Damaged, Some(e.to_string())),
    };
    FileCheck {
        file: file.to_string(),
        status,
        detail,
    }
}

impl Report {
    pub fn damaged(&self) -> impl Iterator<Item = &FileCheck> {
        self.files.iter().filter(|f| f.status == Status::Damaged)
    }

    /// One line per file.
    pub fn text(&self) -> String {
        let mut o = String::new();
        for f in &self.files {
            let status = match f.status {
                Status::Ok => "ok",
                Status::Damaged => "DAMAGED",
                Status::Unchecked => "unchecked",
            };
            o.push_str(&format!("{status:<9} {}", f.file));
            if let Some(d) = &f.detail {
                o.push_str(&format!(": {d}"));
            }
            o.push('\n');
        }
        o
    }
}

/// Scrubs the store at `root`. A store that does not open (no manifest, a
/// damaged header) is an error; everything else is a line of the report.
pub fn verify(root: &Path) -> Result<Report, StoreError> {
    let store = Store::open(root)?;
    let paths = &store.paths;
    let mut files = vec![line("manifest.mb", Ok(Status::Ok), None)];
    for (name, _) in crate::store::integrity::SEALED {
        let r = match store.verify_file(name) {
            Ok(None) => continue,
            Ok(Some(true)) => Ok(Status::Ok),
            Ok(Some(false)) => Ok(Status::Unchecked),
            Err(e) => Err(e),
        };
        files.push(line(name, r, None));
    }
    let decomp = if paths.decomposition().exists() {
        let d = store.decomposition();
        let (r, d) = match d {
            Ok(d) => (Ok(Status::Ok), Some(d)),
            Err(e) => (Err(e), None),
        };
        files.push(line("levels/decomp.mb", r, None));
        d
    } else {
        None
    };
    if paths.approx().exists() {
        let approx = store.approx().and_then(|a| {
            a.ok_or_else(|| StoreError::Corrupt {
                path: paths.approx(),
                msg: "byte 16: shape differs from the store".into(),
            })
        });
        let label = approx.as_ref().map_or(0, |a| a.level);
        files.push(line("levels/approx.mb", approx.map(|_| Status::Ok), None));
        if paths.form().exists() {
            let r = match crate::geometry::open_form_geometry(&store, label) {
                Some(_) => Ok(Status::Ok),
                None => Err(StoreError::Corrupt {
                    path: paths.form(),
                    msg: "not the form of the stored approximation, or damaged (a cache: decompose writes it again)".into(),
                }),
            };
            files.push(line("levels/form.mb", r, None));
        }
    }
    for file in paths.detail_files() {
        let r = store.detail_file(file).and_then(|lf| {
            let mut out = Vec::new();
            for f in 0..lf.shape.frame_count() {
                let (r0, r1) = lf.shape.frame_range(f);
                out.resize((r1 - r0) * lf.shape.width as usize, 0.0);
                lf.read_frame(f, &mut out)?;
            }
            Ok(Status::Ok)
        });
        let note = match decomp
            .as_ref()
            .map_or(Some(file), |d| d.level_of_file(file))
        {
            Some(l) if l == file => None,
            Some(l) => Some(format!("level {l}")),
            // Not a level: written by a re-band that was interrupted before
            // it recorded the file, or replaced by one whose cleanup was.
            None => Some(
                "of no level (left by an interrupted re-band; the next decompose removes it)"
                    .into(),
            ),
        };
        files.push(line(&format!("levels/detail-{file:04}.mbl"), r, note));
    }
    Ok(Report {
        store: root.display().to_string(),
        files,
    })
}
