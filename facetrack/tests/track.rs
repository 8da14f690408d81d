//! facetrack against the synthetic actor's ground truth (small images so the suite stays fast;
//! the 1280×720 figures come from the `track` example and the bench).

use approx::assert_relative_eq;
use facecore::nalgebra::Vector3;
use facecore::synthetic::noise::SplitMix64;
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{FiducialPoint, Image, Keyframe, Rig, ShapeMismatch};
use facetrack::{
    LostReason, SequenceOptions, TrackError, Tracker, TrackerConfig, Verdict,
    vertex_reprojection_error,
};

fn actor(noise: f32) -> SyntheticActor {
    let mut cfg = SyntheticConfig::small();
    cfg.noise_sigma = noise;
    SyntheticActor::new(cfg).expect("synthetic actor")
}

/// Tracks frames `1..=n` from the true keyframe pose of frame 0; returns per-frame
/// (mean reprojection px, jaw error) and the mean iterations.
fn track_clip(actor: &SyntheticActor, n: usize) -> (Vec<(f64, f64)>, f64, Vec<usize>) {
    track_clip_with_rig(actor, &actor.rig, n)
}

/// [`track_clip`] with the tracker given `rig` instead of the actor's (scored in the actor's).
fn track_clip_with_rig(
    actor: &SyntheticActor,
    rig: &Rig,
    n: usize,
) -> (Vec<(f64, f64)>, f64, Vec<usize>) {
    let mut tracker = Tracker::new(&actor.mesh, rig, TrackerConfig::default()).expect("tracker");
    let kf_pose = actor.pose(0);
    tracker
        .set_keyframe(&actor.render(0), &kf_pose)
        .expect("keyframe");
    let seq = tracker
        .track_sequence(
            1..=n,
            &kf_pose,
            |f| Ok(actor.render(f)),
            &SequenceOptions::default(),
            |_, _, _| {},
        )
        .expect("sequence");
    let errs = seq
        .frames
        .iter()
        .filter_map(|f| {
            let p = f.report.pose.as_ref()?;
            let truth = actor.pose(f.frame);
            let e = vertex_reprojection_error(&actor.mesh, &actor.rig, &truth, p);
            Some((e.mean_px, (p.blend[0] - truth.blend[0]).abs()))
        })
        .collect();
    (errs, seq.mean_iterations(), seq.lost())
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    s / n.max(1) as f64
}

#[test]
fn noise_free_tracking_is_sub_pixel_with_the_jaw() {
    let a = actor(0.0);
    // 30 frames: neutral, blink and smile clips, with the lighting change between clips.
    let (errs, iters, lost) = track_clip(&a, 30);
    assert!(lost.is_empty(), "lost frames {lost:?}");
    let m = mean(errs.iter().map(|e| e.0));
    let jaw = errs.iter().map(|e| e.1).fold(0.0, f64::max);
    eprintln!("noise-free: mean {m:.4} px, max jaw error {jaw:.4}, {iters:.2} iterations/frame");
    assert!(m < 0.2, "mean vertex reprojection error {m} px");
    assert!(jaw < 0.02, "jaw error {jaw}");
    assert!(iters < 10.0, "{iters} Gauss-Newton iterations per frame");
}

#[test]
fn noisy_tracking_stays_below_half_a_pixel() {
    let a = actor(0.01);
    let (errs, iters, lost) = track_clip(&a, 20);
    assert!(lost.is_empty(), "lost frames {lost:?}");
    let m = mean(errs.iter().map(|e| e.0));
    let jaw = mean(errs.iter().map(|e| e.1));
    eprintln!("σ = 0.01: mean {m:.4} px, mean jaw error {jaw:.4}, {iters:.2} iterations/frame");
    assert!(m < 0.5, "mean vertex reprojection error {m} px");
    assert!(jaw < 0.02, "jaw error {jaw}");
}

