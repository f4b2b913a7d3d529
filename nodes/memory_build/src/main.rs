//! `memory_build`: builds an experience store from a JSON-lines file of records
//! (one `ExperienceRecord` per line; see `docs/memory.md`). Building from bags comes
//! with the bag-extraction step.

use std::path::PathBuf;

use agent_driver_memory::{build_store, read_jsonl, BuildOptions, DEFAULT_HISTORY_DIM};
use anyhow::Context as _;
use clap::Parser;

/// Build an agent_driver experience store (SQLite) from JSON-lines records.
#[derive(Parser)]
#[command(name = "memory_build")]
struct Cli {
    /// Input: one JSON record per line.
    #[arg(long)]
    jsonl: PathBuf,
    /// Output store file.
    #[arg(long)]
    out: PathBuf,
    /// History values per key.
    #[arg(long, default_value_t = DEFAULT_HISTORY_DIM)]
    history_dim: usize,
    /// Replace the output if it exists.
    #[arg(long)]
    overwrite: bool,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let records = read_jsonl(&cli.jsonl, cli.history_dim)?;
    let n = build_store(
        records,
        &cli.out,
        BuildOptions {
            history_dim: cli.history_dim,
            overwrite: cli.overwrite,
        },
    )
    .with_context(|| format!("building {}", cli.out.display()))?;
    println!("{n} experiences written to {}", cli.out.display());
    Ok(())
}
