//! The booth's real cameras without the hardware: V4L2 conversions against known images and references, a
//! recorded buffer stream through the source the device feeds, the sidecar framing, and the DepthAI sidecar
//! itself (the real script in its `--simulate` mode, and the real SDK finding no device) started, killed,
//! hung, fed garbage and restarted by the daemon's supervisor.

use image::{ImageEncoder, Rgb, RgbImage};
use lifelike_appliance::camera::convert::{Matrix, Range, Ycbcr, has_huffman_tables, mjpeg_to_rgb, yuyv_to_rgb};
use lifelike_appliance::camera::depthai::{DepthAiSource, SidecarConfig, default_script, write_simulation};
use lifelike_appliance::camera::framing::{self, Message, ReadError};
use lifelike_appliance::camera::v4l2::{
    self, Offer, PixelFormat, Preference, RawBuffer, Replay, StreamFormat, choose_format, decode, write_recording,
};
use lifelike_core::frame::{DepthImage, Frame, FrameSource, Intrinsics};
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lifelike-camera-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A test card: smooth gradients, saturated patches and fine detail.
fn card(w: u32, h: u32, k: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let patch = (x * 6 / w) as usize;
        if y < h / 3 {
            let bars = [[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [0, 255, 255], [255, 0, 255]];
            Rgb(bars[(patch + k as usize) % 6])
        } else if y < 2 * h / 3 {
            Rgb([(x * 255 / w) as u8, (y * 255 / h) as u8, ((x + y + k) % 256) as u8])
        } else {
            let v = if (x / 2 + y / 2 + k).is_multiple_of(2) { 230 } else { 20 };
            Rgb([v, v, v])
        }
    })
}

fn weights(m: Matrix) -> (f64, f64) {
    match m {
        Matrix::Bt601 => (0.299, 0.114),
        Matrix::Bt709 => (0.2126, 0.0722),
    }
}

/// The test's own YUYV encoder (the standard's forward equations in f64; chroma of each pixel pair averaged).
fn encode_yuyv(img: &RgbImage, e: Ycbcr, stride: usize) -> Vec<u8> {
    let (kr, kb) = weights(e.matrix);
    let kg = 1.0 - kr - kb;
    let (ys, cs, y0) = match e.range {
        Range::Limited => (219.0, 224.0, 16.0),
        Range::Full => (255.0, 255.0, 0.0),
    };
    let (w, h) = img.dimensions();
    let mut out = vec![0u8; stride * h as usize];
    for y in 0..h {
        for x in (0..w).step_by(2) {
            let mut yy = [0.0; 2];
            let (mut cb, mut cr) = (0.0, 0.0);
            for k in 0..2 {
                let p = img.get_pixel(x + k, y).0.map(|v| v as f64 / 255.0);
                let l = kr * p[0] + kg * p[1] + kb * p[2];
                yy[k as usize] = l;
                cb += 0.5 * (p[2] - l) / (2.0 * (1.0 - kb));
                cr += 0.5 * (p[0] - l) / (2.0 * (1.0 - kr));
            }
            let q = |v: f64| v.round().clamp(0.0, 255.0) as u8;
            let o = y as usize * stride + 2 * x as usize;
            out[o] = q(y0 + ys * yy[0]);
            out[o + 1] = q(128.0 + cs * cb);
            out[o + 2] = q(y0 + ys * yy[1]);
            out[o + 3] = q(128.0 + cs * cr);
        }
    }
    out
}

