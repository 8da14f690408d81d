//! Whole-capture tracking: every frame from the keyframes, in both directions, with an explicit
//! policy for lost frames.
//!
//! [`Tracker::track_capture`] tracks a capture of `n` frames from one or more keyframes. The
//! frames between two keyframes `a < b` are split at the middle: `a+1 ..= a + (b−a)/2` are
//! tracked forward from `a`, the rest backward from `b`, so every frame is tracked from the
//! **nearer** keyframe (a tie goes to the earlier one). Tracking both ways and keeping the better
//! would cost twice the time for frames that are, by construction, the ones nearest to a
//! keyframe already; the keyframe is what keeps tracking free of drift (paper §4.2). Frames
//! before the first keyframe are tracked backward from it, frames after the last forward.
//!
//! Each tracked frame is judged by the lost-frame rules of [`crate::SequenceOptions`] (not
//! converged or diverged, a blendshape weight out of range, a residual jump). A lost frame's own
//! estimate never becomes its pose: [`LostFramePolicy`] says what does, and every frame's
//! [`CaptureFrame::source`] says where its pose came from.

use facecore::dataset::JAW_BLENDSHAPE;
use facecore::nalgebra::{Point3, Rotation3, UnitQuaternion};
use facecore::{BoxError, Image, Keyframe, Pose};

use crate::error::{Result, TrackError};
use crate::report::{KeyframeFit, TrackReport, Verdict};
use crate::score::{TrackingScore, WeightError};
use crate::sequence::SequenceOptions;
use crate::tracker::Tracker;

/// What becomes the pose of a lost frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LostFramePolicy {
    /// Interpolate between the nearest good frames before and after it: rotation by spherical
    /// linear interpolation (slerp), the mesh centre's world position and the blendshape
    /// weights linearly, all in proportion to the frame distances. A lost run at the start or
    /// end of the capture (a good frame on one side only) holds that frame's pose. The default.
    #[default]
    Interpolate,
    /// Hold the pose of the last good frame before it (in capture order); at the start of the
    /// capture, where none precedes it, the first good frame after it.
    HoldLast,
    /// Fail with [`TrackError::LostFrames`] naming every lost frame.
    Fail,
}

/// How a keyframe of [`Tracker::track_capture`] gets its pose.
#[derive(Debug, Clone, PartialEq)]
pub enum KeyframeInit {
    /// Fitted to fiducial points ([`Tracker::init_from_fiducials`]).
    Fiducials(Keyframe),
    /// A known pose (from a previous run, or ground truth in a test).
    Known {
        /// The keyframe's frame.
        frame: usize,
        /// Its pose.
        pose: Pose,
    },
}

impl KeyframeInit {
    /// The keyframe's frame.
    #[must_use]
    pub fn frame(&self) -> usize {
        match self {
            KeyframeInit::Fiducials(k) => k.frame,
            KeyframeInit::Known { frame, .. } => *frame,
        }
    }
}

impl From<Keyframe> for KeyframeInit {
    fn from(k: Keyframe) -> Self {
        KeyframeInit::Fiducials(k)
    }
}

/// Options of [`Tracker::track_capture`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CaptureOptions {
    /// What becomes the pose of a lost frame. Default [`LostFramePolicy::Interpolate`].
    pub lost_policy: LostFramePolicy,
    /// The lost-frame rules (weight range, residual jump) with their defaults. Its `anchors`
    /// must be empty: every keyframe is an argument of [`Tracker::track_capture`].
    pub sequence: SequenceOptions,
}

/// Where a frame's pose in a [`CaptureReport`] came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSource {
    /// A keyframe: fitted to its fiducials or given.
    Keyframe,
    /// Tracked (converged or stopped, and passing every lost-frame rule).
    Tracked,
    /// The frame was lost; its pose interpolates the good frames `before` and `after`.
    Interpolated {
        /// The good frame before it.
        before: usize,
        /// The good frame after it.
        after: usize,
    },
    /// The frame was lost; its pose is that of the good frame `from`.
    Held {
        /// The good frame whose pose it holds.
        from: usize,
    },
}

/// One frame of a tracked capture.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureFrame {
    /// Frame index in the capture.
    pub frame: usize,
    /// The pose used for this frame (see [`Self::source`]).
    pub pose: Pose,
    /// Where [`Self::pose`] came from.
    pub source: PoseSource,
    /// The keyframe this frame was tracked from (itself for a keyframe).
    pub reference: usize,
    /// The tracking report; for a lost frame its verdict says why and its `estimate` is the
    /// rejected estimate (for diagnostics only).
    pub report: TrackReport,
}

