//! The per-frame chain (DESIGN section 7), one module per stage: the ego prompt, tool use
//! ([`tools`]), memory ([`memory`]), chain of thought, task plan and motion plan
//! ([`reasoning`], with the [`Reasoner`] proposing), self-reflection and the safety rule
//! ([`reflection`]). Every stage has a deadline, records its trace steps and latency in
//! one [`Trace`], and can be switched off; whatever fails, the chain returns six
//! plausible waypoints and says why ([`Degradation`]).

pub mod memory;
pub mod reason;
pub mod reasoner;
pub mod reasoning;
pub mod reflection;
pub mod tools;
pub mod trace;

#[cfg(test)]
pub(crate) mod tests;

use std::time::Instant;

use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_tools::Frame;
use serde::Serialize;

pub use self::memory::{describe_keyframe, experience_key, scenario_text, Experience, Recall};
pub use self::reason::{reason_text, Degradation, LlmFailure, MemoryFailure};
pub use self::reasoner::{PerceptionRequest, Proposal, ProposalRequest, Reasoner};
pub use self::tools::{perception_dump, Perception, ToolCaller};
pub use self::trace::{LlmUsage, Role, Stage, Trace, TraceStep};
use crate::access::{MemoryAccess, ToolAccess};
pub use crate::config::{ChainConfig, StageDeadlines, StageSwitches};
use crate::ego::EgoState;
pub use crate::embedded::EmbeddedReasoner;
use crate::embedded::NotableObject;
use crate::motion::Waypoints;
use crate::plan::DrivingPlan;
pub use crate::safety::{CandidateKind, SafetyOutcome};

/// The services a chain uses, each with an optional in-process fallback.
#[derive(Clone, Copy)]
pub struct Services<'a> {
    /// Tool calls.
    pub tools: &'a dyn ToolAccess,
    /// Used when `tools` fails (the planner's own frame).
    pub tools_fallback: Option<&'a dyn ToolAccess>,
    /// Memory queries.
    pub memory: &'a dyn MemoryAccess,
    /// Used when `memory` fails.
    pub memory_fallback: Option<&'a dyn MemoryAccess>,
}

/// One keyframe's inputs.
#[derive(Clone, Copy, Debug)]
pub struct FrameInputs<'a> {
    /// The keyframe stamp (tool calls name it).
    pub stamp: &'a Time,
    /// Ego state.
    pub ego: &'a EgoState,
    /// The perception frame (for self-reflection and the in-process tools).
    pub frame: &'a Frame,
    /// Parts of the keyframe that did not arrive.
    pub missing: &'a [&'static str],
}

/// Where the published waypoints came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Source {
    /// The LLM's motion plan.
    Llm,
    /// The embedded reasoner's motion plan.
    Embedded,
    /// The fallback (the embedded plan after an LLM failure, or the comfortable stop).
    Fallback,
    /// Self-reflection changed the plan.
    Reflected,
}

impl Source {
    /// As `PlanResult.source`.
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Llm => "llm",
            Source::Embedded => "embedded",
            Source::Fallback => "fallback",
            Source::Reflected => "reflected",
        }
    }
}

/// The chain's answer for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameOutcome {
    /// The waypoints to publish (base_link).
    pub waypoints: Waypoints,
    /// The motion plan before self-reflection.
    pub before_reflection: Waypoints,
    /// The driving plan, when task planning ran.
    pub plan: Option<DrivingPlan>,
    /// Where the waypoints came from.
    pub source: Source,
    /// Self-reflection flagged the plan.
    pub collided_before: bool,
    /// The published plan still collides (as far as the check knows).
    pub collided_after: bool,
    /// The safety cascade's candidate that went out.
    pub candidate: CandidateKind,
    /// How the safety cascade ended.
    pub safety: SafetyOutcome,
    /// The trace, the degradations, the latencies and the LLM's use.
    pub trace: Trace,
    /// Notable objects of the chain of thought.
    pub notable: Vec<NotableObject>,
    /// Tool calls made (answered by either the service or the fallback).
    pub tool_calls: u32,
    /// Reasoner name.
    pub reasoner: &'static str,
}

