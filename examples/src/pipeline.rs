//! The end-to-end re-animation: dataset → tracking → dynamic textures → schedule → blended
//! transitions → free-viewpoint renders and a game-engine export.
//!
//! Everything streams: source frames are read one multi-view frame at a time, texture clips are
//! written and read back as PNG sequences, output frames are blended, rendered and written one
//! at a time (the animated GIF is encoded as it goes), so memory is bounded by one transition
//! window, not by the length of the output.

use std::path::{Path, PathBuf};
use std::time::Instant;

use facecore::FrameSource;
use facecore::dataset::Dataset;
use facecore::image::{BitDepth, Image, encode_png, save_png, write_atomic};
use facecore::pose::PoseFile;
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{Pose, TextureClip, TriMesh};
use indicatif::{ProgressBar, ProgressStyle};

use facecore::export::{Manifest, ManifestClip, ManifestMesh};
use facecore::render::{RenderOptions, Renderer, View};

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
    /// An option out of its range.
    #[error("{option} {value}: {expected}")]
    Option {
        /// The command-line option (`--fps`, …).
        option: &'static str,
        /// The value given.
        value: String,
        /// What it should be.
        expected: &'static str,
    },
    /// The dataset has no keyframe to start tracking from.
    #[error("{dataset}: fiducials.json with at least one keyframe is needed to start tracking")]
    NoKeyframe {
        /// The dataset folder.
        dataset: std::path::PathBuf,
    },
    /// `report.json` could not be serialised.
    #[error("report.json: {source}")]
    Report {
        /// The serialisation error.
        #[source]
        source: serde_json::Error,
    },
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
    /// per channel ([`facetex::LightingGain`]), before they are written. A lighting change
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

pub use crate::report::{Report, TexturesReport, Timings, TrackingReport, TransitionsReport};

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

impl PipelineConfig {
    /// Checks every option that does not need the capture: the texture size against
    /// [`facecore::limits`], the render size, the frame rate and transition length.
    ///
    /// # Errors
    /// [`PipelineError::Core`] with the bound, or [`PipelineError::Option`] naming the option.
    pub fn validate(&self) -> Result<()> {
        facecore::limits::check_texture_size(self.texture_size, 0, None)?;
        facecore::limits::check_image_size("--render-size", self.render_width, self.render_height)?;
        if self.render_width < 8 || self.render_height < 8 {
            return Err(PipelineError::Option {
                option: "--render-size",
                value: format!("{}x{}", self.render_width, self.render_height),
                expected: "at least 8x8",
            });
        }
        if let Some(f) = self.fps
            && !(f.is_finite() && f > 0.0 && f <= 1000.0)
        {
            return Err(PipelineError::Option {
                option: "--fps",
                value: f.to_string(),
                expected: "a rate in (0, 1000] frames per second",
            });
        }
        if let Some(t) = self.transition_s
            && !(t.is_finite() && t > 0.0 && t <= 3600.0)
        {
            return Err(PipelineError::Option {
                option: "--transition",
                value: t.to_string(),
                expected: "a positive number of seconds up to 3600",
            });
        }
        if let ViewMode::Fixed(v) = &self.view {
            // Finite, pitch within ±89°, distance outside the head and not absurdly far, in
            // bounding radii (so no mesh is needed to check it).
            v.validate()?;
        }
        Ok(())
    }

    /// Checks the options that depend on the capture: the texture memory for the rig's
    /// `cameras` against the memory the machine has free.
    ///
    /// # Errors
    /// [`PipelineError::Core`] for the memory estimate
    /// ([`facecore::limits::check_texture_size`]).
    pub fn validate_for(&self, cameras: usize) -> Result<()> {
        facecore::limits::check_texture_size(
            self.texture_size,
            cameras,
            facecore::limits::available_memory_bytes(),
        )?;
        Ok(())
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
        (Some(ds), _) => cfg.validate_for(ds.rig.len())?,
        (None, Some(a)) => cfg.validate_for(a.rig.len())?,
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
        // No dataset given: the synthetic actor's capture, a cache kept between runs (not
        // claimed, so a run never removes it).
        _ => {
            let d = out.path("dataset")?;
            if let Some(a) = &actor {
                synthetic_dataset(&d, a, cfg.quiet)?;
            }
            Dataset::open(&d)?
        }
    };
    let ds_dir = ds.root.clone();
    // The frame rate: given, or the dataset's (rig.json), or the synthetic actor's; otherwise
    // the planner assumes one and its report says so.
    let planner_cfg = facegraph::PlannerConfig {
        fps: cfg
            .fps
            .or(ds.fps)
            .or(actor.as_ref().map(|_| cfg.synthetic.fps)),
        ..facegraph::PlannerConfig::default()
    };
    let fps = planner_cfg.frame_rate();
    let planner_cfg = match cfg.transition_s {
        // The window is given at the output rate itself.
        Some(secs) => facegraph::PlannerConfig {
            window_frames: (secs * fps).round().max(2.0) as usize,
            window_reference_fps: fps,
            ..planner_cfg
        },
        None => planner_cfg,
    };
    report.fps = fps;
    let mut db = facegraph::ClipDatabase::from_spans(ds.spans(), ds.num_frames)?;
    // Planning runs twice. Loop points need the clips' textures, which are built after
    // tracking, so this first plan only says which clips to texture (it loops end to start);
    // the final plan, once they are built, loops them at their loop points. Both choose clips
    // the same way (loop points change only where a clip already played jumps back within
    // itself), so the final plan plays no clip this one does not.
    let t_plan = Instant::now();
    let schedule = facegraph::Planner::new(&db, planner_cfg.clone()).plan(&request)?;
    report.timings.planning_s = t_plan.elapsed().as_secs_f64();
    let keyframe = ds
        .keyframes
        .first()
        .cloned()
        .ok_or_else(|| PipelineError::NoKeyframe {
            dataset: ds_dir.clone(),
        })?;
    report.timings.dataset_s = t.elapsed().as_secs_f64();

