//! A small W3C WebDriver client over plain HTTP/1.1 (std only): enough to drive Debian's
//! chromedriver from the end-to-end test: sessions, navigation, scripts, elements, pointer and
//! key actions, screenshots.

use serde_json::{json, Value};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The key under which WebDriver names an element reference.
pub const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

/// A running chromedriver, stopped on drop.
pub struct Driver {
    child: Child,
    port: u16,
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).expect("a free port on loopback")
}

/// One HTTP exchange with the driver; the JSON body of its answer.
fn http(port: u16, method: &str, path: &str, body: Option<&Value>) -> Result<Value, String> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).map_err(|e| format!("connecting to chromedriver: {e}"))?;
    s.set_read_timeout(Some(Duration::from_secs(120))).ok();
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).map_err(|e| e.to_string())?;
    // chromedriver keeps the connection open: read the head, then exactly the body it announces.
    let mut raw = Vec::new();
    let mut buf = [0u8; 64 * 1024];
    let complete = |raw: &[u8]| -> Option<Vec<u8>> {
        let split = raw.windows(4).position(|w| w == b"\r\n\r\n")?;
        let head = String::from_utf8_lossy(&raw[..split]).to_lowercase();
        let body = &raw[split + 4..];
        if head.contains("transfer-encoding: chunked") {
            return body.ends_with(b"0\r\n\r\n").then(|| dechunk(body));
        }
        let len: usize = head.lines().find_map(|l| l.strip_prefix("content-length:")).and_then(|v| v.trim().parse().ok()).unwrap_or(0);
        (body.len() >= len).then(|| body[..len].to_vec())
    };
    let payload = loop {
        if let Some(p) = complete(&raw) {
            break p;
        }
        let n = s.read(&mut buf).map_err(|e| format!("reading chromedriver's answer: {e}"))?;
        if n == 0 {
            return Err(format!("chromedriver closed the connection mid-answer: {}", String::from_utf8_lossy(&raw)));
        }
        raw.extend_from_slice(&buf[..n]);
    };
    serde_json::from_slice(&payload).map_err(|e| format!("chromedriver's answer is not JSON ({e}): {}", String::from_utf8_lossy(&payload)))
}

fn dechunk(b: &[u8]) -> Vec<u8> {
    let (mut out, mut i) = (Vec::new(), 0);
    while let Some(eol) = b[i..].windows(2).position(|w| w == b"\r\n") {
        let n = usize::from_str_radix(String::from_utf8_lossy(&b[i..i + eol]).trim(), 16).unwrap_or(0);
        if n == 0 {
            break;
        }
        let start = i + eol + 2;
        out.extend_from_slice(&b[start..(start + n).min(b.len())]);
        i = start + n + 2;
        if i >= b.len() {
            break;
        }
    }
    out
}

impl Driver {
    /// Start `/usr/bin/chromedriver` on a free loopback port and wait until it is ready.
    pub fn start() -> Result<Driver, String> {
        let port = free_port();
        let child = Command::new("/usr/bin/chromedriver")
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot start /usr/bin/chromedriver (cargo xtask test installs Debian's chromium-driver): {e}"))?;
        let d = Driver { child, port };
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(20) {
            if http(port, "GET", "/status", None).is_ok_and(|v| v["value"]["ready"] == true) {
                return Ok(d);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        Err("chromedriver did not become ready in 20 s".into())
    }

    /// A new headless Chromium session of `width` x `height` pixels.
    pub fn session(&self, width: u32, height: u32) -> Result<Session, String> {
        let caps = json!({"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {
            "binary": "/usr/bin/chromium",
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync", "--no-first-run", format!("--window-size={width},{height}")]
        }}}});
        let v = http(self.port, "POST", "/session", Some(&caps))?;
        let id = v["value"]["sessionId"].as_str().ok_or_else(|| format!("no session: {v}"))?.to_string();
        Ok(Session { port: self.port, id })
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
    port: u16,
    id: String,
}

impl Session {
    fn cmd(&self, method: &str, path: &str, body: Option<Value>) -> Result<Value, String> {
        let v = http(self.port, method, &format!("/session/{}{path}", self.id), body.as_ref())?;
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

    /// Perform W3C actions (pointer or key sequences).
    pub fn actions(&self, actions: Value) -> Result<(), String> {
        self.cmd("POST", "/actions", Some(json!({"actions": actions})))?;
        self.cmd("DELETE", "/actions", None).map(|_| ())
    }

    /// Wait until `script` returns a truthy value; its value.
    pub fn wait_for(&self, script: &str, timeout: Duration) -> Result<Value, String> {
        let t = Instant::now();
        loop {
            let v = self.js(script, vec![])?;
            if !(v.is_null() || v == false || v == "") {
                return Ok(v);
            }
            if t.elapsed() > timeout {
                return Err(format!("timed out after {timeout:?} waiting for: {script}"));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A PNG screenshot of the window.
    pub fn screenshot(&self) -> Result<Vec<u8>, String> {
        let v = self.cmd("GET", "/screenshot", None)?;
        base64_decode(v.as_str().ok_or("no screenshot data")?)
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        let _ = http(self.port, "DELETE", &format!("/session/{}", self.id), None);
    }
}

/// Standard base64 (with padding) to bytes.
pub fn base64_decode(s: &str) -> Result<Vec<u8>, String> {
    let val = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    };
    let clean: Vec<u8> = s.bytes().filter(|c| !c.is_ascii_whitespace() && *c != b'=').collect();
    let mut out = Vec::with_capacity(clean.len() * 3 / 4);
    for chunk in clean.chunks(4) {
        let mut n = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            n |= val(c).ok_or("not base64")? << (18 - 6 * i);
        }
        let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&bytes[..chunk.len().saturating_sub(1)]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn base64_decodes() {
        assert_eq!(super::base64_decode("aGVsbG8=").unwrap(), b"hello");
        assert_eq!(super::base64_decode("aGk=").unwrap(), b"hi");
        assert_eq!(super::base64_decode("YWJj").unwrap(), b"abc");
    }
}
