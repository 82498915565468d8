//! Mesh files in, store out: one reader per format, validation, welding, and the
//! relaxation weights of eq. (6) written as a CSR.

mod error;
pub mod read;

pub use error::{ImportError, Place};
