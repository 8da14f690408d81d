//! The data term of eq. (21), `Σ_x (T_first(x) − T_last(x + d_Φ(x)))²`, on one pyramid level:
//! its cost and, per control triangle, the Gauss-Newton normal equations `GᵀG`, `Gᵀr` of its
//! texels (`G(x) = ∇T_last(x + d) · ∂d/∂Φ`, three vertices × two components per texel).
//!
//! Only texels valid in the mask whose warped position lands on a valid texel inside the
//! texture contribute.

use crate::control_mesh::ControlMesh;
use facecore::Par;
use facecore::image::{
    Plane, Sampler, fits_sampler, sample_clamped_f32, sample_first_clamped_f32,
    value_gradients_into,
};

use super::solver::ACC;

/// One pyramid level's data in flat row-major buffers.
pub(super) struct Level {
    pub(super) w: usize,
    pub(super) h: usize,
    /// Full-resolution texels per level texel.
    pub(super) inv_scale: f64,
    /// `[I, ∂I/∂x, ∂I/∂y]` of `T_last` per texel, for the normal equations; empty on a level
    /// made for its cost only ([`build_cost_level`]).
    pub(super) src: Vec<f32>,
    /// `I` of `T_last` per texel: a pass for the cost alone samples this third of the memory.
    pub(super) value: Vec<f32>,
    /// `T_first` per texel.
    pub(super) tgt: Vec<f32>,
    pub(super) mask: Vec<bool>,
    pub(super) valid: usize,
    /// Contiguous texel-row ranges that fall into one control-cell row each.
    pub(super) bands: Vec<(usize, usize, usize)>,
    /// Per texel column, its control-cell column `j` and fraction `fx` (as
    /// [`ControlMesh::locate_units`] computes them), so a pass locates a texel without a
    /// float-to-integer conversion.
    pub(super) col_cells: Vec<(usize, f64)>,
    /// Per control-cell column, its texel columns `[start, end)`.
    pub(super) cell_cols: Vec<(usize, usize)>,
    /// Texel column `x` as a float.
    pub(super) col_x: Vec<f64>,
    /// Whether a pass sums only the texels with `x + y` even, weighted twice (the data term's
    /// unbiased estimate from half the texels; [`super::RegistrationConfig::sparse_min_spacing`]).
    pub(super) sparse: bool,
    /// Whether a pass runs its bands on rayon's pool (the same sums either way: each band is
    /// summed on its own, the bands in order).
    pub(super) par: Par,
}

/// Result of one pass over a level's texels.
pub(super) struct Pass {
    pub(super) cost: f64,
    pub(super) count: usize,
    /// Per band, `2·cells_x` triangle accumulators (empty when not requested).
    pub(super) acc: Vec<Vec<[f64; ACC]>>,
}

impl Level {
    /// Cost (and, when `normal_equations`, the per-triangle normal equations) of the warp
    /// `phi_l` over the level's valid texels.
    pub(super) fn pass(
        &self,
        mesh: &ControlMesh,
        phi_l: &[[f64; 2]],
        normal_equations: bool,
    ) -> Pass {
        let (w, h) = (self.w, self.h);
        if !normal_equations || self.src.is_empty() {
            debug_assert!(!normal_equations, "a cost-only level has no gradients");
            let unused = |_: f32, _: f32| [0.0f32; 3];
            return if fits_sampler(w, h) {
                let sm = Sampler::<1>::new(&self.value, w, h);
                self.pass_either(mesh, phi_l, false, unused, |x, y| {
                    sm.sample_first(&sm.cell(x, y))
                })
            } else {
                self.pass_either(mesh, phi_l, false, unused, |x, y| {
                    sample_first_clamped_f32(&self.value, (w, h, 1), x, y)
                })
            };
        }
        if fits_sampler(w, h) {
            // The sampler's cells: the same values as `sample_clamped_f32`'s, without its
            // per-call bounds and saturating conversions.
            let sm = Sampler::<3>::new(&self.src, w, h);
            self.pass_either(
                mesh,
                phi_l,
                normal_equations,
                |x, y| sm.sample_cell(&sm.cell(x, y)),
                |x, y| sm.sample_first(&sm.cell(x, y)),
            )
        } else {
            self.pass_either(
                mesh,
                phi_l,
                normal_equations,
                |x, y| {
                    let mut o = [0.0f32; 3];
                    sample_clamped_f32(&self.src, (w, h, 3), x, y, &mut o);
                    o
                },
                |x, y| sample_first_clamped_f32(&self.src, (w, h, 3), x, y),
            )
        }
    }

