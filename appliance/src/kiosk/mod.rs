//! The kiosk daemon (`lifelike kiosk`): a guest's whole visit as the state machine of [`machine`], journaled in
//! SQLite ([`journal`]) before anyone is told, photos in a purged [`spool`], the avatar exported to a stick
//! ([`export`]), configured by one TOML file ([`config`]), and driven through a local Unix-socket API ([`api`],
//! [`server`]) by the UI or the automatic guest ([`guest`]).
//!
//! Threads: the main loop owns the state, the journal, the spool and the button controller ([`buttons`], polled
//! between inputs); one worker owns the camera and the reconstruction (it may block for seconds); the server has a
//! reader and a writer per client.

/// The local API, a crate of its own (`api/`) so front ends link it without the daemon.
pub use lifelike_api as api;
pub mod buttons;
pub mod cli;
pub mod config;
pub mod export;
pub mod gltf_validator;
pub mod guest;
pub mod journal;
pub mod machine;
pub mod pipeline;
pub mod server;
pub mod spool;

use crate::controller::sim::SimulatedController;
use crate::storage::write_atomically;
use api::{Body, Command, ErrorCause, Health, LoggedError, Message, OperatorStatus, Part, ProcessingStage, State};
use buttons::Buttons;
use config::Config;
use export::sha256_hex;
use journal::{ExportState, FileRow, Journal};
use lifelike_core::export::Format;
use lifelike_core::pipeline::AvatarKind;
use machine::{Effect, Event, Outcome, in_session, timeout, transition};
use pipeline::{Booth, Capture, Pipeline, StageProgress};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, SyncSender, TrySendError};
use std::time::{Duration, Instant};

/// Test hooks, off unless `LIFELIKE_KIOSK_FAULTS` names a folder: files there make the camera fail
/// (`camera-off`), the reconstruction fail (`reconstruct-fail`) or the daemon wait at a point (`pause-POINT`,
/// answered by `paused-POINT` until the pause file is removed). `LIFELIKE_KIOSK_KILL_AT=N` aborts the process at
/// its N-th durable step (journal commit or file write), as `kill -9` would.
#[derive(Default)]
pub struct Faults {
    dir: Option<PathBuf>,
    kill_at: Option<u64>,
    steps: AtomicU64,
}

impl Faults {
    pub fn from_env() -> Faults {
        Faults {
            dir: std::env::var_os("LIFELIKE_KIOSK_FAULTS").map(PathBuf::from),
            kill_at: std::env::var("LIFELIKE_KIOSK_KILL_AT").ok().and_then(|s| s.parse().ok()),
            steps: AtomicU64::new(0),
        }
    }

    fn flag(&self, name: &str) -> bool {
        self.dir.as_ref().is_some_and(|d| d.join(name).exists())
    }

