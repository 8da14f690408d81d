//! One triangle rasterizer with a z-buffer for every stage.
//!
//! It returns, per pixel, the id of the nearest triangle, its perspective-correct barycentric
//! coordinates and its camera depth. It serves visibility (`facetex`), rendering the keyframe at
//! a pose (`facetrack`), UV-space texel maps ([`crate::texel_map`]) and free-viewpoint rendering
//! ([`crate::render`], whose textured shading is [`shade_textured_into`] here).
//!
//! Pixels are sampled at their centres, which sit at integer coordinates. A pixel is covered when
//! its centre lies inside the triangle or on an edge; the z-test (nearest wins, the first drawn on
//! ties) resolves shared edges. Triangles with a vertex at depth ≤ [`MIN_DEPTH`] are skipped
//! (no near-plane clipping: the head is always well in front of the cameras). Back faces — the
//! side from which a counter-clockwise-from-outside triangle appears clockwise — can be culled.

use nalgebra::Point3;

use crate::camera::{Camera, MIN_DEPTH};
use ndarray::ArrayView3;

use crate::image::{Image, sample_bilinear_clamped};
use crate::mesh::TriMesh;
use crate::par::{Par, for_rows};
use crate::texel_map::uv_to_texel;

/// The triangle id of a pixel that no triangle covers.
pub const NO_TRIANGLE: u32 = u32::MAX;

/// A projected vertex: pixel coordinates and camera depth.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScreenVertex {
    /// Column coordinate (pixel centres at integers).
    pub x: f64,
    /// Row coordinate (pixel centres at integers).
    pub y: f64,
    /// Camera depth `z > 0` (eq. 1), or a constant for orthographic use.
    pub z: f64,
}

/// Per-pixel output of the rasterizer, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RasterBuffer {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Nearest triangle per pixel, or [`NO_TRIANGLE`].
    pub tri: Vec<u32>,
    /// Perspective-correct barycentric coordinates of the pixel centre in its triangle.
    pub bary: Vec<[f32; 3]>,
    /// Camera depth of the surface at the pixel (`f32::INFINITY` where empty).
    pub depth: Vec<f32>,
}

