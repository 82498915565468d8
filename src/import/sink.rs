//! Where the readers put what they parse: vertices and faces in file order,
//! handed on in chunks to a [`MeshSink`], either a [`Mesh`] in memory
//! ([`MeshBuilder`], for `read_mesh`) or the streaming import that writes
//! them to disk as they come (`build.rs`).

use std::path::Path;

use super::{ImportError, Place};
use crate::mesh::{FaceBuf, MAX_FACE_CORNERS, Mesh};
use crate::progress::Progress;

/// The largest magnitude a coordinate or field value may have. The areal
/// parameters sum vertex areas times fourth powers of heights: sixth
/// powers of lengths up to twice the largest coordinate, over up to 2^32
/// vertices, which stay finite below this. (Past 1e53 a mesh's kurtosis
/// was measured infinite; past 1e100, every height NaN.)
pub(super) const MAX_MAGNITUDE: f64 = 1e48;

/// Receives a mesh in chunks, in file order. Vertex and face chunks may
/// arrive interleaved in any order (PLY elements come in any order).
pub(super) trait MeshSink {
    /// The next vertices, and the requested field's values for them (empty
    /// when no field was requested).
    fn vertices(&mut self, positions: &[[f64; 3]], field: &[f64]) -> Result<(), ImportError>;
    /// The next faces: face `k` of the chunk has corners
    /// `indices[offsets[k]..offsets[k + 1]]`; `offsets[0]` is 0.
    fn faces(&mut self, offsets: &[u64], indices: &[u32]) -> Result<(), ImportError>;
}

/// Items buffered before they are handed to the sink.
const CHUNK: usize = 1 << 16;

/// How far (bytes, or a grid's points) a reader goes between two reports
/// of where it is.
const REPORT_EVERY: u64 = 1 << 16;

/// A reader's output: buffers vertices and faces and hands them to the sink
/// in chunks, so a reader never holds more than a chunk.
///
/// Every vertex is checked as it comes (finite, within [`MAX_MAGNITUDE`]),
/// so that the error can name where the reader found it, and every face
/// (at most [`MAX_FACE_CORNERS`] corners, what the bands' PLY can hold).
pub(super) struct Emit<'a> {
    sink: &'a mut dyn MeshSink,
    path: &'a Path,
    /// The requested field's name, if any.
    field_name: Option<&'a str>,
    positions: Vec<[f64; 3]>,
    field: Vec<f64>,
    offsets: Vec<u64>,
    indices: Vec<u32>,
    vertex_count: u64,
    face_count: u64,
    /// Where the reader's progress goes, and how far it had read when it
    /// was last reported there.
    progress: Option<&'a dyn Progress>,
    reported: u64,
}

