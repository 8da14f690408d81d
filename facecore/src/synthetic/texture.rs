//! The procedural skin texture and its expression layer, evaluated analytically from UV.
//!
//! A texel's colour is a function of the surface point it shows (found through
//! [`uv_to_direction`]), so every resolution shows the same face and the texture is continuous
//! across UV seams. Detail is band-limited to the requested size: noise octaves and feature
//! edges finer than about three texels fade out, so that a texture resampled from camera images
//! can match it closely.
//!
//! Colour = baked shading × (skin ⊕ expression features): the skin (tone, blotches, pores,
//! freckles, hair, nostrils) is static and cached per size ([`TextureBase`]); the features that
//! animate (eyes with lids, irises and lashes; brows; lips and the open mouth with teeth; cheek
//! blush and nasolabial folds) are re-evaluated per frame only inside the face region.

use ndarray::Array3;

use super::expressions::ExpressionState;
use super::head::{
    BROW_RAISE_TRAVEL, BROW_X, BROW_Y, Chart, EYE_HALF_WIDTH, EYE_X, EYE_Y, HAIRLINE_Y,
    MOUTH_HALF_WIDTH, MOUTH_Y, NOSE_TIP_Y, base_point, ear_weight, surface_normal, texel_metres,
    uv_to_direction,
};
use super::noise::{band_limited_noise, derive_seed, mix64, smoothstep, value_noise3};
use crate::image::Image;
use crate::texel_map::texel_to_uv;

type Rgb = [f64; 3];

/// Base skin colour (sRGB-encoded, as stored).
pub const SKIN: Rgb = [0.80, 0.60, 0.50];
/// Hair colour.
pub const HAIR: Rgb = [0.20, 0.13, 0.09];
/// Direction of the light baked into the texture (model coordinates, towards the light).
pub const LIGHT_DIRECTION: [f64; 3] = [0.25, 0.45, 1.0];
/// Ambient part of the baked shading.
pub const AMBIENT: f64 = 0.58;

/// Finest detail, in texels: anything finer fades out.
pub const MIN_DETAIL_TEXELS: f64 = 3.0;

/// Widest feature edge (metres), so that features stay inside the dynamic region at any size.
const MAX_SOFT: f64 = 0.003;

/// Bounds of the region whose texels the expression layer may change (base coordinates).
const DYNAMIC_X: f64 = 0.08;
const DYNAMIC_Y: [f64; 2] = [-0.08, 0.068];
const DYNAMIC_MIN_DZ: f64 = 0.2;

