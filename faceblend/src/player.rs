//! Playing a [`Schedule`]: any output frame, in order or by seeking, with each transition's
//! registration (eq. 21) made once and kept only while it can be shown.
//!
//! A [`SchedulePlayer`] owns the texture clips (any [`FrameSource`]), the validity mask and the
//! schedule. [`SchedulePlayer::frame_into`] writes output frame `k`: outside a transition the
//! recipe's clip frame, inside one the blend of [`TransitionBlender::blend_into`] (warp spread
//! over the window, speed-map dissolve, §5). Output frame `k` depends on the schedule and the
//! clips only — never on which frames were shown before — so scrubbing gives the pixels of
//! playing through, bit for bit.
//!
//! # Blender lifetimes
//! A transition's blender is keyed by its `(from, to)` reference frames ([`TransitionKey`]),
//! not by its index, so two transitions between the same reference frames share one
//! registration and [`SchedulePlayer::set_schedule`] keeps every blender whose pair the new
//! schedule still uses. The player *wants* the blenders of the transition being shown, the one
//! before it (scrubbing back) and the next ones, at most [`PlayerConfig::blenders`] in all;
//! blenders it does not want are dropped first when room is needed. Decoded clip frames sit
//! in a small least-recently-used cache of [`PlayerConfig::frames`] entries. Memory is
//! therefore bounded by the two cache sizes, whatever the schedule's length.
//!
//! # Background registration
//! With [`PlayerConfig::background`] (the default) a worker thread registers the wanted
//! transitions ahead of the playhead, nearest first. [`SchedulePlayer::is_ready`] and
//! [`SchedulePlayer::transition_ready`] say whether a frame can be shown without waiting for a
//! registration (a GUI can stay in the current clip until then). A frame whose registration is
//! not ready makes it on the calling thread (or waits for the worker if it is already on it);
//! the blender is the same either way — registration does not depend on the thread it runs on.
//! By default ([`BackgroundPriority::Idle`]) the worker runs at the system's idle priority on
//! a one-thread pool of its own, so on a machine with few cores the frames keep their cores and a
//! registration takes what they leave. With [`PlayerConfig::frames_first`] (the default) it
//! also pauses while a [`crate::Performance`] makes a frame ([`SchedulePlayer::hold_background`],
//! [`crate::gate`]): priorities share out cores, not a core's caches and memory bandwidth,
//! which a registration beside the frame halves.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use facecore::{
    ClipSpan, FrameRef, FrameSource, Image, Pose, Schedule, ShapeMismatch, TexelFootprint,
};
use ndarray::Array2;

use crate::error::{BlendError, Result};
use crate::gate::{self, FrameGate, GateHold};
use crate::registration::RegistrationReport;
use crate::score::TransitionScorer;
use crate::speed_map::{AutoSpeedConfig, SpeedMap};
use crate::transition::{TransitionBlender, TransitionConfig};

/// The identity of a registration: a transition's outgoing and incoming reference frames
/// ([`facecore::Transition::from`], [`facecore::Transition::to`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TransitionKey {
    /// The outgoing clip's reference frame `T_last`.
    pub from: FrameRef,
    /// The incoming clip's reference frame `T_first`.
    pub to: FrameRef,
}

impl TransitionKey {
    /// The key of a schedule's transition.
    #[must_use]
    pub fn of(t: &facecore::Transition) -> Self {
        TransitionKey {
            from: t.from,
            to: t.to,
        }
    }
}

/// Where the dissolve's speed map comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum SpeedChoice {
    /// [`SpeedMap::automatic`] from each registered pair.
    Automatic(AutoSpeedConfig),
    /// One given map for every transition (the mask's size).
    Map(SpeedMap),
}

impl Default for SpeedChoice {
    fn default() -> Self {
        SpeedChoice::Automatic(AutoSpeedConfig::default())
    }
}

/// Options of a [`SchedulePlayer`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlayerConfig {
    /// Registration, inverse field and dissolve durations of every transition.
    pub transition: TransitionConfig,
    /// The speed map of the dissolve.
    pub speed: SpeedChoice,
    /// Decoded clip frames kept (least recently used dropped first). Default 6: a transition
    /// frame reads two, and the reference frames are read once more.
    pub frames: usize,
    /// Transition blenders kept (two dense fields each). Default 3: the transition shown, the
    /// one before it and the next.
    pub blenders: usize,
    /// Register the wanted transitions on a background thread. Default on.
    pub background: bool,
    /// How that thread shares the machine with the frames. Default
    /// [`BackgroundPriority::Idle`].
    pub background_priority: BackgroundPriority,
    /// A [`crate::Performance`] pauses the background registration while it makes a frame
    /// ([`SchedulePlayer::hold_background`]; the worker stops at its next checkpoint, within
    /// about a millisecond, [`crate::gate`]). Default on: in the `player` bench's scripted
    /// session the frame-time p99 is measured with and without (`docs/performance.md`). Only
    /// [`BackgroundPriority::Idle`] and [`BackgroundPriority::Low`] pause.
    pub frames_first: bool,
    /// Register and warp each transition (eq. 21, spread over the window). Off gives a plain
    /// speed-map dissolve of the unregistered frames — the baseline the paper improves on,
    /// for comparisons. Default on.
    pub warp: bool,
}

impl Default for PlayerConfig {
    fn default() -> Self {
        PlayerConfig {
            transition: TransitionConfig::default(),
            speed: SpeedChoice::default(),
            frames: 6,
            blenders: 3,
            background: true,
            background_priority: BackgroundPriority::Idle,
            frames_first: true,
            warp: true,
        }
    }
}

