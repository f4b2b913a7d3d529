//! The safety cascade, the last rule of a frame: **a trajectory the planner knows
//! collides or is implausible is never published while a clear one exists.**
//!
//! The candidates, in order: the reasoner's proposal; its reflected version
//! (self-reflection's optimised plan); the same path with a braking speed profile (the
//! least constant deceleration within the comfort band that clears it); the embedded
//! reasoner's plan; a comfortable stop; an emergency stop at `emergency_decel`. Each is
//! checked with self-reflection's collision check and the plausibility limits (the
//! comfort band, [`MotionLimits`]; only the emergency stop is held to
//! [`MotionLimits::emergency`]). The first clear one is published; when none is, the
//! least bad ([`choose_safe_candidate`]: normally the emergency stop, whose first
//! collision is latest). Candidates are made lazily: a clear proposal costs one check.

use std::cmp::Reverse;
use std::fmt;

use agent_driver_tools::frame::{Frame, Vec2};
use serde::Serialize;

use crate::chain::Source;
use crate::motion::{check_plausible, comfortable_stop, MotionError, MotionLimits, Waypoints, DT};
use crate::reflect::{colliding_steps, ReflectionParams};

/// What a candidate plan is (`PlanResult.safety_candidate`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum CandidateKind {
    /// The reasoner's motion plan as it came to self-reflection.
    Proposal,
    /// Self-reflection's optimised plan.
    Reflected,
    /// The proposal's path with a braking speed profile.
    Braking,
    /// The embedded reasoner's plan (a candidate of its own when another reasoner planned).
    Embedded,
    /// A comfortable stop along the current heading (`fallback.stop_decel`).
    ComfortableStop,
    /// An emergency stop along the current heading at `limits.emergency_decel`.
    EmergencyStop,
}

impl CandidateKind {
    /// Every kind, in the cascade's order.
    pub const ALL: [CandidateKind; 6] = [
        CandidateKind::Proposal,
        CandidateKind::Reflected,
        CandidateKind::Braking,
        CandidateKind::Embedded,
        CandidateKind::ComfortableStop,
        CandidateKind::EmergencyStop,
    ];

    /// As `PlanResult.safety_candidate` (the message's `CANDIDATE_*` constants).
    pub fn as_str(self) -> &'static str {
        match self {
            CandidateKind::Proposal => "proposal",
            CandidateKind::Reflected => "reflected",
            CandidateKind::Braking => "braking",
            CandidateKind::Embedded => "embedded",
            CandidateKind::ComfortableStop => "comfortable_stop",
            CandidateKind::EmergencyStop => "emergency_stop",
        }
    }
}

/// How the cascade ended (`PlanResult.safety_outcome`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum SafetyOutcome {
    /// Self-reflection is switched off: nothing was checked (the proposal went out).
    Unchecked,
    /// The proposal was clear.
    ProposalClear,
    /// The proposal was flagged; the published candidate is the first clear one.
    Replaced,
    /// No candidate was clear: the least bad went out.
    AllFlagged,
}

impl SafetyOutcome {
    /// As `PlanResult.safety_outcome` (the message's `SAFETY_*` constants).
    pub fn code(self) -> u8 {
        match self {
            SafetyOutcome::ProposalClear => 0,
            SafetyOutcome::Replaced => 1,
            SafetyOutcome::AllFlagged => 2,
            SafetyOutcome::Unchecked => 3,
        }
    }

    /// For logs and diagnostics, e.g. "replaced".
    pub fn as_str(self) -> &'static str {
        match self {
            SafetyOutcome::ProposalClear => "proposal_clear",
            SafetyOutcome::Replaced => "replaced",
            SafetyOutcome::AllFlagged => "all_flagged",
            SafetyOutcome::Unchecked => "unchecked",
        }
    }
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
    /// Why no vehicle could follow it even braking at the emergency limit, if so
    /// ([`MotionLimits::emergency`]; `None` also whenever `implausible` is `None`).
    pub infeasible: Option<MotionError>,
}

