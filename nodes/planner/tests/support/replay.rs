//! Offline replay of a scenario bag into the planner's inputs: the adapters' own
//! normalisation turns the raw perception messages into world messages, the ego tracker
//! follows the odometry, as in the graph. Shared by tests and benches.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agent_driver_bag::{BagMessage, BagReader};
use agent_driver_interfaces::agent_driver_msgs::msg::{
    BevMap, MissionGoal, OccupancyForecast, SceneFrame,
};
use agent_driver_interfaces::autoware_perception_msgs::msg::{DetectedObjects, PredictedObjects};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::geometry_msgs::msg::AccelWithCovarianceStamped;
use agent_driver_interfaces::nav_msgs::msg::{Odometry, Path as NavPath};
use agent_driver_planner::ego::{EgoState, EgoTracker, Goal, OdomSample};
use agent_driver_tools::convert::frame_from_world;
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::Frame;

/// One keyframe, ready for the chain.
#[allow(dead_code)]
pub struct OfflineFrame {
    pub stamp: Time,
    pub stamp_ns: i64,
    pub ego: EgoState,
    pub frame: Frame,
    pub future: Option<[Vec2; 6]>,
}

/// The sample validation bag of the repository.
#[allow(dead_code)]
pub fn val_bag() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/val")
}

fn decode<T: agent_driver_interfaces::RosMessage>(m: &BagMessage) -> Option<T> {
    m.decode::<T>().ok()
}

/// Every keyframe of `bag` with odometry.
pub fn load(bag: &Path) -> Vec<OfflineFrame> {
    let reader = BagReader::open(bag).expect("bag opens");
    let mut groups: BTreeMap<u64, Vec<&BagMessage>> = BTreeMap::new();
    for m in reader.messages() {
        groups.entry(m.log_time).or_default().push(m);
    }
    let mut tracker = EgoTracker::new();
    let mut out = Vec::new();
    for (t, msgs) in groups {
        let stamp_ns = t as i64;
        let mut goal = Goal::Forward;
        let (mut det, mut pred, mut occ, mut map, mut future) = (None, None, None, None, None);
        let mut have_odom = false;
        for m in msgs {
            match &*m.topic {
                "/localization/kinematic_state" => {
                    if let Some(s) = decode::<Odometry>(m)
                        .as_ref()
                        .and_then(OdomSample::from_msg)
                    {
                        tracker.observe(s);
                        have_odom = true;
                    }
                }
                "/localization/acceleration" => {
                    if let Some(a) = decode::<AccelWithCovarianceStamped>(m) {
                        let l = a.accel.accel.linear;
                        tracker.note_acceleration(stamp_ns, Vec2::new(l.x, l.y));
                    }
                }
                "/planning/mission_goal" => {
                    if let Some(g) = decode::<MissionGoal>(m) {
                        goal = Goal::from_command(g.command).unwrap_or_default();
                    }
                }
                "/perception/object_recognition/detection/objects" => {
                    det = decode::<DetectedObjects>(m).map(|d| {
                        agent_driver_detection_adapter::normalise(&d, None, &Default::default()).0
                    });
                }
                "/perception/object_recognition/objects" => {
                    pred = decode::<PredictedObjects>(m).map(|p| {
                        agent_driver_prediction_adapter::normalise(&p, &Default::default()).0
                    });
                }
                "/perception/occupancy/forecast" => {
                    occ = decode::<OccupancyForecast>(m)
                        .map(|o| agent_driver_occupancy_adapter::normalise(&o).0);
                }
                "/perception/map/bev" => {
                    map = decode::<BevMap>(m).map(|b| agent_driver_map_adapter::normalise(&b).0);
                }
                "/ground_truth/ego_future" => {
                    future = decode::<NavPath>(m).and_then(|p| {
                        (p.poses.len() == 6).then(|| {
                            std::array::from_fn(|i| {
                                let q = &p.poses[i].pose.position;
                                Vec2::new(q.x, q.y)
                            })
                        })
                    });
                }
                "/agent_driver/scene" => {
                    if let Some(s) = decode::<SceneFrame>(m) {
                        tracker.note_scene(stamp_ns, &s.scene_token);
                    }
                }
                _ => {}
            }
        }
        if !have_odom {
            continue;
        }
        let Some(ego) = tracker.ego_at(stamp_ns, goal) else {
            continue;
        };
        let (frame, _) = frame_from_world(det.as_ref(), pred.as_ref(), occ.as_ref(), map.as_ref());
        out.push(OfflineFrame {
            stamp: Time {
                sec: stamp_ns.div_euclid(1_000_000_000) as i32,
                nanosec: stamp_ns.rem_euclid(1_000_000_000) as u32,
            },
            stamp_ns,
            ego,
            frame,
            future,
        });
    }
    out
}
