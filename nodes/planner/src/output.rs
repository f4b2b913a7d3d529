//! A [`FrameOutcome`] as the messages the planner publishes: the Autoware trajectory,
//! the path, the plan result and the reasoning trace. No DDS here.

use agent_driver_interfaces::agent_driver_msgs::msg::{
    PlanResult, ReasoningStep, ReasoningTrace, StageLatency,
};
use agent_driver_interfaces::autoware_planning_msgs::msg::{Trajectory, TrajectoryPoint};
use agent_driver_interfaces::builtin_interfaces::msg::{Duration as RosDuration, Time};
use agent_driver_interfaces::geometry_msgs::msg::{Point, Pose, PoseStamped, Quaternion};
use agent_driver_interfaces::nav_msgs::msg::Path;
use agent_driver_interfaces::std_msgs::msg::Header;
use agent_driver_interfaces::time::add_secs;
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::textframe::TextFrame;

use crate::chain::FrameOutcome;
use crate::motion::{Waypoints, DT};

fn header(stamp: &Time) -> Header {
    Header {
        stamp: stamp.clone(),
        frame_id: "base_link".into(),
    }
}

fn point(p: Vec2) -> Point {
    Point {
        x: p.x,
        y: p.y,
        z: 0.0,
    }
}

fn yaw_quaternion(yaw: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (yaw / 2.0).sin(),
        w: (yaw / 2.0).cos(),
    }
}

/// Per point from the ego (t = 0) through the six waypoints: position, heading, speed.
fn samples(w: &Waypoints, speed_now: f64) -> Vec<(Vec2, f64, f64)> {
    let mut pts = vec![Vec2::default()];
    pts.extend_from_slice(w);
    let n = pts.len();
    let seg: Vec<(f64, f64)> = (1..n)
        .map(|i| {
            let (a, b) = (pts[i - 1], pts[i]);
            let d = a.distance(b);
            (d / DT, (b.y - a.y).atan2(b.x - a.x))
        })
        .collect();
    let mut out = Vec::with_capacity(n);
    let mut last_yaw = 0.0;
    for i in 0..n {
        // heading of the segment ahead (behind for the last point); keep it when still
        let (v_seg, yaw_seg) = if i + 1 < n { seg[i] } else { seg[i - 1] };
        let yaw = if v_seg * DT > 0.05 { yaw_seg } else { last_yaw };
        last_yaw = yaw;
        let speed = if i == 0 {
            speed_now.max(0.0)
        } else if i + 1 < n {
            (seg[i - 1].0 + seg[i].0) / 2.0
        } else {
            seg[i - 1].0
        };
        out.push((pts[i], yaw, speed));
    }
    out
}

/// The Autoware trajectory: the ego (t = 0) and the six waypoints, in base_link, with
/// headings, speeds and accelerations from the waypoints.
pub fn trajectory(stamp: &Time, w: &Waypoints, speed_now: f64) -> Trajectory {
    let s = samples(w, speed_now);
    let points = s
        .iter()
        .enumerate()
        .map(|(i, (p, yaw, v))| {
            let next_v = s.get(i + 1).map_or(*v, |n| n.2);
            let prev_yaw = if i > 0 { s[i - 1].1 } else { *yaw };
            let t = i as f64 * DT;
            TrajectoryPoint {
                time_from_start: RosDuration {
                    sec: t.trunc() as i32,
                    nanosec: (t.fract() * 1e9).round() as u32,
                },
                pose: Pose {
                    position: point(*p),
                    orientation: yaw_quaternion(*yaw),
                },
                longitudinal_velocity_mps: *v as f32,
                lateral_velocity_mps: 0.0,
                acceleration_mps2: ((next_v - v) / DT) as f32,
                heading_rate_rps: (agent_driver_tools::textframe::normalise_angle(yaw - prev_yaw)
                    / DT) as f32,
                front_wheel_angle_rad: 0.0,
                rear_wheel_angle_rad: 0.0,
            }
        })
        .collect();
    Trajectory {
        header: header(stamp),
        points,
    }
}

