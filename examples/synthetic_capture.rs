//! Writes a synthetic capture dataset (under construction).
fn main() {}
