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
//! Both fields are dense and precomputed, so a frame costs at most two bilinear samples per
//! texel and the blend. The per-texel part of the dissolve schedule, `1 / D(s)`, is computed
//! once, so a texel's weight is a multiply-add and a clamp; a texel whose dissolve has not
//! started (α = 0) or has finished (α = 1) samples one frame only; and only the texels of the
//! validity mask (dilated by [`WARP_MARGIN`]) are warped — outside it a texture holds filler,
//! which is dissolved in place ([`TransitionBlender::from_field`] has no mask and warps every
//! texel). With [`TransitionConfig::par`] = [`Par::Rayon`] bands of rows run on rayon's pool;
//! each output texel is computed the same way whatever the thread count. On x86-64 processors
//! with AVX2 (detected at run time), 3- and 4-channel frames take AVX2 taps that sample both
//! frames in one 256-bit vector and give the portable kernel's output bit for bit. The blender holds the two fields, the speed
//! map and the schedule — memory bounded by the texture size, never by a clip.

use facecore::par::for_rows;
use facecore::{FrameSource, Image, Par, TexelFootprint, TransitionStep};
use ndarray::{Array2, Array3};

use crate::dissolve::{
    DissolveConfig, Schedule, WeightParams, check_progress, inverse_duration, lerp_exact,
};
use crate::error::{BlendError, Result};
use crate::registration::{
    Registration, RegistrationConfig, RegistrationReport, check_inputs, register,
};
use crate::speed_map::{AutoSpeedConfig, SpeedMap};
use crate::taps::{Cell, Portable, Taps};
use crate::warp::{check_field, inverse_field, warp};
use facecore::image::{Sampler, contiguous, fits_sampler, sample_clamped_f32};

/// Configuration of a transition.
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionConfig {
    /// The registration (eq. 21).
    pub registration: RegistrationConfig,
    /// The cross-dissolve durations (§5.2).
    pub dissolve: DissolveConfig,
    /// Fixed-point iterations for the inverse field. Default 8.
    pub inverse_iterations: usize,
    /// Whether a [`TransitionBlender`] built with this configuration computes its fields (the
    /// dense field, its inverse, the automatic speed map) and blends its frames in bands of
    /// rows on rayon's pool; every frame is the same bit for bit either way. The registration
    /// has its own, [`RegistrationConfig::par`] ([`TransitionConfig::with_par`] sets this one,
    /// the registration's and the dissolve's).
    /// Default [`Par::Rayon`] (serial without the crate's `rayon` feature).
    pub par: Par,
}

impl Default for TransitionConfig {
    fn default() -> Self {
        TransitionConfig {
            registration: RegistrationConfig::default(),
            dissolve: DissolveConfig::default(),
            inverse_iterations: 8,
            par: Par::Rayon,
        }
    }
}

impl TransitionConfig {
    /// This configuration with `par` for every kernel: the blender's
    /// ([`TransitionConfig::par`]), the registration's ([`RegistrationConfig::par`]) and
    /// [`crate::dissolve_into`]'s ([`DissolveConfig::par`]).
    #[must_use]
    pub fn with_par(mut self, par: Par) -> Self {
        self.par = par;
        self.registration.par = par;
        self.dissolve.par = par;
        self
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
    /// `1 / D(s)` per texel (row-major), the frame-independent part of the dissolve.
    inv_duration: Vec<f32>,
    /// Per row, the column ranges `[c0, c1)` that are warped: the validity mask dilated by
    /// [`WARP_MARGIN`] (every texel for [`TransitionBlender::from_field`]).
    runs: Vec<Vec<(usize, usize)>>,
    dissolve: DissolveConfig,
    /// The parallelism of the blends ([`TransitionConfig::par`]).
    par: Par,
    registration: Option<Registration>,
    /// Which kernel blends: set by the tests that check the specialised kernels against the
    /// reference.
    kernel: Kernel,
}

/// The blend kernels, fastest first; all give the same output bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kernel {
    /// The channel-specialised block kernel, with AVX2 taps where the processor has them.
    Best,
    /// The channel-specialised block kernel with portable taps (what `Best` is on a processor
    /// without AVX2).
    #[cfg(test)]
    Portable,
    /// The per-channel reference kernel (`blend_row_dyn`).
    Reference,
}

