//! Shared data types of the face re-animation crates.
//!
//! `facecore` holds what every stage of video-based facial re-animation (Paier et al. 2015)
//! shares: triangle meshes with UV seams and blendshapes (eq. 3), calibrated cameras with the
//! projection of eq. (1)–(2) and its Jacobian (eq. 9), head poses, `f32` images with their
//! filters and file I/O, one perspective-correct rasterizer with free-viewpoint rendering (and
//! the [`footprint`] of texels a view reads), UV
//! texel maps, clips, playback schedules and the export for game engines. The algorithm crates (`facetrack`, `facetex`, `faceblend`, `facegraph`) depend on it
//! and never on each other.
//!
//! # Conventions (written once, here)
//! - **Geometry** is `f64` (nalgebra), **pixels** `f32` (ndarray, rows × columns × channels,
//!   values in `[0, 1]` as stored in the file, not linearised).
//! - **Pixel centres** sit at integer coordinates: pixel `(row r, column c)` is the point
//!   `(x = c, y = r)`; the top-left pixel's centre is the origin (as in OpenCV and `rig.json`).
//! - **Cameras** follow eq. (1)–(2): camera coordinates `R_cᵀ (X − t_c)`, `z > 0` in front,
//!   `u = c − diag(f) [x/z, y/z]`. See [`camera`] for the conversion from OpenCV's `K [R|t]`.
//! - **Poses** map model coordinates to world: `X = R (v + Σ λ_k b_k) + t`; rotations in radians.
//! - **Triangles** wind counter-clockwise seen from outside.
//! - **UVs** have their origin at the bottom-left of the texture, `v` up (OBJ); texel
//!   `(row r, column c)` of a `W×H` texture has its centre at `u = (c + ½)/W`, `v = 1 − (r + ½)/H`.
//!
//! # Example
//! ```
//! use facecore::{Camera, nalgebra::{Point3, Vector3}};
//! let cam = Camera::look_at("cam0", 640, 480, Point3::new(0.0, 0.0, 1.0), Point3::origin(),
//!                           Vector3::y(), 0.8)?;
//! let u = cam.project(&Point3::origin()).expect("in front");
//! assert!((u.x - 319.5).abs() < 1e-9 && (u.y - 239.5).abs() < 1e-9);
//! # Ok::<(), facecore::CoreError>(())
//! ```
//!
//! # Features
//! - `rayon` (default): parallel rasterization (several views, or one view in bands of rows)
//!   and shading, where a [`Par`] allows it; results never depend on the thread count.
//! - `synthetic`: the synthetic test actor (module `synthetic`) used by tests, benches and examples.
#![deny(missing_docs)]

pub mod camera;
pub mod clip;
pub mod dataset;
pub mod decimate;
pub mod error;
pub mod export;
pub mod footprint;
pub mod image;
pub mod limits;
pub mod mesh;
pub mod obj;
pub mod output;
pub mod par;
pub mod pose;
pub mod rand;
pub mod raster;
pub mod render;
pub mod rig;
pub mod schedule;
#[cfg(feature = "synthetic")]
pub mod synthetic;
pub mod texel_map;
pub mod video;

pub use camera::{Camera, CameraId, Distortion};
pub use clip::{ClipAnnotation, ClipSpan, FrameSource, Label, TextureClip};
pub use dataset::{Dataset, DatasetWriter, FiducialPoint, FrameStorage, Keyframe};
pub use decimate::{DecimateConfig, Decimation, decimate};
pub use error::{BoxError, CoreError, Result, ShapeMismatch};
pub use footprint::TexelFootprint;
pub use image::{BitDepth, Image, load_image, load_rgb, save_png};
pub use mesh::{Blendshape, BoundingSphere, TriMesh, TriangleId};
pub use output::OutputDir;
pub use par::Par;
pub use pose::Pose;
pub use raster::{NO_TRIANGLE, RasterBuffer, ScreenVertex, Texels};
pub use render::{Background, RenderOptions, Renderer, View};
pub use rig::Rig;
pub use schedule::{FrameRecipe, FrameRef, Schedule, Transition, TransitionStep};
pub use texel_map::TexelMap;

pub use nalgebra;
pub use ndarray;
