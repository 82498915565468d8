//! The operator within a memory budget: the half-edge records of every
//! triangle go to buckets by row range (each small enough to sort in the
//! budget), then bucket after bucket is sorted and reduced into `csr.mb`
//! and `geom.mb`.
//!
//! With a budget that holds all records there is one bucket, in memory.
//! Otherwise a first pass over the faces counts records per block of rows
//! to cut the rows into buckets; records are appended to one scratch file
//! per bucket (at most [`OPEN_BUCKETS`] at a time: more buckets take more
//! passes over the faces). The store is the same bytes either way: a row's
//! records are all in one bucket and are sorted by (column, cotangent bits)
//! before they are summed, and the statistics are summed in row order.

use std::path::Path;

use super::ImportError;
use super::budget::Budget;
use super::read::index_out_of_range;
use super::scratch::{Scratch, ScratchArray, SpillWriter, Spilled};
use super::weights::{
    HalfEdge, RowReducer, TriangleEdges, add_area, sort_half_edges, triangle_edges,
};
use crate::mesh::FaceView;
use crate::progress::Progress;
use crate::store::{self, BoundaryPolicy, CsrWriter, MeshStats, StorePaths, WeightScheme};

/// Bucket files written at once.
pub(super) const OPEN_BUCKETS: usize = 256;
/// Blocks of rows counted to place the bucket boundaries (at most).
const MAX_BLOCKS: usize = 1 << 20;

/// What the operator is built from; all arrays mapped from the store being
/// built.
pub(super) struct Input<'a> {
    /// The mesh file, named in errors.
    pub(super) source: &'a Path,
    /// Faces in input numbering.
    pub(super) faces: FaceView<'a>,
    pub(super) input_to_store: &'a [u32],
    /// Positions in store order, relative to the origin.
    pub(super) positions: &'a [[f64; 3]],
    pub(super) weights: WeightScheme,
    pub(super) boundary: BoundaryPolicy,
}

/// How the records were bucketed.
#[derive(Debug, Clone, Copy)]
pub(super) struct BucketPlan {
    pub(super) buckets: usize,
    pub(super) passes: usize,
}

/// Rows cut into buckets: bucket `b` has rows `starts[b]..starts[b + 1]`.
struct Buckets {
    starts: Vec<usize>,
    /// Rows per block is `1 << block_shift`; `of_block[k]` is block `k`'s bucket.
    block_shift: u32,
    of_block: Vec<u32>,
}

impl Buckets {
    fn single(n: usize) -> Buckets {
        Buckets {
            starts: vec![0, n],
            block_shift: 63,
            of_block: vec![0],
        }
    }

    fn len(&self) -> usize {
        self.starts.len() - 1
    }

    #[inline]
    fn of_row(&self, row: u32) -> usize {
        self.of_block[(u64::from(row) >> self.block_shift) as usize] as usize
    }
}

/// Calls `f(face, [a, b, c])` with every triangle of the fan triangulation
/// in store numbering; a corner outside `0..n` is an error naming the face
/// (the first such face, its first such corner, as `read.rs`'s validation).
fn for_each_triangle(
    inp: &Input,
    mut f: impl FnMut([u32; 3]) -> Result<(), ImportError>,
) -> Result<(), ImportError> {
    let i2s = inp.input_to_store;
    let n = i2s.len();
    let faces = inp.faces;
    for fi in 0..faces.len() {
        let c = faces.face(fi);
        if let Some(&bad) = c.iter().find(|&&v| v as usize >= n) {
            return Err(index_out_of_range(
                inp.source,
                fi as u64,
                bad.into(),
                n as u64,
            ));
        }
        let c0 = i2s[c[0] as usize];
        for k in 1..c.len().saturating_sub(1) {
            f([c0, i2s[c[k] as usize], i2s[c[k + 1] as usize]])?;
        }
    }
    Ok(())
}

/// Cuts the rows into buckets of at most `cap` records (a block of rows with
/// more is a bucket of its own) by counting records per block of rows.
fn plan(inp: &Input, cap: usize) -> Result<Buckets, ImportError> {
    let n = inp.input_to_store.len();
    let mut block_shift = 0;
    while (n >> block_shift) >= MAX_BLOCKS {
        block_shift += 1;
    }
    let blocks = (n >> block_shift) + 1;
    let mut counts = vec![0u64; blocks];
    for_each_triangle(inp, |[a, b, c]| {
        if a != b && b != c && a != c {
            for v in [a, b, c] {
                counts[(v >> block_shift) as usize] += 2;
            }
        }
        Ok(())
    })?;
    let mut starts = vec![0];
    let mut of_block = Vec::with_capacity(blocks);
    let mut held = 0u64;
    for (k, &c) in counts.iter().enumerate() {
        if held > 0 && held + c > cap as u64 {
            starts.push((k << block_shift).min(n));
            held = 0;
        }
        held += c;
        of_block.push((starts.len() - 1) as u32);
    }
    starts.push(n);
    Ok(Buckets {
        starts,
        block_shift,
        of_block,
    })
}

