//! Writer -> reader round trips, and the reader's behaviour on damaged files.
//!
//! Interop with other implementations is tested from Python (`tests/bags/`); these tests pin
//! down our own guarantees: what is written comes back byte for byte, and no truncation or
//! corruption makes the reader panic or return bytes that were never written.

use std::path::Path;
use std::time::Duration;

use agent_driver_bag::{
    bag_info, BagError, BagMessage, BagReader, BagWriter, ChunkCompression, DamageKind, Durability,
    History, MessageFilter, Qos, Reliability, WriterOptions,
};

mod common;
use common::{point_cdr, string_cdr};

const T0: u64 = 1_700_000_000_000_000_000;
const STRING_DEF: &str = "string data\n";
const POINT_DEF: &str = "float64 x\nfloat64 y\nfloat64 z\n";

/// Writes `n` frames: /text every frame, /point every frame (logged slightly later), so the
/// bag has two interleaved topics. Returns what was written, in log-time order.
fn write_bag(dir: &Path, n: u64, options: WriterOptions) -> Vec<(String, u64, Vec<u8>)> {
    let mut w = BagWriter::create(dir, options).unwrap();
    let text = w
        .add_topic(
            "/text",
            "std_msgs/msg/String",
            STRING_DEF,
            &[Qos::reliable(10)],
        )
        .unwrap();
    let point = w
        .add_topic(
            "/point",
            "geometry_msgs/msg/Point",
            POINT_DEF,
            &[Qos::best_effort(5), Qos::transient_local(1)],
        )
        .unwrap();
    let mut written = Vec::new();
    for i in 0..n {
        let t = T0 + i * 100_000_000;
        let a = string_cdr(&format!(
            "message number {i} {}",
            "y".repeat(i as usize % 7)
        ));
        w.write(text, t, t - 5, &a).unwrap();
        written.push(("/text".to_string(), t, a));
        let b = point_cdr(i as f64, -(i as f64) / 2.0, 0.5);
        w.write(point, t + 10, t, &b).unwrap();
        written.push(("/point".to_string(), t + 10, b));
    }
    w.finish().unwrap();
    written
}

fn as_tuples(messages: &[BagMessage]) -> Vec<(String, u64, Vec<u8>)> {
    messages
        .iter()
        .map(|m| (m.topic.to_string(), m.log_time, m.data.clone()))
        .collect()
}

fn small_chunks(compression: ChunkCompression) -> WriterOptions {
    WriterOptions {
        compression,
        chunk_size: 300,
        ..WriterOptions::default()
    }
}

#[test]
fn round_trip_keeps_every_byte_topic_and_qos() {
    for compression in [
        ChunkCompression::Zstd,
        ChunkCompression::Lz4,
        ChunkCompression::None,
    ] {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("bag");
        let written = write_bag(&dir, 40, small_chunks(compression));
        assert!(dir.join("metadata.yaml").is_file());
        assert!(dir.join("bag_0.mcap").is_file());

        let reader = BagReader::open_strict(&dir).unwrap();
        let messages: Vec<BagMessage> = reader.messages().cloned().collect();
        assert_eq!(as_tuples(&messages), written, "{compression:?}");
        assert_eq!(messages[0].publish_time, T0 - 5);
        assert_eq!(messages[1].publish_time, T0);
        assert!(messages.iter().all(|m| m.data.starts_with(&[0, 1, 0, 0])));

        let names: Vec<&str> = reader.topics().iter().map(|t| t.name.as_str()).collect();
        assert_eq!(names, ["/point", "/text"]);
        let point = reader.topic("/point").unwrap();
        assert_eq!(point.type_name, "geometry_msgs/msg/Point");
        assert_eq!(point.serialization_format, "cdr");
        assert_eq!(point.schema_encoding, "ros2msg");
        assert_eq!(point.definition, POINT_DEF);
        assert_eq!(point.message_count, 40);
        assert_eq!(
            point.offered_qos,
            vec![Qos::best_effort(5), Qos::transient_local(1)]
        );
        assert_eq!(point.offered_qos[1].durability, Durability::TransientLocal);
        let text = reader.topic("/text").unwrap();
        assert_eq!(text.offered_qos[0].reliability, Reliability::Reliable);
        assert_eq!(text.offered_qos[0].history, History::KeepLast);
        assert_eq!(text.offered_qos[0].depth, 10);
        assert!(messages
            .iter()
            .all(|m| reader.topics()[m.topic_index].name == *m.topic));

        let meta = reader.metadata().unwrap();
        let info = &meta.rosbag2_bagfile_information;
        assert_eq!(info.version, 8);
        assert_eq!(info.message_count, 80);
        assert_eq!(info.starting_time.nanoseconds_since_epoch, T0);
        assert_eq!(info.duration.nanoseconds, 39 * 100_000_000 + 10);
        assert_eq!(info.relative_file_paths, ["bag_0.mcap"]);
        let stored = reader.storage_metadata().unwrap();
        assert_eq!(stored.version, 8);
        assert_eq!(stored.message_count, 80);
    }
}

