//! Figures for memory_service (not a test): builds a synthetic store, and times
//! QueryMemory round trips over DDS against a running memory_service.
//!
//! ```sh
//! memory_bench build memory/bench.sqlite 25000       # ~600-character texts per record
//! memory_service --ros-args -p store_path:=memory/bench.sqlite &
//! memory_bench query --calls 300                      # inside ../shared/tools/netns-run
//! ```
//!
//! `query` prints one JSON line (microseconds: p50, p99, min, max; top-3, no re-ranking).
//! `tests/bench/run_bench.sh` runs both with the server's load time and RSS.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use agent_driver_interfaces::agent_driver_msgs::srv::{QueryMemory, QueryMemoryRequest};
use agent_driver_memory::synthetic::{synthetic_key, synthetic_record, SyntheticRng};
use agent_driver_memory::{build_store, BuildOptions, ExperienceRecord};
use agent_driver_runtime::{RosArgs, RosNode};
use anyhow::{bail, Context as _};

fn build(path: PathBuf, n: usize) -> anyhow::Result<()> {
    let mut rng = SyntheticRng(20240322);
    let records: Vec<ExperienceRecord> = (0..n).map(|i| synthetic_record(&mut rng, i)).collect();
    let text: usize = records.iter().map(|r| r.description.len()).sum();
    let t = Instant::now();
    build_store(
        records,
        &path,
        BuildOptions {
            overwrite: true,
            ..BuildOptions::default()
        },
    )?;
    eprintln!(
        "built {} with {n} records ({} characters of text each on average) in {:.2} s",
        path.display(),
        text / n.max(1),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

async fn query(calls: usize) -> anyhow::Result<()> {
    let (ros_args, _) = RosArgs::from_env().context("bad command line")?;
    let node = RosNode::builder("memory_bench")
        .args(ros_args)
        .build()
        .context("cannot start the client node")?;
    let client = node.service_client::<QueryMemory>("/agent_driver/memory/query")?;
    client.wait_for_service(Duration::from_secs(20)).await?;
    let mut rng = SyntheticRng(7);
    let mut requests = (0..calls + 20).map(|_| {
        let k = synthetic_key(&mut rng);
        QueryMemoryRequest {
            context: "Ego at 6 m/s, two cars ahead.".into(),
            ego_state: k.ego,
            mission_goal: k.goal,
            history: k.history,
            top_k: 3,
            ..QueryMemoryRequest::default()
        }
    });
    for req in requests.by_ref().take(20) {
        let r = client.call(req, Duration::from_secs(5)).await?;
        if !r.ok || !r.has_experience {
            bail!(
                "query failed: {} (has_experience {})",
                r.error,
                r.has_experience
            );
        }
    }
    let mut us = Vec::with_capacity(calls);
    for req in requests {
        let t = Instant::now();
        let r = client.call(req, Duration::from_secs(5)).await?;
        us.push(t.elapsed().as_secs_f64() * 1e6);
        if !r.ok {
            bail!("query failed: {}", r.error);
        }
    }
    us.sort_by(f64::total_cmp);
    println!(
        "{}",
        serde_json::json!({
            "service": "QueryMemory",
            "calls": calls,
            "top_k": 3,
            "p50_us": percentile(&us, 0.5).round(),
            "p99_us": percentile(&us, 0.99).round(),
            "min_us": us[0].round(),
            "max_us": us[us.len() - 1].round(),
        })
    );
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: memory_bench build PATH N | memory_bench query [--calls N]";
    match args.first().map(String::as_str) {
        Some("build") => {
            let (Some(path), Some(n)) = (args.get(1), args.get(2)) else {
                bail!("{usage}");
            };
            build(
                PathBuf::from(path),
                n.parse().context("N must be a number")?,
            )
        }
        Some("query") => {
            let calls = match args.get(1).map(String::as_str) {
                Some("--calls") => args
                    .get(2)
                    .context("--calls needs a value")?
                    .parse()
                    .context("--calls needs a number")?,
                _ => 300,
            };
            query(calls).await
        }
        _ => bail!("{usage}"),
    }
}
