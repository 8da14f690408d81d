//! The coarse level of [`PoissonConfig::coarsening`](super::PoissonConfig::coarsening): the
//! correction solved on the texel graph of a `W/f × H/f` texture and up-sampled within labels.

use facecore::{TexelMap, TriMesh};

use super::{NO_LABEL, PASSIVE, Sources, for_each_node3};
use crate::error::{Result, TexError};
use crate::texel_graph::{NOT_IN_GRAPH, TexelGraph};

/// Radius (in coarse texels) of the fallback search for a coarse texel of the same label.
const UPSAMPLE_SEARCH_RADIUS: isize = 2;

/// The coarse graph and how its nodes cover the fine ones.
pub(super) struct Coarse {
    /// Coarsening factor.
    pub(super) f: usize,
    /// The coarse texel graph (its system is the one factorised).
    pub(super) graph: TexelGraph,
    /// Fine nodes of every coarse node's block that lie in its chart (CSR).
    children_start: Vec<u32>,
    children: Vec<u32>,
    /// The fine node nearest the centre of every coarse node's block, or `NOT_IN_GRAPH`.
    pub(super) rep: Vec<u32>,
    /// For every fine column, the coarse column left of its centre, the fraction towards
    /// the next one (see [`Coarse::correction`]) and its part `c mod f` of the phase.
    col_split: Vec<(isize, f32, usize)>,
    /// The same for every fine row (phase part `(r mod f) · f`).
    row_split: Vec<(isize, f32, usize)>,
    /// The renormalised bilinear weights of [`Coarse::correction`] for every phase
    /// `(r mod f) · f + (c mod f)` of a fine texel and every mask of its four coarse texels
    /// that share its key (bit `b` for the `b`-th of the four): the weights (0 for a texel
    /// outside the mask) and the inverse of their sum. The fraction of a fine centre depends
    /// only on the phase, so this replaces per-texel weight arithmetic by a table look-up with
    /// the same `f32` values.
    weights: Vec<[([f32; 4], f32); 16]>,
}

/// The weights of [`Coarse::weights`] for the fractions `(fx, fy)`.
fn phase_weights(fx: f32, fy: f32) -> [([f32; 4], f32); 16] {
    let wts = [
        (1.0 - fx) * (1.0 - fy),
        fx * (1.0 - fy),
        (1.0 - fx) * fy,
        fx * fy,
    ];
    let mut table = [([0.0f32; 4], 0.0f32); 16];
    for (mask, entry) in table.iter_mut().enumerate().skip(1) {
        let mut wsum = 0.0f32;
        for (b, &wt) in wts.iter().enumerate() {
            if mask & (1 << b) != 0 {
                // A floor keeps a texel exactly on a coarse centre well defined.
                let wt = wt.max(1e-9);
                wsum += wt;
                entry.0[b] = wt;
            }
        }
        entry.1 = 1.0 / wsum;
    }
    table
}

/// The fine centre `i + ½` in the coordinates of a grid `f` times coarser,
/// `x = (i + ½)/f − ½ = (2i + 1 − f) / 2f`, split into its integer part and fraction without a
/// (libm) floor.
fn split(i: usize, f: usize) -> (isize, f32) {
    let two_f = 2 * f as isize;
    let num = 2 * i as isize + 1 - f as isize;
    let i0 = num.div_euclid(two_f);
    (i0, (num - i0 * two_f) as f32 / two_f as f32)
}

impl Coarse {
    pub(super) fn new(mesh: &TriMesh, fine: &TexelGraph, f: usize) -> Result<Coarse> {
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
        let weights = (0..f * f)
            .map(|p| phase_weights(split(p % f, f).1, split(p / f, f).1))
            .collect();
        Ok(Coarse {
            f,
            graph,
            children_start,
            children,
            rep,
            col_split: (0..w)
                .map(|c| {
                    let (c0, fx) = split(c, f);
                    (c0, fx, c % f)
                })
                .collect(),
            row_split: (0..h)
                .map(|r| {
                    let (r0, fy) = split(r, f);
                    (r0, fy, (r % f) * f)
                })
                .collect(),
            weights,
        })
    }

    pub(super) fn children(&self, i: usize) -> &[u32] {
        &self.children[self.children_start[i] as usize..self.children_start[i + 1] as usize]
    }

