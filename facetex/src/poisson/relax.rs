//! Post-smoothing of an up-sampled coarse correction near label seams (the second half of a
//! two-grid step).
//!
//! The coarse correction cannot represent what is finer than its grid: a label region
//! narrower than `f` texels, a seam that zig-zags within one coarse texel. Those errors are
//! local, so a few Jacobi sweeps of the **fine** system
//!
//! ```text
//! C_p ← (b_p + Σ_{q~p} C_q) / (deg(p) + ε),     b_p = Σ_{q~p} r_pq,
//! ```
//!
//! restricted to the band of texels within [`BAND_PER_F`]`·f` links of a label change (the
//! texels outside keep the up-sampled value and act as the boundary), remove them. Jacobi
//! reads only the previous sweep, so the result does not depend on the order or the threads.
//!
//! The band is solved as a small system of its own: its nodes get local indices in the order
//! a breadth-first growth from the label changes finds them, its local graph is built during
//! that same growth (one read of the fine adjacency per band node), the links to nodes
//! outside it (whose values the sweeps never change) are folded into the right-hand side
//! once, and the sweeps read and write only the band's compact arrays. The per-node local
//! index is reset only where the last band touched it, so a frame costs in proportion to its
//! band, not to the texture. Only the seeds (the nodes next to a label change) have a
//! right-hand side of their own.

use crate::texel_graph::TexelGraph;

/// Band half-width, in links, per unit of coarsening.
pub(super) const BAND_PER_F: usize = 2;

/// Jacobi sweeps per unit of coarsening.
pub(super) const SWEEPS_PER_F: usize = 2;

/// Marks a node outside the band in [`Band::local`].
const OUTSIDE: u32 = u32::MAX;

/// Band nodes per parallel task (fixed: the values do not depend on it anyway).
const CHUNK: usize = 4096;

/// Buffers of the relaxation, reused between frames.
#[derive(Default)]
pub(super) struct Band {
    /// Local index of every node in the band, [`OUTSIDE`] elsewhere.
    local: Vec<u32>,
    /// The band's nodes in breadth-first order: the seeds (ascending), then every further
    /// link's ring in order of discovery. The Jacobi sweeps do not depend on the order.
    nodes: Vec<u32>,
    /// How many of `nodes` are seeds.
    seeds: usize,
    /// Local neighbours inside the band (CSR over the band's nodes).
    nb_start: Vec<u32>,
    nb: Vec<u32>,
    /// Neighbours outside the band (node indices, CSR over the band's nodes, in adjacency
    /// order): only the band's outer rim has any.
    out_start: Vec<u32>,
    out_nb: Vec<u32>,
    /// Right-hand side plus the sum of the fixed neighbours outside the band.
    rhs: Vec<[f32; 3]>,
    /// `1 / (deg + ε)` of every band node.
    inv: Vec<f32>,
    /// The band's values, and the next sweep's.
    x: Vec<[f32; 3]>,
    next: Vec<[f32; 3]>,
}

impl Band {
    /// Prepares the band of [`BAND_PER_F`]`·f` links around the changes of the effective
    /// labels: `seeds` are the nodes with a neighbour of another label (ascending) and
    /// `epsilon` is the fine system's anchor weight. This needs only the seeds, so it can run
    /// beside the coarse right-hand side and solve; [`Band::prepare_rhs`] and then
    /// [`Band::relax`] follow.
    pub(super) fn prepare(&mut self, g: &TexelGraph, epsilon: f64, f: usize, seeds: &[u32]) {
        let n = g.num_nodes();
        let (local, nodes) = (&mut self.local, &mut self.nodes);
        if local.len() != n {
            *local = vec![OUTSIDE; n];
        } else {
            for &i in nodes.iter() {
                local[i as usize] = OUTSIDE;
            }
        }
        let radius = BAND_PER_F * f;
        nodes.clear();
        for &i in seeds {
            local[i as usize] = nodes.len() as u32;
            nodes.push(i);
        }
        self.seeds = seeds.len();
        // Breadth-first growth of the band, building its local graph on the way: when a node
        // is expanded, all its neighbours are in the band, so its row is complete. The nodes
        // of the last level are not expanded; their neighbours not yet in the band are outside.
        let (nb_start, nb, inv) = (&mut self.nb_start, &mut self.nb, &mut self.inv);
        let (out_start, out_nb) = (&mut self.out_start, &mut self.out_nb);
        nb_start.clear();
        nb.clear();
        out_start.clear();
        out_nb.clear();
        inv.clear();
        nb_start.push(0);
        out_start.push(0);
        let mut start = 0;
        for d in 1..=radius + 1 {
            let grow = d <= radius;
            let end = nodes.len();
            for k in start..end {
                let nbrs = g.neighbours(nodes[k] as usize);
                for &j in nbrs {
                    let lj = local[j as usize];
                    if lj != OUTSIDE {
                        nb.push(lj);
                    } else if grow {
                        let lj = nodes.len() as u32;
                        local[j as usize] = lj;
                        nodes.push(j);
                        nb.push(lj);
                    } else {
                        out_nb.push(j);
                    }
                }
                nb_start.push(nb.len() as u32);
                out_start.push(out_nb.len() as u32);
                inv.push((1.0 / (nbrs.len() as f64 + epsilon)) as f32);
            }
            start = end;
        }
    }

