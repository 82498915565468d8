//! Pictures: each band as a PNG (its height colour-mapped on the form
//! surface, shaded, edge vertices grey, with caption, colour bar and scale
//! bar), the line plots of the per-level spectrum and of the transmission,
//! and the report page that gathers them.
//!
//! A band picture is made in two streamed passes, in memory bounded by the
//! image: the form's triangles go through a z-buffer that keeps each
//! pixel's nearest triangle and weights ([`raster::Coverage`]); then the
//! band's levels are read frame by frame, as `bands` reads them, and each
//! frame's values reach the pixels whose corners are in it
//! ([`raster::FrameBuckets`]).

pub mod canvas;
pub mod colour;
pub mod figure;
pub(crate) mod page;
pub mod plot;
pub mod raster;
pub mod report;
pub mod view;

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::bands::edge::{EdgeRule, EndEffects, end_effect_limits};
use crate::bands::{BandSource, BandsError, Moments};
use crate::geometry;
use crate::progress::Progress;
use crate::store::StoreError;
use crate::vocab::{Field, LengthUnit, Scheme};
use canvas::Canvas;
use figure::{Decorations, EDGE_GREY, Layout};
use raster::{Camera, Coverage, FrameBuckets, PixelValues};
pub use view::View;

/// The default width of a band picture, pixels.
pub const DEFAULT_WIDTH: u32 = 1000;

/// The colour limits of a band picture: ± a multiple of its Sq (of its
/// RMS about the mean, for a band with the approximation), so one spike
/// does not wash the picture out; or ± a height in mesh units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ColourRange {
    Sq(f64),
    Absolute(f64),
}

impl Default for ColourRange {
    fn default() -> Self {
        ColourRange::Sq(3.0)
    }
}

impl ColourRange {
    /// `3sq` (± 3 Sq) or a height in mesh units (`0.005`).
    pub fn parse(s: &str) -> Result<ColourRange, String> {
        let bad = || {
            format!(
                "colour range `{s}`: expected a multiple of Sq (3sq) or a height in mesh units (0.005), positive"
            )
        };
        let (num, sq) = match s.strip_suffix("sq").or_else(|| s.strip_suffix("Sq")) {
            Some(k) => (k, true),
            None => (s, false),
        };
        let v: f64 = num.trim().parse().map_err(|_| bad())?;
        if !(v.is_finite() && v > 0.0) {
            return Err(bad());
        }
        Ok(if sq {
            ColourRange::Sq(v)
        } else {
            ColourRange::Absolute(v)
        })
    }
}

/// What a band picture holds besides its surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Style {
    /// Caption, colour bar and scale bar: a picture that explains itself.
    #[default]
    Figure,
    /// The surface alone, any width: a thumbnail whose page says what it
    /// shows.
    Bare,
}

#[derive(Debug, Clone)]
pub struct RenderConfig {
    /// `NAME=SPEC` arguments; empty means the default split.
    pub bands: Vec<String>,
    pub view: View,
    /// Picture width, pixels (a figure at least [`figure::MIN_WIDTH`]).
    pub width: u32,
    pub style: Style,
    pub colour_range: ColourRange,
    /// Whether edge vertices count in the Sq of the caption (as in `bands`).
    pub end_effects: EndEffects,
    pub threads: Option<usize>,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            bands: Vec::new(),
            view: View::Auto,
            width: DEFAULT_WIDTH,
            style: Style::Figure,
            colour_range: ColourRange::default(),
            end_effects: EndEffects::Exclude,
            threads: None,
        }
    }
}

/// One picture written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BandImage {
    pub band: String,
    /// The PNG's name in the output directory.
    pub file: String,
    pub width: u32,
    pub height: u32,
    /// The colour bar runs from `centre − limit` to `centre + limit`.
    pub limit: f64,
    pub centre: f64,
    /// The band's Sq, as `bands` computes it (bands with levels).
    pub sq: Option<f64>,
    /// RMS of the coloured value about `centre`.
    pub rms: f64,
    /// The unit vector from the surface to the viewer.
    pub view: [f64; 3],
}

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(transparent)]
    Bands(#[from] BandsError),
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Stopped at a safe point because [`Progress::interrupted`] said so.
    #[error("{}: interrupted before every picture was written", out.display())]
    Interrupted { out: PathBuf },
}

