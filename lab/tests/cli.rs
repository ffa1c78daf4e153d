//! `catheter collect` and `catheter check` end to end on a small set.

use std::process::Command;

fn catheter() -> Command {
    Command::new(env!("CARGO_BIN_EXE_catheter"))
}

#[test]
fn collect_then_check_then_catch_a_corrupted_log() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("set");
    let o = catheter().args(["collect", "--out"]).arg(&out).args(["--trials", "4", "--seed", "3", "--effects", "hysteresis,latency:steps=2"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("wrote 4 trials"), "{stdout}");
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("collect.json")).unwrap()).unwrap();
    assert_eq!(meta["effects"], "hysteresis:mu=0.02:creep=1.5:creep_s=0.5,latency:steps=2");
    assert_eq!(meta["trials"].as_array().unwrap().len(), 4);

    let json = dir.path().join("check.json");
    let o = catheter().arg("check").arg(&out).arg("--json").arg(&json).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(s["summary"]["trials"], 4);

    // The same seed again refuses to overwrite; --force does.
    let o = catheter().args(["collect", "--out"]).arg(&out).args(["--trials", "4"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--force"));

    // Corrupt one row: check names the file, line and column, and fails.
    let mut files: Vec<_> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().unwrap() == "csv").collect();
    files.sort();
    let text = std::fs::read_to_string(&files[1]).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[5] = lines[5].replacen(',', ",x", 4);
    std::fs::write(&files[1], lines.join("\n") + "\n").unwrap();
    let o = catheter().arg("check").arg(&out).output().unwrap();
    assert!(!o.status.success());
    let stdout = String::from_utf8_lossy(&o.stdout);
    let want = format!("error: {}:6: column", files[1].display());
    assert!(stdout.contains(&want), "{stdout}");
}

#[test]
fn bad_effects_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let o = catheter().args(["collect", "--out"]).arg(dir.path()).args(["--effects", "latency:steps=-1"]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("steps must be a whole number"));
}
