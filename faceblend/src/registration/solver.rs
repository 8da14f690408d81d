//! The Gauss-Newton step of eq. (21): the sparse normal equations on the control mesh and
//! their conjugate-gradient solve.
//!
//! Each step solves `(GᵀG + μ DᵀD ⊗ I₂ + E) δ = Gᵀ r − μ (DᵀD ⊗ I₂) Φ`, where `G` is the
//! per-texel Jacobian of the data term (gathered per triangle by the data term's pass), `D` the
//! control mesh's second differences along its edge directions (the mesh Laplacian split by
//! direction, [`ControlMesh::bending_energy2`]) and `E` the Levenberg-Marquardt damping of
//! [`System::damp`]. `GᵀG` lives in 2 × 2 vertex blocks on the mesh's edge pattern, fixed once
//! per registration; the regulariser is applied matrix-free.

use crate::control_mesh::ControlMesh;

/// Damping floor of the Gauss-Newton step, relative to the mean data diagonal. 0.25 (until
/// 2026-12-15) held the vertices of flat, textureless regions back so much that five steps a
/// level left them far from the fixed point: on OpenCV's own `flow.py` pair (astronaut, ≤ 5 px
/// field; `benches/peer_pair.py`) the end-point error was 0.345 px against DIS medium's 0.187.
/// At 0.01 it is 0.134 px (0.03: 0.150, 0.1: 0.221), the known-warp test pairs gain 8–20 %, the
/// conjugate-gradient solves take about twice the iterations (registration ≈ 1.2× the time).
const DAMPING_FLOOR: f64 = 0.01;

/// Packed upper-triangle index of `(p, q)` in a symmetric 6 × 6 (row-major, `p ≤ q`).
const fn sym_table() -> [[usize; 6]; 6] {
    let mut t = [[0usize; 6]; 6];
    let mut k = 0;
    let mut p = 0;
    while p < 6 {
        let mut q = p;
        while q < 6 {
            t[p][q] = k;
            t[q][p] = k;
            k += 1;
            q += 1;
        }
        p += 1;
    }
    t
}

pub(super) const SYM: [[usize; 6]; 6] = sym_table();
/// Per-triangle accumulator: 21 packed `GᵀG` entries, 6 `Gᵀr` entries.
pub(super) const ACC: usize = 27;

/// The normal-equation system with a pattern fixed once per registration.
///
/// The matrix is `A + μ DᵀD ⊗ I₂`: the data part `A` (`GᵀG` plus the damping) is stored as
/// 2 × 2 blocks, one per vertex and each of its (up to 6) triangle neighbours, in block rows by
/// vertex (the value of scalar entry `(2u + a, 2v + b)` sits at `4k + 2a + b` for block `k`);
/// the regulariser is applied as `Dᵀ (D x)`, one pass over the second differences, without
/// storing `DᵀD`'s 13-block rows.
pub(super) struct System {
    /// Unknowns, `2 · vertices`.
    pub(super) n: usize,
    /// Per vertex, the range of its blocks (`vertices + 1` entries).
    bptr: Vec<usize>,
    /// Column vertex of each block.
    bcol: Vec<u32>,
    /// Value positions of the 6 × 6 block of every triangle.
    tri_pos: Vec<[u32; 36]>,
    /// Value position of each unknown's diagonal entry.
    diag_pos: Vec<usize>,
    /// `(DᵀD)_vv` per vertex, for the preconditioner.
    reg_diag: Vec<f64>,
    /// `(DᵀD)_uv` of each block of the pattern (both components alike).
    reg_near: Vec<f64>,
    /// Per vertex, the range of its couplings to the vertices two edges away (`vertices + 1`
    /// entries), which only `DᵀD` has.
    fptr: Vec<usize>,
    /// Column vertex of each such coupling.
    fcol: Vec<u32>,
    /// `(DᵀD)_uv` of each such coupling.
    reg_far: Vec<f64>,
    /// The mesh, whose stencils apply `D` and `Dᵀ`.
    mesh: ControlMesh,
}

