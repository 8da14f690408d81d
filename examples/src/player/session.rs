//! The headless core of the player: a live schedule, a play head on a fixed clock, the view, and
//! the frame rendered into a pixel buffer. The window only shows it and feeds it actions.
//!
//! Each [`Session::tick`] advances the play head by `dt · fps · speed` output frames, renders
//! the frame under the head (faceblend's schedule player for the texture, facecore's renderer
//! for the view) and keeps the frame-time figures. [`Session::apply`] carries out one user
//! [`Action`]; a bad request or an unreachable label leaves everything as it was and is kept in
//! [`Session::message`] for the window to show.
//!
//! The policy lives in the crates: the play head, its clock and the wait for a registration in
//! [`faceblend::Performance`], the queue and the live re-plans in [`facegraph::Sequencer`], the
//! view's rendering (straight from 8-bit clip frames outside transitions) in
//! [`facecore::render::Renderer`]; this file joins them for the window.

use std::time::Instant;

use faceblend::{FrameRate, FrameTexels, PackedClip, Performance, WaitPolicy};
use facecore::image::Image;
use facecore::ndarray::Array2;
use facecore::render::OrbitView;
use facecore::schedule::Schedule;
use facecore::{Label, Pose, TexelMap, Texels, TriMesh};
use facegraph::{Planner, Request, RequestItem, Sequencer, TimelineBlock};

use crate::player::error::{PlayerError, Result};
use crate::player::script::Action;

/// What the player plays: the mesh, the head pose and the texture clips with their weights.
#[derive(Debug, Clone)]
pub struct Content<S> {
    /// The proxy mesh with its blendshapes.
    pub mesh: TriMesh,
    /// The rigid head pose the head is drawn at.
    pub pose: Pose,
    /// The texture clips, in clip-database order.
    pub clips: Vec<S>,
    /// Per clip, per clip frame, the blendshape weights (eq. 3's `λ`).
    pub weights: Vec<Vec<Vec<f64>>>,
    /// Texture size (width = height).
    pub texture_size: usize,
}

impl Content<PackedClip> {
    /// The synthetic actor's clips with their true textures at `texture_size` (packed to 8
    /// bits, clip by clip so the `f32` frames of only one clip are held at a time), its true jaw
    /// weights, drawn at the pose of frame 0: ground truth for tests and benches.
    ///
    /// # Errors
    /// None in practice (the actor's frames all have one size).
    pub fn from_synthetic(
        actor: &facecore::synthetic::SyntheticActor,
        texture_size: usize,
    ) -> Result<Self> {
        let clips = actor
            .clips
            .iter()
            .map(|c| {
                let frames: Vec<Image> = (c.first..=c.last)
                    .map(|f| actor.texture(f, texture_size))
                    .collect();
                PackedClip::pack(&frames)
            })
            .collect::<facecore::Result<Vec<_>>>()?;
        Ok(Self {
            mesh: actor.mesh.clone(),
            pose: actor.pose(0),
            clips,
            weights: actor
                .clips
                .iter()
                .map(|c| (c.first..=c.last).map(|f| actor.blend_weights(f)).collect())
                .collect(),
            texture_size,
        })
    }
}

/// Settings of a session.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// View width in pixels.
    pub width: usize,
    /// View height in pixels.
    pub height: usize,
    /// What lies behind the head (linear RGB in [0, 1]).
    pub background: [f32; 3],
    /// Waiting for registrations.
    pub wait: WaitPolicy,
    /// The schedule player's settings (transitions, speed map, caches, background registration).
    pub player: faceblend::PlayerConfig,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            background: facecore::render::DEFAULT_BACKGROUND,
            wait: WaitPolicy::Hold,
            player: faceblend::PlayerConfig::default(),
        }
    }
}

/// What the corner of the window shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Status {
    /// The label owning the frame under the head.
    pub label: Label,
    /// The output frame under the head.
    pub frame: usize,
    /// Frames in the schedule.
    pub frames: usize,
    /// Time the last tick took (blend + render), milliseconds.
    pub frame_time_ms: f64,
    /// Ticks per second, smoothed.
    pub fps: f64,
    /// Whether the clock runs.
    pub playing: bool,
    /// Playback speed.
    pub speed: f64,
    /// Hard cuts instead of warp and dissolve.
    pub hard_cut: bool,
    /// Whether the head waits for a registration.
    pub waiting: bool,
}

