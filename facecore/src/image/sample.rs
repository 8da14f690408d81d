//! Bilinear sampling at continuous pixel coordinates (pixel centres at integers), in two
//! arithmetics, each with one use:
//!
//! - **`f64` coordinates, lerp form** `a + (b − a)·f` ([`sample_bilinear`],
//!   [`sample_bilinear_clamped`], [`Pixels`], [`super::Plane::sample`]): sampling at points
//!   that come from geometry (a projected surface point, a resize). The fractions are taken in
//!   `f64`, so a coordinate of a 4k image keeps its sub-pixel part exactly. Any size, one pixel
//!   wide included.
//! - **`f32` coordinates, weighted form** `a·(1 − f) + b·f` ([`Sampler`],
//!   [`sample_clamped_f32`]), clamped into the image: the texture-space hot loops (warps,
//!   dissolves, registration), where a texel's coordinate is its index plus a displacement in
//!   `f32`. The weighted form reproduces texel centres exactly, the last row and column
//!   included. Images of at least 2 × 2.

use std::borrow::Cow;

use ndarray::ArrayView3;

use crate::error::{CoreError, Result, ShapeMismatch};

/// Bilinear sample of all channels at continuous pixel coordinates `(x, y)` (pixel centres at
/// integers) into `out`. Returns `false` and leaves `out` untouched when the point lies outside
/// `[0, w−1] × [0, h−1]`.
///
/// # Panics
/// When `out` is shorter than the channel count (a broken contract).
#[inline]
pub fn sample_bilinear(img: &ArrayView3<'_, f32>, x: f64, y: f64, out: &mut [f32]) -> bool {
    let (h, w, ch) = img.dim();
    if let Some(s) = img.as_slice() {
        return sample_slice(s, w, h, ch, x, y, out);
    }
    if !inside(x, y, w, h) {
        return false;
    }
    let (x0, y0, x1, y1, fx, fy) = bilinear_cell(x, y, w, h);
    for k in 0..ch {
        out[k] = lerp2(
            [img[[y0, x0, k]], img[[y0, x1, k]]],
            [img[[y1, x0, k]], img[[y1, x1, k]]],
            fx,
            fy,
        );
    }
    true
}

/// Whether `(x, y)` lies in `[0, w−1] × [0, h−1]` (false for NaN).
#[inline(always)]
fn inside(x: f64, y: f64, w: usize, h: usize) -> bool {
    x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64
}

/// The lerp-form bilinear interpolation of a cell's `top` and `bottom` pairs: the one
/// arithmetic of the `f64`-coordinate samplers (and the renderer's shading).
#[inline(always)]
pub(crate) fn lerp2(top: [f32; 2], bot: [f32; 2], fx: f32, fy: f32) -> f32 {
    let t = top[0] + (top[1] - top[0]) * fx;
    let b = bot[0] + (bot[1] - bot[0]) * fx;
    t + (b - t) * fy
}

/// [`sample_bilinear`] of a row-major `h × w × ch` slice.
#[inline]
pub(crate) fn sample_slice(
    s: &[f32],
    w: usize,
    h: usize,
    ch: usize,
    x: f64,
    y: f64,
    out: &mut [f32],
) -> bool {
    if !inside(x, y, w, h) {
        return false;
    }
    let (x0, y0, x1, y1, fx, fy) = bilinear_cell(x, y, w, h);
    let (i00, i01) = ((y0 * w + x0) * ch, (y0 * w + x1) * ch);
    let (i10, i11) = ((y1 * w + x0) * ch, (y1 * w + x1) * ch);
    for k in 0..ch {
        out[k] = lerp2([s[i00 + k], s[i01 + k]], [s[i10 + k], s[i11 + k]], fx, fy);
    }
    true
}

