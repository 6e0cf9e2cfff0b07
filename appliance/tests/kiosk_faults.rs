//! The kiosk's fault tests: the daemon (on a stand-in booth and pipeline) in a child process, killed with
//! SIGKILL in every state and at every durable step, the stick pulled or full, the camera and the
//! reconstruction failing, guests walking away; each time journal, stick and spool must agree with what the
//! guest was told and the booth must get back to attract.

mod kiosk_support;

use kiosk_support::*;
use lifelike_appliance::kiosk::api::{Command, ErrorCause, State};
use lifelike_appliance::kiosk::export::sha256_hex;
use lifelike_appliance::kiosk::export_name;
use lifelike_appliance::kiosk::journal::Journal;
use lifelike_appliance::kiosk::machine::{Effect, Event, Timeouts, in_session, timeout, transition};
use lifelike_core::export::Format;
use std::path::Path;
use std::time::{Duration, Instant};

#[test]
fn child_daemon() {
    child_main();
}

const CHILD: &str = "child_daemon";

fn cmd(c: &mut lifelike_appliance::kiosk::guest::Client, command: Command) {
    c.command(command.clone(), WAIT).unwrap_or_else(|e| panic!("{command:?}: {e}"));
}

fn is(name: &'static str) -> impl Fn(&State) -> bool {
    move |s| s.name() == name
}

/// Drives a guest from attract to `preview`.
fn to_preview(c: &mut lifelike_appliance::kiosk::guest::Client, told: &mut Vec<u64>) -> u64 {
    until(c, told, is("attract"));
    cmd(c, Command::Start);
    until(c, told, is("consent"));
    cmd(c, Command::Consent);
    until(c, told, |s| matches!(s, State::LivePreview { guide: Some(_) }));
    cmd(c, Command::Capture);
    until(c, told, is("preview")).0.expect("a session")
}

fn outcome(dir: &Path, session: u64) -> Option<String> {
    Journal::open(&dir.join("journal.sqlite")).unwrap().session(session).unwrap().and_then(|s| s.outcome)
}

fn spool_is_empty(dir: &Path) -> bool {
    std::fs::read_dir(dir.join("spool")).map(|d| d.count() == 0).unwrap_or(true)
}

fn touch(dir: &Path, flag: &str) {
    std::fs::write(dir.join("faults").join(flag), b"").unwrap();
}

fn clear(dir: &Path, flag: &str) {
    std::fs::remove_file(dir.join("faults").join(flag)).unwrap();
}

/// After a restart: agreement, then the offered visit (if any) is exported once and the booth is in attract.
fn restart_and_settle(dir: &Path, told: &mut Vec<u64>) -> bool {
    let mut daemon = spawn_daemon(dir, CHILD, None, None);
    let mut c = connect(dir);
    let open = check_agreement(dir, told);
    if let Some(id) = open {
        let (session, _) = until(&mut c, told, is("preview"));
        assert_eq!(session, Some(id), "the offered visit is the open one");
        cmd(&mut c, Command::Export);
        until(&mut c, told, is("done"));
        cmd(&mut c, Command::Dismiss);
    }
    until(&mut c, told, is("attract"));
    assert_eq!(check_agreement(dir, told), None);
    assert!(spool_is_empty(dir));
    kill9(&mut daemon);
    open.is_some()
}

