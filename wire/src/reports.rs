//! The JSON files `catheter` writes that other programs read back: a collection's
//! `collect.json` ([`CollectRecord`]) and the `--json` reports of `train lstm`
//! ([`LstmTrainReport`]), `train dqn|td3` ([`PolicyTrainReport`]), `eval regulation`
//! ([`RegulationReport`]) and `eval path` ([`PathReport`]).
//!
//! `catheter` writes each file from its type here, and the commands that run `catheter` as a
//! child (`catheter sim2real`, `catheter train set`, `cargo xtask train-all`) read it back into
//! the same type with [`parse`]: a field renamed on one side fails to build on the other, and a
//! file that does not fit is an error that names the file and the field instead of a `null`.
//!
//! What another crate's type holds (the agents' and the surrogate's configurations, a
//! regulation's summary, a path run) stays JSON (`serde_json::Value`) where no reader looks
//! inside it: the manifests embed it as it is. This crate lies below those crates (the core
//! depends on it), hence JSON rather than their types; a regulation's episodes, which
//! `catheter sim2real` reads, are a type parameter (`catheter_core::tasks::Episode`).
//!
//! The writers serialise through `serde_json::Value`, whose keys are sorted: the files are
//! byte for byte what the `json!` objects before these types wrote.

use serde::de::{DeserializeOwned, Error as _};
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::Value;

/// A file that does not read as its type.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportError {
    /// The file, as the reader named it.
    pub file: String,
    /// Where in it: the field's path (`results[2].episodes[0].steps`), `.` for the whole.
    pub field: String,
    /// What is wrong there.
    pub message: String,
}

impl std::fmt::Display for ReportError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.field == "." {
            write!(f, "{}: {}", self.file, self.message)
        } else {
            write!(f, "{}: {}: {}", self.file, self.field, self.message)
        }
    }
}

impl std::error::Error for ReportError {}

/// What [`parse`] reads: serde's `DeserializeOwned`, so named here for a reader that does not
/// depend on serde itself (xtask).
pub trait Report: DeserializeOwned {}

impl<T: DeserializeOwned> Report for T {}

/// Read `text`, the contents of `file`, as a `T`; an error names `file` and the field.
pub fn parse<T: Report>(file: &str, text: &str) -> Result<T, ReportError> {
    let error = |field: String, message: String| ReportError { file: file.to_string(), field, message };
    let mut de = serde_json::Deserializer::from_str(text);
    let t = serde_path_to_error::deserialize(&mut de).map_err(|e| error(e.path().to_string(), e.inner().to_string()))?;
    de.end().map_err(|e| error(".".into(), e.to_string()))?;
    Ok(t)
}

/// Read the file at `path` as a `T` ([`parse`]).
pub fn read<T: Report>(path: &std::path::Path) -> Result<T, ReportError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ReportError { file: file.clone(), field: ".".into(), message: format!("cannot be read: {e}") })?;
    parse(&file, &text)
}

/// serde_json writes a non-finite `f64` (a mean of nothing, an infinite distance) as `null`:
/// read `null` back as NaN.
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Option::<f64>::deserialize(d).map(|x| x.unwrap_or(f64::NAN))
}

/// One trial log of a collection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CollectedTrial {
    /// The CSV file, in the collection's folder.
    pub file: String,
    /// Its rows.
    pub samples: usize,
    /// The log's fingerprint, 16 hex digits.
    pub fingerprint: String,
}

/// `collect.json` of a collection on the twin (`catheter collect`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TwinCollect {
    /// The protocol set (`train`, `test`, ...).
    pub protocol: String,
    /// Its seed.
    pub seed: u64,
    /// The twin's effects (`--effects` syntax).
    pub effects: String,
    /// The twin's geometry (`--rig-params`, as the twin writes it); `null` in records older
    /// than `--rig-params`.
    #[serde(default)]
    pub rig_params: Value,
    /// Runs of the twin each sample is the mean of (`--repeats`); absent (1) in older records.
    #[serde(default = "one")]
    pub repeats: u64,
    /// Whether the set is one session without resets (the hard sets); absent in older records.
    #[serde(default)]
    pub session: bool,
    /// The speed the twin's servos slew at, deg/s (its geometry's); absent in older records.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub servo_speed_deg_s: Option<f64>,
    /// The trial logs.
    pub trials: Vec<CollectedTrial>,
    /// Their rows in all.
    pub samples: usize,
}

