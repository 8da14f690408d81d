//! Texture mosaics: every texel sampled from its triangle's camera through the UV texel map.
//!
//! A texel `(r, c)` of the [`TexelMap`] lies in triangle `f` with barycentrics `β`; at a frame's
//! pose its surface point is `X = Σ_k β_k X_k` (the posed, deformed corners, eq. 3 and the pose),
//! which projects into camera `c` by eq. (1)–(2) and is sampled bilinearly there. The texel map's
//! barycentrics are affine in UV, which is what a texture rendered on the mesh assumes.
//!
//! Two products, both written into caller-owned buffers:
//! - per-camera **layers** ([`sample_layers_into`]): camera `c`'s image resampled into texture
//!   space wherever the texel's triangle is visible in `c`, with the validity mask. Colour
//!   matching and Poisson blending work on these;
//! - the per-texel **label image** ([`texel_labels_into`]): the camera of the texel's triangle,
//!   or [`NO_LABEL`]; [`mosaic_from_layers_into`] then picks every texel from its camera's layer,
//!   and [`sample_mosaic_into`] samples the mosaic directly without layers;
//! - the per-frame path of the builder: [`valid_masks_into`] (the masks alone, no sampling) and
//!   [`sample_needed_into`], which samples each texel only from the cameras a per-texel mask
//!   names, colour mapping each sample as it is taken.
//!
//! Rows are processed in parallel when the caller's [`Par`] allows it and the `rayon` feature is
//! on; the result does not depend on it.

use facecore::image::Pixels;
use facecore::nalgebra::{Point3, Vector3};
use facecore::ndarray::Array2;
use facecore::raster::NO_TRIANGLE;
use facecore::{Image, Par, Rig, TexelMap, TriMesh};

use crate::error::{Result, TexError};
use crate::poisson::flat;
use crate::visibility::Visibility;

/// The label "no camera": of a triangle no camera sees, of a texel outside every chart or
/// whose triangle no camera sees, of a texel no camera provides in the seam system. The one
/// name for it in every stage of the crate.
pub const NO_LABEL: u16 = u16::MAX;

/// Number of colour channels of camera images and textures.
pub const CHANNELS: usize = 3;

/// Checks that `images` holds one 3-channel image per camera of `rig`, each of the camera's size.
///
/// # Errors
/// [`TexError::ImageCount`], or [`TexError::Shape`] naming the camera for an image of another
/// size or channel count.
pub fn check_images(rig: &Rig, images: &[Image]) -> Result<()> {
    if images.len() != rig.len() {
        return Err(TexError::ImageCount {
            expected: rig.len(),
            found: images.len(),
        });
    }
    for (cam, img) in rig.cameras.iter().zip(images) {
        facecore::ShapeMismatch::check(
            format!(
                "image of camera '{}' (give RGB images of the rig's size)",
                cam.name
            ),
            (cam.width, cam.height, CHANNELS),
            facecore::image::shape(&img.view()),
        )?;
    }
    Ok(())
}

/// The camera coordinates of every vertex (`world`) in every camera of `rig`, camera-major:
/// entry `c · n + v` for `n` vertices. The per-texel kernels combine a triangle's corners
/// here with the texel's barycentrics ([`texel_camera_point`]) instead of transforming the
/// texel's world point: both frames are affine, so the point is the same up to rounding
/// (≈ 1e-16 relative, ≪ 1e-9 px), at a fraction of the work.
fn camera_points_into(rig: &Rig, world: &[Point3<f64>], out: &mut Vec<[f64; 3]>) {
    out.clear();
    for cam in &rig.cameras {
        out.extend(world.iter().map(|p| {
            let q = cam.to_camera(p);
            [q.x, q.y, q.z]
        }));
    }
}

/// [`camera_points_into`] into a new buffer.
fn camera_points(rig: &Rig, world: &[Point3<f64>]) -> Vec<[f64; 3]> {
    let mut out = Vec::with_capacity(rig.len() * world.len());
    camera_points_into(rig, world, &mut out);
    out
}

/// The camera-space point of a texel with barycentrics `b` in the triangle whose corners in
/// that camera are `k` (the one arithmetic of every sampling kernel and mask).
#[inline]
fn texel_camera_point(k: &[[f64; 3]; 3], b: [f32; 3]) -> [f64; 3] {
    let (b0, b1, b2) = (f64::from(b[0]), f64::from(b[1]), f64::from(b[2]));
    [
        k[0][0] * b0 + k[1][0] * b1 + k[2][0] * b2,
        k[0][1] * b0 + k[1][1] * b1 + k[2][1] * b2,
        k[0][2] * b0 + k[1][2] * b1 + k[2][2] * b2,
    ]
}

/// The projection of one camera for the per-texel kernels: eq. (2) through the camera's lens
/// ([`facecore::Camera::project_camera`]), so texels are sampled from the frames as captured.
#[derive(Clone, Copy)]
struct Pinhole<'a>(&'a facecore::Camera);

impl<'a> Pinhole<'a> {
    fn new(cam: &'a facecore::Camera) -> Self {
        Pinhole(cam)
    }

    /// Pixel coordinates of the camera-space point `q` (`q.z > 0`).
    #[inline]
    fn project(&self, q: [f64; 3]) -> (f64, f64) {
        let u = self.0.project_camera(&Vector3::from(q));
        (u.x, u.y)
    }
}

