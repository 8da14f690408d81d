//! Visibility of every triangle in every camera at a frame's pose, and projected areas (eq. 17).
//!
//! The mesh is deformed by the pose's blendshape weights (eq. 3), posed (`X = R x + t`) and
//! rasterized into every camera with a z-buffer ([`facecore::raster::rasterize_views`], back
//! faces culled). A triangle counts as **visible** in camera `c` when
//!
//! 1. all three corners lie in front of the camera (`z > MIN_DEPTH`) and project inside the
//!    image with a margin of [`VisibilityConfig::border`] pixels (so every bilinear sample of the
//!    triangle reads real pixels);
//! 2. it faces the camera (it appears counter-clockwise on screen, the rasterizer's front side);
//! 3. at least [`VisibilityConfig::min_visible_fraction`] of its [`SAMPLE_BARYCENTRICS`] (the
//!    centroid, three inset corners and three inset edge midpoints) survive the depth test: the
//!    sample's nearest pixel either belongs to the triangle itself, or holds a depth no smaller
//!    than the sample's own depth minus [`VisibilityConfig::depth_tolerance`] · depth.
//!
//! Sample points instead of counting covered pixels keep triangles that are smaller than a pixel
//! (and so may cover no pixel centre at all) visible, while a triangle behind the nose is still
//! rejected because the z-buffer there holds the nose's smaller depth.
//!
//! The **projected area** `area(f, c)` of eq. (17) is the area in pixels of the triangle's
//! projection into `c`; it is reported for visible triangles and zero otherwise.

use facecore::nalgebra::Point3;
use facecore::raster::{NO_TRIANGLE, RasterBuffer, rasterize_views};
use facecore::{Pose, Rig, TriMesh};

use crate::error::{Result, TexError};

/// Barycentric coordinates of the points of a triangle tested against the z-buffer: the
/// centroid, three corners pulled towards the centroid and three edge midpoints pulled towards it.
pub const SAMPLE_BARYCENTRICS: [[f64; 3]; 7] = [
    [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
    [0.8, 0.1, 0.1],
    [0.1, 0.8, 0.1],
    [0.1, 0.1, 0.8],
    [0.45, 0.45, 0.1],
    [0.1, 0.45, 0.45],
    [0.45, 0.1, 0.45],
];

/// Settings of the visibility test (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct VisibilityConfig {
    /// Relative depth tolerance of the z-test: a sample at depth `z` survives when the z-buffer
    /// holds at least `z · (1 − depth_tolerance)`. Default `0.01` (1 cm at 1 m): well below
    /// the depth steps of facial occlusions (nose, chin), above the depth change over half a
    /// pixel on all but grazing surfaces.
    pub depth_tolerance: f64,
    /// Fraction of the sample points that must survive the z-test. Default `1.0`: a triangle
    /// partly hidden is not textured from that camera (its hidden part would show the occluder).
    pub min_visible_fraction: f64,
    /// Margin in pixels that every projected corner must keep from the image border. Default
    /// `1.0`.
    pub border: f64,
}

impl Default for VisibilityConfig {
    fn default() -> Self {
        VisibilityConfig {
            depth_tolerance: 0.01,
            min_visible_fraction: 1.0,
            border: 1.0,
        }
    }
}

impl VisibilityConfig {
    /// Checks the ranges of the fields.
    ///
    /// # Errors
    /// [`TexError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.depth_tolerance.is_finite() && (0.0..1.0).contains(&self.depth_tolerance)) {
            return Err(TexError::InvalidParameter {
                name: "VisibilityConfig::depth_tolerance",
                message: format!("is {}, must lie in [0, 1)", self.depth_tolerance),
            });
        }
        if !(self.min_visible_fraction > 0.0 && self.min_visible_fraction <= 1.0) {
            return Err(TexError::InvalidParameter {
                name: "VisibilityConfig::min_visible_fraction",
                message: format!("is {}, must lie in (0, 1]", self.min_visible_fraction),
            });
        }
        if !(self.border.is_finite() && self.border >= 0.0) {
            return Err(TexError::InvalidParameter {
                name: "VisibilityConfig::border",
                message: format!("is {}, must be finite and ≥ 0", self.border),
            });
        }
        Ok(())
    }
}

