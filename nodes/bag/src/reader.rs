//! Reading rosbag2 bags (directories, bare `.mcap` or `.db3` files) without trusting them.
//!
//! MCAP and sqlite3 storage files go into the same [`FileScan`] (schemas, channels, raw
//! messages, damage), and one assembly step turns the scans of all split files into the
//! reader's topics and its time-ordered messages, so every consumer sees both storages
//! alike. The sqlite3 side lives in `sqlite.rs`.
//!
//! The reader walks each file record by record from the start instead of trusting the
//! summary at the end, because that is exactly the part a crashed recorder never wrote.
//! Every record boundary is checked against the file length, chunks are decompressed with
//! a size cap and checked against their CRC, and the data-section and summary CRCs are
//! checked when the writer filled them in. Anything wrong becomes a [`Damage`] entry; the
//! messages from intact records are kept.

use std::collections::{BTreeSet, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use agent_driver_interfaces::RosMessage;
use mcap::records::Record;

use crate::error::{BagError, Damage, DamageKind};
use crate::metadata::{BagMetadata, BagfileInformation};
use crate::qos::Qos;

mod sqlite;

/// The MCAP magic that opens and closes every file.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Opcode byte plus the u64 record length.
const RECORD_PREFIX: usize = 9;
/// Chunks claiming more than this uncompressed are treated as corrupt rather than
/// allocated (rosbag2 chunks are around 1 MiB; a single huge message gets its own chunk).
const MAX_CHUNK_UNCOMPRESSED: u64 = 512 * 1024 * 1024;

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const METADATA: u8 = 0x0C;
    pub const DATA_END: u8 = 0x0F;
    /// The highest opcode the MCAP spec defines; 0x80 and up are private records.
    pub const LAST_DEFINED: u8 = 0x10;
}

/// One message as stored: the CDR bytes are not decoded here.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMessage {
    /// Topic name.
    pub topic: Arc<str>,
    /// ROS type of the topic, `pkg/msg/Type` (empty if the file had no schema for it).
    pub type_name: Arc<str>,
    /// Index into [`BagReader::topics`].
    pub topic_index: usize,
    /// Receive time, ns since the epoch; playback follows it.
    pub log_time: u64,
    /// Send time, ns since the epoch.
    pub publish_time: u64,
    /// Per-channel sequence number as the writer stored it.
    pub sequence: u32,
    /// The serialized message including its 4-byte CDR encapsulation header.
    pub data: Vec<u8>,
}

impl BagMessage {
    /// Decodes the payload as a generated message type, which must be the topic's type.
    pub fn decode<T: RosMessage>(&self) -> Result<T, BagError> {
        if &*self.type_name != T::TYPE_NAME {
            return Err(BagError::TypeMismatch {
                topic: self.topic.to_string(),
                expected: self.type_name.to_string(),
                actual: T::TYPE_NAME.to_string(),
            });
        }
        agent_driver_interfaces::from_cdr(&self.data).map_err(|e| BagError::Decode {
            topic: self.topic.to_string(),
            type_name: T::TYPE_NAME.to_string(),
            reason: e.to_string(),
        })
    }
}

/// A topic found in the bag.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    /// Topic name, e.g. `/chatter`.
    pub name: String,
    /// ROS type, `pkg/msg/Type`.
    pub type_name: String,
    /// Message encoding (`cdr` for rosbag2).
    pub serialization_format: String,
    /// The QoS profiles the publishers offered, parsed from either YAML form.
    pub offered_qos: Vec<Qos>,
    /// Why `offered_qos_profiles` could not be parsed, if it could not.
    pub qos_error: Option<String>,
    /// Schema encoding (`ros2msg` or `ros2idl`).
    pub schema_encoding: String,
    /// Schema text (the message definition with its dependency blocks).
    pub definition: String,
    /// `RIHS01_...` type hash if the bag records one.
    pub type_description_hash: String,
    /// Messages on this topic that could be read.
    pub message_count: u64,
}

/// Which messages to iterate (see [`BagReader::messages_filtered`]).
#[derive(Debug, Clone, Default)]
pub struct MessageFilter {
    /// Only these topics; `None` means all.
    pub topics: Option<BTreeSet<String>>,
    /// Skip messages logged earlier than this after the bag's first message.
    pub start_offset: Duration,
    /// Skip messages logged after this absolute time (ns since the epoch).
    pub end_time: Option<u64>,
}

impl MessageFilter {
    /// All messages.
    pub fn new() -> Self {
        Self::default()
    }

    /// Only the given topics.
    pub fn topics<I, S>(mut self, topics: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        self.topics = Some(topics.into_iter().map(Into::into).collect());
        self
    }

