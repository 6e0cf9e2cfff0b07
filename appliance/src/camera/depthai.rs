//! The OAK camera (colour + stereo depth aligned to colour) through the DepthAI sidecar: a Python process running
//! the official SDK (`appliance/sidecar/lifelike_depthai.py`; the Rust `depthai` crate cannot be built offline).
//! The daemon starts it on one end of a Unix socket pair (the child's fd 3), reads the framing of [`framing`],
//! and supervises it from one thread: a sidecar that exits, stops sending (hangs) or sends garbage is killed and
//! started again, and the grab that was waiting gets an error (the daemon's camera-lost state), never a crash.

use super::framing::{self, Message, ReadError};
use lifelike_core::frame::{Frame, FrameSource};
use std::ffi::OsString;
use std::io::BufReader;
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How to start and watch the sidecar.
#[derive(Clone, Debug)]
pub struct SidecarConfig {
    /// The interpreter (the venv's `python`) and the arguments before ours (the script).
    pub program: PathBuf,
    pub args: Vec<OsString>,
    /// The longest wait for the first frame after a start (an OAK boots its firmware first: seconds).
    pub start_timeout: Duration,
    /// The longest silence between frames once streaming; longer is a hang.
    pub frame_timeout: Duration,
    /// How long `grab` waits for a fresh frame.
    pub grab_timeout: Duration,
}

impl SidecarConfig {
    /// The shipped script under `python`; `extra` are the sidecar's own options (`--simulate DIR`, `--width` ...).
    pub fn new(python: &Path, script: &Path, extra: &[&str]) -> SidecarConfig {
        let mut args = vec![script.as_os_str().to_owned()];
        args.extend(extra.iter().map(OsString::from));
        SidecarConfig {
            program: python.to_path_buf(),
            args,
            start_timeout: Duration::from_secs(20),
            frame_timeout: Duration::from_secs(1),
            grab_timeout: Duration::from_secs(3),
        }
    }
}

/// The sidecar script beside the sources (development) or as installed (`/usr/lib/lifelike/sidecar/`).
pub fn default_script() -> PathBuf {
    let installed = Path::new("/usr/lib/lifelike/sidecar/lifelike_depthai.py");
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("sidecar/lifelike_depthai.py");
    if source.is_file() || !installed.is_file() { source } else { installed.to_path_buf() }
}

/// Counters for logs, tests and the bench.
#[derive(Clone, Debug, Default)]
pub struct SidecarStats {
    /// Sidecar processes started so far.
    pub starts: u64,
    pub frames: u64,
    /// Each failure, in order (exit, hang, garbage, a reported error).
    pub failures: Vec<String>,
    /// What the running sidecar said in its hello.
    pub hello: Option<String>,
    /// The controls sidecars confirmed, in order.
    pub controls: Vec<String>,
    pub pid: Option<u32>,
}

#[derive(Default)]
struct Shared {
    latest: Option<Arc<Frame>>,
    /// Incremented with each frame.
    seq: u64,
    /// The latest frame the sidecar marked as the empty booth, else the first frame after the first start.
    plate: Option<Arc<Frame>>,
    stats: SidecarStats,
    stop: bool,
    /// The write side of the running sidecar's socket, for controls.
    writer: Option<UnixStream>,
    /// Exposure held (the capture) or automatic; sent again to each new sidecar.
    exposure_held: bool,
}

pub struct DepthAiSource {
    shared: Arc<(Mutex<Shared>, Condvar)>,
    supervisor: Option<JoinHandle<()>>,
    config: SidecarConfig,
    /// The last frame and failure this source's caller has seen.
    seen_seq: u64,
    seen_failures: usize,
}

impl DepthAiSource {
    /// Starts the sidecar (and its supervisor); returns at once: frames arrive as the camera delivers them.
    pub fn start(config: SidecarConfig) -> DepthAiSource {
        let shared = Arc::new((Mutex::new(Shared::default()), Condvar::new()));
        let s = shared.clone();
        let c = config.clone();
        let supervisor = std::thread::Builder::new()
            .name("depthai-sidecar".into())
            .spawn(move || supervise(&c, &s))
            .expect("a thread can be started");
        DepthAiSource { shared, supervisor: Some(supervisor), config, seen_seq: 0, seen_failures: 0 }
    }

