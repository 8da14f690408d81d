//! Poisson seam concealment in texture space, factorised once per mesh and resolution.
//!
//! The mosaic `M_p = layers[labels[p]][p]` jumps where the camera label changes (paper §4.3:
//! the cameras differ in colour response, exposure and light). The jumps are concealed by
//! solving a screened Poisson problem on the [texel graph](crate::texel_graph) of the charts,
//! in which texels on either side of a UV seam that is one edge on the mesh are neighbours.
//!
//! # Formulation
//! Per colour channel, the texture `T` minimises
//!
//! ```text
//! E(T) = Σ_{(p,q) ∈ links} (T_p − T_q − g_pq)²  +  ε Σ_p (T_p − F_p)²
//! ```
//!
//! - the **guidance** `g_pq = S_p − S_q` takes both samples from *one* image: for a link with
//!   `p` the lower node index, the layer of `p`'s camera if that camera sees `q`, otherwise the
//!   layer of `q`'s camera if it sees `p`, otherwise `g_pq = 0`. Inside a label region this is
//!   the mosaic's own gradient; across a label seam it is a within-camera gradient, so the
//!   seam's jump is not part of the guidance and disappears. Where either texel is a **hole**
//!   (its label is [`NO_CAMERA`], or its camera does not see it) both samples come from the
//!   `fill` image, so the fill is blended in by its own gradients;
//! - the **anchor** `F` is the mosaic where a camera sees the texel and the fill elsewhere;
//!   `ε` ([`PoissonConfig::epsilon`]) keeps the system positive definite and the result close
//!   to the mosaic away from seams: a correction decays over about `1/√ε` texels.
//!
//! Setting `∂E/∂T = 0` gives the sparse symmetric positive definite system
//!
//! ```text
//! (L + ε I) T = div g + ε F,     (L T)_p = deg(p) T_p − Σ_{q~p} T_q,   (div g)_p = Σ_{q~p} g_pq,
//! ```
//!
//! with `L` the graph Laplacian. Its matrix depends only on the graph, so it is factorised once
//! (`L + εI = P Lₗ Lₗᵀ Pᵀ`, supernodal Cholesky with an approximate-minimum-degree ordering,
//! from `faer`) and every frame costs one forward and one backward triangular solve per
//! channel (the three channels in parallel). The unknown actually solved for is the
//! **correction** `C = T − F`:
//!
//! ```text
//! (L + ε I) C = Σ_{q~p} r_pq,     r_pq = g_pq − (F_p − F_q),
//! ```
//!
//! which is the same system (since `(L + εI) F − ε F = L F = Σ_q (F_p − F_q)`), but its right
//! side vanishes on every link whose two texels come from the same camera: only seams and hole
//! borders drive it. A constant correction is reproduced exactly (`L 1 = 0`).
//!
//! Texels outside every chart are not unknowns: they take the fill.
//!
//! # Coarse correction ([`PoissonConfig::coarsening`] = `f > 1`)
//! `C` is smooth inside every label region (it is screened-harmonic there) and jumps only at
//! label seams and hole borders. With `f > 1` the same problem is solved for `C` on the texel
//! graph of the mesh at `W/f × H/f` (factorised once, `ε` scaled by `f²` so that a correction
//! spreads over the same part of the texture): a coarse texel takes the label of its central
//! fine texel, its layer values are the means over its fine texels (of its chart) that the
//! camera sees, and only links whose two coarse texels differ in label carry a right side.
//! The fine correction is the bilinear interpolation of the coarse one **over the coarse texels
//! of the fine texel's own label and chart** (weights renormalised; the nearest such coarse
//! texel within two when none of the four qualifies, zero when there is none), so it keeps
//! its jump at the seam. The result is `T = F + C↑`. This costs about `f²` times less per frame;
//! its deviation from the exact solve is measured in the tests: on a 128² two-chart texture
//! with a 0.2 offset between cameras, mean 1.3·10⁻⁴ / largest 2.9·10⁻³ for `f = 2` and
//! 2.7·10⁻⁴ / 4.6·10⁻³ for `f = 4` (under 0.2 % / 2.5 % of the jump), seam jump left
//! 0.005–0.006 against 0.004 for the exact solve.
//!
//! # Seam jump
//! The [`PoissonReport`] measures the mean colour difference `⅓ Σ_k |X_p,k − X_q,k|` over the
//! (fine) links whose two texels are seen by different cameras, on the input mosaic and on the
//! result, and the same over links between a seen texel and a hole.

use std::sync::Mutex;

use facecore::{Image, TexelMap, TriMesh};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use ndarray::{Array2, Array3};

use crate::colour::check_layers;
use crate::error::{Result, TexError};
use crate::texel_graph::{NOT_IN_GRAPH, TexelGraph};

/// Label of a texel that no camera provides.
pub const NO_CAMERA: u16 = u16::MAX;

/// Internal label of a coarse texel without fine texels of its chart: it drives nothing.
const PASSIVE: u16 = u16::MAX - 1;

/// Radius (in coarse texels) of the fallback search for a coarse texel of the same label.
const UPSAMPLE_SEARCH_RADIUS: isize = 2;

/// Options of [`SeamPoisson`].
#[derive(Debug, Clone, PartialEq)]
pub struct PoissonConfig {
    /// Weight `ε` of the data anchor relative to the unit weight of a link, at the texture's
    /// resolution (default `1e-3`: a seam's correction spreads over about 30 texels on either
    /// side).
    pub epsilon: f64,
    /// Solve for the correction on a grid this many times coarser (1 = exact, at the texture's
    /// resolution; see the module docs). The texture size must be a multiple of it.
    pub coarsening: usize,
}

impl Default for PoissonConfig {
    fn default() -> Self {
        PoissonConfig {
            epsilon: 1e-3,
            coarsening: 1,
        }
    }
}

/// What one concealment did.
#[derive(Debug, Clone, PartialEq)]
pub struct PoissonReport {
    /// Mean colour difference across links whose texels are seen by different cameras, in
    /// the input mosaic.
    pub seam_jump_before: f64,
    /// The same in the result.
    pub seam_jump_after: f64,
    /// Number of such label-seam links.
    pub seam_links: usize,
    /// Mean colour difference across links between a seen texel and a hole, before
    /// (mosaic against fill).
    pub hole_jump_before: f64,
    /// The same in the result.
    pub hole_jump_after: f64,
    /// Number of such hole-border links.
    pub hole_links: usize,
    /// Number of hole texels (in a chart, seen by no camera).
    pub hole_texels: usize,
}

