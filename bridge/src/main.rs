//! `bridge`: serves the page (and, in its own issue, relays the page's commands to the rig).

use clap::Parser;
use std::path::PathBuf;

/// Serve the built page of the catheter lab.
///
/// `cargo xtask demo` builds the page into dist/ and starts this binary on it. The websocket
/// relay to the servo board and tracker (--rig, --tracker, --token, --record) is not built
/// yet; this version only serves files.
#[derive(Parser)]
#[command(name = "bridge", version)]
struct Args {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: String,
    /// Folder holding the built page (index.html and pkg/).
    #[arg(long, default_value = "dist")]
    www: PathBuf,
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> std::process::ExitCode {
    let a = Args::parse();
    if !a.www.join("index.html").is_file() {
        eprintln!("error: {} has no index.html; build the page first (cargo xtask demo does)", a.www.display());
        return std::process::ExitCode::FAILURE;
    }
    let listener = match tokio::net::TcpListener::bind(&a.listen).await {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: cannot listen on {}: {e}", a.listen);
            return std::process::ExitCode::FAILURE;
        }
    };
    println!("serving {} at http://{}/", a.www.display(), listener.local_addr().map(|a| a.to_string()).unwrap_or(a.listen));
    if let Err(e) = bridge::serve(listener, a.www).await {
        eprintln!("error: {e}");
        return std::process::ExitCode::FAILURE;
    }
    std::process::ExitCode::SUCCESS
}
