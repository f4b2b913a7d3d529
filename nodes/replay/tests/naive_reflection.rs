//! Issue #16's bar for self-reflection: over `bags/val` and `bags/val_extra`, the naive
//! plan (straight ahead at the ego's speed) that the collision check flags becomes clear
//! and plausible by reflection itself in >= 90 % of cases with the coupled cost (the
//! default). The reference's cost is counted too: it must do worse, or the coupled cost
//! would be no gain. `examples/naive_reflection.rs` prints the same counts with a
//! breakdown of the failures.

use agent_driver_reflection::{colliding_steps, reflect_from, ReflectionCost, ReflectionParams};
use agent_driver_replay::read_bag;
use agent_driver_tools::frame::Vec2;

const DT: f64 = 0.5;

/// The plausibility limits of issue #16 (speed 40 m/s, |accel| 4 m/s^2 from the ego's
/// speed, |jerk| 10 m/s^3 from step 2, sideways 2.5 m per step, 1 m behind the ego at
/// most, no step over 0.25 m turning back), as `examples/naive_reflection.rs` checks them.
fn plausible(w: &[Vec2; 6], v0: f64) -> bool {
    let mut prev = Vec2::default();
    let mut prev_step = Vec2::new(v0 * DT, 0.0);
    let (mut prev_speed, mut prev_accel) = (v0, None::<f64>);
    for p in w {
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
        let back = len > 0.25 && n > 0.25 && step.x * prev_step.x + step.y * prev_step.y < 0.0;
        if !p.is_finite()
            || speed > 40.0
            || accel.abs() > 4.0
            || jerk.abs() > 10.0
            || jump > 2.5
            || -p.x > 1.0
            || back
        {
            return false;
        }
        if len > 0.05 {
            prev_step = step;
        }
        (prev, prev_speed, prev_accel) = (*p, speed, Some(accel));
    }
    true
}

#[test]
fn coupled_reflection_fixes_nine_in_ten_flagged_naive_plans() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let coupled = ReflectionParams::default();
    assert_eq!(coupled.cost, ReflectionCost::Coupled);
    let reference = ReflectionParams {
        cost: ReflectionCost::Reference,
        ..ReflectionParams::default()
    };
    let (mut flagged, mut fixed_coupled, mut fixed_reference) = (0, 0, 0);
    for bag in ["bags/val", "bags/val_extra"] {
        let frames = read_bag(&root.join(bag)).expect("read the bag").frames;
        assert!(frames.len() > 150, "{bag}: {} keyframes", frames.len());
        for f in &frames {
            let v0 = f.ego.speed();
            let naive: [Vec2; 6] =
                std::array::from_fn(|i| Vec2::new(v0 * DT * (i + 1) as f64, 0.0));
            if colliding_steps(&f.frame, &naive, &coupled).is_empty() {
                continue;
            }
            flagged += 1;
            for (p, fixed) in [
                (&coupled, &mut fixed_coupled),
                (&reference, &mut fixed_reference),
            ] {
                let out = reflect_from(&f.frame, &naive, v0, p);
                // the outcome's own account agrees with the stand-alone check
                assert_eq!(
                    colliding_steps(&f.frame, &out.waypoints, p),
                    out.colliding_steps_after
                );
                if out.optimised && !out.collided_after && plausible(&out.waypoints, v0) {
                    *fixed += 1;
                }
            }
        }
    }
    println!(
        "flagged naive plans {flagged}; cleared and plausible: coupled {fixed_coupled}, reference {fixed_reference}"
    );
    assert!(flagged >= 50, "only {flagged} flagged naive plans");
    assert!(
        fixed_coupled * 10 >= flagged * 9,
        "coupled: {fixed_coupled}/{flagged}"
    );
    assert!(fixed_reference < fixed_coupled);
}
