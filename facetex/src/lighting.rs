//! Lighting normalisation between texture clips (beyond the paper).
//!
//! The paper captures under homogeneous lighting (§6) and lists lighting that changes between
//! takes as a limitation and future work (§6, §7): such a change is baked into every texture of
//! a clip, so at a transition the cross-dissolve of §5.2 has to carry it. Spread over a window of
//! `n` frames it adds about `|ΔL| / n` to every frame's change, which can exceed the clips' own
//! largest per-frame change when the clips are short (on the synthetic actor, gains of
//! 0.85–1.1 per clip make the hard cut 26× the clips' own change; the gain is 90–95 % of it).
//!
//! [`LightingGain`] removes the global part before any transition is blended: one gain per
//! channel, `g_k = Σ w·r_k·t_k / Σ w·t_k²` (least squares of `g·t ≈ r`), fitted over the texels
//! valid in both the reference texture `r` (e.g. the first frame of the first clip) and the
//! clip's texture `t`, then refitted without the texels whose residual is more than
//! [`LightingConfig::outlier_factor`] times the median (mouth and eyes that changed with the
//! expression). Multiplying every frame of the clip by `g` brings it to the reference lighting;
//! what is left at a transition is expression and alignment, which §5.1–5.2 handle.
//!
//! [`crate::clips::ClipWriter`] applies it to every clip it writes when
//! [`crate::clips::ClipsConfig::normalise_lighting`] is on (the default), with the first textured
//! frame as the reference.
//!
//! ```
//! use facetex::lighting::{LightingConfig, LightingGain};
//! use facetex::ndarray::{Array2, Array3};
//!
//! // A texture and the same texture under a light 20 % brighter with a warm tint.
//! let t = Array3::from_shape_fn((32, 32, 3), |(r, c, k)| 0.2 + 0.01 * ((r + 2 * c + k) % 40) as f32);
//! let light = [1.2f32, 1.1, 0.95];
//! let r = Array3::from_shape_fn((32, 32, 3), |(y, x, k)| t[[y, x, k]] * light[k]);
//! let mask = Array2::from_elem((32, 32), true);
//! let g = LightingGain::estimate(&r, &mask, &t, &mask, &LightingConfig::default())?;
//! for (gk, lk) in g.gains().iter().zip(light) {
//!     assert!((gk - lk).abs() < 1e-4);
//! }
//! let mut u = t.clone();
//! g.apply_in_place(&mut u);
//! assert!(u.iter().zip(r.iter()).all(|(a, b)| (a - b).abs() < 1e-4));
//! # Ok::<(), facetex::TexError>(())
//! ```

use facecore::Image;
use ndarray::Array2;

use crate::error::{Result, TexError};

/// Settings of [`LightingGain::estimate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LightingConfig {
    /// Fewest texels valid in both textures for a fit. Default 64.
    pub min_texels: usize,
    /// Texels whose residual after the first fit exceeds this many times the median residual
    /// are left out of the second. Default 3; `f32::INFINITY` keeps every texel.
    pub outlier_factor: f32,
    /// Gains are clamped to `[1 / max_gain, max_gain]`, so that a nearly black channel cannot
    /// blow up. Default 4.
    pub max_gain: f32,
}

impl Default for LightingConfig {
    fn default() -> Self {
        LightingConfig {
            min_texels: 64,
            outlier_factor: 3.0,
            max_gain: 4.0,
        }
    }
}

impl LightingConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`TexError::InvalidParameter`] for an `outlier_factor` that is not positive (or
    /// `f32::INFINITY`), or a `max_gain` below 1 or not finite.
    pub fn validate(&self) -> Result<()> {
        let factor = self.outlier_factor;
        if !(factor == f32::INFINITY || (factor.is_finite() && factor > 0.0)) {
            return Err(TexError::InvalidParameter {
                name: "outlier_factor",
                message: format!("{factor}: must be positive (f32::INFINITY keeps every texel)"),
            });
        }
        if !(self.max_gain.is_finite() && self.max_gain >= 1.0) {
            return Err(TexError::InvalidParameter {
                name: "max_gain",
                message: format!("{}: must be finite and at least 1", self.max_gain),
            });
        }
        Ok(())
    }
}

/// Per-channel gains that bring a texture clip to a reference lighting (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct LightingGain {
    gains: Vec<f32>,
    texels: usize,
}

impl LightingGain {
    /// Gain 1 on each of `channels` channels.
    #[must_use]
    pub fn identity(channels: usize) -> Self {
        LightingGain {
            gains: vec![1.0; channels],
            texels: 0,
        }
    }

    /// The gain of each channel.
    #[must_use]
    pub fn gains(&self) -> &[f32] {
        &self.gains
    }

    /// Texels the final fit used (0 for [`LightingGain::identity`]).
    #[must_use]
    pub fn texels(&self) -> usize {
        self.texels
    }

