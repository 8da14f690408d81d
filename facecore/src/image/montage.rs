//! Images placed side by side or stacked, for diagnostics.

use super::Image;

/// Images placed side by side (`vertical == false`) or stacked (`true`) with `gap` black
/// pixels between them, as RGB; a smaller image is padded with black, a grey one repeated
/// into the three channels.
fn montage(images: &[&Image], gap: usize, vertical: bool) -> Image {
    let (along, across) = if vertical { (0, 1) } else { (1, 0) };
    let cross = images.iter().map(|i| i.shape()[across]).max().unwrap_or(1);
    let total = images.iter().map(|i| i.shape()[along]).sum::<usize>()
        + gap * images.len().saturating_sub(1);
    let shape = if vertical {
        (total.max(1), cross, 3)
    } else {
        (cross, total.max(1), 3)
    };
    let mut out = Image::zeros(shape);
    let mut at = 0;
    for img in images {
        let (h, w, ch) = img.dim();
        let (r0, c0) = if vertical { (at, 0) } else { (0, at) };
        for r in 0..h {
            for c in 0..w {
                for k in 0..3 {
                    out[[r0 + r, c0 + c, k]] = img[[r, c, k.min(ch.max(1) - 1)]];
                }
            }
        }
        at += img.shape()[along] + gap;
    }
    out
}

/// Images side by side (left to right) with a black gap of `gap` pixels, as RGB; shorter
/// images are padded with black below.
#[must_use]
pub fn side_by_side(images: &[&Image], gap: usize) -> Image {
    montage(images, gap, false)
}

/// Images stacked (top to bottom) with a black gap of `gap` pixels, as RGB; narrower images
/// are padded with black on the right.
#[must_use]
pub fn stacked(images: &[&Image], gap: usize) -> Image {
    montage(images, gap, true)
}

#[cfg(test)]
mod montage_tests {
    #![allow(clippy::float_cmp)] // the pixels are copied, not computed
    use super::*;

    #[test]
    fn images_are_placed_with_gaps_and_padding() {
        let a = Image::from_elem((2, 3, 3), 0.5);
        let b = Image::from_elem((1, 2, 1), 0.25);
        let row = side_by_side(&[&a, &b], 1);
        assert_eq!(row.dim(), (2, 3 + 1 + 2, 3));
        assert_eq!(row[[1, 2, 2]], 0.5);
        assert_eq!(row[[0, 3, 0]], 0.0, "the gap is black");
        assert_eq!(row[[0, 5, 2]], 0.25, "grey repeated into every channel");
        assert_eq!(row[[1, 5, 0]], 0.0, "the shorter image padded below");
        let col = stacked(&[&a, &b], 2);
        assert_eq!(col.dim(), (2 + 2 + 1, 3, 3));
        assert_eq!(col[[4, 1, 1]], 0.25);
        assert_eq!(
            col[[4, 2, 1]],
            0.0,
            "the narrower image padded on the right"
        );
        assert_eq!(col[[3, 0, 0]], 0.0);
        assert_eq!(side_by_side(&[], 4).dim(), (1, 1, 3));
    }
}
