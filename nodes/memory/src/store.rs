//! The durable experience store: one SQLite file (WAL, `synchronous=FULL`), read once at
//! start into a [`KeyIndex`] plus the texts, and appended to online.
//!
//! Durability: every insert is its own committed transaction; with `synchronous=FULL` in
//! WAL mode the commit returns only after the WAL is synced, so a record whose insert
//! returned survives a SIGKILL or power loss of the process. The reference reloaded its
//! whole pickle for every frame; here the file is read once.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, RwLock};

use rusqlite::{params, Connection, OpenFlags, OptionalExtension};

use crate::record::{
    ExperienceKey, ExperienceRecord, RecordError, Waypoint, DEFAULT_HISTORY_DIM, TRAJECTORY_LEN,
};
use crate::search::{Hit, KeyIndex, SearchConfig};

/// Value of the `format` meta entry that marks our files.
pub const STORE_FORMAT: &str = "agent_driver_experience_store";
/// Schema version written and accepted.
pub const SCHEMA_VERSION: i64 = 1;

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
    source_stamp_ns INTEGER NOT NULL
);";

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
            Self::read_meta(&conn, path)?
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

    fn read_meta(conn: &Connection, path: &Path) -> Result<usize, StoreError> {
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
        if version.as_deref() != Some(&SCHEMA_VERSION.to_string()) {
            return Err(corrupt(format!(
                "schema version {version:?}, this build reads {SCHEMA_VERSION}"
            )));
        }
        let dim = get("history_dim")?;
        dim.as_deref()
            .and_then(|d| d.parse::<usize>().ok())
            .filter(|d| (1..=1000).contains(d))
            .ok_or_else(|| corrupt(format!("meta history_dim is {dim:?}")))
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

    fn insert_row(conn: &Connection, r: &ExperienceRecord) -> rusqlite::Result<i64> {
        let traj: Vec<f64> = r.trajectory.iter().flat_map(|w| [w.x, w.y, w.z]).collect();
        conn.prepare_cached(
            "INSERT INTO experience (ego, goal, history, description, driving_plan, trajectory, \
             source_bag, source_stamp_ns) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
        )?
        .execute(params![
            f64s_to_blob(&r.key.ego),
            f64s_to_blob(&r.key.goal),
            f64s_to_blob(&r.key.history),
            r.description,
            r.driving_plan,
            f64s_to_blob(&traj),
            r.source_bag,
            r.source_stamp_ns
        ])?;
        Ok(conn.last_insert_rowid())
    }

    fn remember(&self, id: i64, r: &ExperienceRecord) {
        let mut loaded = self.loaded.write().unwrap_or_else(|p| p.into_inner());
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
        let conn = self.conn.lock().unwrap_or_else(|p| p.into_inner());
        // Autocommit: the statement is its own transaction, synced before it returns.
        let id = Self::insert_row(&conn, r).map_err(|source| StoreError::Sqlite {
            path: self.path.clone(),
            context: "inserting an experience",
            source,
        })?;
        self.remember(id, r);
        Ok(id)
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
        let mut conn = self.conn.lock().unwrap_or_else(|p| p.into_inner());
        let err = |source| StoreError::Sqlite {
            path: self.path.clone(),
            context: "inserting experiences",
            source,
        };
        let tx = conn.transaction().map_err(err)?;
        let mut ids = Vec::with_capacity(records.len());
        for r in records {
            ids.push(Self::insert_row(&tx, r).map_err(err)?);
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
        let loaded = self.loaded.read().unwrap_or_else(|p| p.into_inner());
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
        f(&self.loaded.read().unwrap_or_else(|p| p.into_inner()).index)
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.loaded
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .index
            .len()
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
