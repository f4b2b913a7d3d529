//! The sqlite3 storage: `.db3` files written here with rusqlite in the layouts rosbag2 has
//! used (Foxy-era topics without QoS, Humble, Iron and later with `message_definitions`,
//! `metadata` and `schema`), split bags, zstd compression, and damaged files.
//!
//! Interop with an independent writer (the Python `rosbags` package) is tested from
//! `tests/bags/test_sqlite.py`; these pin down the layouts and that damage is reported,
//! naming the file, and never panics.

use std::path::{Path, PathBuf};

use agent_driver_bag::{bag_info, BagError, BagReader, DamageKind, Reliability};
use rusqlite::{params, Connection};

mod common;
use common::string_cdr;

const T0: u64 = 1_700_000_000_000_000_000;
const QOS_V8: &str = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false";

/// Which rosbag2 release's sqlite schema to write.
#[derive(Clone, Copy, Debug)]
enum Layout {
    /// Eloquent: `topics` without `offered_qos_profiles`, no `schema` table.
    Eloquent,
    /// Humble: `offered_qos_profiles`, `schema` table.
    Humble,
    /// Iron and later: `type_description_hash`, `metadata`, `message_definitions`.
    Iron,
}

/// A message as written: (topic, type, timestamp, bytes).
type Written = Vec<(String, String, u64, Vec<u8>)>;

/// Writes a rosbag2-style `.db3` with the topics `/a` (String) and `/b` (Point, or on
/// Iron a type with a definition), `n` messages each, `/b` at odd and `/a` at even
/// timestamps, inserted out of time order so the reader has to sort. `offset` shifts
/// every timestamp.
fn write_db3(path: &Path, layout: Layout, n: u64, offset: u64) -> Written {
    let conn = Connection::open(path).unwrap();
    let qos_col = match layout {
        Layout::Eloquent => "",
        Layout::Humble => ", offered_qos_profiles TEXT NOT NULL",
        Layout::Iron => ", offered_qos_profiles TEXT NOT NULL, type_description_hash TEXT NOT NULL",
    };
    conn.execute_batch(&format!(
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, \
         serialization_format TEXT NOT NULL{qos_col});
         CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, \
         timestamp INTEGER NOT NULL, data BLOB NOT NULL);
         CREATE INDEX timestamp_idx ON messages (timestamp ASC);"
    ))
    .unwrap();
    let topics = [
        (7i64, "/a", "std_msgs/msg/String"),
        (9i64, "/b", "geometry_msgs/msg/Point"),
    ];
    for (id, name, ty) in topics {
        match layout {
            Layout::Eloquent => conn
                .execute(
                    "INSERT INTO topics VALUES (?1, ?2, ?3, 'cdr')",
                    params![id, name, ty],
                )
                .unwrap(),
            Layout::Humble => conn
                .execute(
                    "INSERT INTO topics VALUES (?1, ?2, ?3, 'cdr', ?4)",
                    params![id, name, ty, QOS_V8],
                )
                .unwrap(),
            Layout::Iron => conn
                .execute(
                    "INSERT INTO topics VALUES (?1, ?2, ?3, 'cdr', ?4, ?5)",
                    params![id, name, ty, QOS_V8, format!("RIHS01_{id:064}")],
                )
                .unwrap(),
        };
    }
    if matches!(layout, Layout::Humble | Layout::Iron) {
        conn.execute_batch(
            "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
             INSERT INTO schema VALUES (3, 'humble');",
        )
        .unwrap();
    }
    if matches!(layout, Layout::Iron) {
        conn.execute_batch(
            "CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, \
             metadata TEXT NOT NULL);
             INSERT INTO metadata VALUES (1, 9, 'version: 9\nstorage_identifier: sqlite3\nmessage_count: 0');
             CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL, \
             encoding TEXT NOT NULL, encoded_message_definition TEXT NOT NULL, \
             type_description_hash TEXT NOT NULL);
             INSERT INTO message_definitions VALUES (1, 'std_msgs/msg/String', 'ros2msg', \
             'string data', 'RIHS01_x');",
        )
        .unwrap();
    }
    let mut written = Vec::new();
    // Insert /b first, then /a, so row order is not time order.
    for i in 0..n {
        let t = offset + T0 + 2 * i * 1_000_000 + 1;
        let data: Vec<u8> = [0u8, 1, 0, 0]
            .into_iter()
            .chain((i as f64).to_le_bytes())
            .chain([0; 16])
            .collect();
        conn.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES (9, ?1, ?2)",
            params![t as i64, data],
        )
        .unwrap();
        written.push(("/b".into(), "geometry_msgs/msg/Point".into(), t, data));
    }
    for i in 0..n {
        let t = offset + T0 + 2 * i * 1_000_000;
        let data = string_cdr(&format!("message {i} {}", "x".repeat((i % 50) as usize)));
        conn.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES (7, ?1, ?2)",
            params![t as i64, data],
        )
        .unwrap();
        written.push(("/a".into(), "std_msgs/msg/String".into(), t, data));
    }
    written.sort_by_key(|m| m.2);
    written
}

