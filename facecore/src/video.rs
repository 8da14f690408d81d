//! Video files as a capture's frames, decoded and encoded by the `ffmpeg` command-line tool.
//!
//! A camera's footage may be one video file instead of a folder of PNGs (see
//! [`crate::dataset`]). Nothing here links a codec library: [`VideoReader`] runs
//!
//! ```text
//! ffmpeg -nostdin -v error -i file:FILE -map 0:v:0 -sws_flags bicubic+accurate_rnd+full_chroma_int
//!        -fps_mode passthrough -f rawvideo -pix_fmt rgb24 -
//! ```
//!
//! (`rgb48le` for videos of more than 8 bits per sample) and reads one frame at a time from its
//! standard output, so a video is never held in memory whole: the reader holds one frame's
//! bytes, the pipe a few more. [`probe`] asks `ffprobe` (same package) for the size, the
//! sample depth and the frame count before any long work.
//!
//! # Cost of access
//! - Reading frames in increasing order (tracking and texturing walk a clip forward) decodes
//!   every frame once.
//! - A jump forward decodes and drops the frames in between.
//! - A jump backward restarts ffmpeg with the frame-exact filter `select=gte(n\,K)`: the
//!   frames before `K` are decoded again (not converted or piped). Reading a video backward
//!   frame by frame therefore costs quadratic decoding; a dataset that must be walked
//!   backward over many frames is faster as PNG frames.
//!
//! Frames are selected by their decoded index, never by time stamp, so variable frame rates
//! and odd start times do not shift a frame.
//!
//! # Which programs
//! `ffmpeg` and `ffprobe` are looked up on `PATH` unless the environment variable
//! [`FFMPEG_ENV`] (`FACEREANIM_FFMPEG`) names the ffmpeg program; `ffprobe` is then taken from
//! the same folder, unless [`FFPROBE_ENV`] (`FACEREANIM_FFPROBE`) names it too. A program
//! that cannot be started gives [`CoreError::FfmpegMissing`], which says how to install it
//! (Debian: `apt-get install ffmpeg`). Code that wants other programs without the environment
//! passes a [`VideoTools`] of its own.
//!
//! # Values
//! Decoded samples become `f32` in `[0, 1]` exactly as an 8- or 16-bit PNG of the same
//! values would ([`crate::image::load_image`]), so a lossless video and a PNG folder give the
//! same frames.

use std::ffi::OsString;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::thread::JoinHandle;

use ndarray::Array3;

use crate::error::{CoreError, Result, ShapeMismatch};
use crate::image::{BitDepth, Image, shape};

/// Environment variable naming the `ffmpeg` program (default: `ffmpeg` on `PATH`).
pub const FFMPEG_ENV: &str = "FACEREANIM_FFMPEG";
/// Environment variable naming the `ffprobe` program (default: beside [`FFMPEG_ENV`]'s
/// program when that is set, else `ffprobe` on `PATH`).
pub const FFPROBE_ENV: &str = "FACEREANIM_FFPROBE";
/// File extensions recognised as videos (lower case), in the order a dataset looks for them.
pub const VIDEO_EXTENSIONS: [&str; 4] = ["mp4", "mkv", "avi", "mov"];
/// The conversion to RGB: chroma interpolated to full resolution before the colour matrix and
/// rounded exactly, which on 4:2:0 video gives a third of the default conversion's error (on a
/// smooth colour pattern under H.264 at CRF 12: mean 1.3 instead of 3.9 8-bit levels).
const SWS_FLAGS: &str = "bicubic+accurate_rnd+full_chroma_int";
/// How much of a program's error output is kept for a message, bytes.
const STDERR_KEEP: usize = 16 * 1024;

/// The `ffmpeg` and `ffprobe` programs to run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VideoTools {
    /// The `ffmpeg` program (a name looked up on `PATH`, or a path).
    pub ffmpeg: PathBuf,
    /// The `ffprobe` program (a name looked up on `PATH`, or a path).
    pub ffprobe: PathBuf,
}

impl Default for VideoTools {
    /// `ffmpeg` and `ffprobe` on `PATH`.
    fn default() -> Self {
        VideoTools {
            ffmpeg: PathBuf::from("ffmpeg"),
            ffprobe: PathBuf::from("ffprobe"),
        }
    }
}

impl VideoTools {
    /// The programs named by [`FFMPEG_ENV`] and [`FFPROBE_ENV`] (see the module docs), else
    /// those on `PATH`.
    #[must_use]
    pub fn from_env() -> Self {
        let var = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
        VideoTools::from_overrides(var(FFMPEG_ENV), var(FFPROBE_ENV))
    }

