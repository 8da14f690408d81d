//! Expression labels, clip annotations and texture clips stored as image sequences.
//!
//! A [`ClipSpan`] names a stretch of source frames (`first..=last`, inclusive) with a [`Label`];
//! `clips.txt` holds one `label first last` line per clip (`#` starts a comment). A
//! [`TextureClip`] is the dynamic texture of one span, stored on disk as `000000.png`,
//! `000001.png`, … beside a `clip.json` manifest and read back frame by frame, so no stage ever
//! holds a whole clip in memory.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result, ShapeMismatch};
use crate::image::{BitDepth, Image, load_image_sized, save_png, shape, write_atomic};

/// An expression label (`neutral`, `smile`, `talk`, …). Labels name folders on disk, so they
/// are held to a safe set: 1 to 64 of `A–Z a–z 0–9 _ - .`, not starting with `.` (see
/// [`crate::output::check_safe_name`]).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Label(String);

impl Label {
    /// Validates and wraps a label.
    ///
    /// # Errors
    /// [`CoreError::UnsafeName`] when it is empty, too long, starts with `.` or holds a
    /// character outside the safe set (white space, `/`, `\\`, `:`, `#`, non-ASCII, …).
    pub fn new(s: impl Into<String>) -> Result<Self> {
        let s = s.into();
        crate::output::check_safe_name("label", &s)?;
        Ok(Label(s))
    }

    /// The label's text.
    #[must_use]
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for Label {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl TryFrom<String> for Label {
    type Error = CoreError;
    fn try_from(s: String) -> Result<Self> {
        Label::new(s)
    }
}

impl From<Label> for String {
    fn from(l: Label) -> String {
        l.0
    }
}

/// A labelled span of source frames, `first..=last`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClipSpan {
    /// The expression label.
    pub label: Label,
    /// First source frame (inclusive).
    pub first: usize,
    /// Last source frame (inclusive).
    pub last: usize,
}

impl ClipSpan {
    /// A span; `first ≤ last` is checked.
    ///
    /// # Errors
    /// [`CoreError::Clip`] when the span is reversed.
    pub fn new(label: Label, first: usize, last: usize) -> Result<Self> {
        if first > last {
            return Err(CoreError::Clip {
                message: format!("clip '{label}' is reversed: first {first} > last {last}"),
            });
        }
        Ok(ClipSpan { label, first, last })
    }

    /// Number of frames in the span.
    #[must_use]
    pub fn len(&self) -> usize {
        self.last - self.first + 1
    }

    /// Always false: a span holds at least one frame.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Whether the span contains source frame `f`.
    #[must_use]
    pub fn contains(&self, f: usize) -> bool {
        (self.first..=self.last).contains(&f)
    }
}

/// One annotation line of `clips.txt`, with its 1-based line number.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClipAnnotation {
    /// The span.
    pub span: ClipSpan,
    /// 1-based line number in the file.
    pub line: usize,
}

/// Parses the text of `clips.txt`: `label first last` per line, frames inclusive, `#` comments,
/// blank lines ignored. Only the syntax of each line is checked here (see `facegraph` for
/// overlaps and footage bounds).
///
/// # Errors
/// [`CoreError::Clip`] with the line number for a missing field, a non-integer frame, an extra
/// field, a bad label or a reversed span.
pub fn parse_clip_annotations(text: &str) -> Result<Vec<ClipAnnotation>> {
    let mut out = Vec::new();
    for (i, raw) in strip_bom(text).lines().enumerate() {
        let line = i + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let fields: Vec<&str> = content.split_whitespace().collect();
        let err = |m: String| CoreError::Clip {
            message: format!("clips.txt line {line}: {m} (expected `label first last`)"),
        };
        if fields.len() != 3 {
            return Err(err(format!("{} fields", fields.len())));
        }
        let label = Label::new(fields[0]).map_err(|e| err(e.to_string()))?;
        let first: usize = fields[1].parse().map_err(|_| {
            err(format!(
                "first frame '{}' is not a non-negative integer",
                fields[1]
            ))
        })?;
        let last: usize = fields[2].parse().map_err(|_| {
            err(format!(
                "last frame '{}' is not a non-negative integer",
                fields[2]
            ))
        })?;
        let span = ClipSpan::new(label, first, last).map_err(|e| err(e.to_string()))?;
        out.push(ClipAnnotation { span, line });
    }
    Ok(out)
}

