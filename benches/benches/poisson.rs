//! Seam concealment (Poisson, factorised once), colour matching and hole filling of facetex.
//!
//! The texture is that of a procedural cylinder unwrapped into two charts (two UV seams), which
//! cover about 74 % of the texture: ≈ 0.19 M unknowns per channel at 512², ≈ 0.78 M at 1024²
//! (0.6–0.8 M expected). Four cameras, labelled in vertical bands of triangles, each with
//! its own brightness offset; a hole texture-space disc that no camera sees.
//!
//! Groups: `poisson/factorise` (texel graph + symbolic + numeric Cholesky, once per mesh and
//! size), `poisson/conceal` (the per-frame step after factorisation: effective labels, label
//! changes, right-hand side, one triangular solve pair with the three channels as columns, the
//! band relaxation near seams, result and report), `colour/estimate`, `colour/apply` (one
//! layer), `fill/smooth`.
//! Set `FACETEX_BENCH_FACTORISE_1024=1` to also time the 1024² factorisation.
use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use facecore::nalgebra::{Point2, Point3};
use facecore::{Image, TexelMap, TriMesh};
use facetex::colour::ColourMatch;
use facetex::fill::smooth_fill;
use facetex::{NO_LABEL, PoissonConfig, SeamPoisson};
use ndarray::{Array2, Array3};

const CAMERAS: usize = 4;
const SEGMENTS: usize = 48;
const RINGS: usize = 24;

/// A cylinder of `SEGMENTS × RINGS` quads; segments `0..SEGMENTS/2` in the left half of the
/// texture, the rest in the right half.
fn cylinder() -> TriMesh {
    let mut pos = Vec::new();
    for r in 0..=RINGS {
        for s in 0..SEGMENTS {
            let th = s as f64 / SEGMENTS as f64 * std::f64::consts::TAU;
            pos.push(Point3::new(
                th.cos(),
                th.sin(),
                r as f64 / RINGS as f64 * 2.0,
            ));
        }
    }
    let half = SEGMENTS / 2;
    let mut uvs = Vec::new();
    let uv_index =
        |chart: usize, s: usize, r: usize| ((chart * (half + 1) + s) * (RINGS + 1) + r) as u32;
    for chart in 0..2 {
        for s in 0..=half {
            for r in 0..=RINGS {
                let u0 = if chart == 0 { 0.02 } else { 0.52 };
                uvs.push(Point2::new(
                    u0 + 0.46 * s as f64 / half as f64,
                    0.1 + 0.8 * r as f64 / RINGS as f64,
                ));
            }
        }
    }
    let (mut tris, mut uvt) = (Vec::new(), Vec::new());
    for r in 0..RINGS {
        for s in 0..SEGMENTS {
            let p = |s: usize, r: usize| (r * SEGMENTS + s % SEGMENTS) as u32;
            let (chart, ls) = (s / half, s % half);
            let q = |ds: usize, dr: usize| uv_index(chart, ls + ds, r + dr);
            tris.push([p(s, r), p(s + 1, r), p(s + 1, r + 1)]);
            uvt.push([q(0, 0), q(1, 0), q(1, 1)]);
            tris.push([p(s, r), p(s + 1, r + 1), p(s, r + 1)]);
            uvt.push([q(0, 0), q(1, 1), q(0, 1)]);
        }
    }
    TriMesh::new(pos, uvs, tris, uvt).expect("cylinder mesh")
}

struct Frame {
    layers: Vec<Image>,
    valid: Vec<Array2<bool>>,
    labels: Vec<u16>,
    fill: Image,
}