/// A factorised `L + εI`.
struct Factor {
    n: usize,
    symbolic: SymbolicCholesky<u32>,
    values: Vec<f64>,
}

fn factor_error(unknowns: usize, e: impl std::fmt::Debug) -> TexError {
    TexError::Factorisation {
        unknowns,
        message: format!("{e:?}"),
    }
}

fn parallelism() -> Par {
    #[cfg(feature = "rayon")]
    {
        Par::rayon(0)
    }
    #[cfg(not(feature = "rayon"))]
    {
        Par::Seq
    }
}

impl Factor {
    fn new(graph: &TexelGraph, epsilon: f64) -> Result<Factor> {
        let n = graph.num_nodes();
        if n == 0 {
            return Err(TexError::InvalidParameter {
                name: "texel map",
                message: "no texel lies in a chart: check the mesh's UVs and the texture size"
                    .into(),
            });
        }
        // Upper triangle in CSC: column j holds its neighbours i < j (ascending), then (j, j).
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(graph.links.len() + n);
        let mut vals = Vec::with_capacity(graph.links.len() + n);
        col_ptr.push(0u32);
        for j in 0..n {
            let nb = graph.neighbours(j);
            for &i in nb.iter().filter(|&&i| (i as usize) < j) {
                row_idx.push(i);
                vals.push(-1.0f64);
            }
            row_idx.push(j as u32);
            vals.push(nb.len() as f64 + epsilon);
            col_ptr.push(row_idx.len() as u32);
        }
        let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let a = SparseColMatRef::new(sym, &vals);
        let symbolic = factorize_symbolic_cholesky(
            sym,
            Side::Upper,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| factor_error(n, e))?;
        let mut values = Vec::new();
        values
            .try_reserve_exact(symbolic.len_val())
            .map_err(|e| factor_error(n, e))?;
        values.resize(symbolic.len_val(), 0.0f64);
        let par = parallelism();
        let mut mem = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|e| factor_error(n, e))?;
        symbolic
            .factorize_numeric_llt(
                &mut values,
                a,
                Side::Upper,
                LltRegularization::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| factor_error(n, e))?;
        Ok(Factor {
            n,
            symbolic,
            values,
        })
    }

    fn scratch(&self) -> Result<MemBuffer> {
        MemBuffer::try_new(self.symbolic.solve_in_place_scratch::<f64>(1, Par::Seq))
            .map_err(|e| factor_error(self.n, e))
    }

    fn solve(&self, x: &mut [f64], mem: &mut MemBuffer) {
        LltRef::new(&self.symbolic, &self.values).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(x, self.n, 1),
            Par::Seq,
            MemStack::new(mem),
        );
    }
}

/// The coarse level of [`PoissonConfig::coarsening`].
struct Coarse {
    /// Coarsening factor.
    f: usize,
    /// The coarse texel graph (its system is the one factorised).
    graph: TexelGraph,
    /// Fine nodes of every coarse node's block that lie in its chart (CSR).
    children_start: Vec<u32>,
    children: Vec<u32>,
    /// The fine node nearest the centre of every coarse node's block, or `NOT_IN_GRAPH`.
    rep: Vec<u32>,
}

impl Coarse {
    fn new(mesh: &TriMesh, fine: &TexelGraph, f: usize) -> Result<Coarse> {
        let (w, h) = (fine.width, fine.height);
        if w % f != 0 || h % f != 0 {
            return Err(TexError::InvalidParameter {
                name: "coarsening",
                message: format!(
                    "the texture size {w}×{h} is not a multiple of the coarsening {f}"
                ),
            });
        }
        let (cw, ch) = (w / f, h / f);
        let cmap = TexelMap::new(mesh, cw, ch)?;
        let graph = TexelGraph::new(mesh, &cmap)?;
        let nc = graph.num_nodes();
        let mut children_start = Vec::with_capacity(nc + 1);
        let mut children = Vec::new();
        let mut rep = Vec::with_capacity(nc);
        children_start.push(0u32);
        let centre = (f as f64 - 1.0) / 2.0;
        for i in 0..nc {
            let t = graph.texel_of[i] as usize;
            let (cr, cc) = (t / cw, t % cw);
            let chart = graph.chart_of[i];
            let mut best: Option<(f64, u32)> = None;
            for a in 0..f {
                for b in 0..f {
                    let p = (cr * f + a) * w + cc * f + b;
                    let node = fine.node_of[p];
                    if node == NOT_IN_GRAPH || fine.chart_of[node as usize] != chart {
                        continue;
                    }
                    children.push(node);
                    let d = (a as f64 - centre).powi(2) + (b as f64 - centre).powi(2);
                    if best.is_none_or(|(bd, _)| d < bd) {
                        best = Some((d, node));
                    }
                }
            }
            children_start.push(children.len() as u32);
            rep.push(best.map_or(NOT_IN_GRAPH, |(_, n)| n));
        }
        Ok(Coarse {
            f,
            graph,
            children_start,
            children,
            rep,
        })
    }

    fn children(&self, i: usize) -> &[u32] {
        &self.children[self.children_start[i] as usize..self.children_start[i + 1] as usize]
    }
}

/// Per-frame buffers, reused between calls.
struct Scratch {
    anchor: Vec<[f32; 3]>,
    label: Vec<u16>,
    coarse_label: Vec<u16>,
    rhs: [Vec<f64>; 3],
    mem: Vec<MemBuffer>,
}

/// The factorised seam system of one mesh and texture resolution (see the module docs).
pub struct SeamPoisson {
    graph: TexelGraph,
    epsilon: f64,
    coarse: Option<Coarse>,
    factor: Factor,
    scratch: Mutex<Option<Scratch>>,
}

impl std::fmt::Debug for SeamPoisson {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SeamPoisson")
            .field("width", &self.graph.width)
            .field("height", &self.graph.height)
            .field("texels", &self.graph.num_nodes())
            .field("links", &self.graph.links.len())
            .field("seam_links", &self.graph.num_seam_links())
            .field("epsilon", &self.epsilon)
            .field("coarsening", &self.coarsening())
            .field("unknowns", &self.factor.n)
            .field("factor_nonzeros", &self.factor.values.len())
            .finish()
    }
}

/// Reads the 3 channels of texel `t` (row-major) of a `w`-wide image.
#[inline]
fn px(img: &Image, t: usize, w: usize) -> [f32; 3] {
    let (r, c) = (t / w, t % w);
    [img[[r, c, 0]], img[[r, c, 1]], img[[r, c, 2]]]
}

