//! Loop points of a clip: where a clip can jump back onto itself so that a request longer than
//! the clip plays on without a visible seam.
//!
//! A loop point `(from, to)` pairs a late frame `a = from` with an early frame `b = to` whose
//! neighbourhoods look alike frame by frame: the filtered distance
//! `D'(a, b) = Σₖ wₖ D(a+k, b+k)` of [`crate::transition_points()`] is a local minimum, with
//! `a − b ≥` [`crate::TransitionPointConfig::min_jump`] (the loop's *period*: each loop adds
//! `a − b` output frames).
//!
//! # In phase
//! The planner lays a loop window of `L` frames so that frame `a` of the outgoing play and
//! frame `b` of the incoming play are shown together at the window's middle step `⌊L/2⌋`:
//! the outgoing play ends at `a + ⌈L/2⌉ − 1`, the incoming one starts at `b − ⌊L/2⌋`, and at
//! every step the two frames blended are `(a + d, b + d)`, both moving in step. The
//! registration pair of the window ([`facecore::Transition::from`] / `to`) is `(a, b)`: both
//! frames come from one take, so they need (almost) no warp. Such a window fits when
//! `L ≤ min(2(N − a), 2b + 1, a − b)` for a clip of `N` frames ([`ClipLoops::max_window`]);
//! the planner shortens it to that. Each loop adds exactly `a − b` output frames whatever `L`,
//! so a duration may fall between two numbers of loops; the planner then ends a few loops up to
//! [`crate::planner::MAX_PHASE_ERROR`] frames early (their two frames are that many frames out
//! of phase, like a skipped frame) before it shortens loop windows, and the plan's
//! [`crate::LoopReport::max_phase_error`] says by how much.
//!
//! # Choice
//! A loop whose filtered cost is at most [`LoopConfig::accept`] times the clip's own
//! frame-to-frame change (the mean of `D(k, k+1)`) is acceptable: dissolved in phase, its jump
//! changes the picture per frame about as much as the clip's own motion.
//! Among those the planner takes the one that holds the longest window (up to its `n`), then the
//! longest period (repetition is least visible), then the cheapest; when none is acceptable, the
//! cheapest of all (ties: longer period).

use facecore::clip::TextureClip;
use serde::{Deserialize, Serialize};

use crate::clips::ClipDatabase;
use crate::distances::{CacheStatus, ClipDistances, DistanceConfig};
use crate::error::Result;
use crate::transition_points::{Threshold, TransitionPointConfig, transition_points};

/// Settings of the loop-point search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopConfig {
    /// The search: filter, neighbourhood and the shortest period (`min_jump`, 10 frames). Its
    /// threshold is [`Threshold::Absolute`]`(f64::MAX)` by default: every local minimum is a
    /// candidate, so every clip long enough gets a loop, good or not; the report says how good.
    pub points: TransitionPointConfig,
    /// A loop is acceptable when its cost is at most `accept ×` the clip's frame-to-frame change
    /// (4.0: the window's fast regions dissolve in about 4 frames (paper §5.2), so such a jump
    /// spread over them changes about as much per frame as the clip itself).
    pub accept: f64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            points: TransitionPointConfig {
                min_jump: 10,
                threshold: Threshold::Absolute(f64::MAX),
                backward_only: true,
                ..TransitionPointConfig::default()
            },
            accept: 4.0,
        }
    }
}

/// A loop of a clip from its frame `from` back to its frame `to` (`from > to`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopPoint {
    /// The late frame `a`.
    pub from: usize,
    /// The early frame `b`, shown together with `a` in the window's middle.
    pub to: usize,
    /// The filtered distance `D'(a, b)` it was chosen by.
    pub cost: f64,
    /// The plain distance `D(a, b)`: the jump the window has to hide.
    pub jump: f64,
}

impl LoopPoint {
    /// The period `a − b`: output frames added by one loop.
    #[must_use]
    pub fn period(&self) -> usize {
        self.from - self.to
    }
}

