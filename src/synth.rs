//! The paper's test surfaces (section 6.1).