    /// Start this long after the bag's first message (like `ros2 bag play --start-offset`).
    pub fn start_offset(mut self, offset: Duration) -> Self {
        self.start_offset = offset;
        self
    }

    /// Stop after this absolute log time.
    pub fn end_time(mut self, end_time_ns: u64) -> Self {
        self.end_time = Some(end_time_ns);
        self
    }
}

/// A bag opened for reading: its topics, its messages in log-time order, and a report of
/// any damage found on the way.
///
/// All messages are loaded into memory on open; the bags this project handles are a few
/// megabytes.
#[derive(Debug, Clone)]
pub struct BagReader {
    path: PathBuf,
    files: Vec<PathBuf>,
    file_sizes: Vec<u64>,
    topics: Vec<TopicInfo>,
    messages: Vec<BagMessage>,
    damage: Vec<Damage>,
    metadata: Option<BagMetadata>,
    /// The `serialized_metadata` text, parsed on request.
    storage_metadata: Option<String>,
    /// `mcap` or `sqlite3`.
    storage_id: String,
}

impl BagReader {
    /// Opens a bag directory (with or without `metadata.yaml`), a bare `.mcap` file or a
    /// bare `.db3` file (rosbag2 sqlite3 storage).
    ///
    /// Both storages rosbag2 ships are read, split bags (several files) included, and
    /// zstd compression of whole files or of single messages as `metadata.yaml` declares
    /// it. Damage inside the files does not make this fail: check
    /// [`damage`](Self::damage) (or call [`check`](Self::check)). It fails when the path
    /// is not a bag, cannot be read, or when no file in it could be read at all.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path = path.as_ref().to_path_buf();
        let mut damage = Vec::new();
        let located = locate_files(&path, &mut damage)?;
        let files = located.files;

