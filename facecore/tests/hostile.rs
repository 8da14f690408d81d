//! Hostile input, by class: each test feeds one class of malformed or malicious input to the
//! reader that owns it and checks for the typed error (never a panic, never a write outside the
//! output folder). The table in `docs/robustness.md` points here.
#![cfg(feature = "synthetic")]

use std::path::{Path, PathBuf};

use facecore::clip::{Label, TextureClip, parse_clip_annotations};
use facecore::image::{BitDepth, Image, decode_image, encode_png, load_image_sized};
use facecore::obj::{check_uv_layout, parse_obj};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{ClipSpan, CoreError, Dataset, ShapeMismatch};

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// CRC-32 (IEEE) as PNG chunks use it.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A valid small PNG whose header is rewritten to declare `w × h` (with a correct CRC).
fn png_declaring(w: u32, h: u32) -> Result<Vec<u8>, CoreError> {
    let img = Image::from_elem((4, 4, 3), 0.5);
    let mut png = encode_png(&img, BitDepth::Eight)?;
    // Signature (8), length (4), "IHDR" (4), width (4), height (4), … CRC over type + data.
    png[16..20].copy_from_slice(&w.to_be_bytes());
    png[20..24].copy_from_slice(&h.to_be_bytes());
    let crc = crc32(&png[12..29]);
    png[29..33].copy_from_slice(&crc.to_be_bytes());
    Ok(png)
}

#[test]
fn a_png_declaring_a_huge_size_is_refused_from_its_header() -> TestResult {
    let p = Path::new("huge.png");
    let png = png_declaring(12_000, 12_000)?;
    assert!(png.len() < 200, "a small file");
    match decode_image(&png, p, None) {
        Err(CoreError::TooLarge { found, limit, .. }) => assert!(found > limit),
        other => panic!("expected TooLarge, got {other:?}"),
    }
    // Against an expected size, the header alone decides (the data is 4×4).
    match decode_image(&png_declaring(640, 360)?, p, Some((320, 180, "frame"))) {
        Err(CoreError::Shape(ShapeMismatch {
            what,
            expected: (320, 180, 1),
            found: (640, 360, 1),
        })) => assert_eq!(what, "frame"),
        other => panic!("expected a shape mismatch, got {other:?}"),
    }
    // A header that agrees with its 4×4 data decodes.
    assert_eq!(
        decode_image(&png_declaring(4, 4)?, p, None)?.dim(),
        (4, 4, 3)
    );
    Ok(())
}

#[test]
fn truncated_and_corrupt_images_are_typed_errors() -> TestResult {
    let img = Image::from_shape_fn((16, 16, 3), |(r, c, k)| ((r + c + k) % 5) as f32 / 4.0);
    let png = encode_png(&img, BitDepth::Eight)?;
    let p = Path::new("t.png");
    for cut in [0, 8, 20, 33, png.len() / 2, png.len() - 13] {
        assert!(
            matches!(
                decode_image(&png[..cut], p, None),
                Err(CoreError::Image { .. } | CoreError::Io { .. })
            ),
            "cut at {cut}"
        );
    }
    let dir = tempfile::tempdir()?;
    let f = dir.path().join("frame.png");
    std::fs::write(&f, &png[..png.len() / 2])?;
    assert!(load_image_sized(&f, 16, 16, "frame").is_err());
    Ok(())
}

#[test]
fn labels_outside_the_safe_set_are_refused_where_clips_are_read() {
    for bad in ["../../etc", "a/b", "..", ".", "a\\b", "x:y", "é", ".hidden"] {
        assert!(
            matches!(Label::new(bad), Err(CoreError::UnsafeName { .. })),
            "{bad:?}"
        );
        let text = format!("neutral 0 9\n{bad} 10 19\n");
        match parse_clip_annotations(&text) {
            Err(CoreError::Clip { message }) => {
                assert!(message.contains("line 2"), "{message}");
                assert!(message.contains("A–Z"), "says what is allowed: {message}");
            }
            Err(CoreError::UnsafeName { .. }) => {}
            other => panic!("{bad:?}: {other:?}"),
        }
    }
    // Labels also come from JSON (clip.json): the same check.
    assert!(serde_json::from_str::<Label>("\"../x\"").is_err());
}

#[test]
fn a_byte_order_mark_is_skipped_in_text_files() -> TestResult {
    let clips = parse_clip_annotations("\u{feff}neutral 0 9\nsmile 10 19\n")?;
    assert_eq!(clips[0].span.label.as_str(), "neutral");
    let obj = "\u{feff}v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n";
    let mesh = parse_obj(obj, Path::new("bom.obj"))?;
    assert_eq!(mesh.num_vertices(), 3, "the first v line is kept");
    Ok(())
}

