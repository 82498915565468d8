//! The reference pass of `import --reference`: fit the surface to the stored
//! positions, project every vertex to its foot point, and write the heights
//! (`values.mb`, the field that is relaxed) and the foot points and normals
//! (`reference.mb`), all through mapped files in store order.
//!
//! The normals' side is settled after the operator pass (which checks every
//! face's indices): the reference is turned over if its normals disagree with
//! the faces' orientation over the whole mesh, so heights are positive on the
//! same side as the form normals of a position store. A vertex at a singular
//! point of a quadric (a cone's apex) gets the mean normal of its neighbours
//! there.

use std::path::Path;

use rayon::prelude::*;

use super::{ImportError, Place};
use crate::mesh::FaceView;
use crate::reference::linalg::{add, cross, dot, sub, unit};
use crate::reference::{FitError, FitReport, Reference, ReferenceKind, Surface, fit};
use crate::store::{self, MappedSections, StorePaths};

/// Rows per parallel task of the projection.
const CHUNK: usize = 1 << 14;
/// Vertices at singular points of the reference that are tolerated (a
/// cone's apex, a few on a ridge): beyond this share the quadric is taken
/// for degenerate.
const MAX_SINGULAR_SHARE: f64 = 1e-3;

/// The fitted reference and its files, not yet committed.
pub(super) struct Residual {
    kind: ReferenceKind,
    surface: Surface,
    report: FitReport,
    reference: MappedSections,
    values: MappedSections,
    /// Store numbers of the vertices without a normal, ascending.
    singular: Vec<u32>,
}

impl Residual {
    /// Fits `kind` to `positions` (store order, relative to the origin) and
    /// writes the projections; errors name `source` and, for a vertex
    /// without a foot point, its input number.
    pub(super) fn build(
        paths: &StorePaths,
        source: &Path,
        kind: ReferenceKind,
        positions: &[[f64; 3]],
        store_to_input: &[u32],
    ) -> Result<Residual, ImportError> {
        let err = |place, e: FitError| ImportError::Reference {
            path: source.to_path_buf(),
            place,
            error: e,
        };
        let fitted = fit(positions, kind).map_err(|e| err(Place::File, e))?;
        let n = positions.len();
        let mut reference = store::reference_mapped(&paths.reference(), n)?;
        let mut values = store::values_mapped(&paths.values(), n, 1)?;
        let surface = fitted.surface.clone();
        let parts: Vec<(f64, f64, Option<usize>, Vec<u32>)> = {
            let [foot, normal]: [&mut [f64]; 2] = reference
                .sections_mut::<f64>()
                .try_into()
                .expect("two sections");
            let [height]: [&mut [f64]; 1] = values
                .sections_mut::<f64>()
                .try_into()
                .expect("one section");
            positions
                .par_chunks(CHUNK)
                .zip(foot.par_chunks_mut(3 * CHUNK))
                .zip(normal.par_chunks_mut(3 * CHUNK))
                .zip(height.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(c, (((p, f), nr), h))| {
                    let (mut sq, mut max, mut bad) = (0.0, 0.0f64, None);
                    let mut singular = Vec::new();
                    for (k, q) in p.iter().enumerate() {
                        let Some(pr) = surface.project(*q) else {
                            bad.get_or_insert(c * CHUNK + k);
                            continue;
                        };
                        if pr.normal == [0.0; 3] {
                            singular.push((c * CHUNK + k) as u32);
                        }
                        f[3 * k..3 * k + 3].copy_from_slice(&pr.foot);
                        nr[3 * k..3 * k + 3].copy_from_slice(&pr.normal);
                        h[k] = pr.height;
                        sq += pr.height * pr.height;
                        max = max.max(pr.height.abs());
                    }
                    (sq, max, bad, singular)
                })
                .collect()
        };
        let (mut sq, mut max) = (0.0, 0.0f64);
        let mut singular = Vec::new();
        for (s, m, bad, sing) in parts {
            if let Some(v) = bad {
                let vertex = u64::from(store_to_input[v]);
                return Err(err(Place::Vertex(vertex), FitError::NoFootPoint { kind }));
            }
            sq += s;
            max = max.max(m);
            singular.extend(sing);
        }
        if singular.len() as f64 > MAX_SINGULAR_SHARE * n as f64 + 8.0 {
            let why = format!(
                "the fitted {kind} has no normal at {} vertices (singular: two planes?)",
                singular.len()
            );
            return Err(err(Place::File, FitError::Degenerate { kind, why }));
        }
        Ok(Residual {
            kind,
            surface,
            report: FitReport {
                points: n as u64,
                rms: (sq / n as f64).sqrt(),
                max_abs: max,
                algebraic_rms: fitted.algebraic_rms,
                iterations: fitted.iterations,
            },
            reference,
            values,
            singular,
        })
    }