/// Texels this far outside the validity mask are still warped, so a bilinear texture lookup at
/// the border of the valid region (rendering) sees warped neighbours only. Farther out the
/// texture holds filler, and the blender dissolves it without warping (no samples).
pub const WARP_MARGIN: usize = 2;

/// Per row, the column ranges where `mask` dilated by `margin` (a square) is true.
fn mask_runs(mask: &Array2<bool>, margin: usize) -> Vec<Vec<(usize, usize)>> {
    let (h, w) = mask.dim();
    // Horizontal dilation of each row, then vertical.
    let mut hd = vec![false; h * w];
    for r in 0..h {
        for c in 0..w {
            if mask[[r, c]] {
                let (a, b) = (c.saturating_sub(margin), (c + margin).min(w - 1));
                hd[r * w + a..=r * w + b].iter_mut().for_each(|v| *v = true);
            }
        }
    }
    (0..h)
        .map(|r| {
            let (r0, r1) = (r.saturating_sub(margin), (r + margin).min(h - 1));
            let mut runs = Vec::new();
            let mut start: Option<usize> = None;
            for c in 0..w {
                let on = (r0..=r1).any(|rr| hd[rr * w + c]);
                match (on, start) {
                    (true, None) => start = Some(c),
                    (false, Some(c0)) => {
                        runs.push((c0, c));
                        start = None;
                    }
                    _ => {}
                }
            }
            if let Some(c0) = start {
                runs.push((c0, w));
            }
            runs
        })
        .collect()
}

impl TransitionBlender {
    /// Registers `from_ref` (`T_last`, [`facecore::Transition::from`]) onto `to_ref`
    /// (`T_first`, [`facecore::Transition::to`]) over the valid texels of `mask`, and keeps
    /// `speed` for the dissolve.
    ///
    /// # Errors
    /// [`BlendError::Shape`] for textures, mask or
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
        let forward = reg.field(cfg.par);
        let mut b = Self::from_field(forward, ch, speed, cfg)?;
        b.registration = Some(reg);
        b.runs = mask_runs(mask, WARP_MARGIN);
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
        let forward = reg.field(cfg.par);
        let warped = warp(from_ref, &forward, 1.0, cfg.par)?;
        let speed = SpeedMap::automatic(&warped, to_ref, mask, auto, cfg.par)?;
        let mut b = Self::from_field(forward, ch, &speed, cfg)?;
        b.registration = Some(reg);
        b.runs = mask_runs(mask, WARP_MARGIN);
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
        let inverse = inverse_field(&field, cfg.inverse_iterations, cfg.par)?;
        let speed = speed.values().as_standard_layout().into_owned();
        let inv_duration = speed
            .iter()
            .map(|&s| inverse_duration(s, &cfg.dissolve))
            .collect();
        Ok(TransitionBlender {
            width: w,
            height: h,
            channels,
            forward: field,
            inverse,
            inv_duration,
            runs: vec![vec![(0, w)]; h],
            dissolve: cfg.dissolve,
            par: cfg.par,
            registration: None,
            kernel: Kernel::Best,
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
            return Err(BlendError::channels(
                what,
                (self.width, self.height),
                self.channels,
                ch,
            ));
        }
        Ok(())
    }

    /// Blends one output frame of the window into `out` (shape of the frames): `outgoing` is
    /// the recipe's primary frame, `incoming` its transition step's incoming frame.
    ///
    /// # Errors
    /// [`BlendError::Shape`] for frames of another
    /// shape, [`BlendError::InvalidStep`] for a progress outside `[0, 1]` or `step.len == 0`.
    pub fn blend_into(
        &self,
        outgoing: &Image,
        incoming: &Image,
        step: &TransitionStep,
        out: &mut Image,
    ) -> Result<()> {
        self.blend_region_into(outgoing, incoming, step, None, out)
    }

