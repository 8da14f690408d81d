//! Tests of the Poisson seam concealment against analytic ground truth.
use super::*;
use crate::fill::{seen_mask, smooth_fill};
use facecore::NO_TRIANGLE;
use facecore::nalgebra::{Point2, Point3};
use proptest::prelude::*;

/// Reads the 3 channels of texel `t` (row-major) of a `w`-wide image.
fn px(img: &Image, t: usize, w: usize) -> [f32; 3] {
    let (r, c) = (t / w, t % w);
    [img[[r, c, 0]], img[[r, c, 1]], img[[r, c, 2]]]
}

/// The unit quad of two triangles `[0, 1, 2]` and `[0, 2, 3]` with the given UVs and UV
/// triangles.
fn unit_quad(uvs: Vec<Point2<f64>>, uv_triangles: Vec<[u32; 3]>) -> TriMesh {
    TriMesh::new(
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ],
        uvs,
        vec![[0, 1, 2], [0, 2, 3]],
        uv_triangles,
    )
    .expect("mesh")
}

/// One chart: a unit quad of two triangles sharing a non-seam edge, covering most of the
/// texture.
fn quad_mesh() -> TriMesh {
    let uv = |u, v| Point2::new(u, v);
    unit_quad(
        vec![
            uv(0.02, 0.02),
            uv(0.98, 0.02),
            uv(0.98, 0.98),
            uv(0.02, 0.98),
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    )
}

/// Two charts: the same quad, but its diagonal 0–2 is a UV seam: triangle 0 sits in the
/// left half of the texture, triangle 1 in the right half.
fn two_chart_mesh() -> TriMesh {
    let uv = |u, v| Point2::new(u, v);
    unit_quad(
        vec![
            // Triangle 0: vertices 0, 1, 2.
            uv(0.03, 0.03),
            uv(0.47, 0.03),
            uv(0.47, 0.97),
            // Triangle 1: vertices 0, 2, 3.
            uv(0.53, 0.03),
            uv(0.97, 0.97),
            uv(0.53, 0.97),
        ],
        vec![[0, 1, 2], [3, 4, 5]],
    )
}

/// The 3-D point of every texel (`None` outside the charts).
fn surface_points(mesh: &TriMesh, map: &TexelMap) -> Vec<Option<Point3<f64>>> {
    (0..map.tri.len())
        .map(|p| {
            let t = map.tri[p];
            (t != NO_TRIANGLE).then(|| {
                let tri = mesh.triangles[t as usize];
                let b = map.bary[p];
                let mut x = Point3::origin();
                for k in 0..3 {
                    x += mesh.positions[tri[k] as usize].coords * f64::from(b[k]);
                }
                x
            })
        })
        .collect()
}

/// A smooth colour field on the surface, sampled per texel (zero outside the charts).
fn surface_texture(mesh: &TriMesh, map: &TexelMap, offset: f32) -> Image {
    let pts = surface_points(mesh, map);
    Array3::from_shape_fn((map.height, map.width, 3), |(r, c, k)| {
        pts[r * map.width + c].map_or(0.0, |x| {
            let (u, v) = (x.x as f32, x.y as f32);
            let base = match k {
                0 => 0.4 + 0.2 * (3.0 * u + 1.0).sin(),
                1 => 0.5 + 0.15 * (2.0 * v - u).cos(),
                _ => 0.3 + 0.1 * u * v,
            };
            base + offset
        })
    })
}

fn all_valid(map: &TexelMap, n: usize) -> Vec<Array2<bool>> {
    (0..n).map(|_| map.valid_mask()).collect()
}

fn mean_diff(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).abs() + (a[1] - b[1]).abs() + (a[2] - b[2]).abs()) / 3.0
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]
    #[test]
    fn laplacian_of_a_constant_is_zero_and_a_constant_correction_is_exact(
        size in 8usize..28, value in -2.0f64..2.0, two_charts in any::<bool>()
    ) {
        let mesh = if two_charts { two_chart_mesh() } else { quad_mesh() };
        let map = TexelMap::new(&mesh, size, size).expect("map");
        let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
        let n = sp.graph().num_nodes();
        let x = vec![value; n];
        let mut y = vec![0.0; n];
        sp.graph().apply_system(0.0, &x, &mut y);
        prop_assert!(y.iter().all(|v| v.abs() < 1e-12));
        // (L + εI) C = ε k  ⇒  C = k.
        let mut b = vec![sp.epsilon() * value; n];
        sp.solve_in_place(&mut b).expect("solve");
        prop_assert!(b.iter().all(|v| (v - value).abs() < 1e-9));
    }
}

