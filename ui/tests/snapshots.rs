//! Every screen in both orientations, rendered headless by egui_kittest on wgpu (lavapipe here) and compared
//! with the PNG baselines in `tests/snapshots/` within a tolerance (`UPDATE_SNAPSHOTS=1` writes them). Also: every
//! button on every screen is at least 15 mm on the glass at the configured DPI, and the screens' buttons send the
//! commands their labels promise.
//!
//! The snapshots are drawn at half the panel's pixels (pixels_per_point 0.5 with the DPI halved, so the layout
//! in points is exactly the panel's 1080x1920 at 102 DPI) to keep the PNGs and the software rasterizer's work
//! small.

use eframe::egui::{self, Role};
use egui_kittest::kittest::Queryable;
use egui_kittest::{Harness, SnapshotOptions, SnapshotResults};
use lifelike_api::{
    Command, Distance, ErrorCause, Health, LoggedError, OperatorStatus, Part, PoseGuide, ProcessingStage, State,
};
use lifelike_ui::app::{BoothUi, MIN_TARGET_MM, Overlay};
use lifelike_ui::avatar::AvatarModel;
use lifelike_ui::client::Frame;
use lifelike_ui::config::UiConfig;
use lifelike_ui::strings::Lang;
use std::sync::{Arc, OnceLock};

const PORTRAIT: (f32, f32) = (1080.0, 1920.0);
const LANDSCAPE: (f32, f32) = (1920.0, 1080.0);
const PANEL_DPI: f32 = 102.0;
const PPP: f32 = 0.5;

fn model() -> Arc<AvatarModel> {
    static M: OnceLock<Arc<AvatarModel>> = OnceLock::new();
    M.get_or_init(|| {
        let glb = lifelike_ui::avatar::sample_glb().expect("the body model's GLB");
        Arc::new(AvatarModel::from_glb(&glb).expect("read back"))
    })
    .clone()
}

/// A camera frame as the daemon sends it (160x90): backdrop, floor, a person-shaped blob.
fn frame() -> Frame {
    let (w, h) = (160u32, 90u32);
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f32 - 80.0, y as f32);
            let person = (fx.abs() < 7.0 && (20.0..70.0).contains(&fy))
                || ((fx * fx + (fy - 14.0) * (fy - 14.0)) < 36.0)
                || (fx.abs() < 4.0 + (fy - 20.0).max(0.0) * 0.45 && (20.0..48.0).contains(&fy) && fx.abs() > 8.0)
                || ((fx.abs() - 3.5).abs() < 2.5 && (60.0..84.0).contains(&fy));
            let px = if person {
                [70, 60, 120]
            } else if y > 72 {
                [150, 140, 128]
            } else {
                [200, 205, 210]
            };
            rgb.extend_from_slice(&px);
        }
    }
    Frame { width: w, height: h, rgb }
}

/// The guide as the daemon sends it, with the blob person's skeleton of [`frame`] (fractions of the frame); the
/// arms hang when they are not in the A-pose.
fn guide(person: bool, feet: bool, arms: bool, distance: Distance) -> PoseGuide {
    let (w, h) = (160.0, 90.0);
    let at = |x: f32, y: f32| [(80.0 + x) / w, y / h, 0.95];
    let (ex, ey, wx, wy) = if arms { (14.0, 33.0, 19.0, 44.0) } else { (9.0, 36.0, 9.0, 50.0) };
    let skeleton = [
        at(0.0, 14.0),
        at(-7.0, 22.0),
        at(7.0, 22.0),
        at(-ex, ey),
        at(ex, ey),
        at(-wx, wy),
        at(wx, wy),
        at(-4.0, 50.0),
        at(4.0, 50.0),
        at(-4.0, 66.0),
        at(4.0, 66.0),
        // Without the feet in frame, the detector does not see the ankles.
        [(76.0) / w, 82.0 / h, if feet { 0.9 } else { 0.1 }],
        [(84.0) / w, 82.0 / h, if feet { 0.9 } else { 0.1 }],
    ];
    PoseGuide {
        person_found: person,
        feet_in_frame: feet,
        arms_in_a_pose: arms,
        distance,
        skeleton: person.then_some(skeleton),
    }
}

