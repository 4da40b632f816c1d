//! Cost of one gait cycle (see docs/benchmarks.md).
fn main() {}
