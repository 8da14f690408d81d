//! Integration tests of facegraph: annotation validation, planning properties, live re-planning,
//! transition points and the schedule's JSON form.
#![allow(clippy::unwrap_used)]

use facegraph::facecore::schedule::{FrameRef, Schedule};
use facegraph::facecore::{ClipSpan, Label, Par};
use facegraph::planner::frame_label_clip;
use facegraph::transition_points::transition_points;
use facegraph::{
    Amount, ClipDatabase, GraphError, Jump, LiveConfig, LivePlan, Plan, Planner, PlannerConfig,
    Request, TransitionPointConfig, WindowRule,
};
use proptest::prelude::*;

fn l(s: &str) -> Label {
    Label::new(s).unwrap()
}

/// Checks every documented property of a plan; returns a description of the first violation.
fn check_plan(plan: &Plan, request: &Request, db: &ClipDatabase) -> Result<(), String> {
    let s = &plan.schedule;
    let n = plan.window_len;
    // 1. No frame refers outside its clip.
    for (t, r) in s.frames.iter().enumerate() {
        let mut refs = vec![r.primary];
        if let Some(ts) = &r.transition {
            refs.push(ts.incoming);
        }
        for fr in refs {
            let c = s
                .clips
                .get(fr.clip)
                .ok_or(format!("frame {t}: clip {}", fr.clip))?;
            if fr.frame >= c.frames {
                return Err(format!(
                    "frame {t}: {fr:?} outside a clip of {} frames",
                    c.frames
                ));
            }
        }
    }
    // 2. Every requested item appears, in order.
    let idx: Vec<usize> = plan.items.iter().filter_map(|i| i.request_index).collect();
    if idx != (0..request.len()).collect::<Vec<_>>() {
        return Err(format!("request items planned as {idx:?}"));
    }
    for it in &plan.items {
        if let Some(i) = it.request_index {
            if it.label != request.items[i].label {
                return Err(format!("item {i} planned as '{}'", it.label));
            }
        }
    }
    // 3. Items are contiguous, cover the schedule and own frames of their label only.
    let mut t = 0;
    for it in &plan.items {
        if it.start != t {
            return Err(format!(
                "item '{}' starts at {} not {t}",
                it.label, it.start
            ));
        }
        for k in it.start..it.start + it.frames {
            let c = frame_label_clip(&s.frames[k]);
            if s.clips[c].label != it.label {
                return Err(format!(
                    "frame {k} belongs to '{}' not '{}'",
                    s.clips[c].label, it.label
                ));
            }
        }
        // 4. Durations exactly.
        if let Some(target) = it.target {
            if !it.interrupted && it.frames != target {
                return Err(format!(
                    "'{}' owns {} frames, asked {target}",
                    it.label, it.frames
                ));
            }
        }
        t += it.frames;
    }
    if t != s.len() {
        return Err(format!("items cover {t} of {} frames", s.len()));
    }
    // 5. Segments play their clip frames in order (as primary or incoming); once / repeat
    //    items play whole clips.
    for (k, seg) in plan.segments.iter().enumerate() {
        for o in 0..seg.len {
            let want = FrameRef {
                clip: seg.clip,
                frame: seg.entry + o,
            };
            let Some(r) = s.frames.get(seg.start + o) else {
                return Err(format!("segment {k} runs past the end"));
            };
            let hit =
                r.primary == want || r.transition.as_ref().is_some_and(|t| t.incoming == want);
            if !hit {
                return Err(format!(
                    "segment {k} offset {o}: {want:?} not at frame {}",
                    seg.start + o
                ));
            }
        }
        let it = &plan.items[seg.item];
        if matches!(it.amount, Amount::Once | Amount::Repeat(_))
            && !it.interrupted
            && (seg.entry != 0 || seg.len != db.clips()[seg.clip].len())
        {
            return Err(format!(
                "segment {k} of a once/repeat item is not a whole clip"
            ));
        }
    }
    for it in plan.items.iter().enumerate() {
        let plays = plan.segments.iter().filter(|s| s.item == it.0).count();
        let want = match it.1.amount {
            Amount::Once => Some(1),
            Amount::Repeat(r) => Some(r as usize),
            _ => None,
        };
        if want.is_some_and(|w| w != plays) {
            return Err(format!("item {} plays {plays} clips, want {want:?}", it.0));
        }
    }
    // 6. Windows: full, or shortened by the documented rule; loops in phase at their point.
    for (k, w) in plan.windows.iter().enumerate() {
        let (a, b) = (&plan.segments[k], &plan.segments[k + 1]);
        if a.start + a.len - w.len != b.start {
            return Err(format!("window {k} does not overlap its segments"));
        }
        if w.looped {
            check_loop_window(plan, db, k)?;
            continue;
        }
        let cap = |seg: &facegraph::Segment| plan.items[seg.item].target.unwrap_or(usize::MAX);
        let base = n
            .min(db.clips()[a.clip].len() / 2)
            .min(db.clips()[b.clip].len() / 2);
        let rule = base.min(cap(a)).min(cap(b));
        let ok = match w.rule {
            WindowRule::Full => w.len == n && rule == n,
            WindowRule::ClipTooShort => w.len == base && base < n && rule == base,
            WindowRule::DurationTooShort => w.len == rule && rule < base,
            WindowRule::LoopFit => w.len < rule && a.item == b.item,
            WindowRule::LiveCut => w.len <= rule,
            _ => false,
        };
        if !ok {
            return Err(format!(
                "window {k}: {w:?}, rule gives {rule} (base {base}, n {n})"
            ));
        }
        match w.transition {
            None if w.len == 0 => {}
            Some(ti) => {
                let tr = &s.transitions[ti];
                if tr.len != w.len
                    || tr.shortened != (w.len < n)
                    || tr.start != b.start
                    || tr.from
                        != (FrameRef {
                            clip: a.clip,
                            frame: a.entry + a.len - 1,
                        })
                    || tr.to
                        != (FrameRef {
                            clip: b.clip,
                            frame: b.entry,
                        })
                {
                    return Err(format!("transition {ti} {tr:?} does not match window {k}"));
                }
                check_steps(s, ti)?;
            }
            None => return Err(format!("window {k} of {} frames has no transition", w.len)),
        }
    }
    let in_windows: usize = s.transitions.iter().map(|t| t.len).sum();
    let flagged = s.frames.iter().filter(|r| r.transition.is_some()).count();
    if in_windows != flagged {
        return Err(format!(
            "{flagged} frames in windows, transitions cover {in_windows}"
        ));
    }
    Ok(())
}