#[test]
fn writes_bound_chunks_and_flushes_them() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    write_bag(&dir, 40, small_chunks(ChunkCompression::None));
    let bytes = std::fs::read(dir.join("bag_0.mcap")).unwrap();
    // Chunk records (opcode 0x06) are many: 80 messages of ~60 bytes in 300-byte chunks.
    let reader = BagReader::from_mcap_bytes("x.mcap", &bytes).unwrap();
    assert!(reader.damage().is_empty());
    let chunks = count_chunks(&bytes);
    assert!(chunks >= 10, "expected many chunks, got {chunks}");
}

/// Counts top-level chunk records by walking the record framing.
fn count_chunks(bytes: &[u8]) -> usize {
    let mut pos = 8;
    let mut n = 0;
    while pos + 9 <= bytes.len() {
        let op = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if op == 0x06 {
            n += 1;
        }
        if op == 0x02 {
            break;
        }
        pos += 9 + len;
    }
    n
}

#[test]
fn a_writer_that_dies_loses_at_most_the_open_chunk() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    let mut w = BagWriter::create(&dir, small_chunks(ChunkCompression::Zstd)).unwrap();
    let text = w
        .add_topic("/text", "std_msgs/msg/String", STRING_DEF, &[])
        .unwrap();
    let mut written = Vec::new();
    for i in 0..50u64 {
        let data = string_cdr(&format!("m{i}"));
        w.write(text, T0 + i, T0 + i, &data).unwrap();
        written.push(data);
    }
    // Simulate a crash: nothing after this point reaches the file, no summary, no yaml.
    std::mem::forget(w);

    assert!(!dir.join("metadata.yaml").exists());
    let reader = BagReader::open(&dir).unwrap();
    let got: Vec<Vec<u8>> = reader.messages().map(|m| m.data.clone()).collect();
    // ~23 bytes per message record + payload 11 bytes; a 300-byte chunk holds < 10 of them.
    assert!(got.len() >= 40, "recovered only {}", got.len());
    assert_eq!(got[..], written[..got.len()]);
    let last = reader.damage().last().unwrap();
    assert!(last.stopped);
    assert!(matches!(
        last.kind,
        DamageKind::Truncated { .. } | DamageKind::MissingFooter | DamageKind::BadChunk(_)
    ));
    assert!(reader.check().is_err());
}

#[test]
fn truncation_at_every_offset_never_panics_and_keeps_a_prefix() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    let written = write_bag(&dir, 8, small_chunks(ChunkCompression::Zstd));
    let bytes = std::fs::read(dir.join("bag_0.mcap")).unwrap();
    let mut previous = 0;
    for cut in 0..bytes.len() {
        match BagReader::from_mcap_bytes("cut.mcap", &bytes[..cut]) {
            Ok(reader) => {
                let damage = reader.damage();
                assert!(!damage.is_empty(), "cut at {cut} reported no damage");
                assert!(damage.iter().all(|d| d.offset <= cut as u64));
                assert!(damage.last().unwrap().stopped);
                let got = as_tuples(&reader.messages().cloned().collect::<Vec<_>>());
                assert_eq!(got[..], written[..got.len()], "cut at {cut}");
                assert!(
                    got.len() >= previous,
                    "fewer messages with more bytes at {cut}"
                );
                previous = got.len();
            }
            // Too short to hold the magic: nothing is MCAP, which is an error.
            Err(BagError::Damaged(d)) => {
                assert!(cut < 8, "cut at {cut} gave {d:?}");
                assert!(matches!(d[0].kind, DamageKind::Truncated { .. }));
            }
            Err(e) => panic!("cut at {cut}: unexpected error {e}"),
        }
    }
    assert_eq!(
        previous,
        written.len(),
        "a cut just before the end keeps all messages"
    );
}

#[test]
fn every_corrupted_byte_is_noticed_and_never_invents_data() {
    // Every byte of an uncompressed bag, and a stride through a zstd one (decompressing
    // thousands of variants is slow in debug builds).
    for (compression, stride) in [(ChunkCompression::None, 1), (ChunkCompression::Zstd, 7)] {
        corrupt_each_byte(compression, stride);
    }
}

