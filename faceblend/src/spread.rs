//! Spreading the registration warp over the transition window (§5.1) and building the window's
//! steps.
//!
//! At window step `k` of `n` the warp progress is `p_k` (a ramp from 0 to 1); the outgoing frame
//! is drawn with `p_k · Φ` and the incoming one with `(1 − p_k) · Φ⁻¹` (see
//! [`TransitionBlender`](crate::TransitionBlender)), so at `k = n − 1` the outgoing frame is
//! warped all the way onto the incoming clip's geometry, at `k = 0` the incoming frame onto
//! the outgoing clip's, and in between both meet at the same intermediate geometry. The motion
//! added to a frame between steps is `(p_{k+1} − p_k) · |Φ|`: the [`WarpRamp::Linear`] ramp
//! gives the smallest possible largest added motion, `|Φ| / (n − 1)` per frame (about 0.14
//! texels a frame for an 8-texel warp over the paper's `n = 60`), so it is the default;
//! [`WarpRamp::SmoothStep`] starts and ends at zero velocity at the cost of 1.5× the peak.

use facecore::{FrameRef, TransitionStep};

use crate::error::{BlendError, Result};

/// The paper's window length: 60 frames at 59 fps.
pub const DEFAULT_WINDOW: usize = 60;

/// The shape of the warp progress over the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WarpRamp {
    /// `p = k / (n − 1)`: the least added motion per frame.
    #[default]
    Linear,
    /// `p = 3u² − 2u³`, `u = k / (n − 1)`: zero velocity at both ends, peak 1.5× the linear.
    SmoothStep,
}

impl WarpRamp {
    /// Warp progress at step `k` of a window of `len` frames (1 for a one-frame window).
    #[must_use]
    pub fn progress(self, k: usize, len: usize) -> f64 {
        let u = linear_progress(k, len);
        match self {
            WarpRamp::Linear => u,
            WarpRamp::SmoothStep => u * u * (3.0 - 2.0 * u),
        }
    }

    /// The largest warp progress added between two consecutive steps.
    #[must_use]
    pub fn max_step(self, len: usize) -> f64 {
        (1..len)
            .map(|k| self.progress(k, len) - self.progress(k - 1, len))
            .fold(0.0, f64::max)
    }
}

/// `k / (n − 1)`, clamped to `[0, 1]` (1 for a one-frame window).
#[must_use]
pub fn linear_progress(k: usize, len: usize) -> f64 {
    if len <= 1 {
        1.0
    } else {
        (k as f64 / (len - 1) as f64).clamp(0.0, 1.0)
    }
}

/// Checks that a window of `len` frames fits both clips.
///
/// # Errors
/// [`BlendError::WindowTooLong`] naming the clip that is too short,
/// [`BlendError::InvalidStep`] for an empty window.
pub fn check_window(len: usize, outgoing_frames: usize, incoming_frames: usize) -> Result<()> {
    if len == 0 {
        return Err(BlendError::InvalidStep {
            message: "a transition window needs at least one frame".into(),
        });
    }
    if len > outgoing_frames {
        return Err(BlendError::WindowTooLong {
            window: len,
            which: "outgoing",
            clip_frames: outgoing_frames,
        });
    }
    if len > incoming_frames {
        return Err(BlendError::WindowTooLong {
            window: len,
            which: "incoming",
            clip_frames: incoming_frames,
        });
    }
    Ok(())
}

/// The steps of one transition window: step `k` blends incoming frame `incoming_first + k` of
/// clip `incoming_clip`, with the warp progress of `ramp` and a linear dissolve progress.
#[must_use]
pub fn window_steps(
    transition: usize,
    incoming_clip: usize,
    incoming_first: usize,
    len: usize,
    ramp: WarpRamp,
) -> Vec<TransitionStep> {
    (0..len)
        .map(|k| TransitionStep {
            transition_index: transition,
            incoming: FrameRef {
                clip: incoming_clip,
                frame: incoming_first + k,
            },
            step: k,
            len,
            warp_progress: ramp.progress(k, len),
            dissolve_progress: linear_progress(k, len),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn ramps_run_from_zero_to_one() {
        for ramp in [WarpRamp::Linear, WarpRamp::SmoothStep] {
            assert_relative_eq!(ramp.progress(0, 60), 0.0);
            assert_relative_eq!(ramp.progress(59, 60), 1.0);
        }
        assert_relative_eq!(WarpRamp::Linear.max_step(60), 1.0 / 59.0, epsilon = 1e-12);
        assert!(WarpRamp::SmoothStep.max_step(60) > 1.4 / 59.0);
    }

    #[test]
    fn window_longer_than_a_clip_is_an_error() {
        assert!(check_window(60, 100, 100).is_ok());
        assert!(matches!(
            check_window(60, 30, 100),
            Err(BlendError::WindowTooLong {
                which: "outgoing",
                ..
            })
        ));
        assert!(matches!(
            check_window(60, 100, 59),
            Err(BlendError::WindowTooLong {
                which: "incoming",
                ..
            })
        ));
    }
}