/// The cell of a bilinear sample at `(x, y)` inside a `w × h` image: the corner texels
/// `x0, y0, x1, y1` and the fractions `fx, fy` (the one rule of [`sample_bilinear`] and the
/// renderer's shading). `x, y ≥ 0` (every caller checks or clamps first), so truncation is
/// the floor, without `f64::floor`, which is a library call on the baseline x86-64 target
/// (no SSE4.1 rounding instruction) and sits in the mosaic's per-texel loop.
#[inline]
pub(crate) fn bilinear_cell(
    x: f64,
    y: f64,
    w: usize,
    h: usize,
) -> (usize, usize, usize, usize, f32, f32) {
    debug_assert!(
        !(x < 0.0 || y < 0.0),
        "bilinear cell of a negative coordinate"
    );
    let x0 = (x as usize).min(w.saturating_sub(2));
    let y0 = (y as usize).min(h.saturating_sub(2));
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

/// The pixels of an image as one row-major slice (`h × w × ch`, channels interleaved): the
/// one place where an [`super::Image`] becomes a contiguous buffer. Borrowed when the array is
/// in standard layout (every array this workspace allocates), copied once otherwise.
///
/// Its samplers are the `f64`-coordinate ones of [`sample_bilinear`] (the same arithmetic,
/// hence the same values) without the per-tap stride arithmetic of indexing an `ndarray`.
#[derive(Debug, Clone)]
pub struct Pixels<'a> {
    data: Cow<'a, [f32]>,
    width: usize,
    height: usize,
    channels: usize,
}

impl<'a> Pixels<'a> {
    /// The pixels of `img` (any size; sampling an image without pixels or channels is a
    /// broken contract and panics).
    #[must_use]
    pub fn new(img: impl Into<ArrayView3<'a, f32>>) -> Self {
        let img: ArrayView3<'a, f32> = img.into();
        let (height, width, channels) = img.dim();
        Pixels {
            data: contiguous(img),
            width,
            height,
            channels,
        }
    }

    /// The pixels of a row-major `height × width × channels` slice.
    ///
    /// # Errors
    /// [`CoreError::Shape`] when `data` does not hold `width · height · channels` values.
    pub fn from_slice(
        data: &'a [f32],
        width: usize,
        height: usize,
        channels: usize,
    ) -> Result<Self> {
        let n = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(channels));
        if n != Some(data.len()) {
            return Err(ShapeMismatch::new(
                "pixel buffer",
                (width, height, channels),
                (data.len(), 1, 1),
            )
            .into());
        }
        Ok(Pixels {
            data: Cow::Borrowed(data),
            width,
            height,
            channels,
        })
    }

    /// The pixels of `img`, requiring `channels` channels.
    ///
    /// # Errors
    /// [`CoreError::Shape`] when the channel count differs or the image is empty.
    pub fn with_channels(
        img: impl Into<ArrayView3<'a, f32>>,
        channels: usize,
        what: &str,
    ) -> Result<Self> {
        let p = Self::new(img);
        if p.channels != channels || p.width == 0 || p.height == 0 {
            return Err(CoreError::Shape(ShapeMismatch::new(
                what,
                (p.width.max(1), p.height.max(1), channels),
                (p.width, p.height, p.channels),
            )));
        }
        Ok(p)
    }

    /// Width (columns).
    #[must_use]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (rows).
    #[must_use]
    pub fn height(&self) -> usize {
        self.height
    }

    /// Channels per pixel.
    #[must_use]
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The values, row-major, channels interleaved.
    #[must_use]
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// [`sample_bilinear`] (`false` outside the image).
    ///
    /// # Panics
    /// When `out` is shorter than the channel count, or the image has no pixels.
    #[inline]
    pub fn sample_into(&self, x: f64, y: f64, out: &mut [f32]) -> bool {
        sample_slice(
            &self.data,
            self.width,
            self.height,
            self.channels,
            x,
            y,
            out,
        )
    }

    /// [`sample_bilinear_clamped`] into `out`.
    ///
    /// # Panics
    /// When `out` is shorter than the channel count.
    #[inline]
    pub fn sample_clamped_into(&self, x: f64, y: f64, out: &mut [f32]) {
        let xc = x.clamp(0.0, (self.width - 1) as f64);
        let yc = y.clamp(0.0, (self.height - 1) as f64);
        let inside = self.sample_into(xc, yc, out);
        debug_assert!(inside);
    }

    /// [`sample_bilinear_clamped`] of an image of `CH` channels, returned by value: the two
    /// pixels of each row of the cell are read as one slice (two bounds checks instead of
    /// `4·CH`), the same arithmetic, hence the same values.
    ///
    /// # Panics
    /// When the image does not have `CH` channels (checked in debug builds; in release a wrong
    /// `CH` reads wrong values or panics on the bounds).
    #[inline]
    #[must_use]
    pub fn sample_clamped<const CH: usize>(&self, x: f64, y: f64) -> [f32; CH] {
        debug_assert_eq!(self.channels, CH);
        let (w, h) = (self.width, self.height);
        let xc = x.clamp(0.0, (w - 1) as f64);
        let yc = y.clamp(0.0, (h - 1) as f64);
        let mut out = [0.0f32; CH];
        if w < 2 || h < 2 {
            let inside = sample_slice(&self.data, w, h, CH, xc, yc, &mut out);
            debug_assert!(inside);
            return out;
        }
        let (x0, y0, _, _, fx, fy) = bilinear_cell(xc, yc, w, h);
        let i0 = (y0 * w + x0) * CH;
        let i1 = i0 + w * CH;
        let (t, b) = (&self.data[i0..i0 + 2 * CH], &self.data[i1..i1 + 2 * CH]);
        for k in 0..CH {
            out[k] = lerp2([t[k], t[CH + k]], [b[k], b[CH + k]], fx, fy);
        }
        out
    }
}