fn read_all(reader: &BagReader) -> Written {
    reader
        .messages()
        .map(|m| {
            (
                m.topic.to_string(),
                m.type_name.to_string(),
                m.log_time,
                m.data.clone(),
            )
        })
        .collect()
}

/// metadata.yaml for an sqlite3 bag of the given files.
fn metadata_yaml(version: u32, files: &[&str], mode: &str) -> String {
    let mut yaml = format!(
        "rosbag2_bagfile_information:\n  version: {version}\n  storage_identifier: sqlite3\n  \
         relative_file_paths:\n"
    );
    for f in files {
        yaml.push_str(&format!("    - {f}\n"));
    }
    yaml.push_str("  duration:\n    nanoseconds: 0\n  starting_time:\n    nanoseconds_since_epoch: 0\n  message_count: 0\n");
    yaml.push_str(
        "  topics_with_message_count:\n    - topic_metadata:\n        name: /a\n        \
         type: std_msgs/msg/String\n        serialization_format: cdr\n        \
         offered_qos_profiles: \"\"\n      message_count: 0\n",
    );
    if !mode.is_empty() {
        yaml.push_str(&format!(
            "  compression_format: zstd\n  compression_mode: {mode}\n"
        ));
    }
    yaml
}

#[test]
fn every_sqlite_layout_reads_topics_types_times_and_bytes() {
    for layout in [Layout::Eloquent, Layout::Humble, Layout::Iron] {
        let tmp = tempfile::tempdir().unwrap();
        let db = tmp.path().join("bare.db3");
        let written = write_db3(&db, layout, 30, 0);
        let reader = BagReader::open(&db).unwrap();
        assert!(
            reader.damage().is_empty(),
            "{layout:?}: {:?}",
            reader.damage()
        );
        assert_eq!(reader.storage_id(), "sqlite3");
        assert_eq!(read_all(&reader), written, "{layout:?}");
        let names: Vec<_> = reader.topics().iter().map(|t| t.name.as_str()).collect();
        assert_eq!(names, ["/a", "/b"]);
        let a = reader.topic("/a").unwrap();
        assert_eq!(a.type_name, "std_msgs/msg/String");
        assert_eq!(a.serialization_format, "cdr");
        assert_eq!(a.message_count, 30);
        match layout {
            Layout::Eloquent => assert!(a.offered_qos.is_empty()),
            _ => {
                assert_eq!(a.offered_qos.len(), 1, "{layout:?}");
                assert_eq!(a.offered_qos[0].reliability, Reliability::Reliable);
            }
        }
        if let Layout::Iron = layout {
            assert_eq!(a.definition, "string data");
            assert_eq!(a.schema_encoding, "ros2msg");
            assert_eq!(a.type_description_hash, format!("RIHS01_{:064}", 7));
            let meta = reader.storage_metadata().expect("metadata table read");
            assert_eq!(meta.version, 9);
            assert_eq!(meta.storage_identifier, "sqlite3");
        } else {
            assert!(a.definition.is_empty());
            assert!(reader.storage_metadata().is_none());
        }
        let info = bag_info(&db).unwrap();
        assert_eq!(info.storage_id, "sqlite3");
        assert_eq!(info.message_count, 60);
        assert!(info.to_string().contains("Storage id:        sqlite3\n"));
    }
}

