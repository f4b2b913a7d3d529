//! The 31 driving plans (task planning): a behaviour and, except for `stop`, a speed
//! description; the strict parser of plan text and the reference's rule that labels a
//! trajectory (facts 5.2), used for ground-truth labels and by the embedded reasoner.

use std::fmt;

use agent_driver_tools::frame::Vec2;
use agent_driver_tools::textframe::lateral_right;
use serde::Serialize;

/// What the ego does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Behaviour {
    /// Keep the lane.
    MoveForward,
    /// Change to the left lane.
    ChangeLaneToLeft,
    /// Change to the right lane.
    ChangeLaneToRight,
    /// Turn left.
    TurnLeft,
    /// Turn right.
    TurnRight,
    /// Stay (or come to a) stop.
    Stop,
}

/// How the speed evolves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Speed {
    /// Keep the speed.
    ConstantSpeed,
    /// Slow down.
    Deceleration,
    /// Slow down hard.
    QuickDeceleration,
    /// Slow down to a standstill.
    DecelerationToZero,
    /// Speed up.
    Acceleration,
    /// Speed up hard.
    QuickAcceleration,
}

impl Behaviour {
    /// All behaviours, `stop` last.
    pub const ALL: [Behaviour; 6] = [
        Behaviour::MoveForward,
        Behaviour::ChangeLaneToLeft,
        Behaviour::ChangeLaneToRight,
        Behaviour::TurnLeft,
        Behaviour::TurnRight,
        Behaviour::Stop,
    ];

    /// snake_case name (`move_forward`).
    pub fn name(self) -> &'static str {
        match self {
            Behaviour::MoveForward => "move_forward",
            Behaviour::ChangeLaneToLeft => "change_lane_to_left",
            Behaviour::ChangeLaneToRight => "change_lane_to_right",
            Behaviour::TurnLeft => "turn_left",
            Behaviour::TurnRight => "turn_right",
            Behaviour::Stop => "stop",
        }
    }
}

impl Speed {
    /// All speed descriptions.
    pub const ALL: [Speed; 6] = [
        Speed::ConstantSpeed,
        Speed::Deceleration,
        Speed::QuickDeceleration,
        Speed::DecelerationToZero,
        Speed::Acceleration,
        Speed::QuickAcceleration,
    ];

    /// snake_case name (`constant_speed`).
    pub fn name(self) -> &'static str {
        match self {
            Speed::ConstantSpeed => "constant_speed",
            Speed::Deceleration => "deceleration",
            Speed::QuickDeceleration => "quick_deceleration",
            Speed::DecelerationToZero => "deceleration_to_zero",
            Speed::Acceleration => "acceleration",
            Speed::QuickAcceleration => "quick_acceleration",
        }
    }

    /// The phrase with its article, as the reference writes it ("a constant speed").
    pub fn phrase(self) -> &'static str {
        match self {
            Speed::ConstantSpeed => "a constant speed",
            Speed::Deceleration => "a deceleration",
            Speed::QuickDeceleration => "a quick deceleration",
            Speed::DecelerationToZero => "a deceleration to zero",
            Speed::Acceleration => "an acceleration",
            Speed::QuickAcceleration => "a quick acceleration",
        }
    }
}

/// One of the 31 driving plans. `stop` carries no speed; every other behaviour one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct DrivingPlan {
    behaviour: Behaviour,
    speed: Option<Speed>,
}

/// Why a plan text was rejected.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PlanParseError {
    /// Nothing to parse.
    #[error("the driving plan is empty")]
    Empty,
    /// The behaviour is not one of the six.
    #[error("unknown behaviour in '{0}'; expected one of move_forward, change_lane_to_left, change_lane_to_right, turn_left, turn_right, stop")]
    Behaviour(String),
    /// The speed is not one of the six, or missing.
    #[error("unknown or missing speed in '{0}'; expected 'with' and one of constant_speed, deceleration, quick_deceleration, deceleration_to_zero, acceleration, quick_acceleration")]
    Speed(String),
    /// `stop` with a speed.
    #[error("'stop' takes no speed: '{0}'")]
    StopWithSpeed(String),
}

impl DrivingPlan {
    /// The plan `stop`.
    pub const STOP: DrivingPlan = DrivingPlan {
        behaviour: Behaviour::Stop,
        speed: None,
    };

    /// A plan of a moving behaviour with its speed.
    pub fn new(behaviour: Behaviour, speed: Speed) -> DrivingPlan {
        if behaviour == Behaviour::Stop {
            return DrivingPlan::STOP;
        }
        DrivingPlan {
            behaviour,
            speed: Some(speed),
        }
    }

    /// All 31 plans: the 30 moving ones, then `stop`.
    pub fn all() -> Vec<DrivingPlan> {
        let mut v: Vec<DrivingPlan> = Behaviour::ALL[..5]
            .iter()
            .flat_map(|b| Speed::ALL.iter().map(|s| DrivingPlan::new(*b, *s)))
            .collect();
        v.push(DrivingPlan::STOP);
        v
    }

