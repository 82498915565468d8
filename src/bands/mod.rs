//! `bands`: band specs, reconstruction of each band from only the levels it
//! selects, and the areal parameters of its height: area-weighted heights,
//! slopes over the triangles, and the material ratio curve.

pub mod edge;
pub mod hybrid;
pub mod iso;
pub mod material;
mod output;
pub mod params;
mod residual;
mod source;
pub mod spec;
pub mod spectrum;

use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;
use serde::Serialize;

pub use edge::{EdgeSummary, EndEffects};
pub use hybrid::{HybridParams, Slopes};
pub use iso::{BandFilter, Chain, Nesting};
pub use material::{Histogram, MaterialRatioParams, RatioSettings};
pub use output::{Layout, ONE_FILE};
pub use params::{ArealParams, Moments};
pub use spec::{
    Band, Schedule, SpecError, default_bands, default_bands_by_wavelength, parse_band,
    parse_band_with, parse_wavelength, resolve_bands, resolve_bands_adding,
};

use crate::export::{ExportError, Format, OutFile, Precision, ValueType};
use crate::geometry;
use crate::progress::Progress;
use crate::provenance::Provenance;
use crate::store::level::LevelFile;
use crate::store::work::ScratchValues;
use crate::store::{Store, StoreError, ValuesFile, write_atomic};
use crate::vocab::{Field, Length, LengthUnit};
use edge::{EdgeCounts, EdgeRule};
pub use source::BandSource;
pub(crate) use source::{geometry, height};

#[derive(Debug, thiserror::Error)]
pub enum BandsError {
    #[error(transparent)]
    Spec(#[from] SpecError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Export(#[from] ExportError),
    #[error(transparent)]
    X3p(#[from] crate::export::X3pError),
    #[error("{}: store is not decomposed yet (no levels/approx.mb); run `meshbands decompose {}` first", path.display(), path.display())]
    NotDecomposed { path: PathBuf },
    /// Stopped at a safe point because [`Progress::interrupted`] said so;
    /// no band file of this run was renamed into `out`.
    #[error("{}: interrupted before any band was written", out.display())]
    Interrupted { out: PathBuf },
    /// Wavelength limits that are not cut-offs of the store, which could
    /// not be added to its schedule.
    #[error(
        "band `{arg}`: {limits} mm cannot be added to this store's cut-offs ({listed} mm): {source}"
    )]
    CannotAdd {
        arg: String,
        limits: String,
        listed: String,
        source: Box<crate::relax::DecomposeError>,
    },
    /// A parameter setting out of its range (`--smc-mr`).
    #[error("{0}")]
    Setting(String),
}

#[derive(Debug, Clone, Default)]
pub struct BandsConfig {
    /// `NAME=SPEC` arguments; empty means the default split.
    pub bands: Vec<String>,
    /// Worker threads, at most [`crate::max_threads`]; `None` uses every core.
    pub threads: Option<usize>,
    /// Whether vertices within a band's end effects count in its parameters.
    pub end_effects: EndEffects,
    /// The command line recorded in `summary.json` and the band files;
    /// `None`: this process's arguments.
    pub command_line: Option<Vec<String>>,
    /// The band files' format.
    pub format: Format,
    /// The band files' real-valued properties: double (exact) or float.
    pub precision: Precision,
    /// A file per band, or one for all bands.
    pub layout: Layout,
    /// Also write each band as `NAME.x3p` on the store's grid (a store
    /// imported from X3P with a reference), from its PLY: a layout with a
    /// PLY per band.
    pub x3p: bool,
    /// The height c of Smr(c), on the bands' height scale (`None`: 0, the
    /// reference).
    pub smr_c: Option<Length>,
    /// The material ratio of Smc(mr), Vm and Vv, per cent (`None`:
    /// [`material::DEFAULT_MR_PERCENT`]).
    pub smc_mr: Option<f64>,
    /// The ISO chain's nesting indices asked for (`--lambda-s`, `-c`,
    /// `-f`): the bands are then the chain's (none may be given).
    pub nesting: Nesting,
}

/// The `format` of the `summary.json` this release writes (FORMAT.md).
pub const SUMMARY_FORMAT: &str = "meshbands-summary/2";

/// Below this share of a band's area in its parameters, `bands` warns
/// that they describe a small remainder of the surface.
pub const SMALL_REMAINDER: f64 = 0.5;

