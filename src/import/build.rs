//! `import`: a mesh file (or a mesh in memory) streamed into a store, within
//! a memory budget, under a temporary name renamed into place at the end.
//!
//! The passes, each reading the previous one's files (mapped) and writing
//! its own front to back:
//!
//! 1. read: the reader's vertices go to a scratch file (input order), its
//!    faces to `faces.mb` (input numbering), checked on the way;
//! 2. weld (STL, or `--weld`): coincident vertices merged by an external
//!    sort ([`super::weld`]);
//! 3. order: the bounding box, the vertex order (input, or Hilbert by an
//!    external sort), `order.mb`, and `values.mb` (+ `positions.mb`) in
//!    store order relative to the box centre; with a reference, the fit and
//!    the heights and foot points ([`super::residual`]);
//! 4. weights and operator: half-edge records bucketed by row range, each
//!    bucket sorted and reduced into `csr.mb` and `geom.mb`
//!    ([`super::operator`]), on the foot points for a reference;
//! 5. open surfaces: every vertex's distance to the rim, `rim.mb`
//!    ([`crate::rim`]).
//!
//! Every array is written in one way whatever the budget; the budget only
//! decides how many buckets and sort runs there are, which does not change
//! a byte of the store.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::budget::{Budget, human};
use super::hilbert::Quantiser;
use super::read::{Input, MAX_VERTICES, ReadOptions, Weld};
use super::scratch::{ExternalSorter, Scratch, SpillWriter, Spilled};
use super::sink::{Emit, MeshSink};
use super::{ImportError, Place, operator, residual, weld};
use crate::mesh::Mesh;
use crate::progress::Progress;
use crate::reference::ReferenceKind;
use crate::store::{self, FacesFile, FacesWriter, Manifest, Recorded, StorePaths};
use crate::vocab::{
    BoundaryPolicy, Field, LengthUnit, MeshStats, VertexAreas, VertexOrder, WeightScheme,
};

#[derive(Debug, Clone, Default)]
pub struct ImportConfig {
    /// `None` relaxes positions; `Some(name)` relaxes that vertex property.
    pub field: Option<String>,
    /// Fit this nominal form and relax the vertices' heights over it
    /// (`import --reference`); not with `field`.
    pub reference: Option<ReferenceKind>,
    pub weights: WeightScheme,
    /// How each triangle's area is shared among its corners: the heat
    /// kernel's mass (`geom.mb`) and the areal parameters' weights. Default
    /// mixed (Voronoi) areas.
    pub areas: VertexAreas,
    /// Default `Fixed`, measured best for positions (docs/boundaries.md);
    /// for heights (`reference`, `field`) `Free` is better and is what the
    /// CLI picks when `--boundary` is not given.
    pub boundary: BoundaryPolicy,
    pub weld: Weld,
    /// Replace an existing store (only once the new one is complete).
    pub force: bool,
    /// Bytes import's sort buffers may take (`--memory`); `None`: half the
    /// machine's memory, see [`super::budget::default_memory`].
    pub memory: Option<u64>,
    /// The store's vertex order. The library's default keeps the input's
    /// order (store arrays index like the input); the CLI defaults to
    /// [`VertexOrder::Hilbert`].
    pub order: VertexOrder,
    /// Where temporary files go; `None`: beside the store.
    pub tmp: Option<PathBuf>,
    /// What one mesh unit is; `None`: the source's own (a format that
    /// records it), else millimetres.
    pub units: Option<LengthUnit>,
    /// Worker threads (`None`: one per core); the store's bytes are the
    /// same for any count.
    pub threads: Option<usize>,
}

/// Reads `mesh_path` and writes a store at `store_path`.
pub fn import(
    mesh_path: &Path,
    store_path: &Path,
    cfg: &ImportConfig,
    progress: &dyn Progress,
) -> Result<Manifest, ImportError> {
    on_threads(mesh_path, cfg, || {
        import_in_pool(mesh_path, store_path, cfg, progress)
    })
}

/// Runs `work` on the worker threads `cfg` asks for (an error starting
/// them names the source).
fn on_threads<T: Send>(
    source: &Path,
    cfg: &ImportConfig,
    work: impl FnOnce() -> Result<T, ImportError> + Send,
) -> Result<T, ImportError> {
    let (_, pool) = crate::thread_pool(cfg.threads).map_err(|msg| ImportError::Options {
        path: source.to_path_buf(),
        msg,
    })?;
    pool.install(work)
}