#[test]
fn split_bags_with_metadata_yaml_read_in_timestamp_order() {
    for version in [4, 5, 8, 9] {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("split");
        std::fs::create_dir(&dir).unwrap();
        // Interleaved times across the files: file 1 holds the later half of each pair.
        let mut written = write_db3(&dir.join("split_0.db3"), Layout::Humble, 20, 0);
        written.extend(write_db3(&dir.join("split_1.db3"), Layout::Iron, 20, 500));
        written.sort_by_key(|m| m.2);
        let yaml = metadata_yaml(version, &["split_0.db3", "split_1.db3"], "");
        std::fs::write(dir.join("metadata.yaml"), yaml).unwrap();
        let reader = BagReader::open_strict(&dir).unwrap();
        assert_eq!(reader.files().len(), 2);
        assert_eq!(read_all(&reader), written, "version {version}");
        assert_eq!(reader.topic("/a").unwrap().message_count, 40);
        // Without metadata.yaml the .db3 files are found by themselves.
        std::fs::remove_file(dir.join("metadata.yaml")).unwrap();
        let reader = BagReader::open_strict(&dir).unwrap();
        assert_eq!(read_all(&reader), written);
    }
}

#[test]
fn split_files_sort_by_their_number_without_metadata_yaml() {
    let tmp = tempfile::tempdir().unwrap();
    for i in [0, 2, 10] {
        write_db3(&tmp.path().join(format!("b_{i}.db3")), Layout::Humble, 1, 0);
    }
    let reader = BagReader::open(tmp.path()).unwrap();
    let names: Vec<_> = reader
        .files()
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["b_0.db3", "b_2.db3", "b_10.db3"]);
}

fn zstd_file(path: &Path) -> PathBuf {
    let plain = std::fs::read(path).unwrap();
    let out = PathBuf::from(format!("{}.zstd", path.display()));
    std::fs::write(&out, zstd::encode_all(&plain[..], 3).unwrap()).unwrap();
    std::fs::remove_file(path).unwrap();
    out
}

#[test]
fn zstd_file_and_message_compression_read() {
    // File mode: each .db3 stored as .db3.zstd and listed so.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("file_mode");
    std::fs::create_dir(&dir).unwrap();
    let written = write_db3(&dir.join("f_0.db3"), Layout::Iron, 25, 0);
    zstd_file(&dir.join("f_0.db3"));
    std::fs::write(
        dir.join("metadata.yaml"),
        metadata_yaml(8, &["f_0.db3.zstd"], "file"),
    )
    .unwrap();
    let reader = BagReader::open_strict(&dir).unwrap();
    assert_eq!(read_all(&reader), written);
    assert_eq!(reader.storage_id(), "sqlite3");
    // Nothing is left next to the bag.
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2);

    // Message mode: every payload a zstd frame.
    let dir = tmp.path().join("message_mode");
    std::fs::create_dir(&dir).unwrap();
    let db = dir.join("m_0.db3");
    let written = write_db3(&db, Layout::Humble, 25, 0);
    {
        let conn = Connection::open(&db).unwrap();
        let rows: Vec<(i64, Vec<u8>)> = conn
            .prepare("SELECT id, data FROM messages")
            .unwrap()
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        for (id, data) in rows {
            let packed = zstd::encode_all(&data[..], 3).unwrap();
            conn.execute(
                "UPDATE messages SET data = ?1 WHERE id = ?2",
                params![packed, id],
            )
            .unwrap();
        }
    }
    std::fs::write(
        dir.join("metadata.yaml"),
        metadata_yaml(5, &["m_0.db3"], "message"),
    )
    .unwrap();
    let reader = BagReader::open_strict(&dir).unwrap();
    assert_eq!(read_all(&reader), written);
    // Without the metadata the payloads stay compressed: the bytes differ.
    std::fs::remove_file(dir.join("metadata.yaml")).unwrap();
    let raw = BagReader::open(&dir).unwrap();
    assert_ne!(read_all(&raw), written);

    // Another format is refused, saying which.
    std::fs::write(
        dir.join("metadata.yaml"),
        metadata_yaml(5, &["m_0.db3"], "message").replace("zstd", "lz4"),
    )
    .unwrap();
    let err = BagReader::open(&dir).unwrap_err().to_string();
    assert!(err.contains("only zstd"), "{err}");
}

