//! The camera tracker's input: one JSON object per UDP datagram (or per line of one),
//! `{"t_s": 12.345, "x_mm": 101.2, "y_mm": 54.0, "confidence": 0.93}`, the tip in the image
//! frame of the paper's logs. `t_s` is the tracker's own clock at the frame (any origin);
//! `confidence` (0-1) and `latency_s` (from the frame's capture to the sample) are optional. The
//! bridge keeps the latest sample, when it arrived and when it was seen ([`Latest`]); a sample
//! older than [`STALE_S`] is shown as stale, never replaced by a guess.

use catheter_wire::{TrackerHealth, TrackerStatus};
use std::collections::VecDeque;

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

/// The recorder takes samples once the window holds this many.
pub const MIN_SAMPLES: usize = 10;

/// How far back the clock offset between the tracker and the bridge is taken, s.
const OFFSET_WINDOW_S: f64 = 2.0;

/// The latest sample, when it arrived and when the tracker saw it, on the bridge's clock (s).
///
/// When a sample was seen: its arrival less its stated `latency_s`, less how much later it came
/// than the promptest sample of the last [`OFFSET_WINDOW_S`] (measured on the tracker's own
/// `t_s`: a sample delayed by the network or the tracker's load is seen when its `t_s` says,
/// not when it came). A sample seen before the latest one (reordered, or a duplicate) is
/// counted and dropped.
#[derive(Clone, Debug, Default)]
pub struct Latest {
    /// The sample.
    pub sample: Option<TipSample>,
    /// When it arrived, s.
    pub at_s: Option<f64>,
    /// When the tracker saw it, s.
    pub seen_s: Option<f64>,
    /// Datagrams that were not a sample.
    pub rejected: u64,
    /// Samples dropped because they were seen no later than the latest.
    pub late: u64,
    /// The arrivals of the last second, for the rate.
    arrivals: VecDeque<f64>,
    /// (arrival, arrival - latency - t_s) of the last [`OFFSET_WINDOW_S`].
    offsets: VecDeque<(f64, f64)>,
    /// The bridge's own tracking loop's figures, when it runs one (`--tracker camera:...`).
    pub live: Option<catheter_tracker::live::Status>,
}

impl Latest {
    /// A sample that arrived at `at_s`; false when it was dropped (seen no later than the
    /// latest).
    pub fn take(&mut self, sample: TipSample, at_s: f64) -> bool {
        let prompt = at_s - sample.latency_s.unwrap_or(0.0);
        while self.offsets.front().is_some_and(|(a, _)| at_s - a > OFFSET_WINDOW_S) {
            self.offsets.pop_front();
        }
        // A tracker that restarted (its clock jumped by more than a second) starts afresh.
        if self.offsets.iter().any(|(_, o)| (prompt - sample.t_s - o).abs() > 1.0) {
            self.offsets.clear();
        }
        self.offsets.push_back((at_s, prompt - sample.t_s));
        let offset = self.offsets.iter().map(|(_, o)| *o).fold(f64::INFINITY, f64::min);
        let seen = (sample.t_s + offset).min(prompt);
        if self.seen_s.is_some_and(|s| seen <= s) {
            self.late += 1;
            return false;
        }
        self.sample = Some(sample);
        self.at_s = Some(at_s);
        self.seen_s = Some(seen);
        while self.arrivals.front().is_some_and(|a| at_s - a > 1.0) {
            self.arrivals.pop_front();
        }
        self.arrivals.push_back(at_s);
        true
    }

    /// The latest tip as the recorder takes it: when it was seen, how much earlier it may have
    /// been (the spread of the lateness over the window), and where. `None` until the window
    /// holds [`MIN_SAMPLES`] samples: the lateness of too few says too little.
    pub fn tip(&self) -> Option<crate::recorder::Tip> {
        if self.offsets.len() < MIN_SAMPLES {
            return None;
        }
        let (lo, hi) = self.offsets.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, o)| (lo.min(*o), hi.max(*o)));
        let s = self.sample?;
        Some(crate::recorder::Tip { seen_s: self.seen_s?, margin_s: hi - lo, mm: [s.x_mm, s.y_mm] })
    }

    /// The frame rate, latency and confidence: the bridge's own loop's, or measured on the
    /// samples that arrive (their rate over the last second, the last one's latency and
    /// confidence). `view`: whether a view is served.
    pub fn status(&self, now_s: f64, view: bool) -> TrackerStatus {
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
                fps: self.arrivals.iter().filter(|a| now_s - **a <= 1.0).count() as f64,
                latency_s: self.sample.and_then(|s| s.latency_s),
                confidence: self.sample.and_then(|s| s.confidence),
                why_not: None,
                problem: None,
                view,
            },
        }
    }

    /// Its age (since it arrived), s.
    pub fn age_s(&self, now_s: f64) -> Option<f64> {
        self.at_s.map(|a| (now_s - a).max(0.0))
    }
    /// Fresh, stale (older than [`STALE_S`]) or missing.
    pub fn health(&self, now_s: f64) -> TrackerHealth {
        match self.age_s(now_s) {
            None => TrackerHealth::Missing,
            Some(a) if a > STALE_S => TrackerHealth::Stale,
            Some(_) => TrackerHealth::Ok,
        }
    }
}

/// What arrived on the tracker's socket: a sample, or a datagram line that was not one.
#[derive(Clone, Debug)]
pub enum Received {
    /// A sample.
    Sample(TipSample),
    /// Not a sample.
    Rejected,
}

/// Receive samples on `socket` and hand each to `to` with its arrival (the bridge's clock, s:
/// `clock`), until the socket fails or `to` returns false.
pub async fn listen(socket: tokio::net::UdpSocket, clock: impl Fn() -> f64, to: impl Fn(f64, Received) -> bool) {
    let mut buf = vec![0u8; 2048];
    loop {
        let Ok(n) = socket.recv(&mut buf).await else {
            // A failed receive (an ICMP error on some systems) is not the end of the socket; a
            // pause, as before the hub, so that a lasting error does not spin a core.
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
            continue;
        };
        let text = String::from_utf8_lossy(&buf[..n]);
        let now = clock();
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let r = parse(line).map_or(Received::Rejected, Received::Sample);
            if !to(now, r) {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_late_sample_is_seen_when_its_own_clock_says_and_a_reordered_one_is_dropped() {
        let s = |t_s: f64| TipSample { t_s, x_mm: t_s, y_mm: 0.0, confidence: None, latency_s: Some(0.01) };
        let mut l = Latest::default();
        // The tracker's clock starts at 100 s; the first two come promptly (10 ms latency).
        l.take(s(100.0), 5.01);
        l.take(s(100.1), 5.11);
        assert!((l.seen_s.unwrap() - 5.1).abs() < 1e-9);
        // The third is 30 ms late: seen at 5.2 s all the same.
        l.take(s(100.2), 5.24);
        assert!((l.seen_s.unwrap() - 5.2).abs() < 1e-9);
        // One seen before it, arriving after, and a duplicate: dropped.
        l.take(s(100.15), 5.25);
        l.take(s(100.2), 5.26);
        assert_eq!((l.late, l.sample.unwrap().t_s), (2, 100.2));
    }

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
