//! Registration of two transition textures, eq. (21): a control-mesh warp by Gauss-Newton.
//!
//! Finds control-vertex displacements `Φ` minimising eq. (21), with the mesh Laplacian's
//! second differences as the regulariser:
//!
//! ```text
//! E(Φ) = Σ_{x valid} (T_first(x) − T_last(x + d_Φ(x)))²  +  μ ‖D Φ‖²,   μ = λ · s² · σ²
//! ```
//!
//! where `d_Φ` is the barycentric interpolation of `Φ` over the [`ControlMesh`], `D` the
//! mesh's second differences along its three edge directions (applied to the x and y components
//! separately; [`ControlMesh::bending_energy2`]), `s` the mesh spacing in full-resolution texels
//! and `σ` the textures' noise level in grey levels ([`RegistrationConfig::noise_level`]). `s² σ²`
//! is what one control cell's data term would hold if every texel's gradient were one noise
//! level per texel, so `λ` weighs the regulariser against the data per control vertex in units
//! of the noise: where the texture's gradients are well above the noise (eyes, brows, pores,
//! freckles) the data decide, where they are at its level (flat skin, where 8-bit texels step
//! one grey level every few texels) the regulariser does. Both terms scale alike with the
//! pyramid level (a level's data sum over a quarter of the texels, `Φ` in its texels is half as
//! long), so the same `μ` serves every level.
//!
//! **Global motion is free, at the border too.** Inside the mesh the umbrella Laplacian `L` of
//! eq. (21) is minus the sum of the three second differences (`control_mesh.rs`), so `‖DΦ‖²`
//! penalises what `‖LΦ‖²` does; at the border `L`'s rows lose neighbours and penalise the
//! slope of an affine field across the border, `D` keeps only the differences whose vertices
//! exist and vanishes on every affine field. Two takes of a face differ by such a motion (about
//! 1 % scale and 0.5°, up to ~7 texels at 1024²) on top of the local change. As the smoothest,
//! longest-range component of `Φ`, an affine motion is also what the inexact
//! conjugate-gradient solves resolve last, so the mesh solves start from an affine field
//! `d_A(x) = M (x − c) + t` fitted first on the coarsest level by Gauss-Newton on the data term
//! alone (6 unknowns; `affine.rs`, [`RegistrationConfig::global_affine`]).
//!
//! Measured (1024², `benches/peer_pair.py` pairs registered with the `register_pair` example,
//! `docs/performance.md`): with the umbrella Laplacian, `μ` relative to the mean squared gradient
//! and `λ` = 0.01, the synthetic actor's face texture under 1 % scale + 0.5° + bumps came out at
//! 0.46 texel (DIS medium 0.39): the mesh fitted 8-bit steps in flat skin (1–1.8 texels of error
//! on the cheeks), and a larger `λ` there bent the peers' curved `flow.py` field at its border
//! and in the astronaut photograph's faint regions (0.13 → 0.31). Referring `μ` to the noise
//! instead of to the mean gradient separates the two: the face texture's mean squared gradient
//! is about 8 grey levels² a texel, the photograph's about 90, so the same `λ` regularises the
//! face's flat skin ten times as much as the photograph's faint regions.
//!
//! **Solver.** Forward-additive Gauss-Newton (`solver.rs`): with `G(x) = ∇T_last(x + d) ·
//! ∂d/∂Φ` (3 vertices × 2 components per texel, gathered per triangle by the data term's pass,
//! `data_term.rs`) each step solves the sparse normal equations
//! `(GᵀG + μ DᵀD ⊗ I₂) δ = Gᵀ r − μ (DᵀD ⊗ I₂) Φ` (`GᵀG` assembled in 2 × 2 vertex
//! blocks on the mesh's edge pattern, fixed once; `DᵀD`'s integer stencil added to them, and
//! its couplings two edges apart kept beside them) by conjugate gradients with a block-Jacobi
//! preconditioner (each vertex's 2 × 2 block), whose products a job on rayon's pool shares
//! row by row with [`Par::Rayon`] (the same bits as serially); the system has
//! `2 · (#control vertices)` unknowns. A step that raises `E` is halved once, then the level
//! stops. Coarse to fine over a Gaussian pyramid: the global affine fit on the coarsest level,
//! the mesh on the finest [`RegistrationConfig::mesh_levels`]. By default the control mesh is the same at every level
//! (its vertices scaled with the level), so `Φ` carries over without interpolation
//! ([`RegistrationConfig::min_level_spacing`] makes coarse levels' meshes coarser). Only texels
//! valid in the mask whose warped position lands on a valid texel inside the texture
//! contribute.
//!
//! **Cost.** The system has the same size at every level, so a coarse Gauss-Newton step costs
//! little more than its solve, while a full-resolution step costs a pass over the texels
//! (sample, Jacobian, accumulations) on top. Most of the work therefore happens on the
//! coarse levels ([`RegistrationConfig::iterations`]), the full-resolution level takes
//! [`RegistrationConfig::fine_iterations`] steps (default 1), each solve is inexact
//! ([`RegistrationConfig::cg_tolerance`]), the normal equations of a trial step are gathered
//! only when another step may follow, and the residual of the zero warp is read off without
//! interpolating. A pass sums each texel row of a control triangle as moments of the row's
//! barycentric coordinate and folds them into the triangle's normal equations once per band
//! of rows (`data_term.rs`); it samples the intensity and its central differences from the
//! intensity plane itself; levels with large control cells sum a checkerboard half of their
//! texels ([`RegistrationConfig::sparse_min_spacing`]); the affine fit sums its 6 × 6 system
//! per texel; a level stops once a step gains little ([`RegistrationConfig::energy_tolerance`]).
//! Measured at 1024² (`benches/register_side_by_side.py` on the pairs of `benches/peer_pair.py`,
//! `docs/performance.md`): on the face texture's affine + bumps pair 217 ms against DIS
//! medium's 99 ms before these, 90 ms against its 93 ms after, end-point error 0.349 → 0.348
//! texel (DIS 0.388).
//!
//! Registration runs on grey images (Rec. 601 for colour), by default with each image's mean
//! over the valid texels removed and `T_first` scaled to `T_last`'s standard deviation, so a
//! global brightness or gain change between the clips does not bias the geometry (the
//! remaining colour difference is the cross-dissolve's job, §5.2). Residuals are reported in
//! grey levels of `T_last`.

