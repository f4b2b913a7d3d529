//! Property: no plan, frame or parameter set makes `reflect` panic, its outcome keeps
//! its own invariants, and `colliding_steps` agrees with its checks.

use agent_driver_reflection::{
    colliding_steps, reflect, reflect_from, ReflectionCost, ReflectionParams,
};
use agent_driver_tools::frame::{Frame, Mode, Object, OccupancyForecast, Prediction, Vec2};
use agent_driver_tools::grid::{Grid, GridMeta};
use proptest::prelude::*;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -12.0f64..12.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(-0.0),
        1 => Just(1e300),
        1 => Just(-1e-300),
    ]
}

fn any_vec2() -> impl Strategy<Value = Vec2> {
    (any_f64(), any_f64()).prop_map(|(x, y)| Vec2::new(x, y))
}

fn any_grid() -> impl Strategy<Value = Grid> {
    (
        1usize..40,
        1usize..40,
        0.05f64..2.0,
        -15.0f64..0.0,
        -15.0f64..0.0,
        -4.0f64..4.0,
        any::<u64>(),
    )
        .prop_map(|(w, h, res, ox, oy, yaw, seed)| {
            let mut s = seed | 1;
            let data = (0..w * h)
                .map(|_| {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    match s % 5 {
                        0 => f32::NAN,
                        1 | 2 => 0.0,
                        _ => (s >> 40) as f32 / (1u64 << 24) as f32,
                    }
                })
                .collect();
            let meta = GridMeta {
                resolution: res,
                width: w,
                height: h,
                origin: Vec2::new(ox, oy),
                origin_yaw: yaw,
            };
            Grid::new(meta, data).expect("finite metadata")
        })
}

fn any_object() -> impl Strategy<Value = (Object, Option<Prediction>)> {
    (
        0u32..6,
        any_vec2(),
        any_f64(),
        any_f64(),
        any_f64(),
        prop::option::of((any_f64(), prop::collection::vec(any_vec2(), 0..14))),
    )
        .prop_map(|(id, position, yaw, length, width, pred)| {
            let object = Object {
                id,
                category: "car".into(),
                position,
                yaw,
                length,
                width,
                velocity: Vec2::default(),
            };
            let prediction = pred.map(|(time_step, waypoints)| Prediction {
                object_id: id,
                category: "car".into(),
                position,
                modes: vec![Mode {
                    confidence: 1.0,
                    time_step,
                    waypoints,
                }],
            });
            (object, prediction)
        })
}

fn any_frame() -> impl Strategy<Value = Frame> {
    (
        prop::option::of(prop::collection::vec(any_object(), 0..6)),
        prop::option::of((
            prop::collection::vec(any_f64(), 0..6),
            prop::collection::vec(any_grid(), 0..4),
        )),
    )
        .prop_map(|(objects, occupancy)| {
            let (objects, predictions) = match objects {
                Some(v) => {
                    let (o, p): (Vec<_>, Vec<_>) = v.into_iter().unzip();
                    (Some(o), Some(p.into_iter().flatten().collect()))
                }
                None => (None, None),
            };
            Frame {
                objects,
                predictions,
                occupancy: occupancy.map(|(times, grids)| OccupancyForecast { times, grids }),
                map: None,
            }
        })
}