/// A contiguous view of an image's data (borrowed when it is in standard layout, copied
/// otherwise).
#[must_use]
pub fn contiguous<'a>(img: impl Into<ArrayView3<'a, f32>>) -> Cow<'a, [f32]> {
    let img: ArrayView3<'a, f32> = img.into();
    match img.to_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(img.iter().copied().collect()),
    }
}

/// Sides from this many texels on are too large for [`Sampler`] (its [`floor_small`]).
pub const SAMPLER_MAX_SIDE: usize = 1 << 22;

/// Whether a `w × h` image suits a [`Sampler`]: both sides in `2..SAMPLER_MAX_SIDE`.
#[must_use]
pub fn fits_sampler(w: usize, h: usize) -> bool {
    (2..SAMPLER_MAX_SIDE).contains(&w) && (2..SAMPLER_MAX_SIDE).contains(&h)
}

/// `⌊v⌋` for `0 ≤ v < 2²²`, without a float-to-int conversion: Rust's `as i32` saturates,
/// which on the baseline x86-64 target is a scalar convert plus range checks and keeps the
/// cell loops of the blend from vectorising. Adding 2²³ leaves `round(v)` in the low mantissa
/// bits (the ulp there is 1); one compare corrects a round-up.
#[inline(always)]
#[must_use]
pub fn floor_small(v: f32) -> i32 {
    const TWO_23: f32 = 8_388_608.0;
    debug_assert!((0.0..(SAMPLER_MAX_SIDE as f32)).contains(&v));
    let r = ((v + TWO_23).to_bits() & 0x007F_FFFF) as i32;
    r - i32::from(r as f32 > v)
}

/// The clamped cell of `(x, y)` in an `h × w` image: its top-left texel `(x0, y0)` and the
/// fractions `(fx, fy)`. `w, h ≥ 2`.
#[inline(always)]
fn clamped_cell(w: usize, h: usize, x: f32, y: f32) -> (usize, usize, f32, f32) {
    let xc = x.clamp(0.0, (w - 1) as f32);
    let yc = y.clamp(0.0, (h - 1) as f32);
    let x0 = (xc as usize).min(w - 2);
    let y0 = (yc as usize).min(h - 2);
    (x0, y0, xc - x0 as f32, yc - y0 as f32)
}

/// The weighted-form interpolation of a cell (the one arithmetic of the `f32` samplers).
#[inline(always)]
fn weighted2(t: [f32; 2], b: [f32; 2], fx: f32, fy: f32) -> f32 {
    let top = t[0] * (1.0 - fx) + t[1] * fx;
    let bot = b[0] * (1.0 - fx) + b[1] * fx;
    top * (1.0 - fy) + bot * fy
}