    /// [`Level::pass_with`] compiled with and without the normal equations (the cost alone
    /// then runs in a loop of its own, with registers to spare).
    fn pass_either<S3, S1>(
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
        if normal_equations {
            self.pass_with::<true, _, _>(mesh, phi_l, sample3, sample1)
        } else {
            self.pass_with::<false, _, _>(mesh, phi_l, sample3, sample1)
        }
    }

    /// [`Level::pass`] with the samplers of `[I, ∂I/∂x, ∂I/∂y]` and of `I` alone, with the
    /// normal equations when `NE`.
    ///
    /// A texel row of a control cell splits into a run of the cell's lower triangle
    /// (`fx < fy`) and a run of its upper one (`fx ≥ fy`, `fx` rising along the row). Along a
    /// run the row's `fy` is fixed, so every barycentric weight is `α + β fx` with the run's
    /// constants `α, β`, and so is the displacement `d = d_α + fx d_β`. A run therefore sums
    /// only the moments `Σ fxᵏ g_a g_b` (`k` ≤ 2) and `Σ fxᵏ g_a r` (`k` ≤ 1) of the gradient
    /// `g` and residual `r`, 13 sums in registers, and adds them into the triangle's 27 normal
    /// equations once at its end ([`fold_run`]): the same sums as per-texel products,
    /// regrouped.
    fn pass_with<const NE: bool, S3, S1>(
        &self,
        mesh: &ControlMesh,
        phi_l: &[[f64; 2]],
        sample3: S3,
        sample1: S1,
    ) -> Pass
    where
        S3: Fn(f32, f32) -> [f32; 3] + Sync,
        S1: Fn(f32, f32) -> f32 + Sync,
    {
        let cx = mesh.cols() - 1;
        let cols = mesh.cols();
        let s = mesh.spacing();
        let (w, h) = (self.w, self.h);
        // Hoisted integer-to-float conversions (`usize as f64` is several instructions on
        // the baseline x86-64 target).
        let (xmax, ymax) = ((w - 1) as f64, (h - 1) as f64);
        // A sparse level's sums stand for twice as many texels.
        let weight = if self.sparse { 2.0 } else { 1.0 };
        let band = |&(i, y0, y1): &(usize, usize, usize)| -> (f64, usize, Vec<[f64; ACC]>) {
            // A band is at most a control-cell row of texels (16 rows at 1024²).
            facecore::par::yield_point();
            let mut acc = if NE {
                vec![[0.0f64; ACC]; 2 * cx]
            } else {
                Vec::new()
            };
            let (mut cost, mut count) = (0.0f64, 0usize);
            for y in y0..y1 {
                let yf = y as f64;
                let vu = ((yf + 0.5) * self.inv_scale - 0.5) / s;
                // The row's cell row and fraction, as `ControlMesh::locate_units` has them.
                let ci = (vu.max(0.0) as usize).min(mesh.rows() - 2);
                debug_assert_eq!(ci, i, "texel row in its band's cell row");
                let fy = (vu - ci as f64).clamp(0.0, 1.0);
                let row = y * w;
                for (j, &(xs, xe)) in self.cell_cols.iter().enumerate() {
                    // The lower triangle's run ends where `fx ≥ fy` starts.
                    let split = xs + self.col_cells[xs..xe].partition_point(|c| c.1 < fy);
                    let v00 = ci * cols + j;
                    let v11 = v00 + cols + 1;
                    for (upper, x0, x1) in [(false, xs, split), (true, split, xe)] {
                        if x0 == x1 {
                            continue;
                        }
                        // Weights `α + β fx`: upper `(1 − fx, fx − fy, fy)` on
                        // `(v00, v00 + 1, v11)`, lower `(1 − fy, fy − fx, fx)` on
                        // `(v00, v00 + cols, v11)`.
                        let (tri, vs, alpha, beta) = if upper {
                            (2 * j, [v00, v00 + 1, v11], [1.0, -fy, fy], [-1.0, 1.0, 0.0])
                        } else {
                            (
                                2 * j + 1,
                                [v00, v00 + cols, v11],
                                [1.0 - fy, fy, 0.0],
                                [0.0, -1.0, 1.0],
                            )
                        };
                        let mut da = [0.0f64; 2];
                        let mut db = [0.0f64; 2];
                        for k in 0..3 {
                            let p = phi_l[vs[k]];
                            da[0] += alpha[k] * p[0];
                            da[1] += alpha[k] * p[1];
                            db[0] += beta[k] * p[0];
                            db[1] += beta[k] * p[1];
                        }
                        let mut m = Moments::default();
                        // A sparse level takes the texels with `x + y` even.
                        let first = if self.sparse { x0 + (x0 + y) % 2 } else { x0 };
                        for x in (first..x1).step_by(1 + usize::from(self.sparse)) {
                            let idx = row + x;
                            if !self.mask[idx] {
                                continue;
                            }
                            let fx = self.col_cells[x].1;
                            let px = self.col_x[x] + da[0] + fx * db[0];
                            let py = yf + da[1] + fx * db[1];
                            if !(px >= 0.0 && py >= 0.0 && px <= xmax && py <= ymax) {
                                continue;
                            }
                            // Nearest texel: `round` of a non-negative value (a library call
                            // on the baseline x86-64 target; adding ½ and truncating differs
                            // only within an ulp of a half-integer). Through `i64`: one
                            // truncating conversion, where `as usize` from a float is a
                            // two-way branch for values from 2⁶³ on; the values are in
                            // `[0.5, side)`, so both give the same integer.
                            let rx = ((px + 0.5) as i64 as usize).min(w - 1);
                            let ry = ((py + 0.5) as i64 as usize).min(h - 1);
                            if !self.mask[ry * w + rx] {
                                continue;
                            }
                            if NE {
                                let smp = sample3(px as f32, py as f32);
                                let r = f64::from(self.tgt[idx] - smp[0]);
                                m.add(fx, f64::from(smp[1]), f64::from(smp[2]), r);
                            } else {
                                // The cost alone needs only the intensity, not its gradient.
                                let r = f64::from(self.tgt[idx] - sample1(px as f32, py as f32));
                                m.cost += r * r;
                                m.count += 1;
                            }
                        }
                        cost += m.cost;
                        count += m.count;
                        if NE && m.count > 0 {
                            fold_run(&mut acc[tri], &m, alpha, beta, weight);
                        }
                    }
                }
            }
            (cost, count, acc)
        };
        // Without the `rayon` feature `Par::Rayon` runs serially, as facecore's kernels do.
        let results: Vec<(f64, usize, Vec<[f64; ACC]>)> = match self.par {
            #[cfg(feature = "rayon")]
            Par::Rayon => {
                use rayon::prelude::*;
                self.bands.par_iter().map(band).collect()
            }
            _ => self.bands.iter().map(band).collect(),
        };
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
    /// sampled exactly, over the same texels), without locating or interpolating anything.
    pub(super) fn identity_pass(&self) -> Pass {
        let (mut cost, mut count) = (0.0f64, 0usize);
        let step = 1 + usize::from(self.sparse);
        for y in 0..self.h {
            // A sparse level's passes see the texels with `x + y` even.
            let first = if self.sparse { y % 2 } else { 0 };
            for idx in (y * self.w + first..(y + 1) * self.w).step_by(step) {
                if self.mask[idx] {
                    let r = f64::from(self.tgt[idx] - self.value[idx]);
                    cost += r * r;
                    count += 1;
                }
            }
        }
        Pass {
            cost,
            count,
            acc: Vec::new(),
        }
    }
}

/// Level data for pyramid level `level` (planes already grey and normalised), its kernels
/// and passes with `par`, on every texel or (`sparse`) on half of them.
pub(super) fn build_level(
    last: Plane,
    first: Vec<f32>,
    mask: Vec<bool>,
    (level, sparse): (usize, bool),
    mesh: &ControlMesh,
    par: Par,
) -> Level {
    let mut src = Vec::new();
    value_gradients_into(&last, &mut src, par);
    let at = LevelPlace { level, sparse, par };
    level_of(last.size(), src, last.into_vec(), first, mask, at, mesh)
}

/// Level data at full resolution for the cost of a warp only ([`Level::pass`] without the
/// normal equations, [`Level::identity_pass`]): `T_last`'s values without their gradients.
pub(super) fn build_cost_level(
    last: Plane,
    first: Vec<f32>,
    mask: Vec<bool>,
    mesh: &ControlMesh,
    par: Par,
) -> Level {
    let size = last.size();
    let at = LevelPlace {
        level: 0,
        sparse: false,
        par,
    };
    level_of(size, Vec::new(), last.into_vec(), first, mask, at, mesh)
}

/// Which pyramid level a [`Level`] is, whether it is sparse, and the parallelism of its
/// passes.
struct LevelPlace {
    level: usize,
    sparse: bool,
    par: Par,
}

/// The level of `src` (`[I, ∂I/∂x, ∂I/∂y]` per texel, or nothing) and `value` against `tgt`.
fn level_of(
    (w, h): (usize, usize),
    src: Vec<f32>,
    value: Vec<f32>,
    tgt: Vec<f32>,
    mask: Vec<bool>,
    LevelPlace { level, sparse, par }: LevelPlace,
    mesh: &ControlMesh,
) -> Level {
    let valid = mask.iter().filter(|&&v| v).count();
    debug_assert!(
        src.is_empty() || src.len() == 3 * w * h,
        "[I, ∂I/∂x, ∂I/∂y] per texel"
    );
    debug_assert_eq!((value.len(), tgt.len(), mask.len()), (w * h, w * h, w * h));
    let inv_scale = 2f64.powi(level as i32);
    let s = mesh.spacing();
    let cy = mesh.rows() - 1;
    let cell_row = |y: usize| -> usize {
        let v = ((y as f64 + 0.5) * inv_scale - 0.5) / s;
        (v.max(0.0) as usize).min(cy - 1)
    };
    let col_cells: Vec<(usize, f64)> = (0..w)
        .map(|x| {
            let u = ((x as f64 + 0.5) * inv_scale - 0.5) / s;
            let j = (u.max(0.0) as usize).min(mesh.cols() - 2);
            (j, (u - j as f64).clamp(0.0, 1.0))
        })
        .collect();
    // The cell column rises with the texel column, so each cell's columns are one range.
    let mut cell_cols = vec![(0usize, 0usize); mesh.cols() - 1];
    for (x, &(j, _)) in col_cells.iter().enumerate() {
        if cell_cols[j].1 == 0 {
            cell_cols[j].0 = x;
        }
        cell_cols[j].1 = x + 1;
    }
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
        value,
        tgt,
        mask,
        valid,
        bands,
        cell_cols,
        col_cells,
        col_x: (0..w).map(|x| x as f64).collect(),
        sparse,
        par,
    }
}

