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
