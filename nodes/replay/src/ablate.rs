//! `agent_driver ablate`: the paper's ablation study, in-process. The experience memory
//! is built from the training bags exactly as `agent_driver memory build` does (into a
//! temporary store), then the planner chain (embedded reasoner, the in-process tool
//! library, the in-process memory) plans every keyframe of the validation bag once per
//! configuration — the full system and each stage switched off — and each run is scored
//! with `agent_driver_eval` in both conventions. Deterministic: no timing enters the
//! table or the JSON.

use std::path::{Path, PathBuf};

use agent_driver_eval::scenario::{load_scenario, Plan, PlanSet};
use agent_driver_eval::{aggregate, score_plans, Metrics};
use agent_driver_memory::{
    build_store, BuildOptions, Commonsense, ExperienceStore, Memory, MemoryConfig, OpenOptions,
    DEFAULT_HISTORY_DIM,
};
use agent_driver_planner::access::{LocalMemory, LocalTools};
use agent_driver_planner::chain::{
    plan_frame, ChainConfig, EmbeddedReasoner, FrameInputs, FrameOutcome, Reasoner, Services,
    Source, StageSwitches,
};
use agent_driver_tools::{ToolParams, ToolRegistry};
use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::latency::summarise_plan_bag;
use crate::{experience_records, read_bag, ScenarioKeyframe, Skips};

/// Options of `agent_driver ablate`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct AblateArgs {
    /// The scenario bag to plan and score (see docs/bags.md).
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "BAG", required_unless_present = "latency")
    )]
    pub bag: Option<PathBuf>,
    /// Training scenario bags the experience memory is built from.
    #[cfg_attr(feature = "cli", arg(long, num_args = 1.., value_name = "BAG", required_unless_present = "latency"))]
    pub train_bags: Vec<PathBuf>,
    /// The commonsense rule directory [default: the package's `params/commonsense`:
    /// `share/agent_driver` of the install, or the checkout; `agent_driver` fills it in].
    #[cfg_attr(feature = "cli", arg(long, value_name = "DIR"))]
    pub commonsense: Option<PathBuf>,
    /// Also write the report as JSON to FILE.
    #[cfg_attr(feature = "cli", arg(long, value_name = "FILE"))]
    pub json: Option<PathBuf>,
    /// Instead: summarise the per-stage latencies of the PlanResults in a recorded plan
    /// bag (e.g. the demo's), and the keyframes per second.
    #[cfg_attr(feature = "cli", arg(long, value_name = "PLAN_BAG", conflicts_with_all = ["bag", "train_bags"]))]
    pub latency: Option<PathBuf>,
    /// The PlanResult topic of `--latency`.
    #[cfg_attr(feature = "cli", arg(long, default_value = agent_driver_interfaces::topics::PLAN))]
    pub topic: String,
}

impl AblateArgs {
    /// The commonsense rule directory: as given, else `params/commonsense` (relative to
    /// the working directory, for library callers that do not fill it in).
    pub fn commonsense_dir(&self) -> PathBuf {
        self.commonsense
            .clone()
            .unwrap_or_else(|| PathBuf::from("params/commonsense"))
    }
}

/// One configuration of the study.
#[derive(Clone, Debug, Serialize)]
pub struct Configuration {
    /// Row name (`full`, `no_tools`, ...).
    pub name: &'static str,
    /// The stages that run.
    pub switches: StageSwitches,
}

/// The full system, then each stage switched off, in the paper's order.
pub fn configurations() -> Vec<Configuration> {
    let full = StageSwitches::default();
    let off = |name, f: fn(&mut StageSwitches)| {
        let mut s = StageSwitches::default();
        f(&mut s);
        Configuration { name, switches: s }
    };
    vec![
        Configuration {
            name: "full",
            switches: full,
        },
        off("no_tool_library", |s| s.tools = false),
        off("no_commonsense", |s| s.commonsense = false),
        off("no_experience", |s| s.experience = false),
        off("no_chain_of_thought", |s| s.chain_of_thought = false),
        off("no_task_plan", |s| s.task_plan = false),
        off("no_self_reflection", |s| s.reflection = false),
    ]
}

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct AblationRow {
    /// The configuration.
    pub config: Configuration,
    /// Keyframes the chain planned.
    pub planned: usize,
    /// Plans whose source is the fallback (a comfortable stop).
    pub fallbacks: usize,
    /// Plans changed by self-reflection.
    pub reflected: usize,
    /// Plans with a non-empty `reason`.
    pub with_reason: usize,
    /// Tool calls made over all frames.
    pub tool_calls: u64,
    /// The metrics (both conventions; `frames` is the divisor, `missing` the keyframes
    /// of the scenario without a plan).
    pub metrics: Metrics,
}