/// How the background registration thread of a [`SchedulePlayer`] shares the machine with
/// the thread that asks for frames. The blenders are the same bits whichever is chosen.
///
/// On the project's 2-core machine, a scripted 60 s session of the player at 59 fps (the
/// `player` bench, one sitting) measured frame-time p50 / p99 of 11.0 / 20.2 ms with `Idle`
/// and [`PlayerConfig::frames_first`], 12.3 / 26.2 ms with `Idle` alone, 11.6 / 20.8 ms with
/// `Low` and frames first, and 12.6 / 49.8 ms with `Normal`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackgroundPriority {
    /// One thread at the operating system's idle priority (Linux's `SCHED_IDLE`, the lowest
    /// priority elsewhere), its registrations kept off rayon's global pool: a registration only
    /// takes cores the frames leave free. On a machine kept busy by other programs it may wait
    /// for a long time (the player then stays in the clip it plays). Default.
    #[default]
    Idle,
    /// As [`BackgroundPriority::Idle`], at a low priority (nice 10 on Linux) instead: a
    /// registration progresses on a busy machine, and takes a larger share from the frames.
    Low,
    /// A thread at normal priority whose registrations use rayon's global pool: a registration
    /// is ready sooner on an idle machine, and competes with the frames on a busy one.
    Normal,
}

/// Where the background thread's registrations run: its own one-thread rayon pool at idle
/// priority, or the caller's pool.
struct Lane {
    #[cfg(feature = "rayon")]
    pool: Option<rayon::ThreadPool>,
}

impl Lane {
    /// Lowers the calling thread (the worker) and, with rayon, gives it a one-thread pool at
    /// the same priority, so the kernels' parallel loops inside a registration stay on it.
    /// Lowering is best effort: a system that refuses it leaves the normal priority.
    fn new(priority: BackgroundPriority) -> Self {
        if priority == BackgroundPriority::Normal {
            return Lane {
                #[cfg(feature = "rayon")]
                pool: None,
            };
        }
        lower_current_thread(priority);
        Lane {
            #[cfg(feature = "rayon")]
            pool: rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .thread_name(|_| "faceblend-register-pool".into())
                .start_handler(move |_| lower_current_thread(priority))
                .build()
                .ok(),
        }
    }

    fn run<T: Send>(&self, f: impl FnOnce() -> T + Send) -> T {
        #[cfg(feature = "rayon")]
        if let Some(pool) = &self.pool {
            return pool.install(f);
        }
        f()
    }
}

/// The cross-platform priority (0–99) of [`BackgroundPriority::Low`]: nice 10 on Linux.
const LOW_PRIORITY: u8 = 22;

/// Puts the calling thread at `priority` (best effort; an error leaves it as it was).
fn lower_current_thread(priority: BackgroundPriority) {
    use thread_priority::{ThreadPriority, ThreadPriorityValue, set_current_thread_priority};
    match priority {
        BackgroundPriority::Normal => {}
        BackgroundPriority::Low => {
            if let Ok(p) = ThreadPriorityValue::try_from(LOW_PRIORITY) {
                let _ = set_current_thread_priority(ThreadPriority::Crossplatform(p));
            }
        }
        BackgroundPriority::Idle => {
            #[cfg(target_os = "linux")]
            {
                use thread_priority::unix::{
                    NormalThreadSchedulePolicy, ThreadSchedulePolicy,
                    set_thread_priority_and_policy, thread_native_id,
                };
                let idle = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle);
                if set_thread_priority_and_policy(thread_native_id(), ThreadPriority::Min, idle)
                    .is_ok()
                {
                    return;
                }
            }
            let _ = set_current_thread_priority(ThreadPriority::Min);
        }
    }
}

/// Per clip, per frame, the blendshape weights `λ` (eq. 3) of the tracked source frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipWeights {
    clips: Vec<Vec<Vec<f64>>>,
    count: usize,
}

impl ClipWeights {
    /// Weights given directly: `clips[c][f]` holds the weights of frame `f` of clip `c`.
    ///
    /// # Errors
    /// [`BlendError::Weights`] when two frames hold different numbers of weights or a weight is
    /// not finite.
    pub fn new(clips: Vec<Vec<Vec<f64>>>) -> Result<Self> {
        let count = clips
            .iter()
            .flat_map(|c| c.first())
            .map(Vec::len)
            .next()
            .unwrap_or(0);
        for (ci, c) in clips.iter().enumerate() {
            for (f, w) in c.iter().enumerate() {
                if w.len() != count {
                    return Err(BlendError::Weights {
                        clip: ci,
                        message: format!(
                            "frame {f} has {} weights, the first frame {count}: give every \
                             frame one weight per blendshape",
                            w.len()
                        ),
                    });
                }
                if let Some(v) = w.iter().find(|v| !v.is_finite()) {
                    return Err(BlendError::Weights {
                        clip: ci,
                        message: format!("frame {f} has the weight {v}: weights must be finite"),
                    });
                }
            }
        }
        Ok(ClipWeights { clips, count })
    }

    /// The weights of each clip's source span: frame `f` of clip `c` is source frame
    /// `spans[c].first + f`, whose weights are `poses[spans[c].first + f].blend`.
    ///
    /// # Errors
    /// [`BlendError::Weights`] when a span runs past the poses, or as [`ClipWeights::new`].
    pub fn from_spans(spans: &[ClipSpan], poses: &[Pose]) -> Result<Self> {
        let clips = spans
            .iter()
            .enumerate()
            .map(|(ci, s)| {
                poses
                    .get(s.first..=s.last)
                    .map(|p| p.iter().map(|p| p.blend.clone()).collect())
                    .ok_or_else(|| BlendError::Weights {
                        clip: ci,
                        message: format!(
                            "its span {}..={} runs past the {} poses: pass a pose for every \
                             source frame",
                            s.first,
                            s.last,
                            poses.len()
                        ),
                    })
            })
            .collect::<Result<Vec<_>>>()?;
        Self::new(clips)
    }

