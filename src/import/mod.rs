//! Mesh files in, store out: one reader per format, validation, welding, and the
//! relaxation weights of eq. (6) written as a CSR.

mod error;
mod obj;
mod off;
mod ply;
pub mod read;
mod sink;
mod stl;

pub use error::{ImportError, Place};
pub use read::{ReadOptions, Weld, read_mesh};
mod build;
pub mod weights;

pub use build::{ImportConfig, import, import_mesh};
