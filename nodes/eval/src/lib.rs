//! Open-loop evaluation of agent_driver plans against a scenario bag's ground truth.
//!
//! `agent_driver eval` reads the scenario bag that was replayed (ground-truth ego future
//! and occupancy, odometry, scenes; see docs/bags.md) and one or more bags of recorded
//! `PlanResult`s, and reports L2 at 1/2/3 s and the collision rate at 1/2/3 s in the ST-P3
//! and UniAD conventions exactly as the reference code computes them (docs/eval.md says
//! how our REP 103 grids map onto the reference's index arithmetic). Baselines
//! (constant velocity, ego-only kinematics, the expert itself) are computed from the
//! scenario bag alone with `--baselines`.
//!
//! ```no_run
//! use agent_driver_eval::{score_baseline, scenario::load_scenario, Baseline, Report};
//!
//! # fn main() -> Result<(), agent_driver_eval::EvalError> {
//! let scenario = load_scenario("bags/val".as_ref())?;
//! let runs = vec![score_baseline(&scenario.frames, Baseline::ConstantVelocity)?];
//! let report = Report::from_runs("bags/val".into(), scenario.frames.len(), vec![], runs)?;
//! print!("{}", report.table());
//! # Ok(())
//! # }
//! ```

pub mod baselines;
pub mod geometry;
pub mod metric;
pub mod plot;
pub mod report;
pub mod scenario;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use agent_driver_bag::BagError;

pub use geometry::{Convention, GroundTruth, Occupancy, Waypoints};
pub use metric::{aggregate, merge_shards, FrameResult, FrameStatus, Metrics, RunKind, RunResult};
pub use report::Report;
use scenario::{KeyFrame, PlanSet};

/// Errors of the evaluation library.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The bag could not be read.
    #[error(transparent)]
    Bag(#[from] BagError),
    /// A topic the evaluation needs is not in the bag.
    #[error("{}: no topic {topic}", bag.display())]
    MissingTopic {
        /// The bag.
        bag: PathBuf,
        /// The topic.
        topic: String,
    },
    /// A message is unusable.
    #[error("{topic} at stamp {stamp_ns} ns: {reason}")]
    BadMessage {
        /// Its topic.
        topic: String,
        /// Its header stamp.
        stamp_ns: i64,
        /// What is wrong.
        reason: String,
    },
    /// A grid's geometry or size is unusable.
    #[error("bad grid: {0}")]
    BadGrid(String),
    /// Nothing to score.
    #[error("no keyframes to score (no /ground_truth/ego_future messages)")]
    NoFrames,
    /// Shards that cannot be merged.
    #[error("cannot merge shards: {0}")]
    Shards(String),
    /// Keyframes without a usable plan, and `--allow-missing` not given.
    #[error(
        "run {run}: {count} of {frames} keyframes have no usable plan (first at stamp {first_ns} ns); \
         pass --allow-missing to score them as the constant-velocity plan"
    )]
    MissingPlans {
        /// The run.
        run: String,
        /// Keyframes without a usable plan.
        count: usize,
        /// Keyframes in all.
        frames: usize,
        /// The first such stamp.
        first_ns: i64,
    },
    /// The constant-velocity plan needs odometry at the keyframe.
    #[error("keyframe at stamp {0} ns has no odometry, which the constant-velocity plan needs")]
    NoOdometry(i64),
    /// Writing an output failed.
    #[error("output: {0}")]
    Output(String),
}

/// The baselines `eval --baselines` adds, in table order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Baseline {
    /// Odometry twist held for 3 s.
    ConstantVelocity,
    /// Constant acceleration and yaw rate fitted on the 2 s odometry history.
    EgoOnly,
    /// The ground-truth future (must score 0 / 0).
    Expert,
}

impl Baseline {
    /// All baselines, in table order.
    pub const ALL: [Baseline; 3] = [
        Baseline::ConstantVelocity,
        Baseline::EgoOnly,
        Baseline::Expert,
    ];

    /// Row name.
    pub fn name(self) -> &'static str {
        match self {
            Baseline::ConstantVelocity => "constant_velocity",
            Baseline::EgoOnly => "ego_only",
            Baseline::Expert => "expert",
        }
    }
}

