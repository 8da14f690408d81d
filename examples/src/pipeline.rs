//! The end-to-end re-animation: dataset → tracking → dynamic textures → schedule → blended
//! transitions → free-viewpoint renders and a game-engine export.
//!
//! Everything streams: source frames are read one multi-view frame at a time, texture clips are
//! written and read back as PNG sequences, output frames are blended, rendered and written one
//! at a time (the animated GIF is encoded as it goes), so memory is bounded by one transition
//! window, not by the length of the output.

use std::path::{Path, PathBuf};
use std::time::Instant;

use facecore::dataset::Dataset;
use facecore::image::{BitDepth, Image, encode_png, save_png, write_atomic};
use facecore::ndarray::Array2;
use facecore::pose::PoseFile;
use facecore::schedule::{FrameRecipe, Schedule};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{FrameSource, Pose, TextureClip, TriMesh};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use crate::render::{Background, Renderer, View, side_by_side, stacked};

/// Every way the pipeline can fail, each saying which stage and what to fix.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// Dataset, image or file errors.
    #[error(transparent)]
    Core(#[from] facecore::CoreError),
    /// Tracking errors.
    #[error("tracking: {0}")]
    Track(#[from] facetrack::TrackError),
    /// Texture building errors.
    #[error("textures: {0}")]
    Tex(#[from] facetex::TexError),
    /// Request, clip database or planning errors.
    #[error("sequence: {0}")]
    Graph(#[from] facegraph::GraphError),
    /// Transition blending errors.
    #[error("blending: {0}")]
    Blend(#[from] faceblend::BlendError),
    /// Anything else, with what to fix.
    #[error("{0}")]
    Other(String),
}

/// `Result` of the pipeline.
pub type Result<T> = std::result::Result<T, PipelineError>;

/// The virtual camera of the output renders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ViewMode {
    /// A fixed view.
    Fixed(View),
    /// An orbit around the head over the whole output.
    Orbit,
}

/// Options of a run; `Default` is the no-argument `reanimate`.
#[derive(Debug, Clone)]
pub struct PipelineConfig {
    /// Output folder.
    pub out: PathBuf,
    /// A dataset folder; `None` makes (or reuses) the synthetic actor's in `out/dataset`.
    pub dataset: Option<PathBuf>,
    /// The request in facegraph's text form.
    pub sequence: String,
    /// Texture size (square).
    pub texture_size: usize,
    /// The render view.
    pub view: ViewMode,
    /// Output frame rate (`None`: the capture's, 30 fps for the synthetic actor).
    pub fps: Option<f64>,
    /// A speed map PNG (texture size); `None`: automatic from the transition frames.
    pub speed_map: Option<PathBuf>,
    /// Render size.
    pub render_width: usize,
    /// Render size.
    pub render_height: usize,
    /// The synthetic capture made when no dataset is given.
    pub synthetic: SyntheticConfig,
    /// Hide progress bars (tests).
    pub quiet: bool,
    /// Write the animated GIF.
    pub gif: bool,
    /// Length of a transition window in seconds (`None`: the paper's 60 frames at 59 fps,
    /// about 1 s). Longer windows spread the warp and the dissolve over more frames.
    pub transition_s: Option<f64>,
    /// Bring every clip's textures to the lighting of the first clip textured, with one gain
    /// per channel ([`faceblend::LightingGain`]), before they are written. A lighting change
    /// between takes is otherwise left to the transitions' cross-dissolve. Default on.
    pub normalise_lighting: bool,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            out: PathBuf::from("out"),
            dataset: None,
            sequence: "neutral:1s smile talk:2s surprise neutral:1s".into(),
            texture_size: 512,
            view: ViewMode::Orbit,
            fps: None,
            speed_map: None,
            render_width: 480,
            render_height: 480,
            // Cameras with slightly different colour responses, as real ones have, so colour
            // matching and Poisson seams have something to do.
            synthetic: SyntheticConfig {
                camera_gains: true,
                ..SyntheticConfig::default().with_image_size(640, 360)
            },
            quiet: false,
            gif: true,
            transition_s: None,
            normalise_lighting: true,
        }
    }
}

/// Tracking figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TrackingReport {
    /// Frames tracked.
    pub frames: usize,
    /// Mean vertex reprojection error against ground truth, pixels (NaN without it).
    pub mean_reprojection_px: f64,
    /// Largest per-frame mean reprojection error, pixels.
    pub max_reprojection_px: f64,
    /// Mean |jaw − true jaw|.
    pub jaw_abs_err: f64,
    /// Mean Gauss-Newton iterations per frame.
    pub mean_iterations: f64,
    /// Frames reported lost.
    pub lost_frames: usize,
    /// Keyframe fiducial RMS, pixels.
    pub keyframe_rms_px: f64,
}

