//! Applying a dense displacement field: `W(T, Φ)(x) = T(x + d(x))`, its scaled versions and its
//! inverse.
//!
//! A *field* is an `Array3<f32>` of shape `(height, width, 2)` holding `[dx, dy]` in texels per
//! texel (see [`ControlMesh::dense_field`](crate::ControlMesh::dense_field)). Sampling is
//! bilinear with coordinates clamped into the texture (the border texels are replicated), by
//! facecore's [`sample_clamped_f32`] (`f32` coordinates, no per-call shape checks).

use facecore::Par;
use facecore::image::{contiguous, sample_clamped_f32};
use ndarray::{Array2, Array3, ArrayView3};

use crate::error::{BlendError, Result};

pub(crate) fn check_field(field: &Array3<f32>, width: usize, height: usize) -> Result<()> {
    let (h, w, k) = field.dim();
    if k != 2 {
        return Err(BlendError::channels("displacement field", (w, h), 2, k));
    }
    if (w, h) != (width, height) {
        return Err(BlendError::size(
            "displacement field",
            (width, height),
            (w, h),
        ));
    }
    Ok(())
}

fn check_image_pair(a: &ArrayView3<'_, f32>, b: &ArrayView3<'_, f32>, what: &str) -> Result<()> {
    let (ha, wa, ca) = a.dim();
    let (hb, wb, cb) = b.dim();
    if (ha, wa) != (hb, wb) {
        return Err(BlendError::size(what, (wa, ha), (wb, hb)));
    }
    if ca != cb {
        return Err(BlendError::channels(what, (wa, ha), ca, cb));
    }
    if wa < 2 || ha < 2 {
        return Err(BlendError::param(
            "texture size",
            format!("{wa}×{ha}"),
            "a texture must be at least 2×2 texels",
        ));
    }
    Ok(())
}

/// Warps `src` by `scale · d`: `out(x) = src(x + scale·d(x))`, into a caller-owned buffer of
/// `src`'s shape, in bands of rows on rayon's pool with [`Par::Rayon`] (the same bits either
/// way).
///
/// # Errors
/// [`BlendError::Shape`] when the field or `out` does
/// not match `src`.
pub fn warp_into(
    src: &Array3<f32>,
    field: &Array3<f32>,
    scale: f32,
    out: &mut Array3<f32>,
    par: Par,
) -> Result<()> {
    let (h, w, ch) = src.dim();
    check_image_pair(&src.view(), &out.view(), "warp output")?;
    check_field(field, w, h)?;
    let src_s = contiguous(src);
    let fld = contiguous(field);
    let row = |r: usize, out_row: &mut [f32]| {
        let frow = &fld[r * w * 2..(r + 1) * w * 2];
        for c in 0..w {
            let x = c as f32 + scale * frow[2 * c];
            let y = r as f32 + scale * frow[2 * c + 1];
            sample_clamped_f32(&src_s, (w, h, ch), x, y, &mut out_row[c * ch..(c + 1) * ch]);
        }
    };
    let out_s = out.as_slice_mut().ok_or_else(|| {
        BlendError::param("out", "non-contiguous", "pass a standard-layout array")
    })?;
    facecore::par::for_rows(par, out_s, w * ch, row);
    Ok(())
}

/// Allocating twin of [`warp_into`].
///
/// # Errors
/// As [`warp_into`].
pub fn warp(src: &Array3<f32>, field: &Array3<f32>, scale: f32, par: Par) -> Result<Array3<f32>> {
    let mut out = Array3::zeros(src.dim());
    warp_into(src, field, scale, &mut out, par)?;
    Ok(out)
}

/// The inverse field `e` of `d` by fixed-point iteration: `e(x) = −d(x + e(x))`, so that
/// `x ↦ x + e(x)` undoes `x ↦ x + d(x)`. Converges while `|∇d| < 1` (a smooth warp);
/// `iterations` of 6–10 bring the error under 1% of `|d|` for `|∇d| ≤ 0.5`. Each iteration
/// runs in bands of rows with [`Par::Rayon`], with the same bits as [`Par::Seq`].
///
/// # Errors
/// [`BlendError::Shape`] when `field` has not 2 channels.
pub fn inverse_field(field: &Array3<f32>, iterations: usize, par: Par) -> Result<Array3<f32>> {
    let (h, w, _) = field.dim();
    check_field(field, w, h)?;
    let fld = contiguous(field);
    let mut e: Array3<f32> = field.mapv(|v| -v);
    let mut next = e.clone();
    for _ in 0..iterations {
        {
            let cur = e.as_slice().expect("owned arrays are contiguous");
            let row = |r: usize, out_row: &mut [f32]| {
                let erow = &cur[r * w * 2..(r + 1) * w * 2];
                let mut s = [0.0f32; 2];
                for c in 0..w {
                    let x = c as f32 + erow[2 * c];
                    let y = r as f32 + erow[2 * c + 1];
                    sample_clamped_f32(&fld, (w, h, 2), x, y, &mut s);
                    out_row[2 * c] = -s[0];
                    out_row[2 * c + 1] = -s[1];
                }
            };
            let next_s = next.as_slice_mut().expect("owned arrays are contiguous");
            facecore::par::for_rows(par, next_s, w * 2, row);
        }
        std::mem::swap(&mut e, &mut next);
    }
    Ok(e)
}

