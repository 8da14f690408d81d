//! The whole per-frame dynamic texture of facetex on the synthetic actor: 4 views of 1280×720
//! into a 1024² texture (target: < 100 ms per frame).
//!
//! Groups:
//! - `facetex/clip`: the whole per-frame texture — `TextureBuilder::build_clip`
//!   on the clip of `CLIP` frames end to end (labelling, then every frame's texture; frames
//!   lent, not cloned; emit does nothing), reported per clip: divide by `CLIP`. Its printed
//!   split is the median labelling and texturing time per frame;
//! - `facetex/frame`: one texture frame after labelling — `TextureBuilder::texture_frame`,
//!   mosaic first: visibility, validity, each texel sampled (and colour mapped) only from the
//!   cameras it needs, Poisson solve with the holes taken from the still texture (as
//!   `build_textures` and `reanimate` do with the dataset's `still_texture.png`). Its printed
//!   split: "sampling" includes the per-sample colour map; "colour" is the raw seam jump, plus
//!   on frame 0 the estimate of the colour transfer (once per clip) and its application;
//! - `facetex/frame_smooth_fill`: the same without a still texture: the holes take the smooth
//!   fill of the mosaic, which costs a mosaic and a fill per frame on top;
//! - `facetex/label_clip`: costs and windowed alpha-expansion of a clip of `CLIP` frames,
//!   reported per clip (divide by `CLIP` for the amortised per-frame share; the frames are
//!   rendered once beforehand and lent to `label_clip`, so neither rendering nor copying
//!   frames is timed — before `label_clip` took borrowed frames, every frame's four images,
//!   44 MB, were cloned inside the timed loop);
//! - `facetex/layers`: visibility and four whole layers (the full path's sampling, for
//!   comparison).
//!
//! Set `FACETEX_BENCH_SMALL=1` for 640×360 views into a 512² texture (quick runs), and
//! `FACETEX_BENCH_FRAMES=n` to texture `n` frames untimed and exit (instruction counts;
//! `FACETEX_BENCH_CLIPS=n` labels the clip `n` times, `FACETEX_BENCH_BUILDS=n` builds it).
use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{Image, Pose};
use facetex::facecore::Par;
use facetex::mosaic::{PosedMesh, sample_layers_into};
use facetex::visibility::{
    Visibility, VisibilityBuffers, VisibilityConfig, compute_visibility_into,
};
use facetex::{TextureBuilder, TextureConfig};

/// Frames of the labelled clip.
const CLIP: usize = 8;

fn sizes() -> (usize, usize, usize) {
    if std::env::var_os("FACETEX_BENCH_SMALL").is_some() {
        (640, 360, 512)
    } else {
        (1280, 720, 1024)
    }
}