#[test]
fn journal_replays_every_kill_point_of_scripted_visits() {
    // A clean run counts the durable steps of five visits; then the daemon aborts at each of them in turn.
    let dir = booth_dir("steps", 30.0);
    let status = spawn_daemon(&dir, CHILD, Some(5), None).wait().unwrap();
    assert!(status.success());
    let steps: u64 = std::fs::read_to_string(dir.join("steps")).unwrap().parse().unwrap();
    assert!(steps >= 100, "five visits take {steps} durable steps");
    let mut offered = 0;
    for k in 1..=steps {
        let dir = booth_dir(&format!("kill-{k}"), 30.0);
        let mut daemon = spawn_daemon(&dir, CHILD, Some(5), Some(k));
        // What a UI was told until the kill: sessions that reached done.
        let mut told = Vec::new();
        let t = Instant::now();
        let mut client = loop {
            if let Ok(c) = lifelike_appliance::kiosk::guest::Client::connect(&dir.join("kiosk.sock")) {
                break Some(c);
            }
            if daemon.try_wait().unwrap().is_some() || t.elapsed() > WAIT {
                break None;
            }
            std::thread::sleep(Duration::from_millis(2));
        };
        if let Some(c) = &mut client {
            while let Ok(m) = c.next(WAIT) {
                if let lifelike_appliance::kiosk::api::Body::State { session, state: State::Done { .. }, .. } = m.body {
                    told.extend(session);
                }
            }
        }
        let status = daemon.wait().unwrap();
        assert!(!status.success(), "kill point {k} of {steps} was reached");
        // Journal, stick and spool are checked once the restarted daemon has recovered.
        if restart_and_settle(&dir, &mut told) {
            offered += 1;
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert!(offered > 0, "some kill points leave an avatar to offer again");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn kill_9_in_every_state_then_restart() {
    let targets = [
        "consent",
        "live_preview",
        "countdown",
        "capture",
        "processing",
        "preview",
        "export.before_write",
        "export.after_write",
        "export.journaled",
        "done",
        "error_reconstruction_failed",
        "error_no_stick",
        "error_camera_lost",
    ];
    for target in targets {
        let dir = booth_dir(&format!("k9-{}", target.replace('.', "-")), 30.0);
        // A slower countdown so the kill lands inside it.
        let cfg = std::fs::read_to_string(dir.join("kiosk.toml"))
            .unwrap()
            .replace("countdown_step = 0.02", "countdown_step = 1.0");
        std::fs::write(dir.join("kiosk.toml"), cfg).unwrap();
        let mut daemon = spawn_daemon(&dir, CHILD, None, None);
        let mut c = connect(&dir);
        let mut told = Vec::new();
        until(&mut c, &mut told, is("attract"));
        let pause = |point: &str| touch(&dir, &format!("pause-{point}"));
        match target {
            "capture" => pause("capture"),
            "processing" => touch(&dir, "reconstruct-slow"),
            "error_reconstruction_failed" => touch(&dir, "reconstruct-fail"),
            p if p.starts_with("export.") => pause(p),
            _ => {}
        }
        cmd(&mut c, Command::Start);
        until(&mut c, &mut told, is("consent"));
        if target != "consent" {
            cmd(&mut c, Command::Consent);
            until(&mut c, &mut told, |s| matches!(s, State::LivePreview { guide: Some(_) }));
        }
        if target == "error_camera_lost" {
            touch(&dir, "camera-off");
            until(&mut c, &mut told, is("error_camera_lost"));
        } else if target != "consent" && target != "live_preview" {
            cmd(&mut c, Command::Capture);
            let first = match target {
                "countdown" => "countdown",
                "capture" => "capture",
                "processing" => "processing",
                "error_reconstruction_failed" => "error_reconstruction_failed",
                _ => "preview",
            };
            until(&mut c, &mut told, is(first));
            if target == "capture" {
                wait_paused(&dir, "capture");
            }
            if target.starts_with("export") || target == "done" || target == "error_no_stick" {
                if target == "error_no_stick" {
                    std::fs::remove_dir(dir.join("stick")).unwrap();
                }
                cmd(&mut c, Command::Export);
                if let Some(point) = target.strip_prefix("").filter(|t| t.starts_with("export.")) {
                    wait_paused(&dir, point);
                } else {
                    until(&mut c, &mut told, is(target));
                }
            }
        }
        kill9(&mut daemon);
        std::fs::create_dir_all(dir.join("stick")).unwrap();
        for f in std::fs::read_dir(dir.join("faults")).unwrap() {
            std::fs::remove_file(f.unwrap().path()).unwrap();
        }
        restart_and_settle(&dir, &mut told);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn stick_removed_mid_write_is_told_and_the_export_can_be_retried() {
    let dir = booth_dir("pulled", 30.0);
    let mut daemon = spawn_daemon(&dir, CHILD, None, None);
    let mut c = connect(&dir);
    let mut told = Vec::new();
    let session = to_preview(&mut c, &mut told);
    touch(&dir, "pause-export.before_write");
    cmd(&mut c, Command::Export);
    wait_paused(&dir, "export.before_write");
    std::fs::remove_dir_all(dir.join("stick")).unwrap();
    clear(&dir, "pause-export.before_write");
    let (_, s) = until(&mut c, &mut told, |s| !matches!(s, State::Export));
    assert!(matches!(s, State::Error { cause: ErrorCause::StickPulled, .. }), "{s:?}");
    std::fs::create_dir_all(dir.join("stick")).unwrap();
    assert_eq!(check_agreement(&dir, &told), Some(session), "the spool copy stays until the export succeeds");
    cmd(&mut c, Command::Dismiss);
    until(&mut c, &mut told, is("done"));
    assert_eq!(outcome(&dir, session).as_deref(), Some("exported"));
    assert_eq!(check_agreement(&dir, &told), None);
    assert!(spool_is_empty(&dir));
    kill9(&mut daemon);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn full_stick_by_file_size_limit_and_by_free_space() {
    let dir = booth_dir("full", 30.0);
    let mut daemon = spawn_daemon(&dir, CHILD, None, None);
    let mut c = connect(&dir);
    let mut told = Vec::new();
    // 1: the write itself fails (RLIMIT_FSIZE of the daemon process, set while it waits to write).
    let session = to_preview(&mut c, &mut told);
    touch(&dir, "pause-export.before_write");
    cmd(&mut c, Command::Export);
    wait_paused(&dir, "export.before_write");
    let limit = |bytes: u64| {
        let l = libc::rlimit { rlim_cur: bytes, rlim_max: libc::RLIM_INFINITY };
        // SAFETY: prlimit on our own child with a valid struct.
        assert_eq!(unsafe { libc::prlimit(daemon.id() as i32, libc::RLIMIT_FSIZE, &l, std::ptr::null_mut()) }, 0);
    };
    limit(1 << 20);
    clear(&dir, "pause-export.before_write");
    let (_, s) = until(&mut c, &mut told, |s| !matches!(s, State::Export));
    assert!(matches!(s, State::Error { cause: ErrorCause::StickFull, .. }), "{s:?}");
    assert_eq!(check_agreement(&dir, &told), Some(session), "no torn file, the spool copy kept");
    limit(libc::RLIM_INFINITY);
    cmd(&mut c, Command::Export);
    until(&mut c, &mut told, is("done"));
    assert_eq!(check_agreement(&dir, &told), None);
    cmd(&mut c, Command::Dismiss);
    // 2: the free-space check refuses before writing (a 1 MB tmpfs as the stick; needs root to mount).
    let stick = dir.join("stick");
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs"])
        .arg(&stick)
        .status()
        .is_ok_and(|s| s.success());
    if mounted {
        let session = to_preview(&mut c, &mut told);
        cmd(&mut c, Command::Export);
        let (_, s) = until(&mut c, &mut told, |s| !matches!(s, State::Export));
        assert!(
            matches!(&s, State::Error { cause: ErrorCause::StickFull, message } if message.contains("MB free")),
            "{s:?}"
        );
        assert_eq!(std::fs::read_dir(&stick).unwrap().count(), 0, "nothing written to a full stick");
        assert!(std::process::Command::new("umount").arg(&stick).status().unwrap().success());
        cmd(&mut c, Command::Export);
        until(&mut c, &mut told, is("done"));
        assert_eq!(outcome(&dir, session).as_deref(), Some("exported"));
    } else {
        eprintln!("not root: the tmpfs half of this test needs mount(8) permission");
    }
    check_agreement(&dir, &told);
    kill9(&mut daemon);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn format_both_exports_the_pair_or_nothing_when_the_stick_fills_is_pulled_or_the_daemon_dies_between() {
    let dir = booth_dir("both", 30.0);
    let toml = std::fs::read_to_string(dir.join("kiosk.toml")).unwrap() + "\n[export]\nformat = \"both\"\n";
    std::fs::write(dir.join("kiosk.toml"), toml).unwrap();
    let stick = dir.join("stick");
    let names = |s: u64| [Format::Glb, Format::Vrm].map(|f| export_name("lifelike-avatar-{session}", s, f));
    let on_stick = || std::fs::read_dir(&stick).map(|d| d.count()).unwrap_or(0);
    let mut daemon = spawn_daemon(&dir, CHILD, None, None);
    let mut c = connect(&dir);
    let mut told = Vec::new();
    let mut exported = Vec::new();
    // 1: full after the GLB: a file-size limit that the 3 MB GLB passes and the 4 MB VRM does not.
    let session = to_preview(&mut c, &mut told);
    touch(&dir, "pause-export.between");
    cmd(&mut c, Command::Export);
    wait_paused(&dir, "export.between");
    assert!(stick.join(&names(session)[0]).exists(), "the GLB is on the stick before the VRM is written");
    let limit = |pid: u32, bytes: u64| {
        let l = libc::rlimit { rlim_cur: bytes, rlim_max: libc::RLIM_INFINITY };
        // SAFETY: prlimit on our own child with a valid struct.
        assert_eq!(unsafe { libc::prlimit(pid as i32, libc::RLIMIT_FSIZE, &l, std::ptr::null_mut()) }, 0);
    };
    limit(daemon.id(), (GLB_BYTES + (1 << 19)) as u64);
    clear(&dir, "pause-export.between");
    let (_, s) = until(&mut c, &mut told, |s| !matches!(s, State::Export));
    assert!(matches!(s, State::Error { cause: ErrorCause::StickFull, .. }), "{s:?}");
    assert_eq!(on_stick(), 0, "the GLB went again: no half pair on the stick");
    assert_eq!(check_agreement(&dir, &told), Some(session), "both files stay in the spool");
    limit(daemon.id(), libc::RLIM_INFINITY);
    cmd(&mut c, Command::Export);
    until(&mut c, &mut told, is("done"));
    assert_eq!(check_agreement(&dir, &told), None);
    exported.push(session);
    cmd(&mut c, Command::Dismiss);
    // 2: the stick pulled after the GLB: told, nothing claimed, retried onto the stick plugged in again.
    let session = to_preview(&mut c, &mut told);
    touch(&dir, "pause-export.between");
    cmd(&mut c, Command::Export);
    wait_paused(&dir, "export.between");
    std::fs::rename(&stick, dir.join("pulled")).unwrap();
    clear(&dir, "pause-export.between");
    let (_, s) = until(&mut c, &mut told, |s| !matches!(s, State::Export));
    assert!(matches!(s, State::Error { cause: ErrorCause::StickPulled, .. }), "{s:?}");
    // The pulled stick holds this visit's GLB alone, which the journal does not claim as exported; the guest
    // deletes it and plugs the stick in again (the first visit's pair still on it).
    assert_eq!(outcome(&dir, session), None);
    std::fs::remove_file(dir.join("pulled").join(&names(session)[0])).unwrap();
    std::fs::rename(dir.join("pulled"), &stick).unwrap();
    assert_eq!(check_agreement(&dir, &told), Some(session));
    cmd(&mut c, Command::Dismiss);
    until(&mut c, &mut told, is("done"));
    exported.push(session);
    cmd(&mut c, Command::Dismiss);
    // 3: killed between the two: the restart removes the lone GLB and offers the visit again.
    let session = to_preview(&mut c, &mut told);
    touch(&dir, "pause-export.between");
    cmd(&mut c, Command::Export);
    wait_paused(&dir, "export.between");
    kill9(&mut daemon);
    clear(&dir, "pause-export.between");
    clear(&dir, "paused-export.between");
    assert!(stick.join(&names(session)[0]).exists() && !stick.join(&names(session)[1]).exists());
    assert!(restart_and_settle(&dir, &mut told), "the visit is offered again");
    exported.push(session);
    // The journal lists both files of every export, on the stick with their hashes.
    let journal = Journal::open(&dir.join("journal.sqlite")).unwrap();
    let listed = journal.live_files("stick").unwrap();
    for s in &exported {
        assert_eq!(outcome(&dir, *s).as_deref(), Some("exported"));
        for name in names(*s) {
            let row = listed.iter().find(|r| r.path.ends_with(&name)).unwrap_or_else(|| panic!("{name}: {listed:?}"));
            assert_eq!(row.sha256, sha256_hex(&std::fs::read(stick.join(&name)).unwrap()), "{name}");
        }
    }
    assert_eq!((listed.len(), on_stick()), (6, 6));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn camera_stopping_and_resuming_and_a_failed_reconstruction() {
    let dir = booth_dir("camera", 30.0);
    let mut daemon = spawn_daemon(&dir, CHILD, None, None);
    let mut c = connect(&dir);
    let mut told = Vec::new();
    until(&mut c, &mut told, is("attract"));
    cmd(&mut c, Command::Start);
    let (session, _) = until(&mut c, &mut told, is("consent"));
    cmd(&mut c, Command::Consent);
    until(&mut c, &mut told, |s| matches!(s, State::LivePreview { guide: Some(_) }));
    touch(&dir, "camera-off");
    until(&mut c, &mut told, is("error_camera_lost"));
    assert_eq!(outcome(&dir, session.unwrap()).as_deref(), Some("failed"));
    assert!(spool_is_empty(&dir), "the guest's data is gone with the visit");
    // Still lost: the daemon keeps probing and stays in the error state.
    std::thread::sleep(Duration::from_millis(400));
    clear(&dir, "camera-off");
    until(&mut c, &mut told, is("attract"));

    // A reconstruction that fails: the guest is told, the photo is dropped, a retake works.
    touch(&dir, "reconstruct-fail");
    cmd(&mut c, Command::Start);
    until(&mut c, &mut told, is("consent"));
    cmd(&mut c, Command::Consent);
    until(&mut c, &mut told, |s| matches!(s, State::LivePreview { guide: Some(_) }));
    cmd(&mut c, Command::Capture);
    let (session, _) = until(&mut c, &mut told, is("error_reconstruction_failed"));
    let spooled = std::fs::read_dir(dir.join("spool").join(session.unwrap().to_string())).unwrap().count();
    assert_eq!(spooled, 0, "a failed visit keeps no photo");
    clear(&dir, "reconstruct-fail");
    cmd(&mut c, Command::Retake);
    until(&mut c, &mut told, |s| matches!(s, State::LivePreview { guide: Some(_) }));
    cmd(&mut c, Command::Capture);
    until(&mut c, &mut told, is("preview"));
    cmd(&mut c, Command::Export);
    until(&mut c, &mut told, is("done"));
    assert_eq!(outcome(&dir, session.unwrap()).as_deref(), Some("exported"));
    assert_eq!(Journal::open(&dir.join("journal.sqlite")).unwrap().counter("retakes").unwrap(), 1);
    assert_eq!(check_agreement(&dir, &told), None);
    kill9(&mut daemon);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_guest_who_walks_away_at_every_state_returns_the_booth_to_attract() {
    let dir = booth_dir("walk", 0.3);
    let mut daemon = spawn_daemon(&dir, CHILD, None, None);
    let mut c = connect(&dir);
    let mut told = Vec::new();
    for leave_in in
        ["consent", "live_preview", "preview", "processing", "error_reconstruction_failed", "error_no_stick", "done"]
    {
        eprintln!("walking away in {leave_in}");
        until(&mut c, &mut told, is("attract"));
        match leave_in {
            "processing" => touch(&dir, "reconstruct-slow"),
            "error_reconstruction_failed" => touch(&dir, "reconstruct-fail"),
            _ => {}
        }
        cmd(&mut c, Command::Start);
        let (session, _) = until(&mut c, &mut told, is("consent"));
        let session = session.unwrap();
        if leave_in != "consent" {
            cmd(&mut c, Command::Consent);
        }
        if !matches!(leave_in, "consent" | "live_preview") {
            until(&mut c, &mut told, |s| matches!(s, State::LivePreview { guide: Some(_) }));
            cmd(&mut c, Command::Capture);
        }
        if leave_in == "error_no_stick" || leave_in == "done" {
            until(&mut c, &mut told, is("preview"));
            if leave_in == "error_no_stick" {
                std::fs::remove_dir(dir.join("stick")).unwrap();
            }
            cmd(&mut c, Command::Export);
        }
        // Nobody answers any more.
        let (_, s) = until(&mut c, &mut told, |s| !in_session(s) && !matches!(s, State::Done { .. }));
        assert_eq!(s, State::Attract, "after walking away in {leave_in}");
        let expected = match leave_in {
            "done" => "exported",
            _ => "walked_away",
        };
        assert_eq!(outcome(&dir, session).as_deref(), Some(expected), "{leave_in}");
        assert!(spool_is_empty(&dir), "{leave_in}: spool purged");
        for f in std::fs::read_dir(dir.join("faults")).unwrap() {
            std::fs::remove_file(f.unwrap().path()).unwrap();
        }
        std::fs::create_dir_all(dir.join("stick")).unwrap();
        check_agreement(&dir, &told);
        if leave_in == "processing" {
            // The worker finishes the abandoned reconstruction (3 s) before it serves the next guest.
            std::thread::sleep(Duration::from_secs(3));
        }
    }
    kill9(&mut daemon);
    let _ = std::fs::remove_dir_all(&dir);
}

fn all_states() -> Vec<State> {
    use lifelike_appliance::kiosk::api::{Distance, PoseGuide, ProcessingStage};
    let guide = PoseGuide {
        person_found: true,
        feet_in_frame: true,
        arms_in_a_pose: false,
        distance: Distance::Good,
        skeleton: Some([[0.5, 0.5, 0.9]; 13]),
    };
    let mut v = vec![
        State::Attract,
        State::Consent,
        State::LivePreview { guide: None },
        State::LivePreview { guide: Some(guide) },
        State::Countdown { seconds_left: 3 },
        State::Capture,
        State::Processing { stage: ProcessingStage::Geometry, progress: 0.5, eta_ms: 10 },
        State::Preview { glb_bytes: 9 },
        State::Export,
        State::Done { file: "f".into(), safe_to_remove: true },
    ];
    for cause in [
        ErrorCause::CameraLost,
        ErrorCause::NoStick,
        ErrorCause::StickFull,
        ErrorCause::StickPulled,
        ErrorCause::ReconstructionFailed,
    ] {
        v.push(State::Error { cause, message: "m".into() });
    }
    v
}

#[test]
fn machine_every_state_times_out_and_timeouts_alone_end_the_visit() {
    let t = Timeouts {
        consent: Duration::from_secs(1),
        live_preview: Duration::from_secs(2),
        countdown_step: Duration::from_secs(3),
        capture: Duration::from_secs(4),
        processing: Duration::from_secs(5),
        preview: Duration::from_secs(6),
        export: Duration::from_secs(7),
        done: Duration::from_secs(8),
        error: Duration::from_secs(9),
        housekeeping: Duration::from_secs(10),
    };
    for state in all_states() {
        assert!(!timeout(&state, &t).is_zero(), "{state:?} has a timeout");
        // With nobody answering, timeouts alone lead out of the visit, deleting it on the way.
        let (mut s, mut closed) = (state.clone(), false);
        for _ in 0..10 {
            if !in_session(&s) {
                break;
            }
            let Some(tr) = transition(&s, &Event::Timeout, 3) else { break };
            closed |= tr.effects.iter().any(|e| matches!(e, Effect::CloseSession(_)));
            s = tr.next;
        }
        assert!(!in_session(&s), "{state:?} ends in {s:?}");
        if in_session(&state) {
            assert!(closed, "{state:?}: the visit was closed on the way to {s:?}");
        }
    }
}

#[test]
fn machine_random_event_sequences_keep_sessions_balanced() {
    use proptest::prelude::*;
    let events = vec![
        Event::Start,
        Event::Consent,
        Event::Decline,
        Event::Capture,
        Event::Retake,
        Event::Export,
        Event::Delete,
        Event::Dismiss,
        Event::Timeout,
        Event::Captured,
        Event::CameraLost("x".into()),
        Event::CameraBack,
        Event::Reconstructed { glb_bytes: 5 },
        Event::ReconstructionFailed("x".into()),
        Event::Exported { file: "f".into(), safe_to_remove: true },
        Event::ExportFailed { cause: ErrorCause::StickFull, message: "m".into() },
    ];
    proptest!(ProptestConfig::with_cases(2000), |(seq in prop::collection::vec(0..events.len(), 1..60))| {
        let (mut s, mut open) = (State::Attract, false);
        for i in seq {
            if let Some(tr) = transition(&s, &events[i], 3) {
                for e in &tr.effects {
                    match e {
                        Effect::OpenSession => { prop_assert!(!open); open = true; }
                        Effect::CloseSession(_) => { prop_assert!(open); open = false; }
                        Effect::Export | Effect::Capture | Effect::Reconstruct => prop_assert!(open),
                        _ => {}
                    }
                }
                s = tr.next;
                prop_assert_eq!(open, in_session(&s), "open visit and state agree in {:?}", s);
            }
        }
    });
}
