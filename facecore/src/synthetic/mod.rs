//! The synthetic test actor: a procedural head filmed by four calibrated cameras, with ground
//! truth for every stage of the pipeline.
//!
//! Everything is deterministic from [`SyntheticConfig::seed`] (SplitMix64 and value noise of
//! our own, no external randomness), so the same seed gives bit-identical meshes, textures and
//! images on every machine, serial or parallel.
//!
//! | part | what it is | module |
//! |---|---|---|
//! | mesh | a procedural head (skull, brow, eye sockets, nose, cheeks, lips, chin), ~0.18 m wide, facing `+Z`, up `+Y`, open at the neck; 5k–20k triangles; two UV charts (face, back) with seams; the `jaw` blendshape (eq. 3), and the `brow` blendshape when [`SyntheticConfig::brow_blendshape`] is set | [`head`] |
//! | texture | skin tone, blotches, pores, freckles, hair, brows, eyes, lips, with a baked soft light, evaluated analytically from UV at any size and band-limited to it | [`texture`] |
//! | expressions | neutral/idle, blink, smile, talk, surprise as texture-space animation; the jaw weight follows the mouth, the brow weight the brow raise | [`expressions`] |
//! | rig | four cameras over the front of the head (±30° and ±14° yaw, ±8–10° pitch, 0.8 m) | [`rig`] |
//! | motion | head rotation ≤ 15° and translation of a few cm about the model centre; a lighting gain per clip | [`motion`] |
//! | rendering | z-buffer rasterization of the posed, deformed mesh, bilinear texture lookup, 2×2 supersampling, optional noise | [`render`] |
//!
//! Ground truth per frame: the [`Pose`] (`X = R (v + λ b_jaw) + t`, or
//! `X = R (v + λ₀ b_jaw + λ₁ b_brow) + t` with the brow blendshape), the jaw weight, the true
//! texture ([`SyntheticActor::texture`], computed on demand: no frame is kept), the lighting
//! gain and the clip. The clip annotations are [`SyntheticActor::clips`].
//!
//! # One blendshape or two
//! By default the proxy has the paper's single `jaw` blendshape and a brow raise is painted:
//! the brows move in the texture, which the rigid-plus-jaw tracker treats as outliers (the
//! default actor's figures are measured that way). With
//! [`SyntheticConfig::with_brow_blendshape`] the brow raise becomes geometry instead: the mesh
//! gets a second blendshape `brow` ([`head::brow_blendshape`]), poses carry
//! `blend = [jaw, brow]`, and the painted brows stay still in UV, so a tracker with both
//! shapes can recover both weights. The default stays the paper's, so the main job's figures
//! keep measuring the paper's model.
//!
//! # Example
//! ```
//! use facecore::synthetic::{SyntheticActor, SyntheticConfig};
//! let actor = SyntheticActor::new(SyntheticConfig::small())?;
//! let views = actor.render(3);               // one image per camera
//! assert_eq!(views.len(), 4);
//! assert_eq!(views[0].dim(), (180, 320, 3));
//! let pose = actor.pose(3);                  // ground truth
//! assert_eq!(pose.blend.len(), 1);           // the jaw weight
//! let texture = actor.texture(3, 256);       // the true texture of frame 3
//! assert_eq!(texture.dim(), (256, 256, 3));
//! # Ok::<(), facecore::CoreError>(())
//! ```

mod cache;
mod capture;
pub mod expressions;
pub mod head;
pub mod motion;
pub mod noise;
pub mod render;
pub mod rig;
pub mod texture;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use nalgebra::{Point2, Point3};

use crate::camera::{CameraId, Distortion};
use crate::clip::ClipSpan;
use crate::error::{CoreError, Result};
use crate::image::Image;
use crate::mesh::TriMesh;
use crate::pose::{Pose, rotation_exp};
use crate::raster::{RasterBuffer, ScreenVertex, rasterize_view};
use crate::rig::Rig;

pub use cache::{CONFIG_STAMP, SYNTHETIC_TOOL};
pub use expressions::{Expression, ExpressionState, expression_state};
pub use head::Landmark;
use head::UnmodelledOffsets;
use motion::HeadMotion;
use noise::derive_seed;
use texture::TextureBase;

