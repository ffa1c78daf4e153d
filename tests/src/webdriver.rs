//! A small W3C WebDriver client (HTTP by `ureq`): enough to drive Debian's chromedriver from
//! the end-to-end tests: sessions, navigation, scripts, elements, pointer and key actions,
//! screenshots.

use base64::Engine;
use serde_json::{json, Value};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The key under which WebDriver names an element reference.
pub const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

/// A running chromedriver, stopped on drop.
pub struct Driver {
    child: Child,
    http: Http,
}

/// The driver's HTTP endpoint.
#[derive(Clone)]
struct Http {
    agent: ureq::Agent,
    base: String,
}

impl Http {
    fn new(port: u16) -> Http {
        // WebDriver answers its errors with 4xx/5xx and a JSON body: read them as answers.
        let agent = ureq::Agent::config_builder().timeout_global(Some(Duration::from_secs(120))).http_status_as_error(false).build().into();
        Http { agent, base: format!("http://127.0.0.1:{port}") }
    }

    /// One exchange; the JSON body of the answer.
    fn call(&self, method: &str, path: &str, body: Option<&Value>) -> Result<Value, String> {
        let url = format!("{}{path}", self.base);
        let answer = match method {
            "POST" => self.agent.post(&url).header("Content-Type", "application/json").send(body.map(Value::to_string).unwrap_or_default()),
            "DELETE" => self.agent.delete(&url).call(),
            _ => self.agent.get(&url).call(),
        }
        .map_err(|e| format!("{method} {path}: chromedriver: {e}"))?;
        // Screenshots of a large window run to megabytes.
        let text =
            answer.into_body().with_config().limit(256 << 20).read_to_string().map_err(|e| format!("{method} {path}: reading chromedriver's answer: {e}"))?;
        serde_json::from_str(&text).map_err(|e| format!("chromedriver's answer is not JSON ({e}): {text}"))
    }
}

impl Driver {
    /// Start `/usr/bin/chromedriver` on a loopback port it picks itself (`--port=0`: no port
    /// found free and then taken by another process) and read that port from its first lines.
    pub fn start() -> Result<Driver, String> {
        use std::io::BufRead;
        let mut child = Command::new("/usr/bin/chromedriver")
            .arg("--port=0")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot start /usr/bin/chromedriver (cargo xtask test installs Debian's chromium-driver): {e}"))?;
        // Its lines on a thread, the rest of them read there too, so that it never waits on a
        // full pipe; the port within 20 s, or what it printed instead.
        let out = child.stdout.take().expect("piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for l in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                let _ = tx.send(l);
            }
        });
        let port = (|| {
            let mut said = Vec::new();
            loop {
                let l = rx.recv_timeout(Duration::from_secs(20)).map_err(|e| {
                    let why = if matches!(e, std::sync::mpsc::RecvTimeoutError::Timeout) {
                        "did not name its port in 20 s"
                    } else {
                        "stopped before it named its port"
                    };
                    format!("chromedriver {why}: {}", said.join(" / "))
                })?;
                if l.contains("started successfully") {
                    return l
                        .split_once(" on port ")
                        .and_then(|(_, p)| p.trim_end_matches('.').parse::<u16>().ok())
                        .ok_or_else(|| format!("chromedriver started but named no port (one from before --port=0 named it?): {l}"));
                }
                said.push(l);
            }
        })();
        let port = match port {
            Ok(p) => p,
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(e);
            }
        };
        let d = Driver { child, http: Http::new(port) };
        let v = d.http.call("GET", "/status", None)?;
        if v["value"]["ready"] != true {
            return Err(format!("chromedriver says it is not ready: {v}"));
        }
        Ok(d)
    }

    /// A new headless Chromium session of `width` x `height` pixels.
    pub fn session(&self, width: u32, height: u32) -> Result<Session, String> {
        let caps = json!({"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {
            "binary": "/usr/bin/chromium",
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync", "--no-first-run", format!("--window-size={width},{height}")]
        }}}});
        let v = self.http.call("POST", "/session", Some(&caps))?;
        let id = v["value"]["sessionId"].as_str().ok_or_else(|| format!("no session: {v}"))?.to_string();
        Ok(Session { http: self.http.clone(), id })
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A browser session, closed on drop.
pub struct Session {
    http: Http,
    id: String,
}

