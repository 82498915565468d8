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
    /// What is wrong, or why it is unchecked.
    pub detail: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ok,
    Damaged,
    Unchecked,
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
    let mut files = Vec::new();
    let mut push = |file: &str, r: Result<Status, StoreError>| {
        let (status, detail) = match r {
            Ok(Status::Unchecked) => (
                Status::Unchecked,
                Some("carries no checksum (written before stores were sealed)".into()),
            ),
            Ok(s) => (s, None),
            Err(e) => (Status::Damaged, Some(e.to_string())),
        };
        files.push(FileCheck {
            file: file.to_string(),
            status,
            detail,
        });
    };
    push("manifest.mb", Ok(Status::Ok));
    for (name, _) in crate::store::integrity::SEALED {
        match store.verify_file(name) {
            Ok(None) => {}
            Ok(Some(true)) => push(name, Ok(Status::Ok)),
            Ok(Some(false)) => push(name, Ok(Status::Unchecked)),
            Err(e) => push(name, Err(e)),
        }
    }
    if paths.decomposition().exists() {
        push(
            "levels/decomp.mb",
            store.decomposition().map(|_| Status::Ok),
        );
    }
    if paths.approx().exists() {
        let approx = store.approx().and_then(|a| {
            a.ok_or_else(|| StoreError::Corrupt {
                path: paths.approx(),
                msg: "byte 16: shape differs from the store".into(),
            })
        });
        let level = approx.as_ref().map_or(0, |a| a.level);
        push("levels/approx.mb", approx.map(|_| Status::Ok));
        if paths.form().exists() {
            let r = match crate::geometry::open_form_geometry(&store, level) {
                Some(_) => Ok(Status::Ok),
                None => Err(StoreError::Corrupt {
                    path: paths.form(),
                    msg: "not the form of the stored approximation, or damaged (a cache: decompose writes it again)".into(),
                }),
            };
            push("levels/form.mb", r);
        }
    }
    for level in paths.detail_levels() {
        let r = store.level_file(level).and_then(|lf| {
            let mut out = Vec::new();
            for f in 0..lf.shape.frame_count() {
                let (r0, r1) = lf.shape.frame_range(f);
                out.resize((r1 - r0) * lf.shape.width as usize, 0.0);
                lf.read_frame(f, &mut out)?;
            }
            Ok(Status::Ok)
        });
        push(&format!("levels/detail-{level:04}.mbl"), r);
    }
    Ok(Report {
        store: root.display().to_string(),
        files,
    })
}
