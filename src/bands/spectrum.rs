//! The per-level spectrum of a store: each detail level's RMS and areal
//! parameters (as `bands` computes a band's, the level alone as the band)
//! beside its cut-off wavelength (the schedule's for gaussian, measured
//! for relax as `info --measure` does), read frame by frame without
//! writing any PLY; and its table, CSV and JSON.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use super::BandsError;
use super::edge::{EdgeCounts, EdgeRule, EdgeSummary, EndEffects};
use super::params::{ArealParams, Moments};
use super::source::{BandSource, geometry, height, open_levels};
use crate::cutoff;
use crate::progress::Progress;
use crate::store::{StoreError, write_atomic};
use crate::vocab::{Field, LengthUnit, Scheme};

#[derive(Debug, Clone, Default)]
pub struct SpectrumConfig {
    /// The bands whose limits the plot shows (`NAME=SPEC`; empty: the
    /// default split).
    pub bands: Vec<String>,
    pub threads: Option<usize>,
    pub end_effects: EndEffects,
}

/// Where the levels' cut-offs come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CutoffSource {
    /// The gaussian schedule's.
    Schedule,
    /// Measured by `transmission` on a regular grid of the store's mean
    /// edge length.
    Measured,
    /// The relax estimate of `cutoff::level_cutoff` (when measuring failed).
    Estimate,
}

/// The spectrum, as written to `levels.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Spectrum {
    pub store: String,
    pub field: String,
    pub scheme: String,
    /// What one mesh unit is, when the store says (gaussian stores).
    pub length_unit: Option<LengthUnit>,
    pub cutoffs_from: CutoffSource,
    pub end_effects: EndEffects,
    pub levels: Vec<LevelRow>,
    pub bands: Vec<BandSpan>,
}

#[derive(Debug, Clone, Serialize)]
pub struct LevelRow {
    pub level: u32,
    /// The 50% cut-off wavelength of M_0 → M_level, mesh units.
    pub cutoff: f64,
    /// Area-weighted RMS of the whole detail over every vertex: of the
    /// detail vector's length for positions (normal and tangential parts),
    /// of the value for a scalar.
    pub rms: f64,
    /// The level's areal parameters, of its `height` as a band of this
    /// level alone (edge vertices left out unless `--end-effects include`).
    pub parameters: Option<ArealParams>,
    pub area: f64,
    pub end_effects: EdgeSummary,
}

/// A band's place on the wavelength axis.
#[derive(Debug, Clone, Serialize)]
pub struct BandSpan {
    pub name: String,
    pub spec: String,
    /// Per run of consecutive levels: from the cut-off below its first
    /// level (0 for level 1) to its last level's cut-off, mesh units;
    /// `null`: beyond the last level (the band has the approximation).
    pub spans: Vec<(f64, Option<f64>)>,
}

