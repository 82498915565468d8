//! The store: a directory of memory-mapped arrays and compressed detail levels.
//! This module is the only one that knows byte layouts on disk (FORMAT.md).

mod arrays;
pub mod codec;
mod csr;
mod direct;
mod error;
mod faces;
pub mod form;
mod frame;
mod grid;
mod header;
pub mod integrity;
mod layout;
pub mod level;
pub mod lock;
mod mapped;
mod meta;
mod open;
mod paths;
mod rim_file;
mod sections;
#[cfg(test)]
mod streaming_writer_tests;
mod sys;
mod values;
pub mod work;

pub use arrays::{geom_mapped, open_order, open_reference, order_mapped, reference_mapped};
pub use csr::{CsrParts, CsrWriter};
pub use direct::AlignedBytes;
pub use error::StoreError;
pub use faces::{FacesFile, FacesWriter};
pub use grid::{GridFile, GridLayout, GridWriter};
pub use header::{
    AtomicFile, FORMAT_VERSION, HEADER_LEN, Header, MAGIC_CSR, MAGIC_FACES, MAGIC_GEOM, MAGIC_GRID,
    MAGIC_META, MAGIC_ORDER, MAGIC_REFERENCE, MAGIC_RIM, MAGIC_VALUES, OLDEST_SUPPORTED_VERSION,
    align_up, sync_dir, temp_name, write_atomic,
};
pub use layout::LevelLayout;
pub use mapped::{MappedFile, MappedMut, dirty_background_bytes, meminfo_bytes, section_offsets};
pub(crate) use mapped::{map_readonly, map_writable};
pub use meta::{
    Decomposition, Manifest, Recorded, not_a_store, read_decomposition, read_manifest,
    write_decomposition, write_manifest,
};
pub use open::Store;
pub use paths::StorePaths;
pub use rim_file::{RimFile, rim_header, rim_mapped};
pub use sections::{MappedSections, SectionWriter, SectionsFile};
pub(crate) use sys::allocate;
pub use values::{ValuesFile, values_mapped, values_writer};