/// Visibility and projected area of every triangle in every camera at one pose.
///
/// Tables are triangle-major: entry `t · num_cameras + c`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Visibility {
    /// Number of triangles.
    pub num_triangles: usize,
    /// Number of cameras.
    pub num_cameras: usize,
    /// Whether triangle `t` is visible in camera `c`.
    pub visible: Vec<bool>,
    /// Projected area in pixels of triangle `t` in camera `c` (0 where not visible).
    pub area: Vec<f64>,
}

impl Visibility {
    /// Whether triangle `t` is visible in camera `c`.
    ///
    /// # Panics
    /// When `t` or `c` is out of range.
    #[inline]
    #[must_use]
    pub fn is_visible(&self, t: usize, c: usize) -> bool {
        self.visible[t * self.num_cameras + c]
    }

    /// Projected area of triangle `t` in camera `c` (0 where not visible).
    ///
    /// # Panics
    /// When `t` or `c` is out of range.
    #[inline]
    #[must_use]
    pub fn area(&self, t: usize, c: usize) -> f64 {
        self.area[t * self.num_cameras + c]
    }

    /// Whether some camera sees triangle `t`.
    #[must_use]
    pub fn seen(&self, t: usize) -> bool {
        self.visible[t * self.num_cameras..(t + 1) * self.num_cameras]
            .iter()
            .any(|&v| v)
    }

    /// Number of triangles seen by at least one camera.
    #[must_use]
    pub fn num_seen(&self) -> usize {
        (0..self.num_triangles).filter(|&t| self.seen(t)).count()
    }
}

/// Reusable buffers of [`compute_visibility_into`]: posed vertices and one z-buffer per camera.
#[derive(Debug, Clone, Default)]
pub struct VisibilityBuffers {
    /// Deformed model-space vertices (eq. 3).
    deformed: Vec<Point3<f64>>,
    /// World-space vertices at the pose.
    pub world: Vec<Point3<f64>>,
    /// One z-buffer per camera.
    pub rasters: Vec<RasterBuffer>,
}

impl VisibilityBuffers {
    /// Empty buffers (they grow on first use).
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }
}

/// World positions of the mesh's vertices at `pose` (deformed by its weights, eq. 3) into
/// `world`, using `deformed` as scratch.
pub fn posed_vertices_into(
    mesh: &TriMesh,
    pose: &Pose,
    deformed: &mut Vec<Point3<f64>>,
    world: &mut Vec<Point3<f64>>,
) {
    mesh.deformed_into(&pose.blend, deformed);
    world.clear();
    world.extend(deformed.iter().map(|p| pose.transform(p)));
}

