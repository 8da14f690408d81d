//! Registration of two transition textures, eq. (21): a control-mesh warp by Gauss-Newton.
//!
//! Finds control-vertex displacements `Φ` minimising
//!
//! ```text
//! E(Φ) = Σ_{x valid} (T_first(x) − T_last(x + d_Φ(x)))²  +  μ ‖L Φ‖²,     μ = λ · s_l² · ḡ_l²
//! ```
//!
//! where `d_Φ` is the barycentric interpolation of `Φ` over the [`ControlMesh`], `L` the mesh
//! Laplacian (applied to the x and y components separately), `s_l` the mesh spacing in texels of
//! the pyramid level and `ḡ_l²` the mean squared gradient of `T_last` over the valid texels of
//! that level. The factor `s_l² ḡ_l²` is about what one vertex collects from the data term, so
//! `λ` is dimensionless: it weighs the regulariser against the data per control vertex, and
//! the same `λ` works at every level, resolution and image contrast.
//!
//! **Solver.** Forward-additive Gauss-Newton: with `G(x) = ∇T_last(x + d) · ∂d/∂Φ` (3 vertices ×
//! 2 components per texel) each step solves the sparse normal equations
//! `(GᵀG + μ LᵀL ⊗ I₂) δ = Gᵀ r − μ (LᵀL ⊗ I₂) Φ` (`GᵀG` assembled in 2 × 2 vertex blocks on
//! the mesh's edge pattern, fixed once; `LᵀL` applied as `L (L x)`) by conjugate gradients
//! with a Jacobi preconditioner; the system has
//! `2 · (#control vertices)` unknowns. A step that raises `E` is halved once, then the level
//! stops. Coarse to fine over a Gaussian pyramid (`facecore::image::Pyramid`); the control mesh
//! is the same at every level (its vertices scaled with the level), so `Φ` carries over without
//! interpolation. Only texels valid in the mask whose warped position lands on a valid texel
//! inside the texture contribute.
//!
//! **Cost.** The system has the same size at every level, so a coarse Gauss-Newton step costs
//! little more than its solve, while a full-resolution step costs a pass over every texel
//! (sample, Jacobian, 27 accumulations) on top. Most of the work therefore happens on the
//! coarse levels ([`RegistrationConfig::iterations`]), the full-resolution level takes
//! [`RegistrationConfig::fine_iterations`] steps (default 1), each solve is inexact
//! ([`RegistrationConfig::cg_tolerance`]), the normal equations of a trial step are gathered
//! only when another step may follow, and the residual of the zero warp is read off without
//! interpolating.
//!
//! Registration runs on grey images (Rec. 601 for colour), by default with each image's mean
//! over the valid texels removed and `T_first` scaled to `T_last`'s standard deviation, so a
//! global brightness or gain change between the clips does not bias the geometry (the
//! remaining colour difference is the cross-dissolve's job, §5.2). Residuals are reported in
//! grey levels of `T_last`.

use facecore::Image;
use ndarray::{Array2, Array3};

use crate::control_mesh::{ControlMesh, MeshLocation};
use crate::error::{BlendError, Result, check_positive};
use crate::pyramid::{Plane, downsample_mask, grey_pyramid, prepare_grey, with_gradients};
use crate::warp::{Sampler, fits_sampler, sample_clamped, sample_first_clamped};

/// Configuration of the registration (eq. 21).
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationConfig {
    /// Regulariser weight `λ` (dimensionless, see the module docs). Default 0.01 (chosen on
    /// the synthetic actor's smile → talk pair and the known-warp pairs of the tests).
    pub lambda: f64,
    /// Control-mesh spacing in texels of the full-resolution texture. Default 16 (65 × 65
    /// vertices at 1024²).
    pub spacing: f64,
    /// Pyramid levels (1 = full resolution only). Default 4, so an 8 texel displacement is
    /// 1 texel at the coarsest level. Fewer are used when a level would be smaller than
    /// [`RegistrationConfig::min_level_size`] or its mesh spacing under 1 texel.
    pub levels: usize,
    /// Gauss-Newton iterations per coarse level at most (the paper's solvers use < 10).
    /// Default 5 (on the bench pair the levels still gain about 0.1% a step after 5; the
    /// end-point error moves from 0.016 to 0.017 texel).
    pub iterations: usize,
    /// Gauss-Newton iterations at full resolution (level 0) at most. Default 1: the coarse
    /// levels have already found the warp to a fraction of a texel (the mesh is the same at
    /// every level), a full-resolution pass costs as much as all coarser levels together, and
    /// further full-resolution steps change the end-point error by about 0.001 texel.
    pub fine_iterations: usize,
    /// A level stops when the largest vertex update is below this many texels of that level.
    /// Default 0.01.
    pub step_tolerance: f64,
    /// A level also stops when an accepted step lowers the energy by less than this fraction.
    /// Default 1e-3.
    pub energy_tolerance: f64,
    /// Relative residual at which the conjugate-gradient solve stops. Default 1e-2: an
    /// inexact Newton step (the next Gauss-Newton step corrects what it leaves), a third of the
    /// CG iterations of 1e-4 for the same end-point error to 0.001 texel.
    pub cg_tolerance: f64,
    /// Conjugate-gradient iterations per solve at most. Default 200.
    pub cg_max_iterations: usize,
    /// Remove each image's mean over the valid texels and match `T_first`'s contrast to
    /// `T_last`'s before registering. Default true.
    pub normalise_brightness: bool,
    /// Smallest side of a pyramid level in texels. Default 32.
    pub min_level_size: usize,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        RegistrationConfig {
            lambda: 0.01,
            spacing: 16.0,
            levels: 4,
            iterations: 5,
            fine_iterations: 1,
            step_tolerance: 0.01,
            energy_tolerance: 1e-3,
            cg_tolerance: 1e-2,
            cg_max_iterations: 200,
            normalise_brightness: true,
            min_level_size: 32,
        }
    }
}

