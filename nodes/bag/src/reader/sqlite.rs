//! rosbag2 sqlite3 storage (`.db3`) into a [`FileScan`].
//!
//! rosbag2's sqlite3 plugin keeps `topics(id, name, type, serialization_format,
//! [offered_qos_profiles], [type_description_hash])` and `messages(id, topic_id, timestamp,
//! data)`; newer releases (Iron and later) add `schema`, `metadata` (the serialized bag
//! metadata) and `message_definitions(topic_type, encoding, encoded_message_definition,
//! ...)`. The columns and tables are looked up, not assumed, so every schema version reads.
//!
//! The database is opened read-only and `immutable` (no locks, no journal or WAL files
//! touched or created next to the bag). Messages are read in row order and sorted by
//! timestamp afterwards, so a file that is corrupt from some page on still yields every
//! row before it, and the damage names the file and the last row read.

use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::Path;

use rusqlite::{Connection, OpenFlags};

use super::{ChannelRec, FileScan, RawMessage, SchemaRec, SQLITE3, SQLITE_HEADER};
use crate::error::DamageKind;

/// Reads a `.db3` file in place. `bytes` is its content, used only to tell a database
/// from something else before SQLite sees it.
pub(super) fn scan_path(file: &Path, bytes: &[u8]) -> FileScan {
    if declared_size(bytes).is_some_and(|size| size > bytes.len() as u64) {
        // A truncated file: SQLite refuses its schema outright, so read a copy padded to
        // the declared size instead, which yields the rows before the cut.
        return scan_bytes(file, bytes);
    }
    let mut scan = FileScan::new(file, SQLITE3);
    if !header_ok(&mut scan, bytes) {
        return scan;
    }
    match open_read_only(file) {
        Ok(conn) => read_db(&mut scan, &conn),
        Err(e) => scan.damaged(0, DamageKind::Database(format!("cannot open: {e}")), true),
    }
    scan
}

/// Largest declared database size a truncated file is padded up to.
const MAX_PADDED_SIZE: u64 = 16 * 1024 * 1024 * 1024;

/// The database size the header declares (page size x page count), when the header is
/// there and its page count is valid (its "version-valid-for" matches the change counter).
fn declared_size(bytes: &[u8]) -> Option<u64> {
    if bytes.len() < 100 || !bytes.starts_with(SQLITE_HEADER) {
        return None;
    }
    let be32 =
        |at: usize| u32::from_be_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    let page_size = match u16::from_be_bytes([bytes[16], bytes[17]]) {
        1 => 65_536,
        n if n >= 512 && n.is_power_of_two() => u64::from(n),
        _ => return None,
    };
    let (change_counter, pages, valid_for) = (be32(24), be32(28), be32(92));
    (pages > 0 && change_counter == valid_for).then(|| page_size * u64::from(pages))
}

/// Reads a database that is only in memory (a decompressed `.db3.zstd`, or a truncated
/// file): SQLite needs a file, so it goes through a private temporary one. A database
/// shorter than its header declares is padded with zero pages and reported as truncated.
pub(super) fn scan_bytes(file: &Path, bytes: &[u8]) -> FileScan {
    let mut scan = FileScan::new(file, SQLITE3);
    if !header_ok(&mut scan, bytes) {
        return scan;
    }
    let mut padding = 0;
    if let Some(size) = declared_size(bytes) {
        if size > bytes.len() as u64 {
            scan.damaged(
                bytes.len() as u64,
                DamageKind::Database(format!(
                    "truncated: the header declares {size} bytes, the file has {}",
                    bytes.len()
                )),
                true,
            );
            if size > MAX_PADDED_SIZE {
                return scan;
            }
            padding = (size - bytes.len() as u64) as usize;
        }
    }
    let temp = tempfile::Builder::new()
        .prefix("agent_driver_bag_")
        .suffix(".db3")
        .tempfile()
        .and_then(|mut t| {
            t.write_all(bytes)?;
            if padding > 0 {
                t.as_file().set_len((bytes.len() + padding) as u64)?;
            }
            t.flush().map(|()| t)
        });
    let temp = match temp {
        Ok(t) => t,
        Err(e) => {
            scan.damaged(
                0,
                DamageKind::Database(format!("cannot stage the decompressed database: {e}")),
                true,
            );
            return scan;
        }
    };
    match open_read_only(temp.path()) {
        Ok(conn) => read_db(&mut scan, &conn),
        Err(e) => scan.damaged(0, DamageKind::Database(format!("cannot open: {e}")), true),
    }
    scan
}