/// Computes the spectrum of the store at `root`; `scratch`: where form and
/// rim scratch files may go (they are unlinked at once).
pub fn spectrum(
    root: &Path,
    scratch: &Path,
    cfg: &SpectrumConfig,
    progress: &dyn Progress,
) -> Result<Spectrum, BandsError> {
    let src = BandSource::open(root, &cfg.bands, scratch, progress)?;
    let store = &src.store;
    let have = src.have;
    let all: Vec<u32> = (1..=have).collect();
    let levels = open_levels(store, &src.decomp, &all)?;
    std::fs::create_dir_all(scratch).map_err(|e| StoreError::io(scratch, e))?;
    let stop = || -> Result<(), BandsError> {
        if progress.interrupted() {
            return Err(BandsError::Interrupted {
                out: scratch.to_path_buf(),
            });
        }
        Ok(())
    };
    progress.stage("cut-offs");
    let (cutoffs, cutoffs_from) = level_cutoffs(&src);
    stop()?;
    let stats = &store.manifest.stats;
    let limits: Vec<f64> = all
        .iter()
        .map(|&l| cutoff::end_effect_distance(&src.decomp, stats, l))
        .collect();
    let (form, rim) = geometry(store, &src.approx, &limits, scratch, progress)?;
    let edge = EdgeRule::new(&rim, limits, cfg.end_effects);
    stop()?;

    progress.stage("levels");
    let (threads, pool) = crate::thread_pool(cfg.threads)
        .map_err(|e| StoreError::io(root, std::io::Error::other(e)))?;
    let n = store.vertex_count();
    let width = store.width();
    let xyz = store.manifest.field == Field::Xyz;
    let form_g = form.data();
    let frame_rows = levels
        .first()
        .map_or(crate::relax::FRAME_ROWS, |l| l.shape.frame_rows) as usize;
    let frames = n.div_ceil(frame_rows);
    let nl = levels.len();
    let mut moments = vec![Moments::default(); nl];
    let mut whole = vec![[0.0f64; 2]; nl];
    let mut counts = vec![EdgeCounts::default(); nl];
    type FrameSums = (Vec<Moments>, Vec<[f64; 2]>, Vec<EdgeCounts>);
    let task = |f: usize| -> Result<FrameSums, StoreError> {
        let r0 = f * frame_rows;
        let r1 = (r0 + frame_rows).min(n);
        let mut buf = vec![0.0; (r1 - r0) * width];
        let mut out = (
            vec![Moments::default(); nl],
            vec![[0.0; 2]; nl],
            vec![EdgeCounts::default(); nl],
        );
        for (li, lf) in levels.iter().enumerate() {
            lf.read_frame(f, &mut buf)?;
            for (r, d) in buf.chunks_exact(width).enumerate() {
                let i = r0 + r;
                let (nrm, area) = (&form_g[4 * i..4 * i + 3], form_g[4 * i + 3]);
                let height = height(d, nrm, xyz);
                let len2: f64 = d.iter().map(|x| x * x).sum();
                out.1[li][0] += area;
                out.1[li][1] += area * len2;
                let is_edge = edge.is_edge(li, i);
                out.2[li].edge += u64::from(is_edge);
                if is_edge && edge.exclude {
                    out.2[li].excluded += 1;
                    out.2[li].excluded_area += area;
                } else {
                    out.0[li].add(height, area);
                }
            }
        }
        Ok(out)
    };
    let window = 2 * threads.max(1);
    for lf in &levels {
        lf.prefetch(0..window);
    }
    for w0 in (0..frames).step_by(window) {
        stop()?;
        let w1 = (w0 + window).min(frames);
        for lf in &levels {
            lf.prefetch(w1..w1 + window);
        }
        let results: Vec<Result<FrameSums, StoreError>> =
            pool.install(|| (w0..w1).into_par_iter().map(task).collect());
        for res in results {
            let (m, w, c) = res?;
            for li in 0..nl {
                moments[li].merge(&m[li]);
                whole[li][0] += w[li][0];
                whole[li][1] += w[li][1];
                counts[li].merge(&c[li]);
            }
        }
    }
    let rows = (0..nl)
        .map(|li| LevelRow {
            level: all[li],
            cutoff: cutoffs[li],
            rms: if whole[li][0] > 0.0 {
                (whole[li][1] / whole[li][0]).sqrt()
            } else {
                0.0
            },
            parameters: moments[li].params(),
            area: moments[li].area,
            end_effects: EdgeSummary {
                distance: edge.limits[li],
                edge_vertices: counts[li].edge,
                excluded_vertices: counts[li].excluded,
                excluded_area: counts[li].excluded_area,
            },
        })
        .collect();
    let bands = src
        .bands
        .iter()
        .map(|b| BandSpan {
            name: b.name.clone(),
            spec: b.spec(),
            spans: spans(&b.levels, b.approx, &cutoffs),
        })
        .collect();
    Ok(Spectrum {
        store: root.to_string_lossy().into_owned(),
        field: match &store.manifest.field {
            Field::Xyz => "xyz".into(),
            Field::Scalar(s) => s.clone(),
            Field::Residual(_) => "height".into(),
        },
        scheme: src.decomp.scheme.to_string(),
        length_unit: match &src.decomp.scheme {
            Scheme::Gaussian { units, .. } => Some(*units),
            Scheme::Relax { .. } => None,
        },
        cutoffs_from,
        end_effects: cfg.end_effects,
        levels: rows,
        bands,
    })
}

/// Each level's cut-off, mesh units: the schedule's, or measured.
fn level_cutoffs(src: &BandSource) -> (Vec<f64>, CutoffSource) {
    let stats = &src.store.manifest.stats;
    match &src.decomp.scheme {
        Scheme::Gaussian { cutoffs, .. } => (
            cutoffs.iter().take(src.have as usize).copied().collect(),
            CutoffSource::Schedule,
        ),
        scheme => {
            match crate::transmission::measured_level_cutoffs(
                scheme,
                stats.mean_edge_length,
                src.have,
                src.store.manifest.vertex_areas(),
            ) {
                Ok(c) => (c, CutoffSource::Measured),
                Err(_) => (
                    (1..=src.have)
                        .map(|l| cutoff::level_cutoff(&src.decomp, stats, l))
                        .collect(),
                    CutoffSource::Estimate,
                ),
            }
        }
    }
}

