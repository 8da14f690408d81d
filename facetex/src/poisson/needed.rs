//! Which cameras' layers [`SeamPoisson::conceal_into`] reads at which texels, so that the
//! per-frame path samples only those (the "mosaic first" path of [`crate::pipeline`]).
//!
//! The concealment reads camera `c` at texel `t` only for
//! - the **anchor**: `t`'s own (effective) label;
//! - the fine **guidance** of a link `(p, q)` whose two effective labels differ: `p`'s camera
//!   at `q` and `q`'s camera at `p` (also on the relaxed band, which uses the same right side);
//! - with a coarse correction, the **block means** of a coarse texel that has a coarse
//!   neighbour of another label: its own label's camera and every such neighbour's camera, at
//!   every fine texel of its block.
//!
//! [`SeamPoisson::mark_needed_cameras`] ORs these cameras into one bitmask per texel (a
//! superset is harmless: the values are pointwise samples, so what is read is unchanged).

use super::{NO_LABEL, PASSIVE, SeamPoisson};
use crate::error::{Result, TexError};
use crate::texel_graph::NOT_IN_GRAPH;

/// The bit of camera `c` in a per-texel camera mask; cameras from 64 on set every bit (they
/// are then sampled wherever any camera is needed: a superset).
#[inline]
#[must_use]
pub fn camera_bit(c: u16) -> u64 {
    if c < 64 { 1u64 << c } else { u64::MAX }
}

/// Elements per task of the parallel passes of [`SeamPoisson::mark_needed_cameras`] (fixed,
/// so the split does not depend on the threads; large enough that a task costs more than its
/// scheduling).
#[cfg(feature = "rayon")]
const NEED_CHUNK: usize = 1 << 14;

impl SeamPoisson {
    /// ORs into `need` (one camera bitmask per texel, row-major, [`camera_bit`]) every camera
    /// whose layer [`SeamPoisson::conceal_into`] reads at that texel for these `valid` masks
    /// (`valid[c]` row-major, one per camera) and texel `labels` (see the module docs). A
    /// texel's own label is marked only where its camera sees it.
    ///
    /// # Errors
    /// [`TexError::LabelsLength`] when `labels` or `need` is not one per texel of this
    /// system, [`TexError::Shape`] for a mask of another size.
    pub fn mark_needed_cameras(
        &self,
        valid: &[&[bool]],
        labels: &[u16],
        need: &mut [u64],
    ) -> Result<()> {
        let g = &self.graph;
        let n_tex = g.width * g.height;
        for len in [labels.len(), need.len()] {
            if len != n_tex {
                return Err(TexError::LabelsLength {
                    expected: n_tex,
                    found: len,
                });
            }
        }
        if let Some((camera, m)) = valid.iter().enumerate().find(|(_, m)| m.len() != n_tex) {
            return Err(TexError::mask_shape(
                camera,
                [g.height, g.width],
                [m.len() / g.width.max(1), g.width],
            ));
        }
        // The effective label of a texel, as in `conceal_into`.
        let eff = |t: usize| -> u16 {
            let l = labels[t];
            if l != NO_LABEL && (l as usize) < valid.len() && valid[l as usize][t] {
                l
            } else {
                NO_LABEL
            }
        };
        // The effective label of every graph node, once: each is read by its own texel and by
        // every neighbour's, so the fine pass below reads one contiguous table instead of the
        // labels and a mask per neighbour.
        let mut eff_node = vec![NO_LABEL; g.texel_of.len()];
        let fill = |j0: usize, out: &mut [u16]| {
            for (e, &t) in out.iter_mut().zip(&g.texel_of[j0..]) {
                *e = eff(t as usize);
            }
        };
        let fine = |t0: usize, out: &mut [u64], eff_node: &[u16]| {
            for (m, t) in out.iter_mut().zip(t0..) {
                let node = g.node_of[t];
                if node == NOT_IN_GRAPH {
                    let own = eff(t);
                    if own != NO_LABEL {
                        *m |= camera_bit(own);
                    }
                    continue;
                }
                let own = eff_node[node as usize];
                let mut bits = if own != NO_LABEL { camera_bit(own) } else { 0 };
                for &j in g.neighbours(node as usize) {
                    let lj = eff_node[j as usize];
                    if lj != own && lj != NO_LABEL {
                        bits |= camera_bit(lj);
                    }
                }
                *m |= bits;
            }
        };
        // Fixed chunks, each element written from read-only inputs: the same bits whatever the
        // threads.
        #[cfg(feature = "rayon")]
        {
            use rayon::prelude::*;
            eff_node
                .par_chunks_mut(NEED_CHUNK)
                .enumerate()
                .for_each(|(k, out)| fill(k * NEED_CHUNK, out));
            let eff_node = &eff_node;
            need.par_chunks_mut(NEED_CHUNK)
                .enumerate()
                .for_each(|(k, out)| fine(k * NEED_CHUNK, out, eff_node));
        }
        #[cfg(not(feature = "rayon"))]
        {
            fill(0, &mut eff_node);
            fine(0, need, &eff_node);
        }
        if let Some(co) = &self.coarse {
            let clabel: Vec<u16> = co
                .rep
                .iter()
                .map(|&r| {
                    if r == NOT_IN_GRAPH {
                        PASSIVE
                    } else {
                        eff_node[r as usize]
                    }
                })
                .collect();
            let cg = &co.graph;
            for (i, &li) in clabel.iter().enumerate() {
                if li == PASSIVE {
                    continue;
                }
                let mut bits = 0u64;
                for &j in cg.neighbours(i) {
                    let lj = clabel[j as usize];
                    if lj != li && lj != PASSIVE {
                        if lj != NO_LABEL {
                            bits |= camera_bit(lj);
                        }
                        if li != NO_LABEL {
                            bits |= camera_bit(li);
                        }
                    }
                }
                if bits != 0 {
                    for &p in co.children(i) {
                        need[g.texel_of[p as usize] as usize] |= bits;
                    }
                }
            }
        }
        Ok(())
    }
}
