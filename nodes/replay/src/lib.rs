//! A scenario bag (docs/bags.md) read into in-process keyframes, without DDS: the ego
//! state from an [`EgoTracker`] fed with the bag's odometry, the perception normalised by
//! the adapters' own `normalise` functions and turned into the tool library's [`Frame`]
//! by `agent_driver_tools::convert::frame_from_world`, the mission goal and the
//! ground-truth future. The one place that does this: `agent_driver memory build` makes
//! its experience records from these keyframes ([`experience_record`]) and
//! `agent_driver ablate` ([`ablate`]) runs the planner chain on them.
//!
//! A keyframe is the group of messages with one log time, closed by its
//! `/agent_driver/scene` message (the bag contract writes it last).

#![warn(missing_docs)]

pub mod ablate;
pub mod export;
pub mod latency;
pub mod proposing;

use agent_driver_interfaces::topics;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agent_driver_bag::{BagError, BagMessage, BagReader};
use agent_driver_interfaces::agent_driver_msgs::msg::{
    BevMap, MissionGoal, OccupancyForecast, SceneFrame,
};
use agent_driver_interfaces::autoware_perception_msgs::msg::{DetectedObjects, PredictedObjects};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::geometry_msgs::msg::AccelWithCovarianceStamped;
use agent_driver_interfaces::nav_msgs::msg::{Odometry, Path as PathMsg};
use agent_driver_interfaces::time::nanos_from_time as stamp_ns;
use agent_driver_memory::{ExperienceRecord, Waypoint};
use agent_driver_planner::chain::describe_keyframe;
use agent_driver_planner::embedded::EmbeddedParams;
use agent_driver_planner::{DrivingPlan, EgoState, EgoTracker, Goal, OdomSample};
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::{Frame, ToolParams};

/// Errors of the replay library.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The bag could not be opened.
    #[error("opening {}: {error}", path.display())]
    Open {
        /// The bag.
        path: PathBuf,
        /// Why.
        error: BagError,
    },
}

/// One keyframe of a scenario bag, ready for the planner chain, with its ground truth
/// (where the graph has a planner `sync::Keyframe` and an ego from the tracker, a replay
/// has this).
#[derive(Clone, Debug)]
pub struct ScenarioKeyframe {
    /// The keyframe stamp (`SceneFrame.header.stamp`).
    pub stamp: Time,
    /// The same in nanoseconds.
    pub stamp_ns: i64,
    /// The scene token of its `SceneFrame`.
    pub scene_token: String,
    /// The ego state as the planner's tracker computes it.
    pub ego: EgoState,
    /// The goal the ego state was made with: the mission goal, or (without one) the
    /// ground-truth future's end, else forward.
    pub goal: Goal,
    /// The keyframe's `/planning/mission_goal`, when it had a usable one.
    pub mission_goal: Option<Goal>,
    /// The perception in the tool library's frame (`base_link`).
    pub frame: Frame,
    /// The ground-truth future (6 waypoints, `base_link`), when usable.
    pub future: Option<[Vec2; 6]>,
    /// Why `future` is `None`.
    pub future_problem: Option<&'static str>,
}

/// Counts of what was skipped, by reason.
pub type Skips = BTreeMap<&'static str, usize>;