    // 2. Tracking: every frame from the nearer keyframe, lost frames interpolated.
    let t = Instant::now();
    let mesh: &TriMesh = &ds.mesh;
    let mut tracker = facetrack::Tracker::new(mesh, &ds.rig, facetrack::TrackerConfig::default())?;
    let pb = bar(cfg.quiet, ds.num_frames, "tracking");
    let capture = tracker.track_capture(
        ds.num_frames,
        ds.keyframes.iter().cloned(),
        |f| Ok(ds.read_frame(f)?),
        &facetrack::CaptureOptions::default(),
        |p| pb.set_position(p.done as u64),
    )?;
    pb.finish();
    let poses = capture.poses();
    report.tracking.keyframe_rms_px = capture
        .keyframes
        .iter()
        .filter_map(|k| k.fit.as_ref().map(|f| f.rms_px))
        .fold(0.0, f64::max);
    report.tracking.frames = poses.len();
    report.tracking.lost = capture.lost();
    report.tracking.lost_frames = report.tracking.lost.len();
    report.tracking.mean_iterations = capture.mean_iterations();
    PoseFile::from_poses(poses.iter().enumerate()).save(out.claim_file("poses.json")?)?;
    if let Some(gt) = ds.ground_truth()? {
        let score = facetrack::TrackingScore::of_capture(mesh, &ds.rig, &capture, &gt);
        report.tracking.mean_reprojection_px = score.mean_px;
        report.tracking.max_reprojection_px = score.worst_frame_px;
        report.tracking.jaw_abs_err = score.weight_mean_abs_err.first().copied().unwrap_or(0.0);
    } else {
        report.tracking.mean_reprojection_px = f64::NAN;
    }
    report.timings.tracking_s = t.elapsed().as_secs_f64();

