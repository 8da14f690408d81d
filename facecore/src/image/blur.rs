//! Separable Gaussian blur with replicated borders, on planes ([`gaussian_blur_plane_into`],
//! which switches to a cascade of box filters at large σ) and per channel on images
//! ([`gaussian_blur`]).

use ndarray::ArrayView3;

use super::{Image, Plane, per_channel};
use crate::Par;
use crate::par::for_rows;

/// From this σ on, [`gaussian_blur_plane_into`] runs [`BOX_PASSES`] box filters per axis
/// instead of the `2⌈3σ⌉ + 1` taps of the exact kernel: a cost independent of σ (four running
/// sums per texel and axis) that beats the exact kernel's 31 taps here.
pub const BOX_CASCADE_MIN_SIGMA: f64 = 5.0;

/// Box filters per axis of the cascade: by the central limit theorem their convolution tends
/// to the Gaussian; with four, the blur of an image in `[0, 1]` is within
/// [`BOX_CASCADE_TOLERANCE`] of the exact one.
pub const BOX_PASSES: usize = 4;

/// The largest difference, on images with values in `[0, 1]`, between the box cascade and the
/// exact Gaussian blur (checked by the tests on a step edge, a ramp and noise).
pub const BOX_CASCADE_TOLERANCE: f32 = 0.01;

/// Radii beyond this stay on the exact kernel (the cascade's in-place ring buffer lives on the
/// stack): a box of radius 255 covers σ up to about 290.
const MAX_BOX_RADIUS: usize = 255;

/// Normalised 1-D Gaussian kernel of standard deviation `sigma`, radius `ceil(3σ)`.
#[must_use]
pub fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 || !sigma.is_finite() {
        return vec![1.0];
    }
    let radius = (3.0 * sigma).ceil() as i64;
    let mut k: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k.into_iter().map(|v| v as f32).collect()
}

/// [`gaussian_blur_plane_into`] per channel of an image (allocating; the kernel writes into a
/// caller's planes).
#[must_use]
pub fn gaussian_blur(img: &ArrayView3<'_, f32>, sigma: f64, par: Par) -> Image {
    let mut tmp = Plane::default();
    let [out] = per_channel(img, |src, [dst]| {
        gaussian_blur_plane_into(src, sigma, &mut tmp, dst, par);
    });
    out
}

/// The radii of [`BOX_PASSES`] box filters whose cascade has the variance `σ²` of the Gaussian
/// (to within the rounding of the widths to odd integers; Kovesi's rule: `m` boxes of width
/// `w_l` and the rest of `w_l + 2`, `w_l` the odd integer below `√(12σ²/n + 1)`).
fn box_radii(sigma: f64) -> [usize; BOX_PASSES] {
    let n = BOX_PASSES as f64;
    let ideal = (12.0 * sigma * sigma / n + 1.0).sqrt();
    let mut wl = ideal.floor() as i64;
    if wl % 2 == 0 {
        wl -= 1;
    }
    let wl = wl.max(1);
    let wlf = wl as f64;
    let m = ((12.0 * sigma * sigma - n * wlf * wlf - 4.0 * n * wlf - 3.0 * n) / (-4.0 * wlf - 4.0))
        .round()
        .clamp(0.0, n) as usize;
    let mut radii = [0usize; BOX_PASSES];
    for (i, r) in radii.iter_mut().enumerate() {
        let w = if i < m { wl } else { wl + 2 };
        *r = ((w - 1) / 2) as usize;
    }
    radii
}

/// The box mean of radius `r` over `row` in place, borders replicated: a running sum in `f64`
/// with the `r + 1` overwritten inputs it still subtracts kept in a ring on the stack.
fn box_row_in_place(row: &mut [f32], r: usize) {
    let n = row.len();
    if r == 0 || n == 0 {
        return;
    }
    debug_assert!(r <= MAX_BOX_RADIUS);
    let (first, last) = (row[0], row[n - 1]);
    let at = |i: isize| f64::from(row[i.clamp(0, n as isize - 1) as usize]);
    let mut sum: f64 = (-(r as isize)..=r as isize).map(at).sum();
    let inv = 1.0 / (2 * r + 1) as f64;
    let mut ring = [0.0f32; MAX_BOX_RADIUS + 1];
    for x in 0..n {
        ring[x % (r + 1)] = row[x];
        row[x] = (sum * inv) as f32;
        let add = if x + r + 1 < n { row[x + r + 1] } else { last };
        let sub = if x >= r {
            ring[(x - r) % (r + 1)]
        } else {
            first
        };
        sum += f64::from(add) - f64::from(sub);
    }
}

