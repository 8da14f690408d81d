//! Diagnostics of the face re-animation crates (not published).
//!
//! [`fuzz`] is a structure-aware fuzz harness on the stable toolchain for every parser and loader
//! that reads user files: OBJ meshes, `rig.json`, `clips.txt`, `fiducials.json`, pose files,
//! requests, the MRF text format and PNG headers ([`fuzz::Target`]). It mutates valid inputs (byte
//! flips, truncation, splicing, lines repeated or dropped, numbers replaced by NaN, infinities,
//! huge, negative or overflowing values, path-like text), deterministically from a seed, runs
//! the parser under `catch_unwind` and counts panics. A parser may accept or refuse an input;
//! it must never panic, and never allocate beyond the bounds of `facecore::limits`.
//!
//! `cargo run --release -p tools --example fuzz -- --cases N` runs long campaigns; the crate's
//! test runs a few thousand cases per parser.
//!
//! Two profiling probes sit beside it as examples: `profile_1024` times faceblend's two hot
//! paths at 1024² outside criterion (for `perf` or `valgrind --tool=callgrind`), and
//! `drift_probe` tells accumulated drift from per-frame bias in facetrack's sequence tracking.
#![deny(missing_docs)]

pub mod fuzz;
