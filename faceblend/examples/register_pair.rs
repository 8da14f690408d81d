//! Registers two textures (eq. 21) and reports the residuals, the iterations and, given the
//! ground truth, the end-point error — e.g. on the peers' own `flow.py` pair, written by
//! `benches/peer_pair.py`, for a comparison with OpenCV's DIS on the very same images.
//!
//! ```text
//! register_pair FIRST.png LAST.png [--truth TRUTH.f32] [--mask MASK.png] [--out FIELD.f32]
//!               [--spacing S] [--lambda L] [--levels N] [--iterations N]
//!               [--first-mesh-iterations N] [--fine-iterations N]
//!               [--cg-tolerance T] [--energy-tolerance T] [--cg-max-iterations N]
//!               [--noise-level S] [--no-affine]
//!               [--min-level-spacing S] [--finest-level N] [--mesh-levels N]
//!               [--sparse-min-spacing S] [--repeats N]
//! ```
//!
//! The options override [`RegistrationConfig`]'s defaults; `--repeats N` registers N times and
//! reports the median time.
//!
//! `FIRST` is `T_first`, `LAST` is `T_last`; the field `d` found satisfies
//! `T_first(x) ≈ T_last(x + d(x))`. `TRUTH` and `FIELD` are little-endian `f32`, row-major
//! `(height, width, 2)`, `(x, y)` per texel. `MASK` marks the valid texels (non-zero); all are
//! valid without it. The end-point error is reported over the valid texels and over the
//! interior (16 texels from the border dropped, as `flow.py` does).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use faceblend::facecore::image::{load_image, write_atomic};
use faceblend::ndarray::{Array2, Array3};
use faceblend::test_pair::mean_endpoint_error;
use faceblend::{RegistrationConfig, register};

struct Args {
    first: PathBuf,
    last: PathBuf,
    truth: Option<PathBuf>,
    mask: Option<PathBuf>,
    out: Option<PathBuf>,
    repeats: usize,
    cfg: RegistrationConfig,
}

const USAGE: &str = "usage: register_pair FIRST.png LAST.png [--truth TRUTH.f32] [--mask MASK.png] [--out FIELD.f32] [--spacing S] [--lambda L] [--levels N] [--iterations N] [--first-mesh-iterations N] [--fine-iterations N] [--cg-tolerance T] [--energy-tolerance T] [--cg-max-iterations N] [--noise-level S] [--no-affine] [--min-level-spacing S] [--finest-level N] [--mesh-levels N] [--sparse-min-spacing S] [--repeats N]";

/// The value of option `name` as a number.
fn number<T: std::str::FromStr>(name: &str, v: String) -> Result<T, String>
where
    T::Err: std::fmt::Display,
{
    v.parse().map_err(|e| format!("{name} {v}: {e}"))
}

fn parse() -> Result<Args, String> {
    let mut it = std::env::args().skip(1);
    let mut pos = Vec::new();
    let (mut truth, mut mask, mut out) = (None, None, None);
    let mut repeats = 1;
    let mut cfg = RegistrationConfig::default();
    while let Some(a) = it.next() {
        let mut value = || it.next().ok_or(format!("{a} needs a value; {USAGE}"));
        match a.as_str() {
            "--truth" => truth = Some(PathBuf::from(value()?)),
            "--mask" => mask = Some(PathBuf::from(value()?)),
            "--out" => out = Some(PathBuf::from(value()?)),
            "--spacing" => cfg.spacing = number(&a, value()?)?,
            "--lambda" => cfg.lambda = number(&a, value()?)?,
            "--levels" => cfg.levels = number(&a, value()?)?,
            "--iterations" => cfg.iterations = number(&a, value()?)?,
            "--fine-iterations" => cfg.fine_iterations = number(&a, value()?)?,
            "--first-mesh-iterations" => cfg.first_mesh_iterations = number(&a, value()?)?,
            "--cg-tolerance" => cfg.cg_tolerance = number(&a, value()?)?,
            "--energy-tolerance" => cfg.energy_tolerance = number(&a, value()?)?,
            "--cg-max-iterations" => cfg.cg_max_iterations = number(&a, value()?)?,
            "--noise-level" => cfg.noise_level = number(&a, value()?)?,
            "--no-affine" => cfg.global_affine = false,
            "--min-level-spacing" => cfg.min_level_spacing = number(&a, value()?)?,
            "--finest-level" => cfg.finest_level = number(&a, value()?)?,
            "--mesh-levels" => cfg.mesh_levels = number(&a, value()?)?,
            "--sparse-min-spacing" => cfg.sparse_min_spacing = number(&a, value()?)?,
            "--repeats" => repeats = number(&a, value()?)?,
            "-h" | "--help" => return Err(USAGE.into()),
            _ if a.starts_with("--") => return Err(format!("unknown option {a}; {USAGE}")),
            _ => pos.push(PathBuf::from(a)),
        }
    }
    let [first, last] = <[PathBuf; 2]>::try_from(pos)
        .map_err(|p| format!("two textures needed, {} given; {USAGE}", p.len()))?;
    Ok(Args {
        first,
        last,
        truth,
        mask,
        out,
        repeats,
        cfg,
    })
}

