//! Vertex normals and vertex areas of a surface: the form surface's geometry
//! that bands project onto and weight by.

use rayon::prelude::*;

use crate::import::weights::triangle_shape;
use crate::mesh::FaceView;
pub use crate::store::form::FORM_WIDTH;
use crate::store::form::FormWriter;
use crate::store::{Store, StoreError, ValuesFile};
use crate::vocab::VertexAreas;

/// The shares of a triangle's area at its corners a, b, c: `cots` are the
/// cotangents of its angles there, `sq_edges` the squared lengths of the
/// edges opposite them, `area` its (nonzero) area. Import's vertex areas
/// (`geom.mb`) and the form's (`levels/form.mb`) are both sums of these.
///
/// Mixed areas (Meyer, Desbrun, Schröder, Barr 2003, section 3.3): the
/// Voronoi region of a corner of a non-obtuse triangle is
/// `(|e₁|² cot θ₁ + |e₂|² cot θ₂) / 8` over its two edges and their
/// opposite angles; an obtuse triangle's circumcentre lies outside it, so
/// it gives half its area to the obtuse corner and a quarter to each other.
/// A right angle (cotangent 0) is on both branches' common boundary: its
/// Voronoi share is half the area, the others a quarter each.
#[inline]
pub fn corner_areas(kind: VertexAreas, area: f64, cots: [f64; 3], sq_edges: [f64; 3]) -> [f64; 3] {
    match kind {
        VertexAreas::Barycentric => [area / 3.0; 3],
        VertexAreas::Mixed => match (0..3).find(|&k| cots[k] < 0.0) {
            Some(obtuse) => {
                let mut share = [area / 4.0; 3];
                share[obtuse] = area / 2.0;
                share
            }
            None => {
                let [a, b, c] = [0, 1, 2].map(|k| sq_edges[k] * cots[k]);
                [(b + c) / 8.0, (a + c) / 8.0, (a + b) / 8.0]
            }
        },
    }
}

