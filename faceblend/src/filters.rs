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
    let k = gaussian_kernel(sigma);
    if k.len() == 1 || h == 0 || w == 0 {
        return src.clone();
    }
    let r = (k.len() / 2) as isize;
    let data: Vec<f32> = src.iter().copied().collect();
    // Horizontal pass.
    let mut tmp = vec![0.0f32; h * w];
    let hpass = |y: usize, out: &mut [f32]| {
        let row = &data[y * w..(y + 1) * w];
        for x in 0..w {
            let mut acc = 0.0f32;
            for (i, &kv) in k.iter().enumerate() {
                let xx = (x as isize + i as isize - r).clamp(0, w as isize - 1) as usize;
                acc += kv * row[xx];
            }
            out[x] = acc;
        }
    };
    crate::warp::for_rows(&mut tmp, w, hpass);
    // Vertical pass: row by row, accumulating whole rows (cache friendly).
    let mut out = vec![0.0f32; h * w];
    let vpass = |y: usize, out_row: &mut [f32]| {
        for (i, &kv) in k.iter().enumerate() {
            let yy = (y as isize + i as isize - r).clamp(0, h as isize - 1) as usize;
            let src_row = &tmp[yy * w..(yy + 1) * w];
            for (o, &s) in out_row.iter_mut().zip(src_row) {
                *o += kv * s;
            }
        }
    };
    crate::warp::for_rows(&mut out, w, vpass);
    Array2::from_shape_vec((h, w), out).expect("the buffer has h·w values")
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
    fn high_pass_of_a_constant_is_zero() {
        let src = Array2::from_elem((10, 12), 0.4f32);
        assert!(high_pass(&src, 3.0).iter().all(|v| v.abs() < 1e-6));
    }
}
