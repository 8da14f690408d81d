//! Free-viewpoint rendering of a textured, posed head: the last stage of the pipeline.
//!
//! A [`View`] places a virtual camera around the head by yaw, pitch and distance. **The
//! distance is in units of the mesh's bounding radius** ([`TriMesh::bounding_sphere`]), not in
//! world units, so a mesh in metres, centimetres or millimetres renders the same picture with
//! the same view. The camera looks at the centre of the bounding sphere (the pivot of the pose's
//! rotation, [`TriMesh::centre`]) and turns with the head: yaw and pitch are measured in the
//! head's own frame, yaw 0 and pitch 0 looking at the face along the model's `+z` axis, the
//! model's `+y` up.
//!
//! [`Renderer`] rasterizes the posed, deformed mesh (eq. 3: `X = R (v + Σ λ_k b_k) + t`) with
//! [`crate::raster`] and shades it with the rasterizer's one textured-shading function
//! ([`crate::raster::shade_textured_into`]: perspective-correct UVs, bilinear texture samples)
//! over a [`Background`]. It keeps its buffers between frames.
//!
//! ```
//! use facecore::render::{RenderOptions, Renderer, View};
//! use facecore::{Pose, TriMesh};
//! use facecore::nalgebra::{Point2, Point3};
//! // A unit square facing +z, and a texture.
//! let mesh = TriMesh::new(
//!     vec![Point3::new(-1.0, -1.0, 0.0), Point3::new(1.0, -1.0, 0.0),
//!          Point3::new(1.0, 1.0, 0.0), Point3::new(-1.0, 1.0, 0.0)],
//!     vec![Point2::new(0.0, 0.0), Point2::new(1.0, 0.0), Point2::new(1.0, 1.0), Point2::new(0.0, 1.0)],
//!     vec![[0, 1, 2], [0, 2, 3]],
//!     vec![[0, 1, 2], [0, 2, 3]],
//! )?;
//! let texture = facecore::Image::from_elem((8, 8, 3), 0.5);
//! let opts = RenderOptions { width: 64, height: 48, ..RenderOptions::default() };
//! let img = Renderer::new().render(&mesh, &Pose::identity(0), &View::front(), &texture, &opts)?;
//! assert_eq!(img.dim(), (48, 64, 3));
//! assert!((img[[24, 32, 0]] - 0.5).abs() < 1e-6);
//! // A view inside the head is refused before anything is drawn.
//! assert!(View::parse("0,0,0.5").is_err());
//! # Ok::<(), facecore::CoreError>(())
//! ```

pub mod orbit;

pub use orbit::OrbitView;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::{CoreError, Result};
use crate::footprint::TexelFootprint;
use crate::image::Image;
use crate::mesh::{BoundingSphere, TriMesh};
use crate::par::Par;
use crate::pose::Pose;
use crate::raster::{RasterBuffer, ScreenVertex, Texels, project_vertices, shade_texels_par};

/// The largest render width or height accepted, pixels (a 16384² RGB `f32` image is 3 GiB).
pub const MAX_RENDER_SIZE: usize = 16384;

/// The horizontal field of view of [`RenderOptions::default`], degrees (a portrait lens).
pub const DEFAULT_FOV_DEG: f64 = 35.0;

/// The nearest accepted view distance, bounding radii: a camera at or inside the bounding
/// sphere would sit inside the head. Any distance above it keeps every vertex in front of
/// the camera.
pub const MIN_DISTANCE: f64 = 1.0;

/// The farthest accepted view distance, bounding radii: at 1000 radii the head covers about
/// two pixels of a 480-pixel-wide render at the default field of view.
pub const MAX_DISTANCE: f64 = 1000.0;

/// The steepest accepted pitch, degrees: at ±90° the head's up axis is the viewing direction
/// and the camera's roll is undefined.
pub const MAX_PITCH_DEG: f64 = 89.0;

/// The background colour of [`RenderOptions::default`]: a dark blue-grey.
pub const DEFAULT_BACKGROUND: [f32; 3] = [0.08, 0.09, 0.11];

/// Where the virtual camera is, relative to the head.
///
/// The distance is in **bounding radii** of the mesh (see the module docs), so a view means the
/// same framing whatever the mesh's world unit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct View {
    /// Rotation about the head's vertical (`+y`) axis, degrees; 0 looks at the face, positive
    /// moves the camera towards the head's `+x` side.
    pub yaw_deg: f64,
    /// Elevation, degrees; positive looks from above. Within ±[`MAX_PITCH_DEG`].
    pub pitch_deg: f64,
    /// Distance of the camera from the centre of the mesh's bounding sphere, in bounding radii;
    /// within ([`MIN_DISTANCE`], [`MAX_DISTANCE`]].
    pub distance: f64,
}

impl View {
    /// The distance of [`View::front`], bounding radii.
    ///
    /// Derived from the framing of the synthetic head the examples used before distances were
    /// relative: a front view from 0.45 m. The synthetic head's bounding radius is 0.1261 m
    /// (a test in this module measures it, at two tessellations), and 0.45 / 0.1261 = 3.569, so
    /// 3.57 radii put the camera 0.450 m from that head, as before.
    pub const FRONT_DISTANCE: f64 = 3.57;

    /// The distance of [`View::orbit`], bounding radii.
    ///
    /// Derived like [`View::FRONT_DISTANCE`] from the former 0.55 m orbit of the synthetic
    /// head: 0.55 / 0.1261 = 4.363, rounded to 4.36 radii (0.550 m on that head).
    pub const ORBIT_DISTANCE: f64 = 4.36;

