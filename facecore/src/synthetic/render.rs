//! Rendering a multi-view frame of the synthetic actor.
//!
//! Each view is rasterized (one z-buffer pass of [`crate::raster`], back faces culled) at
//! `s × s` supersampling, every covered sample takes the frame's texture at its perspective-
//! correct UV (bilinear), times the clip's lighting gain and the camera's colour gain; uncovered
//! samples take a static dark background. The samples of a pixel are averaged (a box filter),
//! then Gaussian noise is added and the result clamped to `[0, 1]`.

use nalgebra::Point3;
use ndarray::Array3;

use super::noise::{SplitMix64, value_noise3};
use crate::camera::Camera;
use crate::image::{Image, sample_bilinear_clamped};
use crate::mesh::TriMesh;
use crate::raster::{NO_TRIANGLE, RasterBuffer, ScreenVertex, pixel_uv, rasterize_view};
use crate::texel_map::uv_to_texel;

/// Background colour at the top of the image.
pub const BACKGROUND: [f32; 3] = [0.10, 0.11, 0.13];

/// Everything one view needs.
#[derive(Debug)]
pub(crate) struct ViewJob<'a> {
    pub cam: &'a Camera,
    pub mesh: &'a TriMesh,
    pub world: &'a [Point3<f64>],
    /// The frame's texture, lighting already applied.
    pub texture: &'a Image,
    pub gain: [f32; 3],
    pub supersample: usize,
    pub noise_sigma: f32,
    pub noise_seed: u64,
    pub background_seed: u64,
}

/// The static background of a view at pixel `(row, col)`: a dark vertical gradient with faint
/// low-frequency blotches.
#[must_use]
pub fn background(seed: u64, row: usize, col: usize, width: usize, height: usize) -> [f32; 3] {
    let (x, y) = (col as f64 / width as f64, row as f64 / height as f64);
    let n = value_noise3(seed, [x * 6.0, y * 6.0 * height as f64 / width as f64, 0.5]);
    let g = (1.0 - 0.3 * y + 0.15 * n) as f32;
    [BACKGROUND[0] * g, BACKGROUND[1] * g, BACKGROUND[2] * g]
}

/// Renders one view.
pub(crate) fn render_view(job: &ViewJob<'_>) -> Image {
    let s = job.supersample.max(1);
    let cam_ss = job.cam.scaled(s as f64);
    let mut buf = RasterBuffer::new(cam_ss.width, cam_ss.height);
    let mut scratch: Vec<ScreenVertex> = Vec::with_capacity(job.world.len());
    rasterize_view(
        &cam_ss,
        job.world,
        &job.mesh.triangles,
        &mut buf,
        &mut scratch,
    );

    let (w, h) = (job.cam.width, job.cam.height);
    let tex = job.texture.view();
    let (tw, th) = (job.texture.shape()[1], job.texture.shape()[0]);
    let mut out = Array3::<f32>::zeros((h, w, 3));
    let mut rng = SplitMix64::new(job.noise_seed);
    let inv = 1.0 / (s * s) as f32;
    let mut px = [0.0f32; 3];
    for row in 0..h {
        for col in 0..w {
            let mut acc = [0.0f32; 3];
            let mut bg_samples = 0usize;
            for sr in 0..s {
                for sc in 0..s {
                    let (r2, c2) = (row * s + sr, col * s + sc);
                    if r2 >= buf.height || c2 >= buf.width {
                        bg_samples += 1;
                        continue;
                    }
                    let i = buf.index(r2, c2);
                    let t = buf.tri[i];
                    if t == NO_TRIANGLE {
                        bg_samples += 1;
                        continue;
                    }
                    let (u, v) = pixel_uv(job.mesh, t, &buf.bary[i]);
                    let (x, y) = uv_to_texel(u, v, tw, th);
                    sample_bilinear_clamped(&tex, x, y, &mut px);
                    for k in 0..3 {
                        acc[k] += px[k] * job.gain[k];
                    }
                }
            }
            if bg_samples > 0 {
                let b = background(job.background_seed, row, col, w, h);
                for k in 0..3 {
                    acc[k] += b[k] * bg_samples as f32;
                }
            }
            for k in 0..3 {
                let mut v = acc[k] * inv;
                if job.noise_sigma > 0.0 {
                    v += job.noise_sigma * rng.normal() as f32;
                }
                out[[row, col, k]] = v.clamp(0.0, 1.0);
            }
        }
    }
    out
}
