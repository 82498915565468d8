//! Mesh files in, store out: one reader per format, validation, welding, and the
//! relaxation weights of eq. (6) written as a CSR, all within a memory budget
//! (external sorts through temporary files when the mesh does not fit).

pub mod budget;
mod build;
mod error;
pub mod hilbert;
mod lex;
mod obj;
mod off;
mod operator;
mod ply;
pub mod read;
mod residual;
mod scratch;
mod sink;
mod stl;
pub mod weights;
mod weld;
mod x3p;

pub use budget::{default_memory, parse_size};
pub use build::{ImportConfig, import, import_mesh};
pub use error::{ImportError, Place};
pub use read::{ReadOptions, Weld, is_x3p, read_mesh, read_vertex_values};

/// Parses `input` or `hilbert` (for `--order`).
pub fn parse_order(s: &str) -> Result<crate::vocab::VertexOrder, String> {
    match s {
        "input" => Ok(crate::vocab::VertexOrder::Input),
        "hilbert" => Ok(crate::vocab::VertexOrder::Hilbert),
        _ => Err(format!("`{s}`: expected `input` or `hilbert`")),
    }
}