impl CaptureFrame {
    /// Whether the frame was lost (its pose is a substitute).
    #[must_use]
    pub fn is_lost(&self) -> bool {
        matches!(
            self.source,
            PoseSource::Interpolated { .. } | PoseSource::Held { .. }
        )
    }
}

/// A keyframe of a tracked capture and its fit.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureKeyframe {
    /// The keyframe's frame.
    pub frame: usize,
    /// The fiducial fit; `None` for a keyframe with a known pose.
    pub fit: Option<KeyframeFit>,
}

/// The result of [`Tracker::track_capture`]: a pose for every frame, and how each was found.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureReport {
    /// Every frame of the capture, in capture order (`frames[f].frame == f`).
    pub frames: Vec<CaptureFrame>,
    /// The keyframes, in capture order.
    pub keyframes: Vec<CaptureKeyframe>,
    /// The policy that filled the lost frames.
    pub lost_policy: LostFramePolicy,
}

impl CaptureReport {
    /// The pose of every frame, in capture order.
    #[must_use]
    pub fn poses(&self) -> Vec<Pose> {
        self.frames.iter().map(|f| f.pose.clone()).collect()
    }

    /// The lost frames, in capture order.
    #[must_use]
    pub fn lost(&self) -> Vec<usize> {
        self.frames
            .iter()
            .filter(|f| f.is_lost())
            .map(|f| f.frame)
            .collect()
    }

    /// Frames tracked (every frame but the keyframes), lost or not.
    #[must_use]
    pub fn tracked(&self) -> usize {
        self.frames.len() - self.keyframes.len()
    }

    /// Mean Gauss-Newton iterations per tracked frame (0 when there is none).
    #[must_use]
    pub fn mean_iterations(&self) -> f64 {
        let it: usize = self
            .frames
            .iter()
            .filter(|f| f.source != PoseSource::Keyframe)
            .map(|f| f.report.iterations)
            .sum();
        it as f64 / self.tracked().max(1) as f64
    }
}

/// The figures of a tracked capture, for a run's report (`report.json`): what
/// [`CaptureReport`] says of the whole capture, and its [`TrackingScore`] when the true poses
/// are known. Errors are NaN without ground truth.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct CaptureSummary {
    /// Frames of the capture.
    pub frames: usize,
    /// Mean vertex reprojection error against ground truth over every visible vertex of every
    /// frame, pixels ([`TrackingScore::mean_px`]).
    pub mean_reprojection_px: f64,
    /// Largest per-frame mean reprojection error, pixels ([`TrackingScore::worst_frame_px`]).
    pub max_reprojection_px: f64,
    /// Mean `|λ − λ*|` of the blendshape named `jaw` (NaN when the mesh has none).
    pub jaw_abs_err: f64,
    /// Per blendshape, in the mesh's order: its name with the mean and largest `|λ_k − λ*_k|`
    /// (eq. 3's weights); empty without ground truth.
    pub weights: Vec<WeightError>,
    /// Mean Gauss-Newton iterations per tracked frame.
    pub mean_iterations: f64,
    /// Frames reported lost (their poses filled by [`CaptureReport::lost_policy`]).
    pub lost_frames: usize,
    /// The lost frames.
    pub lost: Vec<usize>,
    /// Largest keyframe fiducial RMS, pixels (0 when every keyframe pose was given).
    pub keyframe_rms_px: f64,
    /// The fiducials dropped as outliers by the keyframe fits: `(keyframe frame, index of the
    /// point in that keyframe's list, its residual in pixels)`.
    pub dropped_fiducials: Vec<(usize, usize, f64)>,
}

