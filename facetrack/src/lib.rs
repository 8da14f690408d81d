//! Head pose and jaw tracking by linearised analysis-by-synthesis (Paier et al. 2015, §4.2).
//!
//! `facetrack` finds, for every multi-view frame of a capture, the rigid head pose `(R, t)` and
//! the blendshape weights `λ` (the paper's single jaw blendshape, or any number `K ≥ 0`) of a
//! proxy mesh. A keyframe is initialised from a few fiducial points (eq. 1–3, Levenberg-Marquardt
//! on reprojection error); every other frame is tracked against that keyframe by minimising the
//! optical-flow error of eq. (13) between the frame `I` and the keyframe re-rendered at the
//! current estimate `J`, with the per-pixel motion Jacobians of eq. (9)–(12), solved as the
//! normal equations of eq. (14) by Gauss-Newton, coarse to fine, robustly weighted and damped.
//! Its poses feed `facetex` (dynamic textures).
//!
//! | paper | module |
//! |---|---|
//! | fiducial keyframe init (eq. 1–3) | [`fiducials`] |
//! | `J_c^s`, keyframe rendered at the estimate | [`render`] |
//! | `A_{u,c}` (eq. 8–12) | [`jacobian`] |
//! | normal equations (eq. 13–14) | [`normal_equations`] |
//! | data term of eq. (13) per camera: render at the estimate, `J`, `I`, rows, gain and bias | [`photometric`] |
//! | Gauss-Newton loop, pyramid, damping, step acceptance | [`tracker`] |
//! | per-frame report, lost reasons | [`report`] |
//! | a run of frames from a keyframe, re-anchoring, lost-frame rules | [`sequence`] |
//! | a whole capture from its keyframes, lost-frame policy | [`capture`] |
//! | vertex reprojection error and tracking score against ground truth | [`score`] |
//!
//! # Example
//! Fit a keyframe pose to fiducial points (here exact projections of a known pose):
//! ```
//! use facetrack::{Tracker, TrackerConfig};
//! use facecore::{Camera, FiducialPoint, Keyframe, Pose, Rig, TriMesh};
//! use facecore::nalgebra::{Point2, Point3, Vector3};
//!
//! // A small closed mesh (an octahedron) and two cameras looking at the origin.
//! let p = |x, y, z| Point3::new(x, y, z);
//! let positions = vec![p(0.1, 0., 0.), p(-0.1, 0., 0.), p(0., 0.12, 0.), p(0., -0.12, 0.),
//!                      p(0., 0., 0.09), p(0., 0., -0.09)];
//! let tris = vec![[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
//! let mesh = TriMesh::new(positions, vec![Point2::new(0.5, 0.5)], tris, vec![[0, 0, 0]; 8])?;
//! let cam = |name: &str, x: f64| Camera::look_at(name, 640, 480, Point3::new(x, 0.0, 1.0),
//!                                                Point3::origin(), Vector3::y(), 0.8);
//! let rig = Rig::new(vec![cam("left", -0.3)?, cam("right", 0.3)?])?;
//! let truth = Pose::from_axis_angle(Vector3::new(0.1, 0.3, -0.05), Vector3::new(0.01, -0.02, 0.03), vec![]);
//! let points = (0..6).flat_map(|v| rig.cameras.iter().map(move |c| (v, c)))
//!     .map(|(v, c)| {
//!         let u = c.project(&truth.transform(&mesh.positions[v])).expect("in front");
//!         FiducialPoint { camera: c.name.clone(), vertex: v, uv: [u.x, u.y] }
//!     })
//!     .collect();
//! let tracker = Tracker::new(&mesh, &rig, TrackerConfig::default())?;
//! let fit = tracker.fit_fiducials(&Keyframe { frame: 0, points }, None)?;
//! assert!(fit.rms_px < 1e-6);
//! assert!(fit.pose.angle_to(&truth) < 1e-6);
//! # Ok::<(), facetrack::TrackError>(())
//! ```
//! Tracking then runs as
//! `tracker.init_from_fiducials(&keyframe, &frames_at_keyframe)?` (or
//! [`Tracker::set_keyframe`] with a known pose), followed by
//! `tracker.track(&frames, &previous_pose)?` per frame, [`Tracker::track_sequence`] for a run of
//! frames, or — the usual call — [`Tracker::track_capture`] for every frame of a capture from its
//! keyframes, with a [`LostFramePolicy`]:
//! ```no_run
//! # fn main() -> Result<(), facecore::BoxError> {
//! use facetrack::{CaptureOptions, Tracker, TrackerConfig, TrackingScore};
//! let ds = facecore::Dataset::open("capture")?;
//! let mut tracker = Tracker::new(&ds.mesh, &ds.rig, TrackerConfig::default())?;
//! let capture = tracker.track_capture(
//!     ds.num_frames,
//!     ds.keyframes.iter().cloned(),
//!     |f| Ok(ds.read_frame(f)?),
//!     &CaptureOptions::default(),
//!     |p| eprint!("\r{}/{}", p.done, p.total),
//! )?;
//! println!("lost frames: {:?}", capture.lost());
//! if let Some(truth) = ds.ground_truth()? {
//!     let score = TrackingScore::of_capture(&ds.mesh, &ds.rig, &capture, &truth);
//!     println!("{:.3} px", score.mean_px);
//! }
//! # Ok(()) }
//! ```
//! Callbacks (frame readers) return `Result<_, facecore::BoxError>`, so `?` works inside them on
//! any error; what they return comes back as [`TrackError::Callback`].
//!
//! # Conventions
//! Those of `facecore` (camera eq. 1–2, pixel centres at integers, poses model → world). The
//! rotation increment pivots about the world position of the mesh's bounding-box centre
//! ([`facecore::TriMesh::centre`]). Images may be grey or colour; tracking uses grey (Rec. 601)
//! values as stored in the files (no linearisation). The blendshape column of eq. (12) is `+R b`
//! (see [`jacobian`]).
//!
//! # Features
//! - `rayon` (default): cameras are evaluated in parallel; results are identical to the serial
//!   path (per-camera sums are added in camera order).
#![deny(missing_docs)]

pub mod capture;
pub mod config;
pub mod error;
pub mod fiducials;
pub mod jacobian;
pub mod normal_equations;
pub mod photometric;
pub mod render;
pub mod report;
pub mod score;
pub mod sequence;
pub mod tracker;

pub use capture::{
    CaptureFrame, CaptureKeyframe, CaptureOptions, CaptureProgress, CaptureReport, CaptureSummary,
    KeyframeInit, LostFramePolicy, PoseSource, interpolate_pose,
};
pub use config::{RobustLoss, TrackerConfig};
pub use error::{Result, TrackError};
pub use report::{
    KeyframeFit, LevelReport, LostReason, SequenceReport, TrackReport, TrackedFrame, Verdict,
};
pub use score::{
    DriftWindows, ReprojectionError, TrackingScore, WeightError, vertex_reprojection_error,
};
pub use sequence::SequenceOptions;
pub use tracker::{Evaluation, Tracker};

/// The `facecore` this crate is built on, and its `nalgebra` and `ndarray`: use these paths
/// (`facetrack::ndarray::Array2`, …) rather than adding your own versions, so the types match.
pub use facecore;
pub use facecore::{nalgebra, ndarray};