/// The drift criterion: a 300-frame sequence (the default script — neutral, blink, smile,
/// talk, surprise, neutral — with its head motion and a lighting change per clip) tracked from
/// its keyframe: the mean vertex reprojection error of the last 30 frames at most 1.5× that of
/// the first 30. Both windows are neutral, so the ratio compares like with like; and to show
/// that nothing accumulates whatever the content, every frame of the last window is also
/// tracked alone, seeded with the previous frame's true pose: the sequence must not be worse.
#[test]
fn a_300_frame_sequence_does_not_drift() {
    let cfg = SyntheticConfig {
        script: SyntheticConfig::default().script,
        ..SyntheticConfig::small()
    }
    .with_total_frames(300);
    let a = SyntheticActor::new(cfg).expect("actor");
    assert_eq!(a.num_frames(), 300);
    let mut tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    let kf_pose = a.pose(0);
    tracker
        .set_keyframe(&a.render(0), &kf_pose)
        .expect("keyframe");
    let mut alone = tracker.clone();
    let seq = tracker
        .track_sequence(
            1..300,
            &kf_pose,
            |f| Ok(a.render(f)),
            &SequenceOptions::default(),
            |_, _, _| {},
        )
        .expect("sequence");
    assert!(seq.lost().is_empty(), "lost frames {:?}", seq.lost());
    let err = |f: usize, p: &facecore::Pose| {
        vertex_reprojection_error(&a.mesh, &a.rig, &a.pose(f), p).mean_px
    };
    let errs: Vec<f64> = seq
        .frames
        .iter()
        .map(|f| err(f.frame, f.report.pose.as_ref().expect("tracked")))
        .collect();
    let w = 30;
    let first = mean(errs[..w].iter().copied());
    let last = mean(errs[errs.len() - w..].iter().copied());
    let last_frames = &seq.frames[seq.frames.len() - w..];
    // The last window differs from the keyframe in lighting (another clip).
    let (f0, fl) = (a.ground_truth(1), a.ground_truth(last_frames[0].frame));
    assert_ne!(f0.clip, fl.clip);
    let dl: f32 = f0
        .lighting
        .iter()
        .zip(&fl.lighting)
        .map(|(x, y)| (x - y).abs())
        .sum();
    assert!(dl > 0.01, "lighting {:?} vs {:?}", f0.lighting, fl.lighting);
    let last_alone = mean(last_frames.iter().map(|f| {
        let rep = alone
            .track(&a.render(f.frame), &a.pose(f.frame - 1))
            .expect("track");
        err(f.frame, rep.pose.as_ref().expect("tracked"))
    }));
    eprintln!(
        "300 frames: first {w} {first:.4} px, last {w} {last:.4} px (ratio {:.3}); last {w} tracked alone {last_alone:.4} px, {:.2} iterations/frame",
        last / first,
        seq.mean_iterations()
    );
    assert!(last <= 1.5 * first, "first {first} px, last {last} px");
    assert!(
        last <= 1.5 * last_alone,
        "sequence {last} px vs alone {last_alone} px"
    );
}

fn noisy_fiducials(
    a: &SyntheticActor,
    frame: usize,
    count: usize,
    sigma: f64,
    seed: u64,
) -> Keyframe {
    let mut rng = SplitMix64::new(seed);
    let mut gauss = move || {
        // Box-Muller from two uniforms.
        let u1 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let u2 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * (u1.max(1e-300)).ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    };
    let vis: Vec<_> = a
        .fiducials(frame)
        .into_iter()
        .filter(|f| f.visible)
        .collect();
    let stride = (vis.len() / count).max(1);
    let points = vis
        .iter()
        .step_by(stride)
        .take(count)
        .map(|f| FiducialPoint {
            camera: a.rig.cameras[f.camera.0].name.clone(),
            vertex: f.vertex,
            uv: [f.uv.x + sigma * gauss(), f.uv.y + sigma * gauss()],
        })
        .collect();
    Keyframe { frame, points }
}

#[test]
fn keyframe_from_8_noisy_fiducials_is_within_a_degree() {
    // Fiducials are clicked on full-resolution footage: 1 px at 1280×720 (no rendering needed).
    let a =
        SyntheticActor::new(SyntheticConfig::small().with_image_size(1280, 720)).expect("actor");
    let tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    for (frame, seed) in [(0, 1), (17, 2), (33, 3)] {
        let kf = noisy_fiducials(&a, frame, 8, 1.0, seed);
        assert_eq!(kf.points.len(), 8);
        let fit = tracker.fit_fiducials(&kf, None).expect("fit");
        let angle = fit.pose.angle_to(&a.pose(frame)).to_degrees();
        eprintln!(
            "frame {frame}: rotation error {angle:.3}°, rms {:.3} px",
            fit.rms_px
        );
        assert!(angle < 1.0, "rotation error {angle}°");
        assert!(fit.rms_px < 2.0);
    }
    // Exact fiducials give the exact pose.
    let kf = noisy_fiducials(&a, 5, 12, 0.0, 0);
    let fit = tracker.fit_fiducials(&kf, None).expect("fit");
    assert!(fit.rms_px < 1e-3, "rms {}", fit.rms_px);
    assert!(fit.pose.angle_to(&a.pose(5)) < 1e-4);
}

