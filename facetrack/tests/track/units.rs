//! World units are the user's: the same capture in metres, centimetres (×100) and millimetres'
//! thousandth (×0.001) tracks to the same pixel error with default options.

use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{Pose, Rig, TriMesh};
use facetrack::{CaptureOptions, Tracker, TrackerConfig, TrackingScore};

/// The capture's world geometry scaled by `s`: mesh positions, blendshape offsets, camera
/// centres. Images are unchanged by such a scaling (a pinhole sees only directions), so the
/// actor's renders serve every scale.
fn scaled(mesh: &TriMesh, rig: &Rig, s: f64) -> (TriMesh, Rig) {
    let mut m = mesh.clone();
    for p in &mut m.positions {
        p.coords *= s;
    }
    for b in &mut m.blendshapes {
        for o in &mut b.offsets {
            *o *= s;
        }
    }
    let mut r = rig.clone();
    for c in &mut r.cameras {
        c.centre *= s;
    }
    (m, r)
}

fn scaled_pose(p: &Pose, s: f64) -> Pose {
    let mut q = p.clone();
    q.translation *= s;
    q
}

/// The tracking error in pixels (mean and worst frame) and the jaw error agree across scales
/// within 2 % + 0.002 px (the Gauss-Newton path differs only by rounding). The keyframe comes
/// from the fiducials, so the fit is checked too. The run covers the talk clip (jaw open).
#[test]
fn tracking_error_in_pixels_does_not_depend_on_the_world_unit() {
    let a = SyntheticActor::new(SyntheticConfig::small().with_frames_per_clip(3)).expect("actor");
    let n = 14;
    let mut figures = Vec::new();
    for s in [1.0, 100.0, 0.001] {
        let (mesh, rig) = scaled(&a.mesh, &a.rig, s);
        let mut tracker = Tracker::new(&mesh, &rig, TrackerConfig::default()).expect("tracker");
        let capture = tracker
            .track_capture(
                n,
                [a.keyframe(0)],
                |f| Ok(a.render(f)),
                &CaptureOptions::default(),
                |_| {},
            )
            .expect("capture");
        assert!(
            capture.lost().is_empty(),
            "scale {s}: lost {:?}",
            capture.lost()
        );
        let score = TrackingScore::new(
            &mesh,
            &rig,
            capture
                .frames
                .iter()
                .map(|f| (f.frame, &f.pose, scaled_pose(&a.pose(f.frame), s))),
        );
        eprintln!(
            "scale {s}: mean {:.5} px, worst frame {:.5} px, jaw {:.5}, {:.2} iterations",
            score.mean_px,
            score.worst_frame_px,
            score.weight_mean_abs_err[0],
            capture.mean_iterations()
        );
        figures.push((s, score));
    }
    let base = &figures[0].1;
    assert!(base.mean_px < 0.2, "mean {} px", base.mean_px);
    let close = |a: f64, b: f64| (a - b).abs() <= 0.02 * b.abs() + 0.002;
    for (s, f) in &figures[1..] {
        assert!(
            close(f.mean_px, base.mean_px),
            "scale {s}: {} vs {} px",
            f.mean_px,
            base.mean_px
        );
        assert!(
            close(f.worst_frame_px, base.worst_frame_px),
            "scale {s}: worst {} vs {} px",
            f.worst_frame_px,
            base.worst_frame_px
        );
        assert!(
            close(f.weight_mean_abs_err[0], base.weight_mean_abs_err[0]),
            "scale {s}: jaw {} vs {}",
            f.weight_mean_abs_err[0],
            base.weight_mean_abs_err[0]
        );
    }
}