    pub fn pause(&self, point: &str) {
        let Some(dir) = &self.dir else { return };
        let gate = dir.join(format!("pause-{point}"));
        if !gate.exists() {
            return;
        }
        let answer = dir.join(format!("paused-{point}"));
        let _ = std::fs::write(&answer, b"");
        while gate.exists() {
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = std::fs::remove_file(answer);
    }

    /// A durable step is about to happen (or just happened); the kill-point tests die here.
    pub fn step(&self) {
        let n = self.steps.fetch_add(1, Ordering::SeqCst) + 1;
        if self.kill_at == Some(n) {
            std::process::abort();
        }
    }

    pub fn steps(&self) -> u64 {
        self.steps.load(Ordering::SeqCst)
    }
}

/// Everything that reaches the main loop.
pub enum Input {
    Connected {
        client: u64,
        tx: SyncSender<Option<String>>,
    },
    Disconnected {
        client: u64,
    },
    /// A malformed line: the daemon answers with one protocol error and ends the client's connection. It goes
    /// through the daemon so the error is the client's last line, after anything the daemon already queued.
    Rejected {
        client: u64,
        reason: String,
    },
    Command {
        client: u64,
        id: u64,
        command: Command,
    },
    /// A worker result for a session (dropped when that session is no longer the current one).
    Worker {
        session: u64,
        result: WorkerResult,
    },
    Shutdown,
}

pub enum WorkerResult {
    Event(Event),
    Frame {
        width: u32,
        height: u32,
        jpeg: Vec<u8>,
    },
    Files(Vec<FileRow>),
    /// The avatar in the spool; `vrm`: the VRM beside it (sha256, bytes) with `export.format = "both"`.
    Glb {
        sha256: String,
        bytes: u64,
        vrm: Option<(String, u64)>,
        kind: AvatarKind,
        stage_ms: Vec<(String, f64)>,
        backend: Option<String>,
        guidance: Option<String>,
    },
    /// Every file of the export on the stick, read back and flushed: (path, sha256, bytes).
    StickFiles(Vec<(String, String, u64)>),
}

enum Job {
    NewGuest(u64),
    Preview(u64),
    StopPreview,
    Capture {
        session: u64,
        dir: PathBuf,
    },
    Reconstruct {
        session: u64,
        dir: PathBuf,
    },
    /// The files to put on the stick: (spool path, name on the stick, sha256); the first is the one the guest is
    /// told of.
    Export {
        session: u64,
        files: Vec<(PathBuf, String, String)>,
    },
    ProbeCamera,
}

/// The file name of a session's avatar on the stick: `export.file_name` with the session's number, six digits,
/// for `{session}`, then the format's extension.
pub fn export_name(pattern: &str, session: u64, format: Format) -> String {
    let extension = if format == Format::Vrm { "vrm" } else { "glb" };
    format!("{}.{extension}", pattern.replace("{session}", &format!("{session:06}")))
}

pub const GLB_NAME: &str = "avatar.glb";
/// The VRM beside the GLB in the spool (`export.format = "both"`).
pub const VRM_NAME: &str = "avatar.vrm";

pub type Parts = (Box<dyn Booth>, Box<dyn Pipeline>);
pub type PartsFactory = Box<dyn FnOnce() -> Result<Parts, String> + Send>;

pub struct Kiosk {
    config: Config,
    journal: Journal,
    spool: spool::Spool,
    faults: Arc<Faults>,
    state: State,
    entered: Instant,
    session: Option<u64>,
    /// The visit that just ended, named in the `done` message.
    closed: Option<u64>,
    glb_bytes: u64,
    jobs: Sender<Job>,
    inputs: Receiver<Input>,
    input_tx: Sender<Input>,
    clients: Vec<(u64, SyncSender<Option<String>>)>,
    started: Instant,
    progress_bar: Option<indicatif::ProgressBar>,
    stage_started: Instant,
    /// Mean reconstruction time so far, for the ETA.
    mean_processing_ms: f64,
    processed: u64,
    /// The button-and-light controller, when the config names one.
    buttons: Option<Buttons>,
    /// Which avatar the current (or last) visit got, for the operator's status.
    last_avatar: Option<AvatarKind>,
    /// systemd's watchdog (`WatchdogSec=`): the ping interval (half the timeout) and the last ping.
    watchdog: Option<(Duration, Instant)>,
    /// The avatar file last sent over the API, so its chunks are read once.
    avatar_cache: Option<(PathBuf, Arc<Vec<u8>>)>,
    /// The camera as the worker last reported it: working, and when the last frame came.
    camera_ok: bool,
    last_frame: Option<Instant>,
    /// Where the last geometry stage ran.
    backend: Option<String>,
    /// The newest errors first, for the operator.
    errors: VecDeque<LoggedError>,
    /// The operator asked the daemon to stop (true: and power off).
    stopping: Option<bool>,
    /// The last avatar's text guidance (prompt, SDS steps), with a diffusion bundle.
    last_guidance: Option<String>,
}

fn log(message: &str) {
    eprintln!("lifelike kiosk: {message}");
}

impl Kiosk {
    /// Opens the journal and spool, recovers from an earlier stop, and starts the worker.
    /// `sim`: the simulated controller to use when the config says `controller.kind = "simulated"`.
    pub fn new(
        config: Config,
        parts: PartsFactory,
        faults: Arc<Faults>,
        sim: Option<SimulatedController>,
    ) -> Result<Kiosk, String> {
        let journal = Journal::open(&config.journal)?;
        let spool = spool::Spool::open(&config.spool)?;
        let (input_tx, inputs) = std::sync::mpsc::channel();
        let (jobs, job_rx) = std::sync::mpsc::channel();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let worker_inputs = input_tx.clone();
        let worker_faults = faults.clone();
        let usb = (config.usb_folder.clone(), config.unmount);
        std::thread::Builder::new()
            .name("kiosk-worker".into())
            .spawn(move || match parts() {
                Ok((booth, pipeline)) => {
                    let _ = ready_tx.send(Ok(()));
                    worker(booth, pipeline, job_rx, worker_inputs, worker_faults, usb);
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            })
            .map_err(|e| format!("cannot start the worker: {e}"))?;
        ready_rx.recv().map_err(|_| "the worker stopped while starting".to_string())??;
        let buttons = Buttons::from_config(config.controller, config.controller_poll, sim);
        let mut kiosk = Kiosk {
            config,
            journal,
            spool,
            faults,
            state: State::Attract,
            entered: Instant::now(),
            session: None,
            closed: None,
            glb_bytes: 0,
            jobs,
            inputs,
            input_tx,
            clients: Vec::new(),
            started: Instant::now(),
            progress_bar: None,
            stage_started: Instant::now(),
            mean_processing_ms: 0.0,
            processed: 0,
            buttons,
            last_avatar: None,
            watchdog: sd_notify::watchdog_enabled().map(|timeout| (timeout / 2, Instant::now())),
            avatar_cache: None,
            camera_ok: true,
            last_frame: None,
            backend: None,
            errors: VecDeque::new(),
            stopping: None,
            last_guidance: None,
        };
        kiosk.recover()?;
        let state = kiosk.state.clone();
        if let Some(b) = &mut kiosk.buttons {
            b.show(&state);
        }
        Ok(kiosk)
    }

    pub fn sender(&self) -> Sender<Input> {
        self.input_tx.clone()
    }

    pub fn state(&self) -> &State {
        &self.state
    }

    pub fn journal(&self) -> &Journal {
        &self.journal
    }

    pub fn show_progress_bar(&mut self) {
        let bar = indicatif::ProgressBar::new(1000);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {msg:24} [{bar:30}] {percent:>3}%")
                .expect("a valid template"),
        );
        self.progress_bar = Some(bar);
    }

