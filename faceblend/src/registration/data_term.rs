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
    /// Whether passes may gather the normal equations (not on a level made for its cost
    /// only, [`build_cost_level`]).
    pub(super) gradients: bool,
    /// `[I, ∂I/∂x, ∂I/∂y]` of `T_last` per texel, only on a level too large for facecore's
    /// [`Sampler`]; otherwise the normal equations sample the value and its central
    /// differences from `value` itself ([`Sampler::sample_value_gradient`], the same bits).
    pub(super) src: Vec<f32>,
    /// `I` of `T_last` per texel.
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
    /// Per texel column, its fraction `fx` (as in `col_cells`) and `x` as a float.
    pub(super) col_fx: Vec<[f64; 2]>,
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
        // The sampler's cells: the same values as `sample_clamped_f32`'s (of the gradient
        // buffer, for the normal equations), without its per-call bounds and saturating
        // conversions.
        let sm = fits_sampler(w, h).then(|| Sampler::<1>::new(&self.value, w, h));
        if !normal_equations || !self.gradients {
            debug_assert!(!normal_equations, "a cost-only level has no gradients");
            let unused = |_: f32, _: f32| [0.0f32; 3];
            return match sm {
                Some(sm) => self.pass_with::<false, _, _>(mesh, phi_l, unused, |x, y| {
                    sm.sample_first(&sm.cell(x, y))
                }),
                None => self.pass_with::<false, _, _>(mesh, phi_l, unused, |x, y| {
                    sample_first_clamped_f32(&self.value, (w, h, 1), x, y)
                }),
            };
        }
        // With the normal equations a pass reads the value from the 3-channel sample.
        let unused = |_: f32, _: f32| 0.0f32;
        match sm {
            Some(sm) => self.pass_with::<true, _, _>(
                mesh,
                phi_l,
                |x, y| sm.sample_value_gradient(&sm.cell(x, y)),
                unused,
            ),
            None => self.pass_with::<true, _, _>(
                mesh,
                phi_l,
                |x, y| {
                    let mut o = [0.0f32; 3];
                    sample_clamped_f32(&self.src, (w, h, 3), x, y, &mut o);
                    o
                },
                unused,
            ),
        }
    }

    /// [`Level::pass`] with the samplers of `[I, ∂I/∂x, ∂I/∂y]` and of `I` alone, with the
    /// normal equations when `NE` (compiled apart, so the cost alone runs in a loop of its
    /// own, with registers to spare).
    ///
    /// A texel row of a control cell splits into a run of the cell's lower triangle
    /// (`fx < fy`) and a run of its upper one (`fx ≥ fy`, `fx` rising along the row). Along a
    /// run the row's `fy` is fixed, so every barycentric weight is `α + β fx` with the run's
    /// constants `α, β`, and so is the displacement `d = d_α + fx d_β`. A run therefore sums
    /// only the moments `Σ fxᵏ g_a g_b` (`k` ≤ 2) and `Σ fxᵏ g_a r` (`k` ≤ 1) of the gradient
    /// `g` and residual `r`, 13 sums in registers, and adds them, times powers of `fy`, into
    /// its triangle's 24 moments of the band ([`add_run`]); those go into the triangle's 27
    /// normal equations once per band ([`fold_band`]). The same sums as per-texel products,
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
            // Per triangle of the band's cell row, the moments of its runs (`BandMoments`).
            let mut mom = if NE {
                vec![[0.0f64; BAND_MOMENTS]; 2 * cx]
            } else {
                Vec::new()
            };
            let mut hit = vec![false; if NE { 2 * cx } else { 0 }];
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
                        let step = 1 + usize::from(self.sparse);
                        let mut x = if self.sparse { x0 + (x0 + y) % 2 } else { x0 };
                        while x < x1 {
                            let idx = row + x;
                            let [fx, xf] = self.col_fx[x];
                            x += step;
                            if !self.mask[idx] {
                                continue;
                            }
                            let px = xf + da[0] + fx * db[0];
                            let py = yf + da[1] + fx * db[1];
                            if !self.lands(px, py, xmax, ymax) {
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
                            add_run(&mut mom[tri], &m, fy);
                            hit[tri] = true;
                        }
                    }
                }
            }
            let mut acc = Vec::new();
            if NE {
                acc = vec![[0.0f64; ACC]; 2 * cx];
                for (t, (a, m)) in acc.iter_mut().zip(&mom).enumerate() {
                    if hit[t] {
                        fold_band(a, m, t % 2 == 0, weight);
                    }
                }
            }
            (cost, count, acc)
        };
        let results = self.map_bands(band);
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
    /// `f` of each band of rows, in order; on rayon's pool with [`Par::Rayon`] (serially
    /// without the `rayon` feature, as facecore's kernels do).
    fn map_bands<T: Send>(&self, f: impl Fn(&(usize, usize, usize)) -> T + Sync + Send) -> Vec<T> {
        match self.par {
            #[cfg(feature = "rayon")]
            Par::Rayon => {
                use rayon::prelude::*;
                self.bands.par_iter().map(f).collect()
            }
            _ => self.bands.iter().map(f).collect(),
        }
    }

    /// Whether a texel warped to `(px, py)` counts: inside the texture (`[0, xmax] × [0,
    /// ymax]`) and nearest to a valid texel.
    #[inline(always)]
    fn lands(&self, px: f64, py: f64, xmax: f64, ymax: f64) -> bool {
        if !(px >= 0.0 && py >= 0.0 && px <= xmax && py <= ymax) {
            return false;
        }
        // Nearest texel: `round` of a non-negative value (a library call on the baseline
        // x86-64 target; adding ½ and truncating differs only within an ulp of a half-integer).
        // Through `i64`: one truncating conversion, where `as usize` from a float is a two-way
        // branch for values from 2⁶³ on; the values are in `[0.5, side)`, so both give the
        // same integer.
        let rx = ((px + 0.5) as i64 as usize).min(self.w - 1);
        let ry = ((py + 0.5) as i64 as usize).min(self.h - 1);
        self.mask[ry * self.w + rx]
    }

    /// Cost (and, when `normal_equations`, the 6 × 6 normal equations) of the affine warp
    /// `d(x) = scale · (M (x̃ − c) / R + t)` of parameters `p = [m₀₀, m₀₁, t₀, m₁₀, m₁₁, t₁]`
    /// over the level's valid texels, `x̃` a texel's full-resolution position and `(c, R) =
    /// frame` (see `affine.rs`): per texel the Jacobian `J = scale · ∇I · ∂d/∂p`, 21 packed
    /// `JᵀJ` entries then 6 `Jᵀr` in `acc`. The same texels, positions and samples as
    /// [`Level::pass`] of the affine field's vertex displacements, without the mesh.
    pub(super) fn affine_pass(
        &self,
        frame: ([f64; 2], f64),
        p: &[f64; 6],
        normal_equations: bool,
    ) -> (f64, usize, [f64; ACC]) {
        let ([cx, cy], radius) = frame;
        let (w, h) = (self.w, self.h);
        let (xmax, ymax) = ((w - 1) as f64, (h - 1) as f64);
        let scale = 1.0 / self.inv_scale;
        let grad = fits_sampler(w, h).then(|| Sampler::<1>::new(&self.value, w, h));
        // The sums of a band of rows (the mesh pass's bands), the bands summed in order, so
        // the result does not depend on the thread count.
        let band = |&(_, y0, y1): &(usize, usize, usize)| -> (f64, usize, [f64; ACC]) {
            facecore::par::yield_point();
            let (mut cost, mut count, mut acc) = (0.0f64, 0usize, [0.0f64; ACC]);
            for y in y0..y1 {
                let yf = y as f64;
                let v = (((yf + 0.5) * self.inv_scale - 0.5) - cy) / radius;
                for (x, &[_, xf]) in self.col_fx.iter().enumerate() {
                    let idx = y * w + x;
                    if !self.mask[idx] {
                        continue;
                    }
                    let u = (((xf + 0.5) * self.inv_scale - 0.5) - cx) / radius;
                    let px = xf + scale * (u * p[0] + v * p[1] + p[2]);
                    let py = yf + scale * (u * p[3] + v * p[4] + p[5]);
                    if !self.lands(px, py, xmax, ymax) {
                        continue;
                    }
                    let (i, g) = if normal_equations {
                        let o = match &grad {
                            Some(sm) => sm.sample_value_gradient(&sm.cell(px as f32, py as f32)),
                            None => {
                                let mut o = [0.0f32; 3];
                                let (x, y) = (px as f32, py as f32);
                                sample_clamped_f32(&self.src, (w, h, 3), x, y, &mut o);
                                o
                            }
                        };
                        (o[0], [f64::from(o[1]), f64::from(o[2])])
                    } else {
                        let i =
                            sample_first_clamped_f32(&self.value, (w, h, 1), px as f32, py as f32);
                        (i, [0.0; 2])
                    };
                    let r = f64::from(self.tgt[idx] - i);
                    cost += r * r;
                    count += 1;
                    if normal_equations {
                        let j = [u, v, 1.0, u, v, 1.0];
                        let jac: [f64; 6] = std::array::from_fn(|k| scale * g[k / 3] * j[k]);
                        let mut k = 0;
                        for a in 0..6 {
                            for b in a..6 {
                                acc[k] += jac[a] * jac[b];
                                k += 1;
                            }
                            acc[21 + a] += jac[a] * r;
                        }
                    }
                }
            }
            (cost, count, acc)
        };
        self.map_bands(band)
            .iter()
            .fold((0.0, 0, [0.0; ACC]), |(c, n, mut a), (bc, bn, ba)| {
                a.iter_mut().zip(ba).for_each(|(s, v)| *s += v);
                (c + bc, n + bn, a)
            })
    }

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
    let (w, h) = last.size();
    if !fits_sampler(w, h) {
        value_gradients_into(&last, &mut src, par);
    }
    let at = LevelPlace {
        level,
        sparse,
        gradients: true,
        par,
    };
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
        gradients: false,
        par,
    };
    level_of(size, Vec::new(), last.into_vec(), first, mask, at, mesh)
}