/// Texture figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TexturesReport {
    /// Clips built.
    pub clips: usize,
    /// Texture frames written.
    pub frames: usize,
    /// Mean PSNR of the mosaics against the true texture over texels some camera sees, dB
    /// (NaN without ground truth).
    pub psnr_db: f64,
    /// Mean colour jump across label seams in the raw mosaic.
    pub seam_jump_before: f64,
    /// The same after colour matching and Poisson.
    pub seam_jump_after: f64,
    /// `seam_jump_before / seam_jump_after`.
    pub seam_reduction: f64,
    /// Mean fraction of triangles that change camera from one frame to the next.
    pub label_flicker: f64,
    /// Total labelling energy (eq. 15) over all clips.
    pub energy: f64,
    /// Per clip, the per-channel gain that brought it to the lighting of the reference clip
    /// (the first textured; gain 1 for it, for clips not played, and without
    /// [`PipelineConfig::normalise_lighting`]). PSNR is measured before this gain, against the
    /// true texture under the clip's own lighting.
    pub lighting_gains: Vec<[f32; 3]>,
}

/// Transition figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TransitionsReport {
    /// Transitions blended.
    pub count: usize,
    /// Output frames.
    pub output_frames: usize,
    /// Largest mean per-frame texture change inside transitions.
    pub max_change_in_transitions: f64,
    /// Largest mean per-frame texture change inside the clips themselves: over every pair of
    /// consecutive frames of every clip the schedule plays, as written (8-bit).
    pub max_change_in_clips: f64,
    /// `max_change_in_transitions / max_change_in_clips`: how much more abrupt a transition is
    /// than the clips' own motion (the issue's ≤ 1.5).
    pub max_change_ratio: f64,
    /// Largest mean per-frame change over the output frames outside transitions only (the
    /// parts of the clips that are shown; a clip's fastest frames may fall inside a window).
    pub max_change_in_played_clips: f64,
    /// `max_change_in_transitions / max_change_in_played_clips`, the stricter reading.
    pub max_change_ratio_played: f64,
    /// The change of a hard cut (outgoing reference → incoming reference) over the largest
    /// inside clips.
    pub hard_cut_ratio: f64,
    /// Mean registration residual RMS before the warp.
    pub residual_before: f64,
    /// And after.
    pub residual_after: f64,
}

/// Seconds per stage.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Timings {
    /// Making or opening the dataset.
    pub dataset_s: f64,
    /// Tracking.
    pub tracking_s: f64,
    /// Dynamic textures.
    pub textures_s: f64,
    /// Planning.
    pub planning_s: f64,
    /// Blending, rendering and writing the output.
    pub output_s: f64,
    /// Export.
    pub export_s: f64,
    /// Whole run.
    pub total_s: f64,
}

/// `report.json`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Report {
    /// The request.
    pub sequence: String,
    /// Output frame rate.
    pub fps: f64,
    /// Tracking.
    pub tracking: TrackingReport,
    /// Textures.
    pub textures: TexturesReport,
    /// Transitions.
    pub transitions: TransitionsReport,
    /// Seconds per stage.
    pub timings: Timings,
}

fn bar(quiet: bool, len: usize, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len as u64);
    b.set_style(
        ProgressStyle::with_template("{prefix:>12} [{bar:40}] {pos}/{len} {msg} ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b.set_prefix(what.to_string());
    b
}

/// Mean absolute difference of two textures over a mask.
/// `a / b`, NaN when `b` is not positive.
fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 { a / b } else { f64::NAN }
}

/// A texel value as an 8-bit PNG stores it.
fn quantise_8bit(v: f32) -> f32 {
    f32::from(facecore::image::to_u8(v)) / 255.0
}

fn mean_abs_diff(a: &Image, b: &Image, mask: &Array2<bool>) -> f64 {
    let ch = a.shape()[2];
    let mut s = 0.0f64;
    let mut n = 0usize;
    for ((r, c), &m) in mask.indexed_iter() {
        if m {
            for k in 0..ch {
                s += f64::from((a[[r, c, k]] - b[[r, c, k]]).abs());
            }
            n += ch;
        }
    }
    if n == 0 { 0.0 } else { s / n as f64 }
}

/// The tool name in the marker of a synthetic capture folder.
pub const SYNTHETIC_TOOL: &str = "synthetic_capture";

/// Makes the synthetic dataset of `actor` in `dir`, or reuses it when `dir` is a complete capture
/// of ours whose `synthetic.json` records the same configuration. The capture is staged and
/// renamed into place ([`facecore::output::write_staged`]), so a folder that this tool did not
/// write is never overwritten and an interrupted capture never looks complete.
fn synthetic_dataset(dir: &Path, actor: &SyntheticActor, quiet: bool) -> Result<()> {
    let stamp = format!("{:?}", actor.config);
    if facecore::OutputDir::is_complete(dir, SYNTHETIC_TOOL)
        && std::fs::read_to_string(dir.join("synthetic.json"))
            .ok()
            .as_deref()
            == Some(stamp.as_str())
        && Dataset::open(dir).is_ok()
    {
        return Ok(());
    }
    facecore::output::write_staged(dir, SYNTHETIC_TOOL, |staging| {
        let pb = bar(quiet, actor.num_frames(), "capture");
        actor.write_dataset(staging, actor.config.texture_size.min(1024), |done, _| {
            pb.set_position(done as u64);
        })?;
        pb.finish();
        write_atomic(staging.join("synthetic.json"), stamp.as_bytes())
    })?;
    Ok(())
}