/// The wavelength spans of a band of `levels` (ascending) and `approx`.
fn spans(levels: &[u32], approx: bool, cutoffs: &[f64]) -> Vec<(f64, Option<f64>)> {
    let at = |k: u32| {
        if k == 0 { 0.0 } else { cutoffs[k as usize - 1] }
    };
    let mut out: Vec<(f64, Option<f64>)> = Vec::new();
    let mut run: Option<(u32, u32)> = None;
    for &l in levels {
        run = match run {
            Some((a, b)) if l == b + 1 => Some((a, l)),
            Some((a, b)) => {
                out.push((at(a - 1), Some(at(b))));
                Some((l, l))
            }
            None => Some((l, l)),
        };
    }
    let last = cutoffs.len() as u32;
    match run {
        Some((a, b)) if approx && b == last => out.push((at(a - 1), None)),
        Some((a, b)) => {
            out.push((at(a - 1), Some(at(b))));
            if approx {
                out.push((at(last), None));
            }
        }
        None if approx => out.push((at(last), None)),
        None => {}
    }
    out
}

impl Spectrum {
    /// The unit cut-offs are shown in: the store's, else mesh units.
    pub fn unit(&self) -> &'static str {
        match self.length_unit {
            Some(u) => crate::render::unit_symbol(u),
            None => "mesh units",
        }
    }

    /// The table `bands --per-level` prints.
    pub fn table(&self) -> String {
        let mut t = String::new();
        let head = format!("cut-off {}", self.unit());
        let _ = writeln!(
            t,
            "{:<6} {:>14} {:>12} {:>12} {:>12} {:>12} {:>12} {:>8} {:>8} {:>10}",
            "level", head, "RMS", "Sa", "Sq", "Sp", "Sv", "Ssk", "Sku", "edge"
        );
        for r in &self.levels {
            let edge = r.end_effects.edge_vertices;
            match &r.parameters {
                Some(p) => {
                    let _ = writeln!(
                        t,
                        "{:<6} {:>14.4e} {:>12.4e} {:>12.4e} {:>12.4e} {:>12.4e} {:>12.4e} {:>8.3} {:>8.3} {:>10}",
                        r.level, r.cutoff, r.rms, p.sa, p.sq, p.sp, p.sv, p.ssk, p.sku, edge
                    );
                }
                None => {
                    let _ = writeln!(
                        t,
                        "{:<6} {:>14.4e} {:>12.4e} {:>12} {:>67}",
                        r.level, r.cutoff, r.rms, "(no vertex)", edge
                    );
                }
            }
        }
        let _ = writeln!(
            t,
            "cut-offs: {}; RMS: of the whole detail over every vertex; Sa..Sku: of its height, as a band of the level alone",
            match self.cutoffs_from {
                CutoffSource::Schedule => "the gaussian schedule's",
                CutoffSource::Measured =>
                    "measured on a regular grid of the mean edge length (info --measure)",
                CutoffSource::Estimate => "estimated (measuring failed)",
            }
        );
        t
    }

    /// `levels.csv`: one row per level.
    pub fn csv(&self) -> String {
        let unit = self.unit().replace(' ', "_");
        let mut t = format!(
            "level,cutoff_{unit},rms,sa,sq,sp,sv,sz,ssk,sku,mean,area,edge_vertices,excluded_vertices\n"
        );
        for r in &self.levels {
            let p = r.parameters.map_or_else(
                || vec![String::new(); 8],
                |p| {
                    [p.sa, p.sq, p.sp, p.sv, p.sz, p.ssk, p.sku, p.mean]
                        .iter()
                        .map(|v| format!("{v:e}"))
                        .collect()
                },
            );
            let _ = writeln!(
                t,
                "{},{:e},{:e},{},{:e},{},{}",
                r.level,
                r.cutoff,
                r.rms,
                p.join(","),
                r.area,
                r.end_effects.edge_vertices,
                r.end_effects.excluded_vertices
            );
        }
        t
    }

    /// Writes `OUT/levels.csv` and `OUT/levels.json` (each under a
    /// temporary name, then renamed).
    pub fn write(&self, out: &Path) -> Result<[PathBuf; 2], StoreError> {
        std::fs::create_dir_all(out).map_err(|e| StoreError::io(out, e))?;
        crate::stale::remove_stale(out, |n| n == "levels.csv" || n == "levels.json");
        let (csv, json) = (out.join("levels.csv"), out.join("levels.json"));
        write_atomic(&csv, self.csv().as_bytes())?;
        let text = serde_json::to_vec_pretty(self).expect("spectrum serialises");
        write_atomic(&json, &text)?;
        Ok([csv, json])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_spans_follow_the_level_cutoffs() {
        let c = [1.0, 2.0, 4.0, 8.0];
        assert_eq!(spans(&[1, 2], false, &c), vec![(0.0, Some(2.0))]);
        assert_eq!(spans(&[3, 4], true, &c), vec![(2.0, None)]);
        assert_eq!(spans(&[], true, &c), vec![(8.0, None)]);
        assert_eq!(
            spans(&[1, 3], false, &c),
            vec![(0.0, Some(1.0)), (2.0, Some(4.0))]
        );
        assert_eq!(spans(&[2], true, &c), vec![(1.0, Some(2.0)), (8.0, None)]);
    }
}
