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
//!   (its label is [`NO_LABEL`], or its camera does not see it) both samples come from the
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
//! from `faer`) and every frame costs one forward and one backward triangular solve with the
//! three channels as three columns (one pass over the factor instead of three), in single
//! precision with the factor rounded to `f32` (the solves are bound by reading the factor; the
//! tests bound the difference to the double-precision solve by 10⁻⁵ of the solution). The unknown actually solved for is the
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
//! its jump at the seam. What the coarse grid cannot represent (label regions narrower than
//! `f` texels, a seam that zig-zags inside one coarse texel) is then removed by `2f` Jacobi
//! sweeps of the fine system on the band of texels within `2f` links of a label change (the
//! second half of a two-grid step, in `relax.rs`). The result is `T = F + C↑`. This costs
//! about `f²` times less per frame in the solve; its deviation from the exact solve is
//! measured in the tests: on a 128² two-chart texture with a 0.2 offset between cameras, mean
//! 1.0·10⁻⁴ / largest 1.6·10⁻³ for `f = 2` and 1.5·10⁻⁴ / 3.1·10⁻³ for `f = 4` (under 0.1 %
//! / 1.6 % of the jump), seam jump left 0.0041 against 0.0040 for the exact solve (without the
//! sweeps: 0.0048 and 0.0061).
//!
//! The default, [`PoissonConfig::coarsening`] = 0, picks `f` by the texture size
//! ([`PoissonConfig::coarsening_for`]): 4 from 1024² on, 2 from 512², exact below. The coarse
//! system of the bench cylinder then has 49 k unknowns at 1024² and at 512², instead of 0.78 M
//! and 0.19 M, so both the factorisation and every frame's solve are cheap; what is left per
//! frame is linear in the texels and done in parallel: the effective labels, one pass that
//! finds the label changes (the relaxation's seeds and the report's links), and one pass that
//! writes `F + C↑` texel by texel (the up-sampled correction is never stored whole; only the
//! relaxed band keeps its own compact arrays). The report then visits only the links between
//! labels.
//!
//! # Seam jump
//! The [`PoissonReport`] measures the mean colour difference `⅓ Σ_k |X_p,k − X_q,k|` over the
//! (fine) links whose two texels are seen by different cameras, on the input mosaic and on the
//! result, and the same over links between a seen texel and a hole.

mod coarse;
mod factor;
mod needed;
mod relax;
#[cfg(test)]
mod tests;

use std::borrow::Cow;
use std::sync::Mutex;

use facecore::{Image, Par, TexelMap, TriMesh};
use faer::dyn_stack::MemBuffer;
use ndarray::{Array2, Array3};

use crate::colour::check_layers;
use crate::error::{Result, TexError};
use crate::mosaic::NO_LABEL;
use crate::texel_graph::{NOT_IN_GRAPH, TexelGraph};
use coarse::Coarse;
use factor::Factor;
pub use needed::camera_bit;

/// Internal label of a coarse texel without fine texels of its chart: it drives nothing.
const PASSIVE: u16 = u16::MAX - 1;

/// Nodes per chunk of the per-frame node passes (fixed, so what they collect comes out in node
/// order whatever the threads).
const NODE_CHUNK: usize = 1 << 14;

/// Options of [`SeamPoisson`].
#[derive(Debug, Clone, PartialEq)]
pub struct PoissonConfig {
    /// Weight `ε` of the data anchor relative to the unit weight of a link, at the texture's
    /// resolution (default `1e-3`: a seam's correction spreads over about 30 texels on either
    /// side).
    pub epsilon: f64,
    /// Solve for the correction on a grid this many times coarser (1 = exact, at the texture's
    /// resolution; see the module docs); the texture size must be a multiple of it. 0 (the
    /// default) chooses by the texture size: see [`PoissonConfig::coarsening_for`].
    pub coarsening: usize,
    /// Whether a solve may use rayon's threads (default [`Par::Rayon`]; the result is the same
    /// either way). [`SeamPoisson::with_par`] changes it after the factorisation.
    pub par: Par,
}

