//! The per-camera photometric model of the data term of eq. (13): for one camera and pyramid
//! level, render the mesh at the current estimate, synthesise the keyframe there (`J`,
//! [`crate::render`]), read the frame `I` and its gradient at the same pixels, form the row
//! `∇Iᵀ A_{u,c}` of eq. (14) per usable pixel ([`crate::jacobian`]) and the residual
//! `a J + b − I`, with a robust per-camera photometric gain and bias `(a, b)`.
//!
//! The Gauss-Newton loop in [`crate::tracker`] runs this for every camera, weights the residuals
//! robustly and accumulates the rows into the normal equations ([`crate::normal_equations`]).

use facecore::camera::MIN_DEPTH;
use facecore::nalgebra::{Point3, Vector3};
use facecore::raster::{RasterBuffer, ScreenVertex, project_vertices};
use facecore::{Camera, NO_TRIANGLE};

use crate::jacobian::{pixel_row, world_gradient};
use crate::normal_equations::NormalEquations;
use crate::render::{KeyframeView, OcclusionTest, interpolate, sample_keyframe};
use facecore::image::PlanePyramid;

/// Residuals used for the median of a robust scale, at most.
pub(crate) const SCALE_SAMPLES: usize = 20_000;
/// MAD to standard deviation for Gaussian residuals.
pub(crate) const MAD_TO_SIGMA: f64 = 1.4826;

/// A bounding box of pixels `[r0, r1) × [c0, c1)`.
type PixelBox = (usize, usize, usize, usize);

/// Per-camera buffers, reused for every frame.
#[derive(Debug, Clone)]
pub(crate) struct CamState {
    /// The camera at every pyramid level.
    pub(crate) cams: Vec<Camera>,
    /// Keyframe images and z-buffers.
    pub(crate) kf: KeyframeView,
    /// The current frame.
    pub(crate) cur: PlanePyramid,
    /// The sampling grid of every level (the render camera, stride and offset).
    grids: Vec<SampleGrid>,
    /// The render at the current estimate on the level's sampling grid, per level.
    rasters: Vec<RasterBuffer>,
    /// Pixels touched by the last render, per level.
    dirty: Vec<Option<PixelBox>>,
    /// Projected vertices of the last render (also used when filling the keyframe).
    pub(crate) scratch: Vec<ScreenVertex>,
    /// The blendshape offsets `R b_k` interpolated at the current pixel.
    rb: Vec<Vector3<f64>>,
    /// The row of eq. (14) of the current pixel.
    row: Vec<f64>,
    /// The rows of eq. (14) of the usable pixels, `6 + K` values each.
    pub(crate) rows: Vec<f64>,
    /// Synthesised keyframe values `J` and frame values `I` of the usable pixels.
    jv: Vec<f64>,
    iv: Vec<f64>,
    /// Residuals `a J + b − I` of the usable pixels, one per row.
    pub(crate) res: Vec<f64>,
    /// Scratch for the median of the gain refit.
    abs_buf: Vec<f64>,
    /// Photometric gain and bias of the last evaluation (`I ≈ a J + b`).
    gain: (f64, f64),
    /// This camera's share of the normal equations.
    pub(crate) ne: NormalEquations,
}

impl CamState {
    /// The buffers of `camera` with `levels` pyramid levels, each level sampled within
    /// `max_samples` pixels ([`SampleGrid`]), for a mesh of `nv` vertices and `k` blendshapes.
    pub(crate) fn new(
        camera: &Camera,
        levels: usize,
        max_samples: usize,
        nv: usize,
        k: usize,
    ) -> Self {
        let n = 6 + k;
        let cams: Vec<Camera> = (0..levels)
            .map(|l| camera.scaled(0.5f64.powi(l as i32)))
            .collect();
        CamState {
            grids: cams
                .iter()
                .map(|c| SampleGrid::new(c, max_samples))
                .collect(),
            cams,
            kf: KeyframeView::default(),
            cur: PlanePyramid::default(),
            rasters: (0..levels).map(|_| RasterBuffer::new(1, 1)).collect(),
            dirty: vec![None; levels],
            scratch: Vec::with_capacity(nv),
            rb: vec![Vector3::zeros(); k],
            row: vec![0.0; n],
            rows: Vec::new(),
            jv: Vec::new(),
            iv: Vec::new(),
            res: Vec::new(),
            abs_buf: Vec::new(),
            gain: (1.0, 0.0),
            ne: NormalEquations::new(n),
        }
    }
}

/// The pixels of one level that an evaluation uses: every `stride`-th pixel in each direction,
/// from `offset`, rendered with a camera whose pixel `(i, j)` is the level's pixel
/// `(offset + stride·i, offset + stride·j)` (so the render is a coarse raster, but every sample
/// reads the level's full-resolution frame, gradient and keyframe).
#[derive(Debug, Clone)]
struct SampleGrid {
    cam: Camera,
    stride: usize,
    offset: usize,
}