impl RegistrationConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`BlendError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        check_positive("lambda", self.lambda, true)?;
        check_positive("spacing", self.spacing, false)?;
        if self.spacing < 1.0 {
            return Err(BlendError::param(
                "spacing",
                self.spacing,
                "must be at least 1 texel",
            ));
        }
        if self.levels == 0 {
            return Err(BlendError::param(
                "levels",
                self.levels,
                "must be at least 1",
            ));
        }
        check_positive("step_tolerance", self.step_tolerance, false)?;
        check_positive("energy_tolerance", self.energy_tolerance, true)?;
        check_positive("cg_tolerance", self.cg_tolerance, false)?;
        if self.cg_max_iterations == 0 {
            return Err(BlendError::param(
                "cg_max_iterations",
                0,
                "must be at least 1",
            ));
        }
        Ok(())
    }
}

/// Why a pyramid level stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The largest vertex update fell below the step tolerance, or the energy decrease below
    /// the energy tolerance.
    Converged,
    /// The iteration limit was reached.
    MaxIterations,
    /// Neither the full nor the halved step lowered the energy.
    NoDecrease,
    /// No texel of the level was valid (the level was skipped).
    NoData,
}

/// What happened at one pyramid level.
#[derive(Debug, Clone, PartialEq)]
pub struct LevelReport {
    /// Pyramid level (0 = full resolution).
    pub level: usize,
    /// Level width in texels.
    pub width: usize,
    /// Level height in texels.
    pub height: usize,
    /// Valid texels of the level's mask.
    pub valid_texels: usize,
    /// Accepted Gauss-Newton steps.
    pub iterations: usize,
    /// Conjugate-gradient iterations over all solves of the level.
    pub cg_iterations: usize,
    /// Data residual RMS (grey levels) at the start of the level.
    pub rms_before: f64,
    /// Data residual RMS at the end of the level.
    pub rms_after: f64,
    /// Total energy `E` at the end of the level.
    pub energy: f64,
    /// Why the level stopped.
    pub stop: StopReason,
}

/// The outcome of a registration.
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationReport {
    /// Per level, coarsest first.
    pub levels: Vec<LevelReport>,
    /// Accepted Gauss-Newton steps over all levels.
    pub iterations: usize,
    /// Residual RMS of the (grey, brightness-normalised) registration images at full
    /// resolution with no warp.
    pub rms_before: f64,
    /// The same after the warp.
    pub rms_after: f64,
}

/// A registration result: the control mesh, its vertex displacements and the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// The control mesh (full-resolution texels).
    pub mesh: ControlMesh,
    /// Displacement `[dx, dy]` per control vertex, in full-resolution texels: `T_first(x) ≈
    /// T_last(x + d(x))`.
    pub phi: Vec<[f64; 2]>,
    /// What the solver did.
    pub report: RegistrationReport,
}

impl Registration {
    /// The dense displacement field `(height, width, 2)`.
    #[must_use]
    pub fn field(&self) -> Array3<f32> {
        self.mesh.dense_field(&self.phi)
    }
}

/// Damping floor of the Gauss-Newton step, relative to the mean data diagonal. 0.25 (until
/// 2026-12-15) held the vertices of flat, textureless regions back so much that five steps a
/// level left them far from the fixed point: on OpenCV's own `flow.py` pair (astronaut, ≤ 5 px
/// field; `benches/peer_pair.py`) the end-point error was 0.345 px against DIS medium's 0.187.
/// At 0.01 it is 0.134 px (0.03: 0.150, 0.1: 0.221), the known-warp test pairs gain 8–20 %, the
/// conjugate-gradient solves take about twice the iterations (registration ≈ 1.2× the time).
const DAMPING_FLOOR: f64 = 0.01;

