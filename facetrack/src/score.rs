//! Scoring tracked poses against ground truth: vertex reprojection error in pixels and
//! blendshape weight error.
//!
//! For every camera, the mesh vertices visible at the true pose (inside the image and not hidden
//! by the mesh itself, by the z-buffer of the true pose) are projected at the true and the
//! estimated pose; the error is the pixel distance between the two projections
//! ([`vertex_reprojection_error`] for one frame). [`TrackingScore`] gathers it over the frames of
//! a capture with the weight errors and the drift windows. Pixels make the figure independent of
//! the capture's world unit.

use std::borrow::Borrow;

use facecore::camera::MIN_DEPTH;
use facecore::nalgebra::Point3;
use facecore::pose::PoseFile;
use facecore::raster::{RasterBuffer, rasterize_view};
use facecore::{Pose, Rig, TriMesh};

use crate::capture::CaptureReport;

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

/// Tracking error of a run of poses against ground truth (see the module docs).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrackingScore {
    /// Mean vertex reprojection error over every (visible vertex, camera) pair of every scored
    /// frame, pixels.
    pub mean_px: f64,
    /// Largest vertex reprojection error of any visible vertex in any camera and frame, pixels.
    pub max_px: f64,
    /// Largest per-frame mean, pixels (the worst frame).
    pub worst_frame_px: f64,
    /// Per scored frame: `(frame, mean vertex reprojection error in pixels)`, in the order given.
    pub per_frame_px: Vec<(usize, f64)>,
    /// Per blendshape `k`: mean `|λ_k − λ*_k|` over the scored frames.
    pub weight_mean_abs_err: Vec<f64>,
    /// Per blendshape `k`: largest `|λ_k − λ*_k|`.
    pub weight_max_abs_err: Vec<f64>,
    /// Per blendshape `k`: its name in the mesh (`jaw`, `brow`, …), the same length as
    /// [`Self::weight_mean_abs_err`].
    pub weight_names: Vec<String>,
    /// Frames scored.
    pub frames: usize,
}

/// The error of one blendshape weight over a scored run.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct WeightError {
    /// The blendshape's name in the mesh.
    pub name: String,
    /// Mean `|λ_k − λ*_k|` over the scored frames.
    pub mean_abs_err: f64,
    /// Largest `|λ_k − λ*_k|`.
    pub max_abs_err: f64,
}

/// Mean reprojection error of the first and the last frames of a scored run (drift).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriftWindows {
    /// Frames per window.
    pub window: usize,
    /// Mean of the per-frame means of the first `window` scored frames, pixels.
    pub first_px: f64,
    /// Mean of the per-frame means of the last `window` scored frames, pixels.
    pub last_px: f64,
}

impl TrackingScore {
    /// Scores `(frame, estimate, truth)` triples.
    #[must_use]
    pub fn new<E, T>(
        mesh: &TriMesh,
        rig: &Rig,
        pairs: impl IntoIterator<Item = (usize, E, T)>,
    ) -> Self
    where
        E: Borrow<Pose>,
        T: Borrow<Pose>,
    {
        let mut s = TrackingScore::default();
        let (mut sum, mut count) = (0.0, 0usize);
        for (frame, est, truth) in pairs {
            let (est, truth) = (est.borrow(), truth.borrow());
            let e = vertex_reprojection_error(mesh, rig, truth, est);
            sum += e.mean_px * e.count as f64;
            count += e.count;
            s.max_px = s.max_px.max(e.max_px);
            s.worst_frame_px = s.worst_frame_px.max(e.mean_px);
            s.per_frame_px.push((frame, e.mean_px));
            let k = est.blend.len().min(truth.blend.len());
            s.weight_mean_abs_err
                .resize(k.max(s.weight_mean_abs_err.len()), 0.0);
            s.weight_max_abs_err
                .resize(k.max(s.weight_max_abs_err.len()), 0.0);
            for (i, (a, b)) in est.blend.iter().zip(&truth.blend).enumerate() {
                let d = (a - b).abs();
                s.weight_mean_abs_err[i] += d;
                s.weight_max_abs_err[i] = s.weight_max_abs_err[i].max(d);
            }
            s.frames += 1;
        }
        let n = s.frames.max(1) as f64;
        for w in &mut s.weight_mean_abs_err {
            *w /= n;
        }
        s.mean_px = if count > 0 { sum / count as f64 } else { 0.0 };
        s.weight_names = (0..s.weight_mean_abs_err.len())
            .map(|k| {
                mesh.blendshapes
                    .get(k)
                    .map_or_else(|| format!("blendshape {k}"), |b| b.name.clone())
            })
            .collect();
        s
    }

    /// Per blendshape, its name with the mean and largest `|λ_k − λ*_k|`, in the mesh's order.
    #[must_use]
    pub fn weight_errors(&self) -> Vec<WeightError> {
        self.weight_names
            .iter()
            .zip(&self.weight_mean_abs_err)
            .zip(&self.weight_max_abs_err)
            .map(|((name, &mean_abs_err), &max_abs_err)| WeightError {
                name: name.clone(),
                mean_abs_err,
                max_abs_err,
            })
            .collect()
    }

    /// The errors of the blendshape called `name`, if the mesh has one.
    #[must_use]
    pub fn weight_error(&self, name: &str) -> Option<WeightError> {
        self.weight_errors().into_iter().find(|w| w.name == name)
    }

    /// Scores `(frame, estimate)` pairs against the poses of a ground-truth file; frames the file
    /// has no pose for are skipped.
    #[must_use]
    pub fn against<'a>(
        mesh: &TriMesh,
        rig: &Rig,
        estimates: impl IntoIterator<Item = (usize, &'a Pose)>,
        truth: &PoseFile,
    ) -> Self {
        TrackingScore::new(
            mesh,
            rig,
            estimates
                .into_iter()
                .filter_map(|(f, p)| truth.pose_at(f).map(|t| (f, p, t))),
        )
    }

    /// Scores every frame's pose of a tracked capture, lost frames' substitutes included (they
    /// are the poses the later stages use), against a ground-truth file.
    #[must_use]
    pub fn of_capture(
        mesh: &TriMesh,
        rig: &Rig,
        capture: &CaptureReport,
        truth: &PoseFile,
    ) -> Self {
        TrackingScore::against(
            mesh,
            rig,
            capture.frames.iter().map(|f| (f.frame, &f.pose)),
            truth,
        )
    }

    /// The mean error of the first and last `window` scored frames (fewer when the run is shorter
    /// than two windows); `None` when nothing was scored.
    #[must_use]
    pub fn drift(&self, window: usize) -> Option<DriftWindows> {
        let n = self.per_frame_px.len();
        if n == 0 {
            return None;
        }
        let w = window.min(n / 2).max(1);
        let mean = |s: &[(usize, f64)]| s.iter().map(|e| e.1).sum::<f64>() / s.len() as f64;
        Some(DriftWindows {
            window: w,
            first_px: mean(&self.per_frame_px[..w]),
            last_px: mean(&self.per_frame_px[n - w..]),
        })
    }
}
