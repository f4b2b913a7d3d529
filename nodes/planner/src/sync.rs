//! Keyframe assembly: the odometry, the mission goal and the four world messages that
//! carry one stamp are collected; a keyframe is released when all six are there or when
//! a bounded wait after its first part has passed, with what was missing named. Parts
//! that come after their keyframe was released are counted and dropped.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use agent_driver_interfaces::agent_driver_msgs::msg::{
    MissionGoal, WorldDetections, WorldMap, WorldOccupancy, WorldPredictions,
};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::nav_msgs::msg::Odometry;
use agent_driver_tools::convert::frame_from_world;
use agent_driver_tools::Frame;

/// One message of a keyframe.
#[derive(Clone, Debug)]
pub enum Part {
    /// `/localization/kinematic_state`.
    Odometry(Box<Odometry>),
    /// `/planning/mission_goal`.
    Goal(MissionGoal),
    /// `/agent_driver/world/detections`.
    Detections(Box<WorldDetections>),
    /// `/agent_driver/world/predictions`.
    Predictions(Box<WorldPredictions>),
    /// `/agent_driver/world/occupancy`.
    Occupancy(Box<WorldOccupancy>),
    /// `/agent_driver/world/map`.
    Map(Box<WorldMap>),
    /// `/localization/acceleration` (its stamp and the linear acceleration in
    /// `base_link`). Optional: a keyframe waits for it only once the topic has been seen,
    /// so replays do not plan before the ego state they key the memory with is known.
    Acceleration(Time, agent_driver_tools::frame::Vec2),
}

impl Part {
    /// Which of the six slots this part fills.
    fn slot(&self) -> usize {
        match self {
            Part::Odometry(_) => 0,
            Part::Goal(_) => 1,
            Part::Detections(_) => 2,
            Part::Predictions(_) => 3,
            Part::Occupancy(_) => 4,
            Part::Map(_) => 5,
            Part::Acceleration(..) => ACCELERATION_SLOT,
        }
    }

    /// The part's header stamp.
    pub fn stamp(&self) -> &Time {
        match self {
            Part::Odometry(m) => &m.header.stamp,
            Part::Goal(m) => &m.header.stamp,
            Part::Detections(m) => &m.header.stamp,
            Part::Predictions(m) => &m.header.stamp,
            Part::Occupancy(m) => &m.header.stamp,
            Part::Map(m) => &m.header.stamp,
            Part::Acceleration(t, _) => t,
        }
    }
}

/// Names of the slots, as `missing` lists them.
pub const PART_NAMES: [&str; 7] = [
    "odometry",
    "mission_goal",
    "detections",
    "predictions",
    "occupancy",
    "map",
    "acceleration",
];

/// The slot of the optional acceleration part.
const ACCELERATION_SLOT: usize = 6;

/// Stamp in ns.
pub fn stamp_ns(t: &Time) -> i64 {
    agent_driver_interfaces::time::nanos_from_time(t)
}

#[derive(Debug, Default)]
struct Pending {
    first_seen: Option<Instant>,
    odometry: Option<Odometry>,
    goal: Option<MissionGoal>,
    detections: Option<WorldDetections>,
    predictions: Option<WorldPredictions>,
    occupancy: Option<WorldOccupancy>,
    map: Option<WorldMap>,
    acceleration: Option<agent_driver_tools::frame::Vec2>,
    have: [bool; 7],
}

/// A keyframe ready to plan.
#[derive(Clone, Debug)]
pub struct Keyframe {
    /// The keyframe stamp.
    pub stamp: Time,
    /// The same in ns.
    pub stamp_ns: i64,
    /// The odometry of this stamp, if it came.
    pub odometry: Option<Odometry>,
    /// The mission goal command of this stamp, if it came.
    pub goal: Option<u8>,
    /// The measured acceleration of this stamp (`base_link`), if it came.
    pub acceleration: Option<agent_driver_tools::frame::Vec2>,
    /// The tool frame from the world messages that came.
    pub frame: Frame,
    /// Parts that had not arrived when the keyframe was released (see [`PART_NAMES`]).
    pub missing: Vec<&'static str>,
    /// Parts that arrived but did not convert.
    pub problems: Vec<String>,
    /// How long the keyframe waited after its first part.
    pub waited: Duration,
}

/// Counters of the assembler.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SyncStats {
    /// Keyframes released complete.
    pub complete: u64,
    /// Keyframes released by the timeout with parts missing.
    pub partial: u64,
    /// Parts that came after their keyframe was released.
    pub late_parts: u64,
    /// Keyframes dropped unreleased because too many were pending.
    pub overflow: u64,
}

