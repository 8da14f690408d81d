//! Deterministic pseudo-random numbers and lattice value noise for the synthetic actor.
//!
//! Everything is derived from a `u64` seed with SplitMix64 (Steele, Lea, Flood 2014), so the
//! actor is bit-for-bit reproducible on every platform and independent of the thread count.

/// The SplitMix64 generator: tiny, fast and statistically sound for test data.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

/// Stream of the head motion (see [`derive_seed`]).
pub const STREAM_MOTION: u64 = 1;
/// Stream of the per-clip lighting.
pub const STREAM_LIGHTING: u64 = 2;
/// Stream of the skin texture.
pub const STREAM_TEXTURE: u64 = 3;
/// Stream of the background of camera `c` (`STREAM_BACKGROUND + c`).
pub const STREAM_BACKGROUND: u64 = 0x100;
/// Stream of the image noise: `STREAM_IMAGE_NOISE ^ (frame << 8) ^ camera`.
pub const STREAM_IMAGE_NOISE: u64 = 1 << 60;
/// Stream of the expression of clip `i` (`STREAM_EXPRESSION + i`).
pub const STREAM_EXPRESSION: u64 = 1 << 40;

/// SplitMix64's increment (the golden ratio in 64 bits).
const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output function: a bijective 64-bit mixer.
#[inline]
#[must_use]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived from `seed` and a stream index, so that independent streams do not correlate.
#[inline]
#[must_use]
pub fn derive_seed(seed: u64, stream: u64) -> u64 {
    mix64(seed ^ mix64(stream.wrapping_add(GOLDEN)))
}

impl SplitMix64 {
    /// A generator from a seed.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN);
        mix64(self.state)
    }

    /// A uniform number in `[0, 1)` with 53 random bits.
    #[inline]
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform number in `[lo, hi)`.
    #[inline]
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// A standard normal number (Box–Muller).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.next_f64(); // (0, 1]
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Hash of an integer lattice point to a value in `[-1, 1]`.
#[inline]
fn lattice(seed: u64, x: i64, y: i64, z: i64) -> f64 {
    let h = mix64(
        seed ^ (x as u64).wrapping_mul(0x8CB9_2BA7_2F3D_8DD7)
            ^ (y as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93)
            ^ (z as u64).wrapping_mul(0xA076_1D64_78BD_642F),
    );
    (h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
}

/// Quintic fade `6t⁵ − 15t⁴ + 10t³` (C² continuous lattice interpolation).
#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// 3-D value noise in `[-1, 1]` with unit lattice spacing (its energy lies at wavelengths of
/// about one to a few lattice cells).
#[must_use]
pub fn value_noise3(seed: u64, p: [f64; 3]) -> f64 {
    let fx = p[0].floor();
    let fy = p[1].floor();
    let fz = p[2].floor();
    let (ix, iy, iz) = (fx as i64, fy as i64, fz as i64);
    let (tx, ty, tz) = (fade(p[0] - fx), fade(p[1] - fy), fade(p[2] - fz));
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let mut acc = [0.0f64; 4];
    for (k, slot) in acc.iter_mut().enumerate() {
        let dy = (k & 1) as i64;
        let dz = (k >> 1) as i64;
        let a = lattice(seed, ix, iy + dy, iz + dz);
        let b = lattice(seed, ix + 1, iy + dy, iz + dz);
        *slot = lerp(a, b, tx);
    }
    let y0 = lerp(acc[0], acc[1], ty);
    let y1 = lerp(acc[2], acc[3], ty);
    lerp(y0, y1, tz)
}

/// Band-limited fractal noise: octaves of [`value_noise3`] with wavelengths `wavelengths`
/// (metres) and amplitudes `amplitudes`; an octave whose wavelength is shorter than
/// `min_wavelength` fades out (weight `smoothstep(1, 2, λ / min_wavelength)`), so that no
/// detail is finer than the texture can hold.
#[must_use]
pub fn band_limited_noise(
    seed: u64,
    p: [f64; 3],
    wavelengths: &[f64],
    amplitudes: &[f64],
    min_wavelength: f64,
) -> f64 {
    let mut acc = 0.0;
    for (o, (&lambda, &amp)) in wavelengths.iter().zip(amplitudes).enumerate() {
        let w = band_weight(lambda, min_wavelength);
        if w <= 0.0 {
            continue;
        }
        let s = derive_seed(seed, o as u64);
        // Offset each octave so that lattice points of different octaves do not line up.
        let off = 0.37 * o as f64;
        let q = [
            p[0] / lambda + off,
            p[1] / lambda - off,
            p[2] / lambda + 2.0 * off,
        ];
        acc += w * amp * value_noise3(s, q);
    }
    acc
}

/// Weight of a detail of wavelength `lambda` when the finest allowed is `min_wavelength`.
#[inline]
#[must_use]
pub fn band_weight(lambda: f64, min_wavelength: f64) -> f64 {
    smoothstep(1.0, 2.0, lambda / min_wavelength)
}

/// Hermite smoothstep from `e0` (0) to `e1` (1); `e0 > e1` gives a falling step.
#[inline]
#[must_use]
pub fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_is_deterministic_and_uniform() {
        let mut a = SplitMix64::new(7);
        let mut b = SplitMix64::new(7);
        let xs: Vec<f64> = (0..10_000).map(|_| a.next_f64()).collect();
        let ys: Vec<f64> = (0..10_000).map(|_| b.next_f64()).collect();
        assert_eq!(xs, ys);
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.02, "mean {mean}");
        assert!(xs.iter().all(|&x| (0.0..1.0).contains(&x)));
    }

    #[test]
    fn normal_has_unit_variance() {
        let mut r = SplitMix64::new(3);
        let xs: Vec<f64> = (0..20_000).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }

    #[test]
    fn value_noise_interpolates_lattice_and_is_bounded() {
        let v = value_noise3(1, [2.0, 3.0, 4.0]);
        assert!((v - lattice(1, 2, 3, 4)).abs() < 1e-12);
        for i in 0..1000 {
            let t = i as f64 * 0.013;
            let n = value_noise3(5, [t, 0.5 * t, -t]);
            assert!((-1.0..=1.0).contains(&n));
        }
    }

    #[test]
    fn band_weight_fades_fine_octaves() {
        assert!(band_weight(0.5, 1.0) < 1e-12);
        assert!((band_weight(3.0, 1.0) - 1.0).abs() < 1e-12);
    }
}