/// The corners of one triangle in one camera, cached along a run of texels of that triangle.
struct Corners<'a> {
    mesh: &'a TriMesh,
    /// Camera coordinates of every vertex in this camera.
    points: &'a [[f64; 3]],
    tri: u32,
    k: [[f64; 3]; 3],
}

impl<'a> Corners<'a> {
    fn new(mesh: &'a TriMesh, points: &'a [[f64; 3]]) -> Self {
        Corners {
            mesh,
            points,
            tri: NO_TRIANGLE,
            k: [[0.0; 3]; 3],
        }
    }

    /// The camera-space point of a texel of triangle `t` (not [`NO_TRIANGLE`]) with
    /// barycentrics `b`.
    #[inline]
    fn point(&mut self, t: u32, b: [f32; 3]) -> [f64; 3] {
        if t != self.tri {
            self.tri = t;
            let v = self.mesh.triangles[t as usize];
            self.k = [
                self.points[v[0] as usize],
                self.points[v[1] as usize],
                self.points[v[2] as usize],
            ];
        }
        texel_camera_point(&self.k, b)
    }
}

/// Bilinear sample of a 3-channel image at `(x, y)`, clamped into the image (used by the seam
/// term; the mosaic uses the same arithmetic).
#[must_use]
pub fn sample_rgb(img: &Image, x: f64, y: f64) -> [f32; 3] {
    let mut out = [0.0f32; 3];
    facecore::image::sample_bilinear_clamped(&img.view(), x, y, &mut out);
    out
}

/// Makes `img` a standard-layout `h × w × 3` image (reallocating only when needed).
fn ensure_image(img: &mut Image, h: usize, w: usize) {
    if img.dim() != (h, w, CHANNELS) || !img.is_standard_layout() {
        *img = Image::zeros((h, w, CHANNELS));
    }
}

/// Makes `mask` a standard-layout `h × w` mask (reallocating only when needed).
fn ensure_mask(mask: &mut Array2<bool>, h: usize, w: usize) {
    if mask.dim() != (h, w) || !mask.is_standard_layout() {
        *mask = Array2::from_elem((h, w), false);
    }
}

/// The error for an output buffer that is not contiguous (never happens after `ensure_*`).
fn layout_error() -> TexError {
    TexError::InvalidParameter {
        name: "out",
        message: "output buffer is not in standard (row-major) layout".into(),
    }
}

/// The surface point of texel index `i` at the pose whose world vertices are `world` (the
/// tests' reference for the kernels' camera-space points).
#[cfg(test)]
fn texel_point(
    mesh: &TriMesh,
    map: &TexelMap,
    world: &[Point3<f64>],
    i: usize,
) -> Option<(usize, Point3<f64>)> {
    let t = map.tri[i];
    if t == NO_TRIANGLE {
        return None;
    }
    let tri = mesh.triangles[t as usize];
    let b = map.bary[i];
    let p = world[tri[0] as usize].coords * f64::from(b[0])
        + world[tri[1] as usize].coords * f64::from(b[1])
        + world[tri[2] as usize].coords * f64::from(b[2]);
    Some((t as usize, Point3::from(p)))
}

/// A frame's mesh as the texturing kernels see it: the mesh, its texel map, the rig and the
/// posed vertices in world coordinates.
#[derive(Debug, Clone, Copy)]
pub struct PosedMesh<'a> {
    /// The proxy mesh.
    pub mesh: &'a TriMesh,
    /// Its texel map.
    pub map: &'a TexelMap,
    /// The cameras.
    pub rig: &'a Rig,
    /// The posed vertices, world coordinates.
    pub world: &'a [Point3<f64>],
}

/// Which texels [`sample_needed_into`] samples: `valid[c]` from [`valid_masks_into`], one
/// camera bitmask per texel in `need` ([`crate::poisson::camera_bit`]), and optionally the
/// `need` of the previous call on the same buffers (`written`).
#[derive(Debug, Clone, Copy)]
pub struct Needs<'a> {
    /// Per camera, where its layer is valid.
    pub valid: &'a [Array2<bool>],
    /// Per texel, the cameras to sample.
    pub need: &'a [u64],
    /// With `Some`, the caller promises that every texel of the output buffers whose bit `c`
    /// is clear in `written` is already 0 for camera `c` (e.g. the `need` of the previous call
    /// on the same buffers), so only the texels written before and not sampled now are
    /// cleared: the output is the same, at the cost of the writes of the texels that change
    /// instead of all `2 × cameras` full images.
    pub written: Option<&'a [u64]>,
}

/// Runs `f(row, row_pixels, row_mask)` over the rows of an image and a mask, in parallel when
/// `parallel` and the `rayon` feature are on (each row is independent: same result).
fn for_rows<F>(img: &mut [f32], mask: &mut [bool], width: usize, parallel: bool, f: F)
where
    F: Fn(usize, &mut [f32], &mut [bool]) + Sync + Send,
{
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::prelude::*;
        img.par_chunks_mut(width * CHANNELS)
            .zip(mask.par_chunks_mut(width))
            .enumerate()
            .for_each(|(r, (px, m))| f(r, px, m));
        return;
    }
    let _ = parallel;
    for (r, (px, m)) in img
        .chunks_mut(width * CHANNELS)
        .zip(mask.chunks_mut(width))
        .enumerate()
    {
        f(r, px, m);
    }
}

