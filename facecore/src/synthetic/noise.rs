//! Deterministic pseudo-random numbers and lattice value noise for the synthetic actor.
//!
//! Everything is derived from a `u64` seed with SplitMix64 ([`crate::rand`]), so the actor is
//! bit-for-bit reproducible on every platform and independent of the thread count.

pub use crate::rand::{SplitMix64, derive_seed, mix64};

/// Stream of the head motion (see [`derive_seed`]).
pub const STREAM_MOTION: u64 = 1;
/// Stream of the per-clip lighting.
pub const STREAM_LIGHTING: u64 = 2;
/// Stream of the skin texture.
pub const STREAM_TEXTURE: u64 = 3;
/// Stream of the noise of the clicked fiducials.
pub const STREAM_FIDUCIALS: u64 = 4;
/// Stream of the background of camera `c` (`STREAM_BACKGROUND + c`).
pub const STREAM_BACKGROUND: u64 = 0x100;
/// Stream of the image noise: `STREAM_IMAGE_NOISE ^ (frame << 8) ^ camera`.
pub const STREAM_IMAGE_NOISE: u64 = 1 << 60;
/// Stream of the expression of clip `i` (`STREAM_EXPRESSION + i`).
pub const STREAM_EXPRESSION: u64 = 1 << 40;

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
