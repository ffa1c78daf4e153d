//! `catheter`: the lab's command line over `catheter-core`.

mod bench;
mod calibrate;
mod check;
mod collect;
mod collect_rig;
mod convert;
mod diagnose;
mod diagnose_bench;
mod diagnose_bench_report;
mod lstm;
mod model_set;
mod rig_client;
mod rl;
mod run;
mod sanity;
mod select;
mod sim2real;
mod subcommand;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Magnetic catheter lab: collect trial logs from the physics twin, check them, train and
/// validate the LSTM surrogate, move its weights to and from PyTorch, train the DQN and TD3
/// controllers on it, evaluate them (regulation, path following) on the surrogate or the twin,
/// replay the playground's share links, diagnose the sim-to-real gap and calibrate the
/// surrogate to it, benchmark.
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
    Convert(convert::Args),
    Bench(bench::Args),
    #[command(subcommand)]
    Train(TrainCmd),
    #[command(subcommand)]
    Validate(ValidateCmd),
    #[command(subcommand)]
    Export(ExportCmd),
    #[command(subcommand)]
    Import(ImportCmd),
    #[command(subcommand)]
    Eval(EvalCmd),
    Run(run::Args),
    Diagnose(diagnose::Args),
    Calibrate(calibrate::Args),
    DiagnoseBench(diagnose_bench::Args),
    Sim2real(sim2real::Args),
}

/// Evaluate controllers (the paper's Table IV and path following).
#[derive(Subcommand)]
enum EvalCmd {
    Regulation(rl::RegulationArgs),
    Path(rl::PathArgs),
}

/// Train a model.
#[derive(Subcommand)]
enum TrainCmd {
    Lstm(Box<lstm::TrainArgs>),
    Dqn(rl::DqnArgs),
    Td3(rl::Td3Args),
    Set(model_set::Args),
}

/// Validate a model on trial logs (the paper's tables I-III and the hysteresis test).
#[derive(Subcommand)]
enum ValidateCmd {
    Lstm(lstm::ValidateArgs),
}

/// Export a model's weights for PyTorch (safetensors).
#[derive(Subcommand)]
enum ExportCmd {
    Lstm(lstm::ExportArgs),
}

/// Import weights trained in PyTorch (safetensors) as a model file.
#[derive(Subcommand)]
enum ImportCmd {
    Lstm(lstm::ImportArgs),
}

fn main() -> ExitCode {
    // Die quietly when the reader of our output goes away (`catheter eval ... | head`), as
    // command-line tools do, instead of panicking on the failed write.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Collect(a) => collect::run(a),
        Command::Check(a) => check::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Train(TrainCmd::Lstm(a)) => lstm::run_train(*a),
        Command::Train(TrainCmd::Dqn(a)) => rl::run_train(rl::Algorithm::Dqn(a)),
        Command::Train(TrainCmd::Td3(a)) => rl::run_train(rl::Algorithm::Td3(a)),
        Command::Train(TrainCmd::Set(a)) => model_set::run(a),
        Command::Eval(EvalCmd::Regulation(a)) => rl::run_regulation(a),
        Command::Eval(EvalCmd::Path(a)) => rl::run_path(a),
        Command::Run(a) => run::run(a),
        Command::Diagnose(a) => diagnose::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::DiagnoseBench(a) => diagnose_bench::run(a),
        Command::Sim2real(a) => sim2real::run(a),
        Command::Validate(ValidateCmd::Lstm(a)) => lstm::run_validate(a),
        Command::Export(ExportCmd::Lstm(a)) => lstm::run_export(a),
        Command::Import(ImportCmd::Lstm(a)) => lstm::run_import(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Run `python tools/<script> <args>` (a peer's benchmark, e.g. PyTorch or SB3) and read the
/// last line it prints as JSON.
pub(crate) fn python_json(python: &std::path::Path, script: &str, args: &[&str]) -> anyhow::Result<serde_json::Value> {
    use anyhow::{bail, Context};
    let path = format!("{}/../tools/{script}", env!("CARGO_MANIFEST_DIR"));
    eprintln!("running {} {path} ...", python.display());
    let out = std::process::Command::new(python).arg(&path).args(args).output().with_context(|| format!("running {}", python.display()))?;
    if !out.status.success() {
        bail!("{} {path} failed ({}): {}", python.display(), out.status, String::from_utf8_lossy(&out.stderr).trim());
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).with_context(|| format!("reading the last line of {path}'s output: {line:?}"))
}

/// `--rig-params FILE`: another rig's geometry ([`catheter_core::rig::geometry`]).
pub(crate) fn parse_rig_geometry(path: &str) -> Result<catheter_core::rig::geometry::RigGeometry, catheter_core::rig::geometry::GeometryError> {
    catheter_core::rig::geometry::RigGeometry::read(std::path::Path::new(path))
}

/// Write `value` as pretty JSON to `path`.
pub(crate) fn write_json(path: &std::path::Path, value: &serde_json::Value) -> anyhow::Result<()> {
    use anyhow::Context;
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}