/// [`import`], on the pool of its threads.
fn import_in_pool(
    mesh_path: &Path,
    store_path: &Path,
    cfg: &ImportConfig,
    progress: &dyn Progress,
) -> Result<Manifest, ImportError> {
    check_options(mesh_path, cfg)?;
    let target = claim_target(store_path, cfg.force)?;
    let input = Input::open(mesh_path)?;
    let cfg = &ImportConfig {
        units: source_units(mesh_path, cfg.units, input.units())?,
        ..cfg.clone()
    };
    let weld = cfg.weld == Weld::Always || (cfg.weld == Weld::Auto && input.is_stl());
    let building = Building::begin(store_path, target, cfg, progress)?;
    let opts = ReadOptions {
        field: cfg.field.clone(),
        weld: cfg.weld,
    };
    let mut sink = StoreSink::new(&building, mesh_path, cfg.field.as_deref(), weld)?;
    // A grid (X3P) keeps which of its points are the vertices.
    let mut grid = match input.grid() {
        Some(layout) => Some(store::GridWriter::create(&building.paths.grid(), layout)?),
        None => None,
    };
    let (extent, unit) = input.extent();
    progress.measured("read", extent, unit);
    // The hash reads the mapped bytes beside the parse, which is slower.
    let sha256 = std::thread::scope(|scope| {
        let hash = scope.spawn(|| input.sha256());
        input.parse(mesh_path, &opts, &mut sink, grid.as_mut(), progress)?;
        Ok::<_, ImportError>(hash.join().expect("the hash does not panic"))
    })?;
    drop(input);
    let read = sink.finish()?;
    if let Some(g) = grid {
        g.commit()?;
    }
    let meta = std::fs::metadata(mesh_path).ok();
    let source_bytes = meta.as_ref().map_or(0, |m| m.len());
    let mtime = meta
        .and_then(|m| m.modified().ok())
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_secs() as i64);
    let format = mesh_path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let field = cfg.field.clone().map_or(Field::Xyz, Field::Scalar);
    let source = Source {
        path: mesh_path,
        format: &format,
        bytes: source_bytes,
        sha256: Some(sha256),
        mtime,
    };
    building.finish(read, weld, field, &source, cfg, progress)
}

/// Writes a store for an already-read mesh (as it is: no welding).
pub fn import_mesh(
    mesh: &Mesh,
    source: &Path,
    source_format: &str,
    source_bytes: u64,
    store_path: &Path,
    cfg: &ImportConfig,
    progress: &dyn Progress,
) -> Result<Manifest, ImportError> {
    on_threads(source, cfg, || {
        import_mesh_in_pool(
            mesh,
            source,
            source_format,
            source_bytes,
            store_path,
            cfg,
            progress,
        )
    })
}

/// [`import_mesh`], on the pool of its threads.
fn import_mesh_in_pool(
    mesh: &Mesh,
    source: &Path,
    source_format: &str,
    source_bytes: u64,
    store_path: &Path,
    cfg: &ImportConfig,
    progress: &dyn Progress,
) -> Result<Manifest, ImportError> {
    check_options(source, cfg)?;
    let target = claim_target(store_path, cfg.force)?;
    let field = match (&cfg.field, &mesh.field) {
        (None, _) => Field::Xyz,
        (Some(name), Some((got, _))) if got == name => Field::Scalar(name.clone()),
        (Some(name), _) => {
            return Err(ImportError::invalid(
                source,
                Place::File,
                format!("no vertex property `{name}`"),
            ));
        }
    };
    if let (Field::Scalar(name), Some((_, values))) = (&field, &mesh.field)
        && values.len() != mesh.positions.len()
    {
        let msg = format!(
            "field `{name}` has {} values for {} vertices",
            values.len(),
            mesh.positions.len()
        );
        return Err(ImportError::invalid(source, Place::File, msg));
    }
    let building = Building::begin(store_path, target, cfg, progress)?;
    let name = match &field {
        Field::Scalar(name) => Some(name.as_str()),
        Field::Xyz | Field::Residual(_) => None,
    };
    let mut sink = StoreSink::new(&building, source, name, false)?;
    {
        let mut out = Emit::new(&mut sink, source, name);
        let values = mesh.field.as_ref().map_or(&[][..], |(_, v)| v.as_slice());
        for (k, chunk) in mesh.positions.chunks(1 << 16).enumerate() {
            let f = values.get(k << 16..(k << 16) + chunk.len()).unwrap_or(&[]);
            out.vertex_batch(chunk, f, |i| Place::Vertex(((k << 16) + i) as u64))?;
        }
        let view = mesh.faces.view();
        for f in 0..view.len() {
            out.face(view.face(f))?;
        }
        out.finish()?;
    }
    let read = sink.finish()?;
    let src = Source {
        path: source,
        format: source_format,
        bytes: source_bytes,
        sha256: None,
        mtime: None,
    };
    building.finish(read, false, field, &src, cfg, progress)
}

