//! A rig with one actuator (Servo2 and Servo3 held) end to end through the command line:
//! the folder's record gives the servo ranges, `train lstm --select` cross-validates its grid
//! and keeps the table, the grey box and the anchored start run on it, `validate` says the
//! twin's hysteresis test does not apply, and the diagnosis reads it. Generated data only.

use std::path::Path;
use std::process::Command;

fn catheter() -> Command {
    Command::new(env!("CARGO_BIN_EXE_catheter"))
}

fn ok(o: std::process::Output) -> String {
    assert!(o.status.success(), "{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A tendon-like rig: the stroke `u` (0-10 mm) through a play of 1 mm bends the tip along a
/// curve; each session's map is shifted (the catheter mounted again). 20 s trials at 10 Hz of
/// decaying sines, `sessions` x `per_session` of them, in `dir`, with a record naming the
/// servo ranges as `catheter convert` writes it.
fn write_rig(dir: &Path, sessions: usize, per_session: usize, seed: f64) {
    std::fs::create_dir_all(dir).unwrap();
    for s in 0..sessions {
        let shift = [2.0 * (s as f64 + seed).sin(), 1.5 * (s as f64 * 1.7 + seed).cos()];
        let mut z = 0.0f64;
        for k in 0..per_session {
            let mut csv = String::from("timestamp,Servo1,Servo2,Servo3,X,Y\n");
            for j in 0..200 {
                let t = (k * 200 + j) as f64 * 0.1;
                let f = 0.05 + 0.02 * s as f64;
                let u = 5.0 + 4.5 * (-t / 120.0).exp() * (std::f64::consts::TAU * f * t + seed).sin();
                z = z.clamp(u - 0.5, u + 0.5);
                let (x, y) = (-7.0 * z + shift[0], -150.0 + 0.4 * z * z + shift[1]);
                csv.push_str(&format!("{:.1},{u:.4},0,0,{x:.4},{y:.4}\n", j as f64 * 0.1));
            }
            std::fs::write(dir.join(format!("s{s}_{k:03}.csv")), csv).unwrap();
        }
    }
    let trials: Vec<serde_json::Value> = (0..sessions)
        .flat_map(|s| (0..per_session).map(move |k| serde_json::json!({"file": format!("s{s}_{k:03}.csv"), "session": format!("s{s}.mat")})))
        .collect();
    let record = serde_json::json!({"servo_ranges": "-0.5:10.5,0:1,0:1", "trials": trials});
    std::fs::write(dir.join("convert.json"), record.to_string()).unwrap();
}

#[test]
fn a_one_actuator_rig_selects_trains_validates_and_diagnoses() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    write_rig(&p("train"), 3, 2, 0.3);
    write_rig(&p("test"), 2, 2, 1.1);

    // check reads the rig's ranges from the folder's record, as train does.
    let out = ok(catheter().arg("check").arg(p("train")).output().unwrap());
    assert!(out.contains("6 files, 6 read, 0 with errors"), "{out}");
    // --select: two candidates x three folds, one per recorded session, the table printed and
    // kept in the provenance.
    let out = ok(catheter()
        .args(["train", "lstm", "--data"])
        .arg(p("train"))
        .arg("--out")
        .arg(p("sel.safetensors"))
        .args(["--select", "hidden=4;play=none,fit;start=anchored;epochs=3", "--json"])
        .arg(p("sel.json"))
        .output()
        .unwrap());
    assert!(out.contains("servo ranges -0.5:10.5,0:1,0:1 (from"), "{out}");
    assert!(out.contains("2 candidates x 3 folds (sessions)") && out.contains("chosen: --context trial --hidden 4 --trial-start anchored"), "{out}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("sel.json")).unwrap()).unwrap();
    let rows = v["select"]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(v["select"]["folds"], serde_json::json!([[0, 1], [2, 3], [4, 5]]));
    for r in rows {
        let folds: Vec<f64> = r["fold_rmse_mm"].as_array().unwrap().iter().map(|e| e.as_f64().unwrap()).collect();
        assert_eq!(folds.len(), 3);
        assert!(folds.iter().all(|e| e.is_finite() && *e > 0.0), "{r}");
        assert!((r["mean_rmse_mm"].as_f64().unwrap() - folds.iter().sum::<f64>() / 3.0).abs() < 1e-12);
    }
    let best = v["select"]["best"].as_u64().unwrap() as usize;
    let min = rows.iter().map(|r| r["mean_rmse_mm"].as_f64().unwrap()).fold(f64::INFINITY, f64::min);
    assert_eq!(rows[best]["mean_rmse_mm"].as_f64().unwrap(), min, "the lowest mean wins");
    assert_eq!(v["train"]["trial_start"], "anchored");
    // The candidates are stateful models with the stateful model's defaults.
    assert_eq!(
        (&v["train"]["context"], &v["train"]["batch"], &v["train"]["chunk"], &v["train"]["keep_last"]),
        (&"trial".into(), &4.into(), &25.into(), &true.into())
    );
    assert_eq!(v["net"]["dropout"], 0.0);
    assert_eq!(v["net"]["hidden"], 4);

    // The chosen model validates on the rig's other sessions: no hysteresis test of the twin,
    // the anchored lookup beside the plain ones.
    let out = ok(catheter().args(["validate", "lstm", "--model"]).arg(p("sel.safetensors")).arg("--data").arg(p("test")).output().unwrap());
    assert!(out.contains("anchored start") && out.contains("lookup by direction, anchored as the model is"), "{out}");
    assert!(out.contains("Hysteresis test: does not apply: the model is for another rig's servo ranges"), "{out}");

    // The grey box on one actuator: Servo2's channel is held, so it carries Servo1's lag.
    let out = ok(catheter()
        .args(["train", "lstm", "--context", "trial", "--hidden", "4", "--epochs", "2", "--play", "1,0", "--data"])
        .arg(p("train"))
        .arg("--out")
        .arg(p("grey.safetensors"))
        .output()
        .unwrap());
    assert!(out.contains("plays of 1 deg on Servo1"), "{out}");
    let out = ok(catheter().args(["validate", "lstm", "--model"]).arg(p("grey.safetensors")).arg("--data").arg(p("test")).output().unwrap());
    assert!(out.contains("play servo=1 deg=1 (in Servo2's channel)"), "{out}");

    // The diagnosis reads the one-actuator logs with the rig's own model.
    let out = ok(catheter()
        .args(["diagnose", "--grey-box-epochs", "0", "--model"])
        .arg(p("sel.safetensors"))
        .arg("--real")
        .arg(p("test"))
        .arg("--json")
        .arg(p("d.json"))
        .output()
        .unwrap());
    let d: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("d.json")).unwrap()).unwrap();
    assert!(d.get("verdict").is_some(), "{out}");
}

