//! `agent_driver closed-loop`: driving episodes in highway-env, closed loop. A Python
//! bridge process (nodes/highway_env_bridge) runs the simulator and publishes each
//! decision step to the node graph, which plans; the baselines drive without a graph.
//! For every variant and density the seeds are dealt round-robin to `--workers`
//! (graph + bridge) pairs on their own `ROS_DOMAIN_ID`s, the bridge's `episodes.jsonl`
//! records are merged back in seed order and the results are printed as a table, one
//! summary line per run, and written to `OUT/summary.json` (see [`write_summary`]).
//! docs/closed_loop.md has the options and the bridge's contract.

use std::collections::btree_map::Entry;
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};

use crate::graph::{
    check_executables, fresh_dir, in_parallel, run_logged, GraphArgs, Managed, Progress,
};

/// Extra `-p` rules every graph variant gets (after the planner's, before the variant's
/// own and the user's).
const CLOSED_LOOP_RULES: &[&str] = &[
    // The tool windows at highway speeds (the defaults are sized for urban nuScenes
    // scenes): the leading vehicle within one 4 m lane and 2 s at 30 m/s, the front
    // objects over the three lanes around the ego and a 3 s plan at 30 m/s.
    "tool_server:leading_half_width:=2.0",
    "tool_server:leading_length:=60.0",
    "tool_server:front_half_width:=6.0",
    "tool_server:front_length:=90.0",
    "tool_server:surrounding_half_size:=20.0",
];

/// The prefix of the bridge's per-episode progress lines (`... episode 3/30 seed ...`).
const PROGRESS_PREFIX: &str = "highway_env_bridge: episode ";

/// The experience buckets of `--learn`'s learning line: label, fewest, most.
const LEARNING_BUCKETS: [(&str, u64, u64); 4] = [
    ("0-4", 0, 4),
    ("5-19", 5, 19),
    ("20-49", 20, 49),
    ("50+", 50, u64::MAX),
];

/// Options of `agent_driver closed-loop`.
#[derive(clap::Args, Debug, Clone)]
pub struct ClosedLoopArgs {
    /// Episodes per variant and density: seeds SEED, SEED+1, ... (ignored with --seeds).
    #[arg(long, default_value_t = 30)]
    pub episodes: usize,
    /// The first seed (with --episodes).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Explicit seeds, `a,b,c` (overrides --seed and --episodes), e.g. DiLu's
    /// 5838,2421,7294,9650,4176,6382,8765,1348,4213,2572,5678,8587,512,7523,6321,5214,31.
    #[arg(long, value_name = "LIST")]
    pub seeds: Option<String>,
    /// Lanes of the highway.
    #[arg(long, default_value_t = 4)]
    pub lanes: u32,
    /// Vehicle density, or a comma list (`2,2.5,3`) to run each.
    #[arg(long, default_value = "2.0", value_name = "D[,D...]")]
    pub density: String,
    /// Decision seconds per episode.
    #[arg(long, default_value_t = 30)]
    pub steps: u32,
    /// Output directory: one sub-directory per run, summary.json, success.png (replaced).
    #[arg(long, default_value = "target/closed_loop")]
    pub out: PathBuf,
    /// (graph + bridge) pairs per run, each driving a round-robin share of the seeds.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// ROS_DOMAIN_ID of the first pair; worker i uses this + i.
    #[arg(long, default_value_t = 42)]
    pub domain_id: u16,
    /// The variants to run, a comma list of planner, no_reflection, no_memory (the
    /// graph) and idm_mobil, constant_velocity (baselines, no graph).
    #[arg(
        long,
        default_value = "planner,no_reflection,no_memory,idm_mobil,constant_velocity",
        value_name = "LIST"
    )]
    pub variants: String,
    /// Have the bridge record its episodes (`--record`).
    #[arg(long)]
    pub record: bool,
    /// Learn while driving: each graph run serves its own copy of the store, to which
    /// the bridge adds every episode's experience (the original store is left as it is).
    #[arg(long)]
    pub learn: bool,
    /// Seconds the bridge waits for each plan (passed to the bridge).
    #[arg(long, default_value_t = 10.0)]
    pub plan_timeout: f64,
    /// Seconds the bridge waits for the graph to come up (passed to the bridge).
    #[arg(long, default_value_t = 60.0)]
    pub startup_timeout: f64,
    /// The bridge's Python interpreter [default: $AGENT_DRIVER_PYTHON, else python3].
    #[arg(long, value_name = "PATH")]
    pub python: Option<PathBuf>,
    /// The bridge script [default: BIN_DIR/highway_env_bridge (an install), else
    /// nodes/highway_env_bridge/bin/highway_env_bridge (a checkout)].
    #[arg(long, value_name = "PATH")]
    pub bridge: Option<PathBuf>,
    /// The reasoner, its endpoint, the executables and params.
    #[command(flatten)]
    pub graph: GraphArgs,
    /// An experience store to start from (each graph run gets a copy of it with
    /// `--learn`). Without it every graph run starts from an empty store of its own:
    /// the highway's experience comes from driving there (`--learn`), not from the urban
    /// scenes of the training bags.
    #[arg(long, value_name = "FILE")]
    pub memory_store: Option<PathBuf>,
}

/// What drives the ego car.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// The full planner graph.
    Planner,
    /// The graph without self-reflection.
    NoReflection,
    /// The graph without the experience and commonsense memory.
    NoMemory,
    /// highway-env's IDM with MOBIL lane changes, no graph.
    IdmMobil,
    /// Constant velocity, no graph.
    ConstantVelocity,
}