/// Takes one thread of `pool` (of two or more) until the returned sender
/// is dropped: the pool's other threads share its work meanwhile, and the
/// held thread joins them afterwards. Returns once the thread is held, so
/// that the job cannot be picked up later by a thread that is waiting for
/// part of the pool's work (it would stall that work until the release).
fn hold_thread_while(pool: &rayon::ThreadPool) -> Option<crossbeam_channel::Sender<()>> {
    if pool.current_num_threads() < 2 {
        return None;
    }
    let (held_tx, held_rx) = crossbeam_channel::bounded::<()>(1);
    let (release_tx, release_rx) = crossbeam_channel::bounded::<()>(0);
    pool.spawn(move || {
        let _ = held_tx.send(());
        // Returns when the sender is dropped.
        let _ = release_rx.recv();
    });
    let _ = held_rx.recv();
    Some(release_tx)
}

/// The store's unit: the one given, else the one the source fixes (X3P:
/// metres). A given unit that disagrees with the source's is refused: the
/// unit labels the numbers and never rescales them, so it would make every
/// length that many times wrong.
fn source_units(
    source: &Path,
    given: Option<LengthUnit>,
    fixed: Option<LengthUnit>,
) -> Result<Option<LengthUnit>, ImportError> {
    match (given, fixed) {
        (Some(g), Some(f)) if g != f => Err(ImportError::Options {
            path: source.to_path_buf(),
            msg: format!(
                "--units {} disagrees with the file, whose lengths are in {} (the format fixes it); leave --units out",
                g.symbol(),
                f.symbol()
            ),
        }),
        (g, f) => Ok(g.or(f)),
    }
}

/// Refuses a field together with a reference: the reference's heights are
/// the field.
fn check_options(source: &Path, cfg: &ImportConfig) -> Result<(), ImportError> {
    match (&cfg.field, cfg.reference) {
        (Some(name), Some(kind)) => Err(ImportError::Options {
            path: source.to_path_buf(),
            msg: format!(
                "--field {name} and --reference {kind} cannot be combined: with a reference, the heights over it are the field"
            ),
        }),
        _ => Ok(()),
    }
}

/// What was at the store path when the import began.
enum Target {
    Absent,
    /// A store (`--force`), with its lock file held if it could be opened:
    /// no decompose starts on it while it is being replaced.
    Store {
        _lock: Option<store::lock::StoreLock>,
    },
}

/// Looks at the store path before anything is read or written: nothing
/// there is fine; a store may be replaced with `force`, unless a decompose
/// holds it; anything else is refused.
fn claim_target(store_path: &Path, force: bool) -> Result<Target, ImportError> {
    match std::fs::symlink_metadata(store_path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Target::Absent),
        Err(e) => return Err(ImportError::io(store_path, e)),
        Ok(_) if !force => {
            return Err(ImportError::StoreExists {
                path: store_path.to_path_buf(),
            });
        }
        Ok(_) => {}
    }
    if let Some(why) = store::not_a_store(store_path)? {
        return Err(ImportError::NotAStore {
            path: store_path.to_path_buf(),
            why,
        });
    }
    // The lock file is created as decompose creates it, so that a
    // decompose started later finds it held; a store whose lock file cannot
    // be opened (read-only) is refused later, when it would be replaced.
    let lock = match store::lock::lock_store(store_path) {
        Ok(l) => Some(l),
        Err(e @ store::StoreError::Locked { .. }) => return Err(ImportError::Store(e)),
        Err(_) => None,
    };
    Ok(Target::Store { _lock: lock })
}

/// What the manifest says about the input file.
struct Source<'a> {
    path: &'a Path,
    format: &'a str,
    bytes: u64,
    sha256: Option<String>,
    mtime: Option<i64>,
}