#[test]
fn a_constant_offset_between_two_halves_is_concealed() {
    let mesh = quad_mesh();
    let (h, w) = (64, 64);
    let map = TexelMap::new(&mesh, w, h).expect("map");
    let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
    let tex = surface_texture(&mesh, &map, 0.0);
    let layers = vec![tex.clone(), surface_texture(&mesh, &map, 0.2)];
    let valid = all_valid(&map, 2);
    let labels: Vec<u16> = (0..h * w).map(|t| u16::from(t % w >= w / 2)).collect();
    let fill = Array3::zeros((h, w, 3));
    let (out, rep) = sp
        .conceal(&layers, &valid, &labels, &fill)
        .expect("conceal");
    assert!(rep.seam_links > 0 && rep.hole_links == 0 && rep.hole_texels == 0);
    assert!(
        (rep.seam_jump_before - 0.2).abs() < 0.02,
        "before {}",
        rep.seam_jump_before
    );
    assert!(
        rep.seam_jump_after * 10.0 <= rep.seam_jump_before,
        "{rep:?}"
    );
    // Gradients inside each half are kept: the correction is smooth.
    let g = sp.graph();
    let mut worst = 0.0f32;
    for &[a, b] in &g.links {
        let (ta, tb) = (
            g.texel_of[a as usize] as usize,
            g.texel_of[b as usize] as usize,
        );
        if labels[ta] != labels[tb] {
            continue;
        }
        let (oa, ob) = (px(&out, ta, w), px(&out, tb, w));
        let (sa, sb) = (px(&tex, ta, w), px(&tex, tb, w));
        for k in 0..3 {
            worst = worst.max(((oa[k] - ob[k]) - (sa[k] - sb[k])).abs());
        }
    }
    assert!(worst < 0.2 / 20.0, "largest change of a gradient {worst}");
    // Outside the chart the fill is copied.
    let outside = (0..h * w)
        .find(|&t| map.tri[t] == NO_TRIANGLE)
        .expect("a border");
    assert!(px(&out, outside, w).iter().all(|v| v.abs() < 1e-12));
}

#[test]
fn uv_seam_links_join_the_charts() {
    let mesh = two_chart_mesh();
    let (h, w) = (96, 96);
    let map = TexelMap::new(&mesh, w, h).expect("map");
    let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
    let g = sp.graph();
    assert!(g.num_seam_links() > 40, "{} seam links", g.num_seam_links());
    // Linked texels sample (nearly) the same surface point: within two texels' spacing.
    let pts = surface_points(&mesh, &map);
    let spacing = 1.0 / (0.44 * w as f64);
    for &[a, b] in &g.links[g.num_grid_links..] {
        let pa = pts[g.texel_of[a as usize] as usize].expect("in chart");
        let pb = pts[g.texel_of[b as usize] as usize].expect("in chart");
        assert_ne!(g.chart_of[a as usize], g.chart_of[b as usize]);
        assert!((pa - pb).norm() < 2.0 * spacing, "{}", (pa - pb).norm());
    }
    // One label everywhere: nothing is changed, so no jump appears across the UV seam.
    let tex = surface_texture(&mesh, &map, 0.0);
    let layers = vec![tex.clone(), surface_texture(&mesh, &map, 0.2)];
    let valid = all_valid(&map, 2);
    let fill = Array3::zeros((h, w, 3));
    let (out, rep) = sp
        .conceal(&layers, &valid, &vec![0; h * w], &fill)
        .expect("conceal");
    assert_eq!(rep.seam_links, 0);
    assert!(
        out.iter()
            .zip(tex.iter())
            .all(|(a, b)| (a - b).abs() < 1e-5)
    );
    // One camera per chart: the only label seam is the UV seam, and it is concealed.
    let labels: Vec<u16> = map
        .tri
        .iter()
        .map(|&t| if t == 1 { 1 } else { 0 })
        .collect();
    let (_, rep) = sp
        .conceal(&layers, &valid, &labels, &fill)
        .expect("conceal");
    assert_eq!(rep.seam_links, g.num_seam_links());
    assert!(rep.seam_jump_before > 0.18, "{rep:?}");
    assert!(
        rep.seam_jump_after * 10.0 <= rep.seam_jump_before,
        "{rep:?}"
    );
}

