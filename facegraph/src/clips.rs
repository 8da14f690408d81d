//! The clip database: labelled spans of source footage, validated, plus optional mid-clip jumps.
//!
//! Each source sequence (one recording, one `clips.txt`) contributes clips `label first last`
//! (frames inclusive). Validation on top of `facecore`'s syntax check: spans of one sequence must
//! not overlap and must lie inside the footage (`last < footage_len`); errors name the lines.
//! A clip's index in the database is its index in [`facecore::Schedule::clips`].

use std::collections::BTreeMap;

use facecore::clip::{ClipAnnotation, ClipSpan, Label, parse_clip_annotations};
use facecore::schedule::{FrameRef, ScheduledClip};
use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};
use crate::loops::ClipLoops;
use crate::transition_points::TransitionCandidate;

/// One clip of the database.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Clip {
    /// The labelled span of source frames.
    pub span: ClipSpan,
    /// Index of the source sequence it was cut from.
    pub sequence: usize,
    /// 1-based line in the annotation file (0 when built from spans).
    pub line: usize,
    /// A name a player can use to find the frames, `"{sequence}:{label}:{first}-{last}"` by
    /// default.
    pub name: String,
}

impl Clip {
    /// Number of frames.
    #[must_use]
    pub fn len(&self) -> usize {
        self.span.len()
    }

    /// Always false: a clip holds at least one frame.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The label.
    #[must_use]
    pub fn label(&self) -> &Label {
        &self.span.label
    }
}

/// A mid-clip transition point: leave clip `from.clip` after its frame `from.frame` and enter
/// `to.clip` at `to.frame` (the registration pair of the window, as in
/// [`facecore::Transition`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Jump {
    /// Last outgoing frame of the window.
    pub from: FrameRef,
    /// First incoming frame of the window.
    pub to: FrameRef,
    /// Its cost (the filtered frame distance).
    pub cost: f64,
}

/// Validated clips of one or more source sequences.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ClipDatabase {
    clips: Vec<Clip>,
    footage: Vec<usize>,
    jumps: Vec<Jump>,
    #[serde(default)]
    loops: Vec<Option<ClipLoops>>,
}

impl ClipDatabase {
    /// An empty database; add sequences with [`ClipDatabase::add_annotations_text`] or
    /// [`ClipDatabase::add_spans`].
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// One source sequence of `footage_len` frames annotated by the text of `clips.txt`.
    ///
    /// # Errors
    /// Syntax errors ([`GraphError::Core`], with the line), [`GraphError::Overlap`],
    /// [`GraphError::OutsideFootage`], [`GraphError::EmptyDatabase`].
    pub fn from_annotations_text(text: &str, footage_len: usize) -> Result<Self> {
        let mut db = Self::new();
        db.add_annotations_text(text, footage_len)?;
        db.check_not_empty()?;
        Ok(db)
    }

    /// One source sequence of `footage_len` frames from spans.
    ///
    /// # Errors
    /// As [`ClipDatabase::from_annotations_text`] (lines are reported as 0).
    pub fn from_spans(spans: Vec<ClipSpan>, footage_len: usize) -> Result<Self> {
        let mut db = Self::new();
        db.add_spans(spans, footage_len)?;
        db.check_not_empty()?;
        Ok(db)
    }

    fn check_not_empty(&self) -> Result<()> {
        if self.clips.is_empty() {
            return Err(GraphError::EmptyDatabase);
        }
        Ok(())
    }

    /// Adds a source sequence from the text of its `clips.txt`; returns the sequence index.
    /// On error the database is unchanged.
    ///
    /// # Errors
    /// As [`ClipDatabase::from_annotations_text`], except that an empty file is accepted.
    pub fn add_annotations_text(&mut self, text: &str, footage_len: usize) -> Result<usize> {
        let ann = parse_clip_annotations(text)?;
        self.add_annotations(ann, footage_len)
    }

    /// Adds a source sequence from spans (line numbers reported as 0); returns its index.
    ///
    /// # Errors
    /// [`GraphError::Overlap`], [`GraphError::OutsideFootage`].
    pub fn add_spans(&mut self, spans: Vec<ClipSpan>, footage_len: usize) -> Result<usize> {
        let ann = spans
            .into_iter()
            .map(|span| ClipAnnotation { span, line: 0 })
            .collect();
        self.add_annotations(ann, footage_len)
    }

    /// Adds a source sequence from parsed annotations; returns its index.
    ///
    /// # Errors
    /// [`GraphError::Overlap`], [`GraphError::OutsideFootage`].
    pub fn add_annotations(
        &mut self,
        annotations: Vec<ClipAnnotation>,
        footage_len: usize,
    ) -> Result<usize> {
        let sequence = self.footage.len();
        for a in &annotations {
            if a.span.last >= footage_len {
                return Err(GraphError::OutsideFootage {
                    sequence,
                    line: a.line,
                    label: a.span.label.clone(),
                    last: a.span.last,
                    footage_len,
                });
            }
        }
        // Overlaps: sort by first frame (then file order) and compare neighbours.
        let mut order: Vec<usize> = (0..annotations.len()).collect();
        order.sort_by_key(|&i| (annotations[i].span.first, i));
        for w in order.windows(2) {
            let (a, b) = (&annotations[w[0]], &annotations[w[1]]);
            if b.span.first <= a.span.last {
                // Report the clip that comes later in the file as the offending one.
                let (later, earlier) = if b.line >= a.line { (b, a) } else { (a, b) };
                return Err(GraphError::Overlap {
                    sequence,
                    label: later.span.label.clone(),
                    line: later.line,
                    first: later.span.first,
                    last: later.span.last,
                    other_label: earlier.span.label.clone(),
                    other_line: earlier.line,
                    other_first: earlier.span.first,
                    other_last: earlier.span.last,
                });
            }
        }
        self.footage.push(footage_len);
        for a in annotations {
            let name = format!(
                "{sequence}:{}:{}-{}",
                a.span.label, a.span.first, a.span.last
            );
            self.clips.push(Clip {
                span: a.span,
                sequence,
                line: a.line,
                name,
            });
        }
        Ok(sequence)
    }

