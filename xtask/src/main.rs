//! `cargo xtask test`: install what the tests need, run every native test and the wasm tests
//! in headless Chromium, print one summary line per suite.
//! `cargo xtask demo`: build the page (wasm-bindgen, no downloads) and serve it with `bridge`.
//! `cargo xtask train-all`: remake the shipped models from the twin's data, with a manifest.
//! `cargo xtask links`: check every local link and anchor in the Markdown files (also the first
//! suite of `cargo xtask test`).

mod links;
mod train_all;
use train_all::train_all;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::Instant;

const WASM_TARGET: &str = "wasm32-unknown-unknown";
const WASM_PACK_VERSION: &str = "0.15.1";
const DEMO_ADDR: &str = "127.0.0.1:8080";

type Result<T> = std::result::Result<T, String>;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cwd = std::env::current_dir().unwrap_or_default();
    let root = workspace_root();
    if let Err(e) = std::env::set_current_dir(&root) {
        eprintln!("xtask: cannot enter {}: {e}", root.display());
        return ExitCode::FAILURE;
    }
    let r = match args.first().map(String::as_str) {
        Some("test") => test(),
        Some("demo") => demo(),
        Some("links") => links::run(&root),
        Some("e2e") => e2e(&args[1..]),
        Some("train-all") if args.get(1).is_some_and(|a| a.starts_with("--")) => train_all::model_set(&args[1..], &cwd),
        Some("train-all") => train_all(args.get(1).map(String::as_str)),
        _ => {
            eprintln!("usage: cargo xtask <test|demo|links|train-all>\n  test       install the test tools if missing, run native and wasm tests\n  demo       build the page and serve it with the virtual rig at http://{DEMO_ADDR}/\n  links      check every local link and anchor in the Markdown files\n  e2e [FILTER]  build the page and run only the browser tests (those whose names hold FILTER)\n  train-all [lstm|lstm-validate|lstm-trial|lstm-trial-validate|policies|eval|transfer]  remake the shipped models in models/ and models/manifest.json
                 (eval: rerun only the policies' evaluation)
  train-all --data DIR --out DIR [--test DIR] [--quick]  a model set from a lab's logs (catheter train set)");
            return ExitCode::from(2);
        }
    };
    match r {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The workspace: above the xtask crate that `cargo run` says it runs (a binary reused from a
/// clone elsewhere, with a shared target dir, carries that clone's build-time path), else the
/// build-time one.
fn workspace_root() -> PathBuf {
    let above = |d: PathBuf| d.parent().map(Path::to_path_buf);
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .filter(|d| d.join("Cargo.toml").is_file())
        .and_then(above)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask sits in the workspace").to_path_buf())
}

fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| workspace_root().join("target"))
}

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

fn run(cmd: &mut Command) -> Result<()> {
    let shown = format!("{cmd:?}");
    let status = cmd.status().map_err(|e| format!("cannot start {shown}: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("{shown} failed ({status})"))
    }
}

fn output(cmd: &mut Command) -> Option<String> {
    let o = cmd.output().ok()?;
    o.status.success().then(|| String::from_utf8_lossy(&o.stdout).into_owned())
}

// ---------- tools ----------

fn ensure_wasm_target() -> Result<()> {
    ensure_target(WASM_TARGET)
}

/// The Raspberry Pi's target: the bridge must build for it.
const PI_TARGET: &str = "aarch64-unknown-linux-gnu";

fn ensure_target(target: &str) -> Result<()> {
    let installed = output(Command::new("rustup").args(["target", "list", "--installed"])).unwrap_or_default();
    if installed.lines().any(|l| l.trim() == target) {
        return Ok(());
    }
    println!("xtask: installing the {target} target");
    run(Command::new("rustup").args(["target", "add", target]))
}

/// rustup components `names` (rustfmt, clippy), installed when missing.
fn ensure_components(names: &[&str]) -> Result<()> {
    let installed = output(Command::new("rustup").args(["component", "list", "--installed"])).unwrap_or_default();
    let missing: Vec<&str> = names.iter().copied().filter(|n| !installed.lines().any(|l| l.trim().starts_with(&format!("{n}-")))).collect();
    if missing.is_empty() {
        return Ok(());
    }
    println!("xtask: installing the rustup components {}", missing.join(", "));
    run(Command::new("rustup").arg("component").arg("add").args(&missing))
}

/// The wasm-bindgen version Cargo.lock pins (the CLI must match it exactly), as `cargo pkgid`
/// names it (`registry+...#wasm-bindgen@0.2.130`).
fn locked_wasm_bindgen() -> Result<String> {
    let id = output(cargo().args(["pkgid", "wasm-bindgen"])).ok_or_else(|| "`cargo pkgid wasm-bindgen` failed: is wasm-bindgen in Cargo.lock?".to_string())?;
    id.trim().rsplit_once('@').map(|(_, v)| v.to_string()).ok_or_else(|| format!("`cargo pkgid wasm-bindgen` said '{}', with no version", id.trim()))
}

fn ensure_cargo_tool(bin: &str, krate: &str, version: &str) -> Result<()> {
    let have = output(Command::new(bin).arg("--version")).unwrap_or_default();
    if have.split_whitespace().nth(1) == Some(version) {
        return Ok(());
    }
    println!("xtask: installing {krate} {version} (found: {})", if have.is_empty() { "none" } else { have.trim() });
    // Not --locked: one of wasm-bindgen-cli's locked dependencies is missing from the registry.
    run(cargo().args(["install", krate, "--version", version]))
}

fn ensure_chromium() -> Result<()> {
    let found = |b: &str| Path::new(&format!("/usr/bin/{b}")).exists();
    if found("chromium") && found("chromedriver") {
        return Ok(());
    }
    println!("xtask: installing Debian's chromium and chromium-driver");
    run(Command::new("apt-get").arg("update").arg("-qq"))?;
    run(Command::new("apt-get").args(["install", "-y", "-qq", "chromium", "chromium-driver"]).env("DEBIAN_FRONTEND", "noninteractive"))
}

fn ensure_web_tools() -> Result<()> {
    ensure_wasm_target()?;
    ensure_cargo_tool("wasm-bindgen", "wasm-bindgen-cli", &locked_wasm_bindgen()?)
}

// ---------- test ----------

#[derive(Default, Clone, Copy)]
struct Count {
    passed: u64,
    failed: u64,
}

/// Run `cmd`, echo its output, and add up the `test result:` lines of libtest and
/// wasm-bindgen-test-runner.
fn run_suite(name: &str, cmd: &mut Command) -> Result<(Count, bool)> {
    println!("\n==> {name}: {cmd:?}");
    let mut child = cmd.stdout(Stdio::piped()).spawn().map_err(|e| format!("cannot start {name}: {e}"))?;
    let mut c = Count::default();
    for line in BufReader::new(child.stdout.take().expect("piped")).lines() {
        let line = line.map_err(|e| e.to_string())?;
        println!("{line}");
        if let Some(rest) = line.trim().strip_prefix("test result: ") {
            let num = |word: &str| rest.split(';').find_map(|p| p.trim().strip_suffix(word).and_then(|n| n.split_whitespace().last()?.parse::<u64>().ok()));
            c.passed += num("passed").unwrap_or(0);
            c.failed += num("failed").unwrap_or(0);
        }
    }
    let ok = child.wait().map_err(|e| e.to_string())?.success();
    Ok((c, ok))
}

fn test() -> Result<bool> {
    let tools = Instant::now();
    ensure_web_tools()?;
    ensure_cargo_tool("wasm-pack", "wasm-pack", WASM_PACK_VERSION)?;
    ensure_chromium()?;
    let tools_s = tools.elapsed().as_secs_f64();
    let wasm_test = |krate: &str, extra: &[&str]| {
        let mut c = Command::new("wasm-pack");
        c.args(["test", "--headless", "--chrome", "--chromedriver", "/usr/bin/chromedriver", krate]);
        // Cargo options follow the crate (after a `--` they would go to the test runner).
        c.args(extra);
        // The runner gives a whole suite 20 s by default; the playground's table takes longer.
        c.env("WASM_BINDGEN_TEST_TIMEOUT", "600");
        c
    };
    // Each suite's command is made when its turn comes (the e2e suite builds the page first).
    type Suite<'a> = (&'a str, Box<dyn Fn() -> Result<Command> + 'a>);
    let suites: Vec<Suite> = vec![
        // The Markdown's local links and anchors, in an instant, before the suites that build: this
        // binary again, as `cargo xtask links`.
        (
            "links",
            Box::new(|| {
                let mut c = Command::new(std::env::current_exe().map_err(|e| format!("cannot find xtask's own binary: {e}"))?);
                c.arg("links");
                Ok(c)
            }),
        ),
        // Then the house rules: formatting, then clippy with warnings as errors, natively and
        // for the page's target.
        (
            "fmt",
            Box::new(|| {
                ensure_components(&["rustfmt", "clippy"])?;
                let mut c = cargo();
                c.args(["fmt", "--all", "--check"]);
                Ok(c)
            }),
        ),
        (
            "clippy",
            Box::new(|| {
                let mut c = cargo();
                c.args(["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"]);
                Ok(c)
            }),
        ),
        (
            "clippy wasm32",
            Box::new(|| {
                let mut c = cargo();
                c.args([
                    "clippy",
                    "-p",
                    "web",
                    "-p",
                    "diagnosis-worker",
                    "-p",
                    "catheter-core",
                    "-p",
                    "catheter-twin",
                    "--target",
                    WASM_TARGET,
                    "--all-targets",
                    "--",
                    "-D",
                    "warnings",
                ]);
                Ok(c)
            }),
        ),
        (
            "native",
            Box::new(|| {
                let mut c = cargo();
                c.arg("test").args(NATIVE);
                Ok(c)
            }),
        ),
        ("wasm core (Chromium)", Box::new(|| Ok(wasm_test("core", &["--test", "wasm"])))),
        ("wasm web (Chromium)", Box::new(|| Ok(wasm_test("web", &[])))),
        ("e2e (Chromium, WebDriver)", Box::new(e2e_suite)),
        (
            "bridge for the Pi",
            Box::new(|| {
                ensure_target(PI_TARGET)?;
                let mut c = cargo();
                c.args(["check", "-p", "bridge", "--target", PI_TARGET]);
                Ok(c)
            }),
        ),
    ];
    let mut lines = vec![format!("{:<26} {tools_s:>6.0} s", "tools (installs, if any)")];
    let mut total = Count::default();
    let mut all_ok = true;
    let whole = Instant::now();
    for (name, make) in suites {
        let t = Instant::now();
        // No suite runs twice: the long wasm suite runs in a dedicated worker (core/tests/wasm.rs),
        // so the browser always answers the test runner.
        let (c, ok) = match make() {
            Ok(mut cmd) => run_suite(name, &mut cmd)?,
            Err(e) => {
                eprintln!("\n==> {name}: {e}");
                (Count::default(), false)
            }
        };
        // A check (a build check, the links) has no test count: it passes as one.
        let check = matches!(name, "links" | "bridge for the Pi" | "fmt" | "clippy" | "clippy wasm32");
        let c = if check { Count { passed: u64::from(ok), failed: u64::from(!ok) } } else { c };
        let ok = ok && c.failed == 0 && c.passed > 0;
        all_ok &= ok;
        total.passed += c.passed;
        total.failed += c.failed;
        // Each suite's wall time, its build included: where a cold run spends its time.
        let secs = t.elapsed().as_secs_f64();
        lines.push(format!("{name:<26} {secs:>6.0} s  {} passed, {} failed{}", c.passed, c.failed, if ok { "" } else { "  <- FAILED" }));
    }
    lines.push(format!("{:<26} {:>6.0} s", "all suites", whole.elapsed().as_secs_f64() + tools_s));
    println!("\n==> summary");
    for l in &lines {
        println!("{l}");
    }
    println!("{} passed, {} failed", total.passed, total.failed);
    Ok(all_ok)
}

/// The packages of the native suite: the e2e test builds with the same set, so that cargo
/// unifies the same features and reuses the native suite's build (burn's features differ with
/// `-p tests` alone, which would rebuild burn). The page's two wasm crates are left out: their
/// tests run in Chromium, and the diagnosis worker's job is `core`'s, tested there.
const NATIVE: [&str; 7] = ["--workspace", "--exclude", "web", "--exclude", "diagnosis-worker", "--exclude", "xtask"];

/// The browser end-to-end tests: the page built into `dist/`, then the ignored tests that drive
/// Chromium over WebDriver, with the `catheter` and `bridge` binaries the native suite built.
fn e2e_suite() -> Result<Command> {
    let dist = build_page()?;
    let mut c = cargo();
    c.arg("test")
        .args(NATIVE)
        .args(["--test", "playground_e2e", "--test", "rig_e2e", "--test", "shadow_e2e", "--", "--ignored", "--nocapture", "--test-threads=1"])
        .env("CATHETER_DIST", &dist)
        .env("CATHETER_BIN", target_dir().join("debug").join("catheter"))
        .env("E2E_OUT", target_dir().join("e2e"));
    Ok(c)
}

/// `cargo xtask e2e [FILTER]`: the browser tests alone (the tools and the binaries as
/// `cargo xtask test` has them), for working on the page.
fn e2e(filter: &[String]) -> Result<bool> {
    ensure_web_tools()?;
    // The binaries the tests start, built as the native suite builds them (the same features).
    run(cargo().arg("build").args(NATIVE))?;
    let mut c = e2e_suite()?;
    c.args(filter);
    Ok(c.status().map_err(|e| format!("cannot start the e2e tests: {e}"))?.success())
}

// ---------- demo ----------

/// The page's wasm modules: the page itself, and the diagnosis, which its worker loads only when
/// a diagnosis runs.
const PAGE_CRATES: [(&str, &str); 2] = [("web", "web"), ("diagnosis-worker", "diagnosis_worker")];

/// The cargo profile of the page's wasm (the workspace's `Cargo.toml`: release with LTO).
const WASM_PROFILE: &str = "wasm-release";

/// The shipped models the page fetches (into `dist/shipped/`, `web::SHIPPED_DIR`).
const SHIPPED_MODELS: [&str; 4] = ["lstm.safetensors", "dqn.safetensors", "td3.safetensors", "lstm_trial.safetensors"];

/// Build the page into `dist/`: the page's wasm modules for wasm32, wasm-bindgen's JS glue,
/// and the shipped models beside them.
fn build_page() -> Result<PathBuf> {
    ensure_web_tools()?;
    let mut build = cargo();
    build.args(["build", "--profile", WASM_PROFILE, "--target", WASM_TARGET]);
    for (krate, _) in PAGE_CRATES {
        build.args(["-p", krate]);
    }
    run(&mut build)?;
    let dist = workspace_root().join("dist");
    std::fs::create_dir_all(dist.join("pkg")).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(dist.join("shipped")).map_err(|e| e.to_string())?;
    for (_, lib) in PAGE_CRATES {
        let wasm = target_dir().join(WASM_TARGET).join(WASM_PROFILE).join(format!("{lib}.wasm"));
        run(Command::new("wasm-bindgen").arg("--target").arg("web").arg("--no-typescript").arg("--out-dir").arg(dist.join("pkg")).arg(&wasm))?;
        optimise_wasm(&dist.join("pkg").join(format!("{lib}_bg.wasm")));
    }
    for file in ["index.html", "worker.js"] {
        std::fs::copy(file, dist.join(file)).map_err(|e| format!("copying {file}: {e}"))?;
    }
    for m in SHIPPED_MODELS {
        let from = workspace_root().join("models").join(m);
        std::fs::copy(&from, dist.join("shipped").join(m)).map_err(|e| format!("copying {}: {e}", from.display()))?;
    }
    print_bundle_size(&dist);
    Ok(dist)
}

/// binaryen's version from npm (Debian's is too old for this rustc's output).
const BINARYEN_VERSION: &str = "132";

/// `wasm-opt -O` on the bundle, from npm's `binaryen` (installed under the target dir when
/// missing). Without npm the bundle stays as rustc wrote it, which works the same, larger.
fn optimise_wasm(wasm: &Path) {
    let tools = target_dir().join("tools");
    let bin = tools.join("node_modules").join(".bin").join("wasm-opt");
    let have = output(Command::new(&bin).arg("--version")).unwrap_or_default();
    if !have.contains(&format!("version {BINARYEN_VERSION}")) {
        println!("xtask: installing binaryen {BINARYEN_VERSION} (wasm-opt) from npm into {}", tools.display());
        let _ = std::fs::create_dir_all(&tools);
        let ok = Command::new("npm")
            .args(["install", "--silent", "--no-audit", "--no-fund", "--prefix"])
            .arg(&tools)
            .arg(format!("binaryen@{BINARYEN_VERSION}"))
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            println!("xtask: warning: npm could not install binaryen; the page's wasm is left unoptimised");
            return;
        }
    }
    // The features rustc's wasm32 output (with 128-bit SIMD) uses.
    let features = [
        "--enable-simd",
        "--enable-bulk-memory",
        "--enable-nontrapping-float-to-int",
        "--enable-sign-ext",
        "--enable-mutable-globals",
        "--enable-reference-types",
        "--enable-multivalue",
    ];
    let tmp = wasm.with_extension("opt.wasm");
    let ok = Command::new(&bin).arg("-O").args(features).arg(wasm).arg("-o").arg(&tmp).status().is_ok_and(|s| s.success());
    if ok && std::fs::rename(&tmp, wasm).is_ok() {
        println!("xtask: optimised the wasm with wasm-opt -O");
    } else {
        println!("xtask: warning: wasm-opt failed; the page's wasm is left unoptimised");
    }
}

/// Print the page's bundle: each file's size and its size gzipped at the best level (what a
/// server sends compressed).
fn print_bundle_size(dist: &Path) {
    let gz = |p: &Path| -> Option<u64> {
        use std::io::Write;
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
        e.write_all(&std::fs::read(p).ok()?).ok()?;
        Some(e.finish().ok()?.len() as u64)
    };
    let line = |label: &str, files: &[PathBuf]| {
        let raw: u64 = files.iter().map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0)).sum();
        let z: u64 = files.iter().map(|p| gz(p).unwrap_or(0)).sum();
        println!("xtask: {label:<34} {:>8.1} kB ({:.1} kB gzipped)", raw as f64 / 1e3, z as f64 / 1e3);
    };
    let pkg = dist.join("pkg");
    line("page's first wasm (web_bg.wasm)", &[pkg.join("web_bg.wasm")]);
    line("page's JS glue (web.js)", &[pkg.join("web.js")]);
    line("diagnosis, on demand (worker)", &[pkg.join("diagnosis_worker_bg.wasm"), pkg.join("diagnosis_worker.js")]);
    line("shipped models, fetched", &SHIPPED_MODELS.map(|m| dist.join("shipped").join(m)));
}

fn demo() -> Result<bool> {
    let t0 = Instant::now();
    println!("xtask demo: [1/3] the page: its two wasm modules (web, diagnosis-worker; a first build takes a few minutes)");
    let dist = build_page()?;
    println!("xtask demo: [2/3] the bridge (release), {:.0} s in", t0.elapsed().as_secs_f64());
    run(cargo().args(["build", "--release", "-p", "bridge"]))?;
    println!("xtask demo: [3/3] serving, {:.0} s after the start", t0.elapsed().as_secs_f64());
    let bridge = target_dir().join("release").join("bridge");
    let sessions = workspace_root().join("out").join("sessions");
    println!("\nThe catheter lab: open the URL the bridge prints below (its token lets the page drive the");
    println!("virtual rig: plant = rig). Runs on the rig are recorded in {}. Ctrl-C stops it.\n", sessions.display());
    // The virtual rig seen through its rendered camera and the project's tracker.
    run(Command::new(bridge)
        .args(["--rig", "virtual", "--tracker", "virtual-camera", "--listen", DEMO_ADDR, "--record"])
        .arg(&sessions)
        .arg("--www")
        .arg(&dist))?;
    Ok(true)
}
