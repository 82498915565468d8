//! Format detection and the common validation of every reader's output.
//! (Owned by the reader work; see ARCHITECTURE.md.)
