//! Playback schedules: `facegraph`'s output and `faceblend`'s input.
//!
//! A [`Schedule`] says, for every output frame, which clip frame to show and — inside a
//! transition window — which frame of the incoming clip to blend in, how far the geometric warp
//! has progressed and how far the cross-dissolve has. It is plain data (serde), so a game engine
//! can play it without the graph that produced it.
//!
//! # Transition model
//! A transition of `len` output frames overlaps the end of the outgoing clip with the start of
//! the incoming one: at window step `k` the outgoing frame `primary` and the incoming frame
//! `incoming` both play. The registration warp `Φ` (eq. 21) maps the outgoing clip's reference
//! frame [`Transition::from`] onto the incoming clip's [`Transition::to`]; at warp progress `p`
//! the outgoing frame is warped by `p·Φ` and the incoming frame by `−(1−p)·Φ`, so both are drawn
//! to the same intermediate geometry, and the dissolve moves from the outgoing (progress 0) to the
//! incoming (progress 1), per texel at the speed of the speed map (§5.2).

use serde::{Deserialize, Serialize};

use crate::clip::Label;

/// A frame of a clip: the clip's index in the clip database and a 0-based frame within it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct FrameRef {
    /// Index of the clip in [`Schedule::clips`].
    pub clip: usize,
    /// Frame within the clip, 0-based.
    pub frame: usize,
}

/// What happens at one output frame inside a transition window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionStep {
    /// Index of the window's transition in [`Schedule::transitions`] (written as
    /// `transition_index`; `transition`, its name in earlier manifests, is read too).
    #[serde(alias = "transition")]
    pub transition_index: usize,
    /// The incoming clip's frame blended in.
    pub incoming: FrameRef,
    /// Step `k` within the window, `0..len`.
    pub step: usize,
    /// Window length in frames.
    pub len: usize,
    /// Geometric warp progress `p ∈ [0, 1]` (a smooth ramp).
    pub warp_progress: f64,
    /// Global dissolve progress `τ ∈ [0, 1]` (linear in time); the per-texel blend weight
    /// follows from it and the speed map.
    pub dissolve_progress: f64,
}

/// The recipe of one output frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRecipe {
    /// The frame shown (the outgoing one inside a transition).
    pub primary: FrameRef,
    /// Present inside a transition window.
    pub transition: Option<TransitionStep>,
}

/// A transition between two clips.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    /// The outgoing clip's reference frame `T_last` (registration source).
    pub from: FrameRef,
    /// The incoming clip's reference frame `T_first` (registration target).
    pub to: FrameRef,
    /// First output frame of the window.
    pub start: usize,
    /// Window length in frames.
    pub len: usize,
    /// Whether the window was shortened because a clip was too short.
    pub shortened: bool,
}

/// One clip of the database as the schedule refers to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduledClip {
    /// The clip's label.
    pub label: Label,
    /// Number of frames in the clip.
    pub frames: usize,
    /// Optional name (e.g. its folder) so a player can find the frames.
    pub name: String,
}

/// A frame-exact playback schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// Output frame rate in frames per second.
    pub fps: f64,
    /// The clips referred to by [`FrameRef::clip`].
    pub clips: Vec<ScheduledClip>,
    /// One recipe per output frame.
    pub frames: Vec<FrameRecipe>,
    /// The transitions referred to by [`TransitionStep::transition_index`].
    pub transitions: Vec<Transition>,
}

impl Schedule {
    /// Number of output frames.
    #[must_use]
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether the schedule has no frames.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Duration in seconds.
    #[must_use]
    pub fn duration_s(&self) -> f64 {
        self.frames.len() as f64 / self.fps
    }

    /// Per clip of a database of `num_clips`, whether some output frame shows it (as its
    /// primary frame or as a transition's incoming frame): the clips that need textures.
    /// Clip indices past `num_clips` are ignored.
    #[must_use]
    pub fn clips_shown(&self, num_clips: usize) -> Vec<bool> {
        let mut shown = vec![false; num_clips];
        let refs = self.frames.iter().flat_map(|r| {
            std::iter::once(r.primary.clip).chain(r.transition.as_ref().map(|t| t.incoming.clip))
        });
        for clip in refs {
            if let Some(s) = shown.get_mut(clip) {
                *s = true;
            }
        }
        shown
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(clip: usize, frame: usize) -> FrameRef {
        FrameRef { clip, frame }
    }

    #[test]
    fn clips_shown_counts_the_incoming_clip_of_a_window_and_nothing_else() {
        let step = TransitionStep {
            transition_index: 0,
            incoming: at(2, 0),
            step: 0,
            len: 1,
            warp_progress: 0.0,
            dissolve_progress: 0.0,
        };
        let schedule = Schedule {
            fps: 30.0,
            clips: Vec::new(),
            frames: vec![
                FrameRecipe {
                    primary: at(0, 0),
                    transition: None,
                },
                FrameRecipe {
                    primary: at(0, 1),
                    transition: Some(step),
                },
                // A clip index past the database is ignored, not a panic.
                FrameRecipe {
                    primary: at(9, 0),
                    transition: None,
                },
            ],
            transitions: Vec::new(),
        };
        assert_eq!(schedule.clips_shown(4), vec![true, false, true, false]);
        assert!(schedule.clips_shown(0).is_empty());
    }
}
