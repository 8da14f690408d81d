//! The planner: from a [`Request`] to a frame-exact [`Schedule`].
//!
//! # Segments and windows
//! A plan is a list of *segments*, each playing frames `entry..entry+len` of one clip, joined by
//! transition windows. The window of `L` output frames between segments `P` and `Q` overlaps the
//! last `L` frames of `P` with the first `L` of `Q`: at step `k` the recipe's `primary` is
//! `P`'s frame `entry_P + len_P − L + k` and the incoming frame is `Q`'s `entry_Q + k`. After the
//! window `Q` continues from its frame `entry_Q + L`. [`facecore::Transition::from`] is `P`'s
//! last frame in the window (`entry_P + len_P − 1`) and `to` is `Q`'s first (`entry_Q`): the
//! registration pair of eq. (21). A loop of a clip onto itself is such a window too; a loop at a
//! clip's loop point `(a, b)` ([`crate::loops`]) is laid out in phase, with `from = a`, `to = b`
//! shown together at the window's middle step ([`Window::looped`]).
//!
//! Progress at step `k` of a window of length `L`, with `τ = (k + 1)/(L + 1)`:
//! - dissolve progress `τ` (linear, strictly inside (0, 1));
//! - warp progress `3τ² − 2τ³` (smoothstep of `τ`).
//!
//! # Window length
//! The default `n = round(window_frames · fps / window_reference_fps)` (60 frames at 59 fps,
//! paper §5.1). A window between clips of `N_out` and `N_in` frames has length
//! `L = min(n, ⌊N_out/2⌋, ⌊N_in/2⌋, T_out, T_in)`, where `T` is the frame target of a duration
//! item on that side (no term for items played once or repeated): halving keeps a clip's two
//! windows apart, and the `T` terms let a short duration hold its windows. A loop window at a
//! loop point is `L = min(n, max_window, T)` instead ([`crate::ClipLoops::max_window`],
//! [`WindowRule::LoopPoint`]). Two further
//! shortenings exist: a loop window inside a duration item is reduced one frame at a time when
//! the item's clips cannot otherwise hold the duration ([`WindowRule::LoopFit`]), and
//! re-planning while playing ([`crate::live`]) caps a window by the frames left in the current
//! clip ([`WindowRule::LiveCut`]). `Transition::shortened` is `L < n`. A window of length 0 is a
//! hard cut (next to a clip of a single frame, or a shortening down to 0): it appears in no
//! recipe and is not listed in [`Schedule::transitions`]; [`Plan::windows`] still records it.
//!
//! # Which frames belong to a label
//! Output frame `t` belongs to the label of its primary clip, except inside a window from step
//! `⌊L/2⌋` on (where the dissolve progress reaches ½), where it belongs to the incoming clip's
//! label ([`frame_label_clip`]). So an item's frames run from the middle of its incoming window
//! to the middle of its outgoing one. A duration item `label:D` owns exactly `round(D · fps)`
//! output frames; an item played once shows every frame of its clip once, in order.
//!
//! # Durations, loops and chains
//! A duration item plays clips of its label one after another until the duration is filled and
//! leaves the last one early (a mid-clip exit) where the duration ends. For a loopable label
//! ([`PlannerConfig::loopable`]) the next clip may be the same clip again (a loop); for other
//! labels each clip is used at most once per item (a chain), and when all of them together are
//! too short the last one loops ([`PlannerConfig::loop_to_fill`], on by default; off, the plan
//! fails with [`GraphError::DurationTooLong`]). A clip with a loop point loops at it, in phase, and
//! a play ending at a loop point is never cut shorter (its window is shortened instead, which
//! keeps it in phase); a clip without one loops end to start. Among the clips of
//! a label the planner takes the cheapest transition ([`crate::cost`]), ties by database order;
//! the first item starts with its label's first clip.

use facecore::clip::Label;
use facecore::schedule::{FrameRecipe, FrameRef, Schedule, Transition, TransitionStep};
use serde::{Deserialize, Serialize};

use crate::clips::ClipDatabase;
use crate::cost::{TransitionCost, ZeroCost, rank};
use crate::error::{GraphError, Result};
use crate::graph::MotionGraph;
use crate::loops::LoopPoint;
use crate::request::{Amount, Request};

/// The paper's window: 60 frames…
pub const PAPER_WINDOW_FRAMES: usize = 60;
/// …at 59 fps (§6).
pub const PAPER_FPS: f64 = 59.0;

/// Frames a loop's exit may move before its loop point (a phase error of as many frames in
/// that window) to make a duration exact, before loop windows are shortened instead.
pub const MAX_PHASE_ERROR: usize = 2;

/// Planner settings; the defaults are the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannerConfig {
    /// Output frame rate, normally the capture's (`facecore::Dataset`'s). `None`: unknown, the
    /// paper's 59 fps is assumed and [`Plan::fps_assumed`] says so.
    pub fps: Option<f64>,
    /// Transition window at [`PlannerConfig::window_reference_fps`] (60 frames).
    pub window_frames: usize,
    /// Frame rate at which `window_frames` holds (59 fps); the window scales with `fps`.
    pub window_reference_fps: f64,
    /// Labels whose clips may loop onto themselves to fill a duration (`neutral`, `idle`).
    pub loopable: Vec<Label>,
    /// Label transitions that are not allowed (`(from, to)`); everything else is.
    pub forbidden: Vec<(Label, Label)>,
    /// A duration longer than all clips of a label that is not loopable loops them once each
    /// has played, instead of failing with [`GraphError::DurationTooLong`] (default `true`).
    /// Clips with loop points ([`ClipDatabase::set_loops`]) loop at them, others end to start.
    pub loop_to_fill: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            fps: None,
            window_frames: PAPER_WINDOW_FRAMES,
            window_reference_fps: PAPER_FPS,
            loopable: ["neutral", "idle"]
                .into_iter()
                .filter_map(|s| Label::new(s).ok())
                .collect(),
            forbidden: Vec::new(),
            loop_to_fill: true,
        }
    }
}

