//! The relaxation operator of eq. (5)–(6) as a CSR: cotangent (or uniform)
//! edge weights, clamped, row-normalised, with the boundary policy applied.
//!
//! Built from half-edge records sorted by (row, column), so that the same code
//! serves an in-memory sort and a bucketed external one: every record of a row
//! is reduced together, in a fixed order, whatever produced them. The
//! reduction runs over row ranges ([`RowReducer`]); a bucket of the external
//! sort is one range, an in-memory import one range of all rows.

use std::ops::Range;

use rayon::prelude::*;

use crate::vocab::{BoundaryPolicy, MeshStats, VertexAreas, WeightScheme};

/// One directed edge (i → j) seen in one triangle, carrying the cotangent of
/// the triangle's angle opposite the edge (0 for a degenerate triangle).
/// Laid out as two little-endian words so that buckets of them can be
/// spilled to disk as they are.
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct HalfEdge {
    pub key: u64,
    pub cot: f64,
}

impl HalfEdge {
    fn new(i: u32, j: u32, cot: f64) -> Self {
        HalfEdge {
            key: ((i as u64) << 32) | j as u64,
            cot,
        }
    }
    pub fn row(&self) -> u32 {
        (self.key >> 32) as u32
    }
    pub fn col(&self) -> u32 {
        self.key as u32
    }
}

/// The operator and per-vertex geometry, store order.
pub struct Operator {
    pub row_ptr: Vec<u64>,
    pub cols: Vec<u32>,
    pub weights: Vec<f64>,
    /// The shares of the incident non-degenerate triangles' areas
    /// ([`crate::geometry::corner_areas`]).
    pub vertex_area: Vec<f64>,
    /// Σ of the clamped cotangent edge weights of the row (before
    /// normalisation); 0 where the row fell back or has no edges.
    pub cot_row_sum: Vec<f64>,
}

/// Relative size below which a triangle's doubled area |u × v| counts as zero.
const DEGENERATE_REL: f64 = 1e-14;
/// A clamped row whose weights sum to less than this is treated as having no
/// usable weight (cotangents are dimensionless, typical sums are O(1)).
const MIN_ROW_SUM: f64 = 1e-12;

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// What the operator and the vertex areas need of a triangle (a, b, c).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangleShape {
    /// Cotangents of the angles at a, b and c.
    pub cots: [f64; 3],
    pub area: f64,
    /// Squared lengths of the edges opposite a, b and c.
    pub sq_edges: [f64; 3],
}

/// The triangle's cotangents, area and edges; `None` when it is degenerate
/// (zero area or repeated corner).
pub fn triangle_shape(pa: [f64; 3], pb: [f64; 3], pc: [f64; 3]) -> Option<TriangleShape> {
    let (ab, ac, bc) = (sub(pb, pa), sub(pc, pa), sub(pc, pb));
    let twice_area = norm(cross(ab, ac));
    let (ab2, ac2) = (dot(ab, ab), dot(ac, ac));
    let scale = ab2.sqrt() * ac2.sqrt();
    // Written to be true for NaN too.
    if twice_area.is_nan() || twice_area <= DEGENERATE_REL * scale {
        return None;
    }
    // cot of the angle between u and v is (u·v) / |u × v|, and |u × v| is
    // twice the area for every corner.
    let cot_a = dot(ab, ac) / twice_area;
    let cot_b = dot(sub(pa, pb), bc) / twice_area;
    let cot_c = dot(sub(pa, pc), sub(pb, pc)) / twice_area;
    Some(TriangleShape {
        cots: [cot_a, cot_b, cot_c],
        area: 0.5 * twice_area,
        sq_edges: [dot(bc, bc), ac2, ab2],
    })
}

/// What one triangle contributes to the operator.
#[derive(Debug, Clone, Copy)]
pub enum TriangleEdges {
    /// A repeated corner: nothing (counted as degenerate).
    Repeated,
    /// Zero area: its edges (adjacency) with zero cotangents, no area
    /// (counted as degenerate).
    Degenerate([HalfEdge; 6]),
    /// Its six half-edges and its area's shares at its corners.
    Proper([HalfEdge; 6], [f64; 3]),
}

