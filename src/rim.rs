//! Distance along the surface from every vertex to the rim of an open mesh:
//! what decides which vertices of a band lie within its end effects.
//!
//! The rim is the set of vertices on a boundary edge (an edge of exactly one
//! triangle of the fan triangulation, triangles with a repeated corner left
//! out: `MeshStats::boundary_vertices`). Distances are first-order fast
//! marching (Kimmel & Sethian 1998) over the triangles, seeded with 0 on the
//! rim: a vertex takes the smallest of the edge updates `d_u + |uv|` and the
//! planar-front updates of the triangles whose other two corners are final,
//! where the front's direction comes from inside the triangle (otherwise
//! the triangle gives only its edge updates, as in Dijkstra's algorithm).
//! On a flat grid the distance to a straight rim is exact; on irregular
//! meshes it is far closer to the true geodesic than distances along edges,
//! which overestimate by up to 8% (41% on quads) for directions between the
//! edges.
//!
//! Every array of size n lives in a memory-mapped file, unlinked as soon as
//! it is mapped (the kernel frees it when the map goes, crash or not), so
//! anonymous memory does not grow with the mesh: the vertex→triangle
//! incidence (8 bytes per triangle corner), the heap (16 bytes per vertex),
//! the heap positions (8 bytes per vertex). The result is written into a
//! mapped `rim.mb`. The heap orders by (distance, input vertex number), so
//! the distances are the same bits in any store order.
//!
//! Bands need the distance only to compare it with their end-effect
//! distances, half a cut-off: a few edge lengths for the default relax
//! levels. Import follows the front only up to a [`Reach`] of
//! [`IMPORT_REACH_RIM_EDGES`] rim edges (farther vertices get `+inf`, and
//! `rim.mb` records the reach), which at 100M vertices is a thin band along
//! the rim instead of the whole surface: the march is bound by memory
//! latency (each pop lands somewhere new along a front that runs all round
//! the rim), and over the whole surface it is import's longest step at that
//! size. Every update is at least the distance of the vertex it expands
//! from, so vertices come off the heap in order of distance and the
//! distances below the reach are the same bits as those of the whole march.
//! A band whose end effects reach farther makes `bands` compute the whole
//! march once and store it.

use std::path::Path;

use rayon::prelude::*;

use crate::mesh::FaceView;
use crate::prefetch::prefetch;
use crate::store::{self, MappedMut, StoreError};

/// The surface to measure on, in store order; faces in input numbering.
pub struct Surface<'a> {
    pub faces: FaceView<'a>,
    /// The faces' file, named in errors.
    pub faces_path: &'a Path,
    pub input_to_store: &'a [u32],
    pub store_to_input: &'a [u32],
    /// Positions, store order (relative to any origin).
    pub positions: &'a [[f64; 3]],
}

/// What [`rim_distance`] found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RimCounts {
    pub rim_vertices: u64,
    /// Vertices left at `+inf`: with no path to the rim (closed pieces,
    /// isolated vertices), or farther than `reach`.
    pub unreachable: u64,
    /// Distances below this are exact; `+inf` for the whole march.
    pub reach: f64,
}

/// How far [`rim_distance`] follows the front.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reach {
    /// To every vertex a path reaches.
    Whole,
    /// Up to this many times the median length of the rim's edges (rounded
    /// down to three significant bits, so that it does not depend on the
    /// order the lengths are met in).
    RimEdges(f64),
}

/// The reach of the rim distance that import computes, in rim edges: the
/// default 32 relax levels need 9.5 mean edge lengths (half of a cut-off
/// of 3.37 ē √32), and 128 covers relax decompositions of up to about
/// 5,000 levels.
pub const IMPORT_REACH_RIM_EDGES: f64 = 128.0;

/// Fills `out` (n, store order) with each vertex's distance to the rim
/// (`+inf` where none is reachable, or, with [`Reach::RimEdges`], where it
/// is not below the reach), using `scratch` for unlinked mapped work files.
pub fn rim_distance(
    s: &Surface,
    scratch: &Path,
    out: &mut [f64],
    reach: Reach,
) -> Result<RimCounts, StoreError> {
    let n = s.input_to_store.len();
    assert_eq!(out.len(), n, "one distance per vertex");
    let incidence = Incidence::build(s, scratch)?;
    let rim = mark_rim(&incidence, s.positions, out);
    let reach = match (reach, rim.typical_edge()) {
        (Reach::RimEdges(k), Some(edge)) if edge > 0.0 => k * edge,
        _ => f64::INFINITY,
    };
    march(s, &incidence, scratch, out, reach)?;
    let unreachable = out.par_iter().filter(|d| d.is_infinite()).count() as u64;
    Ok(RimCounts {
        rim_vertices: rim.vertices,
        unreachable,
        reach,
    })
}

