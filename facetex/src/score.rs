//! Scores of texture frames against ground truth and between frames.
//!
//! The figures the design asks of this stage (§4.3 scored against the synthetic actor): the
//! PSNR of a texture against the true texture **over the texels some camera sees**
//! ([`crate::fill::seen_mask`]: the texels seen by their label's camera; the others are filled
//! from the still texture or smoothly, and are not what the mosaic recovered), and the mean
//! per-frame change of a clip as it is written.
//!
//! A frame with no seen texel has no PSNR: [`psnr_seen`] returns `None`, never NaN, and
//! [`PsnrMean`] leaves it out.
//!
//! ```
//! use facetex::ndarray::{Array2, Array3};
//! use facetex::score::psnr_seen;
//!
//! let truth = Array3::from_elem((8, 8, 3), 0.5f32);
//! let mut texture = truth.clone();
//! texture[[0, 0, 0]] = 0.6; // wrong, but not seen
//! let mut seen = Array2::from_elem((8, 8), true);
//! seen[[0, 0]] = false;
//! assert_eq!(psnr_seen(&texture, &truth, &seen)?, Some(f64::INFINITY));
//! let nothing = Array2::from_elem((8, 8), false);
//! assert_eq!(psnr_seen(&texture, &truth, &nothing)?, None);
//! # Ok::<(), facetex::TexError>(())
//! ```

use facecore::Image;
use facecore::image::psnr;
use ndarray::Array2;

use crate::error::{Result, TexError};

/// Checks that `image` has the shape of `reference` (what is named by `what`) and `mask` its
/// rows × columns.
fn check_shapes(reference: &Image, image: &Image, what: &str, mask: &Array2<bool>) -> Result<()> {
    let (h, w, ch) = reference.dim();
    let found = image.dim();
    if found != (h, w, ch) {
        return Err(TexError::layer_shape(
            what,
            [h, w, ch],
            [found.0, found.1, found.2],
        ));
    }
    if mask.dim() != (h, w) {
        return Err(TexError::named_mask_shape(
            "score: seen mask",
            [h, w],
            [mask.dim().0, mask.dim().1],
        ));
    }
    Ok(())
}

/// PSNR in dB (peak 1) of `texture` against `truth` over the texels where `seen` is true:
/// `10 log₁₀(1 / MSE)` with the mean over those texels and all channels. `None` when no texel
/// is seen, `Some(f64::INFINITY)` when they are all equal.
///
/// # Errors
/// [`TexError::Shape`] when `truth` is not of `texture`'s shape or `seen` not its rows ×
/// columns.
pub fn psnr_seen(texture: &Image, truth: &Image, seen: &Array2<bool>) -> Result<Option<f64>> {
    check_shapes(texture, truth, "score: true texture", seen)?;
    if !seen.iter().any(|&s| s) {
        return Ok(None);
    }
    Ok(Some(psnr(&texture.view(), &truth.view(), Some(seen))))
}

/// The mean PSNR over frames: frames without a seen texel, and perfect frames (infinite
/// PSNR, which would swamp the mean), are left out and counted apart.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PsnrMean {
    sum: f64,
    /// Frames whose finite PSNR is in the mean.
    pub frames: usize,
    /// Frames left out: nothing seen, or identical to the truth.
    pub skipped: usize,
}

impl PsnrMean {
    /// Adds one frame's [`psnr_seen`].
    pub fn add(&mut self, psnr: Option<f64>) {
        match psnr {
            Some(p) if p.is_finite() => {
                self.sum += p;
                self.frames += 1;
            }
            _ => self.skipped += 1,
        }
    }

    /// Adds another mean's frames.
    pub fn merge(&mut self, other: &PsnrMean) {
        self.sum += other.sum;
        self.frames += other.frames;
        self.skipped += other.skipped;
    }

    /// The mean in dB, `None` without a frame.
    #[must_use]
    pub fn mean(&self) -> Option<f64> {
        (self.frames > 0).then(|| self.sum / self.frames as f64)
    }
}

pub use facecore::image::quantise;

/// Mean absolute difference `(1 / 3n) Σ_k |a_k − b_k|` over the `n` texels where `mask` is
/// true (0 for none): the per-frame change of a texture sequence.
///
/// # Errors
/// [`TexError::Shape`] when `b` is not of `a`'s shape or `mask` not its rows × columns.
pub fn mean_abs_change(a: &Image, b: &Image, mask: &Array2<bool>) -> Result<f64> {
    check_shapes(a, b, "score: second texture", mask)?;
    Ok(facecore::image::mean_abs_change(a, b, mask)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use facecore::image::BitDepth;
    use ndarray::Array3;

    #[test]
    fn psnr_of_a_known_error_is_analytic() {
        // An error of 0.1 on every seen texel and channel: MSE 0.01, PSNR 20 dB; the unseen
        // half is wrong by 0.5 and must not count.
        let truth = Array3::from_elem((4, 6, 3), 0.4f32);
        let texture = Array3::from_shape_fn((4, 6, 3), |(_, c, _)| if c < 3 { 0.5 } else { 0.9 });
        let seen = Array2::from_shape_fn((4, 6), |(_, c)| c < 3);
        let p = psnr_seen(&texture, &truth, &seen)
            .expect("psnr")
            .expect("seen");
        assert_relative_eq!(p, 20.0, epsilon = 1e-5);
    }

    #[test]
    fn nothing_seen_is_none_and_shapes_are_checked() {
        let t = Array3::zeros((4, 4, 3));
        let none = Array2::from_elem((4, 4), false);
        assert_eq!(psnr_seen(&t, &t, &none).expect("psnr"), None);
        let mut mean = PsnrMean::default();
        mean.add(None);
        mean.add(Some(f64::INFINITY));
        assert_eq!(mean.mean(), None);
        assert_eq!(mean.skipped, 2);
        mean.add(Some(30.0));
        mean.add(Some(20.0));
        assert_eq!(mean.mean(), Some(25.0));
        assert!(matches!(
            psnr_seen(&t, &Array3::zeros((4, 5, 3)), &none),
            Err(TexError::Shape(_))
        ));
        assert!(matches!(
            psnr_seen(&t, &t, &Array2::from_elem((3, 4), true)),
            Err(TexError::Shape(facecore::ShapeMismatch {
                expected: (4, 4, 1),
                found: (4, 3, 1),
                ..
            }))
        ));
        assert!(matches!(
            mean_abs_change(&t, &Array3::zeros((4, 4, 1)), &none),
            Err(TexError::Shape(_))
        ));
    }

    #[test]
    fn change_and_quantisation() {
        let a = Array3::from_elem((2, 2, 3), 0.25f32);
        let b = Array3::from_elem((2, 2, 3), 0.75f32);
        let mask = Array2::from_shape_fn((2, 2), |(r, _)| r == 0);
        assert_relative_eq!(mean_abs_change(&a, &b, &mask).expect("change"), 0.5);
        assert_relative_eq!(quantise(0.5, BitDepth::Eight), 128.0 / 255.0);
        assert_relative_eq!(quantise(2.0, BitDepth::Sixteen), 1.0);
        // The PNG writer's own 8-bit rounding.
        for v in [0.0f32, 0.1, 0.333, 0.5, 0.999] {
            let png = f32::from(facecore::image::to_u8(v)) / 255.0;
            assert_relative_eq!(quantise(v, BitDepth::Eight), png);
        }
    }
}