/// Which pyramid level a [`Level`] is, whether it is sparse, and the parallelism of its
/// passes.
struct LevelPlace {
    level: usize,
    sparse: bool,
    gradients: bool,
    par: Par,
}

/// The level of `value` (and `src`, `[I, ∂I/∂x, ∂I/∂y]` per texel, or nothing) against
/// `tgt`.
fn level_of(
    (w, h): (usize, usize),
    src: Vec<f32>,
    value: Vec<f32>,
    tgt: Vec<f32>,
    mask: Vec<bool>,
    LevelPlace {
        level,
        sparse,
        gradients,
        par,
    }: LevelPlace,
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
    let col_fx = col_cells
        .iter()
        .enumerate()
        .map(|(x, c)| [c.1, x as f64])
        .collect();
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
        gradients,
        src,
        value,
        tgt,
        mask,
        valid,
        bands,
        cell_cols,
        col_cells,
        col_fx,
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

/// Values of a triangle's band moments: `Σ fyʲ fxᵏ [gx², gx gy, gy²]` for the six monomials
/// `fyʲ fxᵏ` of degree ≤ 2 (in the order 1, fx, fy, fx², fx fy, fy²), then `Σ fyʲ fxᵏ [gx r,
/// gy r]` for 1, fx, fy.
const BAND_MOMENTS: usize = 24;

/// Adds a run's moments (its row's `fy` fixed) into its triangle's band moments.
#[inline]
fn add_run(mom: &mut [f64; BAND_MOMENTS], m: &Moments, fy: f64) {
    for c in 0..3 {
        mom[c] += m.gg[0][c];
        mom[3 + c] += m.gg[1][c];
        mom[6 + c] += fy * m.gg[0][c];
        mom[9 + c] += m.gg[2][c];
        mom[12 + c] += fy * m.gg[1][c];
        mom[15 + c] += fy * fy * m.gg[0][c];
    }
    for a in 0..2 {
        mom[18 + a] += m.gr[0][a];
        mom[20 + a] += m.gr[1][a];
        mom[22 + a] += fy * m.gr[0][a];
    }
}

/// Adds `weight` times a triangle's band moments into its normal equations (21 packed `GᵀG`
/// entries, 6 `Gᵀr`). Its barycentric weights are `w_p = A_p + B_p fx + C_p fy`, upper
/// `(1 − fx, fx − fy, fy)`, lower `(1 − fy, fy − fx, fx)`, so `Σ w_p w_q g_a g_b` is the
/// products of the coefficients against the moments of the six monomials, and `Σ w_p g_a r`
/// the coefficients against the three: the per-texel sums, regrouped.
fn fold_band(acc: &mut [f64; ACC], mom: &[f64; BAND_MOMENTS], upper: bool, weight: f64) {
    let (quad, lin) = if upper { &FOLD_UPPER } else { &FOLD_LOWER };
    for (k, (a, coef)) in acc[..21].iter_mut().zip(quad).enumerate() {
        let c = FOLD_PRODUCT[k];
        let sum: f64 = coef
            .iter()
            .enumerate()
            .map(|(m, w)| w * mom[3 * m + c])
            .sum();
        *a += weight * sum;
    }
    for (pp, (a, coef)) in acc[21..].iter_mut().zip(lin).enumerate() {
        let c = pp % 2;
        *a += weight * (coef[0] * mom[18 + c] + coef[1] * mom[20 + c] + coef[2] * mom[22 + c]);
    }
}

/// Barycentric weights `w_p = A_p + B_p fx + C_p fy` of an upper triangle, `(1 − fx, fx − fy,
/// fy)`, and of a lower one, `(1 − fy, fy − fx, fx)`, as `[A, B, C]`.
const WEIGHTS_UPPER: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]];
const WEIGHTS_LOWER: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, -1.0, 1.0], [-1.0, 1.0, 0.0]];

