//! `agent_driver demo`: the main job. Starts the node graph as separate processes
//! (through `agent_driver launch`), records the planner's results with `bag_recorder`,
//! replays a scenario bag in lockstep with `bag_player`, then scores the recorded plans
//! next to the baselines with the paper's metrics.
//!
//! With `--workers N` the bag's scenes are dealt round-robin into N shard bags, each
//! replayed through its own graph on its own `ROS_DOMAIN_ID`; the recorded plans are
//! merged into one bag before scoring, so the table is the same as a single run's
//! whenever the planner is deterministic (the embedded reasoner is).

use agent_driver_interfaces::topics;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use agent_driver_bag::{BagReader, BagWriter, WriterOptions};
use anyhow::{bail, Context, Result};

use crate::graph::{
    check_executables, fresh_dir, in_parallel, run_logged, GraphArgs, Managed, MemoryArgs, Progress,
};

/// Options of `agent_driver demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct DemoArgs {
    /// The scenario bag to replay.
    #[arg(long, default_value = "bags/val")]
    pub bag: PathBuf,
    /// Directory for the recorded bags, logs, metrics JSON and plots (replaced).
    #[arg(long, default_value = "target/demo")]
    pub out: PathBuf,
    /// Independent graphs replaying a shard of the scenes each, on distinct domain ids.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// ROS_DOMAIN_ID of the first graph; worker i uses this + i.
    #[arg(long, default_value_t = 42)]
    pub domain_id: u16,
    /// The reasoner, its endpoint, the executables and params.
    #[command(flatten)]
    pub graph: GraphArgs,
    /// Seconds the player waits for each keyframe's PlanResult before moving on.
    #[arg(long, default_value_t = 30.0)]
    pub lockstep_timeout: f64,
    /// Seconds to wait for the graph to come up before replaying anyway.
    #[arg(long, default_value_t = 60.0)]
    pub startup_timeout: f64,
    /// Also draw one BEV PNG per scene into OUT/plots.
    #[arg(long)]
    pub plot: bool,
    /// The experience store.
    #[command(flatten)]
    pub memory: MemoryArgs,
    /// Replay only the first N scenes of the bag (all when absent); the metrics score
    /// those scenes only.
    #[arg(long, value_name = "N")]
    pub scenes: Option<usize>,
    /// Replay only the first N keyframes (after `--scenes`); for slow LLMs.
    #[arg(long, value_name = "N")]
    pub keyframes: Option<usize>,
}

/// One worker's processes and files.
struct Worker {
    index: usize,
    domain_id: u16,
    dir: PathBuf,
    input: PathBuf,
    keyframes: usize,
}

