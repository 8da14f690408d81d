//! facetrack: one multi-view frame (4 views) tracked against the keyframe, at 1280×720 and
//! 1920×1080, and one Gauss-Newton iteration per pyramid level. Target: < 66 ms per
//! 4-view 1280×720 frame on a 2-core machine (≥ 15 fps). Also the fiducial keyframe fit.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{FiducialPoint, Keyframe};
use facetrack::{Tracker, TrackerConfig};
use std::hint::black_box;

fn facetrack(c: &mut Criterion) {
    let mut group = c.benchmark_group("facetrack");
    group.sample_size(20);
    for &(w, h) in &[(1280usize, 720usize), (1920, 1080)] {
        let actor =
            SyntheticActor::new(SyntheticConfig::default().with_image_size(w, h)).expect("actor");
        let key = actor.render(0);
        // A frame of the smile clip (expression change and lighting change from the keyframe),
        // seeded with the previous frame's true pose, as in a sequence.
        let frame = 100;
        let frames = actor.render(frame);
        let seed = actor.pose(frame - 1);
        let mut tracker =
            Tracker::new(&actor.mesh, &actor.rig, TrackerConfig::default()).expect("tracker");
        tracker
            .set_keyframe(&key, &actor.pose(0))
            .expect("keyframe");
        let size = format!("{w}x{h}");
        group.throughput(Throughput::Elements(frames.len() as u64));
        let rep = tracker.track(&frames, &seed).expect("track");
        eprintln!(
            "{size}: {} iterations ({:?} per level), {} pixels, verdict {:?}",
            rep.iterations,
            rep.levels.iter().map(|l| l.iterations).collect::<Vec<_>>(),
            rep.pixels,
            rep.verdict
        );
        group.bench_with_input(
            BenchmarkId::new("track_frame_4_views", &size),
            &size,
            |b, _| {
                b.iter(|| {
                    tracker
                        .track(black_box(&frames), black_box(&seed))
                        .expect("track")
                });
            },
        );
        tracker.load_frames(&frames).expect("frames");
        for level in 0..tracker.levels() {
            group.bench_with_input(
                BenchmarkId::new(format!("gn_iteration_level{level}"), &size),
                &size,
                |b, _| {
                    b.iter(|| tracker.evaluate(black_box(&seed), level).expect("evaluate"));
                },
            );
        }
        if w == 1280 {
            group.bench_with_input(
                BenchmarkId::new("load_frames_4_views", &size),
                &size,
                |b, _| {
                    b.iter(|| tracker.load_frames(black_box(&frames)).expect("frames"));
                },
            );
            let points = actor
                .fiducials(0)
                .into_iter()
                .filter(|f| f.visible)
                .take(8)
                .map(|f| FiducialPoint {
                    camera: actor.rig.cameras[f.camera.0].name.clone(),
                    vertex: f.vertex,
                    uv: [f.uv.x, f.uv.y],
                })
                .collect();
            let kf = Keyframe { frame: 0, points };
            group.throughput(Throughput::Elements(8));
            group.bench_function(
                BenchmarkId::new("fiducial_fit_8_points_24_starts", &size),
                |b| {
                    b.iter(|| tracker.fit_fiducials(black_box(&kf), None).expect("fit"));
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, facetrack);
criterion_main!(benches);