impl Session {
    fn cmd(&self, method: &str, path: &str, body: Option<Value>) -> Result<Value, String> {
        let v = self.http.call(method, &format!("/session/{}{path}", self.id), body.as_ref())?;
        if let Some(e) = v["value"]["error"].as_str() {
            return Err(format!("{method} {path}: {e}: {}", v["value"]["message"].as_str().unwrap_or("")));
        }
        Ok(v["value"].clone())
    }

    /// Open `url`.
    pub fn goto(&self, url: &str) -> Result<(), String> {
        self.cmd("POST", "/url", Some(json!({"url": url}))).map(|_| ())
    }

    /// Run `script` (a function body; `arguments` holds `args`) and return its value.
    pub fn js(&self, script: &str, args: Vec<Value>) -> Result<Value, String> {
        self.cmd("POST", "/execute/sync", Some(json!({"script": script, "args": args})))
    }

    /// The first element matching the CSS `selector`.
    pub fn find(&self, selector: &str) -> Result<Value, String> {
        let v = self.cmd("POST", "/element", Some(json!({"using": "css selector", "value": selector})))?;
        Ok(json!({ELEMENT: v[ELEMENT].clone()}))
    }

    /// Click the element.
    pub fn click(&self, el: &Value) -> Result<(), String> {
        self.cmd("POST", &format!("/element/{}/click", el[ELEMENT].as_str().unwrap_or("")), Some(json!({}))).map(|_| ())
    }

    /// Type `text` into the element; for an `<input type=file>`, the files' paths, one per line.
    pub fn send_keys(&self, el: &Value, text: &str) -> Result<(), String> {
        self.cmd("POST", &format!("/element/{}/value", el[ELEMENT].as_str().unwrap_or("")), Some(json!({"text": text}))).map(|_| ())
    }

    /// Perform W3C actions (pointer or key sequences).
    pub fn actions(&self, actions: Value) -> Result<(), String> {
        self.cmd("POST", "/actions", Some(json!({"actions": actions})))?;
        self.cmd("DELETE", "/actions", None).map(|_| ())
    }

    /// Wait until `script` (a function body) returns a truthy value; its value
    /// ([`Session::wait_until`]: the page's own changes and frames drive the wait).
    pub fn wait_for(&self, script: &str, timeout: Duration) -> Result<Value, String> {
        self.wait_until(script, timeout)
    }

    /// Wait until `script` (a function body) returns a truthy value, checked in the page itself
    /// at once, then at each change of the document (a `MutationObserver`) and at each of the
    /// page's animation frames (what changes no node: the address, an input's value, an image
    /// that finished loading): no timer on either side, so the page's own changes and frames
    /// drive the wait and the harness takes no time on its main thread meanwhile. `timeout` is
    /// a hang guard (WebDriver's script timeout), not a timing. Its value.
    pub fn wait_until(&self, script: &str, timeout: Duration) -> Result<Value, String> {
        self.cmd("POST", "/timeouts", Some(json!({"script": timeout.as_millis() as u64})))?;
        let body = format!(
            "const done = arguments[arguments.length - 1];
             const check = () => {{ try {{ return (() => {{ {script} }})(); }} catch (e) {{ return null; }} }};
             const first = check();
             if (first) return done(first);
             let over = false;
             const settle = () => {{ if (over) return; const v = check(); if (v) {{ over = true; watch.disconnect(); done(v); }} }};
             const watch = new MutationObserver(settle);
             watch.observe(document, {{subtree: true, childList: true, attributes: true, characterData: true}});
             const frame = () => {{ settle(); if (!over) requestAnimationFrame(frame); }};
             requestAnimationFrame(frame);"
        );
        self.cmd("POST", "/execute/async", Some(json!({"script": body, "args": []})))
            .map_err(|e| format!("no change of the page made this true within {timeout:?} ({e}): {script}"))
    }

    /// [`Session::wait_until`] `condition` (a JS expression) is truthy.
    pub fn wait_in_page(&self, condition: &str, timeout: Duration) -> Result<Value, String> {
        self.wait_until(&format!("return ({condition});"), timeout)
    }

    /// A PNG screenshot of the window.
    pub fn screenshot(&self) -> Result<Vec<u8>, String> {
        let v = self.cmd("GET", "/screenshot", None)?;
        base64::engine::general_purpose::STANDARD.decode(v.as_str().ok_or("no screenshot data")?).map_err(|e| format!("the screenshot is not base64: {e}"))
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        let _ = self.http.call("DELETE", &format!("/session/{}", self.id), None);
    }
}
