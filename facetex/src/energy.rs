//! The labelling energy of eq. (15)–(20) and its minimisation over a clip.
//!
//! Every triangle `f_i` of every frame `t` gets a camera label `c_i^t` minimising
//!
//! ```text
//! E(C) = Σ_t Σ_i D(f_i^t, c_i^t) + λ Σ_t Σ_(i,j)∈N V_ij(c_i^t, c_j^t) + η Σ_t Σ_i T(c_i^t, c_i^(t−1))   (15)
//! ```
//!
//! - **Data term** (eq. 16–17): [`crate::data_term`].
//! - **Seam term** (eq. 18–19): [`crate::seam_term`].
//! - **Temporal term** (eq. 20): a triangle whose camera changes between consecutive frames
//!   costs `η` (both frames labelled).
//!
//! # Windows
//! A clip is labelled in windows of [`EnergyConfig::window`] frames solved jointly (nodes =
//! seen triangles × frames, seam edges inside each frame, temporal edges between consecutive
//! frames) with [`EnergyConfig::lookahead`] further frames in the problem that are re-solved by
//! the next window. The first frame of a window is tied to the last kept labels of the previous
//! window by the temporal term (`η` on every label but the previous one), so the temporal cost
//! across window borders is part of the minimisation. Costs are computed frame by frame as the
//! windows need them (each frame's images are read once, only the costs are kept), so memory is
//! bounded by `window + lookahead` frames of costs (`f32`: about `(L + 1.5) · 4` bytes per
//! triangle and frame) plus the labels (2 bytes per triangle and frame).
//!
//! The reported energy is evaluated on the final labels of the whole clip and split into its
//! three parts (the optimiser reports only unary + pairwise per window).

use std::collections::VecDeque;

use facecore::mesh::SharedEdge;
use facecore::{Image, Par, Pose, Rig, TriMesh};

use crate::data_term::data_costs_into;
use crate::error::{Result, TexError};
use crate::expansion::{ExpansionConfig, Mrf, alpha_expansion};
use crate::mosaic::{NO_LABEL, check_images};
use crate::seam_term::{SeamFrame, SeamScratch, normalised_edge_lengths, seam_costs_into};
use crate::visibility::{Visibility, VisibilityBuffers, VisibilityConfig, compute_visibility_into};

/// Settings of the labelling energy and its windows (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct EnergyConfig {
    /// Weight `λ` of the seam term (eq. 15). Default `1.0`: with `ℓ_e ≈ 1` and RGB differences
    /// in `[0, √3]`, a seam where the cameras differ by 0.1 costs about as much as taking a
    /// camera whose area share is 10 points worse.
    pub lambda: f64,
    /// Weight `η` of the temporal term (eq. 15, 20). Default `0.5`: a triangle changes camera
    /// only when its data term improves by half its range or more; tuned on the synthetic actor
    /// so that well under 1 % of the triangles change camera per frame.
    pub eta: f64,
    /// Constant seam cost `κ` per unit edge length added to the colour difference. Default
    /// `0.05`.
    pub seam_floor: f64,
    /// Sample points `K` per shared edge for the seam integral (eq. 19). Default 4.
    pub edge_samples: usize,
    /// Frames kept per window. Default 16.
    pub window: usize,
    /// Further frames solved with a window and re-solved by the next. Default 4.
    pub lookahead: usize,
    /// The visibility test.
    pub visibility: VisibilityConfig,
    /// The alpha-expansion settings.
    pub expansion: ExpansionConfig,
}

impl Default for EnergyConfig {
    fn default() -> Self {
        EnergyConfig {
            lambda: 1.0,
            eta: 0.5,
            seam_floor: 0.05,
            edge_samples: 4,
            window: 16,
            lookahead: 4,
            visibility: VisibilityConfig::default(),
            expansion: ExpansionConfig::default(),
        }
    }
}

