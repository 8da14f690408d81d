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

/// A schedule of two clips with a two-frame transition between them, by hand.
fn two_clip_schedule() -> facecore::Schedule {
    use facecore::schedule::{FrameRecipe, FrameRef, ScheduledClip, Transition, TransitionStep};
    use facecore::{Label, Schedule};
    let at = |clip, frame| FrameRef { clip, frame };
    let plain = |clip, frame| FrameRecipe {
        primary: at(clip, frame),
        transition: None,
    };
    let step = |s: usize| FrameRecipe {
        primary: at(0, 2 + s),
        transition: Some(TransitionStep {
            transition_index: 0,
            incoming: at(1, s),
            step: s,
            len: 2,
            warp_progress: 0.25 + 0.5 * s as f64,
            dissolve_progress: 0.25 + 0.5 * s as f64,
        }),
    };
    Schedule {
        fps: 59.0,
        clips: vec![
            ScheduledClip {
                label: Label::new("neutral").expect("label"),
                frames: 4,
                name: "neutral".into(),
            },
            ScheduledClip {
                label: Label::new("smile").expect("label"),
                frames: 3,
                name: "smile".into(),
            },
        ],
        frames: vec![plain(0, 0), plain(0, 1), step(0), step(1), plain(1, 2)],
        transitions: vec![Transition {
            from: at(0, 3),
            to: at(1, 0),
            start: 2,
            len: 2,
            shortened: false,
        }],
    }
}

fn manifest() -> facecore::export::Manifest {
    use facecore::export::{Manifest, ManifestClip, ManifestMesh};
    let schedule = two_clip_schedule();
    let weights = (0..schedule.len())
        .map(|k| vec![0.1 * k as f64, -0.05 * k as f64])
        .collect();
    let clips = [("neutral", 0, 3), ("smile", 4, 6)]
        .iter()
        .enumerate()
        .map(|(index, &(label, first, last))| ManifestClip {
            index,
            label: facecore::Label::new(label).expect("label"),
            first,
            last,
            folder: format!("../textures/{index:02}_{label}"),
        })
        .collect();
    Manifest::new(
        ManifestMesh {
            glb: "head.glb".into(),
            obj: "head.obj".into(),
            morph_targets: vec!["jaw".into(), "brow".into()],
        },
        128,
        "../frames/textures/{frame:06}.png".into(),
        weights,
        clips,
        schedule,
    )
    .expect("manifest")
}

#[test]
fn manifest_reads_back_and_refuses_other_versions() {
    use facecore::CoreError;
    use facecore::export::Manifest;
    let dir = tempfile::tempdir().expect("tmp");
    let m = manifest();
    assert_eq!((m.frames, m.fps), (5, 59.0));
    assert_eq!(m.texture_frame(3), "../frames/textures/000003.png");
    let path = dir.path().join("manifest.json");
    m.save(&path).expect("save");
    let back = Manifest::load(&path).expect("load");
    assert_eq!(back, m);
    // Every morph target's weight of every frame survives, not only the jaw's.
    assert_eq!(back.weights[4], vec![0.4, -0.2]);

    // The untyped manifest of earlier releases, and a future version: refused by version.
    let legacy = dir.path().join("legacy.json");
    std::fs::write(
        &legacy,
        r#"{"format": "facereanim-dynamic-texture/1", "fps": 30, "frames": 0, "jaw": []}"#,
    )
    .expect("write");
    assert!(matches!(
        Manifest::load(&legacy),
        Err(CoreError::UnsupportedVersion { .. })
    ));
    let mut future: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).expect("read")).expect("json");
    future["version"] = serde_json::json!(3);
    let future_path = dir.path().join("future.json");
    std::fs::write(&future_path, future.to_string()).expect("write");
    assert!(matches!(
        Manifest::load(&future_path),
        Err(CoreError::UnsupportedVersion { .. })
    ));

    // A manifest that disagrees with itself is neither written nor read.
    let mut short = m.clone();
    short.weights[1].pop();
    let short_path = dir.path().join("short.json");
    assert!(matches!(
        short.save(&short_path),
        Err(CoreError::InvalidParameter {
            name: "manifest",
            ..
        })
    ));
    assert!(!short_path.exists());
    std::fs::write(&short_path, serde_json::to_vec(&short).expect("json")).expect("write");
    assert!(Manifest::load(&short_path).is_err());
}

/// The whole engine export: the three files, the manifest's weights padded to the mesh's
/// blendshapes, the OBJ's material naming the first output frame, the clips from the spans.
#[test]
fn write_export_writes_obj_glb_and_manifest_that_agree() {
    use facecore::clip::ClipSpan;
    use facecore::export::{EXPORT_GLB, EXPORT_MANIFEST, Manifest, ManifestClip, write_export};
    let dir = tempfile::tempdir().expect("tmp");
    let mesh = seam_mesh();
    let schedule = two_clip_schedule();
    let label = |s: &str| facecore::Label::new(s).expect("label");
    let spans = [
        ClipSpan::new(label("neutral"), 0, 3).expect("span"),
        ClipSpan::new(label("smile"), 4, 6).expect("span"),
    ];
    let clips = ManifestClip::from_spans(&spans, |i, l| format!("../textures/{i:02}_{l}"));
    assert_eq!(clips[1].folder, "../textures/01_smile");
    assert_eq!((clips[1].first, clips[1].last), (4, 6));
    // Rows with no weight at all: the jaw is padded with 0, at rest.
    let weights = vec![Vec::new(); schedule.len()];
    let tex = Array3::from_elem((8, 8, 3), 0.25f32);
    let m = write_export(
        dir.path(),
        &mesh,
        &tex,
        "frames/{frame:06}.png".into(),
        weights,
        clips,
        schedule,
    )
    .expect("export");
    assert_eq!(m.texture_size, 8);
    assert_eq!(m.mesh.morph_targets, vec!["jaw".to_string()]);
    assert!(m.weights.iter().all(|w| w == &vec![0.0]));
    assert_eq!(
        Manifest::load(dir.path().join(EXPORT_MANIFEST)).expect("load"),
        m
    );
    let mtl = std::fs::read_to_string(dir.path().join("head.mtl")).expect("mtl");
    assert!(mtl.contains("map_Kd frames/000000.png"), "{mtl}");
    let glb = std::fs::read(dir.path().join(EXPORT_GLB)).expect("glb");
    assert!(gltf::Gltf::from_slice(&glb).is_ok());

    // A weight row longer than the mesh's blendshapes is refused, and nothing is written.
    let other = tempfile::tempdir().expect("tmp");
    let too_long = vec![vec![0.0, 1.0]; m.frames];
    assert!(
        write_export(
            other.path(),
            &mesh,
            &tex,
            "frames/{frame:06}.png".into(),
            too_long,
            Vec::new(),
            m.schedule.clone(),
        )
        .is_err()
    );
    assert_eq!(std::fs::read_dir(other.path()).expect("dir").count(), 0);
}

/// A transition step is written as `transition_index`; schedules written before, which called
/// it `transition`, still read.
#[test]
fn a_schedule_with_the_earlier_field_name_reads() {
    let schedule = two_clip_schedule();
    let json = serde_json::to_string(&schedule).expect("json");
    assert!(json.contains("\"transition_index\":0"));
    let earlier = json.replace("\"transition_index\"", "\"transition\"");
    let back: facecore::Schedule = serde_json::from_str(&earlier).expect("earlier schedule");
    assert_eq!(back, schedule);
}
