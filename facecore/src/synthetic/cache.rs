//! The synthetic capture as a cache kept between runs: made once, reused while its
//! configuration is the same, and never written over a folder that is not one of ours.

use std::path::Path;

use super::SyntheticActor;
use crate::dataset::Dataset;
use crate::error::Result;
use crate::image::write_atomic;
use crate::output::{OutputDir, write_staged};

/// The tool name in the marker ([`OutputDir`]) of a synthetic capture folder.
pub const SYNTHETIC_TOOL: &str = "synthetic_capture";

/// The file in a synthetic capture folder that records the configuration it was made with.
pub const CONFIG_STAMP: &str = "synthetic.json";

impl SyntheticActor {
    /// Opens the capture of this actor in `dir`, writing it first
    /// ([`SyntheticActor::write_dataset`], still texture of `still_size²` texels) unless `dir`
    /// already holds a complete capture of ours whose [`CONFIG_STAMP`] records this very
    /// configuration. The capture is staged and renamed into place ([`write_staged`]), so a
    /// folder this tool did not write is never overwritten and an interrupted capture never
    /// looks complete. `progress(done, total)` is called after each frame written.
    ///
    /// # Errors
    /// [`crate::CoreError::OutputFolder`] for a folder that is not a synthetic capture of ours;
    /// I/O errors; the dataset's own errors on opening.
    pub fn ensure_dataset(
        &self,
        dir: impl AsRef<Path>,
        still_size: usize,
        progress: impl FnMut(usize, usize),
    ) -> Result<Dataset> {
        let dir = dir.as_ref();
        let stamp = format!("{:?}", self.config);
        if OutputDir::is_complete(dir, SYNTHETIC_TOOL)
            && std::fs::read_to_string(dir.join(CONFIG_STAMP))
                .ok()
                .as_deref()
                == Some(stamp.as_str())
            && let Ok(ds) = Dataset::open(dir)
        {
            return Ok(ds);
        }
        write_staged(dir, SYNTHETIC_TOOL, |staging| {
            self.write_dataset(staging, still_size, progress)?;
            write_atomic(staging.join(CONFIG_STAMP), stamp.as_bytes())
        })?;
        Dataset::open(dir)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::SyntheticConfig;

    /// Made once and reused while the configuration is the same; remade when it changes;
    /// a folder that is not ours is refused and left as it was.
    #[test]
    fn a_capture_is_reused_only_for_the_same_configuration()
    -> std::result::Result<(), Box<dyn std::error::Error>> {
        let tmp = tempfile::tempdir()?;
        let dir = tmp.path().join("capture");
        let config = SyntheticConfig::small().with_frames_per_clip(2);
        let actor = SyntheticActor::new(config.clone())?;
        let mut written = 0;
        let ds = actor.ensure_dataset(&dir, 32, |_, _| written += 1)?;
        assert_eq!(written, actor.num_frames());
        assert_eq!(ds.num_frames, actor.num_frames());
        let mut again = 0;
        actor.ensure_dataset(&dir, 32, |_, _| again += 1)?;
        assert_eq!(again, 0, "the same configuration is reused");
        let brow = SyntheticActor::new(config.clone().with_brow_blendshape(true))?;
        let mut brow_frames = 0;
        let ds = brow.ensure_dataset(&dir, 32, |_, _| brow_frames += 1)?;
        assert_eq!(
            brow_frames,
            brow.num_frames(),
            "a second blendshape is remade"
        );
        assert_eq!(ds.mesh.blendshapes.len(), 2);
        let other = SyntheticActor::new(SyntheticConfig {
            seed: config.seed + 1,
            ..config
        })?;
        let mut remade = 0;
        other.ensure_dataset(&dir, 32, |_, _| remade += 1)?;
        assert_eq!(
            remade,
            other.num_frames(),
            "another configuration is remade"
        );

        let foreign = tmp.path().join("mine");
        std::fs::create_dir(&foreign)?;
        std::fs::write(foreign.join("notes.txt"), "keep me")?;
        assert!(actor.ensure_dataset(&foreign, 32, |_, _| {}).is_err());
        assert_eq!(
            std::fs::read_to_string(foreign.join("notes.txt"))?,
            "keep me"
        );
        Ok(())
    }
}
