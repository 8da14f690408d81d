//! Tracks the head pose and blendshape weights (the jaw, and any `blendshapes/*.obj`) of a
//! capture dataset (paper §4.2) and scores it against `groundtruth.json` when the folder has
//! one, every weight's error printed by name.
//!
//! ```sh
//! cargo run --release --example track -- --dataset DIR [--out poses.json] [--keyframe N]
//!     [--lost interpolate|hold|fail]
//! ```
//! Every keyframe of `DIR/fiducials.json` is fitted to its fiducials and every frame is tracked
//! from the nearer keyframe (`--keyframe N`: from that keyframe alone). Lost frames get a pose by
//! the `--lost` policy (default: interpolated between the nearest good frames) and are listed.
//! Poses are written in the schema of `groundtruth.json` (default `DIR/poses.json`); with ground
//! truth the figures are printed and written to `track_report.json` beside the poses.

use std::path::PathBuf;
use std::time::Instant;

use facecore::Dataset;
use facecore::pose::PoseFile;
use facetrack::{CaptureOptions, LostFramePolicy, Tracker, TrackerConfig, TrackingScore};
use indicatif::{ProgressBar, ProgressStyle};

const USAGE: &str = "usage: track --dataset DIR [--out poses.json] [--keyframe FRAME] [--lost interpolate|hold|fail]";
/// Frames of the drift windows (first and last frames tracked).
const DRIFT_WINDOW: usize = 30;

struct Args {
    dataset: PathBuf,
    out: Option<PathBuf>,
    keyframe: Option<usize>,
    lost: LostFramePolicy,
}

fn parse_args() -> Result<Args, String> {
    let mut args = std::env::args().skip(1);
    let (mut dataset, mut out, mut keyframe) = (None, None, None);
    let mut lost = LostFramePolicy::default();
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().ok_or(format!("{name} needs a value\n{USAGE}"));
        match a.as_str() {
            "--dataset" => dataset = Some(PathBuf::from(value("--dataset")?)),
            "--out" => out = Some(PathBuf::from(value("--out")?)),
            "--keyframe" => {
                let v = value("--keyframe")?;
                keyframe = Some(
                    v.parse()
                        .map_err(|_| format!("--keyframe: '{v}' is not a frame number"))?,
                );
            }
            "--lost" => {
                lost = match value("--lost")?.as_str() {
                    "interpolate" => LostFramePolicy::Interpolate,
                    "hold" => LostFramePolicy::HoldLast,
                    "fail" => LostFramePolicy::Fail,
                    v => return Err(format!("--lost: '{v}' is not interpolate, hold or fail")),
                }
            }
            "-h" | "--help" => return Err(USAGE.into()),
            other => return Err(format!("unknown argument '{other}'\n{USAGE}")),
        }
    }
    Ok(Args {
        dataset: dataset.ok_or(format!("--dataset is required\n{USAGE}"))?,
        out,
        keyframe,
        lost,
    })
}