    /// The pitch amplitude of [`View::orbit`], degrees.
    pub const ORBIT_PITCH_DEG: f64 = 8.0;

    /// The frontal view: yaw 0, pitch 0, [`View::FRONT_DISTANCE`] radii.
    #[must_use]
    pub fn front() -> View {
        View {
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            distance: Self::FRONT_DISTANCE,
        }
    }

    /// The orbit view at phase `t` (one period per unit of `t`): the yaw swings from 0 to
    /// +`amplitude_deg`, back through 0 to −`amplitude_deg` and back to 0, while the pitch
    /// nods twice by ±[`View::ORBIT_PITCH_DEG`], at [`View::ORBIT_DISTANCE`] radii.
    #[must_use]
    pub fn orbit(t: f64, amplitude_deg: f64) -> View {
        let a = (std::f64::consts::TAU * t).sin();
        let b = (2.0 * std::f64::consts::TAU * t).sin();
        View {
            yaw_deg: amplitude_deg * a,
            pitch_deg: Self::ORBIT_PITCH_DEG * b,
            distance: Self::ORBIT_DISTANCE,
        }
    }

    /// Parses `yaw,pitch,distance` (degrees, degrees, bounding radii), e.g. `20,5,3.2`, and
    /// validates it ([`View::validate`]).
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] (`view`) when the text is not three numbers separated by
    /// commas, or the view is not valid.
    pub fn parse(s: &str) -> Result<View> {
        let bad = |message: String| CoreError::InvalidParameter {
            name: "view",
            message,
        };
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| {
                bad(format!(
                    "'{s}': expected three numbers yaw,pitch,distance (degrees, degrees, \
                     bounding radii), e.g. 20,5,3.2"
                ))
            })?;
        let [yaw_deg, pitch_deg, distance] = v[..] else {
            return Err(bad(format!(
                "'{s}': expected three numbers yaw,pitch,distance, found {}",
                v.len()
            )));
        };
        let view = View {
            yaw_deg,
            pitch_deg,
            distance,
        };
        view.validate()?;
        Ok(view)
    }

    /// Checks the view: finite yaw, pitch within ±[`MAX_PITCH_DEG`], distance within
    /// ([`MIN_DISTANCE`], [`MAX_DISTANCE`]] radii.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] (`view`) saying which value is wrong and its range.
    pub fn validate(&self) -> Result<()> {
        let bad = |message: String| {
            Err(CoreError::InvalidParameter {
                name: "view",
                message,
            })
        };
        if !self.yaw_deg.is_finite() {
            return bad(format!("yaw {} must be a finite angle", self.yaw_deg));
        }
        if self.pitch_deg.is_nan() || self.pitch_deg.abs() > MAX_PITCH_DEG {
            return bad(format!(
                "pitch {}° must lie within ±{MAX_PITCH_DEG}° (at ±90° the camera's roll is \
                 undefined)",
                self.pitch_deg
            ));
        }
        if self.distance.is_nan() || self.distance <= MIN_DISTANCE {
            return bad(format!(
                "distance {} is at or inside the head: it is measured in bounding radii of the \
                 mesh, use more than {MIN_DISTANCE} (e.g. {} for a portrait)",
                self.distance,
                Self::FRONT_DISTANCE
            ));
        }
        if self.distance > MAX_DISTANCE {
            return bad(format!(
                "distance {} bounding radii is too far (at most {MAX_DISTANCE}; the head would \
                 cover a few pixels)",
                self.distance
            ));
        }
        Ok(())
    }

    /// The unit direction from the head centre to the camera, in the head's model frame.
    #[must_use]
    pub fn direction(&self) -> Vector3<f64> {
        let (yaw, pitch) = (self.yaw_deg.to_radians(), self.pitch_deg.to_radians());
        Vector3::new(
            yaw.sin() * pitch.cos(),
            pitch.sin(),
            yaw.cos() * pitch.cos(),
        )
    }

    /// The camera of this view around a head of bounding sphere `sphere` (model coordinates)
    /// posed by `pose`: it looks at the posed sphere centre from `distance × radius` along
    /// [`View::direction`] turned by the pose's rotation, the head's `+y` up, with a horizontal
    /// field of view of `fov_deg` degrees and a `width × height` image.
    ///
    /// The picture depends on the mesh's shape only, not on its world unit: scaling the mesh
    /// and the pose's translation scales the camera's centre alike and leaves every projected
    /// point where it was.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] for an invalid view, a field of view outside (0°, 180°)
    /// or a size of 0 or above [`MAX_RENDER_SIZE`]; [`CoreError::InvalidMesh`] when the sphere
    /// has no positive finite radius; [`CoreError::InvalidPose`] for a non-finite or improper
    /// pose.
    pub fn camera(
        &self,
        sphere: &BoundingSphere,
        pose: &Pose,
        width: usize,
        height: usize,
        fov_deg: f64,
    ) -> Result<Camera> {
        self.validate()?;
        check_render_size(width, height)?;
        check_fov(fov_deg)?;
        if !(sphere.radius > 0.0 && sphere.radius.is_finite()) {
            return Err(CoreError::InvalidMesh {
                message: format!(
                    "its bounding radius is {}: a mesh of positive finite size is needed to \
                     place a view",
                    sphere.radius
                ),
            });
        }
        pose.validate(pose.blend.len())?;
        let target = pose.transform(&sphere.centre);
        let dir = pose.rotation * self.direction();
        let up = pose.rotation * Vector3::y();
        Camera::look_at(
            "view",
            width,
            height,
            target + dir * (self.distance * sphere.radius),
            target,
            up,
            fov_deg.to_radians(),
        )
    }
}