/// Conjugate gradients on the same system, for comparison.
fn cg(g: &TexelGraph, eps: f64, b: &[f64]) -> Vec<f64> {
    let n = b.len();
    let mut x = vec![0.0; n];
    let mut r = b.to_vec();
    let mut p = r.clone();
    let mut ap = vec![0.0; n];
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut rr = dot(&r, &r);
    let stop = 1e-24 * rr;
    for _ in 0..20 * n {
        if rr <= stop {
            break;
        }
        g.apply_system(eps, &p, &mut ap);
        let alpha = rr / dot(&p, &ap);
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        let rr_new = dot(&r, &r);
        for i in 0..n {
            p[i] = r[i] + rr_new / rr * p[i];
        }
        rr = rr_new;
    }
    x
}

#[test]
fn the_factorised_solve_agrees_with_conjugate_gradients() {
    let mesh = two_chart_mesh();
    let map = TexelMap::new(&mesh, 40, 40).expect("map");
    let cfg = PoissonConfig {
        epsilon: 1e-2,
        ..PoissonConfig::default()
    };
    let sp = SeamPoisson::new(&mesh, &map, &cfg).expect("factorise");
    let n = sp.graph().num_nodes();
    let b: Vec<f64> = (0..n)
        .map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0)
        .collect();
    let x_cg = cg(sp.graph(), cfg.epsilon, &b);
    let mut x = b.clone();
    sp.solve_in_place(&mut x).expect("solve");
    let scale = x_cg.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = x
        .iter()
        .zip(&x_cg)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        err < 1e-8 * scale.max(1.0),
        "max difference {err}, scale {scale}"
    );
    // And the residual of the factorised solve is tiny.
    let mut ax = vec![0.0; n];
    sp.graph().apply_system(cfg.epsilon, &x, &mut ax);
    let res = ax
        .iter()
        .zip(&b)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(res < 1e-9, "residual {res}");
}

#[test]
fn the_single_precision_frame_solve_agrees_with_the_double_precision_one() {
    // The per-frame solve reads the factor rounded to f32; against the f64 solve of the same
    // right-hand sides (three columns, as a frame solves them) it must stay far below the
    // 8-bit step of a written texture (1/255).
    let mesh = two_chart_mesh();
    let map = TexelMap::new(&mesh, 64, 64).expect("map");
    let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
    let n = sp.factor.n;
    let b: Vec<f64> = (0..3 * n)
        .map(|i| ((i * 7919 % 211) as f64 / 105.0 - 1.0) * 0.05)
        .collect();
    let mut x64 = b.clone();
    let mut mem = sp.factor.scratch(3).expect("scratch");
    sp.factor.solve(&mut x64, &mut mem);
    let mut x32: Vec<f32> = b.iter().map(|&v| v as f32).collect();
    sp.factor.solve32(&mut x32, &mut mem);
    let scale = x64.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = x64
        .iter()
        .zip(&x32)
        .fold(0.0f64, |m, (a, b)| m.max((a - f64::from(*b)).abs()));
    assert!(scale > 0.1, "a non-trivial solution (scale {scale})");
    assert!(err < 1e-5 * scale, "max difference {err}, scale {scale}");
}

