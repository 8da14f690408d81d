//! Whole-capture tracking: keyframes, directions, lost-frame policies, callback errors.

use facecore::synthetic::noise::SplitMix64;
use facecore::synthetic::{Expression, ScriptClip, SyntheticActor, SyntheticConfig};
use facecore::{BoxError, Image};
use facetrack::{
    CaptureOptions, CaptureReport, KeyframeInit, LostFramePolicy, LostReason, PoseSource,
    TrackError, Tracker, TrackerConfig, TrackingScore, Verdict,
};

fn actor(frames_per_clip: usize) -> SyntheticActor {
    SyntheticActor::new(SyntheticConfig::small().with_frames_per_clip(frames_per_clip))
        .expect("synthetic actor")
}

/// A frame that is not of this capture: every camera's image uniform noise.
fn unusable(actor: &SyntheticActor, frame: usize) -> Vec<Image> {
    let mut rng = SplitMix64::new(frame as u64 + 1);
    actor
        .rig
        .cameras
        .iter()
        .map(|c| Image::from_shape_fn((c.height, c.width, 3), |_| rng.next_f64() as f32))
        .collect()
}

/// Every frame's pose of `capture` scored against the actor's true poses.
fn score_against_truth(a: &SyntheticActor, capture: &CaptureReport) -> TrackingScore {
    TrackingScore::new(
        &a.mesh,
        &a.rig,
        capture
            .frames
            .iter()
            .map(|f| (f.frame, &f.pose, a.pose(f.frame))),
    )
}

/// Tracks the first `n` frames of `a` from `keyframes` (fitted to the actor's fiducials),
/// replacing the frames in `blank_frames` by unusable ones.
fn track(
    a: &SyntheticActor,
    n: usize,
    keyframes: &[usize],
    blank_frames: &[usize],
    policy: LostFramePolicy,
) -> facetrack::Result<CaptureReport> {
    let mut tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default())?;
    let options = CaptureOptions {
        lost_policy: policy,
        ..CaptureOptions::default()
    };
    tracker.track_capture(
        n,
        keyframes.iter().map(|&f| a.keyframe(f)),
        |f| {
            Ok(if blank_frames.contains(&f) {
                unusable(a, f)
            } else {
                a.render(f)
            })
        },
        &options,
        |_| {},
    )
}

/// Two keyframes: every frame is tracked from the nearer one (the middle frame from the earlier),
/// both directions around each; the progress callback sees every frame once; the poses match
/// the ground truth to a fraction of a pixel.
#[test]
fn a_capture_is_tracked_from_the_nearer_of_two_keyframes() {
    let a = actor(4);
    let n = 16;
    let mut tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    let mut seen = Vec::new();
    let capture = tracker
        .track_capture(
            n,
            [a.keyframe(11), a.keyframe(3)],
            |f| Ok(a.render(f)),
            &CaptureOptions::default(),
            |p| seen.push((p.done, p.total, p.frame)),
        )
        .expect("capture");
    assert_eq!(capture.frames.len(), n);
    assert!(capture.lost().is_empty(), "lost {:?}", capture.lost());
    assert_eq!(
        capture
            .keyframes
            .iter()
            .map(|k| k.frame)
            .collect::<Vec<_>>(),
        [3, 11]
    );
    for f in &capture.frames {
        // Frames 0..=7 are nearer to 3 (7 is the middle, given to the earlier keyframe).
        let want = if f.frame <= 7 { 3 } else { 11 };
        assert_eq!(f.reference, want, "frame {}", f.frame);
        let keyframe = f.frame == 3 || f.frame == 11;
        assert_eq!(f.source == PoseSource::Keyframe, keyframe);
        assert_eq!(f.report.verdict == Verdict::Keyframe, keyframe);
    }
    let dones: Vec<usize> = seen.iter().map(|s| s.0).collect();
    assert_eq!(dones, (1..=n).collect::<Vec<_>>());
    let mut frames: Vec<usize> = seen.iter().map(|s| s.2).collect();
    frames.sort_unstable();
    assert_eq!(frames, (0..n).collect::<Vec<_>>());
    assert!(seen.iter().all(|s| s.1 == n));
    let score = score_against_truth(&a, &capture);
    assert_eq!(score.frames, n);
    assert!(score.mean_px < 0.2, "mean {} px", score.mean_px);
    assert!(
        score.weight_max_abs_err[0] < 0.02,
        "jaw {:?}",
        score.weight_max_abs_err
    );
}

