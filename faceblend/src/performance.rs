//! A schedule played in real time: the play head on a clock, play/pause, speed and step, the
//! policy for a registration that is not ready yet, and the hard-cut comparison, over a
//! [`SchedulePlayer`].
//!
//! [`Performance::advance`] moves the head by `dt · fps · speed` output frames (at most
//! [`MAX_FRAMES_PER_TICK`] a call, so a stalled caller does not fast-forward), and
//! [`Performance::prepare`] makes the texture of the frame under the head, lent by
//! [`Performance::texels`]: a clip frame the source holds decoded is lent as it is (no copy,
//! see [`FrameTexels`]), a transition frame is blended into a buffer the performance keeps.
//! A live re-plan (facegraph's live planner) hands its new schedule to
//! [`Performance::set_schedule`]; it may change frames from [`Performance::next_at`] on, so
//! every frame already shown stays what it was.
//!
//! Until a transition's registration is ready, [`WaitPolicy::Hold`] (a window) keeps the head
//! where it is instead of blocking; [`WaitPolicy::Block`] (headless runs, tests) makes it on
//! the calling thread, so the frames shown are exactly those of the schedule.

use std::sync::Arc;
use std::time::Instant;

use facecore::render::{RenderOptions, Renderer, View};
use facecore::{FrameRef, Image, Pose, Schedule, TexelFootprint, Texels, TriMesh};

use crate::error::{BlendError, Result};
use crate::packed::FrameTexels;
use crate::player::SchedulePlayer;

/// At most this many output frames are stepped by one [`Performance::advance`].
pub const MAX_FRAMES_PER_TICK: usize = 8;

/// How far each tick's own rate moves [`FrameRate`]'s estimate (an exponential moving average).
pub const FRAME_RATE_SMOOTHING: f64 = 0.1;

/// The rate a real-time loop ticks at, smoothed for display: an exponential moving average of
/// `1 / Δt` between calls of [`FrameRate::tick`] (the first interval is taken as it is).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameRate {
    last: Option<Instant>,
    fps: f64,
}

impl FrameRate {
    /// Records a tick at `now`.
    pub fn tick(&mut self, now: Instant) {
        if let Some(prev) = self.last.replace(now) {
            let dt = now.saturating_duration_since(prev).as_secs_f64();
            if dt > 0.0 {
                let rate = 1.0 / dt;
                self.fps = if self.fps > 0.0 {
                    self.fps + FRAME_RATE_SMOOTHING * (rate - self.fps)
                } else {
                    rate
                };
            }
        }
    }

    /// Ticks per second (0 before two ticks).
    #[must_use]
    pub fn fps(&self) -> f64 {
        self.fps
    }
}

/// What to do when the next frame's transition registration is not ready yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitPolicy {
    /// Keep the head on the current frame until it is (an interactive window: never block).
    Hold,
    /// Make it now on the calling thread (headless runs: every frame of the schedule, in
    /// order).
    Block,
}

/// The texture under the head.
#[derive(Debug, Clone)]
enum Shown {
    /// Nothing prepared yet.
    Nothing,
    /// A clip frame lent by its source.
    Clip(FrameRef),
    /// A clip frame the source had to decode.
    Decoded(Arc<Image>),
    /// The performance's blend buffer.
    Blended,
}