impl Default for PoissonConfig {
    fn default() -> Self {
        PoissonConfig {
            epsilon: 1e-3,
            coarsening: 0,
            par: Par::Rayon,
        }
    }
}

impl PoissonConfig {
    /// The coarsening used for a `width × height` texture: [`PoissonConfig::coarsening`] when
    /// it is not 0, otherwise 4 when both sides are at least 1024 and multiples of 4, 2 when
    /// both are at least 512 and even, else 1 (exact).
    #[must_use]
    pub fn coarsening_for(&self, width: usize, height: usize) -> usize {
        if self.coarsening != 0 {
            return self.coarsening;
        }
        let side = width.min(height);
        if side >= 1024 && width % 4 == 0 && height % 4 == 0 {
            4
        } else if side >= 512 && width % 2 == 0 && height % 2 == 0 {
            2
        } else {
            1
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

/// A row-major array as a flat slice (borrowed in standard layout, copied otherwise).
pub(crate) fn flat<T, S, D>(a: &ndarray::ArrayBase<S, D>) -> Cow<'_, [T]>
where
    T: Copy,
    S: ndarray::Data<Elem = T>,
    D: ndarray::Dimension,
{
    match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(a.iter().copied().collect()),
    }
}

/// The per-frame inputs as flat slices.
struct Sources<'a> {
    layers: Vec<Cow<'a, [f32]>>,
    valid: Vec<Cow<'a, [bool]>>,
    fill: Cow<'a, [f32]>,
}

impl Sources<'_> {
    #[inline]
    fn sees(&self, cam: u16, t: usize) -> bool {
        self.valid[cam as usize][t]
    }

    #[inline]
    fn layer(&self, cam: u16, t: usize) -> [f32; 3] {
        let d = &self.layers[cam as usize][3 * t..3 * t + 3];
        [d[0], d[1], d[2]]
    }

    #[inline]
    fn fill(&self, t: usize) -> [f32; 3] {
        let d = &self.fill[3 * t..3 * t + 3];
        [d[0], d[1], d[2]]
    }
}

/// Per-frame buffers, reused between calls.
struct Scratch {
    /// The effective label of every node.
    label: Vec<u16>,
    coarse_label: Vec<u16>,
    /// The three channels' right-hand sides, then solutions, column-major (single precision:
    /// see `Factor::solve32`).
    rhs: Vec<f32>,
    /// The coarse labels and solution laid out for the up-sampling.
    lookup: coarse::Lookup,
    mem: MemBuffer,
    /// Nodes with a neighbour of another effective label, ascending.
    seeds: Vec<u32>,
    /// Links `[a, b]`, `a < b`, whose two effective labels differ (those the report measures).
    changes: Vec<[u32; 2]>,
    band: relax::Band,
}

/// The anchor `F` of node `i` (texel `t`) of effective label `l`: its camera's sample, or the
/// fill for a hole.
#[inline]
fn anchor_of(src: &Sources<'_>, l: u16, t: usize) -> [f32; 3] {
    if l == NO_LABEL {
        src.fill(t)
    } else {
        src.layer(l, t)
    }
}

/// The factorised seam system of one mesh and texture resolution (see the module docs).
pub struct SeamPoisson {
    graph: TexelGraph,
    epsilon: f64,
    coarse: Option<Coarse>,
    factor: Factor,
    scratch: Mutex<Option<Scratch>>,
    par: Par,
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

/// Runs `f(i)` for every index, writing the three results into the three thirds of `out` (three
/// columns, column-major); in parallel when asked (and the `rayon` feature is on).
fn for_each_node3(parallel: bool, out: &mut [f32], f: impl Fn(usize) -> [f64; 3] + Sync) {
    let n = out.len() / 3;
    let (r0, rest) = out.split_at_mut(n);
    let (r1, r2) = rest.split_at_mut(n);
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::prelude::*;
        r0.par_iter_mut()
            .zip(r1.par_iter_mut())
            .zip(r2.par_iter_mut())
            .enumerate()
            .for_each(|(i, ((x0, x1), x2))| {
                let v = f(i).map(|v| v as f32);
                (*x0, *x1, *x2) = (v[0], v[1], v[2]);
            });
        return;
    }
    let _ = parallel;
    for i in 0..r0.len() {
        let v = f(i).map(|v| v as f32);
        (r0[i], r1[i], r2[i]) = (v[0], v[1], v[2]);
    }
}

