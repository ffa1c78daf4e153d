//! What the browser tests that drive the rig from the page share: the page's readiness, a
//! run played to its end, the bridge's clock seen by an observer, and the test's paths.

use std::path::PathBuf;
use std::time::Duration;

use crate::rig::BridgeProcess;
use crate::webdriver::Session;

/// A path `cargo xtask test` sets for the browser tests (the page's `dist/`, the output folder).
pub fn env_path(key: &str) -> PathBuf {
    PathBuf::from(std::env::var_os(key).unwrap_or_else(|| panic!("{key} is not set: run this test through `cargo xtask test`")))
}

/// The page is connected to the bridge, in control, with a live tracker.
pub const CONNECTED: &str =
    "const e = document.getElementById('rig-status'); return e && e.dataset.conn === 'open' && e.dataset.role === 'control' && e.dataset.tracker === 'ok';";

/// Let `n` of the bridge's state frames go by (an observer's view of its clock).
pub fn bridge_states(p: &BridgeProcess, n: usize) {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let mut obs = crate::rig::Client::authed(&p.addr, "observe").await;
        obs.states(n).await;
    });
}

/// Click play (the first move made) and wait for the run on the rig to end; the first metrics
/// column, the rig's status line and the fingerprint.
pub fn play_to_end(s: &Session) -> serde_json::Value {
    let started = "return document.getElementById('run-status').textContent.includes('on the rig') || document.getElementById('run-status').textContent.includes('rig to the start');";
    let shown = "const e = document.getElementById('rig-error'); return [document.getElementById('run-status').textContent, document.getElementById('rig-status').textContent, e && e.textContent];";
    // Ready to run: in control, the tracker live, no first move waiting, not e-stopped. Then
    // one click, dispatched in the page (no pointer to land on a button being redrawn).
    let ready = format!(
        "{} && !document.getElementById('rig-first-move') && document.getElementById('rig-status').dataset.safety !== 'estop'",
        CONNECTED.trim_end_matches(';')
    );
    s.wait_until(&ready, Duration::from_secs(30)).unwrap();
    s.js("document.getElementById('play').click();", vec![]).unwrap();
    if let Err(e) = s.wait_until(started, Duration::from_secs(10)) {
        if let Some(out) = std::env::var_os("E2E_OUT") {
            let _ = std::fs::write(PathBuf::from(out).join("failed-to-start.png"), s.screenshot().unwrap_or_default());
        }
        panic!("{e}: the page showed {} (screenshot: failed-to-start.png)", s.js(shown, vec![]).unwrap());
    }
    // Done: the run's figures final, and the rig no longer driven (while it goes to the start,
    // the runs before it still read as done).
    s.wait_until(
        "const e = document.getElementById('run-status'); return e && e.dataset.done === 'true' && !e.textContent.includes('on the rig') && !e.textContent.includes('rig to the start');",
        Duration::from_secs(120),
    )
    .unwrap();
    s.js(
        "const cells = {}; for (const td of document.querySelectorAll('#metrics td[data-key]')) { if (!(td.dataset.key in cells)) cells[td.dataset.key] = td.textContent; }
         return {cells, status: document.getElementById('rig-status').textContent, fp: document.getElementById('fingerprint').textContent};",
        vec![],
    )
    .unwrap()
}

/// Make the board's first move from the page (it waits for it after power-up).
pub fn first_move(s: &Session) {
    s.wait_until("return !!document.getElementById('rig-first-move');", Duration::from_secs(10)).unwrap();
    let first = s.find("#rig-first-move").unwrap();
    s.click(&first).unwrap();
    s.wait_until("return !document.getElementById('rig-first-move');", Duration::from_secs(5)).unwrap();
}

/// `catheter ARGS` (the binary beside the tests), from the workspace; its standard output, or
/// a panic with both outputs if it fails.
pub fn catheter(args: &[&str]) -> String {
    let o = std::process::Command::new(crate::rig::catheter_binary()).current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).args(args).output().unwrap();
    assert!(o.status.success(), "catheter {}: {}{}", args.join(" "), String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}
