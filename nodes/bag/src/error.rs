//! Errors of the bag layer, and the damage report a tolerant read produces.

use std::fmt;
use std::path::PathBuf;

/// Everything that can go wrong when writing or opening a bag.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// A file system operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The path names neither a bag directory nor an `.mcap` or `.db3` file.
    #[error("{0}: no such bag (expected a bag directory, an .mcap or a .db3 file)")]
    NotFound(PathBuf),
    /// A directory without `metadata.yaml` and without any `.mcap` or `.db3` file.
    #[error("{0}: not a bag directory (no metadata.yaml, no .mcap and no .db3 file)")]
    NotABag(PathBuf),
    /// The bag exists but uses a storage or layout this crate does not read.
    #[error("{path}: unsupported bag: {reason}")]
    Unsupported {
        /// The bag or file.
        path: PathBuf,
        /// What is unsupported (for example `storage_identifier rosbag_v1`).
        reason: String,
    },
    /// `metadata.yaml` exists but is not valid rosbag2 metadata.
    #[error("{path}: invalid metadata.yaml: {reason}")]
    Metadata {
        /// The metadata file.
        path: PathBuf,
        /// What the YAML parser said.
        reason: String,
    },
    /// The writer refuses to overwrite an existing, non-empty directory.
    #[error("{0}: already exists and is not empty; refusing to overwrite a bag")]
    AlreadyExists(PathBuf),
    /// The MCAP library failed while writing.
    #[error("mcap write error: {0}")]
    Mcap(#[from] mcap::McapError),
    /// Type names must look like `pkg/msg/Type` (the rosbag2 schema name).
    #[error("invalid ROS type name {0:?}: expected pkg/msg/Type")]
    InvalidTypeName(String),
    /// A topic name that ROS would reject.
    #[error("invalid topic name {0:?}: expected an absolute name such as /chatter")]
    InvalidTopicName(String),
    /// The same topic was added twice with different types.
    #[error("topic {topic} already added with type {existing}, cannot add it as {requested}")]
    TopicTypeConflict {
        /// The topic.
        topic: String,
        /// The type it already has.
        existing: String,
        /// The type asked for now.
        requested: String,
    },
    /// A message id that this writer never handed out.
    #[error("unknown topic id {0}")]
    UnknownTopic(u16),
    /// A payload that does not start with a CDR encapsulation header.
    #[error("message on {topic} is not a CDR payload with its 4-byte encapsulation header (got {len} bytes starting {head:02x?})")]
    MissingEncapsulationHeader {
        /// The topic being written.
        topic: String,
        /// Payload length.
        len: usize,
        /// The first bytes seen.
        head: Vec<u8>,
    },
    /// A typed write or decode used a type other than the topic's.
    #[error("topic {topic} has type {expected}, not {actual}")]
    TypeMismatch {
        /// The topic.
        topic: String,
        /// The topic's type.
        expected: String,
        /// The type used.
        actual: String,
    },
    /// CDR bytes that do not decode as the topic's type.
    #[error("message on {topic} does not decode as {type_name}: {reason}")]
    Decode {
        /// The topic.
        topic: String,
        /// The type tried.
        type_name: String,
        /// Why.
        reason: String,
    },
    /// Serialising a typed message failed.
    #[error("serialising a {type_name} failed: {reason}")]
    Serialize {
        /// The ROS type.
        type_name: String,
        /// Why.
        reason: String,
    },
    /// A strict check found damage; the tolerant read kept what it could.
    #[error("bag is damaged: {}", summarize(.0))]
    Damaged(Vec<Damage>),
}

fn summarize(damage: &[Damage]) -> String {
    match damage {
        [] => "no details".to_string(),
        [one] => one.to_string(),
        [first, rest @ ..] => format!("{first} (and {} more)", rest.len()),
    }
}

impl BagError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        BagError::Io {
            path: path.into(),
            source,
        }
    }
}