impl CaptureReport {
    /// The capture's figures, scored by `score` when the true poses are known.
    #[must_use]
    pub fn summary(&self, score: Option<&TrackingScore>) -> CaptureSummary {
        let lost = self.lost();
        CaptureSummary {
            frames: self.frames.len(),
            mean_reprojection_px: score.map_or(f64::NAN, |s| s.mean_px),
            max_reprojection_px: score.map_or(f64::NAN, |s| s.worst_frame_px),
            jaw_abs_err: score
                .and_then(|s| s.weight_error(JAW_BLENDSHAPE))
                .map_or(f64::NAN, |w| w.mean_abs_err),
            weights: score.map(TrackingScore::weight_errors).unwrap_or_default(),
            mean_iterations: self.mean_iterations(),
            lost_frames: lost.len(),
            lost,
            keyframe_rms_px: self
                .keyframes
                .iter()
                .filter_map(|k| k.fit.as_ref().map(|f| f.rms_px))
                .fold(0.0, f64::max),
            dropped_fiducials: self
                .keyframes
                .iter()
                .flat_map(|k| {
                    let dropped = k.fit.as_ref().map_or(&[][..], |f| &f.dropped[..]);
                    dropped.iter().map(|&(i, px)| (k.frame, i, px))
                })
                .collect(),
        }
    }
}

/// What [`Tracker::track_capture`] passes to its progress callback after every frame.
#[derive(Debug, Clone, Copy)]
pub struct CaptureProgress<'a> {
    /// Frames done so far, keyframes included (1 ..= `total`).
    pub done: usize,
    /// Frames of the capture.
    pub total: usize,
    /// The frame just done.
    pub frame: usize,
    /// Its report (before the lost-frame policy).
    pub report: &'a TrackReport,
}

/// The pose a fraction `s ∈ [0, 1]` of the way from `a` to `b`: rotation by slerp, the world
/// position of the model point `pivot` (the mesh centre) and the blendshape weights linearly.
/// Interpolating the pivot rather than `t` keeps a head turning about its own centre from
/// swinging out between the two poses.
#[must_use]
pub fn interpolate_pose(a: &Pose, b: &Pose, s: f64, pivot: &Point3<f64>) -> Pose {
    let qa = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&a.rotation));
    let qb = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&b.rotation));
    // Two rotations half a turn apart have no unique slerp; take the nearer end's.
    let q = qa
        .try_slerp(&qb, s, 1e-9)
        .unwrap_or(if s < 0.5 { qa } else { qb });
    let rotation = q.to_rotation_matrix().into_inner();
    let centre = a.transform(pivot).coords * (1.0 - s) + b.transform(pivot).coords * s;
    Pose {
        rotation,
        translation: centre - rotation * pivot.coords,
        blend: a
            .blend
            .iter()
            .zip(&b.blend)
            .map(|(x, y)| x * (1.0 - s) + y * s)
            .collect(),
    }
}

