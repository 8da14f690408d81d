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
        obs.push(Obs {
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

/// Fits a pose to a keyframe's fiducials (see the module docs). With `seed`, only that start is
/// tried (re-anchoring near a known pose); otherwise the 24 axis-aligned starts.
///
/// # Errors
/// [`TrackError::UnknownCamera`], [`TrackError::UnknownVertex`], [`TrackError::InvalidFiducial`],
/// [`TrackError::TooFewFiducials`] (fewer than `(6 + K)/2` points), [`TrackError::InvalidPose`]
/// for a bad seed, [`TrackError::SingularFiducials`] when no start gives a solvable system.
pub fn fit_fiducials(
    mesh: &TriMesh,
    rig: &Rig,
    keyframe: &Keyframe,
    config: &TrackerConfig,
    seed: Option<&Pose>,
) -> Result<KeyframeFit> {
    let obs = validate(mesh, rig, keyframe)?;
    let k = mesh.blendshapes.len();
    let starts: Vec<Pose> = if let Some(s) = seed {
        s.validate(k).map_err(|e| TrackError::InvalidPose {
            what: "fiducial seed".into(),
            message: e.to_string(),
        })?;
        vec![s.clone()]
    } else {
        let target = start_target(mesh, rig, &obs);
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
        if let Some((fit, cost)) = run_lm(mesh, rig, &obs, config, start) {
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
