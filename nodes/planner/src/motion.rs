//! Motion plans: six waypoints at 0.5 ... 3.0 s in `base_link`. The strict parser of
//! plan text (exactly six finite pairs, then physical plausibility), the text form, and
//! the last-resort comfortable stop along the current heading.

use agent_driver_llm::parse_waypoints;
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::textframe::{num, TextFrame};
use serde::{Deserialize, Serialize};

/// Waypoints per plan.
pub const WAYPOINTS: usize = 6;
/// Seconds between waypoints.
pub const DT: f64 = 0.5;

/// Six waypoints in base_link.
pub type Waypoints = [Vec2; WAYPOINTS];

/// What a plausible plan may not exceed. The defaults are physical: `max_accel` and
/// `max_jerk` are the comfort band every normal plan keeps to; only the emergency stop
/// may brake harder, up to `emergency_decel` ([`MotionLimits::emergency`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionLimits {
    /// Largest speed over any step, m/s.
    pub max_speed: f64,
    /// Comfort band: largest change of speed between steps (the first against the current
    /// speed), m/s^2, braking or accelerating.
    pub max_accel: f64,
    /// Comfort band: largest change of that acceleration between steps (from the second
    /// step on: the ego's acceleration now is not part of the check), m/s^3.
    pub max_jerk: f64,
    /// The hardest braking any plan may use, m/s^2 (the emergency stop's).
    pub emergency_decel: f64,
    /// Largest sideways displacement within one step, relative to the step before, metres.
    pub max_lateral_jump: f64,
    /// Largest backwards motion along the current heading over the plan, metres.
    pub max_reverse: f64,
}

impl Default for MotionLimits {
    fn default() -> Self {
        MotionLimits {
            max_speed: 40.0,
            max_accel: 4.0,
            max_jerk: 10.0,
            emergency_decel: 8.0,
            max_lateral_jump: 2.5,
            max_reverse: 1.0,
        }
    }
}

impl MotionLimits {
    /// The limits in words, for the trace: what "plausible" meant for this frame.
    ///
    /// ```
    /// let t = agent_driver_planner::motion::MotionLimits::default().describe();
    /// assert!(t.contains("|accel| <= 4.0 m/s^2") && t.contains("emergency stop <= 8.0 m/s^2"));
    /// ```
    pub fn describe(&self) -> String {
        format!(
            "speed <= {:.1} m/s, |accel| <= {:.1} m/s^2, |jerk| <= {:.1} m/s^3, sideways <= {:.2} m a step, <= {:.2} m behind; emergency stop <= {:.1} m/s^2",
            self.max_speed,
            self.max_accel,
            self.max_jerk,
            self.max_lateral_jump,
            self.max_reverse,
            self.emergency_decel
        )
    }

    /// The limits of the emergency stop, and of what a plan must at least meet to be a
    /// plan at all (the parser's): braking up to `emergency_decel`, no comfort bound on
    /// jerk. Never looser than the comfort band.
    ///
    /// ```
    /// let e = agent_driver_planner::motion::MotionLimits::default().emergency();
    /// assert_eq!((e.max_accel, e.max_jerk), (8.0, f64::INFINITY));
    /// ```
    pub fn emergency(&self) -> MotionLimits {
        MotionLimits {
            max_accel: self.emergency_decel.max(self.max_accel),
            max_jerk: f64::INFINITY,
            ..self.clone()
        }
    }
}