    /// [`TransitionBlender::blend_into`] for the texels of `footprint` only (the tiles a view
    /// reads, [`facecore::render::Renderer::footprint_into`]): those texels are the ones
    /// `blend_into` writes, bit for bit; the rest of `out` is left as it was.
    ///
    /// # Errors
    /// As [`TransitionBlender::blend_into`]; [`BlendError::Shape`] for a footprint of another
    /// texture size.
    pub fn blend_footprint_into(
        &self,
        outgoing: &Image,
        incoming: &Image,
        step: &TransitionStep,
        footprint: &TexelFootprint,
        out: &mut Image,
    ) -> Result<()> {
        if footprint.size() != (self.width, self.height) {
            return Err(BlendError::size(
                "texel footprint",
                (self.width, self.height),
                footprint.size(),
            ));
        }
        self.blend_region_into(outgoing, incoming, step, Some(footprint), out)
    }

    fn blend_region_into(
        &self,
        outgoing: &Image,
        incoming: &Image,
        step: &TransitionStep,
        footprint: Option<&TexelFootprint>,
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
        let schedule =
            WeightParams::new(step.dissolve_progress, step.len, &self.dissolve).schedule();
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
        let sp = &self.inv_duration;
        let (w, h, ch) = (self.width, self.height, self.channels);
        let runs = &self.runs;
        let out_s = out.as_slice_mut().ok_or_else(|| {
            BlendError::param("out", "non-contiguous", "pass a standard-layout array")
        })?;
        let ctx = RowCtx {
            w,
            h,
            o: &o,
            i: &i,
            fwd,
            inv,
            inv_duration: sp,
            p,
            q,
            schedule,
            footprint,
        };
        // Textures of 2²² texels a side or more take the general path (the samplers' limit).
        // The block kernels' texel indices are `i32`.
        let ch =
            if fits_sampler(w, h) && w * h <= i32::MAX as usize && self.kernel != Kernel::Reference
            {
                ch
            } else {
                0
            };
        #[cfg(target_arch = "x86_64")]
        if matches!(ch, 3 | 4) && self.kernel == Kernel::Best {
            if let Some(simd) = pulp::x86::V3::try_new() {
                if ch == 3 {
                    avx2_rows::<3>(simd, out_s, &ctx, runs, self.par);
                } else {
                    avx2_rows::<4>(simd, out_s, &ctx, runs, self.par);
                }
                return Ok(());
            }
        }
        let par = self.par;
        match ch {
            1 => for_rows(par, out_s, w, |r, row| {
                blend_row::<1, _>(&ctx, r, &runs[r], row, Portable);
            }),
            3 => for_rows(par, out_s, w * 3, |r, row| {
                blend_row::<3, _>(&ctx, r, &runs[r], row, Portable);
            }),
            4 => for_rows(par, out_s, w * 4, |r, row| {
                blend_row::<4, _>(&ctx, r, &runs[r], row, Portable);
            }),
            _ => for_rows(par, out_s, w * self.channels, |r, row| {
                blend_row_dyn(&ctx, self.channels, r, &runs[r], row);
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

/// What every row of one output frame shares.
struct RowCtx<'a> {
    w: usize,
    h: usize,
    o: &'a [f32],
    i: &'a [f32],
    fwd: &'a [f32],
    inv: &'a [f32],
    inv_duration: &'a [f32],
    p: f32,
    q: f32,
    schedule: Schedule,
    /// Only these texels (all of them when `None`).
    footprint: Option<&'a TexelFootprint>,
}

/// One output row for `CH` channels: warped samples inside `runs`, the unwarped dissolve of
/// the filler outside. A texel that has not started (α = 0) or has finished (α = 1) its
/// dissolve samples one frame only. The frame's schedule is matched once, so a frame of
/// constant `α` (τ = 0, τ = 1) has no per-texel weight and branch at all.
#[inline(always)]
fn blend_row<const CH: usize, T: Taps<CH>>(
    ctx: &RowCtx<'_>,
    r: usize,
    runs: &[(usize, usize)],
    row: &mut [f32],
    taps: T,
) {
    match ctx.schedule {
        Schedule::Constant(a) if a <= 0.0 => {
            blend_row_with::<CH, _, _>(ctx, r, runs, row, taps, |_| 0.0);
        }
        Schedule::Constant(a) if a >= 1.0 => {
            blend_row_with::<CH, _, _>(ctx, r, runs, row, taps, |_| 1.0);
        }
        Schedule::Constant(a) => blend_row_with::<CH, _, _>(ctx, r, runs, row, taps, move |_| a),
        ramp @ Schedule::Ramp { .. } => {
            blend_row_with::<CH, _, _>(ctx, r, runs, row, taps, move |d| ramp.alpha(d));
        }
    }
}

/// The rows of one output frame with [AVX2 taps](crate::taps::Avx2).
#[cfg(target_arch = "x86_64")]
fn avx2_rows<const CH: usize>(
    simd: pulp::x86::V3,
    out: &mut [f32],
    ctx: &RowCtx<'_>,
    runs: &[Vec<(usize, usize)>],
    par: Par,
) {
    let taps = crate::taps::Avx2(simd);
    for_rows(par, out, ctx.w * CH, |r, row| {
        let op = Avx2Row::<CH> {
            ctx,
            r,
            runs: &runs[r],
            row,
            taps,
        };
        pulp::Simd::vectorize(simd, op);
    });
}

/// One output row with AVX2 taps, as a `pulp` operation: its `with_simd` is inlined into the
/// AVX2-enabled function that `V3` runs it in (a closure's body would not be, and its
/// intrinsics would stay function calls), so the whole row kernel is compiled with AVX2.
#[cfg(target_arch = "x86_64")]
struct Avx2Row<'a, 'c, const CH: usize> {
    ctx: &'a RowCtx<'c>,
    r: usize,
    runs: &'a [(usize, usize)],
    row: &'a mut [f32],
    taps: crate::taps::Avx2,
}

#[cfg(target_arch = "x86_64")]
impl<const CH: usize> pulp::WithSimd for Avx2Row<'_, '_, CH> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        blend_row::<CH, _>(self.ctx, self.r, self.runs, self.row, self.taps);
    }
}

/// Texels per block of [`blend_row_with`]'s cell computation.
const BLOCK: usize = 64;

/// `0, 1, …, BLOCK − 1` as `f32`: a texel's column is the block start plus its offset (exact
/// below 2²⁴), without a 64-bit integer conversion per texel.
const BLOCK_OFFSETS: [f32; BLOCK] = {
    let mut t = [0.0f32; BLOCK];
    let mut j = 0;
    while j < BLOCK {
        t[j] = j as f32;
        j += 1;
    }
    t
};

/// [`blend_row`] with the weight `alpha(1 / D)` of the frame.
///
/// The filler goes in blocks of [`BLOCK`] texels through [`dissolve_block`] (the weights of a
/// block first, then a lerp without a per-texel test wherever the whole block is strictly
/// inside its ramp, or a copy where it is all 0 or all 1). Warped texels go in blocks too: the
/// sample cells of both frames first (arithmetic only, so that loop vectorises), then the taps
/// and the blend, which samples one frame only where α = 0 or α = 1. (Tried and dropped: the
/// per-block frame choice and four-lane taps for the warped texels; fewer instructions, but
/// 10–20% slower serially.)
#[inline(always)]
fn blend_row_with<const CH: usize, T: Taps<CH>, A: Fn(f32) -> f32>(
    ctx: &RowCtx<'_>,
    r: usize,
    runs: &[(usize, usize)],
    row: &mut [f32],
    taps: T,
    alpha: A,
) {
    let (w, h) = (ctx.w, ctx.h);
    let base = r * w;
    let fr = &ctx.fwd[2 * base..2 * (base + w)];
    let ir = &ctx.inv[2 * base..2 * (base + w)];
    let dr = &ctx.inv_duration[base..base + w];
    let o_row = &ctx.o[base * CH..(base + w) * CH];
    let i_row = &ctx.i[base * CH..(base + w) * CH];
    let so = Sampler::<CH>::new(ctx.o, w, h);
    let si = Sampler::<CH>::new(ctx.i, w, h);
    let (p, q) = (ctx.p, ctx.q);
    let y = r as f32;
    // `w · h ≤ i32::MAX` (checked by the caller), so texel indices fit an `i32`.
    let wi = w as i32;
    let (mut ko, mut ki) = (Cells::default(), Cells::default());
    let mut al = [0.0f32; BLOCK];
    // The footprint's spans of this row, or the whole row. Every texel's value is the same
    // whatever span and block it falls in, so a span blends what the whole row would there.
    let spans = ctx
        .footprint
        .into_iter()
        .flat_map(move |f| f.spans(r))
        .chain(ctx.footprint.is_none().then_some((0, w)));
    for (lo, hi) in spans {
        let mut c = lo;
        for &(c0, c1) in runs.iter().chain(std::iter::once(&(w, w))) {
            if c >= hi {
                break;
            }
            let c0 = c0.clamp(c, hi);
            // Filler: the unwarped dissolve.
            let mut b0 = c;
            while b0 < c0 {
                let n = (c0 - b0).min(BLOCK);
                for (a, &d) in al.iter_mut().zip(&dr[b0..b0 + n]) {
                    *a = alpha(d);
                }
                let span = b0 * CH..(b0 + n) * CH;
                taps.filler(
                    &mut row[span.clone()],
                    &o_row[span.clone()],
                    &i_row[span],
                    &al[..n],
                );
                b0 += n;
            }
            let c1 = c1.min(hi).max(c0);
            // Warped texels, in blocks: the sample cells of both frames first (arithmetic only, so
            // that loop vectorises), then the taps and the blend.
            let mut b0 = c0;
            while b0 < c1 {
                let n = (c1 - b0).min(BLOCK);
                let (fb, eb) = (&fr[2 * b0..2 * (b0 + n)], &ir[2 * b0..2 * (b0 + n)]);
                let xb = b0 as f32;
                ko.fill(&so, fb, p, xb, y, wi);
                ki.fill(&si, eb, q, xb, y, wi);
                for (a, &d) in al.iter_mut().zip(&dr[b0..b0 + n]) {
                    *a = alpha(d);
                }
                for (((dst, &a), co), ci) in row[b0 * CH..(b0 + n) * CH]
                    .chunks_exact_mut(CH)
                    .zip(&al)
                    .zip(ko.iter())
                    .zip(ki.iter())
                {
                    if a <= 0.0 {
                        dst.copy_from_slice(&taps.one(&so, co));
                    } else if a >= 1.0 {
                        dst.copy_from_slice(&taps.one(&si, ci));
                    } else {
                        dst.copy_from_slice(&taps.both((&so, co), (&si, ci), a));
                    }
                }
                b0 += n;
            }
            c = c1;
        }
    }
}

/// The sample cells of a block of warped texels: the top-left texel index `y0 · w + x0` of each
/// (see [`Sampler::cell`]) and its weights `[1 − fx, fx, 1 − fy, fy]` side by side, so that the
/// taps take them as one vector, and the loop that fills them vectorises.
struct Cells {
    t: [u32; BLOCK],
    w: [[f32; 4]; BLOCK],
}

impl Default for Cells {
    fn default() -> Self {
        Cells {
            t: [0; BLOCK],
            w: [[0.0; 4]; BLOCK],
        }
    }
}

impl Cells {
    /// The cells, in order.
    #[inline(always)]
    fn iter(&self) -> impl Iterator<Item = Cell> + '_ {
        self.t.iter().zip(&self.w).map(|(&t, &w)| Cell { t, w })
    }

    /// The cells of `s` at `(xb + j + scale · f[2j], y + scale · f[2j + 1])` for the
    /// `f.len() / 2 ≤ BLOCK` texels of a block starting at column `xb` (`wi` the width).
    #[inline(always)]
    fn fill<const CH: usize>(
        &mut self,
        s: &Sampler<'_, CH>,
        f: &[f32],
        scale: f32,
        xb: f32,
        y: f32,
        wi: i32,
    ) {
        for (((t, w), f), &dx) in self
            .t
            .iter_mut()
            .zip(&mut self.w)
            .zip(f.chunks_exact(2))
            .zip(&BLOCK_OFFSETS)
        {
            let c = s.cell(xb + dx + scale * f[0], y + scale * f[1]);
            *t = (c.y0 * wi + c.x0) as u32;
            *w = [1.0 - c.fx, c.fx, 1.0 - c.fy, c.fy];
        }
    }
}

/// [`blend_row`] for any channel count.
fn blend_row_dyn(ctx: &RowCtx<'_>, ch: usize, r: usize, runs: &[(usize, usize)], row: &mut [f32]) {
    let (w, h) = (ctx.w, ctx.h);
    let base = r * w;
    let (p, q) = (ctx.p, ctx.q);
    let mut so = vec![0.0f32; ch];
    let mut si = vec![0.0f32; ch];
    let warped = |c: usize| runs.iter().any(|&(c0, c1)| (c0..c1).contains(&c));
    for c in 0..w {
        if ctx.footprint.is_some_and(|f| !f.contains(c, r)) {
            continue;
        }
        let idx = base + c;
        let a = ctx.schedule.alpha(ctx.inv_duration[idx]);
        if warped(c) {
            let (x, y) = (c as f32, r as f32);
            let f = &ctx.fwd[2 * idx..2 * idx + 2];
            let e = &ctx.inv[2 * idx..2 * idx + 2];
            if a < 1.0 {
                sample_clamped_f32(ctx.o, (w, h, ch), x + p * f[0], y + p * f[1], &mut so);
            }
            if a > 0.0 {
                sample_clamped_f32(ctx.i, (w, h, ch), x + q * e[0], y + q * e[1], &mut si);
            }
        } else {
            so.copy_from_slice(&ctx.o[idx * ch..(idx + 1) * ch]);
            si.copy_from_slice(&ctx.i[idx * ch..(idx + 1) * ch]);
        }
        for k in 0..ch {
            row[c * ch + k] = lerp_exact(so[k], si[k], a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_pair::{ProceduralTexture, SmoothField, blob_mask};
    use crate::{WarpRamp, window_steps};
    use ndarray::Axis;

    /// A field that reaches far past the bottom of the texture samples the clamped border: at
    /// warp progress 1 and dissolve progress 0 every output row is the outgoing frame's last
    /// row (between rows, bilinearly, where it stays inside).
    #[test]
    fn fields_far_past_the_border_sample_the_clamped_edge() {
        let (w, h) = (20, 12);
        let frame = Array3::from_shape_fn((h, w, 3), |(r, c, k)| (r * 100 + c * 3 + k) as f32);
        for dy in [7.5f32, 1e30] {
            let mut field = Array3::zeros((h, w, 2));
            field.index_axis_mut(Axis(2), 1).fill(dy);
            let speed = SpeedMap::uniform(w, h, 0.5).expect("valid size");
            let b = TransitionBlender::from_field(field, 3, &speed, &TransitionConfig::default())
                .expect("valid field");
            let mut step = window_steps(0, 1, 0, 10, WarpRamp::Linear)[0].clone();
            step.warp_progress = 1.0;
            step.dissolve_progress = 0.0;
            let out = b.blend(&frame, &frame, &step).expect("blend");
            for r in 0..h {
                let want = (r as f32 + dy).min((h - 1) as f32);
                for c in 0..w {
                    for k in 0..3 {
                        let v = out[[r, c, k]];
                        // Between the two rows around `r + dy` (clamped), bilinearly.
                        let lo = frame[[want.floor() as usize, c, k]];
                        let hi = frame[[(want.ceil() as usize).min(h - 1), c, k]];
                        let t = want - want.floor();
                        let exact = lo + t * (hi - lo);
                        assert!(
                            (v - exact).abs() < 1e-3,
                            "r {r} c {c} k {k}: {v} vs {exact}"
                        );
                        if dy > 1e3 {
                            assert_eq!(v.to_bits(), frame[[h - 1, c, k]].to_bits());
                        }
                    }
                }
            }
        }
    }

    /// Two procedural `ch`-channel frames and a blender with a random smooth field and a
    /// speed map whose ramp ends fall inside the texture.
    fn procedural_blender(
        w: usize,
        h: usize,
        ch: usize,
        seed: u64,
    ) -> (Image, Image, TransitionBlender) {
        let a = ProceduralTexture::new(seed, ch).render(w, h);
        let b = ProceduralTexture::new(seed + 1, ch).render(w, h);
        let field = SmoothField::random(w, 4.0, seed).dense(w, h);
        let speed =
            SpeedMap::from_mask(&blob_mask(w, h, 0.3), 2.0, Par::Rayon).expect("valid mask");
        let bl = TransitionBlender::from_field(field, ch, &speed, &TransitionConfig::default())
            .expect("valid");
        (a, b, bl)
    }

    /// The specialised 1-, 3- and 4-channel kernels (blocks, block-wise filler dissolve) give
    /// the reference kernel's frame bit for bit: masked and unmasked, with speed
    /// maps that put blocks on both sides of and across the ends of the ramp, at every step of
    /// short and long windows.
    #[test]
    fn specialised_kernels_match_the_reference_bit_for_bit() {
        let (w, h) = (150, 23);
        for (ch, seed) in [(1usize, 3u64), (3, 5), (4, 9)] {
            let (a, b, mut bl) = procedural_blender(w, h, ch, seed);
            let mask = blob_mask(w, h, 0.5);
            for masked in [false, true] {
                if masked {
                    bl.runs = mask_runs(&mask, WARP_MARGIN);
                }
                for len in [1usize, 7, 60] {
                    for st in &window_steps(0, 1, 0, len, WarpRamp::Linear) {
                        bl.kernel = Kernel::Reference;
                        let slow = bl.blend(&a, &b, st).expect("shapes");
                        for kernel in [Kernel::Best, Kernel::Portable] {
                            bl.kernel = kernel;
                            let fast = bl.blend(&a, &b, st).expect("shapes");
                            assert!(
                                fast.iter()
                                    .zip(&slow)
                                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                                "{kernel:?}: {ch} channels, masked {masked}, step {} of {len}",
                                st.step
                            );
                        }
                    }
                }
            }
        }
    }

    /// A blend restricted to a footprint writes, inside it, what the whole blend writes there
    /// (every kernel and channel count, footprints whose spans cut the mask's runs and the
    /// kernels' blocks), and leaves every texel outside it as it was.
    #[test]
    fn a_footprint_blend_is_the_whole_blend_inside_and_untouched_outside() {
        let (w, h) = (150, 23);
        for (ch, seed) in [(1usize, 3u64), (3, 5), (4, 9), (5, 11)] {
            let (a, b, mut bl) = procedural_blender(w, h, ch, seed);
            bl.runs = mask_runs(&blob_mask(w, h, 0.5), WARP_MARGIN);
            let mut fp = TexelFootprint::empty(w, h, 7).expect("footprint");
            fp.mark(3, 0, 40, 5);
            fp.mark(61, 9, 62, 22);
            fp.mark(100, 12, 149, 16);
            for kernel in [Kernel::Best, Kernel::Portable, Kernel::Reference] {
                bl.kernel = kernel;
                for st in &window_steps(0, 1, 0, 9, WarpRamp::Linear) {
                    let whole = bl.blend(&a, &b, st).expect("blend");
                    let mut part = Array3::from_elem((h, w, ch), -3.0f32);
                    bl.blend_footprint_into(&a, &b, st, &fp, &mut part)
                        .expect("blend");
                    for ((r, c, k), v) in part.indexed_iter() {
                        if fp.contains(c, r) {
                            assert_eq!(v.to_bits(), whole[[r, c, k]].to_bits(), "{kernel:?} {ch}");
                        } else {
                            assert_eq!(
                                v.to_bits(),
                                (-3.0f32).to_bits(),
                                "{kernel:?} {ch}: ({r}, {c}) outside"
                            );
                        }
                    }
                }
            }
            let other = TexelFootprint::full(w + 1, h, 7).expect("footprint");
            let mut out = Array3::zeros((h, w, ch));
            let st = &window_steps(0, 1, 0, 9, WarpRamp::Linear)[3];
            assert!(matches!(
                bl.blend_footprint_into(&a, &b, st, &other, &mut out),
                Err(BlendError::Shape(_))
            ));
        }
    }
}
