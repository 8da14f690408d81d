//! Applying a dense displacement field: `W(T, Φ)(x) = T(x + d(x))`, its scaled versions and its
//! inverse.
//!
//! A *field* is an `Array3<f32>` of shape `(height, width, 2)` holding `[dx, dy]` in texels per
//! texel (see [`ControlMesh::dense_field`](crate::ControlMesh::dense_field)). Sampling is
//! bilinear with coordinates clamped into the texture (the border texels are replicated). The
//! sampler here is a slice-based twin of `facecore::image::sample_bilinear_clamped` (same
//! arithmetic, `f32` coordinates, no per-call shape checks): it sits in the per-frame hot loop.

use ndarray::{Array2, Array3, ArrayView3};

use crate::error::{BlendError, Result};

/// The bilinear cell of `(x, y)` clamped into an `h × w` image: its top-left texel `(x0, y0)`
/// and the fractions `(fx, fy)`. `w, h ≥ 2`.
#[inline(always)]
fn clamped_cell(w: usize, h: usize, x: f32, y: f32) -> (usize, usize, f32, f32) {
    let xc = x.clamp(0.0, (w - 1) as f32);
    let yc = y.clamp(0.0, (h - 1) as f32);
    let x0 = (xc as usize).min(w - 2);
    let y0 = (yc as usize).min(h - 2);
    (x0, y0, xc - x0 as f32, yc - y0 as f32)
}

/// Bilinear sample of `ch` interleaved channels of a contiguous `h × w` image at `(x, y)`,
/// clamped into the image. `w, h ≥ 2`.
#[inline(always)]
pub(crate) fn sample_clamped(
    src: &[f32],
    w: usize,
    h: usize,
    ch: usize,
    x: f32,
    y: f32,
    out: &mut [f32],
) {
    let (x0, y0, fx, fy) = clamped_cell(w, h, x, y);
    let i00 = (y0 * w + x0) * ch;
    let i10 = i00 + w * ch;
    for k in 0..ch {
        let a = src[i00 + k];
        let b = src[i00 + ch + k];
        let c = src[i10 + k];
        let d = src[i10 + ch + k];
        // Weighted form (not `a + (b − a)·fx`) so that texel centres, including the last row
        // and column, are reproduced exactly.
        let top = a * (1.0 - fx) + b * fx;
        let bot = c * (1.0 - fx) + d * fx;
        out[k] = top * (1.0 - fy) + bot * fy;
    }
}

/// The first channel of [`sample_clamped`] from an image of `stride` interleaved channels
/// (the same arithmetic, so the same value).
#[inline(always)]
pub(crate) fn sample_first_clamped(
    src: &[f32],
    w: usize,
    h: usize,
    stride: usize,
    x: f32,
    y: f32,
) -> f32 {
    let (x0, y0, fx, fy) = clamped_cell(w, h, x, y);
    let i00 = (y0 * w + x0) * stride;
    let i10 = i00 + w * stride;
    let top = src[i00] * (1.0 - fx) + src[i00 + stride] * fx;
    let bot = src[i10] * (1.0 - fx) + src[i10 + stride] * fx;
    top * (1.0 - fy) + bot * fy
}

/// A bilinear sampler of a contiguous `h × w` image of `CH` interleaved channels, clamped
/// into the image: the per-image constants of [`sample_clamped`] (the clamp bounds, the last
/// cell) computed once, so a sample is the same arithmetic, hence the same value, with two slice
/// checks (one per texel row) and no per-call bound computation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sampler<'a, const CH: usize> {
    src: &'a [f32],
    w: usize,
    xmax: f32,
    ymax: f32,
    x0max: i32,
    y0max: i32,
}

