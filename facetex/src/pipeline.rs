//! The per-clip texture builder: labelling, layers, colour matching, mosaic, Poisson and fill.
//!
//! [`TextureBuilder::new`] builds what depends only on the mesh, the rig and the texture size
//! once: the UV texel map and the factorised Poisson seam system ([`crate::poisson`]).
//! [`TextureBuilder::build_clip`] then turns a clip's multi-view frames and poses into texture
//! frames in two streaming passes (no more than one frame's images in memory at a time):
//!
//! 1. **labelling** (eq. 15–20, [`crate::energy`]): every frame's images are read once to
//!    compute its data and seam costs; the clip is labelled in windows by alpha-expansion;
//! 2. **texturing**, per frame, *mosaic first*: the images are read again, the validity of every
//!    camera at every texel is decided ([`crate::mosaic::valid_masks_into`], per triangle where
//!    it can be), and each texel samples only the cameras it needs
//!    ([`crate::mosaic::sample_needed_into`]): its own label's camera and, in the band around
//!    label changes, whatever the Poisson seam term reads there
//!    ([`SeamPoisson::mark_needed_cameras`]). Each sample is colour matched to a reference
//!    camera by its own camera's map as it is taken ([`crate::colour`]; the transfer is
//!    estimated on the clip's first frame and reused, so the correction does not flicker; per
//!    frame with [`TextureConfig::colour_per_frame`]; a frame that estimates also samples
//!    every camera on the statistics' lattice). The mosaic takes every texel from its
//!    triangle's camera, texels seen by no camera take the still texture or a smooth fill
//!    ([`crate::fill`]), and the Poisson correction conceals label seams and hole borders
//!    ([`crate::poisson`]). Each finished frame is handed to a callback.

use std::time::Instant;

use facecore::ndarray::Array2;
use facecore::{BoxError, Image, Par, Pose, Rig, TexelMap, TriMesh};

use crate::colour::{ColourMapper, ColourMatch, sample_stride};
use crate::energy::{ClipLabels, EnergyConfig, LabelReport, Labeller};
use crate::error::{Result, TexError};
use crate::fill::{FillScratch, seen_mask_into, smooth_fill_with};
use crate::mosaic::{
    CHANNELS, NO_LABEL, Needs, PosedMesh, check_images, for_row_bands_with,
    mosaic_from_layers_into, sample_needed_into, texel_labels_into, valid_masks_into,
};
use crate::poisson::{PoissonConfig, SeamPoisson, camera_bit};
use crate::visibility::{Visibility, VisibilityBuffers, compute_visibility_into};

/// Settings of the texture builder.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureConfig {
    /// The labelling energy and its windows.
    pub energy: EnergyConfig,
    /// The Poisson seam system.
    pub poisson: PoissonConfig,
    /// Match the cameras' colours (Reinhard). Default `true`.
    pub colour_match: bool,
    /// Re-estimate the colour transfer every frame instead of once per clip. Default `false`.
    pub colour_per_frame: bool,
    /// Conceal seams with the Poisson correction. Default `true`.
    pub poisson_blend: bool,
    /// Whether the per-texel kernels (masks, sampling, the mosaic) may use rayon's threads
    /// (default [`Par::Rayon`]; the textures are the same either way). The labelling's
    /// visibility and the Poisson solve have their own (`energy.visibility.par`,
    /// `poisson.par`).
    pub par: Par,
}

impl Default for TextureConfig {
    fn default() -> Self {
        TextureConfig {
            energy: EnergyConfig::default(),
            poisson: PoissonConfig::default(),
            colour_match: true,
            colour_per_frame: false,
            poisson_blend: true,
            par: Par::Rayon,
        }
    }
}

/// Where [`TextureBuilder::build_clip`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Pass 1: the costs of this frame were computed.
    Labelling,
    /// Pass 2: this frame's texture was emitted.
    Texturing,
}

/// Figures of one texture frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameReport {
    /// Mean colour jump across label seams ([`seam_jump`]) in the raw mosaic, before colour
    /// matching.
    pub seam_jump_raw: f64,
    /// The same in the colour-matched mosaic, before Poisson (= raw without colour matching).
    pub seam_jump_before: f64,
    /// The same in the final texture.
    pub seam_jump_after: f64,
    /// The Poisson step's own report (its jumps are measured over the texel graph), if it ran.
    pub poisson: Option<crate::poisson::PoissonReport>,
    /// Texels inside a chart seen by no camera (filled).
    pub hole_texels: usize,
    /// Seconds spent on visibility, validity and sampling (with the per-sample colour map on a
    /// frame that reuses the colour transfer).
    pub sampling_s: f64,
    /// Seconds spent on the raw mosaic's seam jump and, on a frame that estimates the colour
    /// transfer, on the estimate and its application to the sampled texels.
    pub colour_s: f64,
    /// Seconds spent on mosaic, fill and Poisson.
    pub blend_s: f64,
}

