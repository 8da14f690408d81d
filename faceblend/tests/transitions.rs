//! Quality tests of faceblend against ground truth: known displacement fields, dissolve
//! invariants, per-frame change of a synthetic transition, bad input.

// The dissolve must return its endpoints exactly (not approximately): exact float compares are
// the property under test here.
#![allow(clippy::float_cmp)]
use approx::assert_relative_eq;
use faceblend::ndarray::{Array2, Array3};
use faceblend::test_pair::{
    Displacement, ProceduralTexture, SmoothField, TestPair, affine_bump_pair, blob_mask,
    image_affine_bump_pair, mean_endpoint_error, warped_pair,
};
use faceblend::{
    AutoSpeedConfig, BlendError, DissolveConfig, PackedClip, RegistrationConfig, SpeedMap,
    TransitionBlender, TransitionConfig, WarpRamp, check_window, dissolve_into, dissolve_weight,
    register, window_steps,
};
use facecore::{FrameRef, FrameSource, Par, TransitionStep};
use proptest::prelude::*;

/// The default mesh (spacing 16 at 1024²) scaled to 256²: the test field is defined relative to
/// the texture side (as in flow.py), so spacing 4 at 256² is the same problem as 16 at 1024².
fn cfg_256() -> RegistrationConfig {
    RegistrationConfig {
        spacing: 4.0,
        levels: 4,
        ..RegistrationConfig::default()
    }
}

/// Known smooth displacement of up to 8 texels at 256² (the peer's field, flow.py, scaled to
/// 8 px): mean end-point error ≤ 0.3 texel inside the valid region, residual halved or better.
#[test]
fn registration_recovers_an_8_texel_smooth_warp() {
    for (seed, max_px) in [(1u64, 8.0), (2, 5.0), (3, 8.0)] {
        let pair = warped_pair(256, max_px, 3, seed);
        let reg = register(&pair.last, &pair.first, &pair.mask, &cfg_256()).expect("valid input");
        let truth = pair.field.dense(256, 256);
        let est = reg.field(Par::Rayon);
        let epe = mean_endpoint_error(&est, &truth, &pair.mask);
        let zero = mean_endpoint_error(&Array3::zeros(truth.dim()), &truth, &pair.mask);
        let r = &reg.report;
        eprintln!(
            "seed {seed} max {max_px}px: EPE {epe:.4} (zero-flow {zero:.3}), rms {:.4} -> {:.4}, {} GN iterations, levels {:?}",
            r.rms_before,
            r.rms_after,
            r.iterations,
            r.levels
                .iter()
                .map(|l| (l.level, l.iterations, l.cg_iterations, l.stop))
                .collect::<Vec<_>>()
        );
        assert!(epe <= 0.3, "mean end-point error {epe} > 0.3 texel");
        assert!(
            r.rms_after <= 0.5 * r.rms_before,
            "residual {} not halved from {}",
            r.rms_after,
            r.rms_before
        );
        // The colour residual (what the blend sees) is halved too.
        let before = faceblend::warp::residual_rms(
            &pair.first,
            &pair.last,
            &est,
            0.0,
            &pair.mask,
            Par::Rayon,
        )
        .expect("shapes");
        let after = faceblend::warp::residual_rms(
            &pair.first,
            &pair.last,
            &est,
            1.0,
            &pair.mask,
            Par::Rayon,
        )
        .expect("shapes");
        assert!(after <= 0.5 * before, "colour residual {after} vs {before}");
    }
}

/// Scale and rotation between two takes of a face: 1 % and 0.5° about the texture centre
/// (up to ~2.4 texels at 256², ~10 at 1024²).
const TAKE_SCALE: f64 = 0.01;
const TAKE_ROTATION_DEG: f64 = 0.5;

/// Local bumps on top of the global motion (3 texels at 1024², the same problem at 256² with
/// the mesh scaled as in [`cfg_256`]), over the whole texture, border included. With the
/// global affine fit the mean end-point error is 0.0343 texel; registering the mesh alone (the
/// plain eq. 21 regulariser, `global_affine` off) gives 0.0370. The bound sits between.
#[test]
fn registration_recovers_global_affine_motion_plus_bumps() {
    let pair = affine_bump_pair(256, TAKE_SCALE, TAKE_ROTATION_DEG.to_radians(), 0.75, 3, 1);
    let reg = register(&pair.last, &pair.first, &pair.mask, &cfg_256()).expect("valid input");
    let truth = pair.field.dense(256, 256);
    let epe = mean_endpoint_error(&reg.field(Par::Rayon), &truth, &pair.mask);
    let zero = mean_endpoint_error(&Array3::zeros(truth.dim()), &truth, &pair.mask);
    let r = &reg.report;
    eprintln!(
        "affine + bumps: EPE {epe:.4} (zero-flow {zero:.3}), rms {:.4} -> {:.4}, {} GN iterations ({} affine)",
        r.rms_before, r.rms_after, r.iterations, r.affine_iterations
    );
    assert!(r.affine_iterations > 0, "the affine fit took no step");
    assert!(epe <= 0.036, "mean end-point error {epe} > 0.036 texel");
}