fn one() -> u64 {
    1
}

/// `collect.json` of a collection on a rig through its bridge (`catheter collect --bridge`),
/// rewritten after each trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RigCollect {
    /// `rig`.
    pub plant: String,
    /// The protocol set.
    pub protocol: String,
    /// Its seed.
    pub seed: u64,
    /// Trials the collection is to have.
    pub trials_planned: usize,
    /// `--max-steps`, if given.
    pub max_steps: Option<usize>,
    /// The step the protocol was slowed to (`--slow`), deg per period, if it was.
    pub slowed_to_step_deg: Option<f64>,
    /// The servo ranges the logs lie in (`--servo-ranges` syntax).
    pub servo_ranges: String,
    /// When the collection began, s since the Unix epoch (a log's times run from it).
    pub started_unix_s: f64,
    /// What the bridge's `hello` said of the rig (its rig, session and limits).
    pub bridge: Value,
    /// The finished trials, by file name.
    pub trials: Vec<CollectedTrial>,
    /// Their rows in all.
    pub samples: usize,
    /// Whether every planned trial is there.
    pub complete: bool,
    /// Why the collection stopped before its end, if it did.
    pub stopped: Option<String>,
    /// The speed the servos slewed at, deg/s, where the bridge states it (its `hello`): the
    /// servos' own, or the board's speed limit during the collection where that is slower.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub servo_speed_deg_s: Option<f64>,
}

impl CollectRecord {
    /// The speed the servos of the rig that made the logs slew at, deg/s, where the record
    /// states it.
    pub fn servo_speed_deg_s(&self) -> Option<f64> {
        match self {
            CollectRecord::Twin(t) => t.servo_speed_deg_s,
            CollectRecord::Rig(r) => r.servo_speed_deg_s,
        }
    }
}

/// A collection's `collect.json`: on the twin or on a rig, told apart by the rig's
/// `"plant": "rig"` (the twin's records have no `plant`).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum CollectRecord {
    /// `catheter collect`.
    Twin(TwinCollect),
    /// `catheter collect --bridge`.
    Rig(RigCollect),
}

impl<'de> Deserialize<'de> for CollectRecord {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Value::deserialize(d)?;
        let rig = v.get("plant").and_then(Value::as_str) == Some("rig");
        // The field's path in the message: the reader's own path stops at this record.
        let field = |e: serde_path_to_error::Error<serde_json::Error>| D::Error::custom(format!("{}: {}", e.path(), e.inner()));
        if rig {
            serde_path_to_error::deserialize(v).map(CollectRecord::Rig).map_err(field)
        } else {
            serde_path_to_error::deserialize(v).map(CollectRecord::Twin).map_err(field)
        }
    }
}

impl CollectRecord {
    /// The protocol set.
    pub fn protocol(&self) -> &str {
        match self {
            CollectRecord::Twin(t) => &t.protocol,
            CollectRecord::Rig(r) => &r.protocol,
        }
    }
    /// Its seed.
    pub fn seed(&self) -> u64 {
        match self {
            CollectRecord::Twin(t) => t.seed,
            CollectRecord::Rig(r) => r.seed,
        }
    }
    /// The trial logs (a rig's: those finished).
    pub fn trials(&self) -> &[CollectedTrial] {
        match self {
            CollectRecord::Twin(t) => &t.trials,
            CollectRecord::Rig(r) => &r.trials,
        }
    }
    /// Their rows in all.
    pub fn samples(&self) -> usize {
        match self {
            CollectRecord::Twin(t) => t.samples,
            CollectRecord::Rig(r) => r.samples,
        }
    }
}

