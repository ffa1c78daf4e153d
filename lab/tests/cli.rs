//! The CLI end to end on small sets: collect, check, the LSTM's train, validate, export, import,
//! and a policy's train and eval.

use std::process::Command;

fn catheter() -> Command {
    Command::new(env!("CARGO_BIN_EXE_catheter"))
}

/// `trials` test-protocol trials of the twin in `dir/train` (seed 5) and `dir/test` (seed 6).
fn collect_train_and_test(dir: &std::path::Path, trials: usize) {
    for (name, seed) in [("train", "5"), ("test", "6")] {
        let o =
            catheter().args(["collect", "--protocol", "test", "--trials", &trials.to_string(), "--seed", seed, "--out"]).arg(dir.join(name)).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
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
    assert!(String::from_utf8_lossy(&o.stderr).contains("steps must be in 0..=50"));
}

#[test]
fn train_validate_export_import_an_lstm_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    collect_train_and_test(dir.path(), 4);
    let o = catheter()
        .args(["train", "lstm", "--epochs", "2", "--hidden", "8", "--seed", "3", "--data"])
        .arg(p("train"))
        .arg("--out")
        .arg(p("m.safetensors"))
        .arg("--json")
        .arg(p("train.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("train.json")).unwrap()).unwrap();
    assert_eq!(t["epochs"], 2);
    assert_eq!(t["history"].as_array().unwrap().len(), 2);

    let o = catheter()
        .args(["validate", "lstm", "--model"])
        .arg(p("m.safetensors"))
        .arg("--data")
        .arg(p("test"))
        .arg("--json")
        .arg(p("v.json"))
        .arg("--residuals")
        .arg(p("r.csv"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("Table I") && out.contains("Hysteresis test"), "{out}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("v.json")).unwrap()).unwrap();
    // The lookup baselines, from the training logs the model file records, on the same samples.
    assert!(out.contains("lookup, memoryless") && out.contains("lookup by direction of motion"), "{out}");
    let b = &v["baselines"];
    assert_eq!(b["train_data"].as_str().map(std::path::PathBuf::from), Some(p("train")));
    for t in ["lookup", "lookup_by_direction"] {
        assert_eq!(b[t]["samples"], v["samples"], "{t}");
        assert!(b[t]["rmse_mm"]["overall"].as_f64().unwrap() > 0.0, "{t}");
    }
    for k in ["rmse_mm", "mae_mm"] {
        for a in ["overall", "x", "y"] {
            assert!(v[k][a].as_f64().unwrap() > 0.0, "{k}.{a}");
        }
    }
    for k in ["le_1mm", "le_2mm", "le_3mm"] {
        assert!((0.0..=1.0).contains(&v["coverage"][k].as_f64().unwrap()));
    }
    assert!(v["max_abs_error_mm"].as_f64().unwrap() > 0.0);
    assert!(v["samples"].as_u64().unwrap() > 400);
    let split = &v["error_split"];
    assert_eq!(split["held_samples"].as_u64().unwrap() + split["moving_samples"].as_u64().unwrap(), v["samples"].as_u64().unwrap());
    // One residual row per sample; their Euclidean errors give the table's overall RMSE
    // (the mean over both axes of the squared error: half the mean squared Euclidean error).
    let csv = std::fs::read_to_string(p("r.csv")).unwrap();
    let errors: Vec<f64> = csv.lines().skip(1).map(|l| l.rsplit(',').next().unwrap().parse().unwrap()).collect();
    assert_eq!(errors.len() as u64, v["samples"].as_u64().unwrap());
    let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / (2.0 * errors.len() as f64)).sqrt();
    assert!((rmse - v["rmse_mm"]["overall"].as_f64().unwrap()).abs() < 1e-3, "{rmse} against {}", v["rmse_mm"]["overall"]);
    let h = v["hysteresis"].as_array().unwrap();
    assert_eq!(h.len(), 3);
    assert!(h.iter().all(|r| r["path"].is_string() && r["real_mm"].is_array() && r["pred_mm"].is_array() && r["error_mm"].is_number()));

    // Export, import, validate again: the same tables.
    let o = catheter().args(["export", "lstm", "--model"]).arg(p("m.safetensors")).arg("--out").arg(p("torch.safetensors")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = catheter().args(["import", "lstm", "--in"]).arg(p("torch.safetensors")).arg("--out").arg(p("back.safetensors")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = catheter()
        .args(["validate", "lstm", "--model"])
        .arg(p("back.safetensors"))
        .arg("--data")
        .arg(p("test"))
        .arg("--json")
        .arg(p("v2.json"))
        .output()
        .unwrap();
    assert!(o.status.success());
    let v2: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("v2.json")).unwrap()).unwrap();
    assert_eq!(v["rmse_mm"], v2["rmse_mm"]);

    // A model file that is not one: the error names the file.
    std::fs::write(p("junk.safetensors"), b"junk").unwrap();
    let o = catheter().args(["validate", "lstm", "--model"]).arg(p("junk.safetensors")).arg("--data").arg(p("test")).output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("junk.safetensors") && err.contains("not a safetensors file"), "{err}");
}

#[test]
fn a_trial_context_model_trains_validates_exports_and_imports_as_one() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    collect_train_and_test(dir.path(), 4);
    let o = catheter()
        .args(["train", "lstm", "--context", "trial", "--epochs", "2", "--hidden", "8", "--data"])
        .arg(p("train"))
        .arg("--out")
        .arg(p("t.safetensors"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let validate = |model: &str, json: &str| {
        let o = catheter().args(["validate", "lstm", "--model"]).arg(p(model)).arg("--data").arg(p("test")).arg("--json").arg(p(json)).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(out.contains("(trial context, warmup start)") && out.contains("first second of each trial"), "{out}");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p(json)).unwrap()).unwrap();
        assert_eq!(v["context"], "trial");
        assert_eq!(v["first_second"]["samples"].as_u64().unwrap() + v["after_first_second"]["samples"].as_u64().unwrap(), v["samples"].as_u64().unwrap());
        v["rmse_mm"]["overall"].as_f64().unwrap()
    };
    let rmse = validate("t.safetensors", "v.json");
    // The other start: a state fitted to each trial's first logged second.
    let o =
        catheter().args(["validate", "lstm", "--trial-start", "estimate", "--model"]).arg(p("t.safetensors")).arg("--data").arg(p("test")).output().unwrap();
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("Table I"), "{}", String::from_utf8_lossy(&o.stderr));
    // The context travels through the PyTorch export and back.
    let o = catheter().args(["export", "lstm", "--model"]).arg(p("t.safetensors")).arg("--out").arg(p("torch.safetensors")).output().unwrap();
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("context (trial)"), "{}", String::from_utf8_lossy(&o.stderr));
    let o = catheter().args(["import", "lstm", "--in"]).arg(p("torch.safetensors")).arg("--out").arg(p("back.safetensors")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(validate("back.safetensors", "v2.json"), rmse);
    // A trial model is not a window plant.
    let o = catheter().args(["eval", "regulation", "--agent", "baseline", "--episodes", "1", "--surrogate"]).arg(p("t.safetensors")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--plant surrogate-trial"), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `catheter train lstm ARGS --data DIR/train --out DIR/OUT`: whether it succeeded, and what
/// it printed (stdout, then stderr).
fn train_lstm(dir: &std::path::Path, args: &[&str], out: &str) -> (bool, String) {
    let o = catheter().args(["train", "lstm"]).args(args).arg("--data").arg(dir.join("train")).arg("--out").arg(dir.join(out)).output().unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr))
}

