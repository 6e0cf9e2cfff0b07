//! Shared by the kiosk tests: a stand-in booth and pipeline (fast, so kill points and faults can be replayed
//! many times), a daemon in a child process (the test binary run again), and the invariant checker.
#![allow(dead_code)]

use glam::Affine3A;
use lifelike_appliance::kiosk::api::{Body, Distance, PoseGuide, ProcessingStage, State};
use lifelike_appliance::kiosk::config::Config;
use lifelike_appliance::kiosk::export::sha256_hex;
use lifelike_appliance::kiosk::guest::Client;
use lifelike_appliance::kiosk::journal::{ExportState, Journal};
use lifelike_appliance::kiosk::pipeline::{AvatarFile, Booth, Capture, Pipeline, StageProgress};
use lifelike_appliance::kiosk::{Faults, KioskOptions, export_name, serve};
use lifelike_core::export::Format;
use lifelike_core::frame::{Frame, FrameSource, Intrinsics};
use lifelike_core::pipeline::AvatarKind;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub const GLB_BYTES: usize = 3 << 20;

pub struct FakeBooth {
    visit: u64,
}

impl FakeBooth {
    pub fn new() -> FakeBooth {
        FakeBooth { visit: 0 }
    }
}

impl FrameSource for FakeBooth {
    fn describe(&self) -> String {
        "stand-in booth".into()
    }
    fn grab(&mut self) -> lifelike_core::Result<Frame> {
        let v = self.visit as u8;
        Ok(Frame {
            timestamp_us: 0,
            rgb: image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([x as u8 ^ v, y as u8, v])),
            depth: None,
            intrinsics: Intrinsics { width: 64, height: 48, fx: 50.0, fy: 50.0, cx: 32.0, cy: 24.0 },
        })
    }
    fn clean_plate(&mut self) -> lifelike_core::Result<Frame> {
        self.grab()
    }
}

impl Booth for FakeBooth {
    fn source(&mut self) -> &mut dyn FrameSource {
        self
    }
    fn calibration(&self) -> Affine3A {
        Affine3A::IDENTITY
    }
    fn next_guest(&mut self, visit: u64) {
        self.visit = visit;
    }
}

/// A pipeline whose "avatar" is a few MB derived from the photo; `reconstruct-slow` in the faults folder makes
/// it take 3 s. `vrm` (the config's `export.format = "both"`): a second file, 1 MB larger than the first (so a
/// file-size limit between the two sizes fails the second write only).
pub struct FakePipeline {
    pub faults: Option<PathBuf>,
    pub vrm: bool,
}

impl Pipeline for FakePipeline {
    fn pose_guide(&mut self, _frame: &Frame) -> Result<PoseGuide, String> {
        Ok(PoseGuide {
            person_found: true,
            feet_in_frame: true,
            arms_in_a_pose: true,
            distance: Distance::Good,
            skeleton: None,
        })
    }
    fn reconstruct(&mut self, capture: &Capture, progress: StageProgress) -> Result<AvatarFile, String> {
        progress(ProcessingStage::BodyFit, 0.1);
        if self.faults.as_ref().is_some_and(|d| d.join("reconstruct-slow").exists()) {
            std::thread::sleep(Duration::from_secs(3));
        }
        let seed = capture.photo.rgb.as_raw()[2] as u64 + 1;
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        progress(ProcessingStage::Encode, 0.9);
        let mut bytes = |n: usize| -> Vec<u8> {
            (0..n)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect()
        };
        let glb = bytes(GLB_BYTES);
        let vrm = self.vrm.then(|| bytes(GLB_BYTES + (1 << 20)));
        Ok(AvatarFile {
            glb,
            vrm,
            kind: AvatarKind::BodyPrior { reason: "stand-in pipeline".into() },
            guidance: None,
            backend: None,
        })
    }
}