/// What `bands` wrote, as also written to `summary.json` (FORMAT.md).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// [`SUMMARY_FORMAT`]: what a reader of this document should expect.
    pub format: &'static str,
    /// What made these outputs, and from what.
    pub provenance: Provenance,
    pub store: String,
    /// What one mesh unit is: every length and area below is in it.
    pub units: Option<LengthUnit>,
    pub levels: u32,
    pub field: String,
    pub vertices: u64,
    pub bands: Vec<BandSummary>,
    pub unused_levels: Vec<u32>,
    pub end_effects: EndEffects,
    /// What a reader of the numbers should know (parameters from a small
    /// part of the surface, say); also printed.
    pub warnings: Vec<String>,
    /// The ISO filter chain the bands are, in a line (`S-filter λs =
    /// 2.5 um, L-filter λc = 0.8 mm, ...`); `None` for bands given by spec
    /// or the paper's split.
    pub filter_chain: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct BandSummary {
    pub name: String,
    /// The band as asked for: its `NAME=SPEC` argument, or `default`.
    pub asked: String,
    /// Its levels, as a spec (`1-2`, `3-30+approx`).
    pub spec: String,
    pub levels: Vec<u32>,
    pub approx: bool,
    /// Its file in the output directory; `None` when no band file is
    /// written ([`Layout::NoFiles`]).
    pub file: Option<String>,
    /// What the parameters describe: the band's `height` (detail-only
    /// bands), or the height of its detail part over the form (bands with
    /// `approx`); `None` for the approximation alone.
    pub height_of: Option<String>,
    /// The area the parameters are taken over (edge vertices' areas left
    /// out when end effects are excluded), units².
    pub area: f64,
    /// The whole band's area, units².
    pub total_area: f64,
    pub parameters: Option<ArealParams>,
    /// Sdq and Sdr over the triangles whose corners are all in the
    /// parameters; `None` where `parameters` is, or without such a triangle.
    pub hybrid: Option<HybridParams>,
    /// The material ratio curve's parameters; `None` where `parameters` is.
    pub material_ratio: Option<MaterialRatioParams>,
    /// Guaranteed bound on the absolute error of each component of the band
    /// against lossless details: the sum of its levels' quantisation
    /// errors (0 for lossless stores).
    pub max_error_bound: f64,
    /// The wavelengths the band passes, in `units`, on a store with a
    /// cut-off schedule.
    pub wavelengths: Option<Passband>,
    pub end_effects: EdgeSummary,
    /// What the band is in the ISO chain, for its bands.
    pub filter: Option<BandFilter>,
}

/// The wavelengths a band passes: from `from` (0: the shortest) to `to`
/// (`None`: every longer wavelength, with the form).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Passband {
    pub from: f64,
    pub to: Option<f64>,
}

/// Per-band output of one frame, in store order.
struct FrameOut {
    rows: Vec<f64>,
    /// The heights of each band with levels, the frame's rows each.
    heights: Vec<f64>,
    moments: Vec<Moments>,
    /// Per band, the heights in its parameters.
    histograms: Vec<Histogram>,
    /// Per band, the frame's `edge` flags.
    edges: Vec<u8>,
    counts: Vec<EdgeCounts>,
}

/// The band files' vertex tables while the frame tasks fill them, in
/// parallel: store row r goes to input row `order[r]`. The order is checked
/// to be a permutation, each frame's rows may be written once per writer
/// (a band, or the one file's surface), and no column is any other
/// writer's, so no two tasks write the same bytes; the tables borrow the
/// files, so nothing else touches them meanwhile.
struct RowTables<'o> {
    writers: Vec<WriterPtrs>,
    order: &'o [u32],
    frame_rows: usize,
    /// Per writer and frame: whether its rows were handed out.
    written: Vec<AtomicBool>,
    _outs: PhantomData<&'o mut [OutFile]>,
}

/// A column as a pointer: vertex v's value is at `base + v * stride`.
#[derive(Debug, Clone, Copy)]
struct Place {
    base: *mut u8,
    stride: usize,
    ty: ValueType,
}

struct WriterPtrs {
    /// `(value, place)` per value of a row that is written.
    values: Vec<(usize, Place)>,
    flag: Option<Place>,
    /// Set when the values written are a row's first ones, in order, as
    /// consecutive `double`s (the PLY default): the place of the first and
    /// their count, one copy per row.
    dense: Option<(Place, usize)>,
}

// SAFETY: the pointers are into the maps of the files that the tables
// borrow mutably for their whole life, and are written only by `write`,
// which writes each (writer, frame) once, at the input rows of that
// frame's store rows (distinct rows of a permutation), into the writer's
// own columns (distinct bytes).
#[allow(unsafe_code)]
unsafe impl Sync for RowTables<'_> {}

