//! Detection module: which objects are where, now.

use serde_json::{json, Value};

use crate::frame::{Frame, Object};
use crate::params::ToolParams;
use crate::textframe::{forward, lateral_right, num, point, round2};
use crate::ToolOutput;

/// A rectangle in text-frame coordinates, bounds inclusive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextRange {
    /// Smallest x.
    pub x_min: f64,
    /// Largest x.
    pub x_max: f64,
    /// Smallest y.
    pub y_min: f64,
    /// Largest y.
    pub y_max: f64,
}

impl TextRange {
    /// A range from possibly swapped bounds.
    pub fn new(x_start: f64, x_end: f64, y_start: f64, y_end: f64) -> TextRange {
        TextRange {
            x_min: x_start.min(x_end),
            x_max: x_start.max(x_end),
            y_min: y_start.min(y_end),
            y_max: y_start.max(y_end),
        }
    }

    /// Whether text point `t` lies inside (bounds included).
    pub fn contains(&self, t: [f64; 2]) -> bool {
        t[0] >= self.x_min && t[0] <= self.x_max && t[1] >= self.y_min && t[1] <= self.y_max
    }

    /// "X range a-b and Y range c-d".
    pub fn describe(&self) -> String {
        format!(
            "X range {} to {} and Y range {} to {}",
            num(self.x_min),
            num(self.x_max),
            num(self.y_min),
            num(self.y_max)
        )
    }
}

/// In the leading window: ahead in the ego's lane.
pub(crate) fn in_leading(p: &ToolParams, pos: crate::frame::Vec2) -> bool {
    lateral_right(pos).abs() < p.leading_half_width
        && forward(pos) >= 0.0
        && forward(pos) < p.leading_length
}

fn in_front(p: &ToolParams, pos: crate::frame::Vec2) -> bool {
    lateral_right(pos).abs() < p.front_half_width
        && forward(pos) >= 0.0
        && forward(pos) < p.front_length
}

fn in_surrounding(p: &ToolParams, pos: crate::frame::Vec2) -> bool {
    lateral_right(pos).abs() < p.surrounding_half_size
        && forward(pos).abs() < p.surrounding_half_size
}

fn object_line(p: &ToolParams, o: &Object) -> String {
    let f = p.text_frame;
    format!(
        "- {} (id {}): position {}, size {}",
        o.category,
        o.id,
        point(f.to_text(o.position)),
        point(f.size_to_text(o.length, o.width))
    )
}

fn object_json(p: &ToolParams, o: &Object) -> Value {
    let f = p.text_frame;
    let pos = f.to_text(o.position);
    let size = f.size_to_text(o.length, o.width);
    let vel = f.to_text(o.velocity);
    json!({
        "id": o.id,
        "category": o.category,
        "position": [round2(pos[0]), round2(pos[1])],
        "size": [round2(size[0]), round2(size[1])],
        "yaw": round2(f.yaw_to_text(o.yaw)),
        "velocity": [round2(vel[0]), round2(vel[1])],
    })
}

/// Lists the selected objects under `header`, or a "None" line naming `what`.
fn report(
    frame: &Frame,
    p: &ToolParams,
    header: &str,
    what: &str,
    mut select: impl FnMut(&Object) -> bool,
    sort_by_forward: bool,
) -> ToolOutput {
    let Some(objects) = frame.objects.as_ref() else {
        return ToolOutput::unavailable("detections");
    };
    let mut chosen: Vec<&Object> = objects.iter().filter(|o| select(o)).collect();
    if sort_by_forward {
        chosen.sort_by(|a, b| forward(a.position).total_cmp(&forward(b.position)));
    }
    ToolOutput::listing(
        &chosen,
        header,
        format!("None: no object {what}."),
        |o| object_line(p, o),
        |o| object_json(p, o),
    )
}

/// Objects ahead in the ego's lane, nearest first.
pub fn get_leading_object_detection(frame: &Frame, p: &ToolParams) -> ToolOutput {
    let what = format!(
        "ahead in the ego lane (within {} m laterally, 0 to {} m ahead)",
        num(p.leading_half_width),
        num(p.leading_length)
    );
    report(
        frame,
        p,
        "Leading object detections:",
        &what,
        |o| in_leading(p, o.position),
        true,
    )
}

/// Objects around the ego.
pub fn get_surrounding_object_detections(frame: &Frame, p: &ToolParams) -> ToolOutput {
    let what = format!(
        "around the ego (within {} m laterally and {} m ahead or behind)",
        num(p.surrounding_half_size),
        num(p.surrounding_half_size)
    );
    report(
        frame,
        p,
        "Surrounding object detections:",
        &what,
        |o| in_surrounding(p, o.position),
        false,
    )
}

/// Objects in front of the ego.
pub fn get_front_object_detections(frame: &Frame, p: &ToolParams) -> ToolOutput {
    let what = format!(
        "in front of the ego (within {} m laterally, 0 to {} m ahead)",
        num(p.front_half_width),
        num(p.front_length)
    );
    report(
        frame,
        p,
        "Front object detections:",
        &what,
        |o| in_front(p, o.position),
        false,
    )
}

/// Objects whose centre lies in a text-frame rectangle (bounds inclusive).
pub fn get_object_detections_in_range(frame: &Frame, p: &ToolParams, r: TextRange) -> ToolOutput {
    let header = format!("Object detections in {}:", r.describe());
    let what = format!("in {}", r.describe());
    report(
        frame,
        p,
        &header,
        &what,
        |o| r.contains(p.text_frame.to_text(o.position)),
        false,
    )
}

/// Every object of the frame.
pub fn get_all_object_detections(frame: &Frame, p: &ToolParams) -> ToolOutput {
    report(
        frame,
        p,
        "Full object detections:",
        "in this frame",
        |_| true,
        false,
    )
}