    /// Number of weights per frame.
    #[must_use]
    pub fn count(&self) -> usize {
        self.count
    }

    /// Number of clips.
    #[must_use]
    pub fn clips(&self) -> usize {
        self.clips.len()
    }

    /// The weights of one clip frame, if present.
    #[must_use]
    pub fn at(&self, r: FrameRef) -> Option<&[f64]> {
        self.clips
            .get(r.clip)
            .and_then(|c| c.get(r.frame))
            .map(Vec::as_slice)
    }
}

/// What the worker thread and the player share.
struct Shared<S> {
    clips: Vec<S>,
    mask: Array2<bool>,
    transition: TransitionConfig,
    speed: SpeedChoice,
    warp: bool,
    state: Mutex<State>,
    changed: Condvar,
    /// Pauses the worker while frames are made.
    gate: FrameGate,
    frames_first: bool,
}

/// A blender with the time it was last used.
struct Entry {
    key: TransitionKey,
    blender: Arc<TransitionBlender>,
    used: u64,
}

/// The blender cache and the worker's queue.
struct State {
    /// Keys the player wants, most urgent first (at most `capacity`).
    wanted: Vec<TransitionKey>,
    ready: Vec<Entry>,
    /// Keys whose registration failed on the worker; the player remakes them on demand to
    /// return the error.
    failed: Vec<TransitionKey>,
    /// Keys being registered (by the worker or the player).
    working: Vec<TransitionKey>,
    capacity: usize,
    clock: u64,
    stop: bool,
}

impl State {
    fn get(&mut self, key: TransitionKey) -> Option<Arc<TransitionBlender>> {
        self.clock += 1;
        let now = self.clock;
        self.ready.iter_mut().find(|e| e.key == key).map(|e| {
            e.used = now;
            Arc::clone(&e.blender)
        })
    }

    fn contains(&self, key: TransitionKey) -> bool {
        self.ready.iter().any(|e| e.key == key)
    }

    /// Inserts a blender, dropping unwanted ones first, then the least recently used.
    fn insert(&mut self, key: TransitionKey, blender: Arc<TransitionBlender>) {
        if self.contains(key) {
            return;
        }
        while self.ready.len() >= self.capacity.max(1) {
            let victim = self
                .ready
                .iter()
                .enumerate()
                .min_by_key(|(_, e)| (self.wanted.contains(&e.key), e.used))
                .map(|(i, _)| i);
            match victim {
                Some(i) => {
                    self.ready.swap_remove(i);
                }
                None => break,
            }
        }
        self.clock += 1;
        self.ready.push(Entry {
            key,
            blender,
            used: self.clock,
        });
    }

    /// The next key the worker should register.
    fn next_job(&self) -> Option<TransitionKey> {
        self.wanted
            .iter()
            .copied()
            .find(|k| !self.contains(*k) && !self.failed.contains(k) && !self.working.contains(k))
    }
}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    // A panic while holding the lock leaves the cache consistent (every update is one push or
    // remove), so a poisoned lock is still usable.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl<S: FrameSource> Shared<S> {
    /// Registers one transition from its reference frames (or, without warping, makes the
    /// plain dissolve's blender with a zero field).
    fn make(&self, key: TransitionKey) -> Result<TransitionBlender> {
        let a = read(&self.clips, key.from)?;
        let b = read(&self.clips, key.to)?;
        if !self.warp {
            let (h, w, ch) = a.dim();
            let speed = match &self.speed {
                SpeedChoice::Map(s) => s.clone(),
                SpeedChoice::Automatic(auto) => {
                    SpeedMap::automatic(&a, &b, &self.mask, auto, self.transition.par)?
                }
            };
            let zero = ndarray::Array3::zeros((h, w, 2));
            return TransitionBlender::from_field(zero, ch, &speed, &self.transition);
        }
        match &self.speed {
            SpeedChoice::Map(s) => TransitionBlender::new(&a, &b, &self.mask, s, &self.transition),
            SpeedChoice::Automatic(auto) => {
                TransitionBlender::with_automatic_speed(&a, &b, &self.mask, auto, &self.transition)
            }
        }
    }
}

fn read<S: FrameSource>(clips: &[S], r: FrameRef) -> Result<Image> {
    let mut out = Image::zeros((0, 0, 0));
    read_into(clips, r, &mut out)?;
    Ok(out)
}

/// [`read`] into `out`'s buffer ([`FrameSource::frame_into`]).
fn read_into<S: FrameSource>(clips: &[S], r: FrameRef, out: &mut Image) -> Result<()> {
    // References were validated against the schedule; a source may still fail to read.
    match clips.get(r.clip) {
        Some(c) => Ok(c.frame_into(r.frame, out)?),
        None => Err(BlendError::UnknownClip {
            context: "a frame read".into(),
            clip: r.clip,
            clips: clips.len(),
        }),
    }
}

/// The worker: registers wanted keys until told to stop.
fn worker<S: FrameSource + Send + Sync>(shared: &Shared<S>, priority: BackgroundPriority) {
    let lane = Lane::new(priority);
    loop {
        let key = {
            let mut st = lock(&shared.state);
            loop {
                if st.stop {
                    return;
                }
                if let Some(k) = st.next_job() {
                    st.working.push(k);
                    break k;
                }
                st = shared
                    .changed
                    .wait(st)
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
            }
        };
        let made = lane.run(|| gate::scoped(&shared.gate, || shared.make(key)));
        let mut st = lock(&shared.state);
        st.working.retain(|k| *k != key);
        match made {
            Ok(b) => st.insert(key, Arc::new(b)),
            Err(_) => st.failed.push(key),
        }
        drop(st);
        shared.changed.notify_all();
    }
}

