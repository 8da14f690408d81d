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

use super::{NO_CAMERA, PASSIVE, SeamPoisson, label_changes};
use crate::error::{Result, TexError};
use crate::texel_graph::NOT_IN_GRAPH;

/// The effective labels of one frame on the texel graph and where they change: what both
/// [`SeamPoisson::mark_needed_cameras`] and [`SeamPoisson::conceal_into`] derive from the
/// texel labels and validity masks, computed once per frame by
/// [`SeamPoisson::frame_labels_into`] and handed to both by the builder.
#[derive(Debug, Default)]
pub(crate) struct FrameLabels {
    /// The effective label of every node: its texel's label where that camera sees it,
    /// [`NO_CAMERA`] otherwise.
    pub(crate) label: Vec<u16>,
    /// Nodes with a neighbour of another effective label, ascending.
    pub(crate) seeds: Vec<u32>,
    /// Links `[a, b]`, `a < b`, whose two effective labels differ, by `a` then `b`.
    pub(crate) changes: Vec<[u32; 2]>,
    /// Nodes whose effective label is [`NO_CAMERA`].
    pub(crate) holes: usize,
}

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
    /// Checks `valid` (one row-major mask per camera), `labels` and `need` against this system.
    fn check_need_inputs(&self, valid: &[&[bool]], labels: &[u16], need: &[u64]) -> Result<()> {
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
            return Err(TexError::MaskShape {
                camera,
                expected: [g.height, g.width],
                found: [m.len() / g.width.max(1), g.width],
            });
        }
        Ok(())
    }

    /// The effective labels of this frame's texel `labels` under the `valid` masks (as
    /// [`SeamPoisson::conceal_into`] takes them) and their changes, into `out`.
    ///
    /// # Errors
    /// As [`SeamPoisson::mark_needed_cameras`] (`labels` of another length, a mask of another
    /// size).
    pub(crate) fn frame_labels_into(
        &self,
        valid: &[&[bool]],
        labels: &[u16],
        out: &mut FrameLabels,
    ) -> Result<()> {
        let g = &self.graph;
        let n_tex = g.width * g.height;
        if labels.len() != n_tex {
            return Err(TexError::LabelsLength {
                expected: n_tex,
                found: labels.len(),
            });
        }
        if let Some((camera, m)) = valid.iter().enumerate().find(|(_, m)| m.len() != n_tex) {
            return Err(TexError::MaskShape {
                camera,
                expected: [g.height, g.width],
                found: [m.len() / g.width.max(1), g.width],
            });
        }
        let parallel = cfg!(feature = "rayon");
        out.label.clear();
        out.label.resize(g.texel_of.len(), NO_CAMERA);
        let fill = |j0: usize, out: &mut [u16]| {
            for (e, &t) in out.iter_mut().zip(&g.texel_of[j0..]) {
                *e = effective(valid, labels, t as usize);
            }
        };
        // Fixed chunks, each element written from read-only inputs: the same labels whatever
        // the threads.
        #[cfg(feature = "rayon")]
        {
            use rayon::prelude::*;
            out.label
                .par_chunks_mut(NEED_CHUNK)
                .enumerate()
                .for_each(|(k, o)| fill(k * NEED_CHUNK, o));
        }
        #[cfg(not(feature = "rayon"))]
        fill(0, &mut out.label);
        out.holes = label_changes(g, &out.label, parallel, &mut out.seeds, &mut out.changes);
        Ok(())
    }

    /// [`SeamPoisson::mark_needed_cameras`] from the frame's effective labels and changes
    /// (`frame`, [`SeamPoisson::frame_labels_into`] of the same `valid` and `labels`): every
    /// node's own camera, then across every change the other side's camera, instead of
    /// scanning every node's neighbours. The same bits.
    ///
    /// # Errors
    /// As [`SeamPoisson::mark_needed_cameras`]; [`TexError::LabelsLength`] when `frame` holds
    /// another number of nodes.
    pub(crate) fn mark_needed_from(
        &self,
        frame: &FrameLabels,
        valid: &[&[bool]],
        labels: &[u16],
        need: &mut [u64],
    ) -> Result<()> {
        self.check_need_inputs(valid, labels, need)?;
        let g = &self.graph;
        if frame.label.len() != g.texel_of.len() {
            return Err(TexError::LabelsLength {
                expected: g.texel_of.len(),
                found: frame.label.len(),
            });
        }
        let eff_node = &frame.label;
        let own = |t0: usize, out: &mut [u64]| {
            for (m, t) in out.iter_mut().zip(t0..) {
                let node = g.node_of[t];
                let l = if node == NOT_IN_GRAPH {
                    effective(valid, labels, t)
                } else {
                    eff_node[node as usize]
                };
                if l != NO_CAMERA {
                    *m |= camera_bit(l);
                }
            }
        };
        #[cfg(feature = "rayon")]
        {
            use rayon::prelude::*;
            need.par_chunks_mut(NEED_CHUNK)
                .enumerate()
                .for_each(|(k, out)| own(k * NEED_CHUNK, out));
        }
        #[cfg(not(feature = "rayon"))]
        own(0, need);
        // Across a change each side reads the other's camera (an OR: the order is immaterial).
        for &[a, b] in &frame.changes {
            let (la, lb) = (eff_node[a as usize], eff_node[b as usize]);
            if lb != NO_CAMERA {
                need[g.texel_of[a as usize] as usize] |= camera_bit(lb);
            }
            if la != NO_CAMERA {
                need[g.texel_of[b as usize] as usize] |= camera_bit(la);
            }
        }
        self.mark_coarse(eff_node, need);
        Ok(())
    }

    /// ORs into `need` the cameras of the coarse block means (see the module docs), for the
    /// nodes' effective labels `eff_node`.
    fn mark_coarse(&self, eff_node: &[u16], need: &mut [u64]) {
        let g = &self.graph;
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
                        if lj != NO_CAMERA {
                            bits |= camera_bit(lj);
                        }
                        if li != NO_CAMERA {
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
    }

    /// ORs into `need` (one camera bitmask per texel, row-major, [`camera_bit`]) every camera
    /// whose layer [`SeamPoisson::conceal_into`] reads at that texel for these `valid` masks
    /// (`valid[c]` row-major, one per camera) and texel `labels` (see the module docs). A
    /// texel's own label is marked only where its camera sees it.
    ///
    /// # Errors
    /// [`TexError::LabelsLength`] when `labels` or `need` is not one per texel of this
    /// system, [`TexError::MaskShape`] for a mask of another size.
    pub fn mark_needed_cameras(
        &self,
        valid: &[&[bool]],
        labels: &[u16],
        need: &mut [u64],
    ) -> Result<()> {
        self.check_need_inputs(valid, labels, need)?;
        let g = &self.graph;
        let eff = |t: usize| effective(valid, labels, t);
        // The effective label of every graph node, once: each is read by its own texel and by
        // every neighbour's, so the fine pass below reads one contiguous table instead of the
        // labels and a mask per neighbour.
        let mut eff_node = vec![NO_CAMERA; g.texel_of.len()];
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
                    if own != NO_CAMERA {
                        *m |= camera_bit(own);
                    }
                    continue;
                }
                let own = eff_node[node as usize];
                let mut bits = if own != NO_CAMERA { camera_bit(own) } else { 0 };
                for &j in g.neighbours(node as usize) {
                    let lj = eff_node[j as usize];
                    if lj != own && lj != NO_CAMERA {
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
        self.mark_coarse(&eff_node, need);
        Ok(())
    }
}

/// The effective label of texel `t`, as in [`SeamPoisson::conceal_into`]: its label where that
/// camera sees it, [`NO_CAMERA`] otherwise.
#[inline]
fn effective(valid: &[&[bool]], labels: &[u16], t: usize) -> u16 {
    let l = labels[t];
    if l != NO_CAMERA && (l as usize) < valid.len() && valid[l as usize][t] {
        l
    } else {
        NO_CAMERA
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poisson::PoissonConfig;
    use facecore::synthetic::{SyntheticActor, SyntheticConfig};
    use facecore::{Image, TexelMap};
    use ndarray::Array2;

    /// Labels in diagonal bands with holes, masks that drop every seventh texel of a camera.
    fn inputs(map: &TexelMap, cams: usize) -> (Vec<u16>, Vec<Array2<bool>>) {
        let (h, w) = (map.height, map.width);
        let labels = (0..h * w)
            .map(|t| {
                if map.tri[t] == facecore::NO_TRIANGLE {
                    NO_CAMERA
                } else {
                    match (t / w + 2 * (t % w)) % 23 {
                        0..2 => NO_CAMERA,
                        k => (k % cams) as u16,
                    }
                }
            })
            .collect();
        let valid = (0..cams)
            .map(|c| Array2::from_shape_fn((h, w), |(r, col)| (r * 3 + col + c) % 7 != 0))
            .collect();
        (labels, valid)
    }

    /// The shared per-frame labels give `mark_needed_cameras`' bits and `conceal_into`'s
    /// texture and report, bit for bit, with and without a coarse correction.
    #[test]
    fn shared_frame_labels_give_the_same_need_and_texture() {
        let size = 128;
        let a = SyntheticActor::new(SyntheticConfig {
            triangles: 2_000,
            texture_size: size,
            image_width: 160,
            image_height: 120,
            ..SyntheticConfig::default()
        })
        .expect("actor");
        let map = TexelMap::new(&a.mesh, size, size).expect("map");
        let cams = 3;
        let (labels, valid) = inputs(&map, cams);
        let masks: Vec<&[bool]> = valid.iter().map(|m| m.as_slice().expect("mask")).collect();
        let layers: Vec<Image> = (0..cams)
            .map(|c| {
                Image::from_shape_fn((size, size, 3), |(r, col, k)| {
                    (0.3 + 0.1 * c as f32 + 0.002 * (r + 2 * col + k) as f32).min(1.0)
                })
            })
            .collect();
        let fill = Image::from_elem((size, size, 3), 0.5);
        for coarsening in [1, 2] {
            let cfg = PoissonConfig {
                coarsening,
                ..PoissonConfig::default()
            };
            let sp = SeamPoisson::new(&a.mesh, &map, &cfg).expect("factorise");
            let mut frame = FrameLabels::default();
            sp.frame_labels_into(&masks, &labels, &mut frame)
                .expect("labels");
            assert!(!frame.changes.is_empty() && frame.holes > 0);
            let (mut want, mut got) = (vec![0u64; size * size], vec![0u64; size * size]);
            sp.mark_needed_cameras(&masks, &labels, &mut want)
                .expect("need");
            sp.mark_needed_from(&frame, &masks, &labels, &mut got)
                .expect("need");
            assert_eq!(got, want, "coarsening {coarsening}");
            assert!(want.iter().any(|b| b.count_ones() > 1));
            let (mut x, mut y) = (Image::zeros((1, 1, 3)), Image::zeros((1, 1, 3)));
            let rx = sp
                .conceal_into(&layers, &valid, &labels, &fill, &mut x)
                .expect("conceal");
            let ry = sp
                .conceal_labelled_into(&frame, &layers, &valid, &labels, &fill, &mut y)
                .expect("conceal");
            assert_eq!(rx, ry);
            assert!(
                x.iter()
                    .zip(y.iter())
                    .all(|(p, q)| p.to_bits() == q.to_bits())
            );
        }
    }
}
