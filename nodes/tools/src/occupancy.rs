//! Occupancy module: the occupancy forecast at locations, and the collision check of a
//! planned trajectory (ego box against occupied cells and predicted object boxes), which
//! the planner's self-reflection calls directly.

use nalgebra::{Isometry2, Vector2};
use parry2d::shape::Cuboid;
use serde::Serialize;
use serde_json::json;

use crate::frame::{Frame, Vec2};
use crate::grid::Grid;
use crate::params::{CollisionParams, ToolParams};
use crate::prediction::position_at;
use crate::textframe::{num, point, round2};
use crate::ToolOutput;

/// Occupancy of text-frame `locations` in forecast frame `timestep` (an index into the
/// forecast; the caller has checked it against [`crate::registry`]'s bounds, and this
/// function checks it against the frame).
pub fn get_occupancy_at_locations_for_timestep(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
    timestep: usize,
) -> ToolOutput {
    let Some(occ) = frame.occupancy.as_ref() else {
        return ToolOutput::unavailable("occupancy forecast");
    };
    let (Some(grid), Some(t)) = (occ.grids.get(timestep), occ.times.get(timestep)) else {
        let last = occ.times.len().saturating_sub(1);
        return ToolOutput {
            text: format!(
                "None: this frame has occupancy only for timesteps 0 to {last} ({} to {} s).",
                num(occ.times.first().copied().unwrap_or(0.0)),
                num(occ.times.last().copied().unwrap_or(0.0))
            ),
            json: json!({"available": false, "timesteps": occ.times.len()}),
        };
    };
    let thr = p.collision.occupied_threshold as f32;
    let mut text = format!("Occupancy at {} s (timestep {timestep}):", num(*t));
    let mut out = Vec::new();
    for loc in locations {
        let pos = p.text_frame.from_text(*loc);
        let v = grid.at(pos, p.grid_offset_cells);
        let (state, occupied) = match v {
            None => ("is outside the occupancy grid", None),
            Some(v) if v.is_nan() => ("has unknown occupancy", None),
            Some(v) if v > thr => ("is occupied", Some(true)),
            Some(_) => ("is not occupied", Some(false)),
        };
        text.push_str(&format!("\nLocation {} {state}", point(*loc)));
        out.push(json!({
            "location": [round2(loc[0]), round2(loc[1])],
            "occupied": occupied,
            "probability": v.filter(|v| !v.is_nan()).map(|v| round2(f64::from(v))),
        }));
    }
    ToolOutput {
        text,
        json: json!({"time": round2(*t), "timestep": timestep, "locations": out}),
    }
}

/// Collision result of one planned waypoint.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepCollision {
    /// Waypoint index, from 0.
    pub index: usize,
    /// Seconds from now.
    pub time: f64,
    /// Waypoint in base_link.
    pub position: Vec2,
    /// Occupied cells under the (margin-grown) ego box.
    pub occupied_cells: usize,
    /// Ids of objects whose predicted box comes closer than the margin.
    pub objects: Vec<u32>,
    /// Whether this waypoint counts as a collision under the parameters.
    pub flagged: bool,
}

/// Collision check of a whole planned trajectory.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CollisionReport {
    /// One entry per waypoint.
    pub steps: Vec<StepCollision>,
    /// Whether the frame had an occupancy forecast to check against.
    pub occupancy_checked: bool,
    /// Whether the frame had detections to check against.
    pub objects_checked: bool,
}

impl CollisionReport {
    /// Whether any waypoint is flagged.
    pub fn collides(&self) -> bool {
        self.steps.iter().any(|s| s.flagged)
    }
}

/// Heading of waypoint `i` of `traj`: direction from the previous point (the ego at the
/// origin for the first), forward when it did not move.
fn heading(traj: &[Vec2], i: usize) -> f64 {
    let prev = if i == 0 { Vec2::default() } else { traj[i - 1] };
    let (dx, dy) = (traj[i].x - prev.x, traj[i].y - prev.y);
    if dx.hypot(dy) < 1e-3 {
        if i > 0 {
            heading(traj, i - 1)
        } else {
            0.0
        }
    } else {
        dy.atan2(dx)
    }
}

