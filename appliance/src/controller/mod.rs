//! The booth's side of the button-and-light controller (`firmware/`): find it, keep talking to it through unplugs,
//! turn its button events into booth commands and show the booth's state on its ring.
//!
//! The reports are `lifelike_firmware::protocol`'s, the same code the firmware runs. A controller that is missing,
//! unplugged or of another protocol version is a warning ([`Notice`]), never an error: the touchscreen works alone.
//!
//! The daemon owns one [`ControllerLink`] and calls [`ControllerLink::poll`] every few tens of milliseconds with
//! its monotonic clock; the link sends the ring's state when it changes and as a keep-alive well inside the
//! firmware's host watchdog.

pub mod hid;
pub mod sim;

use std::fmt;

pub use lifelike_firmware::protocol::{
    BoothState, ButtonEvent, DecodeError, EventKind, FirmwareVersion, InputReport, OutputReport, PROTOCOL_VERSION,
};

/// What a button asks of the booth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BoothCommand {
    /// Begin a visit (from Ready or Done), or clear an error (staff's long press).
    Start,
    /// Take the photo now, skipping the rest of the countdown.
    Capture,
    /// Write the last avatar to the stick again.
    Export,
}

/// The meaning of a gesture in a booth state; `None`: nothing to do (a press while the booth is working).
/// Every button means the same; the board may wire several (a guest button and a staff button inside the booth).
pub fn command_for(event: ButtonEvent, state: BoothState) -> Option<BoothCommand> {
    use BoothState as S;
    use EventKind as K;
    match (event.kind, state) {
        (K::Press | K::DoublePress, S::Ready | S::Done) => Some(BoothCommand::Start),
        (K::Press | K::DoublePress, S::Countdown) => Some(BoothCommand::Capture),
        (K::LongPress, S::Done) => Some(BoothCommand::Export),
        (K::LongPress, S::Error) => Some(BoothCommand::Start),
        _ => None,
    }
}

/// What the ring should show.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Light {
    pub state: BoothState,
    /// Percent, for `Working` (clamped to 100).
    pub progress: u8,
    /// Seconds, for `Countdown` (at least 1 is sent).
    pub countdown_s: u8,
}

impl Light {
    pub const fn of(state: BoothState) -> Self {
        Light { state, progress: 0, countdown_s: 0 }
    }

    pub const fn countdown(seconds: u8) -> Self {
        Light { state: BoothState::Countdown, progress: 0, countdown_s: seconds }
    }

    pub const fn working(progress: u8) -> Self {
        Light { state: BoothState::Working, progress, countdown_s: 0 }
    }

    /// The output report for this light: always one the firmware accepts.
    pub fn report(self, brightness: u8) -> OutputReport {
        let countdown_s = if self.state == BoothState::Countdown { self.countdown_s.max(1) } else { self.countdown_s };
        OutputReport { state: self.state, progress: self.progress.min(100), brightness, countdown_s }
    }
}

/// A way to the controller: USB HID through hidapi, or the simulated controller in tests.
pub trait ControllerTransport {
    /// Opens the controller if it is there: `Ok(false)` when it is not (not an error).
    fn connect(&mut self) -> Result<bool, LinkError>;
    /// Writes one output report (report id first).
    fn send(&mut self, report: &[u8]) -> Result<(), LinkError>;
    /// The next input report the controller sent (report id first), without waiting; `None` when there is none.
    fn receive(&mut self) -> Result<Option<Vec<u8>>, LinkError>;
    /// Closes the device after an error, so the next `connect` opens it afresh.
    fn disconnect(&mut self);
}

/// A boxed transport is one, so the daemon can pick hidapi or the simulator from its config at run time.
impl<T: ControllerTransport + ?Sized> ControllerTransport for Box<T> {
    fn connect(&mut self) -> Result<bool, LinkError> {
        (**self).connect()
    }
    fn send(&mut self, report: &[u8]) -> Result<(), LinkError> {
        (**self).send(report)
    }
    fn receive(&mut self) -> Result<Option<Vec<u8>>, LinkError> {
        (**self).receive()
    }
    fn disconnect(&mut self) {
        (**self).disconnect()
    }
}