/// What every candidate is checked against: self-reflection's collision check on the
/// frame, and the plausibility limits for the ego's speed.
#[derive(Clone, Copy, Debug)]
pub struct Checks<'a> {
    /// The frame the plan is for.
    pub frame: &'a Frame,
    /// The ego's speed, m/s.
    pub speed: f64,
    /// The plausibility limits (the comfort band; the emergency stop's from
    /// [`MotionLimits::emergency`]).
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
        let emergency = self.limits.emergency();
        let limits = if kind == CandidateKind::EmergencyStop {
            &emergency
        } else {
            self.limits
        };
        let implausible = check_plausible(&waypoints, self.speed, limits).err();
        let infeasible = implausible
            .as_ref()
            .and_then(|_| check_plausible(&waypoints, self.speed, &emergency).err());
        Candidate {
            kind,
            name,
            waypoints,
            source,
            colliding: colliding_steps(self.frame, &waypoints, self.reflection),
            implausible,
            infeasible,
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
/// clear, the least bad: one a vehicle can follow (within the emergency limits) before
/// one it cannot (a plan the vehicle cannot follow is no plan), then the one whose first
/// collision comes latest (none at all is latest; the next frame replans long before),
/// then the plausible before the merely uncomfortable, then the one with the fewest
/// colliding waypoints, then the earlier in the order. `None` only for no candidates.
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
                c.infeasible.is_some(),
                Reverse(c.colliding.first().copied().unwrap_or(usize::MAX)),
                c.implausible.is_some(),
                c.colliding.len(),
                *i,
            )
        })
        .map(|(index, _)| Choice {
            index,
            all_flagged: true,
        })
}

/// `path` (a polyline from the ego through the waypoints, straight on past its end)
/// driven from `speed` with constant deceleration `decel` until standstill.
///
/// ```
/// use agent_driver_planner::{motion::constant_velocity, safety::braking_profile};
/// let w = braking_profile(&constant_velocity(8.0), 8.0, 4.0);
/// // 8 m/s braking at 4 m/s^2 stops after 2 s and 8 m
/// assert!((w[3].x - 8.0).abs() < 1e-9 && (w[5].x - 8.0).abs() < 1e-9);
/// assert!((w[0].x - 3.5).abs() < 1e-9);
/// ```
pub fn braking_profile(path: &Waypoints, speed: f64, decel: f64) -> Waypoints {
    let v = if speed.is_finite() {
        speed.max(0.0)
    } else {
        0.0
    };
    let b = decel.max(1e-6);
    let mut pts = vec![Vec2::default()];
    for p in path.iter().filter(|p| p.is_finite()) {
        if pts.last().is_some_and(|q: &Vec2| q.distance(*p) > 1e-6) {
            pts.push(*p);
        }
    }
    let at = |s: f64| -> Vec2 {
        let mut left = s;
        for seg in pts.windows(2) {
            let d = seg[0].distance(seg[1]);
            if left <= d {
                let w = left / d;
                return Vec2::new(
                    seg[0].x + (seg[1].x - seg[0].x) * w,
                    seg[0].y + (seg[1].y - seg[0].y) * w,
                );
            }
            left -= d;
        }
        // past the end: straight on along the last segment (along x without one)
        let (a, e) = match pts.len() {
            0 | 1 => (Vec2::default(), Vec2::new(1.0, 0.0)),
            n => (pts[n - 2], pts[n - 1]),
        };
        let d = a.distance(e).max(1e-12);
        let end = *pts.last().unwrap_or(&Vec2::default());
        Vec2::new(
            end.x + (e.x - a.x) / d * left,
            end.y + (e.y - a.y) / d * left,
        )
    };
    let t_stop = v / b;
    std::array::from_fn(|i| {
        let t = (DT * (i + 1) as f64).min(t_stop);
        at(v * t - 0.5 * b * t * t)
    })
}

/// The decelerations the braking candidate tries, least first, up to just within the
/// comfort band (the check measures speed along chords, which on a curved path reads a
/// little above the profile's own deceleration).
pub fn braking_steps(limit: f64) -> Vec<f64> {
    let top = limit * 0.98;
    let mut out: Vec<f64> = (1..)
        .map(|k| k as f64 * 0.5)
        .take_while(|b| *b < top)
        .collect();
    out.push(top);
    out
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

/// Why a candidate other than the proposal or its reflected version went out.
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

/// What the cascade published, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct SafePlan {
    /// The candidate to publish.
    pub published: Candidate,
    /// How the cascade ended.
    pub outcome: SafetyOutcome,
    /// For `PlanResult.reason`; `None` when the proposal or its reflected version went out
    /// clear (the normal cases).
    pub reason: Option<SafetyFallback>,
    /// For the trace: which candidate was published and why, and every candidate's checks.
    pub note: String,
    /// The candidates checked, in the order of preference.
    pub candidates: Vec<Candidate>,
}

