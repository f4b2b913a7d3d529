//! Reading the scenario bag (ground truth, odometry, scenes) and plan bags.
//!
//! Keyframes are found by `header.stamp` (docs/bags.md: every message of a keyframe
//! carries the keyframe stamp). A keyframe is one that has `/ground_truth/ego_future`;
//! it must also have both ground-truth occupancy topics.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agent_driver_bag::{BagMessage, BagReader, MessageFilter};
use agent_driver_interfaces::agent_driver_msgs::msg::{OccupancyForecast, PlanResult, SceneFrame};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::geometry_msgs::msg::{Point, Quaternion};
use agent_driver_interfaces::nav_msgs::msg::{Odometry, Path as PathMsg};

use crate::geometry::{GroundTruth, Occupancy, Waypoints, DT, STEPS};
use crate::EvalError;
use agent_driver_interfaces::topics;

/// A stamp jump that starts a new scene when no `SceneFrame` says so (s), as in docs/bags.md.
pub const SCENE_GAP_S: f64 = 1.5;
/// Ego history used by the ego-only baseline (s).
pub const HISTORY_S: f64 = 2.0;

const NS: f64 = 1e9;

/// Stamp as signed ns since the epoch.
pub fn stamp_ns(t: &Time) -> i64 {
    agent_driver_interfaces::time::nanos_from_time(t)
}

/// One odometry message, reduced to what the baselines use.
#[derive(Clone, Debug, PartialEq)]
pub struct OdomSample {
    /// Stamp (ns).
    pub stamp_ns: i64,
    /// Position in `map` (m).
    pub position: [f64; 2],
    /// Yaw in `map` (rad).
    pub yaw: f64,
    /// Velocity in `base_link` (m/s): forward, left.
    pub velocity: [f64; 2],
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
}

impl OdomSample {
    /// Reads the fields of an Odometry message.
    pub fn from_msg(m: &Odometry) -> Result<Self, EvalError> {
        let p = &m.pose.pose.position;
        let tw = &m.twist.twist;
        let s = OdomSample {
            stamp_ns: stamp_ns(&m.header.stamp),
            position: [p.x, p.y],
            yaw: yaw_of(&m.pose.pose.orientation),
            velocity: [tw.linear.x, tw.linear.y],
            yaw_rate: tw.angular.z,
        };
        let values = [
            s.position[0],
            s.position[1],
            s.yaw,
            s.velocity[0],
            s.velocity[1],
            s.yaw_rate,
        ];
        if values.iter().all(|v| v.is_finite()) {
            Ok(s)
        } else {
            Err(EvalError::BadMessage {
                topic: topics::ODOMETRY.into(),
                stamp_ns: s.stamp_ns,
                reason: "non-finite pose or twist".into(),
            })
        }
    }
}

/// Yaw (rotation about z) of a quaternion.
pub fn yaw_of(q: &Quaternion) -> f64 {
    (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z))
}

/// One keyframe to score.
#[derive(Clone, Debug, PartialEq)]
pub struct KeyFrame {
    /// Keyframe stamp (ns).
    pub stamp_ns: i64,
    /// Scene token (from `SceneFrame`, or `scene-N` from stamp gaps when it is absent).
    pub scene_token: String,
    /// Index within the scene.
    pub frame_index: u32,
    /// Odometry at the keyframe, if the bag has it.
    pub odometry: Option<OdomSample>,
    /// Odometry of the same scene within the last 2 s, oldest first, the current one last.
    pub history: Vec<OdomSample>,
    /// Ground truth.
    pub gt: GroundTruth,
}

/// A scenario bag read for evaluation.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The bag path.
    pub path: PathBuf,
    /// Keyframes in stamp order.
    pub frames: Vec<KeyFrame>,
    /// Damage the reader found (the readable prefix is evaluated).
    pub damage: Vec<String>,
}

#[derive(Default)]
struct Partial {
    future: Option<Waypoints>,
    vehicles: Option<Vec<Occupancy>>,
    pedestrians: Option<Vec<Occupancy>>,
    scene: Option<SceneFrame>,
    odometry: Option<OdomSample>,
}

fn decode<T: agent_driver_interfaces::RosMessage>(m: &BagMessage) -> Result<T, EvalError> {
    m.decode::<T>().map_err(EvalError::Bag)
}