        let mut scans = Vec::new();
        let mut file_sizes = Vec::new();
        let mut any_readable = false;
        for file in &files {
            let bytes = match std::fs::read(file) {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound && files.len() > 1 => {
                    damage.push(Damage {
                        file: file.clone(),
                        offset: 0,
                        kind: DamageKind::MissingFile,
                        stopped: true,
                    });
                    file_sizes.push(0);
                    continue;
                }
                Err(e) => return Err(BagError::io(file, e)),
            };
            file_sizes.push(bytes.len() as u64);
            let mut scan = scan_storage_file(file, bytes);
            if located.compression == Compression::Message {
                decompress_messages(&mut scan);
            }
            any_readable |= scan.readable;
            damage.extend(scan.damage.iter().cloned());
            scans.push(scan);
        }
        let mut reader = Self::from_scans(
            path,
            files,
            file_sizes,
            scans,
            located.metadata,
            damage,
            any_readable,
        )?;
        if let Some(id) = located.storage_id {
            reader.storage_id = id;
        }
        Ok(reader)
    }

    /// Reads an MCAP file that is already in memory (`name` is used in damage reports).
    pub fn from_mcap_bytes(name: impl Into<PathBuf>, bytes: &[u8]) -> Result<Self, BagError> {
        let name = name.into();
        let scan = scan_file(&name, bytes);
        let any_mcap = scan.readable;
        let damage = scan.damage.clone();
        Self::from_scans(
            name.clone(),
            vec![name],
            vec![bytes.len() as u64],
            vec![scan],
            None,
            damage,
            any_mcap,
        )
    }

    fn from_scans(
        path: PathBuf,
        files: Vec<PathBuf>,
        file_sizes: Vec<u64>,
        scans: Vec<FileScan>,
        metadata: Option<BagMetadata>,
        mut damage: Vec<Damage>,
        any_mcap: bool,
    ) -> Result<Self, BagError> {
        if !any_mcap {
            return Err(BagError::Damaged(damage));
        }

        let storage_metadata = scans.iter().find_map(|s| s.rosbag2_metadata.clone());
        let storage_id = scans
            .iter()
            .find(|s| s.readable)
            .map_or(MCAP, |s| s.storage)
            .to_string();
        let mut reader = BagReader {
            path,
            storage_id,
            files,
            file_sizes,
            topics: Vec::new(),
            messages: Vec::new(),
            damage: Vec::new(),
            metadata,
            storage_metadata,
        };
        reader.assemble(scans, &mut damage);
        reader.damage = damage;
        Ok(reader)
    }

    /// Opens like [`open`](Self::open) but fails with [`BagError::Damaged`] if anything
    /// was damaged.
    pub fn open_strict(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let reader = Self::open(path)?;
        reader.check()?;
        Ok(reader)
    }

    /// The path given to [`open`](Self::open).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The storage files read, in order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Sizes in bytes of [`files`](Self::files).
    pub fn file_sizes(&self) -> &[u64] {
        &self.file_sizes
    }

    /// Topics with their types, QoS and readable message counts, sorted by name.
    pub fn topics(&self) -> &[TopicInfo] {
        &self.topics
    }

    /// The topic with this name.
    pub fn topic(&self, name: &str) -> Option<&TopicInfo> {
        self.topics.iter().find(|t| t.name == name)
    }

    /// Every readable message in log-time order (file order among equal times).
    pub fn messages(&self) -> impl Iterator<Item = &BagMessage> + '_ {
        self.messages.iter()
    }

    /// Messages selected by `filter`, in log-time order.
    pub fn messages_filtered<'a>(
        &'a self,
        filter: &'a MessageFilter,
    ) -> impl Iterator<Item = &'a BagMessage> + 'a {
        let start = self
            .start_time()
            .unwrap_or(0)
            .saturating_add(u64::try_from(filter.start_offset.as_nanos()).unwrap_or(u64::MAX));
        let first = self.messages.partition_point(|m| m.log_time < start);
        self.messages[first..]
            .iter()
            .take_while(move |m| filter.end_time.is_none_or(|end| m.log_time <= end))
            .filter(move |m| filter.topics.as_ref().is_none_or(|t| t.contains(&*m.topic)))
    }

    /// Takes the messages out (log-time order), e.g. for a player that keeps them.
    pub fn into_messages(self) -> Vec<BagMessage> {
        self.messages
    }

    /// Number of readable messages.
    pub fn message_count(&self) -> usize {
        self.messages.len()
    }

    /// log_time of the first message.
    pub fn start_time(&self) -> Option<u64> {
        self.messages.first().map(|m| m.log_time)
    }

    /// log_time of the last message.
    pub fn end_time(&self) -> Option<u64> {
        self.messages.last().map(|m| m.log_time)
    }

    /// What could not be read; empty for an intact bag.
    pub fn damage(&self) -> &[Damage] {
        &self.damage
    }

    /// `Err(BagError::Damaged)` if any damage was found.
    pub fn check(&self) -> Result<(), BagError> {
        if self.damage.is_empty() {
            Ok(())
        } else {
            Err(BagError::Damaged(self.damage.clone()))
        }
    }

    /// The parsed `metadata.yaml`, when the bag is a directory that has a usable one.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// The storage plugin the files use: `mcap` or `sqlite3` (from `metadata.yaml` when
    /// it names one, else from the first readable file).
    pub fn storage_id(&self) -> &str {
        &self.storage_id
    }

    /// The bag metadata the storage itself keeps, when present and parseable: the
    /// `serialized_metadata` of the MCAP `rosbag2` record, or the newest row of an sqlite3
    /// file's `metadata` table (rosbag2 Iron and later).
    pub fn storage_metadata(&self) -> Option<BagfileInformation> {
        self.storage_metadata
            .as_deref()
            .and_then(|text| serde_yaml::from_str(text).ok())
    }

    /// Joins the per-file scans into topics and one time-ordered message list.
    fn assemble(&mut self, scans: Vec<FileScan>, damage: &mut Vec<Damage>) {
        let yaml_topics: HashMap<String, &crate::metadata::TopicMetadata> = self
            .metadata
            .iter()
            .flat_map(|m| &m.rosbag2_bagfile_information.topics_with_message_count)
            .map(|t| (t.topic_metadata.name.clone(), &t.topic_metadata))
            .collect();
        let mut index_of: HashMap<(String, String), usize> = HashMap::new();
        let mut topics: Vec<TopicInfo> = Vec::new();
        let mut messages = Vec::new();
        for scan in scans {
            let mut channel_topic: HashMap<u16, (usize, Arc<str>, Arc<str>)> = HashMap::new();
            for (id, ch) in &scan.channels {
                let schema = scan.schemas.get(&ch.schema_id);
                let type_name = schema.map(|s| s.name.clone()).unwrap_or_default();
                let key = (ch.topic.clone(), type_name.clone());
                let index = *index_of.entry(key).or_insert_with(|| {
                    let yaml = yaml_topics.get(&ch.topic);
                    let qos_text = ch.metadata.get("offered_qos_profiles").cloned();
                    let (offered_qos, qos_error) = match qos_text.as_deref() {
                        Some(text) if !text.trim().is_empty() => split(Qos::parse_profiles(text)),
                        _ => match yaml {
                            Some(y) => split(Qos::profiles_from_value(&y.offered_qos_profiles)),
                            None => (Vec::new(), None),
                        },
                    };
                    let type_description_hash = ch
                        .metadata
                        .get("topic_type_hash")
                        .cloned()
                        .or_else(|| yaml.map(|y| y.type_description_hash.clone()))
                        .unwrap_or_default();
                    topics.push(TopicInfo {
                        name: ch.topic.clone(),
                        type_name: type_name.clone(),
                        serialization_format: ch.message_encoding.clone(),
                        offered_qos,
                        qos_error,
                        schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
                        definition: schema
                            .map(|s| String::from_utf8_lossy(&s.data).into_owned())
                            .unwrap_or_default(),
                        type_description_hash,
                        message_count: 0,
                    });
                    topics.len() - 1
                });
                channel_topic.insert(
                    *id,
                    (
                        index,
                        Arc::from(ch.topic.as_str()),
                        Arc::from(type_name.as_str()),
                    ),
                );
            }
            for raw in scan.messages {
                match channel_topic.get(&raw.channel_id) {
                    Some((index, topic, type_name)) => {
                        topics[*index].message_count += 1;
                        messages.push(BagMessage {
                            topic: topic.clone(),
                            type_name: type_name.clone(),
                            topic_index: *index,
                            log_time: raw.log_time,
                            publish_time: raw.publish_time,
                            sequence: raw.sequence,
                            data: raw.data,
                        });
                    }
                    None => damage.push(Damage {
                        file: scan.file.clone(),
                        offset: raw.offset,
                        kind: DamageKind::UnknownChannel(raw.channel_id),
                        stopped: false,
                    }),
                }
            }
        }
        // Topics listed in metadata.yaml that no file defines (no messages) still exist.
        for (name, y) in &yaml_topics {
            if !topics.iter().any(|t| &t.name == name) {
                let (offered_qos, qos_error) =
                    split(Qos::profiles_from_value(&y.offered_qos_profiles));
                topics.push(TopicInfo {
                    name: name.clone(),
                    type_name: y.type_name.clone(),
                    serialization_format: y.serialization_format.clone(),
                    offered_qos,
                    qos_error,
                    schema_encoding: String::new(),
                    definition: String::new(),
                    type_description_hash: y.type_description_hash.clone(),
                    message_count: 0,
                });
            }
        }
        // Sort topics by name and remap indexes.
        let mut order: Vec<usize> = (0..topics.len()).collect();
        order.sort_by(|a, b| {
            (&topics[*a].name, &topics[*a].type_name)
                .cmp(&(&topics[*b].name, &topics[*b].type_name))
        });
        let mut new_index = vec![0; topics.len()];
        for (new, old) in order.iter().enumerate() {
            new_index[*old] = new;
        }
        let mut sorted: Vec<Option<TopicInfo>> = topics.into_iter().map(Some).collect();
        self.topics = order.iter().filter_map(|old| sorted[*old].take()).collect();
        for m in &mut messages {
            m.topic_index = new_index[m.topic_index];
        }
        // Stable: messages with equal log times keep file order.
        messages.sort_by_key(|m| m.log_time);
        self.messages = messages;
    }
}

