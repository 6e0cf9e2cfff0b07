//! A scripted visit: the real kiosk daemon (`lifelike kiosk --camera sim --profile small --dir DIR`, the
//! simulated booth and a folder standing in for the stick) in a child process, and this process's UI (the
//! screens of `BoothUi` in an egui_kittest harness, with its client on the daemon's socket) clicking through a
//! visit from attract to a GLB on the stick that the Khronos glTF-Validator accepts. In the middle, at the
//! preview, the daemon is killed (-9) and started again: the UI shows "one moment", reconnects, and the visit
//! goes on where it was.

use eframe::egui;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use lifelike_api::State;
use lifelike_ui::app::BoothUi;
use lifelike_ui::client::Client;
use lifelike_ui::config::UiConfig;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};

const CHILD_DIR: &str = "LIFELIKE_UI_TEST_DAEMON_DIR";

/// The daemon, when this test binary is started as the child (see `spawn_daemon`).
#[test]
fn child_daemon() {
    let Some(dir) = std::env::var_os(CHILD_DIR) else { return };
    let args: Vec<String> =
        ["--camera", "sim", "--profile", "small", "--dir"].iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut args = args;
    args.push(PathBuf::from(dir).to_string_lossy().into_owned());
    let result = lifelike_appliance::kiosk::cli::main("kiosk", &args, "lifelike kiosk");
    eprintln!("child daemon: {result:?}");
    std::process::exit(if result.is_ok() { 0 } else { 1 });
}

fn spawn_daemon(dir: &Path) -> Child {
    std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_daemon", "--nocapture", "--test-threads", "1"])
        .env(CHILD_DIR, dir)
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("start the daemon")
}

fn kill9(child: &mut Child) {
    // SAFETY: signalling our own child by its id.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    let _ = child.wait();
}

/// Steps the UI in real time until `done` holds (or panics after `limit`).
fn until(h: &mut Harness<'_, BoothUi>, limit: Duration, what: &str, done: impl Fn(&BoothUi) -> bool) {
    let t = Instant::now();
    loop {
        h.step();
        if done(h.state()) {
            return;
        }
        assert!(t.elapsed() < limit, "{what}: not within {limit:?}; the UI is in {:?}", h.state().state);
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn in_state(b: &BoothUi, name: &str) -> bool {
    b.connected && b.state.as_ref().map(State::name) == Some(name)
}

#[test]
fn a_visit_through_the_ui_survives_a_daemon_restart() {
    assert!(
        std::env::var_os("ORT_DYLIB_PATH").is_some() && std::env::var_os("GLTF_VALIDATOR_MODULE").is_some(),
        "ORT_DYLIB_PATH / GLTF_VALIDATOR_MODULE are not set: run the tests with the env `cargo xtask setup` prints"
    );
    let dir = std::env::temp_dir().join(format!("lifelike-ui-visit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("stick")).unwrap();
    // kittest's clock runs 0.25 s per step, far faster than the wall clock: no idle timeout in this test.
    let cfg = UiConfig {
        idle_timeout: Duration::from_secs(1_000_000),
        ..UiConfig::default().with_kiosk(None, Some(&dir)).unwrap()
    };
    // The UI starts first: "one moment" until the daemon is there.
    let client = Client::start(&cfg.socket, None);
    let mut h = Harness::builder()
        .with_size(egui::vec2(1080.0, 1920.0))
        .build_ui_state(|ui, b: &mut BoothUi| b.ui(ui), BoothUi::new(cfg.clone(), Some(client)));
    h.step();
    assert!(!h.state().connected, "no daemon yet");
    let mut daemon = spawn_daemon(&dir);
    until(&mut h, Duration::from_secs(60), "the daemon's attract state", |b| in_state(b, "attract"));

    h.get_by_label("Tap anywhere to start").click();
    until(&mut h, Duration::from_secs(10), "consent", |b| in_state(b, "consent"));
    h.get_by_label("I agree — let's go").click();
    until(&mut h, Duration::from_secs(10), "live preview", |b| in_state(b, "live_preview"));
    // The camera's frames and the pose guide arrive over the socket.
    until(&mut h, Duration::from_secs(60), "a preview frame and a ready pose guide", |b| {
        b.frame.is_some() && matches!(b.state, Some(State::LivePreview { guide: Some(g) }) if g.ready())
    });
    h.get_by_label("Take my photo").click();
    until(&mut h, Duration::from_secs(10), "the countdown", |b| !in_state(b, "live_preview") && b.state.is_some());
    until(&mut h, Duration::from_secs(180), "the avatar", |b| in_state(b, "preview"));
    let session = h.state().session.expect("a visit");
    // The spool's avatar, sent over the socket (the UI reads no daemon folder), read back and posed by its clips.
    h.state_mut().wait_for_avatar(Duration::from_secs(30)).expect("the spool's GLB comes over the API");
    {
        let m = h.state().avatar_model().unwrap();
        for clip in ["idle", "wave", "walk"] {
            assert!(m.clip_index(clip).is_some(), "clip {clip} is in the file");
        }
    }
    h.get_by_label("Wave").click();
    h.step();
    assert_eq!(h.state().clip, Some("wave"));

    // The daemon dies; the UI says "one moment" and keeps trying.
    kill9(&mut daemon);
    until(&mut h, Duration::from_secs(10), "the UI noticing the daemon is gone", |b| !b.connected);
    h.step();
    assert!(h.query_by_label("Save to my USB stick").is_none(), "no guest buttons while the daemon is away");
    daemon = spawn_daemon(&dir);
    until(&mut h, Duration::from_secs(60), "the same visit offered again", |b| in_state(b, "preview"));
    assert_eq!(h.state().session, Some(session), "the visit survived the restart");

    h.get_by_label("Save to my USB stick").click();
    until(&mut h, Duration::from_secs(60), "done", |b| in_state(b, "done"));
    let Some(State::Done { file, .. }) = h.state().state.clone() else { unreachable!() };
    let on_stick = dir.join("stick").join(&file);
    let report = lifelike_tests::validate_glb(&on_stick).expect("the validator runs");
    assert_eq!(report.errors, 0, "{:?}", report.messages);
    assert_eq!(report.warnings, 0, "{:?}", report.messages);
    // What the done screen shows is the stick's file, read back by the daemon and sent over.
    h.state_mut().wait_for_avatar(Duration::from_secs(30)).expect("the stick's GLB comes over the API");
    assert_eq!(h.state().avatar_model().unwrap().file_bytes as u64, std::fs::metadata(&on_stick).unwrap().len());

    h.get_by_label("Finish").click();
    until(&mut h, Duration::from_secs(10), "back to attract", |b| in_state(b, "attract"));
    kill9(&mut daemon);
    let _ = std::fs::remove_dir_all(&dir);
}