/// `out[i] = f(i)` for every index; in parallel when asked.
fn map_nodes<T: Send>(parallel: bool, out: &mut [T], f: impl Fn(usize) -> T + Sync) {
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::prelude::*;
        out.par_iter_mut().enumerate().for_each(|(i, o)| *o = f(i));
        return;
    }
    let _ = parallel;
    for (i, o) in out.iter_mut().enumerate() {
        *o = f(i);
    }
}

/// Runs `f(r, row)` for every `len`-long row of `data`; in parallel when asked.
fn for_each_row(
    parallel: bool,
    data: &mut [f32],
    len: usize,
    f: impl Fn(usize, &mut [f32]) + Sync,
) {
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::prelude::*;
        data.par_chunks_mut(len)
            .enumerate()
            .for_each(|(r, row)| f(r, row));
        return;
    }
    let _ = parallel;
    for (r, row) in data.chunks_mut(len).enumerate() {
        f(r, row);
    }
}

/// Sums of the report over links: seam (before, after, count), hole (before, after, count).
#[derive(Clone, Copy, Default)]
struct JumpSums {
    seam: (f64, f64, usize),
    hole: (f64, f64, usize),
}

/// `(a(), b())`, side by side when asked (and the `rayon` feature is on).
fn join<RA: Send, RB: Send>(
    parallel: bool,
    a: impl FnOnce() -> RA + Send,
    b: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    #[cfg(feature = "rayon")]
    if parallel {
        return rayon::join(a, b);
    }
    let _ = parallel;
    (a(), b())
}

/// The nodes with a neighbour of another effective label (`seeds`, ascending) and the links
/// `[a, b]`, `a < b`, between two labels (`changes`, by `a` then `b`); returns the number of
/// hole nodes. Chunks of [`NODE_CHUNK`] nodes in parallel when asked, joined in order.
fn label_changes(
    g: &TexelGraph,
    label: &[u16],
    parallel: bool,
    seeds: &mut Vec<u32>,
    changes: &mut Vec<[u32; 2]>,
) -> usize {
    let n = g.num_nodes();
    let chunk = |c: usize| {
        let (mut sd, mut ch, mut holes) = (Vec::new(), Vec::new(), 0usize);
        for i in c * NODE_CHUNK..((c + 1) * NODE_CHUNK).min(n) {
            let li = label[i];
            holes += usize::from(li == NO_LABEL);
            let mut seed = false;
            for &j in g.neighbours(i) {
                if label[j as usize] != li {
                    seed = true;
                    if j as usize > i {
                        ch.push([i as u32, j]);
                    }
                }
            }
            if seed {
                sd.push(i as u32);
            }
        }
        (sd, ch, holes)
    };
    let chunks = n.div_ceil(NODE_CHUNK);
    let parts: Vec<(Vec<u32>, Vec<[u32; 2]>, usize)> = {
        #[cfg(feature = "rayon")]
        if parallel {
            use rayon::prelude::*;
            (0..chunks).into_par_iter().map(chunk).collect()
        } else {
            (0..chunks).map(chunk).collect()
        }
        #[cfg(not(feature = "rayon"))]
        {
            let _ = parallel;
            (0..chunks).map(chunk).collect()
        }
    };
    seeds.clear();
    changes.clear();
    let mut holes = 0;
    for (sd, ch, h) in parts {
        seeds.extend_from_slice(&sd);
        changes.extend_from_slice(&ch);
        holes += h;
    }
    holes
}