/// Removes a directory being built unless it was committed.
struct TempDir {
    path: PathBuf,
    keep: bool,
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// A store being built: its temporary directory (renamed into place when
/// complete), the scratch directory, the budget. Both directories are removed
/// on drop unless the store was committed.
struct Building {
    store_path: PathBuf,
    target: Target,
    force: bool,
    name: String,
    tmp: TempDir,
    paths: StorePaths,
    scratch: Scratch,
    budget: Budget,
}

impl Building {
    fn begin(
        store_path: &Path,
        target: Target,
        cfg: &ImportConfig,
        progress: &dyn Progress,
    ) -> Result<Building, ImportError> {
        let name = store_path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "store".into());
        let tmp = TempDir {
            path: store_path.with_file_name(format!(".{name}.tmp-{}", std::process::id())),
            keep: false,
        };
        let beside = store_path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let scratch_parent = cfg.tmp.as_deref().unwrap_or(beside);
        for dir in [beside, scratch_parent] {
            for stale in remove_stale(dir, &name) {
                progress.note(&format!(
                    "removed {}, left by a killed import",
                    stale.display()
                ));
            }
        }
        let _ = std::fs::remove_dir_all(&tmp.path);
        std::fs::create_dir_all(tmp.path.join("levels"))
            .map_err(|e| ImportError::io(&tmp.path, e))?;
        let scratch = Scratch::create(scratch_parent, &name)?;
        if let Some(tag) = owner_tag() {
            for dir in [tmp.path.as_path(), scratch.dir()] {
                let p = dir.join(OWNER);
                std::fs::write(&p, &tag).map_err(|e| ImportError::io(&p, e))?;
            }
        }
        Ok(Building {
            paths: StorePaths::new(&tmp.path),
            store_path: store_path.to_path_buf(),
            target,
            force: cfg.force,
            name,
            tmp,
            scratch,
            budget: Budget::new(cfg.memory),
        })
    }

    /// Begins stage `name` of the import, unless the caller asked to stop.
    fn stage(&self, progress: &dyn Progress, name: &str) -> Result<(), ImportError> {
        self.go_on(progress)?;
        progress.stage(name);
        Ok(())
    }

    /// Begins stage `name` of `total` items of `unit`, unless the caller
    /// asked to stop.
    fn measured(
        &self,
        progress: &dyn Progress,
        name: &str,
        total: u64,
        unit: &'static str,
    ) -> Result<(), ImportError> {
        self.go_on(progress)?;
        progress.measured(name, total, unit);
        Ok(())
    }

    /// The interruption, if the caller asked to stop.
    fn go_on(&self, progress: &dyn Progress) -> Result<(), ImportError> {
        if progress.interrupted() {
            return Err(ImportError::Interrupted {
                path: self.store_path.clone(),
            });
        }
        Ok(())
    }

