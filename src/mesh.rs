//! The in-memory polygon mesh every reader produces and every writer consumes.

/// The most corners a face may have: the PLY files the bands are written to
/// count a face's corners in a `uchar`.
pub const MAX_FACE_CORNERS: usize = u8::MAX as usize;

/// Faces of a mesh: face `f` has corners `indices[offsets[f]..offsets[f + 1]]`.
///
/// Indices are vertex numbers in the file's vertex order (0-based). `offsets` has
/// `face_count + 1` entries and starts at 0.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaceBuf {
    pub offsets: Vec<u64>,
    pub indices: Vec<u32>,
}

impl FaceBuf {
    pub fn new() -> Self {
        FaceBuf {
            offsets: vec![0],
            indices: Vec::new(),
        }
    }

    pub fn push(&mut self, corners: &[u32]) {
        self.indices.extend_from_slice(corners);
        self.offsets.push(self.indices.len() as u64);
    }

    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn view(&self) -> FaceView<'_> {
        let all_triangles = self.offsets.windows(2).all(|w| w[1] - w[0] == 3);
        if all_triangles {
            FaceView::Triangles(&self.indices)
        } else {
            FaceView::Polygons {
                offsets: &self.offsets,
                indices: &self.indices,
            }
        }
    }
}

/// A borrowed face list, either all triangles (3 indices per face, no offsets)
/// or general polygons.
#[derive(Debug, Clone, Copy)]
pub enum FaceView<'a> {
    Triangles(&'a [u32]),
    Polygons {
        offsets: &'a [u64],
        indices: &'a [u32],
    },
}

impl<'a> FaceView<'a> {
    pub fn len(&self) -> usize {
        match self {
            FaceView::Triangles(ix) => ix.len() / 3,
            FaceView::Polygons { offsets, .. } => offsets.len().saturating_sub(1),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Corners of face `f`.
    pub fn face(&self, f: usize) -> &'a [u32] {
        match *self {
            FaceView::Triangles(ix) => &ix[3 * f..3 * f + 3],
            FaceView::Polygons { offsets, indices } => {
                &indices[offsets[f] as usize..offsets[f + 1] as usize]
            }
        }
    }

    pub fn corner_count(&self) -> usize {
        match self {
            FaceView::Triangles(ix) => ix.len(),
            FaceView::Polygons { indices, .. } => indices.len(),
        }
    }

    /// Calls `f(face_index, [a, b, c])` for every triangle of the fan
    /// triangulation `(c0, c_k, c_k+1)` of every face, in face order.
    pub fn for_each_triangle(&self, mut f: impl FnMut(usize, [u32; 3])) {
        for fi in 0..self.len() {
            let c = self.face(fi);
            for k in 1..c.len().saturating_sub(1) {
                f(fi, [c[0], c[k], c[k + 1]]);
            }
        }
    }
}

/// A mesh as read from a file: positions and faces in the file's order, plus the
/// one per-vertex scalar property asked for with `--field`, if any.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// `#V` positions.
    pub positions: Vec<[f64; 3]>,
    pub faces: FaceBuf,
    /// The requested per-vertex scalar property: its name and `#V` values.
    pub field: Option<(String, Vec<f64>)>,
}
