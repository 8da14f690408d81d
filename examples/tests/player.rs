//! The player's headless core on the synthetic actor: a scripted session shows exactly the
//! schedule player's frames, clicks reach their label within one window, bad requests and
//! unreachable labels change nothing.

use examples::player::{
    Action, Content, PackedClip, PlayerError, Session, SessionConfig, WaitPolicy, parse_script,
    run_headless,
};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{FrameSource, Image};
use facegraph::{ClipDatabase, Planner, PlannerConfig};

const TEX: usize = 64;
const FPS: f64 = 30.0;

/// The synthetic actor's clips (24 frames each) with their true textures, and its database.
fn fixture() -> (Content<PackedClip>, ClipDatabase) {
    let actor =
        SyntheticActor::new(SyntheticConfig::small().with_frames_per_clip(24)).expect("test step");
    let content = Content::from_synthetic(&actor, TEX).expect("test step");
    let db = ClipDatabase::from_spans(actor.clips.clone(), actor.num_frames()).expect("test step");
    (content, db)
}

fn config() -> SessionConfig {
    SessionConfig {
        width: 96,
        height: 72,
        wait: WaitPolicy::Block,
        ..SessionConfig::default()
    }
}

fn planner_config() -> PlannerConfig {
    PlannerConfig {
        fps: Some(FPS),
        ..PlannerConfig::default()
    }
}

fn label_at(session: &Session<'_, '_, PackedClip>, k: usize) -> String {
    let s = session.schedule();
    let clip = facegraph::planner::frame_label_clip(&s.frames[k]);
    s.clips[clip].label.to_string()
}

#[test]
fn scripted_frames_are_the_schedule_players_frames() {
    let (content, db) = fixture();
    let planner = Planner::new(&db, planner_config());
    let mut session = Session::new(&content, &planner, None, config()).expect("test step");
    let events =
        parse_script("0s smile; 1s talk; 1.5s orbit 30; 2s queue surprise").expect("test step");
    let mut textures = Vec::new();
    let report = run_headless(&mut session, &events, 150, |_, s| {
        textures.push(s.texels().to_image());
        Ok(())
    })
    .expect("test step");
    assert!(report.rejected.is_empty(), "{:?}", report.rejected);
    // One output frame per tick, in order.
    assert_eq!(report.shown, (0..150).collect::<Vec<_>>());
    // Replanning keeps every frame already shown, so the final schedule explains all of them:
    // an independent schedule player over it gives the same pixels.
    let schedule = session.schedule().clone();
    let mask = facecore::TexelMap::new(&content.mesh, TEX, TEX)
        .expect("test step")
        .valid_mask();
    let mut player = faceblend::SchedulePlayer::new(
        schedule.clone(),
        content.clips.clone(),
        mask,
        faceblend::PlayerConfig {
            background: false,
            ..faceblend::PlayerConfig::default()
        },
    )
    .expect("test step");
    let mut expected = Image::zeros((TEX, TEX, 3));
    let mut in_transition = 0;
    for (i, k) in report.shown.iter().enumerate() {
        player.frame_into(*k, &mut expected).expect("test step");
        let worst = expected
            .iter()
            .zip(textures[i].iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst <= 0.0, "frame {k}: differs by {worst}");
        in_transition += usize::from(schedule.frames[*k].transition.is_some());
    }
    assert!(in_transition > 0, "the session crossed no transition");
    // The labels asked for were played, in order.
    let labels: Vec<String> = (0..150).map(|k| label_at(&session, k)).collect();
    let first_smile = labels.iter().position(|l| l == "smile").expect("test step");
    let first_talk = labels.iter().position(|l| l == "talk").expect("test step");
    assert!(first_smile < first_talk);
    let queued_surprise = labels.iter().position(|l| l == "surprise");
    assert!(
        queued_surprise.is_none_or(|s| s > first_talk),
        "the queued label played before the one requested"
    );
}

#[test]
fn a_click_reaches_its_label_within_one_window() {
    let (content, db) = fixture();
    let planner = Planner::new(&db, planner_config());
    let n = planner.config().window_len();
    let mut session = Session::new(&content, &planner, None, config()).expect("test step");
    // Into the rest clip, then click mid-clip.
    for _ in 0..7 {
        session.tick(1.0 / FPS).expect("test step");
    }
    let clicked = session.head();
    session
        .apply(&Action::Play("surprise".into()))
        .expect("test step");
    let reached = (clicked..session.schedule().len())
        .find(|&k| label_at(&session, k) == "surprise")
        .expect("test step");
    // The window starts at the next frame at the latest and lasts at most n frames; the label
    // owns the window's second half.
    assert!(
        reached <= clicked + 1 + n,
        "clicked at {clicked}, surprise from {reached}, window {n}"
    );
    while session.head() < reached {
        session.tick(1.0 / FPS).expect("test step");
    }
    assert_eq!(session.status().label.as_str(), "surprise");
}

#[test]
fn bad_requests_and_unknown_labels_change_nothing() {
    let (content, db) = fixture();
    let planner = Planner::new(&db, planner_config());
    let mut session = Session::new(&content, &planner, None, config()).expect("test step");
    session.tick(1.0 / FPS).expect("test step");
    let before = session.schedule().clone();
    for bad in [
        Action::Request("smile:xyz".into()),
        Action::Play("laugh".into()),
        Action::Queue("laugh".into()),
    ] {
        let err = session.apply(&bad).expect_err("must fail");
        assert!(matches!(err, PlayerError::Graph(_)), "{bad:?}: {err}");
        assert_eq!(session.message(), Some(err.to_string().as_str()));
        assert_eq!(session.schedule(), &before);
    }
    // Still playing.
    let h = session.head();
    session.tick(1.0 / FPS).expect("test step");
    assert_eq!(session.head(), h + 1);
    // A good request clears the message.
    session
        .apply(&Action::Request("smile talk".into()))
        .expect("test step");
    assert_eq!(session.message(), None);
}

#[test]
fn the_hard_cut_shows_unblended_clip_frames() {
    let (content, db) = fixture();
    let planner = Planner::new(&db, planner_config());
    let request = facegraph::Request::parse("smile talk").expect("test step");
    let mut session =
        Session::new(&content, &planner, Some(&request), config()).expect("test step");
    session.apply(&Action::HardCut(true)).expect("test step");
    let mut seen_window = false;
    for _ in 0..60 {
        session.tick(1.0 / FPS).expect("test step");
        let r = session.schedule().frames[session.head()].clone();
        let f = match &r.transition {
            Some(t) if 2 * (t.step + 1) > t.len => t.incoming,
            _ => r.primary,
        };
        seen_window |= r.transition.is_some();
        let truth = content.clips[f.clip].frame(f.frame).expect("test step");
        assert!(
            truth
                .iter()
                .zip(session.texels().to_image().iter())
                .all(|(a, b)| (a - b).abs() <= 0.0),
            "frame {} is not clip {} frame {}",
            session.head(),
            f.clip,
            f.frame
        );
    }
    assert!(seen_window);
}
