//! Integration tests of facecore's shared types against analytic results and invariants.

use approx::assert_relative_eq;
use facecore::camera::Camera;
use facecore::clip::{Label, parse_clip_annotations};
use facecore::dataset::{Dataset, DatasetWriter, FiducialPoint, Keyframe};
use facecore::image::{
    BitDepth, Image, gaussian_blur, gradients, load_image, psnr, sample_bilinear, save_png,
};
use facecore::obj::{format_obj, parse_obj};
use facecore::pose::{Pose, PoseFile, rotation_exp, rotation_log};
use facecore::raster::{NO_TRIANGLE, RasterBuffer, ScreenVertex, render_textured};
use facecore::rig::Rig;
use facecore::texel_map::{TexelMap, texel_to_uv, uv_to_texel};
use facecore::{ClipSpan, CoreError, Par, ShapeMismatch, TriMesh};
use nalgebra::{Matrix3, Point2, Point3, Vector2, Vector3};
use ndarray::Array3;
use proptest::prelude::*;
use std::path::Path;

fn test_camera() -> Camera {
    Camera::look_at(
        "cam0",
        320,
        240,
        Point3::new(0.3, 0.1, 1.2),
        Point3::new(0.0, 0.0, 0.0),
        Vector3::y(),
        0.9,
    )
    .expect("valid camera")
}

#[test]
fn projection_matches_opencv_convention() {
    let cam = test_camera();
    let (k, r, t) = cam.to_opencv();
    for p in [
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(0.05, -0.08, 0.1),
        Point3::new(-0.1, 0.12, -0.05),
    ] {
        let u = cam.project(&p).expect("in front");
        let x = r * p.coords + t;
        let pix = k * x / x.z;
        assert_relative_eq!(u.x, pix.x, epsilon = 1e-9);
        assert_relative_eq!(u.y, pix.y, epsilon = 1e-9);
        assert!(x.z > 0.0, "OpenCV depth positive in front");
    }
    let back = Camera::from_opencv("cam0", 320, 240, &k, &r, &t).expect("round trip");
    assert_relative_eq!(back.rotation, cam.rotation, epsilon = 1e-12);
    assert_relative_eq!(back.centre, cam.centre, epsilon = 1e-12);
}

#[test]
fn look_at_puts_right_on_the_right_and_up_at_the_top() {
    let cam = Camera::look_at(
        "c",
        100,
        100,
        Point3::new(0.0, 0.0, 1.0),
        Point3::origin(),
        Vector3::y(),
        1.0,
    )
    .expect("camera");
    // Looking down −Z from +Z: world +X is image right, world +Y image top.
    let right = cam.project(&Point3::new(0.1, 0.0, 0.0)).expect("front");
    let up = cam.project(&Point3::new(0.0, 0.1, 0.0)).expect("front");
    assert!(right.x > 49.5);
    assert!(up.y < 49.5);
}

#[test]
fn projection_jacobian_matches_finite_differences() {
    let cam = test_camera();
    let x = Point3::new(0.03, -0.02, 0.05);
    let j = cam.world_jacobian(&x);
    let h = 1e-6;
    for k in 0..3 {
        let mut d = Vector3::zeros();
        d[k] = h;
        let up = cam.project(&(x + d)).expect("front");
        let dn = cam.project(&(x - d)).expect("front");
        let fd = (up - dn) / (2.0 * h);
        assert_relative_eq!(j[(0, k)], fd.x, max_relative = 1e-5, epsilon = 1e-6);
        assert_relative_eq!(j[(1, k)], fd.y, max_relative = 1e-5, epsilon = 1e-6);
    }
    // And in camera coordinates (eq. 9 itself).
    let p = cam.to_camera(&x);
    let jp = cam.projection_jacobian(&p);
    for k in 0..3 {
        let mut d = Vector3::zeros();
        d[k] = h;
        let fd = (cam.project_camera(&(p + d)) - cam.project_camera(&(p - d))) / (2.0 * h);
        assert_relative_eq!(jp[(0, k)], fd.x, max_relative = 1e-5, epsilon = 1e-6);
        assert_relative_eq!(jp[(1, k)], fd.y, max_relative = 1e-5, epsilon = 1e-6);
    }
}