impl<'o> RowTables<'o> {
    /// Refuses an order (`order.mb`, at `path`) that is not a permutation
    /// of the rows (order.mb is checked for size only on open).
    fn new(
        outs: &'o mut [OutFile],
        writers: &[output::Writer],
        order: &'o [u32],
        frame_rows: usize,
        path: &Path,
    ) -> Result<RowTables<'o>, StoreError> {
        check_permutation(order, path)?;
        let n = order.len();
        let frames = n.div_ceil(frame_rows.max(1));
        let mut taken = std::collections::HashSet::new();
        let tables: Vec<(*mut u8, usize, Vec<crate::export::Column>)> = outs
            .iter_mut()
            .map(|o| {
                let columns = o.columns().to_vec();
                let t = o.table_mut();
                (t.as_mut_ptr(), t.len(), columns)
            })
            .collect();
        let place = |file: usize, column: usize| -> Place {
            let (base, len, columns) = &tables[file];
            let c = columns[column];
            if n > 0 {
                let end = (n - 1)
                    .checked_mul(c.stride)
                    .and_then(|o| o.checked_add(c.at + c.ty.bytes()));
                assert!(
                    end.is_some_and(|e| e <= *len),
                    "column {column} of file {file} in its table"
                );
            }
            Place {
                base: base.wrapping_add(c.at),
                stride: c.stride,
                ty: c.ty,
            }
        };
        let writers: Vec<WriterPtrs> = writers
            .iter()
            .map(|w| {
                let mut claim = |column: usize| {
                    assert!(
                        taken.insert((w.file, column)),
                        "column {column} has one writer"
                    );
                    place(w.file, column)
                };
                let values: Vec<(usize, Place)> =
                    w.values.iter().map(|&(v, c)| (v, claim(c))).collect();
                let flag = w.flag.map(&mut claim);
                let dense = values
                    .first()
                    .map(|f| (f.1, values.len()))
                    .filter(|(f, _)| {
                        values.iter().enumerate().all(|(j, &(v, p))| {
                            v == j
                                && p.ty == ValueType::F64
                                && p.stride == f.stride
                                && p.base == f.base.wrapping_add(8 * j)
                        })
                    });
                WriterPtrs {
                    values,
                    flag,
                    dense,
                }
            })
            .collect();
        let written = (0..writers.len() * frames)
            .map(|_| AtomicBool::new(false))
            .collect();
        Ok(RowTables {
            writers,
            order,
            frame_rows: frame_rows.max(1),
            written,
            _outs: PhantomData,
        })
    }

    /// Writes writer `wi`'s rows (of `p` f64) and edge flags (one per row,
    /// or none for a writer without) for the store rows of frame `frame`.
    fn write(&self, wi: usize, frame: usize, rows: &[f64], p: usize, flags: &[u8]) {
        let w = &self.writers[wi];
        assert!(w.values.iter().all(|v| v.0 < p), "values of a row of {p}");
        let frames = self.written.len() / self.writers.len();
        assert!(frame < frames, "frame {frame} of {frames}");
        let first = !self.written[wi * frames + frame].swap(true, Ordering::AcqRel);
        assert!(first, "writer {wi}, frame {frame} written twice");
        let r0 = frame * self.frame_rows;
        let r1 = (r0 + self.frame_rows).min(self.order.len());
        let inputs = &self.order[r0..r1];
        assert_eq!(rows.len(), inputs.len() * p, "a frame's rows");
        assert!(
            w.flag.is_none() || flags.len() == inputs.len(),
            "a flag per row"
        );
        for (k, (&x, row)) in inputs.iter().zip(rows.chunks_exact(p)).enumerate() {
            let x = x as usize;
            assert!(x < self.order.len(), "input row {x} in the table");
            // SAFETY: every place's column holds a value of each of the
            // order's rows (checked in `new`), and x is one of them;
            // input row x belongs to store row r of this frame alone (the
            // order is a permutation), whose rows are written once per
            // writer (the flag above), and the writer's columns are its
            // own, so no other thread writes these bytes. The target is
            // little-endian (export::ply), so the values' bytes are the
            // file's.
            #[allow(unsafe_code)]
            unsafe {
                if let Some((d, count)) = w.dense {
                    let dst = d.base.add(x * d.stride);
                    std::ptr::copy_nonoverlapping(row.as_ptr().cast::<u8>(), dst, 8 * count);
                } else {
                    for &(v, place) in &w.values {
                        let dst = place.base.add(x * place.stride);
                        match place.ty {
                            ValueType::F64 => {
                                let b = row[v].to_le_bytes();
                                std::ptr::copy_nonoverlapping(b.as_ptr(), dst, 8);
                            }
                            ValueType::F32 => {
                                let b = (row[v] as f32).to_le_bytes();
                                std::ptr::copy_nonoverlapping(b.as_ptr(), dst, 4);
                            }
                            ValueType::U8 => *dst = row[v] as u8,
                        }
                    }
                }
                if let Some(f) = w.flag {
                    *f.base.add(x * f.stride) = flags[k];
                }
            }
        }
    }
}

/// Refuses an order that is not a permutation of the rows: the bands'
/// rows are written in parallel at these positions.
fn check_permutation(s2i: &[u32], path: &Path) -> Result<(), StoreError> {
    let n = s2i.len();
    let mut seen = vec![0u64; n.div_ceil(64)];
    for (s, &x) in s2i.iter().enumerate() {
        let x = x as usize;
        let taken = x < n && seen[x / 64] & (1 << (x % 64)) != 0;
        if x >= n || taken {
            return Err(StoreError::Corrupt {
                path: path.to_path_buf(),
                msg: format!(
                    "store vertex {s}: input vertex {x} {}",
                    if taken {
                        "is taken twice"
                    } else {
                        "is out of range"
                    }
                ),
            });
        }
        seen[x / 64] |= 1 << (x % 64);
    }
    Ok(())
}

/// Reconstructs every band and writes `OUT/NAME.ply` and `OUT/summary.json`.
/// On a `gaussian` store the bands are the ISO chain's when none are given
/// (or its nesting indices are); wavelength limits that are not cut-offs of
/// it are added to its schedule first (a re-band: `relax::add_cutoffs`).
pub fn bands(
    root: &Path,
    out: &Path,
    cfg: &BandsConfig,
    progress: &dyn Progress,
) -> Result<Summary, BandsError> {
    // Before a cut-off is added to the store.
    if let Some(mr) = cfg.smc_mr {
        material::check_mr_percent(mr).map_err(BandsError::Setting)?;
    }
    let (chain, args) = {
        let (store, approx, decomp, have) = source::open_decomposed(root)?;
        let chain = iso::of_store(
            &store,
            &decomp,
            have,
            &cfg.bands,
            &cfg.nesting,
            out,
            progress,
        )?;
        let args = chain
            .as_ref()
            .map_or_else(|| cfg.bands.clone(), Chain::args);
        if let Some(s) = Schedule::of(&decomp.scheme, have).as_ref() {
            let missing = spec::missing_cutoffs(&args, s);
            if !missing.is_empty() {
                // Every band must make sense with them before the work.
                spec::resolve_bands_adding(&args, have, Some(s))?;
                drop((approx, store));
                add_cutoffs(root, out, &args, cfg.threads, s, &missing, progress)?;
            }
        }
        (chain, args)
    };
    bands_of_store(root, out, cfg, &args, chain.as_ref(), progress)
}