/// The parts of a transition frame.
struct Blend {
    blender: Arc<TransitionBlender>,
    incoming: Arc<Image>,
    step: facecore::TransitionStep,
}

/// A decoded clip frame with the time it was last used.
struct CachedFrame {
    at: FrameRef,
    image: Arc<Image>,
    used: u64,
}

/// Executes a [`Schedule`] over texture clips: any output frame, in order or by seeking.
///
/// # Example
/// Two clips of 12 frames (the reference pair repeated), a 3-frame transition between them.
/// ```
/// use facecore::Label;
/// use faceblend::{PlayerConfig, SchedulePlayer, SpeedChoice, SpeedMap, WarpRamp, chain_schedule, test_pair};
///
/// let pair = test_pair::warped_pair(64, 2.0, 3, 7);
/// let clips = vec![vec![pair.last.clone(); 12], vec![pair.first.clone(); 12]];
/// let labels = [(Label::new("neutral")?, 12), (Label::new("smile")?, 12)];
/// let schedule = chain_schedule(&labels, 3, WarpRamp::Linear, 30.0)?;
/// assert_eq!(schedule.len(), 21);
/// let mut cfg = PlayerConfig::default();
/// cfg.transition.registration.spacing = 4.0; // 16 at 1024²
/// cfg.speed = SpeedChoice::Map(SpeedMap::uniform(64, 64, 0.5)?);
/// let mut player = SchedulePlayer::new(schedule, clips, pair.mask.clone(), cfg)?;
/// let mut out = facecore::Image::zeros((64, 64, 3));
/// player.frame_into(10, &mut out)?; // inside the transition (output frames 9..12)
/// assert!(player.is_ready(10));
/// assert!(player.frame_into(21, &mut out).is_err()); // past the end
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct SchedulePlayer<S: FrameSource + Send + Sync + 'static> {
    shared: Arc<Shared<S>>,
    schedule: Schedule,
    /// Transition indices sorted by window start.
    order: Vec<usize>,
    weights: Option<ClipWeights>,
    frames: Vec<CachedFrame>,
    frame_capacity: usize,
    clock: u64,
    /// `(width, height, channels)` of every frame.
    shape: (usize, usize, usize),
    /// The buffer [`SchedulePlayer::frame_shared`] blends into.
    blended: Arc<Image>,
    worker: Option<JoinHandle<()>>,
}

impl<S: FrameSource + Send + Sync + 'static> std::fmt::Debug for SchedulePlayer<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SchedulePlayer")
            .field("frames", &self.schedule.len())
            .field("transitions", &self.schedule.transitions.len())
            .field("shape", &self.shape)
            .field("background", &self.worker.is_some())
            .finish_non_exhaustive()
    }
}

/// Checks every reference of `schedule` against `clips` and the first frame of every clip it
/// uses against the mask; returns `(width, height, channels)`.
fn validate<S: FrameSource>(
    schedule: &Schedule,
    clips: &[S],
    mask: &Array2<bool>,
) -> Result<(usize, usize, usize)> {
    if clips.len() != schedule.clips.len() {
        return Err(BlendError::ClipCount {
            expected: schedule.clips.len(),
            found: clips.len(),
        });
    }
    let mut used = vec![false; clips.len()];
    let mut check = |r: FrameRef, context: &dyn Fn() -> String| -> Result<()> {
        let Some(c) = schedule.clips.get(r.clip) else {
            return Err(BlendError::UnknownClip {
                context: context(),
                clip: r.clip,
                clips: schedule.clips.len(),
            });
        };
        if r.frame >= c.frames {
            return Err(BlendError::FrameOutOfRange {
                context: context(),
                clip: r.clip,
                label: c.label.clone(),
                frame: r.frame,
                frames: c.frames,
            });
        }
        used[r.clip] = true;
        Ok(())
    };
    for (k, recipe) in schedule.frames.iter().enumerate() {
        check(recipe.primary, &|| format!("output frame {k}"))?;
        if let Some(step) = &recipe.transition {
            check(step.incoming, &|| format!("output frame {k} (incoming)"))?;
            if step.transition_index >= schedule.transitions.len() {
                return Err(BlendError::UnknownTransition {
                    output_frame: k,
                    transition: step.transition_index,
                    transitions: schedule.transitions.len(),
                });
            }
            let progress_ok = |p: f64| (0.0..=1.0).contains(&p);
            if step.len == 0
                || !progress_ok(step.warp_progress)
                || !progress_ok(step.dissolve_progress)
            {
                return Err(BlendError::InvalidStep {
                    message: format!(
                        "output frame {k}: window length {}, warp progress {}, dissolve \
                         progress {} (a window needs at least one frame, progress lies in [0, 1])",
                        step.len, step.warp_progress, step.dissolve_progress
                    ),
                });
            }
        }
    }
    for (t, tr) in schedule.transitions.iter().enumerate() {
        check(tr.from, &|| format!("transition {t} (from)"))?;
        check(tr.to, &|| format!("transition {t} (to)"))?;
    }
    let (h, w) = mask.dim();
    let mut channels = None;
    for (ci, source) in clips.iter().enumerate() {
        if !used[ci] {
            continue;
        }
        let label = &schedule.clips[ci].label;
        if source.len() != schedule.clips[ci].frames {
            return Err(BlendError::ClipFrames {
                clip: ci,
                label: label.clone(),
                expected: schedule.clips[ci].frames,
                found: source.len(),
            });
        }
        let first = source.frame(0)?;
        let (fh, fw, fc) = first.dim();
        let expected_channels = *channels.get_or_insert(fc);
        if (fh, fw, fc) != (h, w, expected_channels) || fc == 0 {
            return Err(BlendError::Shape(ShapeMismatch::new(
                format!(
                    "frame 0 of clip {ci} ('{label}'), against the validity mask's size and the \
                     first clip's channels (build every clip at one texture size)"
                ),
                (w, h, expected_channels.max(1)),
                (fw, fh, fc),
            )));
        }
    }
    Ok((w, h, channels.unwrap_or(3)))
}