/// One finished texture frame, handed to the callback of [`TextureBuilder::build_clip`].
#[derive(Debug)]
pub struct FrameOutput<'a> {
    /// Frame index within the clip.
    pub frame: usize,
    /// The texture (`size × size × 3`).
    pub texture: &'a Image,
    /// The camera of every texel (row-major), [`NO_LABEL`] for holes and outside the charts.
    pub texel_labels: &'a [u16],
    /// The per-camera layers before colour matching. Only the texels the frame needed are
    /// sampled (every texel from its own label's camera, near label changes also from the
    /// neighbouring labels' cameras); the others are 0, so the raw mosaic
    /// ([`crate::mosaic::mosaic_from_layers_into`] under [`FrameOutput::texel_labels`]) is
    /// complete, but a layer is not a whole view of its camera.
    pub layers: &'a [Image],
    /// The validity mask of every layer: where the camera sees the texel (complete, whether
    /// or not the texel was sampled).
    pub valid: &'a [Array2<bool>],
    /// The frame's figures.
    pub report: &'a FrameReport,
}

/// Figures of a clip.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ClipReport {
    /// Frames emitted.
    pub frames: usize,
    /// The labelling: energy, its parts and the label flicker.
    pub labelling: LabelReport,
    /// Mean over frames of [`FrameReport::seam_jump_raw`].
    pub seam_jump_raw: f64,
    /// Mean over frames of [`FrameReport::seam_jump_before`].
    pub seam_jump_before: f64,
    /// Mean over frames of [`FrameReport::seam_jump_after`].
    pub seam_jump_after: f64,
    /// Mean hole texels per frame.
    pub hole_texels: f64,
    /// Seconds of pass 1 (costs and labelling).
    pub labelling_s: f64,
    /// Seconds of pass 2 (all texture frames, without the frame source's own time).
    pub texturing_s: f64,
    /// Seconds the frame source took (both passes).
    pub reading_s: f64,
}

/// Builds dynamic textures of clips for one mesh, rig and texture size.
#[derive(Debug)]
pub struct TextureBuilder {
    mesh: TriMesh,
    rig: Rig,
    cfg: TextureConfig,
    map: TexelMap,
    poisson: Option<SeamPoisson>,
    labeller: Labeller,
    still: Option<Image>,
    colour: Option<ColourMatch>,
    // Per-frame buffers.
    vis_buffers: VisibilityBuffers,
    vis: Visibility,
    layers: Vec<Image>,
    valid: Vec<Array2<bool>>,
    matched: Vec<Image>,
    texel_labels: Vec<u16>,
    /// Per texel, the cameras sampled this frame ([`camera_bit`]).
    need: Vec<u64>,
    /// The `need` of the previous frame: every layer texel (raw and matched) outside it is 0,
    /// so the next frame clears only what it does not sample again. Valid when `need_tracked`.
    prev_need: Vec<u64>,
    /// Whether the layers' non-zero texels are known to lie inside `prev_need`.
    need_tracked: bool,
    seen: Array2<bool>,
    mosaic: Image,
    fill: Image,
    fill_scratch: FillScratch,
    /// The texel pairs across label changes of this frame (for the seam jumps).
    seam_pairs: SeamPairs,
    out: Image,
}

impl TextureBuilder {
    /// Prepares texturing `mesh` seen by `rig` into `texture_size × texture_size` textures:
    /// the texel map, and the Poisson factorisation when [`TextureConfig::poisson_blend`].
    ///
    /// # Errors
    /// [`TexError::InvalidParameter`] (`texture_size`) for a zero size; invalid configuration values; the Poisson
    /// factorisation's errors.
    pub fn new(mesh: &TriMesh, rig: &Rig, texture_size: usize, cfg: TextureConfig) -> Result<Self> {
        if texture_size == 0 {
            return Err(TexError::InvalidParameter {
                name: "texture_size",
                message: "is 0: give a positive number of texels per side".into(),
            });
        }
        mesh.validate()?;
        let labeller = Labeller::new(mesh, rig, cfg.energy.clone())?;
        let map = TexelMap::new(mesh, texture_size, texture_size)?;
        let poisson = if cfg.poisson_blend {
            Some(SeamPoisson::new(mesh, &map, &cfg.poisson)?)
        } else {
            None
        };
        let z = || Image::zeros((texture_size, texture_size, CHANNELS));
        Ok(TextureBuilder {
            mesh: mesh.clone(),
            rig: rig.clone(),
            cfg,
            map,
            poisson,
            labeller,
            still: None,
            colour: None,
            vis_buffers: VisibilityBuffers::new(),
            vis: Visibility::default(),
            layers: Vec::new(),
            valid: Vec::new(),
            matched: Vec::new(),
            texel_labels: Vec::new(),
            need: Vec::new(),
            prev_need: Vec::new(),
            need_tracked: false,
            seen: Array2::from_elem((texture_size, texture_size), false),
            mosaic: z(),
            fill: z(),
            fill_scratch: FillScratch::default(),
            seam_pairs: SeamPairs::default(),
            out: z(),
        })
    }

