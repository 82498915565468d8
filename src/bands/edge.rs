//! End effects on open surfaces: a band's vertices closer to the rim than
//! its end-effect distance are flagged (`edge` in its PLY) and, by default,
//! left out of its areal parameters, as ISO 16610 discards a filter's run-in
//! and run-out.
//!
//! The distance to the rim comes from `rim.mb` (written by import, up to
//! its reach: `crate::rim`); a store imported before that file existed, or
//! whose file does not reach as far as a band's end effects, gets the whole
//! march computed here once and cached in the store (atomically), or, if
//! the store cannot be written, kept in an unlinked map in the output
//! directory. A closed surface (no boundary edge
//! in the manifest) has no rim and flags nothing, without any file.

use std::path::Path;

use serde::Serialize;

use super::Band;
use crate::cutoff;
use crate::progress::Progress;
use crate::rim::{self, ScratchMap};
use crate::store::{Decomposition, RimFile, Store, StoreError};

/// Whether edge vertices count in a band's areal parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EndEffects {
    /// Left out (ISO practice for a filter's end effects).
    #[default]
    Exclude,
    /// Kept: every vertex counts.
    Include,
}

/// One band's end effects, as written to `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EdgeSummary {
    /// Half the 50% cut-off of the band's longest level (the decomposition's
    /// last level for bands with `approx`), mesh units.
    pub distance: f64,
    /// Vertices closer to the rim than `distance` (`edge` = 1).
    pub edge_vertices: u64,
    /// Of those, how many the parameters leave out (0 with `include`, or
    /// for a band without parameters).
    pub excluded_vertices: u64,
    /// Their vertex area.
    pub excluded_area: f64,
}

/// Per-frame counts, merged in frame order.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct EdgeCounts {
    pub edge: u64,
    pub excluded: u64,
    pub excluded_area: f64,
}

impl EdgeCounts {
    pub fn merge(&mut self, o: &EdgeCounts) {
        self.edge += o.edge;
        self.excluded += o.excluded;
        self.excluded_area += o.excluded_area;
    }
}

/// Where the rim distances are.
pub(crate) enum RimDistance {
    Closed,
    Stored(RimFile),
    Scratch(ScratchMap),
}

impl RimDistance {
    /// The distances, exact wherever they are below `limit` (the largest
    /// end-effect distance of the bands).
    pub fn open(
        store: &Store,
        out: &Path,
        limit: f64,
        progress: &dyn Progress,
    ) -> Result<RimDistance, StoreError> {
        if store.manifest.stats.boundary_edges == 0 {
            return Ok(RimDistance::Closed);
        }
        let n = store.vertex_count();
        let path = store.paths.rim();
        if path.exists() {
            let file = RimFile::open(&path, n)?;
            if limit <= file.reach {
                return Ok(RimDistance::Stored(file));
            }
            let show = |v: f64| match store.manifest.recorded.units {
                Some(u) => u.show(v),
                None => format!("{v:.4e} mesh units"),
            };
            progress.note(&format!(
                "{}: distances to the rim up to {}, end effects reach {}: computing them all",
                path.display(),
                show(file.reach),
                show(limit)
            ));
        }
        progress.stage("rim distance");
        let faces_path = store.paths.faces();
        let surface = rim::Surface {
            faces: store.faces(),
            faces_path: &faces_path,
            input_to_store: store.input_to_store(),
            store_to_input: store.store_to_input(),
            positions: bytemuck::cast_slice(store.positions()),
        };
        // Scratch work files go to the output directory, which bands writes
        // anyway; they are unlinked as soon as they are mapped.
        match rim::write_rim_file(&surface, out, &path, rim::Reach::Whole, store.id) {
            Ok(_) => Ok(RimDistance::Stored(RimFile::open(&path, n)?)),
            Err(StoreError::Io { path: p, error }) => {
                progress.note(&format!(
                    "{}: cannot cache the rim distance in the store ({error}); computing it for this run only",
                    p.display()
                ));
                let mut map = ScratchMap::zeroed::<f64>(out, "rim-distance", n)?;
                rim::rim_distance(&surface, out, map.slice_mut(), rim::Reach::Whole)?;
                Ok(RimDistance::Scratch(map))
            }
            Err(e) => Err(e),
        }
    }

    /// Distances, store order; `None` for a closed surface.
    pub fn distances(&self) -> Option<&[f64]> {
        match self {
            RimDistance::Closed => None,
            RimDistance::Stored(f) => Some(f.distances()),
            RimDistance::Scratch(m) => Some(m.slice()),
        }
    }
}

/// For each end-effect distance of `limits`, the share of vertices at or
/// beyond it from the rim (1 for a closed surface).
pub(super) fn included_shares(rim: &RimDistance, limits: &[f64]) -> Vec<f64> {
    let Some(d) = rim.distances() else {
        return vec![1.0; limits.len()];
    };
    let n = d.len().max(1) as f64;
    limits
        .iter()
        .map(|&l| d.iter().filter(|&&x| x >= l).count() as f64 / n)
        .collect()
}

/// Which vertices are edge vertices of which band.
pub(crate) struct EdgeRule<'a> {
    rim: Option<&'a [f64]>,
    /// Per band, its end-effect distance.
    pub limits: Vec<f64>,
    pub exclude: bool,
}

/// Each band's end-effect distance; `have`: the decomposition's last
/// level, which bounds bands with `approx`.
pub(crate) fn end_effect_limits(
    bands: &[Band],
    decomp: &Decomposition,
    store: &Store,
    have: u32,
) -> Vec<f64> {
    bands
        .iter()
        .map(|b| {
            let last = match (b.approx, b.levels.last()) {
                (false, Some(&l)) => l,
                _ => have,
            };
            cutoff::end_effect_distance(decomp, &store.manifest.stats, last)
        })
        .collect()
}

impl<'a> EdgeRule<'a> {
    pub fn new(rim: &'a RimDistance, limits: Vec<f64>, policy: EndEffects) -> EdgeRule<'a> {
        EdgeRule {
            rim: rim.distances(),
            limits,
            exclude: policy == EndEffects::Exclude,
        }
    }

    /// Whether store vertex `i` is within band `band`'s end effects.
    #[inline]
    pub fn is_edge(&self, band: usize, i: usize) -> bool {
        self.rim.is_some_and(|d| d[i] < self.limits[band])
    }
}
