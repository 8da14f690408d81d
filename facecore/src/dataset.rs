//! The on-disk capture dataset: how a user brings their own footage.
//!
//! ```text
//! DIR/mesh.obj                 proxy head mesh with UVs (vertex order = fiducial/blendshape order)
//! DIR/jaw.obj                  optional jaw blendshape target (same topology)
//! DIR/blendshapes/<name>.obj   optional further blendshape targets, any number (same topology)
//! DIR/rig.json                 calibrated cameras, OpenCV convention, optional frame rate
//!                              (see [`crate::rig`])
//! DIR/clips.txt                `label first last` per line, frames inclusive, `#` comments
//! DIR/frames/<camera>/NNNNNN.png   8- or 16-bit PNG per camera and frame (6 digits), or
//! DIR/videos/<camera>.<ext>        one video per camera (mp4, mkv, avi or mov; decoded by ffmpeg)
//! DIR/fiducials.json           optional keyframe fiducials (see [`Keyframe`])
//! DIR/still_texture.png        optional still texture for hole filling
//! DIR/groundtruth.json         optional true poses (synthetic data), schema of poses.json
//! DIR/truth/mesh.obj, jaw.obj  optional true head when mesh.obj is a rough proxy of it (scoring only)
//! ```
//! The full description with examples is in `docs/dataset.md`.
//!
//! # Blendshapes
//! Each target OBJ has the vertices and faces of `mesh.obj`; its offsets from it are a
//! blendshape `b_k` of eq. (3), `x = v + Σ λ_k b_k`. The blendshapes, and so the weights `blend`
//! of every record of `poses.json` and `groundtruth.json`, come in one documented order
//! ([`dataset_blendshape_order`]): `jaw` first when `jaw.obj` exists, then the files of
//! `blendshapes/` by name (the file name without `.obj`) in byte order. A name is an
//! identifier: 1 to 64 ASCII letters, digits, `_`, `-` or `.`, not starting with `.`
//! ([`crate::output::check_safe_name`], as camera names and clip labels). [`Dataset::open`]
//! refuses a file of `blendshapes/` that is not an `.obj` ([`CoreError::NotBlendshapeObj`]),
//! `blendshapes/jaw.obj` ([`CoreError::BlendshapeNameClash`]: the jaw is `jaw.obj`), an unsafe
//! name ([`CoreError::UnsafeName`]) and a target of another topology
//! ([`CoreError::BlendshapeTopology`]). [`DatasetWriter::create`] writes the same layout: the
//! blendshape named `jaw` as `jaw.obj`, every other one as `blendshapes/<name>.obj`.
//!
//! # Videos
//! A camera without a `frames/<camera>/` folder takes its frames from `videos/<camera>.mp4`
//! (or `.mkv`, `.avi`, `.mov`, also in upper case; exactly one of them). Its frame `k` is the
//! video's `k`-th decoded frame; every camera, whether PNG folder or video, must hold the same
//! number of frames, each of the size `rig.json` gives. [`Dataset::open`] checks both with
//! `ffprobe` before any long work ([`CoreError::VideoSize`], [`CoreError::VideoFrameCount`]);
//! [`Dataset::read_frame`] decodes with `ffmpeg` as a stream (see [`crate::video`] for the
//! programs, the cost of seeking and the `FACEREANIM_FFMPEG` override). A dataset keeps one
//! decoder per camera behind a lock, so reading the frames in increasing order decodes each
//! once, and a frame reads the same from any thread.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};

use serde::{Deserialize, Serialize};

use crate::clip::{ClipAnnotation, ClipSpan, format_clip_annotations, parse_clip_annotations};
use crate::error::{CoreError, Result, ShapeMismatch};
use crate::image::{
    BitDepth, Image, load_image_sized, load_rgb, save_png, shape, to_rgb, write_atomic,
};
use crate::mesh::TriMesh;
use crate::obj::{load_obj, save_blendshape_obj, save_obj};
use crate::pose::PoseFile;
use crate::rig::Rig;
use crate::video::{VIDEO_EXTENSIONS, VideoCodec, VideoInfo, VideoReader, VideoTools, VideoWriter};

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

