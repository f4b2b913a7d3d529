//! Synthetic experience records shaped like the reference's, for benchmarks (the
//! criterion bench and the memory_service DDS bench share them, so their figures are
//! about the same data).

use crate::{ExperienceKey, ExperienceRecord, Waypoint};

/// xorshift64*: deterministic and dependency-free.
#[derive(Clone, Debug)]
pub struct SyntheticRng(pub u64);

impl SyntheticRng {
    /// A uniform value in [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A uniform value in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// A key like the reference's: speeds up to 14 m/s, one-hot goal, 2 s history.
pub fn synthetic_key(rng: &mut SyntheticRng) -> ExperienceKey {
    let v = rng.range(0.0, 14.0);
    let ego = vec![
        rng.range(-0.2, 0.2),
        v * 0.5,
        rng.range(-0.3, 0.3),
        rng.range(-0.5, 0.5),
        rng.range(-2.0, 2.0),
        rng.range(-0.5, 0.5),
        rng.range(-1.0, 1.0),
        v * 0.5,
        rng.range(-0.05, 0.05),
    ];
    let mut goal = vec![0.0; 3];
    goal[(rng.unit() * 3.0) as usize % 3] = 1.0;
    let mut history = Vec::with_capacity(10);
    for i in (1..=4).rev() {
        history.push(rng.range(-0.3, 0.3));
        history.push(-(i as f64) * 0.5 * v);
    }
    history.extend([0.0, 0.0]);
    ExperienceKey { ego, goal, history }
}

/// Record `i`: a synthetic key and a description about the size of an ego + perception
/// summary as the planner sees it.
pub fn synthetic_record(rng: &mut SyntheticRng, i: usize) -> ExperienceRecord {
    let description = format!(
        "Ego States:\n - Velocity (vx,vy): ({:.2},{:.2})\n - Heading Angular Velocity: {:.2}\n\
         Perception: {} objects nearby; leading vehicle {:.1} m ahead in the ego lane. {}",
        rng.range(-0.2, 0.2),
        rng.range(0.0, 7.0),
        rng.range(-0.3, 0.3),
        i % 17,
        rng.range(5.0, 40.0),
        "Object summary text. ".repeat(24)
    );
    ExperienceRecord {
        key: synthetic_key(rng),
        description,
        driving_plan: "MOVE FORWARD WITH A CONSTANT SPEED".into(),
        trajectory: (1..=6)
            .map(|t| Waypoint {
                x: rng.range(-0.5, 0.5),
                y: t as f64 * 2.0,
                z: 0.0,
            })
            .collect(),
        source_bag: "synthetic.mcap".into(),
        source_stamp_ns: i as i64 * 500_000_000,
    }
}
