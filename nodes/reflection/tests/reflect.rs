//! Self-reflection, specified by example: given a frame and a plan, what `reflect` returns
//! with the reference's cost (the coupled cost's examples are in `tests/coupled.rs`).

use agent_driver_reflection::{reflect, Objective, ReflectionCost, ReflectionParams, WAYPOINTS};
use agent_driver_tools::frame::{Frame, Mode, Object, OccupancyForecast, Prediction, Vec2};
use agent_driver_tools::grid::{Grid, GridMeta};

const TIMES: [f64; 5] = [0.0, 0.5, 1.0, 1.5, 2.0];

/// The defaults with the reference's cost, which these examples specify bit for bit.
fn reference() -> ReflectionParams {
    ReflectionParams {
        cost: ReflectionCost::Reference,
        ..ReflectionParams::default()
    }
}

/// A reference-geometry grid (200 x 200, 0.5 m) with `value(centre)` per cell.
fn grid(value: impl Fn(Vec2) -> f32) -> Grid {
    let meta = GridMeta::reference();
    let data = (0..40_000)
        .map(|i| value(meta.centre_of(i % 200, i / 200)))
        .collect();
    Grid::new(meta, data).unwrap()
}

fn in_box(q: Vec2, centre: Vec2, length: f64, width: f64) -> bool {
    (q.x - centre.x).abs() <= length / 2.0 && (q.y - centre.y).abs() <= width / 2.0
}

fn car(id: u32, position: Vec2) -> Object {
    Object {
        id,
        category: "car".into(),
        position,
        yaw: 0.0,
        length: 4.5,
        width: 1.9,
        velocity: Vec2::default(),
    }
}

/// A parked car at `at`, also in every occupancy frame.
fn parked_car(at: Vec2) -> Frame {
    let g = grid(|q| if in_box(q, at, 4.5, 1.9) { 0.9 } else { 0.0 });
    Frame {
        objects: Some(vec![car(7, at)]),
        predictions: None,
        occupancy: Some(OccupancyForecast {
            times: TIMES.to_vec(),
            grids: vec![g; 5],
        }),
        map: None,
    }
}

fn straight(step: f64, lateral: f64) -> [Vec2; WAYPOINTS] {
    std::array::from_fn(|i| Vec2::new(step * (i + 1) as f64, lateral * (i + 1) as f64))
}

fn bits(p: &[Vec2; WAYPOINTS]) -> Vec<(u64, u64)> {
    p.iter().map(|v| (v.x.to_bits(), v.y.to_bits())).collect()
}

#[test]
fn moves_waypoints_out_of_a_parked_car() {
    let frame = parked_car(Vec2::new(6.0, 0.0));
    let plan = straight(1.0, 0.02);
    let p = reference();
    let out = reflect(&frame, &plan, &p);
    assert!(out.checked && out.collided_before, "{}", out.detail);
    assert_eq!(out.colliding_steps_before, vec![1, 2, 3, 4, 5]);
    // in text, waypoints count from 1 (as the prompts and the collision tool do)
    assert!(
        out.detail.starts_with("collision at waypoint 2 (") && !out.detail.contains("; 1 ("),
        "{}",
        out.detail
    );
    assert!(out.optimised, "{}", out.detail);
    assert!(!out.collided_after, "{}", out.detail);
    assert!(out.colliding_steps_after.is_empty());
    assert!(out.cost_after < out.cost_before, "{}", out.detail);
    // the cost is the one an independent evaluation of the objective gives
    let j = Objective::new(&frame, &plan, &p);
    assert_eq!(out.cost_before, j.value(&plan));
    assert_eq!(out.cost_after, j.value(&out.waypoints));
    // the waypoint that sat inside the car left it sideways by more than half both widths
    assert!(
        out.waypoints[5].y.abs() > (1.85 + 1.9) / 2.0,
        "{:?}",
        out.waypoints
    );
    assert!(
        out.detail.contains("optimised plan is clear"),
        "{}",
        out.detail
    );
}

