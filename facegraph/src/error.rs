//! The error type of `facegraph`: every variant says what to fix.

use facecore::{CoreError, Label};

/// Everything that can go wrong while building a clip database, reading a request or planning.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    /// A syntax error in `clips.txt` (missing field, bad frame number, bad label, reversed
    /// span), reported by `facecore` with its line number.
    #[error(transparent)]
    Core(#[from] CoreError),
    /// Two clips of one source sequence share frames. Fix the spans so they do not overlap.
    #[error(
        "sequence {sequence}: clip '{label}' (line {line}, frames {first}..={last}) overlaps clip '{other_label}' (line {other_line}, frames {other_first}..={other_last}); make the spans disjoint"
    )]
    Overlap {
        /// Source sequence index in the database.
        sequence: usize,
        /// Label of the later clip.
        label: Label,
        /// 1-based line of the later clip (0 when the span did not come from a file).
        line: usize,
        /// First frame of the later clip.
        first: usize,
        /// Last frame of the later clip.
        last: usize,
        /// Label of the earlier clip.
        other_label: Label,
        /// 1-based line of the earlier clip (0 when not from a file).
        other_line: usize,
        /// First frame of the earlier clip.
        other_first: usize,
        /// Last frame of the earlier clip.
        other_last: usize,
    },
    /// A clip refers to frames past the end of its footage.
    #[error(
        "sequence {sequence}, line {line}: clip '{label}' ends at frame {last} but the footage has only {footage_len} frames (0..={max_frame}); fix the span or the footage length",
        max_frame = footage_len.saturating_sub(1)
    )]
    OutsideFootage {
        /// Source sequence index.
        sequence: usize,
        /// 1-based line (0 when not from a file).
        line: usize,
        /// The clip's label.
        label: Label,
        /// Its last frame.
        last: usize,
        /// Number of frames of the footage.
        footage_len: usize,
    },
    /// The annotations hold no clip at all.
    #[error("the clip database is empty: annotate at least one clip (`label first last`)")]
    EmptyDatabase,
    /// The request text cannot be read at `position`.
    #[error("request, character {position}: {message}")]
    RequestSyntax {
        /// 1-based character position in the request text.
        position: usize,
        /// What is wrong and what was expected.
        message: String,
    },
    /// The request holds no item.
    #[error("the request is empty: give at least one label, e.g. `neutral:1s smile`")]
    EmptyRequest,
    /// A requested label has no clip in the database.
    #[error(
        "request item {item}: label '{label}' has no clip in the database (known labels: {known})"
    )]
    UnknownLabel {
        /// 0-based index of the request item.
        item: usize,
        /// The label.
        label: Label,
        /// The labels the database knows, comma-separated.
        known: String,
    },
    /// A requested label cannot be reached in the motion graph.
    #[error("request item {item}: cannot go from '{from}' to '{to}': {reason}")]
    Unreachable {
        /// 0-based index of the request item.
        item: usize,
        /// The label played before.
        from: Label,
        /// The label requested.
        to: Label,
        /// Why (pruned dead end, forbidden transitions) and how to fix it.
        reason: String,
    },
    /// A requested duration rounds to zero output frames or is not finite and positive.
    #[error(
        "request item {item} ('{label}'): duration {seconds} s gives {frames} frames at {fps} fps; ask for at least one frame"
    )]
    DurationTooShort {
        /// 0-based index of the request item.
        item: usize,
        /// The label.
        label: Label,
        /// The requested duration in seconds.
        seconds: f64,
        /// Frames it rounds to.
        frames: usize,
        /// The output frame rate.
        fps: f64,
    },
    /// A label that may not loop cannot fill the requested duration with its clips
    /// ([`crate::PlannerConfig::loop_to_fill`] off, or transitions of the label onto itself
    /// forbidden).
    #[error(
        "request item {item} ('{label}'): {requested} frames requested but its clips hold only {available}; let the planner loop them (PlannerConfig::loop_to_fill, on by default), make '{label}' loopable (PlannerConfig::loopable), annotate more clips or ask for less"
    )]
    DurationTooLong {
        /// 0-based index of the request item.
        item: usize,
        /// The label.
        label: Label,
        /// Frames requested.
        requested: usize,
        /// Frames its clips can give (each clip played at most once).
        available: usize,
    },
    /// The clips of a label cannot hold the requested duration together with the transition
    /// windows around it, even with shortened loop windows.
    #[error(
        "request item {item} ('{label}'): cannot lay out {frames} frames with the windows around it; ask for a longer duration or annotate longer clips"
    )]
    CannotFit {
        /// 0-based index of the request item.
        item: usize,
        /// The label.
        label: Label,
        /// Frames requested.
        frames: usize,
    },
    /// A configuration value is out of range.
    #[error("invalid configuration {name}: {message}")]
    InvalidConfig {
        /// The field.
        name: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A frame-distance matrix is unusable.
    #[error("distance matrix: {message}")]
    DistanceMatrix {
        /// What is wrong.
        message: String,
    },
    /// A re-planning request refers to a frame past the schedule.
    #[error("cannot re-plan at frame {at}: the schedule has {len} frames")]
    ReplanOutOfRange {
        /// The requested frame.
        at: usize,
        /// The schedule's length.
        len: usize,
    },
}

/// `Result` with [`GraphError`].
pub type Result<T> = std::result::Result<T, GraphError>;
