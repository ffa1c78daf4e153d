//! The share link: one [`Setup`] holds everything a run depends on, and renders to and parses
//! from readable `key=value` pairs after a URL's `#` (or `?`), as TensorFlow Playground does.
//! The page, `catheter run --link` and `catheter eval --link` all go through this module, so a
//! link opened anywhere runs the same setup.
//!
//! Parsing never fails: an unknown key or a malformed value becomes a [`Notice`] and is
//! ignored, and the rest of the link still applies. The keys are a public contract (docs/share-links.md).

use core::fmt;

use crate::rig::effects::{Effect, Effects};
use crate::rig::{MAX_STEP_DEG, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};
use crate::tasks::{PathRule, PATH_START, REGULATION_GOAL_MM};
/// The model set's hash, which a link names its models by (`models=HASH`).
pub use catheter_wire::model_set::{model_set_hash, model_set_hash_of};

/// A recording's content hash, which a link names it by (`recording=HASH`, 16 hex digits, as
/// a model set's): over its trial files, each its name and bytes, in name order (`catheter
/// check DIR` prints it).
pub fn recording_hash(files: &[(String, Vec<u8>)]) -> String {
    let mut sorted: Vec<&(String, Vec<u8>)> = files.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(&b.0));
    let mut all = Vec::new();
    for (name, bytes) in sorted {
        for part in [name.as_bytes(), bytes.as_slice()] {
            all.extend_from_slice(&(part.len() as u64).to_le_bytes());
            all.extend_from_slice(part);
        }
    }
    model_set_hash(&all)
}

/// Whether `v` is a content hash as links write them: 16 lowercase hex digits.
fn is_hash(v: &str) -> bool {
    v.len() == 16 && v.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// The controllers a visitor can pick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AgentKind {
    /// The shipped, goal-anchored TD3 actor.
    Td3,
    /// The shipped Double DQN.
    Dqn,
    /// The Jacobian baseline.
    Baseline,
    /// The open-loop planner on the surrogate.
    Planner,
    /// Actions typed by the visitor (replayed from the link's `actions`).
    Manual,
}

/// The plants a run can drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantKind {
    /// The shipped LSTM surrogate (the paper's environment).
    Surrogate,
    /// The shipped stateful surrogate, carried over the whole episode
    /// (`models/lstm_trial.safetensors`).
    SurrogateTrial,
    /// The physics twin with the setup's effects.
    Twin,
    /// The real rig through the bridge (needs a connected bridge).
    Rig,
}

/// The tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskKind {
    /// Regulation to the goal (Table IV's episode).
    Regulation,
    /// The paper's line path.
    Line,
    /// The paper's half-sine path.
    HalfSine,
    /// A path drawn by the visitor (the setup's `path` waypoints).
    Drawn,
}

/// Play speed in the page (a native run ignores it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Speed {
    /// 10 steps per second: the rig's real time.
    X1,
    /// 100 steps per second.
    X10,
    /// As fast as the browser runs it.
    Max,
}

/// What the second run of a comparison changes: the controller, or the plant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compare {
    /// Another controller on the same plant.
    Agent(AgentKind),
    /// The same controller on another plant.
    Plant(PlantKind),
}

macro_rules! names {
    ($t:ty, $($v:path => $s:literal),+ $(,)?) => {
        impl $t {
            /// The name a link uses.
            pub fn as_str(self) -> &'static str {
                match self { $($v => $s),+ }
            }
            /// Every value, in the order the page lists them.
            pub const ALL: &'static [$t] = &[$($v),+];
        }
        impl core::str::FromStr for $t {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($s => Ok($v),)+
                    _ => Err(format!("expected one of {}", [$($s),+].join(", "))),
                }
            }
        }
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

