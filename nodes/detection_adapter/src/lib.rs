//! detection_adapter logic: `autoware_perception_msgs/DetectedObjects` -> the normalised
//! `agent_driver_msgs/WorldDetections` in base_link, with per-frame integer ids (the order
//! of the kept objects), short class names, and bad objects dropped with a counted reason.

pub mod params;
pub use params::DetectionAdapterParams;

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use agent_driver_interfaces::agent_driver_msgs::msg::{WorldDetections, WorldObject};
use agent_driver_interfaces::autoware_perception_msgs::msg::{
    DetectedObject, DetectedObjects, ObjectClassification, Shape,
};
use agent_driver_interfaces::geometry_msgs::msg::{Point, Vector3};
use agent_driver_interfaces::nav_msgs::msg::Odometry;
use agent_driver_interfaces::time::nanos_from_time;
use agent_driver_tools::convert::yaw_of;
use agent_driver_tools::textframe::normalise_angle;

/// Why items were dropped, with counts.
pub type Drops = BTreeMap<&'static str, u64>;

/// Frames that are the ego frame already.
pub const EGO_FRAMES: [&str; 3] = ["base_link", "ego", "lidar_top"];
/// World frames, converted with the ego pose of the detection's stamp ([`PoseHistory`]).
pub const WORLD_FRAMES: [&str; 3] = ["map", "odom", "world"];

/// Sanity limits on input objects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Largest box side, metres.
    pub max_dimension: f64,
    /// Largest distance from the ego, metres.
    pub max_range: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_dimension: 30.0,
            max_range: 200.0,
        }
    }
}

/// The ego pose in the world frame, from odometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EgoPose {
    /// Position x in the world frame.
    pub x: f64,
    /// Position y in the world frame.
    pub y: f64,
    /// Heading in the world frame.
    pub yaw: f64,
}

impl EgoPose {
    /// From `nav_msgs/Odometry`; `None` when not finite.
    pub fn from_odometry(o: &Odometry) -> Option<EgoPose> {
        let p = &o.pose.pose.position;
        let yaw = yaw_of(&o.pose.pose.orientation)?;
        (p.x.is_finite() && p.y.is_finite()).then_some(EgoPose {
            x: p.x,
            y: p.y,
            yaw,
        })
    }

    /// A world point in base_link.
    pub fn to_ego(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (x - self.x, y - self.y);
        (c * dx + s * dy, -s * dx + c * dy)
    }
}

/// Recent ego poses by odometry stamp, so that world-frame detections are converted with
/// the pose of their own instant (as a tf2 lookup at the message stamp would), not with
/// whatever odometry arrived last: topics are delivered independently, so the next
/// keyframe's odometry may well come before this keyframe's detections.
#[derive(Clone, Debug, Default)]
pub struct PoseHistory {
    poses: BTreeMap<i64, EgoPose>,
}

impl PoseHistory {
    /// How many poses are kept (at 50 Hz odometry, a few seconds).
    pub const CAPACITY: usize = 256;

    /// Records the pose of odometry stamped `stamp_ns`; the oldest falls out when full.
    pub fn insert(&mut self, stamp_ns: i64, pose: EgoPose) {
        self.poses.insert(stamp_ns, pose);
        while self.poses.len() > Self::CAPACITY {
            self.poses.pop_first();
        }
    }

    /// The pose for a message stamped `stamp_ns`: the one of that stamp, else interpolated
    /// between the two around it (as tf2 does), else the nearest end of the history when
    /// the stamp lies outside it; `None` before any odometry.
    pub fn at(&self, stamp_ns: i64) -> Option<EgoPose> {
        let before = self.poses.range(..=stamp_ns).next_back();
        let after = self.poses.range(stamp_ns..).next();
        match (before, after) {
            (Some((tb, pb)), Some((ta, pa))) => {
                if ta == tb {
                    return Some(*pb);
                }
                let f = (stamp_ns - tb) as f64 / (ta - tb) as f64;
                Some(EgoPose {
                    x: pb.x + f * (pa.x - pb.x),
                    y: pb.y + f * (pa.y - pb.y),
                    yaw: normalise_angle(pb.yaw + f * normalise_angle(pa.yaw - pb.yaw)),
                })
            }
            (Some((_, p)), None) | (None, Some((_, p))) => Some(*p),
            (None, None) => None,
        }
    }

    /// The stamp of the newest pose, if any.
    pub fn newest(&self) -> Option<i64> {
        self.poses.last_key_value().map(|(t, _)| *t)
    }
}

