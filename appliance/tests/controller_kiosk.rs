//! Issue 16's end to end: the simulated controller (the firmware's own logic, fed with bouncy button presses)
//! -> the kiosk daemon's main loop (`controller.kind = "simulated"`, the simulated camera, the small profile,
//! so the body-prior avatar) -> a GLB on the simulated stick, with the ring's states checked in order. Consent is
//! given over the API, as the touchscreen UI would: a press in consent must not count as consent.

use lifelike_appliance::controller::BoothState;
use lifelike_appliance::controller::sim::SimulatedController;
use lifelike_appliance::kiosk::api::{Body, Command, State};
use lifelike_appliance::kiosk::config::{Config, Profile};
use lifelike_appliance::kiosk::guest::Client;
use lifelike_appliance::kiosk::journal::Journal;
use lifelike_appliance::kiosk::{Faults, KioskOptions, gltf_validator, pipeline, serve};

#[path = "kiosk_support/mod.rs"]
mod kiosk_support;
use std::sync::Arc;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(60);
/// Processing runs the real body fit in a debug build on shared cores.
const PROCESSING: Duration = Duration::from_secs(600);

fn until(what: &str, mut ok: impl FnMut() -> bool) {
    let t = Instant::now();
    while !ok() {
        assert!(t.elapsed() < WAIT, "{what} did not happen within {WAIT:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn status(c: &mut Client) -> lifelike_appliance::kiosk::api::OperatorStatus {
    match c.command(Command::Status, WAIT).unwrap() {
        Some(Body::Status { status, .. }) => status,
        other => panic!("no status: {other:?}"),
    }
}

/// Every state the client is told until `want`; panics on an error state.
fn states_until(c: &mut Client, timeout: Duration, want: impl Fn(&State) -> bool) -> Vec<State> {
    let mut seen = Vec::new();
    c.wait_state(timeout, |s| {
        assert!(!matches!(s, State::Error { .. }), "the visit failed: {s:?}");
        seen.push(s.clone());
        want(s)
    })
    .unwrap_or_else(|e| panic!("{e}; states seen: {seen:?}"));
    seen
}

#[test]
fn the_button_runs_a_visit_to_a_glb_on_the_stick_and_the_ring_follows_the_daemon() {
    let module = gltf_validator::module_from_env()
        .expect("GLTF_VALIDATOR_MODULE is not set: run the tests with the env `cargo xtask setup` prints");
    let dir = std::env::temp_dir().join(format!("lifelike-controller-kiosk-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("stick")).unwrap();
    // A long countdown step so that the button's capture clearly cuts the countdown short.
    let toml = "[controller]\nkind = \"simulated\"\npoll_ms = 10\n\n[timeouts]\ncountdown_seconds = 3\n\
                countdown_step = 2.0\nprocessing = 600.0\ndone = 60.0\n";
    let config = Config::parse(toml, &dir.join("kiosk.toml")).unwrap().with_profile(Profile::Small).sandboxed(&dir);
    let sim = SimulatedController::new(lifelike_firmware::Config::default());
    let options =
        KioskOptions { config: config.clone(), auto_guests: None, summary: None, controller: Some(sim.clone()) };
    // The daemon runs for the rest of the test process (without an automatic guest it serves until killed).
    std::thread::spawn(move || {
        let parts = Box::new(move || pipeline::from_config(&config));
        if let Err(e) = serve(options, parts, Arc::new(Faults::default()), true) {
            panic!("the daemon stopped: {e}");
        }
    });
    let socket = dir.join("kiosk.sock");
    let mut c = {
        let t = Instant::now();
        loop {
            if let Ok(c) = Client::connect(&socket) {
                break c;
            }
            assert!(t.elapsed() < Duration::from_secs(120), "the daemon did not start listening");
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    states_until(&mut c, WAIT, |s| *s == State::Attract);
    until("the ring showing ready", || sim.shown() == BoothState::Ready);

    // The guest presses the big button (it bounces): a visit begins.
    sim.press(0, 120);
    let (session, _) = c.wait_state(WAIT, |s| *s == State::Consent).unwrap();
    let session = session.expect("a visit has a session");

    // Privacy: another press while the notice is shown is not consent; the daemon stays in consent.
    sim.press(0, 120);
    std::thread::sleep(Duration::from_millis(800));
    assert_eq!(status(&mut c).state, State::Consent, "a button press must not give consent");
    c.command(Command::Consent, WAIT).unwrap();
    states_until(&mut c, WAIT, |s| matches!(s, State::LivePreview { guide: Some(_) }));

    // Posed: the button starts the countdown; a second press takes the photo at once.
    sim.press(0, 120);
    states_until(&mut c, WAIT, |s| matches!(s, State::Countdown { .. }));
    sim.press(0, 120);
    let seen = states_until(&mut c, WAIT, |s| *s == State::Capture);
    assert!(
        !seen.iter().any(|s| matches!(s, State::Countdown { seconds_left: 1 })),
        "the press should have cut the countdown short: {seen:?}"
    );
    let seen = states_until(&mut c, PROCESSING, |s| matches!(s, State::Preview { .. }));
    assert!(seen.iter().any(|s| matches!(s, State::Processing { .. })), "{seen:?}");
    let avatar = status(&mut c).avatar.expect("the status names the avatar");
    assert_eq!(avatar, "body prior (geometry stage off)", "the small profile runs without the geometry stage");

    // The avatar is offered: the button sends it to the stick.
    sim.press(0, 120);
    let seen = states_until(&mut c, WAIT, |s| matches!(s, State::Done { .. }));
    let Some(State::Done { file, .. }) = seen.last() else { unreachable!() };
    let glb = dir.join("stick").join(file);
    let bytes = std::fs::read(&glb).unwrap();
    let (doc, _, _) = gltf::import_slice(&bytes).expect("the stick's file is glTF");
    assert!(doc.skins().count() == 1 && doc.animations().count() >= 1, "a rigged, animated avatar");
    let findings = gltf_validator::validate(&module, &glb).unwrap();
    assert_eq!((findings.errors, findings.warnings), (0, 0), "{:?}", findings.messages);

    let journal = Journal::open(&dir.join("journal.sqlite")).unwrap();
    let row = journal.session(session).unwrap().unwrap();
    assert_eq!(row.outcome.as_deref(), Some("exported"));
    assert_eq!(row.avatar_kind.as_deref(), Some("body_prior"));
    assert_eq!(row.avatar_reason.as_deref(), Some("geometry stage off"));
    let states = journal.states_of(session).unwrap();
    assert_eq!(states, ["consent", "live_preview", "countdown", "capture", "processing", "preview", "export", "done"]);

    // In done one press leaves it and opens the next visit; that guest declines on the screen.
    sim.press(0, 120);
    c.wait_state(WAIT, |s| *s == State::Consent).unwrap();
    c.command(Command::Decline, WAIT).unwrap();
    c.wait_state(WAIT, |s| *s == State::Attract).unwrap();
    until("the ring back at ready", || sim.shown() == BoothState::Ready);

    let mut ring: Vec<BoothState> = sim.shown_history().into_iter().map(|(_, s)| s).collect();
    ring.dedup();
    use BoothState::*;
    assert_eq!(ring, [Off, Ready, Countdown, HoldStill, Working, Done, Working, Done, Ready], "the ring's states");
    assert!(sim.refused().is_empty(), "the firmware refused reports: {:?}", sim.refused());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_controller_is_a_warning_and_the_touchscreen_path_works() {
    // `hid` with no controller plugged in (none is on these machines): the API alone drives a visit to the stick,
    // on the stand-in booth and pipeline of the kiosk tests.
    let dir = std::env::temp_dir().join(format!("lifelike-controller-missing-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("stick")).unwrap();
    let config = Config::parse("[controller]\nkind = \"hid\"\n", &dir.join("kiosk.toml")).unwrap().sandboxed(&dir);
    let options = KioskOptions { config, auto_guests: None, summary: None, controller: None };
    std::thread::spawn(move || {
        let parts = Box::new(|| {
            Ok((
                Box::new(kiosk_support::FakeBooth::new()) as Box<dyn pipeline::Booth>,
                Box::new(kiosk_support::FakePipeline { faults: None, vrm: false }) as Box<dyn pipeline::Pipeline>,
            ))
        });
        if let Err(e) = serve(options, parts, Arc::new(Faults::default()), false) {
            panic!("the daemon stopped: {e}");
        }
    });
    let mut c = kiosk_support::connect(&dir);
    c.wait_state(WAIT, |s| *s == State::Attract).unwrap();
    c.command(Command::Start, WAIT).unwrap();
    c.wait_state(WAIT, |s| *s == State::Consent).unwrap();
    c.command(Command::Consent, WAIT).unwrap();
    c.wait_state(WAIT, |s| matches!(s, State::LivePreview { guide: Some(_) })).unwrap();
    c.command(Command::Capture, WAIT).unwrap();
    c.wait_state(WAIT, |s| matches!(s, State::Preview { .. })).unwrap();
    c.command(Command::Export, WAIT).unwrap();
    let (_, done) = c.wait_state(WAIT, |s| matches!(s, State::Done { .. } | State::Error { .. })).unwrap();
    let State::Done { file, .. } = done else { panic!("the export failed: {done:?}") };
    assert_eq!(std::fs::metadata(dir.join("stick").join(file)).unwrap().len(), kiosk_support::GLB_BYTES as u64);
    let _ = std::fs::remove_dir_all(&dir);
}
