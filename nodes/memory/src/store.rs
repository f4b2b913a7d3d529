//! The durable experience store: one SQLite file (WAL, `synchronous=FULL`), read once at
//! start into a [`KeyIndex`] plus the texts, and appended to online.
//!
//! Durability: every insert is its own committed transaction; with `synchronous=FULL` in
//! WAL mode the commit returns only after the WAL is synced, so a record whose insert
//! returned survives a SIGKILL or power loss of the process. The reference reloaded its
//! whole pickle for every frame; here the file is read once.

use agent_driver_interfaces::sync::{LockExt, RwLockExt};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, RwLock};

use rusqlite::{params, Connection, OpenFlags, OptionalExtension};

use crate::record::{
    ExperienceKey, ExperienceRecord, RecordError, Waypoint, DEFAULT_HISTORY_DIM, TRAJECTORY_LEN,
};
use crate::search::{Hit, KeyIndex, SearchConfig};

/// Value of the `format` meta entry that marks our files.
pub const STORE_FORMAT: &str = "agent_driver_experience_store";
/// Schema version written. Version 1 files (no request tokens) are upgraded on open.
pub const SCHEMA_VERSION: i64 = 2;
/// Longest accepted request token, bytes.
pub const MAX_REQUEST_TOKEN_LEN: usize = 256;

/// Store failures; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The file does not exist and creating it was not asked for.
    #[error("experience store {} does not exist (build one with memory_build, or allow creating an empty one)", path.display())]
    Missing {
        /// The path.
        path: PathBuf,
    },
    /// Building refused to replace an existing file.
    #[error("experience store {} already exists (pass overwrite to replace it)", path.display())]
    Exists {
        /// The path.
        path: PathBuf,
    },
    /// The file is not a store of ours, or its contents do not decode.
    #[error("experience store {} is corrupt or not an experience store: {reason}", path.display())]
    Corrupt {
        /// The path.
        path: PathBuf,
        /// What was found.
        reason: String,
    },
    /// SQLite failed.
    #[error("experience store {}: {context}: {source}", path.display())]
    Sqlite {
        /// The path.
        path: PathBuf,
        /// What was being done.
        context: &'static str,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// A file operation failed.
    #[error("experience store {}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A request token is already stored with a different experience.
    #[error("request_token `{token}` is already stored as experience id {id} with different contents (a token names one experience)")]
    TokenConflict {
        /// The token.
        token: String,
        /// The record stored under it.
        id: i64,
    },
    /// A request token is longer than [`MAX_REQUEST_TOKEN_LEN`].
    #[error("request_token is {len} bytes, at most {MAX_REQUEST_TOKEN_LEN} are accepted")]
    TokenTooLong {
        /// Its length.
        len: usize,
    },
    /// A record to insert is invalid.
    #[error("invalid experience record{}: {source}", index.map(|i| format!(" #{i}")).unwrap_or_default())]
    Record {
        /// Position in a batch, when inserting several.
        index: Option<usize>,
        /// What is wrong.
        source: RecordError,
    },
}

/// How to open a store.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenOptions {
    /// Create an empty store when the file does not exist (otherwise that is an error).
    pub create_if_missing: bool,
    /// History length for a newly created store (an existing one keeps its own).
    pub history_dim: usize,
}

impl Default for OpenOptions {
    fn default() -> Self {
        Self {
            create_if_missing: false,
            history_dim: DEFAULT_HISTORY_DIM,
        }
    }
}

/// The outcome of [`ExperienceStore::insert_once`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Inserted {
    /// The record's id.
    pub id: i64,
    /// True when the token was already stored: nothing was written and `id` is the
    /// original record's.
    pub repeated: bool,
}

/// Everything of a record except its key, kept in memory to answer queries.
#[derive(Debug, Clone, PartialEq)]
pub struct Payload {
    /// Scenario text.
    pub description: String,
    /// Plan label.
    pub driving_plan: String,
    /// Driven waypoints.
    pub trajectory: Vec<Waypoint>,
    /// Source bag.
    pub source_bag: String,
    /// Source stamp, ns.
    pub source_stamp_ns: i64,
}

