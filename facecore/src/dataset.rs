//! The on-disk capture dataset: how a user brings their own footage.
//!
//! ```text
//! DIR/mesh.obj                 proxy head mesh with UVs (vertex order = fiducial/blendshape order)
//! DIR/jaw.obj                  optional jaw blendshape target (same topology)
//! DIR/rig.json                 calibrated cameras, OpenCV convention, optional frame rate
//!                              (see [`crate::rig`])
//! DIR/clips.txt                `label first last` per line, frames inclusive, `#` comments
//! DIR/frames/<camera>/NNNNNN.png   8- or 16-bit PNG per camera and frame (6 digits)
//! DIR/fiducials.json           optional keyframe fiducials (see [`Keyframe`])
//! DIR/still_texture.png        optional still texture for hole filling
//! DIR/groundtruth.json         optional true poses (synthetic data), schema of poses.json
//! ```
//! The full description with examples is in `docs/dataset.md`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::clip::{ClipAnnotation, ClipSpan, format_clip_annotations, parse_clip_annotations};
use crate::error::{CoreError, Result};
use crate::image::{
    BitDepth, Image, check_size, load_image_sized, load_rgb, save_png, to_rgb, write_atomic,
};
use crate::mesh::TriMesh;
use crate::obj::{load_obj, save_blendshape_obj, save_obj};
use crate::pose::PoseFile;
use crate::rig::Rig;

/// One fiducial point: a pixel in one camera tied to a mesh vertex.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FiducialPoint {
    /// The camera's name in `rig.json`.
    pub camera: String,
    /// 0-based index into the `v` lines of `mesh.obj`.
    pub vertex: usize,
    /// Pixel position in the rig's convention (centres at integers).
    pub uv: [f64; 2],
}

/// The fiducial points of one keyframe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// Source frame index.
    pub frame: usize,
    /// The points.
    pub points: Vec<FiducialPoint>,
}

/// A capture dataset opened from a folder (see the module docs). Frames are read on demand.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The folder.
    pub root: PathBuf,
    /// The proxy mesh, with the `jaw` blendshape when `jaw.obj` exists.
    pub mesh: TriMesh,
    /// The cameras.
    pub rig: Rig,
    /// The clip annotations with their line numbers.
    pub clips: Vec<ClipAnnotation>,
    /// Keyframe fiducials, if `fiducials.json` exists.
    pub keyframes: Vec<Keyframe>,
    /// Number of frames present for every camera (`0..num_frames`).
    pub num_frames: usize,
    /// The capture's frame rate in frames per second, from `rig.json`'s `"fps"`; `None` when the
    /// file does not give it (a user of the footage must then assume one, and should say so).
    pub fps: Option<f64>,
}

