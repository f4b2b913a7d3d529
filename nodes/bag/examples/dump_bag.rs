//! Prints what [`BagReader`] recovers from a bag as one JSON document, for the Python tests
//! that check our reader against bags written by `rosbags` and `mcap_ros2`.
//!
//! `cargo run -p agent_driver_bag --example dump_bag -- BAG [--topic T]... [--start-offset SEC] [--crc]`
//!
//! `--crc` prints each payload's length and CRC-32 (`data_len`, `data_crc32`) instead of its
//! hex bytes, for bags too large to print whole.
//!
//! Exits 0 for an intact bag and 2 when damage was found (the JSON is printed either way).

use std::collections::BTreeSet;
use std::time::Duration;

use agent_driver_bag::{BagReader, MessageFilter};
use serde_json::json;

fn main() -> anyhow::Result<std::process::ExitCode> {
    let mut args = std::env::args().skip(1);
    let mut bag = None;
    let mut topics = BTreeSet::new();
    let mut start_offset = Duration::ZERO;
    let mut crc = false;
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--topic" => topics.insert(
                args.next()
                    .ok_or_else(|| anyhow::anyhow!("--topic needs a value"))?,
            ),
            "--crc" => {
                crc = true;
                true
            }
            "--start-offset" => {
                let secs: f64 = args
                    .next()
                    .ok_or_else(|| anyhow::anyhow!("--start-offset needs a value"))?
                    .parse()?;
                start_offset = Duration::from_secs_f64(secs);
                true
            }
            _ => {
                bag = Some(arg);
                true
            }
        };
    }
    let bag = bag.ok_or_else(|| {
        anyhow::anyhow!("usage: dump_bag BAG [--topic T]... [--start-offset SEC] [--crc]")
    })?;
    let reader = BagReader::open(&bag)?;
    let mut filter = MessageFilter::new().start_offset(start_offset);
    if !topics.is_empty() {
        filter = filter.topics(topics);
    }
    let topics: Vec<_> = reader
        .topics()
        .iter()
        .map(|t| {
            json!({
                "name": t.name,
                "type": t.type_name,
                "serialization_format": t.serialization_format,
                "schema_encoding": t.schema_encoding,
                "definition": t.definition,
                "message_count": t.message_count,
                "qos_error": t.qos_error,
                "qos": t.offered_qos.iter().map(|q| json!({
                    "history": q.history.ros_name(),
                    "depth": q.depth,
                    "reliability": q.reliability.ros_name(),
                    "durability": q.durability.ros_name(),
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    let messages: Vec<_> = reader
        .messages_filtered(&filter)
        .map(|m| {
            let mut one = json!({
                "topic": &*m.topic,
                "type": &*m.type_name,
                "log_time": m.log_time,
                "publish_time": m.publish_time,
            });
            if crc {
                one["data_len"] = json!(m.data.len());
                one["data_crc32"] = json!(crc32fast::hash(&m.data));
            } else {
                one["data"] = json!(m
                    .data
                    .iter()
                    .map(|b| format!("{b:02x}"))
                    .collect::<String>());
            }
            one
        })
        .collect();
    let damage: Vec<_> = reader
        .damage()
        .iter()
        .map(|d| json!({"file": d.file, "offset": d.offset, "stopped": d.stopped, "kind": d.kind.to_string()}))
        .collect();
    println!(
        "{}",
        json!({"topics": topics, "messages": messages, "damage": damage, "files": reader.files(), "storage_id": reader.storage_id()})
    );
    Ok(if reader.damage().is_empty() {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::from(2)
    })
}