    pub fn stats(&self) -> SidecarStats {
        self.shared.0.lock().expect("not poisoned").stats.clone()
    }

    /// Waits up to `timeout` for a frame newer than the last one returned; an error when the sidecar failed in
    /// the meantime (reported once per failure) or nothing came.
    /// Holds the OAK's auto exposure and white balance at their current values for the capture (`true`) or lets
    /// them run (`false`); returns once the sidecar confirms it. A restarted sidecar gets the same state.
    pub fn hold_exposure(&mut self, held: bool) -> Result<(), String> {
        let (lock, cv) = &*self.shared;
        let deadline = Instant::now() + self.config.grab_timeout;
        let mut s = lock.lock().expect("not poisoned");
        s.exposure_held = held;
        let acked = s.stats.controls.len();
        let sent = s.writer.as_mut().map(|w| send_control(w, held));
        if !matches!(sent, Some(Ok(()))) {
            return Err(format!("DepthAI sidecar: cannot send the exposure control ({sent:?})"));
        }
        let want = control_text(held);
        while !s.stats.controls[acked.min(s.stats.controls.len())..].iter().any(|c| c == want) {
            let now = Instant::now();
            if now >= deadline {
                return Err(format!("DepthAI sidecar: `{want}` was not confirmed in time"));
            }
            s = cv.wait_timeout(s, deadline - now).expect("not poisoned").0;
        }
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Arc<Frame>, String> {
        let (lock, cv) = &*self.shared;
        let deadline = Instant::now() + timeout;
        let mut s = lock.lock().expect("not poisoned");
        loop {
            if s.stats.failures.len() > self.seen_failures {
                let failure = s.stats.failures[s.stats.failures.len() - 1].clone();
                self.seen_failures = s.stats.failures.len();
                // Frames from before the failure are stale.
                self.seen_seq = s.seq;
                return Err(format!("DepthAI sidecar: {failure}"));
            }
            if s.seq > self.seen_seq {
                self.seen_seq = s.seq;
                return Ok(s.latest.clone().expect("a frame with its sequence"));
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(format!("DepthAI sidecar: no frame within {:.1} s", timeout.as_secs_f64()));
            }
            s = cv.wait_timeout(s, deadline - now).expect("not poisoned").0;
        }
    }
}

impl Drop for DepthAiSource {
    fn drop(&mut self) {
        let pid = {
            let mut s = self.shared.0.lock().expect("not poisoned");
            s.stop = true;
            s.stats.pid
        };
        self.shared.1.notify_all();
        if let Some(pid) = pid {
            // SAFETY: kill has no memory preconditions; the pid is our own child, not yet reaped by the supervisor.
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        }
        if let Some(h) = self.supervisor.take() {
            let _ = h.join();
        }
    }
}

impl FrameSource for DepthAiSource {
    fn describe(&self) -> String {
        let hello = self.stats().hello.unwrap_or_else(|| "not connected yet".into());
        format!("DepthAI sidecar ({}): {hello}", self.config.program.display())
    }

    fn grab(&mut self) -> lifelike_core::Result<Frame> {
        let timeout = self.config.grab_timeout;
        self.next_frame(timeout).map(|f| (*f).clone()).map_err(lifelike_core::Error::Invalid)
    }

