//! The motion-plan text format shared by the prompts, the grammar and the parser:
//! exactly six `(x,y)` pairs, `[(x1,y1),...,(x6,y6)]` (paper convention: x right,
//! y forward, metres, 0.5 s apart). Lives here so the grammar given to the server and the
//! parser of its output cannot drift apart.

/// Number of waypoints in a plan.
pub const WAYPOINT_COUNT: usize = 6;

/// GBNF grammar (llama.cpp `grammar`) whose every sentence [`parse_waypoints`] accepts:
/// six pairs of numbers with at most 3 integer and 3 fraction digits.
pub const WAYPOINTS_GBNF: &str = r#"root ::= "[" pair "," pair "," pair "," pair "," pair "," pair "]"
pair ::= "(" num "," num ")"
num ::= "-"? [0-9] [0-9]? [0-9]? ("." [0-9] [0-9]? [0-9]?)?
"#;

/// Why a waypoint text was rejected; `position` is a byte offset into the trimmed text.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WaypointParseError {
    /// The text does not have the `[(x,y),...]` form.
    #[error("waypoints: expected {expected} at byte {position}")]
    Syntax {
        /// Byte offset of the problem.
        position: usize,
        /// What should have been there.
        expected: &'static str,
    },
    /// Not exactly six pairs.
    #[error("waypoints: expected exactly 6 (x,y) pairs, found {found}")]
    Count {
        /// Pairs found.
        found: usize,
    },
    /// A number is not finite (`inf`, `NaN`, or overflowing).
    #[error("waypoints: number `{text}` at byte {position} is not finite")]
    NotFinite {
        /// Byte offset of the number.
        position: usize,
        /// The number as written.
        text: String,
    },
}

/// Parses the whole (trimmed) text as `[(x1,y1),...,(x6,y6)]`. Whitespace between tokens
/// is allowed; anything else (prose, a seventh pair, a missing bracket) is an error.
///
/// ```
/// let w = agent_driver_llm::parse_waypoints("[(0.1,2.5),(0.2,5),(0,7.5),(0,10),(0,12.5),(-0.3,15)]").unwrap();
/// assert_eq!(w[5], (-0.3, 15.0));
/// ```
pub fn parse_waypoints(text: &str) -> Result<[(f64, f64); WAYPOINT_COUNT], WaypointParseError> {
    let mut p = Scanner {
        s: text.trim().as_bytes(),
        i: 0,
    };
    let mut pairs = Vec::with_capacity(WAYPOINT_COUNT);
    p.expect(b'[', "`[`")?;
    loop {
        p.expect(b'(', "`(`")?;
        let x = p.number()?;
        p.expect(b',', "`,` between x and y")?;
        let y = p.number()?;
        p.expect(b')', "`)`")?;
        pairs.push((x, y));
        p.skip_ws();
        match p.peek() {
            Some(b',') => p.i += 1,
            Some(b']') => {
                p.i += 1;
                break;
            }
            _ => {
                return Err(WaypointParseError::Syntax {
                    position: p.i,
                    expected: "`,` or `]`",
                })
            }
        }
    }
    p.skip_ws();
    if p.i != p.s.len() {
        return Err(WaypointParseError::Syntax {
            position: p.i,
            expected: "end of text after `]`",
        });
    }
    pairs
        .try_into()
        .map_err(|v: Vec<_>| WaypointParseError::Count { found: v.len() })
}

struct Scanner<'a> {
    s: &'a [u8],
    i: usize,
}