    /// The behaviour.
    pub fn behaviour(&self) -> Behaviour {
        self.behaviour
    }

    /// The speed (`None` for `stop`).
    pub fn speed(&self) -> Option<Speed> {
        self.speed
    }

    /// The reference's upper-case label, e.g. `MOVE FORWARD WITH A CONSTANT SPEED`, `STOP`
    /// (the form of memory records and of the reference prompts).
    pub fn reference_label(&self) -> String {
        self.to_string().replace('_', " ").to_uppercase()
    }

    /// Parses a plan strictly: one behaviour, then (except for stop) `with` and one speed.
    /// Case, `_` versus space, the articles a/an, a `Driving Plan:` prefix and a final
    /// period are accepted; anything else is an error.
    ///
    /// ```
    /// use agent_driver_planner::plan::{DrivingPlan, Behaviour, Speed};
    /// let p = DrivingPlan::parse("Driving Plan: MOVE FORWARD WITH A CONSTANT SPEED").unwrap();
    /// assert_eq!(p, DrivingPlan::new(Behaviour::MoveForward, Speed::ConstantSpeed));
    /// assert_eq!(DrivingPlan::parse("turn_left with quick_deceleration").unwrap().to_string(),
    ///            "turn_left with a quick deceleration");
    /// assert!(DrivingPlan::parse("MOVE FORWARD FAST").is_err());
    /// ```
    pub fn parse(text: &str) -> Result<DrivingPlan, PlanParseError> {
        let mut t = text.trim();
        for prefix in ["driving plan:", "meta action:"] {
            if t.len() >= prefix.len() && t[..prefix.len()].eq_ignore_ascii_case(prefix) {
                t = t[prefix.len()..].trim();
            }
        }
        let t = t.strip_suffix('.').unwrap_or(t);
        let words: Vec<String> = t
            .split(|c: char| c.is_whitespace() || c == '_')
            .filter(|w| !w.is_empty())
            .map(|w| w.to_ascii_lowercase())
            .collect();
        if words.is_empty() {
            return Err(PlanParseError::Empty);
        }
        let w: Vec<&str> = words.iter().map(String::as_str).collect();
        let (behaviour, rest) = match w.as_slice() {
            ["stop", rest @ ..] => (Behaviour::Stop, rest),
            ["move", "forward", rest @ ..] => (Behaviour::MoveForward, rest),
            ["change", "lane", "to", "left", rest @ ..] => (Behaviour::ChangeLaneToLeft, rest),
            ["change", "lane", "to", "right", rest @ ..] => (Behaviour::ChangeLaneToRight, rest),
            ["turn", "left", rest @ ..] => (Behaviour::TurnLeft, rest),
            ["turn", "right", rest @ ..] => (Behaviour::TurnRight, rest),
            _ => return Err(PlanParseError::Behaviour(text.trim().into())),
        };
        if behaviour == Behaviour::Stop {
            return if rest.is_empty() {
                Ok(DrivingPlan::STOP)
            } else {
                Err(PlanParseError::StopWithSpeed(text.trim().into()))
            };
        }
        let rest = match rest {
            ["with", "a" | "an", r @ ..] | ["with", r @ ..] => r,
            _ => return Err(PlanParseError::Speed(text.trim().into())),
        };
        let speed = match rest {
            ["constant", "speed"] => Speed::ConstantSpeed,
            ["deceleration"] => Speed::Deceleration,
            ["quick", "deceleration"] => Speed::QuickDeceleration,
            ["deceleration", "to", "zero"] => Speed::DecelerationToZero,
            ["acceleration"] => Speed::Acceleration,
            ["quick", "acceleration"] => Speed::QuickAcceleration,
            _ => return Err(PlanParseError::Speed(text.trim().into())),
        };
        Ok(DrivingPlan::new(behaviour, speed))
    }

