//! Tracking a run of frames from a keyframe, streaming the frames, and judging each tracked frame
//! against the frames before it (lost-frame rules).

use facecore::{BoxError, Image, Keyframe, Pose};

use crate::error::{Result, TrackError};
use crate::report::{LostReason, SequenceReport, TrackReport, TrackedFrame, Verdict};
use crate::tracker::Tracker;

/// Options of [`Tracker::track_sequence`]: re-anchoring keyframes and the rules that mark a
/// tracked frame lost. Every field has a documented default.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceOptions {
    /// Later keyframes with fiducials: when the sequence reaches one of their frames, the pose is
    /// re-fitted to its fiducials (seeded with the tracked pose) and that frame becomes the new
    /// tracking reference (re-anchoring). Its report has [`Verdict::Keyframe`]. Default none.
    pub anchors: Vec<Keyframe>,
    /// The valid range `[min, max]` of every blendshape weight `λ_k` (eq. 3). A blendshape's
    /// offsets are its full expression (the jaw fully open at `λ = 1`, neutral at 0), so a
    /// weight outside `[0, 1]` by more than a tenth of the full motion is an expression the
    /// model cannot make: the solver has explained the images wrongly and the frame is lost
    /// ([`LostReason::WeightOutOfRange`]). Default `(-0.1, 1.1)`.
    pub blend_range: (f64, f64),
    /// A frame whose root-mean-square residual exceeds this many times the running median of the
    /// residuals before it (over [`Self::residual_window`] frames) plus
    /// [`Self::residual_jump_floor`] is lost ([`LostReason::ResidualJump`]). Default 3.
    /// Residuals are in intensity units and measured in pixels of the images, so the rule does
    /// not depend on the capture's world unit.
    pub residual_jump: f64,
    /// The absolute part of the jump threshold, in intensity units (images in `[0, 1]`).
    /// Default 0.05. A new expression is not a tracking failure, yet it raises the residual far
    /// more than any factor could allow when the baseline is small. On the synthetic actor without
    /// noise the neutral frames leave 0.002–0.015 and a blink or the surprise clip raises it to
    /// 0.044 (320 × 180) or 0.050 (1280 × 720), up to 9× the running median, while the poses stay
    /// well under a tenth of a pixel from the truth; over the 330 frames at 1280 × 720 no
    /// residual exceeds 0.65 of this threshold.
    pub residual_jump_floor: f64,
    /// Frames of the running median of [`Self::residual_jump`]: the residuals of the last this
    /// many frames that reached a residual (tracked or lost by a jump, so that a lasting change
    /// of the images — a new expression, new lighting — becomes the new normal within half a
    /// window instead of losing every later frame). The rule applies from the
    /// [`MIN_RESIDUAL_HISTORY`]-th frame of a run on. Default 15.
    pub residual_window: usize,
}

/// Fewest residuals of earlier frames before [`SequenceOptions::residual_jump`] judges a frame.
pub const MIN_RESIDUAL_HISTORY: usize = 3;

impl Default for SequenceOptions {
    fn default() -> Self {
        SequenceOptions {
            anchors: Vec::new(),
            blend_range: (-0.1, 1.1),
            residual_jump: 3.0,
            residual_jump_floor: 0.05,
            residual_window: 15,
        }
    }
}

impl SequenceOptions {
    /// Checks the ranges of the lost-frame rules.
    ///
    /// # Errors
    /// [`TrackError::InvalidConfig`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let (lo, hi) = self.blend_range;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(TrackError::InvalidConfig {
                name: "blend_range",
                message: format!("({lo}, {hi}) must be finite with min < max"),
            });
        }
        if !(self.residual_jump.is_finite() && self.residual_jump > 1.0) {
            return Err(TrackError::InvalidConfig {
                name: "residual_jump",
                message: format!("{} must exceed 1 and be finite", self.residual_jump),
            });
        }
        if !(self.residual_jump_floor.is_finite() && self.residual_jump_floor >= 0.0) {
            return Err(TrackError::InvalidConfig {
                name: "residual_jump_floor",
                message: format!(
                    "{} must be non-negative and finite",
                    self.residual_jump_floor
                ),
            });
        }
        if self.residual_window < MIN_RESIDUAL_HISTORY {
            return Err(TrackError::InvalidConfig {
                name: "residual_window",
                message: format!(
                    "{} must be at least {MIN_RESIDUAL_HISTORY}",
                    self.residual_window
                ),
            });
        }
        Ok(())
    }

    /// The residual above which a frame is lost when the running median is `median`:
    /// `residual_jump · median + residual_jump_floor`.
    #[must_use]
    pub fn jump_threshold(&self, median: f64) -> f64 {
        self.residual_jump * median + self.residual_jump_floor
    }

    /// The first blendshape weight of `pose` outside [`Self::blend_range`], as a lost reason.
    #[must_use]
    pub fn weight_out_of_range(&self, pose: &Pose) -> Option<LostReason> {
        let (min, max) = self.blend_range;
        pose.blend
            .iter()
            .position(|w| !(min..=max).contains(w))
            .map(|index| LostReason::WeightOutOfRange {
                index,
                value: pose.blend[index],
                min,
                max,
            })
    }
}

