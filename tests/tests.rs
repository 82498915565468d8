//! The integration tests: one binary, one module per concern.

mod util;

mod compat;
mod edges;
mod form;
mod full_disk;
mod fuzz;
mod gaussian;
mod import_cli;
mod import_scale;
mod integrity;
mod interrupts;
mod leftovers;
mod pipeline;
mod realdata;
mod reband;
mod reference;
mod separation;
mod tidy;
mod tolerance;
mod transmission;