impl SampleGrid {
    /// The grid of `cam` with the smallest stride whose sample count is at most `budget`.
    fn new(cam: &Camera, budget: usize) -> Self {
        let mut stride = 1;
        while cam.width.div_ceil(stride) * cam.height.div_ceil(stride) > budget.max(1) {
            stride += 1;
        }
        let offset = stride / 2;
        let s = stride as f64;
        let mut g = cam.clone();
        g.width = (cam.width - 1 - offset.min(cam.width - 1)) / stride + 1;
        g.height = (cam.height - 1 - offset.min(cam.height - 1)) / stride + 1;
        g.principal = (cam.principal.add_scalar(-(offset as f64))) / s;
        g.focal = cam.focal / s;
        SampleGrid {
            cam: g,
            stride,
            offset,
        }
    }
}

/// Read-only data of one evaluation pass.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Shared<'a> {
    pub(crate) tris: &'a [[u32; 3]],
    pub(crate) world: &'a [Point3<f64>],
    pub(crate) blend_world: &'a [Vector3<f64>],
    pub(crate) kf_world: &'a [Point3<f64>],
    pub(crate) pivot: Vector3<f64>,
    pub(crate) nv: usize,
    pub(crate) k: usize,
    pub(crate) occ: OcclusionTest,
    pub(crate) gain_bias: bool,
}

/// Renders the mesh at the current estimate into camera `st` at `level`, clearing only the pixels
/// the previous render touched.
fn render_current(st: &mut CamState, level: usize, sh: &Shared<'_>) -> Option<PixelBox> {
    let cam = &st.grids[level].cam;
    let buf = &mut st.rasters[level];
    if buf.width != cam.width || buf.height != cam.height {
        buf.resize(cam.width, cam.height);
        st.dirty[level] = None;
    }
    if let Some((r0, r1, c0, c1)) = st.dirty[level].take() {
        for r in r0..r1 {
            let a = r * buf.width;
            buf.tri[a + c0..a + c1].fill(NO_TRIANGLE);
            buf.depth[a + c0..a + c1].fill(f32::INFINITY);
        }
    }
    project_vertices(cam, sh.world, &mut st.scratch);
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for v in &st.scratch {
        if v.z > MIN_DEPTH {
            xmin = xmin.min(v.x);
            xmax = xmax.max(v.x);
            ymin = ymin.min(v.y);
            ymax = ymax.max(v.y);
        }
    }
    let (w, h) = (cam.width as f64, cam.height as f64);
    if xmin.is_infinite()
        || xmin > xmax
        || xmax < 0.0
        || ymax < 0.0
        || xmin > w - 1.0
        || ymin > h - 1.0
    {
        return None;
    }
    let c0 = xmin.ceil().max(0.0) as usize;
    let c1 = (xmax.floor().min(w - 1.0) as usize + 1).max(c0);
    let r0 = ymin.ceil().max(0.0) as usize;
    let r1 = (ymax.floor().min(h - 1.0) as usize + 1).max(r0);
    buf.rasterize(&st.scratch, sh.tris, true);
    let bbox = (r0, r1, c0, c1);
    st.dirty[level] = Some(bbox);
    Some(bbox)
}

/// Phase 1 of an evaluation in one camera: render, synthesise `J`, and write the rows and
/// residuals of every usable pixel.
pub(crate) fn evaluate_camera(st: &mut CamState, level: usize, sh: &Shared<'_>) {
    st.rows.clear();
    st.res.clear();
    st.jv.clear();
    st.iv.clear();
    let Some((r0, r1, c0, c1)) = render_current(st, level, sh) else {
        return;
    };
    let n = 6 + sh.k;
    let CamState {
        cams,
        grids,
        kf,
        cur,
        rasters,
        rb,
        row,
        rows,
        jv,
        iv,
        ..
    } = st;
    let cam = &cams[level];
    let buf = &rasters[level];
    let img = &cur.levels[level];
    let kg = &kf.grey.levels[level];
    let kz = &kf.raster[level];
    let (w, ih, id) = (img.width(), img.height(), img.as_slice());
    let (stride, off) = (grids[level].stride, grids[level].offset);
    let gw = buf.width;
    row.resize(n, 0.0);
    for gr in r0..r1 {
        let r = off + stride * gr;
        if r < 1 || r + 1 >= ih {
            continue;
        }
        for gc in c0..c1 {
            let c = off + stride * gc;
            if c < 1 || c + 1 >= w {
                continue;
            }
            let g = gr * gw + gc;
            let i = r * w + c;
            let t = buf.tri[g];
            if t == NO_TRIANGLE {
                continue;
            }
            let tri = &sh.tris[t as usize];
            let bary = &buf.bary[g];
            let x0 = interpolate(sh.kf_world, tri, bary);
            let Some(j) = sample_keyframe(cam, kg, kz, &x0, &sh.occ) else {
                continue;
            };
            let ival = id[i];
            let gx = 0.5 * f64::from(id[i + 1] - id[i - 1]);
            let gy = 0.5 * f64::from(id[i + w] - id[i - w]);
            let (j, ival) = (f64::from(j), f64::from(ival));
            if !(j.is_finite() && ival.is_finite() && gx.is_finite() && gy.is_finite()) {
                continue;
            }
            let x = interpolate(sh.world, tri, bary);
            let pc = cam.to_camera(&x);
            let gamma = world_gradient(cam, &pc, gx, gy);
            let (w0, w1, w2) = (f64::from(bary[0]), f64::from(bary[1]), f64::from(bary[2]));
            for (k, out) in rb.iter_mut().enumerate() {
                let base = &sh.blend_world[k * sh.nv..(k + 1) * sh.nv];
                *out = base[tri[0] as usize] * w0
                    + base[tri[1] as usize] * w1
                    + base[tri[2] as usize] * w2;
            }
            pixel_row(&gamma, &(x.coords - sh.pivot), rb, row);
            rows.extend_from_slice(row);
            jv.push(j);
            iv.push(ival);
        }
    }
    st.gain = if sh.gain_bias {
        fit_gain_bias(&st.jv, &st.iv, &mut st.abs_buf)
    } else {
        (1.0, 0.0)
    };
    let (a, b) = st.gain;
    st.res
        .extend(st.jv.iter().zip(&st.iv).map(|(j, i)| a * j + b - i));
}

