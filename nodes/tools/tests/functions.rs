//! Given hand-built frames, each function's text is exactly what is written here
//! (expected answers computed by hand; the text frame is the paper's unless stated).

use agent_driver_tools::frame::{
    layer, Frame, MapLayers, Mode, Object, OccupancyForecast, Prediction, Vec2,
};
use agent_driver_tools::grid::{Grid, GridMeta};
use agent_driver_tools::params::{RangeFilter, ToolParams};
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::{ToolError, ToolRegistry};

fn obj(id: u32, category: &str, x: f64, y: f64) -> Object {
    Object {
        id,
        category: category.into(),
        position: Vec2::new(x, y),
        yaw: 0.0,
        length: 4.5,
        width: 1.9,
        velocity: Vec2::default(),
    }
}

fn tools() -> ToolRegistry {
    ToolRegistry::new(ToolParams::default())
}

fn text(frame: &Frame, name: &str, args: &str) -> String {
    tools().call(frame, name, args).unwrap().text
}

fn with_objects(objects: Vec<Object>) -> Frame {
    Frame {
        objects: Some(objects),
        ..Frame::default()
    }
}

// ---------------------------------------------------------------- detection

#[test]
fn leading_window_edges() {
    // base_link (x forward, y left) -> paper text (x = -y, y = x)
    let f = with_objects(vec![
        obj(1, "car", 9.99, -2.99), // text (2.99, 9.99): inside
        obj(2, "car", 10.0, 0.0),   // forward 10: just outside
        obj(3, "truck", 0.0, 0.0),  // forward 0: inside (0 <= y)
        obj(4, "car", 5.0, 3.0),    // lateral -3: just outside (|x| < 3)
        obj(5, "car", -0.01, 0.0),  // just behind: outside
    ]);
    assert_eq!(
        text(&f, "get_leading_object_detection", "{}"),
        "Leading object detections:\n\
         - truck (id 3): position (0.00, 0.00), size (1.90, 4.50)\n\
         - car (id 1): position (2.99, 9.99), size (1.90, 4.50)"
    );
}

#[test]
fn front_and_surrounding_windows() {
    let f = with_objects(vec![
        obj(1, "car", 19.99, 4.99), // text (-4.99, 19.99): front yes, surrounding no
        obj(2, "car", 20.0, 0.0),   // front no (forward 20)
        obj(3, "car", 9.99, -9.99), // text (9.99, 9.99): surrounding yes, front no (lateral 9.99)
        obj(4, "pedestrian", -9.99, 0.0), // surrounding yes (behind), front no
        obj(5, "car", 0.0, 10.0),   // lateral -10: surrounding no
    ]);
    assert_eq!(
        text(&f, "get_front_object_detections", "{}"),
        "Front object detections:\n- car (id 1): position (-4.99, 19.99), size (1.90, 4.50)"
    );
    assert_eq!(
        text(&f, "get_surrounding_object_detections", ""),
        "Surrounding object detections:\n\
         - car (id 3): position (9.99, 9.99), size (1.90, 4.50)\n\
         - pedestrian (id 4): position (0.00, -9.99), size (1.90, 4.50)"
    );
    // the reference code's 40 m x 40 m window, by parameter
    let wide = ToolRegistry::new(ToolParams {
        surrounding_half_size: 20.0,
        ..ToolParams::default()
    });
    let out = wide
        .call(&f, "get_surrounding_object_detections", "{}")
        .unwrap();
    assert_eq!(out.json["objects"].as_array().unwrap().len(), 4); // all but id 2 (forward 20)
}

