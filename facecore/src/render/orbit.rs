//! The orbit camera a viewer drives (drag to turn, scroll to zoom, double-click to reset): yaw,
//! pitch and distance with their limits, turned into a [`View`] for the [`super::Renderer`].

use super::View;

/// Default distance of the camera from the head centre, in bounding radii (facecore's front
/// view).
pub const DEFAULT_DISTANCE_RADII: f64 = View::FRONT_DISTANCE;
/// Closest the camera may come, in bounding radii (outside the head).
pub const MIN_DISTANCE_RADII: f64 = 1.6;
/// Farthest the camera may go, in bounding radii.
pub const MAX_DISTANCE_RADII: f64 = 12.0;
/// Largest pitch, degrees (the orbit stops short of the poles, where yaw has no meaning).
pub const MAX_PITCH_DEG: f64 = 80.0;
/// Degrees of orbit per pixel of drag.
pub const DEG_PER_PIXEL: f64 = 0.4;

/// Yaw and pitch about the head centre and the distance in units of the mesh's bounding radius,
/// so the framing is the same in any world unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitView {
    /// Rotation about the head's vertical axis, degrees (0 = in front of the face).
    pub yaw_deg: f64,
    /// Elevation, degrees (positive = from above), within ±[`MAX_PITCH_DEG`].
    pub pitch_deg: f64,
    /// Distance from the head centre in bounding radii, within
    /// [[`MIN_DISTANCE_RADII`], [`MAX_DISTANCE_RADII`]].
    pub distance_radii: f64,
}

impl Default for OrbitView {
    fn default() -> Self {
        Self {
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            distance_radii: DEFAULT_DISTANCE_RADII,
        }
    }
}

impl OrbitView {
    /// Turns the view by `yaw_deg` and `pitch_deg`; yaw wraps to (−180°, 180°], pitch is
    /// clamped. Non-finite input is ignored.
    pub fn orbit(&mut self, yaw_deg: f64, pitch_deg: f64) {
        if yaw_deg.is_finite() {
            self.yaw_deg = wrap_deg(self.yaw_deg + yaw_deg);
        }
        if pitch_deg.is_finite() {
            self.pitch_deg = (self.pitch_deg + pitch_deg).clamp(-MAX_PITCH_DEG, MAX_PITCH_DEG);
        }
    }

    /// A drag of `(dx, dy)` pixels: right turns the head to show its left side, down looks from
    /// above.
    pub fn drag(&mut self, dx: f64, dy: f64) {
        self.orbit(-dx * DEG_PER_PIXEL, dy * DEG_PER_PIXEL);
    }

    /// Moves closer by `factor` (> 1 zooms in), clamped to the allowed distances. A
    /// non-positive or non-finite factor is ignored.
    pub fn zoom(&mut self, factor: f64) {
        if factor.is_finite() && factor > 0.0 {
            self.distance_radii =
                (self.distance_radii / factor).clamp(MIN_DISTANCE_RADII, MAX_DISTANCE_RADII);
        }
    }

    /// Back to the default view.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The renderer's view of this orbit.
    #[must_use]
    pub fn view(&self) -> View {
        View {
            yaw_deg: self.yaw_deg,
            pitch_deg: self.pitch_deg,
            distance: self.distance_radii,
        }
    }
}

fn wrap_deg(d: f64) -> f64 {
    let w = d.rem_euclid(360.0);
    if w > 180.0 { w - 360.0 } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn yaw_wraps_pitch_and_distance_clamp() {
        let mut v = OrbitView::default();
        v.orbit(170.0, 50.0);
        v.orbit(30.0, 50.0);
        assert_relative_eq!(v.yaw_deg, -160.0);
        assert_relative_eq!(v.pitch_deg, MAX_PITCH_DEG);
        v.zoom(100.0);
        assert_relative_eq!(v.distance_radii, MIN_DISTANCE_RADII);
        v.zoom(1e-3);
        assert_relative_eq!(v.distance_radii, MAX_DISTANCE_RADII);
        v.zoom(-1.0);
        v.orbit(f64::NAN, f64::INFINITY);
        assert_relative_eq!(v.distance_radii, MAX_DISTANCE_RADII);
        v.reset();
        assert_eq!(v, OrbitView::default());
    }

    #[test]
    fn a_drag_and_its_reverse_cancel() {
        let mut v = OrbitView::default();
        v.drag(40.0, -25.0);
        v.drag(-40.0, 25.0);
        assert_relative_eq!(v.yaw_deg, 0.0, epsilon = 1e-12);
        assert_relative_eq!(v.pitch_deg, 0.0, epsilon = 1e-12);
    }
}
