//! `agent_driver launch`: the node graph without ROS 2's launch system.
//!
//! Starts the seven node executables as separate processes with exactly the arguments
//! `ros2 launch agent_driver agent_driver.launch.py` gives them
//! (`--ros-args --params-file <params>/<node>.yaml`, plus the user's `-p` / `-r` rules
//! and `--log-level`), and supervises them with [`supervisor::Supervisor`]: a node that
//! dies is reported (exit code or signal, its last stderr lines) and restarted with
//! exponential backoff, a bounded number of times per window; SIGINT / SIGTERM stop
//! them all (SIGINT, then SIGKILL after a grace period).
//!
//! The supervisor is a library of its own so that other commands (the demo, which also
//! runs the bag player and recorder) reuse it:
//!
//! ```no_run
//! use agent_driver_launcher::{node_specs, LaunchArgs};
//! use agent_driver_launcher::supervisor::{stop_on_signals, Supervisor};
//! use clap::Parser;
//!
//! #[derive(Parser)]
//! struct Cli {
//!     #[command(flatten)]
//!     launch: LaunchArgs,
//! }
//!
//! # async fn demo() -> anyhow::Result<()> {
//! let cli = Cli::parse();
//! let nodes = node_specs(&cli.launch)?;            // the seven nodes (or --only / --skip)
//! let supervisor = Supervisor::new(nodes, cli.launch.supervisor_config()?);
//! tokio::spawn(stop_on_signals(supervisor.stop_handle())?);
//! let outcome = supervisor.run().await;
//! # Ok(()) }
//! ```

#![warn(missing_docs)]

pub mod supervisor;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use agent_driver_runtime::paths::{PackageDirs, PathError, PACKAGE};
use thiserror::Error;

use supervisor::{stop_on_signals, ChildSpec, RestartPolicy, Supervisor, SupervisorConfig};

/// The node executables of the graph, in start order (services before their clients).
pub const NODES: [&str; 7] = [
    "memory_service",
    "tool_server",
    "detection_adapter",
    "prediction_adapter",
    "occupancy_adapter",
    "map_adapter",
    "planner",
];

/// Environment variable naming the directory of the node executables.
pub const BIN_DIR_ENV: &str = "AGENT_DRIVER_BIN_DIR";

/// A launch that cannot start: the error names what is missing or malformed.
#[derive(Debug, Error)]
pub enum LaunchError {
    /// `--only` / `--skip` named a node the graph does not have.
    #[error("unknown node {name:?} in --{option}; the nodes are: {}", NODES.join(", "))]
    UnknownNode {
        /// The name as given.
        name: String,
        /// `only` or `skip`.
        option: &'static str,
    },
    /// The selection left no node to start.
    #[error("--only / --skip leave no node to start")]
    NothingToStart,
    /// A node's executable is not in the bin dir.
    #[error("no executable {exe} in {dir} (build it, point --bin-dir / ${BIN_DIR_ENV} at it, or --skip {node})", exe = .path.display(), dir = .dir.display())]
    MissingExecutable {
        /// The node.
        node: String,
        /// Where it was looked for.
        path: PathBuf,
        /// The bin dir.
        dir: PathBuf,
    },
    /// A node's params file is missing.
    #[error("no params file {} for {node} (give --params-dir, or --skip {node})", .path.display())]
    MissingParams {
        /// The node.
        node: String,
        /// Where it was looked for.
        path: PathBuf,
    },
    /// No params directory was given and none was found.
    #[error("no params directory: give --params-dir (looked for {})", .looked.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    NoParamsDir {
        /// The places looked at.
        looked: Vec<PathBuf>,
    },
    /// A `-p` or `-r` rule without `:=`.
    #[error("bad {flag} rule {rule:?}: expected {expected}")]
    BadRule {
        /// `-p` or `-r`.
        flag: &'static str,
        /// The rule as given.
        rule: String,
        /// The accepted form.
        expected: &'static str,
    },
    /// A duration option that is negative, zero where that makes no sense, or not finite.
    #[error("--{option} must be a finite number of seconds {bound}, got {value}")]
    BadDuration {
        /// The option.
        option: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range in words.
        bound: &'static str,
    },
    /// `--domain-id` outside ROS 2's range.
    #[error("--domain-id must be 0..=232, got {0}")]
    BadDomainId(u16),
    /// The location of this program is unknown (for the default bin dir).
    #[error("cannot locate this program to find the node executables beside it: {0}")]
    NoCurrentExe(std::io::Error),
}