#[test]
fn range_is_inclusive_and_in_text_frame() {
    let f = with_objects(vec![obj(1, "car", 5.0, -2.0), obj(2, "car", 5.01, -2.0)]);
    let args = r#"{"x_start": 0, "x_end": 2, "y_start": 0, "y_end": 5}"#;
    assert_eq!(
        text(&f, "get_object_detections_in_range", args),
        "Object detections in X range 0.00 to 2.00 and Y range 0.00 to 5.00:\n\
         - car (id 1): position (2.00, 5.00), size (1.90, 4.50)"
    );
    // swapped bounds mean the same range
    let swapped = r#"{"x_start": 2, "x_end": 0, "y_start": 5, "y_end": 0}"#;
    assert_eq!(
        text(&f, "get_object_detections_in_range", swapped),
        text(&f, "get_object_detections_in_range", args)
    );
    let json = tools()
        .call(&f, "get_object_detections_in_range", args)
        .unwrap()
        .json;
    assert_eq!(
        json["objects"][0]["position"],
        serde_json::json!([2.0, 5.0])
    );
    assert_eq!(json["objects"][0]["size"], serde_json::json!([1.9, 4.5]));
}

#[test]
fn empty_and_missing_detections() {
    let empty = with_objects(vec![]);
    assert_eq!(
        text(&empty, "get_leading_object_detection", "{}"),
        "None: no object ahead in the ego lane (within 3.00 m laterally, 0 to 10.00 m ahead)."
    );
    assert_eq!(
        text(&empty, "get_all_object_detections", "{}"),
        "None: no object in this frame."
    );
    assert_eq!(
        text(&Frame::default(), "get_front_object_detections", "{}"),
        "None: no detections available for this frame."
    );
}

#[test]
fn rep103_text_frame_by_parameter() {
    let f = with_objects(vec![obj(1, "car", 8.0, 1.0)]);
    let rep = ToolRegistry::new(ToolParams {
        text_frame: TextFrame::Rep103,
        ..ToolParams::default()
    });
    assert_eq!(
        rep.call(&f, "get_leading_object_detection", "{}")
            .unwrap()
            .text,
        "Leading object detections:\n- car (id 1): position (8.00, 1.00), size (4.50, 1.90)"
    );
    // ranges are read in the text frame too: x forward here
    let out = rep
        .call(
            &f,
            "get_object_detections_in_range",
            r#"{"x_start": 7, "x_end": 9, "y_start": 0, "y_end": 2}"#,
        )
        .unwrap();
    assert_eq!(out.json["objects"].as_array().unwrap().len(), 1);
}

// ---------------------------------------------------------------- prediction

fn moving(id: u32, x: f64, step: f64) -> Prediction {
    Prediction {
        object_id: id,
        category: "car".into(),
        position: Vec2::new(x, 0.0),
        modes: vec![
            Mode {
                confidence: 0.7,
                time_step: 0.5,
                waypoints: (1..=6)
                    .map(|k| Vec2::new(x + step * k as f64, 0.0))
                    .collect(),
            },
            Mode {
                confidence: 0.3,
                time_step: 0.5,
                waypoints: vec![Vec2::new(x, 5.0); 6],
            },
        ],
    }
}

fn prediction_frame() -> Frame {
    Frame {
        objects: Some(vec![obj(1, "car", 5.0, 0.0), obj(2, "car", 30.0, 0.0)]),
        predictions: Some(vec![moving(1, 5.0, 1.0), moving(2, 30.0, -2.0)]),
        ..Frame::default()
    }
}

#[test]
fn leading_future_uses_the_most_likely_mode() {
    assert_eq!(
        text(&prediction_frame(), "get_leading_object_future_trajectory", "{}"),
        "Leading object future trajectories:\n\
         - car (id 1): future waypoints in 3.00 s: [(0.00, 6.00), (0.00, 7.00), (0.00, 8.00), (0.00, 9.00), (0.00, 10.00), (0.00, 11.00)]"
    );
}

#[test]
fn specific_objects_name_unknown_ids() {
    let out = tools()
        .call(
            &prediction_frame(),
            "get_future_trajectories_for_specific_objects",
            r#"{"object_ids": [2, 9]}"#,
        )
        .unwrap();
    assert_eq!(
        out.text,
        "Future trajectories of specific objects:\n\
         - car (id 2): future waypoints in 3.00 s: [(0.00, 28.00), (0.00, 26.00), (0.00, 24.00), (0.00, 22.00), (0.00, 20.00), (0.00, 18.00)]\n\
         - id 9: no such object"
    );
    assert_eq!(out.json["unknown_ids"], serde_json::json!([9]));
}