/// The largest distance of a vertex from the mesh's bounding-box centre.
fn bounding_radius(mesh: &TriMesh) -> f64 {
    let c = mesh.centre();
    mesh.positions
        .iter()
        .map(|p| (p - c).norm())
        .fold(0.0, f64::max)
}

/// Largest view distance, in bounding radii of the mesh (beyond it the head is a dot).
pub const MAX_VIEW_DISTANCE_RADII: f64 = 1000.0;
/// Largest |pitch| of a view, degrees (at 90° the view's up direction is undefined).
pub const MAX_VIEW_PITCH_DEG: f64 = 89.0;

impl PipelineConfig {
    /// Checks every option that does not need the capture: the texture size against
    /// [`facecore::limits`], the render size, the frame rate and transition length.
    ///
    /// # Errors
    /// [`PipelineError::Core`] with the bound, or [`PipelineError::Other`] naming the option.
    pub fn validate(&self) -> Result<()> {
        facecore::limits::check_texture_size(self.texture_size, 0, None)?;
        facecore::limits::check_image_size("--render-size", self.render_width, self.render_height)?;
        if self.render_width < 8 || self.render_height < 8 {
            return Err(PipelineError::Other(format!(
                "--render-size {}x{}: at least 8x8",
                self.render_width, self.render_height
            )));
        }
        if let Some(f) = self.fps {
            if !(f.is_finite() && f > 0.0 && f <= 1000.0) {
                return Err(PipelineError::Other(format!(
                    "--fps {f}: use a rate in (0, 1000]"
                )));
            }
        }
        if let Some(t) = self.transition_s {
            if !(t.is_finite() && t > 0.0 && t <= 3600.0) {
                return Err(PipelineError::Other(format!(
                    "--transition {t}: use a positive number of seconds up to 3600"
                )));
            }
        }
        if let ViewMode::Fixed(v) = &self.view {
            if !(v.yaw_deg.is_finite() && v.pitch_deg.is_finite() && v.distance.is_finite()) {
                return Err(PipelineError::Other(format!("--view {v:?}: not finite")));
            }
            if v.pitch_deg.abs() > MAX_VIEW_PITCH_DEG {
                return Err(PipelineError::Other(format!(
                    "--view pitch {}°: use at most ±{MAX_VIEW_PITCH_DEG}° (straight above or below \
                     leaves the view's up direction undefined)",
                    v.pitch_deg
                )));
            }
        }
        Ok(())
    }

    /// Checks the options that depend on the capture: the view distance against the mesh's
    /// size (outside the head, not absurdly far), the texture memory for the rig's cameras.
    ///
    /// # Errors
    /// [`PipelineError::Other`] naming the option; [`PipelineError::Core`] for the memory
    /// estimate ([`facecore::limits::check_texture_size`]).
    pub fn validate_for(&self, mesh: &TriMesh, cameras: usize) -> Result<()> {
        facecore::limits::check_texture_size(
            self.texture_size,
            cameras,
            facecore::limits::available_memory_bytes(),
        )?;
        if let ViewMode::Fixed(v) = &self.view {
            let r = bounding_radius(mesh);
            if v.distance <= r {
                return Err(PipelineError::Other(format!(
                    "--view distance {} puts the camera inside the head (its bounding radius is {r:.4}); \
                     use a larger distance",
                    v.distance
                )));
            }
            if v.distance > MAX_VIEW_DISTANCE_RADII * r {
                return Err(PipelineError::Other(format!(
                    "--view distance {} is more than {MAX_VIEW_DISTANCE_RADII} head radii ({r:.4}) away: \
                     the head would be a dot; use a smaller distance",
                    v.distance
                )));
            }
        }
        Ok(())
    }
}

/// A cache of the last few decoded texture frames (the window reads each frame once or twice).
struct FrameCache {
    entries: Vec<((usize, usize), Image)>,
}

impl FrameCache {
    fn get(&mut self, clips: &[TextureClip], clip: usize, frame: usize) -> Result<Image> {
        if let Some((_, img)) = self.entries.iter().find(|(k, _)| *k == (clip, frame)) {
            return Ok(img.clone());
        }
        let c = clips.get(clip).ok_or_else(|| {
            PipelineError::Other(format!(
                "schedule names clip {clip}, only {} exist",
                clips.len()
            ))
        })?;
        let img = c.frame(frame)?;
        if self.entries.len() >= 4 {
            self.entries.remove(0);
        }
        self.entries.push(((clip, frame), img.clone()));
        Ok(img)
    }
}

