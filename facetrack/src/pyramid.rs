//! Grey-level image pyramids in flat buffers, owned by the tracker and refilled per frame.
//!
//! Level `l + 1` is the 2 × 2 box mean of level `l` (an odd last row or column is dropped), so
//! that pixel `(r, c)` of level `l + 1` sits at `(2r + ½, 2c + ½)` of level `l`: exactly the
//! geometry of [`facecore::Camera::scaled`]`(0.5)`. Colour frames are converted with the
//! Rec. 601 weights of [`facecore::image::to_grey`].

use facecore::Image;

/// One grey image, row-major.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GreyImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixels, row-major.
    pub data: Vec<f32>,
}

impl GreyImage {
    /// Bilinear sample at continuous coordinates (pixel centres at integers); `None` outside
    /// `[0, w − 1] × [0, h − 1]`.
    #[inline]
    #[must_use]
    pub fn sample(&self, x: f64, y: f64) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f64 && y <= (self.height - 1) as f64)
        {
            return None;
        }
        let x0 = (x as usize).min(self.width.saturating_sub(2));
        let y0 = (y as usize).min(self.height.saturating_sub(2));
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        let i = y0 * self.width + x0;
        let x1 = usize::from(self.width > 1);
        let y1 = if self.height > 1 { self.width } else { 0 };
        let (a, b, c, d) = (
            self.data[i],
            self.data[i + x1],
            self.data[i + y1],
            self.data[i + y1 + x1],
        );
        let top = a + (b - a) * fx;
        let bot = c + (d - c) * fx;
        Some(top + (bot - top) * fy)
    }

    fn resize(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.data.resize(width * height, 0.0);
    }
}

/// A grey pyramid, finest level first.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GreyPyramid {
    /// The levels.
    pub levels: Vec<GreyImage>,
}

impl GreyPyramid {
    /// Fills the pyramid from a 1- or 3-channel image (any other count: the channel mean),
    /// reusing the buffers.
    pub fn fill(&mut self, img: &Image, levels: usize) {
        let (h, w, ch) = img.dim();
        self.levels.resize_with(levels.max(1), GreyImage::default);
        let l0 = &mut self.levels[0];
        l0.resize(w, h);
        match img.as_slice() {
            Some(s) if ch == 3 => {
                for (o, p) in l0.data.iter_mut().zip(s.chunks_exact(3)) {
                    *o = 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2];
                }
            }
            Some(s) if ch == 1 => l0.data.copy_from_slice(s),
            _ => {
                for r in 0..h {
                    for c in 0..w {
                        let v = if ch == 3 {
                            0.299 * img[[r, c, 0]] + 0.587 * img[[r, c, 1]] + 0.114 * img[[r, c, 2]]
                        } else {
                            (0..ch).map(|k| img[[r, c, k]]).sum::<f32>() / ch.max(1) as f32
                        };
                        l0.data[r * w + c] = v;
                    }
                }
            }
        }
        for l in 1..self.levels.len() {
            let (lo, hi) = self.levels.split_at_mut(l);
            let src = &lo[l - 1];
            let dst = &mut hi[0];
            let (w2, h2) = ((src.width / 2).max(1), (src.height / 2).max(1));
            dst.resize(w2, h2);
            if src.width >= 2 && src.height >= 2 {
                // The common case, without per-pixel clamping (vectorises).
                for (r, out) in dst.data.chunks_exact_mut(w2).enumerate() {
                    let a = &src.data[2 * r * src.width..][..2 * w2];
                    let b = &src.data[(2 * r + 1) * src.width..][..2 * w2];
                    for ((o, p), q) in out.iter_mut().zip(a.chunks_exact(2)).zip(b.chunks_exact(2))
                    {
                        *o = 0.25 * (p[0] + p[1] + q[0] + q[1]);
                    }
                }
                continue;
            }
            for r in 0..h2 {
                let r0 = (2 * r).min(src.height - 1);
                let r1 = (2 * r + 1).min(src.height - 1);
                let (a, b) = (&src.data[r0 * src.width..], &src.data[r1 * src.width..]);
                let out = &mut dst.data[r * w2..(r + 1) * w2];
                for (c, o) in out.iter_mut().enumerate() {
                    let c0 = (2 * c).min(src.width - 1);
                    let c1 = (2 * c + 1).min(src.width - 1);
                    *o = 0.25 * (a[c0] + a[c1] + b[c0] + b[c1]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use ndarray::Array3;

    #[test]
    fn a_linear_ramp_stays_linear_at_the_scaled_camera_geometry() {
        // I(x, y) = x + 2y at level 0; level 1 pixel (r, c) sits at (2c + ½, 2r + ½).
        let img = Array3::from_shape_fn((16, 20, 1), |(r, c, _)| (c + 2 * r) as f32);
        let mut p = GreyPyramid::default();
        p.fill(&img, 3);
        assert_eq!((p.levels[1].width, p.levels[1].height), (10, 8));
        assert_eq!((p.levels[2].width, p.levels[2].height), (5, 4));
        for r in 0..8 {
            for c in 0..10 {
                let want = (2.0 * c as f32 + 0.5) + 2.0 * (2.0 * r as f32 + 0.5);
                assert_relative_eq!(p.levels[1].data[r * 10 + c], want, epsilon = 1e-4);
            }
        }
        assert_relative_eq!(
            p.levels[0].sample(3.5, 2.25).unwrap_or(f32::NAN),
            8.0,
            epsilon = 1e-5
        );
        assert!(p.levels[0].sample(-0.1, 0.0).is_none());
        assert!(p.levels[0].sample(19.0, 15.0).is_some());
    }

    #[test]
    fn colour_uses_rec601_weights() {
        let img = Array3::from_shape_fn((2, 2, 3), |(_, _, k)| [1.0, 0.5, 0.0][k]);
        let mut p = GreyPyramid::default();
        p.fill(&img, 1);
        assert_relative_eq!(p.levels[0].data[3], 0.299 + 0.2935, epsilon = 1e-6);
    }
}