#[test]
fn in_range_any_waypoint_vs_current_position() {
    // object 2 starts at forward 30 and reaches 18 at 3 s; the range ends at 20
    let args = r#"{"x_start": -1, "x_end": 1, "y_start": 15, "y_end": 20}"#;
    let f = prediction_frame();
    let any = tools()
        .call(&f, "get_future_trajectories_in_range", args)
        .unwrap();
    let ids: Vec<_> = any.json["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["id"].as_u64().unwrap())
        .collect();
    assert_eq!(ids, vec![2]);
    let current = ToolRegistry::new(ToolParams {
        range_filter: RangeFilter::CurrentPosition,
        ..ToolParams::default()
    });
    let out = current
        .call(&f, "get_future_trajectories_in_range", args)
        .unwrap();
    assert_eq!(
        out.text,
        "None: no predicted object in X range -1.00 to 1.00 and Y range 15.00 to 20.00."
    );
}

#[test]
fn waypoint_at_timestep_and_interpolation() {
    let mut f = prediction_frame();
    // a coarser mode (1 s steps) is interpolated, from the current position before its first point
    f.predictions.as_mut().unwrap().push(Prediction {
        object_id: 7,
        category: "bus".into(),
        position: Vec2::new(10.0, 0.0),
        modes: vec![Mode {
            confidence: 1.0,
            time_step: 1.0,
            waypoints: vec![Vec2::new(11.0, 0.0), Vec2::new(12.0, 0.0)],
        }],
    });
    assert_eq!(
        text(
            &f,
            "get_future_waypoint_of_specific_objects_at_timestep",
            r#"{"object_ids": [1, 7, 4], "timestep": 1}"#
        ),
        "Future waypoints of specific objects at 0.50 s:\n\
         - car (id 1): (0.00, 6.00)\n\
         - bus (id 7): (0.00, 10.50)\n\
         - id 4: no such object"
    );
    assert_eq!(
        text(
            &f,
            "get_future_waypoint_of_specific_objects_at_timestep",
            r#"{"object_ids": [7], "timestep": 6}"#
        ),
        "Future waypoints of specific objects at 3.00 s:\n- bus (id 7): no prediction at 3.00 s"
    );
    let err = tools()
        .call(
            &f,
            "get_future_waypoint_of_specific_objects_at_timestep",
            r#"{"object_ids": [1], "timestep": 7}"#,
        )
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "argument 'timestep' of get_future_waypoint_of_specific_objects_at_timestep is 7, outside the allowed range 1 to 6"
    );
}

// ---------------------------------------------------------------- occupancy

/// 4 x 4 cells of 1 m covering x 0..4, y -2..2; cell (col 2, row 1) = x [2,3), y [-1,0).
fn small_grid(values: &[(usize, usize, f32)]) -> Grid {
    let meta = GridMeta {
        resolution: 1.0,
        width: 4,
        height: 4,
        origin: Vec2::new(0.0, -2.0),
        origin_yaw: 0.0,
    };
    let mut data = vec![0.0; 16];
    for (c, r, v) in values {
        data[r * 4 + c] = *v;
    }
    Grid::new(meta, data).unwrap()
}

#[test]
fn occupancy_cell_boundaries_and_threshold() {
    let f = Frame {
        occupancy: Some(OccupancyForecast {
            times: vec![0.0, 0.5],
            grids: vec![small_grid(&[(2, 1, 0.5), (3, 1, 0.1)]), small_grid(&[])],
        }),
        ..Frame::default()
    };
    let args = r#"{"locations": [[0.5, 2.999], [0.5, 3.0], [0.0, 2.5], [0.5, 3.5], [0.0, 10.0]], "timestep": 0}"#;
    assert_eq!(
        text(&f, "get_occupancy_at_locations_for_timestep", args),
        "Occupancy at 0.00 s (timestep 0):\n\
         Location (0.50, 3.00) is occupied\n\
         Location (0.50, 3.00) is not occupied\n\
         Location (0.00, 2.50) is not occupied\n\
         Location (0.50, 3.50) is not occupied\n\
         Location (0.00, 10.00) is outside the occupancy grid"
    );
    // (0.50, 3.50) is cell (3, 1) with exactly the threshold 0.1: not above it.
    let one = r#"{"locations": [[0.5, 2.5]], "timestep": 1}"#;
    assert_eq!(
        text(&f, "get_occupancy_at_locations_for_timestep", one),
        "Occupancy at 0.50 s (timestep 1):\nLocation (0.50, 2.50) is not occupied"
    );
    let beyond = r#"{"locations": [[0.5, 2.5]], "timestep": 3}"#;
    assert_eq!(
        text(&f, "get_occupancy_at_locations_for_timestep", beyond),
        "None: this frame has occupancy only for timesteps 0 to 1 (0.00 to 0.50 s)."
    );
}

