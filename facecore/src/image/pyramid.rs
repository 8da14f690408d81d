//! Pyramids of planes ([`PlanePyramid`]) with the two halvings the stages use, each writing
//! into a caller's [`Plane`]:
//!
//! - [`halve_box_into`]: the mean of each 2 × 2 block, so that pixel `(r, c)` of the half
//!   sits at `(2r + ½, 2c + ½)` of the full image — exactly the geometry of
//!   [`crate::Camera::scaled`]`(0.5)` (tracking);
//! - [`halve_gaussian_into`]: a Gaussian blur of σ = [`PYRAMID_SIGMA`] before the 2 × 2 mean,
//!   fused into one filter (registration, and per channel [`downsample2`]).

use ndarray::ArrayView3;

use super::{Image, Plane, gaussian_kernel, grey_into, per_channel};
use crate::Par;
use crate::par::for_rows;

/// σ of the blur before each Gaussian halving.
pub const PYRAMID_SIGMA: f64 = 1.0;

/// A side under this many texels is not halved further by [`PlanePyramid::gaussian`].
pub const PYRAMID_MIN_SIDE: usize = 16;

/// Halves an image: [`halve_gaussian_into`] per channel (each output pixel the mean of a 2 × 2
/// block after a σ = [`PYRAMID_SIGMA`] blur; an odd last row or column is dropped, a side of 1
/// stays 1). Pixel `(r, c)` of the result sits at `(2r + ½, 2c + ½)` of the input. Allocates;
/// the kernel writes into a caller's planes.
#[must_use]
pub fn downsample2(img: &ArrayView3<'_, f32>, par: Par) -> Image {
    let mut tmp = Plane::default();
    let [out] = per_channel(img, |src, [dst]| {
        halve_gaussian_into(src, &mut tmp, dst, par)
    });
    out
}

/// The 2 × 2 box mean of `src` into `dst` (resized to `⌊w/2⌋ × ⌊h/2⌋`, at least 1 × 1; an odd
/// last row or column is dropped, a side of 1 is repeated). Pixel `(r, c)` of the result sits
/// at `(2r + ½, 2c + ½)` of `src`.
pub fn halve_box_into(src: &Plane, dst: &mut Plane, par: Par) {
    let (w, h) = src.size();
    let (w2, h2) = ((w / 2).max(1), (h / 2).max(1));
    dst.resize(w2, h2);
    if w == 0 || h == 0 {
        return;
    }
    let s = src.as_slice();
    if w >= 2 && h >= 2 {
        // The common case, without per-pixel clamping (vectorises).
        for_rows(par, dst.as_mut_slice(), w2, |r, out| {
            let a = &s[2 * r * w..][..2 * w2];
            let b = &s[(2 * r + 1) * w..][..2 * w2];
            for ((o, p), q) in out.iter_mut().zip(a.chunks_exact(2)).zip(b.chunks_exact(2)) {
                *o = 0.25 * (p[0] + p[1] + q[0] + q[1]);
            }
        });
        return;
    }
    for_rows(par, dst.as_mut_slice(), w2, |r, out| {
        let r0 = (2 * r).min(h - 1);
        let r1 = (2 * r + 1).min(h - 1);
        let (a, b) = (&s[r0 * w..], &s[r1 * w..]);
        for (c, o) in out.iter_mut().enumerate() {
            let c0 = (2 * c).min(w - 1);
            let c1 = (2 * c + 1).min(w - 1);
            *o = 0.25 * (a[c0] + a[c1] + b[c0] + b[c1]);
        }
    });
}

