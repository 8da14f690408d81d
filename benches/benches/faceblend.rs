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
//! Measured 2026-12-15, interleaved A/B of the blend before (a75c0da) and after (cac06fd) the
//! schedule-once / sample-cell-block kernels, same binaries alternated, load average 3.8–4.0
//! on the 2 cores: mid_window/1024 16.3–18.5 ms -> 13.7–14.8 ms, dissolve_only/1024
//! 5.2–5.5 ms -> 4.5–5.4 ms; `profile_1024 blend` (60-frame window) CPU per frame 13.3–13.7 ms
//! -> 11.0–12.8 ms. The 5 ms target is not met under this load (best seen: mid_window 7.3 ms at
//! load 3.0–3.3). Sequential (not interleaved) runs showed larger gains; trust the A/B. Again
//! at load 1.4–1.7: mid_window 9.2–10.1 ms -> 7.8–8.4 ms, dissolve_only 3.3–3.9 ms -> 2.6 ms
//! (one non-interleaved run of the new code: 6.0 ms / 2.06 ms).
//!
//! Issue #5 round (branch h-blend), interleaved A/B of the bench binaries of 5c8db2c and
//! c1bcab1 (base, new, base, new; `--warm-up-time 1 --measurement-time 4`), load average
//! 6.3–8.7 on the 2 cores: registration/1024 470 / 476 ms -> 223 / 238 ms (EPE 0.0172 px
//! both); mid_window/1024 24.1 / 21.7 ms -> 18.5 / 20.5 ms; window_60_frames/1024 1.13 /
//! 1.07 s -> 0.81 / 0.87 s. Registration: grey, pyramid and gradients on slices, `GᵀG` in
//! 2 × 2 vertex blocks with `μLᵀL` applied as `L(Lx)` (serial CG), texels located from
//! per-column tables. Blend: sample cells without saturating casts (vectorised), bit-identical.
//!
//! Issue #5, branch h-blend4 (base 40e4db7): the dissolve — `dissolve_into` and the blend's
//! unwarped filler — weighs blocks of 64 texels first, then lerps a block that lies strictly
//! inside its ramp without a per-texel test (copies an all-0 / all-1 block); weights use
//! selects, not the NaN-aware `f32::min`/`max`. Bit-identical output. Load average 4–12 on the
//! 2 cores all session, so wall-clock criterion A/B was noise (medians swapped sign from run to
//! run); the repeatable figures: callgrind, one 1024² frame, serial: dissolve_into 46.2 M ->
//! 22.0 M instructions; serial min-of-30 wall time of a mid-window frame, interleaved, a
//! driver calling `blend_into` on this bench's pair: 10.9–11.3 ms -> 9.7–10.0 ms; dissolve
//! 4.2 -> 2.2 ms. Two threads (min of 40): mid 11.0–12.1 -> 8.6–9.1 ms, dissolve
//! 4.5–5.0 -> 3.3–3.8 ms, a 60-frame window 533 -> 486 ms. NumPy's `dissolve.py 1024` in the
//! same minutes: 6.0–23.6 ms a frame. Tried and dropped: a per-block frame choice and
//! four-lane (one vector load per tap) bilinear taps for the warped texels — fewer
//! instructions, 10–20 % slower.
//!
//! Issue #5, branch h-blend5 (base 7f78a4a): the warped texels' cells are structure-of-arrays —
//! a `u32` texel index, `fx`, `1 − fx`, `fy`, `1 − fy` per texel, filled by the vectorised loop
//! — so a tap row has one bound check and no index or weight arithmetic, the warped block's
//! weights come from a vectorised loop, and the filler's `dissolve_block` is compiled out of
//! line (inlined into the row kernel its lerp had stayed scalar). Bit-identical output
//! (`profile_1024 blend` fingerprint 21b9d0ce05ac6d8d before and after). Callgrind, serial:
//! 10 mid-window 1024² frames 1164 M -> 923 M instructions (−21 %); a whole 60-frame window
//! at 512² 1504 M -> 1229 M (−18 %). Wall clock, interleaved (base, new, base, new, …; three
//! rounds of `--warm-up-time 1 --measurement-time 4`), load average 4.6–9.8 on the 2 cores,
//! so 3–4× the quiet figures: mid_window/1024 24.1 / 27.1 / 20.1 ms -> 21.6 / 18.9 / 17.6 ms
//! (median 0.78×); window_60_frames/1024 1.03 / 1.18 / 0.93 s -> 0.95 / 1.09 / 1.23 s and
//! dissolve_only/1024 3.9 / 6.6 / 5.1 ms -> 6.8 / 6.7 / 7.9 ms (noise at that load; the dissolve
//! code did not change). Serial, `profile_1024 blend 1` (a 60-frame window) alternated five
//! times, load 6.9–7.1: per frame, median wall 28.0 -> 21.7 ms, median CPU 18.7 -> 14.2 ms
//! (0.77×, 0.76×). Tried and dropped: `i16` fixed-point fields (8 bytes a texel for both,
//! sample positions off by at most 2⁻¹³ px here) — 3.4 MB less traffic a frame but +4 % instructions (the
//! decode), no wall-clock gain visible at load 5; four-lane taps again (LLVM drops the unused
//! lane and splits into 2 + 1 lanes, +17 % instructions); the warped taps out of line (+2.7 %);
//! 32 rows a rayon task instead of 8 (no difference visible); skipping a frame's cells in blocks
//! where its weight is 0 (−0.4 %). The 0.70× goal is not reached: 0.79× in instructions,
//! and the quiet-sitting wall figure against the 5 ms target is still to be taken.
//!
//! Issue #5, branch h-reg5 (base 7f78a4a), registration: `L(Lx)` in CG by the mesh's 7-point
//! stencil instead of a CSR product (same products in the same order: bit-identical, tested
//! against `laplacian()`); the pyramid's σ = 1 blur and 2 × 2 mean fused into one 8-tap filter
//! evaluated only where a texel is kept (rounding within the 1e-5 pyramid test); grey and
//! gradients row-parallel; cheaper conversions and no bounds checks in the texel pass and the
//! CG block product. EPE 0.0172 px, rms 0.0457 -> 0.0037, 14 GN iterations, per level (level,
//! GN, CG) [(3,3,44), (2,5,62), (1,5,62), (0,1,10)] before and after. Callgrind of `register`
//! (serial driver, the bench pair): 1786 M -> 1313 M instructions (0.735×). Interleaved
//! criterion, load 6.7–7.2: 315.6 / 225.4 / 277.0 ms -> 240.6 / 169.0 / 162.7 ms (median
//! 0.75×); DIS medium (`flow.py 1024`) in the same minutes: median 231 ms. Tried and dropped:
//! a block-Jacobi CG preconditioner (178 -> 166 CG iterations, −0.6 % instructions), f32
//! accumulators (more instructions).
//!
//! Issue #5, 2026-12-15 (lead), tried and dropped: reading ahead. Perf of a serial mid-window
//! frame put a third of the kernel's samples on the arithmetic right after the bottom-row taps
//! (where the field's vertical component crosses a whole texel the taps jump to the next source
//! row). A sequential pass reading one value per cache line of the row
//! `⌈max(p·d_y⁺, (1 − p)·e_y⁺)⌉ + 1` below, before each row (bit-identical output), ran 0.83×
//! and 0.88× in an interleaved driver A/B with every other process on the machine stopped
//! (eight rounds of 45 frames each), but this bench, interleaved in the quiet closing sitting,
//! gave base / read-ahead 6.04 / 6.26, 6.80 / 6.48, 6.76 / 5.68, 4.44 / 4.58, 4.31 / 4.92 and
//! 4.07 / 4.10 ms (median ratio 1.02): no gain, so it was reverted. Also dropped: warming in
//! 64-texel pieces, warming the whole window at every band start, and four-lane taps with
//! `wide::f32x4` (bit-identical, +0.8 % instructions under callgrind: LLVM already does two
//! channels in one vector). The same sitting showed the machine itself running this bench at
//! 4.1–6.8 ms within 20 minutes, unchanged code: the 5 ms target sits inside that spread.
//!
//! Issue #5, 2026-12-15 afternoon (lead): AVX2 taps through `pulp`'s run-time `V3` token. Perf of
//! the portable kernel showed about 120 instructions a warped texel (two channels in a vector,
//! the third scalar). Now the outgoing and incoming frames' channel quadruples share one 256-bit
//! vector, a cell's weights `[1 − fx, fx, 1 − fy, fy]` are one load and four shuffles, and a
//! cell's two tap rows take one bound check; about 65 instructions a texel, bit-identical.
//! Serial instructions per mid-window 1024² frame (callgrind, a driver blending this bench's
//! frame): 95.5 M -> 69.1 M (taps) -> 59.2 M (weights). Criterion, interleaved base (f83095e) /
//! new (3622df3), 12:55–13:00 UTC, load ≈ 2 (the benches themselves): mid_window/1024 3.81 /
//! 2.90, 3.72 / 3.36, 4.01 / 4.12 ms; window_60_frames/1024 202 / 160, 197 / 159, 235 / 204 ms;
//! dissolve_only 1.53 / 1.73, 1.61 / 1.52, 1.73 / 1.87 ms (unchanged code); `dissolve.py 1024`
//! 5.90, 5.61, 6.60 ms a frame. Six earlier rounds (12:25, noisier): 3.63–7.10 ms (median 4.96)
//! -> 3.37–4.81 ms (median 4.24). Tried and dropped: the whole row kernel under AVX2 without
//! explicit taps (instructions −1 %: LLVM keeps the same layout); the filler dissolve compiled
//! with AVX2 (its lerp came out scalar); reading the row ahead again (no difference visible in
//! five rounds). What is left: about a fifth of the kernel's samples wait on the bottom-row taps
//! (the source row each output row touches first).
//!
//! Issue #5, 2026-12-15 (lead), registration: the Gauss-Newton damping floor 0.25 -> 0.01 of
//! the mean data diagonal. Found by registering the peers' own `flow.py` pair
//! (`benches/peer_pair.py`, `register_pair` example): end-point error 0.345 px against DIS
//! medium's 0.187, the error in the flattest blocks; now 0.134 px. This bench's pair: EPE
//! 0.0172 -> 0.0137 px, CG iterations per level (3, 2, 1, 0) 44/62/62/10 -> 96/132/148/27;
//! registration/1024 interleaved, 13:25 UTC: 102.7 / 94.9 / 115.6 ms -> 118.5 / 126.2 / 124.3 ms.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use faceblend::test_pair::{Displacement, affine_bump_pair, mean_endpoint_error, warped_pair};
use faceblend::{
    DissolveConfig, PlayerConfig, RegistrationConfig, SchedulePlayer, SpeedMap, TransitionBlender,
    TransitionConfig, WarpRamp, chain_schedule, dissolve_into, register, window_steps,
};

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
                let epe = mean_endpoint_error(&reg.field(), &truth, &pair.mask);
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
                mean_endpoint_error(&reg.field(), &truth, &pair.mask),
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
        let Ok(speed) = SpeedMap::from_mask(&fast, 15.0) else {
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
                b.iter(|| SpeedMap::from_mask(fast, 15.0));
            },
        );
        let Ok(speed) = SpeedMap::from_mask(&fast, 15.0) else {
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
