//! The session journal: SQLite in WAL mode with `synchronous=FULL`, so a committed row survives `kill -9` and a
//! power cut. Sessions, every state transition, the files of a visit with their sha256, counters and stage times.
//! The daemon commits a state change here before it tells anyone about it, so the journal always knows at least
//! what the guest was told. With `export.format = "both"` a session has two files (the GLB and the VRM), set,
//! exported and journaled as done together.

use lifelike_core::pipeline::AvatarKind;
use rusqlite::{Connection, OptionalExtension, params};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

pub struct Journal {
    db: Connection,
}

/// Where a session's export stands.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ExportState {
    None,
    /// About to write `file` with this hash to the stick (committed before the first byte is written).
    Started {
        file: String,
        sha256: String,
    },
    Done {
        file: String,
        sha256: String,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct SessionRow {
    pub id: u64,
    pub state: String,
    pub outcome: Option<String>,
    pub glb_sha256: Option<String>,
    pub glb_bytes: Option<u64>,
    pub export: ExportState,
    /// `export.format = "both"`: the VRM beside the GLB in the spool.
    pub vrm_sha256: Option<String>,
    pub vrm_bytes: Option<u64>,
    /// `export.format = "both"`: the VRM's name on the stick (its hash is `vrm_sha256`), set with the export's
    /// start; the export is done only with both files.
    pub export_vrm_file: Option<String>,
    /// `clothed` or `body_prior` once the avatar was written.
    pub avatar_kind: Option<String>,
    /// Why the body prior was written instead of the clothed surface.
    pub avatar_reason: Option<String>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct FileRow {
    pub session: u64,
    pub place: String,
    pub path: String,
    pub sha256: String,
    pub bytes: u64,
}

pub fn now_ms() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0)
}