/// Fewest pixels for a photometric gain and bias fit.
const MIN_GAIN_PIXELS: usize = 32;
/// Range of accepted photometric gains.
const GAIN_RANGE: (f64, f64) = (0.5, 2.0);
/// Huber threshold of the robust gain refit, in MAD-scaled units.
const GAIN_HUBER: f64 = 2.0;

/// Robust least-squares fit of `I ≈ a J + b`: a plain fit, then one Huber-reweighted refit.
/// `(1, 0)` when there are too few pixels or the fit is degenerate.
fn fit_gain_bias(j: &[f64], i: &[f64], abs_buf: &mut Vec<f64>) -> (f64, f64) {
    if j.len() < MIN_GAIN_PIXELS {
        return (1.0, 0.0);
    }
    let fit = |w: &dyn Fn(usize) -> f64| {
        let (mut sw, mut sj, mut si, mut sjj, mut sji) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (k, (&x, &y)) in j.iter().zip(i).enumerate() {
            let wk = w(k);
            sw += wk;
            sj += wk * x;
            si += wk * y;
            sjj += wk * x * x;
            sji += wk * x * y;
        }
        let det = sw * sjj - sj * sj;
        if det.is_nan() || det <= 1e-12 * sw * sw {
            return None;
        }
        let a = (sw * sji - sj * si) / det;
        let b = (si - a * sj) / sw;
        (a.is_finite() && b.is_finite() && a >= GAIN_RANGE.0 && a <= GAIN_RANGE.1).then_some((a, b))
    };
    let Some((a, b)) = fit(&|_| 1.0) else {
        return (1.0, 0.0);
    };
    let stride = j.len().div_ceil(SCALE_SAMPLES).max(1);
    abs_buf.clear();
    abs_buf.extend(
        j.iter()
            .zip(i)
            .step_by(stride)
            .map(|(x, y)| (a * x + b - y).abs()),
    );
    let mid = abs_buf.len() / 2;
    let (_, m, _) = abs_buf.select_nth_unstable_by(mid, f64::total_cmp);
    let t = (GAIN_HUBER * MAD_TO_SIGMA * *m).max(1e-6);
    fit(&|k| {
        let r = (a * j[k] + b - i[k]).abs();
        if r <= t { 1.0 } else { t / r }
    })
    .unwrap_or((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use facecore::synthetic::{SyntheticActor, SyntheticConfig};

    /// A sampling grid's pixel `(i, j)` is the level's pixel `(o + s i, o + s j)`.
    #[test]
    fn sample_grid_pixels_are_level_pixels() {
        let actor = SyntheticActor::new(SyntheticConfig::small().with_image_size(1280, 720))
            .expect("actor");
        let cam = &actor.rig.cameras[1];
        for (budget, want) in [(57_600, 4), (1280 * 720, 1), (16 * 9 * 100, 8)] {
            let g = SampleGrid::new(cam, budget);
            assert_eq!(g.stride, want);
            assert!(g.cam.width * g.cam.height <= budget);
            assert_eq!(g.offset, want / 2);
            let x = actor.pose(0).transform(&actor.mesh.centre());
            let (u, ug) = (
                cam.project(&x).expect("in front"),
                g.cam.project(&x).expect("in front"),
            );
            let (s, o) = (g.stride as f64, g.offset as f64);
            assert_relative_eq!(u.x, o + s * ug.x, epsilon = 1e-9);
            assert_relative_eq!(u.y, o + s * ug.y, epsilon = 1e-9);
            // The last grid pixel is inside the image, one more stride is not.
            assert!(g.offset + g.stride * (g.cam.width - 1) < cam.width);
            assert!(g.offset + g.stride * g.cam.width >= cam.width);
        }
    }
}
