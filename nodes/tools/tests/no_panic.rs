//! Property: no frame and no arguments make any function panic; every call answers
//! with text or a typed error.

use agent_driver_tools::frame::{
    layer, Frame, MapLayers, Mode, Object, OccupancyForecast, Prediction, Vec2,
};
use agent_driver_tools::grid::{Grid, GridMeta};
use agent_driver_tools::params::ToolParams;
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::ToolRegistry;
use proptest::prelude::*;
use serde_json::{json, Value};

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        -60.0f64..60.0,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(-0.0),
        Just(1e300),
        Just(49.999_999),
        Just(-50.0),
    ]
}

fn any_vec2() -> impl Strategy<Value = Vec2> {
    (any_f64(), any_f64()).prop_map(|(x, y)| Vec2::new(x, y))
}

fn any_grid() -> impl Strategy<Value = Grid> {
    (
        1usize..12,
        1usize..12,
        0.1f64..3.0,
        any_vec2(),
        -4.0f64..4.0,
        any::<u64>(),
    )
        .prop_filter_map("finite origin", |(w, h, res, origin, yaw, seed)| {
            let data = (0..w * h)
                .map(|i| match (seed.rotate_left(i as u32) & 7) as u8 {
                    0 => f32::NAN,
                    k => f32::from(k) / 7.0,
                })
                .collect();
            Grid::new(
                GridMeta {
                    resolution: res,
                    width: w,
                    height: h,
                    origin,
                    origin_yaw: yaw,
                },
                data,
            )
            .ok()
        })
}

fn any_frame() -> impl Strategy<Value = Frame> {
    let object =
        (0u32..6, any_vec2(), any_f64(), any_f64(), any_f64()).prop_map(|(id, p, yaw, l, w)| {
            Object {
                id,
                category: "car".into(),
                position: p,
                yaw,
                length: l,
                width: w,
                velocity: Vec2::default(),
            }
        });
    let mode = (any_f64(), prop::collection::vec(any_vec2(), 0..8)).prop_map(|(ts, wps)| Mode {
        confidence: 0.5,
        time_step: ts,
        waypoints: wps,
    });
    let pred =
        (0u32..6, any_vec2(), prop::collection::vec(mode, 0..3)).prop_map(|(id, p, modes)| {
            Prediction {
                object_id: id,
                category: "car".into(),
                position: p,
                modes,
            }
        });
    let occ =
        prop::collection::vec((any_f64(), any_grid()), 0..4).prop_map(|v| OccupancyForecast {
            times: v.iter().map(|x| x.0).collect(),
            grids: v.into_iter().map(|x| x.1).collect(),
        });
    let map = prop::collection::vec((0usize..4, any_grid()), 0..4).prop_map(|v| {
        let mut m = MapLayers::default();
        for (i, g) in v {
            m.layers.insert(layer::ALL[i].to_string(), g);
        }
        m
    });
    (
        prop::option::of(prop::collection::vec(object, 0..6)),
        prop::option::of(prop::collection::vec(pred, 0..6)),
        prop::option::of(occ),
        prop::option::of(map),
    )
        .prop_map(|(objects, predictions, occupancy, map)| Frame {
            objects,
            predictions,
            occupancy,
            map,
        })
}

fn any_json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        (-1000i64..1000).prop_map(|i| json!(i)),
        (-200.0f64..200.0).prop_map(|x| json!(x)),
        Just(json!(1e308)),
        Just(json!(u64::MAX)),
        "[a-z]{0,4}".prop_map(Value::String),
    ];
    leaf.prop_recursive(3, 20, 4, |inner| {
        prop::collection::vec(inner, 0..5).prop_map(Value::Array)
    })
}

fn any_args() -> impl Strategy<Value = String> {
    let names = prop::sample::select(vec![
        "x_start",
        "x_end",
        "y_start",
        "y_end",
        "locations",
        "trajectory",
        "object_ids",
        "timestep",
        "return_prob",
        "return_score",
        "other",
    ]);
    prop_oneof![
        prop::collection::btree_map(names, any_json(), 0..6)
            .prop_map(|m| serde_json::to_string(&m).unwrap()),
        Just("{".to_string()),
        Just("\u{0}".to_string()),
        Just("[]".to_string()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn no_input_panics(frame in any_frame(), args in any_args(), which in 0usize..21, rep in any::<bool>()) {
        let mut params = ToolParams::default();
        if rep {
            params.text_frame = TextFrame::Rep103;
        }
        let tools = ToolRegistry::new(params);
        let names = tools.names();
        let name = names.get(which).copied().unwrap_or("no_such_function");
        match tools.call(&frame, name, &args) {
            Ok(out) => prop_assert!(!out.text.is_empty()),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn valid_calls_always_answer(frame in any_frame(), x in -50.0f64..50.0, y in -50.0f64..50.0, t in 0usize..5) {
        let tools = ToolRegistry::new(ToolParams::default());
        let locs = json!([[x, y], [y, x]]);
        let args = [
            ("get_occupancy_at_locations_for_timestep", json!({"locations": locs, "timestep": t})),
            ("check_collision_for_planned_trajectory", json!({"trajectory": locs})),
            ("get_distance_to_shoulder_at_locations", json!({"locations": locs})),
            ("get_future_waypoint_of_specific_objects_at_timestep", json!({"object_ids": [0, 1, 2], "timestep": t + 1})),
            ("get_future_trajectories_in_range", json!({"x_start": x, "x_end": y, "y_start": -x, "y_end": 3})),
        ];
        for (name, a) in args {
            let out = tools.call(&frame, name, &a.to_string());
            prop_assert!(out.is_ok(), "{name}: {:?}", out);
        }
    }
}