/// A detection message with the pose to convert it with (`None`: none known).
pub type Released = (DetectedObjects, Option<EgoPose>);

/// Holds world-frame detections until the odometry of their instant has arrived, as a tf2
/// message filter holds a message until its transform can be looked up. Without it, a
/// detection delivered before the odometry of its stamp (the topics are independent, and
/// a peer's odometry writer may be discovered after its detection writer) would be
/// converted with an older pose, or dropped for want of any. A message waits at most
/// `wait`; then it goes out with the best pose known (none: its objects are dropped as
/// `no_odometry`). Ego-frame messages need no pose and pass straight through.
#[derive(Debug)]
pub struct PoseGate {
    history: PoseHistory,
    pending: VecDeque<(Instant, DetectedObjects)>,
    wait: Duration,
}

impl PoseGate {
    /// At most this many messages wait; one more releases the oldest with what is known.
    pub const MAX_PENDING: usize = 32;

    /// A gate holding world-frame messages for at most `wait`.
    pub fn new(wait: Duration) -> Self {
        PoseGate {
            history: PoseHistory::default(),
            pending: VecDeque::new(),
            wait,
        }
    }

    /// Records an odometry pose; returns the waiting messages it completes, oldest first.
    pub fn on_pose(&mut self, stamp_ns: i64, pose: EgoPose) -> Vec<Released> {
        self.history.insert(stamp_ns, pose);
        let mut out = Vec::new();
        let mut i = 0;
        while i < self.pending.len() {
            if self.covered(stamp_ns_of(&self.pending[i].1)) {
                let (_, msg) = self.pending.remove(i).expect("index checked");
                out.push(self.release(msg));
            } else {
                i += 1;
            }
        }
        out
    }

    /// Takes a detection message received at `now`; returns what can go out now (this
    /// message when it needs no pose or its pose is known, and the oldest waiting one if
    /// the queue overflowed).
    pub fn on_detections(&mut self, msg: DetectedObjects, now: Instant) -> Vec<Released> {
        let world = WORLD_FRAMES.contains(&msg.header.frame_id.as_str());
        if !world || self.covered(stamp_ns_of(&msg)) {
            return vec![self.release(msg)];
        }
        self.pending.push_back((now, msg));
        let mut out = Vec::new();
        while self.pending.len() > Self::MAX_PENDING {
            let (_, oldest) = self.pending.pop_front().expect("queue is not empty");
            out.push(self.release(oldest));
        }
        out
    }

    /// Releases the messages that have waited `wait` or longer by `now`, oldest first.
    pub fn expire(&mut self, now: Instant) -> Vec<Released> {
        let mut out = Vec::new();
        while let Some((since, _)) = self.pending.front() {
            if now.saturating_duration_since(*since) < self.wait {
                break;
            }
            let (_, msg) = self.pending.pop_front().expect("queue is not empty");
            out.push(self.release(msg));
        }
        out
    }

    /// When the oldest waiting message times out, if any waits.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.pending.front().map(|(since, _)| *since + self.wait)
    }

    /// How many messages wait.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// True when odometry at or after `stamp_ns` has arrived, so the pose of that instant
    /// is known exactly or by interpolation.
    fn covered(&self, stamp_ns: i64) -> bool {
        self.history.newest().is_some_and(|t| t >= stamp_ns)
    }

    fn release(&self, msg: DetectedObjects) -> Released {
        let pose = self.history.at(stamp_ns_of(&msg));
        (msg, pose)
    }
}

fn stamp_ns_of(msg: &DetectedObjects) -> i64 {
    nanos_from_time(&msg.header.stamp)
}

/// Short name of an Autoware class label.
pub fn category_name(label: u8) -> &'static str {
    match label {
        ObjectClassification::CAR => "car",
        ObjectClassification::TRUCK => "truck",
        ObjectClassification::BUS => "bus",
        ObjectClassification::TRAILER => "trailer",
        ObjectClassification::MOTORCYCLE => "motorcycle",
        ObjectClassification::BICYCLE => "bicycle",
        ObjectClassification::PEDESTRIAN => "pedestrian",
        ObjectClassification::ANIMAL => "animal",
        ObjectClassification::HAZARD => "hazard",
        ObjectClassification::OVER_DRIVABLE => "over_drivable",
        ObjectClassification::UNDER_DRIVABLE => "under_drivable",
        _ => "unknown",
    }
}

