//! Self-reflection of the naive plan on the validation bags: on every keyframe of
//! `bags/val` and `bags/val_extra`, the plan "straight ahead at the ego's speed"
//! (waypoint i at (v0 * 0.5 * i, 0)) is checked with reflection's collision check; each
//! flagged one is reflected with the coupled cost and with the reference cost, and the
//! result counts as fixed when it is clear of the same check and passes the planner's
//! plausibility limits of issue #16 (re-implemented here, see `plausible`). Prints the
//! counts, a breakdown of the failures, and the reflection time per call.
//!
//! ```text
//! launch_scripts/cargo_patched.sh run --release -p agent_driver_replay --example naive_reflection [-- BAG...]
//! ```
//! `REFLECTION_JSON='{"track_along": 0.2}'` overrides `ReflectionParams` (for tuning);
//! `NAIVE_VERBOSE=1` prints every failure.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use agent_driver_reflection::{colliding_steps, reflect_from, ReflectionCost, ReflectionParams};
use agent_driver_replay::read_bag;
use agent_driver_tools::frame::Vec2;
use anyhow::{Context, Result};

/// Seconds between waypoints.
const DT: f64 = 0.5;

/// The plausibility limits of issue #16 (the planner's `check_plausible` once the lead
/// lands them): the first one broken, by name, with its step (from 1).
fn plausible(w: &[Vec2; 6], v0: f64) -> Result<(), String> {
    let mut prev = Vec2::default();
    let mut prev_step = Vec2::new(v0.max(0.0) * DT, 0.0);
    let mut prev_speed = v0.max(0.0);
    let mut prev_accel: Option<f64> = None;
    for (i, p) in w.iter().enumerate() {
        if !p.is_finite() {
            return Err("not finite".into());
        }
        let step = Vec2::new(p.x - prev.x, p.y - prev.y);
        let len = step.x.hypot(step.y);
        let speed = len / DT;
        if speed > 40.0 {
            return Err(format!("speed (step {}: {speed:.1} m/s)", i + 1));
        }
        let accel = (speed - prev_speed) / DT;
        if accel.abs() > 4.0 {
            return Err(format!("accel (step {}: {accel:.1} m/s^2)", i + 1));
        }
        if let Some(a) = prev_accel {
            let jerk = (accel - a) / DT;
            if jerk.abs() > 10.0 {
                return Err(format!("jerk (step {}: {jerk:.1} m/s^3)", i + 1));
            }
        }
        let n = prev_step.x.hypot(prev_step.y);
        let jump = if n > 1e-3 {
            (step.y * prev_step.x - step.x * prev_step.y).abs() / n
        } else {
            step.y.abs()
        };
        if jump > 2.5 {
            return Err(format!("lateral (step {}: {jump:.2} m)", i + 1));
        }
        if -p.x > 1.0 {
            return Err(format!("behind (step {}: {:.2} m)", i + 1, -p.x));
        }
        if len > 0.25 && n > 0.25 && step.x * prev_step.x + step.y * prev_step.y < 0.0 {
            return Err(format!("turns back (step {})", i + 1));
        }
        if len > 0.05 {
            prev_step = step;
        }
        prev_speed = speed;
        prev_accel = Some(accel);
        prev = *p;
    }
    Ok(())
}

/// Tally of one cost over the flagged plans.
#[derive(Default)]
struct Tally {
    fixed: usize,
    /// Fixed ones that stay within 1 m of the lane centre line (braked, not swerved).
    braked: usize,
    /// Reflections whose cost had non-drivable map cells (`drivable_weight` > 0).
    off_road: usize,
    failures: BTreeMap<String, usize>,
    micros: Vec<f64>,
}

fn main() -> Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut bags: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    if bags.is_empty() {
        bags = vec![root.join("bags/val"), root.join("bags/val_extra")];
    }
    let mut base = ReflectionParams::default();
    if let Ok(j) = std::env::var("REFLECTION_JSON") {
        base = serde_json::from_str(&j).context("REFLECTION_JSON is ReflectionParams")?;
    }
    base.validate()?;
    let verbose = std::env::var_os("NAIVE_VERBOSE").is_some();
    let costs = [ReflectionCost::Coupled, ReflectionCost::Reference];
    let mut tallies: Vec<Tally> = costs.iter().map(|_| Tally::default()).collect();
    let (mut keyframes, mut flagged) = (0, 0);
    for bag in &bags {
        let frames = read_bag(bag)
            .with_context(|| format!("reading {}", bag.display()))?
            .frames;
        for f in &frames {
            keyframes += 1;
            let v0 = f.ego.speed();
            let naive: [Vec2; 6] =
                std::array::from_fn(|i| Vec2::new(v0 * DT * (i + 1) as f64, 0.0));
            if colliding_steps(&f.frame, &naive, &base).is_empty() {
                continue;
            }
            flagged += 1;
            for (cost, tally) in costs.iter().zip(tallies.iter_mut()) {
                let p = ReflectionParams {
                    cost: *cost,
                    ..base.clone()
                };
                let t = Instant::now();
                let out = reflect_from(&f.frame, &naive, v0, &p);
                tally.micros.push(t.elapsed().as_secs_f64() * 1e6);
                if out.detail.contains("off-road cells") {
                    tally.off_road += 1;
                }
                let why = if !out.optimised {
                    Err("not optimised".to_string())
                } else if out.collided_after {
                    Err("still colliding".to_string())
                } else {
                    plausible(&out.waypoints, v0)
                };
                match why {
                    Ok(()) => {
                        tally.fixed += 1;
                        if out.waypoints.iter().all(|w| w.y.abs() < 1.0) {
                            tally.braked += 1;
                        }
                    }
                    Err(e) => {
                        if verbose {
                            println!(
                                "{} {} {} v0 {v0:.2}: {e}; {}; {:?}",
                                cost.as_str(),
                                bag.file_name().unwrap_or_default().to_string_lossy(),
                                f.stamp_ns,
                                out.detail,
                                out.waypoints
                                    .iter()
                                    .map(|w| format!("({:.2},{:.2})", w.x, w.y))
                                    .collect::<Vec<_>>()
                            );
                        }
                        let key = e.split(" (").next().unwrap_or(&e).to_string();
                        *tally.failures.entry(key).or_default() += 1;
                    }
                }
            }
        }
    }
    println!("keyframes: {keyframes}; naive plans the check flags: {flagged}");
    if base.drivable_weight > 0.0 {
        println!(
            "coupled reflections with non-drivable cells in the cost: {}",
            tallies[0].off_road
        );
    }
    for (cost, tally) in costs.iter().zip(tallies.iter_mut()) {
        tally.micros.sort_by(f64::total_cmp);
        let q = |p: f64| {
            tally
                .micros
                .get(((tally.micros.len().max(1) - 1) as f64 * p).round() as usize)
                .copied()
                .unwrap_or(0.0)
        };
        println!(
            "{:<9}: cleared and plausible {}/{} ({:.1} %; {} of them within 1 m of the centre line); failures {:?}; reflect_from p50 {:.0} us, p99 {:.0} us",
            cost.as_str(),
            tally.fixed,
            flagged,
            100.0 * tally.fixed as f64 / flagged.max(1) as f64,
            tally.braked,
            tally.failures,
            q(0.5),
            q(0.99)
        );
    }
    Ok(())
}