    /// The empty booth: the sidecar's marked plate (the simulator marks one), else the first frame the camera
    /// sent after the daemon started (the booth is empty when it boots).
    fn clean_plate(&mut self) -> lifelike_core::Result<Frame> {
        if let Some(p) = self.shared.0.lock().expect("not poisoned").plate.clone() {
            return Ok((*p).clone());
        }
        let timeout = self.config.grab_timeout;
        self.next_frame(timeout).map_err(lifelike_core::Error::Invalid)?;
        let plate = self.shared.0.lock().expect("not poisoned").plate.clone();
        plate
            .map(|p| (*p).clone())
            .ok_or_else(|| lifelike_core::Error::Invalid("DepthAI sidecar: no clean plate yet".into()))
    }
}

fn spawn(config: &SidecarConfig) -> Result<(Child, UnixStream), String> {
    let (ours, theirs) = UnixStream::pair().map_err(|e| format!("cannot make a socket pair: {e}"))?;
    let fd = theirs.as_raw_fd();
    let mut command = Command::new(&config.program);
    command.args(&config.args).args(["--fd", "3"]).stdin(Stdio::null()).stdout(Stdio::null());
    // SAFETY: between fork and exec only async-signal-safe calls (dup2, fcntl, prctl) on our own descriptors.
    unsafe {
        command.pre_exec(move || {
            if fd == 3 {
                // dup2 onto itself keeps close-on-exec: clear it.
                if libc::fcntl(3, libc::F_SETFD, 0) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
            } else if libc::dup2(fd, 3) < 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The sidecar dies with the daemon, whatever kills the daemon.
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            Ok(())
        });
    }
    let child = command.spawn().map_err(|e| format!("cannot start {}: {e}", config.program.display()))?;
    drop(theirs);
    Ok((child, ours))
}

/// Runs sidecars one after another until the source is dropped.
fn supervise(config: &SidecarConfig, shared: &(Mutex<Shared>, Condvar)) {
    let (lock, cv) = shared;
    let mut quick_failures = 0u32;
    loop {
        if lock.lock().expect("not poisoned").stop {
            return;
        }
        let started = Instant::now();
        let mut streamed = false;
        let failure = match spawn(config) {
            Err(e) => e,
            Ok((mut child, stream)) => {
                {
                    let mut s = lock.lock().expect("not poisoned");
                    s.stats.starts += 1;
                    s.stats.pid = Some(child.id());
                    s.stats.hello = None;
                }
                let (failure, delivered) = stream_frames(config, stream, shared);
                streamed = delivered;
                // A sidecar that closed its end or reported an error is exiting: give it a moment so its own exit
                // status is what the log shows; a hung or garbling one is killed at once.
                if failure.ends_with("exited")
                    || failure.starts_with("reported")
                    || failure.contains("inside a message")
                {
                    for _ in 0..25 {
                        if child.try_wait().ok().flatten().is_some() {
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(10));
                    }
                }
                let _ = child.kill();
                let status = child.wait().map(|s| format!(" ({s})")).unwrap_or_default();
                {
                    let mut s = lock.lock().expect("not poisoned");
                    s.stats.pid = None;
                    s.writer = None;
                }
                format!("{failure}{status}")
            }
        };
        {
            let mut s = lock.lock().expect("not poisoned");
            if s.stop {
                return;
            }
            s.stats.failures.push(failure.clone());
        }
        cv.notify_all();
        eprintln!("lifelike camera: DepthAI sidecar: {failure}; starting it again");
        // A sidecar that streamed for a while is restarted at once (a camera glitch must cost the guest little); one
        // that keeps failing early (no device, a broken install, a crash loop) backs off up to 5 s between tries.
        let healthy = streamed && started.elapsed() >= Duration::from_secs(2);
        quick_failures = if healthy { 0 } else { quick_failures + 1 };
        let backoff =
            if quick_failures <= 1 { Duration::ZERO } else { Duration::from_millis(125 << quick_failures.min(6)) };
        let backoff = backoff.min(Duration::from_secs(5));
        let deadline = Instant::now() + backoff;
        let mut s = lock.lock().expect("not poisoned");
        while !s.stop && Instant::now() < deadline {
            s = cv.wait_timeout(s, deadline - Instant::now()).expect("not poisoned").0;
        }
    }
}

fn control_text(held: bool) -> &'static str {
    if held { "hold-exposure" } else { "auto-exposure" }
}

fn send_control(w: &mut UnixStream, held: bool) -> std::io::Result<()> {
    framing::write_text(w, framing::KIND_CONTROL, control_text(held))
}

