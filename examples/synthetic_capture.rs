//! Writes a synthetic capture dataset: the folder a user would bring from their own rig.
//!
//! ```text
//! cargo run --release --example synthetic_capture -- --out DIR [--frames N] [--width W --height H]
//!     [--seed S] [--noise SIGMA] [--texture-size T] [--triangles N] [--camera-distance M]
//!     [--motion-scale K] [--camera-gains] [--unmodelled] [--brow] [--distortion [K1,K2,P1,P2[,K3]]]
//!     [--video [h264|ffv1]]
//! ```
//!
//! `--brow` gives the proxy a second blendshape, the brow raise, written as
//! `blendshapes/brow.obj` beside `jaw.obj`; the poses then carry `[jaw, brow]` weights.
//!
//! `--distortion` renders every view through an OpenCV lens model (the coefficients, or
//! `facecore::synthetic::rig::TYPICAL_LENS` = `-0.12,0.03,0.001,0.001,0` without them) and
//! writes it into `rig.json`; the frames stay distorted, as a real camera's.
//!
//! The folder holds `mesh.obj`, `jaw.obj` (the jaw blendshape target), `rig.json` (OpenCV
//! convention), `clips.txt`, `frames/<camera>/<frame:06>.png`, `fiducials.json` (the landmark
//! vertices' projections at frame 0), `groundtruth.json` (the true pose of every frame),
//! `still_texture.png` (the neutral, evenly lit texture) and `contact_sheet.png` (every camera at
//! the middle frame of every clip). `DIR` must be new, empty or an earlier capture of this tool;
//! it is written in a sibling folder and renamed into place when complete.
//!
//! `--video` writes `videos/<camera>.mp4` instead of the frame folders, encoded by ffmpeg
//! (on `PATH`, or `FACEREANIM_FFMPEG`) as H.264 at CRF 12, 4:2:0: what a camera or recorder
//! writes, so that tracking is measured on the chroma subsampling and block artefacts of real
//! footage. `--video ffv1` writes lossless `videos/<camera>.mkv` instead (frames identical to
//! the PNG capture).

use std::path::PathBuf;
use std::process::ExitCode;

use facecore::image::{BitDepth, Image, save_png};
use facecore::synthetic::{SyntheticActor, SyntheticConfig, rig};
use facecore::video::{VideoCodec, VideoTools};
use facecore::{Distortion, FrameStorage};
use indicatif::{ProgressBar, ProgressStyle};
use ndarray::Array3;

struct Args {
    out: PathBuf,
    config: SyntheticConfig,
    frames: FrameStorage,
}

const USAGE: &str = "usage: synthetic_capture --out DIR [--frames N] [--width W --height H] \
[--seed S] [--noise SIGMA] [--texture-size T] [--triangles N] [--camera-distance M] \
[--motion-scale K] [--camera-gains] [--unmodelled] [--brow] [--distortion [K1,K2,P1,P2[,K3]]] \
[--video [h264|ffv1]] (--distortion alone: k1 -0.12, k2 0.03, p1 0.001, p2 0.001, k3 0)";

fn parse_args() -> Result<Args, String> {
    let mut out = None;
    let mut config = SyntheticConfig::default();
    let mut frames = None;
    let mut storage = FrameStorage::default();
    let mut it = std::env::args().skip(1).peekable();
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match a.as_str() {
            "--out" => out = Some(PathBuf::from(value("--out")?)),
            "--frames" => frames = Some(parse(&value("--frames")?, "--frames")?),
            "--width" => config.image_width = parse(&value("--width")?, "--width")?,
            "--height" => config.image_height = parse(&value("--height")?, "--height")?,
            "--seed" => config.seed = parse(&value("--seed")?, "--seed")?,
            "--noise" => config.noise_sigma = parse(&value("--noise")?, "--noise")?,
            "--texture-size" => {
                config.texture_size = parse(&value("--texture-size")?, "--texture-size")?;
            }
            "--triangles" => config.triangles = parse(&value("--triangles")?, "--triangles")?,
            "--camera-distance" => {
                config.camera_distance = parse(&value("--camera-distance")?, "--camera-distance")?;
            }
            "--motion-scale" => {
                config.motion_scale = parse(&value("--motion-scale")?, "--motion-scale")?;
            }
            "--camera-gains" => config.camera_gains = true,
            "--unmodelled" => config.unmodelled_deformation = true,
            "--brow" => config.brow_blendshape = true,
            "--distortion" => {
                let given = it.next_if(|v| !v.starts_with("--"));
                config.distortion = given.map_or(Ok(rig::TYPICAL_LENS), |v| distortion(&v))?;
            }
            "--video" => {
                let codec = match it.next_if(|v| !v.starts_with("--")).as_deref() {
                    None | Some("h264") => VideoCodec::default(),
                    Some("ffv1") => VideoCodec::Ffv1,
                    Some(other) => {
                        return Err(format!("--video: '{other}' is not h264 or ffv1\n{USAGE}"));
                    }
                };
                storage = FrameStorage::Video {
                    codec,
                    depth: BitDepth::Eight,
                    tools: VideoTools::from_env(),
                };
            }
            "-h" | "--help" => return Err(USAGE.into()),
            other => return Err(format!("unknown argument '{other}'\n{USAGE}")),
        }
    }
    if let Some(n) = frames {
        config = config
            .try_with_total_frames(n)
            .map_err(|e| format!("--frames {n}: {e}"))?;
    }
    let out = out.ok_or_else(|| format!("--out DIR is required\n{USAGE}"))?;
    Ok(Args {
        out,
        config,
        frames: storage,
    })
}

