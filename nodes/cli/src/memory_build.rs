//! `agent_driver memory build --bags BAG... --out STORE`: the experience memory from
//! training bags. Every keyframe becomes one record: the key vectors and the scenario
//! description exactly as the planner computes them (the planner library's
//! `describe_keyframe`, on the perception normalised by the adapters' own libraries),
//! the driving-plan label of the ground-truth future (the reference's rules) and that
//! future itself (6 waypoints, `base_link`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agent_driver_bag::{BagMessage, BagReader};
use agent_driver_interfaces::agent_driver_msgs::msg::{
    BevMap, MissionGoal, OccupancyForecast, SceneFrame,
};
use agent_driver_interfaces::autoware_perception_msgs::msg::{DetectedObjects, PredictedObjects};
use agent_driver_interfaces::geometry_msgs::msg::AccelWithCovarianceStamped;
use agent_driver_interfaces::nav_msgs::msg::{Odometry, Path as PathMsg};
use agent_driver_memory::{
    build_store, BuildOptions, ExperienceRecord, Waypoint, DEFAULT_HISTORY_DIM,
};
use agent_driver_planner::chain::describe_keyframe;
use agent_driver_planner::embedded::EmbeddedParams;
use agent_driver_planner::{DrivingPlan, EgoTracker, Goal, OdomSample};
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::ToolParams;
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

/// One keyframe's messages, gathered until its `SceneFrame` closes it.
#[derive(Default)]
struct Pending {
    goal: Option<MissionGoal>,
    detections: Option<DetectedObjects>,
    predictions: Option<PredictedObjects>,
    occupancy: Option<OccupancyForecast>,
    map: Option<BevMap>,
    future: Option<PathMsg>,
}

/// Counts of what was skipped, by reason.
type Skips = BTreeMap<&'static str, usize>;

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

fn decode<T: agent_driver_interfaces::RosMessage>(m: &BagMessage, skips: &mut Skips) -> Option<T> {
    match m.decode::<T>() {
        Ok(v) => Some(v),
        Err(e) => {
            tracing::warn!("{e}");
            *skips.entry("a message did not decode").or_default() += 1;
            None
        }
    }
}

/// The records of one bag, in keyframe order.
pub fn records_from_bag(bag: &Path, skips: &mut Skips) -> Result<Vec<ExperienceRecord>> {
    let reader = BagReader::open(bag).with_context(|| format!("opening {}", bag.display()))?;
    for d in reader.damage() {
        eprintln!(
            "memory build: warning: {}: {d} (what could be read is used)",
            bag.display()
        );
    }
    let source = bag
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tools = ToolParams::default();
    let embedded = EmbeddedParams::default();
    let mut tracker = EgoTracker::new();
    let mut ego_pose = None;
    let mut pending: BTreeMap<u64, Pending> = BTreeMap::new();
    let mut out = Vec::new();
    for m in reader.messages() {
        let p = pending.entry(m.log_time).or_default();
        match &*m.topic {
            "/localization/kinematic_state" => {
                if let Some(o) = decode::<Odometry>(m, skips) {
                    ego_pose = agent_driver_detection_adapter::EgoPose::from_odometry(&o);
                    if let Some(s) = OdomSample::from_msg(&o) {
                        tracker.observe(s);
                    }
                }
            }
            "/localization/acceleration" => {
                if let Some(a) = decode::<AccelWithCovarianceStamped>(m, skips) {
                    let lin = &a.accel.accel.linear;
                    tracker.note_acceleration(stamp_ns(&a.header.stamp), Vec2::new(lin.x, lin.y));
                }
            }
            "/planning/mission_goal" => p.goal = decode(m, skips),
            "/perception/object_recognition/detection/objects" => p.detections = decode(m, skips),
            "/perception/object_recognition/objects" => p.predictions = decode(m, skips),
            "/perception/occupancy/forecast" => p.occupancy = decode(m, skips),
            "/perception/map/bev" => p.map = decode(m, skips),
            "/ground_truth/ego_future" => p.future = decode(m, skips),
            "/agent_driver/scene" => {
                let Some(scene) = decode::<SceneFrame>(m, skips) else {
                    continue;
                };
                let stamp = stamp_ns(&scene.header.stamp);
                tracker.note_scene(stamp, &scene.scene_token);
                let Some(p) = pending.remove(&m.log_time) else {
                    continue;
                };
                match record_of(&tracker, ego_pose.as_ref(), p, stamp, &tools, &embedded) {
                    Ok(mut r) => {
                        r.source_bag = source.clone();
                        out.push(r);
                    }
                    Err(why) => *skips.entry(why).or_default() += 1,
                }
            }
            _ => {}
        }
        // keyframes never closed by a SceneFrame (a damaged tail) are dropped
        while pending.len() > 4 {
            pending.pop_first();
            *skips
                .entry("no SceneFrame closed the keyframe")
                .or_default() += 1;
        }
    }
    Ok(out)
}

fn stamp_ns(t: &agent_driver_interfaces::builtin_interfaces::msg::Time) -> i64 {
    i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec)
}

fn record_of(
    tracker: &EgoTracker,
    ego_pose: Option<&agent_driver_detection_adapter::EgoPose>,
    p: Pending,
    stamp: i64,
    tools: &ToolParams,
    embedded: &EmbeddedParams,
) -> Result<ExperienceRecord, &'static str> {
    let future = p.future.ok_or("no ground-truth future")?;
    if future.poses.len() != 6 {
        return Err("the ground-truth future has not 6 poses");
    }
    let fut: Vec<Vec2> = future
        .poses
        .iter()
        .map(|ps| Vec2::new(ps.pose.position.x, ps.pose.position.y))
        .collect();
    if fut.iter().any(|v| !v.is_finite()) {
        return Err("the ground-truth future is not finite");
    }
    let goal = p
        .goal
        .and_then(|g| Goal::from_command(g.command))
        .unwrap_or_else(|| Goal::from_future_end(fut[5]));
    let ego = tracker
        .ego_at(stamp, goal)
        .ok_or("no odometry for the keyframe")?;

    // normalise perception with the adapters' own code, then the tool frame
    let detections = p.detections.map(|d| {
        agent_driver_detection_adapter::normalise(
            &d,
            ego_pose,
            &agent_driver_detection_adapter::Limits::default(),
        )
        .0
    });
    let predictions = p.predictions.map(|d| {
        agent_driver_prediction_adapter::normalise(
            &d,
            &agent_driver_prediction_adapter::Resample::default(),
        )
        .0
    });
    let occupancy = p
        .occupancy
        .map(|o| agent_driver_occupancy_adapter::normalise(&o).0);
    let map = p.map.map(|m| agent_driver_map_adapter::normalise(&m).0);
    let (frame, _problems) = agent_driver_tools::convert::frame_from_world(
        detections.as_ref(),
        predictions.as_ref(),
        occupancy.as_ref(),
        map.as_ref(),
    );
    let (key, description) = describe_keyframe(&ego, &frame, tools, embedded);
    let plan = DrivingPlan::label_future(ego.last_step(), &fut);
    Ok(ExperienceRecord {
        key,
        description,
        driving_plan: plan.reference_label(),
        trajectory: fut
            .iter()
            .map(|v| Waypoint {
                x: v.x,
                y: v.y,
                z: 0.0,
            })
            .collect(),
        source_bag: String::new(),
        source_stamp_ns: stamp,
    })
}
