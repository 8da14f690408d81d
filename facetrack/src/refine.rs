//! Keyframe refinement by multi-view photo-consistency (beyond the paper).
//!
//! The paper initialises a keyframe from fiducials alone (§4.2, eq. 1–3) and tracks every other
//! frame against it, so an error of the keyframe pose is an error of every tracked pose: the
//! keyframe's images are mapped onto the mesh at that pose, and re-rendered at the same pose
//! they reproduce themselves whatever the pose. Fiducials clicked by hand are off by a pixel or
//! two, and a proxy's fiducial vertices are not exactly where the person clicked; with a
//! 10× decimated head (1200 triangles) and 2 px click noise at 640×360 the fit alone leaves the
//! true head's vertices 0.65–1.2 px off at the keyframe (four seeds), the refinement 0.32–0.41 px.
//!
//! Its floor is the proxy's shape error (a rough surface point is seen at slightly different
//! texture points by cameras that are far apart) and the cameras' different sampling of the
//! surface: about 0.1 px on the true mesh at 640×360, 0.25 px on a 1200-triangle proxy at
//! 320×180, 0.6 px on a 600-triangle one. A fiducial fit already better than that gets worse,
//! which is why [`crate::CaptureOptions::refine_keyframes`] is off by default.
//!
//! The cameras see the same surface, so at the right pose a surface point looks the same in
//! every camera that sees it. [`refine_keyframe`] minimises, over the pose and blendshape
//! weights `θ` of eq. (12),
//!
//! ```text
//! E(θ) = Σ_{c, x ∈ S_c} Σ_{d ≠ c sees x} ρ( I_c(π_c(x; θ)) − I_d(π_d(x; θ)) )
//!        + Σ_fiducials (σ̂ / σ_f)² ‖π_c(v; θ) − u_clicked‖²
//! ```
//!
//! with `S_c` the surface points seen by the pixels (every [`RefineConfig::stride`]-th) of camera
//! `c`'s render at the current estimate, `ρ` the tracker's robust loss at the residual scale
//! `σ̂`, and the fiducials as a weak prior (σ_f = [`RefineConfig::fiducial_sigma_px`]) that
//! keeps directions the images do not constrain where the fit put them. Each residual's row is
//! the difference of two rows of eq. (14) (∇I_c A_c − ∇I_d A_d, [`crate::jacobian`]);
//! Gauss-Newton with Levenberg-Marquardt damping, coarse to fine over Gaussian-blurred grey
//! images ([`RefineConfig::blur_px`]). Cameras must share the exposure for the photometric term
//! to hold; the robust loss drops what does not match (specularities, the proxy's silhouette).

use facecore::camera::MIN_DEPTH;
use facecore::image::{gaussian_blur, gradients, sample_bilinear, to_grey};
use facecore::nalgebra::{Point3, Vector3};
use facecore::raster::{NO_TRIANGLE, RasterBuffer, rasterize_view};
use facecore::{Image, Keyframe, Par, Pose, Rig, TriMesh};

use crate::config::RobustLoss;
use crate::error::{Result, TrackError};
use crate::jacobian::{motion_jacobian_into, pixel_row, world_gradient};
use crate::normal_equations::NormalEquations;