#[test]
fn init_from_fiducials_installs_a_usable_keyframe() {
    let a = actor(0.0);
    let mut tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    let kf = noisy_fiducials(&a, 0, 16, 0.0, 0);
    let frames = a.render(0);
    let fit = tracker.init_from_fiducials(&kf, &frames).expect("init");
    assert_eq!(tracker.keyframe_pose(), Some(&fit.pose));
    let rep = tracker.track(&a.render(1), &fit.pose).expect("track");
    let e = vertex_reprojection_error(
        &a.mesh,
        &a.rig,
        &a.pose(1),
        rep.pose.as_ref().expect("tracked"),
    );
    assert!(e.mean_px < 0.3, "{} px", e.mean_px);
}

#[test]
fn serial_and_parallel_tracking_agree_bit_for_bit() {
    let a = actor(0.0);
    let frames0 = a.render(0);
    let frames = a.render(4);
    let run = |par: facecore::Par| {
        let cfg = TrackerConfig {
            par,
            ..TrackerConfig::default()
        };
        let mut t = Tracker::new(&a.mesh, &a.rig, cfg).expect("tracker");
        t.set_keyframe(&frames0, &a.pose(0)).expect("keyframe");
        t.track(&frames, &a.pose(0)).expect("track")
    };
    let (s, p) = (run(facecore::Par::Seq), run(facecore::Par::Rayon));
    assert_eq!(s.iterations, p.iterations);
    let (ps, pp) = (s.estimate, p.estimate);
    for (x, y) in ps
        .rotation
        .iter()
        .chain(ps.translation.iter())
        .chain(&ps.blend)
        .zip(
            pp.rotation
                .iter()
                .chain(pp.translation.iter())
                .chain(&pp.blend),
        )
    {
        assert_eq!(x.to_bits(), y.to_bits());
    }
}

/// At 640×360 the finest level is sampled every 2nd pixel (the default
/// `max_samples_per_view`): as accurate as using every pixel.
#[test]
fn a_sampled_finest_level_is_as_accurate_as_every_pixel() {
    let a = SyntheticActor::new(SyntheticConfig::small().with_image_size(640, 360)).expect("actor");
    let (key, frames) = (a.render(0), a.render(6));
    let truth = a.pose(6);
    let run = |budget: usize| {
        let cfg = TrackerConfig {
            max_samples_per_view: budget,
            ..TrackerConfig::default()
        };
        let mut t = Tracker::new(&a.mesh, &a.rig, cfg).expect("tracker");
        t.set_keyframe(&key, &a.pose(0)).expect("keyframe");
        let rep = t.track(&frames, &a.pose(5)).expect("track");
        let p = rep.pose.expect("tracked");
        (
            vertex_reprojection_error(&a.mesh, &a.rig, &truth, &p).mean_px,
            (p.blend[0] - truth.blend[0]).abs(),
            rep.pixels,
        )
    };
    let (sampled, jaw_s, px_s) = run(TrackerConfig::default().max_samples_per_view);
    let (every, jaw_e, px_e) = run(640 * 360);
    eprintln!(
        "640×360: sampled {sampled:.4} px (jaw {jaw_s:.4}, {px_s} px), every pixel {every:.4} px (jaw {jaw_e:.4}, {px_e} px)"
    );
    assert!(px_s * 3 < px_e, "{px_s} vs {px_e} pixels");
    assert!(sampled < 0.2, "{sampled} px");
    assert!(jaw_s < 0.02, "jaw {jaw_s}");
    assert!(
        sampled < 1.5 * every + 0.02,
        "sampled {sampled} px, every pixel {every} px"
    );
}