/// `train lstm --trial-start estimate`: the model file keeps the start, `validate` and the
/// PyTorch export and import follow it, and a window model refuses it by name.
#[test]
fn a_model_trained_from_estimated_starts_keeps_them_in_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    collect_train_and_test(dir.path(), 4);
    let train = |context: &str, out: &str| {
        train_lstm(dir.path(), &["--context", context, "--trial-start", "estimate", "--epochs", "12", "--hidden", "8", "--play", "4,2"], out)
    };
    let (ok, out) = train("trial", "e.safetensors");
    assert!(ok, "{out}");
    let validate = |model: &str, start: &[&str]| {
        let o = catheter()
            .args(["validate", "lstm", "--model"])
            .arg(p(model))
            .args(start)
            .arg("--data")
            .arg(p("test"))
            .arg("--json")
            .arg(p("v.json"))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("v.json")).unwrap()).unwrap();
        (v["trial_start"].as_str().unwrap().to_string(), v["rmse_mm"]["overall"].as_f64().unwrap(), String::from_utf8_lossy(&o.stdout).into_owned())
    };
    let (start, rmse, out) = validate("e.safetensors", &[]);
    assert_eq!(start, "estimate", "validate starts as the file says");
    assert!(out.contains("(trial context, estimate start)"), "{out}");
    let (start, warm, _) = validate("e.safetensors", &["--trial-start", "warmup"]);
    assert_eq!(start, "warmup");
    assert_ne!(warm, rmse, "the option overrides the file");
    let o = catheter().args(["export", "lstm", "--model"]).arg(p("e.safetensors")).arg("--out").arg(p("torch.safetensors")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = catheter().args(["import", "lstm", "--in"]).arg(p("torch.safetensors")).arg("--out").arg(p("back.safetensors")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (start, again, _) = validate("back.safetensors", &[]);
    assert_eq!((start.as_str(), again), ("estimate", rmse));
    let (ok, out) = train("window", "w.safetensors");
    assert!(!ok && out.contains("--trial-start is for --context trial"), "{out}");
}

#[test]
fn a_grey_box_model_keeps_its_plays_through_the_file_validate_and_the_export() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    collect_train_and_test(dir.path(), 4);
    let train = |play: &str, out: &str| train_lstm(dir.path(), &["--context", "trial", "--epochs", "2", "--hidden", "8", "--play", play], out);
    let (ok, out) = train("6,4", "g.safetensors");
    assert!(ok && out.contains("plays of 6 deg on Servo1 and 4 deg on Servo3"), "{out}");
    let validate = |model: &str| {
        let o = catheter()
            .args(["validate", "lstm", "--trial-start", "estimate", "--model"])
            .arg(p(model))
            .arg("--data")
            .arg(p("test"))
            .arg("--json")
            .arg(p("v.json"))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(out.contains("operators in place around the network: play servo=1 deg=6 (in Servo2's channel), play servo=3 deg=4"), "{out}");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("v.json")).unwrap()).unwrap();
        assert_eq!(v["trial_start"], "estimate");
        v["rmse_mm"]["overall"].as_f64().unwrap()
    };
    let rmse = validate("g.safetensors");
    // The plays travel through the PyTorch export and back, and give the same figures.
    let o = catheter().args(["export", "lstm", "--model"]).arg(p("g.safetensors")).arg("--out").arg(p("torch.safetensors")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = catheter().args(["import", "lstm", "--in"]).arg(p("torch.safetensors")).arg("--out").arg(p("back.safetensors")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(validate("back.safetensors"), rmse);
    // Widths that are not widths are refused by name.
    let (ok, out) = train("6", "bad.safetensors");
    assert!(!ok && out.contains("two widths in deg"), "{out}");
    let (ok, out) = train("fit", "fit.safetensors");
    assert!(ok && out.contains("grey box: plays of"), "{out}");
}

#[test]
fn train_a_policy_then_evaluate_it_beside_the_shipped_ones() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let dir = tempfile::tempdir().unwrap();
    let policy = dir.path().join("p.safetensors");
    let o = catheter()
        .current_dir(root)
        .args(["train", "td3", "--steps", "400", "--seed", "2", "--anchor-goal", "--epsilon", "0.2", "--out"])
        .arg(&policy)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("400 steps"), "{}", String::from_utf8_lossy(&o.stdout));
    // The file records the anchor and the training ε.
    let f = catheter_core::agents::policy::from_bytes(&std::fs::read(&policy).unwrap()).unwrap();
    let catheter_core::agents::policy::Policy::Td3(agent) = f.policy else { panic!("a TD3 file") };
    assert_eq!(agent.anchor.as_deref(), Some(&catheter_core::agents::td3::GOAL_ANCHOR[..]));
    let prov: serde_json::Value = serde_json::from_str(&f.meta["provenance"]).unwrap();
    assert_eq!(prov["env"]["epsilon_mm"], 0.2);
    // Options of the other algorithm (not options of this one at all), a bad ε or bad DQN
    // step sizes are refused before any training.
    for bad in [
        &["train", "dqn", "--anchor-goal"][..],
        &["train", "td3", "--double"],
        &["train", "td3", "--epsilon", "0"],
        &["train", "td3", "--levels", "1,2"],
        &["train", "dqn", "--levels", "2,1"],
        &["train", "dqn", "--levels", "0,1"],
    ] {
        let o = catheter().current_dir(root).args(bad).arg("--out").arg(dir.path().join("x.safetensors")).output().unwrap();
        assert!(!o.status.success(), "{bad:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("unexpected argument") || err.contains("--epsilon") || err.contains("--levels: step size"), "{bad:?}: {err}");
    }

    let json = dir.path().join("reg.json");
    let agents = format!("baseline,{},dqn", policy.display());
    let o = catheter().current_dir(root).args(["eval", "regulation", "--episodes", "3", "--agent", &agents, "--json"]).arg(&json).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["results"].as_array().unwrap().len(), 3);
    // The DQN's 1 deg grid gets its settled-lattice bound; continuous controllers none.
    assert!(v["results"][0]["lattice"].is_null() && v["results"][1]["lattice"].is_null());
    assert_eq!(v["results"][2]["lattice"]["spacing_deg"], 1.0);
    assert_eq!(v["results"][2]["lattice"]["gap_mm"].as_array().unwrap().len(), 3);
    assert_eq!(v["results"][0]["summary"]["success_rate"], 1.0, "the baseline reaches every start");
    assert_eq!(v["results"][0]["episodes"].as_array().unwrap().len(), 3);

    let o = catheter().current_dir(root).args(["eval", "path", "--path", "half-sine", "--agent", "td3,planner", "--plant", "twin"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("half-sine") && out.contains("td3") && out.contains("planner"), "{out}");

    // A file that is not a policy is refused, naming the file and what is wrong.
    let o = catheter().current_dir(root).args(["eval", "regulation", "--agent", "models/lstm.safetensors"]).output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("models/lstm.safetensors") && err.contains("format"), "{err}");
}