/// Options of `agent_driver launch`.
#[derive(clap::Args, Clone, Debug, PartialEq)]
pub struct LaunchArgs {
    /// Directory of the node executables [default: $AGENT_DRIVER_BIN_DIR, else the
    /// directory of this program].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
    /// Directory of the params files (<node>.yaml) [default: the package's params/:
    /// share/agent_driver/params of this program's ament install (or of
    /// AMENT_PREFIX_PATH), or the checkout it was built in; else ./params].
    #[arg(long, value_name = "DIR")]
    pub params_dir: Option<PathBuf>,
    /// Start only these nodes (comma-separated or repeated).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "NODE",
        conflicts_with = "skip"
    )]
    pub only: Vec<String>,
    /// Start all nodes but these (comma-separated or repeated).
    #[arg(long, value_delimiter = ',', value_name = "NODE")]
    pub skip: Vec<String>,
    /// Parameter rule passed to every node after its params file, as `ros2 run` takes
    /// it; NODE: targets one node (e.g. planner:reasoner:=openai).
    #[arg(short = 'p', long = "param", value_name = "[NODE:]NAME:=VALUE")]
    pub params: Vec<String>,
    /// Remap rule passed to every node; NODE: targets one node.
    #[arg(short = 'r', long = "remap", value_name = "[NODE:]FROM:=TO")]
    pub remaps: Vec<String>,
    /// `--log-level` passed to every node (e.g. debug, or planner:=debug).
    #[arg(long, value_name = "LEVEL")]
    pub log_level: Option<String>,
    /// ROS_DOMAIN_ID of the nodes [default: the inherited one].
    #[arg(long, value_name = "ID")]
    pub domain_id: Option<u16>,
    /// Restarts of one node allowed within --restart-window before giving up on it.
    #[arg(long, default_value_t = 5, value_name = "N")]
    pub max_restarts: u32,
    /// The window for --max-restarts, in seconds.
    #[arg(long, default_value_t = 60.0, value_name = "S")]
    pub restart_window: f64,
    /// First restart delay in seconds; doubled per quick death.
    #[arg(long, default_value_t = 0.5, value_name = "S")]
    pub backoff_initial: f64,
    /// Largest restart delay in seconds.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub backoff_max: f64,
    /// Seconds between SIGINT and SIGKILL when stopping.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub grace: f64,
    /// Seconds between the starts of consecutive nodes (in start order).
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub start_interval: f64,
    /// Never restart: a node that dies is reported and the launch stops.
    #[arg(long)]
    pub no_restart: bool,
    /// Keep the other nodes running after giving up on one.
    #[arg(long)]
    pub keep_going: bool,
    /// How many of a dead node's last stderr lines to print.
    #[arg(long, default_value_t = 20, value_name = "N")]
    pub stderr_lines: usize,
    /// Print each node's command line and exit without starting anything.
    #[arg(long)]
    pub dry_run: bool,
}

impl Default for LaunchArgs {
    fn default() -> Self {
        LaunchArgs {
            bin_dir: None,
            params_dir: None,
            only: Vec::new(),
            skip: Vec::new(),
            params: Vec::new(),
            remaps: Vec::new(),
            log_level: None,
            domain_id: None,
            max_restarts: 5,
            restart_window: 60.0,
            backoff_initial: 0.5,
            backoff_max: 10.0,
            grace: 5.0,
            start_interval: 0.0,
            no_restart: false,
            keep_going: false,
            stderr_lines: 20,
            dry_run: false,
        }
    }
}