/// `text` without a leading UTF-8 byte-order mark (editors on Windows write one).
#[must_use]
pub fn strip_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}

/// Writes annotations in the `clips.txt` form.
#[must_use]
pub fn format_clip_annotations(spans: &[ClipSpan]) -> String {
    let mut s = String::from("# label first last (frames inclusive)\n");
    for c in spans {
        s.push_str(&format!("{} {} {}\n", c.label, c.first, c.last));
    }
    s
}

/// Anything that hands out texture frames one at a time.
pub trait FrameSource {
    /// Number of frames.
    fn len(&self) -> usize;
    /// Whether there are no frames.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Reads frame `i` (0-based within the clip).
    ///
    /// # Errors
    /// Out of range, or whatever reading the frame fails with.
    fn frame(&self, i: usize) -> Result<Image>;

    /// Reads frame `i` into `out`, reusing `out`'s buffer where the source can (a player's
    /// frame cache hands back the buffer of the frame it drops, so a 1024² frame costs no
    /// allocation and no page faults). The default reads [`FrameSource::frame`] and moves it
    /// in. `out` holds the frame afterwards whatever shape it had.
    ///
    /// # Errors
    /// As [`FrameSource::frame`]; `out` is then unspecified.
    fn frame_into(&self, i: usize, out: &mut Image) -> Result<()> {
        *out = self.frame(i)?;
        Ok(())
    }
}

impl FrameSource for Vec<Image> {
    fn len(&self) -> usize {
        self.as_slice().len()
    }
    fn frame(&self, i: usize) -> Result<Image> {
        let mut out = Image::zeros((0, 0, 0));
        self.frame_into(i, &mut out)?;
        Ok(out)
    }
    fn frame_into(&self, i: usize, out: &mut Image) -> Result<()> {
        let f = self.get(i).ok_or_else(|| CoreError::Clip {
            message: format!(
                "frame {i} out of range (clip has {} frames)",
                self.as_slice().len()
            ),
        })?;
        out.clone_from(f);
        Ok(())
    }
}

/// The manifest `clip.json` of a texture clip on disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipManifest {
    /// The clip's label.
    pub label: Label,
    /// The source span it was built from.
    pub first: usize,
    /// Last source frame (inclusive).
    pub last: usize,
    /// Number of texture frames written.
    pub frames: usize,
    /// Texture width.
    pub width: usize,
    /// Texture height.
    pub height: usize,
    /// Whether the clip was finished ([`TextureClip::finish`]); a clip whose writing was
    /// interrupted says `false` and is refused by [`TextureClip::open`].
    #[serde(default)]
    pub complete: bool,
}

/// A dynamic texture clip stored as a PNG sequence in a folder.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureClip {
    /// The folder holding `clip.json` and `NNNNNN.png`.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: ClipManifest,
}

/// File name of texture frame `i`.
#[must_use]
pub fn frame_file_name(i: usize) -> String {
    format!("{i:06}.png")
}