/// Collects parts by stamp and releases keyframes.
#[derive(Debug)]
pub struct Assembler {
    wait: Duration,
    max_pending: usize,
    pending: BTreeMap<i64, Pending>,
    released: VecDeque<i64>,
    stats: SyncStats,
    /// Whether an acceleration part has ever come (then every keyframe waits for one).
    expect_acceleration: bool,
}

impl Assembler {
    /// Waits at most `wait` after a keyframe's first part; holds at most `max_pending`
    /// unreleased stamps (the oldest is released early beyond that).
    pub fn new(wait: Duration, max_pending: usize) -> Assembler {
        Assembler {
            wait,
            max_pending: max_pending.max(1),
            pending: BTreeMap::new(),
            released: VecDeque::new(),
            stats: SyncStats::default(),
            expect_acceleration: false,
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> SyncStats {
        self.stats
    }

    /// Adds one part received at `now`. Returns `false` (and counts it) when its keyframe
    /// was already released.
    pub fn insert(&mut self, part: Part, now: Instant) -> bool {
        let key = stamp_ns(part.stamp());
        if self.released.contains(&key) {
            self.stats.late_parts += 1;
            return false;
        }
        let p = self.pending.entry(key).or_default();
        p.first_seen.get_or_insert(now);
        p.have[part.slot()] = true;
        match part {
            Part::Odometry(m) => p.odometry = Some(*m),
            Part::Goal(m) => p.goal = Some(m),
            Part::Detections(m) => p.detections = Some(*m),
            Part::Predictions(m) => p.predictions = Some(*m),
            Part::Occupancy(m) => p.occupancy = Some(*m),
            Part::Map(m) => p.map = Some(*m),
            Part::Acceleration(_, a) => {
                p.acceleration = Some(a);
                self.expect_acceleration = true;
            }
        }
        true
    }

    /// When the next pending keyframe times out, if any.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.pending
            .values()
            .filter_map(|p| p.first_seen)
            .min()
            .map(|t| t + self.wait)
    }

    /// Releases the keyframes that are complete or whose wait is over, oldest first.
    pub fn poll(&mut self, now: Instant) -> Vec<Keyframe> {
        let mut ready: Vec<i64> = self
            .pending
            .iter()
            .filter(|(_, p)| {
                self.is_complete(p) || p.first_seen.is_some_and(|t| now >= t + self.wait)
            })
            .map(|(k, _)| *k)
            .collect();
        // too many pending: the oldest go now, whatever they have
        let excess = self.pending.len().saturating_sub(self.max_pending);
        for k in self.pending.keys().take(excess) {
            if !ready.contains(k) {
                ready.push(*k);
                self.stats.overflow += 1;
            }
        }
        ready.sort_unstable();
        ready
            .into_iter()
            .filter_map(|k| {
                let p = self.pending.remove(&k)?;
                Some(self.release(k, p, now))
            })
            .collect()
    }

    /// All required parts there (acceleration only once the topic has been seen).
    fn is_complete(&self, p: &Pending) -> bool {
        p.have[..ACCELERATION_SLOT].iter().all(|h| *h)
            && (!self.expect_acceleration || p.have[ACCELERATION_SLOT])
    }

    fn release(&mut self, key: i64, p: Pending, now: Instant) -> Keyframe {
        self.released.push_back(key);
        while self.released.len() > 256 {
            self.released.pop_front();
        }
        let expect_acceleration = self.expect_acceleration;
        let missing: Vec<&'static str> = PART_NAMES
            .iter()
            .zip(p.have)
            .enumerate()
            .filter(|(i, (_, h))| !h && (*i != ACCELERATION_SLOT || expect_acceleration))
            .map(|(_, (n, _))| *n)
            .collect();
        if missing.is_empty() {
            self.stats.complete += 1;
        } else {
            self.stats.partial += 1;
        }
        let (frame, problems) = frame_from_world(
            p.detections.as_ref(),
            p.predictions.as_ref(),
            p.occupancy.as_ref(),
            p.map.as_ref(),
        );
        Keyframe {
            stamp: agent_driver_interfaces::time::time_from_nanos(key),
            stamp_ns: key,
            odometry: p.odometry,
            goal: p.goal.map(|g| g.command),
            acceleration: p.acceleration,
            frame,
            missing,
            problems,
            waited: p.first_seen.map_or(Duration::ZERO, |t| now - t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odom(sec: i32) -> Part {
        let mut o = Odometry::default();
        o.header.stamp.sec = sec;
        Part::Odometry(Box::new(o))
    }

    fn det(sec: i32) -> Part {
        let mut d = WorldDetections::default();
        d.header.stamp.sec = sec;
        Part::Detections(Box::new(d))
    }

    fn all(sec: i32) -> Vec<Part> {
        let mut g = MissionGoal::default();
        g.header.stamp.sec = sec;
        g.command = 2;
        let mut p = WorldPredictions::default();
        p.header.stamp.sec = sec;
        let mut o = WorldOccupancy::default();
        o.header.stamp.sec = sec;
        let mut m = WorldMap::default();
        m.header.stamp.sec = sec;
        vec![
            odom(sec),
            Part::Goal(g),
            det(sec),
            Part::Predictions(Box::new(p)),
            Part::Occupancy(Box::new(o)),
            Part::Map(Box::new(m)),
        ]
    }

    #[test]
    fn a_complete_keyframe_is_released_at_once() {
        let t0 = Instant::now();
        let mut a = Assembler::new(Duration::from_millis(300), 8);
        for p in all(5) {
            assert!(a.poll(t0).is_empty());
            a.insert(p, t0);
        }
        let k = a.poll(t0);
        assert_eq!(k.len(), 1);
        assert!(k[0].missing.is_empty());
        assert_eq!(k[0].goal, Some(2));
        assert_eq!(k[0].stamp.sec, 5);
        assert!(k[0].frame.objects.is_some());
        // a part after the release is late
        assert!(!a.insert(det(5), t0));
        assert_eq!(a.stats().late_parts, 1);
    }

    fn accel(sec: i32, x: f64) -> Part {
        Part::Acceleration(
            Time { sec, nanosec: 0 },
            agent_driver_tools::frame::Vec2::new(x, 0.0),
        )
    }

    #[test]
    fn once_acceleration_is_seen_keyframes_wait_for_it() {
        let t0 = Instant::now();
        let mut a = Assembler::new(Duration::from_millis(300), 8);
        // before any acceleration: six parts complete a keyframe
        for p in all(1) {
            a.insert(p, t0);
        }
        let k = a.poll(t0);
        assert_eq!(k.len(), 1);
        assert!(k[0].missing.is_empty());
        assert_eq!(k[0].acceleration, None);
        // the topic shows up: the next keyframe is held until its acceleration comes
        a.insert(accel(2, -1.5), t0);
        assert!(a.poll(t0).is_empty());
        for p in all(2) {
            a.insert(p, t0);
        }
        let k = a.poll(t0);
        assert_eq!(k.len(), 1);
        assert_eq!(k[0].acceleration.map(|v| v.x), Some(-1.5));
        for p in all(3) {
            a.insert(p, t0);
        }
        assert!(a.poll(t0 + Duration::from_millis(299)).is_empty());
        a.insert(accel(3, 0.25), t0 + Duration::from_millis(100));
        let k = a.poll(t0 + Duration::from_millis(100));
        assert_eq!(k.len(), 1);
        assert!(k[0].missing.is_empty());
        // and names it when it never comes
        for p in all(4) {
            a.insert(p, t0);
        }
        let k = a.poll(t0 + Duration::from_millis(300));
        assert_eq!(k[0].missing, vec!["acceleration"]);
    }

    #[test]
    fn a_partial_keyframe_waits_then_names_what_is_missing() {
        let t0 = Instant::now();
        let mut a = Assembler::new(Duration::from_millis(300), 8);
        a.insert(odom(7), t0);
        a.insert(det(7), t0 + Duration::from_millis(10));
        assert!(a.poll(t0 + Duration::from_millis(299)).is_empty());
        assert_eq!(a.next_deadline(), Some(t0 + Duration::from_millis(300)));
        let k = a.poll(t0 + Duration::from_millis(300));
        assert_eq!(
            k[0].missing,
            vec!["mission_goal", "predictions", "occupancy", "map"]
        );
        assert!(k[0].frame.predictions.is_none());
        assert_eq!(a.stats().partial, 1);
    }

    #[test]
    fn too_many_pending_release_the_oldest() {
        let t0 = Instant::now();
        let mut a = Assembler::new(Duration::from_secs(10), 2);
        for s in 1..=3 {
            a.insert(odom(s), t0);
        }
        let k = a.poll(t0);
        assert_eq!(k.len(), 1);
        assert_eq!(k[0].stamp.sec, 1);
        assert_eq!(a.stats().overflow, 1);
    }
}
