//! Synthesising the keyframe at the current estimate: the image `J_c^s` of eq. (13)–(14).
//!
//! The paper projects the last keyframe `I_c^0` onto the mesh texture at the keyframe pose and
//! renders that texture at the current estimate. The same image is obtained without a texture
//! pass: every pixel `u` of the current render has a surface point (triangle and perspective-correct
//! barycentrics); that point, at the keyframe pose, projects to `u₀` in camera `c`'s keyframe
//! image, which is sampled bilinearly. The sample is dropped when the surface point was not
//! visible there: when one of the four keyframe pixels of the bilinear footprint lies on the
//! background or at a depth that differs from the point's by more than the tolerance (keyframe
//! occlusion and silhouettes, from the keyframe's z-buffer).

use facecore::camera::MIN_DEPTH;
use facecore::nalgebra::Point3;
use facecore::raster::{RasterBuffer, ScreenVertex, rasterize_view};
use facecore::{Camera, Image, NO_TRIANGLE, ShapeMismatch, TriMesh};

use crate::error::Result;
use facecore::image::{Plane, PlanePyramid};

/// One camera's keyframe at every pyramid level: grey images and z-buffers.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct KeyframeView {
    /// Grey keyframe image per level.
    pub grey: PlanePyramid,
    /// The keyframe pose's z-buffer per level (depth and triangle per pixel).
    pub raster: Vec<RasterBuffer>,
}

impl KeyframeView {
    /// Fills the view from the keyframe image of this camera and the mesh's world positions at
    /// the keyframe pose, for the cameras of every level.
    pub fn fill(
        &mut self,
        image: &Image,
        cams: &[Camera],
        kf_world: &[Point3<f64>],
        tris: &[[u32; 3]],
        scratch: &mut Vec<ScreenVertex>,
    ) {
        self.grey
            .fill_box(&image.view(), cams.len(), facecore::Par::Seq);
        self.raster
            .resize_with(cams.len(), || RasterBuffer::new(1, 1));
        for (buf, cam) in self.raster.iter_mut().zip(cams) {
            rasterize_view(cam, kf_world, tris, buf, scratch);
        }
    }
}

/// The depth tolerance rule of [`KeyframeView`] samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OcclusionTest {
    /// Absolute tolerance in world units.
    pub absolute: f64,
    /// Tolerance in pixel footprints (`z / f` per pixel).
    pub slope_px: f64,
}

/// Samples the keyframe appearance of the surface point whose keyframe world position is `x0`,
/// in camera `cam` (a level's camera) with that level's keyframe image and z-buffer; `None` when
/// the point was hidden, on a silhouette or outside the keyframe image.
#[inline]
#[must_use]
pub fn sample_keyframe(
    cam: &Camera,
    grey: &Plane,
    zbuf: &RasterBuffer,
    x0: &Point3<f64>,
    occ: &OcclusionTest,
) -> Option<f32> {
    let p0 = cam.to_camera(x0);
    if p0.z <= MIN_DEPTH {
        return None;
    }
    let u0 = cam.project_camera(&p0);
    if !(u0.x >= 0.0 && u0.y >= 0.0) {
        return None;
    }
    let (xi, yi) = (u0.x as usize, u0.y as usize);
    let w = zbuf.width;
    if xi + 1 >= w || yi + 1 >= zbuf.height {
        return None;
    }
    let tol = occ
        .absolute
        .max(occ.slope_px * p0.z / cam.focal.x.min(cam.focal.y));
    let i = yi * w + xi;
    let z = p0.z as f32;
    let tol = tol as f32;
    for j in [i, i + 1, i + w, i + w + 1] {
        // Background depth is +∞, which fails the test too.
        if (zbuf.depth[j] - z).abs() > tol {
            return None;
        }
    }
    grey.sample(u0.x, u0.y)
}

/// One level of the keyframe as one camera saw it: its grey image, its z-buffer and the posed
/// vertices (a level of a [`KeyframeView`] with the keyframe's world positions).
#[derive(Debug, Clone, Copy)]
pub struct KeyframeLevel<'a> {
    /// The keyframe's grey image in this camera.
    pub grey: &'a Plane,
    /// The keyframe's z-buffer in this camera.
    pub zbuf: &'a RasterBuffer,
    /// The keyframe's posed vertices, world coordinates.
    pub world: &'a [Point3<f64>],
}

/// Renders the synthesised keyframe `J` of one camera into `out` (`NaN` where no sample exists),
/// from the current render `current` (triangles and barycentrics at the estimate), for inspection
/// and tests. The tracker evaluates the same samples inline.
///
/// # Errors
/// [`crate::TrackError::Shape`] when `out` does not have the size of `current`.
pub fn synthesize_into(
    mesh: &TriMesh,
    cam: &Camera,
    current: &RasterBuffer,
    keyframe: &KeyframeLevel<'_>,
    occ: &OcclusionTest,
    out: &mut Plane,
) -> Result<()> {
    if out.size() != (current.width, current.height) {
        return Err(ShapeMismatch::new(
            format!("synthesised keyframe of camera '{}'", cam.name),
            (current.width, current.height, 1),
            (out.width(), out.height(), 1),
        )
        .into());
    }
    for (i, o) in out.as_mut_slice().iter_mut().enumerate() {
        let t = current.tri[i];
        *o = f32::NAN;
        if t == NO_TRIANGLE {
            continue;
        }
        let x0 = interpolate(
            keyframe.world,
            &mesh.triangles[t as usize],
            &current.bary[i],
        );
        if let Some(v) = sample_keyframe(cam, keyframe.grey, keyframe.zbuf, &x0, occ) {
            *o = v;
        }
    }
    Ok(())
}

/// The point with barycentric coordinates `bary` in triangle `tri` of `pts`.
#[inline]
#[must_use]
pub fn interpolate(pts: &[Point3<f64>], tri: &[u32; 3], bary: &[f32; 3]) -> Point3<f64> {
    let (a, b, c) = (
        pts[tri[0] as usize],
        pts[tri[1] as usize],
        pts[tri[2] as usize],
    );
    let (w0, w1, w2) = (f64::from(bary[0]), f64::from(bary[1]), f64::from(bary[2]));
    Point3::from(a.coords * w0 + b.coords * w1 + c.coords * w2)
}
