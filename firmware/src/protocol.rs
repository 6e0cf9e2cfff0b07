//! The HID protocol between the controller and the booth, version [`PROTOCOL_VERSION`]. This module is the only
//! description of the report layout: the firmware encodes input reports and decodes output reports with it, the
//! appliance does the opposite with the same functions.
//!
//! Both reports are numbered (the first byte is the report id), which is also how hidapi reads and writes them.
//!
//! Input report (controller -> booth), [`INPUT_REPORT_LEN`] bytes:
//! | byte | field |
//! |---|---|
//! | 0 | report id [`INPUT_REPORT_ID`] |
//! | 1 | protocol version |
//! | 2..5 | firmware version major, minor, patch |
//! | 5..7 | sequence number, u16 little-endian, +1 per report, wrapping |
//! | 7 | debounced button levels, bit i = button i held |
//! | 8 | flags: bit 0 = the host watchdog tripped (the ring shows the error fallback); other bits zero |
//! | 9 | number of events that follow, 0..=[`MAX_EVENTS_PER_REPORT`] |
//! | 10..18 | events, 2 bytes each (kind, button index); unused slots zero |
//!
//! Output report (booth -> controller), [`OUTPUT_REPORT_LEN`] bytes:
//! | byte | field |
//! |---|---|
//! | 0 | report id [`OUTPUT_REPORT_ID`] |
//! | 1 | protocol version |
//! | 2 | booth state ([`BoothState`]) |
//! | 3 | progress in percent, 0..=100 (read in `Working`) |
//! | 4 | ring brightness, 0..=255 |
//! | 5 | countdown length in seconds (read in `Countdown`, where it must be at least 1) |
//! | 6..8 | reserved, zero in this version |
//!
//! Every field is checked on decode; anything out of range is an error, never a guess. A change of layout or meaning
//! bumps [`PROTOCOL_VERSION`], which both sides compare before reading the rest.

use core::fmt;

/// Bumped on any change of the reports' layout or meaning.
pub const PROTOCOL_VERSION: u8 = 1;
/// The firmware's own version, sent in every input report (kept equal to the crate version by a test).
pub const FIRMWARE_VERSION: FirmwareVersion = FirmwareVersion { major: 0, minor: 1, patch: 0 };

/// pid.codes' open-source vendor id with its test product id: fine for development boards, and a real product id
/// must be allocated before booths ship. The host also checks the usage page, so another test device is not taken.
pub const USB_VENDOR_ID: u16 = 0x1209;
pub const USB_PRODUCT_ID: u16 = 0x0001;
/// A vendor-defined usage page (0xFF00..=0xFFFF); 0x4C is 'L'.
pub const VENDOR_USAGE_PAGE: u16 = 0xFF4C;
/// The application collection's usage on that page.
pub const CONTROLLER_USAGE: u16 = 0x01;

pub const INPUT_REPORT_ID: u8 = 1;
pub const OUTPUT_REPORT_ID: u8 = 2;
/// Bytes of an input report including the report id.
pub const INPUT_REPORT_LEN: usize = 18;
/// Bytes of an output report including the report id.
pub const OUTPUT_REPORT_LEN: usize = 8;
pub const MAX_EVENTS_PER_REPORT: usize = 4;
/// The button bitmask is one byte.
pub const MAX_BUTTONS: usize = 8;

/// Input flag: the controller has not heard from the host within its watchdog timeout.
const FLAG_HOST_LOST: u8 = 0x01;
const EVENTS_AT: usize = 10;

/// The HID report descriptor: one vendor application collection with an input report of 17 data bytes and an
/// output report of 7, each byte an opaque 0..=255 field (the layout above gives them meaning).
#[rustfmt::skip]
pub const REPORT_DESCRIPTOR: [u8; 31] = [
    0x06, (VENDOR_USAGE_PAGE & 0xFF) as u8, (VENDOR_USAGE_PAGE >> 8) as u8, // Usage Page (vendor), 2 bytes
    0x09, CONTROLLER_USAGE as u8,          // Usage (controller)
    0xA1, 0x01,                            // Collection (Application)
    0x15, 0x00,                            //   Logical Minimum (0)
    0x26, 0xFF, 0x00,                      //   Logical Maximum (255), 2 bytes so it stays positive
    0x75, 0x08,                            //   Report Size (8 bits)
    0x85, INPUT_REPORT_ID,                 //   Report ID (input)
    0x09, 0x02,                            //   Usage (input data)
    0x95, (INPUT_REPORT_LEN - 1) as u8,    //   Report Count (data bytes after the id)
    0x81, 0x02,                            //   Input (Data, Variable, Absolute)
    0x85, OUTPUT_REPORT_ID,                //   Report ID (output)
    0x09, 0x03,                            //   Usage (output data)
    0x95, (OUTPUT_REPORT_LEN - 1) as u8,   //   Report Count
    0x91, 0x02,                            //   Output (Data, Variable, Absolute)
    0xC0,                                  // End Collection
];

