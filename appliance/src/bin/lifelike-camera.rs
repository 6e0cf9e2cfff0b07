//! `lifelike-camera`: the booth's cameras from a shell, for installing and debugging a booth box.
//!
//! ```text
//! lifelike-camera list                                   V4L2 capture devices with their formats and sizes
//! lifelike-camera record DEVICE OUT.rec [--frames N] [--size WxH] [--format auto|mjpeg|yuyv]
//!                                                        raw buffers of a real camera, for replay in tests
//! lifelike-camera replay IN.rec OUT_DIR                  decode a recording (the daemon's code path) to PNGs
//! ```

use lifelike_appliance::camera::v4l2::{self, BufferStream, PixelFormat, Preference, Replay};
use lifelike_core::frame::FrameSource;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const USAGE: &str = "usage:
  lifelike-camera list
  lifelike-camera record DEVICE OUT.rec [--frames N] [--size WxH] [--format auto|mjpeg|yuyv]
  lifelike-camera replay IN.rec OUT_DIR";

fn list() -> Result<String, String> {
    let devices = v4l2::device::list();
    if devices.is_empty() {
        return Err("no V4L2 capture device found (is the webcam plugged in? `ls /dev/video*`)".into());
    }
    let mut out = String::new();
    for d in devices {
        out.push_str(&format!("{}: {} (driver {}, {})\n", d.path.display(), d.card, d.driver, d.bus));
        for o in d.offers {
            let sizes: Vec<String> = o.sizes.iter().map(|(w, h)| format!("{w}x{h}")).collect();
            let usable = if PixelFormat::from_fourcc(o.fourcc).is_some() { "" } else { " (not used by the booth)" };
            out.push_str(&format!("  {}{usable}: {}\n", String::from_utf8_lossy(&o.fourcc), sizes.join(" ")));
        }
    }
    Ok(out)
}

fn record(args: &[String]) -> Result<String, String> {
    let (device, out) = match args {
        [d, o, ..] => (PathBuf::from(d), PathBuf::from(o)),
        _ => return Err(USAGE.into()),
    };
    let (mut frames, mut size, mut preference) = (30usize, None, Preference::Auto);
    let mut it = args[2..].iter();
    while let Some(flag) = it.next() {
        let value = it.next().ok_or_else(|| format!("{flag} needs a value\n{USAGE}"))?;
        match flag.as_str() {
            "--frames" => frames = value.parse().map_err(|_| format!("--frames {value}: not a number"))?,
            "--size" => {
                let (w, h) = value.split_once('x').ok_or_else(|| format!("--size {value}: expected WxH"))?;
                size = Some((w.parse().map_err(|_| "bad width")?, h.parse().map_err(|_| "bad height")?));
            }
            "--format" => {
                preference = match value.as_str() {
                    "auto" => Preference::Auto,
                    "mjpeg" => Preference::Only(PixelFormat::Mjpeg),
                    "yuyv" => Preference::Only(PixelFormat::Yuyv),
                    other => return Err(format!("--format {other}: expected auto, mjpeg or yuyv")),
                }
            }
            other => return Err(format!("unknown option {other}\n{USAGE}")),
        }
    }
    let mut stream = v4l2::device::open(&device, size, preference)?;
    let format = stream.format();
    let mut buffers = Vec::with_capacity(frames);
    for _ in 0..frames {
        buffers.push(stream.next().map_err(|e| format!("{}: {e}", device.display()))?);
    }
    let mut bytes = Vec::new();
    v4l2::write_recording(&mut bytes, &format, &buffers).map_err(|e| e.to_string())?;
    lifelike_appliance::storage::write_atomically(&out, &bytes).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(format!(
        "{} buffers of {}x{} {:?} written to {}",
        buffers.len(),
        format.width,
        format.height,
        format.pixel,
        out.display()
    ))
}

fn replay(args: &[String]) -> Result<String, String> {
    let [input, out] = args else { return Err(USAGE.into()) };
    let out = Path::new(out);
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let (mut source, _) = Replay::source(PathBuf::from(input), false, 60.0);
    let mut n = 0;
    // The recording's end reads as an unplugged camera: that is where the loop stops.
    while let Ok(frame) = source.grab() {
        let path = out.join(format!("frame-{n:04}.png"));
        frame.rgb.save(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        n += 1;
    }
    if n == 0 {
        return Err(format!(
            "{input}: no frame could be decoded ({})",
            source.grab().err().map(|e| e.to_string()).unwrap_or_default()
        ));
    }
    Ok(format!("{n} frames decoded into {}", out.display()))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("list") => list(),
        Some("record") => record(&args[1..]),
        Some("replay") => replay(&args[1..]),
        _ => Err(USAGE.into()),
    };
    match result {
        Ok(text) => {
            println!("{}", text.trim_end());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("lifelike-camera: {e}");
            ExitCode::FAILURE
        }
    }
}
