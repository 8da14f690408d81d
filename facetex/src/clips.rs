//! The texture-clip path: a dataset's clips built, normalised and written to disk in one call.
//!
//! [`write_texture_clips`] (or a [`ClipWriter`] kept across calls) takes a
//! [`facecore::Dataset`], the pose of every source frame and the clips to build, and for each
//! clip runs [`TextureBuilder::build_clip`] (§4.3, eq. 15–20) streaming frame by frame: each
//! finished texture is scored against the ground truth if one is given
//! ([`crate::score::psnr_seen`] over the texels some camera sees, before any lighting gain, so
//! against the truth under the clip's own light), brought to the reference lighting
//! ([`crate::lighting`], on by default: the reference is the first textured frame, each clip's
//! gain is fitted on its first frame and applied to all its frames) and appended to the clip's
//! [`facecore::TextureClip`] folder `<out>/<index:02>_<label>`. Nothing of a clip but the
//! current frame is held in memory.
//!
//! Clips not selected get an empty folder, so that the clip indices of a
//! [`facecore::Schedule`] still name the right folders. A still texture in the dataset fills
//! the texels no camera sees, resized (bilinear) to the texture size when it has another.
//!
//! Everything that can be checked before the long work is (the clip frames have poses, every
//! label makes a folder name, the texture size), so bad input leaves no clip half written.

use std::path::{Component, Path, PathBuf};

use facecore::image::BitDepth;
use facecore::{BoxError, ClipSpan, Dataset, Image, Pose, TextureClip};
use ndarray::Array2;

use crate::error::{Result, TexError};
use crate::fill::seen_mask;
use crate::lighting::{LightingConfig, LightingGain};
use crate::pipeline::{ClipReport, FrameOutput, Stage, TextureBuilder, TextureConfig};
use crate::score::{PsnrMean, mean_abs_change, psnr_seen, quantise};

/// Settings of the texture-clip path.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipsConfig {
    /// The texture builder's settings (labelling, colour, Poisson).
    pub texture: TextureConfig,
    /// Bring every clip to the lighting of the first textured frame with one gain per channel
    /// ([`LightingGain`]) before it is written. Default `true`: a lighting change between takes
    /// is otherwise left to the transitions' cross-dissolve (paper §6 lists it as a limitation).
    pub normalise_lighting: bool,
    /// The gain fit.
    pub lighting: LightingConfig,
    /// Bits per channel of the written frames. Default 8.
    pub bit_depth: BitDepth,
}

impl Default for ClipsConfig {
    fn default() -> Self {
        ClipsConfig {
            texture: TextureConfig::default(),
            normalise_lighting: true,
            lighting: LightingConfig::default(),
            bit_depth: BitDepth::Eight,
        }
    }
}

/// What to build: the clips, which of them, the poses and where.
#[derive(Debug, Clone, Copy)]
pub struct ClipsJob<'a> {
    /// The pose of every source frame (index = frame number); frames outside the clips built
    /// are not read.
    pub poses: &'a [Pose],
    /// The clips in order: clip `i` is written to `<out_dir>/<i:02>_<label>`.
    pub spans: &'a [ClipSpan],
    /// Which clips to build (one flag per span); `None` builds all. The others get an empty
    /// clip folder.
    pub build: Option<&'a [bool]>,
    /// The folder the clip folders go in (created when missing).
    pub out_dir: &'a Path,
}

impl ClipsJob<'_> {
    /// Whether clip `i` is built.
    #[must_use]
    pub fn builds(&self, i: usize) -> bool {
        self.build
            .is_none_or(|b| b.get(i).copied().unwrap_or(false))
    }

    /// Source frames the job textures (each is read twice, once per pass).
    #[must_use]
    pub fn frames(&self) -> usize {
        self.spans
            .iter()
            .enumerate()
            .filter(|&(i, _)| self.builds(i))
            .map(|(_, s)| s.len())
            .sum()
    }
}

/// The folder of clip `index` labelled `label` under `out_dir`: `<out_dir>/<index:02>_<label>`.
///
/// # Errors
/// [`TexError::ClipFolder`] when the label is not a plain file name (it holds a path
/// separator, or is `.` / `..`).
pub fn clip_dir(out_dir: &Path, index: usize, label: &facecore::Label) -> Result<PathBuf> {
    let name = format!("{index:02}_{label}");
    let plain = {
        let mut parts = Path::new(&name).components();
        matches!(parts.next(), Some(Component::Normal(_))) && parts.next().is_none()
    };
    if !plain || label.as_str().contains(['/', '\\', '\0']) {
        return Err(TexError::ClipFolder {
            index,
            label: label.to_string(),
            message: "the label names the clip's folder: use one without '/', '\\' or NUL".into(),
        });
    }
    Ok(out_dir.join(name))
}