/// The headless player.
#[derive(Debug)]
pub struct Session<'p, 'a, S: FrameTexels + Send + Sync + 'static> {
    seq: Sequencer<'p, 'a>,
    perf: Performance<S>,
    content: &'p Content<S>,
    view: OrbitView,
    renderer: facecore::render::Renderer,
    options: facecore::render::RenderOptions,
    image: Image,
    message: Option<String>,
    frame_time_ms: f64,
    rate: FrameRate,
}

impl<'p, 'a, S: FrameTexels + Clone + Send + Sync + 'static> Session<'p, 'a, S> {
    /// Starts playing `first` (or the rest label) over `content` with `planner`'s database.
    ///
    /// # Errors
    /// Planning errors of `first`; the schedule player's validation of the clips.
    pub fn new(
        content: &'p Content<S>,
        planner: &'p Planner<'a>,
        first: Option<&Request>,
        config: SessionConfig,
    ) -> Result<Self> {
        facecore::render::check_render_size(config.width, config.height)?;
        let seq = Sequencer::new(planner, first)?;
        let mask: Array2<bool> =
            TexelMap::new(&content.mesh, content.texture_size, content.texture_size)?.valid_mask();
        let mut player = faceblend::SchedulePlayer::new(
            seq.schedule().clone(),
            content.clips.clone(),
            mask,
            config.player.clone(),
        )?;
        player.set_weights(faceblend::ClipWeights::new(content.weights.clone())?)?;
        let options = facecore::render::RenderOptions {
            width: config.width,
            height: config.height,
            fov_deg: facecore::render::DEFAULT_FOV_DEG,
            background: facecore::render::Background::Colour(config.background),
        };
        let mut s = Self {
            seq,
            perf: Performance::new(player, config.wait),
            content,
            view: OrbitView::default(),
            renderer: facecore::render::Renderer::new(),
            options,
            image: Image::zeros((1, 1, 3)),
            message: None,
            frame_time_ms: 0.0,
            rate: FrameRate::default(),
        };
        s.render()?;
        Ok(s)
    }

    /// Carries out one user action. A request that cannot be planned (bad text, unknown or
    /// unreachable label) changes nothing; its message is also kept in [`Session::message`].
    ///
    /// # Errors
    /// The planning or parse error.
    pub fn apply(&mut self, action: &Action) -> Result<()> {
        let at = self.perf.next_at();
        let r = match action {
            Action::Play(l) => label_item(l).and_then(|it| {
                Ok(self
                    .seq
                    .play_next(at, &Request { items: vec![it] })
                    .map(|_| ())?)
            }),
            Action::Queue(l) => {
                label_item(l).and_then(|it| Ok(self.seq.enqueue(at, it).map(|_| ())?))
            }
            Action::Request(text) => Request::parse(text)
                .map_err(PlayerError::from)
                .and_then(|req| Ok(self.seq.play_next(at, &req).map(|_| ())?)),
            Action::Orbit { yaw_deg, pitch_deg } => {
                self.view.orbit(*yaw_deg, *pitch_deg);
                Ok(())
            }
            Action::Zoom(f) => {
                self.view.zoom(*f);
                Ok(())
            }
            Action::ResetView => {
                self.view.reset();
                Ok(())
            }
            Action::Pause => {
                self.perf.set_playing(false);
                Ok(())
            }
            Action::Resume => {
                self.perf.set_playing(true);
                Ok(())
            }
            Action::Step => {
                self.perf.set_playing(false);
                self.perf.step(1);
                self.extend_if_needed()
            }
            Action::Speed(f) => {
                // A bad speed is ignored, as a slider cannot give one.
                let _ = self.perf.set_speed(*f);
                Ok(())
            }
            Action::HardCut(on) => {
                self.perf.set_hard_cut(*on);
                Ok(())
            }
            Action::Seek(s) => {
                self.perf.seek_seconds(*s);
                Ok(())
            }
        };
        match &r {
            Ok(()) => {
                if matches!(
                    action,
                    Action::Play(_) | Action::Queue(_) | Action::Request(_)
                ) {
                    self.message = None;
                    self.perf.set_schedule(self.seq.schedule().clone())?;
                }
            }
            Err(e) => self.message = Some(e.to_string()),
        }
        r
    }

    /// Moves the head to output frame `k` (clamped to the schedule).
    pub fn seek(&mut self, k: usize) {
        self.perf.seek(k);
    }

    /// Re-plans the rest tail after the frame shown when the head nears the end, so every frame
    /// shown stays in the schedule.
    fn extend_if_needed(&mut self) -> Result<()> {
        if self.seq.extend_if_needed(self.perf.next_at())? {
            self.perf.set_schedule(self.seq.schedule().clone())?;
        }
        Ok(())
    }

    /// Advances the clock by `dt_s` seconds of session time (scaled by the speed while playing)
    /// and renders the frame under the head.
    ///
    /// # Errors
    /// Reading or blending a texture frame failed (a file removed while playing).
    pub fn tick(&mut self, dt_s: f64) -> Result<()> {
        let t0 = Instant::now();
        if self.perf.advance(dt_s) > 0 {
            self.extend_if_needed()?;
        }
        self.render()?;
        self.frame_time_ms = t0.elapsed().as_secs_f64() * 1e3;
        self.rate.tick(Instant::now());
        Ok(())
    }

    fn render(&mut self) -> Result<()> {
        let view = self.view.view();
        self.perf.render_into(
            &mut self.renderer,
            &self.content.mesh,
            &self.content.pose,
            &view,
            &self.options,
            &mut self.image,
        )?;
        Ok(())
    }

    /// The rendered view (3 channels, the configured size).
    #[must_use]
    pub fn image(&self) -> &Image {
        &self.image
    }

    /// The whole output texture of the frame under the head (a clip frame lent as it is
    /// stored, or the blend of a transition frame; a tick blends only the texels the view
    /// reads, so this blends the rest).
    ///
    /// # Errors
    /// Whatever reading a clip frame or a registration fails with.
    pub fn texels(&mut self) -> Result<Texels<'_>> {
        self.perf.prepare()?;
        Ok(self.perf.texels())
    }

    /// The view as 8-bit RGBA, row by row (for a GPU texture).
    pub fn rgba_into(&self, out: &mut Vec<u8>) {
        facecore::image::rgba8_into(&self.image.view(), out);
    }

    /// The schedule playing.
    #[must_use]
    pub fn schedule(&self) -> &Schedule {
        self.seq.schedule()
    }

    /// The output frame under the head.
    #[must_use]
    pub fn head(&self) -> usize {
        self.perf.head()
    }

    /// The labels of the motion graph, one button each.
    #[must_use]
    pub fn labels(&self) -> &'p [Label] {
        self.seq.labels()
    }

    /// The queued items.
    #[must_use]
    pub fn queue(&self) -> &[RequestItem] {
        self.seq.queue()
    }

    /// The view.
    #[must_use]
    pub fn view(&self) -> &OrbitView {
        &self.view
    }

    /// The view, for dragging and zooming.
    pub fn view_mut(&mut self) -> &mut OrbitView {
        &mut self.view
    }

    /// The last planning or parse error, until the next successful request.
    #[must_use]
    pub fn message(&self) -> Option<&str> {
        self.message.as_deref()
    }

    /// The figures of the corner overlay.
    #[must_use]
    pub fn status(&self) -> Status {
        Status {
            label: self.seq.label_at(self.perf.head()).clone(),
            frame: self.perf.head(),
            frames: self.seq.schedule().len(),
            frame_time_ms: self.frame_time_ms,
            fps: self.rate.fps(),
            playing: self.perf.playing(),
            speed: self.perf.speed(),
            hard_cut: self.perf.hard_cut(),
            waiting: self.perf.waiting(),
        }
    }

    /// The timeline strip between output frames `from` and `to` ([`facegraph::Plan::timeline`]).
    #[must_use]
    pub fn timeline(&self, from: usize, to: usize) -> Vec<TimelineBlock> {
        self.seq.plan().timeline(from, to)
    }
}

/// A label button's request item: `l` once.
fn label_item(l: &str) -> Result<RequestItem> {
    Ok(RequestItem::once(Label::new(l)?))
}