/// Why a motion plan was rejected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// No `[...]` in the text.
    #[error("no waypoint list '[(x,y), ...]' in the reply")]
    NoList,
    /// The list is malformed.
    #[error("{0}")]
    Syntax(String),
    /// A value is not finite.
    #[error("waypoint {0} is not finite")]
    NotFinite(usize),
    /// Too fast.
    #[error("step {step} implies {speed:.1} m/s, above the limit {limit:.1} m/s")]
    Speed {
        /// waypoint index from 1
        step: usize,
        /// implied speed
        speed: f64,
        /// limit
        limit: f64,
    },
    /// Too sharp a change of speed.
    #[error("step {step} changes speed by {accel:.1} m/s^2, above the limit {limit:.1} m/s^2")]
    Accel {
        /// waypoint index from 1
        step: usize,
        /// implied acceleration
        accel: f64,
        /// limit
        limit: f64,
    },
    /// Too sharp a change of acceleration.
    #[error(
        "step {step} changes acceleration by {jerk:.1} m/s^3, above the limit {limit:.1} m/s^3"
    )]
    Jerk {
        /// waypoint index from 1
        step: usize,
        /// implied jerk
        jerk: f64,
        /// limit
        limit: f64,
    },
    /// A sideways jump.
    #[error("step {step} jumps {jump:.2} m sideways, above the limit {limit:.2} m")]
    Lateral {
        /// waypoint index from 1
        step: usize,
        /// jump
        jump: f64,
        /// limit
        limit: f64,
    },
    /// Driving backwards.
    #[error("waypoint {step} is {back:.2} m behind the ego, more than {limit:.2} m")]
    Reverse {
        /// waypoint index from 1
        step: usize,
        /// metres behind
        back: f64,
        /// limit
        limit: f64,
    },
    /// A step that turns back on the previous one (a car does not reverse within 0.5 s).
    #[error("waypoint {step} turns back against the direction of travel")]
    Backtrack {
        /// waypoint index from 1
        step: usize,
    },
}

/// Steps shorter than this (m per 0.5 s) have no direction worth checking.
const MIN_DIRECTED_STEP: f64 = 0.25;

/// Rounding slack of the acceleration and jerk limits: a plan braking at exactly the
/// limit (the IDM's clamp, the braking profile) must not fail it by the last bit.
const LIMIT_SLACK: f64 = 1e-6;

/// Checks finiteness and plausibility of `w` for an ego moving at `speed` m/s.
pub fn check_plausible(w: &Waypoints, speed: f64, lim: &MotionLimits) -> Result<(), MotionError> {
    if let Some(i) = w.iter().position(|p| !p.is_finite()) {
        return Err(MotionError::NotFinite(i + 1));
    }
    let mut prev = Vec2::default();
    let mut prev_step = Vec2::new(speed.max(0.0) * DT, 0.0);
    // speed over the step before (the first against the current speed) and the signed
    // acceleration of the step before (none before the first step)
    let mut v_prev = speed.max(0.0);
    let mut a_prev: Option<f64> = None;
    for (i, p) in w.iter().enumerate() {
        let step = Vec2::new(p.x - prev.x, p.y - prev.y);
        let v = step.x.hypot(step.y) / DT;
        if v > lim.max_speed {
            return Err(MotionError::Speed {
                step: i + 1,
                speed: v,
                limit: lim.max_speed,
            });
        }
        let a_signed = (v - v_prev) / DT;
        let a = a_signed.abs();
        if a > lim.max_accel + LIMIT_SLACK {
            return Err(MotionError::Accel {
                step: i + 1,
                accel: a,
                limit: lim.max_accel,
            });
        }
        if let Some(a0) = a_prev {
            let jerk = (a_signed - a0).abs() / DT;
            if jerk > lim.max_jerk + LIMIT_SLACK {
                return Err(MotionError::Jerk {
                    step: i + 1,
                    jerk,
                    limit: lim.max_jerk,
                });
            }
        }
        a_prev = Some(a_signed);
        v_prev = v;
        // sideways: the part of this step across the direction of the previous one
        let n = prev_step.x.hypot(prev_step.y);
        let jump = if n > 1e-3 {
            (step.y * prev_step.x - step.x * prev_step.y).abs() / n
        } else {
            step.y.abs()
        };
        if jump > lim.max_lateral_jump {
            return Err(MotionError::Lateral {
                step: i + 1,
                jump,
                limit: lim.max_lateral_jump,
            });
        }
        if -p.x > lim.max_reverse {
            return Err(MotionError::Reverse {
                step: i + 1,
                back: -p.x,
                limit: lim.max_reverse,
            });
        }
        let (len, prev_len) = (step.x.hypot(step.y), prev_step.x.hypot(prev_step.y));
        if len > MIN_DIRECTED_STEP
            && prev_len > MIN_DIRECTED_STEP
            && step.x * prev_step.x + step.y * prev_step.y < 0.0
        {
            return Err(MotionError::Backtrack { step: i + 1 });
        }
        if step.x.hypot(step.y) > 0.05 {
            prev_step = step;
        }
        prev = *p;
    }
    Ok(())
}