/// The residuals of the last frames of a run, for the jump rule of
/// [`SequenceOptions::residual_jump`].
#[derive(Debug, Clone, Default)]
struct ResidualHistory {
    recent: std::collections::VecDeque<f64>,
    sorted: Vec<f64>,
}

impl ResidualHistory {
    /// The median of the recent residuals, once there are enough of them.
    fn median(&mut self) -> Option<f64> {
        if self.recent.len() < MIN_RESIDUAL_HISTORY {
            return None;
        }
        self.sorted.clear();
        self.sorted.extend(self.recent.iter().copied());
        self.sorted.sort_by(f64::total_cmp);
        let n = self.sorted.len();
        Some(if n % 2 == 1 {
            self.sorted[n / 2]
        } else {
            0.5 * (self.sorted[n / 2 - 1] + self.sorted[n / 2])
        })
    }

    fn push(&mut self, r: f64, window: usize) {
        if r.is_finite() {
            self.recent.push_back(r);
            while self.recent.len() > window {
                self.recent.pop_front();
            }
        }
    }
}

/// The constant-velocity prediction `P₁ ∘ P₀⁻¹ ∘ P₁` (rigid part) with linearly extrapolated
/// blendshape weights.
#[must_use]
pub fn constant_velocity(prev: &Pose, prev2: &Pose) -> Pose {
    let motion = prev.compose(&prev2.inverse());
    let mut p = motion.compose(prev);
    p.blend = prev
        .blend
        .iter()
        .zip(&prev2.blend)
        .map(|(a, b)| 2.0 * a - b)
        .collect();
    p
}

/// The seed of the next frame: the previous pose, or with `constant_velocity` its
/// extrapolation from the two previous poses ([`constant_velocity`]), the blendshape weights
/// clamped into [`SequenceOptions::blend_range`] (a weight that jumped from 0 to 1 between two
/// frames would otherwise seed the next at 2, a frame the tracker must climb back from).
#[must_use]
pub fn seed_pose(
    prev: &Pose,
    prev2: Option<&Pose>,
    constant_velocity_on: bool,
    options: &SequenceOptions,
) -> Pose {
    let mut seed = match (prev2, constant_velocity_on) {
        (Some(p2), true) => constant_velocity(prev, p2),
        _ => prev.clone(),
    };
    let (lo, hi) = options.blend_range;
    for w in &mut seed.blend {
        *w = w.clamp(lo, hi);
    }
    seed
}