/// The half-edges of triangle `[a, b, c]` (two per edge, one each way; rows
/// a, b and c get two each) and its area's shares at a, b and c.
pub fn triangle_edges(
    positions: &[[f64; 3]],
    [a, b, c]: [u32; 3],
    areas: VertexAreas,
) -> TriangleEdges {
    if a == b || b == c || a == c {
        return TriangleEdges::Repeated;
    }
    let (pa, pb, pc) = (
        positions[a as usize],
        positions[b as usize],
        positions[c as usize],
    );
    let shape = triangle_shape(pa, pb, pc);
    let cots = shape.map_or([0.0; 3], |t| t.cots);
    // The angle at a is opposite edge (b, c), and so on.
    let e = [(b, c, cots[0]), (c, a, cots[1]), (a, b, cots[2])];
    let out = [
        HalfEdge::new(e[0].0, e[0].1, e[0].2),
        HalfEdge::new(e[0].1, e[0].0, e[0].2),
        HalfEdge::new(e[1].0, e[1].1, e[1].2),
        HalfEdge::new(e[1].1, e[1].0, e[1].2),
        HalfEdge::new(e[2].0, e[2].1, e[2].2),
        HalfEdge::new(e[2].1, e[2].0, e[2].2),
    ];
    match shape {
        Some(t) => TriangleEdges::Proper(
            out,
            crate::geometry::corner_areas(areas, t.area, t.cots, t.sq_edges),
        ),
        None => TriangleEdges::Degenerate(out),
    }
}

/// Adds a triangle's area shares to its corners' vertex areas.
#[inline]
pub fn add_area(vertex_area: &mut [f64], corners: [u32; 3], shares: [f64; 3]) {
    for (v, share) in corners.into_iter().zip(shares) {
        vertex_area[v as usize] += share;
    }
}

/// Emits the half-edges of every triangle and accumulates vertex areas.
/// Triangles with a repeated corner add nothing but count as degenerate;
/// zero-area triangles keep their edges (adjacency) with zero cotangents.
pub fn half_edges(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    areas: VertexAreas,
    vertex_area: &mut [f64],
) -> (Vec<HalfEdge>, u64) {
    let mut out = Vec::with_capacity(triangles.len() * 6);
    let mut degenerate = 0u64;
    for &t in triangles {
        match triangle_edges(positions, t, areas) {
            TriangleEdges::Repeated => degenerate += 1,
            TriangleEdges::Degenerate(e) => {
                degenerate += 1;
                out.extend_from_slice(&e);
            }
            TriangleEdges::Proper(e, shares) => {
                add_area(vertex_area, t, shares);
                out.extend_from_slice(&e);
            }
        }
    }
    (out, degenerate)
}

/// Sorts records into (row, column) order; ties broken by the cotangent's
/// bits so that sums over non-manifold edges are reproducible.
pub fn sort_half_edges(records: &mut [HalfEdge]) {
    records.par_sort_unstable_by_key(|r| (r.key, r.cot.to_bits()));
}

/// Reduces sorted half-edges into the operator's rows (all rows in one range).
pub fn build_operator(
    positions: &[[f64; 3]],
    sorted: &[HalfEdge],
    vertex_area: Vec<f64>,
    scheme: WeightScheme,
    boundary: BoundaryPolicy,
    stats: &mut MeshStats,
) -> Operator {
    let n = positions.len();
    let mut parent = vec![0u32; n];
    let mut op = Operator {
        row_ptr: Vec::with_capacity(n + 1),
        cols: Vec::with_capacity(sorted.len() / 2),
        weights: Vec::with_capacity(sorted.len() / 2),
        vertex_area,
        cot_row_sum: Vec::with_capacity(n),
    };
    op.row_ptr.push(0);
    let mut r = RowReducer::new(positions, scheme, boundary, &mut parent);
    let done: Result<(), std::convert::Infallible> = r.reduce(0..n, sorted, |row| {
        op.cols.extend_from_slice(row.cols);
        op.weights.extend_from_slice(row.weights);
        op.row_ptr.push(op.cols.len() as u64);
        op.cot_row_sum.push(row.cot_row_sum);
        Ok(())
    });
    let Ok(()) = done;
    r.finish(stats);
    op
}

/// One reduced row of the operator.
pub struct Row<'r> {
    pub index: usize,
    pub cols: &'r [u32],
    pub weights: &'r [f64],
    /// See [`Operator::cot_row_sum`].
    pub cot_row_sum: f64,
}

/// Unique neighbours of a row with summed cotangent and face count.
struct Entry {
    col: u32,
    cot: f64,
    faces: u32,
}

/// What a run of rows reduces to, before it is merged in row order: the
/// rows, their counts, and the order-sensitive parts of the statistics (edge
/// lengths in the order they are summed, boundary edges).
#[derive(Default)]
struct Reduced {
    first_row: usize,
    lens: Vec<u32>,
    cols: Vec<u32>,
    weights: Vec<f64>,
    cot_row_sum: Vec<f64>,
    counts: MeshStats,
    edge_lengths: Vec<f64>,
    boundary_edges: Vec<(u32, u32)>,
}

