//! The regular triangulated control mesh of the warp `W(T, Φ)` (§5.1) and its Laplacian.
//!
//! Control vertex `(i, j)` (row `i`, column `j`) sits at texel coordinates
//! `(x, y) = (j·s, i·s)` for spacing `s`, pixel centres at integers (facecore's convention), so
//! vertex `(0, 0)` is the centre of the top-left texel. There are `⌈(W−1)/s⌉ + 1` vertex columns
//! and `⌈(H−1)/s⌉ + 1` rows, so the mesh covers every texel centre (the last row and column may
//! lie beyond the image). Each cell is split along its `(i, j)–(i+1, j+1)` diagonal:
//!
//! ```text
//!  (i,j) ──── (i,j+1)        local coordinates fx = x/s − j, fy = y/s − i ∈ [0, 1)
//!    │  ╲   A   │            A (fx ≥ fy): (i,j), (i,j+1), (i+1,j+1), weights (1−fx, fx−fy, fy)
//!    │ B  ╲     │            B (fx < fy): (i,j), (i+1,j), (i+1,j+1), weights (1−fy, fy−fx, fx)
//!  (i+1,j) ── (i+1,j+1)
//! ```
//!
//! The displacement at a texel is the barycentric interpolation of its triangle's vertex
//! displacements: `d(x) = Σ_k w_k(x) Φ_{v_k}`, and the warp is `W(T, Φ)(x) = T(x + d(x))`.
//!
//! The mesh Laplacian `L` is the uniform (umbrella) graph Laplacian of the triangulation's edge
//! graph: `(LΦ)_v = deg(v)·Φ_v − Σ_{u ~ v} Φ_u` (up to 6 neighbours). It is symmetric, and
//! `L·1 = 0`, so the regulariser `‖LΦ‖²` of eq. (21) does not penalise a constant shift.

use ndarray::Array3;
use sprs::{CsMat, TriMat};

use crate::error::{BlendError, Result, check_positive};

/// The neighbour offsets `(di, dj)` of a vertex along the triangulation's edges.
pub const EDGE_OFFSETS: [(isize, isize); 6] = [(0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (1, 1)];

/// The offsets `(di, dj)` of a Laplacian row's entries (the vertex and its edge neighbours) in
/// ascending vertex order, the order of [`ControlMesh::laplacian`]'s CSR rows.
const ROW_OFFSETS: [(isize, isize); 7] =
    [(-1, -1), (-1, 0), (0, -1), (0, 0), (0, 1), (1, 0), (1, 1)];

/// A regular triangulated control mesh over a `width × height` texture.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlMesh {
    width: usize,
    height: usize,
    spacing: f64,
    cols: usize,
    rows: usize,
}

/// Where a point falls in the mesh: its triangle's three vertices and barycentric weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshLocation {
    /// Triangle index, `2·(i·cells_x + j) + (0 for A, 1 for B)`.
    pub triangle: usize,
    /// The triangle's vertex indices.
    pub vertices: [usize; 3],
    /// Barycentric weights (non-negative, sum 1).
    pub weights: [f64; 3],
}

impl ControlMesh {
    /// A mesh of spacing `spacing` texels over a `width × height` texture.
    ///
    /// # Errors
    /// [`BlendError::InvalidParameter`] for a zero size or a spacing that is not finite and ≥ 1.
    pub fn new(width: usize, height: usize, spacing: f64) -> Result<Self> {
        check_positive("spacing", spacing, false)?;
        if spacing < 1.0 {
            return Err(BlendError::param(
                "spacing",
                spacing,
                "the control mesh spacing must be at least 1 texel",
            ));
        }
        if width < 2 || height < 2 {
            return Err(BlendError::param(
                "texture size",
                format!("{width}×{height}"),
                "a texture must be at least 2×2 texels",
            ));
        }
        let cols = ((width - 1) as f64 / spacing).ceil() as usize + 1;
        let rows = ((height - 1) as f64 / spacing).ceil() as usize + 1;
        Ok(ControlMesh {
            width,
            height,
            spacing,
            cols,
            rows,
        })
    }

    /// Texture width in texels.
    #[must_use]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Texture height in texels.
    #[must_use]
    pub fn height(&self) -> usize {
        self.height
    }

    /// Vertex spacing in texels.
    #[must_use]
    pub fn spacing(&self) -> f64 {
        self.spacing
    }

    /// Vertex columns.
    #[must_use]
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Vertex rows.
    #[must_use]
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of control vertices.
    #[must_use]
    pub fn vertex_count(&self) -> usize {
        self.cols * self.rows
    }