impl Default for View {
    /// [`View::front`].
    fn default() -> Self {
        View::front()
    }
}

/// What lies behind the head.
#[derive(Debug, Clone, PartialEq)]
pub enum Background {
    /// A flat colour (RGB, `[0, 1]`).
    Colour([f32; 3]),
    /// An image of the render's size, 1 channel (grey) or 3 or more (the first three are
    /// used).
    Image(Image),
}

impl Default for Background {
    /// [`DEFAULT_BACKGROUND`].
    fn default() -> Self {
        Background::Colour(DEFAULT_BACKGROUND)
    }
}

impl Background {
    /// Checks that the background fits a `width × height` render.
    ///
    /// # Errors
    /// [`CoreError::Shape`] for an image of another size, [`CoreError::InvalidParameter`]
    /// for an image without channels or a non-finite colour.
    pub fn check(&self, width: usize, height: usize) -> Result<()> {
        match self {
            Background::Colour(c) => {
                if c.iter().all(|v| v.is_finite()) {
                    Ok(())
                } else {
                    Err(CoreError::InvalidParameter {
                        name: "background",
                        message: format!("colour {c:?} is not finite"),
                    })
                }
            }
            Background::Image(img) => {
                let found = crate::image::shape(&img.view());
                crate::ShapeMismatch::check("background image", (width, height, found.2), found)?;
                if img.shape()[2] == 0 {
                    return Err(CoreError::InvalidParameter {
                        name: "background",
                        message: "the background image has no channel".into(),
                    });
                }
                Ok(())
            }
        }
    }

    /// Fills `out` (3 channels or more) with the background. The caller has checked the size
    /// ([`Background::check`]).
    fn fill(&self, out: &mut Image) {
        let (_, _, och) = out.dim();
        match (self, out.as_slice_mut()) {
            (Background::Colour(col), Some(px)) if och > 0 => {
                for p in px.chunks_exact_mut(och) {
                    for (k, v) in p.iter_mut().enumerate() {
                        *v = col[k.min(2)];
                    }
                }
            }
            (Background::Colour(col), _) => {
                for ((_, _, k), v) in out.indexed_iter_mut() {
                    *v = col[k.min(2)];
                }
            }
            (Background::Image(img), _) => {
                let ch = img.shape()[2];
                for ((r, c, k), v) in out.indexed_iter_mut() {
                    *v = img[[r, c, k.min(2).min(ch - 1)]];
                }
            }
        }
    }
}

/// The picture of a render: size, field of view, background.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Width in pixels, 1 to [`MAX_RENDER_SIZE`].
    pub width: usize,
    /// Height in pixels, 1 to [`MAX_RENDER_SIZE`].
    pub height: usize,
    /// Horizontal field of view, degrees, in (0, 180).
    pub fov_deg: f64,
    /// What lies behind the head.
    pub background: Background,
}

impl Default for RenderOptions {
    /// 480 × 480 pixels, [`DEFAULT_FOV_DEG`], [`DEFAULT_BACKGROUND`].
    fn default() -> Self {
        RenderOptions {
            width: 480,
            height: 480,
            fov_deg: DEFAULT_FOV_DEG,
            background: Background::default(),
        }
    }
}

/// Checks a render size: each side from 1 to [`MAX_RENDER_SIZE`].
///
/// # Errors
/// [`CoreError::InvalidParameter`] (`render size`) naming the size and the bound.
pub fn check_render_size(width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 || width > MAX_RENDER_SIZE || height > MAX_RENDER_SIZE {
        return Err(CoreError::InvalidParameter {
            name: "render size",
            message: format!(
                "{width}×{height}: each side must be from 1 to {MAX_RENDER_SIZE} pixels"
            ),
        });
    }
    Ok(())
}

fn check_fov(fov_deg: f64) -> Result<()> {
    if fov_deg > 0.0 && fov_deg < 180.0 {
        Ok(())
    } else {
        Err(CoreError::InvalidParameter {
            name: "field of view",
            message: format!("{fov_deg}° must lie strictly between 0° and 180°"),
        })
    }
}

fn check_texture(texture: &Texels<'_>) -> Result<()> {
    let (h, w, ch) = texture.dim();
    if h == 0 || w == 0 || ch == 0 {
        return Err(CoreError::InvalidParameter {
            name: "texture",
            message: format!("the texture is {w}×{h} with {ch} channels; it needs pixels"),
        });
    }
    if !texture.is_consistent() {
        return Err(CoreError::InvalidParameter {
            name: "texture",
            message: format!(
                "8-bit texels of {w}×{h} with {ch} channels need {} bytes: give one byte per \
                 texel and channel",
                w * h * ch
            ),
        });
    }
    Ok(())
}

/// Renders textured meshes, keeping its raster and vertex buffers between calls (one per
/// thread; it is cheap to create). It rasterizes and shades in parallel bands of rows
/// ([`Par::Rayon`], the default; [`Renderer::with_par`]); a picture is the same, bit for bit,
/// whatever the thread count.
#[derive(Debug, Clone)]
pub struct Renderer {
    buf: RasterBuffer,
    screen: Vec<ScreenVertex>,
    model: Vec<Point3<f64>>,
    world: Vec<Point3<f64>>,
    par: Par,
    /// The triangle count of the mesh last rasterized, if any.
    rasterized: Option<usize>,
}

impl Default for Renderer {
    fn default() -> Self {
        Renderer::new()
    }
}

impl Renderer {
    /// A renderer with empty buffers (they grow on the first render).
    #[must_use]
    pub fn new() -> Self {
        Renderer {
            buf: RasterBuffer::new(0, 0),
            screen: Vec::new(),
            model: Vec::new(),
            world: Vec::new(),
            par: Par::default(),
            rasterized: None,
        }
    }

