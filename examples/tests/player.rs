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
        textures.push(s.texels()?.to_image());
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
                .zip(session.texels().expect("test step").to_image().iter())
                .all(|(a, b)| (a - b).abs() <= 0.0),
            "frame {} is not clip {} frame {}",
            session.head(),
            f.clip,
            f.frame
        );
    }
    assert!(seen_window);
}

/// A `reanimate` output folder of the small synthetic actor (clips of 4 frames, 16² textures):
/// its dataset, tracked poses, texture clips and export manifest, as the player reads them.
fn write_folder(dir: &std::path::Path, texture_size: usize) -> SyntheticActor {
    use facecore::export::{FRAME_PLACEHOLDER, Manifest, ManifestClip, ManifestMesh};
    let actor =
        SyntheticActor::new(SyntheticConfig::small().with_frames_per_clip(4)).expect("test step");
    actor
        .write_dataset(dir.join("dataset"), 16, |_, _| {})
        .expect("test step");
    let poses: Vec<_> = (0..actor.num_frames()).map(|f| actor.pose(f)).collect();
    facecore::pose::PoseFile::from_poses(poses.iter().enumerate())
        .save(dir.join("poses.json"))
        .expect("test step");
    let mut clips = Vec::new();
    for (i, span) in actor.clips.iter().enumerate() {
        let folder = format!("textures/{i:02}_{}", span.label);
        let mut clip =
            facecore::TextureClip::create(dir.join("export").join(&folder), span, 16, 16)
                .expect("test step");
        for f in span.first..=span.last {
            clip.push_frame(&actor.texture(f, 16), facecore::BitDepth::Eight)
                .expect("test step");
        }
        clip.finish().expect("test step");
        clips.push(ManifestClip {
            index: i,
            label: span.label.clone(),
            first: span.first,
            last: span.last,
            folder,
        });
    }
    let first = &actor.clips[0];
    let schedule = faceblend::chain_schedule(
        &[(first.label.clone(), first.len())],
        1,
        faceblend::WarpRamp::Linear,
        FPS,
    )
    .expect("test step");
    let mesh = ManifestMesh {
        glb: "head.glb".into(),
        obj: "head.obj".into(),
        morph_targets: actor
            .mesh
            .blendshapes
            .iter()
            .map(|b| b.name.clone())
            .collect(),
    };
    let weights = vec![vec![0.0; mesh.morph_targets.len()]; schedule.len()];
    Manifest::new(
        mesh,
        texture_size,
        format!("frames/{FRAME_PLACEHOLDER}.png"),
        weights,
        clips,
        schedule,
    )
    .expect("test step")
    .save(dir.join("export").join("manifest.json"))
    .expect("test step");
    actor
}

#[test]
fn a_complete_folder_opens_and_plays() {
    let dir = tempfile::tempdir().expect("test step");
    let actor = write_folder(dir.path(), 16);
    let folder = examples::player::PlayerFolder::open(dir.path(), None).expect("test step");
    assert_eq!(folder.clips.len(), actor.clips.len());
    assert!(folder.skipped.is_empty());
    let content = folder.packed_content(|_| {}).expect("test step");
    // The packed frames are the files' pixels.
    let truth = folder.clips[1].frame(2).expect("test step");
    assert_eq!(content.clips[1].frame(2).expect("test step"), truth);
}

#[test]
fn a_folder_with_a_missing_texture_frame_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().expect("test step");
    let actor = write_folder(dir.path(), 16);
    let span = &actor.clips[1];
    let clip = facecore::TextureClip::open(
        dir.path()
            .join("export")
            .join(format!("textures/01_{}", span.label)),
    )
    .expect("test step");
    let gone = clip.frame_path(2);
    std::fs::remove_file(&gone).expect("test step");
    match examples::player::PlayerFolder::open(dir.path(), None) {
        Err(PlayerError::MissingFrames {
            clip: 1,
            expected: 4,
            found: 2,
            first_missing,
            ..
        }) => assert_eq!(first_missing, gone),
        other => panic!("expected the missing frame, got {other:?}"),
    }
}

#[test]
fn a_manifest_that_does_not_match_the_textures_is_refused() {
    let dir = tempfile::tempdir().expect("test step");
    // The manifest says 32² textures; the clips hold 16².
    write_folder(dir.path(), 32);
    let err = examples::player::PlayerFolder::open(dir.path(), None).expect_err("must fail");
    assert!(
        matches!(&err, PlayerError::ManifestMismatch { what, manifest, .. }
            if what == "texture_size" && manifest == "32"),
        "{err}"
    );
    assert!(err.to_string().contains("16x16"), "{err}");
}

#[test]
fn a_folder_without_textured_clips_is_refused() {
    let dir = tempfile::tempdir().expect("test step");
    let actor = write_folder(dir.path(), 16);
    // reanimate textured none of the clips: every folder finished with no frames.
    for (i, span) in actor.clips.iter().enumerate() {
        let d = dir
            .path()
            .join("export")
            .join(format!("textures/{i:02}_{}", span.label));
        let mut c = facecore::TextureClip::create(&d, span, 16, 16).expect("test step");
        c.finish().expect("test step");
    }
    let err = examples::player::PlayerFolder::open(dir.path(), None).expect_err("must fail");
    assert!(matches!(err, PlayerError::NoClips { .. }), "{err}");
    // And no folder at all says how to make one.
    let err = examples::player::PlayerFolder::open(dir.path().join("nothing"), None)
        .expect_err("must fail");
    assert!(err.to_string().contains("reanimate"), "{err}");
}
