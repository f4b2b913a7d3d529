//! `metadata.yaml` (rosbag2's `BagMetadata`), as written by rosbag2 and `rosbags`.
//!
//! Fields are declared in alphabetical order so that serialising gives the same key order as
//! `rosbags` (whose YAML dumper sorts keys); rosbag2 itself reads keys in any order. Every
//! field has a default when reading, because older versions lack some of them.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The whole `metadata.yaml` document.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BagMetadata {
    /// The single top-level key rosbag2 uses.
    pub rosbag2_bagfile_information: BagfileInformation,
}

/// A length of time in nanoseconds (`duration: {nanoseconds: N}`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct YamlDuration {
    /// Nanoseconds.
    #[serde(default)]
    pub nanoseconds: u64,
}

/// A point in time (`starting_time: {nanoseconds_since_epoch: N}`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct YamlTime {
    /// Nanoseconds since the Unix epoch.
    #[serde(default)]
    pub nanoseconds_since_epoch: u64,
}

/// rosbag2's `BagMetadata` fields.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BagfileInformation {
    /// `""` unless the writer compressed whole files or messages (we never do).
    pub compression_format: String,
    /// `""`, `FILE` or `MESSAGE`.
    pub compression_mode: String,
    /// Free key/value pairs; `null` when there are none.
    pub custom_data: Option<BTreeMap<String, String>>,
    /// log_time of the last message minus that of the first.
    pub duration: YamlDuration,
    /// Per-file summaries (version 5 and later).
    pub files: Vec<FileEntry>,
    /// Total message count.
    pub message_count: u64,
    /// The storage files, relative to the bag directory.
    pub relative_file_paths: Vec<String>,
    /// The distribution (or tool) that wrote the bag.
    pub ros_distro: String,
    /// log_time of the first message.
    pub starting_time: YamlTime,
    /// `mcap` (or `sqlite3`, which this crate does not read).
    pub storage_identifier: String,
    /// One entry per topic.
    pub topics_with_message_count: Vec<TopicWithCount>,
    /// The metadata version; decides how `offered_qos_profiles` is parsed.
    pub version: u32,
}

/// A storage file's entry in `files`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct FileEntry {
    /// Span of the file's messages.
    pub duration: YamlDuration,
    /// Messages in this file.
    pub message_count: u64,
    /// Path relative to the bag directory.
    pub path: String,
    /// First log_time in this file.
    pub starting_time: YamlTime,
}

/// A topic and how many messages it has.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TopicWithCount {
    /// Messages on this topic.
    pub message_count: u64,
    /// The topic's description.
    pub topic_metadata: TopicMetadata,
}

/// rosbag2's `TopicMetadata`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TopicMetadata {
    /// Topic name, e.g. `/chatter`.
    pub name: String,
    /// A YAML string (version <= 8) or an inline list (version >= 9); parse it with
    /// [`crate::Qos::profiles_from_value`].
    pub offered_qos_profiles: serde_yaml::Value,
    /// `cdr`.
    pub serialization_format: String,
    /// ROS type, e.g. `std_msgs/msg/String`.
    #[serde(rename = "type")]
    pub type_name: String,
    /// `RIHS01_...` type hash, or empty when unknown.
    pub type_description_hash: String,
}

impl BagMetadata {
    /// Parses `metadata.yaml` text.
    pub fn from_yaml(text: &str) -> Result<Self, String> {
        serde_yaml::from_str(text).map_err(|e| e.to_string())
    }

    /// Renders `metadata.yaml` text.
    pub fn to_yaml(&self) -> String {
        // Serialising plain structs, strings, integers and maps cannot fail.
        serde_yaml::to_string(self).unwrap_or_default()
    }
}

impl BagfileInformation {
    /// The YAML body without the top-level key: what rosbag2 stores in the MCAP `rosbag2`
    /// metadata record under `serialized_metadata`.
    pub fn to_serialized_metadata(&self) -> String {
        serde_yaml::to_string(self)
            .unwrap_or_default()
            .trim_end()
            .to_string()
    }
}
