//! The global part of eq. (21)'s warp, found first: an affine displacement of the whole
//! texture at the coarsest pyramid level.
//!
//! Two takes of a face differ by a small global motion (the head a little larger or turned:
//! about 1 % scale and 0.5° at most, up to ~7 texels at the sides of a 1024² texture) on top
//! of the local expression change. The regulariser of eq. (21) leaves an affine field free
//! (its second differences vanish, border included), but a long-range, smooth motion is what
//! the conjugate-gradient solves of the mesh system resolve last. So the registration first
//! fits `d_A(x) = M (x − c) + t` (6 parameters) by Gauss-Newton on the coarsest level, then
//! registers the mesh starting from it (the module docs of [`crate::registration`]).
//!
//! The affine field is a control-mesh field: its vertex displacements `Φ_A = B p` interpolate
//! barycentrically to exactly `d_A`. The step therefore reuses the mesh's normal equations: with
//! the mesh system's data part `A = GᵀG` and right-hand side `Gᵀr`, the affine step solves the
//! 6 × 6 system `(Bᵀ A B) δp = Bᵀ Gᵀ r` (the chain rule through `Φ = B p`).

use nalgebra::{Matrix6, Vector6};

use crate::control_mesh::ControlMesh;

use super::data_term::{Level, Pass, data_energy};
use super::solver::SYM;

/// Relative ridge added to the 6 × 6 affine normal equations (times their mean diagonal), so
/// a texture without structure in one direction still gives a definite system.
const AFFINE_RIDGE: f64 = 1e-6;

/// The affine parameters `p = [m₀₀, m₀₁, t₀, m₁₀, m₁₁, t₁]` act on vertex coordinates
/// normalised to the texture: `ũ = (x − c_x) / R`, `ṽ = (y − c_y) / R` with `c` the texture
/// centre and `R` half its larger side, so every parameter is a displacement in full-resolution
/// texels (at the texture's side, for the matrix entries) and the system is well scaled.
pub(super) struct AffineBasis {
    /// `[ũ, ṽ, 1]` per vertex.
    coords: Vec<[f64; 3]>,
    /// The centre `c` and radius `R`.
    centre: [f64; 2],
    radius: f64,
}

impl AffineBasis {
    pub(super) fn new(mesh: &ControlMesh) -> Self {
        let (cx, cy) = (
            (mesh.width() as f64 - 1.0) / 2.0,
            (mesh.height() as f64 - 1.0) / 2.0,
        );
        let r = (mesh.width().max(mesh.height()) as f64 / 2.0).max(1.0);
        let coords = (0..mesh.vertex_count())
            .map(|v| {
                let (x, y) = mesh.position(v);
                [(x - cx) / r, (y - cy) / r, 1.0]
            })
            .collect();
        AffineBasis {
            coords,
            centre: [cx, cy],
            radius: r,
        }
    }

    /// The centre `c` and radius `R` of the normalised coordinates.
    pub(super) fn frame(&self) -> ([f64; 2], f64) {
        (self.centre, self.radius)
    }

    /// The vertex displacements `Φ_A = B p` of parameters `p`, times `scale` (1 for
    /// full-resolution texels, a level's scale for its texels).
    pub(super) fn field(&self, p: &[f64; 6], scale: f64) -> Vec<[f64; 2]> {
        self.coords
            .iter()
            .map(|b| {
                [
                    scale * (b[0] * p[0] + b[1] * p[1] + b[2] * p[2]),
                    scale * (b[0] * p[3] + b[1] * p[4] + b[2] * p[5]),
                ]
            })
            .collect()
    }
}

/// What the affine fit found.
pub(super) struct AffineFit {
    /// The parameters `p` of [`AffineBasis`].
    pub(super) params: [f64; 6],
    /// Accepted Gauss-Newton steps.
    pub(super) iterations: usize,
}

/// Fits the affine field on level `lv` by Gauss-Newton on the data term alone (at most
/// `max_iterations` steps, each tried whole and then halved; stop when the largest parameter
/// update is below `step_tolerance` texels of the level).
pub(super) fn fit_affine(
    lv: &Level,
    basis: &AffineBasis,
    max_iterations: usize,
    step_tolerance: f64,
) -> AffineFit {
    let scale = 1.0 / lv.inv_scale;
    let frame = basis.frame();
    let energy = |cost: f64, count: usize| {
        data_energy(
            &Pass {
                cost,
                count,
                acc: Vec::new(),
            },
            lv.valid,
        )
    };
    let mut p = [0.0f64; 6];
    let (c, n, mut acc) = lv.affine_pass(frame, &p, max_iterations > 0);
    let mut e_cur = energy(c, n);
    let mut iterations = 0;
    for it in 0..max_iterations {
        let h = Matrix6::from_fn(|a, b| acc[SYM[a][b]]);
        let g = Vector6::from_fn(|a, _| acc[21 + a]);
        let ridge = AFFINE_RIDGE * h.trace() / 6.0;
        let Some(ch) = (h + Matrix6::identity() * ridge).cholesky() else {
            break;
        };
        let delta = ch.solve(&g);
        let need_next = it + 1 < max_iterations;
        let mut accepted = false;
        for frac in [1.0, 0.5] {
            let trial: [f64; 6] = std::array::from_fn(|k| p[k] + frac * delta[k]);
            let (c, n, a) = lv.affine_pass(frame, &trial, need_next);
            let e = energy(c, n);
            if e < e_cur {
                p = trial;
                acc = a;
                e_cur = e;
                accepted = true;
                break;
            }
        }
        if !accepted {
            break;
        }
        iterations += 1;
        if delta.amax() * scale < step_tolerance {
            break;
        }
    }
    AffineFit {
        params: p,
        iterations,
    }
}
