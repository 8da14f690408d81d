//! Texture clips kept in memory as decoded 8-bit texels, so playback never waits on a PNG
//! decode and a view can be rendered from a clip frame without widening it to `f32`.
//!
//! A 1024² frame takes 3 MB packed (against 12 MB as `f32` and tens of milliseconds to decode
//! from PNG). [`PackedClip::frame`] widens a frame to an [`Image`] (texel `b` reads as
//! `b / 255`, the value a PNG decode gives); [`FrameTexels::texels`] lends the 8-bit frame
//! itself to [`facecore::render::Renderer::render_texels_into`], which reads only the texels
//! the view samples. The frames sit behind an [`Arc`], so cloning a clip does not copy them.

use std::sync::Arc;

use facecore::image::to_u8;
use facecore::{CoreError, FrameSource, Image, Par, Texels, TextureClip};

/// A frame source whose frames may also be lent as [`Texels`] without a copy.
pub trait FrameTexels: FrameSource {
    /// Frame `i` as texels, when the source holds it decoded; `None` when the frame must be
    /// read with [`FrameSource::frame`] (the default).
    fn texels(&self, i: usize) -> Option<Texels<'_>> {
        let _ = i;
        None
    }
}

impl FrameTexels for TextureClip {}

impl FrameTexels for Vec<Image> {
    fn texels(&self, i: usize) -> Option<Texels<'_>> {
        self.get(i).map(|img| Texels::F32(img.view()))
    }
}

/// A texture clip decoded into memory: 3 channels, 8 bits.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedClip {
    frames: Arc<Vec<Vec<u8>>>,
    width: usize,
    height: usize,
    /// The parallelism of [`PackedClip::frame`]'s widening.
    par: Par,
}

impl PackedClip {
    /// Packs every frame of `source` (3 channels; a 1-channel frame is spread to grey, extra
    /// channels are dropped), rounding each value to the nearest of 256 levels.
    ///
    /// # Errors
    /// Reading a frame failed; the frames differ in size ([`CoreError::Shape`]); a frame
    /// has no channel ([`CoreError::InvalidParameter`]).
    pub fn pack(source: &impl FrameSource) -> facecore::Result<Self> {
        let mut frames = Vec::with_capacity(source.len());
        let (mut width, mut height) = (0, 0);
        for i in 0..source.len() {
            let img = source.frame(i)?;
            let (h, w, ch) = img.dim();
            if ch == 0 {
                return Err(CoreError::InvalidParameter {
                    name: "packed clip",
                    message: format!("frame {i} has no channel: give RGB or grey frames"),
                });
            }
            if i == 0 {
                (width, height) = (w, h);
            } else if (w, h) != (width, height) {
                return Err(facecore::ShapeMismatch::new(
                    format!("frame {i} of a packed clip (against frame 0)"),
                    (width, height, ch),
                    (w, h, ch),
                )
                .into());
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
            par: Par::Rayon,
        })
    }

    /// This clip with [`FrameSource::frame`] widening its frames with `par`: in bands of rows
    /// on rayon's pool with [`Par::Rayon`] (the default of [`PackedClip::pack`]), on the
    /// caller's thread with [`Par::Seq`]; the same values either way.
    #[must_use]
    pub fn with_par(mut self, par: Par) -> Self {
        self.par = par;
        self
    }

    /// Frame size `(width, height)`.
    #[must_use]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The 8-bit texels of frame `i` (row-major, 3 channels), if present.
    #[must_use]
    pub fn bytes(&self, i: usize) -> Option<&[u8]> {
        self.frames.get(i).map(Vec::as_slice)
    }
}

impl FrameSource for PackedClip {
    fn len(&self) -> usize {
        self.frames.len()
    }

    fn frame(&self, i: usize) -> facecore::Result<Image> {
        let mut out = Image::zeros((0, 0, 0));
        self.frame_into(i, &mut out)?;
        Ok(out)
    }

    /// Widens frame `i` into `out`, in `out`'s buffer when it has the frame's shape.
    fn frame_into(&self, i: usize, out: &mut Image) -> facecore::Result<()> {
        let px = self.frames.get(i).ok_or_else(|| CoreError::Clip {
            message: format!(
                "frame {i} out of range (packed clip has {} frames)",
                self.frames.len()
            ),
        })?;
        let shape = (self.height, self.width, 3);
        if out.dim() != shape || !out.is_standard_layout() {
            *out = Image::zeros(shape);
        }
        let v = out.as_slice_mut().ok_or_else(|| CoreError::Clip {
            message: format!("packed frame {i}: the output buffer is not contiguous"),
        })?;
        // Widened in bands of rows with the clip's parallelism (each value on its own: the same
        // bits on any thread count); a player widens two frames a tick inside a transition.
        let row = self.width * 3;
        facecore::par::for_rows(self.par, v, row, |r, out| {
            for (o, &b) in out.iter_mut().zip(&px[r * row..]) {
                *o = f32::from(b) / 255.0;
            }
        });
        Ok(())
    }
}

impl FrameTexels for PackedClip {
    fn texels(&self, i: usize) -> Option<Texels<'_>> {
        self.bytes(i).map(|data| Texels::U8 {
            data,
            width: self.width,
            height: self.height,
            channels: 3,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_round_trips_8_bit_pixels_lends_them_and_rejects_mixed_sizes() {
        let a = Image::from_shape_fn((4, 5, 3), |(r, c, k)| ((r * 15 + c * 3 + k) as f32) / 255.0);
        let clip = PackedClip::pack(&vec![a.clone(), a.clone()]).expect("test step");
        assert_eq!(clip.len(), 2);
        assert_eq!(clip.size(), (5, 4));
        let back = clip.frame(1).expect("test step");
        assert!(back.iter().zip(a.iter()).all(|(x, y)| (x - y).abs() < 1e-6));
        // The lent texels are the frame's, in the same order.
        let Some(Texels::U8 {
            data,
            width: 5,
            height: 4,
            channels: 3,
        }) = clip.texels(1)
        else {
            panic!("a packed clip lends its frames");
        };
        assert!(
            data.iter()
                .zip(back.iter())
                .all(|(&b, &v)| (f32::from(b) / 255.0).to_bits() == v.to_bits())
        );
        assert!(clip.frame(2).is_err());
        assert!(clip.texels(2).is_none());
        // Into a buffer of another shape, then into the same buffer again: the frame's bits.
        let mut buf = Image::zeros((2, 2, 1));
        for i in [0, 1] {
            clip.frame_into(i, &mut buf).expect("test step");
            assert_eq!(buf, clip.frame(i).expect("test step"));
        }
        let b = Image::zeros((3, 5, 3));
        assert!(matches!(
            PackedClip::pack(&vec![a, b]),
            Err(CoreError::Shape(facecore::ShapeMismatch {
                expected: (5, 4, 3),
                found: (5, 3, 3),
                ..
            }))
        ));
    }
}
