//! The automatic guest (`lifelike kiosk --auto-guests N`): a client of the same API the UI uses. Each guest
//! starts, consents, waits for the pose guide, captures, waits for the avatar, exports it and checks the file on
//! the stick; the summary has per guest the outcome, the time spent in each state, which avatar was written, RSS
//! and open descriptors, and (with `GLTF_VALIDATOR_MODULE` set) what the Khronos glTF-Validator found in each file
//! (with `export.format = "both"` the GLB the daemon names and the VRM beside it).

use super::api::{Body, Command, Message, Request, State, parse_message};
use lifelike_core::export::Format;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::time::{Duration, Instant};

pub struct Client {
    stream: UnixStream,
    reader: BufReader<UnixStream>,
    next_id: u64,
    /// Messages read while waiting for a reply, handed out by `next` in order.
    pending: std::collections::VecDeque<Message>,
}

impl Client {
    pub fn connect(socket: &Path) -> Result<Client, String> {
        let stream = UnixStream::connect(socket).map_err(|e| format!("cannot connect to {}: {e}", socket.display()))?;
        let reader = BufReader::new(stream.try_clone().map_err(|e| e.to_string())?);
        Ok(Client { stream, reader, next_id: 1, pending: Default::default() })
    }

    pub fn send(&mut self, command: Command) -> Result<u64, String> {
        let id = self.next_id;
        self.next_id += 1;
        self.stream.write_all(Request::new(id, command).to_line().as_bytes()).map_err(|e| format!("send: {e}"))?;
        Ok(id)
    }

    /// The next message, or an error after `timeout`.
    pub fn next(&mut self, timeout: Duration) -> Result<Message, String> {
        if let Some(m) = self.pending.pop_front() {
            return Ok(m);
        }
        self.read(timeout)
    }

    fn read(&mut self, timeout: Duration) -> Result<Message, String> {
        self.stream.set_read_timeout(Some(timeout.max(Duration::from_millis(1)))).map_err(|e| e.to_string())?;
        let mut line = String::new();
        match self.reader.read_line(&mut line) {
            Ok(0) => Err("the daemon closed the connection".into()),
            Ok(_) => parse_message(line.trim_end()),
            Err(e) => Err(format!("no message within {timeout:?}: {e}")),
        }
    }

    /// Reads until a state message satisfies `want`; returns it and its session.
    pub fn wait_state(
        &mut self,
        timeout: Duration,
        mut want: impl FnMut(&State) -> bool,
    ) -> Result<(Option<u64>, State), String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(format!("no wanted state within {timeout:?}"));
            }
            if let Body::State { session, state, .. } = self.next(left)?.body
                && want(&state)
            {
                return Ok((session, state));
            }
        }
    }

    /// Sends a command and waits for its acceptance (state messages in between are skipped).
    pub fn command(&mut self, command: Command, timeout: Duration) -> Result<Option<Body>, String> {
        let id = self.send(command)?;
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let m = self.read(left)?;
            match m.body {
                Body::Accepted { id: i } if i == id => return Ok(None),
                Body::Rejected { id: i, reason } if i == id => return Err(format!("rejected: {reason}")),
                b @ (Body::Status { id: i, .. } | Body::AvatarChunk { id: i, .. }) if i == id => return Ok(Some(b)),
                _ => self.pending.push_back(m),
            }
        }
    }

    /// The current visit's avatar file through the API, chunk by chunk: (session, bytes).
    pub fn fetch_avatar(&mut self, timeout: Duration) -> Result<(u64, Vec<u8>), String> {
        let mut bytes = Vec::new();
        loop {
            let offset = bytes.len() as u64;
            match self.command(Command::Avatar { offset }, timeout)? {
                Some(Body::AvatarChunk { session, offset: o, total, data_base64, .. }) => {
                    if o != offset {
                        return Err(format!("asked for bytes from {offset}, got them from {o}"));
                    }
                    let chunk = super::api::base64_decode(&data_base64)?;
                    if chunk.is_empty() && offset < total {
                        return Err(format!("an empty chunk at {offset} of {total}"));
                    }
                    bytes.extend_from_slice(&chunk);
                    if bytes.len() as u64 >= total {
                        if bytes.len() as u64 > total {
                            return Err(format!("{} bytes for a file of {total}", bytes.len()));
                        }
                        return Ok((session, bytes));
                    }
                }
                other => return Err(format!("no avatar chunk: {other:?}")),
            }
        }
    }
}

pub struct Summary {
    pub json: serde_json::Value,
    pub report: String,
    pub failures: u64,
}