    /// Fits the gains that map `texture` (valid where `mask`) onto `reference` (valid where
    /// `reference_mask`). Texels with a non-finite value in either image are skipped; a channel
    /// that is zero on every used texel keeps gain 1.
    ///
    /// # Errors
    /// [`TexError::Shape`] when the images or masks differ in shape; [`TexError::TooFewTexels`] when fewer than
    /// [`LightingConfig::min_texels`] texels are valid in both; the errors of
    /// [`LightingConfig::validate`].
    pub fn estimate(
        reference: &Image,
        reference_mask: &Array2<bool>,
        texture: &Image,
        mask: &Array2<bool>,
        cfg: &LightingConfig,
    ) -> Result<LightingGain> {
        cfg.validate()?;
        let (h, w, ch) = reference.dim();
        let found = texture.dim();
        if found != (h, w, ch) {
            return Err(TexError::layer_shape(
                "lighting: texture (against the reference)",
                [h, w, ch],
                [found.0, found.1, found.2],
            ));
        }
        for (what, m) in [
            ("lighting: reference mask", reference_mask),
            ("lighting: mask", mask),
        ] {
            if m.dim() != (h, w) {
                return Err(TexError::named_mask_shape(
                    what,
                    [h, w],
                    [m.dim().0, m.dim().1],
                ));
            }
        }
        // The texels valid in both, with finite values in every channel.
        let used: Vec<(usize, usize)> = reference_mask
            .indexed_iter()
            .filter(|&((r, c), &a)| {
                a && mask[[r, c]]
                    && (0..ch)
                        .all(|k| reference[[r, c, k]].is_finite() && texture[[r, c, k]].is_finite())
            })
            .map(|(rc, _)| rc)
            .collect();
        if used.len() < cfg.min_texels.max(1) {
            return Err(TexError::TooFewTexels {
                what: "lighting: texels valid in both textures",
                valid: used.len(),
                required: cfg.min_texels.max(1),
            });
        }
        let fit = |keep: &dyn Fn(usize) -> bool| -> (Vec<f32>, usize) {
            let mut num = vec![0.0f64; ch];
            let mut den = vec![0.0f64; ch];
            let mut n = 0usize;
            for (i, &(r, c)) in used.iter().enumerate() {
                if !keep(i) {
                    continue;
                }
                n += 1;
                for k in 0..ch {
                    let (a, b) = (
                        f64::from(reference[[r, c, k]]),
                        f64::from(texture[[r, c, k]]),
                    );
                    num[k] += a * b;
                    den[k] += b * b;
                }
            }
            let lo = 1.0 / cfg.max_gain;
            let g = num
                .iter()
                .zip(&den)
                .map(|(&a, &b)| {
                    if b > 0.0 {
                        ((a / b) as f32).clamp(lo, cfg.max_gain)
                    } else {
                        1.0
                    }
                })
                .collect();
            (g, n)
        };
        let (first, n) = fit(&|_| true);
        let mut gains = first;
        let mut texels = n;
        if cfg.outlier_factor.is_finite() {
            let residual: Vec<f32> = used
                .iter()
                .map(|&(r, c)| {
                    (0..ch)
                        .map(|k| (gains[k] * texture[[r, c, k]] - reference[[r, c, k]]).abs())
                        .sum::<f32>()
                })
                .collect();
            let mut sorted = residual.clone();
            let mid = sorted.len() / 2;
            let (_, median, _) = sorted.select_nth_unstable_by(mid, f32::total_cmp);
            let limit = cfg.outlier_factor * *median;
            if limit > 0.0 {
                let (g, n) = fit(&|i| residual[i] <= limit);
                if n >= cfg.min_texels.max(1) {
                    gains = g;
                    texels = n;
                }
            }
        }
        Ok(LightingGain { gains, texels })
    }