/// Runs the whole pipeline.
///
/// The output folder is an [`facecore::OutputDir`]: a folder the tool did not create is refused,
/// the last run's outputs are removed before new ones are written, and the run is marked
/// complete last. Without a dataset, the synthetic capture in `out/dataset` is kept between runs
/// (and never written over a folder the tool did not make).
///
/// # Errors
/// Every option ([`PipelineConfig::validate`], [`PipelineConfig::validate_for`]), the request,
/// the dataset, its still texture and the speed map are checked before any long work starts
/// and before the output folder is touched; later stages' errors name the stage.
pub fn run(cfg: &PipelineConfig) -> Result<Report> {
    let t_all = Instant::now();
    let mut report = Report {
        sequence: cfg.sequence.clone(),
        ..Report::default()
    };
    // Validate every option and input before any long work, and before the output folder
    // (and so the last run's outputs) is touched.
    cfg.validate()?;
    let request = facegraph::Request::parse(&cfg.sequence)?;
    let (given, actor) = match &cfg.dataset {
        Some(d) => (Some(Dataset::open(d)?), None),
        None => (None, Some(SyntheticActor::new(cfg.synthetic.clone())?)),
    };
    match (&given, &actor) {
        (Some(ds), _) => cfg.validate_for(&ds.mesh, ds.rig.len())?,
        (None, Some(a)) => cfg.validate_for(&a.mesh, a.rig.len())?,
        (None, None) => {}
    }
    if let Some(ds) = &given {
        // A truncated or corrupt still texture fails here, not after tracking.
        ds.still_texture()?;
    }
    let speed_png = match &cfg.speed_map {
        Some(p) => Some(faceblend::SpeedMap::from_png(
            p,
            cfg.texture_size,
            cfg.texture_size,
            4.0,
        )?),
        None => None,
    };
    let out = facecore::OutputDir::create(&cfg.out, "reanimate")?;

    // 1. The dataset.
    let t = Instant::now();
    let ds = match (given, &actor) {
        (Some(ds), _) => ds,
        (None, Some(a)) => {
            // A cache kept between runs: not claimed, so a run never removes it.
            let d = out.path("dataset")?;
            synthetic_dataset(&d, a, cfg.quiet)?;
            Dataset::open(&d)?
        }
        (None, None) => {
            return Err(PipelineError::Other(
                "no dataset and no synthetic actor".into(),
            ));
        }
    };
    let ds_dir = ds.root.clone();
    let fps = cfg.fps.unwrap_or(if actor.is_some() {
        cfg.synthetic.fps
    } else {
        30.0
    });
    report.fps = fps;
    let db = facegraph::ClipDatabase::from_spans(ds.spans(), ds.num_frames)?;
    let planner = facegraph::Planner::new(
        &db,
        match cfg.transition_s {
            // The window is given at the output rate itself.
            Some(secs) => facegraph::PlannerConfig {
                fps,
                window_frames: (secs * fps).round().max(2.0) as usize,
                window_reference_fps: fps,
                ..facegraph::PlannerConfig::default()
            },
            None => facegraph::PlannerConfig {
                fps,
                ..facegraph::PlannerConfig::default()
            },
        },
    );
    let t_plan = Instant::now();
    let schedule = planner.plan(&request)?;
    report.timings.planning_s = t_plan.elapsed().as_secs_f64();
    let keyframe = ds.keyframes.first().cloned().ok_or_else(|| {
        PipelineError::Other(format!(
            "{}: fiducials.json with one keyframe is needed to start tracking",
            ds_dir.display()
        ))
    })?;
    report.timings.dataset_s = t.elapsed().as_secs_f64();

    // 2. Tracking, from the keyframe forwards (and backwards to frame 0).
    let t = Instant::now();
    let mesh: &TriMesh = &ds.mesh;
    let mut tracker = facetrack::Tracker::new(mesh, &ds.rig, facetrack::TrackerConfig::default())?;
    let kf_images = ds.read_frame(keyframe.frame)?;
    let fit = tracker.init_from_fiducials(&keyframe, &kf_images)?;
    report.tracking.keyframe_rms_px = fit.rms_px;
    let mut poses: Vec<Option<Pose>> = vec![None; ds.num_frames];
    poses[keyframe.frame] = Some(fit.pose.clone());
    let pb = bar(cfg.quiet, ds.num_frames, "tracking");
    let mut iterations = 0usize;
    let mut lost = 0usize;
    let forward: Vec<usize> = (keyframe.frame + 1..ds.num_frames).collect();
    let backward: Vec<usize> = (0..keyframe.frame).rev().collect();
    for frames in [forward, backward] {
        if frames.is_empty() {
            continue;
        }
        let seq = tracker.track_sequence(
            frames,
            &fit.pose,
            |f| ds.read_frame(f),
            &facetrack::SequenceOptions::default(),
            |_, _, _| pb.inc(1),
        )?;
        for tf in &seq.frames {
            iterations += tf.report.iterations;
            if !tf.report.is_tracked() {
                lost += 1;
            }
            // A lost frame keeps the last good estimate for texturing, and is counted.
            poses[tf.frame] = Some(
                tf.report
                    .pose
                    .clone()
                    .unwrap_or_else(|| tf.report.estimate.clone()),
            );
        }
    }
    pb.finish();
    let poses: Vec<Pose> = poses
        .into_iter()
        .map(|p| p.unwrap_or_else(|| fit.pose.clone()))
        .collect();
    report.tracking.frames = poses.len();
    report.tracking.lost_frames = lost;
    report.tracking.mean_iterations =
        iterations as f64 / (poses.len().saturating_sub(1)).max(1) as f64;
    PoseFile::from_poses(poses.iter().enumerate()).save(out.claim_file("poses.json")?)?;
    if let Some(gt) = ds.ground_truth()? {
        let (mut sum, mut max, mut jaw, mut n) = (0.0, 0.0f64, 0.0, 0usize);
        for (f, p) in poses.iter().enumerate() {
            if let Some(truth) = gt.pose_at(f) {
                let e = facetrack::vertex_reprojection_error(mesh, &ds.rig, &truth, p);
                sum += e.mean_px;
                max = max.max(e.mean_px);
                jaw += truth
                    .blend
                    .first()
                    .zip(p.blend.first())
                    .map_or(0.0, |(a, b)| (a - b).abs());
                n += 1;
            }
        }
        let n = n.max(1) as f64;
        report.tracking.mean_reprojection_px = sum / n;
        report.tracking.max_reprojection_px = max;
        report.tracking.jaw_abs_err = jaw / n;
    } else {
        report.tracking.mean_reprojection_px = f64::NAN;
    }
    report.timings.tracking_s = t.elapsed().as_secs_f64();

    // 3. Dynamic textures, one clip at a time.
    let t = Instant::now();
    let size = cfg.texture_size;
    // The Poisson correction is solved on a coarser grid from 512² up, chosen by size
    // (facetex::PoissonConfig::coarsening = 0; the seam jump itself stays sharp).
    let tex_cfg = facetex::TextureConfig::default();
    let mut builder = facetex::TextureBuilder::new(mesh, &ds.rig, size, tex_cfg)?;
    if let Some(still) = ds.still_texture()? {
        let still = if still.shape()[0] == size && still.shape()[1] == size {
            still
        } else {
            crate::render::resize_nearest(&still, size, size)
        };
        builder.set_still_texture(still)?;
    }
    let valid_mask = builder.texel_map().valid_mask();
    let used: Vec<bool> = (0..ds.clips.len())
        .map(|ci| {
            schedule.frames.iter().any(|r| {
                r.primary.clip == ci || r.transition.as_ref().is_some_and(|t| t.incoming.clip == ci)
            })
        })
        .collect();
    let total_frames: usize = ds
        .clips
        .iter()
        .zip(&used)
        .filter(|(_, u)| **u)
        .map(|(a, _)| a.span.len())
        .sum();
    let pb = bar(cfg.quiet, 2 * total_frames, "textures");
    let mut clips_on_disk = Vec::with_capacity(ds.clips.len());
    let (mut psnr_sum, mut psnr_n) = (0.0, 0usize);
    let (mut before, mut after, mut flicker, mut energy) = (0.0, 0.0, 0.0, 0.0);
    let valid_for_change = builder.texel_map().valid_mask();
    let mut clip_change = 0.0f64;
    // The lighting reference: the first textured frame and the texels some camera saw in it.
    let mut reference: Option<(Image, Array2<bool>)> = None;
    let mut gains = vec![[1.0f32; 3]; ds.clips.len()];
    let textures_dir = out.claim_dir("textures")?;
    for (ci, a) in ds.clips.iter().enumerate() {
        let span = &a.span;
        // The label is a safe folder name (checked when clips.txt was read).
        let dir = textures_dir.join(format!("{ci:02}_{}", span.label));
        let mut clip = TextureClip::create(&dir, span, size, size)?;
        if !used[ci] {
            // Not in the schedule: an empty clip keeps the indices aligned.
            clip.finish()?;
            clips_on_disk.push(clip);
            continue;
        }
        let clip_poses = &poses[span.first..=span.last];
        let mut write_err = None;
        let mut prev_written: Option<Image> = None;
        let mut gain: Option<faceblend::LightingGain> = None;
        let mut light_err = None;
        let rep = builder.build_clip(
            clip_poses,
            |i| Ok(ds.read_frame(span.first + i)?),
            |out| {
                let seen = Array2::from_shape_fn((size, size), |(r, c)| {
                    out.texel_labels[r * size + c] != facetex::NO_LABEL
                });
                if let Some(actor) = &actor {
                    let truth = actor.texture(span.first + out.frame, size);
                    let p = facecore::image::psnr(&out.texture.view(), &truth.view(), Some(&seen));
                    if p.is_finite() {
                        psnr_sum += p;
                        psnr_n += 1;
                    }
                }
                let texture = if cfg.normalise_lighting {
                    let g = match (&gain, &reference) {
                        (Some(g), _) => g.clone(),
                        (None, None) => {
                            // This clip's first frame is the reference.
                            reference = Some((out.texture.clone(), seen.clone()));
                            faceblend::LightingGain::identity(3)
                        }
                        (None, Some((r, rm))) => {
                            match faceblend::LightingGain::estimate(
                                r,
                                rm,
                                out.texture,
                                &seen,
                                &faceblend::LightingConfig::default(),
                            ) {
                                Ok(g) => g,
                                Err(e) => {
                                    light_err = Some(e);
                                    faceblend::LightingGain::identity(3)
                                }
                            }
                        }
                    };
                    let mut t = out.texture.clone();
                    g.apply_in_place(&mut t);
                    gain = Some(g);
                    std::borrow::Cow::Owned(t)
                } else {
                    std::borrow::Cow::Borrowed(out.texture)
                };
                // The clip's own per-frame change, on the frame as it is written (8-bit).
                let written = texture.mapv(quantise_8bit);
                if let Some(p) = &prev_written {
                    clip_change = clip_change.max(mean_abs_diff(&written, p, &valid_for_change));
                }
                prev_written = Some(written);
                if let Err(e) = clip.push_frame(&texture, BitDepth::Eight) {
                    write_err = Some(e);
                }
                Ok(())
            },
            |_, _| pb.inc(1),
        )?;
        if let Some(e) = write_err {
            return Err(e.into());
        }
        if let Some(e) = light_err {
            return Err(e.into());
        }
        if let Some(g) = &gain {
            let v = g.gains();
            gains[ci] = [v[0], v[1], v[2]];
        }
        before += rep.seam_jump_raw;
        after += rep.seam_jump_after;
        flicker += rep.labelling.label_flicker;
        energy += rep.labelling.energy;
        clip.finish()?;
        clips_on_disk.push(clip);
    }
    pb.finish();
    let nclips = used.iter().filter(|u| **u).count().max(1) as f64;
    report.textures = TexturesReport {
        clips: used.iter().filter(|u| **u).count(),
        frames: total_frames,
        psnr_db: if psnr_n > 0 {
            psnr_sum / psnr_n as f64
        } else {
            f64::NAN
        },
        seam_jump_before: before / nclips,
        seam_jump_after: after / nclips,
        seam_reduction: if after > 0.0 {
            before / after
        } else {
            f64::INFINITY
        },
        label_flicker: flicker / nclips,
        energy,
        lighting_gains: gains,
    };
    report.timings.textures_s = t.elapsed().as_secs_f64();

    // 4. Blend, render and write the output frame by frame.
    let t = Instant::now();
    let out_tex = out.claim_dir("frames/textures")?;
    let out_render = out.claim_dir("frames/render")?;
    let tcfg = faceblend::TransitionConfig::default();
    let mut blenders: Vec<Option<faceblend::TransitionBlender>> =
        (0..schedule.transitions.len()).map(|_| None).collect();
    let mut cache = FrameCache {
        entries: Vec::new(),
    };
    let mut renderer = Renderer::default();
    let key_pose = poses[keyframe.frame].clone();
    let centre = mesh.centre();
    let background = Background::Colour([0.08, 0.09, 0.11]);
    let pb = bar(cfg.quiet, schedule.len(), "output");
    let mut gif = if cfg.gif {
        Some(crate::render::GifWriter::create(
            &out.claim_file("reanimation.gif")?,
            fps,
        )?)
    } else {
        None
    };
    let mut prev: Option<Image> = None;
    let (mut max_clip, mut max_trans) = (0.0f64, 0.0f64);
    let (mut res_before, mut res_after) = (0.0, 0.0);
    let mut img = Image::zeros((cfg.render_height, cfg.render_width, 3));
    let mut blended = Image::zeros((size, size, 3));
    let mut hard_cut = 0.0f64;
    for (k, recipe) in schedule.frames.iter().enumerate() {
        let tex = output_texture(
            recipe,
            &schedule,
            &clips_on_disk,
            &mut cache,
            &mut blenders,
            &valid_mask,
            speed_png.as_ref(),
            &tcfg,
            &mut blended,
        )?;
        if let Some(step) = &recipe.transition {
            if step.step == 0 {
                if let Some(Some(b)) = blenders.get(step.transition) {
                    if let Some(r) = b.report() {
                        res_before += r.rms_before;
                        res_after += r.rms_after;
                    }
                }
                let tr = &schedule.transitions[step.transition];
                let a = cache.get(&clips_on_disk, tr.from.clip, tr.from.frame)?;
                let b = cache.get(&clips_on_disk, tr.to.clip, tr.to.frame)?;
                hard_cut = hard_cut.max(mean_abs_diff(&a, &b, &valid_mask));
            }
        }
        if let Some(p) = &prev {
            let d = mean_abs_diff(&tex, p, &valid_mask);
            let in_transition = recipe.transition.is_some()
                || schedule
                    .frames
                    .get(k.wrapping_sub(1))
                    .is_some_and(|r| r.transition.is_some());
            if in_transition {
                max_trans = max_trans.max(d);
            } else {
                max_clip = max_clip.max(d);
            }
        }
        save_png(out_tex.join(format!("{k:06}.png")), &tex, BitDepth::Eight)?;
        // The jaw of the shown frame (dissolved towards the incoming one in a transition).
        let jaw = frame_jaw(recipe, &ds, &poses, &db);
        let world: Vec<_> = mesh
            .deformed(&jaw)
            .iter()
            .map(|p| key_pose.transform(p))
            .collect();
        let view = match cfg.view {
            ViewMode::Fixed(v) => v,
            ViewMode::Orbit => View::orbit(k as f64 / schedule.len().max(1) as f64, 35.0, 0.55),
        };
        let cam = view.camera(
            &key_pose,
            &centre,
            cfg.render_width,
            cfg.render_height,
            35.0,
        )?;
        renderer.render_into(&cam, mesh, &world, &tex, &background, &mut img);
        save_png(
            out_render.join(format!("{k:06}.png")),
            &img,
            BitDepth::Eight,
        )?;
        if let Some(g) = gif.as_mut() {
            g.push(&crate::render::resize_nearest(
                &img,
                cfg.render_width / 2,
                cfg.render_height / 2,
            ))?;
        }
        // A transition's blender (two dense fields and its registration) is dropped when its
        // window ends, so memory does not grow with the number of transitions.
        if let Some(step) = &recipe.transition {
            if step.step + 1 >= step.len {
                if let Some(b) = blenders.get_mut(step.transition) {
                    *b = None;
                }
            }
        }
        prev = Some(tex);
        pb.inc(1);
    }
    pb.finish();
    if let Some(g) = gif {
        g.finish()?;
    }
    let ntr = schedule.transitions.len().max(1) as f64;
    report.transitions = TransitionsReport {
        count: schedule.transitions.len(),
        output_frames: schedule.len(),
        max_change_in_transitions: max_trans,
        max_change_in_clips: clip_change,
        max_change_ratio: ratio(max_trans, clip_change),
        max_change_in_played_clips: max_clip,
        max_change_ratio_played: ratio(max_trans, max_clip),
        hard_cut_ratio: ratio(hard_cut, clip_change),
        residual_before: res_before / ntr,
        residual_after: res_after / ntr,
    };
    out.claim_file("transition.png")?;
    transition_picture(
        cfg,
        &schedule,
        &clips_on_disk,
        &mut cache,
        &mut blenders,
        &valid_mask,
        speed_png.as_ref(),
        &tcfg,
        mesh,
        &key_pose,
        &centre,
    )?;
    report.timings.output_s = t.elapsed().as_secs_f64();

    // 5. Export for game engines.
    let t = Instant::now();
    let export = out.claim_dir("export")?;
    facecore::export::save_obj_mtl(&export, "head", mesh, "../frames/textures/000000.png")?;
    let first = facecore::image::load_image(out_tex.join("000000.png"))?;
    facecore::export::save_glb(
        export.join("head.glb"),
        mesh,
        Some(&encode_png(&first, BitDepth::Eight)?),
        "head",
    )?;
    let manifest = serde_json::json!({
        "format": "facereanim-dynamic-texture/1",
        "mesh": {"glb": "head.glb", "obj": "head.obj", "morph_targets": mesh.blendshapes.iter().map(|b| b.name.clone()).collect::<Vec<_>>()},
        "fps": fps,
        "frames": schedule.len(),
        "texture_size": size,
        "texture_frames": "../frames/textures/{frame:06}.png",
        "jaw": (0..schedule.len()).map(|k| frame_jaw(&schedule.frames[k], &ds, &poses, &db).first().copied().unwrap_or(0.0)).collect::<Vec<_>>(),
        "clips": ds.clips.iter().enumerate().map(|(i, a)| serde_json::json!({"index": i, "label": a.span.label.as_str(), "first": a.span.first, "last": a.span.last, "folder": format!("../textures/{i:02}_{}", a.span.label)})).collect::<Vec<_>>(),
        "schedule": &schedule,
    });
    write_atomic(
        export.join("manifest.json"),
        serde_json::to_string_pretty(&manifest)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    report.timings.export_s = t.elapsed().as_secs_f64();
    report.timings.total_s = t_all.elapsed().as_secs_f64();
    write_atomic(
        out.claim_file("report.json")?,
        serde_json::to_string_pretty(&report)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    out.finish()?;
    Ok(report)
}

/// The jaw weights of an output frame: the source frame's tracked weights, dissolved towards the
/// incoming frame's inside a transition.
fn frame_jaw(
    recipe: &FrameRecipe,
    ds: &Dataset,
    poses: &[Pose],
    db: &facegraph::ClipDatabase,
) -> Vec<f64> {
    let source = |clip: usize, frame: usize| -> Vec<f64> {
        db.clip(clip)
            .and_then(|c| {
                ds.clips
                    .iter()
                    .find(|a| a.span.label == *c.label() && a.span.len() == c.len())
                    .map(|a| a.span.first + frame)
            })
            .or_else(|| ds.clips.get(clip).map(|a| a.span.first + frame))
            .and_then(|f| poses.get(f))
            .map(|p| p.blend.clone())
            .unwrap_or_default()
    };
    let a = source(recipe.primary.clip, recipe.primary.frame);
    match &recipe.transition {
        None => a,
        Some(s) => {
            let b = source(s.incoming.clip, s.incoming.frame);
            let w = s.dissolve_progress;
            a.iter()
                .zip(b.iter().chain(std::iter::repeat(&0.0)))
                .map(|(x, y)| x * (1.0 - w) + y * w)
                .collect()
        }
    }
}

/// The output texture of one recipe: the clip frame, or the blend inside a transition (the
/// transition's registration runs when its first frame comes).
#[allow(clippy::too_many_arguments)]
fn output_texture(
    recipe: &FrameRecipe,
    schedule: &Schedule,
    clips: &[TextureClip],
    cache: &mut FrameCache,
    blenders: &mut [Option<faceblend::TransitionBlender>],
    mask: &Array2<bool>,
    speed: Option<&faceblend::SpeedMap>,
    tcfg: &faceblend::TransitionConfig,
    out: &mut Image,
) -> Result<Image> {
    let primary = cache.get(clips, recipe.primary.clip, recipe.primary.frame)?;
    let Some(step) = &recipe.transition else {
        return Ok(primary);
    };
    let blender = blender_for(
        step.transition,
        schedule,
        clips,
        cache,
        blenders,
        mask,
        speed,
        tcfg,
    )?;
    let incoming = cache.get(clips, step.incoming.clip, step.incoming.frame)?;
    if out.dim() != primary.dim() {
        *out = Image::zeros(primary.dim());
    }
    blender.blend_into(&primary, &incoming, step, out)?;
    Ok(out.clone())
}

#[allow(clippy::too_many_arguments)]
fn blender_for<'a>(
    t: usize,
    schedule: &Schedule,
    clips: &[TextureClip],
    cache: &mut FrameCache,
    blenders: &'a mut [Option<faceblend::TransitionBlender>],
    mask: &Array2<bool>,
    speed: Option<&faceblend::SpeedMap>,
    tcfg: &faceblend::TransitionConfig,
) -> Result<&'a faceblend::TransitionBlender> {
    if blenders[t].is_none() {
        let tr = &schedule.transitions[t];
        let a = cache.get(clips, tr.from.clip, tr.from.frame)?;
        let b = cache.get(clips, tr.to.clip, tr.to.frame)?;
        let blender = match speed {
            Some(s) => faceblend::TransitionBlender::new(&a, &b, mask, s, tcfg)?,
            None => faceblend::TransitionBlender::with_automatic_speed(
                &a,
                &b,
                mask,
                &faceblend::AutoSpeedConfig::default(),
                tcfg,
            )?,
        };
        blenders[t] = Some(blender);
    }
    blenders[t]
        .as_ref()
        .ok_or_else(|| PipelineError::Other("transition blender missing".into()))
}

