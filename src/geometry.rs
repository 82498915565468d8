//! Vertex normals and vertex areas of a surface: the form surface's geometry
//! that bands project onto and weight by.

use crate::store::{Header, MAGIC_VALUES, MappedSections, Store, StoreError, ValuesFile};

/// Values per vertex in `levels/form.mb`: nx, ny, nz, area.
pub const FORM_WIDTH: usize = 4;

/// Fills `out` (n × 4, store order) with the unit area-weighted vertex
/// normal and the vertex area (a third of the incident triangle areas) of
/// the surface `positions` (n × 3, store order). Faces are in input
/// numbering; a vertex in no non-degenerate triangle gets a zero normal.
pub fn vertex_normals_and_areas(store: &Store, positions: &[f64], out: &mut [f64]) {
    let i2s = store.input_to_store();
    out.fill(0.0);
    let p = |v: u32| -> [f64; 3] {
        let s = i2s[v as usize] as usize;
        [positions[3 * s], positions[3 * s + 1], positions[3 * s + 2]]
    };
    store.faces().for_each_triangle(|_, [a, b, c]| {
        let (pa, pb, pc) = (p(a), p(b), p(c));
        let u = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
        let v = [pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2]];
        // |u × v| is twice the area: summing the cross products weights
        // each face's normal by its area.
        let cr = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let area = 0.5 * (cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]).sqrt();
        for vtx in [a, b, c] {
            let s = i2s[vtx as usize] as usize;
            for k in 0..3 {
                out[4 * s + k] += cr[k];
            }
            out[4 * s + 3] += area / 3.0;
        }
    });
    for row in out.chunks_exact_mut(4) {
        let len = (row[0] * row[0] + row[1] * row[1] + row[2] * row[2]).sqrt();
        if len > 0.0 {
            row[0] /= len;
            row[1] /= len;
            row[2] /= len;
        }
    }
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