    /// This renderer with its rasterizing and shading run as `par` says.
    #[must_use]
    pub fn with_par(mut self, par: Par) -> Self {
        self.par = par;
        self
    }

    /// Renders `mesh` deformed by the pose's blendshape weights and placed by its rotation and
    /// translation (eq. 3), seen from `view`, into `out` (RGB, `opts.height × opts.width`;
    /// reallocated only when its shape differs).
    ///
    /// Everything is validated before `out` is touched.
    ///
    /// # Errors
    /// As [`View::camera`]; [`CoreError::InvalidPose`] when the pose has more weights than the
    /// mesh has blendshapes (fewer count as 0); as [`Renderer::render_camera_into`].
    pub fn render_into(
        &mut self,
        mesh: &TriMesh,
        pose: &Pose,
        view: &View,
        texture: &Image,
        opts: &RenderOptions,
        out: &mut Image,
    ) -> Result<()> {
        self.render_texels_into(mesh, pose, view, Texels::F32(texture.view()), opts, out)
    }

    /// [`Renderer::render_into`] from any [`Texels`], e.g. 8-bit frames kept in memory, read
    /// texel by texel where the view needs them (no `f32` copy of the whole texture): the same
    /// picture, bit for bit, as rendering the texture widened to `f32`.
    ///
    /// # Errors
    /// As [`Renderer::render_into`]; [`CoreError::InvalidParameter`] for 8-bit texels that do
    /// not fill their stated size.
    pub fn render_texels_into(
        &mut self,
        mesh: &TriMesh,
        pose: &Pose,
        view: &View,
        texture: Texels<'_>,
        opts: &RenderOptions,
        out: &mut Image,
    ) -> Result<()> {
        self.rasterize(mesh, pose, view, opts)?;
        self.shade_into(mesh, texture, &opts.background, out)
    }

    /// The first half of [`Renderer::render_texels_into`]: rasterizes `mesh` at `pose` seen
    /// from `view` into the renderer's buffer, so that [`Renderer::footprint_into`] can say
    /// which texels the view reads before the texture is made, and [`Renderer::shade_into`]
    /// shades it.
    ///
    /// # Errors
    /// As [`Renderer::render_into`], but for the texture and background, which
    /// [`Renderer::shade_into`] checks.
    pub fn rasterize(
        &mut self,
        mesh: &TriMesh,
        pose: &Pose,
        view: &View,
        opts: &RenderOptions,
    ) -> Result<()> {
        self.rasterized = None;
        if pose.blend.len() > mesh.blendshapes.len() {
            return Err(CoreError::InvalidPose {
                message: format!(
                    "{} blendshape weights for a mesh with {} blendshapes",
                    pose.blend.len(),
                    mesh.blendshapes.len()
                ),
            });
        }
        let cam = view.camera(
            &mesh.bounding_sphere(),
            pose,
            opts.width,
            opts.height,
            opts.fov_deg,
        )?;
        let mut world = std::mem::take(&mut self.world);
        mesh.deformed_into(&pose.blend, &mut self.model);
        world.clear();
        world.extend(self.model.iter().map(|p| pose.transform(p)));
        let r = self.rasterize_camera(&cam, mesh, &world);
        self.world = world;
        r
    }

    /// The tiles of `out`'s texture size that shading the last rasterized view reads
    /// ([`crate::footprint`]): `out` is cleared and marked.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] when nothing was rasterized, or with a mesh of another
    /// triangle count than `mesh`.
    pub fn footprint_into(&self, mesh: &TriMesh, out: &mut TexelFootprint) -> Result<()> {
        self.check_rasterized(mesh)?;
        out.clear();
        let (tw, th) = out.size();
        let mut shown = vec![false; mesh.triangles.len()];
        for &t in &self.buf.tri {
            if let Some(s) = shown.get_mut(t as usize) {
                *s = true;
            }
        }
        let texel = |i: u32| {
            let uv = mesh.uvs[i as usize];
            let (x, y) = crate::texel_map::uv_to_texel(uv.x, uv.y, tw, th);
            // Clamped as the shading clamps; `as` truncates the non-negative value (the floor).
            (
                x.clamp(0.0, (tw - 1) as f64) as usize,
                y.clamp(0.0, (th - 1) as f64) as usize,
            )
        };
        for (t, _) in shown.iter().enumerate().filter(|(_, s)| **s) {
            let [a, b, c] = mesh.uv_triangles[t].map(texel);
            // The bilinear cell of a point in the triangle spans its floor and the next texel;
            // one texel of margin each way covers the barycentric tolerance of the walk.
            out.mark(
                a.0.min(b.0).min(c.0).saturating_sub(1),
                a.1.min(b.1).min(c.1).saturating_sub(1),
                a.0.max(b.0).max(c.0) + 2,
                a.1.max(b.1).max(c.1) + 2,
            );
        }
        Ok(())
    }

    /// The second half of [`Renderer::render_texels_into`]: shades the last rasterized view
    /// from `texture` over `background` into `out` (RGB, the view's size; reallocated only when
    /// its shape differs). Texels outside [`Renderer::footprint_into`]'s footprint are not read.
    ///
    /// # Errors
    /// As [`Renderer::footprint_into`]; [`CoreError::InvalidParameter`] for an empty texture
    /// or 8-bit texels that do not fill their stated size; as [`Background::check`].
    pub fn shade_into(
        &self,
        mesh: &TriMesh,
        texture: Texels<'_>,
        background: &Background,
        out: &mut Image,
    ) -> Result<()> {
        self.check_rasterized(mesh)?;
        check_texture(&texture)?;
        let (w, h) = (self.buf.width, self.buf.height);
        background.check(w, h)?;
        if out.dim() != (h, w, 3) {
            *out = Image::zeros((h, w, 3));
        }
        background.fill(out);
        shade_texels_par(mesh, &self.buf, texture, out, self.par);
        Ok(())
    }