/// The figures of one clip built by the clip path.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipScores {
    /// The builder's report: seam jumps, labelling energy and flicker, timings.
    pub build: ClipReport,
    /// The gain that brought the clip to the reference lighting (identity for the reference
    /// clip and without [`ClipsConfig::normalise_lighting`]).
    pub lighting: LightingGain,
    /// PSNR against the ground truth over the texels some camera sees, before the gain (empty
    /// without a truth).
    pub psnr: PsnrMean,
    /// Largest mean per-frame change between consecutive frames as written (after the gain,
    /// quantised to [`ClipsConfig::bit_depth`]) over the texels inside the charts
    /// ([`crate::score::mean_abs_change`]); 0 for a clip of one frame.
    pub max_frame_change: f64,
}

/// One clip folder the clip path wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenClip {
    /// The clip's index in [`ClipsJob::spans`].
    pub index: usize,
    /// The clip on disk (empty when it was not built).
    pub clip: TextureClip,
    /// Its figures, `None` when it was not built.
    pub scores: Option<ClipScores>,
}

/// The figures of a whole [`ClipsJob`]: one [`WrittenClip`] per span, in order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ClipsReport {
    /// Every clip, built or not, in span order.
    pub clips: Vec<WrittenClip>,
}

/// Means over the clips built (each clip counts once, whatever its length). Serialises as a
/// run's report section (`None` and non-finite figures as `null`).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct ClipsSummary {
    /// Clips built.
    pub clips: usize,
    /// Texture frames written.
    pub frames: usize,
    /// Mean PSNR over every scored frame of every clip, dB (`None` without a truth).
    pub psnr_db: Option<f64>,
    /// Mean over clips of [`ClipReport::seam_jump_raw`] (raw mosaic).
    pub seam_jump_raw: f64,
    /// Mean over clips of [`ClipReport::seam_jump_before`] (colour matched, before Poisson).
    pub seam_jump_before: f64,
    /// Mean over clips of [`ClipReport::seam_jump_after`] (final texture).
    pub seam_jump_after: f64,
    /// `seam_jump_raw / seam_jump_after` (infinite when nothing is left).
    pub seam_reduction: f64,
    /// Mean over clips of the label flicker (fraction of triangles changing camera per frame).
    pub label_flicker: f64,
    /// Labelling energy (eq. 15) summed over the clips.
    pub energy: f64,
    /// Per span, the lighting gain of each channel (1 for clips not built).
    pub lighting_gains: Vec<Vec<f32>>,
    /// Largest [`ClipScores::max_frame_change`] of any clip.
    pub max_frame_change: f64,
}

impl ClipsReport {
    /// The clips built, with their figures.
    pub fn built(&self) -> impl Iterator<Item = (&WrittenClip, &ClipScores)> {
        self.clips
            .iter()
            .filter_map(|c| c.scores.as_ref().map(|s| (c, s)))
    }

    /// The clips on disk, in span order (for a player reading them back).
    #[must_use]
    pub fn texture_clips(&self) -> Vec<TextureClip> {
        self.clips.iter().map(|c| c.clip.clone()).collect()
    }

    /// Means over the clips built.
    #[must_use]
    pub fn summary(&self) -> ClipsSummary {
        let mut s = ClipsSummary::default();
        let mut psnr = PsnrMean::default();
        for (_, c) in self.built() {
            s.clips += 1;
            s.frames += c.build.frames;
            psnr.merge(&c.psnr);
            s.seam_jump_raw += c.build.seam_jump_raw;
            s.seam_jump_before += c.build.seam_jump_before;
            s.seam_jump_after += c.build.seam_jump_after;
            s.label_flicker += c.build.labelling.label_flicker;
            s.energy += c.build.labelling.energy;
            s.max_frame_change = s.max_frame_change.max(c.max_frame_change);
        }
        let n = s.clips.max(1) as f64;
        s.seam_jump_raw /= n;
        s.seam_jump_before /= n;
        s.seam_jump_after /= n;
        s.label_flicker /= n;
        s.seam_reduction = if s.seam_jump_after > 0.0 {
            s.seam_jump_raw / s.seam_jump_after
        } else {
            f64::INFINITY
        };
        s.psnr_db = psnr.mean();
        s.lighting_gains = self
            .clips
            .iter()
            .map(|c| {
                c.scores
                    .as_ref()
                    .map_or_else(|| vec![1.0; 3], |s| s.lighting.gains().to_vec())
            })
            .collect();
        s
    }
}

/// What [`ClipWriter::write_clips`] tells its observer, in order.
#[derive(Debug)]
pub enum ClipEvent<'a> {
    /// Pass 1 (labelling) read frame `frame` of clip `clip`.
    Labelled {
        /// The clip's index in [`ClipsJob::spans`].
        clip: usize,
        /// The frame within the clip.
        frame: usize,
    },
    /// Pass 2 textured a frame and wrote it. `output.texture` is the texture before the
    /// lighting gain; its labels, layers and masks are there (e.g. for a label picture).
    Written {
        /// The clip's index in [`ClipsJob::spans`].
        clip: usize,
        /// The frame as the builder finished it.
        output: &'a FrameOutput<'a>,
    },
}

