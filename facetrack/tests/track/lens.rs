//! Frames as captured through a lens: the synthetic actor renders its views through OpenCV's
//! distortion model and the rig carries the coefficients. Tracking through the lens-aware
//! projection must be as accurate as on the same capture without a lens, and the keyframe's
//! fiducial fit must see the lens (exact fiducials fit exactly only through it).

use facecore::synthetic::rig::WIDE_LENS;
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{Distortion, Rig};

use facetrack::{Tracker, TrackerConfig};

use super::{mean, noisy_fiducials, track_clip_with_rig};

/// Small views from close up (a wide field of view, so the lens matters at the face).
fn config(distortion: Distortion) -> SyntheticConfig {
    SyntheticConfig {
        camera_distance: 0.5,
        distortion,
        ..SyntheticConfig::small()
    }
}

fn pinhole(rig: &Rig) -> Rig {
    let mut r = rig.clone();
    for c in &mut r.cameras {
        c.distortion = Distortion::NONE;
    }
    r
}

#[test]
fn tracking_through_a_lens_is_as_accurate_as_without_one() {
    let frames = 12;
    let plain = SyntheticActor::new(config(Distortion::NONE)).expect("actor");
    let lens = SyntheticActor::new(config(WIDE_LENS)).expect("actor");
    let (e0, _, lost0) = track_clip_with_rig(&plain, &plain.rig, frames);
    let (e1, _, lost1) = track_clip_with_rig(&lens, &lens.rig, frames);
    assert!(
        lost0.is_empty() && lost1.is_empty(),
        "lost {lost0:?} {lost1:?}"
    );
    let (m0, m1) = (mean(e0.iter().map(|e| e.0)), mean(e1.iter().map(|e| e.0)));
    eprintln!("mean vertex error: no lens {m0:.4} px, through the lens {m1:.4} px");
    assert!(m1 <= 1.2 * m0, "with the lens {m1} px against {m0} px");
}

/// The keyframe fit projects through the lens: the true fiducials of a distorted capture fit
/// exactly with the lens-aware rig and leave residuals of a tenth of a pixel and more (the pose
/// absorbs much of a radial lens) with the same rig as
/// pinholes (the lens is not a no-op on these views).
#[test]
fn exact_fiducials_of_a_distorted_capture_fit_exactly_through_the_lens() {
    let a = SyntheticActor::new(config(WIDE_LENS)).expect("actor");
    let kf = noisy_fiducials(&a, 3, 16, 0.0, 0);
    let fit = |rig: &Rig| {
        Tracker::new(&a.mesh, rig, TrackerConfig::default())
            .expect("tracker")
            .fit_fiducials(&kf, None)
            .expect("fit")
    };
    let (with, without) = (fit(&a.rig), fit(&pinhole(&a.rig)));
    eprintln!(
        "fiducial rms: through the lens {:.2e} px, lens ignored {:.3} px",
        with.rms_px, without.rms_px
    );
    assert!(with.rms_px < 1e-3, "rms {} px", with.rms_px);
    assert!(with.pose.angle_to(&a.pose(3)) < 1e-4);
    assert!(
        without.rms_px > 0.1,
        "ignoring the lens: rms {} px",
        without.rms_px
    );
}
