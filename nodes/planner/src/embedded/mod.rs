//! The embedded reasoner: answers every stage deterministically, offline, from the tool
//! results and the memory, and is the fallback of the LLM reasoner.
//!
//! - tool use by rules: detections in a corridor ahead, the predictions of those
//!   objects, the shoulder distances;
//! - notable objects by the reference's rule (facts 5.2): an object is notable at the
//!   first time its track comes within the ego's widened box ahead;
//! - motion plan: the path of the retrieved experience blended with the ego's kinematics
//!   (constant turn rate and speed), timed by an intelligent-driver-model rollout behind
//!   whatever is (or will shortly be) in that path: a slower leader, a stopped car, a
//!   pedestrian crossing;
//! - task plan: the reference's label of that motion (so plan and motion agree).

use agent_driver_tools::frame::Vec2;
use agent_driver_tools::textframe::{num, TextFrame};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::ego::EgoState;
use crate::motion::{DT, WAYPOINTS};

/// Tunables of the embedded reasoner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EmbeddedParams {
    /// Detection query: half width of the corridor, metres.
    pub corridor_half_width: f64,
    /// Detection query: this far behind the ego, metres.
    pub look_behind: f64,
    /// Detection query: at least this far ahead, metres ...
    pub look_ahead_min: f64,
    /// ... or speed times this many seconds plus `look_ahead_min`, whichever is more.
    pub look_ahead_time: f64,
    /// Predictions are asked for at most this many objects (nearest first).
    pub max_prediction_ids: usize,
    /// Also ask the map for the shoulder distances.
    pub ask_map: bool,
    /// Weight of the experience's path at score 1 (it scales with the score).
    pub experience_weight: f64,
    /// Fraction of the measured acceleration carried into the kinematic forecast.
    pub accel_gain: f64,
    /// Ego length, metres (reference 4.084).
    pub ego_length: f64,
    /// Ego width, metres (reference 1.85).
    pub ego_width: f64,
    /// An object is in the path when its box is this close sideways to the ego's, metres.
    pub path_margin: f64,
    /// Where objects will be up to this many seconds ahead counts as well (crossing
    /// pedestrians, cut-ins), as long as the ego could reach that place by then.
    pub anticipation: f64,
    /// IDM: largest acceleration, m/s^2.
    pub idm_accel: f64,
    /// IDM: comfortable deceleration, m/s^2.
    pub idm_decel: f64,
    /// IDM: hardest deceleration, m/s^2.
    pub idm_max_decel: f64,
    /// IDM: time headway, s.
    pub idm_headway: f64,
    /// IDM: standstill gap, metres.
    pub idm_min_gap: f64,
    /// Experience gating: the speed change over 3 s (m/s) that the experience makes and
    /// the current scene gives no reason for, at which the experience's timing has no
    /// weight left (linear from full weight at 0; 0 switches the gating off).
    pub experience_speed_mismatch: f64,
    /// Experience gating: an object not in the path now whose track over 3 s comes this
    /// close sideways (metres) to the ego's box on the path is a reason to keep the
    /// experience's braking.
    pub experience_reason_margin: f64,
    /// Experience gating: the same for pedestrians and cyclists (who may step out from
    /// the kerb) and standing vehicles (which may hide one), metres.
    pub experience_vulnerable_margin: f64,
    /// Experience gating: a leader now matches the remembered scene's leader when their
    /// gaps differ by at most this, metres ...
    pub experience_leader_gap_tol: f64,
    /// ... and their speeds against the ego's by at most this, m/s.
    pub experience_leader_speed_tol: f64,
    /// Experience gating: keep the braking of an experience whose own scene (its
    /// description) showed no reason for it either.
    pub experience_keep_unexplained: bool,
    /// Experience gating, going forward on a clear way: the experience's sideways move
    /// at 3 s (against the kinematic path, metres) at which its path shape has no weight
    /// left (linear from full weight at 0; 0 switches the lateral gating off).
    pub experience_lateral_mismatch: f64,
    /// Experience gating: the object that slows the scene blocks the way (and the
    /// experience's path shape keeps its weight) when it moves slower than this, m/s.
    pub experience_blocked_speed: f64,
    /// Following: behind a leader, the desired speed may rise to the leader's speed plus
    /// this, m/s (the IDM then settles at the leader's speed and a headway gap).
    pub follow_speed_margin: f64,
    /// Following: the desired speed rises only behind a leader faster than the ego by
    /// more than this, m/s (one that pulls away, not one the ego cruises behind).
    pub follow_min_lead: f64,
    /// The IDM's desired speed is at least the fastest the ego drove over its 2 s
    /// history (its cruise speed, up to `follow_max_speed`), so that behind a slower
    /// leader it settles at the leader's speed instead of braking on below it. Off: on
    /// `bags/val` it lowers L2 but raises the collision rate (docs/planner.md).
    pub history_cruise: bool,
    /// Following: the desired speed behind a leader never exceeds this, m/s.
    pub follow_max_speed: f64,
}

