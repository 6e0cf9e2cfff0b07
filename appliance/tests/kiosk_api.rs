//! The kiosk's local API: fuzzed and hostile lines never crash the daemon or hold up another client, and only
//! the booth's group may connect to the socket.

mod kiosk_support;

use kiosk_support::*;
use lifelike_appliance::kiosk::api::{Body, Command, MAX_LINE, State, parse_request};
use lifelike_appliance::kiosk::guest::Client;
use std::io::{Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::time::Duration;

#[test]
fn child_daemon() {
    child_main();
}

fn status_ok(c: &mut Client) {
    match c.command(Command::Status, Duration::from_secs(10)) {
        Ok(Some(Body::Status { .. })) => {}
        other => panic!("the well-behaved client got {other:?}"),
    }
}

/// Sends `bytes`, then reads what comes back until the daemon closes the connection.
fn hostile(dir: &std::path::Path, bytes: &[u8]) -> String {
    let mut s = UnixStream::connect(dir.join("kiosk.sock")).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    // The daemon may close before it has read everything (an oversized line): that is the point.
    let _ = s.write_all(bytes);
    // End of input, so a line cut short is seen as such rather than awaited.
    let _ = s.shutdown(std::net::Shutdown::Write);
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    out
}

#[test]
fn fuzzed_lines_close_only_their_own_connection() {
    let dir = booth_dir("fuzz", 30.0);
    let mut daemon = spawn_daemon(&dir, "child_daemon", None, None);
    let mut good = connect(&dir);
    status_ok(&mut good);
    // A client that connects and sends half a line, then stalls, must not hold anyone up.
    let mut stalled = UnixStream::connect(dir.join("kiosk.sock")).unwrap();
    stalled.write_all(b"{\"v\":1,\"cmd\":").unwrap();
    let mut rng = 0x2545_F491_4F6C_DD1Du64;
    let mut random = |n: usize| -> Vec<u8> {
        (0..n)
            .map(|_| {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng as u8
            })
            .collect()
    };
    let mut cases: Vec<(Vec<u8>, &str)> = vec![
        (b"{\"v\":1,\"cmd\":\"start\"".to_vec(), "closed in the middle"),
        (b"{\"v\":1,\"cmd\":\"start\"\n".to_vec(), "not JSON"),
        (b"{\"v\":99,\"cmd\":\"start\"}\n".to_vec(), "version 99"),
        (b"{\"cmd\":\"start\"}\n".to_vec(), "missing schema version"),
        (b"{\"v\":2,\"cmd\":\"self_destruct\"}\n".to_vec(), "not a request"),
        (b"{\"v\":1,\"cmd\":\"start\"}\n".to_vec(), "version 1 is not supported"),
        (b"[1,2,3]\n".to_vec(), "missing schema version"),
        (b"\n".to_vec(), "not JSON"),
        (vec![b'x'; MAX_LINE * 4], "over the limit"),
        ([b"{\"v\":1,\"pad\":\"".to_vec(), vec![b'a'; MAX_LINE + 10], b"\"}\n".to_vec()].concat(), "over the limit"),
    ];
    for n in [1, 7, 100, 4096, 70_000] {
        let mut b = random(n);
        b.retain(|&x| x != b'\n');
        b.push(b'\n');
        cases.push((b, ""));
    }
    for (bytes, reason) in &cases {
        let reply = hostile(&dir, bytes);
        let last = reply.lines().last().unwrap_or("");
        assert!(
            last.contains("protocol_error"),
            "{} bytes: the connection ends with a protocol error: {last}",
            bytes.len()
        );
        assert!(last.contains(reason), "{last} should say {reason}");
        status_ok(&mut good);
    }
    // Valid lines after a valid one keep the connection: a rejected command is an answer, not an error.
    let mut c = connect(&dir);
    assert!(c.command(Command::Export, Duration::from_secs(10)).unwrap_err().contains("not possible in state attract"));
    status_ok(&mut c);
    drop(stalled);
    assert!(daemon.try_wait().unwrap().is_none(), "the daemon is still running");
    kill9(&mut daemon);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The next state message's time left.
fn time_left(c: &mut Client) -> (State, u64) {
    loop {
        if let Body::State { state, time_left_ms, .. } = c.next(Duration::from_secs(10)).unwrap().body {
            return (state, time_left_ms.unwrap());
        }
    }
}

#[test]
fn a_guest_who_keeps_touching_is_not_timed_out_and_the_operator_can_stop_the_daemon() {
    // Guest-facing states time out after 3 s.
    let dir = booth_dir("keepalive", 3.0);
    let mut daemon = spawn_daemon(&dir, "child_daemon", None, None);
    let mut c = connect(&dir);
    let long = Duration::from_secs(10);
    assert_eq!(time_left(&mut c).0, State::Attract);
    let e = c.command(Command::KeepAlive, long).unwrap_err();
    assert!(e.contains("state attract does not wait for the guest"), "{e}");
    let e = c.command(Command::Avatar { offset: 0 }, long).unwrap_err();
    assert!(e.contains("no avatar to send in state attract"), "{e}");

    c.command(Command::Start, long).unwrap();
    let (state, full) = time_left(&mut c);
    assert_eq!(state, State::Consent);
    assert!((2_500..=3_000).contains(&full), "{full} ms left on entering consent");
    // Touches every second for 6 s (twice the timeout): the visit stays, and each keep-alive restarts the clock.
    for _ in 0..6 {
        std::thread::sleep(Duration::from_millis(1_000));
        c.command(Command::KeepAlive, long).unwrap();
        let (state, left) = time_left(&mut c);
        assert_eq!(state, State::Consent, "the guest kept touching");
        assert!(left >= 2_500, "{left} ms left right after a keep-alive");
    }
    let e = c.command(Command::Shutdown { power_off: false }, long).unwrap_err();
    assert!(e.contains("a guest is in a visit"), "{e}");
    // Then nobody touches: the walk-away timeout, as before.
    c.wait_state(Duration::from_secs(6), |s| *s == State::Attract).unwrap();

    let e = c.command(Command::Shutdown { power_off: true }, long).unwrap_err();
    assert!(e.contains("no power_off_command"), "{e}");
    c.command(Command::Shutdown { power_off: false }, long).unwrap();
    let t = std::time::Instant::now();
    let status = loop {
        if let Some(s) = daemon.try_wait().unwrap() {
            break s;
        }
        assert!(t.elapsed() < Duration::from_secs(20), "the daemon did not stop");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "the daemon stopped cleanly: {status}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn request_parser_never_panics() {
    use proptest::prelude::*;
    proptest!(ProptestConfig::with_cases(3000), |(bytes in prop::collection::vec(any::<u8>(), 0..300))| {
        let _ = parse_request(&bytes);
    });
    proptest!(ProptestConfig::with_cases(2000), |(s in "\\{\"v\":[0-9]{1,3},\"(cmd|id)\":(\"[a-z_]{0,12}\"|[0-9]{1,20}|null)\\}")| {
        let _ = parse_request(s.as_bytes());
    });
}

/// Runs `f` in a forked child with the given credentials; returns whether it connected.
fn connects_as(socket: &std::path::Path, uid: u32, gid: u32) -> bool {
    // SAFETY: after fork the child only calls async-signal-safe functions (setgroups, setgid, setuid, socket,
    // connect, _exit); the path is prepared before forking.
    let path = std::ffi::CString::new(socket.to_str().unwrap()).unwrap();
    unsafe {
        let pid = libc::fork();
        assert!(pid >= 0);
        if pid == 0 {
            let ok = libc::setgroups(0, std::ptr::null()) == 0 && libc::setgid(gid) == 0 && libc::setuid(uid) == 0;
            if !ok {
                libc::_exit(3);
            }
            let fd = libc::socket(libc::AF_UNIX, libc::SOCK_STREAM, 0);
            let mut addr: libc::sockaddr_un = std::mem::zeroed();
            addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
            for (i, b) in path.as_bytes().iter().enumerate() {
                addr.sun_path[i] = *b as libc::c_char;
            }
            let r = libc::connect(
                fd,
                &addr as *const _ as *const libc::sockaddr,
                std::mem::size_of::<libc::sockaddr_un>() as u32,
            );
            libc::_exit(if r == 0 { 0 } else { 1 });
        }
        let mut status = 0;
        libc::waitpid(pid, &mut status, 0);
        assert!(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) != 3, "could not drop privileges");
        libc::WEXITSTATUS(status) == 0
    }
}

#[test]
fn only_the_booths_group_may_connect() {
    let dir = booth_dir("perm", 30.0);
    // The folder is open to all, so only the socket's own mode and group decide.
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let cfg =
        std::fs::read_to_string(dir.join("kiosk.toml")).unwrap().replace("[api]\n", "[api]\ngroup = \"nogroup\"\n");
    std::fs::write(dir.join("kiosk.toml"), cfg).unwrap();
    let mut daemon = spawn_daemon(&dir, "child_daemon", None, None);
    let _ = connect(&dir);
    let socket = dir.join("kiosk.sock");
    let meta = std::fs::metadata(&socket).unwrap();
    assert_eq!(meta.permissions().mode() & 0o777, 0o660);
    use std::os::unix::fs::MetadataExt;
    assert_eq!(meta.gid(), 65534, "the socket belongs to the booth's group (nogroup)");
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        // nobody in the group connects; nobody outside it (group `daemon`) does not.
        assert!(connects_as(&socket, 65534, 65534), "a member of the booth's group connects");
        assert!(!connects_as(&socket, 65534, 1), "a process outside the group cannot connect");
    } else {
        eprintln!("not root: cannot drop privileges to test other users; checked mode and group only");
    }
    kill9(&mut daemon);
    let _ = std::fs::remove_dir_all(&dir);
}
