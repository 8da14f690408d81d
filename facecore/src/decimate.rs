//! Mesh decimation: a rough proxy head from a fine one, by quadric-error half-edge collapse
//! (Garland & Heckbert 1997, "Surface simplification using quadric error metrics").
//!
//! The paper's proxy (§4.1) is a rough mesh; tracking (eq. 1–14) and texturing (eq. 15–20)
//! only need it to be close to the true surface and to carry usable UVs, the blendshape of
//! eq. (3) and the fiducial vertices. [`decimate`] turns a fine mesh into such a proxy:
//!
//! - **Half-edge collapse.** An edge `u → v` is collapsed onto its kept end `v`: `u` disappears
//!   and every triangle of `u` takes `v`'s position, UV and blendshape offsets. No new vertex is
//!   made, so a kept vertex keeps its position, its UVs and its blendshape offsets *exactly*,
//!   and [`Decimation::original_vertex`] maps the proxy's vertices to the input's.
//! - **Cost.** Each vertex carries the quadric `Q = Σ A_f (n_fᵀ x + d_f)²` of the planes of its
//!   original triangles (area-weighted), plus, on a boundary or a UV seam, planes through the
//!   feature edges perpendicular to their triangles (weight [`DecimateConfig::feature_weight`]
//!   times the edge's squared length), so that the outline and the seams keep their shape. A
//!   collapse `u → v` costs `(Q_u + Q_v)(v)`; the cheapest is done first and `v` inherits the sum.
//! - **Boundaries and seams.** A vertex inside one UV chart may collapse onto any neighbour. A
//!   vertex on a boundary or a UV seam may only slide along it (collapse onto one of its two
//!   feature neighbours, both edges of the same kind); corners of seams and boundaries,
//!   non-manifold vertices and [`DecimateConfig::locked`] vertices are never removed. So the
//!   charts stay charts and every UV of the proxy is a UV of the input.
//! - **Validity.** A collapse is refused when it would change the topology (the link
//!   condition: `u` and `v` share exactly the neighbours of their common triangles, and no
//!   triangle would be doubled), make a triangle degenerate in 3-D or in UV space, turn a
//!   triangle's normal by more than [`DecimateConfig::max_normal_change`] or make it face away
//!   from the input surface at one of its corners (against the input's vertex normal there:
//!   small turns must not add up to a flip), or flip a UV triangle (which would fold the
//!   texture).
//!
//! The order is deterministic (ties broken by vertex index), so the same mesh and
//! configuration give the same proxy on every machine.
//!
//! Why not `meshopt` (the bindings to meshoptimizer, whose simplifier also collapses onto kept
//! vertices): it works on one index per vertex in `f32`, so our separate position/UV indices
//! would have to be unwelded and welded back, its seam handling is by attribute distance rather
//! than by the mesh's own UV indices, and it builds C++ through `cc` and needs a newer Rust than
//! the workspace's. The collapse here is a few hundred lines on the types we already have.
//!
//! ```
//! use facecore::decimate::{DecimateConfig, decimate};
//! use facecore::synthetic::head::build_head;
//! let head = build_head(2_000)?;
//! let locked: Vec<usize> = head.landmarks.iter().map(|l| l.vertex).collect();
//! let proxy = decimate(&head.mesh, &DecimateConfig::new(600).with_locked(locked.clone()))?;
//! assert!(proxy.mesh.num_triangles() <= 602);
//! // Every landmark is kept, at its exact position.
//! for &v in &locked {
//!     let n = proxy.new_index(v).expect("locked vertices are kept");
//!     assert_eq!(proxy.mesh.positions[n], head.mesh.positions[v]);
//! }
//! # Ok::<(), facecore::CoreError>(())
//! ```

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use nalgebra::{Point2, Point3, Vector3};

use crate::dataset::Keyframe;
use crate::error::{CoreError, Result};
use crate::mesh::{Blendshape, TriMesh};

/// Configuration of [`decimate`].
#[derive(Debug, Clone, PartialEq)]
pub struct DecimateConfig {
    /// Stop when the mesh has at most this many triangles (a collapse removes one or two, so
    /// the result may lie one below).
    pub target_triangles: usize,
    /// Vertices (input indices) that must be kept, e.g. the fiducial vertices.
    pub locked: Vec<usize>,
    /// Largest turn of a triangle's normal a collapse may cause, radians. Default 60°: large
    /// enough for a 10× coarser head, small enough that no triangle folds over.
    pub max_normal_change: f64,
    /// Weight of the boundary and seam constraint planes relative to the triangles' planes.
    /// Default 10.
    pub feature_weight: f64,
}

