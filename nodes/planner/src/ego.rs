//! The ego state of a keyframe from the odometry history: the reference's 9-vector, the
//! 2 s history in the current ego frame, the mission goal one-hot and the ego prompt.
//!
//! History is kept per scene: it restarts when the scene token changes, when the stamp
//! jumps by more than 1.5 s, or when time goes backwards by more than that
//! (`docs/bags.md`). Missing history at a scene start is padded by running the current
//! velocity backwards, so the key and the prompt always have their full length.

use std::collections::BTreeMap;

use agent_driver_interfaces::nav_msgs::msg::Odometry;
use agent_driver_tools::convert::yaw_of;
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::textframe::{num, TextFrame};
use serde::Serialize;

/// Seconds between history points (and between keyframes).
pub const STEP: f64 = 0.5;
/// History points before now (2 s at 0.5 s).
pub const HISTORY_STEPS: usize = 4;
/// A gap longer than this between samples starts a new history, ns.
pub const RESET_GAP_NS: i64 = 1_500_000_000;
/// A history sample counts for a target time when it is this close to it, ns.
const MATCH_NS: i64 = 150_000_000;
/// Samples older than this behind the newest are forgotten, ns.
const KEEP_NS: i64 = 5_000_000_000;

/// One odometry sample: pose in `map`, twist in `base_link`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OdomSample {
    /// Stamp, ns.
    pub stamp_ns: i64,
    /// Position in `map`, metres.
    pub position: Vec2,
    /// Heading in `map`, radians.
    pub yaw: f64,
    /// Velocity in `base_link`, m/s (x forward, y left).
    pub velocity: Vec2,
    /// Yaw rate, rad/s (counter-clockwise positive).
    pub yaw_rate: f64,
}

impl OdomSample {
    /// A sample from `nav_msgs/Odometry`; `None` when a value is not finite or the
    /// orientation is not a valid quaternion.
    pub fn from_msg(m: &Odometry) -> Option<OdomSample> {
        let p = &m.pose.pose.position;
        let t = &m.twist.twist;
        let s = OdomSample {
            stamp_ns: i64::from(m.header.stamp.sec) * 1_000_000_000
                + i64::from(m.header.stamp.nanosec),
            position: Vec2::new(p.x, p.y),
            yaw: yaw_of(&m.pose.pose.orientation)?,
            velocity: Vec2::new(t.linear.x, t.linear.y),
            yaw_rate: t.angular.z,
        };
        (s.position.is_finite() && s.velocity.is_finite() && s.yaw_rate.is_finite()).then_some(s)
    }

    /// This sample's position in the `base_link` frame of `now`.
    fn relative_to(&self, now: &OdomSample) -> Vec2 {
        let (s, c) = now.yaw.sin_cos();
        let d = Vec2::new(
            self.position.x - now.position.x,
            self.position.y - now.position.y,
        );
        Vec2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
    }

    /// This sample's velocity in the `base_link` frame of `now`.
    fn velocity_in(&self, now: &OdomSample) -> Vec2 {
        let (s, c) = (self.yaw - now.yaw).sin_cos();
        Vec2::new(
            c * self.velocity.x - s * self.velocity.y,
            s * self.velocity.x + c * self.velocity.y,
        )
    }
}

/// The route command, as `agent_driver_msgs/MissionGoal`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub enum Goal {
    /// Keep going.
    #[default]
    Forward,
    /// Turn or move left.
    Left,
    /// Turn or move right.
    Right,
}

impl Goal {
    /// From `MissionGoal.command` (0 forward, 1 left, 2 right); `None` otherwise.
    pub fn from_command(c: u8) -> Option<Goal> {
        match c {
            0 => Some(Goal::Forward),
            1 => Some(Goal::Left),
            2 => Some(Goal::Right),
            _ => None,
        }
    }

