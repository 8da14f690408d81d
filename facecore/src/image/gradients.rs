//! Image gradients by central differences.

use ndarray::{Array3, ArrayView3};

use super::{Image, Plane};
use crate::Par;
use crate::par::for_rows;

/// The central-difference taps of coordinate `i` of `n`: the lower and upper neighbour and
/// the factor (one-sided at the borders, zero across a side of one texel). The one rule of
/// every gradient here.
#[inline(always)]
fn taps(i: usize, n: usize) -> (usize, usize, f32) {
    match (i, n) {
        (_, 1) => (0, 0, 0.0),
        (0, _) => (0, 1, 1.0),
        (i, n) if i == n - 1 => (i - 1, i, 1.0),
        (i, _) => (i - 1, i + 1, 0.5),
    }
}

/// Image gradients by central differences (one-sided at the border), per channel:
/// returns `(∂I/∂x, ∂I/∂y)`.
#[must_use]
pub fn gradients(img: &ArrayView3<'_, f32>) -> (Image, Image) {
    let (h, w, ch) = img.dim();
    let mut gx = Array3::<f32>::zeros((h, w, ch));
    let mut gy = Array3::<f32>::zeros((h, w, ch));
    gradients_into(img, &mut gx, &mut gy);
    (gx, gy)
}

/// [`gradients`] into caller-owned buffers of the image's shape.
///
/// # Panics
/// When the buffers' shapes differ from the image's.
pub fn gradients_into(img: &ArrayView3<'_, f32>, gx: &mut Image, gy: &mut Image) {
    let (h, w, ch) = img.dim();
    assert_eq!(gx.dim(), (h, w, ch), "gradient buffer shape");
    assert_eq!(gy.dim(), (h, w, ch), "gradient buffer shape");
    for r in 0..h {
        let (ru, rd, sy) = taps(r, h);
        for c in 0..w {
            let (cl, cr, sx) = taps(c, w);
            for k in 0..ch {
                gx[[r, c, k]] = (img[[r, cr, k]] - img[[r, cl, k]]) * sx;
                gy[[r, c, k]] = (img[[rd, c, k]] - img[[ru, c, k]]) * sy;
            }
        }
    }
}

/// The gradients of a plane (the central differences of [`gradients`], the same values) into
/// `gx` and `gy`, resized to the plane's size. Rows in parallel when `par` allows.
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

    #[test]
    fn plane_gradients_are_the_image_gradients_bit_for_bit() {
        for (h, w) in [(1, 5), (6, 1), (8, 9)] {
            let img = Array3::from_shape_fn((h, w, 1), |(r, c, _)| {
                ((r * 7 + c * 13) % 17) as f32 / 16.0 + 0.01 * (r * c) as f32
            });
            let p = Plane::from_array(&img.index_axis(ndarray::Axis(2), 0));
            let (gx, gy) = gradients(&img.view());
            let (mut px, mut py, mut vg) = (Plane::default(), Plane::default(), Vec::new());
            plane_gradients_into(&p, &mut px, &mut py, Par::Rayon);
            value_gradients_into(&p, &mut vg, Par::Seq);
            for (i, t) in vg.chunks_exact(3).enumerate() {
                let bits = |a: &Image| a.as_slice().expect("contiguous")[i].to_bits();
                assert_eq!(t[0].to_bits(), bits(&img));
                assert_eq!(t[1].to_bits(), bits(&gx));
                assert_eq!(t[2].to_bits(), bits(&gy));
                assert_eq!(px.as_slice()[i].to_bits(), bits(&gx));
                assert_eq!(py.as_slice()[i].to_bits(), bits(&gy));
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