fn corrupt_each_byte(compression: ChunkCompression, stride: usize) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    let written = write_bag(&dir, 3, small_chunks(compression));
    let bytes = std::fs::read(dir.join("bag_0.mcap")).unwrap();
    for i in (0..bytes.len()).step_by(stride) {
        for flip in [0x01u8, 0xff] {
            let mut bad = bytes.clone();
            bad[i] ^= flip;
            match BagReader::from_mcap_bytes("bad.mcap", &bad) {
                Ok(reader) => {
                    assert!(
                        !reader.damage().is_empty(),
                        "flipping byte {i} with {flip:#x} went unnoticed"
                    );
                    for m in reader.messages() {
                        let t = (m.topic.to_string(), m.log_time, m.data.clone());
                        assert!(written.contains(&t), "byte {i}: invented message {t:?}");
                    }
                }
                Err(BagError::Damaged(d)) => assert_eq!(d[0].kind, DamageKind::BadMagic),
                Err(e) => panic!("byte {i}: unexpected error {e}"),
            }
        }
    }
}

#[test]
fn garbage_and_foreign_files_are_errors_not_panics() {
    let tmp = tempfile::tempdir().unwrap();
    let junk = tmp.path().join("junk.mcap");
    std::fs::write(&junk, b"this is not an mcap file at all").unwrap();
    assert!(matches!(BagReader::open(&junk), Err(BagError::Damaged(_))));
    assert!(matches!(
        BagReader::open(tmp.path().join("missing")),
        Err(BagError::NotFound(_))
    ));
    let empty_dir = tmp.path().join("empty");
    std::fs::create_dir(&empty_dir).unwrap();
    assert!(matches!(
        BagReader::open(&empty_dir),
        Err(BagError::NotABag(_))
    ));
    let db3 = tmp.path().join("old.db3");
    // Only the SQLite header: an sqlite3 file, but no database in it.
    std::fs::write(&db3, b"SQLite format 3\0").unwrap();
    match BagReader::open(&db3) {
        Err(BagError::Damaged(d)) => assert!(matches!(d[0].kind, DamageKind::Database(_))),
        other => panic!("expected Damaged, got {other:?}"),
    }
    // Magic followed by random bytes.
    let mut noise = b"\x89MCAP0\r\n".to_vec();
    let mut x: u32 = 12345;
    for _ in 0..4096 {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
        noise.push((x >> 16) as u8);
    }
    let reader = BagReader::from_mcap_bytes("noise.mcap", &noise).unwrap();
    assert_eq!(reader.message_count(), 0);
    assert!(reader.damage()[0].stopped);
}

#[test]
fn bad_metadata_yaml_falls_back_to_the_mcap_files() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    let written = write_bag(&dir, 3, WriterOptions::default());
    std::fs::write(
        dir.join("metadata.yaml"),
        "rosbag2_bagfile_information: [oops",
    )
    .unwrap();
    let reader = BagReader::open(&dir).unwrap();
    assert_eq!(
        as_tuples(&reader.messages().cloned().collect::<Vec<_>>()),
        written
    );
    assert!(matches!(
        reader.damage()[0].kind,
        DamageKind::BadMetadataYaml(_)
    ));
    assert!(!reader.damage()[0].stopped);
}

#[test]
fn empty_bags_are_valid() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("empty");
    let meta = BagWriter::create(&dir, WriterOptions::default())
        .unwrap()
        .finish()
        .unwrap();
    assert_eq!(meta.rosbag2_bagfile_information.message_count, 0);
    let reader = BagReader::open_strict(&dir).unwrap();
    assert_eq!(reader.message_count(), 0);
    assert!(reader.topics().is_empty());
    assert_eq!(reader.start_time(), None);
    let info = bag_info(&dir).unwrap();
    assert_eq!(info.duration_ns, 0);
    assert!(info.to_string().contains("Messages:          0"));

    // A topic without messages still shows up, with its QoS.
    let dir = tmp.path().join("quiet");
    let mut w = BagWriter::create(&dir, WriterOptions::default()).unwrap();
    w.add_topic(
        "/quiet",
        "std_msgs/msg/String",
        STRING_DEF,
        &[Qos::transient_local(1)],
    )
    .unwrap();
    w.finish().unwrap();
    let reader = BagReader::open_strict(&dir).unwrap();
    assert_eq!(reader.topics().len(), 1);
    assert_eq!(reader.topics()[0].message_count, 0);
    assert_eq!(
        reader.topics()[0].offered_qos,
        vec![Qos::transient_local(1)]
    );
}

#[test]
fn dropping_an_unfinished_writer_still_finishes_the_bag() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    {
        let mut w = BagWriter::create(&dir, WriterOptions::default()).unwrap();
        let t = w
            .add_topic("/text", "std_msgs/msg/String", STRING_DEF, &[])
            .unwrap();
        w.write(t, T0, T0, &string_cdr("bye")).unwrap();
    }
    let reader = BagReader::open_strict(&dir).unwrap();
    assert_eq!(reader.message_count(), 1);
    assert!(dir.join("metadata.yaml").is_file());
}

