//! Dynamic texture mosaics from multi-view video (paper §4.3, eq. 15–20).
//!
//! `facetex` turns a clip of calibrated multi-view frames and the tracked head poses into a
//! sequence of texture mosaics: every triangle of the proxy mesh is labelled with the camera it
//! is textured from by minimising the energy of eq. (15) (quality, seams, temporal stability)
//! with alpha-expansion over Boykov–Kolmogorov max-flow, every texel is sampled from its
//! triangle's camera, the cameras' colours are matched (Reinhard et al. 2001) and what is left
//! at the seams is concealed by a Poisson correction in texture space; texels no camera sees are
//! filled from a still texture or smoothly. It sits between `facetrack` (poses) and `faceblend`
//! (transitions) and depends on `facecore` only.
//!
//! | stage | module | paper |
//! |---|---|---|
//! | visibility and projected areas | [`visibility`] | eq. 16–17 |
//! | data term (camera quality per triangle) | [`data_term`] | eq. 16–17 |
//! | seam term (colour difference along shared edges) | [`seam_term`] | eq. 18–19 |
//! | labelling energy (temporal term, windows over a clip) | [`energy`] | eq. 15, 20 |
//! | max-flow, alpha-expansion | [`maxflow`], [`expansion`] | (Boykov et al.) |
//! | per-camera layers, mosaic | [`mosaic`] | §4.3 |
//! | colour matching | [`colour`] | §4.3 (Reinhard) |
//! | texel graph, Poisson seams | [`texel_graph`], [`poisson`] | §4.3 |
//! | hole filling | [`fill`] | §4.3 |
//! | the per-clip builder gluing them | [`pipeline`] | §4.3 |
//! | lighting normalisation between clips | [`lighting`] | beyond the paper (§6–7) |
//! | clips of a dataset built and written | [`clips`] | §4.3 |
//! | scores against ground truth | [`score`] | — |
//!
//! # Example
//! ```
//! use facecore::synthetic::{SyntheticActor, SyntheticConfig};
//! use facetex::{TextureBuilder, TextureConfig};
//!
//! let actor = SyntheticActor::new(SyntheticConfig {
//!     triangles: 2_000,
//!     ..SyntheticConfig::small().with_image_size(160, 120).with_frames_per_clip(2)
//! })?;
//! let poses: Vec<_> = (0..2).map(|f| actor.pose(f)).collect();
//! let mut builder = TextureBuilder::new(&actor.mesh, &actor.rig, 64, TextureConfig::default())?;
//! let mut textures = Vec::new();
//! let report = builder.build_clip(
//!     &poses,
//!     |f| Ok(actor.render(f)),              // the frame's images, one per camera
//!     |out| { textures.push(out.texture.clone()); Ok(()) },
//!     |_stage, _frame| {},                  // progress
//! )?;
//! assert_eq!(textures.len(), 2);
//! assert_eq!(textures[0].dim(), (64, 64, 3));
//! assert!(report.labelling.energy.is_finite());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! A whole dataset folder, every clip written as a [`facecore::TextureClip`] with its lighting
//! normalised, in one call ([`write_texture_clips`]):
//! ```no_run
//! use facetex::{ClipsConfig, ClipsJob, write_texture_clips};
//!
//! let ds = facecore::Dataset::open("capture")?;
//! let poses = facecore::pose::PoseFile::load("capture/poses.json", ds.mesh.blendshapes.len())?;
//! let poses: Vec<_> = (0..ds.num_frames).filter_map(|f| poses.pose_at(f)).collect();
//! let spans = ds.spans();
//! let job = ClipsJob { poses: &poses, spans: &spans, build: None, out_dir: "textures".as_ref() };
//! let report = write_texture_clips(&ds, 512, ClipsConfig::default(), &job, None, |_| {})?;
//! println!("{:?}", report.summary());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Conventions
//! Those of `facecore` (camera eq. 1–2, pixel centres at integers, UV origin bottom-left,
//! images `rows × columns × channels` in `[0, 1]`). Camera images and textures have 3 channels.
//! Labels are camera indices in rig order (`u16`), [`NO_LABEL`] (`u16::MAX`) for none, in every
//! stage. Callbacks return `Result<_, facecore::BoxError>` (as in every crate of the workspace)
//! and come back as [`TexError::Callback`]. The `ndarray` and `nalgebra` of the public
//! signatures are re-exported ([`ndarray`], [`nalgebra`]): use them rather than your own, so the
//! versions agree.
//! Everything is deterministic, with or without threads.
//!
//! # Features
//! - `rayon` (default): parallel rasterization, layer sampling, seam costs, colour and Poisson
//!   steps; results are identical without it.
#![deny(missing_docs)]

pub mod clips;
pub mod colour;
pub mod data_term;
pub mod energy;
pub mod error;
pub mod expansion;
pub mod fill;
pub mod lighting;
pub mod maxflow;
pub mod mosaic;
pub mod pipeline;
pub mod poisson;
pub mod score;
pub mod seam_term;
pub mod texel_graph;
pub mod visibility;

pub use clips::{
    ClipEvent, ClipScores, ClipWriter, ClipsConfig, ClipsJob, ClipsReport, ClipsSummary, TruthFn,
    WrittenClip, clip_dir, write_texture_clips,
};
pub use colour::{ColourConfig, ColourMatch, ColourSpace};
pub use energy::{ClipLabels, EnergyConfig, LabelReport, Labeller};
pub use error::{Result, TexError};
pub use expansion::{ExpansionConfig, Labelling, Mrf, alpha_expansion};
pub use fill::{seen_mask, smooth_fill};
pub use lighting::{LightingConfig, LightingGain};
pub use mosaic::NO_LABEL;
pub use pipeline::{
    ClipReport, FrameOutput, FrameReport, Stage, TextureBuilder, TextureConfig, seam_jump,
};
pub use poisson::{PoissonConfig, PoissonReport, SeamPoisson};
pub use score::{PsnrMean, mean_abs_change, psnr_seen};
pub use texel_graph::TexelGraph;
pub use visibility::{Visibility, VisibilityConfig};

/// The `facecore` this crate is built on, and its `nalgebra` and `ndarray`: use these paths
/// (`facetex::ndarray::Array2`, …) rather than adding your own versions, so the types match.
pub use facecore;
pub use facecore::{nalgebra, ndarray};
