//! A decomposed store opened for reading bands: the bands resolved against
//! its levels, every selected level file opened and checked, and the sum of
//! each band's levels over one frame of store rows. `bands`, the pictures
//! and the per-level table read their values through it.

use std::path::Path;

use super::edge::RimDistance;
use super::{Band, BandsError, FormGeometry, Nesting, Schedule, SpecError, iso, resolve_bands};
use crate::progress::Progress;
use crate::store::level::LevelFile;
use crate::store::{Decomposition, Store, StoreError, ValuesFile};

/// The store files a bands run reads besides the levels.
const BANDS_READS: [&str; 6] = [
    "values.mb",
    "positions.mb",
    "reference.mb",
    "order.mb",
    "faces.mb",
    "rim.mb",
];

pub struct BandSource {
    pub store: Store,
    pub approx: ValuesFile,
    pub decomp: Decomposition,
    /// The decomposition's last level.
    pub have: u32,
    pub schedule: Option<Schedule>,
    pub bands: Vec<Band>,
    /// Levels no band uses.
    pub unused: Vec<u32>,
    /// The levels some band uses, ascending; `levels[i]` is level `needed[i]`.
    pub needed: Vec<u32>,
    pub levels: Vec<LevelFile>,
}

impl BandSource {
    /// Opens the store at `root` and resolves `specs` (`NAME=SPEC`; empty:
    /// the default bands, the paper's split or on a store with a cut-off
    /// schedule the ISO chain's, which must be in the schedule already).
    /// Everything the bands are computed from is checked before it is used
    /// (the levels' frames as they are read). `out`: where the rim
    /// distance's scratch goes, if the default chain needs it (created if
    /// needed).
    pub fn open(
        root: &Path,
        specs: &[String],
        out: &Path,
        progress: &dyn Progress,
    ) -> Result<BandSource, BandsError> {
        let (store, approx, decomp, have) = open_decomposed(root)?;
        store.verify(&BANDS_READS)?;
        let schedule = Schedule::of(&decomp.scheme, have);
        let chain = iso::of_store(
            &store,
            &decomp,
            have,
            specs,
            &Nesting::default(),
            out,
            progress,
        )?;
        let (bands, unused) = match &chain {
            Some(c) => resolve_bands(&c.args(), have, schedule.as_ref()).map_err(|e| match e {
                SpecError::NotACutoff { limit, .. } => SpecError::ChainNotInSchedule {
                    chain: c.describe(false),
                    limit,
                },
                e => e,
            })?,
            None => resolve_bands(specs, have, schedule.as_ref())?,
        };
        let mut needed: Vec<u32> = bands
            .iter()
            .flat_map(|b| b.levels.iter().copied())
            .collect();
        needed.sort_unstable();
        needed.dedup();
        let levels = open_levels(&store, &decomp, &needed)?;
        Ok(BandSource {
            store,
            approx,
            decomp,
            have,
            schedule,
            bands,
            unused,
            needed,
            levels,
        })
    }

    /// Rows per frame of the level files (every level of a store has the
    /// same).
    pub fn frame_rows(&self) -> usize {
        self.levels
            .first()
            .map_or(crate::relax::FRAME_ROWS, |l| l.shape.frame_rows) as usize
    }

    /// Each of `bands`' (indices into [`Self::bands`]) sum of its levels
    /// over rows `r0..r1` of frame `frame`, band after band (rows × width
    /// each). Levels are added in ascending order, as `bands` adds them, so
    /// the sums are the same bits.
    pub fn band_sums(
        &self,
        bands: &[usize],
        frame: usize,
        r0: usize,
        r1: usize,
    ) -> Result<Vec<f64>, StoreError> {
        let len = (r1 - r0) * self.store.width();
        let mut acc = vec![0.0; bands.len() * len];
        let mut buf = vec![0.0; len];
        for (li, &level) in self.needed.iter().enumerate() {
            let users: Vec<usize> = bands
                .iter()
                .enumerate()
                .filter(|(_, b)| self.bands[**b].levels.contains(&level))
                .map(|(i, _)| i)
                .collect();
            if users.is_empty() {
                continue;
            }
            self.levels[li].read_frame(frame, &mut buf)?;
            for i in users {
                let a = &mut acc[i * len..(i + 1) * len];
                a.iter_mut().zip(&buf).for_each(|(x, d)| *x += d);
            }
        }
        Ok(acc)
    }
}

/// A band's height at a vertex: its detail `d` along the form's unit
/// normal `normal` for positions (`xyz`), the value itself for a scalar.
#[inline]
pub(crate) fn height(d: &[f64], normal: &[f64], xyz: bool) -> f64 {
    if xyz {
        d[0] * normal[0] + d[1] * normal[1] + d[2] * normal[2]
    } else {
        d[0]
    }
}

/// The decomposed store at `root`: the store, its approximation, its
/// decomposition and its number of levels.
pub(crate) fn open_decomposed(
    root: &Path,
) -> Result<(Store, ValuesFile, Decomposition, u32), BandsError> {
    let store = Store::open(root)?;
    let paths = &store.paths;
    if !paths.approx().exists() {
        return Err(BandsError::NotDecomposed {
            path: root.to_path_buf(),
        });
    }
    let approx = store.approx()?.ok_or_else(|| StoreError::Corrupt {
        path: paths.approx(),
        msg: "byte 16: not a level of this store's shape".into(),
    })?;
    let decomp = store.decomposition()?;
    // A re-banded store labels its levels apart from their numbers.
    let have = decomp.level_of_label(approx.level);
    Ok((store, approx, decomp, have))
}

/// What a band's rows stand on: the form's normals and areas, and the
/// distances to the rim as far as the end-effect distances `limits` reach
/// (scratch maps, if any, in `out`).
pub(crate) fn geometry(
    store: &Store,
    approx: &ValuesFile,
    limits: &[f64],
    out: &Path,
    progress: &dyn Progress,
) -> Result<(FormGeometry, RimDistance), StoreError> {
    progress.stage("form normals");
    let form = FormGeometry::build(store, approx, out)?;
    let farthest = limits.iter().copied().fold(0.0, f64::max);
    let rim = RimDistance::open(store, out, farthest, progress)?;
    Ok((form, rim))
}

/// Opens (and so checks) the level files `levels` of `store`, each of the
/// store's shape.
pub fn open_levels(
    store: &Store,
    decomp: &Decomposition,
    levels: &[u32],
) -> Result<Vec<LevelFile>, StoreError> {
    let levels: Vec<LevelFile> = levels
        .iter()
        .map(|&l| store.level_file(decomp, l))
        .collect::<Result<_, _>>()?;
    let (n, width) = (store.vertex_count(), store.width());
    for lf in &levels {
        if lf.shape.rows != n as u64 || lf.shape.width as usize != width {
            return Err(StoreError::Corrupt {
                path: lf.path().to_path_buf(),
                msg: "byte 16: level shape differs from the store".into(),
            });
        }
    }
    Ok(levels)
}