/// A stage-one result with its record's payload.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Rank data.
    pub hit: Hit,
    /// The record.
    pub payload: Payload,
}

struct Loaded {
    index: KeyIndex,
    payloads: Vec<Payload>,
}

/// An open experience store. Queries take a read lock on the in-memory copy; inserts
/// commit to SQLite first and then append to it, so an acknowledged insert is both
/// durable and visible to the next query.
pub struct ExperienceStore {
    path: PathBuf,
    history_dim: usize,
    conn: Mutex<Connection>,
    loaded: RwLock<Loaded>,
}

impl std::fmt::Debug for ExperienceStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExperienceStore")
            .field("path", &self.path)
            .field("history_dim", &self.history_dim)
            .field("len", &self.len())
            .finish()
    }
}

fn f64s_to_blob(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn blob_to_f64s(b: &[u8]) -> Option<Vec<f64>> {
    if b.len() % 8 != 0 {
        return None;
    }
    Some(
        b.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("chunks of 8")))
            .collect(),
    )
}

const SCHEMA: &str = "
CREATE TABLE meta (key TEXT PRIMARY KEY NOT NULL, value TEXT NOT NULL);
CREATE TABLE experience (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    ego BLOB NOT NULL,
    goal BLOB NOT NULL,
    history BLOB NOT NULL,
    description TEXT NOT NULL,
    driving_plan TEXT NOT NULL,
    trajectory BLOB NOT NULL,
    source_bag TEXT NOT NULL,
    source_stamp_ns INTEGER NOT NULL,
    request_token TEXT
);
CREATE UNIQUE INDEX experience_request_token ON experience (request_token);";

/// Version 1 -> 2: the client-supplied request token, unique (NULL = none; SQLite
/// treats NULLs as distinct in a unique index, so untokened records never collide).
const MIGRATE_1_TO_2: &str = "
ALTER TABLE experience ADD COLUMN request_token TEXT;
CREATE UNIQUE INDEX experience_request_token ON experience (request_token);
UPDATE meta SET value = '2' WHERE key = 'schema_version';";

