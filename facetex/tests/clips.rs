//! The texture-clip path on datasets of the synthetic actor written to disk: clips read back
//! with the right frames and size, lighting normalisation undoes a known gain, PSNR over seen
//! texels against the true texture, and bad input gets typed errors before anything is written.

use std::path::Path;

use facecore::image::BitDepth;
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{ClipSpan, Dataset, DatasetWriter, FrameSource, Image, Label, Pose, TextureClip};
use facetex::ndarray::Array2;
use facetex::{
    ClipsConfig, ClipsJob, TexError, TextureConfig, TruthFn, mean_abs_change, write_texture_clips,
};

const SIZE: usize = 96;

fn config() -> SyntheticConfig {
    SyntheticConfig {
        triangles: 3_000,
        texture_size: SIZE,
        lighting_changes: false,
        ..SyntheticConfig::default().with_image_size(240, 180)
    }
    .with_frames_per_clip(2)
}

fn actor() -> SyntheticActor {
    SyntheticActor::new(config()).expect("synthetic actor")
}

/// The actor's capture in `dir`, with the true poses.
fn dataset(a: &SyntheticActor, dir: &Path) -> (Dataset, Vec<Pose>) {
    a.write_dataset(dir, SIZE, |_, _| {}).expect("dataset");
    let ds = Dataset::open(dir).expect("open");
    let poses = (0..ds.num_frames).map(|f| a.pose(f)).collect();
    (ds, poses)
}

/// The clips written read back with the frames of their spans at the texture size, the clips
/// not built are empty folders, and the PSNR over the texels some camera sees against the true
/// texture is at least 35 dB (38.4 measured: the final texture after colour matching and
/// Poisson, at 96² texels from 240×180 views).
#[test]
fn clips_are_written_read_back_and_scored() {
    let a = actor();
    let tmp = tempfile::tempdir().expect("tmp");
    let (ds, poses) = dataset(&a, &tmp.path().join("capture"));
    let spans = ds.spans();
    let build: Vec<bool> = (0..spans.len()).map(|i| i % 2 == 0).collect();
    let out = tmp.path().join("textures");
    let job = ClipsJob {
        poses: &poses,
        spans: &spans,
        build: Some(&build),
        out_dir: &out,
    };
    let (mut truth_calls, mut passes) = (0, 0);
    // The truth source, inline: no annotations needed.
    let report = write_texture_clips(
        &ds,
        SIZE,
        ClipsConfig::default(),
        &job,
        Some(&mut |f, size| {
            truth_calls += 1;
            Ok(a.texture(f, size))
        }),
        |_| passes += 1,
    )
    .expect("clips");
    assert_eq!(passes, 2 * job.frames());
    assert_eq!(truth_calls, job.frames());
    assert_eq!(report.clips.len(), spans.len());
    for (i, (written, span)) in report.clips.iter().zip(&spans).enumerate() {
        let dir = out.join(format!("{i:02}_{}", span.label));
        assert_eq!(written.clip.dir, dir);
        let back = TextureClip::open(&dir).expect("reopen");
        let want = if build[i] { span.len() } else { 0 };
        assert_eq!(back.len(), want, "clip {i}");
        assert_eq!(written.scores.is_some(), build[i]);
        assert_eq!((back.manifest.width, back.manifest.height), (SIZE, SIZE));
        assert_eq!(back.manifest.first, span.first);
        for f in 0..back.len() {
            assert_eq!(back.frame(f).expect("frame").dim(), (SIZE, SIZE, 3));
        }
    }
    let summary = report.summary();
    assert_eq!(summary.clips, build.iter().filter(|b| **b).count());
    assert_eq!(summary.frames, job.frames());
    let psnr = summary.psnr_db.expect("scored");
    eprintln!("clip path: PSNR over seen texels {psnr:.2} dB, {summary:?}");
    assert!(psnr >= 35.0, "PSNR {psnr:.2} dB < 35 dB");
    assert!(summary.seam_jump_after < summary.seam_jump_raw);
    // Without lighting changes every gain is close to 1.
    for g in summary.lighting_gains.iter().flatten() {
        assert!((g - 1.0).abs() < 0.05, "{:?}", summary.lighting_gains);
    }
}

