//! The `.glb` export read back by an independent glTF loader (the `gltf` crate).

use facecore::TriMesh;
use facecore::export::{glb_bytes, save_obj_mtl, split_vertices};
use facecore::image::{BitDepth, encode_png};
use facecore::obj::load_obj;
use nalgebra::{Point2, Point3};
use ndarray::Array3;

/// A quad of two triangles whose second triangle has its own UVs (one UV seam along 0–2).
fn seam_mesh() -> TriMesh {
    let mut m = TriMesh::new(
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ],
        vec![
            Point2::new(0.0, 0.0),
            Point2::new(0.5, 0.0),
            Point2::new(0.5, 1.0),
            Point2::new(0.6, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.6, 1.0),
        ],
        vec![[0, 1, 2], [0, 2, 3]],
        vec![[0, 1, 2], [3, 4, 5]],
    )
    .expect("mesh");
    let mut jaw = m.clone();
    jaw.positions[0].y -= 0.25;
    m.add_blendshape_from_target("jaw", &jaw).expect("jaw");
    m
}

#[test]
fn glb_is_read_by_an_independent_loader() {
    let mesh = seam_mesh();
    let tex = Array3::from_elem((4, 4, 3), 0.5f32);
    let png = encode_png(&tex, BitDepth::Eight).expect("png");
    let bytes = glb_bytes(&mesh, Some(&png), "head").expect("glb");
    let gltf = gltf::Gltf::from_slice(&bytes).expect("a valid glTF 2.0 binary");
    let blob = gltf.blob.clone().expect("BIN chunk");
    let m = gltf.meshes().next().expect("one mesh");
    let prim = m.primitives().next().expect("one primitive");
    let reader = prim.reader(|_| Some(&blob[..]));
    let pos: Vec<[f32; 3]> = reader.read_positions().expect("positions").collect();
    let (verts, _) = split_vertices(&mesh);
    assert_eq!(pos.len(), verts.len());
    assert_eq!(
        pos.len(),
        6,
        "the UV seam splits the shared edge's two vertices"
    );
    let uvs: Vec<[f32; 2]> = reader.read_tex_coords(0).expect("uvs").into_f32().collect();
    // glTF's v is flipped: OBJ v = 0 becomes 1.
    for ((p, u), t) in pos.iter().zip(&uvs).zip(&verts) {
        let q = mesh.positions[t.0 as usize];
        assert!((f64::from(p[0]) - q.x).abs() < 1e-6 && (f64::from(p[1]) - q.y).abs() < 1e-6);
        let w = mesh.uvs[t.1 as usize];
        assert!((f64::from(u[1]) - (1.0 - w.y)).abs() < 1e-6);
    }
    let idx: Vec<u32> = reader.read_indices().expect("indices").into_u32().collect();
    assert_eq!(idx.len(), 6);
    let targets: Vec<_> = reader.read_morph_targets().collect();
    assert_eq!(targets.len(), 1, "the jaw is a morph target");
    let jaw: Vec<[f32; 3]> = targets[0].0.clone().expect("position offsets").collect();
    let moved = jaw.iter().filter(|d| d[1] < -0.2).count();
    assert_eq!(
        moved, 2,
        "vertex 0 appears twice (seam) and is the only one moved"
    );
    assert!(gltf.images().next().is_some(), "texture embedded");
}

#[test]
fn obj_mtl_export_reads_back() {
    let dir = tempfile::tempdir().expect("tmp");
    let mesh = seam_mesh();
    save_obj_mtl(dir.path(), "head", &mesh, "textures/000000.png").expect("export");
    let back = load_obj(dir.path().join("head.obj")).expect("read back");
    assert_eq!(back.positions, mesh.positions);
    assert_eq!(back.uv_triangles, mesh.uv_triangles);
    let mtl = std::fs::read_to_string(dir.path().join("head.mtl")).expect("mtl");
    assert!(mtl.contains("map_Kd textures/000000.png"));
}
