//! USB webcams through V4L2 (`v4l` crate, memory-mapped streaming). The device layer is thin: it opens the node,
//! negotiates a format, sets controls and hands over buffers ([`BufferStream`]). Everything above it (format
//! choice, YUYV/MJPEG conversion, timestamps, exposure lock, reconnect) is [`V4l2Source`], which a recording feeds
//! through exactly the same calls ([`Replay`]): that is how it is tested on machines without a camera.

use super::convert::{Ycbcr, mjpeg_to_rgb, yuyv_to_rgb};
use lifelike_core::frame::{Frame, FrameSource, Intrinsics};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    Yuyv,
    Mjpeg,
}

impl PixelFormat {
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            PixelFormat::Yuyv => *b"YUYV",
            PixelFormat::Mjpeg => *b"MJPG",
        }
    }

    pub fn from_fourcc(f: [u8; 4]) -> Option<PixelFormat> {
        match &f {
            b"YUYV" => Some(PixelFormat::Yuyv),
            b"MJPG" | b"JPEG" => Some(PixelFormat::Mjpeg),
            _ => None,
        }
    }
}

/// The format a stream was negotiated to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamFormat {
    pub pixel: PixelFormat,
    pub width: u32,
    pub height: u32,
    /// Bytes per row (YUYV); 0 for compressed formats.
    pub stride: u32,
    pub ycbcr: Ycbcr,
}

/// One filled buffer as the driver hands it over.
#[derive(Clone, Debug, PartialEq)]
pub struct RawBuffer {
    /// The `bytesused` bytes of the buffer.
    pub bytes: Vec<u8>,
    /// The driver's timestamp (CLOCK_MONOTONIC for UVC), microseconds.
    pub timestamp_us: u64,
    pub sequence: u32,
}

/// Where the buffers come from: a device or a recording.
pub trait BufferStream {
    fn format(&self) -> StreamFormat;
    fn next(&mut self) -> io::Result<RawBuffer>;
    /// Auto exposure and white balance on (`false`) or held at their current values (`true`).
    fn lock_exposure(&mut self, locked: bool) -> io::Result<()>;
}

/// What a device offers: per pixel format, its discrete frame sizes.
#[derive(Clone, Debug, PartialEq)]
pub struct Offer {
    pub fourcc: [u8; 4],
    pub sizes: Vec<(u32, u32)>,
}

/// Which format to ask for (`camera.format`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preference {
    /// MJPEG where the size is offered in it (webcams stream it at full rate at 1080p), else YUYV.
    Auto,
    Only(PixelFormat),
}

fn fourcc_text(f: [u8; 4]) -> String {
    String::from_utf8_lossy(&f).trim_end().to_string()
}

/// Picks the pixel format and size: the wanted size (None: the largest offered in a usable format).
pub fn choose_format(
    offers: &[Offer],
    wanted: Option<(u32, u32)>,
    preference: Preference,
) -> Result<(PixelFormat, u32, u32), String> {
    let usable: Vec<(PixelFormat, &Offer)> = offers
        .iter()
        .filter_map(|o| PixelFormat::from_fourcc(o.fourcc).map(|p| (p, o)))
        .filter(|(p, _)| matches!(preference, Preference::Auto) || preference == Preference::Only(*p))
        .collect();
    let offered = || {
        offers
            .iter()
            .map(|o| {
                let sizes: Vec<String> = o.sizes.iter().map(|(w, h)| format!("{w}x{h}")).collect();
                format!("{} ({})", fourcc_text(o.fourcc), sizes.join(", "))
            })
            .collect::<Vec<_>>()
            .join("; ")
    };
    let asked = match preference {
        Preference::Auto => "YUYV or MJPEG".to_string(),
        Preference::Only(p) => fourcc_text(p.fourcc()),
    };
    if usable.is_empty() {
        return Err(format!("the camera offers no {asked} format (it offers: {})", offered()));
    }
    let rank = |p: PixelFormat| if p == PixelFormat::Mjpeg { 0 } else { 1 };
    let mut candidates: Vec<(PixelFormat, u32, u32)> =
        usable.iter().flat_map(|(p, o)| o.sizes.iter().map(move |&(w, h)| (*p, w, h))).collect();
    match wanted {
        Some((w, h)) => {
            candidates.retain(|c| (c.1, c.2) == (w, h));
            candidates.sort_by_key(|c| rank(c.0));
            candidates.first().copied().ok_or_else(|| {
                format!("the camera has no {w}x{h} in {asked} (it offers: {}); set camera.resolution", offered())
            })
        }
        None => {
            candidates.sort_by_key(|c| (std::cmp::Reverse(c.1 as u64 * c.2 as u64), rank(c.0)));
            Ok(candidates[0])
        }
    }
}

