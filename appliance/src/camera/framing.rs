//! The DepthAI sidecar's wire format (version 1): every message is a 72-byte little-endian header followed by
//! its payloads. The header carries the sizes and CRC-32 (IEEE, as zlib computes it) of each payload and of
//! itself, so a torn, shifted or corrupted stream is detected at the first bad byte count or checksum instead of
//! being decoded as an image. `appliance/sidecar/lifelike_depthai.py` writes the same layout.
//!
//! ```text
//! off size field
//!   0    4 magic "LLDA"
//!   4    2 version (1)
//!   6    2 kind: 1 hello (payload A: UTF-8 text), 2 frame, 3 error (payload A: UTF-8 text, the sidecar stops),
//!          4 control (payload A: "hold-exposure" or "auto-exposure"; daemon -> sidecar, echoed back once applied)
//!   8    4 flags: bit 0 depth present, bit 1 the booth is empty (a clean plate)
//!  12    8 sequence
//!  20    8 timestamp, microseconds (the device's clock)
//!  28    4 width   32 4 height (colour; depth is aligned to colour and has the same size)
//!  36    4 payload A length (frame: width * height * 3, RGB888 interleaved, row-major)
//!  40    4 payload B length (frame: width * height * 2 depth in mm, u16 LE, 0 = none; or 0 without depth)
//!  44   16 fx, fy, cx, cy (f32, pixels)
//!  60    4 CRC-32 of payload A   64 4 CRC-32 of payload B
//!  68    4 CRC-32 of bytes 0..68
//! ```

use lifelike_core::frame::{DepthImage, Frame, Intrinsics};
use std::io::{self, Read, Write};

pub const MAGIC: &[u8; 4] = b"LLDA";
pub const VERSION: u16 = 1;
pub const HEADER_LEN: usize = 72;
/// Larger frames than this are refused before any allocation (a garbage header must not make us allocate GBs).
pub const MAX_SIDE: u32 = 8192;
pub const MAX_TEXT: u32 = 64 * 1024;

pub const KIND_HELLO: u16 = 1;
pub const KIND_FRAME: u16 = 2;
pub const KIND_ERROR: u16 = 3;
pub const KIND_CONTROL: u16 = 4;
pub const FLAG_DEPTH: u32 = 1;
pub const FLAG_EMPTY_BOOTH: u32 = 2;

/// One decoded message.
#[derive(Debug)]
pub enum Message {
    Hello(String),
    Frame {
        frame: Frame,
        sequence: u64,
        empty_booth: bool,
    },
    Error(String),
    /// A control the sidecar applied (its echo of the daemon's).
    Control(String),
}

/// Why reading failed: the stream ended where a message could begin (the sidecar closed it), or anything else.
#[derive(Debug)]
pub enum ReadError {
    Closed,
    /// The stream ended inside a message (the sidecar died while writing it).
    Torn(String),
    /// No byte arrived within the socket's read timeout.
    TimedOut,
    Io(io::Error),
    /// Bytes that are not a valid message: wrong magic, version, sizes or checksums.
    Garbage(String),
}

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadError::Closed => write!(f, "the sidecar closed its socket"),
            ReadError::Torn(m) => write!(f, "the sidecar's stream ended inside a message ({m})"),
            ReadError::TimedOut => write!(f, "the sidecar sent nothing in time"),
            ReadError::Io(e) => write!(f, "reading from the sidecar: {e}"),
            ReadError::Garbage(m) => write!(f, "the sidecar sent garbage: {m}"),
        }
    }
}

fn io_error(e: io::Error) -> ReadError {
    match e.kind() {
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut => ReadError::TimedOut,
        io::ErrorKind::UnexpectedEof => ReadError::Closed,
        _ => ReadError::Io(e),
    }
}

fn u16_at(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}
fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"))
}
fn u64_at(b: &[u8], o: usize) -> u64 {
    u64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"))
}
fn f32_at(b: &[u8], o: usize) -> f32 {
    f32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"))
}

fn crc(bytes: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(bytes);
    h.finalize()
}

/// Reads exactly `buf.len()` bytes; `Closed` only when the stream ends before the first byte and `at_start`.
fn read_exact(r: &mut impl Read, buf: &mut [u8], at_start: bool) -> Result<(), ReadError> {
    let mut filled = 0;
    while filled < buf.len() {
        match r.read(&mut buf[filled..]) {
            Ok(0) if filled == 0 && at_start => return Err(ReadError::Closed),
            Ok(0) => return Err(ReadError::Torn(format!("{filled} of {} bytes", buf.len()))),
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(io_error(e)),
        }
    }
    Ok(())
}