/// Runs `f(i)` for every index, writing the three results into the three slices; in parallel
/// when asked (and the `rayon` feature is on).
fn for_each_node3(parallel: bool, out: &mut [Vec<f64>; 3], f: impl Fn(usize) -> [f64; 3] + Sync) {
    let [r0, r1, r2] = out;
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::prelude::*;
        r0.par_iter_mut()
            .zip(r1.par_iter_mut())
            .zip(r2.par_iter_mut())
            .enumerate()
            .for_each(|(i, ((x0, x1), x2))| {
                let v = f(i);
                (*x0, *x1, *x2) = (v[0], v[1], v[2]);
            });
        return;
    }
    let _ = parallel;
    for i in 0..r0.len() {
        let v = f(i);
        (r0[i], r1[i], r2[i]) = (v[0], v[1], v[2]);
    }
}

impl SeamPoisson {
    /// Builds the texel graph of `map` (a texel map of `mesh`) and factorises the system (at
    /// the coarse resolution when [`PoissonConfig::coarsening`] > 1).
    ///
    /// # Errors
    /// [`TexError::InvalidParameter`] for an `epsilon` that is not positive and finite, a
    /// coarsening of 0 or one that does not divide the texture size, or an empty map;
    /// [`TexError::TexelMapMismatch`] for a map of another mesh; [`TexError::Factorisation`]
    /// when the factoriser fails (out of memory).
    pub fn new(mesh: &TriMesh, map: &TexelMap, cfg: &PoissonConfig) -> Result<SeamPoisson> {
        if !(cfg.epsilon.is_finite() && cfg.epsilon > 0.0) {
            return Err(TexError::InvalidParameter {
                name: "epsilon",
                message: format!(
                    "{}: the anchor weight must be positive and finite (e.g. 1e-3)",
                    cfg.epsilon
                ),
            });
        }
        if cfg.coarsening == 0 {
            return Err(TexError::InvalidParameter {
                name: "coarsening",
                message: "0: use 1 for the exact solve, 2 or 4 for a coarse correction".into(),
            });
        }
        let graph = TexelGraph::new(mesh, map)?;
        if cfg.coarsening == 1 {
            return Self::from_graph(graph, cfg.epsilon);
        }
        let coarse = Coarse::new(mesh, &graph, cfg.coarsening)?;
        let f2 = (cfg.coarsening * cfg.coarsening) as f64;
        let factor = Factor::new(&coarse.graph, cfg.epsilon * f2)?;
        Ok(SeamPoisson {
            graph,
            epsilon: cfg.epsilon,
            coarse: Some(coarse),
            factor,
            scratch: Mutex::new(None),
        })
    }

    /// Factorises the exact (full-resolution) system of a given graph.
    ///
    /// # Errors
    /// As [`SeamPoisson::new`].
    pub fn from_graph(graph: TexelGraph, epsilon: f64) -> Result<SeamPoisson> {
        if !(epsilon.is_finite() && epsilon > 0.0) {
            return Err(TexError::InvalidParameter {
                name: "epsilon",
                message: format!("{epsilon}: the anchor weight must be positive and finite"),
            });
        }
        let factor = Factor::new(&graph, epsilon)?;
        Ok(SeamPoisson {
            graph,
            epsilon,
            coarse: None,
            factor,
            scratch: Mutex::new(None),
        })
    }

    /// The texel graph (at the texture's resolution).
    #[must_use]
    pub fn graph(&self) -> &TexelGraph {
        &self.graph
    }

    /// The graph whose system is factorised (the coarse one when coarsening).
    #[must_use]
    pub fn solve_graph(&self) -> &TexelGraph {
        self.coarse.as_ref().map_or(&self.graph, |c| &c.graph)
    }

    /// The anchor weight `ε` at the texture's resolution.
    #[must_use]
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    /// The anchor weight of the factorised system (`ε f²` when coarsening by `f`).
    #[must_use]
    pub fn solve_epsilon(&self) -> f64 {
        let f = self.coarsening() as f64;
        self.epsilon * f * f
    }

    /// The coarsening factor (1 = exact).
    #[must_use]
    pub fn coarsening(&self) -> usize {
        self.coarse.as_ref().map_or(1, |c| c.f)
    }

    /// Number of stored values of the Cholesky factor.
    #[must_use]
    pub fn factor_nonzeros(&self) -> usize {
        self.factor.values.len()
    }

    /// Solves the factorised system `(L + ε I) x = b` of [`SeamPoisson::solve_graph`] for one
    /// channel in place (`x` holds `b` on entry).
    ///
    /// # Errors
    /// [`TexError::InvalidParameter`] when `x` is not one value per unknown long,
    /// [`TexError::Factorisation`] when the solve's workspace cannot be allocated.
    pub fn solve_in_place(&self, x: &mut [f64]) -> Result<()> {
        if x.len() != self.factor.n {
            return Err(TexError::InvalidParameter {
                name: "right-hand side",
                message: format!("{} values for {} unknowns", x.len(), self.factor.n),
            });
        }
        let mut mem = self.factor.scratch()?;
        self.factor.solve(x, &mut mem);
        Ok(())
    }

    /// Conceals the seams of the mosaic of `layers` under `labels` into `out` (resized to
    /// `H × W × 3` if needed); see the module docs.
    ///
    /// `layers[c]` is camera `c` in texture space, `valid[c]` the texels it sees, `labels` the
    /// camera of every texel (row-major, [`NO_CAMERA`] for none), `fill` the texture for
    /// texels no camera sees (the still texture or [`crate::fill::smooth_fill`]).
    ///
    /// # Errors
    /// [`TexError::LayerCount`], [`TexError::LayerShape`], [`TexError::MaskShape`],
    /// [`TexError::LabelsLength`], [`TexError::LabelOutOfRange`] for inconsistent inputs
    /// (sizes must be this system's texture size), [`TexError::InvalidParameter`] for more
    /// than 65533 cameras, [`TexError::Factorisation`] when the solve's workspace cannot be
    /// allocated.
    pub fn conceal_into(
        &self,
        layers: &[Image],
        valid: &[Array2<bool>],
        labels: &[u16],
        fill: &Image,
        out: &mut Image,
    ) -> Result<PoissonReport> {
        self.conceal_impl(layers, valid, labels, fill, out, cfg!(feature = "rayon"))
    }