fn seconds(option: &'static str, value: f64, positive: bool) -> Result<Duration, LaunchError> {
    let ok = value.is_finite() && if positive { value > 0.0 } else { value >= 0.0 };
    if !ok || value > 1e9 {
        return Err(LaunchError::BadDuration {
            option,
            value,
            bound: if positive { "> 0" } else { ">= 0" },
        });
    }
    Ok(Duration::from_secs_f64(value))
}

impl LaunchArgs {
    /// The nodes selected by `--only` / `--skip`, in start order.
    pub fn selected_nodes(&self) -> Result<Vec<&'static str>, LaunchError> {
        for (option, list) in [("only", &self.only), ("skip", &self.skip)] {
            if let Some(bad) = list.iter().find(|n| !NODES.contains(&n.as_str())) {
                return Err(LaunchError::UnknownNode {
                    name: bad.clone(),
                    option,
                });
            }
        }
        let nodes: Vec<&'static str> = NODES
            .into_iter()
            .filter(|n| self.only.is_empty() || self.only.iter().any(|o| o == n))
            .filter(|n| !self.skip.iter().any(|s| s == n))
            .collect();
        if nodes.is_empty() {
            return Err(LaunchError::NothingToStart);
        }
        Ok(nodes)
    }

    /// The supervisor settings these options ask for.
    pub fn supervisor_config(&self) -> Result<SupervisorConfig, LaunchError> {
        Ok(SupervisorConfig {
            restart: RestartPolicy {
                max_restarts: if self.no_restart {
                    0
                } else {
                    self.max_restarts
                },
                window: seconds("restart-window", self.restart_window, true)?,
                backoff_initial: seconds("backoff-initial", self.backoff_initial, false)?,
                backoff_max: seconds("backoff-max", self.backoff_max, false)?,
            },
            grace: seconds("grace", self.grace, false)?,
            stderr_tail_lines: self.stderr_lines,
            stop_all_on_give_up: !self.keep_going,
            forward_output: true,
            start_interval: seconds("start-interval", self.start_interval, false)?,
        })
    }

    /// The directory holding the node executables.
    pub fn resolve_bin_dir(&self) -> Result<PathBuf, LaunchError> {
        if let Some(d) = &self.bin_dir {
            return Ok(d.clone());
        }
        if let Some(d) = std::env::var_os(BIN_DIR_ENV).filter(|d| !d.is_empty()) {
            return Ok(PathBuf::from(d));
        }
        let exe = std::env::current_exe().map_err(LaunchError::NoCurrentExe)?;
        Ok(exe.parent().unwrap_or(Path::new("/")).to_path_buf())
    }

    /// The directory holding `<node>.yaml`: `--params-dir`, else the package's
    /// `params/` (`share/agent_driver` of the install this program belongs to or that
    /// `AMENT_PREFIX_PATH` names, or the checkout it was built in; see
    /// [`agent_driver_runtime::paths`]), else `./params`.
    pub fn resolve_params_dir(&self) -> Result<PathBuf, LaunchError> {
        if let Some(d) = &self.params_dir {
            return Ok(d.clone());
        }
        let mut looked = Vec::new();
        match PackageDirs::from_env().share_dir() {
            Ok(share) => looked.push(share.join("params")),
            // the share directories that were candidates (not the checkout's executable)
            Err(PathError::NoShareDir { looked: l }) => looked.extend(
                l.into_iter()
                    .filter(|d| d.ends_with(Path::new("share").join(PACKAGE)))
                    .map(|d| d.join("params")),
            ),
            Err(PathError::NoRosHome) => {}
        }
        looked.push(PathBuf::from("params"));
        looked
            .iter()
            .find(|d| d.is_dir())
            .cloned()
            .ok_or(LaunchError::NoParamsDir { looked })
    }
}

fn check_rules(
    flag: &'static str,
    rules: &[String],
    expected: &'static str,
) -> Result<(), LaunchError> {
    match rules.iter().find(|r| !r.contains(":=")) {
        Some(bad) => Err(LaunchError::BadRule {
            flag,
            rule: bad.clone(),
            expected,
        }),
        None => Ok(()),
    }
}

