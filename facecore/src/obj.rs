//! Wavefront OBJ reading and writing that keeps the file's vertex order.
//!
//! Vertex `i` of the loaded [`TriMesh`] is the file's `i`-th `v` line and UV `j` its `j`-th `vt`
//! line, because fiducial points and blendshapes name file vertices (general-purpose loaders such
//! as `tobj` renumber vertices by first use, which breaks that). Faces may index positions and
//! UVs differently (`f 89/1 81/41 96/432`), one position may have several UVs (UV seams),
//! polygons are triangulated as fans, negative (relative) indices are resolved, normals and
//! groups, materials and smoothing lines are ignored.

use std::path::Path;

use nalgebra::{Point2, Point3};

use crate::error::{CoreError, Result};
use crate::image::write_atomic;
use crate::mesh::TriMesh;

/// Largest magnitude of a vertex or UV coordinate. Beyond it squared distances overflow and
/// the rasterizer's and solvers' arithmetic loses every digit (a head in any unit from
/// micrometres to kilometres stays far below).
pub const MAX_COORDINATE: f64 = 1e9;

/// Parses OBJ text (`path` only names the source in errors). A leading UTF-8 byte-order mark is
/// skipped.
///
/// # Errors
/// [`CoreError::Obj`] with the line for a malformed number, a non-finite coordinate or one
/// beyond [`MAX_COORDINATE`], an index
/// out of range, a face with fewer than 3 corners or without texture indices, and for a file
/// with no vertices, faces or UVs.
pub fn parse_obj(text: &str, path: &Path) -> Result<TriMesh> {
    let err = |line: usize, message: String| CoreError::Obj {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    let mut triangles = Vec::new();
    let mut uv_triangles = Vec::new();
    let mut corners: Vec<(u32, u32)> = Vec::with_capacity(8);
    for (i, raw) in crate::clip::strip_bom(text).lines().enumerate() {
        let line = i + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        let mut it = content.split_whitespace();
        let Some(tag) = it.next() else { continue };
        match tag {
            "v" | "vt" => {
                let need = if tag == "v" { 3 } else { 2 };
                let mut vals = [0.0f64; 3];
                for (k, v) in vals.iter_mut().take(need).enumerate() {
                    let s = it.next().ok_or_else(|| {
                        err(line, format!("'{tag}' needs {need} numbers, found {k}"))
                    })?;
                    let x: f64 = s
                        .parse()
                        .map_err(|_| err(line, format!("'{s}' is not a number")))?;
                    if !x.is_finite() {
                        return Err(err(line, format!("coordinate '{s}' is not finite")));
                    }
                    if x.abs() > MAX_COORDINATE {
                        return Err(err(
                            line,
                            format!(
                                "coordinate {s} is beyond ±{MAX_COORDINATE:e}: the file is corrupt or in absurd units"
                            ),
                        ));
                    }
                    *v = x;
                }
                if tag == "v" {
                    positions.push(Point3::new(vals[0], vals[1], vals[2]));
                } else {
                    uvs.push(Point2::new(vals[0], vals[1]));
                }
            }
            "f" => {
                corners.clear();
                for corner in it {
                    let mut parts = corner.split('/');
                    let resolve = |s: &str, count: usize, what: &str| -> Result<u32> {
                        let idx: i64 = s.parse().map_err(|_| {
                            err(line, format!("{what} index '{s}' is not an integer"))
                        })?;
                        let r = if idx > 0 {
                            idx - 1
                        } else if idx < 0 {
                            count as i64 + idx
                        } else {
                            return Err(err(
                                line,
                                format!("{what} index 0 (OBJ indices start at 1)"),
                            ));
                        };
                        if r < 0 || r >= count as i64 {
                            return Err(err(
                                line,
                                format!("{what} index {idx} out of range: {count} defined so far"),
                            ));
                        }
                        Ok(r as u32)
                    };
                    let vs = parts.next().unwrap_or("");
                    let v = resolve(vs, positions.len(), "vertex")?;
                    let ts = parts.next().unwrap_or("");
                    if ts.is_empty() {
                        return Err(err(
                            line,
                            format!(
                                "face corner '{corner}' has no texture index; faces need v/vt (the mesh must have UVs)"
                            ),
                        ));
                    }
                    let t = resolve(ts, uvs.len(), "texture coordinate")?;
                    corners.push((v, t));
                }
                if corners.len() < 3 {
                    return Err(err(
                        line,
                        format!("a face needs at least 3 corners, found {}", corners.len()),
                    ));
                }
                for k in 1..corners.len() - 1 {
                    triangles.push([corners[0].0, corners[k].0, corners[k + 1].0]);
                    uv_triangles.push([corners[0].1, corners[k].1, corners[k + 1].1]);
                }
            }
            _ => {}
        }
    }
    if positions.is_empty() {
        return Err(err(0, "no vertices ('v' lines)".into()));
    }
    if triangles.is_empty() {
        return Err(err(0, "no faces ('f' lines)".into()));
    }
    if uvs.is_empty() {
        return Err(err(
            0,
            "no texture coordinates ('vt' lines): unwrap the mesh to UVs first".into(),
        ));
    }
    TriMesh::new(positions, uvs, triangles, uv_triangles)
}

/// Smallest total UV area (in the unit square) of a usable mesh: below it a 1024² texture would
/// get fewer than about a hundred texels.
pub const MIN_UV_AREA: f64 = 1e-4;

/// Checks that the mesh's UVs give it a texture: the triangles' total UV area, clipped to the
/// unit square, is at least [`MIN_UV_AREA`] (all UVs on one point or a line, or all outside
/// `[0, 1]²`, are refused).
///
/// # Errors
/// [`CoreError::InvalidMesh`] saying what is degenerate.
pub fn check_uv_layout(mesh: &TriMesh) -> Result<()> {
    let mut area = 0.0;
    for t in &mesh.uv_triangles {
        let [a, b, c] = t.map(|i| {
            let p = mesh.uvs[i as usize];
            Point2::new(p.x.clamp(0.0, 1.0), p.y.clamp(0.0, 1.0))
        });
        area += 0.5 * ((b - a).perp(&(c - a))).abs();
    }
    if area.is_finite() && area >= MIN_UV_AREA {
        return Ok(());
    }
    Err(CoreError::InvalidMesh {
        message: format!(
            "the UV triangles cover {area:.2e} of the texture square (at least {MIN_UV_AREA:e} needed): \
             the UVs are degenerate (one point, a line) or outside [0, 1]²; unwrap the mesh again"
        ),
    })
}

/// Reads an OBJ file (see [`parse_obj`]).
///
/// # Errors
/// [`CoreError::Io`] when the file cannot be read; as [`parse_obj`].
pub fn load_obj(path: impl AsRef<Path>) -> Result<TriMesh> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| CoreError::io(path, e))?;
    parse_obj(&text, path)
}