/// The reference decoder: the standard's inverse equations in f64, rounded once.
fn reference_decode(data: &[u8], w: u32, h: u32, stride: usize, e: Ycbcr) -> RgbImage {
    let (kr, kb) = weights(e.matrix);
    let kg = 1.0 - kr - kb;
    let (ys, cs, y0) = match e.range {
        Range::Limited => (219.0, 224.0, 16.0),
        Range::Full => (255.0, 255.0, 0.0),
    };
    RgbImage::from_fn(w, h, |x, y| {
        let o = y as usize * stride + 2 * (x as usize & !1);
        let l = (data[o + 2 * (x as usize & 1)] as f64 - y0) / ys;
        let cb = (data[o + 1] as f64 - 128.0) / cs;
        let cr = (data[o + 3] as f64 - 128.0) / cs;
        let r = l + 2.0 * (1.0 - kr) * cr;
        let b = l + 2.0 * (1.0 - kb) * cb;
        let g = (l - kr * r - kb * b) / kg;
        Rgb([r, g, b].map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8))
    })
}

fn max_diff(a: &RgbImage, b: &RgbImage) -> u8 {
    a.as_raw().iter().zip(b.as_raw()).map(|(x, y)| x.abs_diff(*y)).max().unwrap()
}

fn mean_diff(a: &RgbImage, b: &RgbImage) -> f64 {
    a.as_raw().iter().zip(b.as_raw()).map(|(x, y)| x.abs_diff(*y) as f64).sum::<f64>() / a.as_raw().len() as f64
}

#[test]
fn yuyv_matches_the_standards_equations_for_each_matrix_and_range() {
    let img = card(96, 48, 0);
    for matrix in [Matrix::Bt601, Matrix::Bt709] {
        for range in [Range::Limited, Range::Full] {
            let e = Ycbcr { matrix, range };
            let data = encode_yuyv(&img, e, 96 * 2);
            let ours = yuyv_to_rgb(&data, 96, 48, 0, e).unwrap();
            let reference = reference_decode(&data, 96, 48, 96 * 2, e);
            // Fixed point against f64: at most one rounding step apart.
            assert!(max_diff(&ours, &reference) <= 1, "{e:?}: {}", max_diff(&ours, &reference));
            // And the known image comes back (chroma is shared by pixel pairs, so edges blur a little).
            let m = mean_diff(&ours, &img);
            assert!(m < 2.5, "{e:?}: mean error {m} against the card");
            // The wrong matrix is visibly wrong: the test can tell them apart.
            let other = Ycbcr { matrix: if matrix == Matrix::Bt601 { Matrix::Bt709 } else { Matrix::Bt601 }, range };
            let wrong = yuyv_to_rgb(&data, 96, 48, 0, other).unwrap();
            assert!(mean_diff(&wrong, &img) > 2.0 * m + 1.0, "{e:?}");
        }
    }
    // 75% red of the BT.601 colour bars, Y 65 Cb 100 Cr 212 (rounded codes): Y' = 49/219, Cb = -28/224,
    // Cr = 84/224, so R = Y' + 1.402 Cr = 0.7495 (191.1), G = -0.001 (0), B = Y' + 1.772 Cb = 0.0022 (0.57 -> 1).
    let red = yuyv_to_rgb(&[65, 100, 65, 212], 2, 1, 0, Ycbcr::WEBCAM).unwrap();
    assert_eq!(red.as_raw(), &[191, 0, 1, 191, 0, 1], "75% red");
}

#[test]
fn yuyv_honours_the_stride_and_refuses_bad_buffers() {
    let img = card(64, 20, 1);
    let packed = encode_yuyv(&img, Ycbcr::WEBCAM, 128);
    let padded = encode_yuyv(&img, Ycbcr::WEBCAM, 160);
    let a = yuyv_to_rgb(&packed, 64, 20, 128, Ycbcr::WEBCAM).unwrap();
    let b = yuyv_to_rgb(&padded, 64, 20, 160, Ycbcr::WEBCAM).unwrap();
    assert_eq!(a, b);
    // The last row needs no padding after it.
    let trimmed = &padded[..160 * 19 + 128];
    assert_eq!(yuyv_to_rgb(trimmed, 64, 20, 160, Ycbcr::WEBCAM).unwrap(), a);
    let e = yuyv_to_rgb(&padded[..160 * 19], 64, 20, 160, Ycbcr::WEBCAM).unwrap_err();
    assert!(e.contains("short"), "{e}");
    assert!(yuyv_to_rgb(&packed, 63, 20, 0, Ycbcr::WEBCAM).unwrap_err().contains("even"));
    assert!(yuyv_to_rgb(&packed, 64, 20, 100, Ycbcr::WEBCAM).unwrap_err().contains("stride"));
}