/// The `--ros-args` block that `ros2 launch` would give `node` with this params file.
pub fn ros_args(args: &LaunchArgs, params_file: &Path) -> Vec<String> {
    let mut v = vec![
        "--ros-args".to_string(),
        "--params-file".to_string(),
        params_file.display().to_string(),
    ];
    for p in &args.params {
        v.extend(["-p".to_string(), p.clone()]);
    }
    for r in &args.remaps {
        v.extend(["-r".to_string(), r.clone()]);
    }
    if let Some(level) = &args.log_level {
        v.extend(["--log-level".to_string(), level.clone()]);
    }
    v
}

/// One [`ChildSpec`] per selected node: executable from the bin dir, its params file,
/// the passthrough rules and `ROS_DOMAIN_ID`. Fails, naming the file, when an
/// executable or a params file is missing.
pub fn node_specs(args: &LaunchArgs) -> Result<Vec<ChildSpec>, LaunchError> {
    check_rules("-p", &args.params, "[NODE:]NAME:=VALUE")?;
    check_rules("-r", &args.remaps, "[NODE:]FROM:=TO")?;
    if let Some(id) = args.domain_id.filter(|id| *id > 232) {
        return Err(LaunchError::BadDomainId(id));
    }
    let nodes = args.selected_nodes()?;
    let bin_dir = args.resolve_bin_dir()?;
    let params_dir = args.resolve_params_dir()?;
    let params_dir = std::path::absolute(&params_dir).unwrap_or(params_dir);
    let mut specs = Vec::with_capacity(nodes.len());
    for node in nodes {
        let exe = bin_dir.join(node);
        if !exe.is_file() {
            return Err(LaunchError::MissingExecutable {
                node: node.to_string(),
                path: exe,
                dir: bin_dir,
            });
        }
        let params_file = params_dir.join(format!("{node}.yaml"));
        if !params_file.is_file() {
            return Err(LaunchError::MissingParams {
                node: node.to_string(),
                path: params_file,
            });
        }
        let mut spec = ChildSpec::new(node, exe, ros_args(args, &params_file));
        if let Some(id) = args.domain_id {
            spec.env.push(("ROS_DOMAIN_ID".into(), id.to_string()));
        }
        specs.push(spec);
    }
    Ok(specs)
}

fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    // a second init (the launcher embedded in a program with its own subscriber) is fine
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

