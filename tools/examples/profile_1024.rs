//! Times the two hot paths at 1024² outside criterion, for profiling (`valgrind --tool=callgrind`
//! or `perf`): `profile_1024 reg [reps]` registers the bench's pair, `profile_1024 blend [reps]`
//! blends the middle frame of a 60-frame window. Prints wall and process CPU time per call.
//! (The speed targets live in `benches/benches/faceblend.rs`; this is a profiling harness.)

use std::time::Instant;

use faceblend::test_pair::{blob_mask, mean_endpoint_error, warped_pair};
use faceblend::{
    RegistrationConfig, SpeedMap, TransitionBlender, TransitionConfig, WarpRamp, register,
    window_steps,
};
use facecore::Par;

/// User + system CPU time of this process in seconds (Linux `/proc/self/stat`, 100 Hz ticks).
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    let Some(rest) = stat.rsplit(')').next() else {
        return f64::NAN;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| {
        f.get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    (tick(11) + tick(12)) / 100.0
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map_or("reg", String::as_str);
    let reps: usize = args.get(2).and_then(|v| v.parse().ok()).unwrap_or(5);
    // FB_N overrides the size (smaller pairs for instruction counts under callgrind).
    let n = std::env::var("FB_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1024);
    let pair = warped_pair(n, 5.0, 3, 1);
    match what {
        "reg" => {
            // Overrides for experiments: FB_ITERS, FB_FINE, FB_CGTOL, FB_CGMAX, FB_LEVELS.
            let env = |k: &str| std::env::var(k).ok();
            let mut cfg = RegistrationConfig::default();
            if let Some(v) = env("FB_ITERS").and_then(|v| v.parse().ok()) {
                cfg.iterations = v;
            }
            if let Some(v) = env("FB_FINE").and_then(|v| v.parse().ok()) {
                cfg.fine_iterations = v;
            }
            if let Some(v) = env("FB_CGTOL").and_then(|v| v.parse().ok()) {
                cfg.cg_tolerance = v;
            }
            if let Some(v) = env("FB_CGMAX").and_then(|v| v.parse().ok()) {
                cfg.cg_max_iterations = v;
            }
            if let Some(v) = env("FB_LEVELS").and_then(|v| v.parse().ok()) {
                cfg.levels = v;
            }
            let truth = pair.field.dense(n, n);
            for _ in 0..reps {
                let (t, c) = (Instant::now(), cpu_seconds());
                let reg = register(&pair.last, &pair.first, &pair.mask, &cfg);
                let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
                match reg {
                    Ok(reg) => {
                        let epe = mean_endpoint_error(&reg.field(cfg.par), &truth, &pair.mask);
                        let r = &reg.report;
                        // A fingerprint of the solution, to see whether a change altered any bit.
                        let sum: f64 = reg.phi.iter().map(|p| p[0] + 2.0 * p[1]).sum();
                        println!(
                            "register: {:.1} ms wall, {:.0} ms cpu; EPE {epe:.6}, Σφ {sum:.12e}, rms {:.4} -> {:.4}, levels (level, GN, CG, stop) {:?}",
                            wall * 1e3,
                            cpu * 1e3,
                            r.rms_before,
                            r.rms_after,
                            r.levels
                                .iter()
                                .map(|l| (l.level, l.iterations, l.cg_iterations, l.stop))
                                .collect::<Vec<_>>()
                        );
                    }
                    Err(e) => println!("register failed: {e}"),
                }
            }
        }
        _ => {
            let fast = blob_mask(n, n, 0.2);
            let Ok(speed) = SpeedMap::from_mask(&fast, 15.0, Par::Rayon) else {
                return;
            };
            let Ok(blender) = TransitionBlender::new(
                &pair.last,
                &pair.first,
                &pair.mask,
                &speed,
                &TransitionConfig::default(),
            ) else {
                return;
            };
            let steps = window_steps(0, 1, 0, 60, WarpRamp::Linear);
            let mut out = ndarray::Array3::zeros(pair.last.dim());
            let (t, c) = (Instant::now(), cpu_seconds());
            for _ in 0..reps {
                for s in &steps {
                    let _ = blender.blend_into(&pair.last, &pair.first, s, &mut out);
                }
            }
            let frames = (reps * steps.len()) as f64;
            // A fingerprint of the last frames, to see whether a change altered any bit.
            let mut fp = 0u64;
            for s in &steps[25..35] {
                let _ = blender.blend_into(&pair.last, &pair.first, s, &mut out);
                fp = out.iter().fold(fp, |h, v| {
                    (h ^ u64::from(v.to_bits())).wrapping_mul(0x100_0000_01B3)
                });
            }
            println!("blend fingerprint {fp:016x}");
            println!(
                "blend: {:.2} ms wall, {:.2} ms cpu per frame ({frames} frames)",
                t.elapsed().as_secs_f64() * 1e3 / frames,
                (cpu_seconds() - c) * 1e3 / frames
            );
        }
    }
}