#[test]
fn eval_prints_the_link_of_an_episode_and_run_replays_it() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("reg.json");
    let o = catheter()
        .current_dir(root)
        .args([
            "eval",
            "regulation",
            "--episodes",
            "4",
            "--agent",
            "baseline,td3",
            "--plant",
            "twin",
            "--effects",
            "hysteresis,backlash",
            "--noise",
            "--seed",
            "3",
            "--link",
            "2",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let reg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for (i, agent) in ["baseline", "td3"].iter().enumerate() {
        let line = out.lines().find(|l| l.starts_with(&format!("link, {agent}, episode 2: "))).unwrap_or_else(|| panic!("{out}"));
        let url = line.split(": ").nth(1).unwrap();
        assert!(url.starts_with("http://127.0.0.1:8080/#agent=") && url.contains("effects=hysteresis,backlash") && url.contains("seed=5"), "{url}");
        let run_json = dir.path().join(format!("{agent}.json"));
        let o = catheter().current_dir(root).args(["run", "--link", url, "--json"]).arg(&run_json).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let stdout = String::from_utf8_lossy(&o.stdout);
        let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&run_json).unwrap()).unwrap();
        assert!(stdout.contains(run["fingerprint"].as_str().unwrap()), "{stdout}");
        let ep = &reg["results"][i]["episodes"][2];
        assert_eq!(run["steps"], ep["steps"], "{agent}");
        assert_eq!(run["success"], ep["success"], "{agent}");
        assert_eq!(run["final_abs_error_mm"], ep["final_error_mm"], "{agent}");
    }
    // A path evaluation has one episode; a link's bad keys are warned about and skipped.
    let o = catheter().current_dir(root).args(["eval", "path", "--path", "line", "--agent", "td3", "--link", "1"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("one episode"));
    let o = catheter().current_dir(root).args(["run", "--link", "#agent=baseline&task=line&colour=red"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("warning: link 'colour=red': unknown key"));
    assert!(String::from_utf8_lossy(&o.stdout).contains("reached"));
}

#[test]
fn diagnose_names_a_latency_writes_json_and_report_and_refuses_bad_logs() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    for (name, seed, effects) in [("real", "3", "hysteresis,latency:steps=2"), ("sim", "2", "nominal")] {
        let o =
            catheter().args(["collect", "--protocol", "test", "--trials", "24", "--seed", seed, "--effects", effects, "--out"]).arg(p(name)).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    // A spreadsheet's byte-order mark on one log is read, not refused.
    let first = p("real").join("trial_000_sweep-up-30dps_s3-fixed-80.csv");
    let first = if first.exists() {
        first
    } else {
        std::fs::read_dir(p("real")).unwrap().map(|e| e.unwrap().path()).find(|f| f.extension().is_some_and(|x| x == "csv")).unwrap()
    };
    let text = std::fs::read_to_string(&first).unwrap();
    std::fs::write(&first, format!("\u{feff}{text}")).unwrap();
    let o = catheter()
        .current_dir(root)
        .args(["diagnose", "--real"])
        .arg(p("real"))
        .arg("--sim")
        .arg(p("sim"))
        .args(["--grey-box-epochs", "2", "--json"])
        .arg(p("d.json"))
        .arg("--report")
        .arg(p("d.html"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("verdict: latency"), "{stdout}");
    let d: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("d.json")).unwrap()).unwrap();
    assert_eq!(d["verdict"], "latency");
    assert!((d["verdict_params"]["steps"].as_f64().unwrap() - 2.0).abs() < 0.5);
    // The twin's collect.json records its servos' speed; the latency is fitted on servos that
    // slew only when asked.
    let record: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("real").join("collect.json")).unwrap()).unwrap();
    assert!(record["servo_speed_deg_s"].as_f64().is_some_and(|v| v > 0.0), "{record}");
    assert!(d["config"].get("servo_speed_deg_s").is_none() && d["verdict_params"].get("servo_speed_deg_s").is_none(), "{}", d["config"]);
    let o = catheter()
        .current_dir(root)
        .args(["diagnose", "--grey-box-epochs", "0", "--servo-speed-deg-s", "recorded", "--real"])
        .arg(p("real"))
        .arg("--sim")
        .arg(p("sim"))
        .arg("--json")
        .arg(p("slewed.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let slewed: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("slewed.json")).unwrap()).unwrap();
    assert_eq!(slewed["config"]["servo_speed_deg_s"], record["servo_speed_deg_s"]);
    assert_eq!(slewed["config"]["reference_servo_speed_deg_s"], record["servo_speed_deg_s"], "the --sim folder's record");
    assert_eq!((&slewed["verdict"], &slewed["verdict_params"]["servo_speed_deg_s"]), (&"latency".into(), &record["servo_speed_deg_s"]));
    let o = catheter().args(["diagnose", "--servo-speed-deg-s", "fast", "--real"]).arg(p("real")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("a positive number) or `recorded`"), "{}", String::from_utf8_lossy(&o.stderr));
    for key in ["baseline_rmse_mm", "regions", "effects", "verdict_params", "grey_box"] {
        assert!(!d[key].is_null(), "{key}");
    }
    let e0 = &d["effects"][0];
    assert!(e0["name"] == "latency" && e0["shrink"].as_f64().unwrap() > 0.5 && e0["params"].is_object() && e0["rmse_after_mm"].is_number());
    let html = std::fs::read_to_string(p("d.html")).unwrap();
    assert!(html.starts_with("<!doctype html>") && html.contains("<svg") && html.contains("data-verdict=\"latency\"") && !html.contains("<script"));

    // Calibrated to these logs: the latency in place, in a model file that diagnose (and every
    // other consumer) runs with it; diagnosed again, the latency is no longer what is missing.
    let o = catheter()
        .current_dir(root)
        .args(["calibrate", "--real"])
        .arg(p("real"))
        .arg("--sim")
        .arg(p("sim"))
        .arg("--out")
        .arg(p("cal.safetensors"))
        .arg("--json")
        .arg(p("cal.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("cal.json")).unwrap()).unwrap();
    let latency = c["calibration"]["operators"]
        .as_array()
        .unwrap()
        .iter()
        .find_map(|op| (op["command"]["kind"] == "latency").then(|| op["command"]["theta"].as_f64().unwrap()));
    assert!(latency.is_some_and(|s| (s - 0.2).abs() < 0.05), "{c}");
    let (before, after) = (c["held_rmse_before_mm"].as_f64().unwrap(), c["held_rmse_after_mm"].as_f64().unwrap());
    assert!(after < 0.3 * before, "{before} -> {after} mm");
    let o = catheter()
        .current_dir(root)
        .args(["diagnose", "--grey-box-epochs", "0", "--real"])
        .arg(p("real"))
        .arg("--model")
        .arg(p("cal.safetensors"))
        .arg("--json")
        .arg(p("d2.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let d2: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("d2.json")).unwrap()).unwrap();
    assert_ne!(d2["verdict"], "latency", "{}", d2["verdict"]);
    assert!(d2["baseline_rmse_mm"].as_f64().unwrap() < 0.5 * d["baseline_rmse_mm"].as_f64().unwrap(), "the calibrated model's own error is the smaller");

    // Too few trials, and a log of another layout: an error naming the file, no verdict.
    let few = p("few");
    std::fs::create_dir(&few).unwrap();
    for f in std::fs::read_dir(p("sim")).unwrap().map(|e| e.unwrap().path()).filter(|f| f.extension().is_some_and(|x| x == "csv")).take(3) {
        std::fs::copy(&f, few.join(f.file_name().unwrap())).unwrap();
    }
    let o = catheter().current_dir(root).args(["diagnose", "--real"]).arg(&few).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("3 trial log(s): a diagnosis needs at least 4"), "{err}");
    std::fs::write(few.join("wide.csv"), "timestamp,Servo1,Servo2,Servo3,X,Y,Z\n0,-45,135,40,15,0,1\n").unwrap();
    let o = catheter().current_dir(root).args(["diagnose", "--real"]).arg(&few).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("wide.csv:1: column 7 (Z): unknown column 'Z' in the header"), "{err}");
    assert!(!String::from_utf8_lossy(&o.stdout).contains("verdict"));
}

/// Logs of another rig: angles outside the paper's rig's ranges are refused by name, and train
/// with their ranges; validate checks its data against the ranges the model keeps.
#[test]
fn another_rigs_servo_ranges_train_and_validate() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    collect_train_and_test(dir.path(), 3);
    for name in ["train", "test"] {
        // Re-zero Servo1 (+175 deg) and hold Servo2 at 90 deg, as on a rig wired another way.
        for f in std::fs::read_dir(p(name)).unwrap().map(|e| e.unwrap().path()).filter(|f| f.extension().is_some_and(|e| e == "csv")) {
            let text = std::fs::read_to_string(&f).unwrap();
            let rows: Vec<String> = text
                .lines()
                .enumerate()
                .map(|(k, l)| {
                    if k == 0 {
                        return l.to_string();
                    }
                    let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
                    format!("{},{},90,{},{},{}", v[0], v[1] + 175.0, v[3], v[4], v[5])
                })
                .collect();
            std::fs::write(&f, rows.join("\n") + "\n").unwrap();
        }
    }
    let train = |ranges: Option<&str>, out: &str| {
        let mut c = catheter();
        c.args(["train", "lstm", "--context", "trial", "--epochs", "2", "--hidden", "8", "--data"]).arg(p("train")).arg("--out").arg(p(out));
        if let Some(r) = ranges {
            c.args(["--servo-ranges", r]);
        }
        c.output().unwrap()
    };
    let o = catheter().arg("check").arg(p("train")).args(["--servo-ranges", "0:260,0:180,0:88"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    let o = train(None, "rig.safetensors");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains(":2: column 2 (Servo1)") && err.contains("outside the servo's range [-175, 85]"), "{err}");
    let o = train(Some("0:260,0:180,0:88"), "other.safetensors");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = catheter().args(["validate", "lstm", "--model"]).arg(p("other.safetensors")).arg("--data").arg(p("test")).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && out.contains("Table I"), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("Hysteresis test: does not apply: the model is for another rig's servo ranges"), "{out}");
    // The shipped model was trained for the paper's rig: it refuses these logs by name.
    let o = catheter()
        .args(["validate", "lstm", "--model", concat!(env!("CARGO_MANIFEST_DIR"), "/../models/lstm_trial.safetensors"), "--data"])
        .arg(p("test"))
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("column 2 (Servo1)"), "{}", String::from_utf8_lossy(&o.stderr));
    for (bad, says) in [
        ("0:260,0:180", "expected three ranges"),
        ("0:260,180:0,0:88", "Servo2's range '180:0': the lower end must be below the upper"),
        ("0:x,0:180,0:88", "'x' is not a finite number"),
    ] {
        let o = train(Some(bad), "bad.safetensors");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(says), "{bad}: {err}");
    }
}