fn status() -> OperatorStatus {
    OperatorStatus {
        state: State::Attract,
        session: None,
        guests: 41,
        exports: 37,
        failures: 1,
        retakes: 6,
        walk_aways: 3,
        clothed_avatars: 30,
        body_prior_avatars: 7,
        avatar: Some("clothed (geometry stage)".into()),
        spool_files: 0,
        spool_bytes: 0,
        stick: Some(("/media/stick".into(), 7_812_000_000)),
        uptime_s: 86_400,
        rss_kb: 812_000,
        open_fds: 17,
        clients: 1,
        health: vec![
            Health { part: Part::Camera, ok: true, detail: "V4L2 /dev/video0: last frame 3 s ago".into() },
            Health { part: Part::Gpu, ok: true, detail: "wgpu (NVIDIA RTX 4060, Vulkan)".into() },
            Health { part: Part::Disk, ok: false, detail: "812 MB free for the spool and journal".into() },
            Health { part: Part::Stick, ok: true, detail: "/media/stick: 7812 MB free".into() },
        ],
        last_errors: vec![LoggedError {
            at_s: 1_797_000_000,
            session: Some(40),
            message: "error_stick_pulled: the stick went away during the write".into(),
        }],
    }
}

/// One screen: what to set on a fresh UI.
struct Screen {
    name: &'static str,
    session: Option<u64>,
    state: Option<State>,
    frame: bool,
    overlay: Option<Overlay>,
    idle: bool,
    lang: Lang,
}

fn screen(name: &'static str, state: Option<State>) -> Screen {
    Screen { name, session: Some(7), state, frame: false, overlay: None, idle: false, lang: Lang::En }
}

fn screens() -> Vec<Screen> {
    let preview = State::Preview { glb_bytes: 4_200_000 };
    let live = |g| State::LivePreview { guide: g };
    vec![
        screen("one_moment", None),
        Screen { session: None, ..screen("attract", Some(State::Attract)) },
        screen("consent", Some(State::Consent)),
        screen("live_looking", Some(live(None))),
        Screen { frame: true, ..screen("live_feet", Some(live(Some(guide(true, false, true, Distance::Good))))) },
        Screen { frame: true, ..screen("live_too_far", Some(live(Some(guide(true, true, false, Distance::TooFar))))) },
        Screen { frame: true, ..screen("live_ready", Some(live(Some(guide(true, true, true, Distance::Good))))) },
        Screen { frame: true, ..screen("countdown", Some(State::Countdown { seconds_left: 3 })) },
        screen("capture", Some(State::Capture)),
        screen(
            "processing",
            Some(State::Processing { stage: ProcessingStage::Geometry, progress: 0.4, eta_ms: 23_000 }),
        ),
        screen("preview", Some(preview.clone())),
        Screen { overlay: Some(Overlay::ConfirmDelete), ..screen("delete_confirm", Some(preview.clone())) },
        Screen { idle: true, ..screen("idle_warning", Some(preview.clone())) },
        screen("export", Some(State::Export)),
        screen("done", Some(State::Done { file: "lifelike-avatar-000007.glb".into(), safe_to_remove: true })),
        screen("error_camera_lost", Some(State::Error { cause: ErrorCause::CameraLost, message: "x".into() })),
        screen("error_no_stick", Some(State::Error { cause: ErrorCause::NoStick, message: "x".into() })),
        screen("error_stick_full", Some(State::Error { cause: ErrorCause::StickFull, message: "x".into() })),
        screen("error_stick_pulled", Some(State::Error { cause: ErrorCause::StickPulled, message: "x".into() })),
        screen(
            "error_reconstruction",
            Some(State::Error { cause: ErrorCause::ReconstructionFailed, message: "x".into() }),
        ),
        Screen {
            overlay: Some(Overlay::Operator { pin: "24".into(), unlocked: false, wrong: false }),
            ..screen("operator_pin", Some(State::Attract))
        },
        Screen {
            overlay: Some(Overlay::Operator { pin: String::new(), unlocked: true, wrong: false }),
            ..screen("operator_status", Some(State::Attract))
        },
    ]
}

