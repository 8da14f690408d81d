//! Builds the dynamic texture of every annotated clip of a capture dataset (paper §4.3).
//!
//! ```text
//! cargo run --release --example build_textures -- --dataset DIR [--poses poses.json] --out OUT
//!     [--size 1024] [--truth TRUE_DIR]
//! ```
//!
//! Writes `OUT/<index>_<label>/000000.png …` with `clip.json` per clip (a
//! `facecore::TextureClip`), `OUT/labels_contact_sheet.png` (per clip: its first texture frame
//! beside its label map, one colour per camera, black where no camera sees the surface) and
//! `OUT/textures_report.json` (energy, label flicker, seam jumps, lighting gain and timings
//! per clip), all from one `facetex::write_texture_clips` call. Without `--poses` the dataset's
//! `groundtruth.json` is used. `DIR/still_texture.png`, when present, fills the texels no camera
//! sees. Every clip is brought to the lighting of the first clip's first frame.
//!
//! `OUT` is an output folder of this tool (`facecore::OutputDir`): a folder it did not create is
//! refused, and a second run removes the first one's clips before writing its own. `--size` is
//! bounded by `facecore::limits` (16 to 4096, and the memory estimate for the rig).
//!
//! Where the true textures are known — `--truth TRUE_DIR`, or `DIR/true_textures/`, holding
//! `NNNNNN.png` per source frame — the report also holds `psnr_db`: the mean PSNR of the
//! textures (before the lighting gain) against them over the texels seen by some camera; a
//! missing truth frame is an error.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use facecore::image::{BitDepth, Image, load_rgb, save_png, write_atomic};
use facecore::{Dataset, Pose};
use facetex::{ClipEvent, ClipsConfig, ClipsJob, NO_LABEL, write_texture_clips};
use indicatif::{ProgressBar, ProgressStyle};

const USAGE: &str = "usage: build_textures --dataset DIR [--poses poses.json] --out OUT [--size 1024] [--truth TRUE_DIR] [--coarsening N]";

/// Colours of the cameras in the label contact sheet (cycled beyond eight cameras).
const CAMERA_COLOURS: [[f32; 3]; 8] = [
    [0.90, 0.30, 0.25],
    [0.25, 0.65, 0.95],
    [0.35, 0.80, 0.35],
    [0.95, 0.80, 0.25],
    [0.70, 0.40, 0.90],
    [0.25, 0.85, 0.80],
    [0.95, 0.55, 0.75],
    [0.60, 0.60, 0.60],
];

/// Side of a contact-sheet tile in pixels.
const TILE: usize = 256;

struct Args {
    dataset: PathBuf,
    poses: Option<PathBuf>,
    out: PathBuf,
    size: usize,
    truth: Option<PathBuf>,
    /// `PoissonConfig::coarsening` (0 = by size, 1 = exact).
    coarsening: usize,
}

fn parse_args() -> Result<Args, String> {
    let (mut dataset, mut poses, mut out, mut size, mut truth) = (None, None, None, 1024, None);
    let mut coarsening = 0;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .ok_or_else(|| format!("{name} needs a value\n{USAGE}"))
        };
        match a.as_str() {
            "--dataset" => dataset = Some(PathBuf::from(value("--dataset")?)),
            "--poses" => poses = Some(PathBuf::from(value("--poses")?)),
            "--out" => out = Some(PathBuf::from(value("--out")?)),
            "--truth" => truth = Some(PathBuf::from(value("--truth")?)),
            "--size" => {
                let v = value("--size")?;
                size = v
                    .parse()
                    .map_err(|_| format!("--size: '{v}' is not a positive integer"))?;
            }
            "--coarsening" => {
                let v = value("--coarsening")?;
                coarsening = v
                    .parse()
                    .map_err(|_| format!("--coarsening: '{v}' is not a whole number"))?;
            }
            "-h" | "--help" => return Err(USAGE.into()),
            other => return Err(format!("unknown argument '{other}'\n{USAGE}")),
        }
    }
    Ok(Args {
        dataset: dataset.ok_or_else(|| format!("--dataset DIR is required\n{USAGE}"))?,
        poses,
        out: out.ok_or_else(|| format!("--out OUT is required\n{USAGE}"))?,
        size,
        truth,
        coarsening,
    })
}

