//! Writes the synthetic actor's neutral, evenly lit texture (the "still camera" texture) as a
//! PNG, e.g. as the face texture of a registration pair with a known field
//! (`benches/peer_pair.py --image`), so that faceblend and OpenCV's DIS register the very same
//! face texture.
//!
//! ```text
//! cargo run --release -p tools --example actor_texture -- OUT.png [--size N]
//! ```

use std::process::ExitCode;

use facecore::image::{BitDepth, save_png};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};

const USAGE: &str = "usage: actor_texture OUT.png [--size N]";

fn run() -> Result<(), String> {
    let mut it = std::env::args().skip(1);
    let (mut out, mut size) = (None, 1024usize);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--size" => {
                let v = it.next().ok_or(format!("--size needs a value; {USAGE}"))?;
                size = v
                    .parse()
                    .map_err(|_| format!("--size '{v}' is not a whole number; {USAGE}"))?;
            }
            "-h" | "--help" => return Err(USAGE.into()),
            _ if a.starts_with("--") => return Err(format!("unknown option {a}; {USAGE}")),
            _ => out = Some(a),
        }
    }
    let out = out.ok_or(format!("no output file; {USAGE}"))?;
    let actor = SyntheticActor::new(SyntheticConfig::default()).map_err(|e| e.to_string())?;
    save_png(&out, &actor.still_texture(size), BitDepth::Eight).map_err(|e| e.to_string())?;
    println!("{size}² actor texture written to {out}");
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("actor_texture: {e}");
            ExitCode::FAILURE
        }
    }
}