/// "the embedded plan", "a comfortable stop".
fn with_article(c: &Candidate) -> String {
    match c.kind {
        CandidateKind::ComfortableStop => format!("a {}", c.name),
        CandidateKind::EmergencyStop => format!("an {}", c.name),
        _ => format!("the {}", c.name),
    }
}

/// The proposal, and what may replace it (each made only when the cascade gets there).
pub struct CascadeInputs<'a> {
    /// The proposal as it came to self-reflection.
    pub proposal: Waypoints,
    /// What it is: "LLM plan", "embedded plan" or "comfortable stop".
    pub name: &'static str,
    /// Its source.
    pub source: Source,
    /// Self-reflection on the proposal: its optimised plan when it changed the waypoints.
    /// Called once, only when the proposal collides.
    pub reflect: &'a mut dyn FnMut() -> Option<Waypoints>,
    /// The embedded reasoner's plan, when another reasoner made the proposal.
    pub embedded: &'a mut dyn FnMut() -> Option<Waypoints>,
    /// Deceleration of the comfortable stop, m/s^2.
    pub stop_decel: f64,
}

/// Runs the cascade: the first clear candidate in order, else the least bad.
pub fn publish_safe_plan(inputs: CascadeInputs<'_>, checks: &Checks<'_>) -> SafePlan {
    let mut candidates: Vec<Candidate> = Vec::new();
    // adds a candidate (unless its waypoints are already one); true when it is clear
    let offer = |candidates: &mut Vec<Candidate>, kind, name, w: Waypoints, source| {
        if let Some(c) = candidates.iter().find(|c| c.waypoints == w) {
            return c.is_clear();
        }
        let c = checks.assess(kind, name, w, source);
        let clear = c.is_clear();
        candidates.push(c);
        clear
    };
    let proposal_source = inputs.source;
    if offer(
        &mut candidates,
        CandidateKind::Proposal,
        inputs.name,
        inputs.proposal,
        proposal_source,
    ) {
        let published = candidates[0].clone();
        return SafePlan {
            note: format!("the {} is clear", published.name),
            published,
            outcome: SafetyOutcome::ProposalClear,
            reason: None,
            candidates,
        };
    }
    let fallback = Source::Fallback;
    let reflected_source = if proposal_source == Source::Fallback {
        Source::Fallback
    } else {
        Source::Reflected
    };
    let mut tight_braking: Option<Candidate> = None;
    'cascade: {
        if !candidates[0].colliding.is_empty() {
            if let Some(w) = (inputs.reflect)() {
                if offer(
                    &mut candidates,
                    CandidateKind::Reflected,
                    "reflected plan",
                    w,
                    reflected_source,
                ) {
                    break 'cascade;
                }
            }
        }
        // the least deceleration within the comfort band that clears the proposal's path
        // with the gap ahead self-reflection aims for, else the least that clears it
        let aim = checks.reflection.with_gap_ahead();
        let (mut braking, mut first_clear) = (None, None);
        for b in braking_steps(checks.limits.max_accel) {
            let w = braking_profile(&inputs.proposal, checks.speed, b);
            let c = checks.assess(CandidateKind::Braking, "braking profile", w, fallback);
            if c.is_clear() {
                if colliding_steps(checks.frame, &w, &aim).is_empty() {
                    braking = Some(c);
                    break;
                }
                first_clear.get_or_insert(c);
            } else {
                braking = Some(c);
            }
        }
        // no deceleration in the band keeps the gap: the hard stop comes first, and the
        // one that only just clears waits behind it (still before any flagged plan)
        let braking = match braking {
            Some(c) if c.is_clear() => Some(c),
            other => {
                tight_braking = first_clear;
                other.filter(|_| tight_braking.is_none())
            }
        };
        if let Some(c) = braking {
            if candidates.iter().all(|k| k.waypoints != c.waypoints) {
                let clear = c.is_clear();
                candidates.push(c);
                if clear {
                    break 'cascade;
                }
            }
        }
        if let Some(w) = (inputs.embedded)() {
            if offer(
                &mut candidates,
                CandidateKind::Embedded,
                "embedded plan",
                w,
                fallback,
            ) {
                break 'cascade;
            }
        }
        let stop = comfortable_stop(checks.speed, inputs.stop_decel);
        if offer(
            &mut candidates,
            CandidateKind::ComfortableStop,
            "comfortable stop",
            stop,
            fallback,
        ) {
            break 'cascade;
        }
        let emergency = comfortable_stop(checks.speed, checks.limits.emergency_decel);
        if offer(
            &mut candidates,
            CandidateKind::EmergencyStop,
            "emergency stop",
            emergency,
            fallback,
        ) {
            break 'cascade;
        }
        if let Some(c) = tight_braking.take() {
            if candidates.iter().all(|k| k.waypoints != c.waypoints) {
                candidates.push(c);
            }
        }
    }
    // the proposal is always a candidate, so there is a choice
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
    let (outcome, reason) = if choice.all_flagged {
        (
            SafetyOutcome::AllFlagged,
            Some(SafetyFallback {
                why: why.clone(),
                published: published.clone(),
                all_flagged: Some(candidates.clone()),
            }),
        )
    } else if published.kind == CandidateKind::Reflected {
        (SafetyOutcome::Replaced, None)
    } else {
        (
            SafetyOutcome::Replaced,
            Some(SafetyFallback {
                why: why.clone(),
                published: published.clone(),
                all_flagged: None,
            }),
        )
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
        outcome,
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
            infeasible: implausible.then_some(MotionError::Backtrack { step: 2 }),
        }
    }

    #[test]
    fn the_first_clear_candidate_wins_in_order() {
        let c = [
            flagged(CandidateKind::Reflected, vec![], true),
            flagged(CandidateKind::Proposal, vec![3], false),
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
        // followable before infeasible, even when the infeasible one is clear of objects
        let c = [
            flagged(CandidateKind::Reflected, vec![], true),
            flagged(CandidateKind::Proposal, vec![0, 1, 2], false),
        ];
        assert_eq!(
            choose_safe_candidate(&c),
            Some(Choice {
                index: 1,
                all_flagged: true
            })
        );
        // but merely uncomfortable (within the emergency limits) and clear of objects
        // beats colliding
        let mut jerky = flagged(CandidateKind::Reflected, vec![], true);
        jerky.infeasible = None;
        let c = [
            flagged(CandidateKind::Proposal, vec![0, 1, 2], false),
            jerky,
        ];
        assert_eq!(choose_safe_candidate(&c).unwrap().index, 1);
        // then the latest first collision, then the fewest colliding waypoints
        let c = [
            flagged(CandidateKind::Reflected, vec![1, 2], false),
            flagged(CandidateKind::Proposal, vec![4, 5], false),
            flagged(CandidateKind::ComfortableStop, vec![4], false),
        ];
        assert_eq!(choose_safe_candidate(&c).unwrap().index, 2);
        // a tie keeps the order of preference
        let c = [
            flagged(CandidateKind::Proposal, vec![5], false),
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
        let a = |w: Waypoints| checks.assess(CandidateKind::Proposal, "plan", w, Source::Embedded);
        // 8 m/s straight through the car 12 m ahead: flagged from 1.0 s until past it
        let into = a(constant_velocity(8.0));
        assert!(!into.is_clear());
        assert_eq!(into.colliding, vec![1, 2, 3], "{}", into.verdict());
        assert_eq!(into.verdict(), "collides at 1.0, 1.5, 2.0 s");
        // a stop at 6 m/s^2 ends 5.3 m on, the ego's front short of the car's rear (9.75 m):
        // clear for the emergency stop, beyond the comfort band for any other candidate
        let hard = comfortable_stop(8.0, 6.0);
        let stop = checks.assess(CandidateKind::EmergencyStop, "stop", hard, Source::Fallback);
        assert!(stop.is_clear(), "{}", stop.verdict());
        assert_eq!(stop.verdict(), "clear");
        let comfort = a(hard);
        assert!(
            matches!(
                comfort.implausible,
                Some(MotionError::Accel { step: 2, .. })
            ),
            "{}",
            comfort.verdict()
        );
        // a jump sideways is implausible whatever it hits
        let mut jump = comfortable_stop(8.0, 6.0);
        jump[3].y = 4.0;
        let j = a(jump);
        assert!(j.implausible.is_some() && j.verdict().starts_with("implausible"));
    }
}