/// Runs `agent_driver launch`: starts the nodes and supervises them until SIGINT /
/// SIGTERM. Exit code 0 after a clean stop, 1 when it gave up on a node.
pub fn run(args: &LaunchArgs) -> anyhow::Result<ExitCode> {
    init_logging();
    let children = node_specs(args)?;
    if args.dry_run {
        for c in &children {
            println!("{}: {}", c.name, c.command_line());
        }
        return Ok(ExitCode::SUCCESS);
    }
    let config = args.supervisor_config()?;
    let names: Vec<String> = children.iter().map(|c| c.name.clone()).collect();
    // one thread: the children's parent-death signal is tied to the spawning thread
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let outcome = runtime.block_on(async {
        let supervisor = Supervisor::new(children, config);
        let signals = stop_on_signals(supervisor.stop_handle())?;
        tokio::spawn(signals);
        tracing::info!(target: "launch", "starting {}", names.join(", "));
        anyhow::Ok(supervisor.run().await)
    })?;
    if outcome.gave_up.is_empty() {
        tracing::info!(target: "launch", "all nodes stopped");
        Ok(ExitCode::SUCCESS)
    } else {
        tracing::error!(target: "launch", "gave up on {}", outcome.gave_up.join(", "));
        Ok(ExitCode::from(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fake_install() -> (tempfile::TempDir, LaunchArgs) {
        let dir = tempfile::tempdir().unwrap();
        let bin = dir.path().join("bin");
        let params = dir.path().join("params");
        std::fs::create_dir_all(&bin).unwrap();
        std::fs::create_dir_all(&params).unwrap();
        for n in NODES {
            std::fs::write(bin.join(n), "#!/bin/sh\n").unwrap();
            std::fs::write(params.join(format!("{n}.yaml")), "{}\n").unwrap();
        }
        let args = LaunchArgs {
            bin_dir: Some(bin),
            params_dir: Some(params),
            ..LaunchArgs::default()
        };
        (dir, args)
    }

    #[test]
    fn every_node_gets_its_params_file_then_the_passthrough_rules() {
        let (dir, mut args) = fake_install();
        args.params = vec![
            "planner:reasoner:=openai".into(),
            "use_sim_time:=true".into(),
        ];
        args.remaps = vec!["/clock:=/sim/clock".into()];
        args.log_level = Some("debug".into());
        args.domain_id = Some(7);
        let specs = node_specs(&args).unwrap();
        let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, NODES.to_vec());
        let tool_server = &specs[1];
        assert_eq!(tool_server.program, dir.path().join("bin/tool_server"));
        let params_file = std::path::absolute(dir.path().join("params/tool_server.yaml")).unwrap();
        assert_eq!(
            tool_server.args,
            vec![
                "--ros-args",
                "--params-file",
                params_file.to_str().unwrap(),
                "-p",
                "planner:reasoner:=openai",
                "-p",
                "use_sim_time:=true",
                "-r",
                "/clock:=/sim/clock",
                "--log-level",
                "debug"
            ]
        );
        assert_eq!(tool_server.env, vec![("ROS_DOMAIN_ID".into(), "7".into())]);
    }

    #[test]
    fn only_and_skip_select_in_start_order() {
        let (_dir, mut args) = fake_install();
        args.only = vec!["planner".into(), "tool_server".into()];
        assert_eq!(
            args.selected_nodes().unwrap(),
            vec!["tool_server", "planner"]
        );
        args.only.clear();
        args.skip = vec!["planner".into(), "memory_service".into()];
        let sel = args.selected_nodes().unwrap();
        assert_eq!(sel.len(), 5);
        assert!(!sel.contains(&"planner") && !sel.contains(&"memory_service"));
    }

    #[test]
    fn bad_selections_and_missing_files_are_named() {
        let (dir, mut args) = fake_install();
        args.skip = vec!["plannr".into()];
        let e = node_specs(&args).unwrap_err().to_string();
        assert!(e.contains("\"plannr\"") && e.contains("--skip"), "{e}");
        args.skip = NODES.iter().map(|s| s.to_string()).collect();
        assert!(matches!(
            node_specs(&args),
            Err(LaunchError::NothingToStart)
        ));
        args.skip.clear();
        std::fs::remove_file(dir.path().join("bin/planner")).unwrap();
        let e = node_specs(&args).unwrap_err().to_string();
        assert!(e.contains("planner") && e.contains("--skip planner"), "{e}");
        args.skip = vec!["planner".into()];
        std::fs::remove_file(dir.path().join("params/map_adapter.yaml")).unwrap();
        let e = node_specs(&args).unwrap_err().to_string();
        assert!(e.contains("map_adapter.yaml"), "{e}");
    }

    #[test]
    fn malformed_rules_and_durations_are_refused() {
        let (_dir, mut args) = fake_install();
        args.params = vec!["novalue".into()];
        let e = node_specs(&args).unwrap_err().to_string();
        assert!(e.contains("novalue") && e.contains("-p"), "{e}");
        args.params.clear();
        args.domain_id = Some(300);
        assert!(matches!(
            node_specs(&args),
            Err(LaunchError::BadDomainId(300))
        ));
        args.grace = f64::NAN;
        assert!(args.supervisor_config().is_err());
        args.grace = 1.0;
        args.restart_window = 0.0;
        assert!(args.supervisor_config().is_err());
        args.restart_window = 30.0;
        args.no_restart = true;
        assert_eq!(args.supervisor_config().unwrap().restart.max_restarts, 0);
    }
}