/// Runs the daemon here when this process is the child a test started (see [`spawn_daemon`]); returns otherwise.
pub fn child_main() {
    let Some(config) = std::env::var_os("KIOSK_CHILD_CONFIG") else { return };
    let config = Config::load(Path::new(&config)).expect("child config");
    let guests = std::env::var("KIOSK_CHILD_GUESTS").ok().and_then(|g| g.parse().ok());
    let faults_dir = std::env::var_os("LIFELIKE_KIOSK_FAULTS").map(PathBuf::from);
    let vrm = config.export_format == Format::Both;
    let options = KioskOptions { config, auto_guests: guests, summary: None, controller: None };
    let parts = Box::new(move || {
        Ok((
            Box::new(FakeBooth { visit: 0 }) as Box<dyn Booth>,
            Box::new(FakePipeline { faults: faults_dir, vrm }) as Box<dyn Pipeline>,
        ))
    });
    let faults = Arc::new(Faults::from_env());
    let result = serve(options, parts, faults.clone(), false);
    let dir = Path::new(&std::env::var_os("KIOSK_CHILD_CONFIG").unwrap()).parent().unwrap().to_path_buf();
    std::fs::write(dir.join("steps"), faults.steps().to_string()).unwrap();
    let code = match result {
        Ok(_) => 0,
        Err(e) => {
            eprintln!("child daemon: {e}");
            1
        }
    };
    std::process::exit(code);
}

/// A scratch booth folder with a config of short timeouts (`walk_away` seconds for the guest-facing states).
pub fn booth_dir(name: &str, walk_away: f64) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lifelike-kiosk-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for d in ["stick", "faults"] {
        std::fs::create_dir_all(dir.join(d)).unwrap();
    }
    let config = format!(
        "[timeouts]\nconsent = {walk_away}\nlive_preview = {walk_away}\ncountdown_seconds = 2\ncountdown_step = 0.02\n\
         capture = 5.0\nprocessing = {processing}\npreview = {walk_away}\nexport = 10.0\ndone = {walk_away}\nerror = {walk_away}\n\
         housekeeping = 0.1\n\n[spool]\npath = \"spool\"\n\n[journal]\npath = \"journal.sqlite\"\n\n\
         [usb]\nfolder = \"stick\"\n\n[api]\nsocket = \"kiosk.sock\"\n",
        processing = if walk_away < 5.0 { 1.0 } else { 30.0 },
    );
    std::fs::write(dir.join("kiosk.toml"), config).unwrap();
    dir
}

pub fn spawn_daemon(dir: &Path, test_name: &str, guests: Option<u64>, kill_at: Option<u64>) -> Child {
    let _ = std::fs::remove_file(dir.join("kiosk.sock"));
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args(["--exact", test_name, "--nocapture", "--test-threads", "1"])
        .env("KIOSK_CHILD_CONFIG", dir.join("kiosk.toml"))
        .env("LIFELIKE_KIOSK_FAULTS", dir.join("faults"))
        .stdout(std::process::Stdio::null());
    if let Some(g) = guests {
        c.env("KIOSK_CHILD_GUESTS", g.to_string());
    }
    if let Some(k) = kill_at {
        c.env("LIFELIKE_KIOSK_KILL_AT", k.to_string());
    }
    c.spawn().unwrap()
}

/// Connects once the daemon listens.
pub fn connect(dir: &Path) -> Client {
    let t = Instant::now();
    loop {
        if let Ok(c) = Client::connect(&dir.join("kiosk.sock")) {
            return c;
        }
        assert!(t.elapsed() < Duration::from_secs(30), "the daemon did not start listening");
        std::thread::sleep(Duration::from_millis(10));
    }
}

pub fn kill9(child: &mut Child) {
    // SAFETY: signalling our own child by its id.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    let _ = child.wait();
}

/// Waits for a pause point to be reached (the daemon answers `paused-POINT`).
pub fn wait_paused(dir: &Path, point: &str) {
    let t = Instant::now();
    while !dir.join("faults").join(format!("paused-{point}")).exists() {
        assert!(t.elapsed() < Duration::from_secs(30), "pause {point} not reached");
        std::thread::sleep(Duration::from_millis(5));
    }
}