#[test]
fn collision_with_static_car_depends_on_margin() {
    // car centred 10 m ahead: rear at 7.75 m. Ego box 4.084 long: at 4 m its front is at 6.042,
    // a gap of 1.708 m; at 6 m the boxes overlap.
    let f = with_objects(vec![obj(3, "car", 10.0, 0.0)]);
    let traj = r#"{"trajectory": [[0, 2], [0, 4]]}"#;
    let margin = |m: f64| {
        let mut p = ToolParams::default();
        p.collision.safety_margin = m;
        ToolRegistry::new(p)
    };
    let out = margin(1.0)
        .call(&f, "check_collision_for_planned_trajectory", traj)
        .unwrap();
    assert_eq!(
        out.text,
        "No collision: the planned trajectory keeps the 1.00 m safety margin. (not checked: no occupancy in this frame)"
    );
    assert_eq!(out.json["collides"], false);
    let out = margin(1.8)
        .call(&f, "check_collision_for_planned_trajectory", traj)
        .unwrap();
    assert_eq!(
        out.text,
        "Waypoint 2 (0.00, 4.00) at 1.00 s collides with car (id 3) (not checked: no occupancy in this frame)"
    );
    let close = r#"{"trajectory": [[0, 5.69]]}"#; // gap 0.018 m
    assert_eq!(
        margin(0.0)
            .call(&f, "check_collision_for_planned_trajectory", close)
            .unwrap()
            .json["collides"],
        false
    );
    let overlap = r#"{"trajectory": [[0, 5.73]]}"#; // overlap 0.022 m
    assert_eq!(
        margin(0.0)
            .call(&f, "check_collision_for_planned_trajectory", overlap)
            .unwrap()
            .json["collides"],
        true
    );
}

#[test]
fn collision_follows_predicted_motion() {
    // object 1 starts 5 m ahead and moves 1 m per 0.5 s; the ego follows 5 m behind at the same pace
    let f = prediction_frame();
    let mut p = ToolParams::default();
    p.collision.safety_margin = 0.3;
    let tools = ToolRegistry::new(p);
    let traj = r#"{"trajectory": [[0, 1], [0, 2], [0, 3], [0, 4], [0, 5], [0, 6]]}"#;
    let out = tools
        .call(&f, "check_collision_for_planned_trajectory", traj)
        .unwrap();
    assert_eq!(out.json["collides"], false, "{}", out.text);
    // one that catches up: box gaps (centre gap - 4.292) 0.8, 0.5, then overlap at 1.5 s
    let fast = r#"{"trajectory": [[0, 1], [0, 2.2], [0, 3.8]]}"#;
    let out = tools
        .call(&f, "check_collision_for_planned_trajectory", fast)
        .unwrap();
    assert_eq!(out.text, "Waypoint 3 (0.00, 3.80) at 1.50 s collides with car (id 1) (not checked: no occupancy in this frame)");
}

