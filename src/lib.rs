//! meshbands: multi-scale mesh relaxation filtering of freeform surfaces into
//! roughness, waviness and form bands, streamed through a memory-mapped store.

pub mod bands;
pub mod export;
pub mod geometry;
pub mod import;
pub mod info;
pub mod mesh;
pub mod progress;
pub mod relax;
pub mod store;
pub mod synth;
