//! Global colour matching of the cameras: Reinhard et al. (2001) statistics transfer.
//!
//! Every camera's texture-space layer is mapped so that, over the texels it shares with a
//! reference camera, its per-channel mean and standard deviation equal the reference's
//! (paper §4.3: the cameras' colour responses and the light differ, so the mosaic is colour
//! matched before the Poisson step conceals what is left at the seams).
//!
//! # The transfer
//! Reinhard et al. work in the decorrelated `lαβ` space: `RGB → LMS` by their 3×3 matrix `M`,
//! `L = log(LMS)`, `lαβ = Q L` with
//! `Q = diag(1/√3, 1/√6, 1/√2) · [[1, 1, 1], [1, 1, −2], [1, −1, 0]]`. Per channel `k` the
//! transfer of a source camera `s` to a target `t` is the affine map
//!
//! ```text
//! y_k = μ_t,k + (σ_t,k / σ_s,k) · (x_k − μ_s,k)  =  a_k x_k + b_k,
//! ```
//!
//! with means `μ` and standard deviations `σ` over the texels both cameras see (from 1024² on,
//! over a regular lattice of them: [`sample_stride`]). The natural
//! logarithm is used instead of `log10`: it scales `lαβ` by `ln 10`, which leaves every gain
//! `a_k` unchanged and only rescales the offsets. Because `lαβ` is linear in `log LMS`, the
//! whole camera map collapses to `log LMS' = Q⁻¹ diag(a) Q log LMS + Q⁻¹ b`, so applying it
//! costs one 3×3 product, three logarithms, three exponentials and one more 3×3 product per
//! texel. The transfer runs on the stored (sRGB-encoded) values, as Reinhard did with his
//! images; values are clamped to `[0, 1]` afterwards ([`ColourConfig::clamp`]).
//! [`ColourSpace::Rgb`] matches the RGB channels directly instead (exact for a per-channel
//! gain and offset, which `lαβ` only approximates).
//!
//! # Reference and chaining
//! The reference is the camera with the most valid texels unless [`ColourConfig::reference`]
//! names one. Cameras are matched in the order of a maximum spanning tree of the overlap graph
//! (Prim's algorithm, edge weight = number of shared texels, at least
//! [`ColourConfig::min_shared_texels`]): a camera that shares nothing with the reference is
//! matched to an already matched camera it overlaps, and the two affine maps compose. A camera
//! that overlaps no matched camera keeps the identity map and is reported
//! ([`CameraTransfer::matched`] is `false`).

use facecore::Image;
use nalgebra::Matrix3;
use ndarray::{Array2, Array3};

use crate::error::{Result, TexError};

/// Reinhard et al.'s `RGB → LMS` matrix.
const RGB_TO_LMS: [[f64; 3]; 3] = [
    [0.3811, 0.5783, 0.0402],
    [0.1967, 0.7244, 0.0782],
    [0.0241, 0.1288, 0.8444],
];

/// Smallest `LMS` value before the logarithm (a black texel would otherwise map to `−∞`).
pub const LMS_FLOOR: f32 = 1e-4;

/// A standard deviation below this is treated as a flat channel: its gain stays 1.
const STD_FLOOR: f64 = 1e-6;

/// The space in which channel statistics are matched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColourSpace {
    /// Reinhard et al.'s decorrelated `lαβ` space (the paper's choice).
    #[default]
    LAlphaBeta,
    /// The RGB channels as stored.
    Rgb,
}

/// Options of [`ColourMatch::estimate_with`].
#[derive(Debug, Clone, PartialEq)]
pub struct ColourConfig {
    /// The reference camera; `None` picks the camera with the most valid texels.
    pub reference: Option<usize>,
    /// The space in which statistics are matched.
    pub space: ColourSpace,
    /// Fewest shared texels for two cameras to be matched to each other (default 64).
    pub min_shared_texels: usize,
    /// Clamp the result to `[0, 1]` (default `true`).
    pub clamp: bool,
}

impl Default for ColourConfig {
    fn default() -> Self {
        ColourConfig {
            reference: None,
            space: ColourSpace::LAlphaBeta,
            min_shared_texels: 64,
            clamp: true,
        }
    }
}

/// The affine per-channel map of one camera to the reference.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraTransfer {
    /// Gain `a_k` per channel of the matching space.
    pub gain: [f64; 3],
    /// Offset `b_k` per channel of the matching space.
    pub offset: [f64; 3],
    /// The already matched camera whose shared texels gave this map (`None` for the reference
    /// and for unmatched cameras).
    pub via: Option<usize>,
    /// Number of texels shared with `via`.
    pub shared_texels: usize,
    /// `false` when the camera overlaps no matched camera and keeps the identity map.
    pub matched: bool,
}