names!(AgentKind, AgentKind::Td3 => "td3", AgentKind::Dqn => "dqn", AgentKind::Baseline => "baseline", AgentKind::Planner => "planner", AgentKind::Manual => "manual");
names!(PlantKind, PlantKind::Surrogate => "surrogate", PlantKind::SurrogateTrial => "surrogate-trial", PlantKind::Twin => "twin", PlantKind::Rig => "rig");
names!(TaskKind, TaskKind::Regulation => "regulation", TaskKind::Line => "line", TaskKind::HalfSine => "half-sine", TaskKind::Drawn => "drawn");
names!(Speed, Speed::X1 => "1", Speed::X10 => "10", Speed::Max => "max");

impl fmt::Display for Compare {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Compare::Agent(a) => a.fmt(f),
            Compare::Plant(p) => p.fmt(f),
        }
    }
}

impl core::str::FromStr for Compare {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if let Ok(p) = s.parse::<PlantKind>() {
            return if p == PlantKind::Rig { Err("the rig cannot be a comparison's second plant".into()) } else { Ok(Compare::Plant(p)) };
        }
        match s.parse::<AgentKind>() {
            Ok(AgentKind::Manual) => Err("a manual run cannot be the second run of a comparison".into()),
            Ok(a) => Ok(Compare::Agent(a)),
            Err(_) => Err("expected an agent (td3, dqn, baseline, planner) or a plant (surrogate, surrogate-trial, twin)".into()),
        }
    }
}

/// A goal moved while a run was going: from step `step` on, the goal is `goal_mm`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Retarget {
    /// The number of steps taken when the goal moved.
    pub step: usize,
    /// The new goal, mm.
    pub goal_mm: [f64; 2],
}

/// Everything a run depends on. [`Setup::default`] is the page's opening setup.
#[derive(Clone, Debug, PartialEq)]
pub struct Setup {
    /// The controller (`agent`).
    pub agent: AgentKind,
    /// The plant (`plant`).
    pub plant: PlantKind,
    /// The twin's effects (`effects`, [`Effects::parse`] syntax).
    pub effects: Effects,
    /// σ = 0.3 mm observation noise on the tracked position (`noise=1`).
    pub noise: bool,
    /// The task (`task`).
    pub task: TaskKind,
    /// The regulation goal, mm (`goal=X,Y`).
    pub goal_mm: [f64; 2],
    /// The start command (Servo1, Servo3), deg (`start=T1,T3`).
    pub start_deg: [f64; 2],
    /// ε of regulation, mm (`eps`).
    pub eps_mm: f64,
    /// Seed of the observation noise and the twin (`seed`).
    pub seed: u64,
    /// Play speed (`speed`).
    pub speed: Speed,
    /// The drawn path's waypoints, mm (`path=X,Y;X,Y;...`).
    pub path_mm: Vec<[f64; 2]>,
    /// Waypoints of the line and half-sine (`waypoints`, default 60).
    pub waypoints: usize,
    /// The waypoint rule's reach, mm (`reach`).
    pub reach_mm: f64,
    /// The waypoint rule's step budget per waypoint (`wp_steps`).
    pub wp_steps: usize,
    /// The second run of a comparison (`compare`).
    pub compare: Option<Compare>,
    /// A manual run's actions (dθ1, dθ3), deg, one per step (`actions=A1,A3;...`).
    pub actions: Vec<[f64; 2]>,
    /// Goals moved during the run (`retarget=STEP:X,Y;...`).
    pub retarget: Vec<Retarget>,
    /// The model set the run used, by its content hash ([`model_set_hash`], `models=HASH`);
    /// `None` for the shipped set. A front end without that set says so and runs nothing
    /// under the link's name.
    pub models: Option<String>,
    /// A recording the page replays with the surrogate's shadow, by its content hash
    /// ([`recording_hash`], `recording=HASH`): the page asks for its files and refuses others.
    pub recording: Option<String>,
}

