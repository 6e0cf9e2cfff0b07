//! The spool: one folder per visit (`<spool>/<session>/`) for the photo, the clean plate and the avatar. Purged
//! when the visit ends (after the configured retention), on the operator's wipe, and on start for any folder the
//! journal does not know as open.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

pub struct Spool {
    pub root: PathBuf,
}

impl Spool {
    pub fn open(root: &Path) -> Result<Spool, String> {
        std::fs::create_dir_all(root).map_err(|e| format!("spool {}: {e}", root.display()))?;
        // Guests' photos: owner only.
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(root, std::fs::Permissions::from_mode(0o700))
            .map_err(|e| format!("spool {}: {e}", root.display()))?;
        Ok(Spool { root: root.to_path_buf() })
    }

    pub fn dir(&self, session: u64) -> PathBuf {
        self.root.join(session.to_string())
    }

    pub fn create(&self, session: u64) -> Result<PathBuf, String> {
        let d = self.dir(session);
        std::fs::create_dir_all(&d).map_err(|e| format!("spool {}: {e}", d.display()))?;
        Ok(d)
    }

    pub fn remove(&self, session: u64) -> Result<(), String> {
        match std::fs::remove_dir_all(self.dir(session)) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(format!("spool {}: {e}", self.dir(session).display())),
        }
    }

    /// The sessions that have a folder (anything else in the spool root is a stray and is listed as None).
    pub fn entries(&self) -> Vec<(Option<u64>, PathBuf)> {
        let Ok(rd) = std::fs::read_dir(&self.root) else { return Vec::new() };
        rd.flatten().map(|e| (e.file_name().to_str().and_then(|n| n.parse().ok()), e.path())).collect()
    }

    /// Removes every folder not in `keep`, and those in `closed` whose age is over `retention`.
    pub fn purge(&self, keep: &[u64], retention: Duration) -> Vec<u64> {
        let mut removed = Vec::new();
        for (session, path) in self.entries() {
            if session.is_some_and(|s| keep.contains(&s)) {
                continue;
            }
            let age = std::fs::metadata(&path)
                .and_then(|m| m.modified())
                .ok()
                .and_then(|m| SystemTime::now().duration_since(m).ok())
                .unwrap_or(Duration::MAX);
            if age < retention {
                continue;
            }
            let ok = if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
            if ok.is_ok() {
                removed.extend(session);
            }
        }
        removed
    }

    pub fn usage(&self) -> (u64, u64) {
        let (mut files, mut bytes) = (0, 0);
        let mut stack = vec![self.root.clone()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                match e.metadata() {
                    Ok(m) if m.is_dir() => stack.push(e.path()),
                    Ok(m) => {
                        files += 1;
                        bytes += m.len();
                    }
                    Err(_) => {}
                }
            }
        }
        (files, bytes)
    }
}
