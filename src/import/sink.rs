//! Where the readers put what they parse: vertices and faces in file order,
//! handed on in chunks to a [`MeshSink`], either a [`Mesh`] in memory
//! ([`MeshBuilder`], for `read_mesh`) or the streaming import that writes
//! them to disk as they come (`build.rs`).

use super::ImportError;
use crate::mesh::{FaceBuf, Mesh};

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

/// A reader's output: buffers vertices and faces and hands them to the sink
/// in chunks, so a reader never holds more than a chunk.
pub(super) struct Emit<'a> {
    sink: &'a mut dyn MeshSink,
    with_field: bool,
    positions: Vec<[f64; 3]>,
    field: Vec<f64>,
    offsets: Vec<u64>,
    indices: Vec<u32>,
    vertex_count: u64,
    face_count: u64,
}

impl<'a> Emit<'a> {
    /// `with_field`: keep the field values passed with each vertex.
    pub(super) fn new(sink: &'a mut dyn MeshSink, with_field: bool) -> Emit<'a> {
        Emit {
            sink,
            with_field,
            positions: Vec::new(),
            field: Vec::new(),
            offsets: vec![0],
            indices: Vec::new(),
            vertex_count: 0,
            face_count: 0,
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

    pub(super) fn vertex(&mut self, p: [f64; 3], field: f64) -> Result<(), ImportError> {
        self.positions.push(p);
        if self.with_field {
            self.field.push(field);
        }
        self.vertex_count += 1;
        if self.positions.len() >= CHUNK {
            self.flush_vertices()?;
        }
        Ok(())
    }

    /// A batch of vertices decoded elsewhere (in parallel); `field` is empty
    /// or as long as `positions`.
    pub(super) fn vertex_batch(
        &mut self,
        positions: &[[f64; 3]],
        field: &[f64],
    ) -> Result<(), ImportError> {
        self.flush_vertices()?;
        let field = if self.with_field { field } else { &[] };
        self.vertex_count += positions.len() as u64;
        self.sink.vertices(positions, field)
    }

    /// The corner list of the face being built; close it with [`Emit::end_face`].
    pub(super) fn corners(&mut self) -> &mut Vec<u32> {
        &mut self.indices
    }

    pub(super) fn corner(&mut self, ix: u32) {
        self.indices.push(ix);
    }

    pub(super) fn end_face(&mut self) -> Result<(), ImportError> {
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
