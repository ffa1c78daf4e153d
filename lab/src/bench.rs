//! `catheter bench`: speed of the twin and of data collection.

use anyhow::Result;
use catheter_core::protocol::{self, ProtocolSet};
use catheter_core::rig::{ServoCommand, Twin};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Measure how fast the twin runs: one 10 Hz step (50 sub-steps of 2 ms) and the whole
/// default train set (160 trials) without writing files. Single-threaded.
#[derive(clap::Args)]
pub struct Args {
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<ExitCode> {
    // One step of the nominal twin, over a sweep that bends the catheter both ways.
    let mut twin = Twin::nominal(1);
    let n = 20_000;
    let t = Instant::now();
    let mut sink = 0.0;
    for k in 0..n {
        let phase = (k % 520) as f64;
        let a1 = if phase < 260.0 { -175.0 + phase } else { 85.0 - (phase - 260.0) };
        sink += twin.step(ServoCommand::new(a1, 40.0))[0];
    }
    let step_us = t.elapsed().as_secs_f64() * 1e6 / n as f64;
    std::hint::black_box(sink);

    let specs = protocol::generate(ProtocolSet::Train, ProtocolSet::Train.default_trials(), 1);
    let t = Instant::now();
    let mut twin = Twin::nominal(1);
    let samples: usize = specs.iter().map(|s| twin.run_trial(s).samples.len()).sum();
    let collect_s = t.elapsed().as_secs_f64();

    println!("twin step (10 Hz, 50 sub-steps)   {step_us:8.1} us");
    println!("twin steps per second             {:8.0}", 1e6 / step_us);
    println!("default train set (160 trials)    {collect_s:8.2} s for {samples} samples (settling included)");
    if let Some(p) = &a.json {
        crate::write_json(
            p,
            &serde_json::json!({
                "twin_step_us": step_us,
                "twin_steps_per_s": 1e6 / step_us,
                "collect_train_s": collect_s,
                "collect_train_samples": samples,
            }),
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