/// [`bands`] of the band arguments `args` (the chain's, if `chain`), once
/// the store's schedule has their limits.
fn bands_of_store(
    root: &Path,
    out: &Path,
    cfg: &BandsConfig,
    args: &[String],
    chain: Option<&Chain>,
    progress: &dyn Progress,
) -> Result<Summary, BandsError> {
    let BandSource {
        store,
        approx,
        decomp,
        have,
        schedule,
        bands,
        unused,
        needed,
        levels,
    } = BandSource::open(root, args, out, progress)?;
    let paths = &store.paths;
    let n = store.vertex_count();
    let width = store.width();
    let grid = match cfg.x3p {
        true => Some(crate::export::x3p::band_grid(&store)?),
        false => None,
    };
    std::fs::create_dir_all(out).map_err(|e| StoreError::io(out, e))?;
    remove_leftovers(root, out, progress);

    let (threads, pool) = crate::thread_pool(cfg.threads)
        .map_err(|e| StoreError::io(out, std::io::Error::other(e)))?;

    let stop = || -> Result<(), BandsError> {
        if progress.interrupted() {
            return Err(BandsError::Interrupted {
                out: out.to_path_buf(),
            });
        }
        Ok(())
    };
    stop()?;
    let limits = edge::end_effect_limits(&bands, &decomp, &store, have);
    let (form, rim) = source::geometry(&store, &approx, &limits, out, progress)?;
    let edge = EdgeRule::new(&rim, limits, cfg.end_effects);
    let command_line = cfg
        .command_line
        .clone()
        .unwrap_or_else(|| std::env::args().collect());
    let provenance = Provenance::of(&store, &decomp, have, command_line);
    let units = provenance.units;
    let ratio = RatioSettings {
        c: cfg
            .smr_c
            .as_ref()
            .map_or(0.0, |c| c.in_units(units.unwrap_or_default())),
        mr: material::check_mr_percent(cfg.smc_mr.unwrap_or(material::DEFAULT_MR_PERCENT))
            .map_err(BandsError::Setting)?
            / 100.0,
    };
    let asked: Vec<String> = match chain {
        Some(c) => vec![c.asked.clone().unwrap_or_else(|| "default".into()); bands.len()],
        None if args.is_empty() => vec!["default".to_string(); bands.len()],
        None => args.to_vec(),
    };
    let filters: Vec<Option<BandFilter>> = bands
        .iter()
        .map(|b| chain.and_then(|c| c.filter_of(&b.name, units)))
        .collect();
    let passbands: Vec<Option<Passband>> = bands
        .iter()
        .map(|b| {
            let (lo, hi) = schedule.as_ref()?.passband(b)?;
            let unit = units.unwrap_or_default().millimetres();
            Some(Passband {
                from: lo / unit,
                to: hi.is_finite().then_some(hi / unit),
            })
        })
        .collect();

    let xyz = store.manifest.field == Field::Xyz;
    let reference = store.reference();
    let field_name = match &store.manifest.field {
        Field::Xyz => "xyz".to_string(),
        Field::Scalar(s) => s.clone(),
        Field::Residual(_) => "height".to_string(),
    };
    // Every band's rows end in `quality`, its signed value (band_frame),
    // unless the field has that name already.
    let props_of = |b: &Band| -> Vec<String> {
        let mut p: Vec<String> = vec!["x".into(), "y".into(), "z".into()];
        match (reference.is_some(), xyz, b.approx) {
            (true, ..) => p = residual::props(b.approx),
            (false, true, false) => p.extend(["dx", "dy", "dz", "height"].map(String::from)),
            (false, true, true) => {}
            (false, false, _) => p.push(field_name.clone()),
        }
        if p.last().is_none_or(|l| l != "quality") {
            p.push("quality".into());
        }
        p
    };
    let props: Vec<Vec<String>> = bands.iter().map(props_of).collect();
    // The files are created now; their faces (13 bytes per triangle in a
    // PLY, the same in every band's file) are written on a thread of their
    // own while the bands compute, instead of serially before them.
    stop()?;
    progress.stage("outputs");
    let mut band_comments = Vec::with_capacity(bands.len());
    for (bi, b) in bands.iter().enumerate() {
        let surface = filters[bi].as_ref().map(|f| f.surface);
        let mut comments = vec![band_comment(
            b,
            &asked[bi],
            surface,
            passbands[bi],
            &provenance,
        )];
        comments.extend(provenance.comment_lines());
        if let Some(c) = chain {
            comments.push(format!("filter {}", c.describe(true)));
        }
        band_comments.push(comments);
    }
    let output::BandFiles {
        mut outs,
        pending,
        writers,
        names: file_names,
    } = output::create(out, cfg, &bands, &props, &band_comments, n, store.faces())?;
    // Where each band's rows begin in a frame's rows, per row of the frame.
    let row_starts: Vec<usize> = props
        .iter()
        .scan(0, |at, p| {
            let start = *at;
            *at += p.len();
            Some(start)
        })
        .collect();

    stop()?;
    progress.measured("bands", n as u64, "vertices");
    let frame_rows = levels
        .first()
        .map_or(crate::relax::FRAME_ROWS, |l| l.shape.frame_rows) as usize;
    let frames = n.div_ceil(frame_rows);
    let window = 2 * threads.max(1);
    let origin = store.manifest.origin;
    let positions = store.positions();
    let approx_v = approx.values();
    let s2i = store.store_to_input();
    let form_g = form.data();
    let tables = RowTables::new(&mut outs, &writers, s2i, frame_rows, &paths.order())?;
    let mut totals = vec![Moments::default(); bands.len()];
    let mut edge_totals = vec![EdgeCounts::default(); bands.len()];
    let mut histograms = vec![Histogram::default(); bands.len()];
    // The bands with parameters, and the heights the slopes need, which a
    // triangle takes from any frame: a mapped scratch file in OUT, unlinked
    // at once, 8 bytes per vertex and band (the band files hold 33 to 65).
    let sloped: Vec<usize> = (0..bands.len())
        .filter(|&bi| !bands[bi].levels.is_empty())
        .collect();
    let mut heights_map = match sloped.is_empty() {
        true => None,
        false => Some(ScratchValues::create(
            &out.join(format!(".band-heights.tmp-{}", std::process::id())),
            sloped.len() * n,
        )?),
    };
    let mut slopes = vec![Slopes::default(); sloped.len()];
    for lf in &levels {
        lf.prefetch(0..window);
    }
    let faces = store.faces();
    let (computed, faces_written) = std::thread::scope(|sc| {
        let faces_writer = sc.spawn(|| crate::export::write_pending_faces(&pending, faces));
        let computed = (|| -> Result<(), BandsError> {
            let mut height_slots = frame_slots(
                heights_map.as_mut().map(|m| m.values_mut()),
                n,
                frame_rows,
                frames,
            );
            for w0 in (0..frames).step_by(window) {
                stop()?;
                let w1 = (w0 + window).min(frames);
                // The next window's frames are read from disk while this one computes.
                for lf in &levels {
                    lf.prefetch(w1..w1 + window);
                }
                let slots: Vec<Vec<&mut [f64]>> = height_slots.drain(..w1 - w0).collect();
                let results: Vec<Result<FrameOut, StoreError>> = pool.install(|| {
                    slots
                        .into_par_iter()
                        .zip(w0..w1)
                        .map(|(mut slots, f)| {
                            let r0 = f * frame_rows;
                            let r1 = (r0 + frame_rows).min(n);
                            let fo = band_frame(
                                &bands, &needed, &levels, &props, r0, r1, width, xyz, origin,
                                positions, approx_v, form_g, reference, &edge,
                            )?;
                            // Each task writes its own rows (in parallel, faulting
                            // in the output pages on every thread): on the main
                            // thread this was a serial quarter of a 4M bands run.
                            let m = r1 - r0;
                            for (wi, w) in writers.iter().enumerate() {
                                match w.rows {
                                    output::Rows::Band(bi) => {
                                        let (at, p) = (m * row_starts[bi], props[bi].len());
                                        let rows = &fo.rows[at..at + m * p];
                                        let flags = &fo.edges[bi * m..(bi + 1) * m];
                                        tables.write(wi, f, rows, p, flags);
                                    }
                                    output::Rows::Surface => {
                                        let rows = form_points(
                                            r0..r1,
                                            xyz,
                                            origin,
                                            positions,
                                            approx_v,
                                            reference,
                                        );
                                        tables.write(wi, f, &rows, 3, &[]);
                                    }
                                }
                            }
                            for (slot, h) in slots.iter_mut().zip(fo.heights.chunks(r1 - r0)) {
                                slot.copy_from_slice(h);
                            }
                            Ok(FrameOut {
                                rows: Vec::new(),
                                heights: Vec::new(),
                                ..fo
                            })
                        })
                        .collect()
                });
                let done = results.into_iter().collect::<Result<Vec<FrameOut>, _>>()?;
                for (f, fo) in (w0..w1).zip(&done) {
                    for bi in 0..bands.len() {
                        totals[bi].merge(&fo.moments[bi]);
                        edge_totals[bi].merge(&fo.counts[bi]);
                    }
                    progress
                        .advance(((f + 1) * frame_rows).min(n) as u64 - (f * frame_rows) as u64);
                }
                // Each bucket's areas add frame after frame, whatever the window.
                for (bi, h) in histograms.iter_mut().enumerate() {
                    h.merge_in_order(&done.iter().map(|o| &o.histograms[bi]).collect::<Vec<_>>());
                }
            }
            drop(height_slots);
            let Some(heights) = heights_map.as_ref() else {
                return Ok(());
            };
            stop()?;
            progress.stage("slopes");
            let source = hybrid::TriangleSource {
                faces,
                input_to_store: store.input_to_store(),
                surface: geometry::form_surface(&store, approx_v),
                heights: heights.values().chunks(n.max(1)).collect(),
                counts: |k: usize, s: usize| !(edge.exclude && edge.is_edge(sloped[k], s)),
            };
            let chunks = source.chunks();
            for c0 in (0..chunks).step_by(SLOPE_CHUNKS_PER_STOP) {
                stop()?;
                let c1 = (c0 + SLOPE_CHUNKS_PER_STOP).min(chunks);
                pool.install(|| source.add_chunks(c0..c1, &mut slopes));
            }
            Ok(())
        })();
        (computed, faces_writer.join().expect("face writer panicked"))
    });
    computed?;
    faces_written?;
    drop(tables);
    drop(form);
    drop(heights_map);
    // The last point to stop at: past it every band is renamed into place.
    stop()?;
    for o in outs {
        o.finish()?;
    }

    let mut summary = Summary {
        format: SUMMARY_FORMAT,
        provenance,
        units,
        warnings: chain.map_or_else(Vec::new, |c| c.warnings.clone()),
        filter_chain: chain.map(|c| c.describe(false)),
        store: root.to_string_lossy().into_owned(),
        levels: have,
        field: field_name,
        vertices: n as u64,
        bands: Vec::new(),
        unused_levels: unused,
        end_effects: cfg.end_effects,
    };
    for (bi, (b, m)) in bands.iter().zip(&totals).enumerate() {
        let height_of = match (b.levels.is_empty(), b.approx) {
            (true, _) => None,
            (false, false) => Some(if xyz || reference.is_some() {
                "height".into()
            } else {
                b.name.clone()
            }),
            (false, true) => Some("detail part over the form".into()),
        };
        let max_error_bound = b
            .levels
            .iter()
            .map(|l| {
                let i = needed.binary_search(l).expect("every band level is opened");
                levels[i].shape.codec.max_error()
            })
            // An empty f64 sum is -0.0; the bound of no levels is plainly 0.
            .fold(0.0, |a, e| a + e);
        let parameters = height_of.as_ref().and_then(|_| m.params());
        let (hybrid, material_ratio) = match (parameters, sloped.binary_search(&bi)) {
            (Some(p), Ok(k)) => (
                slopes[k].params(),
                histograms[bi].curve(-p.sv, p.sp).map(|c| c.params(ratio)),
            ),
            _ => (None, None),
        };
        let total_area = m.area + edge_totals[bi].excluded_area;
        if parameters.is_some() && m.area < SMALL_REMAINDER * total_area {
            summary.warnings.push(format!(
                "band {}: its parameters describe {:.1}% of its area; the other {:.1}% is within {} of the rim (end effects of its longest wavelength){}",
                b.name,
                100.0 * m.area / total_area,
                100.0 * (1.0 - m.area / total_area),
                summary.provenance.show(edge.limits[bi]),
                match cfg.end_effects {
                    EndEffects::Exclude => "; a band of shorter wavelengths keeps more",
                    EndEffects::Include => "",
                }
            ));
        }
        summary.bands.push(BandSummary {
            max_error_bound,
            asked: asked[bi].clone(),
            wavelengths: passbands[bi],
            total_area,
            name: b.name.clone(),
            spec: b.spec(),
            levels: b.levels.clone(),
            approx: b.approx,
            file: file_names[bi].clone(),
            parameters,
            hybrid,
            material_ratio,
            height_of,
            area: m.area,
            end_effects: EdgeSummary {
                distance: edge.limits[bi],
                edge_vertices: edge_totals[bi].edge,
                excluded_vertices: edge_totals[bi].excluded,
                excluded_area: edge_totals[bi].excluded_area,
            },
            filter: filters[bi].clone(),
        });
    }
    let json = serde_json::to_vec_pretty(&summary).expect("summary serialises");
    write_atomic(&out.join("summary.json"), &json)?;
    if let Some(grid) = &grid {
        let names: Vec<&str> = bands.iter().map(|b| b.name.as_str()).collect();
        crate::export::x3p::write_bands(grid, out, &names)?;
    }
    Ok(summary)
}