/// The steps of transition `ti`: numbered, progress strictly inside (0, 1), warp increasing.
fn check_steps(s: &Schedule, ti: usize) -> Result<(), String> {
    let tr = &s.transitions[ti];
    let mut last_warp = 0.0;
    for step in 0..tr.len {
        let r = &s.frames[tr.start + step];
        let ts = r.transition.as_ref().ok_or("window frame without step")?;
        let ok = ts.transition_index == ti
            && ts.step == step
            && ts.len == tr.len
            && ts.warp_progress > last_warp
            && ts.warp_progress < 1.0
            && ts.dissolve_progress > 0.0
            && ts.dissolve_progress < 1.0;
        if !ok {
            return Err(format!("bad step {step} of transition {ti}: {ts:?}"));
        }
        last_warp = ts.warp_progress;
    }
    Ok(())
}

/// A loop window `k`: one clip, its loop point `(a, b)` shown together at the middle step, both
/// frames advancing together (in phase) through the window, registration pair `(a, b)`.
fn check_loop_window(plan: &Plan, db: &ClipDatabase, k: usize) -> Result<(), String> {
    let s = &plan.schedule;
    let w = &plan.windows[k];
    let (a, b) = (&plan.segments[k], &plan.segments[k + 1]);
    let loops = db
        .loops(a.clip)
        .ok_or(format!("window {k}: loop of a clip without loops"))?;
    let p = loops
        .best(plan.window_len)
        .ok_or(format!("window {k}: no loop point"))?;
    if a.clip != b.clip {
        return Err(format!("loop window {k} joins two clips"));
    }
    if w.len > plan.window_len || w.len > loops.max_window(&p) {
        return Err(format!(
            "loop window {k} of {} frames does not fit {p:?}",
            w.len
        ));
    }
    // (A whole-clip repeat whose ends happen to be the in-phase frames of the loop point is that
    // loop too, with the rule of a clip too short.)
    let ok_rule = match w.rule {
        WindowRule::Full => w.len == plan.window_len,
        WindowRule::LoopPoint => w.len == loops.max_window(&p) && w.len < plan.window_len,
        WindowRule::ClipTooShort => w.len == db.clips()[a.clip].len() / 2,
        WindowRule::DurationTooShort | WindowRule::LoopFit => w.len < plan.window_len,
        _ => false,
    };
    if !ok_rule {
        return Err(format!("loop window {k}: {w:?} for {p:?}"));
    }
    // The incoming play starts so that `to` shows at the middle step; the outgoing one ends
    // at the in-phase frame or up to the reported phase error before it.
    let exact_end = p.from + w.len.div_ceil(2);
    let phase_error = exact_end.saturating_sub(a.entry + a.len);
    let allowed = plan
        .loops
        .iter()
        .find(|r| r.clip == a.clip)
        .map_or(0, |r| r.max_phase_error);
    if b.entry + w.len / 2 != p.to || a.entry + a.len > exact_end || phase_error > allowed {
        return Err(format!("loop window {k} {w:?} is not centred on {p:?}"));
    }
    let Some(ti) = w.transition else {
        return if w.len == 0 {
            Ok(())
        } else {
            Err(format!("loop window {k} has no transition"))
        };
    };
    let tr = &s.transitions[ti];
    let want_from = FrameRef {
        clip: a.clip,
        frame: p.from - phase_error,
    };
    if tr.from != want_from
        || tr.to
            != (FrameRef {
                clip: a.clip,
                frame: p.to,
            })
        || tr.len != w.len
        || tr.shortened != (w.len < plan.window_len)
    {
        return Err(format!("loop transition {tr:?} does not match {p:?}"));
    }
    for step in 0..tr.len {
        let r = &s.frames[tr.start + step];
        let inc = r
            .transition
            .as_ref()
            .ok_or("loop frame without step")?
            .incoming;
        if r.primary.frame + phase_error != inc.frame + p.period() {
            return Err(format!(
                "loop window {k} step {step}: {:?} and {inc:?} are not in phase",
                r.primary
            ));
        }
    }
    check_steps(s, ti)
}