    /// After a stop at any moment: every open session is finished or offered again, the stick holds no
    /// temporaries, the spool holds nothing the journal does not know.
    fn recover(&mut self) -> Result<(), String> {
        let stick = export::find_stick(self.config.usb_folder.as_deref()).ok();
        if let Some(s) = &stick {
            let n = export::remove_partials(&s.folder);
            if n > 0 {
                log(&format!("removed {n} unfinished temporaries from the stick"));
            }
        }
        let open = self.journal.open_sessions()?;
        let mut resume = None;
        for (k, s) in open.iter().enumerate() {
            // Every file the export set out to write, with its hash (a VRM beside the GLB with format both).
            let mut started = match &s.export {
                ExportState::Started { file, sha256 } | ExportState::Done { file, sha256 } => vec![(file, sha256)],
                ExportState::None => Vec::new(),
            };
            if let (false, Some(file), Some(sha)) = (started.is_empty(), &s.export_vrm_file, &s.vrm_sha256) {
                started.push((file, sha));
            }
            // A completed write is kept and counted once, whether or not the daemon lived to journal it; it is
            // complete only with every file of it on the stick.
            if let (false, Some(stick)) = (started.is_empty(), &stick) {
                let intact: Vec<bool> = started
                    .iter()
                    .map(|(file, sha)| std::fs::read(stick.folder.join(file)).is_ok_and(|b| &sha256_hex(&b) == *sha))
                    .collect();
                if intact.iter().all(|&i| i) {
                    let _ = export::flush(&stick.folder);
                    let files: Vec<(String, String, u64)> = started
                        .iter()
                        .map(|(file, sha)| {
                            let path = stick.folder.join(file);
                            let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
                            (path.to_string_lossy().into_owned(), sha.to_string(), bytes)
                        })
                        .collect();
                    self.faults.step();
                    self.journal.export_done(s.id, &files)?;
                    self.close(s.id, Outcome::Exported)?;
                    continue;
                }
                // Half a pair (the daemon died between the two files): ours by name and hash, and not promised
                // to anyone, so it goes; the export starts again from the spool.
                for ((file, _), _) in started.iter().zip(&intact).filter(|(_, i)| **i) {
                    let _ = std::fs::remove_file(stick.folder.join(file));
                    log(&format!("removed {file}, half of an unfinished export, from the stick"));
                }
            }
            let intact = |name: &str, sha: &Option<String>| {
                let path = self.spool.dir(s.id).join(name);
                sha.as_ref().is_some_and(|sha| std::fs::read(&path).is_ok_and(|b| &sha256_hex(&b) == sha))
            };
            let spooled =
                intact(GLB_NAME, &s.glb_sha256) && (s.vrm_sha256.is_none() || intact(VRM_NAME, &s.vrm_sha256));
            if spooled && k == open.len() - 1 {
                resume = Some((s.id, s.glb_bytes.unwrap_or(0)));
            } else {
                self.close(s.id, Outcome::Interrupted)?;
            }
        }
        let keep: Vec<u64> = resume.iter().map(|r| r.0).collect();
        for s in self.spool.purge(&keep, self.config.retention) {
            let _ = self.journal.files_removed(s, "spool");
        }
        if let Some((id, bytes)) = resume {
            // The avatar is intact in the spool: offer it again (export, retake or delete; walk-away as usual).
            self.session = Some(id);
            self.glb_bytes = bytes;
            let next = State::Preview { glb_bytes: bytes };
            self.faults.step();
            self.journal.transition(Some(id), "restart", "recovered", next.name())?;
            self.state = next;
            log(&format!("restarted: visit {id} is offered again"));
        }
        Ok(())
    }

    fn close(&mut self, session: u64, outcome: Outcome) -> Result<(), String> {
        self.faults.step();
        self.journal.close_session(session, outcome.name())?;
        if self.config.retention.is_zero() || outcome != Outcome::Exported {
            self.faults.step();
            self.spool.remove(session)?;
            self.journal.files_removed(session, "spool")?;
        }
        Ok(())
    }

    fn timeout_left(&self) -> Duration {
        timeout(&self.state, &self.config.timeouts).saturating_sub(self.entered.elapsed())
    }

    fn state_message(&self) -> String {
        let time_left_ms = Some(self.timeout_left().as_millis() as u64);
        Message::new(Body::State { session: self.visit(), state: self.state.clone(), time_left_ms }).to_line()
    }

    /// The visit the current state is about (Done's visit is already closed).
    fn visit(&self) -> Option<u64> {
        if matches!(self.state, State::Done { .. }) { self.closed } else { self.session }
    }

    /// An error for the operator's status (and the log).
    fn note_error(&mut self, message: String) {
        let at_s = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        self.errors.push_front(LoggedError { at_s, session: self.visit(), message });
        self.errors.truncate(api::LAST_ERRORS);
    }

    fn broadcast(&mut self, line: String) {
        // A client that cannot keep up is dropped rather than allowed to hold anyone else up.
        self.clients.retain(|(_, tx)| {
            !matches!(tx.try_send(Some(line.clone())), Err(TrySendError::Full(_) | TrySendError::Disconnected(_)))
        });
    }

    fn reply(&mut self, client: u64, body: Body) {
        if let Some((_, tx)) = self.clients.iter().find(|c| c.0 == client) {
            let _ = tx.try_send(Some(Message::new(body).to_line()));
        }
    }

    /// Runs the machine on one event: effects, journal, then tell everyone. False: the event means nothing now.
    pub fn fire(&mut self, event: Event) -> Result<bool, String> {
        let Some(t) = transition(&self.state, &event, self.config.countdown_seconds) else { return Ok(false) };
        let mut next = t.next;
        if let State::Preview { glb_bytes } = &mut next
            && *glb_bytes == 0
        {
            *glb_bytes = self.glb_bytes;
        }
        let from = self.state.name();
        let changed = next.name() != from;
        // A new visit needs its journal row before its first transition.
        if t.effects.contains(&Effect::OpenSession) {
            self.faults.step();
            let id = self.journal.open_session()?;
            self.spool.create(id)?;
            self.session = Some(id);
            self.glb_bytes = 0;
            let _ = self.jobs.send(Job::NewGuest(id));
        }
        if changed {
            self.faults.step();
            self.journal.transition(self.session, from, &event_name(&event), next.name())?;
        }
        if changed || event == Event::Timeout {
            self.entered = Instant::now();
        }
        if matches!(next, State::Processing { .. }) && !matches!(self.state, State::Processing { .. }) {
            self.stage_started = Instant::now();
        }
        self.state = next;
        if let State::Error { message, .. } = &self.state
            && changed
        {
            let m = format!("{}: {message}", self.state.name());
            log(&m);
            self.note_error(m);
        }
        match &self.state {
            State::Error { cause: ErrorCause::CameraLost, .. } => self.camera_ok = false,
            State::Attract if from == "error_camera_lost" => self.camera_ok = true,
            _ => {}
        }
        for effect in t.effects {
            self.apply(effect)?;
        }
        if let Some(b) = &mut self.buttons {
            b.show(&self.state);
        }
        if let Some(bar) = &self.progress_bar {
            match &self.state {
                State::Processing { stage, progress, .. } => {
                    bar.set_message(stage.name());
                    bar.set_position((progress * 1000.0) as u64);
                }
                s => bar.set_message(s.name().to_string()),
            }
        }
        let line = self.state_message();
        self.broadcast(line);
        Ok(true)
    }

