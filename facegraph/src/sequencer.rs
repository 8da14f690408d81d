//! What plays next in an interactive player: the user's clicks, queue and typed requests turned
//! into live re-plans of one schedule ([`LivePlan`]).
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

use crate::error::{GraphError, Result};
use crate::live::{LiveConfig, LivePlan, ReplanReport};
use crate::planner::{Plan, Planner};
use crate::request::{Amount, Request, RequestItem};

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
    /// Where the queued items were re-planned from.
    queue_from: Option<usize>,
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
            .ok_or(GraphError::EmptyRequest)?;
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
            queue_from: None,
            tail_start,
        })
    }

    /// The label played when nothing is requested.
    #[must_use]
    pub fn rest(&self) -> &Label {
        &self.rest
    }

    /// The label playing at output frame `k`: the plan's, or the rest label past its end.
    #[must_use]
    pub fn label_at(&self, k: usize) -> &Label {
        self.plan().label_at(k).unwrap_or(&self.rest)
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
        self.queue_from = None;
        Ok(report)
    }

    /// Queues `item` after what is requested: the rest tail becomes the queue, `item` and the
    /// rest tail — re-planned from the window into the rest tail, or from `at` when the tail
    /// already plays (what was queued has been played then). On error nothing changes.
    ///
    /// # Errors
    /// Planning errors.
    pub fn enqueue(&mut self, at: usize, item: RequestItem) -> Result<ReplanReport> {
        let mut items: Vec<RequestItem> = Vec::new();
        let from = match self.queue_from {
            // Items are queued and have not started: re-plan them with the new one from where
            // they start, so none is played twice.
            Some(q) if q > at => {
                items.extend(self.queue.iter().cloned());
                q
            }
            _ => {
                // The rest tail starts later (re-planned from the window into it, so the rest
                // label does not flash between the request and the queue), or plays already.
                let tail = self.window_into(self.tail_start);
                if tail > at { tail } else { at }
            }
        };
        items.push(item);
        let report = self.replan(from, &items)?;
        self.queue = items;
        self.queue_from = Some(from);
        Ok(report)
    }

    /// The last output frame before the transition window that leads into output frame `k`
    /// (`k` when no window does): a re-plan from there replaces that window, which
    /// [`LivePlan::replan`] keeps when it starts inside it.
    fn window_into(&self, k: usize) -> usize {
        self.live
            .schedule()
            .transitions
            .iter()
            .find(|t| t.start < k && k <= t.start + t.len)
            .map_or(k, |t| t.start.saturating_sub(1))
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
            self.queue_from = None;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clips::ClipDatabase;
    use crate::planner::{PlannerConfig, frame_label_clip};

    const FPS: f64 = 30.0;

    fn db() -> ClipDatabase {
        ClipDatabase::from_annotations_text(
            "neutral 0 199\nsmile 200 319\ntalk 320 499\nsurprise 500 579\n",
            600,
        )
        .expect("annotations")
    }

    fn labels(s: &Schedule) -> Vec<String> {
        s.frames
            .iter()
            .map(|r| s.clips[frame_label_clip(r)].label.to_string())
            .collect()
    }

    fn item(l: &str) -> RequestItem {
        RequestItem::once(Label::new(l).expect("label"))
    }

    /// The labels in the order they first play from frame `from` on.
    fn order_from(s: &Schedule, from: usize) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for l in labels(s).into_iter().skip(from) {
            if out.last() != Some(&l) {
                out.push(l);
            }
        }
        out
    }

    #[test]
    fn it_rests_on_the_first_loopable_label_for_the_hold_time() {
        let db = db();
        let planner = Planner::new(&db, PlannerConfig::at_fps(FPS));
        let seq = Sequencer::new(&planner, None).expect("sequencer");
        assert_eq!(seq.rest().as_str(), "neutral");
        let s = seq.schedule();
        assert!(
            s.len() as f64 >= REST_HOLD_S * FPS - 1.0,
            "{} frames",
            s.len()
        );
        assert!(labels(s).iter().all(|l| l == "neutral"));
        assert!(seq.queue().is_empty());
    }

    #[test]
    fn play_next_keeps_the_past_plays_the_label_then_rests_and_clears_the_queue() {
        let db = db();
        let planner = Planner::new(&db, PlannerConfig::at_fps(FPS));
        let mut seq = Sequencer::new(&planner, None).expect("sequencer");
        let before = seq.schedule().frames[..40].to_vec();
        seq.play_next(
            40,
            &Request {
                items: vec![item("smile")],
            },
        )
        .expect("replan");
        assert_eq!(&seq.schedule().frames[..40], &before[..]);
        assert_eq!(
            order_from(seq.schedule(), 0),
            ["neutral", "smile", "neutral"]
        );
        let first_smile = labels(seq.schedule())
            .iter()
            .position(|l| l == "smile")
            .expect("smile is planned");
        assert_eq!(seq.label_at(first_smile).as_str(), "smile");
        assert_eq!(
            seq.label_at(usize::MAX).as_str(),
            "neutral",
            "past the plan: rest"
        );
        seq.enqueue(45, item("talk")).expect("queue");
        assert_eq!(seq.queue().len(), 1);
        seq.play_next(
            50,
            &Request {
                items: vec![item("surprise")],
            },
        )
        .expect("replan");
        assert!(seq.queue().is_empty());
        assert_eq!(
            order_from(seq.schedule(), 0),
            ["neutral", "smile", "surprise", "neutral"]
        );
        // A label the graph does not know changes nothing.
        let s = seq.schedule().clone();
        let bad = Request {
            items: vec![item("laugh")],
        };
        assert!(seq.play_next(50, &bad).is_err());
        assert!(seq.enqueue(50, item("laugh")).is_err());
        assert_eq!(seq.schedule(), &s);
    }

    #[test]
    fn queued_labels_play_in_order_before_the_rest_tail() {
        let db = db();
        let planner = Planner::new(&db, PlannerConfig::at_fps(FPS));
        let first = Request {
            items: vec![item("smile")],
        };
        let mut seq = Sequencer::new(&planner, Some(&first)).expect("sequencer");
        seq.enqueue(5, item("talk")).expect("queue");
        seq.enqueue(6, item("surprise")).expect("queue");
        assert_eq!(seq.queue().len(), 2);
        assert_eq!(
            order_from(seq.schedule(), 0),
            ["smile", "talk", "surprise", "neutral"]
        );
    }

    #[test]
    fn the_rest_tail_is_extended_only_near_the_end() {
        let db = db();
        let planner = Planner::new(&db, PlannerConfig::at_fps(FPS));
        let mut seq = Sequencer::new(&planner, None).expect("sequencer");
        let len = seq.schedule().len();
        let margin = (EXTEND_MARGIN_S * FPS).ceil() as usize;
        assert!(!seq.extend_if_needed(len - margin - 1).expect("extend"));
        assert_eq!(seq.schedule().len(), len);
        let at = len - margin + 1;
        let before = seq.schedule().frames[..at].to_vec();
        assert!(seq.extend_if_needed(at).expect("extend"));
        assert_eq!(&seq.schedule().frames[..at], &before[..]);
        assert!(seq.schedule().len() > at + margin);
    }
}