    /// [`SeamPoisson::conceal_into`], in parallel or serially (same result either way).
    fn conceal_impl(
        &self,
        layers: &[Image],
        valid: &[Array2<bool>],
        labels: &[u16],
        fill: &Image,
        out: &mut Image,
        parallel: bool,
    ) -> Result<PoissonReport> {
        let (h, w) = check_layers(layers, valid)?;
        let (gh, gw) = (self.graph.height, self.graph.width);
        if (h, w) != (gh, gw) {
            return Err(TexError::LayerShape {
                what: "layer 0".into(),
                expected: [gh, gw, 3],
                found: [h, w, 3],
            });
        }
        if fill.dim() != (h, w, 3) {
            let d = fill.dim();
            return Err(TexError::LayerShape {
                what: "fill".into(),
                expected: [h, w, 3],
                found: [d.0, d.1, d.2],
            });
        }
        if labels.len() != h * w {
            return Err(TexError::LabelsLength {
                expected: h * w,
                found: labels.len(),
            });
        }
        let cams = layers.len();
        if cams >= PASSIVE as usize {
            return Err(TexError::InvalidParameter {
                name: "layers",
                message: format!("{cams} cameras: at most {} are supported", PASSIVE - 1),
            });
        }
        if let Some((texel, &label)) = labels
            .iter()
            .enumerate()
            .find(|&(_, &l)| l != NO_CAMERA && l as usize >= cams)
        {
            return Err(TexError::LabelOutOfRange {
                texel,
                label,
                cameras: cams,
            });
        }
        let g = &self.graph;
        let n = g.num_nodes();
        let nu = self.factor.n;
        let nc = self.coarse.as_ref().map_or(0, |c| c.graph.num_nodes());
        let mut guard = self.scratch.lock().unwrap_or_else(|e| e.into_inner());
        if guard.as_ref().is_none_or(|s| s.anchor.len() != n) {
            *guard = Some(Scratch {
                anchor: vec![[0.0; 3]; n],
                label: vec![NO_CAMERA; n],
                coarse_label: vec![PASSIVE; nc],
                rhs: [vec![0.0; nu], vec![0.0; nu], vec![0.0; nu]],
                mem: (0..3)
                    .map(|_| self.factor.scratch())
                    .collect::<Result<Vec<_>>>()?,
            });
        }
        let Some(s) = guard.as_mut() else {
            unreachable!("scratch was just created")
        };
        let sees = |cam: u16, t: usize| valid[cam as usize][[t / w, t % w]];
        // Effective labels and anchors of the texels.
        for i in 0..n {
            let t = g.texel_of[i] as usize;
            let l = labels[t];
            if l != NO_CAMERA && sees(l, t) {
                s.label[i] = l;
                s.anchor[i] = px(&layers[l as usize], t, w);
            } else {
                s.label[i] = NO_CAMERA;
                s.anchor[i] = px(fill, t, w);
            }
        }
        // Right-hand side.
        match &self.coarse {
            None => {
                let (anchor, label) = (&s.anchor, &s.label);
                // Guidance of the link (a, b), a < b: S_a − S_b from one image.
                let guidance = |a: usize, b: usize| -> [f32; 3] {
                    let (la, lb) = (label[a], label[b]);
                    let (ta, tb) = (g.texel_of[a] as usize, g.texel_of[b] as usize);
                    let img = if la == NO_CAMERA || lb == NO_CAMERA {
                        Some(fill)
                    } else if sees(la, tb) {
                        Some(&layers[la as usize])
                    } else if sees(lb, ta) {
                        Some(&layers[lb as usize])
                    } else {
                        None
                    };
                    img.map_or([0.0; 3], |img| {
                        let (x, y) = (px(img, ta, w), px(img, tb, w));
                        [x[0] - y[0], x[1] - y[1], x[2] - y[2]]
                    })
                };
                for_each_node3(parallel, &mut s.rhs, |i| {
                    let mut acc = [0.0f64; 3];
                    for &j in g.neighbours(i) {
                        let j = j as usize;
                        if label[i] == label[j] {
                            // Same camera (or both holes): g equals the anchor difference.
                            continue;
                        }
                        let gab = guidance(i.min(j), i.max(j));
                        let sign = if i < j { 1.0f32 } else { -1.0 };
                        for k in 0..3 {
                            acc[k] += f64::from(sign * gab[k] - (anchor[i][k] - anchor[j][k]));
                        }
                    }
                    acc
                });
            }
            Some(co) => {
                let cg = &co.graph;
                for i in 0..nc {
                    let r = co.rep[i];
                    s.coarse_label[i] = if r == NOT_IN_GRAPH {
                        PASSIVE
                    } else {
                        s.label[r as usize]
                    };
                }
                let clabel = &s.coarse_label;
                // Mean over a coarse texel's fine texels of a camera's layer (or the fill).
                let value = |cam: u16, i: usize| -> Option<[f32; 3]> {
                    let mut acc = [0.0f32; 3];
                    let mut cnt = 0u32;
                    for &p in co.children(i) {
                        let t = g.texel_of[p as usize] as usize;
                        let v = if cam == NO_CAMERA {
                            px(fill, t, w)
                        } else if sees(cam, t) {
                            px(&layers[cam as usize], t, w)
                        } else {
                            continue;
                        };
                        cnt += 1;
                        for k in 0..3 {
                            acc[k] += v[k];
                        }
                    }
                    (cnt > 0).then(|| acc.map(|a| a / cnt as f32))
                };
                let residual = |i: usize, j: usize| -> Option<[f32; 3]> {
                    let (a, b) = (i.min(j), i.max(j));
                    let (la, lb) = (clabel[a], clabel[b]);
                    let (fa, fb) = (value(la, a)?, value(lb, b)?);
                    let gab = if la == NO_CAMERA || lb == NO_CAMERA {
                        let (x, y) = (value(NO_CAMERA, a)?, value(NO_CAMERA, b)?);
                        [x[0] - y[0], x[1] - y[1], x[2] - y[2]]
                    } else if let Some(y) = value(la, b) {
                        [fa[0] - y[0], fa[1] - y[1], fa[2] - y[2]]
                    } else if let Some(x) = value(lb, a) {
                        [x[0] - fb[0], x[1] - fb[1], x[2] - fb[2]]
                    } else {
                        [0.0; 3]
                    };
                    // r_ab = g_ab − (F_a − F_b).
                    Some([
                        gab[0] - (fa[0] - fb[0]),
                        gab[1] - (fa[1] - fb[1]),
                        gab[2] - (fa[2] - fb[2]),
                    ])
                };
                for_each_node3(parallel, &mut s.rhs, |i| {
                    let mut acc = [0.0f64; 3];
                    for &j in cg.neighbours(i) {
                        let j = j as usize;
                        let (li, lj) = (clabel[i], clabel[j]);
                        if li == lj || li == PASSIVE || lj == PASSIVE {
                            continue;
                        }
                        if let Some(r) = residual(i, j) {
                            let sign = if i < j { 1.0f32 } else { -1.0 };
                            for k in 0..3 {
                                acc[k] += f64::from(sign * r[k]);
                            }
                        }
                    }
                    acc
                });
            }
        }
        // One solve per channel; channels in parallel.
        {
            let [r0, r1, r2] = &mut s.rhs;
            let [m0, m1, m2] = &mut s.mem[..] else {
                unreachable!("three solve workspaces")
            };
            let fac = &self.factor;
            #[cfg(feature = "rayon")]
            let done = parallel && {
                rayon::join(
                    || fac.solve(r0, m0),
                    || rayon::join(|| fac.solve(r1, m1), || fac.solve(r2, m2)),
                );
                true
            };
            #[cfg(not(feature = "rayon"))]
            let done = false;
            if !done {
                fac.solve(r0, m0);
                fac.solve(r1, m1);
                fac.solve(r2, m2);
            }
        }
        // Result: T = F + C (C up-sampled when coarse).
        if out.dim() != (h, w, 3) {
            *out = Array3::zeros((h, w, 3));
        }
        out.assign(fill);
        match &self.coarse {
            None => {
                for i in 0..n {
                    let t = g.texel_of[i] as usize;
                    let (r, c) = (t / w, t % w);
                    for k in 0..3 {
                        out[[r, c, k]] = (f64::from(s.anchor[i][k]) + s.rhs[k][i]) as f32;
                    }
                }
            }
            Some(co) => {
                let cg = &co.graph;
                let (cw, chh) = (cg.width, cg.height);
                let f = co.f as f64;
                for i in 0..n {
                    let t = g.texel_of[i] as usize;
                    let (r, c) = (t / w, t % w);
                    let (l, chart) = (s.label[i], g.chart_of[i]);
                    let ok = |cr: isize, cc: isize| -> Option<usize> {
                        if cr < 0 || cc < 0 || cr >= chh as isize || cc >= cw as isize {
                            return None;
                        }
                        let node = cg.node_of[cr as usize * cw + cc as usize];
                        (node != NOT_IN_GRAPH
                            && cg.chart_of[node as usize] == chart
                            && s.coarse_label[node as usize] == l)
                            .then_some(node as usize)
                    };
                    let x = (c as f64 + 0.5) / f - 0.5;
                    let y = (r as f64 + 0.5) / f - 0.5;
                    let (x0, y0) = (x.floor(), y.floor());
                    let (fx, fy) = (x - x0, y - y0);
                    let (x0, y0) = (x0 as isize, y0 as isize);
                    let mut acc = [0.0f64; 3];
                    let mut wsum = 0.0f64;
                    for (dy, dx, wt) in [
                        (0, 0, (1.0 - fx) * (1.0 - fy)),
                        (0, 1, fx * (1.0 - fy)),
                        (1, 0, (1.0 - fx) * fy),
                        (1, 1, fx * fy),
                    ] {
                        if let Some(node) = ok(y0 + dy, x0 + dx) {
                            // A floor keeps a texel exactly on a coarse centre well defined.
                            let wt = wt.max(1e-9);
                            wsum += wt;
                            for k in 0..3 {
                                acc[k] += wt * s.rhs[k][node];
                            }
                        }
                    }
                    if wsum <= 0.0 {
                        let (cr, cc) = (y.round() as isize, x.round() as isize);
                        let mut best: Option<(f64, usize)> = None;
                        for dy in -UPSAMPLE_SEARCH_RADIUS..=UPSAMPLE_SEARCH_RADIUS {
                            for dx in -UPSAMPLE_SEARCH_RADIUS..=UPSAMPLE_SEARCH_RADIUS {
                                if let Some(node) = ok(cr + dy, cc + dx) {
                                    let d = ((cr + dy) as f64 - y).powi(2)
                                        + ((cc + dx) as f64 - x).powi(2);
                                    if best.is_none_or(|(bd, _)| d < bd) {
                                        best = Some((d, node));
                                    }
                                }
                            }
                        }
                        if let Some((_, node)) = best {
                            wsum = 1.0;
                            for k in 0..3 {
                                acc[k] = s.rhs[k][node];
                            }
                        }
                    }
                    let inv = if wsum > 0.0 { 1.0 / wsum } else { 0.0 };
                    for k in 0..3 {
                        out[[r, c, k]] = (f64::from(s.anchor[i][k]) + acc[k] * inv) as f32;
                    }
                }
            }
        }
        Ok(self.report(&s.label, &s.anchor, out))
    }

