//! Progress events the library reports; the CLI decides how to show them.