/// What the booth is doing, as the ring shows it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum BoothState {
    /// Ring dark: booting, or the booth is shut down.
    Off = 0,
    /// Waiting for a guest: a slow pulse.
    Ready = 1,
    /// Counting down to the photo: the ring empties over the countdown.
    Countdown = 2,
    /// The photo is being taken: steady white.
    HoldStill = 3,
    /// Reconstructing: the ring fills with the progress.
    Working = 4,
    /// The avatar is on the stick: steady green.
    Done = 5,
    /// Something needs staff: red blink. Also the controller's own fallback when the host goes silent.
    Error = 6,
}

impl BoothState {
    pub const ALL: [BoothState; 7] = [
        BoothState::Off,
        BoothState::Ready,
        BoothState::Countdown,
        BoothState::HoldStill,
        BoothState::Working,
        BoothState::Done,
        BoothState::Error,
    ];

    pub fn from_u8(value: u8) -> Option<Self> {
        Self::ALL.get(usize::from(value)).copied()
    }
}

/// A button gesture recognised by the firmware.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum EventKind {
    /// Pressed and released once (reported when no second press followed within the double-press window).
    Press = 1,
    /// Held for the long-press time (reported while still held).
    LongPress = 2,
    /// A second press began within the double-press window (reported at that second press).
    DoublePress = 3,
}

impl EventKind {
    pub fn from_u8(value: u8) -> Option<Self> {
        match value {
            1 => Some(EventKind::Press),
            2 => Some(EventKind::LongPress),
            3 => Some(EventKind::DoublePress),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ButtonEvent {
    pub kind: EventKind,
    /// Index of the button, below [`MAX_BUTTONS`].
    pub button: u8,
}

/// Up to [`MAX_EVENTS_PER_REPORT`] events, in the order they happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct EventList {
    items: [Option<ButtonEvent>; MAX_EVENTS_PER_REPORT],
    len: u8,
}

impl EventList {
    /// Appends an event; `false` (and nothing changed) when the list is full.
    pub fn push(&mut self, event: ButtonEvent) -> bool {
        let len = usize::from(self.len);
        if len == MAX_EVENTS_PER_REPORT {
            return false;
        }
        self.items[len] = Some(event);
        self.len += 1;
        true
    }

    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn iter(&self) -> impl Iterator<Item = ButtonEvent> + '_ {
        self.items.iter().take(self.len()).flatten().copied()
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FirmwareVersion {
    pub major: u8,
    pub minor: u8,
    pub patch: u8,
}

impl fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.patch)
    }
}

/// Controller -> booth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InputReport {
    pub firmware: FirmwareVersion,
    pub sequence: u16,
    /// Debounced button levels, bit i = button i held.
    pub buttons: u8,
    /// The controller's watchdog tripped: it has not heard the host and shows the error fallback.
    pub host_lost: bool,
    pub events: EventList,
}

/// Booth -> controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutputReport {
    pub state: BoothState,
    /// Percent, 0..=100.
    pub progress: u8,
    pub brightness: u8,
    /// Seconds, at least 1 in `Countdown`.
    pub countdown_s: u8,
}

/// Why a report was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    Length {
        expected: usize,
        got: usize,
    },
    ReportId {
        expected: u8,
        got: u8,
    },
    /// The other side speaks another protocol version: update the firmware or the booth program.
    Version {
        expected: u8,
        got: u8,
    },
    State(u8),
    Progress(u8),
    /// `Countdown` with a zero length.
    Countdown,
    Flags(u8),
    EventCount(u8),
    EventKind(u8),
    Button(u8),
    /// A reserved or unused byte is not zero.
    Padding {
        offset: usize,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DecodeError::Length { expected, got } => write!(f, "report of {got} bytes, expected {expected}"),
            DecodeError::ReportId { expected, got } => write!(f, "report id {got}, expected {expected}"),
            DecodeError::Version { expected, got } => {
                write!(f, "protocol version {got}, this side speaks {expected}: update the firmware or the booth")
            }
            DecodeError::State(v) => write!(f, "unknown booth state {v}"),
            DecodeError::Progress(v) => write!(f, "progress {v}% is over 100"),
            DecodeError::Countdown => write!(f, "countdown of 0 s"),
            DecodeError::Flags(v) => write!(f, "unknown flags {v:#04x}"),
            DecodeError::EventCount(v) => write!(f, "{v} events, at most {MAX_EVENTS_PER_REPORT} fit"),
            DecodeError::EventKind(v) => write!(f, "unknown event kind {v}"),
            DecodeError::Button(v) => write!(f, "button index {v}, at most {} buttons", MAX_BUTTONS),
            DecodeError::Padding { offset } => write!(f, "byte {offset} must be zero"),
        }
    }
}