fn sql(e: rusqlite::Error) -> String {
    format!("journal: {e}")
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS sessions (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    opened_ms INTEGER NOT NULL,
    closed_ms INTEGER,
    state TEXT NOT NULL,
    outcome TEXT,
    glb_sha256 TEXT,
    glb_bytes INTEGER,
    export_state TEXT,
    export_file TEXT,
    export_sha256 TEXT,
    avatar_kind TEXT,
    avatar_reason TEXT,
    vrm_sha256 TEXT,
    vrm_bytes INTEGER,
    export_vrm_file TEXT
);
CREATE TABLE IF NOT EXISTS transitions (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session INTEGER,
    at_ms INTEGER NOT NULL,
    from_state TEXT NOT NULL,
    event TEXT NOT NULL,
    to_state TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS files (
    session INTEGER NOT NULL,
    place TEXT NOT NULL,
    path TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    bytes INTEGER NOT NULL,
    removed_ms INTEGER,
    PRIMARY KEY (place, path)
);
CREATE TABLE IF NOT EXISTS counters (name TEXT PRIMARY KEY, value INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS stage_times (session INTEGER NOT NULL, stage TEXT NOT NULL, ms REAL NOT NULL);
";

impl Journal {
    pub fn open(path: &Path) -> Result<Journal, String> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| format!("journal folder {}: {e}", dir.display()))?;
        }
        let db = Connection::open(path).map_err(|e| format!("journal {}: {e}", path.display()))?;
        let mode: String = db.query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0)).map_err(sql)?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(format!("journal {}: WAL mode refused (got {mode})", path.display()));
        }
        db.execute_batch("PRAGMA synchronous=FULL; PRAGMA foreign_keys=ON;").map_err(sql)?;
        db.busy_timeout(std::time::Duration::from_secs(5)).map_err(sql)?;
        db.execute_batch(SCHEMA).map_err(sql)?;
        // Journals written before the avatar kind (and then the VRM beside the GLB) was recorded gain the
        // columns, empty for their old sessions.
        let has = |column: &str| -> Result<bool, String> {
            let n: i64 = db
                .query_row("SELECT COUNT(*) FROM pragma_table_info('sessions') WHERE name = ?1", [column], |r| r.get(0))
                .map_err(sql)?;
            Ok(n > 0)
        };
        if !has("avatar_kind")? {
            db.execute_batch(
                "ALTER TABLE sessions ADD COLUMN avatar_kind TEXT; ALTER TABLE sessions ADD COLUMN avatar_reason TEXT;",
            )
            .map_err(sql)?;
        }
        if !has("vrm_sha256")? {
            db.execute_batch(
                "ALTER TABLE sessions ADD COLUMN vrm_sha256 TEXT; ALTER TABLE sessions ADD COLUMN vrm_bytes INTEGER;
                 ALTER TABLE sessions ADD COLUMN export_vrm_file TEXT;",
            )
            .map_err(sql)?;
        }
        Ok(Journal { db })
    }

    pub fn synchronous(&self) -> Result<i64, String> {
        self.db.query_row("PRAGMA synchronous", [], |r| r.get(0)).map_err(sql)
    }

    pub fn open_session(&mut self) -> Result<u64, String> {
        let tx = self.db.transaction().map_err(sql)?;
        tx.execute("INSERT INTO sessions (opened_ms, state) VALUES (?1, 'consent')", params![now_ms()]).map_err(sql)?;
        let id = tx.last_insert_rowid() as u64;
        bump(&tx, "guests", 1)?;
        tx.commit().map_err(sql)?;
        Ok(id)
    }

    /// One state change, committed before anyone hears of it.
    pub fn transition(&mut self, session: Option<u64>, from: &str, event: &str, to: &str) -> Result<(), String> {
        let tx = self.db.transaction().map_err(sql)?;
        tx.execute(
            "INSERT INTO transitions (session, at_ms, from_state, event, to_state) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![session.map(|s| s as i64), now_ms(), from, event, to],
        )
        .map_err(sql)?;
        if let Some(s) = session {
            tx.execute("UPDATE sessions SET state = ?1 WHERE id = ?2 AND outcome IS NULL", params![to, s as i64])
                .map_err(sql)?;
        }
        tx.commit().map_err(sql)
    }

    pub fn close_session(&mut self, session: u64, outcome: &str) -> Result<(), String> {
        let tx = self.db.transaction().map_err(sql)?;
        let changed = tx
            .execute(
                "UPDATE sessions SET outcome = ?1, closed_ms = ?2 WHERE id = ?3 AND outcome IS NULL",
                params![outcome, now_ms(), session as i64],
            )
            .map_err(sql)?;
        if changed == 1 {
            let counter = match outcome {
                "exported" => "exports",
                "walked_away" => "walk_aways",
                "failed" => "failures",
                "interrupted" => "interrupted",
                "deleted" => "deletes",
                _ => "declines",
            };
            bump(&tx, counter, 1)?;
        }
        tx.commit().map_err(sql)
    }

    pub fn record_file(&mut self, row: &FileRow) -> Result<(), String> {
        self.db
            .execute(
                "INSERT OR REPLACE INTO files (session, place, path, sha256, bytes) VALUES (?1, ?2, ?3, ?4, ?5)",
                params![row.session as i64, row.place, row.path, row.sha256, row.bytes as i64],
            )
            .map_err(sql)?;
        Ok(())
    }

    /// The avatar is in the spool: its hash and size (and the VRM's beside it, in the same transaction), and
    /// which kind it is (`pipeline::AvatarKind`), counted.
    pub fn set_glb(
        &mut self,
        session: u64,
        sha256: &str,
        bytes: u64,
        vrm: Option<(&str, u64)>,
        kind: &AvatarKind,
    ) -> Result<(), String> {
        let (name, reason, counter) = match kind {
            AvatarKind::Clothed => ("clothed", None, "clothed_avatars"),
            AvatarKind::BodyPrior { reason } => ("body_prior", Some(reason.as_str()), "body_prior_avatars"),
        };
        let tx = self.db.transaction().map_err(sql)?;
        tx.execute(
            "UPDATE sessions SET glb_sha256 = ?1, glb_bytes = ?2, avatar_kind = ?3, avatar_reason = ?4,
             vrm_sha256 = ?5, vrm_bytes = ?6 WHERE id = ?7",
            params![sha256, bytes as i64, name, reason, vrm.map(|v| v.0), vrm.map(|v| v.1 as i64), session as i64],
        )
        .map_err(sql)?;
        bump(&tx, counter, 1)?;
        tx.commit().map_err(sql)
    }

    pub fn files_removed(&mut self, session: u64, place: &str) -> Result<(), String> {
        self.db
            .execute(
                "UPDATE files SET removed_ms = ?1 WHERE session = ?2 AND place = ?3 AND removed_ms IS NULL",
                params![now_ms(), session as i64, place],
            )
            .map_err(sql)?;
        Ok(())
    }

    pub fn live_files(&self, place: &str) -> Result<Vec<FileRow>, String> {
        let mut q = self
            .db
            .prepare("SELECT session, place, path, sha256, bytes FROM files WHERE place = ?1 AND removed_ms IS NULL")
            .map_err(sql)?;
        let rows = q
            .query_map(params![place], |r| {
                Ok(FileRow {
                    session: r.get::<_, i64>(0)? as u64,
                    place: r.get(1)?,
                    path: r.get(2)?,
                    sha256: r.get(3)?,
                    bytes: r.get::<_, i64>(4)? as u64,
                })
            })
            .map_err(sql)?;
        rows.collect::<Result<Vec<_>, _>>().map_err(sql)
    }

    /// About to write `file` (and `vrm_file`, the VRM beside it, whose hash `set_glb` recorded).
    pub fn export_started(
        &mut self,
        session: u64,
        file: &str,
        sha256: &str,
        vrm_file: Option<&str>,
    ) -> Result<(), String> {
        self.db
            .execute(
                "UPDATE sessions SET export_state = 'started', export_file = ?1, export_sha256 = ?2,
                 export_vrm_file = ?3 WHERE id = ?4",
                params![file, sha256, vrm_file, session as i64],
            )
            .map_err(sql)?;
        Ok(())
    }

    /// The export is on the stick, read back and flushed: from here on it is promised to the guest. `files`:
    /// (path on the stick, sha256, bytes) of every file of the export, journaled in one transaction.
    pub fn export_done(&mut self, session: u64, files: &[(String, String, u64)]) -> Result<(), String> {
        let tx = self.db.transaction().map_err(sql)?;
        tx.execute("UPDATE sessions SET export_state = 'done' WHERE id = ?1", params![session as i64]).map_err(sql)?;
        for (stick_path, sha256, bytes) in files {
            tx.execute(
                "INSERT OR REPLACE INTO files (session, place, path, sha256, bytes) VALUES (?1, 'stick', ?2, ?3, ?4)",
                params![session as i64, stick_path, sha256, *bytes as i64],
            )
            .map_err(sql)?;
        }
        tx.commit().map_err(sql)
    }

    pub fn stage_time(&mut self, session: u64, stage: &str, ms: f64) -> Result<(), String> {
        self.db
            .execute(
                "INSERT INTO stage_times (session, stage, ms) VALUES (?1, ?2, ?3)",
                params![session as i64, stage, ms],
            )
            .map_err(sql)?;
        Ok(())
    }

    pub fn bump(&mut self, name: &str, by: i64) -> Result<(), String> {
        bump(&self.db, name, by)
    }

    pub fn counter(&self, name: &str) -> Result<u64, String> {
        let v: Option<i64> = self
            .db
            .query_row("SELECT value FROM counters WHERE name = ?1", params![name], |r| r.get(0))
            .optional()
            .map_err(sql)?;
        Ok(v.unwrap_or(0) as u64)
    }

    pub fn session(&self, id: u64) -> Result<Option<SessionRow>, String> {
        Ok(self.sessions_where("id = ?1", params![id as i64])?.into_iter().next())
    }

    /// Sessions without an outcome (open when the daemon stopped), oldest first.
    pub fn open_sessions(&self) -> Result<Vec<SessionRow>, String> {
        self.sessions_where("outcome IS NULL", params![])
    }

    pub fn all_sessions(&self) -> Result<Vec<SessionRow>, String> {
        self.sessions_where("1", params![])
    }

    fn sessions_where(&self, condition: &str, p: &[&dyn rusqlite::ToSql]) -> Result<Vec<SessionRow>, String> {
        let mut q = self
            .db
            .prepare(&format!(
                "SELECT id, state, outcome, glb_sha256, glb_bytes, export_state, export_file, export_sha256,
                 avatar_kind, avatar_reason, vrm_sha256, vrm_bytes, export_vrm_file FROM sessions WHERE {condition} ORDER BY id"
            ))
            .map_err(sql)?;
        let rows = q
            .query_map(p, |r| {
                let export = match (r.get::<_, Option<String>>(5)?, r.get::<_, Option<String>>(6)?, r.get(7)?) {
                    (Some(s), Some(file), Some(sha256)) if s == "done" => ExportState::Done { file, sha256 },
                    (Some(_), Some(file), Some(sha256)) => ExportState::Started { file, sha256 },
                    _ => ExportState::None,
                };
                Ok(SessionRow {
                    id: r.get::<_, i64>(0)? as u64,
                    state: r.get(1)?,
                    outcome: r.get(2)?,
                    glb_sha256: r.get(3)?,
                    glb_bytes: r.get::<_, Option<i64>>(4)?.map(|b| b as u64),
                    export,
                    avatar_kind: r.get(8)?,
                    avatar_reason: r.get(9)?,
                    vrm_sha256: r.get(10)?,
                    vrm_bytes: r.get::<_, Option<i64>>(11)?.map(|b| b as u64),
                    export_vrm_file: r.get(12)?,
                })
            })
            .map_err(sql)?;
        rows.collect::<Result<Vec<_>, _>>().map_err(sql)
    }

    /// The states a session went through, in order.
    pub fn states_of(&self, session: u64) -> Result<Vec<String>, String> {
        let mut q = self.db.prepare("SELECT to_state FROM transitions WHERE session = ?1 ORDER BY id").map_err(sql)?;
        let rows = q.query_map(params![session as i64], |r| r.get(0)).map_err(sql)?;
        rows.collect::<Result<Vec<String>, _>>().map_err(sql)
    }
}

fn bump(db: &Connection, name: &str, by: i64) -> Result<(), String> {
    db.execute(
        "INSERT INTO counters (name, value) VALUES (?1, ?2) ON CONFLICT(name) DO UPDATE SET value = value + ?2",
        params![name, by],
    )
    .map_err(sql)?;
    Ok(())
}