#[test]
fn clear_plan_is_returned_bit_for_bit() {
    let frame = parked_car(Vec2::new(30.0, 0.0));
    // values whose bits a round trip through arithmetic would change
    let plan: [Vec2; WAYPOINTS] = std::array::from_fn(|i| {
        Vec2::new(
            0.1 + 0.2 * (i + 1) as f64,
            if i == 0 { -0.0 } else { 1e-17 },
        )
    });
    let out = reflect(&frame, &plan, &reference());
    assert_eq!(bits(&out.waypoints), bits(&plan));
    assert!(out.checked && !out.collided_before && !out.collided_after && !out.optimised);
    assert_eq!(out.iterations, 0);
    assert_eq!(out.detail, "no collision: plan kept");
}

#[test]
fn converges_within_its_iteration_cap_to_a_minimum() {
    let frame = parked_car(Vec2::new(6.0, 0.0));
    let plan = straight(1.0, 0.02);
    let p = reference();
    let out = reflect(&frame, &plan, &p);
    assert!(out.converged, "{}", out.detail);
    assert!(out.iterations > 0 && out.iterations <= p.max_iterations);
    // first-order and second-order conditions at the result
    let j = Objective::new(&frame, &plan, &p);
    let g = j.gradient(&out.waypoints);
    assert!(g.norm() <= 1e-6, "gradient {g}");
    let eig = j.hessian(&out.waypoints).symmetric_eigen().eigenvalues;
    assert!(eig.min() > 0.0, "Hessian eigenvalues {eig}");

    // capped at one iteration: stops there, not converged, still no worse than the input
    let one = ReflectionParams {
        max_iterations: 1,
        ..p.clone()
    };
    let capped = reflect(&frame, &plan, &one);
    assert_eq!(capped.iterations, 1);
    assert!(!capped.converged, "{}", capped.detail);
    assert!(capped.detail.contains("without converging"));
    assert!(capped.cost_after < capped.cost_before);
    assert!(out.cost_after <= capped.cost_after);
}

#[test]
fn obstacles_beyond_the_radius_are_ignored() {
    // a car at the plan and a wall 6 m to the side of every waypoint
    let at = Vec2::new(6.0, 0.0);
    let plan = straight(1.0, 0.02);
    let near = grid(|q| if in_box(q, at, 4.5, 1.9) { 0.9 } else { 0.0 });
    let with_wall = grid(|q| {
        if in_box(q, at, 4.5, 1.9) || (q.y > 6.2 && q.y < 9.0 && q.x > -5.0 && q.x < 15.0) {
            0.9
        } else {
            0.0
        }
    });
    let frame = |g: Grid| Frame {
        objects: Some(vec![car(7, at)]),
        occupancy: Some(OccupancyForecast {
            times: TIMES.to_vec(),
            grids: vec![g; 5],
        }),
        ..Frame::default()
    };
    let p = reference();
    let (a, b) = (frame(near), frame(with_wall));
    let ja = Objective::new(&a, &plan, &p);
    let jb = Objective::new(&b, &plan, &p);
    assert_eq!(ja.obstacle_count(), jb.obstacle_count());
    for (i, w) in plan.iter().enumerate() {
        for q in jb.obstacles(i) {
            assert!(
                q.distance(*w) <= p.radius_m,
                "{q:?} is {} m away",
                q.distance(*w)
            );
        }
    }
    let (ra, rb) = (reflect(&a, &plan, &p), reflect(&b, &plan, &p));
    assert!(ra.optimised);
    assert_eq!(bits(&ra.waypoints), bits(&rb.waypoints));
    // a larger radius reaches the wall and changes the result
    let wide = ReflectionParams { radius_m: 9.0, ..p };
    assert!(Objective::new(&b, &plan, &wide).obstacle_count() > ja.obstacle_count());
    assert_ne!(
        bits(&reflect(&b, &plan, &wide).waypoints),
        bits(&ra.waypoints)
    );
}

