//! The band files of a run: one per band, one for all bands, or none
//! ([`Layout`]), PLY or VTP, double or float, and which column of which
//! file each value of a band's rows goes to.

use std::path::Path;

use super::{Band, BandsConfig};
use crate::export::{
    ExportError, Format, OutFile, PendingFaces, PlyOut, ValueType, create_vtp_deferred,
};
use crate::mesh::FaceView;

/// Whether each band gets a file of its own or all bands share one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Layout {
    /// `OUT/NAME.ply` (or `.vtp`) per band, with its own surface.
    #[default]
    PerBand,
    /// `OUT/bands.ply` (or `.vtp`): the form surface once, each band's
    /// value and edge flags as fields of it.
    OneFile,
    /// No band file: the parameters alone (`summary.json`, the table).
    NoFiles,
}

/// The file name (without extension) of [`Layout::OneFile`].
pub const ONE_FILE: &str = "bands";

/// Where one writer's rows go: the writers are the bands, in order, then,
/// for [`Layout::OneFile`], the surface (the rows of `x y z`); none for
/// [`Layout::NoFiles`].
#[derive(Debug)]
pub(super) struct Writer {
    /// Whose rows these are.
    pub rows: Rows,
    /// The file, an index into [`BandFiles::outs`].
    pub file: usize,
    /// `(value, column)`: value `value` of each row goes to that column.
    pub values: Vec<(usize, usize)>,
    /// The column of the edge flags, if the writer has them.
    pub flag: Option<usize>,
}

/// The rows a [`Writer`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Rows {
    /// Band `i`'s rows and edge flags.
    Band(usize),
    /// The form surface's points (`x y z`).
    Surface,
}

/// The created files, their faces still to write, and the writers.
pub(super) struct BandFiles {
    pub outs: Vec<OutFile>,
    pub pending: Vec<PendingFaces>,
    pub writers: Vec<Writer>,
    /// Each band's file name (in `OUT`), `None` where it has no file.
    pub names: Vec<Option<String>>,
}

/// Creates the band files in `out`: for band `i`, `props[i]` are the
/// values of its rows (ending in `quality`) and `comments[i]` its header
/// comments.
pub(super) fn create(
    out: &Path,
    o: &BandsConfig,
    bands: &[Band],
    props: &[Vec<String>],
    comments: &[Vec<String>],
    n: usize,
    faces: FaceView<'_>,
) -> Result<BandFiles, ExportError> {
    let real = o.precision.value_type();
    let ext = o.format.extension();
    let mut files = BandFiles {
        outs: Vec::new(),
        pending: Vec::new(),
        writers: Vec::new(),
        names: Vec::new(),
    };
    match o.layout {
        Layout::NoFiles => files.names = vec![None; bands.len()],
        Layout::PerBand => {
            for (bi, (b, p)) in bands.iter().zip(props).enumerate() {
                let mut typed: Vec<(&str, ValueType)> =
                    p.iter().map(|s| (s.as_str(), real)).collect();
                typed.push(("edge", ValueType::U8));
                let vectors: &[&str] = if p.windows(3).any(|w| w == ["dx", "dy", "dz"]) {
                    &["d"]
                } else {
                    &[]
                };
                let name = format!("{}.{ext}", b.name);
                let (file, faces) = create_file(
                    &out.join(&name),
                    o.format,
                    n,
                    &typed,
                    vectors,
                    faces,
                    &comments[bi],
                )?;
                files.outs.push(file);
                files.pending.push(faces);
                files.names.push(Some(name));
                files.writers.push(Writer {
                    rows: Rows::Band(bi),
                    file: bi,
                    values: (0..p.len()).map(|j| (j, j)).collect(),
                    flag: Some(p.len()),
                });
            }
        }
        Layout::OneFile => {
            let count = bands.len();
            let edges: Vec<String> = bands.iter().map(|b| format!("edge_{}", b.name)).collect();
            let mut typed: Vec<(&str, ValueType)> = vec![("x", real), ("y", real), ("z", real)];
            typed.extend(bands.iter().map(|b| (b.name.as_str(), real)));
            typed.push(("quality", real));
            typed.extend(edges.iter().map(|e| (e.as_str(), ValueType::U8)));
            // The bands' first lines, then their second lines, and so on,
            // each once: a line all bands share (the store's) comes once.
            let mut lines: Vec<String> = Vec::new();
            let longest = comments.iter().map(Vec::len).max().unwrap_or(0);
            for k in 0..longest {
                for l in comments.iter().filter_map(|c| c.get(k)) {
                    if !lines.contains(l) {
                        lines.push(l.clone());
                    }
                }
            }
            let name = format!("{ONE_FILE}.{ext}");
            let (file, faces) =
                create_file(&out.join(&name), o.format, n, &typed, &[], faces, &lines)?;
            files.outs.push(file);
            files.pending.push(faces);
            for (bi, p) in props.iter().enumerate() {
                // A band's value is the last of its row, `quality`; the
                // file's `quality` is the first band's.
                let value = p.len() - 1;
                let mut values = vec![(value, 3 + bi)];
                if bi == 0 {
                    values.push((value, 3 + count));
                }
                files.names.push(Some(name.clone()));
                files.writers.push(Writer {
                    rows: Rows::Band(bi),
                    file: 0,
                    values,
                    flag: Some(4 + count + bi),
                });
            }
            files.writers.push(Writer {
                rows: Rows::Surface,
                file: 0,
                values: vec![(0, 0), (1, 1), (2, 2)],
                flag: None,
            });
        }
    }
    Ok(files)
}

fn create_file(
    path: &Path,
    format: Format,
    n: usize,
    typed: &[(&str, ValueType)],
    vectors: &[&str],
    faces: FaceView<'_>,
    comments: &[String],
) -> Result<(OutFile, PendingFaces), ExportError> {
    match format {
        Format::Ply => PlyOut::create_typed_deferred(path, n, typed, faces, comments)
            .map(|(o, f)| (o.into_file(), f)),
        Format::Vtp => {
            create_vtp_deferred(path, n, typed, vectors, Some("quality"), faces, comments)
        }
    }
}
