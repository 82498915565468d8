//! `info`: what a store holds, for people (text) and pipelines (JSON).

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::cutoff::{OperatorSpread, RELAX_CUTOFF_PER_SPREAD};
use crate::store::{Manifest, Store, StoreError, ValuesFile};
use crate::vocab::{LengthUnit, Scheme, VertexAreas};

#[derive(Debug, Clone, Serialize)]
pub struct Info {
    pub store: String,
    pub manifest: Manifest,
    /// Levels of the finished decomposition (the approximation's level).
    pub levels: u32,
    /// Detail files present, by level (a killed run may leave more than `levels`).
    pub detail_levels: Vec<u32>,
    pub scheme: Option<String>,
    /// Stored bytes per vertex per level, over the detail files present.
    pub detail_bytes_per_vertex_level: Option<f64>,
    pub files: Vec<(String, u64)>,
    /// Each decomposed level's 50% cut-off wavelength, mesh units.
    pub cutoffs: Vec<LevelCutoff>,
    /// Why `cutoffs` is empty on a decomposed store, if it is.
    pub cutoffs_unavailable: Option<String>,
    /// How far one pass of a `relax` store's operator spreads a value, per
    /// principal direction, from its own geometry.
    pub operator_spread: Option<OperatorSpread>,
    /// Each relax level's 50% cut-off from `operator_spread`, mesh units.
    pub estimated_cutoffs: Vec<EstimatedCutoff>,
    /// What one mesh unit is: recorded at import (or, for older stores,
    /// by a `gaussian` decompose); `None` if neither recorded it.
    pub units: Option<LengthUnit>,
    /// SHA-256 of the source file, as import read it.
    pub source_sha256: Option<String>,
    /// How the vertex areas (the heat kernel's mass, the parameters'
    /// weights) were made: recorded at import, else barycentric.
    pub areas: VertexAreas,
    /// Whether the manifest records `areas` (stores imported before the
    /// choice existed do not, and are barycentric).
    pub areas_recorded: bool,
    /// What a decompose that did not finish left in `levels/`, if anything.
    pub unfinished: Option<Unfinished>,
}

/// What a decompose that did not finish (killed, or still running) left
/// in `levels/`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Unfinished {
    /// Bytes of the work buffers (`work-*.mb`): the state the next
    /// decompose resumes from, by design.
    pub work_buffer_bytes: u64,
    /// The decompose holding the store's lock now, if one is running.
    pub running_pid: Option<u32>,
    /// Temporaries (`.NAME.tmp-PID`, Chebyshev scratch `cheb-*.mb`) that
    /// the next decompose removes.
    pub temporary_files: usize,
    pub temporary_bytes: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct LevelCutoff {
    pub level: u32,
    /// The schedule's cut-off (`gaussian`), mesh units.
    pub scheduled: Option<f64>,
    /// Measured by `transmission` on a regular flat grid of this mesh's mean
    /// edge length, mesh units (with `measure` only: it takes 0.3–1.5 s).
    pub measured: Option<f64>,
}

/// A relax level's cut-off estimated from the store's operator:
/// [`RELAX_CUTOFF_PER_SPREAD`] · σ · √(step · level) along each principal
/// direction of [`OperatorSpread`] (one value where it is isotropic).
#[derive(Debug, Clone, Serialize)]
pub struct EstimatedCutoff {
    pub level: u32,
    /// Along `operator_spread.directions`, in their order, mesh units.
    pub along: Vec<f64>,
}

