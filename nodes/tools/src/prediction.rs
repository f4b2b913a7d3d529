//! Prediction module: where objects will be, from their most likely predicted mode.

use serde_json::{json, Value};

use crate::detection::{in_leading, TextRange};
use crate::frame::{Frame, Mode, Prediction, Vec2};
use crate::params::{RangeFilter, ToolParams};
use crate::textframe::{num, point, round2};
use crate::ToolOutput;

/// Position of an object on `mode` at `t` seconds from now, by linear interpolation
/// (from the current position before the first waypoint); `None` beyond the mode's end.
pub fn position_at(current: Vec2, mode: &Mode, t: f64) -> Option<Vec2> {
    if !(t.is_finite() && t >= 0.0 && mode.time_step > 0.0) || mode.waypoints.is_empty() {
        return None;
    }
    let f = t / mode.time_step - 1.0; // fractional waypoint index
    let last = (mode.waypoints.len() - 1) as f64;
    if f > last + 1e-9 {
        return None;
    }
    let lerp = |a: Vec2, b: Vec2, w: f64| Vec2::new(a.x + (b.x - a.x) * w, a.y + (b.y - a.y) * w);
    if f < 0.0 {
        return Some(lerp(current, mode.waypoints[0], f + 1.0));
    }
    let i = (f.floor() as usize).min(mode.waypoints.len() - 1);
    let w = f - i as f64;
    if i + 1 >= mode.waypoints.len() || w < 1e-9 {
        return Some(mode.waypoints[i]);
    }
    Some(lerp(mode.waypoints[i], mode.waypoints[i + 1], w))
}

/// The printed future of a prediction: best-mode positions at dt, 2 dt, ... (as many as exist).
fn future(p: &ToolParams, pred: &Prediction) -> Vec<Vec2> {
    let Some(mode) = pred.best() else {
        return Vec::new();
    };
    (1..=p.prediction_steps)
        .map_while(|k| position_at(pred.position, mode, k as f64 * p.prediction_dt))
        .collect()
}

fn horizon(p: &ToolParams, n: usize) -> String {
    num(n as f64 * p.prediction_dt)
}

fn trajectory_line(p: &ToolParams, pred: &Prediction) -> String {
    let pts = future(p, pred);
    if pts.is_empty() {
        return format!(
            "- {} (id {}): no predicted future",
            pred.category, pred.object_id
        );
    }
    let list: Vec<String> = pts
        .iter()
        .map(|v| point(p.text_frame.to_text(*v)))
        .collect();
    format!(
        "- {} (id {}): future waypoints in {} s: [{}]",
        pred.category,
        pred.object_id,
        horizon(p, pts.len()),
        list.join(", ")
    )
}

fn trajectory_json(p: &ToolParams, pred: &Prediction) -> Value {
    let f = p.text_frame;
    let pos = f.to_text(pred.position);
    let pts: Vec<Value> = future(p, pred)
        .iter()
        .map(|v| {
            let t = f.to_text(*v);
            json!([round2(t[0]), round2(t[1])])
        })
        .collect();
    json!({
        "id": pred.object_id,
        "category": pred.category,
        "position": [round2(pos[0]), round2(pos[1])],
        "confidence": pred.best().map_or(0.0, |m| round2(m.confidence)),
        "waypoints": pts,
        "dt": p.prediction_dt,
    })
}

fn report(
    frame: &Frame,
    p: &ToolParams,
    header: &str,
    what: &str,
    select: impl Fn(&Prediction) -> bool,
) -> ToolOutput {
    let Some(preds) = frame.predictions.as_ref() else {
        return ToolOutput::unavailable("predictions");
    };
    let chosen: Vec<&Prediction> = preds.iter().filter(|x| select(x)).collect();
    ToolOutput::listing(
        &chosen,
        header,
        format!("None: no predicted object {what}."),
        |x| trajectory_line(p, x),
        |x| trajectory_json(p, x),
    )
}