/// A pure similarity (no local motion) comes out near-exact: within 0.06 texel on average
/// (0.054) and 0.32 at worst (0.30 in the left border column; the floor of this texture's
/// sampling is about 0.22, its finest octave being 2 texels, so bilinear samples are not the
/// texture's exact values). The border column's cells lose the texels warped out of the
/// texture; the regulariser extrapolates them linearly from the interior, where the umbrella
/// Laplacian's border rows used to tie them to the coarse affine fit (0.22 at worst).
#[test]
fn registration_recovers_a_pure_affine_field() {
    let pair = affine_bump_pair(256, TAKE_SCALE, TAKE_ROTATION_DEG.to_radians(), 0.0, 3, 5);
    let reg = register(&pair.last, &pair.first, &pair.mask, &cfg_256()).expect("valid input");
    let truth = pair.field.dense(256, 256);
    let est = reg.field(Par::Rayon);
    let epe = mean_endpoint_error(&est, &truth, &pair.mask);
    let worst = est
        .indexed_iter()
        .fold(0.0f32, |m, (i, v)| m.max((v - truth[i]).abs()));
    eprintln!("pure affine: EPE {epe:.5}, largest component error {worst:.4}");
    assert!(epe <= 0.06, "mean end-point error {epe} > 0.06 texel");
    assert!(worst <= 0.32, "largest error {worst} > 0.32 texel");
}

/// Registers an `n × n` test pair with the default configuration: the registration, the true
/// field and the mean end-point error over the pair's mask.
fn register_with_defaults<F: Displacement>(
    pair: &TestPair<F>,
    n: usize,
) -> (faceblend::Registration, Array3<f32>, f64) {
    let reg = register(
        &pair.last,
        &pair.first,
        &pair.mask,
        &RegistrationConfig::default(),
    )
    .expect("valid input");
    let truth = pair.field.dense(n, n);
    let epe = mean_endpoint_error(&reg.field(Par::Rayon), &truth, &pair.mask);
    (reg, truth, epe)
}

/// DIS medium's end-point errors (texels) on the synthetic actor's 1024² face texture, measured
/// with OpenCV 5.1 by `benches/peer_pair.py --image FACE.png --field F` (FACE.png from the
/// `tools` example `actor_texture`) on the 2026-12-18 pairs: 1 % scale + 0.5° + 12 bumps of at
/// most 3 texels (`affine`), the similarity alone (`similarity`) and the bumps alone (`bumps`).
const DIS_MEDIUM_FACE_AFFINE_BUMPS: f64 = 0.388;
const DIS_MEDIUM_FACE_SIMILARITY: f64 = 0.382;
const DIS_MEDIUM_FACE_BUMPS: f64 = 0.279;

/// Two takes of a face differ by a small global motion plus local change: on the synthetic
/// actor's face texture at 1024² (8-bit, flat skin stepping one grey level every few texels),
/// with the field known, the registration's mean end-point error is no worse than DIS medium's
/// on the same kind of pair (the constants above; the peer script's bumps are drawn by its own
/// generator, so the pairs are alike, not identical). Measured here: 0.326 / 0.354 / 0.140
/// texel. On the peer script's own pairs the registration with the umbrella Laplacian, `μ`
/// relative to the mean squared gradient and `λ` = 0.01 came out at 0.46 / 0.48 / 0.18
/// (`docs/performance.md`).
#[test]
fn face_texture_affine_plus_bumps_no_worse_than_dis_medium() {
    use facecore::synthetic::{SyntheticActor, SyntheticConfig};
    let n = 1024;
    let actor = SyntheticActor::new(SyntheticConfig::default()).expect("actor");
    let face = actor.still_texture(n);
    let rot = TAKE_ROTATION_DEG.to_radians();
    for (name, scale, rotation, bump_px, bound) in [
        (
            "affine + bumps",
            TAKE_SCALE,
            rot,
            3.0,
            DIS_MEDIUM_FACE_AFFINE_BUMPS,
        ),
        (
            "similarity",
            TAKE_SCALE,
            rot,
            0.0,
            DIS_MEDIUM_FACE_SIMILARITY,
        ),
        ("bumps", 0.0, 0.0, 3.0, DIS_MEDIUM_FACE_BUMPS),
    ] {
        let pair = image_affine_bump_pair(&face, scale, rotation, bump_px, 1);
        let (_, truth, epe) = register_with_defaults(&pair, n);
        let zero = mean_endpoint_error(&Array3::zeros(truth.dim()), &truth, &pair.mask);
        eprintln!("face texture, {name}: EPE {epe:.4} (zero-flow {zero:.3}, DIS medium {bound})");
        assert!(
            epe <= bound,
            "{name}: end-point error {epe} > DIS medium's {bound}"
        );
    }
}