/// Per packed `GᵀG` entry `(2p + a, 2q + b)`, the index of `g_a g_b` among a monomial's three.
const FOLD_PRODUCT: [usize; 21] = {
    let mut t = [0usize; 21];
    let mut k = 0;
    let mut pp = 0;
    while pp < 6 {
        let mut qq = pp;
        while qq < 6 {
            t[k] = pp % 2 + qq % 2;
            k += 1;
            qq += 1;
        }
        pp += 1;
    }
    t
};

/// The fold of a triangle with weights `wt` (`[A, B, C]`): per packed `GᵀG` entry the
/// coefficients of the six monomials in `w_p w_q`, and per `Gᵀr` entry those of the three in
/// `w_p`.
const fn fold_table(wt: [[f64; 3]; 3]) -> ([[f64; 6]; 21], [[f64; 3]; 6]) {
    let (a, b, c) = (wt[0], wt[1], wt[2]);
    let mut quad = [[0.0f64; 6]; 21];
    let mut lin = [[0.0f64; 3]; 6];
    let mut k = 0;
    let mut pp = 0;
    while pp < 6 {
        let p = pp / 2;
        let mut qq = pp;
        while qq < 6 {
            let q = qq / 2;
            quad[k] = [
                a[p] * a[q],
                a[p] * b[q] + b[p] * a[q],
                a[p] * c[q] + c[p] * a[q],
                b[p] * b[q],
                b[p] * c[q] + c[p] * b[q],
                c[p] * c[q],
            ];
            k += 1;
            qq += 1;
        }
        lin[pp] = [a[p], b[p], c[p]];
        pp += 1;
    }
    (quad, lin)
}

