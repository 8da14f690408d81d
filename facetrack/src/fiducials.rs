//! Keyframe initialisation from fiducial points (paper §4.2, "matching the proxy mesh to these
//! key-frames via a small set of fiducial points").
//!
//! Each fiducial ties a mesh vertex to a pixel in one camera. The pose `(R, t, λ)` minimises the
//! reprojection error `Σ ‖u_i − Ψ_c(R_cᵀ(R(v_i + Σ λ_k b_{k,i}) + t − t_c))‖²` (eq. 1–3) by
//! Levenberg-Marquardt, with the same increment as tracking (a proper rotation about the mesh
//! centre, [`facecore::Pose::apply_increment`]) and a weak prior `λ = 0` for weights no fiducial
//! observes. The fit starts from a default pose in front of the rig — the mesh centre at the point
//! nearest to all camera axes — and tries the 24 axis-aligned rotations (identity first), keeping
//! the lowest error, so a mesh modelled in any axis convention is found.
//!
//! The fit is judged ([`FiducialCheck`]): points far outside their camera's image are dropped
//! before fitting, then the worst point is dropped and the fit repeated while it misses by more
//! than the outlier threshold (up to a fraction of the points); the dropped points are named in
//! [`KeyframeFit::dropped`]. A repeated point, vertices on one spot or line, image points on
//! one spot, or a residual still too large are refused with
//! [`TrackError::UnreliableFiducials`] rather than returned as a pose.

use facecore::camera::MIN_DEPTH;
use facecore::nalgebra::{Matrix3, Point3, Vector3};
use facecore::{Keyframe, Pose, Rig, TriMesh};

use crate::config::TrackerConfig;
use crate::error::{Result, TrackError};
use crate::normal_equations::solve_damped;
use crate::report::KeyframeFit;

/// Penalty in squared pixels for a fiducial whose vertex lies behind its camera.
const BEHIND_PENALTY: f64 = 1e8;
/// Relative cost decrease below which the fit stops.
const COST_TOLERANCE: f64 = 1e-12;

/// One validated fiducial: camera index, vertex index, observed pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Obs {
    /// Position in the keyframe's list.
    index: usize,
    cam: usize,
    vertex: usize,
    u: [f64; 2],
}

/// Checks the points against the mesh and rig.
fn validate(mesh: &TriMesh, rig: &Rig, keyframe: &Keyframe) -> Result<Vec<Obs>> {
    let unknowns = 6 + mesh.blendshapes.len();
    let mut obs = Vec::with_capacity(keyframe.points.len());
    for (index, p) in keyframe.points.iter().enumerate() {
        let cam = rig
            .find(&p.camera)
            .ok_or_else(|| TrackError::UnknownCamera {
                index,
                camera: p.camera.clone(),
            })?;
        if p.vertex >= mesh.num_vertices() {
            return Err(TrackError::UnknownVertex {
                index,
                vertex: p.vertex,
                vertices: mesh.num_vertices(),
            });
        }
        if !p.uv.iter().all(|v| v.is_finite()) {
            return Err(TrackError::InvalidFiducial { index, uv: p.uv });
        }
        if let Some(prev) = obs
            .iter()
            .find(|o: &&Obs| o.cam == cam.0 && o.vertex == p.vertex)
        {
            return Err(TrackError::UnreliableFiducials {
                reason: format!(
                    "fiducial {index} repeats fiducial {} (camera '{}', vertex {}); give each vertex once per camera",
                    prev.index, p.camera, p.vertex
                ),
                dropped: Vec::new(),
            });
        }
        obs.push(Obs {
            index,
            cam: cam.0,
            vertex: p.vertex,
            u: p.uv,
        });
    }
    if 2 * obs.len() < unknowns {
        return Err(TrackError::TooFewFiducials {
            found: obs.len(),
            unknowns,
        });
    }
    Ok(obs)
}

