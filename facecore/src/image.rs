//! Images as `ndarray` arrays of `f32`, their file I/O and the filters every stage needs.
//!
//! An [`Image`] is an `Array3<f32>` of shape `(rows, columns, channels)`, values in `[0, 1]` as
//! stored in the file (sRGB-encoded; no stage here converts to linear light unless it says so).
//! Pixel `(row, col)` has its centre at the continuous coordinates `x = col`, `y = row`: the
//! OpenCV convention, origin at the centre of the top-left pixel (see the crate docs).
//!
//! File I/O goes through the `image` crate (PNG 8/16 bit, JPEG). Writes are atomic: the file is
//! written beside its destination under a temporary name and renamed, so a failed write never
//! leaves a partial file.

use std::path::Path;

use ndarray::{Array2, Array3, ArrayView3, Axis};

use crate::error::{CoreError, Result};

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

/// Width and height declared by an encoded image's header (PNG or JPEG), read without decoding
/// the pixels.
///
/// # Errors
/// [`CoreError::Image`] naming `path` when the format is unknown or the header is malformed.
pub fn header_dimensions(bytes: &[u8], path: &Path) -> Result<(usize, usize)> {
    let image_err = |source| CoreError::Image {
        path: path.to_path_buf(),
        source,
    };
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| CoreError::io(path, e))?;
    let (w, h) = reader.into_dimensions().map_err(image_err)?;
    Ok((w as usize, h as usize))
}

/// Decodes an encoded PNG or JPEG (8 or 16 bit) into an [`Image`] with 1 channel (grey) or 3
/// (colour); an alpha channel is dropped. The header is read first: its size is checked against
/// `expected` (when given) and against [`crate::limits::MAX_IMAGE_PIXELS`] before any pixel is
/// decoded, so a small file that declares a huge image costs nothing.
///
/// # Errors
/// [`CoreError::ImageSize`] when the header disagrees with `expected`;
/// [`CoreError::TooLarge`] beyond the pixel bound; [`CoreError::Image`] when the data cannot be
/// decoded (truncated, corrupt, unknown format).
pub fn decode_image(
    bytes: &[u8],
    path: &Path,
    expected: Option<(usize, usize, &str)>,
) -> Result<Image> {
    let (w, h) = header_dimensions(bytes, path)?;
    if let Some((ew, eh, what)) = expected {
        if (w, h) != (ew, eh) {
            return Err(CoreError::ImageSize {
                what: what.to_string(),
                expected_width: ew,
                expected_height: eh,
                found_width: w,
                found_height: h,
            });
        }
    }
    crate::limits::check_image_size(&path.display().to_string(), w, h)?;
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| CoreError::io(path, e))?;
    // A second guard inside the decoder: it refuses to allocate beyond the bound either way.
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(crate::limits::MAX_IMAGE_SIDE as u32);
    limits.max_image_height = Some(crate::limits::MAX_IMAGE_SIDE as u32);
    limits.max_alloc = Some(crate::limits::MAX_DECODE_BYTES);
    reader.limits(limits);
    let dynimg = reader.decode().map_err(|source| CoreError::Image {
        path: path.to_path_buf(),
        source,
    })?;
    let grey = !dynimg.color().has_color();
    let (w, h) = (dynimg.width() as usize, dynimg.height() as usize);
    let (data, ch): (Vec<f32>, usize) = if grey {
        let raw = dynimg.into_luma16().into_raw();
        (raw.into_iter().map(|v| f32::from(v) / 65535.0).collect(), 1)
    } else {
        let raw = dynimg.into_rgb16().into_raw();
        (raw.into_iter().map(|v| f32::from(v) / 65535.0).collect(), 3)
    };
    Array3::from_shape_vec((h, w, ch), data).map_err(|_| CoreError::ImageSize {
        what: format!("{} (decoded buffer)", path.display()),
        expected_width: w,
        expected_height: h,
        found_width: 0,
        found_height: 0,
    })
}

/// Reads a PNG or JPEG (8 or 16 bit) into an [`Image`] with 1 channel (grey) or 3 (colour);
/// an alpha channel is dropped. The header is checked before decoding (see [`decode_image`]).
///
/// # Errors
/// [`CoreError::Io`] when the file is missing; as [`decode_image`].
pub fn load_image(path: impl AsRef<Path>) -> Result<Image> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| CoreError::io(path, e))?;
    decode_image(&bytes, path, None)
}

