//! Integration tests of the synthetic actor (`--features synthetic`).
#![cfg(feature = "synthetic")]

use std::sync::OnceLock;

use approx::assert_abs_diff_eq;
use facecore::CameraId;
use facecore::image::sample_bilinear_clamped;
use facecore::raster::{NO_TRIANGLE, RasterBuffer, pixel_uv, rasterize_view};
use facecore::synthetic::head::{EYE_HALF_WIDTH, EYE_X, EYE_Y, MOUTH_Y};
use facecore::synthetic::{Expression, SyntheticActor, SyntheticConfig};
use facecore::texel_map::uv_to_texel;

/// Whether two colour gains agree to 1e-6.
fn close(a: [f32; 3], b: [f32; 3]) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6)
}

fn actor() -> &'static SyntheticActor {
    static ACTOR: OnceLock<SyntheticActor> = OnceLock::new();
    ACTOR.get_or_init(|| SyntheticActor::new(SyntheticConfig::small()).expect("small actor"))
}

#[test]
fn same_seed_same_images_other_seed_other_images() {
    let a = actor();
    let b = SyntheticActor::new(SyntheticConfig::small()).expect("actor");
    let f = 17;
    assert_eq!(a.render(f), b.render(f));
    assert_eq!(a.texture(f, 128), b.texture(f, 128));
    let c = SyntheticActor::new(SyntheticConfig {
        seed: 7,
        ..SyntheticConfig::small()
    })
    .expect("actor");
    assert_ne!(a.render(f)[0], c.render(f)[0]);
    assert_ne!(a.pose(f), c.pose(f));
}

#[test]
fn parallel_render_equals_per_camera_render() {
    let a = actor();
    let all = a.render(25);
    for (i, img) in all.iter().enumerate() {
        assert_eq!(img, &a.render_camera(25, CameraId(i)).expect("camera"));
    }
    assert!(a.render_camera(25, CameraId(4)).is_err());
}