impl Default for Setup {
    fn default() -> Self {
        let rule = PathRule::default();
        Setup {
            agent: AgentKind::Td3,
            plant: PlantKind::Surrogate,
            effects: Effects::nominal(),
            noise: false,
            task: TaskKind::Regulation,
            goal_mm: REGULATION_GOAL_MM,
            start_deg: [PATH_START.servo1_deg, PATH_START.servo3_deg],
            eps_mm: 0.02,
            seed: 1,
            speed: Speed::X1,
            path_mm: Vec::new(),
            waypoints: 60,
            reach_mm: rule.reach_mm,
            wp_steps: rule.steps_per_waypoint,
            compare: None,
            actions: Vec::new(),
            retarget: Vec::new(),
            models: None,
            recording: None,
        }
    }
}

/// A key the link could not apply, and why. The key was ignored.
#[derive(Clone, Debug, PartialEq)]
pub struct Notice {
    /// The key as written.
    pub key: String,
    /// The value, shortened to [`NOTICE_VALUE_CHARS`] characters.
    pub value: String,
    /// What is wrong with it.
    pub problem: String,
}

/// How much of a bad value a notice repeats.
pub const NOTICE_VALUE_CHARS: usize = 40;

impl fmt::Display for Notice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "'{}={}': {}; ignored", self.key, self.value, self.problem)
    }
}

/// Largest |X| or |Y| a link may name, mm (the workspace is about 70 x 70 mm).
pub const MAX_COORD_MM: f64 = 200.0;
/// Most waypoints a drawn path may have.
pub const MAX_PATH_POINTS: usize = 500;
/// Most manual actions (or goal moves) a link may hold.
pub const MAX_ACTIONS: usize = 20_000;
/// Longest value read, bytes as written in the link (a longer one is refused, not parsed).
pub const MAX_VALUE_BYTES: usize = 400_000;

fn number(v: &str) -> Result<f64, String> {
    let x: f64 = v.trim().parse().map_err(|_| format!("'{}' is not a number", short(v)))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err("not a finite number".into())
    }
}

fn pair(v: &str, what: &str) -> Result<[f64; 2], String> {
    let mut it = v.split(',');
    match (it.next(), it.next(), it.next()) {
        (Some(a), Some(b), None) => Ok([number(a)?, number(b)?]),
        _ => Err(format!("expected {what}")),
    }
}

fn coord(v: &str) -> Result<[f64; 2], String> {
    let p = pair(v, "X,Y in mm")?;
    if p.iter().any(|c| c.abs() > MAX_COORD_MM) {
        return Err(format!("outside ±{MAX_COORD_MM} mm"));
    }
    Ok(p)
}

fn list<T>(v: &str, max: usize, item: impl Fn(&str) -> Result<T, String>) -> Result<Vec<T>, String> {
    if v.is_empty() {
        return Ok(Vec::new());
    }
    let parts: Vec<&str> = v.split(';').collect();
    if parts.len() > max {
        return Err(format!("{} entries, at most {max}", parts.len()));
    }
    parts.iter().enumerate().map(|(i, p)| item(p).map_err(|e| format!("entry {}: {e}", i + 1))).collect()
}

fn short(v: &str) -> String {
    let mut s: String = v.chars().take(NOTICE_VALUE_CHARS).collect();
    if v.chars().count() > NOTICE_VALUE_CHARS {
        s.push('…');
    }
    s
}

fn in_range(x: f64, lo: f64, hi: f64, what: &str) -> Result<f64, String> {
    if (lo..=hi).contains(&x) {
        Ok(x)
    } else {
        Err(format!("{what} must be in [{lo}, {hi}]"))
    }
}

/// A distance in (0, 10] mm (ε, the waypoint reach).
fn up_to_10_mm(v: &str, what: &str) -> Result<f64, String> {
    let x = number(v)?;
    if x > 0.0 && x <= 10.0 {
        Ok(x)
    } else {
        Err(format!("{what} must be in (0, 10] mm"))
    }
}