/// The path: the six waypoints as poses stamped with their times.
pub fn path(stamp: &Time, w: &Waypoints) -> Path {
    let s = samples(w, 0.0);
    Path {
        header: header(stamp),
        poses: s
            .iter()
            .skip(1)
            .enumerate()
            .map(|(i, (p, yaw, _))| PoseStamped {
                header: header(&add_secs(stamp, (i + 1) as f64 * DT)),
                pose: Pose {
                    position: point(*p),
                    orientation: yaw_quaternion(*yaw),
                },
            })
            .collect(),
    }
}

/// The plan result of one frame.
pub fn plan_result(stamp: &Time, o: &FrameOutcome, tf: TextFrame) -> PlanResult {
    PlanResult {
        header: header(stamp),
        waypoints: o.waypoints.iter().map(|p| point(*p)).collect(),
        text_frame_waypoints: o
            .waypoints
            .iter()
            .map(|p| {
                let t = tf.to_text(*p);
                Point {
                    x: t[0],
                    y: t[1],
                    z: 0.0,
                }
            })
            .collect(),
        waypoints_before_reflection: o.before_reflection.iter().map(|p| point(*p)).collect(),
        driving_plan: o.plan.map(|p| p.to_string()).unwrap_or_default(),
        source: o.source.as_str().into(),
        reason: o.reason(),
        collision_before_reflection: o.collided_before,
        collision_after_reflection: o.collided_after,
        latencies: o
            .trace
            .latencies
            .iter()
            .map(|(s, t)| StageLatency {
                stage: s.as_str().into(),
                seconds: *t,
            })
            .collect(),
        llm_calls: o.trace.llm.calls,
        prompt_tokens: o.trace.llm.prompt_tokens,
        completion_tokens: o.trace.llm.completion_tokens,
        invalid_outputs: o.trace.llm.invalid,
        safety_candidate: o.candidate.as_str().into(),
        safety_outcome: o.safety.code(),
    }
}

/// The reasoning trace of one frame.
pub fn reasoning_trace(stamp: &Time, o: &FrameOutcome) -> ReasoningTrace {
    ReasoningTrace {
        header: header(stamp),
        reasoner: o.reasoner.into(),
        steps: o
            .steps()
            .iter()
            .map(|s| ReasoningStep {
                stage: s.stage.as_str().into(),
                role: s.role.as_str().into(),
                text: s.text.clone(),
                tool_name: s.tool_name.clone(),
                arguments: s.arguments.clone(),
                ok: s.ok,
                duration: s.duration,
                prompt_tokens: s.prompt_tokens,
                completion_tokens: s.completion_tokens,
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::comfortable_stop;

    #[test]
    fn trajectory_has_times_speeds_and_headings_from_the_waypoints() {
        let stamp = Time {
            sec: 10,
            nanosec: 700_000_000,
        };
        let w: Waypoints = std::array::from_fn(|i| Vec2::new(2.0 * (i + 1) as f64, 0.0));
        let t = trajectory(&stamp, &w, 4.0);
        assert_eq!(t.header.frame_id, "base_link");
        assert_eq!(t.points.len(), 7);
        assert_eq!(
            t.points[3].time_from_start,
            RosDuration {
                sec: 1,
                nanosec: 500_000_000
            }
        );
        assert!(t
            .points
            .iter()
            .all(|p| (p.longitudinal_velocity_mps - 4.0).abs() < 1e-5));
        assert_eq!(t.points[6].pose.position.x, 12.0);
        let p = path(&stamp, &w);
        assert_eq!(p.poses.len(), 6);
        assert_eq!(
            p.poses[0].header.stamp,
            Time {
                sec: 11,
                nanosec: 200_000_000
            }
        );
        // a stop: speed ends at zero, the heading is kept
        let s = trajectory(&stamp, &comfortable_stop(2.0, 2.0), 2.0);
        assert_eq!(s.points[6].longitudinal_velocity_mps, 0.0);
        assert!(s.points.iter().all(|p| p.pose.orientation.w == 1.0));
        // turning left: positive heading
        let l: Waypoints = std::array::from_fn(|i| {
            let k = (i + 1) as f64;
            Vec2::new(2.0 * k, 0.1 * k * k)
        });
        let tl = trajectory(&stamp, &l, 4.0);
        assert!(tl.points[5].pose.orientation.z > 0.0);
        assert!(tl.points[5].heading_rate_rps > 0.0);
    }
}