/// Reports (and returns false for) content that is not an SQLite 3 database at all.
fn header_ok(scan: &mut FileScan, bytes: &[u8]) -> bool {
    if bytes.starts_with(SQLITE_HEADER) {
        return true;
    }
    let reason = if bytes.is_empty() {
        "the file is empty, not an SQLite database".to_string()
    } else if SQLITE_HEADER.starts_with(bytes) {
        format!(
            "truncated to {} bytes, inside the SQLite header",
            bytes.len()
        )
    } else {
        "not an SQLite 3 database (no \"SQLite format 3\" header)".to_string()
    };
    scan.damaged(0, DamageKind::Database(reason), true);
    false
}

/// Opens `path` read-only without locking or journaling (`immutable=1`), so reading a bag
/// never writes next to it, even when the directory is writable.
fn open_read_only(path: &Path) -> rusqlite::Result<Connection> {
    let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
    match path.to_str() {
        Some(text) => Connection::open_with_flags(
            format!("file:{}?immutable=1", uri_escape(text)),
            flags | OpenFlags::SQLITE_OPEN_URI,
        ),
        None => Connection::open_with_flags(path, flags),
    }
}

/// Percent-escapes the characters that end or escape a path in an SQLite URI.
fn uri_escape(path: &str) -> String {
    let mut out = String::with_capacity(path.len());
    for c in path.chars() {
        match c {
            '%' | '?' | '#' => out.push_str(&format!("%{:02X}", c as u32)),
            c => out.push(c),
        }
    }
    out
}

/// One row of `topics`.
struct TopicRow {
    id: i64,
    name: String,
    type_name: String,
    serialization_format: String,
    offered_qos_profiles: String,
    type_description_hash: String,
}

fn read_db(scan: &mut FileScan, conn: &Connection) {
    let tables = match names(
        conn,
        "SELECT name FROM sqlite_master WHERE type = 'table'",
        [],
    ) {
        Ok(t) => t,
        Err(e) => {
            scan.damaged(
                0,
                DamageKind::Database(format!("cannot read the database schema: {e}")),
                true,
            );
            return;
        }
    };
    for required in ["topics", "messages"] {
        if !tables.contains(required) {
            scan.damaged(
                0,
                DamageKind::Database(format!(
                    "no `{required}` table, so not a rosbag2 sqlite3 file"
                )),
                true,
            );
            return;
        }
    }
    let topics = match read_topics(conn) {
        Ok(t) => t,
        Err(reason) => {
            scan.damaged(0, DamageKind::Database(reason), true);
            return;
        }
    };
    let definitions = if tables.contains("message_definitions") {
        match read_definitions(conn) {
            Ok(d) => d,
            Err(reason) => {
                scan.damaged(0, DamageKind::Database(reason), false);
                HashMap::new()
            }
        }
    } else {
        HashMap::new()
    };
    if tables.contains("metadata") {
        match conn.query_row(
            "SELECT metadata FROM metadata ORDER BY id DESC LIMIT 1",
            [],
            |row| row.get::<_, String>(0),
        ) {
            Ok(text) => scan.rosbag2_metadata = Some(text),
            Err(rusqlite::Error::QueryReturnedNoRows) => {}
            Err(e) => scan.damaged(
                0,
                DamageKind::Database(format!("`metadata` table unreadable: {e}")),
                false,
            ),
        }
    }
    scan.readable = true;

    // One schema per type, one channel per topic row; MCAP-style u16 ids from 1.
    let mut schema_of_type: HashMap<String, u16> = HashMap::new();
    let mut channel_of_topic: HashMap<i64, u16> = HashMap::new();
    for topic in topics {
        let Ok(channel_id) = u16::try_from(channel_of_topic.len() + 1) else {
            scan.damaged(
                0,
                DamageKind::Database(format!(
                    "more than {} topics; topic {} and later ignored",
                    u16::MAX,
                    topic.name
                )),
                false,
            );
            break;
        };
        let next_schema = u16::try_from(schema_of_type.len() + 1).unwrap_or(u16::MAX);
        let schema_id = *schema_of_type
            .entry(topic.type_name.clone())
            .or_insert_with(|| {
                let (encoding, data) = definitions
                    .get(&topic.type_name)
                    .cloned()
                    .unwrap_or_default();
                scan.schemas.insert(
                    next_schema,
                    SchemaRec {
                        name: topic.type_name.clone(),
                        encoding,
                        data: data.into_bytes(),
                    },
                );
                next_schema
            });
        let mut metadata = std::collections::BTreeMap::new();
        if !topic.offered_qos_profiles.trim().is_empty() {
            metadata.insert(
                "offered_qos_profiles".to_string(),
                topic.offered_qos_profiles,
            );
        }
        if !topic.type_description_hash.is_empty() {
            metadata.insert("topic_type_hash".to_string(), topic.type_description_hash);
        }
        scan.channels.insert(
            channel_id,
            ChannelRec {
                topic: topic.name,
                schema_id,
                message_encoding: topic.serialization_format,
                metadata,
            },
        );
        channel_of_topic.insert(topic.id, channel_id);
    }
    read_messages(scan, conn, &channel_of_topic);
}

