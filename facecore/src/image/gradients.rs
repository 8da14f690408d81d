//! Image gradients by central differences.

use ndarray::ArrayView3;

use super::{Image, Plane, per_channel};
use crate::Par;
use crate::par::for_rows;

/// The central-difference taps of coordinate `i` of `n`: the lower and upper neighbour and
/// the factor (one-sided at the borders, zero across a side of one texel). The one rule of
/// every gradient here.
#[inline(always)]
pub(super) fn taps(i: usize, n: usize) -> (usize, usize, f32) {
    match (i, n) {
        (_, 1) => (0, 0, 0.0),
        (0, _) => (0, 1, 1.0),
        (i, n) if i == n - 1 => (i - 1, i, 1.0),
        (i, _) => (i - 1, i + 1, 0.5),
    }
}

/// Image gradients `(∂I/∂x, ∂I/∂y)`: [`plane_gradients_into`] per channel (allocating; the
/// kernel writes into a caller's planes).
#[must_use]
pub fn gradients(img: &ArrayView3<'_, f32>, par: Par) -> (Image, Image) {
    let [gx, gy] = per_channel(img, |src, [gx, gy]| plane_gradients_into(src, gx, gy, par));
    (gx, gy)
}

/// The gradients of a plane by central differences (one-sided at the border, zero across a
/// side of one texel) into `gx` and `gy`, resized to the plane's size. Rows in parallel when
/// `par` allows.
pub fn plane_gradients_into(p: &Plane, gx: &mut Plane, gy: &mut Plane, par: Par) {
    let (w, h) = p.size();
    gx.resize(w, h);
    gy.resize(w, h);
    let s = p.as_slice();
    for_rows(par, gx.as_mut_slice(), w, |r, row| {
        let cur = &s[r * w..(r + 1) * w];
        for (c, o) in row.iter_mut().enumerate() {
            let (cl, cr, sx) = taps(c, w);
            *o = (cur[cr] - cur[cl]) * sx;
        }
    });
    for_rows(par, gy.as_mut_slice(), w, |r, row| {
        let (ru, rd, sy) = taps(r, h);
        let (up, down) = (&s[ru * w..(ru + 1) * w], &s[rd * w..(rd + 1) * w]);
        for ((o, &u), &d) in row.iter_mut().zip(up).zip(down) {
            *o = (d - u) * sy;
        }
    });
}

/// `[I, ∂I/∂x, ∂I/∂y]` per texel of a plane, interleaved, into `out` (resized to `3·w·h`): the
/// values of [`plane_gradients_into`] laid out so that one bilinear cell of a 3-channel
/// [`super::Sampler`] reads a texel's value and gradient together (registration). Rows in
/// parallel when `par` allows.
pub fn value_gradients_into(p: &Plane, out: &mut Vec<f32>, par: Par) {
    let (w, h) = p.size();
    out.resize(3 * w * h, 0.0);
    let s = p.as_slice();
    for_rows(par, out, 3 * w, |r, row| {
        let (ru, rd, sy) = taps(r, h);
        let cur = &s[r * w..(r + 1) * w];
        let up = &s[ru * w..(ru + 1) * w];
        let down = &s[rd * w..(rd + 1) * w];
        for (c, t) in row.chunks_exact_mut(3).enumerate() {
            let (cl, cr, sx) = taps(c, w);
            t[0] = cur[c];
            t[1] = (cur[cr] - cur[cl]) * sx;
            t[2] = (down[c] - up[c]) * sy;
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    #[test]
    fn the_gradients_of_a_quadratic_are_its_derivatives() {
        // I = x² / 8 − y / 4 + k: central differences are exact for a quadratic inside; at the
        // border the one-sided difference is the derivative half a texel inwards.
        let (h, w) = (5, 7);
        let f = |x: f32, y: f32, k: usize| x * x / 8.0 - y / 4.0 + k as f32;
        let img = Array3::from_shape_fn((h, w, 2), |(r, c, k)| f(c as f32, r as f32, k));
        let (gx, gy) = gradients(&img.view(), Par::Rayon);
        for r in 0..h {
            for c in 0..w {
                let x = match c {
                    0 => 0.5,
                    c if c == w - 1 => c as f32 - 0.5,
                    c => c as f32,
                };
                for k in 0..2 {
                    assert!((gx[[r, c, k]] - x / 4.0).abs() < 1e-6, "({r}, {c})");
                    assert!((gy[[r, c, k]] + 0.25).abs() < 1e-6, "({r}, {c})");
                }
            }
        }
        // Across a side of one texel there is no gradient.
        let column = Array3::from_shape_fn((4, 1, 1), |(r, _, _)| r as f32);
        let (gx, gy) = gradients(&column.view(), Par::Seq);
        assert!(gx.iter().all(|&v| v.abs() < f32::EPSILON));
        assert!(gy.iter().all(|&v| (v - 1.0).abs() < 1e-6));
    }

    #[test]
    fn value_gradients_interleave_the_plane_gradients_bit_for_bit() {
        for (h, w) in [(1, 5), (6, 1), (8, 9)] {
            let p = Plane::from_vec(
                w,
                h,
                (0..w * h)
                    .map(|i| ((i * 13) % 17) as f32 / 16.0 + 0.01 * (i * i) as f32)
                    .collect(),
            )
            .expect("shape");
            let (mut px, mut py, mut vg) = (Plane::default(), Plane::default(), Vec::new());
            plane_gradients_into(&p, &mut px, &mut py, Par::Rayon);
            value_gradients_into(&p, &mut vg, Par::Seq);
            for (i, t) in vg.chunks_exact(3).enumerate() {
                assert_eq!(t[0].to_bits(), p.as_slice()[i].to_bits());
                assert_eq!(t[1].to_bits(), px.as_slice()[i].to_bits());
                assert_eq!(t[2].to_bits(), py.as_slice()[i].to_bits());
            }
        }
    }

    #[test]
    fn the_gradient_of_a_linear_ramp_is_its_slope() {
        let p = Plane::from_vec(
            6,
            5,
            (0..30)
                .map(|i| 0.5 * (i % 6) as f32 - 0.25 * (i / 6) as f32)
                .collect(),
        )
        .expect("shape");
        let (mut gx, mut gy) = (Plane::default(), Plane::default());
        plane_gradients_into(&p, &mut gx, &mut gy, Par::Seq);
        assert!(gx.as_slice().iter().all(|&v| (v - 0.5).abs() < 1e-6));
        assert!(gy.as_slice().iter().all(|&v| (v + 0.25).abs() < 1e-6));
    }
}