/// One clip of the script: an expression held for a number of frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptClip {
    /// The expression.
    pub expression: Expression,
    /// Its length in frames (at least 1).
    pub frames: usize,
}

/// The default script, with the frame counts of [`SyntheticConfig::default`] (at 30 fps:
/// 2 s neutral, 1 s blink, 2 s smile, 3 s talk, 1.5 s surprise, 1.5 s neutral).
pub const DEFAULT_SCRIPT: [(Expression, usize); 6] = [
    (Expression::Neutral, 60),
    (Expression::Blink, 30),
    (Expression::Smile, 60),
    (Expression::Talk, 90),
    (Expression::Surprise, 45),
    (Expression::Neutral, 45),
];

/// Configuration of the synthetic actor. `Default` gives realistic sizes (12k triangles,
/// 1024² texture, 1280×720 images, 330 frames at 30 fps); [`SyntheticConfig::small`] gives
/// sizes for fast tests.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticConfig {
    /// Seed of everything random (skin, motion, lighting, noise).
    pub seed: u64,
    /// About this many triangles (the grid is rounded; [`MIN_TRIANGLES`]–[`MAX_TRIANGLES`]).
    pub triangles: usize,
    /// Size of the true texture the cameras film (square, texels); renders use a coarser
    /// level when the images are small (see [`SyntheticActor::render_texture_size`]).
    pub texture_size: usize,
    /// Image width of every camera, pixels.
    pub image_width: usize,
    /// Image height of every camera, pixels.
    pub image_height: usize,
    /// Frame rate, frames per second (expression timing and head motion use it).
    pub fps: f64,
    /// The clips, in order.
    pub script: Vec<ScriptClip>,
    /// Standard deviation of the Gaussian image noise (in `[0, 1]` units; 0 = none).
    pub noise_sigma: f32,
    /// Per-camera colour gains ([`rig::CAMERA_GAINS`]) instead of all 1.
    pub camera_gains: bool,
    /// A lighting gain and tint per clip (the first clip at 1).
    pub lighting_changes: bool,
    /// Small deformations the proxy mesh cannot express (cheeks in a smile, brows in
    /// surprise unless [`Self::brow_blendshape`] models them) in the rendered geometry.
    pub unmodelled_deformation: bool,
    /// Give the proxy a second blendshape, `brow` (the brow raise as geometry; see the module
    /// docs). Default false: the paper's jaw alone.
    pub brow_blendshape: bool,
    /// Scale of the head motion: 1 = rotations up to 15°, translations up to ~2 cm; 0 = still.
    pub motion_scale: f64,
    /// Supersampling factor per image axis (1–4).
    pub supersample: usize,
    /// Distance of the cameras from the head centre, metres.
    pub camera_distance: f64,
    /// Lens distortion of every camera (zero by default): the views are rendered through it
    /// (the rasterizer projects through the lens, see [`crate::camera`]) and `rig.json` carries
    /// it. [`rig::TYPICAL_LENS`] is a calibrated-lens-like model.
    pub distortion: Distortion,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        SyntheticConfig {
            seed: 42,
            triangles: 12_000,
            texture_size: 1024,
            image_width: 1280,
            image_height: 720,
            fps: 30.0,
            script: DEFAULT_SCRIPT
                .iter()
                .map(|&(expression, frames)| ScriptClip { expression, frames })
                .collect(),
            noise_sigma: 0.0,
            camera_gains: false,
            lighting_changes: true,
            unmodelled_deformation: false,
            brow_blendshape: false,
            motion_scale: 1.0,
            supersample: 2,
            camera_distance: 0.8,
            distortion: Distortion::NONE,
        }
    }
}

impl SyntheticConfig {
    /// Small sizes for tests: 6k triangles, 256² texture, 320×180 images, 10 frames per clip.
    #[must_use]
    pub fn small() -> Self {
        SyntheticConfig {
            triangles: 6_000,
            texture_size: 256,
            image_width: 320,
            image_height: 180,
            ..SyntheticConfig::default()
        }
        .with_frames_per_clip(10)
    }

