//! The integration tests: one binary, one module per concern.

mod util;

mod bands_cli;
mod batch;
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
mod iso;
mod iso_gaussian;
mod leftovers;
mod parameters;
mod pipeline;
mod realdata;
mod reband;
mod reference;
mod report;
mod run_job;
mod separation;
mod slurm;
mod terminal;
mod tidy;
mod tolerance;
mod transmission;
mod viewers;
mod x3p;