    /// Seam and hole jumps before (anchors) and after (`out`).
    fn report(&self, label: &[u16], anchor: &[[f32; 3]], out: &Image) -> PoissonReport {
        let g = &self.graph;
        let w = g.width;
        let mut rep = PoissonReport {
            seam_jump_before: 0.0,
            seam_jump_after: 0.0,
            seam_links: 0,
            hole_jump_before: 0.0,
            hole_jump_after: 0.0,
            hole_links: 0,
            hole_texels: label.iter().filter(|&&l| l == NO_CAMERA).count(),
        };
        for &[a, b] in &g.links {
            let (a, b) = (a as usize, b as usize);
            let (la, lb) = (label[a], label[b]);
            if la == lb {
                continue;
            }
            let (ta, tb) = (g.texel_of[a] as usize, g.texel_of[b] as usize);
            let (fa, fb) = (anchor[a], anchor[b]);
            let (oa, ob) = (px(out, ta, w), px(out, tb, w));
            let mut before = 0.0f64;
            let mut after = 0.0f64;
            for k in 0..3 {
                before += f64::from((fa[k] - fb[k]).abs()) / 3.0;
                after += f64::from((oa[k] - ob[k]).abs()) / 3.0;
            }
            if la == NO_CAMERA || lb == NO_CAMERA {
                rep.hole_links += 1;
                rep.hole_jump_before += before;
                rep.hole_jump_after += after;
            } else {
                rep.seam_links += 1;
                rep.seam_jump_before += before;
                rep.seam_jump_after += after;
            }
        }
        if rep.seam_links > 0 {
            rep.seam_jump_before /= rep.seam_links as f64;
            rep.seam_jump_after /= rep.seam_links as f64;
        }
        if rep.hole_links > 0 {
            rep.hole_jump_before /= rep.hole_links as f64;
            rep.hole_jump_after /= rep.hole_links as f64;
        }
        rep
    }