/// The ground truth of a frame: `truth(source_frame, texture_size)` returns the true texture
/// (`size × size × 3`).
pub type TruthFn<'a> = dyn FnMut(usize, usize) -> std::result::Result<Image, BoxError> + 'a;

/// Builds and writes texture clips of one dataset (see the [module docs](self)).
#[derive(Debug)]
pub struct ClipWriter<'d> {
    dataset: &'d Dataset,
    builder: TextureBuilder,
    cfg: ClipsConfig,
    /// Texels inside the charts (for the per-frame change).
    inside: Array2<bool>,
    /// The lighting reference: the first textured frame and its seen texels.
    reference: Option<(Image, Array2<bool>)>,
}

impl<'d> ClipWriter<'d> {
    /// Prepares texturing `dataset` into `texture_size²` textures: the builder (texel map,
    /// Poisson factorisation) and the dataset's still texture, resized when needed.
    ///
    /// # Errors
    /// [`TextureBuilder::new`]'s errors; the still texture's read errors.
    pub fn new(dataset: &'d Dataset, texture_size: usize, cfg: ClipsConfig) -> Result<Self> {
        cfg.lighting.validate()?;
        let mut builder = TextureBuilder::new(
            &dataset.mesh,
            &dataset.rig,
            texture_size,
            cfg.texture.clone(),
        )?;
        if let Some(still) = dataset.still_texture()? {
            let still = if still.dim().0 == texture_size && still.dim().1 == texture_size {
                still
            } else {
                facecore::image::resize_bilinear(&still.view(), texture_size, texture_size)?
            };
            builder.set_still_texture(still)?;
        }
        let inside = builder.texel_map().valid_mask();
        Ok(ClipWriter {
            dataset,
            builder,
            cfg,
            inside,
            reference: None,
        })
    }

    /// The texture builder (its texel map, size and settings).
    #[must_use]
    pub fn builder(&self) -> &TextureBuilder {
        &self.builder
    }

    /// Forgets the lighting reference: the next frame textured becomes it.
    pub fn reset_lighting(&mut self) {
        self.reference = None;
    }