/// Checks that `world` and `map` belong to `mesh`.
fn check_geometry(mesh: &TriMesh, map: &TexelMap, world: &[Point3<f64>]) -> Result<()> {
    if world.len() != mesh.num_vertices() {
        return Err(TexError::InvalidParameter {
            name: "world",
            message: format!(
                "{} posed vertices for a mesh of {}",
                world.len(),
                mesh.num_vertices()
            ),
        });
    }
    if map
        .tri
        .iter()
        .any(|&t| t != NO_TRIANGLE && t as usize >= mesh.num_triangles())
    {
        return Err(TexError::InvalidParameter {
            name: "map",
            message:
                "the texel map names triangles the mesh does not have: build it from this mesh"
                    .into(),
        });
    }
    Ok(())
}

/// Samples one texture layer per camera into `layers` and their validity masks into `valid`
/// (both resized to one per camera, `map.height × map.width`).
///
/// Texel `i` of layer `c` is camera `c`'s image at the texel's surface point (posed vertices
/// `world`), valid where the texel's triangle is visible in `c` (`vis`); invalid texels are 0.
///
/// # Errors
/// [`check_images`]' errors; [`TexError::InvalidParameter`] when `world`, `vis` or `map` do not
/// belong to `mesh` and `rig`.
pub fn sample_layers_into(
    at: &PosedMesh<'_>,
    vis: &Visibility,
    images: &[Image],
    par: Par,
    layers: &mut Vec<Image>,
    valid: &mut Vec<Array2<bool>>,
) -> Result<()> {
    let (mesh, map, rig, world) = (at.mesh, at.map, at.rig, at.world);
    let parallel = par.is_rayon();
    check_images(rig, images)?;
    check_geometry(mesh, map, world)?;
    check_visibility(mesh, rig, vis)?;
    let (h, w) = (map.height, map.width);
    layers.resize_with(rig.len(), || Image::zeros((h, w, CHANNELS)));
    valid.resize_with(rig.len(), || Array2::from_elem((h, w), false));
    let cam_pts = camera_points(rig, world);
    let nv = world.len();
    for (c, cam) in rig.cameras.iter().enumerate() {
        ensure_image(&mut layers[c], h, w);
        ensure_mask(&mut valid[c], h, w);
        let pixels = Pixels::new(&images[c]);
        let pin = Pinhole::new(cam);
        let pts = &cam_pts[c * nv..(c + 1) * nv];
        let (Some(px), Some(m)) = (layers[c].as_slice_mut(), valid[c].as_slice_mut()) else {
            return Err(layout_error());
        };
        for_rows(px, m, w, parallel, |r, row, mrow| {
            let mut corners = Corners::new(mesh, pts);
            for col in 0..w {
                let i = r * w + col;
                let o = &mut row[col * CHANNELS..(col + 1) * CHANNELS];
                mrow[col] = false;
                o.fill(0.0);
                let t = map.tri[i];
                if t == NO_TRIANGLE || !vis.is_visible(t as usize, c) {
                    continue;
                }
                let q = corners.point(t, map.bary[i]);
                if q[2] <= facecore::camera::MIN_DEPTH {
                    continue;
                }
                let (x, y) = pin.project(q);
                o.copy_from_slice(&pixels.sample_clamped::<CHANNELS>(x, y));
                mrow[col] = true;
            }
        });
    }
    Ok(())
}

/// The validity masks of [`sample_layers_into`] without sampling: `valid[c]` (resized to one
/// per camera, `map.height × map.width`) is true where the texel's triangle is visible in
/// camera `c` (`vis`) and its surface point lies in front of the camera. A triangle whose
/// corners are all well in front is decided once; the others texel by texel, with the same
/// arithmetic as the sampling.
///
/// # Errors
/// [`TexError::InvalidParameter`] when `world`, `vis` or `map` do not belong to `mesh` and
/// `rig`.
pub fn valid_masks_into(
    at: &PosedMesh<'_>,
    vis: &Visibility,
    par: Par,
    valid: &mut Vec<Array2<bool>>,
) -> Result<()> {
    let (mesh, map, rig, world) = (at.mesh, at.map, at.rig, at.world);
    let parallel = par.is_rayon();
    check_geometry(mesh, map, world)?;
    check_visibility(mesh, rig, vis)?;
    let (h, w) = (map.height, map.width);
    let n_cam = rig.len();
    let cam_pts = camera_points(rig, world);
    let nv = world.len();
    // Per triangle and camera: 0 not visible, 1 visible and every corner in front by a margin
    // far beyond any rounding of the barycentric combination, 2 visible, decide per texel.
    let state: Vec<u8> = (0..mesh.num_triangles() * n_cam)
        .map(|k| {
            let (t, c) = (k / n_cam, k % n_cam);
            if !vis.is_visible(t, c) {
                return 0;
            }
            let z = mesh.triangles[t].map(|v| cam_pts[c * nv + v as usize][2]);
            let (lo, hi) = (z[0].min(z[1]).min(z[2]), z[0].max(z[1]).max(z[2]));
            if lo > facecore::camera::MIN_DEPTH + 1e-3 * hi.abs().max(1.0) {
                1
            } else {
                2
            }
        })
        .collect();
    valid.resize_with(n_cam, || Array2::from_elem((h, w), false));
    // Row slices of every mask, grouped by row: one pass over the texels writes all cameras.
    let mut rows: Vec<Vec<&mut [bool]>> = (0..h).map(|_| Vec::with_capacity(n_cam)).collect();
    for m in valid.iter_mut() {
        ensure_mask(m, h, w);
        let Some(m) = m.as_slice_mut() else {
            return Err(layout_error());
        };
        for (r, chunk) in m.chunks_mut(w.max(1)).enumerate() {
            rows[r].push(chunk);
        }
    }
    let run = |r: usize, masks: &mut Vec<&mut [bool]>| {
        let tris = &map.tri[r * w..(r + 1) * w];
        for (c, m) in masks.iter_mut().enumerate() {
            let mut corners = Corners::new(mesh, &cam_pts[c * nv..(c + 1) * nv]);
            for (col, (o, &t)) in m.iter_mut().zip(tris).enumerate() {
                *o = t != NO_TRIANGLE
                    && match state[t as usize * n_cam + c] {
                        1 => true,
                        2 => {
                            corners.point(t, map.bary[r * w + col])[2] > facecore::camera::MIN_DEPTH
                        }
                        _ => false,
                    };
            }
        }
    };
    for_row_bands(&mut rows, parallel, run);
    Ok(())
}