    /// The rule of [`VideoTools::from_env`] on given values of the two variables.
    fn from_overrides(ffmpeg: Option<OsString>, ffprobe: Option<OsString>) -> Self {
        let ffmpeg = ffmpeg.map_or_else(|| PathBuf::from("ffmpeg"), PathBuf::from);
        let ffprobe = ffprobe.map_or_else(
            || match ffmpeg.parent().filter(|p| !p.as_os_str().is_empty()) {
                Some(dir) => dir.join("ffprobe"),
                None => PathBuf::from("ffprobe"),
            },
            PathBuf::from,
        );
        VideoTools { ffmpeg, ffprobe }
    }

    /// The programs `ffmpeg` and `ffprobe` in folder `dir`.
    #[must_use]
    pub fn in_folder(dir: impl AsRef<Path>) -> Self {
        VideoTools {
            ffmpeg: dir.as_ref().join("ffmpeg"),
            ffprobe: dir.as_ref().join("ffprobe"),
        }
    }
}

/// What [`probe`] found out about a video's first video stream.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoInfo {
    /// Frame width, pixels.
    pub width: usize,
    /// Frame height, pixels.
    pub height: usize,
    /// Number of frames (counted packets of the stream, read without decoding).
    pub frames: usize,
    /// Depth the frames are decoded to: 16 bits when a sample has more than 8.
    pub depth: BitDepth,
    /// The codec's short name (`h264`, `ffv1`, …).
    pub codec: String,
    /// The stream's pixel format (`yuv420p`, `gbrp`, …).
    pub pixel_format: String,
    /// The average frame rate, when the container gives one.
    pub fps: Option<f64>,
}

impl VideoInfo {
    /// Bytes of one decoded RGB frame.
    #[must_use]
    pub fn frame_bytes(&self) -> usize {
        self.width * self.height * 3 * self.sample_bytes()
    }

    fn sample_bytes(&self) -> usize {
        match self.depth {
            BitDepth::Eight => 1,
            BitDepth::Sixteen => 2,
        }
    }
}

/// Runs `program` with `args`, mapping a program that cannot be started to
/// [`CoreError::FfmpegMissing`].
fn spawn(program: &Path, args: &[OsString], env: &'static str, stdin: Stdio) -> Result<Child> {
    Command::new(program)
        .args(args)
        .stdin(stdin)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| CoreError::FfmpegMissing {
            program: program.to_path_buf(),
            env,
            source,
        })
}

/// Program arguments from strings.
fn os_args(args: &[&str]) -> Vec<OsString> {
    args.iter().map(OsString::from).collect()
}

/// A file name as an ffmpeg argument: with the `file:` protocol, so that a name holding `:`
/// or starting with `-` is never taken for a protocol or an option.
fn file_arg(path: &Path) -> OsString {
    let mut arg = OsString::from("file:");
    arg.push(path.as_os_str());
    arg
}

/// The first non-empty line of a program's error output, or `fallback`.
fn first_line(stderr: &[u8], fallback: &str) -> String {
    String::from_utf8_lossy(stderr)
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .map_or_else(|| fallback.to_string(), str::to_string)
}

/// Reads a child's error output on a thread (so that a chatty ffmpeg never blocks on a full
/// pipe while this side waits for frames), keeping its first [`STDERR_KEEP`] bytes.
fn drain(mut stderr: impl Read + Send + 'static) -> JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut kept = Vec::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = stderr.read(&mut buf) {
            if n == 0 {
                break;
            }
            let room = STDERR_KEEP.saturating_sub(kept.len());
            kept.extend_from_slice(&buf[..n.min(room)]);
        }
        kept
    })
}

/// Whether an ffmpeg pixel format name has more than 8 bits per sample: the number before a
/// trailing `le`/`be` (`yuv420p10le`, `gray16le`, `p010le`; packed `rgb48le` names a pixel's
/// bits) is above 8. Names without an endianness (`yuv420p`, `rgb24`, `gbrp`) are 8-bit.
fn deep_samples(pix_fmt: &str) -> bool {
    let Some(stem) = pix_fmt
        .strip_suffix("le")
        .or_else(|| pix_fmt.strip_suffix("be"))
    else {
        return false;
    };
    let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    stem[stem.len() - digits..]
        .parse::<usize>()
        .is_ok_and(|n| n > 8)
}