fn bench(c: &mut Criterion) {
    let (w, h, size) = sizes();
    let actor = SyntheticActor::new(
        SyntheticConfig {
            camera_gains: true,
            ..SyntheticConfig::default()
        }
        .with_image_size(w, h)
        .with_frames_per_clip(CLIP),
    )
    .expect("synthetic actor");
    let frames: Vec<Vec<Image>> = (0..CLIP).map(|f| actor.render(f)).collect();
    let poses: Vec<Pose> = (0..CLIP).map(|f| actor.pose(f)).collect();
    let mut builder = TextureBuilder::new(&actor.mesh, &actor.rig, size, TextureConfig::default())
        .expect("builder");
    builder
        .set_still_texture(actor.still_texture(size))
        .expect("still texture");
    let labels = builder
        .label_clip(&poses, |i| Ok(frames[i].as_slice()), |_| {})
        .expect("labels");
    let r = &labels.report;
    eprintln!(
        "facetex clip labels: energy {:.6} = unary {:.6} + seam {:.6} + temporal {:.6}, \
         flicker {:.5}, {} windows, {} cycles",
        r.energy, r.unary, r.seam, r.temporal, r.label_flicker, r.windows, r.cycles
    );
    let id = format!("{w}x{h}x4_to_{size}");
    // One frame's own split of the time (the bench below times the whole frame).
    for f in 0..2 {
        let r = builder
            .texture_frame(&poses[f], &frames[f], &labels.labels[f])
            .expect("frame");
        eprintln!(
            "facetex frame {f}: sampling {:.1} ms, colour {:.1} ms, mosaic + fill + Poisson {:.1} ms; \
             seam jump {:.4} → {:.4} → {:.4}, {} hole texels, Poisson coarsening {}",
            1e3 * r.sampling_s,
            1e3 * r.colour_s,
            1e3 * r.blend_s,
            r.seam_jump_raw,
            r.seam_jump_before,
            r.seam_jump_after,
            r.hole_texels,
            builder.config().poisson.coarsening_for(size, size),
        );
    }

    // FACETEX_BENCH_FRAMES=n: time nothing, texture n frames and stop (for counting
    // instructions with `perf stat -e instructions:u`, which the load on a shared machine
    // does not change: subtract the count of n = 0).
    if let Some(n) = env_count("FACETEX_BENCH_FRAMES") {
        for k in 0..n {
            let f = 1 + k % (CLIP - 1);
            black_box(
                builder
                    .texture_frame(&poses[f], &frames[f], &labels.labels[f])
                    .expect("frame"),
            );
        }
        std::process::exit(0);
    }
    // FACETEX_BENCH_CLIPS=n: the same for n labellings of the clip.
    if let Some(n) = env_count("FACETEX_BENCH_CLIPS") {
        for _ in 0..n {
            black_box(
                builder
                    .label_clip(&poses, |i| Ok(frames[i].as_slice()), |_| {})
                    .expect("labels"),
            );
        }
        std::process::exit(0);
    }

    // FACETEX_BENCH_BUILDS=n: the same for n whole clips (`build_clip`, both passes).
    if let Some(n) = env_count("FACETEX_BENCH_BUILDS") {
        for _ in 0..n {
            black_box(
                builder
                    .build_clip(&poses, |i| Ok(frames[i].as_slice()), |_| Ok(()), |_, _| {})
                    .expect("clip"),
            );
        }
        std::process::exit(0);
    }

    // The whole per-frame figure: both passes of `build_clip` on the clip
    // (frames lent, emit does nothing); divide by `CLIP`.
    let mut g = c.benchmark_group("facetex/clip");
    g.sample_size(10);
    g.throughput(Throughput::Elements(CLIP as u64));
    // Per clip: labelling and texturing per frame; frame 0's sampling, colour, blend (it
    // estimates the colour transfer) and the same summed over the other frames, per frame.
    let mut split: Vec<[f64; 8]> = Vec::new();
    g.bench_function(
        BenchmarkId::from_parameter(format!("{id}_{CLIP}frames")),
        |b| {
            b.iter(|| {
                let mut s = [0.0f64; 8];
                let r = builder
                    .build_clip(
                        &poses,
                        |i| Ok(frames[i].as_slice()),
                        |out| {
                            let k = if out.frame == 0 { 2 } else { 5 };
                            s[k] += out.report.sampling_s;
                            s[k + 1] += out.report.colour_s;
                            s[k + 2] += out.report.blend_s;
                            Ok(())
                        },
                        |_, _| {},
                    )
                    .expect("clip");
                s[0] = r.labelling_s / CLIP as f64;
                s[1] = r.texturing_s / CLIP as f64;
                for x in &mut s[5..] {
                    *x /= (CLIP - 1) as f64;
                }
                split.push(s);
                black_box(r)
            });
        },
    );
    g.finish();
    if !split.is_empty() {
        let median = |k: usize| median_ms(&split, k);
        eprintln!(
            "facetex/clip median split over {} clips, per frame: labelling {:.1} ms, \
             texturing {:.1} ms; frame 0: sampling {:.1}, colour {:.1}, blend {:.1} ms; \
             frames 1..: sampling {:.1}, colour {:.1}, blend {:.1} ms",
            split.len(),
            median(0),
            median(1),
            median(2),
            median(3),
            median(4),
            median(5),
            median(6),
            median(7)
        );
    }

    frame_group(
        c,
        "facetex/frame",
        &id,
        &mut builder,
        &poses,
        &frames,
        &labels.labels,
    );
    let mut smooth = TextureBuilder::new(&actor.mesh, &actor.rig, size, TextureConfig::default())
        .expect("builder");
    frame_group(
        c,
        "facetex/frame_smooth_fill",
        &id,
        &mut smooth,
        &poses,
        &frames,
        &labels.labels,
    );
    drop(smooth);

    let mut g = c.benchmark_group("facetex/label_clip");
    g.sample_size(10);
    g.throughput(Throughput::Elements(CLIP as u64));
    g.bench_function(
        BenchmarkId::from_parameter(format!("{id}_{CLIP}frames")),
        |b| {
            b.iter(|| {
                black_box(
                    builder
                        .label_clip(&poses, |i| Ok(frames[i].as_slice()), |_| {})
                        .expect("labels"),
                )
            });
        },
    );
    g.finish();

    let mut g = c.benchmark_group("facetex/visibility");
    g.sample_size(20);
    g.throughput(Throughput::Elements(actor.mesh.num_triangles() as u64));
    let (mut bufs, mut vis) = (VisibilityBuffers::new(), Visibility::default());
    g.bench_function(BenchmarkId::from_parameter(&id), |b| {
        let mut f = 0;
        b.iter(|| {
            compute_visibility_into(
                &actor.mesh,
                &actor.rig,
                &poses[f],
                &VisibilityConfig::default(),
                &mut bufs,
                &mut vis,
            )
            .expect("visibility");
            f = (f + 1) % CLIP;
            black_box(vis.num_seen())
        });
    });
    g.finish();

    let mut g = c.benchmark_group("facetex/layers");
    g.sample_size(20);
    g.throughput(Throughput::Elements((size * size) as u64));
    let map = builder.texel_map().clone();
    let (mut bufs, mut vis) = (VisibilityBuffers::new(), Visibility::default());
    let (mut layers, mut valid) = (Vec::new(), Vec::new());
    g.bench_function(BenchmarkId::from_parameter(&id), |b| {
        b.iter(|| {
            compute_visibility_into(
                &actor.mesh,
                &actor.rig,
                &poses[0],
                &VisibilityConfig::default(),
                &mut bufs,
                &mut vis,
            )
            .expect("visibility");
            sample_layers_into(
                &PosedMesh {
                    mesh: &actor.mesh,
                    map: &map,
                    rig: &actor.rig,
                    world: &bufs.world,
                },
                &vis,
                &frames[0],
                Par::Rayon,
                &mut layers,
                &mut valid,
            )
            .expect("layers");
            black_box(layers.len())
        });
    });
    g.finish();
}