#[test]
fn mesh_is_valid_with_requested_size() {
    for target in [2_000, 5_000, 12_000, 20_000] {
        let a = SyntheticActor::new(SyntheticConfig {
            triangles: target,
            ..SyntheticConfig::small()
        })
        .expect("actor");
        let n = a.mesh.num_triangles();
        a.mesh.validate().expect("valid mesh");
        assert!(
            (n as f64 - target as f64).abs() < 0.05 * target as f64,
            "{n} vs {target}"
        );
    }
    let m = &actor().mesh;
    // Size: about 0.18 m wide, facing +Z.
    let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
    for p in &m.positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let width = hi[0] - lo[0];
    assert!((0.15..0.21).contains(&width), "width {width}");
    assert!(hi[2] > -lo[2], "the face (nose) sticks out towards +Z");
    // Outward (CCW) winding: the summed signed volume is positive.
    let vol: f64 = m
        .triangles
        .iter()
        .map(|t| {
            let (a, b, c) = (
                m.positions[t[0] as usize].coords,
                m.positions[t[1] as usize].coords,
                m.positions[t[2] as usize].coords,
            );
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum();
    assert!(vol > 0.0015, "volume {vol}");
}

#[test]
fn uv_atlas_has_two_charts_and_seams() {
    let m = &actor().mesh;
    let edges = m.shared_edges();
    let seams = edges.iter().filter(|e| e.is_uv_seam()).count();
    assert!(seams > 50, "{seams} seam edges");
    // Charts: connected components of triangles through non-seam edges.
    let n = m.num_triangles();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for e in edges.iter().filter(|e| !e.is_uv_seam()) {
        let (a, b) = (
            find(&mut parent, e.triangles[0] as usize),
            find(&mut parent, e.triangles[1] as usize),
        );
        parent[a] = b;
    }
    let mut roots: Vec<usize> = (0..n).map(|i| find(&mut parent, i)).collect();
    roots.sort_unstable();
    roots.dedup();
    assert!(roots.len() >= 2, "{} charts", roots.len());
    // UVs inside [0, 1]² and the texel map covers most of the texture.
    assert!(
        m.uvs
            .iter()
            .all(|p| (0.0..=1.0).contains(&p.x) && (0.0..=1.0).contains(&p.y))
    );
    let map = facecore::TexelMap::new(m, 128, 128).expect("texel map");
    let covered = map.num_valid() as f64 / (128.0 * 128.0);
    assert!(covered > 0.6, "covered {covered}");
}

#[test]
fn uv_charts_do_not_overlap() {
    let coarse = SyntheticActor::new(SyntheticConfig {
        triangles: facecore::synthetic::MIN_TRIANGLES,
        ..SyntheticConfig::small()
    })
    .expect("actor");
    for m in [&actor().mesh, &coarse.mesh] {
        assert_no_uv_overlap(m);
    }
}

fn assert_no_uv_overlap(m: &facecore::TriMesh) {
    // Rasterize UV triangles into a fine grid counting how many cover each texel centre.
    let size = 256usize;
    let mut count = vec![0u8; size * size];
    for t in &m.uv_triangles {
        let p: Vec<(f64, f64)> = t
            .iter()
            .map(|&i| uv_to_texel(m.uvs[i as usize].x, m.uvs[i as usize].y, size, size))
            .collect();
        let (x0, x1) = (
            p.iter()
                .map(|q| q.0)
                .fold(f64::MAX, f64::min)
                .ceil()
                .max(0.0) as usize,
            p.iter()
                .map(|q| q.0)
                .fold(f64::MIN, f64::max)
                .floor()
                .min(size as f64 - 1.0) as usize,
        );
        let (y0, y1) = (
            p.iter()
                .map(|q| q.1)
                .fold(f64::MAX, f64::min)
                .ceil()
                .max(0.0) as usize,
            p.iter()
                .map(|q| q.1)
                .fold(f64::MIN, f64::max)
                .floor()
                .min(size as f64 - 1.0) as usize,
        );
        let e = |a: (f64, f64), b: (f64, f64), x: f64, y: f64| {
            (b.0 - a.0) * (y - a.1) - (b.1 - a.1) * (x - a.0)
        };
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (xf, yf) = (x as f64 + 0.013, y as f64 + 0.017); // off-grid: no ties on edges
                let s = [
                    e(p[0], p[1], xf, yf),
                    e(p[1], p[2], xf, yf),
                    e(p[2], p[0], xf, yf),
                ];
                if s.iter().all(|&v| v > 0.0) || s.iter().all(|&v| v < 0.0) {
                    count[y * size + x] += 1;
                }
            }
        }
    }
    let overlaps = count.iter().filter(|&&c| c > 1).count();
    assert_eq!(overlaps, 0);
}

#[test]
fn jaw_moves_only_the_lower_face_and_about_15_mm() {
    let a = actor();
    let jaw = &a.mesh.blendshapes[0];
    assert_eq!(jaw.name, "jaw");
    let mut max = 0.0f64;
    for (p, o) in a.mesh.positions.iter().zip(&jaw.offsets) {
        let d = o.norm();
        if d > 1e-12 {
            assert!(p.y < MOUTH_Y + 0.003, "vertex at y = {} moves", p.y);
            assert!(p.z > 0.0, "vertex at the back moves");
        }
        max = max.max(d);
    }
    assert!((0.012..0.02).contains(&max), "largest jaw offset {max}");
    let chin = a
        .landmarks
        .iter()
        .find(|l| l.name == "chin")
        .expect("chin")
        .vertex;
    let o = jaw.offsets[chin];
    assert!(o.y < -0.01, "the chin moves down: {o}");
}

