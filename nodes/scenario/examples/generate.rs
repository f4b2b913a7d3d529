//! `agent_driver generate` without the rest of the CLI: the same arguments, the same
//! bytes (`cargo run -p agent_driver_scenario --example generate -- --seed 3 ...`).

use agent_driver_scenario::GenerateArgs;
use clap::Parser;

/// The generator's arguments, as `agent_driver generate` takes them.
#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: GenerateArgs,
}

fn main() -> anyhow::Result<()> {
    agent_driver_scenario::run(&Cli::parse().args)
}