/// The 24 proper rotations that map coordinate axes to coordinate axes, identity first.
fn axis_rotations() -> Vec<Matrix3<f64>> {
    let mut out = vec![Matrix3::identity()];
    let perms = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    for p in perms {
        for signs in 0..8u32 {
            let mut m = Matrix3::zeros();
            for (row, &col) in p.iter().enumerate() {
                m[(row, col)] = if signs & (1 << row) != 0 { -1.0 } else { 1.0 };
            }
            if m.determinant() > 0.0 && m != Matrix3::identity() {
                out.push(m);
            }
        }
    }
    out
}

/// The point nearest (in least squares) to all camera optical axes, or `None` when the axes are
/// (nearly) parallel or there is a single camera.
#[must_use]
pub fn rig_focus(rig: &Rig) -> Option<Point3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for cam in &rig.cameras {
        let d = cam.rotation.column(2).into_owned();
        let p = Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * cam.centre;
    }
    let eig = a.symmetric_eigenvalues();
    let (lo, hi) = (eig.min(), eig.max());
    if lo.is_nan() || lo <= 1e-6 * hi.max(1e-300) {
        return None;
    }
    a.try_inverse().map(|inv| Point3::from(inv * b))
}

/// Where the default start pose puts the mesh centre: [`rig_focus`] when it is defined and in
/// front of the fiducials' cameras; otherwise on the first fiducial camera's axis at the depth
/// that matches the fiducials' spread in the image to their spread on the mesh.
fn start_target(mesh: &TriMesh, rig: &Rig, obs: &[Obs]) -> Point3<f64> {
    if let Some(p) = rig_focus(rig) {
        if obs
            .iter()
            .all(|o| rig.cameras[o.cam].to_camera(&p).z > MIN_DEPTH)
        {
            return p;
        }
    }
    let c0 = obs[0].cam;
    let cam = &rig.cameras[c0];
    let pts: Vec<&Obs> = obs.iter().filter(|o| o.cam == c0).collect();
    let n = pts.len() as f64;
    let (mut mu, mut mv) = ([0.0; 2], Vector3::zeros());
    for o in &pts {
        mu[0] += o.u[0] / n;
        mu[1] += o.u[1] / n;
        mv += mesh.positions[o.vertex].coords / n;
    }
    let (mut spx, mut sm) = (0.0, 0.0);
    for o in &pts {
        spx += ((o.u[0] - mu[0]).powi(2) + (o.u[1] - mu[1]).powi(2)) / n;
        sm += (mesh.positions[o.vertex].coords - mv).norm_squared() / n;
    }
    let depth = if spx > 0.0 && sm > 0.0 {
        cam.focal.x * sm.sqrt() / spx.sqrt()
    } else {
        1.0
    };
    Point3::from(cam.centre + cam.rotation.column(2).into_owned() * depth)
}

/// How a keyframe fiducial fit is judged; `Default` suits clicked points (a pixel or two of
/// noise) on footage of any size.
#[derive(Debug, Clone, PartialEq)]
pub struct FiducialCheck {
    /// A point is an outlier when its residual exceeds the larger of this, pixels, and
    /// [`FiducialCheck::outlier_factor`] × the median residual. Default 8.
    pub outlier_px: f64,
    /// See [`FiducialCheck::outlier_px`]. Default 4.
    pub outlier_factor: f64,
    /// Largest fraction of the points that may be dropped as outliers. Default 0.25.
    pub max_outlier_fraction: f64,
    /// A fit whose RMS residual over the kept points exceeds this is refused, pixels.
    /// Default 4.
    pub max_rms_px: f64,
    /// Smallest spread of the fiducial vertices on the mesh: the second largest over the largest
    /// singular value of their centred positions (0 for points on a line). Default 0.05.
    pub min_spread_ratio: f64,
    /// Smallest RMS distance of a camera's points from their centroid, pixels, for every
    /// camera with two points or more. Default 1.
    pub min_image_spread_px: f64,
    /// A point farther outside its camera's image than this fraction of the image's larger
    /// side is dropped before fitting (no vertex seen by the camera projects there).
    /// Default 0.5.
    pub outside_margin: f64,
}