/// The brow blendshape lifts the skin at the brows by the brow travel, nothing below the eyes
/// nor at the back; the true weights follow the brow raise, and where the brows are down the
/// actor renders exactly as the one-blendshape actor.
#[test]
fn the_brow_blendshape_lifts_the_brows_and_only_them() {
    use facecore::synthetic::head::{BROW_RAISE_TRAVEL, BROW_X, BROW_Y};
    let config = SyntheticConfig {
        image_width: 96,
        image_height: 64,
        ..SyntheticConfig::small().with_frames_per_clip(5)
    };
    let plain = SyntheticActor::new(config.clone()).expect("actor");
    let a = SyntheticActor::new(config.with_brow_blendshape(true)).expect("actor");
    let names: Vec<&str> = a.mesh.blendshapes.iter().map(|b| b.name.as_str()).collect();
    assert_eq!(names, ["jaw", "brow"]);
    let brow = &a.mesh.blendshapes[1];
    let mut max = 0.0f64;
    for (p, o) in a.mesh.positions.iter().zip(&brow.offsets) {
        if o.norm() > 0.05 * BROW_RAISE_TRAVEL {
            assert!(p.y > EYE_Y - 0.01, "vertex at y = {} moves {o}", p.y);
            assert!(p.z > 0.0, "vertex at the back moves");
        }
        assert!(o.x == 0.0 && o.z == 0.0 && o.y >= 0.0, "{o}");
        max = max.max(o.y);
    }
    assert!(
        max <= BROW_RAISE_TRAVEL && max > 0.9 * BROW_RAISE_TRAVEL,
        "{max}"
    );
    let left = a
        .landmarks
        .iter()
        .find(|l| l.name == "left_brow")
        .expect("brow")
        .vertex;
    let p = a.mesh.positions[left];
    assert!((p.x - BROW_X).abs() < 0.01 && (p.y - BROW_Y).abs() < 0.01);
    assert!(brow.offsets[left].y > 0.8 * BROW_RAISE_TRAVEL);
    let mut raised = 0;
    for f in 0..a.num_frames() {
        let w = a.pose(f).blend;
        assert_eq!(w.len(), 2);
        assert_abs_diff_eq!(w[0], plain.pose(f).blend[0]);
        assert_abs_diff_eq!(w[1], a.expression_state(f).brow_weight());
        if w[1] == 0.0 {
            assert!(
                a.render(f) == plain.render(f),
                "frame {f} with the brows down"
            );
        } else if w[1] > 0.5 {
            assert!(a.render(f) != plain.render(f));
            raised += 1;
        }
    }
    assert!(raised > 0, "no frame raises the brows");
}

#[test]
fn landmarks_project_inside_all_views_at_frame_0() {
    let a = actor();
    assert!(a.landmarks.len() >= 12);
    let fid = a.fiducials(0);
    assert_eq!(fid.len(), a.landmarks.len() * a.rig.cameras.len());
    for f in &fid {
        let cam = &a.rig.cameras[f.camera.0];
        assert!(cam.contains(&f.uv), "{} outside {}", f.name, cam.name);
    }
    // Most of them are visible (a side camera may lose an inner eye corner behind the nose).
    let visible = fid.iter().filter(|f| f.visible).count();
    assert!(
        visible as f64 > 0.85 * fid.len() as f64,
        "{visible}/{}",
        fid.len()
    );
}

#[test]
fn ground_truth_rotations_stay_within_15_degrees() {
    let a = actor();
    let mut max: f64 = 0.0;
    let long =
        SyntheticActor::new(SyntheticConfig::small().with_frames_per_clip(300)).expect("actor");
    for f in 0..long.num_frames() {
        let p = long.pose(f);
        p.validate(1).expect("valid pose");
        let angle = facecore::pose::rotation_log(&p.rotation).norm();
        max = max.max(angle);
        assert!(p.translation.norm() < 0.06);
    }
    assert!(
        max.to_degrees() <= 15.0 && max.to_degrees() > 5.0,
        "max {}",
        max.to_degrees()
    );
    // The pose rotates about the mesh centre: the centre moves by the offset only.
    let p = a.pose(5);
    let c = a.mesh.centre();
    assert!((p.transform(&c) - c).norm() < 0.05);
}

