//! `bag info`: the summary `ros2 bag info` prints, as a struct and as text.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::error::{BagError, Damage};
use crate::reader::BagReader;

/// A storage file of the bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileInfo {
    /// Path of the file.
    pub path: PathBuf,
    /// Size in bytes.
    pub size: u64,
}

/// One line of the topic table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSummary {
    /// Topic name.
    pub name: String,
    /// ROS type.
    pub type_name: String,
    /// Messages that could be read.
    pub count: u64,
    /// `cdr`.
    pub serialization_format: String,
}

/// What `ros2 bag info` reports, computed from the messages actually readable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagInfo {
    /// The bag path.
    pub path: PathBuf,
    /// Storage files and their sizes.
    pub files: Vec<FileInfo>,
    /// Sum of the file sizes.
    pub size: u64,
    /// `mcap` or `sqlite3`.
    pub storage_id: String,
    /// Last log time minus first (ns); 0 for an empty bag.
    pub duration_ns: u64,
    /// First log time (ns since the epoch).
    pub start_ns: Option<u64>,
    /// Last log time (ns since the epoch).
    pub end_ns: Option<u64>,
    /// Readable messages.
    pub message_count: u64,
    /// Per topic, sorted by name.
    pub topics: Vec<TopicSummary>,
    /// Damage found while reading (empty for an intact bag).
    pub damage: Vec<Damage>,
}

/// Reads the bag at `path` (directory, `.mcap` or `.db3`) and summarises it.
pub fn bag_info(path: impl AsRef<Path>) -> Result<BagInfo, BagError> {
    let reader = BagReader::open(path)?;
    Ok(BagInfo::from_reader(&reader))
}

impl BagInfo {
    /// Summarises an open bag.
    pub fn from_reader(reader: &BagReader) -> Self {
        let files: Vec<FileInfo> = reader
            .files()
            .iter()
            .zip(reader.file_sizes())
            .map(|(p, s)| FileInfo {
                path: p.clone(),
                size: *s,
            })
            .collect();
        let start_ns = reader.start_time();
        let end_ns = reader.end_time();
        BagInfo {
            path: reader.path().to_path_buf(),
            size: files.iter().map(|f| f.size).sum(),
            files,
            storage_id: reader.storage_id().to_string(),
            duration_ns: match (start_ns, end_ns) {
                (Some(s), Some(e)) => e.saturating_sub(s),
                _ => 0,
            },
            start_ns,
            end_ns,
            message_count: reader.message_count() as u64,
            topics: reader
                .topics()
                .iter()
                .map(|t| TopicSummary {
                    name: t.name.clone(),
                    type_name: t.type_name.clone(),
                    count: t.message_count,
                    serialization_format: t.serialization_format.clone(),
                })
                .collect(),
            damage: reader.damage().to_vec(),
        }
    }
}

/// `1.5 MiB`-style sizes, as `ros2 bag info` prints them.
fn human_size(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit < UNITS.len() - 1 {
        value /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{value:.1} {}", UNITS[unit])
    }
}

/// `Mon dd yyyy hh:mm:ss.nnnnnnnnn (sec.nsec)` in UTC (ros2 prints local time).
fn format_time(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let nanos = ns % 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days);
    const MONTHS: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    format!(
        "{} {:>2} {} {:02}:{:02}:{:02}.{:09} UTC ({}.{:09})",
        MONTHS[(m - 1) as usize],
        d,
        y,
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60,
        nanos,
        secs,
        nanos
    )
}

/// Days since 1970-01-01 to (year, month, day), proleptic Gregorian (H. Hinnant's method).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

impl fmt::Display for BagInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const PAD: &str = "                   ";
        for (i, file) in self.files.iter().enumerate() {
            let name = file
                .path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| file.path.display().to_string());
            if i == 0 {
                writeln!(f, "Files:             {name}")?;
            } else {
                writeln!(f, "{PAD}{name}")?;
            }
        }
        writeln!(f, "Bag size:          {}", human_size(self.size))?;
        writeln!(f, "Storage id:        {}", self.storage_id)?;
        writeln!(
            f,
            "Duration:          {}.{:09}s",
            self.duration_ns / 1_000_000_000,
            self.duration_ns % 1_000_000_000
        )?;
        match (self.start_ns, self.end_ns) {
            (Some(s), Some(e)) => {
                writeln!(f, "Start:             {}", format_time(s))?;
                writeln!(f, "End:               {}", format_time(e))?;
            }
            _ => {
                writeln!(f, "Start:             -")?;
                writeln!(f, "End:               -")?;
            }
        }
        writeln!(f, "Messages:          {}", self.message_count)?;
        let name_w = self.topics.iter().map(|t| t.name.len()).max().unwrap_or(0);
        let type_w = self
            .topics
            .iter()
            .map(|t| t.type_name.len())
            .max()
            .unwrap_or(0);
        let count_w = self
            .topics
            .iter()
            .map(|t| t.count.to_string().len())
            .max()
            .unwrap_or(0);
        if self.topics.is_empty() {
            writeln!(f, "Topic information: ")?;
        }
        for (i, t) in self.topics.iter().enumerate() {
            let lead = if i == 0 { "Topic information: " } else { PAD };
            writeln!(
                f,
                "{lead}Topic: {:<name_w$} | Type: {:<type_w$} | Count: {:<count_w$} | Serialization Format: {}",
                t.name, t.type_name, t.count, t.serialization_format
            )?;
        }
        if !self.damage.is_empty() {
            writeln!(f, "Damage:            {} problem(s)", self.damage.len())?;
            for d in &self.damage {
                writeln!(f, "{PAD}{d}")?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_times_and_sizes() {
        assert_eq!(
            format_time(1_700_000_000_123_456_789),
            "Nov 14 2023 22:13:20.123456789 UTC (1700000000.123456789)"
        );
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(human_size(512), "512 B");
        assert_eq!(human_size(1536), "1.5 KiB");
        assert_eq!(human_size(3 * 1024 * 1024), "3.0 MiB");
    }
}