/// Two unusable frames in the middle of a run are lost; the policy decides their poses and the
/// report says so. Interpolated poses lie between the good neighbours; the frame after the gap
/// is tracked again.
#[test]
fn lost_frames_are_interpolated_held_or_refused() {
    let a = actor(4);
    let (n, gap) = (9, [4, 5]);
    let capture = track(&a, n, &[0], &gap, LostFramePolicy::Interpolate).expect("capture");
    assert_eq!(capture.lost(), gap);
    for &f in &gap {
        let fr = &capture.frames[f];
        assert!(
            matches!(fr.report.verdict, Verdict::Lost(_)),
            "{:?}",
            fr.report.verdict
        );
        assert_eq!(fr.report.pose, None);
        assert_eq!(
            fr.source,
            PoseSource::Interpolated {
                before: 3,
                after: 6
            }
        );
        // The head moves smoothly, so the interpolation is close to the truth.
        let e = facetrack::vertex_reprojection_error(&a.mesh, &a.rig, &a.pose(f), &fr.pose);
        assert!(e.mean_px < 1.0, "frame {f}: {} px", e.mean_px);
        // And it never is the rejected estimate.
        assert_ne!(fr.pose, fr.report.estimate);
    }
    assert_eq!(capture.frames[6].source, PoseSource::Tracked);

    let held = track(&a, n, &[0], &gap, LostFramePolicy::HoldLast).expect("capture");
    for &f in &gap {
        assert_eq!(held.frames[f].source, PoseSource::Held { from: 3 });
        assert_eq!(held.frames[f].pose, held.frames[3].pose);
    }

    match track(&a, n, &[0], &gap, LostFramePolicy::Fail) {
        Err(TrackError::LostFrames { frames }) => assert_eq!(frames, gap),
        other => panic!("expected LostFrames, got {other:?}"),
    }
}

/// Every frame but the keyframe unusable: an error, not a capture of substitutes.
#[test]
fn a_capture_whose_every_frame_is_lost_fails() {
    let a = actor(4);
    match track(&a, 4, &[1], &[0, 2, 3], LostFramePolicy::Interpolate) {
        Err(TrackError::AllFramesLost { tracked, .. }) => assert_eq!(tracked, 3),
        other => panic!("expected AllFramesLost, got {other:?}"),
    }
}

/// A frame reader's own error comes back unchanged inside `TrackError::Callback`; `?` works in
/// the closure on any error type.
#[test]
fn a_reader_error_is_kept_as_the_callback_source() {
    let a = actor(4);
    let mut tracker = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    let read = |f: usize| -> Result<Vec<Image>, BoxError> {
        let n: usize = format!("x{f}").parse()?;
        Ok(a.render(n))
    };
    let err = tracker
        .track_capture(4, [a.keyframe(0)], read, &CaptureOptions::default(), |_| {})
        .expect_err("the reader fails");
    match err {
        TrackError::Callback { source } => {
            assert!(source.downcast_ref::<std::num::ParseIntError>().is_some());
        }
        other => panic!("expected Callback, got {other:?}"),
    }
}

/// Keyframes outside the capture, given twice, or none at all; anchors in the options.
#[test]
fn bad_keyframes_get_typed_errors() {
    let a = actor(4);
    let mut t = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    let opts = CaptureOptions::default();
    let read = |f: usize| Ok(a.render(f));
    assert!(matches!(
        t.track_capture(4, Vec::<KeyframeInit>::new(), read, &opts, |_| {}),
        Err(TrackError::NoKeyframe)
    ));
    assert!(matches!(
        t.track_capture(4, [a.keyframe(4)], read, &opts, |_| {}),
        Err(TrackError::InvalidKeyframe { frame: 4, .. })
    ));
    let known = KeyframeInit::Known {
        frame: 2,
        pose: a.pose(2),
    };
    assert!(matches!(
        t.track_capture(4, [known, a.keyframe(2).into()], read, &opts, |_| {}),
        Err(TrackError::InvalidKeyframe { frame: 2, .. })
    ));
    let mut anchored = CaptureOptions::default();
    anchored.sequence.anchors.push(a.keyframe(2));
    assert!(matches!(
        t.track_capture(4, [a.keyframe(0)], read, &anchored, |_| {}),
        Err(TrackError::InvalidConfig {
            name: "sequence.anchors",
            ..
        })
    ));
    let mut range = CaptureOptions::default();
    range.sequence.blend_range = (1.0, 0.0);
    assert!(matches!(
        t.track_capture(4, [a.keyframe(0)], read, &range, |_| {}),
        Err(TrackError::InvalidConfig {
            name: "blend_range",
            ..
        })
    ));
}

