//! Calibrated pinhole cameras with the projection of paper eq. (1)–(2) and its Jacobian, eq. (9).
//!
//! # Conventions
//! A camera has a rotation `R_c` (its axes as columns, in world coordinates) and a centre
//! `t_c` in world coordinates. A world point `X` has camera coordinates
//! `[x y z]ᵀ = R_cᵀ (X − t_c)` and projects to
//!
//! ```text
//! u = c − diag(f) · [x/z, y/z]ᵀ                      (eq. 2)
//! ```
//!
//! with principal point `c` and scaled focal length `f` in pixels. Points in front of the camera
//! have `z > 0`; because of the minus sign the camera's `x` axis points to the image's left and
//! its `y` axis up. Pixel centres sit at integer coordinates, origin at the centre of the top-left
//! pixel (the OpenCV convention).
//!
//! The common OpenCV form `x_cv = R·X + t`, `pixel = K·x_cv / z` converts exactly:
//! `R_c = Rᵀ·diag(−1, −1, 1)`, `t_c = −Rᵀ t`, `f = (K₀₀, K₁₁)`, `c = (K₀₂, K₁₂)`
//! (see [`Camera::from_opencv`] and [`Camera::to_opencv`]).

use nalgebra::{Matrix2x3, Matrix3, Point2, Point3, Vector2, Vector3};

use crate::error::{CoreError, Result};

/// Smallest camera-space depth that counts as in front of the camera.
pub const MIN_DEPTH: f64 = 1e-6;

/// Index of a camera in a [`crate::Rig`].
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub struct CameraId(pub usize);

/// A calibrated pinhole camera (no lens distortion: undistort the frames first).
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Name, used for the frame folder `frames/<name>/`.
    pub name: String,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Principal point `c` in pixels (eq. 2).
    pub principal: Vector2<f64>,
    /// Scaled focal lengths `f` in pixels (eq. 2).
    pub focal: Vector2<f64>,
    /// Rotation `R_c`: camera axes as columns in world coordinates (eq. 1).
    pub rotation: Matrix3<f64>,
    /// Camera centre `t_c` in world coordinates (eq. 1).
    pub centre: Vector3<f64>,
}

/// The flip between OpenCV's camera frame and the paper's.
fn flip() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0))
}

impl Camera {
    /// Builds and validates a camera in the paper's form.
    ///
    /// # Errors
    /// [`CoreError::InvalidCamera`] for a zero size, a non-positive or non-finite focal length,
    /// a non-finite value, or a rotation that is not orthonormal with determinant +1.
    pub fn new(
        name: impl Into<String>,
        width: usize,
        height: usize,
        principal: Vector2<f64>,
        focal: Vector2<f64>,
        rotation: Matrix3<f64>,
        centre: Vector3<f64>,
    ) -> Result<Self> {
        let cam = Camera {
            name: name.into(),
            width,
            height,
            principal,
            focal,
            rotation,
            centre,
        };
        cam.validate()?;
        Ok(cam)
    }

    /// Checks the invariants listed at [`Camera::new`].
    ///
    /// # Errors
    /// As [`Camera::new`].
    pub fn validate(&self) -> Result<()> {
        let bad = |message: String| {
            Err(CoreError::InvalidCamera {
                camera: self.name.clone(),
                message,
            })
        };
        if self.width == 0 || self.height == 0 {
            return bad(format!(
                "image size {}×{} must be positive",
                self.width, self.height
            ));
        }
        if !(self.focal.x > 0.0 && self.focal.y > 0.0 && self.focal.iter().all(|v| v.is_finite())) {
            return bad(format!(
                "focal lengths ({}, {}) must be positive and finite",
                self.focal.x, self.focal.y
            ));
        }
        if !self
            .principal
            .iter()
            .chain(self.rotation.iter())
            .chain(self.centre.iter())
            .all(|v| v.is_finite())
        {
            return bad("a principal point, rotation or translation value is not finite".into());
        }
        let err = (self.rotation.transpose() * self.rotation - Matrix3::identity()).norm();
        if err > 1e-6 || self.rotation.determinant() < 0.0 {
            return bad(format!(
                "R is not a rotation (‖RᵀR − I‖ = {err:.2e}, det = {:.3})",
                self.rotation.determinant()
            ));
        }
        Ok(())
    }