impl Default for EmbeddedParams {
    fn default() -> Self {
        EmbeddedParams {
            corridor_half_width: 8.0,
            look_behind: 8.0,
            look_ahead_min: 25.0,
            look_ahead_time: 3.0,
            max_prediction_ids: 10,
            ask_map: true,
            experience_weight: 0.5,
            accel_gain: 0.0,
            ego_length: 4.084,
            ego_width: 1.85,
            path_margin: 0.3,
            anticipation: 2.0,
            idm_accel: 1.8,
            idm_decel: 2.5,
            idm_max_decel: 9.0,
            idm_headway: 1.4,
            idm_min_gap: 3.0,
            experience_speed_mismatch: 2.0,
            experience_reason_margin: 1.0,
            experience_vulnerable_margin: 5.0,
            experience_leader_gap_tol: 10.0,
            experience_leader_speed_tol: 2.0,
            experience_keep_unexplained: true,
            experience_lateral_mismatch: 1.0,
            experience_blocked_speed: 2.0,
            follow_speed_margin: 1.0,
            follow_min_lead: 0.0,
            history_cruise: false,
            follow_max_speed: 20.0,
        }
    }
}

/// An object as the tools reported it, back in base_link.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeenObject {
    /// Id.
    pub id: u32,
    /// Class.
    pub category: String,
    /// Centre now.
    pub position: Vec2,
    /// Length along its heading.
    pub length: f64,
    /// Width across it.
    pub width: f64,
    /// Heading.
    pub yaw: f64,
    /// Velocity, m/s.
    pub velocity: Vec2,
    /// Predicted centres at 0.5, 1.0, ... s (empty without a prediction).
    pub future: Vec<Vec2>,
}

impl SeenObject {
    /// Centre at `t` seconds: the prediction interpolated (continued at its last
    /// velocity past its end), or the detection's velocity when there is none.
    pub fn at(&self, t: f64) -> Vec2 {
        if self.future.is_empty() {
            return Vec2::new(
                self.position.x + self.velocity.x * t,
                self.position.y + self.velocity.y * t,
            );
        }
        let f = t / DT; // 1.0 = future[0]
        let pt = |i: isize| -> Vec2 {
            if i <= 0 {
                self.position
            } else {
                self.future[(i as usize - 1).min(self.future.len() - 1)]
            }
        };
        let n = self.future.len() as f64;
        if f >= n {
            // continue the last segment
            let a = pt(self.future.len() as isize - 1);
            let b = pt(self.future.len() as isize);
            let k = f - n;
            return Vec2::new(b.x + (b.x - a.x) * k, b.y + (b.y - a.y) * k);
        }
        let i = f.floor() as isize;
        let w = f - i as f64;
        let (a, b) = (pt(i), pt(i + 1));
        Vec2::new(a.x + (b.x - a.x) * w, a.y + (b.y - a.y) * w)
    }
}

fn pair(v: &Value) -> Option<[f64; 2]> {
    let a = v.as_array()?;
    if a.len() != 2 {
        return None;
    }
    Some([a[0].as_f64()?, a[1].as_f64()?])
}

