//! systemd's side of the daemon without systemd: a fake NOTIFY_SOCKET that the test reads. The daemon says READY
//! once it listens, pings WATCHDOG from its main loop while the loop runs, and stops pinging when the loop stalls
//! (so systemd's WatchdogSec would restart it), then pings again when the loop moves on.

mod kiosk_support;

use kiosk_support::*;
use std::os::unix::net::UnixDatagram;
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn child_daemon() {
    child_main();
}

/// The next datagram, or None when nothing came within `timeout`.
fn next(socket: &UnixDatagram, timeout: Duration) -> Option<String> {
    socket.set_read_timeout(Some(timeout)).unwrap();
    let mut buf = [0u8; 4096];
    match socket.recv(&mut buf) {
        Ok(n) => Some(String::from_utf8_lossy(&buf[..n]).into_owned()),
        Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => None,
        Err(e) => panic!("reading the notify socket: {e}"),
    }
}

#[test]
fn the_main_loop_pings_the_watchdog_and_a_stalled_loop_stops_pinging() {
    let dir = booth_dir("watchdog", 30.0);
    let notify = dir.join("notify.sock");
    let socket = UnixDatagram::bind(&notify).unwrap();
    // WatchdogSec=200ms: a ping every 100 ms.
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_daemon", "--nocapture", "--test-threads", "1"])
        .env("KIOSK_CHILD_CONFIG", dir.join("kiosk.toml"))
        .env("LIFELIKE_KIOSK_FAULTS", dir.join("faults"))
        .env("NOTIFY_SOCKET", &notify)
        .env("WATCHDOG_USEC", "200000")
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let first = next(&socket, WAIT).expect("the daemon said nothing");
    assert_eq!(first.trim(), "READY=1");
    for _ in 0..3 {
        let m = next(&socket, Duration::from_secs(5)).expect("no watchdog ping while the loop runs");
        assert_eq!(m.trim(), "WATCHDOG=1");
    }
    // Stall the main loop; pings sent before it stopped are already queued on the socket: drain them.
    std::fs::write(dir.join("faults/pause-main-loop"), b"").unwrap();
    wait_paused(&dir, "main-loop");
    while next(&socket, Duration::from_millis(1)).is_some() {}
    // Five watchdog periods of silence: systemd would have killed and restarted it.
    let stalled = Instant::now();
    let during = next(&socket, Duration::from_secs(1));
    assert_eq!(during, None, "a stalled main loop still pinged");
    assert!(stalled.elapsed() >= Duration::from_millis(900));
    // The loop moves on: pings again.
    std::fs::remove_file(dir.join("faults/pause-main-loop")).unwrap();
    let m = next(&socket, Duration::from_secs(5)).expect("no ping after the loop resumed");
    assert_eq!(m.trim(), "WATCHDOG=1");
    kill9(&mut child);
    std::fs::remove_dir_all(&dir).unwrap();
}