/// Reads a scenario bag.
pub fn load_scenario(path: &Path) -> Result<Scenario, EvalError> {
    let reader = BagReader::open(path)?;
    let damage: Vec<String> = reader.damage().iter().map(|d| d.to_string()).collect();
    for d in &damage {
        tracing::warn!(bag = %path.display(), "damaged scenario bag: {d}");
    }
    if reader.topic(topics::GT_EGO_FUTURE).is_none() {
        return Err(EvalError::MissingTopic {
            bag: path.to_path_buf(),
            topic: topics::GT_EGO_FUTURE.into(),
        });
    }
    let filter = MessageFilter::new().topics([
        topics::ODOMETRY,
        topics::GT_EGO_FUTURE,
        topics::GT_VEHICLES,
        topics::GT_PEDESTRIANS,
        topics::SCENE,
    ]);
    let mut by_stamp: BTreeMap<i64, Partial> = BTreeMap::new();
    let mut odometry: Vec<OdomSample> = Vec::new();
    for m in reader.messages_filtered(&filter) {
        match &*m.topic {
            topics::ODOMETRY => {
                let s = OdomSample::from_msg(&decode::<Odometry>(m)?)?;
                by_stamp.entry(s.stamp_ns).or_default().odometry = Some(s.clone());
                odometry.push(s);
            }
            topics::GT_EGO_FUTURE => {
                let msg = decode::<PathMsg>(m)?;
                let t = stamp_ns(&msg.header.stamp);
                by_stamp.entry(t).or_default().future = Some(read_future(&msg, t)?);
            }
            topics::GT_VEHICLES | topics::GT_PEDESTRIANS => {
                let msg = decode::<OccupancyForecast>(m)?;
                let t = stamp_ns(&msg.header.stamp);
                let grids = read_forecast(&msg, &m.topic, t)?;
                let e = by_stamp.entry(t).or_default();
                if &*m.topic == topics::GT_VEHICLES {
                    e.vehicles = Some(grids);
                } else {
                    e.pedestrians = Some(grids);
                }
            }
            topics::SCENE => {
                let msg = decode::<SceneFrame>(m)?;
                let t = stamp_ns(&msg.header.stamp);
                by_stamp.entry(t).or_default().scene = Some(msg);
            }
            _ => {}
        }
    }
    odometry.sort_by_key(|s| s.stamp_ns);

    let mut frames = Vec::new();
    let mut derived_scenes = 0u32;
    let mut last: Option<(i64, String, u32)> = None;
    let mut scene_start = i64::MIN;
    for (t, p) in by_stamp {
        let Some(future) = p.future else { continue };
        let missing = |topic: &str| EvalError::BadMessage {
            topic: topic.into(),
            stamp_ns: t,
            reason: "the keyframe has a ground-truth future but no message on this topic".into(),
        };
        let vehicles = p.vehicles.ok_or_else(|| missing(topics::GT_VEHICLES))?;
        let pedestrians = p
            .pedestrians
            .ok_or_else(|| missing(topics::GT_PEDESTRIANS))?;
        let jumped = last
            .as_ref()
            .is_none_or(|(lt, _, _)| (t - lt) as f64 / NS > SCENE_GAP_S);
        let (scene_token, frame_index) = match (&p.scene, &last) {
            (Some(s), _) => (s.scene_token.clone(), s.frame_index),
            (None, Some((_, token, index))) if !jumped => (token.clone(), index + 1),
            (None, _) => {
                derived_scenes += 1;
                (format!("scene-{derived_scenes}"), 0)
            }
        };
        let new_scene = jumped || last.as_ref().is_some_and(|(_, tok, _)| *tok != scene_token);
        if new_scene {
            scene_start = t;
        }
        let history = history_of(&odometry, t, scene_start);
        frames.push(KeyFrame {
            stamp_ns: t,
            scene_token: scene_token.clone(),
            frame_index,
            odometry: p.odometry,
            history,
            gt: GroundTruth {
                future,
                vehicles,
                pedestrians,
            },
        });
        last = Some((t, scene_token, frame_index));
    }
    if frames.is_empty() {
        return Err(EvalError::NoFrames);
    }
    Ok(Scenario {
        path: path.to_path_buf(),
        frames,
        damage,
    })
}

/// Odometry in `[t - 2 s, t]`, not before the scene's first keyframe and without a stamp
/// jump over 1.5 s, oldest first.
fn history_of(odometry: &[OdomSample], t: i64, scene_start: i64) -> Vec<OdomSample> {
    let end = odometry.partition_point(|s| s.stamp_ns <= t);
    let earliest = t - (HISTORY_S * NS) as i64;
    let mut out: Vec<OdomSample> = Vec::new();
    for s in odometry[..end].iter().rev() {
        if s.stamp_ns < earliest || s.stamp_ns < scene_start {
            break;
        }
        if let Some(later) = out.last() {
            if (later.stamp_ns - s.stamp_ns) as f64 / NS > SCENE_GAP_S {
                break;
            }
        }
        out.push(s.clone());
    }
    out.reverse();
    out
}

/// The 6 future poses at 0.5 .. 3.0 s. A leading pose at the keyframe time itself (7 poses)
/// is dropped, as the reference drops a leading current step.
fn read_future(msg: &PathMsg, t: i64) -> Result<Waypoints, EvalError> {
    let mut poses: Vec<&Point> = msg.poses.iter().map(|p| &p.pose.position).collect();
    if poses.len() == STEPS + 1 && stamp_ns(&msg.poses[0].header.stamp) == t {
        poses.remove(0);
    }
    let bad = |reason: String| EvalError::BadMessage {
        topic: topics::GT_EGO_FUTURE.into(),
        stamp_ns: t,
        reason,
    };
    if poses.len() != STEPS {
        return Err(bad(format!("{} poses, expected {STEPS}", poses.len())));
    }
    let mut out = [[0.0; 2]; STEPS];
    for (o, p) in out.iter_mut().zip(&poses) {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Err(bad("non-finite pose".into()));
        }
        *o = [p.x, p.y];
    }
    Ok(out)
}

