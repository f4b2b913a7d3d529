//! `bag_recorder`: records ROS 2 topics into a rosbag2 bag directory (MCAP), keeping every
//! message byte for byte as it arrived.
//!
//! * Topics: the ones named (`--topics`), or every discovered topic whose type this
//!   project knows (`--all`; the type's `ros2msg` schema must be written into the bag).
//!   A topic is subscribed as soon as a publisher of it is discovered, with a QoS that
//!   matches the publisher's (reliable if it offers reliable, transient local if it is
//!   latched), and the discovered offer is what `offered_qos_profiles` records.
//! * Each message's log and publish time are its receive time (ns since the epoch).
//! * Chunks are flushed as they fill and at least every `--flush-interval`, so a
//!   SIGKILL loses at most that much and the file stays readable by
//!   [`agent_driver_bag::BagReader`]; SIGINT / SIGTERM, `--stop-after-messages` and
//!   `--max-duration` finish the bag (summary, `metadata.yaml`).
//!
//! This library holds what needs no DDS: topic selection ([`TopicSelector`]), the QoS
//! recorded for a discovered offer ([`recorded_qos`]) and the writing side with its stop
//! rules ([`Recording`]), and [`padding`]: RTPS pads payloads to 4 bytes without saying so
//! through RustDDS, so the recorder drops trailing zeros that lie past the message's end
//! by its schema, and stores the bytes exactly as the sender serialized them. The DDS side
//! is in `main.rs`.

#![warn(missing_docs)]

use agent_driver_interfaces::topics;
use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use agent_driver_bag::{
    BagError, BagMetadata, BagWriter, Durability, History, Qos, Reliability, TopicId, WriterOptions,
};

pub mod cli;
pub mod padding;

use padding::Schema;

/// Which topics to record.
#[derive(Debug, Clone, Default)]
pub struct TopicSelector {
    /// Record every discovered topic with a known type.
    pub all: bool,
    /// Topics named explicitly (recorded even with `all` false).
    pub topics: BTreeSet<String>,
    /// Never these.
    pub exclude: BTreeSet<String>,
}

/// Topics `--all` leaves out unless named: ROS's own plumbing.
const PLUMBING: &[&str] = &[
    topics::ROSOUT,
    topics::PARAMETER_EVENTS,
    topics::ROS_DISCOVERY_INFO,
];

impl TopicSelector {
    /// Whether `topic` should be recorded.
    pub fn wants(&self, topic: &str) -> bool {
        if self.exclude.contains(topic) {
            return false;
        }
        self.topics.contains(topic) || (self.all && !PLUMBING.contains(&topic))
    }
}

/// The QoS written into the bag for a publisher that offers `reliable` / `transient_local`
/// (what discovery tells; history and depth are not announced, so they are recorded as
/// `unknown` / 0, as `ros2 bag record` does).
pub fn recorded_qos(reliable: bool, transient_local: bool) -> Qos {
    Qos {
        history: History::Unknown,
        depth: 0,
        reliability: if reliable {
            Reliability::Reliable
        } else {
            Reliability::BestEffort
        },
        durability: if transient_local {
            Durability::TransientLocal
        } else {
            Durability::Volatile
        },
        ..Qos::default()
    }
}

/// When a recording stops by itself.
#[derive(Debug, Clone, Copy, Default)]
pub struct StopRules {
    /// After this many messages in all.
    pub max_messages: Option<u64>,
    /// This long after the recording started.
    pub max_duration: Option<Duration>,
}

/// Errors of the writing side.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The bag layer failed.
    #[error(transparent)]
    Bag(#[from] BagError),
    /// A message arrived on a topic that was never added.
    #[error("topic index {0} was never added")]
    UnknownTopic(usize),
}

/// An open recording: topics added as they are subscribed, messages written as they
/// arrive, periodic flushes, stop rules.
pub struct Recording {
    writer: BagWriter,
    topics: Vec<(String, TopicId, Option<Schema>)>,
    by_name: HashMap<String, usize>,
    rules: StopRules,
    started: Instant,
    flush_interval: Duration,
    last_flush: Instant,
    dirty: bool,
}