#[test]
fn holes_take_the_fill_without_a_visible_jump() {
    let mesh = quad_mesh();
    let (h, w) = (64, 64);
    let map = TexelMap::new(&mesh, w, h).expect("map");
    let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
    let tex = surface_texture(&mesh, &map, 0.0);
    let layers = vec![tex.clone()];
    let valid = all_valid(&map, 1);
    let hole = |t: usize| {
        let (r, c) = ((t / w) as f32, (t % w) as f32);
        (r - 30.0).powi(2) + (c - 34.0).powi(2) < 100.0
    };
    let labels: Vec<u16> = (0..h * w)
        .map(|t| if hole(t) { NO_LABEL } else { 0 })
        .collect();
    // A smooth fill from the mosaic: continuous already, nothing to conceal.
    let seen = seen_mask(&valid, &labels).expect("mask");
    let fill = smooth_fill(&tex, &seen).expect("fill");
    let (out, rep) = sp
        .conceal(&layers, &valid, &labels, &fill)
        .expect("conceal");
    assert!(rep.hole_texels > 250 && rep.hole_links > 40, "{rep:?}");
    assert!(rep.hole_jump_after < 0.02, "{rep:?}");
    for t in (0..h * w).filter(|&t| hole(t)) {
        assert!(mean_diff(px(&out, t, w), px(&fill, t, w)) < 1e-4);
    }
    // A still texture brighter by 0.15: its jump at the hole border is concealed.
    let still = surface_texture(&mesh, &map, 0.15);
    let (out, rep) = sp
        .conceal(&layers, &valid, &labels, &still)
        .expect("conceal");
    assert!((rep.hole_jump_before - 0.15).abs() < 0.02, "{rep:?}");
    assert!(rep.hole_jump_after * 5.0 <= rep.hole_jump_before, "{rep:?}");
    // Deep in the hole the still texture's detail (its gradients) is kept.
    let (a, b) = (30 * w + 34, 30 * w + 35);
    let d_out = px(&out, a, w)[0] - px(&out, b, w)[0];
    let d_still = px(&still, a, w)[0] - px(&still, b, w)[0];
    assert!((d_out - d_still).abs() < 2e-3);
}

