//! The Gauss-Newton tracking loop over an image pyramid (paper §4.2, eq. 13–14).
//!
//! Per frame and pyramid level (coarse to fine): render the mesh at the current estimate in every
//! camera, synthesise the keyframe there ([`crate::render`]), form one row of eq. (14) per usable
//! pixel ([`crate::jacobian`]), weight it robustly, accumulate the normal equations over all
//! cameras ([`crate::normal_equations`]), solve with Levenberg-Marquardt damping, update the pose
//! with a proper rotation about the mesh centre ([`facecore::Pose::apply_increment`]) and
//! re-render. A step that raises the robust error is rejected and the damping raised.

use facecore::camera::MIN_DEPTH;
use facecore::nalgebra::{Point3, Vector3};
use facecore::raster::{RasterBuffer, ScreenVertex, project_vertices};
use facecore::{Camera, Image, Keyframe, NO_TRIANGLE, Pose, Rig, TriMesh};

use crate::config::TrackerConfig;
use crate::error::{Result, TrackError};
use crate::fiducials::fit_fiducials;
use crate::jacobian::{pixel_row, world_gradient};
use crate::normal_equations::NormalEquations;
use crate::render::{KeyframeView, OcclusionTest, interpolate, sample_keyframe};
use crate::report::{KeyframeFit, LevelReport, LostReason, TrackReport, Verdict};
use facecore::image::PlanePyramid;

/// Vertices used to measure how far a step moves the mesh (for the convergence test).
const SHIFT_SAMPLES: usize = 256;
/// Residuals used for the median of the robust scale, at most.
const SCALE_SAMPLES: usize = 20_000;
/// MAD to standard deviation for Gaussian residuals.
const MAD_TO_SIGMA: f64 = 1.4826;
/// Smallest pyramid level side in pixels.
const MIN_LEVEL_SIDE: usize = 16;
/// Fewest usable pixels at a coarse level before it is skipped.
const MIN_COARSE_PIXELS: usize = 16;
/// Damping set after the first rejected step when the damping was below it.
const DAMPING_AFTER_REJECT: f64 = 1e-3;

/// A bounding box of pixels `[r0, r1) × [c0, c1)`.
type PixelBox = (usize, usize, usize, usize);

/// Per-camera buffers, reused for every frame.
#[derive(Debug, Clone)]
struct CamState {
    /// The camera at every pyramid level.
    cams: Vec<Camera>,
    /// Keyframe images and z-buffers.
    kf: KeyframeView,
    /// The current frame.
    cur: PlanePyramid,
    /// The sampling grid of every level (the render camera, stride and offset).
    grids: Vec<SampleGrid>,
    /// The render at the current estimate on the level's sampling grid, per level.
    rasters: Vec<RasterBuffer>,
    /// Pixels touched by the last render, per level.
    dirty: Vec<Option<PixelBox>>,
    scratch: Vec<ScreenVertex>,
    rb: Vec<Vector3<f64>>,
    row: Vec<f64>,
    rows: Vec<f64>,
    /// Synthesised keyframe values `J` and frame values `I` of the usable pixels.
    jv: Vec<f64>,
    iv: Vec<f64>,
    res: Vec<f64>,
    abs_buf: Vec<f64>,
    /// Photometric gain and bias of the last evaluation (`I ≈ a J + b`).
    gain: (f64, f64),
    ne: NormalEquations,
}

/// The pixels of one level that an evaluation uses: every `stride`-th pixel in each direction,
/// from `offset`, rendered with a camera whose pixel `(i, j)` is the level's pixel
/// `(offset + stride·i, offset + stride·j)` (so the render is a coarse raster, but every sample
/// reads the level's full-resolution frame, gradient and keyframe).
#[derive(Debug, Clone)]
struct SampleGrid {
    cam: Camera,
    stride: usize,
    offset: usize,
}

impl SampleGrid {
    /// The grid of `cam` with the smallest stride whose sample count is at most `budget`.
    fn new(cam: &Camera, budget: usize) -> Self {
        let mut stride = 1;
        while cam.width.div_ceil(stride) * cam.height.div_ceil(stride) > budget.max(1) {
            stride += 1;
        }
        let offset = stride / 2;
        let s = stride as f64;
        let mut g = cam.clone();
        g.width = (cam.width - 1 - offset.min(cam.width - 1)) / stride + 1;
        g.height = (cam.height - 1 - offset.min(cam.height - 1)) / stride + 1;
        g.principal = (cam.principal.add_scalar(-(offset as f64))) / s;
        g.focal = cam.focal / s;
        SampleGrid {
            cam: g,
            stride,
            offset,
        }
    }
}