pub const WAIT: Duration = Duration::from_secs(30);

/// What the guest was told and what journal, stick and spool say must agree; returns the session left open (an
/// avatar offered again), if any. `told_done` are sessions the guest saw reach `done`.
pub fn check_agreement(dir: &Path, told_done: &[u64]) -> Option<u64> {
    let journal = Journal::open(&dir.join("journal.sqlite")).unwrap();
    let sessions = journal.all_sessions().unwrap();
    let open: Vec<_> = sessions.iter().filter(|s| s.outcome.is_none()).collect();
    assert!(open.len() <= 1, "more than one open session: {open:?}");
    let stick: Vec<String> = std::fs::read_dir(dir.join("stick"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into())
        .collect();
    for name in &stick {
        assert!(!name.starts_with('.'), "a temporary on the stick: {name}");
    }
    let (mut exported, mut files) = (0, 0);
    for s in &sessions {
        // The default `export.file_name`; the GLB, and the VRM beside it with format both.
        let on_stick = [Format::Glb, Format::Vrm]
            .iter()
            .any(|&f| stick.contains(&export_name("lifelike-avatar-{session}", s.id, f)));
        if s.outcome.as_deref() == Some("exported") {
            exported += 1;
            let ExportState::Done { file, sha256 } = &s.export else { panic!("exported without a done export: {s:?}") };
            let bytes = std::fs::read(dir.join("stick").join(file)).expect("an exported file is on the stick");
            assert_eq!(&sha256_hex(&bytes), sha256, "the stick's file is the journal's");
            assert_eq!(s.glb_sha256.as_ref(), Some(sha256));
            files += 1;
            if let Some(vrm) = &s.export_vrm_file {
                let bytes = std::fs::read(dir.join("stick").join(vrm)).expect("the exported VRM is on the stick");
                assert_eq!(Some(sha256_hex(&bytes)), s.vrm_sha256, "the stick's VRM is the journal's");
                files += 1;
            }
        } else {
            assert!(!on_stick, "session {} is not exported but has a file on the stick", s.id);
            assert!(!told_done.contains(&s.id), "session {} was told done but the journal says {:?}", s.id, s.outcome);
        }
    }
    assert_eq!(stick.len(), files, "the files of each export, none repeated: {stick:?}");
    assert_eq!(journal.counter("exports").unwrap() as usize, exported, "the exports counter");
    let spool: Vec<String> = std::fs::read_dir(dir.join("spool"))
        .map(|d| d.map(|e| e.unwrap().file_name().to_string_lossy().into()).collect())
        .unwrap_or_default();
    let open_id = open.first().map(|s| s.id);
    for name in &spool {
        assert_eq!(
            Some(name.as_str()),
            open_id.map(|i| i.to_string()).as_deref(),
            "spool holds {name} with no open visit"
        );
    }
    if let Some(s) = open.first() {
        let glb =
            std::fs::read(dir.join("spool").join(s.id.to_string()).join("avatar.glb")).expect("the offered avatar");
        assert_eq!(Some(sha256_hex(&glb)), s.glb_sha256, "the offered avatar is intact");
        if s.vrm_sha256.is_some() {
            let vrm = std::fs::read(dir.join("spool").join(s.id.to_string()).join("avatar.vrm")).expect("its VRM");
            assert_eq!(Some(sha256_hex(&vrm)), s.vrm_sha256, "the offered VRM is intact");
        }
    }
    open_id
}

/// Reads state messages until `want`, remembering which sessions the guest saw reach done.
pub fn until(c: &mut Client, told_done: &mut Vec<u64>, want: impl Fn(&State) -> bool) -> (Option<u64>, State) {
    let deadline = Instant::now() + WAIT;
    loop {
        let m = c.next(deadline.saturating_duration_since(Instant::now())).expect("a state message in time");
        if let Body::State { session, state, .. } = m.body {
            if let State::Done { .. } = state {
                told_done.extend(session);
            }
            if want(&state) {
                return (session, state);
            }
        }
    }
}
