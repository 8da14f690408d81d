//! The player's one error type: every way opening a folder, parsing a script or playing can fail,
//! each saying what to fix.

use std::path::PathBuf;

/// Everything the interactive player can fail with.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlayerError {
    /// A file or folder the player needs is not there.
    #[error("{path}: {what} is missing; {fix}")]
    Missing {
        /// The path looked for.
        path: PathBuf,
        /// What it should hold.
        what: &'static str,
        /// How to make it.
        fix: String,
    },
    /// A texture clip has fewer frame files than its span has frames.
    #[error(
        "texture clip {clip} ('{label}') in {dir}: {found} of {expected} texture frames present \
         (first missing: {first_missing}); rebuild the textures with `cargo run --release --example reanimate`"
    )]
    MissingFrames {
        /// Clip index.
        clip: usize,
        /// Its label.
        label: String,
        /// Its folder.
        dir: PathBuf,
        /// Frames the span needs.
        expected: usize,
        /// Frame files found.
        found: usize,
        /// The first frame file that is not there.
        first_missing: PathBuf,
    },
    /// The export manifest and the texture clips disagree.
    #[error(
        "{path}: the manifest says {what} is {manifest}, the texture clips have {textures}; the folder mixes two runs, re-run `reanimate` into an empty folder"
    )]
    ManifestMismatch {
        /// The manifest file.
        path: PathBuf,
        /// The field that disagrees.
        what: String,
        /// The manifest's value.
        manifest: String,
        /// The textures' value.
        textures: String,
    },
    /// No clip has texture frames.
    #[error(
        "{dir}: no texture clip has frames; build them with `cargo run --release --example reanimate -- --out {dir}`"
    )]
    NoClips {
        /// The folder opened.
        dir: PathBuf,
    },
    /// A headless script could not be read.
    #[error("script, event {event} ('{text}'): {message}")]
    Script {
        /// 1-based event number (events are separated by `;`).
        event: usize,
        /// The event's text.
        text: String,
        /// What is wrong and what is expected.
        message: String,
    },
    /// A bad setting (render size, speed, …).
    #[error("{name}: {message}")]
    InvalidSetting {
        /// The setting.
        name: &'static str,
        /// What is wrong.
        message: String,
    },
    /// Files, images, meshes and poses.
    #[error(transparent)]
    Core(#[from] facecore::CoreError),
    /// Requests, clip database and planning.
    #[error("sequence: {0}")]
    Graph(#[from] facegraph::GraphError),
    /// Executing the schedule.
    #[error("blending: {0}")]
    Blend(#[from] faceblend::BlendError),
}

/// `Result` of the player.
pub type Result<T> = std::result::Result<T, PlayerError>;
