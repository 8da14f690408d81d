//! The anisotropic cross-dissolve of §5.2: per-texel blend weights from the speed map.
//!
//! A texel of speed `s ∈ [0, 1]` dissolves over
//!
//! ```text
//! D(s) = min(slow + s · (fast − slow), n − 1)      frames      (defaults fast 4, slow 40)
//! ```
//!
//! centred in the window of `n` frames. With window time `t = τ · (n − 1)` (`τ` the global
//! dissolve progress, linear in time) and centre `c = (n − 1)/2`, the weight of the incoming
//! frame is
//!
//! ```text
//! α(s, τ) = clamp(½ + (t − c) / D(s), 0, 1).
//! ```
//!
//! So `α` is monotone in `τ`, `α = 0` at `τ = 0` and `α = 1` at `τ = 1` for every speed (the
//! clamp of `D` to `n − 1` keeps this true for windows shorter than the slow duration), and a
//! texel switches completely within `D(s)` frames: from `t = c − D/2` to `t = c + D/2`. A linear
//! ramp has the smallest largest per-frame change (`|B − A| / D`) of all monotone ramps of the
//! same duration. For a one-frame window (`n ≤ 1`), `α = τ`.

use facecore::Par;
use facecore::par::for_rows;
use ndarray::Array3;

use crate::error::{BlendError, Result, check_positive};
use crate::speed_map::SpeedMap;

/// Durations of the anisotropic cross-dissolve, in frames, and the parallelism of
/// [`dissolve_into`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DissolveConfig {
    /// Duration where the speed map is 1 (eyes, mouth). Paper: 4 frames.
    pub fast_frames: f64,
    /// Duration where the speed map is 0 (skin). Paper: 40 frames.
    pub slow_frames: f64,
    /// Whether [`dissolve_into`] blends bands of rows on rayon's pool; the frame is the same
    /// bit for bit either way. Default [`Par::Rayon`]. (A [`crate::TransitionBlender`] blends
    /// with [`crate::TransitionConfig::par`] and uses only the durations here.)
    pub par: Par,
}

impl Default for DissolveConfig {
    fn default() -> Self {
        DissolveConfig {
            fast_frames: 4.0,
            slow_frames: 40.0,
            par: Par::Rayon,
        }
    }
}

impl DissolveConfig {
    /// Checks both durations are finite and positive.
    ///
    /// # Errors
    /// [`BlendError::InvalidParameter`].
    pub fn validate(&self) -> Result<()> {
        check_positive("fast_frames", self.fast_frames, false)?;
        check_positive("slow_frames", self.slow_frames, false)
    }

    /// `D(s)` before the clamp to the window.
    #[must_use]
    pub fn duration(&self, speed: f64) -> f64 {
        let s = speed.clamp(0.0, 1.0);
        self.slow_frames + s * (self.fast_frames - self.slow_frames)
    }
}

/// Per-frame constants of the weight formula.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WeightParams {
    /// `t − c`.
    pub offset: f32,
    /// Window span `n − 1`.
    pub span: f32,
    pub fast: f32,
    pub slow: f32,
    /// `τ`, used for one-frame windows.
    pub tau: f32,
    /// `1 / span` (0 for a one-frame window).
    pub inv_span: f32,
}

impl WeightParams {
    pub(crate) fn new(tau: f64, len: usize, cfg: &DissolveConfig) -> Self {
        let span = len.saturating_sub(1) as f64;
        WeightParams {
            offset: (tau * span - span / 2.0) as f32,
            span: span as f32,
            fast: cfg.fast_frames as f32,
            slow: cfg.slow_frames as f32,
            tau: tau as f32,
            inv_span: if span > 0.0 { (1.0 / span) as f32 } else { 0.0 },
        }
    }

    /// The frame's [`Schedule`]: `α` as a function of a texel's precomputed `1 / D(s)` (see
    /// [`inverse_duration`]), with the cases that hold for the whole frame decided once.
    pub(crate) fn schedule(&self) -> Schedule {
        if self.span <= 0.0 {
            Schedule::Constant(self.tau.clamp(0.0, 1.0))
        } else if self.tau <= 0.0 {
            Schedule::Constant(0.0)
        } else if self.tau >= 1.0 {
            Schedule::Constant(1.0)
        } else {
            Schedule::Ramp {
                offset: self.offset,
                inv_span: self.inv_span,
            }
        }
    }

