//! Diagnostic: is the late-sequence error accumulated drift or the per-frame bias of frames that
//! differ from the keyframe? Tracks a clip in sequence and, independently, every frame seeded
//! with the previous frame's true pose (no history, hence no drift), and prints both per clip.
//!
//! `cargo run --release -p tools --example drift_probe -- [W H FRAMES]`

use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facetrack::{SequenceOptions, Tracker, TrackerConfig, vertex_reprojection_error};

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (w, h, n) = match args.as_slice() {
        [w, h, n, ..] => (*w, *h, *n),
        _ => (320, 180, 300),
    };
    let cfg = if w >= 640 {
        SyntheticConfig::default()
    } else {
        SyntheticConfig::small()
    }
    .with_image_size(w, h)
    .with_total_frames(n);
    let actor = SyntheticActor::new(cfg).expect("actor");
    let mut config = TrackerConfig::default();
    if let Ok(c) = std::env::var("TUKEY") {
        config.loss = facetrack::RobustLoss::Tukey {
            c: c.parse().expect("TUKEY=c"),
        };
    }
    if std::env::var_os("COARSE_HUBER").is_some() {
        config.coarse_loss = facetrack::RobustLoss::Huber { k: 1.345 };
    }
    let mut t = Tracker::new(&actor.mesh, &actor.rig, config).expect("tracker");
    let kf = actor.pose(0);
    t.set_keyframe(&actor.render(0), &kf).expect("keyframe");
    let n = actor.num_frames();
    // A second tracker on the same keyframe tracks every frame alone, seeded with the previous
    // frame's true pose: its error is the frame's own bias, with nothing carried over.
    let mut alone = t.clone();
    let indep = std::cell::RefCell::new(Vec::new());
    let seq = t
        .track_sequence(
            1..n,
            &kf,
            |f| {
                let images = actor.render(f);
                let rep = alone.track(&images, &actor.pose(f - 1))?;
                let e = rep.pose.as_ref().map_or(f64::NAN, |p| {
                    vertex_reprojection_error(&actor.mesh, &actor.rig, &actor.pose(f), p).mean_px
                });
                indep.borrow_mut().push(e);
                Ok(images)
            },
            &SequenceOptions::default(),
            |_, _, _| {},
        )
        .expect("sequence");
    let indep = indep.into_inner();
    let mut rows = Vec::new();
    for (tf, &e_ind) in seq.frames.iter().zip(&indep) {
        let f = tf.frame;
        let truth = actor.pose(f);
        let e_seq = tf.report.pose.as_ref().map_or(f64::NAN, |p| {
            vertex_reprojection_error(&actor.mesh, &actor.rig, &truth, p).mean_px
        });
        let gt = actor.ground_truth(f);
        rows.push((
            f,
            gt.clip,
            e_seq,
            e_ind,
            tf.report.iterations,
            tf.report.inlier_fraction,
            gt.lighting[0],
        ));
    }
    let mut clip = usize::MAX;
    let mut acc = (0.0, 0.0, 0usize);
    let flush = |clip: usize, acc: (f64, f64, usize)| {
        if acc.2 > 0 {
            println!(
                "clip {clip}: {} frames, sequence {:.4} px, independent {:.4} px",
                acc.2,
                acc.0 / acc.2 as f64,
                acc.1 / acc.2 as f64
            );
        }
    };
    for r in &rows {
        if r.1 != clip {
            flush(clip, acc);
            clip = r.1;
            acc = (0.0, 0.0, 0);
        }
        acc.0 += r.2;
        acc.1 += r.3;
        acc.2 += 1;
        if std::env::var_os("VERBOSE").is_some() {
            println!("{r:?}");
        }
    }
    flush(clip, acc);
    let wnd = 30.min(rows.len() / 2);
    let m = |s: &[(usize, usize, f64, f64, usize, f64, f32)], k: usize| {
        s.iter()
            .map(|r| if k == 0 { r.2 } else { r.3 })
            .sum::<f64>()
            / s.len() as f64
    };
    let (a, b) = (&rows[..wnd], &rows[rows.len() - wnd..]);
    println!(
        "first {wnd}: seq {:.4} ind {:.4}; last {wnd}: seq {:.4} ind {:.4}; ratio seq {:.3} ind {:.3}",
        m(a, 0),
        m(a, 1),
        m(b, 0),
        m(b, 1),
        m(b, 0) / m(a, 0),
        m(b, 1) / m(a, 1)
    );
}
