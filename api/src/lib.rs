//! The local API between the kiosk daemon and its front end: one JSON object per line over a Unix socket, every
//! object carrying the schema version `v`. A crate of its own with serde alone, so that a front end (the
//! touchscreen UI, an operator's tool) links these types and not the daemon.
//!
//! Client -> daemon: [`Request`]. Daemon -> client: [`Message`] (replies to requests and a stream of events,
//! starting with the current state on connect). A line that is not valid JSON, has another version, or is longer
//! than [`MAX_LINE`] gets one [`Body::ProtocolError`] and the connection is closed.

use serde::{Deserialize, Serialize};

/// The schema version. A change that old clients cannot read bumps it. 2: stage keys, time left, the avatar over
/// the socket, keep-alive, the guest's skeleton, health and shutdown.
pub const VERSION: u32 = 2;
/// Where the daemon listens unless its config says otherwise (`[api] socket`).
pub const DEFAULT_SOCKET: &str = "/run/lifelike/kiosk.sock";
/// The socket's name inside a sandbox folder (`lifelike kiosk --dir`).
pub const SANDBOX_SOCKET: &str = "kiosk.sock";
/// The most bytes of a file one [`Body::AvatarChunk`] carries: base64 of it stays under [`MAX_LINE`].
pub const AVATAR_CHUNK: usize = 3 * 60 * 1024;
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
    /// `progress`: of the whole reconstruction, 0 to 1; `eta_ms`: 0 while the daemon cannot tell yet.
    Processing {
        stage: ProcessingStage,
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
    /// Whether the state waits for the guest: its timeout is a walk-away, which [`Command::KeepAlive`] restarts.
    pub fn waits_for_guest(&self) -> bool {
        matches!(
            self,
            State::Consent
                | State::LivePreview { .. }
                | State::Preview { .. }
                | State::Done { .. }
                | State::Error {
                    cause: ErrorCause::ReconstructionFailed
                        | ErrorCause::NoStick
                        | ErrorCause::StickFull
                        | ErrorCause::StickPulled,
                    ..
                }
        )
    }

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

/// What the reconstruction is doing: a key for the screen's wording, in the order the stages run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProcessingStage {
    Starting,
    /// Person mask, landmarks and the body model fitted to them.
    BodyFit,
    /// TeCH's geometry stage: the clothed shape.
    Geometry,
    /// TeCH's texture stage: the colours, the unseen side included.
    Texture,
    /// The rigged, animated file written.
    Encode,
}