/// Asks `ffprobe` for the size, depth and frame count of `path`'s first video stream. The
/// frames are counted from the stream's packets without decoding (fast); a stream that
/// decodes fewer frames is reported by [`VideoReader`] when it gets there.
///
/// # Errors
/// [`CoreError::FfmpegMissing`] when ffprobe cannot be started; [`CoreError::VideoUnreadable`]
/// with ffprobe's message for a missing, corrupt or video-less file.
pub fn probe(tools: &VideoTools, path: &Path) -> Result<VideoInfo> {
    let unreadable = |message: String| CoreError::VideoUnreadable {
        path: path.to_path_buf(),
        message,
    };
    if !path.is_file() {
        return Err(unreadable("no such file".into()));
    }
    let mut args = os_args(&[
        "-v",
        "error",
        "-select_streams",
        "v:0",
        "-count_packets",
        "-show_entries",
        "stream=codec_name,width,height,pix_fmt,nb_read_packets,avg_frame_rate",
        "-of",
        "json",
    ]);
    args.push(file_arg(path));
    let child = spawn(&tools.ffprobe, &args, FFPROBE_ENV, Stdio::null())?;
    let out = child
        .wait_with_output()
        .map_err(|e| CoreError::io(path, e))?;
    if !out.status.success() {
        return Err(unreadable(first_line(
            &out.stderr,
            &format!("ffprobe failed ({})", out.status),
        )));
    }
    let json: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| unreadable(format!("ffprobe gave no readable answer ({e})")))?;
    let Some(stream) = json["streams"].get(0) else {
        return Err(unreadable(
            "holds no video stream (is it an audio file?)".into(),
        ));
    };
    let number = |key: &str| -> Option<usize> {
        let v = &stream[key];
        v.as_u64()
            .or_else(|| v.as_str().and_then(|s| s.parse().ok()))
            .and_then(|n| usize::try_from(n).ok())
    };
    let text = |key: &str| stream[key].as_str().unwrap_or("").to_string();
    let (Some(width), Some(height)) = (number("width"), number("height")) else {
        return Err(unreadable("ffprobe reports no frame size".into()));
    };
    let frames = number("nb_read_packets").unwrap_or(0);
    if frames == 0 {
        return Err(unreadable("holds no frames".into()));
    }
    crate::limits::check_image_size(&path.display().to_string(), width, height)?;
    let pixel_format = text("pix_fmt");
    let fps = stream["avg_frame_rate"].as_str().and_then(|r| {
        let (n, d) = r.split_once('/')?;
        let (n, d): (f64, f64) = (n.parse().ok()?, d.parse().ok()?);
        (n > 0.0 && d > 0.0).then(|| n / d)
    });
    Ok(VideoInfo {
        width,
        height,
        frames,
        depth: if deep_samples(&pixel_format) {
            BitDepth::Sixteen
        } else {
            BitDepth::Eight
        },
        codec: text("codec_name"),
        pixel_format,
        fps,
    })
}

/// A running `ffmpeg` decoder and the index of the next frame it will deliver.
#[derive(Debug)]
struct Decoder {
    child: Child,
    stdout: ChildStdout,
    stderr: Option<JoinHandle<Vec<u8>>>,
    next: usize,
}

impl Decoder {
    /// Stops the process and returns its error output.
    fn stop(mut self) -> Vec<u8> {
        // The process may have ended already; either way it is reaped here.
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
    }

    /// Waits for a process that closed its output and returns its error output.
    fn finish(mut self) -> Vec<u8> {
        let _ = self.child.wait();
        self.stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
    }
}

/// Reads the frames of one video in any order, streaming them from `ffmpeg` (see the module
/// docs for the cost of each kind of access). Not `Sync`: a dataset keeps one per camera
/// behind a lock.
#[derive(Debug)]
pub struct VideoReader {
    tools: VideoTools,
    path: PathBuf,
    info: VideoInfo,
    decoder: Option<Decoder>,
    bytes: Vec<u8>,
}

impl VideoReader {
    /// Probes `path` ([`probe`]) and prepares a reader; no decoder runs until the first frame
    /// is read.
    ///
    /// # Errors
    /// As [`probe`].
    pub fn open(tools: &VideoTools, path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let info = probe(tools, &path)?;
        Ok(VideoReader::with_info(tools, path, info))
    }

    /// A reader for a video already probed (no program is run until the first frame is read).
    #[must_use]
    pub fn with_info(tools: &VideoTools, path: PathBuf, info: VideoInfo) -> Self {
        VideoReader {
            tools: tools.clone(),
            path,
            info,
            decoder: None,
            bytes: Vec::new(),
        }
    }