/// Reads an image whose header must declare `width × height` (checked before decoding).
///
/// # Errors
/// [`CoreError::ImageSize`] naming `what` when the size differs; as [`load_image`].
pub fn load_image_sized(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    what: &str,
) -> Result<Image> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| CoreError::io(path, e))?;
    decode_image(&bytes, path, Some((width, height, what)))
}

/// Converts an image to 3 channels (grey is replicated).
#[must_use]
pub fn to_rgb(img: Image) -> Image {
    if img.shape()[2] == 3 {
        return img;
    }
    let (h, w) = (img.shape()[0], img.shape()[1]);
    Array3::from_shape_fn((h, w, 3), |(r, c, _)| img[[r, c, 0]])
}

/// Reads an image and converts it to 3 channels (grey is replicated).
///
/// # Errors
/// As [`load_image`].
pub fn load_rgb(path: impl AsRef<Path>) -> Result<Image> {
    Ok(to_rgb(load_image(path)?))
}

/// Writes `bytes` to `path` atomically: to a temporary file beside it, then renamed.
///
/// # Errors
/// [`CoreError::Io`] when the folder is not writable.
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    let path = path.as_ref();
    let tmp = temp_path(path);
    std::fs::write(&tmp, bytes).map_err(|e| CoreError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        CoreError::io(path, e)
    })
}

/// The temporary name used by atomic writes: `.<name>.tmp` in the same folder.
#[must_use]
pub fn temp_path(path: &Path) -> std::path::PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

/// Encodes an image as PNG bytes (1, 3 or 4 channels; values clamped to `[0, 1]`).
///
/// # Errors
/// [`CoreError::InvalidParameter`] for another channel count.
pub fn encode_png(img: &Image, depth: BitDepth) -> Result<Vec<u8>> {
    use image::{ExtendedColorType, ImageEncoder, codecs::png::PngEncoder};
    let (h, w, ch) = img.dim();
    let color = match (ch, depth) {
        (1, BitDepth::Eight) => ExtendedColorType::L8,
        (3, BitDepth::Eight) => ExtendedColorType::Rgb8,
        (4, BitDepth::Eight) => ExtendedColorType::Rgba8,
        (1, BitDepth::Sixteen) => ExtendedColorType::L16,
        (3, BitDepth::Sixteen) => ExtendedColorType::Rgb16,
        (4, BitDepth::Sixteen) => ExtendedColorType::Rgba16,
        _ => {
            return Err(CoreError::InvalidParameter {
                name: "channels",
                message: format!("a PNG holds 1, 3 or 4 channels, the image has {ch}"),
            });
        }
    };
    let raw: Vec<u8> = match depth {
        BitDepth::Eight => img.iter().map(|&v| to_u8(v)).collect(),
        BitDepth::Sixteen => img
            .iter()
            .flat_map(|&v| ((v.clamp(0.0, 1.0) * 65535.0).round() as u16).to_ne_bytes())
            .collect(),
    };
    let mut out = Vec::new();
    PngEncoder::new(&mut out)
        .write_image(&raw, w as u32, h as u32, color)
        .map_err(|source| CoreError::Image {
            path: "<png encoder>".into(),
            source,
        })?;
    Ok(out)
}

/// Writes an image as PNG, atomically.
///
/// # Errors
/// [`CoreError::Io`] when the file cannot be written; see [`encode_png`].
pub fn save_png(path: impl AsRef<Path>, img: &Image, depth: BitDepth) -> Result<()> {
    let bytes = encode_png(img, depth)?;
    write_atomic(path, &bytes)
}

/// Quantises a value in `[0, 1]` to 8 bits (rounding, clamped).
#[must_use]
pub fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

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
        let (ru, rd, sy) = match (r, h) {
            (_, 1) => (0, 0, 0.0),
            (0, _) => (0, 1, 1.0),
            (r, h) if r == h - 1 => (r - 1, r, 1.0),
            (r, _) => (r - 1, r + 1, 0.5),
        };
        for c in 0..w {
            let (cl, cr, sx) = match (c, w) {
                (_, 1) => (0, 0, 0.0),
                (0, _) => (0, 1, 1.0),
                (c, w) if c == w - 1 => (c - 1, c, 1.0),
                (c, _) => (c - 1, c + 1, 0.5),
            };
            for k in 0..ch {
                gx[[r, c, k]] = (img[[r, cr, k]] - img[[r, cl, k]]) * sx;
                gy[[r, c, k]] = (img[[rd, c, k]] - img[[ru, c, k]]) * sy;
            }
        }
    }
}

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