/// Parses a motion-plan reply strictly: the `[...]` list it contains (a `Planned
/// Trajectory:` line before it is fine), exactly six finite text-frame pairs, then the
/// physical part of the plausibility check ([`MotionLimits::emergency`]: a plan braking
/// harder than the comfort band is still a plan, which the safety cascade judges).
/// Returns base_link waypoints.
///
/// ```
/// use agent_driver_planner::motion::{parse_motion_plan, MotionLimits};
/// use agent_driver_tools::textframe::TextFrame;
/// let w = parse_motion_plan("Planned Trajectory:\n[(0.00,2.00), (0.00,4.00), (0.00,6.00), (0.00,8.00), (0.00,10.00), (0.00,12.00)]",
///     TextFrame::Paper, 4.0, &MotionLimits::default()).unwrap();
/// assert_eq!((w[5].x, w[5].y), (12.0, 0.0));
/// assert!(parse_motion_plan("[(0,2),(0,4)]", TextFrame::Paper, 4.0, &MotionLimits::default()).is_err());
/// ```
pub fn parse_motion_plan(
    text: &str,
    tf: TextFrame,
    speed: f64,
    lim: &MotionLimits,
) -> Result<Waypoints, MotionError> {
    let start = text.find('[').ok_or(MotionError::NoList)?;
    let end = text[start..].find(']').ok_or(MotionError::NoList)? + start;
    let pairs =
        parse_waypoints(&text[start..=end]).map_err(|e| MotionError::Syntax(e.to_string()))?;
    let mut w = [Vec2::default(); WAYPOINTS];
    for (i, (x, y)) in pairs.iter().enumerate() {
        w[i] = tf.from_text([*x, *y]);
    }
    check_plausible(&w, speed, &lim.emergency())?;
    Ok(w)
}

/// The text form `[(x1,y1), ..., (x6,y6)]` in the text frame, 2 decimals.
pub fn waypoints_text(w: &Waypoints, tf: TextFrame) -> String {
    let pts: Vec<String> = w
        .iter()
        .map(|p| {
            let t = tf.to_text(*p);
            format!("({},{})", num(t[0]), num(t[1]))
        })
        .collect();
    format!("[{}]", pts.join(", "))
}

/// Constant velocity along the current heading (the baseline every plan must beat).
pub fn constant_velocity(speed: f64) -> Waypoints {
    std::array::from_fn(|i| Vec2::new(speed * DT * (i + 1) as f64, 0.0))
}

