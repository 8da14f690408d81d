//! The registration's input planes: the grey plane with its mean removed, the Gaussian pyramid
//! and the halved masks. The kernels are facecore's ([`facecore::image::grey_into`],
//! [`facecore::image::PlanePyramid::gaussian`], [`facecore::image::value_gradients_into`]);
//! what is here is the registration's own use of them.

use facecore::image::{Plane, PlanePyramid, grey_into};
use facecore::par::for_rows;
use facecore::{Image, Par};

/// Grey version of an image, with its mean over the valid texels removed and its values then
/// multiplied by `gain(std)` when `normalise`; returns the plane and its standard deviation
/// over the valid texels (before the gain).
///
/// The sums run per row in parallel with `par`, then over the rows in order, so they do not
/// depend on the thread count; the shift and gain are one pass, `(v − mean) · gain`.
pub(crate) fn prepare_grey(
    img: &Image,
    mask: &[bool],
    normalise: bool,
    gain: impl Fn(f64) -> f32 + Sync,
    par: Par,
) -> (Plane, f64) {
    let mut g = Plane::default();
    grey_into(&img.view(), &mut g, par);
    debug_assert_eq!(g.as_slice().len(), mask.len());
    let (w, h) = g.size();
    // Per row: Σ v, Σ v², the count of valid texels.
    let mut rows = vec![[0.0f64; 3]; h];
    let values = g.as_slice();
    for_rows(par, &mut rows, 1, |r, out| {
        let (vs, ms) = (&values[r * w..(r + 1) * w], &mask[r * w..(r + 1) * w]);
        let (mut s, mut s2, mut n) = (0.0f64, 0.0f64, 0usize);
        for (&v, &m) in vs.iter().zip(ms) {
            if m {
                s += f64::from(v);
                s2 += f64::from(v) * f64::from(v);
                n += 1;
            }
        }
        out[0] = [s, s2, n as f64];
    });
    let [s, s2, n] = rows
        .iter()
        .fold([0.0f64; 3], |a, r| [a[0] + r[0], a[1] + r[1], a[2] + r[2]]);
    let mean = if n > 0.0 { s / n } else { 0.0 };
    let std = if n > 0.0 {
        (s2 / n - mean * mean).max(0.0).sqrt()
    } else {
        0.0
    };
    if normalise {
        let (m, k) = (mean as f32, gain(std));
        for_rows(par, g.as_mut_slice(), w, |_, row| {
            row.iter_mut().for_each(|v| *v = (*v - m) * k);
        });
    }
    (g, std)
}

/// The Gaussian pyramid of a plane, finest first (level 0 is `plane` itself): facecore's
/// fused blur-and-halve of σ = 1, no level halved once a side is under 16 texels.
pub(crate) fn grey_pyramid(plane: Plane, levels: usize, par: Par) -> Vec<Plane> {
    PlanePyramid::gaussian(plane, levels, par).levels
}

/// Halves a `h × w` mask to `h2 × w2`: a coarse texel is valid when all of its (up to) 2 × 2
/// fine texels are.
pub(crate) fn downsample_mask(
    mask: &[bool],
    w: usize,
    h: usize,
    w2: usize,
    h2: usize,
) -> Vec<bool> {
    debug_assert_eq!(mask.len(), w * h);
    let mut out = vec![false; w2 * h2];
    for (r, row) in out.chunks_exact_mut(w2).enumerate() {
        let (r0, r1) = ((2 * r).min(h - 1), (2 * r + 1).min(h - 1));
        let (m0, m1) = (&mask[r0 * w..(r0 + 1) * w], &mask[r1 * w..(r1 + 1) * w]);
        for (c, v) in row.iter_mut().enumerate() {
            let (c0, c1) = ((2 * c).min(w - 1), (2 * c + 1).min(w - 1));
            *v = m0[c0] && m0[c1] && m1[c0] && m1[c1];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halved_mask_needs_all_four_texels() {
        let mask = vec![true, true, true, false, true, true, true, true];
        // 2 rows × 4 columns -> 1 × 2.
        assert_eq!(downsample_mask(&mask, 4, 2, 2, 1), vec![true, false]);
    }
}