#[test]
fn scaled_camera_maps_pixel_centres_consistently() {
    let cam = test_camera();
    let half = cam.scaled(0.5);
    let p = Point3::new(0.02, 0.01, 0.0);
    let u = cam.project(&p).expect("front");
    let v = half.project(&p).expect("front");
    assert_relative_eq!(v.x, (u.x + 0.5) * 0.5 - 0.5, epsilon = 1e-9);
    assert_relative_eq!(v.y, (u.y + 0.5) * 0.5 - 0.5, epsilon = 1e-9);
}

#[test]
fn camera_rejects_bad_values() {
    let r = Matrix3::identity();
    let bad_f = Camera::new(
        "c",
        10,
        10,
        Vector2::new(5.0, 5.0),
        Vector2::new(0.0, 10.0),
        r,
        Vector3::zeros(),
    );
    assert!(matches!(bad_f, Err(CoreError::InvalidCamera { .. })));
    let nan = Camera::new(
        "c",
        10,
        10,
        Vector2::new(f64::NAN, 5.0),
        Vector2::new(10.0, 10.0),
        r,
        Vector3::zeros(),
    );
    assert!(matches!(nan, Err(CoreError::InvalidCamera { .. })));
    let not_rot = Camera::new(
        "c",
        10,
        10,
        Vector2::new(5.0, 5.0),
        Vector2::new(10.0, 10.0),
        r * 2.0,
        Vector3::zeros(),
    );
    assert!(matches!(not_rot, Err(CoreError::InvalidCamera { .. })));
}

const RIG_JSON: &str = r#"{"cameras": [{"name": "cam0", "width": 640, "height": 480,
  "K": [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]],
  "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 1], "distortion": [0, 0, 0, 0, 0]}]}"#;

#[test]
fn rig_json_round_trip_and_errors() {
    let rig = Rig::from_json_str(RIG_JSON, Path::new("rig.json")).expect("valid rig");
    let again =
        Rig::from_json_str(&rig.to_json_string(), Path::new("rig.json")).expect("round trip");
    assert_relative_eq!(
        again.cameras[0].rotation,
        rig.cameras[0].rotation,
        epsilon = 1e-12
    );
    assert_relative_eq!(
        again.cameras[0].centre,
        rig.cameras[0].centre,
        epsilon = 1e-12
    );
    // The world origin is 1 unit in front of this camera, at the principal point.
    let u = rig.cameras[0].project(&Point3::origin()).expect("front");
    assert_relative_eq!(u.x, 319.5, epsilon = 1e-9);
    let missing = RIG_JSON.replace("\"width\": 640, ", "");
    assert!(matches!(
        Rig::from_json_str(&missing, Path::new("r")),
        Err(CoreError::Json { .. })
    ));
    let neg_f = RIG_JSON.replace("[[500, 0", "[[-500, 0");
    assert!(matches!(
        Rig::from_json_str(&neg_f, Path::new("r")),
        Err(CoreError::InvalidCamera { .. })
    ));
    let nan = RIG_JSON.replace("\"t\": [0, 0, 1]", "\"t\": [0, 0, 1e999]");
    assert!(Rig::from_json_str(&nan, Path::new("r")).is_err());
    let lens = RIG_JSON.replace("[0, 0, 0, 0, 0]", "[-0.1, 0.02, 0, 0, 0]");
    let lens = Rig::from_json_str(&lens, Path::new("r")).expect("a lens model is accepted");
    assert_relative_eq!(lens.cameras[0].distortion.k1, -0.1);
    let dist = RIG_JSON.replace("[0, 0, 0, 0, 0]", "[0.1, 0, 0]");
    assert!(matches!(
        Rig::from_json_str(&dist, Path::new("r")),
        Err(CoreError::InvalidCamera { .. })
    ));
}