/// The keyframes of one bag and what could not be used.
#[derive(Clone, Debug, Default)]
pub struct BagKeyframes {
    /// Keyframes with odometry, in bag order.
    pub frames: Vec<ScenarioKeyframe>,
    /// Keyframes (or messages) left out, by reason.
    pub skips: Skips,
    /// The reader's damage reports (what could be read is used).
    pub damage: Vec<String>,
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

/// Reads every keyframe of `bag`. A damaged bag gives what could be read (and
/// `damage` says what was not); keyframes without odometry are counted in `skips`.
pub fn read_bag(bag: &Path) -> Result<BagKeyframes, ReplayError> {
    let reader = BagReader::open(bag).map_err(|error| ReplayError::Open {
        path: bag.to_path_buf(),
        error,
    })?;
    let mut out = BagKeyframes {
        damage: reader.damage().iter().map(|d| d.to_string()).collect(),
        ..BagKeyframes::default()
    };
    let skips = &mut out.skips;
    let mut tracker = EgoTracker::new();
    let mut ego_pose = None;
    let mut pending: BTreeMap<u64, Pending> = BTreeMap::new();
    for m in reader.messages() {
        let p = pending.entry(m.log_time).or_default();
        match &*m.topic {
            topics::ODOMETRY => {
                if let Some(o) = decode::<Odometry>(m, skips) {
                    ego_pose = agent_driver_detection_adapter::EgoPose::from_odometry(&o);
                    if let Some(s) = OdomSample::from_msg(&o) {
                        tracker.observe(s);
                    }
                }
            }
            topics::ACCELERATION => {
                if let Some(a) = decode::<AccelWithCovarianceStamped>(m, skips) {
                    let lin = &a.accel.accel.linear;
                    tracker.note_acceleration(stamp_ns(&a.header.stamp), Vec2::new(lin.x, lin.y));
                }
            }
            topics::MISSION_GOAL => p.goal = decode(m, skips),
            topics::DETECTIONS => p.detections = decode(m, skips),
            topics::PREDICTIONS => p.predictions = decode(m, skips),
            topics::OCCUPANCY => p.occupancy = decode(m, skips),
            topics::BEV_MAP => p.map = decode(m, skips),
            topics::GT_EGO_FUTURE => p.future = decode(m, skips),
            topics::SCENE => {
                let Some(scene) = decode::<SceneFrame>(m, skips) else {
                    continue;
                };
                let stamp = stamp_ns(&scene.header.stamp);
                tracker.note_scene(stamp, &scene.scene_token);
                let Some(p) = pending.remove(&m.log_time) else {
                    continue;
                };
                match keyframe_of(&tracker, ego_pose.as_ref(), p, &scene) {
                    Ok(k) => out.frames.push(k),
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

/// The ground-truth future, or why it is unusable.
fn future_of(p: Option<&PathMsg>) -> Result<[Vec2; 6], &'static str> {
    let future = p.ok_or("no ground-truth future")?;
    if future.poses.len() != 6 {
        return Err("the ground-truth future has not 6 poses");
    }
    let fut: [Vec2; 6] = std::array::from_fn(|i| {
        let q = &future.poses[i].pose.position;
        Vec2::new(q.x, q.y)
    });
    if fut.iter().any(|v| !v.is_finite()) {
        return Err("the ground-truth future is not finite");
    }
    Ok(fut)
}

fn keyframe_of(
    tracker: &EgoTracker,
    ego_pose: Option<&agent_driver_detection_adapter::EgoPose>,
    p: Pending,
    scene: &SceneFrame,
) -> Result<ScenarioKeyframe, &'static str> {
    let stamp = stamp_ns(&scene.header.stamp);
    let future = future_of(p.future.as_ref());
    let mission_goal = p.goal.and_then(|g| Goal::from_command(g.command));
    let goal = match (mission_goal, &future) {
        (Some(g), _) => g,
        (None, Ok(f)) => Goal::from_future_end(f[5]),
        (None, Err(_)) => Goal::default(),
    };
    // a keyframe without odometry is reported with the future's problem first, as the
    // memory builder always did
    let ego = tracker.ego_at(stamp, goal).ok_or(match &future {
        Err(why) => why,
        Ok(_) => "no odometry for the keyframe",
    })?;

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
    Ok(ScenarioKeyframe {
        stamp: scene.header.stamp.clone(),
        stamp_ns: stamp,
        scene_token: scene.scene_token.clone(),
        ego,
        goal,
        mission_goal,
        frame,
        future: future.as_ref().ok().copied(),
        future_problem: future.err(),
    })
}

/// The experience record of a keyframe: the key vectors and scenario text exactly as
/// the planner computes them, the driving-plan label of the ground-truth future (the
/// reference's rules) and that future. `source_bag` is left empty for the caller.
pub fn experience_record(
    k: &ScenarioKeyframe,
    tools: &ToolParams,
    embedded: &EmbeddedParams,
) -> Result<ExperienceRecord, &'static str> {
    if let Some(why) = k.future_problem {
        return Err(why);
    }
    let fut = k.future.ok_or("no ground-truth future")?;
    let (key, description) = describe_keyframe(&k.ego, &k.frame, tools, embedded);
    let plan = DrivingPlan::label_future(k.ego.last_step(), &fut);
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
        source_stamp_ns: k.stamp_ns,
    })
}

/// The experience records of one bag's keyframes (`source_bag` = the bag's file name);
/// keyframes that make none are counted in `skips`.
pub fn experience_records(
    bag: &Path,
    keyframes: &BagKeyframes,
    skips: &mut Skips,
) -> Vec<ExperienceRecord> {
    let source = bag
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tools = ToolParams::default();
    let embedded = EmbeddedParams::default();
    let mut out = Vec::new();
    for k in &keyframes.frames {
        match experience_record(k, &tools, &embedded) {
            Ok(mut r) => {
                r.source_bag = source.clone();
                out.push(r);
            }
            Err(why) => *skips.entry(why).or_default() += 1,
        }
    }
    out
}
