//! Where the defaults of path parameters live, so that a node started with no arguments
//! (`ros2 run agent_driver <exe>`) works from any directory.
//!
//! * Read-only data shipped with the package (commonsense rules, params files) is relative
//!   to the package's **share directory** ([`PathBase::Share`]):
//!   1. an ament install the executable belongs to: `<prefix>/lib/agent_driver/<exe>` with
//!      the marker `<prefix>/share/ament_index/resource_index/packages/agent_driver` gives
//!      `<prefix>/share/agent_driver`;
//!   2. the checkout the executable was built in: `<repo>/target/.../<exe>` gives `<repo>`
//!      (it holds `params/` as the share directory does);
//!   3. the first `AMENT_PREFIX_PATH` entry holding that marker, as ament_index finds it.
//!
//!   The executable's own location comes first, so its data matches it even when another
//!   install is sourced.
//! * Writable state (the experience store) is relative to the **state directory**
//!   `$ROS_HOME/agent_driver` ([`PathBase::State`]; `ROS_HOME` defaults to `~/.ros`).
//!
//! Only a parameter's *default* is resolved so (see
//! [`ParamSpec::path_default`](crate::params::ParamSpec::path_default)); a path given in
//! a params file or with `-p` keeps its meaning, relative ones relative to the working
//! directory.

use std::ffi::{OsStr, OsString};
use std::fmt;
use std::path::{Path, PathBuf};

use thiserror::Error;

/// The ament package name the executables are installed under.
pub const PACKAGE: &str = "agent_driver";

/// A base directory that could not be determined.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum PathError {
    /// No share directory was found.
    #[error(
        "cannot find the {PACKAGE} package data (share/{PACKAGE}); looked at {}",
        list(.looked)
    )]
    NoShareDir {
        /// The candidates that were looked at, in order.
        looked: Vec<PathBuf>,
    },
    /// Neither `ROS_HOME` nor `HOME` is set.
    #[error("neither ROS_HOME nor HOME is set, so there is no place for {PACKAGE}'s state")]
    NoRosHome,
}

fn list(paths: &[PathBuf]) -> String {
    if paths.is_empty() {
        return "nothing (no executable path and no AMENT_PREFIX_PATH)".into();
    }
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// What a relative path default is relative to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathBase {
    /// The package's read-only share directory (or the checkout).
    Share,
    /// The writable state directory `$ROS_HOME/agent_driver`.
    State,
}

impl fmt::Display for PathBase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PathBase::Share => write!(f, "share/{PACKAGE}"),
            PathBase::State => write!(f, "$ROS_HOME/{PACKAGE}"),
        }
    }
}

/// The package's share and state directories, located once.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PackageDirs {
    share: Result<PathBuf, PathError>,
    state: Result<PathBuf, PathError>,
}

impl PackageDirs {
    /// Locates both from this process: its executable, `AMENT_PREFIX_PATH`, `ROS_HOME`
    /// and `HOME`.
    pub fn from_env() -> PackageDirs {
        let exe = std::env::current_exe().ok();
        PackageDirs::locate(exe.as_deref(), |k| std::env::var_os(k))
    }

    /// Locates both from an executable path and an environment `lookup` (for tests and
    /// for programs that compute the directories of another process).
    pub fn locate(exe: Option<&Path>, lookup: impl Fn(&str) -> Option<OsString>) -> PackageDirs {
        let ament = lookup("AMENT_PREFIX_PATH");
        PackageDirs {
            share: find_share_dir(exe, ament.as_deref()),
            state: ros_home(&lookup)
                .map(|h| h.join(PACKAGE))
                .ok_or(PathError::NoRosHome),
        }
    }

    /// Fixed directories (for tests).
    pub fn fixed(share: impl Into<PathBuf>, state: impl Into<PathBuf>) -> PackageDirs {
        PackageDirs {
            share: Ok(share.into()),
            state: Ok(state.into()),
        }
    }

    /// The read-only share directory (`<prefix>/share/agent_driver`, or the checkout).
    pub fn share_dir(&self) -> Result<&Path, PathError> {
        self.share.as_deref().map_err(Clone::clone)
    }

    /// The writable state directory, `$ROS_HOME/agent_driver`.
    pub fn state_dir(&self) -> Result<&Path, PathError> {
        self.state.as_deref().map_err(Clone::clone)
    }

    /// `path` resolved against `base`; an absolute `path` is returned as it is.
    pub fn resolve(&self, base: PathBase, path: impl AsRef<Path>) -> Result<PathBuf, PathError> {
        let path = path.as_ref();
        if path.is_absolute() {
            return Ok(path.to_path_buf());
        }
        let dir = match base {
            PathBase::Share => self.share_dir()?,
            PathBase::State => self.state_dir()?,
        };
        Ok(dir.join(path))
    }
}

