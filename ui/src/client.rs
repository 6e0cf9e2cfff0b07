//! The UI's side of the kiosk daemon's local API (`lifelike_appliance::kiosk::api`): one background thread
//! connects to the socket, reads the daemon's lines and hands them to the UI as [`Event`]s; when the daemon goes
//! away (restart, crash) it says so and connects again every [`RETRY`] until the daemon is back. Preview frames
//! are decoded (base64, JPEG) on that thread so the UI thread only uploads pixels.

use lifelike_appliance::kiosk::api::{Body, Command, Message, Request, parse_message};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How often a lost daemon is looked for again.
pub const RETRY: Duration = Duration::from_millis(200);

/// A decoded preview frame, RGB8 row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    Connected,
    /// The connection ended (or could not be made); the reason, for the log.
    Disconnected(String),
    Message(Message),
    Frame(Frame),
}

/// Someone to tell when an event is queued (the egui context's repaint, in the app).
pub type Waker = Arc<dyn Fn() + Send + Sync>;

pub struct Client {
    events: Receiver<Event>,
    stream: Arc<Mutex<Option<UnixStream>>>,
    next_id: AtomicU64,
    stop: Arc<AtomicBool>,
}

impl Client {
    /// Starts the connection thread for the daemon's socket at `socket`.
    pub fn start(socket: &Path, waker: Option<Waker>) -> Client {
        let (tx, events) = std::sync::mpsc::channel();
        let stream = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st, path) = (stream.clone(), stop.clone(), socket.to_path_buf());
        std::thread::Builder::new()
            .name("ui-client".into())
            .spawn(move || connection_loop(&path, &s, &tx, waker.as_ref(), &st))
            .expect("cannot start the client thread");
        Client { events, stream, next_id: AtomicU64::new(1), stop }
    }

    /// Events queued since the last call, oldest first.
    pub fn poll(&self) -> Vec<Event> {
        self.events.try_iter().collect()
    }

    /// Waits up to `timeout` for the next event.
    pub fn wait(&self, timeout: Duration) -> Option<Event> {
        self.events.recv_timeout(timeout).ok()
    }

    /// Sends a command; its id, or None when no daemon is connected (the UI shows "one moment" then).
    pub fn send(&self, command: Command) -> Option<u64> {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let line = Request::new(id, command).to_line();
        let mut guard = self.stream.lock().ok()?;
        let s = guard.as_mut()?;
        if s.write_all(line.as_bytes()).is_err() {
            // The reader sees the end too and reconnects.
            let _ = s.shutdown(std::net::Shutdown::Both);
            *guard = None;
            return None;
        }
        Some(id)
    }

    pub fn connected(&self) -> bool {
        self.stream.lock().map(|g| g.is_some()).unwrap_or(false)
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Ok(mut g) = self.stream.lock()
            && let Some(s) = g.take()
        {
            let _ = s.shutdown(std::net::Shutdown::Both);
        }
    }
}

fn connection_loop(
    socket: &PathBuf,
    shared: &Mutex<Option<UnixStream>>,
    tx: &Sender<Event>,
    waker: Option<&Waker>,
    stop: &AtomicBool,
) {
    let send = |e: Event| {
        let ok = tx.send(e).is_ok();
        if let Some(w) = waker {
            w();
        }
        ok
    };
    let mut said_down = false;
    while !stop.load(Ordering::SeqCst) {
        let stream = match UnixStream::connect(socket) {
            Ok(s) => s,
            Err(e) => {
                if !said_down && !send(Event::Disconnected(format!("{}: {e}", socket.display()))) {
                    return;
                }
                said_down = true;
                std::thread::sleep(RETRY);
                continue;
            }
        };
        let _ = stream.set_write_timeout(Some(Duration::from_secs(2)));
        let Ok(writer) = stream.try_clone() else {
            std::thread::sleep(RETRY);
            continue;
        };
        if let Ok(mut g) = shared.lock() {
            *g = Some(writer);
        }
        if !send(Event::Connected) {
            return;
        }
        let reason = read_lines(stream, &send);
        if let Ok(mut g) = shared.lock() {
            *g = None;
        }
        if stop.load(Ordering::SeqCst) || !send(Event::Disconnected(reason)) {
            return;
        }
        said_down = true;
        std::thread::sleep(RETRY);
    }
}

/// Reads until the connection ends; returns why it ended.
fn read_lines(stream: UnixStream, send: &impl Fn(Event) -> bool) -> String {
    let mut reader = BufReader::new(stream);
    let mut line = Vec::new();
    loop {
        line.clear();
        match reader.read_until(b'\n', &mut line) {
            Ok(0) => return "the daemon closed the connection".into(),
            Err(e) => return format!("reading from the daemon: {e}"),
            Ok(_) => {}
        }
        let text = String::from_utf8_lossy(&line);
        let event = match parse_message(text.trim_end()) {
            Ok(Message { body: Body::PreviewFrame { width, height, jpeg_base64 }, .. }) => {
                match decode_frame(width, height, &jpeg_base64) {
                    Ok(f) => Event::Frame(f),
                    Err(_) => continue,
                }
            }
            Ok(Message { body: Body::ProtocolError { reason }, .. }) => {
                return format!("the daemon refused our line: {reason}");
            }
            Ok(m) => Event::Message(m),
            // A line this client cannot read (a newer daemon): skipped, the next state message still counts.
            Err(_) => continue,
        };
        if !send(event) {
            return "the UI stopped".into();
        }
    }
}

/// Standard base64 (RFC 4648, with padding), the inverse of `api::base64`.
pub fn base64_decode(s: &str) -> Result<Vec<u8>, String> {
    fn value(c: u8) -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    }
    let bytes = s.as_bytes();
    if bytes.len() % 4 != 0 {
        return Err(format!("base64 of length {} is not a multiple of 4", bytes.len()));
    }
    let mut out = Vec::with_capacity(bytes.len() / 4 * 3);
    for (k, chunk) in bytes.chunks(4).enumerate() {
        let last = k == bytes.len() / 4 - 1;
        let pad = chunk.iter().rev().take_while(|&&c| c == b'=').count();
        if pad > 2 || (pad > 0 && !last) {
            return Err("misplaced base64 padding".into());
        }
        let mut n = 0u32;
        for &c in &chunk[..4 - pad] {
            n = n << 6 | value(c).ok_or_else(|| format!("`{}` is not base64", c as char))?;
        }
        n <<= 6 * pad as u32;
        let b = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&b[..3 - pad]);
    }
    Ok(out)
}

pub fn decode_frame(width: u32, height: u32, jpeg_base64: &str) -> Result<Frame, String> {
    let jpeg = base64_decode(jpeg_base64)?;
    let img = image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg)
        .map_err(|e| format!("preview frame: {e}"))?
        .to_rgb8();
    if img.width() != width || img.height() != height {
        return Err(format!("preview frame is {}x{}, announced {width}x{height}", img.width(), img.height()));
    }
    Ok(Frame { width, height, rgb: img.into_raw() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use lifelike_appliance::kiosk::api::base64;

    #[test]
    fn base64_round_trips_and_refuses_garbage() {
        for n in 0..40usize {
            let data: Vec<u8> = (0..n).map(|i| (i * 37 + 11) as u8).collect();
            assert_eq!(base64_decode(&base64(&data)).unwrap(), data);
        }
        assert!(base64_decode("Zm9").is_err());
        assert!(base64_decode("Zm=v").is_err());
        assert!(base64_decode("Zm9v!A==").is_err());
    }
}