    /// The video's size, depth and frame count.
    #[must_use]
    pub fn info(&self) -> &VideoInfo {
        &self.info
    }

    /// The file.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Stops the decoder, if one runs; the next read starts a new one.
    pub fn restart(&mut self) {
        if let Some(d) = self.decoder.take() {
            d.stop();
        }
    }

    /// Starts a decoder whose first frame is frame `first`.
    fn start(&self, first: usize) -> Result<Decoder> {
        let pix_fmt = match self.info.depth {
            BitDepth::Eight => "rgb24",
            BitDepth::Sixteen => "rgb48le",
        };
        // `select` counts decoded frames, so the frame is exact whatever the time stamps.
        let select = format!("select=gte(n\\,{first})");
        let mut args = os_args(&["-nostdin", "-v", "error", "-i"]);
        args.push(file_arg(&self.path));
        args.extend(os_args(&["-map", "0:v:0"]));
        if first > 0 {
            args.extend(os_args(&["-vf", &select]));
        }
        args.extend(os_args(&[
            "-sws_flags",
            SWS_FLAGS,
            "-fps_mode",
            "passthrough",
            "-f",
            "rawvideo",
            "-pix_fmt",
            pix_fmt,
            "-",
        ]));
        let mut child = spawn(&self.tools.ffmpeg, &args, FFMPEG_ENV, Stdio::null())?;
        let (Some(stdout), Some(stderr)) = (child.stdout.take(), child.stderr.take()) else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(CoreError::VideoUnreadable {
                path: self.path.clone(),
                message: "ffmpeg's output could not be connected".into(),
            });
        };
        Ok(Decoder {
            child,
            stdout,
            stderr: Some(drain(stderr)),
            next: first,
        })
    }

    /// Reads the next frame's bytes from the running decoder into `self.bytes`.
    fn pull(&mut self) -> Result<()> {
        let n = self.info.frame_bytes();
        self.bytes.resize(n, 0);
        let Some(dec) = self.decoder.as_mut() else {
            return Err(CoreError::VideoUnreadable {
                path: self.path.clone(),
                message: "no decoder is running".into(),
            });
        };
        match dec.stdout.read_exact(&mut self.bytes) {
            Ok(()) => {
                dec.next += 1;
                Ok(())
            }
            Err(e) => {
                let at = dec.next;
                let stderr = self.decoder.take().map(Decoder::finish).unwrap_or_default();
                let fallback = if e.kind() == std::io::ErrorKind::UnexpectedEof {
                    format!(
                        "ffmpeg delivered no frame {at}, but ffprobe counted {} frames (the file is truncated or damaged)",
                        self.info.frames
                    )
                } else {
                    format!("reading ffmpeg's output failed at frame {at}: {e}")
                };
                Err(CoreError::VideoUnreadable {
                    path: self.path.clone(),
                    message: first_line(&stderr, &fallback),
                })
            }
        }
    }

    /// Reads frame `f` (0-based) as a 3-channel image with values in `[0, 1]`.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] for a frame beyond the video; as
    /// [`VideoReader::read_frame_into`].
    pub fn read_frame(&mut self, f: usize) -> Result<Image> {
        let mut img = Array3::zeros((self.info.height, self.info.width, 3));
        self.read_frame_into(f, &mut img)?;
        Ok(img)
    }

    /// Reads frame `f` into `out`, which must be `height × width × 3`.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] for a frame beyond the video;
    /// [`CoreError::Shape`] for `out` of another shape; [`CoreError::FfmpegMissing`];
    /// [`CoreError::VideoUnreadable`] with ffmpeg's message when decoding fails.
    pub fn read_frame_into(&mut self, f: usize, out: &mut Image) -> Result<()> {
        let (w, h) = (self.info.width, self.info.height);
        if f >= self.info.frames {
            return Err(CoreError::InvalidParameter {
                name: "frame",
                message: format!(
                    "frame {f} of {} does not exist (the video has {} frames)",
                    self.path.display(),
                    self.info.frames
                ),
            });
        }
        ShapeMismatch::check(
            format!("frame buffer for {}", self.path.display()),
            (w, h, 3),
            shape(&out.view()),
        )?;
        if self.decoder.as_ref().is_none_or(|d| d.next > f) {
            self.restart();
            self.decoder = Some(self.start(f)?);
        }
        while self.decoder.as_ref().is_some_and(|d| d.next < f) {
            self.pull()?;
        }
        self.pull()?;
        let depth = self.info.depth;
        let bytes = &self.bytes;
        let fill = |dst: &mut f32, i: usize| {
            *dst = match depth {
                // As an 8-bit PNG is read: widened to 16 bits, then scaled.
                BitDepth::Eight => f32::from(u16::from(bytes[i]) * 257) / 65535.0,
                BitDepth::Sixteen => {
                    f32::from(u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]])) / 65535.0
                }
            };
        };
        match out.as_slice_mut() {
            Some(s) => s.iter_mut().enumerate().for_each(|(i, d)| fill(d, i)),
            None => out.iter_mut().enumerate().for_each(|(i, d)| fill(d, i)),
        }
        Ok(())
    }
}

