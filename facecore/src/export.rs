//! Export for game engines and editing tools: glTF 2.0 binary (`.glb`) and OBJ + MTL.
//!
//! The glTF file holds the proxy mesh (vertices split at UV seams, as glTF has one index per
//! vertex), its blendshapes as morph targets (the jaw of eq. 3, weight 0 = closed), per-vertex
//! normals, and optionally the texture embedded as PNG. A dynamic texture is played by swapping
//! the material's base-colour image every frame (see the README, "Use it in a game engine").
//! glTF's UV origin is the top-left, so `v` is flipped on export; positions stay in the units and
//! axes of `mesh.obj`.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Point3, Vector3};
use serde_json::json;

use crate::error::{CoreError, Result};
use crate::image::write_atomic;
use crate::mesh::TriMesh;
use crate::obj::format_obj;

/// Vertices of `mesh` split at UV seams: `(position index, uv index)` per glTF vertex, and the
/// triangle list over them.
#[must_use]
pub fn split_vertices(mesh: &TriMesh) -> (Vec<(u32, u32)>, Vec<[u32; 3]>) {
    let mut map: HashMap<(u32, u32), u32> = HashMap::new();
    let mut verts = Vec::new();
    let mut tris = Vec::with_capacity(mesh.triangles.len());
    for (t, u) in mesh.triangles.iter().zip(&mesh.uv_triangles) {
        let mut out = [0u32; 3];
        for k in 0..3 {
            let key = (t[k], u[k]);
            out[k] = *map.entry(key).or_insert_with(|| {
                verts.push(key);
                (verts.len() - 1) as u32
            });
        }
        tris.push(out);
    }
    (verts, tris)
}

/// Area-weighted vertex normals of positions `pos` over `mesh`'s triangles.
#[must_use]
pub fn vertex_normals(mesh: &TriMesh, pos: &[Point3<f64>]) -> Vec<Vector3<f64>> {
    let mut n = vec![Vector3::zeros(); pos.len()];
    for t in &mesh.triangles {
        let fnorm = TriMesh::triangle_normal(pos, *t);
        for &i in t {
            n[i as usize] += fnorm;
        }
    }
    n.into_iter()
        .map(|v| v.try_normalize(1e-20).unwrap_or_else(Vector3::z))
        .collect()
}

fn push_f32s(bin: &mut Vec<u8>, vals: impl IntoIterator<Item = f32>) {
    for v in vals {
        bin.extend_from_slice(&v.to_le_bytes());
    }
}

fn pad4(bin: &mut Vec<u8>, byte: u8) {
    while bin.len() % 4 != 0 {
        bin.push(byte);
    }
}