fn frame(map: &TexelMap) -> Frame {
    let (w, h) = (map.width, map.height);
    let inside = map.valid_mask();
    let layers: Vec<Image> = (0..CAMERAS)
        .map(|c| {
            Array3::from_shape_fn((h, w, 3), |(r, col, k)| {
                let (x, y) = (col as f32 / w as f32, r as f32 / h as f32);
                0.4 + 0.2 * (9.0 * x + 2.0 * k as f32).sin() * (7.0 * y).cos() + 0.05 * c as f32
            })
        })
        .collect();
    let valid = vec![inside.clone(); CAMERAS];
    let hole = |t: usize| {
        let (r, c) = ((t / w) as f32 / h as f32, (t % w) as f32 / w as f32);
        (r - 0.5).powi(2) + (c - 0.25).powi(2) < 0.0025
    };
    let labels = (0..w * h)
        .map(|t| {
            let tri = map.tri[t];
            if tri == facecore::NO_TRIANGLE || hole(t) {
                NO_LABEL
            } else {
                ((tri as usize / 2 % SEGMENTS) * CAMERAS / SEGMENTS) as u16
            }
        })
        .collect();
    Frame {
        layers,
        valid,
        labels,
        fill: Array3::from_elem((h, w, 3), 0.5),
    }
}

fn bench(c: &mut Criterion) {
    let mesh = cylinder();
    let cfg = PoissonConfig::default();
    let mut g = c.benchmark_group("poisson/factorise");
    g.sample_size(10);
    for size in [256usize, 512] {
        let map = TexelMap::new(&mesh, size, size).expect("map");
        g.throughput(Throughput::Elements(map.num_valid() as u64));
        g.bench_with_input(BenchmarkId::from_parameter(size), &map, |b, map| {
            b.iter(|| SeamPoisson::new(&mesh, black_box(map), &cfg).expect("factorise"))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("poisson/conceal");
    g.sample_size(10);
    for size in [512usize, 1024] {
        let map = TexelMap::new(&mesh, size, size).expect("map");
        let t0 = std::time::Instant::now();
        let sp = SeamPoisson::new(&mesh, &map, &cfg).expect("factorise");
        eprintln!(
            "poisson {size}²: {} unknowns, {} seam links, factor {} values, factorised in {:.2?}",
            sp.graph().num_nodes(),
            sp.graph().num_seam_links(),
            sp.factor_nonzeros(),
            t0.elapsed()
        );
        let f = frame(&map);
        let mut out = Array3::zeros((size, size, 3));
        let rep = sp
            .conceal_into(&f.layers, &f.valid, &f.labels, &f.fill, &mut out)
            .expect("conceal");
        eprintln!("poisson {size}²: {rep:?}");
        g.throughput(Throughput::Elements(sp.graph().num_nodes() as u64));
        g.bench_function(BenchmarkId::from_parameter(size), |b| {
            b.iter(|| {
                sp.conceal_into(&f.layers, &f.valid, &f.labels, &f.fill, &mut out)
                    .expect("conceal")
            })
        });
    }
    g.finish();

    let size = 1024;
    let map = TexelMap::new(&mesh, size, size).expect("map");
    let f = frame(&map);
    let mut g = c.benchmark_group("colour");
    g.sample_size(10);
    g.throughput(Throughput::Elements((size * size) as u64));
    g.bench_function(BenchmarkId::new("estimate", size), |b| {
        b.iter(|| ColourMatch::estimate(black_box(&f.layers), &f.valid).expect("estimate"))
    });
    let cm = ColourMatch::estimate(&f.layers, &f.valid).expect("estimate");
    let mut out = Array3::zeros((size, size, 3));
    g.bench_function(BenchmarkId::new("apply", size), |b| {
        b.iter(|| cm.apply_into(1, black_box(&f.layers[1]), &mut out))
    });
    g.finish();

    let mut g = c.benchmark_group("fill");
    g.sample_size(10);
    g.throughput(Throughput::Elements((size * size) as u64));
    let seen = Array2::from_shape_fn((size, size), |(r, c)| f.labels[r * size + c] != NO_LABEL);
    g.bench_function(BenchmarkId::new("smooth", size), |b| {
        b.iter(|| smooth_fill(black_box(&f.layers[0]), &seen).expect("fill"))
    });
    g.finish();

    if std::env::var_os("FACETEX_BENCH_FACTORISE_1024").is_some() {
        let mut g = c.benchmark_group("poisson/factorise");
        g.sample_size(10);
        g.throughput(Throughput::Elements(map.num_valid() as u64));
        g.bench_function(BenchmarkId::from_parameter(1024), |b| {
            b.iter(|| SeamPoisson::new(&mesh, black_box(&map), &cfg).expect("factorise"))
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
