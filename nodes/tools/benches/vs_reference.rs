//! The Rust half of the side-by-side with the reference Python (`tests/bench/tools_vs_reference.py`):
//! reads the frames and calls that script wrote (env `TOOLS_VS_REFERENCE_INPUT`, a JSON file
//! in base_link), times every call of every frame through `ToolRegistry::call` (argument
//! parsing and text building included) and prints one `RESULT {json}` line per function
//! with the median, p90 and p99 in microseconds. Without the variable it says so and exits 0,
//! so `cargo bench -p agent_driver_tools` still runs everywhere.

// a bench binary: its helpers need no public docs
#![allow(missing_docs)]

use std::collections::BTreeMap;
use std::hint::black_box;
use std::time::Instant;

use agent_driver_tools::frame::{
    Frame, MapLayers, Mode, Object, OccupancyForecast, Prediction, Vec2,
};
use agent_driver_tools::grid::{Grid, GridMeta};
use agent_driver_tools::{ToolParams, ToolRegistry};
use serde_json::Value;

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("field {k} is not a number: {v}"))
}

fn point(v: &Value) -> Vec2 {
    Vec2::new(v[0].as_f64().expect("x"), v[1].as_f64().expect("y"))
}

/// A 200 x 200 reference grid from `{"nonzero": [[index, value], ...]}` (the rest 0).
fn grid(v: &Value) -> Grid {
    let meta = GridMeta::reference();
    let mut data = vec![0.0f32; meta.width * meta.height];
    for cell in v["nonzero"].as_array().expect("nonzero") {
        let i = cell[0].as_u64().expect("index") as usize;
        data[i] = cell[1].as_f64().expect("value") as f32;
    }
    Grid::new(meta, data).expect("grid")
}

fn frame_of(v: &Value) -> Frame {
    let objects = v["objects"]
        .as_array()
        .expect("objects")
        .iter()
        .map(|o| Object {
            id: o["id"].as_u64().expect("id") as u32,
            category: o["category"].as_str().expect("category").into(),
            position: Vec2::new(f(o, "x"), f(o, "y")),
            yaw: f(o, "yaw"),
            length: f(o, "length"),
            width: f(o, "width"),
            velocity: Vec2::new(f(o, "vx"), f(o, "vy")),
        })
        .collect::<Vec<_>>();
    let predictions = v["predictions"]
        .as_array()
        .expect("predictions")
        .iter()
        .map(|p| Prediction {
            object_id: p["id"].as_u64().expect("id") as u32,
            category: p["category"].as_str().expect("category").into(),
            position: Vec2::new(f(p, "x"), f(p, "y")),
            modes: p["modes"]
                .as_array()
                .expect("modes")
                .iter()
                .map(|m| Mode {
                    confidence: f(m, "confidence"),
                    time_step: f(m, "time_step"),
                    waypoints: m["waypoints"]
                        .as_array()
                        .expect("wps")
                        .iter()
                        .map(point)
                        .collect(),
                })
                .collect(),
        })
        .collect();
    let occ = &v["occupancy"];
    let occupancy = OccupancyForecast {
        times: occ["times"]
            .as_array()
            .expect("times")
            .iter()
            .map(|t| t.as_f64().expect("time"))
            .collect(),
        grids: occ["grids"]
            .as_array()
            .expect("grids")
            .iter()
            .map(grid)
            .collect(),
    };
    let layers: BTreeMap<String, Grid> = v["map"]
        .as_object()
        .expect("map")
        .iter()
        .map(|(k, g)| (k.clone(), grid(g)))
        .collect();
    Frame {
        objects: Some(objects),
        predictions: Some(predictions),
        occupancy: Some(occupancy),
        map: Some(MapLayers { layers }),
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    // linear interpolation, as numpy's default, so both sides use the same statistic
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

fn main() {
    let Ok(path) = std::env::var("TOOLS_VS_REFERENCE_INPUT") else {
        println!(
            "vs_reference: TOOLS_VS_REFERENCE_INPUT is not set; run tests/bench/tools_vs_reference.py, which writes the input and sets it"
        );
        return;
    };
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("reading {path}: {e}"));
    let input: Value = serde_json::from_str(&text).expect("input JSON");
    let rounds = input["rounds"].as_u64().unwrap_or(1) as usize;
    let frames: Vec<(Frame, Vec<(String, String)>)> = input["frames"]
        .as_array()
        .expect("frames")
        .iter()
        .map(|fv| {
            let calls = fv["calls"]
                .as_array()
                .expect("calls")
                .iter()
                .map(|c| {
                    (
                        c[0].as_str().expect("name").to_string(),
                        c[1].as_str().expect("args").to_string(),
                    )
                })
                .collect();
            (frame_of(fv), calls)
        })
        .collect();
    let tools = ToolRegistry::new(ToolParams::default());
    let names: Vec<String> = frames[0].1.iter().map(|c| c.0.clone()).collect();
    for (i, name) in names.iter().enumerate() {
        // warm-up on the first frame, then one call per frame and round
        for _ in 0..3 {
            let (fr, calls) = &frames[0];
            black_box(tools.call(fr, name, &calls[i].1).expect("call"));
        }
        let mut samples = Vec::with_capacity(rounds * frames.len());
        let mut chars = 0usize;
        for _ in 0..rounds {
            for (fr, calls) in &frames {
                let args = &calls[i].1;
                let t0 = Instant::now();
                let out = tools.call(black_box(fr), name, black_box(args));
                let dt = t0.elapsed();
                let out = out.unwrap_or_else(|e| panic!("{name}({args}): {e}"));
                chars += out.text.len();
                black_box(out);
                samples.push(dt.as_secs_f64() * 1e6);
            }
        }
        samples.sort_by(f64::total_cmp);
        println!(
            "RESULT {}",
            serde_json::json!({
                "function": name,
                "n": samples.len(),
                "median_us": percentile(&samples, 0.5),
                "p90_us": percentile(&samples, 0.9),
                "p99_us": percentile(&samples, 0.99),
                "mean_chars": chars as f64 / samples.len() as f64,
            })
        );
    }
}
