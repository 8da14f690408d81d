//! The procedural head: shape, UV atlas, jaw and brow blendshapes and landmark vertices.
//!
//! The surface is a deformed sphere: every unit direction `d` (polar angle `θ` from `+Y`,
//! azimuth `φ` about `Y` with `φ = 0` at the face, `+Z`) maps to a point of an egg-shaped
//! ellipsoid with a tapered jaw ([`base_point`]), pushed forward by a facial relief (brow ridge,
//! eye sockets, nose, cheekbones, lips, chin; [`surface_point`]). The mesh is a latitude–longitude
//! grid of directions, open at the neck.
//!
//! **UV atlas, two charts** (UV origin bottom-left):
//! - the *face chart*, every grid cell within [`FACE_CHART_ANGLE`] of `+Z`, by an azimuthal
//!   equidistant projection about `+Z` onto the ellipse centred at `(0.32, 0.5)` with radii
//!   `(0.30, 0.48)` for 76°: the texture looks like a frontal photograph (model `+X` to the right,
//!   `+Y` up);
//! - the *back chart*, every other cell, by its grid angles: `u ∈ [0.66, 0.99]` along `θ`,
//!   `v ∈ [0.01, 0.99]` along `φ` (cut at the back of the head, `φ = ±π`).
//!
//! The charts do not overlap and are separated by a gutter (`0.60 < u < 0.66`), and every UV
//! maps back to a direction ([`uv_to_direction`]), so the texture is a function of the surface
//! point and continuous across the seams.

use nalgebra::{Point2, Point3, Rotation3, Vector3};

use super::noise::smoothstep;
use crate::error::{CoreError, Result};
use crate::mesh::{Blendshape, TriMesh};

/// Half width of the skull (model `x`, metres).
pub const HEAD_HALF_WIDTH: f64 = 0.088;
/// Height of the skull above the centre (metres).
pub const HEAD_HALF_HEIGHT_UP: f64 = 0.115;
/// Depth of the skull below the centre, to the jaw (metres).
pub const HEAD_HALF_HEIGHT_DOWN: f64 = 0.125;
/// Half depth towards the face (`+Z`, metres).
pub const HEAD_HALF_DEPTH_FRONT: f64 = 0.100;
/// Half depth towards the back of the head (metres).
pub const HEAD_HALF_DEPTH_BACK: f64 = 0.108;
/// Polar angle of the neck opening (radians from `+Y`).
pub const NECK_ANGLE: f64 = 160.0 * std::f64::consts::PI / 180.0;
/// Grid cells whose centre lies within this angle of `+Z` form the face chart (radians).
pub const FACE_CHART_ANGLE: f64 = 72.0 * std::f64::consts::PI / 180.0;

/// Face-chart projection: UV centre.
pub const FACE_UV_CENTRE: [f64; 2] = [0.32, 0.5];
/// Face-chart projection: UV radii at [`FACE_UV_ANGLE`].
pub const FACE_UV_RADII: [f64; 2] = [0.30, 0.48];
/// Face-chart projection: the angle from `+Z` mapped to the ellipse of [`FACE_UV_RADII`].
pub const FACE_UV_ANGLE: f64 = 76.0 * std::f64::consts::PI / 180.0;
/// Texels with `u` below this use the face chart's mapping, the others the back chart's.
pub const CHART_SPLIT_U: f64 = 0.63;
/// Back chart: `u` range along `θ`.
pub const BACK_U: [f64; 2] = [0.66, 0.99];
/// Back chart: `v` range along `φ`.
pub const BACK_V: [f64; 2] = [0.01, 0.99];