impl DecimateConfig {
    /// Decimation to `target_triangles` with the defaults and no locked vertex.
    #[must_use]
    pub fn new(target_triangles: usize) -> Self {
        DecimateConfig {
            target_triangles,
            locked: Vec::new(),
            max_normal_change: 60f64.to_radians(),
            feature_weight: 10.0,
        }
    }

    /// The same configuration keeping `locked` (input vertex indices).
    #[must_use]
    pub fn with_locked(mut self, locked: Vec<usize>) -> Self {
        self.locked = locked;
        self
    }
}

/// Why [`decimate`] stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecimateStop {
    /// The target triangle count was reached.
    TargetReached,
    /// No valid collapse was left (too many locked, boundary or seam vertices, or every
    /// remaining collapse would fold a triangle): the mesh has more triangles than asked for.
    NoValidCollapse,
}

/// What [`decimate`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct DecimateReport {
    /// Triangles of the input.
    pub triangles_before: usize,
    /// Triangles of the proxy.
    pub triangles_after: usize,
    /// Vertices of the input.
    pub vertices_before: usize,
    /// Vertices of the proxy.
    pub vertices_after: usize,
    /// Half-edge collapses done.
    pub collapses: usize,
    /// Largest quadric cost of a collapse done (area × squared distance, in the mesh's units).
    pub max_cost: f64,
    /// Why it stopped.
    pub stop: DecimateStop,
}

/// A decimated mesh with the map from its vertices to the input's.
#[derive(Debug, Clone, PartialEq)]
pub struct Decimation {
    /// The proxy: kept vertices in input order, their UVs (the input's, those still used, in
    /// input order), the surviving triangles and every blendshape at the kept vertices.
    pub mesh: TriMesh,
    /// For every proxy vertex, its index in the input mesh (increasing).
    pub original_vertex: Vec<usize>,
    /// What was done.
    pub report: DecimateReport,
    /// For every input vertex, its proxy index (`u32::MAX` when removed).
    new_index: Vec<u32>,
}

impl Decimation {
    /// The proxy index of input vertex `original`, `None` when it was collapsed away or does
    /// not exist.
    #[must_use]
    pub fn new_index(&self, original: usize) -> Option<usize> {
        self.new_index
            .get(original)
            .filter(|&&i| i != u32::MAX)
            .map(|&i| i as usize)
    }

    /// Keyframes whose fiducial vertices name input vertices, renumbered to the proxy's.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] naming the first fiducial whose vertex was removed (lock
    /// the fiducial vertices with [`DecimateConfig::locked`]).
    pub fn remap_keyframes(&self, keyframes: &[Keyframe]) -> Result<Vec<Keyframe>> {
        keyframes
            .iter()
            .map(|k| {
                let mut k = k.clone();
                for p in &mut k.points {
                    p.vertex = self.new_index(p.vertex).ok_or_else(|| {
                        CoreError::InvalidParameter {
                            name: "keyframes",
                            message: format!(
                                "frame {}, camera '{}': vertex {} is not in the decimated mesh; lock the fiducial vertices when decimating",
                                k.frame, p.camera, p.vertex
                            ),
                        }
                    })?;
                }
                Ok(k)
            })
            .collect()
    }
}

/// A symmetric 4×4 quadric `[x 1] Q [x 1]ᵀ`, its upper triangle row by row.
#[derive(Debug, Clone, Copy, Default)]
struct Quadric([f64; 10]);

impl Quadric {
    /// `w (nᵀ x + d)²` for the plane through `p` with unit normal `n`.
    fn plane(n: &Vector3<f64>, p: &Point3<f64>, w: f64) -> Self {
        let d = -n.dot(&p.coords);
        let (a, b, c) = (n.x, n.y, n.z);
        Quadric(
            [
                a * a,
                a * b,
                a * c,
                a * d,
                b * b,
                b * c,
                b * d,
                c * c,
                c * d,
                d * d,
            ]
            .map(|v| v * w),
        )
    }

    fn add(&mut self, o: &Quadric) {
        for (a, b) in self.0.iter_mut().zip(&o.0) {
            *a += b;
        }
    }

    fn sum(&self, o: &Quadric) -> Quadric {
        let mut s = *self;
        s.add(o);
        s
    }

    fn eval(&self, p: &Point3<f64>) -> f64 {
        let q = &self.0;
        let (x, y, z) = (p.x, p.y, p.z);
        q[0] * x * x
            + 2.0 * q[1] * x * y
            + 2.0 * q[2] * x * z
            + 2.0 * q[3] * x
            + q[4] * y * y
            + 2.0 * q[5] * y * z
            + 2.0 * q[6] * y
            + q[7] * z * z
            + 2.0 * q[8] * z
            + q[9]
    }
}

