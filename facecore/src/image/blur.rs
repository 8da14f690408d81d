//! Separable Gaussian blur with replicated borders.

use ndarray::{Array3, ArrayView3};

use super::Image;

/// Normalised 1-D Gaussian kernel of standard deviation `sigma`, radius `ceil(3σ)`.
#[must_use]
pub fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 || !sigma.is_finite() {
        return vec![1.0];
    }
    let radius = (3.0 * sigma).ceil() as i64;
    let mut k: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k.into_iter().map(|v| v as f32).collect()
}

/// Separable Gaussian blur with replicated borders.
#[must_use]
pub fn gaussian_blur(img: &ArrayView3<'_, f32>, sigma: f64) -> Image {
    let mut out = Array3::<f32>::zeros(img.dim());
    let mut tmp = Array3::<f32>::zeros(img.dim());
    gaussian_blur_into(img, sigma, &mut tmp, &mut out);
    out
}

/// [`gaussian_blur`] into caller-owned buffers (`tmp` and `out` of the image's shape).
///
/// # Panics
/// When a buffer's shape differs from the image's.
pub fn gaussian_blur_into(img: &ArrayView3<'_, f32>, sigma: f64, tmp: &mut Image, out: &mut Image) {
    let (h, w, ch) = img.dim();
    assert_eq!(tmp.dim(), (h, w, ch), "blur buffer shape");
    assert_eq!(out.dim(), (h, w, ch), "blur buffer shape");
    let k = gaussian_kernel(sigma);
    let r = (k.len() / 2) as isize;
    // Horizontal pass.
    for y in 0..h {
        for x in 0..w {
            for c in 0..ch {
                let mut acc = 0.0f32;
                for (i, &kv) in k.iter().enumerate() {
                    let xx = (x as isize + i as isize - r).clamp(0, w as isize - 1) as usize;
                    acc += kv * img[[y, xx, c]];
                }
                tmp[[y, x, c]] = acc;
            }
        }
    }
    // Vertical pass.
    for y in 0..h {
        for x in 0..w {
            for c in 0..ch {
                let mut acc = 0.0f32;
                for (i, &kv) in k.iter().enumerate() {
                    let yy = (y as isize + i as isize - r).clamp(0, h as isize - 1) as usize;
                    acc += kv * tmp[[yy, x, c]];
                }
                out[[y, x, c]] = acc;
            }
        }
    }
}