impl<S: FrameSource + Send + Sync + 'static> SchedulePlayer<S> {
    /// A player of `schedule` over `clips` (one source per [`Schedule::clips`] entry, in its
    /// order) whose textures hold data where `mask` is true.
    ///
    /// Everything is checked before any pixel is written: the clip count, every frame
    /// reference of the recipes and transitions, the frame count of every clip the schedule
    /// uses, and the size of each such clip's first frame against the mask (clips the schedule
    /// does not use are not read). The background worker, if configured, starts registering the
    /// first transitions at once.
    ///
    /// # Errors
    /// [`BlendError::ClipCount`], [`BlendError::UnknownClip`], [`BlendError::FrameOutOfRange`],
    /// [`BlendError::UnknownTransition`], [`BlendError::InvalidStep`],
    /// [`BlendError::ClipFrames`]; [`BlendError::Shape`] naming the clip and frame for a first
    /// frame of another size than the mask, and for a given speed map of another size;
    /// whatever reading a first frame fails with.
    pub fn new(
        schedule: Schedule,
        clips: Vec<S>,
        mask: Array2<bool>,
        cfg: PlayerConfig,
    ) -> Result<Self> {
        cfg.transition.dissolve.validate()?;
        let shape = validate(&schedule, &clips, &mask)?;
        if let SpeedChoice::Map(s) = &cfg.speed {
            if (s.width(), s.height()) != (shape.0, shape.1) {
                return Err(BlendError::size(
                    "speed map",
                    (shape.0, shape.1),
                    (s.width(), s.height()),
                ));
            }
        }
        let shared = Arc::new(Shared {
            clips,
            mask,
            transition: cfg.transition,
            speed: cfg.speed,
            warp: cfg.warp,
            gate: FrameGate::new(),
            frames_first: cfg.frames_first,
            state: Mutex::new(State {
                wanted: Vec::new(),
                ready: Vec::new(),
                failed: Vec::new(),
                working: Vec::new(),
                capacity: cfg.blenders.max(1),
                clock: 0,
                stop: false,
            }),
            changed: Condvar::new(),
        });
        let worker = if cfg.background {
            let s = Arc::clone(&shared);
            let priority = cfg.background_priority;
            // Without a thread (spawn failed) the player makes every registration on demand.
            std::thread::Builder::new()
                .name("faceblend-register".into())
                .spawn(move || worker(&s, priority))
                .ok()
        } else {
            None
        };
        let mut player = SchedulePlayer {
            shared,
            order: Vec::new(),
            schedule,
            weights: None,
            frames: Vec::new(),
            frame_capacity: cfg.frames.max(2),
            clock: 0,
            shape,
            blended: Arc::new(Image::zeros((0, 0, 0))),
            worker,
        };
        player.order = sorted_transitions(&player.schedule);
        player.prefetch(0);
        Ok(player)
    }

    /// Gives the per-clip blendshape weights used by [`SchedulePlayer::weights_into`].
    ///
    /// # Errors
    /// [`BlendError::Weights`] when the weights hold another number of clips than the
    /// schedule, or a clip the schedule uses another number of frames.
    pub fn set_weights(&mut self, weights: ClipWeights) -> Result<()> {
        check_weights(&self.schedule, &weights)?;
        self.weights = Some(weights);
        Ok(())
    }

    /// The schedule played.
    #[must_use]
    pub fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    /// The clips.
    #[must_use]
    pub fn clips(&self) -> &[S] {
        &self.shared.clips
    }

    /// The validity mask.
    #[must_use]
    pub fn mask(&self) -> &Array2<bool> {
        &self.shared.mask
    }

    /// Number of output frames.
    #[must_use]
    pub fn len(&self) -> usize {
        self.schedule.len()
    }

    /// Whether the schedule has no frames.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.schedule.is_empty()
    }

    /// `(width, height, channels)` of the output frames.
    #[must_use]
    pub fn frame_shape(&self) -> (usize, usize, usize) {
        self.shape
    }

    /// Replaces the schedule (live re-planning). Blenders whose `(from, to)` pair the new
    /// schedule still uses are kept, so a transition in progress is not registered again;
    /// the others are dropped.
    ///
    /// # Errors
    /// As [`SchedulePlayer::new`]; on error the old schedule stays.
    pub fn set_schedule(&mut self, schedule: Schedule) -> Result<()> {
        let shape = validate(&schedule, &self.shared.clips, &self.shared.mask)?;
        if shape != self.shape {
            return Err(BlendError::Shape(ShapeMismatch::new(
                "clips of the new schedule",
                self.shape,
                shape,
            )));
        }
        if let Some(w) = &self.weights {
            check_weights(&schedule, w)?;
        }
        let keys: Vec<TransitionKey> = schedule.transitions.iter().map(TransitionKey::of).collect();
        {
            let mut st = lock(&self.shared.state);
            st.ready.retain(|e| keys.contains(&e.key));
            st.failed.clear();
            st.wanted.clear();
        }
        self.schedule = schedule;
        self.order = sorted_transitions(&self.schedule);
        Ok(())
    }

    /// Tells the player that frames around `k` come next: the background worker registers the
    /// transition of frame `k` (if any), the one before and the next ones, nearest first.
    /// [`SchedulePlayer::frame_into`] calls it itself.
    pub fn prefetch(&mut self, k: usize) {
        let wanted = self.wanted_at(k);
        let mut st = lock(&self.shared.state);
        if st.wanted != wanted {
            st.wanted = wanted;
            drop(st);
            self.shared.changed.notify_all();
        }
    }

    /// The keys wanted with the playhead at `k`: the transition containing `k`, the last one
    /// before it, then the following ones, at most the blender capacity.
    fn wanted_at(&self, k: usize) -> Vec<TransitionKey> {
        let capacity = lock(&self.shared.state).capacity;
        let tr = &self.schedule.transitions;
        // First transition (by start) whose window has not ended at `k`.
        let next = self
            .order
            .partition_point(|&t| tr[t].start + tr[t].len <= k);
        let mut wanted = Vec::with_capacity(capacity);
        let mut push = |t: usize| {
            let key = TransitionKey::of(&tr[t]);
            if wanted.len() < capacity && !wanted.contains(&key) {
                wanted.push(key);
            }
        };
        if let Some(&t) = self.order.get(next) {
            push(t);
        }
        if next > 0 {
            push(self.order[next - 1]);
        }
        for &t in self.order.iter().skip(next + 1) {
            push(t);
        }
        wanted
    }

    /// Whether output frame `k` can be shown without waiting for a registration: outside a
    /// transition always, inside one when its blender exists. False past the end.
    #[must_use]
    pub fn is_ready(&self, k: usize) -> bool {
        match self.schedule.frames.get(k) {
            None => false,
            Some(r) => r
                .transition
                .as_ref()
                .is_none_or(|s| self.transition_ready(s.transition_index)),
        }
    }

    /// Whether transition `t`'s blender exists (false for an unknown `t`).
    #[must_use]
    pub fn transition_ready(&self, t: usize) -> bool {
        self.schedule
            .transitions
            .get(t)
            .is_some_and(|tr| lock(&self.shared.state).contains(TransitionKey::of(tr)))
    }

    /// The blender of transition `t`, registering it now if it is not ready (or waiting for
    /// the worker if it is on it).
    ///
    /// # Errors
    /// [`BlendError::InvalidParameter`] for an unknown `t`; whatever the registration fails
    /// with (an empty mask, a clip frame that cannot be read).
    pub fn blender(&mut self, t: usize) -> Result<Arc<TransitionBlender>> {
        let tr = self.schedule.transitions.get(t).ok_or_else(|| {
            BlendError::param(
                "transition",
                t,
                &format!(
                    "the schedule has {} transitions",
                    self.schedule.transitions.len()
                ),
            )
        })?;
        let key = TransitionKey::of(tr);
        self.blender_for(key)
    }

    fn blender_for(&mut self, key: TransitionKey) -> Result<Arc<TransitionBlender>> {
        let shared = &self.shared;
        {
            let mut st = lock(&shared.state);
            // Waiting for the worker: let it through a hold this thread may have taken.
            let mut bypass: Option<GateHold> = None;
            loop {
                if let Some(b) = st.get(key) {
                    return Ok(b);
                }
                if !st.working.contains(&key) {
                    break;
                }
                bypass.get_or_insert_with(|| shared.gate.bypass());
                st = shared
                    .changed
                    .wait(st)
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
            }
            st.working.push(key);
        }
        let made = shared.make(key).map(Arc::new);
        let mut st = lock(&shared.state);
        st.working.retain(|k| *k != key);
        if let Ok(b) = &made {
            st.failed.retain(|k| *k != key);
            st.insert(key, Arc::clone(b));
        }
        drop(st);
        shared.changed.notify_all();
        made
    }

    /// Pauses the background registration at its next checkpoint until the returned hold is
    /// dropped ([`crate::gate`]): take it around the work of a frame that must be on time. A
    /// frame that needs a registration the worker is making lets the worker through while it
    /// waits, so a hold never blocks this player.
    #[must_use = "the background registration resumes when the hold is dropped"]
    pub fn hold_background(&self) -> GateHold {
        self.shared.gate.hold()
    }

    /// Whether [`PlayerConfig::frames_first`] is on.
    #[must_use]
    pub fn frames_first(&self) -> bool {
        self.shared.frames_first
    }

    /// Number of blenders held now (at most [`PlayerConfig::blenders`]).
    #[must_use]
    pub fn blenders_held(&self) -> usize {
        lock(&self.shared.state).ready.len()
    }

    /// Number of decoded clip frames held now (at most [`PlayerConfig::frames`]).
    #[must_use]
    pub fn frames_held(&self) -> usize {
        self.frames.len()
    }

    /// The registration report of transition `t`, if its blender exists.
    #[must_use]
    pub fn report(&self, t: usize) -> Option<RegistrationReport> {
        let key = TransitionKey::of(self.schedule.transitions.get(t)?);
        let st = lock(&self.shared.state);
        st.ready
            .iter()
            .find(|e| e.key == key)
            .and_then(|e| e.blender.report().cloned())
    }

    /// A clip frame, from the cache or decoded.
    ///
    /// # Errors
    /// Whatever reading the frame fails with.
    pub fn clip_frame(&mut self, r: FrameRef) -> Result<Arc<Image>> {
        self.clock += 1;
        let now = self.clock;
        if let Some(e) = self.frames.iter_mut().find(|e| e.at == r) {
            e.used = now;
            return Ok(Arc::clone(&e.image));
        }
        // The least recently used frame makes room, and lends its buffer when nothing else
        // holds it.
        let mut buffer = None;
        if self.frames.len() >= self.frame_capacity {
            if let Some(i) = self
                .frames
                .iter()
                .enumerate()
                .min_by_key(|(_, e)| e.used)
                .map(|(i, _)| i)
            {
                buffer = Arc::try_unwrap(self.frames.swap_remove(i).image).ok();
            }
        }
        let mut image = buffer.unwrap_or_else(|| Image::zeros((0, 0, 0)));
        read_into(&self.shared.clips, r, &mut image)?;
        let image = Arc::new(image);
        self.frames.push(CachedFrame {
            at: r,
            image: Arc::clone(&image),
            used: now,
        });
        Ok(image)
    }

    /// The recipe of output frame `k`.
    fn recipe(&self, k: usize) -> Result<&facecore::FrameRecipe> {
        self.schedule.frames.get(k).ok_or(BlendError::SeekPastEnd {
            frame: k,
            frames: self.schedule.len(),
        })
    }

    /// What output frame `k` is made of: its primary frame and, inside a transition, the
    /// blender, the incoming frame and the step.
    fn sources(&mut self, k: usize) -> Result<(Arc<Image>, Option<Blend>)> {
        let recipe = self.recipe(k)?.clone();
        self.prefetch(k);
        let primary = self.clip_frame(recipe.primary)?;
        let Some(step) = recipe.transition else {
            return Ok((primary, None));
        };
        let key = TransitionKey::of(&self.schedule.transitions[step.transition_index]);
        let blender = self.blender_for(key)?;
        let incoming = self.clip_frame(step.incoming)?;
        Ok((
            primary,
            Some(Blend {
                blender,
                incoming,
                step,
            }),
        ))
    }

    /// Writes output frame `k` into `out` (reshaped to [`SchedulePlayer::frame_shape`] if it
    /// has another shape). Any `k` in any order; the pixels depend on `k` only.
    ///
    /// # Errors
    /// [`BlendError::SeekPastEnd`] for `k ≥ len()`; whatever reading a clip frame or the
    /// transition's registration fails with.
    pub fn frame_into(&mut self, k: usize, out: &mut Image) -> Result<()> {
        self.frame_footprint_into(k, None, out)
    }

    /// [`SchedulePlayer::frame_into`] for the texels of `footprint` only (all when `None`):
    /// inside a transition only its tiles are blended
    /// ([`TransitionBlender::blend_footprint_into`]), the rest of `out` holds whatever it held;
    /// a clip frame is copied whole. What a view needs: the tiles it reads
    /// ([`facecore::render::Renderer::footprint_into`]).
    ///
    /// # Errors
    /// As [`SchedulePlayer::frame_into`]; [`BlendError::Shape`] for a footprint of another
    /// texture size.
    pub fn frame_footprint_into(
        &mut self,
        k: usize,
        footprint: Option<&TexelFootprint>,
        out: &mut Image,
    ) -> Result<()> {
        let (primary, blend) = self.sources(k)?;
        let (w, h, c) = self.shape;
        if out.dim() != (h, w, c) {
            *out = Image::zeros((h, w, c));
        }
        match (blend, footprint) {
            (None, _) => out.assign(&*primary),
            (Some(b), None) => b.blender.blend_into(&primary, &b.incoming, &b.step, out)?,
            (Some(b), Some(f)) => {
                b.blender
                    .blend_footprint_into(&primary, &b.incoming, &b.step, f, out)?;
            }
        }
        Ok(())
    }

    /// Output frame `k` without a copy: outside a transition the cached clip frame itself,
    /// inside one a buffer of the player's, blended in place (reused when the caller has
    /// dropped the previous frame's `Arc`). The same pixels as [`SchedulePlayer::frame_into`].
    ///
    /// # Errors
    /// As [`SchedulePlayer::frame_into`].
    pub fn frame_shared(&mut self, k: usize) -> Result<Arc<Image>> {
        let (primary, blend) = self.sources(k)?;
        let Some(b) = blend else {
            return Ok(primary);
        };
        let (w, h, c) = self.shape;
        let buf = Arc::make_mut(&mut self.blended);
        if buf.dim() != (h, w, c) {
            *buf = Image::zeros((h, w, c));
        }
        b.blender.blend_into(&primary, &b.incoming, &b.step, buf)?;
        Ok(Arc::clone(&self.blended))
    }

    /// Allocating twin of [`SchedulePlayer::frame_into`].
    ///
    /// # Errors
    /// As [`SchedulePlayer::frame_into`].
    pub fn frame(&mut self, k: usize) -> Result<Image> {
        let (w, h, c) = self.shape;
        let mut out = Image::zeros((h, w, c));
        self.frame_into(k, &mut out)?;
        Ok(out)
    }

    /// Scores output frame `k` (`frame`, as [`SchedulePlayer::frame_into`] wrote it, or as it
    /// was stored): its change from the previous frame pushed; at a window's first frame the
    /// hard cut between the transition's reference frames and its registration residuals; at
    /// a window's middle frame its ghosting against the two frames it blends. Push the frames
    /// in playing order; push the clips' own frames with
    /// [`TransitionScorer::push_clip_frame`].
    ///
    /// # Errors
    /// [`BlendError::SeekPastEnd`] for `k ≥ len()`; a frame of another size than the mask;
    /// whatever reading a clip frame or the registration fails with.
    pub fn score_frame(
        &mut self,
        k: usize,
        frame: &Image,
        scorer: &mut TransitionScorer,
    ) -> Result<()> {
        let recipe = self.recipe(k)?.clone();
        scorer.push_output(&recipe, frame)?;
        let Some(step) = &recipe.transition else {
            return Ok(());
        };
        if step.step == 0 {
            let tr = self.schedule.transitions[step.transition_index].clone();
            let blender = self.blender(step.transition_index)?;
            if let Some(r) = blender.report() {
                scorer.push_registration(r);
            }
            let (a, b) = (self.clip_frame(tr.from)?, self.clip_frame(tr.to)?);
            scorer.push_hard_cut(&a, &b)?;
        }
        if crate::score::is_middle(&recipe) {
            let (a, b) = (
                self.clip_frame(recipe.primary)?,
                self.clip_frame(step.incoming)?,
            );
            scorer.push_middle(frame, &a, &b)?;
        }
        Ok(())
    }

    /// The blendshape weights of output frame `k` into `out`: the primary frame's tracked
    /// weights, dissolved towards the incoming frame's by the dissolve progress inside a
    /// transition. Clip frames are found by their clip index in the schedule, never by label.
    ///
    /// # Errors
    /// [`BlendError::NoWeights`] without [`SchedulePlayer::set_weights`];
    /// [`BlendError::SeekPastEnd`] for `k ≥ len()`.
    pub fn weights_into(&self, k: usize, out: &mut Vec<f64>) -> Result<()> {
        let w = self.weights.as_ref().ok_or(BlendError::NoWeights)?;
        let recipe = self.recipe(k)?;
        out.clear();
        // References were checked against the weights in `set_weights` / `set_schedule`.
        let a = w.at(recipe.primary).unwrap_or(&[]);
        match &recipe.transition {
            None => out.extend_from_slice(a),
            Some(s) => {
                let b = w.at(s.incoming).unwrap_or(&[]);
                let t = s.dissolve_progress;
                out.extend(a.iter().zip(b).map(|(x, y)| x * (1.0 - t) + y * t));
            }
        }
        Ok(())
    }

    /// Allocating twin of [`SchedulePlayer::weights_into`].
    ///
    /// # Errors
    /// As [`SchedulePlayer::weights_into`].
    pub fn weights(&self, k: usize) -> Result<Vec<f64>> {
        let mut out = Vec::new();
        self.weights_into(k, &mut out)?;
        Ok(out)
    }
}

