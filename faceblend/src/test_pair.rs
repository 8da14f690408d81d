//! Procedural texture pairs related by a known smooth displacement, for tests, benches and
//! examples.
//!
//! [`ProceduralTexture`] is a continuous function of the texel coordinates (value noise at
//! several scales, quintic interpolation), so a warped copy `T(x + d(x))` is evaluated exactly
//! instead of resampled. [`SmoothField`] builds the displacement the same way as the peer
//! script `shared/peers/flow.py`: per component a sum of 4 sinusoids with wave numbers drawn
//! in `[0.5, 2.5]` cycles per image side, amplitudes in `[0.5, 1]`, random phases, scaled so
//! that the largest `|d|` on the texel grid equals the requested maximum. [`AffineField`] and
//! [`BumpField`] model what two takes of a face differ by: a small global similarity (the head
//! a little larger or turned) and local bumps ([`affine_bump_pair`]); every field implements
//! [`Displacement`]. [`image_affine_bump_pair`] makes such a pair from a stored image (the
//! synthetic actor's face texture) the way the peer script `benches/peer_pair.py` does.

use facecore::Par;
use ndarray::{Array2, Array3};

/// The crates' one deterministic generator ([`facecore::rand`]), for test data.
pub use facecore::rand::SplitMix64;
use facecore::rand::mix64 as mix;

/// Value noise at several scales, `channels` channels, values in `[0, 1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ProceduralTexture {
    seed: u64,
    channels: usize,
    /// Lattice spacings in texels with their amplitudes.
    octaves: Vec<(f64, f64)>,
}

impl ProceduralTexture {
    /// Noise with lattice spacings 64, 32, 16, 8, 4 and 2 texels (amplitudes ∝ spacing^0.6).
    #[must_use]
    pub fn new(seed: u64, channels: usize) -> Self {
        let octaves = [64.0f64, 32.0, 16.0, 8.0, 4.0, 2.0]
            .iter()
            .map(|&s| (s, s.powf(0.6)))
            .collect();
        ProceduralTexture {
            seed,
            channels: channels.max(1),
            octaves,
        }
    }