/// The rule of the operator: reduces rows `rows` from `sorted` (exactly
/// these rows' records, sorted by [`sort_half_edges`]) into `out`.
fn reduce_rows(
    positions: &[[f64; 3]],
    scheme: WeightScheme,
    boundary: BoundaryPolicy,
    rows: Range<usize>,
    sorted: &[HalfEdge],
    out: &mut Reduced,
) {
    debug_assert!(sorted.iter().all(|r| rows.contains(&(r.row() as usize))));
    out.first_row = rows.start;
    let stats = &mut out.counts;
    let mut entries: Vec<Entry> = Vec::new();
    let mut at = 0usize;
    for i in rows {
        entries.clear();
        while at < sorted.len() && sorted[at].row() as usize == i {
            let col = sorted[at].col();
            let mut e = Entry {
                col,
                cot: 0.0,
                faces: 0,
            };
            while at < sorted.len() && sorted[at].row() as usize == i && sorted[at].col() == col {
                e.cot += sorted[at].cot;
                e.faces += 1;
                at += 1;
            }
            entries.push(e);
        }
        let pi = positions[i];
        for e in entries.iter() {
            if (e.col as usize) > i {
                stats.edges += 1;
                out.edge_lengths
                    .push(norm(sub(positions[e.col as usize], pi)));
                if e.faces == 1 {
                    stats.boundary_edges += 1;
                    out.boundary_edges.push((i as u32, e.col));
                }
                if e.faces > 2 {
                    stats.nonmanifold_edges += 1;
                }
                if scheme == WeightScheme::Cotan && e.cot < 0.0 {
                    stats.clamped_weights += 1;
                }
            }
        }
        let start = out.cols.len();
        let (cols, weights) = (&mut out.cols, &mut out.weights);
        if entries.is_empty() {
            stats.isolated_vertices += 1;
            out.lens.push(0);
            out.cot_row_sum.push(0.0);
            continue;
        }
        let on_boundary = entries.iter().any(|e| e.faces == 1);
        if on_boundary {
            stats.boundary_vertices += 1;
        }
        match (on_boundary, boundary) {
            (true, BoundaryPolicy::Fixed) => {}
            (true, BoundaryPolicy::Rim) => {
                for e in entries.iter().filter(|e| e.faces == 1) {
                    let len = norm(sub(positions[e.col as usize], pi));
                    cols.push(e.col);
                    weights.push(if len > 0.0 { 1.0 / len } else { 0.0 });
                }
            }
            _ => {
                for e in entries.iter() {
                    let w = match scheme {
                        WeightScheme::Cotan => e.cot.max(0.0),
                        WeightScheme::Uniform => 1.0,
                    };
                    cols.push(e.col);
                    weights.push(w);
                }
            }
        }
        let mut cot_row_sum = 0.0;
        let row = &mut weights[start..];
        let sum: f64 = row.iter().sum();
        if !row.is_empty() {
            if sum < MIN_ROW_SUM {
                stats.fallback_rows += 1;
                let u = 1.0 / row.len() as f64;
                row.iter_mut().for_each(|w| *w = u);
            } else {
                if scheme == WeightScheme::Cotan
                    && !(on_boundary && boundary == BoundaryPolicy::Rim)
                {
                    cot_row_sum = sum;
                }
                row.iter_mut().for_each(|w| *w /= sum);
            }
        }
        // Entries with zero weight change nothing; dropping them saves
        // bandwidth on every level (grid diagonals have cot 90° = 0).
        let mut keep = start;
        for k in start..cols.len() {
            if weights[k] != 0.0 {
                cols[keep] = cols[k];
                weights[keep] = weights[k];
                keep += 1;
            }
        }
        cols.truncate(keep);
        weights.truncate(keep);
        stats.nonzeros += (keep - start) as u64;
        out.lens.push((keep - start) as u32);
        out.cot_row_sum.push(cot_row_sum);
    }
}

/// Reduces sorted half-edges row range after row range, in row order, into
/// rows of the operator, keeping the statistics (and their summation order)
/// as one pass over all rows would. Rows are reduced in parallel runs whose
/// results are merged in row order, so the result does not depend on the
/// threads or on how the rows were cut into ranges.
pub struct RowReducer<'a> {
    positions: &'a [[f64; 3]],
    scheme: WeightScheme,
    boundary: BoundaryPolicy,
    loops: BoundaryLoops<'a>,
    next_row: usize,
    counts: MeshStats,
    edge_len_sum: f64,
}

