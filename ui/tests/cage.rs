//! The UI as the booth runs it: under the cage kiosk compositor (Wayland), here with wlroots' headless backend,
//! lavapipe behind wgpu, and no X display at all (`DISPLAY` unset, so no Xwayland fallback). The UI must open
//! its window and connect to the real daemon (`lifelike kiosk --camera sim`) on its socket. cage refuses to run
//! as root, so when the tests run as root the daemon and the UI run as `nobody` in a folder of theirs.

use lifelike_appliance::kiosk::api::{Body, Command};
use lifelike_appliance::kiosk::guest::Client;
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, Stdio};
use std::time::{Duration, Instant};

const CHILD_DIR: &str = "LIFELIKE_UI_CAGE_DAEMON_DIR";

/// The daemon, when this test binary is started as the child.
#[test]
fn child_daemon() {
    let Some(dir) = std::env::var_os(CHILD_DIR) else { return };
    let args = ["--camera", "sim", "--profile", "small", "--dir"].map(String::from);
    let mut args = args.to_vec();
    args.push(PathBuf::from(dir).to_string_lossy().into_owned());
    let result = lifelike_appliance::kiosk::cli::main("kiosk", &args, "lifelike kiosk");
    std::process::exit(if result.is_ok() { 0 } else { 1 });
}

/// `program args` as the user the UI may run as: this one, or `nobody` when this is root.
fn as_booth_user(program: &Path, env: &[(&str, String)], args: &[&str]) -> Process {
    let root = unsafe { libc::geteuid() } == 0;
    let mut c = if root {
        let mut c = Process::new("runuser");
        c.args(["-u", "nobody", "--", "env"]);
        c
    } else {
        Process::new("env")
    };
    for (k, v) in env {
        c.arg(format!("{k}={v}"));
    }
    c.arg(program).args(args);
    c
}

fn stop(child: &mut Child) {
    // SAFETY: signalling our own child's process group.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let t = Instant::now();
    while child.try_wait().ok().flatten().is_none() && t.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
}

#[test]
fn the_ui_runs_under_cage_on_wayland_alone_and_reaches_the_daemon() {
    let ort = std::env::var("ORT_DYLIB_PATH").expect("ORT_DYLIB_PATH: run with the env `cargo xtask setup` prints");
    let cage = Path::new("/usr/bin/cage");
    assert!(cage.exists() && Path::new("/usr/bin/Xwayland").exists(), "cage and xwayland: `cargo xtask setup`");
    let dir = std::env::temp_dir().join(format!("lifelike-ui-cage-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let xdg = dir.join("xdg");
    std::fs::create_dir_all(&xdg).unwrap();
    std::fs::create_dir_all(dir.join("stick")).unwrap();
    if unsafe { libc::geteuid() } == 0 {
        assert!(Process::new("chown").args(["-R", "nobody"]).arg(&dir).status().unwrap().success());
    }
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&xdg, std::fs::Permissions::from_mode(0o700)).unwrap();

    let me = std::env::current_exe().unwrap();
    let d = dir.to_string_lossy().into_owned();
    let mut daemon = as_booth_user(
        &me,
        &[(CHILD_DIR, d.clone()), ("ORT_DYLIB_PATH", ort)],
        &["--exact", "child_daemon", "--nocapture", "--test-threads", "1"],
    )
    .stdout(Stdio::null())
    .spawn()
    .expect("start the daemon");
    let socket = dir.join(lifelike_api::SANDBOX_SOCKET);
    let t = Instant::now();
    while !socket.exists() {
        assert!(t.elapsed() < Duration::from_secs(60), "the daemon did not listen");
        std::thread::sleep(Duration::from_millis(50));
    }

    // cage -> env -u DISPLAY -> lifelike-ui: Wayland or nothing.
    let ui = env!("CARGO_BIN_EXE_lifelike-ui");
    let log = std::fs::File::create(std::env::temp_dir().join(format!("lifelike-ui-cage-{}.log", std::process::id())))
        .unwrap();
    let compositor_env = [
        ("WLR_BACKENDS", "headless".to_string()),
        ("WLR_RENDERER", "pixman".to_string()),
        ("WLR_LIBINPUT_NO_DEVICES", "1".to_string()),
        ("XDG_RUNTIME_DIR", xdg.to_string_lossy().into_owned()),
    ];
    let mut compositor = as_booth_user(cage, &compositor_env, &["-d", "--", "env", "-u", "DISPLAY", ui, "--dir", &d])
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .expect("start cage");

    // The daemon counts the UI among its clients once the UI's window and renderer are up (the client starts
    // then); this status connection is one client of its own.
    let t = Instant::now();
    let connected = loop {
        let clients =
            Client::connect(&socket).ok().and_then(|mut c| match c.command(Command::Status, Duration::from_secs(5)) {
                Ok(Some(Body::Status { status, .. })) => Some(status.clients),
                _ => None,
            });
        if clients.is_some_and(|n| n >= 2) {
            break true;
        }
        if t.elapsed() > Duration::from_secs(90) || compositor.try_wait().unwrap().is_some() {
            break false;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let cage_exit = compositor.try_wait().unwrap();
    stop(&mut compositor);
    stop(&mut daemon);
    let log_path = std::env::temp_dir().join(format!("lifelike-ui-cage-{}.log", std::process::id()));
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    let _ = std::fs::remove_file(&log_path);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(connected, "the UI did not reach the daemon under cage (cage exited: {cage_exit:?}):\n{log}");
}
