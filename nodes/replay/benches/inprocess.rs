//! The embedded reasoner's whole frame in-process, over every keyframe of `bags/val`
//! (memory built from `bags/train`, in-process tool library and memory, the full
//! chain): per-frame wall time (median, p99) and the share of time per stage from the
//! chain's own latencies.
//!
//! `cargo bench -p agent_driver_replay --bench inprocess [-- PASSES]`; the figures go in
//! docs/benchmarks.md.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use agent_driver_planner::chain::ChainConfig;
use agent_driver_replay::ablate::{plan_keyframes, plan_one, runtime, setup};
use agent_driver_replay::latency::Spread;
use agent_driver_replay::read_bag;

fn main() -> anyhow::Result<()> {
    let passes: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(3);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let setup = setup(&[root.join("bags/train")], &root.join("params/commonsense"))?;
    let frames = read_bag(&root.join("bags/val"))?.frames;
    let cfg = ChainConfig::default();
    // one warm-up pass, then the measured ones, one frame at a time
    plan_keyframes(&frames, &setup, &cfg)?;
    let mut wall = Vec::new();
    let mut stages: BTreeMap<String, f64> = BTreeMap::new();
    let rt = runtime()?;
    for _ in 0..passes {
        for f in &frames {
            let t = Instant::now();
            let out = plan_one(&rt, f, &setup, &cfg);
            wall.push(t.elapsed().as_secs_f64());
            for (stage, s) in &out.trace.latencies {
                *stages.entry(stage.as_str().to_string()).or_default() += s;
            }
        }
    }
    let s = Spread::of(&wall);
    println!(
        "inprocess/frame: {} frames x {passes} passes: median {:.3} ms, p99 {:.3} ms, mean {:.3} ms",
        frames.len(),
        s.median * 1e3,
        s.p99 * 1e3,
        s.mean * 1e3
    );
    let total: f64 = stages.values().sum();
    for (stage, t) in &stages {
        println!(
            "  {stage:<18} {:>6.1} % ({:.3} ms/frame)",
            100.0 * t / total.max(f64::MIN_POSITIVE),
            t / wall.len() as f64 * 1e3
        );
    }
    Ok(())
}