    /// The clips, in database order.
    #[must_use]
    pub fn clips(&self) -> &[Clip] {
        &self.clips
    }

    /// Clip `i`.
    #[must_use]
    pub fn clip(&self, i: usize) -> Option<&Clip> {
        self.clips.get(i)
    }

    /// Number of clips.
    #[must_use]
    pub fn len(&self) -> usize {
        self.clips.len()
    }

    /// Whether there is no clip.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.clips.is_empty()
    }

    /// Footage length of each source sequence.
    #[must_use]
    pub fn footage_lengths(&self) -> &[usize] {
        &self.footage
    }

    /// The labels with their clip indices (in database order), labels sorted.
    #[must_use]
    pub fn labels(&self) -> BTreeMap<Label, Vec<usize>> {
        let mut m: BTreeMap<Label, Vec<usize>> = BTreeMap::new();
        for (i, c) in self.clips.iter().enumerate() {
            m.entry(c.span.label.clone()).or_default().push(i);
        }
        m
    }

    /// The clip of `sequence` containing source frame `f`, as a [`FrameRef`].
    #[must_use]
    pub fn locate(&self, sequence: usize, f: usize) -> Option<FrameRef> {
        self.clips
            .iter()
            .position(|c| c.sequence == sequence && c.span.contains(f))
            .map(|clip| FrameRef {
                clip,
                frame: f - self.clips[clip].span.first,
            })
    }

    /// Registers a mid-clip jump.
    ///
    /// # Errors
    /// [`GraphError::InvalidConfig`] when a frame lies outside its clip or the cost is not a
    /// finite number.
    pub fn add_jump(&mut self, jump: Jump) -> Result<()> {
        for (what, r) in [("from", jump.from), ("to", jump.to)] {
            let ok = self.clips.get(r.clip).is_some_and(|c| r.frame < c.len());
            if !ok {
                return Err(GraphError::InvalidConfig {
                    name: "jump",
                    message: format!("jump {what} {r:?} lies outside the database's clips"),
                });
            }
        }
        if !jump.cost.is_finite() {
            return Err(GraphError::InvalidConfig {
                name: "jump",
                message: format!("jump cost {} is not finite", jump.cost),
            });
        }
        self.jumps.push(jump);
        Ok(())
    }

    /// Registers the transition candidates found in the distance matrix of source sequence
    /// `sequence` (see [`crate::transition_points()`]): a candidate `i → j` becomes a [`Jump`]
    /// when both source frames lie inside clips. Returns the number of jumps added.
    pub fn add_jumps_from_candidates(
        &mut self,
        sequence: usize,
        candidates: &[TransitionCandidate],
    ) -> usize {
        let mut added = 0;
        for c in candidates {
            if !c.cost.is_finite() {
                continue;
            }
            if let (Some(from), Some(to)) =
                (self.locate(sequence, c.from), self.locate(sequence, c.to))
            {
                self.jumps.push(Jump {
                    from,
                    to,
                    cost: c.cost,
                });
                added += 1;
            }
        }
        added
    }

    /// Gives clip `clip` its loop candidates (see [`crate::loops`]); the planner then loops it
    /// at its best point instead of end to start. Replaces earlier ones.
    ///
    /// # Errors
    /// [`GraphError::InvalidConfig`] when there is no clip `clip` or the candidates were found
    /// for another number of frames.
    pub fn set_loops(&mut self, clip: usize, loops: ClipLoops) -> Result<()> {
        let Some(c) = self.clips.get(clip) else {
            return Err(GraphError::InvalidConfig {
                name: "loops",
                message: format!(
                    "clip {clip} does not exist (the database has {})",
                    self.clips.len()
                ),
            });
        };
        if loops.frames != c.len() {
            return Err(GraphError::InvalidConfig {
                name: "loops",
                message: format!(
                    "loops found over {} frames for clip {clip} ('{}') of {} frames; compute them from that clip's own frames",
                    loops.frames,
                    c.label(),
                    c.len()
                ),
            });
        }
        if loops
            .candidates
            .iter()
            .any(|p| p.from >= c.len() || p.to >= p.from)
        {
            return Err(GraphError::InvalidConfig {
                name: "loops",
                message: format!(
                    "clip {clip}: a loop point lies outside its {} frames or does not go back",
                    c.len()
                ),
            });
        }
        if self.loops.len() < self.clips.len() {
            self.loops.resize(self.clips.len(), None);
        }
        self.loops[clip] = Some(loops);
        Ok(())
    }

    /// The loop candidates of clip `clip`, if set.
    #[must_use]
    pub fn loops(&self, clip: usize) -> Option<&ClipLoops> {
        self.loops.get(clip).and_then(Option::as_ref)
    }

    /// The registered jumps.
    #[must_use]
    pub fn jumps(&self) -> &[Jump] {
        &self.jumps
    }

    /// The clip list as a schedule refers to it.
    #[must_use]
    pub fn scheduled_clips(&self) -> Vec<ScheduledClip> {
        self.clips
            .iter()
            .map(|c| ScheduledClip {
                label: c.span.label.clone(),
                frames: c.len(),
                name: c.name.clone(),
            })
            .collect()
    }
}