/// Configuration of [`refine_keyframe`].
#[derive(Debug, Clone, PartialEq)]
pub struct RefineConfig {
    /// Gaussian blur of the grey images per level, pixels, coarse to fine. Default
    /// `[4, 2, 1]`: the coarsest level's basin holds a fiducial fit a few pixels off.
    pub blur_px: Vec<f64>,
    /// Gauss-Newton iterations per level at most. Default 8.
    pub iterations: usize,
    /// Every `stride`-th pixel (in both directions) of each camera's render gives a surface
    /// point. Default 2.
    pub stride: usize,
    /// Standard deviation of the clicked fiducials, pixels: their weight in the prior. Default 2.
    pub fiducial_sigma_px: f64,
    /// The robust loss of the photometric residuals. Default Tukey, as the tracker's.
    pub loss: RobustLoss,
    /// Smallest residual scale (grey levels in `[0, 1]`). Default 0.005.
    pub min_scale: f64,
    /// Surface points seen at a grazing angle (cosine of the angle between normal and view ray
    /// below this) are left out in every camera. Default 0.3.
    pub min_cos_view: f64,
    /// Stop a level when the step moves no vertex by more than this many pixels. Default 0.005.
    pub min_step_px: f64,
    /// Refine the blendshape weights too. Default `false`: the colours of a closed mouth
    /// constrain the jaw weakly (it drifts to a few per cent below closed on the synthetic
    /// actor), while the fiducials on the lips and chin fix it; the rigid pose is what the
    /// images pin down.
    pub blendshapes: bool,
    /// Whether the blur and gradients may use rayon's pool (the result is the same either
    /// way). Default [`Par::Rayon`].
    pub par: Par,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            blur_px: vec![4.0, 2.0, 1.0],
            iterations: 8,
            stride: 2,
            fiducial_sigma_px: 2.0,
            loss: RobustLoss::default(),
            min_scale: 0.005,
            min_cos_view: 0.3,
            min_step_px: 0.005,
            blendshapes: false,
            par: Par::Rayon,
        }
    }
}

impl RefineConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`TrackError::InvalidConfig`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |name: &'static str, message: String| Err(TrackError::InvalidConfig { name, message });
        if self.blur_px.is_empty() || self.blur_px.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
            return bad(
                "refine.blur_px",
                format!("{:?}: give at least one finite blur ≥ 0", self.blur_px),
            );
        }
        if self.stride == 0 {
            return bad("refine.stride", "0: give at least 1".into());
        }
        if !(self.fiducial_sigma_px.is_finite() && self.fiducial_sigma_px > 0.0) {
            return bad(
                "refine.fiducial_sigma_px",
                format!("{} must be > 0", self.fiducial_sigma_px),
            );
        }
        if !(self.min_scale.is_finite() && self.min_scale > 0.0) {
            return bad(
                "refine.min_scale",
                format!("{} must be > 0", self.min_scale),
            );
        }
        Ok(())
    }
}

/// What [`refine_keyframe`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineReport {
    /// The refined pose.
    pub pose: Pose,
    /// Gauss-Newton iterations done, all levels.
    pub iterations: usize,
    /// Mean robust photometric cost per residual at the start and the end of the finest level.
    pub cost: (f64, f64),
    /// Photometric residuals (surface point, camera pair) of the last iteration.
    pub residuals: usize,
    /// Largest displacement of a mesh vertex between the input and the refined pose, pixels,
    /// over the cameras.
    pub moved_px: f64,
}

/// One level: blurred grey images and their gradients.
struct Level {
    grey: Vec<Image>,
    gx: Vec<Image>,
    gy: Vec<Image>,
}

/// A surface point: its triangle and barycentric coordinates, and the camera that saw it.
#[derive(Clone, Copy)]
struct Sample {
    tri: u32,
    bary: [f64; 3],
    cam: usize,
}

/// The world points, their `R b_k` and visibility buffers at a pose.
struct Posed {
    world: Vec<Point3<f64>>,
    rb: Vec<Vec<Vector3<f64>>>,
    bufs: Vec<RasterBuffer>,
}

fn pose_mesh(mesh: &TriMesh, rig: &Rig, pose: &Pose, bufs: Vec<RasterBuffer>) -> Posed {
    let world: Vec<Point3<f64>> = mesh
        .deformed(&pose.blend)
        .iter()
        .map(|x| pose.transform(x))
        .collect();
    let rb = mesh
        .blendshapes
        .iter()
        .map(|b| b.offsets.iter().map(|o| pose.rotation * o).collect())
        .collect();
    let mut bufs = bufs;
    let mut scratch = Vec::new();
    for (cam, buf) in rig.cameras.iter().zip(&mut bufs) {
        rasterize_view(cam, &world, &mesh.triangles, buf, &mut scratch);
    }
    Posed { world, rb, bufs }
}

/// A surface point at the current pose: world position, area-weighted normal of its triangle
/// (and that area), world blendshape offsets `R b_k`.
struct SurfacePoint {
    x: Point3<f64>,
    normal: Vector3<f64>,
    area: f64,
    rb: Vec<Vector3<f64>>,
}

