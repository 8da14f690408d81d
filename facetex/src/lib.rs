//! Dynamic texture mosaics from multi-view video (paper §4.3, eq. 15–20).
#![deny(missing_docs)]

pub mod error;
pub mod expansion;
pub mod maxflow;

pub use error::{Result, TexError};
pub use expansion::{ExpansionConfig, Labelling, Mrf, alpha_expansion};
