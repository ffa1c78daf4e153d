//! The bridge serves the page's files with the right types and nothing outside its folder.

use tokio::io::{AsyncReadExt, AsyncWriteExt};

async fn get(addr: std::net::SocketAddr, path: &str) -> String {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes()).await.unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).await.unwrap();
    String::from_utf8_lossy(&out).into_owned()
}

#[tokio::test(flavor = "current_thread")]
async fn serves_index_wasm_and_refuses_escapes() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("index.html"), "<p>hi</p>").unwrap();
    std::fs::create_dir(dir.path().join("pkg")).unwrap();
    std::fs::write(dir.path().join("pkg/web_bg.wasm"), b"\0asm").unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tokio::spawn(bridge::serve(listener, dir.path().to_path_buf()));
    let index = get(addr, "/").await;
    assert!(index.starts_with("HTTP/1.1 200 OK") && index.to_lowercase().contains("content-type: text/html") && index.ends_with("<p>hi</p>"), "{index}");
    let wasm = get(addr, "/pkg/web_bg.wasm").await;
    assert!(wasm.to_lowercase().contains("content-type: application/wasm"), "{wasm}");
    let escape = get(addr, "/../Cargo.toml").await;
    assert!(escape.starts_with("HTTP/1.1 4") && !escape.contains("[package]"), "{escape}");
    assert!(get(addr, "/missing.js").await.starts_with("HTTP/1.1 404"));
    server.abort();
}