impl<'a, const CH: usize> Sampler<'a, CH> {
    /// # Panics
    /// When `w` or `h` is below 2 or not below [`SAMPLER_MAX_SIDE`], or `src` holds fewer than
    /// `w · h · CH` values (a broken contract of the callers, which check the shapes first).
    pub(crate) fn new(src: &'a [f32], w: usize, h: usize) -> Self {
        assert!(
            (2..SAMPLER_MAX_SIDE).contains(&w)
                && (2..SAMPLER_MAX_SIDE).contains(&h)
                && src.len() >= w * h * CH,
            "sampler needs a w × h × CH image with 2 ≤ w, h < 2²²"
        );
        Sampler {
            src,
            w,
            xmax: (w - 1) as f32,
            ymax: (h - 1) as f32,
            x0max: (w - 2) as i32,
            y0max: (h - 2) as i32,
        }
    }

    /// Where `(x, y)` samples: the top-left texel of its cell and the fractions. Arithmetic
    /// only (no memory access), so a loop of these vectorises; `i32` texel coordinates convert
    /// to and from `f32` in one instruction.
    #[inline(always)]
    pub(crate) fn cell(&self, x: f32, y: f32) -> Cell {
        // `max`/`min` rather than `clamp`: the same value for finite input, without clamp's
        // per-call `min ≤ max` assertion.
        let xc = x.max(0.0).min(self.xmax);
        let yc = y.max(0.0).min(self.ymax);
        let x0 = floor_small(xc).min(self.x0max);
        let y0 = floor_small(yc).min(self.y0max);
        Cell {
            x0,
            y0,
            fx: xc - x0 as f32,
            fy: yc - y0 as f32,
        }
    }

    /// The first channel of [`Sampler::sample_cell`] (the same value).
    #[inline(always)]
    pub(crate) fn sample_first(&self, c: &Cell) -> f32 {
        debug_assert!(c.x0 >= 0 && c.y0 >= 0);
        let i00 = (c.y0 as usize * self.w + c.x0 as usize) * CH;
        let i10 = i00 + self.w * CH;
        let (fx, fy) = (c.fx, c.fy);
        let t = self.src[i00] * (1.0 - fx) + self.src[i00 + CH] * fx;
        let b = self.src[i10] * (1.0 - fx) + self.src[i10 + CH] * fx;
        t * (1.0 - fy) + b * fy
    }

    /// The bilinear sample of a [`Sampler::cell`].
    #[inline(always)]
    pub(crate) fn sample_cell(&self, c: &Cell) -> [f32; CH] {
        debug_assert!(c.x0 >= 0 && c.y0 >= 0);
        let i00 = (c.y0 as usize * self.w + c.x0 as usize) * CH;
        let i10 = i00 + self.w * CH;
        let top = &self.src[i00..i00 + 2 * CH];
        let bot = &self.src[i10..i10 + 2 * CH];
        let (fx, fy) = (c.fx, c.fy);
        let mut out = [0.0f32; CH];
        for k in 0..CH {
            let t = top[k] * (1.0 - fx) + top[CH + k] * fx;
            let b = bot[k] * (1.0 - fx) + bot[CH + k] * fx;
            out[k] = t * (1.0 - fy) + b * fy;
        }
        out
    }
}

impl<const CH: usize> Sampler<'_, CH> {
    /// [`Sampler::sample_cell`] of the cell whose top-left texel is `t00 = y0 · w + x0` (a
    /// texel index, not a value index) and weights `w = [1 − fx, fx, 1 − fy, fy]` (computed by
    /// the caller, e.g. in a vectorised loop): the same arithmetic, so the same value.
    #[inline(always)]
    pub(crate) fn sample_texel(&self, t00: u32, w: [f32; 4]) -> [f32; CH] {
        let [gx, fx, gy, fy] = w;
        let (top, bot) = self.tap_rows(t00);
        let mut out = [0.0f32; CH];
        for k in 0..CH {
            let t = top[k] * gx + top[CH + k] * fx;
            let b = bot[k] * gx + bot[CH + k] * fx;
            out[k] = t * gy + b * fy;
        }
        out
    }

    /// The top and bottom tap rows of the cell whose top-left texel is `t00`: the `2 · CH`
    /// values of texels `t00, t00 + 1` and of the two below. The index is a `u32`, so the
    /// offsets cannot overflow, and both rows take one bound check: the cell's span from its
    /// top-left to its bottom-right.
    #[inline(always)]
    pub(crate) fn tap_rows(&self, t00: u32) -> (&[f32], &[f32]) {
        let i00 = t00 as usize * CH;
        let stride = self.w * CH;
        let cell = &self.src[i00..i00 + stride + 2 * CH];
        (&cell[..2 * CH], &cell[stride..])
    }
}

