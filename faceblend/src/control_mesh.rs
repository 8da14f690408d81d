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
//! `L·1 = 0`, so `‖LΦ‖²` does not penalise a constant shift.
//!
//! At an interior vertex the umbrella stencil is the sum of the second differences along the
//! triangulation's three edge directions `e ∈ {(0, 1), (1, 0), (1, 1)}`:
//! `(LΦ)_v = −Σ_e (Φ_{v−e} − 2 Φ_v + Φ_{v+e})`. At a border vertex some neighbours are missing
//! and the row no longer vanishes on a linear field (it measures the field's slope across the
//! border). The registration's regulariser therefore uses the second differences themselves,
//! each only where both its neighbours exist (the mesh's bending energy,
//! [`ControlMesh::bending_energy2`]): `Σ_e Σ_v ‖Φ_{v−e} − 2 Φ_v + Φ_{v+e}‖²`. It vanishes exactly
//! on the affine fields (a field linear along rows, columns and diagonals is affine), at the
//! border too, and penalises what the umbrella stencil sees in the interior.

use facecore::Par;
use ndarray::Array3;
use sprs::{CsMat, TriMat};

use crate::error::{BlendError, Result, check_positive};

/// The neighbour offsets `(di, dj)` of a vertex along the triangulation's edges.
pub const EDGE_OFFSETS: [(isize, isize); 6] = [(0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (1, 1)];

/// The triangulation's edge directions `(di, dj)`, one per pair of opposite edge neighbours: the
/// directions of the bending energy's second differences.
const EDGE_DIRECTIONS: [(usize, usize); 3] = [(0, 1), (1, 0), (1, 1)];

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
    /// `(height, width, 2)` holding `[dx, dy]` per texel, in bands of rows on rayon's pool with
    /// [`Par::Rayon`] (the same values as with [`Par::Seq`]).
    ///
    /// # Panics
    /// When `phi` does not hold one entry per vertex.
    #[must_use]
    pub fn dense_field(&self, phi: &[[f64; 2]], par: Par) -> Array3<f32> {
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
        facecore::par::for_rows(par, slice, 2 * w, fill_row);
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

    /// The second differences `Φ_{v−e} − 2 Φ_v + Φ_{v+e}` of two interleaved components per
    /// vertex (`x[2v]`, `x[2v + 1]`) along each edge direction `e`, for every vertex whose two
    /// neighbours along `e` exist: `f(v − e, v, v + e, [s₀, s₁])` per such vertex and direction.
    #[inline]
    fn for_each_second_difference(
        &self,
        x: &[f64],
        mut f: impl FnMut(usize, usize, usize, [f64; 2]),
    ) {
        self.for_each_second_difference_of_vertices(|a, v, b| {
            let s0 = x[2 * a] - 2.0 * x[2 * v] + x[2 * b];
            let s1 = x[2 * a + 1] - 2.0 * x[2 * v + 1] + x[2 * b + 1];
            f(a, v, b, [s0, s1]);
        });
    }

    /// The bending energy `Σ_e Σ_v ‖Φ_{v−e} − 2 Φ_v + Φ_{v+e}‖²` of two interleaved components
    /// per vertex (the module docs): zero exactly for affine fields.
    ///
    /// # Panics
    /// When `x` does not hold two values per vertex.
    #[must_use]
    pub fn bending_energy2(&self, x: &[f64]) -> f64 {
        assert_eq!(
            x.len(),
            2 * self.vertex_count(),
            "two values per control vertex"
        );
        let mut e = 0.0;
        self.for_each_second_difference(x, |_, _, _, s| e += s[0] * s[0] + s[1] * s[1]);
        e
    }

    /// `y = (DᵀD ⊗ I₂) x`, the gradient of half the bending energy, with `D` the stacked second
    /// differences of [`ControlMesh::bending_energy2`]; `y` is overwritten.
    ///
    /// # Panics
    /// When `x` or `y` does not hold two values per vertex.
    pub fn apply_bending2(&self, x: &[f64], y: &mut [f64]) {
        assert!(
            x.len() == 2 * self.vertex_count() && y.len() == x.len(),
            "two values per control vertex"
        );
        y.iter_mut().for_each(|v| *v = 0.0);
        self.for_each_second_difference(x, |a, v, b, s| {
            for k in 0..2 {
                y[2 * a + k] += s[k];
                y[2 * v + k] -= 2.0 * s[k];
                y[2 * b + k] += s[k];
            }
        });
    }

    /// `DᵀD` as a sparse `vertices × vertices` matrix (the same for both components), with
    /// `D` the stacked second differences of [`ControlMesh::bending_energy2`]: a vertex couples
    /// to itself, its edge neighbours and the vertices two edges away along an edge direction.
    #[must_use]
    pub fn bending_matrix(&self) -> CsMat<f64> {
        let n = self.vertex_count();
        let mut tri = TriMat::with_capacity((n, n), 27 * n);
        self.for_each_second_difference_of_vertices(|a, v, b| {
            let (idx, c) = ([a, v, b], [1.0, -2.0, 1.0]);
            for p in 0..3 {
                for q in 0..3 {
                    tri.add_triplet(idx[p], idx[q], c[p] * c[q]);
                }
            }
        });
        tri.to_csr()
    }

    /// The vertices two edges away from vertex `u` along an edge direction, in ascending
    /// order (`None` where the mesh ends): the couplings of `DᵀD` outside the pattern of `L`.
    #[must_use]
    pub(crate) fn far_neighbours(&self, u: usize) -> [Option<usize>; 6] {
        let (i, j) = ((u / self.cols) as isize, (u % self.cols) as isize);
        // Ascending vertex order: rows first, then columns.
        let offsets: [(isize, isize); 6] = [(-2, -2), (-2, 0), (0, -2), (0, 2), (2, 0), (2, 2)];
        offsets.map(|(di, dj)| {
            let (ni, nj) = (i + di, j + dj);
            (ni >= 0 && nj >= 0 && (ni as usize) < self.rows && (nj as usize) < self.cols)
                .then(|| ni as usize * self.cols + nj as usize)
        })
    }

    /// `f(v − e, v, v + e)` for every vertex `v` and edge direction `e` whose second
    /// difference exists (both neighbours along `e` do).
    #[inline]
    pub(crate) fn for_each_second_difference_of_vertices(
        &self,
        mut f: impl FnMut(usize, usize, usize),
    ) {
        let (rows, cols) = (self.rows, self.cols);
        for &(di, dj) in &EDGE_DIRECTIONS {
            let step = di * cols + dj;
            for i in di..rows - di {
                for j in dj..cols - dj {
                    let v = i * cols + j;
                    f(v - step, v, v + step);
                }
            }
        }
    }

    /// The diagonal of `DᵀD` per vertex (the same for both components): 4 for every second
    /// difference centred on the vertex, 1 for every one it ends.
    #[must_use]
    pub fn bending_diagonal(&self) -> Vec<f64> {
        let mut d = vec![0.0; self.vertex_count()];
        self.for_each_second_difference_of_vertices(|a, v, b| {
            d[a] += 1.0;
            d[v] += 4.0;
            d[b] += 1.0;
        });
        d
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
        let field = m.dense_field(&phi, Par::Seq);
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
    fn laplacian_pattern_matches_the_matrix() {
        for (w, h, s) in [(50, 40, 10.0), (2, 2, 1.0), (9, 33, 4.0), (33, 9, 4.0)] {
            let m = ControlMesh::new(w, h, s).expect("valid mesh");
            let l = m.laplacian();
            let (ptr, col) = m.laplacian_pattern();
            assert_eq!(ptr, l.indptr().raw_storage());
            let cols: Vec<usize> = col.iter().map(|&u| u as usize).collect();
            assert_eq!(cols, l.indices());
        }
    }

    /// A field `[a·x + b·y + c, d·x + e·y + f]` at the vertices, flattened.
    fn affine_field(m: &ControlMesh, p: [f64; 6]) -> Vec<f64> {
        (0..m.vertex_count())
            .flat_map(|v| {
                let (x, y) = m.position(v);
                [p[0] * x + p[1] * y + p[2], p[3] * x + p[4] * y + p[5]]
            })
            .collect()
    }

    #[test]
    fn bending_energy_vanishes_on_affine_fields_border_included() {
        for (w, h, s) in [(50, 40, 10.0), (9, 33, 4.0), (3, 3, 1.0)] {
            let m = ControlMesh::new(w, h, s).expect("valid mesh");
            let x = affine_field(&m, [0.01, -0.3, 4.0, 0.2, 0.05, -7.0]);
            assert_relative_eq!(m.bending_energy2(&x), 0.0, epsilon = 1e-18);
            let mut y = vec![1.0; x.len()];
            m.apply_bending2(&x, &mut y);
            assert!(y.iter().all(|v| v.abs() < 1e-12), "DᵀD of an affine field");
            // The umbrella Laplacian, in contrast, does not vanish on it at the border.
            let l = m.laplacian();
            let worst = l.outer_iterator().fold(0.0f64, |m, row| {
                let s: f64 = row.iter().map(|(u, &a)| a * x[2 * u]).sum();
                m.max(s.abs())
            });
            assert!(worst > 1e-6, "umbrella rows at the border");
        }
    }

    #[test]
    fn bending_energy_of_a_quadratic_is_its_second_differences() {
        // Φ = (x², 0) on a unit mesh: every row and diagonal second difference is 2, every
        // column one 0.
        let m = ControlMesh::new(5, 4, 1.0).expect("valid mesh");
        let x: Vec<f64> = (0..m.vertex_count())
            .flat_map(|v| {
                let (px, _) = m.position(v);
                [px * px, 0.0]
            })
            .collect();
        let (rows, cols) = (m.rows() as f64, m.cols() as f64);
        let along_rows = rows * (cols - 2.0);
        let along_diagonals = (rows - 2.0) * (cols - 2.0);
        assert_relative_eq!(
            m.bending_energy2(&x),
            4.0 * (along_rows + along_diagonals),
            epsilon = 1e-9
        );
    }

    #[test]
    fn bending_operator_is_the_energy_gradient_and_its_diagonal() {
        let m = ControlMesh::new(9, 33, 4.0).expect("valid mesh");
        let n = 2 * m.vertex_count();
        let x: Vec<f64> = (0..n)
            .map(|k| ((k * 37 % 101) as f64 - 50.0) / 7.0)
            .collect();
        let mut y = vec![0.0; n];
        m.apply_bending2(&x, &mut y);
        // xᵀ DᵀD x = ‖D x‖².
        let xy: f64 = x.iter().zip(&y).map(|(a, b)| a * b).sum();
        assert_relative_eq!(xy, m.bending_energy2(&x), max_relative = 1e-12);
        // Symmetric: uᵀ DᵀD w = wᵀ DᵀD u, and the diagonal is eᵢᵀ DᵀD eᵢ.
        let w: Vec<f64> = (0..n)
            .map(|k| ((k * 53 % 89) as f64 - 44.0) / 5.0)
            .collect();
        let mut z = vec![0.0; n];
        m.apply_bending2(&w, &mut z);
        let a: f64 = x.iter().zip(&z).map(|(p, q)| p * q).sum();
        let b: f64 = w.iter().zip(&y).map(|(p, q)| p * q).sum();
        assert_relative_eq!(a, b, max_relative = 1e-12);
        // The assembled matrix is the operator, for each component apart.
        let k = m.bending_matrix();
        for (v, row) in k.outer_iterator().enumerate() {
            for c in 0..2 {
                let kx: f64 = row.iter().map(|(u, &a)| a * x[2 * u + c]).sum();
                assert_relative_eq!(kx, y[2 * v + c], epsilon = 1e-9);
            }
        }
        let diag = m.bending_diagonal();
        for v in [0, 5, 17, m.vertex_count() - 1] {
            let mut e = vec![0.0; n];
            e[2 * v + 1] = 1.0;
            assert_relative_eq!(m.bending_energy2(&e), diag[v], epsilon = 1e-12);
        }
    }

    #[test]
    fn rejects_bad_spacing() {
        assert!(ControlMesh::new(10, 10, 0.5).is_err());
        assert!(ControlMesh::new(10, 10, f64::NAN).is_err());
        assert!(ControlMesh::new(1, 10, 4.0).is_err());
    }
}