impl Variant {
    const ALL: [Variant; 5] = [
        Variant::Planner,
        Variant::NoReflection,
        Variant::NoMemory,
        Variant::IdmMobil,
        Variant::ConstantVelocity,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Variant::Planner => "planner",
            Variant::NoReflection => "no_reflection",
            Variant::NoMemory => "no_memory",
            Variant::IdmMobil => "idm_mobil",
            Variant::ConstantVelocity => "constant_velocity",
        }
    }

    /// The bridge's `--policy`.
    pub fn policy(self) -> &'static str {
        match self {
            Variant::Planner | Variant::NoReflection | Variant::NoMemory => "graph",
            Variant::IdmMobil => "idm",
            Variant::ConstantVelocity => "constant_velocity",
        }
    }

    pub fn uses_graph(self) -> bool {
        self.policy() == "graph"
    }

    /// The variant's own `-p` rules for the graph.
    pub fn rules(self) -> &'static [&'static str] {
        match self {
            Variant::NoReflection => &["planner:stages.reflection:=false"],
            Variant::NoMemory => &[
                "planner:stages.experience:=false",
                "planner:stages.commonsense:=false",
            ],
            _ => &[],
        }
    }
}

/// `planner,idm_mobil` -> the variants; unknown or repeated names are errors.
pub fn parse_variants(list: &str) -> Result<Vec<Variant>> {
    let mut out = Vec::new();
    for name in list.split(',').map(str::trim) {
        let Some(v) = Variant::ALL.iter().find(|v| v.name() == name) else {
            bail!(
                "unknown variant {name:?} in --variants (known: {})",
                Variant::ALL.map(Variant::name).join(", ")
            );
        };
        if out.contains(v) {
            bail!("variant {name} named twice in --variants");
        }
        out.push(*v);
    }
    Ok(out)
}

/// The seeds to drive: `--seeds`, else `--episodes` seeds from `--seed` on.
pub fn seed_list(seeds: Option<&str>, seed: u64, episodes: usize) -> Result<Vec<u64>> {
    let Some(list) = seeds else {
        if episodes == 0 {
            bail!("--episodes must be at least 1");
        }
        return (0..episodes as u64)
            .map(|i| seed.checked_add(i).context("--seed + --episodes overflows"))
            .collect();
    };
    let mut out = Vec::new();
    for item in list.split(',').map(str::trim) {
        let s: u64 = item
            .parse()
            .with_context(|| format!("--seeds: {item:?} is not a seed (a whole number)"))?;
        if out.contains(&s) {
            bail!("--seeds: seed {s} named twice");
        }
        out.push(s);
    }
    Ok(out)
}

/// `2,2.5,3` -> the densities (positive, finite, distinct at one decimal).
pub fn parse_densities(list: &str) -> Result<Vec<f64>> {
    let mut out: Vec<f64> = Vec::new();
    for item in list.split(',').map(str::trim) {
        let d: f64 = item
            .parse()
            .with_context(|| format!("--density: {item:?} is not a number"))?;
        if !d.is_finite() || d <= 0.0 {
            bail!("--density: {item} must be a positive number");
        }
        if out.iter().any(|o| density_label(*o) == density_label(d)) {
            bail!("--density: {item} named twice");
        }
        out.push(d);
    }
    Ok(out)
}

/// A density as printed and passed to the bridge: one decimal (`2.0`), more only where
/// it has more (`2.25`).
pub fn density_label(d: f64) -> String {
    let one = format!("{d:.1}");
    if one.parse::<f64>() == Ok(d) {
        one
    } else {
        d.to_string()
    }
}

/// Deals `seeds` round-robin into `n` groups (seed i to group i % n; some groups are
/// empty when there are fewer seeds than groups).
pub fn deal<T: Clone>(seeds: &[T], n: usize) -> Vec<Vec<T>> {
    let n = n.max(1);
    let mut groups = vec![Vec::new(); n];
    for (i, s) in seeds.iter().enumerate() {
        groups[i % n].push(s.clone());
    }
    groups
}

/// The interpreter for the bridge: `--python`, else `$AGENT_DRIVER_PYTHON` (when set and
/// not empty), else `python3`.
pub fn python_for(arg: Option<&Path>, env: Option<OsString>) -> PathBuf {
    match (arg, env) {
        (Some(p), _) => p.to_path_buf(),
        (None, Some(e)) if !e.is_empty() => PathBuf::from(e),
        _ => PathBuf::from("python3"),
    }
}

/// The bridge script: `--bridge` (which must exist), else `BIN_DIR/highway_env_bridge`
/// (the ament install layout), else the checkout's script under `cwd`.
pub fn bridge_for(arg: Option<&Path>, bin_dir: &Path, cwd: &Path) -> Result<PathBuf> {
    if let Some(b) = arg {
        if !b.is_file() {
            bail!("--bridge {}: no such file", b.display());
        }
        return Ok(std::path::absolute(b)?);
    }
    let installed = bin_dir.join("highway_env_bridge");
    let checkout = cwd.join("nodes/highway_env_bridge/bin/highway_env_bridge");
    for p in [&installed, &checkout] {
        if p.is_file() {
            return Ok(std::path::absolute(p)?);
        }
    }
    bail!(
        "no highway-env bridge: neither {} nor {} exists (give --bridge)",
        installed.display(),
        checkout.display()
    )
}

/// `highway_env_bridge: episode 3/30 seed ...` -> 3.
fn parse_episode_progress(line: &str) -> Option<usize> {
    let rest = line.strip_prefix(PROGRESS_PREFIX)?;
    rest.split('/').next()?.trim().parse().ok()
}

/// An episode's outcome class.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Outcome {
    Success,
    Collision,
    OffRoad,
    /// `error`, an unknown outcome, or a seed the bridge did not finish.
    Error,
}

fn outcome(record: &Value) -> Outcome {
    match record.get("outcome").and_then(Value::as_str) {
        Some("success") => Outcome::Success,
        Some("collision") => Outcome::Collision,
        Some("off_road") => Outcome::OffRoad,
        _ => Outcome::Error,
    }
}

/// A finite number under `key`, `None` when missing, null or not a number.
fn num(record: &Value, key: &str) -> Option<f64> {
    record
        .get(key)
        .and_then(Value::as_f64)
        .filter(|v| v.is_finite())
}

/// The mean of the values present (`None` when none is).
fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let (sum, n) = values
        .flatten()
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// The sum of the values present (`None` when none is).
fn total(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    values
        .flatten()
        .fold(None, |acc, v| Some(acc.unwrap_or(0.0) + v))
}