/// The column names of `table`.
fn columns(conn: &Connection, table: &str) -> rusqlite::Result<HashSet<String>> {
    let mut stmt = conn.prepare(&format!("PRAGMA table_info({table})"))?;
    let rows = stmt.query_map([], |row| row.get::<_, String>(1))?;
    rows.collect()
}

/// The first column of every row of `sql`.
fn names(
    conn: &Connection,
    sql: &str,
    params: impl rusqlite::Params,
) -> rusqlite::Result<HashSet<String>> {
    let mut stmt = conn.prepare(sql)?;
    let rows = stmt.query_map(params, |row| row.get::<_, String>(0))?;
    rows.collect()
}

/// `column` if the table has it, else an empty string literal in its place.
fn optional(cols: &HashSet<String>, column: &str) -> String {
    if cols.contains(column) {
        format!("COALESCE({column}, '')")
    } else {
        "''".to_string()
    }
}

fn read_topics(conn: &Connection) -> Result<Vec<TopicRow>, String> {
    let cols = columns(conn, "topics").map_err(|e| format!("`topics` table unreadable: {e}"))?;
    for required in ["id", "name", "type", "serialization_format"] {
        if !cols.contains(required) {
            return Err(format!("`topics` table has no `{required}` column"));
        }
    }
    let sql = format!(
        "SELECT id, name, type, serialization_format, {}, {} FROM topics ORDER BY id",
        optional(&cols, "offered_qos_profiles"),
        optional(&cols, "type_description_hash"),
    );
    let read = || -> rusqlite::Result<Vec<TopicRow>> {
        let mut stmt = conn.prepare(&sql)?;
        let rows = stmt.query_map([], |row| {
            Ok(TopicRow {
                id: row.get(0)?,
                name: row.get(1)?,
                type_name: row.get(2)?,
                serialization_format: row.get(3)?,
                offered_qos_profiles: row.get(4)?,
                type_description_hash: row.get(5)?,
            })
        })?;
        rows.collect()
    };
    read().map_err(|e| format!("`topics` table unreadable: {e}"))
}