#[test]
fn gradient_and_hessian_match_finite_differences() {
    let frame = parked_car(Vec2::new(6.0, 0.3));
    let plan = straight(1.0, 0.02);
    let j = Objective::new(&frame, &plan, &reference());
    assert!(j.obstacle_count() > 100);
    let h = 1e-5;
    // points inside, at the edge of and beside the car
    for shift in [
        Vec2::new(0.0, 0.0),
        Vec2::new(0.3, -0.7),
        Vec2::new(-1.1, 1.6),
    ] {
        let tau = plan.map(|p| Vec2::new(p.x + shift.x, p.y + shift.y));
        let g = j.gradient(&tau);
        let hess = j.hessian(&tau);
        for k in 0..12 {
            let moved = |d: f64| {
                let mut t = tau;
                if k % 2 == 0 {
                    t[k / 2].x += d;
                } else {
                    t[k / 2].y += d;
                }
                t
            };
            let fd = (j.value(&moved(h)) - j.value(&moved(-h))) / (2.0 * h);
            assert!(
                (fd - g[k]).abs() <= 1e-6 * (1.0 + g[k].abs()),
                "d/dv{k}: analytic {} vs finite difference {fd}",
                g[k]
            );
            let dg = (j.gradient(&moved(h)) - j.gradient(&moved(-h))) / (2.0 * h);
            for m in 0..12 {
                assert!(
                    (dg[m] - hess[(m, k)]).abs() <= 1e-5 * (1.0 + hess[(m, k)].abs()),
                    "H[{m},{k}]: analytic {} vs finite difference {}",
                    hess[(m, k)],
                    dg[m]
                );
            }
        }
    }
}

#[test]
fn each_waypoint_sees_the_forecast_frame_of_its_time() {
    // frame k has one occupied 1 m block at x = 10 + 2k; waypoints all sit at x = 12.
    let grids: Vec<Grid> = (0..5)
        .map(|k| {
            let cx = 10.0 + 2.0 * k as f64;
            grid(move |q| {
                if in_box(q, Vec2::new(cx, 0.0), 1.0, 1.0) {
                    0.5
                } else {
                    0.0
                }
            })
        })
        .collect();
    let frame = Frame {
        occupancy: Some(OccupancyForecast {
            times: TIMES.to_vec(),
            grids,
        }),
        ..Frame::default()
    };
    let plan = [Vec2::new(12.0, 0.0); WAYPOINTS];
    let p = ReflectionParams {
        radius_m: 30.0,
        ..reference()
    };
    let j = Objective::new(&frame, &plan, &p);
    let mean_x = |step: usize| {
        let o = j.obstacles(step);
        assert_eq!(o.len(), 4, "step {step}");
        o.iter().map(|q| q.x).sum::<f64>() / o.len() as f64
    };
    // 0.5 s -> frame 1 (x 12), 1.0 s -> 14, 1.5 s -> 16, 2.0 s -> 18, 2.5 s and 3.0 s hold 18
    for (step, want) in [
        (0, 12.0),
        (1, 14.0),
        (2, 16.0),
        (3, 18.0),
        (4, 18.0),
        (5, 18.0),
    ] {
        assert!(
            (mean_x(step) - want).abs() < 1e-9,
            "step {step}: {}",
            mean_x(step)
        );
    }
}

#[test]
fn predicted_boxes_repel_when_there_is_no_forecast() {
    // a car driving towards the ego's lane position: its box at 1.5 s sits on waypoint 2
    let oncoming = Object {
        velocity: Vec2::new(-4.0, 0.0),
        ..car(3, Vec2::new(12.0, 0.0))
    };
    let pred = Prediction {
        object_id: 3,
        category: "car".into(),
        position: oncoming.position,
        modes: vec![Mode {
            confidence: 1.0,
            time_step: 0.5,
            waypoints: (1..=12)
                .map(|k| Vec2::new(12.0 - 2.0 * k as f64, 0.0))
                .collect(),
        }],
    };
    let frame = Frame {
        objects: Some(vec![oncoming]),
        predictions: Some(vec![pred]),
        ..Frame::default()
    };
    let plan = straight(2.0, 0.05);
    let p = reference();
    let out = reflect(&frame, &plan, &p);
    assert!(out.collided_before && out.optimised, "{}", out.detail);
    assert!(out.detail.contains("object 3"), "{}", out.detail);
    assert!(out
        .detail
        .ends_with("(no occupancy forecast in this frame)"));
    let j = Objective::new(&frame, &plan, &p);
    // waypoint 2 (1.5 s) has the car's box around it: (12 - 6) = 6 m, the plan's 6 m
    let o = j.obstacles(2);
    assert!(!o.is_empty());
    let mean = o
        .iter()
        .fold(Vec2::default(), |a, q| Vec2::new(a.x + q.x, a.y + q.y));
    let n = o.len() as f64;
    assert!((mean.x / n - 6.0).abs() < 0.5, "{:?}", mean);

    // the reference's setting: forecast cells only, so nothing repels and the plan is kept
    let reference = ReflectionParams {
        object_cells: false,
        ..p
    };
    let kept = reflect(&frame, &plan, &reference);
    assert!(kept.collided_before && kept.collided_after && !kept.optimised);
    assert_eq!(bits(&kept.waypoints), bits(&plan));
    assert!(
        kept.detail.contains("no obstacle cell lies within 5 m"),
        "{}",
        kept.detail
    );
}