/// A face-mesh-like OBJ whose position and UV indices differ per corner and whose faces use
/// vertices out of file order (as MediaPipe's 468-vertex canonical face does).
fn scrambled_obj(n: usize) -> (String, Vec<Point3<f64>>, Vec<Point2<f64>>) {
    let mut s = String::from("# test\nmtllib x.mtl\no face\n");
    let pos: Vec<Point3<f64>> = (0..n)
        .map(|i| Point3::new(i as f64, (i * 7 % 13) as f64, 0.5 * i as f64))
        .collect();
    let uv: Vec<Point2<f64>> = (0..n + 5)
        .map(|i| Point2::new((i as f64) / (n as f64 + 5.0), ((i * 3) % 17) as f64 / 17.0))
        .collect();
    for p in &pos {
        s.push_str(&format!("v {} {} {}\n", p.x, p.y, p.z));
    }
    for t in &uv {
        s.push_str(&format!("vt {} {}\n", t.x, t.y));
    }
    s.push_str("vn 0 0 1\ns 1\nusemtl m\n");
    // Faces start at the LAST vertex, so first-use order differs from file order.
    for i in (2..n).rev() {
        let (a, b, c) = (i, i - 1, i - 2);
        let (ta, tb, tc) = ((i * 5) % (n + 5), (i * 11) % (n + 5), (i * 2 + 3) % (n + 5));
        s.push_str(&format!(
            "f {}/{}/1 {}/{}/1 {}/{}/1\n",
            a + 1,
            ta + 1,
            b + 1,
            tb + 1,
            c + 1,
            tc + 1
        ));
    }
    (s, pos, uv)
}

#[test]
fn obj_keeps_file_vertex_order_and_uvs() {
    let (text, pos, uv) = scrambled_obj(468);
    let mesh = parse_obj(&text, Path::new("face.obj")).expect("valid obj");
    assert_eq!(mesh.positions.len(), 468);
    for (a, b) in mesh.positions.iter().zip(&pos) {
        assert_relative_eq!(a, b);
    }
    assert_eq!(mesh.uvs.len(), uv.len());
    // Every corner's UV is the file's vt of that corner.
    let first = mesh.uv_triangles[0];
    let i = 467usize;
    assert_eq!(
        first,
        [
            ((i * 5) % 473) as u32,
            ((i * 11) % 473) as u32,
            ((i * 2 + 3) % 473) as u32
        ]
    );
    assert_eq!(mesh.triangles[0], [467, 466, 465]);
    // Write and read back: identical.
    let again =
        parse_obj(&format_obj(&mesh, &mesh.positions, None), Path::new("x")).expect("round trip");
    assert_eq!(again, mesh);
}

#[test]
fn obj_triangulates_polygons_and_resolves_negative_indices() {
    let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf -4/-4 -3/-3 -2/-2 -1/-1\n";
    let mesh = parse_obj(text, Path::new("quad.obj")).expect("quad");
    assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(mesh.uv_triangles, vec![[0, 1, 2], [0, 2, 3]]);
}

#[test]
fn obj_errors_are_typed_with_lines() {
    let cases = [
        ("", "empty"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "no UVs"),
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 4/1\n",
            "index out of range",
        ),
        (
            "v 0 0 nan\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\n",
            "non-finite",
        ),
        ("v 0 0 x\n", "not a number"),
        ("v 0 0 0\nv 1 0 0\nvt 0 0\nf 1/1 2/1\n", "two corners"),
    ];
    for (text, what) in cases {
        let e = parse_obj(text, Path::new("bad.obj"));
        assert!(matches!(e, Err(CoreError::Obj { .. })), "{what}: {e:?}");
    }
    let e = parse_obj(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 4/1\n",
        Path::new("bad.obj"),
    );
    match e {
        Err(CoreError::Obj { line, .. }) => assert_eq!(line, 5),
        other => panic!("expected an OBJ error, got {other:?}"),
    }
}

fn quad_mesh() -> TriMesh {
    // Two triangles forming a unit square in the z = 0 plane, facing +z, two UV charts.
    TriMesh::new(
        vec![
            Point3::new(-0.1, -0.1, 0.0),
            Point3::new(0.1, -0.1, 0.0),
            Point3::new(0.1, 0.1, 0.0),
            Point3::new(-0.1, 0.1, 0.0),
        ],
        vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.0, 1.0),
        ],
        vec![[0, 1, 2], [0, 2, 3]],
        vec![[0, 1, 2], [0, 2, 3]],
    )
    .expect("valid")
}