fn main() {
    if let Err(e) = run() {
        eprintln!("track: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let ds = Dataset::open(&args.dataset)?;
    let keyframes: Vec<_> = match args.keyframe {
        Some(f) => vec![
            ds.keyframes
                .iter()
                .find(|k| k.frame == f)
                .ok_or(format!("fiducials.json has no keyframe at frame {f}"))?
                .clone(),
        ],
        None => ds.keyframes.clone(),
    };
    if keyframes.is_empty() {
        return Err(
            "the dataset has no fiducials.json: tracking needs a keyframe with fiducial points"
                .into(),
        );
    }
    let out = args.out.unwrap_or_else(|| ds.root.join("poses.json"));
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty())
        && !dir.is_dir()
    {
        return Err(format!("--out: folder {} does not exist", dir.display()).into());
    }
    let mut tracker = Tracker::new(&ds.mesh, &ds.rig, TrackerConfig::default())?;
    let bar = ProgressBar::new(ds.num_frames as u64);
    bar.set_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} frames, {per_sec}, eta {eta} {msg}",
    )?);
    let started = Instant::now();
    let options = CaptureOptions {
        lost_policy: args.lost,
        ..CaptureOptions::default()
    };
    let capture = tracker.track_capture(
        ds.num_frames,
        keyframes,
        |f| Ok(ds.read_frame(f)?),
        &options,
        |p| {
            bar.set_position(p.done as u64);
            if !p.report.is_tracked() {
                bar.set_message(format!("frame {} lost", p.frame));
            }
        },
    )?;
    bar.finish();
    let secs = started.elapsed().as_secs_f64();
    for k in &capture.keyframes {
        if let Some(fit) = &k.fit {
            println!(
                "keyframe {}: reprojection rms {:.3} px, max {:.3} px ({} iterations)",
                k.frame, fit.rms_px, fit.max_px, fit.iterations
            );
        }
    }
    let lost = capture.lost();
    println!(
        "tracked {} frames in {secs:.1} s ({:.1} fps including frame reading), {:.2} Gauss-Newton iterations per frame, {} lost",
        capture.tracked(),
        capture.tracked() as f64 / secs,
        capture.mean_iterations(),
        lost.len()
    );
    for f in lost.iter().map(|&f| &capture.frames[f]) {
        println!(
            "frame {} lost ({:?}), pose {:?}",
            f.frame, f.report.verdict, f.source
        );
    }
    let poses = capture.poses();
    PoseFile::from_poses(poses.iter().enumerate()).save(&out)?;
    println!("wrote {}", out.display());

    let Some(truth) = ds.ground_truth()? else {
        return Ok(());
    };
    let score = TrackingScore::of_capture(&ds.mesh, &ds.rig, &capture, &truth);
    let drift = score.drift(DRIFT_WINDOW);
    let weights = score.weight_errors();
    let jaw = score.weight_error(facecore::dataset::JAW_BLENDSHAPE);
    let report = serde_json::json!({
        "mean_reprojection_px": score.mean_px,
        "max_reprojection_px": score.max_px,
        "worst_frame_px": score.worst_frame_px,
        "jaw_abs_err": jaw.as_ref().map(|w| w.mean_abs_err),
        "jaw_max_err": jaw.as_ref().map(|w| w.max_abs_err),
        "weights": weights,
        "mean_iterations": capture.mean_iterations(),
        "lost_frames": lost.len(),
        "lost_frame_indices": lost,
        "lost_policy": format!("{:?}", capture.lost_policy),
        "frames": capture.frames.len(),
        "keyframes": capture.keyframes.iter().map(|k| k.frame).collect::<Vec<_>>(),
        "keyframe_fiducial_rms_px": capture.keyframes.iter().map(|k| k.fit.as_ref().map(|f| f.rms_px)).collect::<Vec<_>>(),
        "drift_window": drift.map(|d| d.window),
        "first_window_mean_px": drift.map(|d| d.first_px),
        "last_window_mean_px": drift.map(|d| d.last_px),
        "seconds": secs,
        "per_frame_mean_px": score.per_frame_px.iter().map(|e| e.1).collect::<Vec<f64>>(),
    });
    println!(
        "vs ground truth ({} frames): mean {:.4} px, max {:.4} px",
        score.frames, score.mean_px, score.max_px
    );
    for w in &weights {
        println!(
            "  weight {}: |err| mean {:.4} (max {:.4})",
            w.name, w.mean_abs_err, w.max_abs_err
        );
    }
    if let Some(d) = drift {
        println!(
            "drift: first {w} {:.4} px, last {w} {:.4} px",
            d.first_px,
            d.last_px,
            w = d.window
        );
    }
    let report_path = out.with_file_name("track_report.json");
    facecore::image::write_atomic(
        &report_path,
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    println!("wrote {}", report_path.display());
    Ok(())
}