fn whole(v: &str, lo: usize, hi: usize) -> Result<usize, String> {
    let n: usize = v.trim().parse().map_err(|_| format!("'{}' is not a whole number", short(v)))?;
    if (lo..=hi).contains(&n) {
        Ok(n)
    } else {
        Err(format!("must be in {lo}..={hi}"))
    }
}

/// `%XX` decoding (a `+` stays a `+`: fragments carry no form encoding); a `%` not followed
/// by two hex digits is an error, not passed through.
fn percent_decode(s: &str) -> Result<String, String> {
    let b = s.as_bytes();
    // Two hex digits exactly after every `%` (`%+1` is not one).
    if b.iter().enumerate().any(|(i, &c)| c == b'%' && !b.get(i + 1..i + 3).is_some_and(|h| h.iter().all(u8::is_ascii_hexdigit))) {
        return Err("a '%' not followed by two hex digits".into());
    }
    percent_encoding::percent_decode_str(s).decode_utf8().map(|c| c.into_owned()).map_err(|_| "not UTF-8 once decoded".into())
}

/// What a link's value escapes: all but ASCII letters and digits and `, ; : = . - _ ~ *`
/// (kept readable).
const ESCAPED: &percent_encoding::AsciiSet =
    &percent_encoding::NON_ALPHANUMERIC.remove(b',').remove(b';').remove(b':').remove(b'=').remove(b'.').remove(b'-').remove(b'_').remove(b'~').remove(b'*');

/// Escape what would break a `key=value&...` fragment.
fn percent_encode(s: &str) -> String {
    percent_encoding::utf8_percent_encode(s, ESCAPED).to_string()
}

fn pairs(v: &[[f64; 2]]) -> String {
    v.iter().map(|p| format!("{},{}", p[0], p[1])).collect::<Vec<_>>().join(";")
}

impl Setup {
    /// Read a link: everything after the first `?` and after the first `#` (the fragment's
    /// keys win where both hold one); a string with neither is read whole as the pairs.
    /// Returns the setup and a notice for each key that could not be applied.
    pub fn from_link(link: &str) -> (Setup, Vec<Notice>) {
        let (before, fragment) = match link.split_once('#') {
            Some((b, f)) => (b, Some(f)),
            None => (link, None),
        };
        let query = before.split_once('?').map(|(_, q)| q);
        let mut setup = Setup::default();
        let mut notices = Vec::new();
        match (query, fragment) {
            (None, None) => setup.apply(before, &mut notices),
            (q, f) => {
                for part in [q, f].into_iter().flatten() {
                    setup.apply(part, &mut notices);
                }
            }
        }
        setup.check_consistency(&mut notices);
        (setup, notices)
    }

    /// Apply the `key=value&...` pairs of `pairs` in order.
    fn apply(&mut self, pairs: &str, notices: &mut Vec<Notice>) {
        for item in pairs.split('&').filter(|p| !p.is_empty()) {
            let (raw_key, raw_value) = item.split_once('=').unwrap_or((item, ""));
            let note = |key: &str, value: &str, problem: String| Notice { key: short(key), value: short(value), problem };
            let key = match percent_decode(raw_key) {
                Ok(k) => k,
                Err(e) => {
                    notices.push(note(raw_key, raw_value, format!("key: {e}")));
                    continue;
                }
            };
            if raw_value.len() > MAX_VALUE_BYTES {
                notices.push(note(&key, raw_value, format!("value of {} bytes, at most {MAX_VALUE_BYTES}", raw_value.len())));
                continue;
            }
            let value = match percent_decode(raw_value) {
                Ok(v) => v,
                Err(e) => {
                    notices.push(note(&key, raw_value, e));
                    continue;
                }
            };
            if let Err(problem) = self.set(&key, &value) {
                notices.push(note(&key, &value, problem));
            }
        }
    }

