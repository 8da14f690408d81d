//! The seam term of the labelling energy, eq. (18)–(19): what a seam between two cameras'
//! textures costs along a mesh edge.
//!
//! For each mesh edge shared by triangles `a`, `b` ([`TriMesh::shared_edges`]), `K` = [`crate::energy::EnergyConfig::edge_samples`] points at
//! `(k + ½)/K` along the posed 3-D edge are projected into every camera that sees `a` or `b`
//! and sampled bilinearly. `Π(c_a, c_b) = ℓ_e · (mean_k ‖I_ca(x_k) − I_cb(x_k)‖ + κ)`: the
//! RGB Euclidean colour difference integrated along the edge (the mean times the length),
//! with the **edge length `ℓ_e` in mesh units relative to the mean shared-edge length** (so
//! `ℓ_e ≈ 1` and the term is comparable to `D ∈ [0, 1]` whatever the mesh's scale), and a
//! small constant `κ` = [`crate::energy::EnergyConfig::seam_floor`] that charges any seam a little, so that
//! among equally good labellings the one with fewer seams wins even where the cameras agree.
//! The shared optimiser ([`crate::expansion`]) is Potts (one weight per edge), so the label
//! pair dependence of `Π` is replaced by its **mean over the camera pairs that can meet at
//! the edge** (`c_a` seeing `a`, `c_b` seeing `b`, `c_a ≠ c_b`): an edge where the cameras
//! disagree is expensive to cut whichever pair meets there.

use facecore::mesh::SharedEdge;
use facecore::nalgebra::{Point3, Vector3};
use facecore::{Image, Par, Rig, TriMesh};

use crate::visibility::Visibility;
use facecore::image::Pixels;

/// Normalised lengths `ℓ_e` of shared edges: 3-D length at rest over the mean length.
#[must_use]
pub fn normalised_edge_lengths(mesh: &TriMesh, edges: &[SharedEdge]) -> Vec<f64> {
    let len: Vec<f64> = edges
        .iter()
        .map(|e| {
            (mesh.positions[e.vertices[0] as usize] - mesh.positions[e.vertices[1] as usize]).norm()
        })
        .collect();
    let mean = len.iter().sum::<f64>() / len.len().max(1) as f64;
    if mean > 0.0 {
        len.iter().map(|l| l / mean).collect()
    } else {
        vec![1.0; len.len()]
    }
}

/// Reusable scratch of [`seam_costs_into`]: the camera coordinates of every posed vertex in
/// every camera and the edges' colour profiles.
#[derive(Debug, Clone, Default)]
pub struct SeamScratch {
    /// `cam_pts[v · L + c]`: vertex `v` in camera `c`'s frame (eq. 2).
    cam_pts: Vec<Vector3<f64>>,
    /// Per edge: whether some pair of distinct cameras can meet at it (else it costs 0).
    paired: Vec<bool>,
    /// Colour profiles, camera-major: `profile[(c · E + e) · K + k]`.
    profile: Vec<[f32; 3]>,
}

impl SeamScratch {
    /// Empty scratch (it grows on first use).
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }
}

/// Largest number of cameras whose pair distances [`seam_costs_into`] memoises on the stack
/// (a table that every edge initialises, so kept small); larger rigs compute each ordered
/// pair's distance (the same values).
const STACK_CAMERAS: usize = 4;

/// One frame's inputs of the seam term: the rig and its images, the mesh's shared edges with
/// their normalised lengths, the posed vertices and the frame's visibility.
#[derive(Debug, Clone, Copy)]
pub struct SeamFrame<'a> {
    /// The cameras.
    pub rig: &'a Rig,
    /// The mesh's shared edges ([`TriMesh::shared_edges`]).
    pub edges: &'a [SharedEdge],
    /// Their lengths `ℓ_e` ([`normalised_edge_lengths`]).
    pub edge_len: &'a [f64],
    /// The posed vertices in world coordinates.
    pub world: &'a [Point3<f64>],
    /// The frame's visibility.
    pub vis: &'a Visibility,
    /// One image per camera (checked by the caller).
    pub images: &'a [Image],
    /// `K`: sample points per edge ([`crate::energy::EnergyConfig::edge_samples`]).
    pub samples: usize,
    /// `κ`: the cost of any seam ([`crate::energy::EnergyConfig::seam_floor`]).
    pub seam_floor: f64,
}