    /// Allocating twin of [`SeamPoisson::conceal_into`].
    ///
    /// # Errors
    /// As [`SeamPoisson::conceal_into`].
    pub fn conceal(
        &self,
        layers: &[Image],
        valid: &[Array2<bool>],
        labels: &[u16],
        fill: &Image,
    ) -> Result<(Image, PoissonReport)> {
        let mut out = Array3::zeros((self.graph.height, self.graph.width, 3));
        let rep = self.conceal_impl(
            layers,
            valid,
            labels,
            fill,
            &mut out,
            cfg!(feature = "rayon"),
        )?;
        Ok((out, rep))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fill::{seen_mask, smooth_fill};
    use facecore::NO_TRIANGLE;
    use facecore::nalgebra::{Point2, Point3};
    use proptest::prelude::*;

    /// One chart: a unit quad of two triangles sharing a non-seam edge, covering most of the
    /// texture.
    fn quad_mesh() -> TriMesh {
        TriMesh::new(
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(1.0, 1.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
            ],
            vec![
                Point2::new(0.02, 0.02),
                Point2::new(0.98, 0.02),
                Point2::new(0.98, 0.98),
                Point2::new(0.02, 0.98),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .expect("mesh")
    }

    /// Two charts: the same quad, but its diagonal 0–2 is a UV seam: triangle 0 sits in the
    /// left half of the texture, triangle 1 in the right half.
    fn two_chart_mesh() -> TriMesh {
        TriMesh::new(
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(1.0, 1.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
            ],
            vec![
                // Triangle 0: vertices 0, 1, 2.
                Point2::new(0.03, 0.03),
                Point2::new(0.47, 0.03),
                Point2::new(0.47, 0.97),
                // Triangle 1: vertices 0, 2, 3.
                Point2::new(0.53, 0.03),
                Point2::new(0.97, 0.97),
                Point2::new(0.53, 0.97),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
            vec![[0, 1, 2], [3, 4, 5]],
        )
        .expect("mesh")
    }

    /// The 3-D point of every texel (`None` outside the charts).
    fn surface_points(mesh: &TriMesh, map: &TexelMap) -> Vec<Option<Point3<f64>>> {
        (0..map.tri.len())
            .map(|p| {
                let t = map.tri[p];
                (t != NO_TRIANGLE).then(|| {
                    let tri = mesh.triangles[t as usize];
                    let b = map.bary[p];
                    let mut x = Point3::origin();
                    for k in 0..3 {
                        x += mesh.positions[tri[k] as usize].coords * f64::from(b[k]);
                    }
                    x
                })
            })
            .collect()
    }

    /// A smooth colour field on the surface, sampled per texel (zero outside the charts).
    fn surface_texture(mesh: &TriMesh, map: &TexelMap, offset: f32) -> Image {
        let pts = surface_points(mesh, map);
        Array3::from_shape_fn((map.height, map.width, 3), |(r, c, k)| {
            pts[r * map.width + c].map_or(0.0, |x| {
                let (u, v) = (x.x as f32, x.y as f32);
                let base = match k {
                    0 => 0.4 + 0.2 * (3.0 * u + 1.0).sin(),
                    1 => 0.5 + 0.15 * (2.0 * v - u).cos(),
                    _ => 0.3 + 0.1 * u * v,
                };
                base + offset
            })
        })
    }

    fn all_valid(map: &TexelMap, n: usize) -> Vec<Array2<bool>> {
        (0..n).map(|_| map.valid_mask()).collect()
    }

    fn mean_diff(a: [f32; 3], b: [f32; 3]) -> f32 {
        ((a[0] - b[0]).abs() + (a[1] - b[1]).abs() + (a[2] - b[2]).abs()) / 3.0
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(16))]
        #[test]
        fn laplacian_of_a_constant_is_zero_and_a_constant_correction_is_exact(
            size in 8usize..28, value in -2.0f64..2.0, two_charts in any::<bool>()
        ) {
            let mesh = if two_charts { two_chart_mesh() } else { quad_mesh() };
            let map = TexelMap::new(&mesh, size, size).expect("map");
            let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
            let n = sp.graph().num_nodes();
            let x = vec![value; n];
            let mut y = vec![0.0; n];
            sp.graph().apply_system(0.0, &x, &mut y);
            prop_assert!(y.iter().all(|v| v.abs() < 1e-12));
            // (L + εI) C = ε k  ⇒  C = k.
            let mut b = vec![sp.epsilon() * value; n];
            sp.solve_in_place(&mut b).expect("solve");
            prop_assert!(b.iter().all(|v| (v - value).abs() < 1e-9));
        }
    }

    #[test]
    fn a_constant_offset_between_two_halves_is_concealed() {
        let mesh = quad_mesh();
        let (h, w) = (64, 64);
        let map = TexelMap::new(&mesh, w, h).expect("map");
        let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
        let tex = surface_texture(&mesh, &map, 0.0);
        let layers = vec![tex.clone(), surface_texture(&mesh, &map, 0.2)];
        let valid = all_valid(&map, 2);
        let labels: Vec<u16> = (0..h * w).map(|t| u16::from(t % w >= w / 2)).collect();
        let fill = Array3::zeros((h, w, 3));
        let (out, rep) = sp
            .conceal(&layers, &valid, &labels, &fill)
            .expect("conceal");
        assert!(rep.seam_links > 0 && rep.hole_links == 0 && rep.hole_texels == 0);
        assert!(
            (rep.seam_jump_before - 0.2).abs() < 0.02,
            "before {}",
            rep.seam_jump_before
        );
        assert!(
            rep.seam_jump_after * 10.0 <= rep.seam_jump_before,
            "{rep:?}"
        );
        // Gradients inside each half are kept: the correction is smooth.
        let g = sp.graph();
        let mut worst = 0.0f32;
        for &[a, b] in &g.links {
            let (ta, tb) = (
                g.texel_of[a as usize] as usize,
                g.texel_of[b as usize] as usize,
            );
            if labels[ta] != labels[tb] {
                continue;
            }
            let (oa, ob) = (px(&out, ta, w), px(&out, tb, w));
            let (sa, sb) = (px(&tex, ta, w), px(&tex, tb, w));
            for k in 0..3 {
                worst = worst.max(((oa[k] - ob[k]) - (sa[k] - sb[k])).abs());
            }
        }
        assert!(worst < 0.2 / 20.0, "largest change of a gradient {worst}");
        // Outside the chart the fill is copied.
        let outside = (0..h * w)
            .find(|&t| map.tri[t] == NO_TRIANGLE)
            .expect("a border");
        assert!(px(&out, outside, w).iter().all(|v| v.abs() < 1e-12));
    }

    #[test]
    fn uv_seam_links_join_the_charts() {
        let mesh = two_chart_mesh();
        let (h, w) = (96, 96);
        let map = TexelMap::new(&mesh, w, h).expect("map");
        let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
        let g = sp.graph();
        assert!(g.num_seam_links() > 40, "{} seam links", g.num_seam_links());
        // Linked texels sample (nearly) the same surface point: within two texels' spacing.
        let pts = surface_points(&mesh, &map);
        let spacing = 1.0 / (0.44 * w as f64);
        for &[a, b] in &g.links[g.num_grid_links..] {
            let pa = pts[g.texel_of[a as usize] as usize].expect("in chart");
            let pb = pts[g.texel_of[b as usize] as usize].expect("in chart");
            assert_ne!(g.chart_of[a as usize], g.chart_of[b as usize]);
            assert!((pa - pb).norm() < 2.0 * spacing, "{}", (pa - pb).norm());
        }
        // One label everywhere: nothing is changed, so no jump appears across the UV seam.
        let tex = surface_texture(&mesh, &map, 0.0);
        let layers = vec![tex.clone(), surface_texture(&mesh, &map, 0.2)];
        let valid = all_valid(&map, 2);
        let fill = Array3::zeros((h, w, 3));
        let (out, rep) = sp
            .conceal(&layers, &valid, &vec![0; h * w], &fill)
            .expect("conceal");
        assert_eq!(rep.seam_links, 0);
        assert!(
            out.iter()
                .zip(tex.iter())
                .all(|(a, b)| (a - b).abs() < 1e-5)
        );
        // One camera per chart: the only label seam is the UV seam, and it is concealed.
        let labels: Vec<u16> = map
            .tri
            .iter()
            .map(|&t| if t == 1 { 1 } else { 0 })
            .collect();
        let (_, rep) = sp
            .conceal(&layers, &valid, &labels, &fill)
            .expect("conceal");
        assert_eq!(rep.seam_links, g.num_seam_links());
        assert!(rep.seam_jump_before > 0.18, "{rep:?}");
        assert!(
            rep.seam_jump_after * 10.0 <= rep.seam_jump_before,
            "{rep:?}"
        );
    }

    /// Conjugate gradients on the same system, for comparison.
    fn cg(g: &TexelGraph, eps: f64, b: &[f64]) -> Vec<f64> {
        let n = b.len();
        let mut x = vec![0.0; n];
        let mut r = b.to_vec();
        let mut p = r.clone();
        let mut ap = vec![0.0; n];
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let mut rr = dot(&r, &r);
        let stop = 1e-24 * rr;
        for _ in 0..20 * n {
            if rr <= stop {
                break;
            }
            g.apply_system(eps, &p, &mut ap);
            let alpha = rr / dot(&p, &ap);
            for i in 0..n {
                x[i] += alpha * p[i];
                r[i] -= alpha * ap[i];
            }
            let rr_new = dot(&r, &r);
            for i in 0..n {
                p[i] = r[i] + rr_new / rr * p[i];
            }
            rr = rr_new;
        }
        x
    }

    #[test]
    fn the_factorised_solve_agrees_with_conjugate_gradients() {
        let mesh = two_chart_mesh();
        let map = TexelMap::new(&mesh, 40, 40).expect("map");
        let cfg = PoissonConfig {
            epsilon: 1e-2,
            ..PoissonConfig::default()
        };
        let sp = SeamPoisson::new(&mesh, &map, &cfg).expect("factorise");
        let n = sp.graph().num_nodes();
        let b: Vec<f64> = (0..n)
            .map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0)
            .collect();
        let x_cg = cg(sp.graph(), cfg.epsilon, &b);
        let mut x = b.clone();
        sp.solve_in_place(&mut x).expect("solve");
        let scale = x_cg.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = x
            .iter()
            .zip(&x_cg)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            err < 1e-8 * scale.max(1.0),
            "max difference {err}, scale {scale}"
        );
        // And the residual of the factorised solve is tiny.
        let mut ax = vec![0.0; n];
        sp.graph().apply_system(cfg.epsilon, &x, &mut ax);
        let res = ax
            .iter()
            .zip(&b)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(res < 1e-9, "residual {res}");
    }

