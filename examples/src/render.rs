//! The animated GIF the examples write. (Free-viewpoint rendering itself is
//! `facecore::render`; side-by-side pictures are `facecore::image::side_by_side`.)

use std::path::Path;

use facecore::image::Image;

/// The shortest GIF frame delay browsers honour, centiseconds. Chrome, Firefox and Safari play
/// a delay of 0 or 1 cs as 10 cs, so a 59 fps sequence written with 1 cs per frame would crawl
/// at about 10 fps; with 2 cs a GIF plays at most 50 frames per second.
pub const GIF_MIN_DELAY_CS: u64 = 2;

/// What to do with the next frame of a sequence in an animated GIF (see [`GifClock`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GifStep {
    /// Keep the frame. The frame kept before it (if any) is shown for `previous_delay_cs`.
    Keep {
        /// Delay of the previously kept frame, centiseconds (at least [`GIF_MIN_DELAY_CS`]).
        previous_delay_cs: Option<u64>,
    },
    /// The frame would start less than [`GIF_MIN_DELAY_CS`] after the kept frame before it:
    /// it replaces that frame, which is dropped.
    Replace,
}

/// The GIF's clock: frame `k` of a sequence at `fps` falls at `round(100 k / fps)`
/// centiseconds; a frame less than [`GIF_MIN_DELAY_CS`] after the last kept frame replaces it
/// (frames are dropped down to at most 50 per second), and each kept frame shows until the
/// next one starts. So the GIF lasts as long as the sequence, at any frame rate, and no delay is
/// one browsers slow down.
#[derive(Debug, Clone)]
pub struct GifClock {
    fps: f64,
    pushed: usize,
    kept_start_cs: Option<u64>,
}

impl GifClock {
    /// A clock for a sequence at `fps` frames per second (positive).
    #[must_use]
    pub fn new(fps: f64) -> Self {
        GifClock {
            fps,
            pushed: 0,
            kept_start_cs: None,
        }
    }

    fn time_cs(&self, k: usize) -> u64 {
        (k as f64 * 100.0 / self.fps).round() as u64
    }

    /// The decision for the next frame of the sequence.
    pub fn push(&mut self) -> GifStep {
        let t = self.time_cs(self.pushed);
        self.pushed += 1;
        match self.kept_start_cs {
            Some(start) if t < start + GIF_MIN_DELAY_CS => GifStep::Replace,
            previous => {
                self.kept_start_cs = Some(t);
                GifStep::Keep {
                    previous_delay_cs: previous.map(|p| t - p),
                }
            }
        }
    }

    /// The delay of the last kept frame once the sequence ends (it shows until the
    /// sequence's end), or `None` when no frame was pushed.
    #[must_use]
    pub fn last_delay_cs(&self) -> Option<u64> {
        let end = self.time_cs(self.pushed);
        self.kept_start_cs
            .map(|start| end.saturating_sub(start).max(GIF_MIN_DELAY_CS))
    }
}

/// An animated GIF written frame by frame to a temporary file beside its destination and
/// renamed by [`GifWriter::finish`], so memory stays flat (one frame is held back until its
/// delay is known) and no partial file is left behind. Frames are timed by a [`GifClock`]:
/// above 50 fps frames are dropped, since browsers slow shorter delays down to about 10 fps.
pub struct GifWriter {
    enc: Option<image::codecs::gif::GifEncoder<std::io::BufWriter<std::fs::File>>>,
    tmp: std::path::PathBuf,
    path: std::path::PathBuf,
    clock: GifClock,
    pending: Option<image::RgbaImage>,
}

impl std::fmt::Debug for GifWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GifWriter")
            .field("path", &self.path)
            .field("clock", &self.clock)
            .finish()
    }
}

