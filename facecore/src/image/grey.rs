//! Conversion to one grey channel.

use ndarray::{Array3, ArrayView3};

use super::{Image, Plane, contiguous};
use crate::Par;
use crate::par::for_rows;

/// Rec. 601 luma weights of a 3-channel image.
pub const LUMA: [f32; 3] = [0.299, 0.587, 0.114];

/// Converts to one grey channel (Rec. 601 weights [`LUMA`] for 3 channels; the channel mean
/// otherwise): the allocating twin of [`grey_into`], the same values.
#[must_use]
pub fn to_grey(img: &ArrayView3<'_, f32>) -> Image {
    let (h, w, ch) = img.dim();
    if ch == 1 {
        return img.to_owned();
    }
    let mut p = Plane::default();
    grey_into(img, &mut p, Par::Rayon);
    Array3::from_shape_vec((h, w, 1), p.into_vec())
        .unwrap_or_else(|_| unreachable!("grey_into fills width · height texels"))
}

/// The grey plane of an image into `out` (resized to the image's size, its buffer reused):
/// Rec. 601 weights [`LUMA`] for 3 channels, a copy for 1, the channel mean otherwise. Rows in
/// parallel when `par` allows; the same values either way.
pub fn grey_into(img: &ArrayView3<'_, f32>, out: &mut Plane, par: Par) {
    let (h, w, ch) = img.dim();
    out.resize(w, h);
    let src = contiguous(img);
    if ch == 1 {
        out.as_mut_slice().copy_from_slice(&src);
        return;
    }
    for_rows(par, out.as_mut_slice(), w, |r, row| {
        let px = src[r * w * ch..(r + 1) * w * ch].chunks_exact(ch);
        if ch == 3 {
            for (o, p) in row.iter_mut().zip(px) {
                *o = LUMA[0] * p[0] + LUMA[1] * p[1] + LUMA[2] * p[2];
            }
        } else {
            for (o, p) in row.iter_mut().zip(px) {
                *o = p.iter().copied().sum::<f32>() / ch as f32;
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_is_the_luma_sum_or_the_mean_whatever_the_parallelism() {
        for ch in [1, 3, 4] {
            let img = Array3::from_shape_fn((19, 11, ch), |(r, c, k)| {
                ((r * 7 + c * 13 + k * 5) % 17) as f32 / 16.0
            });
            let (mut a, mut b) = (Plane::default(), Plane::default());
            grey_into(&img.view(), &mut a, Par::Rayon);
            grey_into(&img.view(), &mut b, Par::Seq);
            assert_eq!(a, b);
            for r in 0..19 {
                for c in 0..11 {
                    let p: Vec<f32> = (0..ch).map(|k| img[[r, c, k]]).collect();
                    let want = match ch {
                        1 => p[0],
                        3 => 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2],
                        _ => p.iter().sum::<f32>() / ch as f32,
                    };
                    assert!((a.get(r, c).unwrap_or(f32::NAN) - want).abs() < 1e-6);
                }
            }
        }
    }
}
