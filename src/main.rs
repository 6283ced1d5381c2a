//! The `halc` binary: a thin CLI edge over the library.
fn main() {}
