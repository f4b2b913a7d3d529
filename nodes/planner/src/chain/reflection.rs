//! Stage 7, self-reflection: the collision check and, when it flags, the optimisation;
//! then the safety rule (`safety.rs`): a flagged plan is replaced by the first clear
//! candidate, or the least bad.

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
use crate::motion::{comfortable_stop, waypoints_text, Waypoints};
use crate::plan::DrivingPlan;
use crate::reflect::reflect;
use crate::safety::{publish_safe_plan, CandidateKind, Checks, FlaggedPlan};

/// What goes out after self-reflection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reflected {
    /// The plan to publish.
    pub proposal: Proposal,
    /// Self-reflection flagged the proposal.
    pub collided_before: bool,
    /// The published plan still collides (as far as the check knows).
    pub collided_after: bool,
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
    let unflagged = Reflected {
        proposal: motion,
        collided_before: false,
        collided_after: false,
    };
    if !cfg.switches.reflection {
        trace.note(Stage::Reflection, "self-reflection switched off");
        return unflagged;
    }
    let r = reflect(inputs.frame, &motion.waypoints, &cfg.reflection);
    let mut detail = r.detail.clone();
    let reflected = (r.optimised && r.waypoints != motion.waypoints).then_some(r.waypoints);
    if let Some(w) = reflected {
        detail.push_str(&format!(
            "\nReflected Trajectory:\n{}",
            waypoints_text(&w, tf)
        ));
    }
    trace.push(TraceStep::note(Stage::Reflection, detail).ok(!r.collided_after));
    if !r.collided_before {
        return unflagged;
    }
    let ego = inputs.ego;
    let flagged = FlaggedPlan {
        waypoints: motion.waypoints,
        name: if motion.source == Source::Llm {
            "LLM plan"
        } else if motion.waypoints == draft.planned {
            "embedded plan"
        } else {
            "comfortable stop"
        },
        source: motion.source,
        reflected,
        // another reasoner planned: the embedded reasoner's own plan is a candidate
        embedded: (motion.source == Source::Llm)
            .then(|| own_embedded_plan(inputs, &draft.base, cfg)),
        stop: comfortable_stop(ego.speed(), cfg.stop_decel),
    };
    let checks = Checks {
        frame: inputs.frame,
        speed: ego.speed(),
        limits: &cfg.limits,
        reflection: &cfg.reflection,
    };
    let safe = publish_safe_plan(&flagged, &checks);
    let published = &safe.published;
    let plan = match published.kind {
        CandidateKind::Embedded | CandidateKind::ComfortableStop => cfg
            .switches
            .task_plan
            .then(|| DrivingPlan::label_future(ego.last_step(), &published.waypoints)),
        _ => motion.plan,
    };
    let collided_after = !published.colliding.is_empty();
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
    if let Some(why) = safe.reason {
        trace.degrade(Degradation::Safety(why));
    }
    Reflected {
        proposal: Proposal {
            waypoints: published.waypoints,
            source: published.source,
            plan,
        },
        collided_before: true,
        collided_after,
    }
}
