//! The local API between the kiosk daemon and its front end: one JSON object per line over a Unix socket, every
//! object carrying the schema version `v`. This module depends on serde alone so that the UI crate can depend
//! on it (or it can move into its own crate) without pulling in the daemon.
//!
//! Client -> daemon: [`Request`]. Daemon -> client: [`Message`] (replies to requests and a stream of events,
//! starting with the current state on connect). A line that is not valid JSON, has another version, or is longer
//! than [`MAX_LINE`] gets one [`Body::ProtocolError`] and the connection is closed.

use serde::{Deserialize, Serialize};

/// The schema version. A change that old clients cannot read bumps it.
pub const VERSION: u32 = 1;
/// The longest line either side sends (preview frames included), bytes without the newline.
pub const MAX_LINE: usize = 256 * 1024;

/// The states of a visit. The daemon's state machine runs on exactly this enum, so what the UI shows is the state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum State {
    /// Nobody is in the booth: the attract loop.
    Attract,
    /// A guest pressed start; the privacy notice waits for their consent.
    Consent,
    /// The camera's view with a pose guide; `guide` is None until the first frame was looked at.
    LivePreview {
        guide: Option<PoseGuide>,
    },
    Countdown {
        seconds_left: u32,
    },
    Capture,
    Processing {
        stage: String,
        progress: f32,
        eta_ms: u64,
    },
    /// The avatar is ready: export it, retake, or delete.
    Preview {
        glb_bytes: u64,
    },
    Export,
    /// The file is on the stick, verified and flushed; `safe_to_remove` once the stick is unmounted or synced.
    Done {
        file: String,
        safe_to_remove: bool,
    },
    Error {
        cause: ErrorCause,
        message: String,
    },
}

