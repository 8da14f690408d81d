//! The error type of `facetex`.

/// Everything that can go wrong in `facetex`: each variant says what to fix.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum TexError {
    /// An error from `facecore` (I/O, images, meshes, cameras).
    #[error(transparent)]
    Core(#[from] facecore::CoreError),
    /// A parameter is out of its valid range.
    #[error("invalid parameter {name}: {message}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// The number of images of a frame differs from the number of cameras.
    #[error(
        "{found} images given for a rig of {expected} cameras: give one image per camera, in rig order"
    )]
    ImageCount {
        /// Number of cameras.
        expected: usize,
        /// Number of images given.
        found: usize,
    },
    /// The number of poses differs from the number of frames.
    #[error("{found} poses given for {expected} frames: give one pose per frame")]
    PoseCount {
        /// Number of frames.
        expected: usize,
        /// Number of poses given.
        found: usize,
    },
    /// No camera sees any triangle at a frame's pose (e.g. the head is behind every camera).
    #[error(
        "frame {frame}: no camera sees any triangle of the mesh at this pose (is the head behind the cameras, or the pose in another unit or convention?)"
    )]
    HeadNotVisible {
        /// The frame (index within the clip).
        frame: usize,
    },
    /// The per-camera inputs of a texture stage disagree in number.
    #[error(
        "{layers} texture layers but {masks} validity masks: give one layer and one mask per camera"
    )]
    LayerCount {
        /// Number of layers.
        layers: usize,
        /// Number of masks.
        masks: usize,
    },
    /// A texture-space image or validity mask has the wrong shape (width, height, channels;
    /// a mask has 1 channel).
    #[error(transparent)]
    Shape(#[from] facecore::ShapeMismatch),
    /// The per-texel label image has the wrong length.
    #[error(
        "label image has {found} texels, the texture has {expected}: give one label per texel, row-major"
    )]
    LabelsLength {
        /// Number of texels.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// A texel names a camera that has no layer.
    #[error(
        "texel {texel} has label {label}, but there are {cameras} layers (use u16::MAX for no camera)"
    )]
    LabelOutOfRange {
        /// Row-major texel index.
        texel: usize,
        /// The offending label.
        label: u16,
        /// Number of layers.
        cameras: usize,
    },
    /// The texel map does not belong to the mesh.
    #[error(
        "texel map names triangle {triangle}, the mesh has {triangles}: build the map from this mesh"
    )]
    TexelMapMismatch {
        /// Triangle named by the map.
        triangle: u32,
        /// Number of triangles of the mesh.
        triangles: usize,
    },
    /// The sparse Cholesky factorisation of the seam system failed (out of memory, or the
    /// matrix is not positive definite because `epsilon` is not positive).
    #[error("factorising the {unknowns}-unknown seam system failed: {message}")]
    Factorisation {
        /// Number of unknowns.
        unknowns: usize,
        /// What the factoriser reported (its error type is kept out of our public API).
        message: String,
    },
    /// A triangle's label names a camera that does not see it at the frame's pose.
    #[error(
        "triangle {triangle} is labelled with camera {label}, which does not see it at this pose: label it with a camera that sees it (or u16::MAX)"
    )]
    InfeasibleTriangleLabel {
        /// The triangle.
        triangle: usize,
        /// The infeasible label.
        label: u16,
    },
    /// A caller's callback (a frame source, a frame sink, a ground-truth source) returned an
    /// error; it is kept whole as the source.
    #[error("a callback failed: {source}")]
    Callback {
        /// What the callback returned.
        source: facecore::BoxError,
    },
    /// Too few texels to fit or score something.
    #[error(
        "{what}: {valid} texels, at least {required} are needed (do the masks overlap? is the texture large enough?)"
    )]
    TooFewTexels {
        /// What was being fitted.
        what: &'static str,
        /// Texels available.
        valid: usize,
        /// Texels needed.
        required: usize,
    },
    /// A clip cannot be given a folder of its own under the output directory.
    #[error("clip {index} ('{label}'): {message}")]
    ClipFolder {
        /// The clip's index.
        index: usize,
        /// Its label.
        label: String,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A clip names source frames that have no pose.
    #[error(
        "clip {index} ('{label}') covers frames {first}–{last}, but poses are given for {poses} frames: give one pose per source frame"
    )]
    ClipFrames {
        /// The clip's index.
        index: usize,
        /// Its label.
        label: String,
        /// First source frame.
        first: usize,
        /// Last source frame.
        last: usize,
        /// Poses given.
        poses: usize,
    },
    /// Reading a file or stream failed.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// An MRF was given zero labels; give at least one.
    #[error("MRF has no labels: num_labels must be at least 1")]
    MrfNoLabels,
    /// More labels than a `u16` label can name.
    #[error("MRF has {found} labels, at most {max} are supported")]
    MrfTooManyLabels {
        /// Largest supported number of labels.
        max: usize,
        /// Number given.
        found: usize,
    },
    /// More nodes than `u32` indices can name.
    #[error("MRF has {found} nodes, at most {max} are supported")]
    MrfTooManyNodes {
        /// Largest supported number of nodes.
        max: usize,
        /// Number given.
        found: usize,
    },
    /// The unary table is not `num_nodes × num_labels` long.
    #[error("MRF unary costs: expected num_nodes × num_labels = {expected} values, found {found}")]
    MrfUnarySize {
        /// `num_nodes · num_labels`.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// A unary cost is NaN or −∞ (use `f64::INFINITY` for an infeasible label).
    #[error(
        "MRF unary cost of node {node}, label {label} is {value}: use a finite cost, or +inf for an infeasible label"
    )]
    MrfInvalidUnary {
        /// Node.
        node: usize,
        /// Label.
        label: usize,
        /// The offending value.
        value: f64,
    },
    /// Every label of a node is infeasible (`+∞`), so no labelling exists.
    #[error("MRF node {node} has no feasible label: give at least one label a finite cost")]
    MrfNoFeasibleLabel {
        /// Node.
        node: usize,
    },
    /// An edge names a node that does not exist.
    #[error("MRF edge {edge} names node {node}, but there are only {num_nodes} nodes")]
    MrfEdgeOutOfRange {
        /// Index of the edge.
        edge: usize,
        /// The offending node index.
        node: usize,
        /// Number of nodes.
        num_nodes: usize,
    },
    /// An edge joins a node to itself; drop it (a Potts self-loop costs nothing).
    #[error("MRF edge {edge} joins node {node} to itself: remove it")]
    MrfSelfLoop {
        /// Index of the edge.
        edge: usize,
        /// The node.
        node: usize,
    },
    /// An edge weight is negative, NaN or infinite.
    #[error("MRF edge {edge} has weight {weight}: weights must be finite and non-negative")]
    MrfInvalidWeight {
        /// Index of the edge.
        edge: usize,
        /// The offending weight.
        weight: f64,
    },
    /// A labelling has the wrong length.
    #[error("labelling has {found} labels, the MRF has {expected} nodes")]
    MrfLabelsLength {
        /// Number of nodes.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// A labelling uses a label that does not exist.
    #[error("label {label} of node {node} is out of range: the MRF has {num_labels} labels")]
    MrfLabelOutOfRange {
        /// Node.
        node: usize,
        /// The offending label.
        label: usize,
        /// Number of labels.
        num_labels: usize,
    },
    /// A labelling gives a node an infeasible (`+∞`) label.
    #[error("label {label} is infeasible for node {node}: choose a label with a finite cost")]
    MrfInfeasibleLabel {
        /// Node.
        node: usize,
        /// The infeasible label.
        label: usize,
    },
    /// The MRF text is malformed.
    #[error("MRF text, line {line}: {message}")]
    MrfParse {
        /// 1-based line number (0 before the first line).
        line: usize,
        /// What was expected and found.
        message: String,
    },
}