#[test]
fn rendered_pixels_match_the_texture_at_their_uv() {
    // No supersampling, no lighting change, no gains: a pixel is the texture at its UV.
    let a = SyntheticActor::new(SyntheticConfig {
        supersample: 1,
        lighting_changes: false,
        ..SyntheticConfig::small()
    })
    .expect("actor");
    let f = 12;
    let views = a.render(f);
    let tex = a.texture(f, a.render_texture_size());
    let world = a.world_positions(f);
    let (tw, th) = (tex.shape()[1], tex.shape()[0]);
    let mut px = [0.0f32; 3];
    for (cam, img) in a.rig.cameras.iter().zip(&views) {
        let mut buf = RasterBuffer::new(cam.width, cam.height);
        let mut scratch = Vec::new();
        rasterize_view(cam, &world, &a.mesh.triangles, &mut buf, &mut scratch);
        let mut checked = 0;
        for l in &a.landmarks {
            let Some(uv) = cam.project(&world[l.vertex]) else {
                continue;
            };
            let (c, r) = (uv.x.round() as usize, uv.y.round() as usize);
            let t = buf.tri[buf.index(r, c)];
            if t == NO_TRIANGLE {
                continue;
            }
            let (u, v) = pixel_uv(&a.mesh, t, &buf.bary[buf.index(r, c)]);
            let (x, y) = uv_to_texel(u, v, tw, th);
            sample_bilinear_clamped(&tex.view(), x, y, &mut px);
            for k in 0..3 {
                assert_abs_diff_eq!(img[[r, c, k]], px[k], epsilon = 1e-5);
            }
            checked += 1;
        }
        assert!(checked >= 10, "{checked} landmarks checked in {}", cam.name);
    }
    // And with supersampling, the colour at a landmark still agrees with the texture at the
    // landmark vertex's UV within a tolerance.
    let b = actor();
    let views = b.render(0);
    let tex = b.texture(0, b.render_texture_size());
    let mut errs = Vec::new();
    for fi in b.fiducials(0).iter().filter(|f| f.visible) {
        let i = b
            .mesh
            .triangles
            .iter()
            .zip(&b.mesh.uv_triangles)
            .find_map(|(t, u)| {
                t.iter()
                    .position(|&v| v as usize == fi.vertex)
                    .map(|k| u[k])
            })
            .expect("the vertex belongs to a triangle");
        let uvp = b.mesh.uvs[i as usize];
        let (x, y) = uv_to_texel(uvp.x, uvp.y, tex.shape()[1], tex.shape()[0]);
        sample_bilinear_clamped(&tex.view(), x, y, &mut px);
        let img = &views[fi.camera.0];
        let (c, r) = (fi.uv.x.round() as usize, fi.uv.y.round() as usize);
        let e: f32 = (0..3).map(|k| (img[[r, c, k]] - px[k]).abs()).sum::<f32>() / 3.0;
        errs.push(e);
    }
    errs.sort_by(f32::total_cmp);
    let median = errs[errs.len() / 2];
    assert!(median < 0.05, "median colour error {median}");
}

/// Mean absolute difference over the texels of a base-coordinate box.
fn region_change(a: &facecore::Image, b: &facecore::Image, x: [f64; 2], y: [f64; 2]) -> f64 {
    let n = a.shape()[0];
    let mut acc = 0.0;
    let mut count = 0;
    for r in 0..n {
        for c in 0..n {
            let (u, v) = facecore::texel_map::texel_to_uv(c as f64, r as f64, n, n);
            let (d, _) = facecore::synthetic::head::uv_to_direction(u, v);
            if d.z < 0.3 {
                continue;
            }
            let p = facecore::synthetic::head::base_point(&d);
            if p.x < x[0] || p.x > x[1] || p.y < y[0] || p.y > y[1] {
                continue;
            }
            for k in 0..3 {
                acc += f64::from((a[[r, c, k]] - b[[r, c, k]]).abs());
            }
            count += 3;
        }
    }
    acc / count.max(1) as f64
}