    #[test]
    fn holes_take_the_fill_without_a_visible_jump() {
        let mesh = quad_mesh();
        let (h, w) = (64, 64);
        let map = TexelMap::new(&mesh, w, h).expect("map");
        let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
        let tex = surface_texture(&mesh, &map, 0.0);
        let layers = vec![tex.clone()];
        let valid = all_valid(&map, 1);
        let hole = |t: usize| {
            let (r, c) = ((t / w) as f32, (t % w) as f32);
            (r - 30.0).powi(2) + (c - 34.0).powi(2) < 100.0
        };
        let labels: Vec<u16> = (0..h * w)
            .map(|t| if hole(t) { NO_CAMERA } else { 0 })
            .collect();
        // A smooth fill from the mosaic: continuous already, nothing to conceal.
        let seen = seen_mask(&valid, &labels).expect("mask");
        let fill = smooth_fill(&tex, &seen).expect("fill");
        let (out, rep) = sp
            .conceal(&layers, &valid, &labels, &fill)
            .expect("conceal");
        assert!(rep.hole_texels > 250 && rep.hole_links > 40, "{rep:?}");
        assert!(rep.hole_jump_after < 0.02, "{rep:?}");
        for t in (0..h * w).filter(|&t| hole(t)) {
            assert!(mean_diff(px(&out, t, w), px(&fill, t, w)) < 1e-4);
        }
        // A still texture brighter by 0.15: its jump at the hole border is concealed.
        let still = surface_texture(&mesh, &map, 0.15);
        let (out, rep) = sp
            .conceal(&layers, &valid, &labels, &still)
            .expect("conceal");
        assert!((rep.hole_jump_before - 0.15).abs() < 0.02, "{rep:?}");
        assert!(rep.hole_jump_after * 5.0 <= rep.hole_jump_before, "{rep:?}");
        // Deep in the hole the still texture's detail (its gradients) is kept.
        let (a, b) = (30 * w + 34, 30 * w + 35);
        let d_out = px(&out, a, w)[0] - px(&out, b, w)[0];
        let d_still = px(&still, a, w)[0] - px(&still, b, w)[0];
        assert!((d_out - d_still).abs() < 2e-3);
    }