    /// Converts from OpenCV's `K [R|t]`: `x_cv = R·X + t`, `pixel = K·x_cv / z`.
    ///
    /// # Errors
    /// [`CoreError::InvalidCamera`] when `K` has skew or a non-affine last row, or the result is
    /// invalid (see [`Camera::new`]).
    pub fn from_opencv(
        name: impl Into<String>,
        width: usize,
        height: usize,
        k: &Matrix3<f64>,
        r: &Matrix3<f64>,
        t: &Vector3<f64>,
    ) -> Result<Self> {
        let name = name.into();
        if k[(0, 1)].abs() > 1e-9
            || k[(1, 0)].abs() > 1e-9
            || k[(2, 0)].abs() > 1e-12
            || k[(2, 1)].abs() > 1e-12
        {
            return Err(CoreError::InvalidCamera {
                camera: name,
                message: "K must have zero skew and last row [0 0 1]".into(),
            });
        }
        if (k[(2, 2)] - 1.0).abs() > 1e-9 {
            return Err(CoreError::InvalidCamera {
                camera: name,
                message: format!("K[2][2] must be 1, found {}", k[(2, 2)]),
            });
        }
        Camera::new(
            name,
            width,
            height,
            Vector2::new(k[(0, 2)], k[(1, 2)]),
            Vector2::new(k[(0, 0)], k[(1, 1)]),
            r.transpose() * flip(),
            -(r.transpose() * t),
        )
    }

    /// Converts to OpenCV's `(K, R, t)` (the inverse of [`Camera::from_opencv`]).
    #[must_use]
    pub fn to_opencv(&self) -> (Matrix3<f64>, Matrix3<f64>, Vector3<f64>) {
        let k = Matrix3::new(
            self.focal.x,
            0.0,
            self.principal.x,
            0.0,
            self.focal.y,
            self.principal.y,
            0.0,
            0.0,
            1.0,
        );
        let r = flip() * self.rotation.transpose();
        let t = -(r * self.centre);
        (k, r, t)
    }