#[test]
fn blendshape_topology_is_checked_and_applied() {
    let mut mesh = quad_mesh();
    let mut target = mesh.clone();
    target.positions[1].y -= 0.05;
    mesh.add_blendshape_from_target("jaw", &target)
        .expect("same topology");
    let d = mesh.deformed(&[0.5]);
    assert_relative_eq!(d[1].y, -0.1 - 0.025, epsilon = 1e-12);
    assert_relative_eq!(d[0].y, -0.1, epsilon = 1e-12);
    let mut other = target.clone();
    other.triangles.swap(0, 1);
    assert!(matches!(
        mesh.add_blendshape_from_target("x", &other),
        Err(CoreError::BlendshapeTopology { .. })
    ));
    let mut fewer = target;
    fewer.positions.pop();
    assert!(matches!(
        mesh.add_blendshape_from_target("y", &fewer),
        Err(CoreError::BlendshapeTopology { .. })
    ));
}

#[test]
fn raster_barycentrics_are_perspective_correct() {
    // A plane tilted in depth: the interpolated 3-D point of each pixel must project back onto
    // the pixel centre, which only perspective-correct barycentrics achieve.
    let cam = Camera::look_at(
        "c",
        200,
        200,
        Point3::new(0.0, 0.0, 0.5),
        Point3::origin(),
        Vector3::y(),
        1.2,
    )
    .expect("camera");
    let world = vec![
        Point3::new(-0.2, -0.2, -0.3),
        Point3::new(0.2, -0.2, 0.1),
        Point3::new(0.2, 0.2, 0.1),
        Point3::new(-0.2, 0.2, -0.3),
    ];
    let tris = vec![[0u32, 1, 2], [0, 2, 3]];
    let mut buf = RasterBuffer::new(200, 200);
    let mut scratch = Vec::new();
    facecore::raster::rasterize_view(&cam, &world, &tris, &mut buf, &mut scratch);
    assert!(buf.covered() > 1000);
    let mut worst: f64 = 0.0;
    for r in 0..200 {
        for c in 0..200 {
            let i = buf.index(r, c);
            if buf.tri[i] == NO_TRIANGLE {
                continue;
            }
            let t = tris[buf.tri[i] as usize];
            let b = buf.bary[i];
            let p = world[t[0] as usize].coords * f64::from(b[0])
                + world[t[1] as usize].coords * f64::from(b[1])
                + world[t[2] as usize].coords * f64::from(b[2]);
            let u = cam.project(&Point3::from(p)).expect("front");
            worst = worst.max((u.x - c as f64).abs().max((u.y - r as f64).abs()));
            let z = cam.to_camera(&Point3::from(p)).z;
            assert_relative_eq!(f64::from(buf.depth[i]), z, max_relative = 1e-4);
        }
    }
    assert!(worst < 1e-3, "back-projection error {worst} px");
}

#[test]
fn raster_keeps_the_nearest_surface_and_culls_back_faces() {
    let mut buf = RasterBuffer::new(10, 10);
    // Front faces have negative screen area (y down): corners (0,0) (9,0) (0,9) wound clockwise on screen = ...
    let near = [
        ScreenVertex {
            x: 0.0,
            y: 0.0,
            z: 1.0,
        },
        ScreenVertex {
            x: 0.0,
            y: 9.0,
            z: 1.0,
        },
        ScreenVertex {
            x: 9.0,
            y: 0.0,
            z: 1.0,
        },
    ];
    let far = [
        ScreenVertex {
            x: 0.0,
            y: 0.0,
            z: 2.0,
        },
        ScreenVertex {
            x: 0.0,
            y: 9.0,
            z: 2.0,
        },
        ScreenVertex {
            x: 9.0,
            y: 0.0,
            z: 2.0,
        },
    ];
    let verts: Vec<ScreenVertex> = far.iter().chain(near.iter()).copied().collect();
    buf.rasterize(&verts, &[[0, 1, 2], [3, 4, 5]], true);
    assert_eq!(buf.tri[buf.index(1, 1)], 1, "the nearer triangle wins");
    let mut back = RasterBuffer::new(10, 10);
    back.rasterize(&verts, &[[0, 2, 1]], true);
    assert_eq!(back.covered(), 0, "reversed winding is culled");
    back.rasterize(&verts, &[[0, 2, 1]], false);
    assert!(back.covered() > 0);
}

