//! facegraph benchmarks: planning long requests over a 100-clip database, per-frame lookup,
//! automatic transition points over distance matrices up to 10k × 10k (target: under 1 s at
//! 10k), and the loop-point search of one clip at 10k frames.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use facegraph::facecore::{ClipSpan, Label};
use facegraph::planner::frame_label_clip;
use facegraph::{
    Amount, ClipDatabase, ClipDistances, ClipLoops, LoopConfig, Planner, PlannerConfig, Request,
    TransitionPointConfig, transition_points,
};

const LABELS: [&str; 10] = [
    "neutral", "idle", "smile", "talk", "blink", "surprise", "laugh", "frown", "angry", "sad",
];

/// 100 clips: 10 labels × 10 clips of 90..=360 frames.
fn database() -> ClipDatabase {
    let mut spans = Vec::new();
    let mut f = 0;
    for c in 0..10 {
        for l in LABELS {
            let len = 90 + (c * 37 + l.len() * 13) % 271;
            spans.push(ClipSpan::new(Label::new(l).expect("label"), f, f + len - 1).expect("span"));
            f += len;
        }
    }
    ClipDatabase::from_spans(spans, f).expect("database")
}

/// A request of at least `seconds` seconds at 59 fps, cycling through a pattern of amounts.
fn request(seconds: f64) -> Request {
    let pattern = [
        ("neutral", Amount::Seconds(2.0)),
        ("smile", Amount::Once),
        ("talk", Amount::Seconds(3.0)),
        ("blink", Amount::Repeat(2)),
        ("idle", Amount::Seconds(1.5)),
        ("laugh", Amount::Seconds(2.5)),
        ("surprise", Amount::Once),
        ("frown", Amount::Frames(100)),
        ("sad", Amount::Seconds(1.0)),
        ("angry", Amount::Once),
    ];
    let mut r = Request::new();
    let mut t = 0.0;
    let mut i = 0;
    while t < seconds {
        let (l, a) = pattern[i % pattern.len()];
        r = r.push(Label::new(l).expect("label"), a);
        t += match a {
            Amount::Seconds(s) => s,
            Amount::Frames(n) => n as f64 / 59.0,
            _ => 3.0,
        };
        i += 1;
    }
    r
}

fn bench_plan(c: &mut Criterion) {
    let db = database();
    let planner = Planner::new(&db, PlannerConfig::default());
    let mut g = c.benchmark_group("facegraph/plan");
    for minutes in [1u32, 10] {
        let req = request(f64::from(minutes) * 60.0);
        let frames = planner.plan(&req).expect("plan").len();
        g.throughput(Throughput::Elements(frames as u64));
        g.bench_with_input(BenchmarkId::new("minutes", minutes), &req, |b, req| {
            b.iter(|| planner.plan(black_box(req)).expect("plan"))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("facegraph/lookup");
    for minutes in [1u32, 10] {
        let schedule = planner
            .plan(&request(f64::from(minutes) * 60.0))
            .expect("plan");
        let n = schedule.len();
        // 1000 pseudo-random lookups: the time per lookup must not grow with the length.
        let idx: Vec<usize> = (0..1000u64)
            .map(|k| ((k.wrapping_mul(2_654_435_761)) % n as u64) as usize)
            .collect();
        g.throughput(Throughput::Elements(idx.len() as u64));
        g.bench_with_input(BenchmarkId::new("minutes", minutes), &idx, |b, idx| {
            b.iter(|| {
                let mut s = 0usize;
                for &k in idx {
                    let r = &schedule.frames[black_box(k)];
                    s += r.primary.frame + frame_label_clip(r);
                }
                s
            })
        });
    }
    g.finish();
}

/// A distance matrix of a sequence that moves along a 2D curve with two periods.
fn distance_matrix(n: usize) -> Vec<f32> {
    let x: Vec<(f32, f32)> = (0..n)
        .map(|i| {
            let t = i as f32;
            (
                (t * std::f32::consts::TAU / 97.0).sin(),
                (t * std::f32::consts::TAU / 61.0).cos() + 0.01 * ((i * 7919) % 13) as f32,
            )
        })
        .collect();
    let mut d = vec![0.0f32; n * n];
    for i in 0..n {
        for j in 0..n {
            d[i * n + j] = (x[i].0 - x[j].0).abs() + (x[i].1 - x[j].1).abs();
        }
    }
    d
}

fn bench_transition_points(c: &mut Criterion) {
    let mut g = c.benchmark_group("facegraph/transition_points");
    g.sample_size(10);
    let cfg = TransitionPointConfig::default();
    for n in [1000usize, 4000, 10_000] {
        let d = distance_matrix(n);
        g.throughput(Throughput::Elements((n * n) as u64));
        g.bench_with_input(BenchmarkId::new("frames", n), &d, |b, d| {
            b.iter(|| transition_points(black_box(d), n, &cfg).expect("points"))
        });
    }
    g.finish();
}

fn bench_loop_points(c: &mut Criterion) {
    let mut g = c.benchmark_group("facegraph/loop_points");
    g.sample_size(10);
    let cfg = LoopConfig::default();
    {
        let n = 10_000usize;
        let d = ClipDistances::from_matrix(n, distance_matrix(n)).expect("matrix");
        g.throughput(Throughput::Elements((n * n) as u64));
        g.bench_with_input(BenchmarkId::new("frames", n), &d, |b, d| {
            b.iter(|| ClipLoops::from_distances(black_box(d), &cfg).expect("loops"))
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    bench_plan,
    bench_transition_points,
    bench_loop_points
);
criterion_main!(benches);
