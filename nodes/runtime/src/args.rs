//! `--ros-args` parsing, as `ros2 run` and `ros2 launch` pass it.
//!
//! ROS arguments sit between `--ros-args` and an optional `--`; there may be several
//! such blocks. Everything else is returned untouched for the node's own CLI parser.
//!
//! Parameter precedence follows rcl/rclcpp: every source (`--params-file`, `-p`) writes
//! into a table keyed by node-name pattern (`-p` without a node prefix writes to `/**`),
//! later sources overwriting earlier ones under the same key. For a node, the matching
//! keys are then applied in the order of their sorted names (std::map order in rclcpp),
//! which puts wildcards such as `/**` before a node's own name: a node-specific value
//! wins over a wildcard one wherever it was given.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::value::ParamValue;

/// A malformed `--ros-args` command line or parameter file.
#[derive(Debug, Error, PartialEq)]
pub enum ArgsError {
    /// A flag that needs a value was last on the command line (or followed by `--`).
    #[error("ROS argument {flag} needs a value")]
    MissingValue {
        /// The flag, e.g. `--params-file`.
        flag: String,
    },
    /// `-p` / `--param` rule that is not `name:=value` or whose value is not valid.
    #[error("bad parameter rule {rule:?}: {reason}")]
    BadParamRule {
        /// The rule as given.
        rule: String,
        /// What is wrong with it.
        reason: String,
    },
    /// `-r` / `--remap` rule that is not `from:=to`.
    #[error("bad remap rule {rule:?}: {reason}")]
    BadRemapRule {
        /// The rule as given.
        rule: String,
        /// What is wrong with it.
        reason: String,
    },
    /// `--log-level` value that is not a level.
    #[error(
        "bad log level {value:?}: expected debug, info, warn, error, fatal or unset, optionally as name:=level"
    )]
    BadLogLevel {
        /// The value as given.
        value: String,
    },
    /// A `--params-file` that cannot be read or is not a ROS 2 parameter file.
    #[error("parameter file {path}: {reason}")]
    ParamsFile {
        /// The file as given.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

/// A ROS log severity as `--log-level` spells it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum LogLevel {
    /// `debug`
    Debug,
    /// `info`
    Info,
    /// `warn`
    Warn,
    /// `error`
    Error,
    /// `fatal` (tracing has no such level; it maps to error)
    Fatal,
    /// `unset`: use the default
    Unset,
}

impl LogLevel {
    /// Parses `debug`, `INFO`, `Warn`... (case-insensitive, `warning` accepted).
    pub fn parse(s: &str) -> Option<LogLevel> {
        Some(match s.to_ascii_lowercase().as_str() {
            "debug" => LogLevel::Debug,
            "info" => LogLevel::Info,
            "warn" | "warning" => LogLevel::Warn,
            "error" => LogLevel::Error,
            "fatal" => LogLevel::Fatal,
            "unset" => LogLevel::Unset,
            _ => return None,
        })
    }

    /// The `tracing` filter directive word for this level (`None` for `unset`).
    pub fn directive(self) -> Option<&'static str> {
        match self {
            LogLevel::Debug => Some("debug"),
            LogLevel::Info => Some("info"),
            LogLevel::Warn => Some("warn"),
            LogLevel::Error | LogLevel::Fatal => Some("error"),
            LogLevel::Unset => None,
        }
    }
}

/// Where a parameter value came from, for error messages.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ParamOrigin {
    /// A `--params-file`.
    File(PathBuf),
    /// A `-p` / `--param` rule on the command line.
    CommandLine,
    /// The node's own section of a `--params-file` (its exact name, no wildcard): a
    /// name there that the node does not declare is an error, not a warning.
    NodeFile(PathBuf),
}

impl fmt::Display for ParamOrigin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamOrigin::File(p) | ParamOrigin::NodeFile(p) => {
                write!(f, "parameter file {}", p.display())
            }
            ParamOrigin::CommandLine => f.write_str("command line -p"),
        }
    }
}

/// One parameter value for the nodes whose name matches `node_pattern`.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamEntry {
    /// Fully qualified node name or a glob (`/**`, `/ns/*`), always with a leading `/`.
    pub node_pattern: String,
    /// Parameter name, nested YAML keys joined with `.`.
    pub name: String,
    /// The value.
    pub value: ParamValue,
    /// Where it came from.
    pub origin: ParamOrigin,
}