impl CameraTransfer {
    fn identity() -> Self {
        CameraTransfer {
            gain: [1.0; 3],
            offset: [0.0; 3],
            via: None,
            shared_texels: 0,
            matched: false,
        }
    }
}

/// The estimated colour transfer of every camera to the reference camera.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourMatch {
    /// The reference camera.
    pub reference: usize,
    /// The matching space.
    pub space: ColourSpace,
    /// Whether results are clamped to `[0, 1]`.
    pub clamp: bool,
    /// One map per camera.
    pub transfers: Vec<CameraTransfer>,
}

/// Per-camera pixel maps precomputed from a [`CameraTransfer`].
struct PixelMap {
    /// Linear part (in RGB or log-LMS).
    k: [[f32; 3]; 3],
    /// Constant part.
    c: [f32; 3],
}

/// Every camera's colour map for single samples: [`ColourMatch::mapper`].
pub struct ColourMapper {
    maps: Vec<Option<PixelMap>>,
    lms: [[f32; 3]; 3],
    lms_inv: [[f32; 3]; 3],
    space: ColourSpace,
    clamp: bool,
}

impl std::fmt::Debug for ColourMapper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ColourMapper")
            .field("cameras", &self.maps.len())
            .field("space", &self.space)
            .field("clamp", &self.clamp)
            .finish()
    }
}

impl ColourMapper {
    /// Camera `cam`'s sample `rgb` in the reference's colours (unchanged for a camera without
    /// a transfer).
    #[inline]
    #[must_use]
    pub fn map(&self, cam: usize, rgb: [f32; 3]) -> [f32; 3] {
        let Some(Some(pm)) = self.maps.get(cam) else {
            return rgb;
        };
        let mut v = match self.space {
            ColourSpace::Rgb => {
                let y = mul3(&pm.k, rgb);
                [y[0] + pm.c[0], y[1] + pm.c[1], y[2] + pm.c[2]]
            }
            ColourSpace::LAlphaBeta => {
                let l = mul3(&self.lms, rgb);
                let lg = [
                    ln_f32(l[0].max(LMS_FLOOR)),
                    ln_f32(l[1].max(LMS_FLOOR)),
                    ln_f32(l[2].max(LMS_FLOOR)),
                ];
                let y = mul3(&pm.k, lg);
                let e = [
                    exp_f32(y[0] + pm.c[0]),
                    exp_f32(y[1] + pm.c[1]),
                    exp_f32(y[2] + pm.c[2]),
                ];
                mul3(&self.lms_inv, e)
            }
        };
        if self.clamp {
            for x in &mut v {
                *x = x.clamp(0.0, 1.0);
            }
        }
        v
    }
}

/// Samples per block of [`ColourMapper::map_batch`].
const MAP_BLOCK: usize = 64;

impl ColourMapper {
    /// [`ColourMapper::map`] of every sample of `v` in place: the same values, computed a block
    /// of samples at a time channel by channel so that the logarithms, exponentials and matrix
    /// products vectorise (the per-sample map is most of the sampling's arithmetic).
    pub fn map_batch(&self, cam: usize, v: &mut [[f32; 3]]) {
        let Some(Some(pm)) = self.maps.get(cam) else {
            return;
        };
        for blk in v.chunks_mut(MAP_BLOCK) {
            let n = blk.len();
            let mut ch = [[0.0f32; MAP_BLOCK]; 3];
            for (j, x) in blk.iter().enumerate() {
                for k in 0..3 {
                    ch[k][j] = x[k];
                }
            }
            let out = match self.space {
                ColourSpace::Rgb => affine_block(&pm.k, Some(&pm.c), &ch, n),
                ColourSpace::LAlphaBeta => {
                    let mut l = affine_block(&self.lms, None, &ch, n);
                    for row in &mut l {
                        for x in &mut row[..n] {
                            *x = ln_f32(x.max(LMS_FLOOR));
                        }
                    }
                    let mut y = affine_block(&pm.k, Some(&pm.c), &l, n);
                    for row in &mut y {
                        for x in &mut row[..n] {
                            *x = exp_f32(*x);
                        }
                    }
                    affine_block(&self.lms_inv, None, &y, n)
                }
            };
            for (j, x) in blk.iter_mut().enumerate() {
                for k in 0..3 {
                    x[k] = if self.clamp {
                        out[k][j].clamp(0.0, 1.0)
                    } else {
                        out[k][j]
                    };
                }
            }
        }
    }
}

