//! Texture clips held in memory as 8-bit pixels, so playback never waits on a PNG decode.
//!
//! A 512² frame takes 0.75 MB packed (against 3 MB as `f32` and ~5 ms to decode from PNG);
//! [`PackedClip::frame`] widens it to an [`Image`] in a fraction of that. The frames sit behind
//! an [`Arc`], so cloning a clip (the schedule player and the hard-cut view each hold one) does
//! not copy them.

use std::sync::Arc;

use facecore::image::{Image, to_u8};
use facecore::{CoreError, FrameSource};

/// A texture clip packed into memory (3 channels, 8 bits).
#[derive(Debug, Clone, PartialEq)]
pub struct PackedClip {
    frames: Arc<Vec<Vec<u8>>>,
    width: usize,
    height: usize,
}

impl PackedClip {
    /// Packs every frame of `source` (3 channels; a 1-channel frame is spread to grey, extra
    /// channels are dropped).
    ///
    /// # Errors
    /// Reading a frame failed, or the frames differ in size ([`CoreError::ImageSize`]).
    pub fn pack(source: &impl FrameSource) -> facecore::Result<Self> {
        let mut frames = Vec::with_capacity(source.len());
        let (mut width, mut height) = (0, 0);
        for i in 0..source.len() {
            let img = source.frame(i)?;
            let (h, w, ch) = img.dim();
            if i == 0 {
                (width, height) = (w, h);
            } else if (w, h) != (width, height) {
                return Err(CoreError::ImageSize {
                    what: format!("frame {i} of a packed clip"),
                    expected_width: width,
                    expected_height: height,
                    found_width: w,
                    found_height: h,
                });
            }
            let mut px = Vec::with_capacity(w * h * 3);
            for r in 0..h {
                for c in 0..w {
                    for k in 0..3 {
                        px.push(to_u8(img[[r, c, k.min(ch - 1)]]));
                    }
                }
            }
            frames.push(px);
        }
        Ok(Self {
            frames: Arc::new(frames),
            width,
            height,
        })
    }

    /// Frame size `(width, height)`.
    #[must_use]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
}

impl FrameSource for PackedClip {
    fn len(&self) -> usize {
        self.frames.len()
    }

    fn frame(&self, i: usize) -> facecore::Result<Image> {
        let px = self.frames.get(i).ok_or_else(|| CoreError::Clip {
            message: format!(
                "frame {i} out of range (packed clip has {} frames)",
                self.frames.len()
            ),
        })?;
        let v: Vec<f32> = px.iter().map(|&b| f32::from(b) / 255.0).collect();
        Image::from_shape_vec((self.height, self.width, 3), v).map_err(|_| CoreError::Clip {
            message: format!("packed frame {i} has the wrong number of pixels"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_round_trips_8_bit_pixels_and_rejects_mixed_sizes() {
        let a = Image::from_shape_fn((4, 5, 3), |(r, c, k)| ((r * 15 + c * 3 + k) as f32) / 255.0);
        let clip = PackedClip::pack(&vec![a.clone(), a.clone()]).expect("test step");
        assert_eq!(clip.len(), 2);
        assert_eq!(clip.size(), (5, 4));
        let back = clip.frame(1).expect("test step");
        assert!(back.iter().zip(a.iter()).all(|(x, y)| (x - y).abs() < 1e-6));
        assert!(clip.frame(2).is_err());
        let b = Image::zeros((3, 5, 3));
        assert!(matches!(
            PackedClip::pack(&vec![a, b]),
            Err(CoreError::ImageSize { .. })
        ));
    }
}