impl ExperienceStore {
    /// Opens (or, if allowed, creates) the store at `path` and loads it into memory.
    pub fn open(path: &Path, opts: OpenOptions) -> Result<Self, StoreError> {
        let exists = path.exists();
        if !exists && !opts.create_if_missing {
            return Err(StoreError::Missing {
                path: path.to_path_buf(),
            });
        }
        let sql = |context| {
            move |source| StoreError::Sqlite {
                path: path.to_path_buf(),
                context,
                source,
            }
        };
        let mut flags = OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        if opts.create_if_missing {
            flags |= OpenFlags::SQLITE_OPEN_CREATE;
        }
        let conn = Connection::open_with_flags(path, flags).map_err(sql("opening"))?;
        // The first statement that reads the file is where "not a database" shows up.
        let mode: String = conn
            .query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0))
            .map_err(|e| Self::classify(path, "enabling WAL", e))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(StoreError::Corrupt {
                path: path.to_path_buf(),
                reason: format!("journal mode is `{mode}`, WAL could not be enabled"),
            });
        }
        conn.execute_batch("PRAGMA synchronous=FULL;")
            .map_err(sql("setting synchronous=FULL"))?;

        let has_meta: bool = conn
            .query_row(
                "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = 'meta'",
                [],
                |r| r.get::<_, i64>(0),
            )
            .map_err(|e| Self::classify(path, "reading the schema", e))?
            > 0;
        let history_dim = if has_meta {
            let (history_dim, version) = Self::read_meta(&conn, path)?;
            if version < SCHEMA_VERSION {
                Self::migrate(&conn, path, version)?;
            }
            history_dim
        } else {
            let tables: i64 = conn
                .query_row(
                    "SELECT count(*) FROM sqlite_master WHERE type = 'table'",
                    [],
                    |r| r.get(0),
                )
                .map_err(sql("reading the schema"))?;
            if tables > 0 || (exists && !opts.create_if_missing) {
                return Err(StoreError::Corrupt {
                    path: path.to_path_buf(),
                    reason: "no `meta` table".into(),
                });
            }
            Self::create_schema(&conn, path, opts.history_dim)?;
            opts.history_dim
        };
        let loaded = Self::load(&conn, path, history_dim)?;
        tracing::info!(
            path = %path.display(),
            records = loaded.index.len(),
            history_dim,
            "experience store loaded"
        );
        Ok(Self {
            path: path.to_path_buf(),
            history_dim,
            conn: Mutex::new(conn),
            loaded: RwLock::new(loaded),
        })
    }

    fn classify(path: &Path, context: &'static str, e: rusqlite::Error) -> StoreError {
        match e.sqlite_error_code() {
            Some(rusqlite::ErrorCode::NotADatabase)
            | Some(rusqlite::ErrorCode::DatabaseCorrupt) => StoreError::Corrupt {
                path: path.to_path_buf(),
                reason: e.to_string(),
            },
            _ => StoreError::Sqlite {
                path: path.to_path_buf(),
                context,
                source: e,
            },
        }
    }

    fn create_schema(conn: &Connection, path: &Path, history_dim: usize) -> Result<(), StoreError> {
        let err = |source| StoreError::Sqlite {
            path: path.to_path_buf(),
            context: "creating the schema",
            source,
        };
        conn.execute_batch(&format!("BEGIN;{SCHEMA}"))
            .map_err(err)?;
        for (k, v) in [
            ("format", STORE_FORMAT.to_string()),
            ("schema_version", SCHEMA_VERSION.to_string()),
            ("history_dim", history_dim.to_string()),
        ] {
            conn.execute(
                "INSERT INTO meta (key, value) VALUES (?1, ?2)",
                params![k, v],
            )
            .map_err(err)?;
        }
        conn.execute_batch("COMMIT;").map_err(err)
    }

    /// Upgrades a store of an older schema version in one transaction (all or nothing).
    fn migrate(conn: &Connection, path: &Path, from: i64) -> Result<(), StoreError> {
        let err = |source| StoreError::Sqlite {
            path: path.to_path_buf(),
            context: "upgrading the schema",
            source,
        };
        // Only 1 -> 2 exists; read_meta refused anything else below SCHEMA_VERSION.
        debug_assert_eq!(from, 1);
        conn.execute_batch(&format!("BEGIN IMMEDIATE;{MIGRATE_1_TO_2}COMMIT;"))
            .map_err(|e| {
                let _ = conn.execute_batch("ROLLBACK;");
                err(e)
            })?;
        tracing::info!(path = %path.display(), from, to = SCHEMA_VERSION, "experience store schema upgraded");
        Ok(())
    }

    /// The history length and schema version from `meta`.
    fn read_meta(conn: &Connection, path: &Path) -> Result<(usize, i64), StoreError> {
        let get = |key: &str| -> Result<Option<String>, StoreError> {
            conn.query_row("SELECT value FROM meta WHERE key = ?1", [key], |r| r.get(0))
                .optional()
                .map_err(|e| Self::classify(path, "reading meta", e))
        };
        let corrupt = |reason: String| StoreError::Corrupt {
            path: path.to_path_buf(),
            reason,
        };
        match get("format")? {
            Some(f) if f == STORE_FORMAT => {}
            other => return Err(corrupt(format!("meta format is {other:?}"))),
        }
        let version = get("schema_version")?;
        let version = match version.as_deref().and_then(|v| v.parse::<i64>().ok()) {
            Some(v @ 1..=SCHEMA_VERSION) => v,
            _ => {
                return Err(corrupt(format!(
                    "schema version {version:?}, this build reads 1 to {SCHEMA_VERSION}"
                )))
            }
        };
        let dim = get("history_dim")?;
        let dim = dim
            .as_deref()
            .and_then(|d| d.parse::<usize>().ok())
            .filter(|d| (1..=1000).contains(d))
            .ok_or_else(|| corrupt(format!("meta history_dim is {dim:?}")))?;
        Ok((dim, version))
    }

    fn load(conn: &Connection, path: &Path, history_dim: usize) -> Result<Loaded, StoreError> {
        let sql = |e| Self::classify(path, "loading experiences", e);
        let count: i64 = conn
            .query_row("SELECT count(*) FROM experience", [], |r| r.get(0))
            .map_err(sql)?;
        let mut index = KeyIndex::new(history_dim);
        index.reserve(count.max(0) as usize);
        let mut payloads = Vec::with_capacity(count.max(0) as usize);
        let mut stmt = conn
            .prepare(
                "SELECT id, ego, goal, history, description, driving_plan, trajectory, \
                 source_bag, source_stamp_ns FROM experience ORDER BY id",
            )
            .map_err(sql)?;
        let mut rows = stmt.query([]).map_err(sql)?;
        while let Some(row) = rows.next().map_err(sql)? {
            let id: i64 = row.get(0).map_err(sql)?;
            let corrupt = |what: &str| StoreError::Corrupt {
                path: path.to_path_buf(),
                reason: format!("record id {id}: {what}"),
            };
            let vec = |i: usize, name: &str| -> Result<Vec<f64>, StoreError> {
                let b: Vec<u8> = row.get(i).map_err(sql)?;
                blob_to_f64s(&b)
                    .ok_or_else(|| corrupt(&format!("{name} blob of {} bytes", b.len())))
            };
            let key = ExperienceKey {
                ego: vec(1, "ego")?,
                goal: vec(2, "goal")?,
                history: vec(3, "history")?,
            };
            let traj = vec(6, "trajectory")?;
            if traj.len() != TRAJECTORY_LEN * 3 {
                return Err(corrupt(&format!("trajectory has {} values", traj.len())));
            }
            let trajectory = traj
                .chunks_exact(3)
                .map(|c| Waypoint {
                    x: c[0],
                    y: c[1],
                    z: c[2],
                })
                .collect();
            index.push(id, &key).map_err(|e| corrupt(&e.to_string()))?;
            payloads.push(Payload {
                description: row.get(4).map_err(sql)?,
                driving_plan: row.get(5).map_err(sql)?,
                trajectory,
                source_bag: row.get(7).map_err(sql)?,
                source_stamp_ns: row.get(8).map_err(sql)?,
            });
        }
        Ok(Loaded { index, payloads })
    }

    fn insert_row(
        conn: &Connection,
        r: &ExperienceRecord,
        token: Option<&str>,
    ) -> rusqlite::Result<i64> {
        let traj: Vec<f64> = r.trajectory.iter().flat_map(|w| [w.x, w.y, w.z]).collect();
        conn.prepare_cached(
            "INSERT INTO experience (ego, goal, history, description, driving_plan, trajectory, \
             source_bag, source_stamp_ns, request_token) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
        )?
        .execute(params![
            f64s_to_blob(&r.key.ego),
            f64s_to_blob(&r.key.goal),
            f64s_to_blob(&r.key.history),
            r.description,
            r.driving_plan,
            f64s_to_blob(&traj),
            r.source_bag,
            r.source_stamp_ns,
            token
        ])?;
        Ok(conn.last_insert_rowid())
    }

    /// The id of the record stored under `token` and whether its contents equal `r`.
    fn find_token(
        conn: &Connection,
        token: &str,
        r: &ExperienceRecord,
    ) -> rusqlite::Result<Option<(i64, bool)>> {
        let traj: Vec<f64> = r.trajectory.iter().flat_map(|w| [w.x, w.y, w.z]).collect();
        conn.prepare_cached(
            "SELECT id, ego = ?2 AND goal = ?3 AND history = ?4 AND description = ?5 \
             AND driving_plan = ?6 AND trajectory = ?7 AND source_bag = ?8 \
             AND source_stamp_ns = ?9 FROM experience WHERE request_token = ?1",
        )?
        .query_row(
            params![
                token,
                f64s_to_blob(&r.key.ego),
                f64s_to_blob(&r.key.goal),
                f64s_to_blob(&r.key.history),
                r.description,
                r.driving_plan,
                f64s_to_blob(&traj),
                r.source_bag,
                r.source_stamp_ns
            ],
            |row| Ok((row.get(0)?, row.get(1)?)),
        )
        .optional()
    }

    fn remember(&self, id: i64, r: &ExperienceRecord) {
        let mut loaded = self.loaded.write_or_recover();
        loaded
            .index
            .push(id, &r.key)
            .expect("validated before the insert");
        loaded.payloads.push(Payload {
            description: r.description.clone(),
            driving_plan: r.driving_plan.clone(),
            trajectory: r.trajectory.clone(),
            source_bag: r.source_bag.clone(),
            source_stamp_ns: r.source_stamp_ns,
        });
    }

    /// Inserts one record; returns its id once the commit is durable, after which the
    /// record is also visible to [`ExperienceStore::search`].
    pub fn insert(&self, r: &ExperienceRecord) -> Result<i64, StoreError> {
        r.validate(self.history_dim)
            .map_err(|source| StoreError::Record {
                index: None,
                source,
            })?;
        let conn = self.conn.lock_or_recover();
        // Autocommit: the statement is its own transaction, synced before it returns.
        let id = Self::insert_row(&conn, r, None).map_err(|source| StoreError::Sqlite {
            path: self.path.clone(),
            context: "inserting an experience",
            source,
        })?;
        self.remember(id, r);
        Ok(id)
    }

    /// Inserts one record under the client's request `token`, at most once: when the
    /// token is already stored nothing is written and the original id comes back
    /// (`repeated`), so a re-delivered or retried request is answered like the first
    /// one. The same token with other contents is [`StoreError::TokenConflict`]. An
    /// empty token is a plain [`ExperienceStore::insert`]. Durable and visible to the
    /// next search when it returns, like `insert`.
    pub fn insert_once(&self, r: &ExperienceRecord, token: &str) -> Result<Inserted, StoreError> {
        if token.is_empty() {
            return self.insert(r).map(|id| Inserted {
                id,
                repeated: false,
            });
        }
        if token.len() > MAX_REQUEST_TOKEN_LEN {
            return Err(StoreError::TokenTooLong { len: token.len() });
        }
        r.validate(self.history_dim)
            .map_err(|source| StoreError::Record {
                index: None,
                source,
            })?;
        let sql = |context| {
            move |source| StoreError::Sqlite {
                path: self.path.clone(),
                context,
                source,
            }
        };
        // The lookup and the insert run under the one connection lock, so two copies of
        // a request in flight at once are serialised; the unique index backs this up.
        let conn = self.conn.lock_or_recover();
        let found = |conn: &Connection| -> Result<Option<Inserted>, StoreError> {
            match Self::find_token(conn, token, r).map_err(sql("looking up a request token"))? {
                Some((id, true)) => Ok(Some(Inserted { id, repeated: true })),
                Some((id, false)) => Err(StoreError::TokenConflict {
                    token: token.to_string(),
                    id,
                }),
                None => Ok(None),
            }
        };
        if let Some(done) = found(&conn)? {
            return Ok(done);
        }
        match Self::insert_row(&conn, r, Some(token)) {
            Ok(id) => {
                self.remember(id, r);
                Ok(Inserted {
                    id,
                    repeated: false,
                })
            }
            Err(e) if e.sqlite_error_code() == Some(rusqlite::ErrorCode::ConstraintViolation) => {
                // Another connection to the file stored it meanwhile.
                found(&conn)?.ok_or_else(|| sql("inserting an experience")(e))
            }
            Err(e) => Err(sql("inserting an experience")(e)),
        }
    }

    /// Inserts many records in one transaction (all or none); returns their ids.
    pub fn insert_many(&self, records: &[ExperienceRecord]) -> Result<Vec<i64>, StoreError> {
        for (i, r) in records.iter().enumerate() {
            r.validate(self.history_dim)
                .map_err(|source| StoreError::Record {
                    index: Some(i),
                    source,
                })?;
        }
        let mut conn = self.conn.lock_or_recover();
        let err = |source| StoreError::Sqlite {
            path: self.path.clone(),
            context: "inserting experiences",
            source,
        };
        let tx = conn.transaction().map_err(err)?;
        let mut ids = Vec::with_capacity(records.len());
        for r in records {
            ids.push(Self::insert_row(&tx, r, None).map_err(err)?);
        }
        tx.commit().map_err(err)?;
        for (id, r) in ids.iter().zip(records) {
            self.remember(*id, r);
        }
        Ok(ids)
    }

    /// Stage one: the `k` nearest records to `key`, nearest first, with their payloads.
    pub fn search(
        &self,
        key: &ExperienceKey,
        k: usize,
        cfg: &SearchConfig,
    ) -> Result<Vec<Candidate>, RecordError> {
        let loaded = self.loaded.read_or_recover();
        let hits = loaded.index.top_k(key, k, cfg)?;
        Ok(hits
            .into_iter()
            .map(|hit| Candidate {
                payload: loaded.payloads[hit.row].clone(),
                hit,
            })
            .collect())
    }

    /// Runs `f` on the in-memory key matrix (benchmarks, diagnostics).
    pub fn with_index<R>(&self, f: impl FnOnce(&KeyIndex) -> R) -> R {
        f(&self.loaded.read_or_recover().index)
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.loaded.read_or_recover().index.len()
    }

    /// Whether the store is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// History values per key in this store.
    pub fn history_dim(&self) -> usize {
        self.history_dim
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(v: f64) -> ExperienceRecord {
        ExperienceRecord {
            key: ExperienceKey {
                ego: vec![v; 9],
                goal: vec![0.0, 0.0, 1.0],
                history: vec![v; 10],
            },
            description: format!("scenario {v}"),
            driving_plan: "MOVE FORWARD".into(),
            trajectory: (1..=6)
                .map(|i| Waypoint {
                    x: 0.0,
                    y: v + i as f64,
                    z: 0.0,
                })
                .collect(),
            source_bag: "bags/a.mcap".into(),
            source_stamp_ns: 1_700_000_000_000_000_000 + v as i64,
        }
    }

    fn create(path: &Path) -> ExperienceStore {
        ExperienceStore::open(
            path,
            OpenOptions {
                create_if_missing: true,
                ..OpenOptions::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn records_round_trip_through_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.sqlite");
        let store = create(&path);
        let a = store.insert(&record(1.0)).unwrap();
        let ids = store.insert_many(&[record(2.0), record(3.0)]).unwrap();
        assert_eq!(ids, [a + 1, a + 2]);
        drop(store);
        let store = ExperienceStore::open(&path, OpenOptions::default()).unwrap();
        assert_eq!(store.len(), 3);
        let hits = store
            .search(&record(2.0).key, 1, &SearchConfig::default())
            .unwrap();
        assert_eq!(hits[0].hit.id, a + 1);
        assert_eq!(hits[0].hit.distance, 0.0);
        let want = record(2.0);
        assert_eq!(hits[0].payload.description, want.description);
        assert_eq!(hits[0].payload.trajectory, want.trajectory);
        assert_eq!(hits[0].payload.source_stamp_ns, want.source_stamp_ns);
    }

    #[test]
    fn a_repeated_token_gets_the_original_id_and_no_second_record() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.sqlite");
        let store = create(&path);
        let first = store.insert_once(&record(1.0), "tok-a").unwrap();
        assert!(!first.repeated);
        let other = store.insert_once(&record(2.0), "tok-b").unwrap();
        assert_ne!(other.id, first.id);
        let again = store.insert_once(&record(1.0), "tok-a").unwrap();
        assert_eq!(
            again,
            Inserted {
                id: first.id,
                repeated: true
            }
        );
        assert_eq!(store.len(), 2);
        // Untokened inserts are never deduplicated (NULLs are distinct in the index).
        store.insert_once(&record(3.0), "").unwrap();
        store.insert_once(&record(3.0), "").unwrap();
        assert_eq!(store.len(), 4);
        drop(store);
        // The token is durable: a restarted store answers a repeat the same way.
        let store = ExperienceStore::open(&path, OpenOptions::default()).unwrap();
        assert_eq!(
            store.insert_once(&record(1.0), "tok-a").unwrap(),
            Inserted {
                id: first.id,
                repeated: true
            }
        );
        assert_eq!(store.len(), 4);
    }

    #[test]
    fn a_token_reused_for_other_contents_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let store = create(&dir.path().join("x.sqlite"));
        let first = store.insert_once(&record(1.0), "tok").unwrap();
        let mut changed = record(1.0);
        changed.driving_plan = "STOP".into();
        let err = store.insert_once(&changed, "tok").unwrap_err();
        assert!(
            matches!(&err, StoreError::TokenConflict { token, id } if token == "tok" && *id == first.id),
            "{err:?}"
        );
        assert!(
            err.to_string().contains("already stored as experience id"),
            "{err}"
        );
        let long = "x".repeat(MAX_REQUEST_TOKEN_LEN + 1);
        assert!(matches!(
            store.insert_once(&record(2.0), &long),
            Err(StoreError::TokenTooLong { len }) if len == MAX_REQUEST_TOKEN_LEN + 1
        ));
        assert_eq!(store.len(), 1);
    }

    #[test]
    fn the_unique_index_backs_the_token() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.sqlite");
        let store = create(&path);
        store.insert_once(&record(1.0), "tok").unwrap();
        let conn = store.conn.lock().unwrap();
        let err = ExperienceStore::insert_row(&conn, &record(1.0), Some("tok")).unwrap_err();
        assert_eq!(
            err.sqlite_error_code(),
            Some(rusqlite::ErrorCode::ConstraintViolation)
        );
    }

    /// The version-1 schema exactly as the previous build wrote it.
    const SCHEMA_V1: &str = "
        CREATE TABLE meta (key TEXT PRIMARY KEY NOT NULL, value TEXT NOT NULL);
        CREATE TABLE experience (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            ego BLOB NOT NULL, goal BLOB NOT NULL, history BLOB NOT NULL,
            description TEXT NOT NULL, driving_plan TEXT NOT NULL, trajectory BLOB NOT NULL,
            source_bag TEXT NOT NULL, source_stamp_ns INTEGER NOT NULL);
        INSERT INTO meta VALUES ('format', 'agent_driver_experience_store'),
            ('schema_version', '1'), ('history_dim', '10');";

    #[test]
    fn a_version_1_store_opens_and_is_upgraded() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v1.sqlite");
        {
            let conn = Connection::open(&path).unwrap();
            conn.execute_batch("PRAGMA journal_mode=WAL;").unwrap();
            conn.execute_batch(SCHEMA_V1).unwrap();
            let r = record(7.0);
            let traj: Vec<f64> = r.trajectory.iter().flat_map(|w| [w.x, w.y, w.z]).collect();
            for _ in 0..2 {
                conn.execute(
                    "INSERT INTO experience (ego, goal, history, description, driving_plan, \
                     trajectory, source_bag, source_stamp_ns) VALUES (?1,?2,?3,?4,?5,?6,?7,?8)",
                    params![
                        f64s_to_blob(&r.key.ego),
                        f64s_to_blob(&r.key.goal),
                        f64s_to_blob(&r.key.history),
                        r.description,
                        r.driving_plan,
                        f64s_to_blob(&traj),
                        r.source_bag,
                        r.source_stamp_ns
                    ],
                )
                .unwrap();
            }
        }
        let store = ExperienceStore::open(&path, OpenOptions::default()).unwrap();
        assert_eq!(store.len(), 2, "the old records are kept");
        let hit = &store
            .search(&record(7.0).key, 1, &SearchConfig::default())
            .unwrap()[0];
        assert_eq!(hit.payload, {
            let r = record(7.0);
            Payload {
                description: r.description,
                driving_plan: r.driving_plan,
                trajectory: r.trajectory,
                source_bag: r.source_bag,
                source_stamp_ns: r.source_stamp_ns,
            }
        });
        let first = store.insert_once(&record(8.0), "tok").unwrap();
        assert_eq!(first.id, 3);
        assert!(store.insert_once(&record(8.0), "tok").unwrap().repeated);
        drop(store);
        let conn = Connection::open(&path).unwrap();
        let version: String = conn
            .query_row(
                "SELECT value FROM meta WHERE key = 'schema_version'",
                [],
                |r| r.get(0),
            )
            .unwrap();
        assert_eq!(version, SCHEMA_VERSION.to_string());
        let tokens: Vec<Option<String>> = conn
            .prepare("SELECT request_token FROM experience ORDER BY id")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(tokens, [None, None, Some("tok".to_string())]);
        drop(conn);
        // Opening the upgraded file again changes nothing.
        let store = ExperienceStore::open(&path, OpenOptions::default()).unwrap();
        assert_eq!(store.len(), 3);
    }

    #[test]
    fn a_store_of_a_newer_schema_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.sqlite");
        drop(create(&path));
        Connection::open(&path)
            .unwrap()
            .execute(
                "UPDATE meta SET value = '3' WHERE key = 'schema_version'",
                [],
            )
            .unwrap();
        let err = ExperienceStore::open(&path, OpenOptions::default()).unwrap_err();
        assert!(err.to_string().contains("this build reads 1 to 2"), "{err}");
    }

    #[test]
    fn wal_and_full_sync_are_on() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.sqlite");
        let store = create(&path);
        let conn = store.conn.lock().unwrap();
        let mode: String = conn
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .unwrap();
        let sync: i64 = conn
            .query_row("PRAGMA synchronous", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
        assert_eq!(sync, 2, "FULL");
    }

    #[test]
    fn inserted_record_is_visible_to_the_next_search() {
        let dir = tempfile::tempdir().unwrap();
        let store = create(&dir.path().join("x.sqlite"));
        assert!(store
            .search(&record(5.0).key, 3, &SearchConfig::default())
            .unwrap()
            .is_empty());
        let id = store.insert(&record(5.0)).unwrap();
        let hits = store
            .search(&record(5.0).key, 3, &SearchConfig::default())
            .unwrap();
        assert_eq!(hits.len(), 1);
        assert_eq!(hits[0].hit.id, id);
    }

    #[test]
    fn invalid_record_is_refused_and_not_stored() {
        let dir = tempfile::tempdir().unwrap();
        let store = create(&dir.path().join("x.sqlite"));
        let mut r = record(1.0);
        r.trajectory.pop();
        assert_eq!(
            store.insert(&r).unwrap_err().to_string(),
            "invalid experience record: trajectory has 5 values, expected 6"
        );
        let err = store.insert_many(&[record(1.0), r]).unwrap_err();
        assert!(
            err.to_string().starts_with("invalid experience record #1"),
            "{err}"
        );
        assert_eq!(store.len(), 0);
    }

    #[test]
    fn missing_store_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("none.sqlite");
        let err = ExperienceStore::open(&path, OpenOptions::default()).unwrap_err();
        assert!(matches!(err, StoreError::Missing { .. }));
        assert!(
            err.to_string().contains("none.sqlite does not exist"),
            "{err}"
        );
        assert!(!path.exists(), "must not create it");
    }

    #[test]
    fn garbage_file_is_reported_corrupt() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.sqlite");
        std::fs::write(&path, vec![0x5a_u8; 8192]).unwrap();
        let err = ExperienceStore::open(&path, OpenOptions::default()).unwrap_err();
        assert!(matches!(err, StoreError::Corrupt { .. }), "{err:?}");
        assert!(err.to_string().contains("bad.sqlite is corrupt"), "{err}");
    }

    #[test]
    fn foreign_sqlite_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("other.sqlite");
        Connection::open(&path)
            .unwrap()
            .execute_batch("CREATE TABLE t (x);")
            .unwrap();
        let err = ExperienceStore::open(&path, OpenOptions::default()).unwrap_err();
        assert!(err.to_string().contains("no `meta` table"), "{err}");
    }

    #[test]
    fn damaged_row_names_its_id() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.sqlite");
        let store = create(&path);
        let id = store.insert(&record(1.0)).unwrap();
        drop(store);
        Connection::open(&path)
            .unwrap()
            .execute("UPDATE experience SET goal = x'0102' WHERE id = ?1", [id])
            .unwrap();
        let err = ExperienceStore::open(&path, OpenOptions::default()).unwrap_err();
        assert_eq!(
            err.to_string(),
            format!(
                "experience store {} is corrupt or not an experience store: record id {id}: goal blob of 2 bytes",
                path.display()
            )
        );
    }

    #[test]
    fn truncated_file_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.sqlite");
        let store = create(&path);
        let many: Vec<_> = (0..500).map(|i| record(i as f64)).collect();
        store.insert_many(&many).unwrap();
        drop(store);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let err = ExperienceStore::open(&path, OpenOptions::default()).unwrap_err();
        assert!(
            matches!(err, StoreError::Corrupt { .. } | StoreError::Sqlite { .. }),
            "{err:?}"
        );
    }
}
