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
//! `OUT/textures_report.json` (energy, label flicker, seam jumps and timings per clip).
//! Without `--poses` the dataset's `groundtruth.json` is used. `DIR/still_texture.png`, when
//! present, fills the texels no camera sees.
//!
//! `OUT` is an output folder of this tool (`facecore::OutputDir`): a folder it did not create is
//! refused, and a second run removes the first one's clips before writing its own. `--size` is
//! bounded by `facecore::limits` (16 to 4096, and the memory estimate for the rig).
//!
//! Where the true textures are known — `--truth TRUE_DIR`, or `DIR/true_textures/`, holding
//! `NNNNNN.png` per source frame — the report also holds `psnr_db`: the mean PSNR of the
//! textures against them over the texels seen by some camera.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use facecore::clip::TextureClip;
use facecore::image::{BitDepth, Image, load_rgb, psnr, save_png, write_atomic};
use facecore::ndarray::Array2;
use facecore::{Dataset, Pose};
use facetex::{NO_LABEL, Stage, TextureBuilder, TextureConfig};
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

/// Bilinear resampling of an image to `size × size` (for a still texture of another size).
fn resample(img: &Image, size: usize) -> Image {
    let (h, w, ch) = img.dim();
    let mut out = Image::zeros((size, size, ch));
    let mut px = vec![0.0f32; ch];
    for r in 0..size {
        for c in 0..size {
            let x = (c as f64 + 0.5) * w as f64 / size as f64 - 0.5;
            let y = (r as f64 + 0.5) * h as f64 / size as f64 - 0.5;
            facecore::image::sample_bilinear_clamped(&img.view(), x, y, &mut px);
            for k in 0..ch {
                out[[r, c, k]] = px[k];
            }
        }
    }
    out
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
    if let Some(t) = &args.truth {
        if !t.is_dir() {
            return Err(format!(
                "--truth {}: no such folder (it should hold NNNNNN.png per source frame)",
                t.display()
            )
            .into());
        }
    }
    let truth_dir = args
        .truth
        .clone()
        .or_else(|| Some(args.dataset.join("true_textures")).filter(|p| p.is_dir()));
    facecore::limits::check_texture_size(
        args.size,
        ds.rig.len(),
        facecore::limits::available_memory_bytes(),
    )?;
    // Every pose of every clip, and the still texture, before any long work.
    for ann in &ds.clips {
        if let Some(f) = (ann.span.first..=ann.span.last).find(|&f| pose_file.pose_at(f).is_none())
        {
            return Err(format!(
                "no pose for frame {f} (clip '{}', clips.txt line {}) in the pose file",
                ann.span.label, ann.line
            )
            .into());
        }
    }
    let still = ds.still_texture()?;
    let out = facecore::OutputDir::create(&args.out, "build_textures")?;
    let mut cfg = TextureConfig::default();
    cfg.poisson.coarsening = args.coarsening;
    let coarsening = cfg.poisson.coarsening_for(args.size, args.size);
    let mut builder = TextureBuilder::new(&ds.mesh, &ds.rig, args.size, cfg)?;
    if let Some(still) = still {
        let still = if still.dim().0 == args.size && still.dim().1 == args.size {
            still
        } else {
            resample(&still, args.size)
        };
        builder.set_still_texture(still)?;
    }
    let total: usize = ds.clips.iter().map(|c| c.span.len()).sum();
    let bar = ProgressBar::new(2 * total as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:24} [{bar:40}] {pos}/{len} passes·frames ({eta})")
            .map_err(|e| e.to_string())?
            .progress_chars("=> "),
    );
    let mut sheet_tiles: Vec<(Image, Image)> = Vec::new();
    let mut clips_json = Vec::new();
    let (mut psnr_sum, mut psnr_n) = (0.0f64, 0usize);
    let (mut jump_before, mut jump_after, mut flicker, mut energy, mut frames_done) =
        (0.0, 0.0, 0.0, 0.0, 0usize);
    for (index, ann) in ds.clips.iter().enumerate() {
        let span = &ann.span;
        let poses: Vec<Pose> = (span.first..=span.last)
            .map(|f| {
                pose_file.pose_at(f).ok_or_else(|| {
                    format!(
                        "no pose for frame {f} (clip '{}', clips.txt line {}) in the pose file",
                        span.label, ann.line
                    )
                })
            })
            .collect::<Result<_, _>>()?;
        // The label is a safe folder name (checked when clips.txt was read).
        let dir = out.claim_dir(format!("{index:02}_{}", span.label))?;
        let mut clip = TextureClip::create(&dir, span, args.size, args.size)?;
        bar.set_message(format!("{index:02}_{}", span.label));
        let mut first_tile = None;
        let (mut clip_psnr, mut clip_psnr_n) = (0.0f64, 0usize);
        let mut io_error: Option<facecore::CoreError> = None;
        let report = builder.build_clip(
            &poses,
            |i| Ok(ds.read_frame(span.first + i)?),
            |f| {
                if let Err(e) = clip.push_frame(f.texture, BitDepth::Eight) {
                    io_error = Some(e);
                    return Err(facetex::TexError::InvalidParameter {
                        name: "output",
                        message: "writing a texture frame failed".into(),
                    });
                }
                if f.frame == 0 {
                    first_tile = Some((f.texture.clone(), label_image(f.texel_labels, args.size)));
                }
                if let Some(td) = &truth_dir {
                    let p = td.join(facecore::clip::frame_file_name(span.first + f.frame));
                    if let Ok(t) = load_rgb(&p) {
                        let t = if t.dim() == f.texture.dim() {
                            t
                        } else {
                            resample(&t, args.size)
                        };
                        let mask = Array2::from_shape_fn((args.size, args.size), |(r, c)| {
                            f.texel_labels[r * args.size + c] != NO_LABEL
                        });
                        let v = psnr(&f.texture.view(), &t.view(), Some(&mask));
                        if v.is_finite() {
                            clip_psnr += v;
                            clip_psnr_n += 1;
                        }
                    }
                }
                Ok(())
            },
            |_stage: Stage, _| bar.inc(1),
        );
        if let Some(e) = io_error {
            return Err(e.into());
        }
        let report = report?;
        clip.finish()?;
        if let Some(t) = first_tile {
            sheet_tiles.push(t);
        }
        let n = report.frames as f64;
        jump_before += report.seam_jump_raw * n;
        jump_after += report.seam_jump_after * n;
        flicker += report.labelling.label_flicker * n;
        energy += report.labelling.energy;
        frames_done += report.frames;
        psnr_sum += clip_psnr;
        psnr_n += clip_psnr_n;
        clips_json.push(serde_json::json!({
            "clip": dir.file_name().map(|s| s.to_string_lossy().into_owned()),
            "label": span.label.as_str(),
            "first": span.first,
            "last": span.last,
            "frames": report.frames,
            "energy": report.labelling.energy,
            "energy_unary": report.labelling.unary,
            "energy_seam": report.labelling.seam,
            "energy_temporal": report.labelling.temporal,
            "label_flicker": report.labelling.label_flicker,
            "label_flicker_max": report.labelling.label_flicker_max,
            "seam_jump_raw": report.seam_jump_raw,
            "seam_jump_colour_matched": report.seam_jump_before,
            "seam_jump_after": report.seam_jump_after,
            "hole_texels": report.hole_texels,
            "psnr_db": (clip_psnr_n > 0).then(|| clip_psnr / clip_psnr_n as f64),
            "labelling_s": report.labelling_s,
            "texturing_s": report.texturing_s,
            "reading_s": report.reading_s,
            "texturing_ms_per_frame": 1e3 * report.texturing_s / n.max(1.0),
        }));
    }
    bar.finish_with_message("done");
    write_contact_sheet(&out.claim_file("labels_contact_sheet.png")?, &sheet_tiles)?;
    let nf = frames_done.max(1) as f64;
    let report = serde_json::json!({
        "dataset": args.dataset.display().to_string(),
        "poses": args.poses.as_ref().map_or("groundtruth.json".to_string(), |p| p.display().to_string()),
        "texture_size": args.size,
        "poisson_coarsening": coarsening,
        "frames": frames_done,
        "psnr_db": (psnr_n > 0).then(|| psnr_sum / psnr_n as f64),
        "seam_jump_before": jump_before / nf,
        "seam_jump_after": jump_after / nf,
        "label_flicker": flicker / nf,
        "energy": energy,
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
            let small = resample(img, TILE);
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
