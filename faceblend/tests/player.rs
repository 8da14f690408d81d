//! The schedule player: seeking equals playing through, registrations made once and kept by
//! their frame pair, bounded caches, typed errors before any pixel, weights by clip index.

use faceblend::{
    BackgroundPriority, BlendError, ClipWeights, PlayerConfig, SchedulePlayer, SpeedChoice,
    SpeedMap, WarpRamp, chain_schedule, test_pair,
};
use facecore::{ClipSpan, FrameRef, Image, Label, Pose, Schedule, ShapeMismatch};

const N: usize = 48;
const WINDOW: usize = 4;
const CLIP_FRAMES: usize = 10;

/// `clips` clips of `CLIP_FRAMES` frames each: clip `c` alternates between the two textures of
/// a warped pair, each frame brightened by its own small offset, so every frame differs.
fn clips(count: usize) -> (Vec<Vec<Image>>, ndarray::Array2<bool>) {
    let pair = test_pair::warped_pair(N, 2.0, 3, 11);
    let clips = (0..count)
        .map(|c| {
            let base = if c % 2 == 0 { &pair.last } else { &pair.first };
            (0..CLIP_FRAMES)
                .map(|f| base.mapv(|v| (v + 0.01 * f as f32 + 0.003 * c as f32).min(1.0)))
                .collect()
        })
        .collect();
    (clips, pair.mask)
}

fn labels(count: usize) -> Vec<(Label, usize)> {
    (0..count)
        .map(|c| (Label::new(format!("clip{c}")).expect("label"), CLIP_FRAMES))
        .collect()
}

fn config(background: bool) -> PlayerConfig {
    let mut cfg = PlayerConfig {
        background,
        ..PlayerConfig::default()
    };
    cfg.transition.registration.spacing = 6.0;
    cfg
}

fn player(count: usize, cfg: PlayerConfig) -> SchedulePlayer<Vec<Image>> {
    let (c, mask) = clips(count);
    let schedule =
        chain_schedule(&labels(count), WINDOW, WarpRamp::SmoothStep, 30.0).expect("schedule");
    SchedulePlayer::new(schedule, c, mask, cfg).expect("player")
}

fn play_through(p: &mut SchedulePlayer<Vec<Image>>) -> Vec<Image> {
    (0..p.len()).map(|k| p.frame(k).expect("frame")).collect()
}