impl<'a> Emit<'a> {
    /// `field`: the name of the field whose values come with each vertex
    /// (kept, and named in errors); `path` names the input in errors.
    pub(super) fn new(
        sink: &'a mut dyn MeshSink,
        path: &'a Path,
        field: Option<&'a str>,
    ) -> Emit<'a> {
        Emit {
            sink,
            path,
            field_name: field,
            positions: Vec::new(),
            field: Vec::new(),
            offsets: vec![0],
            indices: Vec::new(),
            vertex_count: 0,
            face_count: 0,
            progress: None,
            reported: 0,
        }
    }

    /// Reports how far the reader has read to `progress`, as
    /// [`Progress::advance`] of the measured stage it is in.
    pub(super) fn reporting(self, progress: &'a dyn Progress) -> Emit<'a> {
        Emit {
            progress: Some(progress),
            ..self
        }
    }

    /// The reader has read its input up to `pos`: a byte offset, or for a
    /// grid (X3P) the points read. Cheap enough for every line or row.
    #[inline]
    pub(super) fn reached(&mut self, pos: u64) {
        if pos >= self.reported + REPORT_EVERY {
            if let Some(p) = self.progress {
                p.advance(pos - self.reported);
            }
            self.reported = pos;
        }
    }

    /// Vertices emitted so far.
    pub(super) fn vertex_count(&self) -> u64 {
        self.vertex_count
    }

    /// Faces emitted so far (the one being built not counted).
    pub(super) fn face_count(&self) -> u64 {
        self.face_count
    }

    /// The next vertex, found by the reader at `place`.
    pub(super) fn vertex(
        &mut self,
        p: [f64; 3],
        field: f64,
        place: Place,
    ) -> Result<(), ImportError> {
        if !(in_range(&p) && (self.field_name.is_none() || value_in_range(field))) {
            return Err(self.out_of_range(self.vertex_count, p, field, place));
        }
        self.positions.push(p);
        if self.field_name.is_some() {
            self.field.push(field);
        }
        self.vertex_count += 1;
        if self.positions.len() >= CHUNK {
            self.flush_vertices()?;
        }
        Ok(())
    }

    /// A batch of vertices decoded elsewhere (in parallel); `field` is empty
    /// or as long as `positions`; `place(k)` is where vertex `k` of the
    /// batch is in the input.
    pub(super) fn vertex_batch(
        &mut self,
        positions: &[[f64; 3]],
        field: &[f64],
        place: impl Fn(usize) -> Place,
    ) -> Result<(), ImportError> {
        self.flush_vertices()?;
        let field = if self.field_name.is_some() {
            field
        } else {
            &[]
        };
        let bad = positions.iter().position(|p| !in_range(p)).into_iter();
        let bad_field = field.iter().position(|&v| !value_in_range(v));
        if let Some(k) = bad.chain(bad_field).min() {
            let v = field.get(k).copied().unwrap_or(0.0);
            let vertex = self.vertex_count + k as u64;
            return Err(self.out_of_range(vertex, positions[k], v, place(k)));
        }
        self.vertex_count += positions.len() as u64;
        self.sink.vertices(positions, field)
    }

    /// The error of vertex `vertex` at `place`, whose position `p` or field
    /// value `v` is not finite or beyond [`MAX_MAGNITUDE`].
    fn out_of_range(&self, vertex: u64, p: [f64; 3], v: f64, place: Place) -> ImportError {
        let beyond = format!("beyond ±{MAX_MAGNITUDE:e} (the areal parameters would overflow)");
        let name = self.field_name.unwrap_or_default();
        let what = if !p.iter().all(|c| c.is_finite()) {
            format!("coordinates ({}, {}, {}) are not finite", p[0], p[1], p[2])
        } else if !in_range(&p) {
            let k = (0..3)
                .max_by(|&a, &b| p[a].abs().total_cmp(&p[b].abs()))
                .expect("three coordinates");
            format!("coordinate {} = {:e} is {beyond}", ["x", "y", "z"][k], p[k])
        } else if !v.is_finite() {
            format!("field `{name}` is {v}, not a finite number")
        } else {
            format!("field `{name}` is {v:e}, {beyond}")
        };
        let msg = match place {
            Place::Vertex(_) => what,
            _ => format!("vertex {vertex}: {what}"),
        };
        ImportError::invalid(self.path, place, msg)
    }

    /// The corner list of the face being built; close it with [`Emit::end_face`].
    pub(super) fn corners(&mut self) -> &mut Vec<u32> {
        &mut self.indices
    }

    pub(super) fn corner(&mut self, ix: u32) {
        self.indices.push(ix);
    }

    pub(super) fn end_face(&mut self) -> Result<(), ImportError> {
        let start = *self.offsets.last().expect("offsets start with 0") as usize;
        let corners = self.indices.len() - start;
        if corners > MAX_FACE_CORNERS {
            let msg = format!(
                "{corners} corners, more than the {MAX_FACE_CORNERS} a face may have (the bands' PLY counts them in a uchar)"
            );
            return Err(ImportError::invalid(
                self.path,
                Place::Face(self.face_count),
                msg,
            ));
        }
        self.offsets.push(self.indices.len() as u64);
        self.face_count += 1;
        if self.offsets.len() > CHUNK || self.indices.len() >= 4 * CHUNK {
            self.flush_faces()?;
        }
        Ok(())
    }

    pub(super) fn face(&mut self, corners: &[u32]) -> Result<(), ImportError> {
        self.indices.extend_from_slice(corners);
        self.end_face()
    }

    /// Hands everything buffered to the sink.
    pub(super) fn finish(mut self) -> Result<(), ImportError> {
        self.flush_vertices()?;
        self.flush_faces()
    }

    fn flush_vertices(&mut self) -> Result<(), ImportError> {
        if !self.positions.is_empty() {
            self.sink.vertices(&self.positions, &self.field)?;
            self.positions.clear();
            self.field.clear();
        }
        Ok(())
    }

    fn flush_faces(&mut self) -> Result<(), ImportError> {
        if self.offsets.len() > 1 {
            let done = *self.offsets.last().expect("offsets start with 0") as usize;
            self.sink.faces(&self.offsets, &self.indices[..done])?;
            // Corners of a face still being built move to the front.
            self.indices.drain(..done);
            self.offsets.clear();
            self.offsets.push(0);
        }
        Ok(())
    }
}

/// Whether `v` is finite and within [`MAX_MAGNITUDE`].
fn value_in_range(v: f64) -> bool {
    v.abs() <= MAX_MAGNITUDE
}

/// Whether every coordinate is finite and within [`MAX_MAGNITUDE`].
fn in_range(p: &[f64; 3]) -> bool {
    p.iter().all(|&c| value_in_range(c))
}

/// Collects a whole [`Mesh`] in memory.
pub(super) struct MeshBuilder {
    mesh: Mesh,
}

impl MeshBuilder {
    /// `field`: the name of the requested field, if any.
    pub(super) fn new(field: Option<&str>) -> MeshBuilder {
        MeshBuilder {
            mesh: Mesh {
                positions: Vec::new(),
                faces: FaceBuf::new(),
                field: field.map(|name| (name.to_string(), Vec::new())),
            },
        }
    }

    pub(super) fn into_mesh(self) -> Mesh {
        self.mesh
    }
}

impl MeshSink for MeshBuilder {
    fn vertices(&mut self, positions: &[[f64; 3]], field: &[f64]) -> Result<(), ImportError> {
        self.mesh.positions.extend_from_slice(positions);
        if let Some((_, values)) = &mut self.mesh.field {
            values.extend_from_slice(field);
        }
        Ok(())
    }

    fn faces(&mut self, offsets: &[u64], indices: &[u32]) -> Result<(), ImportError> {
        let f = &mut self.mesh.faces;
        let base = f.indices.len() as u64;
        f.indices.extend_from_slice(indices);
        f.offsets.extend(offsets[1..].iter().map(|o| base + o));
        Ok(())
    }
}