#[test]
fn texel_map_covers_the_chart_and_inverts_uv() {
    let mesh = quad_mesh();
    let map = TexelMap::new(&mesh, 64, 32).expect("map");
    assert_eq!(
        map.num_valid(),
        64 * 32,
        "the two triangles tile the UV square"
    );
    let (x, y) = uv_to_texel(0.3, 0.8, 64, 32);
    let (u, v) = texel_to_uv(x, y, 64, 32);
    assert_relative_eq!(u, 0.3, epsilon = 1e-12);
    assert_relative_eq!(v, 0.8, epsilon = 1e-12);
    // Texel (0,0) (top-left) has v near 1.
    let i = map.index(0, 0);
    let t = mesh.uv_triangles[map.tri[i] as usize];
    let b = map.bary[i];
    let vv: f64 = (0..3)
        .map(|k| f64::from(b[k]) * mesh.uvs[t[k] as usize].y)
        .sum();
    assert_relative_eq!(vv, 1.0 - 0.5 / 32.0, epsilon = 1e-5);
    assert!(matches!(
        TexelMap::new(&mesh, 0, 8),
        Err(CoreError::InvalidParameter { .. })
    ));
}

#[test]
fn render_textured_reproduces_the_texture_frontally() {
    let mesh = quad_mesh();
    let tex = Array3::from_shape_fn((32, 32, 3), |(r, c, k)| {
        0.2 + 0.02 * r as f32 + 0.01 * c as f32 + 0.1 * k as f32
    });
    // Camera looking at the quad face-on from +z; the quad spans 0.2 at distance 1.
    let cam = Camera::look_at(
        "c",
        64,
        64,
        Point3::new(0.0, 0.0, 1.0),
        Point3::origin(),
        Vector3::y(),
        0.25,
    )
    .expect("cam");
    let img = render_textured(&cam, &mesh, &mesh.positions, &tex, &[0.0, 0.0, 0.0]);
    // The image centre shows the texture centre.
    let mut px = [0.0f32; 3];
    assert!(sample_bilinear(&tex.view(), 15.5, 15.5, &mut px));
    for k in 0..3 {
        assert!((img[[32, 32, k]] - px[k]).abs() < 0.1, "channel {k}");
    }
}

#[test]
fn pose_exp_log_and_increment() {
    let w = Vector3::new(0.1, -0.2, 0.05);
    assert_relative_eq!(rotation_log(&rotation_exp(&w)), w, epsilon = 1e-12);
    let mut pose = Pose::from_axis_angle(
        Vector3::new(0.0, 0.2, 0.0),
        Vector3::new(0.0, 0.0, 0.5),
        vec![0.1],
    );
    let x = Point3::new(0.01, 0.02, 0.03);
    let pivot = Point3::new(0.0, 0.0, 0.5);
    let before = pose.transform(&x);
    let (om, dt) = (
        Vector3::new(0.01, 0.0, -0.02),
        Vector3::new(0.001, 0.0, 0.0),
    );
    pose.apply_increment(&om, &dt, &[0.05], &pivot);
    let after = pose.transform(&x);
    let expect = rotation_exp(&om) * (before - pivot) + pivot.coords + dt;
    assert_relative_eq!(after.coords, expect, epsilon = 1e-12);
    assert_relative_eq!(pose.blend[0], 0.15, epsilon = 1e-12);
    pose.validate(1).expect("still proper");
    let inv = pose.inverse();
    assert_relative_eq!(
        inv.compose(&pose).transform(&x).coords,
        x.coords,
        epsilon = 1e-12
    );
    let mut bad = pose.clone();
    bad.translation.x = f64::NAN;
    assert!(matches!(
        bad.validate(1),
        Err(CoreError::InvalidPose { .. })
    ));
    assert!(matches!(
        pose.validate(2),
        Err(CoreError::InvalidPose { .. })
    ));
}

#[test]
fn png_round_trips_at_8_and_16_bits() {
    let dir = tempfile::tempdir().expect("tempdir");
    let img: Image =
        Array3::from_shape_fn((5, 7, 3), |(r, c, k)| (r * 7 + c + k * 35) as f32 / 105.0);
    for (depth, tol) in [
        (BitDepth::Eight, 0.5 / 255.0 + 1e-6),
        (BitDepth::Sixteen, 0.5 / 65535.0 + 1e-7),
    ] {
        let p = dir.path().join("a.png");
        save_png(&p, &img, depth).expect("write");
        let back = load_image(&p).expect("read");
        assert_eq!(back.dim(), img.dim());
        for (a, b) in back.iter().zip(img.iter()) {
            assert!(f64::from((a - b).abs()) <= tol, "{depth:?}: {a} vs {b}");
        }
    }
    assert!(!dir.path().join(".a.png.tmp").exists(), "no temporary left");
}

