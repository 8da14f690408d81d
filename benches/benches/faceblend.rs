//! faceblend: registration (eq. 21) at 1024² and the warp + anisotropic dissolve of one output
//! frame, one `BenchmarkId` per texture size; throughput in texels.
//!
//! Targets on the 2-core machine at 1024²: registration < 200 ms, warp + dissolve of one frame
//! < 5 ms. Peers in the same sitting (`shared/peers/`): `flow.py 1024` (OpenCV DIS medium:
//! about 60 ms, end-point error 0.187 px on a ≤ 5 px smooth warp) and `dissolve.py 1024` (NumPy
//! anisotropic dissolve: about 5.3 ms a frame). The test pair is the same kind as flow.py's:
//! a smooth sum-of-sines field of at most 5 px (here on a procedural texture); the bench prints
//! its end-point error and residuals once per size before timing.
//!
//! The history of these figures, and what was tried and dropped, is in `docs/performance.md`
//! ("faceblend kernels: what was tried").

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use faceblend::test_pair::{Displacement, affine_bump_pair, mean_endpoint_error, warped_pair};
use faceblend::{
    DissolveConfig, PlayerConfig, RegistrationConfig, SchedulePlayer, SpeedMap, TransitionBlender,
    TransitionConfig, WarpRamp, chain_schedule, dissolve_into, register, window_steps,
};
use facecore::Par;

const SIZES: [usize; 2] = [512, 1024];

