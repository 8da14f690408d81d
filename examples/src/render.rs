//! Free-viewpoint rendering of the re-animated head and the pictures the examples write.

use std::path::Path;

use facecore::camera::Camera;
use facecore::image::{Image, sample_bilinear_clamped, to_u8};
use facecore::nalgebra::{Point3, Vector3};
use facecore::raster::{NO_TRIANGLE, RasterBuffer, pixel_uv, rasterize_view};
use facecore::texel_map::uv_to_texel;
use facecore::{Pose, TriMesh};

/// Where the virtual camera is: yaw and pitch in degrees about the head centre, distance in
/// world units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Rotation about the vertical axis, degrees (0 = in front of the face).
    pub yaw_deg: f64,
    /// Elevation, degrees (positive = from above).
    pub pitch_deg: f64,
    /// Distance from the head centre.
    pub distance: f64,
}

impl View {
    /// Parses `yaw,pitch,distance`.
    ///
    /// # Errors
    /// A message saying what is wrong.
    pub fn parse(s: &str) -> Result<View, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("--view '{s}': expected three numbers yaw,pitch,distance"))?;
        if v.len() != 3 || !v.iter().all(|x| x.is_finite()) || v[2] <= 0.0 {
            return Err(format!(
                "--view '{s}': expected yaw,pitch,distance with distance > 0"
            ));
        }
        Ok(View {
            yaw_deg: v[0],
            pitch_deg: v[1],
            distance: v[2],
        })
    }

    /// The orbit view at phase `t ∈ [0, 1)`: a full swing from −`amplitude` to +`amplitude` yaw
    /// and back, with a gentle pitch.
    #[must_use]
    pub fn orbit(t: f64, amplitude_deg: f64, distance: f64) -> View {
        let a = (2.0 * std::f64::consts::PI * t).sin();
        let b = (4.0 * std::f64::consts::PI * t).sin();
        View {
            yaw_deg: amplitude_deg * a,
            pitch_deg: 8.0 * b,
            distance,
        }
    }

    /// The camera of this view around a head whose pose is `pose` (the face looks along the
    /// model's +z axis) and whose model centre is `centre`.
    ///
    /// # Errors
    /// A camera error when the view degenerates.
    pub fn camera(
        &self,
        pose: &Pose,
        centre: &Point3<f64>,
        width: usize,
        height: usize,
        fov_deg: f64,
    ) -> facecore::Result<Camera> {
        let (yaw, pitch) = (self.yaw_deg.to_radians(), self.pitch_deg.to_radians());
        let dir_model = Vector3::new(
            yaw.sin() * pitch.cos(),
            pitch.sin(),
            yaw.cos() * pitch.cos(),
        );
        let target = pose.transform(centre);
        let dir = pose.rotation * dir_model;
        let up = pose.rotation * Vector3::y();
        Camera::look_at(
            "view",
            width,
            height,
            target + dir * self.distance,
            target,
            up,
            fov_deg.to_radians(),
        )
    }
}

/// Renders `mesh` with vertex positions `world` from `cam`, sampling `texture` perspective-
/// correctly, over `background` (a colour, or an image of the camera's size).
#[derive(Debug)]
pub struct Renderer {
    buf: RasterBuffer,
    scratch: Vec<facecore::raster::ScreenVertex>,
}

/// What lies behind the head.
#[derive(Debug, Clone)]
pub enum Background {
    /// A flat colour.
    Colour([f32; 3]),
    /// An image of the output size.
    Image(Image),
}

impl Default for Renderer {
    fn default() -> Self {
        Renderer {
            buf: RasterBuffer::new(1, 1),
            scratch: Vec::new(),
        }
    }
}

impl Renderer {
    /// Renders one frame into `out` (3 channels, the camera's size; resized when needed).
    pub fn render_into(
        &mut self,
        cam: &Camera,
        mesh: &TriMesh,
        world: &[Point3<f64>],
        texture: &Image,
        background: &Background,
        out: &mut Image,
    ) {
        rasterize_view(
            cam,
            world,
            &mesh.triangles,
            &mut self.buf,
            &mut self.scratch,
        );
        if out.dim() != (cam.height, cam.width, 3) {
            *out = Image::zeros((cam.height, cam.width, 3));
        }
        let (tw, th) = (texture.shape()[1], texture.shape()[0]);
        let tv = texture.view();
        let tch = texture.shape()[2];
        let mut px = [0.0f32; 4];
        for r in 0..cam.height {
            for c in 0..cam.width {
                let i = self.buf.index(r, c);
                let t = self.buf.tri[i];
                if t == NO_TRIANGLE {
                    let bg = match background {
                        Background::Colour(col) => *col,
                        Background::Image(img) => [
                            img[[r, c, 0]],
                            img[[r, c, 1.min(img.shape()[2] - 1)]],
                            img[[r, c, 2.min(img.shape()[2] - 1)]],
                        ],
                    };
                    for k in 0..3 {
                        out[[r, c, k]] = bg[k];
                    }
                    continue;
                }
                let (u, v) = pixel_uv(mesh, t, &self.buf.bary[i]);
                let (x, y) = uv_to_texel(u, v, tw, th);
                sample_bilinear_clamped(&tv, x, y, &mut px[..tch]);
                for k in 0..3 {
                    out[[r, c, k]] = px[k.min(tch - 1)];
                }
            }
        }
    }
}

