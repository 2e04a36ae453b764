//! The `swarmstep` binary: argument parsing only; the work lives in the library.
fn main() {}
