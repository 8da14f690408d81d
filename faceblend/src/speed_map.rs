//! Speed maps (§5.2): where the cross-dissolve runs fast (1: eyes, mouth) or slow (0: skin).
//!
//! The paper paints a binary texture-space map by hand and blurs it so the speed changes
//! gradually between regions. A [`SpeedMap`] is built from such a map (a PNG, an image or a
//! boolean mask), blurred with a Gaussian of `σ` texels, or — beyond the paper —
//! [automatically](SpeedMap::automatic) from where the two transition frames differ in fine
//! detail: `|HP(A) − HP(B)|` with `HP(I) = I − G_σhp * I` (grey), its local RMS over a
//! Gaussian window, thresholded into a binary map, blurred like a painted one.

use std::path::Path;

use facecore::image::{BitDepth, load_image, save_png, to_grey};
use facecore::{Image, Par};
use ndarray::{Array2, Array3};

use crate::error::{BlendError, Result, check_positive};
use crate::filters::{blur_plane, high_pass};

/// The paper's blur is not given; 15 texels at 1024² (as in `shared/peers/dissolve.py`)
/// makes a soft border of about ±30 texels.
pub const DEFAULT_SIGMA: f64 = 15.0;

/// Parameters of the automatic speed map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutoSpeedConfig {
    /// σ of the high-pass (texels): detail finer than about this differs "in fine detail".
    /// Default 2.
    pub high_pass_sigma: f64,
    /// σ of the window over which the high-pass difference's RMS is taken. Default 3.
    pub energy_sigma: f64,
    /// Local RMS of the high-pass difference (grey levels in `[0, 1]`) above which a texel is
    /// fast. Default 0.03.
    pub threshold: f64,
    /// σ of the final blur (texels). Default [`DEFAULT_SIGMA`].
    pub sigma: f64,
}

impl Default for AutoSpeedConfig {
    fn default() -> Self {
        AutoSpeedConfig {
            high_pass_sigma: 2.0,
            energy_sigma: 3.0,
            threshold: 0.03,
            sigma: DEFAULT_SIGMA,
        }
    }
}

/// A per-texel dissolve speed in `[0, 1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedMap {
    values: Array2<f32>,
}

impl SpeedMap {
    /// The same speed everywhere.
    ///
    /// # Errors
    /// [`BlendError::InvalidParameter`] when `speed` is not in `[0, 1]`.
    pub fn uniform(width: usize, height: usize, speed: f32) -> Result<Self> {
        if !(0.0..=1.0).contains(&speed) {
            return Err(BlendError::param("speed", speed, "must lie in [0, 1]"));
        }
        Ok(SpeedMap {
            values: Array2::from_elem((height, width), speed),
        })
    }

    /// Speeds as given (no blur), rows × columns.
    ///
    /// # Errors
    /// [`BlendError::InvalidParameter`] for a value outside `[0, 1]` or not finite.
    pub fn from_values(values: Array2<f32>) -> Result<Self> {
        if let Some(v) = values.iter().find(|v| !(0.0..=1.0).contains(*v)) {
            return Err(BlendError::param(
                "speed value",
                v,
                "speeds must lie in [0, 1]",
            ));
        }
        Ok(SpeedMap { values })
    }

    /// The blurred binary `mask` (true = fast); the blur runs with `par` ([`blur_plane`]).
    ///
    /// # Errors
    /// [`BlendError::InvalidParameter`] for a negative or non-finite `sigma`.
    pub fn from_mask(mask: &Array2<bool>, sigma: f64, par: Par) -> Result<Self> {
        check_positive("sigma", sigma, true)?;
        let plane = mask.mapv(|m| if m { 1.0f32 } else { 0.0 });
        Ok(Self::blurred(&plane, sigma, par))
    }

    /// `plane` blurred with `σ = sigma` and clamped into `[0, 1]`.
    fn blurred(plane: &Array2<f32>, sigma: f64, par: Par) -> Self {
        SpeedMap {
            values: blur_plane(plane, sigma, par).mapv(|v| v.clamp(0.0, 1.0)),
        }
    }