/// `A + μ DᵀD ⊗ I₂` with its values assembled for one solve: the data blocks with `μ DᵀD`
/// added to their diagonals, and `μ DᵀD`'s couplings two edges away. The values are stored in
/// `f32` (a relative change of 10⁻⁷ to a system solved to 10⁻²), so that they and the solve's
/// vectors stay in a core's cache (1024²: 0.6 MB instead of 1.2 MB).
struct Operator<'a> {
    sys: &'a System,
    near: Vec<f32>,
    far: Vec<f32>,
}

impl Operator<'_> {
    /// `y = (A + μ DᵀD ⊗ I₂) x`, gathered row by row.
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        let sys = self.sys;
        for (u, yu) in y.chunks_exact_mut(2).enumerate() {
            // Four independent sums (the x and y columns of the blocks apart), so the adds do
            // not wait on each other.
            let (mut s0, mut s1, mut t0, mut t1) = (0.0, 0.0, 0.0, 0.0);
            let (k0, k1) = (sys.bptr[u], sys.bptr[u + 1]);
            // Zipped slices: one bounds check per block instead of four.
            for (b, &v) in self.near[4 * k0..4 * k1]
                .chunks_exact(4)
                .zip(&sys.bcol[k0..k1])
            {
                let xv = &x[2 * v as usize..2 * v as usize + 2];
                let (x0, x1) = (xv[0], xv[1]);
                s0 += f64::from(b[0]) * x0;
                t0 += f64::from(b[1]) * x1;
                s1 += f64::from(b[2]) * x0;
                t1 += f64::from(b[3]) * x1;
            }
            let (f0, f1) = (sys.fptr[u], sys.fptr[u + 1]);
            for (&k, &v) in self.far[f0..f1].iter().zip(&sys.fcol[f0..f1]) {
                let xv = &x[2 * v as usize..2 * v as usize + 2];
                s0 += f64::from(k) * xv[0];
                t1 += f64::from(k) * xv[1];
            }
            yu[0] = s0 + t0;
            yu[1] = s1 + t1;
        }
    }
}