fn booth(s: &Screen) -> BoothUi {
    // Half the pixels at half the DPI: the same layout in points as the panel (see the module's comment).
    let cfg = UiConfig { dpi: PANEL_DPI * PPP, lang: s.lang, ..UiConfig::default() };
    let mut b = BoothUi::new(cfg, None);
    b.frozen_time = Some(1.5);
    b.set_attract_model(model());
    if let Some(state) = &s.state {
        b.set_state(s.session, state.clone(), Some(60_000));
        if matches!(state, State::Preview { .. } | State::Done { .. }) {
            b.set_guest_model(model());
            // The bind pose: the baselines should not change whenever the clips are retuned in core.
            b.clip = None;
        }
    }
    if s.frame {
        b.set_frame(frame());
    }
    if s.name == "operator_status" {
        b.status = Some(status());
    }
    b.lang = s.lang;
    b.overlay = s.overlay.clone();
    if s.idle {
        // Untouched for 50 s of the 60 s timeout: the warning shows 10 s left.
        b.last_touch = Some(1.5 - 50.0);
    }
    b
}

fn harness(size: (f32, f32), b: BoothUi) -> Harness<'static, BoothUi> {
    Harness::builder()
        .with_size(egui::vec2(size.0, size.1))
        .with_pixels_per_point(PPP)
        .wgpu()
        .build_ui_state(|ui, b: &mut BoothUi| b.ui(ui), b)
}

/// A harness without a renderer, for the tests that click and read state.
fn clicking(size: (f32, f32), b: BoothUi) -> Harness<'static, BoothUi> {
    Harness::builder().with_size(egui::vec2(size.0, size.1)).build_ui_state(|ui, b: &mut BoothUi| b.ui(ui), b)
}

/// Every button on the screen is at least 15 mm wide and high at the panel's DPI.
fn check_targets(h: &Harness<'_, BoothUi>, name: &str) {
    let min_points = MIN_TARGET_MM * PANEL_DPI / 25.4 - 0.5;
    let mut n = 0;
    for node in h.query_all_by_role(Role::Button) {
        let r = node.rect();
        // The whole-screen start area counts too: it is the biggest target of all.
        assert!(
            r.width() >= min_points && r.height() >= min_points,
            "{name}: a button of {:.0}x{:.0} points is under {MIN_TARGET_MM} mm ({min_points:.0} points): {node:?}",
            r.width(),
            r.height()
        );
        n += 1;
    }
    let expects_buttons =
        !matches!(name, "one_moment" | "capture" | "processing" | "export" | "error_camera_lost" | "countdown");
    if expects_buttons {
        assert!(n > 0, "{name}: no buttons found");
    }
}

fn options() -> SnapshotOptions {
    // A little slack for the software rasterizer's edge pixels; a changed screen changes far more than this.
    SnapshotOptions::new().threshold(1.0).max_failed_pixels(40)
}

fn run_all(size: (f32, f32), suffix: &str) {
    let mut results = SnapshotResults::new();
    let mut all = screens();
    if suffix == "portrait" {
        for name in ["consent", "preview", "error_no_stick"] {
            let mut s = all.iter().find(|s| s.name == name).map(|s| Screen {
                name: match name {
                    "consent" => "consent_de",
                    "preview" => "preview_de",
                    _ => "error_no_stick_de",
                },
                session: s.session,
                state: s.state.clone(),
                frame: s.frame,
                overlay: s.overlay.clone(),
                idle: s.idle,
                lang: Lang::De,
            });
            all.push(s.take().unwrap());
        }
    }
    for s in &all {
        let mut h = harness(size, booth(s));
        h.run_steps(2);
        check_targets(&h, s.name);
        results.add(h.try_snapshot_options(format!("{}_{suffix}", s.name), &options()));
    }
    results.unwrap();
}