impl PlannerConfig {
    /// The default configuration at `fps`.
    #[must_use]
    pub fn at_fps(fps: f64) -> Self {
        Self {
            fps: Some(fps),
            ..Self::default()
        }
    }

    /// The output frame rate used: [`PlannerConfig::fps`], or [`PAPER_FPS`] when unknown.
    #[must_use]
    pub fn frame_rate(&self) -> f64 {
        self.fps.unwrap_or(PAPER_FPS)
    }

    /// The window length `n = round(window_frames · fps / window_reference_fps)`.
    #[must_use]
    pub fn window_len(&self) -> usize {
        (self.window_frames as f64 * self.frame_rate() / self.window_reference_fps).round() as usize
    }

    /// This configuration with a transition window of `seconds` at the output rate itself:
    /// `window_frames = round(seconds · fps)` (at least 2) at `window_reference_fps = fps`.
    ///
    /// # Errors
    /// [`GraphError::InvalidConfig`] for a length that is not a positive number of seconds up
    /// to [`MAX_WINDOW_S`], or an invalid frame rate ([`PlannerConfig::validate`]).
    pub fn with_window_s(self, seconds: f64) -> Result<Self> {
        self.validate()?;
        if !(seconds.is_finite() && seconds > 0.0 && seconds <= MAX_WINDOW_S) {
            return Err(GraphError::InvalidConfig {
                name: "window",
                message: format!(
                    "{seconds} s is not a positive number of seconds up to {MAX_WINDOW_S}"
                ),
            });
        }
        let fps = self.frame_rate();
        Ok(Self {
            window_frames: (seconds * fps).round().max(2.0) as usize,
            window_reference_fps: fps,
            ..self
        })
    }

    /// Checks the frame rates: positive, finite and at most [`MAX_FPS`].
    ///
    /// # Errors
    /// [`GraphError::InvalidConfig`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let fps = self.frame_rate();
        if !(fps.is_finite() && fps > 0.0 && fps <= MAX_FPS) {
            return Err(GraphError::InvalidConfig {
                name: "fps",
                message: format!("{fps} is not a frame rate in (0, {MAX_FPS}] frames per second"),
            });
        }
        if !(self.window_reference_fps.is_finite() && self.window_reference_fps > 0.0) {
            return Err(GraphError::InvalidConfig {
                name: "window_reference_fps",
                message: format!("{} is not a positive frame rate", self.window_reference_fps),
            });
        }
        Ok(())
    }
}

/// The largest output frame rate a planner accepts, frames per second.
pub const MAX_FPS: f64 = 1000.0;

/// The longest transition window [`PlannerConfig::with_window_s`] accepts, seconds.
pub const MAX_WINDOW_S: f64 = 3600.0;

/// Why a window has the length it has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum WindowRule {
    /// The full `n`.
    Full,
    /// `⌊N/2⌋` of one of the clips is below `n`.
    ClipTooShort,
    /// The frame target of an adjacent duration item is below the other bounds.
    DurationTooShort,
    /// A loop window inside a duration item, reduced further to fit the duration.
    LoopFit,
    /// Capped by the frames left in the current clip when re-planning while playing.
    LiveCut,
    /// A loop window capped by the room around its loop point:
    /// [`crate::ClipLoops::max_window`] is below `n`.
    LoopPoint,
}

/// One stretch of a clip in a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Segment {
    /// Clip index in the database.
    pub clip: usize,
    /// First clip frame played.
    pub entry: usize,
    /// Number of clip frames played (windows included).
    pub len: usize,
    /// Index of the plan item it belongs to.
    pub item: usize,
    /// Output frame at which its first frame plays.
    pub start: usize,
}

/// The window between segment `i` and `i + 1` of a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window {
    /// Length in output frames (0 for a hard cut).
    pub len: usize,
    /// Why it has this length.
    pub rule: WindowRule,
    /// Its index in [`Schedule::transitions`], `None` for a cut.
    pub transition: Option<usize>,
    /// Whether it is an in-phase loop of a clip at its loop point ([`crate::loops`]).
    pub looped: bool,
}

/// How one clip was looped in a plan: the figures of its loop point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopReport {
    /// Clip index in the database.
    pub clip: usize,
    /// Its label.
    pub label: Label,
    /// The loop point played.
    pub point: LoopPoint,
    /// Loop windows of this clip in the plan (hard cuts at the loop point included).
    pub loops: usize,
    /// The shortest of those windows, frames.
    pub min_window: usize,
    /// The most frames a loop's exit was moved before its point so that a duration comes out
    /// exact (0: every loop in phase; at most [`MAX_PHASE_ERROR`] unless the windows could not
    /// be shortened any further).
    pub max_phase_error: usize,
    /// The clip's own frame-to-frame change (mean of `D(k, k+1)`).
    pub frame_change: f64,
    /// `point.jump / frame_change`: the loop's jump against an ordinary frame step.
    pub jump_ratio: f64,
}

/// A window shorter than `n`, for the plan report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShortenedWindow {
    /// Index of the window in [`Plan::windows`].
    pub window: usize,
    /// Clip before and after it.
    pub clips: (usize, usize),
    /// Its length (0: a hard cut).
    pub len: usize,
    /// Why.
    pub rule: WindowRule,
}