    /// Foot points, store order, relative to the origin: the nominal surface
    /// the operator is built on.
    pub(super) fn foot(&self) -> &[[f64; 3]] {
        bytemuck::cast_slice(self.reference.sections::<f64>()[0])
    }

    /// Turns the reference over if its normals point against the faces (the
    /// sum over triangles of the area vector dotted with the corners'
    /// normals is negative), then commits `reference.mb` and `values.mb`.
    pub(super) fn orient_and_commit(
        mut self,
        faces: FaceView<'_>,
        input_to_store: &[u32],
        positions: &[[f64; 3]],
    ) -> Result<Reference, ImportError> {
        if !self.singular.is_empty() {
            self.fill_singular_normals(faces, input_to_store);
        }
        let agreement = {
            let normal: &[[f64; 3]] = bytemuck::cast_slice(self.reference.sections::<f64>()[1]);
            let mut sum = 0.0;
            faces.for_each_triangle(|_, t| {
                let [a, b, c] = t.map(|v| input_to_store[v as usize] as usize);
                let area = cross(
                    sub(positions[b], positions[a]),
                    sub(positions[c], positions[a]),
                );
                sum += dot(area, normal[a]) + dot(area, normal[b]) + dot(area, normal[c]);
            });
            sum
        };
        if agreement < 0.0 {
            self.surface = self.surface.flipped();
            let mut sections = self.reference.sections_mut::<f64>();
            sections[1].par_iter_mut().for_each(|x| *x = -*x);
            self.values.sections_mut::<f64>()[0]
                .par_iter_mut()
                .for_each(|x| *x = -*x);
        }
        self.reference.commit()?;
        self.values.commit()?;
        Ok(Reference {
            kind: self.kind,
            surface: self.surface,
            fit: self.report,
        })
    }

    /// Gives each singular vertex the unit sum of the normals of the
    /// vertices it shares a triangle with (left zero if they have none).
    fn fill_singular_normals(&mut self, faces: FaceView<'_>, input_to_store: &[u32]) {
        let mut sums = vec![[0.0; 3]; self.singular.len()];
        {
            let normal: &[[f64; 3]] = bytemuck::cast_slice(self.reference.sections::<f64>()[1]);
            faces.for_each_triangle(|_, t| {
                let t = t.map(|v| input_to_store[v as usize]);
                for (k, &v) in t.iter().enumerate() {
                    let Ok(i) = self.singular.binary_search(&v) else {
                        continue;
                    };
                    for (j, &w) in t.iter().enumerate() {
                        if j != k {
                            sums[i] = add(sums[i], normal[w as usize]);
                        }
                    }
                }
            });
        }
        let mut sections = self.reference.sections_mut::<f64>();
        for (&v, s) in self.singular.iter().zip(&sums) {
            if let Some(u) = unit(*s) {
                sections[1][3 * v as usize..3 * v as usize + 3].copy_from_slice(&u);
            }
        }
    }
}
