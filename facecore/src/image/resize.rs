//! Bilinear resizing with aligned pixel centres.

use ndarray::{Array3, ArrayView3};

use super::{Image, Pixels};
use crate::Par;
use crate::error::{CoreError, Result};
use crate::par::for_rows;

/// [`resize_into`] with rows in parallel (the same values as serially).
///
/// # Errors
/// As [`resize_into`].
pub fn resize_bilinear_into(src: &ArrayView3<'_, f32>, dst: &mut Image) -> Result<()> {
    resize_into(src, dst, Par::Rayon)
}

/// Bilinear resize of `src` into `dst`, whose shape gives the output size (caller-owned
/// buffer, in standard layout; nothing is allocated when `src` is in standard layout too).
///
/// Pixel centres are aligned, not corners: output pixel `(r, c)` of a `W'×H'` output samples
/// the input at `x = (c + ½)·W/W' − ½`, `y = (r + ½)·H/H' − ½` (pixel centres at integers,
/// see the module docs), clamped into the image, with [`super::sample_bilinear_clamped`]. So the
/// identity size returns the input exactly, a linear ramp stays the same linear ramp (away
/// from the clamped border when enlarging) and a constant stays constant. Downscaling by more
/// than 2 reads only two input pixels per axis and aliases: blur first where that matters.
///
/// # Errors
/// [`CoreError::InvalidParameter`] (`resize`) when `src` or `dst` has no pixels or their
/// channel counts differ, or `dst` is not in standard layout. Rows in parallel when `par`
/// allows; the same values either way.
pub fn resize_into(src: &ArrayView3<'_, f32>, dst: &mut Image, par: Par) -> Result<()> {
    let (sh, sw, ch) = src.dim();
    let (dh, dw, dch) = dst.dim();
    let bad = |message: String| {
        Err(CoreError::InvalidParameter {
            name: "resize",
            message,
        })
    };
    if sh == 0 || sw == 0 || ch == 0 || dh == 0 || dw == 0 {
        return bad(format!(
            "{sw}×{sh}×{ch} to {dw}×{dh}: both images need pixels and channels"
        ));
    }
    if dch != ch {
        return bad(format!(
            "the output has {dch} channels, the input {ch}: give the output the input's"
        ));
    }
    let (sx, sy) = (sw as f64 / dw as f64, sh as f64 / dh as f64);
    let pixels = Pixels::new(src);
    let Some(out) = dst.as_slice_mut() else {
        return bad("the output is not in standard layout: pass an owned array".into());
    };
    for_rows(par, out, dw * ch, |r, row| {
        let y = (r as f64 + 0.5) * sy - 0.5;
        for (c, px) in row.chunks_exact_mut(ch).enumerate() {
            let x = (c as f64 + 0.5) * sx - 0.5;
            pixels.sample_clamped_into(x, y, px);
        }
    });
    Ok(())
}

/// Bilinear resize to `width × height` (allocating twin of [`resize_bilinear_into`]).
///
/// # Errors
/// As [`resize_bilinear_into`]; [`CoreError::InvalidParameter`] when the output size
/// overflows memory addressing.
pub fn resize_bilinear(src: &ArrayView3<'_, f32>, width: usize, height: usize) -> Result<Image> {
    let ch = src.shape()[2];
    if width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(ch))
        .is_none()
    {
        return Err(CoreError::InvalidParameter {
            name: "resize",
            message: format!("{width}×{height}×{ch} is too large"),
        });
    }
    let mut out = Array3::<f32>::zeros((height, width, ch));
    resize_bilinear_into(src, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod resize_tests {
    use super::*;

    /// `a + b·x + d·y` at pixel coordinates `(x, y)`, per channel offset.
    fn ramp(x: f64, y: f64, k: usize) -> f32 {
        (0.1 + 0.013 * x + 0.007 * y + 0.2 * k as f64) as f32
    }

    fn ramp_image(w: usize, h: usize) -> Image {
        Array3::from_shape_fn((h, w, 3), |(r, c, k)| ramp(c as f64, r as f64, k))
    }

    /// The input coordinate of output index `i` (centres aligned), clamped into `[0, n − 1]`.
    fn source_coord(i: usize, n_in: usize, n_out: usize) -> f64 {
        ((i as f64 + 0.5) * n_in as f64 / n_out as f64 - 0.5).clamp(0.0, (n_in - 1) as f64)
    }

    #[test]
    fn a_linear_ramp_resizes_to_the_same_linear_ramp() {
        // Shrinking (40×30 → 16×12, ratio 2.5) and enlarging (10×8 → 25×21, a border clamped).
        for (sw, sh, dw, dh) in [(40, 30, 16, 12), (10, 8, 25, 21), (7, 5, 3, 9)] {
            let out = resize_bilinear(&ramp_image(sw, sh).view(), dw, dh).expect("resize");
            assert_eq!(out.dim(), (dh, dw, 3));
            for ((r, c, k), &v) in out.indexed_iter() {
                let expect = ramp(source_coord(c, sw, dw), source_coord(r, sh, dh), k);
                assert!(
                    (v - expect).abs() < 1e-5,
                    "{sw}×{sh}→{dw}×{dh} at ({r}, {c}, {k}): {v} against {expect}"
                );
            }
        }
    }

    #[test]
    fn a_constant_stays_constant_and_the_identity_size_is_the_identity() {
        let flat = Array3::from_elem((13, 17, 2), 0.37f32);
        for (w, h) in [(1, 1), (5, 40), (34, 26), (17, 13)] {
            let out = resize_bilinear(&flat.view(), w, h).expect("resize");
            assert!(out.iter().all(|&v| (v - 0.37).abs() < 1e-6), "{w}×{h}");
        }
        let img = Array3::from_shape_fn((9, 11, 5), |(r, c, k)| {
            ((r * 31 + c * 17 + k * 7) % 23) as f32 / 23.0
        });
        let mut out = Array3::<f32>::zeros((9, 11, 5));
        resize_bilinear_into(&img.view(), &mut out).expect("resize");
        let mut seq = Array3::<f32>::zeros((9, 11, 5));
        resize_into(&img.view(), &mut seq, Par::Seq).expect("resize");
        assert_eq!(out, seq, "the same values whatever the parallelism");
        // Every sample falls on a pixel centre; the last row and column are reached as the
        // far end of their interpolation interval, `a + (b − a)·1`, exact to an ulp.
        for (o, i) in out.iter().zip(img.iter()) {
            assert!(
                (o - i).abs() <= 1e-6,
                "identity size, 5 channels: {o} against {i}"
            );
        }
    }

    #[test]
    fn empty_images_and_channel_mismatches_are_refused() {
        let img = ramp_image(4, 4);
        let mut grey = Array3::<f32>::zeros((2, 2, 1));
        assert!(matches!(
            resize_bilinear_into(&img.view(), &mut grey),
            Err(CoreError::InvalidParameter { name: "resize", .. })
        ));
        assert!(resize_bilinear(&img.view(), 0, 3).is_err());
        assert!(resize_bilinear(&Array3::<f32>::zeros((0, 4, 3)).view(), 2, 2).is_err());
        assert!(resize_bilinear(&img.view(), usize::MAX, 2).is_err());
    }
}