    /// The reference rule (facts 5.2) that labels a driven or planned future.
    ///
    /// `last_history_step` is the ego's displacement over the last 0.5 s before now;
    /// `future` holds the 6 positions at 0.5 ... 3.0 s; all in base_link metres.
    /// Speeds are step lengths in metres per 0.5 s with epsilon 0.5; the behaviour comes
    /// from the lateral offsets (2 m: forward, 4 m: turn rather than lane change).
    ///
    /// ```
    /// use agent_driver_planner::plan::DrivingPlan;
    /// use agent_driver_tools::frame::Vec2;
    /// let fut: Vec<Vec2> = (1..=6).map(|k| Vec2::new(2.5 * k as f64, 0.0)).collect();
    /// let p = DrivingPlan::label_future(Vec2::new(2.5, 0.0), &fut);
    /// assert_eq!(p.reference_label(), "MOVE FORWARD WITH A CONSTANT SPEED");
    /// ```
    pub fn label_future(last_history_step: Vec2, future: &[Vec2]) -> DrivingPlan {
        const EPS: f64 = 0.5;
        let cur = last_history_step.x.hypot(last_history_step.y);
        let n = future.len();
        let end = match n {
            0 => 0.0,
            1 => future[0].x.hypot(future[0].y),
            _ => future[n - 1].distance(future[n - 2]),
        };
        if cur < EPS && end < EPS {
            return DrivingPlan::STOP;
        }
        let speed = if end < EPS {
            Speed::DecelerationToZero
        } else if (end - cur).abs() < EPS {
            Speed::ConstantSpeed
        } else if cur > end {
            if cur > 2.0 * end {
                Speed::QuickDeceleration
            } else {
                Speed::Deceleration
            }
        } else if end > 2.0 * cur {
            Speed::QuickAcceleration
        } else {
            Speed::Acceleration
        };
        let behaviour = if future.iter().all(|p| lateral_right(*p).abs() < 2.0) {
            Behaviour::MoveForward
        } else {
            let last = future.last().copied().unwrap_or_default();
            let right = lateral_right(last);
            match (right < 0.0, right.abs() > 4.0) {
                (true, true) => Behaviour::TurnLeft,
                (true, false) => Behaviour::ChangeLaneToLeft,
                (false, true) => Behaviour::TurnRight,
                (false, false) => Behaviour::ChangeLaneToRight,
            }
        };
        DrivingPlan::new(behaviour, speed)
    }
}

impl fmt::Display for DrivingPlan {
    /// `move_forward with a constant speed`, or `stop`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.speed {
            None => f.write_str(self.behaviour.name()),
            Some(s) => write!(f, "{} with {}", self.behaviour.name(), s.phrase()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn there_are_31_plans_and_each_round_trips_in_both_forms() {
        let all = DrivingPlan::all();
        assert_eq!(all.len(), 31);
        for p in &all {
            assert_eq!(DrivingPlan::parse(&p.to_string()).unwrap(), *p);
            assert_eq!(DrivingPlan::parse(&p.reference_label()).unwrap(), *p);
        }
        assert_eq!(
            DrivingPlan::new(Behaviour::ChangeLaneToRight, Speed::QuickAcceleration)
                .reference_label(),
            "CHANGE LANE TO RIGHT WITH A QUICK ACCELERATION"
        );
    }

    #[test]
    fn parser_is_strict() {
        for bad in [
            "",
            "STOP WITH A DECELERATION",
            "MOVE FORWARD",
            "CHANE LANE TO RIGHT WITH A CONSTANT SPEED",
            "MOVE FORWARD WITH A CONSTANT SPEED AND THEN STOP",
            "move forward with speed",
            "Thoughts: move forward",
        ] {
            assert!(DrivingPlan::parse(bad).is_err(), "{bad:?} accepted");
        }
        assert_eq!(DrivingPlan::parse(" stop. ").unwrap(), DrivingPlan::STOP);
        assert_eq!(
            DrivingPlan::parse("Meta Action: TURN RIGHT WITH AN ACCELERATION").unwrap(),
            DrivingPlan::new(Behaviour::TurnRight, Speed::Acceleration)
        );
    }

    fn straight(step: f64) -> Vec<Vec2> {
        (1..=6).map(|k| Vec2::new(step * k as f64, 0.0)).collect()
    }

    #[test]
    fn labels_follow_the_reference_rules() {
        let lab = |h: f64, fut: &[Vec2]| DrivingPlan::label_future(Vec2::new(h, 0.0), fut);
        assert_eq!(lab(0.1, &straight(0.1)), DrivingPlan::STOP);
        // end step 0.3 < 0.5: to zero
        let mut slowing = straight(2.0);
        slowing[5] = Vec2::new(slowing[4].x + 0.3, 0.0);
        assert_eq!(lab(2.0, &slowing).speed(), Some(Speed::DecelerationToZero));
        assert_eq!(lab(2.0, &straight(2.3)).speed(), Some(Speed::ConstantSpeed));
        assert_eq!(lab(3.0, &straight(2.0)).speed(), Some(Speed::Deceleration));
        assert_eq!(
            lab(5.0, &straight(2.0)).speed(),
            Some(Speed::QuickDeceleration)
        );
        assert_eq!(lab(2.0, &straight(3.0)).speed(), Some(Speed::Acceleration));
        assert_eq!(
            lab(1.0, &straight(2.5)).speed(),
            Some(Speed::QuickAcceleration)
        );
        // lateral: base_link +y is left
        let lane_left: Vec<Vec2> = (1..=6)
            .map(|k| Vec2::new(2.0 * k as f64, 0.6 * k as f64))
            .collect();
        assert_eq!(
            lab(2.0, &lane_left).behaviour(),
            Behaviour::ChangeLaneToLeft
        );
        let turn_right: Vec<Vec2> = (1..=6)
            .map(|k| Vec2::new(2.0 * k as f64, -(k as f64)))
            .collect();
        assert_eq!(lab(2.0, &turn_right).behaviour(), Behaviour::TurnRight);
    }
}
