//! Scoring transitions: how abrupt a transition is against the clips' own motion, and how much
//! it ghosts.
//!
//! Three figures, all over the valid texels of the mask:
//! - **Change ratio**: the largest mean absolute change between consecutive output frames
//!   inside transitions, over the largest inside the clips ([`ChangeFigures`]). A transition
//!   is as smooth as the clips when the ratio is near 1; a hard cut jumps.
//! - **Low-pass change ratio**: the same on textures box-filtered to `1/8` of their size
//!   ([`ScoreConfig::low_pass_factor`]). Per-texel noise (a real capture's) raises every frame's
//!   change alike and hides a cut; averaging `8×8` texels removes most of it while a cut, which
//!   moves whole features, stays.
//! - **Ghosting** (the claim of the paper's Fig. 7): at the middle frame of each window, the
//!   blended texture's gradient energy over the mean of its two source frames'. A registered
//!   dissolve blends aligned frames and keeps their detail (near 1); a plain dissolve of
//!   misaligned frames averages detail away (clearly below 1). A hard cut blends nothing: its
//!   ghosting is 1 by construction, and only the change ratios can catch it.
//!
//! A [`TransitionScorer`] takes the frames one at a time (the clips' frames as they are
//! written, the output frames as they are played), so scoring never holds a clip in memory.

use facecore::{FrameRecipe, FrameSource, Image};
use ndarray::Array2;

use crate::error::{BlendError, Result};
use crate::registration::RegistrationReport;

/// Options of the scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreConfig {
    /// The low-pass texture is the mean of `factor × factor` blocks. Default 8 (the 1/8-size
    /// texture).
    pub low_pass_factor: usize,
    /// A block of the low-pass texture counts when at least this fraction of its texels is
    /// valid. Default 0.5.
    pub low_pass_coverage: f64,
    /// Ghosting is measured on textures box-filtered to `1/ghosting_factor` of their size, so
    /// that neither per-texel noise (which any blend of two noisy frames averages) nor the
    /// warp's bilinear resampling (which softens single texels) passes for ghosting, while a
    /// misaligned feature a few texels wide still does. Default 4; 1 measures the texture as
    /// given.
    pub ghosting_factor: usize,
}

impl Default for ScoreConfig {
    fn default() -> Self {
        ScoreConfig {
            low_pass_factor: 8,
            low_pass_coverage: 0.5,
            ghosting_factor: 4,
        }
    }
}

/// Largest per-frame changes and their ratios at one resolution.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChangeFigures {
    /// Largest mean per-frame change between consecutive output frames of which at least one
    /// lies in a transition window.
    pub max_in_transitions: f64,
    /// Largest mean per-frame change between consecutive frames of the clips themselves (every
    /// frame pushed with [`TransitionScorer::push_clip_frame`]).
    pub max_in_clips: f64,
    /// `max_in_transitions / max_in_clips` (NaN when the clips do not move).
    pub ratio: f64,
    /// Largest mean per-frame change between consecutive output frames outside transitions
    /// (the parts of the clips that are shown).
    pub max_in_played_clips: f64,
    /// `max_in_transitions / max_in_played_clips`, the stricter reading.
    pub ratio_played: f64,
    /// Largest change of a hard cut (outgoing reference → incoming reference) over
    /// `max_in_clips`.
    pub hard_cut_ratio: f64,
}

/// The scores of a played schedule.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransitionScores {
    /// Output frames pushed.
    pub output_frames: usize,
    /// On the textures as given.
    pub full: ChangeFigures,
    /// On the low-pass (`1/factor`-size) textures.
    pub low_pass: ChangeFigures,
    /// Per transition scored (in the order pushed), the ghosting of its middle frame.
    pub ghosting: Vec<f64>,
    /// Mean registration residual RMS before the warp, over the registrations pushed (NaN
    /// without).
    pub residual_before: f64,
    /// The same after the warp.
    pub residual_after: f64,
}

impl TransitionScores {
    /// The worst (smallest) ghosting figure, NaN without transitions.
    #[must_use]
    pub fn min_ghosting(&self) -> f64 {
        self.ghosting.iter().copied().fold(f64::NAN, f64::min)
    }

    /// The mean ghosting figure, NaN without transitions.
    #[must_use]
    pub fn mean_ghosting(&self) -> f64 {
        if self.ghosting.is_empty() {
            f64::NAN
        } else {
            self.ghosting.iter().sum::<f64>() / self.ghosting.len() as f64
        }
    }
}

