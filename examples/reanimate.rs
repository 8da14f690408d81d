//! The end-to-end re-animation on the synthetic actor (no arguments) or on your own capture.
//!
//! ```text
//! cargo run --release --example reanimate -- [--out DIR] [--dataset DIR] [--sequence "..."]
//!     [--texture-size N] [--view yaw,pitch,distance | --orbit] [--fps F] [--speed-map PNG]
//!     [--render-size WxH] [--transition SECONDS] [--no-lighting-normalisation]
//!     [--refine-keyframes] [--no-gif]
//! ```
//! `--view yaw,pitch,distance` is in degrees and bounding radii of the mesh (e.g. `20,5,4`;
//! the orbit circles at 4.36 radii, the front view of `transition.png` is at 3.57), so the same
//! view frames a head in any world unit.
//! Bounds (`facecore::limits`, checked before any work): `--texture-size` 16 to 4096 and within
//! the memory the machine has free; `--render-size` at most 16384 a side and 64 Mpixel;
//! `--view` pitch within ±89° and distance between 1 and 1000 bounding radii of the head.
//! `--out` must be new, empty or an earlier output of `reanimate`: the last run's files are
//! removed before new ones are written, and a folder the tool did not create is never touched.
//!
//! `--no-lighting-normalisation` keeps each clip's own lighting instead of bringing every clip
//! to the first one's with a per-channel gain (then the transitions' dissolve carries it).
//! Writes to `out/` (or `--out`): `reanimation.gif`, `frames/render/*.png` (the free-viewpoint
//! renders), `frames/textures/*.png` (the output dynamic texture), `transition.png` (a hard cut
//! against the blended transition), `textures/` (the texture clips), `poses.json`,
//! `export/` (head.obj + head.mtl, head.glb, manifest.json) and `report.json`.

use std::path::PathBuf;
use std::process::ExitCode;

use examples::pipeline::{PipelineConfig, ViewMode, run};
use facecore::render::View;

const USAGE: &str = "usage: reanimate [--out DIR] [--dataset DIR] [--sequence \"neutral:1s smile talk:2s\"] \
[--texture-size N] [--view yaw,pitch,distance | --orbit] [--fps F] [--speed-map PNG] [--render-size WxH] [--transition SECONDS] [--no-lighting-normalisation] [--refine-keyframes] [--no-gif]";

fn parse_args() -> Result<PipelineConfig, String> {
    let mut cfg = PipelineConfig::default();
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .ok_or_else(|| format!("{name} needs a value\n{USAGE}"))
        };
        match a.as_str() {
            "--out" => cfg.out = PathBuf::from(value("--out")?),
            "--dataset" => cfg.dataset = Some(PathBuf::from(value("--dataset")?)),
            "--sequence" => cfg.sequence = value("--sequence")?,
            "--texture-size" => {
                let v = value("--texture-size")?;
                cfg.texture_size = v
                    .parse()
                    .map_err(|_| format!("--texture-size '{v}' is not a whole number"))?;
            }
            "--view" => {
                cfg.view = ViewMode::Fixed(
                    View::parse(&value("--view")?).map_err(|e| format!("--view: {e}"))?,
                );
            }
            "--orbit" => cfg.view = ViewMode::Orbit,
            "--fps" => {
                let v = value("--fps")?;
                let f: f64 = v
                    .parse()
                    .map_err(|_| format!("--fps '{v}' is not a number"))?;
                if !(f.is_finite() && f > 0.0) {
                    return Err(format!("--fps {f} must be positive"));
                }
                cfg.fps = Some(f);
            }
            "--speed-map" => cfg.speed_map = Some(PathBuf::from(value("--speed-map")?)),
            "--render-size" => {
                let v = value("--render-size")?;
                let (w, h) = v
                    .split_once('x')
                    .ok_or_else(|| format!("--render-size '{v}': expected WxH"))?;
                cfg.render_width = w
                    .parse()
                    .map_err(|_| format!("--render-size '{v}': bad width"))?;
                cfg.render_height = h
                    .parse()
                    .map_err(|_| format!("--render-size '{v}': bad height"))?;
                if cfg.render_width < 8 || cfg.render_height < 8 {
                    return Err(format!("--render-size '{v}': at least 8x8"));
                }
            }
            "--transition" => {
                let v = value("--transition")?;
                let secs: f64 = v
                    .parse()
                    .map_err(|_| format!("--transition '{v}' is not a number of seconds"))?;
                if !(secs.is_finite() && secs > 0.0) {
                    return Err(format!(
                        "--transition {secs} must be a positive number of seconds"
                    ));
                }
                cfg.transition_s = Some(secs);
            }
            "--no-gif" => cfg.gif = false,
            "--refine-keyframes" => cfg.refine_keyframes = true,
            "--no-lighting-normalisation" => cfg.normalise_lighting = false,
            "-h" | "--help" => return Err(USAGE.into()),
            other => return Err(format!("unknown argument '{other}'\n{USAGE}")),
        }
    }
    Ok(cfg)
}

fn main() -> ExitCode {
    examples::cli::main_with("reanimate", parse_args(), |cfg| {
        let r = run(&cfg)?;
        println!(
            "tracking: {:.3} px mean reprojection, jaw error {:.4}, {:.1} iterations/frame, {} lost",
            r.tracking.mean_reprojection_px,
            r.tracking.jaw_abs_err,
            r.tracking.mean_iterations,
            r.tracking.lost_frames
        );
        println!(
            "textures: {:.2} dB PSNR, seam jump {:.4} -> {:.4} ({:.1}x), flicker {:.4}",
            r.textures.psnr_db.unwrap_or(f64::NAN),
            r.textures.seam_jump_raw,
            r.textures.seam_jump_after,
            r.textures.seam_reduction,
            r.textures.label_flicker
        );
        println!(
            "transitions: {} blended, max change ratio {:.2} against the clips' own \
             ({:.2} against the shown parts of the clips; hard cut {:.2})",
            r.transitions.count,
            r.transitions.max_change_ratio,
            r.transitions.max_change_ratio_played,
            r.transitions.hard_cut_ratio
        );
        println!(
            "{} output frames in {:.1} s; wrote {}",
            r.transitions.output_frames,
            r.timings.total_s,
            cfg.out.display()
        );
        Ok::<(), examples::pipeline::PipelineError>(())
    })
}