    /// Passes 2–4 and the commit.
    fn finish(
        self,
        read: ReadOut,
        weld: bool,
        field: Field,
        source: &Source,
        cfg: &ImportConfig,
        progress: &dyn Progress,
    ) -> Result<Manifest, ImportError> {
        let (face_count, triangle_count) = (read.faces, read.triangles);
        let (positions, values, n) = if weld {
            self.measured(progress, "weld", read.n, "vertices")?;
            let w = weld::weld(
                source.path,
                read.positions,
                read.field,
                weld::FacesTo {
                    input: &self.scratch.path("faces-input.mb"),
                    output: &self.paths.faces(),
                },
                &self.scratch,
                &self.budget,
                progress,
            )?;
            (w.positions, w.field, w.n)
        } else {
            (read.positions, read.field, read.n)
        };
        if n > u64::from(u32::MAX) {
            return Err(ImportError::invalid(
                source.path,
                Place::File,
                format!("{n} vertices: more than the 2^32 - 1 a store indexes"),
            ));
        }
        let n = n as usize;

        self.measured(progress, "order", n as u64, "vertices")?;
        let mut stats = MeshStats::default();
        let separate = field != Field::Xyz || cfg.reference.is_some();
        let order_to = OrderTo {
            order: cfg.order,
            separate,
        };
        let origin = self.order(positions, values, n, order_to, &mut stats, progress)?;

        let order = store::open_order(&self.paths.order(), n)?;
        let values = store::ValuesFile::open(&if separate {
            self.paths.positions()
        } else {
            self.paths.values()
        })?;
        let rel: &[[f64; 3]] = bytemuck::cast_slice(values.values());
        let residual = match cfg.reference {
            Some(kind) => {
                self.stage(progress, "reference")?;
                Some(residual::Residual::build(
                    &self.paths,
                    source.path,
                    kind,
                    rel,
                    order.section(0),
                )?)
            }
            None => None,
        };

        self.go_on(progress)?;
        let faces = FacesFile::open(&self.paths.faces())?;
        let (faces_path, rim_path) = (self.paths.faces(), self.paths.rim());
        let rim_surface = crate::rim::Surface {
            faces: faces.view(),
            faces_path: &faces_path,
            input_to_store: order.section(1),
            store_to_input: order.section(0),
            positions: rel,
        };
        // The rim distance is single-threaded fast marching; it runs on its
        // own thread alongside the weights and the operator, and is kept if
        // the mesh turns out to have a boundary. It uses mapped scratch
        // files, not the memory budget. While it runs, the operator has one
        // thread fewer than the cores (one thread more than the cores made
        // the operator slower than running it on the cores left): a job of
        // its pool holds the last thread until the rim is done,
        // and then that thread joins the operator's work. The march stops
        // at IMPORT_REACH_RIM_EDGES rim edges from the rim (crate::rim).
        let operator_threads = rayon::ThreadPoolBuilder::new()
            .num_threads(rayon::current_num_threads())
            .build()
            .map_err(|e| ImportError::Io {
                path: self.paths.root.clone(),
                error: std::io::Error::other(e),
            })?;
        let rim_done = hold_thread_while(&operator_threads);
        let scratch_dir = self.scratch.dir();
        let (plan, rim) = std::thread::scope(|sc| {
            let rim = sc.spawn(move || {
                let reach = crate::rim::Reach::RimEdges(crate::rim::IMPORT_REACH_RIM_EDGES);
                let rim = crate::rim::compute_rim_file(&rim_surface, scratch_dir, &rim_path, reach);
                drop(rim_done);
                rim
            });
            let plan = operator_threads.install(|| {
                operator::build(
                    &operator::Input {
                        source: source.path,
                        faces: faces.view(),
                        input_to_store: order.section(1),
                        // A residual store filters heights on the nominal surface.
                        positions: residual.as_ref().map_or(rel, |r| r.foot()),
                        weights: cfg.weights,
                        boundary: cfg.boundary,
                        areas: cfg.areas,
                    },
                    &self.paths,
                    &self.scratch,
                    &self.budget,
                    &mut stats,
                    progress,
                )
            });
            // The rim's march may outlast the operator; it is waited for
            // here, a stage of its own when it is kept.
            if plan.is_ok() && stats.boundary_edges > 0 {
                progress.stage("rim distance");
            }
            (plan, rim.join().expect("rim distance thread panicked"))
        });
        let plan = plan?;
        if plan.buckets > 1 {
            progress.note(&format!(
                "memory budget {}: half-edges sorted in {} buckets ({} passes over the faces) in {}",
                human(self.budget.bytes),
                plan.buckets,
                plan.passes,
                self.scratch.dir().display()
            ));
        }
        let field = match residual {
            Some(r) => Field::Residual(r.orient_and_commit(faces.view(), order.section(1), rel)?),
            None => field,
        };
        // A closed mesh's rim file (and any error computing it) is dropped:
        // its temporary file goes with it.
        if stats.boundary_edges > 0 {
            self.go_on(progress)?;
            rim?.commit()?;
        }
        drop((faces, order, values));

        self.stage(progress, "write store")?;
        let manifest = Manifest {
            tool_version: env!("CARGO_PKG_VERSION").to_string(),
            source_path: source.path.to_string_lossy().into_owned(),
            source_format: source.format.to_string(),
            source_bytes: source.bytes,
            vertex_count: n as u64,
            face_count,
            triangle_count,
            field,
            origin,
            weights: cfg.weights,
            boundary: cfg.boundary,
            order: cfg.order,
            stats,
            areas: Some(cfg.areas),
            recorded: Recorded {
                units: Some(cfg.units.unwrap_or_default()),
                source_sha256: source.sha256.clone(),
                source_mtime: source.mtime,
            },
        };
        self.commit(&manifest)?;
        Ok(manifest)
    }