/// The reason text of the first damage, asserting it names `file`.
fn damage_naming(err: BagError, file: &Path) -> String {
    let text = err.to_string();
    assert!(
        text.contains(&file.display().to_string()),
        "error does not name {}: {text}",
        file.display()
    );
    match err {
        BagError::Damaged(d) => {
            assert_eq!(d[0].file, file);
            assert!(matches!(d[0].kind, DamageKind::Database(_)), "{:?}", d[0]);
            text
        }
        other => panic!("expected Damaged, got {other:?}"),
    }
}

#[test]
fn a_file_that_is_not_a_database_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let junk = tmp.path().join("junk.db3");
    std::fs::write(&junk, b"this is not a database, just text that goes on").unwrap();
    let text = damage_naming(BagReader::open(&junk).unwrap_err(), &junk);
    assert!(text.contains("not an SQLite 3 database"), "{text}");

    let empty = tmp.path().join("empty.db3");
    std::fs::write(&empty, b"").unwrap();
    let text = damage_naming(BagReader::open(&empty).unwrap_err(), &empty);
    assert!(text.contains("empty"), "{text}");

    // A valid header followed by garbage.
    let fake = tmp.path().join("fake.db3");
    let mut bytes = b"SQLite format 3\0".to_vec();
    bytes.extend((0..4096u32).map(|i| (i * 7919 % 251) as u8));
    std::fs::write(&fake, &bytes).unwrap();
    damage_naming(BagReader::open(&fake).unwrap_err(), &fake);
}

#[test]
fn a_missing_table_or_column_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    for (table, drop) in [
        ("messages", "DROP TABLE messages"),
        ("topics", "DROP TABLE topics"),
    ] {
        let db = tmp.path().join(format!("no_{table}.db3"));
        write_db3(&db, Layout::Humble, 3, 0);
        Connection::open(&db).unwrap().execute_batch(drop).unwrap();
        let text = damage_naming(BagReader::open(&db).unwrap_err(), &db);
        assert!(text.contains(&format!("no `{table}` table")), "{text}");
    }
    let db = tmp.path().join("no_type.db3");
    let conn = Connection::open(&db).unwrap();
    conn.execute_batch(
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT);
         CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp INTEGER, data BLOB);",
    )
    .unwrap();
    drop(conn);
    let text = damage_naming(BagReader::open(&db).unwrap_err(), &db);
    assert!(text.contains("no `type` column"), "{text}");
}

