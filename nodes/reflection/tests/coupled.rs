//! The coupled cost (the default), specified by example: flagged plans on a leader scene,
//! a parked car and a dense scene come back clear and inside the planner's plausibility
//! limits of issue #16; its derivatives match finite differences; `validate()` names its
//! parameters.

use agent_driver_reflection::{
    reflect, reflect_from, Coupled, ReflectionCost, ReflectionParams, WAYPOINTS,
};
use agent_driver_tools::frame::{Frame, Mode, Object, OccupancyForecast, Prediction, Vec2};
use agent_driver_tools::grid::{Grid, GridMeta};

const DT: f64 = 0.5;
const TIMES: [f64; 5] = [0.0, 0.5, 1.0, 1.5, 2.0];

/// The plausibility limits of issue #16, re-implemented (the planner's `check_plausible`
/// once the lead lands them): speed <= 40 m/s, |accel| <= 4 m/s^2 (from the start speed),
/// |jerk| <= 10 m/s^3 from step 2, sideways <= 2.5 m per step, not more than 1 m behind,
/// no step over 0.25 m turning back against the previous one.
fn plausible(w: &[Vec2; WAYPOINTS], v0: f64) -> Result<(), String> {
    let mut prev = Vec2::default();
    let mut prev_step = Vec2::new(v0 * DT, 0.0);
    let (mut prev_speed, mut prev_accel) = (v0, None::<f64>);
    for (i, p) in w.iter().enumerate() {
        let step = Vec2::new(p.x - prev.x, p.y - prev.y);
        let len = step.x.hypot(step.y);
        let speed = len / DT;
        let accel = (speed - prev_speed) / DT;
        let n = prev_step.x.hypot(prev_step.y);
        let jump = if n > 1e-3 {
            (step.y * prev_step.x - step.x * prev_step.y).abs() / n
        } else {
            step.y.abs()
        };
        let jerk = prev_accel.map_or(0.0, |a| (accel - a) / DT);
        let turns_back =
            len > 0.25 && n > 0.25 && step.x * prev_step.x + step.y * prev_step.y < 0.0;
        let broken = [
            (speed > 40.0, "speed"),
            (accel.abs() > 4.0, "accel"),
            (jerk.abs() > 10.0, "jerk"),
            (jump > 2.5, "lateral"),
            (-p.x > 1.0, "behind"),
            (turns_back, "turns back"),
        ];
        if let Some((_, what)) = broken.iter().find(|(b, _)| *b) {
            return Err(format!(
                "step {}: {what} (speed {speed:.2}, accel {accel:.2}, jerk {jerk:.2}, sideways {jump:.2})",
                i + 1
            ));
        }
        if len > 0.05 {
            prev_step = step;
        }
        (prev, prev_speed, prev_accel) = (*p, speed, Some(accel));
    }
    Ok(())
}

fn naive(v0: f64) -> [Vec2; WAYPOINTS] {
    std::array::from_fn(|i| Vec2::new(v0 * DT * (i + 1) as f64, 0.0))
}

fn car(id: u32, position: Vec2, speed: f64) -> (Object, Prediction) {
    let o = Object {
        id,
        category: "car".into(),
        position,
        yaw: 0.0,
        length: 4.5,
        width: 1.9,
        velocity: Vec2::new(speed, 0.0),
    };
    let p = Prediction {
        object_id: id,
        category: "car".into(),
        position,
        modes: vec![Mode {
            confidence: 1.0,
            time_step: 0.5,
            waypoints: (1..=12)
                .map(|k| Vec2::new(position.x + speed * 0.5 * k as f64, position.y))
                .collect(),
        }],
    };
    (o, p)
}

/// Cars (and false-positive blobs of radius r) rasterised into a 5-frame forecast.
fn scene(cars: &[(Vec2, f64)], blobs: &[(Vec2, f64)]) -> Frame {
    let (objects, predictions): (Vec<_>, Vec<_>) = cars
        .iter()
        .enumerate()
        .map(|(i, (at, v))| car(i as u32, *at, *v))
        .unzip();
    let meta = GridMeta::reference();
    let grids = TIMES
        .iter()
        .map(|t| {
            let data = (0..40_000)
                .map(|i| {
                    let q = meta.centre_of(i % 200, i / 200);
                    let in_car = cars.iter().any(|(at, v)| {
                        (q.x - at.x - v * t).abs() <= 2.25 && (q.y - at.y).abs() <= 0.95
                    });
                    let in_blob = blobs.iter().any(|(c, r)| q.distance(*c) < *r);
                    if in_car {
                        0.9
                    } else if in_blob {
                        0.3
                    } else {
                        0.0
                    }
                })
                .collect();
            Grid::new(meta, data).unwrap()
        })
        .collect();
    Frame {
        objects: Some(objects),
        predictions: Some(predictions),
        occupancy: Some(OccupancyForecast {
            times: TIMES.to_vec(),
            grids,
        }),
        map: None,
    }
}