/// Where one camera's frames come from.
#[derive(Debug)]
enum CameraFrames {
    /// `frames/<camera>/NNNNNN.png`.
    Pngs,
    /// `videos/<camera>.<ext>`, with its decoder (boxed: a reader is large beside `Pngs`).
    Video {
        path: PathBuf,
        reader: Box<Mutex<VideoReader>>,
    },
}

impl Clone for CameraFrames {
    /// A clone of a video camera gets a decoder of its own (started on its first read).
    fn clone(&self) -> Self {
        match self {
            CameraFrames::Pngs => CameraFrames::Pngs,
            CameraFrames::Video { path, reader } => CameraFrames::Video {
                path: path.clone(),
                reader: Box::new(Mutex::new(
                    reader
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .clone(),
                )),
            },
        }
    }
}

/// A capture dataset opened from a folder (see the module docs). Frames are read on demand.
/// A clone reads the same frames with decoders of its own.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The folder.
    pub root: PathBuf,
    /// The proxy mesh with its blendshapes: `jaw` when `jaw.obj` exists, then those of
    /// `blendshapes/` by name (see the module docs).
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
    /// Per camera, where its frames come from.
    sources: Vec<CameraFrames>,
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

/// The name of the jaw blendshape, stored as `jaw.obj`.
pub const JAW_BLENDSHAPE: &str = "jaw";
/// The folder of every blendshape target but the jaw's: `blendshapes/<name>.obj`.
pub const BLENDSHAPE_DIR: &str = "blendshapes";

/// The order in which a dataset stores blendshapes (and the weights of `poses.json`): `jaw`
/// first, then the others by name in byte order. Returns the names in that order.
#[must_use]
pub fn dataset_blendshape_order<'a>(names: impl IntoIterator<Item = &'a str>) -> Vec<&'a str> {
    let mut names: Vec<&str> = names.into_iter().collect();
    names.sort_by(|a, b| {
        (*a != JAW_BLENDSHAPE)
            .cmp(&(*b != JAW_BLENDSHAPE))
            .then_with(|| a.as_bytes().cmp(b.as_bytes()))
    });
    names
}

/// Where a dataset stores the target of blendshape `name`, relative to its folder.
fn blendshape_file(name: &str) -> PathBuf {
    if name == JAW_BLENDSHAPE {
        PathBuf::from("jaw.obj")
    } else {
        Path::new(BLENDSHAPE_DIR).join(format!("{name}.obj"))
    }
}

/// Adds the blendshapes of dataset `root` to its base mesh, in [`dataset_blendshape_order`].
fn add_dataset_blendshapes(root: &Path, mesh: &mut TriMesh) -> Result<()> {
    let mut targets = Vec::new();
    let jaw = root.join(blendshape_file(JAW_BLENDSHAPE));
    if jaw.is_file() {
        targets.push((JAW_BLENDSHAPE.to_owned(), jaw));
    }
    let dir = root.join(BLENDSHAPE_DIR);
    if dir.is_dir() {
        let mut others = Vec::new();
        for entry in std::fs::read_dir(&dir).map_err(|e| CoreError::io(&dir, e))? {
            let path = entry.map_err(|e| CoreError::io(&dir, e))?.path();
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .filter(|_| path.is_file())
                .and_then(|n| {
                    let (stem, ext) = n.rsplit_once('.')?;
                    ext.eq_ignore_ascii_case("obj").then_some(stem)
                });
            let Some(name) = name else {
                return Err(CoreError::NotBlendshapeObj { path });
            };
            crate::output::check_safe_name("blendshape name", name)?;
            if name == JAW_BLENDSHAPE {
                return Err(CoreError::BlendshapeNameClash {
                    name: name.to_owned(),
                    path,
                });
            }
            others.push((name.to_owned(), path));
        }
        others.sort_by(|a, b| a.0.as_bytes().cmp(b.0.as_bytes()));
        // `brow.obj` beside `brow.OBJ`.
        if let Some(w) = others.windows(2).find(|w| w[0].0 == w[1].0) {
            return Err(CoreError::BlendshapeNameClash {
                name: w[1].0.clone(),
                path: w[1].1.clone(),
            });
        }
        targets.extend(others);
    }
    for (name, path) in targets {
        let target = load_obj(&path)?;
        mesh.add_blendshape_from_target(&name, &target)?;
    }
    Ok(())
}