    /// Uses `still` (e.g. `still_texture.png`) to fill texels seen by no camera instead of the
    /// smooth fill.
    ///
    /// # Errors
    /// [`TexError::Shape`] when it is not a `size × size × 3` image.
    pub fn set_still_texture(&mut self, still: Image) -> Result<()> {
        let want = [self.map.height, self.map.width, CHANNELS];
        let found = [still.dim().0, still.dim().1, still.dim().2];
        if want != found {
            return Err(TexError::layer_shape("still texture", want, found));
        }
        self.still = Some(still);
        Ok(())
    }

    /// The texel map (triangle and barycentrics of every texel).
    #[must_use]
    pub fn texel_map(&self) -> &TexelMap {
        &self.map
    }

    /// The texture size (width = height).
    #[must_use]
    pub fn texture_size(&self) -> usize {
        self.map.width
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &TextureConfig {
        &self.cfg
    }

    /// The labeller (costs and labelling of pass 1).
    pub fn labeller_mut(&mut self) -> &mut Labeller {
        &mut self.labeller
    }

    /// Pass 1 alone: labels a clip (see [`Labeller::label_clip`]; `frames` may return owned
    /// or borrowed images, and any error: see [`TextureBuilder::build_clip`]).
    ///
    /// # Errors
    /// As [`Labeller::label_clip`]; [`TexError::Callback`] with what `frames` returned.
    pub fn label_clip<I: AsRef<[Image]>>(
        &mut self,
        poses: &[Pose],
        mut frames: impl FnMut(usize) -> std::result::Result<I, BoxError>,
        progress: impl FnMut(usize),
    ) -> Result<ClipLabels> {
        self.labeller
            .label_clip(poses, |i| frames(i).map_err(callback_error), progress)
    }

    /// Forgets the colour transfer estimated on the previous clip (the next frame estimates a
    /// new one). [`TextureBuilder::build_clip`] calls it at the start of every clip.
    pub fn reset_colour(&mut self) {
        self.colour = None;
    }

    /// Pass 2 for one frame: the texture of `images` at `pose` under the per-triangle labels
    /// `tri_labels` (from pass 1; [`NO_LABEL`] for triangles no camera sees). The result is
    /// [`TextureBuilder::texture`] and [`TextureBuilder::texel_labels`].
    ///
    /// # Errors
    /// [`check_images`]' errors; [`TexError::LabelsLength`] when `tri_labels` is not one per
    /// triangle; [`TexError::InfeasibleTriangleLabel`] when a label names a camera that does
    /// not see its triangle at this pose; errors of the colour and Poisson stages.
    pub fn texture_frame(
        &mut self,
        pose: &Pose,
        images: &[Image],
        tri_labels: &[u16],
    ) -> Result<FrameReport> {
        self.texture_frame_impl(pose, images, tri_labels, None)
    }

    /// [`TextureBuilder::texture_frame`] with the frame's visibility flags already known
    /// (`visible`, triangle-major `triangles × cameras` as [`Visibility::visible`], e.g.
    /// [`ClipLabels::visible`] from pass 1, computed with this builder's
    /// [`EnergyConfig::visibility`] at the same pose): the frame is not rasterized again. The
    /// result is [`TextureBuilder::texture_frame`]'s for those flags.
    ///
    /// # Errors
    /// As [`TextureBuilder::texture_frame`]; [`TexError::InvalidParameter`] when `visible` does
    /// not hold one flag per triangle and camera.
    pub fn texture_frame_with_visibility(
        &mut self,
        pose: &Pose,
        images: &[Image],
        tri_labels: &[u16],
        visible: &[bool],
    ) -> Result<FrameReport> {
        self.texture_frame_impl(pose, images, tri_labels, Some(visible))
    }

    /// [`TextureBuilder::texture_frame`], rasterizing the visibility unless it is given.
    fn texture_frame_impl(
        &mut self,
        pose: &Pose,
        images: &[Image],
        tri_labels: &[u16],
        visible: Option<&[bool]>,
    ) -> Result<FrameReport> {
        let mut rep = FrameReport::default();
        check_images(&self.rig, images)?;
        if tri_labels.len() != self.mesh.num_triangles() {
            return Err(TexError::LabelsLength {
                expected: self.mesh.num_triangles(),
                found: tri_labels.len(),
            });
        }
        let t0 = Instant::now();
        match visible {
            None => compute_visibility_into(
                &self.mesh,
                &self.rig,
                pose,
                &self.cfg.energy.visibility,
                &mut self.vis_buffers,
                &mut self.vis,
            )?,
            Some(flags) => {
                let (nt, nc) = (self.mesh.num_triangles(), self.rig.len());
                if flags.len() != nt * nc {
                    return Err(TexError::InvalidParameter {
                        name: "visible",
                        message: format!(
                            "{} visibility flags for {nt} triangles × {nc} cameras: give the \
                             frame's flags from pass 1 (ClipLabels::visible)",
                            flags.len()
                        ),
                    });
                }
                self.vis_buffers.pose_into(&self.mesh, pose)?;
                // Pass 2 reads the flags only (the areas are pass 1's data term).
                self.vis.num_triangles = nt;
                self.vis.num_cameras = nc;
                self.vis.visible.clear();
                self.vis.visible.extend_from_slice(flags);
                self.vis.area.clear();
                self.vis.area.resize(nt * nc, 0.0);
            }
        }
        for (t, &l) in tri_labels.iter().enumerate() {
            if l != NO_LABEL
                && (l as usize >= self.rig.len() || !self.vis.is_visible(t, l as usize))
            {
                return Err(TexError::InfeasibleTriangleLabel {
                    triangle: t,
                    label: l,
                });
            }
        }
        texel_labels_into(&self.map, tri_labels, &mut self.texel_labels);
        let at = PosedMesh {
            mesh: &self.mesh,
            map: &self.map,
            rig: &self.rig,
            world: &self.vis_buffers.world,
        };
        valid_masks_into(&at, &self.vis, self.cfg.par, &mut self.valid)?;
        // Mosaic first: which camera every texel needs — its own, and near label changes
        // whatever the Poisson seam term reads; all cameras on the colour lattice when the
        // colour transfer is estimated from this frame.
        let estimate =
            self.cfg.colour_match && (self.colour.is_none() || self.cfg.colour_per_frame);
        let (h, w) = (self.map.height, self.map.width);
        // Last frame's `need` bounds what the layers hold now (see `prev_need`).
        std::mem::swap(&mut self.need, &mut self.prev_need);
        self.need.clear();
        self.need.resize(h * w, 0);
        match &self.poisson {
            Some(p) => {
                let masks: Vec<&[bool]> = self
                    .valid
                    .iter()
                    .map(|m| m.as_slice().ok_or_else(mask_layout_error))
                    .collect::<Result<_>>()?;
                p.mark_needed_cameras(&masks, &self.texel_labels, &mut self.need)?;
            }
            None => {
                for (n, &l) in self.need.iter_mut().zip(&self.texel_labels) {
                    if l != NO_LABEL {
                        *n = camera_bit(l);
                    }
                }
            }
        }
        if estimate {
            let stride = sample_stride(h, w);
            for r in (0..h).step_by(stride) {
                for c in (0..w).step_by(stride) {
                    self.need[r * w + c] = u64::MAX;
                }
            }
        }
        let mapper = match &self.colour {
            Some(cm) if self.cfg.colour_match && !estimate => Some(cm.mapper()),
            _ => None,
        };
        let tracked = self.need_tracked && self.prev_need.len() == self.need.len();
        // Until this sampling succeeds the layers' contents are unknown.
        self.need_tracked = false;
        let at = PosedMesh {
            mesh: &self.mesh,
            map: &self.map,
            rig: &self.rig,
            world: &self.vis_buffers.world,
        };
        let needs = Needs {
            valid: &self.valid,
            need: &self.need,
            written: tracked.then_some(self.prev_need.as_slice()),
        };
        sample_needed_into(
            &at,
            images,
            &needs,
            mapper.as_ref().map(|m| (m, &mut self.matched)),
            self.cfg.par,
            &mut self.layers,
        )?;
        rep.sampling_s = t0.elapsed().as_secs_f64();

        let t1 = Instant::now();
        // The seam jumps visit only the texel pairs across label changes (the labels are the
        // same for the raw, matched and final textures), read from the layers themselves.
        self.seam_pairs.rebuild(&self.texel_labels, h, w);
        rep.seam_jump_raw = layers_jump(&self.seam_pairs, &self.layers, &self.texel_labels)?;
        let layers: &[Image] = if self.cfg.colour_match {
            if estimate {
                let cm = ColourMatch::estimate(&self.layers, &self.valid)?;
                let needs = Needs {
                    valid: &self.valid,
                    need: &self.need,
                    written: tracked.then_some(self.prev_need.as_slice()),
                };
                apply_needed_into(
                    &cm.mapper(),
                    &self.layers,
                    &needs,
                    self.cfg.par,
                    &mut self.matched,
                )?;
                self.colour = Some(cm);
            }
            // Without a mapper the sampling left `matched` alone; now it is written inside
            // `need` only (the frame's layers already were).
            self.need_tracked = true;
            &self.matched
        } else {
            &self.layers
        };
        rep.colour_s = t1.elapsed().as_secs_f64();

        let t2 = Instant::now();
        rep.seam_jump_before = layers_jump(&self.seam_pairs, layers, &self.texel_labels)?;
        // The mosaic (and the seen mask) are read only by the smooth fill and without the
        // Poisson step.
        let need_mosaic = self.still.is_none() || self.poisson.is_none();
        if need_mosaic {
            mosaic_from_layers_into(layers, &self.texel_labels, &mut self.mosaic)?;
        }
        // The seen mask is read by the smooth fill and without the Poisson step; with both a
        // still texture and the Poisson step, the step counts the holes itself.
        if need_mosaic {
            seen_mask_into(&self.valid, &self.texel_labels, &mut self.seen)?;
            rep.hole_texels = self
                .map
                .tri
                .iter()
                .zip(self.seen.iter())
                .filter(|&(&t, &s)| t != facecore::NO_TRIANGLE && !s)
                .count();
        }
        let seen = &self.seen;
        match &self.still {
            // Read in place below (no per-frame copy).
            Some(_) => {}
            None if rep.hole_texels > 0 => {
                smooth_fill_with(&self.mosaic, seen, &mut self.fill, &mut self.fill_scratch)?
            }
            None => self.fill.assign(&self.mosaic),
        }
        match &self.poisson {
            Some(p) => {
                let fill = self.still.as_ref().unwrap_or(&self.fill);
                let r =
                    p.conceal_into(layers, &self.valid, &self.texel_labels, fill, &mut self.out)?;
                // The graph's nodes are the texels in a chart, its holes those of them whose
                // label's camera does not see them: the same count.
                rep.hole_texels = r.hole_texels;
                rep.poisson = Some(r);
            }
            None => {
                let fill = self.still.as_ref().unwrap_or(&self.fill);
                self.out.assign(&self.mosaic);
                for (i, s) in seen.iter().enumerate() {
                    if !s {
                        let (r, c) = (i / self.map.width, i % self.map.width);
                        for k in 0..CHANNELS {
                            self.out[[r, c, k]] = fill[[r, c, k]];
                        }
                    }
                }
            }
        }
        rep.seam_jump_after = match self.out.as_slice() {
            Some(px) => self
                .seam_pairs
                .jump(CHANNELS, |i| &px[i * CHANNELS..(i + 1) * CHANNELS]),
            None => seam_jump(&self.out, &self.texel_labels),
        };
        rep.blend_s = t2.elapsed().as_secs_f64();
        Ok(rep)
    }

    /// The texture of the last [`TextureBuilder::texture_frame`].
    #[must_use]
    pub fn texture(&self) -> &Image {
        &self.out
    }

    /// The per-texel labels of the last [`TextureBuilder::texture_frame`].
    #[must_use]
    pub fn texel_labels(&self) -> &[u16] {
        &self.texel_labels
    }

    /// The per-camera layers (before colour matching, sampled only where the frame needed
    /// them: see [`FrameOutput::layers`]) and their masks of the last frame.
    #[must_use]
    pub fn layers(&self) -> (&[Image], &[Array2<bool>]) {
        (&self.layers, &self.valid)
    }

    /// Builds the textures of a clip of `poses.len()` frames (see the [module docs](self)).
    ///
    /// `frames(i)` returns the images of frame `i` of the clip (one per camera, in rig order),
    /// owned (`Vec<Image>`, e.g. freshly read) or borrowed (`&[Image]`, frames already in
    /// memory: nothing is copied); it is called twice per frame, once per pass, in increasing
    /// order. `emit` receives every finished frame in order; `progress(stage, i)` reports the
    /// passes.
    ///
    /// Both callbacks return `Result<_, facecore::BoxError>` (the convention of every crate of
    /// the workspace), so `?` inside them converts any error — a `facecore`, a `faceblend` or
    /// an I/O error — without annotations; what they return comes back as
    /// [`TexError::Callback`] with the error kept whole as its source.
    ///
    /// # Errors
    /// [`TexError::PoseCount`] for no poses; [`TexError::Callback`] with whatever `frames` or
    /// `emit` return; the errors of [`Labeller::label_clip`] and
    /// [`TextureBuilder::texture_frame`].
    pub fn build_clip<I: AsRef<[Image]>>(
        &mut self,
        poses: &[Pose],
        mut frames: impl FnMut(usize) -> std::result::Result<I, BoxError>,
        mut emit: impl FnMut(FrameOutput<'_>) -> std::result::Result<(), BoxError>,
        mut progress: impl FnMut(Stage, usize),
    ) -> Result<ClipReport> {
        if poses.is_empty() {
            return Err(TexError::PoseCount {
                expected: 1,
                found: 0,
            });
        }
        let mut reading = 0.0;
        let t0 = Instant::now();
        let labels = {
            let reading = &mut reading;
            let frames = &mut frames;
            self.labeller.label_clip(
                poses,
                |i| {
                    let t = Instant::now();
                    let r = frames(i).map_err(callback_error);
                    *reading += t.elapsed().as_secs_f64();
                    r
                },
                |i| progress(Stage::Labelling, i),
            )?
        };
        let labelling_s = t0.elapsed().as_secs_f64();
        let mut report = ClipReport {
            frames: 0,
            labelling: labels.report.clone(),
            labelling_s,
            ..Default::default()
        };
        self.reset_colour();
        let t1 = Instant::now();
        let mut read2 = 0.0;
        // Pass 2 reuses every frame's visibility from pass 1 instead of rasterizing it again.
        for (i, ((pose, tri_labels), visible)) in poses
            .iter()
            .zip(&labels.labels)
            .zip(&labels.visible)
            .enumerate()
        {
            let t = Instant::now();
            let images = frames(i).map_err(callback_error)?;
            read2 += t.elapsed().as_secs_f64();
            let rep =
                self.texture_frame_with_visibility(pose, images.as_ref(), tri_labels, visible)?;
            drop(images);
            report.seam_jump_raw += rep.seam_jump_raw;
            report.seam_jump_before += rep.seam_jump_before;
            report.seam_jump_after += rep.seam_jump_after;
            report.hole_texels += rep.hole_texels as f64;
            emit(FrameOutput {
                frame: i,
                texture: &self.out,
                texel_labels: &self.texel_labels,
                layers: &self.layers,
                valid: &self.valid,
                report: &rep,
            })
            .map_err(callback_error)?;
            report.frames += 1;
            progress(Stage::Texturing, i);
        }
        let n = report.frames.max(1) as f64;
        report.seam_jump_raw /= n;
        report.seam_jump_before /= n;
        report.seam_jump_after /= n;
        report.hole_texels /= n;
        report.reading_s = reading + read2;
        report.texturing_s = t1.elapsed().as_secs_f64() - read2;
        Ok(report)
    }
}

/// A callback's error, kept whole (see [`TextureBuilder::build_clip`]).
pub(crate) fn callback_error(source: BoxError) -> TexError {
    TexError::Callback { source }
}

/// The error for a mask that is not in standard layout (never happens for the builder's own).
fn mask_layout_error() -> TexError {
    TexError::InvalidParameter {
        name: "valid",
        message: "a validity mask is not in standard (row-major) layout".into(),
    }
}

/// Maps the sampled texels of every camera's raw layer (`need` bit and `valid`) by its colour
/// map into `matched` (resized like `layers`); every other texel is 0. With `written`, the
/// caller promises that `matched` is already 0 for camera `c` wherever bit `c` of `written`
/// is clear (e.g. the previous frame's `need`): those texels are not written again unless
/// needed now.
fn apply_needed_into(
    mapper: &ColourMapper,
    layers: &[Image],
    needs: &Needs<'_>,
    par: Par,
    matched: &mut Vec<Image>,
) -> Result<()> {
    let Needs {
        valid,
        need,
        written,
    } = *needs;
    if written.is_some_and(|p| p.len() != need.len()) {
        return Err(mask_layout_error());
    }
    matched.resize_with(layers.len(), || Image::zeros((1, 1, CHANNELS)));
    for (c, ((layer, mask), out)) in layers.iter().zip(valid).zip(matched.iter_mut()).enumerate() {
        let (h, w, _) = layer.dim();
        // A new buffer is all zeros already.
        let written = if out.dim() != layer.dim() || !out.is_standard_layout() {
            *out = Image::zeros(layer.dim());
            Some(need)
        } else {
            written
        };
        let (Some(src), Some(m), Some(dst)) =
            (layer.as_slice(), mask.as_slice(), out.as_slice_mut())
        else {
            return Err(mask_layout_error());
        };
        if m.len() != h * w || need.len() != h * w {
            return Err(mask_layout_error());
        }
        let bit = camera_bit(c as u16);
        // Each row alone: the sampled texels mapped a batch at a time (`map_batch` gives
        // `map`'s bits), the others 0. Coarse bands of rows, not per-row tasks (per-row rayon
        // tasks lost to the serial loop on 2 loaded cores: 126–760 ms against 36 ms).
        let row_len = (w * CHANNELS).max(1);
        let mut rows: Vec<&mut [f32]> = dst.chunks_mut(row_len).collect();
        let row = |r: usize, d: &mut &mut [f32], cols: &mut Vec<u32>| {
            cols.clear();
            for (col, o) in d.chunks_exact_mut(CHANNELS).enumerate() {
                let i = r * w + col;
                if need[i] & bit != 0 && m[i] {
                    cols.push(col as u32);
                } else if written.is_none_or(|p| (p[i] | need[i]) & bit != 0) {
                    o.fill(0.0);
                }
            }
            mapper.map_columns(c, &src[r * row_len..(r + 1) * row_len], cols, d);
        };
        for_row_bands_with(&mut rows, par.is_rayon(), || Vec::with_capacity(w), row);
    }
    Ok(())
}

/// The 4-neighbour texel pairs (right, down) whose labels differ, both labelled: the links
/// [`seam_jump`] measures, listed once per frame so that the three jumps of a frame (raw,
/// matched, final) visit only them instead of the whole texture. Grouped by the row of their
/// first texel and summed row by row in [`SeamPairs::jump`], exactly as [`seam_jump`] does, so
/// both give the same bits.
#[derive(Debug, Default)]
struct SeamPairs {
    /// `[i, j]` texel indices, rows in order, within a row by column then right before down.
    pairs: Vec<[u32; 2]>,
    /// End of every row's pairs in `pairs`.
    row_end: Vec<u32>,
}

/// Rows per task when listing [`SeamPairs`] (fixed: the list does not depend on it).
const PAIR_ROWS: usize = 16;

impl SeamPairs {
    /// Lists the pairs of `labels` (`h × w`, row-major).
    fn rebuild(&mut self, labels: &[u16], h: usize, w: usize) {
        self.pairs.clear();
        self.row_end.clear();
        if labels.len() != h * w {
            return;
        }
        let rows = |r0: usize| {
            let (mut pairs, mut ends) = (Vec::new(), Vec::new());
            for r in r0..(r0 + PAIR_ROWS).min(h) {
                for c in 0..w {
                    let i = r * w + c;
                    let a = labels[i];
                    if a == NO_LABEL {
                        continue;
                    }
                    let mut add = |j: usize| {
                        let b = labels[j];
                        if b != NO_LABEL && b != a {
                            pairs.push([i as u32, j as u32]);
                        }
                    };
                    if c + 1 < w {
                        add(i + 1);
                    }
                    if r + 1 < h {
                        add(i + w);
                    }
                }
                ends.push(pairs.len());
            }
            (pairs, ends)
        };
        let starts: Vec<usize> = (0..h).step_by(PAIR_ROWS).collect();
        #[cfg(feature = "rayon")]
        let parts: Vec<(Vec<[u32; 2]>, Vec<usize>)> = {
            use rayon::prelude::*;
            starts.par_iter().map(|&r| rows(r)).collect()
        };
        #[cfg(not(feature = "rayon"))]
        let parts: Vec<(Vec<[u32; 2]>, Vec<usize>)> = starts.iter().map(|&r| rows(r)).collect();
        for (pairs, ends) in parts {
            let base = self.pairs.len();
            self.pairs.extend_from_slice(&pairs);
            self.row_end.extend(ends.iter().map(|&e| (base + e) as u32));
        }
    }

    /// Mean `(1/ch) Σ_k |a_k − b_k|` over the pairs, with `at(i)` the `ch` channels of texel
    /// `i` (0 without pairs).
    fn jump<'a>(&self, ch: usize, at: impl Fn(usize) -> &'a [f32]) -> f64 {
        let (mut sum, mut n) = (0.0f64, 0usize);
        let mut start = 0usize;
        for &end in &self.row_end {
            let mut rs = 0.0f64;
            for &[i, j] in &self.pairs[start..end as usize] {
                let (a, b) = (at(i as usize), at(j as usize));
                let d: f32 = (0..ch).map(|k| (a[k] - b[k]).abs()).sum();
                rs += f64::from(d) / ch as f64;
            }
            n += end as usize - start;
            sum += rs;
            start = end as usize;
        }
        if n == 0 { 0.0 } else { sum / n as f64 }
    }
}

/// [`seam_jump`] of the mosaic of `layers` under `labels` (texel `i` from `layers[labels[i]]`)
/// over `pairs`, without building the mosaic.
fn layers_jump(pairs: &SeamPairs, layers: &[Image], labels: &[u16]) -> Result<f64> {
    let px: Vec<&[f32]> = layers
        .iter()
        .map(|l| {
            l.as_slice().ok_or_else(|| TexError::InvalidParameter {
                name: "layers",
                message: "a layer is not in standard (row-major) layout".into(),
            })
        })
        .collect::<Result<_>>()?;
    if let Some(&[i, _]) = pairs.pairs.iter().find(|&&[i, j]| {
        [i, j].iter().any(|&t| {
            px.get(labels[t as usize] as usize)
                .is_none_or(|l| l.len() < CHANNELS * (t as usize + 1))
        })
    }) {
        return Err(TexError::InvalidParameter {
            name: "layers",
            message: format!("texel {i}'s label names no layer of the texture's size"),
        });
    }
    Ok(pairs.jump(CHANNELS, |t| {
        let d = px[labels[t] as usize];
        &d[t * CHANNELS..(t + 1) * CHANNELS]
    }))
}

/// Mean colour difference `⅓ Σ_k |a_k − b_k|` between 4-neighbour texels of `img` whose
/// labels differ (both labelled, `labels` row-major): the colour jump across label seams on the
/// texture grid. (The Poisson report measures the same over its texel graph, which also links
/// texels across UV seams.)
#[must_use]
pub fn seam_jump(img: &Image, labels: &[u16]) -> f64 {
    let (h, w, ch) = img.dim();
    if labels.len() != h * w || ch == 0 {
        return 0.0;
    }
    let owned;
    let data: &[f32] = match img.as_slice() {
        Some(d) => d,
        None => {
            owned = img.iter().copied().collect::<Vec<f32>>();
            &owned
        }
    };
    // Per row: the links to the right and down. Row sums are added in row order, so the
    // result does not depend on the threads.
    let row_sum = |r: usize| {
        let (mut sum, mut n) = (0.0f64, 0usize);
        let mut add = |i: usize, j: usize| {
            let (a, b) = (labels[i], labels[j]);
            if a == NO_LABEL || b == NO_LABEL || a == b {
                return;
            }
            let d: f32 = (0..ch)
                .map(|k| (data[i * ch + k] - data[j * ch + k]).abs())
                .sum();
            sum += f64::from(d) / ch as f64;
            n += 1;
        };
        for c in 0..w {
            let i = r * w + c;
            if c + 1 < w {
                add(i, i + 1);
            }
            if r + 1 < h {
                add(i, i + w);
            }
        }
        (sum, n)
    };
    #[cfg(feature = "rayon")]
    let rows: Vec<(f64, usize)> = {
        use rayon::prelude::*;
        (0..h).into_par_iter().map(row_sum).collect()
    };
    #[cfg(not(feature = "rayon"))]
    let rows: Vec<(f64, usize)> = (0..h).map(row_sum).collect();
    let (sum, n) = rows
        .iter()
        .fold((0.0f64, 0usize), |(s, k), &(rs, rn)| (s + rs, k + rn));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use facecore::synthetic::{SyntheticActor, SyntheticConfig};

    const SIZE: usize = 128;

    fn actor() -> SyntheticActor {
        SyntheticActor::new(
            SyntheticConfig {
                triangles: 2_000,
                texture_size: SIZE,
                image_width: 160,
                image_height: 120,
                camera_gains: true,
                ..SyntheticConfig::default()
            }
            .with_frames_per_clip(3),
        )
        .expect("actor")
    }

    /// A report without its timings.
    fn figures(r: &FrameReport) -> FrameReport {
        FrameReport {
            sampling_s: 0.0,
            colour_s: 0.0,
            blend_s: 0.0,
            ..r.clone()
        }
    }

    /// `build_clip` (pass 2 reusing pass 1's visibility) gives the textures, labels, layers
    /// and figures of `label_clip` followed by `texture_frame` on every frame (which
    /// rasterizes the visibility again), bit for bit; the kept flags are the frame's own.
    #[test]
    fn build_clip_reusing_pass_one_visibility_equals_texture_frame() {
        let a = actor();
        let poses: Vec<Pose> = (0..3).map(|f| a.pose(f)).collect();
        let frames: Vec<Vec<Image>> = (0..3).map(|f| a.render(f)).collect();
        let mut clip = Vec::new();
        let mut b =
            TextureBuilder::new(&a.mesh, &a.rig, SIZE, TextureConfig::default()).expect("builder");
        let report = b
            .build_clip(
                &poses,
                |i| Ok(frames[i].as_slice()),
                |out| {
                    clip.push((
                        out.texture.clone(),
                        out.texel_labels.to_vec(),
                        out.layers.to_vec(),
                        out.valid.to_vec(),
                        figures(out.report),
                    ));
                    Ok(())
                },
                |_, _| {},
            )
            .expect("clip");
        assert_eq!(report.frames, 3);

        let mut b =
            TextureBuilder::new(&a.mesh, &a.rig, SIZE, TextureConfig::default()).expect("builder");
        let labels = b
            .label_clip(&poses, |i| Ok(frames[i].as_slice()), |_| {})
            .expect("labels");
        assert_eq!(labels.report, report.labelling);
        assert_eq!(labels.visible.len(), 3);
        for (f, (pose, images)) in poses.iter().zip(&frames).enumerate() {
            let vis = crate::visibility::compute_visibility(
                &a.mesh,
                &a.rig,
                pose,
                &b.config().energy.visibility,
            )
            .expect("visibility");
            assert_eq!(labels.visible[f], vis.visible, "frame {f}");
            let r = b
                .texture_frame(pose, images, &labels.labels[f])
                .expect("frame");
            let (tex, lab, layers, valid, rep) = &clip[f];
            assert_eq!(b.texture(), tex, "frame {f}");
            assert_eq!(b.texel_labels(), lab.as_slice(), "frame {f}");
            assert_eq!(b.layers().0, layers.as_slice(), "frame {f}");
            assert_eq!(b.layers().1, valid.as_slice(), "frame {f}");
            assert_eq!(&figures(&r), rep, "frame {f}");
        }
    }

    /// The twin given the flags gives `texture_frame`'s result; flags of the wrong length are
    /// a typed error.
    #[test]
    fn texture_frame_with_visibility_equals_texture_frame() {
        let a = actor();
        let poses: Vec<Pose> = (0..2).map(|f| a.pose(f)).collect();
        let frames: Vec<Vec<Image>> = (0..2).map(|f| a.render(f)).collect();
        let mut b =
            TextureBuilder::new(&a.mesh, &a.rig, SIZE, TextureConfig::default()).expect("builder");
        let labels = b
            .label_clip(&poses, |i| Ok(frames[i].as_slice()), |_| {})
            .expect("labels");
        let mut twin =
            TextureBuilder::new(&a.mesh, &a.rig, SIZE, TextureConfig::default()).expect("builder");
        for f in 0..2 {
            let r = b
                .texture_frame(&poses[f], &frames[f], &labels.labels[f])
                .expect("frame");
            let s = twin
                .texture_frame_with_visibility(
                    &poses[f],
                    &frames[f],
                    &labels.labels[f],
                    &labels.visible[f],
                )
                .expect("frame");
            assert_eq!(figures(&r), figures(&s), "frame {f}");
            assert_eq!(b.texture(), twin.texture(), "frame {f}");
        }
        let short = &labels.visible[0][1..];
        assert!(matches!(
            twin.texture_frame_with_visibility(&poses[0], &frames[0], &labels.labels[0], short),
            Err(TexError::InvalidParameter {
                name: "visible",
                ..
            })
        ));
    }
}
