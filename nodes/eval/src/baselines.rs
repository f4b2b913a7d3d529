//! Baseline planners that `eval` computes from the scenario bag alone, so a table shows
//! what tools, memory and reasoning add over plain kinematics.
//!
//! - `constant_velocity`: the odometry twist at the keyframe held for 3 s, on a straight
//!   line in `base_link`: waypoint at t = (v_x t, v_y t).
//! - `ego_only`: history and ego state, no perception. Acceleration = least-squares slope
//!   of forward speed against time over the last 2 s of odometry, yaw rate = the slope of
//!   the (unwrapped) odometry yaw; both held constant from the current speed, speed never
//!   below 0, integrated in 0.05 s midpoint steps. With fewer than two history samples it
//!   uses acceleration 0 and the twist's yaw rate.
//! - `expert`: the ground-truth future itself (0 L2, 0 counted collisions by construction).

use crate::geometry::{Waypoints, DT, STEPS};
use crate::scenario::OdomSample;

/// Integration sub-steps per 0.5 s waypoint interval for `ego_only`.
const SUBSTEPS: usize = 10;

/// Constant velocity from the odometry twist, straight ahead in `base_link`.
pub fn constant_velocity(odom: &OdomSample) -> Waypoints {
    std::array::from_fn(|k| {
        let t = (k + 1) as f64 * DT;
        [odom.velocity[0] * t, odom.velocity[1] * t]
    })
}

/// The fitted (acceleration, yaw rate) the ego-only baseline holds constant.
pub fn fit_ego_motion(current: &OdomSample, history: &[OdomSample]) -> (f64, f64) {
    if history.len() < 2 {
        return (0.0, current.yaw_rate);
    }
    let t0 = current.stamp_ns;
    let times: Vec<f64> = history
        .iter()
        .map(|s| (s.stamp_ns - t0) as f64 * 1e-9)
        .collect();
    let speeds: Vec<f64> = history.iter().map(|s| s.velocity[0]).collect();
    let mut yaws = Vec::with_capacity(history.len());
    let mut prev: Option<f64> = None;
    for s in history {
        let y = match prev {
            None => s.yaw,
            Some(p) => p + wrap(s.yaw - wrap(p)),
        };
        yaws.push(y);
        prev = Some(y);
    }
    match (slope(&times, &speeds), slope(&times, &yaws)) {
        (Some(a), Some(w)) => (a, w),
        _ => (0.0, current.yaw_rate),
    }
}

/// Constant acceleration and yaw rate fitted on the 2 s odometry history.
pub fn ego_only(current: &OdomSample, history: &[OdomSample]) -> Waypoints {
    let (accel, yaw_rate) = fit_ego_motion(current, history);
    let v0 = current.velocity[0];
    let h = DT / SUBSTEPS as f64;
    let (mut x, mut y) = (0.0, 0.0);
    let mut out = [[0.0; 2]; STEPS];
    for (k, o) in out.iter_mut().enumerate() {
        for j in 0..SUBSTEPS {
            let tm = (k * SUBSTEPS + j) as f64 * h + h / 2.0;
            let v = (v0 + accel * tm).max(0.0);
            let psi = yaw_rate * tm;
            x += v * psi.cos() * h;
            y += v * psi.sin() * h;
        }
        *o = [x, y];
    }
    out
}

/// Angle wrapped into (-pi, pi].
fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// Least-squares slope of y against x; `None` when x does not vary.
fn slope(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxx: f64 = x.iter().map(|v| (v - mx) * (v - mx)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    (sxx > 1e-12).then(|| sxy / sxx)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odom(t_s: f64, v: f64, yaw: f64, yaw_rate: f64) -> OdomSample {
        OdomSample {
            stamp_ns: (t_s * 1e9) as i64,
            position: [0.0, 0.0],
            yaw,
            velocity: [v, 0.0],
            yaw_rate,
        }
    }

    #[test]
    fn constant_velocity_is_twist_times_time() {
        let mut o = odom(0.0, 10.0, 0.3, 0.5);
        o.velocity[1] = -1.0;
        let w = constant_velocity(&o);
        assert_eq!(w[0], [5.0, -0.5]);
        assert_eq!(w[5], [30.0, -3.0]);
    }

    #[test]
    fn ego_only_fits_acceleration_and_yaw_rate_from_history() {
        // speed 6, 7, 8, 9, 10 m/s over -2..0 s: a = 2 m/s^2; yaw 3.1, ..: yaw across +-pi
        // with rate 0.1 rad/s, so unwrapping matters.
        let hist: Vec<_> = (0..5)
            .map(|i| {
                let t = -2.0 + 0.5 * i as f64;
                let yaw = super::wrap(3.0 + 0.1 * (t + 2.0) + 0.05);
                odom(t, 10.0 + 2.0 * t, yaw, 0.0)
            })
            .collect();
        let (a, w) = fit_ego_motion(&hist[4], &hist);
        assert!((a - 2.0).abs() < 1e-9, "a = {a}");
        assert!((w - 0.1).abs() < 1e-9, "w = {w}");
        // Straight-line distance check without turning: v0 = 10, a = 2 -> s(3) = 30 + 9 = 39.
        let straight: Vec<_> = (0..5)
            .map(|i| odom(-2.0 + 0.5 * i as f64, 6.0 + 2.0 * 0.5 * i as f64, 0.0, 0.0))
            .collect();
        let p = ego_only(&straight[4], &straight);
        assert!(
            (p[5][0] - 39.0).abs() < 1e-9 && p[5][1].abs() < 1e-12,
            "{p:?}"
        );
        assert!((p[1][0] - 11.0).abs() < 1e-9); // 10 * 1 + 2 / 2
    }

    #[test]
    fn ego_only_never_reverses_and_falls_back_without_history() {
        // braking at 8 m/s^2 from 4 m/s: stops at 0.5 s after 1 m and stays.
        let hist: Vec<_> = (0..5)
            .map(|i| odom(-2.0 + 0.5 * i as f64, 20.0 - 8.0 * 0.5 * i as f64, 0.0, 0.0))
            .collect();
        let p = ego_only(&hist[4], &hist);
        assert!(
            (p[0][0] - 1.0).abs() < 1e-9 && (p[5][0] - 1.0).abs() < 1e-9,
            "{p:?}"
        );
        let one = [odom(0.0, 2.0, 0.0, 0.0)];
        assert_eq!(fit_ego_motion(&one[0], &one), (0.0, 0.0));
        assert!((ego_only(&one[0], &one)[5][0] - 6.0).abs() < 1e-9);
    }
}
