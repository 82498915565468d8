//! The relaxation operator of eq. (5)–(6) as a CSR: cotangent (or uniform)
//! edge weights, clamped, row-normalised, with the boundary policy applied.
//!
//! Built from half-edge records sorted by (row, column), so that the same code
//! serves an in-memory sort and a bucketed external one: every record of a row
//! is reduced together, in a fixed order, whatever produced them.

use rayon::prelude::*;

use crate::store::{BoundaryPolicy, MeshStats, WeightScheme};

/// One directed edge (i → j) seen in one triangle, carrying the cotangent of
/// the triangle's angle opposite the edge (0 for a degenerate triangle).
#[derive(Debug, Clone, Copy)]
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
    /// A third of the incident non-degenerate triangle areas.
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

/// Cotangents of the angles at a, b, c, and the triangle's area; `None` when
/// the triangle is degenerate (zero area or repeated corner).
pub fn triangle_cotangents(pa: [f64; 3], pb: [f64; 3], pc: [f64; 3]) -> Option<([f64; 3], f64)> {
    let (ab, ac, bc) = (sub(pb, pa), sub(pc, pa), sub(pc, pb));
    let twice_area = norm(cross(ab, ac));
    let scale = norm(ab) * norm(ac);
    // Written to be true for NaN too.
    if twice_area.is_nan() || twice_area <= DEGENERATE_REL * scale {
        return None;
    }
    // cot of the angle between u and v is (u·v) / |u × v|, and |u × v| is
    // twice the area for every corner.
    let cot_a = dot(ab, ac) / twice_area;
    let cot_b = dot(sub(pa, pb), bc) / twice_area;
    let cot_c = dot(sub(pa, pc), sub(pb, pc)) / twice_area;
    Some(([cot_a, cot_b, cot_c], 0.5 * twice_area))
}

/// Emits the half-edges of every triangle and accumulates vertex areas.
/// Triangles with a repeated corner add nothing but count as degenerate;
/// zero-area triangles keep their edges (adjacency) with zero cotangents.
pub fn half_edges(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    vertex_area: &mut [f64],
) -> (Vec<HalfEdge>, u64) {
    let mut out = Vec::with_capacity(triangles.len() * 6);
    let mut degenerate = 0u64;
    for &[a, b, c] in triangles {
        if a == b || b == c || a == c {
            degenerate += 1;
            continue;
        }
        let (pa, pb, pc) = (
            positions[a as usize],
            positions[b as usize],
            positions[c as usize],
        );
        let cots = match triangle_cotangents(pa, pb, pc) {
            Some((cots, area)) => {
                for v in [a, b, c] {
                    vertex_area[v as usize] += area / 3.0;
                }
                cots
            }
            None => {
                degenerate += 1;
                [0.0; 3]
            }
        };
        // The angle at a is opposite edge (b, c), and so on.
        for (i, j, cot) in [(b, c, cots[0]), (c, a, cots[1]), (a, b, cots[2])] {
            out.push(HalfEdge::new(i, j, cot));
            out.push(HalfEdge::new(j, i, cot));
        }
    }
    (out, degenerate)
}

/// Sorts records into (row, column) order; ties broken by the cotangent's
/// bits so that sums over non-manifold edges are reproducible.
pub fn sort_half_edges(records: &mut [HalfEdge]) {
    records.par_sort_unstable_by_key(|r| (r.key, r.cot.to_bits()));
}

/// Reduces sorted half-edges into the operator's rows.
pub fn build_operator(
    positions: &[[f64; 3]],
    sorted: &[HalfEdge],
    vertex_area: Vec<f64>,
    scheme: WeightScheme,
    boundary: BoundaryPolicy,
    stats: &mut MeshStats,
) -> Operator {
    let n = positions.len();
    // Unique neighbours of each row with summed cotangent and face count.
    struct Entry {
        col: u32,
        cot: f64,
        faces: u32,
    }
    let mut row_ptr = Vec::with_capacity(n + 1);
    let mut cols = Vec::with_capacity(sorted.len() / 2);
    let mut weights = Vec::with_capacity(sorted.len() / 2);
    let mut cot_row_sum = vec![0.0; n];
    row_ptr.push(0u64);
    let mut at = 0usize;
    let mut entries: Vec<Entry> = Vec::new();
    let mut edge_len_sum = 0.0;
    for (i, row_sum_out) in cot_row_sum.iter_mut().enumerate() {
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
        for e in &entries {
            if (e.col as usize) > i {
                stats.edges += 1;
                edge_len_sum += norm(sub(positions[e.col as usize], pi));
                if e.faces == 1 {
                    stats.boundary_edges += 1;
                }
                if e.faces > 2 {
                    stats.nonmanifold_edges += 1;
                }
                if scheme == WeightScheme::Cotan && e.cot < 0.0 {
                    stats.clamped_weights += 1;
                }
            }
        }
        if entries.is_empty() {
            stats.isolated_vertices += 1;
            row_ptr.push(cols.len() as u64);
            continue;
        }
        let on_boundary = entries.iter().any(|e| e.faces == 1);
        if on_boundary {
            stats.boundary_vertices += 1;
        }
        let start = cols.len();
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
                for e in &entries {
                    let w = match scheme {
                        WeightScheme::Cotan => e.cot.max(0.0),
                        WeightScheme::Uniform => 1.0,
                    };
                    cols.push(e.col);
                    weights.push(w);
                }
            }
        }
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
                    *row_sum_out = sum;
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
        row_ptr.push(cols.len() as u64);
    }
    stats.nonzeros = cols.len() as u64;
    stats.mean_edge_length = if stats.edges > 0 {
        edge_len_sum / stats.edges as f64
    } else {
        0.0
    };
    stats.boundary_loops = count_boundary_loops(n, sorted);
    Operator {
        row_ptr,
        cols,
        weights,
        vertex_area,
        cot_row_sum,
    }
}

/// Connected components of the boundary-edge graph (a pinch vertex joins the
/// loops through it into one).
fn count_boundary_loops(n: usize, sorted: &[HalfEdge]) -> u64 {
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    let mut on_boundary = vec![false; n];
    let mut at = 0;
    while at < sorted.len() {
        let key = sorted[at].key;
        let mut count = 0;
        while at < sorted.len() && sorted[at].key == key {
            count += 1;
            at += 1;
        }
        let (i, j) = ((key >> 32) as u32, key as u32);
        if count == 1 && i < j {
            on_boundary[i as usize] = true;
            on_boundary[j as usize] = true;
            let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
            if ri != rj {
                parent[ri as usize] = rj;
            }
        }
    }
    (0..n as u32)
        .filter(|&v| on_boundary[v as usize] && find(&mut parent, v) == v)
        .count() as u64
}