    /// The blurred image (1 channel, or 3 channels converted to grey; values are used as
    /// speeds, so a binary map gives 0 and 1); the blur runs with `par` ([`blur_plane`]).
    ///
    /// # Errors
    /// [`BlendError::Shape`] for another channel count, bad `sigma`.
    pub fn from_image(img: &Image, sigma: f64, par: Par) -> Result<Self> {
        check_positive("sigma", sigma, true)?;
        let ch = img.dim().2;
        if ch != 1 && ch != 3 {
            return Err(BlendError::channels(
                "speed map image (use 1 grey or 3 colour channels)",
                (img.dim().1, img.dim().0),
                1,
                ch,
            ));
        }
        let grey = to_grey(&img.view());
        let plane = grey
            .index_axis(ndarray::Axis(2), 0)
            .mapv(|v| v.clamp(0.0, 1.0));
        Ok(Self::blurred(&plane, sigma, par))
    }

    /// Reads a painted map from a PNG (white = fast) that must be `width × height`, and
    /// blurs it with `par` ([`SpeedMap::from_image`]).
    ///
    /// # Errors
    /// [`BlendError::Core`] when the file cannot be read, [`BlendError::Shape`] when it
    /// is not the texture's size, [`BlendError::Shape`] as [`SpeedMap::from_image`].
    pub fn from_png(
        path: impl AsRef<Path>,
        width: usize,
        height: usize,
        sigma: f64,
        par: Par,
    ) -> Result<Self> {
        let path = path.as_ref();
        let img = load_image(path)?;
        let (h, w, _) = img.dim();
        if (w, h) != (width, height) {
            return Err(BlendError::size(
                format!("speed map {}", path.display()),
                (width, height),
                (w, h),
            ));
        }
        Self::from_image(&img, sigma, par)
    }

    /// The automatic map from two (registered) transition frames `a`, `b`: fast where they
    /// differ in fine detail inside `mask` (see the module docs); its blurs run with `par`
    /// ([`blur_plane`]).
    ///
    /// # Errors
    /// Size or channel mismatches, bad parameters.
    pub fn automatic(
        a: &Image,
        b: &Image,
        mask: &Array2<bool>,
        cfg: &AutoSpeedConfig,
        par: Par,
    ) -> Result<Self> {
        check_positive("high_pass_sigma", cfg.high_pass_sigma, false)?;
        check_positive("energy_sigma", cfg.energy_sigma, true)?;
        check_positive("threshold", cfg.threshold, true)?;
        check_positive("sigma", cfg.sigma, true)?;
        let (h, w, ch) = a.dim();
        let (hb, wb, cb) = b.dim();
        if (hb, wb) != (h, w) {
            return Err(BlendError::size(
                "second transition frame",
                (w, h),
                (wb, hb),
            ));
        }
        if cb != ch {
            return Err(BlendError::channels(
                "second transition frame",
                (w, h),
                ch,
                cb,
            ));
        }
        if mask.dim() != (h, w) {
            return Err(BlendError::size(
                "validity mask",
                (w, h),
                (mask.dim().1, mask.dim().0),
            ));
        }
        let plane = |img: &Image| -> Array2<f32> {
            to_grey(&img.view())
                .index_axis(ndarray::Axis(2), 0)
                .to_owned()
        };
        let ha = high_pass(&plane(a), cfg.high_pass_sigma, par);
        let hb = high_pass(&plane(b), cfg.high_pass_sigma, par);
        let d2 = (&ha - &hb).mapv(|v| v * v);
        let energy = blur_plane(&d2, cfg.energy_sigma, par);
        let thr2 = (cfg.threshold * cfg.threshold) as f32;
        let mut binary = Array2::<bool>::from_elem((h, w), false);
        for ((r, c), e) in energy.indexed_iter() {
            binary[[r, c]] = mask[[r, c]] && *e > thr2;
        }
        Self::from_mask(&binary, cfg.sigma, par)
    }

    /// The speeds, rows × columns.
    #[must_use]
    pub fn values(&self) -> &Array2<f32> {
        &self.values
    }

    /// Width in texels.
    #[must_use]
    pub fn width(&self) -> usize {
        self.values.dim().1
    }

    /// Height in texels.
    #[must_use]
    pub fn height(&self) -> usize {
        self.values.dim().0
    }

    /// The map as a one-channel image.
    #[must_use]
    pub fn to_image(&self) -> Image {
        let (h, w) = self.values.dim();
        Array3::from_shape_fn((h, w, 1), |(r, c, _)| self.values[[r, c]])
    }

    /// Writes the map as a 16-bit grey PNG (atomically).
    ///
    /// # Errors
    /// [`BlendError::Core`] when the file cannot be written.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<()> {
        Ok(save_png(path, &self.to_image(), BitDepth::Sixteen)?)
    }
}
