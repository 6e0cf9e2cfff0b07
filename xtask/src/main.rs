//! Project automation: `cargo xtask <command>`. Rust instead of shell scripts so it runs the same everywhere.
//!
//! The two set-up commands of the README are `cargo xtask demo` and `cargo xtask test`; both install what they
//! need first (see `setup`), idempotently.

mod blender;
mod body_asset;
mod fixtures;
mod install;
mod setup;

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

type Result<T> = std::result::Result<T, String>;

const USAGE: &str = "usage: cargo xtask <command>

commands:
  demo                 install what is needed, then run the simulated booth session (writes out/demo/)
  test                 install what is needed, then run every test (what CI runs)
  bench                run the benchmarks; they print figures and assert nothing
  reconstruct PHOTO --out AVATAR.glb
                       the avatar from any photo of a person (no clean plate: segmentation alone)
  eval [--set ci|dev] [--subject FILE.glb] [--profile booth|small] [--camera webcam|oak] [--seeds N]
                       score reconstructions of subjects with ground truth (writes out/eval/<set>-<profile>/)
  eval --photos DIR    real photos through reconstruct: a contact sheet and an HTML index (out/eval/photos/)
  kiosk [--profile small|booth] [--landscape]
                       the kiosk daemon on the simulated camera (stick: out/kiosk-desk/stick/) plus the touchscreen
                       UI in a window: walk through a visit on a desktop
  setup                only install the tools (Debian packages, onnxruntime, glTF-Validator, DepthAI venv)
  install --root DIR [--debug]
                       build (release, or --debug) and lay out the booth under DIR as a package would:
                       binaries, systemd units, udev rules, sysusers/tmpfiles, default config, models
  check-blender [GLB...]
                       optional, not in CI: install Debian's blender (apt) and import each GLB (default
                       out/demo/usb/*.glb) in it: one armature with the file's joints, one skinned mesh, every
                       animation an action, the height within 2 cm, no NaN at five frames of each action
  body-asset [--check] rebuild assets/body/ from the anny==0.6.2 wheel (--check: compare with the committed asset)
  bundle-fixtures [--check]
                       rebuild the guidance fixture bundles in models/fixtures/ with make_bundles.py (--check:
                       compare with the committed files)";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = workspace_root();
    let result = match args.first().map(String::as_str) {
        Some("demo") => demo(&root, &args[1..]),
        Some("test") => test(&root, &args[1..]),
        Some("bench") => bench(&root, &args[1..]),
        Some("reconstruct") | Some("eval") => lifelike(&root, &args[..]),
        Some("setup") => setup::ensure_tools(&root).map(|tools| {
            for (k, v) in tools.child_env() {
                println!("{k}={v}");
            }
        }),
        Some("install") => install(&root, &args[1..]),
        Some("kiosk") => kiosk(&root, &args[1..]),
        Some("check-blender") => blender::run(&root, &args[1..]),
        Some("body-asset") => body_asset::run(&root, args.get(1).map(String::as_str) == Some("--check")),
        Some("bundle-fixtures") => setup::ensure_tools(&root)
            .and_then(|tools| fixtures::run(&root, &tools, args.get(1).map(String::as_str) == Some("--check"))),
        _ => {
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("xtask: {message}");
            ExitCode::FAILURE
        }
    }
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask lives in the workspace").to_path_buf()
}

/// Runs `cargo <args>` in the workspace with the tools' environment, failing on a non-zero exit.
fn cargo(root: &Path, tools: &setup::Tools, args: &[&str]) -> Result<()> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(&cargo)
        .args(args)
        .current_dir(root)
        .envs(tools.child_env())
        .status()
        .map_err(|e| format!("cannot start {cargo}: {e}"))?;
    if status.success() { Ok(()) } else { Err(format!("`cargo {}` failed ({status})", args.join(" "))) }
}

fn demo(root: &Path, extra: &[String]) -> Result<()> {
    let mut args = vec!["demo".to_string()];
    args.extend(extra.iter().cloned());
    lifelike(root, &args)
}

/// Runs the `lifelike` command (release build) with the tools' environment.
fn lifelike(root: &Path, args: &[String]) -> Result<()> {
    let tools = setup::ensure_tools(root)?;
    let mut cargo_args = vec!["run", "--release", "--quiet", "-p", "lifelike-appliance", "--bin", "lifelike", "--"];
    cargo_args.extend(args.iter().map(String::as_str));
    cargo(root, &tools, &cargo_args)
}

fn test(root: &Path, extra: &[String]) -> Result<()> {
    let tools = setup::ensure_tools(root)?;
    let mut args = vec!["test", "--workspace", "--no-fail-fast"];
    args.extend(extra.iter().map(String::as_str));
    let (mut passed, mut failed) = cargo_test(root, &tools, &args)?;
    // The committed body asset must be what the converter makes from the published wheel.
    match body_asset::run(root, true) {
        Ok(()) => passed += 1,
        Err(e) => {
            eprintln!("xtask: {e}");
            failed += 1;
        }
    }
    // The committed guidance fixture bundles must be what their script makes.
    match fixtures::run(root, &tools, true) {
        Ok(()) => passed += 1,
        Err(e) => {
            eprintln!("xtask: {e}");
            failed += 1;
        }
    }
    // The code is formatted as rustfmt.toml says, and clippy finds nothing (issue 12: CI checks both). Clippy
    // checks every target in the same target folder: about 2 minutes on a clean CI clone, after the tests.
    let cargo_bin = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let checks: [(&[&str], &str); 2] = [
        (&["fmt", "--all", "--", "--check"], "run `cargo fmt --all`"),
        (
            &["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"],
            "fix what it names, or allow a lint in Cargo.toml's [workspace.lints.clippy] with the reason",
        ),
    ];
    for (args, fix) in checks {
        let mut command = Command::new(&cargo_bin);
        if std::env::var_os("CI").is_some_and(|v| v == "true") {
            command.env("CARGO_INCREMENTAL", "0");
        }
        let shown = format!("cargo {}", args.join(" "));
        match command.args(args).current_dir(root).status() {
            Ok(status) if status.success() => passed += 1,
            Ok(status) => {
                eprintln!("xtask: `{shown}` failed ({status}): {fix}");
                failed += 1;
            }
            Err(e) => {
                eprintln!("xtask: cannot run `{shown}` ({e}): `rustup component add rustfmt clippy` installs both");
                failed += 1;
            }
        }
    }
    // One closing line for the whole run, whatever order cargo ran the test binaries in.
    println!("xtask: {passed} passed, {failed} failed");
    if failed == 0 { Ok(()) } else { Err(format!("{failed} failed")) }
}

/// Runs `cargo test ...`, echoing its output and adding up the "test result:" lines of every test binary.
fn cargo_test(root: &Path, tools: &setup::Tools, args: &[&str]) -> Result<(u64, u64)> {
    use std::io::BufRead;
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut command = Command::new(&cargo);
    // A clean CI clone never rebuilds incrementally: the incremental caches would only take disk (1.8 GB).
    if std::env::var_os("CI").is_some_and(|v| v == "true") {
        command.env("CARGO_INCREMENTAL", "0");
    }
    let mut child = command
        .args(args)
        .current_dir(root)
        .envs(tools.child_env())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start {cargo}: {e}"))?;
    let (mut passed, mut failed) = (0, 0);
    let count = |line: &str, word: &str| -> u64 {
        line.split(';')
            .find_map(|part| part.trim().strip_suffix(word)?.trim().rsplit(' ').next()?.parse().ok())
            .unwrap_or(0)
    };
    for line in std::io::BufReader::new(child.stdout.take().expect("piped stdout")).lines() {
        let line = line.map_err(|e| format!("reading cargo's output: {e}"))?;
        println!("{line}");
        if line.starts_with("test result:") {
            passed += count(&line, "passed");
            failed += count(&line, "failed");
        }
    }
    let status = child.wait().map_err(|e| format!("waiting for cargo: {e}"))?;
    if !status.success() && failed == 0 {
        return Err(format!("`cargo {}` failed ({status})", args.join(" ")));
    }
    Ok((passed, failed))
}

fn install(root: &Path, args: &[String]) -> Result<()> {
    let mut dest = None;
    let mut debug = false;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--root" => dest = it.next().map(PathBuf::from),
            "--debug" => debug = true,
            other => return Err(format!("install: unknown argument {other}\n{USAGE}")),
        }
    }
    let dest = dest.ok_or_else(|| format!("install needs --root DIR\n{USAGE}"))?;
    let tools = setup::ensure_tools(root)?;
    let mut build = vec!["build", "-p", "lifelike-appliance", "-p", "lifelike-ui"];
    if !debug {
        build.push("--release");
    }
    cargo(root, &tools, &build)?;
    let bin = root.join("target").join(if debug { "debug" } else { "release" });
    let lifelike = bin.join("lifelike");
    let output = Command::new(&lifelike)
        .args(["config", "--defaults"])
        .output()
        .map_err(|e| format!("cannot run {}: {e}", lifelike.display()))?;
    if !output.status.success() {
        return Err(format!("`lifelike config --defaults` failed: {}", String::from_utf8_lossy(&output.stderr)));
    }
    let ui = Some(bin.join("lifelike-ui")).filter(|p| p.is_file());
    if ui.is_none() {
        return Err(format!("the build made no {}", bin.join("lifelike-ui").display()));
    }
    let inputs = install::Inputs {
        lifelike,
        camera_tool: Some(bin.join("lifelike-camera")).filter(|p| p.is_file()),
        ui,
        onnxruntime: Some(tools.ort_dylib.clone()),
        config: String::from_utf8_lossy(&output.stdout).into_owned(),
    };
    let installed = install::lay_out(root, &dest, &inputs)?;
    println!("xtask install: {} files under {}", installed.len(), dest.display());
    println!(
        "on the booth: copy the tree to /, then `systemd-sysusers; systemd-tmpfiles --create; udevadm control --reload; \
         systemctl daemon-reload; systemctl enable --now lifelike-kiosk.service lifelike-ui.service` (see systemd/README.md)"
    );
    Ok(())
}

fn bench(root: &Path, extra: &[String]) -> Result<()> {
    let tools = setup::ensure_tools(root)?;
    let mut args = vec!["bench", "--workspace"];
    args.extend(extra.iter().map(String::as_str));
    cargo(root, &tools, &args)
}

/// `cargo xtask kiosk`: the daemon (`lifelike kiosk --camera sim`) in a sandbox folder and the UI in a window on
/// its socket; the daemon stops when the window closes.
fn kiosk(root: &Path, args: &[String]) -> Result<()> {
    let mut profile = "small".to_string();
    let mut size = "540x960";
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--profile" => profile = it.next().cloned().ok_or("--profile needs small or booth")?,
            "--landscape" => size = "960x540",
            other => return Err(format!("kiosk: unknown argument {other}\n{USAGE}")),
        }
    }
    let tools = setup::ensure_tools(root)?;
    // The dev profile (dependencies and core at opt-level 2): the same build the tests use, so no second full build;
    // the small profile's visit takes seconds in it.
    cargo(
        root,
        &tools,
        &["build", "-p", "lifelike-appliance", "--bin", "lifelike", "-p", "lifelike-ui", "--bin", "lifelike-ui"],
    )?;
    if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
        eprintln!("xtask kiosk: no DISPLAY; on a headless machine run `xvfb-run -a cargo xtask kiosk`");
    }
    let dir = root.join("out").join("kiosk-desk");
    std::fs::create_dir_all(dir.join("stick")).map_err(|e| format!("{}: {e}", dir.display()))?;
    let bin = root.join("target").join("debug");
    let mut daemon = Command::new(bin.join("lifelike"))
        .args(["kiosk", "--camera", "sim", "--profile", &profile, "--dir"])
        .arg(&dir)
        .envs(tools.child_env())
        .spawn()
        .map_err(|e| format!("cannot start the kiosk daemon: {e}"))?;
    println!("xtask kiosk: daemon started; avatars go to {}", dir.join("stick").display());
    let ui = Command::new(bin.join("lifelike-ui")).args(["--dir"]).arg(&dir).args(["--size", size]).status();
    let _ = daemon.kill();
    let _ = daemon.wait();
    match ui {
        Ok(s) if s.success() => Ok(()),
        Ok(s) => Err(format!("lifelike-ui exited with {s}")),
        Err(e) => Err(format!("cannot start lifelike-ui: {e}")),
    }
}