#[test]
fn filters_behave_analytically() {
    // Gradient of a linear ramp is its slope; blur preserves a constant and a ramp's interior.
    let ramp: Image =
        Array3::from_shape_fn((20, 20, 1), |(r, c, _)| 0.01 * c as f32 + 0.02 * r as f32);
    let (gx, gy) = gradients(&ramp.view(), Par::Rayon);
    assert_relative_eq!(gx[[10, 10, 0]], 0.01, epsilon = 1e-6);
    assert_relative_eq!(gy[[10, 10, 0]], 0.02, epsilon = 1e-6);
    let b = gaussian_blur(&ramp.view(), 1.5, Par::Seq);
    assert_relative_eq!(b[[10, 10, 0]], ramp[[10, 10, 0]], epsilon = 1e-5);
    assert_relative_eq!(psnr(&ramp.view(), &ramp.view(), None), f64::INFINITY);
}

proptest! {
    #[test]
    fn bilinear_sampling_is_exact_on_affine_images(x in 0.0f64..15.0, y in 0.0f64..11.0) {
        let img: Image = Array3::from_shape_fn((12, 16, 1), |(r, c, _)| 0.3 + 0.01 * c as f32 - 0.02 * r as f32);
        let mut px = [0.0f32];
        prop_assert!(sample_bilinear(&img.view(), x, y, &mut px));
        prop_assert!((f64::from(px[0]) - (0.3 + 0.01 * x - 0.02 * y)).abs() < 1e-5);
    }

    #[test]
    fn blur_of_a_constant_is_the_constant(v in 0.0f32..1.0, sigma in 0.1f64..4.0) {
        let img: Image = Array3::from_elem((9, 11, 2), v);
        let b = gaussian_blur(&img.view(), sigma, Par::Rayon);
        prop_assert!(b.iter().all(|&x| (x - v).abs() < 1e-5));
    }
}

#[test]
fn clip_annotations_parse_with_line_numbers() {
    let a =
        parse_clip_annotations("# header\nneutral 0 29\n\nsmile 30 59 # comment\n").expect("valid");
    assert_eq!(a.len(), 2);
    assert_eq!(a[1].line, 4);
    assert_eq!(
        a[1].span,
        ClipSpan::new(Label::new("smile").expect("label"), 30, 59).expect("span")
    );
    for bad in ["talk 10 5\n", "talk 10\n", "talk x 5\n", "talk 1 2 3\n"] {
        assert!(
            matches!(parse_clip_annotations(bad), Err(CoreError::Clip { .. })),
            "{bad}"
        );
    }
}

#[test]
fn dataset_round_trip_and_missing_frames() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut mesh = quad_mesh();
    let mut jaw = mesh.clone();
    jaw.positions[0].y -= 0.01;
    mesh.add_blendshape_from_target("jaw", &jaw).expect("jaw");
    let w = write_tiny_dataset(dir.path(), &mesh).expect("dataset");
    w.write_fiducials(&[Keyframe {
        frame: 0,
        points: vec![FiducialPoint {
            camera: "cam0".into(),
            vertex: 2,
            uv: [3.0, 4.0],
        }],
    }])
    .expect("fid");
    let ds = Dataset::open(dir.path()).expect("open");
    assert_eq!(ds.num_frames, 3);
    assert_eq!(ds.mesh.blendshapes.len(), 1);
    assert_relative_eq!(ds.mesh.blendshapes[0].offsets[0].y, -0.01, epsilon = 1e-12);
    assert_eq!(ds.keyframes[0].points[0].vertex, 2);
    assert_eq!(ds.read_frame(1).expect("frame").len(), 1);
    assert!(ds.ground_truth().expect("gt").is_some());
    // An image of the wrong size is a typed error naming the file.
    let small: Image = Array3::from_elem((6, 8, 3), 0.5);
    save_png(
        dir.path().join("frames/cam0/000001.png"),
        &small,
        BitDepth::Eight,
    )
    .expect("write");
    let cam = &ds.rig.cameras[0];
    match ds.read_frame(1) {
        Err(CoreError::Shape(ShapeMismatch {
            what,
            expected,
            found,
        })) => {
            assert!(what.contains("cam0") && what.contains("000001"), "{what}");
            assert_eq!(expected, (cam.width, cam.height, 1));
            assert_eq!(found, (8, 6, 1));
        }
        other => panic!("expected a shape mismatch, got {other:?}"),
    }
    // A gap in the frames is reported.
    std::fs::remove_file(dir.path().join("frames/cam0/000001.png")).expect("rm");
    assert!(matches!(
        Dataset::open(dir.path()),
        Err(CoreError::Dataset { .. })
    ));
    // A clip beyond the footage is reported.
    std::fs::remove_file(dir.path().join("frames/cam0/000002.png")).expect("rm");
    assert!(matches!(
        Dataset::open(dir.path()),
        Err(CoreError::Dataset { .. })
    ));
}