impl Clone for VideoReader {
    /// A reader of the same video with no decoder running yet.
    fn clone(&self) -> Self {
        VideoReader::with_info(&self.tools, self.path.clone(), self.info.clone())
    }
}

impl Drop for VideoReader {
    fn drop(&mut self) {
        self.restart();
    }
}

/// How [`VideoWriter`] encodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoCodec {
    /// H.264 (libx264) with constant rate factor `crf` (0–51, lower is better; 12–18 is
    /// visually lossless), 4:2:0 chroma when width and height are even (what cameras and
    /// recorders write), else 4:4:4 (4:2:0 needs even sizes). 10 bits per sample for
    /// 16-bit input.
    H264 {
        /// Constant rate factor.
        crf: u8,
    },
    /// FFV1, lossless (planar RGB, 8 or 16 bits): frames read back exactly. Use `.mkv` or
    /// `.avi`.
    Ffv1,
}

impl VideoCodec {
    /// The file extension of the container this codec is written in by a dataset: `mp4` for
    /// H.264, `mkv` for FFV1.
    #[must_use]
    pub fn extension(self) -> &'static str {
        match self {
            VideoCodec::H264 { .. } => "mp4",
            VideoCodec::Ffv1 => "mkv",
        }
    }
}

impl Default for VideoCodec {
    /// H.264 at CRF 12.
    fn default() -> Self {
        VideoCodec::H264 { crf: 12 }
    }
}

/// Encodes frames into a video file by piping raw RGB into `ffmpeg`. The file is written
/// under a temporary name beside the target and renamed into place by
/// [`VideoWriter::finish`]; a writer dropped before that removes it, so no partial video is
/// ever left under the target's name.
#[derive(Debug)]
pub struct VideoWriter {
    child: Option<Child>,
    stdin: Option<ChildStdin>,
    stderr: Option<JoinHandle<Vec<u8>>>,
    path: PathBuf,
    tmp: PathBuf,
    width: usize,
    height: usize,
    depth: BitDepth,
    frames: usize,
    bytes: Vec<u8>,
}

impl VideoWriter {
    /// Starts an encoder writing `path` (the container is chosen by its extension) for
    /// `width × height` frames at `fps` frames per second.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] for a zero size, a non-positive frame rate or a CRF
    /// beyond 51; [`CoreError::FfmpegMissing`].
    pub fn create(
        tools: &VideoTools,
        path: impl AsRef<Path>,
        (width, height): (usize, usize),
        fps: f64,
        codec: VideoCodec,
        depth: BitDepth,
    ) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        if width == 0 || height == 0 {
            return Err(CoreError::InvalidParameter {
                name: "size",
                message: format!("a video of {width}×{height} pixels"),
            });
        }
        if !(fps.is_finite() && fps > 0.0) {
            return Err(CoreError::InvalidParameter {
                name: "fps",
                message: format!("{fps} is not a positive frame rate"),
            });
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        // The extension stays last so that ffmpeg picks the container from it.
        let tmp = path.with_file_name(format!(".partial.{name}"));
        let even = width % 2 == 0 && height % 2 == 0;
        let deep = depth == BitDepth::Sixteen;
        let codec_args: Vec<OsString> = match codec {
            VideoCodec::H264 { crf } => {
                if crf > 51 {
                    return Err(CoreError::InvalidParameter {
                        name: "crf",
                        message: format!("{crf} is beyond H.264's 0–51"),
                    });
                }
                let chroma = if even { "yuv420p" } else { "yuv444p" };
                let pix = if deep {
                    format!("{chroma}10le")
                } else {
                    chroma.to_string()
                };
                os_args(&[
                    "-c:v",
                    "libx264",
                    "-crf",
                    &crf.to_string(),
                    "-pix_fmt",
                    &pix,
                ])
            }
            VideoCodec::Ffv1 => {
                let pix = if deep { "gbrp16le" } else { "gbrp" };
                os_args(&["-c:v", "ffv1", "-level", "3", "-pix_fmt", pix])
            }
        };
        let size = format!("{width}x{height}");
        let rate = format!("{fps}");
        let mut args = os_args(&[
            "-v",
            "error",
            "-y",
            "-f",
            "rawvideo",
            "-pix_fmt",
            if deep { "rgb48le" } else { "rgb24" },
            "-s",
            &size,
            "-r",
            &rate,
            "-i",
            "-",
        ]);
        args.extend(codec_args);
        args.push(file_arg(&tmp));
        let mut child = spawn(&tools.ffmpeg, &args, FFMPEG_ENV, Stdio::piped())?;
        let stdin = child.stdin.take();
        let stderr = child.stderr.take().map(drain);
        Ok(VideoWriter {
            child: Some(child),
            stdin,
            stderr,
            path,
            tmp,
            width,
            height,
            depth,
            frames: 0,
            bytes: Vec::new(),
        })
    }

