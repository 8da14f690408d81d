//! The command-line shell every example shares: parse, run, and map the outcome to an exit code.

use std::fmt::Display;
use std::process::ExitCode;

/// Runs an example: a bad command line (`args` is `Err` with the message and usage) prints it and
/// exits with 2; an error from `run` prints `name: error` and exits with 1.
pub fn main_with<A, E: Display>(
    name: &str,
    args: Result<A, String>,
    run: impl FnOnce(A) -> Result<(), E>,
) -> ExitCode {
    let args = match args {
        Ok(a) => a,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {e}");
            ExitCode::FAILURE
        }
    }
}