/// Separable Gaussian blur with replicated borders.
#[must_use]
pub fn gaussian_blur(img: &ArrayView3<'_, f32>, sigma: f64) -> Image {
    let mut out = Array3::<f32>::zeros(img.dim());
    let mut tmp = Array3::<f32>::zeros(img.dim());
    gaussian_blur_into(img, sigma, &mut tmp, &mut out);
    out
}

/// [`gaussian_blur`] into caller-owned buffers (`tmp` and `out` of the image's shape).
///
/// # Panics
/// When a buffer's shape differs from the image's.
pub fn gaussian_blur_into(img: &ArrayView3<'_, f32>, sigma: f64, tmp: &mut Image, out: &mut Image) {
    let (h, w, ch) = img.dim();
    assert_eq!(tmp.dim(), (h, w, ch), "blur buffer shape");
    assert_eq!(out.dim(), (h, w, ch), "blur buffer shape");
    let k = gaussian_kernel(sigma);
    let r = (k.len() / 2) as isize;
    // Horizontal pass.
    for y in 0..h {
        for x in 0..w {
            for c in 0..ch {
                let mut acc = 0.0f32;
                for (i, &kv) in k.iter().enumerate() {
                    let xx = (x as isize + i as isize - r).clamp(0, w as isize - 1) as usize;
                    acc += kv * img[[y, xx, c]];
                }
                tmp[[y, x, c]] = acc;
            }
        }
    }
    // Vertical pass.
    for y in 0..h {
        for x in 0..w {
            for c in 0..ch {
                let mut acc = 0.0f32;
                for (i, &kv) in k.iter().enumerate() {
                    let yy = (y as isize + i as isize - r).clamp(0, h as isize - 1) as usize;
                    acc += kv * tmp[[yy, x, c]];
                }
                out[[y, x, c]] = acc;
            }
        }
    }
}

/// Halves an image (each output pixel the mean of a 2×2 block after a σ = 1 blur); an odd last
/// row or column is dropped. Pixel `(r, c)` of the result sits at `(2r + 0.5, 2c + 0.5)` of the
/// input.
#[must_use]
pub fn downsample2(img: &ArrayView3<'_, f32>) -> Image {
    let blurred = gaussian_blur(img, 1.0);
    let (h, w, ch) = img.dim();
    let (h2, w2) = ((h / 2).max(1), (w / 2).max(1));
    Array3::from_shape_fn((h2, w2, ch), |(r, c, k)| {
        let r0 = (2 * r).min(h - 1);
        let r1 = (2 * r + 1).min(h - 1);
        let c0 = (2 * c).min(w - 1);
        let c1 = (2 * c + 1).min(w - 1);
        0.25 * (blurred[[r0, c0, k]]
            + blurred[[r0, c1, k]]
            + blurred[[r1, c0, k]]
            + blurred[[r1, c1, k]])
    })
}

/// Bilinear resize of `src` into `dst`, whose shape gives the output size (caller-owned
/// buffer; nothing is allocated for up to 4 channels).
///
/// Pixel centres are aligned, not corners: output pixel `(r, c)` of a `W'×H'` output samples
/// the input at `x = (c + ½)·W/W' − ½`, `y = (r + ½)·H/H' − ½` (pixel centres at integers,
/// see the module docs), clamped into the image, with [`sample_bilinear_clamped`]. So the
/// identity size returns the input exactly, a linear ramp stays the same linear ramp (away
/// from the clamped border when enlarging) and a constant stays constant. Downscaling by more
/// than 2 reads only two input pixels per axis and aliases: blur first where that matters.
///
/// # Errors
/// [`CoreError::InvalidParameter`] (`resize`) when `src` or `dst` has no pixels or their
/// channel counts differ.
pub fn resize_bilinear_into(src: &ArrayView3<'_, f32>, dst: &mut Image) -> Result<()> {
    let (sh, sw, ch) = src.dim();
    let (dh, dw, dch) = dst.dim();
    let bad = |message: String| {
        Err(CoreError::InvalidParameter {
            name: "resize",
            message,
        })
    };
    if sh == 0 || sw == 0 || ch == 0 || dh == 0 || dw == 0 {
        return bad(format!(
            "{sw}×{sh}×{ch} to {dw}×{dh}: both images need pixels and channels"
        ));
    }
    if dch != ch {
        return bad(format!(
            "the output has {dch} channels, the input {ch}: give the output the input's"
        ));
    }
    let (sx, sy) = (sw as f64 / dw as f64, sh as f64 / dh as f64);
    let mut stack = [0.0f32; 4];
    let mut heap = Vec::new();
    let px: &mut [f32] = if ch <= stack.len() {
        &mut stack[..ch]
    } else {
        heap.resize(ch, 0.0);
        &mut heap
    };
    for r in 0..dh {
        let y = (r as f64 + 0.5) * sy - 0.5;
        for c in 0..dw {
            let x = (c as f64 + 0.5) * sx - 0.5;
            sample_bilinear_clamped(src, x, y, px);
            for (k, &v) in px.iter().enumerate() {
                dst[[r, c, k]] = v;
            }
        }
    }
    Ok(())
}