impl Default for FiducialCheck {
    fn default() -> Self {
        FiducialCheck {
            outlier_px: 8.0,
            outlier_factor: 4.0,
            max_outlier_fraction: 0.25,
            max_rms_px: 4.0,
            min_spread_ratio: 0.05,
            min_image_spread_px: 1.0,
            outside_margin: 0.5,
        }
    }
}

impl FiducialCheck {
    /// Checks every field's range.
    ///
    /// # Errors
    /// [`TrackError::InvalidConfig`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("fiducial_check.outlier_px", self.outlier_px),
            ("fiducial_check.outlier_factor", self.outlier_factor),
            ("fiducial_check.max_rms_px", self.max_rms_px),
            ("fiducial_check.outside_margin", self.outside_margin),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                return Err(TrackError::InvalidConfig {
                    name,
                    message: format!("{v} must be positive and finite"),
                });
            }
        }
        let unit = [
            (
                "fiducial_check.max_outlier_fraction",
                self.max_outlier_fraction,
            ),
            ("fiducial_check.min_spread_ratio", self.min_spread_ratio),
        ];
        for (name, v) in unit {
            if !(0.0..1.0).contains(&v) {
                return Err(TrackError::InvalidConfig {
                    name,
                    message: format!("{v} must lie in [0, 1)"),
                });
            }
        }
        if !(self.min_image_spread_px.is_finite() && self.min_image_spread_px >= 0.0) {
            return Err(TrackError::InvalidConfig {
                name: "fiducial_check.min_image_spread_px",
                message: format!("{} must be non-negative", self.min_image_spread_px),
            });
        }
        Ok(())
    }
}

/// How far `o` lies outside its camera's image, pixels (0 inside).
fn outside_px(rig: &Rig, o: &Obs) -> f64 {
    let cam = &rig.cameras[o.cam];
    let d = |v: f64, n: usize| (-0.5 - v).max(v - (n as f64 - 0.5)).max(0.0);
    d(o.u[0], cam.width).max(d(o.u[1], cam.height))
}

/// Refuses point sets whose geometry cannot fix a pose: too few equations, vertices on one spot
/// or line, a camera's points on one spot.
fn check_geometry(
    mesh: &TriMesh,
    rig: &Rig,
    obs: &[Obs],
    check: &FiducialCheck,
    dropped: &[(usize, f64)],
) -> Result<()> {
    let unknowns = 6 + mesh.blendshapes.len();
    if 2 * obs.len() < unknowns {
        return Err(TrackError::TooFewFiducials {
            found: obs.len(),
            unknowns,
        });
    }
    let refuse = |reason: String| TrackError::UnreliableFiducials {
        reason,
        dropped: dropped.iter().map(|d| d.0).collect(),
    };
    let n = obs.len() as f64;
    let mean = obs
        .iter()
        .fold(Vector3::zeros(), |a, o| a + mesh.positions[o.vertex].coords)
        / n;
    let mut cov = Matrix3::zeros();
    for o in obs {
        let d = mesh.positions[o.vertex].coords - mean;
        cov += d * d.transpose();
    }
    let mut eig: Vec<f64> = cov
        .symmetric_eigenvalues()
        .iter()
        .map(|v| v.max(0.0))
        .collect();
    eig.sort_by(|a, b| b.total_cmp(a));
    let ratio = if eig[0] > 0.0 {
        (eig[1] / eig[0]).sqrt()
    } else {
        0.0
    };
    if ratio.is_nan() || ratio < check.min_spread_ratio {
        return Err(refuse(format!(
            "the fiducial vertices lie on one spot or line (spread ratio {ratio:.3}, at least {} needed); \
             spread the points over the face",
            check.min_spread_ratio
        )));
    }
    for (c, cam) in rig.cameras.iter().enumerate() {
        let pts: Vec<&Obs> = obs.iter().filter(|o| o.cam == c).collect();
        if pts.len() < 2 {
            continue;
        }
        let m = pts.len() as f64;
        let (mx, my) = pts
            .iter()
            .fold((0.0, 0.0), |(x, y), o| (x + o.u[0] / m, y + o.u[1] / m));
        let spread = (pts
            .iter()
            .map(|o| (o.u[0] - mx).powi(2) + (o.u[1] - my).powi(2))
            .sum::<f64>()
            / m)
            .sqrt();
        if spread.is_nan() || spread < check.min_image_spread_px {
            return Err(refuse(format!(
                "the {} points in camera '{}' lie within {spread:.2} px of each other; \
                 they must be clicked on different features",
                pts.len(),
                cam.name
            )));
        }
    }
    Ok(())
}