    /// Number of triangles.
    #[must_use]
    pub fn triangle_count(&self) -> usize {
        2 * (self.cols - 1) * (self.rows - 1)
    }

    /// Index of vertex `(row i, column j)`.
    #[must_use]
    pub fn vertex(&self, i: usize, j: usize) -> usize {
        i * self.cols + j
    }

    /// Texel coordinates `(x, y)` of vertex `v`.
    #[must_use]
    pub fn position(&self, v: usize) -> (f64, f64) {
        let (i, j) = (v / self.cols, v % self.cols);
        (j as f64 * self.spacing, i as f64 * self.spacing)
    }

    /// The vertices of triangle `t`.
    #[must_use]
    pub fn triangle(&self, t: usize) -> [usize; 3] {
        let cell = t / 2;
        let cx = self.cols - 1;
        let (i, j) = (cell / cx, cell % cx);
        let v00 = self.vertex(i, j);
        let v11 = self.vertex(i + 1, j + 1);
        if t % 2 == 0 {
            [v00, self.vertex(i, j + 1), v11]
        } else {
            [v00, self.vertex(i + 1, j), v11]
        }
    }

    /// Locates a point given in mesh units (`u = x/s`, `v = y/s`); points outside the mesh are
    /// clamped into it.
    #[must_use]
    pub fn locate_units(&self, u: f64, v: f64) -> MeshLocation {
        let cx = self.cols - 1;
        let cy = self.rows - 1;
        // Truncation of the non-negative value is its floor (and `f64::floor` is a library call
        // on the baseline x86-64 target, in the registration's per-texel loop).
        let j = (u.max(0.0) as usize).min(cx - 1);
        let i = (v.max(0.0) as usize).min(cy - 1);
        let fx = (u - j as f64).clamp(0.0, 1.0);
        let fy = (v - i as f64).clamp(0.0, 1.0);
        let cell = i * cx + j;
        let v00 = self.vertex(i, j);
        let v11 = self.vertex(i + 1, j + 1);
        if fx >= fy {
            MeshLocation {
                triangle: 2 * cell,
                vertices: [v00, self.vertex(i, j + 1), v11],
                weights: [1.0 - fx, fx - fy, fy],
            }
        } else {
            MeshLocation {
                triangle: 2 * cell + 1,
                vertices: [v00, self.vertex(i + 1, j), v11],
                weights: [1.0 - fy, fy - fx, fx],
            }
        }
    }

    /// Locates texel coordinates `(x, y)` (pixel centres at integers).
    #[must_use]
    pub fn locate(&self, x: f64, y: f64) -> MeshLocation {
        self.locate_units(x / self.spacing, y / self.spacing)
    }

    /// Interpolated displacement at `(x, y)` for vertex displacements `phi` (`[dx, dy]` per
    /// vertex, texels).
    ///
    /// # Panics
    /// When `phi` does not hold one entry per vertex.
    #[must_use]
    pub fn displacement(&self, phi: &[[f64; 2]], x: f64, y: f64) -> [f64; 2] {
        assert_eq!(
            phi.len(),
            self.vertex_count(),
            "one displacement per control vertex"
        );
        let loc = self.locate(x, y);
        let mut d = [0.0; 2];
        for k in 0..3 {
            d[0] += loc.weights[k] * phi[loc.vertices[k]][0];
            d[1] += loc.weights[k] * phi[loc.vertices[k]][1];
        }
        d
    }

    /// The dense displacement field `d(x)` of vertex displacements `phi`: an array of shape
    /// `(height, width, 2)` holding `[dx, dy]` per texel.
    ///
    /// # Panics
    /// When `phi` does not hold one entry per vertex.
    #[must_use]
    pub fn dense_field(&self, phi: &[[f64; 2]]) -> Array3<f32> {
        assert_eq!(
            phi.len(),
            self.vertex_count(),
            "one displacement per control vertex"
        );
        let mut field = Array3::<f32>::zeros((self.height, self.width, 2));
        let w = self.width;
        let fill_row = |r: usize, row: &mut [f32]| {
            for c in 0..w {
                let d = self.displacement(phi, c as f64, r as f64);
                row[2 * c] = d[0] as f32;
                row[2 * c + 1] = d[1] as f32;
            }
        };
        let slice = field
            .as_slice_mut()
            .expect("a freshly allocated array is contiguous");
        #[cfg(feature = "rayon")]
        {
            use rayon::prelude::*;
            slice
                .par_chunks_mut(2 * w)
                .enumerate()
                .for_each(|(r, row)| fill_row(r, row));
        }
        #[cfg(not(feature = "rayon"))]
        for (r, row) in slice.chunks_mut(2 * w).enumerate() {
            fill_row(r, row);
        }
        field
    }