#[test]
fn truncated_databases_keep_what_is_readable_and_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let db = tmp.path().join("whole.db3");
    let written = write_db3(&db, Layout::Iron, 400, 0);
    let bytes = std::fs::read(&db).unwrap();
    assert!(bytes.len() > 16 * 4096, "the test needs many pages");
    let mut kept_some = false;
    for cut in [
        8,
        16,
        100,
        4096,
        bytes.len() / 3,
        bytes.len() / 2,
        bytes.len() - 4096,
        bytes.len() - 1,
    ] {
        let path = tmp.path().join(format!("cut_{cut}.db3"));
        std::fs::write(&path, &bytes[..cut]).unwrap();
        match BagReader::open(&path) {
            Ok(reader) => {
                // Every message kept is one that was written, unchanged.
                for m in read_all(&reader) {
                    assert!(written.contains(&m), "cut {cut}: invented {m:?}");
                }
                kept_some |= reader.message_count() > 0;
                if reader.message_count() < written.len() {
                    let d = reader.damage();
                    assert!(!d.is_empty(), "cut {cut}: lost messages without damage");
                    assert!(d.iter().all(|d| d.file == path));
                    assert!(d.iter().any(|d| d.stopped), "cut {cut}: {d:?}");
                }
            }
            Err(err) => {
                damage_naming(err, &path);
            }
        }
    }
    assert!(kept_some, "no truncation kept any message");
}

#[test]
fn a_damaged_file_of_a_split_bag_keeps_the_others() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    std::fs::create_dir(&dir).unwrap();
    let good = write_db3(&dir.join("bag_0.db3"), Layout::Humble, 10, 0);
    std::fs::write(dir.join("bag_1.db3"), b"garbage").unwrap();
    std::fs::write(
        dir.join("metadata.yaml"),
        metadata_yaml(8, &["bag_0.db3", "bag_1.db3"], ""),
    )
    .unwrap();
    let reader = BagReader::open(&dir).unwrap();
    assert_eq!(read_all(&reader), good);
    assert_eq!(reader.damage().len(), 1);
    assert_eq!(reader.damage()[0].file, dir.join("bag_1.db3"));
    assert!(reader.check().is_err());
    let info = bag_info(&dir).unwrap().to_string();
    assert!(info.contains("bag_1.db3: sqlite3 storage: not an SQLite 3 database"));
}

#[test]
fn rows_with_unknown_topics_or_bad_payloads_are_skipped_and_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    std::fs::create_dir(&dir).unwrap();
    let db = dir.join("bag_0.db3");
    let written = write_db3(&db, Layout::Humble, 5, 0);
    let conn = Connection::open(&db).unwrap();
    conn.execute(
        "INSERT INTO messages (topic_id, timestamp, data) VALUES (42, 5, x'00010000')",
        [],
    )
    .unwrap();
    conn.execute(
        "INSERT INTO messages (topic_id, timestamp, data) VALUES (7, -1, x'00010000')",
        [],
    )
    .unwrap();
    drop(conn);
    let reader = BagReader::open(&db).unwrap();
    assert_eq!(read_all(&reader), written);
    let texts: Vec<String> = reader.damage().iter().map(|d| d.to_string()).collect();
    assert_eq!(texts.len(), 2, "{texts:?}");
    assert!(texts[0].contains("topic id 42"), "{texts:?}");
    assert!(texts[1].contains("negative timestamp"), "{texts:?}");

    // Message compression declared, but one payload is not a zstd frame.
    std::fs::write(
        dir.join("metadata.yaml"),
        metadata_yaml(8, &["bag_0.db3"], "message"),
    )
    .unwrap();
    let reader = BagReader::open(&dir).unwrap();
    assert_eq!(reader.message_count(), 0);
    assert!(reader
        .damage()
        .iter()
        .any(|d| matches!(d.kind, DamageKind::Decompress(_)) && d.file == db));
}

#[test]
fn a_corrupt_zstd_file_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    std::fs::create_dir(&dir).unwrap();
    let file = dir.join("bag_0.db3.zstd");
    std::fs::write(&file, b"\x28\xb5\x2f\xfd garbage").unwrap();
    std::fs::write(
        dir.join("metadata.yaml"),
        metadata_yaml(8, &["bag_0.db3.zstd"], "file"),
    )
    .unwrap();
    match BagReader::open(&dir) {
        Err(BagError::Damaged(d)) => {
            assert_eq!(d[0].file, file);
            assert!(matches!(d[0].kind, DamageKind::Decompress(_)));
        }
        other => panic!("expected Damaged, got {other:?}"),
    }
}