    /// The same script with every clip `n` frames long (at least 1).
    #[must_use]
    pub fn with_frames_per_clip(mut self, n: usize) -> Self {
        for c in &mut self.script {
            c.frames = n.max(1);
        }
        self
    }

    /// [`SyntheticConfig::with_total_frames`] for a count a user gave: refused when it is 0 or
    /// beyond [`crate::limits::MAX_FRAMES`] (instead of being raised to one frame per clip).
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] for 0; [`CoreError::TooLarge`] beyond the bound.
    pub fn try_with_total_frames(self, total: usize) -> Result<Self> {
        crate::limits::check_frame_count("frame count", total)?;
        Ok(self.with_total_frames(total))
    }

    /// The same script scaled to about `total` frames (every clip at least 1 frame; the last
    /// clip takes the rounding).
    #[must_use]
    pub fn with_total_frames(mut self, total: usize) -> Self {
        let old: usize = self.script.iter().map(|c| c.frames).sum();
        let n = self.script.len();
        if n == 0 || old == 0 {
            return self;
        }
        let total = total.max(n);
        let mut used = 0;
        for (i, c) in self.script.iter_mut().enumerate() {
            let f = if i + 1 == n {
                total.saturating_sub(used).max(1)
            } else {
                ((c.frames as f64 * total as f64 / old as f64).round() as usize)
                    .clamp(1, total - used - (n - 1 - i))
            };
            c.frames = f;
            used += f;
        }
        self
    }

    /// The same configuration with (`true`) or without the `brow` blendshape
    /// ([`SyntheticConfig::brow_blendshape`]).
    #[must_use]
    pub fn with_brow_blendshape(mut self, brow: bool) -> Self {
        self.brow_blendshape = brow;
        self
    }

    /// The same configuration with images of `width × height`.
    #[must_use]
    pub fn with_image_size(mut self, width: usize, height: usize) -> Self {
        self.image_width = width;
        self.image_height = height;
        self
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] naming the field and its valid range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, message: String| {
            Err(CoreError::InvalidParameter { name, message })
        };
        if !(MIN_TRIANGLES..=MAX_TRIANGLES).contains(&self.triangles) {
            return bad(
                "triangles",
                format!(
                    "{} is outside {MIN_TRIANGLES}–{MAX_TRIANGLES}",
                    self.triangles
                ),
            );
        }
        let (tmin, tmax) = (
            crate::limits::MIN_TEXTURE_SIZE,
            crate::limits::MAX_TEXTURE_SIZE,
        );
        if !(tmin..=tmax).contains(&self.texture_size) {
            return bad(
                "texture_size",
                format!("{} is outside {tmin}–{tmax}", self.texture_size),
            );
        }
        if self.image_width < 8 || self.image_height < 8 {
            return bad(
                "image size",
                format!(
                    "{}×{}: each side must be at least 8",
                    self.image_width, self.image_height
                ),
            );
        }
        crate::limits::check_image_size(
            "synthetic image size",
            self.image_width,
            self.image_height,
        )?;
        let frames: usize = self
            .script
            .iter()
            .map(|c| c.frames)
            .fold(0, usize::saturating_add);
        crate::limits::check_frame_count("synthetic frames", frames)?;
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return bad("fps", format!("{} must be positive", self.fps));
        }
        if self.script.is_empty() {
            return bad("script", "the script has no clips; add at least one".into());
        }
        if let Some(i) = self.script.iter().position(|c| c.frames == 0) {
            return bad(
                "script",
                format!("clip {i} has 0 frames; every clip needs at least 1"),
            );
        }
        if !(self.noise_sigma.is_finite() && self.noise_sigma >= 0.0) {
            return bad(
                "noise_sigma",
                format!("{} must be finite and ≥ 0", self.noise_sigma),
            );
        }
        if !(self.motion_scale.is_finite() && (0.0..=2.0).contains(&self.motion_scale)) {
            return bad(
                "motion_scale",
                format!("{} is outside 0–2", self.motion_scale),
            );
        }
        if !(1..=4).contains(&self.supersample) {
            return bad(
                "supersample",
                format!("{} is outside 1–4", self.supersample),
            );
        }
        if !(self.camera_distance.is_finite() && (0.35..=10.0).contains(&self.camera_distance)) {
            return bad(
                "camera_distance",
                format!(
                    "{} m is outside 0.35–10 m (the head must lie in front)",
                    self.camera_distance
                ),
            );
        }
        Ok(())
    }
}

