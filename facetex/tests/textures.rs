//! Dynamic textures of the synthetic actor scored against its ground truth (true poses).
//!
//! Small sizes: 4 views of 320×240, a 256² texture, a few frames per clip.

use facecore::image::psnr;
use facecore::ndarray::Array2;
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{Image, NO_TRIANGLE, Pose};
use facetex::energy::EnergyConfig;
use facetex::mosaic::mosaic_from_layers_into;
use facetex::pipeline::seam_jump;
use facetex::{NO_LABEL, TexError, TextureBuilder, TextureConfig};

const SIZE: usize = 256;

fn config() -> SyntheticConfig {
    SyntheticConfig {
        triangles: 4_000,
        texture_size: SIZE,
        image_width: 320,
        image_height: 240,
        lighting_changes: false,
        ..SyntheticConfig::default()
    }
    .with_frames_per_clip(4)
}

fn actor(cfg: SyntheticConfig) -> SyntheticActor {
    SyntheticActor::new(cfg).expect("synthetic actor")
}

fn poses(a: &SyntheticActor, frames: std::ops::Range<usize>) -> Vec<Pose> {
    frames.map(|f| a.pose(f)).collect()
}

/// Mask of texels seen by their label's camera.
fn seen(labels: &[u16]) -> Array2<bool> {
    Array2::from_shape_fn((SIZE, SIZE), |(r, c)| labels[r * SIZE + c] != NO_LABEL)
}

/// Builds the textures of `frames` of the actor; returns, per frame, the final texture, the raw
/// mosaic (no colour matching, no Poisson), the texel labels and the clip report.
fn build(
    a: &SyntheticActor,
    frames: std::ops::Range<usize>,
    cfg: TextureConfig,
) -> (Vec<(Image, Image, Vec<u16>)>, facetex::ClipReport) {
    let mut b = TextureBuilder::new(&a.mesh, &a.rig, SIZE, cfg).expect("builder");
    let first = frames.start;
    let ps = poses(a, frames);
    let mut out = Vec::new();
    let rep = b
        .build_clip(
            &ps,
            |i| Ok(a.render(first + i)),
            |f| {
                let mut raw = Image::zeros((1, 1, 3));
                mosaic_from_layers_into(f.layers, f.texel_labels, &mut raw).expect("mosaic");
                out.push((f.texture.clone(), raw, f.texel_labels.to_vec()));
                Ok(())
            },
            |_, _| {},
        )
        .expect("clip");
    (out, rep)
}

fn mosaic_only() -> TextureConfig {
    TextureConfig {
        colour_match: false,
        poisson_blend: false,
        ..TextureConfig::default()
    }
}

#[test]
fn mosaic_psnr_against_the_true_texture() {
    let a = actor(config());
    let (frames, rep) = build(&a, 0..2, mosaic_only());
    for (f, (_tex, raw, labels)) in frames.iter().enumerate() {
        let truth = a.texture(f, SIZE);
        let mask = seen(labels);
        let p = psnr(&raw.view(), &truth.view(), Some(&mask));
        let seen_frac = mask.iter().filter(|&&v| v).count() as f64 / (SIZE * SIZE) as f64;
        eprintln!(
            "frame {f}: mosaic PSNR {p:.2} dB over {:.1}% of the texels",
            100.0 * seen_frac
        );
        assert!(p >= 35.0, "frame {f}: PSNR {p:.2} dB < 35 dB");
    }
    assert!(rep.labelling.energy.is_finite());
    // With noise (σ = 0.02), stated, not asserted beyond a loose floor.
    let noisy = actor(SyntheticConfig {
        noise_sigma: 0.02,
        ..config()
    });
    let (frames, _) = build(&noisy, 0..1, mosaic_only());
    let (_, raw, labels) = &frames[0];
    let p = psnr(
        &raw.view(),
        &noisy.texture(0, SIZE).view(),
        Some(&seen(labels)),
    );
    eprintln!("noise σ = 0.02: mosaic PSNR {p:.2} dB");
    assert!(p >= 25.0);
}