    /// The right-hand side of the coarse system from the fine effective labels: every coarse
    /// texel takes the label of its central fine texel (`coarse_label`, written here), and
    /// only links whose two coarse labels differ carry a residual.
    pub(super) fn rhs(
        &self,
        fine: &TexelGraph,
        label: &[u16],
        coarse_label: &mut [u16],
        src: &Sources<'_>,
        rhs: &mut [f32],
        parallel: bool,
    ) {
        for (cl, &r) in coarse_label.iter_mut().zip(&self.rep) {
            *cl = if r == NOT_IN_GRAPH {
                PASSIVE
            } else {
                label[r as usize]
            };
        }
        let clabel = &*coarse_label;
        // Mean over a coarse texel's fine texels of a camera's layer (or the fill).
        let value = |cam: u16, i: usize| -> Option<[f32; 3]> {
            let mut acc = [0.0f32; 3];
            let mut cnt = 0u32;
            for &p in self.children(i) {
                let t = fine.texel_of[p as usize] as usize;
                let v = if cam == NO_LABEL {
                    src.fill(t)
                } else if src.sees(cam, t) {
                    src.layer(cam, t)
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
            let gab = if la == NO_LABEL || lb == NO_LABEL {
                let (x, y) = (value(NO_LABEL, a)?, value(NO_LABEL, b)?);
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
        let cg = &self.graph;
        for_each_node3(parallel, rhs, |i| {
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

    /// The up-sampled correction at fine texel `(r, c)` of chart `chart` and effective label
    /// `l`: bilinear over the coarse texels of the same chart and label (weights
    /// renormalised), else the nearest such texel within [`UPSAMPLE_SEARCH_RADIUS`], else 0.
    /// `lk` holds this frame's coarse labels and correction ([`Lookup::update`]).
    #[inline]
    pub(super) fn correction(
        &self,
        r: usize,
        c: usize,
        chart: u32,
        l: u16,
        lk: &Lookup,
    ) -> [f32; 3] {
        let key = Lookup::key(chart, l);
        let pw = lk.pw as isize;
        // Padded texel index of coarse texel (cr, cc); the padding covers every offset below.
        let at = |cr: isize, cc: isize| ((cr + PAD) * pw + cc + PAD) as usize;
        let ((x0, fx, px), (y0, fy, py)) = (self.col_split[c], self.row_split[r]);
        let base = at(y0, x0);
        let offs = [base, base + 1, base + lk.pw, base + lk.pw + 1];
        let mut mask = 0usize;
        for (b, &off) in offs.iter().enumerate() {
            mask |= usize::from(lk.key[off] == key) << b;
        }
        if mask != 0 {
            // Bilinear over the texels of the mask (an absent one has weight 0 and adds an
            // exact zero, so the sums are those over the mask alone).
            let (wts, inv) = &self.weights[py + px][mask];
            let mut acc = [0.0f32; 3];
            for (&wt, &off) in wts.iter().zip(&offs) {
                let x = &lk.x[off];
                for k in 0..3 {
                    acc[k] += wt * x[k];
                }
            }
            return acc.map(|a| a * inv);
        }
        let (xf, yf) = (x0 as f32 + fx, y0 as f32 + fy);
        let (cr, cc) = (yf.round() as isize, xf.round() as isize);
        let mut best: Option<(f32, usize)> = None;
        for dy in -UPSAMPLE_SEARCH_RADIUS..=UPSAMPLE_SEARCH_RADIUS {
            for dx in -UPSAMPLE_SEARCH_RADIUS..=UPSAMPLE_SEARCH_RADIUS {
                let off = at(cr + dy, cc + dx);
                if lk.key[off] == key {
                    let d = ((cr + dy) as f32 - yf).powi(2) + ((cc + dx) as f32 - xf).powi(2);
                    if best.is_none_or(|(bd, _)| d < bd) {
                        best = Some((d, off));
                    }
                }
            }
        }
        best.map_or([0.0; 3], |(_, off)| lk.x[off])
    }
}

/// Padding (in coarse texels) of [`Lookup`]'s grid on every side: the bilinear stencil reaches
/// one texel before the first coarse centre, the fallback search [`UPSAMPLE_SEARCH_RADIUS`]
/// around the nearest one.
const PAD: isize = UPSAMPLE_SEARCH_RADIUS + 1;

/// Marks a padded coarse texel that is not a node in [`Lookup::key`].
const NO_KEY: u64 = u64::MAX;

/// This frame's coarse labels and correction on the padded coarse texel grid, so that the
/// up-sampling of every fine texel reads its four coarse neighbours without bounds checks or
/// node look-ups.
#[derive(Default)]
pub(super) struct Lookup {
    /// Padded width.
    pw: usize,
    /// `chart << 16 | label` of every padded coarse texel, [`NO_KEY`] outside the graph.
    key: Vec<u64>,
    /// The coarse correction of every padded coarse texel (0 outside the graph).
    x: Vec<[f32; 3]>,
}

impl Lookup {
    #[inline]
    fn key(chart: u32, label: u16) -> u64 {
        (u64::from(chart) << 16) | u64::from(label)
    }

    /// Fills the lookup from the coarse labels and the solution `x` (three columns of
    /// `graph.num_nodes()` values, column-major).
    pub(super) fn update(&mut self, co: &Coarse, coarse_label: &[u16], x: &[f32]) {
        let cg = &co.graph;
        let p = PAD as usize;
        let (pw, ph) = (cg.width + 2 * p, cg.height + 2 * p);
        if self.pw != pw || self.key.len() != pw * ph {
            self.pw = pw;
            self.key = vec![NO_KEY; pw * ph];
            self.x = vec![[0.0; 3]; pw * ph];
        }
        let n = cg.num_nodes();
        for i in 0..n {
            let t = cg.texel_of[i] as usize;
            let off = (t / cg.width + p) * pw + t % cg.width + p;
            self.key[off] = Self::key(cg.chart_of[i], coarse_label[i]);
            self.x[off] = [x[i], x[n + i], x[2 * n + i]];
        }
    }
}
