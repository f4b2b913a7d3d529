//! `agent_driver`: the one command-line tool of the project. Each subcommand is a thin
//! shell over a library crate, so the logic stays testable without this binary.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod closed_loop;
mod demo;
mod graph;
mod memory_build;
mod params_doc;

/// agent_driver: an LLM-agent motion planner as a ROS 2 node graph.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The subcommands, one per job.
#[derive(Subcommand)]
enum Command {
    /// Summarise a rosbag2 bag (MCAP or sqlite3) like `ros2 bag info`; exits 2 for a damaged bag.
    Info {
        /// Bag directory, .mcap or .db3 file.
        bag: PathBuf,
    },
    /// Generate scenario bags with the deterministic simulator (see docs/bags.md).
    Generate(agent_driver_scenario::GenerateArgs),
    /// Score recorded plans (and baselines) against a scenario bag: L2 and collision rate,
    /// ST-P3 and UniAD conventions (see docs/eval.md).
    Eval(agent_driver_eval::EvalArgs),
    /// Start and supervise the node graph without ROS 2's launch system (see docs/launch.md).
    Launch(agent_driver_launcher::LaunchArgs),
    /// The main job: start the graph, replay a scenario bag in lockstep, record the plans
    /// and print the metric table next to the baselines.
    Demo(demo::DemoArgs),
    /// Closed-loop driving in highway-env through the Python bridge: the planner graph,
    /// its ablations and the IDM/MOBIL and constant-velocity baselines, per density, as
    /// a results table and OUT/summary.json (see docs/closed_loop.md).
    ClosedLoop(closed_loop::ClosedLoopArgs),
    /// The paper's ablation study in-process: the full system and each stage switched
    /// off, planned over every keyframe of a bag and scored (`--latency PLAN_BAG`: the
    /// per-stage latencies of recorded PlanResults instead).
    Ablate(agent_driver_replay::ablate::AblateArgs),
    /// Motion-planning fine-tuning data from scenario bags: the planner's motion prompt
    /// and the ground-truth answer as OpenAI chat JSONL, sampled with `--ratio` and `--seed`.
    Export(agent_driver_replay::export::ExportArgs),
    /// Rewrite the parameter tables of docs/*.md from the nodes' schemas (`--check`:
    /// only compare them and params/*.yaml with the schemas, exit 1 on a difference).
    ParamsDoc(params_doc::ParamsDocArgs),
    /// The experience memory: `memory build --bags BAG... --out STORE`.
    Memory {
        #[command(subcommand)]
        command: MemoryCommand,
    },
}

/// `agent_driver memory ...`.
#[derive(Subcommand)]
enum MemoryCommand {
    /// Build an experience store (SQLite) from training scenario bags.
    Build(memory_build::MemoryBuildArgs),
}

/// The package's commonsense rules (`share/agent_driver/params/commonsense` of the install
/// this executable belongs to, or the checkout's `params/commonsense`), as memory_service
/// finds them; `None` (so `./params/commonsense`) when no package directory is found.
fn default_commonsense() -> Option<PathBuf> {
    agent_driver_runtime::PackageDirs::from_env()
        .resolve(agent_driver_runtime::PathBase::Share, "params/commonsense")
        .ok()
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info { bag } => info(&bag),
        Command::Generate(args) => agent_driver_scenario::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Eval(args) => agent_driver_eval::run(&args).map(|_| ExitCode::SUCCESS),
        Command::Launch(args) => agent_driver_launcher::run(&args),
        Command::ParamsDoc(args) => params_doc::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::ClosedLoop(args) => closed_loop::run(&args),
        Command::Ablate(mut args) => {
            args.commonsense = args.commonsense.or_else(default_commonsense);
            agent_driver_replay::ablate::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Command::Export(mut args) => {
            args.commonsense = args.commonsense.or_else(default_commonsense);
            agent_driver_replay::export::run(&args).map(|_| ExitCode::SUCCESS)
        }
        Command::Memory {
            command: MemoryCommand::Build(args),
        } => memory_build::run(&args).map(|()| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn info(bag: &std::path::Path) -> anyhow::Result<ExitCode> {
    let info = agent_driver_bag::bag_info(bag)?;
    print!("{info}");
    Ok(if info.damage.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    })
}