/// Per-point reprojection errors at `pose`, pixels (infinite behind the camera).
fn residuals(mesh: &TriMesh, rig: &Rig, obs: &[Obs], pose: &Pose) -> Vec<f64> {
    obs.iter()
        .map(|o| {
            let w = pose.transform(&model_point(mesh, o.vertex, &pose.blend));
            rig.cameras[o.cam].project(&w).map_or(f64::INFINITY, |u| {
                ((u.x - o.u[0]).powi(2) + (u.y - o.u[1]).powi(2)).sqrt()
            })
        })
        .collect()
}

/// Fits a pose to a keyframe's fiducials (see the module docs): outliers dropped and named,
/// unreliable fits refused. With `seed`, only that start is tried (re-anchoring near a known
/// pose); otherwise the 24 axis-aligned starts.
///
/// # Errors
/// [`TrackError::UnknownCamera`], [`TrackError::UnknownVertex`], [`TrackError::InvalidFiducial`],
/// [`TrackError::TooFewFiducials`] (fewer than `(6 + K)/2` points), [`TrackError::InvalidPose`]
/// for a bad seed, [`TrackError::SingularFiducials`] when no start gives a solvable system,
/// [`TrackError::UnreliableFiducials`] for a repeated point, degenerate geometry, too many
/// outliers or a residual above [`FiducialCheck::max_rms_px`].
pub fn fit_fiducials(
    mesh: &TriMesh,
    rig: &Rig,
    keyframe: &Keyframe,
    config: &TrackerConfig,
    seed: Option<&Pose>,
) -> Result<KeyframeFit> {
    let check = &config.fiducial_check;
    let all = validate(mesh, rig, keyframe)?;
    let max_drop = (check.max_outlier_fraction * all.len() as f64).floor() as usize;
    let mut dropped: Vec<(usize, f64)> = Vec::new();
    let mut obs = Vec::with_capacity(all.len());
    for o in all {
        let cam = &rig.cameras[o.cam];
        let off = outside_px(rig, &o);
        if off > check.outside_margin * cam.width.max(cam.height) as f64 {
            dropped.push((o.index, off));
        } else {
            obs.push(o);
        }
    }
    if dropped.len() > max_drop {
        return Err(TrackError::UnreliableFiducials {
            reason: format!(
                "{} of {} points lie far outside their camera's image (at most {max_drop} may be dropped); \
                 check the u/v order, the camera names and the image size in rig.json",
                dropped.len(),
                obs.len() + dropped.len()
            ),
            dropped: dropped.iter().map(|d| d.0).collect(),
        });
    }
    loop {
        check_geometry(mesh, rig, &obs, check, &dropped)?;
        let mut fit = fit_once(mesh, rig, &obs, config, seed)?;
        let r = residuals(mesh, rig, &obs, &fit.pose);
        let mut sorted = r.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let threshold = check.outlier_px.max(check.outlier_factor * median);
        let (worst, worst_px) = r
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        let can_drop =
            dropped.len() < max_drop && 2 * (obs.len() - 1) >= 6 + mesh.blendshapes.len();
        if worst_px > threshold && can_drop {
            dropped.push((obs[worst].index, worst_px));
            obs.remove(worst);
            continue;
        }
        if fit.rms_px.is_nan() || fit.rms_px > check.max_rms_px {
            return Err(TrackError::UnreliableFiducials {
                reason: format!(
                    "the fit misses the points by {:.2} px RMS (max {:.2} px, point {}), more than {} px, \
                     after dropping {} outliers; check the u/v order, the camera names and the vertex indices",
                    fit.rms_px,
                    fit.max_px,
                    obs[worst].index,
                    check.max_rms_px,
                    dropped.len()
                ),
                dropped: dropped.iter().map(|d| d.0).collect(),
            });
        }
        fit.dropped = dropped;
        return Ok(fit);
    }
}

