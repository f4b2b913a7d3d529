//! Writing rosbag2 bag directories.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use agent_driver_interfaces::RosMessage;
use mcap::records::MessageHeader;

use crate::metadata::{
    BagMetadata, BagfileInformation, FileEntry, TopicMetadata, TopicWithCount, YamlDuration,
    YamlTime,
};
use crate::qos::Qos;
use crate::{BagError, METADATA_VERSION};

/// How chunks are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChunkCompression {
    /// zstd, what `ros2 bag record --storage mcap` uses by default.
    #[default]
    Zstd,
    /// lz4 frames.
    Lz4,
    /// Uncompressed chunks (what `rosbags` writes).
    None,
}

/// Options for [`BagWriter::create`].
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// A chunk is closed and flushed to the file once this many uncompressed bytes of
    /// messages went into it, so a crash loses at most that much.
    pub chunk_size: u64,
    /// Written as `ros_distro` in the metadata (rosbag2 writes the distro, `rosbags` its name).
    pub ros_distro: String,
    /// `custom_data` of the metadata.
    pub custom_data: BTreeMap<String, String>,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            compression: ChunkCompression::Zstd,
            chunk_size: 512 * 1024,
            ros_distro: "agent_driver".to_string(),
            custom_data: BTreeMap::new(),
        }
    }
}

/// Handle for a topic added to a [`BagWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TopicId(pub(crate) u16);

struct TopicState {
    name: String,
    type_name: String,
    channel_id: u16,
    qos_yaml: String,
    type_description_hash: String,
    count: u64,
}

/// Writes one rosbag2 bag directory: `metadata.yaml` and `<dirname>_0.mcap`.
///
/// Chunks are flushed to the file as they fill, so a process that dies loses at most the
/// chunk in progress and the rest stays readable by [`crate::BagReader`]. [`finish`]
/// writes the summary, the `rosbag2` metadata record and `metadata.yaml`; dropping an
/// unfinished writer finishes it too (errors are then only logged).
///
/// [`finish`]: BagWriter::finish
pub struct BagWriter {
    dir: PathBuf,
    file_name: String,
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    topics: Vec<TopicState>,
    schemas: HashMap<String, u16>,
    bytes_in_chunk: u64,
    bounds: Option<(u64, u64)>,
    options: WriterOptions,
}

impl BagWriter {
    /// Creates the bag directory (it must not exist, or be empty) and its `.mcap` file.
    pub fn create(dir: impl AsRef<Path>, options: WriterOptions) -> Result<Self, BagError> {
        let dir = dir.as_ref().to_path_buf();
        if dir.exists() {
            let mut entries = std::fs::read_dir(&dir).map_err(|e| BagError::io(&dir, e))?;
            if entries.next().is_some() {
                return Err(BagError::AlreadyExists(dir));
            }
        }
        std::fs::create_dir_all(&dir).map_err(|e| BagError::io(&dir, e))?;
        let stem = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| !n.is_empty() && n != "." && n != "..")
            .unwrap_or_else(|| "bag".to_string());
        let file_name = format!("{stem}_0.mcap");
        let path = dir.join(&file_name);
        let file = File::create(&path).map_err(|e| BagError::io(&path, e))?;
        let compression = match options.compression {
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
            ChunkCompression::None => None,
        };
        let mcap = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("agent_driver_bag/", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            // We close chunks ourselves (see `write`), so that every closed chunk is also
            // flushed to the file; the library would close them without flushing.
            .chunk_size(None)
            // Single-threaded zstd: deterministic output and no extra threads.
            .compression_threads(0)
            .create(BufWriter::new(file))?;
        Ok(BagWriter {
            dir,
            file_name,
            mcap: Some(mcap),
            topics: Vec::new(),
            schemas: HashMap::new(),
            bytes_in_chunk: 0,
            bounds: None,
            options,
        })
    }

    /// The bag directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Adds a topic. `definition` is the `ros2msg` schema text: the type's `.msg` text
    /// followed by one `===...\nMSG: pkg/Type\n...` block per dependency (what
    /// `RosMessage::DEFINITION` holds). Adding the same topic and type again returns the
    /// same id; the schema is stored once per type.
    pub fn add_topic(
        &mut self,
        topic: &str,
        type_name: &str,
        definition: &str,
        offered_qos: &[Qos],
    ) -> Result<TopicId, BagError> {
        self.add_topic_with_hash(topic, type_name, definition, offered_qos, "")
    }