    /// The reference one-hot, in the order [right, left, forward].
    pub fn one_hot(self) -> [f64; 3] {
        match self {
            Goal::Right => [1.0, 0.0, 0.0],
            Goal::Left => [0.0, 1.0, 0.0],
            Goal::Forward => [0.0, 0.0, 1.0],
        }
    }

    /// FORWARD, LEFT or RIGHT.
    pub fn word(self) -> &'static str {
        match self {
            Goal::Forward => "FORWARD",
            Goal::Left => "LEFT",
            Goal::Right => "RIGHT",
        }
    }

    /// The reference's rule from a future end point (base_link): more than 2 m to a side.
    pub fn from_future_end(end: Vec2) -> Goal {
        if end.y <= -2.0 {
            Goal::Right
        } else if end.y >= 2.0 {
            Goal::Left
        } else {
            Goal::Forward
        }
    }
}

/// The ego at one keyframe, all in that keyframe's `base_link`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EgoState {
    /// The keyframe stamp, ns.
    pub stamp_ns: i64,
    /// Velocity, m/s.
    pub velocity: Vec2,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Acceleration, m/s^2 (measured if given, else from the velocity history).
    pub acceleration: Vec2,
    /// Positions at -2.0, -1.5, -1.0, -0.5 and 0 s (the last is the origin).
    pub history: [Vec2; HISTORY_STEPS + 1],
    /// How many of the four past points were padded rather than observed.
    pub padded: usize,
    /// Mission goal.
    pub goal: Goal,
}

impl EgoState {
    /// A state from a single sample, history padded (a scene's first frame).
    pub fn from_sample(now: &OdomSample, goal: Goal) -> EgoState {
        EgoTracker::build(now, &[], None, goal)
    }

    /// The ego at the origin heading along +x at `speed` m/s, not turning, goal forward,
    /// from a single sample (a scene's first frame; tests and examples start here).
    pub fn straight_ahead(speed: f64) -> EgoState {
        EgoState::from_sample(
            &OdomSample {
                stamp_ns: 0,
                position: Vec2::default(),
                yaw: 0.0,
                velocity: Vec2::new(speed, 0.0),
                yaw_rate: 0.0,
            },
            Goal::Forward,
        )
    }

    /// Forward speed, m/s.
    pub fn speed(&self) -> f64 {
        self.velocity.x.hypot(self.velocity.y)
    }

    /// Displacement over the last 0.5 s (base_link).
    pub fn last_step(&self) -> Vec2 {
        let h = &self.history;
        Vec2::new(
            h[HISTORY_STEPS].x - h[HISTORY_STEPS - 1].x,
            h[HISTORY_STEPS].y - h[HISTORY_STEPS - 1].y,
        )
    }

    /// Change of the per-step displacement over the last two steps, metres per step
    /// (the reference's "acceleration" of the prompt and key).
    pub fn step_change(&self) -> Vec2 {
        let h = &self.history;
        let d1 = self.last_step();
        let d0 = Vec2::new(
            h[HISTORY_STEPS - 1].x - h[HISTORY_STEPS - 2].x,
            h[HISTORY_STEPS - 1].y - h[HISTORY_STEPS - 2].y,
        );
        Vec2::new(d1.x - d0.x, d1.y - d0.y)
    }

    /// Curvature proxy, 1/m (positive left): yaw rate over speed, 0 when nearly still.
    pub fn curvature(&self) -> f64 {
        let v = self.speed();
        if v > 1.0 {
            self.yaw_rate / v
        } else {
            0.0
        }
    }

    /// The reference's 9-vector in the text frame: vx·0.5, vy·0.5, yaw rate, ax, ay
    /// (history step change), cx, cy (acceleration, m/s^2), speed·0.5, curvature.
    pub fn vector(&self, tf: TextFrame) -> [f64; 9] {
        let v = tf.to_text(self.velocity);
        let a = tf.to_text(self.step_change());
        let c = tf.to_text(self.acceleration);
        [
            v[0] * STEP,
            v[1] * STEP,
            self.yaw_rate,
            a[0],
            a[1],
            c[0],
            c[1],
            self.speed() * STEP,
            self.curvature(),
        ]
    }