/// One fit of the points `obs` (no judging).
fn fit_once(
    mesh: &TriMesh,
    rig: &Rig,
    obs: &[Obs],
    config: &TrackerConfig,
    seed: Option<&Pose>,
) -> Result<KeyframeFit> {
    let k = mesh.blendshapes.len();
    let starts: Vec<Pose> = if let Some(s) = seed {
        s.validate(k).map_err(|e| TrackError::InvalidPose {
            what: "fiducial seed".into(),
            message: e.to_string(),
        })?;
        vec![s.clone()]
    } else {
        let target = start_target(mesh, rig, obs);
        let m = mesh.centre();
        axis_rotations()
            .into_iter()
            .map(|r| Pose {
                rotation: r,
                translation: target.coords - r * m.coords,
                blend: vec![0.0; k],
            })
            .collect()
    };
    let nstarts = starts.len();
    let mut best: Option<KeyframeFit> = None;
    let mut best_cost = f64::INFINITY;
    for start in starts {
        if let Some((fit, cost)) = run_lm(mesh, rig, obs, config, start) {
            if cost < best_cost {
                best_cost = cost;
                best = Some(fit);
            }
        }
    }
    let mut fit = best.ok_or_else(|| TrackError::SingularFiducials {
        message: "no starting pose gave a positive-definite system".into(),
    })?;
    fit.starts = nstarts;
    Ok(fit)
}

/// Squared reprojection errors (with the behind-camera penalty) and the blend prior.
fn cost(mesh: &TriMesh, rig: &Rig, obs: &[Obs], pose: &Pose, prior: f64) -> (f64, f64, f64) {
    let mut sum = 0.0;
    let mut sum_px = 0.0;
    let mut max_px: f64 = 0.0;
    for o in obs {
        let x = model_point(mesh, o.vertex, &pose.blend);
        let w = pose.transform(&x);
        match rig.cameras[o.cam].project(&w) {
            Some(u) => {
                let e2 = (u.x - o.u[0]).powi(2) + (u.y - o.u[1]).powi(2);
                sum += e2;
                sum_px += e2;
                max_px = max_px.max(e2.sqrt());
            }
            None => {
                sum += BEHIND_PENALTY;
                sum_px += BEHIND_PENALTY;
                max_px = f64::INFINITY;
            }
        }
    }
    for l in &pose.blend {
        sum += (prior * l).powi(2);
    }
    (sum, (sum_px / obs.len() as f64).sqrt(), max_px)
}

fn model_point(mesh: &TriMesh, v: usize, blend: &[f64]) -> Point3<f64> {
    let mut x = mesh.positions[v];
    for (b, &l) in mesh.blendshapes.iter().zip(blend) {
        x += b.offsets[v] * l;
    }
    x
}

