//! The whole pipeline at a small size, scored against the synthetic actor's ground truth.

use examples::pipeline::{PipelineConfig, ViewMode, run};
use facecore::export::Manifest;
use facecore::render::View;
use facecore::synthetic::SyntheticConfig;

#[test]
fn end_to_end_reanimation_meets_its_quality_figures() {
    let dir = tempfile::tempdir().expect("tmp");
    let cfg = PipelineConfig {
        out: dir.path().to_path_buf(),
        sequence: "neutral:0.5s smile talk surprise neutral:0.5s".into(),
        texture_size: 128,
        // 4 bounding radii: 0.5 m from the synthetic head.
        view: ViewMode::Fixed(View {
            yaw_deg: 20.0,
            pitch_deg: 5.0,
            distance: 4.0,
        }),
        render_width: 96,
        render_height: 96,
        synthetic: SyntheticConfig {
            camera_gains: true,
            ..SyntheticConfig::small().with_frames_per_clip(16)
        },
        quiet: true,
        ..PipelineConfig::default()
    };
    let r = run(&cfg).expect("pipeline runs");
    // Tracking against the true poses (noise-free synthetic frames).
    assert_eq!(r.tracking.lost_frames, 0);
    // The synthetic keyframe's fiducials are exact: the fit keeps every one.
    assert!(
        r.tracking.dropped_fiducials.is_empty(),
        "{:?}",
        r.tracking.dropped_fiducials
    );
    assert!(
        r.tracking.mean_reprojection_px < 0.3,
        "reprojection {} px",
        r.tracking.mean_reprojection_px
    );
    assert!(
        r.tracking.jaw_abs_err < 0.03,
        "jaw error {}",
        r.tracking.jaw_abs_err
    );
    // Mosaics against the true textures.
    let psnr = r
        .textures
        .psnr_db
        .expect("the synthetic actor has true textures");
    assert!(psnr > 28.0, "PSNR {psnr} dB");
    assert!(
        r.textures.seam_reduction > 1.0,
        "seams not reduced: {}",
        r.textures.seam_reduction
    );
    // The played clips were brought to the first clip's lighting (the synthetic actor changes
    // the light per clip; faceblend's tests check the gains against the true lights).
    assert!(
        r.textures
            .lighting_gains
            .iter()
            .filter(|g| g.iter().any(|v| (v - 1.0).abs() > 0.03))
            .count()
            >= 2,
        "{:?}",
        r.textures.lighting_gains
    );
    // The schedule: 0.5 s of neutral at both ends at 30 fps and the three clips between.
    assert!(
        r.transitions.count >= 3,
        "{} transitions",
        r.transitions.count
    );
    // Blended transitions change far less per frame than a hard cut, and at most 1.5× the
    // clips' own largest per-frame change.
    assert!(
        r.transitions.max_change_ratio < r.transitions.hard_cut_ratio,
        "{:?}",
        r.transitions
    );
    assert!(r.transitions.max_change_ratio <= 1.5, "{:?}", r.transitions);
    // Everything a user is promised was written.
    for f in [
        "report.json",
        "reanimation.gif",
        "transition.png",
        "poses.json",
        "export/head.glb",
        "export/head.obj",
        "export/head.mtl",
        "export/manifest.json",
        "frames/render/000000.png",
        "frames/textures/000000.png",
    ] {
        assert!(dir.path().join(f).is_file(), "{f} missing");
    }
    let manifest = Manifest::load(dir.path().join("export/manifest.json")).expect("manifest");
    assert_eq!(manifest.frames, r.transitions.output_frames);
    assert_eq!(manifest.mesh.morph_targets, vec!["jaw".to_string()]);
    assert_eq!(manifest.weights.len(), r.transitions.output_frames);
    // The jaw moves over the output (the synthetic actor talks and smiles).
    let jaw: Vec<f64> = manifest.weights.iter().map(|w| w[0]).collect();
    let (lo, hi) = jaw
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    assert!(hi - lo > 0.1, "jaw range {lo}..{hi}");
}

#[test]
fn bad_requests_fail_before_any_work() {
    let dir = tempfile::tempdir().expect("tmp");
    let cfg = PipelineConfig {
        out: dir.path().to_path_buf(),
        sequence: "neutral:abc".into(),
        quiet: true,
        ..PipelineConfig::default()
    };
    assert!(run(&cfg).is_err());
    assert!(
        !dir.path().join("dataset").exists(),
        "no capture was made for a bad request"
    );
    let missing = PipelineConfig {
        out: dir.path().to_path_buf(),
        dataset: Some(dir.path().join("nope")),
        quiet: true,
        ..PipelineConfig::default()
    };
    assert!(run(&missing).is_err());
}

#[test]
fn bad_options_fail_before_any_work() {
    let dir = tempfile::tempdir().expect("tmp");
    let base = PipelineConfig {
        out: dir.path().join("out"),
        quiet: true,
        ..PipelineConfig::default()
    };
    let fixed = |yaw_deg, pitch_deg, distance| {
        ViewMode::Fixed(View {
            yaw_deg,
            pitch_deg,
            distance,
        })
    };
    let bad = [
        (
            "gimbal",
            PipelineConfig {
                view: fixed(0.0, 90.0, 0.5),
                ..base.clone()
            },
        ),
        (
            "inside the head",
            PipelineConfig {
                view: fixed(0.0, 0.0, 0.01),
                ..base.clone()
            },
        ),
        (
            "far away",
            PipelineConfig {
                view: fixed(0.0, 0.0, 1e9),
                ..base.clone()
            },
        ),
        (
            "texture size",
            PipelineConfig {
                texture_size: 100_000,
                ..base.clone()
            },
        ),
        (
            "render size",
            PipelineConfig {
                render_width: 100_000,
                render_height: 100_000,
                ..base.clone()
            },
        ),
        (
            "fps",
            PipelineConfig {
                fps: Some(f64::NAN),
                ..base.clone()
            },
        ),
    ];
    for (what, cfg) in bad {
        assert!(run(&cfg).is_err(), "{what}");
        assert!(!cfg.out.exists(), "{what}: nothing written");
    }
    // A folder the tool did not create is refused and left as it was.
    let user = dir.path().join("user");
    std::fs::create_dir_all(&user).expect("mkdir");
    std::fs::write(user.join("precious.txt"), "mine").expect("write");
    let cfg = PipelineConfig {
        out: user.clone(),
        ..base.clone()
    };
    let err = run(&cfg).expect_err("refused");
    assert!(err.to_string().contains("did not write"), "{err}");
    assert_eq!(
        std::fs::read_to_string(user.join("precious.txt")).expect("read"),
        "mine"
    );
    assert!(!user.join("dataset").exists());
}
