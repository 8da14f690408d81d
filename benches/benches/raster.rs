//! Rasterizer benchmark (under construction).
fn main() {}
