//! Visibility of every triangle in every camera at a frame's pose, and projected areas (eq. 17).
//!
//! The mesh is deformed by the pose's blendshape weights (eq. 3), posed (`X = R x + t`) and
//! rasterized into every camera with a depth-only z-buffer (back faces culled) that reproduces
//! [`facecore::raster::RasterBuffer::rasterize`]'s triangle ids and depths bit for bit. A triangle counts as **visible** in camera `c` when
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
//!
//! **Lens distortion.** Frames are used as captured, so every projection here is the camera's
//! distorted one ([`facecore::Camera::project_camera`]): corners are projected through the lens
//! and rasterized with straight edges, and the sample points are looked up with the same
//! projection, so the z-buffer and its look-ups agree wherever the lens is. The border test and
//! the projected area are those of the captured image. A straight edge stands for a slightly
//! curved one; on face-mesh triangles a few pixels wide the difference is far below a pixel
//! and within the depth test's tolerance.

use facecore::camera::MIN_DEPTH;
use facecore::nalgebra::{Point3, Vector3};
use facecore::raster::{NO_TRIANGLE, ScreenVertex, walk_triangle};
use facecore::{Par, Pose, Rig, TriMesh};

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
    /// Whether the cameras may be processed on rayon's threads, one task per camera (default
    /// [`Par::Rayon`]; the result is the same either way).
    pub par: Par,
}