fn bits(img: &Image) -> Vec<u32> {
    img.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn scrubbing_gives_the_pixels_of_playing_through() {
    let mut p = player(3, config(false));
    let through = play_through(&mut p);
    assert_eq!(through.len(), 3 * CLIP_FRAMES - 2 * WINDOW);
    // A fresh player with the smallest caches, frames visited back and forth.
    let mut cfg = config(false);
    cfg.frames = 2;
    cfg.blenders = 1;
    let mut q = player(3, cfg);
    let n = q.len();
    let order: Vec<usize> = (0..3 * n).map(|i| (i * 7 + 3) % n).collect();
    let mut out = Image::zeros((1, 1, 1));
    for &k in &order {
        q.frame_into(k, &mut out).expect("frame");
        assert_eq!(
            bits(&out),
            bits(&through[k]),
            "frame {k} differs when seeking"
        );
        assert!(q.blenders_held() <= 1);
        assert!(q.frames_held() <= 2);
    }
}

#[test]
fn outside_a_transition_the_clip_frame_is_shown_unchanged() {
    let (c, _) = clips(2);
    let mut p = player(2, config(false));
    // Output frame 0 is frame 0 of clip 0; the last is clip 1's last frame.
    assert_eq!(bits(&p.frame(0).expect("frame")), bits(&c[0][0]));
    let last = p.len() - 1;
    assert_eq!(
        bits(&p.frame(last).expect("frame")),
        bits(&c[1][CLIP_FRAMES - 1])
    );
    // Inside the window the output lies between the two frames blended, not equal to either.
    let k = CLIP_FRAMES - WINDOW + 1;
    let mid = p.frame(k).expect("frame");
    assert_ne!(bits(&mid), bits(&c[0][CLIP_FRAMES - WINDOW + 1]));
}

#[test]
fn precomputed_and_on_demand_registrations_give_the_same_pixels() {
    let mut on_demand = player(3, config(false));
    let a = play_through(&mut on_demand);
    // The worker at low or idle priority on its own one-thread pool, and at normal priority on
    // the global pool: the registrations, and so the pixels, are the same bits.
    for priority in [
        BackgroundPriority::Low,
        BackgroundPriority::Idle,
        BackgroundPriority::Normal,
    ] {
        let mut bg = player(
            3,
            PlayerConfig {
                background_priority: priority,
                ..config(true)
            },
        );
        // Wait for the worker to register what it wants at the start (both transitions).
        let t0 = std::time::Instant::now();
        while !(bg.transition_ready(0) && bg.transition_ready(1)) {
            assert!(t0.elapsed().as_secs() < 120, "the worker never finished");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!((0..bg.len()).all(|k| bg.is_ready(k)));
        let b = play_through(&mut bg);
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(bits(x), bits(y), "frame {k}, {priority:?}");
        }
    }
}

#[test]
fn memory_stays_bounded_over_many_transitions() {
    let mut cfg = config(true);
    cfg.blenders = 2;
    cfg.frames = 4;
    let mut p = player(8, cfg);
    let mut out = Image::zeros((N, N, 3));
    for k in 0..p.len() {
        p.frame_into(k, &mut out).expect("frame");
        assert!(
            p.blenders_held() <= 2,
            "frame {k}: {} blenders",
            p.blenders_held()
        );
        assert!(p.frames_held() <= 4);
    }
}

#[test]
fn seeking_past_the_end_is_a_typed_error() {
    let mut p = player(2, config(false));
    let n = p.len();
    let mut out = Image::zeros((N, N, 3));
    assert!(matches!(
        p.frame_into(n, &mut out),
        Err(BlendError::SeekPastEnd { frame, frames }) if frame == n && frames == n
    ));
    assert!(!p.is_ready(n));
}

#[test]
fn set_schedule_keeps_the_registration_of_a_pair_still_used() {
    let mut p = player(3, config(false));
    // Show a frame of the first transition: its blender is made.
    let k = CLIP_FRAMES - WINDOW + 1;
    let before = p.frame(k).expect("frame");
    assert!(p.transition_ready(0));
    assert!(!p.transition_ready(1));
    let kept = p.blender(0).expect("blender");
    // Re-plan: the same first transition, now listed second, and a different tail.
    let mut s: Schedule = p.schedule().clone();
    s.transitions.swap(0, 1);
    for r in &mut s.frames {
        if let Some(step) = &mut r.transition {
            step.transition_index = 1 - step.transition_index;
        }
    }
    p.set_schedule(s).expect("set_schedule");
    assert!(
        p.transition_ready(1),
        "the pair still used keeps its blender"
    );
    assert!(!p.transition_ready(0));
    assert!(std::sync::Arc::ptr_eq(
        &kept,
        &p.blender(1).expect("blender")
    ));
    assert_eq!(bits(&p.frame(k).expect("frame")), bits(&before));
}

#[test]
fn bad_schedules_and_clips_are_refused_before_any_pixel() {
    let (c, mask) = clips(2);
    let s = chain_schedule(&labels(2), WINDOW, WarpRamp::Linear, 30.0).expect("schedule");
    let cfg = || config(false);
    // One source too few.
    assert!(matches!(
        SchedulePlayer::new(s.clone(), vec![c[0].clone()], mask.clone(), cfg()),
        Err(BlendError::ClipCount {
            expected: 2,
            found: 1
        })
    ));
    // A clip with fewer frames than the schedule says.
    let mut short = c.clone();
    short[1].pop();
    assert!(matches!(
        SchedulePlayer::new(s.clone(), short, mask.clone(), cfg()),
        Err(BlendError::ClipFrames { clip: 1, expected: CLIP_FRAMES, found, .. }) if found == CLIP_FRAMES - 1
    ));
    // Frames of another size than the mask.
    let mut big = c.clone();
    big[1] = vec![Image::zeros((N + 2, N, 3)); CLIP_FRAMES];
    assert!(matches!(
        SchedulePlayer::new(s.clone(), big, mask.clone(), cfg()),
        Err(BlendError::Shape(ShapeMismatch { what, expected, found }))
            if what.contains("clip 1") && expected == (N, N, 3) && found == (N, N + 2, 3)
    ));
    // A recipe naming a frame past its clip's end.
    let mut bad = s.clone();
    bad.frames[2].primary.frame = CLIP_FRAMES;
    assert!(matches!(
        SchedulePlayer::new(bad, c.clone(), mask.clone(), cfg()),
        Err(BlendError::FrameOutOfRange {
            clip: 0,
            frame: CLIP_FRAMES,
            ..
        })
    ));
    // A recipe naming a clip that is not there.
    let mut bad = s.clone();
    bad.frames[2].primary.clip = 5;
    assert!(matches!(
        SchedulePlayer::new(bad, c.clone(), mask.clone(), cfg()),
        Err(BlendError::UnknownClip {
            clip: 5,
            clips: 2,
            ..
        })
    ));
    // A transition's reference frame out of range.
    let mut bad = s.clone();
    bad.transitions[0].to.frame = 99;
    assert!(matches!(
        SchedulePlayer::new(bad, c.clone(), mask.clone(), cfg()),
        Err(BlendError::FrameOutOfRange {
            clip: 1,
            frame: 99,
            ..
        })
    ));
    // A step naming a transition that is not listed.
    let mut bad = s.clone();
    let k = bad
        .frames
        .iter()
        .position(|r| r.transition.is_some())
        .expect("a transition frame");
    if let Some(step) = &mut bad.frames[k].transition {
        step.transition_index = 3;
    }
    assert!(matches!(
        SchedulePlayer::new(bad, c.clone(), mask.clone(), cfg()),
        Err(BlendError::UnknownTransition { transition: 3, output_frame, .. }) if output_frame == k
    ));
    // A speed map of another size.
    let mut wrong = cfg();
    wrong.speed = SpeedChoice::Map(SpeedMap::uniform(N / 2, N / 2, 0.5).expect("map"));
    assert!(matches!(
        SchedulePlayer::new(s, c, mask, wrong),
        Err(BlendError::Shape(_))
    ));
}

#[test]
fn weights_follow_the_clip_index_not_label_and_length() {
    // Two clips with the same label and the same length but different tracked weights.
    let (c, mask) = clips(2);
    let same = Label::new("talk").expect("label");
    let s = chain_schedule(
        &[(same.clone(), CLIP_FRAMES), (same.clone(), CLIP_FRAMES)],
        WINDOW,
        WarpRamp::Linear,
        30.0,
    )
    .expect("schedule");
    // Source frames: clip 0 is source 0..10 (jaw 0.1 + f/100), clip 1 is 20..30 (jaw 0.8).
    let spans = [
        ClipSpan::new(same.clone(), 0, CLIP_FRAMES - 1).expect("span"),
        ClipSpan::new(same, 20, 20 + CLIP_FRAMES - 1).expect("span"),
    ];
    let poses: Vec<Pose> = (0..30)
        .map(|f| {
            let mut p = Pose::identity(1);
            p.blend[0] = if f < 20 { 0.1 + f as f64 / 100.0 } else { 0.8 };
            p
        })
        .collect();
    let mut p = SchedulePlayer::new(s, c, mask, config(false)).expect("player");
    assert!(matches!(p.weights(0), Err(BlendError::NoWeights)));
    p.set_weights(ClipWeights::from_spans(&spans, &poses).expect("weights"))
        .expect("set");
    approx::assert_relative_eq!(p.weights(0).expect("w")[0], 0.1, epsilon = 1e-12);
    approx::assert_relative_eq!(p.weights(3).expect("w")[0], 0.13, epsilon = 1e-12);
    let last = p.len() - 1;
    approx::assert_relative_eq!(p.weights(last).expect("w")[0], 0.8, epsilon = 1e-12);
    // Inside the window: the outgoing weight dissolved towards the incoming one.
    let k = CLIP_FRAMES - WINDOW + 2;
    let recipe = p.schedule().frames[k].clone();
    let step = recipe.transition.expect("in the window");
    let out_w = 0.1 + recipe.primary.frame as f64 / 100.0;
    let want = out_w * (1.0 - step.dissolve_progress) + 0.8 * step.dissolve_progress;
    approx::assert_relative_eq!(p.weights(k).expect("w")[0], want, epsilon = 1e-12);
    // Weights that do not cover a clip are refused.
    let short =
        ClipWeights::new(vec![vec![vec![0.0]; CLIP_FRAMES], vec![vec![0.0]; 3]]).expect("weights");
    assert!(matches!(
        p.set_weights(short),
        Err(BlendError::Weights { clip: 1, .. })
    ));
    let _ = FrameRef { clip: 0, frame: 0 };
}

/// The transition picture: the hard cut's row shows the clips' own frames, the blended row the
/// player's frames, each rendered from the front at the size asked, laid out in two rows.
#[test]
fn transition_picture_shows_the_cut_above_the_blend() {
    use facecore::render::{RenderOptions, Renderer, View};
    use facecore::synthetic::{SyntheticActor, SyntheticConfig};
    let actor = SyntheticActor::new(SyntheticConfig::small()).expect("actor");
    let pose = actor.pose(0);
    let mut p = player(2, config(false));
    let (size, columns) = (24, 3);
    let pic = faceblend::transition_picture(&mut p, 0, &actor.mesh, &pose, size, columns)
        .expect("picture")
        .expect("the schedule has a transition");
    assert_eq!(pic.dim(), (2 * size + 8, columns * size + 2 * 4, 3));
    let tr = p.schedule().transitions[0].clone();
    let opts = RenderOptions {
        width: size,
        height: size,
        ..RenderOptions::default()
    };
    let still = Pose {
        blend: Vec::new(),
        ..pose
    };
    let mut r = Renderer::new();
    let first = p.schedule().frames[tr.start].clone();
    let cut = r
        .render(
            &actor.mesh,
            &still,
            &View::front(),
            &p.clip_frame(first.primary).expect("clip"),
            &opts,
        )
        .expect("render");
    let last = tr.start + tr.len - 1;
    let blended = r
        .render(
            &actor.mesh,
            &still,
            &View::front(),
            &p.frame(last).expect("frame"),
            &opts,
        )
        .expect("render");
    let tile = |row: usize, col: usize| {
        let (r0, c0) = (row * (size + 8), col * (size + 4));
        Image::from_shape_fn((size, size, 3), |(r, c, k)| pic[[r0 + r, c0 + c, k]])
    };
    assert_eq!(bits(&tile(0, 0)), bits(&cut));
    assert_eq!(bits(&tile(1, columns - 1)), bits(&blended));
    assert!(
        faceblend::transition_picture(&mut p, 7, &actor.mesh, &still, size, columns)
            .expect("no error")
            .is_none()
    );
}