/// Which names a remap rule applies to (`rostopic://` / `rosservice://` prefixes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RemapKind {
    /// Topics and services (no prefix).
    Any,
    /// Only topics (`rostopic://from:=to`).
    Topic,
    /// Only services (`rosservice://from:=to`).
    Service,
}

/// One `-r [node:]from:=to` rule. `from` may be `__node` or `__ns`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RemapRule {
    /// Only for the node with this name (`node:from:=to`), or every node.
    pub node: Option<String>,
    /// The name to replace (as written: relative, absolute or `~/...`).
    pub from: String,
    /// Its replacement.
    pub to: String,
    /// Topics, services or both.
    pub kind: RemapKind,
}

/// Everything `--ros-args` said, ready for the node wrapper.
#[derive(Clone, Debug, PartialEq)]
pub struct RosArgs {
    /// Parameter values from files and `-p`, in command-line order.
    pub params: Vec<ParamEntry>,
    /// Remap rules in command-line order (the first matching rule wins).
    pub remaps: Vec<RemapRule>,
    /// `--log-level LEVEL`.
    pub log_level: Option<LogLevel>,
    /// `--log-level name:=LEVEL`, in order.
    pub logger_levels: Vec<(String, LogLevel)>,
    /// `-e` / `--enclave` (accepted; security is not enabled by this runtime).
    pub enclave: Option<String>,
    /// `--enable-rosout-logs` (default) / `--disable-rosout-logs`.
    pub rosout_logs: bool,
    /// `--enable-stdout-logs` (default) / `--disable-stdout-logs`.
    pub stdout_logs: bool,
    /// `--enable-external-lib-logs` (default) / `--disable-external-lib-logs`.
    pub external_lib_logs: bool,
    /// ROS arguments this runtime does not know; they are ignored with a warning.
    pub ignored: Vec<String>,
}

impl Default for RosArgs {
    fn default() -> Self {
        RosArgs {
            params: Vec::new(),
            remaps: Vec::new(),
            log_level: None,
            logger_levels: Vec::new(),
            enclave: None,
            rosout_logs: true,
            stdout_logs: true,
            external_lib_logs: true,
            ignored: Vec::new(),
        }
    }
}

