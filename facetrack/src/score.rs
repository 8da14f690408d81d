//! Scoring a tracked pose against ground truth: vertex reprojection error in pixels.
//!
//! For every camera, the mesh vertices visible at the true pose (inside the image and not hidden
//! by the mesh itself, by the z-buffer of the true pose) are projected at the true and the
//! estimated pose; the error is the pixel distance between the two projections. This is the
//! figure of the quality targets and of `track_report.json`.

use facecore::camera::MIN_DEPTH;
use facecore::nalgebra::Point3;
use facecore::raster::{RasterBuffer, rasterize_view};
use facecore::{Pose, Rig, TriMesh};

/// Depth tolerance of the visibility test, as a fraction of the mesh's bounding-box diagonal.
const VISIBILITY_TOLERANCE: f64 = 0.01;

/// Vertex reprojection error between two poses.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReprojectionError {
    /// Mean over all (visible vertex, camera) pairs, pixels.
    pub mean_px: f64,
    /// Largest error of a visible vertex in any camera, pixels.
    pub max_px: f64,
    /// Number of (visible vertex, camera) pairs.
    pub count: usize,
}

/// The vertex reprojection error of `estimate` against `truth` over all cameras of `rig` (see the
/// module docs). Allocates its z-buffers; meant for evaluation, not for the tracking loop.
/// `count` is 0 (and the figures 0) when no vertex is visible.
#[must_use]
pub fn vertex_reprojection_error(
    mesh: &TriMesh,
    rig: &Rig,
    truth: &Pose,
    estimate: &Pose,
) -> ReprojectionError {
    let wt: Vec<Point3<f64>> = mesh
        .deformed(&truth.blend)
        .iter()
        .map(|x| truth.transform(x))
        .collect();
    let we: Vec<Point3<f64>> = mesh
        .deformed(&estimate.blend)
        .iter()
        .map(|x| estimate.transform(x))
        .collect();
    let (mut lo, mut hi) = (mesh.positions[0].coords, mesh.positions[0].coords);
    for p in &mesh.positions {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    let tol = VISIBILITY_TOLERANCE * (hi - lo).norm();
    let mut buf = RasterBuffer::new(1, 1);
    let mut scratch = Vec::new();
    let (mut sum, mut max, mut count) = (0.0, 0.0f64, 0usize);
    for cam in &rig.cameras {
        rasterize_view(cam, &wt, &mesh.triangles, &mut buf, &mut scratch);
        for (a, b) in wt.iter().zip(&we) {
            let pa = cam.to_camera(a);
            if pa.z <= MIN_DEPTH {
                continue;
            }
            let ua = cam.project_camera(&pa);
            if !cam.contains(&ua) {
                continue;
            }
            let (c, r) = (ua.x.round() as usize, ua.y.round() as usize);
            let d = f64::from(buf.depth[buf.index(r.min(buf.height - 1), c.min(buf.width - 1))]);
            if pa.z > d + tol {
                continue;
            }
            let pb = cam.to_camera(b);
            let e = if pb.z > MIN_DEPTH {
                (cam.project_camera(&pb) - ua).norm()
            } else {
                f64::INFINITY
            };
            sum += e;
            max = max.max(e);
            count += 1;
        }
    }
    ReprojectionError {
        mean_px: if count > 0 { sum / count as f64 } else { 0.0 },
        max_px: max,
        count,
    }
}