impl Recording {
    /// Creates the bag directory `dir` (it must not exist or be empty).
    pub fn create(
        dir: &Path,
        options: WriterOptions,
        rules: StopRules,
        flush_interval: Duration,
    ) -> Result<Self, RecordError> {
        let writer = BagWriter::create(dir, options)?;
        let now = Instant::now();
        Ok(Recording {
            writer,
            topics: Vec::new(),
            by_name: HashMap::new(),
            rules,
            started: now,
            flush_interval,
            last_flush: now,
            dirty: false,
        })
    }

    /// The bag directory.
    pub fn path(&self) -> PathBuf {
        self.writer.path().to_path_buf()
    }

    /// Adds a topic (or returns the index it already has).
    pub fn add_topic(
        &mut self,
        topic: &str,
        type_name: &str,
        definition: &str,
        offered: &[Qos],
    ) -> Result<usize, RecordError> {
        if let Some(i) = self.by_name.get(topic) {
            return Ok(*i);
        }
        let id = self
            .writer
            .add_topic(topic, type_name, definition, offered)?;
        let schema = match Schema::parse(type_name, definition) {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!("{topic}: {e}; payloads are stored with any RTPS padding");
                None
            }
        };
        self.topics.push((topic.to_string(), id, schema));
        self.by_name
            .insert(topic.to_string(), self.topics.len() - 1);
        // The channel record goes to the file with the next chunk; flush now so a crash
        // before the first message still leaves the topic in the file.
        self.writer.flush()?;
        Ok(self.topics.len() - 1)
    }

    /// Writes one received message (`cdr` with its encapsulation header) at receive time
    /// `receive_ns`, without the RTPS padding (see [`padding`]), flushing when the flush
    /// interval has passed. Returns true when a stop rule is now met.
    pub fn write(
        &mut self,
        topic: usize,
        receive_ns: u64,
        cdr: &[u8],
    ) -> Result<bool, RecordError> {
        let (_, id, schema) = self
            .topics
            .get(topic)
            .ok_or(RecordError::UnknownTopic(topic))?;
        let bytes = match schema {
            Some(s) => s.strip_padding(cdr),
            None => cdr,
        };
        self.writer.write(*id, receive_ns, receive_ns, bytes)?;
        self.dirty = true;
        self.tick()?;
        Ok(self
            .rules
            .max_messages
            .is_some_and(|n| self.writer.message_count() >= n))
    }

    /// Flushes when data is pending and the interval passed. Returns true when the
    /// duration stop rule is met.
    pub fn tick(&mut self) -> Result<bool, RecordError> {
        if self.dirty && self.last_flush.elapsed() >= self.flush_interval {
            self.writer.flush()?;
            self.dirty = false;
            self.last_flush = Instant::now();
        }
        Ok(self
            .rules
            .max_duration
            .is_some_and(|d| self.started.elapsed() >= d))
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.writer.message_count()
    }

    /// Topics added so far.
    pub fn topic_count(&self) -> usize {
        self.topics.len()
    }

    /// Finishes the bag (summary, `metadata.yaml`).
    pub fn finish(self) -> Result<BagMetadata, RecordError> {
        Ok(self.writer.finish()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent_driver_bag::{BagReader, DamageKind};

    const DEF: &str = "string data\n";

    fn cdr(text: &str) -> Vec<u8> {
        let mut v = vec![0, 1, 0, 0];
        v.extend_from_slice(&((text.len() + 1) as u32).to_le_bytes());
        v.extend_from_slice(text.as_bytes());
        v.push(0);
        v
    }

    #[test]
    fn selector_rules() {
        let s = TopicSelector {
            all: true,
            topics: ["/rosout".to_string()].into(),
            exclude: ["/b".to_string()].into(),
        };
        assert!(s.wants("/a"));
        assert!(!s.wants("/b"));
        assert!(s.wants("/rosout"));
        assert!(!s.wants("/parameter_events"));
        let s = TopicSelector {
            topics: ["/a".to_string()].into(),
            ..TopicSelector::default()
        };
        assert!(s.wants("/a"));
        assert!(!s.wants("/c"));
    }

    #[test]
    fn recorded_qos_is_what_discovery_tells() {
        let q = recorded_qos(false, true);
        assert_eq!(q.reliability, Reliability::BestEffort);
        assert_eq!(q.durability, Durability::TransientLocal);
        assert_eq!(q.history, History::Unknown);
        let q = recorded_qos(true, false);
        assert_eq!(q.reliability, Reliability::Reliable);
        assert_eq!(q.durability, Durability::Volatile);
    }

    #[test]
    fn stops_after_n_messages_and_keeps_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let bag = dir.path().join("rec");
        let rules = StopRules {
            max_messages: Some(3),
            max_duration: None,
        };
        let mut r =
            Recording::create(&bag, WriterOptions::default(), rules, Duration::ZERO).unwrap();
        let a = r
            .add_topic(
                "/a",
                "std_msgs/msg/String",
                DEF,
                &[recorded_qos(true, false)],
            )
            .unwrap();
        let b = r
            .add_topic(
                "/b",
                "std_msgs/msg/String",
                DEF,
                &[recorded_qos(false, true)],
            )
            .unwrap();
        assert_eq!(
            r.add_topic("/a", "std_msgs/msg/String", DEF, &[]).unwrap(),
            a
        );
        // "one" is 12 bytes, already aligned; "twos" (13) arrives with 3 padding bytes.
        assert!(!r.write(a, 10, &cdr("one")).unwrap());
        let mut padded = cdr("twos");
        padded.extend_from_slice(&[0, 0, 0]);
        assert_eq!(padded.len() % 4, 0);
        assert!(!r.write(b, 11, &padded).unwrap());
        assert!(r.write(a, 12, &cdr("three")).unwrap());
        assert!(matches!(
            r.write(7, 13, &cdr("x")),
            Err(RecordError::UnknownTopic(7))
        ));
        let meta = r.finish().unwrap();
        assert_eq!(meta.rosbag2_bagfile_information.message_count, 3);
        let reader = BagReader::open_strict(&bag).unwrap();
        let got: Vec<(String, u64, Vec<u8>)> = reader
            .messages()
            .map(|m| (m.topic.to_string(), m.log_time, m.data.clone()))
            .collect();
        assert_eq!(
            got,
            [
                ("/a".to_string(), 10, cdr("one")),
                ("/b".to_string(), 11, cdr("twos")),
                ("/a".to_string(), 12, cdr("three")),
            ]
        );
        let b = reader.topic("/b").unwrap();
        assert_eq!(b.offered_qos, [recorded_qos(false, true)]);
    }

    #[test]
    fn unfinished_recording_is_readable_up_to_the_last_flush() {
        let dir = tempfile::tempdir().unwrap();
        let bag = dir.path().join("crash");
        let mut r = Recording::create(
            &bag,
            WriterOptions::default(),
            StopRules::default(),
            Duration::ZERO,
        )
        .unwrap();
        let a = r.add_topic("/a", "std_msgs/msg/String", DEF, &[]).unwrap();
        for i in 0..20u64 {
            r.write(a, i, &cdr(&format!("m{i}"))).unwrap();
        }
        // Simulate a SIGKILL: the writer never finishes (no Drop either).
        let path = r.path();
        std::mem::forget(r);
        let reader = BagReader::open(&path).unwrap();
        assert_eq!(reader.message_count(), 20);
        assert!(reader
            .damage()
            .iter()
            .all(|d| d.kind == DamageKind::MissingFooter));
        assert!(!reader.damage().is_empty());
        let last = reader.messages().last().unwrap();
        assert_eq!(last.data, cdr("m19"));
    }

    #[test]
    fn duration_rule_fires() {
        let dir = tempfile::tempdir().unwrap();
        let rules = StopRules {
            max_messages: None,
            max_duration: Some(Duration::from_millis(20)),
        };
        let mut r = Recording::create(
            &dir.path().join("d"),
            WriterOptions::default(),
            rules,
            Duration::from_secs(1),
        )
        .unwrap();
        assert!(!r.tick().unwrap());
        std::thread::sleep(Duration::from_millis(30));
        assert!(r.tick().unwrap());
        assert_eq!(
            r.finish()
                .unwrap()
                .rosbag2_bagfile_information
                .message_count,
            0
        );
    }
}