    fn lattice(&self, octave: usize, ch: usize, ix: i64, iy: i64) -> f64 {
        let h = mix(self.seed
            ^ (octave as u64).wrapping_mul(0x1000_0000_01B3)
            ^ (ch as u64).wrapping_mul(0x9E37_79B9)
            ^ (ix as u64).wrapping_mul(0x85EB_CA6B)
            ^ (iy as u64).wrapping_mul(0xC2B2_AE35_0000_0001));
        (h >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The texture at continuous texel coordinates `(x, y)`, all channels into `out`.
    pub fn eval(&self, x: f64, y: f64, out: &mut [f32]) {
        let total: f64 = self.octaves.iter().map(|o| o.1).sum();
        for (ch, o) in out.iter_mut().enumerate().take(self.channels) {
            let mut acc = 0.0;
            for (k, &(s, a)) in self.octaves.iter().enumerate() {
                let (u, v) = (x / s, y / s);
                let (ix, iy) = (u.floor(), v.floor());
                let (fx, fy) = (quintic(u - ix), quintic(v - iy));
                let (ix, iy) = (ix as i64, iy as i64);
                // Channels share most of their structure (as skin colour channels do).
                let c = if k % 2 == 0 { 0 } else { ch };
                let v00 = self.lattice(k, c, ix, iy);
                let v10 = self.lattice(k, c, ix + 1, iy);
                let v01 = self.lattice(k, c, ix, iy + 1);
                let v11 = self.lattice(k, c, ix + 1, iy + 1);
                let top = v00 + (v10 - v00) * fx;
                let bot = v01 + (v11 - v01) * fx;
                acc += a * (top + (bot - top) * fy);
            }
            let t = acc / total;
            *o = (0.5 + 1.8 * (t - 0.5)).clamp(0.0, 1.0) as f32;
        }
    }

    /// Renders `T` on a `width × height` grid.
    #[must_use]
    pub fn render(&self, width: usize, height: usize) -> Array3<f32> {
        self.render_displaced(width, height, |_, _| [0.0, 0.0])
    }

    /// Renders `T(x + d(x))` for a displacement function `d` (in bands of rows on rayon's pool:
    /// test data, the same values on any thread count).
    #[must_use]
    pub fn render_displaced(
        &self,
        width: usize,
        height: usize,
        d: impl Fn(f64, f64) -> [f64; 2] + Sync,
    ) -> Array3<f32> {
        let ch = self.channels;
        let mut img = Array3::<f32>::zeros((height, width, ch));
        let slice = img.as_slice_mut().expect("fresh arrays are contiguous");
        facecore::par::for_rows(Par::Rayon, slice, width * ch, |r, row| {
            for c in 0..width {
                let (x, y) = (c as f64, r as f64);
                let dd = d(x, y);
                self.eval(x + dd[0], y + dd[1], &mut row[c * ch..(c + 1) * ch]);
            }
        });
        img
    }
}

fn quintic(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// A smooth analytic displacement field (sums of low-frequency sinusoids), as in
/// `shared/peers/flow.py`.
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothField {
    /// Side length the wave numbers refer to (coordinates are divided by it).
    pub size: f64,
    /// Per component: `(kx, ky, amplitude, phase)` terms, `kx, ky` in radians per side.
    pub terms: [Vec<(f64, f64, f64, f64)>; 2],
}

impl SmoothField {
    /// A random field over an `n × n` texture whose largest magnitude on the texel grid is
    /// `max_px` texels.
    #[must_use]
    pub fn random(n: usize, max_px: f64, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let mut terms: [Vec<(f64, f64, f64, f64)>; 2] = [Vec::new(), Vec::new()];
        for comp in &mut terms {
            for _ in 0..4 {
                let kx = rng.uniform(0.5, 2.5) * std::f64::consts::TAU;
                let ky = rng.uniform(0.5, 2.5) * std::f64::consts::TAU;
                let a = rng.uniform(0.5, 1.0);
                let ph = rng.uniform(0.0, std::f64::consts::TAU);
                comp.push((kx, ky, a, ph));
            }
        }
        let mut f = SmoothField {
            size: n as f64,
            terms,
        };
        let max = max_magnitude(&f, n);
        let k = if max > 0.0 { max_px / max } else { 0.0 };
        for comp in &mut f.terms {
            for t in comp.iter_mut() {
                t.2 *= k;
            }
        }
        f
    }

    /// The displacement at texel coordinates `(x, y)`.
    #[must_use]
    pub fn eval(&self, x: f64, y: f64) -> [f64; 2] {
        let (u, v) = (x / self.size, y / self.size);
        let mut d = [0.0; 2];
        for (k, comp) in self.terms.iter().enumerate() {
            for &(kx, ky, a, ph) in comp {
                d[k] += a * (kx * u + ky * v + ph).sin();
            }
        }
        d
    }

    /// The field on a `width × height` grid, shape `(height, width, 2)`.
    #[must_use]
    pub fn dense(&self, width: usize, height: usize) -> Array3<f32> {
        Displacement::dense(self, width, height)
    }
}

impl Displacement for SmoothField {
    fn eval(&self, x: f64, y: f64) -> [f64; 2] {
        SmoothField::eval(self, x, y)
    }
}

/// A known displacement field `d(x)` of a test pair.
pub trait Displacement: Sync {
    /// The displacement at texel coordinates `(x, y)`.
    fn eval(&self, x: f64, y: f64) -> [f64; 2];

    /// The field on a `width × height` grid, shape `(height, width, 2)`.
    #[must_use]
    fn dense(&self, width: usize, height: usize) -> Array3<f32> {
        Array3::from_shape_fn((height, width, 2), |(r, c, k)| {
            self.eval(c as f64, r as f64)[k] as f32
        })
    }
}

/// An affine displacement `d(x) = M (x − c)` about a centre `c`: the small global motion
/// between two takes (the head sits a little larger or turned in one of them).
#[derive(Debug, Clone, PartialEq)]
pub struct AffineField {
    /// The matrix `M` (row-major), `d = M (x − c)`.
    pub matrix: [[f64; 2]; 2],
    /// The centre `c` in texel coordinates.
    pub centre: [f64; 2],
}

impl AffineField {
    /// The similarity `x ↦ (1 + scale) R(rotation) (x − c) + c` about the centre of an
    /// `n × n` texture as a displacement, `M = (1 + scale) R − I` (`rotation` in radians).
    #[must_use]
    pub fn similarity(n: usize, scale: f64, rotation: f64) -> Self {
        let (s, c) = rotation.sin_cos();
        let k = 1.0 + scale;
        let mid = (n as f64 - 1.0) / 2.0;
        AffineField {
            matrix: [[k * c - 1.0, -k * s], [k * s, k * c - 1.0]],
            centre: [mid, mid],
        }
    }
}

impl Displacement for AffineField {
    fn eval(&self, x: f64, y: f64) -> [f64; 2] {
        let (u, v) = (x - self.centre[0], y - self.centre[1]);
        let m = &self.matrix;
        [m[0][0] * u + m[0][1] * v, m[1][0] * u + m[1][1] * v]
    }
}

/// One Gaussian bump of a [`BumpField`]: `vector · exp(−|x − centre|² / (2 σ²))`.
#[derive(Debug, Clone, PartialEq)]
pub struct Bump {
    /// Centre in texel coordinates.
    pub centre: [f64; 2],
    /// Width `σ` in texels.
    pub sigma: f64,
    /// Displacement at the centre, texels.
    pub vector: [f64; 2],
}

/// Local motion: a sum of Gaussian bumps (a brow, a cheek, a lip moving on its own), as
/// `benches/peer_pair.py --field bumps` makes them.
#[derive(Debug, Clone, PartialEq)]
pub struct BumpField {
    /// The bumps.
    pub bumps: Vec<Bump>,
}

impl BumpField {
    /// Bumps per random field.
    pub const COUNT: usize = 12;

    /// [`BumpField::COUNT`] bumps over an `n × n` texture: centres uniform in the middle 70 %,
    /// widths 4–10 % of the side, random directions, amplitudes in `[0.5, 1]`, scaled so that
    /// the largest `|d|` on the texel grid is `max_px` texels.
    #[must_use]
    pub fn random(n: usize, max_px: f64, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let side = n as f64;
        let bumps = (0..Self::COUNT)
            .map(|_| {
                let centre = [
                    rng.uniform(0.15, 0.85) * side,
                    rng.uniform(0.15, 0.85) * side,
                ];
                let sigma = rng.uniform(0.04, 0.10) * side;
                let ang = rng.uniform(0.0, std::f64::consts::TAU);
                let amp = rng.uniform(0.5, 1.0);
                Bump {
                    centre,
                    sigma,
                    vector: [amp * ang.cos(), amp * ang.sin()],
                }
            })
            .collect();
        let mut f = BumpField { bumps };
        let max = max_magnitude(&f, n);
        let k = if max > 0.0 { max_px / max } else { 0.0 };
        for b in &mut f.bumps {
            b.vector = [k * b.vector[0], k * b.vector[1]];
        }
        f
    }
}

impl Displacement for BumpField {
    fn eval(&self, x: f64, y: f64) -> [f64; 2] {
        let mut d = [0.0; 2];
        for b in &self.bumps {
            let (dx, dy) = (x - b.centre[0], y - b.centre[1]);
            let g = (-(dx * dx + dy * dy) / (2.0 * b.sigma * b.sigma)).exp();
            d[0] += g * b.vector[0];
            d[1] += g * b.vector[1];
        }
        d
    }
}

/// A global affine motion plus local bumps, `d = d_affine + d_bumps`.
#[derive(Debug, Clone, PartialEq)]
pub struct AffineBumps {
    /// The global part.
    pub affine: AffineField,
    /// The local part.
    pub bumps: BumpField,
}

impl Displacement for AffineBumps {
    fn eval(&self, x: f64, y: f64) -> [f64; 2] {
        let (a, b) = (self.affine.eval(x, y), self.bumps.eval(x, y));
        [a[0] + b[0], a[1] + b[1]]
    }
}

/// The largest `|d|` of a field on the texel grid of an `n × n` texture.
fn max_magnitude(f: &impl Displacement, n: usize) -> f64 {
    let mut max = 0.0f64;
    for r in 0..n {
        for c in 0..n {
            let d = f.eval(c as f64, r as f64);
            max = max.max(d[0].hypot(d[1]));
        }
    }
    max
}

/// A registration test pair: `T_last = T`, `T_first = T(x + d(x))`, so the registration of
/// `T_last` onto `T_first` should recover `d`.
#[derive(Debug, Clone, PartialEq)]
pub struct TestPair<F = SmoothField> {
    /// The outgoing reference texture (`T_last`).
    pub last: Array3<f32>,
    /// The incoming reference texture (`T_first`).
    pub first: Array3<f32>,
    /// The true displacement.
    pub field: F,
    /// The valid region ([`warped_pair`]: a large smooth blob away from the border).
    pub mask: Array2<bool>,
}

/// `T_last` = the procedural texture of `seed`, `T_first` = it displaced by `field`.
fn render_pair<F: Displacement>(
    n: usize,
    channels: usize,
    seed: u64,
    field: F,
    mask: Array2<bool>,
) -> TestPair<F> {
    let tex = ProceduralTexture::new(seed, channels);
    let last = tex.render(n, n);
    let first = tex.render_displaced(n, n, |x, y| field.eval(x, y));
    TestPair {
        last,
        first,
        field,
        mask,
    }
}

/// Builds an `n × n` [`TestPair`] with a displacement of at most `max_px` texels.
#[must_use]
pub fn warped_pair(n: usize, max_px: f64, channels: usize, seed: u64) -> TestPair {
    let field = SmoothField::random(n, max_px, seed ^ 0xF1E1D);
    render_pair(n, channels, seed, field, blob_mask(n, n, 0.42))
}

/// Builds an `n × n` [`TestPair`] whose field is a similarity about the texture centre
/// (`scale`, `rotation` in radians, [`AffineField::similarity`]) plus [`BumpField`] bumps of at
/// most `bump_px` texels; the mask is the whole texture, so the field reaches the border.
#[must_use]
pub fn affine_bump_pair(
    n: usize,
    scale: f64,
    rotation: f64,
    bump_px: f64,
    channels: usize,
    seed: u64,
) -> TestPair<AffineBumps> {
    let field = AffineBumps {
        affine: AffineField::similarity(n, scale, rotation),
        bumps: BumpField::random(n, bump_px, seed ^ 0xB0B5),
    };
    render_pair(n, channels, seed, field, Array2::from_elem((n, n), true))
}

/// The inverse of a displacement field: `f` with `f(x) = −d(x + f(x))`, so that the warp by
/// `d` followed by the warp by `f` is the identity (`I₁(x) = I₀(x + d(x))` gives
/// `I₀(x) = I₁(x + f(x))`). Evaluated by fixed-point iteration, as `shared/peers/flow.py` does.
#[derive(Debug, Clone, PartialEq)]
pub struct InverseField<F> {
    /// The forward field `d`.
    pub forward: F,
}

impl<F: Displacement> InverseField<F> {
    /// Fixed-point iterations at most (each contracts by the field's largest gradient, about 1 %
    /// for the fields here).
    const ITERATIONS: usize = 50;
    /// Stop when an iteration moves `f` by less than this many texels.
    const TOLERANCE: f64 = 1e-9;
}

impl<F: Displacement> Displacement for InverseField<F> {
    fn eval(&self, x: f64, y: f64) -> [f64; 2] {
        let d = self.forward.eval(x, y);
        let mut f = [-d[0], -d[1]];
        for _ in 0..Self::ITERATIONS {
            let d = self.forward.eval(x + f[0], y + f[1]);
            let next = [-d[0], -d[1]];
            let moved = (next[0] - f[0]).abs().max((next[1] - f[1]).abs());
            f = next;
            if moved < Self::TOLERANCE {
                break;
            }
        }
        f
    }
}

/// Quantisation steps of the 8-bit texture files.
const EIGHT_BIT_STEPS: f32 = 255.0;

/// Rec. 601 luma weights, as OpenCV's grey conversion of `benches/peer_pair.py`.
const REC601: [f32; 3] = [0.299, 0.587, 0.114];

/// A pair made from a stored image the way `benches/peer_pair.py` makes its pairs from a face
/// texture, so the registration and OpenCV's DIS face the same kind of problem: the image as an
/// 8-bit grey file (each channel rounded to 8 bits, Rec. 601 grey rounded again) is `T_first =
/// I₀`, and `T_last = I₁` is it sampled bilinearly at `x + d(x)` (clamped at the border) and
/// rounded to 8 bits, so flat regions carry the 8-bit steps of texture files. The field to
/// recover, `T_first(x) ≈ T_last(x + f(x))`, is the inverse of `d` ([`InverseField`]); the
/// mask is the whole texture. `d` is a similarity about the texture centre (`scale`,
/// `rotation` in radians) plus [`BumpField`] bumps of at most `bump_px` texels, as in
/// [`affine_bump_pair`] (`bump_px = 0` gives the similarity alone, `scale = rotation = 0` the
/// bumps alone).
#[must_use]
pub fn image_affine_bump_pair(
    image: &Array3<f32>,
    scale: f64,
    rotation: f64,
    bump_px: f64,
    seed: u64,
) -> TestPair<InverseField<AffineBumps>> {
    let (h, w, ch) = image.dim();
    let n = w.max(h);
    let forward = AffineBumps {
        affine: AffineField::similarity(n, scale, rotation),
        bumps: BumpField::random(n, bump_px, seed ^ 0xB0B5),
    };
    let quantise = |v: f32| (v.clamp(0.0, 1.0) * EIGHT_BIT_STEPS).round() / EIGHT_BIT_STEPS;
    let grey: Vec<f32> = image
        .as_slice()
        .map(|s| s.to_vec())
        .unwrap_or_else(|| image.iter().copied().collect())
        .chunks_exact(ch)
        .map(|p| {
            if ch >= 3 {
                quantise((0..3).map(|k| REC601[k] * quantise(p[k])).sum())
            } else {
                quantise(p[0])
            }
        })
        .collect();
    let mut last = Array3::<f32>::zeros((h, w, 1));
    let slice = last.as_slice_mut().expect("fresh arrays are contiguous");
    facecore::par::for_rows(Par::Rayon, slice, w, |r, row| {
        for (c, out) in row.iter_mut().enumerate() {
            let d = forward.eval(c as f64, r as f64);
            let (x, y) = ((c as f64 + d[0]) as f32, (r as f64 + d[1]) as f32);
            let mut v = [0.0f32];
            facecore::image::sample_clamped_f32(&grey, (w, h, 1), x, y, &mut v);
            *out = quantise(v[0]);
        }
    });
    let first = Array3::from_shape_vec((h, w, 1), grey).expect("one value per texel");
    TestPair {
        last,
        first,
        field: InverseField { forward },
        mask: Array2::from_elem((h, w), true),
    }
}

/// A smooth irregular blob centred in the texture, radius `≈ coverage · min(w, h)`.
#[must_use]
pub fn blob_mask(width: usize, height: usize, coverage: f64) -> Array2<bool> {
    let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    let r0 = coverage * width.min(height) as f64;
    Array2::from_shape_fn((height, width), |(r, c)| {
        let (dx, dy) = (c as f64 - cx, r as f64 - cy);
        let th = dy.atan2(dx);
        let rad = r0 * (1.0 + 0.06 * (2.0 * th + 0.3).cos() + 0.04 * (3.0 * th + 1.1).cos());
        dx.hypot(dy) < rad
    })
}

/// Mean end-point error `|d_est − d_true|` over the texels where `mask` is true.
///
/// # Panics
/// When the shapes differ.
#[must_use]
pub fn mean_endpoint_error(est: &Array3<f32>, truth: &Array3<f32>, mask: &Array2<bool>) -> f64 {
    assert_eq!(est.dim(), truth.dim(), "fields of one shape");
    let (mut s, mut n) = (0.0f64, 0usize);
    for ((r, c), &m) in mask.indexed_iter() {
        if m {
            let dx = f64::from(est[[r, c, 0]] - truth[[r, c, 0]]);
            let dy = f64::from(est[[r, c, 1]] - truth[[r, c, 1]]);
            s += dx.hypot(dy);
            n += 1;
        }
    }
    if n == 0 { f64::NAN } else { s / n as f64 }
}