impl System {
    pub(super) fn new(mesh: &ControlMesh) -> Self {
        let nv = mesh.vertex_count();
        // Every vertex pair of a triangle is a vertex and one of its edge neighbours, which
        // is the pattern of L.
        let (bptr, bcol) = mesh.laplacian_pattern();
        let reg_diag = mesh.bending_diagonal();
        let find = |u: usize, v: usize| -> usize {
            let s = &bcol[bptr[u]..bptr[u + 1]];
            let k = s.binary_search(&(v as u32)).unwrap_or(0);
            debug_assert!(
                s.get(k) == Some(&(v as u32)),
                "triangle pair in the pattern"
            );
            bptr[u] + k
        };
        let tri_pos = (0..mesh.triangle_count())
            .map(|t| {
                let vs = mesh.triangle(t);
                let mut pos = [0u32; 36];
                for pv in 0..3 {
                    for qv in 0..3 {
                        let k = find(vs[pv], vs[qv]);
                        for (a, b) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                            pos[(2 * pv + a) * 6 + 2 * qv + b] = (4 * k + 2 * a + b) as u32;
                        }
                    }
                }
                pos
            })
            .collect();
        let diag_pos = (0..2 * nv)
            .map(|i| 4 * find(i / 2, i / 2) + 3 * (i % 2))
            .collect();
        // DᵀD: each second difference `(a, v, b)` with coefficients `(1, −2, 1)` adds their
        // outer product; `(a, v)` and `(v, b)` are edge neighbours (the pattern), `(a, b)` two
        // edges apart.
        let mut reg_near = vec![0.0; bcol.len()];
        let far_of = |u: usize| mesh.far_neighbours(u);
        let mut fptr = Vec::with_capacity(nv + 1);
        let mut fcol = Vec::with_capacity(6 * nv);
        fptr.push(0);
        for u in 0..nv {
            fcol.extend(far_of(u).into_iter().flatten().map(|v| v as u32));
            fptr.push(fcol.len());
        }
        let mut reg_far = vec![0.0; fcol.len()];
        mesh.for_each_second_difference_of_vertices(|a, v, b| {
            let (idx, c) = ([a, v, b], [1.0, -2.0, 1.0]);
            for p in 0..3 {
                for q in 0..3 {
                    if p + q == 2 && p != 1 {
                        // `(a, b)` or `(b, a)`: two edges apart.
                        let (u, w) = (idx[p], idx[q]);
                        let s = &fcol[fptr[u]..fptr[u + 1]];
                        let k = s.binary_search(&(w as u32)).unwrap_or(0);
                        debug_assert_eq!(s.get(k), Some(&(w as u32)), "far pair in the pattern");
                        reg_far[fptr[u] + k] += c[p] * c[q];
                    } else {
                        reg_near[find(idx[p], idx[q])] += c[p] * c[q];
                    }
                }
            }
        });
        System {
            n: 2 * nv,
            bptr,
            bcol,
            tri_pos,
            diag_pos,
            reg_diag,
            reg_near,
            fptr,
            fcol,
            reg_far,
            mesh: mesh.clone(),
        }
    }

    /// Sums a pass's per-triangle normal equations (`acc[band][triangle of the band's cell
    /// row]`, 21 packed `GᵀG` entries then 6 `Gᵀr` entries, for the bands' cell rows `i` of
    /// `(i, first row, end row)`) into the block values `data` and the right-hand side `rhs`,
    /// both overwritten.
    pub(super) fn gather(
        &self,
        bands: &[(usize, usize, usize)],
        acc: &[Vec<[f64; ACC]>],
        data: &mut [f64],
        rhs: &mut [f64],
    ) {
        data.iter_mut().for_each(|d| *d = 0.0);
        rhs.iter_mut().for_each(|v| *v = 0.0);
        let cx = self.mesh.cols() - 1;
        for (&(i, _, _), acc) in bands.iter().zip(acc) {
            for (tl, a) in acc.iter().enumerate().take(2 * cx) {
                if a[0] == 0.0 && a[3] == 0.0 && a[5] == 0.0 && a[6] == 0.0 {
                    // No texel (or no gradient) in this triangle.
                    if a.iter().all(|&v| v == 0.0) {
                        continue;
                    }
                }
                let t = 2 * i * cx + tl;
                let pos = &self.tri_pos[t];
                for p in 0..6 {
                    for q in 0..6 {
                        data[pos[p * 6 + q] as usize] += a[SYM[p][q]];
                    }
                }
                let vs = self.mesh.triangle(t);
                for p in 0..6 {
                    rhs[2 * vs[p / 2] + p % 2] += a[21 + p];
                }
            }
        }
    }

    /// Levenberg-Marquardt damping of the step where a vertex collects little data (outside
    /// the mask, flat texture): its diagonal in `data` is raised to a floor of
    /// [`DAMPING_FLOOR`] times the mean data diagonal. It changes the path, not the fixed point
    /// (it acts on `δ`, not on `Φ`), and keeps the conjugate-gradient solve well conditioned.
    pub(super) fn damp(&self, data: &mut [f64]) {
        let data_diag: Vec<f64> = self.diag_pos.iter().map(|&k| data[k]).collect();
        let mean_data = data_diag.iter().sum::<f64>() / self.n as f64;
        let floor = DAMPING_FLOOR * mean_data;
        for (&k, &d) in self.diag_pos.iter().zip(&data_diag) {
            data[k] += (floor - d).max(0.0) + 1e-9 * mean_data;
        }
    }

    /// Number of data values (4 per block).
    pub(super) fn data_len(&self) -> usize {
        4 * self.bcol.len()
    }

    /// `y = (DᵀD ⊗ I₂) x`.
    pub(super) fn apply_reg(&self, x: &[f64], y: &mut [f64]) {
        self.mesh.apply_bending2(x, y);
    }

    /// `yₖ = A xₖ` for the data block values `data` alone (no regulariser), for each vector
    /// `xₖ` of `xs`.
    pub(super) fn data_matvec(&self, data: &[f64], xs: &[Vec<f64>], ys: &mut [Vec<f64>]) {
        let op = self.operator(data, 0.0);
        for (x, y) in xs.iter().zip(ys) {
            op.apply(x, y);
        }
    }

    /// The operator `A + μ DᵀD ⊗ I₂` of the data block values `data`.
    fn operator(&self, data: &[f64], mu: f64) -> Operator<'_> {
        let mut near = Vec::with_capacity(data.len());
        for (b, &k) in data.chunks_exact(4).zip(&self.reg_near) {
            near.extend([b[0] + mu * k, b[1], b[2], b[3] + mu * k].map(|v| v as f32));
        }
        Operator {
            sys: self,
            near,
            far: self.reg_far.iter().map(|&k| (mu * k) as f32).collect(),
        }
    }

    /// `‖D Φ‖²` over both components, with `tmp` for `Φ` flattened.
    pub(super) fn reg_energy(&self, phi: &[[f64; 2]], tmp: &mut Vec<f64>) -> f64 {
        tmp.clear();
        tmp.extend(phi.iter().flat_map(|v| [v[0], v[1]]));
        self.mesh.bending_energy2(tmp)
    }

    /// Preconditioned conjugate gradients on `(A + μ DᵀD ⊗ I₂) x = b` from `x = 0`; returns
    /// iterations.
    pub(super) fn solve(
        &self,
        data: &[f64],
        mu: f64,
        b: &[f64],
        x: &mut [f64],
        tol: f64,
        max_it: usize,
    ) -> usize {
        let n = self.n;
        // Block-Jacobi: the inverse of each vertex's 2 × 2 diagonal block (the x–y coupling of
        // its texels' gradients), or of its diagonal where the block is not definite.
        let inv: Vec<[f64; 4]> = self
            .diag_pos
            .chunks_exact(2)
            .enumerate()
            .map(|(u, pos)| {
                let k = mu * self.reg_diag[u];
                let b = &data[pos[0]..pos[0] + 4];
                let (a00, a01, a10, a11) = (b[0] + k, b[1], b[2], b[3] + k);
                let det = a00 * a11 - a01 * a10;
                if a00 > 0.0 && a11 > 0.0 && det > 1e-12 * a00 * a11 {
                    [a11 / det, -a01 / det, -a10 / det, a00 / det]
                } else {
                    let d = |a: f64| if a > 0.0 { 1.0 / a } else { 1.0 };
                    [d(a00), 0.0, 0.0, d(a11)]
                }
            })
            .collect();
        let precondition = |r: &[f64], z: &mut [f64]| {
            for ((zu, ru), m) in z.chunks_exact_mut(2).zip(r.chunks_exact(2)).zip(&inv) {
                zu[0] = m[0] * ru[0] + m[1] * ru[1];
                zu[1] = m[2] * ru[0] + m[3] * ru[1];
            }
        };
        x.iter_mut().for_each(|v| *v = 0.0);
        let mut r = b.to_vec();
        let bnorm = dot(b, b).sqrt();
        if bnorm == 0.0 {
            return 0;
        }
        let mut z = vec![0.0; n];
        precondition(&r, &mut z);
        let mut p = z.clone();
        let mut ap = vec![0.0; n];
        let mut rz = dot(&r, &z);
        let op = self.operator(data, mu);
        for it in 0..max_it {
            facecore::par::yield_point();
            op.apply(&p, &mut ap);
            let pap = dot(&p, &ap);
            if pap <= 0.0 || !pap.is_finite() {
                return it;
            }
            let alpha = rz / pap;
            for i in 0..n {
                x[i] += alpha * p[i];
                r[i] -= alpha * ap[i];
            }
            if dot(&r, &r).sqrt() <= tol * bnorm {
                return it + 1;
            }
            precondition(&r, &mut z);
            let rz_new = dot(&r, &z);
            let beta = rz_new / rz;
            rz = rz_new;
            for i in 0..n {
                p[i] = z[i] + beta * p[i];
            }
        }
        max_it
    }
}

/// `aᵀb`.
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_symmetric_table_is_a_bijection() {
        let mut seen = [false; 21];
        for p in 0..6 {
            for q in p..6 {
                assert!(!seen[SYM[p][q]]);
                seen[SYM[p][q]] = true;
            }
        }
        assert!(seen.iter().all(|&s| s));
    }
}