/// Read-only data of one evaluation pass.
#[derive(Debug, Clone, Copy)]
struct Shared<'a> {
    tris: &'a [[u32; 3]],
    world: &'a [Point3<f64>],
    blend_world: &'a [Vector3<f64>],
    kf_world: &'a [Point3<f64>],
    pivot: Vector3<f64>,
    nv: usize,
    k: usize,
    occ: OcclusionTest,
    gain_bias: bool,
}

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
            .map(|c| CamState {
                cams: (0..levels)
                    .map(|l| c.scaled(0.5f64.powi(l as i32)))
                    .collect(),
                grids: (0..levels)
                    .map(|l| {
                        SampleGrid::new(
                            &c.scaled(0.5f64.powi(l as i32)),
                            config.max_samples_per_view,
                        )
                    })
                    .collect(),
                kf: KeyframeView::default(),
                cur: PlanePyramid::default(),
                rasters: (0..levels).map(|_| RasterBuffer::new(1, 1)).collect(),
                dirty: vec![None; levels],
                scratch: Vec::with_capacity(nv),
                rb: vec![Vector3::zeros(); k],
                row: vec![0.0; n],
                rows: Vec::new(),
                jv: Vec::new(),
                iv: Vec::new(),
                res: Vec::new(),
                abs_buf: Vec::new(),
                gain: (1.0, 0.0),
                ne: NormalEquations::new(n),
            })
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
    /// [`TrackError::CameraCount`], [`TrackError::ImageSize`], [`TrackError::InvalidImage`],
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
        run_cams(self.config.parallel, self.cams.iter_mut().zip(frames), fill);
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
    /// [`TrackError::CameraCount`], [`TrackError::ImageSize`], [`TrackError::InvalidImage`].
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
            if w != cam.width || h != cam.height {
                return Err(TrackError::ImageSize {
                    what: what.into(),
                    camera: cam.name.clone(),
                    expected_width: cam.width,
                    expected_height: cam.height,
                    found_width: w,
                    found_height: h,
                });
            }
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
    /// [`TrackError::NoKeyframe`]; [`TrackError::CameraCount`], [`TrackError::ImageSize`],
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
    /// [`TrackError::CameraCount`], [`TrackError::ImageSize`], [`TrackError::InvalidImage`].
    pub fn load_frames(&mut self, frames: &[Image]) -> Result<()> {
        self.check_frames(frames, "frame")?;
        let levels = self.levels;
        run_cams(
            self.config.parallel,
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
        run_cams(self.config.parallel, self.cams.iter_mut(), |st| {
            evaluate_camera(st, level, &sh)
        });
        let s = scale.unwrap_or_else(|| self.estimate_scale());
        let (loss, thr, n) = (
            self.loss_at(level),
            self.config.inlier_threshold,
            6 + self.k,
        );
        run_cams(self.config.parallel, self.cams.iter_mut(), |st| {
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

    /// Mean pixel motion (at `level`) of the sample vertices under the increment `theta`.
    fn predicted_shift(&self, pose: &Pose, theta: &[f64], level: usize) -> f64 {
        let omega = Vector3::new(theta[0], theta[1], theta[2]);
        let dt = Vector3::new(theta[3], theta[4], theta[5]);
        let pivot = pose.transform(&self.centre);
        let (mut sum, mut cnt) = (0.0, 0usize);
        for &vi in &self.samples {
            let mut x = self.mesh.positions[vi];
            let mut dx_b = Vector3::zeros();
            for (k, b) in self.mesh.blendshapes.iter().enumerate() {
                x += b.offsets[vi] * pose.blend[k];
                dx_b += pose.rotation * b.offsets[vi] * theta[6 + k];
            }
            let w = pose.transform(&x);
            let dx = omega.cross(&(w - pivot)) + dt + dx_b;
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

fn pivot_of(pose: &Pose, centre: &Point3<f64>) -> Vector3<f64> {
    pose.transform(centre).coords
}

/// Runs `f` on every item, in parallel over cameras when asked and available.
fn run_cams<I, F>(parallel: bool, items: I, f: F)
where
    I: Iterator + Send,
    I::Item: Send,
    F: Fn(I::Item) + Sync + Send,
{
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::iter::{ParallelBridge, ParallelIterator};
        items.par_bridge().for_each(f);
        return;
    }
    let _ = parallel;
    items.for_each(f);
}

/// Renders the mesh at the current estimate into camera `st` at `level`, clearing only the pixels
/// the previous render touched.
fn render_current(st: &mut CamState, level: usize, sh: &Shared<'_>) -> Option<PixelBox> {
    let cam = &st.grids[level].cam;
    let buf = &mut st.rasters[level];
    if buf.width != cam.width || buf.height != cam.height {
        buf.resize(cam.width, cam.height);
        st.dirty[level] = None;
    }
    if let Some((r0, r1, c0, c1)) = st.dirty[level].take() {
        for r in r0..r1 {
            let a = r * buf.width;
            buf.tri[a + c0..a + c1].fill(NO_TRIANGLE);
            buf.depth[a + c0..a + c1].fill(f32::INFINITY);
        }
    }
    project_vertices(cam, sh.world, &mut st.scratch);
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for v in &st.scratch {
        if v.z > MIN_DEPTH {
            xmin = xmin.min(v.x);
            xmax = xmax.max(v.x);
            ymin = ymin.min(v.y);
            ymax = ymax.max(v.y);
        }
    }
    let (w, h) = (cam.width as f64, cam.height as f64);
    if xmin.is_infinite()
        || xmin > xmax
        || xmax < 0.0
        || ymax < 0.0
        || xmin > w - 1.0
        || ymin > h - 1.0
    {
        return None;
    }
    let c0 = xmin.ceil().max(0.0) as usize;
    let c1 = (xmax.floor().min(w - 1.0) as usize + 1).max(c0);
    let r0 = ymin.ceil().max(0.0) as usize;
    let r1 = (ymax.floor().min(h - 1.0) as usize + 1).max(r0);
    buf.rasterize(&st.scratch, sh.tris, true);
    let bbox = (r0, r1, c0, c1);
    st.dirty[level] = Some(bbox);
    Some(bbox)
}

/// Phase 1 of an evaluation in one camera: render, synthesise `J`, and write the rows and
/// residuals of every usable pixel.
fn evaluate_camera(st: &mut CamState, level: usize, sh: &Shared<'_>) {
    st.rows.clear();
    st.res.clear();
    st.jv.clear();
    st.iv.clear();
    let Some((r0, r1, c0, c1)) = render_current(st, level, sh) else {
        return;
    };
    let n = 6 + sh.k;
    let CamState {
        cams,
        grids,
        kf,
        cur,
        rasters,
        rb,
        row,
        rows,
        jv,
        iv,
        ..
    } = st;
    let cam = &cams[level];
    let buf = &rasters[level];
    let img = &cur.levels[level];
    let kg = &kf.grey.levels[level];
    let kz = &kf.raster[level];
    let (w, ih, id) = (img.width(), img.height(), img.as_slice());
    let (stride, off) = (grids[level].stride, grids[level].offset);
    let gw = buf.width;
    row.resize(n, 0.0);
    for gr in r0..r1 {
        let r = off + stride * gr;
        if r < 1 || r + 1 >= ih {
            continue;
        }
        for gc in c0..c1 {
            let c = off + stride * gc;
            if c < 1 || c + 1 >= w {
                continue;
            }
            let g = gr * gw + gc;
            let i = r * w + c;
            let t = buf.tri[g];
            if t == NO_TRIANGLE {
                continue;
            }
            let tri = &sh.tris[t as usize];
            let bary = &buf.bary[g];
            let x0 = interpolate(sh.kf_world, tri, bary);
            let Some(j) = sample_keyframe(cam, kg, kz, &x0, &sh.occ) else {
                continue;
            };
            let ival = id[i];
            let gx = 0.5 * f64::from(id[i + 1] - id[i - 1]);
            let gy = 0.5 * f64::from(id[i + w] - id[i - w]);
            let (j, ival) = (f64::from(j), f64::from(ival));
            if !(j.is_finite() && ival.is_finite() && gx.is_finite() && gy.is_finite()) {
                continue;
            }
            let x = interpolate(sh.world, tri, bary);
            let pc = cam.to_camera(&x);
            let gamma = world_gradient(cam, &pc, gx, gy);
            let (w0, w1, w2) = (f64::from(bary[0]), f64::from(bary[1]), f64::from(bary[2]));
            for (k, out) in rb.iter_mut().enumerate() {
                let base = &sh.blend_world[k * sh.nv..(k + 1) * sh.nv];
                *out = base[tri[0] as usize] * w0
                    + base[tri[1] as usize] * w1
                    + base[tri[2] as usize] * w2;
            }
            pixel_row(&gamma, &(x.coords - sh.pivot), rb, row);
            rows.extend_from_slice(row);
            jv.push(j);
            iv.push(ival);
        }
    }
    st.gain = if sh.gain_bias {
        fit_gain_bias(&st.jv, &st.iv, &mut st.abs_buf)
    } else {
        (1.0, 0.0)
    };
    let (a, b) = st.gain;
    st.res
        .extend(st.jv.iter().zip(&st.iv).map(|(j, i)| a * j + b - i));
}

/// Fewest pixels for a photometric gain and bias fit.
const MIN_GAIN_PIXELS: usize = 32;
/// Range of accepted photometric gains.
const GAIN_RANGE: (f64, f64) = (0.5, 2.0);
/// Huber threshold of the robust gain refit, in MAD-scaled units.
const GAIN_HUBER: f64 = 2.0;

/// Robust least-squares fit of `I ≈ a J + b`: a plain fit, then one Huber-reweighted refit.
/// `(1, 0)` when there are too few pixels or the fit is degenerate.
fn fit_gain_bias(j: &[f64], i: &[f64], abs_buf: &mut Vec<f64>) -> (f64, f64) {
    if j.len() < MIN_GAIN_PIXELS {
        return (1.0, 0.0);
    }
    let fit = |w: &dyn Fn(usize) -> f64| {
        let (mut sw, mut sj, mut si, mut sjj, mut sji) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (k, (&x, &y)) in j.iter().zip(i).enumerate() {
            let wk = w(k);
            sw += wk;
            sj += wk * x;
            si += wk * y;
            sjj += wk * x * x;
            sji += wk * x * y;
        }
        let det = sw * sjj - sj * sj;
        if det.is_nan() || det <= 1e-12 * sw * sw {
            return None;
        }
        let a = (sw * sji - sj * si) / det;
        let b = (si - a * sj) / sw;
        (a.is_finite() && b.is_finite() && a >= GAIN_RANGE.0 && a <= GAIN_RANGE.1).then_some((a, b))
    };
    let Some((a, b)) = fit(&|_| 1.0) else {
        return (1.0, 0.0);
    };
    let stride = j.len().div_ceil(SCALE_SAMPLES).max(1);
    abs_buf.clear();
    abs_buf.extend(
        j.iter()
            .zip(i)
            .step_by(stride)
            .map(|(x, y)| (a * x + b - y).abs()),
    );
    let mid = abs_buf.len() / 2;
    let (_, m, _) = abs_buf.select_nth_unstable_by(mid, f64::total_cmp);
    let t = (GAIN_HUBER * MAD_TO_SIGMA * *m).max(1e-6);
    fit(&|k| {
        let r = (a * j[k] + b - i[k]).abs();
        if r <= t { 1.0 } else { t / r }
    })
    .unwrap_or((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use facecore::synthetic::{SyntheticActor, SyntheticConfig};

    /// A sampling grid's pixel `(i, j)` is the level's pixel `(o + s i, o + s j)`.
    #[test]
    fn sample_grid_pixels_are_level_pixels() {
        let actor = SyntheticActor::new(SyntheticConfig::small().with_image_size(1280, 720))
            .expect("actor");
        let cam = &actor.rig.cameras[1];
        for (budget, want) in [(57_600, 4), (1280 * 720, 1), (16 * 9 * 100, 8)] {
            let g = SampleGrid::new(cam, budget);
            assert_eq!(g.stride, want);
            assert!(g.cam.width * g.cam.height <= budget);
            assert_eq!(g.offset, want / 2);
            let x = actor.pose(0).transform(&actor.mesh.centre());
            let (u, ug) = (
                cam.project(&x).expect("in front"),
                g.cam.project(&x).expect("in front"),
            );
            let (s, o) = (g.stride as f64, g.offset as f64);
            assert_relative_eq!(u.x, o + s * ug.x, epsilon = 1e-9);
            assert_relative_eq!(u.y, o + s * ug.y, epsilon = 1e-9);
            // The last grid pixel is inside the image, one more stride is not.
            assert!(g.offset + g.stride * (g.cam.width - 1) < cam.width);
            assert!(g.offset + g.stride * g.cam.width >= cam.width);
        }
    }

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