    /// Pass 3: bounding box, vertex order, `order.mb`, and the positions in
    /// store order: to `positions.mb` if `to.separate` (then the field's
    /// values, if any, to `values.mb`), else to `values.mb`; the vertices
    /// written are reported to `progress`. Returns the origin.
    fn order(
        &self,
        positions: Spilled<[f64; 3]>,
        field: Option<Spilled<f64>>,
        n: usize,
        to: OrderTo,
        stats: &mut MeshStats,
        progress: &dyn Progress,
    ) -> Result<[f64; 3], ImportError> {
        let OrderTo { order, separate } = to;
        let pos_map = positions.map()?;
        let pos = pos_map.as_slice();
        stats.bbox_min = [f64::INFINITY; 3];
        stats.bbox_max = [f64::NEG_INFINITY; 3];
        for p in pos {
            for (k, &c) in p.iter().enumerate() {
                stats.bbox_min[k] = stats.bbox_min[k].min(c);
                stats.bbox_max[k] = stats.bbox_max[k].max(c);
            }
        }
        let origin: [f64; 3] =
            std::array::from_fn(|k| 0.5 * (stats.bbox_min[k] + stats.bbox_max[k]));

        // Store order: the permutation into order.mb, and the values written
        // front to back as they come in store order (the external sort
        // carries each vertex's position and field value, so nothing is
        // gathered from random places).
        let field_map = field.as_ref().map(|f| f.map()).transpose()?;
        let fvals: &[f64] = field_map.as_ref().map_or(&[], |m| m.as_slice());
        let mut out = StoreOrderValues {
            positions: store::values_writer(
                &if separate {
                    self.paths.positions()
                } else {
                    self.paths.values()
                },
                n,
                3,
                0,
            )?,
            field: match field {
                None => None,
                Some(_) => Some(store::values_writer(&self.paths.values(), n, 1, 0)?),
            },
            origin,
            rel: Vec::with_capacity(1 << 16),
            vals: Vec::with_capacity(1 << 16),
        };
        let mut order_file = store::order_mapped(&self.paths.order(), n)?;
        {
            let [s2i, i2s]: [&mut [u32]; 2] = order_file
                .sections_mut::<u32>()
                .try_into()
                .expect("two sections");
            match order {
                VertexOrder::Input => {
                    for (i, (a, b)) in s2i.iter_mut().zip(i2s.iter_mut()).enumerate() {
                        (*a, *b) = (i as u32, i as u32);
                        out.push(pos[i], fvals.get(i).copied().unwrap_or(0.0))?;
                        report_every(progress, i + 1);
                    }
                }
                VertexOrder::Hilbert => {
                    let q = Quantiser::new(stats.bbox_min, stats.bbox_max);
                    let mut sorter = ExternalSorter::new(&self.scratch, "order", &self.budget, n);
                    let mut keys = Vec::new();
                    for (c, chunk) in pos.chunks(1 << 16).enumerate() {
                        chunk
                            .par_iter()
                            .enumerate()
                            .map(|(k, &p)| {
                                let vertex = (c << 16) + k;
                                OrderKey {
                                    key: q.key(p),
                                    vertex: vertex as u32,
                                    pad: 0,
                                    position: p,
                                    field: fvals.get(vertex).copied().unwrap_or(0.0),
                                }
                            })
                            .collect_into_vec(&mut keys);
                        for &k in &keys {
                            sorter.push(k)?;
                        }
                    }
                    let mut s = 0usize;
                    sorter.for_each(|k| {
                        s2i[s] = k.vertex;
                        i2s[k.vertex as usize] = s as u32;
                        s += 1;
                        report_every(progress, s);
                        out.push(k.position, k.field)
                    })?;
                }
            }
        }
        out.finish()?;
        order_file.commit()?;
        drop((pos_map, field_map));
        positions.remove();
        if let Some(f) = field {
            f.remove();
        }
        Ok(origin)
    }