/// Writes a one-camera, three-frame dataset of `mesh` (poses with one weight per blendshape).
fn write_tiny_dataset(dir: &Path, mesh: &TriMesh) -> facecore::Result<DatasetWriter> {
    let cam = Camera::look_at(
        "cam0",
        16,
        12,
        Point3::new(0.0, 0.0, 1.0),
        Point3::origin(),
        Vector3::y(),
        0.5,
    )?;
    let rig = Rig::new(vec![cam])?;
    let clips = vec![ClipSpan::new(Label::new("neutral")?, 0, 2)?];
    let w = DatasetWriter::create(dir, mesh, &rig, &clips)?;
    let img: Image = Array3::from_elem((12, 16, 3), 0.5);
    for f in 0..3 {
        w.write_frame(f, std::slice::from_ref(&img), BitDepth::Eight)?;
    }
    let k = mesh.blendshapes.len();
    let pose = Pose {
        blend: (0..k).map(|i| 0.1 * (i + 1) as f64).collect(),
        ..Pose::identity(k)
    };
    w.write_ground_truth(&PoseFile::from_poses([(0, &pose)]))?;
    Ok(w)
}

/// The quad with blendshapes named `names`, blendshape `i` moving vertex `i % 4` by
/// `0.01 (i + 1)` along `y`.
fn quad_with_blendshapes(names: &[&str]) -> TriMesh {
    let mut mesh = quad_mesh();
    for (i, name) in names.iter().enumerate() {
        let mut target = quad_mesh();
        target.positions[i % 4].y += 0.01 * (i + 1) as f64;
        mesh.add_blendshape_from_target(name, &target)
            .expect("blendshape");
    }
    mesh
}