impl RosArgs {
    /// Parses a full command line (`argv[0]` first). Returns the ROS arguments and the
    /// remaining arguments (with `argv[0]`), in order, for the node's own parser.
    ///
    /// ```
    /// use agent_driver_runtime::args::RosArgs;
    /// let (ros, rest) = RosArgs::parse([
    ///     "planner", "--model", "x", "--ros-args", "-p", "alpha:=0.5", "-r", "__ns:=/car", "--", "-v",
    /// ]).unwrap();
    /// assert_eq!(rest, ["planner", "--model", "x", "-v"]);
    /// assert_eq!(ros.params[0].name, "alpha");
    /// assert_eq!(ros.remaps[0].to, "/car");
    /// ```
    pub fn parse<I, S>(argv: I) -> Result<(RosArgs, Vec<String>), ArgsError>
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        let argv: Vec<String> = argv.into_iter().map(Into::into).collect();
        let mut out = RosArgs::default();
        let mut rest = Vec::new();
        let mut in_ros = false;
        let mut i = 0;
        while i < argv.len() {
            let arg = argv[i].as_str();
            i += 1;
            if arg == "--ros-args" {
                in_ros = true;
                continue;
            }
            if !in_ros {
                rest.push(arg.to_owned());
                continue;
            }
            if arg == "--" {
                in_ros = false;
                continue;
            }
            // Flags taking a value: `-p x:=1` and also `--param=x:=1`.
            let (flag, inline) = match arg.split_once('=') {
                Some((f, v)) if f.starts_with("--") && !f.contains(':') => (f, Some(v)),
                _ => (arg, None),
            };
            let takes_value = matches!(
                flag,
                "-p" | "--param"
                    | "--params-file"
                    | "-r"
                    | "--remap"
                    | "--log-level"
                    | "--log-config-file"
                    | "--log-file-name"
                    | "-e"
                    | "--enclave"
            );
            if !takes_value {
                match arg {
                    "--enable-rosout-logs" => out.rosout_logs = true,
                    "--disable-rosout-logs" => out.rosout_logs = false,
                    "--enable-stdout-logs" => out.stdout_logs = true,
                    "--disable-stdout-logs" => out.stdout_logs = false,
                    "--enable-external-lib-logs" => out.external_lib_logs = true,
                    "--disable-external-lib-logs" => out.external_lib_logs = false,
                    other => out.ignored.push(other.to_owned()),
                }
                continue;
            }
            let value = match inline {
                Some(v) => v.to_owned(),
                None => match argv.get(i) {
                    Some(v) if v != "--" && v != "--ros-args" => {
                        i += 1;
                        v.clone()
                    }
                    _ => {
                        return Err(ArgsError::MissingValue {
                            flag: flag.to_owned(),
                        })
                    }
                },
            };
            match flag {
                "-p" | "--param" => out.params.push(parse_param_rule(&value)?),
                "--params-file" => out.params.extend(load_params_file(Path::new(&value))?),
                "-r" | "--remap" => out.remaps.push(parse_remap_rule(&value)?),
                "--log-level" => match value.split_once(":=") {
                    Some((name, level)) if !name.is_empty() => {
                        let level =
                            LogLevel::parse(level).ok_or_else(|| ArgsError::BadLogLevel {
                                value: value.clone(),
                            })?;
                        out.logger_levels.push((name.to_owned(), level));
                    }
                    _ => {
                        out.log_level =
                            Some(
                                LogLevel::parse(&value).ok_or_else(|| ArgsError::BadLogLevel {
                                    value: value.clone(),
                                })?,
                            )
                    }
                },
                "-e" | "--enclave" => out.enclave = Some(value),
                // Accepted so launch files using them still start; not acted upon.
                _ => out.ignored.push(format!("{flag} {value}")),
            }
        }
        Ok((out, rest))
    }

    /// [`RosArgs::parse`] on this process's command line.
    pub fn from_env() -> Result<(RosArgs, Vec<String>), ArgsError> {
        Self::parse(std::env::args_os().map(|a| a.to_string_lossy().into_owned()))
    }

    /// The parameter values that apply to the node `node_fqn` (e.g. `/ns/planner`),
    /// after rcl's precedence rules (see the module docs). Keys are parameter names.
    pub fn params_for(&self, node_fqn: &str) -> BTreeMap<String, (ParamValue, ParamOrigin)> {
        // pattern -> name -> value; later entries overwrite earlier ones per pattern.
        let mut by_pattern: BTreeMap<&str, BTreeMap<&str, &ParamEntry>> = BTreeMap::new();
        for e in &self.params {
            by_pattern
                .entry(e.node_pattern.as_str())
                .or_default()
                .insert(e.name.as_str(), e);
        }
        let mut result = BTreeMap::new();
        for (pattern, entries) in by_pattern {
            if !node_pattern_matches(pattern, node_fqn) {
                continue;
            }
            let own = pattern == node_fqn;
            for (name, e) in entries {
                let origin = match &e.origin {
                    ParamOrigin::File(p) if own => ParamOrigin::NodeFile(p.clone()),
                    other => other.clone(),
                };
                result.insert(name.to_owned(), (e.value.clone(), origin));
            }
        }
        result
    }
}

/// Whether a params-file node key matches a fully qualified node name. `*` matches
/// within one name token, `**` across tokens (so `/**` matches every node).
pub fn node_pattern_matches(pattern: &str, node_fqn: &str) -> bool {
    fn rec(p: &[u8], s: &[u8]) -> bool {
        match p.first() {
            None => s.is_empty(),
            Some(b'*') if p.get(1) == Some(&b'*') => {
                let p = &p[2..];
                // `**/` may also match zero tokens, slash included (`/**/n` matches `/n`).
                if p.first() == Some(&b'/') && rec(&p[1..], s) {
                    return true;
                }
                (0..=s.len()).any(|k| rec(p, &s[k..]))
            }
            Some(b'*') => {
                let p = &p[1..];
                let mut k = 0;
                loop {
                    if rec(p, &s[k..]) {
                        return true;
                    }
                    if k == s.len() || s[k] == b'/' {
                        return false;
                    }
                    k += 1;
                }
            }
            Some(c) => s.first() == Some(c) && rec(&p[1..], &s[1..]),
        }
    }
    rec(pattern.as_bytes(), node_fqn.as_bytes())
}

fn normalize_node_key(key: &str) -> String {
    if key.starts_with('/') {
        key.to_owned()
    } else {
        format!("/{key}")
    }
}

