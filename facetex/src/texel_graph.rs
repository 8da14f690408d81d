//! The texel graph of the seam system: texels of the charts and which of them are neighbours.
//!
//! Nodes are the texels that lie in some chart (the [`TexelMap`] names a triangle for them).
//! Two kinds of links join them:
//!
//! - **grid links**: 4-neighbours (right, down) that lie in the same UV chart. Charts are the
//!   connected components of triangles joined by shared mesh edges that are *not* UV seams, so
//!   texels of two unrelated charts that happen to touch in the texture are not linked;
//! - **seam links**: for every mesh edge that is a UV seam ([`SharedEdge::is_uv_seam`]), the
//!   edge is walked in both charts' texel coordinates at the same edge parameter `t ∈ [0, 1]`
//!   (two samples per texel of the longer image of the edge); at each step the texel of
//!   triangle A nearest to the edge point in chart A is linked to the texel of triangle B
//!   nearest to the same point in chart B. The two texels sample the same place on the surface
//!   from either side of the seam, so the texture is continuous across it.
//!
//! Links are unique, never join a texel to itself, and are stored both as a list of pairs and
//! as a symmetric adjacency (CSR) for per-node work.

use facecore::mesh::SharedEdge;
use facecore::texel_map::uv_to_texel;
use facecore::{NO_TRIANGLE, TexelMap, TriMesh};

use crate::error::{Result, TexError};

/// Marks a texel that is not a node of the graph.
pub const NOT_IN_GRAPH: u32 = u32::MAX;

/// Samples per texel of the longer image of a seam edge when walking it.
const SEAM_SAMPLES_PER_TEXEL: f64 = 2.0;

/// How far (in texels) from a seam-edge point its texel is searched for.
const SEAM_SEARCH_RADIUS: isize = 2;

/// The texel graph (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct TexelGraph {
    /// Texture width.
    pub width: usize,
    /// Texture height.
    pub height: usize,
    /// For every texel (row-major), its node index or [`NOT_IN_GRAPH`].
    pub node_of: Vec<u32>,
    /// For every node, its texel (row-major index).
    pub texel_of: Vec<u32>,
    /// The chart of every node.
    pub chart_of: Vec<u32>,
    /// Every link once, as `[a, b]` with `a < b` (node indices), grid links first.
    pub links: Vec<[u32; 2]>,
    /// How many of `links` are grid links (the rest are seam links).
    pub num_grid_links: usize,
    /// Start of every node's neighbours in `adjacency` (`num_nodes + 1` entries).
    pub adjacency_start: Vec<u32>,
    /// Neighbours of every node, ascending.
    pub adjacency: Vec<u32>,
}

/// Union-find root with path halving.
fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[parent[x as usize] as usize];
        parent[x as usize] = p;
        x = p;
    }
    x
}

/// Chart of every triangle: components of triangles joined by non-seam shared edges, numbered
/// by their smallest triangle.
#[must_use]
pub fn triangle_charts(mesh: &TriMesh, edges: &[SharedEdge]) -> Vec<u32> {
    let n = mesh.num_triangles();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    for e in edges.iter().filter(|e| !e.is_uv_seam()) {
        let a = find(&mut parent, e.triangles[0]);
        let b = find(&mut parent, e.triangles[1]);
        if a != b {
            let (lo, hi) = (a.min(b), a.max(b));
            parent[hi as usize] = lo;
        }
    }
    (0..n as u32).map(|t| find(&mut parent, t)).collect()
}