/// The `p`-th percentile of `sorted` (ascending), interpolated linearly between the
/// closest ranks (numpy's default); `None` when empty.
pub fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let rank = (p / 100.0).clamp(0.0, 1.0) * last as f64;
    let (lo, hi) = (rank.floor() as usize, rank.ceil() as usize);
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * (rank - lo as f64))
}

/// The aggregates of one run (one variant at one density).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Aggregate {
    pub episodes: usize,
    pub success: usize,
    pub collision: usize,
    pub off_road: usize,
    pub error: usize,
    pub mean_speed: Option<f64>,
    pub mean_distance: Option<f64>,
    pub mean_lane_changes: Option<f64>,
    pub mean_max_abs_accel: Option<f64>,
    pub mean_max_abs_jerk: Option<f64>,
    /// Plans with a latency (all episodes' `latency_ms` entries).
    pub latency_samples: usize,
    pub latency_ms_median: Option<f64>,
    pub latency_ms_p95: Option<f64>,
    pub plans: Option<f64>,
    pub fallbacks: Option<f64>,
    pub plan_misses: Option<f64>,
    pub lateral_error_mean: Option<f64>,
    pub speed_error_mean: Option<f64>,
    /// Plans per source (`embedded`, `reflected`, ...), summed over the episodes.
    pub sources: BTreeMap<String, f64>,
}

impl Aggregate {
    fn pct(&self, k: usize) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            100.0 * k as f64 / self.episodes as f64
        }
    }

    fn to_json(&self) -> Value {
        json!({
            "episodes": self.episodes,
            "success": self.success,
            "collision": self.collision,
            "off_road": self.off_road,
            "error": self.error,
            "success_pct": self.pct(self.success),
            "collision_pct": self.pct(self.collision),
            "off_road_pct": self.pct(self.off_road),
            "mean_speed": self.mean_speed,
            "mean_distance": self.mean_distance,
            "mean_lane_changes": self.mean_lane_changes,
            "mean_max_abs_accel": self.mean_max_abs_accel,
            "mean_max_abs_jerk": self.mean_max_abs_jerk,
            "latency_samples": self.latency_samples,
            "latency_ms_median": self.latency_ms_median,
            "latency_ms_p95": self.latency_ms_p95,
            "plans": self.plans,
            "fallbacks": self.fallbacks,
            "plan_misses": self.plan_misses,
            "lateral_error_mean": self.lateral_error_mean,
            "speed_error_mean": self.speed_error_mean,
            "sources": self.sources,
        })
    }
}

/// Aggregates episode records: outcome counts, means over the episodes that have each
/// value, latency median and p95 over all plans, totals of the plan counters.
pub fn aggregate(records: &[Value]) -> Aggregate {
    let mut a = Aggregate {
        episodes: records.len(),
        ..Aggregate::default()
    };
    for r in records {
        match outcome(r) {
            Outcome::Success => a.success += 1,
            Outcome::Collision => a.collision += 1,
            Outcome::OffRoad => a.off_road += 1,
            Outcome::Error => a.error += 1,
        }
    }
    let of = |key: &'static str| records.iter().map(move |r| num(r, key));
    a.mean_speed = mean(of("mean_speed"));
    a.mean_distance = mean(of("distance"));
    a.mean_lane_changes = mean(of("lane_changes"));
    a.mean_max_abs_accel = mean(of("max_abs_accel"));
    a.mean_max_abs_jerk = mean(of("max_abs_jerk"));
    a.plans = total(of("plans"));
    a.fallbacks = total(of("fallbacks"));
    a.plan_misses = total(of("plan_misses"));
    a.lateral_error_mean = mean(of("lateral_error_mean"));
    a.speed_error_mean = mean(of("speed_error_mean"));
    for r in records {
        for (source, n) in r
            .get("sources")
            .and_then(Value::as_object)
            .into_iter()
            .flatten()
        {
            if let Some(n) = n.as_f64().filter(|n| n.is_finite()) {
                *a.sources.entry(source.clone()).or_default() += n;
            }
        }
    }
    let mut latencies: Vec<f64> = records
        .iter()
        .filter_map(|r| r.get("latency_ms").and_then(Value::as_array))
        .flatten()
        .filter_map(Value::as_f64)
        .filter(|v| v.is_finite())
        .collect();
    latencies.sort_by(f64::total_cmp);
    a.latency_samples = latencies.len();
    a.latency_ms_median = percentile(&latencies, 50.0);
    a.latency_ms_p95 = percentile(&latencies, 95.0);
    a
}

/// `planner (4 lanes, density 2.0): success 93.3 % (28/30)`.
pub fn summary_line(variant: &str, lanes: u32, density: f64, success: usize, n: usize) -> String {
    let pct = if n == 0 {
        0.0
    } else {
        100.0 * success as f64 / n as f64
    };
    format!("{variant} ({lanes} lanes, density {density:.1}): success {pct:.1} % ({success}/{n})")
}

/// One non-empty experience bucket of the learning line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Bucket {
    pub label: &'static str,
    pub min: u64,
    pub max: u64,
    pub episodes: usize,
    pub success: usize,
}

/// Success per bucket of `experiences` (the memory's episodes when the episode began);
/// records without that count are left out, empty buckets too.
pub fn learning_buckets<'a>(records: impl IntoIterator<Item = &'a Value>) -> Vec<Bucket> {
    let mut buckets: Vec<Bucket> = LEARNING_BUCKETS
        .iter()
        .map(|&(label, min, max)| Bucket {
            label,
            min,
            max,
            episodes: 0,
            success: 0,
        })
        .collect();
    for r in records {
        let Some(exp) = r.get("experiences").and_then(Value::as_u64) else {
            continue;
        };
        if let Some(b) = buckets.iter_mut().find(|b| (b.min..=b.max).contains(&exp)) {
            b.episodes += 1;
            b.success += usize::from(outcome(r) == Outcome::Success);
        }
    }
    buckets.retain(|b| b.episodes > 0);
    buckets
}