#[test]
fn leaves_a_symmetric_saddle_along_negative_curvature() {
    // a 2 m x 2 m block centred exactly on every waypoint: the gradient is zero there
    let centre = Vec2::new(5.25, 0.25); // a cell centre of the reference grid
    let g = grid(|q| {
        if (q.x - centre.x).abs() < 1.1 && (q.y - centre.y).abs() < 1.1 {
            0.8
        } else {
            0.0
        }
    });
    let frame = Frame {
        occupancy: Some(OccupancyForecast {
            times: TIMES.to_vec(),
            grids: vec![g; 5],
        }),
        ..Frame::default()
    };
    let plan = [centre; WAYPOINTS];
    let p = reference();
    let j = Objective::new(&frame, &plan, &p);
    assert!(j.gradient(&plan).norm() < 1e-9);
    let out = reflect(&frame, &plan, &p);
    assert!(out.optimised && out.converged, "{}", out.detail);
    for w in out.waypoints {
        assert!(w.distance(centre) > 1.0, "{w:?}");
    }
    assert!(out.cost_after < out.cost_before);
}

#[test]
fn bad_input_gives_a_reason_not_a_panic() {
    let frame = parked_car(Vec2::new(6.0, 0.0));
    let mut plan = straight(1.0, 0.0);
    plan[3].y = f64::NAN;
    let out = reflect(&frame, &plan, &reference());
    assert!(!out.checked && out.collided_before && out.collided_after && !out.optimised);
    assert_eq!(out.colliding_steps_before, vec![3]);
    assert_eq!(bits(&out.waypoints), bits(&plan));
    assert!(out.detail.contains("[3] are not finite"), "{}", out.detail);

    let empty = reflect(&Frame::default(), &straight(1.0, 0.0), &reference());
    assert!(!empty.checked && !empty.collided_before && !empty.optimised);
    assert!(empty
        .detail
        .contains("no occupancy forecast and no detections"));

    let bad = ReflectionParams {
        sigma: f64::NAN,
        ..reference()
    };
    let out = reflect(&frame, &straight(1.0, 0.0), &bad);
    assert!(!out.checked && out.collided_after && !out.optimised);
    assert!(out.detail.contains("sigma"), "{}", out.detail);

    // a forecast without grids: the objects are still checked
    let no_grids = Frame {
        occupancy: Some(OccupancyForecast::default()),
        ..parked_car(Vec2::new(6.0, 0.0))
    };
    let out = reflect(&no_grids, &straight(1.0, 0.02), &reference());
    assert!(
        out.checked && out.collided_before && out.optimised,
        "{}",
        out.detail
    );
}

#[test]
fn params_default_to_the_reference_and_validation_names_the_field() {
    let p = ReflectionParams::default();
    assert_eq!(
        (p.sigma, p.alpha, p.radius_m, p.margin_m),
        (1.265, 7.89, 5.0, 0.0)
    );
    assert_eq!(p.cost, ReflectionCost::Coupled);
    assert!(p.validate().is_ok());
    assert_eq!(p.check_params().safety_margin, 0.0);
    let m = ReflectionParams {
        margin_m: 1.0,
        ..ReflectionParams::default()
    };
    assert_eq!(m.check_params().safety_margin, 1.0);
    for (field, value) in [
        ("alpha", -1.0),
        ("radius_m", 0.0),
        ("margin_m", f64::INFINITY),
    ] {
        let mut q = ReflectionParams::default();
        match field {
            "alpha" => q.alpha = value,
            "radius_m" => q.radius_m = value,
            _ => q.margin_m = value,
        }
        assert_eq!(q.validate().unwrap_err().name, field);
    }
}
