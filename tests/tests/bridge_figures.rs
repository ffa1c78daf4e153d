//! The bridge's figures, which the README quotes, on loopback with the virtual rig: a
//! command's latency from websocket receipt to the bytes written to the board, the state
//! stream's period jitter with 50 observers and one controller, and the bridge's CPU share.
//! A file of its own, so that no other test shares the machine while it measures.

use serde_json::json;
use std::time::{Duration, Instant};
use tests::rig::{BridgeProcess, Client};

/// The figures the README quotes: command latency (receipt to bytes written), the state
/// stream's period jitter at 50 observers and one controller, the bridge's CPU share.
/// `BRIDGE_FIGURES_S` sets the run's length (default 60 s).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn figures_latency_jitter_and_cpu_with_fifty_observers() {
    let secs: f64 = std::env::var("BRIDGE_FIGURES_S").ok().and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let p = BridgeProcess::start(&["--rig", "virtual"]);
    let mut c = Client::authed(&p.addr, "control").await;
    c.state_until(5.0, |s| s["board"] == "ok" && s["tracker"] == "ok").await;
    c.first_move().await;
    let mut observers = Vec::new();
    for _ in 0..50 {
        let mut o = Client::authed(&p.addr, "observe").await;
        observers.push(tokio::spawn(async move {
            let end = Instant::now() + Duration::from_secs_f64(secs);
            let mut arrivals = Vec::new();
            while Instant::now() < end {
                let s = o.state().await;
                arrivals.push((Instant::now(), s["seq"].as_u64().unwrap()));
            }
            arrivals
        }));
    }
    let cpu0 = p.cpu_s();
    let t0 = Instant::now();
    let (mut seq, mut acks, mut states) = (0u64, 0u64, Vec::new());
    let mut next = t0;
    // The controller sends a small step every 100 ms and reads everything that comes back.
    while t0.elapsed().as_secs_f64() < secs {
        next += Duration::from_millis(100);
        seq += 1;
        let t1 = -45.0 + 4.0 * ((seq % 20) as f64 / 10.0 - 1.0).abs();
        c.send(json!({"op": "command", "seq": seq, "servo1": t1, "servo3": 2.0})).await;
        while Instant::now() < next {
            match tokio::time::timeout(next.saturating_duration_since(Instant::now()), c.next_or_closed()).await {
                Ok(Some(v)) if v["op"] == "ack" => acks += 1,
                Ok(Some(v)) if v["op"] == "state" => states.push(v["seq"].as_u64().unwrap()),
                Ok(Some(v)) => panic!("unexpected {v}"),
                Ok(None) => panic!("the bridge closed the controller's socket"),
                Err(_) => break,
            }
        }
    }
    let cpu = (p.cpu_s() - cpu0) / t0.elapsed().as_secs_f64();
    c.send(json!({"op": "stats"})).await;
    // The last acks may come before the stats.
    let stats = loop {
        let v = c.next_or_closed().await.expect("the stats");
        match v["op"].as_str() {
            Some("ack") => acks += 1,
            Some("stats") => break v,
            _ => {}
        }
    };
    let mut gaps_ms = Vec::new();
    for h in observers {
        let a = h.await.unwrap();
        for w in a.windows(2) {
            if w[1].1 == w[0].1 + 1 {
                gaps_ms.push(w[1].0.duration_since(w[0].0).as_secs_f64() * 1000.0);
            }
        }
    }
    let jitter: Vec<f64> = {
        let mut j: Vec<f64> = gaps_ms.iter().map(|g| (g - 100.0).abs()).collect();
        j.sort_by(f64::total_cmp);
        j
    };
    let q = |v: &[f64], f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    let missed = states.windows(2).filter(|w| w[1] != w[0] + 1).count();
    println!(
        "bridge figures ({secs:.0} s, 50 observers + 1 controller, loopback): command latency receipt -> board p50 {} us, p99 {} us, max {} us ({} commands); state period jitter p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} periods); controller missed {missed} of {} states; bridge CPU {:.1} % of one core",
        stats["latency_p50_us"], stats["latency_p99_us"], stats["latency_max_us"], stats["commands_written_at_once"],
        q(&jitter, 0.5), q(&jitter, 0.99), jitter.last().unwrap(), jitter.len(), states.len(), 100.0 * cpu
    );
    assert_eq!(acks, seq, "every command acknowledged");
    assert_eq!(stats["commands"].as_u64(), Some(seq), "every accepted command counted: {stats}");
    assert_eq!(missed, 0, "the controller missed state frames: {states:?}");
    assert!(states.len() as f64 >= secs * 10.0 - 3.0);
}