    fn check_rasterized(&self, mesh: &TriMesh) -> Result<()> {
        match self.rasterized {
            Some(n) if n == mesh.triangles.len() => Ok(()),
            Some(n) => Err(CoreError::InvalidParameter {
                name: "mesh",
                message: format!(
                    "the view was rasterized from a mesh of {n} triangles, this one has {}: \
                     pass the mesh given to `rasterize`",
                    mesh.triangles.len()
                ),
            }),
            None => Err(CoreError::InvalidParameter {
                name: "renderer",
                message: "nothing is rasterized yet: call `rasterize` first".into(),
            }),
        }
    }

    /// Allocating twin of [`Renderer::render_into`].
    ///
    /// # Errors
    /// As [`Renderer::render_into`].
    pub fn render(
        &mut self,
        mesh: &TriMesh,
        pose: &Pose,
        view: &View,
        texture: &Image,
        opts: &RenderOptions,
    ) -> Result<Image> {
        let mut out = Image::zeros((0, 0, 3));
        self.render_into(mesh, pose, view, texture, opts, &mut out)?;
        Ok(out)
    }

    /// Renders `mesh` with world-space vertex positions `world` from any camera `cam` into
    /// `out` (RGB, the camera's size; reallocated only when its shape differs): back faces
    /// culled, the texture sampled perspective-correctly and bilinearly
    /// ([`crate::raster::shade_textured_into`]), `background` where no triangle is.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] for a camera size of 0 or above [`MAX_RENDER_SIZE`],
    /// an empty texture, or a `world` of another length than the mesh's positions; as
    /// [`Background::check`].
    pub fn render_camera_into(
        &mut self,
        cam: &Camera,
        mesh: &TriMesh,
        world: &[Point3<f64>],
        texture: &Image,
        background: &Background,
        out: &mut Image,
    ) -> Result<()> {
        self.render_camera_texels_into(
            cam,
            mesh,
            world,
            Texels::F32(texture.view()),
            background,
            out,
        )
    }

    /// [`Renderer::render_camera_into`] from any [`Texels`].
    ///
    /// # Errors
    /// As [`Renderer::render_camera_into`]; [`CoreError::InvalidParameter`] for 8-bit texels
    /// that do not fill their stated size.
    pub fn render_camera_texels_into(
        &mut self,
        cam: &Camera,
        mesh: &TriMesh,
        world: &[Point3<f64>],
        texture: Texels<'_>,
        background: &Background,
        out: &mut Image,
    ) -> Result<()> {
        self.rasterize_camera(cam, mesh, world)?;
        self.shade_into(mesh, texture, background, out)
    }