/// A `(h, w, 2)` field from little-endian `f32` bytes.
fn read_field(path: &PathBuf, h: usize, w: usize) -> Result<Array3<f32>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if bytes.len() != h * w * 2 * 4 {
        return Err(format!(
            "{}: {} bytes, a {w}×{h} field of (x, y) f32 pairs has {}",
            path.display(),
            bytes.len(),
            h * w * 8
        ));
    }
    let v: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Array3::from_shape_vec((h, w, 2), v).map_err(|e| e.to_string())
}

fn run() -> Result<(), String> {
    let a = parse()?;
    let first = load_image(&a.first).map_err(|e| e.to_string())?;
    let last = load_image(&a.last).map_err(|e| e.to_string())?;
    let (h, w, _) = first.dim();
    let mask = match &a.mask {
        Some(p) => {
            let m = load_image(p).map_err(|e| e.to_string())?;
            if (m.dim().0, m.dim().1) != (h, w) {
                return Err(format!(
                    "{}: {}×{} mask for {w}×{h} textures",
                    p.display(),
                    m.dim().1,
                    m.dim().0
                ));
            }
            Array2::from_shape_fn((h, w), |(r, c)| m[[r, c, 0]] > 0.0)
        }
        None => Array2::from_elem((h, w), true),
    };
    // Read before the long work, so that a wrong file fails at once.
    let truth = a.truth.as_ref().map(|p| read_field(p, h, w)).transpose()?;
    // The median of `--repeats` runs (each the same computation), as the peer script times.
    let mut times = Vec::with_capacity(a.repeats);
    let mut reg = None;
    for _ in 0..a.repeats {
        let t = Instant::now();
        reg = Some(register(&last, &first, &mask, &a.cfg).map_err(|e| e.to_string())?);
        times.push(t.elapsed().as_secs_f64());
    }
    let reg = reg.ok_or("--repeats must be at least 1")?;
    times.sort_by(f64::total_cmp);
    let secs = times[times.len() / 2];
    let r = &reg.report;
    println!(
        "{w}×{h}: registered in {:.1} ms (median of {}), {} Gauss-Newton iterations ({} of the affine fit), rms {:.5} -> {:.5}",
        secs * 1e3,
        times.len(),
        r.iterations,
        r.affine_iterations,
        r.rms_before,
        r.rms_after
    );
    for l in &r.levels {
        println!(
            "  level {}: {} GN, {} CG iterations, stop {:?}",
            l.level, l.iterations, l.cg_iterations, l.stop
        );
    }
    let field = reg.field(a.cfg.par);
    if let Some(truth) = truth {
        let zero = Array3::zeros(truth.dim());
        let interior = Array2::from_shape_fn((h, w), |(r, c)| {
            mask[[r, c]]
                && (16..h.saturating_sub(16)).contains(&r)
                && (16..w.saturating_sub(16)).contains(&c)
        });
        println!(
            "end-point error {:.4} px (interior {:.4} px; zero field {:.4} px)",
            mean_endpoint_error(&field, &truth, &mask),
            mean_endpoint_error(&field, &truth, &interior),
            mean_endpoint_error(&zero, &truth, &mask)
        );
    }
    if let Some(p) = &a.out {
        let bytes: Vec<u8> = field.iter().flat_map(|v| v.to_le_bytes()).collect();
        write_atomic(p, &bytes).map_err(|e| e.to_string())?;
        println!("field written to {}", p.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("register_pair: {e}");
            ExitCode::FAILURE
        }
    }
}