impl EnergyConfig {
    /// Checks the ranges of the fields.
    ///
    /// # Errors
    /// [`TexError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("EnergyConfig::lambda", self.lambda),
            ("EnergyConfig::eta", self.eta),
            ("EnergyConfig::seam_floor", self.seam_floor),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TexError::InvalidParameter {
                    name,
                    message: format!("is {v}, must be finite and ≥ 0"),
                });
            }
        }
        if self.edge_samples == 0 {
            return Err(TexError::InvalidParameter {
                name: "EnergyConfig::edge_samples",
                message: "must be at least 1".into(),
            });
        }
        if self.window == 0 {
            return Err(TexError::InvalidParameter {
                name: "EnergyConfig::window",
                message: "must be at least 1 frame".into(),
            });
        }
        self.visibility.validate()
    }
}

/// The costs of one frame: data term per triangle and camera, seam integral per shared edge.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameCosts {
    /// Number of cameras (labels).
    pub num_cameras: usize,
    /// `D(f, c) = 1 − W(f, c)` (eq. 16), triangle-major; `f32::INFINITY` where `c` does not see
    /// `f` (infeasible).
    pub data: Vec<f32>,
    /// `Π_e / λ` per shared edge (eq. 19, Potts form, see the [module docs](self)).
    pub seam: Vec<f32>,
}

impl FrameCosts {
    /// Whether some camera sees triangle `t`.
    #[must_use]
    pub fn seen(&self, t: usize) -> bool {
        self.data[t * self.num_cameras..(t + 1) * self.num_cameras]
            .iter()
            .any(|d| d.is_finite())
    }

    /// The data cost of triangle `t` under label `c`.
    #[must_use]
    pub fn data_of(&self, t: usize, c: u16) -> f32 {
        self.data[t * self.num_cameras + c as usize]
    }
}

/// Figures of a clip's labelling.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LabelReport {
    /// Number of frames.
    pub frames: usize,
    /// Total energy of eq. (15) of the final labels: `unary + seam + temporal`.
    pub energy: f64,
    /// Data part `Σ D`.
    pub unary: f64,
    /// Seam part `λ Σ V` (already weighted by λ).
    pub seam: f64,
    /// Temporal part `η Σ T` (already weighted by η).
    pub temporal: f64,
    /// Mean over consecutive frame pairs of the fraction of triangles (labelled in both) that
    /// change camera.
    pub label_flicker: f64,
    /// Largest such fraction.
    pub label_flicker_max: f64,
    /// Triangle-frames seen by no camera (left to hole filling).
    pub unlabelled: usize,
    /// Windows solved.
    pub windows: usize,
    /// Alpha-expansion cycles over all windows.
    pub cycles: usize,
    /// Whether every window's alpha-expansion converged.
    pub converged: bool,
}

/// The labels of a clip: one label per triangle and frame ([`NO_LABEL`] where no camera sees
/// the triangle), with the report.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ClipLabels {
    /// `labels[frame][triangle]`.
    pub labels: Vec<Vec<u16>>,
    /// `visible[frame]`: every frame's visibility flags ([`Visibility::visible`], triangle-major,
    /// `triangles × cameras`), kept from the costs so that pass 2 need not rasterize the frame
    /// again ([`crate::TextureBuilder::texture_frame_with_visibility`]). One byte per triangle
    /// and camera a frame.
    pub visible: Vec<Vec<bool>>,
    /// The energy and flicker figures.
    pub report: LabelReport,
}

/// Computes frame costs and labels clips of a mesh seen by a rig (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct Labeller {
    mesh: TriMesh,
    rig: Rig,
    cfg: EnergyConfig,
    edges: Vec<SharedEdge>,
    edge_len: Vec<f64>,
    buffers: VisibilityBuffers,
    vis: Visibility,
    seam_scratch: SeamScratch,
}