/// The figures of a played schedule's transitions in one flat record, for a run's report
/// (`report.json`); non-finite figures serialise as `null`.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct TransitionsSummary {
    /// Transitions in the schedule.
    pub count: usize,
    /// Output frames scored.
    pub output_frames: usize,
    /// [`ChangeFigures::max_in_transitions`] on the textures as given.
    pub max_change_in_transitions: f64,
    /// [`ChangeFigures::max_in_clips`]: over every pair of consecutive frames of every clip
    /// pushed.
    pub max_change_in_clips: f64,
    /// [`ChangeFigures::ratio`]: how much more abrupt a transition is than the clips' own motion.
    pub max_change_ratio: f64,
    /// [`ChangeFigures::max_in_played_clips`].
    pub max_change_in_played_clips: f64,
    /// [`ChangeFigures::ratio_played`], the stricter reading.
    pub max_change_ratio_played: f64,
    /// [`ChangeFigures::hard_cut_ratio`].
    pub hard_cut_ratio: f64,
    /// Mean registration residual RMS before the warp (0 without transitions).
    pub residual_before: f64,
    /// And after.
    pub residual_after: f64,
    /// `max_change_ratio` on the low-pass texture, where per-texel noise cannot hide a cut.
    pub low_pass_change_ratio: f64,
    /// `max_change_ratio_played` on the low-pass texture.
    pub low_pass_change_ratio_played: f64,
    /// `hard_cut_ratio` on the low-pass texture.
    pub low_pass_hard_cut_ratio: f64,
    /// [`TransitionScores::min_ghosting`]: near 1 when detail is kept, clearly below 1 for a
    /// plain dissolve of misaligned frames.
    pub ghosting_min: f64,
    /// [`TransitionScores::mean_ghosting`].
    pub ghosting_mean: f64,
}

impl TransitionScores {
    /// The flat record of these scores for a schedule of `count` transitions.
    #[must_use]
    pub fn summary(&self, count: usize) -> TransitionsSummary {
        let residual = |r: f64| if count > 0 { r } else { 0.0 };
        TransitionsSummary {
            count,
            output_frames: self.output_frames,
            max_change_in_transitions: self.full.max_in_transitions,
            max_change_in_clips: self.full.max_in_clips,
            max_change_ratio: self.full.ratio,
            max_change_in_played_clips: self.full.max_in_played_clips,
            max_change_ratio_played: self.full.ratio_played,
            hard_cut_ratio: self.full.hard_cut_ratio,
            residual_before: residual(self.residual_before),
            residual_after: residual(self.residual_after),
            low_pass_change_ratio: self.low_pass.ratio,
            low_pass_change_ratio_played: self.low_pass.ratio_played,
            low_pass_hard_cut_ratio: self.low_pass.hard_cut_ratio,
            ghosting_min: self.min_ghosting(),
            ghosting_mean: self.mean_ghosting(),
        }
    }
}

/// `a / b`, NaN when `b` is not positive.
fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 { a / b } else { f64::NAN }
}

use facecore::image::mean_abs_change;

/// Mean squared gradient magnitude (forward differences, summed over channels) over the
/// texels whose right and lower neighbours are valid too.
#[must_use]
pub fn gradient_energy(img: &Image, mask: &Array2<bool>) -> f64 {
    let (h, w, ch) = img.dim();
    let (mut s, mut n) = (0.0f64, 0usize);
    for r in 0..h.saturating_sub(1) {
        for c in 0..w.saturating_sub(1) {
            if !(mask[[r, c]] && mask[[r, c + 1]] && mask[[r + 1, c]]) {
                continue;
            }
            for k in 0..ch {
                let v = img[[r, c, k]];
                let dx = f64::from(img[[r, c + 1, k]] - v);
                let dy = f64::from(img[[r + 1, c, k]] - v);
                s += dx * dx + dy * dy;
            }
            n += 1;
        }
    }
    if n == 0 { 0.0 } else { s / n as f64 }
}

/// The ghosting figure of a blended frame: its [`gradient_energy`] over the mean of its two
/// source frames' (near 1: detail kept; below 1: detail averaged away). NaN when both sources
/// are flat.
#[must_use]
pub fn ghosting(blended: &Image, outgoing: &Image, incoming: &Image, mask: &Array2<bool>) -> f64 {
    let e = gradient_energy(blended, mask);
    let reference = 0.5 * (gradient_energy(outgoing, mask) + gradient_energy(incoming, mask));
    ratio(e, reference)
}

