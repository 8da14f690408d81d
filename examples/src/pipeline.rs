//! The end-to-end re-animation: dataset → tracking → dynamic textures → schedule → blended
//! transitions → free-viewpoint renders and a game-engine export, each stage one or two calls
//! into the crates.
//!
//! Everything streams: source frames are read one multi-view frame at a time, texture clips are
//! written and read back as PNG sequences, output frames are blended, rendered and written one
//! at a time (the animated GIF is encoded as it goes), so memory is bounded by one transition
//! window, not by the length of the output.

use std::time::Instant;

use facecore::dataset::Dataset;
use facecore::export::{FRAME_PLACEHOLDER, ManifestClip};
use facecore::image::{BitDepth, Image, save_png, write_atomic};
use facecore::pose::PoseFile;
use facecore::render::{RenderOptions, Renderer, View};
use facecore::synthetic::SyntheticActor;
use facecore::{OutputDir, Par, Pose};
use indicatif::{ProgressBar, ProgressStyle};

/// The size of each picture of `transition.png`, pixels, and how many across the window.
const TRANSITION_PICTURE: (usize, usize) = (256, 5);

mod config;

pub use crate::report::{Report, Timings};
pub use config::{ORBIT_YAW_DEG, PipelineConfig, PipelineError, Result, ViewMode};
pub use facecore::synthetic::SYNTHETIC_TOOL;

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
    cfg.validate()?;
    let request = facegraph::Request::parse(&cfg.sequence)?;
    let (given, actor) = match &cfg.dataset {
        Some(d) => (Some(Dataset::open(d)?), None),
        None => (None, Some(SyntheticActor::new(cfg.synthetic.clone())?)),
    };
    let cameras = given.as_ref().map(|d| d.rig.len());
    cfg.validate_for(cameras.or(actor.as_ref().map(|a| a.rig.len())).unwrap_or(0))?;
    if let Some(ds) = &given {
        ds.still_texture()?; // a truncated still texture fails here, not after tracking
    }
    let size = cfg.texture_size;
    let speed = match &cfg.speed_map {
        Some(p) => {
            let map = faceblend::SpeedMap::from_png(p, size, size, 4.0, Par::Rayon)?;
            faceblend::SpeedChoice::Map(map)
        }
        None => faceblend::SpeedChoice::default(),
    };
    let out = OutputDir::create(&cfg.out, "reanimate")?;

    // 1. The dataset: given, or the synthetic actor's, a cache kept between runs (not claimed,
    // so a run never removes it).
    let t = Instant::now();
    let ds = match (given, &actor) {
        (Some(ds), _) => ds,
        (None, Some(a)) => {
            let pb = bar(cfg.quiet, a.num_frames(), "capture");
            let still = a.config.texture_size.min(1024);
            let ds = a.ensure_dataset(out.path("dataset")?, still, |d, _| {
                pb.set_position(d as u64)
            })?;
            pb.finish();
            ds
        }
        (None, None) => Dataset::open(out.path("dataset")?)?,
    };
    let planner_cfg = cfg.planner(ds.fps)?;
    report.fps = planner_cfg.frame_rate();
    let spans = ds.spans();
    let mut db = facegraph::ClipDatabase::from_spans(spans.clone(), ds.num_frames)?;
    // Planning runs twice. Loop points need the clips' textures, built after tracking, so this
    // first plan only says which clips to texture (it loops end to start); the final plan loops
    // them at their loop points. Both choose the same clips (loop points change only where a
    // clip already played jumps back within itself).
    let t_plan = Instant::now();
    let used = facegraph::Planner::new(&db, planner_cfg.clone())
        .plan(&request)?
        .clips_shown(spans.len());
    report.timings.planning_s = t_plan.elapsed().as_secs_f64();
    let keyframe =
        ds.keyframes
            .first()
            .map(|k| k.frame)
            .ok_or_else(|| PipelineError::NoKeyframe {
                dataset: ds.root.clone(),
            })?;
    report.timings.dataset_s = t.elapsed().as_secs_f64();

    // 2. Tracking: every frame from the nearer keyframe, lost frames interpolated.
    let t = Instant::now();
    let mesh = &ds.mesh;
    let mut tracker = facetrack::Tracker::new(mesh, &ds.rig, facetrack::TrackerConfig::default())?;
    let pb = bar(cfg.quiet, ds.num_frames, "tracking");
    let options = facetrack::CaptureOptions {
        refine_keyframes: cfg.refine_keyframes.then(facetrack::RefineConfig::default),
        ..facetrack::CaptureOptions::default()
    };
    let capture = tracker.track_capture(
        ds.num_frames,
        ds.keyframes.iter().cloned(),
        |f| Ok(ds.read_frame(f)?),
        &options,
        |p| pb.set_position(p.done as u64),
    )?;
    pb.finish();
    let poses = capture.poses();
    PoseFile::from_poses(poses.iter().enumerate()).save(out.claim_file("poses.json")?)?;
    let score = facetrack::TrackingScore::of_dataset(&ds, &capture)?;
    report.tracking = capture.summary(score.as_ref());
    report.timings.tracking_s = t.elapsed().as_secs_f64();

    // 3. Dynamic textures: every clip the schedule plays, lighting normalised, written to disk
    // (the others as empty clips, so the schedule's clip indices still name their folders);
    // the synthetic actor's true textures score them.
    let t = Instant::now();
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
    let mut truth = actor.as_ref().map(|a| {
        move |f: usize, size: usize| -> std::result::Result<Image, facecore::BoxError> {
            Ok(a.texture(f, size))
        }
    });
    let truth = truth.as_mut().map(|t| t as &mut facetex::TruthFn<'_>);
    let written = facetex::write_texture_clips(&ds, size, tex_cfg, &job, truth, |_| pb.inc(1))?;
    pb.finish();
    report.textures = written.summary();
    let clips = written.texture_clips();
    report.timings.textures_s = t.elapsed().as_secs_f64();

    // The final plan: each textured clip's loop points, from its distance matrix on 1/8-size
    // frames (cached in the clip's folder).
    let t_plan = Instant::now();
    let textured = || clips.iter().enumerate().filter(|(ci, _)| used[*ci]);
    db.set_loops_from_clips(textured(), &Default::default(), &Default::default())?;
    let plan = facegraph::Planner::new(&db, planner_cfg).plan_detailed(&request)?;
    report.planning = plan.summary();
    let schedule = plan.schedule;
    report.timings.planning_s += t_plan.elapsed().as_secs_f64();

    // 4. Blend, render and write the output frame by frame. The schedule player owns the
    // blenders (registered ahead on a background thread) and the weights of each output frame,
    // found by clip index from the clips' source spans; the scorer scores what is written.
    let t = Instant::now();
    let valid_mask = facecore::TexelMap::new(mesh, size, size)?.valid_mask();
    let mut scorer =
        faceblend::TransitionScorer::new(&valid_mask, &faceblend::ScoreConfig::default())?;
    for (ci, clip) in textured() {
        scorer.push_clip(ci, clip)?;
    }
    let (out_tex, out_render) = (
        out.claim_dir("frames/textures")?,
        out.claim_dir("frames/render")?,
    );
    let player_cfg = faceblend::PlayerConfig {
        speed,
        ..faceblend::PlayerConfig::default()
    };
    let mut player =
        faceblend::SchedulePlayer::new(schedule.clone(), clips, valid_mask, player_cfg)?;
    player.set_weights(faceblend::ClipWeights::from_spans(&spans, &poses)?)?;
    let mut renderer = Renderer::new();
    let (w, h) = (cfg.render_width, cfg.render_height);
    let render_opts = RenderOptions {
        width: w,
        height: h,
        ..RenderOptions::default()
    };
    let mut gif = match cfg.gif {
        true => Some(crate::render::GifWriter::create(
            &out.claim_file("reanimation.gif")?,
            report.fps,
        )?),
        false => None,
    };
    let pb = bar(cfg.quiet, schedule.len(), "output");
    let (mut img, mut tex) = (Image::zeros((h, w, 3)), Image::zeros((size, size, 3)));
    // The head at the keyframe's pose with the weights of the frame shown.
    let mut shown = poses[keyframe].clone();
    for k in 0..player.len() {
        player.frame_into(k, &mut tex)?;
        player.score_frame(k, &tex, &mut scorer)?;
        save_png(out_tex.join(format!("{k:06}.png")), &tex, BitDepth::Eight)?;
        player.weights_into(k, &mut shown.blend)?;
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
            let half = (w / 2).max(1);
            g.push(&facecore::image::resize_bilinear(
                &img.view(),
                half,
                (h / 2).max(1),
            )?)?;
        }
        pb.inc(1);
    }
    pb.finish();
    if let Some(g) = gif {
        g.finish()?;
    }
    report.transitions = scorer.scores().summary(schedule.transitions.len());
    let (pic_size, columns) = TRANSITION_PICTURE;
    let key_pose: &Pose = &poses[keyframe];
    if let Some(pic) =
        faceblend::transition_picture(&mut player, 0, mesh, key_pose, pic_size, columns)?
    {
        save_png(out.claim_file("transition.png")?, &pic, BitDepth::Eight)?;
    }
    report.timings.output_s = t.elapsed().as_secs_f64();

    // 5. Export for game engines: OBJ, glTF and the manifest of every output frame.
    let t = Instant::now();
    let weights: Vec<Vec<f64>> = (0..player.len())
        .map(|k| player.weights(k))
        .collect::<std::result::Result<_, _>>()?;
    let first = facecore::image::load_image(out_tex.join("000000.png"))?;
    facecore::export::write_export(
        out.claim_dir("export")?,
        mesh,
        &first,
        format!("../frames/textures/{FRAME_PLACEHOLDER}.png"),
        weights,
        ManifestClip::from_spans(&spans, |i, label| format!("../textures/{i:02}_{label}")),
        schedule,
    )?;
    report.timings.export_s = t.elapsed().as_secs_f64();
    report.timings.total_s = t_all.elapsed().as_secs_f64();
    let json =
        serde_json::to_string_pretty(&report).map_err(|source| PipelineError::Report { source })?;
    write_atomic(out.claim_file("report.json")?, json.as_bytes())?;
    out.finish()?;
    Ok(report)
}
