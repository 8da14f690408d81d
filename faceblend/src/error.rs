//! The error type of `faceblend`.

use facecore::CoreError;

/// Everything that can go wrong in `faceblend`; each variant says what to fix.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum BlendError {
    /// Two images (or an image and a map) of one transition differ in size.
    #[error(
        "{what}: expected {expected_width}×{expected_height}, found {found_width}×{found_height} \
         (all textures, masks and speed maps of one transition must share one texture size)"
    )]
    SizeMismatch {
        /// Which input.
        what: String,
        /// Expected width in texels.
        expected_width: usize,
        /// Expected height in texels.
        expected_height: usize,
        /// Actual width in texels.
        found_width: usize,
        /// Actual height in texels.
        found_height: usize,
    },
    /// An image has another channel count than the transition's reference textures.
    #[error("{what}: expected {expected} channels, found {found}")]
    ChannelMismatch {
        /// Which input.
        what: String,
        /// Expected channel count.
        expected: usize,
        /// Actual channel count.
        found: usize,
    },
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
        BlendError::SizeMismatch {
            what: what.into(),
            expected_width: expected.0,
            expected_height: expected.1,
            found_width: found.0,
            found_height: found.1,
        }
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
