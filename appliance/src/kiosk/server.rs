//! The API's Unix socket: mode 0660 and the booth's group, so only the booth's own processes connect. Each client
//! has a reader thread (lines of at most `api::MAX_LINE` bytes; anything malformed gets one protocol error and
//! the connection closes) and a writer thread fed by a bounded queue, so one slow or hostile client never holds up
//! the daemon or another client.

use super::Input;
use super::api::{MAX_LINE, parse_request};
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::fs::{DirBuilderExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::mpsc::Sender;

/// Messages queued per client before it counts as stuck and is dropped.
const QUEUE: usize = 256;

pub struct Server {
    path: PathBuf,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn group_id(name: &str) -> Result<libc::gid_t, String> {
    let c = std::ffi::CString::new(name).map_err(|_| format!("api.group `{name}` is not a valid name"))?;
    // SAFETY: getgrnam returns a pointer into static storage or null; we read one field at once.
    let g = unsafe { libc::getgrnam(c.as_ptr()) };
    if g.is_null() {
        return Err(format!("api.group `{name}`: no such group"));
    }
    Ok(unsafe { (*g).gr_gid })
}

impl Server {
    pub fn bind(path: &Path, group: Option<&str>, inputs: Sender<Input>) -> Result<Server, String> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| format!("socket folder {}: {e}", dir.display()))?;
        }
        // A socket file left by a killed daemon: remove it unless a daemon still answers there.
        if path.exists() {
            if UnixStream::connect(path).is_ok() {
                return Err(format!("another daemon is listening on {}", path.display()));
            }
            std::fs::remove_file(path).map_err(|e| format!("stale socket {}: {e}", path.display()))?;
        }
        // Bound inside a private (0700) folder beside it and renamed into place once its group and mode are set:
        // no client may reach the socket while it still has the umask's mode (open to everyone).
        let private = path.with_file_name(format!(".kiosk-socket-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&private);
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&private)
            .map_err(|e| format!("socket folder {}: {e}", private.display()))?;
        let staging = private.join("socket");
        let listener = UnixListener::bind(&staging).map_err(|e| {
            let _ = std::fs::remove_dir_all(&private);
            format!("socket {}: {e}", path.display())
        })?;
        let prepared = (|| {
            if let Some(g) = group {
                let gid = group_id(g)?;
                use std::os::unix::ffi::OsStrExt;
                let c = std::ffi::CString::new(staging.as_os_str().as_bytes()).map_err(|e| e.to_string())?;
                // SAFETY: a valid path; -1 keeps the owner.
                if unsafe { libc::chown(c.as_ptr(), u32::MAX, gid) } != 0 {
                    return Err(format!("socket {}: chgrp {g}: {}", path.display(), std::io::Error::last_os_error()));
                }
            }
            std::fs::set_permissions(&staging, std::fs::Permissions::from_mode(0o660))
                .map_err(|e| format!("socket {}: {e}", path.display()))?;
            std::fs::rename(&staging, path).map_err(|e| format!("socket {}: {e}", path.display()))
        })();
        let _ = std::fs::remove_dir_all(&private);
        prepared?;
        std::thread::Builder::new()
            .name("kiosk-accept".into())
            .spawn(move || {
                let mut next = 1u64;
                for stream in listener.incoming() {
                    let Ok(stream) = stream else { continue };
                    serve(stream, next, inputs.clone());
                    next += 1;
                }
            })
            .map_err(|e| format!("cannot start the API thread: {e}"))?;
        Ok(Server { path: path.to_path_buf() })
    }
}

fn serve(stream: UnixStream, client: u64, inputs: Sender<Input>) {
    let (tx, rx) = std::sync::mpsc::sync_channel::<Option<String>>(QUEUE);
    let Ok(mut writer) = stream.try_clone() else { return };
    // A client that stops reading must not pin its writer thread forever.
    let _ = writer.set_write_timeout(Some(std::time::Duration::from_secs(5)));
    if inputs.send(Input::Connected { client, tx }).is_err() {
        return;
    }
    let _ = std::thread::Builder::new().name(format!("kiosk-client-{client}-out")).spawn(move || {
        // None (after a protocol error) ends our side of the connection; the daemon dropping us closes both.
        let how = loop {
            match rx.recv() {
                Ok(Some(line)) => {
                    if writer.write_all(line.as_bytes()).is_err() {
                        break std::net::Shutdown::Both;
                    }
                }
                Ok(None) => break std::net::Shutdown::Write,
                Err(_) => break std::net::Shutdown::Both,
            }
        };
        let _ = writer.shutdown(how);
    });
    let _ = std::thread::Builder::new().name(format!("kiosk-client-{client}-in")).spawn(move || {
        let mut reader = BufReader::new(stream);
        let mut line = Vec::new();
        loop {
            line.clear();
            // One byte over the limit tells an oversized line from one that just fits.
            match (&mut reader).take(MAX_LINE as u64 + 1).read_until(b'\n', &mut line) {
                Ok(0) | Err(_) => break,
                Ok(_) => {}
            }
            let complete = line.last() == Some(&b'\n');
            if complete {
                line.pop();
            }
            let parsed = if !complete && line.len() > MAX_LINE {
                Err(format!("line over the limit of {MAX_LINE} bytes"))
            } else if !complete {
                Err("connection closed in the middle of a line".into())
            } else {
                parse_request(&line)
            };
            match parsed {
                Ok(r) => {
                    if inputs.send(Input::Command { client, id: r.id, command: r.command }).is_err() {
                        break;
                    }
                }
                Err(reason) => {
                    let _ = inputs.send(Input::Rejected { client, reason });
                    discard_until_closed(reader.get_mut());
                    break;
                }
            }
        }
        let _ = inputs.send(Input::Disconnected { client });
    });
}

/// Reads and drops what a rejected client is still sending, for a bounded time and size, before the socket
/// closes. Closing a socket with unread input resets the connection, and the client may then never read the
/// protocol error it was sent (a "lingering close", as web servers do).
fn discard_until_closed(stream: &mut UnixStream) {
    const LINGER: std::time::Duration = std::time::Duration::from_secs(2);
    const MOST: usize = 64 * MAX_LINE;
    let start = std::time::Instant::now();
    let _ = stream.set_read_timeout(Some(LINGER));
    let mut sink = [0u8; 16 * 1024];
    let mut dropped = 0;
    while dropped < MOST && start.elapsed() < LINGER {
        match stream.read(&mut sink) {
            Ok(0) | Err(_) => break,
            Ok(n) => dropped += n,
        }
    }
}
