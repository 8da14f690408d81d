//! facecore::video: decoding a camera's video frame by frame through ffmpeg, against reading
//! the same frames as PNG files, at the synthetic capture's size (1280×720); throughput in
//! frames of one camera.
//!
//! The footage is 30 frames of the default synthetic actor's first camera, written as
//! `synthetic_capture --video` writes it (H.264, CRF 12, 4:2:0) and as 8-bit PNG files. Each
//! iteration reads all 30 in order, as tracking and texturing do: a fresh decoder each time,
//! so its start-up is in the figure. Needs `ffmpeg` and `ffprobe` on `PATH` (or
//! `FACEREANIM_FFMPEG`).
//!
//! Measured 2026-12-18, load average 6–7 on the 2 cores (`--warm-up-time 1
//! --measurement-time 10`): h264_in_order 727 ms for 30 frames (41 frames/s), png_in_order
//! 240 ms (125 frames/s). Most of the video's cost is ffmpeg's exact RGB conversion
//! (`accurate_rnd`): the ffmpeg command alone converts this camera's 330 frames in 4.7 s with
//! it and 0.9 s without, at 2.2× the conversion error (0.52 against 1.15 8-bit levels mean on
//! these frames).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use facecore::image::{BitDepth, load_image_sized, save_png};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::video::{VideoCodec, VideoReader, VideoTools, VideoWriter};
use std::hint::black_box;

/// Frames of the test footage.
const FRAMES: usize = 30;

fn video(c: &mut Criterion) {
    let actor = SyntheticActor::new(SyntheticConfig::default()).expect("actor");
    let (w, h) = (actor.config.image_width, actor.config.image_height);
    let tmp = tempfile::tempdir().expect("temp dir");
    let tools = VideoTools::from_env();
    let mp4 = tmp.path().join("cam0.mp4");
    let mut writer = VideoWriter::create(
        &tools,
        &mp4,
        (w, h),
        actor.config.fps,
        VideoCodec::default(),
        BitDepth::Eight,
    )
    .expect("encoder");
    for f in 0..FRAMES {
        let img = actor.render(f).swap_remove(0);
        save_png(
            tmp.path().join(format!("{f:06}.png")),
            &img,
            BitDepth::Eight,
        )
        .expect("png");
        writer.write_frame(&img).expect("encode");
    }
    writer.finish().expect("video");

    let mut group = c.benchmark_group("video");
    group.sample_size(10);
    group.throughput(Throughput::Elements(FRAMES as u64));
    let size = format!("{w}x{h}");
    group.bench_with_input(BenchmarkId::new("h264_in_order", &size), &mp4, |b, p| {
        b.iter(|| {
            let mut r = VideoReader::open(&tools, p).expect("reader");
            for f in 0..FRAMES {
                black_box(r.read_frame(f).expect("frame"));
            }
        });
    });
    group.bench_with_input(
        BenchmarkId::new("png_in_order", &size),
        tmp.path(),
        |b, d| {
            b.iter(|| {
                for f in 0..FRAMES {
                    let p = d.join(format!("{f:06}.png"));
                    black_box(load_image_sized(p, w, h, "frame").expect("png"));
                }
            });
        },
    );
    group.finish();
}

criterion_group!(benches, video);
criterion_main!(benches);