/// The transport failed; the link treats every failure as an unplug and reconnects.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LinkError(pub String);

impl fmt::Display for LinkError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for LinkError {}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkConfig {
    /// How often to look for a missing controller.
    pub retry_ms: u64,
    /// The state is re-sent this often; the firmware's watchdog (3 s by default) must be several times longer.
    pub keepalive_ms: u64,
    pub brightness: u8,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig { retry_ms: 1000, keepalive_ms: 500, brightness: 200 }
    }
}

/// Something for the booth's log. None of these stops the booth.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Notice {
    Connected {
        firmware: Option<FirmwareVersion>,
    },
    /// Said once until the controller appears: the booth runs on the touchscreen alone.
    Missing {
        reason: Option<String>,
    },
    Disconnected {
        reason: String,
    },
    /// The controller speaks another protocol version: its buttons are ignored until it is updated.
    Incompatible {
        controller: u8,
    },
    Malformed(DecodeError),
    /// Sequence numbers skipped: input reports were lost (their button events with them).
    Missed {
        reports: u16,
    },
    /// The controller says it has not heard the booth: it shows the error fallback.
    ControllerLostHost,
}

impl fmt::Display for Notice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Notice::Connected { firmware: Some(v) } => write!(f, "controller connected, firmware {v}"),
            Notice::Connected { firmware: None } => write!(f, "controller connected"),
            Notice::Missing { reason } => {
                write!(f, "warning: no button controller found, the touchscreen works alone")?;
                reason.as_ref().map_or(Ok(()), |r| write!(f, " ({r})"))
            }
            Notice::Disconnected { reason } => write!(f, "warning: controller lost ({reason}), reconnecting"),
            Notice::Incompatible { controller } => write!(
                f,
                "warning: controller speaks protocol {controller}, this booth {PROTOCOL_VERSION}: its buttons are \
                 ignored until its firmware (or the booth) is updated"
            ),
            Notice::Malformed(e) => write!(f, "warning: controller report refused: {e}"),
            Notice::Missed { reports } => write!(f, "warning: {reports} controller reports lost"),
            Notice::ControllerLostHost => write!(f, "warning: the controller reports it does not hear the booth"),
        }
    }
}

/// What one poll brought.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Poll {
    pub commands: Vec<BoothCommand>,
    pub events: Vec<ButtonEvent>,
    pub notices: Vec<Notice>,
}

/// Reports read per poll at most, so a babbling device cannot hold the daemon's loop.
const MAX_REPORTS_PER_POLL: usize = 64;

/// The booth's end of the controller: connection, keep-alive, and button events to commands.
pub struct ControllerLink<T: ControllerTransport> {
    transport: T,
    config: LinkConfig,
    light: Light,
    connected: bool,
    next_connect_at: u64,
    warned_missing: bool,
    last_sent: Option<(u64, Light)>,
    last_sequence: Option<u16>,
    firmware: Option<FirmwareVersion>,
    incompatible: bool,
    host_lost_seen: bool,
}

impl<T: ControllerTransport> ControllerLink<T> {
    pub fn new(transport: T, config: LinkConfig) -> Self {
        ControllerLink {
            transport,
            config,
            light: Light::of(BoothState::Ready),
            connected: false,
            next_connect_at: 0,
            warned_missing: false,
            last_sent: None,
            last_sequence: None,
            firmware: None,
            incompatible: false,
            host_lost_seen: false,
        }
    }

    /// What the ring should show from now on (sent at the next poll).
    pub fn set_light(&mut self, light: Light) {
        self.light = light;
    }

    pub fn light(&self) -> Light {
        self.light
    }

    pub fn is_connected(&self) -> bool {
        self.connected
    }

