//! The player's window driven through egui_kittest (AccessKit): a click on a label's button
//! makes the schedule reach that label within one window; a bad request shows its error beside
//! the field and playing goes on.

#[path = "../player/app.rs"]
#[allow(dead_code)]
mod app;

use app::{Clock, PlayerApp};
use eframe::egui;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use examples::player::PackedClip;
use examples::player::{Content, Session, SessionConfig, WaitPolicy};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facegraph::{ClipDatabase, Planner, PlannerConfig};

const FPS: f64 = 30.0;

/// The synthetic actor's clips (24 frames each) with their true textures, and its database.
fn fixture() -> (Content<PackedClip>, ClipDatabase) {
    let actor =
        SyntheticActor::new(SyntheticConfig::small().with_frames_per_clip(24)).expect("test step");
    let content = Content::from_synthetic(&actor, 64).expect("test step");
    let db = ClipDatabase::from_spans(actor.clips.clone(), actor.num_frames()).expect("test step");
    (content, db)
}

fn config() -> SessionConfig {
    SessionConfig {
        width: 96,
        height: 72,
        // Registrations are made on demand, so every step shows the next frame.
        wait: WaitPolicy::Block,
        ..SessionConfig::default()
    }
}

fn label_at(app: &PlayerApp<'_, '_, PackedClip>, k: usize) -> String {
    let s = app.session.schedule();
    s.clips[facegraph::planner::frame_label_clip(&s.frames[k])]
        .label
        .to_string()
}

#[test]
fn clicking_a_label_plays_it_after_one_window() {
    let (content, db) = fixture();
    let planner = Planner::new(
        &db,
        PlannerConfig {
            fps: Some(FPS),
            ..PlannerConfig::default()
        },
    );
    let n = planner.config().window_len();
    let session = Session::new(&content, &planner, None, config()).expect("test step");
    let app = PlayerApp::new(session, Clock::Fixed(1.0 / FPS), std::env::temp_dir());
    let mut harness = Harness::builder().with_size([900.0, 600.0]).build_ui_state(
        |ui, app: &mut PlayerApp<'_, '_, PackedClip>| app.show(ui),
        app,
    );
    harness.run_steps(5);
    let clicked = harness.state().session.head();
    harness.get_by_label("smile").click();
    harness.step();
    let reached = (clicked..harness.state().session.schedule().len())
        .find(|&k| label_at(harness.state(), k) == "smile")
        .expect("the click planned smile");
    assert!(
        reached <= clicked + 2 + n,
        "clicked at {clicked}, smile from {reached}, window {n}"
    );
    // Within one window of steps the corner shows smile.
    let mut steps = 0;
    while harness.state().session.head() < reached && steps <= n + 2 {
        harness.step();
        steps += 1;
    }
    let st = harness.state().session.status();
    assert!(st.frame >= reached, "head {} before {reached}", st.frame);
    assert_eq!(st.label.as_str(), "smile");
    assert!(harness.state().session.message().is_none());
}

#[test]
fn a_bad_request_shows_its_error_and_playing_goes_on() {
    let (content, db) = fixture();
    let planner = Planner::new(
        &db,
        PlannerConfig {
            fps: Some(FPS),
            ..PlannerConfig::default()
        },
    );
    let session = Session::new(&content, &planner, None, config()).expect("test step");
    let app = PlayerApp::new(session, Clock::Fixed(1.0 / FPS), std::env::temp_dir());
    let mut harness = Harness::builder().with_size([900.0, 600.0]).build_ui_state(
        |ui, app: &mut PlayerApp<'_, '_, PackedClip>| app.show(ui),
        app,
    );
    harness.run_steps(2);
    let schedule = harness.state().session.schedule().clone();
    // The request field is the first text input (the speed slider's value is the second).
    fn field<'h, 'a>(h: &'h Harness<'a, impl Sized>) -> egui_kittest::Node<'h> {
        h.query_all_by_role(egui::accesskit::Role::TextInput)
            .next()
            .expect("the request field")
    }
    field(&harness).focus();
    harness.step();
    field(&harness).type_text("smile:3x");
    harness.step();
    harness.get_by_label("Play request").click();
    harness.step();
    let err = harness
        .state()
        .request_error
        .clone()
        .expect("the parse error is kept");
    assert!(err.contains("character"), "{err}");
    // The error is on screen, beside the field.
    let _shown = harness.get_by_label(&err);
    assert_eq!(harness.state().session.schedule(), &schedule);
    let h = harness.state().session.head();
    harness.run_steps(3);
    assert_eq!(harness.state().session.head(), h + 3);
}
