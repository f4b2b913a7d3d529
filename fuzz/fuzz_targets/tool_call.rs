//! The tool-server hands `ToolRegistry::call` whatever function name and JSON text the LLM
//! sent. Input: the function name up to the first newline (a leading byte below 0x20 picks
//! one of the real names, so the argument checks of every function get exercised), then the
//! argument text. Every call must answer with a result or a typed error, never panic.
#![no_main]

use std::sync::OnceLock;

use agent_driver_tools::frame::{
    layer, Frame, MapLayers, Mode, Object, OccupancyForecast, Prediction, Vec2,
};
use agent_driver_tools::grid::{Grid, GridMeta};
use agent_driver_tools::{ToolParams, ToolRegistry};
use libfuzzer_sys::fuzz_target;

/// A small but complete frame: objects with predictions, a 3-step forecast, all map layers.
fn frame() -> &'static Frame {
    static FRAME: OnceLock<Frame> = OnceLock::new();
    FRAME.get_or_init(|| {
        let meta = GridMeta {
            resolution: 0.5,
            width: 80,
            height: 60,
            origin: Vec2::new(-20.0, -15.0),
            origin_yaw: 0.0,
        };
        let grid = |f: &dyn Fn(Vec2) -> f32| {
            let data = (0..80 * 60)
                .map(|i| f(meta.centre_of(i % 80, i / 80)))
                .collect();
            Grid::new(meta, data).expect("80 x 60")
        };
        let objects: Vec<Object> = (0..6u32)
            .map(|id| Object {
                id,
                category: ["car", "truck", "pedestrian"][id as usize % 3].into(),
                position: Vec2::new(4.0 * id as f64 - 6.0, if id % 2 == 0 { 0.0 } else { 3.5 }),
                yaw: 0.1 * id as f64,
                length: 4.5,
                width: 1.9,
                velocity: Vec2::new(2.0, 0.0),
            })
            .collect();
        let predictions = objects
            .iter()
            .map(|o| Prediction {
                object_id: o.id,
                category: o.category.clone(),
                position: o.position,
                modes: vec![Mode {
                    confidence: 0.8,
                    time_step: 0.5,
                    waypoints: (1..=12)
                        .map(|k| Vec2::new(o.position.x + k as f64, o.position.y))
                        .collect(),
                }],
            })
            .collect();
        let occupancy = OccupancyForecast {
            times: vec![0.0, 0.5, 1.0],
            grids: (0..3)
                .map(|k| {
                    grid(&move |q| {
                        if (q.x - 6.0 - k as f64).abs() < 2.0 && q.y.abs() < 1.0 {
                            0.9
                        } else if q.x > 15.0 {
                            f32::NAN
                        } else {
                            0.0
                        }
                    })
                })
                .collect(),
        };
        let mut layers = std::collections::BTreeMap::new();
        layers.insert(
            layer::DRIVABLE.to_string(),
            grid(&|q| if q.y.abs() < 5.0 { 1.0 } else { 0.0 }),
        );
        layers.insert(
            layer::LANE_DIVIDER.to_string(),
            grid(&|q| if (q.y - 1.75).abs() < 0.25 { 0.9 } else { 0.0 }),
        );
        layers.insert(
            layer::PED_CROSSING.to_string(),
            grid(&|q| if (q.x - 12.0).abs() < 2.0 { 0.9 } else { 0.0 }),
        );
        layers.insert(
            layer::BOUNDARY.to_string(),
            grid(&|q| {
                if (q.y.abs() - 5.0).abs() < 0.25 {
                    0.9
                } else {
                    0.0
                }
            }),
        );
        Frame {
            objects: Some(objects),
            predictions: Some(predictions),
            occupancy: Some(occupancy),
            map: Some(MapLayers { layers }),
        }
    })
}

fn registry() -> &'static ToolRegistry {
    static REGISTRY: OnceLock<ToolRegistry> = OnceLock::new();
    REGISTRY.get_or_init(|| ToolRegistry::new(ToolParams::default()))
}

fuzz_target!(|data: &[u8]| {
    let tools = registry();
    let (head, args) = match data.iter().position(|b| *b == b'\n') {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let names = tools.names();
    let name = match head.first() {
        Some(b) if *b < 0x20 => names[*b as usize % names.len()].to_string(),
        _ => String::from_utf8_lossy(head).into_owned(),
    };
    let args = String::from_utf8_lossy(args);
    match tools.call(frame(), &name, &args) {
        Ok(out) => assert!(!out.text.is_empty(), "{name}: empty text"),
        Err(e) => assert!(!e.to_string().is_empty()),
    }
});