#[test]
fn bad_input_gets_typed_errors() {
    let a = actor(0.0);
    let mut tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    let frames = a.render(0);
    let pose = a.pose(0);
    assert!(matches!(
        tracker.track(&frames, &pose),
        Err(TrackError::NoKeyframe)
    ));
    assert!(matches!(
        tracker.set_keyframe(&frames[..3], &pose),
        Err(TrackError::CameraCount {
            expected: 4,
            found: 3,
            ..
        })
    ));
    let mut wrong = frames.clone();
    wrong[2] = Image::zeros((100, 50, 3));
    assert!(matches!(
        tracker.set_keyframe(&wrong, &pose),
        Err(TrackError::Shape(ShapeMismatch { what, expected, found }))
            if what.contains(&a.rig.cameras[2].name)
                && expected == (a.rig.cameras[2].width, a.rig.cameras[2].height, 3)
                && found == (50, 100, 3)
    ));
    let mut nan = pose.clone();
    nan.translation.x = f64::NAN;
    assert!(matches!(
        tracker.set_keyframe(&frames, &nan),
        Err(TrackError::InvalidPose { .. })
    ));
    tracker.set_keyframe(&frames, &pose).expect("keyframe");
    assert!(matches!(
        tracker.track(&frames, &nan),
        Err(TrackError::InvalidPose { .. })
    ));
    let mut no_jaw = pose.clone();
    no_jaw.blend.clear();
    assert!(matches!(
        tracker.track(&frames, &no_jaw),
        Err(TrackError::InvalidPose { .. })
    ));
    // Fiducials.
    let mut kf = noisy_fiducials(&a, 0, 8, 0.0, 0);
    kf.points[3].vertex = a.mesh.num_vertices() + 5;
    match tracker.fit_fiducials(&kf, None) {
        Err(TrackError::UnknownVertex {
            index: 3, vertex, ..
        }) => assert_eq!(vertex, a.mesh.num_vertices() + 5),
        other => panic!("expected UnknownVertex, got {other:?}"),
    }
    let few = Keyframe {
        frame: 0,
        points: noisy_fiducials(&a, 0, 8, 0.0, 0).points[..3].to_vec(),
    };
    assert!(matches!(
        tracker.fit_fiducials(&few, None),
        Err(TrackError::TooFewFiducials {
            found: 3,
            unknowns: 7
        })
    ));
    let mut cam = noisy_fiducials(&a, 0, 8, 0.0, 0);
    cam.points[0].camera = "nope".into();
    assert!(matches!(
        tracker.fit_fiducials(&cam, None),
        Err(TrackError::UnknownCamera { index: 0, .. })
    ));
    let mut inf = noisy_fiducials(&a, 0, 8, 0.0, 0);
    inf.points[1].uv[0] = f64::INFINITY;
    assert!(matches!(
        tracker.fit_fiducials(&inf, None),
        Err(TrackError::InvalidFiducial { index: 1, .. })
    ));
    assert!(matches!(
        Tracker::new(
            &a.mesh,
            &a.rig,
            TrackerConfig {
                max_iterations: 0,
                ..TrackerConfig::default()
            }
        ),
        Err(TrackError::InvalidConfig {
            name: "max_iterations",
            ..
        })
    ));
}

#[test]
fn a_head_out_of_every_view_is_reported_lost() {
    let a = actor(0.0);
    let mut tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    tracker
        .set_keyframe(&a.render(0), &a.pose(0))
        .expect("keyframe");
    // Seed 5 m to the side: nothing of the head is in any view.
    let mut away = a.pose(0);
    away.translation += Vector3::new(5.0, 0.0, 0.0);
    let rep = tracker.track(&a.render(1), &away).expect("track");
    assert!(rep.pose.is_none());
    assert!(
        matches!(rep.verdict, Verdict::Lost(LostReason::OutOfView { .. })),
        "{:?}",
        rep.verdict
    );
    // Behind the cameras.
    let mut behind = a.pose(0);
    behind.translation += Vector3::new(0.0, 0.0, 3.0);
    let rep = tracker.track(&a.render(1), &behind).expect("track");
    assert!(!rep.is_tracked());
    // Frames of another scene (a blank image) do not match the keyframe: lost, not a wrong pose.
    let blank: Vec<Image> = a.render(1).iter().map(|i| Image::zeros(i.dim())).collect();
    let rep = tracker.track(&blank, &a.pose(0)).expect("track");
    assert!(!rep.is_tracked(), "{:?}", rep.verdict);
}

