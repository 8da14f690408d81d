//! Upper bounds on every size a user can ask for, checked before anything is allocated.
//!
//! A size option (texture size, render size, capture size, frame count) or an image header
//! beyond these bounds gets a [`CoreError::TooLarge`] that names the bound, instead of an abort
//! on allocation. The bounds are generous for the method (the paper's textures are 1024², its
//! cameras 1280×720 or so) and keep every single buffer well inside what a desktop can hold.
//!
//! | what                     | bound                                   |
//! |--------------------------|-----------------------------------------|
//! | image side (any image)   | [`MAX_IMAGE_SIDE`] = 16384 pixels       |
//! | image area (any image)   | [`MAX_IMAGE_PIXELS`] = 64 Mpixel        |
//! | texture size (square)    | [`MIN_TEXTURE_SIZE`] … [`MAX_TEXTURE_SIZE`] = 16 … 4096, and the memory estimate of [`texture_memory_bytes`] below what the machine has free |
//! | frame count              | [`MAX_FRAMES`] = 1 000 000              |

use crate::error::{CoreError, Result};

/// Largest width or height of any image read, rendered or captured, in pixels.
pub const MAX_IMAGE_SIDE: usize = 16_384;
/// Largest number of pixels of any image read, rendered or captured (64 Mpixel: an 8K frame
/// is 33 Mpixel).
pub const MAX_IMAGE_PIXELS: usize = 64 << 20;
/// Largest allocation the image decoder may make for one image, bytes: [`MAX_IMAGE_PIXELS`] at
/// 4 channels of 16 bits.
pub const MAX_DECODE_BYTES: u64 = (MAX_IMAGE_PIXELS as u64) * 8;
/// Smallest texture side, texels.
pub const MIN_TEXTURE_SIZE: usize = 16;
/// Largest texture side, texels.
pub const MAX_TEXTURE_SIZE: usize = 4096;
/// Largest number of frames of a capture or an output sequence.
pub const MAX_FRAMES: usize = 1_000_000;
/// Bytes per texel that texturing holds whatever the rig: the texel map, the labels, the
/// final and the previous texture, the Poisson system and its factor (the dominant part).
pub const TEXTURE_BYTES_PER_TEXEL: u64 = 160;
/// Bytes per texel and camera: one colour layer per camera (`3 × f32`) and its weights.
pub const TEXTURE_BYTES_PER_TEXEL_AND_CAMERA: u64 = 16;

/// Checks an image size (`what` names it in the error) against [`MAX_IMAGE_SIDE`] and
/// [`MAX_IMAGE_PIXELS`], and that neither side is zero.
///
/// # Errors
/// [`CoreError::TooLarge`] beyond a bound; [`CoreError::InvalidParameter`] for a zero side.
pub fn check_image_size(what: &str, width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(CoreError::InvalidParameter {
            name: "image size",
            message: format!("{what}: {width}×{height} has no pixels"),
        });
    }
    let side = width.max(height);
    if side > MAX_IMAGE_SIDE {
        return Err(CoreError::TooLarge {
            what: format!("{what}: side of {width}×{height}"),
            found: side as u64,
            limit: MAX_IMAGE_SIDE as u64,
        });
    }
    let pixels = width as u64 * height as u64;
    if pixels > MAX_IMAGE_PIXELS as u64 {
        return Err(CoreError::TooLarge {
            what: format!("{what}: pixels of {width}×{height}"),
            found: pixels,
            limit: MAX_IMAGE_PIXELS as u64,
        });
    }
    Ok(())
}

/// Checks a frame count (`what` names it) against `1..=MAX_FRAMES`.
///
/// # Errors
/// [`CoreError::TooLarge`] beyond [`MAX_FRAMES`]; [`CoreError::InvalidParameter`] for zero.
pub fn check_frame_count(what: &str, frames: usize) -> Result<()> {
    if frames == 0 {
        return Err(CoreError::InvalidParameter {
            name: "frame count",
            message: format!("{what}: at least one frame is needed"),
        });
    }
    if frames > MAX_FRAMES {
        return Err(CoreError::TooLarge {
            what: what.to_string(),
            found: frames as u64,
            limit: MAX_FRAMES as u64,
        });
    }
    Ok(())
}