/// Computes the rim distance of `s` into a new `rim.mb` at `dest` of store
/// `store` (its identity; the file is sealed with its checksum),
/// atomically: written under a temporary name, then renamed.
pub fn write_rim_file(
    s: &Surface,
    scratch: &Path,
    dest: &Path,
    reach: Reach,
    store: u32,
) -> Result<RimCounts, StoreError> {
    let mut pending = compute_rim_file(s, scratch, dest, reach)?;
    let counts = pending.counts;
    pending.file.seal(store);
    pending.commit()?;
    Ok(counts)
}

/// A computed `rim.mb`, still under its temporary name: [`PendingRim::commit`]
/// renames it into place; dropping it removes it.
pub struct PendingRim {
    file: store::MappedSections,
    pub counts: RimCounts,
}

impl PendingRim {
    pub fn commit(self) -> Result<(), StoreError> {
        self.file.commit()
    }
}

/// [`write_rim_file`] without the rename, so that a caller can compute it
/// alongside other work and keep it only if it turns out to be wanted.
pub fn compute_rim_file(
    s: &Surface,
    scratch: &Path,
    dest: &Path,
    reach: Reach,
) -> Result<PendingRim, StoreError> {
    let n = s.input_to_store.len();
    let mut file = store::rim_mapped(dest, n)?;
    let counts = {
        let mut sections = file.sections_mut::<f64>();
        rim_distance(s, scratch, sections[0], reach)?
    };
    file.set_header(store::rim_header(
        n,
        counts.rim_vertices,
        counts.unreachable,
        counts.reach,
    ));
    Ok(PendingRim { file, counts })
}

/// A zeroed array of `count` `T` in a mapped file of `dir`, unlinked at once.
pub(crate) struct ScratchMap {
    map: MappedMut,
    count: usize,
}

impl ScratchMap {
    pub(crate) fn zeroed<T: bytemuck::Pod>(
        dir: &Path,
        what: &str,
        count: usize,
    ) -> Result<ScratchMap, StoreError> {
        let path = dir.join(format!(".{what}.tmp-{}", std::process::id()));
        let _ = std::fs::remove_file(&path);
        // One spare element: maps of length 0 are refused.
        let map = MappedMut::create(&path, (count + 1) * std::mem::size_of::<T>())?;
        let _ = std::fs::remove_file(&path);
        Ok(ScratchMap { map, count })
    }

    pub(crate) fn slice<T: bytemuck::Pod>(&self) -> &[T] {
        &bytemuck::cast_slice(self.map.bytes())[..self.count]
    }

    pub(crate) fn slice_mut<T: bytemuck::Pod>(&mut self) -> &mut [T] {
        &mut bytemuck::cast_slice_mut(self.map.bytes_mut())[..self.count]
    }
}

/// Each vertex's triangles, as the pairs of their other two corners in the
/// triangle's order (so `(v, a, b)` keeps its orientation), in face order.
struct Incidence {
    /// `offsets[v]..offsets[v + 1]` index `pairs`; n + 1 entries.
    offsets: ScratchMap,
    pairs: ScratchMap,
}

impl Incidence {
    fn build(s: &Surface, scratch: &Path) -> Result<Incidence, StoreError> {
        let n = s.input_to_store.len();
        let mut offsets = ScratchMap::zeroed::<u64>(scratch, "rim-offsets", n + 1)?;
        let off = offsets.slice_mut::<u64>();
        for_each_triangle(s, |[a, b, c]| {
            for v in [a, b, c] {
                off[v as usize + 1] += 1;
            }
        })?;
        for v in 0..n {
            off[v + 1] += off[v];
        }
        let mut pairs = ScratchMap::zeroed::<[u32; 2]>(scratch, "rim-pairs", off[n] as usize)?;
        let p = pairs.slice_mut::<[u32; 2]>();
        // offsets[v] is v's next free slot while filling, so it ends as
        // v's end, which is v + 1's start: shifted back below.
        for_each_triangle(s, |[a, b, c]| {
            for (v, pair) in [(a, [b, c]), (b, [c, a]), (c, [a, b])] {
                let slot = &mut off[v as usize];
                p[*slot as usize] = pair;
                *slot += 1;
            }
        })?;
        for v in (1..=n).rev() {
            off[v] = off[v - 1];
        }
        off[0] = 0;
        Ok(Incidence { offsets, pairs })
    }

