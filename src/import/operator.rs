//! The operator within a memory budget: the half-edge records of every
//! triangle are grouped by row range into buckets (each small enough for the
//! budget), then bucket after bucket is ordered and reduced into `csr.mb`
//! and `geom.mb`.
//!
//! A first pass over the faces counts each row's records; the counts cut the
//! rows into buckets and give every row its slots inside its bucket. With a
//! budget that holds all records there is one bucket, in memory, and the
//! triangles' records go straight to their slots. Otherwise each triangle is
//! appended (12 bytes, in store numbering) to the scratch file of every
//! bucket holding one of its rows (at most [`OPEN_BUCKETS`] files at a time:
//! more buckets take more passes over the faces), and when a bucket is
//! loaded its triangles' records are computed again, by the same function
//! on the same positions, and put into their slots. Each row's few slots
//! are then sorted by (column, cotangent bits), which orders the bucket
//! exactly as [`super::weights::sort_half_edges`] would. The store is the
//! same bytes whatever the budget: a row's records are all in one bucket,
//! summed in one order, and the statistics are summed in row order.

use std::io::Read;
use std::path::Path;

use rayon::prelude::*;

use super::budget::Budget;
use super::read::index_out_of_range;
use super::scratch::{Scratch, ScratchArray, SpillWriter, Spilled};
use super::weights::{HalfEdge, RowReducer, TriangleEdges, add_area, triangle_edges};
use super::{ImportError, Place};
use crate::mesh::FaceView;
use crate::progress::Progress;
use crate::store::{self, CsrWriter, StorePaths};
use crate::vocab::{BoundaryPolicy, MeshStats, VertexAreas, WeightScheme};

/// Bucket files written at once.
pub(super) const OPEN_BUCKETS: usize = 256;
/// Blocks of rows that bucket boundaries fall between (at most).
const MAX_BLOCKS: usize = 1 << 20;
/// Faces whose triangles are computed in parallel before they are placed.
const FACE_BATCH: usize = 1 << 15;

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
    /// How each triangle's area is shared among its corners (`geom.mb`).
    pub(super) areas: VertexAreas,
}

/// How the records were bucketed.
#[derive(Debug, Clone, Copy)]
pub(super) struct BucketPlan {
    pub(super) buckets: usize,
    pub(super) passes: usize,
}

/// Rows cut into buckets: bucket `b` has rows `starts[b]..starts[b + 1]`
/// and `sizes[b]` records.
struct Buckets {
    starts: Vec<usize>,
    sizes: Vec<usize>,
    /// Rows per block is `1 << block_shift`; `of_block[k]` is block `k`'s bucket.
    block_shift: u32,
    of_block: Vec<u32>,
}

impl Buckets {
    fn len(&self) -> usize {
        self.sizes.len()
    }

    #[inline]
    fn of_row(&self, row: u32) -> usize {
        self.of_block[(row >> self.block_shift) as usize] as usize
    }
}

/// Calls `f(face, triangles)` for batches of faces with the triangles of
/// their fan triangulations in store numbering, in face order, and reports
/// each batch's faces to `progress`. A corner outside `0..n` is an error
/// naming the face (the first such face, its first such corner, as
/// `read.rs`'s validation).
fn for_each_batch(
    inp: &Input,
    progress: &dyn Progress,
    mut f: impl FnMut(&[[u32; 3]]) -> Result<(), ImportError>,
) -> Result<(), ImportError> {
    let i2s = inp.input_to_store;
    let n = i2s.len();
    let faces = inp.faces;
    let mut tris = Vec::with_capacity(2 * FACE_BATCH);
    for batch in (0..faces.len()).step_by(FACE_BATCH) {
        tris.clear();
        for fi in batch..(batch + FACE_BATCH).min(faces.len()) {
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
                tris.push([c0, i2s[c[k] as usize], i2s[c[k + 1] as usize]]);
            }
        }
        f(&tris)?;
        progress.advance((faces.len() - batch).min(FACE_BATCH) as u64);
    }
    Ok(())
}