/// `planner learning: 0-4 exp 60.0 % (3/5), 5-19 exp 80.0 % (12/15)`.
pub fn learning_line(variant: &str, buckets: &[Bucket]) -> String {
    let parts: Vec<String> = buckets
        .iter()
        .map(|b| {
            let pct = 100.0 * b.success as f64 / b.episodes.max(1) as f64;
            format!("{} exp {pct:.1} % ({}/{})", b.label, b.success, b.episodes)
        })
        .collect();
    if parts.is_empty() {
        format!("{variant} learning: no episode has an experience count")
    } else {
        format!("{variant} learning: {}", parts.join(", "))
    }
}

/// One variant at one density: its seeds, directory and (after running) records.
struct Run {
    variant: Variant,
    density: f64,
    /// Relative to OUT: `<variant>/density-<D>`.
    rel_dir: PathBuf,
    /// Records in seed order (a synthesised `error` record for each seed not finished).
    records: Vec<Value>,
    /// Seeds the bridge did not finish.
    missing: usize,
    /// The run's bridges all ran to a zero exit status.
    bridges_ok: bool,
}

/// What the whole job shares.
struct Ctx<'a> {
    args: &'a ClosedLoopArgs,
    bin_dir: PathBuf,
    python: PathBuf,
    bridge: PathBuf,
    /// The absolute experience store to start from (`--memory-store`; graph variants).
    store: Option<PathBuf>,
    progress: Progress,
}

/// What one (graph +) bridge pair left.
struct GroupResult {
    records: Vec<Value>,
    bridge_ok: bool,
}

