//! Per-pixel Jacobians of the image motion: eq. (8)–(12).
//!
//! A surface point at world position `X` (current estimate) moves under the increment
//! `θ = [ω, Δt, Δλ]` — a rotation about the pivot `p` (the mesh centre's world position, paper:
//! "rotation around the model's center point"), a translation and blendshape changes — by
//!
//! ```text
//! ΔX = ω × (X − p) + Δt + Σ_k Δλ_k R b_k = [−[X − p]×   I₃   R b] θ        (eq. 7, 10)
//! ```
//!
//! and its pixel by `Δu = J_Ψ R_cᵀ ΔX = A_u θ` (eq. 8, 12), with `J_Ψ` the projection Jacobian of
//! eq. (9) ([`facecore::Camera::projection_jacobian`]). The paper writes the blendshape column
//! as `−R b`; with `x = v + λ b` (eq. 3) the derivative of `X = R x + t` is `+R b`, which is the
//! sign used here (verified numerically in the tests). One row of eq. (14) is
//! `g = ∇I(u)ᵀ A_u`, computed without forming `A_u`:
//!
//! ```text
//! γ = R_c J_Ψᵀ ∇I          (the image gradient pulled back to a world direction)
//! g = [ (X − p) × γ,  γ,  γ · R b_1, …, γ · R b_K ]
//! ```
//!
//! (from `γᵀ(−[a]× ω) = ω · (a × γ)`).

use facecore::Camera;
use facecore::nalgebra::{Matrix2x3, Vector2, Vector3};

/// The full `2 × (6 + K)` matrix `A_u` of eq. (12) at the world point `x` (rows: `∂u/∂θ`,
/// `∂v/∂θ`), for a pivot `pivot` and world-space blendshape offsets `rb` (`R b_k` at the point),
/// written row-major into `out` (length `2 (6 + K)`). Used for checks and fiducials; the tracker
/// uses [`pixel_row`].
pub fn motion_jacobian_into(
    cam: &Camera,
    x: &Vector3<f64>,
    pivot: &Vector3<f64>,
    rb: &[Vector3<f64>],
    out: &mut [f64],
) {
    let n = 6 + rb.len();
    debug_assert_eq!(out.len(), 2 * n);
    let jw: Matrix2x3<f64> = cam.world_jacobian(&(*x).into());
    let a = x - pivot;
    for d in 0..2 {
        let gw = Vector3::new(jw[(d, 0)], jw[(d, 1)], jw[(d, 2)]);
        let r = &mut out[d * n..(d + 1) * n];
        let go = a.cross(&gw);
        r[..3].copy_from_slice(go.as_slice());
        r[3..6].copy_from_slice(gw.as_slice());
        for (k, b) in rb.iter().enumerate() {
            r[6 + k] = gw.dot(b);
        }
    }
}

/// The world direction `γ = R_c J_Ψᵀ ∇I` of an image gradient `(gx, gy)` at camera coordinates
/// `pc` (eq. 9 transposed, lens distortion included).
#[inline]
#[must_use]
pub fn world_gradient(cam: &Camera, pc: &Vector3<f64>, gx: f64, gy: f64) -> Vector3<f64> {
    if !cam.distortion.is_zero() {
        return cam.rotation * cam.projection_jacobian(pc).tr_mul(&Vector2::new(gx, gy));
    }
    let iz = 1.0 / pc.z;
    let fx = cam.focal.x * gx;
    let fy = cam.focal.y * gy;
    let q = Vector3::new(-fx * iz, -fy * iz, (fx * pc.x + fy * pc.y) * iz * iz);
    cam.rotation * q
}

/// Writes one row `g = ∇Iᵀ A_u` of eq. (14) into `out` (length `6 + K`): `gamma` from
/// [`world_gradient`], `a = X − p`, `rb_dot[k] = R b_k` at the point.
#[inline]
pub fn pixel_row(gamma: &Vector3<f64>, a: &Vector3<f64>, rb: &[Vector3<f64>], out: &mut [f64]) {
    let go = a.cross(gamma);
    out[0] = go.x;
    out[1] = go.y;
    out[2] = go.z;
    out[3] = gamma.x;
    out[4] = gamma.y;
    out[5] = gamma.z;
    for (k, b) in rb.iter().enumerate() {
        out[6 + k] = gamma.dot(b);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use facecore::Pose;
    use facecore::nalgebra::{Point3, Vector3};

    fn cam() -> Camera {
        Camera::look_at(
            "c",
            640,
            480,
            Point3::new(0.3, 0.1, 1.0),
            Point3::origin(),
            Vector3::y(),
            0.9,
        )
        .expect("valid camera")
    }

    /// Eq. (12) and the per-pixel row against central differences of the projected point
    /// under pose increments, for a pinhole and for a camera with lens distortion (eq. 9 with
    /// the lens).
    #[test]
    fn eq12_matches_finite_differences_of_the_pose_update() {
        let lens = facecore::Distortion {
            k1: -0.12,
            k2: 0.03,
            p1: 0.001,
            p2: -0.0015,
            k3: 0.0,
        };
        eq12_matches_finite_differences(&cam());
        eq12_matches_finite_differences(&cam().with_distortion(lens).expect("lens"));
    }

    fn eq12_matches_finite_differences(cam: &Camera) {
        let v = Point3::new(0.05, -0.03, 0.08);
        let b = Vector3::new(0.0, -0.02, 0.01);
        let centre = Point3::new(0.0, 0.0, 0.01);
        let pose = Pose::from_axis_angle(
            Vector3::new(0.1, -0.2, 0.05),
            Vector3::new(0.01, 0.02, -0.03),
            vec![0.3],
        );
        let project = |p: &Pose| {
            let x = v + b * p.blend[0];
            cam.project(&p.transform(&x)).expect("in front")
        };
        let x = pose.transform(&(v + b * 0.3)).coords;
        let pivot = pose.transform(&centre).coords;
        let mut a = [0.0; 14];
        motion_jacobian_into(cam, &x, &pivot, &[pose.rotation * b], &mut a);
        let h = 1e-6;
        for i in 0..7 {
            let mut th = [0.0; 7];
            th[i] = h;
            let mut p = pose.clone();
            p.apply_increment(
                &Vector3::new(th[0], th[1], th[2]),
                &Vector3::new(th[3], th[4], th[5]),
                &th[6..],
                &pivot.into(),
            );
            let mut m = pose.clone();
            m.apply_increment(
                &Vector3::new(-th[0], -th[1], -th[2]),
                &Vector3::new(-th[3], -th[4], -th[5]),
                &[-th[6]],
                &pivot.into(),
            );
            let d = (project(&p) - project(&m)) / (2.0 * h);
            assert_relative_eq!(a[i], d.x, epsilon = 1e-4, max_relative = 1e-5);
            assert_relative_eq!(a[7 + i], d.y, epsilon = 1e-4, max_relative = 1e-5);
        }
        // pixel_row is ∇Iᵀ A.
        let pc = cam.to_camera(&x.into());
        let (gx, gy) = (0.7, -0.4);
        let gamma = world_gradient(cam, &pc, gx, gy);
        let mut row = [0.0; 7];
        pixel_row(&gamma, &(x - pivot), &[pose.rotation * b], &mut row);
        for i in 0..7 {
            assert_relative_eq!(
                row[i],
                gx * a[i] + gy * a[7 + i],
                epsilon = 1e-9,
                max_relative = 1e-9
            );
        }
    }
}