/// Checks that `mesh`'s blendshapes can be stored in a dataset and read back in the same order:
/// safe names, none twice, in [`dataset_blendshape_order`].
///
/// # Errors
/// [`CoreError::UnsafeName`], [`CoreError::BlendshapeNameClash`], [`CoreError::BlendshapeOrder`].
pub fn check_dataset_blendshapes(mesh: &TriMesh) -> Result<()> {
    let names: Vec<&str> = mesh.blendshapes.iter().map(|b| b.name.as_str()).collect();
    for (i, name) in names.iter().enumerate() {
        crate::output::check_safe_name("blendshape name", name)?;
        if names[..i].contains(name) {
            return Err(CoreError::BlendshapeNameClash {
                name: (*name).to_owned(),
                path: blendshape_file(name),
            });
        }
    }
    let expected = dataset_blendshape_order(names.iter().copied());
    if expected != names {
        return Err(CoreError::BlendshapeOrder {
            found: names.join(", "),
            expected: expected.join(", "),
        });
    }
    Ok(())
}

/// The folder of a dataset that holds the true head when `mesh.obj` is a rough proxy of it
/// (synthetic captures with a decimated proxy): `truth/mesh.obj` and its blendshapes, in the
/// dataset's own layout.
pub const TRUTH_DIR: &str = "truth";

/// Reads `dir/mesh.obj` with the blendshapes stored beside it ([`dataset_blendshape_order`]),
/// and checks the UV layout.
fn load_mesh_files(dir: &Path) -> Result<TriMesh> {
    let mut mesh = load_obj(dir.join("mesh.obj"))?;
    add_dataset_blendshapes(dir, &mut mesh)?;
    crate::obj::check_uv_layout(&mesh)?;
    Ok(mesh)
}

/// Writes `dir/mesh.obj` and its blendshapes (`jaw.obj`, `blendshapes/<name>.obj`).
fn save_mesh_files(dir: &Path, mesh: &TriMesh) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| CoreError::io(dir, e))?;
    save_obj(dir.join("mesh.obj"), mesh)?;
    for (k, b) in mesh.blendshapes.iter().enumerate() {
        let path = dir.join(blendshape_file(&b.name));
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| CoreError::io(parent, e))?;
        }
        save_blendshape_obj(path, mesh, k)?;
    }
    Ok(())
}

/// File name of frame `f` in a camera folder.
#[must_use]
pub fn frame_name(f: usize) -> String {
    format!("{f:06}.png")
}