impl RasterBuffer {
    /// An empty buffer of `width × height` pixels.
    #[must_use]
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        RasterBuffer {
            width,
            height,
            tri: vec![NO_TRIANGLE; n],
            bary: vec![[0.0; 3]; n],
            depth: vec![f32::INFINITY; n],
        }
    }

    /// Resets every pixel to empty (keeps the allocation).
    pub fn clear(&mut self) {
        self.tri.fill(NO_TRIANGLE);
        self.depth.fill(f32::INFINITY);
    }

    /// Resizes (and clears) the buffer.
    pub fn resize(&mut self, width: usize, height: usize) {
        let n = width * height;
        self.width = width;
        self.height = height;
        self.tri.resize(n, NO_TRIANGLE);
        self.bary.resize(n, [0.0; 3]);
        self.depth.resize(n, f32::INFINITY);
        self.clear();
    }

    /// Index of pixel `(row, col)`.
    #[inline]
    #[must_use]
    pub fn index(&self, row: usize, col: usize) -> usize {
        row * self.width + col
    }

    /// Rasterizes `tris` (indices into `verts`) into the buffer, keeping the nearest surface.
    /// Triangle ids are the indices into `tris`. With `cull_back`, triangles that appear
    /// clockwise on screen (their back side, for counter-clockwise-from-outside winding) are
    /// skipped.
    pub fn rasterize(&mut self, verts: &[ScreenVertex], tris: &[[u32; 3]], cull_back: bool) {
        for (id, t) in tris.iter().enumerate() {
            let a = verts[t[0] as usize];
            let b = verts[t[1] as usize];
            let c = verts[t[2] as usize];
            self.rasterize_triangle(id as u32, a, b, c, cull_back);
        }
    }

    /// Rasterizes one triangle with id `id`.
    #[inline]
    pub fn rasterize_triangle(
        &mut self,
        id: u32,
        a: ScreenVertex,
        b: ScreenVertex,
        c: ScreenVertex,
        cull_back: bool,
    ) {
        let (tri, bary, depth) = (&mut self.tri, &mut self.bary, &mut self.depth);
        walk_triangle(self.width, self.height, a, b, c, cull_back, |idx, s, q| {
            plot_nearest(id, idx, s, q, tri, bary, depth);
        });
    }

    /// [`RasterBuffer::rasterize`] with `par`: with [`Par::Rayon`] (and the `rayon` feature)
    /// bands of rows are rasterized in parallel, each band walking every triangle over its own
    /// rows. Each pixel sees the same triangles in the same order as in one pass, so the
    /// buffer is the same, bit for bit, whatever the thread count.
    pub fn rasterize_par(
        &mut self,
        verts: &[ScreenVertex],
        tris: &[[u32; 3]],
        cull_back: bool,
        par: Par,
    ) {
        let width = self.width;
        if !cfg!(feature = "rayon") || !par.is_rayon() || width == 0 || self.height < 2 {
            self.rasterize(verts, tris, cull_back);
            return;
        }
        let band_rows = self.height.div_ceil(RASTER_BANDS);
        let n = band_rows * width;
        let bands: Vec<Band<'_>> = self
            .tri
            .chunks_mut(n)
            .zip(self.bary.chunks_mut(n))
            .zip(self.depth.chunks_mut(n))
            .enumerate()
            .map(|(b, ((tri, bary), depth))| Band {
                first_row: b * band_rows,
                tri,
                bary,
                depth,
            })
            .collect();
        let band = |band: Band<'_>| {
            let rows = (band.first_row, band.first_row + band.tri.len() / width);
            let offset = rows.0 * width;
            for (id, t) in tris.iter().enumerate() {
                let (a, b, c) = (
                    verts[t[0] as usize],
                    verts[t[1] as usize],
                    verts[t[2] as usize],
                );
                walk_triangle_rows(width, rows, a, b, c, cull_back, |idx, s, q| {
                    plot_nearest(
                        id as u32,
                        idx - offset,
                        s,
                        q,
                        band.tri,
                        band.bary,
                        band.depth,
                    );
                });
            }
        };
        #[cfg(feature = "rayon")]
        {
            use rayon::prelude::*;
            bands.into_par_iter().for_each(band);
        }
        #[cfg(not(feature = "rayon"))]
        bands.into_iter().for_each(band);
    }

    /// Number of covered pixels.
    #[must_use]
    pub fn covered(&self) -> usize {
        self.tri.iter().filter(|&&t| t != NO_TRIANGLE).count()
    }
}

/// Row bands of [`RasterBuffer::rasterize_par`]: a few per core of a small machine, so one
/// band with most of the head does not leave a core idle for long.
const RASTER_BANDS: usize = 8;

/// The rows `first_row ..` of a [`RasterBuffer`] that one task of
/// [`RasterBuffer::rasterize_par`] owns.
struct Band<'a> {
    first_row: usize,
    tri: &'a mut [u32],
    bary: &'a mut [[f32; 3]],
    depth: &'a mut [f32],
}

/// The z-test and write of one plotted pixel (`s`, `q` as [`walk_triangle`] gives them).
#[inline(always)]
fn plot_nearest(
    id: u32,
    idx: usize,
    s: f64,
    q: [f64; 3],
    tri: &mut [u32],
    bary: &mut [[f32; 3]],
    depth: &mut [f32],
) {
    let is = 1.0 / s;
    let z = is as f32;
    if z < depth[idx] {
        depth[idx] = z;
        tri[idx] = id;
        bary[idx] = [(q[0] * is) as f32, (q[1] * is) as f32, (q[2] * is) as f32];
    }
}

