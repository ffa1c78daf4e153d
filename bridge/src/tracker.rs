//! The camera tracker's input: one JSON object per UDP datagram (or per line of one),
//! `{"t_s": 12.345, "x_mm": 101.2, "y_mm": 54.0, "confidence": 0.93}`, the tip in the image
//! frame of the paper's logs. `t_s` is the tracker's own clock at the frame (any origin);
//! `confidence` (0-1) and `latency_s` (from the frame's capture to the sample) are optional. The bridge keeps the latest sample and when it arrived; a
//! sample older than [`STALE_S`] is shown as stale, never replaced by a guess.

use catheter_wire::{TrackerHealth, TrackerStatus};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A sample older than this is stale, s (six frames at the paper's 30 Hz).
pub const STALE_S: f64 = 0.2;

pub use catheter_wire::TipSample;

/// Parse one message; `None` for anything else (counted, never fatal).
pub fn parse(line: &str) -> Option<TipSample> {
    let s: TipSample = serde_json::from_str(line.trim()).ok()?;
    let ok = [s.t_s, s.x_mm, s.y_mm].iter().all(|v| v.is_finite())
        && s.confidence.is_none_or(|c| (0.0..=1.0).contains(&c))
        && s.latency_s.is_none_or(|l| l.is_finite() && l >= 0.0);
    ok.then_some(s)
}

/// The latest sample and its arrival.
#[derive(Clone, Debug, Default)]
pub struct Latest {
    /// The sample.
    pub sample: Option<TipSample>,
    /// When it arrived.
    pub at: Option<Instant>,
    /// Datagrams that were not a sample.
    pub rejected: u64,
    /// The arrivals of the last second, for the rate.
    arrivals: VecDeque<Instant>,
    /// The bridge's own tracking loop's figures, when it runs one (`--tracker camera:...`).
    pub live: Option<catheter_tracker::live::Status>,
}

impl Latest {
    /// A sample taken at `at` (its arrival, or its frame's capture in process).
    pub fn take(&mut self, sample: TipSample, at: Instant) {
        self.sample = Some(sample);
        self.at = Some(at);
        while self.arrivals.front().is_some_and(|a| at.saturating_duration_since(*a) > Duration::from_secs(1)) {
            self.arrivals.pop_front();
        }
        self.arrivals.push_back(at);
    }

    /// The frame rate, latency and confidence: the bridge's own loop's, or measured on the
    /// samples that arrive (their rate over the last second, the last one's latency and
    /// confidence). `view`: whether a view is served.
    pub fn status(&self, now: Instant, view: bool) -> TrackerStatus {
        match &self.live {
            Some(l) => TrackerStatus {
                fps: l.fps,
                latency_s: (l.frames > 0).then_some(l.latency_s),
                confidence: (l.frames > 0).then_some(l.confidence),
                why_not: l.why_not.clone(),
                problem: l.problem.clone(),
                view,
            },
            None => TrackerStatus {
                fps: self.arrivals.iter().filter(|a| now.saturating_duration_since(**a) <= Duration::from_secs(1)).count() as f64,
                latency_s: self.sample.and_then(|s| s.latency_s),
                confidence: self.sample.and_then(|s| s.confidence),
                why_not: None,
                problem: None,
                view,
            },
        }
    }

    /// Its age, s.
    pub fn age_s(&self, now: Instant) -> Option<f64> {
        self.at.map(|a| now.saturating_duration_since(a).as_secs_f64())
    }
    /// Fresh, stale (older than [`STALE_S`]) or missing.
    pub fn health(&self, now: Instant) -> TrackerHealth {
        match self.age_s(now) {
            None => TrackerHealth::Missing,
            Some(a) if a > STALE_S => TrackerHealth::Stale,
            Some(_) => TrackerHealth::Ok,
        }
    }
}

/// Receive samples on `socket` into `latest` until the socket fails.
pub async fn listen(socket: tokio::net::UdpSocket, latest: Arc<Mutex<Latest>>) {
    let mut buf = vec![0u8; 2048];
    loop {
        let Ok(n) = socket.recv(&mut buf).await else {
            tokio::time::sleep(Duration::from_millis(50)).await;
            continue;
        };
        let text = String::from_utf8_lossy(&buf[..n]);
        let now = Instant::now();
        let mut l = latest.lock().unwrap();
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            match parse(line) {
                Some(s) => l.take(s, now),
                None => l.rejected += 1,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn reads_samples_and_refuses_the_rest() {
        let s = super::parse(r#"{"t_s":1.5,"x_mm":100,"y_mm":50.25,"confidence":0.9}"#).unwrap();
        assert_eq!((s.t_s, s.x_mm, s.y_mm, s.confidence), (1.5, 100.0, 50.25, Some(0.9)));
        assert!(super::parse(r#"{"t_s":1.5,"x_mm":100,"y_mm":50.25}"#).unwrap().confidence.is_none());
        for bad in ["", "{}", r#"{"t_s":1,"x_mm":"a","y_mm":0}"#, r#"{"t_s":1,"x_mm":1,"y_mm":0,"confidence":2}"#] {
            assert!(super::parse(bad).is_none(), "{bad}");
        }
    }
}
