//! Commands that run other `catheter` commands (`train set`, `sim2real`): each step is the
//! command a lab would type, printed before it runs.

use anyhow::{bail, Context, Result};
use std::path::Path;
use std::time::Instant;

/// Run `catheter ARGS` (this program) to its end; with `log`, its output goes to that file
/// (and its last lines into the error if it fails) instead of this terminal. Returns its wall
/// time, s.
pub fn catheter(args: &[String], log: Option<&Path>) -> Result<f64> {
    let exe = std::env::current_exe().context("finding this program")?;
    eprintln!("catheter {}", args.join(" "));
    let mut c = std::process::Command::new(&exe);
    c.args(args);
    if let Some(p) = log {
        let f = std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?;
        c.stdout(f.try_clone()?).stderr(f);
    }
    let t = Instant::now();
    let st = c.status().with_context(|| format!("running {}", exe.display()))?;
    if !st.success() {
        let tail = log
            .and_then(|p| std::fs::read_to_string(p).ok())
            .map(|t| t.lines().rev().take(8).collect::<Vec<_>>().into_iter().rev().collect::<Vec<_>>().join("\n"));
        bail!("catheter {} failed ({st}){}", args.join(" "), tail.map(|t| format!(":\n{t}")).unwrap_or_default());
    }
    Ok(t.elapsed().as_secs_f64())
}

/// A JSON file (a step's output), read as it is: for a file passed through whole (a manifest
/// embeds it), not one whose fields are read ([`read_report`]).
pub fn read_json(p: &Path) -> Result<serde_json::Value> {
    let t = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&t).with_context(|| format!("{}: not JSON", p.display()))
}

/// A step's report, read into the type its command wrote it from
/// ([`catheter_wire::reports`]); an error names the file and the field that does not fit.
pub fn read_report<T: serde::de::DeserializeOwned>(p: &Path) -> Result<T> {
    let t = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    Ok(catheter_wire::reports::parse(&p.display().to_string(), &t)?)
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> String {
    p.display().to_string()
}

/// `args` as owned strings.
pub fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}