/// The length unit of a store, as pictures label it: the unit a gaussian
/// schedule was given in, else "mesh units".
pub fn length_unit(scheme: &Scheme) -> &'static str {
    match scheme {
        Scheme::Gaussian { units, .. } => unit_symbol(*units),
        Scheme::Relax { .. } => "mesh units",
    }
}

pub fn unit_symbol(u: LengthUnit) -> &'static str {
    match u {
        LengthUnit::Um => "µm",
        other => other.symbol(),
    }
}

/// Writes `OUT/NAME.png` for every band of the store at `root`.
pub fn render(
    root: &Path,
    out: &Path,
    cfg: &RenderConfig,
    progress: &dyn Progress,
) -> Result<Vec<BandImage>, RenderError> {
    let src = BandSource::open(root, &cfg.bands, out, progress)?;
    let store = &src.store;
    std::fs::create_dir_all(out).map_err(|e| StoreError::io(out, e))?;
    let removed = crate::stale::remove_stale(out, |name| name.ends_with(".png"));
    if !removed.is_empty() {
        progress.note(&format!(
            "removed {} of temporaries left by a killed run in {}",
            crate::stale::describe(&removed),
            out.display()
        ));
    }
    let stop = || -> Result<(), RenderError> {
        if progress.interrupted() {
            return Err(RenderError::Interrupted {
                out: out.to_path_buf(),
            });
        }
        Ok(())
    };
    stop()?;
    let limits = end_effect_limits(&src.bands, &src.decomp, store, src.have);
    let (form, rim) = crate::bands::geometry(store, &src.approx, &limits, out, progress)?;
    let edge = EdgeRule::new(&rim, limits, cfg.end_effects);
    stop()?;

    progress.stage("pictures: triangles");
    let surface = geometry::form_surface(store, src.approx.values());
    let form_g = form.data();
    let shape = view::FormShape {
        field: &store.manifest.field,
        surface,
        form: form_g,
        open: store.manifest.stats.boundary_edges > 0,
    };
    let basis = view::basis(cfg.view, &shape);
    let extent = extent(surface, basis);
    let aspect = (extent[3] - extent[2]) / (extent[1] - extent[0]);
    let layout = match cfg.style {
        Style::Figure => Layout::new(cfg.width, aspect),
        Style::Bare => Layout::bare(cfg.width, aspect),
    };
    let [_, _, pw, ph] = layout.panel;
    let margin = (pw.min(ph) / 40).max(2);
    let camera = Camera::fit(basis, extent, pw, ph, margin);
    let coverage = draw_triangles(store, surface, &camera);
    let shade = shading(&coverage, form_g, basis);
    let rim_px: Option<Vec<f32>> = rim.distances().map(|d| {
        (0..coverage.pixel_count())
            .map(|px| {
                coverage
                    .interpolate(px, |v| d[v as usize])
                    .map_or(f32::INFINITY, |x| x as f32)
            })
            .collect()
    });
    stop()?;

    progress.stage("pictures: levels");
    let values = read_values(&src, &coverage, form_g, &edge, basis[2], cfg, &stop)?;

    progress.stage("pictures: writing");
    let table = colour::diverging_table(1025);
    let unit = length_unit(&src.decomp.scheme);
    let residual = matches!(store.manifest.field, Field::Residual(_));
    let mut written = Vec::new();
    for (bi, b) in src.bands.iter().enumerate() {
        stop()?;
        let v = &values[bi];
        let sq = v.moments.params().map(|p| p.sq);
        // A band with the approximation is a surface: its colours are its
        // height about the mean (residual stores: over the reference).
        let centre = if b.approx && !residual { v.mean() } else { 0.0 };
        let rms = v.rms_about(centre);
        let spread = if b.approx { rms } else { sq.unwrap_or(rms) };
        let limit = match cfg.colour_range {
            ColourRange::Sq(k) => k * spread,
            ColourRange::Absolute(a) => a,
        };
        let limit = if limit.is_finite() && limit > 0.0 {
            limit
        } else {
            1.0
        };
        let mut canvas = Canvas::new(layout.width, layout.height);
        let [x0, y0, _, _] = layout.panel;
        let band_limit = edge.limits[bi];
        for y in 0..ph {
            for x in 0..pw {
                let px = (y * pw + x) as usize;
                if !coverage.covered(px) {
                    continue;
                }
                let is_edge = rim_px.as_ref().is_some_and(|r| (r[px] as f64) < band_limit);
                let s = ((v.pixels.get(px) - centre) / limit).clamp(-1.0, 1.0);
                let colour = table[((s + 1.0) * 0.5 * (table.len() - 1) as f64).round() as usize];
                // Greyed, not hidden: a band all within its end effects
                // still shows its pattern, faintly.
                let base = if is_edge {
                    [0, 1, 2].map(|c| {
                        (EDGE_WEIGHT * EDGE_GREY[c] as f32 + (1.0 - EDGE_WEIGHT) * colour[c] as f32)
                            .round() as u8
                    })
                } else {
                    colour
                };
                let k = shade[px];
                canvas.set(x0 + x, y0 + y, base.map(|c| (c as f32 * k).round() as u8));
            }
        }
        if cfg.style == Style::Figure {
            let caption = caption(&src, bi, sq, rms, limit, cfg.colour_range, unit);
            // Positions are lengths whatever the field, so every picture has a scale.
            let scale = Some((camera.scale, unit));
            let edges = v.edge_vertices;
            let edge_key = (edges > 0).then(|| format!("edge ({edges} vertices)"));
            figure::decorate(
                &mut canvas,
                &layout,
                &Decorations {
                    title: &b.name,
                    subtitle: &caption.0,
                    detail: &caption.1,
                    quantity: &caption.2,
                    unit: &caption.3,
                    limit,
                    scale,
                    view: &view::describe(basis[2]),
                    edge_key: edge_key.as_deref(),
                },
            );
        }
        let file = format!("{}.png", b.name);
        canvas.save(&out.join(&file))?;
        written.push(BandImage {
            band: b.name.clone(),
            file,
            width: layout.width,
            height: layout.height,
            limit,
            centre,
            sq,
            rms,
            view: basis[2],
        });
    }
    Ok(written)
}

