//! Tracking a clip frame by frame from its keyframe, streaming the frames.

use facecore::{Image, Keyframe, Pose};

use crate::error::{Result, TrackError};
use crate::report::{FrameReport, SequenceReport, TrackedFrame, Verdict};
use crate::tracker::Tracker;

/// Options of [`Tracker::track_sequence`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SequenceOptions {
    /// Later keyframes with fiducials: when the sequence reaches one of their frames, the pose is
    /// re-fitted to its fiducials (seeded with the tracked pose) and that frame becomes the new
    /// tracking reference (re-anchoring). Its report has [`Verdict::Keyframe`].
    pub anchors: Vec<Keyframe>,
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

impl Tracker {
    /// Tracks the frames `frames` (in the order given: forward or backward from the keyframe),
    /// reading each with `read` only when it is needed, each seeded with the previous frame's
    /// pose (with [`crate::TrackerConfig::constant_velocity`], extrapolated from the two previous
    /// ones). `start` is the pose of the frame before the first (usually the keyframe's).
    /// `progress(done, frame, report)` is called after every frame. A lost frame does not stop
    /// the sequence: the next one is seeded with the last tracked pose.
    ///
    /// # Errors
    /// [`TrackError::NoKeyframe`]; the errors of `read` (converted); the input errors of
    /// [`Tracker::track`] and of the fiducial fit at an anchor.
    pub fn track_sequence<I, F, E, P>(
        &mut self,
        frames: I,
        start: &Pose,
        mut read: F,
        options: &SequenceOptions,
        mut progress: P,
    ) -> Result<SequenceReport>
    where
        I: IntoIterator<Item = usize>,
        F: FnMut(usize) -> std::result::Result<Vec<Image>, E>,
        E: Into<TrackError>,
        P: FnMut(usize, usize, &FrameReport),
    {
        if self.keyframe_pose().is_none() {
            return Err(TrackError::NoKeyframe);
        }
        let mut out = SequenceReport::default();
        let mut prev = start.clone();
        let mut prev2: Option<Pose> = None;
        for (done, f) in frames.into_iter().enumerate() {
            let images = read(f).map_err(Into::into)?;
            let seed = match (&prev2, self.config().constant_velocity) {
                (Some(p2), true) => constant_velocity(&prev, p2),
                _ => prev.clone(),
            };
            let mut report = self.track(&images, &seed)?;
            if !report.is_tracked() && prev2.is_some() {
                // The extrapolation may have overshot: retry from the last pose.
                let retry = self.track(&images, &prev)?;
                if retry.is_tracked() {
                    report = retry;
                }
            }
            if let Some(anchor) = options.anchors.iter().find(|a| a.frame == f) {
                let seed_pose = report.pose.clone().unwrap_or_else(|| prev.clone());
                let fit = self.fit_fiducials(anchor, Some(&seed_pose))?;
                self.set_keyframe(&images, &fit.pose)?;
                report.pose = Some(fit.pose.clone());
                report.estimate = fit.pose;
                report.verdict = Verdict::Keyframe;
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