fn validate_glb(bytes: &[u8]) -> Result<(), String> {
    let g = gltf::Gltf::from_slice(bytes).map_err(|e| e.to_string())?;
    if g.meshes().count() == 0 || g.skins().count() == 0 || g.animations().count() == 0 {
        return Err("the GLB lacks a mesh, a skin or animations".into());
    }
    Ok(())
}

/// The files of one export: the one the daemon names in `done` and, with format both, the VRM beside it (same
/// name, `.vrm`).
fn exported_files(file: &str, format: Format) -> Vec<String> {
    let mut files = vec![file.to_string()];
    if format == Format::Both {
        files.push(format!("{}.vrm", file.strip_suffix(".glb").unwrap_or(file)));
    }
    files
}

/// Drives `guests` visits, then reports. The daemon must be listening on `socket`; `format` is its
/// `export.format`. With `real_avatars` each exported file is checked as glTF and then removed from the stick
/// (the guest took it home), so a long soak does not fill the stick; without, files are only checked to be there.
pub fn run(
    socket: &Path,
    guests: u64,
    stick: Option<&Path>,
    spool: &Path,
    real_avatars: bool,
    format: Format,
) -> Result<Summary, String> {
    let long = Duration::from_secs(600);
    let mut c = Client::connect(socket)?;
    let mut rows = Vec::new();
    let mut rss_at = serde_json::Map::new();
    let fds_start = super::open_fds();
    let mut failures = 0;
    let validator = if real_avatars { super::gltf_validator::module_from_env() } else { None };
    let (mut validator_errors, mut validator_warnings, mut validator_runs) = (0u64, 0u64, 0u64);
    for guest in 1..=guests {
        c.wait_state(long, |s| *s == State::Attract)?;
        let mut times = serde_json::Map::new();
        let mut mark = Instant::now();
        let mut lap = |name: &str, times: &mut serde_json::Map<String, serde_json::Value>| {
            times.insert(name.into(), (mark.elapsed().as_secs_f64() * 1e3).round().into());
            mark = Instant::now();
        };
        c.command(Command::Start, long)?;
        let (session, _) = c.wait_state(long, |s| *s == State::Consent)?;
        c.command(Command::Consent, long)?;
        lap("consent", &mut times);
        // Wait for a ready pose guide; after a few looks without one, capture anyway and say so.
        let mut looks = 0;
        let (_, s) = c.wait_state(long, |s| match s {
            State::LivePreview { guide: Some(g) } if g.ready() => true,
            State::LivePreview { .. } => {
                looks += 1;
                looks > 20
            }
            _ => true,
        })?;
        let pose_ready = matches!(s, State::LivePreview { guide: Some(g) } if g.ready());
        lap("live_preview", &mut times);
        let outcome = (|| -> Result<(String, u64, Option<String>), String> {
            c.command(Command::Capture, long)?;
            c.wait_state(long, |s| matches!(s, State::Capture))?;
            lap("countdown", &mut times);
            c.wait_state(long, |s| !matches!(s, State::Capture))?;
            lap("capture", &mut times);
            let (_, s) = c.wait_state(long, |s| !matches!(s, State::Processing { .. }))?;
            lap("processing", &mut times);
            let State::Preview { glb_bytes } = s else { return Err(format!("after processing: {}", s.name())) };
            let avatar = match c.command(Command::Status, long)? {
                Some(Body::Status { status, .. }) => status.avatar,
                _ => None,
            };
            // The file as a front end sees it (over the socket, not from the spool folder it may not read).
            let (of, previewed) = c.fetch_avatar(long)?;
            if previewed.len() as u64 != glb_bytes || Some(of) != session {
                return Err(format!("preview sent {} bytes of visit {of}, announced {glb_bytes}", previewed.len()));
            }
            c.command(Command::Export, long)?;
            let (_, s) = c.wait_state(long, |s| !matches!(s, State::Export))?;
            lap("export", &mut times);
            let State::Done { file, .. } = s else { return Err(format!("after export: {}", s.name())) };
            // Done sends the file read back from the stick: the same bytes.
            if c.fetch_avatar(long)?.1 != previewed {
                return Err(format!("{file}: the stick's copy sent over the API differs from the preview's"));
            }
            c.command(Command::Dismiss, long)?;
            Ok((file, glb_bytes, avatar))
        })();
        let row = match outcome {
            Ok((file, glb_bytes, avatar)) => {
                // Each file as it is on the stick: parsed as glTF, then the Khronos validator; its errors fail the
                // guest, warnings are counted (the soak asserts none of either).
                let mut checked = Vec::new();
                for name in exported_files(&file, format) {
                    let bytes =
                        stick.map(|d| std::fs::read(d.join(&name))).transpose().map_err(|e| format!("{name}: {e}"))?;
                    let mut validated = bytes.as_deref().map(|b| if real_avatars { validate_glb(b) } else { Ok(()) });
                    let khronos = match (&validator, stick) {
                        (Some(module), Some(d)) => {
                            let findings = super::gltf_validator::validate(module, &d.join(&name));
                            match &findings {
                                Ok(f) => {
                                    validator_runs += 1;
                                    validator_errors += f.errors;
                                    validator_warnings += f.warnings;
                                    if f.errors > 0 && matches!(validated, Some(Ok(()))) {
                                        validated = Some(Err(format!("glTF-Validator: {}", f.messages.join("; "))));
                                    }
                                }
                                Err(e) => validated = Some(Err(e.clone())),
                            }
                            match findings {
                                Ok(f) => serde_json::json!({"errors": f.errors, "warnings": f.warnings,
                                    "infos": f.infos, "hints": f.hints, "messages": f.messages}),
                                Err(e) => serde_json::json!({"failed": e}),
                            }
                        }
                        _ => serde_json::Value::Null,
                    };
                    if let Some(d) = stick.filter(|_| real_avatars) {
                        let _ = std::fs::remove_file(d.join(&name));
                    }
                    checked.push((name, validated, khronos));
                }
                let valid = checked.iter().all(|c| matches!(c.1, Some(Ok(()))));
                if !valid {
                    failures += 1;
                }
                let error = checked.iter().find_map(|c| c.1.clone().and_then(|v| v.err()));
                let files: Vec<serde_json::Value> = checked
                    .iter()
                    .map(|(name, validated, khronos)| {
                        serde_json::json!({"file": name, "valid": matches!(validated, Some(Ok(()))),
                            "validator": khronos})
                    })
                    .collect();
                serde_json::json!({
                    "guest": guest, "session": session, "outcome": "exported", "file": file, "glb_bytes": glb_bytes,
                    "glb_valid": valid, "glb_error": error, "pose_ready": pose_ready, "avatar": avatar,
                    "validator": checked[0].2, "files": files,
                    "ms": times, "rss_kb": super::rss_kb(), "open_fds": super::open_fds(),
                })
            }
            Err(e) => {
                failures += 1;
                let _ = c.send(Command::Delete);
                serde_json::json!({"guest": guest, "session": session, "outcome": "failed", "error": e, "ms": times,
                    "rss_kb": super::rss_kb(), "open_fds": super::open_fds()})
            }
        };
        if guest == 20 || guest == guests || guest == 1 {
            rss_at.insert(guest.to_string(), super::rss_kb().into());
        }
        rows.push(row);
    }
    c.wait_state(long, |s| *s == State::Attract)?;
    let status = match c.command(Command::Status, long)? {
        Some(Body::Status { status, .. }) => status,
        _ => return Err("no status reply".into()),
    };
    let spool_left: u64 = std::fs::read_dir(spool).map(|d| d.count() as u64).unwrap_or(0);
    let fds_end = super::open_fds();
    let rss = |k: u64| rss_at.get(&k.to_string()).and_then(|v| v.as_u64());
    let mut report = format!(
        "{guests} automatic guests: {} exported and validated, {failures} failed; exports counted {}\n",
        guests - failures,
        status.exports
    );
    for k in [1, 20, guests] {
        if let Some(r) = rss(k) {
            report += &format!("RSS at guest {k}: {:.1} MB\n", r as f64 / 1024.0);
        }
    }
    if let (Some(a), Some(b)) = (rss(20), rss(guests)) {
        report += &format!("RSS change from guest 20 to {guests}: {:+.1}%\n", 100.0 * (b as f64 - a as f64) / a as f64);
    }
    report += &match &validator {
        Some(_) => format!(
            "glTF-Validator: {validator_runs} files, {validator_errors} errors, {validator_warnings} warnings\n"
        ),
        None => "glTF-Validator: not run (GLTF_VALIDATOR_MODULE is not set)\n".into(),
    };
    report += &format!("avatars: {} clothed, {} body prior\n", status.clothed_avatars, status.body_prior_avatars);
    report += &format!(
        "open fds: {fds_start} at the start, {fds_end} at the end; spool: {} folders, {} files, {} bytes left",
        spool_left, status.spool_files, status.spool_bytes
    );
    let json = serde_json::json!({
        "guests": rows, "failures": failures, "rss_kb_at": rss_at, "open_fds_start": fds_start,
        "open_fds_end": fds_end, "spool_folders_left": spool_left, "spool_files_left": status.spool_files,
        "spool_bytes_left": status.spool_bytes, "exports": status.exports,
        "clothed_avatars": status.clothed_avatars, "body_prior_avatars": status.body_prior_avatars,
        "validator": validator.as_ref().map(|_| serde_json::json!({"files": validator_runs,
            "errors": validator_errors, "warnings": validator_warnings})),
    });
    Ok(Summary { json, report, failures })
}
