//! Ground-truth head motion and per-clip lighting.
//!
//! The head turns about its centre by sums of slow sines (yaw up to 12°, pitch 7°, roll 3.8°,
//! so the rotation angle never exceeds 15° at [`SyntheticConfig::motion_scale`] 1) and drifts by a
//! few centimetres (x 2.1 cm, y 1.2 cm, z 1.8 cm at most). Each clip after the first is lit by
//! a global gain with a slight tint.
//!
//! [`SyntheticConfig::motion_scale`]: super::SyntheticConfig::motion_scale

use nalgebra::Vector3;

use super::noise::{STREAM_LIGHTING, STREAM_MOTION, SplitMix64, derive_seed};

/// One degree in radians.
const DEG: f64 = std::f64::consts::PI / 180.0;

/// Peak amplitudes (radians) of the three sines of yaw (about `y`), pitch (`x`), roll (`z`).
const ROTATION_AMPLITUDES: [[f64; 3]; 3] = [
    [6.0 * DEG, 4.0 * DEG, 2.0 * DEG],
    [4.0 * DEG, 2.0 * DEG, 1.0 * DEG],
    [2.0 * DEG, 1.2 * DEG, 0.6 * DEG],
];
/// Peak amplitudes (metres) of the three sines of the `x`, `y`, `z` translation.
const TRANSLATION_AMPLITUDES: [[f64; 3]; 3] = [
    [0.012, 0.006, 0.003],
    [0.006, 0.004, 0.002],
    [0.010, 0.005, 0.003],
];
/// Frequency ranges (Hz) of the three sines of every component: slow, medium, faster.
const FREQUENCIES: [[f64; 2]; 3] = [[0.05, 0.12], [0.15, 0.3], [0.3, 0.55]];

/// Largest head rotation angle at motion scale 1 (radians): the norm of the summed amplitudes.
#[must_use]
pub fn max_rotation_angle() -> f64 {
    ROTATION_AMPLITUDES
        .iter()
        .map(|a| a.iter().sum::<f64>().powi(2))
        .sum::<f64>()
        .sqrt()
}

/// One sinusoid.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sine {
    amplitude: f64,
    frequency: f64,
    phase: f64,
}

/// The scripted head motion.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadMotion {
    /// Rotation components (about x, y, z) and translation components (x, y, z).
    rotation: [[Sine; 3]; 3],
    translation: [[Sine; 3]; 3],
}

fn sines(rng: &mut SplitMix64, amps: &[f64; 3], scale: f64) -> [Sine; 3] {
    let mut out = [Sine {
        amplitude: 0.0,
        frequency: 0.0,
        phase: 0.0,
    }; 3];
    for (k, s) in out.iter_mut().enumerate() {
        *s = Sine {
            amplitude: amps[k] * scale,
            frequency: rng.uniform(FREQUENCIES[k][0], FREQUENCIES[k][1]),
            phase: rng.uniform(0.0, std::f64::consts::TAU),
        };
    }
    out
}

fn eval(s: &[Sine; 3], t: f64) -> f64 {
    s.iter()
        .map(|s| s.amplitude * (std::f64::consts::TAU * s.frequency * t + s.phase).sin())
        .sum()
}

impl HeadMotion {
    /// The motion of a seed, amplitudes scaled by `scale` (0 = still, 1 = up to 15°).
    #[must_use]
    pub fn new(seed: u64, scale: f64) -> Self {
        let mut rng = SplitMix64::new(derive_seed(seed, STREAM_MOTION));
        // Order of ROTATION_AMPLITUDES: yaw, pitch, roll.
        let yaw = sines(&mut rng, &ROTATION_AMPLITUDES[0], scale);
        let pitch = sines(&mut rng, &ROTATION_AMPLITUDES[1], scale);
        let roll = sines(&mut rng, &ROTATION_AMPLITUDES[2], scale);
        let tx = sines(&mut rng, &TRANSLATION_AMPLITUDES[0], scale);
        let ty = sines(&mut rng, &TRANSLATION_AMPLITUDES[1], scale);
        let tz = sines(&mut rng, &TRANSLATION_AMPLITUDES[2], scale);
        HeadMotion {
            rotation: [pitch, yaw, roll],
            translation: [tx, ty, tz],
        }
    }

    /// Axis-angle rotation `ω` (about the model centre) and offset at time `t` seconds.
    #[must_use]
    pub fn at(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let w = Vector3::new(
            eval(&self.rotation[0], t),
            eval(&self.rotation[1], t),
            eval(&self.rotation[2], t),
        );
        let o = Vector3::new(
            eval(&self.translation[0], t),
            eval(&self.translation[1], t),
            eval(&self.translation[2], t),
        );
        (w, o)
    }
}

/// Range of the global lighting gain of clips after the first.
pub const LIGHT_GAIN_RANGE: [f64; 2] = [0.85, 1.1];
/// Largest relative tint per channel.
pub const LIGHT_TINT: f64 = 0.05;

/// Lighting gains of `clips` clips: the first at `[1, 1, 1]`, the others a random gain and tint.
#[must_use]
pub fn clip_lighting(seed: u64, clips: usize) -> Vec<[f32; 3]> {
    let mut rng = SplitMix64::new(derive_seed(seed, STREAM_LIGHTING));
    (0..clips)
        .map(|i| {
            let g = rng.uniform(LIGHT_GAIN_RANGE[0], LIGHT_GAIN_RANGE[1]);
            let tint = [
                rng.uniform(-LIGHT_TINT, LIGHT_TINT),
                rng.uniform(-LIGHT_TINT, LIGHT_TINT),
                rng.uniform(-LIGHT_TINT, LIGHT_TINT),
            ];
            if i == 0 {
                [1.0; 3]
            } else {
                [
                    (g * (1.0 + tint[0])) as f32,
                    (g * (1.0 + tint[1])) as f32,
                    (g * (1.0 + tint[2])) as f32,
                ]
            }
        })
        .collect()
}