/// The pixel walk of the rasterizer: for every pixel centre of a `width × height` image that
/// the triangle `a, b, c` covers (inside or on an edge), in row-major order, calls
/// `plot(index, s, q)` with `q_i = λ_i / z_i` (the barycentric coordinate over the vertex
/// depth) and `s = q_0 + q_1 + q_2`: the pixel's depth is `1 / s` and its perspective-correct
/// barycentrics are `q / s`. The caller does the depth test, so a depth-only buffer and
/// [`RasterBuffer`] share one walk.
///
/// Returns the pixel box `[row0, row1, col0, col1)` the walk visited, or `None` when the
/// triangle is skipped: a vertex at depth ≤ [`MIN_DEPTH`], zero or non-finite area, a back face
/// with `cull_back`, or no pixel centre inside the image.
#[inline]
pub fn walk_triangle(
    width: usize,
    height: usize,
    a: ScreenVertex,
    b: ScreenVertex,
    c: ScreenVertex,
    cull_back: bool,
    plot: impl FnMut(usize, f64, [f64; 3]),
) -> Option<[usize; 4]> {
    walk_triangle_rows(width, (0, height), a, b, c, cull_back, plot)
}

/// [`walk_triangle`] over the rows `rows.0 .. rows.1` of a `width`-wide image only (pixel
/// indices stay those of the whole image): the same pixels of those rows, in the same order.
#[inline]
fn walk_triangle_rows(
    width: usize,
    rows: (usize, usize),
    a: ScreenVertex,
    b: ScreenVertex,
    c: ScreenVertex,
    cull_back: bool,
    mut plot: impl FnMut(usize, f64, [f64; 3]),
) -> Option<[usize; 4]> {
    if rows.0 >= rows.1 {
        return None;
    }
    // Rows first: in a band, most triangles lie elsewhere, and two comparisons say so
    // (`ceil` and `floor` are library calls on the baseline x86-64 target).
    let (lo, hi) = (a.y.min(b.y).min(c.y), a.y.max(b.y).max(c.y));
    if hi < rows.0 as f64 || lo > (rows.1 - 1) as f64 {
        return None;
    }
    let ymin = lo.ceil().max(rows.0 as f64);
    let ymax = hi.floor().min((rows.1 - 1) as f64);
    if ymin
        .partial_cmp(&ymax)
        .is_none_or(|o| o == std::cmp::Ordering::Greater)
    {
        return None;
    }
    if a.z <= MIN_DEPTH || b.z <= MIN_DEPTH || c.z <= MIN_DEPTH {
        return None;
    }
    // Twice the signed area, y down: front faces (CCW from outside, seen from the camera)
    // come out negative.
    let area2 = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
    if !area2.is_finite() || area2 == 0.0 || (cull_back && area2 > 0.0) {
        return None;
    }
    let w = width as f64;
    let xmin = a.x.min(b.x).min(c.x).ceil().max(0.0);
    let xmax = a.x.max(b.x).max(c.x).floor().min(w - 1.0);
    if xmin > xmax {
        return None;
    }
    let inv_area = 1.0 / area2;
    // Edge functions e_i(p) with e_0 + e_1 + e_2 = 1 after normalisation: barycentric λ_i.
    // λ_0 is opposite a: edge (b, c).
    let e = |p: &ScreenVertex, q: &ScreenVertex, x: f64, y: f64| {
        (q.x - p.x) * (y - p.y) - (q.y - p.y) * (x - p.x)
    };
    let (iza, izb, izc) = (1.0 / a.z, 1.0 / b.z, 1.0 / c.z);
    let (x0, x1, y0, y1) = (xmin as usize, xmax as usize, ymin as usize, ymax as usize);
    // Per-column increments of the normalised edge functions.
    let d0 = -(c.y - b.y) * inv_area;
    let d1 = -(a.y - c.y) * inv_area;
    let d2 = -(b.y - a.y) * inv_area;
    const EPS: f64 = -1e-9;
    for row in y0..=y1 {
        let y = row as f64;
        let mut l0 = e(&b, &c, x0 as f64, y) * inv_area;
        let mut l1 = e(&c, &a, x0 as f64, y) * inv_area;
        let mut l2 = e(&a, &b, x0 as f64, y) * inv_area;
        let base = row * width;
        for col in x0..=x1 {
            if l0 >= EPS && l1 >= EPS && l2 >= EPS {
                let q = [l0 * iza, l1 * izb, l2 * izc];
                plot(base + col, q[0] + q[1] + q[2], q);
            }
            l0 += d0;
            l1 += d1;
            l2 += d2;
        }
    }
    Some([y0, y1 + 1, x0, x1 + 1])
}