/// One Gaussian pyramid step of `src` into `dst` (resized to `⌊w/2⌋ × ⌊h/2⌋`, at least 1 × 1,
/// its buffer reused) with `tmp` as the intermediate (`⌊w/2⌋ × h`): the blur of
/// σ = [`PYRAMID_SIGMA`] (replicated borders) followed by the mean of each 2 × 2 block (an odd
/// last row or column dropped, a side of 1 repeated), fused. The blur is separable and the mean
/// is a pair sum along each axis, so the step is one 8-tap filter `k'ₜ = ½ (kₜ + kₜ₋₁)`
/// evaluated at every second texel of each axis, with the borders replicated as before: the
/// blur followed by the mean in exact arithmetic (within `1e-5` in `f32`) for a third of the
/// multiply-adds of blurring every texel, and no full-size intermediate. An empty plane gives
/// an empty one. Rows in parallel when `par` allows; the same values either way.
pub fn halve_gaussian_into(src: &Plane, tmp: &mut Plane, dst: &mut Plane, par: Par) {
    let (w, h) = src.size();
    if w == 0 || h == 0 {
        dst.resize(0, 0);
        return;
    }
    let (w2, h2) = ((w / 2).max(1), (h / 2).max(1));
    let k = gaussian_kernel(PYRAMID_SIGMA);
    let r = k.len() / 2;
    // k'ₜ for t = 0..=2r+1, at offsets t − r from the even texel of each pair.
    let kk: Vec<f32> = (0..=k.len())
        .map(|t| {
            let a = if t < k.len() { k[t] } else { 0.0 };
            let b = if t >= 1 { k[t - 1] } else { 0.0 };
            0.5 * (a + b)
        })
        .collect();
    let s = src.as_slice();
    // Horizontal: every source row, every second column.
    tmp.resize(w2, h);
    for_rows(par, tmp.as_mut_slice(), w2, |y, out| {
        let row = &s[y * w..(y + 1) * w];
        for (c, o) in out.iter_mut().enumerate() {
            let x0 = 2 * c;
            let mut acc = 0.0f32;
            if x0 >= r && x0 + kk.len() - r <= w {
                for (&kv, &v) in kk.iter().zip(&row[x0 - r..x0 - r + kk.len()]) {
                    acc += kv * v;
                }
            } else {
                for (t, &kv) in kk.iter().enumerate() {
                    let xx = (x0 + t).saturating_sub(r).min(w - 1);
                    acc += kv * row[xx];
                }
            }
            *o = acc;
        }
    });
    // Vertical: every second row, accumulating whole rows (cache friendly).
    dst.resize(w2, h2);
    let t = tmp.as_slice();
    for_rows(par, dst.as_mut_slice(), w2, |y, out_row| {
        out_row.fill(0.0);
        for (i, &kv) in kk.iter().enumerate() {
            let yy = (2 * y + i).saturating_sub(r).min(h - 1);
            let src_row = &t[yy * w2..(yy + 1) * w2];
            for (o, &s) in out_row.iter_mut().zip(src_row) {
                *o += kv * s;
            }
        }
    });
}

/// A pyramid of [`Plane`]s, finest first, kept between calls so that refilling it allocates
/// nothing once the sizes are reached.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlanePyramid {
    /// The levels, finest first.
    pub levels: Vec<Plane>,
    /// The intermediate of [`halve_gaussian_into`].
    tmp: Plane,
}

impl PlanePyramid {
    /// Refills the pyramid with `levels` levels (at least 1) of box halvings
    /// ([`halve_box_into`]) of the grey plane of `img` ([`grey_into`]): every level is built,
    /// down to 1 × 1 if need be.
    pub fn fill_box(&mut self, img: &ArrayView3<'_, f32>, levels: usize, par: Par) {
        self.levels.resize_with(levels.max(1), Plane::default);
        grey_into(img, &mut self.levels[0], par);
        for l in 1..self.levels.len() {
            let (lo, hi) = self.levels.split_at_mut(l);
            halve_box_into(&lo[l - 1], &mut hi[0], par);
        }
    }