/// Root-mean-square of `target(x) − source(x + scale·d(x))` over the texels where `mask` is true
/// and all channels (the warp with `par`, as [`warp`]). `NaN` for an empty mask.
///
/// # Errors
/// Size or channel mismatches between the inputs.
pub fn residual_rms(
    target: &Array3<f32>,
    source: &Array3<f32>,
    field: &Array3<f32>,
    scale: f32,
    mask: &Array2<bool>,
    par: Par,
) -> Result<f64> {
    let (h, w, ch) = target.dim();
    check_image_pair(&target.view(), &source.view(), "residual source")?;
    check_field(field, w, h)?;
    if mask.dim() != (h, w) {
        return Err(BlendError::size(
            "mask",
            (w, h),
            (mask.dim().1, mask.dim().0),
        ));
    }
    let warped = warp(source, field, scale, par)?;
    let mut se = 0.0f64;
    let mut n = 0usize;
    for ((r, c, k), &t) in target.indexed_iter() {
        if mask[[r, c]] {
            let d = f64::from(t) - f64::from(warped[[r, c, k]]);
            se += d * d;
            n += 1;
        }
    }
    let _ = ch;
    Ok(if n == 0 {
        f64::NAN
    } else {
        (se / n as f64).sqrt()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn ramp(h: usize, w: usize) -> Array3<f32> {
        Array3::from_shape_fn((h, w, 3), |(r, c, k)| {
            (0.01 * c as f32 + 0.02 * r as f32 + 0.1 * k as f32).min(1.0)
        })
    }

    #[test]
    fn zero_field_is_identity() {
        let img = ramp(12, 15);
        let field = Array3::zeros((12, 15, 2));
        let out = warp(&img, &field, 1.0, Par::Rayon).expect("shapes match");
        for (a, b) in img.iter().zip(out.iter()) {
            assert_relative_eq!(a, b, epsilon = 1e-7);
        }
    }

    #[test]
    fn constant_shift_samples_a_linear_ramp_exactly() {
        let img = ramp(20, 20);
        let field = Array3::from_shape_fn((20, 20, 2), |(_, _, k)| if k == 0 { 1.5 } else { -0.5 });
        let out = warp(&img, &field, 1.0, Par::Rayon).expect("shapes match");
        for r in 2..18 {
            for c in 2..17 {
                let expect = 0.01 * (c as f32 + 1.5) + 0.02 * (r as f32 - 0.5);
                assert_relative_eq!(out[[r, c, 0]], expect, epsilon = 1e-5);
            }
        }
    }

    #[test]
    fn inverse_field_undoes_a_smooth_field() {
        let (h, w) = (40, 40);
        let field = Array3::from_shape_fn((h, w, 2), |(r, c, k)| {
            let (x, y) = (c as f32 / w as f32, r as f32 / h as f32);
            if k == 0 {
                2.0 * (6.0 * y).sin()
            } else {
                1.5 * (5.0 * x).cos()
            }
        });
        let inv = inverse_field(&field, 10, Par::Rayon).expect("2 channels");
        // x + e(x) + d(x + e(x)) = x.
        let fld = field.as_slice().expect("contiguous");
        let mut s = [0.0f32; 2];
        for r in 5..35 {
            for c in 5..35 {
                let x = c as f32 + inv[[r, c, 0]];
                let y = r as f32 + inv[[r, c, 1]];
                sample_clamped_f32(fld, (w, h, 2), x, y, &mut s);
                assert!((inv[[r, c, 0]] + s[0]).abs() < 1e-3);
                assert!((inv[[r, c, 1]] + s[1]).abs() < 1e-3);
            }
        }
    }

    #[test]
    fn mismatched_sizes_are_typed_errors() {
        let img = ramp(10, 10);
        let field = Array3::zeros((10, 11, 2));
        assert!(matches!(
            warp(&img, &field, 1.0, Par::Rayon),
            Err(BlendError::Shape(_))
        ));
    }
}