    #[inline(always)]
    pub(crate) fn alpha(&self, speed: f32) -> f32 {
        if self.span <= 0.0 {
            return self.tau.clamp(0.0, 1.0);
        }
        self.ramp(speed)
    }

    /// [`WeightParams::alpha`] of a window of more than one frame (`span > 0`).
    #[inline(always)]
    pub(crate) fn ramp(&self, speed: f32) -> f32 {
        let s = speed.clamp(0.0, 1.0);
        let d = self.slow + s * (self.fast - self.slow);
        // A select, not `f32::min` (NaN-aware, scalar on the baseline target): the same value
        // for the finite `d` here, and the weight loops vectorise.
        let d = if d < self.span { d } else { self.span };
        (0.5 + self.offset / d).clamp(0.0, 1.0)
    }
}

/// `α` of one frame as a function of a texel's `1 / D(s)`: `1 / min(D, span) = max(1 / D,
/// 1 / span)`, so there is no per-texel division. `τ = 0` and `τ = 1` (and a one-frame window)
/// are [`Schedule::Constant`], so they return 0 and 1 exactly.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Schedule {
    /// The same `α` at every texel.
    Constant(f32),
    /// `α = clamp(½ + offset · max(1 / D, inv_span), 0, 1)`.
    Ramp {
        /// `t − c`.
        offset: f32,
        /// `1 / span`.
        inv_span: f32,
    },
}

impl Schedule {
    /// `α` of a texel with `1 / D(s) = inv_duration`.
    #[inline(always)]
    pub(crate) fn alpha(self, inv_duration: f32) -> f32 {
        match self {
            Schedule::Constant(a) => a,
            Schedule::Ramp { offset, inv_span } => {
                // A select rather than `f32::max`, as in [`WeightParams::ramp`].
                let v = if inv_duration > inv_span {
                    inv_duration
                } else {
                    inv_span
                };
                (0.5 + offset * v).clamp(0.0, 1.0)
            }
        }
    }
}

/// `1 / D(s)` of a texel of speed `speed` (before the clamp of `D` to the window), the
/// per-texel part of the dissolve schedule that does not change from frame to frame.
#[must_use]
pub(crate) fn inverse_duration(speed: f32, cfg: &DissolveConfig) -> f32 {
    (1.0 / cfg.duration(f64::from(speed))) as f32
}

/// The incoming frame's weight `α(s, τ)` for a texel of speed `speed` at dissolve progress
/// `tau` in a window of `len` frames (see the module docs).
#[must_use]
pub fn dissolve_weight(speed: f32, tau: f64, len: usize, cfg: &DissolveConfig) -> f32 {
    WeightParams::new(tau, len, cfg).alpha(speed)
}

/// Blends two values with weight `a` so that `a = 0` and `a = 1` return the endpoints exactly.
#[inline(always)]
pub(crate) fn lerp_exact(o: f32, i: f32, a: f32) -> f32 {
    if a <= 0.0 {
        o
    } else if a >= 1.0 {
        i
    } else {
        o + a * (i - o)
    }
}

pub(crate) fn check_progress(name: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(BlendError::InvalidStep {
            message: format!("{name} = {v} must lie in [0, 1]"),
        })
    }
}

