//! The interactive player's headless core: everything the window does except presenting.
//!
//! A [`Session`] joins the crates' parts: the live schedule with the user's queue
//! ([`facegraph::Sequencer`]), the play head on a fixed clock with play/pause, speed, step, the
//! wait for registrations and the hard-cut toggle ([`faceblend::Performance`]), and the
//! [`OrbitView`]; each tick renders the frame under the head into a pixel buffer (facecore's
//! renderer, from the packed clip frame itself outside transitions). The window (`examples/player.rs`) turns clicks, keys and
//! drags into [`Action`]s; a headless run turns a [`script`] into the same actions at set
//! times, so tests and benches exercise exactly what the window shows.
//!
//! A `reanimate` output folder is opened and checked by [`PlayerFolder::open`].

pub mod error;
pub mod folder;
pub mod script;
pub mod session;

use std::path::Path;

pub use error::{PlayerError, Result};
pub use faceblend::{PackedClip, WaitPolicy};
pub use facecore::render::OrbitView;
pub use facegraph::TimelineBlock;
pub use folder::PlayerFolder;
pub use script::{Action, ScriptEvent, parse_script};
pub use session::{Content, Session, SessionConfig, Status};

use faceblend::FrameTexels;
use facecore::TextureClip;

impl PlayerFolder {
    /// The folder's clips as the session plays them, read from their PNG files frame by frame.
    #[must_use]
    pub fn content(&self) -> Content<TextureClip> {
        Content {
            mesh: self.mesh.clone(),
            pose: self.pose.clone(),
            clips: self.clips.clone(),
            weights: self.weights.clone(),
            texture_size: self.texture_size,
        }
    }

    /// The folder's clips decoded once into memory ([`PackedClip`]), so playback never waits on
    /// a PNG decode; `progress` is called after each clip.
    ///
    /// # Errors
    /// A texture frame that cannot be read.
    pub fn packed_content(&self, mut progress: impl FnMut(usize)) -> Result<Content<PackedClip>> {
        let clips = self
            .clips
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let p = PackedClip::pack(c);
                progress(i);
                p
            })
            .collect::<facecore::Result<Vec<_>>>()?;
        Ok(Content {
            mesh: self.mesh.clone(),
            pose: self.pose.clone(),
            clips,
            weights: self.weights.clone(),
            texture_size: self.texture_size,
        })
    }

    /// The clip database of the folder's textured clips.
    ///
    /// # Errors
    /// [`facegraph::GraphError`] when the spans overlap or leave the footage.
    pub fn database(&self) -> Result<facegraph::ClipDatabase> {
        Ok(facegraph::ClipDatabase::from_spans(
            self.spans.clone(),
            self.footage_len,
        )?)
    }
}

/// What a headless run did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HeadlessReport {
    /// For every frame written, the output frame of the schedule it shows.
    pub shown: Vec<usize>,
    /// Actions that could not be carried out, as `"at 2.00 s: message"`.
    pub rejected: Vec<String>,
}

/// Plays `events` through `session` for `frames` frames of the schedule's rate, calling `sink`
/// with every frame index and the session after it is rendered: the frames the window would
/// show with a clock of exactly one output frame per tick.
///
/// # Errors
/// The session's tick errors and `sink`'s.
pub fn run_headless<S: FrameTexels + Clone + Send + Sync + 'static>(
    session: &mut Session<'_, '_, S>,
    events: &[ScriptEvent],
    frames: usize,
    mut sink: impl FnMut(usize, &mut Session<'_, '_, S>) -> Result<()>,
) -> Result<HeadlessReport> {
    let mut report = HeadlessReport::default();
    let mut next = 0;
    let fps = session.schedule().fps;
    for i in 0..frames {
        let t = i as f64 / fps;
        while let Some(ev) = events.get(next).filter(|e| e.at_s <= t + 1e-9) {
            if let Err(e) = session.apply(&ev.action) {
                report.rejected.push(format!("at {:.2} s: {e}", ev.at_s));
            }
            next += 1;
        }
        session.tick(if i == 0 { 0.0 } else { 1.0 / fps })?;
        report.shown.push(session.head());
        sink(i, session)?;
    }
    Ok(report)
}

/// A sink for [`run_headless`] that writes every frame as `DIR/NNNNNN.png` (atomic per file).
///
/// # Errors
/// When `dir` cannot be created.
pub fn png_sink<S: FrameTexels + Clone + Send + Sync + 'static>(
    dir: &Path,
) -> Result<impl FnMut(usize, &mut Session<'_, '_, S>) -> Result<()> + use<'_, S>> {
    std::fs::create_dir_all(dir).map_err(|source| facecore::CoreError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    Ok(move |i: usize, s: &mut Session<'_, '_, S>| {
        facecore::image::save_png(
            dir.join(facecore::clip::frame_file_name(i)),
            s.image(),
            facecore::image::BitDepth::Eight,
        )?;
        Ok(())
    })
}