    /// Like [`add_topic`](Self::add_topic), also recording the type's `RIHS01_...` hash
    /// (channel metadata `topic_type_hash`, `type_description_hash` in metadata.yaml).
    pub fn add_topic_with_hash(
        &mut self,
        topic: &str,
        type_name: &str,
        definition: &str,
        offered_qos: &[Qos],
        type_description_hash: &str,
    ) -> Result<TopicId, BagError> {
        validate_type_name(type_name)?;
        if !topic.starts_with('/') || topic.len() < 2 || topic.contains(char::is_whitespace) {
            return Err(BagError::InvalidTopicName(topic.to_string()));
        }
        if let Some(existing) = self.topics.iter().find(|t| t.name == topic) {
            if existing.type_name != type_name {
                return Err(BagError::TopicTypeConflict {
                    topic: topic.to_string(),
                    existing: existing.type_name.clone(),
                    requested: type_name.to_string(),
                });
            }
            return Ok(TopicId(existing.channel_id));
        }
        let schema_id = match self.schemas.get(type_name) {
            Some(id) => *id,
            None => {
                let id =
                    self.mcap_mut()?
                        .add_schema(type_name, "ros2msg", definition.as_bytes())?;
                self.schemas.insert(type_name.to_string(), id);
                id
            }
        };
        let qos_yaml = Qos::profiles_to_yaml_v8(offered_qos);
        let mut metadata = BTreeMap::new();
        metadata.insert("offered_qos_profiles".to_string(), qos_yaml.clone());
        if !type_description_hash.is_empty() {
            metadata.insert(
                "topic_type_hash".to_string(),
                type_description_hash.to_string(),
            );
        }
        let mcap = self.mcap_mut()?;
        let channel_id = mcap.add_channel(schema_id, topic, "cdr", &metadata)?;
        self.topics.push(TopicState {
            name: topic.to_string(),
            type_name: type_name.to_string(),
            channel_id,
            qos_yaml,
            type_description_hash: type_description_hash.to_string(),
            count: 0,
        });
        Ok(TopicId(channel_id))
    }

    /// Adds a topic of a generated message type, taking its type name and schema text from
    /// the type itself.
    ///
    /// ```no_run
    /// use agent_driver_bag::{BagWriter, Qos, WriterOptions};
    /// use agent_driver_interfaces::std_msgs::msg::String as StringMsg;
    ///
    /// # fn main() -> Result<(), agent_driver_bag::BagError> {
    /// let dir = std::env::temp_dir().join("typed_bag");
    /// let mut bag = BagWriter::create(&dir, WriterOptions::default())?;
    /// let chatter = bag.add_typed_topic::<StringMsg>("/chatter", &[Qos::default()])?;
    /// bag.write_message(chatter, 1_000, 1_000, &StringMsg { data: "hi".into() })?;
    /// bag.finish()?;
    /// # Ok(())
    /// # }
    /// ```
    pub fn add_typed_topic<T: RosMessage>(
        &mut self,
        topic: &str,
        offered_qos: &[Qos],
    ) -> Result<TopicId, BagError> {
        self.add_topic(topic, T::TYPE_NAME, T::DEFINITION, offered_qos)
    }

    /// Serialises `msg` to CDR (with its encapsulation header) and writes it; the topic must
    /// have been added with type `T`.
    pub fn write_message<T: RosMessage>(
        &mut self,
        topic: TopicId,
        log_time: u64,
        publish_time: u64,
        msg: &T,
    ) -> Result<(), BagError> {
        let state = self
            .topics
            .iter()
            .find(|t| t.channel_id == topic.0)
            .ok_or(BagError::UnknownTopic(topic.0))?;
        if state.type_name != T::TYPE_NAME {
            return Err(BagError::TypeMismatch {
                topic: state.name.clone(),
                expected: state.type_name.clone(),
                actual: T::TYPE_NAME.to_string(),
            });
        }
        let cdr = agent_driver_interfaces::to_cdr(msg).map_err(|e| BagError::Serialize {
            type_name: T::TYPE_NAME.to_string(),
            reason: e.to_string(),
        })?;
        self.write(topic, log_time, publish_time, &cdr)
    }

