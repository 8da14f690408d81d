//! Gaussian image pyramids of multi-channel images.

use ndarray::{Array3, ArrayView3};

use super::{Image, gaussian_blur};

/// Halves an image (each output pixel the mean of a 2×2 block after a σ = 1 blur); an odd last
/// row or column is dropped. Pixel `(r, c)` of the result sits at `(2r + 0.5, 2c + 0.5)` of the
/// input.
#[must_use]
pub fn downsample2(img: &ArrayView3<'_, f32>) -> Image {
    let blurred = gaussian_blur(img, 1.0);
    let (h, w, ch) = img.dim();
    let (h2, w2) = ((h / 2).max(1), (w / 2).max(1));
    Array3::from_shape_fn((h2, w2, ch), |(r, c, k)| {
        let r0 = (2 * r).min(h - 1);
        let r1 = (2 * r + 1).min(h - 1);
        let c0 = (2 * c).min(w - 1);
        let c1 = (2 * c + 1).min(w - 1);
        0.25 * (blurred[[r0, c0, k]]
            + blurred[[r0, c1, k]]
            + blurred[[r1, c0, k]]
            + blurred[[r1, c1, k]])
    })
}

/// A Gaussian image pyramid: level 0 is the input, each further level half the size.
#[derive(Debug, Clone, PartialEq)]
pub struct Pyramid {
    /// The levels, finest first.
    pub levels: Vec<Image>,
}

impl Pyramid {
    /// Builds `levels` levels (at least 1; fewer when the image gets smaller than 8 pixels).
    #[must_use]
    pub fn new(img: &ArrayView3<'_, f32>, levels: usize) -> Self {
        let mut out = vec![img.to_owned()];
        while out.len() < levels.max(1) {
            let last = out.last().expect("pyramid has a level");
            if last.shape()[0] < 16 || last.shape()[1] < 16 {
                break;
            }
            let next = downsample2(&last.view());
            out.push(next);
        }
        Pyramid { levels: out }
    }

    /// The scale of level `l` relative to level 0 (`2^-l`).
    #[must_use]
    pub fn scale(level: usize) -> f64 {
        0.5f64.powi(level as i32)
    }

    /// Maps a level-0 pixel coordinate to level `l` (pixel centres at integers).
    #[must_use]
    pub fn to_level(coord: f64, level: usize) -> f64 {
        (coord + 0.5) * Self::scale(level) - 0.5
    }
}
