//! Tracker configuration with documented defaults.
//!
//! The defaults follow the paper where it gives a figure (fewer than 10 Gauss-Newton iterations,
//! paper §4.2) and are otherwise chosen on the synthetic actor (see the crate README for figures).

use crate::error::{Result, TrackError};

/// The robust loss applied to the photometric residual `J − I` (eq. 13 with iteratively
/// re-weighted least squares). The threshold is `k · σ̂`, with `σ̂` the residual scale
/// ([`TrackerConfig::min_scale`] at least).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobustLoss {
    /// Plain least squares, as in eq. (13).
    Squared,
    /// Huber: quadratic within `k σ̂`, linear beyond (convex; `k = 1.345` is the usual value).
    Huber {
        /// Threshold in units of the residual scale.
        k: f64,
    },
    /// Tukey's biweight: residuals beyond `c σ̂` get zero weight (the default, `c = 4.685`). The
    /// eyes, brows and mouth of a new expression are gross outliers to the rigid-plus-jaw model;
    /// Huber still gives them weight `k σ̂ / |r|` and they pull the pose, Tukey ignores them.
    Tukey {
        /// Threshold in units of the residual scale.
        c: f64,
    },
}

impl Default for RobustLoss {
    fn default() -> Self {
        RobustLoss::Tukey { c: 4.685 }
    }
}

impl RobustLoss {
    /// The IRLS weight `ψ(r)/r` of a residual at scale `s`.
    #[inline]
    #[must_use]
    pub fn weight(&self, r: f64, s: f64) -> f64 {
        match *self {
            RobustLoss::Squared => 1.0,
            RobustLoss::Huber { k } => {
                let t = k * s;
                let a = r.abs();
                if a <= t { 1.0 } else { t / a }
            }
            RobustLoss::Tukey { c } => {
                let t = c * s;
                let q = r / t;
                if q.abs() >= 1.0 {
                    0.0
                } else {
                    let u = 1.0 - q * q;
                    u * u
                }
            }
        }
    }

    /// The loss `ρ(r)` at scale `s` (`r²/2` near zero for every variant).
    #[inline]
    #[must_use]
    pub fn rho(&self, r: f64, s: f64) -> f64 {
        match *self {
            RobustLoss::Squared => 0.5 * r * r,
            RobustLoss::Huber { k } => {
                let t = k * s;
                let a = r.abs();
                if a <= t {
                    0.5 * r * r
                } else {
                    t * (a - 0.5 * t)
                }
            }
            RobustLoss::Tukey { c } => {
                let t = c * s;
                let q = r / t;
                let t2 = t * t / 6.0;
                if q.abs() >= 1.0 {
                    t2
                } else {
                    let u = 1.0 - q * q;
                    t2 * (1.0 - u * u * u)
                }
            }
        }
    }
}

