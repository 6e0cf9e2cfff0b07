//! The UI's side of the kiosk daemon's local API (the `lifelike-api` crate): one background thread connects to
//! the socket, reads the daemon's lines and hands them to the UI as [`Event`]s; when the daemon goes away
//! (restart, crash) it says so and connects again every [`RETRY`] until the daemon is back. Preview frames are
//! decoded (base64, JPEG) on that thread so the UI thread only uploads pixels, and the avatar file is fetched
//! there chunk by chunk ([`Client::fetch_avatar`]): the UI never reads the daemon's folders.

use lifelike_api::{Body, Command, Message, Request, base64_decode, parse_message};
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

// Events pass through a channel a few dozen times a second: a 400-byte move is nothing, and a boxed Message would
// only make every match on it longer.
#[derive(Clone, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Event {
    Connected,
    /// The connection ended (or could not be made); the reason, for the log.
    Disconnected(String),
    Message(Message),
    Frame(Frame),
    /// The whole avatar file of visit `session` ([`Client::fetch_avatar`]).
    Avatar {
        session: u64,
        bytes: Vec<u8>,
    },
    /// The daemon refused to send it, or the connection ended first.
    AvatarFailed(String),
}

/// A fetch in flight: the request id its next chunk answers, and the bytes so far.
struct Fetch {
    id: u64,
    bytes: Vec<u8>,
}

/// What the reader thread shares with [`Client`]: the writing half, the id counter and the fetch.
struct Shared {
    stream: Mutex<Option<UnixStream>>,
    next_id: AtomicU64,
    fetch: Mutex<Option<Fetch>>,
}

impl Shared {
    fn send(&self, command: Command) -> Option<u64> {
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
}

/// Someone to tell when an event is queued (the egui context's repaint, in the app).
pub type Waker = Arc<dyn Fn() + Send + Sync>;

pub struct Client {
    events: Receiver<Event>,
    shared: Arc<Shared>,
    stop: Arc<AtomicBool>,
}

impl Client {
    /// Starts the connection thread for the daemon's socket at `socket`.
    pub fn start(socket: &Path, waker: Option<Waker>) -> Client {
        let (tx, events) = std::sync::mpsc::channel();
        let shared = Arc::new(Shared { stream: Mutex::new(None), next_id: AtomicU64::new(1), fetch: Mutex::new(None) });
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st, path) = (shared.clone(), stop.clone(), socket.to_path_buf());
        std::thread::Builder::new()
            .name("ui-client".into())
            .spawn(move || connection_loop(&path, &s, &tx, waker.as_ref(), &st))
            .expect("cannot start the client thread");
        Client { events, shared, stop }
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
        self.shared.send(command)
    }

    /// Starts fetching the current visit's avatar (a fetch already running is dropped); the file arrives as one
    /// [`Event::Avatar`]. False when no daemon is connected.
    pub fn fetch_avatar(&self) -> bool {
        let Ok(mut fetch) = self.shared.fetch.lock() else { return false };
        match self.shared.send(Command::Avatar { offset: 0 }) {
            Some(id) => {
                *fetch = Some(Fetch { id, bytes: Vec::new() });
                true
            }
            None => false,
        }
    }

    pub fn connected(&self) -> bool {
        self.shared.stream.lock().map(|g| g.is_some()).unwrap_or(false)
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Ok(mut g) = self.shared.stream.lock()
            && let Some(s) = g.take()
        {
            let _ = s.shutdown(std::net::Shutdown::Both);
        }
    }
}

fn connection_loop(socket: &PathBuf, shared: &Shared, tx: &Sender<Event>, waker: Option<&Waker>, stop: &AtomicBool) {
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
        if let Ok(mut g) = shared.stream.lock() {
            *g = Some(writer);
        }
        if !send(Event::Connected) {
            return;
        }
        let reason = read_lines(stream, shared, &send);
        if let Ok(mut g) = shared.stream.lock() {
            *g = None;
        }
        if shared.fetch.lock().ok().and_then(|mut f| f.take()).is_some() {
            send(Event::AvatarFailed(format!("the connection ended during the avatar's fetch: {reason}")));
        }
        if stop.load(Ordering::SeqCst) || !send(Event::Disconnected(reason)) {
            return;
        }
        said_down = true;
        std::thread::sleep(RETRY);
    }
}