/// `catheter train lstm --json`: the weight file's provenance ([`LstmTrainReport::provenance`])
/// with the run's history and window counts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LstmTrainReport {
    /// The training logs' folder.
    pub data: String,
    /// Trial logs in it.
    pub trials: usize,
    /// Their rows.
    pub samples: usize,
    /// The training schedule (`catheter_train::lstm::TrainConfig`).
    pub train: Value,
    /// The network (`catheter_train::lstm::NetConfig`).
    pub net: Value,
    /// The grey box's plays (Servo1, Servo3), deg, if it has them.
    pub play_deg: Option<[f64; 2]>,
    /// Epochs run.
    pub epochs: usize,
    /// The epoch whose weights were kept (best on validation).
    pub best_epoch: usize,
    /// Its validation RMSE, mm.
    #[serde(deserialize_with = "nan_if_null")]
    pub best_val_rmse_mm: f64,
    /// Why it stopped.
    pub stopped: String,
    /// Wall time, s.
    pub wall_s: f64,
    /// `--select`'s cross-validation table, if it ran.
    pub select: Value,
    /// Every epoch (`catheter_train::lstm::EpochReport`).
    pub history: Value,
    /// Training windows per epoch.
    pub train_windows: usize,
    /// Validation windows.
    pub val_windows: usize,
}

impl LstmTrainReport {
    /// What the weight file's `provenance` metadata holds: the report without `history`,
    /// `train_windows` and `val_windows`.
    pub fn provenance(&self) -> Value {
        let mut v = serde_json::to_value(self).expect("a report is plain data");
        if let Some(o) = v.as_object_mut() {
            for k in ["history", "train_windows", "val_windows"] {
                o.remove(k);
            }
        }
        v
    }
}

/// `catheter train dqn|td3 --json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyTrainReport {
    /// How the policy was made (also the weight file's `provenance` metadata).
    pub provenance: PolicyProvenance,
    /// The agent's hyperparameters (`DqnConfig` or `Td3Config` of `catheter_core::agents`).
    pub config: Value,
    /// The training's progress after each episode.
    pub history: Vec<TrainProgress>,
}

/// How a policy was made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyProvenance {
    /// `dqn` or `td3`.
    pub algorithm: String,
    /// Environment steps trained.
    pub steps: usize,
    /// The seed.
    pub seed: u64,
    /// Wall time, s.
    pub wall_s: f64,
    /// The policy fine-tuned (`--init`), if any.
    pub init: Option<String>,
    /// Last actions in the observation.
    pub last_actions: usize,
    /// `--randomize` ranges, if given.
    pub randomize: Option<String>,
    /// The surrogate it trained on.
    pub surrogate: String,
    /// That surrogate's context (`window` or `trial`).
    pub surrogate_context: String,
    /// Where it trained on another plant than the surrogate: `twin`, its effects and its
    /// geometry's `name` (`train --plant twin`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<String>,
    /// The environment's constants (`catheter_core::env::EnvConfig`).
    pub env: Value,
    /// The observation noise over the run (`catheter_core::agents::NoiseSchedule`).
    pub noise_schedule: Value,
    /// Which step's policy was kept.
    pub selection: PolicySelection,
}

/// Which step's policy a training kept.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicySelection {
    /// The rule, in words.
    pub rule: String,
    /// The step whose policy was kept.
    pub kept_step: usize,
    /// Its validation score: the mean final distance, mm.
    #[serde(deserialize_with = "nan_if_null")]
    pub validation_final_distance_mm: f64,
}

/// A training's progress after an episode (`catheter_core::agents::Progress`, field by field).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainProgress {
    /// Environment steps so far.
    pub step: usize,
    /// Total steps of the run.
    pub total_steps: usize,
    /// Episodes finished.
    pub episodes: usize,
    /// Return of the last episode.
    #[serde(deserialize_with = "nan_if_null")]
    pub last_return: f64,
    /// Mean return of the last 20 episodes.
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_return: f64,
    /// Fraction of the last 20 episodes that reached the goal.
    #[serde(deserialize_with = "nan_if_null")]
    pub success_rate: f64,
}

/// `catheter eval regulation --json`; `E` is an episode (`catheter_core::tasks::Episode`, or
/// JSON for a reader that passes episodes through).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegulationReport<E = Value> {
    /// The plant (`surrogate`, `twin`, `rig`, ...).
    pub plant: String,
    /// With the training noise.
    pub noise: bool,
    /// ε, mm.
    pub epsilon_mm: f64,
    /// The goal, mm.
    pub goal_mm: [f64; 2],
    /// One per controller, in `--agent`'s order.
    pub results: Vec<RegulationResult<E>>,
    /// Why the rig stopped before the end, if it did (the results hold what ran).
    pub stopped: Option<String>,
}