fn frame_result(
    frame: &KeyFrame,
    plan: &Waypoints,
    status: FrameStatus,
    source: String,
) -> FrameResult {
    let (l2, stp3, uniad) = metric::score_frame(plan, &frame.gt);
    FrameResult {
        stamp_ns: frame.stamp_ns,
        scene_token: frame.scene_token.clone(),
        frame_index: frame.frame_index,
        l2,
        stp3,
        uniad,
        status,
        source,
        waypoints: *plan,
    }
}

fn cv_plan(frame: &KeyFrame) -> Result<Waypoints, EvalError> {
    frame
        .odometry
        .as_ref()
        .map(baselines::constant_velocity)
        .ok_or(EvalError::NoOdometry(frame.stamp_ns))
}

/// Scores one baseline on keyframes.
pub fn score_baseline(frames: &[KeyFrame], baseline: Baseline) -> Result<RunResult, EvalError> {
    let mut out = Vec::with_capacity(frames.len());
    for f in frames {
        let plan = match baseline {
            Baseline::ConstantVelocity => cv_plan(f)?,
            Baseline::EgoOnly => {
                let odom = f
                    .odometry
                    .as_ref()
                    .ok_or(EvalError::NoOdometry(f.stamp_ns))?;
                baselines::ego_only(odom, &f.history)
            }
            Baseline::Expert => f.gt.future,
        };
        out.push(frame_result(f, &plan, FrameStatus::Planned, String::new()));
    }
    Ok(RunResult {
        name: baseline.name().into(),
        kind: RunKind::Baseline,
        unmatched_plans: 0,
        duplicate_plans: 0,
        frames: out,
    })
}

/// Scores a planner run's plans on keyframes. A keyframe without a usable plan is an error
/// unless `allow_missing`, in which case it is scored as the constant-velocity plan and
/// flagged `Missing` (no plan) or `Invalid` (not 6 finite waypoints).
pub fn score_plans(
    frames: &[KeyFrame],
    name: &str,
    plans: &PlanSet,
    allow_missing: bool,
) -> Result<RunResult, EvalError> {
    let mut out = Vec::with_capacity(frames.len());
    let mut missing = Vec::new();
    for f in frames {
        let found = plans.plans.get(&f.stamp_ns);
        match found.and_then(|p| p.usable()) {
            Some(w) => out.push(frame_result(
                f,
                &w,
                FrameStatus::Planned,
                found.map(|p| p.source.clone()).unwrap_or_default(),
            )),
            None => {
                missing.push(f.stamp_ns);
                if allow_missing {
                    let status = if found.is_some() {
                        FrameStatus::Invalid
                    } else {
                        FrameStatus::Missing
                    };
                    out.push(frame_result(f, &cv_plan(f)?, status, String::new()));
                }
            }
        }
    }
    if !missing.is_empty() && !allow_missing {
        return Err(EvalError::MissingPlans {
            run: name.into(),
            count: missing.len(),
            frames: frames.len(),
            first_ns: missing[0],
        });
    }
    let stamps: BTreeSet<i64> = frames.iter().map(|f| f.stamp_ns).collect();
    let unmatched = plans.plans.keys().filter(|t| !stamps.contains(t)).count();
    Ok(RunResult {
        name: name.into(),
        kind: RunKind::Planner,
        unmatched_plans: unmatched,
        duplicate_plans: plans.duplicates,
        frames: out,
    })
}

/// `agent_driver eval`: score recorded plans (and baselines) against a scenario bag.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct EvalArgs {
    /// The scenario bag that was replayed (ground truth, odometry, scenes).
    #[cfg_attr(feature = "cli", arg(long, value_name = "BAG"))]
    pub scenario: PathBuf,
    /// Bags of recorded PlanResults, one table row each; `LABEL=BAG` names the row
    /// (default: the bag's file name).
    #[cfg_attr(feature = "cli", arg(value_name = "[LABEL=]PLAN_BAG"))]
    pub plans: Vec<String>,
    /// Topic of the PlanResults in the plan bags.
    #[cfg_attr(feature = "cli", arg(long, default_value = agent_driver_interfaces::topics::PLAN))]
    pub plan_topic: String,
    /// Also score the baselines computed from the scenario bag: constant velocity,
    /// ego-only (constant acceleration and yaw rate from the 2 s history), expert.
    #[cfg_attr(feature = "cli", arg(long))]
    pub baselines: bool,
    /// Score keyframes without a usable plan as the constant-velocity plan (flagged)
    /// instead of failing.
    #[cfg_attr(feature = "cli", arg(long))]
    pub allow_missing: bool,
    /// Write the report, with per-frame values, as JSON to FILE.
    #[cfg_attr(feature = "cli", arg(long, value_name = "FILE"))]
    pub json: Option<PathBuf>,
    /// Write one BEV PNG per scene (and planner run) into DIR.
    #[cfg_attr(feature = "cli", arg(long, value_name = "DIR"))]
    pub plot: Option<PathBuf>,
}

