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

/// The mesh files of [`write_export`], in its folder.
pub const EXPORT_GLB: &str = "head.glb";

/// The OBJ of [`write_export`] (with `head.mtl` beside it).
pub const EXPORT_OBJ: &str = "head.obj";

/// The manifest of [`write_export`].
pub const EXPORT_MANIFEST: &str = "manifest.json";

/// Writes the whole engine export of a re-animation into `dir`: [`EXPORT_OBJ`] (+ `.mtl`)
/// showing the first output texture frame, [`EXPORT_GLB`] with that frame embedded and the
/// blendshapes as morph targets, and [`EXPORT_MANIFEST`] ([`Manifest`]) naming every output
/// texture frame by `texture_frames` (a pattern relative to `dir` with [`FRAME_PLACEHOLDER`]).
/// `weights` holds each output frame's blendshape weights in the mesh's order; a row shorter
/// than the mesh's blendshapes is padded with zeros (a shape nobody tracked stays at rest).
/// Returns the manifest written.
///
/// # Errors
/// [`Manifest::validate`]'s errors (e.g. one weight row per output frame, a row longer than
/// the mesh's blendshapes); PNG encoding and I/O errors.
pub fn write_export(
    dir: impl AsRef<Path>,
    mesh: &TriMesh,
    first_texture: &crate::image::Image,
    texture_frames: String,
    mut weights: Vec<Vec<f64>>,
    clips: Vec<ManifestClip>,
    schedule: crate::schedule::Schedule,
) -> Result<Manifest> {
    let dir = dir.as_ref();
    let morph_targets: Vec<String> = mesh.blendshapes.iter().map(|b| b.name.clone()).collect();
    for row in &mut weights {
        if row.len() < morph_targets.len() {
            row.resize(morph_targets.len(), 0.0);
        }
    }
    let manifest = Manifest::new(
        ManifestMesh {
            glb: EXPORT_GLB.into(),
            obj: EXPORT_OBJ.into(),
            morph_targets,
        },
        crate::image::width(&first_texture.view()),
        texture_frames,
        weights,
        clips,
        schedule,
    )?;
    let name = EXPORT_OBJ.trim_end_matches(".obj");
    save_obj_mtl(dir, name, mesh, &manifest.texture_frame(0))?;
    let png = crate::image::encode_png(first_texture, crate::image::BitDepth::Eight)?;
    save_glb(dir.join(EXPORT_GLB), mesh, Some(&png), name)?;
    manifest.save(dir.join(EXPORT_MANIFEST))?;
    Ok(manifest)
}

impl ManifestClip {
    /// The manifest's clips of a capture's `spans`, in order, the folder of clip `index`
    /// given by `folder(index, label)` (relative to the manifest's folder).
    #[must_use]
    pub fn from_spans(
        spans: &[crate::clip::ClipSpan],
        folder: impl Fn(usize, &crate::clip::Label) -> String,
    ) -> Vec<ManifestClip> {
        spans
            .iter()
            .enumerate()
            .map(|(index, s)| ManifestClip {
                index,
                label: s.label.clone(),
                first: s.first,
                last: s.last,
                folder: folder(index, &s.label),
            })
            .collect()
    }
}

/// The `format` of an export [`Manifest`].
pub const MANIFEST_FORMAT: &str = "facereanim-dynamic-texture";

/// The `version` of the export [`Manifest`] this library writes and reads.
///
/// Version 1 was the untyped manifest of earlier releases (`"format":
/// "facereanim-dynamic-texture/1"`, the jaw weight only); [`Manifest::load`] refuses it with
/// [`CoreError::UnsupportedVersion`].
pub const MANIFEST_VERSION: u32 = 2;

/// The placeholder of the output frame index in [`Manifest::texture_frames`].
pub const FRAME_PLACEHOLDER: &str = "{frame:06}";