    // 3. Dynamic textures: every clip the schedule plays, lighting normalised, written to disk
    // (the others as empty clips, so the schedule's clip indices still name their folders).
    let t = Instant::now();
    let size = cfg.texture_size;
    let spans = ds.spans();
    let used: Vec<bool> = (0..spans.len())
        .map(|ci| {
            schedule.frames.iter().any(|r| {
                r.primary.clip == ci || r.transition.as_ref().is_some_and(|t| t.incoming.clip == ci)
            })
        })
        .collect();
    let tex_dir = out.claim_dir("textures")?;
    let job = facetex::ClipsJob {
        poses: &poses,
        spans: &spans,
        build: Some(&used),
        out_dir: &tex_dir,
    };
    let tex_cfg = facetex::ClipsConfig {
        normalise_lighting: cfg.normalise_lighting,
        ..facetex::ClipsConfig::default()
    };
    let pb = bar(cfg.quiet, 2 * job.frames(), "textures");
    // The synthetic actor's true textures score the clips.
    let mut truth = actor.as_ref().map(|a| {
        move |f: usize, size: usize| -> std::result::Result<Image, facecore::BoxError> {
            Ok(a.texture(f, size))
        }
    });
    let truth = truth.as_mut().map(|t| t as &mut facetex::TruthFn<'_>);
    let written = facetex::write_texture_clips(&ds, size, tex_cfg, &job, truth, |_| pb.inc(1))?;
    pb.finish();
    let valid_mask = facecore::TexelMap::new(mesh, size, size)?.valid_mask();
    let clips_on_disk = written.texture_clips();
    let tex = written.summary();
    // The transitions' scores: the clips' own per-frame change, on the frames as written.
    let mut scorer =
        faceblend::TransitionScorer::new(&valid_mask, &faceblend::ScoreConfig::default())?;
    for (ci, clip) in clips_on_disk.iter().enumerate().filter(|(ci, _)| used[*ci]) {
        for i in 0..clip.len() {
            scorer.push_clip_frame(ci, &clip.frame(i)?)?;
        }
    }
    report.textures = TexturesReport {
        clips: tex.clips,
        frames: tex.frames,
        psnr_db: tex.psnr_db.unwrap_or(f64::NAN),
        seam_jump_before: tex.seam_jump_raw,
        seam_jump_after: tex.seam_jump_after,
        seam_reduction: tex.seam_reduction,
        label_flicker: tex.label_flicker,
        energy: tex.energy,
        lighting_gains: tex.lighting_gains,
    };
    report.timings.textures_s = t.elapsed().as_secs_f64();

    // The final plan: each textured clip's loop points, from its distance matrix on 1/8-size
    // frames (cached in the clip's folder).
    let t_plan = Instant::now();
    let textured = clips_on_disk.iter().enumerate().filter(|(ci, _)| used[*ci]);
    db.set_loops_from_clips(textured, &Default::default(), &Default::default())?;
    let plan = facegraph::Planner::new(&db, planner_cfg).plan_detailed(&request)?;
    report.planning = plan.summary();
    let schedule = plan.schedule;
    report.timings.planning_s += t_plan.elapsed().as_secs_f64();

    // 4. Blend, render and write the output frame by frame.
    let t = Instant::now();
    let out_tex = out.claim_dir("frames/textures")?;
    let out_render = out.claim_dir("frames/render")?;
    // The schedule player owns the blenders (registered ahead on a background thread) and the
    // jaw of each output frame, found by clip index from the clips' source spans.
    let player_cfg = faceblend::PlayerConfig {
        speed: match speed_png {
            Some(s) => faceblend::SpeedChoice::Map(s),
            None => faceblend::SpeedChoice::default(),
        },
        ..faceblend::PlayerConfig::default()
    };
    let mut player =
        faceblend::SchedulePlayer::new(schedule.clone(), clips_on_disk, valid_mask, player_cfg)?;
    player.set_weights(faceblend::ClipWeights::from_spans(&ds.spans(), &poses)?)?;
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
            &out.claim_file("reanimation.gif")?,
            fps,
        )?)
    } else {
        None
    };
    let mut img = Image::zeros((cfg.render_height, cfg.render_width, 3));
    let mut tex = Image::zeros((size, size, 3));
    let mut jaw = Vec::new();
    for k in 0..player.len() {
        player.frame_into(k, &mut tex)?;
        player.score_frame(k, &tex, &mut scorer)?;
        save_png(out_tex.join(format!("{k:06}.png")), &tex, BitDepth::Eight)?;
        // The head at the keyframe's pose with the weights of the shown frame (dissolved towards
        // the incoming one in a transition), found by clip index from the clips' source spans.
        player.weights_into(k, &mut jaw)?;
        let shown = Pose {
            blend: jaw.clone(),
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
        pb.inc(1);
    }
    pb.finish();
    if let Some(g) = gif {
        g.finish()?;
    }
    report.transitions = TransitionsReport::new(schedule.transitions.len(), &scorer.scores());
    out.claim_file("transition.png")?;
    transition_picture(cfg, &mut player, mesh, &key_pose)?;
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
    let morph_targets: Vec<String> = mesh.blendshapes.iter().map(|b| b.name.clone()).collect();
    let weights = (0..player.len())
        .map(|k| {
            let mut w = player.weights(k)?;
            w.resize(morph_targets.len(), 0.0);
            Ok(w)
        })
        .collect::<Result<Vec<_>>>()?;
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
        out.claim_file("report.json")?,
        serde_json::to_string_pretty(&report)
            .map_err(|source| PipelineError::Report { source })?
            .as_bytes(),
    )?;
    out.finish()?;
    Ok(report)
}

/// `transition.png`: five frames across the first transition window, rendered from the front,
/// hard cut (top) against the blended transition (bottom).
fn transition_picture(
    cfg: &PipelineConfig,
    player: &mut faceblend::SchedulePlayer<TextureClip>,
    mesh: &TriMesh,
    pose: &Pose,
) -> Result<()> {
    let schedule = player.schedule().clone();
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
    let mut blended = Image::zeros((1, 1, 3));
    for j in 0..5 {
        let k = tr.start + (j * (tr.len.saturating_sub(1))) / 4;
        let Some(recipe) = schedule.frames.get(k) else {
            continue;
        };
        player.frame_into(k, &mut blended)?;
        // A hard cut at the middle of the window: the outgoing frame before it, the incoming after.
        let cut = match &recipe.transition {
            Some(s) if j >= 2 => player.clip_frame(s.incoming)?,
            _ => player.clip_frame(recipe.primary)?,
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