/// The most probable class of a list (unknown when empty).
pub fn best_category(classes: &[ObjectClassification]) -> &'static str {
    classes
        .iter()
        .filter(|c| c.probability.is_finite())
        .max_by(|a, b| a.probability.total_cmp(&b.probability))
        .map_or("unknown", |c| category_name(c.label))
}

/// Box (length, width, height) of a shape; a cylinder is its diameter both ways, a polygon
/// its footprint's extent.
pub fn box_of(shape: &Shape) -> (f64, f64, f64) {
    let d = &shape.dimensions;
    match shape.r#type {
        Shape::CYLINDER => (d.x, d.x, d.z),
        Shape::POLYGON if !shape.footprint.points.is_empty() => {
            let xs = shape.footprint.points.iter().map(|p| f64::from(p.x));
            let ys = shape.footprint.points.iter().map(|p| f64::from(p.y));
            let span = |v: Vec<f64>| {
                v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                    - v.iter().cloned().fold(f64::INFINITY, f64::min)
            };
            (span(xs.collect()), span(ys.collect()), d.z)
        }
        _ => (d.x, d.y, d.z),
    }
}

fn convert(
    o: &DetectedObject,
    ego: Option<&EgoPose>,
    limits: &Limits,
) -> Result<WorldObject, &'static str> {
    let pose = &o.kinematics.pose_with_covariance.pose;
    let p = &pose.position;
    if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
        return Err("non_finite_position");
    }
    let yaw = yaw_of(&pose.orientation).ok_or("bad_orientation")?;
    let (l, w, h) = box_of(&o.shape);
    let ok = |v: f64| v.is_finite() && v > 0.0 && v <= limits.max_dimension;
    if !(ok(l) && ok(w) && h.is_finite() && (0.0..=limits.max_dimension).contains(&h)) {
        return Err("bad_dimensions");
    }
    let ((x, y), yaw_ego) = match ego {
        Some(e) => (e.to_ego(p.x, p.y), normalise_angle(yaw - e.yaw)),
        None => ((p.x, p.y), yaw),
    };
    if x.hypot(y) > limits.max_range {
        return Err("out_of_range");
    }
    // Autoware gives the twist in the object's own frame
    let t = &o.kinematics.twist_with_covariance.twist.linear;
    let (vx, vy) = if o.kinematics.has_twist {
        if !(t.x.is_finite() && t.y.is_finite()) {
            return Err("non_finite_twist");
        }
        let (s, c) = yaw_ego.sin_cos();
        (c * t.x - s * t.y, s * t.x + c * t.y)
    } else {
        (0.0, 0.0)
    };
    let prob = if o.existence_probability.is_finite() {
        o.existence_probability.clamp(0.0, 1.0)
    } else {
        0.0
    };
    Ok(WorldObject {
        id: 0,
        category: best_category(&o.classification).into(),
        existence_probability: prob,
        position: Point { x, y, z: p.z },
        yaw: yaw_ego,
        dimensions: Vector3 { x: l, y: w, z: h },
        velocity: Vector3 {
            x: vx,
            y: vy,
            z: 0.0,
        },
    })
}

