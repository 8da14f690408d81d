//! Small image filters on single planes: a fast separable Gaussian blur and a high-pass.
//!
//! `facecore::image::gaussian_blur` indexes an `Array3` per tap; speed maps are blurred with
//! σ ≈ 15 texels at 1024² (91 taps), so this crate carries a slice-based twin with the same
//! kernel (`facecore::image::gaussian_kernel`) and the same replicated borders, parallel over
//! rows with `rayon`.

use facecore::image::gaussian_kernel;
use ndarray::Array2;

/// Separable Gaussian blur of a plane with replicated borders (σ ≤ 0 returns a copy).
#[must_use]
pub fn blur_plane(src: &Array2<f32>, sigma: f64) -> Array2<f32> {
    let (h, w) = src.dim();
    let data: Vec<f32> = match src.as_slice() {
        Some(s) => s.to_vec(),
        None => src.iter().copied().collect(),
    };
    let out = blur_slice(&data, w, h, sigma);
    Array2::from_shape_vec((h, w), out).expect("the buffer has h·w values")
}

/// [`blur_plane`] of a row-major `h × w` plane held in a slice (`src.len() == w · h`).
pub(crate) fn blur_slice(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    debug_assert_eq!(src.len(), w * h);
    let k = gaussian_kernel(sigma);
    if k.len() == 1 || h == 0 || w == 0 {
        return src.to_vec();
    }
    let r = k.len() / 2;
    // Horizontal pass. The taps are summed in kernel order at every texel (so the interior
    // loop without clamping gives the same values as the clamped one at the borders).
    let mut tmp = vec![0.0f32; h * w];
    let hpass = |y: usize, out: &mut [f32]| {
        let row = &src[y * w..(y + 1) * w];
        let clamped = |x: usize| -> f32 {
            let mut acc = 0.0f32;
            for (i, &kv) in k.iter().enumerate() {
                let xx = (x + i).saturating_sub(r).min(w - 1);
                acc += kv * row[xx];
            }
            acc
        };
        if w <= 2 * r {
            for (x, o) in out.iter_mut().enumerate() {
                *o = clamped(x);
            }
            return;
        }
        for x in (0..r).chain(w - r..w) {
            out[x] = clamped(x);
        }
        for (o, win) in out[r..w - r].iter_mut().zip(row.windows(k.len())) {
            let mut acc = 0.0f32;
            for (&kv, &v) in k.iter().zip(win) {
                acc += kv * v;
            }
            *o = acc;
        }
    };
    crate::warp::for_rows(&mut tmp, w, hpass);
    // Vertical pass: row by row, accumulating whole rows (cache friendly).
    let mut out = vec![0.0f32; h * w];
    let vpass = |y: usize, out_row: &mut [f32]| {
        for (i, &kv) in k.iter().enumerate() {
            let yy = (y + i).saturating_sub(r).min(h - 1);
            let src_row = &tmp[yy * w..(yy + 1) * w];
            for (o, &s) in out_row.iter_mut().zip(src_row) {
                *o += kv * s;
            }
        }
    };
    crate::warp::for_rows(&mut out, w, vpass);
    out
}

/// High-pass of a plane: `src − blur(src, σ)`.
#[must_use]
pub fn high_pass(src: &Array2<f32>, sigma: f64) -> Array2<f32> {
    let low = blur_plane(src, sigma);
    src - &low
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use facecore::image::gaussian_blur;
    use ndarray::Array3;

    #[test]
    fn matches_facecore_blur() {
        let src = Array2::from_shape_fn((23, 31), |(r, c)| ((r * 7 + c * 13) % 11) as f32 / 10.0);
        let ours = blur_plane(&src, 2.5);
        let img = Array3::from_shape_fn((23, 31, 1), |(r, c, _)| src[[r, c]]);
        let theirs = gaussian_blur(&img.view(), 2.5);
        for ((r, c), &v) in ours.indexed_iter() {
            assert_relative_eq!(v, theirs[[r, c, 0]], epsilon = 1e-5);
        }
    }

    #[test]
    fn narrow_planes_match_facecore_blur() {
        // Planes narrower and shorter than the kernel: every texel is a border texel.
        for (h, w) in [(1, 1), (3, 5), (7, 2), (9, 13)] {
            let src = Array2::from_shape_fn((h, w), |(r, c)| ((r * 5 + c * 3) % 7) as f32 / 6.0);
            let ours = blur_plane(&src, 2.0);
            let img = Array3::from_shape_fn((h, w, 1), |(r, c, _)| src[[r, c]]);
            let theirs = gaussian_blur(&img.view(), 2.0);
            for ((r, c), &v) in ours.indexed_iter() {
                assert_relative_eq!(v, theirs[[r, c, 0]], epsilon = 1e-5);
            }
        }
    }

    #[test]
    fn high_pass_of_a_constant_is_zero() {
        let src = Array2::from_elem((10, 12), 0.4f32);
        assert!(high_pass(&src, 3.0).iter().all(|v| v.abs() < 1e-6));
    }
}