/// Splits `LABEL=BAG` (a bare path gets its file name as label).
fn parse_plan_arg(arg: &str) -> (String, PathBuf) {
    if let Some((label, path)) = arg.split_once('=') {
        if !label.is_empty() && !label.contains('/') && !Path::new(arg).exists() {
            return (label.to_string(), PathBuf::from(path));
        }
    }
    let path = PathBuf::from(arg);
    let label = path
        .file_name()
        .map(|n| {
            let name = n.to_string_lossy();
            let name = name.strip_suffix(".zstd").unwrap_or(&name);
            [".mcap", ".db3"]
                .iter()
                .find_map(|ext| name.strip_suffix(ext))
                .unwrap_or(name)
                .to_string()
        })
        .filter(|n| !n.is_empty())
        .unwrap_or_else(|| arg.to_string());
    (label, path)
}

/// Runs `agent_driver eval`: prints the tables to stdout, writes `--json` and `--plot`
/// outputs, and returns the report.
pub fn run(args: &EvalArgs) -> anyhow::Result<Report> {
    use anyhow::Context as _;
    let scenario = scenario::load_scenario(&args.scenario)
        .with_context(|| format!("reading scenario bag {}", args.scenario.display()))?;
    if args.plans.is_empty() && !args.baselines {
        anyhow::bail!("nothing to score: give one or more plan bags, or --baselines");
    }
    let mut runs = Vec::new();
    let mut plan_sets = Vec::new();
    let mut names = BTreeSet::new();
    for arg in &args.plans {
        let (label, path) = parse_plan_arg(arg);
        if !names.insert(label.clone()) {
            anyhow::bail!("two plan bags are named {label}; name them with LABEL=BAG");
        }
        let plans = scenario::load_plans(&path, &args.plan_topic)
            .with_context(|| format!("reading plan bag {}", path.display()))?;
        let run = score_plans(&scenario.frames, &label, &plans, args.allow_missing)?;
        if run.unmatched_plans > 0 || run.duplicate_plans > 0 {
            eprintln!(
                "note: {label}: {} plans match no keyframe, {} keyframes had several plans (the last was scored)",
                run.unmatched_plans, run.duplicate_plans
            );
        }
        let flagged = run
            .frames
            .iter()
            .filter(|f| f.status != FrameStatus::Planned)
            .count();
        if flagged > 0 {
            eprintln!(
                "note: {label}: {flagged} keyframes without a usable plan were scored as constant velocity"
            );
        }
        runs.push(run);
        plan_sets.push((label, plans));
    }
    if args.baselines {
        for b in Baseline::ALL {
            runs.push(score_baseline(&scenario.frames, b)?);
        }
    }
    let report = Report::from_runs(
        args.scenario.display().to_string(),
        scenario.frames.len(),
        scenario.damage.clone(),
        runs,
    )?;
    print!("{}", report.table());
    if !scenario.damage.is_empty() {
        eprintln!(
            "warning: the scenario bag is damaged ({} places); only what could be read was scored",
            scenario.damage.len()
        );
    }
    if let Some(path) = &args.json {
        std::fs::write(path, report.to_json()?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(dir) = &args.plot {
        let written = plot::plot_scenes(&args.scenario, &scenario, &report, &plan_sets, dir)
            .with_context(|| format!("plotting into {}", dir.display()))?;
        eprintln!("wrote {} plots into {}", written.len(), dir.display());
    }
    Ok(report)
}

#[cfg(test)]
mod plan_arg_tests {
    use super::parse_plan_arg;

    #[test]
    fn a_bare_plan_bag_is_labelled_by_its_name_without_the_storage_extension() {
        for (arg, label) in [
            ("runs/ours", "ours"),
            ("runs/ours.mcap", "ours"),
            ("runs/ours.db3", "ours"),
            ("runs/ours_0.db3.zstd", "ours_0"),
            ("mine=runs/x.db3", "mine"),
        ] {
            assert_eq!(parse_plan_arg(arg).0, label, "{arg}");
        }
    }
}