#[inline]
fn lerp3(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[inline]
fn scale3(a: Rgb, s: f64) -> Rgb {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// A compactly supported bump: `(1 − r²/R²)³` inside `r < R`, 0 outside.
#[inline]
fn bump(r2: f64, radius: f64) -> f64 {
    let q = 1.0 - r2 / (radius * radius);
    if q > 0.0 { q * q * q } else { 0.0 }
}

/// Distance from `(px, py)` to the segment `a–b`.
fn segment_distance(px: f64, py: f64, a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let t = (((px - a[0]) * dx + (py - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
    ((px - a[0] - t * dx).powi(2) + (py - a[1] - t * dy).powi(2)).sqrt()
}

/// Freckle spacing (metres): one candidate spot per cell.
const FRECKLE_CELL: f64 = 0.004;

/// Freckle coverage in `[0, 1]` at face coordinates `(x, y)`: sparse round spots of 0.5–1.1 mm
/// radius on a jittered grid, blurred (with their contrast kept) to the finest allowed detail.
fn freckles(seed: u64, x: f64, y: f64, minw: f64) -> f64 {
    let (ci, cj) = (
        (x / FRECKLE_CELL).floor() as i64,
        (y / FRECKLE_CELL).floor() as i64,
    );
    let mut cover: f64 = 0.0;
    for di in -1..=1 {
        for dj in -1..=1 {
            let (i, j) = (ci + di, cj + dj);
            let h = mix64(
                seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
            );
            let unit = |k: u32| ((h >> (k * 16)) & 0xFFFF) as f64 / 65535.0;
            if unit(0) > 0.35 {
                continue;
            }
            let cx = (i as f64 + unit(1)) * FRECKLE_CELL;
            let cy = (j as f64 + unit(2)) * FRECKLE_CELL;
            let radius = 0.0005 + 0.0006 * unit(3);
            let sigma = radius.max(0.5 * minw);
            let strength = (radius / sigma).powi(2);
            let r2 = (x - cx).powi(2) + (y - cy).powi(2);
            cover = cover.max(strength * (-0.5 * r2 / (sigma * sigma)).exp());
        }
    }
    cover
}

/// The static skin colour (before shading) at direction `d` with base point `p`.
fn skin_colour(
    seed: u64,
    d: &nalgebra::Vector3<f64>,
    p: &nalgebra::Vector3<f64>,
    texel: f64,
) -> Rgb {
    let minw = MIN_DETAIL_TEXELS * texel;
    let q = [p.x, p.y, p.z];
    let tone = band_limited_noise(
        derive_seed(seed, 1),
        q,
        &[0.012, 0.006, 0.003, 0.0016],
        &[0.5, 0.35, 0.3, 0.25],
        minw,
    );
    let blotch = band_limited_noise(derive_seed(seed, 2), q, &[0.04, 0.02], &[1.0, 0.5], minw);
    let mut c = [
        SKIN[0] * (1.0 + 0.05 * tone) + 0.035 * blotch,
        SKIN[1] * (1.0 + 0.05 * tone) - 0.01 * blotch,
        SKIN[2] * (1.0 + 0.05 * tone) - 0.01 * blotch,
    ];
    // Freckles on the cheeks and nose.
    let region = smoothstep(0.3, 0.8, d.z / d.norm())
        * smoothstep(-0.04, -0.01, p.y)
        * smoothstep(0.035, 0.01, p.y);
    if region > 0.0 {
        let a = 0.5 * region * freckles(derive_seed(seed, 3), p.x, p.y, minw);
        c = lerp3(c, [0.62, 0.42, 0.32], a);
    }
    // Nostrils (under the nose tip).
    for side in [-1.0, 1.0] {
        let r2 = ((p.x - side * 0.0075) / 0.0032).powi(2)
            + ((p.y - NOSE_TIP_Y + 0.004) / 0.0018).powi(2);
        let soft = (minw / 0.003).max(0.3);
        let a =
            smoothstep(1.0 + soft, 1.0 - soft, r2.sqrt()) * smoothstep(0.4, 0.7, d.z / d.norm());
        c = lerp3(c, [0.25, 0.12, 0.1], 0.8 * a);
    }
    // Hair: above a hairline that runs from the forehead down behind the ears.
    let dz = d.z / d.norm();
    let wiggle = 0.004
        * value_noise3(
            derive_seed(seed, 4),
            [q[0] / 0.02, q[1] / 0.02, q[2] / 0.02],
        );
    let hairline = -0.055 + (HAIRLINE_Y + 0.055) * smoothstep(-0.35, 0.55, dz) + wiggle;
    let hair_soft = 0.003f64.max(minw);
    let ear = ear_weight(d, p);
    let hair_a = smoothstep(hairline - hair_soft, hairline + hair_soft, p.y)
        * (1.0 - smoothstep(0.15, 0.35, ear));
    // Ears a little pinker.
    c = lerp3(
        c,
        [c[0] * 1.02, c[1] * 0.93, c[2] * 0.92],
        smoothstep(0.1, 0.5, ear),
    );
    if hair_a > 0.0 {
        let streak = band_limited_noise(
            derive_seed(seed, 5),
            [q[0], q[1] * 0.25, q[2]],
            &[0.004, 0.002],
            &[0.6, 0.4],
            minw,
        );
        let hair = scale3(HAIR, 1.0 + 0.35 * streak);
        c = lerp3(c, hair, hair_a);
    }
    c
}

/// The baked shading at direction `d`: ambient plus a diffuse term.
fn shading(d: &nalgebra::Vector3<f64>) -> f64 {
    let n = surface_normal(d);
    let l = nalgebra::Vector3::from(LIGHT_DIRECTION).normalize();
    AMBIENT + (1.0 - AMBIENT) * n.dot(&l).max(0.0)
}

/// Applies the animated features at base coordinates `(x, y)` over the colour `c`.
/// Everything here is zero outside the dynamic region (compact support).
fn features(c: Rgb, x: f64, y: f64, st: &ExpressionState, texel: f64, seed: u64) -> Rgb {
    let minw = MIN_DETAIL_TEXELS * texel;
    let soft = (0.6 * minw).clamp(0.0004, MAX_SOFT);
    let mut c = c;
    let side = if x >= 0.0 { 1.0 } else { -1.0 };
    let ax = x.abs();

    // Cheek blush, stronger and higher in a smile.
    let blush = bump(
        (ax - 0.046).powi(2) + (y + 0.014 - 0.004 * st.smile).powi(2),
        0.024,
    );
    let flush = (0.3 + 0.7 * st.smile) * blush;
    c[0] += 0.03 * flush;
    c[1] -= 0.025 * flush;
    c[2] -= 0.015 * flush;

    // Nasolabial folds from the nose wings to beside the mouth corners.
    let a = [0.017, NOSE_TIP_Y - 0.004];
    let b = [0.029 + 0.005 * st.smile, MOUTH_Y - 0.006 + 0.004 * st.smile];
    let dseg = segment_distance(ax, y, a, b);
    let width = 0.0016f64.max(soft);
    let fold = (0.05 + 0.14 * st.smile) * bump(dseg * dseg, 2.5 * width);
    c = scale3(c, 1.0 - fold);

    // Brows.
    let bx = x - side * BROW_X;
    let tb = side * bx / 0.025; // −1 inner end, +1 outer end
    if tb.abs() < 1.3 {
        let centre =
            BROW_Y + BROW_RAISE_TRAVEL * st.brow_raise + 0.0035 * (1.0 - tb * tb) - 0.0012 * tb;
        let half = 0.0024 * (1.0 - 0.2 * (tb + 1.0));
        let along = smoothstep(1.02, 0.8, tb.abs());
        let a = smoothstep(half + soft, half - soft, (y - centre).abs()) * along;
        if a > 0.0 {
            let n = value_noise3(
                derive_seed(seed, 20),
                [
                    x / 0.005f64.max(minw),
                    (y - BROW_RAISE_TRAVEL * st.brow_raise) / 0.0012f64.max(minw),
                    0.0,
                ],
            );
            c = lerp3(c, [0.22, 0.15, 0.11], 0.85 * a * (0.8 + 0.2 * n));
        }
    }

    // Eyes.
    let dx = x - side * EYE_X;
    let dy = y - EYE_Y;
    let s = dx / EYE_HALF_WIDTH;
    if s.abs() < 1.6 && dy.abs() < 0.02 {
        let f = (1.0 - s * s).max(0.0).powf(0.55);
        let tilt = 0.001 * side * s;
        let lower = tilt - 0.0038 * f;
        let upper = lower + 0.0092 * f * st.eye_open.max(0.0);
        let rest_upper = lower + 0.0092 * f;
        // Eyelid skin: slightly darker, pinker.
        let lid = bump(s * s + ((dy - 0.002) / 0.011).powi(2), 1.25);
        c = lerp3(c, [c[0] * 0.93, c[1] * 0.86, c[2] * 0.88], 0.7 * lid);
        // Crease above the open lid.
        let crease_y = rest_upper + 0.0035;
        let cw = 0.0009f64.max(soft);
        let crease = 0.12 * bump((dy - crease_y).powi(2), 2.0 * cw) * smoothstep(0.0, 0.3, f);
        c = scale3(c, 1.0 - crease);
        // Aperture: eyeball between the lids.
        let aperture = smoothstep(-soft, soft, dy - lower)
            * smoothstep(soft, -soft, dy - upper)
            * smoothstep(0.0, 2.0 * soft, upper - lower);
        if aperture > 0.0 {
            let ix = dx - st.gaze[0];
            let iy = dy - st.gaze[1];
            let r = (ix * ix + iy * iy).sqrt();
            const IRIS: f64 = 0.0052;
            let pupil = 0.0021 * (1.0 + 0.15 * (st.eye_open - 1.0));
            let sclera = scale3([0.90, 0.87, 0.84], 1.0 - 0.3 * s * s);
            let streak = value_noise3(
                derive_seed(seed, 21),
                [
                    ix / 0.0012f64.max(minw),
                    iy / 0.0012f64.max(minw),
                    r / 0.002,
                ],
            );
            let limbal = 1.0 - 0.45 * smoothstep(0.7 * IRIS, IRIS, r);
            let iris = scale3([0.36, 0.24, 0.14], (0.85 + 0.3 * streak) * limbal);
            let edge = 0.5 * soft;
            let mut eye = lerp3(sclera, iris, smoothstep(IRIS + edge, IRIS - edge, r));
            eye = lerp3(
                eye,
                [0.03, 0.03, 0.035],
                smoothstep(pupil + edge, pupil - edge, r),
            );
            // Shadow of the upper lid on the eyeball.
            eye = scale3(eye, 1.0 - 0.35 * (-((upper - dy).max(0.0)) / 0.0015).exp());
            c = lerp3(c, eye, aperture);
        }
        // Lashes along the upper lid edge, a lighter line along the lower one.
        let lw = 0.0006f64.max(soft);
        let ends = smoothstep(1.15, 0.85, s.abs());
        let lash = (-((dy - upper - 0.0003) / lw).powi(2)).exp() * ends;
        c = lerp3(c, [0.08, 0.06, 0.05], 0.8 * lash);
        let low_lash = (-((dy - lower + 0.0003) / lw).powi(2)).exp() * ends;
        c = lerp3(
            c,
            [0.3, 0.2, 0.17],
            0.35 * low_lash * smoothstep(0.0, 0.5, st.eye_open),
        );
    }

    // Lips and mouth.
    let mw = MOUTH_HALF_WIDTH * (1.0 + 0.12 * st.smile);
    let s = x / mw;
    if s.abs() < 1.5 && y > MOUTH_Y - 0.03 && y < MOUTH_Y + 0.02 {
        let f = (1.0 - s * s).max(0.0);
        let ym = MOUTH_Y + 0.0055 * st.smile * s * s;
        let gap = 0.0045 * st.mouth_open.clamp(0.0, 1.0) * f.sqrt();
        let bow = 1.0 - 0.3 * (-(x / 0.004).powi(2)).exp();
        let top = ym + 0.0062 * f.powf(0.6) * bow;
        let bot = ym - gap - 0.0085 * f.powf(0.7) * (1.0 - 0.2 * st.smile);
        let lip_a = smoothstep(-soft, soft, top - y)
            * smoothstep(-soft, soft, y - bot)
            * smoothstep(0.0, 2.0 * soft, top - bot);
        if lip_a > 0.0 {
            let sheen = 1.0 + 0.12 * (-((y - (ym - gap - 0.004)) / 0.002).powi(2)).exp() * f;
            let lip = scale3([0.70, 0.37, 0.36], sheen);
            c = lerp3(c, lip, 0.85 * lip_a);
        }
        // The line where the lips meet.
        let lw = 0.0005f64.max(soft);
        let line = (-((y - ym) / lw).powi(2)).exp() * smoothstep(0.0, 0.15, f);
        c = scale3(c, 1.0 - 0.45 * line);
        // Mouth interior with the upper teeth.
        if gap > 0.0 {
            let gap_a = smoothstep(soft, -soft, y - ym)
                * smoothstep(-soft, soft, y - (ym - gap))
                * smoothstep(0.0, 2.0 * soft, gap);
            if gap_a > 0.0 {
                let teeth =
                    smoothstep(soft, -soft, (ym - y) - 0.0022) * smoothstep(0.7, 0.5, s.abs());
                let inside = lerp3([0.16, 0.05, 0.06], [0.86, 0.83, 0.76], teeth);
                c = lerp3(c, inside, gap_a);
            }
        }
    }
    c
}

/// Whether base point `p` in direction `d` lies where the expression layer may act.
fn is_dynamic(d: &nalgebra::Vector3<f64>, p: &nalgebra::Vector3<f64>) -> bool {
    d.z / d.norm() > DYNAMIC_MIN_DZ
        && p.x.abs() < DYNAMIC_X
        && p.y > DYNAMIC_Y[0]
        && p.y < DYNAMIC_Y[1]
}

/// A texel of the expression region: its index and base coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
struct DynamicTexel {
    index: u32,
    x: f64,
    y: f64,
    texel: f64,
}

/// The static part of the texture at one size, cached by the actor.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureBase {
    /// Texture size (square).
    pub size: usize,
    /// Shaded skin: the texture of the neutral face outside the expression region.
    base: Vec<[f32; 3]>,
    /// Unshaded skin per texel.
    skin: Vec<[f64; 3]>,
    /// Baked shading per texel.
    shade: Vec<f64>,
    dynamic: Vec<DynamicTexel>,
    seed: u64,
}

struct TexelSample {
    skin: Rgb,
    shade: f64,
    dynamic: Option<(f64, f64, f64)>,
}

fn sample_texel(seed: u64, size: usize, row: usize, col: usize) -> TexelSample {
    let (u, v) = texel_to_uv(col as f64, row as f64, size, size);
    let (d, chart) = uv_to_direction(u, v);
    let texel = texel_metres(chart, size);
    let p = base_point(&d);
    let skin = skin_colour(seed, &d, &p, texel);
    let shade = shading(&d);
    // Only the face chart animates; the back chart (including its unused hole) is static.
    let dynamic = (chart == Chart::Face && is_dynamic(&d, &p)).then_some((p.x, p.y, texel));
    TexelSample {
        skin,
        shade,
        dynamic,
    }
}

impl TextureBase {
    /// Evaluates the static layer of a `size × size` texture (rows in parallel with `rayon`;
    /// the result does not depend on the thread count).
    #[must_use]
    pub fn new(seed: u64, size: usize) -> Self {
        let row = |r: usize| -> Vec<TexelSample> {
            (0..size).map(|c| sample_texel(seed, size, r, c)).collect()
        };
        #[cfg(feature = "rayon")]
        let rows: Vec<Vec<TexelSample>> = {
            use rayon::prelude::*;
            (0..size).into_par_iter().map(row).collect()
        };
        #[cfg(not(feature = "rayon"))]
        let rows: Vec<Vec<TexelSample>> = (0..size).map(row).collect();
        let n = size * size;
        let mut base = Vec::with_capacity(n);
        let mut skin = Vec::with_capacity(n);
        let mut shade = Vec::with_capacity(n);
        let mut dynamic = Vec::new();
        for (i, t) in rows.into_iter().flatten().enumerate() {
            base.push([
                (t.skin[0] * t.shade).clamp(0.0, 1.0) as f32,
                (t.skin[1] * t.shade).clamp(0.0, 1.0) as f32,
                (t.skin[2] * t.shade).clamp(0.0, 1.0) as f32,
            ]);
            skin.push(t.skin);
            shade.push(t.shade);
            if let Some((x, y, texel)) = t.dynamic {
                dynamic.push(DynamicTexel {
                    index: i as u32,
                    x,
                    y,
                    texel,
                });
            }
        }
        TextureBase {
            size,
            base,
            skin,
            shade,
            dynamic,
            seed,
        }
    }

    /// The texture of the face in expression `st`, multiplied per channel by `gain`.
    #[must_use]
    pub fn texture(&self, st: &ExpressionState, gain: [f32; 3]) -> Image {
        let n = self.size;
        let mut img = Array3::<f32>::zeros((n, n, 3));
        {
            let data = img
                .as_slice_mut()
                .expect("a freshly allocated array is contiguous");
            for (px, b) in data.chunks_exact_mut(3).zip(&self.base) {
                px[0] = b[0] * gain[0];
                px[1] = b[1] * gain[1];
                px[2] = b[2] * gain[2];
            }
            for t in &self.dynamic {
                let i = t.index as usize;
                let c = features(self.skin[i], t.x, t.y, st, t.texel, self.seed);
                let sh = self.shade[i];
                for k in 0..3 {
                    data[3 * i + k] = (c[k] * sh).clamp(0.0, 1.0) as f32 * gain[k];
                }
            }
        }
        img
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_vanish_outside_the_dynamic_region() {
        let st = ExpressionState {
            eye_open: 1.4,
            smile: 1.0,
            mouth_open: 1.0,
            brow_raise: 1.0,
            gaze: [0.001, 0.0005],
        };
        let c = [0.5, 0.4, 0.3];
        for &(x, y) in &[(0.081, 0.0), (0.0, 0.069), (0.0, -0.081), (-0.09, -0.05)] {
            let out = features(c, x, y, &st, 0.0004, 1);
            assert!(
                out.iter().zip(&c).all(|(a, b)| (a - b).abs() < 1e-12),
                "{x} {y}"
            );
        }
    }

    #[test]
    fn closed_eye_shows_no_eyeball() {
        let mut st = ExpressionState::neutral();
        let skin = [0.8, 0.6, 0.5];
        let open = features(skin, EYE_X, EYE_Y, &st, 0.0004, 1);
        st.eye_open = 0.0;
        let closed = features(skin, EYE_X, EYE_Y, &st, 0.0004, 1);
        // Open: the pupil (dark); closed: lid skin.
        assert!(open[0] < 0.1, "{open:?}");
        assert!(closed[0] > 0.5, "{closed:?}");
    }
}