    /// The neighbours of vertex `v` along triangle edges.
    pub fn neighbours(&self, v: usize) -> impl Iterator<Item = usize> + '_ {
        let (i, j) = ((v / self.cols) as isize, (v % self.cols) as isize);
        EDGE_OFFSETS.iter().filter_map(move |&(di, dj)| {
            let (ni, nj) = (i + di, j + dj);
            (ni >= 0 && nj >= 0 && (ni as usize) < self.rows && (nj as usize) < self.cols)
                .then(|| self.vertex(ni as usize, nj as usize))
        })
    }

    /// The uniform mesh Laplacian `L` (vertex-count square, CSR, symmetric).
    #[must_use]
    pub fn laplacian(&self) -> CsMat<f64> {
        let n = self.vertex_count();
        let mut tri = TriMat::with_capacity((n, n), 7 * n);
        for v in 0..n {
            let mut deg = 0.0;
            for u in self.neighbours(v) {
                tri.add_triplet(v, u, -1.0);
                deg += 1.0;
            }
            tri.add_triplet(v, v, deg);
        }
        tri.to_csr()
    }

    /// The columns of row `v = i · cols + j` of [`ControlMesh::laplacian`] (the vertex and its
    /// edge neighbours), in its ascending order: the first `m` of the array.
    #[inline]
    fn laplacian_row(&self, i: usize, j: usize) -> ([usize; 7], usize) {
        let mut us = [0usize; 7];
        let mut m = 0;
        for &(di, dj) in &ROW_OFFSETS {
            let (ni, nj) = (i as isize + di, j as isize + dj);
            if ni >= 0 && nj >= 0 && (ni as usize) < self.rows && (nj as usize) < self.cols {
                us[m] = ni as usize * self.cols + nj as usize;
                m += 1;
            }
        }
        (us, m)
    }

    /// The sparsity pattern of [`ControlMesh::laplacian`] (CSR row pointers and column
    /// indices), without building the matrix.
    pub(crate) fn laplacian_pattern(&self) -> (Vec<usize>, Vec<u32>) {
        let n = self.vertex_count();
        let mut ptr = Vec::with_capacity(n + 1);
        let mut col = Vec::with_capacity(7 * n);
        ptr.push(0);
        for v in 0..n {
            let (us, m) = self.laplacian_row(v / self.cols, v % self.cols);
            col.extend(us[..m].iter().map(|&u| u as u32));
            ptr.push(col.len());
        }
        (ptr, col)
    }

    /// `y = (L ⊗ I₂) x` for two interleaved components per vertex (`x[2v]`, `x[2v + 1]`),
    /// by the mesh's stencil: the same products summed in the same order as a CSR product
    /// with [`ControlMesh::laplacian`], hence the same values, without its index loads (the
    /// interior rows vectorise).
    ///
    /// # Panics
    /// When `x` or `y` does not hold two values per vertex.
    pub(crate) fn apply_laplacian2(&self, x: &[f64], y: &mut [f64]) {
        let (rows, cols) = (self.rows, self.cols);
        assert!(
            x.len() == 2 * rows * cols && y.len() == x.len(),
            "two values per control vertex"
        );
        // A border vertex: its row's entries (at most 7, in column order), then the sums.
        let general = |i: usize, j: usize, y: &mut [f64]| {
            let (us, m) = self.laplacian_row(i, j);
            let v = i * cols + j;
            // Every entry but the vertex itself is an edge neighbour.
            let deg = (m - 1) as f64;
            let (mut s0, mut s1) = (0.0, 0.0);
            for &u in &us[..m] {
                let a = if u == v { deg } else { -1.0 };
                s0 += a * x[2 * u];
                s1 += a * x[2 * u + 1];
            }
            y[2 * v] = s0;
            y[2 * v + 1] = s1;
        };
        let c2 = 2 * cols;
        for i in 0..rows {
            if i == 0 || i + 1 == rows || cols < 3 {
                for j in 0..cols {
                    general(i, j, y);
                }
                continue;
            }
            general(i, 0, y);
            // Interior vertices: all 6 neighbours, degree 6; `s + (−1)·x` is `s − x` exactly.
            let (f0, f1) = (2 * (i * cols + 1), 2 * (i * cols + cols - 1));
            let n = f1 - f0;
            let (a, b, c) = (
                &x[f0 - c2 - 2..][..n],
                &x[f0 - c2..][..n],
                &x[f0 - 2..][..n],
            );
            let (d, e) = (&x[f0..][..n], &x[f0 + 2..][..n]);
            let (g, h) = (&x[f0 + c2..][..n], &x[f0 + c2 + 2..][..n]);
            let o = &mut y[f0..f1];
            for k in 0..n {
                o[k] = (((((0.0 - a[k] - b[k]) - c[k]) + 6.0 * d[k]) - e[k]) - g[k]) - h[k];
            }
            general(i, cols - 1, y);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn covers_the_texture_and_weights_sum_to_one() {
        let m = ControlMesh::new(100, 60, 16.0).expect("valid mesh");
        assert_eq!((m.cols(), m.rows()), (8, 5));
        for &(x, y) in &[(0.0, 0.0), (99.0, 59.0), (17.5, 3.25), (50.0, 50.0)] {
            let loc = m.locate(x, y);
            assert_relative_eq!(loc.weights.iter().sum::<f64>(), 1.0, epsilon = 1e-12);
            assert!(loc.weights.iter().all(|&w| w >= -1e-12));
            // The barycentric combination of the vertex positions reproduces the point.
            let (mut px, mut py) = (0.0, 0.0);
            for k in 0..3 {
                let (vx, vy) = m.position(loc.vertices[k]);
                px += loc.weights[k] * vx;
                py += loc.weights[k] * vy;
            }
            assert_relative_eq!(px, x, epsilon = 1e-9);
            assert_relative_eq!(py, y, epsilon = 1e-9);
            assert_eq!(m.triangle(loc.triangle), loc.vertices);
        }
    }

    #[test]
    fn affine_vertex_displacements_interpolate_exactly() {
        let m = ControlMesh::new(40, 30, 8.0).expect("valid mesh");
        let phi: Vec<[f64; 2]> = (0..m.vertex_count())
            .map(|v| {
                let (x, y) = m.position(v);
                [0.1 * x - 0.05 * y + 1.0, 0.02 * x + 0.2 * y - 2.0]
            })
            .collect();
        let field = m.dense_field(&phi);
        for r in 0..30 {
            for c in 0..40 {
                let (x, y) = (c as f64, r as f64);
                assert_relative_eq!(
                    f64::from(field[[r, c, 0]]),
                    0.1 * x - 0.05 * y + 1.0,
                    epsilon = 1e-4
                );
                assert_relative_eq!(
                    f64::from(field[[r, c, 1]]),
                    0.02 * x + 0.2 * y - 2.0,
                    epsilon = 1e-4
                );
            }
        }
    }

    #[test]
    fn laplacian_of_a_constant_is_zero_and_it_is_symmetric() {
        let m = ControlMesh::new(50, 40, 10.0).expect("valid mesh");
        let l = m.laplacian();
        let ones = vec![1.0; m.vertex_count()];
        for (v, row) in l.outer_iterator().enumerate() {
            let s: f64 = row.iter().map(|(u, &a)| a * ones[u]).sum();
            assert_relative_eq!(s, 0.0, epsilon = 1e-12);
            for (u, &a) in row.iter() {
                assert_relative_eq!(l.get(u, v).copied().unwrap_or(0.0), a);
            }
        }
    }

    #[test]
    fn stencil_laplacian_matches_the_matrix_bit_for_bit() {
        for (w, h, s) in [(50, 40, 10.0), (2, 2, 1.0), (9, 33, 4.0), (33, 9, 4.0)] {
            let m = ControlMesh::new(w, h, s).expect("valid mesh");
            let l = m.laplacian();
            let n = m.vertex_count();
            let x: Vec<f64> = (0..2 * n)
                .map(|k| ((k * 37 % 101) as f64 - 50.0) / 7.0)
                .collect();
            let mut y = vec![0.0; 2 * n];
            m.apply_laplacian2(&x, &mut y);
            let (ptr, col) = m.laplacian_pattern();
            assert_eq!(ptr, l.indptr().raw_storage());
            let cols: Vec<usize> = col.iter().map(|&u| u as usize).collect();
            assert_eq!(cols, l.indices());
            for (v, row) in l.outer_iterator().enumerate() {
                let (mut s0, mut s1) = (0.0f64, 0.0f64);
                for (u, &a) in row.iter() {
                    s0 += a * x[2 * u];
                    s1 += a * x[2 * u + 1];
                }
                assert_eq!(
                    (y[2 * v].to_bits(), y[2 * v + 1].to_bits()),
                    (s0.to_bits(), s1.to_bits())
                );
            }
        }
    }

    #[test]
    fn rejects_bad_spacing() {
        assert!(ControlMesh::new(10, 10, 0.5).is_err());
        assert!(ControlMesh::new(10, 10, f64::NAN).is_err());
        assert!(ControlMesh::new(1, 10, 4.0).is_err());
    }
}
