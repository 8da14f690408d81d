//! What a program that `cargo add`s the five crates writes to re-animate a dataset folder: the
//! public API alone, no code from `examples/src`. The function below is the README's
//! "re-animation in 30 lines" example, run here on a small synthetic capture and checked against
//! what the request asks for.

use std::path::Path;

use facecore::{
    BoxError, Dataset, FrameSource, Image, RenderOptions, Renderer, TexelMap, View, save_png,
};

/// Dataset folder → rendered frames `out/NNNNNN.png`; returns the schedule played.
fn reanimate(dataset: &Path, out: &Path, request: &str) -> Result<facecore::Schedule, BoxError> {
    let ds = Dataset::open(dataset)?;
    let request = facegraph::Request::parse(request)?;
    // 1. Track every frame from the keyframes (lost frames interpolated).
    let mut tracker = facetrack::Tracker::new(&ds.mesh, &ds.rig, Default::default())?;
    let capture = tracker.track_capture(
        ds.num_frames,
        ds.keyframes.clone(),
        |f| Ok(ds.read_frame(f)?),
        &Default::default(),
        |_| {},
    )?;
    let (poses, spans, size) = (capture.poses(), ds.spans(), 128);
    // 2. One dynamic texture clip per annotated clip, lighting normalised.
    let job = facetex::ClipsJob {
        poses: &poses,
        spans: &spans,
        build: None,
        out_dir: &out.join("textures"),
    };
    let clips = facetex::write_texture_clips(&ds, size, Default::default(), &job, None, |_| {})?;
    // 3. The request becomes a frame-exact schedule (clips loop at their loop points).
    let mut db = facegraph::ClipDatabase::from_spans(spans.clone(), ds.num_frames)?;
    let clips = clips.texture_clips();
    db.set_loops_from_clips(
        clips.iter().enumerate(),
        &Default::default(),
        &Default::default(),
    )?;
    let planner_cfg = facegraph::PlannerConfig::at_fps(ds.fps.unwrap_or(30.0));
    let schedule = facegraph::Planner::new(&db, planner_cfg).plan(&request)?;
    // 4. Play it (transitions registered and blended) and render each frame on an orbit.
    let mask = TexelMap::new(&ds.mesh, size, size)?.valid_mask();
    let mut player = faceblend::SchedulePlayer::new(schedule, clips, mask, Default::default())?;
    player.set_weights(faceblend::ClipWeights::from_spans(&spans, &poses)?)?;
    let (mut renderer, opts) = (Renderer::new(), RenderOptions::default());
    let (mut tex, mut img) = (Image::zeros((size, size, 3)), Image::zeros((1, 1, 3)));
    let mut pose = poses[ds.keyframes[0].frame].clone();
    for k in 0..player.len() {
        player.frame_into(k, &mut tex)?;
        player.weights_into(k, &mut pose.blend)?;
        let view = View::orbit(k as f64 / player.len() as f64, 30.0);
        renderer.render_into(&ds.mesh, &pose, &view, &tex, &opts, &mut img)?;
        save_png(
            out.join(format!("{k:06}.png")),
            &img,
            facecore::BitDepth::Eight,
        )?;
    }
    Ok(player.schedule().clone())
}

#[test]
fn a_dataset_folder_is_reanimated_with_the_public_api_alone() {
    let dir = tempfile::tempdir().expect("tmp");
    let actor = facecore::synthetic::SyntheticActor::new(
        facecore::synthetic::SyntheticConfig::small().with_frames_per_clip(16),
    )
    .expect("actor");
    let dataset = dir.path().join("dataset");
    actor
        .write_dataset(&dataset, 128, |_, _| {})
        .expect("capture");
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).expect("out");
    // 1 s of smile at 30 fps is 30 frames, longer than the 16-frame clip: it must loop.
    let schedule = reanimate(&dataset, &out, "neutral:0.5s smile:1s talk").expect("reanimates");
    let frames = schedule.len();
    let smile = actor
        .clips
        .iter()
        .position(|c| c.label.as_str() == "smile")
        .expect("smile clip");
    let mut shown = std::collections::HashMap::new();
    for r in schedule.frames.iter().filter(|r| r.primary.clip == smile) {
        *shown.entry(r.primary.frame).or_insert(0usize) += 1;
    }
    assert!(
        shown.values().sum::<usize>() >= 30 - 16 && shown.values().any(|&n| n > 1),
        "smile must loop to fill 1 s: {shown:?}"
    );
    // Exactly the schedule's frames were written.
    assert!(out.join(format!("{:06}.png", frames - 1)).exists());
    assert!(!out.join(format!("{frames:06}.png")).exists());
    // Every frame was rendered, with the head on the background.
    for k in [0, frames / 2, frames - 1] {
        let img = facecore::load_rgb(out.join(format!("{k:06}.png"))).expect("frame");
        let bg = facecore::render::DEFAULT_BACKGROUND;
        let head = img
            .outer_iter()
            .flat_map(|row| {
                row.outer_iter()
                    .map(|px| (0..3).any(|c| (px[c] - bg[c]).abs() > 0.05))
                    .collect::<Vec<_>>()
            })
            .filter(|&h| h)
            .count();
        assert!(
            head > img.len() / 3 / 20,
            "frame {k}: only {head} head pixels"
        );
    }
    // The texture clips read back whole.
    let clip =
        facecore::TextureClip::open(out.join(format!("textures/{smile:02}_smile"))).expect("clip");
    assert_eq!(clip.len(), 16);
}