/// Parses `name:=value` or `node:name:=value`.
fn parse_param_rule(rule: &str) -> Result<ParamEntry, ArgsError> {
    let bad = |reason: &str| ArgsError::BadParamRule {
        rule: rule.to_owned(),
        reason: reason.to_owned(),
    };
    let (lhs, value) = rule
        .split_once(":=")
        .ok_or_else(|| bad("expected name:=value"))?;
    let (node, name) = match lhs.split_once(':') {
        Some((node, name)) => (Some(node), name),
        None => (None, lhs),
    };
    if name.is_empty() {
        return Err(bad("the parameter name is empty"));
    }
    if node == Some("") {
        return Err(bad("the node name before ':' is empty"));
    }
    validate_param_name(name).map_err(|r| bad(&r))?;
    let value = ParamValue::parse_yaml_text(value).map_err(|r| bad(&r))?;
    Ok(ParamEntry {
        node_pattern: node.map_or_else(|| "/**".to_owned(), normalize_node_key),
        name: name.to_owned(),
        value,
        origin: ParamOrigin::CommandLine,
    })
}

/// Checks a parameter name: dot-separated tokens of `[A-Za-z0-9_]`, none empty.
pub(crate) fn validate_param_name(name: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err("the parameter name is empty".into());
    }
    for tok in name.split('.') {
        if tok.is_empty() {
            return Err(format!(
                "parameter name {name:?} has an empty part between dots"
            ));
        }
        if let Some(c) = tok
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return Err(format!(
                "parameter name {name:?} contains {c:?} (allowed: letters, digits, '_', '.')"
            ));
        }
    }
    Ok(())
}

/// Parses `[node:]from:=to` with optional `rostopic://` / `rosservice://` on `from`.
fn parse_remap_rule(rule: &str) -> Result<RemapRule, ArgsError> {
    let bad = |reason: &str| ArgsError::BadRemapRule {
        rule: rule.to_owned(),
        reason: reason.to_owned(),
    };
    let (lhs, to) = rule
        .split_once(":=")
        .ok_or_else(|| bad("expected from:=to"))?;
    let (kind, lhs) = if let Some(r) = lhs.strip_prefix("rostopic://") {
        (RemapKind::Topic, r)
    } else if let Some(r) = lhs.strip_prefix("rosservice://") {
        (RemapKind::Service, r)
    } else {
        (RemapKind::Any, lhs)
    };
    // `node:from` — a node prefix never contains '/', '~' or starts a URL.
    let (node, from) = match lhs.split_once(':') {
        Some((node, from)) => (Some(node.to_owned()), from),
        None => (None, lhs),
    };
    if node.as_deref() == Some("") {
        return Err(bad("the node name before ':' is empty"));
    }
    if from.is_empty() {
        return Err(bad("the name to remap is empty"));
    }
    if to.is_empty() {
        return Err(bad("the replacement name is empty"));
    }
    Ok(RemapRule {
        node,
        from: from.to_owned(),
        to: to.to_owned(),
        kind,
    })
}

/// Reads a ROS 2 parameter YAML file into entries, in file order.
pub fn load_params_file(path: &Path) -> Result<Vec<ParamEntry>, ArgsError> {
    let text = std::fs::read_to_string(path).map_err(|e| ArgsError::ParamsFile {
        path: path.to_owned(),
        reason: format!("cannot read: {e}"),
    })?;
    parse_params_yaml(&text, path)
}

/// Parses ROS 2 parameter YAML (`node:` / `/ns/node:` / `/**:` then `ros__parameters:`;
/// namespace keys may also be nested above the node key). `path` is only used for
/// messages and [`ParamOrigin`].
pub fn parse_params_yaml(text: &str, path: &Path) -> Result<Vec<ParamEntry>, ArgsError> {
    let err = |reason: String| ArgsError::ParamsFile {
        path: path.to_owned(),
        reason,
    };
    let doc: serde_yaml::Value =
        serde_yaml::from_str(text).map_err(|e| err(format!("not valid YAML: {e}")))?;
    let mut out = Vec::new();
    match doc {
        serde_yaml::Value::Null => {}
        serde_yaml::Value::Mapping(m) => walk_nodes(&m, &[], path, &mut out).map_err(err)?,
        _ => {
            return Err(err(
                "expected a mapping of node names to `ros__parameters:`".into(),
            ))
        }
    }
    Ok(out)
}

