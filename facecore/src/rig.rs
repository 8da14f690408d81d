//! A calibrated camera rig and its `rig.json` form (OpenCV convention).
//!
//! ```json
//! {"cameras": [{"name": "cam0", "width": 1280, "height": 720,
//!               "K": [[f, 0, cx], [0, f, cy], [0, 0, 1]],
//!               "R": [[...], [...], [...]], "t": [x, y, z],
//!               "distortion": [0, 0, 0, 0, 0]}],
//!  "fps": 30}
//! ```
//! `x_cam = R·X + t`, `pixel = K·x_cam / z`, pixel centres at integer coordinates, world units
//! those of `mesh.obj`. `distortion` is optional: OpenCV's `[k1, k2, p1, p2]` or
//! `[k1, k2, p1, p2, k3]` exactly as `cv2.calibrateCamera` returns them (see
//! [`crate::camera::Distortion`]); the frames are used as captured, never undistorted. It is
//! written only for cameras with a lens model. `fps`, the capture's frame rate (frames per
//! second, shared by all cameras), is optional ([`Rig::load_with_fps`]; the rig itself does not
//! keep it). Internally every camera is converted to the
//! paper's form (eq. 1–2, see [`crate::camera`]).

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, CameraId, Distortion};
use crate::error::{CoreError, Result};
use crate::image::write_atomic;