impl FrameOutcome {
    /// `PlanResult.reason`: every degradation, `; `-separated (empty for a normal plan).
    pub fn reason(&self) -> String {
        reason_text(&self.trace.degradations)
    }

    /// The reasoning trace.
    pub fn steps(&self) -> &[TraceStep] {
        &self.trace.steps
    }
}

/// Plans one frame: the paper's pipeline, stage by stage.
///
/// ```
/// # #[tokio::main(flavor = "current_thread")] async fn main() {
/// use agent_driver_planner::{chain::*, access::*, ego::*};
/// use agent_driver_tools::{Frame, ToolParams, ToolRegistry, frame::Vec2};
/// let frame = Frame::default();
/// let registry = ToolRegistry::new(ToolParams::default());
/// let tools = LocalTools { registry: &registry, frame: &frame };
/// let ego = EgoState::from_sample(&OdomSample { stamp_ns: 0, position: Vec2::default(), yaw: 0.0,
///     velocity: Vec2::new(5.0, 0.0), yaw_rate: 0.0 }, Goal::Forward);
/// let stamp = Default::default();
/// let inputs = FrameInputs { stamp: &stamp, ego: &ego, frame: &frame, missing: &[] };
/// let services = Services { tools: &tools, tools_fallback: None, memory: &BuiltinRules, memory_fallback: None };
/// let out = plan_frame(&inputs, &services, &EmbeddedReasoner, &ChainConfig::default()).await;
/// assert_eq!(out.source, Source::Embedded);
/// assert!((out.waypoints[5].x - 15.0).abs() < 1e-6);
/// # }
/// ```
pub async fn plan_frame(
    inputs: &FrameInputs<'_>,
    services: &Services<'_>,
    reasoner: &dyn Reasoner,
    cfg: &ChainConfig,
) -> FrameOutcome {
    let mut trace = Trace::default();
    // 1. ego prompt
    let ego_prompt = ego_stage(inputs, cfg, &mut trace);
    // 2. tools: the reasoner chooses the functions
    let (perception, tool_calls) =
        tools::stage(inputs, services, reasoner, (cfg, &ego_prompt), &mut trace).await;
    // 3. memory: commonsense and the most similar experience
    let context = scenario_text(&ego_prompt, &perception.text);
    let recall = memory::stage(inputs, services, cfg, context, &mut trace).await;
    // 4. chain of thought: the notable objects
    let role = reasoner.draft_role();
    let notable = reasoning::chain_of_thought(inputs.ego, &perception, (cfg, role), &mut trace);
    // 5. + 6. task plan and motion plan: the embedded draft, then the reasoner's proposal
    let t = Instant::now();
    let draft =
        reasoning::embedded_draft(inputs.ego, (&perception, &recall), (cfg, role), &mut trace);
    let request = ProposalRequest {
        ego: inputs.ego,
        ego_prompt: &ego_prompt,
        perception: &perception,
        recall: &recall,
        notable: &notable,
        draft: &draft.proposal,
        cfg,
    };
    let proposal = reasoner.propose(request, &mut trace).await;
    trace.timed(Stage::MotionPlan, t);
    // 7. self-reflection, then never a flagged plan while a clear one is at hand
    let out = reflection::stage(inputs, cfg, proposal, &draft, &mut trace);
    FrameOutcome {
        waypoints: out.proposal.waypoints,
        before_reflection: proposal.waypoints,
        plan: out.proposal.plan,
        source: out.proposal.source,
        collided_before: out.collided_before,
        collided_after: out.collided_after,
        candidate: out.candidate,
        safety: out.outcome,
        trace,
        notable,
        tool_calls,
        reasoner: reasoner.name(),
    }
}

/// Stage 1: the ego prompt (and a note of what the keyframe lacked).
fn ego_stage(inputs: &FrameInputs<'_>, cfg: &ChainConfig, trace: &mut Trace) -> String {
    if !inputs.missing.is_empty() {
        trace.note(
            Stage::Ego,
            format!(
                "keyframe incomplete, missing: {}",
                inputs.missing.join(", ")
            ),
        );
    }
    let t = Instant::now();
    let prompt = inputs.ego.prompt(cfg.text_frame);
    trace.push(TraceStep::new(Stage::Ego, Role::User, prompt.clone()));
    trace.timed(Stage::Ego, t);
    prompt
}
