//! The options of a run ([`PipelineConfig`]), their checks, and the pipeline's errors.

use std::path::PathBuf;

use facecore::render::View;
use facecore::synthetic::SyntheticConfig;

/// Every way the pipeline can fail, each saying which stage and what to fix.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// Dataset, image or file errors.
    #[error(transparent)]
    Core(#[from] facecore::CoreError),
    /// Tracking errors.
    #[error("tracking: {0}")]
    Track(#[from] facetrack::TrackError),
    /// Texture building errors.
    #[error("textures: {0}")]
    Tex(#[from] facetex::TexError),
    /// Request, clip database or planning errors.
    #[error("sequence: {0}")]
    Graph(#[from] facegraph::GraphError),
    /// Transition blending errors.
    #[error("blending: {0}")]
    Blend(#[from] faceblend::BlendError),
    /// The dataset has no keyframe to start tracking from.
    #[error("{dataset}: fiducials.json with at least one keyframe is needed to start tracking")]
    NoKeyframe {
        /// The dataset folder.
        dataset: PathBuf,
    },
    /// `report.json` could not be serialised.
    #[error("report.json: {source}")]
    Report {
        /// The serialisation error.
        #[source]
        source: serde_json::Error,
    },
}

/// `Result` of the pipeline.
pub type Result<T> = std::result::Result<T, PipelineError>;

/// The virtual camera of the output renders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ViewMode {
    /// A fixed view (distance in bounding radii of the mesh).
    Fixed(View),
    /// An orbit around the head over the whole output ([`View::orbit`], ±[`ORBIT_YAW_DEG`]).
    Orbit,
}

/// The yaw amplitude of the orbit view, degrees.
pub const ORBIT_YAW_DEG: f64 = 35.0;

/// Options of a run; `Default` is the no-argument `reanimate`.
#[derive(Debug, Clone)]
pub struct PipelineConfig {
    /// Output folder.
    pub out: PathBuf,
    /// A dataset folder; `None` makes (or reuses) the synthetic actor's in `out/dataset`.
    pub dataset: Option<PathBuf>,
    /// The request in facegraph's text form.
    pub sequence: String,
    /// Texture size (square).
    pub texture_size: usize,
    /// The render view.
    pub view: ViewMode,
    /// Output frame rate (`None`: the capture's, 30 fps for the synthetic actor).
    pub fps: Option<f64>,
    /// A speed map PNG (texture size); `None`: automatic from the transition frames.
    pub speed_map: Option<PathBuf>,
    /// Render size.
    pub render_width: usize,
    /// Render size.
    pub render_height: usize,
    /// The synthetic capture made when no dataset is given.
    pub synthetic: SyntheticConfig,
    /// Hide progress bars (tests).
    pub quiet: bool,
    /// Write the animated GIF.
    pub gif: bool,
    /// Length of a transition window in seconds (`None`: the paper's 60 frames at 59 fps,
    /// about 1 s). Longer windows spread the warp and the dissolve over more frames.
    pub transition_s: Option<f64>,
    /// Bring every clip's textures to the lighting of the first clip textured, with one gain
    /// per channel ([`facetex::LightingGain`]), before they are written. A lighting change
    /// between takes is otherwise left to the transitions' cross-dissolve. Default on.
    pub normalise_lighting: bool,
    /// Refine each keyframe's fiducial fit by multi-view photo-consistency before tracking
    /// ([`facetrack::CaptureOptions::refine_keyframes`]): for hand-clicked fiducials on a rough
    /// proxy, whose fit error every tracked frame would otherwise inherit. Default off (exact
    /// fiducials, as the synthetic actor's, fit better alone).
    pub refine_keyframes: bool,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            out: PathBuf::from("out"),
            dataset: None,
            sequence: "neutral:1s smile talk:2s surprise neutral:1s".into(),
            texture_size: 512,
            view: ViewMode::Orbit,
            fps: None,
            speed_map: None,
            render_width: 480,
            render_height: 480,
            // Cameras with slightly different colour responses, as real ones have, so colour
            // matching and Poisson seams have something to do.
            synthetic: SyntheticConfig {
                camera_gains: true,
                ..SyntheticConfig::default().with_image_size(640, 360)
            },
            quiet: false,
            gif: true,
            transition_s: None,
            normalise_lighting: true,
            refine_keyframes: false,
        }
    }
}

impl PipelineConfig {
    /// The planner's configuration: the frame rate given, or the dataset's (`rig.json`), or
    /// the synthetic actor's (otherwise the planner assumes one and its report says so), and
    /// the transition window given in seconds.
    ///
    /// # Errors
    /// [`facegraph::GraphError::InvalidConfig`] for a frame rate or window out of range.
    pub fn planner(&self, dataset_fps: Option<f64>) -> Result<facegraph::PlannerConfig> {
        let synthetic_fps = self.dataset.is_none().then_some(self.synthetic.fps);
        let cfg = facegraph::PlannerConfig {
            fps: self.fps.or(dataset_fps).or(synthetic_fps),
            ..facegraph::PlannerConfig::default()
        };
        cfg.validate()?;
        Ok(match self.transition_s {
            Some(secs) => cfg.with_window_s(secs)?,
            None => cfg,
        })
    }

    /// Checks every option that does not need the capture: the texture size against
    /// [`facecore::limits`], the render size, the frame rate and transition length, the view.
    ///
    /// # Errors
    /// [`PipelineError::Core`] or [`PipelineError::Graph`] naming the bound.
    pub fn validate(&self) -> Result<()> {
        facecore::limits::check_texture_size(self.texture_size, 0, None)?;
        facecore::render::check_render_size(self.render_width, self.render_height)?;
        self.planner(None)?;
        if let ViewMode::Fixed(v) = &self.view {
            v.validate()?;
        }
        Ok(())
    }

    /// Checks the texture memory for the rig's `cameras` against the memory the machine has
    /// free ([`facecore::limits::check_texture_size`]).
    ///
    /// # Errors
    /// [`PipelineError::Core`] for the memory estimate.
    pub fn validate_for(&self, cameras: usize) -> Result<()> {
        let free = facecore::limits::available_memory_bytes();
        Ok(facecore::limits::check_texture_size(
            self.texture_size,
            cameras,
            free,
        )?)
    }
}