    fn apply(&mut self, effect: Effect) -> Result<(), String> {
        let session = self.session;
        match effect {
            Effect::OpenSession => {}
            Effect::StartPreview => {
                if let Some(s) = session {
                    let _ = self.jobs.send(Job::Preview(s));
                }
            }
            Effect::Capture => {
                let _ = self.jobs.send(Job::StopPreview);
                if let Some(s) = session {
                    let dir = self.spool.create(s)?;
                    let _ = self.jobs.send(Job::Capture { session: s, dir });
                }
            }
            Effect::Reconstruct => {
                if let Some(s) = session {
                    let _ = self.jobs.send(Job::Reconstruct { session: s, dir: self.spool.dir(s) });
                }
            }
            Effect::Export => {
                if let Some(s) = session {
                    let row = self.journal.session(s)?;
                    let sha = row.as_ref().and_then(|r| r.glb_sha256.clone()).unwrap_or_default();
                    let name = export_name(&self.config.file_name, s, self.config.export_format);
                    let mut files = vec![(self.spool.dir(s).join(GLB_NAME), name.clone(), sha.clone())];
                    // With format both, the VRM beside it (a visit spooled under another format has none).
                    let vrm = row.and_then(|r| r.vrm_sha256).filter(|_| self.config.export_format == Format::Both);
                    let vrm_name = vrm.as_ref().map(|_| export_name(&self.config.file_name, s, Format::Vrm));
                    if let (Some(vrm_sha), Some(vrm_name)) = (vrm, &vrm_name) {
                        files.push((self.spool.dir(s).join(VRM_NAME), vrm_name.clone(), vrm_sha));
                    }
                    // Journaled before the first byte reaches the stick, so a restart knows what to look for.
                    self.faults.step();
                    self.journal.export_started(s, &name, &sha, vrm_name.as_deref())?;
                    let _ = self.jobs.send(Job::Export { session: s, files });
                }
            }
            Effect::DiscardCapture => {
                let _ = self.jobs.send(Job::StopPreview);
                if let Some(s) = session {
                    self.faults.step();
                    self.spool.remove(s)?;
                    self.journal.files_removed(s, "spool")?;
                    self.spool.create(s)?;
                }
            }
            Effect::CountRetake => self.journal.bump("retakes", 1)?,
            Effect::CloseSession(outcome) => {
                let _ = self.jobs.send(Job::StopPreview);
                if let Some(s) = session {
                    self.close(s, outcome)?;
                }
                self.closed = session;
                self.session = None;
            }
            Effect::PurgeExpired => {
                let keep: Vec<u64> = self.session.into_iter().collect();
                for s in self.spool.purge(&keep, self.config.retention) {
                    self.journal.files_removed(s, "spool")?;
                }
            }
        }
        Ok(())
    }

    fn status(&self) -> Result<OperatorStatus, String> {
        let (spool_files, spool_bytes) = self.spool.usage();
        let stick = export::find_stick(self.config.usb_folder.as_deref())
            .ok()
            .map(|s| (s.folder.display().to_string(), export::free_bytes(&s.folder).unwrap_or(0)));
        Ok(OperatorStatus {
            state: self.state.clone(),
            session: self.session,
            guests: self.journal.counter("guests")?,
            exports: self.journal.counter("exports")?,
            failures: self.journal.counter("failures")?,
            retakes: self.journal.counter("retakes")?,
            walk_aways: self.journal.counter("walk_aways")?,
            clothed_avatars: self.journal.counter("clothed_avatars")?,
            body_prior_avatars: self.journal.counter("body_prior_avatars")?,
            avatar: self.last_avatar.as_ref().map(|k| match &self.last_guidance {
                Some(g) => format!("{k}; {g}"),
                None => k.to_string(),
            }),
            spool_files,
            spool_bytes,
            stick,
            uptime_s: self.started.elapsed().as_secs(),
            rss_kb: rss_kb(),
            open_fds: open_fds(),
            clients: self.clients.len() as u64,
            health: self.health(),
            last_errors: self.errors.iter().cloned().collect(),
        })
    }

    /// One row per part of the booth, from what the daemon has seen (it probes nothing here: the camera belongs
    /// to the worker, and a GPU is opened by the geometry stage).
    fn health(&self) -> Vec<Health> {
        let camera_kind = match self.config.camera {
            config::CameraSource::Sim => "simulated camera".to_string(),
            config::CameraSource::V4l2 => format!("V4L2 {}", self.config.real_camera.device.display()),
            config::CameraSource::DepthAi => "OAK-D through the DepthAI sidecar".to_string(),
        };
        let seen = match self.last_frame {
            Some(t) => format!("last frame {} s ago", t.elapsed().as_secs()),
            None => "no frame since the daemon started".into(),
        };
        let camera = if self.camera_ok {
            format!("{camera_kind}: {seen}")
        } else {
            let why = match &self.state {
                State::Error { cause: ErrorCause::CameraLost, message } => message.clone(),
                _ => "lost".into(),
            };
            format!("{camera_kind}: {why}")
        };
        let gpu = match (&self.backend, self.config.geometry().profile().is_some()) {
            (_, false) => (true, "geometry stage off in this profile".to_string()),
            (Some(b), true) if b.starts_with("cpu") => (true, format!("no GPU: the geometry stage ran on {b}")),
            (Some(b), true) => (true, b.clone()),
            (None, true) => (true, "not used yet (opened by the first reconstruction)".to_string()),
        };
        let free = export::free_bytes(&self.config.spool);
        let disk = match free {
            Ok(b) => (b >= MIN_FREE_DISK, format!("{} MB free for the spool and journal", b / 1_000_000)),
            Err(e) => (false, format!("cannot read the spool's free space: {e}")),
        };
        let stick = match export::find_stick(self.config.usb_folder.as_deref()) {
            Ok(s) => {
                let free = export::free_bytes(&s.folder).unwrap_or(0);
                (true, format!("{}: {} MB free", s.folder.display(), free / 1_000_000))
            }
            Err(e) => (false, e.message),
        };
        vec![
            Health { part: Part::Camera, ok: self.camera_ok, detail: camera },
            Health { part: Part::Gpu, ok: gpu.0, detail: gpu.1 },
            Health { part: Part::Disk, ok: disk.0, detail: disk.1 },
            Health { part: Part::Stick, ok: stick.0, detail: stick.1 },
        ]
    }