/// A comfortable stop along the current heading: constant deceleration `decel` (at
/// least what stopping within 3 s needs is not enforced; it is comfort first) from
/// `speed`, never backwards.
///
/// ```
/// let w = agent_driver_planner::motion::comfortable_stop(4.0, 2.0);
/// assert!((w[5].x - 4.0).abs() < 1e-9 && w[1].x > w[0].x && w[5].y == 0.0);
/// ```
pub fn comfortable_stop(speed: f64, decel: f64) -> Waypoints {
    let v = if speed.is_finite() {
        speed.max(0.0)
    } else {
        0.0
    };
    let b = if decel.is_finite() && decel > 0.1 {
        decel
    } else {
        2.0
    };
    let t_stop = v / b;
    std::array::from_fn(|i| {
        let t = (DT * (i + 1) as f64).min(t_stop);
        Vec2::new(v * t - 0.5 * b * t * t, 0.0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strict_parse_rejects_wrong_counts_and_implausible_plans() {
        let lim = MotionLimits::default();
        let tf = TextFrame::Paper;
        let ok = "[(0,2),(0,4),(0,6),(0,8),(0,10),(0,12)]";
        assert!(parse_motion_plan(ok, tf, 4.0, &lim).is_ok());
        for (bad, why) in [
            ("no list here", "no waypoint list"),
            ("[(0,2),(0,4),(0,6),(0,8),(0,10)]", "exactly 6"),
            (
                "[(0,2),(0,4),(0,6),(0,8),(0,10),(0,12),(0,14)]",
                "exactly 6",
            ),
            (
                "[(0,2),(0,4),(0,6),(0,8),(0,10),(0,100)]",
                "above the limit",
            ),
            ("[(0,2),(0,4),(3,6),(3,8),(3,10),(3,12)]", "sideways"),
            // backwards while driving forwards at 4 m/s
            ("[(0,-1),(0,-2),(0,-3),(0,-4),(0,-5),(0,-6)]", "turns back"),
            ("[(0,2),(0,4),(0,6),(0,8),(0,10),(0,1e999)]", "finite"),
        ] {
            let e = parse_motion_plan(bad, tf, 4.0, &lim)
                .unwrap_err()
                .to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
        // backwards from standstill: further than a car reverses in 3 s
        let e = parse_motion_plan("[(0,-1),(0,-2),(0,-3),(0,-4),(0,-5),(0,-6)]", tf, 0.0, &lim)
            .unwrap_err();
        assert!(e.to_string().contains("behind"), "{e}");
        // a jump from standstill is an acceleration error
        let e = parse_motion_plan("[(0,10),(0,20),(0,30),(0,40),(0,50),(0,60)]", tf, 0.0, &lim)
            .unwrap_err();
        assert!(matches!(e, MotionError::Accel { step: 1, .. }), "{e}");
    }

    #[test]
    fn llm_replies_parse_around_prose_and_fail_on_reordered_nan_unicode_and_huge() {
        let lim = MotionLimits::default();
        let tf = TextFrame::Paper;
        let list = "[(0,2),(0,4),(0,6),(0,8),(0,10),(0,12)]";
        // prose around the list, as chat models write it, is fine
        let w = parse_motion_plan(
            &format!("Planned Trajectory:\n{list}\nDone."),
            tf,
            4.0,
            &lim,
        )
        .unwrap();
        assert_eq!(w[5], Vec2::new(12.0, 0.0));
        for bad in [
            // the same points out of order: back and forth
            "[(0,2),(0,6),(0,4),(0,8),(0,12),(0,10)]",
            "[(0,2),(0,4),(0,6),(0,8),(0,12),(0,10)]",
            "[(0,2),(0,4),(0,6),(0,8),(0,10),(0,NaN)]",
            "[(0,2),(0,4),(0,6),(0,8),(0,10),(0,１２)]",
            "[(0,2),(0,4),(0,6),(0,8),(0,10),(0,1e300)]",
            "[(0,2),(0,4),(0,6),(0,8),(0,10),(0,123456789012345678901234567890)]",
        ] {
            assert!(
                parse_motion_plan(bad, tf, 4.0, &lim).is_err(),
                "{bad} accepted"
            );
        }
    }

    #[test]
    fn text_round_trips_in_both_frames() {
        let w = comfortable_stop(8.0, 2.5);
        for tf in [TextFrame::Paper, TextFrame::Rep103] {
            let text = waypoints_text(&w, tf);
            let back = parse_motion_plan(&text, tf, 8.0, &MotionLimits::default()).unwrap();
            for (a, b) in w.iter().zip(back) {
                assert!(a.distance(b) < 0.006);
            }
        }
        assert_eq!(
            waypoints_text(&constant_velocity(2.0), TextFrame::Paper),
            "[(0.00,1.00), (0.00,2.00), (0.00,3.00), (0.00,4.00), (0.00,5.00), (0.00,6.00)]"
        );
    }
}