/// `transition.png`: five frames across the first transition window, rendered from the front,
/// hard cut (top) against the blended transition (bottom).
#[allow(clippy::too_many_arguments)]
fn transition_picture(
    cfg: &PipelineConfig,
    schedule: &Schedule,
    clips: &[TextureClip],
    cache: &mut FrameCache,
    blenders: &mut [Option<faceblend::TransitionBlender>],
    mask: &Array2<bool>,
    speed: Option<&faceblend::SpeedMap>,
    tcfg: &faceblend::TransitionConfig,
    mesh: &TriMesh,
    pose: &Pose,
    centre: &facecore::nalgebra::Point3<f64>,
) -> Result<()> {
    let Some(tr) = schedule.transitions.first() else {
        return Ok(());
    };
    let cam = View {
        yaw_deg: 0.0,
        pitch_deg: 0.0,
        distance: 0.45,
    }
    .camera(pose, centre, 256, 256, 35.0)?;
    let world: Vec<_> = mesh.positions.iter().map(|p| pose.transform(p)).collect();
    let mut renderer = Renderer::default();
    let bg = Background::Colour([0.08, 0.09, 0.11]);
    let (mut cut_row, mut blend_row) = (Vec::new(), Vec::new());
    let mut scratch = Image::zeros((1, 1, 3));
    for j in 0..5 {
        let k = tr.start + (j * (tr.len.saturating_sub(1))) / 4;
        let Some(recipe) = schedule.frames.get(k) else {
            continue;
        };
        let blended = output_texture(
            recipe,
            schedule,
            clips,
            cache,
            blenders,
            mask,
            speed,
            tcfg,
            &mut scratch,
        )?;
        // A hard cut at the middle of the window: the outgoing frame before it, the incoming after.
        let cut = match &recipe.transition {
            Some(s) if j >= 2 => cache.get(clips, s.incoming.clip, s.incoming.frame)?,
            _ => cache.get(clips, recipe.primary.clip, recipe.primary.frame)?,
        };
        let mut a = Image::zeros((256, 256, 3));
        renderer.render_into(&cam, mesh, &world, &cut, &bg, &mut a);
        let mut b = Image::zeros((256, 256, 3));
        renderer.render_into(&cam, mesh, &world, &blended, &bg, &mut b);
        cut_row.push(a);
        blend_row.push(b);
    }
    let top = side_by_side(&cut_row.iter().collect::<Vec<_>>(), 4);
    let bottom = side_by_side(&blend_row.iter().collect::<Vec<_>>(), 4);
    save_png(
        cfg.out.join("transition.png"),
        &stacked(&[&top, &bottom], 8),
        BitDepth::Eight,
    )?;
    Ok(())
}
