//! Transition scores that noise cannot hide: on noisy clips related by a known warp, a plain
//! dissolve and a hard cut score worse than the registered blend on the low-pass change ratio
//! (where the dissolve is fast), and the plain dissolve worse on ghosting.

use faceblend::{
    PlayerConfig, SchedulePlayer, ScoreConfig, SpeedChoice, SpeedMap, TransitionScorer,
    TransitionScores, WarpRamp, chain_schedule, test_pair,
};
use facecore::{Image, Label};

const N: usize = 96;
const FRAMES: usize = 24;
const WINDOW: usize = 12;
/// Standard deviation of the per-texel noise of every clip frame (a noisy capture).
const NOISE: f32 = 0.02;

/// Gaussian-ish noise from the test pair's generator (sum of uniforms).
fn noisy(base: &Image, seed: u64) -> Image {
    let mut rng = test_pair::SplitMix64::new(seed);
    base.mapv(|v| {
        let u: f64 = (0..4).map(|_| rng.uniform(-1.0, 1.0)).sum::<f64>() * (3.0f64 / 4.0).sqrt();
        (v + NOISE * u as f32).clamp(0.0, 1.0)
    })
}

/// Two clips: the pair's outgoing texture, then the incoming one (an 8-texel smooth warp
/// apart), each frame with its own noise.
fn clips() -> (Vec<Vec<Image>>, ndarray::Array2<bool>) {
    let pair = test_pair::warped_pair(N, 8.0, 3, 5);
    let make = |base: &Image, c: u64| {
        (0..FRAMES as u64)
            .map(|f| noisy(base, 100 * c + f))
            .collect()
    };
    (vec![make(&pair.last, 0), make(&pair.first, 1)], pair.mask)
}

/// Plays the two clips through one window (registered or a plain dissolve) and scores it.
fn score(warp: bool, speed: f32) -> TransitionScores {
    let (c, mask) = clips();
    let labels = [
        (Label::new("neutral").expect("label"), FRAMES),
        (Label::new("smile").expect("label"), FRAMES),
    ];
    let schedule = chain_schedule(&labels, WINDOW, WarpRamp::Linear, 30.0).expect("schedule");
    let mut scorer = TransitionScorer::new(&mask, &ScoreConfig::default()).expect("scorer");
    for (ci, clip) in c.iter().enumerate() {
        scorer.push_clip(ci, clip).expect("clip");
    }
    let mut cfg = PlayerConfig {
        background: false,
        warp,
        speed: SpeedChoice::Map(SpeedMap::uniform(N, N, speed).expect("map")),
        ..PlayerConfig::default()
    };
    cfg.transition.registration.spacing = 8.0;
    let mut player = SchedulePlayer::new(schedule, c, mask, cfg).expect("player");
    let mut out = Image::zeros((N, N, 3));
    for k in 0..player.len() {
        player.frame_into(k, &mut out).expect("frame");
        player.score_frame(k, &out, &mut scorer).expect("score");
    }
    scorer.scores()
}

#[test]
fn a_plain_dissolve_and_a_hard_cut_score_worse_than_the_registered_blend() {
    // Speed 1: the fast part of a speed map (eyes, mouth), a 4-frame dissolve.
    let ours = score(true, 1.0);
    let plain = score(false, 1.0);
    println!("ours {ours:?}\nplain {plain:?}");
    assert_eq!(ours.ghosting.len(), 1);
    // At full resolution the noise hides a cut: the hard cut is within a small factor of the
    // clips' own change.
    assert!(ours.full.hard_cut_ratio < 3.0, "{:?}", ours.full);
    // On the low-pass texture it does not: the cut, the plain dissolve, then ours.
    let lp = ours.low_pass;
    assert!(
        lp.hard_cut_ratio > 3.0 * lp.ratio,
        "hard cut {} against ours {}",
        lp.hard_cut_ratio,
        lp.ratio
    );
    assert!(
        plain.low_pass.ratio > 1.2 * lp.ratio,
        "plain dissolve {} against ours {}",
        plain.low_pass.ratio,
        lp.ratio
    );
    // Ghosting: ours keeps the detail, the plain dissolve of misaligned frames averages it.
    // (A hard cut blends nothing, so its ghosting is 1 by construction: the low-pass change
    // ratio is what catches it.)
    let (g, gp) = (ours.min_ghosting(), plain.min_ghosting());
    assert!(g > gp + 0.05, "ghosting ours {g} against plain {gp}");
    assert!(g > 0.85, "ghosting ours {g}");
    assert!(ours.residual_after < ours.residual_before);
}

#[test]
fn a_slow_dissolve_ghosts_less_and_changes_no_faster_than_a_plain_one() {
    // Speed 0 (skin): the slow dissolve spans the window. Spreading the warp adds motion, so
    // the low-pass change is about the plain dissolve's (measured: 1.37 against 1.35), while
    // the ghosting is clearly better.
    let ours = score(true, 0.0);
    let plain = score(false, 0.0);
    assert!(
        ours.low_pass.ratio < 1.1 * plain.low_pass.ratio,
        "ours {} against plain {}",
        ours.low_pass.ratio,
        plain.low_pass.ratio
    );
    assert!(ours.low_pass.ratio < 0.3 * ours.low_pass.hard_cut_ratio);
    assert!(ours.min_ghosting() > plain.min_ghosting() + 0.05);
}