/// A heap entry: the best collapse of `u`, valid while `stamp` is `u`'s current stamp.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    cost: f64,
    u: u32,
    v: u32,
    stamp: u32,
}

impl PartialEq for Candidate {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Candidate {
    /// Reversed, so that the max-heap pops the cheapest (then the lowest `u`, `v`).
    fn cmp(&self, o: &Self) -> Ordering {
        o.cost
            .total_cmp(&self.cost)
            .then(o.u.cmp(&self.u))
            .then(o.v.cmp(&self.v))
            .then(o.stamp.cmp(&self.stamp))
    }
}

/// One neighbour of a vertex: the triangles of the edge and the UVs at both ends in each.
#[derive(Debug, Clone, Copy)]
struct Edge {
    w: u32,
    count: usize,
    /// `(uv of u, uv of w)` in the first two triangles of the edge.
    uvs: [(u32, u32); 2],
}

impl Edge {
    fn is_boundary(&self) -> bool {
        self.count == 1
    }
    fn is_seam(&self) -> bool {
        self.count == 2 && self.uvs[0] != self.uvs[1]
    }
    fn is_feature(&self) -> bool {
        self.is_boundary() || self.is_seam()
    }
}

/// A collapse that passed every check: the triangles to remove and, for the others of `u`,
/// their new UV index at `u`'s corner.
#[derive(Debug)]
struct Plan {
    remove: Vec<u32>,
    retarget: Vec<(u32, u32)>,
}

/// The mutable mesh of a decimation.
struct State<'a> {
    positions: &'a [Point3<f64>],
    uvs: &'a [Point2<f64>],
    tris: Vec<[u32; 3]>,
    uv_tris: Vec<[u32; 3]>,
    alive: Vec<bool>,
    alive_count: usize,
    vert_tris: Vec<Vec<u32>>,
    quadrics: Vec<Quadric>,
    /// Area-weighted normal of every input vertex: no triangle may face away from the input
    /// surface at one of its corners.
    normals: Vec<Vector3<f64>>,
    locked: Vec<bool>,
    removed: Vec<bool>,
    stamp: Vec<u32>,
    cos_limit: f64,
    /// Smallest 3-D triangle area allowed (relative to the mesh's size).
    min_area: f64,
    /// Smallest UV triangle area allowed.
    min_uv_area: f64,
}

fn corner(t: &[u32; 3], v: u32) -> Option<usize> {
    t.iter().position(|&x| x == v)
}

fn uv_signed_area(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>) -> f64 {
    0.5 * ((b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y))
}

