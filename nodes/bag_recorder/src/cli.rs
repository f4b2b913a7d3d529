//! The command line of `bag_recorder`.

use std::path::PathBuf;
use std::time::Duration;

use agent_driver_bag::{ChunkCompression, WriterOptions};

use crate::{StopRules, TopicSelector};

/// `bag_recorder -o DIR (--all | --topics T,...) [flags]`.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "bag_recorder",
    about = "Record ROS 2 topics byte for byte into a rosbag2 (MCAP) bag directory",
    after_help = "SIGINT / SIGTERM finish the bag (summary and metadata.yaml). \
                  ROS arguments go after --ros-args."
)]
pub struct RecorderArgs {
    /// The bag directory to create (must not exist, or be empty).
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Topics to record (repeat the flag or separate with commas).
    #[arg(long, value_delimiter = ',', value_name = "TOPIC")]
    pub topics: Vec<String>,
    /// Record every discovered topic whose type is known (ROS plumbing topics excepted).
    #[arg(short, long)]
    pub all: bool,
    /// Never record these topics.
    #[arg(long, value_delimiter = ',', value_name = "TOPIC")]
    pub exclude: Vec<String>,
    /// Finish after this many messages in all.
    #[arg(long, value_name = "N")]
    pub stop_after_messages: Option<u64>,
    /// Finish this many seconds after start.
    #[arg(long, value_name = "SEC")]
    pub max_duration: Option<f64>,
    /// Close and flush the open chunk at least this often (seconds), so a crash loses at
    /// most this much.
    #[arg(long, value_name = "SEC", default_value_t = 1.0)]
    pub flush_interval: f64,
    /// Close a chunk once this many bytes of messages went into it.
    #[arg(long, value_name = "BYTES", default_value_t = 512 * 1024)]
    pub chunk_size: u64,
    /// Chunk compression.
    #[arg(long, value_parser = ["zstd", "lz4", "none"], default_value = "zstd")]
    pub compression: String,
    /// Reader queue depth per topic (keep-last; large so bursts are not dropped).
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub depth: usize,
    /// How often discovery is checked for new publishers (seconds).
    #[arg(long, value_name = "SEC", default_value_t = 0.1)]
    pub discovery_interval: f64,
}

fn secs(name: &str, v: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(v).map_err(|_| anyhow::anyhow!("{name}: {v} is not a duration"))
}

impl RecorderArgs {
    /// Which topics to record; an error when neither --all nor --topics was given.
    pub fn selector(&self) -> anyhow::Result<TopicSelector> {
        anyhow::ensure!(
            self.all || !self.topics.is_empty(),
            "nothing to record: give --topics T,... or --all"
        );
        for t in &self.topics {
            anyhow::ensure!(
                t.starts_with('/'),
                "--topics {t}: expected an absolute topic name"
            );
        }
        Ok(TopicSelector {
            all: self.all,
            topics: self.topics.iter().cloned().collect(),
            exclude: self.exclude.iter().cloned().collect(),
        })
    }

    /// The stop rules.
    pub fn stop_rules(&self) -> anyhow::Result<StopRules> {
        Ok(StopRules {
            max_messages: self.stop_after_messages,
            max_duration: self
                .max_duration
                .map(|d| secs("--max-duration", d))
                .transpose()?,
        })
    }

    /// The bag writer's options.
    pub fn writer_options(&self) -> WriterOptions {
        WriterOptions {
            compression: match self.compression.as_str() {
                "lz4" => ChunkCompression::Lz4,
                "none" => ChunkCompression::None,
                _ => ChunkCompression::Zstd,
            },
            chunk_size: self.chunk_size.max(1),
            ros_distro: "agent_driver".to_string(),
            ..WriterOptions::default()
        }
    }

    /// `--flush-interval` as a duration.
    pub fn flush_interval(&self) -> anyhow::Result<Duration> {
        secs("--flush-interval", self.flush_interval)
    }

    /// `--discovery-interval` as a duration (at least 10 ms).
    pub fn discovery_interval(&self) -> anyhow::Result<Duration> {
        Ok(secs("--discovery-interval", self.discovery_interval)?.max(Duration::from_millis(10)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn flags_parse_and_check() {
        let a = RecorderArgs::try_parse_from([
            "bag_recorder",
            "-o",
            "out",
            "--topics",
            "/a,/b",
            "--stop-after-messages",
            "5",
            "--max-duration",
            "1.5",
            "--compression",
            "none",
        ])
        .unwrap();
        let s = a.selector().unwrap();
        assert!(s.wants("/a") && s.wants("/b") && !s.wants("/c"));
        let r = a.stop_rules().unwrap();
        assert_eq!(r.max_messages, Some(5));
        assert_eq!(r.max_duration, Some(Duration::from_millis(1500)));
        assert_eq!(a.writer_options().compression, ChunkCompression::None);
        let none = RecorderArgs::try_parse_from(["bag_recorder", "-o", "x"]).unwrap();
        assert!(none.selector().is_err());
        let rel =
            RecorderArgs::try_parse_from(["bag_recorder", "-o", "x", "--topics", "a"]).unwrap();
        assert!(rel.selector().is_err());
        assert!(RecorderArgs::try_parse_from(["bag_recorder", "--all"]).is_err());
    }
}