/// Describes the store at `root`. `measure`: also measure each level's
/// cut-off with the transmission harness (a second or so; without it,
/// only a Gaussian schedule's cut-offs are listed).
pub fn info(root: &Path, measure: bool) -> Result<Info, StoreError> {
    let store = Store::open(root)?;
    let paths = &store.paths;
    let decomp = store.decomposition().ok();
    let levels = match (ValuesFile::open(&paths.approx()), &decomp) {
        (Ok(a), Some(d)) => d.level_of_label(a.level),
        (Ok(a), None) => a.level,
        (Err(_), _) => 0,
    };
    let mut detail_levels = Vec::new();
    let mut detail_bytes = 0u64;
    for file in paths.detail_files() {
        let level = decomp
            .as_ref()
            .map_or(Some(file), |d| d.level_of_file(file));
        if let Some(l) = level
            && let Ok(lf) = store.detail_file(file)
        {
            detail_bytes += lf.file_len();
            detail_levels.push(l);
        }
    }
    detail_levels.sort_unstable();
    let mut cutoffs = Vec::new();
    let mut cutoffs_unavailable = None;
    let units = match decomp.as_ref().map(|d| &d.scheme) {
        Some(Scheme::Gaussian { units, .. }) => Some(*units),
        _ => None,
    }
    .or(store.manifest.recorded.units);
    let scheduled = |d: &crate::store::Decomposition, k: usize| match &d.scheme {
        Scheme::Gaussian { cutoffs, .. } => cutoffs.get(k).copied(),
        Scheme::Relax { .. } => None,
    };
    if let Some(d) = &decomp
        && levels > 0
    {
        if measure {
            match crate::transmission::measured_level_cutoffs(
                &d.scheme,
                store.manifest.stats.mean_edge_length,
                levels,
                store.manifest.vertex_areas(),
            ) {
                Ok(m) => {
                    cutoffs = m
                        .into_iter()
                        .enumerate()
                        .map(|(k, measured)| LevelCutoff {
                            level: k as u32 + 1,
                            scheduled: scheduled(d, k),
                            measured: Some(measured),
                        })
                        .collect()
                }
                Err(e) => cutoffs_unavailable = Some(e.to_string()),
            }
        } else {
            cutoffs = (0..levels as usize)
                .filter_map(|k| {
                    scheduled(d, k).map(|c| LevelCutoff {
                        level: k as u32 + 1,
                        scheduled: Some(c),
                        measured: None,
                    })
                })
                .collect();
            if cutoffs.is_empty() {
                cutoffs_unavailable = Some("not measured (info --measure measures them)".into());
            }
        }
    }
    let mut operator_spread = None;
    let mut estimated_cutoffs = Vec::new();
    if let Some(Scheme::Relax { step }) = decomp.as_ref().map(|d| &d.scheme)
        && levels > 0
    {
        operator_spread = crate::cutoff::operator_spread(&store)?;
        if let Some(s) = &operator_spread {
            estimated_cutoffs = (1..=levels)
                .map(|level| EstimatedCutoff {
                    level,
                    along: s.level_cutoffs(*step, level),
                })
                .collect();
            cutoffs_unavailable = None;
        }
    }
    let scheme = decomp.map(|d| match d.tolerance {
        Some(t) => format!("{}, details quantised within {t:e} per band", d.scheme),
        None => format!("{}, lossless details", d.scheme),
    });
    let n = store.vertex_count() as f64;
    let files = store.file_sizes();
    Ok(Info {
        unfinished: unfinished(&files, &paths.lock()),
        store: root.to_string_lossy().into_owned(),
        manifest: store.manifest.clone(),
        levels,
        detail_bytes_per_vertex_level: (!detail_levels.is_empty())
            .then(|| detail_bytes as f64 / (n * detail_levels.len() as f64)),
        detail_levels,
        scheme,
        files,
        cutoffs,
        cutoffs_unavailable,
        operator_spread,
        estimated_cutoffs,
        units,
        source_sha256: store.manifest.recorded.source_sha256.clone(),
        areas: store.manifest.vertex_areas(),
        areas_recorded: store.manifest.areas.is_some(),
    })
}

/// What an unfinished decompose left among the store's `files` (names
/// relative to the store); `lock`: the store's lock file.
fn unfinished(files: &[(String, u64)], lock: &Path) -> Option<Unfinished> {
    let mut u = Unfinished::default();
    for (name, bytes) in files {
        let Some(name) = name.strip_prefix("levels/") else {
            continue;
        };
        let numbered = |prefix: &str| {
            name.strip_prefix(prefix)
                .and_then(|r| r.strip_suffix(".mb"))
                .is_some_and(|k| k.parse::<u32>().is_ok())
        };
        if numbered("work-") {
            u.work_buffer_bytes += bytes;
        } else if numbered("cheb-") || crate::stale::parse_temp_name(name).is_some() {
            u.temporary_files += 1;
            u.temporary_bytes += bytes;
        }
    }
    if u.work_buffer_bytes == 0 && u.temporary_files == 0 {
        return None;
    }
    u.running_pid = lock_holder(lock);
    Some(u)
}

/// The process holding the advisory lock on `path`, from `/proc/locks`
/// (which only reads, so `info` never stands in a starting decompose's way).
fn lock_holder(path: &Path) -> Option<u32> {
    use std::os::unix::fs::MetadataExt;
    let ino = std::fs::metadata(path).ok()?.ino();
    let locks = std::fs::read_to_string("/proc/locks").ok()?;
    // "1: FLOCK  ADVISORY  WRITE 4242 08:01:1234567 0 EOF"
    locks.lines().find_map(|line| {
        let f: Vec<&str> = line.split_whitespace().collect();
        let at = f.iter().position(|&w| w == "FLOCK")?;
        let (pid, dev) = (f.get(at + 3)?, f.get(at + 4)?);
        let lock_ino: u64 = dev.rsplit(':').next()?.parse().ok()?;
        (lock_ino == ino).then(|| pid.parse().ok()).flatten()
    })
}

