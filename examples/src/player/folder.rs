//! Opening a `reanimate` output folder: the dataset's mesh, the tracked poses, the texture clips
//! and the export manifest, checked against each other before anything plays.
//!
//! ```text
//! DIR/dataset/              the capture (mesh, rig, clips.txt), or give it with `dataset`
//! DIR/poses.json            the tracked poses (blendshape weights per source frame)
//! DIR/textures/NN_label/    one texture clip per annotated clip (clip.json + NNNNNN.png)
//! DIR/export/manifest.json  the export manifest (fps, texture size, the clips' folders)
//! ```
//! A clip `reanimate` did not texture (its folder holds no frames) is left out of the player's
//! database and named in [`PlayerFolder::skipped`]; a clip with some but not all of its frames,
//! a manifest that names other clips or another texture size, or no textured clip at all is an
//! error that says what to do.

use std::path::{Path, PathBuf};

use facecore::export::Manifest;
use facecore::pose::PoseFile;
use facecore::{ClipSpan, Dataset, Pose, TextureClip, TriMesh};

use crate::player::error::{PlayerError, Result};

/// How to make a folder the player can open.
pub const MAKE_FOLDER: &str = "make one with `cargo run --release --example reanimate` \
(it writes out/), or pass the folder a `reanimate --out DIR` run wrote";

/// Everything the player needs from a `reanimate` output folder, validated.
#[derive(Debug, Clone)]
pub struct PlayerFolder {
    /// The folder opened.
    pub dir: PathBuf,
    /// The proxy mesh with its blendshapes.
    pub mesh: TriMesh,
    /// The rigid head pose the head is drawn at (the first keyframe's tracked pose); the
    /// blendshape weights come per frame from the schedule.
    pub pose: Pose,
    /// The textured clips' spans, in database order.
    pub spans: Vec<ClipSpan>,
    /// The textured clips, same order.
    pub clips: Vec<TextureClip>,
    /// Per clip, per clip frame, the tracked blendshape weights (eq. 3's `λ`).
    pub weights: Vec<Vec<Vec<f64>>>,
    /// Number of source frames (the clip database's footage length).
    pub footage_len: usize,
    /// Output frame rate of the run.
    pub fps: f64,
    /// Texture size (square).
    pub texture_size: usize,
    /// Clips left out because `reanimate` wrote no texture frames for them, as `label (first-last)`.
    pub skipped: Vec<String>,
}

fn missing(path: &Path, what: &'static str, fix: impl Into<String>) -> PlayerError {
    PlayerError::Missing {
        path: path.to_path_buf(),
        what,
        fix: fix.into(),
    }
}

impl PlayerFolder {
    /// Opens `dir` (a `reanimate --out` folder); `dataset` overrides `dir/dataset` for runs made
    /// with `reanimate --dataset`.
    ///
    /// # Errors
    /// [`PlayerError::Missing`] for a missing folder, dataset, poses, manifest or clip folder;
    /// [`PlayerError::MissingFrames`]; [`PlayerError::ManifestMismatch`];
    /// [`PlayerError::NoClips`]; the dataset's, poses' and clips' own errors.
    pub fn open(dir: impl AsRef<Path>, dataset: Option<&Path>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        if !dir.is_dir() {
            return Err(missing(&dir, "the player's folder", MAKE_FOLDER));
        }
        let ds_dir = dataset.map_or_else(|| dir.join("dataset"), Path::to_path_buf);
        if !ds_dir.join("clips.txt").is_file() {
            return Err(missing(
                &ds_dir,
                "the dataset (clips.txt, mesh, rig)",
                "pass the dataset the run was made from with --dataset DIR",
            ));
        }
        let ds = Dataset::open(&ds_dir)?;
        let manifest_path = dir.join("export").join("manifest.json");
        if !manifest_path.is_file() {
            return Err(missing(
                &manifest_path,
                "the export manifest",
                "the run did not finish; re-run reanimate into this folder",
            ));
        }
        // The library's reader: format, version and self-consistency checked.
        let manifest = Manifest::load(&manifest_path)?;
        let mismatch = |what: String, m: String, t: String| PlayerError::ManifestMismatch {
            path: manifest_path.clone(),
            what,
            manifest: m,
            textures: t,
        };
        if manifest.clips.len() != ds.clips.len() {
            return Err(mismatch(
                "the number of clips".into(),
                manifest.clips.len().to_string(),
                format!(
                    "{} (in {})",
                    ds.clips.len(),
                    ds_dir.join("clips.txt").display()
                ),
            ));
        }
        if !(manifest.fps.is_finite() && manifest.fps > 0.0) {
            return Err(mismatch(
                "fps".into(),
                manifest.fps.to_string(),
                "a positive frame rate".into(),
            ));
        }
        let poses_path = dir.join("poses.json");
        if !poses_path.is_file() {
            return Err(missing(
                &poses_path,
                "the tracked poses",
                "the run did not finish; re-run reanimate into this folder",
            ));
        }
        let k = ds.mesh.blendshapes.len();
        let poses = PoseFile::load(&poses_path, k)?;
        let pose_of = |f: usize| poses.pose_at(f).unwrap_or_else(|| Pose::identity(k));
        let pose = ds
            .keyframes
            .first()
            .map_or_else(|| pose_of(0), |kf| pose_of(kf.frame));

        let mut out = PlayerFolder {
            dir: dir.clone(),
            mesh: ds.mesh.clone(),
            pose,
            spans: Vec::new(),
            clips: Vec::new(),
            weights: Vec::new(),
            footage_len: ds.num_frames,
            fps: manifest.fps,
            texture_size: manifest.texture_size,
            skipped: Vec::new(),
        };
        for (i, (ann, mc)) in ds.clips.iter().zip(&manifest.clips).enumerate() {
            let span = &ann.span;
            if mc.label != span.label || mc.first != span.first || mc.last != span.last {
                return Err(mismatch(
                    format!("clip {i}"),
                    format!("{} {}-{}", mc.label, mc.first, mc.last),
                    format!("{} {}-{}", span.label, span.first, span.last),
                ));
            }
            let clip_dir = dir.join("export").join(&mc.folder);
            if !clip_dir.join("clip.json").is_file() {
                return Err(missing(
                    &clip_dir,
                    "a texture clip folder (clip.json)",
                    "re-run reanimate into this folder",
                ));
            }
            let clip = TextureClip::open(&clip_dir)?;
            let m = &clip.manifest;
            if m.frames == 0 {
                out.skipped
                    .push(format!("{} ({}-{})", span.label, span.first, span.last));
                continue;
            }
            if m.width != manifest.texture_size || m.height != manifest.texture_size {
                return Err(mismatch(
                    "texture_size".into(),
                    manifest.texture_size.to_string(),
                    format!("{}x{} in {}", m.width, m.height, clip_dir.display()),
                ));
            }
            // Every frame file must be there: a missing one would stop playback mid-way.
            let present = (0..span.len())
                .take_while(|&f| clip.frame_path(f).is_file())
                .count();
            if m.frames != span.len() || present != span.len() {
                return Err(PlayerError::MissingFrames {
                    clip: i,
                    label: span.label.to_string(),
                    dir: clip_dir.clone(),
                    expected: span.len(),
                    found: present.min(m.frames),
                    first_missing: clip.frame_path(present.min(m.frames)),
                });
            }
            out.weights
                .push((span.first..=span.last).map(|f| pose_of(f).blend).collect());
            out.spans.push(span.clone());
            out.clips.push(clip);
        }
        if out.clips.is_empty() {
            return Err(PlayerError::NoClips { dir });
        }
        Ok(out)
    }
}