impl ColourMapper {
    /// Maps the RGB texels at columns `cols` of the row `src` (interleaved, three values a
    /// texel) by camera `cam`'s map into the same columns of `dst`, [`MAP_BLOCK`] at a time
    /// through [`ColourMapper::map_batch`] (so [`ColourMapper::map`]'s bits). Other columns of
    /// `dst` are not touched.
    pub(crate) fn map_columns(&self, cam: usize, src: &[f32], cols: &[u32], dst: &mut [f32]) {
        let mut v = [[0.0f32; 3]; MAP_BLOCK];
        for chunk in cols.chunks(MAP_BLOCK) {
            for (x, &col) in v.iter_mut().zip(chunk) {
                let o = col as usize * 3;
                x.copy_from_slice(&src[o..o + 3]);
            }
            self.map_batch(cam, &mut v[..chunk.len()]);
            for (x, &col) in v.iter().zip(chunk) {
                let o = col as usize * 3;
                dst[o..o + 3].copy_from_slice(x);
            }
        }
    }
}

/// `m · v (+ c)` for the first `n` samples of a block held channel by channel, each output
/// summed in the order of [`mul3`] and then offset, as [`ColourMapper::map`] does: the same
/// values.
#[inline]
fn affine_block(
    m: &[[f32; 3]; 3],
    c: Option<&[f32; 3]>,
    v: &[[f32; MAP_BLOCK]; 3],
    n: usize,
) -> [[f32; MAP_BLOCK]; 3] {
    let mut out = [[0.0f32; MAP_BLOCK]; 3];
    for (r, o) in out.iter_mut().enumerate() {
        let (m0, m1, m2) = (m[r][0], m[r][1], m[r][2]);
        for j in 0..n {
            o[j] = m0 * v[0][j] + m1 * v[1][j] + m2 * v[2][j];
        }
        if let Some(c) = c {
            for x in &mut o[..n] {
                *x += c[r];
            }
        }
    }
    out
}

/// `ln 2` split into a part exact in `f32` products with small integers and the rest.
const LN2_HI: f32 = 0.693_145_75;
/// The rest of `ln 2` after [`LN2_HI`].
const LN2_LO: f32 = 1.428_606_8e-6;
/// `1.5 · 2²³`: adding and subtracting it rounds an `f32` of magnitude below `2²²` to an integer.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// Natural logarithm of a positive normal `f32` (the mapper's `LMS ≥ LMS_FLOOR`), inline and
/// branch-free: exponent and mantissa from the bits, mantissa reduced to `[√½, √2)`, then
/// `ln m = 2 atanh s` with `s = (m − 1)/(m + 1)` to `s⁹`. Within a few units in the last place
/// of [`f32::ln`] (tested), at a fraction of the cost of the libm call the per-sample colour
/// map otherwise spends most of its time in.
#[inline]
fn ln_f32(x: f32) -> f32 {
    debug_assert!(x.is_normal() && x > 0.0);
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    // Selects, not a branch, so that a loop of these vectorises.
    let big = m > std::f32::consts::SQRT_2;
    let m = if big { m * 0.5 } else { m };
    let e = e + i32::from(big);
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let poly = 2.0 / 3.0 + z * (2.0 / 5.0 + z * (2.0 / 7.0 + z * (2.0 / 9.0)));
    // ln m = 2s + 2s³/3 + 2s⁵/5 + …
    let ln_m = 2.0 * s + s * z * poly;
    let e = e as f32;
    e * LN2_HI + (e * LN2_LO + ln_m)
}

/// `eˣ` for the mapper's arguments (clamped into `[−87, 88]`, where the result is a normal
/// `f32`), inline and branch-free: `x = n ln 2 + r` with `|r| ≤ ½ ln 2`, `eʳ` to `r⁷`, times
/// `2ⁿ` from the bits. Within a few units in the last place of [`f32::exp`] (tested).
#[inline]
fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let t = x * std::f32::consts::LOG2_E + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    // `n` as an integer from the bits of `t` (same exponent as ROUND_MAGIC, ulp 1), not by a
    // saturating float-to-int cast, which keeps a loop of these from vectorising.
    let ni = t.to_bits() as i32 - ROUND_MAGIC.to_bits() as i32;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (1.0 / 2.0
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r / 5040.0))))));
    p * f32::from_bits(((ni + 127) as u32) << 23)
}

