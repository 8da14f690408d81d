//! The transition API: register once, then blend each output frame of the window.
//!
//! Output frame at window step `k` (warp progress `p`, dissolve progress `τ`):
//!
//! ```text
//! out(x) = (1 − α(x)) · O(x + p·d(x))  +  α(x) · I(x + (1 − p)·e(x))
//! ```
//!
//! with `O` the outgoing frame (`FrameRecipe::primary`), `I` the incoming one
//! (`TransitionStep::incoming`), `d` the registration field (`T_first(x) ≈ T_last(x + d(x))`,
//! eq. 21), `e` its inverse (`e(x) = −d(x + e(x))`, computed once by fixed-point iteration) and
//! `α` the per-texel dissolve weight of [`crate::dissolve`]. At `p = 1` the outgoing frame is
//! carried onto the incoming geometry and the incoming frame is shown unwarped; at `p = 0` the
//! reverse; in between both meet at (to first order) the same intermediate geometry `x + p·d`.
//! Both fields are dense and precomputed, so a frame costs two bilinear samples per texel and
//! the blend. The blender holds the two fields and the speed map — memory bounded by the
//! texture size, never by a clip.

use facecore::{FrameSource, Image, TransitionStep};
use ndarray::{Array2, Array3};

use crate::dissolve::{DissolveConfig, WeightParams, check_progress, lerp_exact};
use crate::error::{BlendError, Result};
use crate::registration::{
    Registration, RegistrationConfig, RegistrationReport, check_inputs, register,
};
use crate::speed_map::{AutoSpeedConfig, SpeedMap};
use crate::warp::{check_field, contiguous, for_rows, inverse_field, sample_clamped, warp};

/// Configuration of a transition.
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionConfig {
    /// The registration (eq. 21).
    pub registration: RegistrationConfig,
    /// The cross-dissolve durations (§5.2).
    pub dissolve: DissolveConfig,
    /// Fixed-point iterations for the inverse field. Default 8.
    pub inverse_iterations: usize,
}

impl Default for TransitionConfig {
    fn default() -> Self {
        TransitionConfig {
            registration: RegistrationConfig::default(),
            dissolve: DissolveConfig::default(),
            inverse_iterations: 8,
        }
    }
}

/// One registered transition, ready to blend the frames of its window.
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionBlender {
    width: usize,
    height: usize,
    channels: usize,
    forward: Array3<f32>,
    inverse: Array3<f32>,
    speed: Array2<f32>,
    dissolve: DissolveConfig,
    registration: Option<Registration>,
}

impl TransitionBlender {
    /// Registers `from_ref` (`T_last`, [`facecore::Transition::from`]) onto `to_ref`
    /// (`T_first`, [`facecore::Transition::to`]) over the valid texels of `mask`, and keeps
    /// `speed` for the dissolve.
    ///
    /// # Errors
    /// [`BlendError::SizeMismatch`] / [`BlendError::ChannelMismatch`] for textures, mask or
    /// speed map of different sizes, [`BlendError::EmptyMask`], [`BlendError::InvalidParameter`]
    /// for a bad configuration (e.g. non-finite `λ`).
    pub fn new(
        from_ref: &Image,
        to_ref: &Image,
        mask: &Array2<bool>,
        speed: &SpeedMap,
        cfg: &TransitionConfig,
    ) -> Result<Self> {
        cfg.dissolve.validate()?;
        check_inputs(from_ref, to_ref, mask)?;
        let (h, w, ch) = from_ref.dim();
        check_speed(speed, w, h)?;
        let reg = register(from_ref, to_ref, mask, &cfg.registration)?;
        let forward = reg.field();
        let mut b = Self::from_field(forward, ch, speed, cfg)?;
        b.registration = Some(reg);
        Ok(b)
    }

    /// As [`TransitionBlender::new`] with the [automatic speed map](SpeedMap::automatic) of
    /// the registered pair (`from_ref` warped onto `to_ref`, against `to_ref`).
    ///
    /// # Errors
    /// As [`TransitionBlender::new`].
    pub fn with_automatic_speed(
        from_ref: &Image,
        to_ref: &Image,
        mask: &Array2<bool>,
        auto: &AutoSpeedConfig,
        cfg: &TransitionConfig,
    ) -> Result<Self> {
        cfg.dissolve.validate()?;
        check_inputs(from_ref, to_ref, mask)?;
        let (_, _, ch) = from_ref.dim();
        let reg = register(from_ref, to_ref, mask, &cfg.registration)?;
        let forward = reg.field();
        let warped = warp(from_ref, &forward, 1.0)?;
        let speed = SpeedMap::automatic(&warped, to_ref, mask, auto)?;
        let mut b = Self::from_field(forward, ch, &speed, cfg)?;
        b.registration = Some(reg);
        Ok(b)
    }