fn assert_fixed(frame: &Frame, v0: f64) -> [Vec2; WAYPOINTS] {
    let plan = naive(v0);
    let p = ReflectionParams::default();
    let out = reflect_from(frame, &plan, v0, &p);
    assert!(out.checked && out.collided_before, "{}", out.detail);
    assert!(
        out.optimised && out.cost == ReflectionCost::Coupled,
        "{}",
        out.detail
    );
    assert!(!out.collided_after, "{}", out.detail);
    assert!(
        out.detail.contains("optimised plan is clear"),
        "{}",
        out.detail
    );
    assert!(out.cost_after < out.cost_before, "{}", out.detail);
    if let Err(e) = plausible(&out.waypoints, v0) {
        panic!("{e}: {:?} ({})", out.waypoints, out.detail);
    }
    // the same problem under the reference's cost: clear or not, it breaks the limits
    let r = reflect_from(
        frame,
        &plan,
        v0,
        &ReflectionParams {
            cost: ReflectionCost::Reference,
            ..p
        },
    );
    assert!(
        r.collided_after || plausible(&r.waypoints, v0).is_err(),
        "{}",
        r.detail
    );
    out.waypoints
}

#[test]
fn brakes_behind_a_slower_leader() {
    // 10 m/s behind a car 16 m ahead (centre) doing 4 m/s
    let frame = scene(&[(Vec2::new(16.0, 0.0), 4.0)], &[]);
    let w = assert_fixed(&frame, 10.0);
    // braking along the path, not swerving: within half a metre of the lane centre
    assert!(w.iter().all(|p| p.y.abs() < 0.5), "{w:?}");
    assert!(w[5].x < naive(10.0)[5].x - 5.0, "{w:?}");
}

#[test]
fn stops_behind_a_parked_car() {
    // 6 m/s towards a parked car 15 m ahead: a stop within 4 m/s^2 fits
    let frame = scene(&[(Vec2::new(15.0, 0.0), 0.0)], &[]);
    let w = assert_fixed(&frame, 6.0);
    assert!(w.iter().all(|p| p.y.abs() < 0.5), "{w:?}");
    // the end is behind the car's rear, with the ego's half length to spare
    assert!(w[5].x < 15.0 - 2.25 - 1.5, "{w:?}");
}

#[test]
fn dense_scene_clears_within_the_limits() {
    // a leader, parked cars along both kerbs and false-positive blobs beside the lane
    let cars = [
        (Vec2::new(18.0, 0.2), 3.0),
        (Vec2::new(8.0, 4.2), 0.0),
        (Vec2::new(15.0, -4.0), 0.0),
        (Vec2::new(24.0, 4.0), 0.0),
        (Vec2::new(-6.0, -3.5), 8.0),
    ];
    let blobs = [(Vec2::new(7.0, 4.6), 2.5), (Vec2::new(13.0, -4.4), 2.5)];
    let frame = scene(&cars, &blobs);
    assert_fixed(&frame, 9.0);
}

#[test]
fn reflect_starts_from_the_plans_first_step() {
    let frame = scene(&[(Vec2::new(15.0, 0.0), 0.0)], &[]);
    let plan = naive(6.0);
    let p = ReflectionParams::default();
    assert_eq!(
        reflect(&frame, &plan, &p),
        reflect_from(&frame, &plan, 6.0, &p)
    );
    // a different start speed is a different problem
    assert_ne!(
        reflect(&frame, &plan, &p).waypoints,
        reflect_from(&frame, &plan, 9.0, &p).waypoints
    );
}

#[test]
fn gradient_and_hessian_match_finite_differences() {
    let frame = scene(&[(Vec2::new(9.0, 0.3), 2.0)], &[(Vec2::new(6.0, 3.0), 2.0)]);
    let plan = naive(7.0);
    let p = ReflectionParams {
        drivable_weight: 0.5,
        ..ReflectionParams::default()
    };
    let j = Coupled::new(&frame, &plan, 7.0, &p);
    assert!(j.obstacle_count() > 0);
    // a point where the acceleration and jerk hinges and the reverse hinge are active
    let tau: [Vec2; WAYPOINTS] = [
        Vec2::new(2.9, 0.1),
        Vec2::new(4.1, 0.4),
        Vec2::new(3.9, 0.9),
        Vec2::new(6.2, 1.0),
        Vec2::new(7.0, 1.4),
        Vec2::new(9.3, 0.7),
    ];
    let g = j.gradient(&tau);
    let h = j.hessian(&tau);
    let e = 1e-5;
    for k in 0..12 {
        let shifted = |d: f64| {
            let mut t = tau;
            if k % 2 == 0 {
                t[k / 2].x += d;
            } else {
                t[k / 2].y += d;
            }
            t
        };
        let fd = (j.value(&shifted(e)) - j.value(&shifted(-e))) / (2.0 * e);
        assert!(
            (fd - g[k]).abs() <= 1e-5 * (1.0 + g[k].abs()),
            "d/dx{k}: {fd} vs {}",
            g[k]
        );
        let gd = (j.gradient(&shifted(e)) - j.gradient(&shifted(-e))) / (2.0 * e);
        for l in 0..12 {
            assert!(
                (gd[l] - h[(l, k)]).abs() <= 1e-4 * (1.0 + h[(l, k)].abs()),
                "H[{l},{k}]: {} vs {}",
                gd[l],
                h[(l, k)]
            );
        }
    }
    assert!((h - h.transpose()).norm() < 1e-9);
}

