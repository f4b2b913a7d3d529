//! `bag_player` executable: `bag_player BAG [--lockstep] [--rate R] ... [--ros-args ...]`.
//! Exit status: 0 played to the end (or interrupted), 2 the bag was damaged (what was
//! readable was played), 1 any other error.

use std::process::ExitCode;

use agent_driver_bag_player::{cli, play, PlayerArgs, EXIT_DAMAGED};
use agent_driver_runtime::{logging, RosArgs, RosNode};
use anyhow::Context as _;
use clap::Parser as _;

#[tokio::main]
async fn main() -> ExitCode {
    match run().await {
        Ok(code) => code,
        Err(e) => {
            eprintln!("bag_player: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

async fn run() -> anyhow::Result<ExitCode> {
    let (ros_args, own) = RosArgs::from_env().context("bad command line")?;
    let args = PlayerArgs::parse_from(own);
    logging::try_init(&ros_args);
    let node = RosNode::builder("bag_player")
        .args(ros_args)
        .schema(cli::param_schema())
        .build()
        .context("cannot start bag_player")?;
    let opts = args.resolve(&node)?;
    let summary = play(&node, &opts)
        .await
        .with_context(|| format!("cannot play {}", opts.bag.display()))?;
    println!("{summary}");
    if let Some(first) = summary.damage.first() {
        eprintln!(
            "bag_player: error: the bag is damaged ({} problem(s)); played the {} readable message(s). First: {first}",
            summary.damage.len(),
            summary.messages
        );
        return Ok(ExitCode::from(EXIT_DAMAGED));
    }
    if summary.publish_errors > 0 {
        eprintln!(
            "bag_player: error: {} message(s) could not be published",
            summary.publish_errors
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