impl State {
    /// The state's name without its data (journal rows, logs).
    pub fn name(&self) -> &'static str {
        match self {
            State::Attract => "attract",
            State::Consent => "consent",
            State::LivePreview { .. } => "live_preview",
            State::Countdown { .. } => "countdown",
            State::Capture => "capture",
            State::Processing { .. } => "processing",
            State::Preview { .. } => "preview",
            State::Export => "export",
            State::Done { .. } => "done",
            State::Error { cause, .. } => match cause {
                ErrorCause::CameraLost => "error_camera_lost",
                ErrorCause::NoStick => "error_no_stick",
                ErrorCause::StickFull => "error_stick_full",
                ErrorCause::StickPulled => "error_stick_pulled",
                ErrorCause::ReconstructionFailed => "error_reconstruction_failed",
            },
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCause {
    CameraLost,
    NoStick,
    StickFull,
    StickPulled,
    ReconstructionFailed,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Distance {
    TooClose,
    Good,
    TooFar,
}

/// What the live preview tells the guest about their pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseGuide {
    pub person_found: bool,
    pub feet_in_frame: bool,
    pub arms_in_a_pose: bool,
    pub distance: Distance,
}

impl PoseGuide {
    pub fn ready(&self) -> bool {
        self.person_found && self.feet_in_frame && self.arms_in_a_pose && self.distance == Distance::Good
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Request {
    pub v: u32,
    /// Echoed in the reply so a client can match them.
    #[serde(default)]
    pub id: u64,
    #[serde(flatten)]
    pub command: Command,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Command {
    Start,
    Consent,
    Decline,
    Capture,
    Retake,
    Export,
    Delete,
    /// Leave an error state the way it offers (retry for a stick error).
    Dismiss,
    /// The operator's view: counters, spool, stick.
    Status,
    /// The operator empties the spool (refused while a guest is in a session).
    WipeSpool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Message {
    pub v: u32,
    #[serde(flatten)]
    pub body: Body,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Body {
    /// The state changed (or, on connect, what it is); `session` is the journal's id of the visit.
    State {
        session: Option<u64>,
        state: State,
        timeout_ms: Option<u64>,
    },
    /// A small JPEG of the live view, base64.
    PreviewFrame {
        width: u32,
        height: u32,
        jpeg_base64: String,
    },
    Accepted {
        id: u64,
    },
    Rejected {
        id: u64,
        reason: String,
    },
    Status {
        id: u64,
        status: OperatorStatus,
    },
    /// The line could not be read; the daemon closes the connection after this.
    ProtocolError {
        reason: String,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OperatorStatus {
    pub state: State,
    pub session: Option<u64>,
    pub guests: u64,
    pub exports: u64,
    pub failures: u64,
    pub retakes: u64,
    pub walk_aways: u64,
    /// Avatars written with the geometry stage's clothed surface, and with the body prior (stage off or failed).
    #[serde(default)]
    pub clothed_avatars: u64,
    #[serde(default)]
    pub body_prior_avatars: u64,
    /// The current (or last) visit's avatar: "clothed (...)" or "body prior (reason)".
    #[serde(default)]
    pub avatar: Option<String>,
    pub spool_files: u64,
    pub spool_bytes: u64,
    /// The stick's folder and free bytes, when one is there.
    pub stick: Option<(String, u64)>,
    pub uptime_s: u64,
    pub rss_kb: u64,
    pub open_fds: u64,
    pub clients: u64,
}

impl Request {
    pub fn new(id: u64, command: Command) -> Request {
        Request { v: VERSION, id, command }
    }

    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self).expect("a request always serialises");
        s.push('\n');
        s
    }
}

impl Message {
    pub fn new(body: Body) -> Message {
        Message { v: VERSION, body }
    }

    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self).expect("a message always serialises");
        s.push('\n');
        s
    }
}

/// Reads one line as a request, checking the version first so an unknown version gets a clear reason.
pub fn parse_request(line: &[u8]) -> Result<Request, String> {
    if line.len() > MAX_LINE {
        return Err(format!("line of {} bytes is over the limit of {MAX_LINE}", line.len()));
    }
    let value: serde_json::Value = serde_json::from_slice(line).map_err(|e| format!("not JSON: {e}"))?;
    match value.get("v").and_then(serde_json::Value::as_u64) {
        Some(v) if v == VERSION as u64 => {}
        Some(v) => return Err(format!("schema version {v} is not supported (this daemon speaks {VERSION})")),
        None => return Err("missing schema version `v`".into()),
    }
    serde_json::from_value(value).map_err(|e| format!("not a request: {e}"))
}

/// Reads one line from the daemon.
pub fn parse_message(line: &str) -> Result<Message, String> {
    let message: Message = serde_json::from_str(line).map_err(|e| format!("not a message: {e}"))?;
    if message.v != VERSION {
        return Err(format!("schema version {} is not supported (this client speaks {VERSION})", message.v));
    }
    Ok(message)
}

/// Standard base64 (RFC 4648) for preview frames; small enough not to need a crate.
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let n =
            (chunk[0] as u32) << 16 | (*chunk.get(1).unwrap_or(&0) as u32) << 8 | *chunk.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_round_trip_and_versions_are_checked() {
        let line = Request::new(7, Command::Export).to_line();
        assert_eq!(line, "{\"v\":1,\"id\":7,\"cmd\":\"export\"}\n");
        assert_eq!(parse_request(line.trim_end().as_bytes()).unwrap(), Request::new(7, Command::Export));
        assert!(parse_request(b"{\"v\":2,\"cmd\":\"export\"}").unwrap_err().contains("version 2"));
        assert!(parse_request(b"{\"v\":1,\"cmd\":\"fly\"}").unwrap_err().contains("not a request"));
        let m = Message::new(Body::State {
            session: Some(3),
            state: State::Processing { stage: "fit".into(), progress: 0.5, eta_ms: 900 },
            timeout_ms: None,
        });
        assert_eq!(parse_message(m.to_line().trim_end()).unwrap(), m);
    }

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (input, expected) in [("", ""), ("f", "Zg=="), ("fo", "Zm8="), ("foo", "Zm9v"), ("foobar", "Zm9vYmFy")] {
            assert_eq!(base64(input.as_bytes()), expected);
        }
    }
}
