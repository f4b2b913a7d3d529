//! Self-reflection latency on a reference-sized frame: a 200 x 200 occupancy forecast of
//! 0.5 m cells (5 frames, 0 ... 2 s) rasterised from ~50 object boxes, each object with a
//! 12-step prediction, and a plan that runs into the leading car (the reference bench's
//! set-up, facts §2.5 of the reference bench).
//! Run: `cargo bench -p agent_driver_reflection`. After criterion, prints p50 / p90 / p99
//! over 2,000 single timed calls of each case.

use std::hint::black_box;
use std::time::{Duration, Instant};

use agent_driver_reflection::{reflect, Coupled, Objective, ReflectionCost, ReflectionParams};
use agent_driver_tools::frame::{Frame, Mode, Object, OccupancyForecast, Prediction, Vec2};
use agent_driver_tools::grid::{Grid, GridMeta};
use agent_driver_tools::occupancy::check_collision;
use criterion::Criterion;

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

/// The frame and two plans: one into the leader (flags), one stopping behind it (clear).
/// `dense` adds two false-positive blobs beside the plan, for about the reference bench's
/// median number of obstacle cells in the cost (416).
fn scene(dense: bool) -> (Frame, [Vec2; 6], [Vec2; 6]) {
    let mut rng = Lcg(7);
    let mut objects = vec![Object {
        id: 0,
        category: "car".into(),
        position: Vec2::new(9.0, 0.1),
        yaw: 0.01,
        length: 4.6,
        width: 1.9,
        velocity: Vec2::new(2.0, 0.0),
    }];
    while objects.len() < 50 {
        let p = Vec2::new(rng.next() * 90.0 - 45.0, rng.next() * 60.0 - 30.0);
        // keep the ego lane clear from behind the ego to past the leader, as the reference does
        if p.y.abs() < 2.5 && (-8.0..20.0).contains(&p.x) {
            continue;
        }
        let moving = rng.next() < 0.6;
        let heading = if rng.next() < 0.5 {
            0.0
        } else {
            std::f64::consts::PI
        };
        let speed = if moving { 2.0 + rng.next() * 10.0 } else { 0.0 };
        let (length, width, category) = match (rng.next() * 10.0) as u32 {
            0..=5 => (4.6, 1.9, "car"),
            6..=7 => (0.7, 0.7, "pedestrian"),
            8 => (7.0, 2.5, "truck"),
            _ => (2.5, 0.5, "barrier"),
        };
        objects.push(Object {
            id: objects.len() as u32,
            category: category.into(),
            position: p,
            yaw: heading,
            length,
            width,
            velocity: Vec2::new(speed * heading.cos(), 0.0),
        });
    }
    let predictions = objects
        .iter()
        .map(|o| Prediction {
            object_id: o.id,
            category: o.category.clone(),
            position: o.position,
            modes: vec![Mode {
                confidence: 1.0,
                time_step: 0.5,
                waypoints: (1..=12)
                    .map(|k| {
                        let t = 0.5 * k as f64;
                        Vec2::new(
                            o.position.x + o.velocity.x * t,
                            o.position.y + o.velocity.y * t,
                        )
                    })
                    .collect(),
            }],
        })
        .collect::<Vec<_>>();
    let meta = GridMeta::reference();
    let times = vec![0.0, 0.5, 1.0, 1.5, 2.0];
    let grids = times
        .iter()
        .map(|t| {
            let mut data = vec![0.0f32; 40_000];
            for (o, pred) in objects.iter().zip(&predictions) {
                let at = if *t == 0.0 {
                    o.position
                } else {
                    pred.modes[0].waypoints[(*t / 0.5) as usize - 1]
                };
                let (s, c) = o.yaw.sin_cos();
                let value = 0.4 + 0.6 * rng.next() as f32;
                for (i, v) in data.iter_mut().enumerate() {
                    let q = meta.centre_of(i % 200, i / 200);
                    let (dx, dy) = (q.x - at.x, q.y - at.y);
                    if (c * dx + s * dy).abs() <= o.length / 2.0
                        && (-s * dx + c * dy).abs() <= o.width / 2.0
                    {
                        *v = v.max(value);
                    }
                }
            }
            // false-positive blobs, as perception gives
            let mut blobs = vec![(Vec2::new(-12.0, 6.0), 2.0)];
            if dense {
                blobs.push((Vec2::new(7.0, 4.6), 2.5));
                blobs.push((Vec2::new(13.0, -4.4), 2.5));
            }
            for (i, v) in data.iter_mut().enumerate() {
                let q = meta.centre_of(i % 200, i / 200);
                if blobs.iter().any(|(c, r)| q.distance(*c) < *r) {
                    *v = v.max(0.3);
                }
            }
            Grid::new(meta, data).expect("200 x 200")
        })
        .collect();
    let frame = Frame {
        objects: Some(objects),
        predictions: Some(predictions),
        occupancy: Some(OccupancyForecast { times, grids }),
        map: None,
    };
    let into_leader = [1, 2, 3, 4, 5, 6].map(|k| Vec2::new(2.6 * k as f64, 0.02 * k as f64));
    let behind = [1, 2, 3, 4, 5, 6].map(|k| Vec2::new(0.5 * k as f64, 0.0));
    (frame, into_leader, behind)
}