fn split(result: Result<Vec<Qos>, String>) -> (Vec<Qos>, Option<String>) {
    match result {
        Ok(q) => (q, None),
        Err(e) => (Vec::new(), Some(e)),
    }
}

/// How the storage files of a bag are compressed (`compression_mode` in metadata.yaml).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Compression {
    /// Not compressed (MCAP chunk compression is not this; it is read in any case).
    None,
    /// Every message's payload is a zstd frame.
    Message,
    /// Every storage file is a zstd frame (`<name>.db3.zstd`, `<name>.mcap.zstd`);
    /// detected from the `.zstd` suffix, so nothing to remember here.
    File,
}

/// What [`locate_files`] found.
struct Located {
    files: Vec<PathBuf>,
    metadata: Option<BagMetadata>,
    compression: Compression,
    /// `storage_identifier` from metadata.yaml, when it names one.
    storage_id: Option<String>,
}

/// The storage plugins this reader knows.
const MCAP: &str = "mcap";
const SQLITE3: &str = "sqlite3";

/// Whether `path` looks like a storage file, compressed or not.
fn is_storage_file(path: &Path) -> bool {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = name.strip_suffix(".zstd").unwrap_or(&name);
    name.ends_with(".mcap") || name.ends_with(".db3")
}

/// Sort key that puts `bag_2.db3` before `bag_10.db3`: the name with its last run of
/// digits compared as a number.
fn split_order_key(path: &Path) -> (String, u64, String) {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem_end = name.find('.').unwrap_or(name.len());
    let stem = &name[..stem_end];
    let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    let (prefix, number) = stem.split_at(stem.len() - digits);
    let number = number.parse().unwrap_or(0);
    (prefix.to_string(), number, name.clone())
}