/// Sides from this many texels on are too large for [`Sampler`] (its [`floor_small`]).
pub(crate) const SAMPLER_MAX_SIDE: usize = 1 << 22;

/// Whether a `w × h` image suits a [`Sampler`]: both sides in `2..SAMPLER_MAX_SIDE`.
pub(crate) fn fits_sampler(w: usize, h: usize) -> bool {
    (2..SAMPLER_MAX_SIDE).contains(&w) && (2..SAMPLER_MAX_SIDE).contains(&h)
}

/// `⌊v⌋` for `0 ≤ v < 2²²`, without a float-to-int conversion: Rust's `as i32` saturates,
/// which on the baseline x86-64 target is a scalar convert plus range checks and keeps the
/// cell loops of the blend from vectorising. Adding 2²³ leaves `round(v)` in the low mantissa
/// bits (the ulp there is 1); one compare corrects a round-up.
#[inline(always)]
pub(crate) fn floor_small(v: f32) -> i32 {
    const TWO_23: f32 = 8_388_608.0;
    debug_assert!((0.0..(SAMPLER_MAX_SIDE as f32)).contains(&v));
    let r = ((v + TWO_23).to_bits() & 0x007F_FFFF) as i32;
    r - i32::from(r as f32 > v)
}

/// A bilinear cell: top-left texel `(x0, y0)` and fractions `(fx, fy)` (see [`Sampler::cell`]).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Cell {
    pub x0: i32,
    pub y0: i32,
    pub fx: f32,
    pub fy: f32,
}

pub(crate) fn check_field(field: &Array3<f32>, width: usize, height: usize) -> Result<()> {
    let (h, w, k) = field.dim();
    if k != 2 {
        return Err(BlendError::ChannelMismatch {
            what: "displacement field".into(),
            expected: 2,
            found: k,
        });
    }
    if (w, h) != (width, height) {
        return Err(BlendError::size(
            "displacement field",
            (width, height),
            (w, h),
        ));
    }
    Ok(())
}

fn check_image_pair(a: &ArrayView3<'_, f32>, b: &ArrayView3<'_, f32>, what: &str) -> Result<()> {
    let (ha, wa, ca) = a.dim();
    let (hb, wb, cb) = b.dim();
    if (ha, wa) != (hb, wb) {
        return Err(BlendError::size(what, (wa, ha), (wb, hb)));
    }
    if ca != cb {
        return Err(BlendError::ChannelMismatch {
            what: what.into(),
            expected: ca,
            found: cb,
        });
    }
    if wa < 2 || ha < 2 {
        return Err(BlendError::param(
            "texture size",
            format!("{wa}×{ha}"),
            "a texture must be at least 2×2 texels",
        ));
    }
    Ok(())
}

/// Warps `src` by `scale · d`: `out(x) = src(x + scale·d(x))`, into a caller-owned buffer of
/// `src`'s shape.
///
/// # Errors
/// [`BlendError::SizeMismatch`] / [`BlendError::ChannelMismatch`] when the field or `out` does
/// not match `src`.
pub fn warp_into(
    src: &Array3<f32>,
    field: &Array3<f32>,
    scale: f32,
    out: &mut Array3<f32>,
) -> Result<()> {
    let (h, w, ch) = src.dim();
    check_image_pair(&src.view(), &out.view(), "warp output")?;
    check_field(field, w, h)?;
    let src_s = contiguous(src);
    let fld = contiguous(field);
    let row = |r: usize, out_row: &mut [f32]| {
        let frow = &fld[r * w * 2..(r + 1) * w * 2];
        for c in 0..w {
            let x = c as f32 + scale * frow[2 * c];
            let y = r as f32 + scale * frow[2 * c + 1];
            sample_clamped(&src_s, w, h, ch, x, y, &mut out_row[c * ch..(c + 1) * ch]);
        }
    };
    let out_s = out.as_slice_mut().ok_or_else(|| {
        BlendError::param("out", "non-contiguous", "pass a standard-layout array")
    })?;
    for_rows(out_s, w * ch, row);
    Ok(())
}