/// Occupied cells whose centre lies within the ego box grown by `margin` on every side.
fn occupied_under(
    grid: &Grid,
    centre: Vec2,
    yaw: f64,
    half_l: f64,
    half_w: f64,
    thr: f32,
) -> usize {
    let meta = grid.meta();
    let (s, c) = yaw.sin_cos();
    // cell-index bounds of the box's axis-aligned hull, in the grid's own axes
    let r = half_l.hypot(half_w);
    let (gs, gc) = meta.origin_yaw.sin_cos();
    let dx = centre.x - meta.origin.x;
    let dy = centre.y - meta.origin.y;
    let gx = (gc * dx + gs * dy) / meta.resolution;
    let gy = (-gs * dx + gc * dy) / meta.resolution;
    let rc = r / meta.resolution;
    let lo = |v: f64| (v - rc - 1.0).floor().max(0.0) as usize;
    let hi = |v: f64, n: usize| ((v + rc + 1.0).ceil().max(0.0) as usize).min(n);
    let (c0, c1) = (lo(gx), hi(gx, meta.width));
    let (r0, r1) = (lo(gy), hi(gy, meta.height));
    let mut n = 0;
    for row in r0..r1 {
        for col in c0..c1 {
            let v = grid.at_cell(col, row);
            if v.is_nan() || v <= thr {
                continue;
            }
            let q = meta.centre_of(col, row);
            let (qx, qy) = (q.x - centre.x, q.y - centre.y);
            let along = c * qx + s * qy;
            let across = -s * qx + c * qy;
            if along.abs() <= half_l && across.abs() <= half_w {
                n += 1;
            }
        }
    }
    n
}

/// Checks every waypoint of `trajectory` (base_link; waypoint i at (i+1) dt seconds)
/// against the occupancy forecast and against the predicted boxes of every detected
/// object (objects without a prediction stay where they are).
///
/// ```
/// use agent_driver_tools::{frame::{Frame, Object, Vec2}, occupancy::check_collision, params::CollisionParams};
/// let car = Object { id: 1, category: "car".into(), position: Vec2::new(5.0, 0.0), yaw: 0.0,
///     length: 4.5, width: 1.9, velocity: Vec2::default() };
/// let frame = Frame { objects: Some(vec![car]), ..Frame::default() };
/// let plan = [Vec2::new(1.0, 0.0), Vec2::new(2.0, 0.0)];
/// let report = check_collision(&frame, &plan, &CollisionParams::default());
/// assert!(report.collides());
/// ```
pub fn check_collision(
    frame: &Frame,
    trajectory: &[Vec2],
    cp: &CollisionParams,
) -> CollisionReport {
    let margin = cp.safety_margin;
    let ego_half_l = cp.ego_length / 2.0;
    let ego_half_w = cp.ego_width / 2.0;
    let ego_shape = Cuboid::new(Vector2::new(ego_half_l as f32, ego_half_w as f32));
    let thr = cp.occupied_threshold as f32;

    // Object boxes with their sizes, once.
    struct Body<'a> {
        id: u32,
        shape: Cuboid,
        radius: f64,
        yaw: f64,
        now: Vec2,
        mode: Option<&'a crate::frame::Mode>,
    }
    let bodies: Vec<Body> = frame
        .objects
        .iter()
        .flatten()
        .filter(|o| o.position.is_finite() && o.length > 0.0 && o.width > 0.0)
        .map(|o| {
            let pred = frame.prediction(o.id);
            Body {
                id: o.id,
                shape: Cuboid::new(Vector2::new(o.length as f32 / 2.0, o.width as f32 / 2.0)),
                radius: (o.length / 2.0).hypot(o.width / 2.0),
                yaw: o.yaw,
                now: o.position,
                mode: pred.and_then(|p| p.best()),
            }
        })
        .collect();
    let ego_radius = ego_half_l.hypot(ego_half_w);

    let mut steps = Vec::with_capacity(trajectory.len());
    for (i, wp) in trajectory.iter().enumerate() {
        let t = (i + 1) as f64 * cp.waypoint_dt;
        let yaw = if cp.box_follows_heading {
            heading(trajectory, i)
        } else {
            0.0
        };
        let (s, c) = yaw.sin_cos();
        let centre = Vec2::new(
            wp.x + c * cp.ego_centre_forward_offset,
            wp.y + s * cp.ego_centre_forward_offset,
        );
        let occupied_cells = match (&frame.occupancy, wp.is_finite()) {
            (Some(occ), true) => occ
                .index_at(t, cp.hold_last_occupancy)
                .and_then(|k| occ.grids.get(k))
                .map_or(0, |g| {
                    occupied_under(
                        g,
                        centre,
                        yaw,
                        ego_half_l + margin,
                        ego_half_w + margin,
                        thr,
                    )
                }),
            _ => 0,
        };
        let mut objects = Vec::new();
        if centre.is_finite() {
            let ego_iso =
                Isometry2::new(Vector2::new(centre.x as f32, centre.y as f32), yaw as f32);
            for b in &bodies {
                let at = match b.mode {
                    Some(m) => position_at(b.now, m, t).or_else(|| m.waypoints.last().copied()),
                    None => Some(b.now),
                };
                let Some(at) = at.filter(|v| v.is_finite()) else {
                    continue;
                };
                // cheap reject before the exact box distance
                if at.distance(centre) > ego_radius + b.radius + margin {
                    continue;
                }
                let iso = Isometry2::new(Vector2::new(at.x as f32, at.y as f32), b.yaw as f32);
                let d = parry2d::query::distance(&ego_iso, &ego_shape, &iso, &b.shape)
                    .map(f64::from)
                    .unwrap_or(f64::INFINITY);
                // touching (d = 0) with a zero margin is no collision; overlap is
                let hit = if margin > 0.0 {
                    d < margin
                } else {
                    d <= 0.0 && overlaps(&ego_iso, &ego_shape, &iso, &b.shape)
                };
                if hit {
                    objects.push(b.id);
                }
            }
        }
        let occ_hit = occupied_cells > 0;
        let obj_hit = !objects.is_empty();
        let flagged = if cp.require_both {
            occ_hit && obj_hit
        } else {
            occ_hit || obj_hit
        };
        steps.push(StepCollision {
            index: i,
            time: t,
            position: *wp,
            occupied_cells,
            objects,
            flagged,
        });
    }
    CollisionReport {
        steps,
        occupancy_checked: frame.occupancy.is_some(),
        objects_checked: frame.objects.is_some(),
    }
}