/// A [`SchedulePlayer`] played in real time.
///
/// # Example
/// ```
/// use facecore::Label;
/// use faceblend::{Performance, PlayerConfig, SchedulePlayer, SpeedChoice, SpeedMap, WaitPolicy, WarpRamp, chain_schedule, test_pair};
///
/// let pair = test_pair::warped_pair(32, 1.0, 3, 7);
/// let clips = vec![vec![pair.last.clone(); 8], vec![pair.first.clone(); 8]];
/// let labels = [(Label::new("neutral")?, 8), (Label::new("smile")?, 8)];
/// let schedule = chain_schedule(&labels, 2, WarpRamp::Linear, 30.0)?;
/// let mut cfg = PlayerConfig::default();
/// cfg.transition.registration.spacing = 4.0;
/// cfg.speed = SpeedChoice::Map(SpeedMap::uniform(32, 32, 0.5)?);
/// let player = SchedulePlayer::new(schedule, clips, pair.mask.clone(), cfg)?;
/// let mut perf = Performance::new(player, WaitPolicy::Block);
/// perf.advance(0.1); // 3 frames at 30 fps
/// assert_eq!(perf.head(), 3);
/// perf.prepare()?;
/// assert_eq!(perf.texels().dim(), (32, 32, 3));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct Performance<S: FrameTexels + Send + Sync + 'static> {
    player: SchedulePlayer<S>,
    wait: WaitPolicy,
    head: usize,
    /// Output frames accumulated and not yet stepped, in [0, 1).
    clock: f64,
    playing: bool,
    speed: f64,
    hard_cut: bool,
    waiting: bool,
    shown: Shown,
    blended: Image,
    /// What `blended` holds: the output frame, its recipe and its transition, so a frame held
    /// on screen (paused, or waiting for a registration) is not blended again every tick.
    blended_of: Option<BlendIdentity>,
    /// [`Performance::render_into`]'s footprint and pose, kept between frames.
    footprint: Option<TexelFootprint>,
    pose: Pose,
}

/// What decides the blend of a transition frame: the output frame, its recipe, its transition
/// (a re-plan may renumber the transitions) and the footprint blended (`None`: every texel).
type BlendIdentity = (
    usize,
    facecore::FrameRecipe,
    facecore::Transition,
    Option<TexelFootprint>,
);