/// Parses `fiducials.json` text (`path` only names the source in errors); a leading UTF-8
/// byte-order mark is skipped. Points are checked against the mesh and rig by [`Dataset::open`].
///
/// # Errors
/// [`CoreError::Json`] for malformed JSON or missing fields.
pub fn parse_fiducials(text: &str, path: &Path) -> Result<Vec<Keyframe>> {
    serde_json::from_str(crate::clip::strip_bom(text)).map_err(|source| CoreError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// File name of frame `f` in a camera folder.
#[must_use]
pub fn frame_name(f: usize) -> String {
    format!("{f:06}.png")
}

impl Dataset {
    /// Opens and validates a dataset folder.
    ///
    /// # Errors
    /// [`CoreError::Dataset`] naming a missing file, a camera folder with missing frames, a gap
    /// in the frame numbers, a fiducial naming an unknown camera or vertex, a clip outside
    /// the footage; [`CoreError::UnsafeName`] for a camera name that
    /// is not a safe folder name; [`CoreError::TooLarge`] for a camera image beyond
    /// [`crate::limits`]; [`CoreError::InvalidMesh`] for UVs that cover no texture area; errors
    /// of the mesh, rig and clip parsers.
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let ds_err = |message: String| CoreError::Dataset {
            path: root.clone(),
            message,
        };
        if !root.is_dir() {
            return Err(ds_err("not a folder".into()));
        }
        for f in ["mesh.obj", "rig.json", "clips.txt"] {
            if !root.join(f).is_file() {
                return Err(ds_err(format!("{f} is missing (see docs/dataset.md)")));
            }
        }
        let mut mesh = load_obj(root.join("mesh.obj"))?;
        let jaw = root.join("jaw.obj");
        if jaw.is_file() {
            let target = load_obj(&jaw)?;
            mesh.add_blendshape_from_target("jaw", &target)?;
        }
        crate::obj::check_uv_layout(&mesh)?;
        let (rig, fps) = Rig::load_with_fps(root.join("rig.json"))?;
        // Camera names become folder names (frames/<camera>/): a name such as `..` would read
        // frames from anywhere.
        for cam in &rig.cameras {
            crate::output::check_safe_name("camera name", &cam.name)?;
            crate::limits::check_image_size(
                &format!("camera '{}'", cam.name),
                cam.width,
                cam.height,
            )?;
        }
        let clips_path = root.join("clips.txt");
        let text =
            std::fs::read_to_string(&clips_path).map_err(|e| CoreError::io(&clips_path, e))?;
        let clips = parse_clip_annotations(&text)?;
        if clips.is_empty() {
            return Err(ds_err("clips.txt annotates no clip".into()));
        }
        // Frames: every camera folder must hold 000000.png … up to the same count, no gaps.
        let mut num_frames = usize::MAX;
        for cam in &rig.cameras {
            let dir = root.join("frames").join(&cam.name);
            if !dir.is_dir() {
                return Err(ds_err(format!(
                    "frames/{}/ is missing for camera '{}'",
                    cam.name, cam.name
                )));
            }
            let mut indices: Vec<usize> = std::fs::read_dir(&dir)
                .map_err(|e| CoreError::io(&dir, e))?
                .filter_map(|e| e.ok())
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    let stem = name.strip_suffix(".png")?;
                    (stem.len() == 6)
                        .then(|| stem.parse::<usize>().ok())
                        .flatten()
                })
                .collect();
            indices.sort_unstable();
            if indices.is_empty() {
                return Err(ds_err(format!(
                    "frames/{}/ holds no NNNNNN.png frames",
                    cam.name
                )));
            }
            if let Some(gap) = indices.iter().enumerate().find(|(i, f)| *i != **f) {
                return Err(ds_err(format!(
                    "frames/{}/: frame {} is missing",
                    cam.name,
                    frame_name(gap.0)
                )));
            }
            num_frames = num_frames.min(indices.len());
        }
        for cam in &rig.cameras {
            let dir = root.join("frames").join(&cam.name);
            let n = std::fs::read_dir(&dir)
                .map_err(|e| CoreError::io(&dir, e))?
                .filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().ends_with(".png"))
                .count();
            if n > num_frames {
                return Err(ds_err(format!(
                    "frames/{}/ has {n} frames but another camera only {num_frames}: frame {} is missing there",
                    cam.name,
                    frame_name(num_frames)
                )));
            }
        }
        for a in &clips {
            if a.span.last >= num_frames {
                return Err(ds_err(format!(
                    "clips.txt line {}: clip '{}' ends at frame {} but the footage has {num_frames} frames",
                    a.line, a.span.label, a.span.last
                )));
            }
        }
        let fid = root.join("fiducials.json");
        let keyframes = if fid.is_file() {
            let text = std::fs::read_to_string(&fid).map_err(|e| CoreError::io(&fid, e))?;
            let kf = parse_fiducials(&text, &fid)?;
            for k in &kf {
                for p in &k.points {
                    if rig.find(&p.camera).is_none() {
                        return Err(ds_err(format!(
                            "fiducials.json, frame {}: unknown camera '{}'",
                            k.frame, p.camera
                        )));
                    }
                    if p.vertex >= mesh.num_vertices() {
                        return Err(ds_err(format!(
                            "fiducials.json, frame {}: vertex {} does not exist (mesh.obj has {})",
                            k.frame,
                            p.vertex,
                            mesh.num_vertices()
                        )));
                    }
                    if !p.uv.iter().all(|v| v.is_finite()) {
                        return Err(ds_err(format!(
                            "fiducials.json, frame {}: a non-finite point",
                            k.frame
                        )));
                    }
                }
            }
            kf
        } else {
            Vec::new()
        };
        Ok(Dataset {
            root,
            mesh,
            rig,
            clips,
            keyframes,
            num_frames,
            fps,
        })
    }

    /// Path of camera `cam`'s image of frame `f`.
    #[must_use]
    pub fn frame_path(&self, cam: usize, f: usize) -> PathBuf {
        self.root
            .join("frames")
            .join(&self.rig.cameras[cam].name)
            .join(frame_name(f))
    }

    /// Reads frame `f` of every camera (3 channels each), checking each size against the rig.
    ///
    /// # Errors
    /// [`CoreError::Dataset`] for a frame out of range; [`CoreError::ImageSize`] for an image
    /// whose size disagrees with `rig.json`; read errors.
    pub fn read_frame(&self, f: usize) -> Result<Vec<Image>> {
        if f >= self.num_frames {
            return Err(CoreError::Dataset {
                path: self.root.clone(),
                message: format!(
                    "frame {f} out of range (footage has {} frames)",
                    self.num_frames
                ),
            });
        }
        (0..self.rig.len())
            .map(|c| {
                let cam = &self.rig.cameras[c];
                // The header is checked against the rig before any pixel is decoded.
                let img = load_image_sized(
                    self.frame_path(c, f),
                    cam.width,
                    cam.height,
                    &format!("frames/{}/{}", cam.name, frame_name(f)),
                )?;
                Ok(to_rgb(img))
            })
            .collect()
    }

    /// The still texture, if `still_texture.png` exists.
    ///
    /// # Errors
    /// Read errors.
    pub fn still_texture(&self) -> Result<Option<Image>> {
        let p = self.root.join("still_texture.png");
        if p.is_file() {
            Ok(Some(load_rgb(p)?))
        } else {
            Ok(None)
        }
    }

    /// The true poses, if `groundtruth.json` exists.
    ///
    /// # Errors
    /// Read and validation errors.
    pub fn ground_truth(&self) -> Result<Option<PoseFile>> {
        let p = self.root.join("groundtruth.json");
        if p.is_file() {
            Ok(Some(PoseFile::load(p, self.mesh.blendshapes.len())?))
        } else {
            Ok(None)
        }
    }

    /// The clip spans without line numbers.
    #[must_use]
    pub fn spans(&self) -> Vec<ClipSpan> {
        self.clips.iter().map(|a| a.span.clone()).collect()
    }
}

