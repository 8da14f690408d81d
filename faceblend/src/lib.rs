//! Seamless transitions between dynamic texture clips (Paier et al. 2015, §5).
//!
//! `faceblend` joins two texture clips inside a transition window: it registers the outgoing
//! clip's reference texture `T_last` onto the incoming clip's `T_first` with a
//! Laplacian-regularised control-mesh warp (eq. 21, [`registration`]), spreads that warp over
//! the window so that both clips meet at the same geometry with the least added motion per
//! frame ([`spread`]), and cross-dissolves them anisotropically — fast where the speed map is 1
//! (eyes, mouth), slow where it is 0 (skin) ([`dissolve`], [`speed_map`]). In the pipeline it
//! sits after `facegraph`, whose [`facecore::Schedule`] says for every output frame which frames
//! to blend and how far the warp and the dissolve have progressed, and before rendering.
//!
//! # Example
//! One transition, the way the end-to-end example drives it: build the blender once from the
//! two reference textures, the validity mask and the speed map, then blend each recipe of the
//! window, reading one frame of each clip at a time.
//! ```
//! use faceblend::{SpeedMap, TransitionBlender, TransitionConfig, WarpRamp, test_pair, window_steps};
//! use faceblend::facecore::Par;
//!
//! // Two 128² textures related by a smooth 3-texel warp (stand-ins for T_last and T_first).
//! let pair = test_pair::warped_pair(128, 3.0, 3, 7);
//! let mut cfg = TransitionConfig::default();
//! cfg.registration.spacing = 4.0; // 16 at 1024²
//! // Fast dissolve in a "mouth" box, slow elsewhere.
//! let fast = ndarray::Array2::from_shape_fn((128, 128), |(r, c)| (80..100).contains(&r) && (40..88).contains(&c));
//! let speed = SpeedMap::from_mask(&fast, 3.0, Par::Rayon)?;
//! let blender = TransitionBlender::new(&pair.last, &pair.first, &pair.mask, &speed, &cfg)?;
//! let report = blender.report().expect("registered");
//! assert!(report.rms_after < 0.5 * report.rms_before);
//!
//! // A window of 12 frames; the clips here are the reference frames repeated.
//! let steps = window_steps(0, 1, 0, 12, WarpRamp::Linear);
//! let mut out = ndarray::Array3::zeros(pair.last.dim());
//! for step in &steps {
//!     blender.blend_into(&pair.last, &pair.first, step, &mut out)?;
//! }
//! // The last output frame is the incoming frame itself.
//! assert!(out.iter().zip(pair.first.iter()).all(|(a, b)| (a - b).abs() < 1e-6));
//! # Ok::<(), faceblend::BlendError>(())
//! ```
//!
//! A lighting change between takes is best removed before any of that, when the clips are
//! built (`facetex`'s lighting normalisation); otherwise the dissolve carries it and short
//! transitions become abrupt.
//!
//! # Conventions
//! - Images are [`facecore::Image`]s (rows × columns × channels, `f32` in `[0, 1]`), texel
//!   centres at integer coordinates (facecore's convention).
//! - A warp is `W(T, Φ)(x) = T(x + d(x))` where `d` interpolates the control-vertex
//!   displacements `Φ` barycentrically over a regular triangulated [`ControlMesh`]; a dense
//!   *field* is an `Array3<f32>` of shape `(height, width, 2)` holding `[dx, dy]` in texels.
//!   Samples outside the texture are clamped to its border.
//! - The registration field `d` maps the outgoing reference onto the incoming one:
//!   `T_first(x) ≈ T_last(x + d(x))`.
//! - A validity mask is an `Array2<bool>` (rows × columns), true where the texture holds data.
//!
//! # Parallelism
//! The caller chooses it, as in faer: every kernel that may run on several threads takes a
//! [`facecore::Par`] — an argument of the free functions ([`warp::warp_into`],
//! [`warp::inverse_field`], [`filters::blur_plane`], [`ControlMesh::dense_field`],
//! [`Registration::field`], the [`SpeedMap`] constructors that blur), a field of the
//! configurations ([`RegistrationConfig::par`], [`TransitionConfig::par`] for a
//! [`TransitionBlender`]'s fields and frames, [`DissolveConfig::par`] for [`dissolve_into`];
//! [`TransitionConfig::with_par`] sets all three), or of a [`PackedClip`]
//! ([`PackedClip::with_par`]). `Par::Rayon` (every default) runs bands of rows on the current
//! rayon pool — the global one, or one the caller installs with rayon's `ThreadPool::install`,
//! as the [`SchedulePlayer`]'s background thread does; `Par::Seq` on the caller's thread. A
//! result never depends on the choice: each row or band is computed the same way and combined
//! in order (tests check `Par::Seq` = `Par::Rayon` bit for bit).
//!
//! # Features
//! - `rayon` (default): makes `Par::Rayon` parallel. Without it `Par::Rayon` runs serially;
//!   it does not choose the parallelism, the caller does.
#![deny(missing_docs)]

pub mod control_mesh;
pub mod dissolve;
pub mod error;
pub mod filters;
pub mod gate;
pub mod packed;
pub mod performance;
pub mod picture;
pub mod player;
mod pyramid;
pub mod registration;
pub mod score;
pub mod speed_map;
pub mod spread;
mod taps;
pub mod test_pair;
pub mod transition;
pub mod warp;

pub use control_mesh::ControlMesh;
pub use dissolve::{DissolveConfig, dissolve_into, dissolve_weight};
pub use error::{BlendError, Result};
pub use gate::{FrameGate, GateHold};
pub use packed::{FrameTexels, PackedClip};
pub use performance::{
    FRAME_RATE_SMOOTHING, FrameRate, MAX_FRAMES_PER_TICK, Performance, WaitPolicy,
};
pub use picture::transition_picture;
pub use player::{
    BackgroundPriority, ClipWeights, PlayerConfig, SchedulePlayer, SpeedChoice, TransitionKey,
    chain_schedule,
};
pub use registration::{
    Registration, RegistrationConfig, RegistrationReport, StopReason, register,
};
pub use score::{
    ChangeFigures, ScoreConfig, TransitionScorer, TransitionScores, TransitionsSummary,
};
pub use speed_map::{AutoSpeedConfig, SpeedMap};
pub use spread::{WarpRamp, check_window, window_steps};
pub use transition::{TransitionBlender, TransitionConfig};

/// The `facecore` this crate is built on, and its `nalgebra` and `ndarray`: use these paths
/// (`faceblend::ndarray::Array2`, …) rather than adding your own versions, so the types match.
pub use facecore;
pub use facecore::{nalgebra, ndarray};