fn jpeg(img: &RgbImage) -> Vec<u8> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .write_image(img.as_raw(), img.width(), img.height(), image::ExtendedColorType::Rgb8)
        .unwrap();
    out
}

/// The JPEG without its DHT segments, as many UVC cameras send MJPEG.
fn strip_huffman_tables(data: &[u8]) -> Vec<u8> {
    let mut out = data[..2].to_vec();
    let mut i = 2;
    loop {
        let marker = data[i + 1];
        if marker == 0xDA {
            out.extend_from_slice(&data[i..]);
            return out;
        }
        let len = u16::from_be_bytes([data[i + 2], data[i + 3]]) as usize;
        if marker != 0xC4 {
            out.extend_from_slice(&data[i..i + 2 + len]);
        }
        i += 2 + len;
    }
}

#[test]
fn mjpeg_decodes_like_the_reference_with_and_without_huffman_tables() {
    let img = card(160, 96, 2);
    let data = jpeg(&img);
    let reference = image::load_from_memory(&data).unwrap().to_rgb8();
    assert_eq!(mjpeg_to_rgb(&data).unwrap(), reference);
    let stripped = strip_huffman_tables(&data);
    assert!(has_huffman_tables(&data) && !has_huffman_tables(&stripped));
    // Without the tables the standard ones of Annex K are used (which the encoder also used): the same image.
    assert_eq!(mjpeg_to_rgb(&stripped).unwrap(), reference);
    let e = mjpeg_to_rgb(b"not a jpeg at all").unwrap_err();
    assert!(e.contains("SOI"), "{e}");
    // A buffer cut short (a lost USB transfer) is refused, though the decoder itself would pad it.
    let e = mjpeg_to_rgb(&data[..data.len() * 2 / 3]).unwrap_err();
    assert!(e.contains("truncated"), "{e}");
    // Padding after the end marker (some cameras report the whole buffer) is fine.
    let mut padded = data.clone();
    padded.extend_from_slice(&[0; 100]);
    assert_eq!(mjpeg_to_rgb(&padded).unwrap(), reference);
}

fn offer(f: &[u8; 4], sizes: &[(u32, u32)]) -> Offer {
    Offer { fourcc: *f, sizes: sizes.to_vec() }
}

#[test]
fn format_choice_prefers_mjpeg_and_names_what_the_camera_offers() {
    let cam = [offer(b"YUYV", &[(640, 480), (1280, 720), (1920, 1080)]), offer(b"MJPG", &[(640, 480), (1920, 1080)])];
    assert_eq!(choose_format(&cam, Some((1920, 1080)), Preference::Auto), Ok((PixelFormat::Mjpeg, 1920, 1080)));
    assert_eq!(choose_format(&cam, Some((1280, 720)), Preference::Auto), Ok((PixelFormat::Yuyv, 1280, 720)));
    assert_eq!(choose_format(&cam, None, Preference::Auto), Ok((PixelFormat::Mjpeg, 1920, 1080)));
    let yuyv = Preference::Only(PixelFormat::Yuyv);
    assert_eq!(choose_format(&cam, Some((1920, 1080)), yuyv), Ok((PixelFormat::Yuyv, 1920, 1080)));
    let e = choose_format(&cam, Some((1024, 768)), Preference::Auto).unwrap_err();
    assert!(e.contains("no 1024x768") && e.contains("MJPG (640x480, 1920x1080)"), "{e}");
    let h264 = [offer(b"H264", &[(1920, 1080)]), offer(b"GREY", &[(640, 480)])];
    let e = choose_format(&h264, None, Preference::Auto).unwrap_err();
    assert!(e.contains("offers no YUYV or MJPEG") && e.contains("H264 (1920x1080)"), "{e}");
}