#[test]
fn absurd_coordinates_and_degenerate_uvs_are_refused_when_the_mesh_loads() -> TestResult {
    let tri = |v: &str, vt: &str| {
        format!("v {v}\nv 1 0 0\nv 0 1 0\nvt {vt}\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    };
    for v in ["1e30 0 0", "0 -1e10 0", "nan 0 0", "0 0 inf"] {
        assert!(
            matches!(
                parse_obj(&tri(v, "0 0"), Path::new("m.obj")),
                Err(CoreError::Obj { line: 1, .. })
            ),
            "{v}"
        );
    }
    // All UVs on one point, on a line, or outside the unit square.
    for uvs in [
        "vt 0.5 0.5\nvt 0.5 0.5\nvt 0.5 0.5\n",
        "vt 0 0\nvt 0.5 0.5\nvt 1 1\n",
        "vt 2 2\nvt 3 2\nvt 2 3\n",
    ] {
        let text = format!("v 0 0 0\nv 1 0 0\nv 0 1 0\n{uvs}f 1/1 2/2 3/3\n");
        let mesh = parse_obj(&text, Path::new("m.obj"))?;
        assert!(
            matches!(check_uv_layout(&mesh), Err(CoreError::InvalidMesh { .. })),
            "{uvs}"
        );
    }
    check_uv_layout(&parse_obj(&tri("0 0 0", "0 0"), Path::new("m.obj"))?)?;
    Ok(())
}

/// A small synthetic capture on disk.
fn capture(dir: &Path) -> Result<PathBuf, CoreError> {
    let a = SyntheticActor::new(
        SyntheticConfig::small()
            .with_frames_per_clip(1)
            .with_image_size(64, 48),
    )?;
    let root = dir.join("capture");
    a.write_dataset(&root, 32, |_, _| {})?;
    Ok(root)
}

#[test]
fn camera_names_that_are_not_safe_folder_names_are_refused_when_the_dataset_opens() -> TestResult {
    let tmp = tempfile::tempdir()?;
    let root = capture(tmp.path())?;
    let names: Vec<String> = Dataset::open(&root)?
        .rig
        .cameras
        .iter()
        .map(|c| c.name.clone())
        .collect();
    let rig = std::fs::read_to_string(root.join("rig.json"))?;
    let (first, second) = (&names[0], &names[1]);
    for bad in ["..", ".", "../frames", "a/b", ""] {
        let edited = rig.replacen(&format!("\"{first}\""), &format!("\"{bad}\""), 1);
        std::fs::write(root.join("rig.json"), &edited)?;
        match Dataset::open(&root) {
            Err(CoreError::UnsafeName { what, .. }) => assert_eq!(what, "camera name"),
            // The rig itself refuses path separators and empty names.
            Err(CoreError::InvalidCamera { .. }) if bad.is_empty() || bad.contains('/') => {}
            other => panic!("{bad:?}: {other:?}"),
        }
    }
    // A camera named twice.
    let edited = rig.replacen(&format!("\"{second}\""), &format!("\"{first}\""), 1);
    std::fs::write(root.join("rig.json"), &edited)?;
    assert!(matches!(
        Dataset::open(&root),
        Err(CoreError::InvalidCamera { .. })
    ));
    Ok(())
}

#[test]
fn frames_whose_header_disagrees_with_the_rig_are_refused_before_decoding() -> TestResult {
    let tmp = tempfile::tempdir()?;
    let root = capture(tmp.path())?;
    let ds = Dataset::open(&root)?;
    std::fs::write(ds.frame_path(0, 0), png_declaring(12_000, 12_000)?)?;
    match ds.read_frame(0) {
        Err(CoreError::Shape(ShapeMismatch {
            expected, found, ..
        })) => {
            assert_eq!(expected, (64, 48, 1));
            assert_eq!(found, (12_000, 12_000, 1));
        }
        other => panic!("expected a shape mismatch, got {other:?}"),
    }
    Ok(())
}

#[test]
fn an_interrupted_texture_clip_never_looks_complete() -> TestResult {
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path().join("clip");
    let span = ClipSpan::new(Label::new("smile")?, 0, 9)?;
    let img = Image::from_elem((16, 16, 3), 0.25);
    let mut clip = TextureClip::create(&dir, &span, 16, 16)?;
    for _ in 0..5 {
        clip.push_frame(&img, BitDepth::Eight)?;
    }
    // Interrupted before `finish`: refused.
    assert!(matches!(
        TextureClip::open(&dir),
        Err(CoreError::Clip { .. })
    ));
    clip.finish()?;
    assert_eq!(TextureClip::open(&dir)?.manifest.frames, 5);
    // A second, shorter clip in the same folder leaves no stale frame behind.
    let mut clip = TextureClip::create(&dir, &span, 16, 16)?;
    clip.push_frame(&img, BitDepth::Eight)?;
    clip.finish()?;
    assert!(!dir.join("000001.png").exists() && !dir.join("000004.png").exists());
    assert!(matches!(
        TextureClip::create(tmp.path().join("big"), &span, 100_000, 100_000),
        Err(CoreError::TooLarge { .. })
    ));
    Ok(())
}

#[test]
fn size_options_beyond_their_bounds_are_refused_before_allocation() {
    let big = SyntheticConfig::small().with_image_size(100_000, 100_000);
    assert!(matches!(
        SyntheticActor::new(big),
        Err(CoreError::TooLarge { .. })
    ));
    assert!(SyntheticConfig::small().try_with_total_frames(0).is_err());
    assert!(matches!(
        SyntheticConfig::small().try_with_total_frames(usize::MAX),
        Err(CoreError::TooLarge { .. })
    ));
    let big_tex = SyntheticConfig {
        texture_size: 8192,
        ..SyntheticConfig::small()
    };
    assert!(SyntheticActor::new(big_tex).is_err());
}