/// Computes the visibility of every triangle of `mesh` in every camera of `rig` at `pose` into
/// `out` (see the [module docs](self) for the test), reusing `buffers`.
///
/// # Errors
/// [`TexError::InvalidParameter`] for a bad config; [`TexError::Core`] for a pose whose
/// weights do not match the mesh's blendshapes or hold non-finite numbers.
pub fn compute_visibility_into(
    mesh: &TriMesh,
    rig: &Rig,
    pose: &Pose,
    cfg: &VisibilityConfig,
    buffers: &mut VisibilityBuffers,
    out: &mut Visibility,
) -> Result<()> {
    cfg.validate()?;
    pose.validate(mesh.blendshapes.len())?;
    let nc = rig.len();
    let nt = mesh.num_triangles();
    posed_vertices_into(mesh, pose, &mut buffers.deformed, &mut buffers.world);
    buffers.rasters.resize_with(nc, || RasterBuffer::new(1, 1));
    rasterize_views(
        &rig.cameras,
        &buffers.world,
        &mesh.triangles,
        &mut buffers.rasters,
    );
    out.num_triangles = nt;
    out.num_cameras = nc;
    out.visible.clear();
    out.visible.resize(nt * nc, false);
    out.area.clear();
    out.area.resize(nt * nc, 0.0);
    let world = &buffers.world;
    let needed =
        (cfg.min_visible_fraction * SAMPLE_BARYCENTRICS.len() as f64 - 1e-9).ceil() as usize;
    for (c, (cam, buf)) in rig.cameras.iter().zip(&buffers.rasters).enumerate() {
        let (w, h) = (cam.width as f64, cam.height as f64);
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let mut cs = [facecore::nalgebra::Vector3::zeros(); 3];
            let mut px = [(0.0f64, 0.0f64); 3];
            let mut ok = true;
            for k in 0..3 {
                let q = cam.to_camera(&world[tri[k] as usize]);
                if q.z <= facecore::camera::MIN_DEPTH {
                    ok = false;
                    break;
                }
                let u = cam.project_camera(&q);
                if !(u.x >= cfg.border
                    && u.y >= cfg.border
                    && u.x <= w - 1.0 - cfg.border
                    && u.y <= h - 1.0 - cfg.border)
                {
                    ok = false;
                    break;
                }
                cs[k] = q;
                px[k] = (u.x, u.y);
            }
            if !ok {
                continue;
            }
            // Twice the signed area with y down: front faces are negative (see facecore::raster).
            let area2 = (px[1].0 - px[0].0) * (px[2].1 - px[0].1)
                - (px[1].1 - px[0].1) * (px[2].0 - px[0].0);
            if area2.is_nan() || area2 >= 0.0 {
                continue;
            }
            let mut passed = 0usize;
            for b in &SAMPLE_BARYCENTRICS {
                let q = cs[0] * b[0] + cs[1] * b[1] + cs[2] * b[2];
                let u = cam.project_camera(&q);
                let (col, row) = (u.x.round(), u.y.round());
                if col < 0.0 || row < 0.0 || col >= w || row >= h {
                    continue;
                }
                let i = buf.index(row as usize, col as usize);
                let hit = buf.tri[i];
                if hit == t as u32
                    || hit == NO_TRIANGLE
                    || f64::from(buf.depth[i]) >= q.z * (1.0 - cfg.depth_tolerance)
                {
                    passed += 1;
                }
            }
            if passed >= needed {
                out.visible[t * nc + c] = true;
                out.area[t * nc + c] = -0.5 * area2;
            }
        }
    }
    Ok(())
}