/// Counts each row's records into `slot` and cuts the rows into buckets of
/// at most `cap` records (a block of rows with more is a bucket of its own);
/// then turns each row's count into its first slot within its bucket.
fn plan(
    inp: &Input,
    cap: usize,
    slot: &mut [u32],
    progress: &dyn Progress,
) -> Result<Buckets, ImportError> {
    let n = inp.input_to_store.len();
    let mut overflow = None;
    progress.measured("neighbours", inp.faces.len() as u64, "faces");
    for_each_batch(inp, progress, |tris| {
        for &[a, b, c] in tris {
            if a != b && b != c && a != c {
                for v in [a, b, c] {
                    let s = &mut slot[v as usize];
                    match s.checked_add(2) {
                        Some(x) => *s = x,
                        None => overflow = overflow.or(Some(v)),
                    }
                }
            }
        }
        Ok(())
    })?;
    let too_many = |what: String| {
        let msg = format!("{what}: more than 2^32 - 1 half-edges to sort at once");
        ImportError::invalid(inp.source, Place::File, msg)
    };
    if let Some(v) = overflow {
        return Err(too_many(format!("store vertex {v}")));
    }
    let mut block_shift = 0;
    while (n >> block_shift) >= MAX_BLOCKS {
        block_shift += 1;
    }
    let cap = cap.min(u32::MAX as usize) as u64;
    let (mut starts, mut sizes) = (vec![0], Vec::new());
    let mut of_block = Vec::with_capacity((n >> block_shift) + 1);
    let mut held = 0u64;
    for (k, rows) in slot.chunks(1 << block_shift).enumerate() {
        let c: u64 = rows.iter().map(|&x| u64::from(x)).sum();
        if held > 0 && held + c > cap {
            starts.push(k << block_shift);
            sizes.push(held as usize);
            held = 0;
        }
        held += c;
        if held > u64::from(u32::MAX) {
            return Err(too_many(format!(
                "store vertices from {}",
                k << block_shift
            )));
        }
        of_block.push(sizes.len() as u32);
    }
    starts.push(n);
    sizes.push(held as usize);
    for b in 0..sizes.len() {
        let mut at = 0u32;
        for s in &mut slot[starts[b]..starts[b + 1]] {
            (*s, at) = (at, at + *s);
        }
    }
    Ok(Buckets {
        starts,
        sizes,
        block_shift,
        of_block,
    })
}

/// `len` zeroed records, as words: `vec![[0; 2]; len]` is `calloc` (fresh
/// zero pages, no pass writing zeros), viewed as records with [`as_records`].
fn zeroed_records(len: usize) -> Vec<[u64; 2]> {
    vec![[0u64; 2]; len]
}

fn as_records(words: &mut [[u64; 2]]) -> &mut [HalfEdge] {
    bytemuck::cast_slice_mut(words)
}

/// Where one bucket's records go.
enum Sink {
    /// Straight into their slots (the one bucket of an in-memory import).
    Slots(Vec<[u64; 2]>),
    /// The triangles with a row in the bucket (12 bytes, not their 96 bytes
    /// of records: those are computed again when the bucket is loaded).
    File(SpillWriter<[u32; 3]>),
}

/// A filled bucket: records in their slots, or its triangles in a file.
enum Filled {
    Slots(Vec<[u64; 2]>),
    File(Spilled<[u32; 3]>),
}

/// Puts `h` in its row's next slot of `slots` (the row's bucket).
#[inline]
fn place(slots: &mut [HalfEdge], slot: &mut [u32], h: HalfEdge) {
    let s = &mut slot[h.row() as usize];
    slots[*s as usize] = h;
    *s += 1;
}