/// `[min right, max right, min up, max up]` of the surface's vertices.
fn extent(surface: &[f64], [right, up, _]: [[f64; 3]; 3]) -> [f64; 4] {
    let mut e = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    for p in surface.chunks_exact(3) {
        let (r, u) = (
            right[0] * p[0] + right[1] * p[1] + right[2] * p[2],
            up[0] * p[0] + up[1] * p[1] + up[2] * p[2],
        );
        if r.is_finite() && u.is_finite() {
            e = [e[0].min(r), e[1].max(r), e[2].min(u), e[3].max(u)];
        }
    }
    if e[0] > e[1] {
        return [-1.0, 1.0, -1.0, 1.0];
    }
    e
}

/// The form's triangles (faces fan-triangulated, in face order) through
/// the z-buffer.
fn draw_triangles(store: &crate::store::Store, surface: &[f64], camera: &Camera) -> Coverage {
    let mut cov = Coverage::new(camera.width, camera.height);
    let i2s = store.input_to_store();
    let at = |s: u32| {
        let s = s as usize;
        camera.project([surface[3 * s], surface[3 * s + 1], surface[3 * s + 2]])
    };
    store.faces().for_each_triangle(|_, c| {
        let v = [i2s[c[0] as usize], i2s[c[1] as usize], i2s[c[2] as usize]];
        cov.triangle([at(v[0]), at(v[1]), at(v[2])], v);
    });
    cov
}

