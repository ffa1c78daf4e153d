//! The bridge's HTTP side: serves the built page (index.html, the wasm bundle) from a folder.
//!
//! A deliberately small HTTP/1.1 server: GET and HEAD of static files, one request per
//! connection, no directory listings, nothing outside the folder. The websocket relay to the
//! rig (`/ws`) joins it in the bridge's own issue.

use std::path::{Component, Path, PathBuf};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// Largest request head accepted, bytes.
const MAX_HEAD: usize = 16 * 1024;

/// The content type for a file name.
pub fn content_type(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "js" => "text/javascript; charset=utf-8",
        "wasm" => "application/wasm",
        "css" => "text/css; charset=utf-8",
        "json" => "application/json",
        "svg" => "image/svg+xml",
        "png" => "image/png",
        "ts" => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// Map a request path to a file under `root`, or `None` if it would leave `root`.
pub fn resolve(root: &Path, url_path: &str) -> Option<PathBuf> {
    let path = url_path.split(['?', '#']).next().unwrap_or("/");
    let rel = path.trim_start_matches('/');
    let rel = if rel.is_empty() { "index.html" } else { rel };
    let rel = Path::new(rel);
    if rel.components().any(|c| !matches!(c, Component::Normal(_))) {
        return None;
    }
    Some(root.join(rel))
}

async fn respond(stream: &mut TcpStream, status: &str, ctype: &str, body: &[u8], head_only: bool) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nCache-Control: no-cache\r\nConnection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes()).await?;
    if !head_only {
        stream.write_all(body).await?;
    }
    stream.shutdown().await
}

async fn handle(mut stream: TcpStream, root: PathBuf) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    while !buf.windows(4).any(|w| w == b"\r\n\r\n") {
        let n = tokio::time::timeout(std::time::Duration::from_secs(10), stream.read(&mut chunk))
            .await
            .map_err(|_| std::io::Error::new(std::io::ErrorKind::TimedOut, "request head"))??;
        if n == 0 {
            return Ok(());
        }
        buf.extend_from_slice(&chunk[..n]);
        if buf.len() > MAX_HEAD {
            return respond(&mut stream, "431 Request Header Fields Too Large", "text/plain", b"request head too large\n", false).await;
        }
    }
    let head = String::from_utf8_lossy(&buf);
    let mut parts = head.lines().next().unwrap_or("").split_whitespace();
    let (method, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    let head_only = method == "HEAD";
    if method != "GET" && !head_only {
        return respond(&mut stream, "405 Method Not Allowed", "text/plain", b"only GET and HEAD\n", false).await;
    }
    let Some(path) = resolve(&root, target) else {
        return respond(&mut stream, "400 Bad Request", "text/plain", b"bad path\n", head_only).await;
    };
    match tokio::fs::read(&path).await {
        Ok(body) => respond(&mut stream, "200 OK", content_type(&path), &body, head_only).await,
        Err(_) => respond(&mut stream, "404 Not Found", "text/plain", b"not found\n", head_only).await,
    }
}

/// Serve files from `root` on `listener` until the task is dropped.
pub async fn serve(listener: TcpListener, root: PathBuf) -> std::io::Result<()> {
    loop {
        let (stream, _) = listener.accept().await?;
        let root = root.clone();
        tokio::spawn(async move {
            let _ = handle(stream, root).await;
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_stay_inside_the_root() {
        let r = Path::new("/srv/www");
        assert_eq!(resolve(r, "/"), Some(PathBuf::from("/srv/www/index.html")));
        assert_eq!(resolve(r, "/pkg/web.js?v=1"), Some(PathBuf::from("/srv/www/pkg/web.js")));
        assert_eq!(resolve(r, "/../etc/passwd"), None);
        assert_eq!(resolve(r, "/pkg/../../x"), None);
        assert_eq!(content_type(Path::new("a/web_bg.wasm")), "application/wasm");
    }
}
