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
//!
//! # Lens distortion
//! A camera may carry OpenCV's Brown–Conrady distortion `k1 k2 p1 p2 k3` ([`Distortion`]),
//! applied to **OpenCV's** normalised coordinates `n = x_cv / z = (−x/z, −y/z)` (the paper's
//! camera frame is OpenCV's with `x` and `y` flipped), so coefficients from
//! `cv2.calibrateCamera` work unchanged:
//!
//! ```text
//! r² = n_x² + n_y²,   ρ = 1 + k1 r² + k2 r⁴ + k3 r⁶
//! d_x = n_x ρ + 2 p1 n_x n_y + p2 (r² + 2 n_x²)
//! d_y = n_y ρ + p1 (r² + 2 n_y²) + 2 p2 n_x n_y
//! u   = c + diag(f) · d                                (eq. 2 with a lens)
//! ```
//!
//! With zero coefficients `d = n` and `u = c − diag(f) [x/z, y/z]`, eq. 2 exactly. Frames are
//! used as captured: [`Camera::project_camera`], [`Camera::project`] and
//! [`Camera::projection_jacobian`] (eq. 9) include the lens, so every stage that projects into
//! a camera image (rasterising a camera view, visibility, mosaic sampling, tracking) sees the
//! distorted image. The rasterizer projects a triangle's corners through the lens and joins
//! them by straight edges; on a face mesh's triangles (a few pixels wide) the lens bends an
//! edge by far less than a hundredth of a pixel. [`Camera::ray`] and
//! [`Camera::undistort_pixel`] invert the lens ([`Distortion::undistort`]).

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Point2, Point3, Vector2, Vector3};

use crate::error::{CoreError, Result};

/// Smallest camera-space depth that counts as in front of the camera.
pub const MIN_DEPTH: f64 = 1e-6;

/// Index of a camera in a [`crate::Rig`].
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub struct CameraId(pub usize);

/// OpenCV's lens distortion (Brown–Conrady: radial `k1 k2 k3`, tangential `p1 p2`) on OpenCV's
/// normalised camera coordinates; see the [module docs](self) for the formula and the sign
/// convention. `Default` is no distortion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    /// Radial coefficient of `r²`.
    pub k1: f64,
    /// Radial coefficient of `r⁴`.
    pub k2: f64,
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
    /// Radial coefficient of `r⁶`.
    pub k3: f64,
}

/// Newton iterations [`Distortion::try_undistort`] allows before it gives up.
pub const UNDISTORT_MAX_ITERATIONS: usize = 30;

/// Residual (in normalised coordinates) at which [`Distortion::try_undistort`] stops: about
/// 1e-9 px for focal lengths up to 10⁵ px.
pub const UNDISTORT_TOLERANCE: f64 = 1e-14;

/// Samples per image edge (and along each radius) of the fold-over test of
/// [`Camera::validate`].
const FOLD_SAMPLES: usize = 64;

impl Distortion {
    /// No distortion (a pinhole).
    pub const NONE: Distortion = Distortion {
        k1: 0.0,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };

    /// The numbers of coefficients [`Distortion::from_opencv`] accepts: `k1 k2 p1 p2` and
    /// `k1 k2 p1 p2 k3` (OpenCV's default model; its rational and thin-prism models with 8, 12
    /// or 14 values are not supported).
    pub const ACCEPTED_LENGTHS: [usize; 2] = [4, 5];

    /// The model from OpenCV's coefficient vector `[k1, k2, p1, p2]` or
    /// `[k1, k2, p1, p2, k3]`; `None` for any other length (see
    /// [`Distortion::ACCEPTED_LENGTHS`]). Values are not checked here: [`Camera::validate`] does.
    #[must_use]
    pub fn from_opencv(coefficients: &[f64]) -> Option<Distortion> {
        match *coefficients {
            [k1, k2, p1, p2] => Some(Distortion {
                k1,
                k2,
                p1,
                p2,
                k3: 0.0,
            }),
            [k1, k2, p1, p2, k3] => Some(Distortion { k1, k2, p1, p2, k3 }),
            _ => None,
        }
    }