    /// The history flattened in the text frame: 10 values, ending with the (0, 0) of now.
    pub fn history_vector(&self, tf: TextFrame) -> [f64; 2 * (HISTORY_STEPS + 1)] {
        let mut out = [0.0; 2 * (HISTORY_STEPS + 1)];
        for (i, p) in self.history.iter().enumerate() {
            let t = tf.to_text(*p);
            out[2 * i] = t[0];
            out[2 * i + 1] = t[1];
        }
        out
    }

    /// The ego prompt the LLM reads (the reference's layout, values in the text frame).
    ///
    /// ```
    /// use agent_driver_planner::ego::{EgoState, Goal, OdomSample};
    /// use agent_driver_tools::{frame::Vec2, textframe::TextFrame};
    /// let s = OdomSample { stamp_ns: 0, position: Vec2::new(0.0, 0.0), yaw: 0.0,
    ///     velocity: Vec2::new(4.0, 0.0), yaw_rate: 0.0 };
    /// let text = EgoState::from_sample(&s, Goal::Left).prompt(TextFrame::Paper);
    /// assert!(text.contains(" - Velocity (vx,vy): (0.00,2.00)\n"));
    /// assert!(text.ends_with("Mission Goal: LEFT\n"));
    /// ```
    pub fn prompt(&self, tf: TextFrame) -> String {
        let e = self.vector(tf);
        let pair = |a: f64, b: f64| format!("({},{})", num(a), num(b));
        let hist: Vec<String> = self.history[..HISTORY_STEPS]
            .iter()
            .map(|p| {
                let t = tf.to_text(*p);
                pair(t[0], t[1])
            })
            .collect();
        format!(
            "*****Ego States:*****\nCurrent State:\n \
             - Velocity (vx,vy): {}\n \
             - Heading Angular Velocity (v_yaw): ({})\n \
             - Acceleration (ax,ay): {}\n \
             - Can Bus: {}\n \
             - Heading Speed: ({})\n \
             - Steering: ({})\n\
             Historical Trajectory (last 2 seconds): [{}]\n\
             Mission Goal: {}\n",
            pair(e[0], e[1]),
            num(e[2]),
            pair(e[3], e[4]),
            pair(e[5], e[6]),
            num(e[7]),
            num(e[8]),
            hist.join(", "),
            self.goal.word()
        )
    }
}

/// Odometry history across keyframes, with the scene resets of `docs/bags.md`.
#[derive(Clone, Debug, Default)]
pub struct EgoTracker {
    samples: BTreeMap<i64, OdomSample>,
    scenes: BTreeMap<i64, String>,
    accel: BTreeMap<i64, Vec2>,
    resets: u64,
}

impl EgoTracker {
    /// An empty tracker.
    pub fn new() -> EgoTracker {
        EgoTracker::default()
    }

    /// How many times history was restarted because time went backwards.
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// Adds an odometry sample. A sample more than 1.5 s older than the newest one
    /// means the source restarted (a bag replayed again): history is cleared.
    pub fn observe(&mut self, s: OdomSample) {
        if let Some((&newest, _)) = self.samples.last_key_value() {
            if newest - s.stamp_ns > RESET_GAP_NS {
                self.samples.clear();
                self.scenes.clear();
                self.accel.clear();
                self.resets += 1;
            }
        }
        self.samples.insert(s.stamp_ns, s);
        let newest = *self.samples.keys().next_back().unwrap_or(&s.stamp_ns);
        let cut = newest - KEEP_NS;
        self.samples = self.samples.split_off(&cut);
        self.scenes = self.scenes.split_off(&cut);
        self.accel = self.accel.split_off(&cut);
    }