    /// The Gaussian pyramid of `base` ([`halve_gaussian_into`]): up to `levels` levels (at
    /// least 1), fewer when a side gets under [`PYRAMID_MIN_SIDE`].
    #[must_use]
    pub fn gaussian(base: Plane, levels: usize, par: Par) -> Self {
        let mut p = PlanePyramid {
            levels: vec![base],
            tmp: Plane::default(),
        };
        while p.levels.len() < levels.max(1) {
            let last = &p.levels[p.levels.len() - 1];
            if last.height() < PYRAMID_MIN_SIDE || last.width() < PYRAMID_MIN_SIDE {
                break;
            }
            let mut next = Plane::default();
            halve_gaussian_into(last, &mut p.tmp, &mut next, par);
            p.levels.push(next);
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::gaussian_blur;
    use approx::assert_relative_eq;
    use ndarray::Array3;

    fn image(h: usize, w: usize, ch: usize) -> Image {
        Array3::from_shape_fn((h, w, ch), |(r, c, k)| {
            ((r * 7 + c * 13 + k * 5) % 17) as f32 / 16.0
        })
    }

    #[test]
    fn a_linear_ramp_stays_linear_at_the_scaled_camera_geometry() {
        // I(x, y) = x + 2y at level 0; level 1 pixel (r, c) sits at (2c + ½, 2r + ½).
        let img = Array3::from_shape_fn((16, 20, 1), |(r, c, _)| (c + 2 * r) as f32);
        let mut p = PlanePyramid::default();
        p.fill_box(&img.view(), 3, Par::Rayon);
        assert_eq!(p.levels[1].size(), (10, 8));
        assert_eq!(p.levels[2].size(), (5, 4));
        for r in 0..8 {
            for c in 0..10 {
                let want = (2.0 * c as f32 + 0.5) + 2.0 * (2.0 * r as f32 + 0.5);
                assert_relative_eq!(p.levels[1].row(r)[c], want, epsilon = 1e-4);
            }
        }
        assert_relative_eq!(
            p.levels[0].sample(3.5, 2.25).unwrap_or(f32::NAN),
            8.0,
            epsilon = 1e-5
        );
        assert!(p.levels[0].sample(-0.1, 0.0).is_none());
        assert!(p.levels[0].sample(19.0, 15.0).is_some());
        // Narrow planes repeat their one column.
        let mut q = PlanePyramid::default();
        q.fill_box(&Array3::from_elem((6, 1, 1), 0.5f32).view(), 3, Par::Seq);
        assert_eq!(q.levels[2].size(), (1, 1));
        assert_relative_eq!(q.levels[2].row(0)[0], 0.5);
    }

    #[test]
    fn the_fused_gaussian_halving_matches_blur_then_mean() {
        // The reference: the separable blur of σ = PYRAMID_SIGMA, then the mean of each 2 × 2
        // block (an odd last row or column dropped, a side of 1 repeated).
        for (h, w) in [(70, 53), (5, 1), (1, 6), (3, 3)] {
            let img = image(h, w, 1);
            let b = gaussian_blur(&img.view(), PYRAMID_SIGMA, Par::Seq);
            let (h2, w2) = ((h / 2).max(1), (w / 2).max(1));
            let half = downsample2(&img.view(), Par::Seq);
            assert_eq!(half.dim(), (h2, w2, 1));
            for r in 0..h2 {
                for c in 0..w2 {
                    let (r0, r1) = (2 * r, (2 * r + 1).min(h - 1));
                    let (c0, c1) = (2 * c, (2 * c + 1).min(w - 1));
                    let want =
                        0.25 * (b[[r0, c0, 0]] + b[[r0, c1, 0]] + b[[r1, c0, 0]] + b[[r1, c1, 0]]);
                    assert!(
                        (half[[r, c, 0]] - want).abs() < 1e-5,
                        "{h}×{w} at ({r}, {c})"
                    );
                }
            }
        }
        let mut grey = Plane::default();
        grey_into(&image(70, 53, 1).view(), &mut grey, Par::Seq);
        let ours = PlanePyramid::gaussian(grey.clone(), 3, Par::Rayon);
        let seq = PlanePyramid::gaussian(grey, 3, Par::Seq);
        assert_eq!(ours.levels, seq.levels);
        let sizes: Vec<_> = ours.levels.iter().map(Plane::size).collect();
        assert_eq!(sizes, [(53, 70), (26, 35), (13, 17)]);
    }

    #[test]
    fn a_gaussian_halving_of_a_linear_ramp_samples_it_at_the_block_centres() {
        let ramp = |x: f32, y: f32, k: usize| (x + 2.0 * y) * (k as f32 + 1.0) / 100.0;
        let img = Array3::from_shape_fn((40, 48, 2), |(r, c, k)| ramp(c as f32, r as f32, k));
        let half = downsample2(&img.view(), Par::Rayon);
        assert_eq!(half.dim(), (20, 24, 2));
        // Away from the replicated border (the kernel's radius of 3 texels) the symmetric blur
        // keeps the ramp, and the block mean is its value at the block's centre.
        for r in 2..18 {
            for c in 2..22 {
                for k in 0..2 {
                    let want = ramp(2.0 * c as f32 + 0.5, 2.0 * r as f32 + 0.5, k);
                    assert_relative_eq!(half[[r, c, k]], want, epsilon = 1e-5);
                }
            }
        }
    }
}