/// Bilinear sample of `ch` interleaved channels of a row-major `h × w` slice at `f32`
/// coordinates `(x, y)`, clamped into the image, into `out` (any channel count; [`Sampler`]
/// is the same arithmetic for a channel count known at compile time).
///
/// # Panics
/// When `w` or `h` is below 2, or `src` or `out` is too short (broken contracts).
#[inline(always)]
pub fn sample_clamped_f32(
    src: &[f32],
    (w, h, ch): (usize, usize, usize),
    x: f32,
    y: f32,
    out: &mut [f32],
) {
    let (x0, y0, fx, fy) = clamped_cell(w, h, x, y);
    let i00 = (y0 * w + x0) * ch;
    let i10 = i00 + w * ch;
    for k in 0..ch {
        out[k] = weighted2(
            [src[i00 + k], src[i00 + ch + k]],
            [src[i10 + k], src[i10 + ch + k]],
            fx,
            fy,
        );
    }
}

/// The first channel of [`sample_clamped_f32`] from a slice of `stride` interleaved channels
/// (the same arithmetic, so the same value).
///
/// # Panics
/// As [`sample_clamped_f32`].
#[inline(always)]
#[must_use]
pub fn sample_first_clamped_f32(
    src: &[f32],
    (w, h, stride): (usize, usize, usize),
    x: f32,
    y: f32,
) -> f32 {
    let (x0, y0, fx, fy) = clamped_cell(w, h, x, y);
    let i00 = (y0 * w + x0) * stride;
    let i10 = i00 + w * stride;
    weighted2(
        [src[i00], src[i00 + stride]],
        [src[i10], src[i10 + stride]],
        fx,
        fy,
    )
}

/// A bilinear sampler of a contiguous `h × w` image of `CH` interleaved channels at `f32`
/// coordinates, clamped into the image: the per-image constants of [`sample_clamped_f32`]
/// (the clamp bounds, the last cell) computed once, so a sample is the same arithmetic, hence
/// the same value, with two slice checks (one per texel row) and no per-call bound
/// computation.
#[derive(Debug, Clone, Copy)]
pub struct Sampler<'a, const CH: usize> {
    src: &'a [f32],
    w: usize,
    xmax: f32,
    ymax: f32,
    x0max: i32,
    y0max: i32,
}

/// A bilinear cell of a [`Sampler`]: top-left texel `(x0, y0)` and fractions `(fx, fy)`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Cell {
    /// Column of the top-left texel.
    pub x0: i32,
    /// Row of the top-left texel.
    pub y0: i32,
    /// Fraction along x, in `[0, 1]`.
    pub fx: f32,
    /// Fraction along y, in `[0, 1]`.
    pub fy: f32,
}