    /// Notes the scene token of a stamp (from `/agent_driver/scene`).
    pub fn note_scene(&mut self, stamp_ns: i64, token: &str) {
        self.scenes.insert(stamp_ns, token.to_string());
    }

    /// Notes a measured acceleration (base_link, m/s^2) for a stamp.
    pub fn note_acceleration(&mut self, stamp_ns: i64, a: Vec2) {
        if a.is_finite() {
            self.accel.insert(stamp_ns, a);
        }
    }

    /// The latest sample at or before `stamp_ns`, at most `max_age_ns` older.
    pub fn sample_at(&self, stamp_ns: i64, max_age_ns: i64) -> Option<&OdomSample> {
        self.samples
            .range(..=stamp_ns)
            .next_back()
            .map(|(_, s)| s)
            .filter(|s| stamp_ns - s.stamp_ns <= max_age_ns)
    }

    /// The ego state at `stamp_ns` from the sample there (or the latest one at most 1 s
    /// before), with history from the contiguous part of the same scene.
    pub fn ego_at(&self, stamp_ns: i64, goal: Goal) -> Option<EgoState> {
        let now = *self.sample_at(stamp_ns, 1_000_000_000)?;
        let scene = self.scenes.get(&now.stamp_ns);
        // walk back over the contiguous same-scene segment
        let mut segment = Vec::new();
        let mut later = now.stamp_ns;
        for (&t, s) in self.samples.range(..now.stamp_ns).rev() {
            if later - t > RESET_GAP_NS {
                break;
            }
            if let (Some(a), Some(b)) = (scene, self.scenes.get(&t)) {
                if a != b {
                    break;
                }
            }
            if now.stamp_ns - t > (HISTORY_STEPS as i64) * 500_000_000 + MATCH_NS {
                break;
            }
            segment.push(*s);
            later = t;
        }
        let accel = self.accel.get(&stamp_ns).copied();
        let mut ego = EgoTracker::build(&now, &segment, accel, goal);
        ego.stamp_ns = stamp_ns;
        Some(ego)
    }

