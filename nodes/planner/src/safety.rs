//! The last rule of a frame: never publish a plan the planner has flagged while a clear
//! one is at hand. After self-reflection, the candidates — the reflected plan, the plan
//! before reflection, the embedded reasoner's plan (when the LLM planned) and a
//! comfortable stop — are each checked with self-reflection's collision check and the
//! plausibility check; the first clear one in that order is published, and when every
//! one is flagged, the least bad ([`choose_safe_candidate`]).

use std::cmp::Reverse;
use std::fmt;

use agent_driver_tools::Frame;

use crate::chain::Source;
use crate::motion::{check_plausible, MotionError, MotionLimits, Waypoints, DT};
use crate::reflect::{colliding_steps, ReflectionParams};

/// What a candidate plan is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CandidateKind {
    /// Self-reflection's optimised plan.
    Reflected,
    /// The motion plan as it came to self-reflection.
    Planned,
    /// The embedded reasoner's plan (a candidate of its own when the LLM planned).
    Embedded,
    /// A comfortable stop along the current heading.
    ComfortableStop,
}

/// One plan the frame could publish, with its checks.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// What it is.
    pub kind: CandidateKind,
    /// For `reason` and the trace, e.g. "LLM plan", "embedded plan".
    pub name: &'static str,
    /// The waypoints (base_link).
    pub waypoints: Waypoints,
    /// `PlanResult.source` when it is published.
    pub source: Source,
    /// Waypoints (indices from 0) that self-reflection's collision check flags.
    pub colliding: Vec<usize>,
    /// Why it is not plausible, if it is not.
    pub implausible: Option<MotionError>,
}

/// What every candidate is checked against: self-reflection's collision check on the
/// frame, and the plausibility limits for the ego's speed.
#[derive(Clone, Copy, Debug)]
pub struct Checks<'a> {
    /// The frame the plan is for.
    pub frame: &'a Frame,
    /// The ego's speed, m/s.
    pub speed: f64,
    /// The plausibility limits.
    pub limits: &'a MotionLimits,
    /// Self-reflection's parameters (its collision check).
    pub reflection: &'a ReflectionParams,
}

impl Checks<'_> {
    /// `waypoints` as a candidate, with both checks' results.
    pub fn assess(
        &self,
        kind: CandidateKind,
        name: &'static str,
        waypoints: Waypoints,
        source: Source,
    ) -> Candidate {
        Candidate {
            kind,
            name,
            waypoints,
            source,
            colliding: colliding_steps(self.frame, &waypoints, self.reflection),
            implausible: check_plausible(&waypoints, self.speed, self.limits).err(),
        }
    }
}

impl Candidate {
    /// Neither colliding nor implausible.
    pub fn is_clear(&self) -> bool {
        self.colliding.is_empty() && self.implausible.is_none()
    }

    /// What is wrong with it, e.g. "collides at 1.0, 1.5 s" or "clear".
    pub fn verdict(&self) -> String {
        let mut v = Vec::new();
        if let Some(e) = &self.implausible {
            v.push(format!("implausible ({e})"));
        }
        if !self.colliding.is_empty() {
            v.push(format!("collides at {}", collision_times(&self.colliding)));
        }
        if v.is_empty() {
            "clear".into()
        } else {
            v.join(", ")
        }
    }
}

/// "1.0, 1.5 s" for waypoints 1 and 2 (from 0).
pub fn collision_times(steps: &[usize]) -> String {
    let t: Vec<String> = steps
        .iter()
        .map(|i| format!("{:.1}", (i + 1) as f64 * DT))
        .collect();
    format!("{} s", t.join(", "))
}

/// Which candidate to publish.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Choice {
    /// Index into the candidates.
    pub index: usize,
    /// No candidate was clear: `index` is the least bad.
    pub all_flagged: bool,
}

/// The first clear candidate, in the order given (the order of preference). When none is
/// clear, the least bad: a plausible one before an implausible one (a plan the vehicle
/// cannot follow is no plan), then the one whose first collision comes latest (the next
/// frame replans long before), then the one with the fewest colliding waypoints, then
/// the earlier in the order. `None` only for no candidates.
pub fn choose_safe_candidate(candidates: &[Candidate]) -> Option<Choice> {
    if let Some(index) = candidates.iter().position(Candidate::is_clear) {
        return Some(Choice {
            index,
            all_flagged: false,
        });
    }
    candidates
        .iter()
        .enumerate()
        .min_by_key(|(i, c)| {
            (
                c.implausible.is_some(),
                Reverse(c.colliding.first().copied().unwrap_or(usize::MAX)),
                c.colliding.len(),
                *i,
            )
        })
        .map(|(index, _)| Choice {
            index,
            all_flagged: true,
        })
}