/// Reads until the connection ends; returns why it ended.
fn read_lines(stream: UnixStream, shared: &Shared, send: &impl Fn(Event) -> bool) -> String {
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
            Ok(Message { body: Body::AvatarChunk { id, session, offset, total, data_base64 }, .. }) => {
                match avatar_chunk(shared, id, offset, total, &data_base64) {
                    Chunk::NotOurs => continue,
                    Chunk::More => continue,
                    Chunk::Whole(bytes) => Event::Avatar { session, bytes },
                    Chunk::Failed(reason) => Event::AvatarFailed(reason),
                }
            }
            Ok(m @ Message { body: Body::Rejected { id, .. }, .. }) => {
                let Body::Rejected { reason, .. } = &m.body else { unreachable!() };
                let ours = shared.fetch.lock().ok().is_some_and(|mut f| {
                    let ours = f.as_ref().is_some_and(|f| f.id == id);
                    if ours {
                        *f = None;
                    }
                    ours
                });
                if ours {
                    Event::AvatarFailed(format!("the daemon sent no avatar: {reason}"))
                } else {
                    Event::Message(m)
                }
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

enum Chunk {
    /// Not the fetch in flight (an old one's late reply).
    NotOurs,
    /// Appended; the next chunk is asked for.
    More,
    Whole(Vec<u8>),
    Failed(String),
}

/// The most an avatar file may be: a booth's GLB is a few MB; this bounds what a confused daemon can make the UI
/// hold.
const MAX_AVATAR_BYTES: u64 = 256 << 20;

fn avatar_chunk(shared: &Shared, id: u64, offset: u64, total: u64, data: &str) -> Chunk {
    let Ok(mut guard) = shared.fetch.lock() else { return Chunk::NotOurs };
    let Some(fetch) = guard.as_mut().filter(|f| f.id == id) else { return Chunk::NotOurs };
    let failed = |guard: &mut Option<Fetch>, why: String| {
        *guard = None;
        Chunk::Failed(why)
    };
    let have = fetch.bytes.len() as u64;
    if offset != have || total > MAX_AVATAR_BYTES {
        return failed(&mut guard, format!("avatar chunk at {offset} of {total}, expected {have}"));
    }
    let chunk = match base64_decode(data) {
        Ok(c) => c,
        Err(e) => return failed(&mut guard, format!("avatar chunk: {e}")),
    };
    if chunk.is_empty() && offset < total {
        return failed(&mut guard, format!("an empty avatar chunk at {offset} of {total}"));
    }
    let Some(fetch) = guard.as_mut() else { return Chunk::NotOurs };
    fetch.bytes.extend_from_slice(&chunk);
    let have = fetch.bytes.len() as u64;
    if have > total {
        return failed(&mut guard, format!("{have} avatar bytes for a file of {total}"));
    }
    if have == total {
        return Chunk::Whole(guard.take().map(|f| f.bytes).unwrap_or_default());
    }
    // The next request goes out with the lock held, so its reply finds the new id.
    let next = shared.send(Command::Avatar { offset: have });
    match (next, guard.as_mut()) {
        (Some(next), Some(f)) => {
            f.id = next;
            Chunk::More
        }
        _ => failed(&mut guard, "the connection ended during the avatar's fetch".into()),
    }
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
    use lifelike_api::{AVATAR_CHUNK, base64};
    use std::os::unix::net::UnixListener;

    /// A stand-in daemon on a socket: answers `avatar` requests with chunks of `file` (or refuses), and counts them.
    fn daemon(dir: &Path, file: Vec<u8>, refuse_at: Option<u64>) -> (PathBuf, std::thread::JoinHandle<usize>) {
        let path = dir.join("d.sock");
        let listener = UnixListener::bind(&path).unwrap();
        let handle = std::thread::spawn(move || {
            let (stream, _) = listener.accept().unwrap();
            let mut writer = stream.try_clone().unwrap();
            let mut requests = 0;
            for line in BufReader::new(stream).lines() {
                let Ok(line) = line else { break };
                let r = lifelike_api::parse_request(line.as_bytes()).unwrap();
                let Command::Avatar { offset } = r.command else { continue };
                requests += 1;
                let body = if Some(offset) == refuse_at {
                    Body::Rejected { id: r.id, reason: "the stick is gone".into() }
                } else {
                    let end = (offset as usize + AVATAR_CHUNK).min(file.len());
                    let data_base64 = base64(&file[offset as usize..end]);
                    Body::AvatarChunk { id: r.id, session: 9, offset, total: file.len() as u64, data_base64 }
                };
                writer.write_all(Message::new(body).to_line().as_bytes()).unwrap();
            }
            requests
        });
        (path, handle)
    }

    fn next_avatar_event(c: &Client) -> Event {
        loop {
            if let e @ (Event::Avatar { .. } | Event::AvatarFailed(_)) =
                c.wait(Duration::from_secs(10)).expect("an event")
            {
                return e;
            }
        }
    }

    #[test]
    fn the_avatar_arrives_whole_in_chunks_and_a_refusal_is_an_event() {
        let dir = std::env::temp_dir().join(format!("lifelike-ui-client-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file: Vec<u8> = (0..2 * AVATAR_CHUNK + 1234).map(|i| (i * 7 % 251) as u8).collect();
        let (socket, served) = daemon(&dir, file.clone(), None);
        let c = Client::start(&socket, None);
        while !c.connected() {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(c.fetch_avatar());
        assert_eq!(next_avatar_event(&c), Event::Avatar { session: 9, bytes: file.clone() });
        drop(c);
        assert_eq!(served.join().unwrap(), 3, "three chunks, each asked for once");

        std::fs::remove_file(&socket).unwrap();
        let (socket, _served) = daemon(&dir, file, Some(AVATAR_CHUNK as u64));
        let c = Client::start(&socket, None);
        while !c.connected() {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(c.fetch_avatar());
        match next_avatar_event(&c) {
            Event::AvatarFailed(reason) => assert!(reason.contains("the stick is gone"), "{reason}"),
            e => panic!("{e:?}"),
        }
        drop(c);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
