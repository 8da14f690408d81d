//! Long fuzz campaigns over every parser and loader (see the `tools` crate docs).
//!
//! ```text
//! cargo run --release -p tools --example fuzz -- [--cases N] [--seed S] [--target NAME]
//! ```
//! Prints, per target, the cases run, accepted, refused and panicked and the time taken; exits
//! with 1 when any case panicked (its input is written to `fuzz-panic-<target>.bin`).

use std::process::ExitCode;

use tools::fuzz::{Target, fuzz};

const USAGE: &str =
    "usage: fuzz [--cases N] [--seed S] [--target obj|rig|clips|fiducials|poses|request|mrf|png]";

struct Args {
    cases: u64,
    seed: u64,
    targets: Vec<Target>,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        cases: 100_000,
        seed: 1,
        targets: Target::ALL.to_vec(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .ok_or_else(|| format!("{name} needs a value\n{USAGE}"))
        };
        match a.as_str() {
            "--cases" => {
                let v = value("--cases")?;
                args.cases = v
                    .parse()
                    .map_err(|_| format!("--cases '{v}' is not a whole number"))?;
            }
            "--seed" => {
                let v = value("--seed")?;
                args.seed = v
                    .parse()
                    .map_err(|_| format!("--seed '{v}' is not a whole number"))?;
            }
            "--target" => {
                let v = value("--target")?;
                args.targets = vec![
                    Target::from_name(&v)
                        .ok_or_else(|| format!("unknown target '{v}'\n{USAGE}"))?,
                ];
            }
            "-h" | "--help" => return Err(USAGE.into()),
            other => return Err(format!("unknown argument '{other}'\n{USAGE}")),
        }
    }
    Ok(args)
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let mut failed = false;
    println!(
        "{:<10} {:>10} {:>10} {:>10} {:>7} {:>9} {:>12}",
        "target", "cases", "accepted", "refused", "panics", "seconds", "cases/s"
    );
    for t in args.targets {
        let s = fuzz(t, args.cases, args.seed);
        println!(
            "{:<10} {:>10} {:>10} {:>10} {:>7} {:>9.1} {:>12.0}",
            t.name(),
            s.cases,
            s.accepted,
            s.refused,
            s.panics,
            s.seconds,
            s.cases as f64 / s.seconds.max(1e-9)
        );
        if let Some((input, msg)) = &s.first_panic {
            failed = true;
            let path = format!("fuzz-panic-{}.bin", t.name());
            let _ = std::fs::write(&path, input);
            println!("  first panic: {msg} (input written to {path})");
        }
    }
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