impl State<'_> {
    /// The neighbours of `u` with their edge triangles, sorted by neighbour index.
    fn edges(&self, u: u32) -> Vec<Edge> {
        let mut out: Vec<Edge> = Vec::new();
        for &t in &self.vert_tris[u as usize] {
            let (tri, uvt) = (&self.tris[t as usize], &self.uv_tris[t as usize]);
            let Some(k) = corner(tri, u) else { continue };
            for j in [(k + 1) % 3, (k + 2) % 3] {
                let (w, pair) = (tri[j], (uvt[k], uvt[j]));
                match out.iter_mut().find(|e| e.w == w) {
                    Some(e) => {
                        if e.count < 2 {
                            e.uvs[e.count] = pair;
                        }
                        e.count += 1;
                    }
                    None => out.push(Edge {
                        w,
                        count: 1,
                        uvs: [pair, pair],
                    }),
                }
            }
        }
        out.sort_by_key(|e| e.w);
        out
    }

    /// The vertices `u` may collapse onto (see the module docs), empty when `u` must stay.
    fn targets(&self, u: u32, edges: &[Edge]) -> Vec<u32> {
        if self.locked[u as usize] || self.removed[u as usize] || edges.is_empty() {
            return Vec::new();
        }
        if edges.iter().any(|e| e.count > 2) {
            return Vec::new();
        }
        let features: Vec<&Edge> = edges.iter().filter(|e| e.is_feature()).collect();
        match features.as_slice() {
            [] => edges.iter().map(|e| e.w).collect(),
            [a, b] if a.is_boundary() == b.is_boundary() => vec![a.w, b.w],
            _ => Vec::new(),
        }
    }

    /// Checks the collapse `u → v` (see the module docs) and plans it.
    fn plan(&self, u: u32, v: u32, edges: &[Edge]) -> Option<Plan> {
        let edge = edges.iter().find(|e| e.w == v)?;
        // UV of v on each side of the edge, keyed by u's UV on that side.
        let sides = &edge.uvs[..edge.count.min(2)];
        if sides.len() == 2 && sides[0].0 == sides[1].0 && sides[0].1 != sides[1].1 {
            return None; // u has one UV across the edge but v two: not a seam u can slide on.
        }
        let uv_of_v = |uv_u: u32| sides.iter().find(|s| s.0 == uv_u).map(|s| s.1);
        // Link condition: the common neighbours are exactly the edge triangles' third corners.
        let nv = self.edges(v);
        let common = edges
            .iter()
            .filter(|e| nv.binary_search_by_key(&e.w, |f| f.w).is_ok())
            .count();
        if common != edge.count {
            return None;
        }
        let pv = &self.positions[v as usize];
        let mut plan = Plan {
            remove: Vec::with_capacity(2),
            retarget: Vec::new(),
        };
        for &t in &self.vert_tris[u as usize] {
            let (tri, uvt) = (self.tris[t as usize], self.uv_tris[t as usize]);
            if tri.contains(&v) {
                plan.remove.push(t);
                continue;
            }
            let k = corner(&tri, u)?;
            let new_uv = uv_of_v(uvt[k])?;
            let mut moved = tri;
            moved[k] = v;
            // A triangle equal to the moved one must not already exist around v.
            let mut key = moved;
            key.sort_unstable();
            if self.vert_tris[v as usize].iter().any(|&s| {
                let mut o = self.tris[s as usize];
                o.sort_unstable();
                o == key
            }) {
                return None;
            }
            let n_old = TriMesh::triangle_normal(self.positions, tri);
            let p = |i: usize| {
                if i == k {
                    pv
                } else {
                    &self.positions[tri[i] as usize]
                }
            };
            let n_new = (p(1) - p(0)).cross(&(p(2) - p(0))) * 0.5;
            let (a_old, a_new) = (n_old.norm(), n_new.norm());
            if a_new <= self.min_area
                || n_old.dot(&n_new) <= self.cos_limit * a_old * a_new
                || moved
                    .iter()
                    .any(|&x| n_new.dot(&self.normals[x as usize]) <= 0.0)
            {
                return None;
            }
            let uv = |i: usize| {
                if i == k {
                    &self.uvs[new_uv as usize]
                } else {
                    &self.uvs[uvt[i] as usize]
                }
            };
            let uv_old = uv_signed_area(
                &self.uvs[uvt[0] as usize],
                &self.uvs[uvt[1] as usize],
                &self.uvs[uvt[2] as usize],
            );
            let uv_new = uv_signed_area(uv(0), uv(1), uv(2));
            if uv_new.abs() <= self.min_uv_area || uv_old.signum() != uv_new.signum() {
                return None;
            }
            plan.retarget.push((t, new_uv));
        }
        (plan.remove.len() == edge.count).then_some(plan)
    }

    /// The cheapest valid collapse of `u`, if any.
    fn best(&self, u: u32) -> Option<(f64, u32)> {
        let edges = self.edges(u);
        let mut best: Option<(f64, u32)> = None;
        for v in self.targets(u, &edges) {
            if self.plan(u, v, &edges).is_none() {
                continue;
            }
            let q = self.quadrics[u as usize].sum(&self.quadrics[v as usize]);
            let cost = q.eval(&self.positions[v as usize]).max(0.0);
            if best.is_none_or(|(c, _)| cost < c) {
                best = Some((cost, v));
            }
        }
        best
    }

    fn push_best(&mut self, heap: &mut BinaryHeap<Candidate>, u: u32) {
        self.stamp[u as usize] = self.stamp[u as usize].wrapping_add(1);
        if let Some((cost, v)) = self.best(u) {
            heap.push(Candidate {
                cost,
                u,
                v,
                stamp: self.stamp[u as usize],
            });
        }
    }

    fn collapse(&mut self, u: u32, v: u32, plan: Plan) {
        for &t in &plan.remove {
            self.alive[t as usize] = false;
            self.alive_count -= 1;
            for &x in &self.tris[t as usize] {
                if x != u {
                    self.vert_tris[x as usize].retain(|&s| s != t);
                }
            }
        }
        for &(t, uv) in &plan.retarget {
            let tri = &mut self.tris[t as usize];
            if let Some(k) = corner(tri, u) {
                tri[k] = v;
                self.uv_tris[t as usize][k] = uv;
            }
            self.vert_tris[v as usize].push(t);
        }
        self.vert_tris[v as usize].sort_unstable();
        self.vert_tris[u as usize].clear();
        self.removed[u as usize] = true;
        let qu = self.quadrics[u as usize];
        self.quadrics[v as usize].add(&qu);
    }
}

