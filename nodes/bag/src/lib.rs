//! rosbag2 bags: an MCAP writer, a reader of both rosbag2 storages (MCAP and sqlite3) that
//! survives damaged files, and `bag info`.
//!
//! A bag is a directory holding `metadata.yaml` and `<name>_0.mcap`, laid out the way
//! `ros2 bag record` (storage `mcap`, metadata version 8) and the Python `rosbags` package
//! write it: profile `ros2`, one `ros2msg` schema per message type, `cdr` channels with
//! `offered_qos_profiles` in the integer YAML form, payloads that keep their 4-byte CDR
//! encapsulation header, a `rosbag2` metadata record and a Statistics record.
//!
//! ```no_run
//! use agent_driver_bag::{BagReader, BagWriter, Qos, WriterOptions};
//!
//! # fn main() -> Result<(), agent_driver_bag::BagError> {
//! let dir = std::env::temp_dir().join("demo_bag");
//! let mut bag = BagWriter::create(&dir, WriterOptions::default())?;
//! let chatter = bag.add_topic("/chatter", "std_msgs/msg/String", "string data\n", &[Qos::default()])?;
//! // CDR of std_msgs/String "hi": encapsulation header, u32 length (with NUL), bytes.
//! let cdr = [0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0];
//! bag.write(chatter, 1_000, 1_000, &cdr)?;
//! bag.finish()?;
//!
//! let reader = BagReader::open(&dir)?;
//! for msg in reader.messages() {
//!     println!("{} {} {} bytes", msg.log_time, msg.topic, msg.data.len());
//! }
//! assert!(reader.damage().is_empty());
//! # Ok(())
//! # }
//! ```
//!
//! [`BagReader::open`] also reads sqlite3 storage: a bag directory whose `metadata.yaml`
//! says `storage_identifier: sqlite3` (metadata versions 4 to 9) with one or more `.db3`
//! files, or a bare `.db3` file, in every table layout rosbag2 has written (with or
//! without `offered_qos_profiles`, `type_description_hash`, `schema`, `metadata` and
//! `message_definitions`); zstd compression per message or per file (`.db3.zstd`) is
//! undone as `metadata.yaml` declares it. Every consumer opens bags through it, so both
//! storages work everywhere.
//!
//! The reader never panics on bad input: a truncated or corrupt file yields every message
//! that could be recovered plus a [`Damage`] entry naming the file, the byte offset where
//! reading stopped (for sqlite3, the row) and why.

mod error;
mod info;
mod metadata;
mod qos;
mod reader;
mod writer;

pub use error::{BagError, Damage, DamageKind};
pub use info::{bag_info, BagInfo, FileInfo, TopicSummary};
pub use metadata::{
    BagMetadata, BagfileInformation, FileEntry, TopicMetadata, TopicWithCount, YamlDuration,
    YamlTime,
};
pub use qos::{Durability, History, Liveliness, Qos, QosTime, Reliability};
pub use reader::{BagMessage, BagReader, MessageFilter, TopicInfo};
pub use writer::{BagWriter, ChunkCompression, TopicId, WriterOptions};

/// The metadata version this crate writes (`rosbag2_bagfile_information.version`).
///
/// Version 8 is the newest one whose `offered_qos_profiles` use integer enums, which every
/// rosbag2 release since Humble parses; see the crate docs.
pub const METADATA_VERSION: u32 = 8;