/// Decodes one buffer: the single conversion both the device and a recording go through.
pub fn decode(format: &StreamFormat, buffer: &RawBuffer) -> Result<image::RgbImage, String> {
    let rgb = match format.pixel {
        PixelFormat::Yuyv => yuyv_to_rgb(&buffer.bytes, format.width, format.height, format.stride, format.ycbcr)?,
        PixelFormat::Mjpeg => mjpeg_to_rgb(&buffer.bytes)?,
    };
    if rgb.dimensions() != (format.width, format.height) {
        return Err(format!(
            "buffer {} decoded to {}x{}, but the stream is {}x{}",
            buffer.sequence,
            rgb.width(),
            rgb.height(),
            format.width,
            format.height
        ));
    }
    Ok(rgb)
}

/// Consecutive undecodable buffers a grab skips before it fails.
pub const MAX_BAD_BUFFERS: usize = 4;

/// Opens (and re-opens) a stream: the device path or a recording.
pub type Opener = Box<dyn FnMut() -> Result<Box<dyn BufferStream>, String> + Send>;

/// A V4L2 camera as a [`FrameSource`]. A failed buffer drops the stream; the next grab opens it again, so a
/// camera that was unplugged and comes back (the daemon probes while in its camera-lost state) just works.
pub struct V4l2Source {
    name: String,
    opener: Opener,
    stream: Option<Box<dyn BufferStream>>,
    /// Horizontal field of view for the intrinsics (a webcam has no calibration).
    hfov_degrees: f32,
    first_timestamp: Option<u64>,
    plate: Option<Frame>,
    locked: bool,
}

impl V4l2Source {
    pub fn new(name: impl Into<String>, opener: Opener, hfov_degrees: f32) -> V4l2Source {
        V4l2Source {
            name: name.into(),
            opener,
            stream: None,
            hfov_degrees,
            first_timestamp: None,
            plate: None,
            locked: false,
        }
    }

    /// The device at `path` with this size and format preference.
    pub fn device(path: &Path, wanted: Option<(u32, u32)>, preference: Preference, hfov: f32) -> V4l2Source {
        let p = path.to_path_buf();
        let opener: Opener =
            Box::new(move || device::open(&p, wanted, preference).map(|d| Box::new(d) as Box<dyn BufferStream>));
        V4l2Source::new(path.display().to_string(), opener, hfov)
    }

    fn stream(&mut self) -> Result<&mut Box<dyn BufferStream>, String> {
        if self.stream.is_none() {
            let mut s = (self.opener)()?;
            // A re-opened camera comes back in auto mode: apply what the booth wants now.
            if self.locked {
                s.lock_exposure(true).map_err(|e| format!("{}: cannot lock exposure: {e}", self.name))?;
            }
            self.stream = Some(s);
        }
        Ok(self.stream.as_mut().expect("just opened"))
    }