/// Frames as captured through a lens (a wide-angle OpenCV model, cameras close up so the face
/// moves by pixels): the mosaic sampled through the lens-aware projection is within 1.2× the
/// squared error of the same capture without a lens (a PSNR loss under 0.8 dB), and clearly
/// better than sampling the distorted frames as if the cameras were pinholes.
#[test]
fn mosaic_through_a_lens_is_as_good_as_without_one() {
    let lens = facecore::synthetic::rig::WIDE_LENS;
    let close = |distortion| SyntheticConfig {
        camera_distance: 0.5,
        distortion,
        ..config()
    };
    let score = |a: &SyntheticActor, rig: &facecore::Rig| {
        let mut b = TextureBuilder::new(&a.mesh, rig, SIZE, mosaic_only()).expect("builder");
        let mut p = 0.0;
        b.build_clip(
            &poses(a, 0..1),
            |_| Ok(a.render(0)),
            |f| {
                let mut raw = Image::zeros((1, 1, 3));
                mosaic_from_layers_into(f.layers, f.texel_labels, &mut raw).expect("mosaic");
                p = psnr(
                    &raw.view(),
                    &a.texture(0, SIZE).view(),
                    Some(&seen(f.texel_labels)),
                );
                Ok(())
            },
            |_, _| {},
        )
        .expect("clip");
        p
    };
    let plain = actor(close(facecore::Distortion::NONE));
    let distorted = actor(close(lens));
    let mut pinhole = distorted.rig.clone();
    for c in &mut pinhole.cameras {
        c.distortion = facecore::Distortion::NONE;
    }
    let (p0, p1) = (score(&plain, &plain.rig), score(&distorted, &distorted.rig));
    let p2 = score(&distorted, &pinhole);
    eprintln!(
        "mosaic PSNR: no lens {p0:.2} dB, through the lens {p1:.2} dB, lens ignored {p2:.2} dB"
    );
    assert!(
        p1 >= p0 - 10.0 * 1.2f64.log10(),
        "{p1:.2} dB against {p0:.2} dB"
    );
    assert!(p2 < p1 - 3.0, "ignoring the lens: {p2:.2} dB");
}

#[test]
fn colour_matching_and_poisson_reduce_seam_jumps_fivefold() {
    seam_jumps_fivefold(TextureConfig::default());
}

/// The same with the Poisson correction solved on a grid 2 and 4 times coarser (at 256², a
/// 64² grid for 4: coarser than the 256² grid the default uses at 1024²).
#[test]
fn a_coarse_poisson_correction_also_reduces_seam_jumps_fivefold() {
    for coarsening in [2, 4] {
        eprintln!("coarsening {coarsening}:");
        let mut cfg = TextureConfig::default();
        cfg.poisson.coarsening = coarsening;
        seam_jumps_fivefold(cfg);
    }
}

fn seam_jumps_fivefold(cfg: TextureConfig) {
    let a = actor(SyntheticConfig {
        camera_gains: true,
        ..config()
    });
    let (frames, rep) = build(&a, 0..2, cfg);
    for (f, (tex, raw, labels)) in frames.iter().enumerate() {
        // The plain jump across label seams includes the texture's own texel-to-texel change
        // (`natural`); the jump of the error against the true texture isolates the seam's
        // discontinuity (a global colour offset of the result has no jump).
        let truth = a.texture(f, SIZE);
        let (plain_before, plain_after) = (seam_jump(raw, labels), seam_jump(tex, labels));
        let natural = seam_jump(&truth, labels);
        let before = seam_jump(&(raw - &truth), labels);
        let after = seam_jump(&(tex - &truth), labels);
        eprintln!(
            "frame {f}: seam jump of the error {before:.4} → {after:.4} (ratio {:.1}); plain jump {plain_before:.4} → {plain_after:.4}, true texture {natural:.4}",
            before / after
        );
        assert!(before >= 5.0 * after, "frame {f}: {before:.4} → {after:.4}");
        assert!(
            plain_after <= 1.1 * natural,
            "no more jump than the texture itself has"
        );
    }
    eprintln!(
        "clip: raw {:.4}, colour matched {:.4}, final {:.4}",
        rep.seam_jump_raw, rep.seam_jump_before, rep.seam_jump_after
    );
}

