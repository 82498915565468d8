//! Band specs, reconstruction from selected levels, areal parameters.