const FOLD_UPPER: ([[f64; 6]; 21], [[f64; 3]; 6]) = fold_table(WEIGHTS_UPPER);
const FOLD_LOWER: ([[f64; 6]; 21], [[f64; 3]; 6]) = fold_table(WEIGHTS_LOWER);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registration::solver::SYM;

    /// A smooth, textured `w × h` plane with value `f(x, y)`.
    fn plane(w: usize, h: usize, f: impl Fn(f64, f64) -> f64) -> Plane {
        let v = (0..w * h)
            .map(|i| f((i % w) as f64, (i / w) as f64) as f32)
            .collect();
        Plane::from_vec(w, h, v).expect("sized")
    }

    fn level(sparse: bool) -> (Level, ControlMesh) {
        let (w, h) = (70, 52);
        let mesh = ControlMesh::new(w, h, 8.0).expect("valid mesh");
        let last = plane(w, h, |x, y| (x * 0.31).sin() * (y * 0.17).cos() + 0.01 * x);
        let first = plane(w, h, |x, y| (x * 0.29 + 0.2).sin() * (y * 0.18).cos());
        // Holes in the mask, so the warped-validity test matters.
        let mask = (0..w * h).map(|i| (i * 7) % 23 != 0).collect();
        let lv = build_level(last, first.into_vec(), mask, (0, sparse), &mesh, Par::Seq);
        (lv, mesh)
    }

    /// A warp of up to about two texels.
    fn phi(mesh: &ControlMesh) -> Vec<[f64; 2]> {
        (0..mesh.vertex_count())
            .map(|v| {
                let (x, y) = mesh.position(v);
                [1.5 * (x * 0.07).sin(), -1.2 * (y * 0.05 + x * 0.02).cos()]
            })
            .collect()
    }

    /// The pass's regrouped sums (run moments folded per band) equal the per-texel products
    /// `G(x)ᵀG(x)` and `G(x)ᵀ r(x)` summed triangle by triangle, on every texel or on the
    /// checkerboard of a sparse level (weighted twice); the cost pass gives the same cost.
    #[test]
    fn pass_sums_are_the_per_texel_normal_equations() {
        for sparse in [false, true] {
            let (lv, mesh) = level(sparse);
            let phi = phi(&mesh);
            let pass = lv.pass(&mesh, &phi, true);
            let cx = mesh.cols() - 1;
            let mut want = vec![[0.0f64; ACC]; mesh.triangle_count()];
            let (mut cost, mut count) = (0.0, 0);
            let (w, h) = (lv.w, lv.h);
            // The reference samples facecore's gradient buffer of the value plane.
            let mut grads = Vec::new();
            let value = Plane::from_vec(w, h, lv.value.clone()).expect("sized");
            value_gradients_into(&value, &mut grads, Par::Seq);
            for y in 0..h {
                for x in 0..w {
                    let idx = y * w + x;
                    if !lv.mask[idx] || (sparse && (x + y) % 2 == 1) {
                        continue;
                    }
                    let loc = mesh.locate(x as f64, y as f64);
                    let d = mesh.displacement(&phi, x as f64, y as f64);
                    let (px, py) = (x as f64 + d[0], y as f64 + d[1]);
                    if !lv.lands(px, py, (w - 1) as f64, (h - 1) as f64) {
                        continue;
                    }
                    let mut o = [0.0f32; 3];
                    sample_clamped_f32(&grads, (w, h, 3), px as f32, py as f32, &mut o);
                    let r = f64::from(lv.tgt[idx] - o[0]);
                    cost += r * r;
                    count += 1;
                    let g: [f64; 6] =
                        std::array::from_fn(|k| loc.weights[k / 2] * f64::from(o[1 + k % 2]));
                    let a = &mut want[loc.triangle];
                    for p in 0..6 {
                        for q in p..6 {
                            a[SYM[p][q]] += g[p] * g[q];
                        }
                        a[21 + p] += g[p] * r;
                    }
                }
            }
            let weight = if sparse { 2.0 } else { 1.0 };
            assert!(lv.src.is_empty(), "gradients sampled from the value plane");
            assert_eq!(pass.count, count);
            assert!((pass.cost - cost).abs() <= 1e-9 * cost.max(1.0));
            let cost_only = lv.pass(&mesh, &phi, false);
            assert_eq!(cost_only.count, count);
            assert!((cost_only.cost - cost).abs() <= 1e-9 * cost.max(1.0));
            let scale = want.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
            for (&(i, _, _), acc) in lv.bands.iter().zip(&pass.acc) {
                for (tl, a) in acc.iter().enumerate() {
                    let t = 2 * i * cx + tl;
                    for k in 0..ACC {
                        let e = weight * want[t][k];
                        assert!(
                            (a[k] - e).abs() <= 1e-9 * scale,
                            "sparse {sparse}, triangle {t}, entry {k}: {} against {e}",
                            a[k]
                        );
                    }
                }
            }
        }
    }

    /// The affine pass samples what the mesh pass does for the affine field's vertex
    /// displacements, and its normal equations are the mesh's seen through `Φ = B p`.
    #[test]
    fn affine_pass_is_the_mesh_pass_of_the_affine_field() {
        let (lv, mesh) = level(false);
        let basis = super::super::affine::AffineBasis::new(&mesh);
        let p = [1.2, -0.4, 0.7, 0.3, 0.9, -1.1];
        let phi = basis.field(&p, 1.0);
        let mesh_pass = lv.pass(&mesh, &phi, false);
        let (cost, count, acc) = lv.affine_pass(basis.frame(), &p, true);
        assert_eq!(count, mesh_pass.count);
        assert!((cost - mesh_pass.cost).abs() <= 1e-6 * cost);
        // Gᵀr seen through B: Σ_v B_vᵀ (Gᵀr)_v.
        let ne = lv.pass(&mesh, &phi, true);
        let cx = mesh.cols() - 1;
        let mut btg = [0.0f64; 6];
        for a in 0..6 {
            let mut unit = [0.0; 6];
            unit[a] = 1.0;
            let col = basis.field(&unit, 1.0);
            for (&(i, _, _), accs) in lv.bands.iter().zip(&ne.acc) {
                for (tl, t_acc) in accs.iter().enumerate() {
                    let vs = mesh.triangle(2 * i * cx + tl);
                    for q in 0..6 {
                        btg[a] += col[vs[q / 2]][q % 2] * t_acc[21 + q];
                    }
                }
            }
        }
        for a in 0..6 {
            assert!(
                (acc[21 + a] - btg[a]).abs() <= 1e-6 * btg[a].abs().max(1.0),
                "parameter {a}: {} against {}",
                acc[21 + a],
                btg[a]
            );
        }
    }
}
