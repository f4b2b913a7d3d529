//! The reasoner behind the chain: what differs between the embedded rules and an LLM is
//! which functions to call and what plan to propose. Everything else (memory, the
//! embedded draft, self-reflection, the safety rule, the output) is the chain's own.

use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::Frame;

use super::memory::Recall;
use super::tools::{Perception, ToolCaller};
use super::trace::{Role, Trace};
use super::{Services, Source};
use crate::access::BoxFuture;
use crate::config::ChainConfig;
use crate::ego::EgoState;
use crate::embedded::NotableObject;
use crate::motion::Waypoints;
use crate::plan::DrivingPlan;

/// A motion plan with its source and driving plan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proposal {
    /// The waypoints (base_link).
    pub waypoints: Waypoints,
    /// Where they came from.
    pub source: Source,
    /// The driving plan, when task planning ran.
    pub plan: Option<DrivingPlan>,
}

/// What the tool stage gives the reasoner.
#[derive(Clone, Copy)]
pub struct PerceptionRequest<'a> {
    /// The keyframe stamp (tool calls name it).
    pub stamp: &'a Time,
    /// The ego state.
    pub ego: &'a EgoState,
    /// The ego prompt.
    pub ego_prompt: &'a str,
    /// The services (tool schemas come from there).
    pub services: &'a Services<'a>,
    /// The chain's configuration.
    pub cfg: &'a ChainConfig,
}

/// What the motion stage gives the reasoner.
#[derive(Clone, Copy)]
pub struct ProposalRequest<'a> {
    /// The ego state.
    pub ego: &'a EgoState,
    /// The ego prompt.
    pub ego_prompt: &'a str,
    /// What the tools found.
    pub perception: &'a Perception,
    /// What the memory recalled.
    pub recall: &'a Recall,
    /// The chain of thought's notable objects.
    pub notable: &'a [NotableObject],
    /// The embedded reasoner's plan (already the comfortable stop when implausible): the
    /// proposal of the embedded reasoner, and the fallback of any other.
    pub draft: &'a Proposal,
    /// The chain's configuration.
    pub cfg: &'a ChainConfig,
}

/// The part of the chain that a reasoner answers.
pub trait Reasoner: Send + Sync {
    /// Its name in the trace (`ReasoningTrace.reasoner`).
    fn name(&self) -> &'static str;

    /// How the trace records the embedded reasoner's chain of thought, task plan and
    /// motion plan: as this reasoner's own answer (`Assistant`, the embedded reasoner), or
    /// as what the fallback computed aside (`Note`, the default: the trace's assistant
    /// steps are then only what the LLM said).
    fn draft_role(&self) -> Role {
        Role::Note
    }

    /// Tool use: chooses functions and calls them through `caller`.
    fn perceive<'a, 'c: 'a>(
        &'a self,
        request: PerceptionRequest<'a>,
        caller: &'a mut ToolCaller<'c>,
        trace: &'a mut Trace,
    ) -> BoxFuture<'a, Perception>;

    /// The perception when tool use is switched off.
    fn perceive_without_tools(&self, frame: &Frame, tf: TextFrame, trace: &mut Trace)
        -> Perception;

    /// The chain of thought, task plan and motion plan it proposes.
    fn propose<'a>(
        &'a self,
        request: ProposalRequest<'a>,
        trace: &'a mut Trace,
    ) -> BoxFuture<'a, Proposal>;
}
