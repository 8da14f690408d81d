//! Diagnostic: time of one 4-view frame and of one evaluation per level, serial, on the bench's
//! frame (smile clip frame 100 seeded with frame 99's true pose).
//!
//! `cargo run --release -p facetrack --example speed_probe -- [W H REPS]`

use std::time::Instant;

use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facetrack::{Tracker, TrackerConfig, vertex_reprojection_error};

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (w, h, reps) = match args.as_slice() {
        [w, h, r, ..] => (*w, *h, *r),
        _ => (1280, 720, 5),
    };
    let parallel = std::env::var_os("PARALLEL").is_some();
    let actor =
        SyntheticActor::new(SyntheticConfig::default().with_image_size(w, h)).expect("actor");
    let key = actor.render(0);
    let frame = 100;
    let frames = actor.render(frame);
    let seed = actor.pose(frame - 1);
    let env = |k: &str, d: usize| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let base = TrackerConfig::default();
    let cfg = TrackerConfig {
        parallel,
        pyramid_levels: env("LEVELS", base.pyramid_levels),
        max_samples_per_view: env("BUDGET", base.max_samples_per_view),
        ..base
    };
    let mut cfg = cfg;
    if std::env::var_os("COARSE_HUBER").is_some() {
        cfg.coarse_loss = facetrack::RobustLoss::Huber { k: 1.345 };
    }
    let mut t = Tracker::new(&actor.mesh, &actor.rig, cfg).expect("tracker");
    t.set_keyframe(&key, &actor.pose(0)).expect("keyframe");
    let rep = t.track(&frames, &seed).expect("track");
    let e = vertex_reprojection_error(
        &actor.mesh,
        &actor.rig,
        &actor.pose(frame),
        rep.pose.as_ref().expect("tracked"),
    );
    println!(
        "{w}x{h}: {} iterations {:?}, {} px, error {:.4} px, verdict {:?}",
        rep.iterations,
        rep.levels
            .iter()
            .map(|l| (l.level, l.iterations, l.rejected, l.pixels))
            .collect::<Vec<_>>(),
        rep.pixels,
        e.mean_px,
        rep.verdict
    );
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let s = Instant::now();
        t.load_frames(&frames).expect("load");
        best = best.min(s.elapsed().as_secs_f64());
    }
    println!("load_frames: {:.1} ms", best * 1e3);
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let s = Instant::now();
        let _ = t.track(&frames, &seed).expect("track");
        best = best.min(s.elapsed().as_secs_f64());
    }
    println!(
        "track: best of {reps} {:.1} ms (parallel {parallel})",
        best * 1e3
    );
    for level in 0..t.levels() {
        let mut best = f64::INFINITY;
        for _ in 0..reps {
            let s = Instant::now();
            let _ = t.evaluate(&seed, level).expect("evaluate");
            best = best.min(s.elapsed().as_secs_f64());
        }
        println!("evaluate level {level}: {:.2} ms", best * 1e3);
    }
}
