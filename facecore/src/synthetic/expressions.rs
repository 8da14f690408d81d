//! Expressions as texture-space animation: neutral/idle, blink, smile, talk, surprise.
//!
//! An expression clip is a curve of an [`ExpressionState`] over the clip's frames. Every clip
//! starts and ends at (or very near) the neutral state, so clips can follow one another in any
//! order, as the clips of a motion graph do. The jaw blendshape's weight follows the mouth
//! opening ([`ExpressionState::jaw_weight`]), the brow blendshape's (when the actor has one) the
//! brow raise ([`ExpressionState::brow_weight`]): up in surprise, a little while talking, 0 in
//! the neutral and blink clips.

use std::fmt;

use super::noise::{SplitMix64, derive_seed, smoothstep};
use crate::clip::Label;
use crate::error::Result;

/// The scripted expressions of the synthetic actor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Expression {
    /// Idle: the face at rest with a slight drift of the gaze.
    Neutral,
    /// One blink: the eyelids close fully and open again.
    Blink,
    /// A smile: mouth corners up, mouth wider, cheeks redder, nasolabial folds deeper, a slight
    /// squint.
    Smile,
    /// Talking: the mouth (and jaw) open and close at a syllable rate.
    Talk,
    /// Surprise: brows up, eyes wide, jaw open.
    Surprise,
}

impl Expression {
    /// All expressions, in a fixed order.
    pub const ALL: [Expression; 5] = [
        Expression::Neutral,
        Expression::Blink,
        Expression::Smile,
        Expression::Talk,
        Expression::Surprise,
    ];

    /// The label text (`neutral`, `blink`, `smile`, `talk`, `surprise`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Expression::Neutral => "neutral",
            Expression::Blink => "blink",
            Expression::Smile => "smile",
            Expression::Talk => "talk",
            Expression::Surprise => "surprise",
        }
    }

    /// The clip label.
    ///
    /// # Errors
    /// Never in practice (the names are valid labels); typed for the label constructor.
    pub fn label(self) -> Result<Label> {
        Label::new(self.name())
    }

    /// The expression of a label, if it names one.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        Expression::ALL.into_iter().find(|e| e.name() == name)
    }
}

impl fmt::Display for Expression {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The animated parameters of the face at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpressionState {
    /// Eyelid opening: 1 at rest, 0 closed, above 1 wide open.
    pub eye_open: f64,
    /// Smile amount in `[0, 1]`.
    pub smile: f64,
    /// Mouth opening in `[0, 1]`; the jaw weight.
    pub mouth_open: f64,
    /// Brow raise in `[0, 1]`.
    pub brow_raise: f64,
    /// Gaze offset of both irises in metres (`x`, `y`).
    pub gaze: [f64; 2],
}

impl Default for ExpressionState {
    fn default() -> Self {
        ExpressionState::neutral()
    }
}

impl ExpressionState {
    /// The face at rest.
    #[must_use]
    pub fn neutral() -> Self {
        ExpressionState {
            eye_open: 1.0,
            smile: 0.0,
            mouth_open: 0.0,
            brow_raise: 0.0,
            gaze: [0.0, 0.0],
        }
    }

    /// Weight of the `jaw` blendshape, in `[0, 1]`: follows the mouth opening.
    #[must_use]
    pub fn jaw_weight(&self) -> f64 {
        self.mouth_open.clamp(0.0, 1.0)
    }