/// Finds the storage files of a bag path and parses metadata.yaml if there is one.
fn locate_files(path: &Path, damage: &mut Vec<Damage>) -> Result<Located, BagError> {
    let bare = |file: &Path| Located {
        files: vec![file.to_path_buf()],
        metadata: None,
        compression: Compression::None,
        storage_id: None,
    };
    if path.is_file() {
        if path.file_name().is_some_and(|n| n == "metadata.yaml") {
            let dir = path.parent().unwrap_or(Path::new("."));
            return locate_files(dir, damage);
        }
        return Ok(bare(path));
    }
    if !path.is_dir() {
        return Err(BagError::NotFound(path.to_path_buf()));
    }
    let yaml_path = path.join("metadata.yaml");
    let mut metadata = None;
    if yaml_path.is_file() {
        let text = std::fs::read_to_string(&yaml_path).map_err(|e| BagError::io(&yaml_path, e));
        match text.map(|t| BagMetadata::from_yaml(&t)) {
            Ok(Ok(m)) => metadata = Some(m),
            Ok(Err(reason)) => damage.push(Damage {
                file: yaml_path.clone(),
                offset: 0,
                kind: DamageKind::BadMetadataYaml(reason),
                stopped: false,
            }),
            Err(e) => return Err(e),
        }
    }
    let mut compression = Compression::None;
    let mut storage_id = None;
    if let Some(m) = &metadata {
        let info = &m.rosbag2_bagfile_information;
        match info.storage_identifier.as_str() {
            "" => {}
            MCAP | SQLITE3 => storage_id = Some(info.storage_identifier.clone()),
            other => {
                return Err(BagError::Unsupported {
                    path: path.to_path_buf(),
                    reason: format!("storage_identifier {other}; only mcap and sqlite3 are read"),
                })
            }
        }
        let mode = info.compression_mode.to_ascii_lowercase();
        compression = match mode.as_str() {
            "" | "none" => Compression::None,
            "message" => Compression::Message,
            "file" => Compression::File,
            other => {
                return Err(BagError::Unsupported {
                    path: path.to_path_buf(),
                    reason: format!("compression_mode {other}; only file and message are known"),
                })
            }
        };
        if compression != Compression::None && !info.compression_format.eq_ignore_ascii_case("zstd")
        {
            return Err(BagError::Unsupported {
                path: path.to_path_buf(),
                reason: format!(
                    "compression_format {:?}; only zstd is read",
                    info.compression_format
                ),
            });
        }
        let files: Vec<PathBuf> = info
            .relative_file_paths
            .iter()
            .map(|p| {
                let listed = path.join(p);
                // File compression lists the compressed names, but accept a listing of
                // the plain names next to `.zstd` files too.
                let zstd = path.join(format!("{p}.zstd"));
                if compression == Compression::File && !listed.is_file() && zstd.is_file() {
                    zstd
                } else {
                    listed
                }
            })
            .collect();
        if !files.is_empty() {
            let (present, missing): (Vec<PathBuf>, Vec<PathBuf>) =
                files.into_iter().partition(|f| f.is_file());
            for f in missing {
                damage.push(Damage {
                    file: f,
                    offset: 0,
                    kind: DamageKind::MissingFile,
                    stopped: true,
                });
            }
            if !present.is_empty() {
                return Ok(Located {
                    files: present,
                    metadata,
                    compression,
                    storage_id,
                });
            }
        }
    }
    // No (usable) metadata.yaml, e.g. a recorder that crashed: take the storage files.
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| BagError::io(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_storage_file(p))
        .collect();
    files.sort_by_key(|p| split_order_key(p));
    if files.is_empty() {
        return Err(BagError::NotABag(path.to_path_buf()));
    }
    Ok(Located {
        files,
        metadata,
        compression,
        storage_id,
    })
}

/// The first 16 bytes of every SQLite 3 database.
const SQLITE_HEADER: &[u8; 16] = b"SQLite format 3\0";
/// A whole storage file claiming more than this decompressed is treated as corrupt.
const MAX_FILE_UNCOMPRESSED: u64 = 16 * 1024 * 1024 * 1024;

/// Reads one storage file of either storage, decompressing a `.zstd` file first.
fn scan_storage_file(file: &Path, bytes: Vec<u8>) -> FileScan {
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let compressed = name.ends_with(".zstd");
    let bytes = if compressed {
        match zstd_decode(&bytes, MAX_FILE_UNCOMPRESSED) {
            Ok(plain) => plain,
            Err(reason) => {
                let mut scan = FileScan::new(file, MCAP);
                scan.damaged(0, DamageKind::Decompress(reason), true);
                return scan;
            }
        }
    } else {
        bytes
    };
    let is_sqlite = bytes.starts_with(SQLITE_HEADER)
        || name
            .strip_suffix(".zstd")
            .unwrap_or(&name)
            .ends_with(".db3");
    match (is_sqlite, compressed) {
        // SQLite reads files: a decompressed database goes through a temporary copy
        (true, true) => sqlite::scan_bytes(file, &bytes),
        (true, false) => sqlite::scan_path(file, &bytes),
        (false, _) => scan_file(file, &bytes),
    }
}