fn any_params() -> impl Strategy<Value = ReflectionParams> {
    (
        prop_oneof![3 => Just(1.265), 1 => any_f64()],
        prop_oneof![3 => Just(7.89), 1 => any_f64(), 1 => Just(1e6)],
        prop_oneof![3 => Just(5.0), 1 => any_f64()],
        prop_oneof![3 => Just(0.0), 1 => any_f64()],
        0usize..40,
        any::<bool>(),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(
            |(sigma, alpha, radius_m, margin_m, max_iterations, object_cells, both, coupled)| {
                let mut p = ReflectionParams {
                    cost: if coupled {
                        ReflectionCost::Coupled
                    } else {
                        ReflectionCost::Reference
                    },
                    sigma,
                    alpha,
                    radius_m,
                    margin_m,
                    max_iterations,
                    object_cells,
                    ..ReflectionParams::default()
                };
                p.collision.require_both = both;
                p
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 600, ..ProptestConfig::default() })]

    #[test]
    fn reflect_never_panics(
        frame in any_frame(),
        plan in prop::array::uniform6(any_vec2()),
        params in any_params(),
    ) {
        let out = reflect(&frame, &plan, &params);
        prop_assert_eq!(out.collided_before, !out.colliding_steps_before.is_empty());
        prop_assert_eq!(out.collided_after, !out.colliding_steps_after.is_empty());
        prop_assert!(!out.detail.is_empty());
        // the stand-alone check is the one reflect runs, before and after
        prop_assert_eq!(colliding_steps(&frame, &plan, &params), out.colliding_steps_before.clone());
        prop_assert_eq!(colliding_steps(&frame, &out.waypoints, &params), out.colliding_steps_after.clone());
        if out.optimised {
            prop_assert!(out.waypoints.iter().all(|w| w.is_finite()));
            prop_assert!(out.collided_before);
            prop_assert!(out.cost_after <= out.cost_before, "{} > {}", out.cost_after, out.cost_before);
            let stages = if params.cost == ReflectionCost::Coupled { params.retries + 1 } else { 1 };
            prop_assert!(out.iterations <= params.max_iterations * stages);
        } else {
            for (got, given) in out.waypoints.iter().zip(&plan) {
                prop_assert_eq!(got.x.to_bits(), given.x.to_bits());
                prop_assert_eq!(got.y.to_bits(), given.y.to_bits());
            }
            prop_assert_eq!(out.collided_before, out.collided_after);
        }
        if plan.iter().any(|w| !w.is_finite()) {
            prop_assert!(!out.checked && out.collided_before);
        }
    }

    /// Cars near a random plan (detections and predictions only, so the sets come from the
    /// boxes): most plans flag, and the coupled cost's output is finite, re-checked, never
    /// costlier than the input and not behind the ego by more than the plan allows.
    #[test]
    fn coupled_output_near_cars_is_finite(
        cars in prop::collection::vec((2.0f64..30.0, -3.0f64..3.0, -0.5f64..0.5, 0.0f64..10.0), 1..5),
        speed in 0.0f64..16.0,
        wobble in prop::array::uniform6((-1.5f64..1.5, -1.0f64..1.0)),
    ) {
        let objects: Vec<Object> = cars
            .iter()
            .enumerate()
            .map(|(i, (x, y, yaw, _))| Object {
                id: i as u32,
                category: "car".into(),
                position: Vec2::new(*x, *y),
                yaw: *yaw,
                length: 4.5,
                width: 1.9,
                velocity: Vec2::default(),
            })
            .collect();
        let predictions = cars
            .iter()
            .enumerate()
            .map(|(i, (x, y, yaw, v))| Prediction {
                object_id: i as u32,
                category: "car".into(),
                position: Vec2::new(*x, *y),
                modes: vec![Mode {
                    confidence: 1.0,
                    time_step: 0.5,
                    waypoints: (1..=6)
                        .map(|k| {
                            let t = 0.5 * k as f64;
                            Vec2::new(x + v * t * yaw.cos(), y + v * t * yaw.sin())
                        })
                        .collect(),
                }],
            })
            .collect();
        let frame = Frame {
            objects: Some(objects),
            predictions: Some(predictions),
            occupancy: None,
            map: None,
        };
        let plan: [Vec2; 6] = std::array::from_fn(|i| {
            let t = 0.5 * (i + 1) as f64;
            Vec2::new(speed * t + wobble[i].0, wobble[i].1)
        });
        let params = ReflectionParams::default();
        let out = reflect_from(&frame, &plan, speed, &params);
        prop_assert!(out.checked, "{}", out.detail);
        prop_assert!(out.waypoints.iter().all(|w| w.is_finite()), "{:?}", out.waypoints);
        prop_assert_eq!(colliding_steps(&frame, &out.waypoints, &params), out.colliding_steps_after.clone());
        if out.optimised {
            prop_assert!(out.cost_after <= out.cost_before, "{} > {}", out.cost_after, out.cost_before);
            prop_assert!(out.stages <= params.retries + 1);
            // the reverse hinge holds the plan within its slack of the ego (0.5 m) and the
            // check's 1 m, unless the input itself went behind
            let behind = plan.iter().map(|w| -w.x).fold(0.0, f64::max);
            prop_assert!(out.waypoints.iter().all(|w| -w.x <= behind.max(1.0)), "{:?}", out.waypoints);
        } else {
            prop_assert_eq!(out.waypoints, plan);
        }
    }

    /// Finite plans at any start speed on a random frame: the coupled cost (the default)
    /// returns finite waypoints, the input's or better ones, and stops within its caps.
    #[test]
    fn coupled_output_is_finite(
        frame in any_frame(),
        plan in prop::array::uniform6((-12.0f64..12.0, -12.0f64..12.0).prop_map(|(x, y)| Vec2::new(x, y))),
        speed in prop_oneof![4 => 0.0f64..20.0, 1 => Just(f64::NAN), 1 => Just(-3.0), 1 => Just(1e300)],
        retries in 0usize..4,
    ) {
        let params = ReflectionParams { retries, ..ReflectionParams::default() };
        let out = reflect_from(&frame, &plan, speed, &params);
        prop_assert_eq!(out.cost, ReflectionCost::Coupled);
        prop_assert!(out.waypoints.iter().all(|w| w.is_finite()), "{:?}", out.waypoints);
        prop_assert_eq!(colliding_steps(&frame, &out.waypoints, &params), out.colliding_steps_after.clone());
        if out.optimised {
            prop_assert!(out.stages >= 1 && out.stages <= retries + 1);
            prop_assert!(out.iterations <= params.max_iterations * out.stages);
            prop_assert!(out.cost_after <= out.cost_before, "{} > {}", out.cost_after, out.cost_before);
        } else {
            prop_assert_eq!(out.waypoints, plan);
        }
    }
}