/// One place where a bag file could not be read.
///
/// Reading goes on past damage where the record framing is intact (a chunk with a bad CRC is
/// skipped); where it is not (a truncated file, a mangled length), reading of that file stops
/// at `offset` and everything before it is kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The `.mcap` or `.db3` file (or `metadata.yaml`) concerned.
    pub file: PathBuf,
    /// Byte offset in the file of the record that could not be read; for an sqlite3 file
    /// the `messages` row id (0 for the file as a whole).
    pub offset: u64,
    /// What was wrong.
    pub kind: DamageKind,
    /// Whether reading of this file stopped here (true) or skipped the record and went on.
    pub stopped: bool,
}

/// The kinds of damage a tolerant read reports.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DamageKind {
    /// The file does not start with the MCAP magic.
    BadMagic,
    /// The file ends inside a record: `needed` bytes from `offset` on, `available` present.
    Truncated {
        /// Bytes the record claims (opcode and length prefix included).
        needed: u64,
        /// Bytes left in the file from the record's start.
        available: u64,
    },
    /// The file ends without the footer and closing magic (a writer that did not finish),
    /// but every record before that point is intact.
    MissingFooter,
    /// A record whose opcode is not one MCAP defines, which means the framing is lost.
    UnknownOpcode(u8),
    /// A record whose body does not parse.
    BadRecord {
        /// The record's opcode.
        opcode: u8,
        /// The parser's message.
        reason: String,
    },
    /// A chunk that does not decompress, or whose CRC or inner records are wrong.
    BadChunk(String),
    /// A message that refers to a channel that was never defined.
    UnknownChannel(u16),
    /// `metadata.yaml` could not be used; the `.mcap` files were read without it.
    BadMetadataYaml(String),
    /// A file listed in `metadata.yaml` is missing.
    MissingFile,
    /// An sqlite3 storage file that is not a database, lacks a table rosbag2 needs, or is
    /// corrupt from some row on.
    Database(String),
    /// A zstd-compressed file or message (rosbag2 `compression_mode` file or message) that
    /// does not decompress.
    Decompress(String),
}

impl DamageKind {
    /// Whether [`Damage::offset`] is a byte offset (MCAP records) rather than an sqlite3
    /// row id or nothing.
    fn offset_is_bytes(&self) -> bool {
        !matches!(self, DamageKind::Database(_) | DamageKind::Decompress(_))
    }
}

impl fmt::Display for DamageKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DamageKind::BadMagic => write!(f, "not an MCAP file (bad magic)"),
            DamageKind::Truncated { needed, available } => write!(
                f,
                "truncated: record needs {needed} bytes, only {available} left"
            ),
            DamageKind::MissingFooter => {
                write!(f, "file ends without a footer (writer did not finish)")
            }
            DamageKind::UnknownOpcode(op) => write!(f, "unknown record opcode {op:#04x}"),
            DamageKind::BadRecord { opcode, reason } => {
                write!(f, "record with opcode {opcode:#04x} is corrupt: {reason}")
            }
            DamageKind::BadChunk(reason) => write!(f, "corrupt chunk: {reason}"),
            DamageKind::UnknownChannel(id) => {
                write!(f, "message refers to undefined channel {id}")
            }
            DamageKind::BadMetadataYaml(reason) => write!(f, "metadata.yaml unusable: {reason}"),
            DamageKind::MissingFile => write!(f, "file listed in metadata.yaml is missing"),
            DamageKind::Database(reason) => write!(f, "sqlite3 storage: {reason}"),
            DamageKind::Decompress(reason) => write!(f, "zstd decompression failed: {reason}"),
        }
    }
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let outcome = if self.stopped {
            "; reading of this file stopped there"
        } else {
            "; skipped"
        };
        if self.kind.offset_is_bytes() {
            write!(
                f,
                "{} at byte {}: {}{outcome}",
                self.file.display(),
                self.offset,
                self.kind
            )
        } else {
            write!(f, "{}: {}{outcome}", self.file.display(), self.kind)
        }
    }
}