/// Runs `f(row, item)` over per-row items in `ROW_BANDS` fixed bands of consecutive rows, the
/// bands in parallel when asked and the `rayon` feature is on (every row is written by one call
/// from read-only inputs: same result). Coarse bands, not per-row tasks: on a loaded 2-core
/// machine per-row rayon tasks cost more than they gain.
fn for_row_bands<T: Send, F>(rows: &mut [T], parallel: bool, f: F)
where
    F: Fn(usize, &mut T) + Sync + Send,
{
    for_row_bands_with(rows, parallel, || (), |r, row, ()| f(r, row));
}

/// [`for_row_bands`] with a scratch value `init()` per band, lent to every row of the band.
pub(crate) fn for_row_bands_with<T: Send, S, F>(
    rows: &mut [T],
    parallel: bool,
    init: impl Fn() -> S + Sync + Send,
    f: F,
) where
    F: Fn(usize, &mut T, &mut S) + Sync + Send,
{
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::prelude::*;
        let band = rows.len().div_ceil(ROW_BANDS).max(1);
        rows.par_chunks_mut(band)
            .enumerate()
            .for_each(|(b, chunk)| {
                let mut scratch = init();
                for (k, row) in chunk.iter_mut().enumerate() {
                    f(b * band + k, row, &mut scratch);
                }
            });
        return;
    }
    let _ = parallel;
    let mut scratch = init();
    for (r, row) in rows.iter_mut().enumerate() {
        f(r, row, &mut scratch);
    }
}

/// Row bands of [`for_row_bands`] (a few per core, so that a core slowed by other load does
/// not hold up the others for long).
#[cfg(feature = "rayon")]
const ROW_BANDS: usize = 16;