impl<S: FrameSource + Send + Sync + 'static> Drop for SchedulePlayer<S> {
    fn drop(&mut self) {
        lock(&self.shared.state).stop = true;
        self.shared.changed.notify_all();
        if let Some(h) = self.worker.take() {
            // A worker that panicked has nothing left to clean up.
            let _ = h.join();
        }
    }
}

/// A schedule that plays `clips` (label and frame count each) whole, one after another, with a
/// transition window of `window` frames between each pair: the last `window` frames of a clip
/// overlap the first `window` of the next, registered from the outgoing clip's last frame onto
/// the incoming clip's first. The simplest playlist, for tests, benches and examples; planned
/// schedules come from `facegraph`.
///
/// # Errors
/// [`BlendError::WindowTooLong`] when a clip holds fewer than `window` frames (or `2·window`
/// for a clip with a transition at both ends); [`BlendError::InvalidParameter`] for `fps` not
/// finite and positive.
pub fn chain_schedule(
    clips: &[(facecore::Label, usize)],
    window: usize,
    ramp: crate::spread::WarpRamp,
    fps: f64,
) -> Result<Schedule> {
    crate::error::check_positive("fps", fps, false)?;
    let mut frames = Vec::new();
    let mut transitions = Vec::new();
    let last = clips.len().saturating_sub(1);
    for (ci, (_, n)) in clips.iter().enumerate() {
        let head = if ci > 0 { window } else { 0 };
        let tail = if ci < last { window } else { 0 };
        if head + tail > *n {
            return Err(BlendError::WindowTooLong {
                window,
                which: if ci > 0 { "incoming" } else { "outgoing" },
                clip_frames: *n,
            });
        }
        frames.extend((head..n - tail).map(|f| facecore::FrameRecipe {
            primary: FrameRef { clip: ci, frame: f },
            transition: None,
        }));
        if tail > 0 {
            let t = transitions.len();
            transitions.push(facecore::Transition {
                from: FrameRef {
                    clip: ci,
                    frame: n - 1,
                },
                to: FrameRef {
                    clip: ci + 1,
                    frame: 0,
                },
                start: frames.len(),
                len: window,
                shortened: false,
            });
            for step in crate::spread::window_steps(t, ci + 1, 0, window, ramp) {
                frames.push(facecore::FrameRecipe {
                    primary: FrameRef {
                        clip: ci,
                        frame: n - tail + step.step,
                    },
                    transition: Some(step),
                });
            }
        }
    }
    Ok(Schedule {
        fps,
        clips: clips
            .iter()
            .map(|(label, n)| facecore::schedule::ScheduledClip {
                label: label.clone(),
                frames: *n,
                name: label.to_string(),
            })
            .collect(),
        frames,
        transitions,
    })
}

