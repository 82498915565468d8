//! The level operator (pure row kernels) and the streamed decomposition.
//! relax/ never parses meshes or writes PLY; it reads and writes the store.

mod decompose;
pub mod gauss;
pub mod pass;
mod reband;

pub use decompose::{
    DEFAULT_CHUNK_ROWS, DecomposeConfig, DecomposeError, DecomposeReport, FRAME_ROWS, Inserted,
    MAX_CUTOFF_PER_SIZE, decompose,
};
pub use reband::{add_cutoffs, check_add_cutoffs};
