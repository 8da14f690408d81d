//! The interactive player's headless core (the per-frame work of the window minus presenting):
//! a scripted 60 s session at a 640×480 view with 1024² textures, transitions included, run
//! on a real-time clock as the window runs it (registrations on the schedule player's
//! background thread, the head holding until one is ready). Prints the frame-time percentiles
//! p50 / p99 / max (target p99 ≤ 17 ms, 59 fps) with the registrations at idle priority and
//! paused while a frame is made (the default), without the pause, at low priority and at
//! normal priority, then criterion medians of one tick inside and outside a transition window.
//!
//! `cargo bench -p benches --bench player` (`PLAYER_SESSIONS=N` runs only the first N
//! sessions, 0 only the criterion ticks)
//!
//! A tick inside a window rasterizes the view, blends the transition frame in the texture tiles
//! the view reads and shades; a tick that holds its frame (paused, or waiting for a
//! registration) only renders. The figures of each sitting, and where a tick's time goes, are
//! in `docs/performance.md`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use examples::player::{
    Action, Content, PackedClip, Session, SessionConfig, WaitPolicy, parse_script,
};
use faceblend::BackgroundPriority;
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facegraph::{ClipDatabase, Planner, PlannerConfig};

const TEXTURE: usize = 1024;
const WIDTH: usize = 640;
const HEIGHT: usize = 480;
/// The paper's output rate (§6).
const FPS: f64 = 59.0;
const SESSION_S: f64 = 60.0;

fn content() -> (SyntheticActor, Content<PackedClip>) {
    let actor = SyntheticActor::new(
        SyntheticConfig {
            texture_size: TEXTURE,
            ..SyntheticConfig::default()
        }
        .with_frames_per_clip(48),
    )
    .expect("actor");
    let content = Content::from_synthetic(&actor, TEXTURE).expect("content");
    (actor, content)
}

/// A click every 1.5 s through the labels, a queued label now and then, and a drag of the view.
fn script() -> String {
    let labels = ["smile", "talk", "surprise", "blink", "neutral"];
    let mut s = String::new();
    let mut t = 0.5;
    let mut i = 0;
    while t < SESSION_S {
        let action = if i % 4 == 3 {
            format!("queue {}", labels[(i + 2) % labels.len()])
        } else {
            labels[i % labels.len()].to_string()
        };
        s.push_str(&format!("{t:.2}s {action}; {:.2}s orbit 7; ", t + 0.7));
        t += 1.5;
        i += 1;
    }
    s
}

