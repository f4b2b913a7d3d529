//! A reasoner whose motion plans come from a function, as an LLM's would (source `llm`),
//! perceiving as the embedded reasoner does: what the safety layer's tests and tuning
//! examples drive the whole chain with (naive "straight on" plans, random proposals).

use agent_driver_planner::access::BoxFuture;
use agent_driver_planner::chain::{
    EmbeddedReasoner, Perception, PerceptionRequest, Proposal, ProposalRequest, Reasoner, Source,
    ToolCaller, Trace,
};
use agent_driver_planner::motion::Waypoints;
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::Frame;

/// Proposes `self.0(request)`; everything else is the embedded reasoner's.
pub struct ProposingReasoner<F>(pub F);

impl<F> Reasoner for ProposingReasoner<F>
where
    F: Fn(&ProposalRequest<'_>) -> Waypoints + Send + Sync,
{
    fn name(&self) -> &'static str {
        "proposing"
    }

    fn perceive<'a, 'c: 'a>(
        &'a self,
        request: PerceptionRequest<'a>,
        caller: &'a mut ToolCaller<'c>,
        trace: &'a mut Trace,
    ) -> BoxFuture<'a, Perception> {
        EmbeddedReasoner.perceive(request, caller, trace)
    }

    fn perceive_without_tools(
        &self,
        frame: &Frame,
        tf: TextFrame,
        trace: &mut Trace,
    ) -> Perception {
        EmbeddedReasoner.perceive_without_tools(frame, tf, trace)
    }

    fn propose<'a>(
        &'a self,
        request: ProposalRequest<'a>,
        _trace: &'a mut Trace,
    ) -> BoxFuture<'a, Proposal> {
        let waypoints = (self.0)(&request);
        Box::pin(std::future::ready(Proposal {
            waypoints,
            source: Source::Llm,
            plan: None,
        }))
    }
}
