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

use facecore::export::{Manifest, ManifestClip, ManifestMesh};
use facecore::render::{RenderOptions, Renderer, View, check_render_size};

use crate::render::{side_by_side, stacked};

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
    /// A fixed view (distance in bounding radii of the mesh).
    Fixed(View),
    /// An orbit around the head over the whole output ([`View::orbit`], ±[`ORBIT_YAW_DEG`]).
    Orbit,
}

/// The yaw amplitude of the orbit view, degrees.
pub const ORBIT_YAW_DEG: f64 = 35.0;

/// The size of each picture of `transition.png`, pixels.
const TRANSITION_PICTURE_SIZE: usize = 256;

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

/// Makes the synthetic dataset in `dir`, or reuses it when `dir/synthetic.json` records the same
/// configuration.
fn synthetic_dataset(dir: &Path, cfg: &SyntheticConfig, quiet: bool) -> Result<SyntheticActor> {
    let actor = SyntheticActor::new(cfg.clone())?;
    let marker = dir.join("synthetic.json");
    let stamp = format!("{cfg:?}");
    if std::fs::read_to_string(&marker).ok().as_deref() == Some(stamp.as_str())
        && Dataset::open(dir).is_ok()
    {
        return Ok(actor);
    }
    let pb = bar(quiet, actor.num_frames(), "capture");
    actor.write_dataset(dir, cfg.texture_size.min(1024), |done, _| {
        pb.set_position(done as u64);
    })?;
    pb.finish();
    write_atomic(marker, stamp.as_bytes())?;
    Ok(actor)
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
/// # Errors
/// A bad dataset, request or speed map is reported before any long work starts; later stages'
/// errors name the stage.
pub fn run(cfg: &PipelineConfig) -> Result<Report> {
    let t_all = Instant::now();
    let mut report = Report {
        sequence: cfg.sequence.clone(),
        ..Report::default()
    };
    std::fs::create_dir_all(&cfg.out)
        .map_err(|e| PipelineError::Other(format!("cannot create {}: {e}", cfg.out.display())))?;
    if cfg.texture_size < 16 || cfg.texture_size > 8192 {
        return Err(PipelineError::Other(format!(
            "--texture-size {}: use 16 to 8192",
            cfg.texture_size
        )));
    }
    // Validate the request and the view before any long work.
    let request = facegraph::Request::parse(&cfg.sequence)?;
    if let ViewMode::Fixed(v) = &cfg.view {
        v.validate()?;
    }
    check_render_size(cfg.render_width, cfg.render_height)?;

    // 1. The dataset.
    let t = Instant::now();
    let (ds_dir, actor) = match &cfg.dataset {
        Some(d) => (d.clone(), None),
        None => {
            let d = cfg.out.join("dataset");
            let a = synthetic_dataset(&d, &cfg.synthetic, cfg.quiet)?;
            (d, Some(a))
        }
    };
    let ds = Dataset::open(&ds_dir)?;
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
    let speed_png = match &cfg.speed_map {
        Some(p) => Some(faceblend::SpeedMap::from_png(
            p,
            cfg.texture_size,
            cfg.texture_size,
            4.0,
        )?),
        None => None,
    };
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
    PoseFile::from_poses(poses.iter().enumerate()).save(cfg.out.join("poses.json"))?;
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
            facecore::image::resize_bilinear(&still.view(), size, size)?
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
    for (ci, a) in ds.clips.iter().enumerate() {
        let span = &a.span;
        let dir = cfg
            .out
            .join("textures")
            .join(format!("{ci:02}_{}", span.label));
        let mut clip = TextureClip::create(&dir, span, size, size)?;
        if !used[ci] {
            // Not in the schedule: an empty clip keeps the indices aligned.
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
    let out_tex = cfg.out.join("frames").join("textures");
    let out_render = cfg.out.join("frames").join("render");
    for d in [&out_tex, &out_render] {
        std::fs::create_dir_all(d)
            .map_err(|e| PipelineError::Other(format!("cannot create {}: {e}", d.display())))?;
    }
    let tcfg = faceblend::TransitionConfig::default();
    let mut blenders: Vec<Option<faceblend::TransitionBlender>> =
        (0..schedule.transitions.len()).map(|_| None).collect();
    let mut cache = FrameCache {
        entries: Vec::new(),
    };
    let mut renderer = Renderer::new();
    let key_pose = poses[keyframe.frame].clone();
    let render_opts = RenderOptions {
        width: cfg.render_width,
        height: cfg.render_height,
        ..RenderOptions::default()
    };
    let pb = bar(cfg.quiet, schedule.len(), "output");
    let mut gif = if cfg.gif {
        Some(crate::render::GifWriter::create(
            &cfg.out.join("reanimation.gif"),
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
        // The head at the keyframe's pose with the jaw of the shown frame (dissolved towards
        // the incoming one in a transition).
        let shown = Pose {
            blend: frame_jaw(recipe, &ds, &poses, &db),
            ..key_pose.clone()
        };
        let view = match cfg.view {
            ViewMode::Fixed(v) => v,
            ViewMode::Orbit => View::orbit(k as f64 / schedule.len().max(1) as f64, ORBIT_YAW_DEG),
        };
        renderer.render_into(mesh, &shown, &view, &tex, &render_opts, &mut img)?;
        save_png(
            out_render.join(format!("{k:06}.png")),
            &img,
            BitDepth::Eight,
        )?;
        if let Some(g) = gif.as_mut() {
            g.push(&facecore::image::resize_bilinear(
                &img.view(),
                (cfg.render_width / 2).max(1),
                (cfg.render_height / 2).max(1),
            )?)?;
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
    )?;
    report.timings.output_s = t.elapsed().as_secs_f64();

    // 5. Export for game engines.
    let t = Instant::now();
    let export = cfg.out.join("export");
    facecore::export::save_obj_mtl(&export, "head", mesh, "../frames/textures/000000.png")?;
    let first = facecore::image::load_image(out_tex.join("000000.png"))?;
    facecore::export::save_glb(
        export.join("head.glb"),
        mesh,
        Some(&encode_png(&first, BitDepth::Eight)?),
        "head",
    )?;
    let morph_targets: Vec<String> = mesh.blendshapes.iter().map(|b| b.name.clone()).collect();
    let weights = schedule
        .frames
        .iter()
        .map(|recipe| {
            let mut w = frame_jaw(recipe, &ds, &poses, &db);
            w.resize(morph_targets.len(), 0.0);
            w
        })
        .collect();
    let clips = ds
        .clips
        .iter()
        .enumerate()
        .map(|(index, a)| ManifestClip {
            index,
            label: a.span.label.clone(),
            first: a.span.first,
            last: a.span.last,
            folder: format!("../textures/{index:02}_{}", a.span.label),
        })
        .collect();
    Manifest::new(
        ManifestMesh {
            glb: "head.glb".into(),
            obj: "head.obj".into(),
            morph_targets,
        },
        size,
        format!(
            "../frames/textures/{}.png",
            facecore::export::FRAME_PLACEHOLDER
        ),
        weights,
        clips,
        schedule.clone(),
    )?
    .save(export.join("manifest.json"))?;
    report.timings.export_s = t.elapsed().as_secs_f64();
    report.timings.total_s = t_all.elapsed().as_secs_f64();
    write_atomic(
        cfg.out.join("report.json"),
        serde_json::to_string_pretty(&report)
            .unwrap_or_default()
            .as_bytes(),
    )?;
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
) -> Result<()> {
    let Some(tr) = schedule.transitions.first() else {
        return Ok(());
    };
    // The head at the keyframe's pose, jaw closed, from the front.
    let pose = Pose {
        blend: Vec::new(),
        ..pose.clone()
    };
    let opts = RenderOptions {
        width: TRANSITION_PICTURE_SIZE,
        height: TRANSITION_PICTURE_SIZE,
        ..RenderOptions::default()
    };
    let mut renderer = Renderer::new();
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
        cut_row.push(renderer.render(mesh, &pose, &View::front(), &cut, &opts)?);
        blend_row.push(renderer.render(mesh, &pose, &View::front(), &blended, &opts)?);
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