// Facial layout in base-shape coordinates (metres; x to the subject's left, y up).
/// Eye centres at `(±EYE_X, EYE_Y)`.
pub const EYE_X: f64 = 0.032;
/// Height of the eye centres.
pub const EYE_Y: f64 = 0.020;
/// Half width of an eye opening.
pub const EYE_HALF_WIDTH: f64 = 0.0135;
/// Brow centres at `(±BROW_X, BROW_Y)`.
pub const BROW_X: f64 = 0.035;
/// Height of the brows.
pub const BROW_Y: f64 = 0.043;
/// Height of the nose tip.
pub const NOSE_TIP_Y: f64 = -0.016;
/// Height of the mouth line (where the lips meet).
pub const MOUTH_Y: f64 = -0.045;
/// Half width of the mouth.
pub const MOUTH_HALF_WIDTH: f64 = 0.024;
/// Height of the chin.
pub const CHIN_Y: f64 = -0.082;
/// Hairline height on the forehead.
pub const HAIRLINE_Y: f64 = 0.078;
/// Chin displacement of the jaw blendshape at weight 1 (metres).
pub const JAW_CHIN_TRAVEL: f64 = 0.015;
/// The jaw's hinge axis (parallel to `x`) passes through this model point.
pub const JAW_PIVOT: [f64; 3] = [0.0, -0.010, -0.005];
/// How far the brows travel up in a full brow raise (metres): the lift of the `brow`
/// blendshape at the brow centres at weight 1, and the shift of the painted brows in the
/// texture of an actor without that blendshape.
pub const BROW_RAISE_TRAVEL: f64 = 0.007;
/// Name of the brow-raise blendshape.
pub const BROW_BLENDSHAPE: &str = "brow";

/// Unit direction of grid angles `θ` (from `+Y`) and `φ` (about `Y`, 0 at `+Z`, `+π/2` at `+X`).
#[inline]
#[must_use]
pub fn direction(theta: f64, phi: f64) -> Vector3<f64> {
    let s = theta.sin();
    Vector3::new(s * phi.sin(), theta.cos(), s * phi.cos())
}

/// The base shape (egg-shaped ellipsoid with a tapered jaw) in direction `d` (any length).
/// Its `x, y` are the coordinates in which the facial features are laid out.
#[must_use]
pub fn base_point(d: &Vector3<f64>) -> Vector3<f64> {
    let d = d.normalize();
    let b = if d.y >= 0.0 {
        HEAD_HALF_HEIGHT_UP
    } else {
        HEAD_HALF_HEIGHT_DOWN
    };
    let c = if d.z >= 0.0 {
        HEAD_HALF_DEPTH_FRONT
    } else {
        HEAD_HALF_DEPTH_BACK
    };
    let r = 1.0 / ((d.x / HEAD_HALF_WIDTH).powi(2) + (d.y / b).powi(2) + (d.z / c).powi(2)).sqrt();
    let mut p = d * r;
    // Jaw and neck narrower than the cranium.
    p.x *= 1.0 - 0.26 * smoothstep(-0.01, -0.115, p.y);
    p
}

/// Weight of the facial relief in direction `d`: 1 on the face, 0 at the sides and back.
#[inline]
#[must_use]
pub fn front_weight(d: &Vector3<f64>) -> f64 {
    smoothstep(0.15, 0.55, d.z / d.norm())
}

#[inline]
fn gauss2(dx: f64, dy: f64, sx: f64, sy: f64) -> f64 {
    (-0.5 * ((dx / sx).powi(2) + (dy / sy).powi(2))).exp()
}