/// Reads a base mesh and adds each `(name, path)` blendshape target (same topology).
///
/// # Errors
/// As [`load_obj`], and [`CoreError::BlendshapeTopology`] for a target of another topology.
pub fn load_obj_with_blendshapes(
    path: impl AsRef<Path>,
    targets: &[(&str, &Path)],
) -> Result<TriMesh> {
    let mut mesh = load_obj(path)?;
    for (name, p) in targets {
        let target = load_obj(p)?;
        mesh.add_blendshape_from_target(name, &target)?;
    }
    Ok(mesh)
}

/// OBJ text of `mesh` with vertex positions `positions` (e.g. a blendshape target) and an
/// optional `mtllib`/`usemtl` material reference. Positions and UVs keep their order, so the
/// file reads back to the same mesh.
///
/// # Panics
/// When `positions` has another length than the mesh's vertices.
#[must_use]
pub fn format_obj(
    mesh: &TriMesh,
    positions: &[Point3<f64>],
    material: Option<(&str, &str)>,
) -> String {
    use std::fmt::Write;
    assert_eq!(
        positions.len(),
        mesh.positions.len(),
        "one position per vertex"
    );
    let mut s =
        String::with_capacity(64 * (positions.len() + mesh.uvs.len() + mesh.triangles.len()));
    s.push_str("# written by facecore\n");
    if let Some((lib, _)) = material {
        let _ = writeln!(s, "mtllib {lib}");
    }
    for p in positions {
        let _ = writeln!(s, "v {} {} {}", p.x, p.y, p.z);
    }
    for t in &mesh.uvs {
        let _ = writeln!(s, "vt {} {}", t.x, t.y);
    }
    if let Some((_, mtl)) = material {
        let _ = writeln!(s, "usemtl {mtl}");
    }
    for (f, u) in mesh.triangles.iter().zip(&mesh.uv_triangles) {
        let _ = writeln!(
            s,
            "f {}/{} {}/{} {}/{}",
            f[0] + 1,
            u[0] + 1,
            f[1] + 1,
            u[1] + 1,
            f[2] + 1,
            u[2] + 1
        );
    }
    s
}

/// Writes `mesh` (its base positions) as OBJ, atomically.
///
/// # Errors
/// [`CoreError::Io`] when the file cannot be written.
pub fn save_obj(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<()> {
    write_atomic(path, format_obj(mesh, &mesh.positions, None).as_bytes())
}

/// Writes the target mesh of blendshape `k` at weight 1 (`v + b_k`) as OBJ, atomically.
///
/// # Errors
/// [`CoreError::InvalidParameter`] when `k` is out of range; I/O errors.
pub fn save_blendshape_obj(path: impl AsRef<Path>, mesh: &TriMesh, k: usize) -> Result<()> {
    let Some(b) = mesh.blendshapes.get(k) else {
        return Err(CoreError::InvalidParameter {
            name: "blendshape",
            message: format!("index {k}, the mesh has {}", mesh.blendshapes.len()),
        });
    };
    let target: Vec<Point3<f64>> = mesh
        .positions
        .iter()
        .zip(&b.offsets)
        .map(|(p, o)| p + o)
        .collect();
    write_atomic(path, format_obj(mesh, &target, None).as_bytes())
}
