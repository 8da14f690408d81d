//! Transition costs supplied as data: facegraph never looks at images.
//!
//! A cost is evaluated at a transition's registration pair `(from, to)` (the outgoing clip's last
//! frame in the window and the incoming clip's first frame, as in [`facecore::Transition`]).
//! Costs only **rank** candidates: lower is better, ties go to the lower clip index, and a NaN
//! counts as `+∞`. Which labels may follow which is decided by the motion graph
//! ([`crate::graph`], [`crate::PlannerConfig::forbidden`]), not by the costs.

use facecore::schedule::FrameRef;

use crate::error::{GraphError, Result};

/// A transition cost between two clip frames.
pub trait TransitionCost {
    /// Cost of a window whose registration pair is `(from, to)`.
    fn cost(&self, from: FrameRef, to: FrameRef) -> f64;
}

impl<F: Fn(FrameRef, FrameRef) -> f64> TransitionCost for F {
    fn cost(&self, from: FrameRef, to: FrameRef) -> f64 {
        self(from, to)
    }
}

/// Every transition costs 0: the planner then picks clips by database order.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ZeroCost;

impl TransitionCost for ZeroCost {
    fn cost(&self, _: FrameRef, _: FrameRef) -> f64 {
        0.0
    }
}

/// A clip-level cost matrix: `cost(a → b)` for any frames of clip `a` and clip `b`, stored
/// row-major (`costs[a · clips + b]`).
#[derive(Debug, Clone, PartialEq)]
pub struct ClipCostMatrix {
    clips: usize,
    costs: Vec<f64>,
}

impl ClipCostMatrix {
    /// Wraps a row-major `clips × clips` matrix.
    ///
    /// # Errors
    /// [`GraphError::InvalidConfig`] when `costs.len() != clips²`.
    pub fn new(clips: usize, costs: Vec<f64>) -> Result<Self> {
        if costs.len() != clips * clips {
            return Err(GraphError::InvalidConfig {
                name: "cost matrix",
                message: format!(
                    "{} entries for {clips} clips; expected {}",
                    costs.len(),
                    clips * clips
                ),
            });
        }
        Ok(Self { clips, costs })
    }
}

impl TransitionCost for ClipCostMatrix {
    fn cost(&self, from: FrameRef, to: FrameRef) -> f64 {
        if from.clip < self.clips && to.clip < self.clips {
            self.costs[from.clip * self.clips + to.clip]
        } else {
            f64::INFINITY
        }
    }
}

/// A cost with NaN mapped to `+∞`, for ranking.
pub(crate) fn rank(cost: &dyn TransitionCost, from: FrameRef, to: FrameRef) -> f64 {
    let c = cost.cost(from, to);
    if c.is_nan() { f64::INFINITY } else { c }
}