impl GifWriter {
    /// Starts a looping GIF of a sequence at `fps`.
    ///
    /// # Errors
    /// When `fps` is not positive, or the temporary file cannot be created.
    pub fn create(path: &Path, fps: f64) -> facecore::Result<GifWriter> {
        use image::codecs::gif::{GifEncoder, Repeat};
        if !(fps.is_finite() && fps > 0.0) {
            return Err(facecore::CoreError::InvalidParameter {
                name: "gif fps",
                message: format!("{fps} must be a positive frame rate"),
            });
        }
        let tmp = facecore::image::temp_path(path);
        let file = std::fs::File::create(&tmp).map_err(|source| facecore::CoreError::Io {
            path: tmp.clone(),
            source,
        })?;
        let mut enc = GifEncoder::new_with_speed(std::io::BufWriter::new(file), 20);
        enc.set_repeat(Repeat::Infinite)
            .map_err(|source| facecore::CoreError::Image {
                path: tmp.clone(),
                source,
            })?;
        Ok(GifWriter {
            enc: Some(enc),
            tmp,
            path: path.to_path_buf(),
            clock: GifClock::new(fps),
            pending: None,
        })
    }

    fn encode(&mut self, img: image::RgbaImage, delay_cs: u64) -> facecore::Result<()> {
        let delay = image::Delay::from_numer_denom_ms(10 * delay_cs as u32, 1);
        if let Some(enc) = self.enc.as_mut() {
            enc.encode_frame(image::Frame::from_parts(img, 0, 0, delay))
                .map_err(|source| facecore::CoreError::Image {
                    path: self.tmp.clone(),
                    source,
                })?;
        }
        Ok(())
    }

    /// Appends the next frame of the sequence (3-channel image), or drops it (see
    /// [`GifClock`]).
    ///
    /// # Errors
    /// When encoding fails.
    pub fn push(&mut self, f: &Image) -> facecore::Result<()> {
        let (h, w, _) = f.dim();
        let mut raw = Vec::new();
        facecore::image::rgba8_into(&f.view(), &mut raw);
        let img = image::RgbaImage::from_raw(w as u32, h as u32, raw).ok_or_else(|| {
            facecore::CoreError::InvalidParameter {
                name: "gif frame",
                message: "buffer size".into(),
            }
        })?;
        match self.clock.push() {
            GifStep::Replace => self.pending = Some(img),
            GifStep::Keep { previous_delay_cs } => {
                if let (Some(prev), Some(d)) = (self.pending.take(), previous_delay_cs) {
                    self.encode(prev, d)?;
                }
                self.pending = Some(img);
            }
        }
        Ok(())
    }

    /// Writes the last frame, finishes the file and moves it into place.
    ///
    /// # Errors
    /// When encoding, flushing or renaming fails.
    pub fn finish(mut self) -> facecore::Result<()> {
        if let (Some(last), Some(d)) = (self.pending.take(), self.clock.last_delay_cs()) {
            self.encode(last, d)?;
        }
        drop(self.enc.take());
        std::fs::rename(&self.tmp, &self.path).map_err(|source| facecore::CoreError::Io {
            path: self.path.clone(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The delays of the kept frames of `n` frames at `fps`.
    fn delays(fps: f64, n: usize) -> Vec<u64> {
        let mut clock = GifClock::new(fps);
        let mut out = Vec::new();
        for _ in 0..n {
            if let GifStep::Keep {
                previous_delay_cs: Some(d),
            } = clock.push()
            {
                out.push(d);
            }
        }
        out.extend(clock.last_delay_cs());
        out
    }

    #[test]
    fn gif_frames_are_dropped_to_honoured_delays_and_keep_real_time() {
        // 10 s at 59 fps (the paper's rate): no delay below 2 cs, at most 50 frames per second,
        // and the GIF lasts exactly 10 s.
        let d = delays(59.0, 590);
        assert!(d.iter().all(|&v| v >= GIF_MIN_DELAY_CS), "{d:?}");
        assert_eq!(d.iter().sum::<u64>(), 1000);
        assert!(d.len() <= 500 && d.len() >= 390, "{} frames kept", d.len());
        // 30 fps: every frame kept, 3 or 4 cs each, 10 s in all.
        let d = delays(30.0, 300);
        assert_eq!(d.len(), 300);
        assert!(d.iter().all(|&v| v == 3 || v == 4), "{d:?}");
        assert_eq!(d.iter().sum::<u64>(), 1000);
        // 100 fps: every other frame, 2 cs each.
        let d = delays(100.0, 1000);
        assert_eq!(d, vec![2; 500]);
        assert_eq!(delays(25.0, 0), Vec::<u64>::new());
    }
}
