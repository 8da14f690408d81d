//! The data term of eq. (21), `Σ_x (T_first(x) − T_last(x + d_Φ(x)))²`, on one pyramid level:
//! its cost and, per control triangle, the Gauss-Newton normal equations `GᵀG`, `Gᵀr` of its
//! texels (`G(x) = ∇T_last(x + d) · ∂d/∂Φ`, three vertices × two components per texel).
//!
//! Only texels valid in the mask whose warped position lands on a valid texel inside the
//! texture contribute.

use crate::control_mesh::{ControlMesh, MeshLocation};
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
    /// `[I, ∂I/∂x, ∂I/∂y]` of `T_last` per texel, or `I` alone on a level made for its cost
    /// only ([`build_cost_level`]).
    pub(super) src: Vec<f32>,
    /// Values per texel of `src`: 3, or 1 on a cost-only level.
    pub(super) channels: usize,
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
        if self.channels == 1 {
            debug_assert!(!normal_equations, "a cost-only level has no gradients");
            let unused = |_: f32, _: f32| [0.0f32; 3];
            return if fits_sampler(w, h) {
                let sm = Sampler::<1>::new(&self.src, w, h);
                self.pass_with(mesh, phi_l, false, unused, |x, y| {
                    sm.sample_first(&sm.cell(x, y))
                })
            } else {
                self.pass_with(mesh, phi_l, false, unused, |x, y| {
                    sample_first_clamped_f32(&self.src, (w, h, 1), x, y)
                })
            };
        }
        if fits_sampler(w, h) {
            // The sampler's cells: the same values as `sample_clamped_f32`'s, without its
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
                    sample_clamped_f32(&self.src, (w, h, 3), x, y, &mut o);
                    o
                },
                |x, y| sample_first_clamped_f32(&self.src, (w, h, 3), x, y),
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
            // A band is at most a control-cell row of texels (16 rows at 1024²).
            facecore::par::yield_point();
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
    /// sampled exactly), without locating or interpolating anything.
    pub(super) fn identity_pass(&self) -> Pass {
        let (mut cost, mut count) = (0.0f64, 0usize);
        for (idx, &m) in self.mask.iter().enumerate() {
            if m {
                let r = f64::from(self.tgt[idx] - self.src[self.channels * idx]);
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

/// Level data for pyramid level `l` (planes already grey and normalised), its kernels and
/// passes with `par`.
pub(super) fn build_level(
    last: &Plane,
    first: Vec<f32>,
    mask: Vec<bool>,
    level: usize,
    mesh: &ControlMesh,
    par: Par,
) -> Level {
    let mut src = Vec::new();
    value_gradients_into(last, &mut src, par);
    level_of(
        last.size(),
        src,
        3,
        first,
        mask,
        LevelPlace { level, par },
        mesh,
    )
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
    let at = LevelPlace { level: 0, par };
    level_of(size, last.into_vec(), 1, first, mask, at, mesh)
}

/// Which pyramid level a [`Level`] is, and the parallelism of its passes.
struct LevelPlace {
    level: usize,
    par: Par,
}

/// The level of `src` (`channels` values per texel) against `tgt`.
fn level_of(
    (w, h): (usize, usize),
    src: Vec<f32>,
    channels: usize,
    tgt: Vec<f32>,
    mask: Vec<bool>,
    LevelPlace { level, par }: LevelPlace,
    mesh: &ControlMesh,
) -> Level {
    let valid = mask.iter().filter(|&&v| v).count();
    debug_assert_eq!(
        (src.len(), tgt.len(), mask.len()),
        (channels * w * h, w * h, w * h)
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
        channels,
        tgt,
        mask,
        valid,
        bands,
        col_cells: (0..w)
            .map(|x| {
                let u = ((x as f64 + 0.5) * inv_scale - 0.5) / s;
                let j = (u.max(0.0) as usize).min(mesh.cols() - 2);
                (j, (u - j as f64).clamp(0.0, 1.0))
            })
            .collect(),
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
