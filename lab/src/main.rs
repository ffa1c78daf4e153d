//! `catheter`: the lab's command line over `catheter-core`.

mod bench;
mod check;
mod collect;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Magnetic catheter lab: collect trial logs from the physics twin, check logs, benchmark.
///
/// Trial logs are the paper's CSV (timestamp,Servo1,Servo2,Servo3,X,Y; s, deg, mm), one file
/// per trial. Every command that measures something takes --json FILE for machine-readable
/// results.
#[derive(Parser)]
#[command(name = "catheter", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Collect(collect::Args),
    Check(check::Args),
    Bench(bench::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Collect(a) => collect::run(a),
        Command::Check(a) => check::run(a),
        Command::Bench(a) => bench::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Write `value` as pretty JSON to `path`.
pub(crate) fn write_json(path: &std::path::Path, value: &serde_json::Value) -> anyhow::Result<()> {
    use anyhow::Context;
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}
