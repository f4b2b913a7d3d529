//! Map module: drivable area, lane categories, distances to the shoulder (the `boundary`
//! layer) and to lane dividers, and the nearest pedestrian crossing.

use serde_json::{json, Value};

use crate::frame::{layer, Frame, MapLayers, Vec2};
use crate::grid::Grid;
use crate::params::ToolParams;
use crate::textframe::{forward, num, point, round2};
use crate::ToolOutput;

fn map_or_none(frame: &Frame) -> Result<&MapLayers, ToolOutput> {
    frame
        .map
        .as_ref()
        .ok_or_else(|| ToolOutput::unavailable("map"))
}

fn layer_or_none<'a>(m: &'a MapLayers, name: &str) -> Result<&'a Grid, ToolOutput> {
    m.get(name).ok_or_else(|| ToolOutput {
        text: format!("None: the map of this frame has no {name} layer."),
        json: json!({"available": false, "missing_layer": name}),
    })
}

/// Drivability of one base_link point: Some(true/false), None when unknown, Err outside.
fn drivable(g: &Grid, p: &ToolParams, pos: Vec2) -> Result<Option<bool>, ()> {
    match g.at(pos, p.grid_offset_cells) {
        None => Err(()),
        Some(v) if v.is_nan() => Ok(None),
        Some(v) => Ok(Some(f64::from(v) > p.drivable_threshold)),
    }
}

fn drivable_phrase(d: Result<Option<bool>, ()>) -> (&'static str, Value) {
    match d {
        Err(()) => ("is outside the map", Value::Null),
        Ok(None) => ("has unknown drivability", Value::Null),
        Ok(Some(true)) => ("is drivable", Value::Bool(true)),
        Ok(Some(false)) => ("is not drivable", Value::Bool(false)),
    }
}

/// Whether each text-frame location is drivable.
pub fn get_drivable_at_locations(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
) -> ToolOutput {
    let g = match map_or_none(frame).and_then(|m| layer_or_none(m, layer::DRIVABLE)) {
        Ok(g) => g,
        Err(o) => return o,
    };
    let mut text = String::from("Drivable information:");
    let mut out = Vec::new();
    for loc in locations {
        let (phrase, v) = drivable_phrase(drivable(g, p, p.text_frame.from_text(*loc)));
        text.push_str(&format!("\nLocation {} {phrase}", point(*loc)));
        out.push(json!({"location": [round2(loc[0]), round2(loc[1])], "drivable": v}));
    }
    ToolOutput {
        text,
        json: json!({"locations": out}),
    }
}

/// Whether every waypoint of a planned trajectory is drivable; lists those that are not.
pub fn check_drivable_of_planned_trajectory(
    frame: &Frame,
    p: &ToolParams,
    trajectory: &[[f64; 2]],
) -> ToolOutput {
    let g = match map_or_none(frame).and_then(|m| layer_or_none(m, layer::DRIVABLE)) {
        Ok(g) => g,
        Err(o) => return o,
    };
    let mut lines = Vec::new();
    let mut out = Vec::new();
    for (i, loc) in trajectory.iter().enumerate() {
        let d = drivable(g, p, p.text_frame.from_text(*loc));
        let (phrase, v) = drivable_phrase(d);
        if d != Ok(Some(true)) {
            lines.push(format!("Waypoint {} {} {phrase}", i + 1, point(*loc)));
        }
        out.push(
            json!({"waypoint": i + 1, "location": [round2(loc[0]), round2(loc[1])], "drivable": v}),
        );
    }
    let all = lines.is_empty();
    let text = if all {
        format!(
            "All {} waypoints of the planned trajectory are drivable.",
            trajectory.len()
        )
    } else {
        lines.join("\n")
    };
    ToolOutput {
        text,
        json: json!({"all_drivable": all, "waypoints": out}),
    }
}

/// The lane layers and the category names the text uses for them.
const LANE_LAYERS: [(&str, &str); 3] = [
    (layer::LANE_DIVIDER, "divider"),
    (layer::PED_CROSSING, "ped_crossing"),
    (layer::BOUNDARY, "boundary"),
];

/// Lane categories present at each location, optionally with their probabilities.
pub fn get_lane_category_at_locations(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
    return_prob: bool,
) -> ToolOutput {
    let m = match map_or_none(frame) {
        Ok(m) => m,
        Err(o) => return o,
    };
    let present: Vec<(&Grid, &str)> = LANE_LAYERS
        .iter()
        .filter_map(|(l, name)| m.get(l).map(|g| (g, *name)))
        .collect();
    let missing: Vec<&str> = LANE_LAYERS
        .iter()
        .filter(|(l, _)| m.get(l).is_none())
        .map(|(l, _)| *l)
        .collect();
    if present.is_empty() {
        return ToolOutput {
            text: "None: the map of this frame has no lane layers.".into(),
            json: json!({"available": false, "missing_layers": missing}),
        };
    }
    let mut text = String::from("Lane category information:");
    let mut out = Vec::new();
    for loc in locations {
        let pos = p.text_frame.from_text(*loc);
        let mut cats = Vec::new();
        let mut outside = true;
        for (g, name) in &present {
            if let Some(v) = g.at(pos, p.grid_offset_cells) {
                outside = false;
                if f64::from(v) > p.lane_threshold {
                    cats.push((*name, f64::from(v)));
                }
            }
        }
        let line = if outside {
            format!("Location {} is outside the map", point(*loc))
        } else if cats.is_empty() {
            format!("Location {} has no lane category", point(*loc))
        } else {
            let names: Vec<&str> = cats.iter().map(|c| c.0).collect();
            let mut s = format!(
                "Location {} has lane category {}",
                point(*loc),
                names.join(", ")
            );
            if return_prob {
                let probs: Vec<String> = cats.iter().map(|c| num(c.1)).collect();
                s.push_str(&format!(" with probability {}", probs.join(", ")));
            }
            s
        };
        text.push('\n');
        text.push_str(&line);
        let cat_json: Vec<Value> = cats
            .iter()
            .map(|(n, v)| {
                if return_prob {
                    json!({"category": n, "probability": round2(*v)})
                } else {
                    json!({"category": n})
                }
            })
            .collect();
        out.push(json!({"location": [round2(loc[0]), round2(loc[1])],
            "outside_map": outside, "categories": cat_json}));
    }
    if !missing.is_empty() {
        text.push_str(&format!("\n(the map has no {} layer)", missing.join(", ")));
    }
    ToolOutput {
        text,
        json: json!({"locations": out, "missing_layers": missing}),
    }
}