/// Minimum number of valid texels for a registration.
pub const MIN_VALID_TEXELS: usize = 16;

/// One pyramid level's data in flat row-major buffers.
struct Level {
    w: usize,
    h: usize,
    /// Full-resolution texels per level texel.
    inv_scale: f64,
    /// `[I, ∂I/∂x, ∂I/∂y]` of `T_last` per texel.
    src: Vec<f32>,
    /// `T_first` per texel.
    tgt: Vec<f32>,
    mask: Vec<bool>,
    valid: usize,
    mean_grad2: f64,
    /// Contiguous texel-row ranges that fall into one control-cell row each.
    bands: Vec<(usize, usize, usize)>,
    /// Per texel column, its control-cell column `j` and fraction `fx` (as
    /// [`ControlMesh::locate_units`] computes them), so a pass locates a texel without a
    /// float-to-integer conversion.
    col_cells: Vec<(usize, f64)>,
}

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

const SYM: [[usize; 6]; 6] = sym_table();
/// Per-triangle accumulator: 21 packed `GᵀG` entries, 6 `Gᵀr` entries.
const ACC: usize = 27;

/// The normal-equation system with a pattern fixed once per registration.
///
/// The matrix is `D + μ LᵀL ⊗ I₂`: the data part `D` (`GᵀG` plus the damping) is stored as
/// 2 × 2 blocks, one per vertex and each of its (up to 6) triangle neighbours, in block rows by
/// vertex (the value of scalar entry `(2u + a, 2v + b)` sits at `4k + 2a + b` for block `k`);
/// the regulariser is applied as `L (L x)` with the 7-point mesh Laplacian (`L` is symmetric),
/// a third of the work of storing `LᵀL`'s 19-block rows.
struct System {
    /// Unknowns, `2 · vertices`.
    n: usize,
    /// Per vertex, the range of its blocks (`vertices + 1` entries).
    bptr: Vec<usize>,
    /// Column vertex of each block.
    bcol: Vec<u32>,
    /// Value positions of the 6 × 6 block of every triangle.
    tri_pos: Vec<[u32; 36]>,
    /// Value position of each unknown's diagonal entry.
    diag_pos: Vec<usize>,
    /// `(LᵀL)_vv` per vertex, for the preconditioner.
    reg_diag: Vec<f64>,
    /// The mesh, whose stencil applies `L`.
    mesh: ControlMesh,
}

