//! The DepthAI sidecar path at 1080p: the real script in `--simulate` mode sending the simulator's OAK frames
//! (colour + aligned depth, 10.4 MB a frame) through the framing to the daemon's source, every checksum
//! verified; frames per second over a few seconds, then the time from SIGKILL of the sidecar to the next frame
//! the daemon gets, several times. Prints figures, asserts nothing (`cargo xtask bench`).

use lifelike_appliance::camera::depthai::{DepthAiSource, SidecarConfig, default_script, write_simulation};
use lifelike_core::frame::FrameSource;
use std::time::{Duration, Instant};

fn main() {
    let python =
        std::env::var_os("LIFELIKE_DEPTHAI_PYTHON").expect("LIFELIKE_DEPTHAI_PYTHON (run `cargo xtask bench`)");
    let body = lifelike_core::body::BodyModel::load_default().expect("body asset");
    let mut config = lifelike_sim::BoothConfig::new(7, lifelike_sim::CameraModel::OakD1080p);
    config.texture_size = 512;
    let mut booth = lifelike_sim::SimulatedBooth::new(&body, config);
    let plate = booth.clean_plate().unwrap();
    let photo = booth.grab().unwrap();
    let dir = std::env::temp_dir().join(format!("lifelike-sidecar-bench-{}", std::process::id()));
    write_simulation(&dir, &[("plate", &plate, true), ("guest", &photo, false)]).unwrap();
    let (w, h) = photo.rgb.dimensions();
    let args = ["--simulate", dir.to_str().unwrap()];
    let mut source = DepthAiSource::start(SidecarConfig::new(python.as_ref(), &default_script(), &args));
    source.grab().expect("first frame");
    // Warm up, then count.
    let warm = Instant::now();
    while warm.elapsed() < Duration::from_secs(1) {
        source.grab().unwrap();
    }
    let (t, received) = (Instant::now(), source.stats().frames);
    let mut grabbed = 0u64;
    while t.elapsed() < Duration::from_secs(5) {
        let f = source.grab().unwrap();
        assert_eq!(f.rgb.dimensions(), (w, h));
        grabbed += 1;
    }
    let s = t.elapsed().as_secs_f64();
    let verified = source.stats().frames - received;
    let mb = (w * h * 5) as f64 / 1e6;
    println!(
        "sidecar {w}x{h} colour+depth ({mb:.1} MB/frame): {:.1} frames/s received with checksums verified \
         ({:.0} MB/s), {:.1} frames/s grabbed by the daemon",
        verified as f64 / s,
        verified as f64 * mb / s,
        grabbed as f64 / s
    );
    let mut recovery = Vec::new();
    for _ in 0..5 {
        // Killed while streaming, as a camera glitch mid-visit would (a sidecar that fails early backs off).
        let streaming = Instant::now();
        while streaming.elapsed() < Duration::from_millis(2500) {
            let _ = source.grab();
        }
        let pid = source.stats().pid.expect("running");
        let killed = Instant::now();
        // SAFETY: kill on our own child's pid.
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        loop {
            if source.grab().is_ok() && source.stats().pid != Some(pid) {
                break;
            }
        }
        recovery.push(killed.elapsed().as_secs_f64() * 1e3);
    }
    recovery.sort_by(f64::total_cmp);
    println!(
        "recovery after SIGKILL of the sidecar (kill -> next frame at the daemon), 5 runs: min {:.0} ms, median {:.0} ms, max {:.0} ms",
        recovery[0], recovery[2], recovery[4]
    );
    drop(source);
    let _ = std::fs::remove_dir_all(&dir);
}