    /// The current visit's avatar file and its bytes: the spool's copy in preview, the stick's once done.
    fn avatar_file(&mut self) -> Result<(u64, Arc<Vec<u8>>), String> {
        let (session, path) = match (&self.state, self.visit()) {
            (State::Preview { .. }, Some(s)) => (s, self.spool.dir(s).join(GLB_NAME)),
            (State::Done { file, .. }, Some(s)) => {
                let stick = export::find_stick(self.config.usb_folder.as_deref()).map_err(|e| e.message)?;
                (s, stick.folder.join(file))
            }
            _ => return Err(format!("no avatar to send in state {}", self.state.name())),
        };
        if let Some((p, bytes)) = &self.avatar_cache
            && p == &path
        {
            return Ok((session, bytes.clone()));
        }
        let bytes = Arc::new(std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?);
        self.avatar_cache = Some((path, bytes.clone()));
        Ok((session, bytes))
    }

    fn command(&mut self, client: u64, id: u64, command: Command) -> Result<(), String> {
        let event = match command {
            Command::Status => {
                let status = self.status()?;
                self.reply(client, Body::Status { id, status });
                return Ok(());
            }
            Command::WipeSpool => {
                if in_session(&self.state) {
                    self.reply(client, Body::Rejected { id, reason: "a guest is in a visit".into() });
                } else {
                    for s in self.spool.purge(&[], Duration::ZERO) {
                        self.journal.files_removed(s, "spool")?;
                    }
                    self.reply(client, Body::Accepted { id });
                }
                return Ok(());
            }
            Command::KeepAlive => {
                if self.state.waits_for_guest() {
                    self.entered = Instant::now();
                    self.reply(client, Body::Accepted { id });
                    let line = self.state_message();
                    self.broadcast(line);
                } else {
                    let reason = format!("state {} does not wait for the guest", self.state.name());
                    self.reply(client, Body::Rejected { id, reason });
                }
                return Ok(());
            }
            Command::Avatar { offset } => {
                let body = match self.avatar_file() {
                    Ok((session, bytes)) if offset <= bytes.len() as u64 => {
                        let start = offset as usize;
                        let end = (start + api::AVATAR_CHUNK).min(bytes.len());
                        let data_base64 = api::base64(&bytes[start..end]);
                        Body::AvatarChunk { id, session, offset, total: bytes.len() as u64, data_base64 }
                    }
                    Ok((_, bytes)) => Body::Rejected {
                        id,
                        reason: format!("offset {offset} is past the file's {} bytes", bytes.len()),
                    },
                    Err(reason) => Body::Rejected { id, reason },
                };
                self.reply(client, body);
                return Ok(());
            }
            Command::Shutdown { power_off } => {
                if in_session(&self.state) {
                    self.reply(client, Body::Rejected { id, reason: "a guest is in a visit".into() });
                } else if power_off && self.config.power_off_command.is_empty() {
                    let reason = "no power_off_command in the config's [api] section".into();
                    self.reply(client, Body::Rejected { id, reason });
                } else {
                    log(if power_off { "the operator powers the booth off" } else { "the operator stops the daemon" });
                    self.stopping = Some(power_off);
                    self.reply(client, Body::Accepted { id });
                }
                return Ok(());
            }
            Command::Start => Event::Start,
            Command::Consent => Event::Consent,
            Command::Decline => Event::Decline,
            Command::Capture => Event::Capture,
            Command::Retake => Event::Retake,
            Command::Export => Event::Export,
            Command::Delete => Event::Delete,
            Command::Dismiss => Event::Dismiss,
        };
        let name = self.state.name();
        if self.fire(event)? {
            self.reply(client, Body::Accepted { id });
        } else {
            self.reply(client, Body::Rejected { id, reason: format!("not possible in state {name}") });
        }
        Ok(())
    }

    fn worker_result(&mut self, session: u64, result: WorkerResult) -> Result<(), String> {
        // The camera comes back outside any visit.
        let current = self.session == Some(session) || session == 0;
        if !current {
            return Ok(());
        }
        match result {
            WorkerResult::Event(Event::Reconstructed { glb_bytes }) => {
                let ms = self.stage_started.elapsed().as_secs_f64() * 1e3;
                self.processed += 1;
                self.mean_processing_ms += (ms - self.mean_processing_ms) / self.processed as f64;
                self.glb_bytes = glb_bytes;
                self.fire(Event::Reconstructed { glb_bytes })?;
            }
            WorkerResult::Event(Event::Progress { stage, progress, .. }) => {
                let elapsed = self.stage_started.elapsed().as_secs_f64() * 1e3;
                self.fire(Event::Progress {
                    stage,
                    progress,
                    eta_ms: eta_ms(elapsed, progress, self.mean_processing_ms),
                })?;
            }
            WorkerResult::Event(e @ (Event::CameraBack | Event::PoseGuide(_))) => {
                self.camera_ok = true;
                self.fire(e)?;
            }
            WorkerResult::Event(e) => {
                self.fire(e)?;
            }
            WorkerResult::Frame { width, height, jpeg } => {
                self.last_frame = Some(Instant::now());
                if matches!(self.state, State::LivePreview { .. }) {
                    let line =
                        Message::new(Body::PreviewFrame { width, height, jpeg_base64: api::base64(&jpeg) }).to_line();
                    self.broadcast(line);
                }
            }
            WorkerResult::Files(rows) => {
                for row in rows {
                    self.faults.step();
                    self.journal.record_file(&row)?;
                }
            }
            WorkerResult::Glb { sha256, bytes, vrm, kind, stage_ms, backend, guidance } => {
                self.faults.step();
                let vrm = vrm.as_ref().map(|(sha, bytes)| (sha.as_str(), *bytes));
                self.journal.set_glb(session, &sha256, bytes, vrm, &kind)?;
                if let AvatarKind::BodyPrior { reason } = &kind
                    && self.config.geometry().profile().is_some()
                {
                    let m = format!("visit {session}: body-prior avatar ({reason})");
                    log(&m);
                    self.note_error(m);
                }
                if backend.is_some() {
                    self.backend = backend;
                }
                if let Some(g) = &guidance {
                    log(&format!("visit {session}: {g}"));
                }
                self.last_guidance = guidance;
                self.last_avatar = Some(kind);
                for (stage, ms) in stage_ms {
                    self.journal.stage_time(session, &stage, ms)?;
                }
            }
            WorkerResult::StickFiles(files) => {
                // Read back and flushed: journal them before the guest hears "done".
                self.faults.step();
                self.journal.export_done(session, &files)?;
                self.faults.pause("export.journaled");
            }
        }
        Ok(())
    }

