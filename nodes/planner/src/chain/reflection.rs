//! Stage 7, self-reflection and the safety cascade (`safety.rs`): the proposal is
//! checked; when it collides, self-reflection optimises it; a flagged proposal is
//! replaced by the first clear candidate, or the least bad.

use std::time::Instant;

use agent_driver_tools::ToolParams;

use super::reason::Degradation;
use super::reasoner::Proposal;
use super::reasoning::Draft;
use super::tools::local_embedded_perception;
use super::trace::{Stage, Trace, TraceStep};
use super::{FrameInputs, Source};
use crate::config::ChainConfig;
use crate::embedded::motion_plan;
use crate::motion::{waypoints_text, Waypoints};
use crate::plan::DrivingPlan;
use crate::reflect::reflect_from;
use crate::safety::{publish_safe_plan, CandidateKind, CascadeInputs, Checks, SafetyOutcome};

/// What goes out after self-reflection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reflected {
    /// The plan to publish.
    pub proposal: Proposal,
    /// Self-reflection flagged the proposal.
    pub collided_before: bool,
    /// The published plan still collides (as far as the check knows).
    pub collided_after: bool,
    /// The safety cascade's candidate that went out.
    pub candidate: CandidateKind,
    /// How the cascade ended.
    pub outcome: SafetyOutcome,
}

/// The embedded reasoner's own plan for a frame the LLM planned: its tool selection on
/// the in-process tool library over the planner's frame (with the tool library or the
/// chain of thought switched off it sees no objects, as the embedded reasoner then does).
fn own_embedded_plan(inputs: &FrameInputs<'_>, base: &Waypoints, cfg: &ChainConfig) -> Waypoints {
    let objects = if cfg.switches.tools && cfg.switches.chain_of_thought {
        let tools = ToolParams {
            text_frame: cfg.text_frame,
            ..ToolParams::default()
        };
        local_embedded_perception(inputs.ego, inputs.frame, &tools, &cfg.embedded).objects
    } else {
        Vec::new()
    };
    motion_plan(inputs.ego, base, &objects, &cfg.embedded).0
}

/// The stage. `draft` is the embedded reasoner's plan for the frame.
pub fn stage(
    inputs: &FrameInputs<'_>,
    cfg: &ChainConfig,
    motion: Proposal,
    draft: &Draft,
    trace: &mut Trace,
) -> Reflected {
    let t = Instant::now();
    let out = reflect_and_choose(inputs, cfg, motion, draft, trace);
    trace.timed(Stage::Reflection, t);
    out
}

fn reflect_and_choose(
    inputs: &FrameInputs<'_>,
    cfg: &ChainConfig,
    motion: Proposal,
    draft: &Draft,
    trace: &mut Trace,
) -> Reflected {
    let tf = cfg.text_frame;
    if !cfg.switches.reflection {
        trace.note(Stage::Reflection, "self-reflection switched off");
        return Reflected {
            proposal: motion,
            collided_before: false,
            collided_after: false,
            candidate: CandidateKind::Proposal,
            outcome: SafetyOutcome::Unchecked,
        };
    }
    let ego = inputs.ego;
    let checks = Checks {
        frame: inputs.frame,
        speed: ego.speed(),
        limits: &cfg.limits,
        reflection: &cfg.reflection,
    };
    let name = if motion.source == Source::Llm {
        "LLM plan"
    } else if motion.waypoints == draft.planned {
        "embedded plan"
    } else {
        "comfortable stop"
    };
    // self-reflection, run by the cascade when the proposal collides; its detail goes
    // into the trace
    let mut reflection_note: Option<(String, bool)> = None;
    let mut reflect_once = || {
        let r = reflect_from(
            inputs.frame,
            &motion.waypoints,
            ego.speed(),
            &cfg.reflection,
        );
        let mut detail = r.detail.clone();
        let changed = (r.optimised && r.waypoints != motion.waypoints).then_some(r.waypoints);
        if let Some(w) = changed {
            detail.push_str(&format!(
                "\nReflected Trajectory:\n{}",
                waypoints_text(&w, tf)
            ));
        }
        reflection_note = Some((detail, !r.collided_after));
        changed
    };
    // another reasoner planned: the embedded reasoner's own plan is a candidate
    let mut embedded =
        || (motion.source == Source::Llm).then(|| own_embedded_plan(inputs, &draft.base, cfg));
    let safe = publish_safe_plan(
        CascadeInputs {
            proposal: motion.waypoints,
            name,
            source: motion.source,
            reflect: &mut reflect_once,
            embedded: &mut embedded,
            stop_decel: cfg.stop_decel,
        },
        &checks,
    );
    let published = &safe.published;
    let collided_before = !safe.candidates[0].colliding.is_empty();
    let collided_after = !published.colliding.is_empty();
    trace.note(
        Stage::Reflection,
        format!(
            "checked against: the collision check (margin {:.1} m) and the limits {}",
            cfg.reflection.margin_m,
            cfg.limits.describe()
        ),
    );
    match reflection_note {
        Some((detail, ok)) => trace.push(TraceStep::note(Stage::Reflection, detail).ok(ok)),
        None => trace.push(
            TraceStep::note(
                Stage::Reflection,
                format!(
                    "the {} ({}): {}",
                    safe.candidates[0].name,
                    safe.candidates[0].verdict(),
                    if collided_before {
                        "self-reflection could not run"
                    } else if safe.outcome == SafetyOutcome::ProposalClear {
                        "plan kept"
                    } else {
                        "nothing to optimise away from; the safety cascade retimes it"
                    }
                ),
            )
            .ok(safe.outcome == SafetyOutcome::ProposalClear),
        ),
    }
    if safe.outcome == SafetyOutcome::ProposalClear {
        return Reflected {
            proposal: motion,
            collided_before: false,
            collided_after: false,
            candidate: CandidateKind::Proposal,
            outcome: safe.outcome,
        };
    }
    let plan = match published.kind {
        CandidateKind::Proposal | CandidateKind::Reflected => motion.plan,
        _ => cfg
            .switches
            .task_plan
            .then(|| DrivingPlan::label_future(ego.last_step(), &published.waypoints)),
    };
    let stage = if published.kind == CandidateKind::Reflected {
        Stage::Reflection
    } else {
        Stage::Fallback
    };
    trace.push(
        TraceStep::note(
            stage,
            format!(
                "{}\n{}",
                safe.note,
                waypoints_text(&published.waypoints, tf)
            ),
        )
        .ok(!collided_after),
    );
    if let Some(why) = safe.reason.clone() {
        trace.degrade(Degradation::Safety(why));
    }
    Reflected {
        proposal: Proposal {
            waypoints: published.waypoints,
            source: published.source,
            plan,
        },
        collided_before,
        collided_after,
        candidate: published.kind,
        outcome: safe.outcome,
    }
}