/// `message_definitions`: type -> (encoding, definition text).
fn read_definitions(conn: &Connection) -> Result<HashMap<String, (String, String)>, String> {
    let cols = columns(conn, "message_definitions")
        .map_err(|e| format!("`message_definitions` table unreadable: {e}"))?;
    for required in ["topic_type", "encoding", "encoded_message_definition"] {
        if !cols.contains(required) {
            return Err(format!(
                "`message_definitions` table has no `{required}` column; definitions ignored"
            ));
        }
    }
    let read = || -> rusqlite::Result<HashMap<String, (String, String)>> {
        let mut stmt = conn.prepare(
            "SELECT topic_type, COALESCE(encoding, ''), COALESCE(encoded_message_definition, '') \
             FROM message_definitions",
        )?;
        let rows = stmt.query_map([], |row| {
            Ok((row.get::<_, String>(0)?, (row.get(1)?, row.get(2)?)))
        })?;
        rows.collect()
    };
    read().map_err(|e| format!("`message_definitions` table unreadable: {e}"))
}

/// Reads `messages` in row order until the end or the first unreadable row, then sorts
/// them by timestamp (row id among equal timestamps, i.e. write order).
fn read_messages(scan: &mut FileScan, conn: &Connection, channel_of_topic: &HashMap<i64, u16>) {
    let cols = match columns(conn, "messages") {
        Ok(c) => c,
        Err(e) => {
            scan.damaged(
                0,
                DamageKind::Database(format!("`messages` table unreadable: {e}")),
                true,
            );
            return;
        }
    };
    for required in ["id", "topic_id", "timestamp", "data"] {
        if !cols.contains(required) {
            scan.damaged(
                0,
                DamageKind::Database(format!("`messages` table has no `{required}` column")),
                true,
            );
            return;
        }
    }
    let mut last_row = 0i64;
    // Rows whose columns have the wrong types (a half-zeroed page reads as NULLs): counted,
    // reported once, skipped.
    let mut bad_rows = (0u64, None::<String>);
    let outcome = (|| -> rusqlite::Result<()> {
        let mut stmt = conn.prepare("SELECT id, topic_id, timestamp, data FROM messages")?;
        let mut rows = stmt.query([])?;
        while let Some(row) = rows.next()? {
            let fields = (|| -> rusqlite::Result<(i64, i64, i64, Vec<u8>)> {
                Ok((row.get(0)?, row.get(1)?, row.get(2)?, row.get(3)?))
            })();
            let (id, topic_id, timestamp, data) = match fields {
                Ok(f) => f,
                Err(e) => {
                    bad_rows.0 += 1;
                    bad_rows
                        .1
                        .get_or_insert_with(|| format!("the first after row {last_row}: {e}"));
                    continue;
                }
            };
            last_row = id;
            let offset = u64::try_from(id).unwrap_or(0);
            let Some(&channel_id) = channel_of_topic.get(&topic_id) else {
                scan.damaged(
                    offset,
                    DamageKind::Database(format!(
                        "message row {id} refers to topic id {topic_id}, which `topics` lacks"
                    )),
                    false,
                );
                continue;
            };
            let Ok(time) = u64::try_from(timestamp) else {
                scan.damaged(
                    offset,
                    DamageKind::Database(format!(
                        "message row {id} has a negative timestamp {timestamp}"
                    )),
                    false,
                );
                continue;
            };
            scan.messages.push(RawMessage {
                channel_id,
                sequence: 0,
                log_time: time,
                publish_time: time,
                data,
                offset,
            });
        }
        Ok(())
    })();
    if let (count @ 1.., Some(first)) = bad_rows {
        scan.damaged(
            0,
            DamageKind::Database(format!(
                "{count} `messages` rows with wrong column types skipped ({first})"
            )),
            false,
        );
    }
    if let Err(e) = outcome {
        let after = if scan.messages.is_empty() {
            "before the first message".to_string()
        } else {
            format!("after message row {last_row}")
        };
        scan.damaged(
            u64::try_from(last_row).unwrap_or(0),
            DamageKind::Database(format!(
                "`messages` unreadable {after} ({} messages kept): {e}",
                scan.messages.len()
            )),
            true,
        );
    }
    scan.messages.sort_by_key(|m| (m.log_time, m.offset));
}