/// Bilinear resize to `width × height` (allocating twin of [`resize_bilinear_into`]).
///
/// # Errors
/// As [`resize_bilinear_into`]; [`CoreError::InvalidParameter`] when the output size
/// overflows memory addressing.
pub fn resize_bilinear(src: &ArrayView3<'_, f32>, width: usize, height: usize) -> Result<Image> {
    let ch = src.shape()[2];
    if width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(ch))
        .is_none()
    {
        return Err(CoreError::InvalidParameter {
            name: "resize",
            message: format!("{width}×{height}×{ch} is too large"),
        });
    }
    let mut out = Array3::<f32>::zeros((height, width, ch));
    resize_bilinear_into(src, &mut out)?;
    Ok(out)
}

/// A Gaussian image pyramid: level 0 is the input, each further level half the size.
#[derive(Debug, Clone, PartialEq)]
pub struct Pyramid {
    /// The levels, finest first.
    pub levels: Vec<Image>,
}

impl Pyramid {
    /// Builds `levels` levels (at least 1; fewer when the image gets smaller than 8 pixels).
    #[must_use]
    pub fn new(img: &ArrayView3<'_, f32>, levels: usize) -> Self {
        let mut out = vec![img.to_owned()];
        while out.len() < levels.max(1) {
            let last = out.last().expect("pyramid has a level");
            if last.shape()[0] < 16 || last.shape()[1] < 16 {
                break;
            }
            let next = downsample2(&last.view());
            out.push(next);
        }
        Pyramid { levels: out }
    }

    /// The scale of level `l` relative to level 0 (`2^-l`).
    #[must_use]
    pub fn scale(level: usize) -> f64 {
        0.5f64.powi(level as i32)
    }

    /// Maps a level-0 pixel coordinate to level `l` (pixel centres at integers).
    #[must_use]
    pub fn to_level(coord: f64, level: usize) -> f64 {
        (coord + 0.5) * Self::scale(level) - 0.5
    }
}

/// Converts to one grey channel (Rec. 601 weights for 3 channels; the mean otherwise).
#[must_use]
pub fn to_grey(img: &ArrayView3<'_, f32>) -> Image {
    let (h, w, ch) = img.dim();
    if ch == 1 {
        return img.to_owned();
    }
    Array3::from_shape_fn((h, w, 1), |(r, c, _)| {
        if ch == 3 {
            0.299 * img[[r, c, 0]] + 0.587 * img[[r, c, 1]] + 0.114 * img[[r, c, 2]]
        } else {
            (0..ch).map(|k| img[[r, c, k]]).sum::<f32>() / ch as f32
        }
    })
}

/// Peak signal-to-noise ratio in dB of `a` against `b` (peak 1), over the pixels where `mask`
/// is true (all pixels without a mask). `f64::INFINITY` for identical images; `NaN` when the mask
/// is empty.
///
/// # Panics
/// When the shapes differ.
#[must_use]
pub fn psnr(a: &ArrayView3<'_, f32>, b: &ArrayView3<'_, f32>, mask: Option<&Array2<bool>>) -> f64 {
    assert_eq!(a.dim(), b.dim(), "psnr of images of different shapes");
    let mut se = 0.0f64;
    let mut n = 0usize;
    for ((r, c, k), &va) in a.indexed_iter() {
        if mask.is_some_and(|m| !m[[r, c]]) {
            continue;
        }
        let d = f64::from(va) - f64::from(b[[r, c, k]]);
        se += d * d;
        n += 1;
    }
    if n == 0 {
        return f64::NAN;
    }
    let mse = se / n as f64;
    if mse <= 0.0 {
        f64::INFINITY
    } else {
        10.0 * (1.0 / mse).log10()
    }
}