/// Fewest triangles of the head (coarser grids would let the face chart spill into the back
/// chart's UV range).
pub const MIN_TRIANGLES: usize = 2_000;
/// Most triangles of the head.
pub const MAX_TRIANGLES: usize = 200_000;

/// The ground truth of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTruth {
    /// Frame index.
    pub frame: usize,
    /// Head pose (model → world) with the blendshape weights `[jaw]`, or `[jaw, brow]` with
    /// the brow blendshape.
    pub pose: Pose,
    /// The jaw blendshape's weight (`pose.blend[0]`).
    pub jaw: f64,
    /// Index of the clip in [`SyntheticActor::clips`].
    pub clip: usize,
    /// The clip's expression.
    pub expression: Expression,
    /// The animated face parameters.
    pub state: ExpressionState,
    /// Lighting gain per channel (multiplies the albedo; part of [`SyntheticActor::texture`]).
    pub lighting: [f32; 3],
}

/// A landmark's projection into one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Fiducial {
    /// The camera.
    pub camera: CameraId,
    /// The landmark's name.
    pub name: &'static str,
    /// The mesh vertex.
    pub vertex: usize,
    /// Pixel coordinates (centres at integers).
    pub uv: Point2<f64>,
    /// Inside the image and not hidden by the head (z-buffer test, 3 mm tolerance).
    pub visible: bool,
}

/// Depth tolerance of the fiducial visibility test, metres.
const VISIBILITY_TOLERANCE: f64 = 0.003;

/// The synthetic actor: mesh, rig, script and renderer. Frames are computed on demand.
#[derive(Debug)]
pub struct SyntheticActor {
    /// The configuration it was built from.
    pub config: SyntheticConfig,
    /// The proxy mesh with its `jaw` blendshape, and `brow` when configured (what tracking and
    /// texturing get).
    pub mesh: TriMesh,
    /// The calibrated cameras.
    pub rig: Rig,
    /// Clip annotations, one per script clip, consecutive.
    pub clips: Vec<ClipSpan>,
    /// Landmark vertices for fiducials (eye corners, brows, nose, mouth, chin, cheeks).
    pub landmarks: Vec<Landmark>,
    /// Colour gain of every camera.
    pub camera_gains: Vec<[f32; 3]>,
    expressions: Vec<Expression>,
    lighting: Vec<[f32; 3]>,
    motion: HeadMotion,
    unmodelled: UnmodelledOffsets,
    centre: Point3<f64>,
    textures: Mutex<HashMap<usize, Arc<TextureBase>>>,
}

impl Clone for SyntheticActor {
    fn clone(&self) -> Self {
        SyntheticActor {
            config: self.config.clone(),
            mesh: self.mesh.clone(),
            rig: self.rig.clone(),
            clips: self.clips.clone(),
            landmarks: self.landmarks.clone(),
            camera_gains: self.camera_gains.clone(),
            expressions: self.expressions.clone(),
            lighting: self.lighting.clone(),
            motion: self.motion.clone(),
            unmodelled: self.unmodelled.clone(),
            centre: self.centre,
            textures: Mutex::new(self.texture_cache().clone()),
        }
    }
}