/// `$ROS_HOME` (a leading `~` expanded), else `$HOME/.ros`, as ROS 2 places its own
/// state (logs); `None` when neither variable is set.
pub fn ros_home(lookup: impl Fn(&str) -> Option<OsString>) -> Option<PathBuf> {
    let home = lookup("HOME").filter(|h| !h.is_empty()).map(PathBuf::from);
    match lookup("ROS_HOME").filter(|h| !h.is_empty()) {
        Some(r) => {
            let r = PathBuf::from(r);
            match r.strip_prefix("~") {
                Ok(rest) => home.map(|h| h.join(rest)).or(Some(r)),
                Err(_) => Some(r),
            }
        }
        None => home.map(|h| h.join(".ros")),
    }
}

/// Whether `prefix` holds the ament index marker of [`PACKAGE`] and its share directory.
fn is_install_prefix(prefix: &Path) -> bool {
    prefix
        .join("share/ament_index/resource_index/packages")
        .join(PACKAGE)
        .is_file()
        && prefix.join("share").join(PACKAGE).is_dir()
}

/// The checkout an executable under `<repo>/target/...` was built in: the parent of
/// the nearest `target` ancestor, if it has a `Cargo.toml` and a `params/` directory.
fn checkout_of(exe: &Path) -> Option<PathBuf> {
    exe.ancestors()
        .skip(1)
        .find(|a| a.file_name() == Some(OsStr::new("target")))
        .and_then(Path::parent)
        .filter(|repo| repo.join("Cargo.toml").is_file() && repo.join("params").is_dir())
        .map(Path::to_path_buf)
}

