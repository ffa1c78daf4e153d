//! The last targets written to the board, kept across runs in a small JSON file
//! (`--state-file`, by default `bridge-state.json` beside the recordings):
//! `{"targets_deg":[servo1,servo2,servo3],"port":"/dev/ttyACM0","written_unix_s":1765960000}`.
//!
//! A board cannot limit the first move after power-up: it does not know where the servos are.
//! The servos rest where they were last sent (or at the safe pose, where the bridge parks them
//! when it stops), so that is where the next run's first move goes.

use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Saved {
    targets_deg: [f64; 3],
    port: String,
    written_unix_s: u64,
}

/// The targets in `path` (Servo1, Servo2, Servo3, deg); `None` when there is no such file.
/// An unreadable or malformed file is an error naming it (the first move must not guess).
pub fn load(path: &Path) -> Result<Option<[f64; 3]>, String> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let s: Saved =
        serde_json::from_str(&text).map_err(|e| format!("{}:{}: {e} (delete the file to make the first move to the safe pose)", path.display(), e.line()))?;
    if s.targets_deg.iter().any(|v| !v.is_finite()) {
        return Err(format!("{}: targets_deg must be finite numbers", path.display()));
    }
    Ok(Some(s.targets_deg))
}

/// Write `targets_deg` to `path` (to a temporary file, then renamed over it, so that a crash
/// leaves the old file or the new one, never half of one).
pub fn save(path: &Path, targets_deg: [f64; 3], port: &str) -> std::io::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let written_unix_s = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let text = serde_json::to_string(&Saved { targets_deg, port: port.to_string(), written_unix_s }).map_err(std::io::Error::other)?;
    // One temporary file per writer: the board thread and the stopping bridge may both save.
    static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = path.with_extension(format!("json.{}-{n}.tmp", std::process::id()));
    std::fs::write(&tmp, text + "\n")?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saved_targets_load_back_and_a_bad_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("state").join("bridge-state.json");
        assert_eq!(load(&p), Ok(None));
        save(&p, [-20.0, 160.0, 30.5], "/dev/ttyACM0").unwrap();
        assert_eq!(load(&p), Ok(Some([-20.0, 160.0, 30.5])));
        std::fs::write(&p, "{\"targets_deg\": [1, 2]}").unwrap();
        let e = load(&p).unwrap_err();
        assert!(e.contains("bridge-state.json:1"), "{e}");
    }
}