/// Writes a dataset folder piece by piece (every file atomically).
#[derive(Debug, Clone)]
pub struct DatasetWriter {
    root: PathBuf,
    rig: Rig,
}

impl DatasetWriter {
    /// Creates the folder and writes `mesh.obj`, `jaw.obj` (the first blendshape, if any),
    /// `rig.json` (without a frame rate) and `clips.txt`.
    ///
    /// # Errors
    /// [`CoreError::UnsafeName`] for a camera name that is not a safe folder name; I/O errors.
    pub fn create(
        root: impl AsRef<Path>,
        mesh: &TriMesh,
        rig: &Rig,
        clips: &[ClipSpan],
    ) -> Result<Self> {
        DatasetWriter::create_with_fps(root, mesh, rig, clips, None)
    }

    /// As [`DatasetWriter::create`], with the capture's frame rate in `rig.json` (left out when
    /// `None`).
    ///
    /// # Errors
    /// I/O errors.
    pub fn create_with_fps(
        root: impl AsRef<Path>,
        mesh: &TriMesh,
        rig: &Rig,
        clips: &[ClipSpan],
        fps: Option<f64>,
    ) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        for cam in &rig.cameras {
            crate::output::check_safe_name("camera name", &cam.name)?;
        }
        for cam in &rig.cameras {
            let d = root.join("frames").join(&cam.name);
            std::fs::create_dir_all(&d).map_err(|e| CoreError::io(&d, e))?;
        }
        save_obj(root.join("mesh.obj"), mesh)?;
        if !mesh.blendshapes.is_empty() {
            save_blendshape_obj(root.join("jaw.obj"), mesh, 0)?;
        }
        rig.save_with_fps(root.join("rig.json"), fps)?;
        write_atomic(
            root.join("clips.txt"),
            format_clip_annotations(clips).as_bytes(),
        )?;
        Ok(DatasetWriter {
            root,
            rig: rig.clone(),
        })
    }

    /// The folder.
    #[must_use]
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Writes frame `f` of every camera.
    ///
    /// # Errors
    /// [`CoreError::ImageSize`] when an image disagrees with the rig; I/O errors.
    pub fn write_frame(&self, f: usize, images: &[Image], depth: BitDepth) -> Result<()> {
        if images.len() != self.rig.len() {
            return Err(CoreError::InvalidParameter {
                name: "images",
                message: format!("{} images for {} cameras", images.len(), self.rig.len()),
            });
        }
        for (cam, img) in self.rig.cameras.iter().zip(images) {
            check_size(
                &img.view(),
                cam.width,
                cam.height,
                &format!("camera '{}'", cam.name),
            )?;
            save_png(
                self.root.join("frames").join(&cam.name).join(frame_name(f)),
                img,
                depth,
            )?;
        }
        Ok(())
    }

    /// Writes `fiducials.json`.
    ///
    /// # Errors
    /// I/O errors.
    pub fn write_fiducials(&self, keyframes: &[Keyframe]) -> Result<()> {
        let text = serde_json::to_string_pretty(keyframes).map_err(|source| CoreError::Json {
            path: self.root.join("fiducials.json"),
            source,
        })?;
        write_atomic(self.root.join("fiducials.json"), text.as_bytes())
    }

    /// Writes `groundtruth.json`.
    ///
    /// # Errors
    /// I/O errors.
    pub fn write_ground_truth(&self, poses: &PoseFile) -> Result<()> {
        poses.save(self.root.join("groundtruth.json"))
    }

    /// Writes `still_texture.png`.
    ///
    /// # Errors
    /// I/O errors.
    pub fn write_still_texture(&self, tex: &Image) -> Result<()> {
        save_png(self.root.join("still_texture.png"), tex, BitDepth::Eight)
    }
}

/// Reads a single-channel or colour image and checks its size (helper for masks and speed maps).
///
/// # Errors
/// Read errors and [`CoreError::ImageSize`].
pub fn load_sized(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    what: &str,
) -> Result<Image> {
    load_image_sized(path, width, height, what)
}