/// Two clips of the same frames, the second under a light 1.2 times as bright: with the
/// normalisation its gain is 1/1.2 within 1 % and its frames as written come back to the
/// first clip's within 0.5 grey levels (mean over the texels in the charts); without it they differ by
/// about 0.05 (13 grey levels).
#[test]
fn lighting_normalisation_undoes_a_known_gain() {
    let a = actor();
    let tmp = tempfile::tempdir().expect("tmp");
    let dir = tmp.path().join("capture");
    let spans = vec![
        ClipSpan::new(Label::new("dim").expect("label"), 0, 1).expect("span"),
        ClipSpan::new(Label::new("bright").expect("label"), 2, 3).expect("span"),
    ];
    let w = DatasetWriter::create(&dir, &a.mesh, &a.rig, &spans).expect("writer");
    // Darkened first so that 1.2 × stays below 1 and nothing clips.
    const BASE: f32 = 0.7;
    const LIGHT: f32 = 1.2;
    for f in 0..2 {
        let images = a.render(f);
        let scale = |s: f32| -> Vec<Image> { images.iter().map(|i| i.mapv(|v| v * s)).collect() };
        w.write_frame(f, &scale(BASE), BitDepth::Sixteen)
            .expect("frame");
        w.write_frame(f + 2, &scale(BASE * LIGHT), BitDepth::Sixteen)
            .expect("frame");
    }
    let ds = Dataset::open(&dir).expect("open");
    let poses: Vec<Pose> = [0, 1, 0, 1].iter().map(|&f| a.pose(f)).collect();
    let run = |normalise: bool| {
        let out = tmp.path().join(format!("textures_{normalise}"));
        let job = ClipsJob {
            poses: &poses,
            spans: &spans,
            build: None,
            out_dir: &out,
        };
        let cfg = ClipsConfig {
            normalise_lighting: normalise,
            bit_depth: BitDepth::Sixteen,
            ..ClipsConfig::default()
        };
        write_texture_clips(&ds, SIZE, cfg, &job, None, |_| {}).expect("clips")
    };
    let inside = {
        let map = facecore::TexelMap::new(&ds.mesh, SIZE, SIZE).expect("map");
        map.valid_mask()
    };
    let difference = |report: &facetex::ClipsReport| {
        let clips = report.texture_clips();
        (0..2)
            .map(|f| {
                let (d, b) = (
                    clips[0].frame(f).expect("dim"),
                    clips[1].frame(f).expect("bright"),
                );
                mean_abs_change(&d, &b, &inside).expect("change")
            })
            .fold(0.0f64, f64::max)
    };
    let on = run(true);
    let gains = on.summary().lighting_gains;
    assert!(
        gains[0].iter().all(|&g| (g - 1.0).abs() < 1e-6),
        "{gains:?}"
    );
    for &g in &gains[1] {
        assert!(
            (g * LIGHT - 1.0).abs() < 0.01,
            "gain {g}, want {}",
            1.0 / LIGHT
        );
    }
    let d_on = difference(&on);
    let d_off = difference(&run(false));
    eprintln!("clip under 1.2× light against the reference: {d_on:.5} normalised, {d_off:.5} not");
    assert!(d_on < 0.5 / 255.0, "{d_on}");
    assert!(
        d_off > 0.03,
        "{d_off}: the test's light change is too small to fail"
    );
}

/// Bad input is a typed error naming the clip, and nothing is written; a truth of the wrong
/// size and a failing truth source are typed errors too.
#[test]
fn bad_input_gets_typed_errors() {
    let a = actor();
    let tmp = tempfile::tempdir().expect("tmp");
    let (ds, poses) = dataset(&a, &tmp.path().join("capture"));
    let spans = ds.spans();
    let out = tmp.path().join("textures");
    let job = ClipsJob {
        poses: &poses[..3],
        spans: &spans,
        build: None,
        out_dir: &out,
    };
    let cfg = ClipsConfig {
        texture: TextureConfig {
            poisson_blend: false,
            ..TextureConfig::default()
        },
        ..ClipsConfig::default()
    };
    let r = write_texture_clips(&ds, SIZE, cfg.clone(), &job, None, |_| {});
    assert!(
        matches!(
            r,
            Err(TexError::ClipFrames {
                index: 1,
                poses: 3,
                ..
            })
        ),
        "{r:?}"
    );
    assert!(!out.exists(), "nothing is written before the checks pass");
    let flags = [true];
    let r = write_texture_clips(
        &ds,
        SIZE,
        cfg.clone(),
        &ClipsJob {
            poses: &poses,
            build: Some(&flags),
            ..job
        },
        None,
        |_| {},
    );
    assert!(
        matches!(r, Err(TexError::InvalidParameter { name: "build", .. })),
        "{r:?}"
    );
    // A label that names a folder outside the output cannot even be made.
    assert!(Label::new("../up").is_err());

    let one = &spans[..1];
    let job = ClipsJob {
        poses: &poses,
        spans: one,
        ..job
    };
    let truth: &mut TruthFn<'_> = &mut |f, _| Ok(a.texture(f, SIZE / 2));
    let r = write_texture_clips(&ds, SIZE, cfg.clone(), &job, Some(truth), |_| {});
    assert!(matches!(r, Err(TexError::Shape(_))), "{r:?}");
    let truth: &mut TruthFn<'_> =
        &mut |_, _| Err(std::io::Error::other("no truth on this machine"))?;
    let r = write_texture_clips(&ds, SIZE, cfg, &job, Some(truth), |_| {});
    match r {
        Err(TexError::Callback { source }) => {
            assert!(
                source.downcast_ref::<std::io::Error>().is_some(),
                "{source}"
            )
        }
        other => panic!("{other:?}"),
    }
    // Nothing seen at all is no score, not NaN.
    let nothing = Array2::from_elem((SIZE, SIZE), false);
    let t = a.texture(0, SIZE);
    assert_eq!(facetex::psnr_seen(&t, &t, &nothing).expect("psnr"), None);
}