/// The share directory for executable `exe` and an `AMENT_PREFIX_PATH` value, in the
/// order the [module docs](self) give; on failure, every candidate looked at.
pub fn find_share_dir(
    exe: Option<&Path>,
    ament_prefix_path: Option<&OsStr>,
) -> Result<PathBuf, PathError> {
    let mut looked = Vec::new();
    if let Some(exe) = exe {
        // <prefix>/lib/agent_driver/<exe>
        let lib_pkg = exe.parent();
        if let Some(prefix) = lib_pkg
            .filter(|d| d.file_name() == Some(OsStr::new(PACKAGE)))
            .and_then(Path::parent)
            .filter(|d| d.file_name() == Some(OsStr::new("lib")))
            .and_then(Path::parent)
        {
            if is_install_prefix(prefix) {
                return Ok(prefix.join("share").join(PACKAGE));
            }
            looked.push(prefix.join("share").join(PACKAGE));
        }
        if let Some(repo) = checkout_of(exe) {
            return Ok(repo);
        }
        looked.push(exe.to_path_buf());
    }
    for prefix in ament_prefix_path
        .map(std::env::split_paths)
        .into_iter()
        .flatten()
        .filter(|p| !p.as_os_str().is_empty())
    {
        if is_install_prefix(&prefix) {
            return Ok(prefix.join("share").join(PACKAGE));
        }
        looked.push(prefix.join("share").join(PACKAGE));
    }
    Err(PathError::NoShareDir { looked })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;
    use std::fs;

    fn install(prefix: &Path, exe: &str) -> PathBuf {
        fs::create_dir_all(prefix.join("share/ament_index/resource_index/packages")).unwrap();
        fs::write(
            prefix.join("share/ament_index/resource_index/packages/agent_driver"),
            "",
        )
        .unwrap();
        fs::create_dir_all(prefix.join("share/agent_driver/params")).unwrap();
        fs::create_dir_all(prefix.join("lib/agent_driver")).unwrap();
        let exe = prefix.join("lib/agent_driver").join(exe);
        fs::write(&exe, "").unwrap();
        exe
    }

    fn checkout(repo: &Path) -> PathBuf {
        fs::create_dir_all(repo.join("params/commonsense")).unwrap();
        fs::write(repo.join("Cargo.toml"), "[workspace]\n").unwrap();
        let bin = repo.join("target/rustdds-patched/debug");
        fs::create_dir_all(&bin).unwrap();
        bin.join("memory_service")
    }

    fn vars(v: &[(&str, &str)]) -> impl Fn(&str) -> Option<OsString> {
        let m: HashMap<String, OsString> =
            v.iter().map(|(k, v)| ((*k).into(), (*v).into())).collect();
        move |k| m.get(k).cloned()
    }

    #[test]
    fn an_installed_executable_finds_its_own_prefix() {
        let t = tempfile::tempdir().unwrap();
        let exe = install(&t.path().join("a"), "memory_service");
        let other = t.path().join("b");
        install(&other, "memory_service");
        // another sourced install does not win over the executable's own
        let ament = std::env::join_paths([&other]).unwrap();
        assert_eq!(
            find_share_dir(Some(&exe), Some(&ament)).unwrap(),
            t.path().join("a/share/agent_driver")
        );
    }

    #[test]
    fn a_checkout_build_finds_the_checkout() {
        let t = tempfile::tempdir().unwrap();
        let exe = checkout(t.path());
        assert_eq!(find_share_dir(Some(&exe), None).unwrap(), t.path());
        // test binaries one level deeper too
        let deps = t.path().join("target/debug/deps/runtime-0123");
        assert_eq!(find_share_dir(Some(&deps), None).unwrap(), t.path());
    }

    #[test]
    fn a_target_dir_without_params_is_not_a_checkout() {
        let t = tempfile::tempdir().unwrap();
        fs::create_dir_all(t.path().join("target/debug")).unwrap();
        fs::write(t.path().join("Cargo.toml"), "").unwrap();
        let exe = t.path().join("target/debug/memory_service");
        let err = find_share_dir(Some(&exe), None).unwrap_err();
        assert_eq!(
            err,
            PathError::NoShareDir {
                looked: vec![exe.clone()]
            }
        );
    }

    #[test]
    fn ament_prefix_path_is_searched_in_order_for_the_marker() {
        let t = tempfile::tempdir().unwrap();
        let empty = t.path().join("empty");
        fs::create_dir_all(empty.join("share/agent_driver")).unwrap(); // no marker
        let first = t.path().join("first");
        let second = t.path().join("second");
        install(&first, "x");
        install(&second, "x");
        let ament = std::env::join_paths([&empty, &first, &second]).unwrap();
        // an executable elsewhere (e.g. copied to /usr/local/bin)
        let exe = t.path().join("bin/memory_service");
        assert_eq!(
            find_share_dir(Some(&exe), Some(&ament)).unwrap(),
            first.join("share/agent_driver")
        );
    }

    #[test]
    fn a_lib_dir_without_the_marker_is_reported_with_every_candidate() {
        let t = tempfile::tempdir().unwrap();
        let prefix = t.path().join("p");
        fs::create_dir_all(prefix.join("lib/agent_driver")).unwrap();
        let exe = prefix.join("lib/agent_driver/tool_server");
        let ament = OsString::from(format!(":{}", t.path().join("q").display()));
        let err = find_share_dir(Some(&exe), Some(&ament)).unwrap_err();
        assert_eq!(
            err,
            PathError::NoShareDir {
                looked: vec![
                    prefix.join("share/agent_driver"),
                    exe.clone(),
                    t.path().join("q/share/agent_driver"),
                ]
            }
        );
        let text = err.to_string();
        assert!(text.contains("share/agent_driver") && text.contains("tool_server"));
        assert!(find_share_dir(None, None)
            .unwrap_err()
            .to_string()
            .contains("no executable path"));
    }

    #[test]
    fn ros_home_follows_ros() {
        assert_eq!(
            ros_home(vars(&[("HOME", "/home/u")])),
            Some(PathBuf::from("/home/u/.ros"))
        );
        assert_eq!(
            ros_home(vars(&[("HOME", "/home/u"), ("ROS_HOME", "/data/ros")])),
            Some(PathBuf::from("/data/ros"))
        );
        assert_eq!(
            ros_home(vars(&[("HOME", "/home/u"), ("ROS_HOME", "~/r")])),
            Some(PathBuf::from("/home/u/r"))
        );
        assert_eq!(
            ros_home(vars(&[("HOME", "/home/u"), ("ROS_HOME", "")])),
            Some(PathBuf::from("/home/u/.ros"))
        );
        assert_eq!(ros_home(vars(&[])), None);
    }

    #[test]
    fn resolve_joins_relative_defaults_and_keeps_absolute_ones() {
        let t = tempfile::tempdir().unwrap();
        let exe = install(t.path(), "memory_service");
        let dirs = PackageDirs::locate(Some(&exe), vars(&[("ROS_HOME", "/r")]));
        assert_eq!(
            dirs.resolve(PathBase::Share, "params/commonsense").unwrap(),
            t.path().join("share/agent_driver/params/commonsense")
        );
        assert_eq!(
            dirs.resolve(PathBase::State, "experience.sqlite").unwrap(),
            PathBuf::from("/r/agent_driver/experience.sqlite")
        );
        assert_eq!(
            dirs.resolve(PathBase::State, "/abs/x.sqlite").unwrap(),
            PathBuf::from("/abs/x.sqlite")
        );
        let none = PackageDirs::locate(None, vars(&[]));
        assert_eq!(
            none.resolve(PathBase::State, "x").unwrap_err(),
            PathError::NoRosHome
        );
        assert!(matches!(
            none.resolve(PathBase::Share, "x").unwrap_err(),
            PathError::NoShareDir { .. }
        ));
    }
}
