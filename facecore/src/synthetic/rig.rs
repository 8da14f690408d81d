//! The synthetic capture rig: four calibrated cameras spread over the front of the head.

use nalgebra::{Point3, Vector3};

use crate::camera::{Camera, Distortion};
use crate::error::Result;
use crate::rig::Rig;

/// Yaw and pitch (degrees) of the four cameras about the head: two upper cameras wide apart,
/// two lower ones closer to the front. Positive yaw is towards the subject's left (`+X`),
/// positive pitch from above.
pub const CAMERA_LAYOUT: [(f64, f64); 4] =
    [(-30.0, 8.0), (30.0, 8.0), (-14.0, -10.0), (14.0, -10.0)];

/// The field the cameras cover at the head, along the shorter image side (metres).
pub const FIELD_OF_VIEW_METRES: f64 = 0.34;

/// Colour gains of the cameras when [`super::SyntheticConfig::camera_gains`] is set: the
/// cameras disagree by up to 10% per channel, as uncalibrated colour does.
pub const CAMERA_GAINS: [[f32; 3]; 4] = [
    [1.0, 1.0, 1.0],
    [1.08, 1.0, 0.9],
    [0.9, 0.96, 1.06],
    [1.04, 1.08, 0.96],
];

/// A lens like a calibrated machine-vision lens of the rig's field of view: mild barrel
/// distortion (about 2 % at the image corners of a 16:9 view) and a little decentring. The
/// default of `synthetic_capture --distortion` without coefficients.
pub const TYPICAL_LENS: Distortion = Distortion {
    k1: -0.12,
    k2: 0.03,
    p1: 0.001,
    p2: 0.001,
    k3: 0.0,
};

/// A strong wide-angle lens (about 11 % at the corners of views from half a metre, where the
/// face moves by pixels): the lens tests use it with cameras close up so that ignoring the lens
/// would show.
pub const WIDE_LENS: Distortion = Distortion {
    k1: -0.25,
    k2: 0.05,
    p1: 0.002,
    p2: -0.002,
    k3: 0.0,
};

/// Four cameras `cam0`…`cam3` at `distance` metres from `target`, images `width × height`.
///
/// # Errors
/// [`crate::CoreError::InvalidCamera`] for a zero image size.
pub fn synthetic_rig(
    width: usize,
    height: usize,
    distance: f64,
    target: Point3<f64>,
) -> Result<Rig> {
    let short = width.min(height).max(1) as f64;
    // tan(fov_x / 2) = (W / short) · (field / 2) / distance.
    let half_tan = (width as f64 / short) * (FIELD_OF_VIEW_METRES / 2.0) / distance;
    let fov_x = 2.0 * half_tan.atan();
    let cameras = CAMERA_LAYOUT
        .iter()
        .enumerate()
        .map(|(i, &(yaw, pitch))| {
            let (yaw, pitch) = (yaw.to_radians(), pitch.to_radians());
            let dir = Vector3::new(
                yaw.sin() * pitch.cos(),
                pitch.sin(),
                yaw.cos() * pitch.cos(),
            );
            Camera::look_at(
                format!("cam{i}"),
                width,
                height,
                target + dir * distance,
                target,
                Vector3::y(),
                fov_x,
            )
        })
        .collect::<Result<Vec<_>>>()?;
    Rig::new(cameras)
}
