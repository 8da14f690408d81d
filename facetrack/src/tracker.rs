//! The Gauss-Newton tracking loop over an image pyramid (paper §4.2, eq. 13–14).
//!
//! Per frame and pyramid level (coarse to fine): render the mesh at the current estimate in every
//! camera, synthesise the keyframe there ([`crate::render`]), form one row of eq. (14) per usable
//! pixel ([`crate::jacobian`]), weight it robustly, accumulate the normal equations over all
//! cameras ([`crate::normal_equations`]), solve with Levenberg-Marquardt damping, update the pose
//! with a proper rotation about the mesh centre ([`facecore::Pose::apply_increment`]) and
//! re-render. A step that raises the robust error is rejected and the damping raised.
//!
//! The per-camera photometric model (render, `J`, `I`, rows, residuals, gain and bias) is
//! [`crate::photometric`]; this module owns the loop around it.

use facecore::camera::MIN_DEPTH;
use facecore::nalgebra::{Point3, Vector3};
use facecore::{Image, Keyframe, Par, Pose, Rig, ShapeMismatch, TriMesh};

use crate::config::TrackerConfig;
use crate::error::{Result, TrackError};
use crate::fiducials::fit_fiducials;
use crate::normal_equations::NormalEquations;
use crate::photometric::{CamState, MAD_TO_SIGMA, SCALE_SAMPLES, Shared, evaluate_camera};
use crate::render::OcclusionTest;
use crate::report::{KeyframeFit, LevelReport, LostReason, TrackReport, Verdict};

/// Vertices used to measure how far a step moves the mesh (for the convergence test).
const SHIFT_SAMPLES: usize = 256;
/// A vertex belongs to a blendshape's support when its offset is at least this fraction of the
/// blendshape's largest.
const BLEND_SUPPORT_FRACTION: f64 = 0.25;
/// Smallest pyramid level side in pixels.
const MIN_LEVEL_SIDE: usize = 16;
/// Fewest usable pixels at a coarse level before it is skipped.
const MIN_COARSE_PIXELS: usize = 16;
/// Damping set after the first rejected step when the damping was below it.
const DAMPING_AFTER_REJECT: f64 = 1e-3;

#[derive(Debug, Clone, PartialEq)]
struct KeyframeState {
    pose: Pose,
    world: Vec<Point3<f64>>,
}

/// The result of [`Tracker::evaluate`].
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Usable pixels over all cameras.
    pub pixels: usize,
    /// Robust mean cost.
    pub cost: f64,
    /// Root-mean-square residual `a J + b − I`.
    pub residual_rms: f64,
    /// Residual scale `σ̂` used for the weights.
    pub scale: f64,
    /// The undamped Gauss-Newton step `θ = [ω, Δt, Δλ]`, `None` when the system is singular.
    pub step: Option<Vec<f64>>,
}

/// How a level ended.
#[derive(Debug, Clone, Copy, PartialEq)]
enum LevelEnd {
    Converged,
    Stopped,
    TooFew(usize),
    Singular,
}

/// Head pose and blendshape tracker by linearised analysis-by-synthesis (see the crate docs).
///
/// It owns copies of the mesh and rig, the keyframe (images, z-buffers and pose) and every buffer
/// of the Gauss-Newton loop, so tracking a frame allocates nothing after the first frame.
#[derive(Debug, Clone)]
pub struct Tracker {
    mesh: TriMesh,
    rig: Rig,
    config: TrackerConfig,
    k: usize,
    centre: Point3<f64>,
    diag: f64,
    levels: usize,
    samples: Vec<usize>,
    /// Per blendshape, the vertices it moves (offset at least [`BLEND_SUPPORT_FRACTION`] of its
    /// largest), at most [`SHIFT_SAMPLES`] of them: where its steps are measured.
    blend_samples: Vec<Vec<usize>>,
    cams: Vec<CamState>,
    keyframe: Option<KeyframeState>,
    model: Vec<Point3<f64>>,
    world: Vec<Point3<f64>>,
    blend_world: Vec<Vector3<f64>>,
    ne: NormalEquations,
    ne_trial: NormalEquations,
    theta: Vec<f64>,
    work: Vec<f64>,
    scale_buf: Vec<f64>,
}