    /// Polls the controller if due and carries out what its buttons asked, as the same commands over the API would.
    fn poll_buttons(&mut self) -> Result<(), String> {
        let Some(b) = &mut self.buttons else { return Ok(()) };
        let (commands, notices) = b.poll();
        for n in notices {
            log(&n.to_string());
        }
        for command in commands {
            let events = buttons::events_for(command, &self.state);
            if events.is_empty() {
                log(&format!("button {command:?} means nothing in state {}", self.state.name()));
            }
            for event in events {
                if !self.fire(event)? {
                    break;
                }
            }
        }
        Ok(())
    }

    /// Tells systemd the main loop is alive when a ping is due; returns the time until the next one. Only this loop
    /// pings, so a loop that stalls (a deadlock, a blocking call) stops the pings and systemd restarts the daemon.
    fn ping_watchdog(&mut self) -> Option<Duration> {
        let (interval, last) = self.watchdog.as_mut()?;
        if last.elapsed() >= *interval {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
            *last = Instant::now();
        }
        Some(interval.saturating_sub(last.elapsed()))
    }

    /// The main loop, until [`Input::Shutdown`].
    pub fn run(&mut self) -> Result<(), String> {
        loop {
            let ping_in = self.ping_watchdog();
            // The watchdog test stalls the loop here (after the ping: once paused, no ping may follow).
            self.faults.pause("main-loop");
            self.poll_buttons()?;
            let wait = self.timeout_left();
            let wait = self.buttons.as_ref().map_or(wait, |b| wait.min(b.due_in()));
            let wait = ping_in.map_or(wait, |p| wait.min(p));
            match self.inputs.recv_timeout(wait) {
                Ok(Input::Connected { client, tx }) => {
                    let _ = tx.try_send(Some(self.state_message()));
                    self.clients.push((client, tx));
                }
                Ok(Input::Disconnected { client }) => self.clients.retain(|c| c.0 != client),
                Ok(Input::Rejected { client, reason }) => {
                    if let Some((_, tx)) = self.clients.iter().find(|c| c.0 == client) {
                        let _ = tx.try_send(Some(Message::new(Body::ProtocolError { reason }).to_line()));
                        let _ = tx.try_send(None);
                    }
                    self.clients.retain(|c| c.0 != client);
                }
                Ok(Input::Command { client, id, command }) => self.command(client, id, command)?,
                Ok(Input::Worker { session, result }) => self.worker_result(session, result)?,
                Ok(Input::Shutdown) => break,
                // Woken to poll the controller or ping the watchdog: the state's own timeout has not run out yet.
                Err(RecvTimeoutError::Timeout) if !self.timeout_left().is_zero() => {}
                Err(RecvTimeoutError::Timeout) => {
                    if let State::Error { cause: ErrorCause::CameraLost, .. } = self.state {
                        let _ = self.jobs.send(Job::ProbeCamera);
                        self.entered = Instant::now();
                    } else {
                        let step = matches!(self.state, State::Countdown { .. } | State::Attract);
                        if self.fire(Event::Timeout)? && !step {
                            self.journal.bump("timeouts", 1)?;
                        }
                    }
                }
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if self.stopping.is_some() {
                break;
            }
        }
        for (_, tx) in self.clients.drain(..) {
            let _ = tx.try_send(None);
        }
        if let Some(bar) = &self.progress_bar {
            bar.finish_and_clear();
        }
        if self.stopping == Some(true) {
            let command = &self.config.power_off_command;
            let status = std::process::Command::new(&command[0]).args(&command[1..]).status();
            match status {
                Ok(s) if s.success() => {}
                Ok(s) => return Err(format!("power off: `{}` exited with {s}", command.join(" "))),
                Err(e) => return Err(format!("power off: cannot run `{}`: {e}", command.join(" "))),
            }
        }
        Ok(())
    }
}

/// Each stage's duration (for the journal) and which progress reports go on to the main loop: a stage change,
/// or a whole percent more (a step may report hundreds of times a second).
struct StageClock {
    current: Option<(ProcessingStage, Instant)>,
    told: f32,
    done: Vec<(String, f64)>,
}

impl StageClock {
    fn new() -> StageClock {
        StageClock { current: None, told: -1.0, done: Vec::new() }
    }

    fn tell(&mut self, stage: ProcessingStage, fraction: f32) -> bool {
        let changed = self.current.map(|c| c.0) != Some(stage);
        if changed {
            self.close_stage();
            self.current = Some((stage, Instant::now()));
        }
        if changed || fraction >= self.told + 0.01 {
            self.told = fraction;
            return true;
        }
        false
    }

    fn close_stage(&mut self) {
        if let Some((stage, since)) = self.current.take() {
            self.done.push((stage.name().to_string(), since.elapsed().as_secs_f64() * 1e3));
        }
    }