    /// OpenCV's coefficient vector `[k1, k2, p1, p2, k3]`.
    #[must_use]
    pub fn to_opencv(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Whether every coefficient is zero (the camera is a pinhole).
    #[inline]
    #[must_use]
    pub fn is_zero(&self) -> bool {
        self.to_opencv().iter().all(|v| *v == 0.0)
    }

    /// The radial factor `ρ(r²) = 1 + k1 r² + k2 r⁴ + k3 r⁶`.
    #[inline]
    #[must_use]
    pub fn radial(&self, r2: f64) -> f64 {
        1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
    }

    /// Distorts OpenCV-normalised coordinates `n = x_cv / z` (the formula of the
    /// [module docs](self)).
    #[inline]
    #[must_use]
    pub fn distort(&self, n: &Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let rho = self.radial(r2);
        Vector2::new(
            x * rho + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * rho + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The 2×2 Jacobian `∂d/∂n` of [`Distortion::distort`] at `n`.
    #[inline]
    #[must_use]
    pub fn jacobian(&self, n: &Vector2<f64>) -> Matrix2<f64> {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let rho = self.radial(r2);
        // dρ/d(r²)
        let drho = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2);
        let off = 2.0 * x * y * drho + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
        Matrix2::new(
            rho + 2.0 * x * x * drho + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
            off,
            off,
            rho + 2.0 * y * y * drho + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
        )
    }

    /// Inverts [`Distortion::distort`]: the normalised point `n` with `distort(n) = d`, by
    /// Newton's method from `n₀ = d`; `None` when it has not converged to
    /// [`UNDISTORT_TOLERANCE`] within [`UNDISTORT_MAX_ITERATIONS`] (`d` lies outside the region
    /// where the model is invertible) or meets a singular Jacobian.
    ///
    /// # Convergence
    /// Inside the image of a camera that passed [`Camera::validate`] the map is one-to-one with
    /// a positive Jacobian determinant, and Newton's method converges quadratically once close;
    /// for calibrated lenses (`|k1| r² ≲ 0.3` at the corner) it takes 3–6 iterations from `d`.
    /// OpenCV's `undistortPoints` uses a fixed-point iteration instead, which converges only
    /// linearly and may stall on strong barrel distortion.
    #[must_use]
    pub fn try_undistort(&self, d: &Vector2<f64>) -> Option<Vector2<f64>> {
        let (n, converged) = self.newton_undistort(d);
        converged.then_some(n)
    }

    /// [`Distortion::try_undistort`], or Newton's last finite iterate when it does not converge
    /// (only outside the image of a validated camera).
    #[must_use]
    pub fn undistort(&self, d: &Vector2<f64>) -> Vector2<f64> {
        self.newton_undistort(d).0
    }

    /// Newton's method for `distort(n) = d` from `n₀ = d`: the last finite iterate and whether
    /// it met [`UNDISTORT_TOLERANCE`].
    fn newton_undistort(&self, d: &Vector2<f64>) -> (Vector2<f64>, bool) {
        if self.is_zero() {
            return (*d, true);
        }
        let tolerance = UNDISTORT_TOLERANCE * (1.0 + d.norm());
        let mut n = *d;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let r = self.distort(&n) - d;
            if r.norm() <= tolerance {
                return (n, true);
            }
            let Some(inv) = self.jacobian(&n).try_inverse() else {
                return (n, false);
            };
            let next = n - inv * r;
            if !next.iter().all(|v| v.is_finite()) {
                return (n, false);
            }
            n = next;
        }
        let converged = (self.distort(&n) - d).norm() <= tolerance;
        (n, converged)
    }

    /// Why this model cannot describe a lens whose image reaches the normalised radius
    /// `corner_radius` (the farthest image corner, distorted coordinates), or `None` when it
    /// can: the radial factor must stay positive and the distorted radius `r ρ(r²)` increase
    /// until it passes `corner_radius` (no fold-over inside the image).
    fn radial_fold(&self, corner_radius: f64) -> Option<String> {
        // Walk the undistorted radius out to where the distorted one passes the corner (up to
        // eight times further: strong barrel distortion compresses the image a lot).
        let step = corner_radius / FOLD_SAMPLES as f64;
        let mut prev = 0.0;
        for i in 1..=8 * FOLD_SAMPLES {
            let r = step * i as f64;
            let rho = self.radial(r * r);
            let rd = r * rho;
            if rho <= 0.0 || rd <= prev {
                return Some(format!(
                    "the radial factor 1 + k1 r² + k2 r⁴ + k3 r⁶ {} at normalised radius {r:.3},                      inside the image (its corner is at {corner_radius:.3}): the model folds the                      image over; check the coefficients' order (k1 k2 p1 p2 k3) and signs",
                    if rho <= 0.0 {
                        "is not positive"
                    } else {
                        "stops growing r"
                    }
                ));
            }
            if rd >= corner_radius {
                return None;
            }
            prev = rd;
        }
        Some(format!(
            "the distorted radius never reaches the image corner (normalised radius              {corner_radius:.3}): the coefficients compress the image implausibly"
        ))
    }
}

/// A calibrated camera: a pinhole (eq. 2) with an optional lens [`Distortion`].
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
    /// Lens distortion (zero for a pinhole); frames are as captured, distorted.
    pub distortion: Distortion,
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
            distortion: Distortion::NONE,
        };
        cam.validate()?;
        Ok(cam)
    }

    /// The same camera with lens distortion `distortion`, validated.
    ///
    /// # Errors
    /// As [`Camera::validate`] (a non-finite coefficient, a model that folds the image over).
    pub fn with_distortion(mut self, distortion: Distortion) -> Result<Self> {
        self.distortion = distortion;
        self.validate()?;
        Ok(self)
    }

    /// Checks the invariants listed at [`Camera::new`] and that the lens distortion is
    /// usable: finite coefficients, and a model that does not fold the image over — the radial
    /// factor stays positive and the distorted radius grows out to the farthest image corner,
    /// and every image border pixel (sampled) undistorts with a positive Jacobian determinant.
    ///
    /// # Errors
    /// As [`Camera::new`]; [`CoreError::InvalidCamera`] whose message names `distortion` for a
    /// bad lens model.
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
        self.validate_distortion()
    }

    /// The distortion part of [`Camera::validate`].
    fn validate_distortion(&self) -> Result<()> {
        let d = &self.distortion;
        if d.is_zero() {
            return Ok(());
        }
        let bad = |message: String| {
            Err(CoreError::InvalidCamera {
                camera: self.name.clone(),
                message: format!("distortion {:?}: {message}", d.to_opencv()),
            })
        };
        if !d.to_opencv().iter().all(|v| v.is_finite()) {
            return bad("every coefficient must be a finite number".into());
        }
        let (w, h) = (self.width as f64, self.height as f64);
        let border = |i: usize| -> Point2<f64> {
            // Walks the image border (pixel edges at −½ and size − ½) in 4·FOLD_SAMPLES steps.
            let s = (i % FOLD_SAMPLES) as f64 / FOLD_SAMPLES as f64;
            match i / FOLD_SAMPLES {
                0 => Point2::new(-0.5 + s * w, -0.5),
                1 => Point2::new(w - 0.5, -0.5 + s * h),
                2 => Point2::new(w - 0.5 - s * w, h - 0.5),
                _ => Point2::new(-0.5, h - 0.5 - s * h),
            }
        };
        let corner_radius = (0..4 * FOLD_SAMPLES)
            .map(|i| self.pixel_to_distorted(&border(i)).norm())
            .fold(0.0, f64::max);
        if let Some(message) = d.radial_fold(corner_radius) {
            return bad(message);
        }
        for i in 0..4 * FOLD_SAMPLES {
            let u = border(i);
            let Some(n) = d.try_undistort(&self.pixel_to_distorted(&u)) else {
                return bad(format!(
                    "pixel ({:.1}, {:.1}) cannot be undistorted: the model folds the image over                      there; check the coefficients' order (k1 k2 p1 p2 k3) and signs",
                    u.x, u.y
                ));
            };
            // The Jacobian along the ray from the centre to that pixel must not flip.
            for k in 1..=FOLD_SAMPLES {
                let m = n * (k as f64 / FOLD_SAMPLES as f64);
                if d.jacobian(&m).determinant() <= 0.0 {
                    return bad(format!(
                        "the lens map folds over between the principal point and pixel                          ({:.1}, {:.1}); check the tangential coefficients p1, p2",
                        u.x, u.y
                    ));
                }
            }
        }
        Ok(())
    }

    /// Distorted OpenCV-normalised coordinates `(u − c) / f` of a pixel.
    #[inline]
    fn pixel_to_distorted(&self, u: &Point2<f64>) -> Vector2<f64> {
        Vector2::new(
            (u.x - self.principal.x) / self.focal.x,
            (u.y - self.principal.y) / self.focal.y,
        )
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

    /// Projection `Ψ_c` of camera coordinates (eq. 2) through the lens, without a depth check:
    /// the pixel where the point appears in the captured (distorted) image.
    #[inline]
    #[must_use]
    pub fn project_camera(&self, p: &Vector3<f64>) -> Point2<f64> {
        if self.distortion.is_zero() {
            return self.project_camera_pinhole(p);
        }
        let d = self
            .distortion
            .distort(&Vector2::new(-p.x / p.z, -p.y / p.z));
        Point2::new(
            self.principal.x + self.focal.x * d.x,
            self.principal.y + self.focal.y * d.y,
        )
    }

    /// The ideal pinhole projection of eq. (2), ignoring the lens: where the point would appear
    /// in the undistorted image.
    #[inline]
    #[must_use]
    pub fn project_camera_pinhole(&self, p: &Vector3<f64>) -> Point2<f64> {
        Point2::new(
            self.principal.x - self.focal.x * p.x / p.z,
            self.principal.y - self.focal.y * p.y / p.z,
        )
    }

    /// The ideal (undistorted, pinhole) pixel of a captured pixel `u`: inverts the lens
    /// ([`Distortion::try_undistort`]); `None` where the inverse does not converge.
    #[must_use]
    pub fn undistort_pixel(&self, u: &Point2<f64>) -> Option<Point2<f64>> {
        let n = self.distortion.try_undistort(&self.pixel_to_distorted(u))?;
        Some(Point2::new(
            self.principal.x + self.focal.x * n.x,
            self.principal.y + self.focal.y * n.y,
        ))
    }

    /// Projects a world point (eq. 1–2); `None` when it is not in front of the camera.
    #[inline]
    #[must_use]
    pub fn project(&self, world: &Point3<f64>) -> Option<Point2<f64>> {
        let p = self.to_camera(world);
        (p.z > MIN_DEPTH).then(|| self.project_camera(&p))
    }

    /// Jacobian `J_Ψ` of the projection with respect to camera coordinates (eq. 9), lens
    /// included: `diag(f) · ∂d/∂n · ∂n/∂p` with `n = (−x/z, −y/z)`.
    #[inline]
    #[must_use]
    pub fn projection_jacobian(&self, p: &Vector3<f64>) -> Matrix2x3<f64> {
        let iz = 1.0 / p.z;
        let iz2 = iz * iz;
        if self.distortion.is_zero() {
            return Matrix2x3::new(
                -self.focal.x * iz,
                0.0,
                self.focal.x * p.x * iz2,
                0.0,
                -self.focal.y * iz,
                self.focal.y * p.y * iz2,
            );
        }
        let dn = Matrix2x3::new(-iz, 0.0, p.x * iz2, 0.0, -iz, p.y * iz2);
        let dd = self
            .distortion
            .jacobian(&Vector2::new(-p.x * iz, -p.y * iz));
        Matrix2::from_diagonal(&self.focal) * dd * dn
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

    /// The unit ray direction (world coordinates) through the captured pixel `u` (the lens
    /// inverted by [`Distortion::undistort`]).
    #[must_use]
    pub fn ray(&self, u: &Point2<f64>) -> Vector3<f64> {
        let n = self.distortion.undistort(&self.pixel_to_distorted(u));
        (self.rotation * Vector3::new(-n.x, -n.y, 1.0)).normalize()
    }

    /// The same camera for images scaled by `s` (e.g. `0.5` for a pyramid level), keeping
    /// integer pixel centres: `c' = (c + ½)s − ½`, `f' = f s`, size rounded down (at least 1).
    /// The distortion acts on normalised coordinates and is kept as it is.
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
            distortion: self.distortion,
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

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// A typical calibrated lens: mild barrel distortion with a little decentring.
    const LENS: Distortion = Distortion {
        k1: -0.12,
        k2: 0.03,
        p1: 0.001,
        p2: -0.0015,
        k3: -0.004,
    };

    /// `R = R_z(0.2) R_y(0.1)`, `K` with fx 500, fy 510, c (320, 240), `t = (0.05, −0.02, 2)`.
    fn opencv_camera() -> Camera {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, 0.0, 1.0);
        let r = Matrix3::new(
            0.975170327201816,
            -0.19866933079506122,
            0.09784339500725571,
            0.19767681165408388,
            0.9800665778412416,
            0.019833838076209875,
            -0.09983341664682815,
            0.0,
            0.9950041652780258,
        );
        Camera::from_opencv("cv", 640, 480, &k, &r, &Vector3::new(0.05, -0.02, 2.0))
            .expect("camera")
            .with_distortion(LENS)
            .expect("lens")
    }

    /// The pixels below were computed by hand (a few lines of Python) from OpenCV's documented
    /// `projectPoints` model: `x = R X + t`, `x' = x/z`, radial and tangential terms, `K`.
    #[test]
    fn projection_matches_a_hand_computed_opencv_projection() {
        let cam = opencv_camera();
        let cases = [
            ([0.3, -0.2, 0.1], [414.1575681328256, 202.1069610940854]),
            ([-0.4, 0.25, -0.2], [209.4281922527714, 279.1357258332473]),
            ([0.0, 0.0, 0.0], [332.4971814470903, 234.90129786958715]),
        ];
        for (x, want) in cases {
            let u = cam.project(&Point3::from(x)).expect("in front");
            assert_relative_eq!(u.x, want[0], epsilon = 1e-9);
            assert_relative_eq!(u.y, want[1], epsilon = 1e-9);
        }
        // Without the lens the same camera gives OpenCV's pinhole pixels.
        let pin = Camera {
            distortion: Distortion::NONE,
            ..cam.clone()
        };
        let u = pin.project(&Point3::new(0.3, -0.2, 0.1)).expect("front");
        assert_relative_eq!(u.x, 414.72330449748506, epsilon = 1e-9);
        assert_relative_eq!(u.y, 201.8706008137526, epsilon = 1e-9);
        let q = cam.to_camera(&Point3::new(0.3, -0.2, 0.1));
        assert_relative_eq!(cam.project_camera_pinhole(&q), u, epsilon = 1e-9);
    }

    #[test]
    fn opencv_coefficients_round_trip_and_lengths_are_checked() {
        assert_eq!(Distortion::from_opencv(&LENS.to_opencv()), Some(LENS));
        let four = Distortion::from_opencv(&[-0.1, 0.02, 0.001, 0.002]).expect("four");
        assert_relative_eq!(four.k3, 0.0);
        assert_relative_eq!(four.p2, 0.002);
        for n in [0, 1, 3, 6, 8, 12, 14] {
            assert_eq!(Distortion::from_opencv(&vec![0.0; n]), None, "length {n}");
        }
    }

    /// Eq. (9) with the lens against central differences of the projection, at points spread
    /// over the image (the lens terms grow towards the corners).
    #[test]
    fn projection_jacobian_with_a_lens_matches_finite_differences() {
        let cam = opencv_camera();
        let h = 1e-6;
        for x in [[0.3, -0.2, 0.1], [-0.4, 0.25, -0.2], [0.55, 0.4, 0.0]] {
            let p = cam.to_camera(&Point3::from(x));
            let j = cam.projection_jacobian(&p);
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = h;
                let fd = (cam.project_camera(&(p + d)) - cam.project_camera(&(p - d))) / (2.0 * h);
                assert_relative_eq!(j[(0, k)], fd.x, epsilon = 1e-5, max_relative = 1e-6);
                assert_relative_eq!(j[(1, k)], fd.y, epsilon = 1e-5, max_relative = 1e-6);
            }
            let w = Point3::from(x);
            let jw = cam.world_jacobian(&w);
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = h;
                let fd = (cam.project(&(w + d)).expect("front")
                    - cam.project(&(w - d)).expect("front"))
                    / (2.0 * h);
                assert_relative_eq!(jw[(0, k)], fd.x, epsilon = 1e-5, max_relative = 1e-6);
                assert_relative_eq!(jw[(1, k)], fd.y, epsilon = 1e-5, max_relative = 1e-6);
            }
        }
        // The lens Jacobian itself.
        let n = Vector2::new(0.31, -0.22);
        let jd = LENS.jacobian(&n);
        for k in 0..2 {
            let mut d = Vector2::zeros();
            d[k] = h;
            let fd = (LENS.distort(&(n + d)) - LENS.distort(&(n - d))) / (2.0 * h);
            assert_relative_eq!(jd[(0, k)], fd.x, epsilon = 1e-8);
            assert_relative_eq!(jd[(1, k)], fd.y, epsilon = 1e-8);
        }
    }

    /// Every pixel of a grid over the image (corners included) undistorts and distorts back to
    /// itself, and the ray through it projects back onto it.
    #[test]
    fn undistort_inverts_the_lens_over_the_whole_image() {
        let cam = opencv_camera();
        for r in 0..=12 {
            for c in 0..=16 {
                let u = Point2::new(
                    -0.5 + c as f64 * 640.0 / 16.0,
                    -0.5 + r as f64 * 480.0 / 12.0,
                );
                let ideal = cam.undistort_pixel(&u).expect("converges inside the image");
                let d = LENS.distort(&Vector2::new(
                    (ideal.x - cam.principal.x) / cam.focal.x,
                    (ideal.y - cam.principal.y) / cam.focal.y,
                ));
                let back = Point2::new(
                    cam.principal.x + cam.focal.x * d.x,
                    cam.principal.y + cam.focal.y * d.y,
                );
                assert_relative_eq!(back, u, epsilon = 1e-9);
                let x = Point3::from(cam.centre + cam.ray(&u) * 2.5);
                assert_relative_eq!(cam.project(&x).expect("front"), u, epsilon = 1e-8);
            }
        }
        // Barrel distortion pulls the corner inwards, so its ideal pixel lies further out.
        let corner = Point2::new(-0.5, -0.5);
        let ideal = cam.undistort_pixel(&corner).expect("corner");
        assert!(
            (ideal - Point2::new(320.0, 240.0)).norm()
                > (corner - Point2::new(320.0, 240.0)).norm()
        );
    }

    /// A pyramid level keeps the lens: the scaled camera sees the point at the scaled pixel.
    #[test]
    fn a_scaled_camera_keeps_the_lens() {
        let cam = opencv_camera();
        let half = cam.scaled(0.5);
        let x = Point3::new(0.5, 0.35, 0.0);
        let (u, v) = (
            cam.project(&x).expect("front"),
            half.project(&x).expect("front"),
        );
        assert_relative_eq!((u.x + 0.5) * 0.5 - 0.5, v.x, epsilon = 1e-9);
        assert_relative_eq!((u.y + 0.5) * 0.5 - 0.5, v.y, epsilon = 1e-9);
    }

    #[test]
    fn bad_lens_models_are_refused_naming_the_field() {
        let pin = Camera {
            distortion: Distortion::NONE,
            ..opencv_camera()
        };
        let bad = [
            Distortion {
                k1: f64::NAN,
                ..LENS
            },
            Distortion {
                k3: f64::INFINITY,
                ..LENS
            },
            // ρ = 1 − 2 r² turns negative at r ≈ 0.7, inside this image (corner r ≈ 0.8).
            Distortion {
                k1: -2.0,
                ..Distortion::NONE
            },
            // r ρ(r²) = r − 0.9 r³ stops growing at r ≈ 0.61.
            Distortion {
                k1: -0.9,
                ..Distortion::NONE
            },
            // Strong decentring folds the image over near a border.
            Distortion {
                p1: 0.6,
                ..Distortion::NONE
            },
        ];
        for d in bad {
            match pin.clone().with_distortion(d) {
                Err(CoreError::InvalidCamera { camera, message }) => {
                    assert_eq!(camera, "cv");
                    assert!(message.contains("distortion"), "{message}");
                }
                other => panic!("{d:?} accepted: {other:?}"),
            }
        }
        // The same barrel coefficient is fine on a narrow lens whose image stays inside the
        // monotone part.
        let narrow = Camera {
            focal: Vector2::new(2000.0, 2000.0),
            ..pin
        };
        assert!(
            narrow
                .with_distortion(Distortion {
                    k1: -0.9,
                    ..Distortion::NONE
                })
                .is_ok()
        );
    }
}