/// Checks an image's size and returns a typed error naming `what` otherwise.
///
/// # Errors
/// [`CoreError::ImageSize`] when the size differs.
pub fn check_size(
    img: &ArrayView3<'_, f32>,
    width: usize,
    height: usize,
    what: &str,
) -> Result<()> {
    if img.shape()[1] != width || img.shape()[0] != height {
        return Err(CoreError::ImageSize {
            what: what.to_string(),
            expected_width: width,
            expected_height: height,
            found_width: img.shape()[1],
            found_height: img.shape()[0],
        });
    }
    Ok(())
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

/// Mean absolute difference `(1 / Cn) Σ |a − b|` over the `n` pixels where `mask` is true and
/// all `C` channels (0 for an empty mask): the per-frame change of an image sequence, as the
/// crates score textures and transitions.
///
/// # Errors
/// [`CoreError::ImageSize`] when `b` or `mask` is not `a`'s size, [`CoreError::InvalidParameter`]
/// (`channels`) when `b` has other channels.
pub fn mean_abs_change(a: &Image, b: &Image, mask: &Array2<bool>) -> Result<f64> {
    let (h, w, ch) = a.dim();
    check_size(&b.view(), w, h, "second image of a change")?;
    let (mh, mw) = mask.dim();
    if (mh, mw) != (h, w) {
        return Err(CoreError::ImageSize {
            what: "mask of a change".into(),
            expected_width: w,
            expected_height: h,
            found_width: mw,
            found_height: mh,
        });
    }
    if b.dim().2 != ch {
        return Err(CoreError::InvalidParameter {
            name: "channels",
            message: format!("a change between images of {ch} and {} channels", b.dim().2),
        });
    }
    let (mut s, mut n) = (0.0f64, 0usize);
    for ((r, c), &m) in mask.indexed_iter() {
        if m {
            for k in 0..ch {
                s += f64::from((a[[r, c, k]] - b[[r, c, k]]).abs());
            }
            n += ch;
        }
    }
    Ok(if n == 0 { 0.0 } else { s / n as f64 })
}

/// Splits an image into its channel planes (convenience for per-channel processing).
#[must_use]
pub fn channel(img: &ArrayView3<'_, f32>, k: usize) -> Array2<f32> {
    img.index_axis(Axis(2), k).to_owned()
}

/// Images placed side by side (`vertical == false`) or stacked (`true`) with `gap` black
/// pixels between them, as RGB; a smaller image is padded with black, a grey one repeated
/// into the three channels.
fn montage(images: &[&Image], gap: usize, vertical: bool) -> Image {
    let (along, across) = if vertical { (0, 1) } else { (1, 0) };
    let cross = images.iter().map(|i| i.shape()[across]).max().unwrap_or(1);
    let total = images.iter().map(|i| i.shape()[along]).sum::<usize>()
        + gap * images.len().saturating_sub(1);
    let shape = if vertical {
        (total.max(1), cross, 3)
    } else {
        (cross, total.max(1), 3)
    };
    let mut out = Image::zeros(shape);
    let mut at = 0;
    for img in images {
        let (h, w, ch) = img.dim();
        let (r0, c0) = if vertical { (at, 0) } else { (0, at) };
        for r in 0..h {
            for c in 0..w {
                for k in 0..3 {
                    out[[r0 + r, c0 + c, k]] = img[[r, c, k.min(ch.max(1) - 1)]];
                }
            }
        }
        at += img.shape()[along] + gap;
    }
    out
}

/// Images side by side (left to right) with a black gap of `gap` pixels, as RGB; shorter
/// images are padded with black below.
#[must_use]
pub fn side_by_side(images: &[&Image], gap: usize) -> Image {
    montage(images, gap, false)
}

/// Images stacked (top to bottom) with a black gap of `gap` pixels, as RGB; narrower images
/// are padded with black on the right.
#[must_use]
pub fn stacked(images: &[&Image], gap: usize) -> Image {
    montage(images, gap, true)
}

#[cfg(test)]
mod montage_tests {
    #![allow(clippy::float_cmp)] // the pixels are copied, not computed
    use super::*;

    #[test]
    fn images_are_placed_with_gaps_and_padding() {
        let a = Image::from_elem((2, 3, 3), 0.5);
        let b = Image::from_elem((1, 2, 1), 0.25);
        let row = side_by_side(&[&a, &b], 1);
        assert_eq!(row.dim(), (2, 3 + 1 + 2, 3));
        assert_eq!(row[[1, 2, 2]], 0.5);
        assert_eq!(row[[0, 3, 0]], 0.0, "the gap is black");
        assert_eq!(row[[0, 5, 2]], 0.25, "grey repeated into every channel");
        assert_eq!(row[[1, 5, 0]], 0.0, "the shorter image padded below");
        let col = stacked(&[&a, &b], 2);
        assert_eq!(col.dim(), (2 + 2 + 1, 3, 3));
        assert_eq!(col[[4, 1, 1]], 0.25);
        assert_eq!(
            col[[4, 2, 1]],
            0.0,
            "the narrower image padded on the right"
        );
        assert_eq!(col[[3, 0, 0]], 0.0);
        assert_eq!(side_by_side(&[], 4).dim(), (1, 1, 3));
    }
}

#[cfg(test)]
mod resize_tests {
    use super::*;

    /// `a + b·x + d·y` at pixel coordinates `(x, y)`, per channel offset.
    fn ramp(x: f64, y: f64, k: usize) -> f32 {
        (0.1 + 0.013 * x + 0.007 * y + 0.2 * k as f64) as f32
    }

    fn ramp_image(w: usize, h: usize) -> Image {
        Array3::from_shape_fn((h, w, 3), |(r, c, k)| ramp(c as f64, r as f64, k))
    }

    /// The input coordinate of output index `i` (centres aligned), clamped into `[0, n − 1]`.
    fn source_coord(i: usize, n_in: usize, n_out: usize) -> f64 {
        ((i as f64 + 0.5) * n_in as f64 / n_out as f64 - 0.5).clamp(0.0, (n_in - 1) as f64)
    }

    #[test]
    fn a_linear_ramp_resizes_to_the_same_linear_ramp() {
        // Shrinking (40×30 → 16×12, ratio 2.5) and enlarging (10×8 → 25×21, a border clamped).
        for (sw, sh, dw, dh) in [(40, 30, 16, 12), (10, 8, 25, 21), (7, 5, 3, 9)] {
            let out = resize_bilinear(&ramp_image(sw, sh).view(), dw, dh).expect("resize");
            assert_eq!(out.dim(), (dh, dw, 3));
            for ((r, c, k), &v) in out.indexed_iter() {
                let expect = ramp(source_coord(c, sw, dw), source_coord(r, sh, dh), k);
                assert!(
                    (v - expect).abs() < 1e-5,
                    "{sw}×{sh}→{dw}×{dh} at ({r}, {c}, {k}): {v} against {expect}"
                );
            }
        }
    }

    #[test]
    fn a_constant_stays_constant_and_the_identity_size_is_the_identity() {
        let flat = Array3::from_elem((13, 17, 2), 0.37f32);
        for (w, h) in [(1, 1), (5, 40), (34, 26), (17, 13)] {
            let out = resize_bilinear(&flat.view(), w, h).expect("resize");
            assert!(out.iter().all(|&v| (v - 0.37).abs() < 1e-6), "{w}×{h}");
        }
        let img = Array3::from_shape_fn((9, 11, 5), |(r, c, k)| {
            ((r * 31 + c * 17 + k * 7) % 23) as f32 / 23.0
        });
        let mut out = Array3::<f32>::zeros((9, 11, 5));
        resize_bilinear_into(&img.view(), &mut out).expect("resize");
        // Every sample falls on a pixel centre; the last row and column are reached as the
        // far end of their interpolation interval, `a + (b − a)·1`, exact to an ulp.
        for (o, i) in out.iter().zip(img.iter()) {
            assert!(
                (o - i).abs() <= 1e-6,
                "identity size, 5 channels: {o} against {i}"
            );
        }
    }

    #[test]
    fn empty_images_and_channel_mismatches_are_refused() {
        let img = ramp_image(4, 4);
        let mut grey = Array3::<f32>::zeros((2, 2, 1));
        assert!(matches!(
            resize_bilinear_into(&img.view(), &mut grey),
            Err(CoreError::InvalidParameter { name: "resize", .. })
        ));
        assert!(resize_bilinear(&img.view(), 0, 3).is_err());
        assert!(resize_bilinear(&Array3::<f32>::zeros((0, 4, 3)).view(), 2, 2).is_err());
        assert!(resize_bilinear(&img.view(), usize::MAX, 2).is_err());
    }
}