/// Reads and checks one message.
pub fn read_message(r: &mut impl Read) -> Result<Message, ReadError> {
    let mut h = [0u8; HEADER_LEN];
    read_exact(r, &mut h, true)?;
    if &h[0..4] != MAGIC {
        return Err(ReadError::Garbage(format!("bad magic {:02x?} (expected \"LLDA\")", &h[0..4])));
    }
    if crc(&h[..68]) != u32_at(&h, 68) {
        return Err(ReadError::Garbage("header checksum mismatch".into()));
    }
    let version = u16_at(&h, 4);
    if version != VERSION {
        return Err(ReadError::Garbage(format!("framing version {version}; this daemon speaks version {VERSION}")));
    }
    let (kind, flags, sequence, timestamp_us) = (u16_at(&h, 6), u32_at(&h, 8), u64_at(&h, 12), u64_at(&h, 20));
    let (width, height, len_a, len_b) = (u32_at(&h, 28), u32_at(&h, 32), u32_at(&h, 36), u32_at(&h, 40));
    let (crc_a, crc_b) = (u32_at(&h, 60), u32_at(&h, 64));
    let payload = |r: &mut dyn Read, len: u32, expected: u32, what: &str| -> Result<Vec<u8>, ReadError> {
        let mut buf = vec![0u8; len as usize];
        read_exact(&mut &mut *r, &mut buf, false)?;
        if crc(&buf) != expected {
            return Err(ReadError::Garbage(format!("{what} checksum mismatch (sequence {sequence})")));
        }
        Ok(buf)
    };
    match kind {
        KIND_HELLO | KIND_ERROR | KIND_CONTROL => {
            if len_a > MAX_TEXT || len_b != 0 {
                return Err(ReadError::Garbage(format!("text message of {len_a}+{len_b} bytes")));
            }
            let text = String::from_utf8_lossy(&payload(r, len_a, crc_a, "text")?).into_owned();
            Ok(match kind {
                KIND_HELLO => Message::Hello(text),
                KIND_ERROR => Message::Error(text),
                _ => Message::Control(text),
            })
        }
        KIND_FRAME => {
            if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
                return Err(ReadError::Garbage(format!("frame size {width}x{height}")));
            }
            let pixels = width as u64 * height as u64;
            let depth = flags & FLAG_DEPTH != 0;
            if len_a as u64 != pixels * 3 || len_b as u64 != if depth { pixels * 2 } else { 0 } {
                return Err(ReadError::Garbage(format!(
                    "payload sizes {len_a} and {len_b} do not fit a {width}x{height} frame (depth: {depth})"
                )));
            }
            let rgb = payload(r, len_a, crc_a, "colour")?;
            let depth = if depth {
                let raw = payload(r, len_b, crc_b, "depth")?;
                let millimetres = raw.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
                Some(DepthImage { width, height, millimetres })
            } else {
                None
            };
            let (fx, fy, cx, cy) = (f32_at(&h, 44), f32_at(&h, 48), f32_at(&h, 52), f32_at(&h, 56));
            if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
                return Err(ReadError::Garbage(format!("intrinsics fx {fx} fy {fy} cx {cx} cy {cy}")));
            }
            let frame = Frame {
                timestamp_us,
                rgb: image::RgbImage::from_raw(width, height, rgb).expect("the size was checked"),
                depth,
                intrinsics: Intrinsics { width, height, fx, fy, cx, cy },
            };
            Ok(Message::Frame { frame, sequence, empty_booth: flags & FLAG_EMPTY_BOOTH != 0 })
        }
        other => Err(ReadError::Garbage(format!("unknown message kind {other}"))),
    }
}

fn header(kind: u16, flags: u32, sequence: u64, timestamp_us: u64, size: (u32, u32), a: &[u8], b: &[u8]) -> Vec<u8> {
    let mut h = Vec::with_capacity(HEADER_LEN);
    h.extend_from_slice(MAGIC);
    h.extend_from_slice(&VERSION.to_le_bytes());
    h.extend_from_slice(&kind.to_le_bytes());
    h.extend_from_slice(&flags.to_le_bytes());
    h.extend_from_slice(&sequence.to_le_bytes());
    h.extend_from_slice(&timestamp_us.to_le_bytes());
    h.extend_from_slice(&size.0.to_le_bytes());
    h.extend_from_slice(&size.1.to_le_bytes());
    h.extend_from_slice(&(a.len() as u32).to_le_bytes());
    h.extend_from_slice(&(b.len() as u32).to_le_bytes());
    h
}

fn finish(mut h: Vec<u8>, intrinsics: [f32; 4], a: &[u8], b: &[u8]) -> Vec<u8> {
    for v in intrinsics {
        h.extend_from_slice(&v.to_le_bytes());
    }
    h.extend_from_slice(&crc(a).to_le_bytes());
    h.extend_from_slice(&crc(b).to_le_bytes());
    let c = crc(&h);
    h.extend_from_slice(&c.to_le_bytes());
    debug_assert_eq!(h.len(), HEADER_LEN);
    h
}

/// Writes a frame as the sidecar does (the tests' reference writer and the garbage tests' starting point).
pub fn write_frame(w: &mut impl Write, frame: &Frame, sequence: u64, empty_booth: bool) -> io::Result<()> {
    let (width, height) = frame.rgb.dimensions();
    let depth: Vec<u8> =
        frame.depth.as_ref().map(|d| d.millimetres.iter().flat_map(|v| v.to_le_bytes()).collect()).unwrap_or_default();
    let mut flags = if frame.depth.is_some() { FLAG_DEPTH } else { 0 };
    if empty_booth {
        flags |= FLAG_EMPTY_BOOTH;
    }
    let rgb = frame.rgb.as_raw();
    let h = header(KIND_FRAME, flags, sequence, frame.timestamp_us, (width, height), rgb, &depth);
    let i = frame.intrinsics;
    w.write_all(&finish(h, [i.fx, i.fy, i.cx, i.cy], rgb, &depth))?;
    w.write_all(rgb)?;
    w.write_all(&depth)
}

/// Writes a hello, error or control message.
pub fn write_text(w: &mut impl Write, kind: u16, text: &str) -> io::Result<()> {
    let h = header(kind, 0, 0, 0, (0, 0), text.as_bytes(), &[]);
    w.write_all(&finish(h, [0.0; 4], text.as_bytes(), &[]))?;
    w.write_all(text.as_bytes())
}
