//! THE conversion between `base_link` (REP 103, in every message and in [`crate::frame`])
//! and the text layer the LLM reads and writes. By default the text layer uses the paper's
//! convention — x to the right, y forward, ego at (0, 0) — so that models fine-tuned on the
//! reference data stay usable; [`TextFrame::Rep103`] switches it to REP 103.
//! No other module converts coordinates.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::frame::Vec2;

/// Which convention the text layer uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TextFrame {
    /// The paper's: x lateral (positive right), y forward.
    #[default]
    Paper,
    /// REP 103: x forward, y left.
    Rep103,
}

impl TextFrame {
    /// Parses the parameter value (`paper` or `rep103`).
    pub fn parse(s: &str) -> Option<TextFrame> {
        match s {
            "paper" => Some(TextFrame::Paper),
            "rep103" | "rep_103" => Some(TextFrame::Rep103),
            _ => None,
        }
    }

    /// base_link -> text coordinates.
    pub fn to_text(self, p: Vec2) -> [f64; 2] {
        match self {
            TextFrame::Paper => [-p.y, p.x],
            TextFrame::Rep103 => [p.x, p.y],
        }
    }

    /// Text coordinates -> base_link.
    pub fn from_text(self, t: [f64; 2]) -> Vec2 {
        match self {
            TextFrame::Paper => Vec2::new(t[1], -t[0]),
            TextFrame::Rep103 => Vec2::new(t[0], t[1]),
        }
    }

    /// A base_link heading as a heading in the text frame (counter-clockwise from the
    /// text x axis, in (-pi, pi]).
    pub fn yaw_to_text(self, yaw: f64) -> f64 {
        match self {
            TextFrame::Paper => normalise_angle(yaw + PI / 2.0),
            TextFrame::Rep103 => normalise_angle(yaw),
        }
    }

    /// A text-frame heading as a base_link heading.
    pub fn yaw_from_text(self, yaw: f64) -> f64 {
        match self {
            TextFrame::Paper => normalise_angle(yaw - PI / 2.0),
            TextFrame::Rep103 => normalise_angle(yaw),
        }
    }

    /// An object's size as the text prints it: extent along text x, then along text y,
    /// for an object heading forward (paper: (width, length); REP 103: (length, width)).
    pub fn size_to_text(self, length: f64, width: f64) -> [f64; 2] {
        match self {
            TextFrame::Paper => [width, length],
            TextFrame::Rep103 => [length, width],
        }
    }

    /// Name of the convention, as the tool descriptions state it.
    pub fn describe(self) -> &'static str {
        match self {
            TextFrame::Paper => {
                "x is lateral (positive to the right), y is forward, metres, ego at (0, 0)"
            }
            TextFrame::Rep103 => {
                "x is forward, y is lateral (positive to the left), metres, ego at (0, 0)"
            }
        }
    }
}

/// Metres to the right of the ego (the paper's x), whatever the text frame.
pub fn lateral_right(p: Vec2) -> f64 {
    -p.y
}

/// Metres ahead of the ego (the paper's y), whatever the text frame.
pub fn forward(p: Vec2) -> f64 {
    p.x
}

/// An angle in (-pi, pi].
pub fn normalise_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let mut r = a.rem_euclid(2.0 * PI);
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

/// A number with 2 decimals, without a "-0.00".
pub fn num(v: f64) -> String {
    let s = format!("{v:.2}");
    if s == "-0.00" {
        "0.00".into()
    } else {
        s
    }
}

/// A text point "(x, y)".
pub fn point(t: [f64; 2]) -> String {
    format!("({}, {})", num(t[0]), num(t[1]))
}

/// A number rounded to 2 decimals, for JSON results that match the text.
pub fn round2(v: f64) -> f64 {
    let r = (v * 100.0).round() / 100.0;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn paper_frame_is_x_right_y_forward() {
        // 10 m ahead, 2 m to the left in base_link
        let p = Vec2::new(10.0, 2.0);
        assert_eq!(TextFrame::Paper.to_text(p), [-2.0, 10.0]);
        assert_eq!(TextFrame::Rep103.to_text(p), [10.0, 2.0]);
        assert_eq!(lateral_right(p), -2.0);
        assert_eq!(forward(p), 10.0);
        // heading straight ahead is +y in the paper frame
        assert!((TextFrame::Paper.yaw_to_text(0.0) - PI / 2.0).abs() < 1e-12);
        assert_eq!(TextFrame::Paper.size_to_text(4.5, 1.9), [1.9, 4.5]);
    }

    #[test]
    fn formatting_is_two_decimals_without_negative_zero() {
        assert_eq!(num(-0.001), "0.00");
        assert_eq!(num(1.005), "1.00"); // binary 1.005 is below 1.005
        assert_eq!(point([1.0, -2.345]), "(1.00, -2.35)");
        assert_eq!(round2(-0.001), 0.0);
    }

    proptest! {
        #[test]
        fn conversion_round_trips(x in -1e6f64..1e6, y in -1e6f64..1e6, paper in any::<bool>()) {
            let f = if paper { TextFrame::Paper } else { TextFrame::Rep103 };
            let p = Vec2::new(x, y);
            prop_assert_eq!(f.from_text(f.to_text(p)), p);
            let t = [x, y];
            prop_assert_eq!(f.to_text(f.from_text(t)), t);
        }

        #[test]
        fn yaw_round_trips(yaw in -10.0f64..10.0, paper in any::<bool>()) {
            let f = if paper { TextFrame::Paper } else { TextFrame::Rep103 };
            let back = f.yaw_from_text(f.yaw_to_text(yaw));
            let d = normalise_angle(back - yaw).abs();
            prop_assert!(d < 1e-9, "{yaw} -> {back}");
        }
    }
}