impl TexelGraph {
    /// Builds the graph of `map`, a texel map of `mesh`.
    ///
    /// # Errors
    /// [`TexError::TexelMapMismatch`] when the map names a triangle the mesh does not have,
    /// [`TexError::InvalidParameter`] when the map is empty or has more than `u32` texels.
    pub fn new(mesh: &TriMesh, map: &TexelMap) -> Result<TexelGraph> {
        let (w, h) = (map.width, map.height);
        if w == 0 || h == 0 || map.tri.len() != w * h {
            return Err(TexError::InvalidParameter {
                name: "texel map",
                message: format!(
                    "{w}×{h} with {} texels: build it with TexelMap::new and a positive size",
                    map.tri.len()
                ),
            });
        }
        if w * h >= NOT_IN_GRAPH as usize {
            return Err(TexError::InvalidParameter {
                name: "texture size",
                message: format!("{w}×{h} texels exceed the u32 index range"),
            });
        }
        let nt = mesh.num_triangles();
        if let Some(&t) = map
            .tri
            .iter()
            .find(|&&t| t != NO_TRIANGLE && t as usize >= nt)
        {
            return Err(TexError::TexelMapMismatch {
                triangle: t,
                triangles: nt,
            });
        }
        let edges = mesh.shared_edges();
        let tri_chart = triangle_charts(mesh, &edges);
        let mut node_of = vec![NOT_IN_GRAPH; w * h];
        let mut texel_of = Vec::new();
        let mut chart_of = Vec::new();
        for (p, &t) in map.tri.iter().enumerate() {
            if t != NO_TRIANGLE {
                node_of[p] = texel_of.len() as u32;
                texel_of.push(p as u32);
                chart_of.push(tri_chart[t as usize]);
            }
        }
        let texel_chart = |p: usize| -> Option<u32> {
            let t = map.tri[p];
            (t != NO_TRIANGLE).then(|| tri_chart[t as usize])
        };
        // Grid links.
        let mut links: Vec<[u32; 2]> = Vec::new();
        for r in 0..h {
            for c in 0..w {
                let p = r * w + c;
                let Some(cp) = texel_chart(p) else { continue };
                let mut link = |q: usize| {
                    if texel_chart(q) == Some(cp) {
                        links.push([node_of[p], node_of[q]]);
                    }
                };
                if c + 1 < w {
                    link(p + 1);
                }
                if r + 1 < h {
                    link(p + w);
                }
            }
        }
        let num_grid_links = links.len();
        // Seam links.
        let mut seam: Vec<[u32; 2]> = Vec::new();
        let texel_pt = |uv: u32| {
            let p = mesh.uvs[uv as usize];
            uv_to_texel(p.x, p.y, w, h)
        };
        // The texel of triangle `tri` (or, failing that, of its chart) nearest to (x, y).
        let nearest = |x: f64, y: f64, tri: u32| -> Option<u32> {
            let chart = tri_chart[tri as usize];
            let (cx, cy) = (x.round() as isize, y.round() as isize);
            let mut best: Option<(u8, f64, usize)> = None;
            for dy in -SEAM_SEARCH_RADIUS..=SEAM_SEARCH_RADIUS {
                for dx in -SEAM_SEARCH_RADIUS..=SEAM_SEARCH_RADIUS {
                    let (qx, qy) = (cx + dx, cy + dy);
                    if qx < 0 || qy < 0 || qx >= w as isize || qy >= h as isize {
                        continue;
                    }
                    let q = qy as usize * w + qx as usize;
                    let t = map.tri[q];
                    if t == NO_TRIANGLE {
                        continue;
                    }
                    let rank = if t == tri {
                        0
                    } else if tri_chart[t as usize] == chart {
                        1
                    } else {
                        continue;
                    };
                    let d = (qx as f64 - x).powi(2) + (qy as f64 - y).powi(2);
                    if best.is_none_or(|(br, bd, _)| (rank, d) < (br, bd)) {
                        best = Some((rank, d, q));
                    }
                }
            }
            best.map(|(_, _, q)| node_of[q])
        };
        for e in edges.iter().filter(|e| e.is_uv_seam()) {
            let (a0, a1) = (texel_pt(e.uv_a[0]), texel_pt(e.uv_a[1]));
            let (b0, b1) = (texel_pt(e.uv_b[0]), texel_pt(e.uv_b[1]));
            let la = ((a1.0 - a0.0).powi(2) + (a1.1 - a0.1).powi(2)).sqrt();
            let lb = ((b1.0 - b0.0).powi(2) + (b1.1 - b0.1).powi(2)).sqrt();
            let steps = ((la.max(lb) * SEAM_SAMPLES_PER_TEXEL).ceil() as usize).max(1);
            for i in 0..=steps {
                let t = i as f64 / steps as f64;
                let pa = (a0.0 + t * (a1.0 - a0.0), a0.1 + t * (a1.1 - a0.1));
                let pb = (b0.0 + t * (b1.0 - b0.0), b0.1 + t * (b1.1 - b0.1));
                let (Some(na), Some(nb)) = (
                    nearest(pa.0, pa.1, e.triangles[0]),
                    nearest(pb.0, pb.1, e.triangles[1]),
                ) else {
                    continue;
                };
                if na != nb {
                    seam.push([na.min(nb), na.max(nb)]);
                }
            }
        }
        seam.sort_unstable();
        seam.dedup();
        // A seam link that repeats a grid link (a seam inside one chart) is dropped.
        let mut grid_sorted: Vec<[u32; 2]> = links.clone();
        grid_sorted.sort_unstable();
        seam.retain(|l| grid_sorted.binary_search(l).is_err());
        links.extend_from_slice(&seam);
        // Symmetric adjacency.
        let n = texel_of.len();
        let mut deg = vec![0u32; n + 1];
        for l in &links {
            deg[l[0] as usize + 1] += 1;
            deg[l[1] as usize + 1] += 1;
        }
        for i in 0..n {
            deg[i + 1] += deg[i];
        }
        let adjacency_start = deg;
        let mut fill = adjacency_start.clone();
        let mut adjacency = vec![0u32; links.len() * 2];
        for l in &links {
            for (a, b) in [(l[0], l[1]), (l[1], l[0])] {
                adjacency[fill[a as usize] as usize] = b;
                fill[a as usize] += 1;
            }
        }
        for i in 0..n {
            let (s, e) = (adjacency_start[i] as usize, adjacency_start[i + 1] as usize);
            adjacency[s..e].sort_unstable();
        }
        Ok(TexelGraph {
            width: w,
            height: h,
            node_of,
            texel_of,
            chart_of,
            links,
            num_grid_links,
            adjacency_start,
            adjacency,
        })
    }

    /// Number of nodes (unknowns per channel).
    #[must_use]
    pub fn num_nodes(&self) -> usize {
        self.texel_of.len()
    }

    /// Number of seam links.
    #[must_use]
    pub fn num_seam_links(&self) -> usize {
        self.links.len() - self.num_grid_links
    }

    /// Neighbours of node `i`.
    ///
    /// # Panics
    /// When `i` is not a node (a broken contract).
    #[inline]
    #[must_use]
    pub fn neighbours(&self, i: usize) -> &[u32] {
        &self.adjacency[self.adjacency_start[i] as usize..self.adjacency_start[i + 1] as usize]
    }

    /// `y = (L + ε I) x`: the graph Laplacian plus `ε` times the identity, for one channel.
    ///
    /// # Panics
    /// When `x` or `y` is not [`TexelGraph::num_nodes`] long (a broken contract).
    pub fn apply_system(&self, epsilon: f64, x: &[f64], y: &mut [f64]) {
        assert!(x.len() == self.num_nodes() && y.len() == self.num_nodes());
        for (i, yi) in y.iter_mut().enumerate() {
            let nb = self.neighbours(i);
            let s: f64 = nb.iter().map(|&j| x[j as usize]).sum();
            *yi = (nb.len() as f64 + epsilon) * x[i] - s;
        }
    }
}
