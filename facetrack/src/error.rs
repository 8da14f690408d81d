//! The error type of `facetrack`.
//!
//! Errors are for input that cannot be used as given (wrong camera count, wrong image sizes,
//! unknown fiducial vertices, too few fiducials, non-finite poses, a bad configuration). A frame
//! that cannot be tracked is *not* an error: it is a [`crate::TrackReport`] whose verdict says
//! [`crate::Verdict::Lost`] and why.

use facecore::{BoxError, CoreError, ShapeMismatch};

/// Everything that can go wrong in `facetrack`: each variant says what to fix.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// An error of the shared crate (I/O, dataset, mesh or pose validation).
    #[error(transparent)]
    Core(#[from] CoreError),
    /// A multi-view frame has another number of images than the rig has cameras.
    #[error(
        "{what}: {found} images for a rig of {expected} cameras; pass one image per camera, in rig order"
    )]
    CameraCount {
        /// Which frame.
        what: String,
        /// Cameras in the rig.
        expected: usize,
        /// Images given.
        found: usize,
    },
    /// An image or buffer has another size than its camera's (or the render's): `what` names
    /// the frame and the camera.
    #[error(transparent)]
    Shape(#[from] ShapeMismatch),
    /// An image has a channel count other than 1 (grey) or 3 (colour), or holds non-finite values.
    #[error("{what}, camera '{camera}': {message}")]
    InvalidImage {
        /// Which frame.
        what: String,
        /// The camera's name.
        camera: String,
        /// What is wrong.
        message: String,
    },
    /// A fiducial point names a mesh vertex that does not exist.
    #[error(
        "fiducial {index} names vertex {vertex} but the mesh has {vertices} vertices (indices are 0-based `v` lines of mesh.obj)"
    )]
    UnknownVertex {
        /// Position of the point in the keyframe's list.
        index: usize,
        /// The vertex it names.
        vertex: usize,
        /// Vertices in the mesh.
        vertices: usize,
    },
    /// A fiducial point names a camera that is not in the rig.
    #[error("fiducial {index} names camera '{camera}', which is not in the rig")]
    UnknownCamera {
        /// Position of the point in the keyframe's list.
        index: usize,
        /// The camera name it gives.
        camera: String,
    },
    /// A fiducial point has a non-finite pixel position.
    #[error("fiducial {index} has a non-finite pixel position {uv:?}")]
    InvalidFiducial {
        /// Position of the point in the keyframe's list.
        index: usize,
        /// The position.
        uv: [f64; 2],
    },
    /// Fewer fiducial equations (two per point) than unknowns (6 + number of blendshapes).
    #[error(
        "{found} fiducial points give {} equations, fewer than the {unknowns} unknowns (rotation, translation, {} blendshape weights): give at least {} points",
        2 * found, unknowns.saturating_sub(6), unknowns.div_ceil(2)
    )]
    TooFewFiducials {
        /// Points given.
        found: usize,
        /// Unknowns to solve for.
        unknowns: usize,
    },
    /// The fiducial least-squares problem is singular (e.g. all points on one vertex or line).
    #[error(
        "the fiducial fit is singular: {message}; spread the points over the face and over several cameras"
    )]
    SingularFiducials {
        /// What was degenerate.
        message: String,
    },
    /// The fiducials cannot give a reliable keyframe pose: their geometry (repeated points,
    /// points on one spot or line) or the residual of the fit after dropping the outliers it
    /// may drop.
    #[error("the keyframe fiducials are unreliable: {reason}")]
    UnreliableFiducials {
        /// What is wrong and how to fix it.
        reason: String,
        /// Indices (in the keyframe's list) of the points dropped as outliers before giving up.
        dropped: Vec<usize>,
    },
    /// A pose is unusable (non-finite, not a rotation, wrong number of weights).
    #[error("invalid {what} pose: {message}")]
    InvalidPose {
        /// Which pose (seed, keyframe…).
        what: String,
        /// What is wrong.
        message: String,
    },
    /// [`crate::Tracker::track`] was called before a keyframe was set.
    #[error("no keyframe: call Tracker::set_keyframe (or init_from_fiducials) before tracking")]
    NoKeyframe,
    /// A configuration value is out of its valid range.
    #[error("invalid tracker configuration {name}: {message}")]
    InvalidConfig {
        /// The field.
        name: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A callback of the caller (a frame reader) failed; `source` is its error, unchanged.
    #[error("a callback failed: {source}")]
    Callback {
        /// What the callback returned.
        source: BoxError,
    },
    /// Frames were lost and [`crate::LostFramePolicy::Fail`] asks for an error rather than a
    /// substitute pose.
    #[error(
        "{} frames lost ({}): choose LostFramePolicy::Interpolate or HoldLast to fill them, or add a keyframe near them",
        frames.len(), frame_list(frames)
    )]
    LostFrames {
        /// The lost frames, in capture order.
        frames: Vec<usize>,
    },
    /// Every tracked frame of a capture was lost: nothing but the keyframes has a pose.
    #[error(
        "all {tracked} tracked frames were lost (first reason: {reason}): check the keyframe's fiducials, that the frames are the capture's and that the rig matches them"
    )]
    AllFramesLost {
        /// Frames tracked (all but the keyframes).
        tracked: usize,
        /// Why the first of them was lost.
        reason: String,
    },
    /// A keyframe is outside the capture or given twice.
    #[error("keyframe at frame {frame}: {message}")]
    InvalidKeyframe {
        /// The keyframe's frame.
        frame: usize,
        /// What is wrong.
        message: String,
    },
}

/// The first few frames of a list, for messages.
fn frame_list(frames: &[usize]) -> String {
    const SHOWN: usize = 10;
    let head: Vec<String> = frames.iter().take(SHOWN).map(ToString::to_string).collect();
    if frames.len() > SHOWN {
        format!("{}, …", head.join(", "))
    } else {
        head.join(", ")
    }
}

/// `Result` with [`TrackError`].
pub type Result<T> = std::result::Result<T, TrackError>;