/// The video of camera `name` in `videos/`, if there is one.
fn find_video(root: &Path, name: &str) -> Result<Option<PathBuf>> {
    let dir = root.join("videos");
    let mut found: Vec<PathBuf> = VIDEO_EXTENSIONS
        .iter()
        .flat_map(|e| [e.to_string(), e.to_ascii_uppercase()])
        .map(|e| dir.join(format!("{name}.{e}")))
        .filter(|p| p.is_file())
        .collect();
    // On a case-insensitive file system both spellings name one file.
    found.dedup_by(|a, b| {
        a.to_string_lossy()
            .eq_ignore_ascii_case(&b.to_string_lossy())
    });
    match found.len() {
        0 => Ok(None),
        1 => Ok(found.pop()),
        _ => Err(CoreError::Dataset {
            path: root.to_path_buf(),
            message: format!(
                "camera '{name}' has {} videos ({}): keep one",
                found.len(),
                found
                    .iter()
                    .filter_map(|p| p.file_name())
                    .map(|n| n.to_string_lossy())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }),
    }
}

impl Dataset {
    /// Opens and validates a dataset folder, decoding videos with the programs of
    /// [`VideoTools::from_env`].
    ///
    /// # Errors
    /// [`CoreError::Dataset`] naming a missing file, a camera with neither a frame folder nor a
    /// video, a camera folder with missing frames, a gap in the frame numbers, a fiducial
    /// naming an unknown camera or vertex, a clip outside the footage; [`CoreError::VideoSize`]
    /// and [`CoreError::VideoFrameCount`] for a video that disagrees with the rig or the other
    /// cameras; [`CoreError::FfmpegMissing`] and [`CoreError::VideoUnreadable`] for videos
    /// that cannot be probed; [`CoreError::UnsafeName`] for a camera name that
    /// is not a safe folder name; [`CoreError::TooLarge`] for a camera image beyond
    /// [`crate::limits`]; [`CoreError::InvalidMesh`] for UVs that cover no texture area;
    /// [`CoreError::NotBlendshapeObj`], [`CoreError::BlendshapeNameClash`],
    /// [`CoreError::UnsafeName`] and [`CoreError::BlendshapeTopology`] for blendshape targets
    /// (see the module docs); errors of the mesh, rig and clip parsers.
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        Dataset::open_with(root, &VideoTools::from_env())
    }

    /// As [`Dataset::open`], decoding videos with the given programs.
    ///
    /// # Errors
    /// As [`Dataset::open`].
    pub fn open_with(root: impl AsRef<Path>, tools: &VideoTools) -> Result<Self> {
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
        let mesh = load_mesh_files(&root)?;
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
        // Frames: every camera folder must hold 000000.png … up to the same count, no gaps; a
        // camera without a folder needs a video.
        let mut videos = Vec::new();
        for cam in &rig.cameras {
            let video = if root.join("frames").join(&cam.name).is_dir() {
                None
            } else {
                match find_video(&root, &cam.name)? {
                    Some(v) => Some(v),
                    None => {
                        return Err(ds_err(format!(
                            "frames/{0}/ (or a video videos/{0}.mp4, .mkv, .avi or .mov) is missing for camera '{0}'",
                            cam.name
                        )));
                    }
                }
            };
            videos.push(video);
        }
        let mut num_frames = usize::MAX;
        let mut reference = None;
        for (cam, video) in rig.cameras.iter().zip(&videos) {
            if video.is_some() {
                continue;
            }
            reference.get_or_insert_with(|| format!("frames/{}/", cam.name));
            let dir = root.join("frames").join(&cam.name);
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
        for (cam, video) in rig.cameras.iter().zip(&videos) {
            if video.is_some() {
                continue;
            }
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
        // Videos: probed (size, frame count) before any frame is decoded.
        let mut sources = Vec::with_capacity(rig.len());
        for (cam, video) in rig.cameras.iter().zip(videos) {
            let Some(path) = video else {
                sources.push(CameraFrames::Pngs);
                continue;
            };
            let info: VideoInfo = crate::video::probe(tools, &path)?;
            if (info.width, info.height) != (cam.width, cam.height) {
                return Err(CoreError::VideoSize {
                    camera: cam.name.clone(),
                    path,
                    expected_width: cam.width,
                    expected_height: cam.height,
                    found_width: info.width,
                    found_height: info.height,
                });
            }
            match &reference {
                None => {
                    reference = Some(format!(
                        "camera '{}' ({})",
                        cam.name,
                        path.strip_prefix(&root).unwrap_or(&path).display()
                    ));
                    num_frames = info.frames;
                }
                Some(r) if info.frames != num_frames => {
                    return Err(CoreError::VideoFrameCount {
                        camera: cam.name.clone(),
                        path,
                        expected: num_frames,
                        found: info.frames,
                        reference: r.clone(),
                    });
                }
                Some(_) => {}
            }
            let reader = VideoReader::with_info(tools, path.clone(), info);
            sources.push(CameraFrames::Video {
                path,
                reader: Box::new(Mutex::new(reader)),
            });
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
            sources,
        })
    }

    /// The video camera `cam` reads its frames from, or `None` when they are PNG files.
    ///
    /// # Panics
    /// When `cam` is not a camera of the rig.
    #[must_use]
    pub fn video_path(&self, cam: usize) -> Option<&Path> {
        match &self.sources[cam] {
            CameraFrames::Pngs => None,
            CameraFrames::Video { path, .. } => Some(path),
        }
    }

    /// Path of camera `cam`'s image of frame `f` (for a camera whose frames are PNG files; see
    /// [`Dataset::video_path`]).
    #[must_use]
    pub fn frame_path(&self, cam: usize, f: usize) -> PathBuf {
        self.root
            .join("frames")
            .join(&self.rig.cameras[cam].name)
            .join(frame_name(f))
    }

    /// Reads frame `f` of every camera (3 channels each), checking each size against the rig;
    /// PNG folders and videos alike (see the module docs for the cost of reading a video out
    /// of order).
    ///
    /// # Errors
    /// [`CoreError::Dataset`] for a frame out of range; [`CoreError::Shape`] for an image
    /// whose size disagrees with `rig.json`; [`CoreError::VideoUnreadable`] with ffmpeg's
    /// message for a video that fails to decode; read errors.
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
                if let CameraFrames::Video { reader, .. } = &self.sources[c] {
                    // A reader left by a panic may be mid-frame: it starts afresh.
                    let mut reader = reader.lock().unwrap_or_else(|poisoned| {
                        let mut r = poisoned.into_inner();
                        r.restart();
                        r
                    });
                    return reader.read_frame(f);
                }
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

    /// The true head, if the dataset holds one in `truth/` ([`TRUTH_DIR`]): when `mesh.obj` is
    /// a rough proxy (e.g. decimated), tracking is scored on the true head's vertices, posed by
    /// the estimated and by the true pose (the proxy shares the true head's model coordinates).
    /// Tracking and texturing never read it.
    ///
    /// # Errors
    /// Read errors of the OBJ files; [`CoreError::Dataset`] when the true head has another
    /// number of blendshapes than `mesh.obj`.
    pub fn truth_mesh(&self) -> Result<Option<TriMesh>> {
        let dir = self.root.join(TRUTH_DIR);
        if !dir.join("mesh.obj").is_file() {
            return Ok(None);
        }
        let mesh = load_mesh_files(&dir)?;
        if mesh.blendshapes.len() != self.mesh.blendshapes.len() {
            return Err(CoreError::Dataset {
                path: dir,
                message: format!(
                    "the true head has {} blendshapes but mesh.obj {}: give truth/jaw.obj exactly when jaw.obj exists",
                    mesh.blendshapes.len(),
                    self.mesh.blendshapes.len()
                ),
            });
        }
        Ok(Some(mesh))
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
    fps: Option<f64>,
}

/// The frame rate given to videos of a dataset whose `rig.json` has none: the container needs
/// one, and frames are addressed by index, so its value only matters to a video player.
pub const VIDEO_FPS_WHEN_UNKNOWN: f64 = 30.0;

/// How a [`DatasetWriter`] stores the cameras' frames.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameStorage {
    /// `frames/<camera>/NNNNNN.png` at this depth.
    Png(BitDepth),
    /// `videos/<camera>.<ext>` ([`VideoCodec::extension`]), encoded by ffmpeg.
    Video {
        /// The codec.
        codec: VideoCodec,
        /// Sample depth of the encoded frames.
        depth: BitDepth,
        /// The ffmpeg program.
        tools: VideoTools,
    },
}

impl Default for FrameStorage {
    /// 8-bit PNG files.
    fn default() -> Self {
        FrameStorage::Png(BitDepth::Eight)
    }
}

/// Takes the frames of every camera in order and stores them as a [`FrameStorage`] says (made
/// by [`DatasetWriter::frame_sink`]). Videos are complete only after [`FrameSink::finish`].
#[derive(Debug)]
pub struct FrameSink<'a> {
    writer: &'a DatasetWriter,
    next: usize,
    kind: SinkKind,
}