/// Samples camera `c` into `layers[c]` only at the texels whose bit `c` is set in `need` (one
/// camera bitmask per texel, [`crate::poisson::camera_bit`]) and where `valid[c]` (from
/// [`valid_masks_into`]) holds; every other texel of every layer is 0. With `colour`, the
/// same samples mapped by their own camera's colour map go into `matched` (resized like
/// `layers`). A sampled texel equals [`sample_layers_into`]'s (and, mapped,
/// [`crate::colour::ColourMatch::apply_masked_into`]'s) bit for bit.
///
/// # Errors
/// [`check_images`]' errors; [`TexError::InvalidParameter`] when `world`, `map`, `valid` or
/// `need` do not belong to `mesh`, `rig` and the map.
pub fn sample_needed_into(
    at: &PosedMesh<'_>,
    images: &[Image],
    needs: &Needs<'_>,
    colour: Option<(&crate::colour::ColourMapper, &mut Vec<Image>)>,
    par: Par,
    layers: &mut Vec<Image>,
) -> Result<()> {
    let (mesh, map, rig, world) = (at.mesh, at.map, at.rig, at.world);
    let Needs {
        valid,
        need,
        written,
    } = *needs;
    check_images(rig, images)?;
    check_geometry(mesh, map, world)?;
    let (h, w) = (map.height, map.width);
    let n_cam = rig.len();
    if valid.len() != n_cam || valid.iter().any(|m| m.dim() != (h, w)) || need.len() != h * w {
        return Err(TexError::InvalidParameter {
            name: "valid",
            message: format!(
                "{} masks and {} need bits for {n_cam} cameras and {w}×{h} texels: compute them for this map and rig",
                valid.len(),
                need.len()
            ),
        });
    }
    if written.is_some_and(|p| p.len() != need.len()) {
        return Err(TexError::InvalidParameter {
            name: "written",
            message: "one written mask per texel".into(),
        });
    }
    let masks: Vec<std::borrow::Cow<'_, [bool]>> = valid.iter().map(flat).collect();
    // Buffers created here are all zeros: nothing written before needs clearing.
    let mut fresh = layers.is_empty();
    layers.resize_with(n_cam, || Image::zeros((h, w, CHANNELS)));
    for l in layers.iter_mut() {
        ensure_image(l, h, w);
    }
    let (mapper, mut matched) = match colour {
        Some((m, out)) => {
            fresh &= out.is_empty();
            out.resize_with(n_cam, || Image::zeros((h, w, CHANNELS)));
            for l in out.iter_mut() {
                ensure_image(l, h, w);
            }
            (Some(m), Some(out))
        }
        None => (None, None),
    };
    let pixels: Vec<Pixels<'_>> = images.iter().map(Pixels::new).collect();
    // Row slices of every output layer, grouped by row.
    let row_len = w * CHANNELS;
    let mut rows: Vec<Vec<&mut [f32]>> = (0..h).map(|_| Vec::with_capacity(2 * n_cam)).collect();
    let outs = layers
        .iter_mut()
        .chain(matched.iter_mut().flat_map(|m| m.iter_mut()));
    for img in outs {
        let Some(px) = img.as_slice_mut() else {
            return Err(layout_error());
        };
        for (r, chunk) in px.chunks_mut(row_len).enumerate() {
            rows[r].push(chunk);
        }
    }
    // A fresh (zeroed) buffer needs no clearing at all, whatever `written` says.
    let written = if fresh { Some(need) } else { written };
    let cam_pts = camera_points(rig, world);
    let nv = world.len();
    let pins: Vec<Pinhole> = rig.cameras.iter().map(Pinhole::new).collect();
    // One camera at a time along the row, so that a core writes one or two output streams at
    // once: the layers are equally sized allocations, and eight streams a whole number of pages
    // apart, written texel by texel in step, conflict in the cache (measured 15–25 % slower).
    // Each texel's point in the camera is its triangle's corners there (cached along runs of
    // one triangle) combined with its barycentrics.
    // `sampled`: the columns sampled in a row (one buffer per band of rows).
    let run = |r: usize, row: &mut Vec<&mut [f32]>, sampled: &mut Vec<u32>| {
        let (raw, mapped) = row.split_at_mut(n_cam);
        let span = r * w..(r + 1) * w;
        let needs = &need[span.clone()];
        let olds = written.map(|p| &p[span.clone()]);
        let tris = &map.tri[span.clone()];
        let barys = &map.bary[span.clone()];
        for (c, (pin, px)) in pins.iter().zip(&pixels).enumerate() {
            let bit = crate::poisson::camera_bit(c as u16);
            let mask = &masks[c][span.clone()];
            let mut corners = Corners::new(mesh, &cam_pts[c * nv..(c + 1) * nv]);
            let raw = &mut *raw[c];
            let mut mapped = mapped.get_mut(c);
            // Columns sampled in this row, colour mapped together after the row.
            sampled.clear();
            for col in 0..w {
                let bits = needs[col];
                let old = olds.map_or(u64::MAX, |p| p[col]);
                if (bits | old) & bit == 0 {
                    continue;
                }
                let o = col * CHANNELS..(col + 1) * CHANNELS;
                let t = tris[col];
                let sample = if bits & bit != 0 && mask[col] && t != NO_TRIANGLE {
                    let q = corners.point(t, barys[col]);
                    (q[2] > facecore::camera::MIN_DEPTH).then(|| {
                        let (x, y) = pin.project(q);
                        px.sample_clamped::<CHANNELS>(x, y)
                    })
                } else {
                    None
                };
                match sample {
                    Some(v) => {
                        raw[o].copy_from_slice(&v);
                        sampled.push(col as u32);
                    }
                    None => {
                        raw[o.clone()].fill(0.0);
                        if let Some(out) = mapped.as_deref_mut() {
                            out[o].fill(0.0);
                        }
                    }
                }
            }
            if let (Some(m), Some(out)) = (mapper, mapped) {
                m.map_columns(c, raw, sampled, out);
            }
        }
    };
    for_row_bands_with(&mut rows, par.is_rayon(), || Vec::with_capacity(w), run);
    Ok(())
}

fn check_visibility(mesh: &TriMesh, rig: &Rig, vis: &Visibility) -> Result<()> {
    if vis.num_triangles != mesh.num_triangles()
        || vis.num_cameras != rig.len()
        || vis.visible.len() != vis.num_triangles * vis.num_cameras
    {
        return Err(TexError::InvalidParameter {
            name: "vis",
            message: format!(
                "visibility of {} triangles × {} cameras for a mesh of {} triangles and a rig of {}: compute it for this mesh and rig",
                vis.num_triangles,
                vis.num_cameras,
                mesh.num_triangles(),
                rig.len()
            ),
        });
    }
    Ok(())
}

/// Checks that `labels` holds one label per texel of an `h × w` texture, each [`NO_LABEL`] or
/// below `count` (`what` names what a label indexes, in the message).
fn check_labels(labels: &[u16], h: usize, w: usize, count: usize, what: &str) -> Result<()> {
    if labels.len() != h * w {
        return Err(TexError::InvalidParameter {
            name: "labels",
            message: format!("{} labels for {}×{} texels", labels.len(), w, h),
        });
    }
    if let Some(&bad) = labels
        .iter()
        .find(|&&l| l != NO_LABEL && l as usize >= count)
    {
        return Err(TexError::InvalidParameter {
            name: "labels",
            message: format!("label {bad} names no {what} ({count} {what}s)"),
        });
    }
    Ok(())
}