/// Decompresses one zstd stream, refusing output beyond `cap` bytes.
fn zstd_decode(data: &[u8], cap: u64) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    zstd::stream::read::Decoder::new(data)
        .and_then(|d| d.take(cap + 1).read_to_end(&mut out))
        .map_err(|e| e.to_string())?;
    if out.len() as u64 > cap {
        return Err(format!("decompresses to more than {cap} bytes"));
    }
    Ok(out)
}

/// `compression_mode: message`: every payload is a zstd frame; a message that does not
/// decompress is dropped and reported.
fn decompress_messages(scan: &mut FileScan) {
    let mut damage = Vec::new();
    let storage = scan.storage;
    scan.messages
        .retain_mut(|m| match zstd_decode(&m.data, MAX_CHUNK_UNCOMPRESSED) {
            Ok(plain) => {
                m.data = plain;
                true
            }
            Err(reason) => {
                let at = if storage == SQLITE3 {
                    format!("message row {}", m.offset)
                } else {
                    format!("message record at byte {}", m.offset)
                };
                damage.push((m.offset, DamageKind::Decompress(format!("{at}: {reason}"))));
                false
            }
        });
    for (offset, kind) in damage {
        scan.damaged(offset, kind, false);
    }
}

struct SchemaRec {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct ChannelRec {
    topic: String,
    schema_id: u16,
    message_encoding: String,
    metadata: std::collections::BTreeMap<String, String>,
}

struct RawMessage {
    channel_id: u16,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
    /// File offset of the record (of its chunk, for chunked messages).
    offset: u64,
}

/// Everything one linear pass over a file recovered.
struct FileScan {
    file: PathBuf,
    /// `mcap` or `sqlite3`.
    storage: &'static str,
    /// The file is of its storage at all (MCAP magic, or an SQLite database with the
    /// rosbag2 tables), so its records count even if there are none.
    readable: bool,
    schemas: HashMap<u16, SchemaRec>,
    channels: HashMap<u16, ChannelRec>,
    messages: Vec<RawMessage>,
    rosbag2_metadata: Option<String>,
    damage: Vec<Damage>,
}

/// Records found inside one chunk; merged only if the whole chunk is sound.
#[derive(Default)]
struct Records {
    schemas: Vec<(u16, SchemaRec)>,
    channels: Vec<(u16, ChannelRec)>,
    messages: Vec<RawMessage>,
}

impl FileScan {
    fn new(file: &Path, storage: &'static str) -> Self {
        FileScan {
            file: file.to_path_buf(),
            storage,
            readable: false,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            messages: Vec::new(),
            rosbag2_metadata: None,
            damage: Vec::new(),
        }
    }

    fn merge(&mut self, records: Records) {
        // The first definition of an id wins; the summary section repeats them.
        for (id, s) in records.schemas {
            self.schemas.entry(id).or_insert(s);
        }
        for (id, c) in records.channels {
            self.channels.entry(id).or_insert(c);
        }
        self.messages.extend(records.messages);
    }

    fn damaged(&mut self, offset: u64, kind: DamageKind, stopped: bool) {
        self.damage.push(Damage {
            file: self.file.clone(),
            offset,
            kind,
            stopped,
        });
    }
}

/// Splits `bytes[pos..]` into (opcode, body, total record length), or says why not.
fn frame(bytes: &[u8], pos: usize) -> Result<(u8, &[u8], usize), DamageKind> {
    let available = (bytes.len() - pos) as u64;
    if available < RECORD_PREFIX as u64 {
        return Err(DamageKind::Truncated {
            needed: RECORD_PREFIX as u64,
            available,
        });
    }
    let opcode = bytes[pos];
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[pos + 1..pos + RECORD_PREFIX]);
    let body_len = u64::from_le_bytes(len);
    let needed = body_len.saturating_add(RECORD_PREFIX as u64);
    if needed > available {
        return Err(DamageKind::Truncated { needed, available });
    }
    let total = needed as usize;
    Ok((opcode, &bytes[pos + RECORD_PREFIX..pos + total], total))
}