    /// Rasterizes `world` (the positions of `mesh`) seen from `cam`, back faces culled.
    fn rasterize_camera(
        &mut self,
        cam: &Camera,
        mesh: &TriMesh,
        world: &[Point3<f64>],
    ) -> Result<()> {
        self.rasterized = None;
        check_render_size(cam.width, cam.height)?;
        if world.len() != mesh.positions.len() {
            return Err(CoreError::InvalidParameter {
                name: "world positions",
                message: format!(
                    "{} positions for a mesh of {} vertices",
                    world.len(),
                    mesh.positions.len()
                ),
            });
        }
        if (self.buf.width, self.buf.height) == (cam.width, cam.height) {
            self.buf.clear();
        } else {
            self.buf.resize(cam.width, cam.height);
        }
        project_vertices(cam, world, &mut self.screen);
        self.buf
            .rasterize_par(&self.screen, &mesh.triangles, true, self.par);
        self.rasterized = Some(mesh.triangles.len());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn orbit_starts_in_front_and_swings_both_ways() {
        let v0 = View::orbit(0.0, 30.0);
        assert_relative_eq!(v0.yaw_deg, 0.0, epsilon = 1e-12);
        assert_relative_eq!(View::orbit(0.25, 30.0).yaw_deg, 30.0, epsilon = 1e-12);
        assert_relative_eq!(View::orbit(0.75, 30.0).yaw_deg, -30.0, epsilon = 1e-12);
        assert_relative_eq!(View::orbit(1.0, 30.0).yaw_deg, 0.0, epsilon = 1e-9);
        assert!(View::orbit(0.125, 30.0).pitch_deg > 7.99);
        for i in 0..64 {
            View::orbit(f64::from(i) / 64.0, 35.0)
                .validate()
                .expect("every orbit view is valid");
        }
    }

    #[test]
    fn parse_reads_valid_views_and_refuses_bad_ones() {
        let v = View::parse(" 20, -5 ,3.2").expect("valid");
        assert_eq!(
            v,
            View {
                yaw_deg: 20.0,
                pitch_deg: -5.0,
                distance: 3.2
            }
        );
        for bad in [
            "", "1,2", "1,2,3,4", "a,0,3", "nan,0,3", "0,inf,3", "0,90,3", "0,-95,3", "0,0,1",
            "0,0,0.5", "0,0,-3", "0,0,0", "0,0,1e9", "0,0,inf", "0,0,nan",
        ] {
            assert!(
                matches!(
                    View::parse(bad),
                    Err(CoreError::InvalidParameter { name: "view", .. })
                ),
                "'{bad}' accepted"
            );
        }
    }

    #[test]
    fn the_camera_sits_at_the_distance_in_radii_and_looks_at_the_centre() {
        let sphere = BoundingSphere {
            centre: Point3::new(1.0, 2.0, 3.0),
            radius: 0.5,
        };
        let pose = Pose::identity(0);
        let view = View {
            yaw_deg: 90.0,
            pitch_deg: 0.0,
            distance: 4.0,
        };
        let cam = view.camera(&sphere, &pose, 101, 81, 40.0).expect("camera");
        // Yaw 90°: on the head's +x side, 4 radii = 2 units away.
        assert_relative_eq!(cam.centre, Vector3::new(3.0, 2.0, 3.0), epsilon = 1e-12);
        let u = cam.project(&sphere.centre).expect("in front");
        assert_relative_eq!(u.x, 50.0, epsilon = 1e-9);
        assert_relative_eq!(u.y, 40.0, epsilon = 1e-9);
        // The head's +y projects upwards (smaller rows).
        let up = cam
            .project(&(sphere.centre + Vector3::new(0.0, 0.1, 0.0)))
            .expect("in front");
        assert!(up.y < 40.0);
    }

    #[test]
    fn bad_sizes_fields_of_view_and_spheres_are_refused() {
        let sphere = BoundingSphere {
            centre: Point3::origin(),
            radius: 1.0,
        };
        let pose = Pose::identity(0);
        let v = View::front();
        for (w, h) in [
            (0, 10),
            (10, 0),
            (MAX_RENDER_SIZE + 1, 10),
            (10, usize::MAX),
        ] {
            assert!(matches!(
                v.camera(&sphere, &pose, w, h, 35.0),
                Err(CoreError::InvalidParameter {
                    name: "render size",
                    ..
                })
            ));
        }
        for fov in [0.0, 180.0, -1.0, f64::NAN] {
            assert!(v.camera(&sphere, &pose, 10, 10, fov).is_err());
        }
        for radius in [0.0, f64::NAN, f64::INFINITY] {
            let s = BoundingSphere { radius, ..sphere };
            assert!(matches!(
                v.camera(&s, &pose, 10, 10, 35.0),
                Err(CoreError::InvalidMesh { .. })
            ));
        }
        let mut bad_pose = Pose::identity(0);
        bad_pose.translation.x = f64::NAN;
        assert!(matches!(
            v.camera(&sphere, &bad_pose, 10, 10, 35.0),
            Err(CoreError::InvalidPose { .. })
        ));
    }
}

/// Tests on the synthetic actor: the framing the defaults were derived from, and renders that
/// do not depend on the world unit.
#[cfg(all(test, feature = "synthetic"))]
mod synthetic_tests {
    use super::*;
    use crate::synthetic::{SyntheticActor, SyntheticConfig};

    fn actor() -> SyntheticActor {
        SyntheticActor::new(SyntheticConfig::small()).expect("actor")
    }

    /// The defaults' derivation: the synthetic head (in metres) has a bounding radius of
    /// 0.1261 m, so `FRONT_DISTANCE` and `ORBIT_DISTANCE` put the camera where the former
    /// 0.45 m and 0.55 m views did, within 1 %.
    #[test]
    fn default_distances_reproduce_the_former_metric_framing_of_the_synthetic_head() {
        for config in [SyntheticConfig::small(), SyntheticConfig::default()] {
            let r = SyntheticActor::new(config)
                .expect("actor")
                .mesh
                .bounding_radius();
            assert!((r - 0.1261).abs() < 0.0013, "bounding radius {r} m");
            assert!((View::FRONT_DISTANCE * r / 0.45 - 1.0).abs() < 0.01);
            assert!((View::ORBIT_DISTANCE * r / 0.55 - 1.0).abs() < 0.01);
        }
    }

    /// The pictures themselves: the default front and orbit views of the synthetic head match
    /// renders from the former metric cameras (0.45 m and 0.55 m from the head centre, built
    /// here with `Camera::look_at` as the examples did) in silhouette and content.
    #[test]
    fn default_views_frame_the_synthetic_head_as_the_former_metric_views() {
        let a = actor();
        let pose = a.pose(0);
        let texture = a.texture(0, 128);
        let opts = RenderOptions {
            width: 256,
            height: 256,
            ..RenderOptions::default()
        };
        let mut renderer = Renderer::new();
        let world: Vec<_> = a
            .mesh
            .deformed(&pose.blend)
            .iter()
            .map(|p| pose.transform(p))
            .collect();
        for (view, metres) in [(View::front(), 0.45), (View::orbit(0.0, 35.0), 0.55)] {
            let new = renderer
                .render(&a.mesh, &pose, &view, &texture, &opts)
                .expect("render");
            let target = pose.transform(&a.mesh.centre());
            let old_cam = Camera::look_at(
                "former",
                256,
                256,
                target + pose.rotation * view.direction() * metres,
                target,
                pose.rotation * Vector3::y(),
                35f64.to_radians(),
            )
            .expect("camera");
            let mut old = Image::zeros((0, 0, 3));
            renderer
                .render_camera_into(
                    &old_cam,
                    &a.mesh,
                    &world,
                    &texture,
                    &Background::default(),
                    &mut old,
                )
                .expect("render");
            let head = |img: &Image| {
                img.outer_iter()
                    .flat_map(|row| {
                        row.outer_iter()
                            .map(|px| (px[0] - DEFAULT_BACKGROUND[0]).abs() > 1e-4)
                            .collect::<Vec<_>>()
                    })
                    .filter(|&c| c)
                    .count() as f64
            };
            let (hn, ho) = (head(&new), head(&old));
            assert!(
                (hn / ho - 1.0).abs() < 0.02,
                "{metres} m: {hn} against {ho} head pixels"
            );
            let mean = new
                .iter()
                .zip(old.iter())
                .map(|(x, y)| f64::from((x - y).abs()))
                .sum::<f64>()
                / new.len() as f64;
            assert!(mean < 2.0 / 255.0, "{metres} m: mean difference {mean}");
        }
    }