#[test]
fn clear_plans_and_bad_input_are_kept_as_before() {
    let frame = scene(&[(Vec2::new(40.0, 0.0), 0.0)], &[]);
    let plan = naive(5.0);
    let out = reflect_from(&frame, &plan, 5.0, &ReflectionParams::default());
    assert!(!out.collided_before && !out.optimised && out.waypoints == plan);
    assert_eq!((out.stages, out.iterations), (0, 0));
    let mut bad = plan;
    bad[2].x = f64::NAN;
    let out = reflect_from(&frame, &bad, f64::NAN, &ReflectionParams::default());
    assert!(
        !out.checked && out.collided_after && !out.optimised,
        "{}",
        out.detail
    );
}

#[test]
fn serde_names_and_validation_of_the_new_parameters() {
    let p: ReflectionParams = serde_json::from_str(r#"{"cost": "reference"}"#).unwrap();
    assert_eq!(p.cost, ReflectionCost::Reference);
    assert!(serde_json::from_str::<ReflectionParams>(r#"{"cost": "ipopt"}"#).is_err());
    assert_eq!(ReflectionParams::default().cost.as_str(), "coupled");
    type Setter = fn(&mut ReflectionParams);
    let bad: [(&str, Setter); 15] = [
        ("track_along", |p| p.track_along = 0.0),
        ("clearance_m", |p| p.clearance_m = -0.5),
        ("track_ahead", |p| p.track_ahead = -1.0),
        ("track_lateral", |p| p.track_lateral = f64::NAN),
        ("accel_weight", |p| p.accel_weight = -1.0),
        ("jerk_weight", |p| p.jerk_weight = f64::INFINITY),
        ("accel_comfort", |p| p.accel_comfort = -0.5),
        ("jerk_comfort", |p| p.jerk_comfort = 2000.0),
        ("limit_weight", |p| p.limit_weight = f64::NAN),
        ("reverse_weight", |p| p.reverse_weight = -2.0),
        ("drivable_weight", |p| p.drivable_weight = 1e9),
        ("drivable_radius_m", |p| p.drivable_radius_m = 0.0),
        ("retry_factor", |p| p.retry_factor = 0.5),
        ("retries", |p| p.retries = 11),
        ("sigma", |p| p.sigma = 0.0),
    ];
    for (name, set) in bad {
        let mut p = ReflectionParams::default();
        set(&mut p);
        let e = p.validate().unwrap_err();
        assert_eq!(e.name, name);
        assert!(e.to_string().contains(name), "{e}");
    }
}

#[test]
fn off_road_cells_keep_a_swerve_on_the_road() {
    // too close to brake for: a car 9 m ahead, a little left of the lane centre, so the
    // descent swerves right; the road ends 1.5 m right of the centre, the left lane is free
    let mut frame = scene(&[(Vec2::new(9.0, 0.3), 0.0)], &[]);
    let meta = GridMeta::reference();
    let road = Grid::new(
        meta,
        (0..40_000)
            .map(|i| {
                let q = meta.centre_of(i % 200, i / 200);
                if (-1.5..6.0).contains(&q.y) {
                    1.0
                } else {
                    0.0
                }
            })
            .collect(),
    )
    .unwrap();
    let mut layers = agent_driver_tools::frame::MapLayers::default();
    layers.layers.insert("drivable".into(), road);
    frame.map = Some(layers);
    let plan = naive(8.0);
    let off = ReflectionParams {
        drivable_weight: 0.0,
        ..ReflectionParams::default()
    };
    let on = ReflectionParams {
        drivable_weight: 30.0,
        drivable_radius_m: 3.0,
        ..ReflectionParams::default()
    };
    let a = reflect_from(&frame, &plan, 8.0, &off);
    let b = reflect_from(&frame, &plan, 8.0, &on);
    assert!(b.detail.contains("off-road cells"), "{}", b.detail);
    assert!(!a.detail.contains("off-road cells"), "{}", a.detail);
    // without the term the swerve leaves the road; with it every waypoint stays on it
    // (here at the price of still colliding: the term is off by default, docs/reflection.md)
    let off_road = |w: &[Vec2; WAYPOINTS]| w.iter().filter(|p| p.y < -1.5).count();
    assert!(off_road(&a.waypoints) >= 2, "{:?}", a.waypoints);
    assert_eq!(off_road(&b.waypoints), 0, "{:?}", b.waypoints);
}
