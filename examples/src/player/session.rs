//! The headless core of the player: a live schedule, a play head on a fixed clock, the view, and
//! the frame rendered into a pixel buffer. The window only shows it and feeds it actions.
//!
//! Each [`Session::tick`] advances the play head by `dt · fps · speed` output frames, renders
//! the frame under the head (faceblend's schedule player for the texture, facecore's renderer
//! for the view) and keeps the frame-time figures. [`Session::apply`] carries out one user
//! [`Action`]; a bad request or an unreachable label leaves everything as it was and is kept in
//! [`Session::message`] for the window to show.
//!
//! Until the registration of a transition is ready, [`WaitPolicy::Hold`] (the window) keeps the
//! head on the last frame of the current clip instead of blocking; [`WaitPolicy::Block`]
//! (headless runs, tests, benches) computes it on demand, so the frames are exactly those of
//! the schedule.

use std::time::Instant;

use facecore::image::Image;
use facecore::ndarray::Array2;
use facecore::schedule::Schedule;
use facecore::{FrameSource, Label, Pose, TexelMap, TriMesh};
use facegraph::{Amount, Planner, Request, RequestItem};

use crate::player::error::{PlayerError, Result};
use crate::player::packed::PackedClip;
use crate::player::script::Action;
use crate::player::sequencer::Sequencer;
use crate::player::view::OrbitView;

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
                .map(|c| {
                    (c.first..=c.last)
                        .map(|f| vec![actor.jaw_weight(f)])
                        .collect()
                })
                .collect(),
            texture_size,
        })
    }
}

/// What to do when the next frame's transition registration is not ready yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitPolicy {
    /// Keep showing the current frame (the window: never block on a registration).
    Hold,
    /// Compute it now (headless runs: every frame of the schedule, in order).
    Block,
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

/// One block of the timeline strip, in output frames.
#[derive(Debug, Clone, PartialEq)]
pub struct TimelineBlock {
    /// First output frame.
    pub start: usize,
    /// Length in frames.
    pub len: usize,
    /// The label of a planned item; `None` for a transition window.
    pub label: Option<Label>,
}

/// Weight of the newest tick in the smoothed fps.
const FPS_SMOOTHING: f64 = 0.1;
/// At most this many frames are skipped in one tick (a stalled window does not fast-forward).
const MAX_FRAMES_PER_TICK: usize = 8;

/// The headless player.
#[derive(Debug)]
pub struct Session<'p, 'a, S: FrameSource + Send + Sync + 'static> {
    seq: Sequencer<'p, 'a>,
    player: faceblend::SchedulePlayer<S>,
    content: &'p Content<S>,
    config: SessionConfig,
    head: usize,
    clock: f64,
    playing: bool,
    speed: f64,
    hard_cut: bool,
    waiting: bool,
    view: OrbitView,
    renderer: facecore::render::Renderer,
    options: facecore::render::RenderOptions,
    pose: Pose,
    texture: Image,
    image: Image,
    message: Option<String>,
    frame_time_ms: f64,
    fps: f64,
    last_tick: Option<Instant>,
}