/// Objects from a detection tool's JSON (`{"objects": [...]}`, text frame).
pub fn objects_from_json(v: &Value, tf: TextFrame) -> Vec<SeenObject> {
    let Some(list) = v.get("objects").and_then(Value::as_array) else {
        return Vec::new();
    };
    list.iter()
        .filter_map(|o| {
            let pos = tf.from_text(pair(o.get("position")?)?);
            let size = pair(o.get("size")?)?;
            let (length, width) = match tf {
                TextFrame::Paper => (size[1], size[0]),
                TextFrame::Rep103 => (size[0], size[1]),
            };
            let vel = o
                .get("velocity")
                .and_then(pair)
                .map_or(Vec2::default(), |t| tf.from_text(t));
            let yaw = o
                .get("yaw")
                .and_then(Value::as_f64)
                .map_or(0.0, |y| tf.yaw_from_text(y));
            Some(SeenObject {
                id: u32::try_from(o.get("id")?.as_u64()?).ok()?,
                category: o.get("category")?.as_str()?.to_string(),
                position: pos,
                length,
                width,
                yaw,
                velocity: vel,
                future: Vec::new(),
            })
        })
        .filter(|o| o.position.is_finite() && o.length.is_finite() && o.width.is_finite())
        .collect()
}

/// Attaches the futures of a prediction tool's JSON to `objects` by id.
pub fn attach_predictions(objects: &mut [SeenObject], v: &Value, tf: TextFrame) {
    let Some(list) = v.get("objects").and_then(Value::as_array) else {
        return;
    };
    for p in list {
        let Some(id) = p.get("id").and_then(Value::as_u64) else {
            continue;
        };
        let Some(o) = objects.iter_mut().find(|o| u64::from(o.id) == id) else {
            continue;
        };
        let dt = p.get("dt").and_then(Value::as_f64).unwrap_or(DT);
        if (dt - DT).abs() > 1e-6 {
            continue; // only 0.5 s steps are understood here
        }
        o.future = p
            .get("waypoints")
            .and_then(Value::as_array)
            .map(|w| {
                w.iter()
                    .filter_map(pair)
                    .map(|t| tf.from_text(t))
                    .filter(|p| p.is_finite())
                    .collect()
            })
            .unwrap_or_default();
    }
}

/// The tool calls the rules choose: (function, JSON arguments).
pub fn detection_call(ego: &EgoState, tf: TextFrame, p: &EmbeddedParams) -> (String, String) {
    let ahead = p.look_ahead_min + ego.speed() * p.look_ahead_time;
    let a = tf.to_text(Vec2::new(-p.look_behind, p.corridor_half_width));
    let b = tf.to_text(Vec2::new(ahead, -p.corridor_half_width));
    let r = |v: f64| (v * 100.0).round() / 100.0;
    (
        "get_object_detections_in_range".into(),
        json!({"x_start": r(a[0].min(b[0])), "x_end": r(a[0].max(b[0])),
               "y_start": r(a[1].min(b[1])), "y_end": r(a[1].max(b[1]))})
        .to_string(),
    )
}

/// The prediction call for the nearest `max_prediction_ids` objects, if any.
pub fn prediction_call(objects: &[SeenObject], p: &EmbeddedParams) -> Option<(String, String)> {
    let mut near: Vec<&SeenObject> = objects.iter().collect();
    near.sort_by(|a, b| {
        a.position
            .distance(Vec2::default())
            .total_cmp(&b.position.distance(Vec2::default()))
    });
    let ids: Vec<u32> = near
        .iter()
        .take(p.max_prediction_ids)
        .map(|o| o.id)
        .collect();
    (!ids.is_empty()).then(|| {
        (
            "get_future_trajectories_for_specific_objects".into(),
            json!({ "object_ids": ids }).to_string(),
        )
    })
}

/// A notable object of the chain of thought.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NotableObject {
    /// Id.
    pub id: u32,
    /// Class.
    pub category: String,
    /// Centre now.
    pub position: Vec2,
    /// Centre at `time`.
    pub moving_to: Vec2,
    /// When it comes within the ego's safe zone, seconds.
    pub time: f64,
}