fn sorted_transitions(schedule: &Schedule) -> Vec<usize> {
    let mut order: Vec<usize> = (0..schedule.transitions.len()).collect();
    order.sort_by_key(|&t| (schedule.transitions[t].start, t));
    order
}

/// Checks that `weights` covers every clip `schedule` uses, frame for frame.
fn check_weights(schedule: &Schedule, weights: &ClipWeights) -> Result<()> {
    if weights.clips() != schedule.clips.len() {
        return Err(BlendError::Weights {
            clip: weights.clips().min(schedule.clips.len()),
            message: format!(
                "weights for {} clips given, the schedule lists {}: give one list per clip",
                weights.clips(),
                schedule.clips.len()
            ),
        });
    }
    let used = |ci: usize| {
        schedule.frames.iter().any(|r| {
            r.primary.clip == ci || r.transition.as_ref().is_some_and(|s| s.incoming.clip == ci)
        })
    };
    for (ci, c) in schedule.clips.iter().enumerate() {
        let found = weights.clips[ci].len();
        if found != c.frames && used(ci) {
            return Err(BlendError::Weights {
                clip: ci,
                message: format!(
                    "{found} frames of weights for a clip ('{}') of {} frames: give one per frame",
                    c.label, c.frames
                ),
            });
        }
    }
    Ok(())
}