/// The first header comment of a band's file: the band as asked for (and
/// the surface of the ISO chain it is), its levels and the wavelengths they
/// pass.
fn band_comment(
    b: &Band,
    asked: &str,
    surface: Option<&str>,
    passband: Option<Passband>,
    p: &Provenance,
) -> String {
    let mut c = match (surface, asked) {
        (Some(s), asked) => format!("band {} ({s}, {asked}; levels {}", b.name, b.spec()),
        (None, "default") => format!("band {} (default; levels {}", b.name, b.spec()),
        (None, asked) => format!("band {asked} (levels {}", b.spec()),
    };
    if let Some(w) = passband {
        c += &match (w.from, w.to) {
            (0.0, Some(hi)) => format!("; wavelengths below {}", p.show(hi)),
            (lo, Some(hi)) => format!("; wavelengths {} to {}", p.show(lo), p.show(hi)),
            (lo, None) => format!("; wavelengths above {}, with the form", p.show(lo)),
        };
    }
    c + ")"
}

/// Adds the limits `missing` (mm) that the band arguments `args` name to
/// the store's schedule `schedule`, saying why first (`out`: the bands'
/// output directory, which an interruption names).
fn add_cutoffs(
    root: &Path,
    out: &Path,
    args: &[String],
    threads: Option<usize>,
    schedule: &Schedule,
    missing: &[f64],
    progress: &dyn Progress,
) -> Result<(), BandsError> {
    let (limits, listed) = (mm_list(missing), mm_list(&schedule.cutoffs_mm));
    let naming = adding_bands(args, schedule);
    progress.note(&format!(
        "{}: adding cut-off{} {limits} mm to the schedule ({listed} mm), for band{} {}",
        root.display(),
        if missing.len() == 1 { "" } else { "s" },
        if naming.len() == 1 { "" } else { "s" },
        naming.join(" ")
    ));
    use crate::relax::DecomposeError;
    match crate::relax::add_cutoffs(root, missing, threads, progress) {
        Ok(_) => Ok(()),
        Err(DecomposeError::Interrupted { .. } | DecomposeError::RebandInterrupted { .. }) => {
            Err(BandsError::Interrupted {
                out: out.to_path_buf(),
            })
        }
        Err(source) => Err(cannot_add(args, schedule, missing, source)),
    }
}