#[test]
fn the_twins_hysteresis_test_runs_only_on_the_twins_logs() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    ok(catheter().args(["collect", "--protocol", "test", "--trials", "2", "--seed", "4", "--out"]).arg(p("twin")).output().unwrap());
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/lstm_trial.safetensors");
    let out = ok(catheter().args(["validate", "lstm", "--model", model, "--data"]).arg(p("twin")).output().unwrap());
    assert!(out.contains("Hysteresis test: (-45, 135, 40) deg by three paths"), "{out}");
    // The same logs without the twin's record (as a rig's recording arrives): not the twin's.
    std::fs::create_dir_all(p("rig")).unwrap();
    for e in std::fs::read_dir(p("twin")).unwrap().map(|e| e.unwrap().path()).filter(|f| f.extension().is_some_and(|x| x == "csv")) {
        std::fs::copy(&e, p("rig").join(e.file_name().unwrap())).unwrap();
    }
    let out = ok(catheter().args(["validate", "lstm", "--model", model, "--data"]).arg(p("rig")).arg("--json").arg(p("v.json")).output().unwrap());
    assert!(out.contains("Hysteresis test: does not apply:") && out.contains("holds no collect.json of the twin's"), "{out}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("v.json")).unwrap()).unwrap();
    assert_eq!(v["hysteresis"], serde_json::json!([]));
}