/// Separable Gaussian blur of standard deviation `sigma` of a plane into `out` (resized to the
/// plane's size), with `tmp` as the intermediate; borders replicated, `σ ≤ 0` copies.
///
/// Below [`BOX_CASCADE_MIN_SIGMA`] the taps of [`gaussian_kernel`]; from it on, [`BOX_PASSES`] box filters per axis whose
/// cascade has the Gaussian's variance, within [`BOX_CASCADE_TOLERANCE`] of the exact blur
/// and at a cost that does not grow with σ. Rows in parallel when `par` allows; the same
/// values either way.
pub fn gaussian_blur_plane_into(
    src: &Plane,
    sigma: f64,
    tmp: &mut Plane,
    out: &mut Plane,
    par: Par,
) {
    let (w, h) = src.size();
    out.resize(w, h);
    if w == 0 || h == 0 {
        return;
    }
    let radii = box_radii(sigma);
    if sigma >= BOX_CASCADE_MIN_SIGMA && radii.iter().all(|&r| r <= MAX_BOX_RADIUS) {
        // Each line is padded by the sum of the radii with its end values, so that the passes'
        // own clamping at the ends of the padded line is the replicated border of the exact
        // blur (beyond `Σ r` texels every pass leaves the constant extension constant).
        let pad: usize = radii.iter().sum();
        let passes = |line: &mut [f32]| {
            for &r in &radii {
                box_row_in_place(line, r);
            }
        };
        let s = src.as_slice();
        // Horizontal: padded rows in `tmp`, cropped into `out`.
        let pw = w + 2 * pad;
        tmp.resize(pw, h);
        for_rows(par, tmp.as_mut_slice(), pw, |y, line| {
            let row = &s[y * w..(y + 1) * w];
            line[..pad].fill(row[0]);
            line[pad..pad + w].copy_from_slice(row);
            line[pad + w..].fill(row[w - 1]);
            passes(line);
        });
        let t = tmp.as_slice();
        for_rows(par, out.as_mut_slice(), w, |y, row| {
            row.copy_from_slice(&t[y * pw + pad..y * pw + pad + w]);
        });
        // Vertical: padded columns of `out` as the rows of `tmp`, transposed back into `out`.
        let ph = h + 2 * pad;
        tmp.resize(ph, w);
        let o = out.as_slice();
        for_rows(par, tmp.as_mut_slice(), ph, |c, line| {
            line[..pad].fill(o[c]);
            for (r, v) in line[pad..pad + h].iter_mut().enumerate() {
                *v = o[r * w + c];
            }
            line[pad + h..].fill(o[(h - 1) * w + c]);
            passes(line);
        });
        let t = tmp.as_slice();
        for_rows(par, out.as_mut_slice(), w, |r, row| {
            for (c, v) in row.iter_mut().enumerate() {
                *v = t[c * ph + pad + r];
            }
        });
        return;
    }
    exact_blur_plane_into(src, &gaussian_kernel(sigma), tmp, out, par);
}

