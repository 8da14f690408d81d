//! [`Plane`]: one channel of `f32`, contiguous and row-major, the buffer the hot kernels of
//! this module read and write.

use ndarray::{ArrayView2, ArrayViewMut2};

use crate::error::{Result, ShapeMismatch};

/// A `width × height` image of one channel, row-major in one `Vec<f32>`: texel `(row r,
/// column c)` is `as_slice()[r · width + c]`, its centre at `x = c`, `y = r` (the crate's
/// pixel convention).
///
/// Why a type of its own beside [`super::Image`] (`Array3<f32>`): the kernels that dominate
/// tracking and registration (grey conversion, pyramids, gradients, blur, bilinear sampling)
/// work on one channel and want a slice with no strides to check, so that their inner loops
/// vectorise; an `ndarray` view ([`Plane::view`]) is there for interop. The buffer is reused
/// by the `*_into` kernels ([`Plane::resize`] reallocates only when the plane grows).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plane {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl Plane {
    /// A `width × height` plane of zeros.
    #[must_use]
    pub fn new(width: usize, height: usize) -> Self {
        Plane {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// A plane over `data`, row-major.
    ///
    /// # Errors
    /// [`crate::CoreError::Shape`] when `data` does not hold `width · height` values.
    pub fn from_vec(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        if width.checked_mul(height) != Some(data.len()) {
            return Err(
                ShapeMismatch::new("plane data", (width, height, 1), (data.len(), 1, 1)).into(),
            );
        }
        Ok(Plane {
            width,
            height,
            data,
        })
    }

    /// A copy of an `ndarray` plane (rows × columns).
    #[must_use]
    pub fn from_array(a: &ArrayView2<'_, f32>) -> Self {
        let (height, width) = a.dim();
        let data = match a.as_slice() {
            Some(s) => s.to_vec(),
            None => a.iter().copied().collect(),
        };
        Plane {
            width,
            height,
            data,
        }
    }

    /// Width (columns).
    #[must_use]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (rows).
    #[must_use]
    pub fn height(&self) -> usize {
        self.height
    }

    /// `(width, height)`.
    #[must_use]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The texels, row-major.
    #[must_use]
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// The texels, row-major, mutable.
    #[must_use]
    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// The buffer, row-major.
    #[must_use]
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }

    /// Row `r`.
    ///
    /// # Panics
    /// When `r ≥ height` (a broken contract).
    #[must_use]
    pub fn row(&self, r: usize) -> &[f32] {
        &self.data[r * self.width..(r + 1) * self.width]
    }

    /// Row `r`, mutable.
    ///
    /// # Panics
    /// When `r ≥ height`.
    #[must_use]
    pub fn row_mut(&mut self, r: usize) -> &mut [f32] {
        &mut self.data[r * self.width..(r + 1) * self.width]
    }

    /// The texel at row `r`, column `c`; `None` outside the plane.
    #[must_use]
    pub fn get(&self, r: usize, c: usize) -> Option<f32> {
        if r < self.height && c < self.width {
            Some(self.data[r * self.width + c])
        } else {
            None
        }
    }

    /// The plane as an `ndarray` view (rows × columns).
    #[must_use]
    pub fn view(&self) -> ArrayView2<'_, f32> {
        // The length is `width · height` by construction.
        ArrayView2::from_shape((self.height, self.width), &self.data)
            .unwrap_or_else(|_| unreachable!("a plane holds width · height texels"))
    }

    /// The plane as a mutable `ndarray` view.
    #[must_use]
    pub fn view_mut(&mut self) -> ArrayViewMut2<'_, f32> {
        ArrayViewMut2::from_shape((self.height, self.width), &mut self.data)
            .unwrap_or_else(|_| unreachable!("a plane holds width · height texels"))
    }

    /// Makes the plane `width × height`, keeping the allocation (values are unspecified
    /// afterwards: the `*_into` kernels overwrite every texel).
    pub fn resize(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.data.resize(width * height, 0.0);
    }

    /// Bilinear sample at continuous coordinates (pixel centres at integers); `None` outside
    /// `[0, w − 1] × [0, h − 1]`. The arithmetic of [`super::sample_bilinear`], so the same
    /// value as that of a one-channel image.
    #[inline]
    #[must_use]
    pub fn sample(&self, x: f64, y: f64) -> Option<f32> {
        let mut out = [0.0f32];
        super::sample::sample_slice(&self.data, self.width, self.height, 1, x, y, &mut out)
            .then_some(out[0])
    }
}