#[derive(Debug)]
enum SinkKind {
    Png(BitDepth),
    Video(Vec<VideoWriter>),
}

impl FrameSink<'_> {
    /// Stores the next frame (number [`FrameSink::frames`]) of every camera.
    ///
    /// # Errors
    /// As [`DatasetWriter::write_frame`]; [`CoreError::VideoUnreadable`] with ffmpeg's
    /// message when an encoder failed.
    pub fn write_frame(&mut self, images: &[Image]) -> Result<()> {
        match &mut self.kind {
            SinkKind::Png(depth) => self.writer.write_frame(self.next, images, *depth)?,
            SinkKind::Video(writers) => {
                self.writer.check_frame(images)?;
                for (w, img) in writers.iter_mut().zip(images) {
                    w.write_frame(img)?;
                }
            }
        }
        self.next += 1;
        Ok(())
    }

    /// Frames stored so far.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.next
    }

    /// Finishes the videos (renamed into place; nothing to do for PNG files).
    ///
    /// # Errors
    /// [`CoreError::VideoUnreadable`] with ffmpeg's message when encoding failed.
    pub fn finish(self) -> Result<()> {
        if let SinkKind::Video(writers) = self.kind {
            for w in writers {
                w.finish()?;
            }
        }
        Ok(())
    }
}