    /// Builds the state from `now` and earlier samples of its segment (newest first).
    fn build(
        now: &OdomSample,
        earlier: &[OdomSample],
        accel: Option<Vec2>,
        goal: Goal,
    ) -> EgoState {
        let mut found: [Option<Vec2>; HISTORY_STEPS] = [None; HISTORY_STEPS];
        let mut prev_velocity = None;
        for k in 1..=HISTORY_STEPS {
            let target = now.stamp_ns - k as i64 * 500_000_000;
            let best = earlier
                .iter()
                .filter(|s| (s.stamp_ns - target).abs() <= MATCH_NS)
                .min_by_key(|s| (s.stamp_ns - target).abs());
            if let Some(s) = best {
                found[k - 1] = Some(s.relative_to(now));
                if k == 1 {
                    prev_velocity = Some(s.velocity_in(now));
                }
            }
        }
        // history[k] for k = 0..4 is at (k - 4) * 0.5 s; fill from now backwards
        let mut pts = [Vec2::default(); HISTORY_STEPS + 1];
        let mut padded = 0;
        let mut newer = Vec2::default(); // position one step later
        let mut newer2: Option<Vec2> = None; // two steps later
        for k in 1..=HISTORY_STEPS {
            let p = match found[k - 1] {
                Some(p) => p,
                None => {
                    padded += 1;
                    match newer2 {
                        // continue the last observed step
                        Some(n2) => Vec2::new(2.0 * newer.x - n2.x, 2.0 * newer.y - n2.y),
                        // first step back: the current velocity run backwards
                        None => Vec2::new(
                            newer.x - now.velocity.x * STEP,
                            newer.y - now.velocity.y * STEP,
                        ),
                    }
                }
            };
            pts[HISTORY_STEPS - k] = p;
            newer2 = Some(newer);
            newer = p;
        }
        let acceleration = accel.unwrap_or_else(|| match prev_velocity {
            Some(v) => Vec2::new((now.velocity.x - v.x) / STEP, (now.velocity.y - v.y) / STEP),
            None => Vec2::default(),
        });
        EgoState {
            stamp_ns: now.stamp_ns,
            velocity: now.velocity,
            yaw_rate: now.yaw_rate,
            acceleration,
            history: pts,
            padded,
            goal,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, x: f64, y: f64, yaw: f64, v: f64) -> OdomSample {
        OdomSample {
            stamp_ns: (t * 1e9) as i64,
            position: Vec2::new(x, y),
            yaw,
            velocity: Vec2::new(v, 0.0),
            yaw_rate: 0.0,
        }
    }

    #[test]
    fn history_is_in_the_current_frame_and_padded_at_scene_start() {
        let mut tr = EgoTracker::new();
        // driving north (yaw pi/2) at 4 m/s: 2 m per step along map +y
        let yaw = std::f64::consts::FRAC_PI_2;
        tr.observe(sample(100.0, 10.0, 0.0, yaw, 4.0));
        let first = tr.ego_at(100_000_000_000, Goal::Forward).unwrap();
        assert_eq!(first.padded, 4);
        assert!(
            (first.history[0].x + 8.0).abs() < 1e-9,
            "{:?}",
            first.history
        );
        for k in 1..=3 {
            tr.observe(sample(
                100.0 + 0.5 * k as f64,
                10.0,
                2.0 * k as f64,
                yaw,
                4.0,
            ));
        }
        let e = tr.ego_at(101_500_000_000, Goal::Forward).unwrap();
        assert_eq!(e.padded, 1);
        // -0.5 s is 2 m behind, straight: base_link (-2, 0)
        assert!((e.history[3].x + 2.0).abs() < 1e-9 && e.history[3].y.abs() < 1e-9);
        // the padded -2.0 s point continues the observed step
        assert!((e.history[0].x + 8.0).abs() < 1e-9);
        let h = e.history_vector(TextFrame::Paper);
        assert!((h[1] + 8.0).abs() < 1e-9 && h[8] == 0.0 && h[9] == 0.0);
        let v = e.vector(TextFrame::Paper);
        assert!((v[1] - 2.0).abs() < 1e-9 && (v[7] - 2.0).abs() < 1e-9);
    }

    #[test]
    fn a_gap_or_a_new_scene_restarts_history() {
        let mut tr = EgoTracker::new();
        tr.observe(sample(10.0, 0.0, 0.0, 0.0, 2.0));
        tr.observe(sample(10.5, 1.0, 0.0, 0.0, 2.0));
        tr.observe(sample(20.0, 50.0, 0.0, 0.0, 2.0));
        assert_eq!(tr.ego_at(20_000_000_000, Goal::Forward).unwrap().padded, 4);
        tr.observe(sample(20.5, 51.0, 0.0, 0.0, 2.0));
        tr.note_scene(20_000_000_000, "a");
        tr.note_scene(20_500_000_000, "b");
        assert_eq!(tr.ego_at(20_500_000_000, Goal::Forward).unwrap().padded, 4);
        // time going back restarts too
        tr.observe(sample(1.0, 0.0, 0.0, 0.0, 0.0));
        assert_eq!(tr.resets(), 1);
        assert!(tr.ego_at(20_500_000_000, Goal::Forward).is_none());
    }

    #[test]
    fn goal_one_hot_order_is_right_left_forward() {
        assert_eq!(Goal::Right.one_hot(), [1.0, 0.0, 0.0]);
        assert_eq!(Goal::from_command(1), Some(Goal::Left));
        assert_eq!(Goal::from_command(7), None);
        assert_eq!(Goal::from_future_end(Vec2::new(20.0, -3.0)), Goal::Right);
    }
}
