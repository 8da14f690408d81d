//! Head poses: rotation, translation and blendshape weights (paper eq. 1, 3, 5).
//!
//! A [`Pose`] maps model (mesh-file) coordinates to world coordinates,
//! `X = R · (v + Σ_k λ_k b_k) + t`. The paper rotates "around the model's center point";
//! [`Pose::apply_increment`] does exactly that by pivoting the update about the world position of
//! the mesh centre, while the stored `(R, t)` stay in the file convention of `poses.json`.

use std::path::Path;

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::image::write_atomic;

/// A rigid head pose with blendshape weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// Rotation `R` (proper: orthonormal, determinant +1).
    pub rotation: Matrix3<f64>,
    /// Translation `t`.
    pub translation: Vector3<f64>,
    /// Blendshape weights `λ`, one per blendshape of the mesh.
    pub blend: Vec<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Pose::identity(0)
    }
}

/// The rotation `exp([ω]×)` of the axis-angle vector `ω` (Rodrigues' formula).
#[must_use]
pub fn rotation_exp(omega: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*omega).into_inner()
}

/// The axis-angle vector `ω` with `exp([ω]×) = R` (the inverse of [`rotation_exp`]).
#[must_use]
pub fn rotation_log(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix(r).scaled_axis()
}

/// Angle in radians of the rotation `R_aᵀ R_b` between two rotations.
#[must_use]
pub fn rotation_angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = ((a.transpose() * b).trace() - 1.0) / 2.0;
    c.clamp(-1.0, 1.0).acos()
}

/// The skew-symmetric matrix `[a]×` with `[a]× b = a × b`.
#[must_use]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

impl Pose {
    /// The identity pose with `k` zero blendshape weights.
    #[must_use]
    pub fn identity(k: usize) -> Self {
        Pose {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
            blend: vec![0.0; k],
        }
    }

    /// A pose from an axis-angle rotation, a translation and weights.
    #[must_use]
    pub fn from_axis_angle(
        omega: Vector3<f64>,
        translation: Vector3<f64>,
        blend: Vec<f64>,
    ) -> Self {
        Pose {
            rotation: rotation_exp(&omega),
            translation,
            blend,
        }
    }

    /// A pose rotating by `rotation` about the model point `centre`, then translating by
    /// `offset`: `X = R (x − m) + m + offset`.
    #[must_use]
    pub fn about_centre(
        rotation: Matrix3<f64>,
        centre: &Point3<f64>,
        offset: Vector3<f64>,
        blend: Vec<f64>,
    ) -> Self {
        Pose {
            rotation,
            translation: centre.coords - rotation * centre.coords + offset,
            blend,
        }
    }

    /// Checks that everything is finite, the rotation proper and the weight count `k`.
    ///
    /// # Errors
    /// [`CoreError::InvalidPose`] naming the problem.
    pub fn validate(&self, k: usize) -> Result<()> {
        let bad = |message: String| Err(CoreError::InvalidPose { message });
        if !self
            .rotation
            .iter()
            .chain(self.translation.iter())
            .chain(self.blend.iter())
            .all(|v| v.is_finite())
        {
            return bad("a rotation, translation or blend value is not finite".into());
        }
        let err = (self.rotation.transpose() * self.rotation - Matrix3::identity()).norm();
        if err > 1e-6 || self.rotation.determinant() < 0.0 {
            return bad(format!(
                "R is not a proper rotation (‖RᵀR − I‖ = {err:.2e})"
            ));
        }
        if self.blend.len() != k {
            return bad(format!(
                "{} blendshape weights for a mesh with {k} blendshapes",
                self.blend.len()
            ));
        }
        Ok(())
    }