/// Allocating twin of [`compute_visibility_into`].
///
/// # Errors
/// As [`compute_visibility_into`].
pub fn compute_visibility(
    mesh: &TriMesh,
    rig: &Rig,
    pose: &Pose,
    cfg: &VisibilityConfig,
) -> Result<Visibility> {
    let mut out = Visibility::default();
    compute_visibility_into(
        mesh,
        rig,
        pose,
        cfg,
        &mut VisibilityBuffers::new(),
        &mut out,
    )?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use facecore::Camera;
    use facecore::nalgebra::{Point2, Point3, Vector3};

    /// Two parallel quads (two triangles each) facing +z: a small one at z = 0.5 in front of a
    /// large one at z = 0, both counter-clockwise seen from +z.
    fn two_layers() -> TriMesh {
        let p = vec![
            Point3::new(-1.0, -1.0, 0.0),
            Point3::new(1.0, -1.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(-1.0, 1.0, 0.0),
            Point3::new(-0.2, -0.2, 0.5),
            Point3::new(0.2, -0.2, 0.5),
            Point3::new(0.2, 0.2, 0.5),
            Point3::new(-0.2, 0.2, 0.5),
        ];
        let uv = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.0, 1.0),
        ];
        let tris = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]];
        let uvt = vec![[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3]];
        TriMesh::new(p, uv, tris, uvt).expect("valid mesh")
    }

    fn cam(name: &str, eye: Point3<f64>) -> Camera {
        Camera::look_at(name, 200, 200, eye, Point3::origin(), Vector3::y(), 1.2).expect("camera")
    }

    #[test]
    fn front_camera_sees_everything_in_front_back_camera_nothing() {
        let mesh = two_layers();
        let rig = Rig::new(vec![
            cam("front", Point3::new(0.0, 0.0, 4.0)),
            cam("back", Point3::new(0.0, 0.0, -4.0)),
        ])
        .expect("rig");
        let v = compute_visibility(
            &mesh,
            &rig,
            &Pose::identity(0),
            &VisibilityConfig::default(),
        )
        .expect("visibility");
        // The small quad is in front: visible. The big quad's first triangle has its sample
        // (0.45, 0.1, 0.45) at (0.1, −0.1), behind the small quad: partly hidden, rejected.
        assert!(v.is_visible(2, 0) && v.is_visible(3, 0));
        assert!(!v.is_visible(0, 0) && !v.is_visible(1, 0));
        for t in 0..4 {
            assert!(!v.is_visible(t, 1), "back faces are never visible");
            assert_relative_eq!(v.area(t, 1), 0.0);
        }
        // Projected area of the small quad's triangle: half of (0.4 · f / 3.5)².
        let f = rig.cameras[0].focal.x;
        let side = 0.4 * f / 3.5;
        assert_relative_eq!(v.area(2, 0), 0.5 * side * side, max_relative = 1e-9);
    }

    #[test]
    fn occluded_triangle_is_rejected() {
        // A big quad at z = 0 and a bigger occluder at z = 0.5 that hides it completely.
        let p = vec![
            Point3::new(-0.2, -0.2, 0.0),
            Point3::new(0.2, -0.2, 0.0),
            Point3::new(0.2, 0.2, 0.0),
            Point3::new(-1.0, -1.0, 0.5),
            Point3::new(1.0, -1.0, 0.5),
            Point3::new(1.0, 1.0, 0.5),
            Point3::new(-1.0, 1.0, 0.5),
        ];
        let uv = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
        ];
        let mesh = TriMesh::new(
            p,
            uv,
            vec![[0, 1, 2], [3, 4, 5], [3, 5, 6]],
            vec![[0, 1, 2], [0, 1, 2], [0, 1, 2]],
        )
        .expect("mesh");
        let rig = Rig::new(vec![cam("front", Point3::new(0.0, 0.0, 4.0))]).expect("rig");
        let v = compute_visibility(
            &mesh,
            &rig,
            &Pose::identity(0),
            &VisibilityConfig::default(),
        )
        .expect("visibility");
        assert!(!v.is_visible(0, 0), "hidden behind the occluder");
        assert!(v.is_visible(1, 0) && v.is_visible(2, 0));
        assert_eq!(v.num_seen(), 2);
    }

    #[test]
    fn head_behind_the_camera_is_invisible() {
        let mesh = two_layers();
        let rig = Rig::new(vec![cam("front", Point3::new(0.0, 0.0, 4.0))]).expect("rig");
        let behind = Pose::from_axis_angle(Vector3::zeros(), Vector3::new(0.0, 0.0, 10.0), vec![]);
        let v = compute_visibility(&mesh, &rig, &behind, &VisibilityConfig::default())
            .expect("visibility");
        assert_eq!(v.num_seen(), 0);
    }

    #[test]
    fn bad_config_is_a_typed_error() {
        let mesh = two_layers();
        let rig = Rig::new(vec![cam("front", Point3::new(0.0, 0.0, 4.0))]).expect("rig");
        let cfg = VisibilityConfig {
            min_visible_fraction: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            compute_visibility(&mesh, &rig, &Pose::identity(0), &cfg),
            Err(TexError::InvalidParameter { .. })
        ));
    }
}