impl<S: FrameTexels + Send + Sync + 'static> Performance<S> {
    /// Plays `player`'s schedule from output frame 0, playing, at speed 1, warp and dissolve
    /// on.
    #[must_use]
    pub fn new(player: SchedulePlayer<S>, wait: WaitPolicy) -> Self {
        Performance {
            player,
            wait,
            head: 0,
            clock: 0.0,
            playing: true,
            speed: 1.0,
            hard_cut: false,
            waiting: false,
            shown: Shown::Nothing,
            blended: Image::zeros((0, 0, 0)),
            blended_of: None,
            footprint: None,
            pose: Pose::identity(0),
        }
    }

    /// The schedule player.
    #[must_use]
    pub fn player(&self) -> &SchedulePlayer<S> {
        &self.player
    }

    /// The schedule player, e.g. to give it weights or read a clip frame.
    pub fn player_mut(&mut self) -> &mut SchedulePlayer<S> {
        &mut self.player
    }

    /// The schedule playing.
    #[must_use]
    pub fn schedule(&self) -> &Schedule {
        self.player.schedule()
    }

    /// The output frame under the head.
    #[must_use]
    pub fn head(&self) -> usize {
        self.head
    }

    /// The first output frame a re-plan may change: the one after the head (the schedule's
    /// length at its end). Every frame before it has been shown or is being shown.
    #[must_use]
    pub fn next_at(&self) -> usize {
        (self.head + 1).min(self.player.len())
    }

    /// The waiting policy.
    #[must_use]
    pub fn wait_policy(&self) -> WaitPolicy {
        self.wait
    }

    /// Whether the clock runs.
    #[must_use]
    pub fn playing(&self) -> bool {
        self.playing
    }

    /// Starts or stops the clock.
    pub fn set_playing(&mut self, playing: bool) {
        self.playing = playing;
    }

    /// Playback speed (1 = the schedule's frame rate).
    #[must_use]
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Sets the playback speed.
    ///
    /// # Errors
    /// [`BlendError::InvalidParameter`] for a speed that is not finite and positive; the speed
    /// stays.
    pub fn set_speed(&mut self, speed: f64) -> Result<()> {
        crate::error::check_positive("speed", speed, false)?;
        self.speed = speed;
        Ok(())
    }

    /// Whether transitions are shown as hard cuts (neither warped nor dissolved).
    #[must_use]
    pub fn hard_cut(&self) -> bool {
        self.hard_cut
    }

    /// Shows transitions as hard cuts (`true`) or warped and dissolved (`false`).
    pub fn set_hard_cut(&mut self, on: bool) {
        self.hard_cut = on;
    }

    /// Whether the head is held waiting for a registration ([`WaitPolicy::Hold`]).
    #[must_use]
    pub fn waiting(&self) -> bool {
        self.waiting
    }

    /// Moves the head to output frame `k` (clamped to the schedule) and resets the clock's
    /// fraction of a frame.
    pub fn seek(&mut self, k: usize) {
        self.head = k.min(self.player.len().saturating_sub(1));
        self.clock = 0.0;
    }

    /// Moves the head to the frame at `seconds` into the schedule (clamped; a negative or
    /// non-finite time seeks to the start).
    pub fn seek_seconds(&mut self, seconds: f64) {
        let k = seconds * self.schedule().fps;
        self.seek(if k.is_finite() && k > 0.0 {
            k.round() as usize
        } else {
            0
        });
    }

    /// Steps the head by up to `n` output frames; under [`WaitPolicy::Hold`] it stops before a
    /// frame whose registration is not ready (and [`Performance::waiting`] says so). Returns
    /// the frames stepped.
    pub fn step(&mut self, n: usize) -> usize {
        let mut stepped = 0;
        for _ in 0..n {
            let next = self.head + 1;
            if next >= self.player.len() {
                break;
            }
            if self.wait == WaitPolicy::Hold && !self.hard_cut && !self.player.is_ready(next) {
                self.waiting = true;
                return stepped;
            }
            self.waiting = false;
            self.head = next;
            stepped += 1;
        }
        stepped
    }

    /// Advances the clock by `dt_s` seconds (scaled by the speed, while playing) and steps the
    /// head by the whole frames it has accumulated, at most [`MAX_FRAMES_PER_TICK`]. Returns
    /// the frames stepped. A `dt_s` that is not finite and positive steps nothing.
    pub fn advance(&mut self, dt_s: f64) -> usize {
        if !(self.playing && dt_s.is_finite() && dt_s > 0.0) {
            return 0;
        }
        self.clock += dt_s * self.schedule().fps * self.speed;
        let n = self.clock.floor();
        self.clock -= n;
        self.step((n as usize).min(MAX_FRAMES_PER_TICK))
    }

    /// Replaces the schedule (a live re-plan), keeping the registrations it still uses
    /// ([`SchedulePlayer::set_schedule`]); the head stays (clamped to the new length).
    ///
    /// # Errors
    /// As [`SchedulePlayer::set_schedule`]; on error the old schedule stays.
    pub fn set_schedule(&mut self, schedule: Schedule) -> Result<()> {
        self.player.set_schedule(schedule)?;
        self.head = self.head.min(self.player.len().saturating_sub(1));
        Ok(())
    }

    /// The clip frame a hard cut shows at output frame `k`: the outgoing frame until the middle
    /// of a transition window, then the incoming one.
    ///
    /// # Errors
    /// [`BlendError::SeekPastEnd`] for `k` past the schedule.
    pub fn hard_cut_frame(&self, k: usize) -> Result<FrameRef> {
        let r = self.recipe(k)?;
        Ok(match &r.transition {
            Some(t) if 2 * (t.step + 1) > t.len => t.incoming,
            _ => r.primary,
        })
    }

    /// Makes the texture of the frame under the head: a clip frame (lent by its source when it
    /// holds it decoded), or the blend of a transition frame
    /// ([`SchedulePlayer::frame_into`]); with the hard cut on, [`Performance::hard_cut_frame`].
    ///
    /// # Errors
    /// Whatever reading a clip frame or the registration fails with.
    pub fn prepare(&mut self) -> Result<()> {
        self.prepare_for(None)
    }

    /// [`Performance::prepare`] for a view that reads only the texels of `footprint`
    /// ([`facecore::render::Renderer::footprint_into`]): a transition frame is blended only
    /// there ([`SchedulePlayer::frame_footprint_into`]), and [`Performance::texels`] holds
    /// anything outside it. `None` makes every texel.
    ///
    /// # Errors
    /// As [`Performance::prepare`]; [`BlendError::Shape`] for a footprint of another texture
    /// size.
    pub fn prepare_for(&mut self, footprint: Option<&TexelFootprint>) -> Result<()> {
        let _frame = self.hold();
        let k = self.head;
        let plain = if self.hard_cut {
            Some(self.hard_cut_frame(k)?)
        } else {
            let r = self.recipe(k)?;
            r.transition.is_none().then_some(r.primary)
        };
        self.shown = match plain {
            Some(f) if self.lent(f).is_some() => {
                // Keep the registrations ahead coming as `frame_into` would.
                self.player.prefetch(k);
                Shown::Clip(f)
            }
            Some(f) => {
                self.player.prefetch(k);
                Shown::Decoded(self.player.clip_frame(f)?)
            }
            None => {
                let of = self.blend_identity(k);
                let held = match (&self.blended_of, &of) {
                    (Some((k0, r0, t0, f0)), Some((k1, r1, t1))) => {
                        (k0, r0, t0) == (k1, r1, t1) && (f0.is_none() || f0.as_ref() == footprint)
                    }
                    _ => false,
                };
                if held {
                    self.player.prefetch(k);
                } else {
                    self.blended_of = None;
                    self.player
                        .frame_footprint_into(k, footprint, &mut self.blended)?;
                    self.blended_of = of.map(|(k, r, t)| (k, r, t, footprint.cloned()));
                }
                Shown::Blended
            }
        };
        Ok(())
    }

    /// With [`crate::PlayerConfig::frames_first`], the background registration's pause for
    /// the frame being made.
    fn hold(&self) -> Option<crate::GateHold> {
        self.player
            .frames_first()
            .then(|| self.player.hold_background())
    }

    /// The frame, recipe and transition of transition frame `k` ([`BlendIdentity`]); `None`
    /// outside a transition.
    fn blend_identity(
        &self,
        k: usize,
    ) -> Option<(usize, facecore::FrameRecipe, facecore::Transition)> {
        let r = self.schedule().frames.get(k)?;
        let t = self
            .schedule()
            .transitions
            .get(r.transition.as_ref()?.transition_index)?;
        Some((k, r.clone(), t.clone()))
    }

    fn recipe(&self, k: usize) -> Result<&facecore::FrameRecipe> {
        self.schedule()
            .frames
            .get(k)
            .ok_or(BlendError::SeekPastEnd {
                frame: k,
                frames: self.player.len(),
            })
    }

    fn lent(&self, f: FrameRef) -> Option<Texels<'_>> {
        self.player.clips().get(f.clip)?.texels(f.frame)
    }

    /// The texture [`Performance::prepare`] made (empty before the first call).
    #[must_use]
    pub fn texels(&self) -> Texels<'_> {
        match &self.shown {
            Shown::Clip(f) => self
                .lent(*f)
                .unwrap_or_else(|| Texels::F32(self.blended.view())),
            Shown::Decoded(img) => Texels::F32(img.view()),
            Shown::Nothing | Shown::Blended => Texels::F32(self.blended.view()),
        }
    }

    /// Renders the frame under the head onto `mesh` at `base` (its rotation and translation;
    /// the weights are the frame's, [`Performance::weights_into`]) seen from `view`: the view
    /// is rasterized first, so a transition frame is blended only where the view reads it
    /// ([`Performance::prepare_for`] with [`Renderer::footprint_into`]), then shaded. The
    /// picture is the one of [`Performance::prepare`] and [`Renderer::render_texels_into`],
    /// bit for bit; afterwards [`Performance::texels`] holds the footprint's texels only.
    /// With [`crate::PlayerConfig::frames_first`] the background registration pauses
    /// meanwhile ([`SchedulePlayer::hold_background`]).
    ///
    /// # Errors
    /// As [`Renderer::render_texels_into`] and [`Performance::prepare_for`].
    pub fn render_into(
        &mut self,
        renderer: &mut Renderer,
        mesh: &TriMesh,
        base: &Pose,
        view: &View,
        opts: &RenderOptions,
        out: &mut Image,
    ) -> Result<()> {
        let _frame = self.hold();
        self.pose.clone_from(base);
        self.player.weights_into(self.head, &mut self.pose.blend)?;
        renderer.rasterize(mesh, &self.pose, view, opts)?;
        let (w, h, _) = self.player.frame_shape();
        let mut fp = match self.footprint.take() {
            Some(f) if f.size() == (w, h) => f,
            _ => TexelFootprint::empty(w, h, facecore::footprint::DEFAULT_TILE)?,
        };
        renderer.footprint_into(mesh, &mut fp)?;
        let r = self.prepare_for(Some(&fp));
        self.footprint = Some(fp);
        r?;
        renderer.shade_into(mesh, self.texels(), &opts.background, out)?;
        Ok(())
    }

    /// The blendshape weights of the frame under the head ([`SchedulePlayer::weights_into`]).
    ///
    /// # Errors
    /// As [`SchedulePlayer::weights_into`].
    pub fn weights_into(&self, out: &mut Vec<f64>) -> Result<()> {
        self.player.weights_into(self.head, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packed::PackedClip;
    use crate::player::{PlayerConfig, SpeedChoice, chain_schedule};
    use crate::speed_map::SpeedMap;
    use crate::spread::WarpRamp;
    use crate::test_pair::warped_pair;
    use facecore::{FrameSource, Label};

    const N: usize = 32;
    const CLIP: usize = 10;
    const WINDOW: usize = 4;

    /// Two packed clips of distinct frames (a ramp of brightness over the reference pair), a
    /// 4-frame window between them at 30 fps.
    fn performance(wait: WaitPolicy, background: bool) -> Performance<PackedClip> {
        let pair = warped_pair(N, 1.0, 3, 7);
        let clip = |base: &Image| {
            let frames: Vec<Image> = (0..CLIP)
                .map(|f| base.mapv(|v| (v * (0.5 + 0.05 * f as f32)).min(1.0)))
                .collect();
            PackedClip::pack(&frames).expect("test step")
        };
        let clips = vec![clip(&pair.last), clip(&pair.first)];
        let labels = [
            (Label::new("a").expect("label"), CLIP),
            (Label::new("b").expect("label"), CLIP),
        ];
        let schedule = chain_schedule(&labels, WINDOW, WarpRamp::Linear, 30.0).expect("schedule");
        let mut cfg = PlayerConfig {
            background,
            ..PlayerConfig::default()
        };
        cfg.transition.registration.spacing = 4.0;
        cfg.speed = SpeedChoice::Map(SpeedMap::uniform(N, N, 0.5).expect("speed"));
        let player = SchedulePlayer::new(schedule, clips, pair.mask.clone(), cfg).expect("player");
        Performance::new(player, wait)
    }

    #[test]
    fn the_frame_rate_starts_at_the_first_interval_and_moves_a_tenth_of_the_way() {
        use std::time::Duration;
        let t0 = Instant::now();
        let mut r = FrameRate::default();
        r.tick(t0);
        assert!(r.fps().abs() < 1e-12, "one tick has no rate");
        r.tick(t0 + Duration::from_millis(20));
        assert!((r.fps() - 50.0).abs() < 1e-9);
        // A tick 10 ms later (100 fps) moves the estimate a tenth of the way: 55.
        r.tick(t0 + Duration::from_millis(30));
        assert!((r.fps() - 55.0).abs() < 1e-9);
        // A repeated instant changes nothing.
        r.tick(t0 + Duration::from_millis(30));
        assert!((r.fps() - 55.0).abs() < 1e-9);
    }

    #[test]
    fn the_clock_steps_whole_frames_at_the_speed_and_never_more_than_the_cap() {
        let mut p = performance(WaitPolicy::Block, false);
        // 30 fps: 0.05 s is 1.5 frames; the half frame carries over.
        assert_eq!(p.advance(0.05), 1);
        assert_eq!(p.advance(0.05), 2);
        assert_eq!(p.head(), 3);
        p.set_speed(2.0).expect("speed");
        assert_eq!(p.advance(1.0 / 30.0), 2);
        assert!(p.set_speed(0.0).is_err() && p.set_speed(f64::NAN).is_err());
        assert!((p.speed() - 2.0).abs() < 1e-12);
        // A stall of a second steps at most the cap.
        p.seek(0);
        assert_eq!(p.advance(1.0), MAX_FRAMES_PER_TICK);
        // Paused, or a bad dt: nothing moves.
        p.set_playing(false);
        assert_eq!(p.advance(0.5), 0);
        p.set_playing(true);
        assert_eq!(p.advance(f64::NAN) + p.advance(-1.0), 0);
        // The end holds.
        p.seek(usize::MAX);
        assert_eq!(p.head(), p.player().len() - 1);
        assert_eq!(p.step(3), 0);
        assert_eq!(p.next_at(), p.player().len());
        p.seek_seconds(0.2);
        assert_eq!(p.head(), 6);
    }

    #[test]
    fn prepared_textures_are_the_schedule_players_frames_lent_or_blended() {
        let mut p = performance(WaitPolicy::Block, false);
        let mut reference = performance(WaitPolicy::Block, false);
        let mut expected = Image::zeros((N, N, 3));
        let mut lent = 0;
        for k in 0..p.player().len() {
            p.seek(k);
            p.prepare().expect("prepare");
            reference
                .player_mut()
                .frame_into(k, &mut expected)
                .expect("frame");
            let t = p.texels();
            lent += usize::from(matches!(t, Texels::U8 { .. }));
            let got = t.to_image();
            assert!(
                got.iter()
                    .zip(expected.iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "frame {k}"
            );
        }
        // Every frame outside the window is lent by the packed clip (no f32 copy).
        assert_eq!(lent, p.player().len() - WINDOW);
    }

    /// A transition frame held on screen is blended once; a re-plan that changes what the
    /// frame under the head is made of is blended anew.
    #[test]
    fn a_held_transition_frame_is_kept_until_its_recipe_changes() {
        let mut p = performance(WaitPolicy::Block, false);
        let k = p.schedule().transitions[0].start + 1;
        p.seek(k);
        p.prepare().expect("prepare");
        let first = p.texels().to_image();
        // Scribble on the buffer: a second prepare of the same frame must not blend again.
        p.blended.fill(-1.0);
        p.prepare().expect("prepare");
        assert!(
            p.texels()
                .to_image()
                .iter()
                .all(|&v| v.to_bits() == (-1.0f32).to_bits())
        );
        // A schedule whose window is longer: frame k is another step of another transition.
        let labels = [
            (Label::new("a").expect("label"), CLIP),
            (Label::new("b").expect("label"), CLIP),
        ];
        let longer = chain_schedule(&labels, WINDOW + 2, WarpRamp::Linear, 30.0).expect("schedule");
        assert_ne!(longer.frames[k], p.schedule().frames[k]);
        p.set_schedule(longer).expect("re-plan");
        p.prepare().expect("prepare");
        let mut expected = Image::zeros((N, N, 3));
        p.player_mut().frame_into(k, &mut expected).expect("frame");
        let got = p.texels().to_image();
        assert!(
            got.iter()
                .zip(expected.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
        assert!(
            got.iter()
                .zip(first.iter())
                .any(|(a, b)| a.to_bits() != b.to_bits())
        );
    }

    /// A frame prepared for a footprint holds the whole blend inside it; another footprint
    /// blends again.
    #[test]
    fn a_frame_prepared_for_a_footprint_is_the_blend_there() {
        let mut p = performance(WaitPolicy::Block, false);
        let mut reference = performance(WaitPolicy::Block, false);
        let k = p.schedule().transitions[0].start + 2;
        let mut whole = Image::zeros((N, N, 3));
        reference
            .player_mut()
            .frame_into(k, &mut whole)
            .expect("frame");
        p.seek(k);
        let mut left = TexelFootprint::empty(N, N, 4).expect("footprint");
        left.mark(0, 0, 9, N - 1);
        let mut right = TexelFootprint::empty(N, N, 4).expect("footprint");
        right.mark(20, 0, N - 1, N - 1);
        for fp in [&left, &right] {
            p.prepare_for(Some(fp)).expect("prepare");
            let got = p.texels().to_image();
            for ((r, c, k), v) in got.indexed_iter() {
                if fp.contains(c, r) {
                    assert_eq!(v.to_bits(), whole[[r, c, k]].to_bits());
                }
            }
        }
        let wrong = TexelFootprint::empty(N + 1, N, 4).expect("footprint");
        assert!(p.prepare_for(Some(&wrong)).is_err());
    }

    /// Rendering a view with the footprint blend gives the picture of the whole blend, bit
    /// for bit, at every frame of a window and from several views.
    #[test]
    fn a_view_rendered_from_its_footprint_is_the_view_of_the_whole_frame() {
        use facecore::synthetic::{SyntheticActor, SyntheticConfig};
        let actor = SyntheticActor::new(SyntheticConfig::small()).expect("actor");
        let tex = 48;
        let clip = |f0: usize| {
            let frames: Vec<Image> = (f0..f0 + CLIP).map(|f| actor.texture(f, tex)).collect();
            PackedClip::pack(&frames).expect("pack")
        };
        let labels = [
            (Label::new("a").expect("label"), CLIP),
            (Label::new("b").expect("label"), CLIP),
        ];
        let schedule = chain_schedule(&labels, WINDOW, WarpRamp::Linear, 30.0).expect("schedule");
        let mask = facecore::TexelMap::new(&actor.mesh, tex, tex)
            .expect("texel map")
            .valid_mask();
        let mut cfg = PlayerConfig {
            background: false,
            ..PlayerConfig::default()
        };
        cfg.transition.registration.spacing = 8.0;
        let player =
            SchedulePlayer::new(schedule, vec![clip(0), clip(CLIP)], mask, cfg).expect("player");
        let mut p = Performance::new(player, WaitPolicy::Block);
        let weights = [0, CLIP]
            .map(|f0| (f0..f0 + CLIP).map(|f| vec![actor.jaw_weight(f)]).collect())
            .to_vec();
        p.player_mut()
            .set_weights(crate::player::ClipWeights::new(weights).expect("weights"))
            .expect("weights");
        let opts = RenderOptions {
            width: 80,
            height: 60,
            ..RenderOptions::default()
        };
        let base = actor.pose(0);
        let start = p.schedule().transitions[0].start;
        let (mut renderer, mut reference) = (Renderer::new(), Renderer::new());
        let (mut got, mut want) = (Image::zeros((0, 0, 3)), Image::zeros((0, 0, 3)));
        for k in start..start + WINDOW {
            for t in [0.0, 0.3, 0.6] {
                let view = View::orbit(t, 50.0);
                p.seek(k);
                p.render_into(&mut renderer, &actor.mesh, &base, &view, &opts, &mut got)
                    .expect("render");
                p.prepare().expect("prepare");
                let mut pose = base.clone();
                p.weights_into(&mut pose.blend).expect("weights");
                reference
                    .render_texels_into(&actor.mesh, &pose, &view, p.texels(), &opts, &mut want)
                    .expect("render");
                assert!(
                    got.iter()
                        .zip(want.iter())
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "frame {k}, view {t}"
                );
            }
        }
    }

    #[test]
    fn the_hard_cut_switches_clips_at_the_middle_of_the_window() {
        let mut p = performance(WaitPolicy::Block, false);
        p.set_hard_cut(true);
        let start = p.schedule().transitions[0].start;
        for step in 0..WINDOW {
            let k = start + step;
            p.seek(k);
            p.prepare().expect("prepare");
            let f = p.hard_cut_frame(k).expect("frame");
            // Outgoing for the first half of the window, incoming for the second.
            assert_eq!(f.clip, usize::from(2 * (step + 1) > WINDOW), "step {step}");
            let truth = p.player().clips()[f.clip].frame(f.frame).expect("frame");
            assert_eq!(p.texels().to_image(), truth);
        }
        assert!(p.hard_cut_frame(p.player().len()).is_err());
    }

    #[test]
    fn hold_waits_for_a_registration_and_block_makes_it() {
        // No background worker: under Hold the registration never arrives by itself.
        let mut p = performance(WaitPolicy::Hold, false);
        let start = p.schedule().transitions[0].start;
        p.seek(start - 1);
        assert_eq!(p.step(2), 0);
        assert!(p.waiting());
        assert_eq!(p.head(), start - 1);
        // Once the registration exists, the head goes on.
        p.player_mut().blender(0).expect("registration");
        assert_eq!(p.step(2), 2);
        assert!(!p.waiting());
        // Block makes it on demand.
        let mut b = performance(WaitPolicy::Block, false);
        b.seek(start - 1);
        assert_eq!(b.step(2), 2);
        b.prepare().expect("blend");
        assert!(b.player().transition_ready(0));
    }
}