#[test]
fn every_screen_portrait() {
    run_all(PORTRAIT, "portrait");
}

#[test]
fn every_screen_landscape() {
    run_all(LANDSCAPE, "landscape");
}

/// The buttons send what they say, and delete asks first.
#[test]
fn buttons_send_their_commands() {
    let press = |state: State, label: &str| -> Vec<Command> {
        let s = screen("x", Some(state));
        let mut h = clicking(PORTRAIT, booth(&s));
        h.run_steps(1);
        h.get_by_label(label).click();
        h.run_steps(2);
        h.state().sent.clone()
    };
    assert_eq!(press(State::Attract, "Tap anywhere to start"), vec![Command::Start]);
    assert_eq!(press(State::Consent, "I agree — let's go"), vec![Command::Consent]);
    assert_eq!(press(State::Consent, "No, thanks"), vec![Command::Decline]);
    let live = State::LivePreview { guide: Some(guide(true, true, true, Distance::Good)) };
    assert_eq!(press(live.clone(), "Take my photo"), vec![Command::Capture]);
    assert_eq!(press(live, "Cancel"), vec![], "cancel asks before deleting");
    let preview = State::Preview { glb_bytes: 1 };
    assert_eq!(press(preview.clone(), "Save to my USB stick"), vec![Command::Export]);
    assert_eq!(press(preview.clone(), "Take a new photo"), vec![Command::Retake]);
    assert_eq!(press(preview.clone(), "Delete"), vec![]);
    let stick = State::Error { cause: ErrorCause::NoStick, message: String::new() };
    assert_eq!(press(stick, "Try again"), vec![Command::Export]);
    let failed = State::Error { cause: ErrorCause::ReconstructionFailed, message: String::new() };
    assert_eq!(press(failed.clone(), "Take a new photo"), vec![Command::Retake]);
    assert_eq!(press(failed, "Finish"), vec![Command::Delete]);
    let done = State::Done { file: "f.glb".into(), safe_to_remove: true };
    assert_eq!(press(done, "Finish"), vec![Command::Dismiss]);

    // Delete, then confirm: one Delete.
    let s = screen("x", Some(preview));
    let mut h = clicking(LANDSCAPE, booth(&s));
    h.run_steps(1);
    h.get_by_label("Delete").click();
    h.run_steps(2);
    assert_eq!(h.state().overlay, Some(Overlay::ConfirmDelete));
    h.get_by_label("Yes, delete").click();
    h.run_steps(2);
    assert_eq!(h.state().sent, vec![Command::Delete]);
    assert_eq!(h.state().overlay, None);

    // The language button switches every text.
    let s = screen("x", Some(State::Consent));
    let mut h = clicking(PORTRAIT, booth(&s));
    h.run_steps(1);
    h.get_by_label("Deutsch").click();
    h.run_steps(2);
    h.get_by_label("Einverstanden — los geht's").click();
    h.run_steps(2);
    assert_eq!(h.state().sent, vec![Command::Consent]);
}

/// Nobody touches the screen: a warning, then the visit is deleted; a touch in between keeps it.
#[test]
fn idle_timeout_goes_back_to_attract() {
    let s = screen("x", Some(State::Preview { glb_bytes: 1 }));
    let mut b = booth(&s);
    b.frozen_time = None;
    b.cfg.idle_timeout = std::time::Duration::from_secs(4);
    b.cfg.idle_warning = std::time::Duration::from_secs(2);
    // kittest's clock advances 0.25 s per step.
    let mut h = clicking(PORTRAIT, b);
    h.run_steps(10);
    assert!(h.query_by_label("I'm still here").is_some(), "the warning shows after 2.5 s");
    assert!(h.state().sent.is_empty());
    h.get_by_label("I'm still here").click();
    h.run_steps(4);
    assert!(h.query_by_label("I'm still here").is_none(), "a touch hides the warning");
    assert!(h.state().sent.is_empty());
    h.run_steps(20);
    assert_eq!(h.state().sent, vec![Command::Delete], "5 s untouched: the visit is deleted");
}

