//! What the bridge is started with: the rig, the tracker, the limits, the recording, the page
//! and the model set ([`Config`]), parsed from the command line by `main`.

use crate::board::{BoardKind, Calibration};
use crate::safety::Limits;
use crate::virtual_rig::MaestroSettings;
use catheter_tracker::source::SourceSpec;
use catheter_twin::rig::effects::Effects;
use catheter_twin::rig::geometry::RigGeometry;
use catheter_wire as wire;
use std::net::SocketAddr;
use std::path::PathBuf;

/// Which rig (`--rig`).
#[derive(Clone, Debug, PartialEq)]
pub enum RigSpec {
    /// The twin behind a virtual Maestro on a pty.
    Virtual,
    /// A real board on a serial port.
    Board(BoardKind, String),
}

impl std::str::FromStr for RigSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.split_once(':') {
            _ if s == "virtual" => Ok(RigSpec::Virtual),
            Some(("maestro", p)) if !p.is_empty() => Ok(RigSpec::Board(BoardKind::Maestro, p.into())),
            Some(("ascii", p)) if !p.is_empty() => Ok(RigSpec::Board(BoardKind::Ascii, p.into())),
            _ => Err(format!("'{s}': expected virtual, maestro:PORT or ascii:PORT (e.g. maestro:/dev/ttyACM0)")),
        }
    }
}

/// Where the tracker's samples come from (`--tracker`).
#[derive(Clone, Debug, PartialEq)]
pub enum TrackerSpec {
    /// The virtual rig's own tracker (only with `--rig virtual`): the twin's tip as its camera
    /// model measures it.
    Virtual,
    /// The virtual rig seen through a rendered camera (only with `--rig virtual`): each step's
    /// frame of the twin's catheter, run through the project's tracker.
    VirtualCamera,
    /// UDP datagrams arriving at this address.
    Udp(SocketAddr),
    /// The bridge runs the tracker itself on a camera or a recording (`camera:DEVICE`,
    /// `frames:DIR`, `mjpeg:FILE`), with `--camera-calibration`.
    Camera(SourceSpec),
}

impl std::fmt::Display for TrackerSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TrackerSpec::Virtual => write!(f, "virtual"),
            TrackerSpec::VirtualCamera => write!(f, "virtual-camera"),
            TrackerSpec::Udp(a) => write!(f, "udp:{a}"),
            TrackerSpec::Camera(s) => write!(f, "{s}"),
        }
    }
}

impl std::str::FromStr for TrackerSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "virtual" => return Ok(TrackerSpec::Virtual),
            "virtual-camera" => return Ok(TrackerSpec::VirtualCamera),
            _ => {}
        }
        if ["camera:", "frames:", "mjpeg:"].iter().any(|p| s.starts_with(p)) {
            return s.parse().map(TrackerSpec::Camera);
        }
        match s.strip_prefix("udp:").map(str::parse::<SocketAddr>) {
            Some(Ok(a)) => Ok(TrackerSpec::Udp(a)),
            _ => Err(format!("'{s}': expected virtual, virtual-camera, udp:ADDR:PORT (e.g. udp:0.0.0.0:5005), camera:DEVICE, frames:DIR or mjpeg:FILE")),
        }
    }
}

/// Everything the bridge is started with.
#[derive(Clone, Debug)]
pub struct Config {
    /// The rig.
    pub rig: RigSpec,
    /// The board's angle-to-pulse calibration.
    pub calibration: Calibration,
    /// The tracker.
    pub tracker: TrackerSpec,
    /// The camera's calibration, for a tracker the bridge runs itself.
    pub camera_calibration: Option<catheter_tracker::calibration::Calibration>,
    /// The token clients must present.
    pub token: String,
    /// Record each session's trials here.
    pub record: Option<PathBuf>,
    /// Origins allowed besides the bridge's own address.
    pub allow_origins: Vec<String>,
    /// The safety limits (the safe pose among them).
    pub limits: Limits,
    /// The built page, if any.
    pub www: Option<PathBuf>,
    /// The virtual rig's effects and seed.
    pub effects: Effects,
    /// The virtual rig's geometry (the paper's rig by default).
    pub geometry: RigGeometry,
    /// The virtual twin's seed.
    pub seed: u64,
    /// How the virtual rig's Maestro is set up (only with [`RigSpec::Virtual`]).
    pub virtual_maestro: MaestroSettings,
    /// Keep the last targets written here, and make the first move after power-up to them
    /// ([`crate::last_targets`]).
    pub state_file: Option<PathBuf>,
    /// Make the first move without asking (`--first-move auto`): for a rig parked where the
    /// first move goes.
    pub first_move_auto: bool,
    /// A model set (`catheter train set`) the page offers in place of the shipped one, served
    /// at `/models/` ([`MODEL_SET_FILES`]).
    pub models: Option<PathBuf>,
    /// A board's servos' own speed, deg/s (`--servo-speed-deg-s`), stated in `hello`; the
    /// virtual rig states its twin's.
    pub servo_speed_deg_s: Option<f64>,
}

/// The files of a model set the bridge serves at `/models/NAME`.
pub const MODEL_SET_FILES: [&str; 4] = ["manifest.json", "lstm.safetensors", "dqn.safetensors", "td3.safetensors"];

/// Check the model set in `dir`: its files are there and its manifest's `set_hash` is theirs
/// ([`wire::model_set::Manifest::vouch`]). The hash comes back.
pub fn check_model_set(dir: &std::path::Path) -> Result<String, String> {
    use wire::model_set::{Manifest, SetHash};
    let read = |n: &str| std::fs::read(dir.join(n)).map_err(|e| format!("--models {}: {n}: {e}", dir.display()));
    let files = SetHash::of(&read("lstm.safetensors")?, &read("dqn.safetensors")?, &read("td3.safetensors")?);
    let vouched = Manifest::parse(&read("manifest.json")?).and_then(|m| m.vouch(files));
    vouched.map(String::from).map_err(|e| format!("--models {}: {e}", dir.display()))
}

/// The session's name: the start time, UTC.
pub fn session_name() -> String {
    let t = time::OffsetDateTime::now_utc();
    format!("session-{:04}{:02}{:02}-{:02}{:02}{:02}", t.year(), u8::from(t.month()), t.day(), t.hour(), t.minute(), t.second())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_name_the_accepted_forms() {
        assert_eq!("virtual".parse::<RigSpec>(), Ok(RigSpec::Virtual));
        assert_eq!("maestro:/dev/ttyACM0".parse::<RigSpec>(), Ok(RigSpec::Board(BoardKind::Maestro, "/dev/ttyACM0".into())));
        assert!("maestro:".parse::<RigSpec>().unwrap_err().contains("maestro:PORT"));
        assert_eq!("udp:0.0.0.0:5005".parse::<TrackerSpec>(), Ok(TrackerSpec::Udp("0.0.0.0:5005".parse().unwrap())));
        assert!("udp:nowhere".parse::<TrackerSpec>().is_err());
        let name = session_name();
        assert!(name.starts_with("session-20") && name.len() == "session-20261221-021749".len(), "{name}");
    }
}
