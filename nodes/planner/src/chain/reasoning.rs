//! Stages 4 to 6 on the chain's side: the chain of thought (notable objects), and the
//! embedded reasoner's task plan and motion plan, which every reasoner gets as its draft
//! (the embedded reasoner proposes it; an LLM falls back to it).

use std::time::Instant;

use agent_driver_tools::textframe::num;

use super::memory::Recall;
use super::reason::Degradation;
use super::reasoner::Proposal;
use super::tools::Perception;
use super::trace::{Role, Stage, Trace, TraceStep};
use super::Source;
use crate::config::ChainConfig;
use crate::ego::EgoState;
use crate::embedded::{
    blend_gated, cot_text, described_objects, gate_experience, kinematic_plan, motion_plan,
    notable_objects, NotableObject, SeenObject,
};
use crate::motion::{check_plausible, comfortable_stop, waypoints_text, Waypoints};
use crate::plan::DrivingPlan;

/// The embedded reasoner's plan for the frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Draft {
    /// What the embedded reasoner proposes: its plan, or the comfortable stop when that
    /// was implausible.
    pub proposal: Proposal,
    /// Its motion plan as planned.
    pub planned: Waypoints,
    /// The path it was timed on (the kinematics blended with the experience).
    pub base: Waypoints,
}

/// Stage 4: the notable objects (none when switched off).
///
/// `role` is how the trace records the embedded reasoner's steps
/// ([`super::Reasoner::draft_role`]).
pub fn chain_of_thought(
    ego: &EgoState,
    perception: &Perception,
    (cfg, role): (&ChainConfig, Role),
    trace: &mut Trace,
) -> Vec<NotableObject> {
    let t = Instant::now();
    let notable = if cfg.switches.chain_of_thought {
        let n = notable_objects(ego, &perception.objects, &cfg.embedded);
        trace.push(TraceStep::new(
            Stage::ChainOfThought,
            role,
            cot_text(&n, cfg.text_frame),
        ));
        n
    } else {
        trace.note(Stage::ChainOfThought, "chain of thought switched off");
        Vec::new()
    };
    trace.timed(Stage::ChainOfThought, t);
    notable
}

/// Stages 5 and 6 of the embedded reasoner: the motion plan on the experience-blended
/// path, the task plan that labels it, and the plausibility check (a comfortable stop
/// replaces an implausible plan).
pub fn embedded_draft(
    ego: &EgoState,
    (perception, recall): (&Perception, &Recall),
    (cfg, role): (&ChainConfig, Role),
    trace: &mut Trace,
) -> Draft {
    let (tf, sw) = (cfg.text_frame, &cfg.switches);
    let kin = kinematic_plan(ego, &cfg.embedded);
    let reacting_to: &[SeenObject] = if sw.chain_of_thought {
        &perception.objects
    } else {
        &[]
    };
    // the experience's timing counts only as far as the scene gives a reason for it
    let base = match &recall.experience {
        Some(e) => {
            let remembered = described_objects(&e.description);
            let gate = gate_experience(
                ego,
                (&kin, reacting_to),
                (&e.waypoints, &remembered),
                cfg.embedded.experience_weight * e.score,
                &cfg.embedded,
            );
            trace.note(Stage::MotionPlan, gate.reason.as_str());
            blend_gated(&kin, Some(&e.waypoints), gate.lateral, gate.longitudinal)
        }
        None => kin,
    };
    let (planned, leader) = motion_plan(ego, &base, reacting_to, &cfg.embedded);
    let mut plan = if sw.task_plan {
        let p = DrivingPlan::label_future(ego.last_step(), &planned);
        let mut text = format!("Driving Plan: {}", p.reference_label());
        if let Some(id) = leader.object {
            text.push_str(&format!(
                "\n(slowing for {} (id {id}): {} m shorter over 3 s)",
                leader.category,
                num(leader.shortened_by)
            ));
        } else if let Some(vl) = leader.follows_at {
            text.push_str(&format!("\n(following a leader at {} m/s)", num(vl)));
        }
        trace.push(TraceStep::new(Stage::TaskPlan, role, text));
        Some(p)
    } else {
        trace.note(Stage::TaskPlan, "task planning switched off");
        None
    };
    // the task plan labels the motion: it has no time of its own
    trace.latencies.push((Stage::TaskPlan, 0.0));
    let plausible = check_plausible(&planned, ego.speed(), &cfg.limits);
    trace.push(
        TraceStep::new(
            Stage::MotionPlan,
            role,
            format!("Planned Trajectory:\n{}", waypoints_text(&planned, tf)),
        )
        .ok(plausible.is_ok()),
    );
    let (waypoints, source) = match plausible {
        Ok(()) => (planned, Source::Embedded),
        // the safety cascade judges it (its path braked within the comfort band comes
        // before any stop): a comfortable stop here would throw the path away
        Err(e) if sw.reflection => {
            trace.note(
                Stage::MotionPlan,
                format!("the embedded plan is implausible ({e}): the safety cascade replaces it"),
            );
            (planned, Source::Embedded)
        }
        Err(e) => {
            trace.degrade(Degradation::EmbeddedPlanImplausible(e));
            let stop = comfortable_stop(ego.speed(), cfg.stop_decel);
            plan = sw
                .task_plan
                .then(|| DrivingPlan::label_future(ego.last_step(), &stop));
            trace.note(
                Stage::Fallback,
                format!("comfortable stop: {}", waypoints_text(&stop, tf)),
            );
            (stop, Source::Fallback)
        }
    };
    Draft {
        proposal: Proposal {
            waypoints,
            source,
            plan,
        },
        planned,
        base,
    }
}