/// Where the rows are taken: the level's images, the posed mesh, the world pivot.
struct At<'a> {
    level: &'a Level,
    posed: &'a Posed,
    pivot: Vector3<f64>,
}

/// The photometric and fiducial rows of the refinement.
struct Problem<'a> {
    mesh: &'a TriMesh,
    rig: &'a Rig,
    fiducials: Option<&'a Keyframe>,
    config: &'a RefineConfig,
    depth_tol: f64,
}

impl Problem<'_> {
    /// Samples of every camera's render at `posed`.
    fn samples(&self, posed: &Posed) -> Vec<Sample> {
        let s = self.config.stride;
        let mut out = Vec::new();
        for (c, buf) in posed.bufs.iter().enumerate() {
            for r in (0..buf.height).step_by(s) {
                for col in (0..buf.width).step_by(s) {
                    let i = buf.index(r, col);
                    if buf.tri[i] == NO_TRIANGLE {
                        continue;
                    }
                    let b = buf.bary[i];
                    out.push(Sample {
                        tri: buf.tri[i],
                        bary: [f64::from(b[0]), f64::from(b[1]), f64::from(b[2])],
                        cam: c,
                    });
                }
            }
        }
        out
    }

    /// Accumulates the photometric rows into `ne` (weights at scale `scale`); returns the
    /// residuals when `scale` is `None` (to estimate it) and nothing is accumulated.
    fn photometric(
        &self,
        level: &Level,
        posed: &Posed,
        pose: &Pose,
        samples: &[Sample],
        scale: Option<f64>,
        ne: &mut NormalEquations,
    ) -> Vec<f64> {
        let n = ne.n;
        let k = n - 6;
        let pivot = pose.transform(&self.mesh.centre()).coords;
        let (mut gc, mut gd) = (vec![0.0; n], vec![0.0; n]);
        let at = At {
            level,
            posed,
            pivot,
        };
        let mut pt = SurfacePoint {
            x: Point3::origin(),
            normal: Vector3::zeros(),
            area: 0.0,
            rb: vec![Vector3::zeros(); k],
        };
        let mut residuals = Vec::new();
        let loss = self.config.loss;
        for s in samples {
            let t = self.mesh.triangles[s.tri as usize];
            pt.x = Point3::from(
                (0..3)
                    .map(|j| posed.world[t[j] as usize].coords * s.bary[j])
                    .sum::<Vector3<f64>>(),
            );
            pt.normal = TriMesh::triangle_normal(&posed.world, t);
            pt.area = pt.normal.norm();
            if pt.area <= 0.0 {
                continue;
            }
            for (kk, r) in pt.rb.iter_mut().enumerate() {
                *r = (0..3)
                    .map(|j| posed.rb[kk][t[j] as usize] * s.bary[j])
                    .sum();
            }
            let Some(ic) = self.observe(&at, s.cam, &pt, &mut gc) else {
                continue;
            };
            for d in 0..self.rig.len() {
                if d == s.cam {
                    continue;
                }
                let Some(id) = self.observe(&at, d, &pt, &mut gd) else {
                    continue;
                };
                let e = ic - id;
                match scale {
                    None => residuals.push(e),
                    Some(sc) => {
                        let w = loss.weight(e, sc);
                        ne.cost += loss.rho(e, sc);
                        ne.sse += e * e;
                        ne.count += 1;
                        if w == 0.0 {
                            continue;
                        }
                        for i in 0..n {
                            let gi = gc[i] - gd[i];
                            ne.b[i] -= w * gi * e;
                            for j in i..n {
                                ne.h[i * n + j] += w * gi * (gc[j] - gd[j]);
                            }
                        }
                    }
                }
            }
        }
        residuals
    }

    /// The grey value of the surface point in camera `c` and its row `∇Iᵀ A` (into `row`), when
    /// `c` sees it (in the image, not hidden, not at a grazing angle).
    fn observe(&self, at: &At<'_>, c: usize, pt: &SurfacePoint, row: &mut [f64]) -> Option<f64> {
        let (level, posed) = (at.level, at.posed);
        let (x, normal, area) = (&pt.x, &pt.normal, pt.area);
        let mut px = [0.0f32; 1];
        let cam = &self.rig.cameras[c];
        let pc = cam.to_camera(x);
        if pc.z <= MIN_DEPTH {
            return None;
        }
        let view = cam.centre - x.coords;
        if normal.dot(&view) < self.config.min_cos_view * area * view.norm() {
            return None;
        }
        let u = cam.project_camera(&pc);
        if !cam.contains(&u) {
            return None;
        }
        let buf = &posed.bufs[c];
        let i = buf.index(
            (u.y.round() as usize).min(buf.height - 1),
            (u.x.round() as usize).min(buf.width - 1),
        );
        if pc.z > f64::from(buf.depth[i]) + self.depth_tol {
            return None;
        }
        if !sample_bilinear(&level.grey[c].view(), u.x, u.y, &mut px) {
            return None;
        }
        let value = f64::from(px[0]);
        let mut g = [0.0f32; 1];
        sample_bilinear(&level.gx[c].view(), u.x, u.y, &mut g);
        let gx = f64::from(g[0]);
        sample_bilinear(&level.gy[c].view(), u.x, u.y, &mut g);
        let gy = f64::from(g[0]);
        let gamma = world_gradient(cam, &pc, gx, gy);
        pixel_row(&gamma, &(x.coords - at.pivot), &pt.rb, row);
        Some(value)
    }

    /// Adds the fiducial prior at weight `w` per squared pixel.
    fn fiducial_prior(&self, posed: &Posed, pose: &Pose, w: f64, ne: &mut NormalEquations) {
        let Some(kf) = self.fiducials else { return };
        let n = ne.n;
        let pivot = pose.transform(&self.mesh.centre()).coords;
        let mut a = vec![0.0; 2 * n];
        for p in &kf.points {
            let Some(cam) = self.rig.find(&p.camera).map(|c| &self.rig.cameras[c.0]) else {
                continue;
            };
            let Some(x) = posed.world.get(p.vertex) else {
                continue;
            };
            let Some(u) = cam.project(x) else { continue };
            let rb: Vec<Vector3<f64>> = posed.rb[..n - 6].iter().map(|b| b[p.vertex]).collect();
            motion_jacobian_into(cam, &x.coords, &pivot, &rb, &mut a);
            let r = [p.uv[0] - u.x, p.uv[1] - u.y];
            for d in 0..2 {
                let g = &a[d * n..(d + 1) * n];
                for i in 0..n {
                    ne.b[i] += w * g[i] * r[d];
                    for j in i..n {
                        ne.h[i * n + j] += w * g[i] * g[j];
                    }
                }
            }
        }
    }
}