/// Forward (`+Z`) displacement of the face at base coordinates `(x, y)`, metres.
#[must_use]
pub fn relief(x: f64, y: f64) -> f64 {
    let ax = x.abs();
    // Muzzle: the mouth region stands forward of the ellipsoid.
    let muzzle = 0.010 * gauss2(x, y - MOUTH_Y, 0.032, 0.028);
    // Nose: a ridge from the bridge to the tip, widening towards the nostrils.
    let rise = smoothstep(0.025, NOSE_TIP_Y + 0.002, y);
    let below = if y < NOSE_TIP_Y {
        (-((y - NOSE_TIP_Y) / 0.0055).powi(2)).exp()
    } else {
        1.0
    };
    let top = smoothstep(0.038, 0.022, y);
    let height = (0.003 + 0.019 * rise) * below * top;
    let width = 0.0055 + 0.0055 * smoothstep(0.01, NOSE_TIP_Y, y);
    let nose = height * (-0.5 * (x / width).powi(2)).exp();
    let wings = 0.005 * gauss2(ax - 0.0125, y - NOSE_TIP_Y + 0.002, 0.0045, 0.0045);
    let brow = 0.006 * gauss2(x, y - BROW_Y + 0.001, 0.05, 0.009);
    let socket = -0.008 * gauss2(ax - EYE_X, y - EYE_Y - 0.001, 0.014, 0.011);
    let eyeball = 0.005 * gauss2(ax - EYE_X, y - EYE_Y, 0.008, 0.006);
    let cheek = 0.006 * gauss2(ax - 0.047, y, 0.016, 0.014);
    let upper_lip = 0.0035 * gauss2(x, y - MOUTH_Y - 0.005, 0.018, 0.005);
    let lower_lip = 0.0040 * gauss2(x, y - MOUTH_Y + 0.007, 0.017, 0.005);
    let sulcus = -0.002 * gauss2(x, y - MOUTH_Y + 0.017, 0.02, 0.004);
    let chin = 0.010 * gauss2(x, y - CHIN_Y + 0.002, 0.020, 0.012);
    muzzle + nose + wings + brow + socket + eyeball + cheek + upper_lip + lower_lip + sulcus + chin
}

/// Height of the ear centres (base coordinates, metres).
pub const EAR_Y: f64 = -0.004;
/// Depth of the ear centres.
pub const EAR_Z: f64 = -0.006;

/// How much of direction `d` belongs to an ear, in `[0, 1]` (a soft oval on each side).
#[must_use]
pub fn ear_weight(d: &Vector3<f64>, p: &Vector3<f64>) -> f64 {
    smoothstep(0.6, 0.85, (d.x / d.norm()).abs()) * gauss2(p.y - EAR_Y, p.z - EAR_Z, 0.017, 0.010)
}

/// The head's surface point in direction `d` (any length): base shape plus facial relief and
/// ears.
#[must_use]
pub fn surface_point(d: &Vector3<f64>) -> Vector3<f64> {
    let mut p = base_point(d);
    p.z += front_weight(d) * relief(p.x, p.y);
    p.x += p.x.signum() * 0.012 * ear_weight(d, &p);
    p
}

/// Outward unit normal of the surface in direction `d` (central differences).
#[must_use]
pub fn surface_normal(d: &Vector3<f64>) -> Vector3<f64> {
    const EPS: f64 = 2e-4;
    let d = d.normalize();
    let helper = if d.y.abs() < 0.9 {
        Vector3::y()
    } else {
        Vector3::x()
    };
    let t1 = helper.cross(&d).normalize();
    let t2 = d.cross(&t1);
    let a = surface_point(&(d + t1 * EPS)) - surface_point(&(d - t1 * EPS));
    let b = surface_point(&(d + t2 * EPS)) - surface_point(&(d - t2 * EPS));
    let n = a.cross(&b);
    let n = n.try_normalize(1e-18).unwrap_or(d);
    if n.dot(&d) < 0.0 { -n } else { n }
}

/// The two charts of the UV atlas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chart {
    /// The face, by an azimuthal projection about `+Z`.
    Face,
    /// The back and sides of the head, by the grid angles.
    Back,
}

/// UV of direction `d` in the face chart.
#[must_use]
pub fn face_uv(d: &Vector3<f64>) -> Point2<f64> {
    let d = d.normalize();
    let alpha = d.z.clamp(-1.0, 1.0).acos();
    let s = (d.x * d.x + d.y * d.y).sqrt();
    let rho = alpha / FACE_UV_ANGLE;
    if s < 1e-12 {
        return Point2::new(FACE_UV_CENTRE[0], FACE_UV_CENTRE[1]);
    }
    Point2::new(
        FACE_UV_CENTRE[0] + FACE_UV_RADII[0] * rho * d.x / s,
        FACE_UV_CENTRE[1] + FACE_UV_RADII[1] * rho * d.y / s,
    )
}