    /// The firmware version of the connected controller, once it has sent a report.
    pub fn firmware(&self) -> Option<FirmwareVersion> {
        self.firmware
    }

    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// Connects if due, reads what the controller sent, sends the light if it changed or the keep-alive is due.
    /// `now_ms` is the daemon's monotonic clock.
    pub fn poll(&mut self, now_ms: u64) -> Poll {
        let mut poll = Poll::default();
        if !self.connected && now_ms >= self.next_connect_at {
            self.try_connect(now_ms, &mut poll);
        }
        if self.connected {
            self.read(now_ms, &mut poll);
        }
        if self.connected {
            self.write(now_ms, &mut poll);
        }
        poll
    }

    fn try_connect(&mut self, now_ms: u64, poll: &mut Poll) {
        let found = self.transport.connect();
        match found {
            Ok(true) => {
                self.connected = true;
                self.warned_missing = false;
                self.last_sent = None;
                self.last_sequence = None;
                self.firmware = None;
                self.incompatible = false;
                self.host_lost_seen = false;
                poll.notices.push(Notice::Connected { firmware: None });
            }
            Ok(false) | Err(_) => {
                if !self.warned_missing {
                    self.warned_missing = true;
                    poll.notices.push(Notice::Missing { reason: found.err().map(|e| e.0) });
                }
                self.next_connect_at = now_ms + self.config.retry_ms;
            }
        }
    }

    fn lose(&mut self, now_ms: u64, error: LinkError, poll: &mut Poll) {
        self.transport.disconnect();
        self.connected = false;
        // Said once per loss: the Missing warning that follows a failed reconnect is about the same unplug.
        self.warned_missing = true;
        self.next_connect_at = now_ms + self.config.retry_ms;
        poll.notices.push(Notice::Disconnected { reason: error.0 });
    }

    fn read(&mut self, now_ms: u64, poll: &mut Poll) {
        for _ in 0..MAX_REPORTS_PER_POLL {
            let bytes = match self.transport.receive() {
                Ok(Some(bytes)) => bytes,
                Ok(None) => return,
                Err(e) => return self.lose(now_ms, e, poll),
            };
            self.accept(&bytes, poll);
        }
    }

    /// One input report: checked by the shared codec, then its events turned into commands.
    fn accept(&mut self, bytes: &[u8], poll: &mut Poll) {
        let report = match InputReport::decode(bytes) {
            Ok(report) => report,
            Err(DecodeError::Version { got, .. }) => {
                if !self.incompatible {
                    self.incompatible = true;
                    poll.notices.push(Notice::Incompatible { controller: got });
                }
                return;
            }
            Err(e) => return poll.notices.push(Notice::Malformed(e)),
        };
        self.incompatible = false;
        if self.firmware.is_none() {
            // The first report names the firmware; say it with the connection.
            if let Some(Notice::Connected { firmware }) =
                poll.notices.iter_mut().rfind(|n| matches!(n, Notice::Connected { .. }))
            {
                *firmware = Some(report.firmware);
            }
        }
        self.firmware = Some(report.firmware);
        if let Some(previous) = self.last_sequence {
            let gap = report.sequence.wrapping_sub(previous).wrapping_sub(1);
            if gap != 0 {
                poll.notices.push(Notice::Missed { reports: gap });
            }
        }
        self.last_sequence = Some(report.sequence);
        if report.host_lost {
            if !self.host_lost_seen {
                poll.notices.push(Notice::ControllerLostHost);
            }
            // It did not get our last reports: send the state in this poll rather than at the next keep-alive.
            self.last_sent = None;
        }
        self.host_lost_seen = report.host_lost;
        for event in report.events.iter() {
            poll.events.push(event);
            poll.commands.extend(command_for(event, self.light.state));
        }
    }

    fn write(&mut self, now_ms: u64, poll: &mut Poll) {
        let due = match self.last_sent {
            None => true,
            Some((at, light)) => light != self.light || now_ms.saturating_sub(at) >= self.config.keepalive_ms,
        };
        if !due {
            return;
        }
        let report = self.light.report(self.config.brightness).encode();
        match self.transport.send(&report) {
            Ok(()) => self.last_sent = Some((now_ms, self.light)),
            Err(e) => self.lose(now_ms, e, poll),
        }
    }
}