    #[inline]
    fn row(&self, v: usize) -> &[[u32; 2]] {
        let off = self.offsets.slice::<u64>();
        &self.pairs.slice::<[u32; 2]>()[off[v] as usize..off[v + 1] as usize]
    }

    /// Whether edge (u, w) lies in exactly one triangle.
    fn is_boundary_edge(&self, u: usize, w: u32) -> bool {
        self.row(u)
            .iter()
            .filter(|[a, b]| *a == w || *b == w)
            .count()
            == 1
    }
}

/// Calls `f` with every triangle of the fan triangulation in store
/// numbering, in face order, leaving out those with a repeated corner (as
/// the operator does); a corner outside the vertices is an error naming the
/// face.
fn for_each_triangle(s: &Surface, mut f: impl FnMut([u32; 3])) -> Result<(), StoreError> {
    let i2s = s.input_to_store;
    let n = i2s.len();
    let mut bad = None;
    s.faces.for_each_triangle(|face, t| {
        if bad.is_some() {
            return;
        }
        if let Some(&v) = t.iter().find(|&&v| v as usize >= n) {
            bad = Some((face, v));
            return;
        }
        let [a, b, c] = t.map(|v| i2s[v as usize]);
        if a != b && b != c && a != c {
            f([a, b, c]);
        }
    });
    match bad {
        None => Ok(()),
        Some((face, v)) => Err(StoreError::Corrupt {
            path: s.faces_path.to_path_buf(),
            msg: format!("face {face}: corner {v} is not one of the {n} vertices"),
        }),
    }
}

/// Bins of boundary edge lengths: the f64 bits above the low 49, i.e. the
/// exponent and the top three mantissa bits (lengths are positive).
const LENGTH_BIN_SHIFT: u32 = 49;
const LENGTH_BINS: usize = 1 << (63 - LENGTH_BIN_SHIFT);

/// The rim [`mark_rim`] found.
struct Rim {
    vertices: u64,
    /// Boundary edge lengths, each counted from both ends, binned: integer
    /// counts, so the same for any store order and thread count.
    lengths: Vec<u64>,
}

impl Rim {
    fn new() -> Rim {
        Rim {
            vertices: 0,
            lengths: vec![0; LENGTH_BINS],
        }
    }

    /// The median boundary edge length, rounded down to its bin (three
    /// significant bits); `None` without boundary edges.
    fn typical_edge(&self) -> Option<f64> {
        let total: u64 = self.lengths.iter().sum();
        let mut seen = 0;
        let bin = self.lengths.iter().position(|&count| {
            seen += count;
            total > 0 && 2 * seen >= total
        })?;
        Some(f64::from_bits((bin as u64) << LENGTH_BIN_SHIFT))
    }
}

/// Sets `out` to 0 on the rim and `+inf` elsewhere.
fn mark_rim(inc: &Incidence, pos: &[[f64; 3]], out: &mut [f64]) -> Rim {
    const ROWS: usize = 1 << 14;
    out.par_chunks_mut(ROWS)
        .enumerate()
        .fold(Rim::new, |mut rim, (c, chunk)| {
            let mut corners: Vec<u32> = Vec::new();
            for (k, d) in chunk.iter_mut().enumerate() {
                let v = c * ROWS + k;
                corners.clear();
                corners.extend(inc.row(v).iter().flatten());
                corners.sort_unstable();
                // A neighbour met in exactly one triangle is across a
                // boundary edge.
                let mut on_rim = false;
                for run in corners.chunk_by(|a, b| a == b).filter(|run| run.len() == 1) {
                    let e = sub(pos[run[0] as usize], pos[v]);
                    let bits = dot(e, e).sqrt().to_bits() >> LENGTH_BIN_SHIFT;
                    // NaN or infinite lengths (damaged positions) go to the
                    // last bin.
                    rim.lengths[(bits as usize).min(LENGTH_BINS - 1)] += 1;
                    on_rim = true;
                }
                *d = if on_rim { 0.0 } else { f64::INFINITY };
                rim.vertices += u64::from(on_rim);
            }
            rim
        })
        .reduce(Rim::new, |mut a, b| {
            a.vertices += b.vertices;
            for (x, y) in a.lengths.iter_mut().zip(&b.lengths) {
                *x += y;
            }
            a
        })
}