impl SyntheticActor {
    /// Builds the actor (mesh, rig, script); textures are evaluated when first asked for.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] for an invalid configuration (see
    /// [`SyntheticConfig::validate`]).
    pub fn new(config: SyntheticConfig) -> Result<Self> {
        config.validate()?;
        let head = head::build_head(config.triangles)?;
        let unmodelled = UnmodelledOffsets::new(&head);
        let brow = config.brow_blendshape.then(|| head::brow_blendshape(&head));
        let mut mesh = head.mesh;
        if let Some(b) = brow {
            mesh.add_blendshape(b)?;
        }
        let centre = mesh.centre();
        let rig = rig::synthetic_rig(
            config.image_width,
            config.image_height,
            config.camera_distance,
            centre,
        )?
        .with_distortion(config.distortion)?;
        let mut clips = Vec::with_capacity(config.script.len());
        let mut first = 0;
        for c in &config.script {
            clips.push(ClipSpan::new(
                c.expression.label()?,
                first,
                first + c.frames - 1,
            )?);
            first += c.frames;
        }
        let lighting = if config.lighting_changes {
            motion::clip_lighting(config.seed, clips.len())
        } else {
            vec![[1.0; 3]; clips.len()]
        };
        let camera_gains = rig
            .cameras
            .iter()
            .enumerate()
            .map(|(i, _)| {
                if config.camera_gains {
                    rig::CAMERA_GAINS[i % rig::CAMERA_GAINS.len()]
                } else {
                    [1.0; 3]
                }
            })
            .collect();
        Ok(SyntheticActor {
            expressions: config.script.iter().map(|c| c.expression).collect(),
            motion: HeadMotion::new(config.seed, config.motion_scale),
            config,
            mesh,
            rig,
            clips,
            landmarks: head.landmarks,
            camera_gains,
            lighting,
            unmodelled,
            centre,
            textures: Mutex::new(HashMap::new()),
        })
    }

    /// Number of frames of the script.
    #[must_use]
    pub fn num_frames(&self) -> usize {
        self.clips.last().map_or(0, |c| c.last + 1)
    }

    /// Index of the clip holding `frame` (frames beyond the script belong to the last clip).
    #[must_use]
    pub fn clip_index(&self, frame: usize) -> usize {
        self.clips
            .iter()
            .position(|c| frame <= c.last)
            .unwrap_or(self.clips.len().saturating_sub(1))
    }

    /// The animated face parameters at `frame` (beyond the script, the last clip's final state).
    #[must_use]
    pub fn expression_state(&self, frame: usize) -> ExpressionState {
        let i = self.clip_index(frame);
        let c = &self.clips[i];
        expression_state(
            self.expressions[i],
            frame.saturating_sub(c.first),
            c.len(),
            self.config.fps,
            derive_seed(self.config.seed, noise::STREAM_EXPRESSION + i as u64),
        )
    }

    /// The expression of the clip holding `frame`.
    #[must_use]
    pub fn expression(&self, frame: usize) -> Expression {
        self.expressions[self.clip_index(frame)]
    }

    /// The jaw blendshape's weight at `frame`, in `[0, 1]`.
    #[must_use]
    pub fn jaw_weight(&self, frame: usize) -> f64 {
        self.expression_state(frame).jaw_weight()
    }

    /// The true blendshape weights at `frame`, in the mesh's order: `[jaw]`, or `[jaw, brow]`
    /// with the brow blendshape.
    #[must_use]
    pub fn blend_weights(&self, frame: usize) -> Vec<f64> {
        let state = self.expression_state(frame);
        let mut w = vec![state.jaw_weight()];
        if self.config.brow_blendshape {
            w.push(state.brow_weight());
        }
        w
    }

    /// The true head pose at `frame`: a rotation about the model centre (mesh bounding-box
    /// centre) and a translation, with `blend` = [`SyntheticActor::blend_weights`].
    #[must_use]
    pub fn pose(&self, frame: usize) -> Pose {
        let (omega, offset) = self.motion.at(frame as f64 / self.config.fps);
        Pose::about_centre(
            rotation_exp(&omega),
            &self.centre,
            offset,
            self.blend_weights(frame),
        )
    }

    /// The lighting gain per channel at `frame` (constant over a clip).
    #[must_use]
    pub fn lighting(&self, frame: usize) -> [f32; 3] {
        self.lighting[self.clip_index(frame)]
    }

    /// All ground truth of `frame` except the texture.
    #[must_use]
    pub fn ground_truth(&self, frame: usize) -> FrameTruth {
        let clip = self.clip_index(frame);
        let pose = self.pose(frame);
        let state = self.expression_state(frame);
        FrameTruth {
            frame,
            jaw: pose.blend[0],
            pose,
            clip,
            expression: self.expressions[clip],
            state,
            lighting: self.lighting[clip],
        }
    }