/// The loop candidates of one clip and its own frame-to-frame change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipLoops {
    /// Frames `N` of the clip.
    pub frames: usize,
    /// Mean of `D(k, k+1)`: the clip's own change per frame, the scale a jump is judged by.
    pub frame_change: f64,
    /// Candidates sorted by `(from, to)`.
    pub candidates: Vec<LoopPoint>,
    /// `accept` of the [`LoopConfig`] they were found with.
    pub accept: f64,
}

impl ClipLoops {
    /// Finds the loop candidates of a clip from its distance matrix.
    ///
    /// # Errors
    /// [`crate::GraphError::DistanceMatrix`] for a malformed matrix (cannot happen for a
    /// [`ClipDistances`]).
    pub fn from_distances(d: &ClipDistances, config: &LoopConfig) -> Result<Self> {
        let n = d.frames();
        let candidates = transition_points(d.values(), n, &config.points)?
            .into_iter()
            .filter(|c| c.from > c.to)
            .map(|c| LoopPoint {
                from: c.from,
                to: c.to,
                cost: c.cost,
                jump: f64::from(d.at(c.from, c.to)),
            })
            .collect();
        Ok(Self {
            frames: n,
            frame_change: d.consecutive_mean(),
            candidates,
            accept: config.accept,
        })
    }

    /// The longest loop window `min(2(N − a), 2b + 1, a − b)` that keeps `p` in phase.
    #[must_use]
    pub fn max_window(&self, p: &LoopPoint) -> usize {
        (2 * (self.frames - p.from.min(self.frames)))
            .min(2 * p.to + 1)
            .min(p.period())
    }

    /// The loop the planner uses with a window of `n` frames (see the module docs), `None` when
    /// the clip has no candidate.
    #[must_use]
    pub fn best(&self, n: usize) -> Option<LoopPoint> {
        let ok = |p: &LoopPoint| p.cost <= self.accept * self.frame_change;
        let acceptable: Vec<&LoopPoint> = self.candidates.iter().filter(|p| ok(p)).collect();
        if acceptable.is_empty() {
            return self
                .candidates
                .iter()
                .min_by(|a, b| a.cost.total_cmp(&b.cost).then(b.period().cmp(&a.period())))
                .copied();
        }
        acceptable
            .into_iter()
            .min_by(|a, b| {
                let wa = self.max_window(a).min(n);
                let wb = self.max_window(b).min(n);
                wb.cmp(&wa)
                    .then(b.period().cmp(&a.period()))
                    .then(a.cost.total_cmp(&b.cost))
            })
            .copied()
    }

    /// `jump / frame_change` of `p`: how much more a loop jumps than the clip moves per frame
    /// (NaN for a still clip).
    #[must_use]
    pub fn jump_ratio(&self, p: &LoopPoint) -> f64 {
        if self.frame_change > 0.0 {
            p.jump / self.frame_change
        } else {
            f64::NAN
        }
    }
}

impl ClipDatabase {
    /// Gives each clip `(index, frames)` of `clips` its loop points, from its distance matrix
    /// read from the cache in the clip's folder or computed and cached
    /// ([`ClipDistances::cached`]). Returns what each cache lookup did, in order.
    ///
    /// # Errors
    /// As [`ClipDistances::cached`] and [`ClipDatabase::set_loops`] (a clip whose frame count
    /// differs from its span's).
    pub fn set_loops_from_clips<'c>(
        &mut self,
        clips: impl IntoIterator<Item = (usize, &'c TextureClip)>,
        distances: &DistanceConfig,
        config: &LoopConfig,
    ) -> Result<Vec<CacheStatus>> {
        let mut statuses = Vec::new();
        for (index, clip) in clips {
            let (d, status) = ClipDistances::cached(clip, distances)?;
            self.set_loops(index, ClipLoops::from_distances(&d, config)?)?;
            statuses.push(status);
        }
        Ok(statuses)
    }
}
