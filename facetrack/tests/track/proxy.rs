//! Tracking with what a real capture hands the tracker: a rough (decimated) proxy head and
//! fiducials clicked with noise, scored on the true head's vertices.

use facecore::Dataset;
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facetrack::{
    CaptureOptions, RefineConfig, Tracker, TrackerConfig, TrackingScore, refine_keyframe,
    vertex_reprojection_error,
};

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// The small actor's 6k-triangle head handed over as a 10× coarser proxy, with fiducials
/// clicked at `noise_px` (in pixels of these 320×180 images).
fn proxy_actor(noise_px: f64, frames: usize) -> SyntheticActor {
    SyntheticActor::new(
        SyntheticConfig {
            proxy_triangles: Some(600),
            fiducial_noise_px: noise_px,
            ..SyntheticConfig::small()
        }
        .with_total_frames(frames),
    )
    .expect("synthetic actor")
}

/// The small actor handed over as a 1200-triangle proxy (the size of a 10× decimated default
/// head) with fiducials clicked at 1 px.
fn clicked_1200() -> SyntheticConfig {
    SyntheticConfig {
        proxy_triangles: Some(1200),
        fiducial_noise_px: 1.0,
        seed: 3,
        ..SyntheticConfig::small()
    }
}

/// On a dataset whose `mesh.obj` is a proxy, the score is that of the true head's vertices (the
/// actor's own mesh, posed by the estimate and by the truth), not the proxy's.
#[test]
fn a_proxy_dataset_is_scored_on_the_true_head() -> TestResult {
    let a = proxy_actor(0.0, 6);
    let tmp = tempfile::tempdir()?;
    a.write_dataset(tmp.path(), 64, |_, _| {})?;
    let ds = Dataset::open(tmp.path())?;
    assert!(ds.mesh.num_vertices() * 5 < a.mesh.num_vertices());
    let mut tracker = Tracker::new(&ds.mesh, &ds.rig, TrackerConfig::default())?;
    let capture = tracker.track_capture(
        3,
        ds.keyframes.iter().cloned(),
        |f| Ok(ds.read_frame(f)?),
        &CaptureOptions::default(),
        |_| {},
    )?;
    let score = TrackingScore::of_dataset(&ds, &capture)?.ok_or("no ground truth")?;
    let score_on = |mesh| {
        let poses = capture
            .frames
            .iter()
            .map(|f| (f.frame, &f.pose, a.pose(f.frame)));
        TrackingScore::new(mesh, &a.rig, poses)
    };
    let (on_true_head, on_proxy) = (score_on(&a.mesh), score_on(&ds.mesh));
    assert_eq!(score.vertices, a.mesh.num_vertices());
    approx::assert_relative_eq!(score.mean_px, on_true_head.mean_px, epsilon = 1e-9);
    assert!(
        (score.mean_px - on_proxy.mean_px).abs() > 1e-9,
        "scored on the proxy: {} px",
        score.mean_px
    );
    // Without truth/ the same dataset scores on mesh.obj.
    std::fs::remove_dir_all(tmp.path().join(facecore::dataset::TRUTH_DIR))?;
    let plain = TrackingScore::of_dataset(&Dataset::open(tmp.path())?, &capture)?
        .ok_or("no ground truth")?;
    assert_eq!(plain.vertices, ds.mesh.num_vertices());
    approx::assert_relative_eq!(plain.mean_px, on_proxy.mean_px, epsilon = 1e-9);
    Ok(())
}

/// Fiducials clicked with 1 px noise on a 1200-triangle proxy (the size of a 10× decimated
/// default head) leave the keyframe fit 0.63 px off on the true head's vertices; the photometric
/// refinement pulls it in: at least a third lower, and below 0.35 px (0.27 px measured; the
/// floor is the proxy's shape error: a 600-triangle proxy's is about 0.6 px at this size, and
/// refining a fit already better than that makes it worse).
#[test]
fn refinement_pulls_a_clicked_keyframe_in() -> TestResult {
    let a = SyntheticActor::new(clicked_1200().with_total_frames(1))?;
    let head = a.dataset_head(0)?;
    let tracker = Tracker::new(&head.mesh, &a.rig, TrackerConfig::default())?;
    let fit = tracker.fit_fiducials(&head.keyframe, None)?;
    let truth = a.pose(0);
    let before = vertex_reprojection_error(&a.mesh, &a.rig, &truth, &fit.pose).mean_px;
    let r = refine_keyframe(
        &head.mesh,
        &a.rig,
        &a.render(0),
        &fit.pose,
        Some(&head.keyframe),
        &RefineConfig::default(),
    )?;
    let after = vertex_reprojection_error(&a.mesh, &a.rig, &truth, &r.pose).mean_px;
    assert!(
        after < 0.35 && after < before * 0.67,
        "fit {before:.3} px, refined {after:.3} px"
    );
    assert!(r.moved_px > 0.0 && r.iterations > 0);
    Ok(())
}

/// End to end on the proxy: the first clip (8 frames) tracked from the clicked keyframe with the refinement on
/// stays under 0.4 px on the true head's vertices in every frame, where the fiducial fit alone
/// leaves every frame above 0.5 px (the keyframe's error is every frame's).
#[test]
fn a_proxy_capture_with_clicked_fiducials_tracks_under_half_a_pixel() -> TestResult {
    let a = SyntheticActor::new(clicked_1200().with_frames_per_clip(8))?;
    let head = a.dataset_head(0)?;
    let run = |refine: Option<RefineConfig>| -> Result<TrackingScore, Box<dyn std::error::Error>> {
        let mut tracker = Tracker::new(&head.mesh, &a.rig, TrackerConfig::default())?;
        let options = CaptureOptions {
            refine_keyframes: refine,
            ..CaptureOptions::default()
        };
        let capture = tracker.track_capture(
            8,
            [head.keyframe.clone()],
            |f| Ok(a.render(f)),
            &options,
            |_| {},
        )?;
        assert!(capture.lost().is_empty(), "lost {:?}", capture.lost());
        assert_eq!(
            capture.keyframes[0].refine.is_some(),
            options.refine_keyframes.is_some()
        );
        let poses = capture
            .frames
            .iter()
            .map(|f| (f.frame, &f.pose, a.pose(f.frame)));
        Ok(TrackingScore::new(&a.mesh, &a.rig, poses))
    };
    let plain = run(None)?;
    let refined = run(Some(RefineConfig::default()))?;
    assert!(
        plain.per_frame_px.iter().all(|f| f.1 > 0.5),
        "fit only: {:?}",
        plain.per_frame_px
    );
    assert!(
        refined.worst_frame_px < 0.4,
        "refined: {:?}",
        refined.per_frame_px
    );
    Ok(())
}