/// How much light each pixel gets: a light from over the viewer's left
/// shoulder, on either side of the surface, never darker than
/// [`AMBIENT`].
fn shading(coverage: &Coverage, form: &[f64], [right, up, toward]: [[f64; 3]; 3]) -> Vec<f32> {
    let l = crate::reference::linalg::unit([
        toward[0] + 0.5 * up[0] - 0.35 * right[0],
        toward[1] + 0.5 * up[1] - 0.35 * right[1],
        toward[2] + 0.5 * up[2] - 0.35 * right[2],
    ])
    .expect("non-zero");
    (0..coverage.pixel_count())
        .map(|px| {
            let lit = coverage.interpolate(px, |v| {
                let n = &form[4 * v as usize..4 * v as usize + 3];
                n[0] * l[0] + n[1] * l[1] + n[2] * l[2]
            });
            lit.map_or(1.0, |d| {
                (AMBIENT + (1.0 - AMBIENT) * d.abs().min(1.0)) as f32
            })
        })
        .collect()
}

/// The least light a lit pixel gets, so the colours stay readable.
const AMBIENT: f64 = 0.55;

/// How much of an edge pixel's colour is the edge grey.
const EDGE_WEIGHT: f32 = 0.75;

/// One band's values gathered for its picture.
struct BandValues {
    pixels: PixelValues,
    /// Of the band's height, as `bands` sums them (edge vertices left out
    /// unless `--end-effects include`).
    moments: Moments,
    /// Σ A, Σ A·v, Σ A·v² of the coloured value over all vertices.
    sums: [f64; 3],
    edge_vertices: u64,
}

impl BandValues {
    fn mean(&self) -> f64 {
        if self.sums[0] > 0.0 {
            self.sums[1] / self.sums[0]
        } else {
            0.0
        }
    }

    fn rms_about(&self, c: f64) -> f64 {
        if self.sums[0] <= 0.0 {
            return 0.0;
        }
        let [a, s1, s2] = self.sums;
        (s2 / a - 2.0 * c * s1 / a + c * c).max(0.0).sqrt()
    }
}

/// What one frame task found, per band.
struct FrameValues {
    moments: Vec<Moments>,
    sums: Vec<[f64; 3]>,
    edges: Vec<u64>,
    /// Per band, the value at each slot of the frame's bucket.
    slot_values: Vec<Vec<f32>>,
}

/// Reads every band's levels frame by frame (windows of frames in
/// parallel, merged in frame order) and interpolates the values into the
/// pixels.
fn read_values(
    src: &BandSource,
    coverage: &Coverage,
    form: &[f64],
    edge: &EdgeRule,
    toward: [f64; 3],
    cfg: &RenderConfig,
    stop: &dyn Fn() -> Result<(), RenderError>,
) -> Result<Vec<BandValues>, RenderError> {
    let store = &src.store;
    let n = store.vertex_count();
    let width = store.width();
    let frame_rows = src.frame_rows();
    let buckets = FrameBuckets::new(coverage, frame_rows, n);
    let (threads, pool) = crate::thread_pool(cfg.threads)
        .map_err(|e| StoreError::io(&store.paths.root, std::io::Error::other(e)))?;
    let which: Vec<usize> = (0..src.bands.len()).collect();
    let xyz = store.manifest.field == Field::Xyz;
    let approx = src.approx.values();
    let mut out: Vec<BandValues> = src
        .bands
        .iter()
        .map(|_| BandValues {
            pixels: PixelValues::new(coverage),
            moments: Moments::default(),
            sums: [0.0; 3],
            edge_vertices: 0,
        })
        .collect();
    let task = |f: usize| -> Result<FrameValues, StoreError> {
        let r0 = f * frame_rows;
        let r1 = (r0 + frame_rows).min(n);
        let m = r1 - r0;
        let sums = src.band_sums(&which, f, r0, r1)?;
        let mut fv = FrameValues {
            moments: vec![Moments::default(); which.len()],
            sums: vec![[0.0; 3]; which.len()],
            edges: vec![0; which.len()],
            slot_values: Vec::with_capacity(which.len()),
        };
        let mut shown = vec![0f32; m];
        for (bi, b) in src.bands.iter().enumerate() {
            let acc = &sums[bi * m * width..(bi + 1) * m * width];
            for r in 0..m {
                let i = r0 + r;
                let d = &acc[r * width..(r + 1) * width];
                let (nrm, area) = (&form[4 * i..4 * i + 3], form[4 * i + 3]);
                // The band's height as `bands` computes it.
                let height = crate::bands::height(d, nrm, xyz);
                let value = match (b.approx, xyz) {
                    (false, _) => height,
                    (true, true) => (0..3).map(|c| (approx[3 * i + c] + d[c]) * toward[c]).sum(),
                    (true, false) => approx[i] + d[0],
                };
                shown[r] = value as f32;
                let is_edge = edge.is_edge(bi, i);
                fv.edges[bi] += u64::from(is_edge);
                if area.is_finite() && value.is_finite() {
                    let s = &mut fv.sums[bi];
                    s[0] += area;
                    s[1] += area * value;
                    s[2] += area * value * value;
                }
                if !(b.levels.is_empty() || is_edge && edge.exclude) {
                    fv.moments[bi].add(height, area);
                }
            }
            let slots = buckets.slots(f);
            fv.slot_values.push(
                slots
                    .iter()
                    .map(|&s| {
                        let v = coverage.corners(s as usize / 3)[s as usize % 3] as usize;
                        shown[v - r0]
                    })
                    .collect(),
            );
        }
        Ok(fv)
    };
    let frames = buckets.frames();
    let window = 2 * threads.max(1);
    for lf in &src.levels {
        lf.prefetch(0..window);
    }
    for w0 in (0..frames).step_by(window) {
        stop()?;
        let w1 = (w0 + window).min(frames);
        for lf in &src.levels {
            lf.prefetch(w1..w1 + window);
        }
        let results: Vec<Result<FrameValues, StoreError>> =
            pool.install(|| (w0..w1).into_par_iter().map(task).collect());
        for (f, res) in (w0..w1).zip(results) {
            let fv = res?;
            for (bi, bv) in out.iter_mut().enumerate() {
                bv.moments.merge(&fv.moments[bi]);
                for k in 0..3 {
                    bv.sums[k] += fv.sums[bi][k];
                }
                bv.edge_vertices += fv.edges[bi];
                bv.pixels
                    .add(coverage, buckets.slots(f), &fv.slot_values[bi]);
            }
        }
    }
    Ok(out)
}

