//! The registration's input planes: grey conversion, the Gaussian pyramid, halved masks and
//! the per-level `[I, ∂I/∂x, ∂I/∂y]` of `T_last`, all on flat row-major slices.
//!
//! These are slice-based twins of `facecore::image::{to_grey, Pyramid::new, gradients}` with the
//! same arithmetic in the same order, hence the same values: facecore's versions index an
//! `Array3` per texel (or per tap), which was a third of a 1024² registration.

use facecore::Image;
use facecore::image::gaussian_kernel;

/// A row-major `h × w` plane of one channel.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Plane {
    pub w: usize,
    pub h: usize,
    pub data: Vec<f32>,
}

/// σ of the blur before each halving (facecore's pyramid).
const PYRAMID_SIGMA: f64 = 1.0;

/// Rec. 601 luma weights of `facecore::image::to_grey`.
const LUMA: [f32; 3] = [0.299, 0.587, 0.114];

/// The grey plane of an image as `facecore::image::to_grey` computes it (Rec. 601 for three
/// channels, the channel mean otherwise).
pub(crate) fn grey_plane(img: &Image) -> Plane {
    let (h, w, ch) = img.dim();
    let src = crate::warp::contiguous(img);
    if ch == 1 {
        return Plane {
            w,
            h,
            data: src.to_vec(),
        };
    }
    let mut data = vec![0.0f32; w * h];
    crate::warp::for_rows(&mut data, w, |r, row| {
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
    Plane { w, h, data }
}

/// Grey version of an image, with its mean over the valid texels removed when `normalise`;
/// returns the plane and its standard deviation over the valid texels.
pub(crate) fn prepare_grey(img: &Image, mask: &[bool], normalise: bool) -> (Plane, f64) {
    let mut g = grey_plane(img);
    debug_assert_eq!(g.data.len(), mask.len());
    let (mut s, mut s2, mut n) = (0.0f64, 0.0f64, 0usize);
    for (&v, &m) in g.data.iter().zip(mask) {
        if m {
            s += f64::from(v);
            s2 += f64::from(v) * f64::from(v);
            n += 1;
        }
    }
    let mean = if n > 0 { s / n as f64 } else { 0.0 };
    let std = if n > 0 {
        (s2 / n as f64 - mean * mean).max(0.0).sqrt()
    } else {
        0.0
    };
    if normalise {
        let m = mean as f32;
        g.data.iter_mut().for_each(|v| *v -= m);
    }
    (g, std)
}

/// The levels of a plane, finest first, as `facecore::image::Pyramid::new` builds them
/// (Gaussian blur of σ = 1, then the mean of each 2 × 2 block; no level is halved once a side
/// is under 16 texels), up to the rounding of the fused filter of [`halve`]. Level 0 is
/// `plane` itself.
pub(crate) fn grey_pyramid(plane: Plane, levels: usize) -> Vec<Plane> {
    let mut out = vec![plane];
    while out.len() < levels.max(1) {
        let last = &out[out.len() - 1];
        if last.h < 16 || last.w < 16 {
            break;
        }
        let next = halve(last);
        out.push(next);
    }
    out
}

/// One pyramid step: the blur of σ = [`PYRAMID_SIGMA`] (replicated borders) followed by the
/// mean of each 2 × 2 block, fused. The blur is separable and the mean is a pair sum along each
/// axis, so the step is one 8-tap filter `k'ₜ = ½ (kₜ + kₜ₋₁)` evaluated at every second texel
/// of each axis, with the borders replicated as before: the same sums in exact arithmetic for
/// a third of the multiply-adds of blurring every texel, and no full-size intermediate planes.
///
/// # Panics
/// When a side is under 2 texels (the pyramid stops at 16).
fn halve(p: &Plane) -> Plane {
    let (w, h) = (p.w, p.h);
    assert!(
        w >= 2 && h >= 2,
        "a pyramid level has at least 2 × 2 texels"
    );
    let (w2, h2) = (w / 2, h / 2);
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
    // Horizontal: every source row, every second column.
    let mut tmp = vec![0.0f32; w2 * h];
    let hpass = |y: usize, out: &mut [f32]| {
        let row = &p.data[y * w..(y + 1) * w];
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
    };
    crate::warp::for_rows(&mut tmp, w2, hpass);
    // Vertical: every second row, accumulating whole rows (cache friendly).
    let mut data = vec![0.0f32; w2 * h2];
    let vpass = |y: usize, out_row: &mut [f32]| {
        for (t, &kv) in kk.iter().enumerate() {
            let yy = (2 * y + t).saturating_sub(r).min(h - 1);
            let src_row = &tmp[yy * w2..(yy + 1) * w2];
            for (o, &s) in out_row.iter_mut().zip(src_row) {
                *o += kv * s;
            }
        }
    };
    crate::warp::for_rows(&mut data, w2, vpass);
    Plane { w: w2, h: h2, data }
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

/// `[I, ∂I/∂x, ∂I/∂y]` per texel, interleaved, with the central differences (one-sided at the
/// borders, zero across a side of one texel) of `facecore::image::gradients`.
pub(crate) fn with_gradients(p: &Plane) -> Vec<f32> {
    let (w, h) = (p.w, p.h);
    let mut out = vec![0.0f32; 3 * w * h];
    // (lower neighbour, upper neighbour, factor) of a coordinate, as facecore chooses them.
    let taps = |i: usize, n: usize| -> (usize, usize, f32) {
        match (i, n) {
            (_, 1) => (0, 0, 0.0),
            (0, _) => (0, 1, 1.0),
            (i, n) if i == n - 1 => (i - 1, i, 1.0),
            (i, _) => (i - 1, i + 1, 0.5),
        }
    };
    crate::warp::for_rows(&mut out, 3 * w, |r, row| {
        let (ru, rd, sy) = taps(r, h);
        let cur = &p.data[r * w..(r + 1) * w];
        let up = &p.data[ru * w..(ru + 1) * w];
        let down = &p.data[rd * w..(rd + 1) * w];
        for (c, t) in row.chunks_exact_mut(3).enumerate() {
            let (cl, cr, sx) = taps(c, w);
            t[0] = cur[c];
            t[1] = (cur[cr] - cur[cl]) * sx;
            t[2] = (down[c] - up[c]) * sy;
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use facecore::image::{Pyramid, gradients, to_grey};
    use ndarray::Array3;

    fn image(h: usize, w: usize, ch: usize) -> Image {
        Array3::from_shape_fn((h, w, ch), |(r, c, k)| {
            ((r * 7 + c * 13 + k * 5) % 17) as f32 / 16.0
        })
    }

    #[test]
    fn grey_matches_facecore() {
        for ch in [1, 3, 4] {
            let img = image(9, 11, ch);
            let ours = grey_plane(&img);
            let theirs = to_grey(&img.view());
            assert_eq!(ours.data, theirs.iter().copied().collect::<Vec<_>>());
        }
    }

    #[test]
    fn pyramid_matches_facecore_up_to_blur_rounding() {
        let img = image(70, 53, 1);
        let ours = grey_pyramid(grey_plane(&img), 3);
        let theirs = Pyramid::new(&img.view(), 3);
        assert_eq!(ours.len(), theirs.levels.len());
        for (a, b) in ours.iter().zip(&theirs.levels) {
            assert_eq!((a.h, a.w), (b.dim().0, b.dim().1));
            for (x, y) in a.data.iter().zip(b.iter()) {
                assert!((x - y).abs() < 1e-5, "{x} vs {y}");
            }
        }
    }

    #[test]
    fn gradients_match_facecore() {
        for (h, w) in [(1, 5), (6, 1), (8, 9)] {
            let img = image(h, w, 1);
            let ours = with_gradients(&grey_plane(&img));
            let (gx, gy) = gradients(&img.view());
            for (i, t) in ours.chunks_exact(3).enumerate() {
                // The same arithmetic, so the same bits.
                let bits = |a: &Image| a.as_slice().expect("contiguous")[i].to_bits();
                assert_eq!(t[0].to_bits(), bits(&img));
                assert_eq!(t[1].to_bits(), bits(&gx));
                assert_eq!(t[2].to_bits(), bits(&gy));
            }
        }
    }

    #[test]
    fn halved_mask_needs_all_four_texels() {
        let mask = vec![true, true, true, false, true, true, true, true];
        // 2 rows × 4 columns -> 1 × 2.
        assert_eq!(downsample_mask(&mask, 4, 2, 2, 1), vec![true, false]);
    }
}