/// Normalises one detection message. `ego` is the latest odometry pose, needed when the
/// input is in a world frame.
pub fn normalise(
    msg: &DetectedObjects,
    ego: Option<&EgoPose>,
    limits: &Limits,
) -> (WorldDetections, Drops) {
    let mut drops = Drops::new();
    let mut out = WorldDetections {
        header: msg.header.clone(),
        ..WorldDetections::default()
    };
    out.header.frame_id = "base_link".into();
    let frame = msg.header.frame_id.as_str();
    let transform = if EGO_FRAMES.contains(&frame) {
        None
    } else if WORLD_FRAMES.contains(&frame) {
        match ego {
            Some(e) => Some(e),
            None => {
                *drops.entry("no_odometry").or_default() += msg.objects.len() as u64;
                out.dropped = msg.objects.len() as u32;
                return (out, drops);
            }
        }
    } else {
        *drops.entry("unknown_frame").or_default() += msg.objects.len() as u64;
        out.dropped = msg.objects.len() as u32;
        return (out, drops);
    };
    for o in &msg.objects {
        match convert(o, transform, limits) {
            Ok(mut w) => {
                w.id = out.objects.len() as u32;
                out.objects.push(w);
            }
            Err(reason) => {
                *drops.entry(reason).or_default() += 1;
                out.dropped += 1;
            }
        }
    }
    (out, drops)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64) -> EgoPose {
        EgoPose {
            x,
            y: 0.0,
            yaw: 0.0,
        }
    }

    #[test]
    fn a_detection_takes_the_pose_of_its_own_stamp_not_the_latest() {
        let mut h = PoseHistory::default();
        assert_eq!(h.at(5), None);
        h.insert(1_000, pose(1.0));
        // the next keyframe's odometry arrives before this keyframe's detections
        h.insert(1_500, pose(2.0));
        assert_eq!(h.at(1_000), Some(pose(1.0)));
        assert_eq!(h.at(1_500), Some(pose(2.0)));
        // between stamps: interpolated (x and the shorter way round in yaw)
        assert_eq!(h.at(1_100).map(|p| p.x), Some(1.2));
        assert_eq!(h.at(1_250).map(|p| p.x), Some(1.5));
        // outside the history: its ends
        assert_eq!(h.at(0), Some(pose(1.0)));
        assert_eq!(h.at(9_000), Some(pose(2.0)));
    }

    #[test]
    fn yaw_interpolates_across_the_pi_seam() {
        let mut h = PoseHistory::default();
        let at = |yaw| EgoPose {
            x: 0.0,
            y: 0.0,
            yaw,
        };
        h.insert(0, at(3.0));
        h.insert(100, at(-3.0));
        // 3.0 -> -3.0 is 0.283 rad the short way (through pi), not 6 rad the long way
        let mid = h.at(50).unwrap().yaw;
        assert!((mid.abs() - std::f64::consts::PI).abs() < 1e-9, "{mid}");
        let q = h.at(25).unwrap().yaw;
        assert!(
            (q - (3.0 + 0.25 * (2.0 * std::f64::consts::PI - 6.0))).abs() < 1e-9,
            "{q}"
        );
    }

    fn world_msg(stamp_ns: i64) -> DetectedObjects {
        let mut m = DetectedObjects::default();
        m.header.frame_id = "map".into();
        m.header.stamp.sec = (stamp_ns / 1_000_000_000) as i32;
        m.header.stamp.nanosec = (stamp_ns % 1_000_000_000) as u32;
        m.objects.push(det(20.0, 0.0, ObjectClassification::CAR));
        m
    }

    #[test]
    fn a_detection_before_its_odometry_waits_for_it() {
        let t0 = Instant::now();
        let mut g = PoseGate::new(Duration::from_millis(500));
        // nothing known yet: the message waits instead of losing its objects
        assert!(g.on_detections(world_msg(1_000_000_000), t0).is_empty());
        assert_eq!(g.pending(), 1);
        assert_eq!(g.next_deadline(), Some(t0 + Duration::from_millis(500)));
        // an older pose does not cover it
        assert!(g.on_pose(500_000_000, pose(0.0)).is_empty());
        // its own odometry releases it with that pose
        let out = g.on_pose(1_000_000_000, pose(10.0));
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].1, Some(pose(10.0)));
        let (w, drops) = normalise(&out[0].0, out[0].1.as_ref(), &Limits::default());
        assert!(drops.is_empty(), "{drops:?}");
        assert!((w.objects[0].position.x - 10.0).abs() < 1e-9);
        assert_eq!(g.pending(), 0);
        // once odometry runs ahead, a detection goes straight out (interpolated pose)
        g.on_pose(2_000_000_000, pose(20.0));
        let out = g.on_detections(world_msg(1_500_000_000), t0);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].1, Some(pose(15.0)));
    }

    #[test]
    fn a_detection_whose_odometry_never_comes_goes_out_after_the_wait() {
        let t0 = Instant::now();
        let mut g = PoseGate::new(Duration::from_millis(200));
        assert!(g.on_detections(world_msg(5), t0).is_empty());
        assert!(g.expire(t0 + Duration::from_millis(199)).is_empty());
        let out = g.expire(t0 + Duration::from_millis(200));
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].1, None);
        let (w, drops) = normalise(&out[0].0, None, &Limits::default());
        assert_eq!((w.dropped, drops.get("no_odometry")), (1, Some(&1)));
        // with an older pose known, the timed-out message gets that one
        g.on_pose(1, pose(3.0));
        g.on_detections(world_msg(9), t0);
        assert_eq!(g.expire(t0 + Duration::from_secs(1))[0].1, Some(pose(3.0)));
    }

    #[test]
    fn ego_frame_detections_never_wait_and_the_queue_is_bounded() {
        let t0 = Instant::now();
        let mut g = PoseGate::new(Duration::from_secs(10));
        let mut ego = world_msg(7);
        ego.header.frame_id = "base_link".into();
        assert_eq!(g.on_detections(ego, t0).len(), 1);
        for i in 0..PoseGate::MAX_PENDING as i64 {
            assert!(g.on_detections(world_msg(i), t0).is_empty());
        }
        let out = g.on_detections(world_msg(99), t0);
        assert_eq!(out.len(), 1);
        assert_eq!(
            out[0].0.header.stamp.nanosec, 0,
            "the oldest goes out first"
        );
        assert_eq!(g.pending(), PoseGate::MAX_PENDING);
    }

    #[test]
    fn the_pose_history_is_bounded_and_drops_the_oldest() {
        let mut h = PoseHistory::default();
        for i in 0..(PoseHistory::CAPACITY as i64 + 10) {
            h.insert(i, pose(i as f64));
        }
        assert_eq!(h.poses.len(), PoseHistory::CAPACITY);
        assert_eq!(h.at(0), Some(pose(10.0)));
    }

    fn det(x: f64, y: f64, label: u8) -> DetectedObject {
        let mut o = DetectedObject::default();
        o.kinematics.pose_with_covariance.pose.position.x = x;
        o.kinematics.pose_with_covariance.pose.position.y = y;
        o.shape.dimensions = Vector3 {
            x: 4.5,
            y: 1.9,
            z: 1.6,
        };
        o.classification.push(ObjectClassification {
            label,
            probability: 0.9,
        });
        o.classification.push(ObjectClassification {
            label: ObjectClassification::TRUCK,
            probability: 0.1,
        });
        o.existence_probability = 0.8;
        o
    }

    #[test]
    fn ego_frame_objects_keep_position_and_get_ids() {
        let mut m = DetectedObjects::default();
        m.header.frame_id = "base_link".into();
        m.header.stamp.sec = 3;
        m.objects = vec![
            det(10.0, 2.0, ObjectClassification::CAR),
            det(f64::NAN, 0.0, 1),
            det(5.0, -1.0, ObjectClassification::PEDESTRIAN),
        ];
        m.objects[2].shape.dimensions.x = 500.0;
        m.objects.push(det(3.0, 0.0, ObjectClassification::BICYCLE));
        let (out, drops) = normalise(&m, None, &Limits::default());
        assert_eq!(out.header.stamp.sec, 3);
        assert_eq!(out.objects.len(), 2);
        assert_eq!(
            (out.objects[0].id, out.objects[0].category.as_str()),
            (0, "car")
        );
        assert_eq!(
            (out.objects[1].id, out.objects[1].category.as_str()),
            (1, "bicycle")
        );
        assert_eq!(out.objects[0].position.x, 10.0);
        assert_eq!(out.dropped, 2);
        assert_eq!(drops.get("non_finite_position"), Some(&1));
        assert_eq!(drops.get("bad_dimensions"), Some(&1));
    }

    #[test]
    fn map_frame_uses_odometry() {
        let mut m = DetectedObjects::default();
        m.header.frame_id = "map".into();
        // object at world (100, 110), moving along its heading at 2 m/s
        let mut o = det(100.0, 110.0, ObjectClassification::CAR);
        o.kinematics.has_twist = true;
        o.kinematics.twist_with_covariance.twist.linear.x = 2.0;
        m.objects.push(o);
        let (none, drops) = normalise(&m, None, &Limits::default());
        assert!(none.objects.is_empty());
        assert_eq!(drops.get("no_odometry"), Some(&1));
        // ego at (100, 100) heading +y (yaw 90 deg): the object is 10 m ahead
        let ego = EgoPose {
            x: 100.0,
            y: 100.0,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let (out, _) = normalise(&m, Some(&ego), &Limits::default());
        let w = &out.objects[0];
        assert!((w.position.x - 10.0).abs() < 1e-9 && w.position.y.abs() < 1e-9);
        // object yaw 0 in the world = -90 deg for the ego: it crosses to the right
        assert!((w.yaw + std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!(w.velocity.x.abs() < 1e-9 && (w.velocity.y + 2.0).abs() < 1e-9);
    }

    #[test]
    fn unknown_frame_is_dropped() {
        let mut m = DetectedObjects::default();
        m.header.frame_id = "camera_0".into();
        m.objects.push(det(1.0, 1.0, 1));
        let (out, drops) = normalise(&m, None, &Limits::default());
        assert_eq!((out.objects.len(), out.dropped), (0, 1));
        assert_eq!(drops.get("unknown_frame"), Some(&1));
    }
}
