//! Bilinear sampling at continuous pixel coordinates (pixel centres at integers).

use ndarray::ArrayView3;

/// Bilinear sample of all channels at continuous pixel coordinates `(x, y)` (pixel centres at
/// integers) into `out`. Returns `false` and leaves `out` untouched when the point lies outside
/// `[0, w−1] × [0, h−1]`.
///
/// # Panics
/// When `out` is shorter than the channel count (a broken contract).
#[inline]
pub fn sample_bilinear(img: &ArrayView3<'_, f32>, x: f64, y: f64, out: &mut [f32]) -> bool {
    let (h, w, ch) = img.dim();
    if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64) {
        return false;
    }
    let (x0, y0, x1, y1, fx, fy) = bilinear_cell(x, y, w, h);
    for k in 0..ch {
        let a = img[[y0, x0, k]];
        let b = img[[y0, x1, k]];
        let c = img[[y1, x0, k]];
        let d = img[[y1, x1, k]];
        let top = a + (b - a) * fx;
        let bot = c + (d - c) * fx;
        out[k] = top + (bot - top) * fy;
    }
    true
}

/// The cell of a bilinear sample at `(x, y)` inside a `w × h` image: the corner texels
/// `x0, y0, x1, y1` and the fractions `fx, fy` (the one rule of [`sample_bilinear`] and the
/// renderer's shading).
#[inline]
pub(crate) fn bilinear_cell(
    x: f64,
    y: f64,
    w: usize,
    h: usize,
) -> (usize, usize, usize, usize, f32, f32) {
    let x0 = (x.floor() as usize).min(w.saturating_sub(2));
    let y0 = (y.floor() as usize).min(h.saturating_sub(2));
    let x1 = (x0 + 1).min(w - 1);
    let y1 = (y0 + 1).min(h - 1);
    (
        x0,
        y0,
        x1,
        y1,
        (x - x0 as f64) as f32,
        (y - y0 as f64) as f32,
    )
}

/// Bilinear sample with the coordinates clamped into the image (never fails).
#[inline]
pub fn sample_bilinear_clamped(img: &ArrayView3<'_, f32>, x: f64, y: f64, out: &mut [f32]) {
    let (h, w, _) = img.dim();
    let xc = x.clamp(0.0, (w - 1) as f64);
    let yc = y.clamp(0.0, (h - 1) as f64);
    let inside = sample_bilinear(img, xc, yc, out);
    debug_assert!(inside);
}