/// Runs the closed-loop episodes, prints the tables and writes summary.json; exit code 1
/// when a seed was not finished or a bridge failed.
pub fn run(args: &ClosedLoopArgs) -> Result<ExitCode> {
    let variants = parse_variants(&args.variants)?;
    let densities = parse_densities(&args.density)?;
    let seeds = seed_list(args.seeds.as_deref(), args.seed, args.episodes)?;
    if args.workers == 0 || args.workers > 32 {
        bail!("--workers must be 1..=32, got {}", args.workers);
    }
    if args.lanes == 0 || args.steps == 0 {
        bail!("--lanes and --steps must be at least 1");
    }
    for (name, v) in [
        ("--plan-timeout", args.plan_timeout),
        ("--startup-timeout", args.startup_timeout),
    ] {
        if !v.is_finite() || v <= 0.0 {
            bail!("{name} must be a positive number of seconds, got {v}");
        }
    }
    args.graph.check()?;
    let bin_dir = args.graph.bin_dir()?;
    let any_graph = variants.iter().any(|v| v.uses_graph());
    if any_graph {
        check_executables(&bin_dir, &["planner", "tool_server", "memory_service"])?;
    }
    let cwd = std::env::current_dir().context("the current directory")?;
    let bridge = bridge_for(args.bridge.as_deref(), &bin_dir, &cwd)?;
    let python = python_for(
        args.python.as_deref(),
        std::env::var_os("AGENT_DRIVER_PYTHON"),
    );
    fresh_dir(&args.out)?;
    let store = match &args.memory_store {
        Some(f) if any_graph => {
            if !f.is_file() {
                bail!("--memory-store {}: no such file", f.display());
            }
            Some(std::path::absolute(f)?)
        }
        _ => None,
    };

    let mut runs: Vec<Run> = Vec::new();
    for &density in &densities {
        for &variant in &variants {
            runs.push(Run {
                variant,
                density,
                rel_dir: Path::new(variant.name())
                    .join(format!("density-{}", density_label(density))),
                records: Vec::new(),
                missing: 0,
                bridges_ok: true,
            });
        }
    }
    let total_episodes = runs.len() * seeds.len();
    eprintln!(
        "closed-loop: {} episodes: {} seed(s) x {} variant(s) x {} densit{}, {} lanes, {} s each, {} worker(s), bridge {}",
        total_episodes,
        seeds.len(),
        variants.len(),
        densities.len(),
        if densities.len() == 1 { "y" } else { "ies" },
        args.lanes,
        args.steps,
        args.workers,
        bridge.display()
    );
    let ctx = Ctx {
        args,
        bin_dir,
        python,
        bridge,
        store,
        progress: Progress::new(total_episodes, "episodes"),
    };
    let started = Instant::now();
    for run in &mut runs {
        run_one(&ctx, run, &seeds);
    }
    ctx.progress.finish();
    eprintln!(
        "closed-loop: the episodes took {:.1} s\n",
        started.elapsed().as_secs_f64()
    );

    print!("{}", report(args, &densities, &runs));
    let summary = args.out.join("summary.json");
    write_summary(args, &seeds, &densities, &runs, &summary)?;
    eprintln!("closed-loop: summary in {}", summary.display());
    plot(&ctx, &summary);

    let missing: usize = runs.iter().map(|r| r.missing).sum();
    let failed = runs.iter().filter(|r| !r.bridges_ok).count();
    if missing > 0 || failed > 0 {
        eprintln!(
            "closed-loop: {missing} episode(s) not finished, {failed} run(s) with a failed bridge (see the bridge.log files under {})",
            args.out.display()
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs one variant at one density on the workers and fills in its records.
fn run_one(ctx: &Ctx, run: &mut Run, seeds: &[u64]) {
    let groups = deal(seeds, ctx.args.workers);
    let dir = ctx.args.out.join(&run.rel_dir);
    let this: &Run = run;
    let busy: Vec<usize> = (0..groups.len())
        .filter(|&i| !groups[i].is_empty())
        .collect();
    let results = in_parallel(&busy, |&i| {
        run_group(ctx, this, i, &groups[i], &dir.join(format!("worker-{i}")))
    });
    let mut by_seed: BTreeMap<u64, Value> = BTreeMap::new();
    let mut why: BTreeMap<usize, String> = BTreeMap::new();
    for (&i, result) in busy.iter().zip(results) {
        match result {
            Ok(g) => {
                run.bridges_ok &= g.bridge_ok;
                for r in g.records {
                    let Some(seed) = r.get("seed").and_then(Value::as_u64) else {
                        continue;
                    };
                    if !groups[i].contains(&seed) {
                        eprintln!(
                            "closed-loop: warning: {} worker {i}: a record for seed {seed}, which it was not given; ignored",
                            run.rel_dir.display()
                        );
                    } else if let Entry::Vacant(e) = by_seed.entry(seed) {
                        e.insert(r);
                    } else {
                        eprintln!(
                            "closed-loop: warning: {} worker {i}: seed {seed} recorded twice; the first record kept",
                            run.rel_dir.display()
                        );
                    }
                }
            }
            Err(e) => {
                run.bridges_ok = false;
                eprintln!(
                    "\nclosed-loop: {} worker {i} failed: {e:#}",
                    run.rel_dir.display()
                );
                why.insert(i, format!("{e:#}"));
            }
        }
    }
    for (k, &seed) in seeds.iter().enumerate() {
        let worker = k % groups.len();
        let record = by_seed.remove(&seed).unwrap_or_else(|| {
            run.missing += 1;
            let error = why.get(&worker).cloned().unwrap_or_else(|| {
                format!(
                    "not finished by the bridge (see {})",
                    run.rel_dir
                        .join(format!("worker-{worker}/bridge.log"))
                        .display()
                )
            });
            json!({
                "seed": seed,
                "variant": run.variant.name(),
                "policy": run.variant.policy(),
                "lanes": ctx.args.lanes,
                "density": run.density,
                "steps": ctx.args.steps,
                "outcome": "error",
                "error": error,
                "finished": false,
            })
        });
        run.records.push(record);
    }
}

/// One worker of a run: the graph (graph variants), then the bridge to its end, then the
/// graph stopped; returns the records of the worker's episodes.jsonl.
fn run_group(
    ctx: &Ctx,
    run: &Run,
    worker: usize,
    seeds: &[u64],
    dir: &Path,
) -> Result<GroupResult> {
    let args = ctx.args;
    let started = prepare(ctx, run, worker, dir);
    if started.is_err() {
        ctx.progress.advance(seeds.len());
    }
    let (domain, dir, mut graph) = started?;

    let mut cmd = Command::new(&ctx.python);
    cmd.arg(&ctx.bridge)
        .arg("--seeds")
        .arg(
            seeds
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(","),
        )
        .arg("--lanes")
        .arg(args.lanes.to_string())
        .arg("--density")
        .arg(density_label(run.density))
        .arg("--steps")
        .arg(args.steps.to_string())
        .arg("--policy")
        .arg(run.variant.policy())
        .arg("--variant")
        .arg(run.variant.name())
        .arg("--out")
        .arg(&dir)
        .arg("--plan-timeout")
        .arg(args.plan_timeout.to_string())
        .arg("--startup-timeout")
        .arg(args.startup_timeout.to_string())
        .env("ROS_DOMAIN_ID", domain.to_string());
    if args.record {
        cmd.arg("--record");
    }
    if args.learn {
        cmd.arg("--learn");
    }
    let mut last_done = 0;
    let status = run_logged("the bridge", cmd, &dir.join("bridge.log"), |line| {
        if let Some(done) = parse_episode_progress(line) {
            ctx.progress.advance(done.saturating_sub(last_done));
            last_done = done.max(last_done);
        }
    });
    ctx.progress.advance(seeds.len().saturating_sub(last_done));
    if let Some(g) = graph.as_mut() {
        if let Some(s) = g.exited() {
            eprintln!(
                "\nclosed-loop: {} worker {worker}: the graph exited early ({s}); see {}",
                run.rel_dir.display(),
                dir.join("graph.log").display()
            );
        }
        g.stop(Duration::from_secs(15));
    }
    let status = status?;
    if !status.success() {
        eprintln!(
            "\nclosed-loop: {} worker {worker}: the bridge failed ({status}); see {}",
            run.rel_dir.display(),
            dir.join("bridge.log").display()
        );
    }
    Ok(GroupResult {
        records: read_episodes(&dir.join("episodes.jsonl"))?,
        bridge_ok: status.success(),
    })
}

/// A worker's directory (absolute), domain id and graph (graph variants; with `--learn`
/// on its own copy of the store).
fn prepare(
    ctx: &Ctx,
    run: &Run,
    worker: usize,
    dir: &Path,
) -> Result<(u16, PathBuf, Option<Managed>)> {
    let args = ctx.args;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let dir = std::path::absolute(dir)?;
    let domain = args
        .domain_id
        .checked_add(worker as u16)
        .context("--domain-id + worker overflows")?;
    let graph = if run.variant.uses_graph() {
        let own = dir.join("experience.sqlite");
        let (store, create) = match &ctx.store {
            Some(store) if args.learn => (copy_store(store, &own)?, false),
            Some(store) => (store.clone(), false),
            // a new empty store of this run's own
            None => (own, true),
        };
        let extra: Vec<String> = CLOSED_LOOP_RULES
            .iter()
            .chain(run.variant.rules())
            .map(|r| r.to_string())
            .collect();
        Some(args.graph.launch(
            "closed-loop",
            &ctx.bin_dir,
            domain,
            &[
                "use_sim_time:=true".to_string(),
                format!("memory_service:store_path:={}", store.display()),
                format!("memory_service:create_if_missing:={create}"),
            ],
            &extra,
            &dir.join("graph.log"),
        )?)
    } else {
        None
    };
    Ok((domain, dir, graph))
}

/// The store's files (the database and its write-ahead log) copied to `to`.
fn copy_store(from: &Path, to: &Path) -> Result<PathBuf> {
    for suffix in ["", "-wal"] {
        let mut src = from.as_os_str().to_os_string();
        src.push(suffix);
        let src = PathBuf::from(src);
        if suffix.is_empty() || src.exists() {
            let mut dst = to.as_os_str().to_os_string();
            dst.push(suffix);
            std::fs::copy(&src, &dst)
                .with_context(|| format!("copying {} to {}", src.display(), to.display()))?;
        }
    }
    Ok(std::path::absolute(to)?)
}

/// The JSON objects of an episodes.jsonl (none when it is missing); a line that does not
/// parse (a bridge killed mid-write) is skipped with a warning.
fn read_episodes(path: &Path) -> Result<Vec<Value>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<Value>(line) {
            Ok(v) if v.is_object() => out.push(v),
            _ => eprintln!(
                "closed-loop: warning: {}:{}: not a JSON object; skipped",
                path.display(),
                n + 1
            ),
        }
    }
    Ok(out)
}

/// `-` for a missing value, else the value with `decimals`.
fn cell(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.decimals$}"))
}