#[test]
fn a_missing_device_is_a_clear_error() {
    let e = match v4l2::device::open(std::path::Path::new("/dev/video-lifelike-missing"), None, Preference::Auto) {
        Err(e) => e,
        Ok(_) => panic!("opened a device that does not exist"),
    };
    assert!(e.contains("/dev/video-lifelike-missing: no camera there"), "{e}");
    let mut source =
        v4l2::V4l2Source::device(std::path::Path::new("/dev/video-lifelike-missing"), None, Preference::Auto, 60.0);
    let e = source.grab().unwrap_err().to_string();
    assert!(e.contains("no camera there"), "{e}");
}

fn buffers(pixel: PixelFormat, n: usize) -> (StreamFormat, Vec<RawBuffer>) {
    let (w, h) = (128, 72);
    let format = StreamFormat {
        pixel,
        width: w,
        height: h,
        stride: if pixel == PixelFormat::Yuyv { 2 * w } else { 0 },
        ycbcr: Ycbcr::WEBCAM,
    };
    let list = (0..n)
        .map(|k| {
            let img = card(w, h, k as u32);
            let bytes = match pixel {
                PixelFormat::Yuyv => encode_yuyv(&img, Ycbcr::WEBCAM, 2 * w as usize),
                PixelFormat::Mjpeg if k % 2 == 1 => strip_huffman_tables(&jpeg(&img)),
                PixelFormat::Mjpeg => jpeg(&img),
            };
            RawBuffer { bytes, timestamp_us: 5_000_000 + 33_333 * k as u64, sequence: k as u32 }
        })
        .collect();
    (format, list)
}