impl Default for VisibilityConfig {
    fn default() -> Self {
        VisibilityConfig {
            depth_tolerance: 0.01,
            min_visible_fraction: 1.0,
            border: 1.0,
            par: Par::Rayon,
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

/// Reusable buffers of [`compute_visibility_into`]: posed vertices and one depth buffer per
/// camera.
#[derive(Debug, Clone, Default)]
pub struct VisibilityBuffers {
    /// Deformed model-space vertices (eq. 3).
    deformed: Vec<Point3<f64>>,
    /// World-space vertices at the pose.
    pub world: Vec<Point3<f64>>,
    /// One depth buffer and per-triangle result per camera.
    views: Vec<DepthView>,
}

impl VisibilityBuffers {
    /// Empty buffers (they grow on first use).
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Only the posed vertices of [`compute_visibility_into`] (the same `world`, bit for bit),
    /// for a caller that already holds the frame's visibility.
    ///
    /// # Errors
    /// [`TexError::Core`] for a pose whose weights do not match the mesh's blendshapes or hold
    /// non-finite numbers.
    pub fn pose_into(&mut self, mesh: &TriMesh, pose: &Pose) -> Result<()> {
        pose.validate(mesh.blendshapes.len())?;
        posed_vertices_into(mesh, pose, &mut self.deformed, &mut self.world);
        Ok(())
    }
}

/// The z-buffer of one camera for the visibility test, with its per-view scratch and results.
///
/// It rasterizes exactly like [`facecore::raster::RasterBuffer::rasterize`] with back faces
/// culled (same coverage rule, same traversal order, the same `f64` arithmetic for the depth of
/// a pixel, nearest wins and the first drawn on ties), so its triangle ids and depths are the
/// shared rasterizer's bit for bit, but it keeps no barycentrics (the test needs none) and it
/// clears only the rectangle the previous frame drew into.
#[derive(Debug, Clone, Default)]
struct DepthView {
    width: usize,
    height: usize,
    /// Nearest triangle per pixel, or [`NO_TRIANGLE`].
    tri: Vec<u32>,
    /// Camera depth per pixel (`f32::INFINITY` where empty).
    depth: Vec<f32>,
    /// Rows `r0..r1` × columns `c0..c1` that may hold drawn pixels (empty when `r0 ≥ r1`).
    dirty: [usize; 4],
    /// Camera coordinates of every vertex.
    cam_pts: Vec<Vector3<f64>>,
    /// Pixel coordinates of every vertex in front of the camera (`(0, 0)` for the others).
    screen: Vec<(f64, f64)>,
    /// Per triangle: visible in this camera.
    visible: Vec<bool>,
    /// Per triangle: projected area (0 where not visible).
    area: Vec<f64>,
}

impl DepthView {
    /// Makes the buffer `width × height` and empty, clearing only what was drawn.
    fn reset(&mut self, width: usize, height: usize) {
        let n = width * height;
        if self.width != width || self.height != height || self.tri.len() != n {
            self.width = width;
            self.height = height;
            self.tri.clear();
            self.tri.resize(n, NO_TRIANGLE);
            self.depth.clear();
            self.depth.resize(n, f32::INFINITY);
        } else {
            let [r0, r1, c0, c1] = self.dirty;
            for r in r0..r1 {
                self.tri[r * width + c0..r * width + c1].fill(NO_TRIANGLE);
                self.depth[r * width + c0..r * width + c1].fill(f32::INFINITY);
            }
        }
        self.dirty = [usize::MAX, 0, usize::MAX, 0];
    }

    /// Rasterizes one triangle depth-only, culling back faces (facecore's pixel walk, so ids
    /// and depths equal [`facecore::raster::RasterBuffer`]'s), and grows the dirty box.
    #[inline]
    fn rasterize_triangle(&mut self, id: u32, a: ScreenVertex, b: ScreenVertex, c: ScreenVertex) {
        let (tri, depth) = (&mut self.tri, &mut self.depth);
        let walked = walk_triangle(self.width, self.height, a, b, c, true, |idx, s, _| {
            let z = (1.0 / s) as f32;
            if z < depth[idx] {
                depth[idx] = z;
                tri[idx] = id;
            }
        });
        if let Some([r0, r1, c0, c1]) = walked {
            let d = &mut self.dirty;
            *d = [d[0].min(r0), d[1].max(r1), d[2].min(c0), d[3].max(c1)];
        }
    }

    /// The whole test of one camera (see the [module docs](self)) into `visible` and `area`.
    fn run(
        &mut self,
        cam: &facecore::Camera,
        world: &[Point3<f64>],
        tris: &[[u32; 3]],
        cfg: &VisibilityConfig,
        needed: usize,
    ) {
        self.reset(cam.width, cam.height);
        self.cam_pts.clear();
        self.cam_pts.extend(world.iter().map(|p| cam.to_camera(p)));
        self.screen.clear();
        self.screen.extend(self.cam_pts.iter().map(|q| {
            if q.z > MIN_DEPTH {
                let u = cam.project_camera(q);
                (u.x, u.y)
            } else {
                (0.0, 0.0)
            }
        }));
        let corner = |v: u32, pts: &[Vector3<f64>], scr: &[(f64, f64)]| {
            let (x, y) = scr[v as usize];
            ScreenVertex {
                x,
                y,
                z: pts[v as usize].z,
            }
        };
        for (id, t) in tris.iter().enumerate() {
            let a = corner(t[0], &self.cam_pts, &self.screen);
            let b = corner(t[1], &self.cam_pts, &self.screen);
            let c = corner(t[2], &self.cam_pts, &self.screen);
            self.rasterize_triangle(id as u32, a, b, c);
        }
        self.visible.clear();
        self.visible.resize(tris.len(), false);
        self.area.clear();
        self.area.resize(tris.len(), 0.0);
        let (w, h) = (cam.width as f64, cam.height as f64);
        for (t, tri) in tris.iter().enumerate() {
            let mut cs = [Vector3::zeros(); 3];
            let mut px = [(0.0f64, 0.0f64); 3];
            let mut ok = true;
            for k in 0..3 {
                let q = self.cam_pts[tri[k] as usize];
                if q.z <= MIN_DEPTH {
                    ok = false;
                    break;
                }
                let u = self.screen[tri[k] as usize];
                if !(u.0 >= cfg.border
                    && u.1 >= cfg.border
                    && u.0 <= w - 1.0 - cfg.border
                    && u.1 <= h - 1.0 - cfg.border)
                {
                    ok = false;
                    break;
                }
                cs[k] = q;
                px[k] = u;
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
                let i = row as usize * self.width + col as usize;
                let hit = self.tri[i];
                if hit == t as u32
                    || hit == NO_TRIANGLE
                    || f64::from(self.depth[i]) >= q.z * (1.0 - cfg.depth_tolerance)
                {
                    passed += 1;
                }
            }
            if passed >= needed {
                self.visible[t] = true;
                self.area[t] = -0.5 * area2;
            }
        }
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
/// With [`VisibilityConfig::par`] and the `rayon` feature the cameras are processed in
/// parallel, one task per camera (each writes only its own buffers: the result does not depend
/// on the threads).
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
    buffers.pose_into(mesh, pose)?;
    let nc = rig.len();
    let nt = mesh.num_triangles();
    buffers.views.resize_with(nc, DepthView::default);
    let needed =
        (cfg.min_visible_fraction * SAMPLE_BARYCENTRICS.len() as f64 - 1e-9).ceil() as usize;
    let world = &buffers.world;
    let tris = &mesh.triangles;
    let one = |view: &mut DepthView, cam: &facecore::Camera| {
        view.run(cam, world, tris, cfg, needed);
    };
    #[cfg(feature = "rayon")]
    if cfg.par.is_rayon() {
        use rayon::prelude::*;
        buffers
            .views
            .par_iter_mut()
            .zip(rig.cameras.par_iter())
            .with_max_len(1)
            .for_each(|(v, cam)| one(v, cam));
    } else {
        buffers
            .views
            .iter_mut()
            .zip(&rig.cameras)
            .for_each(|(v, cam)| one(v, cam));
    }
    #[cfg(not(feature = "rayon"))]
    {
        buffers
            .views
            .iter_mut()
            .zip(&rig.cameras)
            .for_each(|(v, cam)| one(v, cam));
    }
    out.num_triangles = nt;
    out.num_cameras = nc;
    out.visible.clear();
    out.visible.resize(nt * nc, false);
    out.area.clear();
    out.area.resize(nt * nc, 0.0);
    for (c, view) in buffers.views.iter().enumerate() {
        for t in 0..nt {
            out.visible[t * nc + c] = view.visible[t];
            out.area[t * nc + c] = view.area[t];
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

    /// The test of the module docs on the shared rasterizer ([`facecore::raster`]): the
    /// reference the depth-only buffer must reproduce.
    fn reference_visibility(mesh: &TriMesh, rig: &Rig, pose: &Pose) -> Visibility {
        use facecore::raster::{RasterBuffer, rasterize_views};
        let cfg = VisibilityConfig::default();
        let (mut deformed, mut world) = (Vec::new(), Vec::new());
        posed_vertices_into(mesh, pose, &mut deformed, &mut world);
        let (nc, nt) = (rig.len(), mesh.num_triangles());
        let mut bufs: Vec<RasterBuffer> = (0..nc).map(|_| RasterBuffer::new(1, 1)).collect();
        rasterize_views(&rig.cameras, &world, &mesh.triangles, &mut bufs);
        let mut out = Visibility {
            num_triangles: nt,
            num_cameras: nc,
            visible: vec![false; nt * nc],
            area: vec![0.0; nt * nc],
        };
        for (c, (cam, buf)) in rig.cameras.iter().zip(&bufs).enumerate() {
            let (w, h) = (cam.width as f64, cam.height as f64);
            for (t, tri) in mesh.triangles.iter().enumerate() {
                let cs = tri.map(|v| cam.to_camera(&world[v as usize]));
                if cs.iter().any(|q| q.z <= MIN_DEPTH) {
                    continue;
                }
                let px = cs.map(|q| cam.project_camera(&q));
                if px.iter().any(|u| {
                    !(u.x >= cfg.border
                        && u.y >= cfg.border
                        && u.x <= w - 1.0 - cfg.border
                        && u.y <= h - 1.0 - cfg.border)
                }) {
                    continue;
                }
                let area2 = (px[1].x - px[0].x) * (px[2].y - px[0].y)
                    - (px[1].y - px[0].y) * (px[2].x - px[0].x);
                if area2.is_nan() || area2 >= 0.0 {
                    continue;
                }
                let all = SAMPLE_BARYCENTRICS.iter().all(|b| {
                    let q = cs[0] * b[0] + cs[1] * b[1] + cs[2] * b[2];
                    let u = cam.project_camera(&q);
                    let (col, row) = (u.x.round(), u.y.round());
                    if col < 0.0 || row < 0.0 || col >= w || row >= h {
                        return false;
                    }
                    let i = buf.index(row as usize, col as usize);
                    buf.tri[i] == t as u32
                        || buf.tri[i] == NO_TRIANGLE
                        || f64::from(buf.depth[i]) >= q.z * (1.0 - cfg.depth_tolerance)
                });
                if all {
                    out.visible[t * nc + c] = true;
                    out.area[t * nc + c] = -0.5 * area2;
                }
            }
        }
        out
    }

    #[test]
    fn depth_buffer_matches_the_shared_rasterizer_serial_and_parallel() {
        use facecore::synthetic::{SyntheticActor, SyntheticConfig};
        let actor = SyntheticActor::new(SyntheticConfig::small()).expect("actor");
        let cfg = VisibilityConfig::default();
        // One set of buffers reused over the frames (dirty-rectangle clearing), one per mode.
        let (mut par_bufs, mut ser_bufs) = (VisibilityBuffers::new(), VisibilityBuffers::new());
        let (mut par, mut ser) = (Visibility::default(), Visibility::default());
        for f in [0, 3, 7, 12, 25] {
            let pose = actor.pose(f);
            let want = reference_visibility(&actor.mesh, &actor.rig, &pose);
            assert!(want.num_seen() > actor.mesh.num_triangles() / 3);
            compute_visibility_into(
                &actor.mesh,
                &actor.rig,
                &pose,
                &VisibilityConfig {
                    par: Par::Rayon,
                    ..cfg.clone()
                },
                &mut par_bufs,
                &mut par,
            )
            .expect("parallel");
            compute_visibility_into(
                &actor.mesh,
                &actor.rig,
                &pose,
                &VisibilityConfig {
                    par: Par::Seq,
                    ..cfg.clone()
                },
                &mut ser_bufs,
                &mut ser,
            )
            .expect("serial");
            assert_eq!(par.visible, want.visible, "frame {f}: visibility");
            assert_eq!(ser.visible, want.visible, "frame {f}: serial visibility");
            // Same arithmetic: the areas are equal bit for bit.
            assert!(
                par.area
                    .iter()
                    .zip(&want.area)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
            assert!(
                ser.area
                    .iter()
                    .zip(&want.area)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
        }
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