/// Distances of a clip of `n` frames whose appearance turns round a circle every `period`
/// frames with an amplitude that grows away from the clip's middle `c = n/2`:
/// `xₖ = aₖ (cos 2πk/period, sin 2πk/period)`, `aₖ = 1 + 0.3 ((k − c)/n)²`, `D(i, j) = |xᵢ − xⱼ|`.
/// Frames `i`, `j` look alike exactly when `i − j` is a multiple of the period and
/// `i + j = 2c` (same phase, same amplitude).
fn periodic_distances(n: usize, period: usize) -> facegraph::ClipDistances {
    let c = n as f64 / 2.0;
    let x: Vec<(f64, f64)> = (0..n)
        .map(|k| {
            let a = 1.0 + 0.3 * ((k as f64 - c) / n as f64).powi(2);
            let t = std::f64::consts::TAU * k as f64 / period as f64;
            (a * t.cos(), a * t.sin())
        })
        .collect();
    let v = (0..n * n)
        .map(|k| {
            let (p, q) = (x[k / n], x[k % n]);
            ((p.0 - q.0).hypot(p.1 - q.1)) as f32
        })
        .collect();
    facegraph::ClipDistances::from_matrix(n, v).unwrap()
}

/// Gives every clip of `db` the loops of a periodic clip of its length.
fn with_periodic_loops(mut db: ClipDatabase, period: usize) -> ClipDatabase {
    for c in 0..db.len() {
        let n = db.clips()[c].len();
        let d = periodic_distances(n, period);
        let loops =
            facegraph::ClipLoops::from_distances(&d, &facegraph::LoopConfig::default()).unwrap();
        db.set_loops(c, loops).unwrap();
    }
    db
}

const POOL: [&str; 6] = ["neutral", "idle", "smile", "talk", "blink", "surprise"];

fn arb_db() -> impl Strategy<Value = ClipDatabase> {
    // 1..=4 labels, each 1..=3 clips of 1..=300 frames, laid out in one sequence.
    (
        1usize..=4,
        prop::collection::vec((0usize..6, 1usize..=300), 1..=10),
    )
        .prop_map(|(nl, clips)| {
            let mut spans = Vec::new();
            let mut f = 0;
            for (i, (li, len)) in clips.iter().enumerate() {
                // Make sure each of the first nl labels has a clip.
                let label = if i < nl { POOL[i] } else { POOL[li % nl] };
                spans.push(ClipSpan::new(l(label), f, f + len - 1).unwrap());
                f += len + 3;
            }
            ClipDatabase::from_spans(spans, f).unwrap()
        })
}

fn arb_amount() -> impl Strategy<Value = Amount> {
    prop_oneof![
        Just(Amount::Once),
        (1u32..=3).prop_map(Amount::Repeat),
        (1usize..=400).prop_map(Amount::Frames),
        (0.05f64..5.0).prop_map(Amount::Seconds),
    ]
}

