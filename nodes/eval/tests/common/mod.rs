//! Hand-made keyframes for the metric tests.
#![allow(dead_code)]

use agent_driver_eval::geometry::{GridGeometry, Occupancy, Waypoints, STEPS};
use agent_driver_eval::scenario::{KeyFrame, OdomSample};
use agent_driver_eval::GroundTruth;

/// Empty ground truth on the contract's grid, with a straight future at `speed` m/s.
pub fn straight_gt(speed: f64) -> GroundTruth {
    let empty = Occupancy::empty(GridGeometry::standard());
    GroundTruth {
        future: std::array::from_fn(|t| [speed * 0.5 * (t + 1) as f64, 0.0]),
        vehicles: vec![empty.clone(); STEPS],
        pedestrians: vec![empty; STEPS],
    }
}

/// Marks the cell of our grid that holds (x, y).
pub fn put(grid: &mut Occupancy, x: f64, y: f64) {
    let (r, c) = grid.geometry.cell_of(x, y).expect("on the grid");
    grid.set(r, c);
}

pub fn odom(stamp_ns: i64, vx: f64) -> OdomSample {
    OdomSample {
        stamp_ns,
        position: [0.0, 0.0],
        yaw: 0.0,
        velocity: [vx, 0.0],
        yaw_rate: 0.0,
    }
}

pub fn keyframe(stamp_ns: i64, scene: &str, index: u32, vx: f64, gt: GroundTruth) -> KeyFrame {
    let o = odom(stamp_ns, vx);
    KeyFrame {
        stamp_ns,
        scene_token: scene.into(),
        frame_index: index,
        odometry: Some(o.clone()),
        history: vec![o],
        gt,
    }
}

pub fn shifted(w: &Waypoints, f: impl Fn(usize) -> [f64; 2]) -> Waypoints {
    std::array::from_fn(|t| {
        let d = f(t);
        [w[t][0] + d[0], w[t][1] + d[1]]
    })
}

/// A small deterministic generator (64-bit LCG) for synthetic frames.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}
