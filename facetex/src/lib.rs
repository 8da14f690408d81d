//! Dynamic texture mosaics from multi-view video (paper §4.3, eq. 15–20).
#![deny(missing_docs)]

pub mod colour;
pub mod error;
pub mod expansion;
pub mod fill;
pub mod maxflow;
pub mod poisson;
pub mod texel_graph;

pub use colour::{ColourConfig, ColourMatch, ColourSpace};
pub use error::{Result, TexError};
pub use expansion::{ExpansionConfig, Labelling, Mrf, alpha_expansion};
pub use fill::smooth_fill;
pub use poisson::{NO_CAMERA, PoissonConfig, PoissonReport, SeamPoisson};
pub use texel_graph::TexelGraph;