/// Sorts one row's records by (key, cotangent bits): an insertion sort on
/// 128-bit keys (rows have a dozen records; larger ones use the library sort).
#[inline]
fn sort_row(row: &mut [HalfEdge]) {
    let key = |r: &HalfEdge| (u128::from(r.key) << 64) | u128::from(r.cot.to_bits());
    if row.len() > 32 {
        row.sort_unstable_by_key(key);
        return;
    }
    for i in 1..row.len() {
        let x = row[i];
        let kx = key(&x);
        let mut j = i;
        while j > 0 && key(&row[j - 1]) > kx {
            row[j] = row[j - 1];
            j -= 1;
        }
        row[j] = x;
    }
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
    let cap = budget.sort_items(std::mem::size_of::<HalfEdge>());
    let mut slot_array = ScratchArray::<u32>::zeroed(n, budget, scratch, "row-slots")?;
    let slot = slot_array.as_mut_slice();
    let buckets = plan(inp, cap, slot, progress)?;
    let in_memory = buckets.len() == 1;

    // Pass 2: triangles → records into buckets, areas into geom.mb; a group
    // of at most OPEN_BUCKETS buckets per pass over the faces.
    let mut geom = store::geom_mapped(&paths.geom(), n)?;
    let [vertex_area, cot_row_sum]: [&mut [f64]; 2] =
        geom.sections_mut::<f64>().try_into().expect("two sections");
    let mut filled: Vec<Filled> = Vec::with_capacity(buckets.len());
    let mut degenerate = 0u64;
    let passes = buckets.len().div_ceil(OPEN_BUCKETS);
    progress.measured("weights", (passes * inp.faces.len()) as u64, "faces");
    let mut edges = Vec::new();
    for pass in 0..passes {
        let group = pass * OPEN_BUCKETS..((pass + 1) * OPEN_BUCKETS).min(buckets.len());
        let buffer = budget.file_buffer(group.len());
        let mut sinks: Vec<Sink> = Vec::with_capacity(group.len());
        for b in group.clone() {
            sinks.push(if in_memory {
                Sink::Slots(zeroed_records(buckets.sizes[0]))
            } else {
                let path = scratch.path(&format!("triangles-{b}"));
                Sink::File(SpillWriter::create(path, buffer)?)
            });
        }
        let first = pass == 0;
        for_each_batch(inp, progress, |tris| {
            if in_memory || first {
                tris.par_iter()
                    .map(|&t| triangle_edges(inp.positions, t, inp.areas))
                    .collect_into_vec(&mut edges);
            }
            for (k, &t) in tris.iter().enumerate() {
                let [a, b, c] = t;
                if a == b || b == c || a == c {
                    degenerate += u64::from(first);
                    continue;
                }
                if in_memory || first {
                    let records = match edges[k] {
                        TriangleEdges::Repeated => continue,
                        TriangleEdges::Degenerate(records) => {
                            degenerate += 1;
                            records
                        }
                        TriangleEdges::Proper(records, shares) => {
                            add_area(vertex_area, t, shares);
                            records
                        }
                    };
                    if let [Sink::Slots(slots)] = &mut sinks[..] {
                        let slots = as_records(slots);
                        records.into_iter().for_each(|h| place(slots, slot, h));
                    }
                }
                // A triangle goes once to each bucket holding one of its rows.
                let bs = [buckets.of_row(a), buckets.of_row(b), buckets.of_row(c)];
                for (i, &bk) in bs.iter().enumerate() {
                    if group.contains(&bk)
                        && !bs[..i].contains(&bk)
                        && let Sink::File(w) = &mut sinks[bk - group.start]
                    {
                        w.push(&t)?;
                    }
                }
            }
            Ok(())
        })?;
        for s in sinks {
            filled.push(match s {
                Sink::Slots(v) => Filled::Slots(v),
                Sink::File(w) => Filled::File(w.finish()?),
            });
        }
    }
    drop(edges);
    stats.degenerate_faces = degenerate;

    // Pass 3: bucket after bucket, ordered and reduced in row order.
    progress.measured("operator", n as u64, "vertices");
    let mut rows_done = 0;
    let mut parent = ScratchArray::<u32>::zeroed(n, budget, scratch, "boundary-loops")?;
    let mut reducer = RowReducer::new(
        inp.positions,
        inp.weights,
        inp.boundary,
        parent.as_mut_slice(),
    );
    // Columns and weights wait in memory for their place in the file when
    // the budget holds them (at most 12 bytes per record), else on disk.
    let most = buckets.sizes.iter().sum::<usize>() as u64;
    let side = (!budget.holds(12 * most)).then(|| scratch.dir());
    let mut csr = CsrWriter::create(&paths.csr(), n, side, most as usize)?;
    for (b, bucket) in filled.into_iter().enumerate() {
        let rows = buckets.starts[b]..buckets.starts[b + 1];
        let mut words = match bucket {
            Filled::Slots(v) => v,
            Filled::File(f) => {
                let mut v = zeroed_records(buckets.sizes[b]);
                load(&f, inp, rows.clone(), as_records(&mut v), slot)?;
                f.remove();
                v
            }
        };
        let records = as_records(&mut words);
        let ends = &slot[rows.clone()];
        reducer.reduce_grouped(rows, records, ends, sort_row, |row| {
            cot_row_sum[row.index] = row.cot_row_sum;
            rows_done += 1;
            super::build::report_every(progress, rows_done);
            csr.push_row(row.cols, row.weights)
        })?;
    }
    reducer.finish(stats);
    drop((parent, slot_array));
    csr.commit()?;
    geom.commit()?;
    Ok(BucketPlan {
        buckets: buckets.len(),
        passes,
    })
}

/// Loads a bucket: its triangles' records with a row in `rows` into their
/// slots (the records computed as in pass 2, so with the same bits).
fn load(
    f: &Spilled<[u32; 3]>,
    inp: &Input,
    rows: std::ops::Range<usize>,
    slots: &mut [HalfEdge],
    slot: &mut [u32],
) -> Result<(), ImportError> {
    let mut file = f.open()?;
    let mut tris = vec![[0u32; 3]; 1 << 14];
    let mut edges = Vec::new();
    let mut left = f.len() as usize;
    let mut placed = 0usize;
    while left > 0 {
        let k = left.min(tris.len());
        file.read_exact(bytemuck::cast_slice_mut(&mut tris[..k]))
            .map_err(|e| ImportError::io(f.path(), e))?;
        tris[..k]
            .par_iter()
            .map(|&t| triangle_edges(inp.positions, t, inp.areas))
            .collect_into_vec(&mut edges);
        for e in &edges {
            let (TriangleEdges::Degenerate(records) | TriangleEdges::Proper(records, _)) = *e
            else {
                continue;
            };
            for h in records {
                if rows.contains(&(h.row() as usize)) {
                    place(slots, slot, h);
                    placed += 1;
                }
            }
        }
        left -= k;
    }
    if placed != slots.len() {
        let msg = "internal error: bucket size differs from its count";
        return Err(ImportError::invalid(f.path(), Place::File, msg));
    }
    Ok(())
}