    /// Set one key from its decoded value.
    pub fn set(&mut self, key: &str, v: &str) -> Result<(), String> {
        match key {
            "agent" => self.agent = v.parse()?,
            "plant" => self.plant = v.parse()?,
            "effects" => self.effects = Effects::parse(v).map_err(|e| e.to_string())?,
            "noise" => {
                self.noise = match v {
                    "0" => false,
                    "1" => true,
                    _ => return Err("expected 0 or 1".into()),
                }
            }
            "task" => self.task = v.parse()?,
            "goal" => self.goal_mm = coord(v)?,
            "start" => {
                let [t1, t3] = pair(v, "T1,T3 in deg")?;
                in_range(t1, SERVO1_RANGE_DEG.0, SERVO1_RANGE_DEG.1, "T1 (Servo1, deg)")?;
                in_range(t3, SERVO3_RANGE_DEG.0, SERVO3_RANGE_DEG.1, "T3 (Servo3, deg)")?;
                self.start_deg = [t1, t3];
            }
            "eps" => self.eps_mm = up_to_10_mm(v, "ε")?,
            "seed" => self.seed = v.trim().parse().map_err(|_| format!("'{}' is not a seed (a whole number below 2^64)", short(v)))?,
            "speed" => self.speed = v.parse()?,
            "path" => {
                let p = list(v, MAX_PATH_POINTS, coord)?;
                if p.len() == 1 {
                    return Err("a path needs at least two waypoints".into());
                }
                self.path_mm = p;
            }
            "waypoints" => self.waypoints = whole(v, 2, MAX_PATH_POINTS)?,
            "reach" => self.reach_mm = up_to_10_mm(v, "reach")?,
            "wp_steps" => self.wp_steps = whole(v, 1, 1000)?,
            "compare" => self.compare = if v.is_empty() || v == "none" { None } else { Some(v.parse()?) },
            "actions" => {
                self.actions = list(v, MAX_ACTIONS, |a| {
                    let p = pair(a, "dθ1,dθ3 in deg")?;
                    if p.iter().any(|x| x.abs() > MAX_STEP_DEG) {
                        return Err(format!("an action is at most ±{MAX_STEP_DEG} deg"));
                    }
                    Ok(p)
                })?
            }
            "retarget" => {
                let r = list(v, MAX_ACTIONS, |item| {
                    let (s, g) = item.split_once(':').ok_or("expected STEP:X,Y")?;
                    Ok(Retarget { step: whole(s, 0, usize::MAX)?, goal_mm: coord(g)? })
                })?;
                if r.windows(2).any(|w| w[1].step < w[0].step) {
                    return Err("the steps must not decrease".into());
                }
                self.retarget = r;
            }
            "models" => {
                self.models = match v {
                    "" | "shipped" => None,
                    h if is_hash(h) => Some(h.to_string()),
                    _ => return Err("expected a model set's hash: 16 hex digits (its manifest.json's set_hash)".into()),
                }
            }
            "recording" => {
                self.recording = match v {
                    "" => None,
                    h if is_hash(h) => Some(h.to_string()),
                    _ => return Err("expected a recording's hash: 16 hex digits (catheter check DIR prints it)".into()),
                }
            }
            // The bridge's token (`?token=` in the URL the bridge prints): the page's rig panel
            // reads it; it is never part of a setup or written into a link.
            "token" => {}
            _ => return Err("unknown key".into()),
        }
        Ok(())
    }

    /// Settle combinations that cannot run as written (each with a notice).
    fn check_consistency(&mut self, notices: &mut Vec<Notice>) {
        if self.task == TaskKind::Drawn && self.path_mm.len() < 2 {
            notices.push(Notice {
                key: "task".into(),
                value: "drawn".into(),
                problem: "a drawn task needs a 'path' of two or more waypoints; running regulation".into(),
            });
            self.task = TaskKind::Regulation;
        }
        if self.compare == Some(Compare::Agent(self.agent)) || self.compare == Some(Compare::Plant(self.plant)) {
            let c = self.compare.take().map(|c| c.to_string()).unwrap_or_default();
            notices.push(Notice { key: "compare".into(), value: c, problem: "compares the run with itself".into() });
        }
    }