impl core::error::Error for DecodeError {}

/// Id, then version, then length: a report of another version is named as such even if its length changed.
fn check_header(bytes: &[u8], id: u8, len: usize) -> Result<(), DecodeError> {
    match bytes.first() {
        None => return Err(DecodeError::Length { expected: len, got: 0 }),
        Some(&got) if got != id => return Err(DecodeError::ReportId { expected: id, got }),
        Some(_) => {}
    }
    match bytes.get(1) {
        None => Err(DecodeError::Length { expected: len, got: bytes.len() }),
        Some(&got) if got != PROTOCOL_VERSION => Err(DecodeError::Version { expected: PROTOCOL_VERSION, got }),
        Some(_) if bytes.len() != len => Err(DecodeError::Length { expected: len, got: bytes.len() }),
        Some(_) => Ok(()),
    }
}

impl InputReport {
    pub fn encode(&self) -> [u8; INPUT_REPORT_LEN] {
        let mut out = [0u8; INPUT_REPORT_LEN];
        out[0] = INPUT_REPORT_ID;
        out[1] = PROTOCOL_VERSION;
        out[2] = self.firmware.major;
        out[3] = self.firmware.minor;
        out[4] = self.firmware.patch;
        out[5..7].copy_from_slice(&self.sequence.to_le_bytes());
        out[7] = self.buttons;
        out[8] = if self.host_lost { FLAG_HOST_LOST } else { 0 };
        out[9] = self.events.len;
        for (i, event) in self.events.iter().enumerate() {
            out[EVENTS_AT + 2 * i] = event.kind as u8;
            out[EVENTS_AT + 2 * i + 1] = event.button;
        }
        out
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        check_header(bytes, INPUT_REPORT_ID, INPUT_REPORT_LEN)?;
        let flags = bytes[8];
        if flags & !FLAG_HOST_LOST != 0 {
            return Err(DecodeError::Flags(flags));
        }
        let count = bytes[9];
        if usize::from(count) > MAX_EVENTS_PER_REPORT {
            return Err(DecodeError::EventCount(count));
        }
        let mut events = EventList::default();
        for slot in 0..MAX_EVENTS_PER_REPORT {
            let (kind, button) = (bytes[EVENTS_AT + 2 * slot], bytes[EVENTS_AT + 2 * slot + 1]);
            if slot >= usize::from(count) {
                if kind != 0 || button != 0 {
                    return Err(DecodeError::Padding { offset: EVENTS_AT + 2 * slot + usize::from(kind == 0) });
                }
                continue;
            }
            let kind = EventKind::from_u8(kind).ok_or(DecodeError::EventKind(kind))?;
            if usize::from(button) >= MAX_BUTTONS {
                return Err(DecodeError::Button(button));
            }
            events.push(ButtonEvent { kind, button });
        }
        Ok(InputReport {
            firmware: FirmwareVersion { major: bytes[2], minor: bytes[3], patch: bytes[4] },
            sequence: u16::from_le_bytes([bytes[5], bytes[6]]),
            buttons: bytes[7],
            host_lost: flags & FLAG_HOST_LOST != 0,
            events,
        })
    }
}

impl OutputReport {
    pub fn encode(&self) -> [u8; OUTPUT_REPORT_LEN] {
        let mut out = [0u8; OUTPUT_REPORT_LEN];
        out[0] = OUTPUT_REPORT_ID;
        out[1] = PROTOCOL_VERSION;
        out[2] = self.state as u8;
        out[3] = self.progress;
        out[4] = self.brightness;
        out[5] = self.countdown_s;
        out
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        check_header(bytes, OUTPUT_REPORT_ID, OUTPUT_REPORT_LEN)?;
        let state = BoothState::from_u8(bytes[2]).ok_or(DecodeError::State(bytes[2]))?;
        let (progress, brightness, countdown_s) = (bytes[3], bytes[4], bytes[5]);
        if progress > 100 {
            return Err(DecodeError::Progress(progress));
        }
        if state == BoothState::Countdown && countdown_s == 0 {
            return Err(DecodeError::Countdown);
        }
        if let Some(offset) = (6..OUTPUT_REPORT_LEN).find(|&i| bytes[i] != 0) {
            return Err(DecodeError::Padding { offset });
        }
        Ok(OutputReport { state, progress, brightness, countdown_s })
    }
}