#[test]
fn serial_and_parallel_agree() {
    let mesh = two_chart_mesh();
    let (h, w) = (48, 48);
    let map = TexelMap::new(&mesh, w, h).expect("map");
    let layers = vec![
        surface_texture(&mesh, &map, 0.0),
        surface_texture(&mesh, &map, -0.1),
    ];
    let valid = all_valid(&map, 2);
    let labels: Vec<u16> = (0..h * w)
        .map(|t| match (t / w + t % w) % 17 {
            0..8 => 0,
            8..15 => 1,
            _ => NO_LABEL,
        })
        .collect();
    let fill = Array3::from_elem((h, w, 3), 0.5f32);
    for coarsening in [1, 2] {
        let cfg = PoissonConfig {
            coarsening,
            ..PoissonConfig::default()
        };
        let sp = SeamPoisson::new(&mesh, &map, &cfg).expect("factorise");
        let mut a = Array3::zeros((h, w, 3));
        let mut b = Array3::zeros((h, w, 3));
        let ra = sp
            .conceal_into(&layers, &valid, &labels, &fill, &mut a)
            .expect("parallel");
        let sp = sp.with_par(Par::Seq);
        let rb = sp
            .conceal_into(&layers, &valid, &labels, &fill, &mut b)
            .expect("serial");
        assert_eq!(ra, rb);
        assert!(ra.seam_links > 0 && ra.hole_links > 0);
        assert!(
            a.iter()
                .zip(b.iter())
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
    }
}

#[test]
fn a_coarse_correction_is_close_to_the_exact_one() {
    let mesh = two_chart_mesh();
    let (h, w) = (128, 128);
    let map = TexelMap::new(&mesh, w, h).expect("map");
    let layers = vec![
        surface_texture(&mesh, &map, 0.0),
        surface_texture(&mesh, &map, 0.2),
    ];
    let valid = all_valid(&map, 2);
    // A label seam across chart 0 (a vertical line) and the UV seam between the charts.
    let labels: Vec<u16> = (0..h * w)
        .map(|t| u16::from(t % w >= 40 && map.tri[t] == 0))
        .collect();
    let fill = Array3::zeros((h, w, 3));
    let exact = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("exact");
    let (te, re) = exact
        .conceal(&layers, &valid, &labels, &fill)
        .expect("conceal");
    for f in [2usize, 4] {
        let cfg = PoissonConfig {
            coarsening: f,
            ..PoissonConfig::default()
        };
        let sp = SeamPoisson::new(&mesh, &map, &cfg).expect("coarse");
        assert_eq!(sp.coarsening(), f);
        assert!(sp.solve_graph().num_nodes() * f * f < exact.graph().num_nodes() * 3 / 2);
        let (tc, rc) = sp
            .conceal(&layers, &valid, &labels, &fill)
            .expect("conceal");
        let inside = map.valid_mask();
        let (mut worst, mut sum, mut cnt) = (0.0f32, 0.0f64, 0usize);
        for ((r, c, k), &v) in tc.indexed_iter() {
            if inside[[r, c]] {
                let d = (v - te[[r, c, k]]).abs();
                worst = worst.max(d);
                sum += f64::from(d);
                cnt += 1;
            }
        }
        let mean = sum / cnt as f64;
        eprintln!("coarsening {f}: mean |Δ| {mean:.2e}, max {worst:.2e}, {rc:?} vs {re:?}");
        assert!(mean < 0.2 * 0.005, "mean deviation {mean}");
        assert!(worst < 0.2 * 0.05, "largest deviation {worst}");
        assert!(rc.seam_jump_after * 5.0 <= rc.seam_jump_before, "{rc:?}");
    }
    // A coarsening that does not divide the size is refused.
    let cfg = PoissonConfig {
        coarsening: 3,
        ..PoissonConfig::default()
    };
    assert!(matches!(
        SeamPoisson::new(&mesh, &map, &cfg),
        Err(TexError::InvalidParameter {
            name: "coarsening",
            ..
        })
    ));
}

#[test]
fn bad_inputs_give_typed_errors() {
    let mesh = quad_mesh();
    let (h, w) = (16, 16);
    let map = TexelMap::new(&mesh, w, h).expect("map");
    assert!(matches!(
        SeamPoisson::new(
            &mesh,
            &map,
            &PoissonConfig {
                epsilon: 0.0,
                ..PoissonConfig::default()
            }
        ),
        Err(TexError::InvalidParameter {
            name: "epsilon",
            ..
        })
    ));
    let empty = TexelMap {
        width: 0,
        height: 0,
        tri: vec![],
        bary: vec![],
    };
    assert!(matches!(
        SeamPoisson::new(&mesh, &empty, &PoissonConfig::default()),
        Err(TexError::InvalidParameter { .. })
    ));
    let mut foreign = map.clone();
    foreign.tri[w * 8 + 8] = 7;
    assert!(matches!(
        SeamPoisson::new(&mesh, &foreign, &PoissonConfig::default()),
        Err(TexError::TexelMapMismatch {
            triangle: 7,
            triangles: 2
        })
    ));
    let sp = SeamPoisson::new(&mesh, &map, &PoissonConfig::default()).expect("factorise");
    let layer = surface_texture(&mesh, &map, 0.0);
    let valid = all_valid(&map, 1);
    let labels = vec![0u16; h * w];
    let fill = Array3::zeros((h, w, 3));
    let mut out = Array3::zeros((h, w, 3));
    let mut run = |layers: &[Image], valid: &[Array2<bool>], labels: &[u16], fill: &Image| {
        sp.conceal_into(layers, valid, labels, fill, &mut out)
    };
    assert!(matches!(
        run(std::slice::from_ref(&layer), &[], &labels, &fill),
        Err(TexError::LayerCount {
            layers: 1,
            masks: 0
        })
    ));
    let small = Array3::zeros((8, 8, 3));
    assert!(matches!(
        run(&[small], &[Array2::from_elem((8, 8), true)], &labels, &fill),
        Err(TexError::Shape(_))
    ));
    assert!(matches!(
        run(std::slice::from_ref(&layer), &valid, &labels[1..], &fill),
        Err(TexError::LabelsLength { .. })
    ));
    let mut bad = labels.clone();
    bad[5] = 3;
    assert!(matches!(
        run(std::slice::from_ref(&layer), &valid, &bad, &fill),
        Err(TexError::LabelOutOfRange {
            texel: 5,
            label: 3,
            cameras: 1
        })
    ));
    assert!(matches!(
        run(
            std::slice::from_ref(&layer),
            &valid,
            &labels,
            &Array3::zeros((h, w, 1))
        ),
        Err(TexError::Shape(_))
    ));
    assert!(matches!(
        run(&[], &[], &labels, &fill),
        Err(TexError::InvalidParameter { .. })
    ));
    let mut x = vec![0.0; 3];
    assert!(sp.solve_in_place(&mut x).is_err());
}

#[test]
fn the_default_coarsening_follows_the_texture_size() {
    let cfg = PoissonConfig::default();
    assert_eq!(cfg.coarsening_for(256, 256), 1);
    assert_eq!(cfg.coarsening_for(512, 512), 2);
    assert_eq!(cfg.coarsening_for(1024, 1024), 4);
    assert_eq!(cfg.coarsening_for(1026, 1026), 2);
    let exact = PoissonConfig {
        coarsening: 1,
        ..PoissonConfig::default()
    };
    assert_eq!(exact.coarsening_for(1024, 1024), 1);
}
