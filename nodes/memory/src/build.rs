//! Building a store from records in one go (the offline `memory build` step).
//!
//! Records from training bags will come through here once the bag extraction exists;
//! today the `memory_build` binary feeds it a JSON-lines file.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use crate::record::{ExperienceRecord, DEFAULT_HISTORY_DIM};
use crate::store::{ExperienceStore, OpenOptions, StoreError};

/// How to build.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildOptions {
    /// History values per key.
    pub history_dim: usize,
    /// Replace an existing file at the output path.
    pub overwrite: bool,
}

impl Default for BuildOptions {
    fn default() -> Self {
        Self {
            history_dim: DEFAULT_HISTORY_DIM,
            overwrite: false,
        }
    }
}

/// Writes `records` into a new store at `path`, all or nothing: the store is built in a
/// temporary file beside `path` and renamed over it only when complete. Returns the
/// number of records.
///
/// ```
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// use agent_driver_memory::{build_store, BuildOptions, ExperienceStore, OpenOptions};
/// let dir = tempfile::tempdir()?;
/// let out = dir.path().join("memory.sqlite");
/// assert_eq!(build_store(Vec::new(), &out, BuildOptions::default())?, 0);
/// assert!(ExperienceStore::open(&out, OpenOptions::default())?.is_empty());
/// # Ok(()) }
/// ```
pub fn build_store(
    records: impl IntoIterator<Item = ExperienceRecord>,
    path: &Path,
    opts: BuildOptions,
) -> Result<usize, StoreError> {
    if path.exists() && !opts.overwrite {
        return Err(StoreError::Exists {
            path: path.to_path_buf(),
        });
    }
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".building");
    let tmp = path.with_file_name(tmp_name);
    remove_db_files(&tmp)?;
    let result = (|| {
        let store = ExperienceStore::open(
            &tmp,
            OpenOptions {
                create_if_missing: true,
                history_dim: opts.history_dim,
            },
        )?;
        let records: Vec<ExperienceRecord> = records.into_iter().collect();
        store.insert_many(&records)?;
        Ok(records.len())
    })();
    // The store is closed here (its last connection checkpoints and removes the WAL),
    // so only the main file is renamed.
    match result {
        Ok(n) => {
            remove_db_files(path)?;
            std::fs::rename(&tmp, path).map_err(|source| StoreError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            Ok(n)
        }
        Err(e) => {
            let _ = remove_db_files(&tmp);
            Err(e)
        }
    }
}

fn remove_db_files(path: &Path) -> Result<(), StoreError> {
    for suffix in ["", "-wal", "-shm"] {
        let mut name = path.as_os_str().to_os_string();
        name.push(suffix);
        let p = PathBuf::from(name);
        if p.exists() {
            std::fs::remove_file(&p).map_err(|source| StoreError::Io { path: p, source })?;
        }
    }
    Ok(())
}

/// A JSON-lines input that does not parse.
#[derive(Debug, thiserror::Error)]
#[error("{}:{line}: {message}", path.display())]
pub struct JsonlError {
    /// The file.
    pub path: PathBuf,
    /// 1-based line.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// Reads one [`ExperienceRecord`] per non-empty line (`#` lines are comments), checking
/// each against `history_dim`; errors name the line.
pub fn read_jsonl(path: &Path, history_dim: usize) -> Result<Vec<ExperienceRecord>, JsonlError> {
    let err = |line, message: String| JsonlError {
        path: path.to_path_buf(),
        line,
        message,
    };
    let file = std::fs::File::open(path).map_err(|e| err(0, e.to_string()))?;
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| err(i + 1, e.to_string()))?;
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let r: ExperienceRecord = serde_json::from_str(t).map_err(|e| err(i + 1, e.to_string()))?;
        r.validate(history_dim)
            .map_err(|e| err(i + 1, e.to_string()))?;
        out.push(r);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{ExperienceKey, Waypoint};
    use crate::search::SearchConfig;

    fn record(v: f64) -> ExperienceRecord {
        ExperienceRecord {
            key: ExperienceKey {
                ego: vec![v; 9],
                goal: vec![1.0, 0.0, 0.0],
                history: vec![0.0; 10],
            },
            description: format!("d{v}"),
            driving_plan: "TURN RIGHT".into(),
            trajectory: vec![Waypoint::default(); 6],
            source_bag: "b".into(),
            source_stamp_ns: 5,
        }
    }

    #[test]
    fn builds_then_refuses_to_overwrite_unless_asked() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("m.sqlite");
        assert_eq!(
            build_store(
                (0..4).map(|i| record(i as f64)),
                &out,
                BuildOptions::default()
            )
            .unwrap(),
            4
        );
        let err = build_store(vec![record(9.0)], &out, BuildOptions::default()).unwrap_err();
        assert!(matches!(err, StoreError::Exists { .. }));
        let opts = BuildOptions {
            overwrite: true,
            ..BuildOptions::default()
        };
        assert_eq!(build_store(vec![record(9.0)], &out, opts).unwrap(), 1);
        let store = ExperienceStore::open(&out, OpenOptions::default()).unwrap();
        assert_eq!(store.len(), 1);
        let hit = &store
            .search(&record(9.0).key, 1, &SearchConfig::default())
            .unwrap()[0];
        assert_eq!(hit.payload.description, "d9");
        // No temporary or WAL files are left beside it after the store closes.
        drop(store);
        let mut names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names, ["m.sqlite"]);
    }

    #[test]
    fn a_bad_record_leaves_no_output() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("m.sqlite");
        let mut bad = record(1.0);
        bad.key.goal = vec![1.0];
        let err = build_store(vec![record(0.0), bad], &out, BuildOptions::default()).unwrap_err();
        assert!(err.to_string().contains("#1"), "{err}");
        assert!(!out.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn jsonl_errors_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.jsonl");
        let good = serde_json::to_string(&record(1.0)).unwrap();
        let mut short = record(2.0);
        short.key.history.pop();
        let short = serde_json::to_string(&short).unwrap();
        std::fs::write(&p, format!("# comment\n{good}\n\n{short}\n")).unwrap();
        let err = read_jsonl(&p, 10).unwrap_err();
        assert_eq!(err.line, 4);
        assert!(
            err.to_string()
                .ends_with(":4: history has 9 values, expected 10"),
            "{err}"
        );
        std::fs::write(&p, format!("{good}\n{{not json\n")).unwrap();
        assert_eq!(read_jsonl(&p, 10).unwrap_err().line, 2);
        std::fs::write(&p, format!("{good}\n{good}\n")).unwrap();
        assert_eq!(read_jsonl(&p, 10).unwrap().len(), 2);
    }
}