#[test]
fn temporal_term_keeps_label_flicker_below_one_percent() {
    let a = actor(config().with_frames_per_clip(12));
    let n = 12;
    let ps = poses(&a, 0..n);
    let run = |eta: f64| {
        let mut b = TextureBuilder::new(
            &a.mesh,
            &a.rig,
            64,
            TextureConfig {
                energy: EnergyConfig {
                    eta,
                    window: 5,
                    lookahead: 2,
                    ..EnergyConfig::default()
                },
                poisson_blend: false,
                ..TextureConfig::default()
            },
        )
        .expect("builder");
        b.label_clip(&ps, |i| Ok(a.render(i)), |_| {})
            .expect("labels")
    };
    let with = run(EnergyConfig::default().eta);
    let without = run(0.0);
    eprintln!(
        "label flicker: {:.3}% per frame with η = {} (max {:.3}%), {:.3}% without (max {:.3}%)",
        100.0 * with.report.label_flicker,
        EnergyConfig::default().eta,
        100.0 * with.report.label_flicker_max,
        100.0 * without.report.label_flicker,
        100.0 * without.report.label_flicker_max
    );
    eprintln!(
        "energy with η: {:.2} = unary {:.2} + seam {:.2} + temporal {:.2}",
        with.report.energy, with.report.unary, with.report.seam, with.report.temporal
    );
    assert!(with.report.label_flicker_max <= 0.01);
    assert!(with.report.label_flicker <= without.report.label_flicker);
    let parts = with.report.unary + with.report.seam + with.report.temporal;
    assert!((with.report.energy - parts).abs() <= 1e-9 * parts.abs().max(1.0));
    assert_eq!(with.labels.len(), n);
}

#[test]
fn triangles_seen_by_no_camera_are_filled() {
    let a = actor(config());
    let still = a.still_texture(SIZE);
    let ps = poses(&a, 0..1);
    for use_still in [false, true] {
        let mut b =
            TextureBuilder::new(&a.mesh, &a.rig, SIZE, TextureConfig::default()).expect("builder");
        if use_still {
            b.set_still_texture(still.clone()).expect("still");
        }
        let mut got = None;
        b.build_clip(
            &ps,
            |i| Ok(a.render(i)),
            |f| {
                got = Some((
                    f.texture.clone(),
                    f.texel_labels.to_vec(),
                    f.report.hole_texels,
                ));
                Ok(())
            },
            |_, _| {},
        )
        .expect("clip");
        let (tex, labels, holes) = got.expect("one frame");
        assert!(
            holes > 1000,
            "the back of the head is seen by no camera: {holes} holes"
        );
        let map = b.texel_map();
        // The report's count against the last frame's own validity masks: a texel of a chart
        // is a hole when its label is none or its label's camera does not see it.
        let (_, valid) = b.layers();
        let counted = (0..SIZE * SIZE)
            .filter(|&i| {
                let l = labels[i];
                map.tri[i] != NO_TRIANGLE
                    && (l == NO_LABEL || !valid[l as usize][[i / SIZE, i % SIZE]])
            })
            .count();
        assert_eq!(holes, counted, "hole count (still texture: {use_still})");
        let hole = Array2::from_shape_fn((SIZE, SIZE), |(r, c)| {
            let i = r * SIZE + c;
            map.tri[i] != NO_TRIANGLE && labels[i] == NO_LABEL
        });
        assert!(tex.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)));
        let mean: f32 = hole
            .indexed_iter()
            .filter(|(_, h)| **h)
            .map(|((r, c), _)| tex[[r, c, 0]] + tex[[r, c, 1]] + tex[[r, c, 2]])
            .sum::<f32>()
            / (3 * holes) as f32;
        assert!(mean > 0.05, "holes are filled, not black (mean {mean})");
        if use_still {
            let p = psnr(&tex.view(), &still.view(), Some(&hole));
            eprintln!("holes against the still texture: {p:.1} dB");
            assert!(p > 25.0);
        }
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let a = actor(config().with_frames_per_clip(1));
    assert!(matches!(
        TextureBuilder::new(&a.mesh, &a.rig, 0, TextureConfig::default()),
        Err(TexError::InvalidParameter {
            name: "texture_size",
            ..
        })
    ));
    let mut b = TextureBuilder::new(&a.mesh, &a.rig, 64, mosaic_only()).expect("builder");
    // The head 5 m behind the cameras.
    let mut behind = a.pose(0);
    behind.translation.z += 5.0;
    let r = b.build_clip(&[behind], |i| Ok(a.render(i)), |_| Ok(()), |_, _| {});
    assert!(
        matches!(r, Err(TexError::HeadNotVisible { frame: 0 })),
        "{r:?}"
    );
    // Images of the wrong size, and too few.
    let small = vec![Image::zeros((10, 10, 3)); 4];
    let r = b.build_clip(
        &poses(&a, 0..1),
        |_| Ok(small.clone()),
        |_| Ok(()),
        |_, _| {},
    );
    assert!(
        matches!(
            r,
            Err(TexError::Shape(facecore::ShapeMismatch { expected, found: (10, 10, 3), .. }))
                if expected == (a.rig.cameras[0].width, a.rig.cameras[0].height, 3)
        ),
        "{r:?}"
    );
    let r = b.build_clip(
        &poses(&a, 0..1),
        |i| Ok(a.render(i)[..3].to_vec()),
        |_| Ok(()),
        |_, _| {},
    );
    assert!(
        matches!(
            r,
            Err(TexError::ImageCount {
                expected: 4,
                found: 3
            })
        ),
        "{r:?}"
    );
    let r = b.build_clip(&[], |i| Ok(a.render(i)), |_| Ok(()), |_, _| {});
    assert!(matches!(r, Err(TexError::PoseCount { .. })), "{r:?}");
}