/// A queued vertex: ordered by distance, then input number.
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct Queued {
    d: f64,
    input: u32,
    vertex: u32,
}

impl Queued {
    #[inline]
    fn before(&self, o: &Queued) -> bool {
        self.d < o.d || (self.d == o.d && self.input < o.input)
    }
}

/// `slot[v]`: 0 never queued, `k + 1` at heap index k, [`DONE`] final.
const DONE: u64 = u64::MAX;

/// A binary min-heap with decrease-key over mapped arrays.
struct Heap<'a> {
    items: &'a mut [Queued],
    slot: &'a mut [u64],
    len: usize,
}

impl Heap<'_> {
    fn push_or_decrease(&mut self, q: Queued) {
        let v = q.vertex as usize;
        let at = match self.slot[v] {
            0 => {
                self.len += 1;
                self.len - 1
            }
            k => k as usize - 1,
        };
        self.items[at] = q;
        self.up(at);
    }

    fn pop(&mut self) -> Option<Queued> {
        if self.len == 0 {
            return None;
        }
        let top = self.items[0];
        self.len -= 1;
        if self.len > 0 {
            self.items[0] = self.items[self.len];
            self.down(0);
        }
        self.slot[top.vertex as usize] = DONE;
        Some(top)
    }

    fn place(&mut self, at: usize, q: Queued) {
        self.items[at] = q;
        self.slot[q.vertex as usize] = at as u64 + 1;
    }

    fn up(&mut self, mut at: usize) {
        let q = self.items[at];
        while at > 0 {
            let parent = (at - 1) / 2;
            if !q.before(&self.items[parent]) {
                break;
            }
            let p = self.items[parent];
            self.place(at, p);
            at = parent;
        }
        self.place(at, q);
    }

    fn down(&mut self, mut at: usize) {
        let q = self.items[at];
        loop {
            let l = 2 * at + 1;
            if l >= self.len {
                break;
            }
            let r = l + 1;
            let c = if r < self.len && self.items[r].before(&self.items[l]) {
                r
            } else {
                l
            };
            if !self.items[c].before(&q) {
                break;
            }
            let child = self.items[c];
            self.place(at, child);
            at = c;
        }
        self.place(at, q);
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The distance at `pv` of the planar front through (`pu`, `du`) and
/// (`pw`, `dw`), if the front reaches `pv` from inside the triangle and no
/// earlier than both corners.
fn planar_update(pv: [f64; 3], pu: [f64; 3], du: f64, pw: [f64; 3], dw: f64) -> Option<f64> {
    let (e1, e2) = (sub(pu, pv), sub(pw, pv));
    let (q11, q22, q12) = (dot(e1, e1), dot(e2, e2), dot(e1, e2));
    let det = q11 * q22 - q12 * q12;
    // Written to be true for NaN too.
    if det.is_nan() || det <= 1e-12 * q11 * q22 {
        return None;
    }
    // With d linear on the triangle and |∇d| = 1, s = d_v − d_u solves
    // |uw|² s² − 2 (q11 − q12) t s + (q11 t² − det) = 0, t = d_w − d_u
    // (shifted by d_u so that large distances lose no precision).
    let t = dw - du;
    let a = q11 + q22 - 2.0 * q12;
    let b = (q11 - q12) * t;
    let disc = b * b - a * (q11 * t * t - det);
    if disc.is_nan() || disc < 0.0 || a <= 0.0 {
        return None;
    }
    let sv = (b + disc.sqrt()) / a;
    if sv < 0.0 || sv < t {
        return None;
    }
    // The gradient is E·c with Q c = (−s, t − s): the front comes from
    // inside the triangle when −∇d lies in the cone of e1 and e2, c ≤ 0.
    let (d1, d2) = (-sv, t - sv);
    let c1 = q22 * d1 - q12 * d2;
    let c2 = q11 * d2 - q12 * d1;
    (c1 <= 0.0 && c2 <= 0.0).then_some(du + sv)
}

/// Asks the cache for vertex `v`'s incidence row and position (a hint: it
/// changes no result).
#[inline]
fn prefetch_row(inc: &Incidence, pos: &[[f64; 3]], v: usize) {
    if let Some(&start) = inc.offsets.slice::<u64>().get(v) {
        prefetch(inc.pairs.slice::<[u32; 2]>(), start as usize);
        prefetch(pos, v);
    }
}

/// Fast marching from the rim (`out` is 0 there, `+inf` elsewhere), until
/// the next vertex is `reach` or farther; those not final then get `+inf`.
fn march(
    s: &Surface,
    inc: &Incidence,
    scratch: &Path,
    out: &mut [f64],
    reach: f64,
) -> Result<(), StoreError> {
    let n = out.len();
    let mut items = ScratchMap::zeroed::<Queued>(scratch, "rim-heap", n)?;
    let mut slot = ScratchMap::zeroed::<u64>(scratch, "rim-slots", n)?;
    let mut heap = Heap {
        items: items.slice_mut(),
        slot: slot.slice_mut(),
        len: 0,
    };
    let (pos, s2i) = (s.positions, s.store_to_input);
    for (v, &d) in out.iter().enumerate() {
        if d == 0.0 {
            heap.push_or_decrease(Queued {
                d,
                input: s2i[v],
                vertex: v as u32,
            });
        }
    }
    while let Some(top) = heap.pop() {
        // Vertices come off in order of distance (no update is below the
        // distance it expands from): all the rest are at least as far.
        if top.d >= reach {
            break;
        }
        // The next pops are likely the new top and its children, anywhere
        // in the store along the front: their rows are fetched now, while
        // this one is processed, since the march waits on memory, not on
        // arithmetic. Fetching for the top 7 was no better than the top 3.
        for q in &heap.items[..heap.len.min(3)] {
            prefetch_row(inc, pos, q.vertex as usize);
        }
        let u = top.vertex as usize;
        let (pu, du) = (pos[u], top.d);
        for &[a, b] in inc.row(u) {
            for (v, w) in [(a, b), (b, a)] {
                let (vi, wi) = (v as usize, w as usize);
                if heap.slot[vi] == DONE {
                    continue;
                }
                let pv = pos[vi];
                let e = sub(pv, pu);
                let mut d = du + dot(e, e).sqrt();
                if heap.slot[wi] == DONE {
                    let dw = out[wi];
                    // Two rim corners make a front only along a boundary
                    // edge; across the inside of a narrow part they would
                    // pretend the whole edge between them is rim.
                    if (du > 0.0 || dw > 0.0 || inc.is_boundary_edge(u, w))
                        && let Some(p) = planar_update(pv, pu, du, pos[wi], dw)
                    {
                        d = d.min(p);
                    }
                }
                if d < out[vi] {
                    out[vi] = d;
                    heap.push_or_decrease(Queued {
                        d,
                        input: s2i[vi],
                        vertex: v,
                    });
                }
            }
        }
    }
    if reach.is_finite() {
        for (d, &at) in out.iter_mut().zip(heap.slot.iter()) {
            if at != DONE || *d >= reach {
                *d = f64::INFINITY;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::FaceBuf;

    /// A `g × g` grid of spacing `h` in the plane, cells split along
    /// alternating diagonals; optionally jittered inside (rim kept straight).
    fn grid(g: usize, h: f64, jitter: f64) -> (Vec<[f64; 3]>, FaceBuf) {
        let mut next = crate::testing::xorshift(0x9e3779b97f4a7c15);
        let mut rnd = || (next() >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        let mut p = Vec::new();
        for j in 0..g {
            for i in 0..g {
                let inside = i > 0 && j > 0 && i < g - 1 && j < g - 1;
                let (jx, jy) = if inside {
                    (jitter * rnd(), jitter * rnd())
                } else {
                    (0.0, 0.0)
                };
                p.push([(i as f64 + jx) * h, (j as f64 + jy) * h, 0.0]);
            }
        }
        let mut f = FaceBuf::new();
        let v = |i: usize, j: usize| (j * g + i) as u32;
        for j in 0..g - 1 {
            for i in 0..g - 1 {
                if (i + j) % 2 == 0 {
                    f.push(&[v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                    f.push(&[v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
                } else {
                    f.push(&[v(i, j), v(i + 1, j), v(i, j + 1)]);
                    f.push(&[v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)]);
                }
            }
        }
        (p, f)
    }

    fn distances(p: &[[f64; 3]], f: &FaceBuf, order: &[u32]) -> (Vec<f64>, RimCounts) {
        distances_within(p, f, order, Reach::Whole)
    }

    fn distances_within(
        p: &[[f64; 3]],
        f: &FaceBuf,
        order: &[u32],
        reach: Reach,
    ) -> (Vec<f64>, RimCounts) {
        // order: store_to_input.
        let n = p.len();
        let mut i2s = vec![0u32; n];
        for (s, &i) in order.iter().enumerate() {
            i2s[i as usize] = s as u32;
        }
        let sp: Vec<[f64; 3]> = order.iter().map(|&i| p[i as usize]).collect();
        let dir = tempfile::tempdir().unwrap();
        let mut out = vec![0.0; n];
        let c = rim_distance(
            &Surface {
                faces: f.view(),
                faces_path: Path::new("test"),
                input_to_store: &i2s,
                store_to_input: order,
                positions: &sp,
            },
            dir.path(),
            &mut out,
            reach,
        )
        .unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        // Back to input order.
        let mut back = vec![0.0; n];
        for (s, &i) in order.iter().enumerate() {
            back[i as usize] = out[s];
        }
        (back, c)
    }

    /// Distance to the rim of the square [0, L]²: to its nearest side.
    fn to_square(p: [f64; 3], l: f64) -> f64 {
        p[0].min(p[1]).min(l - p[0]).min(l - p[1])
    }

    #[test]
    fn a_flat_grid_gets_its_distance_to_the_nearest_side() {
        let (g, h) = (41, 0.5);
        let (p, f) = grid(g, h, 0.0);
        let identity: Vec<u32> = (0..p.len() as u32).collect();
        let (d, c) = distances(&p, &f, &identity);
        assert_eq!(c.rim_vertices, 4 * (g as u64 - 1));
        assert_eq!(c.unreachable, 0);
        let l = (g - 1) as f64 * h;
        let worst = p
            .iter()
            .zip(&d)
            .map(|(&q, &got)| (got - to_square(q, l)).abs())
            .fold(0.0, f64::max);
        // Off the corners' diagonals every vertex is exact; where the
        // fronts of two sides meet the error stays within a third of a cell.
        assert!(worst < 0.34 * h, "worst error {worst}");
        let exact = p
            .iter()
            .zip(&d)
            .filter(|(q, got)| (*got - to_square(**q, l)).abs() < 1e-12)
            .count();
        assert!(exact as f64 > 0.9 * p.len() as f64, "{exact} exact");
    }

    #[test]
    fn a_reach_keeps_the_bits_below_it_and_puts_the_rest_at_infinity() {
        // Jittered, so distances are irregular, in a shuffled store order.
        let (g, h) = (61, 0.5);
        let (p, f) = grid(g, h, 0.6);
        let n = p.len();
        let mut next = crate::testing::xorshift(7);
        let mut order: Vec<u32> = (0..n as u32).collect();
        for i in (1..n).rev() {
            order.swap(i, (next() % (i as u64 + 1)) as usize);
        }
        let (whole, cw) = distances(&p, &f, &order);
        assert_eq!(cw.reach, f64::INFINITY);
        let (near, cn) = distances_within(&p, &f, &order, Reach::RimEdges(6.0));
        // The rim is straight and unjittered: its edges are h long.
        assert!((cn.reach - 6.0 * h).abs() < 1e-12, "reach {}", cn.reach);
        assert_eq!(cn.rim_vertices, cw.rim_vertices);
        let mut below = 0;
        for (w, c) in whole.iter().zip(&near) {
            if *w < cn.reach {
                assert_eq!(w.to_bits(), c.to_bits());
                below += 1;
            } else {
                assert_eq!(*c, f64::INFINITY);
            }
        }
        assert_eq!(cn.unreachable, (n - below) as u64);
        // A band of about 6 cells along each side of a 60-cell square.
        assert!(
            below > n / 4 && below < n / 2,
            "{below} of {n} below the reach"
        );
        // A reach beyond the farthest vertex is the whole march.
        let (far, cf) = distances_within(&p, &f, &order, Reach::RimEdges(1000.0));
        assert_eq!(cf.unreachable, 0);
        assert!(
            far.iter()
                .zip(&whole)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }

    /// Shortest paths along the edges from the rim (Dijkstra in memory):
    /// what the marching improves on.
    fn along_edges(p: &[[f64; 3]], f: &FaceBuf, rim: &[f64]) -> Vec<f64> {
        use std::cmp::Reverse;
        let mut nbrs = vec![Vec::new(); p.len()];
        f.view().for_each_triangle(|_, [a, b, c]| {
            for (u, v) in [(a, b), (b, c), (c, a)] {
                nbrs[u as usize].push(v as usize);
                nbrs[v as usize].push(u as usize);
            }
        });
        let mut d: Vec<f64> = rim
            .iter()
            .map(|&r| if r == 0.0 { 0.0 } else { f64::INFINITY })
            .collect();
        let mut q: std::collections::BinaryHeap<_> = (0..p.len())
            .filter(|&v| d[v] == 0.0)
            .map(|v| Reverse((0u64, v)))
            .collect();
        while let Some(Reverse((bits, u))) = q.pop() {
            if f64::from_bits(bits) > d[u] {
                continue;
            }
            for &v in &nbrs[u] {
                let e = sub(p[v], p[u]);
                let c = d[u] + dot(e, e).sqrt();
                if c < d[v] {
                    d[v] = c;
                    q.push(Reverse((c.to_bits(), v)));
                }
            }
        }
        d
    }

    #[test]
    fn marching_beats_distances_along_edges_on_an_irregular_patch() {
        let (g, h) = (61, 1.0);
        let (p, f) = grid(g, h, 0.6);
        let identity: Vec<u32> = (0..p.len() as u32).collect();
        let (d, _) = distances(&p, &f, &identity);
        let edges = along_edges(&p, &f, &d);
        let l = (g - 1) as f64 * h;
        // Relative errors away from the rim and from the corners' diagonals
        // (where the fronts of two sides meet).
        let (mut sum, mut sum_edges, mut worst, mut k) = (0.0, 0.0, 0.0f64, 0);
        for ((q, &got), &e) in p.iter().zip(&d).zip(&edges) {
            let want = to_square(*q, l);
            let mut s = [q[0], q[1], l - q[0], l - q[1]];
            s.sort_by(f64::total_cmp);
            if want > 5.0 * h && s[1] - want > 2.0 * h {
                let rel = (got - want).abs() / want;
                worst = worst.max(rel);
                sum += rel;
                sum_edges += (e - want).abs() / want;
                k += 1;
            }
        }
        let (mean, mean_edges) = (sum / k as f64, sum_edges / k as f64);
        assert!(mean < 0.01 && worst < 0.06, "mean {mean}, worst {worst}");
        assert!(
            mean_edges > 3.0 * mean,
            "along edges {mean_edges}, marching {mean}"
        );
    }

    #[test]
    fn store_order_changes_no_bit_and_closed_pieces_are_unreachable() {
        let (p, mut f) = grid(9, 1.0, 0.3);
        // A closed tetrahedron beside it, and an isolated vertex.
        let base = p.len() as u32;
        let mut p = p;
        p.extend([
            [20.0, 0.0, 0.0],
            [21.0, 0.0, 0.0],
            [20.0, 1.0, 0.0],
            [20.0, 0.0, 1.0],
            [30.0, 0.0, 0.0],
        ]);
        for t in [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]] {
            f.push(&t.map(|k| base + k));
        }
        let identity: Vec<u32> = (0..p.len() as u32).collect();
        let (a, ca) = distances(&p, &f, &identity);
        let reversed: Vec<u32> = (0..p.len() as u32).rev().collect();
        let (b, cb) = distances(&p, &f, &reversed);
        assert_eq!(ca, cb);
        assert_eq!(ca.unreachable, 5);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(a[base as usize..].iter().all(|d| d.is_infinite()));
        assert!(a[..base as usize].iter().all(|d| d.is_finite()));
    }

    #[test]
    fn a_bad_corner_is_an_error_naming_the_face() {
        let mut f = FaceBuf::new();
        f.push(&[0, 1, 2]);
        f.push(&[0, 2, 7]);
        let p = vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let order = [0u32, 1, 2];
        let dir = tempfile::tempdir().unwrap();
        let mut out = vec![0.0; 3];
        let e = rim_distance(
            &Surface {
                faces: f.view(),
                faces_path: Path::new("faces.mb"),
                input_to_store: &order,
                store_to_input: &order,
                positions: &p,
            },
            dir.path(),
            &mut out,
            Reach::Whole,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("faces.mb") && e.contains("face 1"), "{e}");
    }
}
