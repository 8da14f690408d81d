//! Images as `ndarray` arrays of `f32`, one-channel [`Plane`]s, their file I/O and the hot
//! kernels every stage uses (crates use these; they do not fork their own).
//!
//! | kernel | on | file |
//! |---|---|---|
//! | [`grey_into`] | image → plane | `grey.rs` |
//! | [`Sampler`] (`f32`, clamped), [`Pixels`] / [`sample_bilinear`] (`f64`) | slice, image | `sample.rs` |
//! | [`halve_box_into`], [`halve_gaussian_into`], [`PlanePyramid`] | plane | `pyramid.rs` |
//! | [`plane_gradients_into`], [`value_gradients_into`] | plane | `gradients.rs` |
//! | [`gaussian_blur_plane_into`] (box cascade at large σ) | plane | `blur.rs` |
//! | [`resize_into`] | image | `resize.rs` |
//!
//! Each plane kernel is the one implementation of its job: [`downsample2`], [`gradients`] and
//! [`gaussian_blur`] run it per channel of an image (allocating, for callers off the hot path).
//!
//! The multi-channel type stays `Array3<f32>` (the type every crate's signatures already
//! carry); [`Pixels`] and [`contiguous`] are the one place where it becomes a row-major slice
//! for the kernels (borrowed in standard layout, the layout every array here is allocated in).
//! The kernels write into caller-owned buffers (`*_into`) and take their parallelism as a
//! [`crate::Par`]; their results do not depend on it.
//!
//! An [`Image`] is an `Array3<f32>` of shape `(rows, columns, channels)`, values in `[0, 1]` as
//! stored in the file (sRGB-encoded; no stage here converts to linear light unless it says so).
//! Pixel `(row, col)` has its centre at the continuous coordinates `x = col`, `y = row`: the
//! OpenCV convention, origin at the centre of the top-left pixel (see the crate docs).
//!
//! File I/O goes through the `image` crate (PNG 8/16 bit, JPEG). Writes are atomic: the file is
//! written beside its destination under a temporary name and renamed, so a failed write never
//! leaves a partial file.

mod blur;
mod gradients;
mod grey;
mod io;
mod metrics;
mod montage;
mod plane;
mod pyramid;
mod resize;
mod sample;

pub use blur::{
    BOX_CASCADE_MIN_SIGMA, BOX_CASCADE_TOLERANCE, BOX_PASSES, gaussian_blur,
    gaussian_blur_plane_into, gaussian_kernel,
};
pub use gradients::{gradients, plane_gradients_into, value_gradients_into};
pub use grey::{LUMA, grey_into, to_grey};
pub use io::{
    decode_image, encode_png, header_dimensions, load_image, load_image_sized, load_rgb, save_png,
    temp_path, to_rgb, write_atomic,
};
pub use metrics::{mean_abs_change, psnr};
pub use montage::{side_by_side, stacked};
pub use plane::Plane;
pub use pyramid::{
    PYRAMID_MIN_SIDE, PYRAMID_SIGMA, PlanePyramid, downsample2, halve_box_into, halve_gaussian_into,
};
pub use resize::{resize_bilinear, resize_bilinear_into, resize_into};
pub(crate) use sample::bilinear_cell;
pub use sample::{
    Cell, Pixels, SAMPLER_MAX_SIDE, Sampler, contiguous, fits_sampler, floor_small,
    sample_bilinear, sample_bilinear_clamped, sample_clamped_f32, sample_first_clamped_f32,
};

use ndarray::{Array2, Array3, ArrayView3, Axis};

/// An image: rows × columns × channels, `f32` in `[0, 1]`.
pub type Image = Array3<f32>;

/// Bit depth of a written PNG.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BitDepth {
    /// 8 bits per channel.
    #[default]
    Eight,
    /// 16 bits per channel.
    Sixteen,
}

/// Width (columns) of an image.
#[must_use]
pub fn width(img: &ArrayView3<'_, f32>) -> usize {
    img.shape()[1]
}