/// One item as planned: a requested one, or a label inserted on a graph path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedItem {
    /// The label.
    pub label: Label,
    /// The amount played.
    pub amount: Amount,
    /// Index in the request, `None` for a label inserted by the graph path.
    pub request_index: Option<usize>,
    /// Frame target of a duration item (`round(D · fps)`).
    pub target: Option<usize>,
    /// First output frame it owns (see the module docs).
    pub start: usize,
    /// Number of output frames it owns.
    pub frames: usize,
    /// Whether re-planning cut it short.
    pub interrupted: bool,
}

/// A plan: the schedule and how it was built.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The schedule for faceblend or a game engine.
    pub schedule: Schedule,
    /// The items in playing order.
    pub items: Vec<PlannedItem>,
    /// The segments in playing order.
    pub segments: Vec<Segment>,
    /// `windows[i]` joins `segments[i]` and `segments[i + 1]`.
    pub windows: Vec<Window>,
    /// The default window `n` used.
    pub window_len: usize,
    /// Whether the frame rate was unknown and the paper's 59 fps assumed
    /// ([`PlannerConfig::fps`] was `None`).
    pub fps_assumed: bool,
    /// Per clip looped at its loop point, in clip order.
    pub loops: Vec<LoopReport>,
}

/// What a plan report needs to say about a plan, without its frames (serde).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlanSummary {
    /// Output frame rate used.
    pub fps: f64,
    /// Whether it was assumed (unknown frame rate), see [`Plan::fps_assumed`].
    pub fps_assumed: bool,
    /// The default window `n`.
    pub window_len: usize,
    /// Output frames.
    pub frames: usize,
    /// Transitions (windows of at least one frame).
    pub transitions: usize,
    /// Per looped clip, its loop's jump against its own frame-to-frame change.
    pub loops: Vec<LoopReport>,
    /// Windows shorter than `n`, and why.
    pub shortened_windows: Vec<ShortenedWindow>,
}

/// One block of a plan's timeline (a strip of the planned clips and windows), in output frames.
#[derive(Debug, Clone, PartialEq)]
pub struct TimelineBlock {
    /// First output frame.
    pub start: usize,
    /// Length in frames.
    pub len: usize,
    /// The label of a planned item; `None` for a transition window.
    pub label: Option<Label>,
}

impl Plan {
    /// The timeline between output frames `from` and `to`: the planned items and, after them,
    /// the transition windows, each clipped to the range (blocks outside it left out).
    #[must_use]
    pub fn timeline(&self, from: usize, to: usize) -> Vec<TimelineBlock> {
        let clip = |start: usize, len: usize, label: Option<Label>| {
            let (a, b) = (start.max(from), (start + len).min(to));
            (a < b).then(|| TimelineBlock {
                start: a,
                len: b - a,
                label,
            })
        };
        self.items
            .iter()
            .filter_map(|it| clip(it.start, it.frames, Some(it.label.clone())))
            .chain(
                self.schedule
                    .transitions
                    .iter()
                    .filter_map(|t| clip(t.start, t.len, None)),
            )
            .collect()
    }

    /// The label owning output frame `k` ([`frame_label_clip`]), `None` past the end.
    #[must_use]
    pub fn label_at(&self, k: usize) -> Option<&Label> {
        let s = &self.schedule;
        s.frames
            .get(k)
            .map(frame_label_clip)
            .and_then(|c| s.clips.get(c))
            .map(|c| &c.label)
    }

    /// The plan's figures for a report.
    #[must_use]
    pub fn summary(&self) -> PlanSummary {
        PlanSummary {
            fps: self.schedule.fps,
            fps_assumed: self.fps_assumed,
            window_len: self.window_len,
            frames: self.schedule.len(),
            transitions: self.schedule.transitions.len(),
            loops: self.loops.clone(),
            shortened_windows: self.shortened_windows(),
        }
    }

    /// The windows shorter than [`Plan::window_len`] and why (a clip shorter than the window, a
    /// short duration, a loop point near the clip's ends, ...).
    #[must_use]
    pub fn shortened_windows(&self) -> Vec<ShortenedWindow> {
        self.windows
            .iter()
            .enumerate()
            .filter(|(_, w)| w.len < self.window_len)
            .map(|(k, w)| ShortenedWindow {
                window: k,
                clips: (self.segments[k].clip, self.segments[k + 1].clip),
                len: w.len,
                rule: w.rule,
            })
            .collect()
    }
}

/// The label clip owning output frame `recipe` (see the module docs): the incoming clip from
/// step `⌊L/2⌋` of a window on, the primary clip otherwise.
#[must_use]
pub fn frame_label_clip(recipe: &FrameRecipe) -> usize {
    match &recipe.transition {
        // τ = (k+1)/(L+1) ≥ ½  ⇔  2(k+1) ≥ L+1  ⇔  2(k+1) > L.
        Some(t) if 2 * (t.step + 1) > t.len => t.incoming.clip,
        _ => recipe.primary.clip,
    }
}

/// Dissolve progress `τ = (k + 1)/(L + 1)` at step `k` of a window of `L` frames.
#[must_use]
pub fn dissolve_progress(step: usize, len: usize) -> f64 {
    (step + 1) as f64 / (len + 1) as f64
}