/// Triangles `pick` of the actor's mesh, each given its own three vertices and UVs: no edge is
/// shared.
fn triangle_soup(mesh: &facecore::TriMesh, pick: impl Iterator<Item = usize>) -> facecore::TriMesh {
    let (mut p, mut uv, mut t, mut ut) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut from = Vec::new();
    for f in pick {
        let (tri, utri) = (mesh.triangles[f], mesh.uv_triangles[f]);
        let base = p.len() as u32;
        for k in 0..3 {
            p.push(mesh.positions[tri[k] as usize]);
            uv.push(mesh.uvs[utri[k] as usize]);
            from.push(tri[k] as usize);
        }
        t.push([base, base + 1, base + 2]);
        ut.push([base, base + 1, base + 2]);
    }
    let mut soup = facecore::TriMesh::new(p, uv, t, ut).expect("soup");
    for b in &mesh.blendshapes {
        soup.add_blendshape(facecore::Blendshape {
            name: b.name.clone(),
            offsets: from.iter().map(|&v| b.offsets[v]).collect(),
        })
        .expect("blendshape");
    }
    soup
}

#[test]
fn meshes_without_shared_edges_are_textured_without_a_seam_term() {
    let a = actor(config().with_frames_per_clip(1));
    let nt = a.mesh.num_triangles();
    let mut meshes = vec![triangle_soup(&a.mesh, 0..nt)];
    // Single triangles around the head: some face a camera, some none.
    meshes.extend((0..8).map(|j| triangle_soup(&a.mesh, std::iter::once(j * nt / 8))));
    let mut textured = 0;
    for mesh in &meshes {
        assert!(mesh.shared_edges().is_empty());
        for cfg in [mosaic_only(), TextureConfig::default()] {
            // A single triangle may cover no texel centre: a typed error as well.
            let mut b = match TextureBuilder::new(mesh, &a.rig, SIZE, cfg) {
                Ok(b) => b,
                Err(TexError::InvalidParameter { .. }) if mesh.num_triangles() == 1 => continue,
                Err(e) => panic!("builder: {e:?}"),
            };
            let mut frames = 0;
            let r = b.build_clip(
                &poses(&a, 0..2),
                |i| Ok(a.render(i)),
                |f| {
                    assert!(f.texture.iter().all(|v| v.is_finite()));
                    frames += 1;
                    Ok(())
                },
                |_, _| {},
            );
            // A triangle facing away from every camera gets the typed outcome.
            match r {
                Ok(rep) => {
                    assert_eq!(frames, 2);
                    assert!(rep.labelling.energy.is_finite());
                    assert!(
                        rep.labelling.seam.abs() < 1e-12,
                        "no shared edge, no seam cost"
                    );
                    textured += 1;
                }
                Err(e) => assert!(matches!(e, TexError::HeadNotVisible { .. }), "{e:?}"),
            }
        }
    }
    assert!(
        textured >= 4,
        "the soup and some single triangles are textured: {textured}"
    );
}