/// The bytes of a `.glb` holding `mesh` (with its blendshapes as morph targets) and, when
/// given, `texture_png` embedded as the base-colour texture.
///
/// # Errors
/// [`CoreError::InvalidMesh`] when the mesh is invalid.
pub fn glb_bytes(mesh: &TriMesh, texture_png: Option<&[u8]>, name: &str) -> Result<Vec<u8>> {
    mesh.validate()?;
    let (verts, tris) = split_vertices(mesh);
    let normals = vertex_normals(mesh, &mesh.positions);
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut add_vec3 = |bin: &mut Vec<u8>,
                        data: Vec<[f32; 3]>,
                        views: &mut Vec<serde_json::Value>,
                        with_bounds: bool| {
        let offset = bin.len();
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in &data {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        push_f32s(bin, data.iter().flatten().copied());
        views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": bin.len() - offset, "target": 34962}));
        let mut acc = json!({"bufferView": views.len() - 1, "componentType": 5126, "count": data.len(), "type": "VEC3"});
        if with_bounds {
            acc["min"] = json!(lo);
            acc["max"] = json!(hi);
        }
        accessors.push(acc);
        accessors.len() - 1
    };
    let positions: Vec<[f32; 3]> = verts
        .iter()
        .map(|&(p, _)| {
            let q = mesh.positions[p as usize];
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    let pos_acc = add_vec3(&mut bin, positions, &mut views, true);
    let nrm: Vec<[f32; 3]> = verts
        .iter()
        .map(|&(p, _)| {
            let n = normals[p as usize];
            [n.x as f32, n.y as f32, n.z as f32]
        })
        .collect();
    let nrm_acc = add_vec3(&mut bin, nrm, &mut views, false);
    let mut targets = Vec::new();
    for b in &mesh.blendshapes {
        let d: Vec<[f32; 3]> = verts
            .iter()
            .map(|&(p, _)| {
                let o = b.offsets[p as usize];
                [o.x as f32, o.y as f32, o.z as f32]
            })
            .collect();
        let acc = add_vec3(&mut bin, d, &mut views, true);
        targets.push(json!({"POSITION": acc}));
    }
    // UVs (v flipped: glTF's origin is top-left).
    let offset = bin.len();
    push_f32s(
        &mut bin,
        verts.iter().flat_map(|&(_, u)| {
            let t = mesh.uvs[u as usize];
            [t.x as f32, (1.0 - t.y) as f32]
        }),
    );
    views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": bin.len() - offset, "target": 34962}));
    accessors.push(json!({"bufferView": views.len() - 1, "componentType": 5126, "count": verts.len(), "type": "VEC2"}));
    let uv_acc = accessors.len() - 1;
    // Indices.
    let offset = bin.len();
    for t in &tris {
        for &i in t {
            bin.extend_from_slice(&i.to_le_bytes());
        }
    }
    views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": bin.len() - offset, "target": 34963}));
    accessors.push(json!({"bufferView": views.len() - 1, "componentType": 5125, "count": 3 * tris.len(), "type": "SCALAR"}));
    let idx_acc = accessors.len() - 1;
    let mut primitive = json!({
        "attributes": {"POSITION": pos_acc, "NORMAL": nrm_acc, "TEXCOORD_0": uv_acc},
        "indices": idx_acc, "material": 0, "mode": 4
    });
    if !targets.is_empty() {
        primitive["targets"] = json!(targets);
    }
    let mut mesh_json = json!({"name": name, "primitives": [primitive]});
    if !mesh.blendshapes.is_empty() {
        mesh_json["weights"] = json!(vec![0.0; mesh.blendshapes.len()]);
        mesh_json["extras"] = json!({"targetNames": mesh.blendshapes.iter().map(|b| b.name.clone()).collect::<Vec<_>>()});
    }
    let mut material = json!({"name": format!("{name}_material"),
        "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 1.0}, "doubleSided": false});
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": "facecore"},
        "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"name": name, "mesh": 0}],
        "meshes": [mesh_json],
    });
    if let Some(png) = texture_png {
        pad4(&mut bin, 0);
        let offset = bin.len();
        bin.extend_from_slice(png);
        views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": png.len()}));
        doc["images"] = json!([{"bufferView": views.len() - 1, "mimeType": "image/png"}]);
        doc["samplers"] =
            json!([{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}]);
        doc["textures"] = json!([{"source": 0, "sampler": 0}]);
        material["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": 0, "texCoord": 0});
    }
    pad4(&mut bin, 0);
    doc["materials"] = json!([material]);
    doc["bufferViews"] = json!(views);
    doc["accessors"] = json!(accessors);
    doc["buffers"] = json!([{"byteLength": bin.len()}]);
    let mut js = serde_json::to_vec(&doc).map_err(|source| CoreError::Json {
        path: "<glb>".into(),
        source,
    })?;
    pad4(&mut js, b' ');
    let total = 12 + 8 + js.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&js);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    Ok(out)
}

/// Writes a `.glb` (see [`glb_bytes`]) atomically.
///
/// # Errors
/// As [`glb_bytes`]; I/O errors.
pub fn save_glb(
    path: impl AsRef<Path>,
    mesh: &TriMesh,
    texture_png: Option<&[u8]>,
    name: &str,
) -> Result<()> {
    write_atomic(path, &glb_bytes(mesh, texture_png, name)?)
}

/// Writes `DIR/<name>.obj` and `DIR/<name>.mtl` whose material shows `texture_file` (a path
/// relative to `DIR`, e.g. `textures/000000.png`).
///
/// # Errors
/// I/O errors.
pub fn save_obj_mtl(
    dir: impl AsRef<Path>,
    name: &str,
    mesh: &TriMesh,
    texture_file: &str,
) -> Result<()> {
    let dir = dir.as_ref();
    std::fs::create_dir_all(dir).map_err(|e| CoreError::io(dir, e))?;
    let mtl_name = format!("{name}.mtl");
    let mtl = format!(
        "# written by facecore\nnewmtl {name}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {texture_file}\n"
    );
    write_atomic(dir.join(&mtl_name), mtl.as_bytes())?;
    let obj = format_obj(mesh, &mesh.positions, Some((&mtl_name, name)));
    write_atomic(dir.join(format!("{name}.obj")), obj.as_bytes())
}