/// Configuration of [`crate::Tracker`]. Every field has a documented default.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// Pyramid levels, coarse to fine (level `l` has `2^-l` of the resolution). Default 3.
    pub pyramid_levels: usize,
    /// Gauss-Newton iterations per pyramid level at most (each one solve of eq. 14 and one
    /// re-render). Default 10, the paper's "less than 10 iterations".
    pub max_iterations: usize,
    /// A level ends when a step moves the mesh by less than this mean distance, in pixels of that
    /// level, and each blendshape's part of the step moves the vertices that blendshape moves by
    /// less than it too (a brow step is measured at the brows, not diluted over the head).
    /// Default 0.02 px.
    pub convergence_px: f64,
    /// The robust loss. Default Tukey, `c = 4.685`: on the synthetic actor at 1280 × 720 it
    /// halves the error of the talk and surprise clips against Huber (`k = 1.345`), whose
    /// outlier pull made them twice as far off as the neutral clips (see the crate README).
    pub loss: RobustLoss,
    /// The robust loss of the coarser pyramid levels (every level but the finest). Default the
    /// same Tukey as [`Self::loss`]. Huber (`k = 1.345`) here converges the bench frame in fewer
    /// iterations (8 against 12) but over whole clips it costs more iterations and accuracy
    /// (synthetic 1280 × 720, 330 frames: 5.3 against 4.0 iterations per frame, 0.026 against
    /// 0.021 px).
    pub coarse_loss: RobustLoss,
    /// Floor of the residual scale `σ̂` (intensity units, images in `[0, 1]`); the scale itself is
    /// re-estimated after every accepted step as `1.4826 · median |J − I|`. Default 0.005.
    pub min_scale: f64,
    /// Initial Levenberg-Marquardt damping `μ` (the system solved is `H + μ diag H`). Default 1e-4.
    pub damping_initial: f64,
    /// Factor by which `μ` grows after a rejected step (a step that raised the error) and
    /// shrinks after an accepted one. Default 10.
    pub damping_factor: f64,
    /// Largest damping before a level gives up improving. Default 1e6.
    pub damping_max: f64,
    /// Keyframe samples are dropped when the four keyframe pixels of their bilinear footprint
    /// differ in depth from the sample by more than this fraction of the mesh's bounding-box
    /// diagonal, or by more than [`Self::occlusion_slope_px`] keyframe pixels' worth of depth
    /// (keyframe occlusion, silhouettes). Default 0.01.
    pub occlusion_tolerance: f64,
    /// Depth tolerance in pixel footprints (allows sloped surfaces). Default 3.
    pub occlusion_slope_px: f64,
    /// Fit a photometric gain and bias per camera and evaluation, `I ≈ a J + b` (robust least
    /// squares), so that lighting changes between the keyframe and the frame (e.g. a new clip)
    /// do not bias the pose. Default true.
    pub gain_bias: bool,
    /// Predict each frame's seed with constant velocity from the two previous frames in
    /// [`crate::Tracker::track_sequence`]. Default true.
    pub constant_velocity: bool,
    /// Fewer usable pixels (over all cameras) than this at the finest level: the head is out of
    /// view and the frame is lost. Default 100.
    pub min_pixels: usize,
    /// A residual `|J − I|` below this counts as an inlier (intensity units). Default 0.1.
    pub inlier_threshold: f64,
    /// Fewer inliers than this fraction of the pixels at the end: the frame is lost (diverged).
    /// Default 0.4.
    pub min_inlier_fraction: f64,
    /// A frame whose rotation moved farther than this from the seed is lost (diverged), radians.
    /// Default 0.35 (20°).
    pub max_rotation_step: f64,
    /// A frame whose mesh centre moved farther than this fraction of the mesh's bounding-box
    /// diagonal from the seed is lost (diverged). Default 0.5.
    pub max_translation_step: f64,
    /// Iterations of the fiducial Levenberg-Marquardt fit per starting rotation. Default 50.
    pub fiducial_iterations: usize,
    /// Weight of the prior `λ = 0` in the fiducial fit, in pixels per unit weight (keeps
    /// blendshape weights that no fiducial observes at 0). Default 1.
    pub fiducial_blend_prior: f64,
    /// Pixels per view and evaluation, at most: at every pyramid level a view is sampled on a
    /// regular grid, every `s`-th pixel in each direction with the smallest `s` that keeps the
    /// grid within this count (the frame, its gradient and the keyframe are still read at the
    /// level's full resolution; only the render and the pixel loop are coarser). Default 57 600
    /// (320 × 180): every pixel up to 320 × 180, stride 4 at the finest level of 1280 × 720,
    /// stride 6 at 1920 × 1080.
    pub max_samples_per_view: usize,
    /// How the keyframe fiducial fit is judged: outliers dropped, unreliable fits refused.
    pub fiducial_check: crate::fiducials::FiducialCheck,
    /// Whether the cameras are evaluated in parallel ([`facecore::Par::Rayon`], with the `rayon`
    /// feature) or on the caller's thread ([`facecore::Par::Seq`]); results are identical either
    /// way. Default [`facecore::Par::Rayon`].
    pub par: facecore::Par,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            pyramid_levels: 3,
            max_iterations: 10,
            convergence_px: 0.02,
            loss: RobustLoss::default(),
            coarse_loss: RobustLoss::default(),
            min_scale: 0.005,
            damping_initial: 1e-4,
            damping_factor: 10.0,
            damping_max: 1e6,
            occlusion_tolerance: 0.01,
            occlusion_slope_px: 3.0,
            gain_bias: true,
            constant_velocity: true,
            min_pixels: 100,
            inlier_threshold: 0.1,
            min_inlier_fraction: 0.4,
            max_rotation_step: 0.35,
            max_translation_step: 0.5,
            fiducial_iterations: 50,
            fiducial_blend_prior: 1.0,
            max_samples_per_view: 57_600,
            fiducial_check: crate::fiducials::FiducialCheck::default(),
            par: facecore::Par::Rayon,
        }
    }
}

impl TrackerConfig {
    /// Checks every field's range.
    ///
    /// # Errors
    /// [`TrackError::InvalidConfig`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |name: &'static str, message: String| Err(TrackError::InvalidConfig { name, message });
        if self.pyramid_levels == 0 || self.pyramid_levels > 8 {
            return bad(
                "pyramid_levels",
                format!("{} must lie in 1..=8", self.pyramid_levels),
            );
        }
        if self.max_samples_per_view < 64 {
            return bad(
                "max_samples_per_view",
                format!("{} must be at least 64", self.max_samples_per_view),
            );
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", "must be at least 1".into());
        }
        self.fiducial_check.validate()?;
        let pos = [
            ("convergence_px", self.convergence_px),
            ("min_scale", self.min_scale),
            ("damping_max", self.damping_max),
            ("occlusion_tolerance", self.occlusion_tolerance),
            ("inlier_threshold", self.inlier_threshold),
            ("max_rotation_step", self.max_rotation_step),
            ("max_translation_step", self.max_translation_step),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, format!("{v} must be positive and finite"));
            }
        }
        let nonneg = [
            ("damping_initial", self.damping_initial),
            ("occlusion_slope_px", self.occlusion_slope_px),
            ("fiducial_blend_prior", self.fiducial_blend_prior),
        ];
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} must be non-negative and finite"));
            }
        }
        if !(self.damping_factor.is_finite() && self.damping_factor > 1.0) {
            return bad(
                "damping_factor",
                format!("{} must exceed 1", self.damping_factor),
            );
        }
        if !(0.0..=1.0).contains(&self.min_inlier_fraction) {
            return bad(
                "min_inlier_fraction",
                format!("{} must lie in [0, 1]", self.min_inlier_fraction),
            );
        }
        for (name, loss) in [("loss", self.loss), ("coarse_loss", self.coarse_loss)] {
            if let RobustLoss::Huber { k: t } | RobustLoss::Tukey { c: t } = loss
                && !(t.is_finite() && t > 0.0)
            {
                return bad(name, format!("threshold {t} must be positive and finite"));
            }
        }
        Ok(())
    }
}