/// Projects world points into a camera's pixel coordinates with their depth (eq. 1–2, through
/// the camera's lens distortion, so a camera view is rendered as captured), into `out`
/// (resized). Points behind the camera get `z ≤ 0` and are skipped by the rasterizer. With a
/// lens the triangles between the projected corners keep straight edges (see
/// [`crate::camera`]).
pub fn project_vertices(cam: &Camera, world: &[Point3<f64>], out: &mut Vec<ScreenVertex>) {
    out.clear();
    out.extend(world.iter().map(|p| {
        let q = cam.to_camera(p);
        if q.z > MIN_DEPTH {
            let u = cam.project_camera(&q);
            ScreenVertex {
                x: u.x,
                y: u.y,
                z: q.z,
            }
        } else {
            ScreenVertex {
                x: 0.0,
                y: 0.0,
                z: q.z,
            }
        }
    }));
}

/// Rasterizes world-space positions (the posed, deformed mesh) into one camera, culling back
/// faces: the visibility buffer of that view.
pub fn rasterize_view(
    cam: &Camera,
    world: &[Point3<f64>],
    tris: &[[u32; 3]],
    buf: &mut RasterBuffer,
    scratch: &mut Vec<ScreenVertex>,
) {
    if buf.width != cam.width || buf.height != cam.height {
        buf.resize(cam.width, cam.height);
    } else {
        buf.clear();
    }
    project_vertices(cam, world, scratch);
    buf.rasterize(scratch, tris, true);
}

/// Rasterizes the same world-space mesh into several cameras, in parallel with the `rayon`
/// feature (the result does not depend on the thread count).
///
/// # Panics
/// When `bufs` and `cams` differ in length.
pub fn rasterize_views(
    cams: &[Camera],
    world: &[Point3<f64>],
    tris: &[[u32; 3]],
    bufs: &mut [RasterBuffer],
) {
    assert_eq!(cams.len(), bufs.len(), "one buffer per camera");
    #[cfg(feature = "rayon")]
    {
        use rayon::prelude::*;
        bufs.par_iter_mut()
            .zip(cams.par_iter())
            .for_each(|(buf, cam)| {
                let mut scratch = Vec::with_capacity(world.len());
                rasterize_view(cam, world, tris, buf, &mut scratch);
            });
    }
    #[cfg(not(feature = "rayon"))]
    {
        let mut scratch = Vec::with_capacity(world.len());
        for (buf, cam) in bufs.iter_mut().zip(cams) {
            rasterize_view(cam, world, tris, buf, &mut scratch);
        }
    }
}

/// Interpolated texture coordinate `(u, v)` of a rasterized pixel of `mesh`.
#[inline(always)]
#[must_use]
pub fn pixel_uv(mesh: &TriMesh, tri: u32, bary: &[f32; 3]) -> (f64, f64) {
    let t = mesh.uv_triangles[tri as usize];
    let (a, b, c) = (
        mesh.uvs[t[0] as usize],
        mesh.uvs[t[1] as usize],
        mesh.uvs[t[2] as usize],
    );
    let (w0, w1, w2) = (f64::from(bary[0]), f64::from(bary[1]), f64::from(bary[2]));
    (
        w0 * a.x + w1 * b.x + w2 * c.x,
        w0 * a.y + w1 * b.y + w2 * c.y,
    )
}