    /// Writes the manifest (last: a directory without one is not a store)
    /// and renames the store into place, replacing an old one (`--force`)
    /// only now that the new one is complete.
    fn commit(mut self, manifest: &Manifest) -> Result<(), ImportError> {
        let _ = std::fs::remove_file(self.tmp.path.join(OWNER));
        // Every array gets its checksum and the store's identity, which the
        // manifest carries too.
        let id = store::integrity::seal_store(&self.tmp.path)?;
        store::write_manifest(&self.paths.manifest(), manifest, id)?;
        let store_path = &self.store_path;
        // Whatever appeared at the store path during the import is held to
        // the same rules as what was there at its start.
        let target = match std::mem::replace(&mut self.target, Target::Absent) {
            Target::Absent => claim_target(store_path, self.force)?,
            claimed => claimed,
        };
        if matches!(target, Target::Store { .. }) {
            // The old store's lock (in `target`, dropped on return) is held
            // across the swap; the lock file moves aside with the old store.
            let old =
                store_path.with_file_name(format!(".{}.old-{}", self.name, std::process::id()));
            std::fs::rename(store_path, &old).map_err(|e| ImportError::io(store_path, e))?;
            std::fs::rename(&self.tmp.path, store_path)
                .map_err(|e| ImportError::io(store_path, e))?;
            let _ = std::fs::remove_dir_all(&old).or_else(|_| std::fs::remove_file(&old));
        } else {
            std::fs::rename(&self.tmp.path, store_path)
                .map_err(|e| ImportError::io(store_path, e))?;
        }
        self.tmp.keep = true;
        store::sync_dir(store_path);
        Ok(())
    }
}

/// Where pass 3 puts the vertices: in which order, and whether the
/// positions go to a file of their own.
#[derive(Clone, Copy)]
struct OrderTo {
    order: VertexOrder,
    separate: bool,
}

/// Items of a measured stage between two reports of its progress.
pub(super) const REPORT_ITEMS: usize = 1 << 16;

/// Reports [`REPORT_ITEMS`] more items done when `done` items are a
/// multiple of it (the stage's end fills the bar).
#[inline]
pub(super) fn report_every(progress: &dyn Progress, done: usize) {
    if done.is_multiple_of(REPORT_ITEMS) {
        progress.advance(REPORT_ITEMS as u64);
    }
}

/// The file in a directory being built that says who builds it.
const OWNER: &str = ".owner";

/// `HOST PID` of this process (Linux; `None` elsewhere).
fn owner_tag() -> Option<String> {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").ok()?;
    Some(format!("{} {}", host.trim(), std::process::id()))
}

/// Removes the temporary directories of imports into a store named `name`
/// (`.NAME.tmp-PID`, `.NAME.scratch-PID` in `dir`) left by a process that
/// died without cleaning up (killed, out of memory, out of time): those
/// whose owner file names this host and a process that no longer runs.
/// Directories of live imports, of other hosts (shared file systems), or
/// without an owner file are left alone. Returns what was removed.
fn remove_stale(dir: &Path, name: &str) -> Vec<PathBuf> {
    let Some(me) = owner_tag() else {
        return Vec::new();
    };
    let host = me.rsplit_once(' ').map_or("", |(h, _)| h);
    let prefixes = [format!(".{name}.tmp-"), format!(".{name}.scratch-")];
    let mut removed = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return removed;
    };
    for e in entries.flatten() {
        let file_name = e.file_name().to_string_lossy().into_owned();
        if !prefixes.iter().any(|p| file_name.starts_with(p.as_str())) {
            continue;
        }
        let Ok(tag) = std::fs::read_to_string(e.path().join(OWNER)) else {
            continue;
        };
        let Some((h, pid)) = tag.trim().rsplit_once(' ') else {
            continue;
        };
        let dead = pid
            .parse::<u32>()
            .is_ok_and(|pid| crate::stale::pid_is_running(pid) == Some(false));
        if h == host && dead && std::fs::remove_dir_all(e.path()).is_ok() {
            removed.push(e.path());
        }
    }
    removed
}

/// A vertex's place along the Hilbert curve (ties by input number), with
/// its position and field value (ordered by `key`, `vertex` only).
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct OrderKey {
    key: u64,
    vertex: u32,
    pad: u32,
    position: [f64; 3],
    field: f64,
}

impl OrderKey {
    fn rank(&self) -> (u64, u32) {
        (self.key, self.vertex)
    }
}

impl PartialEq for OrderKey {
    fn eq(&self, other: &Self) -> bool {
        self.rank() == other.rank()
    }
}

impl Eq for OrderKey {}

impl PartialOrd for OrderKey {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for OrderKey {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.rank().cmp(&other.rank())
    }
}

/// `values.mb` (and `positions.mb`) written in store order: positions
/// relative to the origin, the field's values as they are.
struct StoreOrderValues {
    positions: store::SectionWriter,
    field: Option<store::SectionWriter>,
    origin: [f64; 3],
    rel: Vec<[f64; 3]>,
    vals: Vec<f64>,
}

