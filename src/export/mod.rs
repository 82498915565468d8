//! Binary PLY output and summary.json.