    /// The banded parallel rasterizer against the one-pass walk: the same triangle, barycentric
    /// coordinates and depth at every pixel, bit for bit, for several views and sizes (band
    /// edges inside the head, a height that is not a multiple of the band count), and the same
    /// picture with `Par::Seq`.
    #[test]
    fn banded_rasterizing_gives_the_one_pass_buffer_on_any_thread_count() {
        let a = actor();
        let pose = a.pose(5);
        let texture = a.texture(5, 64);
        for (w, h, t) in [(120, 90, 0.0), (97, 61, 0.3), (200, 203, 0.7)] {
            let view = View::orbit(t, 40.0);
            let opts = RenderOptions {
                width: w,
                height: h,
                ..RenderOptions::default()
            };
            let mut banded = Renderer::new();
            let picture = banded
                .render(&a.mesh, &pose, &view, &texture, &opts)
                .expect("render");
            let cam = view
                .camera(&a.mesh.bounding_sphere(), &pose, w, h, opts.fov_deg)
                .expect("camera");
            let mut model = Vec::new();
            a.mesh.deformed_into(&pose.blend, &mut model);
            let world: Vec<_> = model.iter().map(|p| pose.transform(p)).collect();
            let mut one_pass = RasterBuffer::new(w, h);
            crate::raster::rasterize_view(
                &cam,
                &world,
                &a.mesh.triangles,
                &mut one_pass,
                &mut Vec::new(),
            );
            assert!(
                one_pass.covered() > w * h / 10,
                "{w}×{h}: the head is in view"
            );
            assert_eq!(banded.buf.tri, one_pass.tri, "{w}×{h}");
            let bits = |b: &RasterBuffer| {
                b.bary
                    .iter()
                    .zip(&b.depth)
                    .zip(&b.tri)
                    .filter(|(_, t)| **t != crate::raster::NO_TRIANGLE)
                    .map(|((q, d), _)| (q.map(f32::to_bits), d.to_bits()))
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&banded.buf), bits(&one_pass), "{w}×{h}");
            let serial = Renderer::new()
                .with_par(Par::Seq)
                .render(&a.mesh, &pose, &view, &texture, &opts)
                .expect("render");
            assert!(
                serial
                    .iter()
                    .zip(picture.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            );
        }
    }

    /// The footprint holds every texel the shading reads (the four texels of every covered
    /// pixel's bilinear cell) and, for a view of the head, well under the whole texture; a
    /// texture that differs outside the footprint shades the same picture.
    #[test]
    fn the_footprint_holds_every_texel_the_view_reads() {
        let a = actor();
        let pose = a.pose(2);
        let (tw, th) = (128, 96);
        let full = a.texture(2, 128);
        let texture = Image::from_shape_fn((th, tw, 3), |(r, c, k)| full[[r, c, k]]);
        for t in [0.0, 0.4, 0.8] {
            let view = View::orbit(t, 60.0);
            let opts = RenderOptions {
                width: 160,
                height: 120,
                ..RenderOptions::default()
            };
            let mut renderer = Renderer::new();
            renderer
                .rasterize(&a.mesh, &pose, &view, &opts)
                .expect("rasterize");
            let mut fp = TexelFootprint::empty(tw, th, 8).expect("footprint");
            renderer
                .footprint_into(&a.mesh, &mut fp)
                .expect("footprint");
            let buf = &renderer.buf;
            for i in 0..buf.tri.len() {
                if buf.tri[i] == crate::raster::NO_TRIANGLE {
                    continue;
                }
                let (u, v) = crate::raster::pixel_uv(&a.mesh, buf.tri[i], &buf.bary[i]);
                let (x, y) = crate::texel_map::uv_to_texel(u, v, tw, th);
                let (x, y) = (x.clamp(0.0, (tw - 1) as f64), y.clamp(0.0, (th - 1) as f64));
                let (x0, y0) = ((x as usize).min(tw - 2), (y as usize).min(th - 2));
                for (xx, yy) in [(x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)] {
                    assert!(
                        fp.contains(xx, yy),
                        "view {t}: texel ({xx}, {yy}) of pixel {i}"
                    );
                }
            }
            assert!(fp.fraction() < 0.8, "view {t}: {}", fp.fraction());
            // Outside the footprint the texture may hold anything.
            let mut scribbled = texture.clone();
            for ((r, c, _), v) in scribbled.indexed_iter_mut() {
                if !fp.contains(c, r) {
                    *v = 7.0;
                }
            }
            let mut want = Image::zeros((0, 0, 3));
            let mut got = Image::zeros((0, 0, 3));
            renderer
                .shade_into(
                    &a.mesh,
                    Texels::F32(texture.view()),
                    &opts.background,
                    &mut want,
                )
                .expect("shade");
            renderer
                .shade_into(
                    &a.mesh,
                    Texels::F32(scribbled.view()),
                    &opts.background,
                    &mut got,
                )
                .expect("shade");
            assert_eq!(want, got, "view {t}");
        }
        // Shading needs a rasterized view of the same mesh.
        let fresh = Renderer::new();
        let mut out = Image::zeros((0, 0, 3));
        assert!(
            fresh
                .shade_into(
                    &a.mesh,
                    Texels::F32(texture.view()),
                    &Background::default(),
                    &mut out
                )
                .is_err()
        );
    }

