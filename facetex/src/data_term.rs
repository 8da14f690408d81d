//! The data term of the labelling energy, eq. (16)–(17): how well a camera sees a triangle.
//!
//! `D = 1 − W`, `W(f, c) = area(f, c) / Σ_c' area(f, c')` with the projected areas of [`crate::visibility`], the sum running over the cameras that see `f`.
//! A camera that does not see `f` is a **hard constraint**: the label is infeasible (the
//! optimiser never assigns it and no `∞` enters its arithmetic). A triangle that no camera
//! sees gets no variable and the label [`crate::mosaic::NO_LABEL`]; hole filling textures it.

use crate::visibility::Visibility;

/// Data term of eq. (16)–(17) from a frame's visibility into `out` (triangle-major).
pub fn data_costs_into(vis: &Visibility, out: &mut Vec<f32>) {
    let nc = vis.num_cameras;
    out.clear();
    out.resize(vis.num_triangles * nc, f32::INFINITY);
    for t in 0..vis.num_triangles {
        let row = t * nc..(t + 1) * nc;
        let total: f64 = vis.area[row.clone()].iter().sum();
        if total.is_nan() || total <= 0.0 {
            continue;
        }
        for c in 0..nc {
            if vis.visible[t * nc + c] {
                out[t * nc + c] = (1.0 - vis.area[t * nc + c] / total) as f32;
            }
        }
    }
}
