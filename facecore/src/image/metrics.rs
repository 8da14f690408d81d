//! Image comparison: PSNR and the mean absolute change of a sequence.

use ndarray::{Array2, ArrayView3};

use super::{Image, shape};
use crate::error::{Result, ShapeMismatch};

/// Peak signal-to-noise ratio in dB of `a` against `b` (peak 1), over the pixels where `mask`
/// is true (all pixels without a mask). `f64::INFINITY` for identical images; `NaN` when the mask
/// is empty.
///
/// # Panics
/// When the shapes differ.
#[must_use]
pub fn psnr(a: &ArrayView3<'_, f32>, b: &ArrayView3<'_, f32>, mask: Option<&Array2<bool>>) -> f64 {
    assert_eq!(a.dim(), b.dim(), "psnr of images of different shapes");
    let mut se = 0.0f64;
    let mut n = 0usize;
    for ((r, c, k), &va) in a.indexed_iter() {
        if mask.is_some_and(|m| !m[[r, c]]) {
            continue;
        }
        let d = f64::from(va) - f64::from(b[[r, c, k]]);
        se += d * d;
        n += 1;
    }
    if n == 0 {
        return f64::NAN;
    }
    let mse = se / n as f64;
    if mse <= 0.0 {
        f64::INFINITY
    } else {
        10.0 * (1.0 / mse).log10()
    }
}

/// Mean absolute difference `(1 / Cn) Σ |a − b|` over the `n` pixels where `mask` is true and
/// all `C` channels (0 for an empty mask): the per-frame change of an image sequence, as the
/// crates score textures and transitions.
///
/// # Errors
/// [`crate::CoreError::Shape`] when `b` is not of `a`'s shape or `mask` not of its size.
pub fn mean_abs_change(a: &Image, b: &Image, mask: &Array2<bool>) -> Result<f64> {
    let (h, w, ch) = a.dim();
    ShapeMismatch::check("second image of a change", (w, h, ch), shape(&b.view()))?;
    let (mh, mw) = mask.dim();
    ShapeMismatch::check("mask of a change", (w, h, 1), (mw, mh, 1))?;
    let (mut s, mut n) = (0.0f64, 0usize);
    for ((r, c), &m) in mask.indexed_iter() {
        if m {
            for k in 0..ch {
                s += f64::from((a[[r, c, k]] - b[[r, c, k]]).abs());
            }
            n += ch;
        }
    }
    Ok(if n == 0 { 0.0 } else { s / n as f64 })
}