/// A texture box-filtered to `1/factor` of its size over the valid texels of a mask.
#[derive(Debug, Clone, PartialEq)]
struct LowPass {
    factor: usize,
    /// Per block, `1 / valid texels` (0 for a block below the coverage).
    inv_count: Array2<f32>,
    mask: Array2<bool>,
}

impl LowPass {
    fn new(mask: &Array2<bool>, factor: usize, coverage: f64) -> Self {
        let f = factor.max(1);
        let (h, w) = mask.dim();
        let (bh, bw) = (h.div_ceil(f), w.div_ceil(f));
        let mut count = Array2::<usize>::zeros((bh, bw));
        for ((r, c), &m) in mask.indexed_iter() {
            if m {
                count[[r / f, c / f]] += 1;
            }
        }
        let need = (coverage * (f * f) as f64).max(1.0);
        let low_mask = count.mapv(|n| n as f64 >= need);
        let inv_count = ndarray::Zip::from(&count)
            .and(&low_mask)
            .map_collect(|&n, &ok| if ok { 1.0 / n as f32 } else { 0.0 });
        LowPass {
            factor: f,
            inv_count,
            mask: low_mask,
        }
    }

    /// The low-pass texture of `img` (valid texels of `mask` only).
    fn apply(&self, img: &Image, mask: &Array2<bool>) -> Image {
        let f = self.factor;
        let (bh, bw) = self.mask.dim();
        let ch = img.dim().2;
        let mut out = Image::zeros((bh, bw, ch));
        for ((r, c), &m) in mask.indexed_iter() {
            if m {
                for k in 0..ch {
                    out[[r / f, c / f, k]] += img[[r, c, k]];
                }
            }
        }
        for ((r, c), &s) in self.inv_count.indexed_iter() {
            for k in 0..ch {
                out[[r, c, k]] *= s;
            }
        }
        out
    }
}

/// The running maxima of one resolution.
#[derive(Debug, Clone, Copy, Default)]
struct Maxima {
    transitions: f64,
    clips: f64,
    played: f64,
    hard_cut: f64,
}

impl Maxima {
    fn figures(&self) -> ChangeFigures {
        ChangeFigures {
            max_in_transitions: self.transitions,
            max_in_clips: self.clips,
            ratio: ratio(self.transitions, self.clips),
            max_in_played_clips: self.played,
            ratio_played: ratio(self.transitions, self.played),
            hard_cut_ratio: ratio(self.hard_cut, self.clips),
        }
    }
}

/// A frame at full and low-pass resolution.
#[derive(Debug, Clone)]
struct Pair {
    full: Image,
    low: Image,
}

/// Accumulates the [`TransitionScores`] of a schedule frame by frame.
#[derive(Debug, Clone)]
pub struct TransitionScorer {
    mask: Array2<bool>,
    low: LowPass,
    ghost: LowPass,
    full_max: Maxima,
    low_max: Maxima,
    /// The last clip frame pushed, with its clip.
    clip_prev: Option<(usize, Pair)>,
    /// The last output frame pushed and whether it lay in a transition.
    out_prev: Option<(Pair, bool)>,
    output_frames: usize,
    ghosting: Vec<f64>,
    /// Sums of the registration residuals before and after, and their count.
    residuals: (f64, f64, usize),
}

impl TransitionScorer {
    /// A scorer over the valid texels of `mask`.
    ///
    /// # Errors
    /// [`BlendError::InvalidParameter`] for a low-pass factor of 0 or a coverage outside
    /// `(0, 1]`.
    pub fn new(mask: &Array2<bool>, cfg: &ScoreConfig) -> Result<Self> {
        if cfg.low_pass_factor == 0 {
            return Err(BlendError::param(
                "low_pass_factor",
                0,
                "must be at least 1 (8 gives the 1/8-size texture)",
            ));
        }
        if cfg.ghosting_factor == 0 {
            return Err(BlendError::param(
                "ghosting_factor",
                0,
                "must be at least 1 (1 measures the texture as given)",
            ));
        }
        if !(cfg.low_pass_coverage > 0.0 && cfg.low_pass_coverage <= 1.0) {
            return Err(BlendError::param(
                "low_pass_coverage",
                cfg.low_pass_coverage,
                "must lie in (0, 1]",
            ));
        }
        Ok(TransitionScorer {
            mask: mask.clone(),
            low: LowPass::new(mask, cfg.low_pass_factor, cfg.low_pass_coverage),
            ghost: LowPass::new(mask, cfg.ghosting_factor, cfg.low_pass_coverage),
            full_max: Maxima::default(),
            low_max: Maxima::default(),
            clip_prev: None,
            out_prev: None,
            output_frames: 0,
            ghosting: Vec::new(),
            residuals: (0.0, 0.0, 0),
        })
    }