use facecore::{Image, Par};
use ndarray::{Array2, Array3};

use crate::control_mesh::ControlMesh;
use crate::error::{BlendError, Result, check_positive};
use crate::pyramid::{downsample_mask, grey_pyramid, prepare_grey};

mod affine;
mod data_term;
mod solver;

use affine::{AffineBasis, fit_affine};
use data_term::{Pass, build_cost_level, build_level, data_energy};
use solver::System;

/// Configuration of the registration (eq. 21).
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationConfig {
    /// Regulariser weight `λ` (dimensionless, in units of [`RegistrationConfig::noise_level`];
    /// see the module docs). Default 1: on the 1024² pairs of `benches/peer_pair.py` the end-point
    /// error falls with `λ` on the face texture (affine + bumps 0.52 / 0.35 / 0.31 / 0.28 texel
    /// at 0.01 / 1 / 2.5 / 5, DIS medium 0.39) and rises on the peers' curved field from 0.12 at 1
    /// (0.14 at 2.5, 0.17 at 5; DIS 0.19); the synthetic actor's smile → talk residual stays
    /// below half up to about 1.2 (49 % at 1).
    pub lambda: f64,
    /// Pyramid levels on which the control mesh is registered, the finest ones (at most
    /// [`RegistrationConfig::levels`]); the coarser levels serve only the global affine fit,
    /// on the coarsest one. Default 3, so the affine fit runs on 1/8 of the full resolution and
    /// the mesh from 1/4 on: on the 1024² pairs of `benches/peer_pair.py` a mesh on the 1/8
    /// level (4 of 4) took a seventh of the time, mostly in its conjugate-gradient solves (four
    /// texels per vertex leave the regulariser to decide), without making the result better
    /// (face texture affine + bumps 0.349 → 0.345 texel with 3, `flow.py`'s pair 0.127 →
    /// 0.120).
    pub mesh_levels: usize,
    /// Mesh spacing, in texels of a pyramid level, from which the level's data term sums
    /// only half of the texels (those with `x + y` even, weighted twice): an unbiased estimate
    /// of the sum from a checkerboard, as image registration often samples its metric (e.g.
    /// elastix's sparse samplers). Default 8: at 1024² the full and half resolutions, where a
    /// control cell still sums 128 and 32 texels, so the estimate is close while their passes
    /// take half the time; on the 1024² pairs of `benches/peer_pair.py` the end-point error
    /// moved by at most 0.004 texel (face texture affine + bumps 0.345 → 0.347, `flow.py`'s
    /// pair 0.120 → 0.121). Coarser levels, and meshes of 4 texels at 256², keep every texel:
    /// there a cell's 16 texels are too few to halve (affine + bumps at 256² 0.034 → 0.041). `f64::INFINITY` keeps
    /// every texel everywhere.
    pub sparse_min_spacing: f64,
    /// Control-mesh spacing in texels of the full-resolution texture. Default 16 (65 × 65
    /// vertices at 1024²).
    pub spacing: f64,
    /// Pyramid levels (1 = full resolution only). Default 4, so an 8 texel displacement is
    /// 1 texel at the coarsest level, where the global affine fit runs. Fewer are used when a
    /// level would be smaller than [`RegistrationConfig::min_level_size`] or its mesh spacing
    /// under 1 texel.
    pub levels: usize,
    /// Gauss-Newton iterations per coarse level at most (the paper's solvers use < 10).
    /// Default 3: starting from the global affine fit and the coarser level's field, further
    /// steps change the end-point error on the 1024² pairs of `benches/peer_pair.py` by at most
    /// 0.005 texel (face texture affine + bumps 0.349 either way, `flow.py`'s pair 0.123 → 0.127
    /// at 5 → 3) for about a tenth (face) to a fifth (`flow.py`) less CPU time. 2 takes about
    /// a tenth more off at 1024² (face texture 0.349 either way, `flow.py`'s pair 0.120 →
    /// 0.132) but loses on the 256² affine + bumps test pair (0.034 → 0.039 texel).
    pub iterations: usize,
    /// Gauss-Newton iterations at most on the coarsest level the mesh is registered on (when
    /// it is not the full resolution), at most [`RegistrationConfig::iterations`]. Default 2:
    /// that level starts from the affine fit and only gives the next level its start; a third
    /// step there moved the end-point error by at most 0.003 texel on the 1024² pairs of
    /// `benches/peer_pair.py` (`flow.py`'s 0.120 → 0.122 at 2, the face pairs to 0.0003) and
    /// by at most 0.0006 on the 256² test pairs, for 5–7 % of a registration's time.
    pub first_mesh_iterations: usize,
    /// Gauss-Newton iterations at full resolution (level 0) at most. Default 1: the coarse
    /// levels have already found the warp to a fraction of a texel (the mesh is the same at
    /// every level), a full-resolution pass costs as much as all coarser levels together, and
    /// further full-resolution steps change the end-point error by about 0.001 texel.
    pub fine_iterations: usize,
    /// A level stops when the largest vertex update is below this many texels of that level.
    /// Default 0.01.
    pub step_tolerance: f64,
    /// A level also stops when an accepted step lowers the energy by less than this fraction.
    /// Default 0.02: on the 1024² pairs of `benches/peer_pair.py` the step after one that
    /// gained under 2 % gained under 1 % or was rejected whole and halved (the face texture's
    /// affine + bumps pair, half resolution: 1.5 %, then neither the step nor its half lowered
    /// the energy), so stopping there leaves the end-point errors as they were at 1e-3 (the
    /// bumps pair 0.130 → 0.129 texel, the others to 0.0001) and saves a solve and two passes
    /// on three pairs of four; the 256² test pairs do not change.
    pub energy_tolerance: f64,
    /// Relative residual at which the conjugate-gradient solve stops. Default 1e-2: an
    /// inexact Newton step (the next Gauss-Newton step corrects what it leaves), a third of the
    /// CG iterations of 1e-4 for the same end-point error to 0.001 texel.
    pub cg_tolerance: f64,
    /// Conjugate-gradient iterations per solve at most. Default 60: on the coarsest level,
    /// where every vertex holds only a few texels and the regulariser dominates, the solves ran
    /// to the former limit of 200 without the end-point error gaining from it (1024² pairs of
    /// `benches/peer_pair.py`: unchanged to 0.001 texel, a fifth less CPU time on the face
    /// texture's affine + bumps pair; 30 loses 0.02–0.05 texel there).
    pub cg_max_iterations: usize,
    /// Remove each image's mean over the valid texels and match `T_first`'s contrast to
    /// `T_last`'s before registering. Default true.
    pub normalise_brightness: bool,
    /// Smallest side of a pyramid level in texels. Default 32.
    pub min_level_size: usize,
    /// Fit a global affine field first, on the coarsest level, and start the mesh from it
    /// ([`crate::registration`]'s docs). Default true: takes differ by a small global motion,
    /// which the regulariser leaves free but the inexact mesh solves resolve last.
    pub global_affine: bool,
    /// Gauss-Newton iterations of the affine fit at most. Default 10 (a step costs one pass
    /// over the coarsest level, about 1/64 of the texels).
    pub affine_iterations: usize,
    /// Smallest mesh spacing in texels of a coarse level: a level whose configured mesh would
    /// be finer uses one of twice (four times, …) the spacing, refined on the next level.
    /// The full-resolution level always uses [`RegistrationConfig::spacing`]. Default 0: the
    /// same mesh at every level. Coarser meshes on the coarse levels give each vertex more data
    /// there and take about a quarter of the time off at 8, but on the 1024² pairs of
    /// `benches/peer_pair.py` they gain little (face texture affine + bumps 0.350 → 0.351 texel
    /// at 8) while curved fields lose (`flow.py`'s pair 0.123 → 0.132) and so does the synthetic
    /// actor's smile → talk pair (residual 49 % → 51 %, over its test's bound).
    pub min_level_spacing: f64,
    /// The finest pyramid level registered (0 = full resolution); the field of a coarser
    /// finest level is already a field of the full-resolution mesh (the mesh is the same at
    /// every level), as DIS medium stops at its finest scale 1. Default 0: on the 1024² pairs
    /// of `benches/peer_pair.py`, stopping at level 1 takes about a third of the time off but
    /// raises the end-point error from 0.349 to 0.529 texel on the face texture's affine +
    /// bumps pair (DIS medium 0.388), 0.127 → 0.196 with the bumps alone, 0.127 → 0.235 on
    /// `flow.py`'s pair: the full-resolution step is where the fine texture decides. The
    /// residuals of the report are those of the full-resolution textures either way.
    pub finest_level: usize,
    /// The textures' noise level `σ` in grey levels of `T_last` (values in [0, 1]), the unit of
    /// the regulariser weight (`μ = λ s² σ²`, module docs). Default 1/255, one step of the 8-bit
    /// texture files: in flat regions the stored texture changes in such steps, and their
    /// rounding is the noise the data term sees there.
    pub noise_level: f64,
    /// Whether the registration's kernels (grey planes, pyramid, gradients, the data term's
    /// bands of rows) use rayon's pool: [`Par::Seq`] runs them on the caller's thread, e.g. on
    /// a background thread that should leave the other cores alone. The result is the same
    /// bit for bit either way. Default [`Par::Rayon`] (serial without the crate's `rayon`
    /// feature).
    pub par: Par,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        RegistrationConfig {
            lambda: 1.0,
            spacing: 16.0,
            levels: 4,
            mesh_levels: 3,
            sparse_min_spacing: 8.0,
            iterations: 3,
            first_mesh_iterations: 2,
            fine_iterations: 1,
            step_tolerance: 0.01,
            energy_tolerance: 2e-2,
            cg_tolerance: 1e-2,
            cg_max_iterations: 60,
            normalise_brightness: true,
            min_level_size: 32,
            global_affine: true,
            affine_iterations: 10,
            min_level_spacing: 0.0,
            finest_level: 0,
            noise_level: 1.0 / 255.0,
            par: Par::Rayon,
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
        if self.mesh_levels == 0 {
            return Err(BlendError::param(
                "mesh_levels",
                self.mesh_levels,
                "must be at least 1",
            ));
        }
        if self.sparse_min_spacing.is_nan() || self.sparse_min_spacing <= 0.0 {
            return Err(BlendError::param(
                "sparse_min_spacing",
                self.sparse_min_spacing,
                "must be positive (infinity keeps every texel)",
            ));
        }
        check_positive("step_tolerance", self.step_tolerance, false)?;
        check_positive("min_level_spacing", self.min_level_spacing, true)?;
        check_positive("noise_level", self.noise_level, false)?;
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
    /// Accepted Gauss-Newton steps of the global affine fit (0 without it).
    pub affine_iterations: usize,
    /// Residual RMS of the (grey, brightness-normalised) registration images at full
    /// resolution with no warp (over the checkerboard half of the texels when the full
    /// resolution is sparse ([`RegistrationConfig::sparse_min_spacing`]) and registered).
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
    /// The dense displacement field `(height, width, 2)`, computed with `par`
    /// ([`ControlMesh::dense_field`]).
    #[must_use]
    pub fn field(&self, par: Par) -> Array3<f32> {
        self.mesh.dense_field(&self.phi, par)
    }
}

/// Minimum number of valid texels for a registration.
pub const MIN_VALID_TEXELS: usize = 16;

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
        return Err(BlendError::channels(
            "incoming reference texture (T_first)",
            (w, h),
            ch,
            ch2,
        ));
    }
    if ch == 0 {
        return Err(BlendError::channels("reference texture", (w, h), 3, 0));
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
    let valid = match mask.as_slice() {
        Some(s) => s.iter().filter(|&&m| m).count(),
        None => mask.iter().filter(|&&m| m).count(),
    };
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
/// [`BlendError::Shape`] for textures or a mask of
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
    // Validates the spacing before any work.
    let final_mesh = ControlMesh::new(w, h, cfg.spacing)?;
    let mask0: Vec<bool> = match mask.as_slice() {
        Some(s) => s.to_vec(),
        None => mask.iter().copied().collect(),
    };
    let normalise = cfg.normalise_brightness;
    let (last, std_last) = prepare_grey(from, &mask0, normalise, |_| 1.0, cfg.par);
    // Contrast too: a lighting gain between the clips scales the texture's variations.
    let gain = |std_first: f64| {
        if std_first > 0.0 && std_last > 0.0 {
            (std_last / std_first) as f32
        } else {
            1.0
        }
    };
    let (first, _) = prepare_grey(to, &mask0, normalise, gain, cfg.par);

    // How many levels: limited by the image size and by a mesh spacing of at least 1 texel.
    let max_by_spacing = cfg.spacing.log2().floor() as usize + 1;
    // Levels above the mesh's serve only the affine fit.
    let wanted = if cfg.global_affine {
        cfg.levels
    } else {
        cfg.levels.min(cfg.mesh_levels)
    };
    let mut levels = wanted.min(max_by_spacing).max(1);
    while levels > 1 && (w.min(h) >> (levels - 1)) < cfg.min_level_size {
        levels -= 1;
    }
    let mut pyr_last = grey_pyramid(last, levels, cfg.par);
    let mut pyr_first = grey_pyramid(first, levels, cfg.par);
    let levels = pyr_last.len().min(pyr_first.len());
    let mut masks = vec![mask0];
    for l in 1..levels {
        let (p, c) = (&pyr_last[l - 1], &pyr_last[l]);
        let halved = downsample_mask(&masks[l - 1], p.width(), p.height(), c.width(), c.height());
        masks.push(halved);
    }

    // The coarsest level's mesh; a finer level whose mesh is finer refines it.
    let mut mesh = ControlMesh::new(w, h, level_spacing(cfg, levels - 1))?;
    let mut sys = System::new(&mesh);
    let mut phi = vec![[0.0f64; 2]; mesh.vertex_count()]; // full-resolution texels
    // Whether the global affine start has been fitted (on the first level with data).
    let mut affine_fitted = false;
    let mut affine_iterations = 0;
    let mut reports = Vec::with_capacity(levels);
    let mut total_iterations = 0;
    let mut rms_before = f64::NAN;
    let mut rms_after = f64::NAN;
    let mut ebuf = Vec::with_capacity(2 * sys.n);
    // The normal equations' buffers, kept from level to level.
    let (mut data, mut rhs, mut delta, mut kphi) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());

    // Coarse levels stop at the finest level registered; the full-resolution level then only
    // gives the report's residuals.
    let finest = cfg.finest_level.min(levels - 1);
    // The coarsest level of the mesh; coarser ones only give the affine fit its start.
    let mesh_top = (cfg.mesh_levels.min(levels) - 1).max(finest);
    // Each level is visited once: its planes and mask move into the level.
    let mut take_level = |l: usize, mesh: &ControlMesh| {
        build_level(
            std::mem::take(&mut pyr_last[l]),
            std::mem::take(&mut pyr_first[l]).into_vec(),
            std::mem::take(&mut masks[l]),
            (l, sparse_at(cfg, mesh, l)),
            mesh,
            cfg.par,
        )
    };
    for l in (finest..levels).rev() {
        if l > mesh_top {
            if l == levels - 1 && cfg.global_affine {
                let lv = take_level(l, &mesh);
                if lv.valid > 0 {
                    (affine_iterations, phi) = affine_start(&lv, &mesh, cfg, 1.0);
                    affine_fitted = true;
                }
            }
            continue;
        }
        let spacing = level_spacing(cfg, l);
        if spacing < mesh.spacing() {
            (mesh, phi) = refine(&mesh, &phi, spacing)?;
            sys = System::new(&mesh);
        }
        // Every value is written before it is read (gather, solve, apply_reg).
        data.resize(sys.data_len(), 0.0);
        for v in [&mut rhs, &mut delta, &mut kphi] {
            v.resize(sys.n, 0.0);
        }
        let lv = take_level(l, &mesh);
        let scale = 1.0 / lv.inv_scale;
        // The same at every level (module docs): Φ and the data scale alike with the level.
        let mu = cfg.lambda * mesh.spacing() * mesh.spacing() * cfg.noise_level * cfg.noise_level;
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
        if cfg.global_affine && !affine_fitted {
            // No level before this one had data, so Φ is still zero here.
            (affine_iterations, phi_l) = affine_start(&lv, &mesh, cfg, scale);
            affine_fitted = true;
        }
        let energy = |p: &Pass, phi_l: &[[f64; 2]], buf: &mut Vec<f64>| -> f64 {
            data_energy(p, lv.valid) + mu * sys.reg_energy(phi_l, buf)
        };
        let max_iterations = if l == 0 {
            cfg.fine_iterations
        } else if l == mesh_top {
            cfg.first_mesh_iterations.min(cfg.iterations)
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
            // Assemble (GᵀG + μK + E) and Gᵀr − μKΦ.
            sys.gather(&lv.bands, &cur.acc, &mut data, &mut rhs);
            let flat: Vec<f64> = phi_l.iter().flat_map(|v| [v[0], v[1]]).collect();
            sys.apply_reg(&flat, &mut kphi);
            for (r, &k) in rhs.iter_mut().zip(&kphi) {
                *r -= mu * k;
            }
            sys.damp(&mut data);
            cg_iterations += sys.solve(
                &data,
                mu,
                &rhs,
                &mut delta,
                (cfg.cg_tolerance, cfg.cg_max_iterations),
                cfg.par,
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
    if finest > 0 {
        if final_mesh.spacing() < mesh.spacing() {
            (mesh, phi) = refine(&mesh, &phi, final_mesh.spacing())?;
        }
        let lv = build_cost_level(
            std::mem::take(&mut pyr_last[0]),
            std::mem::take(&mut pyr_first[0]).into_vec(),
            std::mem::take(&mut masks[0]),
            &mesh,
            cfg.par,
        );
        rms_before = rms(&lv.identity_pass());
        rms_after = rms(&lv.pass(&mesh, &phi, false));
    }
    debug_assert_eq!(mesh, final_mesh, "the field is on the configured mesh");
    Ok(Registration {
        mesh,
        phi,
        report: RegistrationReport {
            levels: reports,
            iterations: total_iterations,
            affine_iterations,
            rms_before,
            rms_after,
        },
    })
}

/// The global affine fit on level `lv` (`affine.rs`): its accepted steps and its field as
/// vertex displacements of `mesh`, times `scale` (1 for full-resolution texels).
fn affine_start(
    lv: &data_term::Level,
    mesh: &ControlMesh,
    cfg: &RegistrationConfig,
    scale: f64,
) -> (usize, Vec<[f64; 2]>) {
    let basis = AffineBasis::new(mesh);
    let fit = fit_affine(lv, &basis, cfg.affine_iterations, cfg.step_tolerance);
    (fit.iterations, basis.field(&fit.params, scale))
}

/// `phi` on `mesh` moved onto the finer mesh of `spacing`: a finer mesh holds the coarser
/// mesh's field exactly (each coarse triangle is four fine ones), so Φ moves over by
/// interpolation.
fn refine(
    mesh: &ControlMesh,
    phi: &[[f64; 2]],
    spacing: f64,
) -> Result<(ControlMesh, Vec<[f64; 2]>)> {
    let finer = ControlMesh::new(mesh.width(), mesh.height(), spacing)?;
    let phi = (0..finer.vertex_count())
        .map(|v| {
            let (x, y) = finer.position(v);
            mesh.displacement(phi, x, y)
        })
        .collect();
    Ok((finer, phi))
}

/// The mesh spacing of level `l` in full-resolution texels: the configured spacing, doubled
/// (at most `l` times, so never coarser than the same mesh at the level's resolution) until it
/// is at least [`RegistrationConfig::min_level_spacing`] texels of the level.
fn level_spacing(cfg: &RegistrationConfig, l: usize) -> f64 {
    let texels_per_level_texel = 2f64.powi(l as i32);
    let mut s = cfg.spacing;
    for _ in 0..l {
        if s / texels_per_level_texel >= cfg.min_level_spacing {
            break;
        }
        s *= 2.0;
    }
    s
}

/// Whether level `l` with `mesh` sums only a checkerboard of its texels
/// ([`RegistrationConfig::sparse_min_spacing`]).
fn sparse_at(cfg: &RegistrationConfig, mesh: &ControlMesh, l: usize) -> bool {
    mesh.spacing() / 2f64.powi(l as i32) >= cfg.sparse_min_spacing
}

fn rms(p: &Pass) -> f64 {
    if p.count == 0 {
        f64::NAN
    } else {
        (p.cost / p.count as f64).sqrt()
    }
}