#[test]
fn collision_with_occupancy_and_require_both() {
    // one occupied cell of 0.5 m, centre (4.25, 1.75) in base_link: 1.75 m left of a waypoint at (4, 0)
    let meta = GridMeta::reference();
    let mut data = vec![0.0; 40000];
    let (c, r) = meta.cell_of(Vec2::new(4.25, 1.75), 0.0).unwrap();
    data[r * 200 + c] = 0.9;
    let grid = Grid::new(meta, data).unwrap();
    let f = Frame {
        objects: Some(vec![]),
        occupancy: Some(OccupancyForecast {
            times: vec![0.0, 0.5, 1.0],
            grids: vec![grid.clone(), grid.clone(), grid],
        }),
        ..Frame::default()
    };
    let traj = r#"{"trajectory": [[0, 4]]}"#;
    let with = |m: f64, both: bool| {
        let mut p = ToolParams::default();
        p.collision.safety_margin = m;
        p.collision.require_both = both;
        ToolRegistry::new(p)
            .call(&f, "check_collision_for_planned_trajectory", traj)
            .unwrap()
    };
    // half width 0.925 + 0.5 = 1.425 < 1.75: clear; + 1.0 = 1.925 >= 1.75: hit
    assert_eq!(with(0.5, false).json["collides"], false);
    let hit = with(1.0, false);
    assert_eq!(
        hit.text,
        "Waypoint 1 (0.00, 4.00) at 0.50 s collides with occupied space"
    );
    assert_eq!(hit.json["steps"][0]["occupied_cells"], 1);
    // the reference's AND of occupancy and objects: no object, no flag
    assert_eq!(with(1.0, true).json["collides"], false);
}

// ---------------------------------------------------------------- map

/// Reference-sized map; `cells` lists base_link points whose cells are set per layer.
fn map_frame(layers: &[(&str, Vec<Vec2>, f32)]) -> Frame {
    let meta = GridMeta::reference();
    let mut m = MapLayers::default();
    for (name, points, v) in layers {
        let mut data = vec![0.0; 40000];
        for p in points {
            let (c, r) = meta.cell_of(*p, 0.0).unwrap();
            data[r * 200 + c] = *v;
        }
        m.layers
            .insert((*name).into(), Grid::new(meta, data).unwrap());
    }
    Frame {
        map: Some(m),
        ..Frame::default()
    }
}

fn line_along_x(y: f64, x0: f64, x1: f64) -> Vec<Vec2> {
    let mut v = Vec::new();
    let mut x = x0;
    while x < x1 {
        v.push(Vec2::new(x + 0.25, y));
        x += 0.5;
    }
    v
}

#[test]
fn drivable_locations_and_trajectory() {
    // drivable: a strip 0..10 m ahead, base_link y in [-2, 2) (text x in (-2, 2])
    let mut pts = Vec::new();
    for k in 0..8 {
        pts.extend(line_along_x(-1.75 + 0.5 * k as f64, 0.0, 10.0));
    }
    let f = map_frame(&[(layer::DRIVABLE, pts, 1.0)]);
    assert_eq!(
        text(
            &f,
            "get_drivable_at_locations",
            r#"{"locations": [[0, 9.99], [0, 10], [-1.99, 5], [-2.0, 5], [2.0, 5], [0, 60]]}"#
        ),
        "Drivable information:\n\
         Location (0.00, 9.99) is drivable\n\
         Location (0.00, 10.00) is not drivable\n\
         Location (-1.99, 5.00) is drivable\n\
         Location (-2.00, 5.00) is not drivable\n\
         Location (2.00, 5.00) is drivable\n\
         Location (0.00, 60.00) is outside the map"
    );
    assert_eq!(
        text(
            &f,
            "check_drivable_of_planned_trajectory",
            r#"{"trajectory": [[0, 2], [0, 4], [0, 8]]}"#
        ),
        "All 3 waypoints of the planned trajectory are drivable."
    );
    assert_eq!(
        text(
            &f,
            "check_drivable_of_planned_trajectory",
            r#"{"trajectory": [[0, 6], [2.01, 8], [0, 12]]}"#
        ),
        "Waypoint 2 (2.01, 8.00) is not drivable\nWaypoint 3 (0.00, 12.00) is not drivable"
    );
}