/// Cut-offs in millimetres, as the messages list them.
fn mm_list(v: &[f64]) -> String {
    v.iter()
        .map(|c| format!("{c}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The band arguments of `specs` that name a limit `schedule` lacks.
fn adding_bands<'s>(specs: &'s [String], schedule: &Schedule) -> Vec<&'s str> {
    specs
        .iter()
        .filter(|a| !spec::missing_cutoffs(std::slice::from_ref(a), schedule).is_empty())
        .map(String::as_str)
        .collect()
}

/// The error of limits `missing` that the store of `schedule` refused.
fn cannot_add(
    specs: &[String],
    schedule: &Schedule,
    missing: &[f64],
    source: crate::relax::DecomposeError,
) -> BandsError {
    BandsError::CannotAdd {
        arg: adding_bands(specs, schedule).join(" "),
        limits: mm_list(missing),
        listed: mm_list(&schedule.cutoffs_mm),
        source: Box::new(source),
    }
}

/// What [`check`] checks a store for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reading {
    /// [`bands`]: the bands with the cut-offs they add to the store's
    /// schedule; with `x3p`, the grid the X3Ps go on.
    Bands { x3p: bool },
    /// The spectrum of levels ([`spectrum::spectrum`]), whose bands are
    /// only spans: the store's schedule as it is.
    Spectrum,
}