/// The mesh files of an export, relative to the manifest's folder.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ManifestMesh {
    /// The glTF binary ([`save_glb`]), with the blendshapes as morph targets.
    pub glb: String,
    /// The OBJ ([`save_obj_mtl`]).
    pub obj: String,
    /// The names of the morph targets (the mesh's blendshapes), in the order of the weights
    /// of [`Manifest::weights`] and of the glTF's targets.
    pub morph_targets: Vec<String>,
}

/// A clip of the capture whose texture frames an export plays.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ManifestClip {
    /// Index of the clip (the `clip` of the schedule's frame references).
    pub index: usize,
    /// Its expression label.
    pub label: crate::clip::Label,
    /// First source frame of the capture, inclusive.
    pub first: usize,
    /// Last source frame of the capture, inclusive.
    pub last: usize,
    /// The folder of its texture frames, relative to the manifest's folder.
    pub folder: String,
}

/// What a game engine needs to play an exported re-animation: the mesh files, the output
/// texture frames, the blendshape (morph-target) weights of every output frame, the clips and
/// the schedule they were played by. Typed and versioned ([`MANIFEST_FORMAT`],
/// [`MANIFEST_VERSION`]); written by [`Manifest::save`] as `manifest.json`.
///
/// ```
/// use facecore::export::{Manifest, ManifestMesh};
/// use facecore::Schedule;
/// let schedule = Schedule { fps: 30.0, clips: vec![], frames: vec![], transitions: vec![] };
/// let m = Manifest::new(
///     ManifestMesh { glb: "head.glb".into(), obj: "head.obj".into(), morph_targets: vec!["jaw".into()] },
///     256, "../frames/textures/{frame:06}.png".into(), vec![], vec![], schedule,
/// )?;
/// let dir = tempfile::tempdir()?;
/// m.save(dir.path().join("manifest.json"))?;
/// assert_eq!(Manifest::load(dir.path().join("manifest.json"))?, m);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// Always [`MANIFEST_VERSION`].
    pub version: u32,
    /// The mesh files and morph-target names.
    pub mesh: ManifestMesh,
    /// Output frame rate, frames per second (the schedule's).
    pub fps: f64,
    /// Number of output frames.
    pub frames: usize,
    /// Width and height of the (square) texture frames, texels.
    pub texture_size: usize,
    /// The path of output texture frame `k`, relative to the manifest's folder, with
    /// [`FRAME_PLACEHOLDER`] standing for `k` written with six digits
    /// (see [`Manifest::texture_frame`]).
    pub texture_frames: String,
    /// Per output frame, the weight of every morph target, in the order of
    /// [`ManifestMesh::morph_targets`].
    pub weights: Vec<Vec<f64>>,
    /// The clips of the capture.
    pub clips: Vec<ManifestClip>,
    /// The playback schedule (facegraph's output), one recipe per output frame.
    pub schedule: crate::schedule::Schedule,
}

impl Manifest {
    /// A manifest of the current format and version; the frame rate and frame count are the
    /// schedule's.
    ///
    /// # Errors
    /// As [`Manifest::validate`].
    pub fn new(
        mesh: ManifestMesh,
        texture_size: usize,
        texture_frames: String,
        weights: Vec<Vec<f64>>,
        clips: Vec<ManifestClip>,
        schedule: crate::schedule::Schedule,
    ) -> Result<Self> {
        let m = Manifest {
            format: MANIFEST_FORMAT.into(),
            version: MANIFEST_VERSION,
            mesh,
            fps: schedule.fps,
            frames: schedule.len(),
            texture_size,
            texture_frames,
            weights,
            clips,
            schedule,
        };
        m.validate()?;
        Ok(m)
    }

