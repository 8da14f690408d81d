//! Live re-planning: replace the future of a playing schedule without breaking the transition
//! in progress.
//!
//! [`LivePlan::replan`] at output frame `k` keeps every recipe before `k`; when `k` lies inside a
//! transition window it also keeps the rest of that window. From there the clip playing
//! continues and leaves as early as it can: a window of `L = min(n, ⌊N_out/2⌋, ⌊N_in/2⌋, T_in)`
//! frames starts right at the kept boundary (capped by the frames left in the clip,
//! [`crate::WindowRule::LiveCut`]). When the database holds mid-clip jumps
//! ([`crate::ClipDatabase::add_jumps_from_candidates`]) out of the current clip into the new
//! label, exiting within [`LiveConfig::jump_horizon`] frames, the cheapest of them is taken
//! instead (ties: earliest exit, then clip order), entering the new clip at the jump's frame:
//! "start laughing while talking". If the new label cannot follow the current one directly,
//! the graph path is inserted as in offline planning.

use facecore::schedule::{FrameRecipe, FrameRef, Schedule};
use serde::{Deserialize, Serialize};

use crate::clips::Jump;
use crate::error::{GraphError, Result};
use crate::planner::{Builder, Plan, Planner, WindowRule};
use crate::request::Request;

/// Settings of live re-planning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveConfig {
    /// Use a registered jump when its exit lies at most this many output frames after the kept
    /// boundary; `None` never uses jumps. Default: twice the window `n`.
    pub jump_horizon: Option<usize>,
}

impl Default for LiveConfig {
    fn default() -> Self {
        Self {
            jump_horizon: Some(2 * crate::planner::PAPER_WINDOW_FRAMES),
        }
    }
}

/// What a re-planning changed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplanReport {
    /// Recipes `0..kept_until` are those of the previous schedule.
    pub kept_until: usize,
    /// The outgoing frame where the playing clip is left (`Transition::from`).
    pub exit: FrameRef,
    /// The first frame of the new request (`Transition::to`).
    pub entry: FrameRef,
    /// The jump used, if any.
    pub jump: Option<Jump>,
}

/// A plan that can be re-planned while it plays.
#[derive(Debug)]
pub struct LivePlan<'p, 'a> {
    planner: &'p Planner<'a>,
    config: LiveConfig,
    builder: Builder,
    plan: Plan,
}

impl<'p, 'a> LivePlan<'p, 'a> {
    /// Plans `request` with `planner`.
    ///
    /// # Errors
    /// As [`Planner::plan_detailed`].
    pub fn new(planner: &'p Planner<'a>, request: &Request, config: LiveConfig) -> Result<Self> {
        let builder = planner.build(request)?;
        let plan = planner.render(&builder);
        Ok(Self {
            planner,
            config,
            builder,
            plan,
        })
    }

    /// The current plan.
    #[must_use]
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The current schedule.
    #[must_use]
    pub fn schedule(&self) -> &Schedule {
        &self.plan.schedule
    }

    /// The recipe of output frame `k` (constant time).
    #[must_use]
    pub fn recipe(&self, k: usize) -> Option<&FrameRecipe> {
        self.plan.schedule.frames.get(k)
    }