    fn texture_cache(&self) -> std::sync::MutexGuard<'_, HashMap<usize, Arc<TextureBase>>> {
        // A poisoned cache only means another thread panicked while inserting; its content
        // (complete entries only) is still valid.
        self.textures.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The static texture layer at `size`, cached. It is computed outside the lock, so that
    /// nested parallel callers can never deadlock.
    fn texture_base(&self, size: usize) -> Arc<TextureBase> {
        if let Some(b) = self.texture_cache().get(&size) {
            return Arc::clone(b);
        }
        let b = Arc::new(TextureBase::new(
            derive_seed(self.config.seed, noise::STREAM_TEXTURE),
            size,
        ));
        Arc::clone(self.texture_cache().entry(size).or_insert(b))
    }

    /// The texture of an arbitrary face state at `size × size`, every channel times `gain`.
    #[must_use]
    pub fn texture_for_state(&self, state: &ExpressionState, size: usize, gain: [f32; 3]) -> Image {
        self.texture_base(size).texture(state, gain)
    }

    /// The face state the texture of `frame` shows: [`SyntheticActor::expression_state`],
    /// without the brow raise when the `brow` blendshape carries it (the brows then move with the
    /// mesh, not in UV).
    #[must_use]
    pub fn texture_state(&self, frame: usize) -> ExpressionState {
        let mut state = self.expression_state(frame);
        if self.config.brow_blendshape {
            state.brow_raise = 0.0;
        }
        state
    }

    /// The true texture of `frame` at `size × size`: the albedo with the baked soft light, the
    /// frame's expression ([`SyntheticActor::texture_state`]), times the clip's lighting gain —
    /// what an ideal camera (gain 1) sees, so a mosaic of the camera images should reproduce it.
    #[must_use]
    pub fn texture(&self, frame: usize, size: usize) -> Image {
        self.texture_for_state(&self.texture_state(frame), size, self.lighting(frame))
    }

    /// The albedo of `frame` (its expression, without the clip's lighting gain).
    #[must_use]
    pub fn albedo(&self, frame: usize, size: usize) -> Image {
        self.texture_for_state(&self.texture_state(frame), size, [1.0; 3])
    }

    /// The neutral face, evenly lit (gain 1): the "still camera" texture.
    #[must_use]
    pub fn still_texture(&self, size: usize) -> Image {
        self.texture_for_state(&ExpressionState::neutral(), size, [1.0; 3])
    }

    /// The texture size renders sample: about half a texel per supersample, between 64 and
    /// [`SyntheticConfig::texture_size`] (a coarser "mip level" for small images, so that they
    /// are not aliased).
    #[must_use]
    pub fn render_texture_size(&self) -> usize {
        let c = &self.config;
        let want = (c.supersample * c.image_width.max(c.image_height)).div_ceil(2);
        (want.div_ceil(32) * 32).clamp(64, c.texture_size.max(64))
    }

    /// Model-space vertex positions at `frame`: the blendshapes at their weights (eq. 3), plus
    /// the unmodelled deformation when configured.
    #[must_use]
    pub fn model_positions(&self, frame: usize) -> Vec<Point3<f64>> {
        let state = self.expression_state(frame);
        let mut pts = self.mesh.deformed(&self.blend_weights(frame));
        // With the brow blendshape the brows are modelled, not an unmodelled deformation.
        let brows = if self.config.brow_blendshape {
            0.0
        } else {
            state.brow_raise
        };
        if self.config.unmodelled_deformation && (state.smile > 0.0 || brows > 0.0) {
            for ((p, c), b) in pts
                .iter_mut()
                .zip(&self.unmodelled.cheeks)
                .zip(&self.unmodelled.brows)
            {
                *p += c * state.smile + b * brows;
            }
        }
        pts
    }

    /// World-space vertex positions at `frame` (the posed [`SyntheticActor::model_positions`]).
    #[must_use]
    pub fn world_positions(&self, frame: usize) -> Vec<Point3<f64>> {
        let pose = self.pose(frame);
        self.model_positions(frame)
            .iter()
            .map(|p| pose.transform(p))
            .collect()
    }

