//! What plays next: the user's clicks, queue and typed requests turned into live re-plans of one
//! schedule (facegraph's [`LivePlan`]).
//!
//! The schedule always ends in a *rest* tail: the first loopable label of the planner (`neutral`,
//! `idle`) held for [`REST_HOLD_S`] seconds, so the head never runs out of frames. A click plays
//! its label next: everything after the play head is re-planned as `label rest`, leaving the clip
//! playing through a transition window that starts within one window (a window in progress is
//! kept whole, see [`LivePlan::replan`]). A shift-click queues its label: the rest tail is
//! replaced by `queued… label rest` from where the tail starts. When the head comes within
//! [`EXTEND_MARGIN_S`] of the end, the rest tail is extended from the head.

use facecore::Label;
use facecore::schedule::Schedule;
use facegraph::{Amount, LiveConfig, LivePlan, Plan, Planner, ReplanReport, Request, RequestItem};

use crate::player::error::Result;

/// How long the rest tail holds its label, seconds.
pub const REST_HOLD_S: f64 = 30.0;
/// When the head is this close to the end of the schedule (seconds), the rest tail is extended.
pub const EXTEND_MARGIN_S: f64 = 5.0;

/// The live plan with the user's queue.
#[derive(Debug)]
pub struct Sequencer<'p, 'a> {
    planner: &'p Planner<'a>,
    live: LivePlan<'p, 'a>,
    rest: Label,
    queue: Vec<RequestItem>,
    tail_start: usize,
}

impl<'p, 'a> Sequencer<'p, 'a> {
    /// Starts with the rest label, or with `first` followed by it.
    ///
    /// # Errors
    /// Planning errors of `first` (an unknown or unreachable label, a duration that cannot fit).
    pub fn new(planner: &'p Planner<'a>, first: Option<&Request>) -> Result<Self> {
        let labels = planner.graph().labels();
        let rest = planner
            .config()
            .loopable
            .iter()
            .find(|l| labels.contains(l))
            .or_else(|| labels.first())
            .cloned()
            .ok_or(facegraph::GraphError::EmptyRequest)?;
        let mut request = first.cloned().unwrap_or_default();
        let rest_item = RequestItem {
            label: rest.clone(),
            amount: Amount::Seconds(REST_HOLD_S),
        };
        request.items.push(rest_item);
        let live = LivePlan::new(planner, &request, LiveConfig::default())?;
        let tail_start = live.plan().items.last().map_or(0, |it| it.start);
        Ok(Self {
            planner,
            live,
            rest,
            queue: Vec::new(),
            tail_start,
        })
    }

    /// The label played when nothing is requested.
    #[must_use]
    pub fn rest(&self) -> &Label {
        &self.rest
    }

    /// The labels of the motion graph (one button each).
    #[must_use]
    pub fn labels(&self) -> &'p [Label] {
        self.planner.graph().labels()
    }

    /// The planner.
    #[must_use]
    pub fn planner(&self) -> &'p Planner<'a> {
        self.planner
    }

    /// The current schedule.
    #[must_use]
    pub fn schedule(&self) -> &Schedule {
        self.live.schedule()
    }

    /// The current plan (items, segments, windows), for the timeline.
    #[must_use]
    pub fn plan(&self) -> &Plan {
        self.live.plan()
    }

    /// The queued items, in playing order.
    #[must_use]
    pub fn queue(&self) -> &[RequestItem] {
        &self.queue
    }

    /// Plays `request` next: everything after output frame `at` is re-planned as the request
    /// followed by the rest tail; the queue is cleared. On error nothing changes.
    ///
    /// # Errors
    /// Planning errors (unknown or unreachable label, …).
    pub fn play_next(&mut self, at: usize, request: &Request) -> Result<ReplanReport> {
        let report = self.replan(at, &request.items)?;
        self.queue.clear();
        Ok(report)
    }

    /// Queues `item` after what is requested: the rest tail (from where it starts, or from `at`
    /// when it already plays) becomes the queue, `item` and the rest tail. On error nothing
    /// changes.
    ///
    /// # Errors
    /// Planning errors.
    pub fn enqueue(&mut self, at: usize, item: RequestItem) -> Result<ReplanReport> {
        let mut items: Vec<RequestItem> = Vec::new();
        let from = if self.tail_start > at {
            self.tail_start
        } else {
            // The tail plays already: what was queued has been played.
            at
        };
        if self.tail_start > at {
            items.extend(self.queue.iter().cloned());
        }
        items.push(item);
        let report = self.replan(from, &items)?;
        self.queue = items;
        Ok(report)
    }

    /// Extends the rest tail from output frame `at` (the frame after the one shown) when it is
    /// near the end of the schedule; returns whether the schedule changed.
    ///
    /// # Errors
    /// Planning errors (none expected: the rest label is in the graph).
    pub fn extend_if_needed(&mut self, at: usize) -> Result<bool> {
        let s = self.live.schedule();
        let margin = (EXTEND_MARGIN_S * s.fps).ceil() as usize;
        if at + margin < s.len() {
            return Ok(false);
        }
        let at = at.min(s.len());
        self.replan(at, &[])?;
        if self.tail_start <= at {
            self.queue.clear();
        }
        Ok(true)
    }

    fn replan(&mut self, at: usize, items: &[RequestItem]) -> Result<ReplanReport> {
        let mut request = Request {
            items: items.to_vec(),
        };
        request.items.push(RequestItem {
            label: self.rest.clone(),
            amount: Amount::Seconds(REST_HOLD_S),
        });
        let report = self.live.replan(at, &request)?;
        self.tail_start = self.live.plan().items.last().map_or(0, |it| it.start);
        Ok(report)
    }
}