fn registration(c: &mut Criterion) {
    let mut group = c.benchmark_group("faceblend_registration");
    group.sample_size(10);
    let cfg = RegistrationConfig::default();
    for n in SIZES {
        let pair = warped_pair(n, 5.0, 3, 1);
        let truth = pair.field.dense(n, n);
        match register(&pair.last, &pair.first, &pair.mask, &cfg) {
            Ok(reg) => {
                let epe = mean_endpoint_error(&reg.field(cfg.par), &truth, &pair.mask);
                let r = &reg.report;
                eprintln!(
                    "registration {n}²: EPE {epe:.4} px, rms {:.4} -> {:.4}, {} GN iterations, per level (level, GN, CG): {:?}",
                    r.rms_before,
                    r.rms_after,
                    r.iterations,
                    r.levels
                        .iter()
                        .map(|l| (l.level, l.iterations, l.cg_iterations))
                        .collect::<Vec<_>>()
                );
            }
            Err(e) => eprintln!("registration {n}² failed: {e}"),
        }
        group.throughput(Throughput::Elements((n * n) as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &pair, |b, pair| {
            b.iter(|| register(&pair.last, &pair.first, &pair.mask, &cfg));
        });
    }
    group.finish();
}

/// Registration of a pair that differs by a global similarity (1 % scale, 0.5°) plus local
/// bumps of 3 texels at 1024², with the global affine fit and without it (the plain eq. 21
/// regulariser): the fit's cost and its end-point error.
fn registration_affine(c: &mut Criterion) {
    let mut group = c.benchmark_group("faceblend_registration_affine");
    group.sample_size(10);
    let n = 1024;
    let pair = affine_bump_pair(n, 0.01, 0.5f64.to_radians(), 3.0, 3, 1);
    let truth = pair.field.dense(n, n);
    group.throughput(Throughput::Elements((n * n) as u64));
    for (name, global_affine) in [("affine_fit", true), ("mesh_only", false)] {
        let cfg = RegistrationConfig {
            global_affine,
            ..RegistrationConfig::default()
        };
        match register(&pair.last, &pair.first, &pair.mask, &cfg) {
            Ok(reg) => eprintln!(
                "registration {name} {n}²: EPE {:.4} px, {} GN iterations ({} affine)",
                mean_endpoint_error(&reg.field(cfg.par), &truth, &pair.mask),
                reg.report.iterations,
                reg.report.affine_iterations
            ),
            Err(e) => eprintln!("registration {name} {n}² failed: {e}"),
        }
        group.bench_with_input(BenchmarkId::new(name, n), &pair, |b, pair| {
            b.iter(|| register(&pair.last, &pair.first, &pair.mask, &cfg));
        });
    }
    group.finish();
}

fn blend_frame(c: &mut Criterion) {
    let mut group = c.benchmark_group("faceblend_warp_dissolve_frame");
    for n in SIZES {
        let pair = warped_pair(n, 5.0, 3, 1);
        let fast = faceblend::test_pair::blob_mask(n, n, 0.2);
        let Ok(speed) = SpeedMap::from_mask(&fast, 15.0, Par::Rayon) else {
            continue;
        };
        let cfg = TransitionConfig::default();
        let Ok(blender) = TransitionBlender::new(&pair.last, &pair.first, &pair.mask, &speed, &cfg)
        else {
            continue;
        };
        let steps = window_steps(0, 1, 0, 60, WarpRamp::Linear);
        let mut out = ndarray::Array3::zeros(pair.last.dim());
        group.throughput(Throughput::Elements((n * n) as u64));
        // The middle of the window: both frames are sampled at most texels.
        group.bench_with_input(BenchmarkId::new("mid_window", n), &steps[30], |b, step| {
            b.iter(|| blender.blend_into(&pair.last, &pair.first, step, &mut out));
        });
        // All 60 frames of a window, per frame (as dissolve.py reports it).
        group.bench_with_input(
            BenchmarkId::new("window_60_frames", n),
            &steps,
            |b, steps| {
                b.iter(|| {
                    for s in steps {
                        let _ = blender.blend_into(&pair.last, &pair.first, s, &mut out);
                    }
                });
            },
        );
        // The dissolve alone (no warp), the job NumPy does in dissolve.py.
        let dcfg = DissolveConfig::default();
        group.bench_with_input(
            BenchmarkId::new("dissolve_only", n),
            &steps[30],
            |b, step| {
                b.iter(|| {
                    dissolve_into(
                        &pair.last,
                        &pair.first,
                        &speed,
                        step.dissolve_progress,
                        60,
                        &dcfg,
                        &mut out,
                    )
                });
            },
        );
    }
    group.finish();
}

fn setup(c: &mut Criterion) {
    let mut group = c.benchmark_group("faceblend_setup");
    group.sample_size(10);
    for n in SIZES {
        let pair = warped_pair(n, 5.0, 3, 1);
        let fast = faceblend::test_pair::blob_mask(n, n, 0.2);
        group.throughput(Throughput::Elements((n * n) as u64));
        group.bench_with_input(
            BenchmarkId::new("speed_map_sigma15", n),
            &fast,
            |b, fast| {
                b.iter(|| SpeedMap::from_mask(fast, 15.0, Par::Rayon));
            },
        );
        let Ok(speed) = SpeedMap::from_mask(&fast, 15.0, Par::Rayon) else {
            continue;
        };
        let cfg = TransitionConfig::default();
        group.bench_with_input(BenchmarkId::new("transition_new", n), &pair, |b, pair| {
            b.iter(|| TransitionBlender::new(&pair.last, &pair.first, &pair.mask, &speed, &cfg));
        });
    }
    group.finish();
}

/// A clip of `frames` frames that are all `image`: each read is one copy of it, the cost of a
/// frame from a decoded in-memory clip (`Vec<Image>` clones too), without holding 1024²
/// frames by the dozen.
struct Repeat {
    image: facecore::Image,
    frames: usize,
}

impl facecore::FrameSource for Repeat {
    fn len(&self) -> usize {
        self.frames
    }
    fn frame(&self, i: usize) -> facecore::Result<facecore::Image> {
        if i < self.frames {
            Ok(self.image.clone())
        } else {
            Err(facecore::CoreError::Clip {
                message: format!("frame {i} of {}", self.frames),
            })
        }
    }
}

/// The schedule player at 1024² (targets: a frame inside a transition ≤ 8 ms, outside ≤ 1 ms,
/// a seek to a random frame inside a transition ≤ 10 ms once its registration exists). Three
/// clips of 90 frames chained by 60-frame windows, the automatic speed map.
fn schedule_player(c: &mut Criterion) {
    const CLIP: usize = 150;
    const WINDOW: usize = 60;
    let mut group = c.benchmark_group("schedule_player");
    group.sample_size(20);
    let n = 1024;
    let pair = warped_pair(n, 5.0, 3, 1);
    let labels: Vec<_> = ["a", "b", "c"]
        .iter()
        .filter_map(|l| facecore::Label::new(*l).ok().map(|l| (l, CLIP)))
        .collect();
    let schedule = chain_schedule(&labels, WINDOW, WarpRamp::Linear, 59.0).expect("schedule");
    let clips: Vec<Repeat> = (0..3)
        .map(|i| Repeat {
            image: if i % 2 == 0 {
                pair.last.clone()
            } else {
                pair.first.clone()
            },
            frames: CLIP,
        })
        .collect();
    let cfg = PlayerConfig {
        background: false,
        ..PlayerConfig::default()
    };
    let mut player =
        SchedulePlayer::new(schedule, clips, pair.mask.clone(), cfg).expect("a valid schedule");
    // Both registrations made before timing.
    player.blender(0).expect("registration 0");
    player.blender(1).expect("registration 1");
    let windows: Vec<(usize, usize)> = player
        .schedule()
        .transitions
        .iter()
        .map(|t| (t.start, t.len))
        .collect();
    let inside = windows[0].0 + WINDOW / 2;
    let outside = windows[0].0 / 2;
    let mut out = facecore::Image::zeros((n, n, 3));
    group.throughput(Throughput::Elements((n * n) as u64));
    group.bench_function(BenchmarkId::new("frame_inside_transition", n), |b| {
        b.iter(|| player.frame_into(inside, &mut out));
    });
    group.bench_function(BenchmarkId::new("frame_outside_transition", n), |b| {
        b.iter(|| player.frame_into(outside, &mut out));
    });
    group.bench_function(
        BenchmarkId::new("frame_shared_outside_transition", n),
        |b| {
            b.iter(|| player.frame_shared(outside).map(|f| f.len()));
        },
    );
    // Random frames of the two windows: clip frames are read again (two copies) and blended.
    let mut rng = faceblend::test_pair::SplitMix64::new(3);
    group.bench_function(BenchmarkId::new("seek_inside_transition", n), |b| {
        b.iter(|| {
            let (start, len) = windows[(rng.next_u64() % 2) as usize];
            let k = start + (rng.next_u64() % len as u64) as usize;
            player.frame_into(k, &mut out)
        });
    });
    group.finish();
}

criterion_group!(
    benches,
    registration,
    registration_affine,
    blend_frame,
    setup,
    schedule_player
);
criterion_main!(benches);