    fn view_job<'a>(
        &'a self,
        frame: usize,
        cam: usize,
        world: &'a [Point3<f64>],
        texture: &'a Image,
    ) -> render::ViewJob<'a> {
        render::ViewJob {
            cam: &self.rig.cameras[cam],
            mesh: &self.mesh,
            world,
            texture,
            gain: self.camera_gains[cam],
            supersample: self.config.supersample,
            noise_sigma: self.config.noise_sigma,
            noise_seed: derive_seed(
                self.config.seed,
                noise::STREAM_IMAGE_NOISE ^ ((frame as u64) << 8) ^ cam as u64,
            ),
            background_seed: derive_seed(self.config.seed, noise::STREAM_BACKGROUND + cam as u64),
        }
    }

    fn render_texture(&self, frame: usize) -> Image {
        self.texture(frame, self.render_texture_size())
    }

    /// Renders `frame` in every camera (in parallel with the `rayon` feature; identical to
    /// rendering the cameras one by one with [`SyntheticActor::render_camera`]).
    #[must_use]
    pub fn render(&self, frame: usize) -> Vec<Image> {
        let world = self.world_positions(frame);
        let texture = self.render_texture(frame);
        let job = |c: usize| render::render_view(&self.view_job(frame, c, &world, &texture));
        #[cfg(feature = "rayon")]
        {
            use rayon::prelude::*;
            (0..self.rig.cameras.len())
                .into_par_iter()
                .map(job)
                .collect()
        }
        #[cfg(not(feature = "rayon"))]
        {
            (0..self.rig.cameras.len()).map(job).collect()
        }
    }

    /// Renders `frame` in one camera.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] when the camera does not exist.
    pub fn render_camera(&self, frame: usize, camera: CameraId) -> Result<Image> {
        if camera.0 >= self.rig.cameras.len() {
            return Err(CoreError::InvalidParameter {
                name: "camera",
                message: format!(
                    "camera {} does not exist; the rig has {}",
                    camera.0,
                    self.rig.cameras.len()
                ),
            });
        }
        let world = self.world_positions(frame);
        let texture = self.render_texture(frame);
        Ok(render::render_view(
            &self.view_job(frame, camera.0, &world, &texture),
        ))
    }

    /// The visible landmarks at `frame` as a dataset keyframe (`fiducials.json`'s form).
    #[must_use]
    pub fn keyframe(&self, frame: usize) -> crate::dataset::Keyframe {
        let points = self
            .fiducials(frame)
            .into_iter()
            .filter(|f| f.visible)
            .map(|f| crate::dataset::FiducialPoint {
                camera: self.rig.cameras[f.camera.0].name.clone(),
                vertex: f.vertex,
                uv: [f.uv.x, f.uv.y],
            })
            .collect();
        crate::dataset::Keyframe { frame, points }
    }

    /// Projections of every landmark into every camera at `frame`, with visibility.
    #[must_use]
    pub fn fiducials(&self, frame: usize) -> Vec<Fiducial> {
        let world = self.world_positions(frame);
        let mut out = Vec::new();
        let mut buf = RasterBuffer::new(1, 1);
        let mut scratch: Vec<ScreenVertex> = Vec::new();
        for (ci, cam) in self.rig.cameras.iter().enumerate() {
            rasterize_view(cam, &world, &self.mesh.triangles, &mut buf, &mut scratch);
            for l in &self.landmarks {
                let p = world[l.vertex];
                let z = cam.to_camera(&p).z;
                let Some(uv) = cam.project(&p) else {
                    continue;
                };
                let visible = cam.contains(&uv) && {
                    let (c, r) = (uv.x.round() as usize, uv.y.round() as usize);
                    let c = c.min(cam.width - 1);
                    let r = r.min(cam.height - 1);
                    f64::from(buf.depth[buf.index(r, c)]) >= z - VISIBILITY_TOLERANCE
                };
                out.push(Fiducial {
                    camera: CameraId(ci),
                    name: l.name,
                    vertex: l.vertex,
                    uv,
                    visible,
                });
            }
        }
        out
    }
}
