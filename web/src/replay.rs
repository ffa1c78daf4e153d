//! Recordings in the page: a folder of trial logs (the bridge's `--record` output, or
//! `catheter collect`'s) dropped into the page and replayed with the surrogate's shadow, trial
//! by trial, at the page's speed. A link names the recording by its content hash
//! (`recording=HASH`, `catheter_core::link::recording_hash`), as it names a model set; opening
//! it asks for the files, and files of another recording are refused by name. No DOM here.

use catheter_core::link::{recording_hash, Speed};
use catheter_core::log::{Sample, TrialLog};

use crate::session::steps_per_second;
use crate::shadow::Shadow;

/// A recording's trials, read as `catheter validate` reads a folder (file-name order).
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// Its content hash.
    pub hash: String,
    /// Its trials: (file name, rows).
    pub trials: Vec<(String, Vec<Sample>)>,
}

impl Recording {
    /// The recording of `files` (name, bytes): its `.csv` trial logs (other files, such as
    /// `collect.json`, are left out of it and of its hash); a log that does not read is named,
    /// with its line and field.
    pub fn read(files: &[(String, Vec<u8>)]) -> Result<Recording, String> {
        let mut csv: Vec<(String, Vec<u8>)> = files.iter().filter(|(n, _)| n.to_ascii_lowercase().ends_with(".csv")).cloned().collect();
        if csv.is_empty() {
            let names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
            return Err(format!("no trial logs (.csv) among the files chosen ({})", names.join(", ")));
        }
        csv.sort_by(|a, b| a.0.cmp(&b.0));
        let mut trials = Vec::with_capacity(csv.len());
        for (name, bytes) in &csv {
            let text = std::str::from_utf8(bytes).map_err(|_| format!("{name}: not text"))?;
            let log = TrialLog::parse(name, text).map_err(|e| e.to_string())?;
            trials.push((name.clone(), log.samples));
        }
        Ok(Recording { hash: recording_hash(&csv), trials })
    }

    /// Rows over all trials.
    pub fn rows(&self) -> usize {
        self.trials.iter().map(|(_, t)| t.len()).sum()
    }
}

/// Why `files` are not the recording `want` (a link's), naming them; `None` when they are.
pub fn refused(want: &str, got: &Recording) -> Option<String> {
    (got.hash != want).then(|| {
        let names: Vec<&str> = got.trials.iter().map(|(n, _)| n.as_str()).collect();
        format!(
            "these files ({}) are recording {}, not the recording {want} this link replays: choose that recording's files, or open the page without its recording= to replay these",
            names.join(", "),
            got.hash
        )
    })
}

/// A recording being replayed: the next trial and row.
#[derive(Clone, Debug)]
pub struct Replay {
    /// The recording.
    pub recording: Recording,
    trial: usize,
    row: usize,
    owed_rows: f64,
}

impl Replay {
    /// A replay of `recording` from its first row.
    pub fn new(recording: Recording) -> Replay {
        Replay { recording, trial: 0, row: 0, owed_rows: 0.0 }
    }

    /// Every row has been fed.
    pub fn done(&self) -> bool {
        self.trial >= self.recording.trials.len()
    }

    /// The trial being replayed (1-based) and how many there are.
    pub fn at(&self) -> (usize, usize) {
        ((self.trial + 1).min(self.recording.trials.len()), self.recording.trials.len())
    }

    /// Feed `shadow` the next row; whether there was one.
    pub fn step(&mut self, shadow: &mut Shadow) -> bool {
        while let Some((name, rows)) = self.recording.trials.get(self.trial) {
            if let Some(s) = rows.get(self.row) {
                shadow.on_row(name, *s);
                self.row += 1;
                return true;
            }
            self.trial += 1;
            self.row = 0;
        }
        false
    }

    /// One animation frame `gap_ms` after the last: the rows the speed owes (a trial's rows
    /// are 100 ms apart: 10 a second at 1x), or as many as `burst_ms` allows at max speed,
    /// timed by `now_ms`; whether rows remain.
    pub fn frame(&mut self, shadow: &mut Shadow, speed: Speed, gap_ms: Option<f64>, burst_ms: f64, now_ms: &dyn Fn() -> f64) -> bool {
        let t0 = now_ms();
        match steps_per_second(speed) {
            Some(rate) => {
                self.owed_rows += rate * gap_ms.unwrap_or(1000.0 / 60.0).min(100.0) / 1000.0;
                while self.owed_rows >= 1.0 && self.step(shadow) {
                    self.owed_rows -= 1.0;
                }
            }
            None => while now_ms() - t0 < burst_ms && self.step(shadow) {},
        }
        !self.done()
    }
}