    /// The `key=value&...` pairs of this setup (main keys always, the others where they differ
    /// from the default): [`Setup::from_link`] reads them back to an equal setup.
    pub fn to_pairs(&self) -> String {
        let d = Setup::default();
        let mut kv: Vec<(&str, String)> = vec![
            ("agent", self.agent.to_string()),
            ("plant", self.plant.to_string()),
            ("effects", self.effects.compact()),
            ("noise", u8::from(self.noise).to_string()),
            ("task", self.task.to_string()),
            ("goal", format!("{},{}", self.goal_mm[0], self.goal_mm[1])),
            ("start", format!("{},{}", self.start_deg[0], self.start_deg[1])),
            ("eps", self.eps_mm.to_string()),
            ("seed", self.seed.to_string()),
            ("speed", self.speed.to_string()),
        ];
        if !self.path_mm.is_empty() {
            kv.push(("path", pairs(&self.path_mm)));
        }
        if self.waypoints != d.waypoints {
            kv.push(("waypoints", self.waypoints.to_string()));
        }
        if self.reach_mm != d.reach_mm {
            kv.push(("reach", self.reach_mm.to_string()));
        }
        if self.wp_steps != d.wp_steps {
            kv.push(("wp_steps", self.wp_steps.to_string()));
        }
        if let Some(c) = self.compare {
            kv.push(("compare", c.to_string()));
        }
        if !self.actions.is_empty() {
            kv.push(("actions", pairs(&self.actions)));
        }
        if let Some(h) = &self.models {
            kv.push(("models", h.clone()));
        }
        if let Some(h) = &self.recording {
            kv.push(("recording", h.clone()));
        }
        if !self.retarget.is_empty() {
            let r: Vec<String> = self.retarget.iter().map(|r| format!("{}:{},{}", r.step, r.goal_mm[0], r.goal_mm[1])).collect();
            kv.push(("retarget", r.join(";")));
        }
        kv.iter().map(|(k, v)| format!("{k}={}", percent_encode(v))).collect::<Vec<_>>().join("&")
    }

    /// A link to this setup on the page at `base` (e.g. `http://127.0.0.1:8080/`).
    pub fn to_link(&self, base: &str) -> String {
        format!("{}#{}", base.split('#').next().unwrap_or(base), self.to_pairs())
    }

    /// The waypoint rule of this setup.
    pub fn path_rule(&self) -> PathRule {
        PathRule { reach_mm: self.reach_mm, steps_per_waypoint: self.wp_steps, ..PathRule::default() }
    }
}

