//! Sequencing of video-based facial re-animation (Paier et al. 2015, §5): from expression
//! labels to a frame-exact playback schedule.
//!
//! `facegraph` validates a clip database (`label first last` per source sequence), reads a
//! request such as `neutral:1.5s smile talk:3s neutral`, walks the motion graph of expression
//! labels (shortest paths, dead ends pruned) and lays clips out with loops, chains and
//! transition windows so every requested duration is met exactly. The result is a
//! [`facecore::Schedule`]: for every output frame the source clip frame and, inside a window,
//! the incoming frame with warp and dissolve progress, which `faceblend` executes and a game
//! engine can play from JSON. Beyond the paper it finds transition points inside clips from a
//! frame-distance matrix ([`transition_points()`], video textures), loops a clip at its best
//! loop point so that any duration comes from any clip ([`loops`]), and re-plans while playing
//! ([`LivePlan`]).
//!
//! Pipeline: annotations + request → **facegraph** → `Schedule` → faceblend → renderer.
//! facegraph looks at images only to compare downsampled frames ([`ClipDistances`]); transition
//! costs come as data ([`TransitionCost`]).
//!
//! # Example
//! ```
//! use facegraph::{ClipDatabase, Planner, PlannerConfig, Request};
//! let text = "# label first last\n\
//!             neutral 0 199\n\
//!             smile 200 319\n\
//!             talk 320 499\n\
//!             surprise 500 579\n";
//! let db = ClipDatabase::from_annotations_text(text, 600)?;
//! let request = Request::parse("neutral:1s smile talk:2s surprise neutral:1s")?;
//! let planner = Planner::new(&db, PlannerConfig::at_fps(30.0));
//! let plan = planner.plan_detailed(&request)?;
//! // `neutral:1s` owns exactly 30 output frames at 30 fps, `talk:2s` exactly 60.
//! assert_eq!(plan.items[0].frames, 30);
//! assert_eq!(plan.items[2].frames, 60);
//! // The default window, 60 frames at 59 fps, scales to round(60 · 30 / 59) = 31 frames.
//! assert_eq!(plan.window_len, 31);
//! let schedule = planner.plan(&request)?;
//! assert_eq!(schedule, plan.schedule);
//! let json = serde_json::to_string(&schedule).expect("a schedule serialises");
//! # Ok::<(), facegraph::GraphError>(())
//! ```
//!
//! # Conventions
//! - Clip frames in a [`facecore::FrameRef`] are 0-based within the clip (source frame
//!   `span.first + frame`); clip indices are database order, which is also
//!   [`facecore::Schedule::clips`] order.
//! - The transition model, the window length rule, the progress formulas and what "a label's
//!   duration" means are defined once in [`planner`]; the request grammar in [`request`].
//! - Costs only rank (lower is better, ties by clip order); the graph decides what is allowed.
//! - Everything is deterministic: the same request over the same database gives the same
//!   schedule.
//!
//! # Features
//! - `rayon` (default): parallel transition-point search and frame distances; results are
//!   identical without it.
#![deny(missing_docs)]
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod clips;
pub mod cost;
pub mod distances;
pub mod error;
pub mod graph;
pub mod live;
pub mod loops;
pub mod planner;
pub mod request;
pub mod sequencer;
pub mod transition_points;

pub use clips::{Clip, ClipDatabase, Jump};
pub use cost::{ClipCostMatrix, TransitionCost, ZeroCost};
pub use distances::{CacheStatus, ClipDistances, DistanceConfig};
pub use error::{GraphError, Result};
/// The `facecore` this crate is built on, and its `nalgebra` and `ndarray`: use these paths
/// (`facegraph::ndarray::Array2`, …) rather than adding your own versions, so the types match.
pub use facecore;
pub use facecore::{nalgebra, ndarray};
pub use graph::MotionGraph;
pub use live::{LiveConfig, LivePlan, ReplanReport};
pub use loops::{ClipLoops, LoopConfig, LoopPoint};
pub use planner::{
    LoopReport, MAX_FPS, MAX_WINDOW_S, Plan, PlanSummary, PlannedItem, Planner, PlannerConfig,
    Segment, ShortenedWindow, TimelineBlock, Window, WindowRule,
};
pub use request::{Amount, Request, RequestItem};
pub use sequencer::{EXTEND_MARGIN_S, REST_HOLD_S, Sequencer};
pub use transition_points::{
    Threshold, TransitionCandidate, TransitionPointConfig, transition_points,
};