    fn finish(&mut self) -> Vec<(String, f64)> {
        self.close_stage();
        std::mem::take(&mut self.done)
    }
}

/// The free space below which the operator's disk row turns red.
const MIN_FREE_DISK: u64 = 1_000_000_000;

/// Milliseconds left of a reconstruction `elapsed_ms` in and `progress` through: the mean of earlier visits
/// when there are any (the progress bar's shares are estimates), else what the progress so far says.
fn eta_ms(elapsed_ms: f64, progress: f32, mean_ms: f64) -> u64 {
    if mean_ms > 0.0 {
        return (mean_ms - elapsed_ms).max(0.0) as u64;
    }
    if progress < 0.05 {
        return 0;
    }
    (elapsed_ms * (1.0 - progress as f64) / progress as f64).max(0.0) as u64
}

fn event_name(e: &Event) -> String {
    let s = format!("{e:?}");
    s.split(['(', ' ', '{']).next().unwrap_or("").to_lowercase()
}

fn file_row(session: u64, path: &Path, bytes: &[u8]) -> FileRow {
    FileRow {
        session,
        place: "spool".into(),
        path: path.to_string_lossy().into_owned(),
        sha256: sha256_hex(bytes),
        bytes: bytes.len() as u64,
    }
}

fn png(frame: &lifelike_core::frame::Frame) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    frame.rgb.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png).map_err(|e| e.to_string())?;
    Ok(out)
}

/// The live preview's frames: wide enough for a sharp image on half a 1080p screen, about 25 kB as JPEG.
const PREVIEW_WIDTH: u32 = 480;

fn thumbnail(frame: &lifelike_core::frame::Frame) -> Option<(u32, u32, Vec<u8>)> {
    let (w, h) = frame.rgb.dimensions();
    let scale = PREVIEW_WIDTH as f32 / w.max(1) as f32;
    let (tw, th) = (PREVIEW_WIDTH, ((h as f32 * scale) as u32).max(1));
    let small = image::imageops::thumbnail(&frame.rgb, tw, th);
    let mut out = Vec::new();
    small.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Jpeg).ok()?;
    Some((tw, th, out))
}

fn worker(
    mut booth: Box<dyn Booth>,
    mut pipeline: Box<dyn Pipeline>,
    jobs: Receiver<Job>,
    out: Sender<Input>,
    faults: Arc<Faults>,
    usb: (Option<PathBuf>, bool),
) {
    let send = |session: u64, result: WorkerResult| {
        let _ = out.send(Input::Worker { session, result });
    };
    let event = |session: u64, e: Event| send(session, WorkerResult::Event(e));
    let mut previewing: Option<u64> = None;
    let mut capture: Option<Capture> = None;
    loop {
        let job = if previewing.is_some() {
            match jobs.recv_timeout(Duration::from_millis(100)) {
                Ok(j) => Some(j),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => return,
            }
        } else {
            match jobs.recv() {
                Ok(j) => Some(j),
                Err(_) => return,
            }
        };
        match job {
            None => {
                let Some(s) = previewing else { continue };
                let frame = if faults.flag("camera-off") {
                    Err("the camera stopped delivering frames".to_string())
                } else {
                    booth.source().grab().map_err(|e| e.to_string())
                };
                match frame {
                    Ok(f) => {
                        if let Some((width, height, jpeg)) = thumbnail(&f) {
                            send(s, WorkerResult::Frame { width, height, jpeg });
                        }
                        match pipeline.pose_guide(&f) {
                            Ok(g) => event(s, Event::PoseGuide(g)),
                            Err(e) => log(&format!("pose guide: {e}")),
                        }
                    }
                    Err(e) => {
                        previewing = None;
                        event(s, Event::CameraLost(e));
                    }
                }
            }
            Some(Job::NewGuest(visit)) => {
                capture = None;
                booth.next_guest(visit);
            }
            Some(Job::Preview(s)) => previewing = Some(s),
            Some(Job::StopPreview) => previewing = None,
            Some(Job::ProbeCamera) => {
                if !faults.flag("camera-off") && booth.source().grab().is_ok() {
                    event(0, Event::CameraBack);
                }
            }
            Some(Job::Capture { session, dir }) => {
                previewing = None;
                faults.pause("capture");
                let result = (|| -> Result<Vec<FileRow>, String> {
                    if faults.flag("camera-off") {
                        return Err("the camera stopped delivering frames".into());
                    }
                    // Plate and photo with the same exposure and white balance; the automatics back afterwards.
                    booth.hold_exposure(true)?;
                    let plate = booth.source().clean_plate().map_err(|e| format!("clean plate: {e}"));
                    let photo = booth.source().grab().map_err(|e| format!("photo: {e}"));
                    let released = booth.hold_exposure(false);
                    let (plate, photo) = (plate?, photo?);
                    released?;
                    let mut rows = Vec::new();
                    for (name, frame) in [("plate.png", &plate), ("photo.png", &photo)] {
                        let bytes = png(frame)?;
                        let path = dir.join(name);
                        faults.step();
                        write_atomically(&path, &bytes).map_err(|e| format!("spool {}: {e}", path.display()))?;
                        rows.push(file_row(session, &path, &bytes));
                    }
                    capture = Some(Capture { plate, photo, calibration: booth.calibration() });
                    Ok(rows)
                })();
                match result {
                    Ok(rows) => {
                        send(session, WorkerResult::Files(rows));
                        event(session, Event::Captured);
                    }
                    Err(e) => event(session, Event::CameraLost(e)),
                }
            }
            Some(Job::Reconstruct { session, dir }) => {
                let Some(c) = capture.take() else {
                    event(session, Event::ReconstructionFailed("no photo was taken".into()));
                    continue;
                };
                let t = Instant::now();
                let clock = Arc::new(std::sync::Mutex::new(StageClock::new()));
                let progress: StageProgress = {
                    let (clock, out) = (clock.clone(), out.clone());
                    Arc::new(move |stage, fraction| {
                        let tell = clock.lock().map(|mut c| c.tell(stage, fraction)).unwrap_or(false);
                        if tell {
                            let result = WorkerResult::Event(Event::Progress { stage, progress: fraction, eta_ms: 0 });
                            let _ = out.send(Input::Worker { session, result });
                        }
                    })
                };
                let result = if faults.flag("reconstruct-fail") {
                    Err("reconstruction: injected failure".to_string())
                } else {
                    pipeline.reconstruct(&c, progress)
                };
                let mut stage_ms = clock.lock().map(|mut c| c.finish()).unwrap_or_default();
                stage_ms.push(("processing".into(), t.elapsed().as_secs_f64() * 1e3));
                let written = result.and_then(|avatar| {
                    let mut rows = Vec::new();
                    for (name, bytes) in [(GLB_NAME, Some(&avatar.glb)), (VRM_NAME, avatar.vrm.as_ref())] {
                        let Some(bytes) = bytes else { continue };
                        let path = dir.join(name);
                        faults.step();
                        write_atomically(&path, bytes).map_err(|e| format!("spool {}: {e}", path.display()))?;
                        rows.push(file_row(session, &path, bytes));
                    }
                    Ok((rows, avatar.kind, avatar.backend, avatar.guidance))
                });
                match written {
                    Ok((rows, kind, backend, guidance)) => {
                        send(session, WorkerResult::Files(rows.clone()));
                        let (sha256, bytes) = (rows[0].sha256.clone(), rows[0].bytes);
                        let vrm = rows.get(1).map(|r| (r.sha256.clone(), r.bytes));
                        let glb = WorkerResult::Glb { sha256, bytes, vrm, kind, stage_ms, backend, guidance };
                        send(session, glb);
                        event(session, Event::Reconstructed { glb_bytes: bytes });
                    }
                    Err(e) => event(session, Event::ReconstructionFailed(e)),
                }
            }
            Some(Job::Export { session, files }) => {
                let name = files.first().map(|f| f.1.clone()).unwrap_or_default();
                let result = (|| {
                    let stick = export::find_stick(usb.0.as_deref()).map_err(|e| (e.cause, e.message))?;
                    let mut contents = Vec::new();
                    for (spooled, _, _) in &files {
                        let bytes = std::fs::read(spooled)
                            .map_err(|e| (ErrorCause::StickPulled, format!("spool {}: {e}", spooled.display())))?;
                        contents.push(bytes);
                    }
                    let stick_files: Vec<export::StickFile> = files
                        .iter()
                        .zip(&contents)
                        .map(|((_, name, sha256), bytes)| export::StickFile { name, bytes, sha256 })
                        .collect();
                    faults.pause("export.before_write");
                    faults.step();
                    let paths = export::export(&stick, &stick_files, &mut |i| {
                        // Between the GLB and the VRM: a kill point, and where the tests pull or fill the stick.
                        if i > 0 {
                            faults.step();
                            faults.pause("export.between");
                        }
                    })
                    .map_err(|e| (e.cause, e.message))?;
                    faults.pause("export.after_write");
                    let safe = export::release(&stick, usb.1);
                    let written = paths
                        .iter()
                        .zip(&stick_files)
                        .map(|(p, f)| (p.to_string_lossy().into_owned(), f.sha256.to_string(), f.bytes.len() as u64))
                        .collect::<Vec<_>>();
                    Ok::<_, (ErrorCause, String)>((written, safe))
                })();
                match result {
                    Ok((written, safe_to_remove)) => {
                        send(session, WorkerResult::StickFiles(written));
                        event(session, Event::Exported { file: name, safe_to_remove });
                    }
                    Err((cause, message)) => event(session, Event::ExportFailed { cause, message }),
                }
            }
        }
    }
}