    /// The id of a topic added earlier.
    pub fn topic_id(&self, topic: &str) -> Option<TopicId> {
        self.topics
            .iter()
            .find(|t| t.name == topic)
            .map(|t| TopicId(t.channel_id))
    }

    /// Writes one message. `cdr` is the serialized message **including** its 4-byte
    /// encapsulation header; times are nanoseconds since the epoch (`log_time` is when it
    /// was received and drives playback, `publish_time` when it was sent).
    pub fn write(
        &mut self,
        topic: TopicId,
        log_time: u64,
        publish_time: u64,
        cdr: &[u8],
    ) -> Result<(), BagError> {
        let index = self
            .topics
            .iter()
            .position(|t| t.channel_id == topic.0)
            .ok_or(BagError::UnknownTopic(topic.0))?;
        if !has_encapsulation_header(cdr) {
            return Err(BagError::MissingEncapsulationHeader {
                topic: self.topics[index].name.clone(),
                len: cdr.len(),
                head: cdr.iter().take(4).copied().collect(),
            });
        }
        let sequence = self.topics[index].count as u32;
        let header = MessageHeader {
            channel_id: topic.0,
            sequence,
            log_time,
            publish_time,
        };
        self.mcap_mut()?.write_to_known_channel(&header, cdr)?;
        self.topics[index].count += 1;
        self.bounds = Some(match self.bounds {
            None => (log_time, log_time),
            Some((lo, hi)) => (lo.min(log_time), hi.max(log_time)),
        });
        // Opcode, record length, channel id, sequence, two times.
        self.bytes_in_chunk += cdr.len() as u64 + 31;
        if self.bytes_in_chunk >= self.options.chunk_size {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the current chunk and pushes everything written so far to the file.
    pub fn flush(&mut self) -> Result<(), BagError> {
        self.mcap_mut()?.flush()?;
        self.bytes_in_chunk = 0;
        Ok(())
    }

    /// Messages written so far, over all topics.
    pub fn message_count(&self) -> u64 {
        self.topics.iter().map(|t| t.count).sum()
    }

    /// Finishes the bag: closes the last chunk, writes the `rosbag2` metadata record, the
    /// summary section (with Statistics) and `metadata.yaml`. Returns the metadata written.
    pub fn finish(mut self) -> Result<BagMetadata, BagError> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<BagMetadata, BagError> {
        let metadata = self.metadata();
        let mut mcap = self.mcap.take().ok_or_else(|| {
            BagError::io(
                &self.dir,
                std::io::Error::other("bag writer already finished"),
            )
        })?;
        let mut record = BTreeMap::new();
        record.insert(
            "serialized_metadata".to_string(),
            metadata
                .rosbag2_bagfile_information
                .to_serialized_metadata(),
        );
        mcap.write_metadata(&mcap::records::Metadata {
            name: "rosbag2".to_string(),
            metadata: record,
        })?;
        mcap.finish()?;
        let path = self.dir.join(&self.file_name);
        let mut inner = mcap.into_inner();
        inner.flush().map_err(|e| BagError::io(&path, e))?;
        let file = inner
            .into_inner()
            .map_err(|e| BagError::io(&path, e.into_error()))?;
        file.sync_all().map_err(|e| BagError::io(&path, e))?;

        // Write then rename, so a reader never sees half a metadata.yaml.
        let yaml_path = self.dir.join("metadata.yaml");
        let tmp = self.dir.join("metadata.yaml.tmp");
        std::fs::write(&tmp, metadata.to_yaml()).map_err(|e| BagError::io(&tmp, e))?;
        std::fs::rename(&tmp, &yaml_path).map_err(|e| BagError::io(&yaml_path, e))?;
        Ok(metadata)
    }

    fn metadata(&self) -> BagMetadata {
        let (start, end) = self.bounds.unwrap_or((0, 0));
        let duration = YamlDuration {
            nanoseconds: end - start,
        };
        let starting_time = YamlTime {
            nanoseconds_since_epoch: start,
        };
        let message_count = self.message_count();
        BagMetadata {
            rosbag2_bagfile_information: BagfileInformation {
                compression_format: String::new(),
                compression_mode: String::new(),
                custom_data: if self.options.custom_data.is_empty() {
                    None
                } else {
                    Some(self.options.custom_data.clone())
                },
                duration,
                files: vec![FileEntry {
                    duration,
                    message_count,
                    path: self.file_name.clone(),
                    starting_time,
                }],
                message_count,
                relative_file_paths: vec![self.file_name.clone()],
                ros_distro: self.options.ros_distro.clone(),
                starting_time,
                storage_identifier: "mcap".to_string(),
                topics_with_message_count: self
                    .topics
                    .iter()
                    .map(|t| TopicWithCount {
                        message_count: t.count,
                        topic_metadata: TopicMetadata {
                            name: t.name.clone(),
                            offered_qos_profiles: serde_yaml::Value::String(t.qos_yaml.clone()),
                            serialization_format: "cdr".to_string(),
                            type_name: t.type_name.clone(),
                            type_description_hash: t.type_description_hash.clone(),
                        },
                    })
                    .collect(),
                version: METADATA_VERSION,
            },
        }
    }

    fn mcap_mut(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>, BagError> {
        let dir = &self.dir;
        self.mcap
            .as_mut()
            .ok_or_else(|| BagError::io(dir, std::io::Error::other("bag writer already finished")))
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.mcap.is_some() {
            if let Err(e) = self.finish_inner() {
                tracing::warn!(bag = %self.dir.display(), error = %e, "finishing bag on drop failed");
            }
        }
    }
}

/// `pkg/msg/Type` (also `srv` and `action`, which rosbag2 records for service events).
fn validate_type_name(type_name: &str) -> Result<(), BagError> {
    let parts: Vec<&str> = type_name.split('/').collect();
    let ok = parts.len() == 3
        && matches!(parts[1], "msg" | "srv" | "action")
        && [parts[0], parts[2]].iter().all(|p| {
            !p.is_empty()
                && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                && !p.starts_with(|c: char| c.is_ascii_digit())
        });
    if ok {
        Ok(())
    } else {
        Err(BagError::InvalidTypeName(type_name.to_string()))
    }
}

/// A CDR payload starts with `00 0N` (the representation id: plain, parameter-list or
/// XCDR2 in either byte order) and two option bytes.
pub(crate) fn has_encapsulation_header(cdr: &[u8]) -> bool {
    cdr.len() >= 4 && cdr[0] == 0 && cdr[1] <= 0x0b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_are_checked() {
        assert!(validate_type_name("std_msgs/msg/String").is_ok());
        assert!(validate_type_name("std_srvs/srv/SetBool_Event").is_ok());
        assert!(validate_type_name("std_msgs/String").is_err());
        assert!(validate_type_name("std_msgs::msg::String").is_err());
        assert!(validate_type_name("/msg/String").is_err());
    }

    #[test]
    fn payload_without_header_is_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = BagWriter::create(dir.path().join("b"), WriterOptions::default()).unwrap();
        let t = w
            .add_topic("/x", "std_msgs/msg/String", "string data\n", &[])
            .unwrap();
        let err = w.write(t, 1, 1, &[3, 0, 0, 0, b'h', b'i', 0]).unwrap_err();
        assert!(matches!(err, BagError::MissingEncapsulationHeader { .. }));
        assert!(w.write(t, 1, 1, &[0, 1]).is_err());
        assert!(w.write(TopicId(77), 1, 1, &[0, 1, 0, 0]).is_err());
    }

    #[test]
    fn refuses_to_overwrite_and_rejects_type_conflicts() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("junk"), b"x").unwrap();
        assert!(matches!(
            BagWriter::create(dir.path(), WriterOptions::default()),
            Err(BagError::AlreadyExists(_))
        ));
        let mut w = BagWriter::create(dir.path().join("b"), WriterOptions::default()).unwrap();
        let a = w
            .add_topic("/x", "std_msgs/msg/String", "string data\n", &[])
            .unwrap();
        let again = w
            .add_topic("/x", "std_msgs/msg/String", "string data\n", &[])
            .unwrap();
        assert_eq!(a, again);
        assert!(matches!(
            w.add_topic("/x", "std_msgs/msg/Empty", "", &[]),
            Err(BagError::TopicTypeConflict { .. })
        ));
        assert!(matches!(
            w.add_topic("x", "std_msgs/msg/Empty", "", &[]),
            Err(BagError::InvalidTopicName(_))
        ));
    }
}
