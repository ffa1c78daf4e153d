//! The `bridge` binary's arguments: `--help` explains them, and a bad one is refused with a
//! message that names it (before anything is opened or moved).

use std::process::Command;

fn bridge(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_bridge")).args(args).output().expect("the bridge runs");
    (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

#[test]
fn help_names_the_rigs_the_tracker_and_the_safety_rules() {
    let (ok, out) = bridge(&["--help"]);
    assert!(ok, "{out}");
    for s in ["--rig", "maestro:PORT", "ascii:PORT", "--tracker", "udp:ADDR:PORT", "--token", "--record", "--allow-origin", "--safe-pose", "5 deg per 100 ms"] {
        assert!(out.contains(s), "--help lacks {s}:\n{out}");
    }
}

#[test]
fn bad_arguments_are_refused_with_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("cal.json");
    std::fs::write(&cal, "{\n  \"servo1\": {\"channel\": 0, \"deg\": [0, 1], \"us\": [1000, 2000]},\n  \"servo9\": {}\n}\n").unwrap();
    let cal = cal.to_str().unwrap();
    let cases: [(&[&str], &str); 5] = [
        (&["--rig", "maestro:"], "maestro:PORT"),
        (&["--tracker", "udp:nowhere"], "udp:ADDR:PORT"),
        (&["--safe-pose", "500,0"], "outside the servo ranges"),
        (&["--calibration", cal], "cal.json:3"),
        (&["--rig", "maestro:/dev/null", "--tracker", "virtual", "--listen", "127.0.0.1:0"], "--tracker virtual and virtual-camera need --rig virtual"),
    ];
    for (args, want) in cases {
        let (ok, out) = bridge(args);
        assert!(!ok && out.contains(want), "bridge {args:?} should fail naming {want:?}:\n{out}");
    }
}