/// `K1,K2,P1,P2[,K3]` as a lens model.
fn distortion(s: &str) -> Result<Distortion, String> {
    let values = s
        .split(',')
        .map(|v| parse::<f64>(v.trim(), "--distortion"))
        .collect::<Result<Vec<_>, _>>()?;
    Distortion::from_opencv(&values).ok_or_else(|| {
        format!(
            "--distortion: {} values given; give K1,K2,P1,P2 or K1,K2,P1,P2,K3",
            values.len()
        )
    })
}

fn parse<T: std::str::FromStr>(s: &str, name: &str) -> Result<T, String> {
    s.parse()
        .map_err(|_| format!("{name}: '{s}' is not a valid value"))
}

/// Every camera (columns) at the middle frame of every clip (rows), each view scaled to at most
/// `cell_width` pixels wide, on a dark grid.
fn contact_sheet(actor: &SyntheticActor, cell_width: usize) -> Image {
    let cams = actor.rig.cameras.len();
    let (w, h) = (actor.config.image_width, actor.config.image_height);
    let step = w.div_ceil(cell_width).max(1);
    let (cw, ch) = (w / step, h / step);
    let gap = 4;
    let rows = actor.clips.len();
    let mut sheet =
        Array3::<f32>::from_elem((rows * (ch + gap) + gap, cams * (cw + gap) + gap, 3), 0.03);
    for (ri, clip) in actor.clips.iter().enumerate() {
        let views = actor.render((clip.first + clip.last) / 2);
        for (ci, img) in views.iter().enumerate() {
            let (y0, x0) = (gap + ri * (ch + gap), gap + ci * (cw + gap));
            for r in 0..ch {
                for c in 0..cw {
                    for k in 0..3 {
                        let mut acc = 0.0;
                        for dr in 0..step {
                            for dc in 0..step {
                                acc += img[[r * step + dr, c * step + dc, k]];
                            }
                        }
                        sheet[[y0 + r, x0 + c, k]] = acc / (step * step) as f32;
                    }
                }
            }
        }
    }
    sheet
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let actor = SyntheticActor::new(args.config)?;
    let bar = ProgressBar::new(actor.num_frames() as u64);
    bar.set_style(ProgressStyle::with_template(
        "{msg:>10} [{elapsed_precise}] {wide_bar} {pos}/{len} frames ({per_sec}, eta {eta})",
    )?);
    bar.set_message("rendering");
    // Staged into a fresh folder and renamed into place: a folder this tool did not write is
    // never overwritten, and an interrupted capture never looks complete.
    facecore::output::write_staged(&args.out, examples::pipeline::SYNTHETIC_TOOL, |dir| {
        actor.write_dataset_as(dir, actor.config.texture_size, &args.frames, |done, _| {
            bar.set_position(done as u64);
        })?;
        save_png(
            dir.join("contact_sheet.png"),
            &contact_sheet(&actor, 320),
            BitDepth::Eight,
        )
    })?;
    bar.finish_with_message("done");
    let n = actor.num_frames();
    println!(
        "wrote {} frames × {} cameras ({}×{}) and ground truth to {}",
        n,
        actor.rig.cameras.len(),
        actor.config.image_width,
        actor.config.image_height,
        args.out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    examples::cli::main_with("synthetic_capture", parse_args(), run)
}
