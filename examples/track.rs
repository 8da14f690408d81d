//! Tracks the head pose and jaw of a capture dataset (paper §4.2) and scores it against
//! `groundtruth.json` when the folder has one.
//!
//! ```sh
//! cargo run --release --example track -- --dataset DIR [--out poses.json] [--keyframe N]
//! ```
//! The keyframe is the first entry of `DIR/fiducials.json` (or `--keyframe N` to choose another
//! one by frame). Its pose is fitted to the fiducials, then the clip is tracked forward and
//! backward from it. Poses are written in the schema of `groundtruth.json` (default
//! `DIR/poses.json`; lost frames are left out and listed); with ground truth the figures are
//! printed and written to `track_report.json` beside the poses.

use std::path::PathBuf;
use std::time::Instant;

use facecore::pose::PoseFile;
use facecore::{Dataset, Pose};
use facetrack::{
    SequenceOptions, TrackedFrame, Tracker, TrackerConfig, Verdict, vertex_reprojection_error,
};
use indicatif::{ProgressBar, ProgressStyle};

const USAGE: &str = "usage: track --dataset DIR [--out poses.json] [--keyframe FRAME]";
/// Frames of the drift windows (first and last frames tracked).
const DRIFT_WINDOW: usize = 30;

struct Args {
    dataset: PathBuf,
    out: Option<PathBuf>,
    keyframe: Option<usize>,
}