/// The count in environment variable `name`, if it is set to one.
fn env_count(name: &str) -> Option<usize> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

/// The median of column `k` of per-run splits (seconds), in milliseconds. `split` is not
/// empty.
fn median_ms<const N: usize>(split: &[[f64; N]], k: usize) -> f64 {
    let mut v: Vec<f64> = split.iter().map(|s| s[k]).collect();
    v.sort_by(f64::total_cmp);
    1e3 * v[v.len() / 2]
}

/// Times `TextureBuilder::texture_frame` over the clip's frames in turn and prints the median
/// split of the timed frames (all reuse the clip's colour transfer after the first).
fn frame_group(
    c: &mut Criterion,
    group: &str,
    id: &str,
    builder: &mut TextureBuilder,
    poses: &[Pose],
    frames: &[Vec<Image>],
    labels: &[Vec<u16>],
) {
    let size = builder.texel_map().width;
    let mut g = c.benchmark_group(group);
    g.sample_size(20);
    g.throughput(Throughput::Elements((size * size) as u64));
    let mut split: Vec<[f64; 3]> = Vec::new();
    g.bench_function(BenchmarkId::from_parameter(id), |b| {
        let mut f = 0;
        b.iter(|| {
            let r = builder
                .texture_frame(&poses[f], &frames[f], &labels[f])
                .expect("frame");
            f = (f + 1) % poses.len();
            split.push([r.sampling_s, r.colour_s, r.blend_s]);
            black_box(r)
        });
    });
    g.finish();
    if !split.is_empty() {
        let median = |k: usize| median_ms(&split, k);
        eprintln!(
            "{group} median split over {} frames: sampling {:.1} ms, colour {:.1} ms, \
             mosaic + fill + Poisson {:.1} ms",
            split.len(),
            median(0),
            median(1),
            median(2)
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
