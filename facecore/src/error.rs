//! The error type of `facecore`.

use std::path::PathBuf;

/// Everything that can go wrong in `facecore`: each variant says what to fix.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// A file could not be read or written.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An image file could not be decoded or encoded.
    #[error("image error on {path}: {source}")]
    Image {
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: image::ImageError,
    },
    /// A JSON file is malformed or misses fields.
    #[error(
        "JSON error in {path}: {source} (check the field names against the dataset format in docs/dataset.md)"
    )]
    Json {
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: serde_json::Error,
    },
    /// A versioned file (e.g. an export manifest) has a format or version this library does
    /// not read.
    #[error(
        "{path}: format '{found}' is not supported; this library reads '{expected}' (write the file again with this version)"
    )]
    UnsupportedVersion {
        /// The file concerned.
        path: PathBuf,
        /// The format and version found in the file.
        found: String,
        /// The format and version this library reads.
        expected: String,
    },
    /// An OBJ file is malformed.
    #[error("OBJ {path}, line {line}: {message}")]
    Obj {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// 1-based line number, 0 when the problem concerns the whole file.
        line: usize,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A mesh is not usable as given.
    #[error("invalid mesh: {message}")]
    InvalidMesh {
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A blendshape does not have the topology of the base mesh.
    #[error("blendshape '{name}' does not match the base mesh: {message}")]
    BlendshapeTopology {
        /// The blendshape's name.
        name: String,
        /// What differs.
        message: String,
    },
    /// A file in a dataset's `blendshapes/` folder that is not a blendshape target OBJ.
    #[error(
        "{path} is not a blendshape target: blendshapes/ holds only <name>.obj files (OBJ meshes with the vertices and faces of mesh.obj); move it out of the folder"
    )]
    NotBlendshapeObj {
        /// The file.
        path: PathBuf,
    },
    /// Two blendshapes of a dataset with the same name, e.g. `blendshapes/jaw.obj` beside
    /// `jaw.obj`, or a mesh given twice the same name.
    #[error(
        "blendshape name '{name}' is used twice ({path}): the jaw is jaw.obj, every other shape blendshapes/<name>.obj with a name of its own; rename one"
    )]
    BlendshapeNameClash {
        /// The name used twice.
        name: String,
        /// Where the second use is.
        path: PathBuf,
    },
    /// A mesh whose blendshapes are not in the order a dataset stores them in (so that the
    /// weights of `poses.json` read back in the same order).
    #[error(
        "the blendshapes are in the order [{found}] but a dataset stores them as [{expected}] (jaw first, then by name in byte order): reorder the mesh's blendshapes and the poses' weights"
    )]
    BlendshapeOrder {
        /// The order found, comma-separated names.
        found: String,
        /// The order a dataset reads back, comma-separated names.
        expected: String,
    },
    /// A camera or rig description is invalid.
    #[error("invalid camera '{camera}': {message}")]
    InvalidCamera {
        /// The camera's name.
        camera: String,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A pose holds non-finite numbers or the wrong number of blendshape weights.
    #[error("invalid pose: {message}")]
    InvalidPose {
        /// What is wrong.
        message: String,
    },
    /// An image, plane, mask or field has another shape (width, height, channels) than
    /// expected.
    #[error(transparent)]
    Shape(#[from] ShapeMismatch),
    /// A parameter is out of its valid range.
    #[error("invalid parameter {name}: {message}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A dataset folder is incomplete or inconsistent.
    #[error("dataset {path}: {message}")]
    Dataset {
        /// The dataset folder or file.
        path: PathBuf,
        /// What is missing or wrong.
        message: String,
    },
    /// A clip annotation or clip on disk is invalid.
    #[error("clip error: {message}")]
    Clip {
        /// What is wrong.
        message: String,
    },
    /// A size (option or image header) beyond its documented bound in [`crate::limits`].
    #[error(
        "{what}: {found} is beyond the limit {limit} (see facecore::limits); choose a smaller size"
    )]
    TooLarge {
        /// What was too large.
        what: String,
        /// The size asked for.
        found: u64,
        /// The bound.
        limit: u64,
    },
    /// The memory estimate of a job exceeds what the machine has free.
    #[error(
        "{what} needs about {needed_mib} MiB but only {available_mib} MiB are free; choose a smaller size"
    )]
    OutOfMemory {
        /// The job.
        what: String,
        /// Estimated need, MiB.
        needed_mib: u64,
        /// Free memory, MiB.
        available_mib: u64,
    },
    /// A label or camera name that would not be a safe single file-name component.
    #[error(
        "{what} '{name}' is not allowed: use 1 to {max_len} of the characters {allowed}, not starting with '.' (it names a folder)"
    )]
    UnsafeName {
        /// What the name names (`label`, `camera name`).
        what: &'static str,
        /// The name as given (escaped).
        name: String,
        /// The characters allowed.
        allowed: &'static str,
        /// The longest name allowed.
        max_len: usize,
    },
    /// An output path that would leave the output folder.
    #[error(
        "output path '{path}' is not inside the output folder {root}: use a relative path without '..'"
    )]
    OutsideOutput {
        /// The output folder.
        root: PathBuf,
        /// The path asked for.
        path: PathBuf,
    },
    /// An output folder that this tool did not create, or that is in use.
    #[error("output folder {path}: {message}")]
    OutputFolder {
        /// The folder.
        path: PathBuf,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// The `ffmpeg` or `ffprobe` program could not be started.
    #[error(
        "cannot run {program}: {source}; install ffmpeg (Debian: apt-get install ffmpeg) or set {env} to the program's path"
    )]
    FfmpegMissing {
        /// The program as it was named.
        program: PathBuf,
        /// The environment variable that overrides it.
        env: &'static str,
        /// Why it could not be started.
        #[source]
        source: std::io::Error,
    },
    /// A video ffmpeg cannot read or write: missing, corrupt, truncated, without a video
    /// stream, or an encoder that failed.
    #[error(
        "video {path}: {message} (check that the file plays, e.g. with ffplay, or encode it again)"
    )]
    VideoUnreadable {
        /// The video file.
        path: PathBuf,
        /// ffmpeg's first error line, or what went wrong.
        message: String,
    },
    /// A camera's video has another frame size than `rig.json` gives the camera.
    #[error(
        "video {path} of camera '{camera}' is {found_width}×{found_height} pixels but rig.json says {expected_width}×{expected_height}: use the video the camera was calibrated at, or calibrate at the video's size"
    )]
    VideoSize {
        /// The camera's name.
        camera: String,
        /// The video file.
        path: PathBuf,
        /// Width in `rig.json`, pixels.
        expected_width: usize,
        /// Height in `rig.json`, pixels.
        expected_height: usize,
        /// Width of the video's frames, pixels.
        found_width: usize,
        /// Height of the video's frames, pixels.
        found_height: usize,
    },
    /// A camera's video has another frame count than the dataset's other cameras.
    #[error(
        "video {path} of camera '{camera}' has {found} frames but {reference} has {expected}: cut every camera's footage to the same synchronised frames"
    )]
    VideoFrameCount {
        /// The camera's name.
        camera: String,
        /// The video file.
        path: PathBuf,
        /// The dataset's frame count.
        expected: usize,
        /// The video's frame count.
        found: usize,
        /// Where the dataset's count comes from (e.g. `camera 'cam0' (videos/cam0.mp4)`).
        reference: String,
    },
}