/// Height (rows) of an image.
#[must_use]
pub fn height(img: &ArrayView3<'_, f32>) -> usize {
    img.shape()[0]
}

/// Quantises a value in `[0, 1]` to 8 bits (rounding, clamped).
#[must_use]
pub fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Writes `img` as 8-bit RGBA, row by row, into `out` (cleared first; opaque alpha): what a
/// GPU texture or an encoder takes. A one-channel image gives grey, the first three channels
/// of a wider one are used.
pub fn rgba8_into(img: &ArrayView3<'_, f32>, out: &mut Vec<u8>) {
    let (h, w, ch) = img.dim();
    out.clear();
    if ch == 0 {
        return;
    }
    out.reserve(w * h * 4);
    for r in 0..h {
        for c in 0..w {
            for k in 0..3 {
                out.push(to_u8(img[[r, c, k.min(ch - 1)]]));
            }
            out.push(255);
        }
    }
}

/// The `(width, height, channels)` of an image: the order of a [`crate::ShapeMismatch`], so
/// that a check reads `ShapeMismatch::check(what, (w, h, c), shape(&img.view()))?`.
#[must_use]
pub fn shape(img: &ArrayView3<'_, f32>) -> (usize, usize, usize) {
    let (h, w, c) = img.dim();
    (w, h, c)
}

/// `v` clamped to `[0, 1]` and rounded to the levels of `depth`, exactly as [`save_png`] stores
/// it: what a texture reads back as.
#[must_use]
pub fn quantise(v: f32, depth: BitDepth) -> f32 {
    let levels = match depth {
        BitDepth::Eight => f32::from(u8::MAX),
        BitDepth::Sixteen => f32::from(u16::MAX),
    };
    (v.clamp(0.0, 1.0) * levels).round() / levels
}

/// Runs a plane kernel `f(channel, outputs)` on each channel of `img` and stacks each of the
/// `N` outputs into an image (its size the kernel's output size, the channels `img`'s): how the
/// image-level wrappers share the plane kernels. An image without channels still runs `f`
/// once, on a zero plane, for the output size.
pub(crate) fn per_channel<const N: usize>(
    img: &ArrayView3<'_, f32>,
    mut f: impl FnMut(&Plane, &mut [Plane; N]),
) -> [Image; N] {
    let (h, w, ch) = img.dim();
    let mut planes: [Plane; N] = std::array::from_fn(|_| Plane::default());
    let mut out: [Image; N] = std::array::from_fn(|_| Image::zeros((0, 0, ch)));
    for k in 0..ch.max(1) {
        let src = if k < ch {
            Plane::from_array(&img.index_axis(Axis(2), k))
        } else {
            Plane::new(w, h)
        };
        f(&src, &mut planes);
        for (o, p) in out.iter_mut().zip(&planes) {
            if k == 0 {
                *o = Image::zeros((p.height(), p.width(), ch));
            }
            if k < ch {
                o.index_axis_mut(Axis(2), k).assign(&p.view());
            }
        }
    }
    out
}

/// Splits an image into its channel planes (convenience for per-channel processing).
#[must_use]
pub fn channel(img: &ArrayView3<'_, f32>, k: usize) -> Array2<f32> {
    img.index_axis(Axis(2), k).to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgba8_is_the_quantised_channels_with_opaque_alpha() {
        let mut img = Image::zeros((2, 3, 3));
        img[[1, 2, 0]] = 1.0;
        img[[1, 2, 1]] = 0.5;
        img[[0, 1, 2]] = 2.0; // clamped
        let mut out = vec![7u8; 5];
        rgba8_into(&img.view(), &mut out);
        assert_eq!(out.len(), 2 * 3 * 4);
        assert_eq!(&out[(3 + 2) * 4..(3 + 2) * 4 + 4], &[255, 128, 0, 255]);
        assert_eq!(&out[4..8], &[0, 0, 255, 255]);
        // One channel reads as grey.
        let grey = Image::from_elem((1, 1, 1), 0.5);
        rgba8_into(&grey.view(), &mut out);
        assert_eq!(out, vec![128, 128, 128, 255]);
    }
}