fn arb_case() -> impl Strategy<Value = (ClipDatabase, Request, f64)> {
    (
        (arb_db(), prop::option::of(12usize..40)).prop_map(|(db, period)| match period {
            Some(p) => with_periodic_loops(db, p),
            None => db,
        }),
        prop::collection::vec((0usize..6, arb_amount()), 1..=8),
        prop::sample::select(vec![24.0, 30.0, 59.0, 60.0]),
    )
        .prop_map(|(db, items, fps)| {
            let labels: Vec<Label> = db.labels().into_keys().collect();
            let mut r = Request::new();
            for (li, a) in items {
                r = r.push(labels[li % labels.len()].clone(), a);
            }
            (db, r, fps)
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn plans_honour_every_property((db, request, fps) in arb_case()) {
        let cfg = PlannerConfig::at_fps(fps);
        let planner = Planner::new(&db, cfg.clone());
        match planner.plan_detailed(&request) {
            Ok(plan) => {
                if let Err(e) = check_plan(&plan, &request, &db) {
                    prop_assert!(false, "{e}\nrequest: {request}");
                }
                // Same request → same schedule.
                let again = Planner::new(&db, cfg).plan_detailed(&request).unwrap();
                prop_assert_eq!(again, plan);
            }
            Err(GraphError::DurationTooLong { label, requested, available, .. }) => {
                // Only non-loopable labels whose clips together are too short.
                prop_assert!(!["neutral", "idle"].contains(&label.as_str()));
                let total: usize = db.labels()[&label].iter().map(|&c| db.clips()[c].len()).sum();
                prop_assert!(available < requested && available <= total);
            }
            Err(e) => prop_assert!(false, "unexpected error {e}\nrequest: {request}"),
        }
    }

    #[test]
    fn replanning_keeps_the_past_and_the_window_in_progress(
        (db, request, fps) in arb_case(),
        (db2_req, at_frac) in (prop::collection::vec((0usize..6, arb_amount()), 1..=4), 0.0f64..=1.0),
    ) {
        let planner = Planner::new(&db, PlannerConfig::at_fps(fps));
        let Ok(mut live) = LivePlan::new(&planner, &request, LiveConfig::default()) else {
            return Ok(());
        };
        let labels: Vec<Label> = db.labels().into_keys().collect();
        let mut r2 = Request::new();
        for (li, a) in db2_req {
            r2 = r2.push(labels[li % labels.len()].clone(), a);
        }
        let before = live.schedule().clone();
        let at = ((before.len() as f64) * at_frac) as usize;
        match live.replan(at, &r2) {
            Ok(rep) => {
                let after = live.schedule();
                prop_assert!(rep.kept_until >= at);
                prop_assert!(rep.kept_until <= before.len());
                prop_assert_eq!(&after.frames[..rep.kept_until], &before.frames[..rep.kept_until]);
                // The window `at` was in is complete.
                if let Some(ts) = before.frames.get(at).and_then(|r| r.transition.as_ref()) {
                    prop_assert_eq!(rep.kept_until, at - ts.step + ts.len);
                }
                // The rest is a valid plan of the new request's items.
                let plan = live.plan();
                let new_items: Vec<_> = plan.items.iter().filter(|i| !i.interrupted).collect();
                prop_assert!(!new_items.is_empty());
                for it in &plan.items {
                    if let (Some(t), false) = (it.target, it.interrupted) {
                        if it.start >= rep.kept_until {
                            prop_assert_eq!(it.frames, t);
                        }
                    }
                }
            }
            Err(GraphError::DurationTooLong { .. }) => {}
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }

    #[test]
    fn transition_points_serial_equals_parallel(
        n in 8usize..40,
        seed in prop::collection::vec(0.0f32..1.0, 40 * 40),
    ) {
        let d: Vec<f32> = (0..n * n).map(|k| {
            let (i, j) = (k / n, k % n);
            if i == j { 0.0 } else { seed[(i.min(j)) * 40 + i.max(j)] }
        }).collect();
        let cfg = TransitionPointConfig { min_jump: 2, ..Default::default() };
        let a = transition_points(&d, n, &TransitionPointConfig { par: Par::Seq, ..cfg.clone() }).unwrap();
        let b = transition_points(&d, n, &TransitionPointConfig { par: Par::Rayon, ..cfg.clone() }).unwrap();
        prop_assert_eq!(&a, &b);
        // Every candidate is a local minimum of the filtered matrix below the threshold.
        let f = facegraph::transition_points::filtered_distance(&d, n, cfg.filter_half_width).unwrap();
        for c in &a {
            prop_assert!(c.from.abs_diff(c.to) >= 2);
            for ii in c.from.saturating_sub(2)..=(c.from + 2).min(n - 1) {
                for jj in c.to.saturating_sub(2)..=(c.to + 2).min(n - 1) {
                    prop_assert!(f[ii * n + jj] >= c.cost);
                }
            }
        }
    }
}

#[test]
fn annotation_errors_name_their_lines() {
    let overlap = "neutral 0 99\nsmile 100 199\n# comment\ntalk 150 250\n";
    match ClipDatabase::from_annotations_text(overlap, 1000) {
        Err(GraphError::Overlap {
            line, other_line, ..
        }) => {
            assert_eq!((line, other_line), (4, 2));
        }
        other => panic!("{other:?}"),
    }
    let outside = "neutral 0 99\nsmile 100 1000\n";
    let e = ClipDatabase::from_annotations_text(outside, 1000).unwrap_err();
    assert!(
        matches!(
            e,
            GraphError::OutsideFootage {
                line: 2,
                last: 1000,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("line 2"));
    let reversed = "neutral 0 99\nsmile 150 100\n";
    let e = ClipDatabase::from_annotations_text(reversed, 1000).unwrap_err();
    assert!(
        matches!(e, GraphError::Core(_)) && e.to_string().contains("line 2"),
        "{e}"
    );
    let missing = "neutral 0\n";
    let e = ClipDatabase::from_annotations_text(missing, 1000).unwrap_err();
    assert!(e.to_string().contains("line 1"), "{e}");
    let bad_label = "neutral 0 9\nsm:ile 10 20\n";
    let e = ClipDatabase::from_annotations_text(bad_label, 1000).unwrap_err();
    assert!(e.to_string().contains("line 2"), "{e}");
    assert!(matches!(
        ClipDatabase::from_annotations_text("# nothing\n\n", 10),
        Err(GraphError::EmptyDatabase)
    ));
    // Identical spans overlap too; touching spans do not.
    assert!(ClipDatabase::from_annotations_text("a 0 9\nb 0 9\n", 10).is_err());
    assert!(ClipDatabase::from_annotations_text("a 0 9\nb 10 19\n", 20).is_ok());
    // Sequences are validated separately: the same frames in two recordings are fine.
    let mut db = ClipDatabase::new();
    db.add_annotations_text("a 0 9\n", 10).unwrap();
    db.add_annotations_text("b 0 9\n", 10).unwrap();
    assert_eq!(db.len(), 2);
}

fn db4() -> ClipDatabase {
    ClipDatabase::from_annotations_text(
        "neutral 0 199\nsmile 200 319\ntalk 320 499\nsurprise 500 579\n",
        600,
    )
    .unwrap()
}

#[test]
fn the_lead_example_plans() {
    let db = db4();
    let request = Request::parse("neutral:1s smile talk:2s surprise neutral:1s").unwrap();
    let planner = Planner::new(&db, PlannerConfig::at_fps(30.0));
    let plan = planner.plan_detailed(&request).unwrap();
    check_plan(&plan, &request, &db).unwrap();
    let frames: Vec<usize> = plan.items.iter().map(|i| i.frames).collect();
    assert_eq!(frames[0], 30);
    assert_eq!(frames[2], 60);
    assert_eq!(frames[4], 30);
    assert_eq!(plan.window_len, 31);
}

#[test]
fn loopable_clips_loop_end_to_start() {
    let db = db4();
    let planner = Planner::new(&db, PlannerConfig::default());
    let request = Request::parse("neutral:10s").unwrap();
    let plan = planner.plan_detailed(&request).unwrap();
    check_plan(&plan, &request, &db).unwrap();
    assert_eq!(plan.schedule.len(), 590);
    assert!(plan.segments.len() >= 3);
    // The loop windows: from the clip's last frame to its first.
    let t = &plan.schedule.transitions[0];
    assert_eq!(
        t.from,
        FrameRef {
            clip: 0,
            frame: 199
        }
    );
    assert_eq!(t.to, FrameRef { clip: 0, frame: 0 });
    assert_eq!((t.len, t.shortened), (60, false));
    // Not loopable and too long: looped once its clip has played (by default) ...
    let smile = Request::parse("smile:10s").unwrap();
    let plan = planner.plan_detailed(&smile).unwrap();
    check_plan(&plan, &smile, &db).unwrap();
    assert_eq!(plan.items[0].frames, 590);
    // ... or, with looping to fill off, an error that says so.
    let strict = PlannerConfig {
        loop_to_fill: false,
        ..Default::default()
    };
    let e = Planner::new(&db, strict).plan(&smile).unwrap_err();
    assert!(
        matches!(e, GraphError::DurationTooLong { requested: 590, .. }),
        "{e}"
    );
    // Unless made loopable.
    let cfg = PlannerConfig {
        loopable: vec![l("smile")],
        loop_to_fill: false,
        ..Default::default()
    };
    assert!(Planner::new(&db, cfg).plan(&smile).is_ok());
}

#[test]
fn repeats_and_short_clips_shorten_windows() {
    let db = ClipDatabase::from_annotations_text("neutral 0 199\nblink 200 229\n", 300).unwrap();
    let planner = Planner::new(&db, PlannerConfig::default());
    let request = Request::parse("neutral:1s blink*3 neutral:1s").unwrap();
    let plan = planner.plan_detailed(&request).unwrap();
    check_plan(&plan, &request, &db).unwrap();
    // blink has 30 frames: every window touching it is ⌊30/2⌋ = 15 frames, shortened.
    assert_eq!(plan.schedule.transitions.len(), 4);
    for t in &plan.schedule.transitions {
        assert_eq!((t.len, t.shortened), (15, true));
    }
    // A blink repeats onto itself.
    assert_eq!(
        plan.schedule.transitions[1].from,
        FrameRef { clip: 1, frame: 29 }
    );
    assert_eq!(
        plan.schedule.transitions[1].to,
        FrameRef { clip: 1, frame: 0 }
    );
}

#[test]
fn forbidden_transitions_take_the_shortest_path_and_dead_ends_are_named() {
    let db = db4();
    let cfg = PlannerConfig {
        forbidden: vec![(l("smile"), l("surprise"))],
        ..Default::default()
    };
    let planner = Planner::new(&db, cfg);
    let request = Request::parse("smile surprise").unwrap();
    let plan = planner.plan_detailed(&request).unwrap();
    check_plan(&plan, &request, &db).unwrap();
    let labels: Vec<&str> = plan.items.iter().map(|i| i.label.as_str()).collect();
    // The first label in order that leads on: neutral.
    assert_eq!(labels, ["smile", "neutral", "surprise"]);
    assert_eq!(plan.items[1].request_index, None);

    // surprise can be entered but not left: a dead end, pruned.
    let cfg = PlannerConfig {
        forbidden: ["neutral", "smile", "talk"]
            .iter()
            .map(|t| (l("surprise"), l(t)))
            .collect(),
        ..Default::default()
    };
    let planner = Planner::new(&db, cfg);
    let e = planner
        .plan(&Request::parse("neutral surprise").unwrap())
        .unwrap_err();
    assert!(
        matches!(&e, GraphError::Unreachable { to, .. } if to.as_str() == "surprise"),
        "{e}"
    );
    assert!(e.to_string().contains("dead end"));
    let e = planner.plan(&Request::parse("laugh").unwrap()).unwrap_err();
    assert!(matches!(e, GraphError::UnknownLabel { .. }) && e.to_string().contains("laugh"));
}

#[test]
fn costs_choose_among_clips_of_a_label() {
    let db =
        ClipDatabase::from_annotations_text("neutral 0 199\nsmile 200 319\nsmile 320 439\n", 500)
            .unwrap();
    let request = Request::parse("neutral smile").unwrap();
    // Default: zero costs, the first smile clip.
    let plan = Planner::new(&db, PlannerConfig::default())
        .plan(&request)
        .unwrap();
    assert_eq!(plan.transitions[0].to.clip, 1);
    // A cost that prefers clip 2.
    let cost = |_: FrameRef, to: FrameRef| if to.clip == 2 { 0.5 } else { 1.0 };
    let plan = Planner::new(&db, PlannerConfig::default())
        .with_cost(cost)
        .plan(&request)
        .unwrap();
    assert_eq!(plan.transitions[0].to.clip, 2);
}

#[test]
fn durations_shorter_than_a_window_shorten_it() {
    let db = db4();
    let planner = Planner::new(&db, PlannerConfig::default());
    let request = Request::parse("smile neutral:5f talk").unwrap();
    let plan = planner.plan_detailed(&request).unwrap();
    check_plan(&plan, &request, &db).unwrap();
    assert_eq!(plan.items[1].frames, 5);
    assert!(
        plan.windows
            .iter()
            .all(|w| w.len == 5 && w.rule == WindowRule::DurationTooShort)
    );
}

#[test]
fn live_replanning_with_a_jump_switches_mid_clip() {
    let mut db = db4();
    // talk (clip 2) frame 140 → smile (clip 1) frame 10.
    db.add_jump(Jump {
        from: FrameRef {
            clip: 2,
            frame: 140,
        },
        to: FrameRef { clip: 1, frame: 10 },
        cost: 0.1,
    })
    .unwrap();
    let planner = Planner::new(&db, PlannerConfig::default());
    let mut live = LivePlan::new(
        &planner,
        &Request::parse("neutral:1s talk neutral:2s").unwrap(),
        LiveConfig::default(),
    )
    .unwrap();
    // Find where talk plays frame 70 as primary, outside a window.
    let at = live
        .schedule()
        .frames
        .iter()
        .position(|r| r.primary == FrameRef { clip: 2, frame: 70 } && r.transition.is_none())
        .unwrap();
    let before = live.schedule().clone();
    let rep = live.replan(at, &Request::parse("smile").unwrap()).unwrap();
    assert_eq!(rep.kept_until, at);
    assert_eq!(
        rep.exit,
        FrameRef {
            clip: 2,
            frame: 140
        }
    );
    assert_eq!(rep.entry, FrameRef { clip: 1, frame: 10 });
    assert!(rep.jump.is_some());
    let after = live.schedule();
    assert_eq!(&after.frames[..at], &before.frames[..at]);
    let last = live.plan().items.last().unwrap();
    // Once from frame 10: 110 frames, the first ⌊60/2⌋ owned by talk.
    assert_eq!((last.label.as_str(), last.frames), ("smile", 80));

    // Without jumps the switch starts right away.
    let mut live = LivePlan::new(
        &planner,
        &Request::parse("neutral:1s talk neutral:2s").unwrap(),
        LiveConfig { jump_horizon: None },
    )
    .unwrap();
    let rep = live.replan(at, &Request::parse("smile").unwrap()).unwrap();
    assert_eq!(rep.entry, FrameRef { clip: 1, frame: 0 });
    let tr = live
        .schedule()
        .transitions
        .iter()
        .find(|t| t.to == rep.entry)
        .unwrap();
    assert_eq!(tr.start, at);
    assert!(matches!(
        live.replan(10_000, &Request::parse("smile").unwrap()),
        Err(GraphError::ReplanOutOfRange { .. })
    ));
}

#[test]
fn schedule_json_round_trip() {
    let db = db4();
    let planner = Planner::new(&db, PlannerConfig::at_fps(30.0));
    let schedule = planner
        .plan(&Request::parse("neutral:1s smile talk:2s surprise neutral:1s").unwrap())
        .unwrap();
    let json = serde_json::to_string(&schedule).unwrap();
    let back: Schedule = serde_json::from_str(&json).unwrap();
    // serde_json parses floats to within one ulp (without its `float_roundtrip` feature), so
    // the progress values are compared with a tolerance and everything else exactly.
    assert_eq!(back.clips, schedule.clips);
    assert_eq!(back.transitions, schedule.transitions);
    assert_eq!(back.frames.len(), schedule.frames.len());
    assert!(approx::relative_eq!(back.fps, schedule.fps));
    for (a, b) in back.frames.iter().zip(&schedule.frames) {
        assert_eq!(a.primary, b.primary);
        match (&a.transition, &b.transition) {
            (None, None) => {}
            (Some(x), Some(y)) => {
                assert_eq!(
                    (x.transition_index, x.incoming, x.step, x.len),
                    (y.transition_index, y.incoming, y.step, y.len)
                );
                assert!(approx::relative_eq!(
                    x.warp_progress,
                    y.warp_progress,
                    max_relative = 1e-14
                ));
                assert!(approx::relative_eq!(
                    x.dissolve_progress,
                    y.dissolve_progress,
                    max_relative = 1e-14
                ));
            }
            _ => panic!("transition steps differ"),
        }
    }
}

#[test]
fn transition_points_feed_the_database() {
    // A source sequence of 300 frames with period 50; clips cover it.
    let n = 300;
    let x: Vec<f64> = (0..n)
        .map(|i| (i as f64 * std::f64::consts::TAU / 50.0).sin())
        .collect();
    let d: Vec<f64> = (0..n * n).map(|k| (x[k / n] - x[k % n]).abs()).collect();
    let cands = facegraph::transition_points(&d, n, &TransitionPointConfig::default()).unwrap();
    assert!(!cands.is_empty());
    let mut db = ClipDatabase::from_annotations_text("talk 0 149\nlaugh 150 299\n", n).unwrap();
    let added = db.add_jumps_from_candidates(0, &cands);
    assert_eq!(added, cands.len());
    for j in db.jumps() {
        let src = |r: FrameRef| db.clips()[r.clip].span.first + r.frame;
        assert_eq!(src(j.from).abs_diff(src(j.to)) % 50, 0);
    }
}

/// A talk clip of 36 frames between two neutral clips (the short clips of a real capture).
fn short_talk_db() -> ClipDatabase {
    ClipDatabase::from_annotations_text("neutral 0 119\ntalk 120 155\nneutral 156 275\n", 276)
        .unwrap()
}

#[test]
fn requests_3x_and_10x_a_clip_are_honoured_exactly() {
    for (name, db) in [
        ("end to start", short_talk_db()),
        ("at loop points", with_periodic_loops(short_talk_db(), 12)),
    ] {
        for fps in [30.0, 59.0] {
            let planner = Planner::new(&db, PlannerConfig::at_fps(fps));
            for times in [3usize, 10] {
                let frames = 36 * times;
                let text = format!("neutral:1s talk:{frames}f neutral:1s");
                let request = Request::parse(&text).unwrap();
                let plan = planner
                    .plan_detailed(&request)
                    .unwrap_or_else(|e| panic!("{name}, {fps} fps, {text}: {e}"));
                check_plan(&plan, &request, &db).unwrap_or_else(|e| panic!("{name}: {e}"));
                let labels: Vec<&str> = plan.items.iter().map(|i| i.label.as_str()).collect();
                assert_eq!(labels, ["neutral", "talk", "neutral"]);
                assert_eq!(plan.items[1].frames, frames, "{name}, {fps} fps, {text}");
                assert_eq!(plan.items[0].frames, fps as usize);
                assert_eq!(plan.items[2].frames, fps as usize);
                assert_eq!(plan.schedule.len(), frames + 2 * fps as usize);
                if name == "at loop points" {
                    // Talk loops at its point, reported with its figures.
                    let r = plan.loops.iter().find(|r| r.clip == 1).unwrap();
                    assert!(r.loops >= times - 1, "{r:?}");
                    assert!(r.jump_ratio < 1.0, "{r:?}");
                }
            }
        }
    }
}

#[test]
fn a_loop_jumps_less_than_the_naive_end_to_start_jump() {
    // A clip of 100 frames repeating every 24 (see `periodic_distances`): the last frame
    // (99 = 4·24 + 3) is 3 frames out of phase with the first. Exact matches are (62, 38),
    // (74, 26), (86, 14); of those only (74, 26) holds the full 31-frame window at 30 fps
    // (min(2·(100 − 74), 2·26 + 1, 48) = 48), so it is the loop to find.
    let (n, period) = (100, 24);
    let d = periodic_distances(n, period);
    let loops =
        facegraph::ClipLoops::from_distances(&d, &facegraph::LoopConfig::default()).unwrap();
    let naive = f64::from(d.at(n - 1, 0));
    let mut db = ClipDatabase::from_annotations_text("neutral 0 99\ntalk 100 199\n", 200).unwrap();
    db.set_loops(1, loops.clone()).unwrap();
    let planner = Planner::new(&db, PlannerConfig::at_fps(30.0));
    let p = planner.loop_point(1).unwrap();
    assert_eq!(p.period() % period, 0, "{p:?}");
    assert!(p.from.abs_diff(74) <= 1 && p.to.abs_diff(26) <= 1, "{p:?}");
    assert!(p.jump <= naive, "loop {p:?} against end → start {naive}");
    assert!(loops.max_window(&p) >= 31, "{p:?}");
    let request = Request::parse("neutral:1s talk:20s neutral:1s").unwrap();
    let plan = planner.plan_detailed(&request).unwrap();
    check_plan(&plan, &request, &db).unwrap();
    assert_eq!(plan.items[1].frames, 600);
    let r = &plan.loops[0];
    assert_eq!((r.clip, r.point), (1, p));
    assert!(r.loops >= 600 / p.period() - 1);
    // Its jump against the clip's own change: a step of 1/24 turn at amplitude 1 to 1.075 is
    // 2 sin(π/24) = 0.261 to 0.281.
    let step = 2.0 * (std::f64::consts::PI / 24.0).sin();
    assert!(
        r.frame_change > step && r.frame_change < 1.075 * step + 1e-3,
        "{r:?}"
    );
    assert!(r.jump_ratio < 0.1, "{r:?}");
    assert!(r.jump_ratio < naive / r.frame_change);
    // The duration is made exact by moving loop exits a frame or two, windows kept.
    assert!(r.min_window >= 20, "{r:?}");
    assert!(
        r.max_phase_error <= facegraph::planner::MAX_PHASE_ERROR,
        "{r:?}"
    );
    // The same request end to start (no loop points) jumps by the naive cost at every loop.
    let plain = ClipDatabase::from_annotations_text("neutral 0 99\ntalk 100 199\n", 200).unwrap();
    let plan = Planner::new(&plain, PlannerConfig::at_fps(30.0))
        .plan_detailed(&request)
        .unwrap();
    check_plan(&plan, &request, &plain).unwrap();
    assert!(plan.loops.is_empty());
    let self_jumps: Vec<_> = plan
        .schedule
        .transitions
        .iter()
        .filter(|t| t.from.clip == 1 && t.to.clip == 1)
        .collect();
    assert!(!self_jumps.is_empty());
    for t in self_jumps {
        assert!(f64::from(d.at(t.from.frame, t.to.frame)) > p.jump);
    }
}

#[test]
fn a_clip_shorter_than_the_window_gets_a_shorter_window() {
    // At 59 fps the window is 60 frames; the talk clip has 36, with or without loop points.
    for db in [short_talk_db(), with_periodic_loops(short_talk_db(), 12)] {
        let planner = Planner::new(&db, PlannerConfig::default());
        for text in [
            "neutral:1s talk neutral:1s",
            "neutral:1s talk:3s neutral:1s",
        ] {
            let request = Request::parse(text).unwrap();
            let plan = planner.plan_detailed(&request).unwrap();
            check_plan(&plan, &request, &db).unwrap();
            let short = plan.shortened_windows();
            assert!(!short.is_empty(), "{text}");
            for t in &plan.schedule.transitions {
                if t.from.clip == 1 || t.to.clip == 1 {
                    assert!(t.shortened && t.len < 60, "{t:?}");
                }
            }
            assert!(short.iter().all(|w| matches!(
                w.rule,
                WindowRule::ClipTooShort | WindowRule::LoopPoint | WindowRule::LoopFit
            )));
        }
    }
    // A one-frame clip: hard cuts, still exact.
    let db = ClipDatabase::from_annotations_text("neutral 0 99\ntalk 100 100\n", 101).unwrap();
    let request = Request::parse("neutral:1s talk:2s neutral:1s").unwrap();
    let plan = Planner::new(&db, PlannerConfig::default())
        .plan_detailed(&request)
        .unwrap();
    check_plan(&plan, &request, &db).unwrap();
    assert_eq!(plan.items[1].frames, 118);
}

#[test]
fn the_frame_rate_says_when_it_is_assumed() {
    let db = db4();
    let request = Request::parse("neutral:1s").unwrap();
    let assumed = Planner::new(&db, PlannerConfig::default())
        .plan_detailed(&request)
        .unwrap();
    assert!(assumed.fps_assumed);
    assert_eq!((assumed.schedule.fps, assumed.items[0].frames), (59.0, 59));
    let given = Planner::new(&db, PlannerConfig::at_fps(25.0))
        .plan_detailed(&request)
        .unwrap();
    assert!(!given.fps_assumed);
    assert_eq!((given.schedule.fps, given.items[0].frames), (25.0, 25));
}

/// A fresh folder under the system's temp dir.
fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("facegraph-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_stale_distance_cache_is_recomputed() {
    use facegraph::facecore::image::{BitDepth, Image};
    use facegraph::{CacheStatus, ClipDistances, DistanceConfig};
    let dir = temp_dir("cache");
    let span = ClipSpan::new(l("talk"), 10, 14).unwrap();
    let mut clip = facegraph::facecore::TextureClip::create(&dir, &span, 32, 32).unwrap();
    // Constant frames: D(i, j) = |vᵢ − vⱼ| exactly after any downsampling (up to 8-bit PNG).
    let values = [0.0f32, 0.2, 0.4, 0.2];
    for v in values {
        clip.push_frame(&Image::from_elem((32, 32, 3), v), BitDepth::Sixteen)
            .unwrap();
    }
    let cfg = DistanceConfig::default();
    let (d, status) = ClipDistances::cached(&clip, &cfg).unwrap();
    assert_eq!(status, CacheStatus::Computed);
    approx::assert_relative_eq!(d.at(0, 2), 0.4, epsilon = 1e-3);
    let (again, status) = ClipDistances::cached(&clip, &cfg).unwrap();
    assert_eq!((status, &again), (CacheStatus::Read, &d));
    // The clip gains a frame: the cache no longer matches its frame count.
    clip.push_frame(&Image::from_elem((32, 32, 3), 1.0), BitDepth::Sixteen)
        .unwrap();
    let (d5, status) = ClipDistances::cached(&clip, &cfg).unwrap();
    assert!(
        matches!(&status, CacheStatus::Recomputed { reason } if reason.contains("4 frames")),
        "{status:?}"
    );
    assert_eq!(d5.frames(), 5);
    approx::assert_relative_eq!(d5.at(4, 0), 1.0, epsilon = 1e-3);
    assert_eq!(
        ClipDistances::cached(&clip, &cfg).unwrap().1,
        CacheStatus::Read
    );
    // Another format version or a truncated file: recomputed too, never read.
    let path = facegraph::distances::cache_path(&dir);
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[8] = bytes[8].wrapping_add(1);
    std::fs::write(&path, &bytes).unwrap();
    let (d_v, status) = ClipDistances::cached(&clip, &cfg).unwrap();
    assert!(matches!(&status, CacheStatus::Recomputed { reason } if reason.contains("version")));
    assert_eq!(d_v, d5);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
    let (d_t, status) = ClipDistances::cached(&clip, &cfg).unwrap();
    assert!(matches!(status, CacheStatus::Recomputed { .. }));
    assert_eq!(d_t, d5);
    // Other halvings: another cache.
    let coarse = DistanceConfig {
        halvings: 1,
        ..DistanceConfig::default()
    };
    assert!(matches!(
        ClipDistances::cached(&clip, &coarse).unwrap().1,
        CacheStatus::Recomputed { .. }
    ));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_window_in_seconds_is_held_at_the_output_rate_and_checked() {
    let cfg = PlannerConfig::at_fps(30.0).with_window_s(0.5).unwrap();
    assert_eq!(cfg.window_len(), 15);
    // The window is as long in seconds whatever the rate.
    assert_eq!(
        PlannerConfig::at_fps(60.0)
            .with_window_s(0.5)
            .unwrap()
            .window_len(),
        30
    );
    // A very short window still has two frames to blend.
    assert_eq!(
        PlannerConfig::at_fps(30.0)
            .with_window_s(0.01)
            .unwrap()
            .window_len(),
        2
    );
    for bad in [
        0.0,
        -1.0,
        f64::NAN,
        f64::INFINITY,
        facegraph::MAX_WINDOW_S * 2.0,
    ] {
        assert!(matches!(
            PlannerConfig::at_fps(30.0).with_window_s(bad),
            Err(GraphError::InvalidConfig { name: "window", .. })
        ));
    }
    for fps in [0.0, f64::NAN, facegraph::MAX_FPS * 2.0] {
        assert!(matches!(
            PlannerConfig::at_fps(fps).validate(),
            Err(GraphError::InvalidConfig { name: "fps", .. })
        ));
    }
}

#[test]
fn the_timeline_and_the_label_under_the_head_follow_the_schedule() {
    let db = ClipDatabase::from_annotations_text("neutral 0 59\nsmile 60 119\n", 120).unwrap();
    let plan = Planner::new(&db, PlannerConfig::at_fps(30.0))
        .plan_detailed(&Request::parse("neutral smile").unwrap())
        .unwrap();
    let n = plan.schedule.len();
    // Every frame's label is the label of the planned item that owns it.
    for it in &plan.items {
        for k in it.start..it.start + it.frames {
            assert_eq!(plan.label_at(k), Some(&it.label), "frame {k}");
        }
    }
    assert_eq!(plan.label_at(n), None);
    // The whole range: one block per item, then one per transition window, unclipped.
    let all = plan.timeline(0, n);
    assert_eq!(
        all.len(),
        plan.items.len() + plan.schedule.transitions.len()
    );
    let items: usize = all
        .iter()
        .filter(|b| b.label.is_some())
        .map(|b| b.len)
        .sum();
    assert_eq!(items, n);
    // A range inside the first item: that item only, clipped to the range.
    let first = &plan.items[0];
    let part = plan.timeline(first.start + 2, first.start + 5);
    assert_eq!(
        part,
        vec![facegraph::TimelineBlock {
            start: first.start + 2,
            len: 3,
            label: Some(first.label.clone()),
        }]
    );
}