/// The checks that [`bands`] (or the spectrum, as `reading` says) makes of
/// the store at `root` before its work, without doing the work: the store
/// opens decomposed; the bands `specs` resolve against its levels and
/// schedule, and a cut-off they add is one the store accepts; with an
/// X3P, the store has its grid. With no `specs` on a gaussian store, the
/// bands are the ISO chain's of `nesting`, found as [`bands`] finds them
/// (the rim distance that the default λf needs is cached in the store, as
/// [`bands`] would cache it). Writes nothing else.
pub fn check(
    root: &Path,
    specs: &[String],
    nesting: &Nesting,
    reading: Reading,
) -> Result<(), BandsError> {
    let (store, _, decomp, have) = source::open_decomposed(root)?;
    let schedule = Schedule::of(&decomp.scheme, have);
    let chain = match reading {
        Reading::Bands { .. } => iso::of_store(
            &store,
            &decomp,
            have,
            specs,
            nesting,
            root,
            &crate::progress::Silent,
        )?,
        Reading::Spectrum => None,
    };
    let args = chain.as_ref().map_or_else(|| specs.to_vec(), Chain::args);
    match (&schedule, reading) {
        (Some(s), Reading::Bands { .. }) if !spec::missing_cutoffs(&args, s).is_empty() => {
            let missing = spec::missing_cutoffs(&args, s);
            spec::resolve_bands_adding(&args, have, Some(s))?;
            crate::relax::check_add_cutoffs(root, &missing)
                .map_err(|e| cannot_add(&args, s, &missing, e))?;
        }
        _ => {
            resolve_bands(&args, have, schedule.as_ref())?;
        }
    }
    if let Reading::Bands { x3p: true } = reading {
        crate::export::x3p::band_grid(&store)?;
    }
    Ok(())
}

/// Removes what a killed `bands` left: its temporaries in `out` (band
/// PLYs, `summary.json`, form and rim scratch) and a rim cache being
/// written into the store, unless their process still runs
/// ([`crate::stale`]).
fn remove_leftovers(root: &Path, out: &Path, progress: &dyn Progress) {
    let in_out = |name: &str| {
        name.ends_with(".ply")
            || name.ends_with(".vtp")
            || name.ends_with(".x3p")
            || name.starts_with("rim-")
            || ["summary.json", "form-geometry", "band-heights"].contains(&name)
    };
    let mut removed = crate::stale::remove_stale(out, in_out);
    removed.extend(crate::stale::remove_stale(root, |name| name == "rim.mb"));
    if !removed.is_empty() {
        progress.note(&format!(
            "removed {} of temporaries left by a killed bands in {}",
            crate::stale::describe(&removed),
            out.display()
        ));
    }
}

/// Computes one frame of every band: output rows (the PLY vertex rows of
/// each band, concatenated band after band) and partial moments.
#[allow(clippy::too_many_arguments)]
fn band_frame(
    bands: &[Band],
    needed: &[u32],
    levels: &[LevelFile],
    props: &[Vec<String>],
    r0: usize,
    r1: usize,
    width: usize,
    xyz: bool,
    origin: [f64; 3],
    positions: &[f64],
    approx: &[f64],
    form: &[f64],
    reference: Option<(&[f64], &[f64])>,
    edge: &EdgeRule,
) -> Result<FrameOut, StoreError> {
    let m = r1 - r0;
    let mut acc = vec![0.0; bands.len() * m * width];
    let mut buf = vec![0.0; m * width];
    // Levels ascending, each added to every band that selects it: a fixed
    // summation order, whatever the threads.
    for (li, &level) in needed.iter().enumerate() {
        let frame = r0 / levels[li].shape.frame_rows as usize;
        levels[li].read_frame(frame, &mut buf)?;
        for (bi, b) in bands.iter().enumerate() {
            if b.levels.contains(&level) {
                let a = &mut acc[bi * m * width..(bi + 1) * m * width];
                a.iter_mut().zip(&buf).for_each(|(x, d)| *x += d);
            }
        }
    }
    let total_rows: usize = props.iter().map(|p| p.len() * m).sum();
    let mut rows = Vec::with_capacity(total_rows);
    let mut moments = vec![Moments::default(); bands.len()];
    let mut edges = Vec::with_capacity(bands.len() * m);
    let mut counts = vec![EdgeCounts::default(); bands.len()];
    let mut heights = Vec::new();
    let mut histograms = Vec::with_capacity(bands.len());
    for (bi, b) in bands.iter().enumerate() {
        let a = &acc[bi * m * width..(bi + 1) * m * width];
        let mut counted: Vec<(f64, f64)> = Vec::new();
        for r in 0..m {
            let i = r0 + r;
            let row_start = rows.len();
            let d = &a[r * width..(r + 1) * width];
            let (nrm, area) = (&form[4 * i..4 * i + 3], form[4 * i + 3]);
            let height = source::height(d, nrm, xyz);
            if xyz {
                let base = &approx[i * 3..i * 3 + 3];
                if b.approx {
                    rows.extend((0..3).map(|c| base[c] + d[c] + origin[c]));
                } else {
                    rows.extend((0..3).map(|c| base[c] + origin[c]));
                    rows.extend_from_slice(d);
                    rows.push(height);
                }
            } else if let Some((foot, normal)) = reference {
                let at = [&foot[3 * i..3 * i + 3], &normal[3 * i..3 * i + 3]];
                residual::push_row(&mut rows, b.approx, at, approx[i], d[0], origin);
            } else {
                rows.extend((0..3).map(|c| positions[i * 3 + c] + origin[c]));
                rows.push(if b.approx { approx[i] + d[0] } else { d[0] });
            }
            // `quality`: the height along the form's normal of the band's
            // detail part for positions, else the band's value just written.
            let quality = if xyz {
                height
            } else {
                *rows.last().expect("a row has values")
            };
            if rows.len() - row_start < props[bi].len() {
                rows.push(quality);
            }
            debug_assert_eq!(rows.len() - row_start, props[bi].len());
            let is_edge = edge.is_edge(bi, i);
            edges.push(u8::from(is_edge));
            counts[bi].edge += u64::from(is_edge);
            if b.levels.is_empty() {
                continue;
            }
            heights.push(height);
            if is_edge && edge.exclude {
                counts[bi].excluded += 1;
                counts[bi].excluded_area += area;
            } else {
                moments[bi].add(height, area);
                counted.push((height, area));
            }
        }
        histograms.push(Histogram::of(counted));
    }
    Ok(FrameOut {
        rows,
        heights,
        moments,
        histograms,
        edges,
        counts,
    })
}