/// Largest pixel distance of a vertex between two posings, over the cameras.
fn max_vertex_shift(rig: &Rig, a: &[Point3<f64>], b: &[Point3<f64>]) -> f64 {
    let mut m = 0.0f64;
    for cam in &rig.cameras {
        for (p, q) in a.iter().zip(b) {
            if let (Some(u), Some(v)) = (cam.project(p), cam.project(q)) {
                m = m.max((u - v).norm());
            }
        }
    }
    m
}

/// Median of absolute values times 1.4826 (the normal-consistent MAD scale).
fn mad_scale(r: &mut [f64]) -> f64 {
    if r.is_empty() {
        return 0.0;
    }
    for v in r.iter_mut() {
        *v = v.abs();
    }
    let mid = r.len() / 2;
    r.select_nth_unstable_by(mid, f64::total_cmp);
    1.4826 * r[mid]
}

/// Refines a keyframe pose by multi-view photo-consistency (see the module docs), starting from
/// `pose` (e.g. the fiducial fit), with `fiducials` (the clicked points, if any) as a prior.
///
/// # Errors
/// [`TrackError::InvalidConfig`] for a bad configuration; [`TrackError::CameraCount`] when
/// `images` is not one image per camera.
pub fn refine_keyframe(
    mesh: &TriMesh,
    rig: &Rig,
    images: &[Image],
    pose: &Pose,
    fiducials: Option<&Keyframe>,
    config: &RefineConfig,
) -> Result<RefineReport> {
    config.validate()?;
    if images.len() != rig.len() {
        return Err(TrackError::CameraCount {
            what: "keyframe refinement".into(),
            expected: rig.len(),
            found: images.len(),
        });
    }
    let bs = mesh.bounding_sphere();
    let problem = Problem {
        mesh,
        rig,
        fiducials,
        config,
        depth_tol: 0.02 * bs.radius,
    };
    let n = 6 + if config.blendshapes {
        mesh.blendshapes.len()
    } else {
        0
    };
    let grey: Vec<Image> = images.iter().map(|i| to_grey(&i.view())).collect();
    let new_bufs = || {
        rig.cameras
            .iter()
            .map(|c| RasterBuffer::new(c.width, c.height))
            .collect::<Vec<_>>()
    };
    let start = pose_mesh(mesh, rig, pose, new_bufs());
    let mut current = pose.clone();
    let mut posed = pose_mesh(mesh, rig, &current, new_bufs());
    let mut iterations = 0;
    let mut cost = (f64::NAN, f64::NAN);
    let mut residuals = 0;
    let mut ne = NormalEquations::new(n);
    let mut theta = vec![0.0; n];
    let mut work = Vec::new();
    for &sigma in &config.blur_px {
        let level = {
            let blurred: Vec<Image> = grey
                .iter()
                .map(|g| {
                    if sigma > 0.0 {
                        gaussian_blur(&g.view(), sigma, config.par)
                    } else {
                        g.clone()
                    }
                })
                .collect();
            let (gx, gy): (Vec<Image>, Vec<Image>) = blurred
                .iter()
                .map(|b| gradients(&b.view(), config.par))
                .unzip();
            Level {
                grey: blurred,
                gx,
                gy,
            }
        };
        let samples = problem.samples(&posed);
        ne.reset(n);
        let mut r = problem.photometric(&level, &posed, &current, &samples, None, &mut ne);
        let scale = mad_scale(&mut r).max(config.min_scale);
        let prior_w = (scale / config.fiducial_sigma_px).powi(2);
        let evaluate = |pose: &Pose, posed: &Posed, ne: &mut NormalEquations| {
            ne.reset(n);
            problem.photometric(&level, posed, pose, &samples, Some(scale), ne);
            let photo = ne.mean_cost();
            let count = ne.count;
            problem.fiducial_prior(posed, pose, prior_w, ne);
            ne.symmetrize();
            (photo, count)
        };
        let (mut level_cost, mut count) = evaluate(&current, &posed, &mut ne);
        let level_start = level_cost;
        let mut mu = 1e-4;
        for _ in 0..config.iterations {
            if count == 0 {
                break;
            }
            iterations += 1;
            let mut go_on = false;
            for _ in 0..6 {
                if !ne.solve_damped_into(mu, &mut theta, &mut work) {
                    mu *= 10.0;
                    continue;
                }
                let mut trial = current.clone();
                let pivot = current.transform(&mesh.centre());
                trial.apply_increment(
                    &Vector3::new(theta[0], theta[1], theta[2]),
                    &Vector3::new(theta[3], theta[4], theta[5]),
                    &theta[6..],
                    &pivot,
                );
                let trial_posed = pose_mesh(mesh, rig, &trial, std::mem::take(&mut posed.bufs));
                let shift = max_vertex_shift(rig, &posed.world, &trial_posed.world);
                let mut trial_ne = NormalEquations::new(n);
                let (c, k) = evaluate(&trial, &trial_posed, &mut trial_ne);
                if c <= level_cost && k > 0 {
                    current = trial;
                    posed = trial_posed;
                    ne = trial_ne;
                    level_cost = c;
                    count = k;
                    mu = (mu * 0.3).max(1e-6);
                    go_on = shift >= config.min_step_px;
                    break;
                }
                posed.bufs = trial_posed.bufs;
                posed = pose_mesh(mesh, rig, &current, std::mem::take(&mut posed.bufs));
                mu *= 10.0;
            }
            if !go_on {
                break;
            }
        }
        cost = (level_start, level_cost);
        residuals = count;
    }
    let moved_px = max_vertex_shift(rig, &start.world, &posed.world);
    Ok(RefineReport {
        pose: current,
        iterations,
        cost,
        residuals,
        moved_px,
    })
}