/// Reads messages until the sidecar fails; returns why, and whether it delivered any frame.
fn stream_frames(config: &SidecarConfig, stream: UnixStream, shared: &(Mutex<Shared>, Condvar)) -> (String, bool) {
    let (lock, cv) = shared;
    let _ = stream.set_read_timeout(Some(config.start_timeout));
    {
        let mut s = lock.lock().expect("not poisoned");
        s.writer = stream.try_clone().ok();
        if let Some(w) = &s.writer {
            // A control must never block the daemon on a sidecar that stopped reading.
            let _ = w.set_write_timeout(Some(Duration::from_secs(1)));
        }
        // A new sidecar starts in the automatics: a held exposure is held again.
        if s.exposure_held {
            let mut w = s.writer.take();
            if let Some(w) = &mut w {
                let _ = send_control(w, true);
            }
            s.writer = w;
        }
    }
    let mut reader = BufReader::with_capacity(1 << 20, &stream);
    let mut streaming = false;
    loop {
        match framing::read_message(&mut reader) {
            Ok(Message::Hello(text)) => lock.lock().expect("not poisoned").stats.hello = Some(text),
            Ok(Message::Error(text)) => return (format!("reported: {text}"), streaming),
            Ok(Message::Control(text)) => {
                lock.lock().expect("not poisoned").stats.controls.push(text);
                cv.notify_all();
            }
            Ok(Message::Frame { frame, empty_booth, .. }) => {
                if !streaming {
                    streaming = true;
                    let _ = stream.set_read_timeout(Some(config.frame_timeout));
                }
                let frame = Arc::new(frame);
                let mut s = lock.lock().expect("not poisoned");
                s.stats.frames += 1;
                // A marked plate is not a frame of whoever stands in the booth: it only replaces the plate.
                if empty_booth {
                    s.plate = Some(frame);
                    continue;
                }
                if s.plate.is_none() {
                    s.plate = Some(frame.clone());
                }
                s.latest = Some(frame);
                s.seq += 1;
                drop(s);
                cv.notify_all();
            }
            Err(ReadError::TimedOut) => {
                let waited = if streaming { config.frame_timeout } else { config.start_timeout };
                return (format!("hung: no message for {:.1} s", waited.as_secs_f64()), streaming);
            }
            Err(ReadError::Closed) => return ("exited".into(), streaming),
            Err(ReadError::Torn(m)) => return (format!("exited inside a message ({m})"), streaming),
            Err(e) => return (e.to_string(), streaming),
        }
        if lock.lock().expect("not poisoned").stop {
            return ("stopped".into(), streaming);
        }
    }
}

/// The files the sidecar's `--simulate DIR` mode sends: `meta.json` and, per frame, `NAME.rgb` (RGB888) and
/// `NAME.depth` (u16 LE mm). Frames marked `empty_booth` are sent once at the start, the others in a loop.
pub fn write_simulation(dir: &Path, frames: &[(&str, &Frame, bool)]) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let first = frames.first().ok_or("no frames to simulate")?.1;
    let i = first.intrinsics;
    let mut list = Vec::new();
    for (name, frame, empty) in frames {
        if frame.rgb.dimensions() != first.rgb.dimensions() || frame.intrinsics != i {
            return Err("simulated frames must share one size and intrinsics".into());
        }
        let write = |ext: &str, bytes: &[u8]| {
            let path = dir.join(format!("{name}.{ext}"));
            crate::storage::write_atomically(&path, bytes).map_err(|e| format!("{}: {e}", path.display()))
        };
        write("rgb", frame.rgb.as_raw())?;
        let depth = frame.depth.as_ref().ok_or("the OAK simulation needs depth")?;
        let bytes: Vec<u8> = depth.millimetres.iter().flat_map(|v| v.to_le_bytes()).collect();
        write("depth", &bytes)?;
        list.push(serde_json::json!({ "name": name, "empty_booth": empty }));
    }
    let meta = serde_json::json!({
        "width": i.width, "height": i.height, "fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy, "frames": list,
    });
    let path = dir.join("meta.json");
    crate::storage::write_atomically(&path, meta.to_string().as_bytes()).map_err(|e| format!("{}: {e}", path.display()))
}