/// A plan self-reflection flagged, and what could replace it.
#[derive(Clone, Debug, PartialEq)]
pub struct FlaggedPlan {
    /// The plan as it came to self-reflection (flagged).
    pub waypoints: Waypoints,
    /// What it is: "LLM plan", "embedded plan" or "comfortable stop".
    pub name: &'static str,
    /// Its source.
    pub source: Source,
    /// Self-reflection's optimised plan, when it changed the waypoints.
    pub reflected: Option<Waypoints>,
    /// The embedded reasoner's plan, when another reasoner made `waypoints`.
    pub embedded: Option<Waypoints>,
    /// The comfortable stop.
    pub stop: Waypoints,
}

/// What self-reflection's own result was.
#[derive(Clone, Debug, PartialEq)]
pub enum ReflectionVerdict {
    /// The optimised plan failed the plausibility check.
    Rejected(MotionError),
    /// The optimised plan still collides at these waypoints (from 0).
    StillCollides(Vec<usize>),
    /// The optimised plan is clear.
    Clear,
    /// Optimisation left the plan as it was; the plan's own checks.
    NotCleared(Candidate),
}

impl fmt::Display for ReflectionVerdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReflectionVerdict::Rejected(e) => write!(f, "reflection result rejected ({e})"),
            ReflectionVerdict::StillCollides(steps) => write!(
                f,
                "reflection result still collides at {}",
                collision_times(steps)
            ),
            ReflectionVerdict::Clear => f.write_str("reflection result clear"),
            ReflectionVerdict::NotCleared(plan) => write!(
                f,
                "self-reflection could not clear the {} ({})",
                plan.name,
                plan.verdict()
            ),
        }
    }
}

/// Why a candidate other than the reflected plan went out.
#[derive(Clone, Debug, PartialEq)]
pub struct SafetyFallback {
    /// Self-reflection's own result.
    pub why: ReflectionVerdict,
    /// The candidate published.
    pub published: Candidate,
    /// Every candidate with its checks, when none was clear (`published` is the least bad).
    pub all_flagged: Option<Vec<Candidate>>,
}

/// "embedded plan: clear; comfortable stop: collides at 3.0 s".
fn candidate_list(candidates: &[Candidate]) -> String {
    candidates
        .iter()
        .map(|c| format!("{}: {}", c.name, c.verdict()))
        .collect::<Vec<_>>()
        .join("; ")
}

impl fmt::Display for SafetyFallback {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.all_flagged {
            Some(all) => write!(
                f,
                "{}; every candidate is flagged ({}); published the least bad: {} ({})",
                self.why,
                candidate_list(all),
                with_article(&self.published),
                self.published.verdict()
            ),
            None => write!(
                f,
                "{}; published {}",
                self.why,
                with_article(&self.published)
            ),
        }
    }
}

/// What to publish for a flagged plan, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct SafePlan {
    /// The candidate to publish.
    pub published: Candidate,
    /// For `PlanResult.reason`; `None` when the reflected plan is clear (the normal case).
    pub reason: Option<SafetyFallback>,
    /// For the trace: which candidate was published and why, and every candidate's checks.
    pub note: String,
    /// Every candidate, in the order of preference, with its checks.
    pub candidates: Vec<Candidate>,
}

/// "the embedded plan", "a comfortable stop".
fn with_article(c: &Candidate) -> String {
    match c.kind {
        CandidateKind::ComfortableStop => format!("a {}", c.name),
        _ => format!("the {}", c.name),
    }
}