/// UV of grid angles `(θ, φ)` in the back chart (`φ ∈ [−π, π]`).
#[must_use]
pub fn back_uv(theta: f64, phi: f64) -> Point2<f64> {
    let tu = theta / NECK_ANGLE;
    let tv = (phi + std::f64::consts::PI) / std::f64::consts::TAU;
    Point2::new(
        BACK_U[0] + (BACK_U[1] - BACK_U[0]) * tu,
        BACK_V[0] + (BACK_V[1] - BACK_V[0]) * tv,
    )
}

/// The surface direction a UV point shows, and its chart. Every UV maps somewhere (gutters
/// extend their chart), so textures have no holes.
#[must_use]
pub fn uv_to_direction(u: f64, v: f64) -> (Vector3<f64>, Chart) {
    if u < CHART_SPLIT_U {
        let du = (u - FACE_UV_CENTRE[0]) / FACE_UV_RADII[0];
        let dv = (v - FACE_UV_CENTRE[1]) / FACE_UV_RADII[1];
        let rho = (du * du + dv * dv).sqrt();
        if rho < 1e-12 {
            return (Vector3::z(), Chart::Face);
        }
        let alpha = (rho * FACE_UV_ANGLE).min(std::f64::consts::PI);
        let s = alpha.sin();
        (
            Vector3::new(s * du / rho, s * dv / rho, alpha.cos()),
            Chart::Face,
        )
    } else {
        let tu = ((u - BACK_U[0]) / (BACK_U[1] - BACK_U[0])).clamp(0.0, 1.0);
        let tv = ((v - BACK_V[0]) / (BACK_V[1] - BACK_V[0])).clamp(0.0, 1.0);
        let theta = tu * NECK_ANGLE;
        let phi = tv * std::f64::consts::TAU - std::f64::consts::PI;
        (direction(theta, phi), Chart::Back)
    }
}

/// Approximate size of one texel on the surface, metres, in a `size × size` texture.
#[must_use]
pub fn texel_metres(chart: Chart, size: usize) -> f64 {
    // Face chart: 160° of a ~0.09 m radius over 0.6·size texels; back chart: 160° over
    // 0.33·size texels (the larger of its two directions).
    let n = size.max(1) as f64;
    match chart {
        Chart::Face => 0.42e-3 * 1024.0 / n,
        Chart::Back => 0.95e-3 * 1024.0 / n,
    }
}

/// A named landmark vertex (for fiducials).
#[derive(Debug, Clone, PartialEq)]
pub struct Landmark {
    /// Name, e.g. `nose_tip` (`left` is the subject's left, model `+X`).
    pub name: &'static str,
    /// Index of the mesh vertex.
    pub vertex: usize,
}

/// Landmarks as `(name, x, y)` in base-shape coordinates.
const LANDMARKS: [(&str, f64, f64); 15] = [
    ("left_eye_outer", EYE_X + EYE_HALF_WIDTH, EYE_Y + 0.001),
    ("left_eye_inner", EYE_X - EYE_HALF_WIDTH, EYE_Y - 0.001),
    ("right_eye_inner", -(EYE_X - EYE_HALF_WIDTH), EYE_Y - 0.001),
    ("right_eye_outer", -(EYE_X + EYE_HALF_WIDTH), EYE_Y + 0.001),
    ("left_brow", BROW_X, BROW_Y + 0.003),
    ("right_brow", -BROW_X, BROW_Y + 0.003),
    ("nose_bridge", 0.0, EYE_Y),
    ("nose_tip", 0.0, NOSE_TIP_Y),
    ("left_mouth_corner", MOUTH_HALF_WIDTH, MOUTH_Y),
    ("right_mouth_corner", -MOUTH_HALF_WIDTH, MOUTH_Y),
    ("upper_lip", 0.0, MOUTH_Y + 0.006),
    ("lower_lip", 0.0, MOUTH_Y - 0.009),
    ("chin", 0.0, CHIN_Y),
    ("left_cheek", 0.052, -0.012),
    ("right_cheek", -0.052, -0.012),
];

