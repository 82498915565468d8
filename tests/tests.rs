//! The integration tests: one binary, one module per concern.

mod util;

mod edges;
mod form;
mod gaussian;
mod import_cli;
mod import_scale;
mod pipeline;
mod realdata;
mod reference;
mod separation;
mod tidy;
mod tolerance;
mod transmission;