#[test]
fn a_replayed_stream_gives_the_decoded_references_and_reconnects() {
    let dir = tempdir("replay");
    for pixel in [PixelFormat::Yuyv, PixelFormat::Mjpeg] {
        let (format, list) = buffers(pixel, 6);
        let path = dir.join(format!("{pixel:?}.rec"));
        let mut file = Vec::new();
        write_recording(&mut file, &format, &list).unwrap();
        std::fs::write(&path, &file).unwrap();
        let (mut source, locks) = Replay::source(path.clone(), false, 60.0);
        // Each frame is exactly what decoding its buffer on its own gives (image's JPEG decoder for MJPEG, the
        // converter for YUYV), at the buffer's time since the first.
        for (k, b) in list.iter().enumerate() {
            let frame = source.grab().unwrap();
            let reference = match pixel {
                PixelFormat::Mjpeg if k % 2 == 0 => image::load_from_memory(&b.bytes).unwrap().to_rgb8(),
                PixelFormat::Mjpeg => mjpeg_to_rgb(&b.bytes).unwrap(),
                PixelFormat::Yuyv => yuyv_to_rgb(&b.bytes, 128, 72, 256, Ycbcr::WEBCAM).unwrap(),
            };
            assert!(frame.rgb == reference, "{pixel:?} frame {k} differs from its decoded reference");
            assert_eq!(frame.rgb, decode(&format, b).unwrap());
            assert_eq!(frame.timestamp_us, 33_333 * k as u64);
            assert_eq!((frame.intrinsics.width, frame.intrinsics.height), (128, 72));
            assert!(frame.depth.is_none());
        }
        assert!(source.describe().contains("128x72"), "{}", source.describe());
        // The end of the recording is an unplugged camera; the next grab opens it again (the camera is back).
        let e = source.grab().unwrap_err().to_string();
        assert!(e.contains("stopped delivering frames"), "{e}");
        assert!(source.describe().contains("not open"));
        // The capture's exposure lock is re-applied when the camera comes back in its automatic mode.
        source.lock_exposure(true).unwrap();
        assert_eq!(source.grab().unwrap().rgb, decode(&format, &list[0]).unwrap());
        // Unplugged for good: a clear error until it is back.
        std::fs::remove_file(&path).unwrap();
        for _ in 0..6 {
            let _ = source.grab();
        }
        let e = source.grab().unwrap_err().to_string();
        assert!(e.contains("no such camera recording"), "{e}");
        std::fs::write(&path, &file).unwrap();
        assert_eq!(source.grab().unwrap().rgb, decode(&format, &list[0]).unwrap());
        assert_eq!(*locks.lock().unwrap(), vec![true, true], "locked once, re-locked after each reconnect");
        source.lock_exposure(false).unwrap();
        assert_eq!(locks.lock().unwrap().last(), Some(&false));
    }
    // A corrupt buffer between good ones (a lost USB transfer) is skipped; a camera sending only bad ones fails.
    let (format, mut list) = buffers(PixelFormat::Mjpeg, 3);
    let half = list[1].bytes.len() / 2;
    list[1].bytes.truncate(half);
    let path = dir.join("glitch.rec");
    let mut file = Vec::new();
    write_recording(&mut file, &format, &list).unwrap();
    std::fs::write(&path, &file).unwrap();
    let (mut source, _) = Replay::source(path.clone(), false, 60.0);
    assert!(source.grab().unwrap().rgb == decode(&format, &list[0]).unwrap());
    let after = source.grab().unwrap();
    assert!(after.rgb == decode(&format, &list[2]).unwrap() && after.timestamp_us == 2 * 33_333);
    for b in &mut list {
        b.bytes.truncate(100);
    }
    let mut file = Vec::new();
    write_recording(&mut file, &format, &[list.clone(), list.clone()].concat()).unwrap();
    std::fs::write(&path, &file).unwrap();
    let (mut source, _) = Replay::source(path, false, 60.0);
    let e = source.grab().unwrap_err().to_string();
    assert!(e.contains(&format!("{} buffers in a row could not be decoded", v4l2::MAX_BAD_BUFFERS)), "{e}");
    // A recording that lies about its size is refused frame by frame, not decoded into the wrong shape.
    let (mut format, list) = buffers(PixelFormat::Mjpeg, 1);
    format.width = 64;
    let mut file = Vec::new();
    write_recording(&mut file, &format, &list).unwrap();
    let mut r = Replay::parse(&file, false).unwrap();
    let e = decode(&v4l2::BufferStream::format(&r), &v4l2::BufferStream::next(&mut r).unwrap()).unwrap_err();
    assert!(e.contains("decoded to 128x72, but the stream is 64x72"), "{e}");
    assert!(Replay::parse(&file[..file.len() - 10], false).err().unwrap().contains("truncated"));
    assert!(Replay::parse(b"LLV4L2R0", false).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------------------------
// The framing

fn oak_like_frame(w: u32, h: u32, k: u32) -> Frame {
    Frame {
        timestamp_us: 1234 + k as u64,
        rgb: card(w, h, k),
        depth: Some(DepthImage {
            width: w,
            height: h,
            millimetres: (0..w * h).map(|i| if i % 7 == 0 { 0 } else { (1500 + i % 1000 + k) as u16 }).collect(),
        }),
        intrinsics: Intrinsics {
            width: w,
            height: h,
            fx: 812.25,
            fy: 811.5,
            cx: w as f32 / 2.0 - 0.25,
            cy: h as f32 / 2.0,
        },
    }
}

#[test]
fn framing_round_trips_and_refuses_every_corruption() {
    let frame = oak_like_frame(40, 24, 3);
    let mut bytes = Vec::new();
    framing::write_text(&mut bytes, framing::KIND_HELLO, "hello").unwrap();
    framing::write_frame(&mut bytes, &frame, 9, true).unwrap();
    let mut r = &bytes[..];
    assert!(matches!(framing::read_message(&mut r).unwrap(), Message::Hello(t) if t == "hello"));
    match framing::read_message(&mut r).unwrap() {
        Message::Frame { frame: f, sequence, empty_booth } => {
            assert_eq!((sequence, empty_booth), (9, true));
            assert_eq!(
                (f.rgb, f.depth, f.intrinsics, f.timestamp_us),
                (frame.rgb.clone(), frame.depth.clone(), frame.intrinsics, 1237)
            );
        }
        m => panic!("{m:?}"),
    }
    assert!(matches!(framing::read_message(&mut r), Err(ReadError::Closed)));
    let start = bytes.len() - (framing::HEADER_LEN + 40 * 24 * 5);
    // Any flipped bit, in the header or either payload, is caught by a size or checksum check.
    for offset in (start..bytes.len()).step_by(37).chain([start, start + 4, start + 71, bytes.len() - 1]) {
        let mut bad = bytes[start..].to_vec();
        bad[offset - start] ^= 0x10;
        match framing::read_message(&mut &bad[..]) {
            Err(ReadError::Garbage(_)) => {}
            other => panic!("a flipped bit at {} gave {other:?}", offset - start),
        }
    }
    // A torn stream, a foreign stream and a newer sidecar.
    let torn = &bytes[start..bytes.len() - 5];
    assert!(matches!(framing::read_message(&mut &torn[..]), Err(ReadError::Torn(m)) if m.ends_with("bytes")));
    let e = framing::read_message(
        &mut &b"GET / HTTP/1.1\r\n\r\n...................................................................."[..],
    );
    assert!(matches!(e, Err(ReadError::Garbage(m)) if m.contains("magic")));
    let mut v2 = bytes[start..start + framing::HEADER_LEN].to_vec();
    v2[4] = 2;
    let c = crc32fast::hash(&v2[..68]);
    v2[68..72].copy_from_slice(&c.to_le_bytes());
    assert!(matches!(framing::read_message(&mut &v2[..]), Err(ReadError::Garbage(m)) if m.contains("version 2")));
    // A valid header asking for a 60000-pixel-wide frame is refused before anything is allocated.
    let mut huge = bytes[start..start + framing::HEADER_LEN].to_vec();
    huge[28..32].copy_from_slice(&60000u32.to_le_bytes());
    let c = crc32fast::hash(&huge[..68]);
    huge[68..72].copy_from_slice(&c.to_le_bytes());
    assert!(matches!(framing::read_message(&mut &huge[..]), Err(ReadError::Garbage(m)) if m.contains("60000x24")));
}

// ---------------------------------------------------------------------------------------------------------------
// The sidecar

fn python() -> PathBuf {
    let p = std::env::var_os("LIFELIKE_DEPTHAI_PYTHON")
        .map(PathBuf::from)
        .expect("LIFELIKE_DEPTHAI_PYTHON is not set: run the tests through `cargo xtask test` (it runs the setup)");
    assert!(p.is_file(), "{} is missing: run `cargo xtask setup`", p.display());
    p
}

fn simulation(name: &str, frames: &[(&str, &Frame, bool)]) -> PathBuf {
    let dir = tempdir(name);
    write_simulation(&dir, frames).unwrap();
    dir
}

fn sidecar(dir: &std::path::Path, extra: &[&str]) -> SidecarConfig {
    let mut args = vec!["--simulate", dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    let mut c = SidecarConfig::new(&python(), &default_script(), &args);
    c.frame_timeout = Duration::from_millis(500);
    c.start_timeout = Duration::from_secs(10);
    c.grab_timeout = Duration::from_secs(10);
    c
}

/// Grabs until a frame comes (after a failure the sidecar is restarted), at most `n` tries.
fn grab_until_ok(source: &mut DepthAiSource, n: usize) -> (Frame, Vec<String>) {
    let mut errors = Vec::new();
    for _ in 0..n {
        match source.grab() {
            Ok(f) => return (f, errors),
            Err(e) => errors.push(e.to_string()),
        }
    }
    panic!("no frame after {n} grabs: {errors:?}");
}

#[test]
fn the_simulated_oak_reaches_the_daemon_exactly_as_the_in_process_simulator() {
    let body = lifelike_core::body::BodyModel::load_default().unwrap();
    let mut config = lifelike_sim::BoothConfig::new(4, lifelike_sim::CameraModel::OakD1080p);
    config.resolution = Some((320, 180));
    config.texture_size = 128;
    let mut booth = lifelike_sim::SimulatedBooth::new(&body, config);
    let plate = booth.clean_plate().unwrap();
    let photo = booth.grab().unwrap();
    assert!(photo.depth.is_some());
    let dir = simulation("identity", &[("plate", &plate, true), ("photo", &photo, false)]);
    let mut source = DepthAiSource::start(sidecar(&dir, &[]));
    let got = source.grab().unwrap();
    let got_plate = source.clean_plate().unwrap();
    // Colour, depth and intrinsics are bit-identical: the fit and the geometry stage see what they see in process.
    assert!(got.rgb == photo.rgb && got.depth == photo.depth && got.intrinsics == photo.intrinsics);
    assert!(got_plate.rgb == plate.rgb && got_plate.depth == plate.depth && got_plate.intrinsics == plate.intrinsics);
    assert!(source.describe().contains("simulated OAK 320x180"), "{}", source.describe());
    // Later grabs are fresh frames of the live stream.
    for _ in 0..3 {
        assert!(source.grab().unwrap().rgb == photo.rgb);
    }
    assert_eq!(source.stats().starts, 1);
    assert!(source.stats().failures.is_empty());
    drop(source);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_killed_sidecar_is_an_error_then_restarted() {
    let frame = oak_like_frame(64, 36, 0);
    let dir = simulation("kill", &[("live", &frame, false)]);
    let mut source = DepthAiSource::start(sidecar(&dir, &["--fps", "60"]));
    for _ in 0..3 {
        source.grab().unwrap();
    }
    let pid = source.stats().pid.expect("running");
    // SAFETY: kill on our own child's pid.
    assert_eq!(unsafe { libc::kill(pid as i32, libc::SIGKILL) }, 0);
    let killed = Instant::now();
    // Frames read before the kill may still come; then the failure, once; then the restarted sidecar's frames.
    let mut errors = Vec::new();
    for _ in 0..20 {
        if let Err(e) = source.grab() {
            errors.push(e.to_string());
            break;
        }
    }
    let (f, more) = grab_until_ok(&mut source, 3);
    println!("recovered {:.0} ms after SIGKILL", killed.elapsed().as_secs_f64() * 1e3);
    assert!(f.rgb == frame.rgb);
    assert!(more.is_empty(), "{more:?}");
    assert_eq!(errors.len(), 1, "the kill was not reported");
    assert!(errors[0].contains("exited") && errors[0].contains("signal: 9"), "{errors:?}");
    let stats = source.stats();
    assert_eq!(stats.starts, 2);
    assert_ne!(stats.pid, Some(pid));
    drop(source);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn garbage_and_a_hang_are_errors_then_restarted() {
    let frame = oak_like_frame(64, 36, 1);
    let dir = simulation("faults", &[("live", &frame, false)]);
    for (fault, expect) in [("--garbage-after", "garbage"), ("--hang-after", "hung"), ("--exit-after", "exited")] {
        let mut source = DepthAiSource::start(sidecar(&dir, &[fault, "2", "--fps", "20"]));
        let mut seen = Vec::new();
        let mut frames = 0;
        // Two good frames per sidecar, then the fault: errors and frames alternate as it is restarted.
        while seen.len() < 2 {
            match source.grab() {
                Ok(f) => {
                    assert!(f.rgb == frame.rgb);
                    frames += 1;
                }
                Err(e) => seen.push(e.to_string()),
            }
        }
        assert!(seen.iter().all(|e| e.contains(expect)), "{fault}: {seen:?}");
        assert!(frames >= 1, "{fault}: {frames} frames");
        assert!(source.stats().starts >= 2, "{fault}: restarted");
        let (f, _) = grab_until_ok(&mut source, 3);
        assert!(f.rgb == frame.rgb);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_real_sdk_without_a_device_and_a_missing_interpreter_are_errors() {
    // The shipped script on the venv's depthai 3.12.0, with no OAK attached: its error message reaches the daemon.
    let mut c = SidecarConfig::new(&python(), &default_script(), &[]);
    c.grab_timeout = Duration::from_secs(60);
    let mut source = DepthAiSource::start(c);
    let e = source.grab().unwrap_err().to_string();
    assert!(e.contains("no OAK camera found"), "{e}");
    drop(source);
    let mut c = SidecarConfig::new(std::path::Path::new("/nonexistent/python"), &default_script(), &[]);
    c.grab_timeout = Duration::from_secs(5);
    let mut source = DepthAiSource::start(c);
    let e = source.grab().unwrap_err().to_string();
    assert!(e.contains("cannot start /nonexistent/python"), "{e}");
    assert_eq!(source.stats().starts, 0);
}

#[test]
fn lifelike_camera_replays_a_recording_to_the_decoded_frames() {
    let dir = tempdir("tool");
    let (format, list) = buffers(PixelFormat::Mjpeg, 3);
    let mut file = Vec::new();
    write_recording(&mut file, &format, &list).unwrap();
    std::fs::write(dir.join("cam.rec"), &file).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lifelike-camera"))
        .arg("replay")
        .arg(dir.join("cam.rec"))
        .arg(dir.join("frames"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("3 frames decoded"));
    for (k, b) in list.iter().enumerate() {
        let png = image::open(dir.join(format!("frames/frame-{k:04}.png"))).unwrap().to_rgb8();
        assert!(png == decode(&format, b).unwrap(), "frame {k}");
    }
    // Not a recording: a clear error, no frames.
    std::fs::write(dir.join("bad.rec"), b"hello").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lifelike-camera"))
        .args(["replay"])
        .arg(dir.join("bad.rec"))
        .arg(dir.join("none"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a lifelike V4L2 recording"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_exposure_hold_reaches_the_sidecar_and_survives_a_restart() {
    let frame = oak_like_frame(64, 36, 2);
    let dir = simulation("exposure", &[("live", &frame, false)]);
    let mut source = DepthAiSource::start(sidecar(&dir, &["--fps", "60"]));
    source.grab().unwrap();
    source.hold_exposure(true).unwrap();
    assert_eq!(source.stats().controls, vec!["hold-exposure"]);
    // A sidecar restarted during the capture is told again, unasked: its camera came back in the automatics.
    let pid = source.stats().pid.unwrap();
    // SAFETY: kill on our own child's pid.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    while source.grab().is_ok() {}
    grab_until_ok(&mut source, 3);
    assert_eq!(source.stats().controls, vec!["hold-exposure", "hold-exposure"]);
    source.hold_exposure(false).unwrap();
    assert_eq!(source.stats().controls.last().map(String::as_str), Some("auto-exposure"));
    drop(source);
    // A sidecar that stopped reading does not confirm: an error, not a wait forever (here before the hang is
    // noticed and the sidecar replaced).
    let mut config = sidecar(&dir, &["--hang-after", "1"]);
    (config.frame_timeout, config.grab_timeout) = (Duration::from_secs(30), Duration::from_millis(500));
    let mut source = DepthAiSource::start(config);
    source.grab().unwrap();
    let e = source.hold_exposure(true).unwrap_err();
    assert!(e.contains("not confirmed"), "{e}");
    drop(source);
    std::fs::remove_dir_all(&dir).unwrap();
}
