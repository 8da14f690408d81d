//! Small image filters on single planes, for speed maps: facecore's Gaussian blur of planes
//! ([`facecore::image::gaussian_blur_plane_into`]: the exact kernel below σ = 5, a box cascade
//! within 0.01 of it above — speed maps are blurred with σ ≈ 15 texels) on `ndarray` planes,
//! and a high-pass.

use facecore::Par;
use facecore::image::{Plane, gaussian_blur_plane_into};
use ndarray::Array2;

/// Separable Gaussian blur of a plane with replicated borders (σ ≤ 0 returns a copy), in bands
/// of rows with [`Par::Rayon`] (the same values as with [`Par::Seq`]).
#[must_use]
pub fn blur_plane(src: &Array2<f32>, sigma: f64, par: Par) -> Array2<f32> {
    let (h, w) = src.dim();
    let (mut tmp, mut out) = (Plane::default(), Plane::default());
    gaussian_blur_plane_into(
        &Plane::from_array(&src.view()),
        sigma,
        &mut tmp,
        &mut out,
        par,
    );
    Array2::from_shape_vec((h, w), out.into_vec())
        .unwrap_or_else(|_| unreachable!("the blur fills h · w texels"))
}

/// High-pass of a plane: `src − blur(src, σ)` (the blur with `par`, as [`blur_plane`]).
#[must_use]
pub fn high_pass(src: &Array2<f32>, sigma: f64, par: Par) -> Array2<f32> {
    let low = blur_plane(src, sigma, par);
    src - &low
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use facecore::image::BOX_CASCADE_MIN_SIGMA;

    #[test]
    fn an_impulse_spreads_into_a_normalised_symmetric_bump_at_its_place() {
        // The impulse is further from every side than either blur reaches, so the mass stays.
        // Rows and columns must not be swapped on the way to facecore's planes and back: the
        // bump of an impulse off the centre of a non-square plane stays where the impulse was.
        let (h, w, at) = (41, 57, (20, 25));
        let mut src = Array2::zeros((h, w));
        src[at] = 1.0;
        for sigma in [2.0, BOX_CASCADE_MIN_SIGMA] {
            let b = blur_plane(&src, sigma, Par::Rayon);
            assert_relative_eq!(b.sum(), 1.0, epsilon = 1e-4);
            let peak = b
                .indexed_iter()
                .max_by(|x, y| x.1.total_cmp(y.1))
                .map(|(i, _)| i);
            assert_eq!(peak, Some(at), "σ {sigma}");
            for d in 1..6 {
                assert_relative_eq!(b[[at.0 + d, at.1]], b[[at.0 - d, at.1]], epsilon = 1e-6);
                assert_relative_eq!(b[[at.0, at.1 + d]], b[[at.0, at.1 - d]], epsilon = 1e-6);
            }
        }
    }

    #[test]
    fn high_pass_of_a_constant_is_zero() {
        let src = Array2::from_elem((10, 12), 0.4f32);
        assert!(
            high_pass(&src, 3.0, Par::Rayon)
                .iter()
                .all(|v| v.abs() < 1e-6)
        );
        assert!(
            high_pass(&src, 15.0, Par::Seq)
                .iter()
                .all(|v| v.abs() < 1e-6)
        );
    }
}