/// The reference's rule-based notable objects (facts 5.2): the ego forecast from its
/// velocity and step change; each object's track (now + 6 steps); notable at the first
/// step where it is ahead of the ego within W/2 + w/2 + 2 m sideways and L/2 + l/2 + 6 m
/// forwards. Objects whose whole track is behind are skipped.
pub fn notable_objects(
    ego: &EgoState,
    objects: &[SeenObject],
    p: &EmbeddedParams,
) -> Vec<NotableObject> {
    let v = Vec2::new(ego.velocity.x * DT, ego.velocity.y * DT);
    let a = ego.step_change();
    let mut ego_track = [Vec2::default(); WAYPOINTS + 1];
    for k in 1..=WAYPOINTS {
        let m = (k - 1) as f64;
        let step = Vec2::new((v.x + a.x * m).max(0.0), v.y + a.y * m);
        ego_track[k] = Vec2::new(ego_track[k - 1].x + step.x, ego_track[k - 1].y + step.y);
    }
    let mut out = Vec::new();
    for o in objects {
        let track: Vec<Vec2> = (0..=WAYPOINTS).map(|k| o.at(k as f64 * DT)).collect();
        if track.iter().all(|q| q.x <= 0.0) {
            continue;
        }
        for k in 0..=WAYPOINTS {
            let (e, q) = (ego_track[k], track[k]);
            let side = (e.y - q.y).abs() < p.ego_width / 2.0 + o.width / 2.0 + 2.0;
            let ahead = q.x > e.x && q.x - e.x < p.ego_length / 2.0 + o.length / 2.0 + 6.0;
            if side && ahead {
                out.push(NotableObject {
                    id: o.id,
                    category: o.category.clone(),
                    position: o.position,
                    moving_to: q,
                    time: k as f64 * DT,
                });
                break;
            }
        }
    }
    out
}

/// The chain-of-thought text in its fixed form:
///
/// ```text
/// Thoughts:
///  - Notable Objects: car (id 3) at (0.50,12.30), moving to (0.40,9.00) at 1.5 second
///    Potential Effects: within the safe zone of the ego-vehicle at 1.5 second
/// ```
/// or one `None` pair when nothing is notable.
pub fn cot_text(notable: &[NotableObject], tf: TextFrame) -> String {
    let pt = |v: Vec2| {
        let t = tf.to_text(v);
        format!("({},{})", num(t[0]), num(t[1]))
    };
    let mut s = String::from("Thoughts:\n");
    if notable.is_empty() {
        s.push_str(" - Notable Objects: None\n   Potential Effects: None\n");
    }
    for n in notable {
        s.push_str(&format!(
            " - Notable Objects: {} (id {}) at {}, moving to {} at {} second\n   Potential Effects: within the safe zone of the ego-vehicle at {} second\n",
            n.category,
            n.id,
            pt(n.position),
            pt(n.moving_to),
            num(n.time),
            num(n.time)
        ));
    }
    s
}

/// Parses [`cot_text`] back: (category, id, time) per notable object. `Err` names the
/// first line that does not have the form.
pub fn parse_cot(text: &str) -> Result<Vec<(String, u32, f64)>, String> {
    let mut lines = text.lines().map(str::trim_end).filter(|l| !l.is_empty());
    if lines.next().map(str::trim) != Some("Thoughts:") {
        return Err("the chain of thought must start with 'Thoughts:'".into());
    }
    let mut out = Vec::new();
    let rest: Vec<&str> = lines.collect();
    for chunk in rest.chunks(2) {
        let obj = chunk[0].trim();
        let eff = chunk.get(1).map(|s| s.trim()).unwrap_or("");
        let body = obj
            .strip_prefix("- Notable Objects: ")
            .ok_or_else(|| format!("expected '- Notable Objects: ...', got '{obj}'"))?;
        if !eff.starts_with("Potential Effects: ") {
            return Err(format!("expected 'Potential Effects: ...', got '{eff}'"));
        }
        if body == "None" {
            continue;
        }
        let (cat, rest) = body
            .split_once(" (id ")
            .ok_or_else(|| format!("no '(id N)' in '{body}'"))?;
        let (id, rest) = rest
            .split_once(')')
            .ok_or_else(|| format!("unclosed id in '{body}'"))?;
        let id: u32 = id.parse().map_err(|_| format!("bad id in '{body}'"))?;
        let t = rest
            .rsplit_once(" at ")
            .and_then(|(_, t)| t.strip_suffix(" second"))
            .and_then(|t| t.parse::<f64>().ok())
            .ok_or_else(|| format!("no 'at T second' in '{body}'"))?;
        out.push((cat.to_string(), id, t));
    }
    Ok(out)
}

mod described;
mod motion;
mod reasoner;
#[cfg(test)]
mod tests;

pub use described::described_objects;
pub use motion::{
    blend, blend_gated, gate_experience, kinematic_plan, motion_plan, ExperienceGate, LeaderNote,
};
pub use reasoner::EmbeddedReasoner;