/// The cross-dissolve alone (no warp): `out = (1 − α) · outgoing + α · incoming` per texel,
/// with the parallelism of [`DissolveConfig::par`].
///
/// # Errors
/// Size or channel mismatches; a progress outside `[0, 1]`; an invalid configuration.
pub fn dissolve_into(
    outgoing: &Array3<f32>,
    incoming: &Array3<f32>,
    speed: &SpeedMap,
    tau: f64,
    len: usize,
    cfg: &DissolveConfig,
    out: &mut Array3<f32>,
) -> Result<()> {
    cfg.validate()?;
    check_progress("dissolve progress", tau)?;
    let (h, w, ch) = outgoing.dim();
    for (what, img) in [("incoming frame", incoming), ("output frame", &*out)] {
        let (hh, ww, cc) = img.dim();
        if (hh, ww) != (h, w) {
            return Err(BlendError::size(what, (w, h), (ww, hh)));
        }
        if cc != ch {
            return Err(BlendError::channels(what, (w, h), ch, cc));
        }
    }
    if (speed.width(), speed.height()) != (w, h) {
        return Err(BlendError::size(
            "speed map",
            (w, h),
            (speed.width(), speed.height()),
        ));
    }
    let wp = WeightParams::new(tau, len, cfg);
    let o = facecore::image::contiguous(outgoing);
    let i = facecore::image::contiguous(incoming);
    let sp = speed
        .values()
        .as_slice()
        .map(std::borrow::Cow::Borrowed)
        .unwrap_or_else(|| {
            std::borrow::Cow::Owned(speed.values().iter().copied().collect::<Vec<f32>>())
        });
    let out_s = out.as_slice_mut().ok_or_else(|| {
        BlendError::param("out", "non-contiguous", "pass a standard-layout array")
    })?;
    let par = cfg.par;
    match ch {
        1 => for_rows(par, out_s, w, |r, row| {
            dissolve_row::<1>(&wp, &o, &i, &sp[r * w..(r + 1) * w], r, row);
        }),
        3 => for_rows(par, out_s, w * 3, |r, row| {
            dissolve_row::<3>(&wp, &o, &i, &sp[r * w..(r + 1) * w], r, row);
        }),
        4 => for_rows(par, out_s, w * 4, |r, row| {
            dissolve_row::<4>(&wp, &o, &i, &sp[r * w..(r + 1) * w], r, row);
        }),
        _ => for_rows(par, out_s, w * ch, |r, row| {
            for c in 0..w {
                let a = wp.alpha(sp[r * w + c]);
                let base = (r * w + c) * ch;
                for k in 0..ch {
                    row[c * ch + k] = lerp_exact(o[base + k], i[base + k], a);
                }
            }
        }),
    }
    Ok(())
}

/// Texels per block of [`dissolve_row`]: the weights of a block are computed first (a loop that
/// vectorises), then the blend of the block ([`dissolve_block`]).
const DISSOLVE_BLOCK: usize = 64;

/// The most channels [`dissolve_block`] takes (`CH ≤ 4`).
const MAX_FLAT_CHANNELS: usize = 4;

/// One row of [`dissolve_into`] for `CH` channels, in blocks of [`DISSOLVE_BLOCK`] texels.
#[inline(always)]
fn dissolve_row<const CH: usize>(
    wp: &WeightParams,
    o: &[f32],
    i: &[f32],
    speed: &[f32],
    r: usize,
    row: &mut [f32],
) {
    let n = row.len();
    let (o, i) = (&o[r * n..(r + 1) * n], &i[r * n..(r + 1) * n]);
    let mut al = [0.0f32; DISSOLVE_BLOCK];
    for (((dst, o), i), s) in row
        .chunks_mut(CH * DISSOLVE_BLOCK)
        .zip(o.chunks(CH * DISSOLVE_BLOCK))
        .zip(i.chunks(CH * DISSOLVE_BLOCK))
        .zip(speed.chunks(DISSOLVE_BLOCK))
    {
        let al = &mut al[..s.len()];
        if wp.span <= 0.0 {
            al.fill(wp.tau.clamp(0.0, 1.0));
        } else {
            for (a, &s) in al.iter_mut().zip(s) {
                *a = wp.ramp(s);
            }
        }
        dissolve_block::<CH>(dst, o, i, al);
    }
}

/// The smallest and the largest of `a` (`(+∞, −∞)` when empty); exact, so in any order.
#[inline(always)]
fn weight_range(a: &[f32]) -> (f32, f32) {
    a.iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (if v < lo { v } else { lo }, if v > hi { v } else { hi })
        })
}