fn mat(m: [[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

fn lab_q() -> Matrix3<f64> {
    let s3 = 1.0 / 3f64.sqrt();
    let s6 = 1.0 / 6f64.sqrt();
    let s2 = 1.0 / 2f64.sqrt();
    Matrix3::new(s3, s3, s3, s6, s6, -2.0 * s6, s2, -s2, 0.0)
}

fn to_f32(m: &Matrix3<f64>) -> [[f32; 3]; 3] {
    let mut out = [[0.0f32; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            out[r][c] = m[(r, c)] as f32;
        }
    }
    out
}

#[inline]
fn mul3(m: &[[f32; 3]; 3], v: [f32; 3]) -> [f32; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// Converts one RGB value to the matching space (`lαβ` with natural logarithms, or RGB).
#[inline]
fn forward(space: ColourSpace, lms: &[[f32; 3]; 3], q: &[[f32; 3]; 3], rgb: [f32; 3]) -> [f32; 3] {
    match space {
        ColourSpace::Rgb => rgb,
        ColourSpace::LAlphaBeta => {
            let l = mul3(lms, rgb);
            mul3(
                q,
                [
                    l[0].max(LMS_FLOOR).ln(),
                    l[1].max(LMS_FLOOR).ln(),
                    l[2].max(LMS_FLOOR).ln(),
                ],
            )
        }
    }
}

/// Checks the per-camera inputs: equal counts, one texture shape, 3 channels.
pub(crate) fn check_layers(layers: &[Image], valid: &[Array2<bool>]) -> Result<(usize, usize)> {
    if layers.len() != valid.len() {
        return Err(TexError::LayerCount {
            layers: layers.len(),
            masks: valid.len(),
        });
    }
    let Some(first) = layers.first() else {
        return Err(TexError::InvalidParameter {
            name: "layers",
            message: "no camera layers given: give at least one".into(),
        });
    };
    let (h, w, _) = first.dim();
    if h == 0 || w == 0 {
        return Err(TexError::InvalidParameter {
            name: "texture size",
            message: format!("the layers are {h}×{w}: width and height must be positive"),
        });
    }
    for (i, (l, m)) in layers.iter().zip(valid).enumerate() {
        let d = l.dim();
        if d != (h, w, 3) {
            return Err(TexError::layer_shape(
                format!("layer {i}"),
                [h, w, 3],
                [d.0, d.1, d.2],
            ));
        }
        if m.dim() != (h, w) {
            return Err(TexError::mask_shape(i, [h, w], [m.dim().0, m.dim().1]));
        }
    }
    Ok((h, w))
}

/// Texels of the statistics: a texture of at least `4 · 2¹⁸` texels (1024²) is sampled on
/// the lattice of every `s`-th row and column, `s = ⌊√(texels / 2¹⁸)⌋`, so that about 2¹⁸
/// lattice points remain (a mean and a standard deviation over a quarter of a million
/// texels differ from the full ones in the fourth decimal); smaller textures use every texel.
#[must_use]
pub fn sample_stride(height: usize, width: usize) -> usize {
    (((height * width) as f64 / f64::from(1u32 << 18))
        .sqrt()
        .floor() as usize)
        .max(1)
}

/// Sums for means and variances of 3 channels.
#[derive(Clone, Copy, Default)]
struct Moments {
    n: f64,
    s: [f64; 3],
    ss: [f64; 3],
}

impl Moments {
    fn add(&mut self, v: [f32; 3]) {
        self.n += 1.0;
        for k in 0..3 {
            let x = f64::from(v[k]);
            self.s[k] += x;
            self.ss[k] += x * x;
        }
    }
    fn mean_std(&self) -> ([f64; 3], [f64; 3]) {
        let mut m = [0.0; 3];
        let mut sd = [0.0; 3];
        if self.n > 0.0 {
            for k in 0..3 {
                m[k] = self.s[k] / self.n;
                sd[k] = (self.ss[k] / self.n - m[k] * m[k]).max(0.0).sqrt();
            }
        }
        (m, sd)
    }
}

impl ColourMatch {
    /// Estimates the transfer of every camera to the reference with the default
    /// [`ColourConfig`] (the camera with the most valid texels, `lαβ`).
    ///
    /// # Errors
    /// See [`ColourMatch::estimate_with`].
    pub fn estimate(layers: &[Image], valid: &[Array2<bool>]) -> Result<ColourMatch> {
        Self::estimate_with(layers, valid, &ColourConfig::default())
    }

    /// Estimates the transfer of every camera to the reference (see the module docs).
    ///
    /// `layers[c]` is camera `c` sampled into texture space (`H × W × 3`), `valid[c]` the texels
    /// it sees.
    ///
    /// # Errors
    /// [`TexError::LayerCount`], [`TexError::Shape`], [`TexError::Shape`] for
    /// inconsistent inputs, [`TexError::InvalidParameter`] for no layers, a zero texture size
    /// or a reference camera out of range.
    pub fn estimate_with(
        layers: &[Image],
        valid: &[Array2<bool>],
        cfg: &ColourConfig,
    ) -> Result<ColourMatch> {
        check_layers(layers, valid)?;
        let n_cam = layers.len();
        let counts: Vec<usize> = valid
            .iter()
            .map(|m| m.iter().filter(|&&v| v).count())
            .collect();
        let reference = match cfg.reference {
            Some(r) if r >= n_cam => {
                return Err(TexError::InvalidParameter {
                    name: "reference",
                    message: format!("camera {r} chosen as reference, there are {n_cam} layers"),
                });
            }
            Some(r) => r,
            None => (0..n_cam)
                .max_by_key(|&c| (counts[c], n_cam - c))
                .unwrap_or(0),
        };
        // Overlap counts (over every texel).
        let mut overlap = vec![vec![0usize; n_cam]; n_cam];
        for a in 0..n_cam {
            for b in a + 1..n_cam {
                let n = valid[a]
                    .iter()
                    .zip(valid[b].iter())
                    .filter(|(x, y)| **x && **y)
                    .count();
                overlap[a][b] = n;
                overlap[b][a] = n;
            }
        }
        let lms = to_f32(&mat(RGB_TO_LMS));
        let q = to_f32(&lab_q());
        let (h, w, _) = layers[0].dim();
        let stride = sample_stride(h, w);
        // Moments of cameras `c` and `p` in the matching space over the texels both see, on
        // the lattice of every `stride`-th row and column.
        let pair_moments = |c: usize, p: usize| {
            let (mut mc, mut mp) = (Moments::default(), Moments::default());
            let (lc, lp) = (&layers[c], &layers[p]);
            for r in (0..h).step_by(stride) {
                for col in (0..w).step_by(stride) {
                    if valid[c][[r, col]] && valid[p][[r, col]] {
                        let px = |l: &Image| [l[[r, col, 0]], l[[r, col, 1]], l[[r, col, 2]]];
                        mc.add(forward(cfg.space, &lms, &q, px(lc)));
                        mp.add(forward(cfg.space, &lms, &q, px(lp)));
                    }
                }
            }
            (mc, mp)
        };
        let mut transfers: Vec<CameraTransfer> =
            (0..n_cam).map(|_| CameraTransfer::identity()).collect();
        transfers[reference].matched = true;
        let mut done = vec![false; n_cam];
        done[reference] = true;
        loop {
            // Prim: the largest overlap between a matched and an unmatched camera.
            let mut best: Option<(usize, usize, usize)> = None;
            for p in (0..n_cam).filter(|&p| done[p]) {
                for c in (0..n_cam).filter(|&c| !done[c]) {
                    let n = overlap[p][c];
                    if n >= cfg.min_shared_texels.max(1) && best.is_none_or(|b| n > b.2) {
                        best = Some((p, c, n));
                    }
                }
            }
            let Some((p, c, n)) = best else { break };
            let (mc, mp) = pair_moments(c, p);
            let (mu_c, sd_c) = mc.mean_std();
            let (mu_p, sd_p) = mp.mean_std();
            let tp = transfers[p].clone();
            let mut t = CameraTransfer {
                gain: [1.0; 3],
                offset: [0.0; 3],
                via: Some(p),
                shared_texels: n,
                matched: true,
            };
            for k in 0..3 {
                // c → p: y = μ_p + s (x − μ_c); then p → reference.
                let s = if sd_c[k] > STD_FLOOR && sd_p[k] > STD_FLOOR {
                    sd_p[k] / sd_c[k]
                } else {
                    1.0
                };
                let b_cp = mu_p[k] - s * mu_c[k];
                t.gain[k] = tp.gain[k] * s;
                t.offset[k] = tp.gain[k] * b_cp + tp.offset[k];
            }
            transfers[c] = t;
            done[c] = true;
        }
        Ok(ColourMatch {
            reference,
            space: cfg.space,
            clamp: cfg.clamp,
            transfers,
        })
    }

    /// The identity match of `cameras` cameras (nothing changes).
    #[must_use]
    pub fn identity(cameras: usize) -> ColourMatch {
        let mut transfers: Vec<CameraTransfer> =
            (0..cameras).map(|_| CameraTransfer::identity()).collect();
        for t in &mut transfers {
            t.matched = true;
        }
        ColourMatch {
            reference: 0,
            space: ColourSpace::LAlphaBeta,
            clamp: false,
            transfers,
        }
    }

    fn pixel_map(&self, cam: usize) -> Option<PixelMap> {
        let t = self.transfers.get(cam)?;
        let gain = Matrix3::from_diagonal(&nalgebra::Vector3::from(t.gain));
        let off = nalgebra::Vector3::from(t.offset);
        match self.space {
            ColourSpace::Rgb => Some(PixelMap {
                k: to_f32(&gain),
                c: [off[0] as f32, off[1] as f32, off[2] as f32],
            }),
            ColourSpace::LAlphaBeta => {
                let q = lab_q();
                let qi = q.try_inverse()?;
                let k = qi * gain * q;
                let c = qi * off;
                Some(PixelMap {
                    k: to_f32(&k),
                    c: [c[0] as f32, c[1] as f32, c[2] as f32],
                })
            }
        }
    }

    /// Maps camera `cam`'s layer to the reference's colours into `out` (resized when its shape
    /// differs from the layer's). A camera without a transfer (out of range) is copied
    /// unchanged. Every texel is mapped, seen or not; channels beyond the third are copied.
    pub fn apply_into(&self, cam: usize, layer: &Image, out: &mut Image) {
        self.apply_impl(cam, layer, None, out);
    }

    /// [`ColourMatch::apply_into`] for the texels where `mask` (the layer's validity) is true
    /// only: the others are copied unchanged (the per-frame path, which reads a layer only
    /// where its camera sees). A mask of another size maps every texel.
    pub fn apply_masked_into(
        &self,
        cam: usize,
        layer: &Image,
        mask: &Array2<bool>,
        out: &mut Image,
    ) {
        let (h, w, _) = layer.dim();
        let mask = mask.as_slice().filter(|m| m.len() == h * w);
        self.apply_impl(cam, layer, mask, out);
    }

    /// The per-texel maps of every camera, for mapping samples one at a time (the per-frame
    /// path maps each texel with its own camera's map while sampling; the result equals
    /// [`ColourMatch::apply_into`]'s, bit for bit).
    #[must_use]
    pub fn mapper(&self) -> ColourMapper {
        let lms = to_f32(&mat(RGB_TO_LMS));
        let lms_inv = mat(RGB_TO_LMS)
            .try_inverse()
            .map(|m| to_f32(&m))
            .unwrap_or(lms);
        ColourMapper {
            maps: (0..self.transfers.len())
                .map(|c| self.pixel_map(c))
                .collect(),
            lms,
            lms_inv,
            space: self.space,
            clamp: self.clamp,
        }
    }

    fn apply_impl(&self, cam: usize, layer: &Image, mask: Option<&[bool]>, out: &mut Image) {
        if out.dim() != layer.dim() {
            *out = Array3::zeros(layer.dim());
        }
        let (h, w, ch) = layer.dim();
        let mapper = self.mapper();
        if ch < 3 || mapper.maps.get(cam).is_none_or(Option::is_none) {
            out.assign(layer);
            return;
        }
        let map_px = |src: &[f32], dst: &mut [f32]| {
            let v = mapper.map(cam, [src[0], src[1], src[2]]);
            dst[..3].copy_from_slice(&v);
            dst[3..].copy_from_slice(&src[3..]);
        };
        match (layer.as_slice(), out.as_slice_mut()) {
            (Some(src), Some(dst)) => {
                let row = w * ch;
                let run = |(r, (s, d)): (usize, (&[f32], &mut [f32]))| {
                    for (c, (sp, dp)) in s.chunks_exact(ch).zip(d.chunks_exact_mut(ch)).enumerate()
                    {
                        if mask.is_none_or(|m| m[r * w + c]) {
                            map_px(sp, dp);
                        } else {
                            dp.copy_from_slice(sp);
                        }
                    }
                };
                #[cfg(feature = "rayon")]
                {
                    use rayon::prelude::*;
                    src.par_chunks(row.max(1))
                        .zip(dst.par_chunks_mut(row.max(1)))
                        .enumerate()
                        .for_each(run);
                }
                #[cfg(not(feature = "rayon"))]
                src.chunks(row.max(1))
                    .zip(dst.chunks_mut(row.max(1)))
                    .enumerate()
                    .for_each(run);
            }
            _ => {
                let mut s = vec![0.0f32; ch];
                let mut d = vec![0.0f32; ch];
                for r in 0..h {
                    for c in 0..w {
                        for k in 0..ch {
                            s[k] = layer[[r, c, k]];
                        }
                        if mask.is_none_or(|m| m[r * w + c]) {
                            map_px(&s, &mut d);
                        } else {
                            d.copy_from_slice(&s);
                        }
                        for k in 0..ch {
                            out[[r, c, k]] = d[k];
                        }
                    }
                }
            }
        }
    }

    /// Allocating twin of [`ColourMatch::apply_into`].
    #[must_use]
    pub fn apply(&self, cam: usize, layer: &Image) -> Image {
        let mut out = Array3::zeros(layer.dim());
        self.apply_into(cam, layer, &mut out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inline_ln_and_exp_agree_with_std_to_a_few_ulp() {
        // ln over the mapper's range (LMS_FLOOR up to bright values), relative to |ln x| + 1
        // ulp-scale, and exp over the range its arguments take.
        let (mut worst_ln, mut worst_exp) = (0.0f64, 0.0f64);
        for i in 0..=200_000 {
            let x = LMS_FLOOR * (4.0f32 / LMS_FLOOR).powf(i as f32 / 200_000.0);
            let (a, b) = (f64::from(ln_f32(x)), f64::from(x).ln());
            worst_ln = worst_ln.max((a - b).abs() / b.abs().max(1.0));
            let y = -12.0 + 15.0 * i as f32 / 200_000.0;
            let (a, b) = (f64::from(exp_f32(y)), f64::from(y).exp());
            worst_exp = worst_exp.max((a - b).abs() / b);
        }
        assert!(worst_ln < 4.0 * f64::from(f32::EPSILON), "ln: {worst_ln:e}");
        assert!(
            worst_exp < 4.0 * f64::from(f32::EPSILON),
            "exp: {worst_exp:e}"
        );
        // Exact at the identity.
        assert_eq!(ln_f32(1.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(exp_f32(0.0).to_bits(), 1.0f32.to_bits());
    }
    use approx::assert_abs_diff_eq;

    /// A smooth colourful test texture in `[0.15, 0.85]`.
    fn texture(h: usize, w: usize) -> Image {
        Array3::from_shape_fn((h, w, 3), |(r, c, k)| {
            let (x, y) = (c as f32 / w as f32, r as f32 / h as f32);
            let v = match k {
                0 => 0.5 + 0.3 * (6.0 * x + 1.0).sin() * (3.0 * y).cos(),
                1 => 0.45 + 0.25 * (5.0 * y - 2.0 * x).sin(),
                _ => 0.4 + 0.2 * (4.0 * x * y + 0.5).cos(),
            };
            v.clamp(0.15, 0.85)
        })
    }

    fn mean_abs(a: &Image, b: &Image, mask: &Array2<bool>) -> f32 {
        let mut s = 0.0f64;
        let mut n = 0usize;
        for ((r, c), &m) in mask.indexed_iter() {
            if m {
                for k in 0..3 {
                    s += f64::from((a[[r, c, k]] - b[[r, c, k]]).abs());
                }
                n += 3;
            }
        }
        (s / n.max(1) as f64) as f32
    }

    fn gain_offset(t: &Image, gain: [f32; 3], offset: [f32; 3]) -> Image {
        let mut o = t.clone();
        for ((_, _, k), v) in o.indexed_iter_mut() {
            *v = *v * gain[k] + offset[k];
        }
        o
    }

    #[test]
    fn rgb_space_recovers_gain_and_offset_exactly() {
        let (h, w) = (48, 64);
        let t = texture(h, w);
        let b = gain_offset(&t, [0.8, 0.9, 1.1], [0.05, -0.02, 0.01]);
        let valid = vec![
            Array2::from_elem((h, w), true),
            Array2::from_shape_fn((h, w), |(_, c)| c > 10),
        ];
        let cfg = ColourConfig {
            reference: Some(0),
            space: ColourSpace::Rgb,
            ..ColourConfig::default()
        };
        let cm =
            ColourMatch::estimate_with(&[t.clone(), b.clone()], &valid, &cfg).expect("estimate");
        assert_eq!(cm.reference, 0);
        assert_eq!(cm.transfers[1].via, Some(0));
        // The map over the shared region is b → t; the gain is 1/0.8 for red.
        assert_abs_diff_eq!(cm.transfers[1].gain[0], 1.0 / 0.8, epsilon = 1e-3);
        let fixed = cm.apply(1, &b);
        assert!(mean_abs(&fixed, &t, &valid[1]) < 1e-4);
    }

    #[test]
    fn lab_space_recovers_gain_and_offset_within_tolerance() {
        let (h, w) = (48, 64);
        let t = texture(h, w);
        let b = gain_offset(&t, [0.85, 0.9, 1.05], [0.03, 0.0, -0.02]);
        let valid = vec![
            Array2::from_elem((h, w), true),
            Array2::from_elem((h, w), true),
        ];
        let before = mean_abs(&b, &t, &valid[0]);
        let cm = ColourMatch::estimate_with(
            &[t.clone(), b.clone()],
            &valid,
            &ColourConfig {
                reference: Some(0),
                ..ColourConfig::default()
            },
        )
        .expect("estimate");
        let after = mean_abs(&cm.apply(1, &b), &t, &valid[0]);
        // lαβ only approximates a per-channel RGB gain: 1/100 of the value range, and ≥ 4× better.
        assert!(after < 0.01, "before {before}, after {after}");
        assert!(after * 4.0 < before, "before {before}, after {after}");
        // A uniform gain is a pure shift of l in log space: recovered up to the float error.
        let u = gain_offset(&t, [0.7; 3], [0.0; 3]);
        let cm = ColourMatch::estimate_with(
            &[t.clone(), u.clone()],
            &valid,
            &ColourConfig {
                reference: Some(0),
                ..ColourConfig::default()
            },
        )
        .expect("estimate");
        assert!(mean_abs(&cm.apply(1, &u), &t, &valid[0]) < 1e-3);
    }

    #[test]
    fn the_batched_map_gives_the_per_sample_values_bit_for_bit() {
        // Both spaces, clamped and not, the reference camera (identity) and a matched one;
        // inputs across and beyond [0, 1] (clamping, the LMS floor) and a batch length that is
        // not a multiple of the block.
        let (h, w) = (32, 40);
        let t = texture(h, w);
        let b = gain_offset(&t, [0.8, 0.95, 1.1], [0.02, -0.01, 0.03]);
        let valid = vec![
            Array2::from_elem((h, w), true),
            Array2::from_elem((h, w), true),
        ];
        let samples: Vec<[f32; 3]> = (0..157)
            .map(|i| {
                let f = |k: usize| ((i * (7 + 2 * k) + 3 * k) % 41) as f32 / 30.0 - 0.1;
                [f(0), f(1), f(2)]
            })
            .collect();
        for space in [ColourSpace::Rgb, ColourSpace::LAlphaBeta] {
            for clamp in [false, true] {
                let cm = ColourMatch::estimate_with(
                    &[t.clone(), b.clone()],
                    &valid,
                    &ColourConfig {
                        reference: Some(0),
                        space,
                        clamp,
                        ..ColourConfig::default()
                    },
                )
                .expect("estimate");
                let m = cm.mapper();
                for cam in 0..2 {
                    let mut batch = samples.clone();
                    m.map_batch(cam, &mut batch);
                    for (x, y) in samples.iter().zip(&batch) {
                        let one = m.map(cam, *x);
                        assert_eq!(
                            one.map(f32::to_bits),
                            y.map(f32::to_bits),
                            "{space:?}, clamp {clamp}, camera {cam}, input {x:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn reference_is_the_camera_with_most_texels_and_chains_through_overlaps() {
        let (h, w) = (40, 60);
        let t = texture(h, w);
        let l1 = gain_offset(&t, [0.9; 3], [0.05; 3]);
        let l2 = gain_offset(&t, [1.1; 3], [-0.05; 3]);
        // Camera 0 sees columns 0..30, camera 1 columns 20..60 (the most), camera 2 only 0..15:
        // camera 2 shares nothing with camera 1 and is matched through camera 0.
        let valid = vec![
            Array2::from_shape_fn((h, w), |(_, c)| c < 30),
            Array2::from_shape_fn((h, w), |(_, c)| c >= 20),
            Array2::from_shape_fn((h, w), |(_, c)| c < 15),
        ];
        let layers = [t.clone(), l1.clone(), l2.clone()];
        let cfg = ColourConfig {
            space: ColourSpace::Rgb,
            ..ColourConfig::default()
        };
        let cm = ColourMatch::estimate_with(&layers, &valid, &cfg).expect("estimate");
        assert_eq!(cm.reference, 1);
        assert_eq!(cm.transfers[0].via, Some(1));
        assert_eq!(cm.transfers[2].via, Some(0));
        assert!(cm.transfers.iter().all(|t| t.matched));
        // Everything maps to camera 1's colours.
        let m0 = cm.apply(0, &t);
        let m2 = cm.apply(2, &l2);
        let all = Array2::from_elem((h, w), true);
        assert!(mean_abs(&m0, &l1, &all) < 1e-3);
        assert!(mean_abs(&m2, &l1, &all) < 1e-3);
    }

    #[test]
    fn a_camera_without_overlap_keeps_the_identity() {
        let (h, w) = (20, 20);
        let t = texture(h, w);
        let valid = vec![
            Array2::from_shape_fn((h, w), |(_, c)| c < 10),
            Array2::from_shape_fn((h, w), |(_, c)| c >= 10),
        ];
        let cm = ColourMatch::estimate(&[t.clone(), t.clone()], &valid).expect("estimate");
        let other = 1 - cm.reference;
        assert!(!cm.transfers[other].matched);
        let out = cm.apply(other, &t);
        assert!(mean_abs(&out, &t, &Array2::from_elem((h, w), true)) < 1e-4);
    }

    #[test]
    fn bad_inputs_give_typed_errors() {
        let t = texture(8, 8);
        let m = Array2::from_elem((8, 8), true);
        assert!(matches!(
            ColourMatch::estimate(std::slice::from_ref(&t), &[m.clone(), m.clone()]),
            Err(TexError::LayerCount {
                layers: 1,
                masks: 2
            })
        ));
        assert!(matches!(
            ColourMatch::estimate(&[t.clone(), texture(8, 9)], &[m.clone(), m.clone()]),
            Err(TexError::Shape(_))
        ));
        assert!(matches!(
            ColourMatch::estimate(std::slice::from_ref(&t), &[Array2::from_elem((8, 7), true)]),
            Err(TexError::Shape(_))
        ));
        assert!(matches!(
            ColourMatch::estimate(
                &[Array3::zeros((0, 0, 3))],
                &[Array2::from_elem((0, 0), true)]
            ),
            Err(TexError::InvalidParameter { .. })
        ));
        assert!(matches!(
            ColourMatch::estimate(&[], &[]),
            Err(TexError::InvalidParameter { .. })
        ));
        let cfg = ColourConfig {
            reference: Some(3),
            ..ColourConfig::default()
        };
        assert!(matches!(
            ColourMatch::estimate_with(&[t], &[m], &cfg),
            Err(TexError::InvalidParameter {
                name: "reference",
                ..
            })
        ));
    }
}