/// Chunks of the slopes' pass between two checks for an interruption
/// (4M faces).
const SLOPE_CHUNKS_PER_STOP: usize = 64;

/// Each frame's rows of every band's heights in `values` (bands × `n`, store
/// order), frame by frame, so the frame tasks each write their own; no
/// slots without `values`.
fn frame_slots(
    values: Option<&mut [f64]>,
    n: usize,
    frame_rows: usize,
    frames: usize,
) -> Vec<Vec<&mut [f64]>> {
    let mut slots: Vec<Vec<&mut [f64]>> = (0..frames).map(|_| Vec::new()).collect();
    for band in values.into_iter().flat_map(|v| v.chunks_mut(n.max(1))) {
        for (f, part) in band.chunks_mut(frame_rows.max(1)).enumerate() {
            slots[f].push(part);
        }
    }
    slots
}

/// The form surface's points at store rows `rows`, three values each: the
/// positions of every detail-only band's rows.
fn form_points(
    rows: std::ops::Range<usize>,
    xyz: bool,
    origin: [f64; 3],
    positions: &[f64],
    approx: &[f64],
    reference: Option<(&[f64], &[f64])>,
) -> Vec<f64> {
    let mut points = Vec::with_capacity(3 * rows.len());
    for i in rows {
        if xyz {
            points.extend((0..3).map(|c| approx[i * 3 + c] + origin[c]));
        } else if let Some((foot, normal)) = reference {
            let at = [&foot[3 * i..3 * i + 3], &normal[3 * i..3 * i + 3]];
            points.extend(residual::form_point(at, approx[i], origin));
        } else {
            points.extend((0..3).map(|c| positions[i * 3 + c] + origin[c]));
        }
    }
    points
}

/// The form's normals and areas: `levels/form.mb` written by decompose, or,
/// if it is missing or stale, computed into a scratch map in the output
/// directory (unlinked at once, so nothing is left behind).
pub(crate) enum FormGeometry {
    Stored(ValuesFile),
    Scratch(ScratchValues),
}

impl FormGeometry {
    pub(crate) fn build(
        store: &Store,
        approx: &ValuesFile,
        out: &Path,
    ) -> Result<FormGeometry, StoreError> {
        if let Some(f) = geometry::open_form_geometry(store, approx.level) {
            return Ok(FormGeometry::Stored(f));
        }
        let mut scratch = crate::store::form::form_scratch(out, store.vertex_count())?;
        let surface = geometry::form_surface(store, approx.values());
        geometry::vertex_normals_and_areas(store, surface, scratch.values_mut());
        Ok(FormGeometry::Scratch(scratch))
    }

    /// Rows of (nx, ny, nz, area), store order.
    pub(crate) fn data(&self) -> &[f64] {
        match self {
            FormGeometry::Stored(f) => f.values(),
            FormGeometry::Scratch(s) => s.values(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bands' rows are written in parallel at the order's positions, so
    /// an order that is not a permutation is refused, naming the file and
    /// the vertex.
    #[test]
    fn an_order_that_is_not_a_permutation_is_refused() {
        let path = Path::new("store/order.mb");
        let n = 1000u32;
        let mut order: Vec<u32> = (0..n).rev().collect();
        assert!(check_permutation(&order, path).is_ok());
        order[700] = order[3];
        let e = check_permutation(&order, path).unwrap_err().to_string();
        assert!(
            e.contains("order.mb") && e.contains("store vertex 700"),
            "{e}"
        );
        assert!(e.contains("taken twice"), "{e}");
        order[700] = n;
        let e = check_permutation(&order, path).unwrap_err().to_string();
        assert!(
            e.contains("store vertex 700") && e.contains("out of range"),
            "{e}"
        );
    }
}