    /// A blender for a known field `d` (`(height, width, 2)`, texels) — e.g. a zero field for a
    /// plain anisotropic dissolve, or a registration computed elsewhere.
    ///
    /// # Errors
    /// Size mismatches between the field and the speed map, a bad configuration.
    pub fn from_field(
        field: Array3<f32>,
        channels: usize,
        speed: &SpeedMap,
        cfg: &TransitionConfig,
    ) -> Result<Self> {
        cfg.dissolve.validate()?;
        let (h, w, _) = field.dim();
        check_field(&field, w, h)?;
        check_speed(speed, w, h)?;
        if w < 2 || h < 2 {
            return Err(BlendError::param(
                "texture size",
                format!("{w}×{h}"),
                "at least 2×2 texels",
            ));
        }
        if let Some(v) = field.iter().find(|v| !v.is_finite()) {
            return Err(BlendError::param("displacement field", v, "must be finite"));
        }
        let inverse = inverse_field(&field, cfg.inverse_iterations)?;
        Ok(TransitionBlender {
            width: w,
            height: h,
            channels,
            forward: field,
            inverse,
            speed: speed.values().as_standard_layout().into_owned(),
            dissolve: cfg.dissolve,
            registration: None,
        })
    }

    /// The registration field `d` (`T_first(x) ≈ T_last(x + d(x))`).
    #[must_use]
    pub fn field(&self) -> &Array3<f32> {
        &self.forward
    }

    /// Its inverse `e`.
    #[must_use]
    pub fn inverse(&self) -> &Array3<f32> {
        &self.inverse
    }

    /// The registration (absent for [`TransitionBlender::from_field`]).
    #[must_use]
    pub fn registration(&self) -> Option<&Registration> {
        self.registration.as_ref()
    }

    /// The registration report (absent for [`TransitionBlender::from_field`]).
    #[must_use]
    pub fn report(&self) -> Option<&RegistrationReport> {
        self.registration.as_ref().map(|r| &r.report)
    }

    /// Texture size `(width, height)`.
    #[must_use]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn check_frame(&self, img: &Image, what: &str) -> Result<()> {
        let (h, w, ch) = img.dim();
        if (w, h) != (self.width, self.height) {
            return Err(BlendError::size(what, (self.width, self.height), (w, h)));
        }
        if ch != self.channels {
            return Err(BlendError::ChannelMismatch {
                what: what.into(),
                expected: self.channels,
                found: ch,
            });
        }
        Ok(())
    }

    /// Blends one output frame of the window into `out` (shape of the frames): `outgoing` is
    /// the recipe's primary frame, `incoming` its transition step's incoming frame.
    ///
    /// # Errors
    /// [`BlendError::SizeMismatch`] / [`BlendError::ChannelMismatch`] for frames of another
    /// shape, [`BlendError::InvalidStep`] for a progress outside `[0, 1]` or `step.len == 0`.
    pub fn blend_into(
        &self,
        outgoing: &Image,
        incoming: &Image,
        step: &TransitionStep,
        out: &mut Image,
    ) -> Result<()> {
        self.check_frame(outgoing, "outgoing frame")?;
        self.check_frame(incoming, "incoming frame")?;
        self.check_frame(out, "output frame")?;
        check_progress("warp progress", step.warp_progress)?;
        check_progress("dissolve progress", step.dissolve_progress)?;
        if step.len == 0 {
            return Err(BlendError::InvalidStep {
                message: "window length 0".into(),
            });
        }
        let wp = WeightParams::new(step.dissolve_progress, step.len, &self.dissolve);
        let p = step.warp_progress as f32;
        let q = 1.0 - p;
        let o = contiguous(outgoing);
        let i = contiguous(incoming);
        let fwd = self
            .forward
            .as_slice()
            .expect("owned fields are contiguous");
        let inv = self
            .inverse
            .as_slice()
            .expect("owned fields are contiguous");
        let sp = self.speed.as_slice().expect("standard layout");
        let (w, h, ch) = (self.width, self.height, self.channels);
        let out_s = out.as_slice_mut().ok_or_else(|| {
            BlendError::param("out", "non-contiguous", "pass a standard-layout array")
        })?;
        match ch {
            1 => for_rows(out_s, w, |r, row| {
                blend_row::<1>(r, row, w, h, &o, &i, fwd, inv, sp, p, q, &wp)
            }),
            3 => for_rows(out_s, w * 3, |r, row| {
                blend_row::<3>(r, row, w, h, &o, &i, fwd, inv, sp, p, q, &wp)
            }),
            4 => for_rows(out_s, w * 4, |r, row| {
                blend_row::<4>(r, row, w, h, &o, &i, fwd, inv, sp, p, q, &wp)
            }),
            _ => for_rows(out_s, w * ch, |r, row| {
                blend_row_dyn(r, row, w, h, ch, &o, &i, fwd, inv, sp, p, q, &wp);
            }),
        }
        Ok(())
    }

    /// Allocating twin of [`TransitionBlender::blend_into`].
    ///
    /// # Errors
    /// As [`TransitionBlender::blend_into`].
    pub fn blend(
        &self,
        outgoing: &Image,
        incoming: &Image,
        step: &TransitionStep,
    ) -> Result<Image> {
        let mut out = Array3::zeros((self.height, self.width, self.channels));
        self.blend_into(outgoing, incoming, step, &mut out)?;
        Ok(out)
    }

    /// Runs a whole window, reading one frame of each clip at a time: step `k` blends
    /// `outgoing.frame(outgoing_first + k)` with `incoming.frame(steps[k].incoming.frame)` and
    /// hands the result to `sink(k, frame)`. At most three frames are alive at once.
    ///
    /// # Errors
    /// [`BlendError::WindowTooLong`] when the window runs past the end of a clip; whatever
    /// reading a frame, blending or `sink` fails with.
    pub fn blend_window(
        &self,
        outgoing: &dyn FrameSource,
        outgoing_first: usize,
        incoming: &dyn FrameSource,
        steps: &[TransitionStep],
        mut sink: impl FnMut(usize, &Image) -> Result<()>,
    ) -> Result<()> {
        let len = steps.len();
        if outgoing_first + len > outgoing.len() {
            return Err(BlendError::WindowTooLong {
                window: len,
                which: "outgoing",
                clip_frames: outgoing.len().saturating_sub(outgoing_first),
            });
        }
        if let Some(last) = steps.iter().map(|s| s.incoming.frame).max() {
            if last >= incoming.len() {
                return Err(BlendError::WindowTooLong {
                    window: len,
                    which: "incoming",
                    clip_frames: incoming.len(),
                });
            }
        }
        let mut out = Array3::zeros((self.height, self.width, self.channels));
        for (k, step) in steps.iter().enumerate() {
            let o = outgoing.frame(outgoing_first + k)?;
            let i = incoming.frame(step.incoming.frame)?;
            self.blend_into(&o, &i, step, &mut out)?;
            sink(k, &out)?;
        }
        Ok(())
    }
}