    fn check(&self, img: &Image, what: &str) -> Result<()> {
        let (h, w, _) = img.dim();
        let (mh, mw) = self.mask.dim();
        if (h, w) != (mh, mw) {
            return Err(BlendError::size(what, (mw, mh), (w, h)));
        }
        Ok(())
    }

    fn pair(&self, img: &Image) -> Pair {
        Pair {
            full: img.clone(),
            low: self.low.apply(img, &self.mask),
        }
    }

    /// The next frame of a clip, as the player will read it (e.g. quantised as written):
    /// consecutive pushes with the same `clip` are consecutive frames.
    ///
    /// # Errors
    /// [`BlendError::Shape`] for a frame of another size than the mask.
    pub fn push_clip_frame(&mut self, clip: usize, frame: &Image) -> Result<()> {
        self.check(frame, "clip frame")?;
        let cur = self.pair(frame);
        if let Some((c, prev)) = &self.clip_prev {
            if *c == clip {
                let d = mean_abs_change(&cur.full, &prev.full, &self.mask)?;
                let dl = mean_abs_change(&cur.low, &prev.low, &self.low.mask)?;
                self.full_max.clips = self.full_max.clips.max(d);
                self.low_max.clips = self.low_max.clips.max(dl);
            }
        }
        self.clip_prev = Some((clip, cur));
        Ok(())
    }

    /// The next output frame, with its recipe: the change from the previous output frame
    /// counts as a transition's when either frame lies in a window.
    ///
    /// # Errors
    /// [`BlendError::Shape`] for a frame of another size than the mask.
    pub fn push_output(&mut self, recipe: &FrameRecipe, frame: &Image) -> Result<()> {
        self.check(frame, "output frame")?;
        let cur = self.pair(frame);
        let in_t = recipe.transition.is_some();
        if let Some((prev, prev_in_t)) = &self.out_prev {
            let d = mean_abs_change(&cur.full, &prev.full, &self.mask)?;
            let dl = mean_abs_change(&cur.low, &prev.low, &self.low.mask)?;
            if in_t || *prev_in_t {
                self.full_max.transitions = self.full_max.transitions.max(d);
                self.low_max.transitions = self.low_max.transitions.max(dl);
            } else {
                self.full_max.played = self.full_max.played.max(d);
                self.low_max.played = self.low_max.played.max(dl);
            }
        }
        self.out_prev = Some((cur, in_t));
        self.output_frames += 1;
        Ok(())
    }

    /// A transition's reference frames (`from` → `to`): the change a hard cut would make.
    ///
    /// # Errors
    /// [`BlendError::Shape`] for frames of another size than the mask.
    pub fn push_hard_cut(&mut self, from: &Image, to: &Image) -> Result<()> {
        self.check(from, "hard-cut outgoing frame")?;
        self.check(to, "hard-cut incoming frame")?;
        let d = mean_abs_change(from, to, &self.mask)?;
        let (a, b) = (
            self.low.apply(from, &self.mask),
            self.low.apply(to, &self.mask),
        );
        let dl = mean_abs_change(&a, &b, &self.low.mask)?;
        self.full_max.hard_cut = self.full_max.hard_cut.max(d);
        self.low_max.hard_cut = self.low_max.hard_cut.max(dl);
        Ok(())
    }

    /// The middle frame of a window (`blended`) with the two frames it blends: records its
    /// [`ghosting`] figure on the `1/ghosting_factor`-size textures.
    ///
    /// # Errors
    /// [`BlendError::Shape`] for frames of another size than the mask.
    pub fn push_middle(
        &mut self,
        blended: &Image,
        outgoing: &Image,
        incoming: &Image,
    ) -> Result<()> {
        self.check(blended, "blended middle frame")?;
        self.check(outgoing, "outgoing middle frame")?;
        self.check(incoming, "incoming middle frame")?;
        let g = &self.ghost;
        let (b, o, i) = (
            g.apply(blended, &self.mask),
            g.apply(outgoing, &self.mask),
            g.apply(incoming, &self.mask),
        );
        self.ghosting.push(ghosting(&b, &o, &i, &g.mask));
        Ok(())
    }