/// The texture colour of pixel `index` of a rasterized view: `texture` sampled bilinearly at
/// the pixel's perspective-correct UV, into `out` (the texture's channel count). Returns
/// `false` and leaves `out` untouched when no triangle covers the pixel.
///
/// This is the one textured-shading rule of the crate: [`shade_textured_into`] (and through it
/// [`crate::render::Renderer`] and [`render_textured`]) applies it to every pixel.
///
/// # Panics
/// When `index` is outside the buffer or `out` is shorter than the texture's channel count.
#[inline]
pub fn sample_texture_at(
    mesh: &TriMesh,
    buf: &RasterBuffer,
    index: usize,
    texture: &ArrayView3<'_, f32>,
    out: &mut [f32],
) -> bool {
    let t = buf.tri[index];
    if t == NO_TRIANGLE {
        return false;
    }
    let (th, tw, _) = texture.dim();
    let (u, v) = pixel_uv(mesh, t, &buf.bary[index]);
    let (x, y) = uv_to_texel(u, v, tw, th);
    sample_bilinear_clamped(texture, x, y, out);
    true
}

/// The texels a textured shading reads: an `f32` image, or 8-bit texels (value / 255) such as
/// decoded PNG frames kept in memory, read without converting the whole texture.
#[derive(Debug, Clone, Copy)]
pub enum Texels<'a> {
    /// An `f32` texture (rows × columns × channels), any memory layout.
    F32(ArrayView3<'a, f32>),
    /// 8-bit texels, row-major and interleaved (`(row · width + column) · channels + channel`);
    /// texel value `b` reads as `f32::from(b) / 255.0`, the value of the same texel widened to
    /// an `f32` image first.
    U8 {
        /// The texels, `width · height · channels` of them.
        data: &'a [u8],
        /// Width in texels.
        width: usize,
        /// Height in texels.
        height: usize,
        /// Channels per texel.
        channels: usize,
    },
}

impl Texels<'_> {
    /// `(height, width, channels)`.
    #[must_use]
    pub fn dim(&self) -> (usize, usize, usize) {
        match self {
            Texels::F32(v) => v.dim(),
            Texels::U8 {
                width,
                height,
                channels,
                ..
            } => (*height, *width, *channels),
        }
    }

    /// The texels as an `f32` image (8-bit values widened to `b / 255`); an allocating
    /// convenience for tests and files, not for a frame loop.
    #[must_use]
    pub fn to_image(&self) -> Image {
        match self {
            Texels::F32(v) => v.to_owned(),
            Texels::U8 {
                data,
                width,
                height,
                channels,
            } => Image::from_shape_fn((*height, *width, *channels), |(r, c, k)| {
                data.get((r * width + c) * channels + k)
                    .map_or(0.0, |&b| f32::from(b) / 255.0)
            }),
        }
    }

    /// Whether the texels fill the stated size (always for an `f32` view).
    #[must_use]
    pub fn is_consistent(&self) -> bool {
        match self {
            Texels::F32(_) => true,
            Texels::U8 {
                data,
                width,
                height,
                channels,
            } => width
                .checked_mul(*height)
                .and_then(|n| n.checked_mul(*channels))
                .is_some_and(|n| n == data.len()),
        }
    }
}

/// Shades the covered pixels of a rasterized view with [`sample_texture_at`]'s rule into
/// `out`; pixels no triangle covers are left as they are, so fill the background first (a
/// colour, an image: see [`crate::render::Background`]).
///
/// `out` may have another channel count than the texture: output channel `k` takes texture
/// channel `min(k, channels − 1)`, so a grey texture shades every channel and the alpha of
/// an RGBA texture is dropped from an RGB output.
///
/// # Panics
/// When `out` is not `buf.height × buf.width` or `texture` has no channel (a broken contract;
/// [`crate::render::Renderer`] validates its inputs and returns errors instead).
pub fn shade_textured_into(mesh: &TriMesh, buf: &RasterBuffer, texture: &Image, out: &mut Image) {
    shade_texels_into(mesh, buf, Texels::F32(texture.view()), out);
}