/// Decimates `mesh` to about [`DecimateConfig::target_triangles`] triangles by quadric-error
/// half-edge collapse (see the module docs). The input is not changed.
///
/// # Errors
/// [`CoreError::InvalidParameter`] when the target is 0, a locked vertex does not exist or
/// `max_normal_change` is not in `(0, π)`; [`CoreError::InvalidMesh`] when the input is not a
/// valid mesh.
pub fn decimate(mesh: &TriMesh, config: &DecimateConfig) -> Result<Decimation> {
    mesh.validate()?;
    if config.target_triangles == 0 {
        return Err(CoreError::InvalidParameter {
            name: "target_triangles",
            message: "0 triangles asked for; ask for at least 1".into(),
        });
    }
    let n = mesh.num_vertices();
    if let Some(&bad) = config.locked.iter().find(|&&v| v >= n) {
        return Err(CoreError::InvalidParameter {
            name: "locked",
            message: format!("vertex {bad} does not exist; the mesh has {n} vertices"),
        });
    }
    if !(config.max_normal_change > 0.0 && config.max_normal_change < std::f64::consts::PI) {
        return Err(CoreError::InvalidParameter {
            name: "max_normal_change",
            message: format!(
                "{} rad is outside (0, π); the default is 60° (1.047 rad)",
                config.max_normal_change
            ),
        });
    }
    if !(config.feature_weight.is_finite() && config.feature_weight >= 0.0) {
        return Err(CoreError::InvalidParameter {
            name: "feature_weight",
            message: format!("{} must be finite and ≥ 0", config.feature_weight),
        });
    }
    let radius = mesh.bounding_radius().max(f64::MIN_POSITIVE);
    let mut state = State {
        positions: &mesh.positions,
        uvs: &mesh.uvs,
        tris: mesh.triangles.clone(),
        uv_tris: mesh.uv_triangles.clone(),
        alive: vec![true; mesh.num_triangles()],
        alive_count: mesh.num_triangles(),
        vert_tris: vec![Vec::new(); n],
        quadrics: vec![Quadric::default(); n],
        normals: vec![Vector3::zeros(); n],
        locked: vec![false; n],
        removed: vec![false; n],
        stamp: vec![0; n],
        cos_limit: config.max_normal_change.cos(),
        min_area: 1e-12 * radius * radius,
        min_uv_area: 1e-12,
    };
    for &v in &config.locked {
        state.locked[v] = true;
    }
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let normal = TriMesh::triangle_normal(&mesh.positions, *tri);
        let area = normal.norm();
        for &x in tri {
            state.vert_tris[x as usize].push(t as u32);
            state.normals[x as usize] += normal;
        }
        // A degenerate input triangle has no plane; its vertices still get the feature planes.
        if area > 0.0 {
            let q = Quadric::plane(&(normal / area), &mesh.positions[tri[0] as usize], area);
            for &x in tri {
                state.quadrics[x as usize].add(&q);
            }
        }
    }
    for u in 0..n as u32 {
        state.vert_tris[u as usize].dedup();
        for e in state.edges(u).iter().filter(|e| e.is_feature() && e.w > u) {
            let (pu, pw) = (&mesh.positions[u as usize], &mesh.positions[e.w as usize]);
            let dir = pw - pu;
            // The plane holds the edge and is perpendicular to (one of) its triangles.
            let Some(&t) = state.vert_tris[u as usize]
                .iter()
                .find(|&&t| mesh.triangles[t as usize].contains(&e.w))
            else {
                continue;
            };
            let face = TriMesh::triangle_normal(&mesh.positions, mesh.triangles[t as usize]);
            let normal = dir.cross(&face);
            let len = normal.norm();
            if len > 0.0 {
                let q = Quadric::plane(
                    &(normal / len),
                    pu,
                    config.feature_weight * dir.norm_squared(),
                );
                state.quadrics[u as usize].add(&q);
                state.quadrics[e.w as usize].add(&q);
            }
        }
    }
    let mut heap = BinaryHeap::new();
    for u in 0..n as u32 {
        state.push_best(&mut heap, u);
    }
    let (mut collapses, mut max_cost) = (0usize, 0.0f64);
    let mut stop = DecimateStop::NoValidCollapse;
    while state.alive_count > config.target_triangles {
        let Some(c) = heap.pop() else {
            break;
        };
        if state.removed[c.u as usize] || c.stamp != state.stamp[c.u as usize] {
            continue;
        }
        let edges = state.edges(c.u);
        let Some(plan) = state.plan(c.u, c.v, &edges) else {
            state.push_best(&mut heap, c.u);
            continue;
        };
        state.collapse(c.u, c.v, plan);
        collapses += 1;
        max_cost = max_cost.max(c.cost);
        let mut touched: Vec<u32> = state.edges(c.v).iter().map(|e| e.w).collect();
        touched.push(c.v);
        for w in touched {
            state.push_best(&mut heap, w);
        }
    }
    if state.alive_count <= config.target_triangles {
        stop = DecimateStop::TargetReached;
    }
    build_result(mesh, &state, collapses, max_cost, stop)
}