/// [`dissolve_texel`] over a block of texels (`CH` interleaved channels in `dst`, `o`, `i`, one
/// weight per texel in `alpha`, at most [`DISSOLVE_BLOCK`] texels of at most
/// [`MAX_FLAT_CHANNELS`] channels), with the same value at every texel. A block whose weights all
/// lie strictly inside `(0, 1)` — or that is all 0 or all 1 — has no per-texel test: its lerp
/// runs over the flat channel values, so it vectorises.
#[inline(always)]
pub(crate) fn dissolve_block<const CH: usize>(
    dst: &mut [f32],
    o: &[f32],
    i: &[f32],
    alpha: &[f32],
) {
    debug_assert!(dst.len() == alpha.len() * CH && o.len() == dst.len() && i.len() == dst.len());
    debug_assert!(CH <= MAX_FLAT_CHANNELS && alpha.len() <= DISSOLVE_BLOCK);
    let (lo, hi) = weight_range(alpha);
    if hi <= 0.0 {
        dst.copy_from_slice(o);
    } else if lo >= 1.0 {
        dst.copy_from_slice(i);
    } else if lo > 0.0 && hi < 1.0 {
        // Four texels at a time: their weights spread over the `4 · CH` channel values first.
        const T: usize = 4;
        let mut dc = dst.chunks_exact_mut(T * CH);
        let mut oc = o.chunks_exact(T * CH);
        let mut ic = i.chunks_exact(T * CH);
        let mut ac = alpha.chunks_exact(T);
        for (((d, o), i), a) in (&mut dc).zip(&mut oc).zip(&mut ic).zip(&mut ac) {
            let mut aa = [0.0f32; T * MAX_FLAT_CHANNELS];
            for t in 0..T {
                for k in 0..CH {
                    aa[t * CH + k] = a[t];
                }
            }
            for j in 0..T * CH {
                d[j] = o[j] + aa[j] * (i[j] - o[j]);
            }
        }
        for (((d, o), i), &a) in dc
            .into_remainder()
            .chunks_exact_mut(CH)
            .zip(oc.remainder().chunks_exact(CH))
            .zip(ic.remainder().chunks_exact(CH))
            .zip(ac.remainder())
        {
            for k in 0..CH {
                d[k] = o[k] + a * (i[k] - o[k]);
            }
        }
    } else {
        for (((d, o), i), &a) in dst
            .chunks_exact_mut(CH)
            .zip(o.chunks_exact(CH))
            .zip(i.chunks_exact(CH))
            .zip(alpha)
        {
            dissolve_texel(d, o, i, a);
        }
    }
}

/// [`lerp_exact`] over one texel's channels: `o` at `a ≤ 0`, `i` at `a ≥ 1` (copied, so the
/// endpoints are exact), `o + a (i − o)` between; one decision per texel, not per channel.
#[inline(always)]
pub(crate) fn dissolve_texel(dst: &mut [f32], o: &[f32], i: &[f32], a: f32) {
    if a <= 0.0 {
        dst.copy_from_slice(o);
    } else if a >= 1.0 {
        dst.copy_from_slice(i);
    } else {
        for ((d, &o), &i) in dst.iter_mut().zip(o).zip(i) {
            *d = o + a * (i - o);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn endpoints_and_centre() {
        let cfg = DissolveConfig::default();
        for s in [0.0f32, 0.3, 1.0] {
            assert_relative_eq!(dissolve_weight(s, 0.0, 60, &cfg), 0.0);
            assert_relative_eq!(dissolve_weight(s, 1.0, 60, &cfg), 1.0);
            assert_relative_eq!(dissolve_weight(s, 0.5, 60, &cfg), 0.5, epsilon = 1e-6);
        }
        // Short window: the slow duration is clamped, the endpoints still hold.
        assert_relative_eq!(dissolve_weight(0.0, 0.0, 10, &cfg), 0.0);
        assert_relative_eq!(dissolve_weight(0.0, 1.0, 10, &cfg), 1.0);
        assert_relative_eq!(dissolve_weight(0.0, 1.0, 1, &cfg), 1.0);
    }
}
