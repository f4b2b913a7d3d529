//! `agent_driver memory build --bags BAG... --out STORE`: the experience memory from
//! training bags. Every keyframe becomes one record: the key vectors and the scenario
//! description exactly as the planner computes them (the planner library's
//! `describe_keyframe`, on the perception normalised by the adapters' own libraries),
//! the driving-plan label of the ground-truth future (the reference's rules) and that
//! future itself (6 waypoints, `base_link`).

use std::path::{Path, PathBuf};

use agent_driver_memory::{build_store, BuildOptions, ExperienceRecord, DEFAULT_HISTORY_DIM};
use agent_driver_replay::Skips;
use anyhow::{bail, Context, Result};

/// Options of `agent_driver memory build`.
#[derive(clap::Args, Debug, Clone)]
pub struct MemoryBuildArgs {
    /// Training scenario bags (see docs/bags.md).
    #[arg(long, num_args = 1.., required = true, value_name = "BAG")]
    pub bags: Vec<PathBuf>,
    /// The experience store (SQLite) to write.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Replace the store if it exists.
    #[arg(long)]
    pub overwrite: bool,
    /// Also write the records as JSON lines to FILE (the `memory_build --jsonl` input).
    #[arg(long, value_name = "FILE")]
    pub jsonl: Option<PathBuf>,
}

/// Runs the command; prints how many experiences were written and what was skipped.
pub fn run(args: &MemoryBuildArgs) -> Result<()> {
    let mut records = Vec::new();
    let mut skips = Skips::new();
    for bag in &args.bags {
        let before = records.len();
        records.extend(records_from_bag(bag, &mut skips)?);
        eprintln!(
            "memory build: {}: {} keyframes",
            bag.display(),
            records.len() - before
        );
    }
    for (why, n) in &skips {
        eprintln!("memory build: skipped {n} keyframes: {why}");
    }
    if records.is_empty() {
        bail!("no keyframe of the given bags made an experience");
    }
    if let Some(path) = &args.jsonl {
        let mut text = String::new();
        for r in &records {
            text.push_str(&serde_json::to_string(r)?);
            text.push('\n');
        }
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let n = build_store(
        records,
        &args.out,
        BuildOptions {
            history_dim: DEFAULT_HISTORY_DIM,
            overwrite: args.overwrite,
        },
    )
    .with_context(|| format!("building {}", args.out.display()))?;
    println!("{n} experiences written to {}", args.out.display());
    Ok(())
}

/// The records of one bag, in keyframe order (the keyframes are read by
/// `agent_driver_replay`, the one bag-to-keyframe reader).
pub fn records_from_bag(bag: &Path, skips: &mut Skips) -> Result<Vec<ExperienceRecord>> {
    let keyframes = agent_driver_replay::read_bag(bag)?;
    for d in &keyframes.damage {
        eprintln!(
            "memory build: warning: {}: {d} (what could be read is used)",
            bag.display()
        );
    }
    for (why, n) in &keyframes.skips {
        *skips.entry(why).or_default() += n;
    }
    Ok(agent_driver_replay::experience_records(
        bag, &keyframes, skips,
    ))
}
