//! USB export: find the stick, check its free space, write the GLB (and with `export.format = "both"` the VRM
//! beside it) atomically (`storage::write_atomically`), read each back and compare the hash, flush, and unmount a
//! real stick so the guest may pull it.

use super::api::ErrorCause;
use crate::storage::write_atomically;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

#[derive(Clone, Debug, PartialEq)]
pub struct Stick {
    pub folder: PathBuf,
    /// A real removable device (unmounted after the export); false for a configured folder.
    pub removable: bool,
}

#[derive(Debug)]
pub struct ExportError {
    pub cause: ErrorCause,
    pub message: String,
}

fn fail(cause: ErrorCause, message: String) -> ExportError {
    ExportError { cause, message }
}

/// Mount points of removable block devices, from /proc/self/mountinfo and sysfs `removable`.
pub fn removable_mounts() -> Vec<PathBuf> {
    let Ok(info) = std::fs::read_to_string("/proc/self/mountinfo") else { return Vec::new() };
    let mut found = Vec::new();
    for line in info.lines() {
        let fields: Vec<&str> = line.split(' ').collect();
        // Field 3 is major:minor, field 5 the mount point (octal escapes for spaces).
        let (Some(dev), Some(mount)) = (fields.get(2), fields.get(4)) else { continue };
        let Some((major, minor)) = dev.split_once(':') else { continue };
        let sys = PathBuf::from(format!("/sys/dev/block/{major}:{minor}"));
        // A partition's `removable` flag lives on its parent disk.
        let flag = std::fs::read_to_string(sys.join("removable"))
            .or_else(|_| std::fs::read_to_string(sys.join("../removable")))
            .unwrap_or_default();
        if flag.trim() == "1" {
            found.push(PathBuf::from(mount.replace("\\040", " ")));
        }
    }
    found
}

/// The stick to export to: the configured folder (which must exist: a pulled stick is gone), or the first
/// mounted removable device.
pub fn find_stick(folder: Option<&Path>) -> Result<Stick, ExportError> {
    match folder {
        Some(f) if f.is_dir() => Ok(Stick { folder: f.to_path_buf(), removable: false }),
        Some(f) => Err(fail(ErrorCause::NoStick, format!("no stick: {} is not there", f.display()))),
        None => removable_mounts()
            .into_iter()
            .next()
            .map(|folder| Stick { folder, removable: true })
            .ok_or_else(|| fail(ErrorCause::NoStick, "no USB stick is plugged in".into())),
    }
}

pub fn free_bytes(folder: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(folder.as_os_str().as_bytes())?;
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: c is a valid NUL-terminated path and s a properly sized out-parameter.
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(s.f_bavail as u64 * s.f_frsize as u64)
}

/// A temporary that `write_atomically` leaves when the process dies inside it (`.NAME.partial-PID`).
pub fn is_partial(name: &str) -> bool {
    name.starts_with('.') && name.contains(".partial-")
}

/// One file of an export: its name on the stick, its bytes and their sha256.
pub struct StickFile<'a> {
    pub name: &'a str,
    pub bytes: &'a [u8],
    pub sha256: &'a str,
}

/// Writes every file to the stick, verifies each and flushes; returns their paths. All or nothing: when one fails
/// (a full stick, a pulled one, a bad read-back), those this call already wrote are removed again, so the stick
/// never holds half a pair that looks finished. `before(i)` runs before the i-th file is written (fault points).
pub fn export(stick: &Stick, files: &[StickFile], before: &mut dyn FnMut(usize)) -> Result<Vec<PathBuf>, ExportError> {
    // Room for every file (each temporary becomes its final file), plus a margin for the file system's own blocks.
    let needed = files.iter().map(|f| f.bytes.len() as u64).sum::<u64>() + 1024 * 1024;
    match free_bytes(&stick.folder) {
        Ok(free) if free < needed => {
            return Err(fail(
                ErrorCause::StickFull,
                format!(
                    "the stick has {:.1} MB free, the avatar needs {:.1} MB",
                    free as f64 / 1e6,
                    needed as f64 / 1e6
                ),
            ));
        }
        Ok(_) => {}
        Err(e) => return Err(fail(ErrorCause::StickPulled, format!("the stick went away: {e}"))),
    }
    let mut written = Vec::new();
    for (i, f) in files.iter().enumerate() {
        before(i);
        match write_verified(stick, f) {
            Ok(path) => written.push(path),
            Err(e) => {
                for p in &written {
                    let _ = std::fs::remove_file(p);
                }
                return Err(e);
            }
        }
    }
    if let Err(e) = flush(&stick.folder) {
        for p in &written {
            let _ = std::fs::remove_file(p);
        }
        return Err(classify(&stick.folder, e));
    }
    Ok(written)
}

fn write_verified(stick: &Stick, f: &StickFile) -> Result<PathBuf, ExportError> {
    let path = stick.folder.join(f.name);
    write_atomically(&path, f.bytes).map_err(|e| classify(&stick.folder, e))?;
    // Read back through a fresh open: what is on the stick, not what we meant to write.
    let back = std::fs::read(&path).map_err(|e| classify(&stick.folder, e))?;
    if sha256_hex(&back) != f.sha256 {
        let _ = std::fs::remove_file(&path);
        return Err(fail(ErrorCause::StickPulled, format!("{} on the stick does not read back the same", f.name)));
    }
    Ok(path)
}

fn classify(folder: &Path, e: std::io::Error) -> ExportError {
    let full = matches!(e.raw_os_error(), Some(libc::ENOSPC) | Some(libc::EFBIG) | Some(libc::EDQUOT));
    if full {
        fail(ErrorCause::StickFull, format!("the stick is full: {e}"))
    } else if !folder.is_dir() {
        fail(ErrorCause::StickPulled, format!("the stick was pulled: {e}"))
    } else {
        fail(ErrorCause::StickPulled, format!("writing to the stick failed: {e}"))
    }
}

/// Flushes the stick's file system (syncfs on the folder).
pub fn flush(folder: &Path) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let dir = std::fs::File::open(folder)?;
    // SAFETY: the descriptor is open for the duration of the call.
    if unsafe { libc::syncfs(dir.as_raw_fd()) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Unmounts a real stick (umount(8) handles the mount table and udisks-less systems alike). Returns whether the
/// guest may pull it; a configured folder is always safe once flushed.
pub fn release(stick: &Stick, unmount: bool) -> bool {
    if !stick.removable || !unmount {
        return true;
    }
    std::process::Command::new("umount").arg(&stick.folder).status().is_ok_and(|s| s.success())
}

/// Removes temporaries that a killed export left on the stick, so nothing there looks like a finished file that
/// is not one. Returns how many were removed.
pub fn remove_partials(folder: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(folder) else { return 0 };
    entries
        .flatten()
        .filter(|e| is_partial(&e.file_name().to_string_lossy()) && std::fs::remove_file(e.path()).is_ok())
        .count()
}