#[test]
fn messages_come_in_log_time_order_and_filters_apply() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    let mut w = BagWriter::create(&dir, WriterOptions::default()).unwrap();
    let a = w
        .add_topic("/a", "std_msgs/msg/String", STRING_DEF, &[])
        .unwrap();
    let b = w
        .add_topic("/b", "std_msgs/msg/String", STRING_DEF, &[])
        .unwrap();
    // Written out of order, as a recorder with several subscriptions may do.
    for (id, t) in [(a, 30), (b, 10), (a, 20), (b, 40), (a, 10)] {
        w.write(id, T0 + t * 1_000_000_000, 0, &string_cdr(&t.to_string()))
            .unwrap();
    }
    w.finish().unwrap();
    let reader = BagReader::open(&dir).unwrap();
    let order: Vec<(String, u64)> = reader
        .messages()
        .map(|m| (m.topic.to_string(), (m.log_time - T0) / 1_000_000_000))
        .collect();
    // Equal times keep the order they were written in.
    assert_eq!(
        order,
        [
            ("/b".into(), 10),
            ("/a".into(), 10),
            ("/a".into(), 20),
            ("/a".into(), 30),
            ("/b".into(), 40)
        ]
    );
    let filter = MessageFilter::new()
        .topics(["/a"])
        .start_offset(Duration::from_secs(5));
    let got: Vec<u64> = reader
        .messages_filtered(&filter)
        .map(|m| (m.log_time - T0) / 1_000_000_000)
        .collect();
    assert_eq!(got, [20, 30]);
    let filter = MessageFilter::new().end_time(T0 + 20_000_000_000);
    assert_eq!(reader.messages_filtered(&filter).count(), 3);
}

#[test]
fn info_summarises_like_ros2_bag_info() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    write_bag(&dir, 10, WriterOptions::default());
    let info = bag_info(&dir).unwrap();
    assert_eq!(info.message_count, 20);
    assert_eq!(info.start_ns, Some(T0));
    assert_eq!(info.end_ns, Some(T0 + 9 * 100_000_000 + 10));
    assert_eq!(info.duration_ns, 900_000_010);
    assert_eq!(info.files.len(), 1);
    assert_eq!(
        info.size,
        std::fs::metadata(dir.join("bag_0.mcap")).unwrap().len()
    );
    assert_eq!(info.topics[0].name, "/point");
    assert_eq!(info.topics[0].count, 10);
    let text = info.to_string();
    assert!(text.contains("Files:             bag_0.mcap\n"), "{text}");
    assert!(text.contains("Duration:          0.900000010s\n"), "{text}");
    assert!(text.contains(
        "Topic information: Topic: /point | Type: geometry_msgs/msg/Point | Count: 10 | Serialization Format: cdr\n"
    ), "{text}");
    assert!(text.contains(
        "                   Topic: /text  | Type: std_msgs/msg/String     | Count: 10 | Serialization Format: cdr\n"
    ), "{text}");
    assert!(!text.contains("Damage"));
}

#[test]
fn typed_messages_round_trip_and_types_are_enforced() {
    use agent_driver_interfaces::geometry_msgs::msg::{Point, PoseStamped};
    use agent_driver_interfaces::std_msgs::msg::String as StringMsg;
    use agent_driver_interfaces::RosMessage;

    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("typed");
    let mut w = BagWriter::create(&dir, WriterOptions::default()).unwrap();
    let pose = w
        .add_typed_topic::<PoseStamped>("/pose", &[Qos::default()])
        .unwrap();
    let mut msg = PoseStamped::default();
    msg.header.frame_id = "map".into();
    msg.pose.position = Point {
        x: 1.5,
        y: -2.0,
        z: 0.25,
    };
    w.write_message(pose, T0, T0, &msg).unwrap();
    assert!(matches!(
        w.write_message(pose, T0, T0, &StringMsg::default()),
        Err(BagError::TypeMismatch { .. })
    ));
    w.finish().unwrap();

    let reader = BagReader::open_strict(&dir).unwrap();
    let topic = reader.topic("/pose").unwrap();
    assert_eq!(topic.type_name, PoseStamped::TYPE_NAME);
    assert_eq!(topic.definition, PoseStamped::DEFINITION);
    let stored = reader.messages().next().unwrap();
    assert_eq!(stored.decode::<PoseStamped>().unwrap(), msg);
    assert!(matches!(
        stored.decode::<StringMsg>(),
        Err(BagError::TypeMismatch { .. })
    ));
}