/// Allocating twin of [`warp_into`].
///
/// # Errors
/// As [`warp_into`].
pub fn warp(src: &Array3<f32>, field: &Array3<f32>, scale: f32) -> Result<Array3<f32>> {
    let mut out = Array3::zeros(src.dim());
    warp_into(src, field, scale, &mut out)?;
    Ok(out)
}

/// The inverse field `e` of `d` by fixed-point iteration: `e(x) = −d(x + e(x))`, so that
/// `x ↦ x + e(x)` undoes `x ↦ x + d(x)`. Converges while `|∇d| < 1` (a smooth warp);
/// `iterations` of 6–10 bring the error under 1% of `|d|` for `|∇d| ≤ 0.5`.
///
/// # Errors
/// [`BlendError::ChannelMismatch`] when `field` has not 2 channels.
pub fn inverse_field(field: &Array3<f32>, iterations: usize) -> Result<Array3<f32>> {
    let (h, w, _) = field.dim();
    check_field(field, w, h)?;
    let fld = contiguous(field);
    let mut e: Array3<f32> = field.mapv(|v| -v);
    let mut next = e.clone();
    for _ in 0..iterations {
        {
            let cur = e.as_slice().expect("owned arrays are contiguous");
            let row = |r: usize, out_row: &mut [f32]| {
                let erow = &cur[r * w * 2..(r + 1) * w * 2];
                let mut s = [0.0f32; 2];
                for c in 0..w {
                    let x = c as f32 + erow[2 * c];
                    let y = r as f32 + erow[2 * c + 1];
                    sample_clamped(&fld, w, h, 2, x, y, &mut s);
                    out_row[2 * c] = -s[0];
                    out_row[2 * c + 1] = -s[1];
                }
            };
            let next_s = next.as_slice_mut().expect("owned arrays are contiguous");
            for_rows(next_s, w * 2, row);
        }
        std::mem::swap(&mut e, &mut next);
    }
    Ok(e)
}

/// Root-mean-square of `target(x) − source(x + scale·d(x))` over the texels where `mask` is true
/// and all channels. `NaN` for an empty mask.
///
/// # Errors
/// Size or channel mismatches between the inputs.
pub fn residual_rms(
    target: &Array3<f32>,
    source: &Array3<f32>,
    field: &Array3<f32>,
    scale: f32,
    mask: &Array2<bool>,
) -> Result<f64> {
    let (h, w, ch) = target.dim();
    check_image_pair(&target.view(), &source.view(), "residual source")?;
    check_field(field, w, h)?;
    if mask.dim() != (h, w) {
        return Err(BlendError::size(
            "mask",
            (w, h),
            (mask.dim().1, mask.dim().0),
        ));
    }
    let warped = warp(source, field, scale)?;
    let mut se = 0.0f64;
    let mut n = 0usize;
    for ((r, c, k), &t) in target.indexed_iter() {
        if mask[[r, c]] {
            let d = f64::from(t) - f64::from(warped[[r, c, k]]);
            se += d * d;
            n += 1;
        }
    }
    let _ = ch;
    Ok(if n == 0 {
        f64::NAN
    } else {
        (se / n as f64).sqrt()
    })
}

/// A contiguous view of an array's data (borrowed when it already is, copied otherwise).
pub(crate) fn contiguous(a: &Array3<f32>) -> std::borrow::Cow<'_, [f32]> {
    match a.as_slice() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(a.iter().copied().collect()),
    }
}

/// Rows per parallel task in [`for_rows`]: enough work per task (a few thousand texels at
/// 1024²) that scheduling is negligible, enough tasks to balance two to a few dozen threads.
#[cfg_attr(not(feature = "rayon"), allow(dead_code))]
const ROWS_PER_TASK: usize = 8;

