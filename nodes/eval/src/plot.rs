//! Bird's-eye-view PNGs, one per scene and run, so a person can see why a frame collided.
//!
//! Each keyframe is one panel in its own `base_link` (forward up, left to the left),
//! 15 m behind to 45 m ahead and 30 m to either side, 4 px per metre. Layers, bottom to
//! top: BEV map (drivable light grey, crossings yellow, dividers grey, boundaries dark),
//! ground-truth occupancy of the 6 steps (vehicles orange, pedestrians magenta),
//! detections (blue boxes, pedestrians purple), the most likely predicted path of each
//! object (cyan), the ground-truth future (green), the plan before reflection (dashed
//! orange) and after (red). The ego box the metric uses is drawn at the origin (black),
//! red where a counted collision happens (either convention) and grey where the
//! ground-truth trajectory itself collides (excluded steps). The panel border is red for
//! a frame with a counted collision, orange for a missing plan, grey otherwise; the
//! frame index is printed top left. No fonts are needed: digits are drawn as 3 x 5 blocks.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use agent_driver_bag::{BagReader, MessageFilter};
use agent_driver_interfaces::agent_driver_msgs::msg::BevMap;
use agent_driver_interfaces::autoware_perception_msgs::msg::{
    DetectedObjects, ObjectClassification, PredictedObjects,
};
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, StrokeDash, Transform};

use crate::geometry::{Occupancy, Waypoints, EGO_FORWARD_SHIFT, EGO_LENGTH, EGO_WIDTH, STEPS};
use crate::metric::{FrameResult, FrameStatus, RunKind};
use crate::report::Report;
use crate::scenario::{stamp_ns, yaw_of, PlanSet, Scenario};
use crate::EvalError;
use agent_driver_interfaces::topics;

const PX_PER_M: f32 = 4.0;
const BEHIND_M: f32 = 15.0;
const AHEAD_M: f32 = 45.0;
const SIDE_M: f32 = 30.0;
const PANEL: u32 = ((BEHIND_M + AHEAD_M) * PX_PER_M) as u32;
const GAP: u32 = 6;
const COLUMNS: usize = 6;
const PEDESTRIAN_LABEL: u8 = 7;

/// What the plots show of one keyframe beyond the scores.
#[derive(Default)]
struct Perception {
    map: Vec<(String, Occupancy)>,
    /// (x, y, yaw, length, width, pedestrian)
    boxes: Vec<(f64, f64, f64, f64, f64, bool)>,
    paths: Vec<Vec<[f64; 2]>>,
}

fn read_perception(
    bag: &Path,
    stamps: &BTreeSet<i64>,
) -> Result<BTreeMap<i64, Perception>, EvalError> {
    let reader = BagReader::open(bag)?;
    let mut out: BTreeMap<i64, Perception> = BTreeMap::new();
    let filter =
        MessageFilter::new().topics([topics::DETECTIONS, topics::PREDICTIONS, topics::BEV_MAP]);
    for m in reader.messages_filtered(&filter) {
        // A perception message that does not decode only costs its layer in the picture.
        match &*m.topic {
            topics::DETECTIONS => {
                let Ok(msg) = m.decode::<DetectedObjects>() else {
                    continue;
                };
                let t = stamp_ns(&msg.header.stamp);
                if !stamps.contains(&t) {
                    continue;
                }
                let p = out.entry(t).or_default();
                for o in &msg.objects {
                    let pose = &o.kinematics.pose_with_covariance.pose;
                    let d = &o.shape.dimensions;
                    p.boxes.push((
                        pose.position.x,
                        pose.position.y,
                        yaw_of(&pose.orientation),
                        d.x,
                        d.y,
                        best_label(&o.classification) == Some(PEDESTRIAN_LABEL),
                    ));
                }
            }
            topics::PREDICTIONS => {
                let Ok(msg) = m.decode::<PredictedObjects>() else {
                    continue;
                };
                let t = stamp_ns(&msg.header.stamp);
                if !stamps.contains(&t) {
                    continue;
                }
                let p = out.entry(t).or_default();
                for o in &msg.objects {
                    let k = &o.kinematics;
                    let best = k
                        .predicted_paths
                        .iter()
                        .max_by(|a, b| a.confidence.total_cmp(&b.confidence));
                    if let Some(path) = best {
                        let start = &k.initial_pose_with_covariance.pose.position;
                        let mut line = vec![[start.x, start.y]];
                        line.extend(path.path.iter().map(|q| [q.position.x, q.position.y]));
                        p.paths.push(line);
                    }
                }
            }
            topics::BEV_MAP => {
                let Ok(msg) = m.decode::<BevMap>() else {
                    continue;
                };
                let t = stamp_ns(&msg.header.stamp);
                if !stamps.contains(&t) {
                    continue;
                }
                let p = out.entry(t).or_default();
                for layer in &msg.layers {
                    if let Ok(occ) = Occupancy::from_grid_above(&layer.grid, 50) {
                        p.map.push((layer.name.clone(), occ));
                    }
                }
            }
            _ => {}
        }
    }
    Ok(out)
}

