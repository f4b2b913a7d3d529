//! Self-reflection on any plan and parameters: a fixed frame with a car in the lane, the
//! plan and the solver settings from the input. Must never panic, and an optimised plan
//! must be finite and no costlier than the input.
#![no_main]

use std::sync::OnceLock;

use agent_driver_reflection::{reflect, ReflectionParams};
use agent_driver_tools::frame::{Frame, Object, OccupancyForecast, Vec2};
use agent_driver_tools::grid::{Grid, GridMeta};
use libfuzzer_sys::fuzz_target;

fn frame() -> &'static Frame {
    static FRAME: OnceLock<Frame> = OnceLock::new();
    FRAME.get_or_init(|| {
        let meta = GridMeta {
            resolution: 0.5,
            width: 80,
            height: 40,
            origin: Vec2::new(-10.0, -10.0),
            origin_yaw: 0.0,
        };
        let grids = (0..5)
            .map(|k| {
                let data = (0..80 * 40)
                    .map(|i| {
                        let q = meta.centre_of(i % 80, i / 80);
                        if (q.x - 8.0 - k as f64).abs() < 2.25 && q.y.abs() < 0.95 {
                            0.9
                        } else if i % 97 == 0 {
                            f32::NAN
                        } else {
                            0.0
                        }
                    })
                    .collect();
                Grid::new(meta, data).expect("80 x 40")
            })
            .collect();
        Frame {
            objects: Some(vec![Object {
                id: 1,
                category: "car".into(),
                position: Vec2::new(8.0, 0.0),
                yaw: 0.0,
                length: 4.5,
                width: 1.9,
                velocity: Vec2::new(2.0, 0.0),
            }]),
            predictions: None,
            occupancy: Some(OccupancyForecast {
                times: vec![0.0, 0.5, 1.0, 1.5, 2.0],
                grids,
            }),
            map: None,
        }
    })
}

/// A coordinate from 2 bytes (-32.768 .. 32.767 m), or raw bits when the flag bit is set.
fn number(bytes: &mut impl Iterator<Item = u8>, raw: bool) -> f64 {
    if raw {
        let mut b = [0u8; 8];
        for v in b.iter_mut() {
            *v = bytes.next().unwrap_or(0);
        }
        f64::from_le_bytes(b)
    } else {
        let hi = bytes.next().unwrap_or(0);
        let lo = bytes.next().unwrap_or(0);
        f64::from(i16::from_le_bytes([lo, hi])) / 1000.0
    }
}

fuzz_target!(|data: &[u8]| {
    let mut bytes = data.iter().copied();
    let flags = u16::from_le_bytes([bytes.next().unwrap_or(0), bytes.next().unwrap_or(0)]);
    let plan: [Vec2; 6] = std::array::from_fn(|i| {
        let x = number(&mut bytes, flags & (1 << i) != 0);
        let y = number(&mut bytes, flags & (1 << (i + 6)) != 0);
        Vec2::new(x, y)
    });
    let mut p = ReflectionParams::default();
    if flags & (1 << 12) != 0 {
        p.sigma = number(&mut bytes, false);
        p.alpha = number(&mut bytes, false) * 100.0;
        p.radius_m = number(&mut bytes, false);
        p.margin_m = number(&mut bytes, false);
        p.max_iterations = usize::from(bytes.next().unwrap_or(0));
    }
    p.object_cells = flags & (1 << 13) != 0;
    p.collision.require_both = flags & (1 << 14) != 0;
    p.collision.box_follows_heading = flags & (1 << 15) == 0;
    let out = reflect(frame(), &plan, &p);
    assert_eq!(out.collided_after, !out.colliding_steps_after.is_empty());
    if out.optimised {
        assert!(out.waypoints.iter().all(|w| w.is_finite()), "{out:?}");
        assert!(out.cost_after <= out.cost_before, "{out:?}");
    } else {
        for (a, b) in out.waypoints.iter().zip(&plan) {
            assert_eq!(
                (a.x.to_bits(), a.y.to_bits()),
                (b.x.to_bits(), b.y.to_bits())
            );
        }
    }
});