#[test]
fn blink_closes_the_eyes_and_nothing_else() {
    let a = actor();
    let blink = a
        .clips
        .iter()
        .find(|c| c.label.as_str() == "blink")
        .expect("blink clip");
    let closed = (blink.first..=blink.last)
        .min_by(|&i, &j| {
            a.expression_state(i)
                .eye_open
                .total_cmp(&a.expression_state(j).eye_open)
        })
        .expect("frames");
    assert!(a.expression_state(closed).eye_open < 0.05);
    let open = a.albedo(blink.first, 256);
    let shut = a.albedo(closed, 256);
    let eye = [EYE_X - EYE_HALF_WIDTH, EYE_X + EYE_HALF_WIDTH];
    let eyes = region_change(&open, &shut, eye, [EYE_Y - 0.005, EYE_Y + 0.006]);
    let mouth = region_change(
        &open,
        &shut,
        [-0.02, 0.02],
        [MOUTH_Y - 0.01, MOUTH_Y + 0.01],
    );
    assert!(eyes > 0.05, "eye region change {eyes}");
    assert!(mouth < 1e-6, "mouth region change {mouth}");
    // Outside the face the texture never changes.
    let back = |img: &facecore::Image| -> Vec<f32> {
        img.indexed_iter()
            .filter(|((_, c, _), _)| *c >= 200)
            .map(|(_, v)| *v)
            .collect()
    };
    assert_eq!(back(&open), back(&shut));
}

#[test]
fn talk_and_surprise_open_the_jaw() {
    let a = actor();
    for label in ["talk", "surprise"] {
        let clip = a
            .clips
            .iter()
            .find(|c| c.label.as_str() == label)
            .expect("clip");
        let max = (clip.first..=clip.last)
            .map(|f| a.jaw_weight(f))
            .fold(0.0, f64::max);
        assert!(max > 0.3, "{label}: jaw weight at most {max}");
        assert!((clip.first..=clip.last).all(|f| (0.0..=1.0).contains(&a.jaw_weight(f))));
        let f = (clip.first..=clip.last)
            .max_by(|&i, &j| a.jaw_weight(i).total_cmp(&a.jaw_weight(j)))
            .expect("frames");
        assert_abs_diff_eq!(a.pose(f).blend[0], a.jaw_weight(f));
        let m = region_change(
            &a.albedo(clip.first, 256),
            &a.albedo(f, 256),
            [-0.02, 0.02],
            [MOUTH_Y - 0.01, MOUTH_Y + 0.01],
        );
        assert!(m > 0.01, "{label}: mouth change {m}");
    }
    // Neutral, blink and smile keep the jaw shut.
    for (i, c) in a.clips.iter().enumerate() {
        let e = a.expression(c.first);
        assert_eq!(a.clip_index(c.first), i);
        if matches!(
            e,
            Expression::Neutral | Expression::Blink | Expression::Smile
        ) {
            assert!((c.first..=c.last).all(|f| a.jaw_weight(f) == 0.0));
        }
    }
}

#[test]
fn clips_cover_the_script_and_lighting_changes_per_clip() {
    let a = actor();
    assert_eq!(a.clips.len(), 6);
    assert_eq!(a.clips[0].first, 0);
    for w in a.clips.windows(2) {
        assert_eq!(w[0].last + 1, w[1].first);
    }
    assert_eq!(a.num_frames(), 60);
    assert!(close(a.lighting(0), [1.0; 3]));
    let l1 = a.lighting(a.clips[1].first);
    assert!(!close(l1, [1.0; 3]));
    assert!(close(l1, a.lighting(a.clips[1].last)));
    // The true texture carries the lighting gain, the albedo does not.
    let f = a.clips[1].first;
    let t = a.texture(f, 64);
    let al = a.albedo(f, 64);
    assert_abs_diff_eq!(t[[32, 20, 0]], al[[32, 20, 0]] * l1[0], epsilon = 1e-6);
}

#[test]
fn noise_and_gains_change_images_deterministically() {
    let cfg = SyntheticConfig {
        noise_sigma: 0.02,
        camera_gains: true,
        ..SyntheticConfig::small()
    };
    let a = SyntheticActor::new(cfg.clone()).expect("actor");
    let b = SyntheticActor::new(cfg).expect("actor");
    let (x, y) = (a.render(3), b.render(3));
    assert_eq!(x, y);
    let clean = actor().render(3);
    let diff: f32 = (&x[0] - &clean[0]).mapv(f32::abs).mean().unwrap_or(0.0);
    assert!(diff > 0.005 && diff < 0.05, "noise {diff}");
    assert!(!close(a.camera_gains[1], [1.0; 3]));
}