    /// Frames written so far.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Stops ffmpeg and returns the first line of what it said, or `fallback`.
    fn failure(&mut self, fallback: &str) -> CoreError {
        drop(self.stdin.take());
        if let Some(mut c) = self.child.take() {
            let _ = c.wait();
        }
        let stderr = self
            .stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        let _ = std::fs::remove_file(&self.tmp);
        CoreError::VideoUnreadable {
            path: self.path.clone(),
            message: first_line(&stderr, fallback),
        }
    }

    /// Appends one frame (3 channels, values clamped to `[0, 1]` and rounded to the depth).
    ///
    /// # Errors
    /// [`CoreError::Shape`] for a frame of another size or channel count;
    /// [`CoreError::VideoUnreadable`] with ffmpeg's message when the encoder stopped.
    pub fn write_frame(&mut self, img: &Image) -> Result<()> {
        ShapeMismatch::check(
            format!("frame {} of {}", self.frames, self.path.display()),
            (self.width, self.height, 3),
            shape(&img.view()),
        )?;
        self.bytes.clear();
        match self.depth {
            BitDepth::Eight => self
                .bytes
                .extend(img.iter().map(|&v| crate::image::to_u8(v))),
            BitDepth::Sixteen => self.bytes.extend(
                img.iter()
                    .flat_map(|&v| ((v.clamp(0.0, 1.0) * 65535.0).round() as u16).to_le_bytes()),
            ),
        }
        let ok = match self.stdin.as_mut() {
            Some(s) => s.write_all(&self.bytes).is_ok(),
            None => false,
        };
        if !ok {
            return Err(self.failure("ffmpeg stopped accepting frames"));
        }
        self.frames += 1;
        Ok(())
    }

    /// Closes the stream, waits for ffmpeg and renames the finished file into place.
    ///
    /// # Errors
    /// [`CoreError::VideoUnreadable`] with ffmpeg's message when encoding failed (nothing is
    /// left under the target's name); I/O errors of the rename.
    pub fn finish(mut self) -> Result<()> {
        drop(self.stdin.take());
        let status = match self.child.take() {
            Some(mut c) => c.wait().map_err(|e| CoreError::io(&self.tmp, e))?,
            None => return Err(self.failure("the encoder is not running")),
        };
        if !status.success() {
            return Err(self.failure(&format!("ffmpeg failed ({status})")));
        }
        if let Some(h) = self.stderr.take() {
            let _ = h.join();
        }
        std::fs::rename(&self.tmp, &self.path).map_err(|e| {
            let _ = std::fs::remove_file(&self.tmp);
            CoreError::io(&self.path, e)
        })
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            drop(self.stdin.take());
            let _ = c.kill();
            let _ = c.wait();
            let _ = std::fs::remove_file(&self.tmp);
        }
        if let Some(h) = self.stderr.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 64;
    const H: usize = 48;
    const FRAMES: usize = 8;

    /// A smooth pattern that moves with the frame index, so that a wrong frame is told apart.
    fn pattern(f: usize) -> Image {
        Array3::from_shape_fn((H, W, 3), |(r, c, k)| {
            let x = c as f32 / W as f32;
            let y = r as f32 / H as f32;
            let phase = f as f32 * 0.7 + k as f32 * 2.1;
            0.5 + 0.4 * (6.0 * x + 4.0 * y + phase).sin()
        })
    }

    fn quantise(img: &Image, depth: BitDepth) -> Image {
        let levels = match depth {
            BitDepth::Eight => 255.0,
            BitDepth::Sixteen => 65535.0,
        };
        img.mapv(|v| (v.clamp(0.0, 1.0) * levels).round() / levels)
    }

