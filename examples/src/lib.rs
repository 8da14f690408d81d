//! Shared code of the runnable examples: free-viewpoint rendering, pictures and the end-to-end
//! re-animation pipeline used by `examples/reanimate.rs` and its integration test, and the
//! interactive player's headless core.
#![deny(missing_docs)]

pub mod cli;
pub mod pipeline;
pub mod player;
pub mod render;
pub mod report;

/// The README's code blocks, compiled (and the self-contained ones run) as doctests.
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
struct ReadmeDoctests;
