//! Conversion to one grey channel.

use ndarray::{Array3, ArrayView3};

use super::Image;

/// Converts to one grey channel (Rec. 601 weights for 3 channels; the mean otherwise).
#[must_use]
pub fn to_grey(img: &ArrayView3<'_, f32>) -> Image {
    let (h, w, ch) = img.dim();
    if ch == 1 {
        return img.to_owned();
    }
    Array3::from_shape_fn((h, w, 1), |(r, c, _)| {
        if ch == 3 {
            0.299 * img[[r, c, 0]] + 0.587 * img[[r, c, 1]] + 0.114 * img[[r, c, 2]]
        } else {
            (0..ch).map(|k| img[[r, c, k]]).sum::<f32>() / ch as f32
        }
    })
}