pub fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

pub fn open_fds() -> u64 {
    std::fs::read_dir("/proc/self/fd").map(|d| d.count() as u64).unwrap_or(0)
}

/// `lifelike kiosk`: the daemon, its API socket, and (with `auto_guests`) the automatic guest.
pub struct KioskOptions {
    pub config: Config,
    pub auto_guests: Option<u64>,
    pub summary: Option<PathBuf>,
    /// The simulated controller to run when the config says `controller.kind = "simulated"` (a test keeps a clone
    /// to press its button); None: a fresh one.
    pub controller: Option<SimulatedController>,
}

pub fn run(options: KioskOptions) -> Result<String, String> {
    let parts_config = options.config.clone();
    serve(options, Box::new(move || pipeline::from_config(&parts_config)), Arc::new(Faults::from_env()), true)
}

/// The daemon on given parts, until the automatic guest is done or, without one, forever. `real_avatars`: the
/// automatic guest checks each file as glTF and takes it home (removes it); tests with a stand-in pipeline whose
/// bytes are not glTF pass false and leave the files for their checks.
pub fn serve(
    options: KioskOptions,
    parts: PartsFactory,
    faults: Arc<Faults>,
    real_avatars: bool,
) -> Result<String, String> {
    let config = options.config.clone();
    // A full stick (or a file-size limit) must be an error from write(), not a signal that kills the booth.
    // SAFETY: setting a signal's disposition to ignore has no preconditions.
    unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) };
    let mut kiosk = Kiosk::new(config.clone(), parts, faults, options.controller.clone())?;
    let server = server::Server::bind(&config.socket, config.group.as_deref(), kiosk.sender())?;
    log(&format!("listening on {}", config.socket.display()));
    // Tell systemd (Type=notify) that the socket is there; outside systemd this does nothing.
    let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
    if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        kiosk.show_progress_bar();
    }
    let guest = options.auto_guests.map(|n| {
        let socket = config.socket.clone();
        let stick = config.usb_folder.clone();
        let spool = config.spool.clone();
        let tx = kiosk.sender();
        std::thread::spawn(move || {
            let summary = guest::run(&socket, n, stick.as_deref(), &spool, real_avatars, config.export_format);
            let _ = tx.send(Input::Shutdown);
            summary
        })
    });
    kiosk.run()?;
    drop(server);
    match guest {
        None => Ok("kiosk stopped".into()),
        Some(handle) => {
            let summary = handle.join().map_err(|_| "the automatic guest panicked".to_string())??;
            let json = serde_json::to_string_pretty(&summary.json).expect("JSON");
            if let Some(path) = &options.summary {
                write_atomically(path, json.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
            }
            if summary.failures > 0 {
                return Err(format!("{}\n{json}", summary.report));
            }
            Ok(summary.report)
        }
    }
}