/// Columns padded to their widest cell, the first left-aligned, the rest right-aligned.
fn table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut widths: Vec<usize> = header.iter().map(|h| h.len()).collect();
    for row in rows {
        for (w, c) in widths.iter_mut().zip(row) {
            *w = (*w).max(c.len());
        }
    }
    let line = |cells: Vec<&str>| {
        let mut s = String::new();
        for (i, (c, w)) in cells.iter().zip(&widths).enumerate() {
            if i == 0 {
                let _ = write!(s, "{c:<w$}");
            } else {
                let _ = write!(s, "  {c:>w$}");
            }
        }
        s + "\n"
    };
    let mut out = line(header.to_vec());
    for row in rows {
        out += &line(row.iter().map(String::as_str).collect());
    }
    out
}

/// The printed report: per density a table, then the summary lines, then (with
/// `--learn`) the learning lines.
fn report(args: &ClosedLoopArgs, densities: &[f64], runs: &[Run]) -> String {
    const HEADER: [&str; 17] = [
        "variant",
        "episodes",
        "success %",
        "collision %",
        "off-road %",
        "errors",
        "speed m/s",
        "distance m",
        "lane changes",
        "max|accel|",
        "max|jerk|",
        "latency p50 ms",
        "latency p95 ms",
        "fallbacks",
        "plan misses",
        "lateral err m",
        "speed err m/s",
    ];
    let mut out = String::new();
    for &d in densities {
        let rows: Vec<Vec<String>> = runs
            .iter()
            .filter(|r| r.density == d)
            .map(|r| {
                let a = aggregate(&r.records);
                vec![
                    r.variant.name().to_string(),
                    a.episodes.to_string(),
                    format!("{:.1}", a.pct(a.success)),
                    format!("{:.1}", a.pct(a.collision)),
                    format!("{:.1}", a.pct(a.off_road)),
                    a.error.to_string(),
                    cell(a.mean_speed, 2),
                    cell(a.mean_distance, 1),
                    cell(a.mean_lane_changes, 2),
                    cell(a.mean_max_abs_accel, 2),
                    cell(a.mean_max_abs_jerk, 2),
                    cell(a.latency_ms_median, 1),
                    cell(a.latency_ms_p95, 1),
                    cell(a.fallbacks, 0),
                    cell(a.plan_misses, 0),
                    cell(a.lateral_error_mean, 3),
                    cell(a.speed_error_mean, 3),
                ]
            })
            .collect();
        let _ = writeln!(
            out,
            "closed loop: {} lanes, density {}, {} s per episode",
            args.lanes,
            density_label(d),
            args.steps
        );
        out += &table(&HEADER, &rows);
        out += "\n";
    }
    for r in runs {
        let a = aggregate(&r.records);
        out += &summary_line(
            r.variant.name(),
            args.lanes,
            r.density,
            a.success,
            a.episodes,
        );
        out += "\n";
    }
    if args.learn {
        let mut seen = Vec::new();
        for r in runs.iter().filter(|r| r.variant.uses_graph()) {
            if seen.contains(&r.variant) {
                continue;
            }
            seen.push(r.variant);
            let records = runs
                .iter()
                .filter(|o| o.variant == r.variant)
                .flat_map(|o| &o.records);
            out += &learning_line(r.variant.name(), &learning_buckets(records));
            out += "\n";
        }
    }
    out
}

