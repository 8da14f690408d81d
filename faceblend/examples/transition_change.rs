//! Diagnoses the per-frame change of blended transitions on the output of the `reanimate`
//! example: re-blends every transition of a run from its clip textures with a chosen dissolve
//! and warp ramp, and prints the per-frame mean absolute change inside each window against the
//! largest inside the clips (the pipeline's `max_change_ratio`, over all texels here, since the
//! texel-validity mask is not written out).
//!
//! `transition_change OUT SCHEDULE [fast slow warp]`, where `SCHEDULE` is a text digest of
//! `OUT/export/manifest.json` (lines `T from_clip from_frame to_clip to_frame start len` and
//! `F clip frame [transition in_clip in_frame step len warp dissolve]`), `warp` one of
//! `planner`, `linear`, `zero`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use faceblend::facecore::image::load_image;
use faceblend::facecore::{FrameRef, Image, TransitionStep};
use faceblend::ndarray::{Array2, Array3};
use faceblend::{AutoSpeedConfig, DissolveConfig, SpeedMap, TransitionBlender, TransitionConfig};

fn mean_abs_diff(a: &Image, b: &Image) -> f64 {
    let s: f64 = a
        .iter()
        .zip(b.iter())
        .map(|(x, y)| f64::from((x - y).abs()))
        .sum();
    s / a.len() as f64
}

struct Frames {
    dirs: Vec<PathBuf>,
    cache: HashMap<(usize, usize), Image>,
}