impl TextureClip {
    /// Creates a clip folder for writing frames of `width×height`, or empties one: the manifest
    /// is reset (incomplete, no frames) first, then frame files of an earlier clip are removed,
    /// so old frames never pass for new ones.
    ///
    /// # Errors
    /// [`CoreError::Io`] when the folder cannot be created; [`CoreError::InvalidParameter`] for
    /// a zero size; [`CoreError::TooLarge`] beyond [`crate::limits::MAX_TEXTURE_SIZE`].
    pub fn create(
        dir: impl AsRef<Path>,
        span: &ClipSpan,
        width: usize,
        height: usize,
    ) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(CoreError::InvalidParameter {
                name: "texture size",
                message: "width and height must be positive".into(),
            });
        }
        for side in [width, height] {
            if side > crate::limits::MAX_TEXTURE_SIZE {
                return Err(CoreError::TooLarge {
                    what: "texture clip size".into(),
                    found: side as u64,
                    limit: crate::limits::MAX_TEXTURE_SIZE as u64,
                });
            }
        }
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(|e| CoreError::io(&dir, e))?;
        let clip = TextureClip {
            dir,
            manifest: ClipManifest {
                label: span.label.clone(),
                first: span.first,
                last: span.last,
                frames: 0,
                width,
                height,
                complete: false,
            },
        };
        clip.write_manifest()?;
        clip.remove_stale_frames()?;
        Ok(clip)
    }

    /// Opens a finished clip folder written by [`TextureClip::create`].
    ///
    /// # Errors
    /// [`CoreError::Io`] / [`CoreError::Json`] when `clip.json` is missing or malformed;
    /// [`CoreError::Clip`] when the clip was never finished (its writing was interrupted) or its
    /// size is beyond [`crate::limits::MAX_TEXTURE_SIZE`].
    pub fn open(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        let path = dir.join("clip.json");
        let text = std::fs::read_to_string(&path).map_err(|e| CoreError::io(&path, e))?;
        let manifest: ClipManifest = serde_json::from_str(strip_bom(&text))
            .map_err(|source| CoreError::Json { path, source })?;
        if !manifest.complete {
            return Err(CoreError::Clip {
                message: format!(
                    "{}: the clip was not finished (its writing was interrupted); build it again",
                    dir.display()
                ),
            });
        }
        let max = crate::limits::MAX_TEXTURE_SIZE;
        if manifest.width == 0 || manifest.height == 0 || manifest.width.max(manifest.height) > max
        {
            return Err(CoreError::Clip {
                message: format!(
                    "{}: clip.json declares {}×{} texels; sizes are 1 to {max}",
                    dir.display(),
                    manifest.width,
                    manifest.height
                ),
            });
        }
        Ok(TextureClip { dir, manifest })
    }

    /// Marks the clip finished: the manifest, rewritten last, says `complete`.
    ///
    /// # Errors
    /// I/O errors.
    pub fn finish(&mut self) -> Result<()> {
        self.manifest.complete = true;
        self.write_manifest()
    }

    /// Removes `NNNNNN.png` files from frame [`ClipManifest::frames`] on.
    fn remove_stale_frames(&self) -> Result<()> {
        let rd = std::fs::read_dir(&self.dir).map_err(|e| CoreError::io(&self.dir, e))?;
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let stale = name
                .strip_suffix(".png")
                .filter(|stem| stem.len() == 6 && stem.bytes().all(|b| b.is_ascii_digit()))
                .and_then(|stem| stem.parse::<usize>().ok())
                .is_some_and(|i| i >= self.manifest.frames);
            if stale {
                let p = e.path();
                std::fs::remove_file(&p).map_err(|err| CoreError::io(&p, err))?;
            }
        }
        Ok(())
    }

    fn write_manifest(&self) -> Result<()> {
        let path = self.dir.join("clip.json");
        let text =
            serde_json::to_string_pretty(&self.manifest).map_err(|source| CoreError::Json {
                path: path.clone(),
                source,
            })?;
        write_atomic(path, text.as_bytes())
    }

    /// Appends the next frame (atomic per file; the manifest is updated after the frame).
    ///
    /// # Errors
    /// [`CoreError::Shape`] for a frame of another size; I/O errors.
    pub fn push_frame(&mut self, img: &Image, depth: BitDepth) -> Result<()> {
        let found = shape(&img.view());
        ShapeMismatch::check(
            format!("texture frame {}", self.manifest.frames),
            (self.manifest.width, self.manifest.height, found.2),
            found,
        )?;
        let path = self.dir.join(frame_file_name(self.manifest.frames));
        save_png(path, img, depth)?;
        self.manifest.frames += 1;
        self.write_manifest()
    }

    /// The clip's label.
    #[must_use]
    pub fn label(&self) -> &Label {
        &self.manifest.label
    }

    /// Path of frame `i`.
    #[must_use]
    pub fn frame_path(&self, i: usize) -> PathBuf {
        self.dir.join(frame_file_name(i))
    }
}

impl FrameSource for TextureClip {
    fn len(&self) -> usize {
        self.manifest.frames
    }
    fn frame(&self, i: usize) -> Result<Image> {
        if i >= self.manifest.frames {
            return Err(CoreError::Clip {
                message: format!(
                    "frame {i} out of range: clip '{}' in {} has {} frames",
                    self.manifest.label,
                    self.dir.display(),
                    self.manifest.frames
                ),
            });
        }
        load_image_sized(
            self.frame_path(i),
            self.manifest.width,
            self.manifest.height,
            "texture frame",
        )
    }
}