/// The data term of a pass, normalised to the level's `valid` texels, so texels leaving the
/// image do not look like an improvement.
pub(super) fn data_energy(p: &Pass, valid: usize) -> f64 {
    if p.count > 0 {
        p.cost / p.count as f64 * valid as f64
    } else {
        f64::INFINITY
    }
}

/// The sums of one run of texels of a triangle along a row (see [`Level::pass`]'s
/// `pass_with`): cost, count and the moments of `fx` against the gradient products.
#[derive(Default)]
struct Moments {
    cost: f64,
    count: usize,
    /// `Σ fxᵏ [gx², gx gy, gy²]` for `k` = 0, 1, 2.
    gg: [[f64; 3]; 3],
    /// `Σ fxᵏ [gx r, gy r]` for `k` = 0, 1.
    gr: [[f64; 2]; 2],
}

impl Moments {
    #[inline(always)]
    fn add(&mut self, fx: f64, gx: f64, gy: f64, r: f64) {
        self.cost += r * r;
        self.count += 1;
        let p = [gx * gx, gx * gy, gy * gy];
        let q = [gx * r, gy * r];
        for a in 0..3 {
            self.gg[0][a] += p[a];
            self.gg[1][a] += fx * p[a];
            self.gg[2][a] += fx * fx * p[a];
        }
        for a in 0..2 {
            self.gr[0][a] += q[a];
            self.gr[1][a] += fx * q[a];
        }
    }
}

