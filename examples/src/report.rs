//! `report.json` of the end-to-end re-animation: every stage's figures, as the crates score
//! them (facetrack's `TrackingScore`, facetex's clip scores, faceblend's `TransitionScores`,
//! facegraph's plan summary), and the time of each stage.

use serde::Serialize;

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
    /// Tracking: frames, errors against ground truth, lost frames.
    pub tracking: facetrack::CaptureSummary,
    /// Textures: clips, PSNR over seen texels, seams, flicker, lighting gains.
    pub textures: facetex::ClipsSummary,
    /// Transitions: change ratios (full and low-pass), ghosting, registration residuals.
    pub transitions: faceblend::TransitionsSummary,
    /// Seconds per stage.
    pub timings: Timings,
}