impl Tracker {
    /// Tracks every frame `0..num_frames` of a capture from its keyframes (see the module docs):
    /// each keyframe is initialised (fitted to its fiducials, or given), the frames around it are
    /// tracked backward and forward ([`Tracker::track_sequence`] with `options.sequence`'s
    /// lost-frame rules), and every lost frame gets a pose by `options.lost_policy`. Frames are
    /// read with `read` only when needed, keyframes once each; `progress` is called after every
    /// frame, keyframes included.
    ///
    /// `read` follows the callback convention of the crates (`Result<_, facecore::BoxError>`):
    /// `|f| Ok(dataset.read_frame(f)?)`.
    ///
    /// The tracker's keyframe is the last keyframe's on return.
    ///
    /// # Errors
    /// [`TrackError::NoKeyframe`] without keyframes; [`TrackError::InvalidKeyframe`] for a
    /// keyframe outside `0..num_frames` or given twice; [`TrackError::InvalidConfig`] for bad
    /// options; [`TrackError::AllFramesLost`] when every tracked frame is lost;
    /// [`TrackError::LostFrames`] when any is and the policy is [`LostFramePolicy::Fail`];
    /// [`TrackError::Callback`] when `read` fails; the errors of the keyframe fit and of
    /// [`Tracker::track`].
    pub fn track_capture<K, F, P>(
        &mut self,
        num_frames: usize,
        keyframes: K,
        mut read: F,
        options: &CaptureOptions,
        mut progress: P,
    ) -> Result<CaptureReport>
    where
        K: IntoIterator,
        K::Item: Into<KeyframeInit>,
        F: FnMut(usize) -> std::result::Result<Vec<Image>, BoxError>,
        P: FnMut(CaptureProgress<'_>),
    {
        options.sequence.validate()?;
        if !options.sequence.anchors.is_empty() {
            return Err(TrackError::InvalidConfig {
                name: "sequence.anchors",
                message: "must be empty: pass every keyframe to track_capture".into(),
            });
        }
        let mut keys: Vec<KeyframeInit> = keyframes.into_iter().map(Into::into).collect();
        if keys.is_empty() {
            return Err(TrackError::NoKeyframe);
        }
        keys.sort_by_key(KeyframeInit::frame);
        for (i, k) in keys.iter().enumerate() {
            let frame = k.frame();
            if frame >= num_frames {
                return Err(TrackError::InvalidKeyframe {
                    frame,
                    message: format!("outside the capture of {num_frames} frames"),
                });
            }
            if i > 0 && keys[i - 1].frame() == frame {
                return Err(TrackError::InvalidKeyframe {
                    frame,
                    message: "given twice; give each keyframe once".into(),
                });
            }
        }
        let mut reports: Vec<Option<(TrackReport, usize)>> = vec![None; num_frames];
        let mut fits = Vec::with_capacity(keys.len());
        let mut done = 0usize;
        let rules = &options.sequence;
        // `done` also counts the tracked frames, inside the progress closure below.
        #[allow(clippy::explicit_counter_loop)]
        for (i, key) in keys.iter().enumerate() {
            let kf = key.frame();
            let images = read(kf).map_err(|source| TrackError::Callback { source })?;
            let (pose, fit) = match key {
                KeyframeInit::Fiducials(k) => {
                    let fit = self.init_from_fiducials(k, &images)?;
                    (fit.pose.clone(), Some(fit))
                }
                KeyframeInit::Known { pose, .. } => {
                    self.set_keyframe(&images, pose)?;
                    (pose.clone(), None)
                }
            };
            drop(images);
            let report = TrackReport::keyframe(pose.clone());
            done += 1;
            progress(CaptureProgress {
                done,
                total: num_frames,
                frame: kf,
                report: &report,
            });
            reports[kf] = Some((report, kf));
            fits.push(CaptureKeyframe { frame: kf, fit });
            // The nearer keyframe tracks each frame; the middle frame goes to the earlier one.
            let first = if i == 0 {
                0
            } else {
                let a = keys[i - 1].frame();
                a + (kf - a) / 2 + 1
            };
            let end = match keys.get(i + 1) {
                Some(next) => kf + (next.frame() - kf) / 2 + 1,
                None => num_frames,
            };
            let backward: Vec<usize> = (first..kf).rev().collect();
            let forward: Vec<usize> = (kf + 1..end).collect();
            for run in [backward, forward] {
                if run.is_empty() {
                    continue;
                }
                let seq = self.track_sequence(run, &pose, &mut read, rules, |_, f, rep| {
                    done += 1;
                    progress(CaptureProgress {
                        done,
                        total: num_frames,
                        frame: f,
                        report: rep,
                    });
                })?;
                for tf in seq.frames {
                    reports[tf.frame] = Some((tf.report, kf));
                }
            }
        }
        let reports: Vec<(TrackReport, usize)> = reports
            .into_iter()
            .enumerate()
            .map(|(f, r)| {
                r.ok_or(TrackError::InvalidKeyframe {
                    frame: f,
                    message: "no keyframe run reached this frame (internal error)".into(),
                })
            })
            .collect::<Result<_>>()?;
        let lost: Vec<usize> = (0..num_frames)
            .filter(|&f| reports[f].0.pose.is_none())
            .collect();
        let tracked = num_frames - keys.len();
        if tracked > 0 && lost.len() == tracked {
            let reason = match &reports[lost[0]].0.verdict {
                Verdict::Lost(r) => format!("{r:?}"),
                other => format!("{other:?}"),
            };
            return Err(TrackError::AllFramesLost { tracked, reason });
        }
        if options.lost_policy == LostFramePolicy::Fail && !lost.is_empty() {
            return Err(TrackError::LostFrames { frames: lost });
        }
        let pivot = self.mesh().centre();
        let good: Vec<Option<&Pose>> = reports.iter().map(|(r, _)| r.pose.as_ref()).collect();
        let frames = fill_lost(&good, options.lost_policy, &pivot)
            .into_iter()
            .zip(reports)
            .enumerate()
            .map(
                |(frame, ((pose, source), (report, reference)))| CaptureFrame {
                    frame,
                    pose,
                    source: if report.verdict == Verdict::Keyframe {
                        PoseSource::Keyframe
                    } else {
                        source
                    },
                    reference,
                    report,
                },
            )
            .collect();
        Ok(CaptureReport {
            frames,
            keyframes: fits,
            lost_policy: options.lost_policy,
        })
    }
}

/// A pose and its source for every frame: good frames their own (as [`PoseSource::Tracked`]),
/// lost frames (`None`) by `policy` ([`LostFramePolicy::Fail`] is handled before and fills like
/// `HoldLast`). At least one frame must be good.
fn fill_lost(
    good: &[Option<&Pose>],
    policy: LostFramePolicy,
    pivot: &Point3<f64>,
) -> Vec<(Pose, PoseSource)> {
    let n = good.len();
    // The nearest good frame at or before / at or after every frame.
    let mut before = vec![None; n];
    let mut last = None;
    for f in 0..n {
        if good[f].is_some() {
            last = Some(f);
        }
        before[f] = last;
    }
    let mut after = vec![None; n];
    let mut next = None;
    for f in (0..n).rev() {
        if good[f].is_some() {
            next = Some(f);
        }
        after[f] = next;
    }
    (0..n)
        .filter_map(|f| {
            if let Some(p) = good[f] {
                return Some((p.clone(), PoseSource::Tracked));
            }
            let held = |from: usize| Some((good[from]?.clone(), PoseSource::Held { from }));
            match (policy, before[f], after[f]) {
                (LostFramePolicy::Interpolate, Some(a), Some(b)) => {
                    let s = (f - a) as f64 / (b - a) as f64;
                    Some((
                        interpolate_pose(good[a]?, good[b]?, s, pivot),
                        PoseSource::Interpolated {
                            before: a,
                            after: b,
                        },
                    ))
                }
                (_, Some(a), _) => held(a),
                (_, None, Some(b)) => held(b),
                (_, None, None) => None,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use facecore::nalgebra::Vector3;

    fn pose(angle: f64, t: f64, jaw: f64) -> Pose {
        Pose::from_axis_angle(
            Vector3::new(0.0, angle, 0.0),
            Vector3::new(t, 0.0, 0.5),
            vec![jaw],
        )
    }

    /// Slerp halfway between two rotations about one axis is the rotation by the mean angle;
    /// the ends are the endpoints; the pivot moves on the straight line.
    #[test]
    fn interpolation_halfway_is_the_mean_motion() {
        let pivot = Point3::new(0.0, 0.0, 0.1);
        let (a, b) = (pose(0.1, 0.0, 0.2), pose(0.5, 0.04, 0.6));
        let m = interpolate_pose(&a, &b, 0.5, &pivot);
        assert_relative_eq!(m.angle_to(&a), 0.2, epsilon = 1e-12);
        assert_relative_eq!(m.angle_to(&b), 0.2, epsilon = 1e-12);
        assert_relative_eq!(m.blend[0], 0.4, epsilon = 1e-12);
        let mid = (a.transform(&pivot).coords + b.transform(&pivot).coords) / 2.0;
        assert_relative_eq!(m.transform(&pivot).coords, mid, epsilon = 1e-12);
        for (s, end) in [(0.0, &a), (1.0, &b)] {
            let e = interpolate_pose(&a, &b, s, &pivot);
            assert!(e.angle_to(end) < 1e-9);
            assert_relative_eq!(e.translation, end.translation, epsilon = 1e-12);
        }
    }

    #[test]
    fn lost_frames_are_filled_by_the_policy() {
        let pivot = Point3::origin();
        let (p1, p4) = (pose(0.0, 0.0, 0.0), pose(0.3, 0.03, 0.9));
        // Frames 0, 2, 3 and 5 lost; 1 and 4 good.
        let good = [None, Some(&p1), None, None, Some(&p4), None];
        let interp = fill_lost(&good, LostFramePolicy::Interpolate, &pivot);
        assert_eq!(interp.len(), 6);
        assert_eq!(interp[0].1, PoseSource::Held { from: 1 });
        assert_eq!(
            interp[2].1,
            PoseSource::Interpolated {
                before: 1,
                after: 4
            }
        );
        assert_relative_eq!(interp[2].0.blend[0], 0.3, epsilon = 1e-12);
        assert_relative_eq!(interp[3].0.angle_to(&p1), 0.2, epsilon = 1e-12);
        assert_eq!(interp[5].1, PoseSource::Held { from: 4 });
        assert_eq!(interp[4].1, PoseSource::Tracked);
        let hold = fill_lost(&good, LostFramePolicy::HoldLast, &pivot);
        assert_eq!(hold[0].1, PoseSource::Held { from: 1 });
        assert_eq!(hold[3].1, PoseSource::Held { from: 1 });
        assert_eq!(hold[3].0, p1);
        assert_eq!(hold[5].0, p4);
    }
}