/// Warp progress `3τ² − 2τ³` (smoothstep of the dissolve progress).
#[must_use]
pub fn warp_progress(step: usize, len: usize) -> f64 {
    let t = dissolve_progress(step, len);
    t * t * (3.0 - 2.0 * t)
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Kind {
    Once,
    Repeat(u32),
    Hold(usize),
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Spec {
    pub label: usize,
    pub kind: Kind,
    pub amount: Amount,
    pub request_index: Option<usize>,
}

impl Spec {
    pub(crate) fn cap(&self) -> Option<usize> {
        match self.kind {
            Kind::Hold(t) => Some(t),
            _ => None,
        }
    }
}

/// A duration item to lay out ([`Planner::layout_hold`]): the item, its `t` frames, where its
/// first play enters, its incoming window and the outgoing window after a given clip.
#[derive(Clone, Copy)]
struct Hold<'a> {
    spec: &'a Spec,
    item: usize,
    t: usize,
    entry: usize,
    l_in: usize,
    out_for: &'a dyn Fn(usize) -> (usize, WindowRule),
}

/// A laid-out item: its segments `(clip, entry, len)` and the windows between them.
struct Layout {
    segs: Vec<(usize, usize, usize)>,
    internal: Vec<(usize, WindowRule)>,
    /// Whether internal window `k` is a loop at a loop point.
    looped: Vec<bool>,
    out: (usize, WindowRule),
}

impl Layout {
    fn exit(&self) -> FrameRef {
        let &(clip, entry, len) = self.segs.last().expect("a layout has a segment");
        FrameRef {
            clip,
            frame: entry + len - 1,
        }
    }
}

/// Turns requests into schedules over one clip database.
pub struct Planner<'a> {
    db: &'a ClipDatabase,
    config: PlannerConfig,
    graph: MotionGraph,
    loopable: Vec<bool>,
    /// The loop point of each clip, chosen for the window `n` (see [`crate::loops`]).
    loops: Vec<Option<LoopPoint>>,
    cost: Box<dyn TransitionCost + 'a>,
}

impl std::fmt::Debug for Planner<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner")
            .field("config", &self.config)
            .field("graph", &self.graph)
            .finish_non_exhaustive()
    }
}

impl<'a> Planner<'a> {
    /// A planner over `db` with zero transition costs.
    #[must_use]
    pub fn new(db: &'a ClipDatabase, config: PlannerConfig) -> Self {
        let graph = MotionGraph::new(db, &config.forbidden);
        let loopable = graph
            .labels()
            .iter()
            .map(|l| config.loopable.contains(l))
            .collect();
        let n = config.window_len();
        let loops = (0..db.len())
            .map(|c| db.loops(c).and_then(|l| l.best(n)))
            .collect();
        Self {
            db,
            config,
            graph,
            loopable,
            loops,
            cost: Box::new(ZeroCost),
        }
    }

    /// Uses `cost` to rank transitions (a closure `Fn(FrameRef, FrameRef) -> f64` works).
    #[must_use]
    pub fn with_cost(mut self, cost: impl TransitionCost + 'a) -> Self {
        self.cost = Box::new(cost);
        self
    }