    fn max_diff(a: &Image, b: &Image) -> f32 {
        a.iter()
            .zip(b.iter())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    fn tempdir() -> Result<tempfile::TempDir> {
        tempfile::tempdir().map_err(|e| CoreError::io("temporary folder", e))
    }

    /// How many entries `dir` holds (to show nothing is left behind).
    fn files_in(dir: &Path) -> Option<usize> {
        std::fs::read_dir(dir).map(Iterator::count).ok()
    }

    fn write(path: &Path, codec: VideoCodec, depth: BitDepth, frames: usize) -> Result<()> {
        let mut w = VideoWriter::create(&VideoTools::default(), path, (W, H), 25.0, codec, depth)?;
        for f in 0..frames {
            w.write_frame(&pattern(f))?;
        }
        assert_eq!(w.frames(), frames);
        w.finish()
    }

    /// Lossless FFV1 reads back exactly the quantised frames, at both depths, in order, after
    /// a jump forward and after a jump backward (which restarts the decoder).
    #[test]
    fn a_lossless_video_reads_back_exactly_in_any_order() -> Result<()> {
        let tmp = tempdir()?;
        for depth in [BitDepth::Eight, BitDepth::Sixteen] {
            let path = tmp.path().join(format!("cam-{depth:?}.mkv"));
            write(&path, VideoCodec::Ffv1, depth, FRAMES)?;
            let mut r = VideoReader::open(&VideoTools::default(), &path)?;
            let info = r.info().clone();
            assert_eq!((info.width, info.height, info.frames), (W, H, FRAMES));
            assert_eq!(info.depth, depth, "{}", info.pixel_format);
            assert_eq!(info.codec, "ffv1");
            for f in [0, 1, 2, 5, 3, 3, 7, 0] {
                let got = r.read_frame(f)?;
                let diff = max_diff(&got, &quantise(&pattern(f), depth));
                assert!(diff < 1e-6, "{depth:?} frame {f}: off by {diff}");
            }
            // The frame before is told apart: the pattern moves enough between frames.
            let other = max_diff(&r.read_frame(4)?, &quantise(&pattern(3), depth));
            assert!(other > 0.1, "frames 3 and 4 differ by only {other}");
        }
        assert_eq!(files_in(tmp.path()), Some(2));
        Ok(())
    }

    /// H.264 at CRF 12 (4:2:0) is within the codec's error of the frames: mean error under
    /// two 8-bit levels (1.3 measured; chroma subsampling of this strongly coloured pattern is
    /// most of it), no sample off by more than 8 %.
    #[test]
    fn an_h264_video_reads_back_within_the_codec_error() -> Result<()> {
        let tmp = tempdir()?;
        let path = tmp.path().join("cam.mp4");
        write(&path, VideoCodec::default(), BitDepth::Eight, FRAMES)?;
        let mut r = VideoReader::open(&VideoTools::default(), &path)?;
        assert_eq!(r.info().frames, FRAMES);
        assert_eq!(r.info().pixel_format, "yuv420p");
        for f in 0..FRAMES {
            let got = r.read_frame(f)?;
            let truth = pattern(f);
            let mean = got
                .iter()
                .zip(truth.iter())
                .map(|(a, b)| (a - b).abs())
                .sum::<f32>()
                / got.len() as f32;
            let max = max_diff(&got, &truth);
            assert!(mean < 2.0 / 255.0, "frame {f}: mean error {mean}");
            assert!(max < 0.08, "frame {f}: max error {max}");
        }
        assert!(matches!(
            r.read_frame(FRAMES),
            Err(CoreError::InvalidParameter { name: "frame", .. })
        ));
        Ok(())
    }

    /// Programs that do not exist give the typed error that says to install ffmpeg.
    #[test]
    fn missing_ffmpeg_says_to_install_it() -> Result<()> {
        let tmp = tempdir()?;
        let path = tmp.path().join("cam.mkv");
        write(&path, VideoCodec::Ffv1, BitDepth::Eight, 2)?;
        let none = VideoTools::in_folder(tmp.path().join("no-such-folder"));
        let err = probe(&none, &path).err();
        assert!(
            matches!(
                &err,
                Some(CoreError::FfmpegMissing {
                    env: FFPROBE_ENV,
                    ..
                })
            ),
            "{err:?}"
        );
        let text = err.map(|e| e.to_string()).unwrap_or_default();
        assert!(text.contains("apt-get install ffmpeg"), "{text}");
        let err = VideoWriter::create(
            &none,
            tmp.path().join("out.mkv"),
            (W, H),
            25.0,
            VideoCodec::Ffv1,
            BitDepth::Eight,
        )
        .err();
        assert!(
            matches!(
                err,
                Some(CoreError::FfmpegMissing {
                    env: FFMPEG_ENV,
                    ..
                })
            ),
            "{err:?}"
        );
        // A reader made from a probe that succeeded fails on its first frame the same way.
        let info = probe(&VideoTools::default(), &path)?;
        let mut r = VideoReader::with_info(&none, path, info);
        assert!(matches!(
            r.read_frame(0),
            Err(CoreError::FfmpegMissing {
                env: FFMPEG_ENV,
                ..
            })
        ));
        assert_eq!(files_in(tmp.path()), Some(1));
        Ok(())
    }

    /// A file that is no video, and a video cut short, give ffmpeg's message, not a panic or
    /// wrong frames.
    #[test]
    fn a_corrupt_video_is_a_typed_error_with_ffmpegs_message() -> Result<()> {
        let tmp = tempdir()?;
        let junk = tmp.path().join("junk.mp4");
        std::fs::write(&junk, b"this is not a video file at all")
            .map_err(|e| CoreError::io(&junk, e))?;
        match VideoReader::open(&VideoTools::default(), &junk) {
            Err(CoreError::VideoUnreadable { path, message }) => {
                assert_eq!(path, junk);
                // ffprobe's own words, not this crate's fallback.
                assert!(
                    !message.is_empty() && !message.starts_with("ffprobe"),
                    "{message}"
                );
            }
            other => panic!("expected VideoUnreadable, got {other:?}"),
        }
        let missing = tmp.path().join("missing.mkv");
        assert!(matches!(
            probe(&VideoTools::default(), &missing),
            Err(CoreError::VideoUnreadable { .. })
        ));
        // A video whose probe promised more frames than it holds: the reader says so when it
        // gets there.
        let short = tmp.path().join("short.mkv");
        write(&short, VideoCodec::Ffv1, BitDepth::Eight, 3)?;
        let mut info = probe(&VideoTools::default(), &short)?;
        info.frames = FRAMES;
        let mut r = VideoReader::with_info(&VideoTools::default(), short, info);
        assert!(r.read_frame(2).is_ok());
        assert!(matches!(
            r.read_frame(3),
            Err(CoreError::VideoUnreadable { .. })
        ));
        Ok(())
    }

    /// A writer dropped before `finish` leaves no file, finished or partial.
    #[test]
    fn an_unfinished_video_leaves_nothing_behind() -> Result<()> {
        let tmp = tempdir()?;
        let path = tmp.path().join("cam.mkv");
        let mut w = VideoWriter::create(
            &VideoTools::default(),
            &path,
            (W, H),
            25.0,
            VideoCodec::Ffv1,
            BitDepth::Eight,
        )?;
        w.write_frame(&pattern(0))?;
        assert!(matches!(
            w.write_frame(&Array3::zeros((H, W + 2, 3))),
            Err(CoreError::Shape(ShapeMismatch { expected, found, .. }))
                if expected == (W, H, 3) && found == (W + 2, H, 3)
        ));
        drop(w);
        assert_eq!(files_in(tmp.path()), Some(0));
        Ok(())
    }

    #[test]
    fn deep_samples_from_pixel_format_names() {
        for (name, deep) in [
            ("yuv420p", false),
            ("rgb24", false),
            ("gbrp", false),
            ("nv12", false),
            ("yuv420p10le", true),
            ("yuv444p12be", true),
            ("p010le", true),
            ("gray16le", true),
            ("rgb48le", true),
            ("gbrp16le", true),
        ] {
            assert_eq!(deep_samples(name), deep, "{name}");
        }
    }

    #[test]
    fn ffprobe_is_taken_beside_an_overridden_ffmpeg() {
        let os = |s: &str| Some(OsString::from(s));
        let t = VideoTools::from_overrides(os("/opt/ff/bin/ffmpeg"), None);
        assert_eq!(t.ffprobe, PathBuf::from("/opt/ff/bin/ffprobe"));
        let t = VideoTools::from_overrides(os("/opt/ff/bin/ffmpeg"), os("/x/probe"));
        assert_eq!(t.ffprobe, PathBuf::from("/x/probe"));
        assert_eq!(
            VideoTools::from_overrides(None, None),
            VideoTools::default()
        );
        let t = VideoTools::from_overrides(os("ffmpeg6"), None);
        assert_eq!(t.ffprobe, PathBuf::from("ffprobe"));
    }
}
