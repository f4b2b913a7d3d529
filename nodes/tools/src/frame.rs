//! The plain-Rust perception frame the tools read: objects, predictions, occupancy
//! forecast and map layers of one keyframe, all in `base_link` (REP 103: x forward,
//! y left, metres, radians). The text frame of the LLM is applied only on output, by
//! [`crate::textframe`].

use std::collections::BTreeMap;

use serde::Serialize;

use crate::grid::Grid;

/// A 2-D point or vector in `base_link` (REP 103).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Vec2 {
    /// Forward, metres.
    pub x: f64,
    /// Left, metres.
    pub y: f64,
}

impl Vec2 {
    /// A point from its REP 103 coordinates.
    pub const fn new(x: f64, y: f64) -> Vec2 {
        Vec2 { x, y }
    }

    /// Euclidean distance to `other`.
    pub fn distance(self, other: Vec2) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    /// Whether both coordinates are finite.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

/// One detected object of the frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Object {
    /// Stable id within the frame (assigned by detection_adapter).
    pub id: u32,
    /// Short class name: car, truck, bus, pedestrian, bicycle, motorcycle, ...
    pub category: String,
    /// Box centre.
    pub position: Vec2,
    /// Heading in radians, counter-clockwise from base_link x.
    pub yaw: f64,
    /// Box extent along the object's own heading, metres.
    pub length: f64,
    /// Box extent across the object's heading, metres.
    pub width: f64,
    /// Velocity in base_link, m/s.
    pub velocity: Vec2,
}

/// One predicted future of an object.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Mode {
    /// Confidence in 0..1.
    pub confidence: f64,
    /// Seconds between waypoints; waypoint k is at `(k+1) * time_step` s.
    pub time_step: f64,
    /// Future box centres in base_link.
    pub waypoints: Vec<Vec2>,
}

/// The predicted futures of one object; `modes[0]` is the most likely.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Prediction {
    /// Id of the object (same id space as [`Object::id`]).
    pub object_id: u32,
    /// Short class name.
    pub category: String,
    /// Current box centre.
    pub position: Vec2,
    /// Modes sorted by confidence, most likely first.
    pub modes: Vec<Mode>,
}

impl Prediction {
    /// The most likely mode, if any.
    pub fn best(&self) -> Option<&Mode> {
        self.modes.first()
    }
}

/// Occupancy now and in the future: `grids[i]` holds for `times[i]` seconds after the stamp.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OccupancyForecast {
    /// Seconds after the frame stamp, ascending.
    pub times: Vec<f64>,
    /// One probability grid per time.
    pub grids: Vec<Grid>,
}

impl OccupancyForecast {
    /// Index of the grid whose time is nearest to `t`, holding the last grid beyond the
    /// horizon when `hold_last` is set (otherwise `None` beyond the last time plus half a step).
    pub fn index_at(&self, t: f64, hold_last: bool) -> Option<usize> {
        let last = *self.times.last()?;
        let step = if self.times.len() > 1 {
            (last - self.times[0]) / (self.times.len() - 1) as f64
        } else {
            0.5
        };
        if t > last + step / 2.0 && !hold_last {
            return None;
        }
        let mut best = 0;
        for (i, ti) in self.times.iter().enumerate() {
            if (ti - t).abs() < (self.times[best] - t).abs() {
                best = i;
            }
        }
        Some(best)
    }
}

/// Names of the map layers the tools use (as `agent_driver_msgs/MapLayer.name`).
pub mod layer {
    /// Drivable area.
    pub const DRIVABLE: &str = "drivable";
    /// Lane dividers.
    pub const LANE_DIVIDER: &str = "lane_divider";
    /// Pedestrian crossings.
    pub const PED_CROSSING: &str = "ped_crossing";
    /// Road boundary, what the paper calls the shoulder.
    pub const BOUNDARY: &str = "boundary";
    /// All four, in the order the lane-category text lists them.
    pub const ALL: [&str; 4] = [DRIVABLE, LANE_DIVIDER, PED_CROSSING, BOUNDARY];
}

/// Named BEV map layers of one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MapLayers {
    /// Layer name -> probability grid.
    pub layers: BTreeMap<String, Grid>,
}

impl MapLayers {
    /// The layer called `name`, if the frame has it.
    pub fn get(&self, name: &str) -> Option<&Grid> {
        self.layers.get(name)
    }
}

/// Everything the tools know about one perception keyframe. A part that has not
/// arrived is `None`, and the functions that need it say so in their text.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    /// Detected objects (detection module).
    pub objects: Option<Vec<Object>>,
    /// Predicted futures (prediction module).
    pub predictions: Option<Vec<Prediction>>,
    /// Occupancy forecast (occupancy module).
    pub occupancy: Option<OccupancyForecast>,
    /// Map layers (map module).
    pub map: Option<MapLayers>,
}

impl Frame {
    /// The object with this id, if any.
    pub fn object(&self, id: u32) -> Option<&Object> {
        self.objects.as_ref()?.iter().find(|o| o.id == id)
    }

    /// The prediction of the object with this id, if any.
    pub fn prediction(&self, id: u32) -> Option<&Prediction> {
        self.predictions
            .as_ref()?
            .iter()
            .find(|p| p.object_id == id)
    }

    /// Rough heap size in bytes, for bounding the tool-server's ring of frames.
    pub fn approx_bytes(&self) -> usize {
        let objects = self.objects.as_ref().map_or(0, |o| {
            o.iter()
                .map(|o| std::mem::size_of::<Object>() + o.category.len())
                .sum()
        });
        let predictions = self.predictions.as_ref().map_or(0, |p| {
            p.iter()
                .map(|p| {
                    std::mem::size_of::<Prediction>()
                        + p.modes
                            .iter()
                            .map(|m| std::mem::size_of::<Mode>() + 16 * m.waypoints.len())
                            .sum::<usize>()
                })
                .sum()
        });
        let occupancy = self.occupancy.as_ref().map_or(0, |o| {
            o.grids.iter().map(Grid::approx_bytes).sum::<usize>() + 8 * o.times.len()
        });
        let map = self
            .map
            .as_ref()
            .map_or(0, |m| m.layers.values().map(Grid::approx_bytes).sum());
        objects + predictions + occupancy + map
    }
}