/// A jaw weight outside the valid range marks the frame lost with the reason: with the range
/// narrowed below the actor's open jaw, the frames with the jaw open are lost and the others are not.
#[test]
fn a_weight_out_of_range_is_lost() {
    let a = actor(3);
    // Clips of 3 frames: neutral, blink, smile, talk 9-11, surprise 12-14.
    let n = 15;
    let open: Vec<usize> = (0..n).filter(|&f| a.jaw_weight(f) > 0.05).collect();
    assert!(
        !open.is_empty(),
        "the script opens the jaw in its first {n} frames"
    );
    let mut t = Tracker::new(&a.mesh, &a.rig, TrackerConfig::default()).expect("tracker");
    let mut opts = CaptureOptions::default();
    opts.sequence.blend_range = (-0.1, 0.02);
    let capture = t
        .track_capture(
            n,
            [KeyframeInit::Known {
                frame: 0,
                pose: a.pose(0),
            }],
            |f| Ok(a.render(f)),
            &opts,
            |_| {},
        )
        .expect("capture");
    let lost = capture.lost();
    let closed: Vec<usize> = (0..n).filter(|&f| a.jaw_weight(f) < 0.01).collect();
    assert!(
        open.iter().all(|f| lost.contains(f)),
        "open {open:?}, lost {lost:?}"
    );
    assert!(
        closed.iter().all(|f| !lost.contains(f)),
        "closed {closed:?}, lost {lost:?}"
    );
    for &f in &open {
        assert!(matches!(
            capture.frames[f].report.verdict,
            Verdict::Lost(LostReason::WeightOutOfRange { index: 0, .. })
        ));
    }
}

/// Two blendshapes, the jaw and the brow raise (the synthetic actor's optional second shape):
/// a capture of every clip (the brows rise in talk and surprise) tracked from its fiducial
/// keyframe recovers both weights, each within 0.02 on average — at 320 × 180 a brow weight off
/// by 0.02 moves the brows by 0.14 mm, under a tenth of a pixel, the accuracy the pose itself is
/// tracked to — and each far below the error of not tracking it (answering 0 throughout). The
/// summary names every weight with its error.
#[test]
fn a_capture_with_jaw_and_brow_recovers_both_weights() {
    // At 30 fps the brows rise over 6 frames and fall over 6 (1.2 mm, 0.6 px a frame).
    let script = [
        (Expression::Neutral, 4),
        (Expression::Surprise, 24),
        (Expression::Talk, 15),
        (Expression::Neutral, 5),
    ];
    let a = SyntheticActor::new(
        SyntheticConfig {
            script: script
                .iter()
                .map(|&(expression, frames)| ScriptClip { expression, frames })
                .collect(),
            ..SyntheticConfig::small()
        }
        .with_brow_blendshape(true),
    )
    .expect("synthetic actor");
    let n = a.num_frames();
    let capture = track(&a, n, &[0], &[], LostFramePolicy::Fail).expect("no frame lost");
    let score = score_against_truth(&a, &capture);
    let summary = capture.summary(Some(&score));
    let names: Vec<&str> = summary.weights.iter().map(|w| w.name.as_str()).collect();
    assert_eq!(names, ["jaw", "brow"]);
    for (k, w) in summary.weights.iter().enumerate() {
        let untracked = (0..n).map(|f| a.pose(f).blend[k]).sum::<f64>() / n as f64;
        eprintln!(
            "{}: mean |err| {:.4} (max {:.4}); mean true weight {untracked:.3}",
            w.name, w.mean_abs_err, w.max_abs_err
        );
        assert!(untracked > 0.05, "{}: the capture hardly moves it", w.name);
        assert!(w.mean_abs_err < 0.02, "{}: {w:?}", w.name);
        assert!(w.mean_abs_err < 0.1 * untracked, "{}: {w:?}", w.name);
    }
    assert!(
        (summary.jaw_abs_err - summary.weights[0].mean_abs_err).abs() < 1e-12,
        "jaw_abs_err is the jaw's"
    );
    eprintln!(
        "pose: mean {:.4} px, worst frame {:.4} px",
        score.mean_px, score.worst_frame_px
    );
    assert!(score.mean_px < 0.2, "mean {} px", score.mean_px);
}