impl<'p, 'a, S: FrameSource + Clone + Send + Sync + 'static> Session<'p, 'a, S> {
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
        if config.width == 0 || config.height == 0 || config.width > 8192 || config.height > 8192 {
            return Err(PlayerError::InvalidSetting {
                name: "view size",
                message: format!(
                    "{}x{}: use 1 to 8192 pixels a side",
                    config.width, config.height
                ),
            });
        }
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
            player,
            content,
            config,
            head: 0,
            clock: 0.0,
            playing: true,
            speed: 1.0,
            hard_cut: false,
            waiting: false,
            view: OrbitView::default(),
            renderer: facecore::render::Renderer::new(),
            options,
            pose: content.pose.clone(),
            texture: Image::zeros((content.texture_size, content.texture_size, 3)),
            image: Image::zeros((1, 1, 3)),
            message: None,
            frame_time_ms: 0.0,
            fps: 0.0,
            last_tick: None,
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
        let at = (self.head + 1).min(self.seq.schedule().len());
        let r = match action {
            Action::Play(l) => self.label_item(l).and_then(|it| {
                self.seq
                    .play_next(at, &Request { items: vec![it] })
                    .map(|_| ())
            }),
            Action::Queue(l) => self
                .label_item(l)
                .and_then(|it| self.seq.enqueue(at, it).map(|_| ())),
            Action::Request(text) => Request::parse(text)
                .map_err(PlayerError::from)
                .and_then(|req| self.seq.play_next(at, &req).map(|_| ())),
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
                self.playing = false;
                Ok(())
            }
            Action::Resume => {
                self.playing = true;
                Ok(())
            }
            Action::Step => {
                self.playing = false;
                self.step_frames(1)
            }
            Action::Speed(f) => {
                if f.is_finite() && *f > 0.0 {
                    self.speed = *f;
                }
                Ok(())
            }
            Action::HardCut(on) => {
                self.hard_cut = *on;
                Ok(())
            }
            Action::Seek(s) => {
                let k = (s * self.seq.schedule().fps).round() as usize;
                self.seek(k);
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
                    self.player.set_schedule(self.seq.schedule().clone())?;
                }
            }
            Err(e) => self.message = Some(e.to_string()),
        }
        r
    }

    fn label_item(&self, l: &str) -> Result<RequestItem> {
        Ok(RequestItem {
            label: Label::new(l)?,
            amount: Amount::Once,
        })
    }

    /// Moves the head to output frame `k` (clamped to the schedule).
    pub fn seek(&mut self, k: usize) {
        self.head = k.min(self.seq.schedule().len().saturating_sub(1));
        self.clock = 0.0;
    }

    fn step_frames(&mut self, n: usize) -> Result<()> {
        for _ in 0..n {
            let next = self.head + 1;
            if next >= self.seq.schedule().len() {
                break;
            }
            if self.config.wait == WaitPolicy::Hold && !self.player.is_ready(next) {
                self.waiting = true;
                return Ok(());
            }
            self.waiting = false;
            self.head = next;
            // Re-plan after the frame shown, so every frame shown stays in the schedule.
            if self.seq.extend_if_needed(self.head + 1)? {
                self.player.set_schedule(self.seq.schedule().clone())?;
            }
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
        if self.playing && dt_s.is_finite() && dt_s > 0.0 {
            self.clock += dt_s * self.seq.schedule().fps * self.speed;
            let n = self.clock.floor() as usize;
            self.clock -= n as f64;
            self.step_frames(n.min(MAX_FRAMES_PER_TICK))?;
        }
        self.render()?;
        self.frame_time_ms = t0.elapsed().as_secs_f64() * 1e3;
        let now = Instant::now();
        if let Some(prev) = self.last_tick.replace(now) {
            let dt = now.duration_since(prev).as_secs_f64();
            if dt > 0.0 {
                let inst = 1.0 / dt;
                self.fps = if self.fps == 0.0 {
                    inst
                } else {
                    self.fps + FPS_SMOOTHING * (inst - self.fps)
                };
            }
        }
        Ok(())
    }

    fn render(&mut self) -> Result<()> {
        let k = self.head;
        if self.hard_cut {
            // The hard cut: the outgoing frame until the middle of the window, then the incoming
            // one, neither warped nor dissolved.
            if let Some(r) = self.seq.schedule().frames.get(k) {
                let f = match &r.transition {
                    Some(t) if 2 * (t.step + 1) > t.len => t.incoming,
                    _ => r.primary,
                };
                let img = self.player.clip_frame(f)?;
                if self.texture.dim() != img.dim() {
                    self.texture = Image::zeros(img.dim());
                }
                self.texture.assign(&*img);
            }
        } else {
            self.player.frame_into(k, &mut self.texture)?;
        }
        self.player.weights_into(k, &mut self.pose.blend)?;
        let view = facecore::render::View {
            yaw_deg: self.view.yaw_deg,
            pitch_deg: self.view.pitch_deg,
            distance: self.view.distance_radii,
        };
        self.renderer.render_into(
            &self.content.mesh,
            &self.pose,
            &view,
            &self.texture,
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

    /// The output texture of the frame under the head.
    #[must_use]
    pub fn texture(&self) -> &Image {
        &self.texture
    }

    /// The view as 8-bit RGBA, row by row (for a GPU texture).
    pub fn rgba_into(&self, out: &mut Vec<u8>) {
        let (h, w, ch) = self.image.dim();
        out.clear();
        out.reserve(w * h * 4);
        for r in 0..h {
            for c in 0..w {
                for k in 0..3 {
                    out.push(facecore::image::to_u8(self.image[[r, c, k.min(ch - 1)]]));
                }
                out.push(255);
            }
        }
    }

    /// The schedule playing.
    #[must_use]
    pub fn schedule(&self) -> &Schedule {
        self.seq.schedule()
    }

    /// The output frame under the head.
    #[must_use]
    pub fn head(&self) -> usize {
        self.head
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
        let s = self.seq.schedule();
        let label = s
            .frames
            .get(self.head)
            .map(facegraph::planner::frame_label_clip)
            .and_then(|c| s.clips.get(c))
            .map_or_else(|| self.seq.rest().clone(), |c| c.label.clone());
        Status {
            label,
            frame: self.head,
            frames: s.len(),
            frame_time_ms: self.frame_time_ms,
            fps: self.fps,
            playing: self.playing,
            speed: self.speed,
            hard_cut: self.hard_cut,
            waiting: self.waiting,
        }
    }

    /// The timeline strip between output frames `from` and `to`: the planned items and, after
    /// them, the transition windows, clipped to the range.
    #[must_use]
    pub fn timeline(&self, from: usize, to: usize) -> Vec<TimelineBlock> {
        let plan = self.seq.plan();
        let clip = |start: usize, len: usize, label: Option<Label>| {
            let (a, b) = (start.max(from), (start + len).min(to));
            (a < b).then(|| TimelineBlock {
                start: a,
                len: b - a,
                label,
            })
        };
        plan.items
            .iter()
            .filter_map(|it| clip(it.start, it.frames, Some(it.label.clone())))
            .chain(
                plan.schedule
                    .transitions
                    .iter()
                    .filter_map(|t| clip(t.start, t.len, None)),
            )
            .collect()
    }
}
