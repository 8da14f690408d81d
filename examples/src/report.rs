//! `report.json` of the end-to-end re-animation: every stage's figures, as the crates score
//! them (facetrack's `TrackingScore`, facetex's clip scores, faceblend's `TransitionScores`,
//! facegraph's plan summary), and the time of each stage.

use serde::Serialize;

/// Tracking figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TrackingReport {
    /// Frames tracked.
    pub frames: usize,
    /// Mean vertex reprojection error against ground truth over every visible vertex of every
    /// frame, pixels (NaN without it).
    pub mean_reprojection_px: f64,
    /// Largest per-frame mean reprojection error, pixels.
    pub max_reprojection_px: f64,
    /// Mean |jaw − true jaw|.
    pub jaw_abs_err: f64,
    /// Mean Gauss-Newton iterations per frame.
    pub mean_iterations: f64,
    /// Frames reported lost (their poses interpolated between the nearest good frames).
    pub lost_frames: usize,
    /// The lost frames.
    pub lost: Vec<usize>,
    /// Largest keyframe fiducial RMS, pixels.
    pub keyframe_rms_px: f64,
}

/// Texture figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TexturesReport {
    /// Clips built.
    pub clips: usize,
    /// Texture frames written.
    pub frames: usize,
    /// Mean PSNR of the mosaics against the true texture over texels some camera sees, dB
    /// (NaN without ground truth).
    pub psnr_db: f64,
    /// Mean colour jump across label seams in the raw mosaic.
    pub seam_jump_before: f64,
    /// The same after colour matching and Poisson.
    pub seam_jump_after: f64,
    /// `seam_jump_before / seam_jump_after`.
    pub seam_reduction: f64,
    /// Mean fraction of triangles that change camera from one frame to the next.
    pub label_flicker: f64,
    /// Total labelling energy (eq. 15) over all clips.
    pub energy: f64,
    /// Per clip, the per-channel gain that brought it to the lighting of the reference clip
    /// (the first textured; gain 1 for it, for clips not played, and without
    /// [`crate::pipeline::PipelineConfig::normalise_lighting`]). PSNR is measured before this gain, against the
    /// true texture under the clip's own lighting.
    pub lighting_gains: Vec<Vec<f32>>,
}

/// Transition figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TransitionsReport {
    /// Transitions blended.
    pub count: usize,
    /// Output frames.
    pub output_frames: usize,
    /// Largest mean per-frame texture change inside transitions.
    pub max_change_in_transitions: f64,
    /// Largest mean per-frame texture change inside the clips themselves: over every pair of
    /// consecutive frames of every clip the schedule plays, as written (8-bit).
    pub max_change_in_clips: f64,
    /// `max_change_in_transitions / max_change_in_clips`: how much more abrupt a transition is
    /// than the clips' own motion (the issue's ≤ 1.5).
    pub max_change_ratio: f64,
    /// Largest mean per-frame change over the output frames outside transitions only (the
    /// parts of the clips that are shown; a clip's fastest frames may fall inside a window).
    pub max_change_in_played_clips: f64,
    /// `max_change_in_transitions / max_change_in_played_clips`, the stricter reading.
    pub max_change_ratio_played: f64,
    /// The change of a hard cut (outgoing reference → incoming reference) over the largest
    /// inside clips.
    pub hard_cut_ratio: f64,
    /// Mean registration residual RMS before the warp.
    pub residual_before: f64,
    /// And after.
    pub residual_after: f64,
    /// `max_change_ratio` on the 1/8-size low-pass texture, where per-texel noise cannot hide a
    /// cut ([`faceblend::score`]).
    pub low_pass_change_ratio: f64,
    /// `max_change_ratio_played` on the low-pass texture.
    pub low_pass_change_ratio_played: f64,
    /// `hard_cut_ratio` on the low-pass texture.
    pub low_pass_hard_cut_ratio: f64,
    /// The smallest ghosting figure of the windows' middle frames (near 1: detail kept; a
    /// plain dissolve of misaligned frames is clearly below 1).
    pub ghosting_min: f64,
    /// Their mean.
    pub ghosting_mean: f64,
}

impl TransitionsReport {
    /// The report of `count` transitions from faceblend's scores.
    pub fn new(count: usize, s: &faceblend::TransitionScores) -> Self {
        TransitionsReport {
            count,
            output_frames: s.output_frames,
            max_change_in_transitions: s.full.max_in_transitions,
            max_change_in_clips: s.full.max_in_clips,
            max_change_ratio: s.full.ratio,
            max_change_in_played_clips: s.full.max_in_played_clips,
            max_change_ratio_played: s.full.ratio_played,
            hard_cut_ratio: s.full.hard_cut_ratio,
            residual_before: if count > 0 { s.residual_before } else { 0.0 },
            residual_after: if count > 0 { s.residual_after } else { 0.0 },
            low_pass_change_ratio: s.low_pass.ratio,
            low_pass_change_ratio_played: s.low_pass.ratio_played,
            low_pass_hard_cut_ratio: s.low_pass.hard_cut_ratio,
            ghosting_min: s.min_ghosting(),
            ghosting_mean: s.mean_ghosting(),
        }
    }
}

/// Seconds per stage.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Timings {
    /// Making or opening the dataset.
    pub dataset_s: f64,
    /// Tracking.
    pub tracking_s: f64,
    /// Dynamic textures.
    pub textures_s: f64,
    /// Planning.
    pub planning_s: f64,
    /// Blending, rendering and writing the output.
    pub output_s: f64,
    /// Export.
    pub export_s: f64,
    /// Whole run.
    pub total_s: f64,
}

/// `report.json`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Report {
    /// The request.
    pub sequence: String,
    /// Output frame rate.
    pub fps: f64,
    /// Planning: frame rate (and whether it was assumed), loops, shortened windows.
    pub planning: facegraph::PlanSummary,
    /// Tracking.
    pub tracking: TrackingReport,
    /// Textures.
    pub textures: TexturesReport,
    /// Transitions.
    pub transitions: TransitionsReport,
    /// Seconds per stage.
    pub timings: Timings,
}