    /// Holds exposure and white balance for the capture (clean plate and photo look alike), or gives them back to
    /// the camera's automatics (preview).
    pub fn lock_exposure(&mut self, locked: bool) -> Result<(), String> {
        self.locked = locked;
        if self.stream.is_none() {
            // Opening applies the wanted state.
            return self.stream().map(drop);
        }
        let name = self.name.clone();
        let s = self.stream()?;
        s.lock_exposure(locked).map_err(|e| format!("{name}: cannot set exposure and white balance: {e}"))
    }

    fn frame(&mut self) -> Result<Frame, String> {
        let name = self.name.clone();
        let s = self.stream()?;
        let format = s.format();
        // A single bad buffer (a USB transfer lost data) is skipped; only a camera that keeps sending undecodable
        // buffers is an error.
        let mut skipped = Vec::new();
        let (buffer, rgb) = loop {
            let buffer = match s.next() {
                Ok(b) => b,
                Err(e) => {
                    self.stream = None;
                    return Err(format!("{name}: the camera stopped delivering frames: {e}"));
                }
            };
            match decode(&format, &buffer) {
                Ok(rgb) => break (buffer, rgb),
                Err(e) if skipped.len() + 1 < MAX_BAD_BUFFERS => skipped.push(e),
                Err(e) => return Err(format!("{name}: {MAX_BAD_BUFFERS} buffers in a row could not be decoded: {e}")),
            }
        };
        if let Some(e) = skipped.last() {
            eprintln!("lifelike camera: {name}: skipped {} bad buffer(s): {e}", skipped.len());
        }
        let first = *self.first_timestamp.get_or_insert(buffer.timestamp_us);
        let (w, h) = (format.width, format.height);
        let fx = 0.5 * w as f32 / (0.5 * self.hfov_degrees.to_radians()).tan();
        Ok(Frame {
            timestamp_us: buffer.timestamp_us.saturating_sub(first),
            rgb,
            depth: None,
            intrinsics: Intrinsics { width: w, height: h, fx, fy: fx, cx: 0.5 * w as f32, cy: 0.5 * h as f32 },
        })
    }

    /// Takes the clean plate now (the booth must be empty: the daemon calls it before a guest steps in).
    pub fn take_plate(&mut self) -> Result<(), String> {
        self.plate = Some(self.frame()?);
        Ok(())
    }
}

impl FrameSource for V4l2Source {
    fn describe(&self) -> String {
        match &self.stream {
            Some(s) => {
                let f = s.format();
                format!("V4L2 {} {}x{} {}", self.name, f.width, f.height, fourcc_text(f.pixel.fourcc()))
            }
            None => format!("V4L2 {} (not open)", self.name),
        }
    }

    fn grab(&mut self) -> lifelike_core::Result<Frame> {
        self.frame().map_err(lifelike_core::Error::Invalid)
    }