/// The per-texel label image: the label of the texel's triangle (`tri_labels`, one per triangle,
/// [`NO_LABEL`] for a triangle seen by no camera), [`NO_LABEL`] outside every chart.
///
/// # Panics
/// When `tri_labels` is shorter than the number of triangles the map names (a broken contract).
pub fn texel_labels_into(map: &TexelMap, tri_labels: &[u16], out: &mut Vec<u16>) {
    out.clear();
    out.extend(map.tri.iter().map(|&t| {
        if t == NO_TRIANGLE {
            NO_LABEL
        } else {
            tri_labels[t as usize]
        }
    }));
}

/// The mosaic from per-camera layers: texel `i` is `layers[labels[i]]`'s texel, 0 (black) where
/// the label is [`NO_LABEL`]. `out` is resized to the layers' size.
///
/// # Errors
/// [`TexError::InvalidParameter`] when the layers differ in size, `labels` has another length
/// or a label names no layer.
pub fn mosaic_from_layers_into(layers: &[Image], labels: &[u16], out: &mut Image) -> Result<()> {
    let Some(first) = layers.first() else {
        return Err(TexError::InvalidParameter {
            name: "layers",
            message: "no layers given".into(),
        });
    };
    let (h, w, _) = first.dim();
    if layers.iter().any(|l| l.dim() != (h, w, CHANNELS)) {
        return Err(TexError::InvalidParameter {
            name: "layers",
            message: "every layer must be a 3-channel image of the same size".into(),
        });
    }
    check_labels(labels, h, w, layers.len(), "layer")?;
    ensure_image(out, h, w);
    let Some(dst) = out.as_slice_mut() else {
        return Err(layout_error());
    };
    let pixels: Vec<Pixels<'_>> = layers.iter().map(Pixels::new).collect();
    // Rows in parallel (each texel is a copy: the same result with any number of threads).
    let row = |r: usize, out: &mut [f32]| {
        for (c, o) in out.chunks_exact_mut(CHANNELS).enumerate() {
            let i = r * w + c;
            let l = labels[i];
            if l == NO_LABEL {
                o.fill(0.0);
            } else {
                o.copy_from_slice(&pixels[l as usize].as_slice()[i * CHANNELS..(i + 1) * CHANNELS]);
            }
        }
    };
    let row_len = (w * CHANNELS).max(1);
    #[cfg(feature = "rayon")]
    {
        use rayon::prelude::*;
        dst.par_chunks_mut(row_len)
            .enumerate()
            .for_each(|(r, out)| row(r, out));
    }
    #[cfg(not(feature = "rayon"))]
    for (r, out) in dst.chunks_mut(row_len).enumerate() {
        row(r, out);
    }
    Ok(())
}