/// The caption's subtitle and detail lines, and the colour bar's quantity
/// and unit.
fn caption(
    src: &BandSource,
    bi: usize,
    sq: Option<f64>,
    rms: f64,
    limit: f64,
    range: ColourRange,
    unit: &str,
) -> (String, String, String, String) {
    use figure::number;
    let b = &src.bands[bi];
    let mut subtitle = if b.levels.is_empty() {
        "the approximation".to_string()
    } else {
        format!("levels {}", b.spec())
    };
    if let Some((lo, hi)) = src.schedule.as_ref().and_then(|s| s.passband(b)) {
        subtitle += &match (lo, hi.is_finite()) {
            (0.0, true) => format!(" · wavelengths below {} mm", number(hi)),
            (_, true) => format!(" · wavelengths {}–{} mm", number(lo), number(hi)),
            (_, false) => format!(" · wavelengths above {} mm", number(lo)),
        };
    }
    let field = &src.store.manifest.field;
    let (quantity, value_unit) = match field {
        Field::Scalar(name) => (name.clone(), "field units".to_string()),
        _ => ("height".to_string(), unit.to_string()),
    };
    let range_text = match range {
        ColourRange::Sq(k) if b.approx => {
            format!("colours ±{} ({} × RMS)", number(limit), number(k))
        }
        ColourRange::Sq(k) => format!("colours ±{} ({} Sq)", number(limit), number(k)),
        ColourRange::Absolute(_) => format!("colours ±{}", number(limit)),
    };
    let detail = if b.approx {
        let what = match field {
            Field::Residual(r) => format!("height over the fitted {}", r.kind),
            Field::Xyz => "height along the view about its mean".to_string(),
            Field::Scalar(name) => format!("{name} about its mean"),
        };
        let mut d = format!("{what}: RMS {} {value_unit} · {range_text}", number(rms));
        if let Some(sq) = sq {
            d += &format!(" · Sq of its levels {}", number(sq));
        }
        d
    } else {
        match sq {
            Some(sq) => format!("Sq {} {value_unit} · {range_text}", number(sq)),
            None => format!("no vertex outside the end effects · {range_text}"),
        }
    };
    (subtitle, detail, quantity, value_unit)
}
