//! File I/O of images: PNG/JPEG decoding with the header checked first, PNG encoding, atomic
//! writes.

use std::path::Path;

use ndarray::Array3;

use super::{BitDepth, Image, to_u8};
use crate::error::{CoreError, Result, ShapeMismatch};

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
/// [`CoreError::Shape`] when the header disagrees with `expected`;
/// [`CoreError::TooLarge`] beyond the pixel bound; [`CoreError::Image`] when the data cannot be
/// decoded (truncated, corrupt, unknown format).
pub fn decode_image(
    bytes: &[u8],
    path: &Path,
    expected: Option<(usize, usize, &str)>,
) -> Result<Image> {
    let (w, h) = header_dimensions(bytes, path)?;
    if let Some((ew, eh, what)) = expected {
        // The size only: the header's channel count is not read, so one channel on each side.
        ShapeMismatch::check(what, (ew, eh, 1), (w, h, 1))?;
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
    let len = data.len();
    Array3::from_shape_vec((h, w, ch), data).map_err(|_| {
        ShapeMismatch::new(
            format!("{} (decoded buffer)", path.display()),
            (w, h, ch),
            (len, 1, 1),
        )
        .into()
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
/// [`CoreError::Shape`] naming `what` when the size differs; as [`load_image`].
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