/// `n` random setups from `seed`, every key exercised (random effects from the catalogue, drawn
/// paths, manual actions, goal moves, comparisons): the input of the links' round-trip tests,
/// natively and in the browser.
pub fn generated_setups(n: usize, seed: u64) -> Vec<Setup> {
    use crate::rig::effects::EFFECT_NAMES;
    use crate::rng::Rng;
    let mut r = Rng::new(seed);
    (0..n)
        .map(|_| {
            let mut s = Setup {
                agent: AgentKind::ALL[r.below(AgentKind::ALL.len())],
                plant: PlantKind::ALL[r.below(PlantKind::ALL.len())],
                task: TaskKind::ALL[r.below(TaskKind::ALL.len())],
                speed: Speed::ALL[r.below(Speed::ALL.len())],
                noise: r.coin(),
                goal_mm: [r.range(-30.0, 60.0), r.range(-40.0, 40.0)],
                start_deg: [r.range(SERVO1_RANGE_DEG.0, SERVO1_RANGE_DEG.1), r.range(SERVO3_RANGE_DEG.0, SERVO3_RANGE_DEG.1)],
                eps_mm: r.range(0.001, 2.0),
                seed: r.next_u64(),
                ..Setup::default()
            };
            let k = r.below(4);
            let mut effects = Vec::new();
            for _ in 0..k {
                let mut e = Effect::default_of(EFFECT_NAMES[r.below(EFFECT_NAMES.len())]).expect("catalogue");
                if r.coin() {
                    // A non-default magnitude, written as the parser reads it.
                    let first = e.params().into_iter().find(|(k, _)| *k != "servo" && *k != "steps");
                    if let Some((key, v)) = first {
                        let item = format!("{}:{key}={}", e.name(), (v * r.range(0.5, 1.5) * 1000.0).round() / 1000.0);
                        e = Effect::parse(&item).unwrap_or(e);
                    }
                }
                effects.push(e);
            }
            s.effects = Effects(effects);
            if s.task == TaskKind::Drawn || r.coin() {
                s.path_mm = (0..2 + r.below(40)).map(|_| [r.range(-20.0, 50.0), r.range(-35.0, 35.0)]).collect();
            }
            if s.task == TaskKind::Drawn && s.path_mm.len() < 2 {
                s.task = TaskKind::Regulation;
            }
            if r.coin() {
                s.waypoints = 2 + r.below(200);
                s.reach_mm = r.range(0.01, 1.0);
                s.wp_steps = 1 + r.below(50);
            }
            if r.coin() {
                let c = [
                    Compare::Agent(AgentKind::Td3),
                    Compare::Agent(AgentKind::Dqn),
                    Compare::Agent(AgentKind::Planner),
                    Compare::Plant(PlantKind::Twin),
                    Compare::Plant(PlantKind::Surrogate),
                ];
                let c = c[r.below(c.len())];
                if c != Compare::Agent(s.agent) && c != Compare::Plant(s.plant) {
                    s.compare = Some(c);
                }
            }
            if s.agent == AgentKind::Manual {
                s.actions = (0..r.below(60)).map(|_| [r.range(-5.0, 5.0), (r.range(-5.0, 5.0) * 2.0).round() / 2.0]).collect();
            }
            if r.coin() {
                let mut step = 0;
                s.retarget = (0..r.below(5))
                    .map(|_| {
                        step += r.below(30);
                        Retarget { step, goal_mm: [r.range(-20.0, 50.0), r.range(-35.0, 35.0)] }
                    })
                    .collect();
            }
            // A third name a model set (drawing no more numbers: the setups above stay as they
            // were).
            if s.seed.is_multiple_of(3) {
                s.models = Some(model_set_hash(&s.seed.to_le_bytes()));
            }
            s
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_link_names_its_model_set_by_hash() {
        let h = model_set_hash_of(b"lstm", b"dqn", b"td3");
        assert_eq!(h.len(), 16);
        assert_ne!(h, model_set_hash_of(b"lstm", b"dqn", b"td4"));
        let (s, notes) = Setup::from_link(&format!("#agent=td3&models={h}"));
        assert_eq!((s.models.as_deref(), notes.len()), (Some(h.as_str()), 0));
        assert!(s.to_pairs().contains(&format!("models={h}")));
        // The shipped set is no key at all, so every earlier link still means it.
        assert!(!Setup::default().to_pairs().contains("models"));
        let (s, notes) = Setup::from_link("#models=not-a-hash");
        assert_eq!((s.models, notes[0].key.as_str()), (None, "models"));
    }

    #[test]
    fn default_round_trips_and_reads_the_main_keys() {
        let s = Setup::default();
        let link = s.to_link("http://127.0.0.1:8080/");
        assert_eq!(
            link,
            "http://127.0.0.1:8080/#agent=td3&plant=surrogate&effects=nominal&noise=0&task=regulation&goal=20,-10&start=-45,0&eps=0.02&seed=1&speed=1"
        );
        let (back, notes) = Setup::from_link(&link);
        assert_eq!(back, s);
        assert!(notes.is_empty());
    }

    #[test]
    fn query_and_fragment_are_read_alike_and_the_fragment_wins() {
        let (a, _) = Setup::from_link("http://h/?agent=dqn&seed=4");
        assert_eq!((a.agent, a.seed), (AgentKind::Dqn, 4));
        let (b, _) = Setup::from_link("http://h/?agent=dqn&seed=4#seed=5");
        assert_eq!((b.agent, b.seed), (AgentKind::Dqn, 5));
        let (c, _) = Setup::from_link("agent=baseline&task=half-sine");
        assert_eq!((c.agent, c.task), (AgentKind::Baseline, TaskKind::HalfSine));
    }

    #[test]
    fn bad_keys_give_notices_and_the_rest_applies() {
        let (s, n) = Setup::from_link("#agent=dqn&wobble=3&goal=abc,1&seed=-1&start=500,0&eps=0&effects=backlash:deg=2.5&noise=yes");
        assert_eq!(s.agent, AgentKind::Dqn);
        assert_eq!(s.goal_mm, REGULATION_GOAL_MM);
        assert_eq!(s.effects, Effects::parse("backlash:deg=2.5").unwrap());
        let keys: Vec<&str> = n.iter().map(|n| n.key.as_str()).collect();
        assert_eq!(keys, ["wobble", "goal", "seed", "start", "eps", "noise"]);
        assert!(n[0].problem.contains("unknown key"));
        assert!(n[3].problem.contains("T1"), "{}", n[3]);
    }

    #[test]
    fn effects_and_paths_survive_encoding() {
        let s = Setup {
            plant: PlantKind::Twin,
            effects: Effects::parse("backlash:servo=3:deg=1.5,latency").unwrap(),
            task: TaskKind::Drawn,
            path_mm: vec![[20.0, -10.0], [22.25, -12.5], [25.0, -20.0]],
            compare: Some(Compare::Plant(PlantKind::Surrogate)),
            agent: AgentKind::Manual,
            actions: vec![[1.0, 0.0], [-5.0, 5.0]],
            retarget: vec![Retarget { step: 3, goal_mm: [21.0, -11.0] }],
            ..Setup::default()
        };
        let pairs = s.to_pairs();
        assert!(pairs.contains("effects=backlash:servo=3:deg=1.5,latency"), "{pairs}");
        assert!(pairs.contains("path=20,-10;22.25,-12.5;25,-20"), "{pairs}");
        assert_eq!(Setup::from_link(&format!("#{pairs}")), (s, vec![]));
    }

    #[test]
    fn generated_setups_round_trip() {
        for s in generated_setups(2000, 3) {
            let link = s.to_link("http://127.0.0.1:8080/");
            let (back, notices) = Setup::from_link(&link);
            assert!(notices.is_empty(), "{link}: {notices:?}");
            assert_eq!(back, s, "{link}");
        }
    }

    #[test]
    fn a_value_escapes_what_would_break_a_fragment_and_nothing_else() {
        assert_eq!(super::percent_encode("a b&c#d%é+/?"), "a%20b%26c%23d%25%C3%A9%2B%2F%3F");
        assert_eq!(super::percent_encode("latency:steps=2,noise;x.y-z_w~*"), "latency:steps=2,noise;x.y-z_w~*");
        assert_eq!(super::percent_decode("a%20b%26c%23d%25%C3%A9%2B%2F%3F").as_deref(), Ok("a b&c#d%é+/?"));
        assert!(super::percent_decode("%C3").is_err(), "half a UTF-8 character");
        assert!(super::percent_decode("ab%2").is_err() && super::percent_decode("%").is_err());
    }

    #[test]
    fn percent_escapes_decode_and_bad_ones_are_noticed() {
        let (s, n) = Setup::from_link("#effects=latency%3Asteps%3D2&seed=%zz");
        assert_eq!(s.effects, Effects::parse("latency:steps=2").unwrap());
        assert_eq!(n.len(), 1);
        assert!(n[0].problem.contains("hex"));
        // A sign is not a hex digit.
        let (_, n) = Setup::from_link("#seed=1%+1");
        assert!(n.len() == 1 && n[0].problem.contains("hex"), "{n:?}");
    }
}