/// The generated head: mesh (with the `jaw` blendshape) and per-vertex data.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadGeometry {
    /// The mesh, blendshape 0 is `jaw`.
    pub mesh: TriMesh,
    /// Base-shape point of every vertex (feature coordinates).
    pub base: Vec<Vector3<f64>>,
    /// Unit direction of every vertex.
    pub directions: Vec<Vector3<f64>>,
    /// Landmark vertices.
    pub landmarks: Vec<Landmark>,
    /// Grid size `(rings, columns)`.
    pub grid: (usize, usize),
}

/// Jaw-opening mask of a vertex with base point `p` and surface point `s`: 1 on the chin,
/// 0 above the mouth line and at the back of the head.
#[must_use]
pub fn jaw_mask(p: &Vector3<f64>, s: &Vector3<f64>) -> f64 {
    smoothstep(MOUTH_Y + 0.002, MOUTH_Y - 0.008, p.y)
        * smoothstep(0.0, 0.035, s.z)
        * smoothstep(0.075, 0.055, p.x.abs())
}

/// Builds the head with about `target_triangles` triangles (`n_lon (2 n_lat − 1)` with
/// `n_lon = 2 n_lat`).
///
/// # Errors
/// [`CoreError::InvalidParameter`] when fewer than 200 triangles are asked for.
pub fn build_head(target_triangles: usize) -> Result<HeadGeometry> {
    if target_triangles < 200 {
        return Err(CoreError::InvalidParameter {
            name: "triangles",
            message: format!("{target_triangles} is too few for a head; ask for at least 200"),
        });
    }
    let n_lat = ((target_triangles as f64 / 4.0).sqrt().ceil() as usize).max(8);
    let n_lon = 2 * n_lat;
    let pi = std::f64::consts::PI;
    let theta = |i: usize| NECK_ANGLE * i as f64 / n_lat as f64;
    let phi = |j: usize| -pi + std::f64::consts::TAU * j as f64 / n_lon as f64;

    // Vertices: the pole, then rings 1..=n_lat of n_lon columns.
    let mut directions = vec![Vector3::y()];
    for i in 1..=n_lat {
        for j in 0..n_lon {
            directions.push(direction(theta(i), phi(j)));
        }
    }
    let vid = |i: usize, j: usize| -> u32 {
        if i == 0 {
            0
        } else {
            (1 + (i - 1) * n_lon + (j % n_lon)) as u32
        }
    };
    let positions: Vec<Point3<f64>> = directions
        .iter()
        .map(|d| Point3::from(surface_point(d)))
        .collect();
    let base: Vec<Vector3<f64>> = directions.iter().map(base_point).collect();

    let mut uvs: Vec<Point2<f64>> = Vec::new();
    // Face-chart UV per vertex (lazy) and back-chart UV per (ring, column 0..=n_lon) (lazy).
    let mut face_uv_of: Vec<Option<u32>> = vec![None; directions.len()];
    let mut back_uv_of: Vec<Option<u32>> = vec![None; (n_lat + 1) * (n_lon + 1)];
    let mut face_uv_index = |v: u32, uvs: &mut Vec<Point2<f64>>| -> u32 {
        *face_uv_of[v as usize].get_or_insert_with(|| {
            uvs.push(face_uv(&directions[v as usize]));
            (uvs.len() - 1) as u32
        })
    };
    let mut back_uv_index = |i: usize, j: usize, uvs: &mut Vec<Point2<f64>>| -> u32 {
        // At the pole, one UV per cell (column j stands for the cell's middle).
        *back_uv_of[i * (n_lon + 1) + j].get_or_insert_with(|| {
            let p = if i == 0 {
                phi(j) + pi / n_lon as f64
            } else {
                phi(j)
            };
            uvs.push(back_uv(theta(i), p));
            (uvs.len() - 1) as u32
        })
    };

    let mut triangles = Vec::with_capacity(n_lon * (2 * n_lat - 1));
    let mut uv_triangles = Vec::with_capacity(triangles.capacity());
    // Pole fan (back chart).
    for j in 0..n_lon {
        triangles.push([vid(0, 0), vid(1, j), vid(1, j + 1)]);
        uv_triangles.push([
            back_uv_index(0, j, &mut uvs),
            back_uv_index(1, j, &mut uvs),
            back_uv_index(1, j + 1, &mut uvs),
        ]);
    }
    for i in 1..n_lat {
        for j in 0..n_lon {
            let centre = direction(
                NECK_ANGLE * (i as f64 + 0.5) / n_lat as f64,
                -pi + std::f64::consts::TAU * (j as f64 + 0.5) / n_lon as f64,
            );
            let (a, b, c, d) = (vid(i, j), vid(i, j + 1), vid(i + 1, j), vid(i + 1, j + 1));
            // Counter-clockwise seen from outside: ring i+1 lies below ring i, column j+1
            // towards +φ.
            triangles.push([a, c, b]);
            triangles.push([b, c, d]);
            if centre.z.clamp(-1.0, 1.0).acos() < FACE_CHART_ANGLE {
                let (ua, ub, uc, ud) = (
                    face_uv_index(a, &mut uvs),
                    face_uv_index(b, &mut uvs),
                    face_uv_index(c, &mut uvs),
                    face_uv_index(d, &mut uvs),
                );
                uv_triangles.push([ua, uc, ub]);
                uv_triangles.push([ub, uc, ud]);
            } else {
                let (ua, ub, uc, ud) = (
                    back_uv_index(i, j, &mut uvs),
                    back_uv_index(i, j + 1, &mut uvs),
                    back_uv_index(i + 1, j, &mut uvs),
                    back_uv_index(i + 1, j + 1, &mut uvs),
                );
                uv_triangles.push([ua, uc, ub]);
                uv_triangles.push([ub, uc, ud]);
            }
        }
    }
    let mut mesh = TriMesh::new(positions, uvs, triangles, uv_triangles)?;

    // Jaw blendshape: rotate the lower face about the hinge, scaled by the mask.
    let pivot = Vector3::from(JAW_PIVOT);
    let chin = surface_point(&base_chin_direction());
    let radius = ((chin.y - pivot.y).powi(2) + (chin.z - pivot.z).powi(2)).sqrt();
    let rot = Rotation3::from_axis_angle(&Vector3::x_axis(), JAW_CHIN_TRAVEL / radius);
    let offsets = mesh
        .positions
        .iter()
        .zip(&base)
        .map(|(p, b)| {
            let m = jaw_mask(b, &p.coords);
            if m == 0.0 {
                return Vector3::zeros();
            }
            let q = rot * (p.coords - pivot) + pivot;
            (q - p.coords) * m
        })
        .collect();
    mesh.add_blendshape(Blendshape {
        name: "jaw".into(),
        offsets,
    })?;

    let landmarks = LANDMARKS
        .iter()
        .map(|&(name, x, y)| {
            let vertex = base
                .iter()
                .zip(&directions)
                .enumerate()
                .filter(|(_, (_, d))| d.z > 0.3)
                .min_by(|(_, (a, _)), (_, (b, _))| {
                    let da = (a.x - x).powi(2) + (a.y - y).powi(2);
                    let db = (b.x - x).powi(2) + (b.y - y).powi(2);
                    da.total_cmp(&db)
                })
                .map_or(0, |(i, _)| i);
            Landmark { name, vertex }
        })
        .collect();
    Ok(HeadGeometry {
        mesh,
        base,
        directions,
        landmarks,
        grid: (n_lat, n_lon),
    })
}