/// [`shade_textured_into`] from any [`Texels`]: the same pixels, bit for bit, whether a
/// texture is given as 8-bit texels or widened to `f32` first. Rows are shaded in parallel
/// with the `rayon` feature (each pixel on its own: the result does not depend on the thread
/// count).
///
/// # Panics
/// As [`shade_textured_into`]; when 8-bit texels do not fill their stated size.
pub fn shade_texels_into(mesh: &TriMesh, buf: &RasterBuffer, texture: Texels<'_>, out: &mut Image) {
    shade_texels_par(mesh, buf, texture, out, Par::Rayon);
}

/// [`shade_texels_into`] with the rows shaded as `par` says (the same pixels either way).
///
/// # Panics
/// As [`shade_texels_into`].
pub fn shade_texels_par(
    mesh: &TriMesh,
    buf: &RasterBuffer,
    texture: Texels<'_>,
    out: &mut Image,
    par: Par,
) {
    let (h, w, _) = out.dim();
    assert_eq!((h, w), (buf.height, buf.width), "output image size");
    let (th, tw, tch) = texture.dim();
    assert!(tch > 0 && th > 0 && tw > 0, "the texture has no texel");
    assert!(
        texture.is_consistent(),
        "8-bit texels do not fill their size"
    );
    if out.as_slice_mut().is_none() {
        *out = out.as_standard_layout().into_owned();
    }
    let size = (tw, th, tch);
    match texture {
        Texels::U8 { data, .. } => shade_rows(mesh, buf, data, size, out, par),
        Texels::F32(v) => match v.as_slice() {
            Some(data) => shade_rows(mesh, buf, data, size, out, par),
            None => {
                let owned = v.as_standard_layout();
                let data = owned.as_slice().unwrap_or(&[]);
                shade_rows(mesh, buf, data, size, out, par);
            }
        },
    }
}

/// `b / 255` for every 8-bit value `b`: what an 8-bit texel reads as ([`Texels::U8`]), looked
/// up instead of divided per sample (the same bits: the table holds the quotients).
const U8_VALUES: [f32; 256] = {
    let mut t = [0.0f32; 256];
    let mut b = 0;
    while b < 256 {
        t[b] = b as f32 / 255.0;
        b += 1;
    }
    t
};

/// A texel type the shading reads.
trait TexelValue: Copy + Send + Sync {
    /// The texel's value as an `f32` texture would hold it.
    fn value(self) -> f32;
}

impl TexelValue for f32 {
    #[inline(always)]
    fn value(self) -> f32 {
        self
    }
}

impl TexelValue for u8 {
    #[inline(always)]
    fn value(self) -> f32 {
        U8_VALUES[usize::from(self)]
    }
}

/// The kernel of [`shade_texels_into`]: `texels` row-major interleaved of size
/// `(width, height, channels)`, `out` in standard layout; the renderer's 3-channel output of
/// 1-, 3- and 4-channel textures has its own copy with the channel counts fixed.
fn shade_rows<T: TexelValue>(
    mesh: &TriMesh,
    buf: &RasterBuffer,
    texels: &[T],
    size: (usize, usize, usize),
    out: &mut Image,
    par: Par,
) {
    let (tw, th, _) = size;
    match (out.dim().2, size.2) {
        (3, 3) => shade_rows_n(mesh, buf, texels, (tw, th, 3), out, par, 3),
        (3, 4) => shade_rows_n(mesh, buf, texels, (tw, th, 4), out, par, 3),
        (3, 1) => shade_rows_n(mesh, buf, texels, (tw, th, 1), out, par, 3),
        (och, _) => shade_rows_n(mesh, buf, texels, size, out, par, och),
    }
}