    /// World position `R x + t` of a model point `x` (already deformed).
    #[inline]
    #[must_use]
    pub fn transform(&self, x: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * x.coords + self.translation)
    }

    /// The composition `self ∘ other`: first `other`, then `self` (weights of `self`).
    #[must_use]
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
            blend: self.blend.clone(),
        }
    }

    /// The inverse rigid motion (weights kept).
    #[must_use]
    pub fn inverse(&self) -> Pose {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt,
            translation: -(rt * self.translation),
            blend: self.blend.clone(),
        }
    }

    /// Applies a Gauss-Newton increment as a proper rigid motion about the world point `pivot`:
    /// `X' = exp([ω]×)(X − p) + p + Δt`, and `λ' = λ + Δλ` (the linearised eq. 5–7, with the
    /// rotation re-exponentiated instead of the first-order matrix of eq. 6).
    ///
    /// # Panics
    /// When `delta_blend` is shorter than the pose's weights (a broken contract).
    pub fn apply_increment(
        &mut self,
        omega: &Vector3<f64>,
        delta_t: &Vector3<f64>,
        delta_blend: &[f64],
        pivot: &Point3<f64>,
    ) {
        let dr = rotation_exp(omega);
        self.rotation = dr * self.rotation;
        // Re-orthonormalise against drift over many updates.
        self.rotation = Rotation3::from_matrix(&self.rotation).into_inner();
        self.translation = dr * (self.translation - pivot.coords) + pivot.coords + delta_t;
        for (b, d) in self.blend.iter_mut().zip(delta_blend) {
            *b += d;
        }
    }

    /// Rotation angle in radians between this pose's rotation and another's.
    #[must_use]
    pub fn angle_to(&self, other: &Pose) -> f64 {
        rotation_angle_between(&self.rotation, &other.rotation)
    }
}

/// One entry of `poses.json` / `groundtruth.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// Frame index in the source footage.
    pub frame: usize,
    /// Rotation, row-major 3×3.
    #[serde(rename = "R")]
    pub r: [[f64; 3]; 3],
    /// Translation.
    pub t: [f64; 3],
    /// Blendshape weights, in the mesh's blendshape order (in a dataset: `jaw` first, then
    /// `blendshapes/*.obj` by name, see [`crate::dataset`]).
    pub blend: Vec<f64>,
}

/// The `{"frames": [...]}` document of `poses.json` and `groundtruth.json`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseFile {
    /// One record per frame.
    pub frames: Vec<PoseRecord>,
}

impl PoseRecord {
    /// The record of a pose at a frame.
    #[must_use]
    pub fn from_pose(frame: usize, pose: &Pose) -> Self {
        let m = &pose.rotation;
        PoseRecord {
            frame,
            r: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            t: [pose.translation.x, pose.translation.y, pose.translation.z],
            blend: pose.blend.clone(),
        }
    }

    /// The pose of this record (not validated; see [`Pose::validate`]).
    #[must_use]
    pub fn to_pose(&self) -> Pose {
        let r = &self.r;
        Pose {
            rotation: Matrix3::new(
                r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
            ),
            translation: Vector3::new(self.t[0], self.t[1], self.t[2]),
            blend: self.blend.clone(),
        }
    }
}

impl PoseFile {
    /// Builds the document from `(frame, pose)` pairs.
    #[must_use]
    pub fn from_poses<'a>(poses: impl IntoIterator<Item = (usize, &'a Pose)>) -> Self {
        PoseFile {
            frames: poses
                .into_iter()
                .map(|(f, p)| PoseRecord::from_pose(f, p))
                .collect(),
        }
    }

    /// Reads and validates a pose file for a mesh with `k` blendshapes.
    ///
    /// # Errors
    /// [`CoreError::Io`], [`CoreError::Json`] or [`CoreError::InvalidPose`] (with the frame).
    pub fn load(path: impl AsRef<Path>, k: usize) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| CoreError::io(path, e))?;
        Self::from_json_str(&text, path, k)
    }

    /// Parses and validates pose-file text (`path` only names the source in errors); a leading
    /// UTF-8 byte-order mark is skipped.
    ///
    /// # Errors
    /// [`CoreError::Json`] or [`CoreError::InvalidPose`] (with the frame).
    pub fn from_json_str(text: &str, path: &Path, k: usize) -> Result<Self> {
        let text = crate::clip::strip_bom(text);
        let file: PoseFile = serde_json::from_str(text).map_err(|source| CoreError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        for rec in &file.frames {
            rec.to_pose()
                .validate(k)
                .map_err(|e| CoreError::InvalidPose {
                    message: format!("{}, frame {}: {e}", path.display(), rec.frame),
                })?;
        }
        Ok(file)
    }

    /// Writes the document as pretty JSON, atomically.
    ///
    /// # Errors
    /// [`CoreError::Io`] when the file cannot be written.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|source| CoreError::Json {
            path: path.as_ref().to_path_buf(),
            source,
        })?;
        write_atomic(path, text.as_bytes())
    }

    /// The pose recorded for `frame`, if any.
    #[must_use]
    pub fn pose_at(&self, frame: usize) -> Option<Pose> {
        self.frames
            .iter()
            .find(|r| r.frame == frame)
            .map(PoseRecord::to_pose)
    }
}
