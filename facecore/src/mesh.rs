//! Triangle meshes with separate UV indices and blendshapes (paper eq. 3).
//!
//! Positions and UVs are indexed separately per triangle corner, as in OBJ: one position may
//! carry several UVs (a UV seam). Triangles wind counter-clockwise seen from outside
//! (right-handed). UV origin is the bottom-left of the texture, `v` up (OBJ convention).

use nalgebra::{Point2, Point3, Vector3};

use crate::error::{CoreError, Result};

/// Index of a triangle in a [`TriMesh`].
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub struct TriangleId(pub u32);

/// A blendshape: a named per-vertex offset `b` so that `x = v + λ b` (eq. 3).
#[derive(Debug, Clone, PartialEq)]
pub struct Blendshape {
    /// Name (e.g. `jaw`).
    pub name: String,
    /// Offset of every vertex, in mesh order.
    pub offsets: Vec<Vector3<f64>>,
}

/// A triangle mesh with per-corner UV indices and blendshapes.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    /// Vertex positions in model (mesh-file) coordinates, in file order.
    pub positions: Vec<Point3<f64>>,
    /// Texture coordinates, in file order, origin bottom-left, `v` up.
    pub uvs: Vec<Point2<f64>>,
    /// Position indices of each triangle's corners.
    pub triangles: Vec<[u32; 3]>,
    /// UV indices of each triangle's corners (same length as `triangles`).
    pub uv_triangles: Vec<[u32; 3]>,
    /// Blendshapes; each has one offset per position.
    pub blendshapes: Vec<Blendshape>,
}

/// A sphere enclosing every vertex of a mesh: the mesh's size in its own world units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundingSphere {
    /// Centre, in model coordinates (the centre of the vertices' bounding box).
    pub centre: Point3<f64>,
    /// Radius: the largest distance of a vertex from `centre`; 0 for a single point.
    pub radius: f64,
}

/// A mesh edge shared by two triangles, with the UV corners on either side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SharedEdge {
    /// The two position indices of the edge (smaller first).
    pub vertices: [u32; 2],
    /// The first triangle and the second.
    pub triangles: [u32; 2],
    /// UV indices of `vertices[0]`, `vertices[1]` as seen from the first triangle.
    pub uv_a: [u32; 2],
    /// UV indices of `vertices[0]`, `vertices[1]` as seen from the second triangle.
    pub uv_b: [u32; 2],
}

impl SharedEdge {
    /// Whether the edge is a UV seam (the two triangles use different UVs along it).
    #[must_use]
    pub fn is_uv_seam(&self) -> bool {
        self.uv_a != self.uv_b
    }
}

impl TriMesh {
    /// Builds and validates a mesh.
    ///
    /// # Errors
    /// [`CoreError::InvalidMesh`] when it is empty, an index is out of range, a coordinate is
    /// not finite, or the UV triangle list has another length than the triangle list.
    pub fn new(
        positions: Vec<Point3<f64>>,
        uvs: Vec<Point2<f64>>,
        triangles: Vec<[u32; 3]>,
        uv_triangles: Vec<[u32; 3]>,
    ) -> Result<Self> {
        let mesh = TriMesh {
            positions,
            uvs,
            triangles,
            uv_triangles,
            blendshapes: Vec::new(),
        };
        mesh.validate()?;
        Ok(mesh)
    }

    /// Checks every invariant of the mesh (see [`TriMesh::new`]).
    ///
    /// # Errors
    /// [`CoreError::InvalidMesh`] or [`CoreError::BlendshapeTopology`] naming the problem.
    pub fn validate(&self) -> Result<()> {
        let bad = |message: String| Err(CoreError::InvalidMesh { message });
        if self.positions.is_empty() || self.triangles.is_empty() {
            return bad("the mesh has no vertices or no faces".into());
        }
        if self.uvs.is_empty() {
            return bad(
                "the mesh has no texture coordinates (vt lines); unwrap it to UVs first".into(),
            );
        }
        if self.uv_triangles.len() != self.triangles.len() {
            return bad(format!(
                "{} triangles but {} UV triangles; every face needs v/vt indices",
                self.triangles.len(),
                self.uv_triangles.len()
            ));
        }
        if let Some(i) = self
            .positions
            .iter()
            .position(|p| !p.coords.iter().all(|v| v.is_finite()))
        {
            return bad(format!("vertex {i} has a non-finite coordinate"));
        }
        if let Some(i) = self
            .uvs
            .iter()
            .position(|p| !p.coords.iter().all(|v| v.is_finite()))
        {
            return bad(format!("texture coordinate {i} is not finite"));
        }
        let (np, nt) = (self.positions.len() as u32, self.uvs.len() as u32);
        for (f, (t, u)) in self.triangles.iter().zip(&self.uv_triangles).enumerate() {
            if t.iter().any(|&i| i >= np) {
                return bad(format!("triangle {f} names vertex {t:?}, only {np} exist"));
            }
            if u.iter().any(|&i| i >= nt) {
                return bad(format!(
                    "triangle {f} names texture coordinate {u:?}, only {nt} exist"
                ));
            }
        }
        for b in &self.blendshapes {
            if b.offsets.len() != self.positions.len() {
                return Err(CoreError::BlendshapeTopology {
                    name: b.name.clone(),
                    message: format!(
                        "{} offsets for {} vertices",
                        b.offsets.len(),
                        self.positions.len()
                    ),
                });
            }
            if b.offsets.iter().any(|o| !o.iter().all(|v| v.is_finite())) {
                return Err(CoreError::BlendshapeTopology {
                    name: b.name.clone(),
                    message: "an offset is not finite".into(),
                });
            }
        }
        Ok(())
    }