#[test]
fn identical_textures_register_to_a_zero_warp() {
    let pair = warped_pair(96, 3.0, 1, 5);
    let reg = register(&pair.last, &pair.last, &pair.mask, &cfg_256()).expect("valid input");
    let max = reg
        .phi
        .iter()
        .fold(0.0f64, |m, p| m.max(p[0].abs()).max(p[1].abs()));
    assert!(max < 1e-6, "largest displacement {max}");
    assert!(reg.report.rms_after < 1e-6);
}

#[test]
fn serial_and_parallel_registrations_agree() {
    let pair = warped_pair(96, 4.0, 3, 9);
    let cfg = cfg_256();
    let par = register(&pair.last, &pair.first, &pair.mask, &cfg).expect("valid input");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let ser =
        pool.install(|| register(&pair.last, &pair.first, &pair.mask, &cfg).expect("valid input"));
    assert_eq!(par.phi.len(), ser.phi.len());
    for (a, b) in par.phi.iter().zip(&ser.phi) {
        assert_relative_eq!(a[0], b[0], epsilon = 1e-9);
        assert_relative_eq!(a[1], b[1], epsilon = 1e-9);
    }
    // And the blend.
    let speed = SpeedMap::uniform(96, 96, 0.5).expect("in range");
    let tcfg = TransitionConfig {
        registration: cfg,
        ..TransitionConfig::default()
    };
    let b =
        TransitionBlender::new(&pair.last, &pair.first, &pair.mask, &speed, &tcfg).expect("valid");
    let step = &window_steps(0, 1, 0, 20, WarpRamp::Linear)[7];
    let x = b.blend(&pair.last, &pair.first, step).expect("shapes");
    let y = pool.install(|| b.blend(&pair.last, &pair.first, step).expect("shapes"));
    assert!(
        x.iter()
            .zip(y.iter())
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
}

/// Bits of every value, for exact comparisons of whole frames.
fn bits(a: &Array3<f32>) -> Vec<u32> {
    a.iter().map(|v| v.to_bits()).collect()
}

/// Everything [`seq_and_rayon_give_the_same_bits`] compares, as bits.
struct Outputs {
    phi: Vec<[u64; 2]>,
    field: Vec<u32>,
    blender_field: Vec<u32>,
    inverse: Vec<u32>,
    speed: Vec<u32>,
    auto_speed: Vec<u32>,
    frames: Vec<Vec<u32>>,
    warped: Vec<u32>,
    dissolved: Vec<u32>,
    widened: Vec<u32>,
}

/// The parallelism is the caller's choice and never changes a result: a small masked pair
/// registered and blended with `Par::Seq` and with `Par::Rayon` (on a pool of four threads, so
/// the rows are split into bands on any machine) gives the same control-vertex displacements,
/// dense field, inverse field, speed maps and frames, bit for bit; so do the free kernels
/// (`warp_into`, `dissolve_into`) and a packed clip's widening.
#[test]
fn seq_and_rayon_give_the_same_bits() {
    let pair = warped_pair(64, 2.0, 3, 7);
    let run = |par: Par| -> Outputs {
        let mut cfg = TransitionConfig::default().with_par(par);
        cfg.registration.spacing = 4.0;
        let speed = SpeedMap::from_mask(&blob_mask(64, 64, 0.3), 3.0, par).expect("valid mask");
        let b = TransitionBlender::new(&pair.last, &pair.first, &pair.mask, &speed, &cfg)
            .expect("valid");
        let reg = b.registration().expect("registered");
        let field = reg.field(par);
        let mut warped = Array3::zeros(pair.last.dim());
        faceblend::warp::warp_into(&pair.last, &field, 0.5, &mut warped, par).expect("shapes");
        let auto_speed = SpeedMap::automatic(
            &warped,
            &pair.first,
            &pair.mask,
            &AutoSpeedConfig::default(),
            par,
        )
        .expect("valid");
        let frames = window_steps(0, 1, 0, 12, WarpRamp::Linear)
            .iter()
            .map(|st| bits(&b.blend(&pair.last, &pair.first, st).expect("shapes")))
            .collect();
        let mut dissolved = Array3::zeros(pair.last.dim());
        dissolve_into(
            &pair.last,
            &pair.first,
            &speed,
            0.4,
            12,
            &cfg.dissolve,
            &mut dissolved,
        )
        .expect("shapes");
        let packed = PackedClip::pack(&vec![pair.last.clone()])
            .expect("one frame")
            .with_par(par);
        let widened = packed.frame(0).expect("frame 0");
        Outputs {
            phi: reg
                .phi
                .iter()
                .map(|p| [p[0].to_bits(), p[1].to_bits()])
                .collect(),
            field: bits(&field),
            blender_field: bits(b.field()),
            inverse: bits(b.inverse()),
            speed: speed.values().iter().map(|v| v.to_bits()).collect(),
            auto_speed: auto_speed.values().iter().map(|v| v.to_bits()).collect(),
            frames,
            warped: bits(&warped),
            dissolved: bits(&dissolved),
            widened: bits(&widened),
        }
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(4)
        .build()
        .expect("pool");
    let seq = run(Par::Seq);
    let rayon = pool.install(|| run(Par::Rayon));
    assert!(seq.phi.iter().any(|p| p[0] != 0), "the pair is registered");
    // By name, so a failure says which output differs (not the values of all of them).
    assert!(seq.phi == rayon.phi, "Φ");
    assert!(seq.field == rayon.field, "dense field");
    assert!(seq.blender_field == rayon.blender_field, "blender's field");
    assert!(seq.inverse == rayon.inverse, "inverse field");
    assert!(seq.speed == rayon.speed, "speed map");
    assert!(seq.auto_speed == rayon.auto_speed, "automatic speed map");
    for (k, (a, b)) in seq.frames.iter().zip(&rayon.frames).enumerate() {
        assert!(a == b, "frame {k}");
    }
    assert!(seq.warped == rayon.warped, "warp_into");
    assert!(seq.dissolved == rayon.dissolved, "dissolve_into");
    assert!(seq.widened == rayon.widened, "packed frame");
    assert_eq!(seq.frames.len(), 12);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// Each output texel is computed independently, so one thread and the default pool give
    /// the same frame bit for bit: for every channel kernel (1, 3, 4 and the generic one), any
    /// window step (endpoints included), and the plain dissolve. The texture has more rows than
    /// one parallel task takes. (The masked blender: `serial_and_parallel_registrations_agree`.)
    #[test]
    fn serial_and_parallel_blends_are_bit_identical(
        seed in 0u64..1000,
        ch in prop::sample::select(vec![1usize, 2, 3, 4]),
        len in 1usize..70,
        k in 0usize..70,
    ) {
        let (w, h) = (45, 37);
        let tex = ProceduralTexture::new(seed, ch);
        let shift = SmoothField::random(w, 3.0, seed);
        let (a, b) = (tex.render(w, h), tex.render_displaced(w, h, |x, y| shift.eval(x, y)));
        let field = SmoothField::random(w, 2.5, seed + 1).dense(w, h);
        let speed = SpeedMap::from_mask(&blob_mask(w, h, 0.3), 3.0, Par::Rayon).expect("valid mask");
        let cfg = TransitionConfig::default();
        let full = TransitionBlender::from_field(field, ch, &speed, &cfg).expect("valid");
        let st = &window_steps(0, 1, 0, len, WarpRamp::Linear)[k % len];
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
        let par = full.blend(&a, &b, st).expect("shapes");
        let ser = pool.install(|| full.blend(&a, &b, st).expect("shapes"));
        prop_assert_eq!(bits(&par), bits(&ser));
        let mut dp = Array3::zeros(a.dim());
        let mut ds = Array3::zeros(a.dim());
        let tau = st.dissolve_progress;
        dissolve_into(&a, &b, &speed, tau, len, &cfg.dissolve, &mut dp).expect("shapes");
        pool.install(|| dissolve_into(&a, &b, &speed, tau, len, &cfg.dissolve, &mut ds))
            .expect("shapes");
        prop_assert_eq!(bits(&dp), bits(&ds));
    }
}

fn step(p: f64, tau: f64, len: usize) -> TransitionStep {
    TransitionStep {
        transition_index: 0,
        incoming: FrameRef { clip: 1, frame: 0 },
        step: 0,
        len,
        warp_progress: p,
        dissolve_progress: tau,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// A zero warp is the identity: with no dissolve (τ = 0) the output is the outgoing frame,
    /// at any warp progress; at τ = 1 the incoming frame.
    #[test]
    fn zero_warp_is_identity(seed in 0u64..1000, p in 0.0f64..=1.0) {
        let a = ProceduralTexture::new(seed, 3).render(24, 20);
        let b = ProceduralTexture::new(seed + 1, 3).render(24, 20);
        let speed = SpeedMap::uniform(24, 20, 0.3).expect("in range");
        let bl = TransitionBlender::from_field(Array3::zeros((20, 24, 2)), 3, &speed, &TransitionConfig::default()).expect("valid");
        let out0 = bl.blend(&a, &b, &step(p, 0.0, 60)).expect("shapes");
        prop_assert!(out0.iter().zip(a.iter()).all(|(x, y)| x.to_bits() == y.to_bits()));
        let out1 = bl.blend(&a, &b, &step(p, 1.0, 60)).expect("shapes");
        prop_assert!(out1.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits()));
    }

    /// Dissolve progress 0 and 1 return the endpoints exactly, for any speed map.
    #[test]
    fn dissolve_endpoints(seed in 0u64..1000, len in 1usize..100) {
        let a = ProceduralTexture::new(seed, 3).render(16, 12);
        let b = ProceduralTexture::new(seed + 7, 3).render(16, 12);
        let sv = ProceduralTexture::new(seed + 3, 1).render(16, 12);
        let speed = SpeedMap::from_values(Array2::from_shape_fn((12, 16), |(r, c)| sv[[r, c, 0]])).expect("in range");
        let cfg = DissolveConfig::default();
        let mut out = Array3::zeros(a.dim());
        dissolve_into(&a, &b, &speed, 0.0, len, &cfg, &mut out).expect("shapes");
        prop_assert!(out == a);
        dissolve_into(&a, &b, &speed, 1.0, len, &cfg, &mut out).expect("shapes");
        prop_assert!(out == b);
    }

    /// Speed-1 texels have fully switched `fast` frames after they start, speed-0 texels `slow`
    /// frames after; the weight is monotone in time.
    #[test]
    fn fast_and_slow_durations(len in 41usize..200, fast in 1.0f64..10.0, slow in 10.0f64..40.0) {
        let cfg = DissolveConfig { fast_frames: fast, slow_frames: slow, ..DissolveConfig::default() };
        for (speed, dur) in [(1.0f32, fast), (0.0, slow)] {
            let alphas: Vec<f32> = (0..len)
                .map(|k| dissolve_weight(speed, k as f64 / (len - 1) as f64, len, &cfg))
                .collect();
            prop_assert!(alphas.windows(2).all(|w| w[1] >= w[0]), "monotone");
            // The ramp is centred: fully 0 up to c − D/2, fully 1 from c + D/2 on, so a texel
            // has switched D frames after it started.
            let c = (len - 1) as f64 / 2.0;
            for (k, &a) in alphas.iter().enumerate() {
                let t = k as f64;
                if t <= c - dur / 2.0 - 1e-6 {
                    prop_assert!(a == 0.0, "speed {speed}: frame {k} already at {a}");
                }
                if t >= c + dur / 2.0 + 1e-6 {
                    prop_assert!(a == 1.0, "speed {speed}: frame {k} only at {a}");
                }
                if (t - c).abs() < dur / 2.0 - 1e-6 {
                    prop_assert!(a > 0.0 && a < 1.0, "speed {speed}: frame {k} at {a} mid-ramp");
                }
            }
            prop_assert!(alphas[0] == 0.0 && alphas[len - 1] == 1.0);
        }
    }
}

/// Per-frame change: two synthetic clips of slowly changing textures that differ by a smooth
/// 4-texel warp and a colour shift. The transition's largest per-frame change must stay within
/// 1.5× the largest inside the clips; a hard cut's is reported for comparison.
#[test]
fn transition_per_frame_change_is_bounded() {
    let n = 128;
    let (clip_len, window) = (90usize, 60usize);
    let tex = ProceduralTexture::new(11, 3);
    let offset = SmoothField::random(n, 4.0, 12);
    let wobble_a = SmoothField::random(n, 1.0, 13);
    let wobble_b = SmoothField::random(n, 1.0, 14);
    let period = 24.0;
    let amp = 0.9;
    let frame = |clip: usize, j: usize| -> Array3<f32> {
        let ph = std::f64::consts::TAU * j as f64 / period + if clip == 0 { 0.0 } else { 1.0 };
        let w = amp * ph.sin();
        let mut img = tex.render_displaced(n, n, |x, y| {
            let g = if clip == 0 {
                wobble_a.eval(x, y)
            } else {
                wobble_b.eval(x, y)
            };
            let o = if clip == 0 {
                [0.0, 0.0]
            } else {
                offset.eval(x, y)
            };
            [o[0] + w * g[0], o[1] + w * g[1]]
        });
        if clip == 1 {
            img.indexed_iter_mut()
                .for_each(|((_, _, k), v)| *v = (*v + [0.06, 0.02, -0.04][k]).clamp(0.0, 1.0));
        }
        img
    };
    let a: Vec<Array3<f32>> = (0..clip_len).map(|j| frame(0, j)).collect();
    let b: Vec<Array3<f32>> = (0..clip_len).map(|j| frame(1, j)).collect();
    let mask = blob_mask(n, n, 0.42);
    let change = |x: &Array3<f32>, y: &Array3<f32>| -> f64 {
        let (mut s, mut c) = (0.0f64, 0usize);
        for ((r, col, k), &v) in x.indexed_iter() {
            if mask[[r, col]] {
                let d = f64::from(v - y[[r, col, k]]);
                s += d * d;
                c += 1;
            }
            let _ = k;
        }
        (s / c as f64).sqrt()
    };
    let max_change = |seq: &[&Array3<f32>]| {
        seq.windows(2)
            .map(|w| change(w[0], w[1]))
            .fold(0.0, f64::max)
    };
    let in_clips =
        max_change(&a.iter().collect::<Vec<_>>()).max(max_change(&b.iter().collect::<Vec<_>>()));

    check_window(window, clip_len, clip_len).expect("fits");
    let first_out = clip_len - window;
    let t_last = &a[clip_len - 1];
    let t_first = &b[0];
    let fast = Array2::from_shape_fn((n, n), |(r, c)| {
        (80..100).contains(&r) && (44..84).contains(&c)
    });
    let speed = SpeedMap::from_mask(&fast, 4.0, Par::Rayon).expect("valid");
    let cfg = TransitionConfig {
        registration: cfg_256(),
        ..TransitionConfig::default()
    };
    let blender = TransitionBlender::new(t_last, t_first, &mask, &speed, &cfg).expect("valid");
    let steps = window_steps(0, 1, 0, window, WarpRamp::Linear);
    let mut out_seq: Vec<Array3<f32>> = a[..first_out].to_vec();
    blender
        .blend_window(&a, first_out, &b, &steps, |_, f| {
            out_seq.push(f.clone());
            Ok(())
        })
        .expect("window fits");
    out_seq.extend_from_slice(&b[window..]);
    let transition = max_change(
        &out_seq[first_out.saturating_sub(1)..=first_out + window]
            .iter()
            .collect::<Vec<_>>(),
    );
    let cut_seq: Vec<&Array3<f32>> = a.iter().chain(b.iter()).collect();
    let hard_cut = max_change(&cut_seq);
    let r = blender.report().expect("registered");
    eprintln!(
        "per-frame RMS change: clips {in_clips:.4}, transition {transition:.4} ({:.2}×), hard cut {hard_cut:.4} ({:.2}×); registration rms {:.4} -> {:.4}",
        transition / in_clips,
        hard_cut / in_clips,
        r.rms_before,
        r.rms_after
    );
    assert!(
        transition <= 1.5 * in_clips,
        "transition {transition} > 1.5 × {in_clips}"
    );
    assert!(hard_cut > 1.5 * in_clips, "the hard cut should be visible");
}

#[test]
fn speed_map_from_png_and_wrong_size() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("speed.png");
    let img = Array3::from_shape_fn((20, 30, 3), |(r, _, _)| if r < 10 { 1.0f32 } else { 0.0 });
    facecore::image::save_png(&path, &img, facecore::image::BitDepth::Eight).expect("writable");
    let map = SpeedMap::from_png(&path, 30, 20, 0.0, Par::Rayon).expect("right size");
    assert_relative_eq!(map.values()[[0, 0]], 1.0, epsilon = 1e-3);
    assert_relative_eq!(map.values()[[19, 0]], 0.0, epsilon = 1e-3);
    let blurred = SpeedMap::from_png(&path, 30, 20, 2.0, Par::Rayon).expect("right size");
    assert!(blurred.values()[[9, 5]] < 0.9 && blurred.values()[[9, 5]] > 0.5);
    assert!(matches!(
        SpeedMap::from_png(&path, 32, 20, 2.0, Par::Rayon),
        Err(BlendError::Shape(_))
    ));
}

#[test]
fn automatic_speed_map_marks_fine_detail_differences() {
    // Two textures equal except for fine detail in a box and a global brightness change.
    let n = 64;
    let base = ProceduralTexture::new(3, 1).render(n, n);
    let b = Array3::from_shape_fn((n, n, 1), |(r, c, _)| {
        let v = base[[r, c, 0]] + 0.1;
        if (20..40).contains(&r) && (20..40).contains(&c) {
            v + 0.15 * (2.1 * c as f32).sin() * (1.9 * r as f32).sin()
        } else {
            v
        }
    });
    let mask = Array2::from_elem((n, n), true);
    let cfg = faceblend::AutoSpeedConfig {
        sigma: 2.0,
        ..Default::default()
    };
    let map = SpeedMap::automatic(&base, &b, &mask, &cfg, Par::Rayon).expect("valid");
    assert!(
        map.values()[[30, 30]] > 0.9,
        "inside {}",
        map.values()[[30, 30]]
    );
    assert!(
        map.values()[[5, 5]] < 0.05,
        "outside {}",
        map.values()[[5, 5]]
    );
}

#[test]
fn bad_input_gives_typed_errors() {
    let a = ProceduralTexture::new(1, 3).render(32, 32);
    let small = ProceduralTexture::new(1, 3).render(31, 32);
    let mask = Array2::from_elem((32, 32), true);
    let speed = SpeedMap::uniform(32, 32, 0.0).expect("in range");
    let cfg = TransitionConfig::default();
    assert!(matches!(
        TransitionBlender::new(&a, &small, &mask, &speed, &cfg),
        Err(BlendError::Shape(_))
    ));
    assert!(matches!(
        TransitionBlender::new(&a, &a, &Array2::from_elem((32, 32), false), &speed, &cfg),
        Err(BlendError::EmptyMask { .. })
    ));
    let wrong_speed = SpeedMap::uniform(16, 32, 0.0).expect("in range");
    assert!(matches!(
        TransitionBlender::new(&a, &a, &mask, &wrong_speed, &cfg),
        Err(BlendError::Shape(_))
    ));
    for lambda in [f64::NAN, f64::INFINITY, -1.0] {
        let mut bad = cfg.clone();
        bad.registration.lambda = lambda;
        assert!(matches!(
            TransitionBlender::new(&a, &a, &mask, &speed, &bad),
            Err(BlendError::InvalidParameter { name: "lambda", .. })
        ));
    }
    assert!(matches!(
        check_window(61, 60, 100),
        Err(BlendError::WindowTooLong { .. })
    ));
    let bl = TransitionBlender::new(&a, &a, &mask, &speed, &cfg).expect("valid");
    let clip: Vec<Array3<f32>> = vec![a.clone(); 10];
    let steps = window_steps(0, 1, 0, 12, WarpRamp::Linear);
    assert!(matches!(
        bl.blend_window(&clip, 0, &clip, &steps, |_, _| Ok(())),
        Err(BlendError::WindowTooLong { .. })
    ));
    assert!(matches!(
        bl.blend(&a, &small, &step(0.5, 0.5, 10)),
        Err(BlendError::Shape(_))
    ));
    assert!(matches!(
        bl.blend(&a, &a, &step(1.5, 0.5, 10)),
        Err(BlendError::InvalidStep { .. })
    ));
    let grey = ProceduralTexture::new(1, 1).render(32, 32);
    assert!(matches!(
        bl.blend(&a, &grey, &step(0.5, 0.5, 10)),
        Err(BlendError::Shape(_))
    ));
}

/// A synthetic-actor transition (facecore::synthetic): the end of a smile onto the start of
/// talking, under two clip lighting gains. The registration must at least halve the residual.
#[test]
fn synthetic_actor_smile_to_talk_residual_halved() {
    use facecore::synthetic::{Expression, SyntheticActor, SyntheticConfig, expression_state};
    let actor = SyntheticActor::new(SyntheticConfig::small()).expect("actor");
    let (len, fps, size) = (60usize, 59.0, 256usize);
    let smile_end = expression_state(Expression::Smile, len - 12, len, fps, 1);
    let talk_start = expression_state(Expression::Talk, 8, len, fps, 1);
    let t_last = actor.texture_for_state(&smile_end, size, [1.0, 0.98, 0.97]);
    let t_first = actor.texture_for_state(&talk_start, size, [1.03, 1.0, 0.99]);
    let mask = Array2::from_elem((size, size), true);
    let reg = register(&t_last, &t_first, &mask, &cfg_256()).expect("valid input");
    let r = &reg.report;
    let field = reg.field(Par::Rayon);
    let before = faceblend::warp::residual_rms(&t_first, &t_last, &field, 0.0, &mask, Par::Rayon)
        .expect("shapes");
    let after = faceblend::warp::residual_rms(&t_first, &t_last, &field, 1.0, &mask, Par::Rayon)
        .expect("shapes");
    let max_d = field.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    eprintln!(
        "synthetic smile→talk {size}²: grey rms {:.4} -> {:.4} ({:.0}%), colour rms {before:.4} -> {after:.4}, largest |d| {max_d:.2} texels, {} GN iterations",
        r.rms_before,
        r.rms_after,
        100.0 * r.rms_after / r.rms_before,
        r.iterations
    );
    assert!(
        r.rms_after <= 0.5 * r.rms_before,
        "grey residual {} vs {}",
        r.rms_after,
        r.rms_before
    );
}

/// The same check at the production size with the default configuration (spacing 16 at
/// 1024²), the peer's 5 px field and an 8 px one. Slow in the test profile: run with
/// `cargo test -p faceblend --release -- --ignored --nocapture`.
#[test]
#[ignore = "1024² figures for the report; takes a while outside release"]
fn registration_figures_at_1024() {
    for max_px in [5.0, 8.0] {
        let pair = warped_pair(1024, max_px, 3, 1);
        let (reg, _, epe) = register_with_defaults(&pair, 1024);
        let r = &reg.report;
        eprintln!(
            "1024² max {max_px}px: EPE {epe:.4}, rms {:.4} -> {:.4}, {} GN iterations, per level (level, GN, CG, stop): {:?}",
            r.rms_before,
            r.rms_after,
            r.iterations,
            r.levels
                .iter()
                .map(|l| (l.level, l.iterations, l.cg_iterations, l.stop))
                .collect::<Vec<_>>()
        );
        assert!(epe <= 0.3);
        assert!(r.rms_after <= 0.5 * r.rms_before);
    }
}

/// With a validity mask, the texels of the mask are blended exactly as without one (the same
/// warped samples, bit for bit), and texels farther than `WARP_MARGIN` from it hold the plain
/// dissolve of the filler, unwarped.
#[test]
fn masked_blend_warps_valid_texels_and_dissolves_the_filler() {
    let n = 64;
    let pair = warped_pair(n, 3.0, 3, 4);
    let speed = SpeedMap::uniform(n, n, 0.5).expect("in range");
    let cfg = TransitionConfig {
        registration: RegistrationConfig {
            spacing: 4.0,
            ..cfg_256()
        },
        ..TransitionConfig::default()
    };
    let masked =
        TransitionBlender::new(&pair.last, &pair.first, &pair.mask, &speed, &cfg).expect("valid");
    let full =
        TransitionBlender::from_field(masked.field().clone(), 3, &speed, &cfg).expect("valid");
    let st = &window_steps(0, 1, 0, 20, WarpRamp::Linear)[9];
    let x = masked.blend(&pair.last, &pair.first, st).expect("shapes");
    let y = full.blend(&pair.last, &pair.first, st).expect("shapes");
    let mut plain = Array3::zeros(pair.last.dim());
    dissolve_into(
        &pair.last,
        &pair.first,
        &speed,
        st.dissolve_progress,
        st.len,
        &cfg.dissolve,
        &mut plain,
    )
    .expect("shapes");
    let m = faceblend::transition::WARP_MARGIN as isize;
    let near_mask = |r: usize, c: usize| {
        (-m..=m).any(|dr| {
            (-m..=m).any(|dc| {
                let (rr, cc) = (r as isize + dr, c as isize + dc);
                rr >= 0
                    && cc >= 0
                    && (rr as usize) < n
                    && (cc as usize) < n
                    && pair.mask[[rr as usize, cc as usize]]
            })
        })
    };
    let (mut inside, mut outside) = (0, 0);
    for r in 0..n {
        for c in 0..n {
            for k in 0..3 {
                if pair.mask[[r, c]] {
                    assert_eq!(x[[r, c, k]].to_bits(), y[[r, c, k]].to_bits());
                    inside += 1;
                } else if !near_mask(r, c) {
                    assert_relative_eq!(x[[r, c, k]], plain[[r, c, k]], epsilon = 1e-5);
                    outside += 1;
                }
            }
        }
    }
    assert!(inside > 0 && outside > 0);
}