    /// Checks that the parts agree: the format and version, a positive frame rate, one weight
    /// row per output frame and one weight per morph target (all finite), one schedule recipe
    /// per frame, the frame placeholder in the texture pattern, clips numbered in order with
    /// `first ≤ last`.
    ///
    /// # Errors
    /// [`CoreError::UnsupportedVersion`] for another format or version;
    /// [`CoreError::InvalidParameter`] (`manifest`) saying which part disagrees.
    pub fn validate(&self) -> Result<()> {
        check_format(Path::new("<manifest>"), &self.format, self.version)?;
        let bad = |message: String| {
            Err(CoreError::InvalidParameter {
                name: "manifest",
                message,
            })
        };
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return bad(format!("fps {} must be positive", self.fps));
        }
        if self.schedule.len() != self.frames || self.weights.len() != self.frames {
            return bad(format!(
                "{} frames, but {} schedule recipes and {} weight rows",
                self.frames,
                self.schedule.len(),
                self.weights.len()
            ));
        }
        let n = self.mesh.morph_targets.len();
        if let Some((k, row)) = self
            .weights
            .iter()
            .enumerate()
            .find(|(_, row)| row.len() != n || row.iter().any(|w| !w.is_finite()))
        {
            return bad(format!(
                "frame {k} has weights {row:?}; {n} finite weights (one per morph target) are needed"
            ));
        }
        if !self.texture_frames.contains(FRAME_PLACEHOLDER) {
            return bad(format!(
                "texture frame pattern '{}' lacks the placeholder {FRAME_PLACEHOLDER}",
                self.texture_frames
            ));
        }
        if self.texture_size == 0 {
            return bad("texture size 0".into());
        }
        if let Some((i, c)) = self
            .clips
            .iter()
            .enumerate()
            .find(|(i, c)| c.index != *i || c.first > c.last)
        {
            return bad(format!(
                "clip entry {i} has index {} and frames {}–{}; clips are numbered 0, 1, … in \
                 order with first ≤ last",
                c.index, c.first, c.last
            ));
        }
        Ok(())
    }

    /// The path of output texture frame `k`, relative to the manifest's folder.
    #[must_use]
    pub fn texture_frame(&self, k: usize) -> String {
        self.texture_frames
            .replace(FRAME_PLACEHOLDER, &format!("{k:06}"))
    }

    /// Writes the manifest as pretty-printed JSON, atomically (validated first, so a
    /// manifest that does not agree with itself is never written).
    ///
    /// # Errors
    /// As [`Manifest::validate`]; [`CoreError::Io`] when the file cannot be written.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        self.validate()?;
        let bytes = serde_json::to_vec_pretty(self).map_err(|source| CoreError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        write_atomic(path, &bytes)
    }

    /// Reads a manifest, checking its format and version before its fields, then
    /// [`Manifest::validate`].
    ///
    /// # Errors
    /// [`CoreError::Io`] when it cannot be read; [`CoreError::UnsupportedVersion`] for another
    /// format or version; [`CoreError::Json`] for malformed JSON or missing fields; as
    /// [`Manifest::validate`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read(path).map_err(|e| CoreError::io(path, e))?;
        let json_err = |source| CoreError::Json {
            path: path.to_path_buf(),
            source,
        };
        let value: serde_json::Value = serde_json::from_slice(&text).map_err(json_err)?;
        let format = value
            .get("format")
            .and_then(serde_json::Value::as_str)
            .unwrap_or("<none>");
        let version = value.get("version").and_then(serde_json::Value::as_u64);
        match version.and_then(|v| u32::try_from(v).ok()) {
            Some(v) => check_format(path, format, v)?,
            None => {
                return Err(CoreError::UnsupportedVersion {
                    path: path.to_path_buf(),
                    found: format!("{format} without a version"),
                    expected: format!("{MANIFEST_FORMAT} version {MANIFEST_VERSION}"),
                });
            }
        }
        let m: Manifest = serde_json::from_value(value).map_err(json_err)?;
        m.validate()?;
        Ok(m)
    }
}

fn check_format(path: &Path, format: &str, version: u32) -> Result<()> {
    if format == MANIFEST_FORMAT && version == MANIFEST_VERSION {
        return Ok(());
    }
    Err(CoreError::UnsupportedVersion {
        path: path.to_path_buf(),
        found: format!("{format} version {version}"),
        expected: format!("{MANIFEST_FORMAT} version {MANIFEST_VERSION}"),
    })
}