/// `Result` with [`TexError`].
pub type Result<T> = std::result::Result<T, TexError>;

impl TexError {
    /// A texture-space image `what` of shape `found` where `expected` is needed (both
    /// `[rows, columns, channels]`).
    pub(crate) fn layer_shape(
        what: impl Into<String>,
        expected: [usize; 3],
        found: [usize; 3],
    ) -> Self {
        TexError::Shape(facecore::ShapeMismatch::new(
            what,
            (expected[1], expected[0], expected[2]),
            (found[1], found[0], found[2]),
        ))
    }

    /// The validity mask of camera `camera` of shape `found` where `expected` is needed (both
    /// `[rows, columns]`).
    pub(crate) fn mask_shape(camera: usize, expected: [usize; 2], found: [usize; 2]) -> Self {
        Self::named_mask_shape(format!("validity mask {camera}"), expected, found)
    }

    /// The mask `what` of shape `found` where `expected` is needed (both `[rows, columns]`).
    pub(crate) fn named_mask_shape(
        what: impl Into<String>,
        expected: [usize; 2],
        found: [usize; 2],
    ) -> Self {
        TexError::Shape(facecore::ShapeMismatch::new(
            what,
            (expected[1], expected[0], 1),
            (found[1], found[0], 1),
        ))
    }
}