impl DatasetWriter {
    /// Creates the folder and writes `mesh.obj`, the blendshape targets (`jaw.obj` for the one
    /// named `jaw`, `blendshapes/<name>.obj` for every other), `rig.json` (without a frame rate)
    /// and `clips.txt`.
    ///
    /// # Errors
    /// [`CoreError::UnsafeName`] for a camera or blendshape name that is not a safe file name;
    /// as [`check_dataset_blendshapes`] for blendshapes that would not read back in their order;
    /// I/O errors.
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
    /// As [`DatasetWriter::create`].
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
        check_dataset_blendshapes(mesh)?;
        // Frame folders are made when the first frame is written, so that a dataset of videos
        // has none.
        save_mesh_files(&root, mesh)?;
        rig.save_with_fps(root.join("rig.json"), fps)?;
        write_atomic(
            root.join("clips.txt"),
            format_clip_annotations(clips).as_bytes(),
        )?;
        Ok(DatasetWriter {
            root,
            rig: rig.clone(),
            fps,
        })
    }

    /// The folder.
    #[must_use]
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Starts storing frames as `storage` says: PNG files, or one encoder per camera writing
    /// `videos/<camera>.<ext>` at the dataset's frame rate ([`VIDEO_FPS_WHEN_UNKNOWN`] when it
    /// has none).
    ///
    /// # Errors
    /// [`CoreError::FfmpegMissing`] when ffmpeg cannot be started; I/O errors.
    pub fn frame_sink(&self, storage: &FrameStorage) -> Result<FrameSink<'_>> {
        let kind = match storage {
            FrameStorage::Png(depth) => SinkKind::Png(*depth),
            FrameStorage::Video {
                codec,
                depth,
                tools,
            } => {
                let dir = self.root.join("videos");
                std::fs::create_dir_all(&dir).map_err(|e| CoreError::io(&dir, e))?;
                let fps = self.fps.unwrap_or(VIDEO_FPS_WHEN_UNKNOWN);
                let writers = self
                    .rig
                    .cameras
                    .iter()
                    .map(|cam| {
                        let path = dir.join(format!("{}.{}", cam.name, codec.extension()));
                        VideoWriter::create(
                            tools,
                            path,
                            (cam.width, cam.height),
                            fps,
                            *codec,
                            *depth,
                        )
                    })
                    .collect::<Result<Vec<_>>>()?;
                SinkKind::Video(writers)
            }
        };
        Ok(FrameSink {
            writer: self,
            next: 0,
            kind,
        })
    }

    /// Checks one image per camera, each of the rig's size.
    fn check_frame(&self, images: &[Image]) -> Result<()> {
        if images.len() != self.rig.len() {
            return Err(CoreError::InvalidParameter {
                name: "images",
                message: format!("{} images for {} cameras", images.len(), self.rig.len()),
            });
        }
        for (cam, img) in self.rig.cameras.iter().zip(images) {
            let found = shape(&img.view());
            ShapeMismatch::check(
                format!("image of camera '{}'", cam.name),
                (cam.width, cam.height, found.2),
                found,
            )?;
        }
        Ok(())
    }

    /// Writes frame `f` of every camera as PNG files.
    ///
    /// # Errors
    /// [`CoreError::Shape`] when an image disagrees with the rig; I/O errors.
    pub fn write_frame(&self, f: usize, images: &[Image], depth: BitDepth) -> Result<()> {
        self.check_frame(images)?;
        for (cam, img) in self.rig.cameras.iter().zip(images) {
            let dir = self.root.join("frames").join(&cam.name);
            std::fs::create_dir_all(&dir).map_err(|e| CoreError::io(&dir, e))?;
            save_png(dir.join(frame_name(f)), img, depth)?;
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

    /// Writes the true head `truth/mesh.obj` and `truth/jaw.obj` (see [`Dataset::truth_mesh`]),
    /// for a dataset whose `mesh.obj` is a rough proxy of it.
    ///
    /// # Errors
    /// I/O errors.
    pub fn write_truth_mesh(&self, mesh: &TriMesh) -> Result<()> {
        save_mesh_files(&self.root.join(TRUTH_DIR), mesh)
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
/// Read errors and [`CoreError::Shape`].
pub fn load_sized(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    what: &str,
) -> Result<Image> {
    load_image_sized(path, width, height, what)
}

#[cfg(all(test, feature = "synthetic"))]
mod video_tests {
    use super::*;
    use crate::synthetic::{SyntheticActor, SyntheticConfig};

    type TestResult = std::result::Result<(), Box<dyn std::error::Error>>;

    /// A 64×48 actor with 8 frames.
    fn actor() -> Result<SyntheticActor> {
        let config = SyntheticConfig {
            image_width: 64,
            image_height: 48,
            texture_size: 64,
            triangles: 2_000,
            ..SyntheticConfig::small()
        }
        .try_with_total_frames(8)?;
        SyntheticActor::new(config)
    }

    fn lossless() -> FrameStorage {
        FrameStorage::Video {
            codec: VideoCodec::Ffv1,
            depth: BitDepth::Eight,
            tools: VideoTools::default(),
        }
    }

    /// A dataset of lossless videos reads exactly the frames of the same dataset as PNG files,
    /// in order, backward, and from several threads at once.
    #[test]
    fn a_video_dataset_reads_the_frames_of_its_png_twin() -> TestResult {
        let a = actor()?;
        let tmp = tempfile::tempdir()?;
        let (png_dir, video_dir) = (tmp.path().join("png"), tmp.path().join("video"));
        a.write_dataset_as(&png_dir, 64, &FrameStorage::default(), |_, _| {})?;
        a.write_dataset_as(&video_dir, 64, &lossless(), |_, _| {})?;
        assert!(!video_dir.join("frames").exists());
        let png = Dataset::open(&png_dir)?;
        let video = Dataset::open(&video_dir)?;
        assert_eq!(video.num_frames, a.num_frames());
        for c in 0..video.rig.len() {
            let name = &video.rig.cameras[c].name;
            assert_eq!(
                video.video_path(c),
                Some(
                    video_dir
                        .join("videos")
                        .join(format!("{name}.mkv"))
                        .as_path()
                )
            );
            assert_eq!(png.video_path(c), None);
        }
        let truth: Vec<Vec<Image>> = (0..png.num_frames)
            .map(|f| png.read_frame(f))
            .collect::<Result<_>>()?;
        let order: Vec<usize> = (0..png.num_frames)
            .chain((0..png.num_frames).rev())
            .collect();
        for &f in &order {
            assert_eq!(video.read_frame(f)?, truth[f], "frame {f}");
        }
        // Two threads walking the frames in opposite directions on one dataset and on a clone.
        let twin = video.clone();
        std::thread::scope(|s| -> Result<()> {
            let forward = s.spawn(|| -> Result<Vec<Vec<Image>>> {
                (0..video.num_frames).map(|f| video.read_frame(f)).collect()
            });
            let backward = s.spawn(|| -> Result<Vec<Vec<Image>>> {
                (0..twin.num_frames)
                    .rev()
                    .map(|f| twin.read_frame(f))
                    .collect()
            });
            let also = (0..video.num_frames)
                .rev()
                .map(|f| video.read_frame(f))
                .collect::<Result<Vec<_>>>()?;
            let forward = forward
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p))?;
            let mut backward = backward
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p))?;
            backward.reverse();
            let mut also = also;
            also.reverse();
            assert!(forward == truth && backward == truth && also == truth);
            Ok(())
        })?;
        Ok(())
    }

    /// A video of the wrong size or length, two videos for one camera, a corrupt video and a
    /// missing ffmpeg are typed errors at open, naming the camera and the file.
    #[test]
    fn bad_videos_are_refused_at_open() -> TestResult {
        let a = actor()?;
        let tmp = tempfile::tempdir()?;
        let dir = tmp.path().join("video");
        a.write_dataset_as(&dir, 64, &lossless(), |_, _| {})?;
        let cam = a.rig.cameras[1].name.clone();
        let path = dir.join("videos").join(format!("{cam}.mkv"));
        let tools = VideoTools::default();
        let rewrite = |(w, h): (usize, usize), frames: usize| -> Result<()> {
            let mut v = VideoWriter::create(
                &tools,
                &path,
                (w, h),
                30.0,
                VideoCodec::Ffv1,
                BitDepth::Eight,
            )?;
            for _ in 0..frames {
                v.write_frame(&Image::zeros((h, w, 3)))?;
            }
            v.finish()
        };
        rewrite((32, 24), 8)?;
        match Dataset::open(&dir) {
            Err(CoreError::VideoSize {
                camera,
                path: p,
                expected_width: 64,
                expected_height: 48,
                found_width: 32,
                found_height: 24,
            }) => assert!(camera == cam && p == path),
            other => panic!("expected VideoSize, got {other:?}"),
        }
        rewrite((64, 48), 7)?;
        match Dataset::open(&dir) {
            Err(e @ CoreError::VideoFrameCount { .. }) => {
                let text = e.to_string();
                let CoreError::VideoFrameCount {
                    camera,
                    expected,
                    found,
                    ..
                } = e
                else {
                    unreachable!()
                };
                assert!(camera == cam && expected == 8 && found == 7, "{text}");
                assert!(text.contains(&a.rig.cameras[0].name), "{text}");
            }
            other => panic!("expected VideoFrameCount, got {other:?}"),
        }
        std::fs::write(&path, b"not a video")?;
        assert!(matches!(
            Dataset::open(&dir),
            Err(CoreError::VideoUnreadable { path: p, .. }) if p == path
        ));
        rewrite((64, 48), 8)?;
        Dataset::open(&dir)?;
        let missing = VideoTools::in_folder(tmp.path().join("no-ffmpeg-here"));
        assert!(matches!(
            Dataset::open_with(&dir, &missing),
            Err(CoreError::FfmpegMissing { .. })
        ));
        std::fs::copy(&path, path.with_extension("MP4"))?;
        match Dataset::open(&dir) {
            Err(CoreError::Dataset { message, .. }) => assert!(message.contains(&cam), "{message}"),
            other => panic!("expected a Dataset error for two videos, got {other:?}"),
        }
        std::fs::remove_file(path.with_extension("MP4"))?;
        std::fs::remove_file(&path)?;
        match Dataset::open(&dir) {
            Err(CoreError::Dataset { message, .. }) => {
                assert!(message.contains("videos/"), "{message}");
            }
            other => panic!("expected a Dataset error for a missing camera, got {other:?}"),
        }
        Ok(())
    }
}