fn key_str(k: &serde_yaml::Value) -> Result<String, String> {
    match k {
        serde_yaml::Value::String(s) => Ok(s.clone()),
        serde_yaml::Value::Number(n) => Ok(n.to_string()),
        serde_yaml::Value::Bool(b) => Ok(b.to_string()),
        other => Err(format!("key {other:?} is not a string")),
    }
}

fn walk_nodes(
    m: &serde_yaml::Mapping,
    path: &[String],
    file: &Path,
    out: &mut Vec<ParamEntry>,
) -> Result<(), String> {
    for (k, v) in m {
        let key = key_str(k)?;
        if key == "ros__parameters" {
            if path.is_empty() {
                return Err("`ros__parameters` must be under a node name".into());
            }
            let node = format!(
                "/{}",
                path.iter()
                    .map(|p| p.trim_matches('/'))
                    .filter(|p| !p.is_empty())
                    .collect::<Vec<_>>()
                    .join("/")
            );
            match v {
                serde_yaml::Value::Mapping(params) => flatten_params(params, "", &node, file, out)?,
                serde_yaml::Value::Null => {}
                _ => return Err(format!("`ros__parameters` of {node} is not a mapping")),
            }
        } else {
            match v {
                serde_yaml::Value::Mapping(inner) => {
                    let mut p = path.to_vec();
                    p.push(key);
                    walk_nodes(inner, &p, file, out)?;
                }
                _ => {
                    return Err(format!(
                        "{key:?} is not followed by `ros__parameters:` (every node needs it)"
                    ))
                }
            }
        }
    }
    Ok(())
}