    /// A transition's registration report: its residuals enter the means.
    pub fn push_registration(&mut self, report: &RegistrationReport) {
        self.residuals.0 += report.rms_before;
        self.residuals.1 += report.rms_after;
        self.residuals.2 += 1;
    }

    /// Every frame of a clip, in order (a convenience over
    /// [`TransitionScorer::push_clip_frame`]).
    ///
    /// # Errors
    /// Whatever reading a frame fails with; a frame of another size than the mask.
    pub fn push_clip(&mut self, clip: usize, source: &dyn FrameSource) -> Result<()> {
        for f in 0..source.len() {
            self.push_clip_frame(clip, &source.frame(f)?)?;
        }
        Ok(())
    }

    /// The scores so far.
    #[must_use]
    pub fn scores(&self) -> TransitionScores {
        TransitionScores {
            output_frames: self.output_frames,
            full: self.full_max.figures(),
            low_pass: self.low_max.figures(),
            ghosting: self.ghosting.clone(),
            residual_before: ratio(self.residuals.0, self.residuals.2 as f64),
            residual_after: ratio(self.residuals.1, self.residuals.2 as f64),
        }
    }
}

/// Whether output frame `recipe` is the middle frame of its window (step `len / 2`), whose
/// ghosting [`TransitionScorer::push_middle`] records.
#[must_use]
pub fn is_middle(recipe: &FrameRecipe) -> bool {
    recipe
        .transition
        .as_ref()
        .is_some_and(|s| s.step == s.len / 2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn low_pass_of_a_constant_is_the_constant_and_averages_blocks() {
        let mask = Array2::from_elem((16, 16), true);
        let lp = LowPass::new(&mask, 8, 0.5);
        let img = Image::from_shape_fn((16, 16, 1), |(r, c, _)| (r * 16 + c) as f32);
        let low = lp.apply(&img, &mask);
        assert_eq!(low.dim(), (2, 2, 1));
        // Block (0, 0) holds rows 0..8, columns 0..8: mean row 3.5, mean column 3.5.
        assert_relative_eq!(low[[0, 0, 0]], 3.5 * 16.0 + 3.5, epsilon = 1e-4);
        let flat = lp.apply(&Image::from_elem((16, 16, 3), 0.25), &mask);
        assert!(flat.iter().all(|v| (v - 0.25).abs() < 1e-6));
    }

    #[test]
    fn gradient_energy_of_a_ramp_is_its_slope_squared() {
        let mask = Array2::from_elem((8, 8), true);
        let ramp = Image::from_shape_fn((8, 8, 1), |(_, c, _)| 0.1 * c as f32);
        assert_relative_eq!(gradient_energy(&ramp, &mask), 0.01, epsilon = 1e-6);
        // Averaging a frame with itself keeps its detail: ghosting 1.
        assert_relative_eq!(ghosting(&ramp, &ramp, &ramp, &mask), 1.0, epsilon = 1e-9);
    }

    #[test]
    fn a_jump_counts_in_transitions_and_a_cut_against_the_clips() {
        let mask = Array2::from_elem((16, 16), true);
        let mut s = TransitionScorer::new(&mask, &ScoreConfig::default()).expect("scorer");
        let a = Image::from_elem((16, 16, 1), 0.2);
        let b = Image::from_elem((16, 16, 1), 0.3);
        s.push_clip_frame(0, &a).expect("push");
        s.push_clip_frame(0, &Image::from_elem((16, 16, 1), 0.21))
            .expect("push");
        // A new clip: no change counted across clips.
        s.push_clip_frame(1, &b).expect("push");
        s.push_hard_cut(&a, &b).expect("push");
        let f = s.scores().full;
        assert_relative_eq!(f.max_in_clips, 0.01, epsilon = 1e-6);
        assert_relative_eq!(f.hard_cut_ratio, 10.0, epsilon = 1e-3);
        assert!(s.push_clip_frame(0, &Image::zeros((8, 8, 1))).is_err());
    }
}