/// Parses the records we need from a body; other opcodes are skipped by the caller.
fn parse_into(opcode: u8, body: &[u8], offset: u64, out: &mut Records) -> Result<(), String> {
    match mcap::read::parse_record(opcode, body).map_err(|e| e.to_string())? {
        Record::Schema { header, data } => {
            if header.id == 0 {
                return Err("schema with id 0".to_string());
            }
            out.schemas.push((
                header.id,
                SchemaRec {
                    name: header.name,
                    encoding: header.encoding,
                    data: data.into_owned(),
                },
            ));
        }
        Record::Channel(ch) => out.channels.push((
            ch.id,
            ChannelRec {
                topic: ch.topic,
                schema_id: ch.schema_id,
                message_encoding: ch.message_encoding,
                metadata: ch.metadata,
            },
        )),
        Record::Message { header, data } => out.messages.push(RawMessage {
            channel_id: header.channel_id,
            sequence: header.sequence,
            log_time: header.log_time,
            publish_time: header.publish_time,
            data: data.into_owned(),
            offset,
        }),
        _ => {}
    }
    Ok(())
}

fn scan_file(file: &Path, bytes: &[u8]) -> FileScan {
    let mut scan = FileScan::new(file, MCAP);
    if bytes.len() < MAGIC.len() {
        let kind = if MAGIC.starts_with(bytes) {
            DamageKind::Truncated {
                needed: MAGIC.len() as u64,
                available: bytes.len() as u64,
            }
        } else {
            DamageKind::BadMagic
        };
        scan.damaged(0, kind, true);
        return scan;
    }
    if &bytes[..MAGIC.len()] != MAGIC {
        scan.damaged(0, DamageKind::BadMagic, true);
        return scan;
    }
    scan.readable = true;

    let mut pos = MAGIC.len();
    let mut seen_data_end = false;
    let mut summary = Records::default();
    loop {
        if pos == bytes.len() {
            scan.damaged(pos as u64, DamageKind::MissingFooter, true);
            break;
        }
        let (opcode, body, total) = match frame(bytes, pos) {
            Ok(f) => f,
            Err(kind) => {
                scan.damaged(pos as u64, kind, true);
                break;
            }
        };
        let offset = pos as u64;
        match opcode {
            op::MESSAGE | op::CHUNK if seen_data_end => scan.damaged(
                offset,
                DamageKind::BadRecord {
                    opcode,
                    reason: "message data in the summary section".to_string(),
                },
                false,
            ),
            // The summary repeats schemas and channels; they are only used once the footer's
            // CRC vouches for them (see check_footer).
            op::SCHEMA | op::CHANNEL if seen_data_end => {
                if let Err(reason) = parse_into(opcode, body, offset, &mut summary) {
                    scan.damaged(offset, DamageKind::BadRecord { opcode, reason }, false)
                }
            }
            op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                let mut records = Records::default();
                match parse_into(opcode, body, offset, &mut records) {
                    Ok(()) => scan.merge(records),
                    Err(reason) => {
                        scan.damaged(offset, DamageKind::BadRecord { opcode, reason }, false)
                    }
                }
            }
            op::CHUNK => match read_chunk(body, offset) {
                Ok(records) => scan.merge(records),
                Err(reason) => scan.damaged(offset, DamageKind::BadChunk(reason), false),
            },
            op::METADATA => match mcap::read::parse_record(opcode, body) {
                Ok(Record::Metadata(m)) => {
                    if m.name == "rosbag2" {
                        if let Some(text) = m.metadata.get("serialized_metadata") {
                            scan.rosbag2_metadata = Some(text.clone());
                        }
                    }
                }
                Ok(_) => {}
                Err(e) => scan.damaged(
                    offset,
                    DamageKind::BadRecord {
                        opcode,
                        reason: e.to_string(),
                    },
                    false,
                ),
            },
            op::DATA_END => {
                seen_data_end = true;
                if body.len() < 4 {
                    scan.damaged(
                        offset,
                        DamageKind::BadRecord {
                            opcode,
                            reason: "data end record too short".to_string(),
                        },
                        false,
                    );
                } else {
                    let saved = u32::from_le_bytes([body[0], body[1], body[2], body[3]]);
                    let calculated = crc32fast::hash(&bytes[..pos]);
                    if saved != 0 && saved != calculated {
                        scan.damaged(
                            offset,
                            DamageKind::BadRecord {
                                opcode,
                                reason: format!(
                                    "data section CRC mismatch (stored {saved:08x}, computed {calculated:08x})"
                                ),
                            },
                            false,
                        );
                    }
                }
            }
            op::FOOTER => {
                if !seen_data_end {
                    // Without it the data-section CRC could not be checked.
                    scan.damaged(
                        offset,
                        DamageKind::BadRecord {
                            opcode,
                            reason: "footer without a preceding data end record".to_string(),
                        },
                        false,
                    );
                }
                if check_footer(&mut scan, bytes, pos, body, total) {
                    scan.merge(std::mem::take(&mut summary));
                }
                break;
            }
            op::HEADER => {
                if let Err(e) = mcap::read::parse_record(opcode, body) {
                    scan.damaged(
                        offset,
                        DamageKind::BadRecord {
                            opcode,
                            reason: e.to_string(),
                        },
                        false,
                    );
                }
            }
            // Index, statistics, attachment and summary-offset records carry nothing we
            // need; their bytes are still covered by the section CRCs.
            0x07..=op::LAST_DEFINED => {}
            // Private records, allowed by the spec.
            0x80..=0xff => {}
            // Reserved opcodes (and zero) mean we are no longer on a record boundary.
            _ => {
                scan.damaged(offset, DamageKind::UnknownOpcode(opcode), true);
                break;
            }
        }
        pos += total;
    }
    scan
}