#[test]
fn unmodelled_deformation_moves_cheeks_in_a_smile_only() {
    let cfg = SyntheticConfig {
        unmodelled_deformation: true,
        ..SyntheticConfig::small()
    };
    let a = SyntheticActor::new(cfg).expect("actor");
    let smile = a
        .clips
        .iter()
        .find(|c| c.label.as_str() == "smile")
        .expect("smile");
    let mid = (smile.first + smile.last) / 2;
    let plain = actor().model_positions(mid);
    let moved = a.model_positions(mid);
    let max = plain
        .iter()
        .zip(&moved)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max);
    assert!(max > 0.001 && max < 0.005, "{max}");
    assert_eq!(actor().model_positions(0), a.model_positions(0));
}

#[test]
fn bad_configurations_are_typed_errors() {
    for cfg in [
        SyntheticConfig {
            triangles: 10,
            ..SyntheticConfig::small()
        },
        SyntheticConfig {
            texture_size: 0,
            ..SyntheticConfig::small()
        },
        SyntheticConfig {
            image_width: 0,
            ..SyntheticConfig::small()
        },
        SyntheticConfig {
            fps: f64::NAN,
            ..SyntheticConfig::small()
        },
        SyntheticConfig {
            script: vec![],
            ..SyntheticConfig::small()
        },
        SyntheticConfig {
            noise_sigma: -1.0,
            ..SyntheticConfig::small()
        },
        SyntheticConfig {
            supersample: 0,
            ..SyntheticConfig::small()
        },
        SyntheticConfig {
            camera_distance: 0.1,
            ..SyntheticConfig::small()
        },
    ] {
        let e = SyntheticActor::new(cfg).expect_err("invalid");
        assert!(
            matches!(e, facecore::CoreError::InvalidParameter { .. }),
            "{e}"
        );
    }
}

#[test]
fn total_frames_are_distributed_over_the_script() {
    for n in [6, 7, 100, 331, 1000] {
        let cfg = SyntheticConfig::default().with_total_frames(n);
        assert_eq!(cfg.script.iter().map(|c| c.frames).sum::<usize>(), n);
        assert!(cfg.script.iter().all(|c| c.frames >= 1));
    }
}

#[test]
fn a_dataset_written_from_the_actor_reads_back() {
    use facecore::dataset::{Dataset, DatasetWriter};
    let a = SyntheticActor::new(SyntheticConfig::small().with_frames_per_clip(1)).expect("actor");
    let dir = tempfile::tempdir().expect("temp dir");
    let w = DatasetWriter::create(dir.path(), &a.mesh, &a.rig, &a.clips).expect("writer");
    for f in 0..a.num_frames() {
        w.write_frame(f, &a.render(f), facecore::image::BitDepth::Eight)
            .expect("frame");
    }
    w.write_fiducials(&[a.keyframe(0)]).expect("fiducials");
    let ds = Dataset::open(dir.path()).expect("dataset reads back");
    assert_eq!(ds.num_frames, a.num_frames());
    assert_eq!(ds.mesh.triangles, a.mesh.triangles);
    assert_eq!(ds.mesh.uv_triangles, a.mesh.uv_triangles);
    let max_dev = ds
        .mesh
        .positions
        .iter()
        .zip(&a.mesh.positions)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max);
    assert!(max_dev < 1e-9, "vertex deviation {max_dev}");
    let jaw_dev = ds.mesh.blendshapes[0]
        .offsets
        .iter()
        .zip(&a.mesh.blendshapes[0].offsets)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max);
    assert!(jaw_dev < 1e-9, "jaw deviation {jaw_dev}");
    assert_eq!(ds.spans(), a.clips);
    for (c, d) in a.rig.cameras.iter().zip(&ds.rig.cameras) {
        let p = a.world_positions(0)[a.landmarks[0].vertex];
        let (u, v) = (c.project(&p).expect("front"), d.project(&p).expect("front"));
        assert!((u - v).norm() < 1e-6);
    }
    let frame = ds.read_frame(2).expect("frame 2");
    let orig = a.render(2);
    let err = (&frame[1] - &orig[1])
        .mapv(f32::abs)
        .fold(0.0f32, |m, &v| m.max(v));
    assert!(err <= 0.5 / 255.0 + 1e-6, "8-bit round trip error {err}");
}