impl StoreOrderValues {
    fn push(&mut self, p: [f64; 3], field: f64) -> Result<(), ImportError> {
        let o = self.origin;
        self.rel.push([p[0] - o[0], p[1] - o[1], p[2] - o[2]]);
        self.vals.push(field);
        if self.rel.len() == self.rel.capacity() {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), ImportError> {
        self.positions.write_pod(&self.rel)?;
        if let Some(w) = &mut self.field {
            w.write_pod(&self.vals)?;
        }
        self.rel.clear();
        self.vals.clear();
        Ok(())
    }

    fn finish(mut self) -> Result<(), ImportError> {
        self.flush()?;
        self.positions.commit()?;
        if let Some(w) = self.field {
            w.commit()?;
        }
        Ok(())
    }
}

/// What pass 1 leaves: the vertices (input order, absolute), the field,
/// and counts of the faces already in their file.
struct ReadOut {
    positions: Spilled<[f64; 3]>,
    field: Option<Spilled<f64>>,
    n: u64,
    faces: u64,
    triangles: u64,
}

/// Pass 1: takes the reader's output and writes it to disk as it comes,
/// noting what validation must report (in the order `read_mesh` reports it,
/// once the whole file is read).
struct StoreSink<'b> {
    source: &'b Path,
    positions: SpillWriter<[f64; 3]>,
    field: Option<SpillWriter<f64>>,
    faces: FacesWriter,
    short_face: Option<(u64, u64)>,
    triangles: u64,
}

impl<'b> StoreSink<'b> {
    /// `weld`: the faces are renumbered later, so they go to scratch.
    fn new(
        b: &Building,
        source: &'b Path,
        field: Option<&str>,
        weld: bool,
    ) -> Result<StoreSink<'b>, ImportError> {
        let buffer = b.budget.file_buffer(3);
        let faces_path = if weld {
            b.scratch.path("faces-input.mb")
        } else {
            b.paths.faces()
        };
        Ok(StoreSink {
            source,
            positions: SpillWriter::create(b.scratch.path("positions-input"), buffer)?,
            field: match field {
                Some(_) => Some(SpillWriter::create(b.scratch.path("field-input"), buffer)?),
                None => None,
            },
            faces: FacesWriter::create(&faces_path, b.scratch.dir())?,
            short_face: None,
            triangles: 0,
        })
    }

    /// The checks of `read.rs`'s `validate` that need the whole file, in its
    /// order; the index range is checked when faces are next read (weld or
    /// weights), where the vertex count is known.
    fn finish(self) -> Result<ReadOut, ImportError> {
        let path = self.source;
        let bad = |place, msg: String| ImportError::invalid(path, place, msg);
        let nv = self.positions.len();
        if nv == 0 {
            return Err(bad(Place::File, "no vertices".into()));
        }
        if nv > MAX_VERTICES {
            return Err(bad(
                Place::File,
                format!("{nv} vertices, at most {MAX_VERTICES} are supported"),
            ));
        }
        if self.faces.face_count() == 0 {
            return Err(bad(Place::File, "no faces".into()));
        }
        if let Some((f, n)) = self.short_face {
            let msg = format!("{n} corners, a face needs at least 3");
            return Err(bad(Place::Face(f), msg));
        }
        let faces = self.faces.face_count();
        self.faces.commit()?;
        Ok(ReadOut {
            positions: self.positions.finish()?,
            field: self.field.map(SpillWriter::finish).transpose()?,
            n: nv,
            faces,
            triangles: self.triangles,
        })
    }
}

impl MeshSink for StoreSink<'_> {
    fn vertices(&mut self, positions: &[[f64; 3]], field: &[f64]) -> Result<(), ImportError> {
        self.positions.push_slice(positions)?;
        if let Some(w) = &mut self.field {
            w.push_slice(field)?;
        }
        Ok(())
    }

    fn faces(&mut self, offsets: &[u64], indices: &[u32]) -> Result<(), ImportError> {
        let first = self.faces.face_count();
        for (k, w) in offsets.windows(2).enumerate() {
            let corners = w[1] - w[0];
            if corners < 3 && self.short_face.is_none() {
                self.short_face = Some((first + k as u64, corners));
            }
            self.triangles += corners.saturating_sub(2);
        }
        self.faces.push(offsets, indices)?;
        Ok(())
    }
}