impl Tracker {
    /// Tracks the frames `frames` (in the order given: forward or backward from the keyframe),
    /// reading each with `read` only when it is needed, each seeded with the previous frame's
    /// pose (with [`crate::TrackerConfig::constant_velocity`], extrapolated from the two previous
    /// ones). `start` is the pose of the frame before the first (usually the keyframe's).
    /// `progress(done, frame, report)` is called after every frame.
    ///
    /// Every tracked frame is judged by the rules of `options` (a blendshape weight out of its
    /// range, a residual jump); a frame that breaks one is marked lost with the reason, its pose
    /// `None`. A lost frame does not stop the sequence: the next one is seeded with the last
    /// tracked pose. Filling lost frames is [`Tracker::track_capture`]'s business.
    ///
    /// `read` follows the callback convention of the crates: it returns
    /// `Result<_, facecore::BoxError>`, so `|f| Ok(dataset.read_frame(f)?)` needs no annotation;
    /// its error comes back as [`TrackError::Callback`].
    ///
    /// # Errors
    /// [`TrackError::NoKeyframe`]; [`TrackError::InvalidConfig`] for bad `options`;
    /// [`TrackError::Callback`] when `read` fails; the input errors of [`Tracker::track`] and of
    /// the fiducial fit at an anchor.
    pub fn track_sequence<I, F, P>(
        &mut self,
        frames: I,
        start: &Pose,
        mut read: F,
        options: &SequenceOptions,
        mut progress: P,
    ) -> Result<SequenceReport>
    where
        I: IntoIterator<Item = usize>,
        F: FnMut(usize) -> std::result::Result<Vec<Image>, BoxError>,
        P: FnMut(usize, usize, &TrackReport),
    {
        if self.keyframe_pose().is_none() {
            return Err(TrackError::NoKeyframe);
        }
        options.validate()?;
        let mut out = SequenceReport::default();
        let mut prev = start.clone();
        let mut prev2: Option<Pose> = None;
        let mut history = ResidualHistory::default();
        for (done, f) in frames.into_iter().enumerate() {
            let images = read(f).map_err(|source| TrackError::Callback { source })?;
            let seed = seed_pose(
                &prev,
                prev2.as_ref(),
                self.config().constant_velocity,
                options,
            );
            let mut report = self.track(&images, &seed)?;
            if !report.is_tracked() && prev2.is_some() {
                // The extrapolation may have overshot: retry from the last pose.
                let retry = self.track(&images, &prev)?;
                if retry.is_tracked() {
                    report = retry;
                }
            }
            if report.is_tracked() {
                let median = history.median();
                let rule = options.weight_out_of_range(&report.estimate).or_else(|| {
                    median
                        .filter(|m| report.residual_rms > options.jump_threshold(*m))
                        .map(|median| LostReason::ResidualJump {
                            residual: report.residual_rms,
                            median,
                            threshold: options.jump_threshold(median),
                        })
                });
                if let Some(reason) = rule {
                    report.mark_lost(reason);
                }
            }
            if report.is_tracked()
                || matches!(
                    report.verdict,
                    Verdict::Lost(LostReason::ResidualJump { .. })
                )
            {
                history.push(report.residual_rms, options.residual_window);
            }
            if let Some(anchor) = options.anchors.iter().find(|a| a.frame == f) {
                let seed_pose = report.pose.clone().unwrap_or_else(|| prev.clone());
                let fit = self.fit_fiducials(anchor, Some(&seed_pose))?;
                self.set_keyframe(&images, &fit.pose)?;
                report = TrackReport::keyframe(fit.pose);
            }
            match &report.pose {
                Some(p) => {
                    prev2 = Some(std::mem::replace(&mut prev, p.clone()));
                }
                None => prev2 = None,
            }
            progress(done + 1, f, &report);
            out.frames.push(TrackedFrame { frame: f, report });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_running_median_needs_history_and_forgets_old_frames() {
        let mut h = ResidualHistory::default();
        h.push(1.0, 3);
        h.push(f64::NAN, 3);
        h.push(3.0, 3);
        assert_eq!(h.median(), None, "two finite residuals are not enough");
        h.push(2.0, 3);
        assert_eq!(h.median(), Some(2.0));
        // The window keeps the last three: 3, 2, 10.
        h.push(10.0, 3);
        assert_eq!(h.median(), Some(3.0));
        h.push(4.0, 4);
        assert_eq!(h.median(), Some(3.5));
    }

    #[test]
    fn weights_outside_the_range_are_named() {
        let o = SequenceOptions::default();
        let mut p = Pose::identity(2);
        p.blend = vec![1.1, 0.5];
        assert_eq!(o.weight_out_of_range(&p), None, "the ends are valid");
        p.blend = vec![0.5, -0.2];
        assert_eq!(
            o.weight_out_of_range(&p),
            Some(LostReason::WeightOutOfRange {
                index: 1,
                value: -0.2,
                min: -0.1,
                max: 1.1
            })
        );
        p.blend = vec![f64::NAN, 0.0];
        assert!(o.weight_out_of_range(&p).is_some(), "NaN is out of range");
    }

    /// A weight that jumped from 0 to 1 seeds the next frame at the range's end, not at 2;
    /// weights inside the range extrapolate linearly, the rigid part as before.
    #[test]
    fn the_seed_extrapolates_weights_only_within_their_range() {
        let o = SequenceOptions::default();
        let mut prev2 = Pose::identity(2);
        prev2.blend = vec![0.0, 0.2];
        prev2.translation.x = 1.0;
        let mut prev = prev2.clone();
        prev.blend = vec![1.0, 0.3];
        prev.translation.x = 2.0;
        let seed = seed_pose(&prev, Some(&prev2), true, &o);
        assert_eq!(seed.blend, vec![1.1, 2.0 * 0.3 - 0.2]);
        assert!((seed.translation.x - 3.0).abs() < 1e-12);
        // Without constant velocity the seed is the previous pose.
        assert_eq!(seed_pose(&prev, Some(&prev2), false, &o), prev);
        assert_eq!(seed_pose(&prev, None, true, &o), prev);
    }
}