fn best_label(c: &[ObjectClassification]) -> Option<u8> {
    c.iter()
        .max_by(|a, b| a.probability.total_cmp(&b.probability))
        .map(|c| c.label)
}

/// File-name-safe form of a name.
fn safe(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with('.') {
        format!("_{s}")
    } else {
        s
    }
}

/// Writes `DIR/<run>/<scene>.png` for every planner run (or, without one, for the
/// constant-velocity baseline). Returns the files written.
pub fn plot_scenes(
    bag: &Path,
    scenario: &Scenario,
    report: &Report,
    plan_sets: &[(String, PlanSet)],
    dir: &Path,
) -> Result<Vec<PathBuf>, EvalError> {
    let stamps: BTreeSet<i64> = scenario.frames.iter().map(|f| f.stamp_ns).collect();
    let perception = read_perception(bag, &stamps)?;
    let mut runs: Vec<_> = report
        .runs
        .iter()
        .filter(|r| r.run.kind == RunKind::Planner)
        .collect();
    if runs.is_empty() {
        runs = report
            .runs
            .iter()
            .filter(|r| r.run.name == crate::Baseline::ConstantVelocity.name())
            .collect();
    }
    let empty = PlanSet::default();
    let mut written = Vec::new();
    for r in runs {
        let plans = plan_sets
            .iter()
            .find(|(n, _)| *n == r.run.name)
            .map_or(&empty, |(_, p)| p);
        let out_dir = dir.join(safe(&r.run.name));
        std::fs::create_dir_all(&out_dir)
            .map_err(|e| EvalError::Output(format!("{}: {e}", out_dir.display())))?;
        let results: BTreeMap<i64, &FrameResult> =
            r.run.frames.iter().map(|f| (f.stamp_ns, f)).collect();
        let mut scenes: Vec<(&str, Vec<usize>)> = Vec::new();
        for (i, f) in scenario.frames.iter().enumerate() {
            match scenes.last_mut() {
                Some((tok, v)) if *tok == f.scene_token => v.push(i),
                _ => scenes.push((&f.scene_token, vec![i])),
            }
        }
        for (token, idx) in scenes {
            let cols = idx.len().min(COLUMNS) as u32;
            let rows = idx.len().div_ceil(COLUMNS) as u32;
            let mut image = Pixmap::new(cols * (PANEL + GAP) + GAP, rows * (PANEL + GAP) + GAP)
                .ok_or_else(|| EvalError::Output("plot too large".into()))?;
            image.fill(Color::WHITE);
            for (n, &i) in idx.iter().enumerate() {
                let frame = &scenario.frames[i];
                let Some(result) = results.get(&frame.stamp_ns) else {
                    continue;
                };
                let before = plans
                    .plans
                    .get(&frame.stamp_ns)
                    .map(|p| p.before_reflection.clone())
                    .unwrap_or_default();
                let panel = draw_panel(frame, result, &before, perception.get(&frame.stamp_ns))?;
                let (c, rw) = ((n % COLUMNS) as u32, (n / COLUMNS) as u32);
                copy_panel(
                    &mut image,
                    &panel,
                    GAP + c * (PANEL + GAP),
                    GAP + rw * (PANEL + GAP),
                );
            }
            let file = out_dir.join(format!("{}.png", safe(token)));
            image
                .save_png(&file)
                .map_err(|e| EvalError::Output(format!("{}: {e}", file.display())))?;
            written.push(file);
        }
    }
    Ok(written)
}

/// Copies an opaque panel into the sheet (a plain row copy; the sheet always has room).
fn copy_panel(image: &mut Pixmap, panel: &Pixmap, x: u32, y: u32) {
    let iw = image.width() as usize;
    let pw = panel.width() as usize;
    let src = panel.data();
    let dst = image.data_mut();
    for row in 0..panel.height() as usize {
        let d = ((y as usize + row) * iw + x as usize) * 4;
        dst[d..d + pw * 4].copy_from_slice(&src[row * pw * 4..(row + 1) * pw * 4]);
    }
}

/// base_link metres to panel pixels (forward up, left to the left).
fn px(x: f64, y: f64) -> (f32, f32) {
    (
        (SIDE_M - y as f32) * PX_PER_M,
        (AHEAD_M - x as f32) * PX_PER_M,
    )
}