/// Where one bucket's records go.
enum Sink {
    Memory(Vec<HalfEdge>),
    File(SpillWriter<HalfEdge>),
}

/// A filled bucket.
enum Filled {
    Memory(Vec<HalfEdge>),
    File(Spilled<HalfEdge>),
}

/// Builds `csr.mb` and `geom.mb` of the store at `paths`; adds to `stats`.
pub(super) fn build(
    inp: &Input,
    paths: &StorePaths,
    scratch: &Scratch,
    budget: &Budget,
    stats: &mut MeshStats,
    progress: &dyn Progress,
) -> Result<BucketPlan, ImportError> {
    let n = inp.input_to_store.len();
    let faces = inp.faces;
    let triangles = faces.corner_count() as u64 - 2 * faces.len() as u64;
    let cap = budget.sort_items(std::mem::size_of::<HalfEdge>());
    let most = 6 * triangles;
    let buckets = if most <= cap as u64 {
        Buckets::single(n)
    } else {
        plan(inp, cap)?
    };
    let in_memory = buckets.len() == 1 && most <= cap as u64;

    // Pass 2: triangles → records into buckets, areas into geom.mb; a group
    // of at most OPEN_BUCKETS buckets per pass over the faces.
    let mut geom = store::geom_mapped(&paths.geom(), n)?;
    let [vertex_area, cot_row_sum]: [&mut [f64]; 2] =
        geom.sections_mut::<f64>().try_into().expect("two sections");
    let mut filled: Vec<Filled> = Vec::with_capacity(buckets.len());
    let mut degenerate = 0u64;
    let passes = buckets.len().div_ceil(OPEN_BUCKETS);
    for pass in 0..passes {
        let group = pass * OPEN_BUCKETS..((pass + 1) * OPEN_BUCKETS).min(buckets.len());
        let buffer = budget.file_buffer(group.len());
        let mut sinks: Vec<Sink> = Vec::with_capacity(group.len());
        for b in group.clone() {
            sinks.push(if in_memory {
                Sink::Memory(Vec::with_capacity(most as usize))
            } else {
                let path = scratch.path(&format!("half-edges-{b}"));
                Sink::File(SpillWriter::create(path, buffer)?)
            });
        }
        let first = pass == 0;
        let mut push = |e: &[HalfEdge; 6]| -> Result<(), ImportError> {
            for h in e {
                let b = buckets.of_row(h.row());
                if group.contains(&b) {
                    match &mut sinks[b - group.start] {
                        Sink::Memory(v) => v.push(*h),
                        Sink::File(w) => w.push(h)?,
                    }
                }
            }
            Ok(())
        };
        for_each_triangle(inp, |t| {
            match triangle_edges(inp.positions, t) {
                TriangleEdges::Repeated => degenerate += u64::from(first),
                TriangleEdges::Degenerate(e) => {
                    degenerate += u64::from(first);
                    push(&e)?;
                }
                TriangleEdges::Proper(e, area) => {
                    if first {
                        add_area(vertex_area, t, area);
                    }
                    push(&e)?;
                }
            }
            Ok(())
        })?;
        for s in sinks {
            filled.push(match s {
                Sink::Memory(v) => Filled::Memory(v),
                Sink::File(w) => Filled::File(w.finish()?),
            });
        }
    }
    stats.degenerate_faces = degenerate;

    // Pass 3: bucket after bucket, sorted and reduced in row order.
    progress.stage("operator");
    let mut parent = ScratchArray::<u32>::zeroed(n, budget, scratch, "boundary-loops")?;
    let mut reducer = RowReducer::new(
        inp.positions,
        inp.weights,
        inp.boundary,
        parent.as_mut_slice(),
    );
    let mut csr = CsrWriter::create(&paths.csr(), n, scratch.dir())?;
    for (b, bucket) in filled.into_iter().enumerate() {
        let mut records = match bucket {
            Filled::Memory(v) => v,
            Filled::File(f) => {
                let v = f.read()?;
                f.remove();
                v
            }
        };
        sort_half_edges(&mut records);
        let rows = buckets.starts[b]..buckets.starts[b + 1];
        reducer.reduce(rows, &records, |row| {
            cot_row_sum[row.index] = row.cot_row_sum;
            csr.push_row(row.cols, row.weights)
        })?;
    }
    reducer.finish(stats);
    drop(parent);
    csr.commit()?;
    geom.commit()?;
    Ok(BucketPlan {
        buckets: buckets.len(),
        passes,
    })
}