impl Scanner<'_> {
    fn peek(&self) -> Option<u8> {
        self.s.get(self.i).copied()
    }
    fn skip_ws(&mut self) {
        while self.peek().is_some_and(|c| c.is_ascii_whitespace()) {
            self.i += 1;
        }
    }
    fn expect(&mut self, c: u8, expected: &'static str) -> Result<(), WaypointParseError> {
        self.skip_ws();
        if self.peek() == Some(c) {
            self.i += 1;
            Ok(())
        } else {
            Err(WaypointParseError::Syntax {
                position: self.i,
                expected,
            })
        }
    }
    /// A decimal number: `-?digits(.digits)?([eE][+-]?digits)?` (also `+` and `.5`).
    fn number(&mut self) -> Result<f64, WaypointParseError> {
        self.skip_ws();
        let start = self.i;
        let digits = |sc: &mut Self| {
            let from = sc.i;
            while sc.peek().is_some_and(|c| c.is_ascii_digit()) {
                sc.i += 1;
            }
            sc.i - from
        };
        if matches!(self.peek(), Some(b'-' | b'+')) {
            self.i += 1;
        }
        let mut n = digits(self);
        if self.peek() == Some(b'.') {
            self.i += 1;
            n += digits(self);
        }
        if n == 0 {
            return Err(WaypointParseError::Syntax {
                position: start,
                expected: "a number",
            });
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            self.i += 1;
            if matches!(self.peek(), Some(b'-' | b'+')) {
                self.i += 1;
            }
            if digits(self) == 0 {
                return Err(WaypointParseError::Syntax {
                    position: self.i,
                    expected: "exponent digits",
                });
            }
        }
        // The scanned slice is ASCII by construction.
        let text = std::str::from_utf8(&self.s[start..self.i]).unwrap_or_default();
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(WaypointParseError::NotFinite {
                position: start,
                text: text.to_string(),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_the_exact_form_with_spaces() {
        let w = parse_waypoints(
            " [ (15.0, 4.0), (23.6,8.7),(9.0,1.0),(1.0,1.0),(-1.0,-1.0),(+.5,1e2) ]\n",
        )
        .unwrap();
        assert_eq!(w[0], (15.0, 4.0));
        assert_eq!(w[5], (0.5, 100.0));
    }

    #[test]
    fn rejects_everything_else_with_a_reason() {
        use WaypointParseError::*;
        let six = "(0,1),(0,2),(0,3),(0,4),(0,5),(0,6)";
        type Check = fn(&WaypointParseError) -> bool;
        let cases: Vec<(String, Check)> = vec![
            (format!("Planned Trajectory: [{six}]"), |e| {
                matches!(e, Syntax { position: 0, .. })
            }),
            (format!("[{six}] ok"), |e| {
                matches!(
                    e,
                    Syntax {
                        expected: "end of text after `]`",
                        ..
                    }
                )
            }),
            (format!("[{six},(0,7)]"), |e| {
                matches!(e, Count { found: 7 })
            }),
            ("[(0,1),(0,2)]".into(), |e| matches!(e, Count { found: 2 })),
            (format!("[{six}"), |e| {
                matches!(
                    e,
                    Syntax {
                        expected: "`,` or `]`",
                        ..
                    }
                )
            }),
            ("[(0,1),(0,2),(0,3),(0,4),(0,5),(0,1e999)]".into(), |e| {
                matches!(e, NotFinite { .. })
            }),
            ("[(0,1),(0,2),(0,3),(0,4),(0,5),(0,nan)]".into(), |e| {
                matches!(
                    e,
                    Syntax {
                        expected: "a number",
                        ..
                    }
                )
            }),
            ("[(0;1)]".into(), |e| matches!(e, Syntax { .. })),
            ("[(1e,1)]".into(), |e| {
                matches!(
                    e,
                    Syntax {
                        expected: "exponent digits",
                        ..
                    }
                )
            }),
            ("".into(), |e| matches!(e, Syntax { position: 0, .. })),
            ("[(0,1),(0,2),(0,3),(0,4),(0,5),(0,６)]".into(), |e| {
                matches!(e, Syntax { .. })
            }),
        ];
        for (text, ok) in cases {
            let e = parse_waypoints(&text).unwrap_err();
            assert!(ok(&e), "{text:?} -> {e:?}");
        }
    }
}