/// Several blendshapes: `jaw.obj` and `blendshapes/<name>.obj` are written and read back in the
/// documented order (jaw first, then by name in byte order), with the poses' weights in it.
#[test]
fn a_dataset_with_several_blendshapes_round_trips() -> Result<(), Box<dyn std::error::Error>> {
    let tmp = tempfile::tempdir()?;
    // `Brow` sorts before `a-smile` in byte order (upper case first), both after the jaw.
    let names = ["jaw", "Brow", "a-smile"];
    assert_eq!(
        facecore::dataset::dataset_blendshape_order(["a-smile", "Brow", "jaw"]),
        names
    );
    let mesh = quad_with_blendshapes(&names);
    let dir = tmp.path().join("three");
    write_tiny_dataset(&dir, &mesh)?;
    assert!(dir.join("jaw.obj").is_file());
    let mut files: Vec<String> = std::fs::read_dir(dir.join("blendshapes"))?
        .map(|e| e.map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect::<Result<_, _>>()?;
    files.sort();
    assert_eq!(files, ["Brow.obj", "a-smile.obj"]);
    let ds = Dataset::open(&dir)?;
    let read: Vec<&str> = ds
        .mesh
        .blendshapes
        .iter()
        .map(|b| b.name.as_str())
        .collect();
    assert_eq!(read, names);
    for (a, b) in ds.mesh.blendshapes.iter().zip(&mesh.blendshapes) {
        for (x, y) in a.offsets.iter().zip(&b.offsets) {
            assert_relative_eq!(x, y, epsilon = 1e-12);
        }
    }
    let truth = ds.ground_truth()?.expect("ground truth");
    assert_eq!(truth.frames[0].blend.len(), 3);
    assert_relative_eq!(truth.frames[0].blend[2], 0.3, epsilon = 1e-12);

    // Without a jaw there is no jaw.obj; the others still read back.
    let dir = tmp.path().join("brow-only");
    write_tiny_dataset(&dir, &quad_with_blendshapes(&["brow"]))?;
    assert!(!dir.join("jaw.obj").exists());
    let ds = Dataset::open(&dir)?;
    assert_eq!(ds.mesh.blendshapes.len(), 1);
    assert_eq!(ds.mesh.blendshapes[0].name, "brow");
    Ok(())
}

/// A writer refuses blendshapes that would not read back as they are; a reader refuses files
/// of `blendshapes/` that are not targets, names that clash or are unsafe, and other topologies.
#[test]
fn bad_blendshapes_are_typed_errors() -> Result<(), Box<dyn std::error::Error>> {
    let tmp = tempfile::tempdir()?;
    let write = |names: &[&str]| {
        write_tiny_dataset(&tmp.path().join("refused"), &quad_with_blendshapes(names)).map(drop)
    };
    assert!(matches!(
        write(&["brow", "jaw"]),
        Err(CoreError::BlendshapeOrder { found, expected }) if found == "brow, jaw" && expected == "jaw, brow"
    ));
    assert!(matches!(
        write(&["brow", "brow"]),
        Err(CoreError::BlendshapeNameClash { name, .. }) if name == "brow"
    ));
    assert!(matches!(
        write(&["../brow"]),
        Err(CoreError::UnsafeName { .. })
    ));

    let dir = tmp.path().join("capture");
    write_tiny_dataset(&dir, &quad_with_blendshapes(&["jaw", "brow"]))?;
    let shapes = dir.join("blendshapes");
    let target = std::fs::read_to_string(shapes.join("brow.obj"))?;
    let check = |file: &str, text: &str, ok: &dyn Fn(&CoreError) -> bool| -> std::io::Result<()> {
        let path = shapes.join(file);
        std::fs::write(&path, text)?;
        match Dataset::open(&dir) {
            Err(e) => assert!(ok(&e), "{file}: {e:?}"),
            Ok(_) => panic!("{file} was accepted"),
        }
        std::fs::remove_file(&path)
    };
    check(
        "notes.txt",
        "not a mesh",
        &|e| matches!(e, CoreError::NotBlendshapeObj { path } if path.ends_with("notes.txt")),
    )?;
    check(
        "jaw.obj",
        &target,
        &|e| matches!(e, CoreError::BlendshapeNameClash { name, .. } if name == "jaw"),
    )?;
    check(
        "brow.OBJ",
        &target,
        &|e| matches!(e, CoreError::BlendshapeNameClash { name, .. } if name == "brow"),
    )?;
    check("a smile.obj", &target, &|e| {
        matches!(e, CoreError::UnsafeName { .. })
    })?;
    let triangle = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n";
    check(
        "smile.obj",
        triangle,
        &|e| matches!(e, CoreError::BlendshapeTopology { name, message } if name == "smile" && message.contains("3 vertices")),
    )?;
    // With the bad files gone the dataset opens again.
    assert_eq!(Dataset::open(&dir)?.mesh.blendshapes.len(), 2);
    Ok(())
}

#[test]
fn shared_edges_find_interior_edges_and_uv_seams() {
    let mut mesh = quad_mesh();
    let edges = mesh.shared_edges();
    assert_eq!(edges.len(), 1, "a quad of two triangles shares one edge");
    assert_eq!(edges[0].vertices, [0, 2]);
    assert!(!edges[0].is_uv_seam());
    // Give the second triangle its own UV copies: the same edge becomes a UV seam.
    mesh.uvs
        .extend([Point2::new(0.0, 0.0), Point2::new(1.0, 1.0)]);
    mesh.uv_triangles[1] = [4, 5, 3];
    let edges = mesh.shared_edges();
    assert!(edges[0].is_uv_seam());
}
