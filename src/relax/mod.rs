//! The level operator and the streamed decomposition.
