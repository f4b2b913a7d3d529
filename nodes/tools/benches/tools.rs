//! Per-function latency of the tool library on a reference-sized frame: 200 x 200 grids of
//! 0.5 m, 5 occupancy frames, 4 map layers, 50 objects with 3-mode predictions.
//! Run: `cargo bench -p agent_driver_tools --bench tools`.

// criterion_group! defines an undocumented `pub fn` (the workspace warns on missing docs)
#![allow(missing_docs)]

use std::hint::black_box;
use std::time::Duration;

use agent_driver_tools::frame::{
    layer, Frame, MapLayers, Mode, Object, OccupancyForecast, Prediction, Vec2,
};
use agent_driver_tools::grid::{Grid, GridMeta};
use agent_driver_tools::map::{side_distances, side_distances_walk};
use agent_driver_tools::occupancy::check_collision;
use agent_driver_tools::params::ToolParams;
use agent_driver_tools::ToolRegistry;
use criterion::{criterion_group, criterion_main, Criterion};

/// A deterministic pseudo-random sequence (no extra dependency).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn frame() -> Frame {
    let mut rng = Lcg(42);
    let meta = GridMeta::reference();
    let mut objects = Vec::new();
    let mut predictions = Vec::new();
    for id in 0..50u32 {
        let p = Vec2::new(rng.next() * 80.0 - 40.0, rng.next() * 40.0 - 20.0);
        let v = Vec2::new(rng.next() * 10.0 - 5.0, rng.next() * 2.0 - 1.0);
        objects.push(Object {
            id,
            category: "car".into(),
            position: p,
            yaw: rng.next() * 6.0 - 3.0,
            length: 4.5,
            width: 1.9,
            velocity: v,
        });
        let modes = (0..3)
            .map(|m| Mode {
                confidence: 0.6 - 0.2 * m as f64,
                time_step: 0.5,
                waypoints: (1..=12)
                    .map(|k| {
                        Vec2::new(
                            p.x + v.x * 0.5 * k as f64,
                            p.y + v.y * 0.5 * k as f64 * m as f64,
                        )
                    })
                    .collect(),
            })
            .collect();
        predictions.push(Prediction {
            object_id: id,
            category: "car".into(),
            position: p,
            modes,
        });
    }
    let grid = |f: &dyn Fn(usize, usize) -> f32| {
        let data = (0..40000).map(|i| f(i % 200, i / 200)).collect();
        Grid::new(meta, data).unwrap()
    };
    let occupancy = OccupancyForecast {
        times: vec![0.0, 0.5, 1.0, 1.5, 2.0],
        grids: (0..5)
            .map(|t| {
                let objs = objects.clone();
                grid(&move |c, r| {
                    let q = meta.centre_of(c, r);
                    let hit = objs.iter().any(|o| {
                        let x = o.position.x + o.velocity.x * 0.5 * t as f64;
                        (q.x - x).abs() < 2.25 && (q.y - o.position.y).abs() < 0.95
                    });
                    if hit {
                        0.8
                    } else {
                        0.0
                    }
                })
            })
            .collect(),
    };
    let mut map = MapLayers::default();
    // road: 12 m wide along x, dividers every 3.5 m, boundaries at the edges, a crossing 15 m ahead
    let y_of = |r: usize| -50.0 + (r as f64 + 0.5) * 0.5;
    let x_of = |c: usize| -50.0 + (c as f64 + 0.5) * 0.5;
    map.layers.insert(
        layer::DRIVABLE.into(),
        grid(&|_, r| if y_of(r).abs() < 6.0 { 1.0 } else { 0.0 }),
    );
    map.layers.insert(
        layer::BOUNDARY.into(),
        grid(&|_, r| {
            if (y_of(r).abs() - 6.0).abs() < 0.25 {
                0.9
            } else {
                0.0
            }
        }),
    );
    map.layers.insert(
        layer::LANE_DIVIDER.into(),
        grid(&|_, r| {
            if (y_of(r).abs() - 1.75).abs() < 0.25 {
                0.9
            } else {
                0.0
            }
        }),
    );
    map.layers.insert(
        layer::PED_CROSSING.into(),
        grid(&|c, r| {
            if (x_of(c) - 15.0).abs() < 2.0 && y_of(r).abs() < 6.0 {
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
        map: Some(map),
    }
}

fn bench(c: &mut Criterion) {
    let frame = frame();
    let tools = ToolRegistry::new(ToolParams::default());
    let range = r#"{"x_start": -10, "x_end": 10, "y_start": 0, "y_end": 30}"#;
    let locs = r#"{"locations": [[0, 0], [1.5, 5], [-3, 10], [2, 20], [0, 30]]}"#;
    let traj = r#"{"trajectory": [[0, 2], [0.1, 4], [0.2, 6], [0.4, 8], [0.6, 10], [0.9, 12]]}"#;
    let calls: Vec<(&str, String)> = vec![
        ("get_leading_object_detection", "{}".into()),
        ("get_surrounding_object_detections", "{}".into()),
        ("get_front_object_detections", "{}".into()),
        ("get_object_detections_in_range", range.into()),
        ("get_all_object_detections", "{}".into()),
        ("get_leading_object_future_trajectory", "{}".into()),
        (
            "get_future_trajectories_for_specific_objects",
            r#"{"object_ids": [1, 2, 3]}"#.into(),
        ),
        ("get_future_trajectories_in_range", range.into()),
        (
            "get_future_waypoint_of_specific_objects_at_timestep",
            r#"{"object_ids": [1, 2, 3], "timestep": 4}"#.into(),
        ),
        ("get_all_future_trajectories", "{}".into()),
        (
            "get_occupancy_at_locations_for_timestep",
            locs.replace('}', r#", "timestep": 2}"#),
        ),
        ("check_collision_for_planned_trajectory", traj.into()),
        ("get_drivable_at_locations", locs.into()),
        ("check_drivable_of_planned_trajectory", traj.into()),
        (
            "get_lane_category_at_locations",
            locs.replace('}', r#", "return_prob": true}"#),
        ),
        ("get_distance_to_shoulder_at_locations", locs.into()),
        ("get_current_shoulder", "{}".into()),
        ("get_distance_to_lane_divider_at_locations", locs.into()),
        ("get_current_lane_divider", "{}".into()),
        ("get_nearest_pedestrian_crossing", "{}".into()),
    ];
    let mut g = c.benchmark_group("tools");
    for (name, args) in &calls {
        tools.call(&frame, name, args).expect(name);
        g.bench_function(*name, |b| {
            b.iter(|| {
                tools
                    .call(black_box(&frame), name, black_box(args))
                    .unwrap()
            })
        });
    }
    let plan: Vec<Vec2> = (1..=6)
        .map(|k| Vec2::new(2.0 * k as f64, 0.1 * k as f64))
        .collect();
    let cp = ToolParams::default().collision;
    g.bench_function("check_collision (library, 50 objects)", |b| {
        b.iter(|| check_collision(black_box(&frame), black_box(&plan), &cp))
    });
    g.finish();

    // The lateral search alone, row slices against the point-by-point walk it replaced
    // (same frame, same run): the ego and the five locations of the map calls above, in
    // base_link (text (x right, y forward) -> base_link (y, -x)).
    let boundary = frame
        .map
        .as_ref()
        .and_then(|m| m.get(layer::BOUNDARY))
        .expect("boundary layer");
    let p = ToolParams::default();
    let points: Vec<Vec2> = [
        [0.0, 0.0],
        [1.5, 5.0],
        [-3.0, 10.0],
        [2.0, 20.0],
        [0.0, 30.0],
    ]
    .iter()
    .map(|t| p.text_frame.from_text(*t))
    .collect();
    let mut s = c.benchmark_group("shoulder_search");
    s.bench_function("row_slices (5 locations)", |b| {
        b.iter(|| {
            for q in &points {
                black_box(side_distances(black_box(boundary), &p, *q));
            }
        })
    });
    s.bench_function("walk (5 locations)", |b| {
        b.iter(|| {
            for q in &points {
                black_box(side_distances_walk(black_box(boundary), &p, *q));
            }
        })
    });
    s.finish();

    // Where a single-lookup call spends its time: the function alone against the whole
    // registry call (JSON argument parsing, dispatch) on the same arguments.
    let traj_pts: Vec<[f64; 2]> = vec![
        [0.0, 2.0],
        [0.1, 4.0],
        [0.2, 6.0],
        [0.4, 8.0],
        [0.6, 10.0],
        [0.9, 12.0],
    ];
    let mut d = c.benchmark_group("drivable_split");
    d.bench_function(
        "check_drivable_of_planned_trajectory (function only)",
        |b| {
            b.iter(|| {
                agent_driver_tools::map::check_drivable_of_planned_trajectory(
                    black_box(&frame),
                    &p,
                    black_box(&traj_pts),
                )
            })
        },
    );
    d.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .sample_size(20);
    targets = bench
}
criterion_main!(benches);