/// The label map coloured per camera.
fn label_image(labels: &[u16], size: usize) -> Image {
    Image::from_shape_fn((size, size, 3), |(r, c, k)| {
        let l = labels[r * size + c];
        if l == NO_LABEL {
            0.0
        } else {
            CAMERA_COLOURS[l as usize % CAMERA_COLOURS.len()][k]
        }
    })
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let ds = Dataset::open(&args.dataset)?;
    let k = ds.mesh.blendshapes.len();
    let pose_file = match &args.poses {
        Some(p) => facecore::pose::PoseFile::load(p, k)?,
        None => ds.ground_truth()?.ok_or_else(|| {
            format!(
                "{}: no --poses given and no groundtruth.json in the dataset; track it first (poses.json)",
                args.dataset.display()
            )
        })?,
    };
    if let Some(t) = &args.truth
        && !t.is_dir()
    {
        return Err(format!(
            "--truth {}: no such folder (it should hold NNNNNN.png per source frame)",
            t.display()
        )
        .into());
    }
    let spans = ds.spans();
    // One pose per source frame; frames outside every clip are never read, so a pose file
    // that leaves them out is fine.
    let poses: Vec<Pose> = (0..ds.num_frames)
        .map(|f| {
            match (
                pose_file.pose_at(f),
                ds.clips.iter().find(|c| c.span.contains(f)),
            ) {
                (Some(p), _) => Ok(p),
                (None, None) => Ok(Pose::identity(k)),
                (None, Some(c)) => Err(format!(
                    "no pose for frame {f} (clip '{}', clips.txt line {}) in the pose file",
                    c.span.label, c.line
                )),
            }
        })
        .collect::<Result<_, _>>()?;
    let truth_dir = args
        .truth
        .clone()
        .or_else(|| Some(args.dataset.join("true_textures")).filter(|p| p.is_dir()));
    facecore::limits::check_texture_size(
        args.size,
        ds.rig.len(),
        facecore::limits::available_memory_bytes(),
    )?;
    // The still texture decodes, before any long work.
    ds.still_texture()?;
    let out = facecore::OutputDir::create(&args.out, "build_textures")?;
    // Every clip's folder is this run's (the last run's are removed first).
    for (index, span) in spans.iter().enumerate() {
        out.claim_dir(facetex::clip_dir(
            std::path::Path::new(""),
            index,
            &span.label,
        )?)?;
    }
    let mut cfg = ClipsConfig::default();
    cfg.texture.poisson.coarsening = args.coarsening;
    let coarsening = cfg.texture.poisson.coarsening_for(args.size, args.size);
    let job = ClipsJob {
        poses: &poses,
        spans: &spans,
        build: None,
        out_dir: &args.out,
    };
    let bar = ProgressBar::new(2 * job.frames() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:24} [{bar:40}] {pos}/{len} passes·frames ({eta})")
            .map_err(|e| e.to_string())?
            .progress_chars("=> "),
    );
    // The true texture of a source frame, resized to the texture size when it has another.
    let mut truth = truth_dir.map(|td| {
        move |f: usize, size: usize| -> Result<Image, facecore::BoxError> {
            let t = load_rgb(td.join(facecore::clip::frame_file_name(f)))?;
            Ok(if t.dim() == (size, size, 3) {
                t
            } else {
                facecore::image::resize_bilinear(&t.view(), size, size)?
            })
        }
    });
    let mut sheet_tiles: Vec<(Image, Image)> = Vec::new();
    let written = write_texture_clips(
        &ds,
        args.size,
        cfg,
        &job,
        truth.as_mut().map(|t| t as &mut facetex::TruthFn<'_>),
        |event| {
            bar.inc(1);
            if let ClipEvent::Written { clip, output } = event {
                bar.set_message(format!("{clip:02}_{}", spans[clip].label));
                if output.frame == 0 {
                    let labels = label_image(output.texel_labels, args.size);
                    sheet_tiles.push((output.texture.clone(), labels));
                }
            }
        },
    )?;
    bar.finish_with_message("done");
    write_contact_sheet(&out.claim_file("labels_contact_sheet.png")?, &sheet_tiles)?;
    let clips_json: Vec<_> = written
        .built()
        .map(|(w, c)| {
            let (span, r) = (&spans[w.index], &c.build);
            serde_json::json!({
                "clip": w.clip.dir.file_name().map(|s| s.to_string_lossy().into_owned()),
                "label": span.label.as_str(),
                "first": span.first,
                "last": span.last,
                "frames": r.frames,
                "energy": r.labelling.energy,
                "energy_unary": r.labelling.unary,
                "energy_seam": r.labelling.seam,
                "energy_temporal": r.labelling.temporal,
                "label_flicker": r.labelling.label_flicker,
                "label_flicker_max": r.labelling.label_flicker_max,
                "seam_jump_raw": r.seam_jump_raw,
                "seam_jump_colour_matched": r.seam_jump_before,
                "seam_jump_after": r.seam_jump_after,
                "hole_texels": r.hole_texels,
                "lighting_gain": c.lighting.gains(),
                "psnr_db": c.psnr.mean(),
                "max_frame_change": c.max_frame_change,
                "labelling_s": r.labelling_s,
                "texturing_s": r.texturing_s,
                "reading_s": r.reading_s,
                "texturing_ms_per_frame": 1e3 * r.texturing_s / (r.frames.max(1) as f64),
            })
        })
        .collect();
    let summary = written.summary();
    let report = serde_json::json!({
        "dataset": args.dataset.display().to_string(),
        "poses": args.poses.as_ref().map_or("groundtruth.json".to_string(), |p| p.display().to_string()),
        "texture_size": args.size,
        "poisson_coarsening": coarsening,
        "frames": summary.frames,
        "psnr_db": summary.psnr_db,
        "seam_jump_before": summary.seam_jump_raw,
        "seam_jump_after": summary.seam_jump_after,
        "label_flicker": summary.label_flicker,
        "energy": summary.energy,
        "clips": clips_json,
    });
    write_atomic(
        out.claim_file("textures_report.json")?,
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    out.finish()?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

/// Writes the contact sheet: one row per clip, its first texture beside its label map.
fn write_contact_sheet(
    path: &Path,
    tiles: &[(Image, Image)],
) -> Result<(), Box<dyn std::error::Error>> {
    if tiles.is_empty() {
        return Ok(());
    }
    let mut sheet = Image::zeros((TILE * tiles.len(), 2 * TILE, 3));
    for (row, (tex, lab)) in tiles.iter().enumerate() {
        for (col, img) in [tex, lab].into_iter().enumerate() {
            let small = facecore::image::resize_bilinear(&img.view(), TILE, TILE)?;
            for r in 0..TILE {
                for c in 0..TILE {
                    for k in 0..3 {
                        sheet[[row * TILE + r, col * TILE + c, k]] = small[[r, c, k]];
                    }
                }
            }
        }
    }
    save_png(path, &sheet, BitDepth::Eight)?;
    Ok(())
}

fn main() -> ExitCode {
    examples::cli::main_with("build_textures", parse_args(), |args| run(&args))
}