impl Unfinished {
    /// The lines of [`Info::text`].
    fn text(&self, o: &mut String) {
        let mb = |b: u64| b as f64 / 1e6;
        if self.work_buffer_bytes > 0 {
            let _ = match self.running_pid {
                Some(pid) => writeln!(
                    o,
                    "resume state     work buffers of the decompose running now (pid {pid}, {:.1} MB)",
                    mb(self.work_buffer_bytes)
                ),
                None => writeln!(
                    o,
                    "resume state     work buffers of an interrupted decompose ({:.1} MB); run decompose again to finish",
                    mb(self.work_buffer_bytes)
                ),
            };
        }
        if self.temporary_files > 0 && self.running_pid.is_none() {
            let _ = writeln!(
                o,
                "leftovers        {} temporary files of an interrupted decompose ({:.1} MB); the next decompose removes them",
                self.temporary_files,
                mb(self.temporary_bytes)
            );
        }
    }
}

impl Info {
    /// The human-readable report.
    pub fn text(&self) -> String {
        let m = &self.manifest;
        let s = &m.stats;
        let mut o = String::new();
        let _ = writeln!(o, "store            {}", self.store);
        let _ = writeln!(
            o,
            "source           {} ({}, {} bytes)",
            m.source_path, m.source_format, m.source_bytes
        );
        if let Some(h) = &self.source_sha256 {
            let _ = writeln!(o, "source sha256    {h}");
        }
        let _ = writeln!(
            o,
            "units            {}",
            match self.units {
                Some(u) => format!(
                    "{} (one mesh unit; every length below is in it)",
                    u.symbol()
                ),
                None => "not recorded (imported by an older release); lengths in mesh units".into(),
            }
        );
        // Full precision, in the store's unit (cut-offs are shown rounded,
        // as nesting indices are written).
        let len = |v: f64| match self.units {
            Some(u) => format!("{v:.6e} {}", u.symbol()),
            None => format!("{v:.6e}"),
        };
        let symbol = self.units.map_or("", |u| u.symbol());
        let _ = writeln!(o, "vertices         {}", m.vertex_count);
        let _ = writeln!(
            o,
            "faces            {} ({} triangles)",
            m.face_count, m.triangle_count
        );
        let _ = writeln!(o, "edges            {}", s.edges);
        let _ = writeln!(
            o,
            "boundary         {} vertices, {} edges, {} loop{}",
            s.boundary_vertices,
            s.boundary_edges,
            s.boundary_loops,
            if s.boundary_loops == 1 { "" } else { "s" }
        );
        let _ = writeln!(o, "non-manifold     {} edges", s.nonmanifold_edges);
        let _ = writeln!(o, "isolated         {} vertices", s.isolated_vertices);
        let _ = writeln!(o, "degenerate       {} faces", s.degenerate_faces);
        let _ = writeln!(
            o,
            "weights          {}, boundary {}: {} clamped edge weights, {} fallback rows, {} nonzeros",
            m.weights.name(),
            m.boundary.name(),
            s.clamped_weights,
            s.fallback_rows,
            s.nonzeros
        );
        let _ = writeln!(
            o,
            "vertex areas     {}{}",
            self.areas.name(),
            if self.areas_recorded {
                ""
            } else {
                " (not recorded: imported by an older release)"
            }
        );
        match &m.field {
            crate::vocab::Field::Residual(r) => {
                let f = &r.fit;
                let _ = writeln!(
                    o,
                    "field            height over the reference {}",
                    r.surface.describe(m.origin, symbol)
                );
                let _ = writeln!(
                    o,
                    "reference fit    orthogonal distances: rms {}, max {} (algebraic start rms {}), {} passes",
                    len(f.rms),
                    len(f.max_abs),
                    len(f.algebraic_rms),
                    f.iterations
                );
            }
            crate::vocab::Field::Xyz => {
                let _ = writeln!(o, "field            xyz (the positions)");
            }
            crate::vocab::Field::Scalar(name) => {
                let _ = writeln!(o, "field            vertex property `{name}`");
            }
        }
        let _ = writeln!(
            o,
            "bounding box     [{:.6e}, {:.6e}, {:.6e}] .. [{:.6e}, {:.6e}, {:.6e}]{}{symbol} (diagonal {})",
            s.bbox_min[0],
            s.bbox_min[1],
            s.bbox_min[2],
            s.bbox_max[0],
            s.bbox_max[1],
            s.bbox_max[2],
            if symbol.is_empty() { "" } else { " " },
            len(s.bbox_diagonal())
        );
        let _ = writeln!(o, "mean edge length {}", len(s.mean_edge_length));
        let _ = writeln!(
            o,
            "levels           {} decomposed{}",
            self.levels,
            self.scheme
                .as_ref()
                .map(|s| format!(" ({s})"))
                .unwrap_or_default()
        );
        if self.detail_levels.len() as u32 != self.levels {
            let _ = writeln!(o, "detail files     {:?}", self.detail_levels);
        }
        if let Some(b) = self.detail_bytes_per_vertex_level {
            let _ = writeln!(o, "detail storage   {b:.2} bytes per vertex per level");
        }
        if let Some(u) = &self.unfinished {
            u.text(&mut o);
        }
        if let Some(spread) = &self.operator_spread {
            self.estimated_text(spread, &mut o);
        } else if !self.cutoffs.is_empty() {
            let units = self.units;
            let show = |v: f64| match units {
                Some(u) => u.show(v),
                None => format!("{v:.4e}"),
            };
            let _ = writeln!(
                o,
                "cut-offs         level  scheduled      measured (50% amplitude, on a regular grid of this mesh's mean edge length; a scheduled cut-off is the same in every direction)"
            );
            for c in &self.cutoffs {
                let _ = writeln!(
                    o,
                    "                 {:>5}  {:<14} {}",
                    c.level,
                    c.scheduled.map_or("-".into(), show),
                    c.measured.map_or("-".into(), show)
                );
            }
        } else if let Some(why) = &self.cutoffs_unavailable {
            let _ = writeln!(o, "cut-offs         {why}");
        }
        let _ = writeln!(o, "files");
        for (name, size) in &self.files {
            let _ = writeln!(o, "  {name:<22} {size:>14}");
        }
        o
    }