/// Writes `OUT/summary.json`:
///
/// ```text
/// {
///   "lanes": 4, "steps": 30, "seeds": [5838, ...], "densities": [2.0, 2.5],
///   "variants": ["planner", ...], "learn": false, "record": false,
///   "reasoner": "embedded", "workers": 1,
///   "runs": [                           // per density, per variant (command-line order)
///     {
///       "variant": "planner", "policy": "graph", "lanes": 4, "density": 2.0,
///       "success_rate": 0.933,          // 0..1, what the success plot draws
///       "dir": "planner/density-2.0",   // relative to OUT; worker-<i>/ inside
///       "missing": 0,                   // seeds the bridge did not finish
///       "bridges_ok": true,             // every bridge exited with status 0
///       "aggregate": {
///         "episodes": 30, "success": 28, "collision": 1, "off_road": 0, "error": 1,
///         "success_pct": 93.33, "collision_pct": 3.33, "off_road_pct": 0.0,
///         "mean_speed": 24.1, "mean_distance": 723.0, "mean_lane_changes": 2.0,
///         "mean_max_abs_accel": 3.1, "mean_max_abs_jerk": 8.0,
///         "latency_samples": 1800, "latency_ms_median": 12.0, "latency_ms_p95": 20.5,
///         "plans": 1800, "fallbacks": 0, "plan_misses": 0,
///         "lateral_error_mean": 0.2, "speed_error_mean": 0.4,
///         "sources": {"embedded": 1780, "reflected": 20}   // plans per source, summed
///       },                              // a mean or total is null when no episode has it
///       "learning": [                   // with --learn, graph variants; non-empty buckets
///         {"experiences": "0-4", "min": 0, "max": 4, "episodes": 5, "success": 3,
///          "success_pct": 60.0}         // "max" is null for "50+"
///       ],
///       "episodes": [ ... ]             // the bridge's records in seed order; a seed it
///     }                                 // did not finish: outcome "error", "finished": false
///   ]
/// }
/// ```
fn write_summary(
    args: &ClosedLoopArgs,
    seeds: &[u64],
    densities: &[f64],
    runs: &[Run],
    path: &Path,
) -> Result<()> {
    let runs_json: Vec<Value> = runs
        .iter()
        .map(|r| {
            let learning: Vec<Value> = if args.learn && r.variant.uses_graph() {
                learning_buckets(&r.records)
                    .into_iter()
                    .map(|b| {
                        json!({
                            "experiences": b.label,
                            "min": b.min,
                            "max": (b.max != u64::MAX).then_some(b.max),
                            "episodes": b.episodes,
                            "success": b.success,
                            "success_pct": 100.0 * b.success as f64 / b.episodes.max(1) as f64,
                        })
                    })
                    .collect()
            } else {
                Vec::new()
            };
            let a = aggregate(&r.records);
            json!({
                "variant": r.variant.name(),
                "policy": r.variant.policy(),
                "lanes": args.lanes,
                "density": r.density,
                "success_rate": a.pct(a.success) / 100.0,
                "dir": r.rel_dir.display().to_string(),
                "missing": r.missing,
                "bridges_ok": r.bridges_ok,
                "aggregate": a.to_json(),
                "learning": learning,
                "episodes": r.records,
            })
        })
        .collect();
    let mut variants: Vec<&str> = Vec::new();
    for r in runs {
        if !variants.contains(&r.variant.name()) {
            variants.push(r.variant.name());
        }
    }
    let summary = json!({
        "lanes": args.lanes,
        "steps": args.steps,
        "seeds": seeds,
        "densities": densities,
        "variants": variants,
        "learn": args.learn,
        "record": args.record,
        "reasoner": args.graph.reasoner,
        "workers": args.workers,
        "runs": runs_json,
    });
    std::fs::write(path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", path.display()))
}

/// Draws OUT/success.png with the bridge (`--plot-summary`) when the interpreter has
/// matplotlib; any failure is a warning.
fn plot(ctx: &Ctx, summary: &Path) {
    let has_matplotlib = Command::new(&ctx.python)
        .args(["-c", "import matplotlib"])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !has_matplotlib {
        eprintln!(
            "closed-loop: no plot ({} cannot import matplotlib)",
            ctx.python.display()
        );
        return;
    }
    let png = ctx.args.out.join("success.png");
    let log = ctx.args.out.join("plot.log");
    let mut cmd = Command::new(&ctx.python);
    cmd.arg(&ctx.bridge)
        .arg("--plot-summary")
        .arg(summary)
        .arg("--out")
        .arg(&png);
    match run_logged("the bridge's plot", cmd, &log, |_| {}) {
        Ok(s) if s.success() => eprintln!("closed-loop: success plot in {}", png.display()),
        Ok(s) => eprintln!(
            "closed-loop: warning: the plot failed ({s}); see {}",
            log.display()
        ),
        Err(e) => eprintln!("closed-loop: warning: the plot failed: {e:#}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_come_from_the_list_or_from_seed_and_episodes() {
        assert_eq!(seed_list(None, 0, 3).unwrap(), [0, 1, 2]);
        assert_eq!(seed_list(None, 100, 2).unwrap(), [100, 101]);
        assert_eq!(
            seed_list(Some("5838, 2421,7294"), 7, 30).unwrap(),
            [5838, 2421, 7294]
        );
        assert!(seed_list(None, 0, 0).is_err());
        assert!(seed_list(None, u64::MAX, 2).is_err());
        for bad in ["", "1,,2", "1,x", "-3", "1,2,1"] {
            assert!(seed_list(Some(bad), 0, 1).is_err(), "{bad:?}");
        }
        let dilu =
            "5838,2421,7294,9650,4176,6382,8765,1348,4213,2572,5678,8587,512,7523,6321,5214,31";
        let s = seed_list(Some(dilu), 0, 30).unwrap();
        assert_eq!(s.len(), 17);
        assert_eq!((s[0], s[16]), (5838, 31));
    }

    #[test]
    fn densities_are_a_comma_list() {
        assert_eq!(parse_densities("2.0").unwrap(), [2.0]);
        assert_eq!(parse_densities("2, 2.5,3").unwrap(), [2.0, 2.5, 3.0]);
        for bad in ["", "0", "-1", "x", "2,2.0", "inf", "NaN"] {
            assert!(parse_densities(bad).is_err(), "{bad:?}");
        }
        assert_eq!(density_label(2.0), "2.0");
        assert_eq!(density_label(2.5), "2.5");
        assert_eq!(density_label(2.25), "2.25");
    }

    #[test]
    fn seeds_are_dealt_round_robin() {
        assert_eq!(deal(&[1, 2, 3, 4, 5], 2), vec![vec![1, 3, 5], vec![2, 4]]);
        assert_eq!(deal(&[1, 2], 1), vec![vec![1, 2]]);
        assert_eq!(deal(&[7], 3), vec![vec![7], vec![], vec![]]);
    }

    #[test]
    fn variants_parse_and_unknown_names_fail() {
        assert_eq!(
            parse_variants("planner,no_reflection,no_memory,idm_mobil,constant_velocity").unwrap(),
            Variant::ALL
        );
        assert_eq!(
            parse_variants("idm_mobil, planner").unwrap(),
            [Variant::IdmMobil, Variant::Planner]
        );
        let e = parse_variants("planner,dilu").unwrap_err().to_string();
        assert!(
            e.contains("\"dilu\"") && e.contains("constant_velocity"),
            "{e}"
        );
        assert!(parse_variants("").is_err());
        assert!(parse_variants("planner,planner").is_err());
        assert_eq!(Variant::IdmMobil.policy(), "idm");
        assert_eq!(Variant::ConstantVelocity.policy(), "constant_velocity");
        assert_eq!(Variant::NoMemory.policy(), "graph");
        assert!(!Variant::IdmMobil.uses_graph());
        assert_eq!(
            Variant::NoReflection.rules(),
            ["planner:stages.reflection:=false"]
        );
        assert_eq!(
            Variant::NoMemory.rules(),
            [
                "planner:stages.experience:=false",
                "planner:stages.commonsense:=false"
            ]
        );
        assert!(Variant::Planner.rules().is_empty());
    }

    #[test]
    fn aggregation_counts_outcomes_and_skips_missing_values() {
        let records = vec![
            json!({"seed": 1, "outcome": "success", "mean_speed": 20.0, "distance": 600.0,
                   "lane_changes": 2, "fallbacks": 1, "plan_misses": 0,
                   "latency_ms": [10.0, 20.0, 30.0], "lateral_error_mean": 0.2,
                   "unknown_key": "ignored"}),
            json!({"seed": 2, "outcome": "collision", "mean_speed": 30.0,
                   "lane_changes": 4, "fallbacks": 2, "latency_ms": [40.0],
                   "lateral_error_mean": null, "sources": {"embedded": 3, "reflected": 1}}),
            json!({"seed": 3, "outcome": "off_road", "mean_speed": "fast",
                   "sources": {"embedded": 2, "odd": "x"}}),
            json!({"seed": 4, "outcome": "error", "error": "bridge crashed"}),
            json!({"seed": 5, "outcome": "timeout"}),
        ];
        let a = aggregate(&records);
        assert_eq!(
            (a.episodes, a.success, a.collision, a.off_road, a.error),
            (5, 1, 1, 1, 2)
        );
        assert_eq!(a.mean_speed, Some(25.0));
        assert_eq!(a.mean_distance, Some(600.0));
        assert_eq!(a.mean_lane_changes, Some(3.0));
        assert_eq!(a.mean_max_abs_accel, None);
        assert_eq!(a.fallbacks, Some(3.0));
        assert_eq!(a.plan_misses, Some(0.0));
        assert_eq!(a.plans, None);
        assert_eq!(a.lateral_error_mean, Some(0.2));
        assert_eq!(a.speed_error_mean, None);
        assert_eq!(a.latency_samples, 4);
        assert_eq!(
            a.sources,
            BTreeMap::from([
                ("embedded".to_string(), 5.0),
                ("reflected".to_string(), 1.0)
            ])
        );
        assert_eq!(a.latency_ms_median, Some(25.0));
        assert!((a.latency_ms_p95.unwrap() - 38.5).abs() < 1e-9);
        let none = aggregate(&[json!({"outcome": "success", "latency_ms": []})]);
        assert_eq!((none.latency_ms_median, none.latency_ms_p95), (None, None));
    }

    #[test]
    fn percentiles_interpolate_between_ranks() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 50.0), Some(50.5));
        assert!((percentile(&v, 95.0).unwrap() - 95.05).abs() < 1e-9);
        assert_eq!(percentile(&[7.0], 95.0), Some(7.0));
        assert_eq!(percentile(&[], 50.0), None);
    }

    #[test]
    fn summary_lines_have_the_exact_form() {
        assert_eq!(
            summary_line("planner", 4, 2.0, 28, 30),
            "planner (4 lanes, density 2.0): success 93.3 % (28/30)"
        );
        assert_eq!(
            summary_line("idm_mobil", 3, 2.25, 0, 17),
            "idm_mobil (3 lanes, density 2.2): success 0.0 % (0/17)"
        );
        assert_eq!(
            summary_line("constant_velocity", 4, 3.0, 1, 1),
            "constant_velocity (4 lanes, density 3.0): success 100.0 % (1/1)"
        );
    }

    #[test]
    fn learning_buckets_group_by_experience_count() {
        let mut records = Vec::new();
        for exp in 0..60u64 {
            let outcome = if exp % 2 == 0 { "success" } else { "collision" };
            records.push(json!({"outcome": outcome, "experiences": exp}));
        }
        records.push(json!({"outcome": "error", "finished": false}));
        let b = learning_buckets(&records);
        let got: Vec<(&str, usize, usize)> =
            b.iter().map(|b| (b.label, b.success, b.episodes)).collect();
        assert_eq!(
            got,
            [
                ("0-4", 3, 5),
                ("5-19", 7, 15),
                ("20-49", 15, 30),
                ("50+", 5, 10)
            ]
        );
        assert_eq!(
            learning_line("planner", &b[..2]),
            "planner learning: 0-4 exp 60.0 % (3/5), 5-19 exp 46.7 % (7/15)"
        );
        let sparse = learning_buckets(&[json!({"outcome": "success", "experiences": 25})]);
        assert_eq!(
            learning_line("no_memory", &sparse),
            "no_memory learning: 20-49 exp 100.0 % (1/1)"
        );
    }

    #[test]
    fn episode_progress_lines_parse() {
        assert_eq!(
            parse_episode_progress(
                "highway_env_bridge: episode 3/30 seed 9650 success 30.0 s 25.1 m/s"
            ),
            Some(3)
        );
        assert_eq!(parse_episode_progress("highway_env_bridge: ready"), None);
        assert_eq!(parse_episode_progress("episode 3/30"), None);
    }

    #[test]
    fn python_and_bridge_defaults() {
        assert_eq!(
            python_for(Some(Path::new("/x/python")), Some("/y".into())),
            PathBuf::from("/x/python")
        );
        assert_eq!(python_for(None, Some("/y".into())), PathBuf::from("/y"));
        assert_eq!(python_for(None, Some("".into())), PathBuf::from("python3"));
        assert_eq!(python_for(None, None), PathBuf::from("python3"));

        let dir = tempfile::tempdir().unwrap();
        let (bin, cwd) = (dir.path().join("bin"), dir.path().join("cwd"));
        let checkout = cwd.join("nodes/highway_env_bridge/bin");
        std::fs::create_dir_all(&bin).unwrap();
        std::fs::create_dir_all(&checkout).unwrap();
        let e = bridge_for(None, &bin, &cwd).unwrap_err().to_string();
        assert!(
            e.contains(&bin.join("highway_env_bridge").display().to_string())
                && e.contains(&checkout.join("highway_env_bridge").display().to_string()),
            "{e}"
        );
        std::fs::write(checkout.join("highway_env_bridge"), "").unwrap();
        assert_eq!(
            bridge_for(None, &bin, &cwd).unwrap(),
            checkout.join("highway_env_bridge")
        );
        std::fs::write(bin.join("highway_env_bridge"), "").unwrap();
        assert_eq!(
            bridge_for(None, &bin, &cwd).unwrap(),
            bin.join("highway_env_bridge")
        );
        assert!(bridge_for(Some(&dir.path().join("nope")), &bin, &cwd).is_err());
    }

    #[test]
    fn episodes_files_tolerate_blank_and_broken_lines() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("episodes.jsonl");
        assert!(read_episodes(&p).unwrap().is_empty());
        std::fs::write(&p, "{\"seed\": 1}\n\n[1]\n{\"seed\": 2, \"outc").unwrap();
        let r = read_episodes(&p).unwrap();
        assert_eq!(r, [json!({"seed": 1})]);
    }
}