/// The whole study.
#[derive(Clone, Debug, Serialize)]
pub struct AblationReport {
    /// The scored bag.
    pub bag: String,
    /// The training bags.
    pub train_bags: Vec<String>,
    /// Experiences in the memory.
    pub experiences: usize,
    /// Keyframes read from the scored bag.
    pub keyframes: usize,
    /// One row per configuration, `full` first.
    pub rows: Vec<AblationRow>,
}

/// The in-process services of a study: tool registry and memory.
pub struct Setup {
    /// The tool library.
    pub registry: ToolRegistry,
    /// The memory (commonsense rules and the experience store).
    pub memory: Memory,
    /// Experiences in the store.
    pub experiences: usize,
    // the store's directory lives as long as the memory
    _dir: tempfile::TempDir,
}

/// Builds the experience memory from `train_bags` (as `memory build`) into a temporary
/// store and opens it with the rules of `commonsense`; no LLM re-ranking.
pub fn setup(train_bags: &[PathBuf], commonsense: &Path) -> Result<Setup> {
    let mut records = Vec::new();
    let mut skips = Skips::new();
    for bag in train_bags {
        let k = read_bag(bag)?;
        for (why, n) in &k.skips {
            *skips.entry(why).or_default() += n;
        }
        records.extend(experience_records(bag, &k, &mut skips));
    }
    for (why, n) in &skips {
        tracing::info!("memory: skipped {n} keyframes: {why}");
    }
    if records.is_empty() {
        bail!("no keyframe of the training bags made an experience");
    }
    let dir = tempfile::tempdir().context("creating a temporary directory for the store")?;
    let path = dir.path().join("experience.sqlite");
    let experiences = build_store(
        records,
        &path,
        BuildOptions {
            history_dim: DEFAULT_HISTORY_DIM,
            overwrite: false,
        },
    )
    .context("building the experience store")?;
    let store = ExperienceStore::open(
        &path,
        OpenOptions {
            create_if_missing: false,
            history_dim: DEFAULT_HISTORY_DIM,
        },
    )
    .context("opening the experience store")?;
    let rules = Commonsense::load_dir(commonsense)
        .with_context(|| format!("loading commonsense rules from {}", commonsense.display()))?;
    let memory = offline_memory(rules, store)?;
    Ok(Setup {
        registry: ToolRegistry::new(ToolParams::default()),
        memory,
        experiences,
        _dir: dir,
    })
}

/// Plans every keyframe with `cfg` through the embedded reasoner and the in-process
/// services; the outcomes in keyframe order.
pub fn plan_keyframes(
    frames: &[ScenarioKeyframe],
    setup: &Setup,
    cfg: &ChainConfig,
) -> Result<Vec<FrameOutcome>> {
    let rt = runtime()?;
    Ok(frames
        .iter()
        .map(|f| plan_one(&rt, f, setup, cfg))
        .collect())
}

/// A memory of `rules` and `store` without an LLM (no stage-two re-ranking), as the
/// in-process tools of this crate use it.
pub fn offline_memory(rules: Commonsense, store: ExperienceStore) -> Result<Memory> {
    Ok(Memory::new(
        rules,
        store,
        None,
        MemoryConfig {
            rerank_enabled: false,
            ..MemoryConfig::default()
        },
    )?)
}

/// The runtime [`plan_one`] wants (current thread, timers on).
pub fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .context("starting the async runtime")
}

/// Plans one keyframe (embedded reasoner, in-process tool library and memory).
pub fn plan_one(
    rt: &tokio::runtime::Runtime,
    f: &ScenarioKeyframe,
    setup: &Setup,
    cfg: &ChainConfig,
) -> FrameOutcome {
    plan_one_with(rt, f, setup, cfg, &EmbeddedReasoner)
}

/// Plans one keyframe with `reasoner`, in-process tool library and memory.
pub fn plan_one_with(
    rt: &tokio::runtime::Runtime,
    f: &ScenarioKeyframe,
    setup: &Setup,
    cfg: &ChainConfig,
    reasoner: &dyn Reasoner,
) -> FrameOutcome {
    let memory = LocalMemory(&setup.memory);
    let tools = LocalTools {
        registry: &setup.registry,
        frame: &f.frame,
    };
    let services = Services {
        tools: &tools,
        tools_fallback: None,
        memory: &memory,
        memory_fallback: None,
    };
    let inputs = FrameInputs {
        stamp: &f.stamp,
        ego: &f.ego,
        frame: &f.frame,
        missing: &[],
    };
    rt.block_on(plan_frame(&inputs, &services, reasoner, cfg))
}