/// One Levenberg-Marquardt run; `None` when the system was never solvable.
fn run_lm(
    mesh: &TriMesh,
    rig: &Rig,
    obs: &[Obs],
    config: &TrackerConfig,
    mut pose: Pose,
) -> Option<(KeyframeFit, f64)> {
    let k = mesh.blendshapes.len();
    let n = 6 + k;
    let prior = config.fiducial_blend_prior;
    let centre = mesh.centre();
    let (mut cur, _, _) = cost(mesh, rig, obs, &pose, prior);
    let mut mu = 1e-3;
    let mut h = vec![0.0; n * n];
    let mut g = vec![0.0; n];
    let mut theta = vec![0.0; n];
    let mut work = Vec::new();
    let mut row = [vec![0.0; n], vec![0.0; n]];
    let mut iterations = 0;
    let mut converged = false;
    let mut solved_once = false;
    while iterations < config.fiducial_iterations {
        iterations += 1;
        h.iter_mut().for_each(|v| *v = 0.0);
        g.iter_mut().for_each(|v| *v = 0.0);
        let pivot = pose.transform(&centre);
        for o in obs {
            let cam = &rig.cameras[o.cam];
            let x = model_point(mesh, o.vertex, &pose.blend);
            let w = pose.transform(&x);
            let pc = cam.to_camera(&w);
            if pc.z <= MIN_DEPTH {
                continue;
            }
            let u = cam.project_camera(&pc);
            let jw = cam.world_jacobian(&w);
            let a = w - pivot;
            for d in 0..2 {
                let gw = Vector3::new(jw[(d, 0)], jw[(d, 1)], jw[(d, 2)]);
                let go = a.cross(&gw);
                row[d][..3].copy_from_slice(go.as_slice());
                row[d][3..6].copy_from_slice(gw.as_slice());
                for (kk, b) in mesh.blendshapes.iter().enumerate() {
                    row[d][6 + kk] = gw.dot(&(pose.rotation * b.offsets[o.vertex]));
                }
            }
            let e = [o.u[0] - u.x, o.u[1] - u.y];
            for d in 0..2 {
                for i in 0..n {
                    g[i] += row[d][i] * e[d];
                    for j in 0..n {
                        h[i * n + j] += row[d][i] * row[d][j];
                    }
                }
            }
        }
        for (kk, l) in pose.blend.iter().enumerate() {
            let i = 6 + kk;
            h[i * n + i] += prior * prior;
            g[i] -= prior * prior * l;
        }
        // Inner loop: raise the damping until a step lowers the cost.
        let mut accepted = false;
        while mu <= config.damping_max {
            if !solve_damped(&h, &g, n, mu, &mut theta, &mut work) {
                mu *= config.damping_factor;
                continue;
            }
            solved_once = true;
            let mut trial = pose.clone();
            trial.apply_increment(
                &Vector3::new(theta[0], theta[1], theta[2]),
                &Vector3::new(theta[3], theta[4], theta[5]),
                &theta[6..],
                &pivot,
            );
            let (c, _, _) = cost(mesh, rig, obs, &trial, prior);
            if c <= cur {
                let small = cur - c <= COST_TOLERANCE * cur.max(1e-300);
                pose = trial;
                cur = c;
                mu = (mu / config.damping_factor).max(1e-12);
                accepted = true;
                converged = small;
                break;
            }
            mu *= config.damping_factor;
        }
        if !accepted || converged {
            converged = converged || solved_once;
            break;
        }
    }
    if !solved_once {
        return None;
    }
    let (c, rms_px, max_px) = cost(mesh, rig, obs, &pose, prior);
    Some((
        KeyframeFit {
            pose,
            rms_px,
            max_px,
            iterations,
            starts: 1,
            converged,
            dropped: Vec::new(),
        },
        c,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn there_are_24_distinct_proper_axis_rotations() {
        let r = axis_rotations();
        assert_eq!(r.len(), 24);
        for (i, a) in r.iter().enumerate() {
            approx::assert_relative_eq!(a.determinant(), 1.0, epsilon = 1e-12);
            for b in &r[..i] {
                assert!((a - b).norm() > 0.5);
            }
        }
    }
}
