//! What the solvers return: per-frame tracking reports and keyframe fits.

use facecore::Pose;

/// Why a frame could not be tracked.
#[non_exhaustive]
#[derive(Debug, Clone, PartialEq)]
pub enum LostReason {
    /// Too few usable pixels of the rendered head in every view (the head left the views, or the
    /// seed pose put it behind or beside the cameras).
    OutOfView {
        /// Usable pixels found at the finest level, over all cameras.
        pixels: usize,
    },
    /// The normal equations (eq. 14) could not be solved even with damping.
    Singular,
    /// The estimate ran away: too few inliers at the end, or a jump from the seed larger than the
    /// configured limits.
    Diverged {
        /// What gave it away.
        message: String,
    },
    /// A blendshape weight left its valid range ([`crate::SequenceOptions::blend_range`]): the
    /// solver explained the images with an impossible expression.
    WeightOutOfRange {
        /// Index of the blendshape in the mesh.
        index: usize,
        /// The weight found.
        value: f64,
        /// Smallest valid weight.
        min: f64,
        /// Largest valid weight.
        max: f64,
    },
    /// The photometric residual jumped above the running median of the frames tracked before it
    /// ([`crate::SequenceOptions::jump_threshold`]): a wrong local minimum, or a frame that is
    /// not of this capture.
    ResidualJump {
        /// The frame's root-mean-square residual (intensity units).
        residual: f64,
        /// The running median it was compared with.
        median: f64,
        /// The threshold it exceeded.
        threshold: f64,
    },
}

/// The verdict on one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// The last step at the finest level moved the mesh by less than the tolerance.
    Converged,
    /// The iteration budget or the damping limit ended the finest level before the tolerance was
    /// met; the pose is the best one found and passed every sanity check.
    Stopped,
    /// The frame is a keyframe: its pose comes from fiducials, not from tracking.
    Keyframe,
    /// The frame could not be tracked; [`TrackReport::pose`] is `None`.
    Lost(LostReason),
}

/// Per pyramid level statistics of one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LevelReport {
    /// Pyramid level (0 = full resolution).
    pub level: usize,
    /// Gauss-Newton iterations (solves of eq. 14) at this level.
    pub iterations: usize,
    /// Steps rejected because they raised the error.
    pub rejected: usize,
    /// Usable pixels of the last evaluation, over all cameras.
    pub pixels: usize,
    /// Robust mean cost of the last accepted evaluation.
    pub cost: f64,
    /// Residual scale `σ̂` used at the end of the level.
    pub scale: f64,
}

/// The result of tracking one multi-view frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackReport {
    /// The tracked pose; `None` when the frame is lost (never a silently wrong pose).
    pub pose: Option<Pose>,
    /// The last estimate, also for lost frames (for diagnostics only).
    pub estimate: Pose,
    /// The verdict.
    pub verdict: Verdict,
    /// Gauss-Newton iterations over all levels.
    pub iterations: usize,
    /// Root-mean-square photometric residual `J − I` at the last evaluation (intensity units).
    pub residual_rms: f64,
    /// Fraction of pixels with `|J − I|` below [`crate::TrackerConfig::inlier_threshold`].
    pub inlier_fraction: f64,
    /// Usable pixels at the last evaluation, over all cameras.
    pub pixels: usize,
    /// Per level statistics, coarse to fine.
    pub levels: Vec<LevelReport>,
}

impl TrackReport {
    /// The report of a keyframe whose pose came from fiducials (no tracking, no residual).
    #[must_use]
    pub fn keyframe(pose: Pose) -> Self {
        TrackReport {
            pose: Some(pose.clone()),
            estimate: pose,
            verdict: Verdict::Keyframe,
            iterations: 0,
            residual_rms: 0.0,
            inlier_fraction: 1.0,
            pixels: 0,
            levels: Vec::new(),
        }
    }

    /// Marks a tracked frame lost for `reason`: its pose becomes `None` (the estimate is kept for
    /// diagnostics).
    pub fn mark_lost(&mut self, reason: LostReason) {
        self.pose = None;
        self.verdict = Verdict::Lost(reason);
    }

    /// Whether the frame was tracked (converged, stopped or keyframe).
    #[must_use]
    pub fn is_tracked(&self) -> bool {
        self.pose.is_some()
    }
}

/// The result of fitting a pose to fiducial points (keyframe initialisation).
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeFit {
    /// The fitted pose.
    pub pose: Pose,
    /// Root-mean-square reprojection error of the fiducials, pixels.
    pub rms_px: f64,
    /// Largest reprojection error of a fiducial, pixels.
    pub max_px: f64,
    /// Levenberg-Marquardt iterations of the winning start.
    pub iterations: usize,
    /// Starting rotations tried.
    pub starts: usize,
    /// Whether the winning start's last step was below tolerance.
    pub converged: bool,
    /// The points dropped as outliers (index in the keyframe's list, residual in pixels when
    /// it was dropped), in the order dropped; `rms_px` and `max_px` are over the others.
    pub dropped: Vec<(usize, f64)>,
}

/// One frame of a tracked sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedFrame {
    /// Frame index in the footage.
    pub frame: usize,
    /// Its report.
    pub report: TrackReport,
}

/// The result of [`crate::Tracker::track_sequence`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SequenceReport {
    /// The frames in the order tracked.
    pub frames: Vec<TrackedFrame>,
}

impl SequenceReport {
    /// Frames that were lost.
    #[must_use]
    pub fn lost(&self) -> Vec<usize> {
        self.frames
            .iter()
            .filter(|f| !f.report.is_tracked())
            .map(|f| f.frame)
            .collect()
    }

    /// Mean Gauss-Newton iterations per tracked (non-keyframe) frame.
    #[must_use]
    pub fn mean_iterations(&self) -> f64 {
        let it: Vec<usize> = self
            .frames
            .iter()
            .filter(|f| f.report.verdict != Verdict::Keyframe)
            .map(|f| f.report.iterations)
            .collect();
        if it.is_empty() {
            0.0
        } else {
            it.iter().sum::<usize>() as f64 / it.len() as f64
        }
    }
}