    /// Weight of the `brow` blendshape, in `[0, 1]`: follows the brow raise.
    #[must_use]
    pub fn brow_weight(&self) -> f64 {
        self.brow_raise.clamp(0.0, 1.0)
    }
}

/// Duration of a blink in seconds.
pub const BLINK_SECONDS: f64 = 0.3;
/// Syllable rate of talking in Hz.
pub const SYLLABLE_HZ: f64 = 3.0;
/// Largest idle gaze drift in metres.
pub const GAZE_DRIFT: f64 = 0.0008;

/// An envelope over `t ∈ [0, 1]`: 0 at both ends, 1 in the middle, ramps of `ramp`.
fn envelope(t: f64, ramp: f64) -> f64 {
    smoothstep(0.0, ramp, t) * smoothstep(1.0, 1.0 - ramp, t)
}

/// The state of expression `expr` at frame `f` of a clip of `len` frames played at `fps`;
/// `seed` varies the idle drift and the talking rhythm. Frames beyond the clip hold its last
/// state.
#[must_use]
pub fn expression_state(
    expr: Expression,
    f: usize,
    len: usize,
    fps: f64,
    seed: u64,
) -> ExpressionState {
    let len = len.max(1);
    let f = f.min(len - 1);
    let t = if len > 1 {
        f as f64 / (len - 1) as f64
    } else {
        0.5
    };
    let secs = f as f64 / fps;
    let mut rng = SplitMix64::new(derive_seed(seed, expr as u64 + 101));
    let (p1, p2) = (
        rng.uniform(0.0, std::f64::consts::TAU),
        rng.uniform(0.0, std::f64::consts::TAU),
    );
    let mut s = ExpressionState::neutral();
    match expr {
        Expression::Neutral => {
            let e = envelope(t, 0.2);
            s.gaze = [
                GAZE_DRIFT * e * (std::f64::consts::TAU * 0.31 * secs + p1).sin(),
                0.5 * GAZE_DRIFT * e * (std::f64::consts::TAU * 0.23 * secs + p2).sin(),
            ];
        }
        Expression::Blink => {
            let dur = ((BLINK_SECONDS * fps).round() as usize).clamp(3, len.max(3));
            let start = (len.saturating_sub(dur)) / 2;
            let closed = if f >= start && f < start + dur {
                let q = (f - start) as f64 / (dur - 1) as f64;
                smoothstep(0.0, 0.4, q) * smoothstep(1.0, 0.6, q)
            } else {
                0.0
            };
            s.eye_open = 1.0 - closed;
        }
        Expression::Smile => {
            let e = envelope(t, 0.3);
            s.smile = e;
            s.eye_open = 1.0 - 0.15 * e;
        }
        Expression::Talk => {
            let e = envelope(t, 0.15);
            let syllable = 0.5 * (1.0 - (std::f64::consts::TAU * SYLLABLE_HZ * secs + 0.0).cos());
            let stress = 0.75 + 0.25 * (std::f64::consts::TAU * 0.7 * secs + p1).sin();
            s.mouth_open = (e * syllable * stress).clamp(0.0, 1.0);
            s.brow_raise = 0.15 * e * syllable * (0.5 + 0.5 * p2.sin());
        }
        Expression::Surprise => {
            let e = envelope(t, 0.25);
            s.brow_raise = e;
            s.eye_open = 1.0 + 0.4 * e;
            s.mouth_open = 0.75 * e;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clips_start_and_end_neutral() {
        for e in Expression::ALL {
            for f in [0, 29] {
                let s = expression_state(e, f, 30, 30.0, 1);
                assert!((s.eye_open - 1.0).abs() < 1e-9, "{e} {f}");
                assert!(s.mouth_open.abs() < 1e-9 && s.smile.abs() < 1e-9);
            }
        }
    }

    #[test]
    fn blink_closes_fully() {
        let m = (0..30)
            .map(|f| expression_state(Expression::Blink, f, 30, 30.0, 1).eye_open)
            .fold(1.0, f64::min);
        assert!(m < 1e-9, "{m}");
    }

    /// The brow weight is 0 throughout the neutral and blink clips and near 1 at the height of
    /// a surprise.
    #[test]
    fn brows_rise_in_surprise_only() {
        for e in [Expression::Neutral, Expression::Blink, Expression::Smile] {
            for f in 0..30 {
                let w = expression_state(e, f, 30, 30.0, 1).brow_weight();
                assert!(w.abs() < 1e-12, "{e} {f}: {w}");
            }
        }
        let peak = (0..30)
            .map(|f| expression_state(Expression::Surprise, f, 30, 30.0, 1).brow_weight())
            .fold(0.0, f64::max);
        assert!(peak > 0.95, "{peak}");
    }

    #[test]
    fn names_round_trip() {
        for e in Expression::ALL {
            assert_eq!(Expression::from_name(e.name()), Some(e));
            assert_eq!(e.label().expect("label").as_str(), e.name());
        }
    }
}