impl SeamPoisson {
    /// Builds the texel graph of `map` (a texel map of `mesh`) and factorises the system (at
    /// the coarse resolution when [`PoissonConfig::coarsening_for`] the map's size is > 1).
    ///
    /// # Errors
    /// [`TexError::InvalidParameter`] for an `epsilon` that is not positive and finite, a
    /// coarsening that does not divide the texture size, or an empty map;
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
        let f = cfg.coarsening_for(map.width, map.height);
        let graph = TexelGraph::new(mesh, map)?;
        if f == 1 {
            return Ok(Self::from_graph(graph, cfg.epsilon)?.with_par(cfg.par));
        }
        let coarse = Coarse::new(mesh, &graph, f)?;
        let f2 = (f * f) as f64;
        let factor = Factor::new(&coarse.graph, cfg.epsilon * f2)?;
        Ok(SeamPoisson {
            graph,
            epsilon: cfg.epsilon,
            coarse: Some(coarse),
            factor,
            scratch: Mutex::new(None),
            par: cfg.par,
        })
    }

    /// This system solving with `par` ([`PoissonConfig::par`]).
    #[must_use]
    pub fn with_par(self, par: Par) -> Self {
        SeamPoisson { par, ..self }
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
            par: Par::Rayon,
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

    /// The coarsening factor in use (1 = exact).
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
        let mut mem = self.factor.scratch(1)?;
        self.factor.solve(x, &mut mem);
        Ok(())
    }

    /// Conceals the seams of the mosaic of `layers` under `labels` into `out` (resized to
    /// `H × W × 3` if needed); see the module docs.
    ///
    /// `layers[c]` is camera `c` in texture space, `valid[c]` the texels it sees, `labels` the
    /// camera of every texel (row-major, [`NO_LABEL`] for none), `fill` the texture for
    /// texels no camera sees (the still texture or [`crate::fill::smooth_fill`]). Only texels
    /// a camera sees are read from its layer.
    ///
    /// # Errors
    /// [`TexError::LayerCount`], [`TexError::Shape`], [`TexError::Shape`],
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
        let parallel = self.par.is_rayon() && cfg!(feature = "rayon");
        let (h, w) = self.check_inputs(layers, valid, labels, fill)?;
        let src = Sources {
            layers: layers.iter().map(|l| flat(l)).collect(),
            valid: valid.iter().map(|m| flat(m)).collect(),
            fill: flat(fill),
        };
        let g = &self.graph;
        let n = g.num_nodes();
        let nu = self.factor.n;
        let nc = self.coarse.as_ref().map_or(0, |c| c.graph.num_nodes());
        let mut guard = self.scratch.lock().unwrap_or_else(|e| e.into_inner());
        if guard.as_ref().is_none_or(|s| s.label.len() != n) {
            *guard = Some(Scratch {
                label: vec![NO_LABEL; n],
                coarse_label: vec![PASSIVE; nc],
                rhs: vec![0.0; 3 * nu],
                lookup: coarse::Lookup::default(),
                mem: self.factor.scratch(3)?,
                seeds: Vec::new(),
                changes: Vec::new(),
                band: relax::Band::default(),
            });
        }
        let Some(s) = guard.as_mut() else {
            unreachable!("scratch was just created")
        };
        // Effective labels of the texels.
        map_nodes(parallel, &mut s.label, |i| {
            let t = g.texel_of[i] as usize;
            let l = labels[t];
            if l != NO_LABEL && src.sees(l, t) {
                l
            } else {
                NO_LABEL
            }
        });
        // The label changes and then the band's set-up (which needs only the changes) run
        // beside the right-hand side and then the coarse solve (which needs only the right
        // side): the two serial parts, the band's growth and the triangular solves, thus sit
        // on different threads; both halves are deterministic on their own.
        let coarse = self.coarse.as_ref();
        let label = &s.label;
        let (seeds, changes, band) = (&mut s.seeds, &mut s.changes, &mut s.band);
        let (rhs, coarse_label, mem) = (&mut s.rhs, &mut s.coarse_label, &mut s.mem);
        let (holes, ()) = join(
            parallel,
            || {
                let holes = label_changes(g, label, parallel, seeds, changes);
                if let Some(co) = coarse {
                    band.prepare(g, self.epsilon, co.f, seeds);
                    band.prepare_rhs(parallel, |i| self.node_rhs(i, label, &src));
                }
                holes
            },
            || {
                match coarse {
                    None => self.exact_rhs(label, &src, rhs, parallel),
                    Some(co) => co.rhs(g, label, coarse_label, &src, rhs, parallel),
                }
                self.factor.solve32(rhs, mem);
            },
        );
        if let Some(co) = coarse {
            s.lookup.update(co, &s.coarse_label, &s.rhs);
            // Relax the fine system near the label changes, starting from (and bounded by)
            // the correction up-sampled within labels.
            let lk = &s.lookup;
            let upsampled = |j: usize| {
                let t = g.texel_of[j] as usize;
                co.correction(t / w, t % w, g.chart_of[j], label[j], lk)
            };
            s.band.relax(co.f, parallel, upsampled);
        }
        // Result: T = F + C (C up-sampled and relaxed when coarse), the fill outside the
        // charts; the up-sampling is done here, texel by texel, rather than into a buffer.
        if out.dim() != (h, w, 3) || !out.is_standard_layout() {
            *out = Array3::zeros((h, w, 3));
        }
        let Some(dst) = out.as_slice_mut() else {
            unreachable!("a standard-layout image")
        };
        let (label, lk, x, band) = (&s.label, &s.lookup, &s.rhs, &s.band);
        for_each_row(parallel, dst, 3 * w, |r, row| {
            let t0 = r * w;
            let nodes = &g.node_of[t0..t0 + w];
            let fills = &src.fill[3 * t0..3 * (t0 + w)];
            let texels = row.chunks_exact_mut(3).zip(fills.chunks_exact(3));
            for (c, ((o, fl), &node)) in texels.zip(nodes).enumerate() {
                if node == NOT_IN_GRAPH {
                    o.copy_from_slice(fl);
                    continue;
                }
                let i = node as usize;
                let l = label[i];
                let corr = match &self.coarse {
                    None => [x[i], x[nu + i], x[2 * nu + i]],
                    Some(co) => band
                        .value(i)
                        .unwrap_or_else(|| co.correction(r, c, g.chart_of[i], l, lk)),
                };
                let a = anchor_of(&src, l, t0 + c);
                for k in 0..3 {
                    o[k] = a[k] + corr[k];
                }
            }
        });
        let rr = self.report(&s.label, &src, &s.changes, dst, holes);
        Ok(rr)
    }
    /// Checks the inputs of [`SeamPoisson::conceal_into`]; returns `(h, w)`.
    fn check_inputs(
        &self,
        layers: &[Image],
        valid: &[Array2<bool>],
        labels: &[u16],
        fill: &Image,
    ) -> Result<(usize, usize)> {
        let (h, w) = check_layers(layers, valid)?;
        let (gh, gw) = (self.graph.height, self.graph.width);
        if (h, w) != (gh, gw) {
            return Err(TexError::layer_shape("layer 0", [gh, gw, 3], [h, w, 3]));
        }
        if fill.dim() != (h, w, 3) {
            let d = fill.dim();
            return Err(TexError::layer_shape("fill", [h, w, 3], [d.0, d.1, d.2]));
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
            .find(|&(_, &l)| l != NO_LABEL && l as usize >= cams)
        {
            return Err(TexError::LabelOutOfRange {
                texel,
                label,
                cameras: cams,
            });
        }
        Ok((h, w))
    }

    /// The right-hand side `Σ_{q~p} r_pq` of the exact system.
    fn exact_rhs(&self, label: &[u16], src: &Sources<'_>, rhs: &mut [f32], parallel: bool) {
        for_each_node3(parallel, rhs, |i| self.node_rhs(i, label, src));
    }

    /// Node `i`'s right-hand side `Σ_{q~i} r_iq` of the fine system.
    #[inline]
    fn node_rhs(&self, i: usize, label: &[u16], src: &Sources<'_>) -> [f64; 3] {
        let g = &self.graph;
        // Guidance of the link (a, b), a < b: S_a − S_b from one image.
        let guidance = |a: usize, b: usize| -> [f32; 3] {
            let (la, lb) = (label[a], label[b]);
            let (ta, tb) = (g.texel_of[a] as usize, g.texel_of[b] as usize);
            let (x, y) = if la == NO_LABEL || lb == NO_LABEL {
                (src.fill(ta), src.fill(tb))
            } else if src.sees(la, tb) {
                (src.layer(la, ta), src.layer(la, tb))
            } else if src.sees(lb, ta) {
                (src.layer(lb, ta), src.layer(lb, tb))
            } else {
                return [0.0; 3];
            };
            [x[0] - y[0], x[1] - y[1], x[2] - y[2]]
        };
        let mut acc = [0.0f64; 3];
        let mut fi = None;
        for &j in g.neighbours(i) {
            let j = j as usize;
            if label[i] == label[j] {
                // Same camera (or both holes): g equals the anchor difference.
                continue;
            }
            let fi = *fi.get_or_insert_with(|| anchor_of(src, label[i], g.texel_of[i] as usize));
            let fj = anchor_of(src, label[j], g.texel_of[j] as usize);
            let gab = guidance(i.min(j), i.max(j));
            let sign = if i < j { 1.0f32 } else { -1.0 };
            for k in 0..3 {
                acc[k] += f64::from(sign * gab[k] - (fi[k] - fj[k]));
            }
        }
        acc
    }

    /// Seam and hole jumps before (anchors) and after (`out`, row-major RGB) over the links
    /// whose effective labels differ (`changes`, in a fixed order, so the sums do not depend
    /// on the threads).
    fn report(
        &self,
        label: &[u16],
        src: &Sources<'_>,
        changes: &[[u32; 2]],
        out: &[f32],
        holes: usize,
    ) -> PoissonReport {
        let g = &self.graph;
        let mut s = JumpSums::default();
        for &[a, b] in changes {
            let (a, b) = (a as usize, b as usize);
            let (la, lb) = (label[a], label[b]);
            let (ta, tb) = (g.texel_of[a] as usize, g.texel_of[b] as usize);
            let (fa, fb) = (anchor_of(src, la, ta), anchor_of(src, lb, tb));
            let (oa, ob) = (&out[3 * ta..3 * ta + 3], &out[3 * tb..3 * tb + 3]);
            let mut before = 0.0f64;
            let mut after = 0.0f64;
            for k in 0..3 {
                before += f64::from((fa[k] - fb[k]).abs()) / 3.0;
                after += f64::from((oa[k] - ob[k]).abs()) / 3.0;
            }
            let acc = if la == NO_LABEL || lb == NO_LABEL {
                &mut s.hole
            } else {
                &mut s.seam
            };
            acc.0 += before;
            acc.1 += after;
            acc.2 += 1;
        }
        let mean = |(before, after, n): (f64, f64, usize)| {
            if n > 0 {
                (before / n as f64, after / n as f64)
            } else {
                (0.0, 0.0)
            }
        };
        let (seam_before, seam_after) = mean(s.seam);
        let (hole_before, hole_after) = mean(s.hole);
        PoissonReport {
            seam_jump_before: seam_before,
            seam_jump_after: seam_after,
            seam_links: s.seam.2,
            hole_jump_before: hole_before,
            hole_jump_after: hole_after,
            hole_links: s.hole.2,
            hole_texels: holes,
        }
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
        let rep = self.conceal_into(layers, valid, labels, fill, &mut out)?;
        Ok((out, rep))
    }
}
