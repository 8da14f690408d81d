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

use crate::texel_graph::TexelGraph;

/// Band half-width, in links, per unit of coarsening.
pub(super) const BAND_PER_F: usize = 2;

/// Jacobi sweeps per unit of coarsening.
pub(super) const SWEEPS_PER_F: usize = 2;

/// Buffers of the relaxation, reused between frames.
#[derive(Default)]
pub(super) struct Band {
    /// Graph distance to the nearest label change, capped (`u8::MAX` = far).
    dist: Vec<u8>,
    /// The band's nodes, ascending.
    nodes: Vec<u32>,
    /// Their right-hand sides.
    rhs: Vec<[f64; 3]>,
    /// The next sweep's values.
    next: Vec<[f64; 3]>,
}

impl Band {
    /// Relaxes `x` (the fine correction of every node, up-sampled from a grid `f` times
    /// coarser) on the band of [`BAND_PER_F`]`·f` links around the changes of the effective
    /// `label`, with [`SWEEPS_PER_F`]`·f` sweeps; `node_rhs(i)` is node `i`'s right-hand side
    /// and `epsilon` the fine system's anchor weight.
    pub(super) fn relax(
        &mut self,
        g: &TexelGraph,
        epsilon: f64,
        f: usize,
        label: &[u16],
        parallel: bool,
        node_rhs: impl Fn(usize) -> [f64; 3] + Sync,
        x: &mut [[f64; 3]],
    ) {
        let n = g.num_nodes();
        let radius = (BAND_PER_F * f).min(u8::MAX as usize - 1) as u8;
        let sweeps = SWEEPS_PER_F * f;
        self.dist.clear();
        self.dist.resize(n, u8::MAX);
        self.nodes.clear();
        for &[a, b] in &g.links {
            let (a, b) = (a as usize, b as usize);
            if label[a] != label[b] {
                for i in [a, b] {
                    if self.dist[i] != 0 {
                        self.dist[i] = 0;
                        self.nodes.push(i as u32);
                    }
                }
            }
        }
        // Breadth-first growth of the band.
        let mut start = 0;
        for d in 1..=radius {
            let end = self.nodes.len();
            for k in start..end {
                let i = self.nodes[k] as usize;
                for &j in g.neighbours(i) {
                    if self.dist[j as usize] == u8::MAX {
                        self.dist[j as usize] = d;
                        self.nodes.push(j);
                    }
                }
            }
            start = end;
        }
        self.nodes.sort_unstable();
        let nodes = &self.nodes;
        self.rhs.clear();
        self.rhs.resize(nodes.len(), [0.0; 3]);
        map_into(parallel, nodes, &mut self.rhs, node_rhs);
        self.next.clear();
        self.next.resize(nodes.len(), [0.0; 3]);
        let rhs = &self.rhs;
        for _ in 0..sweeps {
            {
                let xs = &*x;
                map_into_indexed(parallel, nodes, &mut self.next, |k, i| {
                    let nb = g.neighbours(i);
                    let mut acc = rhs[k];
                    for &j in nb {
                        let xj = xs[j as usize];
                        for c in 0..3 {
                            acc[c] += xj[c];
                        }
                    }
                    let inv = 1.0 / (nb.len() as f64 + epsilon);
                    acc.map(|a| a * inv)
                });
            }
            for (&i, v) in nodes.iter().zip(&self.next) {
                x[i as usize] = *v;
            }
        }
    }
}

/// `out[k] = f(nodes[k])`, in parallel when asked.
fn map_into(
    parallel: bool,
    nodes: &[u32],
    out: &mut [[f64; 3]],
    f: impl Fn(usize) -> [f64; 3] + Sync,
) {
    map_into_indexed(parallel, nodes, out, |_, i| f(i));
}

/// `out[k] = f(k, nodes[k])`, in parallel when asked.
fn map_into_indexed(
    parallel: bool,
    nodes: &[u32],
    out: &mut [[f64; 3]],
    f: impl Fn(usize, usize) -> [f64; 3] + Sync,
) {
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::prelude::*;
        out.par_iter_mut()
            .zip(nodes.par_iter())
            .enumerate()
            .for_each(|(k, (o, &i))| *o = f(k, i as usize));
        return;
    }
    let _ = parallel;
    for (k, (o, &i)) in out.iter_mut().zip(nodes).enumerate() {
        *o = f(k, i as usize);
    }
}
