//! facecore's rasterizer: the synthetic head (12k triangles) into 4 views of 1280×720, and the
//! UV texel map at 512² and 1024². Targets: < 20 ms per multi-view frame, < 50 ms per
//! 1024² texel map on a 2-core machine.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use facecore::TexelMap;
use facecore::raster::{RasterBuffer, rasterize_views};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use std::hint::black_box;

fn raster(c: &mut Criterion) {
    let mut group = c.benchmark_group("raster");
    group.sample_size(30);
    for &(w, h) in &[(640usize, 360usize), (1280, 720), (1920, 1080)] {
        let actor =
            SyntheticActor::new(SyntheticConfig::default().with_image_size(w, h)).expect("actor");
        let world = actor.world_positions(0);
        let cams = &actor.rig.cameras;
        let mut bufs: Vec<RasterBuffer> = cams
            .iter()
            .map(|c| RasterBuffer::new(c.width, c.height))
            .collect();
        group.throughput(Throughput::Elements(
            actor.mesh.num_triangles() as u64 * cams.len() as u64,
        ));
        group.bench_with_input(
            BenchmarkId::new("4_views", format!("{w}x{h}")),
            &(w, h),
            |b, _| {
                b.iter(|| {
                    rasterize_views(cams, black_box(&world), &actor.mesh.triangles, &mut bufs)
                });
            },
        );
    }
    let actor = SyntheticActor::new(SyntheticConfig::default()).expect("actor");
    for &size in &[512usize, 1024] {
        group.throughput(Throughput::Elements((size * size) as u64));
        group.bench_with_input(BenchmarkId::new("texel_map", size), &size, |b, &s| {
            b.iter(|| TexelMap::new(black_box(&actor.mesh), s, s).expect("map"));
        });
    }
    group.finish();
}

criterion_group!(benches, raster);
criterion_main!(benches);