/// Direction of the chin (front, at [`CHIN_Y`] on the base shape).
fn base_chin_direction() -> Vector3<f64> {
    // Solve the front base point's height for y = CHIN_Y by bisection on θ (φ = 0).
    let (mut lo, mut hi) = (std::f64::consts::FRAC_PI_2, NECK_ANGLE);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if base_point(&direction(mid, 0.0)).y > CHIN_Y {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    direction(0.5 * (lo + hi), 0.0)
}

/// The brow-raise blendshape `brow` of a head: at weight 1 the skin around each brow moves up by
/// [`BROW_RAISE_TRAVEL`] at the brow centre `(±BROW_X, BROW_Y)`, falling off as a Gaussian
/// (σ = 22 mm across, 14 mm up and down, so the forehead and the upper lids follow) and to
/// zero at the sides and back of the head. The brows painted in the texture then stay where
/// they are in UV: the geometry carries them, as on a real face.
#[must_use]
pub fn brow_blendshape(head: &HeadGeometry) -> Blendshape {
    Blendshape {
        name: BROW_BLENDSHAPE.into(),
        offsets: brow_lift(head, BROW_RAISE_TRAVEL, [0.022, 0.014]),
    }
}

/// Per vertex, an upward lift of `peak` at the brow centres falling off as a Gaussian of
/// standard deviations `sigma` (across, up and down), zero at the sides and back of the head.
fn brow_lift(head: &HeadGeometry, peak: f64, sigma: [f64; 2]) -> Vec<Vector3<f64>> {
    head.base
        .iter()
        .zip(&head.directions)
        .map(|(p, d)| {
            let g = gauss2(p.x.abs() - BROW_X, p.y - BROW_Y, sigma[0], sigma[1]) * front_weight(d);
            Vector3::new(0.0, peak * g, 0.0)
        })
        .collect()
}

/// Offsets of the deformations the proxy mesh cannot express (per unit of expression): cheeks
/// bulging up and out in a smile, brows lifting in surprise (unless the actor has the `brow`
/// blendshape, [`brow_blendshape`]: then the brows are part of the proxy).
#[derive(Debug, Clone, PartialEq)]
pub struct UnmodelledOffsets {
    /// Per vertex, per unit smile.
    pub cheeks: Vec<Vector3<f64>>,
    /// Per vertex, per unit brow raise.
    pub brows: Vec<Vector3<f64>>,
}

/// Peak cheek displacement of a full smile (metres).
pub const CHEEK_BULGE: f64 = 0.003;
/// Peak brow-skin displacement of a full brow raise (metres).
pub const BROW_LIFT: f64 = 0.0025;

impl UnmodelledOffsets {
    /// The offsets for a head.
    #[must_use]
    pub fn new(head: &HeadGeometry) -> Self {
        let cheeks = head
            .base
            .iter()
            .zip(&head.directions)
            .map(|(p, d)| {
                let g = gauss2(p.x.abs() - 0.045, p.y + 0.02, 0.016, 0.016) * front_weight(d);
                Vector3::new(p.x.signum() * 0.3, 0.7, 0.6).normalize() * (CHEEK_BULGE * g)
            })
            .collect();
        let brows = brow_lift(head, BROW_LIFT, [0.02, 0.01]);
        UnmodelledOffsets { cheeks, brows }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uv_round_trips_through_both_charts() {
        for &(t, p) in &[(1.5, 0.2), (1.2, -0.4), (1.7, 0.9)] {
            let d = direction(t, p);
            let uv = face_uv(&d);
            let (back, chart) = uv_to_direction(uv.x, uv.y);
            assert_eq!(chart, Chart::Face);
            assert!((back - d).norm() < 1e-9, "{back} vs {d}");
        }
        for &(t, p) in &[(0.3, 2.0), (2.0, -2.5), (1.5, 3.0)] {
            let uv = back_uv(t, p);
            let (back, chart) = uv_to_direction(uv.x, uv.y);
            assert_eq!(chart, Chart::Back);
            assert!((back - direction(t, p)).norm() < 1e-9);
        }
    }

    #[test]
    fn normals_point_outwards_and_face_forwards() {
        let n = surface_normal(&Vector3::new(0.0, 0.3, 1.0));
        assert!(n.z > 0.8, "{n}");
        let n = surface_normal(&Vector3::new(0.0, 0.0, -1.0));
        assert!(n.z < -0.8, "{n}");
    }

    #[test]
    fn nose_is_the_most_forward_point() {
        let head = build_head(6000).expect("head");
        let tip = head
            .landmarks
            .iter()
            .find(|l| l.name == "nose_tip")
            .expect("tip")
            .vertex;
        let zmax = head
            .mesh
            .positions
            .iter()
            .map(|p| p.z)
            .fold(f64::MIN, f64::max);
        assert!((head.mesh.positions[tip].z - zmax).abs() < 0.004);
    }
}