#[test]
fn tracking_the_keyframe_itself_returns_its_pose() {
    let a = actor(0.0);
    let mut tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    let frames = a.render(0);
    let truth = a.pose(0);
    tracker.set_keyframe(&frames, &truth).expect("keyframe");
    // From a seed 1.5° and 4 mm off.
    let mut seed = truth.clone();
    seed.apply_increment(
        &Vector3::new(0.0, 0.026, 0.0),
        &Vector3::new(0.004, 0.0, 0.0),
        &[0.0],
        &truth.transform(&a.mesh.centre()),
    );
    let rep = tracker.track(&frames, &seed).expect("track");
    let p = rep.pose.expect("tracked");
    let e = vertex_reprojection_error(&a.mesh, &a.rig, &truth, &p);
    assert!(e.mean_px < 0.05, "{} px", e.mean_px);
    assert_relative_eq!(p.blend[0], truth.blend[0], epsilon = 0.01);
    assert!(vertex_reprojection_error(&a.mesh, &a.rig, &truth, &truth).mean_px < 1e-12);
}

#[path = "track/capture.rs"]
mod capture;
#[path = "track/lens.rs"]
mod lens;
#[path = "track/units.rs"]
mod units;
/// The fiducial fit on hostile points: a few gross outliers are dropped and named, and point
/// sets that cannot fix a pose are refused with a typed error instead of returning garbage.
#[test]
fn keyframe_fit_drops_a_few_outliers_and_refuses_unreliable_points() {
    let a =
        SyntheticActor::new(SyntheticConfig::small().with_image_size(1280, 720)).expect("actor");
    let tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    let truth = a.pose(0);
    let exact = noisy_fiducials(&a, 0, 16, 0.5, 4);
    assert_eq!(exact.points.len(), 16);
    let angle = |fit: &facetrack::KeyframeFit| fit.pose.angle_to(&truth).to_degrees();

    // One point a million pixels off, one 200 px off, one 40 px off: all three dropped, named,
    // and the pose as good as without them.
    let mut bad = exact.clone();
    bad.points[2].uv[0] += 1e6;
    bad.points[7].uv[1] -= 200.0;
    bad.points[11].uv[0] += 40.0;
    let fit = tracker.fit_fiducials(&bad, None).expect("robust fit");
    let mut dropped: Vec<usize> = fit.dropped.iter().map(|d| d.0).collect();
    dropped.sort_unstable();
    assert_eq!(dropped, vec![2, 7, 11], "{:?}", fit.dropped);
    assert!(fit.rms_px < 2.0, "rms {}", fit.rms_px);
    assert!(angle(&fit) < 1.0, "rotation error {}°", angle(&fit));
    // Clean points drop nothing.
    assert!(
        tracker
            .fit_fiducials(&exact, None)
            .expect("fit")
            .dropped
            .is_empty()
    );

    let unreliable = |kf: &Keyframe, what: &str| match tracker.fit_fiducials(kf, None) {
        Err(TrackError::UnreliableFiducials { .. }) => {}
        other => panic!("{what}: expected UnreliableFiducials, got {other:?}"),
    };
    // Swapped u/v everywhere: no pose explains them.
    let mut swapped = exact.clone();
    for p in &mut swapped.points {
        p.uv = [p.uv[1], p.uv[0]];
    }
    unreliable(&swapped, "swapped u/v");
    // Too many outliers to drop (half the points shifted far).
    let mut half = exact.clone();
    for p in half.points.iter_mut().step_by(2) {
        p.uv[0] += 150.0;
    }
    unreliable(&half, "half the points off");
    // The same point repeated (the "60 copies" case).
    let mut copies = exact.clone();
    copies.points = vec![exact.points[0].clone(); 60];
    unreliable(&copies, "one point repeated");
    // Two distinct vertices only: collinear, whatever the cameras.
    let (v0, v1) = (exact.points[0].vertex, exact.points[5].vertex);
    let mut line = exact.clone();
    line.points = a
        .rig
        .cameras
        .iter()
        .flat_map(|c| {
            [v0, v1].map(|v| FiducialPoint {
                camera: c.name.clone(),
                vertex: v,
                uv: [640.0 + v as f64 % 7.0, 360.0 + v as f64 % 5.0],
            })
        })
        .collect();
    unreliable(&line, "two vertices");
    // Every point of a camera on one pixel.
    let mut spot = exact.clone();
    for p in &mut spot.points {
        p.uv = [600.0, 300.0];
    }
    unreliable(&spot, "one pixel");
}
#[path = "track/proxy.rs"]
mod proxy;