impl Frames {
    fn get(&mut self, clip: usize, frame: usize) -> Image {
        self.cache
            .entry((clip, frame))
            .or_insert_with(|| {
                load_image(self.dirs[clip].join(format!("{frame:06}.png")))
                    .unwrap_or_else(|e| panic!("clip {clip} frame {frame}: {e}"))
            })
            .clone()
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = Path::new(&args[1]);
    let sched = std::fs::read_to_string(&args[2]).expect("schedule digest");
    let fast: f64 = args.get(3).and_then(|v| v.parse().ok()).unwrap_or(4.0);
    let slow: f64 = args.get(4).and_then(|v| v.parse().ok()).unwrap_or(40.0);
    let warp = args.get(5).map_or("planner", String::as_str);
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(out.join("textures"))
        .expect("textures folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    let mut frames = Frames {
        dirs,
        cache: HashMap::new(),
    };
    let mut transitions = Vec::new();
    let mut recipes = Vec::new();
    for line in sched.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let u = |i: usize| f[i].parse::<usize>().expect("integer");
        match f[0] {
            "T" => transitions.push((u(1), u(2), u(3), u(4))),
            _ if f.len() > 3 => recipes.push((
                u(1),
                u(2),
                Some(TransitionStep {
                    transition: u(3),
                    incoming: FrameRef {
                        clip: u(4),
                        frame: u(5),
                    },
                    step: u(6),
                    len: u(7),
                    warp_progress: f[8].parse().expect("float"),
                    dissolve_progress: f[9].parse().expect("float"),
                }),
            )),
            _ => recipes.push((u(1), u(2), None)),
        }
    }
    let mut cfg = TransitionConfig {
        dissolve: DissolveConfig {
            fast_frames: fast,
            slow_frames: slow,
        },
        ..TransitionConfig::default()
    };
    if let Some(l) = args.get(6).and_then(|v| v.parse().ok()) {
        cfg.registration.lambda = l;
    }
    let mut blenders: HashMap<usize, TransitionBlender> = HashMap::new();
    let mut prev: Option<Image> = None;
    let (mut max_clip, mut max_trans) = (0.0f64, 0.0f64);
    let mut line = String::new();
    if warp == "diff" {
        // Each transition pair: mean |B − A|, and the same after removing the per-channel mean
        // difference (a global colour offset) and after a per-channel gain.
        for &(fc, ff, tc, tf) in &transitions {
            let a = frames.get(fc, ff);
            let b = frames.get(tc, tf);
            let ch = a.dim().2;
            let n = (a.len() / ch) as f64;
            let mean = |img: &Image, k: usize| {
                img.iter()
                    .skip(k)
                    .step_by(ch)
                    .map(|&v| f64::from(v))
                    .sum::<f64>()
                    / n
            };
            let ma: Vec<f64> = (0..ch).map(|k| mean(&a, k)).collect();
            let mb: Vec<f64> = (0..ch).map(|k| mean(&b, k)).collect();
            let (mut d0, mut d1, mut d2) = (0.0, 0.0, 0.0);
            for (idx, (&x, &y)) in a.iter().zip(b.iter()).enumerate() {
                let k = idx % ch;
                let (x, y) = (f64::from(x), f64::from(y));
                d0 += (y - x).abs();
                d1 += (y - mb[k] - (x - ma[k])).abs();
                d2 += (y - x * mb[k] / ma[k]).abs();
            }
            let t = a.len() as f64;
            println!(
                "{fc}:{ff} -> {tc}:{tf}: mean |B-A| {:.4}, offset removed {:.4}, gain removed {:.4}; channel means {ma:.3?} -> {mb:.3?}",
                d0 / t,
                d1 / t,
                d2 / t
            );
        }
        return;
    }
    if warp == "raw" {
        // The clips' own per-frame change, every clip frame to the next.
        for c in 0..frames.dirs.len() {
            let n = std::fs::read_dir(&frames.dirs[c]).map_or(0, |d| {
                d.filter(|e| {
                    e.as_ref()
                        .is_ok_and(|e| e.path().extension().is_some_and(|x| x == "png"))
                })
                .count()
            });
            let mut v = String::new();
            for f in 1..n {
                let d = mean_abs_diff(&frames.get(c, f), &frames.get(c, f - 1));
                v.push_str(&format!(" {:.2}", d * 1e3));
            }
            println!("clip {c} ({}): change ×1e3:{v}", frames.dirs[c].display());
        }
        return;
    }
    for (k, (clip, frame, step)) in recipes.iter().enumerate() {
        let primary = frames.get(*clip, *frame);
        let tex = match step {
            None => primary,
            Some(s) => {
                let b = blenders.entry(s.transition).or_insert_with(|| {
                    let (fc, ff, tc, tf) = transitions[s.transition];
                    let a = frames.get(fc, ff);
                    let b = frames.get(tc, tf);
                    let (h, w, _) = a.dim();
                    let mask = Array2::from_elem((h, w), true);
                    let bl = TransitionBlender::with_automatic_speed(
                        &a,
                        &b,
                        &mask,
                        &AutoSpeedConfig::default(),
                        &cfg,
                    )
                    .expect("blender");
                    let f = bl.field();
                    let mags: Vec<f32> = f
                        .as_slice()
                        .unwrap_or(&[])
                        .chunks(2)
                        .map(|v| v[0].hypot(v[1]))
                        .collect();
                    let r = bl.report().expect("registered");
                    println!(
                        "transition {}: |d| mean {:.3} max {:.3} texels; grey rms {:.4} -> {:.4}",
                        s.transition,
                        mags.iter().sum::<f32>() / mags.len() as f32,
                        mags.iter().fold(0.0f32, |m, &v| m.max(v)),
                        r.rms_before,
                        r.rms_after
                    );
                    if warp == "zero" {
                        let sp = SpeedMap::automatic(&a, &b, &mask, &AutoSpeedConfig::default())
                            .expect("speed");
                        TransitionBlender::from_field(Array3::zeros((h, w, 2)), 3, &sp, &cfg)
                            .expect("blender")
                    } else {
                        bl
                    }
                });
                let mut st = s.clone();
                if warp == "linear" {
                    st.warp_progress = st.dissolve_progress;
                }
                let inc = frames.get(s.incoming.clip, s.incoming.frame);
                b.blend(&primary, &inc, &st).expect("blend")
            }
        };
        if let Some(p) = &prev {
            let d = mean_abs_diff(&tex, p);
            let in_tr = step.is_some() || (k > 0 && recipes[k - 1].2.is_some());
            if in_tr {
                max_trans = max_trans.max(d);
                line.push_str(&format!(" {:.2}", d * 1e3));
            } else {
                max_clip = max_clip.max(d);
                if !line.is_empty() {
                    println!("window ending at {k}: change ×1e3:{line}");
                    line.clear();
                }
            }
        }
        prev = Some(tex);
    }
    println!(
        "fast {fast} slow {slow} warp {warp}: max in transitions {:.5}, in clips {:.5}, ratio {:.3}",
        max_trans,
        max_clip,
        max_trans / max_clip
    );
}