/// Fills `out` (n × 4, store order) with the unit area-weighted vertex
/// normal and the vertex area (the store's kind, [`corner_areas`]) of the
/// surface `positions` (n × 3, store order). Faces are in input numbering;
/// a vertex in no non-degenerate triangle gets a zero normal. Barycentric
/// areas count every triangle; mixed ones leave out those import calls
/// degenerate, as import does.
///
/// `out` must be all zero (a new file's pages: clearing 32 bytes per vertex
/// again cost a 4M decompose 2% of its CPU).
///
/// Each thread owns a range of vertices, walks all the faces in order and
/// computes only the triangles with a corner in its range, adding those
/// corners: every vertex's sum is in face order, so the result does not
/// depend on the thread count, and no triangle list is kept. A triangle
/// with corners in two ranges is computed by both threads, the same way.
/// The walk itself (faces and the order map, read in sequence) is what each
/// thread repeats: measured faster than computing every triangle once into
/// batches that each thread then scans for its corners, and it keeps no
/// batches (tens of MB of anonymous memory at millions of vertices).
///
/// Returns the CRC-32 of `out`'s bytes, computed by each thread over its
/// range while it is in cache.
pub fn vertex_normals_and_areas(store: &Store, positions: &[f64], out: &mut [f64]) -> u32 {
    let i2s = store.input_to_store();
    let faces = store.faces();
    let p =
        |s: usize| -> [f64; 3] { [positions[3 * s], positions[3 * s + 1], positions[3 * s + 2]] };
    let kind = store.manifest.vertex_areas();
    let n = out.len() / FORM_WIDTH;
    let span = n.div_ceil(rayon::current_num_threads().max(1)).max(1);
    let crcs: Vec<crc32fast::Hasher> = out
        .par_chunks_mut(FORM_WIDTH * span)
        .enumerate()
        .map(|(part, rows)| {
            let lo = (part * span) as u32;
            let hi = lo + (rows.len() / FORM_WIDTH) as u32;
            let mine = |s: u32| (lo..hi).contains(&s);
            let mut add = |corners: [u32; 3]| {
                // Written out: `array::map` here was a call per triangle.
                let [a, b, c] = corners;
                let v = [i2s[a as usize], i2s[b as usize], i2s[c as usize]];
                if !(mine(v[0]) || mine(v[1]) || mine(v[2])) {
                    return;
                }
                let (pa, pb, pc) = (p(v[0] as usize), p(v[1] as usize), p(v[2] as usize));
                let u = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
                let w = [pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2]];
                // |u × w| is twice the area: summing the cross products
                // weights each face's normal by its area.
                let cr = [
                    u[1] * w[2] - u[2] * w[1],
                    u[2] * w[0] - u[0] * w[2],
                    u[0] * w[1] - u[1] * w[0],
                ];
                let share = match kind {
                    VertexAreas::Barycentric => {
                        let area = 0.5 * (cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]).sqrt();
                        [area / 3.0; 3]
                    }
                    VertexAreas::Mixed => triangle_shape(pa, pb, pc)
                        .map_or([0.0; 3], |t| corner_areas(kind, t.area, t.cots, t.sq_edges)),
                };
                for (s, share) in v.into_iter().zip(share) {
                    if mine(s) {
                        let o = &mut rows[FORM_WIDTH * (s - lo) as usize..][..FORM_WIDTH];
                        for k in 0..3 {
                            o[k] += cr[k];
                        }
                        o[3] += share;
                    }
                }
            };
            match faces {
                // The common case without the per-face slice of a polygon.
                FaceView::Triangles(ix) => {
                    for c in ix.as_chunks::<3>().0 {
                        add(*c);
                    }
                }
                FaceView::Polygons { .. } => faces.for_each_triangle(|_, c| add(c)),
            }
            for row in rows.as_chunks_mut::<FORM_WIDTH>().0 {
                let len = (row[0] * row[0] + row[1] * row[1] + row[2] * row[2]).sqrt();
                if len > 0.0 {
                    row[0] /= len;
                    row[1] /= len;
                    row[2] /= len;
                }
            }
            let mut crc = crc32fast::Hasher::new();
            crc.update(bytemuck::cast_slice(&rows[..]));
            crc
        })
        .collect();
    let mut crc = crc32fast::Hasher::new();
    for part in crcs {
        crc.combine(&part);
    }
    crc.finalize()
}

/// The surface the bands' heights refer to: M_L for position stores, the
/// input positions for scalar fields, the foot points on the reference
/// surface for residual stores (the nominal surface the heights stand on,
/// whose areas do not depend on the heights).
pub fn form_surface<'a>(store: &'a Store, approx: &'a [f64]) -> &'a [f64] {
    match store.manifest.field {
        crate::vocab::Field::Xyz => approx,
        crate::vocab::Field::Scalar(_) => store.positions(),
        crate::vocab::Field::Residual(_) => store.reference().expect("opened with the store").0,
    }
}

/// Writes `levels/form.mb` for the form surface of the approximation
/// labelled `label` (`approx.mb`'s p2, which is its level unless a re-band
/// inserted levels below it), computing in a mapped file so memory does
/// not grow with the mesh.
pub fn write_form_geometry(store: &Store, approx: &[f64], label: u32) -> Result<(), StoreError> {
    let mut file = FormWriter::create(&store.paths, store.vertex_count(), store.id)?;
    let crc = vertex_normals_and_areas(store, form_surface(store, approx), file.values_mut());
    file.commit(label, crc)
}

/// `levels/form.mb` if it describes the approximation labelled `label` of
/// this store (and is intact).
pub fn open_form_geometry(store: &Store, label: u32) -> Option<ValuesFile> {
    crate::store::form::open_form(&store.paths, store.vertex_count(), label, store.id)
}