fn parse_args() -> Result<Args, String> {
    let mut args = std::env::args().skip(1);
    let (mut dataset, mut out, mut keyframe) = (None, None, None);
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
            "-h" | "--help" => return Err(USAGE.into()),
            other => return Err(format!("unknown argument '{other}'\n{USAGE}")),
        }
    }
    Ok(Args {
        dataset: dataset.ok_or(format!("--dataset is required\n{USAGE}"))?,
        out,
        keyframe,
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
    let kf = match args.keyframe {
        Some(f) => ds
            .keyframes
            .iter()
            .find(|k| k.frame == f)
            .ok_or(format!("fiducials.json has no keyframe at frame {f}"))?,
        None => ds.keyframes.first().ok_or(
            "the dataset has no fiducials.json: tracking needs a keyframe with fiducial points",
        )?,
    }
    .clone();
    // The output's folder must exist before the long work, not after it.
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| ds.root.join("poses.json"));
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !parent.is_dir() {
        return Err(format!(
            "--out {}: the folder {} does not exist; create it first",
            out.display(),
            parent.display()
        )
        .into());
    }
    if out.is_dir() {
        return Err(format!(
            "--out {} is a folder; give a file name such as poses.json",
            out.display()
        )
        .into());
    }
    let mut tracker = Tracker::new(&ds.mesh, &ds.rig, TrackerConfig::default())?;
    let kf_frames = ds.read_frame(kf.frame)?;
    let fit = tracker.init_from_fiducials(&kf, &kf_frames)?;
    println!(
        "keyframe {}: {} fiducials, reprojection rms {:.3} px, max {:.3} px ({} iterations)",
        kf.frame,
        kf.points.len(),
        fit.rms_px,
        fit.max_px,
        fit.iterations
    );
    for (index, px) in &fit.dropped {
        let p = &kf.points[*index];
        println!(
            "  dropped fiducial {index} (camera '{}', vertex {}): {px:.1} px off",
            p.camera, p.vertex
        );
    }
    let n = ds.num_frames;
    let bar = ProgressBar::new(n as u64);
    bar.set_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} frames, {per_sec}, eta {eta} {msg}",
    )?);
    bar.inc(1);
    let anchors = SequenceOptions {
        anchors: ds
            .keyframes
            .iter()
            .filter(|k| k.frame != kf.frame)
            .cloned()
            .collect(),
    };
    let started = Instant::now();
    let mut progress = |_done: usize, frame: usize, rep: &facetrack::FrameReport| {
        bar.inc(1);
        if !rep.is_tracked() {
            bar.set_message(format!("frame {frame} lost"));
        }
    };
    let forward = tracker.track_sequence(
        kf.frame + 1..n,
        &fit.pose,
        |f| ds.read_frame(f),
        &anchors,
        &mut progress,
    )?;
    // Backward from the keyframe (re-installing it: anchors may have moved the reference).
    tracker.set_keyframe(&kf_frames, &fit.pose)?;
    let backward = tracker.track_sequence(
        (0..kf.frame).rev(),
        &fit.pose,
        |f| ds.read_frame(f),
        &anchors,
        &mut progress,
    )?;
    bar.finish();
    let secs = started.elapsed().as_secs_f64();
    let keyframe_report = TrackedFrame {
        frame: kf.frame,
        report: facetrack::FrameReport {
            pose: Some(fit.pose.clone()),
            estimate: fit.pose.clone(),
            verdict: Verdict::Keyframe,
            iterations: 0,
            residual_rms: 0.0,
            inlier_fraction: 1.0,
            pixels: 0,
            levels: Vec::new(),
        },
    };
    let mut frames: Vec<TrackedFrame> = backward
        .frames
        .into_iter()
        .chain([keyframe_report])
        .chain(forward.frames)
        .collect();
    frames.sort_by_key(|f| f.frame);
    let tracked: Vec<&TrackedFrame> = frames
        .iter()
        .filter(|f| f.report.verdict != Verdict::Keyframe)
        .collect();
    let lost: Vec<usize> = frames
        .iter()
        .filter(|f| !f.report.is_tracked())
        .map(|f| f.frame)
        .collect();
    let mean_iterations = tracked
        .iter()
        .map(|f| f.report.iterations as f64)
        .sum::<f64>()
        / tracked.len().max(1) as f64;
    println!(
        "tracked {} frames in {secs:.1} s ({:.1} fps including frame reading), {mean_iterations:.2} Gauss-Newton iterations per frame, {} lost",
        tracked.len(),
        tracked.len() as f64 / secs,
        lost.len()
    );
    if !lost.is_empty() {
        println!("lost frames: {lost:?}");
    }
    let poses: Vec<(usize, &Pose)> = frames
        .iter()
        .filter_map(|f| f.report.pose.as_ref().map(|p| (f.frame, p)))
        .collect();
    PoseFile::from_poses(poses.iter().copied()).save(&out)?;
    println!("wrote {}", out.display());

    let Some(truth) = ds.ground_truth()? else {
        return Ok(());
    };
    let mut per_frame = Vec::new();
    let (mut max_px, mut jaw_sum, mut jaw_max, mut jaw_n) = (0.0f64, 0.0, 0.0f64, 0usize);
    for f in &frames {
        let (Some(p), Some(t)) = (f.report.pose.as_ref(), truth.pose_at(f.frame)) else {
            continue;
        };
        let e = vertex_reprojection_error(&ds.mesh, &ds.rig, &t, p);
        max_px = max_px.max(e.max_px);
        per_frame.push((f.frame, e.mean_px));
        for (a, b) in p.blend.iter().zip(&t.blend) {
            let d = (a - b).abs();
            jaw_sum += d;
            jaw_max = jaw_max.max(d);
            jaw_n += 1;
        }
    }
    let mean_px = per_frame.iter().map(|e| e.1).sum::<f64>() / per_frame.len().max(1) as f64;
    let jaw_abs_err = jaw_sum / jaw_n.max(1) as f64;
    let w = DRIFT_WINDOW.min(per_frame.len() / 2).max(1);
    let window = |s: &[(usize, f64)]| s.iter().map(|e| e.1).sum::<f64>() / s.len().max(1) as f64;
    let (first, last) = (
        window(&per_frame[..w.min(per_frame.len())]),
        window(&per_frame[per_frame.len().saturating_sub(w)..]),
    );
    let report = serde_json::json!({
        "mean_reprojection_px": mean_px,
        "max_reprojection_px": max_px,
        "jaw_abs_err": jaw_abs_err,
        "jaw_max_err": jaw_max,
        "mean_iterations": mean_iterations,
        "lost_frames": lost.len(),
        "lost_frame_indices": lost,
        "frames": frames.len(),
        "keyframe": kf.frame,
        "keyframe_fiducial_rms_px": fit.rms_px,
        "drift_window": w,
        "first_window_mean_px": first,
        "last_window_mean_px": last,
        "seconds": secs,
        "per_frame_mean_px": per_frame.iter().map(|e| e.1).collect::<Vec<f64>>(),
    });
    println!(
        "vs ground truth: mean {mean_px:.4} px, max {max_px:.4} px, jaw |err| mean {jaw_abs_err:.4} (max {jaw_max:.4}); drift: first {w} {first:.4} px, last {w} {last:.4} px"
    );
    let report_path = out.with_file_name("track_report.json");
    facecore::image::write_atomic(
        &report_path,
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    println!("wrote {}", report_path.display());
    Ok(())
}