fn paint(r: u8, g: u8, b: u8, a: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(r, g, b, a);
    p.anti_alias = true;
    p
}

fn fill_cells(pm: &mut Pixmap, occ: &Occupancy, rgba: [u8; 4]) {
    // Cells are blended straight into the pixels: thousands of tiny rectangles per panel
    // would go through tiny-skia's pipeline one by one otherwise.
    let size = (occ.geometry.resolution as f32 * PX_PER_M).max(1.0);
    for (r, c) in occ.occupied_cells() {
        let (x, y) = occ.geometry.centre_of(r, c);
        let (u, v) = px(x, y);
        blend_rect(pm, u - size / 2.0, v - size / 2.0, size, rgba);
    }
}

/// Source-over blend of a square of colour `rgba` (not premultiplied) into the pixmap.
fn blend_rect(pm: &mut Pixmap, x: f32, y: f32, size: f32, rgba: [u8; 4]) {
    let (w, h) = (pm.width() as i64, pm.height() as i64);
    let (x0, y0) = ((x.round() as i64).max(0), (y.round() as i64).max(0));
    let (x1, y1) = (
        ((x + size).round() as i64).min(w),
        ((y + size).round() as i64).min(h),
    );
    let a = u32::from(rgba[3]);
    let src = [0, 1, 2].map(|i| u32::from(rgba[i]) * a / 255);
    let data = pm.data_mut();
    for row in y0..y1 {
        for col in x0..x1 {
            let i = ((row * w + col) * 4) as usize;
            for k in 0..3 {
                data[i + k] = (src[k] + u32::from(data[i + k]) * (255 - a) / 255) as u8;
            }
            data[i + 3] = (a + u32::from(data[i + 3]) * (255 - a) / 255) as u8;
        }
    }
}

fn polyline(pm: &mut Pixmap, pts: &[[f64; 2]], p: &Paint, width: f32, dash: bool) {
    let mut pb = PathBuilder::new();
    for (i, q) in pts.iter().enumerate() {
        let (u, v) = px(q[0], q[1]);
        if i == 0 {
            pb.move_to(u, v)
        } else {
            pb.line_to(u, v)
        }
    }
    let Some(path) = pb.finish() else { return };
    let stroke = Stroke {
        width,
        dash: if dash {
            StrokeDash::new(vec![6.0, 4.0], 0.0)
        } else {
            None
        },
        ..Stroke::default()
    };
    pm.stroke_path(&path, p, &stroke, Transform::identity(), None);
}

fn dots(pm: &mut Pixmap, pts: &[[f64; 2]], p: &Paint, radius: f32) {
    for q in pts {
        let (u, v) = px(q[0], q[1]);
        if let Some(c) = PathBuilder::from_circle(u, v, radius) {
            pm.fill_path(&c, p, FillRule::Winding, Transform::identity(), None);
        }
    }
}

/// Outline of a box centred at (x, y) with yaw, length along its heading.
fn rotated_box(pm: &mut Pixmap, c: [f64; 2], yaw: f64, length: f64, width: f64, p: &Paint, w: f32) {
    let (s, co) = yaw.sin_cos();
    let corners = [
        (1.0, 1.0),
        (1.0, -1.0),
        (-1.0, -1.0),
        (-1.0, 1.0),
        (1.0, 1.0),
    ];
    let pts: Vec<[f64; 2]> = corners
        .iter()
        .map(|(a, b)| {
            let (lx, ly) = (a * length / 2.0, b * width / 2.0);
            [c[0] + co * lx - s * ly, c[1] + s * lx + co * ly]
        })
        .collect();
    polyline(pm, &pts, p, w, false);
}

/// The metric's ego box (shifted 0.5 m forward, axis-aligned) at a waypoint.
fn ego_box(pm: &mut Pixmap, at: [f64; 2], p: &Paint) {
    rotated_box(
        pm,
        [at[0] + EGO_FORWARD_SHIFT, at[1]],
        0.0,
        EGO_LENGTH,
        EGO_WIDTH,
        p,
        1.5,
    );
}

const DIGITS: [u16; 10] = [
    0b111_101_101_101_111,
    0b010_110_010_010_111,
    0b111_001_111_100_111,
    0b111_001_111_001_111,
    0b101_101_111_001_001,
    0b111_100_111_001_111,
    0b111_100_111_101_111,
    0b111_001_001_001_001,
    0b111_101_111_101_111,
    0b111_101_111_001_111,
];