/// An image, plane, mask or displacement field whose shape is not the one required: the one
/// image-shape error of every crate (their error enums wrap it), so each says the same thing
/// the same way. Shapes are `(width, height, channels)`; a mask or plane has 1 channel.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{what}: expected {}, found {}: give it the expected size and channel count",
    fmt_shape(*.expected),
    fmt_shape(*.found)
)]
pub struct ShapeMismatch {
    /// Which image (e.g. `image of camera 'cam0'`, `speed map`).
    pub what: String,
    /// The required `(width, height, channels)`.
    pub expected: (usize, usize, usize),
    /// The `(width, height, channels)` given.
    pub found: (usize, usize, usize),
}

impl ShapeMismatch {
    /// The mismatch of `what`: `expected` and `found` as `(width, height, channels)`.
    #[must_use]
    pub fn new(
        what: impl Into<String>,
        expected: (usize, usize, usize),
        found: (usize, usize, usize),
    ) -> Self {
        ShapeMismatch {
            what: what.into(),
            expected,
            found,
        }
    }

    /// Checks `found` against `expected`.
    ///
    /// # Errors
    /// The mismatch when they differ.
    pub fn check(
        what: impl Into<String>,
        expected: (usize, usize, usize),
        found: (usize, usize, usize),
    ) -> std::result::Result<(), ShapeMismatch> {
        if expected == found {
            Ok(())
        } else {
            Err(ShapeMismatch::new(what, expected, found))
        }
    }
}

/// `W×H` for one channel, `W×H×C` otherwise.
fn fmt_shape((w, h, c): (usize, usize, usize)) -> String {
    if c == 1 {
        format!("{w}×{h}")
    } else {
        format!("{w}×{h}×{c}")
    }
}

/// `Result` with [`CoreError`].
pub type Result<T> = std::result::Result<T, CoreError>;

/// The error a user's callback returns (a frame reader, an output sink, a progress hook that
/// can fail): any error, boxed, so that `?` works inside the closure on whatever it calls —
/// a `CoreError`, an I/O error, another crate's error — without type annotations.
///
/// The convention of all the crates: a callback returns `Result<T, BoxError>`, and the crate's
/// error enum wraps what it returned in a `Callback { source }` variant, so the cause is kept,
/// never stringified.
///
/// ```
/// fn read(i: usize) -> Result<Vec<f32>, facecore::BoxError> {
///     let text = std::fs::read_to_string(format!("/nonexistent/{i}.txt"))?; // io::Error
///     Ok(text.split_whitespace().map(str::parse).collect::<Result<_, _>>()?) // ParseFloatError
/// }
/// assert!(read(0).is_err());
/// ```
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

impl CoreError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        CoreError::Io {
            path: path.into(),
            source,
        }
    }
}