/// Seam integrals `Π_e / λ` (eq. 19, Potts form) of every shared edge of `frame` into `out`,
/// with caller-owned scratch (nothing is allocated once it has grown).
///
/// Every edge is sampled once per camera that sees one of its triangles (a colour profile of
/// `K` samples per camera), and the camera pairs are combined from those profiles, each
/// unordered pair's distance computed once. The profiles are taken **camera by camera** (one
/// image at a time in the caches and the TLB: the four 1280×720 images of a frame are 44 MB
/// between them, and interleaving their reads edge by edge missed on nearly every sample).
/// The vertices are taken into every camera's frame once per frame; a sample point's camera
/// coordinates are interpolated along the edge (the map is affine, so this is the projection
/// of the interpolated world point up to rounding), then projected through the camera's lens.
/// Edges whose triangles have no pair of distinct cameras (`c_a` seeing `a`, `c_b` seeing
/// `b`) cost 0 and are not sampled.
///
/// With [`Par::Rayon`] (and the `rayon` feature) the edges are cut into fixed chunks, each
/// written by one task: the result is the same bits as with [`Par::Seq`].
pub fn seam_costs_into(
    frame: &SeamFrame<'_>,
    scratch: &mut SeamScratch,
    par: Par,
    out: &mut Vec<f32>,
) {
    let SeamFrame {
        rig,
        edges,
        edge_len,
        world,
        vis,
        images,
        samples,
        seam_floor,
    } = *frame;
    let (nc, ne, k) = (rig.len(), edges.len(), samples);
    out.clear();
    out.resize(ne, 0.0);
    // A mesh without shared edges (a triangle soup, a single triangle) has no seam term; and
    // the per-camera planes below would be chunks of length zero.
    if ne == 0 || k == 0 || nc == 0 {
        return;
    }
    let SeamScratch {
        cam_pts,
        paired,
        profile,
    } = scratch;
    cam_pts.clear();
    cam_pts.extend(
        world
            .iter()
            .flat_map(|p| rig.cameras.iter().map(move |cam| cam.to_camera(p))),
    );
    let pixels: Vec<Pixels<'_>> = images.iter().map(Pixels::new).collect();
    paired.clear();
    paired.extend(edges.iter().map(|e| {
        let (a, b) = (e.triangles[0] as usize, e.triangles[1] as usize);
        let va = &vis.visible[a * nc..(a + 1) * nc];
        let vb = &vis.visible[b * nc..(b + 1) * nc];
        // A pair exists unless one side sees nothing, or both see the same single camera.
        let (na, nb) = (
            va.iter().filter(|&&v| v).count(),
            vb.iter().filter(|&&v| v).count(),
        );
        !(na == 0 || nb == 0 || (na == 1 && nb == 1 && va == vb))
    }));
    // Only the entries of sampled (edge, camera) pairs are ever read, and every frame writes
    // them before the combination reads them: no need to clear 3.4 MB (1280×720×4 bench) per
    // frame, only to size the buffer.
    if profile.len() != nc * ne * k {
        profile.clear();
        profile.resize(nc * ne * k, [0.0; 3]);
    }
    let fractions: Vec<f64> = (0..k).map(|i| (i as f64 + 0.5) / k as f64).collect();
    let (cam_pts, paired) = (&cam_pts[..], &paired[..]);
    // Profiles of the edges `first..` of one camera into `plane` (`K` colours per edge).
    let sample_chunk = |c: usize, first: usize, plane: &mut [[f32; 3]]| {
        let (cam, img) = (&rig.cameras[c], &pixels[c]);
        for (i, prof) in plane.chunks_exact_mut(k).enumerate() {
            let ei = first + i;
            let e = &edges[ei];
            let (a, b) = (e.triangles[0] as usize, e.triangles[1] as usize);
            if !(paired[ei] && (vis.visible[a * nc + c] || vis.visible[b * nc + c])) {
                continue;
            }
            let (p, q) = (e.vertices[0] as usize, e.vertices[1] as usize);
            let (cp, cq) = (cam_pts[p * nc + c], cam_pts[q * nc + c]);
            let dq = cq - cp;
            for (col, &s) in prof.iter_mut().zip(&fractions) {
                let u = cam.project_camera(&(cp + dq * s));
                *col = img.sample_clamped::<{ crate::mosaic::CHANNELS }>(u.x, u.y);
            }
        }
    };
    // Mean distance of the profiles over the ordered pairs (c_a sees a, c_b sees b,
    // c_a ≠ c_b), each unordered pair's distance computed once (it is symmetric bit for bit).
    let combine = |profile: &[[f32; 3]], ei: usize, len: f64| -> f32 {
        if !paired[ei] {
            return 0.0;
        }
        let e = &edges[ei];
        let (a, b) = (e.triangles[0] as usize, e.triangles[1] as usize);
        let va = &vis.visible[a * nc..(a + 1) * nc];
        let vb = &vis.visible[b * nc..(b + 1) * nc];
        let prof = |c: usize| &profile[(c * ne + ei) * k..(c * ne + ei + 1) * k];
        let dist = |ca: usize, cb: usize| -> f64 {
            let mut d = 0.0f64;
            for (x, y) in prof(ca).iter().zip(prof(cb)) {
                let dd: f32 = (0..3).map(|i| (x[i] - y[i]) * (x[i] - y[i])).sum();
                d += f64::from(dd.sqrt());
            }
            d / k as f64
        };
        let mut pair = [[f64::NAN; STACK_CAMERAS]; STACK_CAMERAS];
        let (mut sum, mut pairs) = (0.0f64, 0usize);
        for ca in (0..nc).filter(|&c| va[c]) {
            for cb in (0..nc).filter(|&c| c != ca && vb[c]) {
                sum += if nc <= STACK_CAMERAS {
                    let (lo, hi) = (ca.min(cb), ca.max(cb));
                    if pair[lo][hi].is_nan() {
                        pair[lo][hi] = dist(lo, hi);
                    }
                    pair[lo][hi]
                } else {
                    dist(ca, cb)
                };
                pairs += 1;
            }
        }
        (len * (sum / pairs as f64 + seam_floor)) as f32
    };
    #[cfg(feature = "rayon")]
    if par.is_rayon() {
        use rayon::prelude::*;
        for (c, plane) in profile.chunks_exact_mut(ne * k).enumerate() {
            plane
                .par_chunks_mut(SEAM_EDGES_PER_TASK * k)
                .enumerate()
                .for_each(|(j, chunk)| sample_chunk(c, j * SEAM_EDGES_PER_TASK, chunk));
        }
        let profile = &profile[..];
        out.par_chunks_mut(SEAM_EDGES_PER_TASK)
            .enumerate()
            .for_each(|(j, chunk)| {
                for (i, o) in chunk.iter_mut().enumerate() {
                    let ei = j * SEAM_EDGES_PER_TASK + i;
                    *o = combine(profile, ei, edge_len[ei]);
                }
            });
        return;
    }
    let _ = par;
    for (c, plane) in profile.chunks_exact_mut(ne * k).enumerate() {
        sample_chunk(c, 0, plane);
    }
    for (ei, o) in out.iter_mut().enumerate() {
        *o = combine(profile, ei, edge_len[ei]);
    }
}

/// Edges in one parallel task of the seam term (each edge is cheap).
#[cfg(feature = "rayon")]
const SEAM_EDGES_PER_TASK: usize = 1024;