/// A view rendered through a lens (the rasterizer projects through it) against the other route
/// to a distorted image: the same view rendered as a pinhole, then every output pixel remapped
/// through the inverse lens with bilinear sampling. Over the head (its silhouette left out) the
/// two agree far better than the pinhole render itself does, i.e. the lens render shows the
/// head where the lens puts it.
#[test]
fn a_view_through_a_lens_is_the_pinhole_view_remapped_through_it() {
    use facecore::image::{Image, psnr, sample_bilinear};
    use facecore::ndarray::Array2;
    let lens = facecore::synthetic::rig::WIDE_LENS;
    let cfg = |distortion| SyntheticConfig {
        camera_distance: 0.5,
        lighting_changes: false,
        distortion,
        ..SyntheticConfig::small()
    };
    let plain = SyntheticActor::new(cfg(facecore::Distortion::NONE)).expect("actor");
    let bent = SyntheticActor::new(cfg(lens)).expect("actor");
    let (cam, pin) = (&bent.rig.cameras[0], &plain.rig.cameras[0]);
    assert_eq!(cam.distortion, lens);
    let id = CameraId(0);
    let (seen, ideal) = (
        bent.render_camera(0, id).expect("render"),
        plain.render_camera(0, id).expect("render"),
    );
    let world = bent.world_positions(0);
    let coverage = |c: &facecore::Camera| {
        let mut buf = RasterBuffer::new(c.width, c.height);
        rasterize_view(c, &world, &bent.mesh.triangles, &mut buf, &mut Vec::new());
        buf
    };
    let (cov, cov_pin) = (coverage(cam), coverage(pin));
    let inside = |b: &RasterBuffer, r: usize, c: usize| {
        (r.saturating_sub(1)..=(r + 1).min(b.height - 1)).all(|rr| {
            (c.saturating_sub(1)..=(c + 1).min(b.width - 1))
                .all(|cc| b.tri[b.index(rr, cc)] != NO_TRIANGLE)
        })
    };
    let (h, w) = (cam.height, cam.width);
    let mut remapped = Image::zeros((h, w, 3));
    let mut mask = Array2::from_elem((h, w), false);
    let mut px = [0.0f32; 3];
    for r in 0..h {
        for c in 0..w {
            let u = facecore::nalgebra::Point2::new(c as f64, r as f64);
            let Some(v) = cam.undistort_pixel(&u) else {
                continue;
            };
            if !sample_bilinear(&ideal.view(), v.x, v.y, &mut px) {
                continue;
            }
            for k in 0..3 {
                remapped[[r, c, k]] = px[k];
            }
            let (vr, vc) = (v.y.round() as usize, v.x.round() as usize);
            mask[[r, c]] = inside(&cov, r, c) && vr < h && vc < w && inside(&cov_pin, vr, vc);
        }
    }
    let n = mask.iter().filter(|&&m| m).count();
    assert!(n > h * w / 20, "the head covers {n} pixels");
    let remap = psnr(&seen.view(), &remapped.view(), Some(&mask));
    let ignored = psnr(&seen.view(), &ideal.view(), Some(&mask));
    eprintln!(
        "lens render vs remapped pinhole render {remap:.2} dB; vs the pinhole render {ignored:.2} dB"
    );
    assert!(remap > 40.0, "{remap:.2} dB");
    assert!(
        remap > ignored + 6.0,
        "{remap:.2} dB against {ignored:.2} dB"
    );
}