/// Places images side by side (same height; padded with black otherwise) with a gap.
#[must_use]
pub fn side_by_side(images: &[&Image], gap: usize) -> Image {
    let h = images.iter().map(|i| i.shape()[0]).max().unwrap_or(1);
    let w: usize =
        images.iter().map(|i| i.shape()[1]).sum::<usize>() + gap * images.len().saturating_sub(1);
    let mut out = Image::zeros((h, w.max(1), 3));
    let mut x0 = 0;
    for img in images {
        let ch = img.shape()[2];
        for r in 0..img.shape()[0] {
            for c in 0..img.shape()[1] {
                for k in 0..3 {
                    out[[r, x0 + c, k]] = img[[r, c, k.min(ch - 1)]];
                }
            }
        }
        x0 += img.shape()[1] + gap;
    }
    out
}

/// Stacks images vertically (same width; padded with black otherwise) with a gap.
#[must_use]
pub fn stacked(images: &[&Image], gap: usize) -> Image {
    let w = images.iter().map(|i| i.shape()[1]).max().unwrap_or(1);
    let h: usize =
        images.iter().map(|i| i.shape()[0]).sum::<usize>() + gap * images.len().saturating_sub(1);
    let mut out = Image::zeros((h.max(1), w, 3));
    let mut y0 = 0;
    for img in images {
        let ch = img.shape()[2];
        for r in 0..img.shape()[0] {
            for c in 0..img.shape()[1] {
                for k in 0..3 {
                    out[[y0 + r, c, k]] = img[[r, c, k.min(ch - 1)]];
                }
            }
        }
        y0 += img.shape()[0] + gap;
    }
    out
}

/// Nearest-neighbour resize (for previews and GIF frames).
#[must_use]
pub fn resize_nearest(img: &Image, width: usize, height: usize) -> Image {
    let (h, w, ch) = img.dim();
    Image::from_shape_fn((height, width, ch), |(r, c, k)| {
        img[[(r * h / height).min(h - 1), (c * w / width).min(w - 1), k]]
    })
}

/// An animated GIF written frame by frame to a temporary file beside its destination and
/// renamed by [`GifWriter::finish`], so memory stays flat and no partial file is left behind.
pub struct GifWriter {
    enc: Option<image::codecs::gif::GifEncoder<std::io::BufWriter<std::fs::File>>>,
    tmp: std::path::PathBuf,
    path: std::path::PathBuf,
    delay: image::Delay,
}

impl std::fmt::Debug for GifWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GifWriter")
            .field("path", &self.path)
            .finish()
    }
}

impl GifWriter {
    /// Starts a looping GIF at `fps`.
    ///
    /// # Errors
    /// When the temporary file cannot be created.
    pub fn create(path: &Path, fps: f64) -> facecore::Result<GifWriter> {
        use image::codecs::gif::{GifEncoder, Repeat};
        let tmp = facecore::image::temp_path(path);
        let file = std::fs::File::create(&tmp).map_err(|source| facecore::CoreError::Io {
            path: tmp.clone(),
            source,
        })?;
        let mut enc = GifEncoder::new_with_speed(std::io::BufWriter::new(file), 20);
        enc.set_repeat(Repeat::Infinite)
            .map_err(|source| facecore::CoreError::Image {
                path: tmp.clone(),
                source,
            })?;
        Ok(GifWriter {
            enc: Some(enc),
            tmp,
            path: path.to_path_buf(),
            delay: image::Delay::from_numer_denom_ms(1000, fps.max(1.0).round() as u32),
        })
    }

    /// Appends a frame (3-channel image).
    ///
    /// # Errors
    /// When encoding fails.
    pub fn push(&mut self, f: &Image) -> facecore::Result<()> {
        let (h, w, ch) = f.dim();
        let mut raw = Vec::with_capacity(w * h * 4);
        for r in 0..h {
            for c in 0..w {
                for k in 0..3 {
                    raw.push(to_u8(f[[r, c, k.min(ch - 1)]]));
                }
                raw.push(255);
            }
        }
        let img = image::RgbaImage::from_raw(w as u32, h as u32, raw).ok_or_else(|| {
            facecore::CoreError::InvalidParameter {
                name: "gif frame",
                message: "buffer size".into(),
            }
        })?;
        if let Some(enc) = self.enc.as_mut() {
            enc.encode_frame(image::Frame::from_parts(img, 0, 0, self.delay))
                .map_err(|source| facecore::CoreError::Image {
                    path: self.tmp.clone(),
                    source,
                })?;
        }
        Ok(())
    }

    /// Finishes the file and moves it into place.
    ///
    /// # Errors
    /// When flushing or renaming fails.
    pub fn finish(mut self) -> facecore::Result<()> {
        drop(self.enc.take());
        std::fs::rename(&self.tmp, &self.path).map_err(|source| facecore::CoreError::Io {
            path: self.path.clone(),
            source,
        })
    }
}
