//! Vertex normals and vertex areas of a surface: the form surface's geometry
//! that bands project onto and weight by.

use rayon::prelude::*;

use crate::store::{Header, MAGIC_VALUES, MappedSections, Store, StoreError, ValuesFile};

/// Values per vertex in `levels/form.mb`: nx, ny, nz, area.
pub const FORM_WIDTH: usize = 4;

/// Faces per parallel task when computing triangle normals.
const FACES_PER_TASK: usize = 1 << 14;
/// Tasks per batch: a batch's triangles are summed into the vertices while
/// the next batch computes, and bound the memory to a few MiB.
const TASKS_PER_BATCH: usize = 16;

/// One triangle's corners (store numbering), cross product and area.
type Triangle = ([u32; 3], [f64; 3], f64);

/// Fills `out` (n × 4, store order) with the unit area-weighted vertex
/// normal and the vertex area (a third of the incident triangle areas) of
/// the surface `positions` (n × 3, store order). Faces are in input
/// numbering; a vertex in no non-degenerate triangle gets a zero normal.
///
/// `out` must be all zero (a new file's pages: clearing 32 bytes per vertex
/// again cost a 4M decompose 2% of its CPU).
///
/// Triangles are computed in parallel, and summed into their vertices in
/// face order (overlapping the next batch's computation): each thread owns
/// a range of vertices and adds the corners in it, so every vertex's sum
/// is in face order and the result does not depend on the thread count.
pub fn vertex_normals_and_areas(store: &Store, positions: &[f64], out: &mut [f64]) {
    let i2s = store.input_to_store();
    let faces = store.faces();
    let p =
        |s: usize| -> [f64; 3] { [positions[3 * s], positions[3 * s + 1], positions[3 * s + 2]] };
    let triangles = |f0: usize, f1: usize| -> Vec<Triangle> {
        let mut tris = Vec::with_capacity(f1 - f0);
        for fi in f0..f1 {
            let c = faces.face(fi);
            for k in 1..c.len().saturating_sub(1) {
                let v = [c[0], c[k], c[k + 1]].map(|x| i2s[x as usize]);
                let [pa, pb, pc] = v.map(|x| p(x as usize));
                let u = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
                let w = [pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2]];
                // |u × w| is twice the area: summing the cross products
                // weights each face's normal by its area.
                let cr = [
                    u[1] * w[2] - u[2] * w[1],
                    u[2] * w[0] - u[0] * w[2],
                    u[0] * w[1] - u[1] * w[0],
                ];
                let area = 0.5 * (cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]).sqrt();
                tris.push((v, cr, area));
            }
        }
        tris
    };
    let batch = |b: usize| -> Vec<Vec<Triangle>> {
        let f0 = b * FACES_PER_TASK * TASKS_PER_BATCH;
        let f1 = (f0 + FACES_PER_TASK * TASKS_PER_BATCH).min(faces.len());
        (f0..f1)
            .into_par_iter()
            .step_by(FACES_PER_TASK)
            .map(|t0| triangles(t0, (t0 + FACES_PER_TASK).min(f1)))
            .collect()
    };
    let n = out.len() / 4;
    let span = n.div_ceil(rayon::current_num_threads().max(1)).max(1);
    let add = |out: &mut [f64], done: Vec<Vec<Triangle>>| {
        out.par_chunks_mut(4 * span)
            .enumerate()
            .for_each(|(part, rows)| {
                let lo = (part * span) as u32;
                let hi = lo + (rows.len() / 4) as u32;
                for (v, cr, area) in done.iter().flatten() {
                    for &s in v {
                        if (lo..hi).contains(&s) {
                            let o = &mut rows[4 * (s - lo) as usize..][..4];
                            for k in 0..3 {
                                o[k] += cr[k];
                            }
                            o[3] += area / 3.0;
                        }
                    }
                }
            });
    };
    let batches = faces.len().div_ceil(FACES_PER_TASK * TASKS_PER_BATCH);
    let mut ready = if batches > 0 { batch(0) } else { Vec::new() };
    for b in 1..=batches {
        let ((), next) = rayon::join(
            || add(out, std::mem::take(&mut ready)),
            || if b < batches { batch(b) } else { Vec::new() },
        );
        ready = next;
    }
    out.par_chunks_mut(4 << 12).for_each(|rows| {
        for row in rows.chunks_exact_mut(4) {
            let len = (row[0] * row[0] + row[1] * row[1] + row[2] * row[2]).sqrt();
            if len > 0.0 {
                row[0] /= len;
                row[1] /= len;
                row[2] /= len;
            }
        }
    });
}

/// The surface the bands' heights refer to: M_L for position stores, the
/// input positions for scalar fields, the foot points on the reference
/// surface for residual stores (the nominal surface the heights stand on,
/// whose areas do not depend on the heights).
pub fn form_surface<'a>(store: &'a Store, approx: &'a [f64]) -> &'a [f64] {
    match store.manifest.field {
        crate::store::Field::Xyz => approx,
        crate::store::Field::Scalar(_) => store.positions(),
        crate::store::Field::Residual(_) => store.reference().expect("opened with the store").0,
    }
}

/// Writes `levels/form.mb` (MBVALS, width 4, level `level`) for the form
/// surface, atomically, computing in a mapped file so memory does not grow
/// with the mesh.
pub fn write_form_geometry(store: &Store, approx: &[f64], level: u32) -> Result<(), StoreError> {
    let n = store.vertex_count();
    let h = Header::new(
        MAGIC_VALUES,
        0,
        [n as u64, FORM_WIDTH as u64, level as u64, 0, 0],
    );
    let mut file = MappedSections::create(&store.paths.form(), h, &[8 * FORM_WIDTH * n])?;
    let mut sections = file.sections_mut::<f64>();
    vertex_normals_and_areas(store, form_surface(store, approx), sections[0]);
    file.commit()
}

/// `levels/form.mb` if it describes level `level` of this store.
pub fn open_form_geometry(store: &Store, level: u32) -> Option<ValuesFile> {
    let f = ValuesFile::open(&store.paths.form()).ok()?;
    (f.rows == store.vertex_count() && f.width == FORM_WIDTH && f.level == level).then_some(f)
}