    /// The shading kernel against its rule: every pixel of a render equals
    /// [`crate::raster::sample_texture_at`] (the per-pixel rule, bilinear from the `f32`
    /// texture) bit for bit, from the `f32` texture and from the same texture as 8-bit texels,
    /// on one thread and on several.
    #[test]
    fn shading_from_f32_and_8_bit_texels_matches_the_per_pixel_rule_on_any_thread_count() {
        let a = actor();
        let pose = a.pose(3);
        // An 8-bit texture and its f32 widening (the values a decoded PNG frame has).
        let bytes: Vec<u8> = a
            .texture(3, 96)
            .iter()
            .map(|&v| crate::image::to_u8(v))
            .collect();
        let texture = Image::from_shape_vec(
            (96, 96, 3),
            bytes.iter().map(|&b| f32::from(b) / 255.0).collect(),
        )
        .expect("shape");
        let texels = Texels::U8 {
            data: &bytes,
            width: 96,
            height: 96,
            channels: 3,
        };
        let opts = RenderOptions {
            width: 120,
            height: 90,
            ..RenderOptions::default()
        };
        let view = View::orbit(0.15, 30.0);
        let mut renderer = Renderer::new();
        let from_f32 = renderer
            .render(&a.mesh, &pose, &view, &texture, &opts)
            .expect("render");
        // The rule, pixel by pixel, on the renderer's own raster buffer.
        let mut rule = from_f32.clone();
        let tv = texture.view();
        let mut px = [0.0f32; 3];
        let mut covered = 0;
        for r in 0..90 {
            for c in 0..120 {
                let i = renderer.buf.index(r, c);
                if crate::raster::sample_texture_at(&a.mesh, &renderer.buf, i, &tv, &mut px) {
                    covered += 1;
                    for k in 0..3 {
                        rule[[r, c, k]] = px[k];
                    }
                } else {
                    for k in 0..3 {
                        rule[[r, c, k]] = DEFAULT_BACKGROUND[k];
                    }
                }
            }
        }
        assert!(covered > 90 * 120 / 5, "{covered} head pixels");
        assert!(
            from_f32
                .iter()
                .zip(rule.iter())
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
        let mut from_u8 = Image::zeros((0, 0, 3));
        renderer
            .render_texels_into(&a.mesh, &pose, &view, texels, &opts, &mut from_u8)
            .expect("render");
        assert!(
            from_u8
                .iter()
                .zip(rule.iter())
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
        #[cfg(feature = "rayon")]
        {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .expect("pool");
            let serial = pool.install(|| {
                Renderer::new()
                    .render(&a.mesh, &pose, &view, &texture, &opts)
                    .expect("render")
            });
            assert!(
                serial
                    .iter()
                    .zip(rule.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            );
        }
        // Texels that do not fill their size are refused before anything is drawn.
        let short = Texels::U8 {
            data: &bytes[1..],
            width: 96,
            height: 96,
            channels: 3,
        };
        assert!(matches!(
            renderer.render_texels_into(&a.mesh, &pose, &view, short, &opts, &mut from_u8),
            Err(CoreError::InvalidParameter {
                name: "texture",
                ..
            })
        ));
    }

    /// The whole world scaled by `s`: mesh positions, blendshape offsets, pose translation.
    fn scaled(mesh: &TriMesh, pose: &Pose, s: f64) -> (TriMesh, Pose) {
        let mut m = mesh.clone();
        m.positions.iter_mut().for_each(|p| *p *= s);
        for b in &mut m.blendshapes {
            b.offsets.iter_mut().for_each(|o| *o *= s);
        }
        let mut p = pose.clone();
        p.translation *= s;
        (m, p)
    }

    /// Units: the same frames, within one grey level, whether the head is in metres,
    /// centimetres (×100) or millimetres of a kilometre-sized world (×0.001), with default
    /// options, from the front and from an orbit view.
    #[test]
    fn renders_do_not_depend_on_the_world_unit() {
        let a = actor();
        // The frame with the widest open jaw, so the blendshape offsets are scaled too.
        let frame = (0..a.num_frames())
            .max_by(|&i, &j| a.jaw_weight(i).total_cmp(&a.jaw_weight(j)))
            .expect("frames");
        let pose = a.pose(frame);
        assert!(pose.blend[0] > 0.1, "jaw {}", pose.blend[0]);
        let texture = a.texture(frame, 128);
        let opts = RenderOptions {
            width: 160,
            height: 160,
            ..RenderOptions::default()
        };
        let mut renderer = Renderer::new();
        for view in [View::front(), View::orbit(0.2, 35.0)] {
            let reference = renderer
                .render(&a.mesh, &pose, &view, &texture, &opts)
                .expect("render");
            // The head fills a fair part of the picture (the framing is not degenerate).
            let covered = reference
                .outer_iter()
                .flat_map(|row| {
                    row.outer_iter()
                        .map(|px| (px[0] - DEFAULT_BACKGROUND[0]).abs() > 1e-4)
                        .collect::<Vec<_>>()
                })
                .filter(|&c| c)
                .count();
            assert!(covered > 160 * 160 / 5, "{covered} head pixels of {view:?}");
            for s in [100.0, 0.001] {
                let (m, p) = scaled(&a.mesh, &pose, s);
                let img = renderer
                    .render(&m, &p, &view, &texture, &opts)
                    .expect("render");
                let worst = reference
                    .iter()
                    .zip(img.iter())
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0f32, f32::max);
                assert!(
                    worst <= 1.0 / 255.0,
                    "scale {s}, {view:?}: largest difference {worst}"
                );
            }
        }
    }
}