#[test]
fn another_rigs_geometry_collects_and_evaluates_and_bad_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let rig = concat!(env!("CARGO_MANIFEST_DIR"), "/../rigs/long-soft.json");
    let collect = |out: &str, extra: &[&str]| {
        let o = catheter().args(["collect", "--protocol", "test", "--trials", "3", "--out"]).arg(dir.path().join(out)).args(extra).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    collect("paper", &[]);
    collect("other", &["--rig-params", rig]);
    let read = |d: &str, f: &str| std::fs::read_to_string(dir.path().join(d).join(f)).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&read("other", "collect.json")).unwrap();
    assert_eq!(meta["rig_params"]["catheter"]["length_mm"], 120.0);
    // Same commands, another rig: the same servo columns, other tip positions.
    let name = std::fs::read_dir(dir.path().join("paper"))
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().into_string().unwrap())
        .find(|n| n.ends_with(".csv"))
        .unwrap();
    let (a, b) = (read("paper", &name), read("other", &name));
    let servos = |t: &str| t.lines().map(|l| l.split(',').take(4).collect::<Vec<_>>().join(",")).collect::<Vec<_>>();
    assert_eq!(servos(&a), servos(&b));
    assert_ne!(a, b);

    let eval = |extra: &[&str]| {
        let o = catheter()
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .args(["eval", "regulation", "--plant", "twin", "--agent", "baseline", "--episodes", "2"])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        // The baseline's row without its last column (the wall time).
        let line = String::from_utf8_lossy(&o.stdout).lines().find(|l| l.starts_with("baseline")).unwrap().to_string();
        line.rsplit_once(' ').unwrap().0.trim_end().to_string()
    };
    assert_ne!(eval(&[]), eval(&["--rig-params", rig]));

    // A misspelt field is refused with the file, line and field.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\n  \"catheter\": { \"lenght_mm\": 120 }\n}\n").unwrap();
    let o = catheter().args(["collect", "--trials", "1", "--out"]).arg(dir.path().join("x")).arg("--rig-params").arg(&bad).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("bad.json:2:") && err.contains("lenght_mm"), "{err}");
}