fn benches(c: &mut Criterion) {
    let (frame, into_leader, behind) = scene(false);
    let (dense, dense_plan, _) = scene(true);
    let p = ReflectionParams::default();
    let r = ReflectionParams {
        cost: ReflectionCost::Reference,
        ..ReflectionParams::default()
    };
    let cp = p.check_params();
    let first = reflect(&frame, &into_leader, &p);
    assert!(
        first.optimised,
        "the bench plan must flag: {}",
        first.detail
    );
    assert!(!reflect(&frame, &behind, &p).collided_before);
    eprintln!("bench scene, coupled: {}", first.detail);
    eprintln!(
        "dense scene, coupled: {}",
        reflect(&dense, &dense_plan, &p).detail
    );
    eprintln!(
        "bench scene, reference: {}",
        reflect(&frame, &into_leader, &r).detail
    );
    eprintln!(
        "dense scene, reference: {}",
        reflect(&dense, &dense_plan, &r).detail
    );

    let mut g = c.benchmark_group("reflection");
    g.measurement_time(Duration::from_secs(5));
    g.bench_function("check_collision (colliding plan, 50 objects)", |b| {
        b.iter(|| check_collision(black_box(&frame), black_box(&into_leader), &cp))
    });
    g.bench_function("reflect clear plan (check only)", |b| {
        b.iter(|| reflect(black_box(&frame), black_box(&behind), &p))
    });
    for (name, q) in [("coupled", &p), ("reference", &r)] {
        g.bench_function(
            format!("reflect colliding plan (check + optimise + re-check), {name}"),
            |b| b.iter(|| reflect(black_box(&frame), black_box(&into_leader), q)),
        );
        g.bench_function(
            format!("reflect colliding plan, dense (about 416 cells), {name}"),
            |b| b.iter(|| reflect(black_box(&dense), black_box(&dense_plan), q)),
        );
    }
    g.bench_function("Objective::new (obstacle sets)", |b| {
        b.iter(|| Objective::new(black_box(&frame), black_box(&into_leader), &p))
    });
    g.bench_function("Coupled::new (obstacle sets, directions)", |b| {
        b.iter(|| Coupled::new(black_box(&frame), black_box(&into_leader), 5.2, &p))
    });
    g.finish();
}

/// p50 / p90 / p99 of single calls, in microseconds.
fn percentiles(name: &str, mut f: impl FnMut()) {
    for _ in 0..50 {
        f();
    }
    let mut samples: Vec<f64> = (0..2000)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    let q = |p: f64| samples[((samples.len() - 1) as f64 * p).round() as usize];
    println!(
        "{name}: p50 {:.1} us, p90 {:.1} us, p99 {:.1} us, max {:.1} us (n = {})",
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0),
        samples.len()
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    benches(&mut c);
    c.final_summary();
    // `cargo test --benches` runs this binary without `--bench`: skip the timing loops
    if std::env::args().any(|a| a == "--bench") {
        let (frame, into_leader, behind) = scene(false);
        let (dense, dense_plan, _) = scene(true);
        let p = ReflectionParams::default();
        let r = ReflectionParams {
            cost: ReflectionCost::Reference,
            ..ReflectionParams::default()
        };
        let cp = p.check_params();
        percentiles("check_collision (colliding plan)", || {
            black_box(check_collision(&frame, &into_leader, &cp));
        });
        percentiles("reflect clear plan", || {
            black_box(reflect(&frame, &behind, &p));
        });
        for (name, q) in [("coupled", &p), ("reference", &r)] {
            percentiles(&format!("reflect colliding plan, {name}"), || {
                black_box(reflect(&frame, &into_leader, q));
            });
            percentiles(&format!("reflect colliding plan, dense, {name}"), || {
                black_box(reflect(&dense, &dense_plan, q));
            });
        }
    }
}