    /// Builds and writes the clips of `job` (see the [module docs](self)). `truth`, when given,
    /// scores every frame; `observe` hears of every frame of both passes ([`ClipEvent`]: twice
    /// per frame in all, for a progress bar).
    ///
    /// # Errors
    /// Before anything is written: [`TexError::InvalidParameter`] when `job.build` is not one
    /// flag per span, [`TexError::ClipFrames`] when a clip to build has frames without a pose,
    /// [`TexError::ClipFolder`] for a label that is no folder name. Then the builder's errors,
    /// reading and writing errors ([`TexError::Core`]), [`TexError::Callback`] with what
    /// `truth` returned, the score's shape errors for a truth of the wrong size, and the
    /// lighting fit's ([`TexError::TooFewTexels`] when a clip's first frame shares too few
    /// seen texels with the reference).
    pub fn write_clips(
        &mut self,
        job: &ClipsJob<'_>,
        mut truth: Option<&mut TruthFn<'_>>,
        mut observe: impl FnMut(ClipEvent<'_>),
    ) -> Result<ClipsReport> {
        let dirs = self.check(job)?;
        let size = self.builder.texture_size();
        std::fs::create_dir_all(job.out_dir)?;
        let mut report = ClipsReport::default();
        for (index, (span, dir)) in job.spans.iter().zip(dirs).enumerate() {
            let mut clip = TextureClip::create(&dir, span, size, size)?;
            if !job.builds(index) {
                // Finished empty: the schedule's indices still name its folder.
                clip.finish()?;
                report.clips.push(WrittenClip {
                    index,
                    clip,
                    scores: None,
                });
                continue;
            }
            let scores = self.write_clip(job, index, &mut clip, &mut truth, &mut observe)?;
            // Marked complete last: an interrupted run never leaves a clip that looks whole.
            clip.finish()?;
            report.clips.push(WrittenClip {
                index,
                clip,
                scores: Some(scores),
            });
        }
        Ok(report)
    }

    /// The checks of [`ClipWriter::write_clips`] made before anything is written; the clip
    /// folders.
    fn check(&self, job: &ClipsJob<'_>) -> Result<Vec<PathBuf>> {
        match job.build {
            Some(b) if b.len() != job.spans.len() => {
                return Err(TexError::InvalidParameter {
                    name: "build",
                    message: format!(
                        "{} flags for {} clips: give one flag per clip, or None to build all",
                        b.len(),
                        job.spans.len()
                    ),
                });
            }
            _ => {}
        }
        job.spans
            .iter()
            .enumerate()
            .map(|(index, span)| {
                if job.builds(index) && span.last >= job.poses.len() {
                    return Err(TexError::ClipFrames {
                        index,
                        label: span.label.to_string(),
                        first: span.first,
                        last: span.last,
                        poses: job.poses.len(),
                    });
                }
                clip_dir(job.out_dir, index, &span.label)
            })
            .collect()
    }

    /// Builds one clip into `clip`, frame by frame.
    fn write_clip(
        &mut self,
        job: &ClipsJob<'_>,
        index: usize,
        clip: &mut TextureClip,
        truth: &mut Option<&mut TruthFn<'_>>,
        observe: &mut impl FnMut(ClipEvent<'_>),
    ) -> Result<ClipScores> {
        let span = &job.spans[index];
        // Both passes' callbacks tell the observer; they never run at the same time.
        let observe = std::cell::RefCell::new(observe);
        let size = self.builder.texture_size();
        let ds = self.dataset;
        let cfg = &self.cfg;
        let inside = &self.inside;
        let reference = &mut self.reference;
        let mut gain: Option<LightingGain> = None;
        let mut psnr = PsnrMean::default();
        let mut max_change = 0.0f64;
        let mut previous: Option<Image> = None;
        // The emit callback's own errors, returned as they are (not boxed as a callback's).
        let mut failure: Option<TexError> = None;
        let mut emit = |out: FrameOutput<'_>| -> Result<()> {
            let seen = seen_mask(out.valid, out.texel_labels)?;
            if let Some(t) = truth.as_deref_mut() {
                let want = t(span.first + out.frame, size)
                    .map_err(|source| TexError::Callback { source })?;
                psnr.add(psnr_seen(out.texture, &want, &seen)?);
            }
            let g = match (&gain, reference.as_ref()) {
                (Some(g), _) => g.clone(),
                _ if !cfg.normalise_lighting => LightingGain::identity(out.texture.dim().2),
                (None, None) => {
                    *reference = Some((out.texture.clone(), seen));
                    LightingGain::identity(out.texture.dim().2)
                }
                (None, Some((r, rm))) => {
                    LightingGain::estimate(r, rm, out.texture, &seen, &cfg.lighting)?
                }
            };
            let mut written = out.texture.clone();
            g.apply_in_place(&mut written);
            gain = Some(g);
            clip.push_frame(&written, cfg.bit_depth)?;
            written.mapv_inplace(|v| quantise(v, cfg.bit_depth));
            if let Some(p) = &previous {
                max_change = max_change.max(mean_abs_change(&written, p, inside)?);
            }
            previous = Some(written);
            (*observe.borrow_mut())(ClipEvent::Written {
                clip: index,
                output: &out,
            });
            Ok(())
        };
        let poses = &job.poses[span.first..=span.last];
        let built = self.builder.build_clip(
            poses,
            |i| Ok(ds.read_frame(span.first + i)?),
            |out| {
                emit(out).map_err(|e| {
                    failure = Some(e);
                    BoxError::from("texture clip path: see the error returned")
                })
            },
            |stage, frame| {
                if stage == Stage::Labelling {
                    (*observe.borrow_mut())(ClipEvent::Labelled { clip: index, frame });
                }
            },
        );
        if let Some(e) = failure {
            return Err(e);
        }
        Ok(ClipScores {
            build: built?,
            lighting: gain.unwrap_or_else(|| LightingGain::identity(3)),
            psnr,
            max_frame_change: max_change,
        })
    }
}

/// Builds and writes the texture clips of `job` from `dataset` into `texture_size²` textures:
/// [`ClipWriter::new`] then [`ClipWriter::write_clips`].
///
/// # Errors
/// Those of [`ClipWriter::new`] and [`ClipWriter::write_clips`].
pub fn write_texture_clips(
    dataset: &Dataset,
    texture_size: usize,
    cfg: ClipsConfig,
    job: &ClipsJob<'_>,
    truth: Option<&mut TruthFn<'_>>,
    observe: impl FnMut(ClipEvent<'_>),
) -> Result<ClipsReport> {
    ClipWriter::new(dataset, texture_size, cfg)?.write_clips(job, truth, observe)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_folders_are_named_from_plain_labels() {
        let out = Path::new("/tmp/x");
        let l = facecore::Label::new("smile").expect("label");
        assert_eq!(
            clip_dir(out, 3, &l).expect("dir"),
            Path::new("/tmp/x/03_smile")
        );
        // A label that would leave the folder is refused where labels are made (a safe folder
        // name), so `clip_dir` never sees one.
        for bad in ["a/b", "..\\x", ".."] {
            assert!(facecore::Label::new(bad).is_err(), "{bad}");
        }
    }
}