    /// The motion graph.
    #[must_use]
    pub fn graph(&self) -> &MotionGraph {
        &self.graph
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The database.
    #[must_use]
    pub fn database(&self) -> &ClipDatabase {
        self.db
    }

    /// Plans `request` and returns its schedule.
    ///
    /// # Errors
    /// See [`Planner::plan_detailed`].
    pub fn plan(&self, request: &Request) -> Result<Schedule> {
        Ok(self.plan_detailed(request)?.schedule)
    }

    /// Plans `request` and returns the schedule with its segments, windows and items.
    ///
    /// # Errors
    /// [`GraphError::EmptyRequest`], [`GraphError::UnknownLabel`], [`GraphError::Unreachable`],
    /// [`GraphError::DurationTooShort`], [`GraphError::DurationTooLong`],
    /// [`GraphError::CannotFit`], [`GraphError::InvalidConfig`].
    pub fn plan_detailed(&self, request: &Request) -> Result<Plan> {
        let b = self.build(request)?;
        Ok(self.render(&b))
    }

    pub(crate) fn build(&self, request: &Request) -> Result<Builder> {
        self.config.validate()?;
        let specs = self.expand(request, None)?;
        let mut b = Builder::default();
        let first = self.graph.clips_of(specs[0].label)[0];
        self.lay_out(&mut b, &specs, (first, 0), 0, 0)?;
        Ok(b)
    }

    pub(crate) fn rank_cost(&self, from: FrameRef, to: FrameRef) -> f64 {
        rank(self.cost.as_ref(), from, to)
    }

    pub(crate) fn window_n(&self) -> usize {
        self.config.window_len()
    }

    /// Resolves labels, durations and graph paths. `prev` is the label playing before.
    pub(crate) fn expand(&self, request: &Request, prev: Option<usize>) -> Result<Vec<Spec>> {
        if request.is_empty() {
            return Err(GraphError::EmptyRequest);
        }
        let mut specs: Vec<Spec> = Vec::new();
        let mut prev = prev;
        for (i, item) in request.items.iter().enumerate() {
            let Some(label) = self.graph.index(&item.label) else {
                return Err(GraphError::UnknownLabel {
                    item: i,
                    label: item.label.clone(),
                    known: self
                        .graph
                        .labels()
                        .iter()
                        .map(Label::as_str)
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            };
            if !self.graph.is_kept(label) {
                return Err(GraphError::Unreachable {
                    item: i,
                    from: prev
                        .map_or_else(|| item.label.clone(), |p| self.graph.labels()[p].clone()),
                    to: item.label.clone(),
                    reason: format!(
                        "'{}' is a dead end of the motion graph (outside its largest strongly connected part: {}); allow transitions into and out of it",
                        item.label,
                        self.graph.kept_names()
                    ),
                });
            }
            let kind = match item.amount {
                Amount::Once => Kind::Once,
                Amount::Repeat(n) => Kind::Repeat(n.max(1)),
                Amount::Frames(_) | Amount::Seconds(_) => {
                    let frames = match item.amount {
                        Amount::Frames(n) => n,
                        Amount::Seconds(s) if s.is_finite() && s > 0.0 => {
                            (s * self.config.frame_rate()).round() as usize
                        }
                        _ => 0,
                    };
                    if frames == 0 {
                        let seconds = match item.amount {
                            Amount::Seconds(s) => s,
                            _ => 0.0,
                        };
                        return Err(GraphError::DurationTooShort {
                            item: i,
                            label: item.label.clone(),
                            seconds,
                            frames,
                            fps: self.config.frame_rate(),
                        });
                    }
                    Kind::Hold(frames)
                }
            };
            if let Some(p) = prev {
                let Some(path) = self.graph.path(p, label) else {
                    return Err(GraphError::Unreachable {
                        item: i,
                        from: self.graph.labels()[p].clone(),
                        to: item.label.clone(),
                        reason: "no chain of allowed transitions leads there; remove entries from PlannerConfig::forbidden".into(),
                    });
                };
                for l in path {
                    specs.push(Spec {
                        label: l,
                        kind: Kind::Once,
                        amount: Amount::Once,
                        request_index: None,
                    });
                }
            }
            specs.push(Spec {
                label,
                kind,
                amount: item.amount,
                request_index: Some(i),
            });
            prev = Some(label);
        }
        Ok(specs)
    }

    fn clip_len(&self, clip: usize) -> usize {
        self.db.clips()[clip].len()
    }

    /// `L = min(n, ⌊N_out/2⌋, ⌊N_in/2⌋, T_out, T_in)` and why.
    pub(crate) fn window(
        &self,
        clip_out: usize,
        clip_in: usize,
        cap_out: Option<usize>,
        cap_in: Option<usize>,
    ) -> (usize, WindowRule) {
        let n = self.window_n();
        let base = n
            .min(self.clip_len(clip_out) / 2)
            .min(self.clip_len(clip_in) / 2);
        let capped = base
            .min(cap_out.unwrap_or(usize::MAX))
            .min(cap_in.unwrap_or(usize::MAX));
        let rule = if capped < base {
            WindowRule::DurationTooShort
        } else if base < n {
            WindowRule::ClipTooShort
        } else {
            WindowRule::Full
        };
        (capped, rule)
    }

    fn cost(&self, from: FrameRef, to_clip: usize, to_frame: usize) -> f64 {
        rank(
            self.cost.as_ref(),
            from,
            FrameRef {
                clip: to_clip,
                frame: to_frame,
            },
        )
    }

    /// The cheapest clip among `candidates` to follow `from` (ties: first in order).
    fn best_next(&self, from: FrameRef, candidates: impl Iterator<Item = usize>) -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for c in candidates {
            let v = self.cost(from, c, 0);
            if best.is_none_or(|(bv, _)| v < bv) {
                best = Some((v, c));
            }
        }
        best.map(|b| b.1)
    }

    /// The next play of an item's label after clip `x` (`used`: clips already played). A
    /// duration item of a label that is not loopable chains unused clips first; once all have
    /// played it loops ([`PlannerConfig::loop_to_fill`]): `x` itself when it has a loop point,
    /// the cheapest clip otherwise.
    fn next_play(&self, spec: &Spec, x: usize, used: &[usize]) -> Option<usize> {
        if !self.graph.allowed(spec.label, spec.label) {
            return None;
        }
        let last = FrameRef {
            clip: x,
            frame: self.clip_len(x) - 1,
        };
        let cands = self.graph.clips_of(spec.label).iter().copied();
        let chain = matches!(spec.kind, Kind::Hold(_)) && !self.loopable[spec.label];
        if !chain {
            return self.best_next(last, cands);
        }
        if let Some(c) = self.best_next(last, cands.clone().filter(|c| !used.contains(c))) {
            return Some(c);
        }
        if !self.config.loop_to_fill {
            return None;
        }
        if self.loops[x].is_some() {
            return Some(x);
        }
        self.best_next(last, cands)
    }

    /// The loop point of clip `clip` the planner uses, if it has one.
    #[must_use]
    pub fn loop_point(&self, clip: usize) -> Option<LoopPoint> {
        self.loops.get(clip).copied().flatten()
    }

    /// The window of a loop of `clip` at `p`: `min(n, max_window, cap)` and why.
    fn loop_window(&self, clip: usize, p: &LoopPoint, cap: Option<usize>) -> (usize, WindowRule) {
        let n = self.window_n();
        let room = self.db.loops(clip).map_or(0, |l| l.max_window(p));
        let base = n.min(room);
        let capped = base.min(cap.unwrap_or(usize::MAX));
        let rule = if capped < base {
            WindowRule::DurationTooShort
        } else if base < n {
            WindowRule::LoopPoint
        } else {
            WindowRule::Full
        };
        (capped, rule)
    }

    /// Lays out `specs`, the first starting with clip `first.0` at frame `first.1` after an
    /// incoming window of `l_in` frames, and appends them to `b`.
    pub(crate) fn lay_out(
        &self,
        b: &mut Builder,
        specs: &[Spec],
        first: (usize, usize),
        l_in: usize,
        item_offset: usize,
    ) -> Result<()> {
        let (mut clip, mut entry, mut l_in) = (first.0, first.1, l_in);
        for (i, spec) in specs.iter().enumerate() {
            let item = item_offset + i;
            let next = specs.get(i + 1);
            // The plays of this item, generated lazily (they do not depend on what follows).
            let mut plays = vec![clip];
            let layout = match next {
                None => self.layout_item(spec, item, &mut plays, entry, l_in, None)?,
                Some(nspec) => {
                    let mut best: Option<(f64, usize, Layout)> = None;
                    for &y in self.graph.clips_of(nspec.label) {
                        let lay = self.layout_item(
                            spec,
                            item,
                            &mut plays,
                            entry,
                            l_in,
                            Some((y, nspec)),
                        )?;
                        let v = self.cost(lay.exit(), y, 0);
                        if best.as_ref().is_none_or(|(bv, _, _)| v < *bv) {
                            best = Some((v, y, lay));
                        }
                    }
                    let (_, y, lay) = best.expect("a kept label has clips");
                    clip = y;
                    lay
                }
            };
            b.push_item(self.graph.labels()[spec.label].clone(), spec);
            for (k, &(c, e, len)) in layout.segs.iter().enumerate() {
                b.segs.push((c, e, len, item));
                if k + 1 < layout.segs.len() {
                    b.wins.push(layout.internal[k]);
                    b.looped.push(layout.looped[k]);
                }
            }
            if next.is_some() {
                b.wins.push(layout.out);
                b.looped.push(false);
            }
            entry = 0;
            l_in = layout.out.0;
        }
        Ok(())
    }

    /// Lays out one item; `next` is the following item's first clip.
    fn layout_item(
        &self,
        spec: &Spec,
        item: usize,
        plays: &mut Vec<usize>,
        entry: usize,
        l_in: usize,
        next: Option<(usize, &Spec)>,
    ) -> Result<Layout> {
        let cap = spec.cap();
        let out_for = |x: usize| match next {
            Some((y, ns)) => self.window(x, y, cap, ns.cap()),
            None => (0, WindowRule::Full),
        };
        let label = || self.graph.labels()[spec.label].clone();
        match spec.kind {
            Kind::Once | Kind::Repeat(_) => {
                let n = match spec.kind {
                    Kind::Repeat(n) => n as usize,
                    _ => 1,
                };
                while plays.len() < n {
                    let x = *plays.last().expect("non-empty");
                    let Some(z) = self.next_play(spec, x, plays) else {
                        return Err(GraphError::Unreachable {
                            item,
                            from: label(),
                            to: label(),
                            reason: "transitions of the label onto itself are forbidden, so it cannot repeat".into(),
                        });
                    };
                    plays.push(z);
                }
                let mut segs = Vec::with_capacity(n);
                let mut internal = Vec::with_capacity(n.saturating_sub(1));
                for k in 0..n {
                    let e = if k == 0 { entry } else { 0 };
                    segs.push((plays[k], e, self.clip_len(plays[k]) - e));
                    if k + 1 < n {
                        internal.push(self.window(plays[k], plays[k + 1], None, None));
                    }
                }
                let mut out = out_for(plays[n - 1]);
                // A late entry (re-planning) can leave the last segment short of its windows.
                let w_in = if n == 1 { l_in } else { internal[n - 2].0 };
                let room = segs[n - 1].2.saturating_sub(w_in);
                if out.0 > room {
                    out = (room, WindowRule::LiveCut);
                }
                Ok(Layout {
                    segs,
                    looped: vec![false; internal.len()],
                    internal,
                    out,
                })
            }
            Kind::Hold(t) => {
                // In phase at the clips' loop points first; where those cannot hold the duration
                // with the windows around it, plain end-to-start loops (which can shorten every
                // window) rather than no plan.
                let first = plays.clone();
                let hold = Hold {
                    spec,
                    item,
                    t,
                    entry,
                    l_in,
                    out_for: &out_for,
                };
                match self.layout_hold(&hold, plays, true) {
                    Err(GraphError::CannotFit { .. }) => {
                        *plays = first;
                        self.layout_hold(&hold, plays, false)
                    }
                    laid => laid,
                }
            }
        }
    }

    /// Lays out a duration item of `t` frames. Plays are whole clips except the last, which
    /// leaves mid-clip where the duration ends; a play that loops its clip at a loop point
    /// ([`crate::loops`]) ends and the next one starts at the in-phase frames of that loop, and
    /// is never cut shorter (a shorter loop window keeps it in phase instead). Without
    /// `at_loop_points`, a clip that repeats jumps from its end to its start.
    fn layout_hold(
        &self,
        hold: &Hold<'_>,
        plays: &mut Vec<usize>,
        at_loop_points: bool,
    ) -> Result<Layout> {
        let Hold {
            spec,
            item,
            t,
            entry,
            l_in,
            out_for,
        } = *hold;
        let cap = Some(t);
        // `looped[k]`: the loop point of the window after play k, when play k + 1 repeats the
        // clip and play k reaches the point after its incoming window (decided as each window
        // is added; shortening windows later keeps that true).
        let mut looped: Vec<Option<LoopPoint>> = Vec::new();
        // Source frames play k may use, given the windows so far and m plays in all.
        let range = |plays: &[usize],
                     internal: &[(usize, WindowRule)],
                     looped: &[Option<LoopPoint>],
                     k: usize,
                     m: usize| {
            let start = match k {
                0 => entry,
                _ => looped[k - 1].map_or(0, |p| p.to - internal[k - 1].0 / 2),
            };
            let end = match looped.get(k).copied().flatten() {
                Some(p) if k + 1 < m => p.from + internal[k].0.div_ceil(2),
                _ => self.clip_len(plays[k]),
            };
            start..end
        };
        // Find the fewest plays m whose frames can hold the target.
        let mut internal: Vec<(usize, WindowRule)> = Vec::new();
        let mut m = 1;
        let (out, target) = loop {
            let out = out_for(plays[m - 1]);
            let w_sum: usize = internal.iter().map(|w| w.0).sum();
            let target = t + l_in / 2 + out.0.div_ceil(2) + w_sum;
            let hi_sum: usize = (0..m)
                .map(|k| range(plays, &internal, &looped, k, m).len())
                .sum();
            if hi_sum >= target {
                break (out, target);
            }
            if plays.len() <= m {
                let x = plays[m - 1];
                match self.next_play(spec, x, plays) {
                    Some(z) => plays.push(z),
                    None => {
                        let available = hi_sum.saturating_sub(w_sum + l_in / 2 + out.0.div_ceil(2));
                        return Err(GraphError::DurationTooLong {
                            item,
                            label: self.graph.labels()[spec.label].clone(),
                            requested: t,
                            available,
                        });
                    }
                }
            }
            let k = m - 1;
            let start = range(plays, &internal, &looped, k, m).start;
            let w_in = if k == 0 { l_in } else { internal[k - 1].0 };
            let point = self.loops[plays[k]]
                .filter(|_| at_loop_points)
                .filter(|p| plays[k + 1] == plays[k] && start <= p.to && start + w_in <= p.from);
            let w = match point {
                Some(p) => self.loop_window(plays[k], &p, cap),
                None => self.window(plays[k], plays[k + 1], cap, cap),
            };
            internal.push(w);
            looped.push(point);
            m += 1;
        };
        let rigid = |k: usize| k + 1 < m && looped[k].is_some();
        let mut target = target;
        // Frames a play ending at a loop point may give (moving its exit before the point, a
        // phase error of as many frames in that loop window) before windows are shortened.
        let mut phase_cap = MAX_PHASE_ERROR;
        loop {
            let ranges: Vec<std::ops::Range<usize>> = (0..m)
                .map(|k| range(plays, &internal, &looped, k, m))
                .collect();
            let hi = |k: usize| ranges[k].len();
            // Lengths: all plays full except the last, which takes the rest.
            let mut lens: Vec<usize> = (0..m).map(hi).collect();
            let before: usize = lens[..m - 1].iter().sum();
            let lo = |k: usize, internal: &[(usize, WindowRule)]| {
                let w_in = if k == 0 { l_in } else { internal[k - 1].0 };
                let w_out = if k + 1 == m { out.0 } else { internal[k].0 };
                w_in + w_out
            };
            // The last play takes the rest, but at least its two windows; what that puts over
            // the target comes out of the earlier plays below. The full earlier plays alone can
            // exceed the target when the last play's outgoing window is shorter than the one
            // before it (e.g. a one-frame clip last).
            lens[m - 1] = target.saturating_sub(before).max(lo(m - 1, &internal));
            let mut deficit = before + lens[m - 1] - target;
            // Plays that do not loop give first, the latest first.
            for k in (0..m - 1).rev().filter(|&k| !rigid(k)) {
                if deficit == 0 {
                    break;
                }
                let give = deficit.min(lens[k].saturating_sub(lo(k, &internal)));
                lens[k] -= give;
                deficit -= give;
            }
            // Then loops, a frame each in turn from the latest, at most `phase_cap` each.
            let mut given = vec![0usize; m];
            while deficit > 0 {
                let mut gave = false;
                for k in (0..m - 1).rev().filter(|&k| rigid(k)) {
                    if deficit > 0 && given[k] < phase_cap && lens[k] > lo(k, &internal) {
                        lens[k] -= 1;
                        given[k] += 1;
                        deficit -= 1;
                        gave = true;
                    }
                }
                if !gave {
                    break;
                }
            }
            let held = (0..m).all(|k| lens[k] >= lo(k, &internal));
            if deficit == 0 && held {
                if (0..m).any(|k| lens[k] > hi(k)) {
                    // Only a late entry (re-planning) can leave a clip too short here.
                    return Err(GraphError::CannotFit {
                        item,
                        label: self.graph.labels()[spec.label].clone(),
                        frames: t,
                    });
                }
                let segs = (0..m)
                    .map(|k| (plays[k], ranges[k].start, lens[k]))
                    .collect();
                return Ok(Layout {
                    segs,
                    looped: (0..m - 1).map(rigid).collect(),
                    internal,
                    out,
                });
            }
            // Shorten the longest window inside the item (the last of equals), one frame at a
            // time, so that several loops share the shortening.
            let longest = internal
                .iter()
                .enumerate()
                .filter(|(_, w)| w.0 > 0)
                .max_by_key(|&(k, w)| (w.0, k))
                .map(|(k, _)| k);
            if let Some(w) = longest.map(|k| &mut internal[k]) {
                w.0 -= 1;
                w.1 = WindowRule::LoopFit;
                target -= 1;
            } else if phase_cap < usize::MAX && (0..m).any(rigid) {
                phase_cap = usize::MAX;
            } else {
                return Err(GraphError::CannotFit {
                    item,
                    label: self.graph.labels()[spec.label].clone(),
                    frames: t,
                });
            }
        }
    }

    /// Builds the schedule from segments and windows.
    pub(crate) fn render(&self, b: &Builder) -> Plan {
        let n = self.window_n();
        let mut segments = Vec::with_capacity(b.segs.len());
        let mut t = 0usize;
        for (k, &(clip, entry, len, item)) in b.segs.iter().enumerate() {
            segments.push(Segment {
                clip,
                entry,
                len,
                item,
                start: t,
            });
            let w_out = b.wins.get(k).map_or(0, |w| w.0);
            t += len - w_out;
        }
        let total = t;
        let mut frames = Vec::with_capacity(total);
        let mut transitions = Vec::new();
        let mut windows = Vec::with_capacity(b.wins.len());
        for (k, s) in segments.iter().enumerate() {
            let w_in = if k == 0 { 0 } else { b.wins[k - 1].0 };
            let w_out = b.wins.get(k).map_or(0, |w| w.0);
            debug_assert!(w_in + w_out <= s.len, "windows of a segment overlap");
            for o in w_in..s.len - w_out {
                frames.push(FrameRecipe {
                    primary: FrameRef {
                        clip: s.clip,
                        frame: s.entry + o,
                    },
                    transition: None,
                });
            }
            if let Some(&(len, rule)) = b.wins.get(k) {
                let next = &segments[k + 1];
                // A loop at a loop point registers the two frames its middle step shows.
                let looped = b.looped.get(k).copied().unwrap_or(false);
                // A window of no frames has no transition (and its segment may be empty, so its
                // last frame is not asked for).
                let index = if len > 0 {
                    let (from, to) = if looped {
                        (s.entry + s.len - len + len / 2, next.entry + len / 2)
                    } else {
                        (s.entry + s.len - 1, next.entry)
                    };
                    let index = transitions.len();
                    transitions.push(Transition {
                        from: FrameRef {
                            clip: s.clip,
                            frame: from,
                        },
                        to: FrameRef {
                            clip: next.clip,
                            frame: to,
                        },
                        start: s.start + s.len - len,
                        len,
                        shortened: len < n,
                    });
                    for step in 0..len {
                        frames.push(FrameRecipe {
                            primary: FrameRef {
                                clip: s.clip,
                                frame: s.entry + s.len - len + step,
                            },
                            transition: Some(TransitionStep {
                                transition_index: index,
                                incoming: FrameRef {
                                    clip: next.clip,
                                    frame: next.entry + step,
                                },
                                step,
                                len,
                                warp_progress: warp_progress(step, len),
                                dissolve_progress: dissolve_progress(step, len),
                            }),
                        });
                    }
                    Some(index)
                } else {
                    None
                };
                windows.push(Window {
                    len,
                    rule,
                    transition: index,
                    looped,
                });
            }
        }
        // Items: from the middle of the incoming window to the middle of the outgoing one.
        let mut items = b.items.clone();
        for it in items.iter_mut() {
            let s = &segments[it.start];
            let w_in = if it.start == 0 {
                0
            } else {
                b.wins[it.start - 1].0
            };
            it.start = s.start + w_in / 2;
        }
        for i in 0..items.len() {
            let end = items.get(i + 1).map_or(total, |n| n.start);
            items[i].frames = end - items[i].start;
        }
        Plan {
            schedule: Schedule {
                fps: self.config.frame_rate(),
                clips: self.db.scheduled_clips(),
                frames,
                transitions,
            },
            loops: self.loop_reports(&segments, &windows),
            items,
            segments,
            windows,
            window_len: n,
            fps_assumed: self.config.fps.is_none(),
        }
    }

    /// Per clip looped at its loop point: the loop's figures.
    fn loop_reports(&self, segments: &[Segment], windows: &[Window]) -> Vec<LoopReport> {
        let mut out: Vec<LoopReport> = Vec::new();
        for (k, w) in windows.iter().enumerate().filter(|(_, w)| w.looped) {
            let s = &segments[k];
            let clip = s.clip;
            let (Some(point), Some(loops)) = (self.loops[clip], self.db.loops(clip)) else {
                continue;
            };
            // Frames the exit was moved before the point (see `layout_hold`).
            let phase_error = (point.from + w.len.div_ceil(2)).saturating_sub(s.entry + s.len);
            match out.iter_mut().find(|r| r.clip == clip) {
                Some(r) => {
                    r.loops += 1;
                    r.min_window = r.min_window.min(w.len);
                    r.max_phase_error = r.max_phase_error.max(phase_error);
                }
                None => out.push(LoopReport {
                    clip,
                    label: self.db.clips()[clip].label().clone(),
                    point,
                    loops: 1,
                    min_window: w.len,
                    max_phase_error: phase_error,
                    frame_change: loops.frame_change,
                    jump_ratio: loops.jump_ratio(&point),
                }),
            }
        }
        out.sort_by_key(|r| r.clip);
        out
    }
}

/// Segments `(clip, entry, len, item)`, windows and items under construction. Item `start`
/// holds the index of its first segment until [`Planner::render`] turns it into a frame.
#[derive(Debug, Default, Clone)]
pub(crate) struct Builder {
    pub segs: Vec<(usize, usize, usize, usize)>,
    pub wins: Vec<(usize, WindowRule)>,
    /// `looped[k]`: window `k` is a loop at a loop point.
    pub looped: Vec<bool>,
    pub items: Vec<PlannedItem>,
}

impl Builder {
    fn push_item(&mut self, label: Label, spec: &Spec) {
        let target = match spec.kind {
            Kind::Hold(t) => Some(t),
            _ => None,
        };
        self.items.push(PlannedItem {
            label,
            amount: spec.amount,
            request_index: spec.request_index,
            target,
            start: self.segs.len(),
            frames: 0,
            interrupted: false,
        });
    }
}