    /// A length for people, with the store's unit.
    fn show(&self, v: f64) -> String {
        match self.units {
            Some(u) => u.show(v),
            None => format!("{v:.4e}"),
        }
    }

    /// The lines of a relax store's cut-offs: the spread of one pass and
    /// each level's estimate (per principal direction where they differ),
    /// beside the measured one on a regular grid (`--measure`).
    fn estimated_text(&self, spread: &OperatorSpread, o: &mut String) {
        let dir = |d: &[f64; 3]| format!("({:.3}, {:.3}, {:.3})", d[0], d[1], d[2]);
        let sigma = match (spread.isotropic(), spread.directions.as_slice()) {
            (true, []) => format!(
                "{} in every direction (a curved surface: the mean over directions)",
                self.show(spread.sigma[0])
            ),
            (true, _) => format!(
                "{} in every direction (within {}%)",
                self.show(
                    (spread.sigma.iter().map(|s| s * s).sum::<f64>() / spread.sigma.len() as f64)
                        .sqrt()
                ),
                100.0 * crate::cutoff::ISOTROPIC_WITHIN
            ),
            (false, dirs) => dirs
                .iter()
                .zip(&spread.sigma)
                .map(|(d, s)| format!("{} along {}", self.show(*s), dir(d)))
                .collect::<Vec<_>>()
                .join(", "),
        };
        let _ = writeln!(
            o,
            "operator spread  one pass spreads a value by σ = {sigma} ({} interior rows)",
            spread.rows
        );
        let measured = !self.cutoffs.is_empty();
        let along = self.estimated_cutoffs.first().map_or(1, |c| c.along.len());
        let mut head = if along == 1 {
            format!("{:<14}", "estimated")
        } else {
            (1..=along)
                .map(|k| format!("{:<14} ", format!("along {k}")))
                .collect::<String>()
                .trim_end()
                .to_string()
        };
        if measured {
            head = format!("{head:<15}measured on a regular grid of this mesh's mean edge length");
        }
        let _ = writeln!(
            o,
            "cut-offs         50% amplitude, {RELAX_CUTOFF_PER_SPREAD} σ √(step × level){}",
            if along > 1 {
                " along each direction above, in its order"
            } else {
                ""
            }
        );
        let _ = writeln!(o, "                 level  {}", head.trim_end());
        for c in &self.estimated_cutoffs {
            let mut row: String = c
                .along
                .iter()
                .map(|&v| format!("{:<14} ", self.show(v)))
                .collect();
            if let Some(m) = self
                .cutoffs
                .iter()
                .find(|m| m.level == c.level)
                .and_then(|m| m.measured)
            {
                row += &self.show(m);
            }
            let _ = writeln!(o, "                 {:>5}  {}", c.level, row.trim_end());
        }
    }
}