/// Whether two boxes overlap by more than touching.
fn overlaps(a: &Isometry2<f32>, sa: &Cuboid, b: &Isometry2<f32>, sb: &Cuboid) -> bool {
    match parry2d::query::contact(a, sa, b, sb, 0.0) {
        Ok(Some(c)) => c.dist < -1e-4,
        _ => false,
    }
}

/// The tool form of [`check_collision`]: text-frame trajectory in, text per flagged waypoint out.
pub fn check_collision_for_planned_trajectory(
    frame: &Frame,
    p: &ToolParams,
    trajectory: &[[f64; 2]],
) -> ToolOutput {
    let f = p.text_frame;
    let traj: Vec<Vec2> = trajectory.iter().map(|t| f.from_text(*t)).collect();
    let report = check_collision(frame, &traj, &p.collision);
    let mut text = String::new();
    if !report.occupancy_checked && !report.objects_checked {
        return ToolOutput::unavailable("occupancy forecast and detections");
    }
    for s in report.steps.iter().filter(|s| s.flagged) {
        if !text.is_empty() {
            text.push('\n');
        }
        let mut why = Vec::new();
        if s.occupied_cells > 0 {
            why.push("occupied space".to_string());
        }
        for id in &s.objects {
            let cat = frame.object(*id).map_or("object", |o| o.category.as_str());
            why.push(format!("{cat} (id {id})"));
        }
        text.push_str(&format!(
            "Waypoint {} {} at {} s collides with {}",
            s.index + 1,
            point(f.to_text(s.position)),
            num(s.time),
            why.join(", ")
        ));
    }
    if text.is_empty() {
        text = format!(
            "No collision: the planned trajectory keeps the {} m safety margin.",
            num(p.collision.safety_margin)
        );
    }
    let mut missing = Vec::new();
    if !report.occupancy_checked {
        missing.push("occupancy");
    }
    if !report.objects_checked {
        missing.push("detections");
    }
    if !missing.is_empty() {
        text.push_str(&format!(
            " (not checked: no {} in this frame)",
            missing.join(" or ")
        ));
    }
    let steps: Vec<_> = report
        .steps
        .iter()
        .map(|s| {
            let t = f.to_text(s.position);
            json!({"waypoint": s.index + 1, "time": round2(s.time),
                "position": [round2(t[0]), round2(t[1])],
                "occupied_cells": s.occupied_cells, "objects": s.objects, "collides": s.flagged})
        })
        .collect();
    ToolOutput {
        text,
        json: json!({"collides": report.collides(), "steps": steps,
            "occupancy_checked": report.occupancy_checked, "objects_checked": report.objects_checked}),
    }
}