/// The separable blur of `src` by the normalised kernel `k` (odd length) into `out`.
fn exact_blur_plane_into(src: &Plane, k: &[f32], tmp: &mut Plane, out: &mut Plane, par: Par) {
    let (w, h) = src.size();
    if k.len() == 1 {
        out.as_mut_slice().copy_from_slice(src.as_slice());
        return;
    }
    let r = k.len() / 2;
    let s = src.as_slice();
    // Horizontal pass. The taps are summed in kernel order at every texel (so the interior
    // loop without clamping gives the same values as the clamped one at the borders).
    tmp.resize(w, h);
    for_rows(par, tmp.as_mut_slice(), w, |y, out| {
        let row = &s[y * w..(y + 1) * w];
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
    });
    // Vertical pass: row by row, accumulating whole rows (cache friendly).
    let t = tmp.as_slice();
    for_rows(par, out.as_mut_slice(), w, |y, out_row| {
        out_row.fill(0.0);
        for (i, &kv) in k.iter().enumerate() {
            let yy = (y + i).saturating_sub(r).min(h - 1);
            let src_row = &t[yy * w..(yy + 1) * w];
            for (o, &s) in out_row.iter_mut().zip(src_row) {
                *o += kv * s;
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// The blur from its definition, in `f64`: weights `exp(−i² / 2σ²)` for `|i| ≤ ⌈3σ⌉`,
    /// normalised, along the rows and then the columns, indices clamped to the plane.
    fn reference(img: &Image, sigma: f64) -> Vec<f64> {
        let (h, w, _) = img.dim();
        let r = (3.0 * sigma).ceil() as isize;
        let g: Vec<f64> = (-r..=r)
            .map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp())
            .collect();
        let norm: f64 = g.iter().sum();
        let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
        let along = |at: &dyn Fn(usize, usize) -> f64, y: usize, x: usize, dy: isize, dx: isize| {
            g.iter()
                .zip(-r..=r)
                .map(|(&gi, i)| {
                    gi * at(clamp(y as isize + i * dy, h), clamp(x as isize + i * dx, w))
                })
                .sum::<f64>()
                / norm
        };
        let src = |y: usize, x: usize| f64::from(img[[y, x, 0]]);
        let rows: Vec<f64> = (0..h * w)
            .map(|i| along(&src, i / w, i % w, 0, 1))
            .collect();
        let mid = |y: usize, x: usize| rows[y * w + x];
        (0..h * w)
            .map(|i| along(&mid, i / w, i % w, 1, 0))
            .collect()
    }

    fn max_diff(a: &Image, b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(&x, y)| (f64::from(x) - y).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn small_sigma_is_the_gaussian_of_the_definition() {
        for (h, w) in [(1, 1), (3, 5), (7, 2), (23, 31)] {
            let img =
                Array3::from_shape_fn((h, w, 1), |(r, c, _)| ((r * 5 + c * 3) % 7) as f32 / 6.0);
            for sigma in [1.0, 2.5, 4.9] {
                let d = max_diff(
                    &gaussian_blur(&img.view(), sigma, Par::Rayon),
                    &reference(&img, sigma),
                );
                assert!(d < 1e-5, "{h}×{w} σ {sigma}: {d}");
            }
            assert_eq!(
                gaussian_blur(&img.view(), 0.0, Par::Seq),
                img,
                "σ = 0 copies"
            );
        }
    }

    #[test]
    fn channels_are_blurred_apart() {
        // Channel 1 is channel 0 scaled by 3: so is its blur.
        let img = Array3::from_shape_fn((9, 12, 2), |(r, c, k)| {
            ((r * 7 + c * 3) % 5) as f32 / 4.0 * if k == 0 { 1.0 } else { 3.0 }
        });
        for sigma in [1.5, 6.0] {
            let b = gaussian_blur(&img.view(), sigma, Par::Rayon);
            for r in 0..9 {
                for c in 0..12 {
                    assert!((b[[r, c, 1]] - 3.0 * b[[r, c, 0]]).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn the_box_cascade_has_the_gaussian_variance() {
        for sigma in [5.0, 8.3, 15.0, 40.0] {
            let radii = box_radii(sigma);
            // A box of radius r has variance r (r + 1) / 3.
            let var: f64 = radii.iter().map(|&r| (r * (r + 1)) as f64 / 3.0).sum();
            assert!(
                (var.sqrt() - sigma).abs() / sigma < 0.05,
                "σ {sigma}: {radii:?}"
            );
        }
    }

    #[test]
    fn large_sigma_is_within_the_stated_tolerance_of_the_exact_blur() {
        let (h, w) = (70, 90);
        let step = Array3::from_shape_fn((h, w, 1), |(_, c, _)| if c < 40 { 0.0 } else { 1.0 });
        let ramp = Array3::from_shape_fn((h, w, 1), |(r, c, _)| (r + c) as f32 / 160.0);
        let noise = Array3::from_shape_fn((h, w, 1), |(r, c, _)| {
            ((r * 7919 + c * 104_729) % 1000) as f32 / 999.0
        });
        for (name, img) in [("step", step), ("ramp", ramp), ("noise", noise)] {
            for sigma in [5.0, 9.0, 15.0] {
                let a = gaussian_blur(&img.view(), sigma, Par::Rayon);
                let b = gaussian_blur(&img.view(), sigma, Par::Seq);
                assert_eq!(a, b, "the same values whatever the parallelism");
                let d = max_diff(&a, &reference(&img, sigma));
                assert!(
                    d < f64::from(BOX_CASCADE_TOLERANCE),
                    "{name} σ {sigma}: {d}"
                );
            }
        }
        // A constant stays constant.
        let flat = Plane::from_vec(30, 20, vec![0.375; 600]).expect("shape");
        let (mut tmp, mut out) = (Plane::default(), Plane::default());
        gaussian_blur_plane_into(&flat, 12.0, &mut tmp, &mut out, Par::Seq);
        assert!(out.as_slice().iter().all(|&v| (v - 0.375).abs() < 1e-6));
    }
}