#[test]
fn shoulder_distances() {
    // left boundary in the cells covering y in [3.0, 3.5), right in [-5.0, -4.5), all along x
    let mut b = line_along_x(3.25, -50.0, 50.0);
    b.extend(line_along_x(-4.75, -50.0, 50.0));
    let f = map_frame(&[(layer::BOUNDARY, b, 1.0)]);
    assert_eq!(
        text(&f, "get_current_shoulder", "{}"),
        "Current ego-vehicle distance to left shoulder is 3.00 m and right shoulder is 5.00 m"
    );
    // from a location 1 m to the right (text x = 1): left 4.00, right 4.00
    assert_eq!(
        text(
            &f,
            "get_distance_to_shoulder_at_locations",
            r#"{"locations": [[1, 0], [0, 70]]}"#
        ),
        "Location (1.00, 0.00) distance to left shoulder is 4.00 m and right shoulder is 4.00 m\n\
         Location (0.00, 70.00) is outside the map"
    );
}

#[test]
fn lane_search_window_edges() {
    // a divider only in the cells of x in [2.0, 2.5): inside the band (-2.5 .. +2.0 m)
    let inside = map_frame(&[(layer::LANE_DIVIDER, line_along_x(1.25, 2.0, 2.5), 1.0)]);
    assert_eq!(
        text(&inside, "get_current_lane_divider", "{}"),
        "Current ego-vehicle distance to left lane divider is 1.00 m and right lane divider is uncertain"
    );
    // one cell further ahead: outside the band
    let outside = map_frame(&[(layer::LANE_DIVIDER, line_along_x(1.25, 2.5, 3.0), 1.0)]);
    assert_eq!(
        text(&outside, "get_current_lane_divider", "{}"),
        "Current ego-vehicle distance to left lane divider is uncertain and right lane divider is uncertain"
    );
}

#[test]
fn lane_categories_with_probabilities() {
    let at = vec![Vec2::new(5.25, 0.25)];
    let f = map_frame(&[
        (layer::LANE_DIVIDER, at.clone(), 0.8),
        (layer::BOUNDARY, at.clone(), 0.6),
        (layer::PED_CROSSING, at, 0.4),
    ]);
    // base_link (5.25, 0.25) is text (-0.25, 5.25)
    assert_eq!(
        text(
            &f,
            "get_lane_category_at_locations",
            r#"{"locations": [[-0.25, 5.25], [3, 3]], "return_prob": true}"#
        ),
        "Lane category information:\n\
         Location (-0.25, 5.25) has lane category divider, boundary with probability 0.80, 0.60\n\
         Location (3.00, 3.00) has no lane category"
    );
    // the reference's flag name is accepted too
    assert_eq!(
        text(
            &f,
            "get_lane_category_at_locations",
            r#"{"locations": [[-0.25, 5.25]], "return_score": false}"#
        ),
        "Lane category information:\nLocation (-0.25, 5.25) has lane category divider, boundary"
    );
}

#[test]
fn nearest_crossing_ahead_only() {
    let f = map_frame(&[(
        layer::PED_CROSSING,
        vec![
            Vec2::new(12.25, 0.25),
            Vec2::new(-3.25, 0.25),
            Vec2::new(20.25, 0.25),
        ],
        1.0,
    )]);
    // centre (12.25, 0.25) -> text (-0.25, 12.25), distance sqrt(12.25^2 + 0.25^2) = 12.2526
    assert_eq!(
        text(&f, "get_nearest_pedestrian_crossing", "{}"),
        "The nearest pedestrian crossing is at (-0.25, 12.25), 12.25 m away"
    );
    let behind = map_frame(&[(layer::PED_CROSSING, vec![Vec2::new(-3.25, 0.25)], 1.0)]);
    assert_eq!(
        text(&behind, "get_nearest_pedestrian_crossing", "{}"),
        "None: no pedestrian crossing ahead."
    );
}

#[test]
fn missing_layers_and_missing_map() {
    let f = map_frame(&[(layer::DRIVABLE, vec![], 1.0)]);
    assert_eq!(
        text(&f, "get_current_shoulder", "{}"),
        "None: the map of this frame has no boundary layer."
    );
    assert_eq!(
        text(&f, "get_nearest_pedestrian_crossing", "{}"),
        "None: the map of this frame has no ped_crossing layer."
    );
    assert_eq!(
        text(
            &f,
            "get_lane_category_at_locations",
            r#"{"locations": [[0, 0]], "return_prob": true}"#
        ),
        "None: the map of this frame has no lane layers."
    );
    assert_eq!(
        text(&Frame::default(), "get_current_lane_divider", "{}"),
        "None: no map available for this frame."
    );
}