    /// A camera at `eye` looking at `target`, `up` roughly up in the image, horizontal field of
    /// view `fov_x` in radians, square pixels, principal point at the image centre.
    ///
    /// # Errors
    /// [`CoreError::InvalidCamera`] when `eye == target`, `up` is parallel to the view direction
    /// or the field of view is not in `(0, π)`.
    pub fn look_at(
        name: impl Into<String>,
        width: usize,
        height: usize,
        eye: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
        fov_x: f64,
    ) -> Result<Self> {
        let name = name.into();
        let fwd = (target - eye).try_normalize(1e-12);
        let Some(z) = fwd else {
            return Err(CoreError::InvalidCamera {
                camera: name,
                message: "eye and target coincide".into(),
            });
        };
        // Image right is −x (eq. 2's minus sign), image down is −y: x = up × z points left.
        let Some(x) = up.cross(&z).try_normalize(1e-12) else {
            return Err(CoreError::InvalidCamera {
                camera: name,
                message: "up is parallel to the viewing direction".into(),
            });
        };
        let y = z.cross(&x);
        if !(fov_x > 0.0 && fov_x < std::f64::consts::PI) {
            return Err(CoreError::InvalidCamera {
                camera: name,
                message: format!("field of view {fov_x} rad must lie in (0, π)"),
            });
        }
        let f = (width as f64 / 2.0) / (fov_x / 2.0).tan();
        let rotation = Matrix3::from_columns(&[x, y, z]);
        Camera::new(
            name,
            width,
            height,
            Vector2::new((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0),
            Vector2::new(f, f),
            rotation,
            eye.coords,
        )
    }

    /// Camera coordinates `R_cᵀ (X − t_c)` of a world point (eq. 1).
    #[inline]
    #[must_use]
    pub fn to_camera(&self, world: &Point3<f64>) -> Vector3<f64> {
        self.rotation.tr_mul(&(world.coords - self.centre))
    }

    /// Projection `Ψ_c` of camera coordinates (eq. 2), without a depth check.
    #[inline]
    #[must_use]
    pub fn project_camera(&self, p: &Vector3<f64>) -> Point2<f64> {
        Point2::new(
            self.principal.x - self.focal.x * p.x / p.z,
            self.principal.y - self.focal.y * p.y / p.z,
        )
    }

    /// Projects a world point (eq. 1–2); `None` when it is not in front of the camera.
    #[inline]
    #[must_use]
    pub fn project(&self, world: &Point3<f64>) -> Option<Point2<f64>> {
        let p = self.to_camera(world);
        (p.z > MIN_DEPTH).then(|| self.project_camera(&p))
    }

    /// Jacobian `J_Ψ` of the projection with respect to camera coordinates (eq. 9).
    #[inline]
    #[must_use]
    pub fn projection_jacobian(&self, p: &Vector3<f64>) -> Matrix2x3<f64> {
        let iz = 1.0 / p.z;
        let iz2 = iz * iz;
        Matrix2x3::new(
            -self.focal.x * iz,
            0.0,
            self.focal.x * p.x * iz2,
            0.0,
            -self.focal.y * iz,
            self.focal.y * p.y * iz2,
        )
    }

    /// Jacobian of the pixel position with respect to the world point, `J_Ψ R_cᵀ` (eq. 8).
    #[inline]
    #[must_use]
    pub fn world_jacobian(&self, world: &Point3<f64>) -> Matrix2x3<f64> {
        self.projection_jacobian(&self.to_camera(world)) * self.rotation.transpose()
    }

    /// Whether a pixel coordinate lies inside the image (pixel centres at integers).
    #[inline]
    #[must_use]
    pub fn contains(&self, u: &Point2<f64>) -> bool {
        u.x >= -0.5
            && u.y >= -0.5
            && u.x < self.width as f64 - 0.5
            && u.y < self.height as f64 - 0.5
    }

    /// The unit ray direction (world coordinates) through pixel `u`.
    #[must_use]
    pub fn ray(&self, u: &Point2<f64>) -> Vector3<f64> {
        let d = Vector3::new(
            (self.principal.x - u.x) / self.focal.x,
            (self.principal.y - u.y) / self.focal.y,
            1.0,
        );
        (self.rotation * d).normalize()
    }

    /// The same camera for images scaled by `s` (e.g. `0.5` for a pyramid level), keeping
    /// integer pixel centres: `c' = (c + ½)s − ½`, `f' = f s`, size rounded down (at least 1).
    #[must_use]
    pub fn scaled(&self, s: f64) -> Camera {
        Camera {
            name: self.name.clone(),
            width: ((self.width as f64 * s).floor() as usize).max(1),
            height: ((self.height as f64 * s).floor() as usize).max(1),
            principal: (self.principal.add_scalar(0.5)) * s - Vector2::repeat(0.5),
            focal: self.focal * s,
            rotation: self.rotation,
            centre: self.centre,
        }
    }

    /// The same camera with another image size (for `--width/--height` renders), keeping the
    /// field of view: intrinsics scaled by the width ratio, principal point at the centre.
    #[must_use]
    pub fn resized(&self, width: usize, height: usize) -> Camera {
        let s = width as f64 / self.width as f64;
        let mut cam = self.scaled(s);
        cam.width = width.max(1);
        cam.height = height.max(1);
        cam
    }
}
