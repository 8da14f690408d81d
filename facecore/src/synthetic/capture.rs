//! Writing the synthetic actor as a capture dataset on disk (the format of
//! [`crate::dataset`]), the folder a user would bring from their own rig.

use std::path::Path;

use super::SyntheticActor;
use crate::clip::frame_file_name;
use crate::dataset::{DatasetWriter, FrameStorage};
use crate::error::{CoreError, Result};
use crate::image::{BitDepth, save_png};
use crate::pose::PoseFile;

impl SyntheticActor {
    /// Writes the whole capture to `dir`: mesh, jaw blendshape, rig (with the frame rate), clips, every camera's
    /// frames (8-bit PNG), the keyframe fiducials of frame 0, the ground-truth poses and a still
    /// texture of `still_size²` texels. The mesh and fiducials are those of
    /// [`SyntheticActor::dataset_head`]: with a proxy, the true head goes to `truth/`. `progress(done, total)` is called after each frame.
    ///
    /// The frames are rendered and written one at a time, so memory does not grow with the
    /// length of the capture.
    ///
    /// # Errors
    /// Any I/O error from [`DatasetWriter`]; `dir` is created if missing.
    pub fn write_dataset(
        &self,
        dir: impl AsRef<Path>,
        still_size: usize,
        progress: impl FnMut(usize, usize),
    ) -> Result<()> {
        self.write_dataset_as(dir, still_size, &FrameStorage::default(), progress)
    }

    /// As [`SyntheticActor::write_dataset`], with the frames stored as `frames` says (PNG
    /// files or one video per camera).
    ///
    /// # Errors
    /// As [`SyntheticActor::write_dataset`]; the video errors of
    /// [`DatasetWriter::frame_sink`].
    pub fn write_dataset_as(
        &self,
        dir: impl AsRef<Path>,
        still_size: usize,
        frames: &FrameStorage,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<()> {
        let given = self.dataset_head(0)?;
        let writer = DatasetWriter::create_with_fps(
            dir.as_ref(),
            &given.mesh,
            &self.rig,
            &self.clips,
            Some(self.config.fps),
        )?;
        writer.write_fiducials(&[given.keyframe])?;
        if given.proxy.is_some() {
            writer.write_truth_mesh(&self.mesh)?;
        }
        let n = self.num_frames();
        let poses: Vec<_> = (0..n).map(|f| self.pose(f)).collect();
        writer.write_ground_truth(&PoseFile::from_poses(poses.iter().enumerate()))?;
        writer.write_still_texture(&self.still_texture(still_size))?;
        let mut sink = writer.frame_sink(frames)?;
        for f in 0..n {
            sink.write_frame(&self.render(f))?;
            progress(f + 1, n);
        }
        sink.finish()
    }

    /// Writes the true texture of every frame ([`SyntheticActor::texture`], `size²` texels) as
    /// `dir/`[`TRUE_TEXTURES_DIR`]`/NNNNNN.png`, the folder `build_textures` scores its
    /// textures against. `progress(done, total)` is called after each frame.
    ///
    /// # Errors
    /// I/O errors.
    pub fn write_true_textures(
        &self,
        dir: impl AsRef<Path>,
        size: usize,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<()> {
        let out = dir.as_ref().join(TRUE_TEXTURES_DIR);
        std::fs::create_dir_all(&out).map_err(|e| CoreError::io(&out, e))?;
        let n = self.num_frames();
        for f in 0..n {
            save_png(
                out.join(frame_file_name(f)),
                &self.texture(f, size),
                BitDepth::Eight,
            )?;
            progress(f + 1, n);
        }
        Ok(())
    }
}

/// The folder of a synthetic capture with the true texture of every frame
/// ([`SyntheticActor::write_true_textures`]).
pub const TRUE_TEXTURES_DIR: &str = "true_textures";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use crate::synthetic::SyntheticConfig;

    /// What is written reads back as the same rig, clips, truth and frames.
    #[test]
    fn written_dataset_reads_back() -> std::result::Result<(), Box<dyn std::error::Error>> {
        let actor = SyntheticActor::new(SyntheticConfig::small().with_frames_per_clip(2))?;
        let tmp = tempfile::tempdir()?;
        let dir = tmp.path().join("capture");
        let mut calls = Vec::new();
        actor.write_dataset(&dir, 64, |d, n| calls.push((d, n)))?;
        let n = actor.num_frames();
        assert_eq!(calls.last(), Some(&(n, n)));
        assert_eq!(calls.len(), n);
        let ds = Dataset::open(&dir)?;
        assert_eq!(ds.rig.cameras.len(), actor.rig.cameras.len());
        assert_eq!(ds.fps, Some(actor.config.fps));
        assert_eq!(ds.spans(), actor.clips);
        let truth = ds.ground_truth()?.map(|p| p.frames.len());
        assert_eq!(truth, Some(n));
        assert_eq!(ds.num_frames, n);
        assert_eq!(ds.keyframes.len(), 1);
        let frame = ds.read_frame(n - 1)?;
        let expect = actor.render(n - 1);
        // 8-bit quantisation is the only difference.
        let max = frame[0]
            .iter()
            .zip(expect[0].iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(max <= 0.5 / 255.0 + 1e-6, "max difference {max}");
        Ok(())
    }
}