    /// The right-hand side of the band of the last [`Band::prepare`]: `node_rhs(i)` is node
    /// `i`'s right-hand side, called for the seeds only: only a seed has a
    /// neighbour of another label, so every other band node's right side is exactly zero.
    pub(super) fn prepare_rhs(
        &mut self,
        parallel: bool,
        node_rhs: impl Fn(usize) -> [f64; 3] + Sync,
    ) {
        let nodes = &self.nodes;
        self.rhs.clear();
        self.rhs.resize(nodes.len(), [0.0; 3]);
        let seeds = &mut self.rhs[..self.seeds];
        for_each_chunk(parallel, seeds, &mut [], |k0, rhs, _: &mut [()]| {
            for (o, r) in rhs.iter_mut().enumerate() {
                *r = node_rhs(nodes[k0 + o] as usize).map(|v| v as f32);
            }
        });
    }

    /// Relaxes the fine correction on the band of the last [`Band::prepare_rhs`] with
    /// [`SWEEPS_PER_F`]`·f` Jacobi sweeps; `upsampled(i)` is node `i`'s correction up-sampled
    /// from the grid `f` times coarser (the start of the band's nodes and the fixed value of
    /// the others). The result is read with [`Band::value`].
    pub(super) fn relax(
        &mut self,
        f: usize,
        parallel: bool,
        upsampled: impl Fn(usize) -> [f32; 3] + Sync,
    ) {
        let sweeps = SWEEPS_PER_F * f;
        let m = self.nodes.len();
        let (nodes, out_start, out_nb) = (&self.nodes, &self.out_start, &self.out_nb);
        self.x.clear();
        self.x.resize(m, [0.0; 3]);
        // The neighbours outside the band never change: fold them into the right side.
        for_each_chunk(parallel, &mut self.rhs, &mut self.x, |k0, rhs, x| {
            for (o, (r, xk)) in rhs.iter_mut().zip(x.iter_mut()).enumerate() {
                let k = k0 + o;
                for &j in &out_nb[out_start[k] as usize..out_start[k + 1] as usize] {
                    let v = upsampled(j as usize);
                    for c in 0..3 {
                        r[c] += v[c];
                    }
                }
                *xk = upsampled(nodes[k] as usize);
            }
        });
        self.next.clear();
        self.next.resize(m, [0.0; 3]);
        let (nb_start, nb, rhs, inv) = (&self.nb_start, &self.nb, &self.rhs, &self.inv);
        for _ in 0..sweeps {
            let xs = &self.x;
            for_each_chunk(
                parallel,
                &mut self.next,
                &mut [],
                |k0, next, _: &mut [()]| {
                    for (o, v) in next.iter_mut().enumerate() {
                        let k = k0 + o;
                        let mut acc = rhs[k];
                        for &j in &nb[nb_start[k] as usize..nb_start[k + 1] as usize] {
                            let xj = xs[j as usize];
                            for c in 0..3 {
                                acc[c] += xj[c];
                            }
                        }
                        *v = acc.map(|a| a * inv[k]);
                    }
                },
            );
            std::mem::swap(&mut self.x, &mut self.next);
        }
    }

    /// The relaxed correction of node `i` if it lies in the last band.
    #[inline]
    pub(super) fn value(&self, i: usize) -> Option<[f32; 3]> {
        let k = *self.local.get(i)?;
        (k != OUTSIDE).then(|| self.x[k as usize])
    }
}

/// Runs `f(first, a_chunk, b_chunk)` over fixed chunks of [`CHUNK`] elements of `a` (and the
/// matching chunks of `b`, which is either as long as `a` or empty), in parallel when asked.
fn for_each_chunk<A: Send, B: Send>(
    parallel: bool,
    a: &mut [A],
    b: &mut [B],
    f: impl Fn(usize, &mut [A], &mut [B]) + Sync,
) {
    debug_assert!(b.is_empty() || b.len() == a.len());
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::prelude::*;
        if b.is_empty() {
            a.par_chunks_mut(CHUNK)
                .enumerate()
                .for_each(|(c, ac)| f(c * CHUNK, ac, &mut []));
        } else {
            a.par_chunks_mut(CHUNK)
                .zip(b.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each(|(c, (ac, bc))| f(c * CHUNK, ac, bc));
        }
        return;
    }
    let _ = parallel;
    if b.is_empty() {
        for (c, ac) in a.chunks_mut(CHUNK).enumerate() {
            f(c * CHUNK, ac, &mut []);
        }
    } else {
        for (c, (ac, bc)) in a.chunks_mut(CHUNK).zip(b.chunks_mut(CHUNK)).enumerate() {
            f(c * CHUNK, ac, bc);
        }
    }
}