fn number(pm: &mut Pixmap, n: u32, x0: f32, y0: f32) {
    let text = n.to_string();
    let cell = 2.0;
    let bg = paint(255, 255, 255, 220);
    let w = text.len() as f32 * 4.0 * cell + cell;
    if let Some(r) = Rect::from_xywh(x0 - cell, y0 - cell, w + cell, 7.0 * cell) {
        pm.fill_rect(r, &bg, Transform::identity(), None);
    }
    let ink = paint(0, 0, 0, 255);
    for (k, ch) in text.bytes().enumerate() {
        let bits = DIGITS[(ch - b'0') as usize];
        for row in 0..5 {
            for col in 0..3 {
                if bits >> (14 - (row * 3 + col)) & 1 == 1 {
                    let x = x0 + (k as f32 * 4.0 + col as f32) * cell;
                    let y = y0 + row as f32 * cell;
                    if let Some(r) = Rect::from_xywh(x, y, cell, cell) {
                        pm.fill_rect(r, &ink, Transform::identity(), None);
                    }
                }
            }
        }
    }
}

fn draw_panel(
    frame: &crate::scenario::KeyFrame,
    result: &FrameResult,
    before: &[[f64; 2]],
    perception: Option<&Perception>,
) -> Result<Pixmap, EvalError> {
    let mut pm = Pixmap::new(PANEL, PANEL).ok_or_else(|| EvalError::Output("panel".into()))?;
    pm.fill(Color::from_rgba8(248, 248, 248, 255));
    if let Some(p) = perception {
        for (name, layer_paint) in [
            ("drivable", [222, 222, 222, 255]),
            ("ped_crossing", [250, 230, 150, 255]),
            ("lane_divider", [150, 150, 150, 255]),
            ("boundary", [70, 70, 70, 255]),
        ] {
            for (_, occ) in p.map.iter().filter(|(n, _)| n == name) {
                fill_cells(&mut pm, occ, layer_paint);
            }
        }
    }
    for t in 0..STEPS {
        let a = (150 - 18 * t) as u8;
        fill_cells(&mut pm, &frame.gt.vehicles[t], [255, 140, 0, a]);
        fill_cells(&mut pm, &frame.gt.pedestrians[t], [220, 0, 180, a]);
    }
    if let Some(p) = perception {
        for &(x, y, yaw, l, w, ped) in &p.boxes {
            let c = if ped {
                paint(120, 40, 200, 255)
            } else {
                paint(0, 90, 200, 255)
            };
            rotated_box(&mut pm, [x, y], yaw, l, w, &c, 1.2);
        }
        let cyan = paint(0, 170, 190, 200);
        for line in &p.paths {
            polyline(&mut pm, line, &cyan, 1.0, false);
        }
    }
    let with_origin = |w: &[[f64; 2]]| {
        let mut v = vec![[0.0, 0.0]];
        v.extend_from_slice(w);
        v
    };
    let green = paint(0, 150, 60, 255);
    polyline(&mut pm, &with_origin(&frame.gt.future), &green, 2.0, false);
    dots(&mut pm, &frame.gt.future, &green, 2.0);
    if before.len() == STEPS && before != result.waypoints.as_slice() {
        let orange = paint(255, 130, 0, 255);
        polyline(&mut pm, &with_origin(before), &orange, 1.8, true);
    }
    let red = paint(220, 0, 0, 255);
    let plan: &Waypoints = &result.waypoints;
    polyline(&mut pm, &with_origin(plan), &red, 2.0, false);
    dots(&mut pm, plan, &red, 2.0);
    ego_box(&mut pm, [0.0, 0.0], &paint(0, 0, 0, 255));
    let (s, u) = (result.stp3.counted(), result.uniad.counted());
    for t in 0..STEPS {
        if s[t] || u[t] {
            ego_box(&mut pm, plan[t], &red);
        }
        if result.stp3.ground_truth[t] || result.uniad.ground_truth[t] {
            ego_box(&mut pm, frame.gt.future[t], &paint(110, 110, 110, 255));
        }
    }
    let border = if result.stp3.any_counted() || result.uniad.any_counted() {
        Some(paint(220, 0, 0, 255))
    } else if result.status != FrameStatus::Planned {
        Some(paint(255, 150, 0, 255))
    } else {
        None
    };
    let (bw, bp) = match border {
        Some(p) => (4.0, p),
        None => (1.0, paint(160, 160, 160, 255)),
    };
    if let Some(rect) = Rect::from_xywh(bw / 2.0, bw / 2.0, PANEL as f32 - bw, PANEL as f32 - bw) {
        let path = PathBuilder::from_rect(rect);
        let stroke = Stroke {
            width: bw,
            ..Stroke::default()
        };
        pm.stroke_path(&path, &bp, &stroke, Transform::identity(), None);
    }
    number(&mut pm, frame.frame_index, 6.0, 6.0);
    Ok(pm)
}