/// Estimated peak memory in bytes of texturing at `size × size` texels with `cameras` cameras:
/// `size² · (TEXTURE_BYTES_PER_TEXEL + cameras · TEXTURE_BYTES_PER_TEXEL_AND_CAMERA)`.
#[must_use]
pub fn texture_memory_bytes(size: usize, cameras: usize) -> u64 {
    let texels = size as u64 * size as u64;
    texels.saturating_mul(
        TEXTURE_BYTES_PER_TEXEL
            .saturating_add((cameras as u64).saturating_mul(TEXTURE_BYTES_PER_TEXEL_AND_CAMERA)),
    )
}

/// Memory the system reports free for new allocations (`MemAvailable` of `/proc/meminfo`), in
/// bytes; `None` where that is not known.
#[must_use]
pub fn available_memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    parse_mem_available(&text)
}

fn parse_mem_available(text: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// Checks a texture size: within [`MIN_TEXTURE_SIZE`]`..=`[`MAX_TEXTURE_SIZE`], and its memory
/// estimate ([`texture_memory_bytes`]) below `available` bytes when that is known (pass
/// [`available_memory_bytes`]`()`).
///
/// # Errors
/// [`CoreError::InvalidParameter`] below the minimum; [`CoreError::TooLarge`] above the
/// maximum; [`CoreError::OutOfMemory`] when the estimate exceeds `available`.
pub fn check_texture_size(size: usize, cameras: usize, available: Option<u64>) -> Result<()> {
    if size < MIN_TEXTURE_SIZE {
        return Err(CoreError::InvalidParameter {
            name: "texture size",
            message: format!("{size} is below the minimum {MIN_TEXTURE_SIZE}"),
        });
    }
    if size > MAX_TEXTURE_SIZE {
        return Err(CoreError::TooLarge {
            what: "texture size".into(),
            found: size as u64,
            limit: MAX_TEXTURE_SIZE as u64,
        });
    }
    let needed = texture_memory_bytes(size, cameras);
    if let Some(free) = available {
        if needed > free {
            return Err(CoreError::OutOfMemory {
                what: format!("a {size}² texture with {cameras} cameras"),
                needed_mib: needed >> 20,
                available_mib: free >> 20,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_sizes_beyond_a_bound_are_refused_with_the_bound() {
        assert!(check_image_size("frame", 1280, 720).is_ok());
        assert!(check_image_size("frame", MAX_IMAGE_SIDE, 1).is_ok());
        for (w, h) in [(MAX_IMAGE_SIDE + 1, 1), (1, 100_000), (12_000, 12_000)] {
            match check_image_size("frame", w, h) {
                Err(CoreError::TooLarge { found, limit, .. }) => assert!(found > limit),
                other => panic!("{w}×{h}: {other:?}"),
            }
        }
        assert!(matches!(
            check_image_size("frame", 0, 10),
            Err(CoreError::InvalidParameter { .. })
        ));
    }

    #[test]
    fn texture_sizes_are_bounded_and_their_memory_estimated() {
        assert!(check_texture_size(512, 4, None).is_ok());
        assert!(matches!(
            check_texture_size(8192, 4, None),
            Err(CoreError::TooLarge { limit: 4096, .. })
        ));
        assert!(matches!(
            check_texture_size(8, 4, None),
            Err(CoreError::InvalidParameter { .. })
        ));
        // The estimate grows with the texel count and the cameras.
        let a = texture_memory_bytes(1024, 4);
        assert_eq!(texture_memory_bytes(2048, 4), 4 * a);
        assert!(texture_memory_bytes(1024, 8) > a);
        // With 1 GiB free, 4096² (several GiB) is refused, 512² accepted.
        let gib = 1u64 << 30;
        assert!(matches!(
            check_texture_size(4096, 4, Some(gib)),
            Err(CoreError::OutOfMemory { .. })
        ));
        assert!(check_texture_size(512, 4, Some(gib)).is_ok());
    }

    #[test]
    fn frame_counts_are_bounded() {
        assert!(check_frame_count("--frames", 1).is_ok());
        assert!(check_frame_count("--frames", 0).is_err());
        assert!(check_frame_count("--frames", MAX_FRAMES + 1).is_err());
    }

    #[test]
    fn mem_available_is_read_in_kib() {
        let text = "MemTotal: 100 kB\nMemAvailable:   2048 kB\n";
        assert_eq!(parse_mem_available(text), Some(2048 * 1024));
        assert_eq!(parse_mem_available("nothing"), None);
    }
}
