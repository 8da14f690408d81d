//! Tracking with what a real capture hands the tracker: a rough (decimated) proxy head and
//! fiducials clicked with noise, scored on the true head's vertices.

use facecore::Dataset;
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facetrack::{CaptureOptions, Tracker, TrackerConfig, TrackingScore};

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
