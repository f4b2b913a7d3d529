//! Every tunable value of the tool library. The defaults follow the paper's text; where the
//! reference code differs, the reference value is named in the field's doc (and in
//! `docs/tools.md`).

use agent_driver_params::{doc, Doc};
use serde::{Deserialize, Serialize};

use crate::textframe::TextFrame;

/// How `get_future_trajectories_in_range` selects objects.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeFilter {
    /// The current centre or any future waypoint lies in the range (the paper's text).
    #[default]
    AnyWaypoint,
    /// Only the current centre (the reference code).
    CurrentPosition,
}

/// Parameters of the collision check (self-reflection and the occupancy tool).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CollisionParams {
    /// Ego box length, metres (reference 4.084).
    pub ego_length: f64,
    /// Ego box width, metres (reference 1.85).
    pub ego_width: f64,
    /// A waypoint collides when an occupied cell centre or an object box is closer to the
    /// ego box than this, metres (reference: 1.0 single-frame, 0.0 batch).
    pub safety_margin: f64,
    /// Ego box centre shifted this far forward of the waypoint (reference occupancy check: 0.5).
    pub ego_centre_forward_offset: f64,
    /// Turn the ego box along the trajectory (reference: axis-aligned, `false`).
    pub box_follows_heading: bool,
    /// Flag a waypoint only when occupancy AND an object collide (reference `true`);
    /// the default flags either.
    pub require_both: bool,
    /// Beyond the forecast horizon, use the last occupancy frame (reference `true`).
    pub hold_last_occupancy: bool,
    /// Occupancy above this probability counts as occupied (reference 0.1).
    pub occupied_threshold: f64,
    /// Seconds between planned waypoints; waypoint i is at (i+1) * dt.
    pub waypoint_dt: f64,
}

impl Default for CollisionParams {
    fn default() -> Self {
        CollisionParams {
            ego_length: 4.084,
            ego_width: 1.85,
            safety_margin: 1.0,
            ego_centre_forward_offset: 0.0,
            box_follows_heading: true,
            require_both: false,
            hold_last_occupancy: true,
            occupied_threshold: 0.1,
            waypoint_dt: 0.5,
        }
    }
}

/// Parameters of the tool library.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ToolParams {
    /// Convention of coordinates in arguments, text and JSON results.
    pub text_frame: TextFrame,
    /// Leading window: |lateral| < this, metres (reference 3.0).
    pub leading_half_width: f64,
    /// Leading window: 0 <= forward < this, metres (reference 10.0).
    pub leading_length: f64,
    /// Front window: |lateral| < this (paper "10m*20m", reference 5.0).
    pub front_half_width: f64,
    /// Front window: 0 <= forward < this (reference 20.0).
    pub front_length: f64,
    /// Surrounding window: |lateral| and |forward| < this (paper "20m*20m" = 10.0;
    /// reference code 20.0, a 40 m x 40 m window).
    pub surrounding_half_size: f64,
    /// Selection of `get_future_trajectories_in_range`.
    pub range_filter: RangeFilter,
    /// Future waypoints printed per object (reference 6 = 3 s).
    pub prediction_steps: usize,
    /// Seconds between printed future waypoints (reference 0.5).
    pub prediction_dt: f64,
    /// Added to fractional cell indices before flooring: 0 = geometric (the default),
    /// 0.5 = the reference code's one-cell-off mapping.
    pub grid_offset_cells: f64,
    /// Drivable above this probability.
    pub drivable_threshold: f64,
    /// A lane layer (divider, crossing, boundary) is present above this probability.
    pub lane_threshold: f64,
    /// Shoulder / divider search looks in a band from this far behind ... (metres; reference 5 cells = 2.5)
    pub lane_window_back: f64,
    /// ... to this far ahead of the location (reference 4 cells = 2.0).
    pub lane_window_front: f64,
    /// Largest lateral search distance for shoulders and dividers, metres.
    pub lane_search_max: f64,
    /// Coordinates in arguments must lie in [-limit, limit], metres.
    pub coordinate_limit: f64,
    /// At most this many locations (or trajectory points) per call.
    pub max_locations: usize,
    /// At most this many object ids per call.
    pub max_object_ids: usize,
    /// Occupancy timesteps the schema offers: 0..=this (reference 4: 0, 0.5 ... 2.0 s).
    pub occupancy_max_timestep: usize,
    /// Collision check.
    pub collision: CollisionParams,
}

impl Default for ToolParams {
    fn default() -> Self {
        ToolParams {
            text_frame: TextFrame::Paper,
            leading_half_width: 3.0,
            leading_length: 10.0,
            front_half_width: 5.0,
            front_length: 20.0,
            surrounding_half_size: 10.0,
            range_filter: RangeFilter::AnyWaypoint,
            prediction_steps: 6,
            prediction_dt: 0.5,
            grid_offset_cells: 0.0,
            drivable_threshold: 0.5,
            lane_threshold: 0.5,
            lane_window_back: 2.5,
            lane_window_front: 2.0,
            lane_search_max: 50.0,
            coordinate_limit: 100.0,
            max_locations: 50,
            max_object_ids: 50,
            occupancy_max_timestep: 4,
            collision: CollisionParams::default(),
        }
    }
}