/// The calibrated cameras of a capture.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// The cameras, in file order ([`CameraId`] indexes them).
    pub cameras: Vec<Camera>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CameraJson {
    name: String,
    width: usize,
    height: usize,
    #[serde(rename = "K")]
    k: [[f64; 3]; 3],
    #[serde(rename = "R")]
    r: [[f64; 3]; 3],
    t: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    distortion: Option<Vec<f64>>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct RigJson {
    cameras: Vec<CameraJson>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fps: Option<f64>,
}

fn mat(m: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

impl Rig {
    /// A rig of validated cameras with distinct names.
    ///
    /// # Errors
    /// [`CoreError::InvalidCamera`] for an empty rig, duplicate names or an invalid camera.
    pub fn new(cameras: Vec<Camera>) -> Result<Self> {
        if cameras.is_empty() {
            return Err(CoreError::InvalidCamera {
                camera: String::new(),
                message: "the rig has no cameras".into(),
            });
        }
        for (i, c) in cameras.iter().enumerate() {
            c.validate()?;
            if cameras[..i].iter().any(|o| o.name == c.name) {
                return Err(CoreError::InvalidCamera {
                    camera: c.name.clone(),
                    message: "two cameras share this name; names must be unique (they name frame folders)".into(),
                });
            }
            if c.name.is_empty() || c.name.contains(['/', '\\']) {
                return Err(CoreError::InvalidCamera {
                    camera: c.name.clone(),
                    message: "a camera name must be non-empty and free of path separators".into(),
                });
            }
        }
        Ok(Rig { cameras })
    }

    /// The same rig with lens `distortion` on every camera.
    ///
    /// # Errors
    /// As [`Camera::with_distortion`] (the first camera the model does not fit).
    pub fn with_distortion(self, distortion: Distortion) -> Result<Self> {
        let cameras = self
            .cameras
            .into_iter()
            .map(|c| c.with_distortion(distortion))
            .collect::<Result<Vec<_>>>()?;
        Ok(Rig { cameras })
    }

    /// Number of cameras.
    #[must_use]
    pub fn len(&self) -> usize {
        self.cameras.len()
    }

    /// Whether the rig has no cameras (never true for a validated rig).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.cameras.is_empty()
    }

    /// The camera with id `id`.
    #[must_use]
    pub fn camera(&self, id: CameraId) -> Option<&Camera> {
        self.cameras.get(id.0)
    }

    /// The id of the camera named `name`.
    #[must_use]
    pub fn find(&self, name: &str) -> Option<CameraId> {
        self.cameras
            .iter()
            .position(|c| c.name == name)
            .map(CameraId)
    }

    /// Parses `rig.json` text (`path` only names the source in errors).
    ///
    /// # Errors
    /// [`CoreError::Json`] for malformed JSON or missing fields; [`CoreError::InvalidCamera`]
    /// naming the camera for non-finite values, non-positive focal lengths, a non-rotation `R`,
    /// or a `distortion` of another length than 4 or 5, with a non-finite value or folding the
    /// image over ([`Camera::validate`]).
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self> {
        Rig::from_json_str_with_fps(text, path).map(|(rig, _)| rig)
    }

    /// Parses `rig.json` text with its optional frame rate `fps` (`path` only names the source
    /// in errors).
    ///
    /// # Errors
    /// As [`Rig::from_json_str`]; [`CoreError::Dataset`] for an `fps` that is not a positive,
    /// finite number.
    pub fn from_json_str_with_fps(text: &str, path: &Path) -> Result<(Self, Option<f64>)> {
        let doc: RigJson =
            serde_json::from_str(crate::clip::strip_bom(text)).map_err(|source| {
                CoreError::Json {
                    path: path.to_path_buf(),
                    source,
                }
            })?;
        let mut cams = Vec::with_capacity(doc.cameras.len());
        for c in &doc.cameras {
            let distortion = match &c.distortion {
                None => Distortion::NONE,
                Some(d) => Distortion::from_opencv(d).ok_or_else(|| CoreError::InvalidCamera {
                    camera: c.name.clone(),
                    message: format!(
                        "\"distortion\" holds {} values; give OpenCV's [k1, k2, p1, p2] or \
                         [k1, k2, p1, p2, k3] (lengths {:?}; the rational and thin-prism models \
                         are not supported), or leave it out for a pinhole",
                        d.len(),
                        Distortion::ACCEPTED_LENGTHS
                    ),
                })?,
            };
            let vals =
                c.k.iter()
                    .flatten()
                    .chain(c.r.iter().flatten())
                    .chain(c.t.iter());
            if vals.clone().any(|v| !v.is_finite()) {
                return Err(CoreError::InvalidCamera {
                    camera: c.name.clone(),
                    message: "K, R or t holds a non-finite number".into(),
                });
            }
            cams.push(
                Camera::from_opencv(
                    c.name.clone(),
                    c.width,
                    c.height,
                    &mat(&c.k),
                    &mat(&c.r),
                    &Vector3::new(c.t[0], c.t[1], c.t[2]),
                )?
                .with_distortion(distortion)?,
            );
        }
        if let Some(fps) = doc.fps
            && !(fps.is_finite() && fps > 0.0)
        {
            return Err(CoreError::Dataset {
                path: path.to_path_buf(),
                message: format!(
                    "\"fps\": {fps} is not a frame rate: give frames per second (> 0) or leave it out"
                ),
            });
        }
        Ok((Rig::new(cams)?, doc.fps))
    }

    /// Reads `rig.json` with its optional frame rate (see [`Rig::from_json_str_with_fps`]).
    ///
    /// # Errors
    /// [`CoreError::Io`], and as [`Rig::from_json_str_with_fps`].
    pub fn load_with_fps(path: impl AsRef<Path>) -> Result<(Self, Option<f64>)> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| CoreError::io(path, e))?;
        Rig::from_json_str_with_fps(&text, path)
    }

    /// Reads `rig.json`.
    ///
    /// # Errors
    /// [`CoreError::Io`], and as [`Rig::from_json_str`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| CoreError::io(path, e))?;
        Rig::from_json_str(&text, path)
    }

    /// The `rig.json` text of this rig.
    #[must_use]
    pub fn to_json_string(&self) -> String {
        self.to_json_string_with_fps(None)
    }

    /// The `rig.json` text of this rig with the capture's frame rate (left out when `None`).
    #[must_use]
    pub fn to_json_string_with_fps(&self, fps: Option<f64>) -> String {
        let doc = RigJson {
            fps,
            cameras: self
                .cameras
                .iter()
                .map(|c| {
                    let (k, r, t) = c.to_opencv();
                    CameraJson {
                        name: c.name.clone(),
                        width: c.width,
                        height: c.height,
                        k: rows(&k),
                        r: rows(&r),
                        t: [t.x, t.y, t.z],
                        distortion: (!c.distortion.is_zero())
                            .then(|| c.distortion.to_opencv().to_vec()),
                    }
                })
                .collect(),
        };
        serde_json::to_string_pretty(&doc).unwrap_or_default()
    }

    /// Writes `rig.json`, atomically.
    ///
    /// # Errors
    /// [`CoreError::Io`] when the file cannot be written.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        self.save_with_fps(path, None)
    }

    /// Writes `rig.json` with the capture's frame rate (left out when `None`), atomically.
    ///
    /// # Errors
    /// [`CoreError::Io`] when the file cannot be written.
    pub fn save_with_fps(&self, path: impl AsRef<Path>, fps: Option<f64>) -> Result<()> {
        write_atomic(path, self.to_json_string_with_fps(fps).as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use approx::assert_relative_eq;
    use nalgebra::Point3;

    fn rig() -> Rig {
        let cam = Camera::look_at(
            "cam0",
            64,
            48,
            Point3::new(0.0, 0.0, 1.0),
            Point3::origin(),
            Vector3::y(),
            0.8,
        )
        .expect("camera");
        Rig::new(vec![cam]).expect("rig")
    }

    /// A rig with lens distortion writes it and reads it back exactly; a pinhole camera leaves
    /// the field out.
    #[test]
    fn distortion_round_trips() {
        let p = Path::new("rig.json");
        let mut r = rig();
        let pin = r.cameras[0].clone();
        let lens = Distortion {
            k1: -0.12,
            k2: 0.03,
            p1: 0.001,
            p2: -0.002,
            k3: 0.004,
        };
        r.cameras[0] = pin.clone().with_distortion(lens).expect("lens");
        let mut other = pin.clone();
        other.name = "cam1".into();
        r.cameras.push(other);
        let text = r.to_json_string();
        assert_eq!(text.matches("distortion").count(), 1, "{text}");
        let back = Rig::from_json_str(&text, p).expect("read");
        assert_eq!(back.cameras[0].distortion, lens);
        assert_eq!(back.cameras[1].distortion, Distortion::NONE);
        let x = Point3::new(0.05, 0.03, 0.0);
        assert_relative_eq!(
            back.cameras[0].project(&x).expect("front"),
            r.cameras[0].project(&x).expect("front"),
            epsilon = 1e-9
        );
        // Four coefficients (OpenCV without k3) are accepted.
        let four = text.replace("0.004\n", "").replace("-0.002,", "-0.002");
        let back = Rig::from_json_str(&four, p).expect("four coefficients");
        assert_relative_eq!(back.cameras[0].distortion.k3, 0.0);
        assert_relative_eq!(back.cameras[0].distortion.p2, -0.002);
    }

    /// A distortion of the wrong length, with a non-finite value or folding the image over is
    /// refused with the camera's name and the field.
    #[test]
    fn bad_distortion_is_a_typed_error_naming_camera_and_field() {
        let p = Path::new("rig.json");
        let base = rig().to_json_string();
        for (bad, needle) in [
            ("[0.1, 0.0, 0.0]", "3 values"),
            ("[0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "8 values"),
            ("[]", "0 values"),
            ("[-3.0, 0.0, 0.0, 0.0, 0.0]", "folds"),
        ] {
            let text = base.replace(
                "\"t\": [",
                &format!("\"distortion\": {bad},\n      \"t\": ["),
            );
            assert!(text.contains("distortion"), "{text}");
            match Rig::from_json_str(&text, p) {
                Err(CoreError::InvalidCamera { camera, message }) => {
                    assert_eq!(camera, "cam0");
                    assert!(message.contains("distortion"), "{message}");
                    assert!(message.contains(needle), "{bad}: {message}");
                }
                other => panic!("{bad} accepted: {other:?}"),
            }
        }
        // JSON has no NaN or infinity: such a value is malformed JSON, reported as such (the
        // camera-level check covers non-finite coefficients given through the API).
        for bad in ["[NaN, 0, 0, 0]", "[0.1, 1e999, 0, 0]"] {
            let text = base.replace("\"t\": [", &format!("\"distortion\": {bad},\n \"t\": ["));
            assert!(
                matches!(Rig::from_json_str(&text, p), Err(CoreError::Json { .. })),
                "{bad}"
            );
        }
    }

    /// `fps` is written when given, read back exactly, absent when not given, and refused when it
    /// is not a frame rate.
    #[test]
    fn the_frame_rate_round_trips_and_is_validated() {
        let p = Path::new("rig.json");
        let r = rig();
        let (back, fps) =
            Rig::from_json_str_with_fps(&r.to_json_string_with_fps(Some(59.94)), p).expect("read");
        assert_eq!(back.len(), 1);
        assert_eq!(fps, Some(59.94));
        let (_, none) = Rig::from_json_str_with_fps(&r.to_json_string(), p).expect("read");
        assert_eq!(none, None);
        for bad in ["0", "-30", "1e999"] {
            let text = r
                .to_json_string_with_fps(Some(1.0))
                .replace("\"fps\": 1.0", &format!("\"fps\": {bad}"));
            assert!(text.contains(bad), "{text}");
            assert!(
                matches!(
                    Rig::from_json_str_with_fps(&text, p),
                    Err(CoreError::Dataset { .. } | CoreError::Json { .. })
                ),
                "fps {bad} accepted"
            );
        }
    }
}