fn flatten_params(
    m: &serde_yaml::Mapping,
    prefix: &str,
    node: &str,
    file: &Path,
    out: &mut Vec<ParamEntry>,
) -> Result<(), String> {
    for (k, v) in m {
        let key = key_str(k)?;
        let name = if prefix.is_empty() {
            key
        } else {
            format!("{prefix}.{key}")
        };
        if let serde_yaml::Value::Mapping(inner) = v {
            flatten_params(inner, &name, node, file, out)?;
            continue;
        }
        validate_param_name(&name).map_err(|r| format!("node {node}: {r}"))?;
        let value = ParamValue::from_yaml(v)
            .map_err(|r| format!("node {node}, parameter {name:?}: {r}"))?;
        out.push(ParamEntry {
            node_pattern: node.to_owned(),
            name,
            value,
            origin: ParamOrigin::File(file.to_owned()),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(v: &[&str]) -> Result<(RosArgs, Vec<String>), ArgsError> {
        RosArgs::parse(v.iter().copied())
    }

    #[test]
    fn non_ros_args_pass_through_in_order() {
        let (ros, rest) = parse(&[
            "exe",
            "--a",
            "1",
            "--ros-args",
            "--log-level",
            "debug",
            "--",
            "--b",
            "--ros-args",
            "-p",
            "x:=1",
            "--",
            "tail",
        ])
        .unwrap();
        assert_eq!(rest, ["exe", "--a", "1", "--b", "tail"]);
        assert_eq!(ros.log_level, Some(LogLevel::Debug));
        assert_eq!(ros.params.len(), 1);
    }

    #[test]
    fn ros_args_run_to_the_end_without_double_dash() {
        let (ros, rest) = parse(&["exe", "--ros-args", "-r", "a:=b", "-p", "n:=hi"]).unwrap();
        assert_eq!(rest, ["exe"]);
        assert_eq!(ros.remaps.len(), 1);
        assert_eq!(ros.params[0].value, ParamValue::String("hi".into()));
    }

    #[test]
    fn a_double_dash_outside_ros_args_is_the_nodes() {
        let (_, rest) = parse(&["exe", "--", "x"]).unwrap();
        assert_eq!(rest, ["exe", "--", "x"]);
    }

    #[test]
    fn param_rules_parse_node_prefix_and_yaml_value() {
        let (ros, _) = parse(&[
            "exe",
            "--ros-args",
            "-p",
            "alpha:=0.5",
            "--param",
            "planner:names:=[a, b]",
            "-p",
            "flag:=true",
            "-p",
            "nested.depth:=3",
        ])
        .unwrap();
        let p = &ros.params;
        assert_eq!(p[0].node_pattern, "/**");
        assert_eq!(p[0].value, ParamValue::Double(0.5));
        assert_eq!(p[1].node_pattern, "/planner");
        assert_eq!(p[1].name, "names");
        assert_eq!(
            p[1].value,
            ParamValue::StringArray(vec!["a".into(), "b".into()])
        );
        assert_eq!(p[2].value, ParamValue::Bool(true));
        assert_eq!(p[3].name, "nested.depth");
        assert_eq!(p[3].value, ParamValue::Integer(3));
    }

    #[test]
    fn remap_rules_parse_specials_and_node_prefix() {
        let (ros, _) = parse(&[
            "exe",
            "--ros-args",
            "-r",
            "__ns:=/car",
            "-r",
            "__node:=brain",
            "-r",
            "planner:/in:=/out",
            "--remap",
            "rostopic://~/x:=y",
        ])
        .unwrap();
        let r = &ros.remaps;
        assert_eq!((r[0].from.as_str(), r[0].to.as_str()), ("__ns", "/car"));
        assert_eq!(r[1].from, "__node");
        assert_eq!(r[2].node.as_deref(), Some("planner"));
        assert_eq!(r[2].from, "/in");
        assert_eq!(r[3].kind, RemapKind::Topic);
        assert_eq!(r[3].from, "~/x");
    }

    #[test]
    fn log_levels_and_flags() {
        let (ros, _) = parse(&[
            "exe",
            "--ros-args",
            "--log-level",
            "WARN",
            "--log-level",
            "planner:=debug",
            "--disable-rosout-logs",
            "--disable-stdout-logs",
            "--disable-external-lib-logs",
            "-e",
            "/enc",
            "--log-config-file",
            "x.cfg",
        ])
        .unwrap();
        assert_eq!(ros.log_level, Some(LogLevel::Warn));
        assert_eq!(ros.logger_levels, [("planner".to_owned(), LogLevel::Debug)]);
        assert!(!ros.rosout_logs && !ros.stdout_logs && !ros.external_lib_logs);
        assert_eq!(ros.enclave.as_deref(), Some("/enc"));
        assert_eq!(ros.ignored, ["--log-config-file x.cfg"]);
    }

    #[test]
    fn unknown_ros_args_are_kept_as_ignored_not_errors() {
        let (ros, rest) = parse(&["exe", "--ros-args", "--frobnicate", "-x", "--", "y"]).unwrap();
        assert_eq!(ros.ignored, ["--frobnicate", "-x"]);
        assert_eq!(rest, ["exe", "y"]);
    }

    #[test]
    fn malformed_input_gives_typed_errors() {
        assert_eq!(
            parse(&["exe", "--ros-args", "-p"]).unwrap_err(),
            ArgsError::MissingValue { flag: "-p".into() }
        );
        assert_eq!(
            parse(&["exe", "--ros-args", "--params-file", "--"]).unwrap_err(),
            ArgsError::MissingValue {
                flag: "--params-file".into()
            }
        );
        assert!(matches!(
            parse(&["exe", "--ros-args", "-p", "novalue"]).unwrap_err(),
            ArgsError::BadParamRule { .. }
        ));
        assert!(matches!(
            parse(&["exe", "--ros-args", "-p", "a b:=1"]).unwrap_err(),
            ArgsError::BadParamRule { .. }
        ));
        assert!(matches!(
            parse(&["exe", "--ros-args", "-p", "x:=[1, a]"]).unwrap_err(),
            ArgsError::BadParamRule { .. }
        ));
        assert!(matches!(
            parse(&["exe", "--ros-args", "-r", "nope"]).unwrap_err(),
            ArgsError::BadRemapRule { .. }
        ));
        assert_eq!(
            parse(&["exe", "--ros-args", "--log-level", "loud"]).unwrap_err(),
            ArgsError::BadLogLevel {
                value: "loud".into()
            }
        );
        let e = parse(&["exe", "--ros-args", "--params-file", "/nonexistent/p.yaml"]).unwrap_err();
        assert!(e.to_string().contains("cannot read"), "{e}");
    }

    const FILE: &str = r#"
/**:
  ros__parameters:
    use_sim_time: true
    rate: 1
planner:
  ros__parameters:
    rate: 2
    llm:
      model: "qwen"
      temperature: 0.1
    stops: [a, b]
/car:
  planner:
    ros__parameters:
      rate: 3
/car/*:
  ros__parameters:
    wild: yes
"#;

    #[test]
    fn params_file_flattens_nested_keys_and_node_namespaces() {
        let e = parse_params_yaml(FILE, Path::new("p.yaml")).unwrap();
        let names: Vec<(&str, &str)> = e
            .iter()
            .map(|e| (e.node_pattern.as_str(), e.name.as_str()))
            .collect();
        assert_eq!(
            names,
            [
                ("/**", "use_sim_time"),
                ("/**", "rate"),
                ("/planner", "rate"),
                ("/planner", "llm.model"),
                ("/planner", "llm.temperature"),
                ("/planner", "stops"),
                ("/car/planner", "rate"),
                ("/car/*", "wild"),
            ]
        );
        assert_eq!(e[3].value, ParamValue::String("qwen".into()));
        assert_eq!(e[4].value, ParamValue::Double(0.1));
        // YAML 1.2: `yes` is a string, as serde_yaml reads it.
        assert_eq!(e[7].value, ParamValue::String("yes".into()));
    }

    #[test]
    fn bad_params_files_name_the_problem() {
        let e = parse_params_yaml("node:\n  rate: 1\n", Path::new("p.yaml")).unwrap_err();
        assert!(e.to_string().contains("ros__parameters"), "{e}");
        let e = parse_params_yaml("a: [1,\n", Path::new("p.yaml")).unwrap_err();
        assert!(e.to_string().contains("not valid YAML"), "{e}");
        let e = parse_params_yaml("- 1\n", Path::new("p.yaml")).unwrap_err();
        assert!(e.to_string().contains("mapping"), "{e}");
        let e = parse_params_yaml(
            "n:\n  ros__parameters:\n    x: [1, a]\n",
            Path::new("p.yaml"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("\"x\""), "{e}");
        let e =
            parse_params_yaml("n:\n  ros__parameters:\n    x:\n", Path::new("p.yaml")).unwrap_err();
        assert!(e.to_string().contains("no value"), "{e}");
    }

    #[test]
    fn node_patterns_match_like_rcl() {
        assert!(node_pattern_matches("/**", "/planner"));
        assert!(node_pattern_matches("/**", "/a/b/planner"));
        assert!(node_pattern_matches("/**/planner", "/planner"));
        assert!(node_pattern_matches("/**/planner", "/a/b/planner"));
        assert!(node_pattern_matches("/car/*", "/car/planner"));
        assert!(!node_pattern_matches("/car/*", "/car/x/planner"));
        assert!(node_pattern_matches("/planner", "/planner"));
        assert!(!node_pattern_matches("/planner", "/car/planner"));
        assert!(node_pattern_matches("/plan*", "/planner"));
    }

    #[test]
    fn precedence_node_specific_beats_wildcard_and_later_beats_earlier() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("p.yaml");
        std::fs::write(&f, FILE).unwrap();
        let f = f.to_str().unwrap();
        let (ros, _) = parse(&[
            "exe",
            "--ros-args",
            "--params-file",
            f,
            "-p",
            "rate:=9",
            "-p",
            "extra:=1",
            "-p",
            "planner:extra:=2",
            "-p",
            "extra:=3",
        ])
        .unwrap();
        let root = ros.params_for("/planner");
        // The file's node-specific value beats the later wildcard `-p rate:=9`, as in rclcpp.
        assert_eq!(root["rate"].0, ParamValue::Integer(2));
        assert_eq!(root["extra"].0, ParamValue::Integer(2));
        assert_eq!(root["use_sim_time"].0, ParamValue::Bool(true));
        // from the node's own section: an undeclared name there is an error
        assert_eq!(root["llm.model"].1, ParamOrigin::NodeFile(f.into()));
        assert_eq!(root["use_sim_time"].1, ParamOrigin::File(f.into()));
        let car = ros.params_for("/car/planner");
        assert_eq!(car["rate"].0, ParamValue::Integer(3));
        assert_eq!(car["extra"].0, ParamValue::Integer(3));
        assert_eq!(car["extra"].1, ParamOrigin::CommandLine);
        assert!(car.contains_key("wild"));
        assert!(!root.contains_key("wild"));
        let other = ros.params_for("/other");
        assert_eq!(other["rate"].0, ParamValue::Integer(9));
        // A second file overrides the first under the same node key.
        let f2 = dir.path().join("q.yaml");
        std::fs::write(&f2, "planner:\n  ros__parameters:\n    rate: 5\n").unwrap();
        let (ros, _) = parse(&[
            "exe",
            "--ros-args",
            "--params-file",
            f,
            "--params-file",
            f2.to_str().unwrap(),
        ])
        .unwrap();
        assert_eq!(ros.params_for("/planner")["rate"].0, ParamValue::Integer(5));
    }
}
