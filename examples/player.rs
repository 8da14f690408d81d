//! The interactive player: change the performance and the viewpoint live (the paper's GUI, §6).
//!
//! ```text
//! cargo run --release --example reanimate            # makes out/ (about a minute)
//! cargo run --release --example player -- [DIR] [--dataset DIR] [--request "smile talk:2s"]
//!     [--size WxH] [--headless --script "0s smile; 2s talk; 3.5s orbit 30" --frames N --out DIR]
//! ```
//! DIR is a `reanimate --out` folder (default `out/`). In the window: one button per label
//! (click: play it next; shift-click or `+`: queue it), a request field, drag to orbit, scroll to
//! zoom, double-click (or R) to reset the view, space to play/pause, → to step, H for the hard
//! cut, S to save the view as PNG, and the timeline (click to seek). `--headless` writes the
//! frames the window would show, one per output frame, to `--out`.

#[path = "player/app.rs"]
mod app;

use std::path::PathBuf;
use std::process::ExitCode;

use examples::player::{
    PlayerError, PlayerFolder, Session, SessionConfig, WaitPolicy, parse_script, png_sink,
    run_headless,
};

const USAGE: &str = "usage: player [DIR] [--dataset DIR] [--request \"smile talk:2s\"] [--size WxH] \
[--headless --script \"0s smile; 2s talk; 3.5s orbit 30\" --frames N --out DIR]";

#[derive(Debug)]
struct Args {
    dir: PathBuf,
    dataset: Option<PathBuf>,
    request: Option<String>,
    width: usize,
    height: usize,
    headless: bool,
    script: String,
    frames: usize,
    out: Option<PathBuf>,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        dir: PathBuf::from("out"),
        dataset: None,
        request: None,
        width: 640,
        height: 480,
        headless: false,
        script: String::new(),
        frames: 0,
        out: None,
    };
    let mut it = std::env::args().skip(1);
    let mut dir_given = false;
    while let Some(arg) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .ok_or_else(|| format!("{name} needs a value\n{USAGE}"))
        };
        match arg.as_str() {
            "--dataset" => a.dataset = Some(PathBuf::from(value("--dataset")?)),
            "--request" => a.request = Some(value("--request")?),
            "--size" => {
                let v = value("--size")?;
                let (w, h) = v
                    .split_once('x')
                    .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
                    .ok_or_else(|| format!("--size '{v}': expected WxH, e.g. 640x480"))?;
                a.width = w;
                a.height = h;
            }
            "--headless" => a.headless = true,
            "--script" => a.script = value("--script")?,
            "--frames" => {
                let v = value("--frames")?;
                a.frames = v
                    .parse()
                    .map_err(|_| format!("--frames '{v}' is not a whole number"))?;
            }
            "--out" => a.out = Some(PathBuf::from(value("--out")?)),
            "-h" | "--help" => return Err(USAGE.into()),
            s if s.starts_with("--") => return Err(format!("unknown option '{s}'\n{USAGE}")),
            s if !dir_given => {
                a.dir = PathBuf::from(s);
                dir_given = true;
            }
            s => return Err(format!("one folder only, found a second: '{s}'\n{USAGE}")),
        }
    }
    if a.headless && (a.out.is_none() || a.frames == 0) {
        return Err(format!(
            "--headless needs --frames N (N ≥ 1) and --out DIR\n{USAGE}"
        ));
    }
    Ok(a)
}

fn run(a: Args) -> Result<(), PlayerError> {
    let folder = PlayerFolder::open(&a.dir, a.dataset.as_deref())?;
    for s in &folder.skipped {
        eprintln!("player: clip {s} has no texture frames and is left out");
    }
    eprint!("player: loading {} texture clips", folder.clips.len());
    let content = folder.packed_content(|_| eprint!("."))?;
    eprintln!();
    let db = folder.database()?;
    let planner = facegraph::Planner::new(
        &db,
        facegraph::PlannerConfig {
            fps: Some(folder.fps),
            ..facegraph::PlannerConfig::default()
        },
    );
    let first = a
        .request
        .as_deref()
        .map(facegraph::Request::parse)
        .transpose()?;
    let config = SessionConfig {
        width: a.width,
        height: a.height,
        wait: if a.headless {
            WaitPolicy::Block
        } else {
            WaitPolicy::Hold
        },
        ..SessionConfig::default()
    };
    let mut session = Session::new(&content, &planner, first.as_ref(), config)?;
    if a.headless {
        let events = parse_script(&a.script)?;
        let out = a.out.unwrap_or_else(|| PathBuf::from("player_frames"));
        let report = run_headless(&mut session, &events, a.frames, png_sink(&out)?)?;
        for r in &report.rejected {
            eprintln!("player: {r}");
        }
        println!("wrote {} frames to {}", report.shown.len(), out.display());
        return Ok(());
    }
    let save_dir = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
    let options = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default()
            .with_inner_size([a.width as f32 + 260.0, a.height as f32 + 90.0])
            .with_title("facereanim player"),
        ..Default::default()
    };
    eframe::run_native(
        "facereanim player",
        options,
        Box::new(move |_cc| {
            Ok(Box::new(app::PlayerApp::new(
                session,
                app::Clock::Real,
                save_dir,
            )))
        }),
    )
    .map_err(|e| PlayerError::InvalidSetting {
        name: "window",
        message: format!("could not open the window ({e}); use --headless without a display"),
    })
}

fn main() -> ExitCode {
    examples::cli::main_with("player", parse_args(), run)
}