fn check_speed(speed: &SpeedMap, w: usize, h: usize) -> Result<()> {
    if (speed.width(), speed.height()) != (w, h) {
        return Err(BlendError::size(
            "speed map",
            (w, h),
            (speed.width(), speed.height()),
        ));
    }
    Ok(())
}

#[inline(always)]
fn blend_row<const CH: usize>(
    r: usize,
    row: &mut [f32],
    w: usize,
    h: usize,
    o: &[f32],
    i: &[f32],
    fwd: &[f32],
    inv: &[f32],
    sp: &[f32],
    p: f32,
    q: f32,
    wp: &WeightParams,
) {
    let fr = &fwd[r * w * 2..(r + 1) * w * 2];
    let ir = &inv[r * w * 2..(r + 1) * w * 2];
    let sr = &sp[r * w..(r + 1) * w];
    let y = r as f32;
    let mut so = [0.0f32; CH];
    let mut si = [0.0f32; CH];
    for c in 0..w {
        let a = wp.alpha(sr[c]);
        let x = c as f32;
        if a < 1.0 {
            sample_clamped(
                o,
                w,
                h,
                CH,
                x + p * fr[2 * c],
                y + p * fr[2 * c + 1],
                &mut so,
            );
        }
        if a > 0.0 {
            sample_clamped(
                i,
                w,
                h,
                CH,
                x + q * ir[2 * c],
                y + q * ir[2 * c + 1],
                &mut si,
            );
        }
        let dst = &mut row[c * CH..(c + 1) * CH];
        for k in 0..CH {
            dst[k] = lerp_exact(so[k], si[k], a);
        }
    }
}

fn blend_row_dyn(
    r: usize,
    row: &mut [f32],
    w: usize,
    h: usize,
    ch: usize,
    o: &[f32],
    i: &[f32],
    fwd: &[f32],
    inv: &[f32],
    sp: &[f32],
    p: f32,
    q: f32,
    wp: &WeightParams,
) {
    let mut so = vec![0.0f32; ch];
    let mut si = vec![0.0f32; ch];
    for c in 0..w {
        let a = wp.alpha(sp[r * w + c]);
        let (x, y) = (c as f32, r as f32);
        let f = &fwd[(r * w + c) * 2..(r * w + c) * 2 + 2];
        let e = &inv[(r * w + c) * 2..(r * w + c) * 2 + 2];
        if a < 1.0 {
            sample_clamped(o, w, h, ch, x + p * f[0], y + p * f[1], &mut so);
        }
        if a > 0.0 {
            sample_clamped(i, w, h, ch, x + q * e[0], y + q * e[1], &mut si);
        }
        for k in 0..ch {
            row[c * ch + k] = lerp_exact(so[k], si[k], a);
        }
    }
}