impl Labeller {
    /// A labeller for `mesh` and `rig` (the shared edges are found once).
    ///
    /// # Errors
    /// [`TexError::InvalidParameter`] for a bad config; [`TexError::MrfTooManyLabels`] when
    /// the rig has more cameras than labels can name.
    pub fn new(mesh: &TriMesh, rig: &Rig, cfg: EnergyConfig) -> Result<Self> {
        cfg.validate()?;
        if rig.len() >= NO_LABEL as usize {
            return Err(TexError::MrfTooManyLabels {
                max: NO_LABEL as usize - 1,
                found: rig.len(),
            });
        }
        let edges = mesh.shared_edges();
        let edge_len = normalised_edge_lengths(mesh, &edges);
        Ok(Labeller {
            mesh: mesh.clone(),
            rig: rig.clone(),
            cfg,
            edges,
            edge_len,
            buffers: VisibilityBuffers::new(),
            vis: Visibility::default(),
            seam_scratch: SeamScratch::new(),
        })
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &EnergyConfig {
        &self.cfg
    }

    /// The shared edges (the seam term's neighbourhood `N`), in [`TriMesh::shared_edges`] order.
    #[must_use]
    pub fn edges(&self) -> &[SharedEdge] {
        &self.edges
    }

    /// The visibility of the last frame given to [`Labeller::frame_costs_into`].
    #[must_use]
    pub fn last_visibility(&self) -> &Visibility {
        &self.vis
    }

    /// The costs of one frame (`frame` only names it in errors).
    ///
    /// # Errors
    /// [`check_images`]' errors; pose errors; [`TexError::HeadNotVisible`] when no camera sees
    /// any triangle.
    pub fn frame_costs_into(
        &mut self,
        frame: usize,
        pose: &Pose,
        images: &[Image],
        out: &mut FrameCosts,
    ) -> Result<()> {
        check_images(&self.rig, images)?;
        compute_visibility_into(
            &self.mesh,
            &self.rig,
            pose,
            &self.cfg.visibility,
            &mut self.buffers,
            &mut self.vis,
        )?;
        if self.vis.num_seen() == 0 {
            return Err(TexError::HeadNotVisible { frame });
        }
        out.num_cameras = self.rig.len();
        data_costs_into(&self.vis, &mut out.data);
        let frame = SeamFrame {
            rig: &self.rig,
            edges: &self.edges,
            edge_len: &self.edge_len,
            world: &self.buffers.world,
            vis: &self.vis,
            images,
            samples: self.cfg.edge_samples,
            seam_floor: self.cfg.seam_floor,
        };
        seam_costs_into(&frame, &mut self.seam_scratch, Par::Rayon, &mut out.seam);
        Ok(())
    }

    /// Labels frames `costs` jointly; `prior` are the labels of the frame before the first
    /// (tied by the temporal term). Returns one label vector per frame and the cycles used.
    ///
    /// A triangle-frame that only one camera sees has its label fixed; it gets no MRF node,
    /// and its seam and temporal edges to the others become unary costs of those (`w` on every
    /// label but the fixed one). This is exact: every labelling has the energy of the full
    /// problem less a constant, and alpha-expansion never made such a node a variable anyway
    /// (it turned exactly these edges into the same unary terms in every move), so the moves
    /// are the full problem's. The expansion starts from each node's cheapest label by its
    /// own costs (data and prior), as on the full problem.
    ///
    /// # Errors
    /// Errors of [`Mrf::new`] and [`alpha_expansion`] (none for costs from
    /// [`Labeller::frame_costs_into`]).
    pub fn label_frames(
        &self,
        costs: &[&FrameCosts],
        prior: Option<&[u16]>,
    ) -> Result<(Vec<Vec<u16>>, usize, bool)> {
        let nt = self.mesh.num_triangles();
        let nc = self.rig.len();
        let (lambda, eta) = (self.cfg.lambda, self.cfg.eta);
        // Per triangle-frame (frame-major): its MRF node, or `u32::MAX` when it has none; and
        // its label when that is fixed (one camera sees it), else `NO_LABEL`.
        let mut node: Vec<u32> = vec![u32::MAX; costs.len() * nt];
        let mut fixed: Vec<u16> = vec![NO_LABEL; costs.len() * nt];
        let mut unary = Vec::new();
        let mut init = Vec::new();
        let mut n = 0u32;
        let mut row = vec![0.0f64; nc];
        for (f, fc) in costs.iter().enumerate() {
            for t in 0..nt {
                let d = &fc.data[t * nc..(t + 1) * nc];
                let mut feasible = d.iter().enumerate().filter(|(_, x)| x.is_finite());
                let Some((first, _)) = feasible.next() else {
                    continue; // seen by no camera
                };
                if feasible.next().is_none() {
                    fixed[f * nt + t] = first as u16;
                    continue;
                }
                node[f * nt + t] = n;
                n += 1;
                let prev = if f == 0 {
                    prior.map(|p| p[t]).filter(|&l| l != NO_LABEL)
                } else {
                    None
                };
                for (c, (&dc, u)) in d.iter().zip(row.iter_mut()).enumerate() {
                    *u = if dc.is_finite() {
                        f64::from(dc)
                    } else {
                        f64::INFINITY
                    };
                    if prev.is_some_and(|p| p as usize != c) {
                        *u += eta;
                    }
                }
                // The cheapest label, the first on ties (as `Mrf::argmin_unary`).
                let mut best = 0;
                for (c, &u) in row.iter().enumerate() {
                    if u < row[best] {
                        best = c;
                    }
                }
                init.push(best as u16);
                unary.extend_from_slice(&row);
            }
        }
        let mut edges = Vec::new();
        // An edge of weight `w` between triangle-frames `i` and `j`: an MRF edge, a unary term
        // on the free end when the other is fixed, nothing when both are fixed.
        let mut couple = |i: usize, j: usize, w: f64, unary: &mut Vec<f64>| {
            let (a, b) = (node[i], node[j]);
            match (a != u32::MAX, b != u32::MAX) {
                (true, true) => edges.push((a, b, w)),
                (true, false) | (false, true) => {
                    let (v, l) = if a != u32::MAX {
                        (a, fixed[j])
                    } else {
                        (b, fixed[i])
                    };
                    if l != NO_LABEL {
                        let r = &mut unary[v as usize * nc..(v as usize + 1) * nc];
                        for (c, u) in r.iter_mut().enumerate() {
                            if c != l as usize {
                                *u += w;
                            }
                        }
                    }
                }
                (false, false) => {}
            }
        };
        for (f, fc) in costs.iter().enumerate() {
            for (e, &w) in self.edges.iter().zip(&fc.seam) {
                let w = lambda * f64::from(w);
                if w > 0.0 {
                    couple(
                        f * nt + e.triangles[0] as usize,
                        f * nt + e.triangles[1] as usize,
                        w,
                        &mut unary,
                    );
                }
            }
            if f + 1 < costs.len() && eta > 0.0 {
                for t in 0..nt {
                    couple(f * nt + t, (f + 1) * nt + t, eta, &mut unary);
                }
            }
        }
        let (sol, cycles, converged) = if n == 0 {
            (Vec::new(), 0, true)
        } else {
            let mrf = Mrf::new(n as usize, nc, unary, edges)?;
            let sol = alpha_expansion(&mrf, Some(&init), &self.cfg.expansion)?;
            (sol.labels, sol.cycles, sol.converged)
        };
        let labels = (0..costs.len())
            .map(|f| {
                (0..nt)
                    .map(|t| {
                        let v = node[f * nt + t];
                        if v == u32::MAX {
                            fixed[f * nt + t]
                        } else {
                            sol[v as usize]
                        }
                    })
                    .collect()
            })
            .collect();
        Ok((labels, cycles, converged))
    }

    /// Unary and seam parts of a frame's energy under `labels`.
    fn frame_parts(&self, fc: &FrameCosts, labels: &[u16]) -> (f64, f64) {
        let unary = labels
            .iter()
            .enumerate()
            .filter(|&(_, &l)| l != NO_LABEL)
            .map(|(t, &l)| f64::from(fc.data_of(t, l)))
            .sum();
        let seam = self
            .edges
            .iter()
            .zip(&fc.seam)
            .filter(|(e, _)| {
                let (a, b) = (
                    labels[e.triangles[0] as usize],
                    labels[e.triangles[1] as usize],
                );
                a != NO_LABEL && b != NO_LABEL && a != b
            })
            .map(|(_, &w)| self.cfg.lambda * f64::from(w))
            .sum();
        (unary, seam)
    }

    /// Labels a clip of `poses.len()` frames whose images `frames(i)` hands out (read once
    /// each, in order), in windows (see the [module docs](self)); `progress(i)` is called after
    /// frame `i`'s costs. `frames` may return the images owned (`Vec<Image>`, e.g. freshly
    /// read) or borrowed (`&[Image]`, frames already in memory: nothing is copied).
    ///
    /// # Errors
    /// Whatever `frames` returns; [`Labeller::frame_costs_into`]'s errors naming the frame.
    pub fn label_clip<I: AsRef<[Image]>>(
        &mut self,
        poses: &[Pose],
        mut frames: impl FnMut(usize) -> Result<I>,
        mut progress: impl FnMut(usize),
    ) -> Result<ClipLabels> {
        let n = poses.len();
        let mut report = LabelReport {
            frames: n,
            converged: true,
            ..Default::default()
        };
        let mut labels: Vec<Vec<u16>> = Vec::with_capacity(n);
        let mut visible: Vec<Vec<bool>> = Vec::with_capacity(n);
        let mut cache: VecDeque<FrameCosts> = VecDeque::new();
        let mut cache_start = 0usize;
        let mut s = 0usize;
        while s < n {
            let e = (s + self.cfg.window + self.cfg.lookahead).min(n);
            while cache_start + cache.len() < e {
                let f = cache_start + cache.len();
                let images = frames(f)?;
                let mut fc = FrameCosts::default();
                self.frame_costs_into(f, &poses[f], images.as_ref(), &mut fc)?;
                visible.push(self.vis.visible.clone());
                cache.push_back(fc);
                progress(f);
            }
            let window: Vec<&FrameCosts> = cache.range(s - cache_start..e - cache_start).collect();
            let prior = labels.last().map(Vec::as_slice);
            let (sol, cycles, converged) = self.label_frames(&window, prior)?;
            report.windows += 1;
            report.cycles += cycles;
            report.converged &= converged;
            let keep_end = if e == n { n } else { s + self.cfg.window };
            for (f, l) in (s..keep_end).zip(sol) {
                let (u, sm) = self.frame_parts(&cache[f - cache_start], &l);
                report.unary += u;
                report.seam += sm;
                report.unlabelled += l.iter().filter(|&&x| x == NO_LABEL).count();
                labels.push(l);
            }
            while cache_start < keep_end {
                cache.pop_front();
                cache_start += 1;
            }
            s = keep_end;
        }
        let (mut flicker_sum, mut pairs) = (0.0, 0usize);
        for w in labels.windows(2) {
            let (mut changed, mut both) = (0usize, 0usize);
            for (&a, &b) in w[0].iter().zip(&w[1]) {
                if a != NO_LABEL && b != NO_LABEL {
                    both += 1;
                    changed += usize::from(a != b);
                }
            }
            report.temporal += self.cfg.eta * changed as f64;
            let frac = if both > 0 {
                changed as f64 / both as f64
            } else {
                0.0
            };
            flicker_sum += frac;
            report.label_flicker_max = report.label_flicker_max.max(frac);
            pairs += 1;
        }
        report.label_flicker = if pairs > 0 {
            flicker_sum / pairs as f64
        } else {
            0.0
        };
        report.energy = report.unary + report.seam + report.temporal;
        Ok(ClipLabels {
            labels,
            visible,
            report,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn vis(areas: &[[f64; 2]]) -> Visibility {
        Visibility {
            num_triangles: areas.len(),
            num_cameras: 2,
            visible: areas.iter().flat_map(|a| a.map(|x| x > 0.0)).collect(),
            area: areas.iter().flat_map(|a| *a).collect(),
        }
    }

    /// The seam term as eq. (19) states it, one pair at a time: every sample point is taken
    /// into the camera from its world position and sampled with [`sample_rgb`].
    fn seam_reference(f: &SeamFrame<'_>) -> Vec<f64> {
        let SeamFrame {
            rig,
            edges,
            edge_len,
            world,
            vis,
            images,
            samples,
            seam_floor,
        } = *f;
        let nc = rig.len();
        let colour = |c: usize, e: &SharedEdge, k: usize| {
            let (p, q) = (world[e.vertices[0] as usize], world[e.vertices[1] as usize]);
            let x = p + (q - p) * ((k as f64 + 0.5) / samples as f64);
            let cam = &rig.cameras[c];
            let u = cam.project_camera(&cam.to_camera(&x));
            crate::mosaic::sample_rgb(&images[c], u.x, u.y)
        };
        edges
            .iter()
            .zip(edge_len)
            .map(|(e, &len)| {
                let (a, b) = (e.triangles[0] as usize, e.triangles[1] as usize);
                let (mut sum, mut pairs) = (0.0, 0usize);
                for ca in (0..nc).filter(|&c| vis.is_visible(a, c)) {
                    for cb in (0..nc).filter(|&c| c != ca && vis.is_visible(b, c)) {
                        let d: f64 = (0..samples)
                            .map(|k| {
                                let (x, y) = (colour(ca, e, k), colour(cb, e, k));
                                let dd: f32 = (0..3).map(|i| (x[i] - y[i]).powi(2)).sum();
                                f64::from(dd.sqrt())
                            })
                            .sum();
                        sum += d / samples as f64;
                        pairs += 1;
                    }
                }
                if pairs == 0 {
                    0.0
                } else {
                    len * (sum / pairs as f64 + seam_floor)
                }
            })
            .collect()
    }

    #[test]
    fn seam_term_from_edge_profiles_equals_the_pairwise_definition() {
        use facecore::synthetic::{SyntheticActor, SyntheticConfig};
        let actor = SyntheticActor::new(
            SyntheticConfig {
                triangles: 2_000,
                image_width: 160,
                image_height: 120,
                camera_gains: true,
                ..SyntheticConfig::default()
            }
            .with_frames_per_clip(2),
        )
        .expect("actor");
        let cfg = EnergyConfig::default();
        let mut lab = Labeller::new(&actor.mesh, &actor.rig, cfg.clone()).expect("labeller");
        // Frame 0 first, so that frame 1 runs on reused scratch (nothing stale may leak).
        let mut fc = FrameCosts::default();
        lab.frame_costs_into(0, &actor.pose(0), &actor.render(0), &mut fc)
            .expect("costs");
        let images = actor.render(1);
        lab.frame_costs_into(1, &actor.pose(1), &images, &mut fc)
            .expect("costs");
        let frame = SeamFrame {
            rig: &actor.rig,
            edges: &lab.edges,
            edge_len: &lab.edge_len,
            world: &lab.buffers.world,
            vis: &lab.vis,
            images: &images,
            samples: cfg.edge_samples,
            seam_floor: cfg.seam_floor,
        };
        let reference = seam_reference(&frame);
        let (mut zero, mut cut) = (0usize, 0usize);
        for (&got, &want) in fc.seam.iter().zip(&reference) {
            assert_relative_eq!(f64::from(got), want, max_relative = 1e-5, epsilon = 1e-9);
            if want == 0.0 {
                zero += 1;
            } else {
                cut += 1;
            }
        }
        // Both kinds of edge occur: with no camera pair (cost 0) and with one.
        assert!(
            zero > 0 && cut > 0,
            "{zero} edges without a pair, {cut} with"
        );
        // A non-standard-layout image (a transposed copy) gives the same colours.
        let odd: Vec<Image> = images
            .iter()
            .map(|im| {
                let mut t = Image::zeros((im.dim().1, im.dim().0, 3));
                t.assign(&im.view().permuted_axes([1, 0, 2]));
                t.permuted_axes([1, 0, 2])
            })
            .collect();
        assert!(odd.iter().all(|im| im.as_slice().is_none()));
        let mut seam = Vec::new();
        let odd_frame = SeamFrame {
            images: &odd,
            ..frame
        };
        seam_costs_into(&odd_frame, &mut SeamScratch::new(), Par::Rayon, &mut seam);
        assert_eq!(seam, fc.seam);
        // Serial and parallel give the same bits.
        for par in [Par::Seq, Par::Rayon] {
            let mut seam = Vec::new();
            seam_costs_into(&frame, &mut SeamScratch::new(), par, &mut seam);
            assert_eq!(seam, fc.seam, "{par:?}");
        }
    }

    #[test]
    fn data_term_is_one_minus_the_area_share_and_infeasible_when_occluded() {
        let v = vis(&[[3.0, 1.0], [0.0, 2.0], [0.0, 0.0]]);
        let mut d = Vec::new();
        data_costs_into(&v, &mut d);
        assert_relative_eq!(d[0], 0.25);
        assert_relative_eq!(d[1], 0.75);
        assert!(d[2].is_infinite());
        assert_relative_eq!(d[3], 0.0);
        assert!(d[4].is_infinite() && d[5].is_infinite());
    }
}