// ---------------------------------------------------------------- registry

#[test]
fn schemas_are_grouped_and_bounded() {
    let t = tools();
    assert_eq!(t.schemas(None).len(), 20);
    let count = |m| t.schemas(Some(m)).len();
    use agent_driver_tools::Module::*;
    assert_eq!(
        (
            count(Detection),
            count(Prediction),
            count(Occupancy),
            count(Map)
        ),
        (5, 5, 2, 8)
    );
    let all = t.schemas(None);
    let s = all
        .iter()
        .find(|s| s["function"]["name"] == "get_future_waypoint_of_specific_objects_at_timestep")
        .unwrap();
    let params = &s["function"]["parameters"];
    assert_eq!(
        params["required"],
        serde_json::json!(["object_ids", "timestep"])
    );
    assert_eq!(params["properties"]["timestep"]["maximum"], 6);
    assert_eq!(
        params["properties"]["object_ids"]["items"]["type"],
        "integer"
    );
    assert!(s["function"]["description"]
        .as_str()
        .unwrap()
        .contains("x is lateral (positive to the right)"));
}

#[test]
fn typed_errors_the_llm_can_act_on() {
    let f = prediction_frame();
    let t = tools();
    let err = |name: &str, args: &str| t.call(&f, name, args).unwrap_err();
    assert!(matches!(
        err("get_everything", "{}"),
        ToolError::UnknownFunction { .. }
    ));
    assert!(err("get_everything", "{}")
        .to_string()
        .contains("get_leading_object_detection"));
    assert!(matches!(
        err("get_drivable_at_locations", "{locations: 1"),
        ToolError::BadJson { .. }
    ));
    assert!(matches!(
        err("get_drivable_at_locations", "[1, 2]"),
        ToolError::BadJson { .. }
    ));
    assert_eq!(
        err("get_drivable_at_locations", "{}").to_string(),
        "get_drivable_at_locations needs the argument 'locations' (a non-empty list of [x, y] pairs of numbers)"
    );
    assert_eq!(
        err("get_drivable_at_locations", r#"{"locations": [[1, "a"]]}"#).to_string(),
        "argument 'locations[0][1]' of get_drivable_at_locations must be a non-empty list of [x, y] pairs of numbers, got \"a\""
    );
    assert!(matches!(
        err("get_drivable_at_locations", r#"{"locations": [[1, 2, 3]]}"#),
        ToolError::WrongType { .. }
    ));
    assert_eq!(
        err("get_drivable_at_locations", r#"{"locations": [[1, 200]]}"#).to_string(),
        "argument 'locations[0][1]' of get_drivable_at_locations is 200, outside the allowed range -100 to 100"
    );
    let many = format!("{{\"locations\": [{}]}}", vec!["[0, 0]"; 51].join(","));
    assert_eq!(
        err("get_drivable_at_locations", &many).to_string(),
        "argument 'locations' of get_drivable_at_locations has 51 items, at most 50 are allowed; split the call"
    );
    assert!(matches!(
        err(
            "get_future_trajectories_for_specific_objects",
            r#"{"object_ids": [-1]}"#
        ),
        ToolError::OutOfRange { .. }
    ));
    assert!(matches!(
        err(
            "get_future_trajectories_for_specific_objects",
            r#"{"object_ids": [1.5]}"#
        ),
        ToolError::WrongType { .. }
    ));
    assert_eq!(
        err("get_current_shoulder", r#"{"x": 1}"#).to_string(),
        "get_current_shoulder has no argument 'x'; its arguments are: none"
    );
    assert!(matches!(
        err(
            "get_occupancy_at_locations_for_timestep",
            r#"{"locations": [[0,0]], "timestep": 5}"#
        ),
        ToolError::OutOfRange { .. }
    ));
    // integer-valued floats are accepted as integers
    assert!(t
        .call(
            &f,
            "get_future_trajectories_for_specific_objects",
            r#"{"object_ids": [1.0]}"#
        )
        .is_ok());
}