/// What happened in one tick of the scripted session.
struct TickKind {
    /// An action of the script was applied before it.
    acted: bool,
    /// It showed another output frame than the tick before.
    new_frame: bool,
    /// The head waited for a registration.
    waiting: bool,
    /// Its frame lies inside a transition window.
    inside: bool,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn session_percentiles(
    content: &Content<PackedClip>,
    planner: &Planner<'_>,
    priority: BackgroundPriority,
    frames_first: bool,
) {
    let mut config = SessionConfig {
        width: WIDTH,
        height: HEIGHT,
        wait: WaitPolicy::Hold,
        ..SessionConfig::default()
    };
    config.player.background_priority = priority;
    config.player.frames_first = frames_first;
    let mut session = Session::new(content, planner, None, config).expect("session");
    let events = parse_script(&script()).expect("script");
    let frame = Duration::from_secs_f64(1.0 / FPS);
    let ticks = (SESSION_S * FPS) as usize;
    let mut times = Vec::with_capacity(ticks);
    let mut kinds: Vec<TickKind> = Vec::with_capacity(ticks);
    let (mut in_window, mut held) = (0usize, 0usize);
    let mut next = 0;
    let mut last_frame = usize::MAX;
    let start = Instant::now();
    for i in 0..ticks {
        let t = i as f64 / FPS;
        let mut acted = false;
        while let Some(ev) = events.get(next).filter(|e| e.at_s <= t) {
            let _ = session.apply(&ev.action);
            next += 1;
            acted = true;
        }
        let t0 = Instant::now();
        session.tick(1.0 / FPS).expect("tick");
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        let st = session.status();
        held += usize::from(st.waiting);
        let inside = session.schedule().frames[st.frame].transition.is_some();
        in_window += usize::from(inside);
        kinds.push(TickKind {
            acted,
            new_frame: st.frame != last_frame,
            waiting: st.waiting,
            inside,
        });
        last_frame = st.frame;
        // The window presents at the display rate; the rest of the frame is the background
        // registrations' time.
        let due = start + frame * (i as u32 + 1);
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    // The slowest 1 % of ticks by kind.
    let mut order: Vec<usize> = (0..times.len()).collect();
    order.sort_by(|&a, &b| times[b].total_cmp(&times[a]));
    let tail = &order[..times.len().div_ceil(100)];
    let count = |f: &dyn Fn(&TickKind) -> bool| tail.iter().filter(|&&i| f(&kinds[i])).count();
    println!(
        "  slowest {} ticks: {} applied an action, {} showed a new frame inside a window, {} \
         held a frame, {} waited",
        tail.len(),
        count(&|k| k.acted),
        count(&|k| k.new_frame && k.inside),
        count(&|k| !k.new_frame),
        count(&|k| k.waiting),
    );
    println!(
        "player session, registrations at {priority:?} priority, frames first {frames_first}: {} ticks over {SESSION_S} s at \
         {WIDTH}x{HEIGHT}, {TEXTURE}² textures: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; {in_window} ticks inside transition windows, \
         {held} held waiting for a registration",
        times.len(),
        percentile(&sorted, 0.5),
        percentile(&sorted, 0.99),
        sorted.last().copied().unwrap_or(0.0),
    );
}

fn bench(c: &mut Criterion) {
    let (actor, content) = content();
    let db = ClipDatabase::from_spans(actor.clips.clone(), actor.num_frames()).expect("db");
    let planner = Planner::new(
        &db,
        PlannerConfig {
            fps: Some(FPS),
            ..PlannerConfig::default()
        },
    );
    // `PLAYER_SESSIONS=N` runs only the first N sessions (0: only the criterion ticks).
    let mut sessions: Option<usize> = std::env::var("PLAYER_SESSIONS")
        .ok()
        .and_then(|v| v.parse().ok());
    // The default (idle-priority registrations that pause while a frame is made) and, for
    // comparison in the same sitting, without the pause and at low and normal priority.
    for (priority, frames_first) in [
        (BackgroundPriority::Idle, true),
        (BackgroundPriority::Idle, false),
        (BackgroundPriority::Low, true),
        (BackgroundPriority::Normal, false),
    ] {
        if sessions.is_none_or(|s| s >= 1) {
            session_percentiles(&content, &planner, priority, frames_first);
        }
        sessions = sessions.map(|s| s.saturating_sub(1));
    }

    // One tick at a fixed frame, inside and outside a window (registration made beforehand).
    let config = SessionConfig {
        width: WIDTH,
        height: HEIGHT,
        wait: WaitPolicy::Block,
        ..SessionConfig::default()
    };
    let request = facegraph::Request::parse("smile talk").expect("request");
    let mut session = Session::new(&content, &planner, Some(&request), config).expect("session");
    let s = session.schedule().clone();
    let inside = s.transitions.first().map_or(0, |t| t.start + t.len / 2);
    let outside = s
        .frames
        .iter()
        .position(|r| r.transition.is_none())
        .unwrap_or(0);
    let mut g = c.benchmark_group("player");
    g.throughput(Throughput::Elements((WIDTH * HEIGHT) as u64));
    // Inside a window the head alternates between two neighbouring frames, so every tick
    // blends (a frame held on screen is not blended again); their clip frames stay decoded.
    session.apply(&Action::Pause).expect("pause");
    for (name, frames) in [
        ("tick_inside_transition", [inside, inside + 1]),
        ("tick_outside", [outside, outside]),
    ] {
        for &k in &frames {
            session.seek(k);
            session.tick(0.0).expect("warm");
        }
        let mut i = 0;
        g.bench_with_input(
            BenchmarkId::new(name, format!("{WIDTH}x{HEIGHT}_tex{TEXTURE}")),
            &frames,
            |b, frames| {
                b.iter(|| {
                    i ^= 1;
                    session.seek(frames[i]);
                    session.tick(0.0).expect("tick");
                    black_box(session.image());
                });
            },
        );
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