/// Checks the candidates for a flagged plan (the reflected plan, the plan itself, the
/// embedded plan, the comfortable stop; each once) and picks the one to publish with
/// [`choose_safe_candidate`].
pub fn publish_safe_plan(f: &FlaggedPlan, checks: &Checks<'_>) -> SafePlan {
    let reflected_source = if f.source == Source::Fallback {
        Source::Fallback
    } else {
        Source::Reflected
    };
    let proposals = [
        f.reflected.map(|w| {
            (
                CandidateKind::Reflected,
                "reflected plan",
                w,
                reflected_source,
            )
        }),
        Some((CandidateKind::Planned, f.name, f.waypoints, f.source)),
        f.embedded.map(|w| {
            (
                CandidateKind::Embedded,
                "embedded plan",
                w,
                Source::Fallback,
            )
        }),
        Some((
            CandidateKind::ComfortableStop,
            "comfortable stop",
            f.stop,
            Source::Fallback,
        )),
    ];
    let mut candidates: Vec<Candidate> = Vec::new();
    for (kind, name, w, source) in proposals.into_iter().flatten() {
        if candidates.iter().all(|c| c.waypoints != w) {
            candidates.push(checks.assess(kind, name, w, source));
        }
    }
    // the plan itself is always a candidate, so there is a choice
    let choice = choose_safe_candidate(&candidates).unwrap_or(Choice {
        index: 0,
        all_flagged: true,
    });
    let published = candidates[choice.index].clone();
    let why = match candidates
        .iter()
        .find(|c| c.kind == CandidateKind::Reflected)
    {
        Some(r) => match &r.implausible {
            Some(e) => ReflectionVerdict::Rejected(e.clone()),
            None if !r.colliding.is_empty() => {
                ReflectionVerdict::StillCollides(r.colliding.clone())
            }
            None => ReflectionVerdict::Clear,
        },
        None => ReflectionVerdict::NotCleared(candidates[0].clone()),
    };
    let reason = if choice.all_flagged {
        Some(SafetyFallback {
            why: why.clone(),
            published: published.clone(),
            all_flagged: Some(candidates.clone()),
        })
    } else if published.kind == CandidateKind::Reflected {
        None
    } else {
        Some(SafetyFallback {
            why: why.clone(),
            published: published.clone(),
            all_flagged: None,
        })
    };
    let note = format!(
        "published {} ({}): {}\ncandidates in order: {}",
        with_article(&published),
        published.verdict(),
        match &reason {
            Some(r) => r.to_string(),
            None => why.to_string(),
        },
        candidate_list(&candidates)
    );
    SafePlan {
        published,
        reason,
        note,
        candidates,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::{comfortable_stop, constant_velocity};
    use agent_driver_tools::frame::{Object, Vec2};

    fn flagged(kind: CandidateKind, colliding: Vec<usize>, implausible: bool) -> Candidate {
        Candidate {
            kind,
            name: "test",
            waypoints: constant_velocity(4.0),
            source: Source::Embedded,
            colliding,
            implausible: implausible.then_some(MotionError::Backtrack { step: 2 }),
        }
    }

    #[test]
    fn the_first_clear_candidate_wins_in_order() {
        let c = [
            flagged(CandidateKind::Reflected, vec![], true),
            flagged(CandidateKind::Planned, vec![3], false),
            flagged(CandidateKind::Embedded, vec![], false),
            flagged(CandidateKind::ComfortableStop, vec![], false),
        ];
        assert_eq!(
            choose_safe_candidate(&c),
            Some(Choice {
                index: 2,
                all_flagged: false
            })
        );
        assert_eq!(choose_safe_candidate(&c[3..]).unwrap().index, 0);
        assert_eq!(choose_safe_candidate(&[]), None);
    }

    #[test]
    fn when_all_are_flagged_the_least_bad_is_chosen() {
        // plausible before implausible, even when the implausible one is clear of objects
        let c = [
            flagged(CandidateKind::Reflected, vec![], true),
            flagged(CandidateKind::Planned, vec![0, 1, 2], false),
        ];
        assert_eq!(
            choose_safe_candidate(&c),
            Some(Choice {
                index: 1,
                all_flagged: true
            })
        );
        // then the latest first collision, then the fewest colliding waypoints
        let c = [
            flagged(CandidateKind::Reflected, vec![1, 2], false),
            flagged(CandidateKind::Planned, vec![4, 5], false),
            flagged(CandidateKind::ComfortableStop, vec![4], false),
        ];
        assert_eq!(choose_safe_candidate(&c).unwrap().index, 2);
        // a tie keeps the order of preference
        let c = [
            flagged(CandidateKind::Planned, vec![5], false),
            flagged(CandidateKind::ComfortableStop, vec![5], false),
        ];
        assert_eq!(
            choose_safe_candidate(&c),
            Some(Choice {
                index: 0,
                all_flagged: true
            })
        );
    }

    #[test]
    fn assess_uses_reflections_check_and_the_plausibility_limits() {
        let car = Object {
            id: 7,
            category: "car".into(),
            position: Vec2::new(12.0, 0.0),
            yaw: 0.0,
            length: 4.5,
            width: 1.9,
            velocity: Vec2::default(),
        };
        let frame = Frame {
            objects: Some(vec![car]),
            ..Frame::default()
        };
        let (lim, rp) = (MotionLimits::default(), ReflectionParams::default());
        let checks = Checks {
            frame: &frame,
            speed: 8.0,
            limits: &lim,
            reflection: &rp,
        };
        let a = |w: Waypoints| checks.assess(CandidateKind::Planned, "plan", w, Source::Embedded);
        // 8 m/s straight through the car 12 m ahead: flagged from 1.0 s until past it
        let into = a(constant_velocity(8.0));
        assert!(!into.is_clear());
        assert_eq!(into.colliding, vec![1, 2, 3], "{}", into.verdict());
        assert_eq!(into.verdict(), "collides at 1.0, 1.5, 2.0 s");
        // a stop at 6 m/s^2 ends 5.3 m on, the ego's front short of the car's rear (9.75 m)
        let stop = a(comfortable_stop(8.0, 6.0));
        assert!(stop.is_clear(), "{}", stop.verdict());
        assert_eq!(stop.verdict(), "clear");
        // a jump sideways is implausible whatever it hits
        let mut jump = comfortable_stop(8.0, 6.0);
        jump[3].y = 4.0;
        let j = a(jump);
        assert!(j.implausible.is_some() && j.verdict().starts_with("implausible"));
    }
}