/// Compacts the surviving vertices, UVs and triangles into a mesh.
fn build_result(
    mesh: &TriMesh,
    state: &State<'_>,
    collapses: usize,
    max_cost: f64,
    stop: DecimateStop,
) -> Result<Decimation> {
    let mut new_index = vec![u32::MAX; mesh.num_vertices()];
    let mut original_vertex = Vec::new();
    for (v, _) in state.removed.iter().enumerate().filter(|(_, r)| !**r) {
        new_index[v] = original_vertex.len() as u32;
        original_vertex.push(v);
    }
    let mut uv_used = vec![false; mesh.uvs.len()];
    let alive = || {
        state
            .alive
            .iter()
            .enumerate()
            .filter(|(_, a)| **a)
            .map(|(t, _)| t)
    };
    for t in alive() {
        for &i in &state.uv_tris[t] {
            uv_used[i as usize] = true;
        }
    }
    let mut uv_index = vec![u32::MAX; mesh.uvs.len()];
    let mut uvs = Vec::new();
    for (i, _) in uv_used.iter().enumerate().filter(|(_, u)| **u) {
        uv_index[i] = uvs.len() as u32;
        uvs.push(mesh.uvs[i]);
    }
    let triangles = alive()
        .map(|t| state.tris[t].map(|x| new_index[x as usize]))
        .collect();
    let uv_triangles = alive()
        .map(|t| state.uv_tris[t].map(|x| uv_index[x as usize]))
        .collect();
    let positions = original_vertex.iter().map(|&v| mesh.positions[v]).collect();
    let mut out = TriMesh::new(positions, uvs, triangles, uv_triangles)?;
    for b in &mesh.blendshapes {
        out.add_blendshape(Blendshape {
            name: b.name.clone(),
            offsets: original_vertex.iter().map(|&v| b.offsets[v]).collect(),
        })?;
    }
    let report = DecimateReport {
        triangles_before: mesh.num_triangles(),
        triangles_after: out.num_triangles(),
        vertices_before: mesh.num_vertices(),
        vertices_after: out.num_vertices(),
        collapses,
        max_cost,
        stop,
    };
    Ok(Decimation {
        mesh: out,
        original_vertex,
        report,
        new_index,
    })
}

#[cfg(all(test, feature = "synthetic"))]
mod tests {
    use super::*;
    use crate::synthetic::head::{HeadGeometry, build_head};

    type TestResult = std::result::Result<(), Box<dyn std::error::Error>>;

    /// The head of [`crate::synthetic::SyntheticConfig::small`].
    fn head() -> HeadGeometry {
        build_head(6_000).expect("head")
    }

    fn landmarks(h: &HeadGeometry) -> Vec<usize> {
        h.landmarks.iter().map(|l| l.vertex).collect()
    }