impl Tracker {
    /// A tracker for `mesh` (with its blendshapes: `K = mesh.blendshapes.len()`) seen by `rig`.
    ///
    /// # Errors
    /// [`TrackError::Core`] for an invalid mesh or rig; [`TrackError::InvalidConfig`].
    pub fn new(mesh: &TriMesh, rig: &Rig, config: TrackerConfig) -> Result<Self> {
        mesh.validate()?;
        for c in &rig.cameras {
            c.validate()?;
        }
        if rig.is_empty() {
            return Err(TrackError::CameraCount {
                what: "rig".into(),
                expected: 1,
                found: 0,
            });
        }
        config.validate()?;
        let mut levels = 1;
        while levels < config.pyramid_levels
            && rig.cameras.iter().all(|c| {
                let s = c.scaled(0.5f64.powi(levels as i32));
                s.width >= MIN_LEVEL_SIDE && s.height >= MIN_LEVEL_SIDE
            })
        {
            levels += 1;
        }
        let k = mesh.blendshapes.len();
        let n = 6 + k;
        let nv = mesh.num_vertices();
        let stride = nv.div_ceil(SHIFT_SAMPLES).max(1);
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for p in &mesh.positions {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        let cams = rig
            .cameras
            .iter()
            .map(|c| CamState::new(c, levels, config.max_samples_per_view, nv, k))
            .collect();
        Ok(Tracker {
            mesh: mesh.clone(),
            rig: rig.clone(),
            config,
            k,
            centre: mesh.centre(),
            diag: (hi - lo).norm().max(f64::MIN_POSITIVE),
            levels,
            samples: (0..nv).step_by(stride).collect(),
            blend_samples: mesh.blendshapes.iter().map(blend_support).collect(),
            cams,
            keyframe: None,
            model: Vec::with_capacity(nv),
            world: Vec::with_capacity(nv),
            blend_world: Vec::with_capacity(nv * k),
            ne: NormalEquations::new(n),
            ne_trial: NormalEquations::new(n),
            theta: vec![0.0; n],
            work: Vec::new(),
            scale_buf: Vec::new(),
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The mesh.
    #[must_use]
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// The rig.
    #[must_use]
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Pyramid levels in use (the configured count, fewer when the images are small).
    #[must_use]
    pub fn levels(&self) -> usize {
        self.levels
    }

    /// The current keyframe's pose, if one is set.
    #[must_use]
    pub fn keyframe_pose(&self) -> Option<&Pose> {
        self.keyframe.as_ref().map(|k| &k.pose)
    }

    /// Fits a pose to fiducial points without changing the keyframe
    /// (see [`crate::fiducials::fit_fiducials`]); `seed` restricts the fit to one start.
    ///
    /// # Errors
    /// As [`crate::fiducials::fit_fiducials`].
    pub fn fit_fiducials(&self, keyframe: &Keyframe, seed: Option<&Pose>) -> Result<KeyframeFit> {
        fit_fiducials(&self.mesh, &self.rig, keyframe, &self.config, seed)
    }

    /// Initialises a keyframe: fits its pose to the fiducials (from the default start in front of
    /// the rig) and installs `frames` (one image per camera, the keyframe's) with that pose as the
    /// tracking reference. Returns the fit with its reprojection error.
    ///
    /// # Errors
    /// As [`Tracker::fit_fiducials`] and [`Tracker::set_keyframe`].
    pub fn init_from_fiducials(
        &mut self,
        keyframe: &Keyframe,
        frames: &[Image],
    ) -> Result<KeyframeFit> {
        self.check_frames(frames, &format!("keyframe {}", keyframe.frame))?;
        let fit = self.fit_fiducials(keyframe, None)?;
        self.set_keyframe(frames, &fit.pose)?;
        Ok(fit)
    }

    /// Installs the reference: the keyframe images (one per camera) and their pose. Every later
    /// frame is tracked against this keyframe, which prevents drift (paper §4.2).
    ///
    /// # Errors
    /// [`TrackError::CameraCount`], [`TrackError::Shape`], [`TrackError::InvalidImage`],
    /// [`TrackError::InvalidPose`].
    pub fn set_keyframe(&mut self, frames: &[Image], pose: &Pose) -> Result<()> {
        self.check_frames(frames, "keyframe")?;
        self.check_pose(pose, "keyframe")?;
        let mut model = Vec::new();
        self.mesh.deformed_into(&pose.blend, &mut model);
        let world: Vec<Point3<f64>> = model.iter().map(|x| pose.transform(x)).collect();
        let tris = &self.mesh.triangles;
        let fill = |(st, img): (&mut CamState, &Image)| {
            let CamState {
                kf, cams, scratch, ..
            } = st;
            kf.fill(img, cams, &world, tris, scratch);
        };
        run_cams(self.config.par, self.cams.iter_mut().zip(frames), fill);
        self.keyframe = Some(KeyframeState {
            pose: pose.clone(),
            world,
        });
        Ok(())
    }

    fn check_pose(&self, pose: &Pose, what: &str) -> Result<()> {
        pose.validate(self.k).map_err(|e| TrackError::InvalidPose {
            what: what.into(),
            message: match e {
                facecore::CoreError::InvalidPose { message } => message,
                other => other.to_string(),
            },
        })
    }

    /// Checks a multi-view frame against the rig.
    ///
    /// # Errors
    /// [`TrackError::CameraCount`], [`TrackError::Shape`], [`TrackError::InvalidImage`].
    pub fn check_frames(&self, frames: &[Image], what: &str) -> Result<()> {
        if frames.len() != self.rig.len() {
            return Err(TrackError::CameraCount {
                what: what.into(),
                expected: self.rig.len(),
                found: frames.len(),
            });
        }
        for (cam, img) in self.rig.cameras.iter().zip(frames) {
            let (h, w, ch) = img.dim();
            ShapeMismatch::check(
                format!("{what}, camera '{}'", cam.name),
                (cam.width, cam.height, ch),
                (w, h, ch),
            )?;
            if ch == 0 {
                return Err(TrackError::InvalidImage {
                    what: what.into(),
                    camera: cam.name.clone(),
                    message: "the image has no channels".into(),
                });
            }
        }
        Ok(())
    }

    /// Tracks one multi-view frame (one image per camera, rig order) from the seed pose (usually
    /// the previous frame's). Returns the report; a frame that cannot be tracked comes back with
    /// [`Verdict::Lost`] and `pose: None`, not as an error.
    ///
    /// # Errors
    /// [`TrackError::NoKeyframe`]; [`TrackError::CameraCount`], [`TrackError::Shape`],
    /// [`TrackError::InvalidImage`] for frames that do not fit the rig;
    /// [`TrackError::InvalidPose`] for a non-finite or malformed seed.
    pub fn track(&mut self, frames: &[Image], seed: &Pose) -> Result<TrackReport> {
        if self.keyframe.is_none() {
            return Err(TrackError::NoKeyframe);
        }
        self.check_pose(seed, "seed")?;
        self.load_frames(frames)?;
        let levels = self.levels;
        let mut pose = seed.clone();
        let mut reports = Vec::with_capacity(levels);
        let mut iterations = 0;
        let mut lost = None;
        let mut end = LevelEnd::Stopped;
        for level in (0..levels).rev() {
            let (rep, e) = self.run_level(level, &mut pose);
            iterations += rep.iterations;
            reports.push(rep);
            end = e;
            match e {
                LevelEnd::Singular => {
                    lost = Some(LostReason::Singular);
                    break;
                }
                LevelEnd::TooFew(pixels) if level == 0 => {
                    lost = Some(LostReason::OutOfView { pixels });
                }
                _ => {}
            }
        }
        let (residual_rms, inlier_fraction, pixels) =
            if self.ne.count > 0 && matches!(end, LevelEnd::Converged | LevelEnd::Stopped) {
                (
                    (self.ne.sse / self.ne.count as f64).sqrt(),
                    self.ne.inliers as f64 / self.ne.count as f64,
                    self.ne.count,
                )
            } else {
                (f64::NAN, 0.0, 0)
            };
        if lost.is_none() {
            lost = self.sanity(seed, &pose, inlier_fraction);
        }
        let verdict = match (&lost, end) {
            (Some(r), _) => Verdict::Lost(r.clone()),
            (None, LevelEnd::Converged) => Verdict::Converged,
            (None, _) => Verdict::Stopped,
        };
        Ok(TrackReport {
            pose: lost.is_none().then(|| pose.clone()),
            estimate: pose,
            verdict,
            iterations,
            residual_rms,
            inlier_fraction,
            pixels,
            levels: reports,
        })
    }

    /// Loads a multi-view frame (one image per camera) into the tracker's pyramids: the first
    /// step of [`Tracker::track`], exposed for [`Tracker::evaluate`].
    ///
    /// # Errors
    /// [`TrackError::CameraCount`], [`TrackError::Shape`], [`TrackError::InvalidImage`].
    pub fn load_frames(&mut self, frames: &[Image]) -> Result<()> {
        self.check_frames(frames, "frame")?;
        let levels = self.levels;
        run_cams(
            self.config.par,
            self.cams.iter_mut().zip(frames),
            |(st, img)| {
                st.cur.fill_box(&img.view(), levels, facecore::Par::Seq);
            },
        );
        Ok(())
    }

    /// One Gauss-Newton iteration's work at `level` without updating anything: renders the mesh
    /// at `pose` in every camera, synthesises the keyframe, accumulates eq. (14) against the frame
    /// last loaded ([`Tracker::load_frames`] or [`Tracker::track`]) and solves it undamped. For
    /// diagnostics (the photometric cost at a pose) and the per-iteration bench.
    ///
    /// # Errors
    /// [`TrackError::NoKeyframe`], [`TrackError::InvalidPose`], [`TrackError::InvalidConfig`] for
    /// a level beyond [`Tracker::levels`].
    pub fn evaluate(&mut self, pose: &Pose, level: usize) -> Result<Evaluation> {
        if self.keyframe.is_none() {
            return Err(TrackError::NoKeyframe);
        }
        self.check_pose(pose, "evaluation")?;
        if level >= self.levels {
            return Err(TrackError::InvalidConfig {
                name: "level",
                message: format!(
                    "level {level} does not exist ({} levels in use)",
                    self.levels
                ),
            });
        }
        self.set_pose(pose);
        let scale = self.evaluate_pass(level, pose.transform(&self.centre).coords, None);
        let ne = &self.ne_trial;
        let mut step = vec![0.0; ne.n];
        let solved = ne.solve_damped_into(0.0, &mut step, &mut self.work);
        Ok(Evaluation {
            pixels: ne.count,
            cost: ne.mean_cost(),
            residual_rms: if ne.count > 0 {
                (ne.sse / ne.count as f64).sqrt()
            } else {
                f64::NAN
            },
            scale,
            step: solved.then_some(step),
        })
    }

    /// Divergence checks on a finished estimate.
    fn sanity(&self, seed: &Pose, pose: &Pose, inlier_fraction: f64) -> Option<LostReason> {
        if pose.validate(self.k).is_err() {
            return Some(LostReason::Singular);
        }
        if inlier_fraction < self.config.min_inlier_fraction {
            return Some(LostReason::Diverged {
                message: format!(
                    "only {:.0}% of the pixels match the keyframe within {} (minimum {:.0}%)",
                    100.0 * inlier_fraction,
                    self.config.inlier_threshold,
                    100.0 * self.config.min_inlier_fraction
                ),
            });
        }
        let angle = pose.angle_to(seed);
        if angle > self.config.max_rotation_step {
            return Some(LostReason::Diverged {
                message: format!(
                    "rotation moved {:.1}° from the seed (limit {:.1}°)",
                    angle.to_degrees(),
                    self.config.max_rotation_step.to_degrees()
                ),
            });
        }
        let moved = (pose.transform(&self.centre) - seed.transform(&self.centre)).norm();
        if moved > self.config.max_translation_step * self.diag {
            return Some(LostReason::Diverged {
                message: format!(
                    "the mesh centre moved {moved:.4} from the seed (limit {:.4})",
                    self.config.max_translation_step * self.diag
                ),
            });
        }
        None
    }

    /// Loads the pose into the world-space buffers.
    fn set_pose(&mut self, pose: &Pose) {
        self.mesh.deformed_into(&pose.blend, &mut self.model);
        self.world.clear();
        self.world
            .extend(self.model.iter().map(|x| pose.transform(x)));
        self.blend_world.clear();
        for b in &self.mesh.blendshapes {
            self.blend_world
                .extend(b.offsets.iter().map(|o| pose.rotation * o));
        }
    }

    /// Renders and evaluates every camera at the pose in the world buffers (phase 1), then
    /// estimates the residual scale when `scale` is `None` and accumulates the normal equations
    /// into `self.ne_trial` (phase 2). Returns the scale used.
    fn evaluate_pass(&mut self, level: usize, pivot: Vector3<f64>, scale: Option<f64>) -> f64 {
        let Some(kf) = self.keyframe.as_ref() else {
            return self.config.min_scale;
        };
        let sh = Shared {
            tris: &self.mesh.triangles,
            world: &self.world,
            blend_world: &self.blend_world,
            kf_world: &kf.world,
            pivot,
            nv: self.mesh.num_vertices(),
            k: self.k,
            occ: OcclusionTest {
                absolute: self.config.occlusion_tolerance * self.diag,
                slope_px: self.config.occlusion_slope_px,
            },
            gain_bias: self.config.gain_bias,
        };
        run_cams(self.config.par, self.cams.iter_mut(), |st| {
            evaluate_camera(st, level, &sh)
        });
        let s = scale.unwrap_or_else(|| self.estimate_scale());
        let (loss, thr, n) = (
            self.loss_at(level),
            self.config.inlier_threshold,
            6 + self.k,
        );
        run_cams(self.config.par, self.cams.iter_mut(), |st| {
            st.ne.reset(n);
            st.ne.accumulate(&st.rows, &st.res, &loss, s, thr);
        });
        self.ne_trial.reset(n);
        for st in &self.cams {
            self.ne_trial.add(&st.ne);
        }
        self.ne_trial.symmetrize();
        s
    }

    /// `1.4826 · median |r|` over (a deterministic subsample of) the current residuals.
    fn estimate_scale(&mut self) -> f64 {
        let total: usize = self.cams.iter().map(|c| c.res.len()).sum();
        let stride = total.div_ceil(SCALE_SAMPLES).max(1);
        self.scale_buf.clear();
        for st in &self.cams {
            self.scale_buf
                .extend(st.res.iter().step_by(stride).map(|r| r.abs()));
        }
        if self.scale_buf.is_empty() {
            return self.config.min_scale;
        }
        let mid = self.scale_buf.len() / 2;
        let (_, m, _) = self.scale_buf.select_nth_unstable_by(mid, f64::total_cmp);
        (MAD_TO_SIGMA * *m).max(self.config.min_scale)
    }

    /// The robust loss of `level`: [`TrackerConfig::loss`] at the finest level,
    /// [`TrackerConfig::coarse_loss`] above it.
    fn loss_at(&self, level: usize) -> crate::config::RobustLoss {
        if level == 0 {
            self.config.loss
        } else {
            self.config.coarse_loss
        }
    }

    /// Mean robust cost of the current residuals at scale `s` at `level`.
    fn cost_at(&self, s: f64, level: usize) -> f64 {
        let loss = self.loss_at(level);
        let (mut c, mut n) = (0.0, 0usize);
        for st in &self.cams {
            for &r in &st.res {
                c += loss.rho(r, s);
            }
            n += st.res.len();
        }
        if n == 0 { f64::INFINITY } else { c / n as f64 }
    }

    /// How far the increment `theta` moves the mesh, in pixels of `level`: the mean motion of
    /// the sample vertices, or, when larger, the mean motion that one blendshape's own step gives
    /// the vertices it moves ([`Tracker::blend_samples`]). A blendshape moves a small part of the
    /// face (the brows are a few percent of the vertices), so its step is measured where it acts:
    /// averaged over the whole mesh a brow step of a third of a pixel looked converged.
    fn predicted_shift(&self, pose: &Pose, theta: &[f64], level: usize) -> f64 {
        let omega = Vector3::new(theta[0], theta[1], theta[2]);
        let dt = Vector3::new(theta[3], theta[4], theta[5]);
        let pivot = pose.transform(&self.centre);
        let whole = self.mean_motion(pose, level, &self.samples, |vi, w| {
            let dx_b: Vector3<f64> = self
                .mesh
                .blendshapes
                .iter()
                .zip(&theta[6..])
                .map(|(b, dl)| b.offsets[vi] * *dl)
                .sum();
            omega.cross(&(w - pivot)) + dt + pose.rotation * dx_b
        });
        self.mesh
            .blendshapes
            .iter()
            .zip(&self.blend_samples)
            .zip(&theta[6..])
            .map(|((b, support), dl)| {
                self.mean_motion(pose, level, support, |vi, _| {
                    pose.rotation * (b.offsets[vi] * *dl)
                })
            })
            .fold(whole, f64::max)
    }

    /// Mean projected length, in pixels of `level` over every camera that sees them, of the world
    /// motions `motion(vertex, world position)` of the vertices `samples` at `pose`.
    fn mean_motion(
        &self,
        pose: &Pose,
        level: usize,
        samples: &[usize],
        motion: impl Fn(usize, &Point3<f64>) -> Vector3<f64>,
    ) -> f64 {
        let (mut sum, mut cnt) = (0.0, 0usize);
        for &vi in samples {
            let mut x = self.mesh.positions[vi];
            for (b, l) in self.mesh.blendshapes.iter().zip(&pose.blend) {
                x += b.offsets[vi] * *l;
            }
            let w = pose.transform(&x);
            let dx = motion(vi, &w);
            for st in &self.cams {
                let cam = &st.cams[level];
                let pc = cam.to_camera(&w);
                if pc.z <= MIN_DEPTH || !cam.contains(&cam.project_camera(&pc)) {
                    continue;
                }
                let du = cam.projection_jacobian(&pc) * cam.rotation.tr_mul(&dx);
                sum += du.norm();
                cnt += 1;
            }
        }
        if cnt == 0 { 0.0 } else { sum / cnt as f64 }
    }

    /// Gauss-Newton with Levenberg-Marquardt damping at one level; updates `pose`. On return
    /// `self.ne` holds the system of the last accepted evaluation.
    fn run_level(&mut self, level: usize, pose: &mut Pose) -> (LevelReport, LevelEnd) {
        let mut rep = LevelReport {
            level,
            ..Default::default()
        };
        let min_px = if level == 0 {
            self.config.min_pixels
        } else {
            (self.config.min_pixels >> (2 * level)).max(MIN_COARSE_PIXELS)
        };
        self.set_pose(pose);
        let pivot = pose.transform(&self.centre).coords;
        let mut s = self.evaluate_pass(level, pivot, None);
        std::mem::swap(&mut self.ne, &mut self.ne_trial);
        rep.pixels = self.ne.count;
        if self.ne.count < min_px {
            return (rep, LevelEnd::TooFew(self.ne.count));
        }
        let mut cost = self.ne.mean_cost();
        let mut mu = self.config.damping_initial;
        let mut end = LevelEnd::Stopped;
        let mut theta = std::mem::take(&mut self.theta);
        'outer: while rep.iterations < self.config.max_iterations {
            // Solve, raising the damping until the system is positive definite.
            loop {
                if self.ne.solve_damped_into(mu, &mut theta, &mut self.work) {
                    break;
                }
                mu = (mu * self.config.damping_factor).max(DAMPING_AFTER_REJECT);
                if mu > self.config.damping_max {
                    end = LevelEnd::Singular;
                    break 'outer;
                }
            }
            rep.iterations += 1;
            let shift = self.predicted_shift(pose, &theta, level);
            let mut trial = pose.clone();
            let pv = Point3::from(pivot_of(pose, &self.centre));
            trial.apply_increment(
                &Vector3::new(theta[0], theta[1], theta[2]),
                &Vector3::new(theta[3], theta[4], theta[5]),
                &theta[6..],
                &pv,
            );
            if shift < self.config.convergence_px {
                *pose = trial;
                end = LevelEnd::Converged;
                break;
            }
            self.set_pose(&trial);
            let tpivot = trial.transform(&self.centre).coords;
            self.evaluate_pass(level, tpivot, Some(s));
            let c_trial = self.ne_trial.mean_cost();
            if self.ne_trial.count >= min_px && c_trial <= cost {
                *pose = trial;
                std::mem::swap(&mut self.ne, &mut self.ne_trial);
                s = self.estimate_scale();
                cost = self.cost_at(s, level);
                mu /= self.config.damping_factor;
            } else {
                rep.rejected += 1;
                mu = (mu * self.config.damping_factor).max(DAMPING_AFTER_REJECT);
                if mu > self.config.damping_max {
                    break;
                }
            }
        }
        self.theta = theta;
        rep.cost = cost;
        rep.scale = s;
        rep.pixels = self.ne.count;
        (rep, end)
    }
}

/// The vertices blendshape `b` moves by at least [`BLEND_SUPPORT_FRACTION`] of its largest
/// offset, evenly thinned to at most [`SHIFT_SAMPLES`].
fn blend_support(b: &facecore::Blendshape) -> Vec<usize> {
    let largest = b.offsets.iter().map(|o| o.norm()).fold(0.0, f64::max);
    let support: Vec<usize> = (0..b.offsets.len())
        .filter(|&v| largest > 0.0 && b.offsets[v].norm() >= BLEND_SUPPORT_FRACTION * largest)
        .collect();
    let stride = support.len().div_ceil(SHIFT_SAMPLES).max(1);
    support.into_iter().step_by(stride).collect()
}

fn pivot_of(pose: &Pose, centre: &Point3<f64>) -> Vector3<f64> {
    pose.transform(centre).coords
}

/// Runs `f` on every item, in parallel over cameras when `par` allows it and the `rayon` feature
/// is on. Each item writes only its own camera's buffers, so the order does not matter.
fn run_cams<I, F>(par: Par, items: I, f: F)
where
    I: Iterator + Send,
    I::Item: Send,
    F: Fn(I::Item) + Sync + Send,
{
    #[cfg(feature = "rayon")]
    if par.is_rayon() {
        use rayon::iter::{ParallelBridge, ParallelIterator};
        items.par_bridge().for_each(f);
        return;
    }
    let _ = par;
    items.for_each(f);
}

#[cfg(test)]
mod tests {
    use super::*;
    use facecore::synthetic::{SyntheticActor, SyntheticConfig};

    /// The sign and size of eq. (14): with the frame at the true pose `p*` and the estimate at
    /// `p* − θ`, the residual `J − I` of every pixel must be predicted by its row, `g · θ`.
    #[test]
    fn eq14_predicts_the_residual_of_a_small_offset() {
        let actor = SyntheticActor::new(SyntheticConfig::small()).expect("actor");
        let frames = actor.render(0);
        let truth = actor.pose(0);
        let mut t =
            Tracker::new(&actor.mesh, &actor.rig, TrackerConfig::default()).expect("tracker");
        t.set_keyframe(&frames, &truth).expect("keyframe");
        let levels = t.levels;
        for st in &mut t.cams {
            let cam = st.cams[0].clone();
            let img = &frames[t
                .rig
                .cameras
                .iter()
                .position(|c| c.name == cam.name)
                .expect("camera")];
            st.cur.fill_box(&img.view(), levels, facecore::Par::Seq);
        }
        // θ: 0.3° about y, 1 mm along x, +0.02 jaw — a few tenths of a pixel at 320×180.
        let theta = [0.0, 0.005, 0.0, 0.001, 0.0, 0.0, 0.02];
        let pivot = truth.transform(&t.centre);
        let mut est = truth.clone();
        est.apply_increment(
            &Vector3::new(-theta[0], -theta[1], -theta[2]),
            &Vector3::new(-theta[3], -theta[4], -theta[5]),
            &[-theta[6]],
            &pivot,
        );
        t.set_pose(&est);
        let _ = t.evaluate_pass(0, est.transform(&t.centre).coords, Some(0.01));
        let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
        for st in &t.cams {
            for (g, r) in st.rows.chunks_exact(7).zip(&st.res) {
                let pred: f64 = g.iter().zip(&theta).map(|(a, b)| a * b).sum();
                sxy += pred * r;
                sxx += pred * pred;
                syy += r * r;
            }
        }
        let slope = sxy / sxx;
        let corr = sxy / (sxx * syy).sqrt();
        assert!(slope > 0.7 && slope < 1.3, "slope {slope}");
        assert!(corr > 0.8, "correlation {corr}");
    }
}