impl ProcessingStage {
    pub fn name(self) -> &'static str {
        match self {
            ProcessingStage::Starting => "starting",
            ProcessingStage::BodyFit => "body fit",
            ProcessingStage::Geometry => "clothed shape",
            ProcessingStage::Texture => "colours",
            ProcessingStage::Encode => "writing the file",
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
    /// The guest's own skeleton in the preview frame, [`SKELETON_POINTS`] in order: x and y as fractions of the
    /// frame's width and height (y down), then the detector's visibility 0-1. None: nobody found.
    #[serde(default)]
    pub skeleton: Option<[[f32; 3]; SKELETON_POINTS.len()]>,
}

/// The points of [`PoseGuide::skeleton`], BlazePose's names.
pub const SKELETON_POINTS: [&str; 13] = [
    "nose",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// The bones to draw between [`SKELETON_POINTS`] (indices).
pub const SKELETON_BONES: [(usize, usize); 12] =
    [(1, 2), (1, 3), (3, 5), (2, 4), (4, 6), (1, 7), (2, 8), (7, 8), (7, 9), (9, 11), (8, 10), (10, 12)];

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
    /// The guest is still there (touching the screen, turning the avatar): the state's walk-away timeout starts
    /// again. Accepted in the states that wait for the guest, rejected elsewhere.
    KeepAlive,
    /// Up to [`AVATAR_CHUNK`] bytes of the current visit's avatar from `offset`: the spool's file in preview,
    /// the file read back from the stick once done. Replied to with [`Body::AvatarChunk`].
    Avatar {
        #[serde(default)]
        offset: u64,
    },
    /// The operator's view: counters, spool, stick, health, the last errors.
    Status,
    /// The operator empties the spool (refused while a guest is in a session).
    WipeSpool,
    /// The operator stops the daemon (refused while a guest is in a session); with `power_off` the daemon then
    /// runs the config's `power_off_command`.
    Shutdown {
        #[serde(default)]
        power_off: bool,
    },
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
    /// The state changed (or, on connect, what it is); `session` is the journal's id of the visit;
    /// `time_left_ms`: how long until the state times out, counted from this message (a client that connects
    /// late or a keep-alive gets what is really left).
    State {
        session: Option<u64>,
        state: State,
        time_left_ms: Option<u64>,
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
    /// Part of the avatar file ([`Command::Avatar`]): `data_base64` holds bytes `offset..` of `total`.
    AvatarChunk {
        id: u64,
        session: u64,
        offset: u64,
        total: u64,
        data_base64: String,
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
    /// One row per part of the booth, in a fixed order.
    #[serde(default)]
    pub health: Vec<Health>,
    /// The newest errors, newest first (at most [`LAST_ERRORS`]).
    #[serde(default)]
    pub last_errors: Vec<LoggedError>,
}

/// How many errors the status keeps.
pub const LAST_ERRORS: usize = 8;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// The camera (and the DepthAI sidecar, for an OAK-D).
    Camera,
    /// Where the geometry stage runs: a GPU, or the CPU.
    Gpu,
    /// The disk the spool and journal are on.
    Disk,
    Stick,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Health {
    pub part: Part,
    pub ok: bool,
    /// What the daemon knows, in a line (device, last frame, free bytes...).
    pub detail: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoggedError {
    /// Seconds since the Unix epoch.
    pub at_s: u64,
    pub session: Option<u64>,
    pub message: String,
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

/// Standard base64 (RFC 4648) for preview frames and avatar chunks; small enough not to need a crate.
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

/// Standard base64 (RFC 4648, with padding), the inverse of [`base64`].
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
    if !bytes.len().is_multiple_of(4) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_round_trip_and_versions_are_checked() {
        let line = Request::new(7, Command::Export).to_line();
        assert_eq!(line, "{\"v\":2,\"id\":7,\"cmd\":\"export\"}\n");
        assert_eq!(parse_request(line.trim_end().as_bytes()).unwrap(), Request::new(7, Command::Export));
        assert!(parse_request(b"{\"v\":1,\"cmd\":\"export\"}").unwrap_err().contains("version 1"));
        assert!(parse_request(b"{\"v\":2,\"cmd\":\"fly\"}").unwrap_err().contains("not a request"));
        // Fields a client may leave out.
        let chunk = parse_request(b"{\"v\":2,\"cmd\":\"avatar\"}").unwrap();
        assert_eq!(chunk.command, Command::Avatar { offset: 0 });
        let m = Message::new(Body::State {
            session: Some(3),
            state: State::Processing { stage: ProcessingStage::Geometry, progress: 0.5, eta_ms: 900 },
            time_left_ms: None,
        });
        assert_eq!(parse_message(m.to_line().trim_end()).unwrap(), m);
    }

    #[test]
    fn a_whole_avatar_chunk_fits_in_one_line() {
        let data = vec![0xffu8; AVATAR_CHUNK];
        let m = Message::new(Body::AvatarChunk {
            id: u64::MAX,
            session: u64::MAX,
            offset: u64::MAX,
            total: u64::MAX,
            data_base64: base64(&data),
        });
        assert!(m.to_line().len() - 1 <= MAX_LINE, "{} bytes", m.to_line().len());
    }

    #[test]
    fn skeleton_bones_join_named_points() {
        for (a, b) in SKELETON_BONES {
            assert!(a < SKELETON_POINTS.len() && b < SKELETON_POINTS.len() && a != b);
        }
        let g = PoseGuide {
            person_found: true,
            feet_in_frame: true,
            arms_in_a_pose: true,
            distance: Distance::Good,
            skeleton: Some([[0.5, 0.25, 1.0]; SKELETON_POINTS.len()]),
        };
        let line = serde_json::to_string(&g).unwrap();
        assert_eq!(serde_json::from_str::<PoseGuide>(&line).unwrap(), g);
    }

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

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (input, expected) in [("", ""), ("f", "Zg=="), ("fo", "Zm8="), ("foo", "Zm9v"), ("foobar", "Zm9vYmFy")] {
            assert_eq!(base64(input.as_bytes()), expected);
        }
    }
}