/// The outcomes as the plan set `agent_driver_eval` scores (what a plan bag would hold).
pub fn plan_set(frames: &[ScenarioKeyframe], outcomes: &[FrameOutcome]) -> PlanSet {
    let mut set = PlanSet::default();
    for (f, o) in frames.iter().zip(outcomes) {
        let pts = |w: &[agent_driver_tools::frame::Vec2]| w.iter().map(|p| [p.x, p.y]).collect();
        let plan = Plan {
            waypoints: pts(&o.waypoints[..]),
            before_reflection: pts(&o.before_reflection[..]),
            source: o.source.as_str().into(),
            safety_candidate: o.candidate.as_str().into(),
        };
        if set.plans.insert(f.stamp_ns, plan).is_some() {
            set.duplicates += 1;
        }
    }
    set
}

/// Runs the study: builds the memory from `train_bags`, then [`study`].
pub fn ablate(bag: &Path, train_bags: &[PathBuf], commonsense: &Path) -> Result<AblationReport> {
    let setup = setup(train_bags, commonsense)?;
    let mut report = study(&setup, bag)?;
    report.train_bags = train_bags.iter().map(|b| b.display().to_string()).collect();
    Ok(report)
}

/// Plans and scores every configuration over the keyframes of `bag` with the services
/// of `setup`.
pub fn study(setup: &Setup, bag: &Path) -> Result<AblationReport> {
    let keyframes = read_bag(bag)?;
    for d in &keyframes.damage {
        tracing::warn!("{}: {d} (what could be read is used)", bag.display());
    }
    let scenario = load_scenario(bag).with_context(|| format!("loading {}", bag.display()))?;
    let mut rows = Vec::new();
    for config in configurations() {
        let cfg = ChainConfig {
            switches: config.switches.clone(),
            ..ChainConfig::default()
        };
        let outcomes = plan_keyframes(&keyframes.frames, setup, &cfg)?;
        let plans = plan_set(&keyframes.frames, &outcomes);
        let run = score_plans(&scenario.frames, config.name, &plans, true)?;
        let metrics = aggregate(&run.frames)?;
        let count = |p: fn(&FrameOutcome) -> bool| outcomes.iter().filter(|o| p(o)).count();
        rows.push(AblationRow {
            planned: outcomes.len(),
            fallbacks: count(|o| o.source == Source::Fallback),
            reflected: count(|o| o.source == Source::Reflected),
            with_reason: count(|o| !o.trace.degradations.is_empty()),
            tool_calls: outcomes.iter().map(|o| u64::from(o.tool_calls)).sum(),
            metrics,
            config,
        });
    }
    Ok(AblationReport {
        bag: bag.display().to_string(),
        train_bags: Vec::new(),
        experiences: setup.experiences,
        keyframes: keyframes.frames.len(),
        rows,
    })
}

impl AblationReport {
    /// The table, shaped like the paper's ablation table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "ablation on {} ({} keyframes; experience memory: {} experiences from {})\n",
            self.bag,
            self.keyframes,
            self.experiences,
            self.train_bags.join(", ")
        );
        s.push_str(&format!(
            "{:<22} {:>10} {:>10} {:>10} {:>10} {:>7} {:>9} {:>9}\n",
            "", "ST-P3", "ST-P3", "UniAD", "UniAD", "", "", ""
        ));
        s.push_str(&format!(
            "{:<22} {:>10} {:>10} {:>10} {:>10} {:>7} {:>9} {:>9}\n",
            "configuration",
            "L2 avg m",
            "coll avg%",
            "L2 avg m",
            "coll avg%",
            "frames",
            "fallback",
            "reflected"
        ));
        for r in &self.rows {
            let m = &r.metrics;
            s.push_str(&format!(
                "{:<22} {:>10.3} {:>10.3} {:>10.3} {:>10.3} {:>7} {:>9} {:>9}\n",
                r.config.name,
                m.stp3.l2[3],
                m.stp3.collision_percent[3],
                m.uniad.l2[3],
                m.uniad.collision_percent[3],
                m.frames - m.missing - m.invalid,
                r.fallbacks,
                r.reflected
            ));
        }
        s
    }
}

/// `agent_driver ablate`: prints the table (or the latency summary) and writes the JSON.
pub fn run(args: &AblateArgs) -> Result<()> {
    let json = if let Some(plan_bag) = &args.latency {
        let summary = summarise_plan_bag(plan_bag, &args.topic)?;
        print!("{}", summary.table());
        serde_json::to_string_pretty(&summary)?
    } else {
        let bag = args.bag.as_ref().context("--bag is required")?;
        let report = ablate(bag, &args.train_bags, &args.commonsense_dir())?;
        print!("{}", report.table());
        serde_json::to_string_pretty(&report)?
    };
    if let Some(path) = &args.json {
        std::fs::write(path, json + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