/// Adds `weight` times a run's moments into its triangle's normal equations (21 packed `GᵀG`
/// entries, 6 `Gᵀr`): with weights `w_p = α_p + β_p fx`, `Σ w_p w_q g_a g_b = α_p α_q S₀ +
/// (α_p β_q + β_p α_q) S₁ + β_p β_q S₂` and `Σ w_p g_a r = α_p R₀ + β_p R₁`.
fn fold_run(acc: &mut [f64; ACC], m: &Moments, alpha: [f64; 3], beta: [f64; 3], weight: f64) {
    // `gg`'s index of the gradient product `g_a g_b`.
    const AB: [[usize; 2]; 2] = [[0, 1], [1, 2]];
    let mut k = 0;
    for pp in 0..6 {
        let (p, a) = (pp / 2, pp % 2);
        for qq in pp..6 {
            let (q, b) = (qq / 2, qq % 2);
            let c = AB[a][b];
            acc[k] += weight
                * (alpha[p] * alpha[q] * m.gg[0][c]
                    + (alpha[p] * beta[q] + beta[p] * alpha[q]) * m.gg[1][c]
                    + beta[p] * beta[q] * m.gg[2][c]);
            k += 1;
        }
        acc[21 + pp] += weight * (alpha[p] * m.gr[0][a] + beta[p] * m.gr[1][a]);
    }
}