/// Records per run of rows reduced by one task.
const RUN_RECORDS: usize = 1 << 14;

impl<'a> RowReducer<'a> {
    /// `parent`: `n` zeroed words for the boundary-loop union-find (in
    /// memory or a mapped scratch file; only boundary vertices are touched).
    pub fn new(
        positions: &'a [[f64; 3]],
        scheme: WeightScheme,
        boundary: BoundaryPolicy,
        parent: &'a mut [u32],
    ) -> RowReducer<'a> {
        RowReducer {
            positions,
            scheme,
            boundary,
            loops: BoundaryLoops { parent, loops: 0 },
            next_row: 0,
            counts: MeshStats::default(),
            edge_len_sum: 0.0,
        }
    }

    /// Reduces rows `rows` (the next ones: ranges come in order and cover
    /// all rows) from `sorted`, which holds exactly these rows' records
    /// sorted by [`sort_half_edges`] (at most 2^32 - 1 of them); calls `out`
    /// with each row in order.
    pub fn reduce<E>(
        &mut self,
        rows: Range<usize>,
        sorted: &[HalfEdge],
        out: impl FnMut(Row<'_>) -> Result<(), E>,
    ) -> Result<(), E> {
        let mut ends = Vec::with_capacity(rows.len());
        let mut at = 0;
        for i in rows.clone() {
            at += sorted[at..].partition_point(|r| r.row() as usize == i);
            ends.push(at as u32);
        }
        // A copy (this entry point serves in-memory callers and tests).
        let mut records = sorted.to_vec();
        self.reduce_grouped(rows, &mut records, &ends, |_| {}, out)
    }

    /// As [`RowReducer::reduce`], from records grouped by row, row `r`'s
    /// ending at `ends[r - rows.start]`, each row put in order by `order_row`
    /// first (in parallel, with the reduction).
    pub fn reduce_grouped<E>(
        &mut self,
        rows: Range<usize>,
        grouped: &mut [HalfEdge],
        ends: &[u32],
        order_row: impl Fn(&mut [HalfEdge]) + Sync,
        mut out: impl FnMut(Row<'_>) -> Result<(), E>,
    ) -> Result<(), E> {
        assert_eq!(rows.start, self.next_row, "row ranges out of order");
        assert_eq!(ends.len(), rows.len());
        // Runs of rows with about RUN_RECORDS records, a window of them at a
        // time in parallel.
        let mut runs = Vec::new();
        let (mut rest, mut done, mut r) = (grouped, 0usize, 0usize);
        while r < ends.len() {
            let mut last = r;
            while last + 1 < ends.len() && (ends[last] as usize) < done + RUN_RECORDS {
                last += 1;
            }
            let end = ends[last] as usize;
            let (run, tail) = std::mem::take(&mut rest).split_at_mut(end - done);
            runs.push((rows.start + r..rows.start + last + 1, run, done));
            rest = tail;
            done = end;
            r = last + 1;
        }
        let window = 8 * rayon::current_num_threads().max(1);
        let (positions, scheme, boundary) = (self.positions, self.scheme, self.boundary);
        let mut results: Vec<Reduced> = Vec::new();
        let mut runs = runs.into_iter().peekable();
        while runs.peek().is_some() {
            let batch: Vec<_> = runs.by_ref().take(window).collect();
            batch
                .into_par_iter()
                .map(|(range, run, base)| {
                    let mut start = 0;
                    for &e in &ends[range.start - rows.start..range.end - rows.start] {
                        let e = e as usize - base;
                        order_row(&mut run[start..e]);
                        start = e;
                    }
                    let mut red = Reduced::default();
                    reduce_rows(positions, scheme, boundary, range, run, &mut red);
                    red
                })
                .collect_into_vec(&mut results);
            for red in &results {
                self.merge(red, &mut out)?;
            }
        }
        self.next_row = rows.end;
        Ok(())
    }

    /// Adds a run's rows and statistics, in row order.
    fn merge<E>(
        &mut self,
        red: &Reduced,
        out: &mut impl FnMut(Row<'_>) -> Result<(), E>,
    ) -> Result<(), E> {
        self.counts.add_counts(&red.counts);
        for &l in &red.edge_lengths {
            self.edge_len_sum += l;
        }
        for &(i, j) in &red.boundary_edges {
            self.loops.add_edge(i, j);
        }
        let mut at = 0;
        for (k, (&len, &cot_row_sum)) in red.lens.iter().zip(&red.cot_row_sum).enumerate() {
            let end = at + len as usize;
            out(Row {
                index: red.first_row + k,
                cols: &red.cols[at..end],
                weights: &red.weights[at..end],
                cot_row_sum,
            })?;
            at = end;
        }
        Ok(())
    }

    /// Adds the counts of all rows to `stats` (after the last range).
    pub fn finish(self, stats: &mut MeshStats) {
        let c = &self.counts;
        stats.add_counts(c);
        stats.mean_edge_length = if c.edges > 0 {
            self.edge_len_sum / c.edges as f64
        } else {
            0.0
        };
        stats.boundary_loops = self.loops.loops;
    }
}

/// Connected components of the boundary-edge graph (a pinch vertex joins the
/// loops through it into one), by union-find over one word per vertex:
/// 0 for a vertex on no boundary edge yet, else its parent + 1.
struct BoundaryLoops<'a> {
    parent: &'a mut [u32],
    loops: u64,
}

impl BoundaryLoops<'_> {
    fn add_edge(&mut self, i: u32, j: u32) {
        let (ri, rj) = (self.enter(i), self.enter(j));
        if ri != rj {
            self.parent[ri as usize] = rj + 1;
            self.loops -= 1;
        }
    }

    /// The root of `x`'s component, making `x` a component of its own if it
    /// is new.
    fn enter(&mut self, x: u32) -> u32 {
        let p = &mut *self.parent;
        if p[x as usize] == 0 {
            p[x as usize] = x + 1;
            self.loops += 1;
            return x;
        }
        // Path halving.
        let mut x = x;
        while p[x as usize] - 1 != x {
            let up = p[x as usize] - 1;
            p[x as usize] = p[up as usize];
            x = p[x as usize] - 1;
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 5×5 grid with a hole and a pinched second loop, cut into row
    /// ranges in every way: the same rows and statistics as one range.
    #[test]
    fn ranges_reduce_like_one_pass() {
        let side = 6u32;
        let mut positions = Vec::new();
        for j in 0..side {
            for i in 0..side {
                let (x, y) = (i as f64, j as f64);
                positions.push([x + 0.1 * (y * 1.3).sin(), y, 0.2 * (x * y).cos()]);
            }
        }
        let v = |i: u32, j: u32| j * side + i;
        let mut triangles = Vec::new();
        for j in 0..side - 1 {
            for i in 0..side - 1 {
                if (i, j) == (2, 2) {
                    continue; // a hole
                }
                triangles.push([v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                triangles.push([v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
            }
        }
        // A separate triangle touching the rim at a corner (a pinch).
        let n0 = positions.len() as u32;
        positions.extend([[-1.0, -1.0, 0.0], [-1.0, 0.0, 0.0]]);
        triangles.push([0, n0 + 1, n0]);
        let n = positions.len();
        let mut area = vec![0.0; n];
        let (mut records, _) = half_edges(&positions, &triangles, VertexAreas::Mixed, &mut area);
        sort_half_edges(&mut records);
        let mut whole = MeshStats::default();
        let op = build_operator(
            &positions,
            &records,
            area,
            WeightScheme::Cotan,
            BoundaryPolicy::Free,
            &mut whole,
        );
        assert_eq!(whole.boundary_loops, 2, "{whole:?}");
        for cut in [1, 2, 5, 17, n] {
            let mut parent = vec![0u32; n];
            let mut r = RowReducer::new(
                &positions,
                WeightScheme::Cotan,
                BoundaryPolicy::Free,
                &mut parent,
            );
            let (mut cols, mut weights, mut ptr) = (Vec::new(), Vec::new(), vec![0u64]);
            let mut start = 0;
            while start < n {
                let end = (start + cut).min(n);
                let lo = records.partition_point(|h| (h.row() as usize) < start);
                let hi = records.partition_point(|h| (h.row() as usize) < end);
                r.reduce(start..end, &records[lo..hi], |row| {
                    cols.extend_from_slice(row.cols);
                    weights.extend_from_slice(row.weights);
                    ptr.push(cols.len() as u64);
                    Ok::<(), ()>(())
                })
                .unwrap();
                start = end;
            }
            let mut stats = MeshStats::default();
            r.finish(&mut stats);
            assert_eq!(stats, whole, "cut {cut}");
            assert_eq!((ptr, cols), (op.row_ptr.clone(), op.cols.clone()));
            assert!(
                weights
                    .iter()
                    .zip(&op.weights)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
        }
    }
}