    /// Distance from `p` to the triangle `abc` (Ericson, Real-Time Collision Detection 5.1.5).
    fn point_triangle_distance(
        p: &Point3<f64>,
        a: &Point3<f64>,
        b: &Point3<f64>,
        c: &Point3<f64>,
    ) -> f64 {
        let (ab, ac, ap) = (b - a, c - a, p - a);
        let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
        if d1 <= 0.0 && d2 <= 0.0 {
            return ap.norm();
        }
        let bp = p - b;
        let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
        if d3 >= 0.0 && d4 <= d3 {
            return bp.norm();
        }
        let vc = d1 * d4 - d3 * d2;
        if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            let v = d1 / (d1 - d3);
            return (p - (a + ab * v)).norm();
        }
        let cp = p - c;
        let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
        if d6 >= 0.0 && d5 <= d6 {
            return cp.norm();
        }
        let vb = d5 * d2 - d1 * d6;
        if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            let w = d2 / (d2 - d6);
            return (p - (a + ac * w)).norm();
        }
        let va = d3 * d6 - d5 * d4;
        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
            let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
            return (p - (b + (c - b) * w)).norm();
        }
        let denom = 1.0 / (va + vb + vc);
        let (v, w) = (vb * denom, vc * denom);
        (p - (a + ab * v + ac * w)).norm()
    }

    /// Points on every triangle (corners, edge midpoints' inner ring, centroid).
    fn samples(m: &TriMesh) -> Vec<Point3<f64>> {
        let mut out = Vec::new();
        for t in &m.triangles {
            let [a, b, c] = t.map(|i| m.positions[i as usize].coords);
            for (wa, wb) in [(1.0, 0.0), (0.5, 0.5), (0.5, 0.0), (1.0 / 3.0, 1.0 / 3.0)] {
                out.push(Point3::from(a * wa + b * wb + c * (1.0 - wa - wb)));
            }
        }
        out
    }

    /// The largest distance of a sample of `from` to the surface of `to`.
    fn one_sided_hausdorff(from: &TriMesh, to: &TriMesh) -> f64 {
        samples(from)
            .iter()
            .map(|p| {
                to.triangles
                    .iter()
                    .map(|t| {
                        let [a, b, c] = t.map(|i| to.positions[i as usize]);
                        point_triangle_distance(p, &a, &b, &c)
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    }

    /// Directed edges: each interior edge is walked once each way (consistent orientation),
    /// no edge more than twice; returns (edges, boundary edges).
    fn edge_counts(m: &TriMesh) -> (usize, usize) {
        let mut directed: Vec<(u32, u32)> = m
            .triangles
            .iter()
            .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
            .collect();
        directed.sort_unstable();
        let before = directed.len();
        directed.dedup();
        assert_eq!(directed.len(), before, "a directed edge appears twice");
        let mut undirected: Vec<(u32, u32)> = directed
            .iter()
            .map(|&(a, b)| (a.min(b), a.max(b)))
            .collect();
        undirected.sort_unstable();
        let total = undirected.len();
        undirected.dedup();
        let boundary = 2 * undirected.len() - total;
        (undirected.len(), boundary)
    }

    /// The target is reached within one triangle, the topology (Euler characteristic, boundary
    /// edge count parity, orientation) is kept, no triangle is degenerate or flipped against
    /// the true surface's outward normal, and the surface stays within 4 % of the head's
    /// radius of the original, both ways, from sampled points (3.0 % and 2.8 % measured, about
    /// 3 mm, at the nose and lips: the 600-triangle proxy has edges of about 1.5 cm).
    #[test]
    fn a_ten_times_coarser_head_stays_close_and_valid() -> TestResult {
        let h = head();
        let m = &h.mesh;
        let target = m.num_triangles() / 10;
        let d = decimate(m, &DecimateConfig::new(target).with_locked(landmarks(&h)))?;
        let p = &d.mesh;
        assert_eq!(d.report.stop, DecimateStop::TargetReached);
        assert!(
            p.num_triangles() <= target && p.num_triangles() + 1 >= target,
            "{} triangles for a target of {target}",
            p.num_triangles()
        );
        let (e0, b0) = edge_counts(m);
        let (e1, _) = edge_counts(p);
        let euler =
            |m: &TriMesh, e: usize| m.num_vertices() as i64 - e as i64 + m.num_triangles() as i64;
        assert_eq!(euler(p, e1), euler(m, e0), "the topology changed");
        assert!(b0 > 0, "the head is open at the neck");
        let radius = m.bounding_radius();
        for (f, t) in p.triangles.iter().enumerate() {
            let n = TriMesh::triangle_normal(&p.positions, *t);
            assert!(
                n.norm() > 1e-10 * radius * radius,
                "triangle {f} is degenerate"
            );
            // The true surface's outward normal at the triangle's first corner.
            let o = d.original_vertex[t[0] as usize];
            let true_n: Vector3<f64> = m
                .triangles
                .iter()
                .filter(|s| s.contains(&(o as u32)))
                .map(|s| TriMesh::triangle_normal(&m.positions, *s))
                .sum();
            assert!(
                n.dot(&true_n) > 0.0,
                "triangle {f} faces away from the surface it approximates"
            );
            let [a, b, c] = p.uv_triangles[f].map(|i| p.uvs[i as usize]);
            assert!(
                uv_signed_area(&a, &b, &c).abs() > 1e-12,
                "UV triangle {f} is degenerate"
            );
        }
        let there = one_sided_hausdorff(m, p) / radius;
        let back = one_sided_hausdorff(p, m) / radius;
        assert!(
            there < 0.04 && back < 0.04,
            "Hausdorff {there:.4} / {back:.4} of the radius"
        );
        Ok(())
    }

    /// Kept vertices keep their position, UV and blendshape offset exactly; every locked vertex
    /// is kept, and fiducials remap onto the same points.
    #[test]
    fn kept_vertices_keep_their_data_and_locked_ones_are_kept() -> TestResult {
        let h = head();
        let m = &h.mesh;
        let locked = landmarks(&h);
        let d = decimate(
            m,
            &DecimateConfig::new(m.num_triangles() / 8).with_locked(locked.clone()),
        )?;
        assert_eq!(d.mesh.blendshapes.len(), m.blendshapes.len());
        for (new, &old) in d.original_vertex.iter().enumerate() {
            assert_eq!(d.new_index(old), Some(new));
            assert_eq!(d.mesh.positions[new], m.positions[old]);
            for (bp, bm) in d.mesh.blendshapes.iter().zip(&m.blendshapes) {
                assert_eq!(bp.offsets[new], bm.offsets[old]);
            }
        }
        // A corner's UV is one the original vertex had.
        for (t, uvt) in d.mesh.triangles.iter().zip(&d.mesh.uv_triangles) {
            for k in 0..3 {
                let o = d.original_vertex[t[k] as usize] as u32;
                let uv = d.mesh.uvs[uvt[k] as usize];
                let had = m
                    .triangles
                    .iter()
                    .zip(&m.uv_triangles)
                    .any(|(s, su)| (0..3).any(|j| s[j] == o && m.uvs[su[j] as usize] == uv));
                assert!(had, "vertex {o} got a UV it never had");
            }
        }
        for &v in &locked {
            assert!(d.new_index(v).is_some(), "locked vertex {v} was removed");
        }
        let kf = Keyframe {
            frame: 0,
            points: locked
                .iter()
                .map(|&v| crate::dataset::FiducialPoint {
                    camera: "cam0".into(),
                    vertex: v,
                    uv: [1.0, 2.0],
                })
                .collect(),
        };
        let remapped = d.remap_keyframes(&[kf])?;
        for (p, &v) in remapped[0].points.iter().zip(&locked) {
            assert_eq!(d.mesh.positions[p.vertex], m.positions[v]);
        }
        // A removed vertex cannot be remapped.
        let gone = (0..m.num_vertices()).find(|&v| d.new_index(v).is_none());
        let gone = gone.ok_or("nothing was removed")?;
        let bad = Keyframe {
            frame: 3,
            points: vec![crate::dataset::FiducialPoint {
                camera: "cam0".into(),
                vertex: gone,
                uv: [0.0, 0.0],
            }],
        };
        assert!(matches!(
            d.remap_keyframes(&[bad]),
            Err(CoreError::InvalidParameter { .. })
        ));
        Ok(())
    }

    /// The proxy's UV layout covers the same texels as the original's, within 2 %: seams and
    /// chart borders slide along themselves, charts neither fold nor shrink.
    #[test]
    fn the_proxy_covers_the_texture_as_the_original() -> TestResult {
        let h = head();
        let d = decimate(&h.mesh, &DecimateConfig::new(h.mesh.num_triangles() / 10))?;
        let full = crate::TexelMap::new(&h.mesh, 128, 128)?.num_valid() as f64;
        let proxy = crate::TexelMap::new(&d.mesh, 128, 128)?.num_valid() as f64;
        assert!(
            (proxy / full - 1.0).abs() < 0.02,
            "{proxy} texels against {full}"
        );
        Ok(())
    }

    /// The same input gives the same proxy; bad configurations are typed errors.
    #[test]
    fn deterministic_and_validated() -> TestResult {
        let h = head();
        let c = DecimateConfig::new(900);
        assert_eq!(decimate(&h.mesh, &c)?, decimate(&h.mesh, &c)?);
        assert!(matches!(
            decimate(&h.mesh, &DecimateConfig::new(0)),
            Err(CoreError::InvalidParameter {
                name: "target_triangles",
                ..
            })
        ));
        let far = h.mesh.num_vertices();
        assert!(matches!(
            decimate(&h.mesh, &DecimateConfig::new(900).with_locked(vec![far])),
            Err(CoreError::InvalidParameter { name: "locked", .. })
        ));
        // Everything locked: nothing can go, and the report says so.
        let all: Vec<usize> = (0..far).collect();
        let d = decimate(&h.mesh, &DecimateConfig::new(900).with_locked(all))?;
        assert_eq!(d.report.stop, DecimateStop::NoValidCollapse);
        assert_eq!(d.mesh, h.mesh);
        Ok(())
    }
}