impl System {
    fn new(mesh: &ControlMesh) -> Self {
        let nv = mesh.vertex_count();
        // Every vertex pair of a triangle is a vertex and one of its edge neighbours, which
        // is the pattern of L.
        let (bptr, bcol) = mesh.laplacian_pattern();
        // (LᵀL)_vv = Σ_u L_uv² = deg(v)² + deg(v) (L symmetric, off-diagonal entries −1).
        let reg_diag = (0..nv)
            .map(|v| {
                let deg = (bptr[v + 1] - bptr[v] - 1) as f64;
                deg * deg + deg
            })
            .collect();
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
                for p in 0..6 {
                    for q in 0..6 {
                        let k = find(vs[p / 2], vs[q / 2]);
                        pos[p * 6 + q] = (4 * k + 2 * (p % 2) + q % 2) as u32;
                    }
                }
                pos
            })
            .collect();
        let diag_pos = (0..2 * nv)
            .map(|i| 4 * find(i / 2, i / 2) + 3 * (i % 2))
            .collect();
        System {
            n: 2 * nv,
            bptr,
            bcol,
            tri_pos,
            diag_pos,
            reg_diag,
            mesh: mesh.clone(),
        }
    }

    /// Number of data values (4 per block).
    fn data_len(&self) -> usize {
        4 * self.bcol.len()
    }

    /// `y = (L ⊗ I₂) x`.
    fn apply_lap(&self, x: &[f64], y: &mut [f64]) {
        self.mesh.apply_laplacian2(x, y);
    }

    /// `y = (LᵀL ⊗ I₂) x` with `tmp` (`n` values) for `L x`.
    fn apply_reg(&self, x: &[f64], y: &mut [f64], tmp: &mut [f64]) {
        self.apply_lap(x, tmp);
        self.apply_lap(tmp, y);
    }

    /// `y = (D + μ LᵀL ⊗ I₂) x` for the block values `data`, with `tmp` (`n` values). Serial:
    /// it takes a fraction of a millisecond at 1024², less than waking a second thread on a
    /// loaded machine.
    fn matvec(&self, data: &[f64], mu: f64, x: &[f64], y: &mut [f64], tmp: &mut [f64]) {
        self.apply_reg(x, y, tmp);
        for (u, yu) in y.chunks_exact_mut(2).enumerate() {
            // Four independent sums (the x and y columns of the blocks apart), so the adds
            // do not wait on each other.
            let (mut s0, mut s1, mut t0, mut t1) = (0.0, 0.0, 0.0, 0.0);
            let (k0, k1) = (self.bptr[u], self.bptr[u + 1]);
            // Zipped slices: one bounds check per block instead of four.
            for (b, &v) in data[4 * k0..4 * k1].chunks_exact(4).zip(&self.bcol[k0..k1]) {
                let xv = &x[2 * v as usize..2 * v as usize + 2];
                let (x0, x1) = (xv[0], xv[1]);
                s0 += b[0] * x0;
                t0 += b[1] * x1;
                s1 += b[2] * x0;
                t1 += b[3] * x1;
            }
            yu[0] = (s0 + t0) + mu * yu[0];
            yu[1] = (s1 + t1) + mu * yu[1];
        }
    }

    /// `‖L Φ‖²` over both components, with `tmp` (`n` values) for `Φ` and `L Φ`.
    fn reg_energy(&self, phi: &[[f64; 2]], tmp: &mut Vec<f64>) -> f64 {
        tmp.clear();
        tmp.extend(phi.iter().flat_map(|v| [v[0], v[1]]));
        tmp.resize(2 * self.n, 0.0);
        let (x, lx) = tmp.split_at_mut(self.n);
        self.apply_lap(x, lx);
        lx.chunks_exact(2)
            .fold(0.0, |e, s| e + (s[0] * s[0] + s[1] * s[1]))
    }

    /// Preconditioned conjugate gradients on `(D + μ LᵀL ⊗ I₂) x = b` from `x = 0`; returns
    /// iterations.
    fn solve(
        &self,
        data: &[f64],
        mu: f64,
        b: &[f64],
        x: &mut [f64],
        tol: f64,
        max_it: usize,
    ) -> usize {
        let n = self.n;
        let diag: Vec<f64> = self
            .diag_pos
            .iter()
            .enumerate()
            .map(|(i, &k)| {
                let a = data[k] + mu * self.reg_diag[i / 2];
                if a > 0.0 { 1.0 / a } else { 1.0 }
            })
            .collect();
        let mut tmp = vec![0.0; n];
        x.iter_mut().for_each(|v| *v = 0.0);
        let mut r = b.to_vec();
        let bnorm = dot(b, b).sqrt();
        if bnorm == 0.0 {
            return 0;
        }
        let mut z: Vec<f64> = r.iter().zip(&diag).map(|(a, d)| a * d).collect();
        let mut p = z.clone();
        let mut ap = vec![0.0; n];
        let mut rz = dot(&r, &z);
        for it in 0..max_it {
            self.matvec(data, mu, &p, &mut ap, &mut tmp);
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
            for i in 0..n {
                z[i] = r[i] * diag[i];
            }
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

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Result of one pass over a level's texels.
struct Pass {
    cost: f64,
    count: usize,
    /// Per band, `2·cells_x` triangle accumulators (empty when not requested).
    acc: Vec<Vec<[f64; ACC]>>,
}

impl Level {
    /// Cost (and, when `normal_equations`, the per-triangle normal equations) of the warp
    /// `phi_l` over the level's valid texels.
    fn pass(&self, mesh: &ControlMesh, phi_l: &[[f64; 2]], normal_equations: bool) -> Pass {
        let (w, h) = (self.w, self.h);
        if fits_sampler(w, h) {
            // The sampler's cells: the same values as `sample_clamped`'s, without its
            // per-call bounds and saturating conversions.
            let sm = Sampler::<3>::new(&self.src, w, h);
            self.pass_with(
                mesh,
                phi_l,
                normal_equations,
                |x, y| sm.sample_cell(&sm.cell(x, y)),
                |x, y| sm.sample_first(&sm.cell(x, y)),
            )
        } else {
            self.pass_with(
                mesh,
                phi_l,
                normal_equations,
                |x, y| {
                    let mut o = [0.0f32; 3];
                    sample_clamped(&self.src, w, h, 3, x, y, &mut o);
                    o
                },
                |x, y| sample_first_clamped(&self.src, w, h, 3, x, y),
            )
        }
    }

    /// [`Level::pass`] with the samplers of `[I, ∂I/∂x, ∂I/∂y]` and of `I` alone.
    #[allow(clippy::too_many_lines)]
    fn pass_with<S3, S1>(
        &self,
        mesh: &ControlMesh,
        phi_l: &[[f64; 2]],
        normal_equations: bool,
        sample3: S3,
        sample1: S1,
    ) -> Pass
    where
        S3: Fn(f32, f32) -> [f32; 3] + Sync,
        S1: Fn(f32, f32) -> f32 + Sync,
    {
        let cx = mesh.cols() - 1;
        let s = mesh.spacing();
        let (w, h) = (self.w, self.h);
        let band = |&(i, y0, y1): &(usize, usize, usize)| -> (f64, usize, Vec<[f64; ACC]>) {
            let mut acc = if normal_equations {
                vec![[0.0f64; ACC]; 2 * cx]
            } else {
                Vec::new()
            };
            let base = 2 * i * cx;
            let (mut cost, mut count) = (0.0f64, 0usize);
            let mut smp = [0.0f32; 3];
            let cols = mesh.cols();
            // Hoisted integer-to-float conversions (`usize as f64` is several instructions on
            // the baseline x86-64 target); the texel column as a float counts up exactly.
            let (xmax, ymax) = ((w - 1) as f64, (h - 1) as f64);
            for y in y0..y1 {
                let yf = y as f64;
                let mut xf = -1.0f64;
                let vu = ((yf + 0.5) * self.inv_scale - 0.5) / s;
                // The row's cell row and fraction, as `ControlMesh::locate_units` has them.
                let ci = (vu.max(0.0) as usize).min(mesh.rows() - 2);
                debug_assert_eq!(ci, i, "texel row in its band's cell row");
                let fy = (vu - ci as f64).clamp(0.0, 1.0);
                for x in 0..w {
                    xf += 1.0;
                    let idx = y * w + x;
                    if !self.mask[idx] {
                        continue;
                    }
                    let (j, fx) = self.col_cells[x];
                    let v00 = ci * cols + j;
                    let v11 = v00 + cols + 1;
                    let loc = if fx >= fy {
                        MeshLocation {
                            triangle: 2 * (ci * cx + j),
                            vertices: [v00, v00 + 1, v11],
                            weights: [1.0 - fx, fx - fy, fy],
                        }
                    } else {
                        MeshLocation {
                            triangle: 2 * (ci * cx + j) + 1,
                            vertices: [v00, v00 + cols, v11],
                            weights: [1.0 - fy, fy - fx, fx],
                        }
                    };
                    let mut d = [0.0f64; 2];
                    for k in 0..3 {
                        d[0] += loc.weights[k] * phi_l[loc.vertices[k]][0];
                        d[1] += loc.weights[k] * phi_l[loc.vertices[k]][1];
                    }
                    let px = xf + d[0];
                    let py = yf + d[1];
                    if !(px >= 0.0 && py >= 0.0 && px <= xmax && py <= ymax) {
                        continue;
                    }
                    // Nearest texel: `round` of a non-negative value (a library call on the
                    // baseline x86-64 target; adding ½ and truncating differs only within an
                    // ulp of a half-integer). Through `i64`: one truncating conversion, where
                    // `as usize` from a float is a two-way branch for values from 2⁶³ on; the
                    // values are in `[0.5, side)`, so both give the same integer.
                    let (rx, ry) = ((px + 0.5) as i64 as usize, (py + 0.5) as i64 as usize);
                    let (rx, ry) = (rx.min(w - 1), ry.min(h - 1));
                    if !self.mask[ry * w + rx] {
                        continue;
                    }
                    if normal_equations {
                        smp = sample3(px as f32, py as f32);
                    } else {
                        // The cost alone needs only the intensity, not its gradient.
                        smp[0] = sample1(px as f32, py as f32);
                    }
                    let r = f64::from(self.tgt[idx] - smp[0]);
                    cost += r * r;
                    count += 1;
                    if normal_equations {
                        let (gx, gy) = (f64::from(smp[1]), f64::from(smp[2]));
                        let wv = loc.weights;
                        let g = [
                            wv[0] * gx,
                            wv[0] * gy,
                            wv[1] * gx,
                            wv[1] * gy,
                            wv[2] * gx,
                            wv[2] * gy,
                        ];
                        let t = loc.triangle - base;
                        debug_assert!(t < 2 * cx, "texel in its band's cell row");
                        // A fixed-size array: the 27 updates need no bounds checks.
                        let a = &mut acc[t];
                        let mut k = 0;
                        for p in 0..6 {
                            for q in p..6 {
                                a[k] += g[p] * g[q];
                                k += 1;
                            }
                            a[21 + p] += g[p] * r;
                        }
                    }
                }
            }
            (cost, count, acc)
        };
        #[cfg(feature = "rayon")]
        let results: Vec<(f64, usize, Vec<[f64; ACC]>)> = {
            use rayon::prelude::*;
            self.bands.par_iter().map(band).collect()
        };
        #[cfg(not(feature = "rayon"))]
        let results: Vec<(f64, usize, Vec<[f64; ACC]>)> = self.bands.iter().map(band).collect();
        let mut pass = Pass {
            cost: 0.0,
            count: 0,
            acc: Vec::with_capacity(results.len()),
        };
        for (c, n, a) in results {
            pass.cost += c;
            pass.count += n;
            pass.acc.push(a);
        }
        pass
    }
}

impl Level {
    /// The cost of the zero warp: what [`Level::pass`] returns for `Φ = 0` (a texel centre is
    /// sampled exactly), without locating or interpolating anything.
    fn identity_pass(&self) -> Pass {
        let (mut cost, mut count) = (0.0f64, 0usize);
        for (idx, &m) in self.mask.iter().enumerate() {
            if m {
                let r = f64::from(self.tgt[idx] - self.src[3 * idx]);
                cost += r * r;
                count += 1;
            }
        }
        Pass {
            cost,
            count,
            acc: Vec::new(),
        }
    }
}

/// Level data for pyramid level `l` (planes already grey and normalised).
fn build_level(
    last: &Plane,
    first: Vec<f32>,
    mask: Vec<bool>,
    level: usize,
    mesh: &ControlMesh,
) -> Level {
    let (w, h) = (last.w, last.h);
    let src = with_gradients(last);
    let (mut valid, mut g2) = (0usize, 0.0f64);
    for (t, &v) in src.chunks_exact(3).zip(&mask) {
        if v {
            valid += 1;
            g2 += f64::from(t[1] * t[1] + t[2] * t[2]);
        }
    }
    let tgt = first;
    debug_assert_eq!(
        (src.len(), tgt.len(), mask.len()),
        (3 * w * h, w * h, w * h)
    );
    let inv_scale = 2f64.powi(level as i32);
    let s = mesh.spacing();
    let cy = mesh.rows() - 1;
    let cell_row = |y: usize| -> usize {
        let v = ((y as f64 + 0.5) * inv_scale - 0.5) / s;
        (v.max(0.0) as usize).min(cy - 1)
    };
    let mut bands = Vec::new();
    let mut y0 = 0;
    while y0 < h {
        let i = cell_row(y0);
        let mut y1 = y0 + 1;
        while y1 < h && cell_row(y1) == i {
            y1 += 1;
        }
        bands.push((i, y0, y1));
        y0 = y1;
    }
    Level {
        w,
        h,
        inv_scale,
        src,
        tgt,
        mask,
        valid,
        mean_grad2: if valid > 0 { g2 / valid as f64 } else { 0.0 },
        bands,
        col_cells: (0..w)
            .map(|x| {
                let u = ((x as f64 + 0.5) * inv_scale - 0.5) / s;
                let j = (u.max(0.0) as usize).min(mesh.cols() - 2);
                (j, (u - j as f64).clamp(0.0, 1.0))
            })
            .collect(),
    }
}

/// Validates the inputs of a registration or transition.
pub(crate) fn check_inputs(from: &Image, to: &Image, mask: &Array2<bool>) -> Result<()> {
    let (h, w, ch) = from.dim();
    let (h2, w2, ch2) = to.dim();
    if (h2, w2) != (h, w) {
        return Err(BlendError::size(
            "incoming reference texture (T_first)",
            (w, h),
            (w2, h2),
        ));
    }
    if ch2 != ch {
        return Err(BlendError::ChannelMismatch {
            what: "incoming reference texture (T_first)".into(),
            expected: ch,
            found: ch2,
        });
    }
    if ch == 0 {
        return Err(BlendError::ChannelMismatch {
            what: "reference texture".into(),
            expected: 3,
            found: 0,
        });
    }
    if mask.dim() != (h, w) {
        return Err(BlendError::size(
            "validity mask",
            (w, h),
            (mask.dim().1, mask.dim().0),
        ));
    }
    if w < 2 || h < 2 {
        return Err(BlendError::param(
            "texture size",
            format!("{w}×{h}"),
            "at least 2×2 texels",
        ));
    }
    let valid = mask.iter().filter(|&&m| m).count();
    if valid < MIN_VALID_TEXELS {
        return Err(BlendError::EmptyMask {
            width: w,
            height: h,
            valid,
            required: MIN_VALID_TEXELS,
        });
    }
    Ok(())
}

/// Registers `from` (`T_last`, the outgoing clip's reference) onto `to` (`T_first`, the
/// incoming clip's), eq. (21): the result's field `d` satisfies `to(x) ≈ from(x + d(x))` on the
/// valid texels.
///
/// # Errors
/// [`BlendError::SizeMismatch`] / [`BlendError::ChannelMismatch`] for textures or a mask of
/// different sizes, [`BlendError::EmptyMask`] when fewer than [`MIN_VALID_TEXELS`] texels are
/// valid, [`BlendError::InvalidParameter`] for a bad configuration (e.g. non-finite `λ`).
pub fn register(
    from: &Image,
    to: &Image,
    mask: &Array2<bool>,
    cfg: &RegistrationConfig,
) -> Result<Registration> {
    cfg.validate()?;
    check_inputs(from, to, mask)?;
    let (h, w, _) = from.dim();
    let mesh = ControlMesh::new(w, h, cfg.spacing)?;
    let sys = System::new(&mesh);
    let mask0: Vec<bool> = mask.iter().copied().collect();
    let (last, std_last) = prepare_grey(from, &mask0, cfg.normalise_brightness);
    let (mut first, std_first) = prepare_grey(to, &mask0, cfg.normalise_brightness);
    if cfg.normalise_brightness && std_first > 0.0 && std_last > 0.0 {
        // Contrast too: a lighting gain between the clips scales the texture's variations.
        let k = (std_last / std_first) as f32;
        first.data.iter_mut().for_each(|v| *v *= k);
    }

    // How many levels: limited by the image size and by a mesh spacing of at least 1 texel.
    let max_by_spacing = cfg.spacing.log2().floor() as usize + 1;
    let mut levels = cfg.levels.min(max_by_spacing).max(1);
    while levels > 1 && (w.min(h) >> (levels - 1)) < cfg.min_level_size {
        levels -= 1;
    }
    let pyr_last = grey_pyramid(last, levels);
    let mut pyr_first = grey_pyramid(first, levels);
    let levels = pyr_last.len().min(pyr_first.len());
    let mut masks = vec![mask0];
    for l in 1..levels {
        let (p, c) = (&pyr_last[l - 1], &pyr_last[l]);
        let halved = downsample_mask(&masks[l - 1], p.w, p.h, c.w, c.h);
        masks.push(halved);
    }

    let nv = mesh.vertex_count();
    let mut phi = vec![[0.0f64; 2]; nv]; // full-resolution texels
    let mut reports = Vec::with_capacity(levels);
    let mut total_iterations = 0;
    let mut rms_before = f64::NAN;
    let mut rms_after = f64::NAN;
    let mut data = vec![0.0f64; sys.data_len()];
    let mut tmp = vec![0.0f64; sys.n];
    let mut rhs = vec![0.0f64; sys.n];
    let mut delta = vec![0.0f64; sys.n];
    let mut kphi = vec![0.0f64; sys.n];
    let mut ebuf = Vec::with_capacity(2 * sys.n);
    let diag_pos = &sys.diag_pos;

    for l in (0..levels).rev() {
        // Each level is visited once: its target plane and mask move into the level.
        let lv = build_level(
            &pyr_last[l],
            std::mem::take(&mut pyr_first[l].data),
            std::mem::take(&mut masks[l]),
            l,
            &mesh,
        );
        let scale = 1.0 / lv.inv_scale;
        let s_l = cfg.spacing * scale;
        let mu = cfg.lambda * s_l * s_l * lv.mean_grad2.max(1e-12);
        let to_level = |p: &[[f64; 2]]| -> Vec<[f64; 2]> {
            p.iter().map(|v| [v[0] * scale, v[1] * scale]).collect()
        };
        let mut phi_l = to_level(&phi);
        if l == 0 {
            rms_before = rms(&lv.identity_pass());
        }
        if lv.valid == 0 {
            reports.push(LevelReport {
                level: l,
                width: lv.w,
                height: lv.h,
                valid_texels: 0,
                iterations: 0,
                cg_iterations: 0,
                rms_before: f64::NAN,
                rms_after: f64::NAN,
                energy: f64::NAN,
                stop: StopReason::NoData,
            });
            continue;
        }
        let energy = |p: &Pass, phi_l: &[[f64; 2]], buf: &mut Vec<f64>| -> f64 {
            // Normalise the data sum to the level's valid texels so texels leaving the image
            // do not look like an improvement.
            let data = if p.count > 0 {
                p.cost / p.count as f64 * lv.valid as f64
            } else {
                f64::INFINITY
            };
            data + mu * sys.reg_energy(phi_l, buf)
        };
        let max_iterations = if l == 0 {
            cfg.fine_iterations
        } else {
            cfg.iterations
        };
        let mut cur = lv.pass(&mesh, &phi_l, max_iterations > 0);
        let mut e_cur = energy(&cur, &phi_l, &mut ebuf);
        let level_rms_before = rms(&cur);
        let mut iterations = 0;
        let mut cg_iterations = 0;
        let mut stop = StopReason::MaxIterations;
        for it in 0..max_iterations {
            // The normal equations of a trial are needed only if another step may follow.
            let need_next = it + 1 < max_iterations;
            // Assemble (GᵀG + μK + εI) and Gᵀr − μKΦ.
            data.iter_mut().for_each(|d| *d = 0.0);
            rhs.iter_mut().for_each(|v| *v = 0.0);
            let cx = mesh.cols() - 1;
            for (bi, &(i, _, _)) in lv.bands.iter().enumerate() {
                let acc = &cur.acc[bi];
                for tl in 0..2 * cx {
                    let a = &acc[tl];
                    if a[0] == 0.0 && a[3] == 0.0 && a[5] == 0.0 && a[6] == 0.0 {
                        // No texel (or no gradient) in this triangle.
                        if a.iter().all(|&v| v == 0.0) {
                            continue;
                        }
                    }
                    let t = 2 * i * cx + tl;
                    let pos = &sys.tri_pos[t];
                    for p in 0..6 {
                        for q in 0..6 {
                            data[pos[p * 6 + q] as usize] += a[SYM[p][q]];
                        }
                    }
                    let vs = mesh.triangle(t);
                    for p in 0..6 {
                        rhs[2 * vs[p / 2] + p % 2] += a[21 + p];
                    }
                }
            }
            let flat: Vec<f64> = phi_l.iter().flat_map(|v| [v[0], v[1]]).collect();
            sys.apply_reg(&flat, &mut kphi, &mut tmp);
            for (r, &k) in rhs.iter_mut().zip(&kphi) {
                *r -= mu * k;
            }
            // Levenberg-Marquardt damping of the step where a vertex collects little data
            // (outside the mask, flat texture): its diagonal is raised to a floor of
            // `DAMPING_FLOOR` times the mean data diagonal. It changes the path, not the fixed
            // point (it acts on δ, not on Φ), and keeps the CG solve well conditioned.
            let data_diag: Vec<f64> = diag_pos.iter().map(|&k| data[k]).collect();
            let mean_data = data_diag.iter().sum::<f64>() / sys.n as f64;
            let floor = DAMPING_FLOOR * mean_data;
            for (i, &k) in diag_pos.iter().enumerate() {
                data[k] += (floor - data_diag[i]).max(0.0) + 1e-9 * mean_data;
            }
            cg_iterations += sys.solve(
                &data,
                mu,
                &rhs,
                &mut delta,
                cfg.cg_tolerance,
                cfg.cg_max_iterations,
            );
            let max_step = delta.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            // Try the full step, then half of it.
            let mut accepted = false;
            let e_prev = e_cur;
            for frac in [1.0, 0.5] {
                let trial: Vec<[f64; 2]> = phi_l
                    .iter()
                    .enumerate()
                    .map(|(v, p)| [p[0] + frac * delta[2 * v], p[1] + frac * delta[2 * v + 1]])
                    .collect();
                let pass = lv.pass(&mesh, &trial, need_next);
                let e = energy(&pass, &trial, &mut ebuf);
                if e < e_cur {
                    phi_l = trial;
                    cur = pass;
                    e_cur = e;
                    accepted = true;
                    break;
                }
            }
            if !accepted {
                // At the optimum a step of the size of the tolerance changes nothing.
                stop = if max_step < 10.0 * cfg.step_tolerance {
                    StopReason::Converged
                } else {
                    StopReason::NoDecrease
                };
                break;
            }
            iterations += 1;
            if max_step < cfg.step_tolerance || e_prev - e_cur < cfg.energy_tolerance * e_prev {
                stop = StopReason::Converged;
                break;
            }
        }
        total_iterations += iterations;
        let level_rms_after = rms(&cur);
        if l == 0 {
            rms_after = level_rms_after;
        }
        reports.push(LevelReport {
            level: l,
            width: lv.w,
            height: lv.h,
            valid_texels: lv.valid,
            iterations,
            cg_iterations,
            rms_before: level_rms_before,
            rms_after: level_rms_after,
            energy: e_cur,
            stop,
        });
        phi = phi_l.iter().map(|v| [v[0] / scale, v[1] / scale]).collect();
    }
    Ok(Registration {
        mesh,
        phi,
        report: RegistrationReport {
            levels: reports,
            iterations: total_iterations,
            rms_before,
            rms_after,
        },
    })
}

fn rms(p: &Pass) -> f64 {
    if p.count == 0 {
        f64::NAN
    } else {
        (p.cost / p.count as f64).sqrt()
    }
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