impl ToolParams {
    /// Description, range or choices of every field, keyed by its parameter name (the
    /// dotted serde name): with `Default` the one source of the tool parameters that
    /// `tool_server` declares (see `agent_driver_params`). Ranges are those a node
    /// enforces on start-up and `ros2 param set`; [`ToolParams::validate`] checks the rest.
    pub fn docs() -> Vec<Doc> {
        vec![
            doc("text_frame", "convention of coordinates in arguments, text and JSON results: paper (x right, y forward) or rep103 (x forward, y left); must match the planner's")
                .one_of(&["paper", "rep103"]),
            doc("leading_half_width", "leading window: |lateral| < this, metres (reference 3.0)").range_f64(0.1, 50.0),
            doc("leading_length", "leading window: 0 <= forward < this, metres (reference 10.0)").range_f64(0.5, 200.0),
            doc("front_half_width", "front window: |lateral| < this, metres (paper \"10m*20m\", reference 5.0)").range_f64(0.1, 50.0),
            doc("front_length", "front window: 0 <= forward < this, metres (reference 20.0)").range_f64(0.5, 200.0),
            doc("surrounding_half_size", "surrounding window: |lateral| and |forward| < this, metres (paper \"20m*20m\" = 10.0; reference code 20.0)").range_f64(0.5, 100.0),
            doc("range_filter", "selection of get_future_trajectories_in_range: any_waypoint (the paper) or current_position (the reference code)")
                .one_of(&["any_waypoint", "current_position"]),
            doc("prediction_steps", "future waypoints printed per object (reference 6 = 3 s)").range_i64(1, 1000),
            doc("prediction_dt", "seconds between printed future waypoints (reference 0.5); > 0"),
            doc("grid_offset_cells", "added to fractional cell indices before flooring: 0 geometric, 0.5 the reference code's one-cell offset").range_f64(0.0, 0.99),
            doc("drivable_threshold", "drivable above this probability, in [0, 1)"),
            doc("lane_threshold", "a lane layer (divider, crossing, boundary) is present above this probability, in [0, 1)"),
            doc("lane_window_back", "shoulder / divider search band starts this far behind the location, metres (reference 2.5); >= 0"),
            doc("lane_window_front", "... and ends this far ahead, metres (reference 2.0); >= 0"),
            doc("lane_search_max", "largest lateral search distance for shoulders and dividers, metres; > 0"),
            doc("coordinate_limit", "coordinates in arguments must lie in [-limit, limit], metres; > 0"),
            doc("max_locations", "locations (or trajectory points) per call at most").range_i64(1, 1000),
            doc("max_object_ids", "object ids per call at most").range_i64(1, 1000),
            doc("occupancy_max_timestep", "occupancy timesteps the schema offers: 0..=this (reference 4: 0, 0.5 ... 2.0 s)"),
            doc("collision.ego_length", "ego box length, metres (reference 4.084); > 0"),
            doc("collision.ego_width", "ego box width, metres (reference 1.85); > 0"),
            doc("collision.safety_margin", "a waypoint collides when an occupied cell or an object box is closer to the ego box than this, metres (reference: 1.0 single-frame, 0.0 batch)").range_f64(0.0, 10.0),
            doc("collision.ego_centre_forward_offset", "ego box centre shifted this far forward of the waypoint, metres (reference occupancy check 0.5)"),
            doc("collision.box_follows_heading", "turn the ego box along the trajectory (reference: axis-aligned, false)"),
            doc("collision.require_both", "flag a waypoint only when occupancy AND an object collide (reference true); the default flags either"),
            doc("collision.hold_last_occupancy", "beyond the forecast horizon, use the last occupancy frame (reference true)"),
            doc("collision.occupied_threshold", "occupancy above this probability counts as occupied (reference 0.1), in [0, 1)"),
            doc("collision.waypoint_dt", "seconds between planned waypoints (waypoint i is at (i+1) * dt); > 0"),
        ]
    }

    /// Checks that every value is usable, naming the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("leading_half_width", self.leading_half_width),
            ("leading_length", self.leading_length),
            ("front_half_width", self.front_half_width),
            ("front_length", self.front_length),
            ("surrounding_half_size", self.surrounding_half_size),
            ("prediction_dt", self.prediction_dt),
            ("lane_search_max", self.lane_search_max),
            ("coordinate_limit", self.coordinate_limit),
            ("collision.ego_length", self.collision.ego_length),
            ("collision.ego_width", self.collision.ego_width),
            ("collision.waypoint_dt", self.collision.waypoint_dt),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a positive number, got {v}"));
            }
        }
        let non_negative = [
            ("lane_window_back", self.lane_window_back),
            ("lane_window_front", self.lane_window_front),
            ("collision.safety_margin", self.collision.safety_margin),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be >= 0, got {v}"));
            }
        }
        let unit = [
            ("drivable_threshold", self.drivable_threshold),
            ("lane_threshold", self.lane_threshold),
            (
                "collision.occupied_threshold",
                self.collision.occupied_threshold,
            ),
        ];
        for (name, v) in unit {
            if !(0.0..1.0).contains(&v) {
                return Err(format!("{name} must be in [0, 1), got {v}"));
            }
        }
        if !(0.0..1.0).contains(&self.grid_offset_cells) {
            return Err(format!(
                "grid_offset_cells must be in [0, 1), got {}",
                self.grid_offset_cells
            ));
        }
        if !self.collision.ego_centre_forward_offset.is_finite() {
            return Err("collision.ego_centre_forward_offset must be finite".into());
        }
        for (name, v) in [
            ("prediction_steps", self.prediction_steps),
            ("max_locations", self.max_locations),
            ("max_object_ids", self.max_object_ids),
        ] {
            if v == 0 || v > 1000 {
                return Err(format!("{name} must be in 1..=1000, got {v}"));
            }
        }
        Ok(())
    }
}
