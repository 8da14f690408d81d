//! Small image filters on single planes, for speed maps: facecore's Gaussian blur of planes
//! ([`facecore::image::gaussian_blur_plane_into`]: the exact kernel below σ = 5, a box cascade
//! within 0.01 of it above — speed maps are blurred with σ ≈ 15 texels) on `ndarray` planes,
//! and a high-pass.

use facecore::image::{Plane, gaussian_blur_plane_into};
use ndarray::Array2;

use crate::warp::PAR;

/// Separable Gaussian blur of a plane with replicated borders (σ ≤ 0 returns a copy).
#[must_use]
pub fn blur_plane(src: &Array2<f32>, sigma: f64) -> Array2<f32> {
    let (h, w) = src.dim();
    let (mut tmp, mut out) = (Plane::default(), Plane::default());
    gaussian_blur_plane_into(
        &Plane::from_array(&src.view()),
        sigma,
        &mut tmp,
        &mut out,
        PAR,
    );
    Array2::from_shape_vec((h, w), out.into_vec())
        .unwrap_or_else(|_| unreachable!("the blur fills h · w texels"))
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
    fn matches_facecore_blur_within_the_box_cascade_tolerance() {
        let src = Array2::from_shape_fn((23, 31), |(r, c)| ((r * 7 + c * 13) % 11) as f32 / 10.0);
        let ours = blur_plane(&src, 2.5);
        let img = Array3::from_shape_fn((23, 31, 1), |(r, c, _)| src[[r, c]]);
        let theirs = gaussian_blur(&img.view(), 2.5);
        for ((r, c), &v) in ours.indexed_iter() {
            assert_relative_eq!(v, theirs[[r, c, 0]], epsilon = 1e-5);
        }
        let ours = blur_plane(&src, 15.0);
        let theirs = gaussian_blur(&img.view(), 15.0);
        for ((r, c), &v) in ours.indexed_iter() {
            assert!((v - theirs[[r, c, 0]]).abs() < facecore::image::BOX_CASCADE_TOLERANCE);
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
