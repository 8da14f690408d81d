//! UV-space texel maps: the mesh rasterized in texture space.
//!
//! For every texel of a `W × H` texture, the triangle whose UV image covers the texel centre and
//! the barycentric coordinates of that centre. Computed once per mesh and resolution, it turns
//! any per-triangle quantity (a camera label, a 3-D position at a pose) into a per-texel one.
//!
//! Texel `(row r, column c)` has its centre at `u = (c + ½)/W`, `v = 1 − (r + ½)/H` (UV origin
//! bottom-left, texture row 0 at the top, as stored in image files).

use ndarray::Array2;

use crate::error::{CoreError, Result};
use crate::mesh::TriMesh;
use crate::raster::{NO_TRIANGLE, RasterBuffer, ScreenVertex};

/// Continuous texel coordinates `(x, y)` (centres at integers) of a UV point in a `w × h`
/// texture.
#[inline]
#[must_use]
pub fn uv_to_texel(u: f64, v: f64, w: usize, h: usize) -> (f64, f64) {
    (u * w as f64 - 0.5, (1.0 - v) * h as f64 - 0.5)
}

/// The UV point of continuous texel coordinates (inverse of [`uv_to_texel`]).
#[inline]
#[must_use]
pub fn texel_to_uv(x: f64, y: f64, w: usize, h: usize) -> (f64, f64) {
    ((x + 0.5) / w as f64, 1.0 - (y + 0.5) / h as f64)
}

/// For every texel, its triangle and barycentric coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct TexelMap {
    /// Texture width.
    pub width: usize,
    /// Texture height.
    pub height: usize,
    /// Triangle per texel (row-major), or [`NO_TRIANGLE`] outside every chart.
    pub tri: Vec<u32>,
    /// Barycentric coordinates of the texel centre in its triangle (row-major).
    pub bary: Vec<[f32; 3]>,
}

impl TexelMap {
    /// Rasterizes the mesh's UV triangles into a `width × height` texel map. Where UV triangles
    /// overlap, the one listed first wins.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] for a zero size.
    pub fn new(mesh: &TriMesh, width: usize, height: usize) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(CoreError::InvalidParameter {
                name: "texture size",
                message: format!("{width}×{height}: width and height must be positive"),
            });
        }
        let verts: Vec<ScreenVertex> = mesh
            .uvs
            .iter()
            .map(|p| {
                let (x, y) = uv_to_texel(p.x, p.y, width, height);
                ScreenVertex { x, y, z: 1.0 }
            })
            .collect();
        let mut buf = RasterBuffer::new(width, height);
        buf.rasterize(&verts, &mesh.uv_triangles, false);
        Ok(TexelMap {
            width,
            height,
            tri: buf.tri,
            bary: buf.bary,
        })
    }

    /// Index of texel `(row, col)`.
    #[inline]
    #[must_use]
    pub fn index(&self, row: usize, col: usize) -> usize {
        row * self.width + col
    }

    /// The mask of texels that lie in some chart.
    #[must_use]
    pub fn valid_mask(&self) -> Array2<bool> {
        Array2::from_shape_fn((self.height, self.width), |(r, c)| {
            self.tri[self.index(r, c)] != NO_TRIANGLE
        })
    }

    /// Number of texels inside some chart.
    #[must_use]
    pub fn num_valid(&self) -> usize {
        self.tri.iter().filter(|&&t| t != NO_TRIANGLE).count()
    }
}
