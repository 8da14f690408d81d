//! The error type of `faceblend`.

use facecore::{CoreError, Label, ShapeMismatch};

/// Everything that can go wrong in `faceblend`; each variant says what to fix.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum BlendError {
    /// An image, mask, speed map or displacement field has another size or channel count than
    /// the transition's reference textures (all textures, masks and speed maps of one
    /// transition share one texture size).
    #[error(transparent)]
    Shape(#[from] ShapeMismatch),
    /// The validity mask marks no texel (or too few to register).
    #[error(
        "the validity mask of {width}×{height} texels has {valid} valid texels, at least \
         {required} are needed: mark the texels the textures cover as `true`"
    )]
    EmptyMask {
        /// Mask width.
        width: usize,
        /// Mask height.
        height: usize,
        /// Valid texels found.
        valid: usize,
        /// Valid texels required.
        required: usize,
    },
    /// A transition window is longer than one of the clips it overlaps.
    #[error(
        "a transition window of {window} frames does not fit the {which} clip of {clip_frames} \
         frames: shorten the window to at most {clip_frames} or choose a longer clip"
    )]
    WindowTooLong {
        /// Requested window length.
        window: usize,
        /// `"outgoing"` or `"incoming"`.
        which: &'static str,
        /// Frames in that clip.
        clip_frames: usize,
    },
    /// A configuration value is out of range (non-finite, negative, zero where positive is
    /// required).
    #[error("invalid parameter {name} = {value}: {message}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// The offending value, printed.
        value: String,
        /// The valid range.
        message: String,
    },
    /// A transition step is inconsistent (progress outside `[0, 1]`, empty window, …).
    #[error("invalid transition step: {message}")]
    InvalidStep {
        /// What is wrong.
        message: String,
    },
    /// A schedule player was given another number of clips than the schedule names.
    #[error(
        "the schedule names {expected} clips but {found} frame sources were given: pass one \
         source per `Schedule::clips` entry, in the same order"
    )]
    ClipCount {
        /// `Schedule::clips.len()`.
        expected: usize,
        /// Sources given.
        found: usize,
    },
    /// A schedule refers to a clip index it does not list.
    #[error(
        "{context} names clip {clip}, but the schedule lists only {clips} clips: re-plan the \
         schedule against this clip database"
    )]
    UnknownClip {
        /// Where the reference is (an output frame or a transition).
        context: String,
        /// The clip index named.
        clip: usize,
        /// `Schedule::clips.len()`.
        clips: usize,
    },
    /// A schedule refers to a frame past the end of its clip.
    #[error(
        "{context} names frame {frame} of clip {clip} ('{label}'), which has {frames} frames: \
         re-plan the schedule against this clip database"
    )]
    FrameOutOfRange {
        /// Where the reference is (an output frame or a transition).
        context: String,
        /// The clip index.
        clip: usize,
        /// The clip's label.
        label: Label,
        /// The frame named.
        frame: usize,
        /// Frames in the clip.
        frames: usize,
    },
    /// A schedule's output frame refers to a transition it does not list.
    #[error(
        "output frame {output_frame} names transition {transition}, but the schedule lists only \
         {transitions}: re-plan the schedule"
    )]
    UnknownTransition {
        /// The output frame.
        output_frame: usize,
        /// The transition index named.
        transition: usize,
        /// `Schedule::transitions.len()`.
        transitions: usize,
    },
    /// A clip's frame source holds another number of frames than the schedule says.
    #[error(
        "clip {clip} ('{label}') has {found} frames but the schedule expects {expected}: pass \
         the texture clip the schedule was planned with"
    )]
    ClipFrames {
        /// The clip index.
        clip: usize,
        /// The clip's label.
        label: Label,
        /// Frames the schedule expects (`ScheduledClip::frames`).
        expected: usize,
        /// Frames the source holds.
        found: usize,
    },
    /// An output frame past the end of the schedule was asked for.
    #[error(
        "output frame {frame} asked for, but the schedule has {frames} frames (0..{frames}): \
         seek inside the schedule"
    )]
    SeekPastEnd {
        /// The frame asked for.
        frame: usize,
        /// Frames in the schedule.
        frames: usize,
    },
    /// Blend weights were asked for, but the player was given none.
    #[error(
        "no per-frame blendshape weights were given: call `SchedulePlayer::set_weights` with the \
         clips' weights (e.g. `ClipWeights::from_spans`)"
    )]
    NoWeights,
    /// Per-clip blendshape weights do not match the clips.
    #[error("blendshape weights of clip {clip}: {message}")]
    Weights {
        /// The clip index.
        clip: usize,
        /// What is wrong and what to pass instead.
        message: String,
    },
    /// An error of `facecore` (file I/O, decoding).
    #[error(transparent)]
    Core(#[from] CoreError),
}

/// `Result` with [`BlendError`].
pub type Result<T> = std::result::Result<T, BlendError>;

impl BlendError {
    pub(crate) fn size(
        what: impl Into<String>,
        expected: (usize, usize),
        found: (usize, usize),
    ) -> Self {
        BlendError::Shape(ShapeMismatch::new(
            what,
            (expected.0, expected.1, 1),
            (found.0, found.1, 1),
        ))
    }

    /// An image of `size` texels with `found` channels where `expected` are needed.
    pub(crate) fn channels(
        what: impl Into<String>,
        (w, h): (usize, usize),
        expected: usize,
        found: usize,
    ) -> Self {
        BlendError::Shape(ShapeMismatch::new(what, (w, h, expected), (w, h, found)))
    }

    pub(crate) fn param(name: &'static str, value: impl std::fmt::Display, message: &str) -> Self {
        BlendError::InvalidParameter {
            name,
            value: value.to_string(),
            message: message.to_string(),
        }
    }
}

/// Checks that `value` is finite and `> 0` (or `≥ 0` when `allow_zero`).
pub(crate) fn check_positive(name: &'static str, value: f64, allow_zero: bool) -> Result<()> {
    let ok = value.is_finite() && (value > 0.0 || (allow_zero && value >= 0.0));
    if ok {
        Ok(())
    } else if allow_zero {
        Err(BlendError::param(
            name,
            value,
            "must be finite and non-negative",
        ))
    } else {
        Err(BlendError::param(
            name,
            value,
            "must be finite and positive",
        ))
    }
}