impl<'a, const CH: usize> Sampler<'a, CH> {
    /// The sampler of the `w × h` image `src`.
    ///
    /// # Panics
    /// When `w` or `h` is below 2 or not below [`SAMPLER_MAX_SIDE`], or `src` holds fewer than
    /// `w · h · CH` values (a broken contract: check with [`fits_sampler`], or use
    /// [`Sampler::try_new`]).
    #[must_use]
    pub fn new(src: &'a [f32], w: usize, h: usize) -> Self {
        assert!(
            fits_sampler(w, h) && src.len() >= w * h * CH,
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

    /// [`Sampler::new`], or an error naming `what` instead of the panic.
    ///
    /// # Errors
    /// [`CoreError::Shape`] when the image is smaller than 2 × 2, too large, or `src` is
    /// shorter than `w · h · CH`.
    pub fn try_new(src: &'a [f32], w: usize, h: usize, what: &str) -> Result<Self> {
        if !fits_sampler(w, h) || src.len() < w * h * CH {
            return Err(ShapeMismatch::new(
                format!("{what} (a bilinear sampler needs 2 ≤ width, height < 2²²)"),
                (w.max(2), h.max(2), CH),
                (w, h, src.len() / (w * h).max(1)),
            )
            .into());
        }
        Ok(Self::new(src, w, h))
    }

    /// Where `(x, y)` samples: the top-left texel of its cell and the fractions. Arithmetic
    /// only (no memory access), so a loop of these vectorises; `i32` texel coordinates convert
    /// to and from `f32` in one instruction.
    #[inline(always)]
    #[must_use]
    pub fn cell(&self, x: f32, y: f32) -> Cell {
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
    #[must_use]
    pub fn sample_first(&self, c: &Cell) -> f32 {
        debug_assert!(c.x0 >= 0 && c.y0 >= 0);
        let i00 = (c.y0 as usize * self.w + c.x0 as usize) * CH;
        let i10 = i00 + self.w * CH;
        weighted2(
            [self.src[i00], self.src[i00 + CH]],
            [self.src[i10], self.src[i10 + CH]],
            c.fx,
            c.fy,
        )
    }

    /// The bilinear sample of a [`Sampler::cell`].
    #[inline(always)]
    #[must_use]
    pub fn sample_cell(&self, c: &Cell) -> [f32; CH] {
        debug_assert!(c.x0 >= 0 && c.y0 >= 0);
        let i00 = (c.y0 as usize * self.w + c.x0 as usize) * CH;
        let i10 = i00 + self.w * CH;
        let top = &self.src[i00..i00 + 2 * CH];
        let bot = &self.src[i10..i10 + 2 * CH];
        let mut out = [0.0f32; CH];
        for k in 0..CH {
            out[k] = weighted2([top[k], top[CH + k]], [bot[k], bot[CH + k]], c.fx, c.fy);
        }
        out
    }

    /// [`Sampler::sample_cell`] of the cell whose top-left texel is `t00 = y0 · w + x0` (a
    /// texel index, not a value index) and weights `w = [1 − fx, fx, 1 − fy, fy]` (computed by
    /// the caller, e.g. in a vectorised loop): the same arithmetic, so the same value.
    #[inline(always)]
    #[must_use]
    pub fn sample_texel(&self, t00: u32, w: [f32; 4]) -> [f32; CH] {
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
    #[must_use]
    pub fn tap_rows(&self, t00: u32) -> (&'a [f32], &'a [f32]) {
        let i00 = t00 as usize * CH;
        let stride = self.w * CH;
        let src: &'a [f32] = self.src;
        let cell = &src[i00..i00 + stride + 2 * CH];
        (&cell[..2 * CH], &cell[stride..])
    }
}

impl Sampler<'_, 1> {
    /// `[I, ∂I/∂x, ∂I/∂y]` at cell `c` of a plane: what a 3-channel sampler of the plane's
    /// [`super::value_gradients_into`] gives there, bit for bit, computed from the plane's own
    /// texels (12 reads), so a caller that samples gradients at warped positions needs no
    /// buffer three times the plane's size.
    #[inline(always)]
    #[must_use]
    pub fn sample_value_gradient(&self, c: &Cell) -> [f32; 3] {
        debug_assert!(c.x0 >= 0 && c.y0 >= 0);
        let (w, h) = (self.w, self.y0max as usize + 2);
        let (x0, y0) = (c.x0 as usize, c.y0 as usize);
        let s = self.src;
        let (gx, gy);
        let (top, bot);
        if x0 >= 1 && x0 + 2 < w && y0 >= 1 && y0 + 2 < h {
            // Inside: every tap is the central difference of its neighbours.
            let row = |y: usize| -> [f32; 4] {
                let r = &s[y * w + x0 - 1..y * w + x0 + 3];
                [r[0], r[1], r[2], r[3]]
            };
            let (r0, r1, r2, r3) = (row(y0 - 1), row(y0), row(y0 + 1), row(y0 + 2));
            top = [r1[1], r1[2]];
            bot = [r2[1], r2[2]];
            gx = [
                [(r1[2] - r1[0]) * 0.5, (r1[3] - r1[1]) * 0.5],
                [(r2[2] - r2[0]) * 0.5, (r2[3] - r2[1]) * 0.5],
            ];
            gy = [
                [(r2[1] - r0[1]) * 0.5, (r2[2] - r0[2]) * 0.5],
                [(r3[1] - r1[1]) * 0.5, (r3[2] - r1[2]) * 0.5],
            ];
        } else {
            let at = |x: usize, y: usize| s[y * w + x];
            let dx = |x: usize, y: usize| {
                let (l, r, f) = super::gradients::taps(x, w);
                (at(r, y) - at(l, y)) * f
            };
            let dy = |x: usize, y: usize| {
                let (u, d, f) = super::gradients::taps(y, h);
                (at(x, d) - at(x, u)) * f
            };
            top = [at(x0, y0), at(x0 + 1, y0)];
            bot = [at(x0, y0 + 1), at(x0 + 1, y0 + 1)];
            gx = [
                [dx(x0, y0), dx(x0 + 1, y0)],
                [dx(x0, y0 + 1), dx(x0 + 1, y0 + 1)],
            ];
            gy = [
                [dy(x0, y0), dy(x0 + 1, y0)],
                [dy(x0, y0 + 1), dy(x0 + 1, y0 + 1)],
            ];
        }
        [
            weighted2(top, bot, c.fx, c.fy),
            weighted2(gx[0], gx[1], c.fx, c.fy),
            weighted2(gy[0], gy[1], c.fx, c.fy),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// The plane's value and gradients at any point, border cells included, are those of the
    /// 3-channel sampler of `value_gradients_into`'s buffer, bit for bit.
    #[test]
    fn value_gradient_samples_are_the_gradient_buffers() {
        for (w, h) in [(9usize, 7usize), (2, 2), (2, 5), (31, 3)] {
            let v: Vec<f32> = (0..w * h)
                .map(|i| (((i * 37) % 29) as f32 / 7.0).sin() + (i % w) as f32 * 0.1)
                .collect();
            let plane = super::super::Plane::from_vec(w, h, v).expect("sized");
            let mut buf = Vec::new();
            super::super::value_gradients_into(&plane, &mut buf, crate::Par::Seq);
            let s1 = Sampler::<1>::new(plane.as_slice(), w, h);
            let s3 = Sampler::<3>::new(&buf, w, h);
            for k in 0..400 {
                let x = (k as f32 * 0.173) % (w as f32 + 1.0) - 0.5;
                let y = (k as f32 * 0.291) % (h as f32 + 1.0) - 0.5;
                let (c1, c3) = (s1.cell(x, y), s3.cell(x, y));
                let (a, b) = (s1.sample_value_gradient(&c1), s3.sample_cell(&c3));
                assert_eq!(
                    a.map(f32::to_bits),
                    b.map(f32::to_bits),
                    "{w}×{h} at ({x}, {y})"
                );
            }
        }
    }

    fn image(h: usize, w: usize, ch: usize) -> Array3<f32> {
        Array3::from_shape_fn((h, w, ch), |(r, c, k)| {
            ((r * 7 + c * 13 + k * 5) % 17) as f32 / 16.0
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

    /// Points inside, on the border and outside, at fractions that are not dyadic.
    fn points(w: usize, h: usize) -> Vec<(f64, f64)> {
        let mut p = Vec::new();
        for i in 0..23 {
            for j in 0..19 {
                p.push((
                    -1.3 + (w as f64 + 2.0) * f64::from(i) / 22.0,
                    -0.7 + (h as f64 + 1.5) * f64::from(j) / 18.0,
                ));
            }
        }
        p.extend([(0.0, 0.0), ((w - 1) as f64, (h - 1) as f64)]);
        p
    }

    /// The slice samplers give the bits of the `ndarray` one, for contiguous and strided
    /// images and sizes down to one pixel.
    #[test]
    fn slice_samplers_match_sample_bilinear_bit_for_bit() {
        for (h, w) in [(1, 1), (1, 5), (6, 1), (9, 11)] {
            let img = image(h, w, 3);
            // A strided view of the same values: the ndarray path, no slice.
            let t = Array3::from_shape_fn((w, h, 3), |(c, r, k)| img[[r, c, k]]);
            let strided = t.view().permuted_axes([1, 0, 2]);
            assert!(strided.as_slice().is_none() || h == 1 || w == 1);
            let v = img.view();
            let px = Pixels::new(v);
            for (x, y) in points(w, h) {
                let (mut a, mut b, mut c) = ([9.0f32; 3], [9.0f32; 3], [9.0f32; 3]);
                let ia = sample_bilinear(&strided, x, y, &mut a);
                let ib = px.sample_into(x, y, &mut b);
                assert_eq!(ia, ib);
                assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "({x}, {y})");
                sample_bilinear_clamped(&strided, x, y, &mut a);
                px.sample_clamped_into(x, y, &mut c);
                let d = px.sample_clamped::<3>(x, y);
                assert_eq!(a.map(f32::to_bits), c.map(f32::to_bits), "({x}, {y})");
                assert_eq!(a.map(f32::to_bits), d.map(f32::to_bits), "({x}, {y})");
            }
        }
    }

    /// A bilinear sample of a bilinear function is that function (to rounding), in both
    /// arithmetics; texel centres are reproduced exactly by the weighted form.
    #[test]
    fn both_arithmetics_reproduce_a_bilinear_function() {
        let (h, w) = (7, 9);
        let f = |x: f64, y: f64| 0.1 + 0.03 * x + 0.05 * y + 0.002 * x * y;
        let img = Array3::from_shape_fn((h, w, 1), |(r, c, _)| f(c as f64, r as f64) as f32);
        let s = img.as_slice().expect("contiguous");
        let sm = Sampler::<1>::new(s, w, h);
        for (x, y) in points(w, h) {
            let (xc, yc) = (x.clamp(0.0, (w - 1) as f64), y.clamp(0.0, (h - 1) as f64));
            let mut a = [0.0f32];
            sample_bilinear_clamped(&img.view(), x, y, &mut a);
            let b = sm.sample_cell(&sm.cell(x as f32, y as f32))[0];
            let c = sample_first_clamped_f32(s, (w, h, 1), x as f32, y as f32);
            let want = f(xc, yc) as f32;
            assert!((a[0] - want).abs() < 1e-5, "lerp ({x}, {y})");
            assert!((b - want).abs() < 1e-5, "weighted ({x}, {y})");
            assert_eq!(b.to_bits(), c.to_bits());
        }
        for r in 0..h {
            for c in 0..w {
                let v = sm.sample_cell(&sm.cell(c as f32, r as f32))[0];
                assert_eq!(v.to_bits(), img[[r, c, 0]].to_bits(), "texel ({r}, {c})");
            }
        }
    }

    /// The sampler's cells, texel taps and the free functions are one arithmetic.
    #[test]
    fn sampler_variants_agree_bit_for_bit() {
        let (h, w) = (10, 13);
        let img = image(h, w, 4);
        let s = img.as_slice().expect("contiguous");
        let sm = Sampler::<4>::new(s, w, h);
        for (x, y) in points(w, h) {
            let (x, y) = (x as f32, y as f32);
            let c = sm.cell(x, y);
            let a = sm.sample_cell(&c);
            let t = (c.y0 as usize * w + c.x0 as usize) as u32;
            let b = sm.sample_texel(t, [1.0 - c.fx, c.fx, 1.0 - c.fy, c.fy]);
            let mut d = [0.0f32; 4];
            sample_clamped_f32(s, (w, h, 4), x, y, &mut d);
            assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits));
            assert_eq!(a.map(f32::to_bits), d.map(f32::to_bits));
            assert_eq!(a[0].to_bits(), sm.sample_first(&c).to_bits());
            assert_eq!(
                a[0].to_bits(),
                sample_first_clamped_f32(s, (w, h, 4), x, y).to_bits()
            );
        }
        assert!(Sampler::<4>::try_new(s, 1, h, "tiny").is_err());
        assert!(Sampler::<4>::try_new(&s[..10], w, h, "short").is_err());
    }
}