/// Runs `f(row, row_slice)` for each `row_len`-long row of `out`, in parallel with `rayon` over
/// bands of [`ROWS_PER_TASK`] rows. Each row is computed by the same `f` whatever the band or
/// thread count, so the result does not depend on either.
pub(crate) fn for_rows<F>(out: &mut [f32], row_len: usize, f: F)
where
    F: Fn(usize, &mut [f32]) + Sync + Send,
{
    if row_len == 0 {
        return;
    }
    #[cfg(feature = "rayon")]
    {
        use rayon::prelude::*;
        out.par_chunks_mut(row_len * ROWS_PER_TASK)
            .enumerate()
            .for_each(|(b, band)| {
                for (k, row) in band.chunks_mut(row_len).enumerate() {
                    f(b * ROWS_PER_TASK + k, row);
                }
            });
    }
    #[cfg(not(feature = "rayon"))]
    for (r, row) in out.chunks_mut(row_len).enumerate() {
        f(r, row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn ramp(h: usize, w: usize) -> Array3<f32> {
        Array3::from_shape_fn((h, w, 3), |(r, c, k)| {
            (0.01 * c as f32 + 0.02 * r as f32 + 0.1 * k as f32).min(1.0)
        })
    }

    #[test]
    fn floor_small_is_the_floor() {
        // Quarter steps (the integers and the halves among them) and the floats next to them.
        for k in 0..400u32 {
            let v = k as f32 / 4.0;
            let below = f32::from_bits(v.to_bits().saturating_sub(1)).max(0.0);
            let above = f32::from_bits(v.to_bits() + 1);
            for v in [below, v, above] {
                assert_eq!(floor_small(v), v as i32, "{v}");
            }
        }
        for v in [0.49999997f32, 1023.9999, 4_194_303.5, 4_194_303.0] {
            assert_eq!(floor_small(v), v as i32, "{v}");
        }
    }

    #[test]
    fn zero_field_is_identity() {
        let img = ramp(12, 15);
        let field = Array3::zeros((12, 15, 2));
        let out = warp(&img, &field, 1.0).expect("shapes match");
        for (a, b) in img.iter().zip(out.iter()) {
            assert_relative_eq!(a, b, epsilon = 1e-7);
        }
    }

    #[test]
    fn constant_shift_samples_a_linear_ramp_exactly() {
        let img = ramp(20, 20);
        let field = Array3::from_shape_fn((20, 20, 2), |(_, _, k)| if k == 0 { 1.5 } else { -0.5 });
        let out = warp(&img, &field, 1.0).expect("shapes match");
        for r in 2..18 {
            for c in 2..17 {
                let expect = 0.01 * (c as f32 + 1.5) + 0.02 * (r as f32 - 0.5);
                assert_relative_eq!(out[[r, c, 0]], expect, epsilon = 1e-5);
            }
        }
    }

    #[test]
    fn inverse_field_undoes_a_smooth_field() {
        let (h, w) = (40, 40);
        let field = Array3::from_shape_fn((h, w, 2), |(r, c, k)| {
            let (x, y) = (c as f32 / w as f32, r as f32 / h as f32);
            if k == 0 {
                2.0 * (6.0 * y).sin()
            } else {
                1.5 * (5.0 * x).cos()
            }
        });
        let inv = inverse_field(&field, 10).expect("2 channels");
        // x + e(x) + d(x + e(x)) = x.
        let fld = field.as_slice().expect("contiguous");
        let mut s = [0.0f32; 2];
        for r in 5..35 {
            for c in 5..35 {
                let x = c as f32 + inv[[r, c, 0]];
                let y = r as f32 + inv[[r, c, 1]];
                sample_clamped(fld, w, h, 2, x, y, &mut s);
                assert!((inv[[r, c, 0]] + s[0]).abs() < 1e-3);
                assert!((inv[[r, c, 1]] + s[1]).abs() < 1e-3);
            }
        }
    }

    #[test]
    fn mismatched_sizes_are_typed_errors() {
        let img = ramp(10, 10);
        let field = Array3::zeros((10, 11, 2));
        assert!(matches!(
            warp(&img, &field, 1.0),
            Err(BlendError::SizeMismatch { .. })
        ));
    }
}