/// Future of the objects ahead in the ego lane (same window as the leading detection).
pub fn get_leading_object_future_trajectory(frame: &Frame, p: &ToolParams) -> ToolOutput {
    let what = format!(
        "ahead in the ego lane (within {} m laterally, 0 to {} m ahead)",
        num(p.leading_half_width),
        num(p.leading_length)
    );
    report(
        frame,
        p,
        "Leading object future trajectories:",
        &what,
        |x| in_leading(p, x.position),
    )
}

/// Futures of the objects with these ids; unknown ids are named in the text.
pub fn get_future_trajectories_for_specific_objects(
    frame: &Frame,
    p: &ToolParams,
    ids: &[u32],
) -> ToolOutput {
    let Some(_) = frame.predictions.as_ref() else {
        return ToolOutput::unavailable("predictions");
    };
    let mut text = String::from("Future trajectories of specific objects:");
    let mut objects = Vec::new();
    let mut missing = Vec::new();
    for id in ids {
        text.push('\n');
        match frame.prediction(*id) {
            Some(pred) => {
                text.push_str(&trajectory_line(p, pred));
                objects.push(trajectory_json(p, pred));
            }
            None => {
                text.push_str(&format!("- id {id}: no such object"));
                missing.push(*id);
            }
        }
    }
    ToolOutput {
        text,
        json: json!({"objects": objects, "unknown_ids": missing}),
    }
}

/// Futures of the objects in a text-frame rectangle: any waypoint (or only the current
/// centre, by parameter) inside, bounds inclusive.
pub fn get_future_trajectories_in_range(frame: &Frame, p: &ToolParams, r: TextRange) -> ToolOutput {
    let f = p.text_frame;
    let header = format!("Future trajectories in {}:", r.describe());
    let what = format!("in {}", r.describe());
    report(frame, p, &header, &what, |x| {
        r.contains(f.to_text(x.position))
            || (p.range_filter == RangeFilter::AnyWaypoint
                && future(p, x).iter().any(|w| r.contains(f.to_text(*w))))
    })
}

/// The waypoint of each listed object at `timestep` x dt seconds (timestep from 1).
pub fn get_future_waypoint_of_specific_objects_at_timestep(
    frame: &Frame,
    p: &ToolParams,
    ids: &[u32],
    timestep: usize,
) -> ToolOutput {
    let Some(_) = frame.predictions.as_ref() else {
        return ToolOutput::unavailable("predictions");
    };
    let t = timestep as f64 * p.prediction_dt;
    let mut text = format!("Future waypoints of specific objects at {} s:", num(t));
    let mut objects = Vec::new();
    let mut missing = Vec::new();
    for id in ids {
        text.push('\n');
        let Some(pred) = frame.prediction(*id) else {
            text.push_str(&format!("- id {id}: no such object"));
            missing.push(*id);
            continue;
        };
        match pred.best().and_then(|m| position_at(pred.position, m, t)) {
            Some(w) => {
                let tw = p.text_frame.to_text(w);
                text.push_str(&format!("- {} (id {id}): {}", pred.category, point(tw)));
                objects.push(json!({"id": id, "category": pred.category,
                    "waypoint": [round2(tw[0]), round2(tw[1])]}));
            }
            None => {
                text.push_str(&format!(
                    "- {} (id {id}): no prediction at {} s",
                    pred.category,
                    num(t)
                ));
                objects.push(json!({"id": id, "category": pred.category, "waypoint": null}));
            }
        }
    }
    ToolOutput {
        text,
        json: json!({"time": round2(t), "timestep": timestep, "objects": objects, "unknown_ids": missing}),
    }
}

/// Futures of every predicted object.
pub fn get_all_future_trajectories(frame: &Frame, p: &ToolParams) -> ToolOutput {
    report(
        frame,
        p,
        "Future trajectories of all objects:",
        "in this frame",
        |_| true,
    )
}