/// The per-pixel rule of [`sample_texture_at`] up to the texel cell: the pixel's
/// perspective-correct UV, its texel coordinates, clamped, and the bilinear cell
/// (`image::bilinear_cell`) as the four texel offsets and the fractions `fx, fy`: the same
/// operations in the same order.
#[inline(always)]
fn shading_cell(
    mesh: &TriMesh,
    t: u32,
    bary: &[f32; 3],
    (tw, th, tch): (usize, usize, usize),
) -> ([usize; 4], f32, f32) {
    let (u, v) = pixel_uv(mesh, t, bary);
    let (x, y) = uv_to_texel(u, v, tw, th);
    let x = x.clamp(0.0, (tw - 1) as f64);
    let y = y.clamp(0.0, (th - 1) as f64);
    let (x0, y0, x1, y1, fx, fy) = crate::image::bilinear_cell(x, y, tw, th);
    (
        [
            (y0 * tw + x0) * tch,
            (y0 * tw + x1) * tch,
            (y1 * tw + x0) * tch,
            (y1 * tw + x1) * tch,
        ],
        fx,
        fy,
    )
}

/// The bilinear interpolation of channel `c` of the cell `i` (the order of
/// `image::sample_bilinear`).
#[inline(always)]
fn shade_channel<T: TexelValue>(texels: &[T], i: &[usize; 4], c: usize, fx: f32, fy: f32) -> f32 {
    let a = texels[i[0] + c].value();
    let b = texels[i[1] + c].value();
    let cc = texels[i[2] + c].value();
    let d = texels[i[3] + c].value();
    let top = a + (b - a) * fx;
    let bot = cc + (d - cc) * fx;
    top + (bot - top) * fy
}

/// [`shade_rows`] for `och` output and `size.2` texture channels: inlined into each arm of
/// `shade_rows`' match, so the renderer's channel counts are constants there.
#[inline(always)]
fn shade_rows_n<T: TexelValue>(
    mesh: &TriMesh,
    buf: &RasterBuffer,
    texels: &[T],
    size: (usize, usize, usize),
    out: &mut Image,
    par: Par,
    och: usize,
) {
    let w = out.dim().1;
    let tch = size.2;
    let Some(px) = out.as_slice_mut() else {
        return;
    };
    for_rows(par, px, w * och, |row, line| {
        let base = row * w;
        for (col, o) in line.chunks_exact_mut(och).enumerate() {
            let idx = base + col;
            let t = buf.tri[idx];
            if t == NO_TRIANGLE {
                continue;
            }
            let (i, fx, fy) = shading_cell(mesh, t, &buf.bary[idx], size);
            for (k, o) in o.iter_mut().enumerate() {
                *o = shade_channel(texels, &i, k.min(tch - 1), fx, fy);
            }
        }
    });
}

/// Renders a textured mesh whose world-space vertex positions are `world` from `cam`:
/// perspective-correct texture sampling, back faces culled, `background` elsewhere; the
/// output has the texture's channel count. A thin allocating wrapper of
/// [`shade_textured_into`]; [`crate::render::Renderer`] is the validating, buffer-reusing
/// renderer with views in bounding radii.
///
/// # Panics
/// When `background` is shorter than the texture's channel count.
#[must_use]
pub fn render_textured(
    cam: &Camera,
    mesh: &TriMesh,
    world: &[Point3<f64>],
    texture: &Image,
    background: &[f32],
) -> Image {
    let mut buf = RasterBuffer::new(cam.width, cam.height);
    let mut scratch = Vec::new();
    rasterize_view(cam, world, &mesh.triangles, &mut buf, &mut scratch);
    let ch = texture.shape()[2];
    let mut out = Image::from_shape_fn((cam.height, cam.width, ch), |(_, _, k)| background[k]);
    shade_textured_into(mesh, &buf, texture, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every 8-bit value reads as its quotient by 255, the value a widened texture holds.
    #[test]
    fn eight_bit_texels_read_as_their_quotient_by_255() {
        for b in 0..=255u8 {
            assert_eq!(b.value().to_bits(), (f32::from(b) / 255.0).to_bits(), "{b}");
        }
    }
}