/// The 6 grids at 0.5 .. 3.0 s, chosen by `frame_times` (a leading t = 0 grid is dropped).
fn read_forecast(
    msg: &OccupancyForecast,
    topic: &str,
    t: i64,
) -> Result<Vec<Occupancy>, EvalError> {
    let bad = |reason: String| EvalError::BadMessage {
        topic: topic.into(),
        stamp_ns: t,
        reason,
    };
    let times: Vec<f64> = if msg.frame_times.is_empty() {
        match msg.frames.len() {
            n if n == STEPS => (1..=STEPS).map(|k| k as f64 * DT).collect(),
            n => return Err(bad(format!("{n} frames and no frame_times"))),
        }
    } else if msg.frame_times.len() == msg.frames.len() {
        msg.frame_times.iter().map(|&v| f64::from(v)).collect()
    } else {
        return Err(bad(format!(
            "{} frame_times for {} frames",
            msg.frame_times.len(),
            msg.frames.len()
        )));
    };
    let mut out = Vec::with_capacity(STEPS);
    for k in 1..=STEPS {
        let want = k as f64 * DT;
        let i = times
            .iter()
            .position(|&ft| (ft - want).abs() < 1e-3)
            .ok_or_else(|| bad(format!("no grid at {want} s (frame_times {times:?})")))?;
        let occ = Occupancy::from_grid(&msg.frames[i])
            .map_err(|e| bad(format!("grid at {want} s: {e}")))?;
        out.push(occ);
    }
    Ok(out)
}

/// One plan read from a plan bag.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plan {
    /// Waypoints after self-reflection (`base_link`), as published.
    pub waypoints: Vec<[f64; 2]>,
    /// Waypoints before self-reflection.
    pub before_reflection: Vec<[f64; 2]>,
    /// `PlanResult.source`.
    pub source: String,
    /// `PlanResult.safety_candidate` (empty in plan bags from before it).
    pub safety_candidate: String,
}

impl Plan {
    /// The 6 waypoints if the plan is usable (6 finite points).
    pub fn usable(&self) -> Option<Waypoints> {
        if self.waypoints.len() != STEPS || !self.waypoints.iter().flatten().all(|v| v.is_finite())
        {
            return None;
        }
        Some(std::array::from_fn(|t| self.waypoints[t]))
    }
}

/// Plans of one run, by keyframe stamp.
#[derive(Clone, Debug, Default)]
pub struct PlanSet {
    /// The last plan seen for each stamp.
    pub plans: BTreeMap<i64, Plan>,
    /// Stamps that had more than one plan.
    pub duplicates: usize,
}

/// The fields a `PlanResult` had before the safety cascade's (`safety_candidate`,
/// `safety_outcome`) were appended: what a plan bag recorded before them holds. CDR is
/// positional, so this prefix decodes from either version.
#[derive(serde::Deserialize)]
struct PlanResultPrefix {
    header: agent_driver_interfaces::std_msgs::msg::Header,
    waypoints: Vec<Point>,
    _text_frame_waypoints: Vec<Point>,
    waypoints_before_reflection: Vec<Point>,
    _driving_plan: String,
    source: String,
}

/// A plan bag's `PlanResult`, of this version or of one before the safety fields (those
/// are then empty).
fn decode_plan(m: &BagMessage) -> Result<PlanResult, EvalError> {
    let full = decode::<PlanResult>(m);
    if full.is_ok()
        || &*m.type_name != <PlanResult as agent_driver_interfaces::RosMessage>::TYPE_NAME
    {
        return full;
    }
    match agent_driver_interfaces::from_cdr::<PlanResultPrefix>(&m.data) {
        Ok(p) => Ok(PlanResult {
            header: p.header,
            waypoints: p.waypoints,
            waypoints_before_reflection: p.waypoints_before_reflection,
            source: p.source,
            ..PlanResult::default()
        }),
        Err(_) => full,
    }
}

/// Reads the `PlanResult`s of a plan bag (of this message version or the one before).
pub fn load_plans(path: &Path, topic: &str) -> Result<PlanSet, EvalError> {
    let reader = BagReader::open(path)?;
    for d in reader.damage() {
        tracing::warn!(bag = %path.display(), "damaged plan bag: {d}");
    }
    if reader.topic(topic).is_none() {
        return Err(EvalError::MissingTopic {
            bag: path.to_path_buf(),
            topic: topic.into(),
        });
    }
    let mut set = PlanSet::default();
    for m in reader.messages_filtered(&MessageFilter::new().topics([topic])) {
        let msg = decode_plan(m)?;
        let pts = |v: &[Point]| v.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>();
        let plan = Plan {
            waypoints: pts(&msg.waypoints),
            before_reflection: pts(&msg.waypoints_before_reflection),
            source: msg.source.clone(),
            safety_candidate: msg.safety_candidate.clone(),
        };
        if set
            .plans
            .insert(stamp_ns(&msg.header.stamp), plan)
            .is_some()
        {
            set.duplicates += 1;
        }
    }
    Ok(set)
}