    /// Replaces everything after output frame `at` (and after the window `at` lies in) by
    /// `request`. `at` may equal the schedule's length (append after the end).
    ///
    /// # Errors
    /// [`GraphError::ReplanOutOfRange`] past the end; the planning errors of
    /// [`Planner::plan_detailed`]. On error the plan is unchanged.
    pub fn replan(&mut self, at: usize, request: &Request) -> Result<ReplanReport> {
        let planner = self.planner;
        let frames = &self.plan.schedule.frames;
        if at > frames.len() {
            return Err(GraphError::ReplanOutOfRange {
                at,
                len: frames.len(),
            });
        }
        let keep_end = match frames.get(at).and_then(|r| r.transition.as_ref()) {
            Some(ts) => at - ts.step + ts.len,
            None => at,
        };
        let segs = &self.plan.segments;
        let w_in = |k: usize| {
            if k == 0 {
                0
            } else {
                self.plan.windows[k - 1].len
            }
        };
        let k = (0..segs.len())
            .rev()
            .find(|&k| segs[k].start + w_in(k) <= keep_end)
            .unwrap_or(0);
        let seg = segs[k];
        let x = seg.clip;
        let n_x = planner.database().clips()[x].len();
        let o = keep_end - seg.start;
        let f = seg.entry + o;
        let remaining = n_x - f;
        let cur_label = planner
            .graph()
            .index(&self.plan.items[seg.item].label)
            .unwrap_or(0);
        let specs = planner.expand(request, Some(cur_label))?;
        let first = &specs[0];
        let cap_in = first.cap();

        // Candidates: (cost, exit length ℓ', clip, entry, L, rule, jump). Jumps within the
        // horizon come first (cheapest, then earliest), then leaving right away into each clip of
        // the new label (cheapest, then clip order); the first that can be laid out is taken.
        type Cand = (f64, usize, usize, usize, usize, WindowRule, Option<Jump>);
        let order = |a: &Cand, b: &Cand| {
            a.0.total_cmp(&b.0)
                .then((a.1, a.2, a.3).cmp(&(b.1, b.2, b.3)))
        };
        let mut jumps: Vec<Cand> = Vec::new();
        if let Some(h) = self.config.jump_horizon {
            for j in planner.database().jumps() {
                let y = j.to.clip;
                let n_y = planner.database().clips()[y].len();
                let label_ok = planner.graph().index(planner.database().clips()[y].label())
                    == Some(first.label);
                if j.from.clip != x || !label_ok || j.from.frame < f || j.from.frame - f > h {
                    continue;
                }
                let (mut l, mut rule) = planner.window(x, y, None, cap_in);
                let room = (j.from.frame - f + 1).min(n_y - j.to.frame);
                if l > room {
                    l = room;
                    rule = WindowRule::LiveCut;
                }
                let exit_len = o + (j.from.frame - f) + 1;
                jumps.push((j.cost, exit_len, y, j.to.frame, l, rule, Some(*j)));
            }
        }
        jumps.sort_by(order);
        let mut cuts: Vec<Cand> = Vec::new();
        for &y in planner.graph().clips_of(first.label) {
            let (mut l, mut rule) = planner.window(x, y, None, cap_in);
            if l > remaining {
                l = remaining;
                rule = WindowRule::LiveCut;
            }
            let exit_len = (o + l).max(1);
            let from = FrameRef {
                clip: x,
                frame: seg.entry + exit_len - 1,
            };
            let cost = planner.rank_cost(from, FrameRef { clip: y, frame: 0 });
            cuts.push((cost, exit_len, y, 0, l, rule, None));
        }
        cuts.sort_by(order);
        let mut last_err = GraphError::EmptyRequest;
        for (_, exit_len, y, entry, l, rule, jump) in jumps.into_iter().chain(cuts) {
            let mut b = self.builder.clone();
            b.segs.truncate(k + 1);
            b.segs[k].2 = exit_len;
            b.wins.truncate(k);
            b.wins.push((l, rule));
            b.looped.truncate(k);
            b.looped.push(false);
            b.items.truncate(seg.item + 1);
            if let Some(it) = b.items.last_mut() {
                it.interrupted = true;
            }
            let offset = b.items.len();
            if let Err(e) = planner.lay_out(&mut b, &specs, (y, entry), l, offset) {
                last_err = e;
                continue;
            }
            let plan = planner.render(&b);
            debug_assert!(
                plan.schedule.frames[..keep_end] == self.plan.schedule.frames[..keep_end]
            );
            self.builder = b;
            self.plan = plan;
            return Ok(ReplanReport {
                kept_until: keep_end,
                exit: FrameRef {
                    clip: x,
                    frame: seg.entry + exit_len - 1,
                },
                entry: FrameRef {
                    clip: y,
                    frame: entry,
                },
                jump,
            });
        }
        Err(last_err)
    }
}