    #[test]
    fn serial_and_parallel_agree() {
        let mesh = two_chart_mesh();
        let (h, w) = (48, 48);
        let map = TexelMap::new(&mesh, w, h).expect("map");
        let layers = vec![
            surface_texture(&mesh, &map, 0.0),
            surface_texture(&mesh, &map, -0.1),
        ];
        let valid = all_valid(&map, 2);
        let labels: Vec<u16> = (0..h * w)
            .map(|t| match (t / w + t % w) % 17 {
                0..8 => 0,
                8..15 => 1,
                _ => NO_CAMERA,
            })
            .collect();
        let fill = Array3::from_elem((h, w, 3), 0.5f32);
        for coarsening in [1, 2] {
            let cfg = PoissonConfig {
                coarsening,
                ..PoissonConfig::default()
            };
            let sp = SeamPoisson::new(&mesh, &map, &cfg).expect("factorise");
            let mut a = Array3::zeros((h, w, 3));
            let mut b = Array3::zeros((h, w, 3));
            let ra = sp
                .conceal_impl(&layers, &valid, &labels, &fill, &mut a, true)
                .expect("parallel");
            let rb = sp
                .conceal_impl(&layers, &valid, &labels, &fill, &mut b, false)
                .expect("serial");
            assert_eq!(ra, rb);
            assert!(ra.seam_links > 0 && ra.hole_links > 0);
            assert!(
                a.iter()
                    .zip(b.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            );
        }
    }

    #[test]
    fn a_coarse_correction_is_close_to_the_exact_one() {
        let mesh = two_chart_mesh();
        let (h, w) = (128, 128);
        let map = TexelMap::new(&mesh, w, h).expect("map");
        let layers = vec![
            surface_texture(&mesh, &map, 0.0),
            surface_texture(&mesh, &map, 0.2),
        ];
        let valid = all_valid(&map, 2);
        // A label seam across chart 0 (a vertical line) and the UV seam between the charts.
        let labels: Vec<u16> = (0..h * w)
            .map(|t| u16::from(t % w >= 40 && map.tri[t] == 0))
            .collect();
        let fill = Array3::zeros((h, w, 3));
        let exact = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("exact");
        let (te, re) = exact
            .conceal(&layers, &valid, &labels, &fill)
            .expect("conceal");
        for f in [2usize, 4] {
            let cfg = PoissonConfig {
                coarsening: f,
                ..PoissonConfig::default()
            };
            let sp = SeamPoisson::new(&mesh, &map, &cfg).expect("coarse");
            assert_eq!(sp.coarsening(), f);
            assert!(sp.solve_graph().num_nodes() * f * f < exact.graph().num_nodes() * 3 / 2);
            let (tc, rc) = sp
                .conceal(&layers, &valid, &labels, &fill)
                .expect("conceal");
            let inside = map.valid_mask();
            let (mut worst, mut sum, mut cnt) = (0.0f32, 0.0f64, 0usize);
            for ((r, c, k), &v) in tc.indexed_iter() {
                if inside[[r, c]] {
                    let d = (v - te[[r, c, k]]).abs();
                    worst = worst.max(d);
                    sum += f64::from(d);
                    cnt += 1;
                }
            }
            let mean = sum / cnt as f64;
            eprintln!("coarsening {f}: mean |Δ| {mean:.2e}, max {worst:.2e}, {rc:?} vs {re:?}");
            assert!(mean < 0.2 * 0.005, "mean deviation {mean}");
            assert!(worst < 0.2 * 0.05, "largest deviation {worst}");
            assert!(rc.seam_jump_after * 5.0 <= rc.seam_jump_before, "{rc:?}");
        }
        // A coarsening that does not divide the size is refused.
        let cfg = PoissonConfig {
            coarsening: 3,
            ..PoissonConfig::default()
        };
        assert!(matches!(
            SeamPoisson::new(&mesh, &map, &cfg),
            Err(TexError::InvalidParameter {
                name: "coarsening",
                ..
            })
        ));
    }

    #[test]
    fn bad_inputs_give_typed_errors() {
        let mesh = quad_mesh();
        let (h, w) = (16, 16);
        let map = TexelMap::new(&mesh, w, h).expect("map");
        assert!(matches!(
            SeamPoisson::new(
                &mesh,
                &map,
                &PoissonConfig {
                    epsilon: 0.0,
                    ..PoissonConfig::default()
                }
            ),
            Err(TexError::InvalidParameter {
                name: "epsilon",
                ..
            })
        ));
        let empty = TexelMap {
            width: 0,
            height: 0,
            tri: vec![],
            bary: vec![],
        };
        assert!(matches!(
            SeamPoisson::new(&mesh, &empty, &PoissonConfig::default()),
            Err(TexError::InvalidParameter { .. })
        ));
        let mut foreign = map.clone();
        foreign.tri[w * 8 + 8] = 7;
        assert!(matches!(
            SeamPoisson::new(&mesh, &foreign, &PoissonConfig::default()),
            Err(TexError::TexelMapMismatch {
                triangle: 7,
                triangles: 2
            })
        ));
        let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
        let layer = surface_texture(&mesh, &map, 0.0);
        let valid = all_valid(&map, 1);
        let labels = vec![0u16; h * w];
        let fill = Array3::zeros((h, w, 3));
        let mut out = Array3::zeros((h, w, 3));
        let mut run = |layers: &[Image], valid: &[Array2<bool>], labels: &[u16], fill: &Image| {
            sp.conceal_into(layers, valid, labels, fill, &mut out)
        };
        assert!(matches!(
            run(std::slice::from_ref(&layer), &[], &labels, &fill),
            Err(TexError::LayerCount {
                layers: 1,
                masks: 0
            })
        ));
        let small = Array3::zeros((8, 8, 3));
        assert!(matches!(
            run(&[small], &[Array2::from_elem((8, 8), true)], &labels, &fill),
            Err(TexError::LayerShape { .. })
        ));
        assert!(matches!(
            run(std::slice::from_ref(&layer), &valid, &labels[1..], &fill),
            Err(TexError::LabelsLength { .. })
        ));
        let mut bad = labels.clone();
        bad[5] = 3;
        assert!(matches!(
            run(std::slice::from_ref(&layer), &valid, &bad, &fill),
            Err(TexError::LabelOutOfRange {
                texel: 5,
                label: 3,
                cameras: 1
            })
        ));
        assert!(matches!(
            run(
                std::slice::from_ref(&layer),
                &valid,
                &labels,
                &Array3::zeros((h, w, 1))
            ),
            Err(TexError::LayerShape { .. })
        ));
        assert!(matches!(
            run(&[], &[], &labels, &fill),
            Err(TexError::InvalidParameter { .. })
        ));
        let mut x = vec![0.0; 3];
        assert!(sp.solve_in_place(&mut x).is_err());
    }
}