/// The trial logs in `dir`.
fn csvs_in(dir: &std::path::Path) -> usize {
    std::fs::read_dir(dir).unwrap().filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "csv")).count()
}

#[test]
fn the_sim_to_real_table_runs_its_steps_once_and_resumes_from_them() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("table.json");
    std::fs::write(
        &table,
        serde_json::json!({
            "policy": format!("{root}/models/td3.safetensors"),
            "surrogate": format!("{root}/models/lstm.safetensors"),
            "reference": {"trials": 4, "seed": 2},
            "logs": {"trials": 4, "seed": 11},
            "randomize": "latency:s=0..0.3",
            "fine_tune": ["--last-actions", "2", "--seed", "1"],
            "retrain": {"above": 0.0, "trials": 40, "seed": 12, "epochs": 1},
            "rigs": [{"name": "late", "effects": "latency:steps=2", "seed": 4}]
        })
        .to_string(),
    )
    .unwrap();
    let out = dir.path().join("out");
    let run = || {
        let o = catheter().current_dir(root).args(["sim2real", "--quick", "--rigs"]).arg(&table).arg("--out").arg(&out).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (first, steps) = run();
    for step in [
        "catheter collect",
        "catheter calibrate",
        "catheter train td3 --surrogate",
        "catheter train td3 --plant twin --effects latency:steps=2",
        "catheter eval regulation",
    ] {
        assert!(steps.contains(step), "{step} did not run: {steps}");
    }
    let rows: Vec<&str> = first.lines().filter(|l| l.starts_with("| late |")).collect();
    assert_eq!(rows.len(), 6, "{first}");
    for (row, name) in rows.iter().zip(["zero-shot", "fine-tuned", "randomised", "baseline", "loop (", "ceiling"]) {
        assert!(row.contains(&format!("| {name}")), "{row}");
    }
    // The loop ships one of its candidates, and says how it stands against the ceiling.
    let looped = rows[4];
    assert!(["zero-shot", "fine-tuned", "randomised", "baseline"].iter().any(|c| looped.contains(&format!("loop ({c})"))), "{looped}");
    assert!(looped.contains("| met at 0.02 mm |") || looped.contains("| missed at 0.02 mm: "), "{looped}");
    let cal: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("late/calibrate.json")).unwrap()).unwrap();
    assert!(cal["added"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().starts_with("latency")), "{cal}");
    let rounds = cal["rounds"].as_array().unwrap();
    assert!(!rounds.is_empty() && rounds.len() <= 3, "{cal}");
    assert!(rounds[0]["added"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().starts_with("latency")), "{cal}");
    // A round that named something is followed by another, until one names nothing (or three).
    let last = rounds.last().unwrap();
    assert!(last["added"].as_array().unwrap().is_empty() || rounds.len() == 3, "{cal}");
    // Past the operators (here always: the bar is 0): more logs, and the network retrained on
    // all of them; the policy is fine-tuned on that surrogate.
    assert_eq!(csvs_in(&out.join("late/logs-retrain")), 8, "4 + 4 trials in a quick table");
    let retrain: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("late/retrain.json")).unwrap()).unwrap();
    assert_eq!(retrain["fine_tune_epochs"], 1, "{retrain}");
    assert!(steps.contains("train td3 --surrogate") && steps.contains("late/lstm-retrained.safetensors --init"), "{steps}");
    // Run again: every step's output is there, so nothing runs, and the table is the same.
    let (again, steps) = run();
    assert!(!steps.contains("catheter "), "{steps}");
    assert_eq!(again, first);
    // A step's input made again: the steps after it run again, the ones before do not.
    std::fs::File::options().write(true).open(out.join("late/lstm-retrained.safetensors")).unwrap().set_modified(std::time::SystemTime::now()).unwrap();
    let (_, steps) = run();
    for after in ["late/td3-loop.safetensors --json", "late/choice.json", "late/regulation-twin-0.02.json"] {
        assert!(steps.contains(after), "{after} did not run again: {steps}");
    }
    assert!(
        !steps.contains("randomised/train.json")
            && !steps.contains("catheter collect")
            && !steps.contains("catheter calibrate")
            && !steps.contains("train td3 --plant twin"),
        "{steps}"
    );
}