/// Checks the summary CRC in the footer and the closing magic. True when the summary
/// section can be trusted (its CRC matches, or the writer left it at zero).
fn check_footer(scan: &mut FileScan, bytes: &[u8], pos: usize, body: &[u8], total: usize) -> bool {
    let offset = pos as u64;
    if body.len() < 20 {
        scan.damaged(
            offset,
            DamageKind::BadRecord {
                opcode: op::FOOTER,
                reason: "footer record too short".to_string(),
            },
            true,
        );
        return false;
    }
    let summary_start = u64::from_le_bytes(body[0..8].try_into().unwrap_or([0; 8]));
    let saved = u32::from_le_bytes(body[16..20].try_into().unwrap_or([0; 4]));
    let crc_end = pos + RECORD_PREFIX + 16;
    let crc_start = if summary_start == 0 {
        pos as u64
    } else {
        summary_start
    };
    let mut summary_ok = true;
    if saved != 0 {
        summary_ok = false;
        if crc_start > pos as u64 {
            scan.damaged(
                offset,
                DamageKind::BadRecord {
                    opcode: op::FOOTER,
                    reason: format!("summary start {summary_start} lies after the footer"),
                },
                false,
            );
        } else {
            let calculated = crc32fast::hash(&bytes[crc_start as usize..crc_end]);
            summary_ok = calculated == saved;
            if !summary_ok {
                scan.damaged(
                    offset,
                    DamageKind::BadRecord {
                        opcode: op::FOOTER,
                        reason: format!(
                            "summary CRC mismatch (stored {saved:08x}, computed {calculated:08x})"
                        ),
                    },
                    false,
                );
            }
        }
    }
    let rest = &bytes[pos + total..];
    if rest != MAGIC {
        let kind = if rest.len() < MAGIC.len() && MAGIC.starts_with(rest) {
            DamageKind::Truncated {
                needed: MAGIC.len() as u64,
                available: rest.len() as u64,
            }
        } else {
            DamageKind::BadMagic
        };
        scan.damaged((pos + total) as u64, kind, true);
    }
    summary_ok
}

/// Decompresses a chunk, checks its CRC and parses the records inside.
fn read_chunk(body: &[u8], offset: u64) -> Result<Records, String> {
    let (header, data) = match mcap::read::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, data }) => (header, data),
        Ok(_) => return Err("not a chunk".to_string()),
        Err(e) => return Err(e.to_string()),
    };
    if header.uncompressed_size > MAX_CHUNK_UNCOMPRESSED {
        return Err(format!(
            "claims {} bytes uncompressed, more than the {} accepted",
            header.uncompressed_size, MAX_CHUNK_UNCOMPRESSED
        ));
    }
    let size = header.uncompressed_size as usize;
    let plain: Vec<u8> = match header.compression.as_str() {
        "" => data.into_owned(),
        "zstd" => zstd::bulk::decompress(&data, size).map_err(|e| format!("zstd: {e}"))?,
        "lz4" => {
            let mut out = Vec::with_capacity(size);
            lz4::Decoder::new(&data[..])
                .and_then(|d| d.take(size as u64 + 1).read_to_end(&mut out))
                .map_err(|e| format!("lz4: {e}"))?;
            out
        }
        other => return Err(format!("unsupported compression {other:?}")),
    };
    if plain.len() != size {
        return Err(format!(
            "decompressed to {} bytes, header says {size}",
            plain.len()
        ));
    }
    if header.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(&plain);
        if calculated != header.uncompressed_crc {
            return Err(format!(
                "CRC mismatch (stored {:08x}, computed {calculated:08x})",
                header.uncompressed_crc
            ));
        }
    }
    let mut records = Records::default();
    let mut pos = 0;
    while pos < plain.len() {
        let (opcode, inner, total) =
            frame(&plain, pos).map_err(|k| format!("inner record at {pos}: {k}"))?;
        match opcode {
            op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                parse_into(opcode, inner, offset, &mut records)
                    .map_err(|e| format!("inner record at {pos}: {e}"))?
            }
            _ => {}
        }
        pos += total;
    }
    Ok(records)
}