    /// Multiplies every texel of `img` by the gains (channels beyond the gains' count are left
    /// as they are).
    pub fn apply_in_place(&self, img: &mut Image) {
        for mut px in img.lanes_mut(ndarray::Axis(2)) {
            for (v, g) in px.iter_mut().zip(&self.gains) {
                *v *= g;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;
    use proptest::prelude::*;

    fn texture(n: usize, seed: u32) -> Image {
        Array3::from_shape_fn((n, n, 3), |(r, c, k)| {
            let h = (r as u32).wrapping_mul(73_856_093)
                ^ (c as u32).wrapping_mul(19_349_663)
                ^ (k as u32).wrapping_mul(83_492_791);
            0.15 + 0.6 * (((h ^ seed).wrapping_mul(2_654_435_761) >> 8) as f32 / 16_777_216.0)
        })
    }

    fn scaled(t: &Image, g: [f32; 3]) -> Image {
        Array3::from_shape_fn(t.dim(), |(r, c, k)| t[[r, c, k]] * g[k])
    }

    #[test]
    fn a_pure_gain_is_recovered_and_undone() {
        let t = texture(40, 1);
        let light = [0.85f32, 1.1, 1.04];
        let r = scaled(&t, light);
        let mask = Array2::from_elem((40, 40), true);
        let g =
            LightingGain::estimate(&r, &mask, &t, &mask, &LightingConfig::default()).expect("fit");
        for (a, b) in g.gains().iter().zip(light) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        let mut u = t.clone();
        g.apply_in_place(&mut u);
        let err = u
            .iter()
            .zip(r.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 1e-5, "{err}");
    }

    #[test]
    fn a_changed_region_does_not_bias_the_gain() {
        // The reference is the texture under another light, except a "mouth" that changed
        // (10 % of the texels, replaced by other values): the refit leaves it out.
        let t = texture(60, 2);
        let light = [1.2f32, 0.9, 1.0];
        let mut r = scaled(&t, light);
        let other = texture(60, 99);
        for y in 40..46 {
            for x in 0..60 {
                for k in 0..3 {
                    r[[y, x, k]] = other[[y, x, k]];
                }
            }
        }
        let mask = Array2::from_elem((60, 60), true);
        let robust =
            LightingGain::estimate(&r, &mask, &t, &mask, &LightingConfig::default()).expect("fit");
        let plain = LightingGain::estimate(
            &r,
            &mask,
            &t,
            &mask,
            &LightingConfig {
                outlier_factor: f32::INFINITY,
                ..LightingConfig::default()
            },
        )
        .expect("fit");
        let err = |g: &LightingGain| {
            g.gains()
                .iter()
                .zip(light)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max)
        };
        assert!(err(&robust) < 0.3 * err(&plain), "{robust:?} vs {plain:?}");
        assert!(err(&robust) < 0.01, "{robust:?}");
        assert!(robust.texels() < 60 * 60);
    }

    #[test]
    fn only_texels_valid_in_both_count() {
        // Outside the common mask the reference is garbage; the fit must not see it.
        let t = texture(32, 3);
        let light = [0.9f32, 0.95, 1.1];
        let mut r = scaled(&t, light);
        let rmask = Array2::from_shape_fn((32, 32), |(y, _)| y < 24);
        let tmask = Array2::from_shape_fn((32, 32), |(_, x)| x >= 4);
        for y in 0..32 {
            for x in 0..32 {
                if !(rmask[[y, x]] && tmask[[y, x]]) {
                    r[[y, x, 0]] = 5.0;
                    r[[y, x, 1]] = f32::NAN;
                }
            }
        }
        let cfg = LightingConfig {
            outlier_factor: f32::INFINITY,
            ..LightingConfig::default()
        };
        let g = LightingGain::estimate(&r, &rmask, &t, &tmask, &cfg).expect("fit");
        assert_eq!(g.texels(), 24 * 28);
        for (a, b) in g.gains().iter().zip(light) {
            assert!((a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn bad_input_gets_typed_errors() {
        let t = texture(16, 4);
        let m = Array2::from_elem((16, 16), true);
        let cfg = LightingConfig::default();
        let small = texture(8, 4);
        assert!(matches!(
            LightingGain::estimate(&t, &m, &small, &m, &cfg),
            Err(TexError::Shape(_))
        ));
        let grey = Array3::<f32>::zeros((16, 16, 1));
        assert!(matches!(
            LightingGain::estimate(&t, &m, &grey, &m, &cfg),
            Err(TexError::Shape(_))
        ));
        let m8 = Array2::from_elem((8, 8), true);
        assert!(matches!(
            LightingGain::estimate(&t, &m8, &t, &m, &cfg),
            Err(TexError::Shape(facecore::ShapeMismatch {
                expected: (16, 16, 1),
                found: (8, 8, 1),
                ..
            }))
        ));
        let none = Array2::from_elem((16, 16), false);
        assert!(matches!(
            LightingGain::estimate(&t, &m, &t, &none, &cfg),
            Err(TexError::TooFewTexels { valid: 0, .. })
        ));
        let bad = LightingConfig {
            max_gain: f32::NAN,
            ..cfg
        };
        assert!(matches!(
            LightingGain::estimate(&t, &m, &t, &m, &bad),
            Err(TexError::InvalidParameter {
                name: "max_gain",
                ..
            })
        ));
        // A black channel keeps gain 1 and a huge ratio is clamped.
        let mut dark = t.clone();
        dark.index_axis_mut(ndarray::Axis(2), 0).fill(0.0);
        dark.index_axis_mut(ndarray::Axis(2), 1)
            .mapv_inplace(|v| v * 1e-3);
        let g = LightingGain::estimate(&t, &m, &dark, &m, &cfg).expect("fit");
        assert!((g.gains()[0] - 1.0).abs() < f32::EPSILON);
        assert!((g.gains()[1] - cfg.max_gain).abs() < 1e-6);
    }

    proptest! {
        /// Fitting a texture onto itself under light `a`, from itself under light `b`, gives
        /// `a / b` per channel: the fit depends only on the ratio of the lights.
        #[test]
        fn the_gain_is_the_ratio_of_the_lights(
            a in proptest::array::uniform3(0.5f32..1.5),
            b in proptest::array::uniform3(0.5f32..1.5),
            seed in 0u32..1000,
        ) {
            let t = texture(24, seed);
            let m = Array2::from_elem((24, 24), true);
            let g = LightingGain::estimate(&scaled(&t, a), &m, &scaled(&t, b), &m, &LightingConfig::default())
                .expect("fit");
            for k in 0..3 {
                prop_assert!((g.gains()[k] - a[k] / b[k]).abs() < 1e-4 * (a[k] / b[k]));
            }
        }
    }
}