/// Runs the main job and prints the metric table; fails when any keyframe lacks a plan.
pub fn run(args: &DemoArgs) -> Result<ExitCode> {
    if args.workers == 0 || args.workers > 32 {
        bail!("--workers must be 1..=32, got {}", args.workers);
    }
    args.graph.check()?;
    let bin_dir = args.graph.bin_dir()?;
    check_executables(
        &bin_dir,
        &["bag_player", "bag_recorder", "planner", "tool_server"],
    )?;
    fresh_dir(&args.out)?;

    let store = args.memory.ensure("demo")?;

    if args.scenes == Some(0) || args.keyframes == Some(0) {
        bail!("--scenes and --keyframes must be at least 1");
    }
    let scenario = if args.scenes.is_some() || args.keyframes.is_some() {
        let dir = args.out.join("scenario");
        let kept = shard_bag(
            &args.bag,
            &dir,
            1,
            Subset {
                scenes: args.scenes,
                keyframes: args.keyframes,
            },
        )?;
        kept[0].0.clone()
    } else {
        args.bag.clone()
    };
    let shards = shard_bag(&scenario, &args.out, args.workers, Subset::default())?;
    let total: usize = shards.iter().map(|s| s.1).sum();
    let workers: Vec<Worker> = shards
        .into_iter()
        .enumerate()
        .map(|(i, (input, keyframes))| Worker {
            index: i,
            domain_id: args.domain_id + i as u16,
            dir: args.out.join(format!("worker-{i}")),
            input,
            keyframes,
        })
        .collect();
    eprintln!(
        "demo: replaying {} keyframes of {} through {} graph(s), reasoner {}",
        total,
        scenario.display(),
        workers.len(),
        args.graph.reasoner
    );

    let progress = Progress::new(total, "keyframes");
    let started = Instant::now();
    let results = in_parallel(&workers, |w| {
        run_worker(args, &bin_dir, &store, w, &progress)
    });
    progress.finish();
    let elapsed = started.elapsed();
    let mut plan_bags = Vec::new();
    for (w, r) in workers.iter().zip(results) {
        plan_bags.push(r.with_context(|| format!("worker {}", w.index))?);
    }
    let plans = if plan_bags.len() == 1 {
        plan_bags.remove(0)
    } else {
        let merged = args.out.join("plans");
        merge_plan_bags(&plan_bags, &merged)?;
        merged
    };
    eprintln!(
        "demo: graph start-up and replay took {:.1} s\n",
        elapsed.as_secs_f64()
    );

    let eval = agent_driver_eval::EvalArgs {
        scenario: scenario.clone(),
        plans: vec![format!(
            "agent_driver-{}={}",
            args.graph.reasoner,
            plans.display()
        )],
        plan_topic: topics::PLAN.to_string(),
        baselines: true,
        allow_missing: false,
        json: Some(args.out.join("metrics.json")),
        plot: args.plot.then(|| args.out.join("plots")),
    };
    agent_driver_eval::run(&eval)?;
    eprintln!(
        "demo: metrics JSON in {}",
        args.out.join("metrics.json").display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Which part of a bag to keep (all when both are `None`).
#[derive(Clone, Copy, Debug, Default)]
struct Subset {
    /// The first scenes.
    scenes: Option<usize>,
    /// The first keyframes (of those scenes).
    keyframes: Option<usize>,
}

/// Deals the bag's scenes (of `keep` only) round-robin into `n` shard bags (the bag itself
/// when `n == 1` and all are kept); returns each shard's path and keyframe count.
fn shard_bag(bag: &Path, out: &Path, n: usize, keep: Subset) -> Result<Vec<(PathBuf, usize)>> {
    let reader = BagReader::open(bag).with_context(|| format!("opening {}", bag.display()))?;
    if let Err(e) = reader.check() {
        bail!("the scenario bag {} is damaged: {e}", bag.display());
    }
    // keyframe (log time) -> scene index, in order of first appearance
    let mut scene_of_time: BTreeMap<u64, usize> = BTreeMap::new();
    let mut scene_index: BTreeMap<String, usize> = BTreeMap::new();
    for m in reader.messages().filter(|m| &*m.topic == topics::SCENE) {
        let frame: agent_driver_interfaces::agent_driver_msgs::msg::SceneFrame = m.decode()?;
        let next = scene_index.len();
        let idx = *scene_index.entry(frame.scene_token).or_insert(next);
        if keep.scenes.is_some_and(|k| idx >= k)
            || keep.keyframes.is_some_and(|k| scene_of_time.len() >= k)
        {
            continue;
        }
        scene_of_time.insert(m.log_time, idx);
    }
    if scene_of_time.is_empty() {
        bail!(
            "{} has no {} messages: not a scenario bag (see docs/bags.md)",
            bag.display(),
            topics::SCENE
        );
    }
    if n == 1 && keep.scenes.is_none() && keep.keyframes.is_none() {
        return Ok(vec![(bag.to_path_buf(), scene_of_time.len())]);
    }
    let mut shards = Vec::with_capacity(n);
    for w in 0..n {
        let dir = out.join(format!("shard-{w}"));
        let mut writer = BagWriter::create(&dir, WriterOptions::default())?;
        let mut ids = BTreeMap::new();
        for t in reader.topics() {
            let id = writer.add_topic_with_hash(
                &t.name,
                &t.type_name,
                &t.definition,
                &t.offered_qos,
                &t.type_description_hash,
            )?;
            ids.insert(t.name.clone(), id);
        }
        let mut keyframes = 0;
        for m in reader.messages() {
            // a message belongs to the scene of its keyframe (same log time)
            let Some(&scene) = scene_of_time.get(&m.log_time) else {
                continue;
            };
            if scene % n != w {
                continue;
            }
            if &*m.topic == topics::SCENE {
                keyframes += 1;
            }
            writer.write(ids[&*m.topic], m.log_time, m.publish_time, &m.data)?;
        }
        writer.finish()?;
        shards.push((dir, keyframes));
    }
    Ok(shards)
}

/// Copies the PlanResults of several recorded bags into one bag.
fn merge_plan_bags(bags: &[PathBuf], out: &Path) -> Result<()> {
    let mut writer = BagWriter::create(out, WriterOptions::default())?;
    let mut id = None;
    for bag in bags {
        let reader = BagReader::open(bag).with_context(|| format!("opening {}", bag.display()))?;
        for d in reader.damage() {
            eprintln!("demo: warning: {}: {d}", bag.display());
        }
        let Some(topic) = reader.topic(topics::PLAN) else {
            continue;
        };
        let tid = match id {
            Some(t) => t,
            None => {
                let t = writer.add_topic_with_hash(
                    &topic.name,
                    &topic.type_name,
                    &topic.definition,
                    &topic.offered_qos,
                    &topic.type_description_hash,
                )?;
                id = Some(t);
                t
            }
        };
        for m in reader.messages().filter(|m| &*m.topic == topics::PLAN) {
            writer.write(tid, m.log_time, m.publish_time, &m.data)?;
        }
    }
    writer.finish()?;
    Ok(())
}

/// One graph: launch, recorder, lockstep player; returns the recorded plan bag.
fn run_worker(
    args: &DemoArgs,
    bin_dir: &Path,
    store: &Path,
    w: &Worker,
    progress: &Progress,
) -> Result<PathBuf> {
    std::fs::create_dir_all(&w.dir)?;
    let domain = w.domain_id.to_string();
    let mut graph = args.graph.launch(
        "demo",
        bin_dir,
        w.domain_id,
        &[format!("memory_service:store_path:={}", store.display())],
        &[],
        &w.dir.join("graph.log"),
    )?;

    let plans = w.dir.join("plans");
    let mut recorder_cmd = Command::new(bin_dir.join("bag_recorder"));
    recorder_cmd
        .arg("-o")
        .arg(&plans)
        .arg("--topics")
        .arg(format!("{},{}", topics::PLAN, topics::TRACE))
        .env("ROS_DOMAIN_ID", &domain);
    let mut recorder = Managed::spawn(
        "demo",
        "bag_recorder",
        recorder_cmd,
        &w.dir.join("recorder.log"),
    )?;

    let mut player = Command::new(bin_dir.join("bag_player"));
    player
        .arg(&w.input)
        .arg("--lockstep")
        .arg("--lockstep-timeout")
        .arg(args.lockstep_timeout.to_string())
        .arg("--wait-for-subscribers")
        .arg(args.startup_timeout.to_string())
        .arg("--wait-for")
        .arg(topics::SCENARIO_INPUTS.join(","))
        .arg("--settle")
        .arg("2.0")
        .arg("--progress-interval")
        .arg("0.2")
        .env("ROS_DOMAIN_ID", &domain);
    let mut last_done = 0;
    let mut timeouts = 0;
    let mut latency = None;
    let status = run_logged("bag_player", player, &w.dir.join("player.log"), |line| {
        if let Some(done) = parse_keyframe_progress(line) {
            progress.advance(done.saturating_sub(last_done));
            last_done = done.max(last_done);
        }
        if line.contains("lockstep timeout") {
            timeouts += 1;
        }
        if let Some(at) = line.find("lockstep_latency_ms_median=") {
            latency = Some(line[at..].to_string());
        }
    })?;
    progress.advance(w.keyframes.saturating_sub(last_done));
    // the last PlanResult has arrived (lockstep), give the recorder a moment to write it
    std::thread::sleep(Duration::from_millis(300));
    recorder.stop(Duration::from_secs(10));
    graph.stop(Duration::from_secs(15));
    if !status.success() {
        bail!(
            "bag_player failed ({status}); see {}",
            w.dir.join("player.log").display()
        );
    }
    if let Some(l) = latency {
        // keyframe's last input published -> its PlanResult back, through the graph
        eprintln!("\ndemo: worker {}: {l}", w.index);
    }
    if timeouts > 0 {
        eprintln!(
            "demo: worker {}: {timeouts} keyframes timed out waiting for a plan (see {})",
            w.index,
            w.dir.join("graph.log").display()
        );
    }
    Ok(plans)
}

/// `bag_player: keyframe 12/80 ...` -> 12.
fn parse_keyframe_progress(line: &str) -> Option<usize> {
    let rest = line.strip_prefix("bag_player: keyframe ")?;
    rest.split('/').next()?.trim().parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyframe_progress_lines_parse() {
        assert_eq!(
            parse_keyframe_progress(
                "bag_player: keyframe 12/80 (bag +5.5 s), 300 messages, lockstep 12 matched / 0 timeouts"
            ),
            Some(12)
        );
        assert_eq!(
            parse_keyframe_progress("bag_player: subscribers ready"),
            None
        );
        assert_eq!(parse_keyframe_progress("keyframe 1/2"), None);
    }

    #[test]
    fn planner_rules_carry_the_reasoner_and_endpoint() {
        let args = DemoArgs {
            bag: "b".into(),
            out: "o".into(),
            workers: 1,
            domain_id: 1,
            graph: GraphArgs {
                reasoner: "openai".into(),
                llm_base_url: Some("http://127.0.0.1:8080/v1".into()),
                llm_model: Some("m".into()),
                llm_api_key_env: None,
                params: vec!["tool_server:ring_size:=5".into()],
                bin_dir: None,
                params_dir: "params".into(),
                keyframe_wait_ms: 700,
                service_timeout_ms: 900,
            },
            lockstep_timeout: 1.0,
            startup_timeout: 1.0,
            plot: false,
            memory: MemoryArgs {
                memory_store: "m".into(),
                train_bags: vec!["t".into()],
            },
            scenes: None,
            keyframes: None,
        };
        assert_eq!(
            args.graph.planner_rules(&[]),
            vec![
                "planner:reasoner:=openai",
                "planner:sync.wait_ms:=700",
                "planner:services.call_timeout_ms:=900",
                "planner:services.memory_timeout_ms:=900",
                "planner:deadlines.tools_ms:=3600",
                "planner:deadlines.memory_ms:=1800",
                "planner:llm.base_url:=http://127.0.0.1:8080/v1",
                "planner:llm.model:=m",
                "tool_server:ring_size:=5"
            ]
        );
    }
}