    /// Adds a blendshape given as the target mesh of the same topology (offsets = target − base).
    ///
    /// # Errors
    /// [`CoreError::BlendshapeTopology`] when the vertex count or the faces differ.
    pub fn add_blendshape_from_target(&mut self, name: &str, target: &TriMesh) -> Result<()> {
        if target.positions.len() != self.positions.len() {
            return Err(CoreError::BlendshapeTopology {
                name: name.into(),
                message: format!(
                    "it has {} vertices, the base mesh {}",
                    target.positions.len(),
                    self.positions.len()
                ),
            });
        }
        if target.triangles != self.triangles {
            return Err(CoreError::BlendshapeTopology {
                name: name.into(),
                message:
                    "its faces differ from the base mesh's (same vertex order and faces needed)"
                        .into(),
            });
        }
        let offsets = target
            .positions
            .iter()
            .zip(&self.positions)
            .map(|(t, b)| t - b)
            .collect();
        self.add_blendshape(Blendshape {
            name: name.into(),
            offsets,
        })
    }

    /// Adds a blendshape given by its offsets.
    ///
    /// # Errors
    /// [`CoreError::BlendshapeTopology`] when the offset count differs or an offset is not finite.
    pub fn add_blendshape(&mut self, b: Blendshape) -> Result<()> {
        self.blendshapes.push(b);
        if let Err(e) = self.validate() {
            self.blendshapes.pop();
            return Err(e);
        }
        Ok(())
    }

    /// Number of triangles.
    #[must_use]
    pub fn num_triangles(&self) -> usize {
        self.triangles.len()
    }

    /// Number of vertices.
    #[must_use]
    pub fn num_vertices(&self) -> usize {
        self.positions.len()
    }

    /// Deformed positions `x = v + Σ_k λ_k b_k` (eq. 3) into `out` (resized).
    ///
    /// Weights beyond the number of blendshapes are ignored; missing ones count as 0.
    pub fn deformed_into(&self, weights: &[f64], out: &mut Vec<Point3<f64>>) {
        out.clear();
        out.extend_from_slice(&self.positions);
        for (b, &w) in self.blendshapes.iter().zip(weights) {
            if w == 0.0 {
                continue;
            }
            for (p, o) in out.iter_mut().zip(&b.offsets) {
                *p += o * w;
            }
        }
    }

    /// Deformed positions (allocating twin of [`TriMesh::deformed_into`]).
    #[must_use]
    pub fn deformed(&self, weights: &[f64]) -> Vec<Point3<f64>> {
        let mut out = Vec::new();
        self.deformed_into(weights, &mut out);
        out
    }

    /// The centre of the vertices' bounding box: the pivot of a [`crate::Pose`] rotation.
    #[must_use]
    pub fn centre(&self) -> Point3<f64> {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in &self.positions {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        Point3::from((lo + hi) * 0.5)
    }

    /// The bounding sphere of the base mesh: centred on [`TriMesh::centre`] (the pivot of a
    /// pose's rotation), with the largest distance of a vertex from it as radius.
    ///
    /// Blendshape offsets are not included: the sphere measures the mesh's size, the unit in
    /// which [`crate::render::View`] distances are given, and must not change with an
    /// expression. It scales with the mesh, whatever its world unit.
    #[must_use]
    pub fn bounding_sphere(&self) -> BoundingSphere {
        let centre = self.centre();
        let radius = self
            .positions
            .iter()
            .map(|p| (p - centre).norm())
            .fold(0.0f64, f64::max);
        BoundingSphere { centre, radius }
    }

    /// The radius of [`TriMesh::bounding_sphere`], in the mesh's world units.
    #[must_use]
    pub fn bounding_radius(&self) -> f64 {
        self.bounding_sphere().radius
    }

    /// Edges shared by exactly two triangles (interior edges), in a deterministic order.
    /// Boundary and non-manifold edges are left out.
    #[must_use]
    pub fn shared_edges(&self) -> Vec<SharedEdge> {
        // (edge key, triangle, UV indices of the key's two vertices), sorted by key: a
        // deterministic, allocation-light alternative to a hash map.
        let mut half: Vec<((u32, u32), u32, [u32; 2])> =
            Vec::with_capacity(3 * self.triangles.len());
        for (f, (t, u)) in self.triangles.iter().zip(&self.uv_triangles).enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let (ua, ub) = (u[k], u[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                let uvs = if a < b { [ua, ub] } else { [ub, ua] };
                half.push((key, f as u32, uvs));
            }
        }
        half.sort_unstable();
        let mut edges = Vec::new();
        let mut i = 0;
        while i < half.len() {
            let mut j = i + 1;
            while j < half.len() && half[j].0 == half[i].0 {
                j += 1;
            }
            if j - i == 2 {
                let (k, fa, ua) = half[i];
                let (_, fb, ub) = half[i + 1];
                edges.push(SharedEdge {
                    vertices: [k.0, k.1],
                    triangles: [fa, fb],
                    uv_a: ua,
                    uv_b: ub,
                });
            }
            i = j;
        }
        edges.sort_by_key(|e| (e.triangles, e.vertices));
        edges
    }

    /// Area-weighted outward normal of a triangle (not normalised; zero when degenerate).
    #[must_use]
    pub fn triangle_normal(positions: &[Point3<f64>], tri: [u32; 3]) -> Vector3<f64> {
        let a = positions[tri[0] as usize];
        let b = positions[tri[1] as usize];
        let c = positions[tri[2] as usize];
        (b - a).cross(&(c - a)) * 0.5
    }
}