/// A guest touching a screen that waits for them tells the daemon so (at most every 5 s), without it counting as
/// a command; screens the guest does not wait on send none.
#[test]
fn touches_keep_the_visit_alive_at_the_daemon() {
    let touches = |state: State| -> (u32, Vec<Command>) {
        let s = screen("x", Some(state));
        let mut b = booth(&s);
        b.frozen_time = None;
        let mut h = clicking(PORTRAIT, b);
        h.run_steps(1);
        // kittest's clock: 0.25 s a step. A tap every 0.5 s for 12 s.
        for _ in 0..24 {
            let at = egui::pos2(540.0, 700.0);
            h.event(egui::Event::PointerMoved(at));
            for pressed in [true, false] {
                h.event(egui::Event::PointerButton {
                    pos: at,
                    button: egui::PointerButton::Primary,
                    pressed,
                    modifiers: Default::default(),
                });
                h.run_steps(1);
            }
        }
        (h.state().keep_alives, h.state().sent.clone())
    };
    let (n, sent) = touches(State::Preview { glb_bytes: 1 });
    assert!((3..=4).contains(&n), "{n} keep-alives in 12 s of touches");
    assert!(!sent.contains(&Command::KeepAlive), "keep-alives are not the guest's commands: {sent:?}");
    assert_eq!(touches(State::Processing { stage: ProcessingStage::Texture, progress: 0.8, eta_ms: 3000 }).0, 0);
}

/// The hidden operator page: a long press on the corner, then the PIN.
#[test]
fn operator_page_needs_the_long_press_and_the_pin() {
    let s = screen("x", Some(State::Attract));
    let mut b = booth(&s);
    b.frozen_time = None;
    let mut h = clicking(PORTRAIT, b);
    h.run_steps(1);
    let corner = egui::pos2(20.0, 20.0);
    h.event(egui::Event::PointerMoved(corner));
    h.event(egui::Event::PointerButton {
        pos: corner,
        button: egui::PointerButton::Primary,
        pressed: true,
        modifiers: Default::default(),
    });
    h.run_steps(4);
    assert_eq!(h.state().overlay, None, "1 s is not long enough");
    h.run_steps(10);
    assert!(matches!(h.state().overlay, Some(Overlay::Operator { unlocked: false, .. })), "3 s opens the PIN pad");
    h.event(egui::Event::PointerButton {
        pos: corner,
        button: egui::PointerButton::Primary,
        pressed: false,
        modifiers: Default::default(),
    });
    h.run_steps(1);
    for d in ["1", "1", "1", "1"] {
        h.get_by_label(d).click();
        h.run_steps(1);
    }
    assert!(matches!(h.state().overlay, Some(Overlay::Operator { unlocked: false, wrong: true, .. })));
    for d in ["2", "4", "6", "8"] {
        h.get_by_label(d).click();
        h.run_steps(1);
    }
    assert!(matches!(h.state().overlay, Some(Overlay::Operator { unlocked: true, .. })), "the right PIN");
    h.run_steps(1);
    h.get_by_label("Wipe spool").click();
    h.run_steps(1);
    assert_eq!(h.state().sent, vec![Command::WipeSpool]);
    // Stop and power off ask for a second tap.
    h.get_by_label("Power off").click();
    h.run_steps(2);
    assert_eq!(h.state().sent, vec![Command::WipeSpool], "one tap sends nothing");
    h.get_by_label("Tap again to confirm").click();
    h.run_steps(1);
    assert_eq!(h.state().sent, vec![Command::WipeSpool, Command::Shutdown { power_off: true }]);
    // The guest's start area was not triggered by any of it.
    assert!(!h.state().sent.contains(&Command::Start));
}