/// One controller's regulation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegulationResult<E = Value> {
    /// The controller, as `--agent` named it.
    pub agent: String,
    /// Table IV's row (`catheter_core::tasks::RegulationSummary`).
    pub summary: Value,
    /// Every episode.
    pub episodes: Vec<E>,
    /// A grid controller's settled-lattice bound, on the surrogate.
    pub lattice: Option<Lattice>,
}

/// A grid controller's settled-lattice bound.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lattice {
    /// The grid's spacing, deg.
    pub spacing_deg: f64,
    /// Fraction of the starts whose grid holds a command settling within ε.
    pub within_epsilon: f64,
    /// Each start's distance from the goal to the nearest settled grid command, mm; `None`
    /// (`null`) where none settles.
    pub gap_mm: Vec<Option<f64>>,
}

/// `catheter eval path --json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathReport {
    /// The path (`catheter_core::tasks::PathKind`: `line`, `half-sine`).
    pub path: Value,
    /// The plant.
    pub plant: String,
    /// With the training noise.
    pub noise: bool,
    /// When a waypoint counts as reached (`catheter_core::tasks::PathRule`).
    pub rule: Value,
    /// One per controller that ran, in `--agent`'s order.
    pub results: Vec<PathAgentResult>,
    /// Why the rig stopped before the end, if it did.
    pub stopped: Option<String>,
}

/// One controller's path run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathAgentResult {
    /// The controller.
    pub agent: String,
    /// The paper's ē, mm.
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_error_mm: f64,
    /// The run (`catheter_core::tasks::PathResult`).
    pub result: Value,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_that_does_not_fit_names_its_file_and_field() {
        let e = parse::<PolicyTrainReport>("t.json", r#"{"provenance": {"steps": "many"}, "config": {}, "history": []}"#).unwrap_err();
        assert_eq!((e.file.as_str(), e.field.as_str()), ("t.json", "provenance.steps"));
        assert!(e.to_string().starts_with("t.json: provenance.steps: invalid type"), "{e}");
        let e = parse::<CollectRecord>("c.json", r#"{"plant": "rig", "trials": []}"#).unwrap_err();
        assert!(e.to_string().contains("c.json") && e.to_string().contains("missing field `protocol`"), "{e}");
        let e = parse::<CollectRecord>("c.json", r#"{"protocol": "train", "seed": 1, "effects": "", "trials": [{"file": 3}], "samples": 0}"#).unwrap_err();
        assert!(e.to_string().contains("trials[0].file"), "{e}");
        assert!(parse::<Value>("x.json", "{} x").unwrap_err().to_string().starts_with("x.json: trailing characters"));
    }

    #[test]
    fn records_read_back_as_written_and_nulls_as_nan() {
        let twin = r#"{"protocol": "train", "seed": 1, "effects": "nominal", "trials": [{"file": "a.csv", "samples": 3, "fingerprint": "00"}], "samples": 3}"#;
        let CollectRecord::Twin(t) = parse::<CollectRecord>("c", twin).unwrap() else { panic!("the twin's") };
        assert_eq!((t.repeats, t.session, t.rig_params.is_null()), (1, false, true));
        let rig = RigCollect {
            plant: "rig".into(),
            protocol: "test".into(),
            seed: 2,
            trials_planned: 4,
            max_steps: None,
            slowed_to_step_deg: Some(2.5),
            servo_ranges: "0:1,0:1,0:1".into(),
            started_unix_s: 1.5,
            bridge: serde_json::json!({"rig": "virtual"}),
            trials: t.trials.clone(),
            samples: 3,
            complete: false,
            stopped: None,
            servo_speed_deg_s: None,
        };
        let text = serde_json::to_string(&CollectRecord::Rig(rig.clone())).unwrap();
        assert!(text.contains(r#""max_steps":null"#) && text.contains(r#""stopped":null"#), "{text}");
        assert_eq!(parse::<CollectRecord>("c", &text).unwrap(), CollectRecord::Rig(rig));
        let p: PathAgentResult = parse("p", r#"{"agent": "a", "mean_error_mm": null, "result": {}}"#).unwrap();
        assert!(p.mean_error_mm.is_nan());
    }
}