/// Lateral distance from `pos` to the nearest cell of `g` on each side (left, right),
/// searched in a band from `lane_window_back` behind to `lane_window_front` ahead;
/// `None` when the search leaves the map or passes `lane_search_max`.
pub fn side_distances(g: &Grid, p: &ToolParams, pos: Vec2) -> (Option<f64>, Option<f64>) {
    let res = g.meta().resolution;
    let thr = p.lane_threshold as f32;
    let max_k = (p.lane_search_max / res).ceil() as usize;
    let back = (p.lane_window_back / res).round() as i64;
    let front = (p.lane_window_front / res).round() as i64;
    // left is +y in base_link, right is -y
    let search = |dir: f64| -> Option<f64> {
        for k in 0..=max_k {
            let lat = dir * k as f64 * res;
            let mut inside = false;
            for f in -back..=front {
                let q = Vec2::new(pos.x + f as f64 * res, pos.y + lat);
                if let Some(v) = g.at(q, p.grid_offset_cells) {
                    inside = true;
                    if v > thr {
                        return Some(k as f64 * res);
                    }
                }
            }
            if !inside {
                return None;
            }
        }
        None
    };
    (search(1.0), search(-1.0))
}

fn dist_text(d: Option<f64>) -> String {
    d.map_or("uncertain".to_string(), |d| format!("{} m", num(d)))
}

fn distances(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
    layer_name: &str,
    thing: &str,
    current: bool,
) -> ToolOutput {
    let g = match map_or_none(frame).and_then(|m| layer_or_none(m, layer_name)) {
        Ok(g) => g,
        Err(o) => return o,
    };
    let mut lines = Vec::new();
    let mut out = Vec::new();
    for loc in locations {
        let pos = p.text_frame.from_text(*loc);
        let subject = if current {
            "Current ego-vehicle".to_string()
        } else {
            format!("Location {}", point(*loc))
        };
        if g.at(pos, p.grid_offset_cells).is_none() {
            lines.push(format!("{subject} is outside the map"));
            out.push(
                json!({"location": [round2(loc[0]), round2(loc[1])], "outside_map": true,
                "left": null, "right": null}),
            );
            continue;
        }
        let (l, r) = side_distances(g, p, pos);
        lines.push(format!(
            "{subject} distance to left {thing} is {} and right {thing} is {}",
            dist_text(l),
            dist_text(r)
        ));
        out.push(
            json!({"location": [round2(loc[0]), round2(loc[1])], "outside_map": false,
            "left": l.map(round2), "right": r.map(round2)}),
        );
    }
    ToolOutput {
        text: lines.join("\n"),
        json: json!({"locations": out}),
    }
}

/// Distances to the left and right shoulder (boundary layer) at each location.
pub fn get_distance_to_shoulder_at_locations(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
) -> ToolOutput {
    distances(frame, p, locations, layer::BOUNDARY, "shoulder", false)
}

/// Distances to the left and right shoulder at the ego.
pub fn get_current_shoulder(frame: &Frame, p: &ToolParams) -> ToolOutput {
    distances(frame, p, &[[0.0, 0.0]], layer::BOUNDARY, "shoulder", true)
}

/// Distances to the left and right lane divider at each location.
pub fn get_distance_to_lane_divider_at_locations(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
) -> ToolOutput {
    distances(
        frame,
        p,
        locations,
        layer::LANE_DIVIDER,
        "lane divider",
        false,
    )
}

/// Distances to the left and right lane divider at the ego.
pub fn get_current_lane_divider(frame: &Frame, p: &ToolParams) -> ToolOutput {
    distances(
        frame,
        p,
        &[[0.0, 0.0]],
        layer::LANE_DIVIDER,
        "lane divider",
        true,
    )
}

/// The nearest pedestrian-crossing cell level with or ahead of the ego.
pub fn get_nearest_pedestrian_crossing(frame: &Frame, p: &ToolParams) -> ToolOutput {
    let g = match map_or_none(frame).and_then(|m| layer_or_none(m, layer::PED_CROSSING)) {
        Ok(g) => g,
        Err(o) => return o,
    };
    let thr = p.lane_threshold as f32;
    let meta = g.meta();
    let half = meta.resolution / 2.0;
    let best = g
        .cells_above(thr)
        .map(|(c, r)| meta.centre_of(c, r))
        // a cell whose span reaches the ego's position counts as level
        .filter(|q| forward(*q) + half > 0.0)
        .map(|q| (q.x.hypot(q.y), q))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match best {
        None => ToolOutput {
            text: "None: no pedestrian crossing ahead.".into(),
            json: json!({"crossing": null}),
        },
        Some((d, q)) => {
            let t = p.text_frame.to_text(q);
            ToolOutput {
                text: format!(
                    "The nearest pedestrian crossing is at {}, {} m away",
                    point(t),
                    num(d)
                ),
                json: json!({"crossing": [round2(t[0]), round2(t[1])], "distance": round2(d)}),
            }
        }
    }
}
