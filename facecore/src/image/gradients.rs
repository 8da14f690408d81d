//! Image gradients by central differences.

use ndarray::{Array3, ArrayView3};

use super::Image;

/// Image gradients by central differences (one-sided at the border), per channel:
/// returns `(∂I/∂x, ∂I/∂y)`.
#[must_use]
pub fn gradients(img: &ArrayView3<'_, f32>) -> (Image, Image) {
    let (h, w, ch) = img.dim();
    let mut gx = Array3::<f32>::zeros((h, w, ch));
    let mut gy = Array3::<f32>::zeros((h, w, ch));
    gradients_into(img, &mut gx, &mut gy);
    (gx, gy)
}

/// [`gradients`] into caller-owned buffers of the image's shape.
///
/// # Panics
/// When the buffers' shapes differ from the image's.
pub fn gradients_into(img: &ArrayView3<'_, f32>, gx: &mut Image, gy: &mut Image) {
    let (h, w, ch) = img.dim();
    assert_eq!(gx.dim(), (h, w, ch), "gradient buffer shape");
    assert_eq!(gy.dim(), (h, w, ch), "gradient buffer shape");
    for r in 0..h {
        let (ru, rd, sy) = match (r, h) {
            (_, 1) => (0, 0, 0.0),
            (0, _) => (0, 1, 1.0),
            (r, h) if r == h - 1 => (r - 1, r, 1.0),
            (r, _) => (r - 1, r + 1, 0.5),
        };
        for c in 0..w {
            let (cl, cr, sx) = match (c, w) {
                (_, 1) => (0, 0, 0.0),
                (0, _) => (0, 1, 1.0),
                (c, w) if c == w - 1 => (c - 1, c, 1.0),
                (c, _) => (c - 1, c + 1, 0.5),
            };
            for k in 0..ch {
                gx[[r, c, k]] = (img[[r, cr, k]] - img[[r, cl, k]]) * sx;
                gy[[r, c, k]] = (img[[rd, c, k]] - img[[ru, c, k]]) * sy;
            }
        }
    }
}