/// Samples the mosaic directly: texel `i` from camera `labels[i]` (per-texel labels, see
/// [`texel_labels_into`]) at its surface point, 0 where the label is [`NO_LABEL`]; `valid` marks
/// the sampled texels. Both are resized to the map's size.
///
/// # Errors
/// [`check_images`]' errors; [`TexError::InvalidParameter`] when `labels` has another length
/// than the map or a label names no camera, or `world` does not belong to `mesh`.
pub fn sample_mosaic_into(
    at: &PosedMesh<'_>,
    images: &[Image],
    labels: &[u16],
    par: Par,
    out: &mut Image,
    valid: &mut Array2<bool>,
) -> Result<()> {
    let (mesh, map, rig, world) = (at.mesh, at.map, at.rig, at.world);
    check_images(rig, images)?;
    check_geometry(mesh, map, world)?;
    let (h, w) = (map.height, map.width);
    check_labels(labels, h, w, rig.len(), "camera")?;
    ensure_image(out, h, w);
    ensure_mask(valid, h, w);
    let pixels: Vec<Pixels<'_>> = images.iter().map(Pixels::new).collect();
    let pins: Vec<Pinhole> = rig.cameras.iter().map(Pinhole::new).collect();
    let cam_pts = camera_points(rig, world);
    let nv = world.len();
    let (Some(px), Some(m)) = (out.as_slice_mut(), valid.as_slice_mut()) else {
        return Err(layout_error());
    };
    for_rows(px, m, w, par.is_rayon(), |r, row, mrow| {
        for col in 0..w {
            let i = r * w + col;
            let o = &mut row[col * CHANNELS..(col + 1) * CHANNELS];
            mrow[col] = false;
            o.fill(0.0);
            let (l, t) = (labels[i], map.tri[i]);
            if l == NO_LABEL || t == NO_TRIANGLE {
                continue;
            }
            let l = l as usize;
            let pts = &cam_pts[l * nv..(l + 1) * nv];
            let v = mesh.triangles[t as usize];
            let k = [pts[v[0] as usize], pts[v[1] as usize], pts[v[2] as usize]];
            let q = texel_camera_point(&k, map.bary[i]);
            if q[2] <= facecore::camera::MIN_DEPTH {
                continue;
            }
            let (x, y) = pins[l].project(q);
            o.copy_from_slice(&pixels[l].sample_clamped::<CHANNELS>(x, y));
            mrow[col] = true;
        }
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::visibility::{VisibilityConfig, compute_visibility, posed_vertices_into};
    use approx::assert_relative_eq;
    use facecore::nalgebra::{Point2, Vector3};
    use facecore::{Camera, Pose};

    /// A unit quad at z = 0 facing +z, UV = (x, y) mapped to [0, 1]².
    fn quad() -> TriMesh {
        let p = vec![
            Point3::new(-1.0, -1.0, 0.0),
            Point3::new(1.0, -1.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(-1.0, 1.0, 0.0),
        ];
        let uv = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.0, 1.0),
        ];
        TriMesh::new(
            p,
            uv,
            vec![[0, 1, 2], [0, 2, 3]],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .expect("mesh")
    }

    fn rig() -> Rig {
        let a = Camera::look_at(
            "a",
            120,
            100,
            Point3::new(0.3, 0.2, 4.0),
            Point3::origin(),
            Vector3::y(),
            0.9,
        )
        .expect("cam");
        let b = Camera::look_at(
            "b",
            100,
            90,
            Point3::new(-0.5, 0.0, 3.5),
            Point3::origin(),
            Vector3::y(),
            0.9,
        )
        .expect("cam");
        Rig::new(vec![a, b]).expect("rig")
    }

    /// An image whose colour is an affine function of the world point seen at each pixel (on
    /// the z = 0 plane): bilinear sampling reproduces it exactly, so the layer must equal the
    /// function of the texel's surface point.
    fn plane_image(cam: &Camera) -> Image {
        Image::from_shape_fn((cam.height, cam.width, 3), |(r, c, k)| {
            let d = cam.ray(&Point2::new(c as f64, r as f64));
            let s = -cam.centre.z / d.z;
            let x = cam.centre + d * s;
            (0.5 + 0.2 * x.x + 0.1 * x.y * (k as f64 + 1.0)) as f32
        })
    }

    /// The quad seen by [`rig`] at `pose`, in a `w × h` texel map, with [`plane_image`]s.
    fn posed<'a>(
        mesh: &'a TriMesh,
        map: &'a TexelMap,
        rig: &'a Rig,
        world: &'a [Point3<f64>],
    ) -> PosedMesh<'a> {
        PosedMesh {
            mesh,
            map,
            rig,
            world,
        }
    }

    struct Scene {
        mesh: TriMesh,
        rig: Rig,
        map: TexelMap,
        vis: Visibility,
        world: Vec<Point3<f64>>,
        images: Vec<Image>,
    }

    fn scene(w: usize, h: usize, pose: &Pose) -> Scene {
        let (mesh, rig) = (quad(), rig());
        let map = TexelMap::new(&mesh, w, h).expect("map");
        let vis = compute_visibility(&mesh, &rig, pose, &VisibilityConfig::default()).expect("vis");
        let (mut d, mut world) = (Vec::new(), Vec::new());
        posed_vertices_into(&mesh, pose, &mut d, &mut world);
        let images = rig.cameras.iter().map(plane_image).collect();
        Scene {
            mesh,
            rig,
            map,
            vis,
            world,
            images,
        }
    }

    #[test]
    fn layers_sample_the_surface_point_of_every_texel() {
        let Scene {
            mesh,
            rig,
            map,
            vis,
            world,
            images,
        } = scene(32, 32, &Pose::identity(0));
        let (mut layers, mut valid) = (Vec::new(), Vec::new());
        sample_layers_into(
            &posed(&mesh, &map, &rig, &world),
            &vis,
            &images,
            Par::Rayon,
            &mut layers,
            &mut valid,
        )
        .expect("layers");
        let mut checked = 0;
        for c in 0..2 {
            for r in 0..32 {
                for col in 0..32 {
                    let i = map.index(r, col);
                    assert_eq!(valid[c][[r, col]], map.tri[i] != NO_TRIANGLE);
                    if !valid[c][[r, col]] {
                        continue;
                    }
                    // Pixel-to-plane is a projective map, so bilinear sampling is only nearly
                    // exact: the colour's curvature over one pixel is tiny at this distance.
                    let (_, p) = texel_point(&mesh, &map, &world, i).expect("in chart");
                    for k in 0..3 {
                        let want = 0.5 + 0.2 * p.x + 0.1 * p.y * (k as f64 + 1.0);
                        assert_relative_eq!(
                            f64::from(layers[c][[r, col, k]]),
                            want,
                            epsilon = 2e-4
                        );
                    }
                    checked += 1;
                }
            }
        }
        assert!(checked > 1500);
        // The direct mosaic with every texel from camera 1 equals layer 1.
        let tri_labels = vec![1u16, 1];
        let mut labels = Vec::new();
        texel_labels_into(&map, &tri_labels, &mut labels);
        let (mut m, mut mv) = (Image::zeros((1, 1, 3)), Array2::from_elem((1, 1), false));
        sample_mosaic_into(
            &posed(&mesh, &map, &rig, &world),
            &images,
            &labels,
            Par::Rayon,
            &mut m,
            &mut mv,
        )
        .expect("mosaic");
        let mut from_layers = Image::zeros((1, 1, 3));
        mosaic_from_layers_into(&layers, &labels, &mut from_layers).expect("mosaic");
        assert_eq!(m, from_layers);
        assert_eq!(mv, valid[1]);
    }

    #[test]
    fn serial_and_parallel_layers_agree() {
        let pose = Pose::from_axis_angle(
            Vector3::new(0.1, -0.2, 0.05),
            Vector3::new(0.05, 0.0, 0.1),
            vec![],
        );
        let Scene {
            mesh,
            rig,
            map,
            vis,
            world,
            images,
        } = scene(40, 24, &pose);
        let (mut l1, mut v1, mut l2, mut v2) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        sample_layers_into(
            &posed(&mesh, &map, &rig, &world),
            &vis,
            &images,
            Par::Rayon,
            &mut l1,
            &mut v1,
        )
        .expect("parallel");
        sample_layers_into(
            &posed(&mesh, &map, &rig, &world),
            &vis,
            &images,
            Par::Seq,
            &mut l2,
            &mut v2,
        )
        .expect("serial");
        assert_eq!(l1, l2);
        assert_eq!(v1, v2);
        assert!(v1[0].iter().filter(|&&v| v).count() > 500);
        // The masks alone, in bands or serially, are the sampled layers' masks.
        let (mut m1, mut m2) = (Vec::new(), Vec::new());
        valid_masks_into(&posed(&mesh, &map, &rig, &world), &vis, Par::Rayon, &mut m1)
            .expect("parallel");
        valid_masks_into(&posed(&mesh, &map, &rig, &world), &vis, Par::Seq, &mut m2)
            .expect("serial");
        assert_eq!(m1, v1);
        assert_eq!(m2, v1);
    }

    #[test]
    fn sampling_into_tracked_buffers_equals_sampling_into_fresh_ones() {
        let Scene {
            mesh,
            rig,
            map,
            vis,
            world,
            images,
        } = scene(40, 24, &Pose::identity(0));
        let mut valid = Vec::new();
        valid_masks_into(
            &posed(&mesh, &map, &rig, &world),
            &vis,
            Par::Rayon,
            &mut valid,
        )
        .expect("masks");
        let (mut all, mut v) = (Vec::new(), Vec::new());
        sample_layers_into(
            &posed(&mesh, &map, &rig, &world),
            &vis,
            &images,
            Par::Rayon,
            &mut all,
            &mut v,
        )
        .expect("layers");
        let cm = crate::colour::ColourMatch::estimate(&all, &valid).expect("colour");
        let mapper = cm.mapper();
        // Three frames of different needs on the same buffers, each tracked by the last.
        let n = map.width * map.height;
        let needs: [Vec<u64>; 3] = [
            (0..n).map(|i| (i % 4) as u64).collect(),
            (0..n).map(|i| ((i / 7) % 3) as u64).collect(),
            (0..n).map(|i| u64::from(i % 5 == 0)).collect(),
        ];
        let (mut layers, mut matched) = (Vec::new(), Vec::new());
        let mut written: Option<&[u64]> = None;
        for need in &needs {
            sample_needed_into(
                &posed(&mesh, &map, &rig, &world),
                &images,
                &Needs {
                    valid: &valid,
                    need,
                    written,
                },
                Some((&mapper, &mut matched)),
                Par::Rayon,
                &mut layers,
            )
            .expect("tracked");
            let (mut l2, mut m2) = (Vec::new(), Vec::new());
            sample_needed_into(
                &posed(&mesh, &map, &rig, &world),
                &images,
                &Needs {
                    valid: &valid,
                    need,
                    written: None,
                },
                Some((&mapper, &mut m2)),
                Par::Rayon,
                &mut l2,
            )
            .expect("fresh");
            assert_eq!(layers, l2);
            assert_eq!(matched, m2);
            assert!(l2[0].iter().any(|&x| x > 0.0));
            written = Some(need);
        }
    }

    #[test]
    fn wrong_images_are_typed_errors() {
        let mesh = quad();
        let rig = rig();
        let map = TexelMap::new(&mesh, 8, 8).expect("map");
        let pose = Pose::identity(0);
        let vis =
            compute_visibility(&mesh, &rig, &pose, &VisibilityConfig::default()).expect("vis");
        let world = mesh.positions.clone();
        let (mut layers, mut valid) = (Vec::new(), Vec::new());
        let one = vec![Image::zeros((100, 120, 3))];
        assert!(matches!(
            sample_layers_into(
                &posed(&mesh, &map, &rig, &world),
                &vis,
                &one,
                Par::Rayon,
                &mut layers,
                &mut valid
            ),
            Err(TexError::ImageCount {
                expected: 2,
                found: 1
            })
        ));
        let wrong = vec![Image::zeros((100, 120, 3)), Image::zeros((10, 10, 3))];
        assert!(matches!(
            sample_layers_into(
                &posed(&mesh, &map, &rig, &world),
                &vis,
                &wrong,
                Par::Rayon,
                &mut layers,
                &mut valid
            ),
            Err(TexError::Shape(facecore::ShapeMismatch { what, expected: (100, 90, 3), found: (10, 10, 3) }))
                if what.contains(&rig.cameras[1].name)
        ));
        let grey = vec![Image::zeros((100, 120, 1)), Image::zeros((90, 100, 1))];
        assert!(matches!(
            sample_layers_into(
                &posed(&mesh, &map, &rig, &world),
                &vis,
                &grey,
                Par::Rayon,
                &mut layers,
                &mut valid
            ),
            Err(TexError::Shape(facecore::ShapeMismatch {
                expected: (120, 100, 3),
                found: (120, 100, 1),
                ..
            }))
        ));
    }
}