    /// The plate taken with [`V4l2Source::take_plate`], else the first frame after the camera was opened.
    fn clean_plate(&mut self) -> lifelike_core::Result<Frame> {
        if self.plate.is_none() {
            self.take_plate().map_err(lifelike_core::Error::Invalid)?;
        }
        Ok(self.plate.clone().expect("taken"))
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Recordings: the raw buffers of a device, replayed through the same source.

const RECORDING_MAGIC: &[u8; 8] = b"LLV4L2R1";

/// Writes a recording: magic, the format as one JSON line (length-prefixed), then per buffer its length,
/// timestamp, sequence and bytes (little-endian).
pub fn write_recording(w: &mut impl Write, format: &StreamFormat, buffers: &[RawBuffer]) -> io::Result<()> {
    let meta = serde_json::json!({
        "fourcc": fourcc_text(format.pixel.fourcc()),
        "width": format.width, "height": format.height, "stride": format.stride,
        "matrix": format!("{:?}", format.ycbcr.matrix), "range": format!("{:?}", format.ycbcr.range),
    })
    .to_string();
    w.write_all(RECORDING_MAGIC)?;
    w.write_all(&(meta.len() as u32).to_le_bytes())?;
    w.write_all(meta.as_bytes())?;
    for b in buffers {
        w.write_all(&(b.bytes.len() as u32).to_le_bytes())?;
        w.write_all(&b.timestamp_us.to_le_bytes())?;
        w.write_all(&b.sequence.to_le_bytes())?;
        w.write_all(&b.bytes)?;
    }
    Ok(())
}

/// A recording played back as a stream. At its end the stream fails as an unplugged camera does (or starts
/// over, with `looped`).
pub struct Replay {
    format: StreamFormat,
    buffers: Vec<RawBuffer>,
    next: usize,
    looped: bool,
    /// The exposure-lock calls made on every stream of this recording, in order (the tests read it).
    locks: Arc<Mutex<Vec<bool>>>,
}

impl Replay {
    pub fn open(path: &Path, looped: bool) -> Result<Replay, String> {
        let fail = |m: String| format!("{}: {m}", path.display());
        let mut f = std::fs::File::open(path).map_err(|e| fail(format!("no such camera recording ({e})")))?;
        let mut all = Vec::new();
        f.read_to_end(&mut all).map_err(|e| fail(e.to_string()))?;
        Replay::parse(&all, looped).map_err(fail)
    }

    pub fn parse(all: &[u8], looped: bool) -> Result<Replay, String> {
        let at = std::cell::Cell::new(0usize);
        let take = |n: usize| -> Result<&[u8], String> {
            let s = all.get(at.get()..at.get() + n).ok_or_else(|| format!("truncated at byte {}", at.get()))?;
            at.set(at.get() + n);
            Ok(s)
        };
        if !all.starts_with(RECORDING_MAGIC) {
            return Err("not a lifelike V4L2 recording".into());
        }
        take(8)?;
        let n = u32::from_le_bytes(take(4)?.try_into().expect("4")) as usize;
        let meta: serde_json::Value = serde_json::from_slice(take(n)?).map_err(|e| format!("bad header: {e}"))?;
        let fourcc = meta["fourcc"].as_str().unwrap_or("");
        let mut f4 = [b' '; 4];
        f4[..fourcc.len().min(4)].copy_from_slice(&fourcc.as_bytes()[..fourcc.len().min(4)]);
        let pixel = PixelFormat::from_fourcc(f4).ok_or_else(|| format!("unsupported format {fourcc:?}"))?;
        let int = |k: &str| meta[k].as_u64().map(|v| v as u32).ok_or_else(|| format!("header lacks {k}"));
        let matrix = match meta["matrix"].as_str() {
            Some("Bt709") => super::convert::Matrix::Bt709,
            _ => super::convert::Matrix::Bt601,
        };
        let range = match meta["range"].as_str() {
            Some("Full") => super::convert::Range::Full,
            _ => super::convert::Range::Limited,
        };
        let format = StreamFormat {
            pixel,
            width: int("width")?,
            height: int("height")?,
            stride: int("stride")?,
            ycbcr: Ycbcr { matrix, range },
        };
        let mut buffers = Vec::new();
        while at.get() < all.len() {
            let len = u32::from_le_bytes(take(4)?.try_into().expect("4")) as usize;
            let timestamp_us = u64::from_le_bytes(take(8)?.try_into().expect("8"));
            let sequence = u32::from_le_bytes(take(4)?.try_into().expect("4"));
            buffers.push(RawBuffer { bytes: take(len)?.to_vec(), timestamp_us, sequence });
        }
        Ok(Replay { format, buffers, next: 0, looped, locks: Arc::default() })
    }

    /// A source that re-opens the recording at `path` whenever it needs a stream (missing file: no camera), and
    /// the log of its exposure-lock calls.
    pub fn source(path: PathBuf, looped: bool, hfov: f32) -> (V4l2Source, Arc<Mutex<Vec<bool>>>) {
        let name = format!("recording {}", path.display());
        let locks: Arc<Mutex<Vec<bool>>> = Arc::default();
        let log = locks.clone();
        let opener: Opener = Box::new(move || {
            let mut r = Replay::open(&path, looped)?;
            r.locks = log.clone();
            Ok(Box::new(r) as Box<dyn BufferStream>)
        });
        (V4l2Source::new(name, opener, hfov), locks)
    }
}

impl BufferStream for Replay {
    fn format(&self) -> StreamFormat {
        self.format
    }
    fn next(&mut self) -> io::Result<RawBuffer> {
        if self.next >= self.buffers.len() {
            if !self.looped || self.buffers.is_empty() {
                return Err(io::Error::from_raw_os_error(libc::ENODEV));
            }
            self.next = 0;
        }
        self.next += 1;
        Ok(self.buffers[self.next - 1].clone())
    }
    fn lock_exposure(&mut self, locked: bool) -> io::Result<()> {
        self.locks.lock().expect("not poisoned").push(locked);
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------------------------
// The device itself (needs a real /dev/video*).

pub mod device {
    use super::*;
    use v4l::buffer::Type;
    use v4l::control::{Control, Value};
    use v4l::io::traits::CaptureStream;
    use v4l::video::Capture;

    // Control ids of linux/v4l2-controls.h.
    const CID_AUTO_WHITE_BALANCE: u32 = 0x0098_090c;
    const CID_WHITE_BALANCE_TEMPERATURE: u32 = 0x0098_091a;
    const CID_EXPOSURE_AUTO: u32 = 0x009a_0901;
    const CID_EXPOSURE_ABSOLUTE: u32 = 0x009a_0902;
    const EXPOSURE_MANUAL: i64 = 1;
    const EXPOSURE_APERTURE_PRIORITY: i64 = 3;

    pub struct DeviceStream {
        device: v4l::Device,
        stream: v4l::io::mmap::Stream<'static>,
        format: StreamFormat,
    }

    /// What a device node is and offers.
    pub struct DeviceInfo {
        pub path: PathBuf,
        pub card: String,
        pub driver: String,
        pub bus: String,
        pub offers: Vec<Offer>,
    }

    fn offers(dev: &v4l::Device) -> io::Result<Vec<Offer>> {
        let mut out = Vec::new();
        for f in dev.enum_formats()? {
            let mut sizes = Vec::new();
            for s in dev.enum_framesizes(f.fourcc)? {
                for d in s.size.to_discrete() {
                    sizes.push((d.width, d.height));
                }
            }
            out.push(Offer { fourcc: f.fourcc.repr, sizes });
        }
        Ok(out)
    }

    /// Every capture device node with its formats (`lifelike camera list`).
    pub fn list() -> Vec<DeviceInfo> {
        let mut nodes: Vec<PathBuf> = v4l::context::enum_devices().iter().map(|n| n.path().to_path_buf()).collect();
        nodes.sort();
        nodes
            .into_iter()
            .filter_map(|path| {
                let dev = v4l::Device::with_path(&path).ok()?;
                let caps = dev.query_caps().ok()?;
                if !caps.capabilities.contains(v4l::capability::Flags::VIDEO_CAPTURE) {
                    return None;
                }
                let offers = offers(&dev).unwrap_or_default();
                Some(DeviceInfo { path, card: caps.card, driver: caps.driver, bus: caps.bus, offers })
            })
            .collect()
    }

    pub fn open(path: &Path, wanted: Option<(u32, u32)>, preference: Preference) -> Result<DeviceStream, String> {
        let name = path.display();
        let dev = v4l::Device::with_path(path).map_err(|e| match e.raw_os_error() {
            Some(libc::ENOENT) | Some(libc::ENODEV) | Some(libc::ENXIO) => {
                format!("{name}: no camera there ({e}); is it plugged in? (`lifelike camera list`)")
            }
            Some(libc::EACCES) => format!("{name}: {e}: the booth's user needs the video group (udev rule)"),
            _ => format!("{name}: {e}"),
        })?;
        let caps = dev.query_caps().map_err(|e| format!("{name}: not a V4L2 device ({e})"))?;
        if !caps.capabilities.contains(v4l::capability::Flags::VIDEO_CAPTURE) {
            // UVC cameras also make a metadata node beside the capture node.
            return Err(format!(
                "{name} ({}) is not a capture device; `lifelike-camera list` shows which is",
                caps.card
            ));
        }
        let offered = offers(&dev).map_err(|e| format!("{name}: cannot list formats: {e}"))?;
        let (pixel, w, h) = choose_format(&offered, wanted, preference).map_err(|e| format!("{name}: {e}"))?;
        let asked = v4l::Format::new(w, h, v4l::FourCC::new(&pixel.fourcc()));
        let got = dev.set_format(&asked).map_err(|e| format!("{name}: cannot set {w}x{h}: {e}"))?;
        if (got.width, got.height, got.fourcc.repr) != (w, h, pixel.fourcc()) {
            return Err(format!("{name}: asked for {w}x{h} {}, the driver gave {got}", fourcc_text(pixel.fourcc())));
        }
        let format = StreamFormat {
            pixel,
            width: got.width,
            height: got.height,
            stride: if pixel == PixelFormat::Yuyv { got.stride } else { 0 },
            ycbcr: Ycbcr::from_v4l2(got.colorspace as u32, got.quantization as u32),
        };
        let mut stream = v4l::io::mmap::Stream::with_buffers(&dev, Type::VideoCapture, 4)
            .map_err(|e| format!("{name}: cannot map buffers: {e}"))?;
        // A camera that stops sending is a failure, not a daemon stuck in a read.
        stream.set_timeout(std::time::Duration::from_secs(2));
        Ok(DeviceStream { device: dev, stream, format })
    }

    impl BufferStream for DeviceStream {
        fn format(&self) -> StreamFormat {
            self.format
        }

        fn next(&mut self) -> io::Result<RawBuffer> {
            let (bytes, meta) = CaptureStream::next(&mut self.stream)?;
            let used = (meta.bytesused as usize).min(bytes.len());
            let timestamp_us = meta.timestamp.sec as u64 * 1_000_000 + meta.timestamp.usec as u64;
            Ok(RawBuffer { bytes: bytes[..used].to_vec(), timestamp_us, sequence: meta.sequence })
        }

        /// Locked: read the automatics' current values, switch them off and write those values back, so the
        /// capture keeps the preview's exposure. A control the camera lacks is skipped (not every webcam has both).
        fn lock_exposure(&mut self, locked: bool) -> io::Result<()> {
            let d = &self.device;
            let has = |id: u32| d.control(id).is_ok();
            if locked {
                if has(CID_EXPOSURE_AUTO) {
                    let current = d.control(CID_EXPOSURE_ABSOLUTE).ok();
                    d.set_control(Control { id: CID_EXPOSURE_AUTO, value: Value::Integer(EXPOSURE_MANUAL) })?;
                    if let Some(c) = current {
                        d.set_control(c)?;
                    }
                }
                if has(CID_AUTO_WHITE_BALANCE) {
                    let current = d.control(CID_WHITE_BALANCE_TEMPERATURE).ok();
                    d.set_control(Control { id: CID_AUTO_WHITE_BALANCE, value: Value::Boolean(false) })?;
                    if let Some(c) = current {
                        d.set_control(c)?;
                    }
                }
            } else {
                if has(CID_EXPOSURE_AUTO) {
                    let auto = Value::Integer(EXPOSURE_APERTURE_PRIORITY);
                    d.set_control(Control { id: CID_EXPOSURE_AUTO, value: auto })?;
                }
                if has(CID_AUTO_WHITE_BALANCE) {
                    d.set_control(Control { id: CID_AUTO_WHITE_BALANCE, value: Value::Boolean(true) })?;
                }
            }
            Ok(())
        }
    }
}
